//! `plant`: the truth-model process of the lockstep rig, a thin adapter of [`plant::Plant`]
//! to iceoryx2; it owns simulation time and the tick counter, and records the run.
//!
//! | direction | topic / file | use |
//! |---|---|---|
//! | out | `hil/plant/state` | state of tick k (`header.t_s = k·Δt`, the grid time) |
//! | in | `hil/wheels/telemetry` | applied torque and wheel momentum of tick k (deadline `input_deadline_s`) |
//! | in | `hil/guidance/command` | the command in force: step length `dt_k = step_dt(t_k, Δt)` (partial last step at the cut-off), commanded angles for the record |
//! | out | `hil/plant/heartbeat` | health, ~10 Hz |
//! | out | `records.csv`, `result.json` | the run folder, in `rig::run::FolderSink`'s format |
//!
//! Per tick, exactly the in-process order (`rig::closed_loop::ClosedLoop::run`): stop before
//! a tick with `t_k ≥ stop_t`; publish state(k) from `navigation()`; wait for telemetry(k);
//! `(dt, last) = cmd.step_dt(t_k, Δt)`; record; `step(dt, torque, h_w)` if `dt > 0`; after
//! the last step thrust off, final errors from `navigation()`.
//!
//! The record's pointing error is the principal angle between the truth attitude and the
//! commanded attitude `R_c(α_c, β_c, ξ, φ)` (eqs. 35–37), evaluated here with the attitude
//! library's formula on the same inputs the controller had: the same value, bit for bit, as
//! the controller's `principal_angle_rad` in process. Each row is written with one `write`
//! (O_APPEND), so a record once written survives any later fault.

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use ipc_types::{
    open_guidance_command, open_plant_state, open_wheel_telemetry, plant_flags, GuidanceCommand,
    Header, PlantState as WireState, ProcessState, Role, WheelTelemetry,
};
use nalgebra::Matrix3;
use node::wait::{waitset, Awaited, Input, Waiter};
use node::{exit, tick_time_s, Health, NodeArgs, NodeError, Process, RoleFile, StopReason};
use plant::{Navigation, Plant, PlantCheckpoint, PlantConfig, PlantState};
use serde::{Deserialize, Serialize};

#[derive(Parser, Debug)]
#[command(
    name = "plant",
    about = "Truth-plant process of the HIL rig (lockstep)"
)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
}

/// The role file's `[plant]` section, written by `rig run`: the resolved configuration
/// (`rig::closed_loop::plant_config`) and initial state (`rig::closed_loop::initial_state`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantSection {
    config: PlantConfig,
    initial: PlantState,
}

/// `result.json`: the fields of `rig::closed_loop::RunResult`, in its order.
#[derive(Debug, Serialize)]
struct RunResult {
    dr_km: f64,
    dphi_deg: f64,
    dvr_m_s: f64,
    dvt_m_s: f64,
    dvn_m_s: f64,
    tf_days: f64,
    wall_s: f64,
    ticks: u64,
    guidance_intervals: u64,
    reached_tau1: bool,
    max_torque_nm: [f64; 3],
    max_pointing_err_deg_after_1h: f64,
    mass_final_kg: f64,
    final_polar: [f64; 6],
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("plant: error: {e:#}");
            ExitCode::from(
                e.downcast_ref::<NodeError>()
                    .map_or(exit::FAILURE, NodeError::exit_code),
            )
        }
    }
}

fn mat(d: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(
        d[0][0], d[0][1], d[0][2], d[1][0], d[1][1], d[1][2], d[2][0], d[2][1], d[2][2],
    )
}

