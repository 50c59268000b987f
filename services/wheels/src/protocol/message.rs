//! Requests and replies of the wheel protocol, with their big-endian fixed-point payloads.
//!
//! # Commands (this rig's code assignment, in the NSP shape)
//! | code | command | request data | reply data (ACK) |
//! |---|---|---|---|
//! | 0x00 | PING | — | `version: u8` ([`PROTOCOL_VERSION`]) |
//! | 0x07 | APP-TELEMETRY | `block: u8` ([`BLOCK_STANDARD`]) | `block: u8`, then the block (standard: 24 bytes, below) |
//! | 0x08 | APP-COMMAND | `mode: u8, value: i32, hold_us: u32, seq: u16` (11 bytes) | `seq: u16` (the set-point taken) |
//! | 0x09 | CLEAR-FAULT | — | — |
//! | 0x1E | SIM-FAULT (test equipment: the simulator's fault injection) | `kind: u8, value: u32` (5 bytes) | the same 5 bytes (what the simulator applied) |
//!
//! SIM-FAULT is not a wheel command: it is how the rig reaches the fault injector of the
//! simulated wheels (`wheel-sim`) during a run, over the same bus and in the same tick
//! order as the set-points ([`SimFault`]). Kinds:
//! - [`SIM_FAULT_FRICTION`] (1): the wheel's friction law × `value` / [`FRICTION_SCALE_UNITS`]
//!   from its next set-point on (`value` in 1e-6, 0 … 100 000 000, i.e. a factor k in
//!   [0, 100]; 1 000 000 puts the law back);
//! - [`SIM_FAULT_STUCK`] (2): `value` 1 seizes the rotor at the speed it has, from the next
//!   set-point on; 0 frees it;
//! - [`SIM_FAULT_NO_REPLY`] (3): `value` 1 makes the wheel stop answering every command but
//!   SIM-FAULT, while it keeps running the last set-point it took; 0 makes it answer again.
//!
//! Any other kind or value is refused. A flight wheel does not know the code and NACKs it
//! (unknown command).
//!
//! A NACK (ACK bit clear) carries one [`NackReason`] byte.
//!
//! # Fixed point (all multi-byte fields big-endian, two's complement)
//! | quantity | type | LSB | range |
//! |---|---|---|---|
//! | wheel speed (relative to the body, about the spin axis) | `i32` | 1e-4 rad/s ([`SPEED_UNITS_PER_RAD_S`]) | ±214 748 rad/s |
//! | wheel momentum `J_s Ω` | `i32` | 1e-6 N m s ([`MOMENTUM_UNITS_PER_NMS`]) | ±2147 N m s |
//! | motor torque, friction torque, torque set-point (on the wheel, about its axis) | `i32` | 1e-7 N m ([`TORQUE_UNITS_PER_NM`]) | ±214.7 N m |
//! | temperature | `i16` | 0.01 °C ([`TEMPERATURE_UNITS_PER_DEG_C`]) | ±327 °C |
//! | set-point hold time | `u32` | 1 µs ([`HOLD_UNITS_PER_S`]) | 0 … 4295 s |
//!
//! SI values are converted by rounding to the nearest LSB (half away from zero) and saturating
//! at the type's range ([`to_fixed`]); back by one division by the power of ten
//! ([`from_fixed`]), so a value that is a whole number of LSBs (e.g. a hold time of 0.1 s =
//! 100 000 µs) comes back as the same `f64` as the decimal literal.
//!
//! # The standard telemetry block (24 bytes after the block id)
//! | offset | field | type |
//! |---|---|---|
//! | 0 | mode ([`Mode`]) | `u8` |
//! | 1 | limit flags of the last step (`wheels::LIMIT_*` bit layout) | `u8` |
//! | 2 | wheel fault bits ([`WHEEL_FAULT_OVERSPEED`], [`WHEEL_FAULT_STALL`]) | `u16` |
//! | 4 | speed | `i32` |
//! | 8 | momentum | `i32` |
//! | 12 | motor torque, mean over the last set-point's hold time | `i32` |
//! | 16 | friction torque on the wheel (signed, opposes the rotation), same mean | `i32` |
//! | 20 | temperature | `i16` |
//! | 22 | `seq` of the last set-point applied | `u16` |
//!
//! The torque the wheel put on the body over the last hold time is `−(motor + friction)`
//! (`wheels` crate doc, sign convention).
//!
//! # Set-points
//! `mode` 0 idle (motor off, `value` ignored), 1 torque (`value` = motor torque on the wheel,
//! 1e-7 N m), 2 speed (`value` = wheel speed, 1e-4 rad/s). `hold_us` is how long the set-point
//! is meant to hold (the control period): the pty wheel simulator advances its model by it,
//! a flight wheel would use it as a command watchdog. `seq` makes the command idempotent: a
//! wheel applies a given `seq` once and only acknowledges a repeat (a retry after a lost ACK).

