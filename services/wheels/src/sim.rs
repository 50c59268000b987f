//! The wheel side of the protocol: three simulated wheels on one bus, each a
//! [`RealisticWheels`] model answering [`Request`]s. Pure (no I/O, no clock); the
//! `wheel-sim` binary puts it behind a pseudo-terminal and injects faults around it.
//!
//! # Time
//! The model of wheel `i` advances only when wheel `i` takes a new set-point, by the set-point's
//! hold time (`hold_us`, the control period): the simulated wheel runs in the driver's
//! simulation time, so a lockstep run is deterministic and equals the in-process model up to
//! the payload quantization. A set-point repeated with the same `seq` (a retry) is
//! acknowledged without being applied again. A wheel that gets no set-point does not move
//! (unlike a flight wheel, which would keep running its last set-point in wall time).
//!
//! # Per wheel
//! Wheel `i` (address `addresses[i]`) is the axis-`i` wheel of its own [`RealisticWheels`]
//! instance, fed `[0, …, −u, …, 0]`: the model's wheels are independent (limits, friction,
//! dead time and lag act per wheel), so this is the axis-`i` result of the three-wheel model.
//!
//! Modes: torque — the set-point is the motor torque `u`; speed — `u = J_s (Ω_set − Ω)/τ_s`
//! (a proportional speed loop of time constant `speed_loop_time_constant_s`, evaluated at the
//! start of the hold); idle — `u = 0` (through the model's dead time and lag).
//!
//! **Fault injection over the bus** (SIM-FAULT, [`crate::protocol::message::SimFault`]),
//! acknowledged with the fault applied; this is how a run's scripted `wheel_fault` reaches
//! the simulated hardware (the serial driver sends it when the fault starts and ends):
//! - *friction* sets wheel `i`'s friction factor `k` ([`WheelModel::set_friction_scale`] on
//!   wheel `i`'s model: `F_c`, `F_s` and `c_v` × `k`) from its next set-point on;
//! - *stuck* seizes (or frees) wheel `i`'s rotor, below;
//! - *no reply* makes wheel `i` silent: it answers no request but SIM-FAULT (the injector
//!   is test equipment, not the wheel) and keeps running the last set-point it took (mode and
//!   value) over the hold time of each new set-point it hears (a retry, same `seq`, once), as
//!   a flight wheel whose transmitter failed keeps its last command. Answering again, its
//!   telemetry shows the momentum it reached, which the driver's catch-up passes on
//!   ([`crate::driver`], "No momentum is lost").
//!
//! A *stuck* wheel (seized rotor: `stuck[i]` at construction, or SIM-FAULT stuck) keeps the
//! speed it had when it seized: the motor torque after the clip and deadband is reported with
//! an equal and opposite friction (no torque reaches the body) and [`WHEEL_FAULT_STALL`] is
//! set while `|u|` exceeds the breakaway friction.

use ipc_types::range::{InvalidValue, Range, Value};
use serde::{Deserialize, Serialize};

use crate::protocol::message::{
    to_fixed, Mode, Reply, Request, StandardTelemetry, FRICTION_SCALE_UNITS,
    MOMENTUM_UNITS_PER_NMS, PROTOCOL_VERSION, SPEED_UNITS_PER_RAD_S, TEMPERATURE_UNITS_PER_DEG_C,
    TORQUE_UNITS_PER_NM, WHEEL_FAULT_OVERSPEED, WHEEL_FAULT_STALL,
};
use crate::protocol::message::{SetPoint, SimFault};
use crate::protocol::Frame;
use crate::{
    check_positive, RealisticConfig, RealisticWheels, WheelModel, WheelsError, FAULT_OVERSPEED,
    LIMIT_CLIP, LIMIT_DEADBAND, N_WHEELS,
};

/// Parameters of the simulated wheels (the `wheel-sim --config FILE` TOML).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// The wheel model (shared by the three wheels). Default: HR16-class
    /// [`RealisticConfig::default`].
    pub realistic: RealisticConfig,
    /// Bus addresses of the wheels along body x, y, z. Default `[1, 2, 3]`.
    pub addresses: [u8; N_WHEELS],
    /// \[s\] time constant `τ_s` of the speed mode's proportional loop. Default 1.0 (choice).
    pub speed_loop_time_constant_s: f64,
    /// \[°C\] temperature reported (the model has no thermal state). Default 20.
    pub temperature_deg_c: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            realistic: RealisticConfig::default(),
            addresses: [1, 2, 3],
            speed_loop_time_constant_s: 1.0,
            temperature_deg_c: 20.0,
        }
    }
}