/// The wire state of tick `tick` at grid time `t_s` from the plant's navigation output
/// (plain copies; R flattened row-major).
fn wire_state(
    nav: &Navigation,
    tick: u64,
    t_s: f64,
    stamp_ns: u64,
    seq: u64,
    flags: u32,
) -> WireState {
    let r = &nav.dcm_body_eci;
    WireState {
        header: Header::new(tick, t_s, stamp_ns, seq),
        nav_polar: nav.polar,
        r_eci_m: nav.r_eci_m,
        v_eci_m_s: nav.v_eci_m_s,
        mass_kg: nav.mass_kg,
        dcm_body_eci: [
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        ],
        omega_b_rad_s: nav.omega_b_rad_s,
        inertia_kg_m2: nav.inertia_kg_m2,
        flags,
        thrust_on: u8::from(nav.thrust_on),
        reserved: [0; 3],
    }
}

/// Appends one row of `records.csv` (the format of `rig::run::FolderSink::tick`) with one
/// `write`. `buf` is reused (no allocation once grown).
#[allow(clippy::too_many_arguments)]
fn record(
    out: &mut File,
    buf: &mut String,
    t: f64,
    nav: &Navigation,
    angles_c: (f64, f64),
    angles_a: (f64, f64),
    pointing_err_rad: f64,
    torque_b_nm: &[f64; 3],
    n0p_m_s2: f64,
) -> std::io::Result<()> {
    use std::fmt::Write as _;
    let x = &nav.polar;
    let w = &nav.omega_b_rad_s;
    buf.clear();
    let _ = writeln!(
        buf,
        "{},{},{},{:e},{:e},{},{:e},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
        t,
        x[0],
        x[1],
        x[2],
        x[3],
        x[4],
        x[5],
        nav.mass_kg,
        angles_c.0,
        angles_c.1,
        angles_a.0,
        angles_a.1,
        pointing_err_rad,
        torque_b_nm[0],
        torque_b_nm[1],
        torque_b_nm[2],
        w[0],
        w[1],
        w[2],
        n0p_m_s2
    );
    out.write_all(buf.as_bytes())
}

