//! Nodes of a rig prefix: which are alive, which died; removal of what dead ones left.
//!
//! A process killed with SIGKILL leaves its node and port resources behind (shared memory in
//! `/dev/shm`, metadata under the user's iceoryx2 root, `ipc_types::owner::root_dir`); its peers still count its publisher until
//! someone removes them (docs/iceoryx2.md §4). [`sweep`] does that: `Node::list` with the
//! rig's config, and `try_remove_stale_resources` on every dead node. Removing a dead node
//! also sends the "publisher dead" event to the listeners of its topics.

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeState, NodeView};
use iceoryx2::prelude::{ipc, CallbackProgression};

use crate::error::NodeError;

/// A node found by [`sweep`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// Node name (`hil-plant`, ...), empty when unreadable.
    pub name: String,
    /// Owner process id (0 when unreadable).
    pub pid: i32,
}

/// What [`sweep`] found and did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Sweep {
    /// Nodes whose process is alive.
    pub alive: Vec<NodeInfo>,
    /// Dead nodes whose resources were removed.
    pub removed: Vec<NodeInfo>,
    /// Dead nodes whose resources could not (yet) be removed.
    pub failed: Vec<NodeInfo>,
}

fn info(details: &Option<iceoryx2::node::NodeDetails>) -> NodeInfo {
    details.as_ref().map_or(
        NodeInfo {
            name: String::new(),
            pid: 0,
        },
        |d| NodeInfo {
            name: d.name().to_string(),
            pid: d.process_id().value(),
        },
    )
}

/// Removes what is left of prefix `prefix` once no node of it is alive: the dead nodes'
/// resources ([`sweep`]), then the prefix's files in `/dev/shm` (the per-prefix
/// node-management file iceoryx2 keeps once every node is gone). Returns the sweep, or
/// `None` when the prefix is unusable or a node is still alive (nothing removed then but
/// the dead nodes' resources).
pub fn remove_prefix_leftovers(prefix: &str) -> Option<Sweep> {
    let config = ipc_types::rig_config(prefix).ok()?;
    let s = sweep(&config).ok()?;
    if !s.alive.is_empty() {
        return None;
    }
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Some(s)
}

/// Lists the nodes of the rig whose iceoryx2 config is `config` and removes the stale
/// resources of the dead ones.
pub fn sweep(config: &Config) -> Result<Sweep, NodeError> {
    let mut out = Sweep::default();
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(config, |state| {
        match state {
            NodeState::Alive(v) => out.alive.push(info(v.details())),
            NodeState::Dead(v) => dead.push(v),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| NodeError::ipc("listing nodes", e))?;
    for v in dead {
        let i = info(v.details());
        match v.try_remove_stale_resources() {
            Ok(()) => out.removed.push(i),
            Err(_) => out.failed.push(i),
        }
    }
    Ok(out)
}
