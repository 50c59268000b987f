//! `rig run FILE` (the default mode): the scenario through four processes — `plant`,
//! `guidance`, `attitude`, `wheels` — in deterministic lockstep over iceoryx2, with health
//! monitoring. The results are bit-identical to `rig run FILE --inprocess`.
//!
//! What the rig does, in order:
//! 1. Loads the scenario and the guidance tables, resolves every role's configuration
//!    (the same functions as the in-process loop: `plant_config`, `initial_state`) and
//!    writes it to `<run>/roles.toml` (checked to read back equal); creates the run folder
//!    with [`FolderSink`] (resolved scenario, the CSV headers).
//! 2. Removes what crashed runs left: on every default prefix (`rig<pid>_`, `ring<pid>_`)
//!    whose process is gone, and on this run's prefix (a fresh `rig<pid>_`, or `--prefix`):
//!    dead nodes' resources (`node::stale::sweep`), then the prefix's leftover files.
//! 3. Starts the four binaries found next to the `rig` executable, each pinned to `--cpu`
//!    (default 0: lockstep processes take turns, one CPU avoids the VM's ~35 µs cross-CPU
//!    wake-up); for `--external ROLE` it prints the exact command line instead and waits.
//! 4. Waits for every role's `Starting` heartbeat (so every subscriber exists before the
//!    first tick), then publishes `RunControl::Start` with the run id, the role file's hash,
//!    the tick range and the input deadline.
//! 5. Monitors until the plant exits: child exits (`waitpid`), heartbeats (a `Faulted`
//!    state, or silence longer than [`heartbeat_timeout`]), dead nodes (`Node::list`).
//!    Any of them during the run is a **fault**: the rig names the service, sends Abort,
//!    stops the others (SIGTERM, SIGKILL after [`KILL_GRACE`]), writes `fault.json`, keeps
//!    every record written so far (the plant and guidance append each row with one `write`)
//!    and fails.
//! 6. After the plant's clean exit: reads its `result.json`, sends Stop, collects the final
//!    heartbeats into `health.json`, prints the result (`--json`: the in-process fields plus
//!    `run_dir`, `wall_total_s`, `prefix`, `health`).
//!
//! Records: the plant writes `records.csv` and `result.json`, guidance `guidance.csv`,
//! in `FolderSink`'s formats (the end-to-end tests compare them byte for byte with an
//! in-process run). Nothing per tick crosses to the rig: it wakes every
//! [`MONITOR_PERIOD`] only.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use ipc_types::{
    create_node, open_heartbeat, open_run_control, rig_config, Header, Heartbeat, ProcessState,
    Reason, RejectCounter, Role, RunCommand, RunControl, RunMode, TopicPublisher, TopicSubscriber,
};
use node::config::role_file_hash;
use node::lockstep::DEFAULT_INPUT_DEADLINE_S;
use node::{tick_time_s, NodeArgs, RunSection, ROLE_FILE_NAME};
use serde::{Deserialize, Serialize};
use timing::{Clock, MonotonicClock};

use crate::closed_loop::{initial_state, plant_config, RunResult};
use crate::run::{default_run_dir, tables_for, FolderSink};
use crate::scenario::{RunModeConfig, Scenario};
use crate::serial_rig::{self, WheelSimProcess};
use crate::UsageError;

/// The four lockstep roles, in start order.
pub const ROLES: [Role; 4] = [Role::Plant, Role::Guidance, Role::Attitude, Role::Wheels];

/// How often the rig looks at its processes.
pub const MONITOR_PERIOD: Duration = Duration::from_millis(10);
/// How often the rig lists the prefix's nodes for dead ones.
pub const SWEEP_PERIOD: Duration = Duration::from_millis(200);
/// After Stop/Abort: how long the processes get to exit before SIGTERM, and after SIGTERM
/// before SIGKILL.
pub const KILL_GRACE: Duration = Duration::from_secs(3);

/// Options of the lockstep mode of `rig run`.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct LockstepArgs {
    /// Roles left to processes started elsewhere (`plant`, `guidance`, `attitude`,
    /// `wheels`; repeat or comma-separate): the rig prints the exact command line for each
    /// and waits for it (`--start-timeout-s`).
    #[arg(long, value_delimiter = ',', value_parser = parse_role)]
    pub external: Vec<Role>,
    /// iceoryx2 prefix of this rig (default `rig<pid>_`): rigs with different prefixes run
    /// side by side without cross-talk.
    #[arg(long)]
    pub prefix: Option<String>,
    /// CPU every lockstep process is pinned to, or `none`.
    #[arg(long, default_value = "0")]
    pub cpu: node::cli::Cpu,
    /// Input deadline of every lockstep wait, in seconds; a miss is a fault.
    #[arg(long, default_value_t = DEFAULT_INPUT_DEADLINE_S)]
    pub deadline_s: f64,
    /// Seconds to wait for the processes (external ones included) to come up.
    #[arg(long, default_value_t = 120.0)]
    pub start_timeout_s: f64,
    /// Test only: the wheels publish one NaN telemetry at this tick (see the `wheels` binary).
    #[arg(long, hide = true)]
    pub inject_nan_at_tick: Option<u64>,
    /// Test only (real time): attitude sleeps this many µs before answering a state.
    #[arg(long, hide = true, default_value_t = 0)]
    pub inject_delay_us: u64,
    /// Test only: the delay at the ticks that are multiples of this.
    #[arg(long, hide = true, default_value_t = 1)]
    pub inject_delay_every: u64,
}

impl Default for LockstepArgs {
    fn default() -> Self {
        Self {
            external: Vec::new(),
            prefix: None,
            cpu: node::cli::Cpu(Some(0)),
            deadline_s: DEFAULT_INPUT_DEADLINE_S,
            start_timeout_s: 120.0,
            inject_nan_at_tick: None,
            inject_delay_us: 0,
            inject_delay_every: 1,
        }
    }
}

/// Parses a role name (`plant`, `guidance`, `attitude`, `wheels`).
pub fn parse_role(s: &str) -> Result<Role, String> {
    ROLES
        .iter()
        .copied()
        .find(|r| r.slug() == s)
        .ok_or_else(|| format!("`{s}` is not a role (plant, guidance, attitude, wheels)"))
}

/// The role file's sections as the rig writes them (each process reads its own with its
/// library's types; see `node::config`).
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct RoleFileOut {
    /// Common run settings.
    pub run: RunSection,
    /// The plant's configuration and initial state.
    pub plant: PlantSection,
    /// Guidance: mission, table options, online settings.
    pub guidance: GuidanceSection,
    /// PD-RM settings.
    pub attitude: attitude::AttitudeConfig,
    /// Wheel model settings.
    pub wheels: wheels::WheelsConfig,
    /// Real-time runs only: time scale and the scenario's `[realtime]` settings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<node::realtime::RealtimeSection>,
    /// Segments only (`--from-checkpoint`): every role's part of the checkpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segment: Option<SegmentOut>,
}

