//! The synthetic labeller's process: the run's own (`huge actor labeller`, started by the
//! supervisor) or one a person attaches to a running job (`huge label --run DIR`). It blocks
//! until queries arrive and answers each at once, storing each answer in the run's label
//! database (as the web labeller does) before it sends it.

use crate::SyntheticLabeller;
use anyhow::Result;
use huge_config::RunConfig;
use huge_ipc::{RunNode, Waiter, WakeSource};
use huge_labels::Store;
use huge_runtime::seeds::name_hash;
use huge_runtime::{role_seed, ActorRuntime, LabellerStatus, RunDir, SeedRole};

/// Answers queries until stopped, or until it has given `max_labels`.
pub fn run(
    config: &RunConfig,
    name: &str,
    seed: u64,
    max_labels: Option<u64>,
    rt: &mut ActorRuntime<LabellerStatus>,
) -> Result<()> {
    let mut labeller = SyntheticLabeller::for_run(config, seed);
    let run_id = rt.run_dir().run_id()?;
    // Stored like people's answers, before they are sent: a restarted selector trainer reads
    // them back, so it has every label it had.
    let store = Store::open(&rt.run_dir().labels_db())?;
    let node = RunNode::join(&run_id, name)?;
    let queries = node.query_subscriber()?;
    let labels = node.label_publisher()?;
    let waiter = Waiter::new()?;
    let enough =
        |rt: &ActorRuntime<LabellerStatus>| max_labels.is_some_and(|m| rt.status.labels >= m);
    while !rt.should_stop() && !enough(rt) {
        waiter.wait(&[&queries as &dyn WakeSource], rt.until_next_beat())?;
        while let Some(query) = queries.receive()? {
            let mut label = labeller.answer(&query);
            let record = labeller.record(&query, &label, name, run_id.as_str());
            // One that cannot be stored (a state the store refuses) still trains the running
            // trainer; only a restarted one would not have it.
            match store.insert(&record) {
                Ok(row) => label.stored_row = row as u64,
                Err(e) => tracing::warn!(query = query.id, "label not stored: {e:#}"),
            }
            labels.publish_with_heartbeat(&label, &mut || rt.beat_while_blocked())?;
            rt.status.labels += 1;
            if enough(rt) {
                break;
            }
        }
        rt.status.refused_messages = queries.stats().refused;
        rt.beat()?;
    }
    rt.beat_now()
}

/// The run's own labeller, under the supervisor.
pub fn run_supervised(config: &RunConfig, rt: &mut ActorRuntime<LabellerStatus>) -> Result<()> {
    let seed = role_seed(config.seed, SeedRole::Labeller, rt.incarnation());
    run(config, "labeller", seed, None, rt)
}

/// `huge label --run DIR --name NAME`: a synthetic labeller that attaches to a running job
/// and leaves again (Ctrl-C, `max_labels`, or the job's end).
pub fn attach(run_dir: &RunDir, name: &str, max_labels: Option<u64>) -> Result<()> {
    let config = run_dir.read_config(&[])?;
    let actor = format!("labeller-{name}");
    let mut rt =
        ActorRuntime::<LabellerStatus>::attach(run_dir, &actor, config.pipeline.heartbeat_s)?;
    eprintln!("labeller {actor} attached to {}", run_dir.path.display());
    let seed = role_seed(
        config.seed,
        SeedRole::AttachedLabeller(name_hash(name)),
        rt.incarnation(),
    );
    // The labels counter is this process's own (a person attaching again starts over).
    rt.status.labels = 0;
    run(&config, &actor, seed, max_labels, &mut rt)?;
    eprintln!(
        "labeller {actor} detached after {} labels",
        rt.status.labels
    );
    Ok(())
}
