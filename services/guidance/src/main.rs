//! `guidance`: the VTD-NOG process of the lockstep rig, a thin adapter of
//! [`guidance::online::OnlineGuidance::poll`] (paper eqs. 23–31) to iceoryx2.
//!
//! | direction | topic / file | use |
//! |---|---|---|
//! | in | `hil/plant/state` | the measured polar state at the sampling times |
//! | out | `hil/guidance/command` | the command of interval j, `header.tick` = the state's tick |
//! | out | `hil/guidance/heartbeat` | health, ~10 Hz |
//! | out | `guidance.csv` | one row per update, in `rig::run::FolderSink`'s format |
//!
//! **Sampling without waking on every tick.** Guidance needs the state only at its sampling
//! ticks, and the chain cannot pass one without it: attitude waits at exactly those ticks
//! for the command (`node::command_due`, the same rule as `poll`'s `t ≥ t_next`). So
//! guidance may read states late, and when it reads them it calls `poll` on each in order:
//! the first state with `t_k ≥ t_next` is the newest one there can be (the plant cannot
//! publish state(k+1) before attitude answered tick k), so the update is computed from
//! exactly the state the in-process loop uses. Lateness only costs latency, never a value.
//!
//! To spend no wake-up on ticks where nothing is due, the process waits in two ways:
//! - **far** from the next sampling tick: a timed sleep of at most [`FAR_SLEEP_MAX`] (only
//!   run control attached), its state listener left "notified", so the plant's per-tick
//!   notify costs it one atomic operation and no system call;
//! - **near** it (expected within [`NEAR_WINDOW`] at the observed tick rate, or before the
//!   rate is known): woken by every state.
//!
//! Input deadline: a fault when no new state has appeared for `input_deadline_s` while an
//! update is still to come.

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use guidance::mission::MissionParams;
use guidance::online::{OnlineConfig, OnlineGuidance, UpdateInfo};
use guidance::tables::{self, CacheOutcome, TableOptions};
use ipc_types::{
    open_guidance_command, open_plant_state, GuidanceCommand, Header, ProcessState, Role,
};
use node::lockstep::HEARTBEAT_PERIOD;
use node::wait::{waitset, Waiter};
use node::{exit, Health, NodeArgs, NodeError, Process, RoleFile, StopReason};
use serde::Deserialize;

/// Switch to per-tick wake-ups when the next sampling tick is expected within this.
pub const NEAR_WINDOW: Duration = Duration::from_millis(2);
/// Longest timed sleep while far from the next sampling tick (bounds the latency when the
/// rate estimate is wrong).
pub const FAR_SLEEP_MAX: Duration = Duration::from_millis(20);
/// Shortest timed sleep worth taking (the WaitSet's epoll timeout has 1 ms granularity).
pub const FAR_SLEEP_MIN: Duration = Duration::from_millis(1);

#[derive(Parser, Debug)]
#[command(
    name = "guidance",
    about = "VTD-NOG guidance process of the HIL rig (lockstep)"
)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    /// Folder of the guidance-table cache (default: $HIL_RIG_CACHE or ./cache); the tables
    /// are computed there when missing.
    #[arg(long)]
    cache_dir: Option<PathBuf>,
}

/// The role file's `[guidance]` section (the scenario's `[mission]`, `[tables]`, `[guidance]`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GuidanceSection {
    mission: MissionParams,
    tables: TableOptions,
    online: OnlineConfig,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("guidance: error: {e:#}");
            ExitCode::from(
                e.downcast_ref::<NodeError>()
                    .map_or(exit::FAILURE, NodeError::exit_code),
            )
        }
    }
}

/// Appends one row of `guidance.csv` (the format of `rig::run::FolderSink::interval`).
fn log_row(out: &mut File, i: &UpdateInfo) -> std::io::Result<()> {
    let line = format!(
        "{},{},{},{},{},{},{},{},{},{:e},{:e},{:e},{}\n",
        i.k,
        i.t_s,
        i.tau,
        i.tau_next,
        i.tf_s,
        i.t_final_pred_s,
        i.dtf_s,
        i.dr_m,
        i.dv_m_s,
        i.dmu,
        i.max_dalpha_rad,
        i.max_dbeta_rad,
        u8::from(i.last)
    );
    out.write_all(line.as_bytes())
}

