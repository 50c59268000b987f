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
    h.state = ProcessState::Running;
    proc.beat(&mut h)?;

    let ws = waitset()?;
    let waiter = Waiter::new(&ws, &[&state_sub, &cmd_sub, proc.control()])?;
    let mut state_in = Input::new(&state_sub, 0, Role::Plant);
    let mut cmd_in = Input::new(&cmd_sub, 1, Role::Guidance);
    let mut cmd: Option<Box<GuidanceCommand>> = None;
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
