//! `momad train --launcher mpi` on one machine: `mpirun` (OpenMPI over TCP on loopback) starts
//! one agent per simulated host, each with its own shared-memory job, its own workers and its
//! bridges to the others (`docs/multi_host.md`). Needs the `mpi` feature and OpenMPI; run by
//! `scripts/test-backends.sh`.
//!
//! - 2 hosts × 1 worker give the parameters of 1 host × 2 workers bit for bit (with one worker
//!   per host the host-order sum is the single host's rank-order sum);
//! - 2 hosts × 2 workers match 1 host × 4 within the data-parallel tolerance (the same values
//!   added in another association);
//! - a worker killed with SIGKILL on host 1 stops every host, naming host and rank, with no
//!   process left; `--resume` on both hosts then finishes the run with the parameters of an
//!   uninterrupted single-host run;
//! - `scripts/mpi-train.sh --restarts 1` restarts every host from the shared checkpoint after a
//!   killed worker and ends with the uninterrupted run's parameters;
//! - a worker hung on host 1 stops every host, host 1 naming it (the other host's workers wait
//!   in the collective, and their coordinator gives it twice the step timeout to do so);
//! - an agent stopped with SIGSTOP on host 1 (alive, silent): host 0, whose workers wait in the
//!   collective, ends the job after twice the step timeout;
//! - an agent killed with SIGKILL ends the job (OpenMPI stops the other agents) with no worker
//!   left on either host;
//! - hosts started with different configs are refused before anything is written.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::util::*;

/// `mpirun` with the flags that run on one machine as root or not: TCP on loopback, more
/// processes than cores allowed.
fn mpirun() -> Command {
    let mut cmd = Command::new("mpirun");
    cmd.args([
        "--allow-run-as-root",
        "--oversubscribe",
        "--mca",
        "btl",
        "self,tcp",
    ])
    .current_dir(root())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    cmd
}

/// `momad train --launcher mpi …` as every one of `hosts` MPI processes.
fn train_on_hosts(hosts: usize, run_dir: &Path, extra: &[&str]) -> Command {
    let mut cmd = mpirun();
    cmd.args(["-np", &hosts.to_string()])
        .arg(momad())
        .args(train_args(run_dir, extra))
        .args(["--launcher", "mpi"]);
    cmd
}

fn output(cmd: &mut Command, what: &str) -> Output {
    let child = cmd
        .spawn()
        .expect("cannot start mpirun (install openmpi-bin)");
    wait_with_watchdog(child, Duration::from_secs(300), what)
}