/// Wake-up counts, reported on exit.
#[derive(Debug, Default)]
struct Wakes {
    far: u64,
    near: u64,
}

fn run(cli: &Cli) -> anyhow::Result<u8> {
    let file = RoleFile::load(&cli.node.config)?;
    let run = file.run()?;
    let sec: GuidanceSection = file.section("guidance")?;
    let cache = cli
        .cache_dir
        .clone()
        .or_else(|| std::env::var_os("HIL_RIG_CACHE").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("cache"));
    let (t, outcome, path) = tables::load_or_compute(&cache, &sec.mission, &sec.tables)
        .map_err(|e| NodeError::Model(e.to_string()))?;
    if let CacheOutcome::Miss { reason } = outcome {
        eprintln!(
            "guidance: computed the tables into {}{}",
            path.display(),
            reason.map(|r| format!(" ({r})")).unwrap_or_default()
        );
    }
    let mut g = match node::segment::part::<guidance::online::OnlineState>(&file, "guidance")? {
        Some(st) => OnlineGuidance::with_state(Arc::new(t), sec.online, st)
            .map_err(|e| NodeError::Model(format!("guidance segment state: {e}")))?,
        None => OnlineGuidance::new(Arc::new(t), sec.online),
    };
    let log_path = run.run_dir.join("guidance.csv");
    let mut log = OpenOptions::new()
        .append(true)
        .open(&log_path)
        .with_context(|| format!("{} (created by rig run)", log_path.display()))?;

    let proc = Process::open(Role::Guidance, &cli.node)?;
    let state_sub = open_plant_state(proc.node())?.subscriber()?;
    let cmd_pub = open_guidance_command(proc.node())?.publisher()?;
    let mut h = Health::default();
    let timeout = Duration::from_secs_f64(cli.node.start_timeout_s);
    let started = match proc.await_start(&mut h, file.hash(), timeout)? {
        Ok(s) => s,
        Err(r) => return Ok(r.exit_code()),
    };
    let run_id = started.control.run_id;
    let realtime = match node::realtime::section_for(&file, &started) {
        Ok(r) => r,
        Err(e) => return Ok(proc.fault(run_id, &mut h, &e)),
    };
    h.state = ProcessState::Running;
    proc.beat(&mut h)?;
    let mut rt = match &realtime {
        Some(sec) => Some(RtGuidance::new(&proc, &run, sec, run_id)?),
        None => None,
    };

    let ws_near = waitset()?;
    let near = Waiter::new(&ws_near, &[&state_sub, proc.control()])?;
    let ws_far = waitset()?;
    let far = Waiter::new(&ws_far, &[proc.control()])?;
    let mut cmd = Box::new(GuidanceCommand::ZERO);
    let mut seq = 0u64;
    let mut wakes = Wakes::default();
    let dt = run.control_period_s;
    // Newest state seen: tick and when (ns); rate estimate in ticks per ns.
    let mut newest: Option<u64> = None;
    // When the newest state was first seen [ns], and the (tick, ns) of the last observation.
    let mut progress_ns = proc.now_ns();
    let mut last_obs: Option<(u64, u64)> = None;
    let mut rate_tick_per_ns: Option<f64> = None;
    let mut was_far = false;
    let mut upstream_gone = false;
    let code = loop {
        // Read every buffered state, in order; update at the first one that is due.
        let mut advanced = None;
        while let Some(s) = state_sub
            .receive(&mut h.rejects)
            .map_err(|e| NodeError::ipc("receiving states", e))?
        {
            if newest.is_some_and(|k| s.header.tick <= k) {
                h.rejects.record_stale();
                continue;
            }
            newest = Some(s.header.tick);
            advanced = Some(s.header.tick);
            h.tick = s.header.tick;
            h.t_s = s.header.t_s;
            let polled_ns = rt.as_mut().map(|r| r.on_state(&proc, &s));
            match g.poll(s.header.t_s, &s.nav_polar, s.mass_kg, &mut cmd) {
                Ok(Some(info)) => {
                    cmd.header = Header::new(s.header.tick, s.header.t_s, proc.now_ns(), seq);
                    cmd_pub.publish(&cmd)?;
                    seq += 1;
                    if let (Some(r), Some(p)) = (rt.as_mut(), polled_ns) {
                        r.on_update(&proc, &s, p, cmd.header.stamp_ns);
                    }
                    log_row(&mut log, &info).with_context(|| log_path.display().to_string())?;
                }
                Ok(None) => {}
                Err(e) => {
                    let e = NodeError::Model(format!("guidance at t = {} s: {e}", s.header.t_s));
                    return Ok(fault(&proc, run_id, &mut h, &e, &wakes));
                }
            }
        }
        let now = proc.now_ns();
        if let Some(k1) = advanced {
            if let Some((k0, t0)) = last_obs {
                if now > t0 && k1 > k0 {
                    let r = (k1 - k0) as f64 / (now - t0) as f64;
                    rate_tick_per_ns = Some(rate_tick_per_ns.map_or(r, |old| 0.5 * (old + r)));
                }
            }
            last_obs = Some((k1, now));
            progress_ns = now;
        }
        proc.beat_if_due(&mut h)?;
        if let Some(r) = rt.as_mut() {
            r.rec.maybe_flush(now)?;
        }
        let waiting_for_states = !g.finished() && !upstream_gone;
        let stalled = Duration::from_nanos(now.saturating_sub(progress_ns));
        if waiting_for_states && newest.is_some() && stalled >= started.deadline {
            h.missed_deadlines += 1;
            let e = NodeError::Deadline {
                topic: ipc_types::Topic::PlantState.service_name(),
                from: Role::Plant,
                tick: newest.map_or(0, |k| k + 1),
                deadline_s: started.deadline.as_secs_f64(),
            };
            return Ok(fault(&proc, run_id, &mut h, &e, &wakes));
        }
        // Choose how to wait.
        let far_sleep = if waiting_for_states {
            far_sleep(g.next_sampling_s(), dt, newest, rate_tick_per_ns)
        } else {
            Some(HEARTBEAT_PERIOD)
        };
        let (out, control) = match far_sleep {
            Some(d) => {
                was_far = true;
                wakes.far += 1;
                (far.wait(d)?, 0)
            }
            None => {
                if was_far {
                    // Consume what accumulated while far, so the next state wakes us, and
                    // read again: a state may have come between the read and the consume.
                    state_sub
                        .take_notifications()
                        .map_err(|e| NodeError::ipc("consuming notifications", e))?;
                    was_far = false;
                    continue;
                }
                wakes.near += 1;
                let left = started.deadline.saturating_sub(stalled);
                let o = near.wait(left.clamp(FAR_SLEEP_MIN, HEARTBEAT_PERIOD))?;
                if o.publisher_dead(0) {
                    let e = NodeError::PublisherDead {
                        topic: ipc_types::Topic::PlantState.service_name(),
                        from: Role::Plant,
                    };
                    return Ok(fault(&proc, run_id, &mut h, &e, &wakes));
                }
                if o.publisher_dropped(0) {
                    upstream_gone = true;
                }
                (o, 1)
            }
        };
        if out.signal {
            break StopReason::Signal.exit_code();
        }
        if out.fired(control) {
            if let Some(r) = proc.poll_control(run_id, &mut h)? {
                break r.exit_code();
            }
        }
    };
    h.state = ProcessState::Stopping;
    let _ = proc.beat(&mut h);
    if let Some(r) = rt {
        r.finish(&proc, &h, &wakes)?;
    }
    eprintln!(
        "guidance: {} updates; wake-ups: {} timed (far), {} per state (near)",
        g.state().k,
        wakes.far,
        wakes.near
    );
    Ok(code)
}

