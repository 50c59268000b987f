//! The target side with the role inside `hil-link serve`'s own Zenoh process: the default
//! for attitude in a lockstep run.
//!
//! The process path ([`crate::serve`]) runs the role's binary behind a mirror of the rig's
//! topics in an iceoryx2 prefix of its own: each tick crosses a thread hand-off and two
//! iceoryx2 hops on the target, and another wake-up to put the answer on Zenoh. Here the
//! Zenoh callback of the state (and of the command) hands the message to a
//! [`node::follow::Follower`] and puts the torque it returns at once, from the same thread:
//! the target adds to the link's round trip only the controller's step. The rules of the
//! tick are the node runtime's own (see [`node::follow`]), so the run is the same, bit for
//! bit.
//!
//! What the role's process does around its loop is done here on the same keys the process
//! path uses (docs/wire.md §10), from the node's functions:
//! - the Start: [`node::process::accept_start`] and [`node::runtime::check_start`] (role
//!   file hash, mode, segment tick, real time refused: that runs the process path);
//! - heartbeats every [`node::lockstep::HEARTBEAT_PERIOD`] with the health counters
//!   ([`node::Health::heartbeat`]), and the link's stats every [`crate::serve::STATS_EVERY`];
//! - deadlines ([`node::follow::Follower::check_deadline`]) looked at every [`TIMER`];
//! - a fault: its line ([`node::process::fault_line`]) on stderr, in the work folder and on
//!   `link/fault/<role>` before the first `Faulted` heartbeat, then `Faulted` heartbeats until
//!   the rig's Stop/Abort or [`FAULT_LINGER`];
//! - the end: `Stopping` heartbeats after the last tick until the rig's Stop (or
//!   [`STOP_WAIT_MAX`]); SIGTERM/SIGINT; the rig side gone (its liveliness token) aborts.
//!
//! `--cpu` pins the main thread only: the session's threads exist before the role file says
//! which path the run takes, and the role steps on Zenoh's receiving thread.
//!
//! Not here: real time, guidance, and scenarios that kill or restart a role (their process
//! is killed and started again): [`applies`] sends those to the process path.

use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use ipc_types::{
    GuidanceCommand, Heartbeat, PlantState, ProcessState, Role, RunCommand, RunControl, Topic,
};
use node::follow::{Follower, Waiting};
use node::lockstep::{CommandSlot, FAULT_LINGER};
use node::process::{accept_start, fault_file, fault_line, STOP_WAIT_MAX};
use node::segment::SegmentStart;
use node::{exit, Health, NodeError, RoleFile, RunSection, StopReason};
use roles::attitude::AttitudeRole;
use timing::{Clock, MonotonicClock};
use tracing::{info, warn};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::{Session, Wait};

use crate::bridge::TargetStats;
use crate::forward::{arrived, publisher, put_msg, stamp_of, Latency, LinkRejects, Warned};
use crate::keys::{self, SessionInfo};
use crate::{fail, Fail};

/// How often the main thread looks at deadlines, the Start timeout and the end.
pub const TIMER: Duration = Duration::from_millis(5);

/// True when `role` of the run of `file` runs inside the target's Zenoh process: attitude,
/// lockstep, and no scripted kill or restart of a role.
pub fn applies(role: Role, file: &RoleFile) -> Result<bool, NodeError> {
    if role != Role::Attitude || file.realtime()?.is_some() {
        return Ok(false);
    }
    let tl = roles::sections::timeline_of(file)?;
    Ok(!(tl.kills_a_role() || tl.restarts_a_role()))
}

/// Where the run stands.
enum Phase {
    /// Before the Start: the role built, what arrived early held.
    Starting(Option<Box<AttitudeRole>>),
    /// After it.
    Running(Box<Follower<AttitudeRole>>),
}

/// What the callbacks and the main thread share.
struct Core {
    phase: Phase,
    /// The health counters before the Start (the follower's after it).
    h: Health,
    fault: Option<NodeError>,
    stop: Option<StopReason>,
    rig_gone: bool,
    file: RoleFile,
    run: RunSection,
    segment: Option<SegmentStart>,
    run_id: u64,
    rig_hash: u64,
    restart_deadline: Duration,
    held_state: Option<PlantState>,
    held_cmd: Option<Box<GuidanceCommand>>,
    state: Box<PlantState>,
    cmd: Box<GuidanceCommand>,
    ctl: RunControl,
    warned: [Warned; 3],
    rejects: LinkRejects,
    latency: Latency,
    out: Publisher<'static>,
    clock: MonotonicClock,
}

