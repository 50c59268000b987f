//! `rig run FILE` (the default mode): the scenario is stepped by four processes — `plant`,
//! `guidance`, `attitude`, `wheels` — that take turns over iceoryx2 (deterministic
//! lockstep, or paced in real time), while the rig only starts, watches and stops them.
//! A lockstep run gives the same bits as `rig run FILE --inprocess`.
//!
//! [`run_processes`] goes through these steps:
//! 1. **Run folder**: loads the guidance tables, creates the folder ([`FolderSink`]: the
//!    resolved scenario and the CSV headers), writes every role's resolved configuration
//!    to `<run>/roles.toml` (the same `plant_config` / `initial_state` as the in-process
//!    loop; with `--from-checkpoint`, every role's part of the checkpoint) and checks that
//!    it reads back equal.
//! 2. **Cleanup**: default prefixes (`rig<pid>-<random>_`, `ring<pid>-<random>_`) of this
//!    user whose process is gone lose what their crashed run left, and so does this run's
//!    prefix (a fresh, unpredictable `rig<pid>-<random>_`, or `--prefix`): dead nodes
//!    (`node::stale::sweep`), then the prefix's leftover files. A prefix a live rig uses, or
//!    with a file of another user in `/dev/shm`, is refused (`ipc_types::owner`).
//! 3. **Start**: the four binaries next to the `rig` executable, pinned to `--cpu`
//!    (default 0: processes that take turns share one CPU, which avoids the VM's ~35 µs
//!    cross-CPU wake-up); an `--external ROLE` gets its exact command line printed
//!    instead. Serial wheels also get a `wheel-sim` on a pty.
//! 4. **Start handshake**: once every role has sent its `Starting` heartbeat (so every
//!    subscriber exists before tick 0), the rig publishes `RunControl::Start` with the run
//!    id, the role file's hash, the tick range and the input deadline.
//! 5. **Supervision** until the plant exits, waking every [`MONITOR_PERIOD`]: child exits,
//!    heartbeats (a `Faulted` state, or silence beyond [`heartbeat_timeout`]) and dead
//!    nodes. Any of them is a [`Fault`]: the rig names the role, sends Abort, stops the
//!    others (SIGTERM, then SIGKILL, each after [`KILL_GRACE`]), writes `fault.json` and
//!    fails with [`RunFault`]; every record written so far stays (the plant and guidance
//!    append each row with a single `write`).
//! 6. **End** after the plant's clean exit: reads its `result.json`, sends Stop, writes
//!    the last heartbeats to `health.json` (real time: `timing.json`, `timing.txt`), and
//!    [`run`] prints the result (`--json`: the in-process fields plus `run_dir`,
//!    `wall_total_s`, `prefix`, `health`, …).
//!
//! The plant writes `records.csv` and `result.json`, guidance `guidance.csv`, in
//! `FolderSink`'s formats (the end-to-end tests compare them byte for byte with an
//! in-process run). No per-tick traffic reaches the rig.
//!
//! | file | what |
//! |---|---|
//! | `args.rs` | [`LockstepArgs`], [`parse_role`] |
//! | `role_file.rs` | [`RoleFileOut`] and its sections, [`stop_time_s`], [`tick_end`], [`role_file`], [`write_role_file`] |
//! | `iox2.rs` | `config/iceoryx2.toml` of the run folder, for iceoryx2's own tools ([`write_iox2_config`], [`recipe`]) |
//! | `cleanup.rs` | what crashed runs left: [`crashed_default_prefixes`], [`clean_crashed_default_prefixes`] |
//! | `spawn.rs` | [`binary_dir`], [`shell_quote`], the children's command lines, `wheel-sim`, `Member` |
//! | `supervise.rs` | the monitor: Start, faults ([`Fault`], [`RunFault`], [`heartbeat_timeout`]), Stop/Abort |
//! | `resources.rs` | memory samples ([`rss_kb`], [`status_kb`], [`RssKb`]) and [`RunTiming`] |
//! | `output.rs` | what `rig run` prints, [`RoleHealth`], the serial-wheel fields |

