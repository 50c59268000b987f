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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::restart::{RestartHead, RestartPoint};
    use ipc_types::{CommandWindow, Header};

    /// State of tick `k`: a body turning about z at 1 mrad/s with small rates, the
    /// spacecraft moving in longitude (so the commanded attitude moves too).
    fn state(k: u64) -> PlantState {
        let t = k as f64;
        let (c, s) = ((1e-3 * t).cos(), (1e-3 * t).sin());
        let mut p = PlantState {
            dcm_body_eci: [c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0],
            omega_b_rad_s: [1e-4, -2e-4, 1e-3],
            nav_polar: [7.0e6, 1.1e-3 * t, 1e-4, 0.0, 7.5e3, 0.0],
            ..PlantState::default()
        };
        p.header = Header::new(k, t, 0, k);
        p
    }

    /// One command from tick 0 over 100 s, steering angles varying in time.
    fn command() -> GuidanceCommand {
        let w = CommandWindow {
            interval_j: 0,
            t_start_s: 0.0,
            t_end_s: 100.0,
            tau_start: 0.0,
            tau_end: 0.1,
            tf_s: 1.0e6,
            n_samples: 64,
            final_interval: false,
            cutoff_t_s: 0.0,
        };
        GuidanceCommand::sampled(Header::new(0, 0.0, 0, 0), &w, |t| {
            (0.2 + 3e-3 * t, -0.1 + 1e-3 * t)
        })
        .expect("valid")
    }

    /// The torques of `role` over ticks `from..to` with the command `cmd`.
    fn torques(
        role: &mut AttitudeRole,
        cmd: &GuidanceCommand,
        from: u64,
        to: u64,
    ) -> Vec<[u64; 3]> {
        (from..to)
            .map(|k| {
                let s = state(k);
                let t = Tick::new(k, s.header.t_s, 1.0, 1000, Some(cmd));
                let mut out = TorqueCommand::default();
                assert!(role.step(&t, &s, Some(cmd), &mut out).unwrap());
                out.torque_b_nm.map(f64::to_bits)
            })
            .collect()
    }

    #[test]
    fn a_resumed_attitude_gives_the_uninterrupted_torques_and_needs_the_saved_controller() {
        // Truth: the uninterrupted role over the same states and command. Resumed at tick j
        // from what a restart saves there (the controller before step j, the part of
        // state(j) the step reads, the command in force), the role makes torque(j) and every
        // later torque bit for bit. With the rate feedforward the controller's state (the
        // previous commanded attitude) matters: a resume without it gives other torques.
        let cfg = AttitudeConfig {
            rate_feedforward: true,
            ..AttitudeConfig::default()
        };
        let tl = crate::events::Timeline::new(&[]).unwrap();
        let cmd = command();
        let (j, end) = (40, 60);
        let mut straight = AttitudeRole::new(cfg, tl.clone(), None).unwrap();
        let want = torques(&mut straight, &cmd, 0, end);
        let mut first = AttitudeRole::new(cfg, tl.clone(), None).unwrap();
        torques(&mut first, &cmd, 0, j);
        let s = state(j);
        let point = |controller| RestartPoint {
            head: RestartHead {
                generation: 1,
                done: 0,
                tick: j,
                t_s: s.header.t_s,
            },
            state: AttitudeResume {
                dcm_body_eci: s.dcm_body_eci,
                omega_b_rad_s: s.omega_b_rad_s,
                nav_polar: s.nav_polar,
                events: s.events,
                controller,
                cmd: CommandSnapshot::of(&cmd),
            },
        };
        let resume = |p: RestartPoint<AttitudeResume>| {
            let mut r = AttitudeRole::new(cfg, tl.clone(), Some(&p.state.controller)).unwrap();
            r.restart = Restarter::resuming_from(ipc_types::Role::Attitude, p);
            let mut slot = CommandSlot::new(None);
            let mut out = TorqueCommand::default();
            let t = r
                .resume(1.0, 1000, &mut slot, &mut out)
                .unwrap()
                .expect("resumed");
            assert_eq!(t.tick, j);
            let c = slot.get().expect("the saved command in force");
            assert_eq!(
                c.alpha_rad.map(f64::to_bits),
                cmd.alpha_rad.map(f64::to_bits)
            );
            let mut got = vec![out.torque_b_nm.map(f64::to_bits)];
            got.extend(torques(&mut r, c, j + 1, end));
            got
        };
        assert_eq!(resume(point(first.save())), want[j as usize..], "resumed");
        let fresh = AttitudeRole::new(cfg, tl.clone(), None).unwrap().save();
        assert_ne!(
            resume(point(fresh)),
            want[j as usize..],
            "without the controller state"
        );
    }
}
