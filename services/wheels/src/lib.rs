//! Reaction-wheel models of the rig: the paper's `ideal` actuator (per-axis torque
//! saturation, eq. 41, no wheel dynamics) and a `realistic` HR16-class assembly of three
//! wheels along the body axes (speed, momentum, limits, friction, quantization, dead time,
//! lag, over-speed fault).
//!
//! The models are deterministic, allocation-free [`WheelModel::step`]s over plain data; no
//! IPC, no clock, no I/O.
//!
//! ## Hardware wheels
//! The same step can drive real wheels over a serial line (issue 7):
//! [`protocol`] (pure: SLIP framing, CRC-16/IBM-SDLC, NSP-style addressed frames, fixed-point
//! payloads), [`serial`] (a tty in termios raw mode), [`driver`] ([`driver::SerialWheels`],
//! the backend of the `wheels` process for `[wheels] backend = "serial"`, with `--device`),
//! [`sim`] (the wheel side of the protocol over [`RealisticWheels`]) and [`pty`] (a
//! pseudo-terminal for the `wheel-sim` binary).
//!
//! ## Sign convention
//! The request is the torque the attitude controller wants **on the body** (body axes, N m).
//! Wheel `i` spins about body axis `i`; its speed `Ω_i` is relative to the body and its
//! momentum is `h_i = J_s Ω_i` (body axes). The motor applies `u_i` to the wheel and `−u_i` to
//! the body; bearing friction applies `f_i` to the wheel and `−f_i` to the body. Hence the
//! torque on the body is `−ḣ_w` (`h_w = (h_1, h_2, h_3)`), and a wheel answers a body-torque
//! request `M` with the motor command `u = −M`. The plant couples the wheels into eq. 40 as
//! `I ω̇ + ω×(I ω + h_w) = −ḣ_w + M_e` (`docs/plant-models.md`), reading both
//! [`WheelOutput::torque_b_nm`] (= `−Δh_w/Δt` over the step, exactly) and
//! [`WheelOutput::wheel_momentum_nms`].
//!
//! ## I/O of the wheel service (one call of [`WheelModel::step`] per tick)
//! | direction | data | unit, frame |
//! |---|---|---|
//! | in | `dt_s` — length of the step the request is held for (zero-order hold) | s |
//! | in | `torque_request_b_nm` (from `attitude/torque_cmd`) | N m, body axes |
//! | out | [`WheelOutput`] (to `wheels/telemetry`) | see its fields |
//!
//! ## Models
//! - [`IdealWheels`]: `M = sat_M̄(M̃)` per axis (eq. 41, `M̄ = 0.5 N m`), `h_w = 0`. The
//!   paper's (and the default) model.
//! - [`RealisticWheels`]: see its documentation for the command path and the defaults.
//!
//! ```
//! use wheels::{WheelModel, Wheels, WheelsConfig};
//! let mut w = Wheels::new(&WheelsConfig::default()).unwrap(); // ideal, 0.5 N m
//! let out = w.step(1.0, [0.2, -0.9, 0.0]);
//! assert_eq!(out.torque_b_nm, [0.2, -0.5, 0.0]);
//! assert_eq!(out.saturated_mask, 0b010);
//! ```
#![deny(missing_docs)]

mod ideal;
mod realistic;

pub mod driver;
pub mod protocol;
pub mod pty;
pub mod serial;
pub mod sim;

pub use ideal::{IdealConfig, IdealWheels};
pub use realistic::{RealisticConfig, RealisticSnapshot, RealisticWheels, DELAY_CAPACITY};

use ipc_types::range::{InvalidValue, Range};
use serde::{Deserialize, Serialize};

/// Number of wheels (one per body axis).
pub const N_WHEELS: usize = 3;

/// Fault bit: wheel `i` over-speed, latched until [`WheelModel::clear_faults`]
/// (`FAULT_OVERSPEED[i]`).
pub const FAULT_OVERSPEED: [u32; N_WHEELS] = [1 << 0, 1 << 1, 1 << 2];
/// Fault bit (this step only): a non-finite request component was replaced by zero.
pub const FAULT_INVALID_COMMAND: u32 = 1 << 8;
/// Fault bit (this step only): `dt_s` was not finite and positive; nothing was integrated.
pub const FAULT_INVALID_STEP: u32 = 1 << 9;
/// Fault bit (this step only): the dead-time line was full and a command was applied early
/// (more than [`DELAY_CAPACITY`] commands within one dead time).
pub const FAULT_DELAY_OVERFLOW: u32 = 1 << 10;
/// Fault bit (hardware backend, this step): wheel `i` did not confirm this tick's set-point
/// (no valid reply within the retries, a NACK, or telemetry showing an older set-point); its
/// torque is reported as 0 (`FAULT_NO_REPLY[i]`). See [`driver`].
pub const FAULT_NO_REPLY: [u32; N_WHEELS] = [1 << 12, 1 << 13, 1 << 14];
/// Fault bit (hardware backend, this step): with [`FAULT_NO_REPLY`], replies of wheel `i`
/// failed the CRC or the framing (`FAULT_CRC[i]`). A corrupted reply recovered by a retry is
/// only counted.
pub const FAULT_CRC: [u32; N_WHEELS] = [1 << 16, 1 << 17, 1 << 18];
/// Fault bit: wheel `i` reports a stall — its rotor does not turn under motor torque
/// (`FAULT_STUCK[i]`).
pub const FAULT_STUCK: [u32; N_WHEELS] = [1 << 20, 1 << 21, 1 << 22];
/// Fault bit (hardware backend, this step): the serial device is gone; the wheels' torque is
/// reported as 0 and their speeds as last known.
pub const FAULT_DRIVER_OFFLINE: u32 = 1 << 24;