/// What the simulated bus did (for the simulator's report).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct SimCounters {
    /// Requests addressed to one of our wheels.
    pub requests: u64,
    /// Set-points applied (model steps).
    pub set_points: u64,
    /// Set-points repeated with a known `seq` (acknowledged, not applied).
    pub duplicates: u64,
    /// Requests refused with a NACK.
    pub nacks: u64,
    /// SIM-FAULT requests applied (every kind).
    pub sim_faults: u64,
    /// Requests left unanswered by a silent wheel (SIM-FAULT no reply).
    pub silent_requests: u64,
}

/// Per-wheel state of the last applied step (SI).
#[derive(Debug, Clone, Copy, Default)]
struct Last {
    speed_rad_s: f64,
    momentum_nms: f64,
    motor_nm: f64,
    friction_nm: f64,
    limit_flags: u8,
    stall: bool,
}

/// Three protocol-speaking wheels (module doc).
#[derive(Debug, Clone)]
pub struct WheelSim {
    cfg: SimConfig,
    wheels: [RealisticWheels; N_WHEELS],
    stuck: [bool; N_WHEELS],
    /// Per wheel, silent (SIM-FAULT no reply).
    silent: [bool; N_WHEELS],
    mode: [Mode; N_WHEELS],
    last_seq: [Option<u16>; N_WHEELS],
    /// Per wheel, the last set-point taken (what a silent wheel keeps running).
    last_sp: [Option<SetPoint>; N_WHEELS],
    /// Per wheel, the last `seq` heard while silent (a retry is not run twice).
    silent_seq: [Option<u16>; N_WHEELS],
    last: [Last; N_WHEELS],
    bus_seq: Option<u16>,
    bus_ticks: u64,
    counters: SimCounters,
}

impl WheelSim {
    /// Validates `cfg`; `stuck[i]` seizes wheel `i`.
    pub fn new(cfg: SimConfig, stuck: [bool; N_WHEELS]) -> Result<Self, WheelsError> {
        check_positive(
            "sim.speed_loop_time_constant_s",
            cfg.speed_loop_time_constant_s,
        )?;
        let w = RealisticWheels::new(cfg.realistic)?;
        let js = w.spin_inertia_kg_m2();
        let last = std::array::from_fn(|i| Last {
            speed_rad_s: cfg.realistic.initial_speed_rad_s[i],
            momentum_nms: js * cfg.realistic.initial_speed_rad_s[i],
            ..Last::default()
        });
        Ok(Self {
            wheels: [w.clone(), w.clone(), w],
            stuck,
            silent: [false; N_WHEELS],
            mode: [Mode::Idle; N_WHEELS],
            last_seq: [None; N_WHEELS],
            last_sp: [None; N_WHEELS],
            silent_seq: [None; N_WHEELS],
            last,
            bus_seq: None,
            bus_ticks: 0,
            counters: SimCounters::default(),
            cfg,
        })
    }

    /// The wheel index of a bus address.
    pub fn wheel_of(&self, address: u8) -> Option<usize> {
        self.cfg.addresses.iter().position(|&a| a == address)
    }

    /// Counts bus ticks: a set-point request (to any of our wheels) whose `seq` differs from
    /// the previous one starts a tick. Returns the number of ticks started so far, this frame
    /// included. The fault injector uses it (`--silent-after`, `--unplug-after`).
    pub fn note_bus_tick(&mut self, f: &Frame) -> u64 {
        if f.poll() && self.wheel_of(f.dest).is_some() {
            if let Ok(Request::SetPoint(sp)) = Request::from_frame(f) {
                if self.bus_seq != Some(sp.seq) {
                    self.bus_seq = Some(sp.seq);
                    self.bus_ticks += 1;
                }
            }
        }
        self.bus_ticks
    }

