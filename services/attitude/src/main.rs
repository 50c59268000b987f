//! `attitude`: the PD-RM attitude-controller process of the lockstep rig, a thin adapter of
//! [`attitude::Controller::step`] (paper eqs. 35–37, 41–42) to iceoryx2.
//!
//! | direction | topic | use |
//! |---|---|---|
//! | in | `hil/plant/state` | navigation and attitude of tick k (deadline `input_deadline_s`) |
//! | in | `hil/guidance/command` | thrust angles; waited for at tick k when [`node::command_due`] |
//! | out | `hil/attitude/torque_cmd` | saturated body torque of tick k |
//! | out | `hil/attitude/heartbeat` | health, ~10 Hz |
//!
//! Per tick, exactly the in-process order: state(k); if the command in force has expired
//! (`t_k ≥ t_end_s`, or none yet) wait for the command guidance computes from state(k)
//! (`header.tick = k`); `(α, β) = cmd.angles_at(t_k)`; `controller.step`; publish. A command
//! that arrives for a tick already answered means guidance and attitude disagree on the
//! sampling times: a protocol fault (the run would no longer match the in-process loop).

use std::process::ExitCode;

use attitude::{AttitudeConfig, AttitudeInput, Controller};
use clap::Parser;
use ipc_types::{
    open_guidance_command, open_plant_state, open_torque_command, plant_flags, GuidanceCommand,
    Header, PlantState, ProcessState, Role, TorqueCommand,
};
use nalgebra::{Matrix3, Vector3};
use node::wait::{waitset, Awaited, Input, Waiter};
use node::{command_due, exit, Health, NodeArgs, NodeError, Process, RoleFile, StopReason};

#[derive(Parser, Debug)]
#[command(
    name = "attitude",
    about = "PD-RM attitude-controller process of the HIL rig (lockstep)"
)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    /// Test only (real-time runs): sleep this many µs before answering a state, to make a
    /// deliberately slow controller whose late torques the plant must count as misses.
    #[arg(long, hide = true, default_value_t = 0)]
    inject_delay_us: u64,
    /// Test only: inject the delay at the ticks that are multiples of this (1: every tick).
    #[arg(long, hide = true, default_value_t = 1)]
    inject_delay_every: u64,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("attitude: error: {e:#}");
            ExitCode::from(
                e.downcast_ref::<NodeError>()
                    .map_or(exit::FAILURE, NodeError::exit_code),
            )
        }
    }
}

/// The controller's input from a plant state: the same matrix, vector and angles the
/// in-process loop builds from `plant.navigation()` (row-major R, plain copies).
fn input_of(s: &PlantState) -> AttitudeInput {
    let d = &s.dcm_body_eci;
    AttitudeInput {
        dcm_body_eci: Matrix3::new(d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8]),
        omega_b_rad_s: Vector3::from(s.omega_b_rad_s),
        xi_rad: s.nav_polar[1],
        phi_rad: s.nav_polar[2],
    }
}