/// Limit flag: the torque clip at `u_max` acted.
pub const LIMIT_CLIP: u8 = 1 << 0;
/// Limit flag: a command below `u_min` was zeroed (deadband).
pub const LIMIT_DEADBAND: u8 = 1 << 1;
/// Limit flag: the power limit acted.
pub const LIMIT_POWER: u8 = 1 << 2;
/// Limit flag: the speed cut acted (torque that would spin the wheel beyond `Ω_max`).
pub const LIMIT_SPEED: u8 = 1 << 3;
/// Limit flag: the motor was disabled by a latched fault.
pub const LIMIT_FAULT: u8 = 1 << 4;

/// Errors of this crate (configuration only; the per-tick path is infallible).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WheelsError {
    /// A configuration value is outside its range (the key is a dotted path inside
    /// `[wheels]`, e.g. `realistic.max_torque_nm`).
    #[error("wheels config: {0}")]
    InvalidConfig(InvalidValue),
    /// A checkpoint does not fit the configuration (what differs).
    #[error("wheels checkpoint: {0}")]
    Checkpoint(&'static str),
}

impl From<InvalidValue> for WheelsError {
    fn from(e: InvalidValue) -> Self {
        WheelsError::InvalidConfig(e)
    }
}

/// Telemetry of one step (what goes to `wheels/telemetry`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelOutput {
    /// [N m] body axes — torque applied to the body, averaged over the step. For the
    /// realistic model it is exactly `−(h_w(t+dt) − h_w(t))/dt`.
    pub torque_b_nm: [f64; N_WHEELS],
    /// [rad/s] wheel speeds relative to the body at the end of the step (0 for `ideal`).
    pub wheel_speed_rad_s: [f64; N_WHEELS],
    /// [N m s] body axes — wheel momenta `J_s Ω` at the end of the step (0 for `ideal`).
    pub wheel_momentum_nms: [f64; N_WHEELS],
    /// [N m] motor torque applied to each wheel about its spin axis, averaged over the step
    /// (0 for `ideal`).
    pub motor_torque_nm: [f64; N_WHEELS],
    /// [N m] friction torque acting on each wheel about its spin axis (opposes the wheel's
    /// rotation), averaged over the step (0 for `ideal`).
    pub friction_nm: [f64; N_WHEELS],
    /// Bit `i`: the torque of wheel/axis `i` was reduced by the clip, the power limit or the
    /// speed cut during the step.
    pub saturated_mask: u8,
    /// Per wheel, the `LIMIT_*` flags that acted during the step.
    pub limit_flags: [u8; N_WHEELS],
    /// `FAULT_*` bits: latched faults plus this step's transient ones.
    pub fault_bits: u32,
}