    /// Answers one frame: `Some((wheel, reply))` for a request to one of our wheels, `None`
    /// for anything else (other addresses, replies, echoes).
    pub fn handle(&mut self, f: &Frame) -> Option<(usize, Frame)> {
        if !f.poll() {
            return None;
        }
        let i = self.wheel_of(f.dest)?;
        self.counters.requests += 1;
        let req = Request::from_frame(f);
        if self.silent[i] && !matches!(req, Ok(Request::SimFault(_))) {
            self.counters.silent_requests += 1;
            if let Ok(Request::SetPoint(sp)) = req {
                if self.silent_seq[i] != Some(sp.seq) {
                    self.silent_seq[i] = Some(sp.seq);
                    // The last set-point taken, run on for this one's hold time.
                    let held = self.last_sp[i].map_or(
                        SetPoint {
                            mode: Mode::Idle,
                            ..sp
                        },
                        |l| SetPoint {
                            hold_us: sp.hold_us,
                            ..l
                        },
                    );
                    self.run(i, &held);
                }
            }
            return None;
        }
        let reply = match req {
            Err(e) => {
                self.counters.nacks += 1;
                Reply::Nack {
                    code: f.command(),
                    reason: e.nack_reason(),
                }
            }
            Ok(Request::Ping) => Reply::Ping {
                version: PROTOCOL_VERSION,
            },
            Ok(Request::Telemetry { .. }) => Reply::Telemetry(self.telemetry(i)),
            Ok(Request::ClearFault) => {
                self.wheels[i].clear_faults();
                Reply::ClearFaultAck
            }
            Ok(Request::SimFault(x)) => {
                match x {
                    SimFault::Friction(scale) => {
                        // Wheel i is the axis-i wheel of its own model: only that factor
                        // matters.
                        let k = f64::from(scale) / FRICTION_SCALE_UNITS;
                        self.wheels[i].set_friction_scale([k; N_WHEELS]);
                    }
                    SimFault::Stuck(on) => self.stuck[i] = on,
                    SimFault::NoReply(on) => {
                        self.silent[i] = on;
                        self.silent_seq[i] = None;
                    }
                }
                self.counters.sim_faults += 1;
                Reply::SimFaultAck(x)
            }
            Ok(Request::SetPoint(sp)) => {
                if self.last_seq[i] == Some(sp.seq) {
                    self.counters.duplicates += 1;
                } else {
                    self.counters.set_points += 1;
                    self.run(i, &sp);
                    self.mode[i] = sp.mode;
                    self.last_seq[i] = Some(sp.seq);
                    self.last_sp[i] = Some(sp);
                }
                Reply::SetPointAck { seq: sp.seq }
            }
        };
        Some((i, reply.to_frame(f.src, f.dest)))
    }

    /// Is wheel `i` seized ([`SimFault::Stuck`] or `stuck` at construction)?
    pub fn is_stuck(&self, i: usize) -> bool {
        self.stuck[i]
    }

    /// Is wheel `i` silent ([`SimFault::NoReply`])?
    pub fn is_silent(&self, i: usize) -> bool {
        self.silent[i]
    }

    /// Runs wheel `i`'s model over one set-point (the model only: no bookkeeping of `seq`).
    fn run(&mut self, i: usize, sp: &SetPoint) {
        let dt = sp.hold_s();
        let c = self.cfg.realistic;
        let u = match sp.mode {
            Mode::Idle => 0.0,
            Mode::Torque => sp.torque_nm(),
            Mode::Speed => {
                let js = self.wheels[i].spin_inertia_kg_m2();
                js * (sp.speed_rad_s() - self.last[i].speed_rad_s)
                    / self.cfg.speed_loop_time_constant_s
            }
        };
        if self.stuck[i] {
            let mut flags = 0;
            let mut uc = u;
            if uc.abs() > c.max_torque_nm {
                uc = c.max_torque_nm.copysign(uc);
                flags |= LIMIT_CLIP;
            }
            if uc.abs() < c.min_torque_nm {
                if uc != 0.0 {
                    flags |= LIMIT_DEADBAND;
                }
                uc = 0.0;
            }
            let l = &mut self.last[i];
            l.motor_nm = uc;
            l.friction_nm = -uc;
            l.limit_flags = flags;
            l.stall = uc.abs() > c.static_friction_nm;
        } else {
            let mut req = [0.0; N_WHEELS];
            req[i] = -u;
            let out = self.wheels[i].step(dt, req);
            self.last[i] = Last {
                speed_rad_s: out.wheel_speed_rad_s[i],
                momentum_nms: out.wheel_momentum_nms[i],
                motor_nm: out.motor_torque_nm[i],
                friction_nm: out.friction_nm[i],
                limit_flags: out.limit_flags[i],
                stall: false,
            };
        }
    }

