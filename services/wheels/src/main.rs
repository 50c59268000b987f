//! `wheels`: the reaction-wheel process of the lockstep rig, a thin adapter of
//! [`wheels::WheelModel::step`] to iceoryx2 (started by `rig run`, or by hand for
//! `rig run --external wheels` with the command line the rig prints).
//!
//! | direction | topic | use |
//! |---|---|---|
//! | in | `hil/attitude/torque_cmd` | torque request of tick k (deadline `input_deadline_s`) |
//! | in | `hil/guidance/command` | the command in force: the step length `dt_k = step_dt(t_k, Δt)` (partial last step at the cut-off) |
//! | out | `hil/wheels/telemetry` | applied torque, wheel speeds and momenta of tick k |
//! | out | `hil/wheels/heartbeat` | health, ~10 Hz |
//!
//! Per tick: wait for `torque(k)`, take the newest command (published before `torque(k)`
//! could exist: attitude waits for it), `step(max(dt_k, 1e-9), torque)` exactly as the
//! in-process loop, publish `telemetry(k)`. The run ends for the wheels after the tick whose
//! step is the last (`step_dt` says so) or a state flagged `FINAL_TICK`; they then wait for
//! the rig's Stop.
//!
//! Backend (`[wheels] backend` of the scenario): `emulator` steps the model named by `model`
//! in this process (the default, bit-identical to the in-process run); `serial` drives real
//! wheels through [`wheels::driver::SerialWheels`] on `--device PATH` at `--baud N` (start it
//! by hand with `rig run --external wheels` and add the two flags to the printed command).
//!
//! Hidden test flag `--inject-nan-at-tick K`: at tick K, publish first a copy of the
//! telemetry whose `torque_b_nm[0]` is NaN (unvalidated), then the real one. The plant must
//! reject and count the first and integrate only the second (end-to-end NaN test).

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use ipc_types::{
    open_guidance_command, open_torque_command, open_wheel_telemetry, wheel_fault, GuidanceCommand,
    Header, ProcessState, Role, WheelTelemetry,
};
use node::wait::{waitset, Awaited, Input, Waiter};
use node::{exit, Health, NodeArgs, NodeError, Process, RoleFile, StopReason};
use wheels::driver::SerialWheels;
use wheels::{
    WheelBackend, WheelModel, Wheels, WheelsConfig, FAULT_CRC, FAULT_DRIVER_OFFLINE,
    FAULT_NO_REPLY, FAULT_OVERSPEED, FAULT_STUCK,
};

#[derive(Parser, Debug)]
#[command(
    name = "wheels",
    about = "Reaction-wheel process of the HIL rig (lockstep)"
)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    /// Serial device of the wheels (`backend = "serial"` only), e.g. `/dev/ttyUSB0`.
    #[arg(long)]
    device: Option<std::path::PathBuf>,
    /// Line speed of `--device`, in baud.
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    /// Test only: at this tick, publish a telemetry copy with a NaN torque before the real one.
    #[arg(long, hide = true)]
    inject_nan_at_tick: Option<u64>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("wheels: error: {e:#}");
            ExitCode::from(
                e.downcast_ref::<NodeError>()
                    .map_or(exit::FAILURE, NodeError::exit_code),
            )
        }
    }
}

/// Maps the model's (or driver's) per-wheel fault bits onto the wire's per-assembly bits.
fn wire_fault(bits: u32) -> u32 {
    let any = |per_wheel: &[u32; 3]| per_wheel.iter().any(|b| bits & b != 0);
    let mut out = 0;
    if any(&FAULT_OVERSPEED) {
        out |= wheel_fault::OVER_SPEED;
    }
    if any(&FAULT_NO_REPLY) {
        out |= wheel_fault::NO_REPLY;
    }
    if any(&FAULT_CRC) {
        out |= wheel_fault::CRC;
    }
    if any(&FAULT_STUCK) {
        out |= wheel_fault::STUCK;
    }
    if bits & FAULT_DRIVER_OFFLINE != 0 {
        out |= wheel_fault::DRIVER_OFFLINE;
    }
    out
}