use super::{ctrl_byte, Frame, CTRL_RESERVED, MAX_DATA};

/// Version byte answered to PING.
pub const PROTOCOL_VERSION: u8 = 1;
/// Id of the standard telemetry block.
pub const BLOCK_STANDARD: u8 = 0;
/// Length of the standard block after its id byte.
pub const STANDARD_BLOCK_LEN: usize = 24;
/// Length of an APP-COMMAND request's data.
pub const SET_POINT_LEN: usize = 11;

/// Fixed-point units per rad/s of wheel speed (LSB 1e-4 rad/s).
pub const SPEED_UNITS_PER_RAD_S: f64 = 1e4;
/// Fixed-point units per N m s of wheel momentum (LSB 1e-6 N m s).
pub const MOMENTUM_UNITS_PER_NMS: f64 = 1e6;
/// Fixed-point units per N m of torque (LSB 1e-7 N m).
pub const TORQUE_UNITS_PER_NM: f64 = 1e7;
/// Fixed-point units per °C (LSB 0.01 °C).
pub const TEMPERATURE_UNITS_PER_DEG_C: f64 = 100.0;
/// Fixed-point units per second of hold time (LSB 1 µs).
pub const HOLD_UNITS_PER_S: f64 = 1e6;
/// Fixed-point units per unit of friction factor in SIM-FAULT friction (LSB 1e-6).
pub const FRICTION_SCALE_UNITS: f64 = 1e6;
/// Largest SIM-FAULT friction value (a factor of 100).
pub const FRICTION_SCALE_MAX: u32 = 100_000_000;
/// SIM-FAULT kind: the wheel's friction law × value / [`FRICTION_SCALE_UNITS`].
pub const SIM_FAULT_FRICTION: u8 = 1;
/// SIM-FAULT kind: the rotor seized (value 1) or free (0).
pub const SIM_FAULT_STUCK: u8 = 2;
/// SIM-FAULT kind: the wheel silent but for SIM-FAULT (value 1) or answering (0).
pub const SIM_FAULT_NO_REPLY: u8 = 3;
/// Length of a SIM-FAULT request's (and its ACK's) data.
pub const SIM_FAULT_LEN: usize = 5;

/// Wheel fault bit: over-speed, latched until CLEAR-FAULT (motor disabled meanwhile).
pub const WHEEL_FAULT_OVERSPEED: u16 = 1 << 0;
/// Wheel fault bit (last step): the motor drove the rotor above breakaway torque and the rotor
/// did not turn (seized bearing; the electronics see current but no commutation).
pub const WHEEL_FAULT_STALL: u16 = 1 << 1;

/// SI → fixed point: nearest LSB (half away from zero), saturated to the `i32` range; NaN → 0.
pub fn to_fixed(value: f64, units_per_si: f64) -> i32 {
    let x = (value * units_per_si).round();
    if x.is_nan() {
        0
    } else {
        // `as` saturates at the i32 range for finite and infinite values.
        x as i32
    }
}

/// Fixed point → SI: `raw / units_per_si`.
pub fn from_fixed(raw: i32, units_per_si: f64) -> f64 {
    f64::from(raw) / units_per_si
}

/// Seconds → hold time in µs, rounded and saturated to `u32`; NaN and negative → 0.
pub fn hold_us_of(hold_s: f64) -> u32 {
    let x = (hold_s * HOLD_UNITS_PER_S).round();
    if x.is_nan() {
        0
    } else {
        x as u32
    }
}

/// Command codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Command {
    /// Are you there; answers the protocol version.
    Ping = 0x00,
    /// Read a telemetry block.
    AppTelemetry = 0x07,
    /// Set mode and set-point.
    AppCommand = 0x08,
    /// Clear latched faults.
    ClearFault = 0x09,
    /// The simulator's fault injection (test equipment; module doc).
    SimFault = 0x1E,
}