    /// The standard telemetry block of wheel `i` now.
    pub fn telemetry(&self, i: usize) -> StandardTelemetry {
        let l = &self.last[i];
        let mut fault = 0;
        if self.wheels[i].latched_faults() & FAULT_OVERSPEED[i] != 0 {
            fault |= WHEEL_FAULT_OVERSPEED;
        }
        if l.stall {
            fault |= WHEEL_FAULT_STALL;
        }
        StandardTelemetry {
            mode: self.mode[i],
            limit_flags: l.limit_flags,
            fault,
            speed: to_fixed(l.speed_rad_s, SPEED_UNITS_PER_RAD_S),
            momentum: to_fixed(l.momentum_nms, MOMENTUM_UNITS_PER_NMS),
            motor_torque: to_fixed(l.motor_nm, TORQUE_UNITS_PER_NM),
            friction: to_fixed(l.friction_nm, TORQUE_UNITS_PER_NM),
            temperature: to_fixed(self.cfg.temperature_deg_c, TEMPERATURE_UNITS_PER_DEG_C)
                .clamp(i32::from(i16::MIN), i32::from(i16::MAX)) as i16,
            seq: self.last_seq[i].unwrap_or(0),
        }
    }

    /// The friction factor of wheel `i` (SIM-FAULT friction; 1 without).
    pub fn friction_scale(&self, i: usize) -> f64 {
        self.wheels[i].friction_scale()[i]
    }

    /// What the bus did so far.
    pub fn counters(&self) -> SimCounters {
        self.counters
    }