fn run(cli: &Cli) -> anyhow::Result<u8> {
    let file = RoleFile::load(&cli.node.config)?;
    let run = file.run()?;
    let sec: PlantSection = file.section("plant")?;
    let segment = node::segment::start(&file)?;
    let mut plant = match node::segment::part::<PlantCheckpoint>(&file, "plant")? {
        Some(c) => Plant::from_checkpoint(&sec.config, &c),
        None => Plant::new(&sec.config, sec.initial),
    }
    .map_err(|e| NodeError::Model(e.to_string()))?;
    let records_path = run.run_dir.join("records.csv");
    let mut records = OpenOptions::new()
        .append(true)
        .open(&records_path)
        .with_context(|| format!("{} (created by rig run)", records_path.display()))?;

    let proc = Process::open(Role::Plant, &cli.node)?;
    let state_pub = open_plant_state(proc.node())?.publisher()?;
    let tm_sub = open_wheel_telemetry(proc.node())?.subscriber()?;
    let cmd_sub = open_guidance_command(proc.node())?.subscriber()?;
    let mut h = Health::default();
    let timeout = std::time::Duration::from_secs_f64(cli.node.start_timeout_s);
    let started = match proc.await_start(&mut h, file.hash(), timeout)? {
        Ok(s) => s,
        Err(r) => return Ok(r.exit_code()),
    };
    let run_id = started.control.run_id;
    let tick_end = started.control.tick_end;
    let seg_tick = segment.as_ref().map_or(0, |s| s.tick);
    if started.control.tick_start != seg_tick {
        let e = NodeError::StartMismatch(format!(
            "run {run_id} starts at tick {}, the role file's segment at tick {seg_tick}",
            started.control.tick_start
        ));
        return Ok(proc.fault(run_id, &mut h, &e));
    }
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
            state_pub: &state_pub,
            tm_sub: &tm_sub,
            cmd_sub: &cmd_sub,
            records: &mut records,
            records_path: &records_path,
        };
        return realtime_loop(io, &mut h, &started, &run, &rt, &mut plant, &mut cmd);
    }

    let ws = waitset()?;
    let waiter = Waiter::new(&ws, &[&tm_sub, proc.control()])?;
    let mut tm_in = Input::new(&tm_sub, 0, Role::Wheels);
    let dt = run.control_period_s;
    let mut buf = String::with_capacity(512);
    let mut seq = 0u64;
    let mut tick = started.control.tick_start;
    let mut deadline = None; // armed after the first tick
    let mut rejected_before = 0u64;
    let mut max_torque = [0.0f64; 3];
    let mut max_err_1h: f64 = 0.0;
    let mut done = false;
    let wall = Instant::now();
    while !done {
        let t = tick_time_s(tick, dt);
        if t >= run.stop_t_s {
            break;
        }
        let nav = plant.navigation();
        let mut flags = 0;
        if tick.saturating_add(1) >= tick_end {
            flags |= plant_flags::FINAL_TICK;
        }
        if h.rejects.total() != rejected_before {
            flags |= plant_flags::INPUT_REJECTED;
            rejected_before = h.rejects.total();
        }
        state_pub.publish(&wire_state(&nav, tick, t, proc.now_ns(), seq, flags))?;
        seq += 1;
        let w = match tm_in.await_tick(&proc, &mut h, &waiter, 1, run_id, tick, deadline) {
            Ok(Awaited::Got(m)) => m,
            Ok(Awaited::Stopped(r)) => return Ok(stop(&proc, &mut h, r)),
            Ok(Awaited::UpstreamGone) => {
                let e = NodeError::Protocol(format!(
                    "the wheels closed their telemetry before tick {tick}"
                ));
                return Ok(proc.fault(run_id, &mut h, &e));
            }
            Err(e) => return Ok(proc.fault(run_id, &mut h, &e)),
        };
        // The command in force (published before attitude answered this tick).
        if let Some(e) = node::lockstep::refresh_command(
            &cmd_sub,
            &mut h.rejects,
            &mut cmd,
            tick,
            "integrating",
        )? {
            return Ok(proc.fault(run_id, &mut h, &e));
        }
        let Some(c) = cmd.as_deref() else {
            // refresh_command has reported a missing command already; never reached.
            return Ok(proc.fault(run_id, &mut h, &NodeError::Protocol("no command".into())));
        };
        let (alpha_c, beta_c) = c.angles_at(t);
        let (step, last) = c.step_dt(t, dt);
        done = last;
        for (m, tq) in max_torque.iter_mut().zip(w.torque_b_nm) {
            *m = m.max(tq.abs());
        }
        let recorded = tick.is_multiple_of(run.record_every_ticks);
        if t >= 3600.0 || recorded {
            let r = mat(&nav.dcm_body_eci);
            let (xi, phi) = (nav.polar[1], nav.polar[2]);
            let err = frames::principal_angle(
                &r,
                &attitude::commanded_attitude(alpha_c, beta_c, xi, phi),
            );
            if t >= 3600.0 {
                max_err_1h = max_err_1h.max(err);
            }
            if recorded {
                let a = attitude::actual_thrust_angles(&r, xi, phi);
                record(
                    &mut records,
                    &mut buf,
                    t,
                    &nav,
                    (alpha_c, beta_c),
                    a,
                    err,
                    &w.torque_b_nm,
                    plant.n0p_m_s2(t),
                )
                .with_context(|| records_path.display().to_string())?;
            }
        }
        if step > 0.0 {
            if let Err(e) = plant.step(step, w.torque_b_nm, w.wheel_momentum_nms) {
                let e = NodeError::Model(format!("plant at t = {t} s: {e}"));
                return Ok(proc.fault(run_id, &mut h, &e));
            }
        }
        h.tick = tick;
        h.t_s = t;
        deadline = Some(started.deadline);
        tick += 1;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let end = End {
        done,
        tick,
        wall_s,
        max_torque,
        max_err_1h,
    };
    if let Err(e) = write_result(&run, &mut plant, cmd.as_deref(), &end)? {
        return Ok(proc.fault(run_id, &mut h, &e));
    }
    h.state = ProcessState::Stopping;
    proc.beat(&mut h)?;
    Ok(exit::OK)
}

