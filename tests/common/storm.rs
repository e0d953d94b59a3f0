//! The storm of faults that the chaos test (tests/supervision.rs) and the storm bench
//! (`./huge bench --e2e -- --storm`) strike a run with: 16 kill -9 and 4 SIGSTOP, one every
//! 0.75 s, on a fixed pseudo-random walk over the actors so that a failure can be replayed.
#![allow(dead_code)] // each including target uses its own part

use std::time::Duration;

/// Restart policies loose enough for 20 faults in 15 s (the shipped ones fail a run whose
/// actor dies a sixth time in a minute) and a 2 s hang check for the stopped actors.
pub const POLICIES: &[&str] = &[
    "pipeline.rollout_restart={ when = \"on_failure\", max_restarts = 20, window_s = 60.0, backoff_s = 0.05 }",
    "pipeline.learner_restart={ when = \"on_failure\", max_restarts = 20, window_s = 60.0, backoff_s = 0.05 }",
    "pipeline.selector_restart={ when = \"on_failure\", max_restarts = 20, window_s = 60.0, backoff_s = 0.05 }",
    "pipeline.labeller_restart={ when = \"on_failure\", max_restarts = 20, window_s = 60.0, backoff_s = 0.05 }",
    "pipeline.hung_after_s=2",
    // The storm lasts 15 s: at the shipped 30 s every killed learner would start from nothing.
    // Scaled with the storm, it loses at most 2 s of updates.
    "pipeline.checkpoint_every_s=2",
];

/// The actors a storm picks from (by their status file's name).
pub const VICTIMS: [&str; 4] = ["rollout-0", "learner", "selector", "labeller"];

/// Strikes up to `faults` faults while `running()` holds (asked before each): each a victim
/// from the walk, its pid from `pid_of` (its status file). An actor whose predecessor took a
/// fault and that has not come back yet is waited for, not struck twice. Returns each fault's
/// victim and pid.
pub fn strike(
    faults: usize,
    mut pid_of: impl FnMut(&str) -> Option<u32>,
    mut running: impl FnMut() -> bool,
) -> Vec<(&'static str, u32)> {
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut hit: Vec<(&'static str, u32)> = Vec::new();
    while running() && hit.len() < faults {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let victim = VICTIMS[(state % 4) as usize];
        let fresh = pid_of(victim)
            .filter(|pid| !hit.iter().any(|(_, p)| p == pid) && huge_ipc::process_alive(*pid));
        let Some(pid) = fresh else {
            std::thread::sleep(Duration::from_millis(50));
            continue;
        };
        let signal = if hit.len() % 5 == 4 {
            libc::SIGSTOP
        } else {
            libc::SIGKILL
        };
        // SAFETY: kill(2) on an actor of the run the caller started.
        unsafe { libc::kill(pid as i32, signal) };
        hit.push((victim, pid));
        std::thread::sleep(Duration::from_millis(750));
    }
    hit
}
