//! The common header that starts every payload.

use iceoryx2::prelude::ZeroCopySend;

use crate::validate::{limits, Check, InvalidField};

wire_struct! {
    #[type_name("hil::Header")]
    /// Common header, the first field of every payload: which plant tick and simulation time
    /// the message belongs to, when it was published, and its place in its publisher's stream.
    ///
    /// Readers match messages by `tick` (lockstep: the plant integrates tick `k` only with the
    /// wheel telemetry of tick `k`), detect gaps and duplicates by `seq`, and measure latency
    /// from `stamp_ns`.
    #[derive(Default, PartialEq)]
    pub struct Header {
        /// \[tick\] plant tick the content belongs to: the tick of the plant state it was computed
        /// from (for the plant state itself: its own tick). Tick `k` is simulation time
        /// `t0 + k·control_period`. Messages not tied to a tick (heartbeat, run control) carry
        /// the publisher's latest tick, or 0 before the first.
        pub tick: u64,
        /// \[s\] simulation time of `tick`, since the start of the transfer (t = 0 at LEO
        /// departure). Finite and ≥ 0.
        pub t_s: f64,
        /// \[ns\] CLOCK_MONOTONIC time at which the publisher sent the message (read through the
        /// `timing` crate); 0 in records of lockstep-deterministic runs, so those records are
        /// bit-identical across runs. Not validated (any value is accepted).
        pub stamp_ns: u64,
        /// [-] per-publisher, per-topic sequence number: 0 for the first message a publisher
        /// sends on its topic, +1 for each further one. A reader that sees a gap counts lost
        /// messages; one that sees a smaller or equal value than before drops the message as
        /// stale.
        pub seq: u64,
    }
}

impl Header {
    /// A header for tick `tick` at simulation time `t_s` \[s\], with publish stamp `stamp_ns`
    /// [ns, CLOCK_MONOTONIC] and sequence number `seq`.
    pub const fn new(tick: u64, t_s: f64, stamp_ns: u64, seq: u64) -> Self {
        Self {
            tick,
            t_s,
            stamp_ns,
            seq,
        }
    }

    /// Checks the header of a message of type `message`: `t_s` finite and in
    /// `[0, limits::TIME_MAX_S]`.
    pub fn validate_in(&self, message: &'static str) -> Result<(), InvalidField> {
        Check::new(message).within("header.t_s", None, self.t_s, 0.0, limits::TIME_MAX_S)
    }
}
