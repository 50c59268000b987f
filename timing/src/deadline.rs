//! Per-input deadline monitoring.
//!
//! A [`DeadlineMonitor`] watches one input stream (e.g. `wheels/telemetry` as seen by the
//! plant) that must arrive at least every `deadline_ns`. It is **armed by the first real input**,
//! not at creation: the startup gap (other processes still starting, handshakes) is not a miss.
//! The iceoryx2 probes counted exactly that gap as misses when the deadline was attached at
//! startup (docs/iceoryx2.md §2(iii)).
//!
//! Miss counting, with `e = now − last_seen`: the `n`-th deadline period after an input is
//! missed once `e > n·deadline_ns`, so `⌊(e − 1) / deadline_ns⌋` periods are missed (an input
//! exactly at `last_seen + deadline_ns` is on time). Each missed period is counted once, however
//! often [`check`](DeadlineMonitor::check) is called, like the WaitSet deadline that fires once per
//! period while nothing arrives. An input resets the consecutive count.
//!
//! No method allocates.

use crate::TimingError;

/// Result of [`DeadlineMonitor::check`] / [`DeadlineMonitor::on_input`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeadlineStatus {
    /// No real input has been seen yet; nothing is watched.
    NotArmed,
    /// The deadline since the last input has not passed.
    Met,
    /// One or more deadline periods since the last input have passed.
    Missed {
        /// Periods newly found missed by this call.
        new_misses: u64,
        /// Missed periods since the last input (including `new_misses`).
        consecutive_misses: u64,
    },
}

impl DeadlineStatus {
    /// `true` for [`DeadlineStatus::Missed`].
    pub fn is_missed(&self) -> bool {
        matches!(self, DeadlineStatus::Missed { .. })
    }
}

/// Deadline watch for one input. See the [module docs](self).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeadlineMonitor {
    deadline_ns: u64,
    last_seen_ns: Option<u64>,
    counted_since_input: u64,
    misses: u64,
    max_consecutive_misses: u64,
    inputs: u64,
}

impl DeadlineMonitor {
    /// A monitor that expects an input at least every `deadline_ns` (ns). Not armed until the
    /// first [`on_input`](DeadlineMonitor::on_input). Errors if `deadline_ns` is 0.
    pub fn new(deadline_ns: u64) -> Result<Self, TimingError> {
        if deadline_ns == 0 {
            return Err(TimingError::ZeroDuration {
                what: "deadline_ns",
            });
        }
        Ok(DeadlineMonitor {
            deadline_ns,
            last_seen_ns: None,
            counted_since_input: 0,
            misses: 0,
            max_consecutive_misses: 0,
            inputs: 0,
        })
    }

    /// Account for the time up to `now_ns` and say whether the deadline is missed.
    pub fn check(&mut self, now_ns: u64) -> DeadlineStatus {
        let Some(last) = self.last_seen_ns else {
            return DeadlineStatus::NotArmed;
        };
        let elapsed_ns = now_ns.saturating_sub(last);
        let missed_periods = if elapsed_ns == 0 {
            0
        } else {
            (elapsed_ns - 1) / self.deadline_ns
        };
        if missed_periods == 0 {
            return DeadlineStatus::Met;
        }
        let new_misses = missed_periods.saturating_sub(self.counted_since_input);
        self.counted_since_input = self.counted_since_input.max(missed_periods);
        self.misses = self.misses.saturating_add(new_misses);
        self.max_consecutive_misses = self.max_consecutive_misses.max(self.counted_since_input);
        DeadlineStatus::Missed {
            new_misses,
            consecutive_misses: self.counted_since_input,
        }
    }

    /// A real input arrived at `now_ns`: count the periods it was late for (as [`check`] would),
    /// then arm the monitor (first input) or re-arm it from `now_ns`, resetting the consecutive
    /// count. Returns the status just before the input.
    ///
    /// [`check`]: DeadlineMonitor::check
    pub fn on_input(&mut self, now_ns: u64) -> DeadlineStatus {
        let status = self.check(now_ns);
        self.last_seen_ns = Some(match self.last_seen_ns {
            Some(last) => last.max(now_ns),
            None => now_ns,
        });
        self.counted_since_input = 0;
        self.inputs = self.inputs.saturating_add(1);
        status
    }

    /// Forget the last input (e.g. at a segment restart); the next input arms it again.
    /// Counters are kept.
    pub fn disarm(&mut self) {
        self.last_seen_ns = None;
        self.counted_since_input = 0;
    }

    /// `true` once a real input has been seen (and not disarmed since).
    pub fn is_armed(&self) -> bool {
        self.last_seen_ns.is_some()
    }

    /// The deadline (ns).
    pub fn deadline_ns(&self) -> u64 {
        self.deadline_ns
    }

    /// When the last input arrived [ns, clock axis], if any.
    pub fn last_seen_ns(&self) -> Option<u64> {
        self.last_seen_ns
    }

    /// When the current deadline runs out (ns), if armed: `last_seen + deadline`.
    pub fn due_ns(&self) -> Option<u64> {
        self.last_seen_ns
            .map(|t| t.saturating_add(self.deadline_ns))
    }

    /// Missed periods counted in total.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// Missed periods since the last input.
    pub fn consecutive_misses(&self) -> u64 {
        self.counted_since_input
    }

    /// The longest run of missed periods without an input.
    pub fn max_consecutive_misses(&self) -> u64 {
        self.max_consecutive_misses
    }

    /// Inputs seen.
    pub fn inputs(&self) -> u64 {
        self.inputs
    }
}