/// A wheel-assembly model: one `step` per tick with the request held over `dt_s`.
pub trait WheelModel {
    /// Advances the model by `dt_s` [s] with the body-torque request `torque_request_b_nm`
    /// [N m, body axes] held constant. Allocation-free.
    fn step(&mut self, dt_s: f64, torque_request_b_nm: [f64; N_WHEELS]) -> WheelOutput;
    /// The "clear fault" command: unlatches every latched fault. A condition still present is
    /// detected again (and latched again) by the next step.
    fn clear_faults(&mut self);
    /// Returns to the initial state of the configuration (speeds, lag, dead-time line, faults).
    fn reset(&mut self);
    /// [N m s] body axes — current wheel momenta.
    fn wheel_momentum_nms(&self) -> [f64; N_WHEELS];
    /// Per wheel, a factor `k` on the friction law from the next step on (1: as
    /// configured); the scripted `friction` wheel fault. [`RealisticWheels`] scales its
    /// law; [`driver::SerialWheels`] sends the factor to the wheels (SIM-FAULT, which
    /// `wheel-sim` applies to its realistic model); the ideal model ignores it (a friction
    /// fault on it is refused at load).
    fn set_friction_scale(&mut self, _scale: [f64; N_WHEELS]) {}
    /// Per wheel, the scripted `stuck` and `no_reply` faults in force, from the next step on,
    /// for a model that has a fault injector of its own: [`driver::SerialWheels`] sends them
    /// to the wheels (SIM-FAULT, which `wheel-sim` acts out) and returns `true`. The default
    /// returns `false`: the caller then acts them out on the model's input and output (the
    /// wheels role does so for the emulators). Called every tick; allocation-free.
    fn inject_faults(&mut self, _stuck: [bool; N_WHEELS], _no_reply: [bool; N_WHEELS]) -> bool {
        false
    }
    /// Bus counters and latencies when the wheels are hardware behind a serial driver
    /// (`None` for a model stepped in process). Not for the per-tick path (it allocates).
    fn serial_stats(&self) -> Option<driver::SerialStats> {
        None
    }
    /// Hardware behind a serial driver: the bus fault once the device has been gone for
    /// longer than the configuration tolerates (`None` for a model stepped in process, and
    /// before). Called only on ticks that carry [`FAULT_DRIVER_OFFLINE`].
    fn bus_fault(&self) -> Option<driver::BusFault> {
        None
    }
}

/// Which model the scenario selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WheelModelKind {
    /// The paper's per-axis saturation, no momentum (default).
    #[default]
    Ideal,
    /// Three HR16-class wheels along the body axes.
    Realistic,
}

/// Where the wheel process gets its wheels from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WheelBackend {
    /// The model named by `model`, stepped in the wheel process (default).
    #[default]
    Emulator,
    /// Hardware wheels on a serial line ([`driver::SerialWheels`], settings in
    /// `[wheels.serial]`); `model` then describes the simulated wheel of `wheel-sim` and the
    /// in-process reference.
    Serial,
}

/// Configuration of the wheel assembly (scenario section `[wheels]`, with sub-sections
/// `[wheels.ideal]` and `[wheels.realistic]`, only the one named by `model` is used, and
/// `[wheels.serial]`, used with `backend = "serial"`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WheelsConfig {
    /// `"ideal"` (default, the paper's) or `"realistic"`.
    pub model: WheelModelKind,
    /// Parameters of the ideal model.
    pub ideal: IdealConfig,
    /// Parameters of the realistic model.
    pub realistic: RealisticConfig,
    /// `"emulator"` (default) or `"serial"`. An in-process run always steps the model.
    pub backend: WheelBackend,
    /// Settings of the serial backend (the device and baud rate are command-line arguments
    /// of the wheel process).
    pub serial: driver::SerialConfig,
    /// Faults injected into the `wheel-sim` that `rig run` starts for `backend = "serial"`.
    pub sim: sim::SimFaults,
}

impl WheelsConfig {
    /// Checks every parameter of every sub-section (the model not selected and the serial
    /// backend's included: a scenario file is checked whole).
    pub fn validate(&self) -> Result<(), WheelsError> {
        self.ideal.validate()?;
        self.realistic.validate()?;
        self.serial.validate()?;
        self.sim.validate().map_err(|e| e.within("sim"))?;
        Ok(())
    }
}

/// The model selected by a [`WheelsConfig`].
// The realistic variant carries its fixed-size dead-time line (about 2 KB) inline on purpose:
// no heap, and the enum is built once per run.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Wheels {
    /// See [`IdealWheels`].
    Ideal(IdealWheels),
    /// See [`RealisticWheels`].
    Realistic(RealisticWheels),
}

impl Wheels {
    /// Builds the model named by `config.model` after validating its parameters.
    pub fn new(config: &WheelsConfig) -> Result<Self, WheelsError> {
        Ok(match config.model {
            WheelModelKind::Ideal => Wheels::Ideal(IdealWheels::new(config.ideal)?),
            WheelModelKind::Realistic => Wheels::Realistic(RealisticWheels::new(config.realistic)?),
        })
    }
}

/// Checkpoint of a [`Wheels`] model (serde).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum WheelsSnapshot {
    /// The ideal model has no state.
    Ideal,
    /// The realistic model's state.
    Realistic(RealisticSnapshot),
}

impl Wheels {
    /// The model's evolving state.
    pub fn save(&self) -> WheelsSnapshot {
        match self {
            Wheels::Ideal(_) => WheelsSnapshot::Ideal,
            Wheels::Realistic(w) => WheelsSnapshot::Realistic(w.save()),
        }
    }

