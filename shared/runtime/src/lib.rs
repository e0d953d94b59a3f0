//! What every process of a run shares, whatever its role.
//!
//! - [`run_dir`]: the run directory's layout, one function per path, and creating one.
//! - [`status`]: the control plane's files, typed: one serde struct per role
//!   ([`LearnerStatus`], [`RolloutStatus`], ...), read back as [`ActorStatus`].
//! - [`actor`]: [`ActorRuntime`], an actor process's heartbeat, stop request and
//!   parent-death guard.
//! - [`seeds`]: the seed of each role's random streams, derived from the run's seed.
//!
//! ```text
//! config.toml            the resolved config (seed included): rerun with `huge run config.toml`
//! metrics.csv            one row per evaluation, flushed as written
//! summary.json           headline numbers, replaced atomically
//! curve.png              eval success and final distance against timesteps
//! checkpoints/           policy, selector, replay (the learner's), policy-solved (.safetensors)
//! logs/                  one log file per process
//! labels.sqlite          every answer: people's (the web labeller) and the synthetic labeller's (both drivers)
//! status/<actor>.json    each actor's heartbeat (pipeline runs)
//! status/supervisor.json the supervisor's view: states and restarts
//! control/run_id         the iceoryx2 namespace, so that labellers can attach later
//! control/stop           "producers" then "all": the order in which actors stop
//! ```

pub mod actor;
pub mod run_dir;
pub mod seeds;
pub mod status;

pub use actor::{exit_with_parent, ActorRuntime};
pub use run_dir::RunDir;

/// 128 bits from the operating system's generator, as 32 hex digits: a secret that fits in a
/// URL (a web labeller's operator key, an annotator's cookie).
pub fn random_key() -> String {
    use rand::RngCore;
    let mut bytes = [0u8; 16];
    rand::rngs::OsRng.fill_bytes(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
pub use seeds::{role_seed, SeedRole};
pub use status::{
    ActorStatus, LabellerStatus, LearnerStatus, RoleStatus, RolloutStatus, SelectorStatus,
    StatusWriter, SupervisedActor, SupervisorStatus, WebLabellerStatus,
};
