//! Cleaning up after crashed processes, and checking that a run left nothing behind.
//!
//! A process that exits normally removes its iceoryx2 resources as its ports and node drop. One
//! that is killed (SIGKILL, a crash) leaves them: its node is then "dead" (its monitoring lock
//! is gone) and any process of the same run may remove what it owned. iceoryx2 does this when a
//! node is created; [`cleanup_stale`] does it on request, e.g. by the supervisor after reaping
//! a child (the child must be reaped first: a zombie still counts as alive).
//!
//! Where iceoryx2 0.10 keeps a run's files on Linux (seen by listing them; all named
//! `huge_<run>_...`, the prefix set in the run's configuration):
//! - `/dev/shm/`: shared memory: services' dynamic configs (`.dynamic`), publishers' data
//!   segments (`.data`), connections (`.connection`), event management (`.event_mgmt`), and the
//!   run's node-id counter (`_node.0_10_0.global_mgmt`, which iceoryx2 never removes itself);
//! - `/tmp/iceoryx2/services/`: static service configs (`.service`);
//! - `/tmp/iceoryx2/nodes/`: node monitors (`.node_monitor*`), and per node a folder named by
//!   the bare node id holding `.details`, `.service_tag` and `.port_tag` files;
//! - `/tmp/iceoryx2/`: the unix datagram sockets of event listeners (`.event`).

use std::path::{Path, PathBuf};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::error::IpcError;
use crate::run::RunId;

/// Where iceoryx2 puts shared memory on Linux.
const SHARED_MEMORY_DIR: &str = "/dev/shm";

/// True while process `pid` exists and is not a zombie (a zombie has exited; its parent has
/// not reaped it yet). The one liveness check of the project: the supervisor's cleanup of dead
/// runs, a web labeller watching its job's supervisor, and the tests use it.
pub fn process_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the command name, which is in parentheses and may contain any byte.
        Ok(stat) => !stat
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

/// What [`cleanup_stale`] found.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub removed_dead_nodes: usize,
    /// Nodes still alive (left alone).
    pub alive_nodes: usize,
    /// Dead nodes whose resources could not be removed (permissions, another cleaner, an
    /// inconsistent node); their ids and why.
    pub failures: Vec<String>,
}

/// Removes the resources of every dead node of `run`. Leaves live nodes alone. If no node of the
/// run is left alive, also removes the run's node-id counter, so that a finished run leaves
/// nothing; call it once all the run's processes have ended (and were reaped).
pub fn cleanup_stale(run: &RunId) -> Result<CleanupReport, IpcError> {
    let config = run.iceoryx2_config();
    let mut report = CleanupReport::default();
    Node::<ipc::Service>::list(&config, |state| {
        match state {
            NodeState::Alive(_) => report.alive_nodes += 1,
            NodeState::Dead(view) => {
                let id = format!("{:?}", view.id());
                match view.try_remove_stale_resources() {
                    Ok(()) => report.removed_dead_nodes += 1,
                    Err(e) => report.failures.push(format!("{id}: {e:?}")),
                }
            }
            NodeState::Inaccessible(id) => report.failures.push(format!("{id:?}: inaccessible")),
            NodeState::Undefined(id) => report.failures.push(format!("{id:?}: undefined state")),
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::transport(&format!("huge/{run}"), "listing nodes", e))?;
    if report.alive_nodes == 0 && report.failures.is_empty() {
        // SAFETY: no process of this run (the only users of its prefix) has a node left. A
        // process joining this very moment would start its node-id counter afresh, which only
        // weakens iceoryx2's node-id uniqueness against nodes that are all gone.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }.map_err(
            |e| IpcError::transport(&format!("huge/{run}"), "removing the node counter", e),
        )?;
    }
    Ok(report)
}

/// Every file of `run` that iceoryx2 left in shared memory or under its root folder
/// (`/tmp/iceoryx2`). Empty once all the run's processes ended and [`cleanup_stale`] ran.
pub fn leftover_files(run: &RunId) -> Vec<PathBuf> {
    let prefix = run.file_prefix();
    let config = run.iceoryx2_config();
    let root = String::from_utf8_lossy(config.global.root_path().as_bytes()).into_owned();
    let mut found = Vec::new();
    collect_prefixed(Path::new(SHARED_MEMORY_DIR), &prefix, false, &mut found);
    collect_prefixed(Path::new(&root), &prefix, true, &mut found);
    found.sort();
    found.dedup();
    found
}

/// Deletes every file [`leftover_files`] finds for `run`; returns how many went. Only for a
/// run none of whose processes is alive: a node that died half-made (SIGKILL while iceoryx2
/// created it) can be beyond [`cleanup_stale`]'s repair, and its files would stay forever.
pub fn remove_run_files(run: &RunId) -> usize {
    let mut removed = 0;
    for path in leftover_files(run) {
        let gone = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        if gone.is_ok() {
            removed += 1;
        }
    }
    removed
}

fn collect_prefixed(dir: &Path, prefix: &str, recurse: bool, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if entry.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path);
        } else if recurse && entry.file_type().map(|t| t.is_dir()).unwrap_or(false) {
            collect_prefixed(&path, prefix, true, found);
        }
    }
}

#[cfg(test)]
mod process_alive_tests {
    use super::process_alive;

    #[test]
    fn a_running_process_is_alive_and_an_exited_one_is_not_even_before_it_is_reaped() {
        assert!(process_alive(std::process::id()));
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        // Not reaped yet: a zombie, which has exited.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while process_alive(pid) {
            assert!(
                std::time::Instant::now() < deadline,
                "pid {pid} still alive"
            );
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        child.wait().unwrap();
        assert!(!process_alive(pid));
    }
}