impl Command {
    /// The 5-bit code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The command of a code, if known.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0x00 => Some(Command::Ping),
            0x07 => Some(Command::AppTelemetry),
            0x08 => Some(Command::AppCommand),
            0x09 => Some(Command::ClearFault),
            0x1E => Some(Command::SimFault),
            _ => None,
        }
    }
}

/// Wheel control modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Mode {
    /// Motor off; the wheel coasts under friction.
    #[default]
    Idle = 0,
    /// Motor torque set-point.
    Torque = 1,
    /// Wheel speed set-point (closed loop in the wheel electronics).
    Speed = 2,
}

impl Mode {
    /// The mode of a wire byte, if known.
    pub fn from_byte(b: u8) -> Option<Self> {
        match b {
            0 => Some(Mode::Idle),
            1 => Some(Mode::Torque),
            2 => Some(Mode::Speed),
            _ => None,
        }
    }
}

/// Why a wheel refused a request (the byte of a NACK).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum NackReason {
    /// Command code not implemented.
    UnknownCommand = 1,
    /// Data length wrong for the command.
    BadLength = 2,
    /// Unknown mode byte.
    BadMode = 3,
    /// Unknown telemetry block.
    UnknownBlock = 4,
    /// Hold time 0 on a set-point.
    BadHold = 5,
    /// Anything else (also an unknown reason byte received).
    Other = 255,
}

impl NackReason {
    /// The reason of a wire byte (unknown bytes → `Other`).
    pub fn from_byte(b: u8) -> Self {
        match b {
            1 => NackReason::UnknownCommand,
            2 => NackReason::BadLength,
            3 => NackReason::BadMode,
            4 => NackReason::UnknownBlock,
            5 => NackReason::BadHold,
            _ => NackReason::Other,
        }
    }
}

/// A frame that is not a valid message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum MessageError {
    /// A request must have the poll bit set.
    #[error("not a request (poll bit clear)")]
    NotARequest,
    /// A reply must have the poll bit clear.
    #[error("not a reply (poll bit set)")]
    NotAReply,
    /// The reserved ctrl bit (or the ACK bit of a request) is set.
    #[error("reserved ctrl bits set ({ctrl:#04x})")]
    ReservedBits {
        /// The ctrl byte.
        ctrl: u8,
    },
    /// Command code not known.
    #[error("unknown command {code:#04x}")]
    UnknownCommand {
        /// The code.
        code: u8,
    },
    /// Data field length wrong for the command.
    #[error("command {code:#04x}: {len} data bytes, expected {expected}")]
    BadLength {
        /// Command code.
        code: u8,
        /// Bytes received.
        len: usize,
        /// Bytes expected.
        expected: usize,
    },
    /// Unknown mode byte.
    #[error("unknown mode {mode}")]
    BadMode {
        /// The byte.
        mode: u8,
    },
    /// Unknown telemetry block.
    #[error("unknown telemetry block {block}")]
    UnknownBlock {
        /// The block id.
        block: u8,
    },
    /// A SIM-FAULT of an unknown kind, or its value out of range.
    #[error("SIM-FAULT kind {kind} value {value}: unknown kind or value out of range")]
    BadSimFault {
        /// The kind byte.
        kind: u8,
        /// The value.
        value: u32,
    },
    /// A set-point with hold time 0.
    #[error("set-point with hold time 0")]
    BadHold,
}

impl MessageError {
    /// The NACK reason a wheel answers to a request with this error.
    pub fn nack_reason(&self) -> NackReason {
        match self {
            MessageError::UnknownCommand { .. } => NackReason::UnknownCommand,
            MessageError::BadLength { .. } => NackReason::BadLength,
            MessageError::BadMode { .. } => NackReason::BadMode,
            MessageError::UnknownBlock { .. } => NackReason::UnknownBlock,
            MessageError::BadHold => NackReason::BadHold,
            _ => NackReason::Other,
        }
    }
}

/// An APP-COMMAND payload: mode, set-point, hold time, sequence number (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SetPoint {
    /// Control mode.
    pub mode: Mode,
    /// Set-point in fixed point: torque 1e-7 N m, speed 1e-4 rad/s, ignored when idle.
    pub value: i32,
    /// \[µs\] how long the set-point holds.
    pub hold_us: u32,
    /// Sequence number (one per control tick; repeats are not re-applied).
    pub seq: u16,
}

