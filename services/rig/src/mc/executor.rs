//! Running (or resuming) a campaign: the options, the runs still to do, a pool of worker
//! threads each taking the next run (in process, or as a child `rig run` with
//! `--processes`), and the `runs.jsonl` entry written and flushed as each run ends.

use std::fs::{self, File};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Instant;

use anyhow::{bail, Context};
use guidance::online::UpdateInfo;
use guidance::tables::GuidanceTables;
use tracing::warn;

use super::child::ChildRun;
use super::runlog::{open_log, read_id};
use super::{
    gp_run, read_entries, sample_run, scenario_hash, Campaign, CampaignId, CampaignSummary,
    RunEntry, RunStatus, Shard,
};
use crate::closed_loop::{self, RunResult, Sink, TickRecord};
use crate::run::{tables_for, FolderSink};
use crate::scenario::Scenario;
use crate::UsageError;

/// How a campaign is run (the `rig mc` flags).
#[derive(Clone, Debug)]
pub struct CampaignOptions {
    /// Override of `dispersions.runs`.
    pub runs: Option<u32>,
    /// Parallel runs.
    pub jobs: usize,
    /// Run each run through `rig run` (the four-process rig) instead of in process.
    pub processes: bool,
    /// Only this shard's runs.
    pub shard: Option<Shard>,
    /// Campaign folder (default `runs/mc-<stem>` or `runs/mc-<stem>-shard-IofN`).
    pub out: Option<PathBuf>,
    /// [s] coarse record interval of `records.csv`.
    pub record_every_s: f64,
    /// Runs 0..detail_runs (and the GP run) record densely during the first `dense_days`.
    pub detail_runs: u32,
    /// [d] dense recording window of the detail runs.
    pub dense_days: f64,
    /// Rerun the runs recorded as failed.
    pub retry_failed: bool,
    /// Run the GP reference (folder `gp/`) when this folder holds it.
    pub gp: bool,
    /// Show a progress bar on stderr (only when stderr is a terminal).
    pub progress: bool,
}

impl Default for CampaignOptions {
    fn default() -> Self {
        Self {
            runs: None,
            jobs: std::thread::available_parallelism().map_or(1, |n| n.get()),
            processes: false,
            shard: None,
            out: None,
            record_every_s: 3600.0,
            detail_runs: 5,
            dense_days: 2.0,
            retry_failed: false,
            gp: true,
            progress: false,
        }
    }
}

/// Default campaign folder of a scenario file.
pub fn default_campaign_dir(file: &Path, shard: Option<Shard>) -> PathBuf {
    let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("mc");
    let name = match shard {
        Some(s) => format!("mc-{stem}-shard-{}of{}", s.index, s.count),
        None => format!("mc-{stem}"),
    };
    PathBuf::from("runs").join(name)
}

/// Forwards every `coarse_every`-th record, and every record before `dense_until_s`.
struct CampaignSink {
    inner: FolderSink,
    calls: u64,
    coarse_every: u64,
    dense_until_s: f64,
}

impl Sink for CampaignSink {
    fn tick(&mut self, r: &TickRecord) -> anyhow::Result<()> {
        let keep = r.t_s < self.dense_until_s || self.calls.is_multiple_of(self.coarse_every);
        self.calls += 1;
        if keep {
            self.inner.tick(r)
        } else {
            Ok(())
        }
    }

    fn interval(&mut self, info: &UpdateInfo) -> anyhow::Result<()> {
        self.inner.interval(info)
    }

    fn event(
        &mut self,
        tr: &roles::events::Transition,
        e: &roles::events::Event,
    ) -> anyhow::Result<()> {
        self.inner.event(tr, e)
    }
}

/// A unit of work: the GP run or run i.
#[derive(Clone, Copy, Debug)]
pub(super) enum Job {
    Gp,
    Run(u32),
}

impl Job {
    /// The run index (`None`: the GP run).
    pub(super) fn index(self) -> Option<u32> {
        match self {
            Job::Gp => None,
            Job::Run(i) => Some(i),
        }
    }

    /// The run folder, relative to the campaign folder.
    fn rel_dir(self) -> String {
        match self {
            Job::Gp => "gp".into(),
            Job::Run(i) => format!("runs/{i:04}"),
        }
    }

    /// Whether the run records densely at first (the detail runs and the GP run).
    fn dense(self, opts: &CampaignOptions) -> bool {
        match self {
            Job::Gp => true,
            Job::Run(i) => i < opts.detail_runs,
        }
    }

    /// The run's name in messages: its index, or `gp`.
    fn name(self) -> String {
        self.index().map_or("gp".to_string(), |i| i.to_string())
    }
}

/// Why a run could not be done: the run's own failure, or one that stops the campaign.
pub(super) enum JobError {
    /// The run failed (recorded as failed, the campaign goes on).
    Run(String),
    /// The campaign cannot go on (e.g. `rig run` refuses the scenario).
    Fatal(String),
}

/// What every run of a campaign shares.
struct Ctx<'a> {
    base: &'a Scenario,
    dir: &'a Path,
    cache: &'a Path,
    tables: Arc<GuidanceTables>,
    opts: &'a CampaignOptions,
    /// `--processes`: the `rig` executable.
    exe: Option<PathBuf>,
}