    /// Bus ticks started so far ([`Self::note_bus_tick`]).
    pub fn bus_ticks(&self) -> u64 {
        self.bus_ticks
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::MASTER_ADDRESS;

    fn ask(sim: &mut WheelSim, dest: u8, req: Request) -> Reply {
        let (_, f) = sim.handle(&req.to_frame(dest, MASTER_ADDRESS)).unwrap();
        assert_eq!((f.dest, f.src), (MASTER_ADDRESS, dest));
        Reply::from_frame(&f).unwrap()
    }

    #[test]
    fn a_retried_set_point_is_applied_once() {
        // Truth: the model stepped once with the same request.
        let mut sim = WheelSim::new(SimConfig::default(), [false; 3]).unwrap();
        let sp = SetPoint::torque(0.1, 0.5, 42);
        for _ in 0..3 {
            assert_eq!(
                ask(&mut sim, 2, Request::SetPoint(sp)),
                Reply::SetPointAck { seq: 42 }
            );
        }
        let mut reference = RealisticWheels::new(RealisticConfig::default()).unwrap();
        let out = reference.step(0.5, [0.0, -0.1, 0.0]);
        let Reply::Telemetry(t) = ask(&mut sim, 2, Request::Telemetry { block: 0 }) else {
            panic!("no telemetry")
        };
        assert_eq!(t.seq, 42);
        assert_eq!(
            t.speed,
            to_fixed(out.wheel_speed_rad_s[1], SPEED_UNITS_PER_RAD_S)
        );
        assert_eq!(
            t.motor_torque,
            to_fixed(out.motor_torque_nm[1], TORQUE_UNITS_PER_NM)
        );
        assert_eq!(sim.counters().set_points, 1);
        assert_eq!(sim.counters().duplicates, 2);
    }

    #[test]
    fn speed_mode_approaches_the_set_point_with_the_loop_time_constant() {
        // Truth: a first-order loop u = J_s (Ω* − Ω)/τ; friction and limits make it slower, so
        // after one τ the speed is below (1 − 1/e) Ω* but well above 0, and it never overshoots.
        let mut sim = WheelSim::new(SimConfig::default(), [false; 3]).unwrap();
        let target = 1.0; // rad/s: J_s Ω*/τ = 0.16 N m, below the 0.2 N m clip
        let mut speed = 0.0;
        for k in 0..100u16 {
            ask(
                &mut sim,
                1,
                Request::SetPoint(SetPoint::speed(target, 0.01, k)),
            );
            speed = sim.telemetry(0).speed_rad_s();
            assert!(speed <= target);
        }
        let ideal = target * (1.0 - (-1.0f64).exp());
        assert!(
            speed < ideal && speed > 0.5 * ideal,
            "speed {speed}, ideal {ideal}"
        );
    }

    #[test]
    fn sim_fault_friction_scales_one_wheels_friction_by_k_from_its_next_set_point() {
        // Truth: the model's friction law with Coulomb friction only (F_s = F_c, c_v = 0):
        // a wheel turning one way has friction −sgn(Ω)·k·F_c over a step, k the SIM-FAULT
        // factor; in the telemetry to the 1e-7 N m LSB (`to_fixed`). The other wheels keep
        // k = 1, and k = 1 again gives the unscaled friction.
        let fc = 5e-4;
        let cfg = SimConfig {
            realistic: RealisticConfig {
                coulomb_friction_nm: fc,
                static_friction_nm: fc,
                viscous_friction_nm_s: 0.0,
                initial_speed_rad_s: [100.0; 3],
                ..RealisticConfig::default()
            },
            ..SimConfig::default()
        };
        let mut sim = WheelSim::new(cfg, [false; 3]).unwrap();
        let friction = |sim: &WheelSim, i: usize| sim.telemetry(i).friction;
        let mut seq = 0u16;
        let mut step_all = |sim: &mut WheelSim| {
            seq += 1;
            for a in 1..=3 {
                ask(sim, a, Request::SetPoint(SetPoint::torque(0.0, 1.0, seq)));
            }
        };
        for k in [0.0, 0.5, 3.0, 10.0, 1.0] {
            let scale = crate::protocol::message::friction_scale_units(k);
            assert_eq!(
                ask(&mut sim, 2, Request::SimFault(SimFault::Friction(scale))),
                Reply::SimFaultAck(SimFault::Friction(scale))
            );
            assert_eq!(sim.friction_scale(1), k);
            step_all(&mut sim);
            assert_eq!(
                friction(&sim, 1),
                to_fixed(-k * fc, TORQUE_UNITS_PER_NM),
                "k {k}"
            );
            for i in [0, 2] {
                assert_eq!(friction(&sim, i), to_fixed(-fc, TORQUE_UNITS_PER_NM));
                assert_eq!(sim.friction_scale(i), 1.0);
            }
        }
        assert_eq!(sim.counters().sim_faults, 5);
    }

    #[test]
    fn sim_fault_stuck_freezes_a_wheel_at_its_speed_and_frees_it_where_it_was() {
        // Truth: a reference model stepped with the same set-points minus the seized ones
        // (a seized rotor does not run its model): while seized, the speed is the one at the
        // seizure and no torque reaches the body; once freed, the wheel is the reference.
        let mut sim = WheelSim::new(SimConfig::default(), [false; 3]).unwrap();
        let mut reference = RealisticWheels::new(RealisticConfig::default()).unwrap();
        let sp = |seq| Request::SetPoint(SetPoint::torque(0.1, 0.5, seq));
        for seq in 1..=4 {
            ask(&mut sim, 1, sp(seq));
            reference.step(0.5, [-0.1, 0.0, 0.0]);
        }
        let at_seizure = sim.telemetry(0).speed;
        assert!(at_seizure > 0, "the wheel turns");
        assert_eq!(
            ask(&mut sim, 1, Request::SimFault(SimFault::Stuck(true))),
            Reply::SimFaultAck(SimFault::Stuck(true))
        );
        assert!(sim.is_stuck(0));
        for seq in 5..=8 {
            ask(&mut sim, 1, sp(seq));
            let t = sim.telemetry(0);
            assert_eq!(t.speed, at_seizure, "seq {seq}");
            assert_eq!(t.body_torque_nm(), 0.0);
            assert_ne!(t.fault & WHEEL_FAULT_STALL, 0, "0.1 N m is above breakaway");
        }
        ask(&mut sim, 1, Request::SimFault(SimFault::Stuck(false)));
        ask(&mut sim, 1, sp(9));
        let out = reference.step(0.5, [-0.1, 0.0, 0.0]);
        let t = sim.telemetry(0);
        assert_eq!(
            t.speed,
            to_fixed(out.wheel_speed_rad_s[0], SPEED_UNITS_PER_RAD_S)
        );
        assert_eq!(t.fault & WHEEL_FAULT_STALL, 0);
        assert_eq!(sim.counters().sim_faults, 2);
    }

    #[test]
    fn sim_fault_no_reply_silences_a_wheel_that_keeps_running_its_last_set_point() {
        // Truth: a reference model that runs the last set-point taken (0.1 N m) for every
        // hold the silent wheel heard, each once (retries share the seq); the other wheels
        // answer all along, SIM-FAULT is answered while silent, and the telemetry after the
        // wheel answers again is the reference's.
        let mut sim = WheelSim::new(SimConfig::default(), [false; 3]).unwrap();
        let mut reference = RealisticWheels::new(RealisticConfig::default()).unwrap();
        ask(
            &mut sim,
            3,
            Request::SetPoint(SetPoint::torque(0.1, 0.5, 1)),
        );
        reference.step(0.5, [0.0, 0.0, -0.1]);
        assert_eq!(
            ask(&mut sim, 3, Request::SimFault(SimFault::NoReply(true))),
            Reply::SimFaultAck(SimFault::NoReply(true))
        );
        assert!(sim.is_silent(2));
        for seq in 2..=5 {
            // A different torque, sent twice (the driver's retry): not taken, not answered.
            let f = Request::SetPoint(SetPoint::torque(-0.2, 0.5, seq)).to_frame(3, MASTER_ADDRESS);
            assert!(sim.handle(&f).is_none());
            assert!(sim.handle(&f).is_none());
            let tel = Request::Telemetry { block: 0 }.to_frame(3, MASTER_ADDRESS);
            assert!(sim.handle(&tel).is_none());
            reference.step(0.5, [0.0, 0.0, -0.1]);
            assert!(matches!(
                ask(&mut sim, 1, Request::Ping),
                Reply::Ping { .. }
            ));
        }
        assert_eq!(sim.counters().silent_requests, 12);
        ask(&mut sim, 3, Request::SimFault(SimFault::NoReply(false)));
        let Reply::Telemetry(t) = ask(&mut sim, 3, Request::Telemetry { block: 0 }) else {
            panic!("no telemetry")
        };
        let h = reference.wheel_momentum_nms()[2];
        assert_eq!(t.momentum, to_fixed(h, MOMENTUM_UNITS_PER_NMS));
        assert_eq!(t.seq, 1, "the last set-point taken");
        assert_eq!(
            ask(
                &mut sim,
                3,
                Request::SetPoint(SetPoint::torque(0.0, 0.5, 6))
            ),
            Reply::SetPointAck { seq: 6 }
        );
    }

    #[test]
    fn stuck_wheel_reports_stall_and_passes_no_torque() {
        let mut sim = WheelSim::new(SimConfig::default(), [false, false, true]).unwrap();
        ask(
            &mut sim,
            3,
            Request::SetPoint(SetPoint::torque(0.3, 0.1, 1)),
        );
        let t = sim.telemetry(2);
        assert_eq!(t.speed, 0);
        assert_eq!(t.motor_torque_nm(), 0.2); // clipped at u_max
        assert_eq!(t.body_torque_nm(), 0.0);
        assert_ne!(t.fault & WHEEL_FAULT_STALL, 0);
        assert_ne!(t.limit_flags & LIMIT_CLIP, 0);
    }

    #[test]
    fn frames_for_others_and_replies_are_ignored_and_bad_requests_nacked() {
        let mut sim = WheelSim::new(SimConfig::default(), [false; 3]).unwrap();
        assert!(sim
            .handle(&Request::Ping.to_frame(9, MASTER_ADDRESS))
            .is_none());
        assert!(sim
            .handle(&Reply::ClearFaultAck.to_frame(1, MASTER_ADDRESS))
            .is_none());
        let bad = Frame::new(1, MASTER_ADDRESS, 0x80 | 0x1E, &[]).unwrap();
        let (_, f) = sim.handle(&bad).unwrap();
        assert!(matches!(
            Reply::from_frame(&f).unwrap(),
            Reply::Nack { code: 0x1E, .. }
        ));
        assert_eq!(
            ask(&mut sim, 1, Request::Ping),
            Reply::Ping {
                version: PROTOCOL_VERSION
            }
        );
    }
}

/// Faults a rig run injects into its `wheel-sim` (scenario section `[wheels.sim]`, used when
/// `rig run` starts the simulator itself for `backend = "serial"`); each maps onto the
/// `wheel-sim` flag of the same name ([`SimFaults::args`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimFaults {
    /// Seed of the fault-injection generator, any u64 (default 1).
    pub seed: u64,
    /// [-] probability that a reply is not sent, in [0, 1] (default 0).
    pub drop_rate: f64,
    /// [-] probability that a reply gets one byte corrupted, in [0, 1] (default 0).
    pub corrupt_rate: f64,
    /// [ms] delay of every reply, in [0, 10000] (default 0).
    pub delay_ms: f64,
    /// Wheels (x, y, z) whose rotor is seized (default none).
    pub stuck: [bool; N_WHEELS],
    /// \[bus ticks\] the wheels of `silent_axes` stop answering after this many ticks, any
    /// u64 (default: never).
    pub silent_after: Option<u64>,
    /// Wheels that go silent (default: all three).
    pub silent_axes: [bool; N_WHEELS],
    /// \[bus ticks\] the pty is closed when tick N + 1 begins, any u64 (default: never).
    pub unplug_after: Option<u64>,
    /// [ms] a new pty is opened this long after the unplug, in [0, 60000] (default 500).
    pub replug_after_ms: f64,
}