/// How the loop ended, for `result.json`.
struct End {
    done: bool,
    tick: u64,
    wall_s: f64,
    max_torque: [f64; 3],
    max_err_1h: f64,
}

/// Thrust off after the cut-off, final errors from `navigation()`, `result.json`. The inner
/// `Err` is a fault to report (a non-finite final state).
fn write_result(
    run: &node::RunSection,
    plant: &mut Plant,
    cmd: Option<&GuidanceCommand>,
    end: &End,
) -> anyhow::Result<Result<(), NodeError>> {
    let End {
        done,
        tick,
        wall_s,
        max_torque,
        max_err_1h,
    } = *end;
    if done {
        plant.set_thrust(false);
    }
    let nav = plant.navigation();
    let x = nav.polar;
    if !x.iter().all(|v| v.is_finite()) {
        return Ok(Err(NodeError::Model(format!(
            "non-finite final state {x:?}"
        ))));
    }
    let result = RunResult {
        dr_km: (x[0] - run.r_geo_m) / 1e3,
        dphi_deg: x[2].to_degrees(),
        dvr_m_s: x[3],
        dvt_m_s: x[4] - (run.mu_m3_s2 / run.r_geo_m).sqrt(),
        dvn_m_s: x[5],
        tf_days: nav.t_s / frames::consts::DAY_S,
        wall_s,
        ticks: tick,
        guidance_intervals: cmd.map_or(0, |c| c.interval_j + 1),
        reached_tau1: done,
        max_torque_nm: max_torque,
        max_pointing_err_deg_after_1h: max_err_1h.to_degrees(),
        mass_final_kg: nav.mass_kg,
        final_polar: x,
    };
    let p = run.run_dir.join("result.json");
    std::fs::write(&p, serde_json::to_string_pretty(&result)?)
        .with_context(|| p.display().to_string())?;
    Ok(Ok(()))
}

fn stop(proc: &Process, h: &mut Health, r: StopReason) -> u8 {
    h.state = ProcessState::Stopping;
    let _ = proc.beat(h);
    r.exit_code()
}

/// The plant's ports and files, handed to [`realtime_loop`].
struct Io<'a> {
    proc: &'a Process,
    state_pub: &'a ipc_types::TopicPublisher<WireState>,
    tm_sub: &'a ipc_types::TopicSubscriber<WheelTelemetry>,
    cmd_sub: &'a ipc_types::TopicSubscriber<GuidanceCommand>,
    records: &'a mut File,
    records_path: &'a std::path::Path,
}

/// What the realtime metrics mean for the plant (written into its timing report).
const PLANT_MEANING: &str = "lateness: wake-up - slot deadline (clock_nanosleep TIMER_ABSTIME); compute: tick work without the wait for telemetry; e2e: state(k) published -> telemetry(k) applied; misses: ticks integrated with the held (ZOH) telemetry";