mod args;
mod cleanup;
mod iox2;
mod output;
mod remote;
mod resources;
mod role_file;
mod spawn;
mod supervise;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use ipc_types::TopicPublisher;
use ipc_types::{create_node, open_run_control, RejectCounter, Role, RunCommand, RunControl};
use node::ROLE_FILE_NAME;
use timing::MonotonicClock;
use tracing::warn;

use crate::closed_loop::{LoopCheckpoint, RunResult};
use crate::run::{run_dir, tables_for, FolderSink, OutDir};
use crate::scenario::{RunModeConfig, Scenario};
use crate::serial_rig::WheelSimProcess;
use crate::UsageError;

pub use args::{parse_role, LockstepArgs};
pub use cleanup::{clean_crashed_default_prefixes, crashed_default_prefixes};
pub use iox2::{recipe, write_iox2_config, IOX2_CONFIG_FILE};
pub use output::RoleHealth;
pub use remote::{ping_loopback, RemoteArgs, LINK_BINARY, REMOTE_ROLES};
pub use resources::{rss_kb, status_kb, RssKb, RunTiming, RSS_FIRST_SAMPLE, RSS_PERIOD, RSS_WARM};
pub use role_file::{
    role_file, stop_time_s, tick_end, write_role_file, GuidanceSection, PlantSection, RoleFileOut,
    SegmentOut,
};
pub use spawn::{binary_dir, shell_quote};
pub use supervise::{heartbeat_timeout, Fault, RunFault};

use spawn::{absolute, Launch};
use supervise::{Outcome, Rig, RunParams};

/// The four lockstep roles, in start order.
pub const ROLES: [Role; 4] = [Role::Plant, Role::Guidance, Role::Attitude, Role::Wheels];

/// How often the rig looks at its processes.
pub const MONITOR_PERIOD: Duration = Duration::from_millis(10);
/// How often the rig lists the prefix's nodes for dead ones.
pub const SWEEP_PERIOD: Duration = Duration::from_millis(200);
/// After Stop/Abort: how long the processes get to exit before SIGTERM, and after SIGTERM
/// before SIGKILL.
pub const KILL_GRACE: Duration = Duration::from_secs(3);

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
    /// Why the run is degraded (also in `result.json`: `verdict`, `degraded`); empty when
    /// it is not (serial wheels: the bus was lost for some ticks within the tolerance).
    pub degraded: Vec<String>,
    /// The roles that ran on a target over Zenoh (`--remote`).
    pub remote_roles: Vec<Role>,
    /// `--remote-loopback`: a plain Zenoh round trip of a state's size (`hil-link ping`),
    /// measured right after the run.
    pub zenoh_rtt: Option<serde_json::Value>,
}

impl LockstepRun {
    /// \[tick\] ticks flown by this run (a segment's from its checkpoint tick).
    pub fn ticks_flown(&self) -> u64 {
        self.result.ticks.saturating_sub(self.tick_start).max(1)
    }

    /// \[s\] CPU time (user + system) of every role since the Start, from their last
    /// heartbeats (external roles included; the rig's own monitor not).
    pub fn cpu_s(&self) -> f64 {
        self.health.values().map(|h| h.cpu_s).sum()
    }

    /// `ok`, or `degraded` when [`Self::degraded`] names a reason.
    pub fn verdict(&self) -> &'static str {
        if self.degraded.is_empty() {
            "ok"
        } else {
            "degraded"
        }
    }

    /// \[µs\] CPU time of all roles per tick flown, beside `wall_s` per tick.
    pub fn cpu_us_per_tick(&self) -> f64 {
        self.cpu_s() * 1e6 / self.ticks_flown() as f64
    }
}