impl SetPoint {
    /// Torque mode: `motor_torque_nm` \[N m\] on the wheel (the body gets the opposite), held
    /// `hold_s` \[s\].
    pub fn torque(motor_torque_nm: f64, hold_s: f64, seq: u16) -> Self {
        Self {
            mode: Mode::Torque,
            value: to_fixed(motor_torque_nm, TORQUE_UNITS_PER_NM),
            hold_us: hold_us_of(hold_s),
            seq,
        }
    }

    /// Speed mode: wheel speed `speed_rad_s` \[rad/s\], held `hold_s` \[s\].
    pub fn speed(speed_rad_s: f64, hold_s: f64, seq: u16) -> Self {
        Self {
            mode: Mode::Speed,
            value: to_fixed(speed_rad_s, SPEED_UNITS_PER_RAD_S),
            hold_us: hold_us_of(hold_s),
            seq,
        }
    }

    /// Idle (motor off) for `hold_s` \[s\].
    pub fn idle(hold_s: f64, seq: u16) -> Self {
        Self {
            mode: Mode::Idle,
            value: 0,
            hold_us: hold_us_of(hold_s),
            seq,
        }
    }

    /// \[s\] hold time.
    pub fn hold_s(&self) -> f64 {
        f64::from(self.hold_us) / HOLD_UNITS_PER_S
    }

    /// \[N m\] the torque set-point (torque mode; 0 otherwise).
    pub fn torque_nm(&self) -> f64 {
        match self.mode {
            Mode::Torque => from_fixed(self.value, TORQUE_UNITS_PER_NM),
            _ => 0.0,
        }
    }

    /// \[rad/s\] the speed set-point (speed mode; 0 otherwise).
    pub fn speed_rad_s(&self) -> f64 {
        match self.mode {
            Mode::Speed => from_fixed(self.value, SPEED_UNITS_PER_RAD_S),
            _ => 0.0,
        }
    }

    fn write(&self, out: &mut [u8]) {
        out[0] = self.mode as u8;
        out[1..5].copy_from_slice(&self.value.to_be_bytes());
        out[5..9].copy_from_slice(&self.hold_us.to_be_bytes());
        out[9..11].copy_from_slice(&self.seq.to_be_bytes());
    }

    fn read(d: &[u8]) -> Result<Self, MessageError> {
        let mode = Mode::from_byte(d[0]).ok_or(MessageError::BadMode { mode: d[0] })?;
        let hold_us = u32::from_be_bytes([d[5], d[6], d[7], d[8]]);
        if hold_us == 0 {
            return Err(MessageError::BadHold);
        }
        Ok(Self {
            mode,
            value: i32::from_be_bytes([d[1], d[2], d[3], d[4]]),
            hold_us,
            seq: u16::from_be_bytes([d[9], d[10]]),
        })
    }
}

/// The standard telemetry block, fields in fixed point (module doc for units).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StandardTelemetry {
    /// Current mode.
    pub mode: Mode,
    /// `wheels::LIMIT_*` flags of the last step.
    pub limit_flags: u8,
    /// `WHEEL_FAULT_*` bits.
    pub fault: u16,
    /// Speed, 1e-4 rad/s.
    pub speed: i32,
    /// Momentum, 1e-6 N m s.
    pub momentum: i32,
    /// Mean motor torque over the last hold time, 1e-7 N m.
    pub motor_torque: i32,
    /// Mean friction torque over the last hold time, 1e-7 N m.
    pub friction: i32,
    /// Temperature, 0.01 °C.
    pub temperature: i16,
    /// `seq` of the last set-point applied.
    pub seq: u16,
}

impl StandardTelemetry {
    /// \[rad/s\] wheel speed relative to the body.
    pub fn speed_rad_s(&self) -> f64 {
        from_fixed(self.speed, SPEED_UNITS_PER_RAD_S)
    }
    /// \[N m s\] wheel momentum about its axis.
    pub fn momentum_nms(&self) -> f64 {
        from_fixed(self.momentum, MOMENTUM_UNITS_PER_NMS)
    }
    /// \[N m\] mean motor torque on the wheel.
    pub fn motor_torque_nm(&self) -> f64 {
        from_fixed(self.motor_torque, TORQUE_UNITS_PER_NM)
    }
    /// \[N m\] mean friction torque on the wheel.
    pub fn friction_nm(&self) -> f64 {
        from_fixed(self.friction, TORQUE_UNITS_PER_NM)
    }
    /// \[N m\] mean torque on the body about the wheel axis, `−(motor + friction)`.
    pub fn body_torque_nm(&self) -> f64 {
        from_fixed(
            -(i64::from(self.motor_torque) + i64::from(self.friction))
                .clamp(i64::from(i32::MIN) + 1, i64::from(i32::MAX)) as i32,
            TORQUE_UNITS_PER_NM,
        )
    }
    /// \[°C\] temperature.
    pub fn temperature_deg_c(&self) -> f64 {
        f64::from(self.temperature) / TEMPERATURE_UNITS_PER_DEG_C
    }