/// `[segment]` of the role file: a checkpoint split by role (see `node::segment`).
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct SegmentOut {
    /// First tick of the segment.
    pub tick: u64,
    /// The command in force at that tick.
    pub cmd: node::segment::SegmentCommand,
    /// Truth plant.
    pub plant: plant::PlantCheckpoint,
    /// Online guidance.
    pub guidance: guidance::online::OnlineState,
    /// Attitude controller.
    pub attitude: attitude::ControllerState,
    /// Wheels.
    pub wheels: wheels::WheelsSnapshot,
}

impl SegmentOut {
    /// Splits a checkpoint written by an earlier run of the scenario whose tables are
    /// `tables` (refused with other tables, as the in-process segment does).
    pub fn of(
        c: &crate::closed_loop::LoopCheckpoint,
        tables: &guidance::tables::GuidanceTables,
    ) -> anyhow::Result<Self> {
        let key = guidance::tables::cache_key(&tables.params, &tables.options);
        if c.tables_key != key {
            bail!(
                "checkpoint was written with guidance tables {:016x}, this scenario uses {key:016x}",
                c.tables_key
            );
        }
        Ok(Self {
            tick: c.tick,
            cmd: node::segment::SegmentCommand::of(&c.cmd.to_command()?),
            plant: c.plant,
            guidance: c.guidance,
            attitude: c.controller,
            wheels: c.wheels.clone(),
        })
    }
}

/// `[plant]` of the role file.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct PlantSection {
    /// `closed_loop::plant_config` of the scenario.
    pub config: plant::PlantConfig,
    /// `closed_loop::initial_state` of the scenario.
    pub initial: plant::PlantState,
}

/// `[guidance]` of the role file.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct GuidanceSection {
    /// Mission parameters.
    pub mission: guidance::mission::MissionParams,
    /// Table options.
    pub tables: guidance::tables::TableOptions,
    /// Online VTD-NOG settings.
    pub online: guidance::online::OnlineConfig,
}

/// \[s\] the time before which the run stops: `ClosedLoop`'s rule (`stop_after_days`
/// capped by `max_duration_days`, or the latter when 0).
pub fn stop_time_s(sc: &Scenario) -> f64 {
    let max_t = sc.run.max_duration_days * frames::consts::DAY_S;
    if sc.run.stop_after_days > 0.0 {
        (sc.run.stop_after_days * frames::consts::DAY_S).min(max_t)
    } else {
        max_t
    }
}

/// \[tick\] first tick that does not run: the smallest `k` with `k·Δt ≥ stop_t` (the plant's
/// check `tick_time_s(k) ≥ stop_t`, evaluated exactly).
pub fn tick_end(stop_t_s: f64, dt_s: f64) -> u64 {
    let mut k = (stop_t_s / dt_s).ceil().max(0.0) as u64;
    while k > 0 && tick_time_s(k - 1, dt_s) >= stop_t_s {
        k -= 1;
    }
    while tick_time_s(k, dt_s) < stop_t_s {
        k += 1;
    }
    k
}

/// The resolved role file of a scenario (run folder `run_dir`, absolute).
pub fn role_file(
    sc: &Scenario,
    tables: &guidance::tables::GuidanceTables,
    run_dir: &Path,
) -> RoleFileOut {
    let dt = sc.run.control_period_s;
    RoleFileOut {
        run: RunSection {
            control_period_s: dt,
            stop_t_s: stop_time_s(sc),
            record_every_ticks: ((sc.run.record_every_s / dt).round() as u64).max(1),
            mu_m3_s2: sc.mission.mu_m3_s2,
            r_geo_m: sc.mission.r_geo_m,
            run_dir: run_dir.to_path_buf(),
        },
        plant: PlantSection {
            config: plant_config(sc, tables),
            initial: initial_state(sc, tables),
        },
        guidance: GuidanceSection {
            mission: sc.mission,
            tables: sc.tables,
            online: sc.guidance,
        },
        attitude: sc.attitude,
        wheels: sc.wheels,
        realtime: (sc.run.mode == RunModeConfig::Realtime).then(|| {
            node::realtime::RealtimeSection {
                time_scale: sc.run.time_scale,
                config: sc.realtime.clone(),
            }
        }),
        segment: None,
    }
}

/// Writes `roles` as TOML to `path` and checks that it reads back equal (every `f64`
/// exactly); returns the file's hash.
pub fn write_role_file(roles: &RoleFileOut, path: &Path) -> anyhow::Result<u64> {
    let text = toml::to_string(roles).context("serialising the role file")?;
    let back: RoleFileOut = toml::from_str(&text).context("reading the role file back")?;
    if &back != roles {
        bail!("the role file does not read back equal (a value TOML cannot carry exactly)");
    }
    fs::write(path, &text).with_context(|| path.display().to_string())?;
    Ok(role_file_hash(text.as_bytes()))
}

/// \[s\] silence after which a role's heartbeats count as stopped: two input deadlines,
/// at least one second.
pub fn heartbeat_timeout(deadline_s: f64) -> Duration {
    Duration::from_secs_f64((2.0 * deadline_s).max(1.0))
}

/// A fault of the run, as `fault.json` and the error line give it.
#[derive(Debug, Clone, Serialize)]
pub struct Fault {
    /// The role at fault (`plant`, `guidance`, `attitude`, `wheels`).
    pub role: String,
    /// Its process id, when known.
    pub pid: Option<u32>,
    /// What happened: `died` (killed by a signal), `exited` (non-zero or early exit),
    /// `faulted` (it reported a fault), `silent` (no heartbeat), `node-dead` (found dead).
    pub kind: String,
    /// One line of detail.
    pub detail: String,
    /// \[tick\] the plant's last reported tick.
    pub tick: u64,
    /// \[ns\] CLOCK_MONOTONIC when the rig detected it.
    pub detected_monotonic_ns: u64,
    /// \[s\] since the Start.
    pub detected_after_start_s: f64,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.role)?;
        if let Some(p) = self.pid {
            write!(f, " (pid {p})")?;
        }
        write!(
            f,
            " {}: {} (plant at tick {})",
            self.kind, self.detail, self.tick
        )
    }
}

/// The run failed with a fault (the error `rig run` ends with).
#[derive(Debug, thiserror::Error)]
#[error("fault: {fault}; stopped the other processes; records kept in {}", run_dir.display())]
pub struct RunFault {
    /// The fault.
    pub fault: Fault,
    /// The run folder.
    pub run_dir: PathBuf,
    /// The prefix of the run.
    pub prefix: String,
    /// Each role's last heartbeat.
    pub health: BTreeMap<String, RoleHealth>,
}

