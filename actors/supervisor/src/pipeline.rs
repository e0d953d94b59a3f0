//! The multi-process driver: the supervisor's side.
//!
//! It starts one process per actor, watches them (exit, heartbeat), restarts them by their
//! policy, turns each evaluation record of rollout worker 0 into a metrics row, and ends the
//! run when the budget is spent, the task is solved (`run.stop_on_success`) or the user
//! presses Ctrl-C. A stopped or crashed run goes on from where it was (`huge resume`): its
//! actors resume from their status files and checkpoints, its metrics from `metrics.csv`.

use crate::processes::{ActorProgram, ActorSpec, ActorState, Fault, SupervisedChild};
use anyhow::{bail, Context, Result};
use huge_config::{LabelSource, RunConfig};
use huge_ipc::{RunNode, Waiter, WakeSource};
use huge_report::{
    plot_learning_curve, read_metrics, solved_now, MetricsRow, MetricsWriter, Summary, METRICS_FILE,
};
use huge_runtime::status::{now_unix, read_actor_statuses};
use huge_runtime::{ActorStatus, RunDir, SupervisedActor, SupervisorStatus};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub struct PipelineOutcome {
    pub summary: Summary,
    pub rows: Vec<MetricsRow>,
    pub interrupted: bool,
    pub restarts: BTreeMap<String, u32>,
}

/// The name of the web labeller the supervisor starts (its status file, its log).
pub const WEB_LABELLER: &str = "web";

/// The operator key of a web labeller the supervisor starts: in its environment, the same
/// across its restarts (a key the operator holds stays good), never written to disk.
pub const WEB_OPERATOR_KEY_ENV: &str = "HUGE_WEB_OPERATOR_KEY";

/// The actors a config asks for, in start order. `web_key`: the operator key of the web
/// labeller (`pipeline.labels = "web"`).
pub fn actor_specs(
    config: &RunConfig,
    run_dir: &RunDir,
    program: &Arc<ActorProgram>,
    web_key: &str,
) -> Vec<ActorSpec> {
    let parent = std::process::id().to_string();
    let p = &config.pipeline;
    let dir = run_dir.path.to_string_lossy().into_owned();
    let spec =
        |name: String, role: &str, index: usize, restart: &huge_config::RestartPolicy| ActorSpec {
            log: run_dir.log_path(&name),
            program: Arc::clone(program),
            args: vec![
                "actor".into(),
                role.into(),
                "--run-dir".into(),
                dir.clone(),
                "--index".into(),
                index.to_string(),
                "--parent".into(),
                parent.clone(),
            ],
            restart: restart.clone(),
            env: Vec::new(),
            name,
        };
    let mut specs = vec![
        spec("learner".into(), "learner", 0, &p.learner_restart),
        spec("selector".into(), "selector", 0, &p.selector_restart),
    ];
    match p.labels {
        LabelSource::Synthetic => {
            specs.push(spec("labeller".into(), "labeller", 0, &p.labeller_restart))
        }
        LabelSource::Web => {
            let mut web = spec(WEB_LABELLER.into(), "web", 0, &p.labeller_restart);
            web.env
                .push((WEB_OPERATOR_KEY_ENV.into(), web_key.to_owned()));
            specs.push(web);
        }
        LabelSource::People => {}
    }
    for i in 0..p.rollout_workers {
        specs.push(spec(
            format!("rollout-{i}"),
            "rollout",
            i,
            &p.rollout_restart,
        ));
    }
    specs
}

fn web_port(status: &ActorStatus) -> Option<u16> {
    match &status.role {
        huge_runtime::status::RoleStatus::WebLabeller(w) if w.port != 0 => Some(w.port),
        _ => None,
    }
}

/// Tells the operator where the page is and where the labels are (the key is theirs only:
/// on the terminal, not in a log).
fn announce_web_labeller(config: &RunConfig, port: u16, key: &str) {
    let addr = std::net::SocketAddr::new(config.pipeline.web.bind.ip(), port);
    let token = std::env::var("HUGE_LABEL_TOKEN").ok();
    let csv = huge_web::ExportFormat::Csv;
    eprintln!(
        "labelling page: {}",
        huge_web::page_url(addr, None, token.as_deref())
    );
    eprintln!(
        "the labels so far, for you only: {}",
        huge_web::export_url(addr, csv, key, token.as_deref())
    );
}

