//! `hil/wheels/telemetry`: what the reaction wheels actually did, every tick.

use iceoryx2::prelude::ZeroCopySend;

use crate::msg::Header;
use crate::schema::WireLayout;
use crate::validate::{limits, Check, FieldValue, InvalidField, Validate};

wire_bits! {
    /// Bits of [`WheelTelemetry::fault`]. A set bit means at least one wheel has that fault;
    /// the wheel process logs which. Any fault bit makes the rig report the wheels as faulted
    /// (the telemetry is still integrated: the torque reported is what the body received).
    pub mod wheel_fault: u32 {
        /// A wheel exceeded its speed limit; latched until cleared by command.
        const OVER_SPEED = 1 << 0;
        /// A wheel did not answer within its reply timeout (hardware driver).
        const NO_REPLY = 1 << 1;
        /// A reply failed its CRC check (hardware driver); counted, may recover.
        const CRC = 1 << 2;
        /// A wheel does not respond to commands (speed does not change under torque).
        const STUCK = 1 << 3;
        /// The driver lost its device (serial port gone); the torque reported is zero.
        const DRIVER_OFFLINE = 1 << 4;
    }
}

/// Mask of the three per-axis bits of [`WheelTelemetry::saturated`] (bit i = wheel along
/// body axis i).
pub const SATURATED_AXES_MASK: u8 = 0b111;

wire_struct! {
    #[type_name("hil::WheelTelemetry")]
    /// Reaction-wheel telemetry of one tick: the torque actually applied to the body, and the
    /// wheels' state. Three wheels, wheel i spinning about body axis i.
    ///
    /// | | |
    /// |---|---|
    /// | service | `hil/wheels/telemetry` ([`crate::Topic::WheelTelemetry`]) |
    /// | publisher | wheels (emulator or hardware driver), exactly one |
    /// | readers | plant (integrates `torque_b_nm` over the next step), rig (recording, faults) |
    /// | rate | every tick, in answer to the torque command of the same tick |
    /// | late | lockstep: the plant waits (it never integrates tick k without telemetry k); past the deadline that is a fault and the run stops. Real time: the plant holds the last applied torque (zero-order hold), sets `TORQUE_HELD`, counts a miss |
    /// | invalid | the plant drops it, counts it, and treats it as late |
    #[derive(Default, PartialEq)]
    pub struct WheelTelemetry {
        /// Common header; `header.tick` is the tick of the torque command this answers.
        pub header: Header,
        /// [N m] torque the wheels applied to the body over this tick, body axes (what the
        /// plant integrates: −ḣ_w), each within ±`TORQUE_MAX_NM`.
        pub torque_b_nm: [f64; 3],
        /// [rad/s] wheel speeds relative to the body, wheel i about body axis i, each within
        /// ±`WHEEL_SPEED_MAX_RAD_S`.
        pub wheel_speed_rad_s: [f64; 3],
        /// [N m s] wheel angular momenta about their axes (h_w), body axes, each within
        /// ±`WHEEL_MOMENTUM_MAX_NMS`. Read by the plant when it couples wheel momentum into
        /// the attitude dynamics (I ω̇ + ω×(I ω + h_w) = −ḣ_w).
        pub wheel_momentum_nms: [f64; 3],
        /// [N m] friction torque acting on each wheel this tick (already included in
        /// `torque_b_nm`), each within ±`TORQUE_MAX_NM`; 0 for ideal wheels.
        pub friction_nm: [f64; 3],
        /// \[tick\] tick of the torque command actually applied: equal to `header.tick` when the
        /// command arrived in time, older when the wheels held the previous one; not greater
        /// than `header.tick`.
        pub cmd_tick: u64,
        /// [-] bit set of [`wheel_fault`]; unknown bits make the message invalid.
        pub fault: u32,
        /// [-] bit i set when wheel i limited the commanded torque (torque or speed limit);
        /// bits above 2 invalid.
        pub saturated: u8,
        /// Reserved, written as zero, ignored by readers.
        pub reserved: [u8; 3],
    }
}

impl WheelTelemetry {
    /// A valid telemetry message (tick 3, no fault), for tests and examples.
    pub fn example() -> Self {
        Self {
            header: Header::new(3, 3.0, 0, 3),
            torque_b_nm: [0.01, -0.2, 0.05],
            wheel_speed_rad_s: [10.0, -20.0, 5.0],
            wheel_momentum_nms: [0.1, -0.2, 0.05],
            friction_nm: [1.0e-4, -2.0e-4, 5.0e-5],
            cmd_tick: 3,
            fault: 0,
            saturated: 0,
            reserved: [0; 3],
        }
    }
}

impl Validate for WheelTelemetry {
    fn validate(&self) -> Result<(), InvalidField> {
        let c = Check::new(Self::TYPE_NAME);
        self.header.validate_in(Self::TYPE_NAME)?;
        c.each_within("torque_b_nm", &self.torque_b_nm, limits::TORQUE_MAX_NM)?;
        c.each_within(
            "wheel_speed_rad_s",
            &self.wheel_speed_rad_s,
            limits::WHEEL_SPEED_MAX_RAD_S,
        )?;
        c.each_within(
            "wheel_momentum_nms",
            &self.wheel_momentum_nms,
            limits::WHEEL_MOMENTUM_MAX_NMS,
        )?;
        c.each_within("friction_nm", &self.friction_nm, limits::TORQUE_MAX_NM)?;
        if self.cmd_tick > self.header.tick {
            c.relation(
                "cmd_tick",
                FieldValue::U64(self.cmd_tick),
                "cmd_tick <= header.tick",
            )?;
        }
        c.bits("fault", self.fault as u64, wheel_fault::ALL as u64)?;
        c.bits(
            "saturated",
            self.saturated as u64,
            SATURATED_AXES_MASK as u64,
        )
    }
}
