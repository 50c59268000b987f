//! The wheels role: a wheel assembly ([`wheels::WheelModel`]: the emulator, or the serial
//! driver of real wheels) behind the wire. Per tick: torque(k), the command in force (step
//! length), `step(max(dt_k, 1e-9), torque)`, telemetry(k).
//!
//! Scripted wheel faults (`wheel_fault`): `friction` goes to the model through
//! [`WheelModel::set_friction_scale`] (the realistic emulator scales its law, the serial
//! backend sends it to `wheel-sim`; refused at load for the ideal model). `stuck` and
//! `no_reply` go to the model's own fault injector where it has one
//! ([`WheelModel::inject_faults`]: the serial backend, through `wheel-sim`'s SIM-FAULT), and
//! are acted out here otherwise, on the emulator's request and telemetry.
//!
//! [`FaultLog`] wraps the model of the `wheels` process: it names each per-wheel fault
//! transition and, when the role ends, writes the serial backend's counters and latencies
//! with those transitions to `RUN_DIR/wheels-serial.json` (a faulted or stopped run too).

use ipc_types::{wheel_fault, GuidanceCommand, Topic, TorqueCommand, WheelTelemetry};
use node::role::{CommandUse, Role, Tick};
use node::NodeError;

use crate::events::{Timeline, WheelFault};
use wheels::{
    WheelModel, WheelOutput, FAULT_CRC, FAULT_DRIVER_OFFLINE, FAULT_NO_REPLY, FAULT_OVERSPEED,
    FAULT_STUCK,
};

/// Maps the model's (or driver's) per-wheel fault bits onto the wire's per-assembly bits.
pub fn wire_fault(bits: u32) -> u32 {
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

/// The wheels role over a model `M`, with the scenario's scripted wheel faults
/// ([`crate::events`]: `wheel_fault`, from the bits of `TorqueCommand::events`).
pub struct WheelsRole<M: WheelModel> {
    model: M,
    timeline: Timeline,
    /// Per axis, the request of the last tick without a fault (what a wheel that stops
    /// answering keeps applying).
    last_request: [f64; 3],
    /// Per axis, the speed \[rad/s\] and momentum \[N m s\] the telemetry showed before it
    /// seized (a stuck wheel's frozen values).
    last_out: ([f64; 3], [f64; 3]),
    frozen: [Option<(f64, f64)>; 3],
    /// Per axis, the friction factor in force (`friction` faults; 1 without).
    friction: [f64; 3],
    /// The event bits of the last torque command.
    last_events: u64,
}

impl<M: WheelModel> WheelsRole<M> {
    /// The role over `model`, with the wheel faults of `timeline`.
    pub fn new(model: M, timeline: Timeline) -> Self {
        Self {
            model,
            timeline,
            last_request: [0.0; 3],
            last_out: ([0.0; 3], [0.0; 3]),
            frozen: [None; 3],
            friction: [1.0; 3],
            last_events: 0,
        }
    }
    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }
}

impl<M: WheelModel> Role for WheelsRole<M> {
    const ID: ipc_types::Role = ipc_types::Role::Wheels;
    const INPUT_TOPIC: Topic = Topic::TorqueCommand;
    const OUTPUT_TOPIC: Topic = Topic::WheelTelemetry;
    const COMMAND: CommandUse = CommandUse::InForce;
    type Input = TorqueCommand;
    type Output = WheelTelemetry;

    fn input_delay_ns(&self, q: &TorqueCommand) -> u64 {
        self.timeline.link_delay_ns(q.events, Self::ID)
    }

    /// The wait for torque(k) after a torque whose events hold a `role_restart` (active on
    /// the tick before the sampling tick, so the wheels know before the chain stalls).
    fn awaits_restart(&self, q: Option<&TorqueCommand>) -> bool {
        let events = q.map_or(self.last_events, |q| q.events);
        events != 0 && self.timeline.restart_at_hand(events)
    }

