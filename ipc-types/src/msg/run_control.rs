//! `hil/rig/control`: the rig's start/stop/abort commands and run identity.

use iceoryx2::prelude::ZeroCopySend;

use crate::msg::Header;
use crate::schema::WireLayout;
use crate::validate::{limits, Check, FieldValue, InvalidField, Validate};

wire_enum! {
    /// Command of a [`RunControl`] message, carried as a `u8`. 0 is not a command.
    pub enum RunCommand: u8 {
        /// Start (or join) run `run_id` with the given parameters.
        Start = 1,
        /// Finish the current tick, publish its outputs, then exit cleanly.
        Stop = 2,
        /// Stop at once without further outputs (a fault elsewhere), exit cleanly.
        Abort = 3,
    }
}

wire_enum! {
    /// Timing mode of a run, carried as a `u8`. 0 is not a mode.
    pub enum RunMode: u8 {
        /// Deterministic: every process waits for its inputs; as fast as possible;
        /// bit-identical to the in-process run.
        Lockstep = 1,
        /// Paced against the wall clock at `control_period_s / time_scale`; late inputs are
        /// held (zero-order hold) and counted.
        Realtime = 2,
    }
}

wire_struct! {
    #[type_name("hil::RunControl")]
    /// Run control: what to do, for which run, with which timing parameters.
    ///
    /// | | |
    /// |---|---|
    /// | service | `hil/rig/control` ([`crate::Topic::RunControl`]) |
    /// | publisher | rig, exactly one |
    /// | readers | every process |
    /// | rate | on events: Start once per run, Stop/Abort at the end; kept as history so a process that joins late sees the current Start |
    /// | late | a process waits for Start (no deadline: the rig decides how long to wait for its processes) |
    /// | invalid | the process drops it, counts it, and keeps waiting; a process that cannot start reports `Faulted` |
    #[derive(Default, PartialEq)]
    pub struct RunControl {
        /// Common header; `header.tick`/`header.t_s` are the first tick and its time for
        /// Start, the last tick handled for Stop/Abort.
        pub header: Header,
        /// [-] run identifier chosen by the rig (unique per run folder); processes put it in
        /// their logs and reject inputs of other runs.
        pub run_id: u64,
        /// [-] hash of the resolved scenario, so every process can check it loaded the same
        /// one.
        pub scenario_hash: u64,
        /// \[tick\] first tick of the run (0, or a checkpoint's tick).
        pub tick_start: u64,
        /// \[tick\] tick after which the run ends (exclusive; `u64::MAX` = until cut-off),
        /// ≥ `tick_start`.
        pub tick_end: u64,
        /// \[s\] control period of simulation time per tick, in (0, `PERIOD_MAX_S`] (default 1 s).
        pub control_period_s: f64,
        /// [-] real-time scale factor (simulation seconds per wall second) in
        /// (0, `TIME_SCALE_MAX`] when `mode` is Realtime; 0 in Lockstep.
        pub time_scale: f64,
        /// \[s\] wall-clock deadline each process applies to each input wait (WaitSet
        /// `attach_deadline`), in (0, `PERIOD_MAX_S`].
        pub input_deadline_s: f64,
        /// [-] [`RunCommand`] as `u8`.
        pub command: u8,
        /// [-] [`RunMode`] as `u8`.
        pub mode: u8,
        /// Reserved, written as zero, ignored by readers.
        pub reserved: [u8; 6],
    }
}

impl RunControl {
    /// The command, if `command` holds a known value.
    pub const fn command(&self) -> Option<RunCommand> {
        RunCommand::from_wire(self.command)
    }
    /// The mode, if `mode` holds a known value.
    pub const fn mode(&self) -> Option<RunMode> {
        RunMode::from_wire(self.mode)
    }
}

impl RunControl {
    /// A valid Start of a 1000-tick lockstep run, for tests and examples.
    pub fn example() -> Self {
        Self {
            header: Header::new(0, 0.0, 0, 0),
            run_id: 42,
            scenario_hash: 0xdead_beef,
            tick_start: 0,
            tick_end: 1_000,
            control_period_s: 1.0,
            time_scale: 0.0,
            input_deadline_s: 0.5,
            command: RunCommand::Start.to_wire(),
            mode: RunMode::Lockstep.to_wire(),
            reserved: [0; 6],
        }
    }
}

impl Validate for RunControl {
    fn validate(&self) -> Result<(), InvalidField> {
        let c = Check::new(Self::TYPE_NAME);
        self.header.validate_in(Self::TYPE_NAME)?;
        if self.tick_end < self.tick_start {
            c.relation(
                "tick_end",
                FieldValue::U64(self.tick_end),
                "tick_end >= tick_start",
            )?;
        }
        c.above_up_to(
            "control_period_s",
            None,
            self.control_period_s,
            0.0,
            limits::PERIOD_MAX_S,
        )?;
        c.above_up_to(
            "input_deadline_s",
            None,
            self.input_deadline_s,
            0.0,
            limits::PERIOD_MAX_S,
        )?;
        c.known(
            "command",
            self.command as u64,
            self.command().is_some(),
            RunCommand::DESCRIPTOR,
        )?;
        c.known(
            "mode",
            self.mode as u64,
            self.mode().is_some(),
            RunMode::DESCRIPTOR,
        )?;
        match self.mode() {
            Some(RunMode::Realtime) => c.above_up_to(
                "time_scale",
                None,
                self.time_scale,
                0.0,
                limits::TIME_SCALE_MAX,
            ),
            _ => {
                c.finite("time_scale", None, self.time_scale)?;
                if self.time_scale != 0.0 {
                    c.relation(
                        "time_scale",
                        FieldValue::F64(self.time_scale),
                        "time_scale = 0 in lockstep",
                    )?;
                }
                Ok(())
            }
        }
    }
}
