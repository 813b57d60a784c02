//! Fault detection across processes: a rank killed with SIGKILL is reported as dead by every
//! survivor, a rank stopped with SIGSTOP (alive but silent) as a timeout; nobody hangs, and
//! `cleanup_job` removes what the crashed job left in `/dev/shm`.

mod collective_support;

use std::process::Command;
use std::time::Duration;

use collective_support::{
    kill_all, rank_main, scratch_dir, shm_files, spawn_rank, unique_job, wait_exit, wait_for_line,
};
use momad_worker::collective::cleanup_job;

/// Entry point of the rank processes spawned by the tests in this file.
#[test]
#[ignore = "entry point of the rank processes that the other tests spawn"]
fn rank_entry() {
    rank_main();
}

#[test]
fn a_killed_rank_is_reported_dead_by_every_survivor() {
    let job = unique_job("kill");
    let dir = scratch_dir(&job);
    // A long timeout: only the liveness check can end the survivors' wait in time.
    let params = [("timeout_ms", "60000".to_string())];
    let mut procs: Vec<_> = (0..3)
        .map(|r| spawn_rank("loop", &job, r, 3, &params, &dir))
        .collect();
    wait_for_line(&mut procs, "ready", Duration::from_secs(60));

    procs[1].child.kill().unwrap();
    procs[1].child.wait().unwrap();
    let mut survivors: Vec<_> = procs.drain(..).filter(|p| p.rank != 1).collect();
    // Watchdog well below the 60 s timeout: a survivor still waiting then would be a hang.
    let outcomes = wait_exit(&mut survivors, Duration::from_secs(30));
    for o in &outcomes {
        assert!(o.status.success(), "rank {} failed: {:?}", o.rank, o.lines);
        assert_eq!(
            o.line("error ").as_deref(),
            Some("PeerDead 1"),
            "rank {}: {:?}",
            o.rank,
            o.lines
        );
        let message = o.line("message ").unwrap();
        assert!(
            message.starts_with("rank 1 died (its iceoryx2 node is dead) during the "),
            "{message}"
        );
        println!(
            "rank {} noticed after {} ms: {message}",
            o.rank,
            o.line("detected_after_ms ").unwrap()
        );
    }

    assert!(
        !shm_files(&job).is_empty(),
        "the killed rank should have left shared memory behind"
    );
    let report = cleanup_job(&job).unwrap();
    assert_eq!(report.dead_nodes, 1, "{report:?}");
    assert_eq!(shm_files(&job), Vec::<String>::new());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_stopped_rank_is_reported_as_a_timeout() {
    let job = unique_job("stop");
    let dir = scratch_dir(&job);
    let params = [("timeout_ms", "1500".to_string())];
    let mut procs: Vec<_> = (0..2)
        .map(|r| spawn_rank("loop", &job, r, 2, &params, &dir))
        .collect();
    wait_for_line(&mut procs, "ready", Duration::from_secs(60));

    let pid = procs[1].child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-STOP", &pid])
            .status()
            .unwrap()
            .success()
    );
    let outcome = wait_exit(&mut procs[..1], Duration::from_secs(30)).remove(0);
    // While rank 1 is stopped its node is alive, so cleanup must refuse.
    let refused = cleanup_job(&job).unwrap_err();
    assert!(
        refused.to_string().contains(&format!("{job}-r1")),
        "{refused}"
    );
    kill_all(&mut procs);

    assert!(outcome.status.success(), "{:?}", outcome.lines);
    assert_eq!(
        outcome.line("error ").as_deref(),
        Some("Timeout 1"),
        "{:?}",
        outcome.lines
    );
    let message = outcome.line("message ").unwrap();
    assert!(message.starts_with("rank 0 waited "), "{message}");
    assert!(message.contains("for rank(s) 1 during the "), "{message}");
    println!(
        "rank 0 gave up after {} ms: {message}",
        outcome.line("detected_after_ms ").unwrap()
    );

    cleanup_job(&job).unwrap();
    assert_eq!(shm_files(&job), Vec::<String>::new());
    std::fs::remove_dir_all(&dir).ok();
}
