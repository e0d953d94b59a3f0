//! `huge status runs/NAME`: the live actors, their rates, versions and restarts.

use anyhow::Result;
use huge_runtime::status::{now_unix, rate, read_actor_statuses};
use huge_runtime::{ActorStatus, RolloutStatus, RunDir, SupervisorStatus};
use std::fmt::Write;
use std::path::Path;
use std::time::Duration;

/// Reads the status files twice, `interval` apart, and renders one line per actor.
pub fn render_status(run_dir: &Path, interval: Duration) -> Result<String> {
    let run = RunDir::at(run_dir);
    let before = read_actor_statuses(&run);
    std::thread::sleep(interval);
    let after = read_actor_statuses(&run);
    let supervisor = SupervisorStatus::read(&run).ok();
    if after.is_empty() {
        anyhow::bail!(
            "{} has no actor status files: is it a multi-process run directory?",
            run_dir.display()
        );
    }
    let mut out = String::new();
    if let Some(s) = &supervisor {
        let age = now_unix() - s.heartbeat_unix;
        let _ = writeln!(
            out,
            "supervisor pid {} ({})",
            s.pid,
            if age < 5.0 {
                "alive".to_owned()
            } else {
                format!("silent for {age:.0} s")
            }
        );
    }
    let _ = writeln!(
        out,
        "{:<11} {:>7} {:>7} {:>10} {:>10} {:>9} {:>8} {:>8} {:>8} {:>8} {:>9}",
        "actor",
        "pid",
        "state",
        "steps/s",
        "updates/s",
        "labels/s",
        "policy",
        "restarts",
        "dropped",
        "refused",
        "peak MiB"
    );
    let policy_now = after
        .values()
        .filter_map(ActorStatus::policy_version)
        .max()
        .unwrap_or(0);
    for (name, now) in &after {
        let then = before.get(name).unwrap_or(now);
        let fmt_rate = |counter: fn(&ActorStatus) -> Option<u64>| {
            rate(then, now, counter)
                .map(|r| format!("{r:.1}"))
                .unwrap_or_else(|| "-".into())
        };
        let (state, restarts) = supervisor
            .as_ref()
            .and_then(|s| s.actors.iter().find(|a| &a.name == name))
            .map(|a| (a.state.clone(), a.restarts.to_string()))
            .unwrap_or_else(|| {
                (
                    if now_unix() - now.header.heartbeat_unix < 5.0 {
                        "alive".into()
                    } else {
                        "silent".into()
                    },
                    "-".into(),
                )
            });
        let lag = now
            .policy_version()
            .map(|v| format!("lag {}", policy_now.saturating_sub(v)))
            .unwrap_or_else(|| "-".into());
        let dropped = now.dropped();
        // Peak resident memory (VmHWM), as the actor last reported it.
        let peak = now
            .header
            .memory
            .map(|m| format!("{:.0}", m.peak_bytes as f64 / (1024.0 * 1024.0)))
            .unwrap_or_else(|| "-".into());
        let _ = writeln!(
            out,
            "{:<11} {:>7} {:>7} {:>10} {:>10} {:>9} {:>8} {:>8} {:>8} {:>8} {:>9}",
            name,
            now.header.pid,
            state,
            fmt_rate(ActorStatus::env_steps),
            fmt_rate(ActorStatus::updates),
            fmt_rate(ActorStatus::labels),
            lag,
            restarts,
            dropped,
            now.refused(),
            peak
        );
    }
    let queues: Vec<String> = after.values().flat_map(queue_depths).collect();
    if !queues.is_empty() {
        let _ = writeln!(out, "queues: {}", queues.join(", "));
    }
    if let Some(line) = after
        .get("rollout-0")
        .and_then(ActorStatus::rollout)
        .and_then(progress_line)
    {
        let _ = writeln!(out, "{line}");
    }
    Ok(out)
}

/// Where the search stands, by the benchmark's oracle: the last evaluation, the state the
/// commanded frontier goal came from, where the policy's go phase toward such goals ends, and
/// the closest any training state came to the goal. A frontier far ahead of the evaluations
/// says exploration works and the policy lags; a go phase that ends at the frontier while the
/// evaluations do not says the policy reaches the goals it trains toward but not the task's.
fn progress_line(rollout: &RolloutStatus) -> Option<String> {
    let eval = rollout.eval_distance?;
    let mut line = format!(
        "oracle distance to the goal: last eval {eval:.3} (success {:.2})",
        rollout.eval_success.unwrap_or(f64::NAN)
    );
    if let Some(d) = rollout.frontier_goal_distance {
        let _ = write!(line, ", frontier goal {d:.3}");
    }
    if let Some(d) = rollout.go_end_distance {
        let _ = write!(line, ", go phase ends at {d:.3}");
    }
    if let Some(d) = rollout.best_explored_distance {
        let _ = write!(line, ", best explored {d:.3}");
    }
    Some(line)
}

fn queue_depths(s: &ActorStatus) -> Vec<String> {
    s.queues()
        .into_iter()
        .map(|(name, depth)| format!("{} {name}={depth}", s.header.name))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_progress_line_shows_the_frontier_beside_the_last_eval() {
        let line = progress_line(&RolloutStatus {
            eval_distance: Some(11.5),
            eval_success: Some(0.0),
            frontier_goal_distance: Some(2.25),
            go_end_distance: Some(2.5),
            best_explored_distance: Some(1.99),
            ..Default::default()
        })
        .unwrap();
        assert_eq!(
            line,
            "oracle distance to the goal: last eval 11.500 (success 0.00), \
             frontier goal 2.250, go phase ends at 2.500, best explored 1.990"
        );
    }

    #[test]
    fn there_is_no_progress_line_before_the_first_eval() {
        assert_eq!(progress_line(&RolloutStatus::default()), None);
        let line = progress_line(&RolloutStatus {
            eval_distance: Some(3.0),
            ..Default::default()
        })
        .unwrap();
        assert!(!line.contains("frontier"), "{line}");
    }
}