impl Core {
    fn health(&mut self) -> &mut Health {
        match &mut self.phase {
            Phase::Running(f) => &mut f.h,
            Phase::Starting(_) => &mut self.h,
        }
    }

    fn live(&self) -> bool {
        self.fault.is_none() && self.stop.is_none()
    }

    fn set_fault(&mut self, e: NodeError) {
        if self.fault.is_none() {
            self.fault = Some(e);
        }
    }

    /// Puts the output the follower made (if any); a failed put is a fault.
    fn answer(
        out: Result<Option<&ipc_types::TorqueCommand>, NodeError>,
        zout: &Publisher<'static>,
        clock: &MonotonicClock,
    ) -> Result<(), NodeError> {
        if let Some(m) = out? {
            put_msg(zout, Topic::TorqueCommand, m, clock).map_err(NodeError::Protocol)?;
        }
        Ok(())
    }

    /// A payload of the state (`command` false) or the command arrived: decoded, validated
    /// and its latency recorded, then held before the Start or handed to the follower, whose
    /// output goes out at once; a follower's error is the run's fault.
    fn on_input(&mut self, command: bool, bytes: &[u8], stamp: Option<u64>) {
        let now = self.clock.now_ns();
        let (rejects, latency) = (&mut self.rejects, &mut self.latency);
        let ok = if command {
            let w = &mut self.warned[1];
            arrived(
                Topic::GuidanceCommand,
                bytes,
                now,
                &mut *self.cmd,
                rejects,
                w,
            )
        } else {
            let w = &mut self.warned[0];
            arrived(Topic::PlantState, bytes, now, &mut *self.state, rejects, w)
        };
        if !ok {
            return;
        }
        if let Some(s) = stamp {
            latency.record(now.saturating_sub(s));
        }
        if !self.live() {
            return;
        }
        let (zout, clock) = (&self.out, &self.clock);
        let r = match (&mut self.phase, command) {
            (Phase::Starting(_), false) => {
                self.held_state = Some(*self.state);
                Ok(())
            }
            (Phase::Starting(_), true) => {
                self.held_cmd = Some(self.cmd.clone());
                Ok(())
            }
            (Phase::Running(f), false) => Self::answer(f.on_input(&self.state, now), zout, clock),
            (Phase::Running(f), true) => Self::answer(f.on_command(&self.cmd, now), zout, clock),
        };
        if let Err(e) = r {
            self.set_fault(e);
        }
    }

    fn on_control(&mut self, bytes: &[u8]) {
        let now = self.clock.now_ns();
        if !arrived(
            Topic::RunControl,
            bytes,
            now,
            &mut self.ctl,
            &mut self.rejects,
            &mut self.warned[2],
        ) || self.ctl.run_id != self.run_id
        {
            return;
        }
        match self.ctl.command() {
            Some(RunCommand::Stop) => self.stop = self.stop.or(Some(StopReason::Stop)),
            Some(RunCommand::Abort) => self.stop = Some(StopReason::Abort),
            Some(RunCommand::Start) if self.live() => {
                if let Err(e) = self.start(now) {
                    self.set_fault(e);
                }
            }
            _ => {}
        }
    }

    /// The Start (the link repeats it: taken once), then what arrived before it.
    fn start(&mut self, now: u64) -> Result<(), NodeError> {
        let Phase::Starting(role) = &mut self.phase else {
            return Ok(());
        };
        let started = accept_start(&self.ctl, self.rig_hash)?;
        node::runtime::check_start(&self.file, self.segment.as_ref(), &started)?;
        let role = role
            .take()
            .ok_or_else(|| NodeError::Protocol("the role was taken".into()))?;
        let role = *role;
        let cmd = CommandSlot::new(self.segment.take().and_then(|s| s.cmd));
        let f = Follower::new(
            role,
            &started,
            self.run.control_period_s,
            cmd,
            self.restart_deadline,
            now,
        )?;
        self.phase = Phase::Running(Box::new(f));
        info!(
            "hil-link serve: attitude: run {:016x} started at tick {}, in this process",
            self.run_id, started.control.tick_start
        );
        let Phase::Running(f) = &mut self.phase else {
            unreachable!("set above")
        };
        if let Some(c) = self.held_cmd.take() {
            Self::answer(f.on_command(&c, now), &self.out, &self.clock)?;
        }
        if let Some(s) = self.held_state.take() {
            Self::answer(f.on_input(&s, now), &self.out, &self.clock)?;
        }
        Ok(())
    }
}

