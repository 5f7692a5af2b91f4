//! Cleanup of a prefix: the stale resources of dead nodes
//! ([`remove_dead_nodes`], before a restart) and everything a finished run
//! leaves behind ([`remove_run_leftovers`]).

use iceoryx2::node::{Node, NodeState};
use iceoryx2::prelude::CallbackProgression;

use super::Transport;

use super::{config_with_prefix, IpcError};

/// What [`remove_run_leftovers`] removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Leftovers {
    /// Dead nodes whose stale resources were removed.
    pub dead_nodes: usize,
    /// Files of the prefix removed from `/dev/shm` (the global management
    /// segment).
    pub files: usize,
}

/// Removes what a finished run leaves behind on `prefix`: the stale
/// resources of dead nodes, and iceoryx2's per-prefix *global management
/// segment* (`/dev/shm/<prefix>…node.<version>.global_mgmt`, a node counter
/// that iceoryx2 0.10 creates persistent and never removes by itself).
///
/// Refuses with [`IpcError::PrefixInUse`] while any node of the prefix is
/// alive: only the supervisor at the end of a run, or a test after dropping
/// its nodes, should call this.
pub fn remove_run_leftovers(prefix: &str) -> Result<Leftovers, IpcError> {
    let config = config_with_prefix(prefix)?;
    let mut alive = 0usize;
    let mut dead = Vec::new();
    Node::<Transport>::list(&config, |state| {
        match state {
            NodeState::Alive(_) | NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                alive += 1
            }
            NodeState::Dead(view) => dead.push(view),
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Cleanup {
        prefix: prefix.to_string(),
        reason: format!("{e:?}"),
    })?;
    if alive > 0 {
        return Err(IpcError::PrefixInUse {
            prefix: prefix.to_string(),
            alive,
        });
    }
    let mut out = Leftovers::default();
    for view in dead {
        view.try_remove_stale_resources()
            .map_err(|e| IpcError::Cleanup {
                prefix: prefix.to_string(),
                reason: format!("{e:?}"),
            })?;
        out.dead_nodes += 1;
    }
    let rd = match std::fs::read_dir("/dev/shm") {
        Ok(rd) => rd,
        Err(_) => return Ok(out),
    };
    for entry in rd.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(prefix) && name.ends_with(".global_mgmt") {
            std::fs::remove_file(entry.path()).map_err(|e| IpcError::Cleanup {
                prefix: prefix.to_string(),
                reason: format!("{}: {e}", name),
            })?;
            out.files += 1;
        }
    }
    Ok(out)
}

/// Removes the stale resources of the dead nodes of `prefix` (all of them,
/// or only the node named `only`), leaving live nodes alone: what the
/// supervisor does before it restarts a process that was killed, so that the
/// new one finds free publisher and subscriber slots. Returns the number of
/// dead nodes cleaned. iceoryx2's cleanup may panic on a torn resource
/// (cf. iceoryx2 #1880): that is caught and reported as
/// [`IpcError::Cleanup`].
pub fn remove_dead_nodes(prefix: &str, only: Option<&str>) -> Result<usize, IpcError> {
    let cleanup_err = |reason: String| IpcError::Cleanup {
        prefix: prefix.to_string(),
        reason,
    };
    let config = config_with_prefix(prefix)?;
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut dead = Vec::new();
        Node::<Transport>::list(&config, |state| {
            if let NodeState::Dead(view) = state {
                let name_matches = match only {
                    None => true,
                    Some(n) => {
                        use iceoryx2::node::NodeView;
                        view.details()
                            .as_ref()
                            .is_some_and(|d| d.name().as_str() == n)
                    }
                };
                if name_matches {
                    dead.push(view);
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| format!("{e:?}"))?;
        let mut n = 0usize;
        for view in dead {
            view.blocking_remove_stale_resources(std::time::Duration::from_millis(200))
                .map_err(|e| format!("{e:?}"))?;
            n += 1;
        }
        Ok::<usize, String>(n)
    }));
    match r {
        Ok(Ok(n)) => Ok(n),
        Ok(Err(reason)) => Err(cleanup_err(reason)),
        Err(_) => Err(cleanup_err("iceoryx2 panicked during the cleanup".into())),
    }
}
