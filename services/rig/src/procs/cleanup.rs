//! What crashed runs leave behind in `/dev/shm`: dead nodes' resources on the default
//! prefixes of rigs and `bench-ipc` rings whose process is gone and on this run's prefix,
//! and the per-prefix files iceoryx2 keeps once every node of a prefix is gone.

use std::fs;
use std::path::Path;

use anyhow::bail;
use ipc_types::rig_config;
use tracing::info;

/// Default prefixes of rigs (`rig<pid>_`) and of `bench-ipc` rings (`ring<pid>_`) found in
/// `/dev/shm` whose process is gone: what crashed runs left behind.
pub fn crashed_default_prefixes() -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let Ok(entries) = fs::read_dir("/dev/shm") else {
        return out;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        for head in ["rig", "ring"] {
            let Some(rest) = name.strip_prefix(head) else {
                continue;
            };
            let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
            if digits.is_empty() || !rest[digits.len()..].starts_with('_') {
                continue;
            }
            let prefix = format!("{head}{digits}_");
            let alive = Path::new("/proc").join(&digits).exists();
            if !alive && !out.contains(&prefix) {
                out.push(prefix);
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
/// run's `prefix`), names what it removed, and refuses a prefix a live rig uses. Returns
/// the prefix's iceoryx2 configuration.
pub(super) fn clean_before_start(prefix: &str) -> anyhow::Result<iceoryx2::config::Config> {
    for (p, n) in clean_crashed_default_prefixes() {
        info!("rig: removed what a crashed run left on prefix {p} ({n} dead node(s))");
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