/// The real-time loop (see `node::realtime`): tick k on the absolute-deadline grid at
/// `Δt / time_scale`; publish state(k); wait for telemetry(k) until the slot's deadline plus
/// the e2e budget, else hold the last telemetry (ZOH) and count a miss; integrate exactly as
/// in lockstep. Never waits longer than its budget. Allocation-free per tick except the
/// interval log once per `interval_log_s`.
#[allow(clippy::too_many_arguments)]
fn realtime_loop(
    io: Io<'_>,
    h: &mut Health,
    started: &node::Started,
    run: &node::RunSection,
    rt: &node::realtime::RealtimeSection,
    plant: &mut Plant,
    cmd: &mut Option<Box<GuidanceCommand>>,
) -> anyhow::Result<u8> {
    use node::realtime::{prepare_thread, wait_inputs_until, RtRecorder};
    use node::timing::{Clock, DeadlineMonitor, MonotonicClock, OverrunPolicy, Pacer};
    let Io {
        proc,
        state_pub,
        tm_sub,
        cmd_sub,
        records,
        records_path,
    } = io;
    let run_id = started.control.run_id;
    let tick_end = started.control.tick_end;
    let warnings = prepare_thread(Role::Plant, rt.config.settings(Role::Plant));
    let clock = MonotonicClock::new().map_err(NodeError::Sched)?;
    let dt = run.control_period_s;
    let period_ns = rt.period_ns(dt);
    let budget_ns = (rt.config.e2e_budget_fraction * period_ns as f64) as u64;
    let deadline_ns = rt.input_deadline_ns(period_ns);
    let ctl_ws = waitset()?;
    let ctl = Waiter::new(&ctl_ws, &[proc.control()])?;
    let mut tm_in = Input::new(tm_sub, 0, Role::Wheels);
    let mut monitor = DeadlineMonitor::new(deadline_ns).map_err(NodeError::Sched)?;
    let start_ns = clock.now_ns();
    let mut rec = RtRecorder::new(
        Role::Plant,
        &run.run_dir,
        period_ns,
        start_ns,
        rt.config.interval_log_s,
        &format!("plant run {run_id:016x} time_scale {}", rt.time_scale),
    )?;
    // First slot a little after the Start (and after the recorder's set-up), so every
    // process is in its loop.
    let lead_ns = period_ns.max(20_000_000);
    let mut pacer = Pacer::new(period_ns, clock.now_ns() + lead_ns, OverrunPolicy::KeepGrid)
        .map_err(NodeError::Sched)?;
    let mut held = WheelTelemetry::default();
    let mut have_held = false;
    let (mut zoh, mut late_tm, mut future_tm, mut no_cmd) = (0u64, 0u64, 0u64, 0u64);
    // Ticks the plant itself woke for after its budget had run out, and the ZOH misses
    // among them (the chain had no time at all: the miss is the plant's wake-up, which a
    // cyclictest baseline also shows, not a late controller).
    let (mut late_wakes, mut zoh_late_wake) = (0u64, 0u64);
    let mut buf = String::with_capacity(512);
    let mut seq = 0u64;
    let mut tick = started.control.tick_start;
    let mut rejected_before = 0u64;
    let mut max_torque = [0.0f64; 3];
    let mut max_err_1h: f64 = 0.0;
    let mut done = false;
    let mut next_ctl_ns = start_ns;
    let wall = Instant::now();
    let mut code = None;
    while !done {
        let t = tick_time_s(tick, dt);
        if t >= run.stop_t_s {
            break;
        }
        let tk = pacer.wait(&clock).map_err(NodeError::Sched)?;
        rec.stats.record_tick(&tk);
        let woke_late = tk.lateness_ns >= budget_ns;
        late_wakes += u64::from(woke_late);
        let nav = plant.navigation();
        let mut flags = 0;
        if tick.saturating_add(1) >= tick_end {
            flags |= plant_flags::FINAL_TICK;
        }
        if h.rejects.total() != rejected_before {
            flags |= plant_flags::INPUT_REJECTED;
            rejected_before = h.rejects.total();
        }
        let stamp = clock.now_ns();
        state_pub.publish(&wire_state(&nav, tick, t, stamp, seq, flags))?;
        seq += 1;
        // Telemetry(k) until the budget runs out; older answers are late, dropped.
        let budget_end = tk.deadline_ns.saturating_add(budget_ns);
        let mut got = false;
        let mut waited_ns = 0u64;
        let applied_ns = loop {
            while let Some(m) = tm_in.try_take(h)? {
                monitor.on_input(m.header.stamp_ns);
                match m.header.tick.cmp(&tick) {
                    core::cmp::Ordering::Equal => {
                        held = m;
                        have_held = true;
                        got = true;
                    }
                    core::cmp::Ordering::Less => late_tm += 1,
                    core::cmp::Ordering::Greater => future_tm += 1,
                }
            }
            let now = clock.now_ns();
            if got || now >= budget_end {
                break now;
            }
            let _ = wait_inputs_until(&[tm_sub], now, budget_end)?;
            waited_ns += clock.now_ns().saturating_sub(now);
        };
        if got {
            rec.stats.record_e2e_ns(applied_ns.saturating_sub(stamp));
        } else {
            zoh += 1;
            zoh_late_wake += u64::from(woke_late);
            rec.stats.record_miss();
        }
        if let Some(e) =
            node::lockstep::refresh_command(cmd_sub, &mut h.rejects, cmd, tick, "integrating")?
        {
            if cmd.is_some() {
                code = Some(proc.fault(run_id, h, &e));
                break;
            }
            no_cmd += 1; // no command yet: full steps, zero angles in the record
        }
        let (alpha_c, beta_c) = cmd.as_deref().map_or((0.0, 0.0), |c| c.angles_at(t));
        let (step, last) = cmd.as_deref().map_or((dt, false), |c| c.step_dt(t, dt));
        done = last;
        let w = &held;
        if have_held {
            for (m, tq) in max_torque.iter_mut().zip(w.torque_b_nm) {
                *m = m.max(tq.abs());
            }
        }
        let recorded = tick.is_multiple_of(run.record_every_ticks);
        if t >= 3600.0 || recorded {
            let r = mat(&nav.dcm_body_eci);
            let (xi, phi) = (nav.polar[1], nav.polar[2]);
            let err = frames::principal_angle(
                &r,
                &attitude::commanded_attitude(alpha_c, beta_c, xi, phi),
            );
            if t >= 3600.0 {
                max_err_1h = max_err_1h.max(err);
            }
            if recorded {
                let a = attitude::actual_thrust_angles(&r, xi, phi);
                record(
                    records,
                    &mut buf,
                    t,
                    &nav,
                    (alpha_c, beta_c),
                    a,
                    err,
                    &w.torque_b_nm,
                    plant.n0p_m_s2(t),
                )
                .with_context(|| records_path.display().to_string())?;
            }
        }
        if step > 0.0 {
            if let Err(e) = plant.step(step, w.torque_b_nm, w.wheel_momentum_nms) {
                let e = NodeError::Model(format!("plant at t = {t} s: {e}"));
                code = Some(proc.fault(run_id, h, &e));
                break;
            }
        }
        h.tick = tick;
        h.t_s = t;
        tick += 1;
        let now = clock.now_ns();
        rec.stats
            .record_compute_ns(now.saturating_sub(tk.woke_ns).saturating_sub(waited_ns));
        proc.beat_if_due_at(h, now)?;
        if now >= next_ctl_ns {
            next_ctl_ns = now + node::lockstep::HEARTBEAT_PERIOD.as_nanos() as u64;
            let o = ctl.wait(std::time::Duration::ZERO)?;
            if o.signal {
                code = Some(stop(proc, h, StopReason::Signal));
                break;
            }
            if let Some(r) = proc.poll_control(run_id, h)? {
                code = Some(stop(proc, h, r));
                break;
            }
        }
        rec.maybe_flush(now)?;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let counters = [
        ("zoh_ticks", zoh),
        ("wakeups_after_budget", late_wakes),
        ("zoh_after_late_wakeup", zoh_late_wake),
        ("late_telemetry", late_tm),
        ("future_telemetry", future_tm),
        ("ticks_without_command", no_cmd),
        ("lost_messages", h.lost_messages),
        ("rejected", h.rejects.total()),
    ];
    rec.finish(
        clock.now_ns(),
        PLANT_MEANING,
        &[("hil/wheels/telemetry", &monitor)],
        warnings,
        &counters,
    )?;
    if let Some(c) = code {
        return Ok(c);
    }
    let end = End {
        done,
        tick,
        wall_s,
        max_torque,
        max_err_1h,
    };
    if let Err(e) = write_result(run, plant, cmd.as_deref(), &end)? {
        return Ok(proc.fault(run_id, h, &e));
    }
    h.state = ProcessState::Stopping;
    proc.beat(h)?;
    Ok(exit::OK)
}
