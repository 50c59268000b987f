//! Monte Carlo campaigns (`rig mc`): the paper's MC row of Table 1.
//!
//! A campaign is a base scenario with a `[dispersions]` section. Run i of the campaign is
//! [`sample_run`]`(base, i)`: the base with the initial conditions and the thrust
//! fluctuation coefficients ã_k of eq. 54 drawn from a ChaCha20 generator seeded by the
//! campaign seed with stream i ([`run_rng`]), so a run's draw depends on (seed, i) only —
//! not on the thread, the shard or the order the runs are done in.
//!
//! A campaign folder holds:
//!
//! | file | content |
//! |---|---|
//! | `campaign.json` | [`CampaignId`]: scenario hash, seed, runs, shard |
//! | `base.resolved.toml` | the base scenario, every default filled in |
//! | `runs.jsonl` | one [`RunEntry`] per finished run, appended and flushed as each ends |
//! | `runs/NNNN/` | run NNNN's folder (`scenario.resolved.toml`, `records.csv`, `guidance.csv`, `result.json`) |
//! | `gp/` | the GP reference run: the base scenario without dispersion (Table 1, GP row) |
//! | `scenarios/NNNN.toml` | with `--processes`: the scenario file handed to `rig run` |
//! | `summary.json`, `report.*`, `runs.csv`, `plots/` | written by [`crate::report`] |
//!
//! Restarting `rig mc` on the same folder reads `runs.jsonl` (a torn last line — a kill
//! in mid-write — is cut off), skips every index already recorded and runs the rest.
//! A run that fails (error or panic) is recorded as failed with its message; it is rerun
//! on restart only with `--retry-failed`. The last entry of an index wins.
//!
//! Records: every run records the per-tick rows (`records.csv`) every `--record-every-s`
//! (default 3600 s); the first `--detail-runs` runs and the GP run record at the
//! scenario's `run.record_every_s` during the first `--dense-days` (the paper's zoom
//! on the first days of the torques, figs. 13 and 15), then at the coarse interval.