    fn write(&self, out: &mut [u8]) {
        out[0] = self.mode as u8;
        out[1] = self.limit_flags;
        out[2..4].copy_from_slice(&self.fault.to_be_bytes());
        out[4..8].copy_from_slice(&self.speed.to_be_bytes());
        out[8..12].copy_from_slice(&self.momentum.to_be_bytes());
        out[12..16].copy_from_slice(&self.motor_torque.to_be_bytes());
        out[16..20].copy_from_slice(&self.friction.to_be_bytes());
        out[20..22].copy_from_slice(&self.temperature.to_be_bytes());
        out[22..24].copy_from_slice(&self.seq.to_be_bytes());
    }

    fn read(d: &[u8]) -> Result<Self, MessageError> {
        let be32 = |k: usize| i32::from_be_bytes([d[k], d[k + 1], d[k + 2], d[k + 3]]);
        Ok(Self {
            mode: Mode::from_byte(d[0]).ok_or(MessageError::BadMode { mode: d[0] })?,
            limit_flags: d[1],
            fault: u16::from_be_bytes([d[2], d[3]]),
            speed: be32(4),
            momentum: be32(8),
            motor_torque: be32(12),
            friction: be32(16),
            temperature: i16::from_be_bytes([d[20], d[21]]),
            seq: u16::from_be_bytes([d[22], d[23]]),
        })
    }
}

/// A request (master → wheel, poll bit set).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// PING.
    Ping,
    /// APP-TELEMETRY of one block.
    Telemetry {
        /// Block id ([`BLOCK_STANDARD`]).
        block: u8,
    },
    /// APP-COMMAND.
    SetPoint(SetPoint),
    /// CLEAR-FAULT.
    ClearFault,
    /// SIM-FAULT: one fault of the simulator's injector on this wheel.
    SimFault(SimFault),
}

/// What a SIM-FAULT sets on one simulated wheel (module doc): its data is the kind byte,
/// then the value as a big-endian `u32`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimFault {
    /// The friction law × `scale` / [`FRICTION_SCALE_UNITS`] (`scale` ≤ [`FRICTION_SCALE_MAX`]).
    Friction(u32),
    /// The rotor seized at the speed it has (`true`) or free (`false`).
    Stuck(bool),
    /// The wheel answers nothing but SIM-FAULT (`true`), or answers again (`false`).
    NoReply(bool),
}

impl SimFault {
    /// The kind byte and the value.
    pub fn kind_value(&self) -> (u8, u32) {
        match *self {
            SimFault::Friction(scale) => (SIM_FAULT_FRICTION, scale),
            SimFault::Stuck(on) => (SIM_FAULT_STUCK, u32::from(on)),
            SimFault::NoReply(on) => (SIM_FAULT_NO_REPLY, u32::from(on)),
        }
    }

    /// Writes the data (request and ACK alike) into `d`.
    fn write<'a>(&self, d: &'a mut [u8]) -> &'a [u8] {
        let (kind, value) = self.kind_value();
        d[0] = kind;
        d[1..SIM_FAULT_LEN].copy_from_slice(&value.to_be_bytes());
        &d[..SIM_FAULT_LEN]
    }

    /// Reads the data of a request or ACK of command `code`.
    fn read(code: u8, d: &[u8]) -> Result<Self, MessageError> {
        expect_len(code, d, SIM_FAULT_LEN)?;
        let (kind, value) = (d[0], u32::from_be_bytes([d[1], d[2], d[3], d[4]]));
        match (kind, value) {
            (SIM_FAULT_FRICTION, v) if v <= FRICTION_SCALE_MAX => Ok(SimFault::Friction(v)),
            (SIM_FAULT_STUCK, 0 | 1) => Ok(SimFault::Stuck(value == 1)),
            (SIM_FAULT_NO_REPLY, 0 | 1) => Ok(SimFault::NoReply(value == 1)),
            _ => Err(MessageError::BadSimFault { kind, value }),
        }
    }
}