    /// Rebuilds the model of `config` from a snapshot of the same kind.
    pub fn restore(config: &WheelsConfig, snap: &WheelsSnapshot) -> Result<Self, WheelsError> {
        match (config.model, snap) {
            (WheelModelKind::Ideal, WheelsSnapshot::Ideal) => Wheels::new(config),
            (WheelModelKind::Realistic, WheelsSnapshot::Realistic(st)) => Ok(Wheels::Realistic(
                RealisticWheels::restore(config.realistic, st)?,
            )),
            _ => Err(WheelsError::Checkpoint(
                "the checkpoint was written with another wheel model",
            )),
        }
    }
}

impl WheelModel for Wheels {
    fn step(&mut self, dt_s: f64, torque_request_b_nm: [f64; N_WHEELS]) -> WheelOutput {
        match self {
            Wheels::Ideal(w) => w.step(dt_s, torque_request_b_nm),
            Wheels::Realistic(w) => w.step(dt_s, torque_request_b_nm),
        }
    }

    fn clear_faults(&mut self) {
        match self {
            Wheels::Ideal(w) => w.clear_faults(),
            Wheels::Realistic(w) => w.clear_faults(),
        }
    }

    fn reset(&mut self) {
        match self {
            Wheels::Ideal(w) => w.reset(),
            Wheels::Realistic(w) => w.reset(),
        }
    }

    fn wheel_momentum_nms(&self) -> [f64; N_WHEELS] {
        match self {
            Wheels::Ideal(w) => w.wheel_momentum_nms(),
            Wheels::Realistic(w) => w.wheel_momentum_nms(),
        }
    }

    fn set_friction_scale(&mut self, scale: [f64; N_WHEELS]) {
        if let Wheels::Realistic(w) = self {
            w.set_friction_scale(scale);
        }
    }
}

/// Validation helper: finite and `> 0` (a parameter without a physical cap of its own).
fn check_positive(name: &'static str, value: f64) -> Result<(), WheelsError> {
    Ok(Range::open_closed(0.0, f64::MAX).check(name, value)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_selects_the_model_and_rejects_unknown_keys() {
        let cfg: WheelsConfig = toml::from_str(
            "model = \"realistic\"\n[realistic]\nmax_torque_nm = 0.1\ndead_time_s = 0.002\n",
        )
        .unwrap();
        assert_eq!(cfg.model, WheelModelKind::Realistic);
        assert_eq!(cfg.realistic.max_torque_nm, 0.1);
        assert_eq!(cfg.realistic.dead_time_s, 0.002);
        assert_eq!(
            cfg.realistic.coulomb_friction_nm,
            RealisticConfig::default().coulomb_friction_nm
        );
        assert!(matches!(Wheels::new(&cfg).unwrap(), Wheels::Realistic(_)));
        // Default: the paper's ideal model.
        let cfg: WheelsConfig = toml::from_str("").unwrap();
        assert_eq!(cfg, WheelsConfig::default());
        assert!(matches!(Wheels::new(&cfg).unwrap(), Wheels::Ideal(_)));
        assert_eq!(cfg.ideal.max_torque_nm, 0.5);
        // Unknown keys and unknown models are refused, at every level.
        assert!(toml::from_str::<WheelsConfig>("modle = \"ideal\"").is_err());
        assert!(toml::from_str::<WheelsConfig>("model = \"perfect\"").is_err());
        assert!(toml::from_str::<WheelsConfig>("[ideal]\nmax_torque = 0.5").is_err());
        assert!(toml::from_str::<WheelsConfig>("[realistic]\nu_max = 0.5").is_err());
        // The serial backend's section (defaults: emulator backend, 10 ms timeout, 1 retry).
        assert_eq!(cfg.backend, WheelBackend::Emulator);
        let cfg: WheelsConfig = toml::from_str(
            "model = \"realistic\"\nbackend = \"serial\"\n[serial]\nreply_timeout_s = 0.02\n",
        )
        .unwrap();
        assert_eq!(cfg.backend, WheelBackend::Serial);
        assert_eq!(cfg.serial.reply_timeout_s, 0.02);
        assert_eq!(cfg.serial.retries, 1);
        assert!(toml::from_str::<WheelsConfig>("[serial]\ntimeout_s = 0.02").is_err());
        let mut bad = cfg;
        bad.serial.reply_timeout_s = 0.0;
        assert!(bad.validate().is_err());
    }

    #[test]
    fn invalid_parameters_are_reported_by_name() {
        let mut cfg = WheelsConfig {
            model: WheelModelKind::Realistic,
            ..WheelsConfig::default()
        };
        cfg.realistic.max_speed_rad_s = -1.0;
        match Wheels::new(&cfg) {
            Err(WheelsError::InvalidConfig(e)) => {
                assert_eq!(e.key(), "realistic.max_speed_rad_s")
            }
            other => panic!("unexpected {other:?}"),
        }
        let mut cfg = WheelsConfig::default();
        cfg.ideal.max_torque_nm = f64::NAN;
        assert!(Wheels::new(&cfg).is_err());
    }
}
