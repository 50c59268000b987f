//! `rig run FILE --inprocess [--json] [--out DIR]`: one scenario through the closed loop,
//! written to a run folder as it goes:
//!
//! | file | content |
//! |---|---|
//! | `scenario.resolved.toml` | the scenario with every default filled in (`run.wait` only when not the default) |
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
    events: BufWriter<File>,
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
        let mut events = open("events.csv")?;
        writeln!(events, "{}", roles::events::EVENTS_HEADER)?;
        events.flush()?;
        Ok(Self {
            records,
            guidance,
            events,
            dir: dir.to_path_buf(),
            row: String::with_capacity(512),
        })
    }

    /// Writes `result.json` and flushes everything.
    pub fn finish(mut self, result: &RunResult) -> anyhow::Result<()> {
        self.records.flush()?;
        self.guidance.flush()?;
        self.events.flush()?;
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

    fn event(
        &mut self,
        tr: &roles::events::Transition,
        e: &roles::events::Event,
    ) -> anyhow::Result<()> {
        self.row.clear();
        roles::events::event_row(&mut self.row, &(*tr, e));
        self.events.write_all(self.row.as_bytes())?;
        self.events.flush()?;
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

/// `rig run --out DIR [--force]`: the run folder the user chose.
#[derive(Debug, Clone, Copy)]
pub struct OutDir<'a> {
    /// The folder.
    pub dir: &'a Path,
    /// Empty it first when it is not empty (else such a folder is refused).
    pub force: bool,
}

impl OutDir<'_> {
    /// Makes the folder fit for a new run: a folder that does not exist or is empty is
    /// used as it is; one with entries is refused naming it (a usage error: the files of
    /// two runs would mix, e.g. an old `fault.json` beside new records), or with `force`
    /// emptied. Called once the scenario has loaded, so a bad scenario empties nothing.
    pub fn prepare(&self) -> anyhow::Result<PathBuf> {
        let dir = self.dir;
        let entries: Vec<_> = match fs::read_dir(dir) {
            Ok(rd) => rd
                .collect::<Result<_, _>>()
                .with_context(|| dir.display().to_string())?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(e).with_context(|| format!("--out {}", dir.display())),
        };
        if entries.is_empty() {
            return Ok(dir.to_path_buf());
        }
        if !self.force {
            let mut names: Vec<String> = entries
                .iter()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect();
            names.sort();
            let shown = names.iter().take(3).cloned().collect::<Vec<_>>().join(", ");
            let more = if names.len() > 3 { ", ..." } else { "" };
            return Err(crate::UsageError(format!(
                "--out {}: the folder is not empty ({} entries: {shown}{more}); choose another folder, or add --force to empty it first",
                dir.display(),
                names.len()
            ))
            .into());
        }
        for e in entries {
            let p = e.path();
            let r = if e.file_type().is_ok_and(|t| t.is_dir()) {
                fs::remove_dir_all(&p)
            } else {
                fs::remove_file(&p)
            };
            r.with_context(|| format!("--force: emptying {}: {}", dir.display(), p.display()))?;
        }
        Ok(dir.to_path_buf())
    }
}

/// The run folder of `rig run FILE [--out DIR [--force]]`: `out` made ready
/// ([`OutDir::prepare`]), or a new default folder.
pub fn run_dir(file: &Path, out: Option<OutDir<'_>>) -> anyhow::Result<PathBuf> {
    match out {
        Some(o) => o.prepare(),
        None => Ok(default_run_dir(file)),
    }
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
    out: Option<OutDir<'_>>,
    from: Option<&Path>,
) -> anyhow::Result<()> {
    let sc = Scenario::load(file)?;
    let timeline = roles::events::Timeline::new(&sc.event)
        .map_err(|e| crate::UsageError(format!("scenario {}: {e}", file.display())))?;
    if timeline.kills_a_role() || timeline.restarts_a_role() {
        return Err(crate::UsageError(format!(
            "scenario {}: a role_kill or role_restart event needs the processes (run without --inprocess)",
            file.display()
        ))
        .into());
    }
    if timeline.delays_a_link() {
        return Err(crate::UsageError(format!(
            "scenario {}: a link_delay event needs the processes in real time ([run] mode = \"realtime\", without --inprocess)",
            file.display()
        ))
        .into());
    }
    if from.is_some() && !timeline.is_empty() {
        return Err(crate::UsageError(format!(
            "scenario {}: a run with [[event]] entries cannot continue from a checkpoint (the events' state is not in it)",
            file.display()
        ))
        .into());
    }
    let dir = run_dir(file, out)?;
    let tables = tables_for(&sc, cache)?;
    let mut sink = FolderSink::create(&dir, &sc)?;
    let mut lp = match from {
        Some(p) => closed_loop::closed_loop_restored(&sc, tables, &LoopCheckpoint::read(p)?)
            .with_context(|| format!("checkpoint {}", p.display()))?,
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
