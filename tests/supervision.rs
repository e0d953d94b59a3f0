//! Faults of supervision and of the files a run keeps, each injected into a real multi-process
//! run of the `huge` binary (docs/RELIABILITY.md lists them all, with what each costs).

mod common;

use common::*;
use huge_runtime::status::read_actor_statuses;
use huge_runtime::{RunDir, SupervisorStatus};
use std::path::Path;
use std::time::{Duration, Instant};

/// The pids of the supervisor's actors right now, by name.
fn actor_pids(dir: &Path) -> Vec<(String, u32)> {
    SupervisorStatus::read(&RunDir::at(dir))
        .map(|s| {
            s.actors
                .into_iter()
                .filter(|a| a.pid != 0)
                .map(|a| (a.name, a.pid))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn every_actor_is_gone_within_two_seconds_of_a_kill_9_of_its_supervisor() {
    // Regression: the parent-death signal started a graceful stop with no bound; a learner in
    // the middle of a long chunk of updates took 8.6 s to go (once over 10 s). Here a chunk
    // takes seconds: 1,000 updates of a 512x512 network between heartbeats.
    let (_t, dir) = tempdir();
    let mut run = start_run(
        &dir,
        &[
            "run.timesteps=1000000",
            "run.stop_on_success=false",
            "learner.hidden=[512, 512]",
            "learner.updates_per_episode=400",
            "pipeline.snapshot_every_updates=1000",
            "pipeline.hung_after_s=60",
        ],
    );
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(120),
        "the learner's first chunk of updates",
        || {
            read_actor_statuses(&RunDir::at(&dir)).len() >= 4
                && counter(&dir, "learner", "updates") >= 1000
        },
    );
    let pids = actor_pids(&dir);
    assert!(pids.len() >= 4, "{pids:?}");
    kill9(run.id());
    let killed = Instant::now();
    run.wait().unwrap();
    // Polls /proc: a process that is gone, or a zombie nobody has reaped yet, has exited.
    while pids.iter().any(|(_, pid)| alive(*pid)) && killed.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let took = killed.elapsed();
    let left: Vec<_> = pids.iter().filter(|(_, pid)| alive(*pid)).collect();
    eprintln!("every actor gone {took:?} after the supervisor's kill -9");
    assert!(left.is_empty(), "still running after {took:?}: {left:?}");
    assert!(
        took < Duration::from_secs(2),
        "the actors took {took:?} to go"
    );
}
