//! Job isolation and cleanup across processes: two jobs with different ids run side by side, a
//! second job with a running job's id fails loudly without disturbing it, a crashed job is
//! restarted under the same id, and every job's `/dev/shm` files go away.

mod collective_support;

use std::path::PathBuf;
use std::time::Duration;

use collective_support::{
    assert_all_ok, rank_main, scratch_dir, shm_files, spawn_rank, unique_job, wait_exit,
    wait_for_line,
};
use momad_worker::collective::{cleanup_job, cleanup_stale_jobs, default_runtime_dir};

/// Entry point of the rank processes spawned by the tests in this file.
#[test]
#[ignore = "entry point of the rank processes that the other tests spawn"]
fn rank_entry() {
    rank_main();
}

#[test]
fn two_jobs_with_different_ids_run_side_by_side() {
    let jobs = [unique_job("sidea"), unique_job("sideb")];
    let mut procs = Vec::new();
    for (seed, job) in jobs.iter().enumerate() {
        let dir = scratch_dir(job);
        // Different seeds: a rank that received the other job's data would fail its check.
        let params = [
            ("sizes", "4099,65543".to_string()),
            ("steps", "6".to_string()),
            ("seed", (seed + 100).to_string()),
        ];
        for rank in 0..2 {
            procs.push(spawn_rank("exact", job, rank, 2, &params, &dir));
        }
    }
    let outcomes = wait_exit(&mut procs, Duration::from_secs(120));
    assert_all_ok(&procs, &outcomes);
    // Same job, same bits; different jobs, different data.
    let hashes = |i: usize| {
        outcomes[i]
            .lines
            .iter()
            .filter(|l| l.starts_with("hash "))
            .cloned()
            .collect::<Vec<_>>()
    };
    assert_eq!(hashes(0), hashes(1));
    assert_eq!(hashes(2), hashes(3));
    assert_ne!(hashes(0), hashes(2));
    for job in &jobs {
        for size in 0..2 {
            let size_job = format!("{job}-s{size}");
            cleanup_job(&size_job).unwrap();
            assert_eq!(shm_files(&size_job), Vec::<String>::new());
            assert!(!default_runtime_dir().join(&size_job).exists());
        }
        std::fs::remove_dir_all(scratch_dir(job)).ok();
    }
}

#[test]
fn a_second_job_with_the_same_id_fails_loudly_and_the_first_carries_on() {
    let job = unique_job("same");
    let dir = scratch_dir(&job);
    let stop = dir.join("stop");
    let params = [
        ("stop", stop.display().to_string()),
        ("timeout_ms", "20000".to_string()),
    ];
    let mut first: Vec<_> = (0..2)
        .map(|r| spawn_rank("loop", &job, r, 2, &params, &dir))
        .collect();
    wait_for_line(&mut first, "ready", Duration::from_secs(60));

    let intruder_dir = dir.join("intruder");
    std::fs::create_dir_all(&intruder_dir).unwrap();
    let mut intruders: Vec<_> = (0..2)
        .map(|r| {
            spawn_rank(
                "join",
                &job,
                r,
                2,
                &[("connect_timeout_ms", "5000".to_string())],
                &intruder_dir,
            )
        })
        .collect();
    let outcomes = wait_exit(&mut intruders, Duration::from_secs(60));
    for o in &outcomes {
        assert_eq!(
            o.line("error ").as_deref(),
            Some("JobInUse "),
            "intruder rank {}: {:?}",
            o.rank,
            o.lines
        );
        let message = o.line("message ").unwrap();
        assert!(
            message.contains("is already in use by other processes"),
            "{message}"
        );
        assert!(
            message.contains("another job with the same id"),
            "{message}"
        );
    }

    std::fs::write(&stop, b"").unwrap();
    let outcomes = wait_exit(&mut first, Duration::from_secs(60));
    assert_all_ok(&first, &outcomes);
    let stopped: Vec<String> = outcomes
        .iter()
        .map(|o| o.line("stopped ").unwrap())
        .collect();
    assert_eq!(stopped[0], stopped[1], "both ranks stop at the same step");

    cleanup_job(&job).unwrap();
    assert_eq!(shm_files(&job), Vec::<String>::new());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_crashed_job_restarts_under_its_id_and_stale_jobs_are_swept() {
    // Its own runtime directory, so the sweep cannot touch the other tests' jobs.
    let runtime = PathBuf::from(format!("/tmp/momad-ct-{}", std::process::id()));
    let job = unique_job("crash");
    let dir = scratch_dir(&job);
    let runtime_param = ("runtime_dir", runtime.display().to_string());
    let crash = |phase: &str| {
        let phase_dir = dir.join(phase);
        std::fs::create_dir_all(&phase_dir).unwrap();
        let mut ranks: Vec<_> = (0..2)
            .map(|r| {
                spawn_rank(
                    "loop",
                    &job,
                    r,
                    2,
                    std::slice::from_ref(&runtime_param),
                    &phase_dir,
                )
            })
            .collect();
        wait_for_line(&mut ranks, "ready", Duration::from_secs(60));
        for p in &mut ranks {
            p.child.kill().unwrap();
            p.child.wait().unwrap();
        }
        assert!(
            !shm_files(&job).is_empty(),
            "a crashed job leaves shared memory behind"
        );
    };

    crash("first-crash");
    // Same id again, no manual cleanup: iceoryx2 removes the dead nodes when the new ones start.
    let restart_dir = dir.join("restart");
    std::fs::create_dir_all(&restart_dir).unwrap();
    let stop = ("stop", restart_dir.join("stop").display().to_string());
    let mut restarted: Vec<_> = (0..2)
        .map(|r| {
            spawn_rank(
                "loop",
                &job,
                r,
                2,
                &[runtime_param.clone(), stop.clone()],
                &restart_dir,
            )
        })
        .collect();
    wait_for_line(&mut restarted, "ready", Duration::from_secs(60));
    std::fs::write(restart_dir.join("stop"), b"").unwrap();
    let outcomes = wait_exit(&mut restarted, Duration::from_secs(60));
    assert_all_ok(&restarted, &outcomes);

    // Crash it again; this time the start-up sweep removes it.
    crash("second-crash");
    let swept = cleanup_stale_jobs(&runtime, Duration::ZERO).unwrap();
    assert_eq!(swept, vec![job.clone()]);
    assert_eq!(shm_files(&job), Vec::<String>::new());
    assert!(!runtime.join(&job).exists());

    std::fs::remove_dir_all(&runtime).ok();
    std::fs::remove_dir_all(&dir).ok();
}