fn lock(c: &Mutex<Core>) -> MutexGuard<'_, Core> {
    // A callback that panicked leaves the state as it was; the run goes on to its fault.
    c.lock().unwrap_or_else(|p| p.into_inner())
}

/// Runs the role of the session `info` (its role file written at `role_path` in `work`)
/// inside this process, on session `z` with schema attribute `schema`; returns the exit code.
pub fn run(
    a: &crate::serve::ServeArgs,
    z: &Session,
    info: &SessionInfo,
    file: RoleFile,
    work: &Path,
) -> Result<u8, Fail> {
    let role = a.role;
    let schema = &a.schema;
    node::sched::place(a.cpu.0).map_err(fail(exit::FAILURE))?;
    if node::config::role_file_hash(&info.roles_toml) != info.roles_hash {
        return Err((
            exit::REFUSED,
            format!(
                "the rig's role file does not hash to the {:016x} it announced",
                info.roles_hash
            ),
        ));
    }
    let run = file.run().map_err(fail(exit::FAILURE))?;
    let segment = node::segment::start(&file).map_err(fail(exit::FAILURE))?;
    let attitude = AttitudeRole::from_role_file(&file, &run).map_err(fail(exit::FAILURE))?;
    let clock = MonotonicClock::new().map_err(fail(exit::FAILURE))?;
    let key = |t: Topic| keys::topic_key_with(schema, t);
    let lkey = |what: &str| keys::link_key_with(schema, what, role);
    let out = publisher(z, key(Topic::TorqueCommand)).map_err(fail(exit::FAILURE))?;
    let hb_pub = publisher(z, key(Topic::Heartbeat(role))).map_err(fail(exit::FAILURE))?;
    let fault_pub = publisher(z, lkey("fault")).map_err(fail(exit::FAILURE))?;
    let stats_pub = publisher(z, lkey("stats")).map_err(fail(exit::FAILURE))?;
    let file_pub = publisher(z, lkey("file")).map_err(fail(exit::FAILURE))?;
    let core = Arc::new(Mutex::new(Core {
        phase: Phase::Starting(Some(Box::new(attitude))),
        h: Health::default(),
        fault: None,
        stop: None,
        rig_gone: false,
        file,
        run,
        segment,
        run_id: info.run_id,
        rig_hash: info.roles_hash,
        restart_deadline: Duration::from_secs_f64(a.start_timeout_s),
        held_state: None,
        held_cmd: None,
        state: Box::default(),
        cmd: Box::new(GuidanceCommand::ZERO),
        ctl: RunControl::default(),
        warned: [[false; 8]; 3],
        rejects: LinkRejects::default(),
        latency: Latency::default(),
        out,
        clock,
    }));
    let sub = |t: Topic, f: fn(&mut Core, &[u8], Option<u64>)| -> Result<Subscriber<()>, Fail> {
        let c = core.clone();
        z.declare_subscriber(key(t))
            .callback(move |s| {
                let stamp = stamp_of(&s);
                let bytes = s.payload().to_bytes();
                f(&mut lock(&c), &bytes, stamp);
            })
            .wait()
            .map_err(|e| (exit::FAILURE, format!("zenoh subscriber {}: {e}", key(t))))
    };
    let subs = [
        sub(Topic::PlantState, |c, b, s| c.on_input(false, b, s))?,
        sub(Topic::GuidanceCommand, |c, b, s| c.on_input(true, b, s))?,
        sub(Topic::RunControl, |c, b, _| c.on_control(b))?,
    ];
    let c = core.clone();
    let peer = z
        .liveliness()
        .declare_subscriber(keys::link_key_with(schema, "alive/rig", role))
        .history(true)
        .callback(move |s| {
            if s.kind() == zenoh::sample::SampleKind::Delete {
                lock(&c).rig_gone = true;
            }
        })
        .wait()
        .map_err(|e| (exit::FAILURE, format!("zenoh liveliness subscriber: {e}")))?;
    let _token = z
        .liveliness()
        .declare_token(lkey("alive/target"))
        .wait()
        .map_err(|e| (exit::FAILURE, format!("zenoh liveliness token: {e}")))?;
    info!(
        "hil-link serve: {}: the role runs in this process (pid {})",
        role.slug(),
        std::process::id()
    );
    let code = supervise(a, &core, &hb_pub, &fault_pub, &stats_pub, work)?;
    drop(subs);
    drop(peer);
    crate::serve::send_results(role, work, &file_pub);
    let c = lock(&core);
    put_stats(&stats_pub, &c, true);
    Ok(code)
}

