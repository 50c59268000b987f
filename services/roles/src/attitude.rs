//! The attitude role: the PD-RM controller ([`attitude::Controller::step`], paper eqs.
//! 35–37, 41–42) behind the wire. Per tick: state(k), the command in force (awaited when
//! due), `(α, β) = cmd.angles_at(t_k)`, one controller step, torque(k).
//!
//! **Restart** (`role_restart`, [`crate::restart`]): at the sampling tick of the restart,
//! once the new command is in, the process saves the controller state before the step, the
//! part of state(k) the step reads and the command in force ([`AttitudeResume`]) and kills
//! itself; the restarted process restores the controller and the command from it and first
//! finishes that tick ([`Role::resume`]), so torque(k) and every later torque are the ones
//! of the run without the restart, bit for bit.

use attitude::{AttitudeConfig, AttitudeInput, Controller, ControllerSnapshot};
use ipc_types::{GuidanceCommand, PlantState, Topic, TorqueCommand};
use nalgebra::{Matrix3, Vector3};
use node::lockstep::CommandSlot;
use node::role::{CommandUse, Role, Tick};
use node::segment::CommandSnapshot;
use node::{NodeError, RoleFile, RunSection};

use crate::restart::Restarter;

/// The controller's input from a plant state: the matrix, vector and angles of the
/// plant's navigation output (row-major R, plain copies).
pub fn input_of(s: &PlantState) -> AttitudeInput {
    let d = &s.dcm_body_eci;
    AttitudeInput {
        dcm_body_eci: Matrix3::new(d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8]),
        omega_b_rad_s: Vector3::from(s.omega_b_rad_s),
        xi_rad: s.nav_polar[1],
        phi_rad: s.nav_polar[2],
    }
}

/// The attitude's part of its restart point ([`crate::restart`]): the controller before the
/// step of the sampling tick, the part of that tick's state the step reads, the command in
/// force (the one of that tick).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AttitudeResume {
    /// `PlantState::dcm_body_eci` of that tick (row-major).
    pub dcm_body_eci: [f64; 9],
    /// \[rad/s\] `PlantState::omega_b_rad_s` of that tick.
    pub omega_b_rad_s: [f64; 3],
    /// `PlantState::nav_polar` of that tick.
    pub nav_polar: [f64; 6],
    /// The event bits of that tick.
    pub events: u64,
    /// The controller before the step.
    pub controller: ControllerSnapshot,
    /// The command in force at that tick.
    pub cmd: CommandSnapshot,
}

/// The attitude role.
pub struct AttitudeRole {
    controller: Controller,
    timeline: crate::events::Timeline,
    /// Scripted restarts: done, where the point goes, the point this process resumes from.
    restart: Restarter<AttitudeResume>,
}

impl AttitudeRole {
    /// The role at the start, or restored from `snapshot`.
    pub fn new(
        cfg: AttitudeConfig,
        timeline: crate::events::Timeline,
        snapshot: Option<&ControllerSnapshot>,
    ) -> Result<Self, NodeError> {
        let mut controller = Controller::new(cfg).map_err(crate::model_err)?;
        if let Some(s) = snapshot {
            controller.restore(s);
        }
        Ok(Self {
            controller,
            timeline,
            restart: Restarter::in_process(ipc_types::Role::Attitude),
        })
    }

    /// The role of the `attitude` process (restored from its restart point when the run
    /// folder holds one: a restarted process).
    pub fn from_role_file(file: &RoleFile, run: &RunSection) -> Result<Self, NodeError> {
        let mut snap = node::segment::part::<ControllerSnapshot>(file, "attitude")?;
        let timeline = crate::sections::timeline_of(file)?;
        let restart =
            Restarter::<AttitudeResume>::from_run_dir(ipc_types::Role::Attitude, &run.run_dir)?;
        if let Some(p) = restart.resuming() {
            snap = Some(p.state.controller);
        }
        let mut r = Self::new(file.section("attitude")?, timeline, snap.as_ref())?;
        r.restart = restart;
        Ok(r)
    }

    /// Saves the controller (for a checkpoint).
    pub fn save(&self) -> ControllerSnapshot {
        self.controller.save()
    }
}

impl Role for AttitudeRole {
    const ID: ipc_types::Role = ipc_types::Role::Attitude;
    const INPUT_TOPIC: Topic = Topic::PlantState;
    const OUTPUT_TOPIC: Topic = Topic::TorqueCommand;
    const COMMAND: CommandUse = CommandUse::AwaitWhenDue;
    type Input = PlantState;
    type Output = TorqueCommand;

    fn input_delay_ns(&self, s: &PlantState) -> u64 {
        self.timeline.link_delay_ns(s.events, Self::ID)
    }

    /// The command wait of a state whose events hold a `role_restart` (guidance is being
    /// restarted at this sampling tick).
    fn awaits_restart(&self, s: Option<&PlantState>) -> bool {
        s.is_some_and(|s| s.events != 0 && self.timeline.restart_at_hand(s.events))
    }

    fn step(
        &mut self,
        t: &Tick,
        s: &PlantState,
        cmd: Option<&GuidanceCommand>,
        out: &mut TorqueCommand,
    ) -> Result<bool, NodeError> {
        crate::events::kill_if_scripted(&self.timeline, s.events, Self::ID);
        let c = cmd.ok_or_else(|| {
            NodeError::Protocol(format!("no guidance command in force at tick {}", t.tick))
        })?;
        // The restart: at the sampling tick (the new command is this tick's), before the step.
        let restart = self.restart.pending(&self.timeline, s.events);
        if restart != 0 && c.header.tick == t.tick {
            let part = AttitudeResume {
                dcm_body_eci: s.dcm_body_eci,
                omega_b_rad_s: s.omega_b_rad_s,
                nav_polar: s.nav_polar,
                events: s.events,
                controller: self.controller.save(),
                cmd: CommandSnapshot::of(c),
            };
            self.restart.restart_now(restart, t.tick, t.t_s, part)?;
        }
        let (alpha_c, beta_c) = c.angles_at(t.t_s);
        let y = self.controller.step(&input_of(s), alpha_c, beta_c);
        out.torque_b_nm = [y.torque_b_nm.x, y.torque_b_nm.y, y.torque_b_nm.z];
        out.interval_j = c.interval_j;
        out.events = s.events;
        Ok(true)
    }

    fn resume(
        &mut self,
        dt_s: f64,
        tick_end: u64,
        cmd: &mut CommandSlot,
        out: &mut TorqueCommand,
    ) -> Result<Option<Tick>, NodeError> {
        let Some(p) = self.restart.take_resume() else {
            return Ok(None);
        };
        *cmd.scratch() = p
            .state
            .cmd
            .to_command()
            .map_err(|m| NodeError::Model(format!("attitude restart point: {m}")))?;
        cmd.install();
        let mut s = PlantState {
            dcm_body_eci: p.state.dcm_body_eci,
            omega_b_rad_s: p.state.omega_b_rad_s,
            nav_polar: p.state.nav_polar,
            events: p.state.events,
            ..PlantState::default()
        };
        s.header.tick = p.head.tick;
        s.header.t_s = p.head.t_s;
        let t = Tick::new(p.head.tick, p.head.t_s, dt_s, tick_end, cmd.get());
        self.step(&t, &s, cmd.get(), out)?;
        Ok(Some(t))
    }
}