/// File of the serial backend's counters and latencies in the run folder (read by `rig run`,
/// `rig::serial_rig`).
const SERIAL_STATS_FILE: &str = "wheels-serial.json";

/// The wheels of the run. When it is dropped — on every way out of [`run`] — the serial
/// backend's counters and latencies ([`wheels::driver::SerialStats`]) are written to
/// `RUN_DIR/wheels-serial.json`, so a faulted or stopped run reports them too.
struct WithStats {
    inner: Box<dyn WheelModel>,
    path: std::path::PathBuf,
    /// Steps taken (the wheels' tick count since the start of the run or segment).
    steps: u64,
    /// Fault bits of the previous step.
    prev_bits: u32,
    /// Fault transitions, per wheel and kind, in order (capacity reserved at start).
    events: Vec<FaultEvent>,
}

/// Most fault transitions kept for the report (later ones are counted only).
const MAX_FAULT_EVENTS: usize = 256;

/// A per-wheel fault bit that came or went (reported in `wheels-serial.json` and on stderr).
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct FaultEvent {
    /// Step (tick of this run) at which the bit changed.
    step: u64,
    /// Wheel: `x`, `y`, `z`, or `all` for the driver's offline bit.
    wheel: &'static str,
    /// `over_speed`, `no_reply`, `crc`, `stuck` or `driver_offline`.
    fault: &'static str,
    /// True when the fault appeared, false when it cleared.
    on: bool,
}

impl WithStats {
    fn new(inner: Box<dyn WheelModel>, path: std::path::PathBuf) -> Self {
        Self {
            inner,
            path,
            steps: 0,
            prev_bits: 0,
            events: Vec::with_capacity(MAX_FAULT_EVENTS),
        }
    }

    /// Records (and names on stderr) every per-wheel fault bit that changed. Runs only on a
    /// change of the fault word; allocation-free (the event list has its capacity).
    fn note_faults(&mut self, bits: u32) {
        const AXES: [&str; 3] = ["x", "y", "z"];
        let kinds: [(&str, [u32; 3]); 4] = [
            ("over_speed", FAULT_OVERSPEED),
            ("no_reply", FAULT_NO_REPLY),
            ("crc", FAULT_CRC),
            ("stuck", FAULT_STUCK),
        ];
        let changed = bits ^ self.prev_bits;
        let mut push = |wheel: &'static str, fault: &'static str, on: bool, step: u64| {
            eprintln!(
                "wheels: wheel {wheel}: {fault} {} at tick {step}",
                if on { "flagged" } else { "cleared" }
            );
            if self.events.len() < MAX_FAULT_EVENTS {
                self.events.push(FaultEvent {
                    step,
                    wheel,
                    fault,
                    on,
                });
            }
        };
        for (name, per_wheel) in kinds {
            for (i, b) in per_wheel.iter().enumerate() {
                if changed & b != 0 {
                    push(AXES[i], name, bits & b != 0, self.steps);
                }
            }
        }
        if changed & FAULT_DRIVER_OFFLINE != 0 {
            push(
                "all",
                "driver_offline",
                bits & FAULT_DRIVER_OFFLINE != 0,
                self.steps,
            );
        }
        self.prev_bits = bits;
    }
}