/// The timed sleep to take when the next sampling tick is far, or `None` to wait for every
/// state: `t_next` \[s\] the next sampling time, `dt` \[s\] the control period, `newest` the
/// newest tick seen, `rate` the observed ticks per ns.
fn far_sleep(t_next: f64, dt: f64, newest: Option<u64>, rate: Option<f64>) -> Option<Duration> {
    let (k, r) = (newest?, rate?);
    if r <= 0.0 {
        return None;
    }
    let due_tick = (t_next / dt).ceil();
    let ticks_left = due_tick - k as f64;
    if ticks_left <= 1.0 {
        return None;
    }
    let eta = Duration::from_nanos((ticks_left / r) as u64);
    let sleep = eta.checked_sub(NEAR_WINDOW)?;
    if sleep < FAR_SLEEP_MIN {
        return None;
    }
    Some(sleep.min(FAR_SLEEP_MAX))
}

fn fault(proc: &Process, run_id: u64, h: &mut Health, e: &NodeError, w: &Wakes) -> u8 {
    eprintln!(
        "guidance: wake-ups before the fault: {} timed, {} per state",
        w.far, w.near
    );
    proc.fault(run_id, h, e)
}

/// What the realtime metrics mean for guidance (written into its timing report).
const GUIDANCE_MEANING: &str = "ticks: guidance updates; lateness: state(k) publish stamp -> read for the update (guidance reads far-off states late on purpose); compute: poll() of an update; e2e: state(k) published -> command(k) published; misses: updates published later than attitude's command wait (command_wait_fraction of the period)";