fn put_stats(stats_pub: &Publisher<'static>, c: &Core, last: bool) {
    TargetStats::put(stats_pub, &c.latency, &c.rejects, std::process::id(), last);
}

/// The main thread: heartbeats, stats, the Start timeout, deadlines, the fault report and
/// the end; returns the exit code.
fn supervise(
    a: &crate::serve::ServeArgs,
    core: &Mutex<Core>,
    hb_pub: &Publisher<'static>,
    fault_pub: &Publisher<'static>,
    stats_pub: &Publisher<'static>,
    work: &Path,
) -> Result<u8, Fail> {
    let role = a.role;
    let clock = MonotonicClock::new().map_err(fail(exit::FAILURE))?;
    let ws = node::wait::waitset().map_err(fail(exit::FAILURE))?;
    let _timer = ws
        .attach_interval(TIMER)
        .map_err(|e| (exit::FAILURE, format!("attaching the timer: {e:?}")))?;
    let t0 = Instant::now();
    let start_timeout = Duration::from_secs_f64(a.start_timeout_s);
    let mut last_stats = Instant::now();
    let mut fault_at: Option<Instant> = None;
    let mut done_at: Option<Instant> = None;
    loop {
        let r = ws
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(|e| (exit::FAILURE, format!("WaitSet: {e:?}")))?;
        let mut c = lock(core);
        if matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) && c.stop.is_none()
        {
            c.stop = Some(StopReason::Signal);
        }
        let now = clock.now_ns();
        let done = matches!(&c.phase, Phase::Running(f) if f.waiting() == Waiting::Done);
        if c.rig_gone && c.live() {
            if done {
                c.stop = Some(StopReason::Stop); // nobody will send Stop: the part is done
            } else {
                warn!("hil-link serve: the rig side is gone: aborting the role");
                c.stop = Some(StopReason::Abort);
            }
        }
        if c.live() {
            let late = match &mut c.phase {
                Phase::Starting(_) if t0.elapsed() >= start_timeout => {
                    Some(NodeError::StartTimeout {
                        timeout_s: a.start_timeout_s,
                        prefix: format!("the link on {}", a.endpoint.as_str()),
                    })
                }
                Phase::Starting(_) => None,
                Phase::Running(f) => f.check_deadline(now).err(),
            };
            if let Some(e) = late {
                c.set_fault(e);
            }
        }
        let tick = c.health().tick;
        let new_fault = match (&c.fault, fault_at) {
            (Some(e), None) => Some(fault_line(role, tick, e)),
            _ => None,
        };
        if let Some(line) = new_fault {
            node::log::stderr_line(format_args!("{line}"));
            let _ = std::fs::write(fault_file(work, role), format!("{line}\n"));
            // The line goes before the first Faulted heartbeat (the rig reads it then).
            let _ = fault_pub.put(format!("{line}\n")).wait();
            c.health().state = ProcessState::Faulted;
            fault_at = Some(Instant::now());
            beat(hb_pub, c.health(), role, &clock);
        }
        if c.health().beat_due(now) {
            beat(hb_pub, c.health(), role, &clock);
        }
        if last_stats.elapsed() >= crate::serve::STATS_EVERY {
            last_stats = Instant::now();
            put_stats(stats_pub, &c, false);
        }
        if let (Some(e), Some(at)) = (&c.fault, fault_at) {
            if c.stop.is_some() || c.rig_gone || at.elapsed() >= FAULT_LINGER {
                return Ok(e.exit_code());
            }
            continue;
        }
        if let Some(r) = c.stop {
            c.health().state = ProcessState::Stopping;
            beat(hb_pub, c.health(), role, &clock);
            let tick = c.health().tick;
            info!(
                "hil-link serve: {}: {} at tick {tick} (exit {})",
                role.slug(),
                match r {
                    StopReason::Stop => "the rig's Stop",
                    StopReason::Abort => "the rig's Abort",
                    StopReason::Signal => "stopped by a signal",
                },
                r.exit_code()
            );
            return Ok(r.exit_code());
        }
        if done {
            let at = *done_at.get_or_insert_with(Instant::now);
            if at.elapsed() >= STOP_WAIT_MAX {
                return Ok(exit::OK);
            }
        }
    }
}

fn beat(hb_pub: &Publisher<'static>, h: &mut Health, role: Role, clock: &MonotonicClock) {
    let hb: Heartbeat = h.heartbeat(role, std::process::id(), clock.now_ns());
    let _ = put_msg(hb_pub, Topic::Heartbeat(role), &hb, clock);
}