/// A finished lockstep run.
#[derive(Debug, Clone)]
pub struct LockstepRun {
    /// The plant's `result.json` (the in-process fields; `wall_s` is the plant's loop).
    pub result: RunResult,
    /// Each role's last heartbeat.
    pub health: BTreeMap<String, RoleHealth>,
    /// The run folder.
    pub run_dir: PathBuf,
    /// The iceoryx2 prefix used.
    pub prefix: String,
    /// \[s\] wall time from loading the scenario to the end (processes started and stopped).
    pub wall_total_s: f64,
    /// \[s\] wall time from the Start to the plant's exit, as the rig saw it.
    pub wall_supervised_s: f64,
    /// Real-time runs: every role's timing (also `timing.json`, `timing.txt`).
    pub timing: Option<RunTiming>,
    /// \[tick\] first tick (a segment's checkpoint tick, else 0).
    pub tick_start: u64,
}

/// One role's process as the rig sees it.
struct Member {
    role: Role,
    external: bool,
    child: Option<Child>,
    status: Option<ExitStatus>,
    heartbeat: TopicSubscriber<Heartbeat>,
    last: Option<Heartbeat>,
    last_at: Option<Instant>,
}

impl Member {
    fn pid(&self) -> Option<u32> {
        self.child
            .as_ref()
            .map(Child::id)
            .or_else(|| self.last.map(|h| h.pid))
    }

    /// Drains the heartbeats; returns the first `Faulted` one seen.
    fn drain(&mut self, rejects: &mut RejectCounter) -> anyhow::Result<bool> {
        let _ = self.heartbeat.take_notifications();
        let mut faulted = false;
        while let Some(h) = self
            .heartbeat
            .receive(rejects)
            .map_err(|e| anyhow::anyhow!("receiving heartbeats: {e:?}"))?
        {
            if h.role() != Some(self.role) {
                continue;
            }
            faulted |= h.state() == Some(ProcessState::Faulted);
            self.last = Some(h);
            self.last_at = Some(Instant::now());
        }
        Ok(faulted)
    }

    fn poll_exit(&mut self) -> anyhow::Result<Option<ExitStatus>> {
        if self.status.is_none() {
            if let Some(c) = self.child.as_mut() {
                self.status = c.try_wait().context("waiting for a child")?;
            }
        }
        Ok(self.status)
    }
}

fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}{}", signal_name(s)),
        _ => "unknown status".into(),
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGKILL => " (SIGKILL)",
        libc::SIGTERM => " (SIGTERM)",
        libc::SIGSEGV => " (SIGSEGV)",
        libc::SIGABRT => " (SIGABRT)",
        libc::SIGINT => " (SIGINT)",
        _ => "",
    }
}

/// Quotes one argument for a POSIX shell when needed.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The folder holding the role binaries: the `rig` executable's.
pub fn binary_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the rig executable")?;
    exe.parent()
        .map(Path::to_path_buf)
        .context("the rig executable has no folder")
}

fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    Ok(if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    })
}

/// What every RunControl of a run carries besides the command.
#[derive(Debug, Clone, Copy)]
struct RunParams {
    run_id: u64,
    hash: u64,
    tick_start: u64,
    tick_end: u64,
    dt: f64,
    deadline_s: f64,
    /// 0 in lockstep; the time scale in real time.
    time_scale: f64,
}

fn run_control(p: &RunParams, command: RunCommand, seq: u64) -> RunControl {
    RunControl {
        header: Header::new(0, 0.0, 0, seq),
        run_id: p.run_id,
        scenario_hash: p.hash,
        tick_start: p.tick_start,
        tick_end: p.tick_end,
        control_period_s: p.dt,
        time_scale: p.time_scale,
        input_deadline_s: p.deadline_s,
        command: command.to_wire(),
        mode: if p.time_scale > 0.0 {
            RunMode::Realtime
        } else {
            RunMode::Lockstep
        }
        .to_wire(),
        reserved: [0; 6],
    }
}

/// How often the rig samples its children's resident memory during a run.
pub const RSS_PERIOD: Duration = Duration::from_secs(1);
/// When, after the Start, the rig takes the first ("start") memory sample.
pub const RSS_FIRST_SAMPLE: Duration = Duration::from_millis(200);

/// VmRSS of process `pid` in kB (`/proc/<pid>/status`), `None` when unreadable.
pub fn rss_kb(pid: u32) -> Option<u64> {
    status_kb(pid, "VmRSS:")
}

/// A `kB` line of `/proc/<pid>/status` (`VmRSS:`, `RssAnon:`, `RssShmem:`).
pub fn status_kb(pid: u32, key: &str) -> Option<u64> {
    let text = fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// The timing of a real-time run: every role's `timing-<role>.json`, as `timing.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunTiming {
    /// `"realtime"`.
    pub mode: String,
    /// \[-\] simulation seconds per wall second.
    pub time_scale: f64,
    /// \[Hz\] plant tick rate.
    pub rate_hz: f64,
    /// Per role (`plant`, `guidance`, `attitude`, `wheels`).
    pub roles: BTreeMap<String, node::realtime::RoleTiming>,
    /// Per role: VmRSS \[kB\] 0.2 s after the Start and at the last sample (every second)
    /// before the end.
    pub rss_kb: BTreeMap<String, RssKb>,
}

/// Resident memory of a process over a run (VmRSS sampled every [`RSS_PERIOD`]).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct RssKb {
    /// \[kB\] first sample, [`RSS_FIRST_SAMPLE`] after the Start.
    pub start: u64,
    /// \[kB\] first sample at least [`RSS_WARM`] after the Start (one-time growth of the
    /// first interval-log flushes done), or the last one in a shorter run.
    pub warm: u64,
    /// \[kB\] last sample (≤ 1 s before the plant finished).
    pub end: u64,
    /// \[kB\] largest sample.
    pub max: u64,
    /// Samples taken.
    pub samples: u64,
    /// \[kB\] of `start`: anonymous memory (heap, stacks) and shared memory (iceoryx2
    /// segments, mapped as pages are first touched).
    pub start_anon_shmem: (u64, u64),
    /// \[kB\] the same at the end.
    pub end_anon_shmem: (u64, u64),
}

/// Rig-side record of a child's memory samples.
#[derive(Debug, Clone, Copy)]
struct RssTrack {
    kb: RssKb,
    warm_done: bool,
}

/// When, after the Start, a memory sample counts as "warm" (see [`RssKb::warm`]).
pub const RSS_WARM: Duration = Duration::from_secs(10);

