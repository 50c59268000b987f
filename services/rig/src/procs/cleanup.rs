//! What crashed runs leave behind in `/dev/shm`: dead nodes' resources on the default
//! prefixes of rigs and `bench-ipc` rings whose process is gone and on this run's prefix,
//! and the per-prefix files iceoryx2 keeps once every node of a prefix is gone.

use std::fs;
use std::path::Path;

use anyhow::bail;
use ipc_types::{owner, rig_config};
use tracing::info;

/// Default prefixes of rigs (`rig<pid>-<random>_`, and the older `rig<pid>_`) and of
/// `bench-ipc` rings (`ring<pid>-<random>_`) found in `/dev/shm` whose process is gone: what
/// crashed runs of this user left behind (another user's files are not ours to remove).
pub fn crashed_default_prefixes() -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let Ok(entries) = fs::read_dir(owner::SHM_DIR) else {
        return out;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        for head in ["rig", "ring"] {
            let Some((pid, prefix)) = owner::default_prefix_pid(&name, head) else {
                continue;
            };
            let alive = Path::new("/proc").join(pid.to_string()).exists();
            if !alive && owner::is_ours(&e.path()) && !out.iter().any(|p| p == prefix) {
                out.push(prefix.to_string());
            }
        }
    }
    out.sort();
    out
}

/// Removes what crashed runs on default prefixes left (see [`crashed_default_prefixes`]):
/// their dead nodes' resources, then the prefix's remaining files once no node is alive.
/// Returns `(prefix, dead nodes removed)` per prefix cleaned.
pub fn clean_crashed_default_prefixes() -> Vec<(String, usize)> {
    let mut cleaned = Vec::new();
    for prefix in crashed_default_prefixes() {
        if let Some(s) = node::stale::remove_prefix_leftovers(&prefix) {
            cleaned.push((prefix, s.removed.len()));
        }
    }
    cleaned
}

/// Step 2 of a run: cleans what crashed runs left (every crashed default prefix, then this
/// run's `prefix`), names what it removed, and refuses a prefix with a file of another user
/// in `/dev/shm` (planted, or another user's rig) or one a live rig uses. Returns
/// the prefix's iceoryx2 configuration.
pub(super) fn clean_before_start(prefix: &str) -> anyhow::Result<iceoryx2::config::Config> {
    for (p, n) in clean_crashed_default_prefixes() {
        info!("rig: removed what a crashed run left on prefix {p} ({n} dead node(s))");
    }
    if let Some(f) = owner::foreign_prefix_file(prefix) {
        bail!("prefix {prefix}: {f}: refusing to start on it; choose another --prefix");
    }
    let config = rig_config(prefix)?;
    let swept = node::stale::sweep(&config)?;
    if !swept.removed.is_empty() || !swept.failed.is_empty() {
        info!(
            "rig: prefix {prefix}: removed what {} dead node(s) left ({} could not be removed)",
            swept.removed.len(),
            swept.failed.len()
        );
    }
    if let Some(n) = swept.alive.iter().find(|n| n.name.starts_with("hil-")) {
        bail!(
            "prefix {prefix} is in use by a live rig process ({} pid {}): choose another --prefix",
            n.name,
            n.pid
        );
    }
    Ok(config)
}