/// Guidance's real-time statistics: one tick per update.
struct RtGuidance {
    rec: node::realtime::RtRecorder,
    state_mon: node::timing::DeadlineMonitor,
    cmd_wait_ns: u64,
    warnings: Vec<String>,
    late_commands: u64,
    states: u64,
}

impl RtGuidance {
    fn new(
        proc: &Process,
        run: &node::RunSection,
        sec: &node::realtime::RealtimeSection,
        run_id: u64,
    ) -> Result<Self, NodeError> {
        let warnings =
            node::realtime::prepare_thread(Role::Guidance, sec.config.settings(Role::Guidance));
        let period_ns = sec.period_ns(run.control_period_s);
        let deadline_ns = sec.input_deadline_ns(period_ns);
        Ok(Self {
            rec: node::realtime::RtRecorder::new(
                Role::Guidance,
                &run.run_dir,
                period_ns,
                proc.now_ns(),
                sec.config.interval_log_s,
                &format!("guidance run {run_id:016x} time_scale {}", sec.time_scale),
            )?,
            state_mon: node::timing::DeadlineMonitor::new(deadline_ns).map_err(NodeError::Sched)?,
            cmd_wait_ns: (sec.config.command_wait_fraction * period_ns as f64) as u64,
            warnings,
            late_commands: 0,
            states: 0,
        })
    }

    /// A state was read; returns when (ns), the start of a possible update.
    fn on_state(&mut self, proc: &Process, s: &ipc_types::PlantState) -> u64 {
        self.state_mon.on_input(s.header.stamp_ns);
        self.states += 1;
        proc.now_ns()
    }

    /// An update from state `s`, polled from `polled_ns`, published at `published_ns`.
    fn on_update(
        &mut self,
        proc: &Process,
        s: &ipc_types::PlantState,
        polled_ns: u64,
        published_ns: u64,
    ) {
        let stamp = s.header.stamp_ns;
        self.rec.stats.record_tick(&node::timing::Tick {
            seq: self.rec.stats.ticks(),
            slot: s.header.tick,
            deadline_ns: stamp,
            woke_ns: polled_ns,
            lateness_ns: polled_ns.saturating_sub(stamp),
            missed_slots: 0,
            overrun: false,
        });
        self.rec
            .stats
            .record_compute_ns(proc.now_ns().saturating_sub(polled_ns));
        let e2e = published_ns.saturating_sub(stamp);
        self.rec.stats.record_e2e_ns(e2e);
        if e2e > self.cmd_wait_ns {
            self.late_commands += 1;
            self.rec.stats.record_miss();
        }
    }

    fn finish(self, proc: &Process, h: &Health, w: &Wakes) -> Result<(), NodeError> {
        let counters = [
            ("late_commands", self.late_commands),
            ("states_read", self.states),
            ("wakeups_far", w.far),
            ("wakeups_near", w.near),
            ("lost_messages", h.lost_messages),
            ("rejected", h.rejects.total()),
        ];
        self.rec.finish(
            proc.now_ns(),
            GUIDANCE_MEANING,
            &[("hil/plant/state", &self.state_mon)],
            self.warnings,
            &counters,
        )?;
        Ok(())
    }
}