impl RunTiming {
    /// The text table of every role (`timing.txt`).
    pub fn text(&self) -> String {
        use std::fmt::Write as _;
        let mut s = format!(
            "real-time run: {:.3} Hz, time_scale {}\n",
            self.rate_hz, self.time_scale
        );
        for (role, t) in &self.roles {
            let _ = writeln!(s, "\n== {role} ==  ({})", t.meaning);
            s.push_str(&t.report.text_table());
            let c: Vec<String> = t.counters.iter().map(|(k, v)| format!("{k} {v}")).collect();
            let _ = writeln!(s, "counters: {}", c.join(", "));
            for w in &t.rt_warnings {
                let _ = writeln!(s, "warning: {w}");
            }
            if let Some(r) = self.rss_kb.get(role) {
                let _ = writeln!(
                    s,
                    "rss: {} kB at start, {} kB after {} s, {} kB at end (max {} kB, {} samples; anon/shmem {}/{} -> {}/{} kB)",
                    r.start,
                    r.warm,
                    RSS_WARM.as_secs(),
                    r.end,
                    r.max,
                    r.samples,
                    r.start_anon_shmem.0,
                    r.start_anon_shmem.1,
                    r.end_anon_shmem.0,
                    r.end_anon_shmem.1
                );
            }
        }
        s
    }

    /// Reads the roles' reports from the run folder `dir`.
    pub fn collect(
        dir: &Path,
        time_scale: f64,
        rss: &BTreeMap<String, RssKb>,
    ) -> anyhow::Result<Self> {
        let mut roles = BTreeMap::new();
        for r in ROLES {
            let p = dir.join(node::realtime::timing_file_name(r));
            let text = fs::read_to_string(&p).with_context(|| p.display().to_string())?;
            let t: node::realtime::RoleTiming =
                serde_json::from_str(&text).with_context(|| p.display().to_string())?;
            roles.insert(r.slug().to_string(), t);
        }
        let rate_hz = roles.get("plant").map_or(0.0, |t| t.report.rate_hz);
        Ok(Self {
            mode: "realtime".into(),
            time_scale,
            rate_hz,
            roles,
            rss_kb: rss.clone(),
        })
    }
}

/// Health of one role at the end of the run, from its last heartbeat.
#[derive(Debug, Clone, Serialize)]
pub struct RoleHealth {
    /// Last state reported.
    pub state: String,
    /// Input deadlines it missed.
    pub missed_deadlines: u64,
    /// Messages it lost (sequence gaps).
    pub lost_messages: u64,
    /// Messages it rejected, by reason (only reasons with a count).
    pub rejected: BTreeMap<String, u64>,
    /// \[tick\] its last tick.
    pub tick: u64,
}

fn health_of(h: &Heartbeat) -> RoleHealth {
    RoleHealth {
        state: h.state().map_or("?", |s| s.name()).to_string(),
        missed_deadlines: h.missed_deadlines,
        lost_messages: h.lost_messages,
        rejected: Reason::ALL
            .iter()
            .filter(|r| h.rejected[**r as usize] > 0)
            .map(|r| (r.name().to_string(), h.rejected[*r as usize]))
            .collect(),
        tick: h.header.tick,
    }
}

/// Runs `file` through the four processes (see the [module docs](self)) into `out` (or the
/// default run folder) and prints the result (`--json`: one object).
pub fn run(
    file: &Path,
    cache: &Path,
    json: bool,
    out: Option<&Path>,
    from: Option<&Path>,
    args: &LockstepArgs,
) -> anyhow::Result<()> {
    let t_total = Instant::now();
    let sc = Scenario::load(file)?;
    let dir = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| default_run_dir(file));
    let mode = match sc.run.mode {
        RunModeConfig::Lockstep => "lockstep",
        RunModeConfig::Realtime => "realtime",
    };
    match run_processes(&sc, cache, &dir, from, args, t_total) {
        Ok(r) => {
            let result = &r.result;
            if json {
                let mut v = serde_json::to_value(result)?;
                if let Some(o) = v.as_object_mut() {
                    o.insert("run_dir".into(), r.run_dir.display().to_string().into());
                    o.insert("mode".into(), mode.into());
                    o.insert("tick_start".into(), r.tick_start.into());
                    if let Some(t) = &r.timing {
                        o.insert("timing".into(), serde_json::to_value(t)?);
                    }
                    o.insert("prefix".into(), r.prefix.clone().into());
                    o.insert("wall_total_s".into(), r.wall_total_s.into());
                    o.insert("wall_supervised_s".into(), r.wall_supervised_s.into());
                    o.insert("health".into(), serde_json::to_value(&r.health)?);
                    wheel_json(&sc, &r.run_dir, o)?;
                }
                println!("{}", serde_json::to_string(&v)?);
            } else {
                println!(
                    "final errors: dr {:.4} km, dphi {:.3e} deg, dv_r {:.4} m/s, dv_t {:.4} m/s, dv_n {:.3e} m/s; t_f {:.4} d",
                    result.dr_km, result.dphi_deg, result.dvr_m_s, result.dvt_m_s, result.dvn_m_s, result.tf_days
                );
                println!(
                    "{} ticks, {} guidance intervals, tau=1 reached: {}; four processes in {mode}: loop {:.2} s ({:.3} us/tick), total {:.2} s; folder {}",
                    result.ticks,
                    result.guidance_intervals,
                    result.reached_tau1,
                    result.wall_s,
                    result.wall_s * 1e6 / result.ticks.saturating_sub(r.tick_start).max(1) as f64,
                    r.wall_total_s,
                    r.run_dir.display()
                );
                if let Some(t) = &r.timing {
                    print!("{}", t.text());
                }
                if let Some(l) = wheel_line(&sc, &r.run_dir) {
                    println!("{l}");
                }
            }
            Ok(())
        }
        Err(e) => {
            if json {
                if let Some(f) = e.downcast_ref::<RunFault>() {
                    let mut v = serde_json::json!({
                        "run_dir": f.run_dir.display().to_string(), "mode": mode,
                        "prefix": f.prefix, "fault": f.fault, "health": f.health,
                    });
                    if let Some(o) = v.as_object_mut() {
                        wheel_json(&sc, &f.run_dir, o)?;
                    }
                    println!("{}", serde_json::to_string(&v)?);
                } else if let Some(l) = wheel_line(&sc, &dir) {
                    eprintln!("{l}");
                }
            }
            Err(e)
        }
    }
}

/// Runs `sc` through the four processes into the run folder `dir` (see the
/// [module docs](self)); `t_total` is when the command started (for `wall_total_s`).
/// A fault is returned as a [`RunFault`] error, after `fault.json` is written.
pub fn run_lockstep(
    sc: &Scenario,
    cache: &Path,
    dir: &Path,
    args: &LockstepArgs,
    t_total: Instant,
) -> anyhow::Result<LockstepRun> {
    run_processes(sc, cache, dir, None, args, t_total)
}

