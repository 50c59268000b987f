//! `hil/<role>/heartbeat`: liveness and health counters of every process.

use iceoryx2::prelude::ZeroCopySend;

use crate::msg::{Header, Role};
use crate::schema::WireLayout;
use crate::validate::{Check, InvalidField, Validate, REJECT_REASON_COUNT};

wire_enum! {
    /// Life-cycle state of a process, carried as a `u8` in [`Heartbeat::state`]. 0 is not a
    /// state.
    pub enum ProcessState: u8 {
        /// Ports opened, waiting for `RunControl::Start` or for its first input.
        Starting = 1,
        /// Processing ticks.
        Running = 2,
        /// Received Stop/Abort or finished its last tick; about to exit cleanly.
        Stopping = 3,
        /// Hit a fault it cannot recover from (missed deadline in lockstep, lost device, ...);
        /// it keeps publishing heartbeats until the rig stops it.
        Faulted = 4,
    }
}

wire_struct! {
    #[type_name("hil::Heartbeat")]
    /// Liveness and health counters of one process.
    ///
    /// | | |
    /// |---|---|
    /// | service | `hil/<role>/heartbeat` ([`crate::Topic::Heartbeat`]), one service per role |
    /// | publisher | the process playing `role`, exactly one per role |
    /// | readers | rig (health monitor, run report) |
    /// | rate | ~10 Hz of wall time, or every N ticks in lockstep (whichever the loop does more cheaply), and once on every state change |
    /// | late | the rig's monitor attaches the service deadline; a role silent past it is reported by name as not responding (in lockstep: a fault, the run stops) |
    /// | invalid | the rig drops it, counts it, and treats it as late |
    #[derive(Default, PartialEq)]
    pub struct Heartbeat {
        /// Common header; `header.tick`/`header.t_s` are the last tick the process handled
        /// (0 before the first).
        pub header: Header,
        /// [-] heartbeat counter, +1 per heartbeat (equals `header.seq`; kept so a reader of
        /// records without headers still sees it).
        pub counter: u64,
        /// [-] input deadlines missed since start (WaitSet deadline callbacks after the first
        /// real tick).
        pub missed_deadlines: u64,
        /// [-] messages lost on the process's inputs since start (gaps in `header.seq`).
        pub lost_messages: u64,
        /// [ns] CPU time (user + system, all threads: `CLOCK_PROCESS_CPUTIME_ID`) the process
        /// used since it took the Start (0 before): the honest cost of a wait strategy.
        pub cpu_ns: u64,
        /// [-] real-time misses since the Start (the role's loop statistics: the plant's
        /// held telemetry, attitude's late commands, the wheels' skipped torques, guidance's
        /// late updates; what each counts is in its timing report); 0 in lockstep, whose
        /// misses are faults (`missed_deadlines`). Lets a live view (`rig top`) show the
        /// misses of the last interval without reading the run folder.
        pub rt_misses: u64,
        /// [-] messages rejected since start, per [`crate::Reason`] (index = `Reason as usize`),
        /// from the process's [`crate::RejectCounter`].
        pub rejected: [u64; REJECT_REASON_COUNT],
        /// [-] operating-system process id of the publisher (0 for a device that has none).
        pub pid: u32,
        /// [-] [`Role`] of the publisher as `u8`; must match the service it is published on.
        pub role: u8,
        /// [-] [`ProcessState`] as `u8`.
        pub state: u8,
        /// Reserved, written as zero, ignored by readers.
        pub reserved: [u8; 2],
    }
}

impl Heartbeat {
    /// The role, if `role` holds a known value.
    pub const fn role(&self) -> Option<Role> {
        Role::from_wire(self.role)
    }
    /// The state, if `state` holds a known value.
    pub const fn state(&self) -> Option<ProcessState> {
        ProcessState::from_wire(self.state)
    }
    /// Total of the rejection counters.
    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().fold(0u64, |a, &c| a.saturating_add(c))
    }
}

impl Heartbeat {
    /// A valid heartbeat of a running attitude process, for tests and examples.
    pub fn example() -> Self {
        Self {
            header: Header::new(3, 3.0, 0, 7),
            counter: 7,
            missed_deadlines: 0,
            lost_messages: 0,
            cpu_ns: 0,
            rt_misses: 0,
            rejected: [0; REJECT_REASON_COUNT],
            pid: 1234,
            role: Role::Attitude.to_wire(),
            state: ProcessState::Running.to_wire(),
            reserved: [0; 2],
        }
    }
}

impl Validate for Heartbeat {
    fn validate(&self) -> Result<(), InvalidField> {
        let c = Check::new(Self::TYPE_NAME);
        self.header.validate_in(Self::TYPE_NAME)?;
        c.known(
            "role",
            self.role as u64,
            self.role().is_some(),
            Role::DESCRIPTOR,
        )?;
        c.known(
            "state",
            self.state as u64,
            self.state().is_some(),
            ProcessState::DESCRIPTOR,
        )
    }
}