    fn step(
        &mut self,
        t: &Tick,
        q: &TorqueCommand,
        _cmd: Option<&GuidanceCommand>,
        tm: &mut WheelTelemetry,
    ) -> Result<bool, NodeError> {
        crate::events::kill_if_scripted(&self.timeline, q.events, Self::ID);
        self.last_events = q.events;
        let faults = if q.events != 0 {
            self.timeline.wheel_faults(q.events)
        } else {
            [None; 3]
        };
        let mut request = q.torque_b_nm;
        let mut friction = [1.0; 3];
        let (mut stuck, mut no_reply) = ([false; 3], [false; 3]);
        for (a, f) in faults.iter().enumerate() {
            match f {
                Some(WheelFault::Friction(k)) => friction[a] = *k,
                Some(WheelFault::Stuck) => stuck[a] = true,
                Some(WheelFault::NoReply) => no_reply[a] = true,
                None => {}
            }
        }
        // A model with a fault injector of its own (the serial wheels) acts them out on
        // the hardware; for the emulators they are acted out here, around the model.
        let injected = self.model.inject_faults(stuck, no_reply);
        let emulated = |f: &Option<WheelFault>| match f {
            Some(WheelFault::Stuck | WheelFault::NoReply) if injected => None,
            f => *f,
        };
        for (a, f) in faults.iter().enumerate() {
            match emulated(f) {
                Some(WheelFault::NoReply) => request[a] = self.last_request[a],
                Some(WheelFault::Stuck) => request[a] = 0.0,
                Some(WheelFault::Friction(_)) | None => self.last_request[a] = request[a],
            }
        }
        if friction != self.friction {
            self.model.set_friction_scale(friction);
            self.friction = friction;
        }
        let w: WheelOutput = self.model.step(t.step_s.max(1e-9), request);
        // A bus gone for longer than the scenario tolerates ends the run as a fault.
        if w.fault_bits & FAULT_DRIVER_OFFLINE != 0 {
            if let Some(f) = self.model.bus_fault() {
                return Err(NodeError::Device(f.to_string()));
            }
        }
        tm.torque_b_nm = w.torque_b_nm;
        tm.wheel_speed_rad_s = w.wheel_speed_rad_s;
        tm.wheel_momentum_nms = w.wheel_momentum_nms;
        tm.friction_nm = w.friction_nm;
        tm.cmd_tick = t.tick;
        tm.fault = wire_fault(w.fault_bits);
        tm.saturated = w.saturated_mask & ipc_types::SATURATED_AXES_MASK;
        for (a, f) in faults.iter().enumerate() {
            match emulated(f) {
                Some(WheelFault::Stuck) => {
                    // Seized at the speed it had: no torque on the body, momentum frozen.
                    let (speed, h) =
                        *self.frozen[a].get_or_insert((self.last_out.0[a], self.last_out.1[a]));
                    tm.torque_b_nm[a] = 0.0;
                    tm.friction_nm[a] = 0.0;
                    tm.wheel_speed_rad_s[a] = speed;
                    tm.wheel_momentum_nms[a] = h;
                    tm.fault |= wheel_fault::STUCK;
                }
                Some(WheelFault::NoReply) => {
                    self.frozen[a] = None;
                    tm.fault |= wheel_fault::NO_REPLY;
                }
                // A worn bearing is not a fault the wheel reports: only its friction shows it.
                Some(WheelFault::Friction(_)) | None => self.frozen[a] = None,
            }
        }
        self.last_out = (tm.wheel_speed_rad_s, tm.wheel_momentum_nms);
        Ok(true)
    }
}

/// File of the serial backend's counters and latencies in the run folder (read by `rig run`).
pub const SERIAL_STATS_FILE: &str = "wheels-serial.json";

/// Most fault transitions kept for the report (later ones are counted only).
pub const MAX_FAULT_EVENTS: usize = 256;

/// A per-wheel fault bit that came or went.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct FaultEvent {
    /// Step (tick of this run) at which the bit changed.
    pub step: u64,
    /// Wheel: `x`, `y`, `z`, or `all` for the driver's offline bit.
    pub wheel: &'static str,
    /// `over_speed`, `no_reply`, `crc`, `stuck` or `driver_offline`.
    pub fault: &'static str,
    /// True when the fault appeared, false when it cleared.
    pub on: bool,
}

/// A wheel model that logs its fault transitions and, when dropped, writes the serial
/// statistics (see the [module docs](self)).
pub struct FaultLog {
    inner: Box<dyn WheelModel>,
    path: std::path::PathBuf,
    steps: u64,
    prev_bits: u32,
    events: Vec<FaultEvent>,
}

impl FaultLog {
    /// Wraps `inner`; the statistics go to `path` when dropped.
    pub fn new(inner: Box<dyn WheelModel>, path: std::path::PathBuf) -> Self {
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
            tracing::warn!(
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
            let on = bits & FAULT_DRIVER_OFFLINE != 0;
            push("all", "driver_offline", on, self.steps);
        }
        self.prev_bits = bits;
    }
}