fn host1_worker_pids(run_dir: &Path) -> Vec<u32> {
    std::fs::read_to_string(run_dir.join("logs/host-1-events.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|e| e["event"] == "spawned")
        .flat_map(|e| {
            e["pids"]
                .as_array()
                .map(|a| a.iter().filter_map(|p| p.as_u64()).collect::<Vec<_>>())
                .unwrap_or_default()
        })
        .map(|p| p as u32)
        .collect()
}

/// Starts `momad train --launcher mpi` on 2 hosts and waits for 3 steps; the `mpirun` child and
/// the worker pids of host 0 then host 1.
fn running_on_two_hosts(multi: &Path, steps: &[&str]) -> (std::process::Child, Vec<u32>) {
    let child = train_on_hosts(2, multi, steps)
        .spawn()
        .expect("cannot start mpirun (install openmpi-bin)");
    assert!(
        wait_for(Duration::from_secs(120), || metrics(multi).len() >= 3),
        "the 2-host run made no progress"
    );
    let workers = latest_spawn(multi)
        .expect("host 0 spawned no worker")
        .1
        .into_iter()
        .chain(host1_worker_pids(multi))
        .collect();
    (child, workers)
}

#[test]
fn two_hosts_of_one_worker_give_one_host_of_two_bit_for_bit() {
    let _g = heavy();
    let single = tmp_dir("mpi-single-ws2");
    let multi = tmp_dir("mpi-2x1");
    let steps = ["--set", "train.steps=6", "--world-size", "2"];
    assert_success(&train(&single, &steps), "one host × 2");
    let out = output(&mut train_on_hosts(2, &multi, &steps), "2 hosts × 1");
    assert_success(&out, "2 hosts × 1");
    assert_eq!(
        final_weights(&single),
        final_weights(&multi),
        "2 hosts × 1 worker must give the bytes of 1 host × 2 workers"
    );
    // Host 0 alone records the steps; host 1 keeps its own events.
    assert_eq!(metrics(&multi).len(), 6);
    assert!(multi.join("logs/host-1-events.jsonl").exists());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        stdout.matches("trained 6 steps").count(),
        1,
        "one summary line (host 0's): {stdout}"
    );
}

#[test]
fn two_hosts_of_two_workers_match_one_host_of_four() {
    let _g = heavy();
    let single = tmp_dir("mpi-single-ws4");
    let multi = tmp_dir("mpi-2x2");
    let steps = ["--set", "train.steps=4", "--world-size", "4"];
    assert_success(&train(&single, &steps), "one host × 4");
    let out = output(&mut train_on_hosts(2, &multi, &steps), "2 hosts × 2");
    assert_success(&out, "2 hosts × 2");
    assert_data_parallel_equivalent(&single, &multi, 4);
}

#[test]
fn a_worker_killed_on_one_host_stops_every_host_and_resume_finishes_the_run() {
    let _g = heavy();
    let reference = tmp_dir("mpi-kill-ref");
    let multi = tmp_dir("mpi-kill");
    let steps = [
        "--set",
        "train.steps=30",
        "--set",
        "train.checkpoint_every=4",
        "--world-size",
        "2",
    ];
    assert_success(&train(&reference, &steps), "uninterrupted reference");
    let child = train_on_hosts(2, &multi, &steps)
        .spawn()
        .expect("cannot start mpirun (install openmpi-bin)");
    assert!(
        wait_for(Duration::from_secs(120), || metrics(&multi).len() >= 6),
        "the 2-host run made no progress"
    );
    let host0 = latest_spawn(&multi).expect("host 0 spawned no worker").1;
    let host1 = host1_worker_pids(&multi);
    assert_eq!((host0.len(), host1.len()), (1, 1));
    kill(host1[0], "KILL");
    let killed_at = Instant::now();
    let out = wait_with_watchdog(child, Duration::from_secs(120), "2 hosts, worker killed");
    let stopped_s = killed_at.elapsed().as_secs_f64();
    let err = stderr(&out);
    assert!(!out.status.success(), "the job must fail: {err}");
    assert!(
        err.contains("host 1 of 2") && err.contains("rank 1 died"),
        "the error names host and rank: {err}"
    );
    // Informational (no wall-clock assertion): how long the whole job took to stop.
    eprintln!("2-host job stopped {stopped_s:.1} s after the kill");
    assert!(
        wait_for(Duration::from_secs(20), || host0
            .iter()
            .chain(&host1)
            .all(|p| !alive(*p))),
        "a worker outlived the job"
    );
    let resume = ["--launcher", "mpi", "--resume"];
    let mut cmd = mpirun();
    cmd.args(["-np", "2"])
        .arg(momad())
        .arg("train")
        .args(resume)
        .arg(&multi)
        .arg("--no-progress");
    assert_success(&output(&mut cmd, "resume on 2 hosts"), "resume on 2 hosts");
    assert_eq!(
        final_weights(&reference),
        final_weights(&multi),
        "killed and resumed on 2 hosts × 1 must end with the uninterrupted run's parameters"
    );
}

#[test]
fn hosts_with_different_configs_are_refused_naming_the_host() {
    let _g = heavy();
    let dir = tmp_dir("mpi-mismatch");
    let run_dir = dir.join("run");
    let args = train_args(&run_dir, &["--launcher", "mpi"]);
    let mut cmd = mpirun();
    cmd.args(["-np", "1"])
        .arg(momad())
        .args(&args)
        .arg(":")
        .args(["-np", "1"])
        .arg(momad())
        .args(&args)
        .args(["--set", "train.lr=2e-3"]);
    let out = output(&mut cmd, "mismatched hosts");
    let err = stderr(&out);
    assert!(!out.status.success());
    assert!(
        err.contains("resolved config of host(s) [1] differs from host 0's"),
        "{err}"
    );
    assert!(!run_dir.exists(), "nothing may be written on a mismatch");
}

#[test]
fn an_agent_killed_on_one_host_ends_the_job_with_no_process_left() {
    let _g = heavy();
    let multi = tmp_dir("mpi-agent-kill");
    let steps = ["--set", "train.steps=300", "--world-size", "2"];
    let (child, workers) = running_on_two_hosts(&multi, &steps);
    // Host 1's agent: the parent of its worker.
    kill(parent_pid(workers[1]), "KILL");
    let out = wait_with_watchdog(child, Duration::from_secs(120), "2 hosts, agent killed");
    assert!(!out.status.success(), "the job must fail");
    assert!(
        wait_for(Duration::from_secs(20), || workers
            .iter()
            .all(|p| !alive(*p))),
        "a worker outlived its agent's job"
    );
}

#[test]
fn the_restart_script_resumes_every_host_after_a_killed_worker() {
    let _g = heavy();
    let reference = tmp_dir("mpi-script-ref");
    let multi = tmp_dir("mpi-script");
    let steps = [
        "--set",
        "train.steps=30",
        "--set",
        "train.checkpoint_every=4",
        "--world-size",
        "2",
    ];
    assert_success(&train(&reference, &steps), "uninterrupted reference");
    let mut cmd = Command::new("bash");
    cmd.arg(root().join("scripts/mpi-train.sh"))
        .args(["--restarts", "1", "--momad"])
        .arg(momad())
        .args([
            "--allow-run-as-root",
            "--oversubscribe",
            "--mca",
            "btl",
            "self,tcp",
            "-np",
            "2",
            "--",
        ])
        // `train_args` starts with the subcommand, which the script adds itself.
        .args(&train_args(&multi, &steps)[1..])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let child = cmd.spawn().expect("cannot run scripts/mpi-train.sh");
    assert!(
        wait_for(Duration::from_secs(120), || metrics(&multi).len() >= 6),
        "the 2-host run made no progress"
    );
    kill(host1_worker_pids(&multi)[0], "KILL");
    let out = wait_with_watchdog(child, Duration::from_secs(300), "mpi-train.sh");
    assert_success(&out, "mpi-train.sh with one restart");
    assert!(
        stderr(&out).contains("restarting every host from"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        final_weights(&reference),
        final_weights(&multi),
        "restarted on every host from the shared checkpoint, the run must end with the \
         uninterrupted run's parameters"
    );
}

#[test]
fn a_hung_worker_on_one_host_stops_every_host_naming_it() {
    let _g = heavy();
    let multi = tmp_dir("mpi-hang");
    let steps = [
        "--set",
        "train.steps=100",
        "--set",
        "comm.step_timeout_s=6",
        "--world-size",
        "2",
    ];
    // The worker's test hook: global rank 1 (host 1's) hangs inside step 5.
    let mut cmd = train_on_hosts(2, &multi, &steps);
    // (mpirun's processes on this machine inherit its environment.)
    cmd.env("MOMAD_INJECT_HANG", "5:1");
    let out = output(&mut cmd, "2 hosts, rank 1 hung");
    let err = stderr(&out);
    assert!(!out.status.success());
    assert!(
        err.contains("host 1 of 2: no step finished")
            && err.contains("rank 1 is computing in step 5"),
        "host 1 names its hung rank: {err}"
    );
    let workers: Vec<u32> = latest_spawn(&multi)
        .expect("host 0 spawned no worker")
        .1
        .into_iter()
        .chain(host1_worker_pids(&multi))
        .collect();
    assert!(
        wait_for(Duration::from_secs(20), || workers
            .iter()
            .all(|p| !alive(*p))),
        "a worker outlived the job"
    );
}

#[test]
fn a_stopped_agent_on_one_host_ends_the_job_from_the_other_host() {
    let _g = heavy();
    let multi = tmp_dir("mpi-agent-stop");
    let steps = [
        "--set",
        "train.steps=300",
        "--set",
        "comm.step_timeout_s=6",
        "--world-size",
        "2",
    ];
    let (child, workers) = running_on_two_hosts(&multi, &steps);
    // Host 1's agent stops answering (SIGSTOP: alive, but neither supervising nor bridging).
    kill(parent_pid(workers[1]), "STOP");
    let out = wait_with_watchdog(child, Duration::from_secs(120), "2 hosts, agent stopped");
    let err = stderr(&out);
    assert!(!out.status.success(), "the job must fail: {err}");
    assert!(
        err.contains("host 0 of 2: no step finished") && err.contains("rank 0 is waiting"),
        "host 0 reports that it waits for another host: {err}"
    );
    assert!(
        wait_for(Duration::from_secs(20), || workers
            .iter()
            .all(|p| !alive(*p))),
        "a worker outlived the job"
    );
}

/// The parent of process `pid` (from `/proc/PID/stat`).
fn parent_pid(pid: u32) -> u32 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    stat.rsplit(") ")
        .next()
        .and_then(|rest| rest.split_whitespace().nth(1))
        .and_then(|p| p.parse().ok())
        .expect("parent pid")
}