pub fn run_pipeline(
    config: &RunConfig,
    run_dir: &RunDir,
    stop: &AtomicBool,
) -> Result<PipelineOutcome> {
    let started = Instant::now();
    // Opened first, before anything can replace the file (see ActorProgram).
    let program = ActorProgram::this_process().context("opening the huge binary for the actors")?;
    std::fs::write(run_dir.config_path(), config.to_toml())
        .with_context(|| format!("writing {}", run_dir.config_path().display()))?;
    let _ = std::fs::remove_file(run_dir.stop_file());
    crate::cleanup::cleanup_crashed_runs()
        .context("cleaning resources crashed earlier runs left behind")?;
    let run_id = run_dir.create_run_id()?;
    // Subscribed before any actor starts: no evaluation is published to nobody.
    let node = RunNode::join(&run_id, "supervisor")?;
    let evals = node.eval_subscriber()?;
    let waiter = Waiter::new()?;

    let mut children = Vec::new();
    let web_key = huge_runtime::random_key();
    // The web labeller's port as last announced (a restart on port 0 gets another).
    let mut web_announced: Option<u16> = None;
    for spec in actor_specs(config, run_dir, &program, &web_key) {
        let name = spec.name.clone();
        children
            .push(SupervisedChild::start(spec).with_context(|| format!("starting actor {name}"))?);
    }
    // A resumed run goes on with the rows and the wall time it had.
    let mut rows = earlier_rows(run_dir)?;
    let wall_before = rows.last().map_or(0.0, |r| r.wall_s);
    let mut metrics = MetricsWriter::create(&run_dir.path)?;
    // The run's totals at the latest tick: what the summary reports, also past the last
    // evaluation (a budget spent, a failure, Ctrl-C).
    let mut last_totals = Totals::default();
    let (mut interrupted, mut failure) = (false, None);
    let mut cleanup_due = false;
    let p = &config.pipeline;
    let tick = Duration::from_millis(100);
    let limits = (
        Duration::from_secs_f64(p.hung_after_s),
        Duration::from_secs_f64(p.stalled_after_s),
    );
    'supervise: loop {
        waiter.wait(&[&evals as &dyn WakeSource], tick)?;
        let statuses = read_actor_statuses(run_dir);
        let now = Instant::now();
        for child in children.iter_mut() {
            // A dead actor's ports count as connected until cleaned up (publishers would wait
            // on its full queue): clean up as soon as it is reaped.
            if child.poll()? && child.state != ActorState::Running {
                cleanup_due = true;
            }
            let fault = (child.state == ActorState::Running)
                .then(|| child.fault(statuses.get(&child.spec.name), limits, now))
                .flatten();
            if let Some(fault) = fault {
                match fault {
                    Fault::Hung => tracing::warn!(
                        actor = child.spec.name,
                        "no heartbeat for {} s (or none since its start): killing it as hung",
                        p.hung_after_s
                    ),
                    Fault::Stalled => tracing::warn!(
                        actor = child.spec.name,
                        "it has had work and made no progress for {} s, though it beats: \
                         killing it as stalled",
                        p.stalled_after_s
                    ),
                }
                child.kill_as_failed();
            }
            if child.state == ActorState::Failed && failure.is_none() {
                failure = Some(format!(
                    "actor {} failed ({:?}) more often than its restart policy allows; see {}",
                    child.spec.name,
                    child.last_exit,
                    child.spec.log.display()
                ));
            }
        }
        // A cleanup that fails mid-run (a node half made or half removed as it is listed) is
        // retried at the next tick; the run goes on, the way it does when an actor dies.
        if cleanup_due {
            match huge_ipc::cleanup_stale(&run_id) {
                Ok(_) => cleanup_due = false,
                Err(e) => tracing::warn!("cleaning up after a dead actor failed, will retry: {e}"),
            }
        }
        write_supervisor_status(run_dir, &children)?;
        let web_now = statuses.get(WEB_LABELLER).and_then(web_port);
        if web_now.is_some() && web_now != web_announced {
            announce_web_labeller(config, web_now.unwrap_or_default(), &web_key);
            web_announced = web_now;
        }

        // Metrics: each evaluation record becomes a row with the run's totals.
        let totals = Totals::of(&statuses, config);
        while let Some(e) = evals.receive()? {
            let row = MetricsRow {
                timesteps: totals.env_steps,
                episodes: totals.episodes.max(e.episodes),
                labels: totals.labels,
                eval_success: e.success as f32,
                eval_distance: e.distance as f32,
                robust_success: e.robust_success as f32,
                robust_distance: e.robust_distance as f32,
                wall_s: wall_before + started.elapsed().as_secs_f64(),
            };
            metrics.append(&row)?;
            rows.push(row);
            tracing::info!(?row, "eval");
            if config.run.stop_on_success && solved_now(&rows, config.run.success_threshold) {
                break 'supervise;
            }
        }
        let spent = totals.charged >= config.run.timesteps;
        last_totals = totals;
        if spent || failure.is_some() {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
    }

    stop_all(&mut children, run_dir, Duration::from_secs_f64(p.grace_s))?;
    write_supervisor_status(run_dir, &children)?;
    drop((evals, waiter, node));
    huge_ipc::cleanup_stale(&run_id).context("cleaning up shared memory after the run")?;
    let algorithm = config.run.algorithm.name();
    let mut summary = Summary::from_rows(
        &run_dir.name,
        config.env.name(),
        &algorithm,
        config.seed,
        &rows,
        config.run.success_threshold,
    );
    summary.timesteps = summary.timesteps.max(last_totals.env_steps);
    summary.episodes = summary.episodes.max(last_totals.episodes);
    summary.labels = summary.labels.max(last_totals.labels);
    summary.visited_cells = Some(last_totals.visited_cells);
    summary.wall_s = wall_before + started.elapsed().as_secs_f64();
    // A failed run is summed up too: what it had reached, and why it ended.
    summary.failure = failure;
    summary.write(&run_dir.path)?;
    plot_learning_curve(
        &rows,
        &format!(
            "{algorithm} on {} (seed {}, multi-process)",
            config.env.name(),
            config.seed
        ),
        &run_dir.curve_path(),
    )?;
    if let Some(message) = summary.failure.clone() {
        bail!(message);
    }
    let restarts = children
        .iter()
        .map(|c| (c.spec.name.clone(), c.restarts))
        .collect();
    Ok(PipelineOutcome {
        summary,
        rows,
        interrupted,
        restarts,
    })
}

