//! `huge actor ROLE --run-dir DIR --index I --parent PID`: the entry point of the processes a
//! supervisor starts. Each role's loop lives in its own crate; this only picks it.

use anyhow::{bail, Result};
use huge_runtime::{
    ActorRuntime, LabellerStatus, LearnerStatus, RolloutStatus, RunDir, SelectorStatus,
};
use std::path::Path;

fn init_actor_logging() {
    // stderr is the actor's log file (the supervisor redirects it there).
    let filter =
        tracing_subscriber::EnvFilter::try_from_env("HUGE_LOG").unwrap_or_else(|_| "info".into());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(false)
        .with_writer(std::io::stderr)
        .try_init();
}

pub fn run_actor(role: &str, run_dir: &Path, index: usize, parent: u32) -> Result<()> {
    init_actor_logging();
    let run = RunDir::at(run_dir);
    let config = run.read_config(&[])?;
    let beat = config.pipeline.heartbeat_s;
    let name = match role {
        "rollout" => format!("rollout-{index}"),
        "learner" | "selector" | "labeller" => role.to_owned(),
        "web" => huge_supervisor::pipeline::WEB_LABELLER.to_owned(),
        other => {
            bail!(
                "unknown actor role `{other}`: expected rollout, learner, selector, labeller or web"
            )
        }
    };
    tracing::info!(actor = name, pid = std::process::id(), "started");
    let result = match role {
        "rollout" => {
            let mut rt = ActorRuntime::<RolloutStatus>::start(&run, &name, parent, beat)?;
            huge_rollout::process::run(&config, index as u32, &mut rt)
        }
        "learner" => {
            let mut rt = ActorRuntime::<LearnerStatus>::start(&run, &name, parent, beat)?;
            huge_learner::process::run(&config, &mut rt)
        }
        "selector" => {
            let mut rt = ActorRuntime::<SelectorStatus>::start(&run, &name, parent, beat)?;
            huge_selector::process::run(&config, &mut rt)
        }
        "web" => {
            huge_runtime::exit_with_parent(parent);
            let key =
                std::env::var(huge_supervisor::pipeline::WEB_OPERATOR_KEY_ENV).map_err(|_| {
                    anyhow::anyhow!("the supervisor gave the web labeller no operator key")
                })?;
            huge_web::serve_supervised(run_dir, &name, key)
        }
        _ => {
            let mut rt = ActorRuntime::<LabellerStatus>::start(&run, &name, parent, beat)?;
            huge_labeller::process::run_supervised(&config, &mut rt)
        }
    };
    match &result {
        Ok(()) => tracing::info!(actor = name, "stopped"),
        Err(e) => tracing::error!(actor = name, "failed: {e:#}"),
    }
    result
}