impl WheelModel for FaultLog {
    fn step(&mut self, dt_s: f64, torque_request_b_nm: [f64; 3]) -> WheelOutput {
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
    fn set_friction_scale(&mut self, scale: [f64; 3]) {
        self.inner.set_friction_scale(scale);
    }
    fn inject_faults(&mut self, stuck: [bool; 3], no_reply: [bool; 3]) -> bool {
        self.inner.inject_faults(stuck, no_reply)
    }
    fn serial_stats(&self) -> Option<wheels::driver::SerialStats> {
        self.inner.serial_stats()
    }
    fn bus_fault(&self) -> Option<wheels::driver::BusFault> {
        self.inner.bus_fault()
    }
}

impl Drop for FaultLog {
    fn drop(&mut self) {
        let Some(stats) = self.inner.serial_stats() else {
            return;
        };
        let mut v = match serde_json::to_value(&stats) {
            Ok(v) => v,
            Err(e) => return tracing::error!("wheels: serial statistics: {e}"),
        };
        if let Some(o) = v.as_object_mut() {
            o.insert(
                "fault_events".into(),
                serde_json::to_value(&self.events).unwrap_or_default(),
            );
        }
        let text = match serde_json::to_string_pretty(&v) {
            Ok(t) => t,
            Err(e) => return tracing::error!("wheels: serial statistics: {e}"),
        };
        if let Err(e) = std::fs::write(&self.path, text) {
            tracing::error!("wheels: {}: {e}", self.path.display());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::EventSpec;
    use wheels::{RealisticConfig, WheelModelKind, Wheels, WheelsConfig};

    /// A realistic assembly with Coulomb friction only, every wheel spinning at 100 rad/s.
    fn coulomb_only() -> Wheels {
        Wheels::new(&WheelsConfig {
            model: WheelModelKind::Realistic,
            realistic: RealisticConfig {
                coulomb_friction_nm: 5e-4,
                static_friction_nm: 5e-4,
                viscous_friction_nm_s: 0.0,
                min_torque_nm: 0.0,
                torque_lsb_nm: 0.0,
                dead_time_s: 0.0,
                lag_time_constant_s: 0.0,
                initial_speed_rad_s: [100.0; 3],
                ..RealisticConfig::default()
            },
            ..WheelsConfig::default()
        })
        .unwrap()
    }

    #[test]
    fn a_friction_fault_scales_the_wheels_friction_torque_by_k() {
        // Truth: with Coulomb friction only and the wheel turning one way, the friction over
        // a step is −sgn(Ω) F_c (the model's law); a `friction` fault on y with factor 3 makes
        // it −3 F_c on y from the event's first tick on and back to −F_c after it, x and z
        // untouched (bit for bit the run without the event).
        let ev = EventSpec {
            at_tick: Some(5),
            duration_s: Some(5.0),
            action: "wheel_fault".into(),
            axis: Some("y".into()),
            fault: Some("friction".into()),
            factor: Some(3.0),
            ..EventSpec::default()
        };
        let timeline = Timeline::new(&[ev]).unwrap();
        let mut faulted = WheelsRole::new(coulomb_only(), timeline);
        let mut plain = WheelsRole::new(coulomb_only(), Timeline::default());
        let dt = 1.0;
        for k in 0..15u64 {
            let active = (5..10).contains(&k);
            let q = TorqueCommand {
                torque_b_nm: [1e-3, -2e-3, 5e-4],
                events: u64::from(active),
                ..TorqueCommand::default()
            };
            let t = Tick::new(k, k as f64 * dt, dt, 100, None);
            let (mut a, mut b) = (WheelTelemetry::default(), WheelTelemetry::default());
            faulted.step(&t, &q, None, &mut a).unwrap();
            plain.step(&t, &q, None, &mut b).unwrap();
            let k_y = if active { 3.0 } else { 1.0 };
            let want = -k_y * 5e-4;
            assert!(
                (a.friction_nm[1] - want).abs() <= 1e-12,
                "tick {k}: friction y {} N m, want {want}",
                a.friction_nm[1]
            );
            assert!((b.friction_nm[1] + 5e-4).abs() <= 1e-12);
            assert_eq!(a.fault, 0, "a friction change is not a reported fault");
            for i in [0, 2] {
                assert_eq!(a.friction_nm[i].to_bits(), b.friction_nm[i].to_bits());
                assert_eq!(a.torque_b_nm[i].to_bits(), b.torque_b_nm[i].to_bits());
            }
        }
    }
}