/// The metrics rows a run directory already has: none for a new run.
fn earlier_rows(run_dir: &RunDir) -> Result<Vec<MetricsRow>> {
    let path = run_dir.path.join(METRICS_FILE);
    if path.exists() {
        read_metrics(&path)
    } else {
        Ok(Vec::new())
    }
}

/// Why a multi-process run directory cannot go on, if it cannot: it is not one, it still
/// runs, it is solved (and stops on success) or its budget is spent.
pub fn check_resumable(config: &RunConfig, run_dir: &RunDir) -> Result<()> {
    let dir = run_dir.path.display();
    let Ok(supervisor) = SupervisorStatus::read(run_dir) else {
        bail!(
            "{dir} has no supervisor status: it ran in one process (--lockstep), whose loop \
             cannot be resumed, or it never started; start a new run"
        );
    };
    let beating = now_unix() - supervisor.heartbeat_unix < 30.0;
    if beating && huge_ipc::process_alive(supervisor.pid) {
        bail!("{dir} is still running (supervisor pid {})", supervisor.pid);
    }
    let rows = earlier_rows(run_dir)?;
    if config.run.stop_on_success && solved_now(&rows, config.run.success_threshold) {
        bail!(
            "{dir} is solved already (robust success >= {} at its last two evaluations); \
             add --set run.stop_on_success=false to go on training",
            config.run.success_threshold
        );
    }
    let totals = Totals::of(&read_actor_statuses(run_dir), config);
    if totals.charged >= config.run.timesteps {
        bail!(
            "{dir} has spent its budget ({} of run.timesteps = {}); raise it with --set \
             run.timesteps=N",
            totals.charged,
            config.run.timesteps
        );
    }
    Ok(())
}