impl Default for SimFaults {
    fn default() -> Self {
        Self {
            seed: 1,
            drop_rate: 0.0,
            corrupt_rate: 0.0,
            delay_ms: 0.0,
            stuck: [false; N_WHEELS],
            silent_after: None,
            silent_axes: [true; N_WHEELS],
            unplug_after: None,
            replug_after_ms: 500.0,
        }
    }
}

impl SimFaults {
    /// Checks every value against the range of its field doc; the error names the key
    /// (relative to `[wheels.sim]`) and the value.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let p = Range::closed(0.0, 1.0);
        p.check("drop_rate", self.drop_rate)?;
        p.check("corrupt_rate", self.corrupt_rate)?;
        Range::closed(0.0, 1e4)
            .unit("ms")
            .check("delay_ms", self.delay_ms)?;
        Range::closed(0.0, 6e4)
            .unit("ms")
            .check("replug_after_ms", self.replug_after_ms)?;
        if self.silent_after.is_some() && !self.silent_axes.iter().any(|&b| b) {
            return Err(InvalidValue::relation(
                "silent_axes",
                Value::Text("[false, false, false]"),
                "naming at least one wheel when silent_after is set",
            ));
        }
        Ok(())
    }

    /// The `wheel-sim` command-line flags of these faults.
    pub fn args(&self) -> Vec<String> {
        let mut a = vec!["--seed".to_string(), self.seed.to_string()];
        let mut push = |k: &str, v: String| {
            a.push(k.to_string());
            a.push(v);
        };
        if self.drop_rate > 0.0 {
            push("--drop-rate", self.drop_rate.to_string());
        }
        if self.corrupt_rate > 0.0 {
            push("--corrupt-rate", self.corrupt_rate.to_string());
        }
        if self.delay_ms > 0.0 {
            push("--delay-ms", self.delay_ms.to_string());
        }
        for (i, &s) in self.stuck.iter().enumerate() {
            if s {
                push("--stuck", i.to_string());
            }
        }
        if let Some(n) = self.silent_after {
            push("--silent-after", n.to_string());
            if !self.silent_axes.iter().all(|&b| b) {
                for (i, &s) in self.silent_axes.iter().enumerate() {
                    if s {
                        push("--silent-axis", i.to_string());
                    }
                }
            }
        }
        if let Some(n) = self.unplug_after {
            push("--unplug-after", n.to_string());
            push("--replug-after", self.replug_after_ms.to_string());
        }
        a
    }
}

#[cfg(test)]
mod fault_args_tests {
    use super::*;

    #[test]
    fn default_faults_give_only_the_seed_and_every_fault_maps_onto_its_flag() {
        assert_eq!(SimFaults::default().args(), ["--seed", "1"]);
        let f = SimFaults {
            seed: 7,
            corrupt_rate: 0.02,
            stuck: [false, true, false],
            silent_after: Some(40),
            silent_axes: [false, false, true],
            unplug_after: Some(10),
            replug_after_ms: 250.0,
            ..SimFaults::default()
        };
        assert_eq!(
            f.args().join(" "),
            "--seed 7 --corrupt-rate 0.02 --stuck 1 --silent-after 40 --silent-axis 2 \
             --unplug-after 10 --replug-after 250"
        );
        assert!(f.validate().is_ok());
        let bad = SimFaults {
            drop_rate: 1.5,
            ..SimFaults::default()
        };
        assert_eq!(
            bad.validate().unwrap_err().to_string(),
            "drop_rate = 1.5: must be in [0, 1]"
        );
    }
}