/// As [`run_lockstep`], in the scenario's mode (`[run] mode`: lockstep or real time), from
/// the start or from the checkpoint `from` (a segment: every role starts from its part).
pub fn run_processes(
    sc: &Scenario,
    cache: &Path,
    dir: &Path,
    from: Option<&Path>,
    args: &LockstepArgs,
    t_total: Instant,
) -> anyhow::Result<LockstepRun> {
    if !(args.deadline_s > 0.0 && args.deadline_s <= ipc_types::limits::PERIOD_MAX_S) {
        return Err(UsageError(format!(
            "--deadline-s {} must be in (0, {}]",
            args.deadline_s,
            ipc_types::limits::PERIOD_MAX_S
        ))
        .into());
    }
    if sc.run.checkpoint_at_tau > 0.0 {
        eprintln!("rig: note: [run] checkpoint_at_tau is written by --inprocess runs only");
    }
    let bin_dir = binary_dir()?;
    for r in ROLES {
        let p = bin_dir.join(r.slug());
        if !args.external.contains(&r) && !p.is_file() {
            bail!(
                "{} not found next to the rig executable: build the workspace (cargo build --release)",
                p.display()
            );
        }
    }
    let tables = tables_for(sc, cache)?;
    let dir = absolute(dir)?;
    drop(FolderSink::create(&dir, sc)?);
    let mut roles = role_file(sc, &tables, &dir);
    if let Some(p) = from {
        let c = crate::closed_loop::LoopCheckpoint::read(p)?;
        roles.segment = Some(SegmentOut::of(&c, &tables).with_context(|| p.display().to_string())?);
    }
    let role_path = dir.join(ROLE_FILE_NAME);
    let hash = write_role_file(&roles, &role_path)?;
    let dt = roles.run.control_period_s;
    let tick_end = tick_end(roles.run.stop_t_s, dt);
    let tick_start = roles.segment.as_ref().map_or(0, |g| g.tick);
    let time_scale = roles.realtime.as_ref().map_or(0.0, |r| r.time_scale);
    // Real time: an input can legitimately be silent for a few wall periods; the fault
    // deadline (and the heartbeat timeout, twice it) must exceed them.
    let deadline_s = match &roles.realtime {
        Some(r) => args
            .deadline_s
            .max(3.0 * r.period_ns(dt) as f64 * 1e-9)
            .min(ipc_types::limits::PERIOD_MAX_S),
        None => args.deadline_s,
    };

    let prefix = args
        .prefix
        .clone()
        .unwrap_or_else(|| format!("rig{}_", std::process::id()));
    // iceoryx2 warns about every dead-node signal it cannot deliver while cleaning up;
    // the rig reports what it cleaned itself (IOX2_LOG_LEVEL overrides).
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    for (p, n) in clean_crashed_default_prefixes() {
        eprintln!("rig: removed what a crashed run left on prefix {p} ({n} dead node(s))");
    }
    let config = rig_config(&prefix)?;
    let swept = node::stale::sweep(&config)?;
    if !swept.removed.is_empty() || !swept.failed.is_empty() {
        eprintln!(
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
    let rig_node = create_node(&config, "hil-rig")?;
    let control: TopicPublisher<RunControl> = open_run_control(&rig_node)?.publisher()?;
    let run_id = (u64::from(std::process::id()) << 32)
        ^ std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
    let cache_abs = absolute(cache)?;
    // Serial wheels: the wheel side is a `wheel-sim` on a pty this rig starts, unless the
    // wheels process is external (a real bus: its device is given by hand).
    let mut wheel_sim = if sc.wheels.backend == wheels::WheelBackend::Serial
        && !args.external.contains(&Role::Wheels)
    {
        let ws = WheelSimProcess::start(&bin_dir, &dir, &sc.wheels)?;
        eprintln!(
            "rig: wheel-sim on {} (link {}) for the serial wheel driver",
            ws.pty.display(),
            ws.device.display()
        );
        Some(ws)
    } else {
        None
    };
    let mut members = Vec::new();
    for role in ROLES {
        let heartbeat = open_heartbeat(&rig_node, role)?.subscriber()?;
        let node_args = NodeArgs {
            prefix: prefix.clone(),
            config: role_path.clone(),
            run_id: Some(run_id),
            cpu: args.cpu,
            start_timeout_s: args.start_timeout_s,
        };
        let mut argv = node_args.to_args();
        if role == Role::Guidance {
            argv.push("--cache-dir".into());
            argv.push(cache_abs.display().to_string());
        }
        if role == Role::Attitude && args.inject_delay_us > 0 {
            argv.push("--inject-delay-us".into());
            argv.push(args.inject_delay_us.to_string());
            argv.push("--inject-delay-every".into());
            argv.push(args.inject_delay_every.to_string());
        }
        if role == Role::Wheels {
            if let Some(ws) = &wheel_sim {
                argv.push("--device".into());
                argv.push(ws.device.display().to_string());
            }
            if let Some(k) = args.inject_nan_at_tick {
                argv.push("--inject-nan-at-tick".into());
                argv.push(k.to_string());
            }
        }
        let program = bin_dir.join(role.slug());
        let external = args.external.contains(&role);
        let child = if external {
            let line: Vec<String> = std::iter::once(program.display().to_string())
                .chain(argv)
                .map(|a| shell_quote(&a))
                .collect();
            eprintln!(
                "rig: waiting for an external {} process (up to {} s); start it with:\n  {}",
                role.slug(),
                args.start_timeout_s,
                line.join(" ")
            );
            None
        } else {
            Some(
                Command::new(&program)
                    .args(&argv)
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .stderr(Stdio::inherit())
                    .spawn()
                    .with_context(|| format!("starting {}", program.display()))?,
            )
        };
        members.push(Member {
            role,
            external,
            child,
            status: None,
            heartbeat,
            last: None,
            last_at: None,
        });
    }
    // Keep the monitor off the CPUs of the chain when there is another one (its wake-ups
    // would preempt the chain); the children have pinned themselves already.
    let mut chain_cpus: Vec<usize> = Vec::new();
    for r in ROLES {
        let own = roles
            .realtime
            .as_ref()
            .and_then(|rt| rt.config.settings(r).cpu_affinity.clone());
        match (own, args.cpu.0) {
            (Some(v), _) => chain_cpus.extend(v),
            (None, Some(c)) => chain_cpus.push(c),
            (None, None) => {}
        }
    }
    if !chain_cpus.is_empty() {
        if let Ok(cpus) = timing::rt::current_thread_affinity() {
            let others: Vec<usize> = cpus
                .into_iter()
                .filter(|x| !chain_cpus.contains(x))
                .collect();
            if !others.is_empty() {
                let _ = timing::rt::set_current_thread_affinity(&others);
            }
        }
    }
    let pids: BTreeMap<&str, Option<u32>> = members
        .iter()
        .map(|m| (m.role.slug(), m.child.as_ref().map(Child::id)))
        .collect();
    fs::write(
        dir.join("processes.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "prefix": prefix, "run_id": run_id, "pids": pids,
        }))?,
    )?;

    let mut rig = Rig {
        members,
        control,
        config,
        clock: MonotonicClock::new()?,
        rejects: RejectCounter::new(),
        params: RunParams {
            run_id,
            hash,
            tick_start,
            tick_end,
            dt,
            deadline_s,
            time_scale,
        },
        deadline_s,
        seq: 0,
        dir: dir.clone(),
        rss: BTreeMap::new(),
    };
    let outcome = rig.supervise(args.start_timeout_s);
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => {
            rig.stop_all(RunCommand::Abort);
            return Err(e);
        }
    };
    match outcome {
        Outcome::Finished { loop_wall_s } => {
            let p = dir.join("result.json");
            let text = fs::read_to_string(&p).with_context(|| p.display().to_string())?;
            let result: RunResult =
                serde_json::from_str(&text).with_context(|| p.display().to_string())?;
            rig.stop_all(RunCommand::Stop);
            stop_wheel_sim(&mut wheel_sim);
            let health = rig.health();
            fs::write(
                dir.join("health.json"),
                serde_json::to_string_pretty(&health)?,
            )?;
            let timing = match &roles.realtime {
                Some(r) => {
                    let rss = rig.rss.iter().map(|(k, v)| (k.clone(), v.kb)).collect();
                    let t = RunTiming::collect(&dir, r.time_scale, &rss)?;
                    fs::write(dir.join("timing.json"), serde_json::to_string_pretty(&t)?)?;
                    fs::write(dir.join("timing.txt"), t.text())?;
                    Some(t)
                }
                None => None,
            };
            drop(rig);
            drop(rig_node);
            remove_prefix_files(&prefix);
            Ok(LockstepRun {
                result,
                health,
                run_dir: dir,
                prefix,
                wall_total_s: t_total.elapsed().as_secs_f64(),
                wall_supervised_s: loop_wall_s,
                timing,
                tick_start,
            })
        }
        Outcome::Fault(f) => {
            rig.stop_all(RunCommand::Abort);
            stop_wheel_sim(&mut wheel_sim);
            let health = rig.health();
            fs::write(
                dir.join("health.json"),
                serde_json::to_string_pretty(&health)?,
            )?;
            fs::write(dir.join("fault.json"), serde_json::to_string_pretty(&f)?)?;
            drop(rig);
            drop(rig_node);
            remove_prefix_files(&prefix);
            Err(RunFault {
                fault: f,
                run_dir: dir,
                prefix,
                health,
            }
            .into())
        }
        Outcome::Signal => {
            rig.stop_all(RunCommand::Abort);
            drop(rig);
            drop(rig_node);
            remove_prefix_files(&prefix);
            bail!("stopped by a signal; records kept in {}", dir.display())
        }
    }
}