/// The run's totals, summed over the actors' latest status files.
#[derive(Default)]
struct Totals {
    env_steps: u64,
    episodes: u64,
    labels: u64,
    charged: u64,
    visited_cells: u64,
}

impl Totals {
    fn of(statuses: &BTreeMap<String, ActorStatus>, config: &RunConfig) -> Totals {
        let rollouts = || statuses.values().filter_map(ActorStatus::rollout);
        let env_steps = rollouts().map(|r| r.env_steps).sum();
        let episodes = rollouts().map(|r| r.episodes).sum();
        let charged =
            config
                .run
                .timestep_accounting
                .charged(env_steps, episodes, config.rollout.horizon);
        Totals {
            visited_cells: rollouts().map(|r| r.visited_cells).max().unwrap_or(0),
            env_steps,
            episodes,
            labels: statuses
                .get("selector")
                .and_then(ActorStatus::selector)
                .map_or(0, |s| s.labels),
            charged,
        }
    }
}

/// Stops the producers (rollout workers, labellers) first, then the consumers, so that the
/// learner and the selector trainer drain every trajectory and label before they exit.
/// Each phase: the stop file, then SIGTERM after `grace`, then SIGKILL after another `grace`.
fn stop_all(children: &mut [SupervisedChild], run_dir: &RunDir, grace: Duration) -> Result<()> {
    let (producers, consumers): (Vec<_>, Vec<_>) = children
        .iter_mut()
        .partition(|c| c.spec.name.starts_with("rollout") || c.spec.name.starts_with("labeller"));
    let file = run_dir.stop_file();
    std::fs::create_dir_all(file.parent().expect("has a parent"))?;
    std::fs::write(&file, b"producers\n")?;
    stop_phase(producers, grace);
    std::fs::write(&file, b"all\n")?;
    stop_phase(consumers, grace);
    Ok(())
}

fn stop_phase(mut children: Vec<&mut SupervisedChild>, grace: Duration) {
    let wait_all = |children: &mut Vec<&mut SupervisedChild>, timeout: Duration| {
        let deadline = Instant::now() + timeout;
        for c in children.iter_mut() {
            c.wait_for_exit(deadline.saturating_duration_since(Instant::now()));
        }
    };
    wait_all(&mut children, grace);
    children.iter().for_each(|c| c.signal(libc::SIGTERM));
    wait_all(&mut children, grace);
    children.iter().for_each(|c| c.signal(libc::SIGKILL));
    wait_all(&mut children, Duration::from_secs(5));
    for c in children.iter_mut() {
        c.stop(Duration::ZERO);
    }
}

fn write_supervisor_status(run_dir: &RunDir, children: &[SupervisedChild]) -> Result<()> {
    let actors = children
        .iter()
        .map(|c| SupervisedActor {
            name: c.spec.name.clone(),
            pid: c.pid().unwrap_or(0),
            restarts: c.restarts,
            state: format!("{:?}", c.state).to_lowercase(),
        })
        .collect();
    SupervisorStatus {
        pid: std::process::id(),
        heartbeat_unix: now_unix(),
        actors,
    }
    .write(run_dir)
}

#[cfg(test)]
mod tests {
    use huge_ipc::Topic;
    use huge_protocol::Model;

    #[test]
    fn the_configs_bounds_are_what_the_topics_hold() {
        // huge-config sits below huge-ipc and keeps its own copies of these numbers.
        assert_eq!(
            huge_config::MAX_ROLLOUT_WORKERS,
            Topic::Trajectories
                .max_publishers()
                .min(Topic::Weights(Model::Policy).max_subscribers())
        );
        assert_eq!(
            huge_config::MAX_QUERIES_PER_ROUND,
            Topic::Queries.queue_per_consumer()
        );
    }
}
