//! The roles of the rig's processes.

wire_enum! {
    /// Role of a rig process. Carried as a `u8` (`Heartbeat::role`) and used to name the
    /// per-role heartbeat service. Value 0 is deliberately not a role, so an all-zero
    /// (unwritten) message fails validation.
    pub enum Role: u8 {
        /// The truth plant: orbit, attitude, mass; owns simulation time and the tick counter.
        Plant = 1,
        /// VTD-NOG guidance: thrust-angle commands once per guidance interval.
        Guidance = 2,
        /// PD-RM attitude controller: torque commands every tick.
        Attitude = 3,
        /// Reaction wheels: the emulator or a hardware driver; applied torque every tick.
        Wheels = 4,
        /// The rig orchestrator: run control, recording, health monitoring.
        Rig = 5,
    }
}

impl Role {
    /// Lower-case name used in service and node names (`"plant"`, `"guidance"`, ...).
    pub const fn slug(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Guidance => "guidance",
            Role::Attitude => "attitude",
            Role::Wheels => "wheels",
            Role::Rig => "rig",
        }
    }
}