fn run(cli: &Cli) -> anyhow::Result<u8> {
    let file = RoleFile::load(&cli.node.config)?;
    let run = file.run()?;
    let cfg: AttitudeConfig = file.section("attitude")?;
    let mut controller = Controller::new(cfg).map_err(|e| NodeError::Model(e.to_string()))?;
    let segment = node::segment::start(&file)?;
    if let Some(st) = node::segment::part::<attitude::ControllerState>(&file, "attitude")? {
        controller.restore(&st);
    }

    let proc = Process::open(Role::Attitude, &cli.node)?;
    let state_sub = open_plant_state(proc.node())?.subscriber()?;
    let cmd_sub = open_guidance_command(proc.node())?.subscriber()?;
    let torque = open_torque_command(proc.node())?.publisher()?;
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
            state_sub: &state_sub,
            cmd_sub: &cmd_sub,
            torque: &torque,
        };
        return realtime_loop(
            io,
            cli,
            &mut h,
            &started,
            &run,
            &rt,
            &mut controller,
            &mut cmd,
        );
    }

    let ws = waitset()?;
    let waiter = Waiter::new(&ws, &[&state_sub, &cmd_sub, proc.control()])?;
    let mut state_in = Input::new(&state_sub, 0, Role::Plant);
    let mut cmd_in = Input::new(&cmd_sub, 1, Role::Guidance);
    let mut out = TorqueCommand::default();
    let mut seq = 0u64;
    let mut tick = started.control.tick_start;
    let mut deadline = None; // armed after the first tick
    loop {
        let s = match state_in.await_tick(&proc, &mut h, &waiter, 2, run_id, tick, deadline) {
            Ok(Awaited::Got(m)) => m,
            Ok(Awaited::Stopped(r)) => return Ok(stop(&proc, &mut h, r)),
            Ok(Awaited::UpstreamGone) => return Ok(proc.wait_for_stop(run_id, &mut h)),
            Err(e) => return Ok(proc.fault(run_id, &mut h, &e)),
        };
        let t = s.header.t_s;
        // A command for an earlier tick still buffered was published after that tick was
        // answered: guidance and attitude disagree on the sampling times.
        if let Some(c) = cmd_in.try_take(&mut h)? {
            if c.header.tick != tick || !command_due(cmd.as_deref(), t) {
                let e = NodeError::Protocol(format!(
                    "guidance command for tick {} (interval {}) at tick {tick}, where {}",
                    c.header.tick,
                    c.interval_j,
                    if command_due(cmd.as_deref(), t) {
                        "one was due for this tick"
                    } else {
                        "none was due"
                    }
                ));
                return Ok(proc.fault(run_id, &mut h, &e));
            }
            **cmd.get_or_insert_with(|| Box::new(GuidanceCommand::ZERO)) = c;
        } else if command_due(cmd.as_deref(), t) {
            let c = match cmd_in.await_tick(
                &proc,
                &mut h,
                &waiter,
                2,
                run_id,
                tick,
                Some(started.deadline),
            ) {
                Ok(Awaited::Got(m)) => m,
                Ok(Awaited::Stopped(r)) => return Ok(stop(&proc, &mut h, r)),
                Ok(Awaited::UpstreamGone) => return Ok(proc.wait_for_stop(run_id, &mut h)),
                Err(e) => return Ok(proc.fault(run_id, &mut h, &e)),
            };
            **cmd.get_or_insert_with(|| Box::new(GuidanceCommand::ZERO)) = c;
        }
        let Some(c) = cmd.as_deref() else {
            let e = NodeError::Protocol(format!("no guidance command in force at tick {tick}"));
            return Ok(proc.fault(run_id, &mut h, &e));
        };
        let (alpha_c, beta_c) = c.angles_at(t);
        let y = controller.step(&input_of(&s), alpha_c, beta_c);
        out.header = Header::new(tick, t, proc.now_ns(), seq);
        out.torque_b_nm = [y.torque_b_nm.x, y.torque_b_nm.y, y.torque_b_nm.z];
        out.interval_j = c.interval_j;
        torque.publish(&out)?;
        seq += 1;
        h.tick = tick;
        h.t_s = t;
        deadline = Some(started.deadline);
        tick += 1;
        let (_, last) = c.step_dt(t, run.control_period_s);
        if last || s.has_flag(plant_flags::FINAL_TICK) {
            return Ok(proc.wait_for_stop(run_id, &mut h));
        }
    }
}

fn stop(proc: &Process, h: &mut Health, r: StopReason) -> u8 {
    h.state = ProcessState::Stopping;
    let _ = proc.beat(h);
    r.exit_code()
}

/// The attitude process's ports, handed to [`realtime_loop`].
struct Io<'a> {
    proc: &'a Process,
    state_sub: &'a ipc_types::TopicSubscriber<PlantState>,
    cmd_sub: &'a ipc_types::TopicSubscriber<GuidanceCommand>,
    torque: &'a ipc_types::TopicPublisher<TorqueCommand>,
}

/// Takes every buffered command; the newest is the one in force.
fn take_cmds(
    cmd_in: &mut Input<'_, GuidanceCommand>,
    h: &mut Health,
    cmd: &mut Option<Box<GuidanceCommand>>,
    updates: &mut u64,
) -> Result<(), NodeError> {
    while let Some(c) = cmd_in.try_take(h)? {
        **cmd.get_or_insert_with(|| Box::new(GuidanceCommand::ZERO)) = c;
        *updates += 1;
    }
    Ok(())
}

/// What the realtime metrics mean for attitude (written into its timing report).
const ATTITUDE_MEANING: &str = "lateness: wake-up - state(k) publish stamp; compute: state taken -> torque published, without the wait for a due command; e2e: state(k) published -> torque(k) published; misses: due commands not there within command_wait_fraction of the period (the old one kept), ticks without any command";

