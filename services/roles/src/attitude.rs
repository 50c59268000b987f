//! The attitude role: the PD-RM controller ([`attitude::Controller::step`], paper eqs.
//! 35–37, 41–42) behind the wire. Per tick: state(k), the command in force (awaited when
//! due), `(α, β) = cmd.angles_at(t_k)`, one controller step, torque(k).

use attitude::{AttitudeConfig, AttitudeInput, Controller, ControllerSnapshot};
use ipc_types::{GuidanceCommand, PlantState, Topic, TorqueCommand};
use nalgebra::{Matrix3, Vector3};
use node::role::{CommandUse, Role, Tick};
use node::{NodeError, RoleFile};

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

/// The attitude role.
pub struct AttitudeRole {
    controller: Controller,
    timeline: crate::events::Timeline,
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
        })
    }

    /// The role of the `attitude` process.
    pub fn from_role_file(file: &RoleFile) -> Result<Self, NodeError> {
        let snap = node::segment::part::<ControllerSnapshot>(file, "attitude")?;
        let timeline = crate::sections::timeline_of(file)?;
        Self::new(file.section("attitude")?, timeline, snap.as_ref())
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
        let (alpha_c, beta_c) = c.angles_at(t.t_s);
        let y = self.controller.step(&input_of(s), alpha_c, beta_c);
        out.torque_b_nm = [y.torque_b_nm.x, y.torque_b_nm.y, y.torque_b_nm.z];
        out.interval_j = c.interval_j;
        out.events = s.events;
        Ok(true)
    }
}