/// A reply (wheel → master, poll bit clear).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reply {
    /// ACK to PING with the protocol version.
    Ping {
        /// [`PROTOCOL_VERSION`] of the wheel.
        version: u8,
    },
    /// ACK to APP-TELEMETRY with the standard block.
    Telemetry(StandardTelemetry),
    /// ACK to APP-COMMAND: the set-point `seq` was taken (applied now or earlier).
    SetPointAck {
        /// The acknowledged `seq`.
        seq: u16,
    },
    /// ACK to CLEAR-FAULT.
    ClearFaultAck,
    /// ACK to SIM-FAULT: the fault applied.
    SimFaultAck(SimFault),
    /// NACK to any command.
    Nack {
        /// Command code refused.
        code: u8,
        /// Why.
        reason: NackReason,
    },
}

fn expect_len(code: u8, d: &[u8], expected: usize) -> Result<(), MessageError> {
    if d.len() == expected {
        Ok(())
    } else {
        Err(MessageError::BadLength {
            code,
            len: d.len(),
            expected,
        })
    }
}

/// A friction factor `k` (in [0, 100]) as SIM-FAULT friction units: nearest 1e-6.
pub fn friction_scale_units(k: f64) -> u32 {
    (k * FRICTION_SCALE_UNITS)
        .round()
        .clamp(0.0, f64::from(FRICTION_SCALE_MAX)) as u32
}

fn frame_of(dest: u8, src: u8, ctrl: u8, data: &[u8]) -> Frame {
    debug_assert!(data.len() <= MAX_DATA);
    let mut d = [0u8; MAX_DATA];
    d[..data.len()].copy_from_slice(data);
    Frame::from_parts(dest, src, ctrl, d, data.len())
}

impl Request {
    /// The command of this request.
    pub fn command(&self) -> Command {
        match self {
            Request::Ping => Command::Ping,
            Request::Telemetry { .. } => Command::AppTelemetry,
            Request::SetPoint(_) => Command::AppCommand,
            Request::ClearFault => Command::ClearFault,
            Request::SimFault(_) => Command::SimFault,
        }
    }

    /// The frame `dest ← src` carrying this request (poll bit set).
    pub fn to_frame(&self, dest: u8, src: u8) -> Frame {
        let ctrl = ctrl_byte(true, false, self.command().code());
        let mut d = [0u8; SET_POINT_LEN];
        let data: &[u8] = match self {
            Request::Ping | Request::ClearFault => &[],
            Request::Telemetry { block } => {
                d[0] = *block;
                &d[..1]
            }
            Request::SetPoint(sp) => {
                sp.write(&mut d);
                &d[..]
            }
            Request::SimFault(x) => x.write(&mut d),
        };
        frame_of(dest, src, ctrl, data)
    }

    /// Parses a request frame (addresses are the caller's business).
    pub fn from_frame(f: &Frame) -> Result<Self, MessageError> {
        if !f.poll() {
            return Err(MessageError::NotARequest);
        }
        if f.ctrl & (CTRL_RESERVED | super::CTRL_ACK) != 0 {
            return Err(MessageError::ReservedBits { ctrl: f.ctrl });
        }
        let code = f.command();
        let d = f.data();
        match Command::from_code(code) {
            Some(Command::Ping) => expect_len(code, d, 0).map(|_| Request::Ping),
            Some(Command::ClearFault) => expect_len(code, d, 0).map(|_| Request::ClearFault),
            Some(Command::AppTelemetry) => {
                expect_len(code, d, 1)?;
                if d[0] != BLOCK_STANDARD {
                    return Err(MessageError::UnknownBlock { block: d[0] });
                }
                Ok(Request::Telemetry { block: d[0] })
            }
            Some(Command::AppCommand) => {
                expect_len(code, d, SET_POINT_LEN)?;
                SetPoint::read(d).map(Request::SetPoint)
            }
            Some(Command::SimFault) => SimFault::read(code, d).map(Request::SimFault),
            None => Err(MessageError::UnknownCommand { code }),
        }
    }
}

impl Reply {
    /// The command code this reply answers.
    pub fn code(&self) -> u8 {
        match self {
            Reply::Ping { .. } => Command::Ping.code(),
            Reply::Telemetry(_) => Command::AppTelemetry.code(),
            Reply::SetPointAck { .. } => Command::AppCommand.code(),
            Reply::ClearFaultAck => Command::ClearFault.code(),
            Reply::SimFaultAck(_) => Command::SimFault.code(),
            Reply::Nack { code, .. } => *code,
        }
    }