/// Stops the rig's `wheel-sim` (after the wheels process is gone) and keeps its statistics
/// in the run folder; a simulator that cannot report is named, the run's results stand.
fn stop_wheel_sim(ws: &mut Option<WheelSimProcess>) {
    if let Some(ws) = ws.take() {
        if let Err(e) = ws.stop() {
            eprintln!("rig: wheel-sim statistics lost: {e:#}");
        }
    }
}

/// The wheel fields of `rig run --json`: `wheel_backend`, and for serial wheels
/// `serial_latency_us`, `crc_errors`, `timeouts`, the driver's counters and the simulator's.
fn wheel_json(
    sc: &Scenario,
    run_dir: &Path,
    o: &mut serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<()> {
    if sc.wheels.backend != wheels::WheelBackend::Serial {
        o.insert("wheel_backend".into(), "emulator".into());
        return Ok(());
    }
    match serial_rig::read_serial_stats(run_dir)? {
        Some(st) => o.extend(serial_rig::json_fields(&st)),
        None => {
            o.insert("wheel_backend".into(), "serial".into());
        }
    }
    o.insert(
        "wheel_faults".into(),
        serial_rig::read_fault_events(run_dir)?.into(),
    );
    let p = run_dir.join(serial_rig::SIM_STATS_FILE);
    if let Ok(text) = fs::read_to_string(&p) {
        o.insert("wheel_sim".into(), serde_json::from_str(&text)?);
    }
    Ok(())
}

/// One line on the serial wheel path for the text output (none for the emulator).
fn wheel_line(sc: &Scenario, run_dir: &Path) -> Option<String> {
    if sc.wheels.backend != wheels::WheelBackend::Serial {
        return None;
    }
    let st = serial_rig::read_serial_stats(run_dir).ok().flatten()?;
    let faults = serial_rig::read_fault_events(run_dir).unwrap_or_default();
    let named: Vec<String> = faults
        .iter()
        .take(6)
        .map(|e| {
            format!(
                "wheel {} {} {} at tick {}",
                e["wheel"].as_str().unwrap_or("?"),
                e["fault"].as_str().unwrap_or("?"),
                if e["on"].as_bool() == Some(true) {
                    "flagged"
                } else {
                    "cleared"
                },
                e["step"]
            )
        })
        .collect();
    let faults_text = if named.is_empty() {
        String::new()
    } else {
        format!("; faults: {}", named.join(", "))
    };
    Some(format!(
        "serial wheels: exchange p50 {:.0} us, p99 {:.0} us; {} exchanges, {} timeouts, {} retries, {} CRC errors, {} disconnects, {} reconnects, {} faulted ticks",
        st.round_trip_us.p50,
        st.round_trip_us.p99,
        st.exchanges,
        st.timeouts,
        st.retries,
        st.crc_errors,
        st.disconnects,
        st.reconnects,
        st.faulted_ticks
    ) + &faults_text)
}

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
        let Ok(config) = rig_config(&prefix) else {
            continue;
        };
        let Ok(s) = node::stale::sweep(&config) else {
            continue;
        };
        if s.alive.is_empty() {
            remove_prefix_files(&prefix);
            cleaned.push((prefix, s.removed.len()));
        }
    }
    cleaned
}

/// Removes the per-prefix node-management file iceoryx2 leaves in `/dev/shm` once every
/// node of the prefix is gone.
fn remove_prefix_files(prefix: &str) {
    let Ok(config) = rig_config(prefix) else {
        return;
    };
    match node::stale::sweep(&config) {
        Ok(s) if s.alive.is_empty() => {}
        _ => return,
    }
    if let Ok(entries) = fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(prefix) {
                let _ = fs::remove_file(e.path());
            }
        }
    }
}

enum Outcome {
    Finished { loop_wall_s: f64 },
    Fault(Fault),
    Signal,
}

struct Rig {
    members: Vec<Member>,
    control: TopicPublisher<RunControl>,
    config: iceoryx2::config::Config,
    clock: MonotonicClock,
    rejects: RejectCounter,
    params: RunParams,
    deadline_s: f64,
    seq: u64,
    dir: PathBuf,
    /// Per role: (first sample, latest sample) of VmRSS \[kB\].
    rss: BTreeMap<String, RssTrack>,
}

impl Rig {
    fn send(&mut self, command: RunCommand) -> anyhow::Result<()> {
        let msg = run_control(&self.params, command, self.seq);
        self.control.publish(&msg)?;
        self.seq += 1;
        Ok(())
    }

