//! A campaign folder's records: `campaign.json` and the append-only `runs.jsonl`, one
//! [`RunEntry`] per finished run, read back with a torn last line (a kill in mid-write)
//! ignored, and cut off before appending again.

use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use anyhow::Context;
use serde::{Deserialize, Serialize};

use super::CampaignId;
use crate::closed_loop::RunResult;

/// Outcome of one run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    /// The run finished and has a result (it may still not have reached τ = 1: see
    /// `result.reached_tau1`).
    Ok,
    /// The run stopped with an error or a panic; `error` says which.
    Failed,
}

/// One line of `runs.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunEntry {
    /// Run index in the campaign; `None` for the GP reference run.
    pub index: Option<u32>,
    /// Ok or failed.
    pub status: RunStatus,
    /// The run's final errors (ok runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub result: Option<RunResult>,
    /// The error message (failed runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The run folder, relative to the campaign folder.
    pub run_dir: String,
}

/// Reads `<dir>/campaign.json` (`None` when there is none).
pub(super) fn read_id(dir: &Path) -> anyhow::Result<Option<CampaignId>> {
    let p = dir.join("campaign.json");
    match fs::read_to_string(&p) {
        Ok(t) => Ok(Some(
            serde_json::from_str(&t).with_context(|| format!("{}", p.display()))?,
        )),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("{}", p.display())),
    }
}

/// Reads `runs.jsonl`: the last entry of each index and the GP entry. A last line
/// without its newline (a torn write) is ignored; any other bad line is an error.
pub fn read_entries(path: &Path) -> anyhow::Result<(BTreeMap<u32, RunEntry>, Option<RunEntry>)> {
    let mut entries = BTreeMap::new();
    let mut gp = None;
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((entries, gp)),
        Err(e) => return Err(e).with_context(|| format!("{}", path.display())),
    };
    let complete = text.rfind('\n').map_or("", |k| &text[..k]);
    for (n, line) in complete.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let e: RunEntry = serde_json::from_str(line)
            .with_context(|| format!("{} line {}", path.display(), n + 1))?;
        match e.index {
            Some(i) => {
                entries.insert(i, e);
            }
            None => gp = Some(e),
        }
    }
    Ok((entries, gp))
}

/// Opens `runs.jsonl` for appending, cutting a torn last line off first.
pub(super) fn open_log(path: &Path) -> anyhow::Result<File> {
    let mut f = OpenOptions::new()
        .create(true)
        .read(true)
        .append(true)
        .open(path)
        .with_context(|| format!("{}", path.display()))?;
    let len = f.metadata()?.len();
    if len > 0 {
        let mut bytes = Vec::with_capacity(len as usize);
        f.seek(SeekFrom::Start(0))?;
        (&f).read_to_end(&mut bytes)?;
        let keep = bytes.iter().rposition(|b| *b == b'\n').map_or(0, |k| k + 1);
        if keep as u64 != len {
            f.set_len(keep as u64)
                .with_context(|| format!("cutting the torn last line of {}", path.display()))?;
        }
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn a_torn_last_line_is_ignored_and_cut_before_appending() {
        let dir = std::env::temp_dir().join(format!("rig-mc-torn-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let p = dir.join("runs.jsonl");
        let e = RunEntry {
            index: Some(0),
            status: RunStatus::Failed,
            result: None,
            error: Some("x".into()),
            run_dir: "runs/0000".into(),
        };
        let line = serde_json::to_string(&e).unwrap();
        fs::write(&p, format!("{line}\n{}", &line[..10])).unwrap();
        let (entries, gp) = read_entries(&p).unwrap();
        assert_eq!(entries.len(), 1);
        assert!(gp.is_none());
        let mut f = open_log(&p).unwrap();
        writeln!(f, "{}", line.replace("\"index\":0", "\"index\":1")).unwrap();
        drop(f);
        let (entries, _) = read_entries(&p).unwrap();
        assert_eq!(entries.keys().copied().collect::<Vec<_>>(), vec![0, 1]);
        fs::remove_dir_all(&dir).unwrap();
    }
}
