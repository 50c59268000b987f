//! `rig mc merge`: shard folders of one campaign combined into one folder, refused when
//! they belong to different campaigns or disagree on a run.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use super::runlog::read_id;
use super::{Campaign, CampaignId, CampaignSummary, RunEntry, RunStatus};
use crate::UsageError;

/// Merges shard folders of one campaign into `out`: checks that every folder belongs to
/// the same campaign (scenario hash, seed, runs) and refuses otherwise, naming the folder;
/// an index recorded in two folders must hold the same result. Copies the run folders.
pub fn merge(dirs: &[PathBuf], out: &Path) -> anyhow::Result<CampaignSummary> {
    let Some(first) = dirs.first() else {
        bail!(UsageError("rig mc merge: no folder given".into()));
    };
    let parts: Vec<Campaign> = dirs
        .iter()
        .map(|d| Campaign::load(d))
        .collect::<anyhow::Result<_>>()?;
    let id0 = &parts[0].id;
    for p in &parts[1..] {
        if !p.id.same_campaign(id0) {
            bail!(UsageError(format!(
                "{} is not part of the campaign of {} (scenario hash {} seed {} runs {} vs {} {} {})",
                p.dir.display(),
                first.display(),
                p.id.scenario_hash,
                p.id.seed,
                p.id.runs,
                id0.scenario_hash,
                id0.seed,
                id0.runs
            )));
        }
    }
    if let Some(old) = read_id(out)? {
        if !(old.same_campaign(id0) && old.shard.is_none()) {
            bail!(UsageError(format!(
                "{} holds another campaign: choose another --out",
                out.display()
            )));
        }
    }
    let mut merged: BTreeMap<u32, (RunEntry, &Path)> = BTreeMap::new();
    let mut gp: Option<(RunEntry, &Path)> = None;
    for p in &parts {
        for (i, e) in &p.entries {
            if let Some((prev, from)) = merged.get(i) {
                if !same_outcome(prev, e) {
                    bail!(
                        "run {i} differs between {} and {}",
                        from.display(),
                        p.dir.display()
                    );
                }
                continue;
            }
            merged.insert(*i, (e.clone(), p.dir.as_path()));
        }
        if let Some(e) = &p.gp {
            if gp.is_none() || e.status == RunStatus::Ok {
                gp = Some((e.clone(), p.dir.as_path()));
            }
        }
    }
    fs::create_dir_all(out).with_context(|| format!("{}", out.display()))?;
    let id = CampaignId {
        shard: None,
        ..id0.clone()
    };
    fs::write(
        out.join("campaign.json"),
        serde_json::to_string_pretty(&id)?,
    )?;
    fs::copy(
        first.join("base.resolved.toml"),
        out.join("base.resolved.toml"),
    )
    .with_context(|| format!("{}/base.resolved.toml", first.display()))?;
    let mut log = String::new();
    for (e, from) in gp
        .iter()
        .map(|(e, f)| (e, *f))
        .chain(merged.values().map(|(e, f)| (e, *f)))
    {
        let src = from.join(&e.run_dir);
        if src.is_dir() {
            copy_dir(&src, &out.join(&e.run_dir))?;
        }
        log.push_str(&serde_json::to_string(e)?);
        log.push('\n');
    }
    fs::write(out.join("runs.jsonl"), log)?;
    let summary = Campaign::load(out)?.summary();
    fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    Ok(summary)
}

/// Equal outcomes, ignoring the wall time of the loop.
fn same_outcome(a: &RunEntry, b: &RunEntry) -> bool {
    let strip = |e: &RunEntry| {
        let mut e = e.clone();
        if let Some(r) = e.result.as_mut() {
            r.wall_s = 0.0;
        }
        e
    };
    strip(a) == strip(b)
}

/// Copies the folder `src` into `dst`, recursively.
fn copy_dir(src: &Path, dst: &Path) -> anyhow::Result<()> {
    fs::create_dir_all(dst).with_context(|| format!("{}", dst.display()))?;
    for entry in fs::read_dir(src).with_context(|| format!("{}", src.display()))? {
        let entry = entry?;
        let to = dst.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &to)?;
        } else {
            fs::copy(entry.path(), &to).with_context(|| format!("{}", to.display()))?;
        }
    }
    Ok(())
}