impl WheelModel for WithStats {
    fn step(&mut self, dt_s: f64, torque_request_b_nm: [f64; 3]) -> wheels::WheelOutput {
        let out = self.inner.step(dt_s, torque_request_b_nm);
        if out.fault_bits != self.prev_bits {
            self.note_faults(out.fault_bits);
        }
        self.steps += 1;
        out
    }
    fn clear_faults(&mut self) {
        self.inner.clear_faults();
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn wheel_momentum_nms(&self) -> [f64; 3] {
        self.inner.wheel_momentum_nms()
    }
    fn serial_stats(&self) -> Option<wheels::driver::SerialStats> {
        self.inner.serial_stats()
    }
}

impl Drop for WithStats {
    fn drop(&mut self) {
        let Some(stats) = self.inner.serial_stats() else {
            return;
        };
        let mut v = match serde_json::to_value(&stats) {
            Ok(v) => v,
            Err(e) => return eprintln!("wheels: serial statistics: {e}"),
        };
        if let Some(o) = v.as_object_mut() {
            o.insert(
                "fault_events".into(),
                serde_json::to_value(&self.events).unwrap_or_default(),
            );
        }
        let text = match serde_json::to_string_pretty(&v) {
            Ok(t) => t,
            Err(e) => return eprintln!("wheels: serial statistics: {e}"),
        };
        if let Err(e) = std::fs::write(&self.path, text) {
            eprintln!("wheels: {}: {e}", self.path.display());
        }
    }
}

/// The wheels of the configuration: the model (emulator) or the serial driver.
fn wheels_of(cfg: &WheelsConfig, cli: &Cli) -> Result<Box<dyn WheelModel>, NodeError> {
    cfg.validate()
        .map_err(|e| NodeError::Model(e.to_string()))?;
    match cfg.backend {
        WheelBackend::Emulator => Ok(Box::new(
            Wheels::new(cfg).map_err(|e| NodeError::Model(e.to_string()))?,
        )),
        WheelBackend::Serial => {
            let Some(dev) = &cli.device else {
                return Err(NodeError::Config {
                    path: cli.node.config.clone(),
                    message: "[wheels] backend = \"serial\" needs --device PATH (and --baud N): start this process with `rig run --external wheels` and add them".into(),
                });
            };
            Ok(Box::new(
                SerialWheels::open(dev, cli.baud, cfg.serial)
                    .map_err(|e| NodeError::Model(format!("{}: {e}", dev.display())))?,
            ))
        }
    }
}

fn run(cli: &Cli) -> anyhow::Result<u8> {
    let file = RoleFile::load(&cli.node.config)?;
    let run = file.run()?;
    let cfg: WheelsConfig = file.section("wheels")?;
    let segment = node::segment::start(&file)?;
    let model = match node::segment::part::<wheels::WheelsSnapshot>(&file, "wheels")? {
        Some(snap) if cfg.backend == WheelBackend::Emulator => {
            cfg.validate()
                .map_err(|e| NodeError::Model(e.to_string()))?;
            Box::new(Wheels::restore(&cfg, &snap).map_err(|e| NodeError::Model(e.to_string()))?)
                as Box<dyn WheelModel>
        }
        Some(_) => {
            return Err(NodeError::Config {
                path: cli.node.config.clone(),
                message: "[segment.wheels]: a segment restores the emulated wheels only (backend = \"emulator\")".into(),
            }
            .into())
        }
        None => wheels_of(&cfg, cli)?,
    };
    let mut model: Box<dyn WheelModel> =
        Box::new(WithStats::new(model, run.run_dir.join(SERIAL_STATS_FILE)));

    let proc = Process::open(Role::Wheels, &cli.node)?;
    let torque_sub = open_torque_command(proc.node())?.subscriber()?;
    let cmd_sub = open_guidance_command(proc.node())?.subscriber()?;
    let telemetry = open_wheel_telemetry(proc.node())?.publisher()?;
    let mut h = Health::default();
    let timeout = std::time::Duration::from_secs_f64(cli.node.start_timeout_s);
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
    let mut cmd: Option<Box<GuidanceCommand>> = segment.and_then(|s| s.cmd);
    if let Some(rt) = realtime {
        let io = Io {
            proc: &proc,
            torque_sub: &torque_sub,
            cmd_sub: &cmd_sub,
            telemetry: &telemetry,
        };
        return realtime_loop(io, &mut h, &started, &run, &rt, model.as_mut(), &mut cmd);
    }

    let ws = waitset()?;
    let waiter = Waiter::new(&ws, &[&torque_sub, proc.control()])?;
    let mut torque_in = Input::new(&torque_sub, 0, Role::Attitude);
    let mut tm = WheelTelemetry::default();
    let mut seq = 0u64;
    let mut tick = started.control.tick_start;
    let mut deadline = None; // armed after the first tick
    loop {
        let tc = match torque_in.await_tick(&proc, &mut h, &waiter, 1, run_id, tick, deadline) {
            Ok(Awaited::Got(m)) => m,
            Ok(Awaited::Stopped(r)) => return Ok(stop(&proc, &mut h, r)),
            Ok(Awaited::UpstreamGone) => return Ok(proc.wait_for_stop(run_id, &mut h)),
            Err(e) => return Ok(proc.fault(run_id, &mut h, &e)),
        };
        // The command in force: the newest one (guidance published it before attitude could
        // answer this tick; nothing newer can exist yet).
        if let Some(e) =
            node::lockstep::refresh_command(&cmd_sub, &mut h.rejects, &mut cmd, tick, "answering")?
        {
            return Ok(proc.fault(run_id, &mut h, &e));
        }
        let Some(c) = cmd.as_deref() else {
            // refresh_command has reported a missing command already; never reached.
            return Ok(proc.fault(run_id, &mut h, &NodeError::Protocol("no command".into())));
        };
        let t = tc.header.t_s;
        let (dt, last) = c.step_dt(t, run.control_period_s);
        let w = model.step(dt.max(1e-9), tc.torque_b_nm);
        tm.header = Header::new(tick, t, proc.now_ns(), seq);
        tm.torque_b_nm = w.torque_b_nm;
        tm.wheel_speed_rad_s = w.wheel_speed_rad_s;
        tm.wheel_momentum_nms = w.wheel_momentum_nms;
        tm.friction_nm = w.friction_nm;
        tm.cmd_tick = tick;
        tm.fault = wire_fault(w.fault_bits);
        tm.saturated = w.saturated_mask & ipc_types::SATURATED_AXES_MASK;
        if cli.inject_nan_at_tick == Some(tick) {
            let mut bad = tm;
            bad.torque_b_nm[0] = f64::NAN;
            telemetry
                .publish_unchecked(&bad)
                .context("injecting a NaN")?;
            seq += 1;
            tm.header.seq = seq;
            eprintln!("wheels: injected a NaN telemetry at tick {tick} (test flag)");
        }
        telemetry.publish(&tm)?;
        seq += 1;
        h.tick = tick;
        h.t_s = t;
        deadline = Some(started.deadline);
        tick += 1;
        if last || tc.header.tick >= started.control.tick_end.saturating_sub(1) {
            return Ok(proc.wait_for_stop(run_id, &mut h));
        }
    }
}

fn stop(proc: &Process, h: &mut Health, r: StopReason) -> u8 {
    h.state = ProcessState::Stopping;
    let _ = proc.beat(h);
    r.exit_code()
}

/// The wheel process's ports, handed to [`realtime_loop`].
struct Io<'a> {
    proc: &'a Process,
    torque_sub: &'a ipc_types::TopicSubscriber<ipc_types::TorqueCommand>,
    cmd_sub: &'a ipc_types::TopicSubscriber<GuidanceCommand>,
    telemetry: &'a ipc_types::TopicPublisher<WheelTelemetry>,
}