    /// The frame `dest ← src` carrying this reply (poll bit clear, ACK bit unless NACK).
    pub fn to_frame(&self, dest: u8, src: u8) -> Frame {
        let ack = !matches!(self, Reply::Nack { .. });
        let ctrl = ctrl_byte(false, ack, self.code());
        let mut d = [0u8; 1 + STANDARD_BLOCK_LEN];
        let data: &[u8] = match self {
            Reply::Ping { version } => {
                d[0] = *version;
                &d[..1]
            }
            Reply::Telemetry(t) => {
                d[0] = BLOCK_STANDARD;
                t.write(&mut d[1..]);
                &d[..]
            }
            Reply::SetPointAck { seq } => {
                d[..2].copy_from_slice(&seq.to_be_bytes());
                &d[..2]
            }
            Reply::ClearFaultAck => &[],
            Reply::SimFaultAck(x) => x.write(&mut d),
            Reply::Nack { reason, .. } => {
                d[0] = *reason as u8;
                &d[..1]
            }
        };
        frame_of(dest, src, ctrl, data)
    }

    /// Parses a reply frame (addresses are the caller's business).
    pub fn from_frame(f: &Frame) -> Result<Self, MessageError> {
        if f.poll() {
            return Err(MessageError::NotAReply);
        }
        if f.ctrl & CTRL_RESERVED != 0 {
            return Err(MessageError::ReservedBits { ctrl: f.ctrl });
        }
        let code = f.command();
        let d = f.data();
        if !f.ack() {
            expect_len(code, d, 1)?;
            return Ok(Reply::Nack {
                code,
                reason: NackReason::from_byte(d[0]),
            });
        }
        match Command::from_code(code) {
            Some(Command::Ping) => {
                expect_len(code, d, 1)?;
                Ok(Reply::Ping { version: d[0] })
            }
            Some(Command::ClearFault) => expect_len(code, d, 0).map(|_| Reply::ClearFaultAck),
            Some(Command::SimFault) => SimFault::read(code, d).map(Reply::SimFaultAck),
            Some(Command::AppCommand) => {
                expect_len(code, d, 2)?;
                Ok(Reply::SetPointAck {
                    seq: u16::from_be_bytes([d[0], d[1]]),
                })
            }
            Some(Command::AppTelemetry) => {
                expect_len(code, d, 1 + STANDARD_BLOCK_LEN)?;
                if d[0] != BLOCK_STANDARD {
                    return Err(MessageError::UnknownBlock { block: d[0] });
                }
                StandardTelemetry::read(&d[1..]).map(Reply::Telemetry)
            }
            None => Err(MessageError::UnknownCommand { code }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_point_bytes_are_big_endian_fixed_point() {
        // Worked by hand: −0.0123456 N m → −123456 LSB = 0xFFFE1DC0; 0.1 s → 100000 µs =
        // 0x000186A0; seq 0x0102.
        let sp = SetPoint::torque(-0.0123456, 0.1, 0x0102);
        let f = Request::SetPoint(sp).to_frame(3, 0x11);
        assert_eq!(f.ctrl, 0x88);
        assert_eq!(
            f.data(),
            &[1, 0xFF, 0xFE, 0x1D, 0xC0, 0x00, 0x01, 0x86, 0xA0, 0x01, 0x02]
        );
        assert_eq!(sp.hold_s(), 0.1);
        assert_eq!(sp.torque_nm(), -0.0123456);
    }

    #[test]
    fn fixed_point_rounds_to_nearest_and_saturates() {
        assert_eq!(to_fixed(1.25e-7, TORQUE_UNITS_PER_NM), 1);
        assert_eq!(to_fixed(-1.5e-7, TORQUE_UNITS_PER_NM), -2);
        assert_eq!(to_fixed(1e9, TORQUE_UNITS_PER_NM), i32::MAX);
        assert_eq!(to_fixed(-1e9, TORQUE_UNITS_PER_NM), i32::MIN);
        assert_eq!(to_fixed(f64::NAN, TORQUE_UNITS_PER_NM), 0);
        assert_eq!(hold_us_of(-1.0), 0);
        assert_eq!(from_fixed(6283185, SPEED_UNITS_PER_RAD_S), 628.3185);
    }

    #[test]
    fn requests_with_wrong_fields_are_refused_with_the_nack_reason() {
        let mut f = Request::Ping.to_frame(1, 0x11);
        f.ctrl |= CTRL_RESERVED;
        assert!(matches!(
            Request::from_frame(&f),
            Err(MessageError::ReservedBits { .. })
        ));
        let f = Frame::new(1, 0x11, ctrl_byte(true, false, 0x1F), &[]).unwrap();
        assert_eq!(
            Request::from_frame(&f).unwrap_err().nack_reason(),
            NackReason::UnknownCommand
        );
        let f = Frame::new(1, 0x11, ctrl_byte(true, false, 0x07), &[0, 0]).unwrap();
        assert_eq!(
            Request::from_frame(&f).unwrap_err().nack_reason(),
            NackReason::BadLength
        );
        let mut sp = SetPoint::idle(1.0, 1);
        sp.hold_us = 0;
        let mut d = [0u8; SET_POINT_LEN];
        sp.write(&mut d);
        let f = Frame::new(1, 0x11, ctrl_byte(true, false, 0x08), &d).unwrap();
        assert_eq!(Request::from_frame(&f), Err(MessageError::BadHold));
        d[0] = 9;
        let f = Frame::new(1, 0x11, ctrl_byte(true, false, 0x08), &d).unwrap();
        assert_eq!(
            Request::from_frame(&f),
            Err(MessageError::BadMode { mode: 9 })
        );
        // A reply is not a request and vice versa.
        let r = Reply::ClearFaultAck.to_frame(0x11, 1);
        assert_eq!(Request::from_frame(&r), Err(MessageError::NotARequest));
        assert_eq!(
            Reply::from_frame(&Request::Ping.to_frame(1, 0x11)),
            Err(MessageError::NotAReply)
        );
    }

    #[test]
    fn sim_fault_is_kind_then_the_value_big_endian() {
        // Worked by hand: k = 3 → 3 000 000 = 0x002DC6C0; k = 0.5 → 500 000 = 0x0007A120.
        let f = Request::SimFault(SimFault::Friction(friction_scale_units(3.0))).to_frame(2, 0x11);
        assert_eq!(f.ctrl, ctrl_byte(true, false, 0x1E));
        assert_eq!(f.data(), &[1, 0x00, 0x2D, 0xC6, 0xC0]);
        assert_eq!(
            Request::from_frame(&f),
            Ok(Request::SimFault(SimFault::Friction(3_000_000)))
        );
        assert_eq!(friction_scale_units(0.5), 0x0007_A120);
        let a = Reply::SimFaultAck(SimFault::Friction(500_000)).to_frame(0x11, 2);
        assert_eq!(a.data(), &[1, 0x00, 0x07, 0xA1, 0x20]);
        assert_eq!(
            Reply::from_frame(&a),
            Ok(Reply::SimFaultAck(SimFault::Friction(500_000)))
        );
        // Stuck and no-reply: kind 2 and 3, value 1 on and 0 off.
        for (x, d) in [
            (SimFault::Stuck(true), [2u8, 0, 0, 0, 1]),
            (SimFault::Stuck(false), [2, 0, 0, 0, 0]),
            (SimFault::NoReply(true), [3, 0, 0, 0, 1]),
            (SimFault::NoReply(false), [3, 0, 0, 0, 0]),
        ] {
            let f = Request::SimFault(x).to_frame(3, 0x11);
            assert_eq!(f.data(), &d);
            assert_eq!(Request::from_frame(&f), Ok(Request::SimFault(x)));
            let a = Reply::SimFaultAck(x).to_frame(0x11, 3);
            assert_eq!(Reply::from_frame(&a), Ok(Reply::SimFaultAck(x)));
        }
        // An unknown kind, a factor above 100, or an on/off value other than 0 and 1 is
        // refused.
        for d in [
            [4u8, 0, 0, 0, 1],
            [0, 0, 0, 0, 0],
            [1, 0x05, 0xF5, 0xE1, 0x01],
            [2, 0, 0, 0, 2],
            [3, 1, 0, 0, 0],
        ] {
            let f = Frame::new(2, 0x11, ctrl_byte(true, false, 0x1E), &d).unwrap();
            assert!(
                matches!(
                    Request::from_frame(&f),
                    Err(MessageError::BadSimFault { .. })
                ),
                "{d:?}"
            );
        }
    }

    #[test]
    fn body_torque_is_minus_motor_plus_friction() {
        let t = StandardTelemetry {
            motor_torque: 1_000_000,
            friction: -5_000,
            ..Default::default()
        };
        assert_eq!(t.body_torque_nm(), -0.0995);
    }
}