impl Ctx<'_> {
    fn scenario(&self, job: Job) -> Scenario {
        match job {
            Job::Gp => gp_run(self.base),
            Job::Run(i) => sample_run(self.base, i),
        }
    }

    /// Does one run, in process or (`--processes`) as a child `rig run`; an in-process
    /// error or panic is the run's failure.
    fn execute(&self, job: Job) -> Result<RunResult, JobError> {
        let sc = self.scenario(job);
        let dir = self.dir.join(job.rel_dir());
        if self.opts.processes {
            let exe = self
                .exe
                .as_deref()
                .ok_or_else(|| JobError::Fatal("cannot find the rig executable".into()))?;
            let child = ChildRun {
                exe,
                cache: self.cache,
                campaign_dir: self.dir,
                record_every_s: self.opts.record_every_s,
            };
            return child.execute(job, sc, &dir);
        }
        let tables = self.tables.clone();
        let dense = job.dense(self.opts);
        let opts = self.opts;
        let run = move || -> anyhow::Result<RunResult> {
            let step = sc.run.record_every_s;
            let coarse_every = ((opts.record_every_s / step).round() as u64).max(1);
            let mut sink = CampaignSink {
                inner: FolderSink::create(&dir, &sc)?,
                calls: 0,
                coarse_every,
                dense_until_s: if dense {
                    opts.dense_days * frames::consts::DAY_S
                } else {
                    0.0
                },
            };
            let mut lp = closed_loop::closed_loop(&sc, tables)?;
            let result = lp.run(&mut sink)?;
            sink.inner.finish(&result)?;
            Ok(result)
        };
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
            Ok(Ok(r)) => Ok(r),
            Ok(Err(e)) => Err(JobError::Run(format!("{e:#}"))),
            Err(p) => {
                let msg = p
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown payload".into());
                Err(JobError::Run(format!("panic: {msg}")))
            }
        }
    }
}

/// Runs (or resumes) a campaign; returns the summary of the folder afterwards.
pub fn run_campaign(
    file: &Path,
    cache: &Path,
    opts: &CampaignOptions,
) -> anyhow::Result<CampaignSummary> {
    let start = Instant::now();
    let base = load_base(file, opts)?;
    let id = CampaignId {
        scenario_file: file.display().to_string(),
        scenario_hash: scenario_hash(&base)?,
        seed: base.dispersions.seed,
        runs: base.dispersions.runs,
        shard: opts.shard,
    };
    let dir = opts
        .out
        .clone()
        .unwrap_or_else(|| default_campaign_dir(file, opts.shard));
    open_folder(&dir, &id, &base)?;
    let log_path = dir.join("runs.jsonl");
    let mut log = open_log(&log_path)?;
    let todo = jobs_to_do(&log_path, &id, opts)?;
    let tables = tables_for(&base, cache)?;
    let ctx = Ctx {
        base: &base,
        dir: &dir,
        cache,
        tables,
        opts,
        exe: if opts.processes {
            Some(std::env::current_exe().context("locating the rig executable")?)
        } else {
            None
        },
    };
    let bar = progress_bar(opts.progress, todo.len() as u64);
    let fatal = run_jobs(&ctx, &todo, &mut log, &log_path, &bar);
    bar.finish_and_clear();
    if let Some(m) = fatal? {
        bail!(UsageError(format!("rig mc --processes: {m}")));
    }
    let mut summary = Campaign::load(&dir)?.summary();
    summary.wall_s = start.elapsed().as_secs_f64();
    fs::write(
        dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    Ok(summary)
}

/// The campaign's base scenario (`--runs` applied), refused when `--record-every-s` is not
/// a positive multiple of its record interval.
fn load_base(file: &Path, opts: &CampaignOptions) -> anyhow::Result<Scenario> {
    let mut base = Scenario::load(file)?;
    if let Some(n) = opts.runs {
        base.dispersions.runs = n;
    }
    if !(opts.record_every_s > 0.0 && opts.record_every_s.is_finite()) {
        bail!(UsageError(format!(
            "--record-every-s {} must be > 0",
            opts.record_every_s
        )));
    }
    let step = base.run.record_every_s;
    let ratio = opts.record_every_s / step;
    if (ratio - ratio.round()).abs() > 1e-9 || ratio < 1.0 {
        bail!(UsageError(format!(
            "--record-every-s {} must be a multiple of the scenario's run.record_every_s = {step}",
            opts.record_every_s
        )));
    }
    Ok(base)
}

/// Creates the campaign folder `dir` with `campaign.json` and `base.resolved.toml`, or
/// checks that the folder holds this very campaign and shard (a resume).
fn open_folder(dir: &Path, id: &CampaignId, base: &Scenario) -> anyhow::Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("campaign folder {}", dir.display()))?;
    match read_id(dir)? {
        Some(old) if !(old.same_campaign(id) && old.shard == id.shard) => {
            bail!(UsageError(format!(
                "{} holds another campaign (scenario hash {} seed {} runs {} shard {}; this one: {} {} {} {}): choose another --out",
                dir.display(),
                old.scenario_hash,
                old.seed,
                old.runs,
                old.shard.map_or("-".into(), |s| s.to_string()),
                id.scenario_hash,
                id.seed,
                id.runs,
                id.shard.map_or("-".into(), |s| s.to_string()),
            )))
        }
        Some(_) => {}
        None => {
            fs::write(dir.join("campaign.json"), serde_json::to_string_pretty(id)?)?;
            fs::write(dir.join("base.resolved.toml"), toml::to_string(base)?)?;
        }
    }
    Ok(())
}