/// Runs `file` through the four processes (see the [module docs](self)) into `out` (or the
/// default run folder) and prints the result (`--json`: one object).
pub fn run(
    file: &Path,
    cache: &Path,
    json: bool,
    out: Option<OutDir<'_>>,
    from: Option<&Path>,
    args: &LockstepArgs,
) -> anyhow::Result<()> {
    let t_total = Instant::now();
    let sc = Scenario::load(file)?;
    let dir = run_dir(file, out)?;
    let args = &LockstepArgs {
        progress: !json && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        ..args.clone()
    };
    let mode = match sc.run.mode {
        RunModeConfig::Lockstep => "lockstep",
        RunModeConfig::Realtime => "realtime",
    };
    match run_processes(&sc, cache, &dir, from, args, t_total) {
        Ok(mut r) => {
            if args.remote.remote_loopback {
                r.zenoh_rtt = remote::ping_loopback();
            }
            output::print_finished(&sc, &r, mode, json)
        }
        Err(e) => {
            output::print_failed(&sc, &e, &dir, mode, json)?;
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

/// For a yielding chain under the default scheduler on a busy machine (the 1-minute load
/// average at least the number of CPUs): how to keep it fast (docs/iceoryx2.md §2(iv)).
fn busy_hint(wait: node::WaitStrategy) -> String {
    let load = std::fs::read_to_string("/proc/loadavg").ok().and_then(|t| {
        t.split_whitespace()
            .next()
            .and_then(|x| x.parse::<f64>().ok())
    });
    let cpus = node::cli::online_cpus() as f64;
    match load {
        Some(l) if wait == node::WaitStrategy::Yield && l >= cpus => format!(
            " (the machine is busy, load {l:.1}: a yielding chain slows down next to busy programs; --lockstep-priority {} or --wait block keep it fast)",
            node::sched::SUGGESTED_LOCKSTEP_PRIORITY
        ),
        _ => String::new(),
    }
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
    check_args(sc, args)?;
    let with_wait;
    let sc = match args.wait {
        Some(w) if w != sc.run.wait => {
            let mut s = sc.clone();
            s.run.wait = w;
            with_wait = s;
            &with_wait
        }
        _ => sc,
    };
    // The placement and the chain's priority, resolved once: every later use reads
    // `args.cpu` and `args.lockstep_priority`.
    let realtime = sc.run.mode == RunModeConfig::Realtime;
    let (priority, cpu) = if realtime {
        (0, args.placement(sc.run.wait, realtime))
    } else {
        args.lockstep_plan(sc.run.lockstep_priority, sc.run.wait)
            .map_err(UsageError)?
    };
    let resolved = LockstepArgs {
        cpu: Some(cpu),
        lockstep_priority: Some(priority),
        ..args.clone()
    };
    let args = &resolved;
    let bin_dir = spawn::role_binaries(args)?;
    let plan = Plan::prepare(sc, cache, dir, from, args)?;
    // Said once the run is sure to start (a refused input stays one line).
    if !realtime {
        let how = if priority > 0 {
            format!(", every process SCHED_FIFO {priority}")
        } else {
            busy_hint(sc.run.wait)
        };
        tracing::info!("rig: lockstep waits {} on {cpu}{how}", sc.run.wait);
    }
    let prefix = args
        .prefix
        .clone()
        .unwrap_or_else(|| ipc_types::owner::fresh_prefix("rig"));
    // iceoryx2 warns about every dead-node signal it cannot deliver while cleaning up;
    // the rig reports what it cleaned itself (IOX2_LOG_LEVEL overrides).
    node::log::set_iceoryx2_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let config = cleanup::clean_before_start(&prefix)?;
    write_iox2_config(&plan.dir, &config)?;
    let rig_node = create_node(&config, "hil-rig")?;
    let control: TopicPublisher<RunControl> = open_run_control(&rig_node)?.publisher()?;
    let run_id = new_run_id();
    let cache_abs = absolute(cache)?;
    let mut wheel_sim = spawn::start_wheel_sim(sc, args, &bin_dir, &plan.dir)?;
    let members = Launch {
        bin_dir: &bin_dir,
        prefix: &prefix,
        role_path: &plan.role_path,
        run_id,
        cache: &cache_abs,
        wheel_device: wheel_sim.as_ref().map(|ws| ws.device.as_path()),
        args,
    }
    .start_members(&rig_node)?;
    supervise::keep_monitor_off_chain(
        plan.roles.realtime.as_ref(),
        args.placement(sc.run.wait, realtime),
    );
    spawn::write_processes_json(&plan.dir, &prefix, run_id, &members)?;
    tracing::info!("{}", recipe(&prefix, &plan.dir));

    let mut rig = Rig {
        members,
        control,
        config,
        clock: MonotonicClock::new()?,
        rejects: RejectCounter::new(),
        params: plan.params(run_id),
        deadline_s: plan.deadline_s,
        seq: 0,
        rss: BTreeMap::new(),
        reported: None,
        dir: plan.dir.clone(),
        progress: args
            .progress
            .then(|| supervise::ProgressLine::open(&prefix))
            .flatten(),
    };
    let outcome = rig.supervise(args.start_timeout_s);
    let mut end = End {
        rig,
        rig_node,
        plan,
        prefix,
    };
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => {
            // The processes stop, and the prefix is left clean, on an error too.
            end.rig.stop_all(RunCommand::Abort);
            spawn::stop_wheel_sim(&mut wheel_sim);
            end.release();
            return Err(e);
        }
    };
    match outcome {
        Outcome::Finished { loop_wall_s } => end.finished(&mut wheel_sim, loop_wall_s, t_total),
        Outcome::Fault(f) => end.faulted(&mut wheel_sim, f),
        Outcome::Signal => end.signalled(),
    }
}

/// Refuses a deadline outside (0, `PERIOD_MAX_S`]; notes that checkpoints are not written
/// through the processes.
fn check_args(sc: &Scenario, args: &LockstepArgs) -> anyhow::Result<()> {
    if !(args.deadline_s > 0.0 && args.deadline_s <= ipc_types::limits::PERIOD_MAX_S) {
        return Err(UsageError(format!(
            "--deadline-s {} must be in (0, {}]",
            args.deadline_s,
            ipc_types::limits::PERIOD_MAX_S
        ))
        .into());
    }
    if sc.run.checkpoint_at_tau > 0.0 {
        warn!("rig: note: [run] checkpoint_at_tau is written by --inprocess runs only");
    }
    args.remote.check(&args.external).map_err(UsageError)?;
    if let Ok(t) = roles::events::Timeline::new(&sc.event) {
        if let Some(r) = args.external.iter().find(|r| t.restart_events(**r) != 0) {
            let r = r.slug();
            return Err(UsageError(format!(
                "--external {r}: a role_restart event needs the rig to start {r} (it cannot restart a process it did not start)"
            ))
            .into());
        }
        if let Some(r) = args
            .remote
            .remote
            .iter()
            .find(|r| t.restart_events(**r) != 0)
        {
            let r = r.slug();
            return Err(UsageError(format!(
                "--remote {r}: a role_restart event needs {r} on this host (the restart point is not carried over the link)"
            ))
            .into());
        }
    }
    Ok(())
}

/// A run id no other run of this machine has: the pid and the wall clock.
fn new_run_id() -> u64 {
    (u64::from(std::process::id()) << 32)
        ^ std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
}

/// The run folder and what the roles are told (step 1).
struct Plan {
    /// The run folder (absolute).
    dir: PathBuf,
    /// The role file as written.
    roles: RoleFileOut,
    /// `<dir>/roles.toml`.
    role_path: PathBuf,
    /// The role file's hash.
    hash: u64,
    /// \[s\] control period.
    dt: f64,
    /// \[tick\] first tick (a segment's, else 0).
    tick_start: u64,
    /// \[tick\] first tick that does not run.
    tick_end: u64,
    /// 0 in lockstep; the time scale in real time.
    time_scale: f64,
    /// \[s\] the input deadline of the run (see [`Plan::fault_deadline_s`]).
    deadline_s: f64,
}

impl Plan {
    /// Creates the run folder and writes the role file (with the checkpoint `from`'s
    /// parts for a segment).
    fn prepare(
        sc: &Scenario,
        cache: &Path,
        dir: &Path,
        from: Option<&Path>,
        args: &LockstepArgs,
    ) -> anyhow::Result<Self> {
        let tables = tables_for(sc, cache)?;
        let dir = absolute(dir)?;
        drop(FolderSink::create(&dir, sc)?);
        let mut roles = role_file(sc, &tables, &dir);
        roles.run.lockstep_priority = args.lockstep_priority.unwrap_or(0);
        if let Some(rt) = roles.realtime.as_mut() {
            rt.across_link = !args.remote.remote.is_empty();
            rt.check_waits(rt.period_ns(roles.run.control_period_s))
                .map_err(UsageError)?;
        }
        if let Some(p) = from {
            let c = LoopCheckpoint::read(p)?;
            let seg = SegmentOut::of(&c, &roles, &tables)
                .with_context(|| format!("checkpoint {}", p.display()))?;
            roles.segment = Some(seg);
        }
        let role_path = dir.join(ROLE_FILE_NAME);
        let hash = write_role_file(&roles, &role_path)?;
        let dt = roles.run.control_period_s;
        let tick_end = tick_end(roles.run.stop_t_s, dt);
        let tick_start = roles.segment.as_ref().map_or(0, |g| g.tick);
        let time_scale = roles.realtime.as_ref().map_or(0.0, |r| r.time_scale);
        let deadline_s = Self::fault_deadline_s(&roles, args);
        Ok(Self {
            dir,
            roles,
            role_path,
            hash,
            dt,
            tick_start,
            tick_end,
            time_scale,
            deadline_s,
        })
    }

    /// `--deadline-s`; in real time at least three wall periods (an input can
    /// legitimately be silent for a few of them, and the fault deadline, and the heartbeat
    /// timeout twice it, must exceed that), capped at `PERIOD_MAX_S`.
    fn fault_deadline_s(roles: &RoleFileOut, args: &LockstepArgs) -> f64 {
        let dt = roles.run.control_period_s;
        match &roles.realtime {
            Some(r) => args
                .deadline_s
                .max(3.0 * r.period_ns(dt) as f64 * 1e-9)
                .min(ipc_types::limits::PERIOD_MAX_S),
            None => args.deadline_s,
        }
    }

    /// What every RunControl of the run carries.
    fn params(&self, run_id: u64) -> RunParams {
        RunParams {
            run_id,
            hash: self.hash,
            tick_start: self.tick_start,
            tick_end: self.tick_end,
            dt: self.dt,
            deadline_s: self.deadline_s,
            time_scale: self.time_scale,
        }
    }
}

/// The end of a supervised run (step 6 or a fault): what is stopped, written and removed.
struct End {
    rig: Rig,
    rig_node: Node<ipc::Service>,
    plan: Plan,
    prefix: String,
}

impl End {
    /// The plant finished: its `result.json`, Stop, `health.json`, the real-time reports.
    fn finished(
        mut self,
        wheel_sim: &mut Option<WheelSimProcess>,
        loop_wall_s: f64,
        t_total: Instant,
    ) -> anyhow::Result<LockstepRun> {
        let dir = &self.plan.dir;
        let p = dir.join("result.json");
        let result = fs::read_to_string(&p)
            .map_err(anyhow::Error::from)
            .and_then(|text| Ok(serde_json::from_str::<RunResult>(&text)?))
            .with_context(|| p.display().to_string());
        self.rig.stop_all(RunCommand::Stop);
        spawn::stop_wheel_sim(wheel_sim);
        // The wheels process has written its serial statistics on exit.
        let degraded = crate::serial_rig::read_serial_stats(dir).and_then(|st| {
            let reasons = st.map_or_else(Vec::new, |st| {
                crate::serial_rig::degradations(&st, &self.plan.roles.wheels.serial)
            });
            if !reasons.is_empty() && result.is_ok() {
                crate::serial_rig::mark_degraded(dir, &reasons)?;
            }
            Ok(reasons)
        });
        let health = self.write_health();
        let remote_roles: Vec<Role> = self
            .rig
            .members
            .iter()
            .filter(|m| m.remote)
            .map(|m| m.role)
            .collect();
        let timing = match &self.plan.roles.realtime {
            Some(r) => RunTiming::collect(dir, r.time_scale, &self.rig.rss_kb()).and_then(|t| {
                fs::write(dir.join("timing.json"), serde_json::to_string_pretty(&t)?)?;
                fs::write(dir.join("timing.txt"), t.text())?;
                Ok(Some(t))
            }),
            None => Ok(None),
        };
        // Everything is stopped: the prefix is left clean whatever failed above.
        let (dir, prefix, tick_start) = self.release();
        let (result, health, timing, degraded) = (result?, health?, timing?, degraded?);
        for d in &degraded {
            warn!("rig: run degraded: {d}");
        }
        Ok(LockstepRun {
            result,
            health,
            run_dir: dir,
            prefix,
            wall_total_s: t_total.elapsed().as_secs_f64(),
            wall_supervised_s: loop_wall_s,
            timing,
            tick_start,
            degraded,
            remote_roles,
            zenoh_rtt: None,
        })
    }

    /// A fault: Abort, `health.json`, `fault.json`, and the [`RunFault`] error.
    fn faulted(
        mut self,
        wheel_sim: &mut Option<WheelSimProcess>,
        mut f: Fault,
    ) -> anyhow::Result<LockstepRun> {
        self.rig.stop_all(RunCommand::Abort);
        // The heartbeats seen at detection lag the chain by up to a heartbeat period; the
        // last ones (after the Abort) carry the tick each role really reached.
        f.tick = f.tick.max(self.rig.newest_tick());
        spawn::stop_wheel_sim(wheel_sim);
        let health = self.write_health();
        let written = serde_json::to_string_pretty(&f)
            .map_err(anyhow::Error::from)
            .and_then(|text| Ok(fs::write(self.plan.dir.join("fault.json"), text)?));
        let (dir, prefix, _) = self.release();
        let health = health?;
        written?;
        Err(RunFault {
            fault: f,
            run_dir: dir,
            prefix,
            health,
        }
        .into())
    }

    /// The rig was signalled: Abort, and the error naming the kept records.
    fn signalled(mut self) -> anyhow::Result<LockstepRun> {
        self.rig.stop_all(RunCommand::Abort);
        let (dir, _, _) = self.release();
        bail!("stopped by a signal; records kept in {}", dir.display())
    }

    /// Each role's last heartbeat, also written to `health.json`.
    fn write_health(&self) -> anyhow::Result<BTreeMap<String, RoleHealth>> {
        let health = self.rig.health();
        fs::write(
            self.plan.dir.join("health.json"),
            serde_json::to_string_pretty(&health)?,
        )?;
        Ok(health)
    }

    /// Closes the rig's ports and node, then removes the prefix's files once no node is
    /// left; returns the run folder, the prefix and the first tick.
    fn release(self) -> (PathBuf, String, u64) {
        let End {
            rig,
            rig_node,
            plan,
            prefix,
        } = self;
        drop(rig);
        drop(rig_node);
        let _ = node::stale::remove_prefix_leftovers(&prefix);
        (plan.dir, prefix, plan.tick_start)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use node::tick_time_s;

    /// The paper's scenario and its tables (from the shared cache).
    pub(crate) fn gp() -> (Scenario, std::sync::Arc<guidance::tables::GuidanceTables>) {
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
}
