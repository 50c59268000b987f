//! `timing`: the rig's only contact with the wall clock.
//!
//! This crate holds everything the real-time (HIL, soak) mode of the rig needs to run loops
//! against time, and nothing that does IPC:
//!
//! | module | what it gives |
//! |---|---|
//! | [`clock`] | the [`Clock`] trait; [`MonotonicClock`] (`CLOCK_MONOTONIC`, absolute `clock_nanosleep`); [`FakeClock`] for tests; [`set_timer_slack_ns`] |
//! | [`pacer`] | [`Pacer`]: absolute-deadline periodic pacing (`deadline_k = origin + k·period`, no drift), per-tick wake-up lateness, an explicit [`OverrunPolicy`]; [`run_paced`] loop driver |
//! | [`deadline`] | [`DeadlineMonitor`]: per-input deadline watch, armed by the first real input |
//! | [`stats`] | [`LoopStats`] on hdrhistogram (wake-up lateness, compute time, end-to-end latency), [`TimingReport`] (text table, JSON), [`IntervalLog`] (HdrHistogram interval log, V2 compressed) |
//! | [`rt`] | [`RtSettings`] (SCHED_FIFO priority, CPU affinity, mlockall) and [`apply`](rt::apply), which warns instead of failing |
//! | [`baseline`] | running `cyclictest` (package rt-tests) and turning its histogram into the same summary, with ratios |
//!
//! All times are integer nanoseconds of `CLOCK_MONOTONIC` (`*_ns`, `u64`) inside the crate;
//! reports give microseconds (`*_us`, `f64`). This crate implements no equation of the paper
//! (Pontani & Celani); it serves the rig that does (issue 5, items 1 and 2).
//!
//! The per-tick path ([`Pacer::wait`], [`DeadlineMonitor::on_input`]/[`check`](DeadlineMonitor::check),
//! `LoopStats::record_*`) allocates nothing and logs nothing; `timing/tests/no_alloc.rs` checks it
//! with a counting global allocator.
//!
//! The interval log was checked with the Java reference reader (Debian `libhdrhistogram-java`
//! 2.1.11): `java -cp /usr/share/java/hdrhistogram.jar org.HdrHistogram.HistogramLogProcessor
//! -i timing.hlog -tag lateness -outputValueUnitRatio 1000` prints the same count, p50, p90,
//! p99.9 and max (µs) as [`TimingReport`]'s table.
//!
//! Measured on this rig's VM (see `docs/iceoryx2.md` §2(iii)): absolute
//! `clock_nanosleep` with the timer slack at 1 ns wakes 37 µs late at p50 and 136 µs at p99 at
//! 1 kHz, with ms-scale outliers; a WaitSet interval coalesces missed periods, so it is not used
//! as the cycle clock.
//!
//! # Example
//! ```
//! use timing::{FakeClock, Clock, Pacer, OverrunPolicy, LoopStats, LoopStatsConfig, TimingReport};
//!
//! let clock = FakeClock::new(0);
//! let period_ns = 1_000_000; // 1 kHz
//! let mut pacer = Pacer::new(period_ns, period_ns, OverrunPolicy::KeepGrid).unwrap();
//! let mut stats = LoopStats::new(&LoopStatsConfig::default(), period_ns, clock.now_ns()).unwrap();
//! for _ in 0..10 {
//!     let tick = pacer.wait(&clock).unwrap();
//!     stats.record_tick(&tick);
//!     clock.advance_ns(200_000); // 200 µs of "work"
//!     stats.record_compute_ns(clock.now_ns() - tick.woke_ns);
//! }
//! let report = TimingReport::from_stats(&stats, &[]);
//! assert_eq!(report.ticks, 10);
//! assert_eq!(report.misses, 0);
//! println!("{report}");
//! ```
#![deny(missing_docs)]

pub mod baseline;
pub mod clock;
pub mod deadline;
pub mod pacer;
pub mod rt;
pub mod stats;
pub mod steal;

pub use baseline::{
    cyclictest_available, run_cyclictest, BaselineRatios, CyclictestOptions, CyclictestResult,
};
pub use clock::{set_timer_slack_ns, timer_slack_ns, Clock, FakeClock, MonotonicClock, SimClock};
pub use deadline::{DeadlineMonitor, DeadlineStatus};
pub use pacer::{run_paced, OverrunPolicy, Pacer, Tick};
pub use rt::{pin_current_thread_to_core, RtSetting, RtSettings, RtWarning};
pub use stats::{
    read_intervals, IntervalLog, LoggedInterval, LoopStats, LoopStatsConfig, Metric, MetricSummary,
    MonitorSummary, TimingReport,
};
pub use steal::{attribute, Attribution, MissEvent, StealSampler, StealSeries};

/// Nanoseconds per microsecond, for converting the internal `*_ns` values to reported `*_us`.
pub const NS_PER_US: f64 = 1_000.0;
/// Nanoseconds per second.
pub const NS_PER_S: u64 = 1_000_000_000;

/// Errors of this crate. Each variant names the operation that failed.
#[derive(Debug, thiserror::Error)]
pub enum TimingError {
    /// A pacer or monitor was given a zero period or deadline.
    #[error("{what} must be > 0 ns, got 0")]
    ZeroDuration {
        /// Which parameter was zero (`"period_ns"`, `"deadline_ns"`).
        what: &'static str,
    },
    /// A libc call failed.
    #[error("{call} failed: {source}")]
    Os {
        /// The call, e.g. `"clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)"`.
        call: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// An argument was outside what the call accepts.
    #[error("invalid argument for {what}: {detail}")]
    InvalidArgument {
        /// The parameter.
        what: &'static str,
        /// Why it is invalid.
        detail: String,
    },
    /// A histogram could not be created with the configured bounds.
    #[error("cannot create histogram (highest_trackable_ns = {highest_trackable_ns}, significant_digits = {significant_digits}): {source}")]
    Histogram {
        /// Configured highest trackable value (ns).
        highest_trackable_ns: u64,
        /// Configured significant digits.
        significant_digits: u8,
        /// The hdrhistogram error.
        #[source]
        source: hdrhistogram::CreationError,
    },
    /// Writing the interval log failed.
    #[error("writing the HdrHistogram interval log failed: {0}")]
    IntervalLog(String),
    /// JSON (de)serialisation of a report failed.
    #[error("timing report JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// Running or parsing `cyclictest` failed.
    #[error("cyclictest baseline: {0}")]
    Baseline(String),
}

impl TimingError {
    /// The error for a failed libc call, reading `errno` now.
    pub(crate) fn last_os(call: &'static str) -> Self {
        TimingError::Os {
            call,
            source: std::io::Error::last_os_error(),
        }
    }

    /// The error for a libc call that returns its error number (pthread, clock_nanosleep).
    pub(crate) fn from_code(call: &'static str, code: i32) -> Self {
        TimingError::Os {
            call,
            source: std::io::Error::from_raw_os_error(code),
        }
    }
}