use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::{IsTerminal, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Instant;

use anyhow::{bail, Context};
use guidance::online::UpdateInfo;
use guidance::tables::GuidanceTables;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::closed_loop::{ClosedLoop, RunResult, Sink, TickRecord};
use crate::run::{tables_for, FolderSink};
use crate::scenario::{DispersionConfig, Scenario};
use crate::UsageError;

/// One draw of the dispersions of a run (all zero-mean Gaussian, paper §"Monte Carlo").
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Draw {
    /// [m] initial radius error δr0 (σ `r0_sigma_m`).
    pub dr0_m: f64,
    /// [deg] initial latitude φ0 (σ `phi0_sigma_deg`).
    pub dphi0_deg: f64,
    /// [m/s] initial velocity error in the local frame (r̂, t̂, n̂): signed magnitude
    /// ~ N(0, `v0_sigma_m_s`) along a direction uniform on the unit sphere.
    pub dv0_rtn_m_s: [f64; 3],
    /// [deg] initial attitude error, 3-2-1 Euler angles ψ, θ, φ (σ `euler_sigma_deg` each).
    pub euler_321_deg: [f64; 3],
    /// [deg/s] initial body rates (σ `omega_sigma_deg_s` each).
    pub omega0_deg_s: [f64; 3],
    /// [-] thrust fluctuation coefficients ã1…ã10 of eq. 54 (σ `thrust_coeff_sigma` each).
    pub thrust_coeffs: [f64; 10],
}

/// The generator of run `index` of a campaign: ChaCha20 keyed by `seed`
/// (`seed_from_u64`), stream `index`. Independent streams per run; no shared state.
pub fn run_rng(seed: u64, index: u32) -> ChaCha20Rng {
    let mut rng = ChaCha20Rng::seed_from_u64(seed);
    rng.set_stream(u64::from(index));
    rng
}

fn normal(rng: &mut ChaCha20Rng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

/// Draws one run's dispersions. The order of the draws is fixed (and part of the
/// campaign's definition): δr0, φ0, δv magnitude, δv direction (three normals,
/// normalised), ψ θ φ, ω_x ω_y ω_z, ã1…ã10. Every value is drawn even when its σ is 0,
/// so changing one σ leaves the other draws unchanged.
pub fn draw(d: &DispersionConfig, rng: &mut ChaCha20Rng) -> Draw {
    let dr0_m = d.r0_sigma_m * normal(rng);
    let dphi0_deg = d.phi0_sigma_deg * normal(rng);
    let dv_mag = d.v0_sigma_m_s * normal(rng);
    // Direction uniform on the sphere: an isotropic Gaussian vector, normalised.
    let dir = loop {
        let u = [normal(rng), normal(rng), normal(rng)];
        let n = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        if n > 1e-12 {
            break u.map(|c| c / n);
        }
    };
    let euler_321_deg = [(); 3].map(|_| d.euler_sigma_deg * normal(rng));
    let omega0_deg_s = [(); 3].map(|_| d.omega_sigma_deg_s * normal(rng));
    let thrust_coeffs = [(); 10].map(|_| d.thrust_coeff_sigma * normal(rng));
    Draw {
        dr0_m,
        dphi0_deg,
        dv0_rtn_m_s: dir.map(|c| dv_mag * c),
        euler_321_deg,
        omega0_deg_s,
        thrust_coeffs,
    }
}

/// Run `index` of the campaign defined by `base`: the base scenario with the draw of
/// [`run_rng`]`(base.dispersions.seed, index)` added to `[initial]` (δr0, φ0, δv, Euler
/// angles, body rates) and to `[plant.thrust] fluctuation_coeffs`. The result carries no
/// dispersions (`[dispersions]` at its all-zero default): it is one deterministic run,
/// which `rig run` reproduces from its `scenario.resolved.toml`.
pub fn sample_run(base: &Scenario, index: u32) -> Scenario {
    let mut rng = run_rng(base.dispersions.seed, index);
    let d = draw(&base.dispersions, &mut rng);
    let mut sc = base.clone();
    sc.dispersions = DispersionConfig::default();
    let i = &mut sc.initial;
    i.dr0_m += d.dr0_m;
    i.dphi0_deg += d.dphi0_deg;
    for k in 0..3 {
        i.dv0_rtn_m_s[k] += d.dv0_rtn_m_s[k];
        i.euler_321_deg[k] += d.euler_321_deg[k];
        i.omega0_deg_s[k] += d.omega0_deg_s[k];
    }
    for (a, da) in sc
        .plant
        .thrust
        .fluctuation_coeffs
        .iter_mut()
        .zip(d.thrust_coeffs)
    {
        *a += da;
    }
    sc
}

/// The GP reference of a campaign: the base scenario without dispersion.
pub fn gp_run(base: &Scenario) -> Scenario {
    let mut sc = base.clone();
    sc.dispersions = DispersionConfig::default();
    sc
}

/// FNV-1a (64 bit) of a byte string.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Hash of a campaign's base scenario (FNV-1a of its resolved TOML with `runs` and `seed`
/// zeroed: those two are compared separately), as 16 hex digits.
pub fn scenario_hash(base: &Scenario) -> anyhow::Result<String> {
    let mut sc = base.clone();
    sc.dispersions.runs = 0;
    sc.dispersions.seed = 0;
    let text = toml::to_string(&sc).context("serialising the scenario")?;
    Ok(format!("{:016x}", fnv1a(text.as_bytes())))
}

/// A shard: the runs i with i mod `count` = `index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, 0 ≤ index < count.
    pub index: u32,
    /// Number of shards.
    pub count: u32,
}

impl Shard {
    /// Parses `I/N`.
    pub fn parse(s: &str) -> Result<Self, UsageError> {
        let bad = || UsageError(format!("--shard `{s}`: expected I/N with 0 <= I < N"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: u32 = i.trim().parse().map_err(|_| bad())?;
        let count: u32 = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    /// True when run `i` belongs to this shard.
    pub fn holds(&self, i: u32) -> bool {
        i % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What makes two campaign folders parts of the same campaign (`campaign.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignId {
    /// The scenario file the campaign was started from (informative).
    pub scenario_file: String,
    /// [`scenario_hash`] of the base scenario.
    pub scenario_hash: String,
    /// Campaign seed.
    pub seed: u64,
    /// Number of runs of the whole campaign.
    pub runs: u32,
    /// The shard this folder holds (`None`: all runs, or a merge).
    pub shard: Option<Shard>,
}

impl CampaignId {
    /// The run indices this folder is meant to hold.
    pub fn indices(&self) -> Vec<u32> {
        (0..self.runs)
            .filter(|i| self.shard.is_none_or(|s| s.holds(*i)))
            .collect()
    }

    /// True when this folder holds the GP reference run (unsharded, or shard 0).
    pub fn holds_gp(&self) -> bool {
        self.shard.is_none_or(|s| s.index == 0)
    }

    /// Same campaign (hash, seed, runs), whatever the shard.
    pub fn same_campaign(&self, o: &CampaignId) -> bool {
        self.scenario_hash == o.scenario_hash && self.seed == o.seed && self.runs == o.runs
    }
}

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

/// The six quantities of Table 1.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Quantities {
    /// [km] Δr_f.
    pub dr_km: f64,
    /// [deg] Δφ_f.
    pub dphi_deg: f64,
    /// [m/s] Δv_rf.
    pub dvr_m_s: f64,
    /// [m/s] Δv_tf.
    pub dvt_m_s: f64,
    /// [m/s] Δv_nf.
    pub dvn_m_s: f64,
    /// [d] t_f.
    pub tf_days: f64,
}

impl Quantities {
    /// The quantities of one run.
    pub fn of(r: &RunResult) -> Self {
        Self {
            dr_km: r.dr_km,
            dphi_deg: r.dphi_deg,
            dvr_m_s: r.dvr_m_s,
            dvt_m_s: r.dvt_m_s,
            dvn_m_s: r.dvn_m_s,
            tf_days: r.tf_days,
        }
    }

    /// As an array in the column order of Table 1.
    pub fn to_array(self) -> [f64; 6] {
        [
            self.dr_km,
            self.dphi_deg,
            self.dvr_m_s,
            self.dvt_m_s,
            self.dvn_m_s,
            self.tf_days,
        ]
    }

    /// From an array in the column order of Table 1.
    pub fn from_array(a: [f64; 6]) -> Self {
        Self {
            dr_km: a[0],
            dphi_deg: a[1],
            dvr_m_s: a[2],
            dvt_m_s: a[3],
            dvn_m_s: a[4],
            tf_days: a[5],
        }
    }
}

/// Mean and sample standard deviation (n − 1 in the denominator; 0 for n < 2) of each
/// quantity over `results`, accumulated in the order given.
pub fn mean_std<'a>(results: impl IntoIterator<Item = &'a RunResult>) -> (Quantities, Quantities) {
    let rows: Vec<[f64; 6]> = results
        .into_iter()
        .map(|r| Quantities::of(r).to_array())
        .collect();
    let n = rows.len();
    let mut mean = [0.0; 6];
    let mut std = [0.0; 6];
    if n == 0 {
        return (Quantities::from_array(mean), Quantities::from_array(std));
    }
    for k in 0..6 {
        mean[k] = rows.iter().map(|r| r[k]).sum::<f64>() / n as f64;
        if n > 1 {
            let ss: f64 = rows.iter().map(|r| (r[k] - mean[k]).powi(2)).sum();
            std[k] = (ss / (n - 1) as f64).sqrt();
        }
    }
    (Quantities::from_array(mean), Quantities::from_array(std))
}

/// A failed run, for the summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// Run index (`None`: the GP run).
    pub index: Option<u32>,
    /// Its error message.
    pub error: String,
}

/// [s] lockstep input deadline of a `--processes` run: covers the longest re-plan the
/// guidance may do on a sampling tick (direct attempt, three continuation steps and the final
/// solve, each with a bounded Newton count and integrator step budget), which the attitude,
/// wheels and plant processes wait for in turn. Measured: 1–5 s per re-plan on this machine;
/// with the default 1 s, 2 of 4 `--processes` runs faulted on a re-plan tick.
pub const REPLAN_DEADLINE_S: f64 = 60.0;

/// The JSON of `rig mc --json` (and `summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CampaignSummary {
    /// Runs this folder is meant to hold (the shard's share of the campaign).
    pub runs: u32,
    /// Runs finished with a result.
    pub completed: u32,
    /// Runs recorded as failed.
    pub failed: u32,
    /// Ok runs that reached τ = 1.
    pub reached_tau1: u32,
    /// Mean of each quantity over the completed runs (index order).
    pub mean: Quantities,
    /// Sample standard deviation of each quantity over the completed runs.
    pub std: Quantities,
    /// [s] wall time of this invocation (0 for a summary regenerated from records).
    pub wall_s: f64,
    /// [s] sum of the runs' own loop wall times (in-process) over the completed runs.
    pub runs_wall_s: f64,
    /// The GP reference run (None when this folder does not hold it or it failed).
    pub gp: Option<Quantities>,
    /// Whether the GP run reached τ = 1.
    pub gp_reached_tau1: Option<bool>,
    /// Runs of the whole campaign.
    pub campaign_runs: u32,
    /// The shard (`I/N`) or none.
    pub shard: Option<String>,
    /// Campaign seed.
    pub seed: u64,
    /// Campaign folder.
    pub dir: String,
    /// Failed runs with their messages.
    pub failures: Vec<Failure>,
    /// Indices of ok runs that did not reach τ = 1.
    pub not_reached_tau1: Vec<u32>,
}

/// A campaign folder's contents as read back.
pub struct Campaign {
    /// The folder.
    pub dir: PathBuf,
    /// Its `campaign.json`.
    pub id: CampaignId,
    /// The last entry of each index, in index order (GP excluded).
    pub entries: BTreeMap<u32, RunEntry>,
    /// The GP entry, if recorded.
    pub gp: Option<RunEntry>,
}

impl Campaign {
    /// Reads a campaign folder (`campaign.json`, `runs.jsonl`).
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let id = read_id(dir)?.with_context(|| {
            format!(
                "{}: no campaign.json (not a campaign folder)",
                dir.display()
            )
        })?;
        let (entries, gp) = read_entries(&dir.join("runs.jsonl"))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            id,
            entries,
            gp,
        })
    }

    /// The summary of what is recorded (`wall_s` = 0).
    pub fn summary(&self) -> CampaignSummary {
        let wanted = self.id.indices();
        let ok: Vec<&RunEntry> = wanted
            .iter()
            .filter_map(|i| self.entries.get(i))
            .filter(|e| e.status == RunStatus::Ok && e.result.is_some())
            .collect();
        let results: Vec<&RunResult> = ok.iter().filter_map(|e| e.result.as_ref()).collect();
        let (mean, std) = mean_std(results.iter().copied());
        let failures: Vec<Failure> = self
            .gp
            .iter()
            .chain(wanted.iter().filter_map(|i| self.entries.get(i)))
            .filter(|e| e.status == RunStatus::Failed)
            .map(|e| Failure {
                index: e.index,
                error: e.error.clone().unwrap_or_default(),
            })
            .collect();
        let gp_result = self.gp.as_ref().and_then(|e| e.result.as_ref());
        CampaignSummary {
            runs: wanted.len() as u32,
            completed: results.len() as u32,
            failed: failures.iter().filter(|f| f.index.is_some()).count() as u32,
            reached_tau1: results.iter().filter(|r| r.reached_tau1).count() as u32,
            mean,
            std,
            wall_s: 0.0,
            runs_wall_s: results.iter().map(|r| r.wall_s).sum(),
            gp: gp_result.map(Quantities::of),
            gp_reached_tau1: gp_result.map(|r| r.reached_tau1),
            campaign_runs: self.id.runs,
            shard: self.id.shard.map(|s| s.to_string()),
            seed: self.id.seed,
            dir: self.dir.display().to_string(),
            failures,
            not_reached_tau1: ok
                .iter()
                .filter(|e| e.result.as_ref().is_some_and(|r| !r.reached_tau1))
                .filter_map(|e| e.index)
                .collect(),
        }
    }
}

fn read_id(dir: &Path) -> anyhow::Result<Option<CampaignId>> {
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
fn open_log(path: &Path) -> anyhow::Result<File> {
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
}

/// A unit of work: the GP run or run i.
#[derive(Clone, Copy, Debug)]
enum Job {
    Gp,
    Run(u32),
}

impl Job {
    fn index(self) -> Option<u32> {
        match self {
            Job::Gp => None,
            Job::Run(i) => Some(i),
        }
    }

    fn rel_dir(self) -> String {
        match self {
            Job::Gp => "gp".into(),
            Job::Run(i) => format!("runs/{i:04}"),
        }
    }

    fn dense(self, opts: &CampaignOptions) -> bool {
        match self {
            Job::Gp => true,
            Job::Run(i) => i < opts.detail_runs,
        }
    }
}

/// Lines of a failed `rig run`'s stderr kept in its `runs.jsonl` entry.
const STDERR_LINES_KEPT: usize = 4;

/// Why a run could not be done: the run's own failure, or one that stops the campaign.
enum JobError {
    Run(String),
    Fatal(String),
}

struct Ctx<'a> {
    base: &'a Scenario,
    dir: &'a Path,
    cache: &'a Path,
    tables: Arc<GuidanceTables>,
    opts: &'a CampaignOptions,
    exe: Option<PathBuf>,
}

impl Ctx<'_> {
    fn scenario(&self, job: Job) -> Scenario {
        match job {
            Job::Gp => gp_run(self.base),
            Job::Run(i) => sample_run(self.base, i),
        }
    }

    fn execute(&self, job: Job) -> Result<RunResult, JobError> {
        let sc = self.scenario(job);
        let dir = self.dir.join(job.rel_dir());
        if self.opts.processes {
            return self.execute_process(job, sc, &dir);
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
            let mut lp = ClosedLoop::new(&sc, tables)?;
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

    /// `rig run <scenarios/NNNN.toml> --json --out <runs/NNNN> --deadline-s 60` as a child
    /// process.
    fn execute_process(
        &self,
        job: Job,
        mut sc: Scenario,
        dir: &Path,
    ) -> Result<RunResult, JobError> {
        let exe = self
            .exe
            .as_ref()
            .ok_or_else(|| JobError::Fatal("cannot find the rig executable".into()))?;
        // The child records at one interval: the coarse one.
        sc.run.record_every_s = self.opts.record_every_s;
        let sdir = self.dir.join("scenarios");
        let file = sdir.join(format!(
            "{}.toml",
            job.index().map_or("gp".to_string(), |i| format!("{i:04}"))
        ));
        let write = || -> anyhow::Result<()> {
            fs::create_dir_all(&sdir)?;
            fs::write(&file, toml::to_string(&sc)?)?;
            Ok(())
        };
        write().map_err(|e| JobError::Fatal(format!("{}: {e:#}", file.display())))?;
        let out = std::process::Command::new(exe)
            .arg("--cache-dir")
            .arg(self.cache)
            .arg("run")
            .arg(&file)
            .arg("--json")
            .arg("--out")
            .arg(dir)
            // A re-plan solves a new minimum-time transfer inside the guidance's tick (1–5 s
            // typically, bounded work ≤ ~1 min): the lockstep chain waits for it.
            .arg("--deadline-s")
            .arg(REPLAN_DEADLINE_S.to_string())
            .stdin(std::process::Stdio::null())
            .output()
            .map_err(|e| JobError::Fatal(format!("spawning {}: {e}", exe.display())))?;
        let stderr = String::from_utf8_lossy(&out.stderr);
        // The rig's own error line comes last; the faulting process's line (which names
        // the input and the tick) comes before it: keep the last few, in order.
        let mut tail: Vec<&str> = stderr
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .rev()
            .take(STDERR_LINES_KEPT)
            .collect();
        tail.reverse();
        let last_err = tail.join(" | ");
        match out.status.code() {
            Some(0) => {}
            Some(2) => {
                return Err(JobError::Fatal(format!(
                    "`rig run {}` refused the run (exit 2): {last_err}",
                    file.display()
                )))
            }
            code => {
                return Err(JobError::Run(format!(
                    "`rig run` exited with {}: {last_err}",
                    code.map_or("a signal".to_string(), |c| c.to_string())
                )))
            }
        }
        let stdout = String::from_utf8_lossy(&out.stdout);
        let line = stdout
            .lines()
            .rev()
            .find(|l| l.trim_start().starts_with('{'))
            .ok_or_else(|| JobError::Run(format!("`rig run` printed no JSON: {stdout}")))?;
        serde_json::from_str::<RunResult>(line)
            .map_err(|e| JobError::Run(format!("`rig run` JSON not understood ({e}): {line}")))
    }
}

/// Runs (or resumes) a campaign; returns the summary of the folder afterwards.
pub fn run_campaign(
    file: &Path,
    cache: &Path,
    opts: &CampaignOptions,
) -> anyhow::Result<CampaignSummary> {
    let start = Instant::now();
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
    fs::create_dir_all(&dir).with_context(|| format!("campaign folder {}", dir.display()))?;
    match read_id(&dir)? {
        Some(old) if !(old.same_campaign(&id) && old.shard == id.shard) => {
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
            fs::write(
                dir.join("campaign.json"),
                serde_json::to_string_pretty(&id)?,
            )?;
            fs::write(dir.join("base.resolved.toml"), toml::to_string(&base)?)?;
        }
    }
    let log_path = dir.join("runs.jsonl");
    let mut log = open_log(&log_path)?;
    let (done, gp_done) = read_entries(&log_path)?;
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
    let next = AtomicUsize::new(0);
    let abort = AtomicBool::new(false);
    let fatal: Mutex<Option<String>> = Mutex::new(None);
    let jobs = opts.jobs.max(1).min(todo.len().max(1));
    let (tx, rx) = mpsc::channel::<(Job, Result<RunResult, String>)>();
    let mut failed_now = 0u32;
    let write_result = std::thread::scope(|s| -> anyhow::Result<()> {
        for _ in 0..jobs {
            let tx = tx.clone();
            let (ctx, todo, next, abort, fatal) = (&ctx, &todo, &next, &abort, &fatal);
            s.spawn(move || loop {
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
            });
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
                    bar.suspend(|| {
                        eprintln!(
                            "rig mc: run {} failed: {m}",
                            job.index().map_or("gp".to_string(), |i| i.to_string())
                        )
                    });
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
    bar.finish_and_clear();
    write_result?;
    if let Some(m) = fatal.lock().ok().and_then(|mut f| f.take()) {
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

/// `rig mc` arguments: `rig mc FILE [flags]` or `rig mc merge DIR... [--out DIR]`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct McCli {
    /// `merge`: combine shard folders.
    #[command(subcommand)]
    pub command: Option<McCommand>,
    /// Scenario file with a `[dispersions]` section (e.g. scenarios/mc.toml).
    pub file: Option<PathBuf>,
    /// Number of runs (default: the scenario's `dispersions.runs`).
    #[arg(long)]
    pub runs: Option<u32>,
    /// Parallel runs (default: the available cores; with --processes, half of them).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Send each run through the four-process rig (`rig run FILE --json`) instead of
    /// stepping it in this process.
    #[arg(long)]
    pub processes: bool,
    /// Only the runs i with i mod N = I (`I/N`), e.g. one array task of a batch job.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<Shard>,
    /// Print the summary as one JSON object (and no progress bar).
    #[arg(long)]
    pub json: bool,
    /// Campaign folder (default runs/mc-<stem>, or runs/mc-<stem>-shard-IofN); rerunning
    /// on the same folder resumes.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// [s] record interval of the runs' records.csv (a multiple of run.record_every_s).
    #[arg(long, default_value_t = 3600.0)]
    pub record_every_s: f64,
    /// Runs 0..K (and the GP run) record at run.record_every_s during the first --dense-days.
    #[arg(long, default_value_t = 5)]
    pub detail_runs: u32,
    /// [d] dense recording window of the detail runs.
    #[arg(long, default_value_t = 2.0)]
    pub dense_days: f64,
    /// Rerun the runs recorded as failed.
    #[arg(long)]
    pub retry_failed: bool,
    /// Do not run the GP reference (the base scenario without dispersion).
    #[arg(long)]
    pub no_gp: bool,
    /// Do not write the report (tables, CSV, plots) at the end.
    #[arg(long)]
    pub no_report: bool,
    /// Skip only the plots of the report.
    #[arg(long)]
    pub no_plots: bool,
}

/// Subcommands of `rig mc`.
#[derive(clap::Subcommand, Debug)]
pub enum McCommand {
    /// Combine shard folders of one campaign (same scenario hash, seed and runs).
    Merge {
        /// Shard folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Merged folder (default runs/mc-<stem>-merged).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as one JSON object.
        #[arg(long)]
        json: bool,
        /// Do not write the report at the end.
        #[arg(long)]
        no_report: bool,
        /// Skip only the plots of the report.
        #[arg(long)]
        no_plots: bool,
    },
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    Shard::parse(s).map_err(|e| e.0)
}

fn print_outcome(
    summary: &CampaignSummary,
    dir: &Path,
    cache: &Path,
    json: bool,
    report: bool,
    plots: bool,
) -> anyhow::Result<()> {
    let text = if report {
        Some(crate::report::write_report(dir, cache, plots)?.text)
    } else {
        None
    };
    if json {
        println!("{}", serde_json::to_string(summary)?);
    } else if let Some(t) = text {
        print!("{t}");
        println!("folder {}", dir.display());
    } else {
        println!(
            "{} of {} runs completed ({} failed, {} reached tau = 1); wall {:.1} s; folder {}",
            summary.completed,
            summary.runs,
            summary.failed,
            summary.reached_tau1,
            summary.wall_s,
            dir.display()
        );
    }
    Ok(())
}

/// `rig mc ...`.
pub fn main(cli: &McCli, cache: &Path) -> anyhow::Result<()> {
    if let Some(McCommand::Merge {
        dirs,
        out,
        json,
        no_report,
        no_plots,
    }) = &cli.command
    {
        let out = match out {
            Some(o) => o.clone(),
            None => {
                let first = Campaign::load(&dirs[0])?;
                let stem = Path::new(&first.id.scenario_file)
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("mc")
                    .to_string();
                PathBuf::from("runs").join(format!("mc-{stem}-merged"))
            }
        };
        let summary = merge(dirs, &out)?;
        return print_outcome(&summary, &out, cache, *json, !no_report, !no_plots);
    }
    let Some(file) = &cli.file else {
        bail!(UsageError(
            "rig mc: give a scenario file (rig mc FILE) or `rig mc merge DIR...`".into()
        ));
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let opts = CampaignOptions {
        runs: cli.runs,
        jobs: cli.jobs.unwrap_or(if cli.processes {
            (cores / 2).max(1)
        } else {
            cores
        }),
        processes: cli.processes,
        shard: cli.shard,
        out: cli.out.clone(),
        record_every_s: cli.record_every_s,
        detail_runs: cli.detail_runs,
        dense_days: cli.dense_days,
        retry_failed: cli.retry_failed,
        gp: !cli.no_gp,
        progress: !cli.json,
    };
    let dir = opts
        .out
        .clone()
        .unwrap_or_else(|| default_campaign_dir(file, opts.shard));
    let summary = run_campaign(file, cache, &opts)?;
    print_outcome(
        &summary,
        &dir,
        cache,
        cli.json,
        !cli.no_report,
        !cli.no_plots,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's dispersions (MC section).
    fn paper() -> DispersionConfig {
        DispersionConfig {
            runs: 100,
            seed: 7,
            r0_sigma_m: 10e3,
            phi0_sigma_deg: 0.085,
            v0_sigma_m_s: 30.0,
            euler_sigma_deg: 10.0,
            omega_sigma_deg_s: 10.0,
            thrust_coeff_sigma: 0.01,
        }
    }

    /// Draws for the moment checks.
    const N_DRAWS: usize = 40_000;
    /// A sample moment is within this many of its standard errors of the truth.
    const Z_MAX: f64 = 5.0;

    /// Mean, standard deviation of a sample.
    fn moments(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let m = x.iter().sum::<f64>() / n;
        let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, v.sqrt())
    }

    /// Checks a Gaussian sample of σ `sigma` against its zero mean (standard error σ/√n) and
    /// its σ (standard error of s ≈ σ/√(2n)).
    fn check_gaussian(name: &str, x: &[f64], sigma: f64) {
        let n = x.len() as f64;
        let (m, s) = moments(x);
        assert!(
            m.abs() < Z_MAX * sigma / n.sqrt(),
            "{name}: mean {m} (σ {sigma})"
        );
        assert!(
            (s - sigma).abs() < Z_MAX * sigma / (2.0 * n).sqrt(),
            "{name}: std {s} vs σ {sigma}"
        );
    }

    fn draws() -> Vec<Draw> {
        let d = paper();
        (0..N_DRAWS as u32)
            .map(|i| draw(&d, &mut run_rng(d.seed, i)))
            .collect()
    }

    #[test]
    fn moments_of_the_draws_match_the_papers_sigmas() {
        let d = paper();
        let w = draws();
        check_gaussian(
            "dr0",
            &w.iter().map(|x| x.dr0_m).collect::<Vec<_>>(),
            d.r0_sigma_m,
        );
        check_gaussian(
            "phi0",
            &w.iter().map(|x| x.dphi0_deg).collect::<Vec<_>>(),
            d.phi0_sigma_deg,
        );
        for k in 0..3 {
            check_gaussian(
                "euler",
                &w.iter().map(|x| x.euler_321_deg[k]).collect::<Vec<_>>(),
                d.euler_sigma_deg,
            );
            check_gaussian(
                "omega",
                &w.iter().map(|x| x.omega0_deg_s[k]).collect::<Vec<_>>(),
                d.omega_sigma_deg_s,
            );
        }
        for k in 0..10 {
            check_gaussian(
                "a_k",
                &w.iter().map(|x| x.thrust_coeffs[k]).collect::<Vec<_>>(),
                d.thrust_coeff_sigma,
            );
        }
    }

    #[test]
    fn velocity_error_has_sigma_magnitude_and_isotropic_direction() {
        let d = paper();
        let w = draws();
        let n = N_DRAWS as f64;
        // |δv|² = m² with m ~ N(0, σ): E = σ², Var = 2σ⁴ (closed form for a Gaussian).
        let sq: Vec<f64> = w
            .iter()
            .map(|x| x.dv0_rtn_m_s.iter().map(|c| c * c).sum())
            .collect();
        let (m2, _) = moments(&sq);
        let s2 = d.v0_sigma_m_s.powi(2);
        assert!(
            (m2 - s2).abs() < Z_MAX * (2.0f64).sqrt() * s2 / n.sqrt(),
            "E|dv|^2 = {m2} vs {s2}"
        );
        // Uniform direction: each component of the unit vector has mean 0 and E[u_k²] = 1/3,
        // Var(u_k²) = E[u⁴] − 1/9 = 1/5 − 1/9 (moments of the uniform sphere).
        for k in 0..3 {
            let u: Vec<f64> = w
                .iter()
                .map(|x| {
                    let v = x.dv0_rtn_m_s;
                    v[k] / (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
                })
                .collect();
            let (mu, _) = moments(&u);
            assert!(
                mu.abs() < Z_MAX * (1.0f64 / 3.0).sqrt() / n.sqrt(),
                "u{k} mean {mu}"
            );
            let u2: Vec<f64> = u.iter().map(|c| c * c).collect();
            let (m, _) = moments(&u2);
            let sd = (1.0f64 / 5.0 - 1.0 / 9.0).sqrt();
            assert!(
                (m - 1.0 / 3.0).abs() < Z_MAX * sd / n.sqrt(),
                "E u{k}^2 = {m}"
            );
        }
    }

    #[test]
    fn same_seed_and_index_give_the_same_run_and_others_differ() {
        let base = Scenario {
            dispersions: paper(),
            ..Scenario::default()
        };
        let a = sample_run(&base, 3);
        assert_eq!(a, sample_run(&base, 3));
        assert_ne!(a, sample_run(&base, 4));
        let mut other = base.clone();
        other.dispersions.seed += 1;
        assert_ne!(a, sample_run(&other, 3));
        // The draw lands in the scenario, and the sampled scenario carries no dispersion.
        let w = draw(&base.dispersions, &mut run_rng(base.dispersions.seed, 3));
        assert_eq!(a.initial.dr0_m, w.dr0_m);
        assert_eq!(a.initial.omega0_deg_s, w.omega0_deg_s);
        assert_eq!(a.plant.thrust.fluctuation_coeffs, w.thrust_coeffs);
        assert_eq!(a.dispersions, DispersionConfig::default());
    }

    #[test]
    fn a_zero_sigma_leaves_the_other_draws_unchanged() {
        let d = paper();
        let mut no_rates = d.clone();
        no_rates.omega_sigma_deg_s = 0.0;
        let a = draw(&d, &mut run_rng(d.seed, 11));
        let b = draw(&no_rates, &mut run_rng(d.seed, 11));
        assert_eq!(b.omega0_deg_s, [0.0; 3]);
        assert_eq!(a.thrust_coeffs, b.thrust_coeffs);
        assert_eq!(a.dv0_rtn_m_s, b.dv0_rtn_m_s);
    }

    #[test]
    fn shards_partition_the_runs() {
        let mut seen = vec![0u32; 23];
        for k in 0..4 {
            let id = CampaignId {
                scenario_file: String::new(),
                scenario_hash: String::new(),
                seed: 0,
                runs: 23,
                shard: Some(Shard { index: k, count: 4 }),
            };
            for i in id.indices() {
                seen[i as usize] += 1;
            }
        }
        assert!(seen.iter().all(|&c| c == 1), "{seen:?}");
        assert_eq!(
            Shard::parse("3/10").unwrap(),
            Shard {
                index: 3,
                count: 10
            }
        );
        assert!(Shard::parse("10/10").is_err() && Shard::parse("1/0").is_err());
    }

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

    #[test]
    fn mean_std_against_hand_values() {
        // Values 1, 2, 3, 4: mean 2.5, sample variance 5/3 (by hand).
        let mk = |v: f64| RunResult {
            dr_km: v,
            dphi_deg: v,
            dvr_m_s: v,
            dvt_m_s: v,
            dvn_m_s: v,
            tf_days: v,
            wall_s: 0.0,
            ticks: 0,
            guidance_intervals: 0,
            reached_tau1: true,
            max_torque_nm: [0.0; 3],
            max_pointing_err_deg_after_1h: 0.0,
            mass_final_kg: 0.0,
            final_polar: [0.0; 6],
        };
        let rs: Vec<RunResult> = [1.0, 2.0, 3.0, 4.0].map(mk).to_vec();
        let (m, s) = mean_std(&rs);
        assert_eq!(m.dr_km, 2.5);
        assert!((s.tf_days - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    }
}