/// The real-time loop (see `node::realtime`): the newest state (older ones skipped and
/// counted); a due command waited for until the state's stamp plus `command_wait_fraction`
/// of the period, else the command in force is kept and a miss counted; torque published.
#[allow(clippy::too_many_arguments)]
fn realtime_loop(
    io: Io<'_>,
    cli: &Cli,
    h: &mut Health,
    started: &node::Started,
    run: &node::RunSection,
    rt: &node::realtime::RealtimeSection,
    controller: &mut Controller,
    cmd: &mut Option<Box<GuidanceCommand>>,
) -> anyhow::Result<u8> {
    use node::realtime::{prepare_thread, wait_inputs_until, RtRecorder};
    use node::timing::{Clock, DeadlineMonitor, MonotonicClock, Tick};
    let Io {
        proc,
        state_sub,
        cmd_sub,
        torque,
    } = io;
    let run_id = started.control.run_id;
    let warnings = prepare_thread(Role::Attitude, rt.config.settings(Role::Attitude));
    let clock = MonotonicClock::new().map_err(NodeError::Sched)?;
    let dt = run.control_period_s;
    let period_ns = rt.period_ns(dt);
    let cmd_wait_ns = (rt.config.command_wait_fraction * period_ns as f64) as u64;
    let deadline_ns = rt.input_deadline_ns(period_ns);
    let hb_ns = node::lockstep::HEARTBEAT_PERIOD.as_nanos() as u64;
    let ctl_ws = waitset()?;
    let ctl = Waiter::new(&ctl_ws, &[proc.control()])?;
    let mut state_in = Input::new(state_sub, 0, Role::Plant);
    let mut cmd_in = Input::new(cmd_sub, 1, Role::Guidance);
    let mut state_mon = DeadlineMonitor::new(deadline_ns).map_err(NodeError::Sched)?;
    let start_ns = clock.now_ns();
    let mut rec = RtRecorder::new(
        Role::Attitude,
        &run.run_dir,
        period_ns,
        start_ns,
        rt.config.interval_log_s,
        &format!("attitude run {run_id:016x} time_scale {}", rt.time_scale),
    )?;
    let (mut skipped, mut cmd_misses, mut no_cmd, mut injected, mut cmd_updates) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut out = TorqueCommand::default();
    let mut seq = 0u64;
    let mut next_ctl_ns = start_ns;
    let every = cli.inject_delay_every.max(1);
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
        // The newest state; older buffered ones are skipped (counted).
        let mut newest: Option<PlantState> = None;
        while let Some(m) = state_in.try_take(h)? {
            state_mon.on_input(m.header.stamp_ns);
            if newest.is_some() {
                skipped += 1;
            }
            newest = Some(m);
        }
        let Some(s) = newest else {
            let o = wait_inputs_until(&[state_sub], now, now + hb_ns)?;
            if o.publisher_dropped(0) || o.publisher_dead(0) {
                break None; // the plant is gone: wait for the rig's Stop
            }
            continue;
        };
        let woke = clock.now_ns();
        let tick = s.header.tick;
        let t = s.header.t_s;
        rec.stats.record_tick(&Tick {
            seq: rec.stats.ticks(),
            slot: tick,
            deadline_ns: s.header.stamp_ns,
            woke_ns: woke,
            lateness_ns: woke.saturating_sub(s.header.stamp_ns),
            missed_slots: 0,
            overrun: false,
        });
        take_cmds(&mut cmd_in, h, cmd, &mut cmd_updates)?;
        let mut waited_ns = 0;
        if command_due(cmd.as_deref(), t) {
            let until = s.header.stamp_ns.saturating_add(cmd_wait_ns);
            loop {
                let n = clock.now_ns();
                if !command_due(cmd.as_deref(), t) || n >= until {
                    break;
                }
                let _ = wait_inputs_until(&[cmd_sub], n, until)?;
                waited_ns += clock.now_ns().saturating_sub(n);
                take_cmds(&mut cmd_in, h, cmd, &mut cmd_updates)?;
            }
            if command_due(cmd.as_deref(), t) {
                cmd_misses += 1;
                rec.stats.record_miss();
            }
        }
        let Some(c) = cmd.as_deref() else {
            no_cmd += 1;
            rec.stats.record_miss();
            continue;
        };
        if cli.inject_delay_us > 0 && tick.is_multiple_of(every) {
            let n = clock.now_ns();
            clock
                .sleep_until(n + cli.inject_delay_us * 1_000)
                .map_err(NodeError::Sched)?;
            injected += 1;
        }
        let (alpha_c, beta_c) = c.angles_at(t);
        let y = controller.step(&input_of(&s), alpha_c, beta_c);
        let stamp = clock.now_ns();
        out.header = Header::new(tick, t, stamp, seq);
        out.torque_b_nm = [y.torque_b_nm.x, y.torque_b_nm.y, y.torque_b_nm.z];
        out.interval_j = c.interval_j;
        torque.publish(&out)?;
        seq += 1;
        rec.stats
            .record_e2e_ns(stamp.saturating_sub(s.header.stamp_ns));
        rec.stats
            .record_compute_ns(stamp.saturating_sub(woke).saturating_sub(waited_ns));
        h.tick = tick;
        h.t_s = t;
        rec.maybe_flush(stamp)?;
        let (_, last) = c.step_dt(t, run.control_period_s);
        if last || s.has_flag(plant_flags::FINAL_TICK) {
            break None;
        }
    };
    let counters = [
        ("skipped_states", skipped),
        ("command_misses", cmd_misses),
        ("ticks_without_command", no_cmd),
        ("command_updates", cmd_updates),
        ("injected_delays", injected),
        ("lost_messages", h.lost_messages),
        ("rejected", h.rejects.total()),
    ];
    rec.finish(
        clock.now_ns(),
        ATTITUDE_MEANING,
        &[("hil/plant/state", &state_mon)],
        warnings,
        &counters,
    )?;
    Ok(match code {
        Some(c) => c,
        None => proc.wait_for_stop(run_id, h),
    })
}