    fn plant_tick(&self) -> u64 {
        self.members
            .iter()
            .find(|m| m.role == Role::Plant)
            .and_then(|m| m.last)
            .map_or(0, |h| h.header.tick)
    }

    fn fault(&self, m: &Member, kind: &str, detail: String, start: Option<Instant>) -> Fault {
        Fault {
            role: m.role.slug().to_string(),
            pid: m.pid(),
            kind: kind.to_string(),
            detail,
            tick: self.plant_tick(),
            detected_monotonic_ns: self.clock.now_ns(),
            detected_after_start_s: start.map_or(0.0, |s| s.elapsed().as_secs_f64()),
        }
    }

    /// Lists the prefix's nodes; a dead one of a role (its resources removed) is a fault.
    fn dead_member(&self, started: Option<Instant>) -> anyhow::Result<Option<Fault>> {
        let s = node::stale::sweep(&self.config)?;
        for dead in s.removed.iter().chain(&s.failed) {
            if let Some(m) = self
                .members
                .iter()
                .find(|m| node::process::node_name(m.role) == dead.name)
            {
                return Ok(Some(self.fault(
                    m,
                    "node-dead",
                    format!("its node was found dead (process {} gone)", dead.pid),
                    started,
                )));
            }
        }
        Ok(None)
    }

    /// Startup, Start, and monitoring until the plant's exit or a fault.
    fn supervise(&mut self, start_timeout_s: f64) -> anyhow::Result<Outcome> {
        let ws = node::wait::waitset()?;
        let _tick = ws
            .attach_interval(MONITOR_PERIOD)
            .map_err(|e| anyhow::anyhow!("attaching the monitor interval: {e:?}"))?;
        let t0 = Instant::now();
        let start_timeout = Duration::from_secs_f64(start_timeout_s);
        let hb_timeout = heartbeat_timeout(self.deadline_s);
        let mut started: Option<Instant> = None;
        let mut last_sweep = Instant::now();
        let mut last_rss: Option<Instant> = None;
        loop {
            if let Some(st) = started {
                // First sample once the loops run (their mlockall and first ticks done),
                // then every RSS_PERIOD.
                let due = match last_rss {
                    None => st.elapsed() >= RSS_FIRST_SAMPLE,
                    Some(t) => t.elapsed() >= RSS_PERIOD,
                };
                if due {
                    last_rss = Some(Instant::now());
                    self.sample_rss(st.elapsed() >= RSS_WARM);
                }
            }
            let r = ws
                .wait_and_process_once(|_| CallbackProgression::Continue)
                .map_err(|e| anyhow::anyhow!("rig WaitSet: {e:?}"))?;
            if matches!(
                r,
                WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
            ) {
                return Ok(Outcome::Signal);
            }
            // Children first: an exit is the most precise diagnosis.
            for i in 0..self.members.len() {
                let Some(status) = self.members[i].poll_exit()? else {
                    continue;
                };
                let m = &self.members[i];
                if m.role == Role::Plant && status.success() {
                    if started.is_none() {
                        let f = self.fault(m, "exited", "before the run started".into(), None);
                        return Ok(Outcome::Fault(f));
                    }
                    // Read the plant's final heartbeat for the report.
                    let mut rj = RejectCounter::new();
                    let _ = self.members[i].drain(&mut rj);
                    let s = started.map_or(0.0, |s| s.elapsed().as_secs_f64());
                    return Ok(Outcome::Finished { loop_wall_s: s });
                }
                let when = if started.is_some() {
                    "during the run"
                } else {
                    "before the run started"
                };
                let kind = if status.code().is_some() {
                    "exited"
                } else {
                    "died"
                };
                let f = self.fault(m, kind, format!("{} {when}", describe(&status)), started);
                return Ok(Outcome::Fault(f));
            }
            let mut rejects = std::mem::take(&mut self.rejects);
            let mut reporter = None;
            for i in 0..self.members.len() {
                if self.members[i].drain(&mut rejects)? && reporter.is_none() {
                    reporter = Some(i);
                }
            }
            self.rejects = rejects;
            // A reported fault is usually a symptom (an input went silent): look for a dead
            // node first, so the fault names the cause.
            if reporter.is_some() || last_sweep.elapsed() >= SWEEP_PERIOD {
                last_sweep = Instant::now();
                if let Some(f) = self.dead_member(started)? {
                    return Ok(Outcome::Fault(f));
                }
            }
            if let Some(i) = reporter {
                let f = self.fault(
                    &self.members[i],
                    "faulted",
                    "reported a fault (its line above names the input and the tick)".into(),
                    started,
                );
                return Ok(Outcome::Fault(f));
            }
            match started {
                None => {
                    if self.members.iter().all(|m| m.last.is_some()) {
                        self.send(RunCommand::Start)?;
                        started = Some(Instant::now());
                        for m in &mut self.members {
                            m.last_at = Some(Instant::now());
                        }
                    } else if t0.elapsed() >= start_timeout {
                        let missing: Vec<&Member> =
                            self.members.iter().filter(|m| m.last.is_none()).collect();
                        let m = missing[0];
                        let names: Vec<&str> = missing.iter().map(|m| m.role.slug()).collect();
                        let detail = format!(
                            "no heartbeat within {start_timeout_s} s ({}{})",
                            names.join(", "),
                            if m.external {
                                ": start the external process with the command printed above"
                            } else {
                                ""
                            }
                        );
                        let f = self.fault(m, "silent", detail, None);
                        return Ok(Outcome::Fault(f));
                    }
                }
                Some(s) => {
                    for m in &self.members {
                        let quiet = m.last_at.map_or(s.elapsed(), |t| t.elapsed());
                        let done = m
                            .last
                            .and_then(|h| h.state())
                            .is_some_and(|st| st == ProcessState::Stopping);
                        if quiet >= hb_timeout && !done {
                            let f = self.fault(
                                m,
                                "silent",
                                format!("no heartbeat for {:.2} s", quiet.as_secs_f64()),
                                started,
                            );
                            return Ok(Outcome::Fault(f));
                        }
                    }
                }
            }
        }
    }

    /// Sends `command` (Stop or Abort) and waits for the children: SIGTERM after
    /// [`KILL_GRACE`], SIGKILL after another.
    fn stop_all(&mut self, command: RunCommand) {
        let _ = self.send(command);
        let t0 = Instant::now();
        let mut termed = false;
        loop {
            let mut running = 0;
            for m in &mut self.members {
                if m.poll_exit().ok().flatten().is_none() && m.child.is_some() {
                    running += 1;
                }
            }
            if running == 0 {
                break;
            }
            let waited = t0.elapsed();
            if !termed && waited >= KILL_GRACE {
                termed = true;
                for m in &self.members {
                    if let (Some(c), None) = (&m.child, m.status) {
                        // SAFETY: plain kill(2) on our own child's pid.
                        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
                    }
                }
            }
            if waited >= 2 * KILL_GRACE {
                for m in &mut self.members {
                    if let (Some(c), None) = (m.child.as_mut(), m.status) {
                        let _ = c.kill();
                        m.status = c.wait().ok();
                    }
                }
                break;
            }
            std::thread::sleep(MONITOR_PERIOD);
        }
        let mut rejects = RejectCounter::new();
        for m in &mut self.members {
            let _ = m.drain(&mut rejects);
        }
        let _ = &self.dir;
    }

