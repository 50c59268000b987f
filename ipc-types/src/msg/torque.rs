//! `hil/attitude/torque_cmd`: the attitude controller's requested body torque, every tick.

use iceoryx2::prelude::ZeroCopySend;

use crate::msg::Header;
use crate::schema::WireLayout;
use crate::validate::{limits, Check, InvalidField, Validate};

wire_struct! {
    #[type_name("hil::TorqueCommand")]
    /// Requested control torque of one tick: the PD-RM law (paper eq. 42) after saturation
    /// (eq. 41).
    ///
    /// | | |
    /// |---|---|
    /// | service | `hil/attitude/torque_cmd` ([`crate::Topic::TorqueCommand`]) |
    /// | publisher | attitude, exactly one |
    /// | readers | wheels (emulator or hardware driver), rig (recording) |
    /// | rate | every tick, in answer to the plant state of the same tick |
    /// | late | lockstep: wheels wait; past the deadline that is a fault. Real time: wheels keep applying the last valid command (zero-order hold), count a miss, and report `cmd_tick` behind |
    /// | invalid | wheels drop it, count it, and keep the last valid command (as if late) |
    #[derive(Default, PartialEq)]
    pub struct TorqueCommand {
        /// Common header; `header.tick` is the tick of the plant state this torque answers.
        pub header: Header,
        /// [N m] requested control torque on the spacecraft body, body axes (M_c of eq. 42,
        /// saturated per axis by eq. 41; the paper's limit is 0.5 N m). Each component within
        /// ±`TORQUE_MAX_NM`. Wheels realize it as −ḣ_w.
        pub torque_b_nm: [f64; 3],
        /// [-] index j of the guidance command whose angles produced this torque (echo of
        /// `GuidanceCommand::interval_j`), for recording and stale-command detection.
        pub interval_j: u64,
        /// [-] the scripted events active at this tick: a copy of `PlantState::events` of the
        /// state answered (the wheels apply the wheel faults among them).
        pub events: u64,
    }
}

impl TorqueCommand {
    /// A valid command (tick 3, 0.01/−0.2/0.05 N m), for tests and examples.
    pub fn example() -> Self {
        Self {
            header: Header::new(3, 3.0, 0, 3),
            torque_b_nm: [0.01, -0.2, 0.05],
            interval_j: 0,
            events: 0,
        }
    }
}

impl Validate for TorqueCommand {
    fn validate(&self) -> Result<(), InvalidField> {
        let c = Check::new(Self::TYPE_NAME);
        self.header.validate_in(Self::TYPE_NAME)?;
        c.each_within("torque_b_nm", &self.torque_b_nm, limits::TORQUE_MAX_NM)
    }
}