/// The runs not yet recorded in `runs.jsonl` (the GP run first, when this folder holds
/// it); with `--retry-failed` also those recorded as failed.
fn jobs_to_do(
    log_path: &Path,
    id: &CampaignId,
    opts: &CampaignOptions,
) -> anyhow::Result<Vec<Job>> {
    let (done, gp_done) = read_entries(log_path)?;
    let finished = |e: &RunEntry| e.status == RunStatus::Ok || !opts.retry_failed;
    let mut todo: Vec<Job> = Vec::new();
    if opts.gp && id.holds_gp() && !gp_done.as_ref().is_some_and(finished) {
        todo.push(Job::Gp);
    }
    todo.extend(
        id.indices()
            .into_iter()
            .filter(|i| !done.get(i).is_some_and(finished))
            .map(Job::Run),
    );
    Ok(todo)
}

/// Does the runs `todo` on `opts.jobs` threads, appending each one's entry to `log` as it
/// ends. Returns the error that stopped the campaign, if any (the runs under way finish,
/// no new one starts); an error writing the log stops it too and is returned as such.
fn run_jobs(
    ctx: &Ctx<'_>,
    todo: &[Job],
    log: &mut File,
    log_path: &Path,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<Option<String>> {
    let next = AtomicUsize::new(0);
    let abort = AtomicBool::new(false);
    let fatal: Mutex<Option<String>> = Mutex::new(None);
    let jobs = ctx.opts.jobs.max(1).min(todo.len().max(1));
    let (tx, rx) = mpsc::channel::<(Job, Result<RunResult, String>)>();
    let mut failed_now = 0u32;
    let write_result = std::thread::scope(|s| -> anyhow::Result<()> {
        for _ in 0..jobs {
            let tx = tx.clone();
            let (next, abort, fatal) = (&next, &abort, &fatal);
            s.spawn(move || worker(ctx, todo, next, abort, fatal, tx));
        }
        drop(tx);
        for (job, outcome) in rx {
            let entry = match outcome {
                Ok(r) => RunEntry {
                    index: job.index(),
                    status: RunStatus::Ok,
                    result: Some(r),
                    error: None,
                    run_dir: job.rel_dir(),
                },
                Err(m) => {
                    failed_now += 1;
                    bar.suspend(|| warn!("rig mc: run {} failed: {m}", job.name()));
                    RunEntry {
                        index: job.index(),
                        status: RunStatus::Failed,
                        result: None,
                        error: Some(m),
                        run_dir: job.rel_dir(),
                    }
                }
            };
            let line = serde_json::to_string(&entry)?;
            if let Err(e) = writeln!(log, "{line}").and_then(|_| log.flush()) {
                abort.store(true, Ordering::SeqCst);
                return Err(e).with_context(|| format!("{}", log_path.display()));
            }
            bar.inc(1);
            if failed_now > 0 {
                bar.set_message(format!("{failed_now} failed"));
            }
        }
        Ok(())
    });
    write_result?;
    Ok(fatal.lock().ok().and_then(|mut f| f.take()))
}

/// One worker thread: takes the next run until none is left or the campaign is stopped,
/// and sends each outcome to the log writer; a fatal error stops every worker.
fn worker(
    ctx: &Ctx<'_>,
    todo: &[Job],
    next: &AtomicUsize,
    abort: &AtomicBool,
    fatal: &Mutex<Option<String>>,
    tx: mpsc::Sender<(Job, Result<RunResult, String>)>,
) {
    loop {
        if abort.load(Ordering::SeqCst) {
            break;
        }
        let k = next.fetch_add(1, Ordering::SeqCst);
        let Some(&job) = todo.get(k) else { break };
        match ctx.execute(job) {
            Ok(r) => {
                if tx.send((job, Ok(r))).is_err() {
                    break;
                }
            }
            Err(JobError::Run(m)) => {
                if tx.send((job, Err(m))).is_err() {
                    break;
                }
            }
            Err(JobError::Fatal(m)) => {
                abort.store(true, Ordering::SeqCst);
                if let Ok(mut f) = fatal.lock() {
                    f.get_or_insert(m);
                }
                break;
            }
        }
    }
}

/// The progress bar on stderr (`on` and stderr a terminal), else a hidden one.
fn progress_bar(on: bool, len: u64) -> indicatif::ProgressBar {
    if !on || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{bar:40} {pos}/{len} runs  {elapsed_precise} elapsed  ETA {eta_precise}  {msg}",
    ) {
        bar.set_style(style);
    }
    bar
}
