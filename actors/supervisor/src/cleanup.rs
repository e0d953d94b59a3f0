//! Cleaning up after runs that crashed: every run has its own iceoryx2 namespace
//! (`huge_<run id>_...`), so a new run would never touch an old run's leftovers by itself.

use anyhow::Result;
use huge_ipc::{cleanup_stale, remove_run_files, RunId};
use std::collections::BTreeSet;

/// The ids of every run that has iceoryx2 files on this machine.
pub fn runs_with_files() -> BTreeSet<String> {
    let mut ids = BTreeSet::new();
    let mut scan = |dir: &str, recurse: bool| {
        let mut stack = vec![std::path::PathBuf::from(dir)];
        while let Some(d) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&d) else {
                continue;
            };
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if let Some(rest) = name.strip_prefix("huge_") {
                    if let Some((id, _)) = rest.split_once('_') {
                        ids.insert(id.to_owned());
                    }
                } else if recurse && e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
                    stack.push(e.path());
                }
            }
        }
    };
    scan("/dev/shm", false);
    scan("/tmp", false);
    scan("/tmp/iceoryx2", true);
    ids
}

/// True when the process that started run `id` (`r<pid>-<unix seconds>`, see
/// `roles::create_run_id`) no longer exists (or is a zombie). A reused pid counts as alive:
/// the safe side.
fn supervisor_gone(id: &str) -> bool {
    let pid = id
        .strip_prefix('r')
        .and_then(|rest| rest.split('-').next())
        .and_then(|pid| pid.parse::<u32>().ok());
    match pid {
        Some(pid) => !huge_ipc::process_alive(pid),
        None => false,
    }
}

/// Removes what dead processes of any run left behind; live runs are left alone.
pub fn cleanup_crashed_runs() -> Result<usize> {
    let mut removed = 0;
    let ids = runs_with_files();
    for id in ids {
        if let Ok(run) = RunId::new(&id) {
            let report = cleanup_stale(&run)?;
            tracing::info!(run = id, ?report, "cleanup of an earlier run");
            removed += report.removed_dead_nodes;
            // What iceoryx2's cleanup leaves of a run whose supervisor is gone and that has no
            // live node (nodes killed while being made, service files no node owns any more):
            // nobody can still use those files.
            if report.alive_nodes == 0 && supervisor_gone(&id) {
                let files = remove_run_files(&run);
                if files > 0 {
                    tracing::info!(run = id, files, "removed the leftover files of a dead run");
                }
            }
            if report.removed_dead_nodes > 0 {
                tracing::info!(
                    run = id,
                    nodes = report.removed_dead_nodes,
                    "removed resources of dead processes"
                );
            }
        }
    }
    Ok(removed)
}