/// What the realtime metrics mean for the wheels (written into their timing report).
const WHEELS_MEANING: &str = "lateness: wake-up - torque(k) publish stamp; compute: torque taken -> telemetry published; e2e: torque(k) published -> telemetry(k) published; misses: torques skipped because a newer one was already there";

/// The real-time loop (see `node::realtime`): the newest torque (older ones skipped and
/// counted), the command in force, one model step, telemetry published.
fn realtime_loop(
    io: Io<'_>,
    h: &mut Health,
    started: &node::Started,
    run: &node::RunSection,
    rt: &node::realtime::RealtimeSection,
    model: &mut dyn WheelModel,
    cmd: &mut Option<Box<GuidanceCommand>>,
) -> anyhow::Result<u8> {
    use node::realtime::{prepare_thread, wait_inputs_until, RtRecorder};
    use node::timing::{Clock, DeadlineMonitor, MonotonicClock, Tick};
    let Io {
        proc,
        torque_sub,
        cmd_sub,
        telemetry,
    } = io;
    let run_id = started.control.run_id;
    let warnings = prepare_thread(Role::Wheels, rt.config.settings(Role::Wheels));
    let clock = MonotonicClock::new().map_err(NodeError::Sched)?;
    let dt_sim = run.control_period_s;
    let period_ns = rt.period_ns(dt_sim);
    let deadline_ns = rt.input_deadline_ns(period_ns);
    let hb_ns = node::lockstep::HEARTBEAT_PERIOD.as_nanos() as u64;
    let ctl_ws = waitset()?;
    let ctl = Waiter::new(&ctl_ws, &[proc.control()])?;
    let mut torque_in = Input::new(torque_sub, 0, Role::Attitude);
    let mut mon = DeadlineMonitor::new(deadline_ns).map_err(NodeError::Sched)?;
    let start_ns = clock.now_ns();
    let mut rec = RtRecorder::new(
        Role::Wheels,
        &run.run_dir,
        period_ns,
        start_ns,
        rt.config.interval_log_s,
        &format!("wheels run {run_id:016x} time_scale {}", rt.time_scale),
    )?;
    let (mut skipped, mut no_cmd) = (0u64, 0u64);
    let mut tm = WheelTelemetry::default();
    let mut seq = 0u64;
    let mut next_ctl_ns = start_ns;
    let tick_end = started.control.tick_end;
    let code = loop {
        let now = clock.now_ns();
        proc.beat_if_due_at(h, now)?;
        if now >= next_ctl_ns {
            next_ctl_ns = now + hb_ns;
            let o = ctl.wait(std::time::Duration::ZERO)?;
            if o.signal {
                break Some(stop(proc, h, StopReason::Signal));
            }
            if let Some(r) = proc.poll_control(run_id, h)? {
                break Some(stop(proc, h, r));
            }
        }
        let mut newest = None;
        while let Some(m) = torque_in.try_take(h)? {
            mon.on_input(m.header.stamp_ns);
            if newest.is_some() {
                skipped += 1;
                rec.stats.record_miss();
            }
            newest = Some(m);
        }
        let Some(tc) = newest else {
            let o = wait_inputs_until(&[torque_sub], now, now + hb_ns)?;
            if o.publisher_dropped(0) || o.publisher_dead(0) {
                break None;
            }
            continue;
        };
        let woke = clock.now_ns();
        let tick = tc.header.tick;
        rec.stats.record_tick(&Tick {
            seq: rec.stats.ticks(),
            slot: tick,
            deadline_ns: tc.header.stamp_ns,
            woke_ns: woke,
            lateness_ns: woke.saturating_sub(tc.header.stamp_ns),
            missed_slots: 0,
            overrun: false,
        });
        if let Some(e) =
            node::lockstep::refresh_command(cmd_sub, &mut h.rejects, cmd, tick, "answering")?
        {
            if cmd.is_some() {
                break Some(proc.fault(run_id, h, &e));
            }
            no_cmd += 1;
        }
        let t = tc.header.t_s;
        let (dt, last) = cmd
            .as_deref()
            .map_or((dt_sim, false), |c| c.step_dt(t, dt_sim));
        let w = model.step(dt.max(1e-9), tc.torque_b_nm);
        let stamp = clock.now_ns();
        tm.header = Header::new(tick, t, stamp, seq);
        tm.torque_b_nm = w.torque_b_nm;
        tm.wheel_speed_rad_s = w.wheel_speed_rad_s;
        tm.wheel_momentum_nms = w.wheel_momentum_nms;
        tm.friction_nm = w.friction_nm;
        tm.cmd_tick = tick;
        tm.fault = wire_fault(w.fault_bits);
        tm.saturated = w.saturated_mask & ipc_types::SATURATED_AXES_MASK;
        telemetry.publish(&tm)?;
        seq += 1;
        rec.stats
            .record_e2e_ns(stamp.saturating_sub(tc.header.stamp_ns));
        rec.stats.record_compute_ns(stamp.saturating_sub(woke));
        h.tick = tick;
        h.t_s = t;
        rec.maybe_flush(stamp)?;
        if last || tick >= tick_end.saturating_sub(1) {
            break None;
        }
    };
    let counters = [
        ("skipped_torques", skipped),
        ("ticks_without_command", no_cmd),
        ("lost_messages", h.lost_messages),
        ("rejected", h.rejects.total()),
    ];
    rec.finish(
        clock.now_ns(),
        WHEELS_MEANING,
        &[("hil/attitude/torque_cmd", &mon)],
        warnings,
        &counters,
    )?;
    Ok(match code {
        Some(c) => c,
        None => proc.wait_for_stop(run_id, h),
    })
}
