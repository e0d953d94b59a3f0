//! Entry points of processes that join a running job: the actors the supervisor starts, and
//! labellers people attach by hand.

use crate::actor_runtime::ActorRuntime;
use crate::roles;
use anyhow::{bail, Result};
use huge_config::RunConfig;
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

/// `huge actor ROLE --run-dir DIR --index I --parent PID`.
pub fn run_actor(role: &str, run_dir: &Path, index: usize, parent: u32) -> Result<()> {
    init_actor_logging();
    let config = RunConfig::load(&run_dir.join("config.toml"), &[])?;
    let name = match role {
        "rollout" => format!("rollout-{index}"),
        "learner" | "selector" | "labeller" => role.to_owned(),
        other => {
            bail!("unknown actor role `{other}`: expected rollout, learner, selector or labeller")
        }
    };
    let mut rt = ActorRuntime::start(
        run_dir.to_owned(),
        &name,
        role,
        parent,
        config.pipeline.heartbeat_s,
    )?;
    tracing::info!(actor = name, pid = std::process::id(), "started");
    let result = match role {
        "rollout" => roles::run_rollout(&config, run_dir, index, &mut rt),
        "learner" => roles::run_learner(&config, run_dir, &mut rt),
        "selector" => roles::run_selector(&config, run_dir, &mut rt),
        _ => roles::run_labeller(
            &config,
            run_dir,
            "labeller",
            config.seed ^ 0x4c4142,
            &mut rt,
        ),
    };
    match &result {
        Ok(()) => tracing::info!(actor = name, "stopped"),
        Err(e) => tracing::error!(actor = name, "failed: {e:#}"),
    }
    result
}

/// `huge label --run DIR`: a synthetic labeller that attaches to a running job and leaves
/// again (Ctrl-C, `--max-labels`, or the job's end).
pub fn attach_labeller(run_dir: &Path, name: &str, max_labels: Option<u64>) -> Result<()> {
    init_actor_logging();
    let config = RunConfig::load(&run_dir.join("config.toml"), &[])?;
    let actor = format!("labeller-{name}");
    let mut rt = ActorRuntime::attach(
        run_dir.to_owned(),
        &actor,
        "labeller",
        config.pipeline.heartbeat_s,
        max_labels,
    )?;
    eprintln!("labeller {actor} attached to {}", run_dir.display());
    let seed = config.seed
        ^ name
            .bytes()
            .fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64));
    roles::run_labeller(&config, run_dir, &actor, seed, &mut rt)?;
    eprintln!(
        "labeller {actor} detached after {} labels",
        rt.status.counters.get("labels").copied().unwrap_or(0)
    );
    Ok(())
}
