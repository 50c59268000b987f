//! `rig run FILE --inprocess [--json] [--out DIR]`: one scenario through the closed loop,
//! written to a run folder as it goes:
//!
//! | file | content |
//! |---|---|
//! | `scenario.resolved.toml` | the scenario with every default filled in |
//! | `records.csv` | decimated per-tick records (every `run.record_every_s`) |
//! | `guidance.csv` | one row per guidance update |
//! | `result.json` | final errors against GEO and run figures |

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use guidance::online::UpdateInfo;
use guidance::tables::{self, GuidanceTables};

use crate::closed_loop::{self, LoopCheckpoint, RunResult, Sink, TickRecord};
use crate::scenario::Scenario;
use roles::record;

/// Writes a run folder as the run goes.
pub struct FolderSink {
    records: BufWriter<File>,
    guidance: BufWriter<File>,
    dir: PathBuf,
    row: String,
}

impl FolderSink {
    /// Creates the folder and its files; writes the resolved scenario.
    pub fn create(dir: &Path, sc: &Scenario) -> anyhow::Result<Self> {
        fs::create_dir_all(dir).with_context(|| format!("run folder {}", dir.display()))?;
        let resolved = sc
            .resolved_toml()
            .context("serialising the resolved scenario")?;
        fs::write(dir.join("scenario.resolved.toml"), resolved)
            .with_context(|| format!("{}", dir.display()))?;
        let open = |name: &str| -> anyhow::Result<BufWriter<File>> {
            let p = dir.join(name);
            Ok(BufWriter::new(
                File::create(&p).with_context(|| format!("{}", p.display()))?,
            ))
        };
        let mut records = open("records.csv")?;
        writeln!(records, "{}", record::RECORDS_HEADER)?;
        let mut guidance = open("guidance.csv")?;
        writeln!(guidance, "{}", record::GUIDANCE_HEADER)?;
        Ok(Self {
            records,
            guidance,
            dir: dir.to_path_buf(),
            row: String::with_capacity(512),
        })
    }

    /// Writes `result.json` and flushes everything.
    pub fn finish(mut self, result: &RunResult) -> anyhow::Result<()> {
        self.records.flush()?;
        self.guidance.flush()?;
        let p = self.dir.join("result.json");
        fs::write(&p, serde_json::to_string_pretty(result)?)
            .with_context(|| format!("{}", p.display()))?;
        Ok(())
    }
}

impl Sink for FolderSink {
    fn tick(&mut self, r: &TickRecord) -> anyhow::Result<()> {
        self.row.clear();
        record::record_row(&mut self.row, r);
        self.records.write_all(self.row.as_bytes())?;
        Ok(())
    }

    fn interval(&mut self, i: &UpdateInfo) -> anyhow::Result<()> {
        self.row.clear();
        record::guidance_row(&mut self.row, i);
        self.guidance.write_all(self.row.as_bytes())?;
        // Flush at each guidance interval so an interrupted run keeps what it recorded.
        self.guidance.flush()?;
        self.records.flush()?;
        Ok(())
    }

    fn checkpoint(&mut self, c: &LoopCheckpoint) -> anyhow::Result<()> {
        c.write(&self.dir.join("checkpoint.bin"))
    }
}

/// Default run folder: `runs/<scenario stem>-<unix seconds>-<pid>`.
pub fn default_run_dir(scenario: &Path) -> PathBuf {
    let stem = scenario
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("run");
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!("{stem}-{secs}-{}", std::process::id()))
}

/// Loads (or computes) the tables a scenario needs.
pub fn tables_for(sc: &Scenario, cache: &Path) -> anyhow::Result<Arc<GuidanceTables>> {
    let (t, outcome, _) = tables::load_or_compute(cache, &sc.mission, &sc.tables)?;
    if let tables::CacheOutcome::Miss { reason: Some(r) } = outcome {
        tracing::warn!("rig: cache file rejected, recomputed: {r}");
    }
    Ok(Arc::new(t))
}

/// Runs one scenario in process into `out` (or the default folder), from its start or
/// from a checkpoint written by an earlier run of the same scenario.
pub fn run(
    file: &Path,
    cache: &Path,
    json: bool,
    out: Option<&Path>,
    from: Option<&Path>,
) -> anyhow::Result<()> {
    let sc = Scenario::load(file)?;
    let tables = tables_for(&sc, cache)?;
    let dir = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| default_run_dir(file));
    let mut sink = FolderSink::create(&dir, &sc)?;
    let mut lp = match from {
        Some(p) => closed_loop::closed_loop_restored(&sc, tables, &LoopCheckpoint::read(p)?)?,
        None => closed_loop::closed_loop(&sc, tables)?,
    };
    let result = lp.run(&mut sink)?;
    sink.finish(&result)?;
    if json {
        let mut v = serde_json::to_value(&result)?;
        if let Some(o) = v.as_object_mut() {
            o.insert("run_dir".into(), dir.display().to_string().into());
        }
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!("{}", result.final_errors_line());
        println!(
            "{} ticks, {} guidance intervals, tau=1 reached: {}, wall {:.2} s ({:.3} us/tick); folder {}",
            result.ticks,
            result.guidance_intervals,
            result.reached_tau1,
            result.wall_s,
            result.wall_s * 1e6 / result.ticks.max(1) as f64,
            dir.display()
        );
    }
    Ok(())
}
