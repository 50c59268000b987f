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
    Header, PlantState as WireState, ProcessState, Role,
};
use nalgebra::Matrix3;
use node::wait::{waitset, Awaited, Input, Waiter};
use node::{exit, tick_time_s, Health, NodeArgs, NodeError, Process, RoleFile, StopReason};
use plant::{Navigation, Plant, PlantConfig, PlantState};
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
    let mut plant =
        Plant::new(&sec.config, sec.initial).map_err(|e| NodeError::Model(e.to_string()))?;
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
    h.state = ProcessState::Running;
    proc.beat(&mut h)?;

    let ws = waitset()?;
    let waiter = Waiter::new(&ws, &[&tm_sub, proc.control()])?;
    let mut tm_in = Input::new(&tm_sub, 0, Role::Wheels);
    let mut cmd: Option<Box<GuidanceCommand>> = None;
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
    if done {
        plant.set_thrust(false);
    }
    let nav = plant.navigation();
    let x = nav.polar;
    if !x.iter().all(|v| v.is_finite()) {
        let e = NodeError::Model(format!("non-finite final state {x:?}"));
        return Ok(proc.fault(run_id, &mut h, &e));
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
        guidance_intervals: cmd.as_deref().map_or(0, |c| c.interval_j + 1),
        reached_tau1: done,
        max_torque_nm: max_torque,
        max_pointing_err_deg_after_1h: max_err_1h.to_degrees(),
        mass_final_kg: nav.mass_kg,
        final_polar: x,
    };
    let p = run.run_dir.join("result.json");
    std::fs::write(&p, serde_json::to_string_pretty(&result)?)
        .with_context(|| p.display().to_string())?;
    h.state = ProcessState::Stopping;
    proc.beat(&mut h)?;
    Ok(exit::OK)
}

fn stop(proc: &Process, h: &mut Health, r: StopReason) -> u8 {
    h.state = ProcessState::Stopping;
    let _ = proc.beat(h);
    r.exit_code()
}