    /// Reads every running child's VmRSS (kB) into `rss`; `warm`: the run is past
    /// [`RSS_WARM`].
    fn sample_rss(&mut self, warm: bool) {
        for m in &self.members {
            let (Some(c), None) = (&m.child, m.status) else {
                continue;
            };
            if let Some(kb) = rss_kb(c.id()) {
                let parts = (
                    status_kb(c.id(), "RssAnon:").unwrap_or(0),
                    status_kb(c.id(), "RssShmem:").unwrap_or(0),
                );
                let e = self
                    .rss
                    .entry(m.role.slug().to_string())
                    .or_insert(RssTrack {
                        kb: RssKb {
                            start: kb,
                            warm: kb,
                            end: kb,
                            max: kb,
                            samples: 0,
                            start_anon_shmem: parts,
                            end_anon_shmem: parts,
                        },
                        warm_done: false,
                    });
                e.kb.end = kb;
                e.kb.end_anon_shmem = parts;
                e.kb.max = e.kb.max.max(kb);
                e.kb.samples += 1;
                if !e.warm_done {
                    e.kb.warm = kb;
                    e.warm_done = warm;
                }
            }
        }
    }

    fn health(&self) -> BTreeMap<String, RoleHealth> {
        self.members
            .iter()
            .filter_map(|m| m.last.map(|h| (m.role.slug().to_string(), health_of(&h))))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_end_is_the_first_tick_at_or_after_the_stop_time() {
        // Truth: the plant's check `tick_time_s(k, dt) >= stop_t`, evaluated by brute force.
        for (stop, dt) in [
            (8640.0, 1.0),
            (8640.5, 1.0),
            (0.0, 1.0),
            (1.0, 0.1),
            (0.3, 0.1),
            (0.30000000000000004, 0.1),
            (60.0 * 86400.0, 1.0),
            (123.456, 0.25),
        ] {
            let k = tick_end(stop, dt);
            assert!(tick_time_s(k, dt) >= stop, "{stop} {dt}");
            assert!(k == 0 || tick_time_s(k - 1, dt) < stop, "{stop} {dt}");
        }
    }

    #[test]
    fn role_names_parse_and_bad_ones_are_named() {
        for r in ROLES {
            assert_eq!(parse_role(r.slug()), Ok(r));
        }
        let e = parse_role("rig").unwrap_err();
        assert!(e.contains("`rig`"), "{e}");
    }

    #[test]
    fn shell_quoting_survives_spaces_and_quotes() {
        assert_eq!(shell_quote("--prefix"), "--prefix");
        assert_eq!(shell_quote("/a b/c"), "'/a b/c'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }

    fn gp() -> (Scenario, std::sync::Arc<guidance::tables::GuidanceTables>) {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let sc = Scenario::load(&root.join("scenarios/gp.toml")).expect("gp.toml");
        let tables = tables_for(&sc, &root.join("cache")).expect("tables");
        (sc, tables)
    }

    #[test]
    fn command_due_says_exactly_when_online_guidance_samples() {
        // Truth: OnlineGuidance::poll itself, over a whole transfer to tau = 1 fed with the
        // nominal state on the tick grid: attitude's rule (wait at command_due) must hold at
        // exactly the ticks where guidance publishes, or lockstep would deadlock or diverge.
        use guidance::online::OnlineGuidance;
        use ipc_types::GuidanceCommand;
        let (sc, tables) = gp();
        let dt = sc.run.control_period_s;
        let tf_s = tables.tf_s();
        let mut g = OnlineGuidance::new(tables.clone(), sc.guidance);
        let mut cmd = Box::new(GuidanceCommand::ZERO);
        let mut current: Option<Box<GuidanceCommand>> = None;
        let (mut updates, mut last) = (0u64, false);
        let mut tick = 0u64;
        while !last {
            let t = tick_time_s(tick, dt);
            assert!(t < 2.0 * tf_s, "no cut-off by t = {t} s");
            let x = tables
                .units
                .state_to_si(&tables.nominal_at((t / tf_s).min(1.0)).x.into());
            let due = node::command_due(current.as_deref(), t);
            let mass = sc.plant.thrust.reference_mass_kg;
            let updated = g.poll(t, &x, mass, &mut cmd).expect("poll").is_some();
            assert_eq!(due, updated, "tick {tick}, t = {t} s");
            if updated {
                updates += 1;
                current = Some(cmd.clone());
            }
            last = current.as_ref().expect("a command").step_dt(t, dt).1;
            tick += 1;
        }
        assert_eq!(updates, g.state().k);
        assert!(g.finished());
        println!("{updates} updates over {tick} ticks, all at command_due ticks");
    }

    #[test]
    fn the_role_file_carries_every_value_of_the_gp_scenario_exactly() {
        // Truth: the resolved values themselves (PartialEq after the TOML round trip inside
        // write_role_file, and the initial state's bits here).
        let (sc, tables) = gp();
        let dir = std::env::temp_dir().join(format!("rig-roles-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let roles = role_file(&sc, &tables, &dir);
        let path = dir.join(ROLE_FILE_NAME);
        let hash = write_role_file(&roles, &path).expect("written");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(hash, role_file_hash(text.as_bytes()));
        let back: RoleFileOut = toml::from_str(&text).expect("parse");
        let bits = |s: &plant::PlantState| -> Vec<u64> {
            let mut v = vec![s.t_s.to_bits(), s.mass_kg.to_bits()];
            v.extend(s.r_eci_m.iter().chain(&s.v_eci_m_s).map(|x| x.to_bits()));
            v.extend(s.dcm_body_eci.iter().flatten().map(|x| x.to_bits()));
            v.extend(s.omega_b_rad_s.iter().map(|x| x.to_bits()));
            v
        };
        assert_eq!(bits(&back.plant.initial), bits(&roles.plant.initial));
        assert_eq!(back, roles);
        assert_eq!(roles.run.record_every_ticks, 600);
        assert_eq!(roles.run.stop_t_s, 60.0 * frames::consts::DAY_S);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn heartbeat_timeout_is_two_deadlines_at_least_a_second() {
        assert_eq!(heartbeat_timeout(0.1), Duration::from_secs(1));
        assert_eq!(heartbeat_timeout(2.0), Duration::from_secs(4));
    }
}
