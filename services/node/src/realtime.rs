//! The real-time mode of the four processes (docs/architecture.md, "Real-time mode"): the
//! settings every role reads from the role file, a precise wait on input listeners, and the
//! loop statistics each process records and writes beside the run's results.
//!
//! ```text
//! plant     paced by timing::Pacer at Δt/time_scale: publish state(k); wait for
//!           telemetry(k) until deadline_k + e2e_budget_fraction·period; else hold the last
//!           telemetry (ZOH) and count a miss; integrate; sleep to the next slot
//! attitude  newest state (older ones skipped, counted); if a command is due, wait for it until
//!           stamp(state) + command_wait_fraction·period, else keep the old one (counted);
//!           publish torque(k)
//! wheels    newest torque (older ones skipped, counted); step; publish telemetry(k)
//! guidance  as in lockstep; an update published later than the attitude's wait is counted
//! ```
//!
//! **Why not the WaitSet timeout.** iceoryx2's WaitSet rounds its timeout up to whole
//! milliseconds (`epoll_wait`), so a 300 µs budget at 1 kHz would become 1 ms and push the
//! next tick late. [`wait_inputs_until`] polls the listeners' file descriptors with `ppoll`
//! and a nanosecond timeout instead (timer slack set to 1 ns by [`prepare_thread`]).
//!
//! **Statistics.** [`RtRecorder`] holds a `timing::LoopStats` (allocation-free recording)
//! and appends the HdrHistogram interval log to `timing-<role>.hlog` every
//! `interval_log_s` (the log's buffer is written out and cleared each time, so memory stays
//! flat); at the end it writes `timing-<role>.json` ([`RoleTiming`]).

use std::fs::File;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use iceoryx2::prelude::FileDescriptorBased;
use serde::{Deserialize, Serialize};
use timing::{
    DeadlineMonitor, IntervalLog, LoopStats, LoopStatsConfig, RtSettings, TimingReport, NS_PER_S,
};

use crate::error::NodeError;
use crate::wait::{Idle, IdleStep, WaitOutcome, WaitStrategy, Wakeable, MAX_INPUTS};

/// Real-time settings of a run: the scenario's `[realtime]` table (every default below).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// \[-\] the plant waits for telemetry(k) until its slot's deadline plus this fraction
    /// of the period; later telemetry is a miss (default 0.5, the budget of
    /// docs/iceoryx2.md §2(iii)).
    pub e2e_budget_fraction: f64,
    /// \[-\] attitude waits for a due guidance command until the state's publish stamp plus
    /// this fraction of the period, then keeps the command in force (default 0.25).
    pub command_wait_fraction: f64,
    /// \[periods\] input deadline of every monitor: an input stream whose publish stamps are
    /// further apart than this many periods counts a miss (default 1.5).
    pub input_deadline_periods: f64,
    /// \[s\] wall time between two intervals of the HdrHistogram interval logs (default 1).
    pub interval_log_s: f64,
    /// How a role passes the time until its input is there ([`wait_inputs_until`]):
    /// `"block"` (ppoll at once) or `"backoff"` (spin [`crate::wait::BACKOFF_SPINS`] polls,
    /// yield [`crate::wait::BACKOFF_YIELDS`] times, then ppoll; default [`DEFAULT_INPUT_WAIT`]).
    /// `"yield"` is refused: it never blocks, and under `SCHED_FIFO` a yielding role keeps
    /// its CPU from every lower-priority thread for the whole period. Written only when not
    /// the default.
    #[serde(skip_serializing_if = "is_default_input_wait")]
    pub input_wait: WaitStrategy,
    /// \[µs\] what a link to a target computer may add to the waits of a run with a remote
    /// role (`rig run --remote`, README "A role on a target computer"): the plant's wait
    /// for telemetry and attitude's wait for a due command each grow by it, because each
    /// then waits on a round trip across the link (default [`DEFAULT_LINK_ALLOWANCE_US`];
    /// an all-local run does not use it). The run reports the link's measured round trip
    /// beside it. Written only when not the default (so the hash of a scenario that does
    /// not set it, e.g. a Monte Carlo campaign's, is what it was before the key existed).
    #[serde(skip_serializing_if = "is_default_link_allowance")]
    pub link_allowance_us: f64,
    /// \[µs\] a follower (attitude, wheels) polls for its next input from this long before
    /// the input is due, instead of blocking until it is notified ([`ArrivalGrid`]): the
    /// input then finds it awake, and the chain is spared a wake-up per hop. The due time
    /// is predicted from the earlier inputs' arrivals on the tick grid. The poll (a
    /// `sched_yield` between polls) lasts until the input arrives or the e2e budget after
    /// its due time has passed; then the follower blocks as `input_wait` says. It costs
    /// that CPU time each period. 0 (the default): off, the follower waits as `input_wait`
    /// says. The plant never polls: under `SCHED_FIFO` it would keep its followers off
    /// their CPU. Written only when not 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub poll_lead_us: f64,
    /// Real-time knobs of the plant process (default: none).
    pub plant: RtSettings,
    /// Real-time knobs of the guidance process.
    pub guidance: RtSettings,
    /// Real-time knobs of the attitude process.
    pub attitude: RtSettings,
    /// Real-time knobs of the wheels process.
    pub wheels: RtSettings,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            e2e_budget_fraction: 0.5,
            command_wait_fraction: 0.25,
            input_deadline_periods: 1.5,
            interval_log_s: 1.0,
            input_wait: DEFAULT_INPUT_WAIT,
            link_allowance_us: DEFAULT_LINK_ALLOWANCE_US,
            poll_lead_us: 0.0,
            plant: RtSettings::default(),
            guidance: RtSettings::default(),
            attitude: RtSettings::default(),
            wheels: RtSettings::default(),
        }
    }
}

/// \[µs\] `[realtime] link_allowance_us` unless the scenario sets it: about twice the p99
/// round trip of the loopback link measured here (README, "A role on a target computer").
pub const DEFAULT_LINK_ALLOWANCE_US: f64 = 1000.0;

/// The real-time input wait of a run that does not choose one (`[realtime] input_wait`).
pub const DEFAULT_INPUT_WAIT: WaitStrategy = WaitStrategy::Block;

fn is_default_link_allowance(us: &f64) -> bool {
    us.to_bits() == DEFAULT_LINK_ALLOWANCE_US.to_bits()
}

fn is_zero(x: &f64) -> bool {
    x.to_bits() == 0.0f64.to_bits()
}

fn is_default_input_wait(w: &WaitStrategy) -> bool {
    *w == DEFAULT_INPUT_WAIT
}

impl RealtimeConfig {
    /// The knobs of `role`.
    pub fn settings(&self, role: ipc_types::Role) -> &RtSettings {
        use ipc_types::Role as R;
        match role {
            R::Plant => &self.plant,
            R::Guidance => &self.guidance,
            R::Attitude => &self.attitude,
            _ => &self.wheels,
        }
    }

    /// Checks the values; the error is one line naming the table, the key, the value and
    /// the allowed range (`[realtime.plant] sched_fifo_priority = 0: must be in [1, 99]`),
    /// the caller adds the file. The ranges:
    ///
    /// | key | range |
    /// |---|---|
    /// | `e2e_budget_fraction` | (0, 1] periods |
    /// | `command_wait_fraction` | (0, 1] periods |
    /// | `input_deadline_periods` | [1, 1e6] periods |
    /// | `interval_log_s` | [0.01, 3600] s |
    /// | `link_allowance_us` | [0, 1e6] µs |
    /// | `poll_lead_us` | [0, 1e6] µs, and below the period ([`RealtimeSection::check_waits`]) |
    /// | `<role>.sched_fifo_priority` | [1, 99] (absent: policy left alone) |
    /// | `<role>.cpu_affinity` | at least one CPU, each index in [0, 1023] (absent: left alone) |
    pub fn validate(&self) -> Result<(), String> {
        use ipc_types::range::{InvalidValue, Range, Value};
        let check = || -> Result<(), InvalidValue> {
            let fraction = Range::open_closed(0.0, 1.0).unit("periods");
            fraction.check("e2e_budget_fraction", self.e2e_budget_fraction)?;
            fraction.check("command_wait_fraction", self.command_wait_fraction)?;
            Range::closed(1.0, 1e6)
                .unit("periods")
                .check("input_deadline_periods", self.input_deadline_periods)?;
            Range::closed(0.01, 3600.0)
                .unit("s")
                .check("interval_log_s", self.interval_log_s)?;
            Range::closed(0.0, 1e6)
                .unit("µs")
                .check("link_allowance_us", self.link_allowance_us)?;
            Range::closed(0.0, 1e6)
                .unit("µs")
                .check("poll_lead_us", self.poll_lead_us)?;
            if self.input_wait == WaitStrategy::Yield {
                return Err(InvalidValue::relation(
                    "input_wait",
                    Value::Text("\"yield\""),
                    "\"block\" or \"backoff\" (a real-time wait must block in the end)",
                ));
            }
            for (name, s) in [
                ("plant", &self.plant),
                ("guidance", &self.guidance),
                ("attitude", &self.attitude),
                ("wheels", &self.wheels),
            ] {
                if let Some(p) = s.sched_fifo_priority {
                    Range::closed(1.0, 99.0)
                        .check_int("sched_fifo_priority", p)
                        .map_err(|e| e.within(name))?;
                }
                if let Some(c) = &s.cpu_affinity {
                    if c.is_empty() {
                        return Err(InvalidValue::relation(
                            "cpu_affinity",
                            Value::Text("[]"),
                            "a list of at least one CPU",
                        )
                        .within(name));
                    }
                    for (i, &cpu) in c.iter().enumerate() {
                        Range::closed(0.0, 1023.0)
                            .check_int("cpu_affinity", cpu as u64)
                            .map_err(|e| e.at(i).within(name))?;
                    }
                }
            }
            Ok(())
        };
        check().map_err(|e| e.within("realtime").in_table())
    }
}

/// The role file's `[realtime]` section (present only in real-time runs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeSection {
    /// \[-\] simulation seconds per wall second: the plant ticks every
    /// `control_period_s / time_scale` of wall time.
    pub time_scale: f64,
    /// The scenario's `[realtime]` settings.
    pub config: RealtimeConfig,
    /// A role of the run is on a target computer: the waits include
    /// `config.link_allowance_us` ([`Self::e2e_budget_ns`], [`Self::command_wait_ns`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub across_link: bool,
}

impl RealtimeSection {
    /// \[ns\] wall period of a tick, rounded to the nearest ns (at least 1).
    pub fn period_ns(&self, control_period_s: f64) -> u64 {
        ((control_period_s / self.time_scale) * NS_PER_S as f64)
            .round()
            .max(1.0) as u64
    }

    /// \[ns\] what the link adds to a wait (0 when every role is on this host).
    pub fn link_allowance_ns(&self) -> u64 {
        if self.across_link {
            (self.config.link_allowance_us * 1e3) as u64
        } else {
            0
        }
    }

    /// \[ns\] how long after its slot's deadline the plant waits for telemetry(k):
    /// `e2e_budget_fraction` of the period, plus the link's allowance.
    pub fn e2e_budget_ns(&self, period_ns: u64) -> u64 {
        (self.config.e2e_budget_fraction * period_ns as f64) as u64 + self.link_allowance_ns()
    }

    /// \[ns\] how long after its input's stamp attitude waits for a due command:
    /// `command_wait_fraction` of the period, plus the link's allowance.
    pub fn command_wait_ns(&self, period_ns: u64) -> u64 {
        (self.config.command_wait_fraction * period_ns as f64) as u64 + self.link_allowance_ns()
    }

    /// \[ns\] how long before its next input is due a follower starts polling for it
    /// (`poll_lead_us`; 0: it does not poll).
    pub fn poll_lead_ns(&self) -> u64 {
        (self.config.poll_lead_us * 1e3) as u64
    }

    /// Refuses waits that pass the next tick (a remote run's allowance on top of the
    /// fractions), and a poll lead of a period or more, in one line naming the keys and the
    /// period.
    pub fn check_waits(&self, period_ns: u64) -> Result<(), String> {
        if self.poll_lead_ns() >= period_ns {
            return Err(format!(
                "[realtime] poll_lead_us = {}: must be below the period ({:.0} µs), or a follower would poll all the time; lower it, or the rate",
                self.config.poll_lead_us,
                period_ns as f64 * 1e-3
            ));
        }
        for (key, wait) in [
            ("e2e_budget_fraction", self.e2e_budget_ns(period_ns)),
            ("command_wait_fraction", self.command_wait_ns(period_ns)),
        ] {
            if wait > period_ns {
                return Err(format!(
                    "[realtime] {key} with link_allowance_us = {}: a wait of {:.0} µs passes the next tick (period {:.0} µs); lower one of them, or the rate",
                    self.config.link_allowance_us,
                    wait as f64 * 1e-3,
                    period_ns as f64 * 1e-3
                ));
            }
        }
        Ok(())
    }

    /// \[ns\] input deadline of a role: `input_deadline_periods` wall periods of
    /// `period_ns` (at least 1).
    pub fn input_deadline_ns(&self, period_ns: u64) -> u64 {
        ((self.config.input_deadline_periods * period_ns as f64) as u64).max(1)
    }
}

/// The `[realtime]` section for the run `started` (`None` in lockstep); refuses a Start
/// whose mode or time scale disagrees with the role file.
pub fn section_for(
    file: &crate::RoleFile,
    started: &crate::Started,
) -> Result<Option<RealtimeSection>, NodeError> {
    let sec = file.realtime()?;
    match (&sec, started.realtime()) {
        (None, false) => Ok(None),
        (Some(s), true) if s.time_scale == started.control.time_scale => Ok(sec),
        (Some(s), true) => Err(NodeError::StartMismatch(format!(
            "run {} has time_scale {}, the role file {}",
            started.control.run_id, started.control.time_scale, s.time_scale
        ))),
        (None, true) => Err(NodeError::StartMismatch(format!(
            "run {} is a real-time run but the role file has no [realtime] section",
            started.control.run_id
        ))),
        (Some(_), false) => Err(NodeError::StartMismatch(format!(
            "run {} is a lockstep run but the role file has a [realtime] section",
            started.control.run_id
        ))),
    }
}

/// Applies `settings` to the calling thread (mlockall, affinity, SCHED_FIFO; each refused
/// one printed as a warning naming it, and the run goes on) and sets the timer slack to 1 ns.
/// Returns the warnings as lines (they go into the role's timing report).
pub fn prepare_thread(role: ipc_types::Role, settings: &RtSettings) -> Vec<String> {
    let mut out: Vec<String> = timing::rt::apply(settings)
        .into_iter()
        .map(|w| w.to_string())
        .collect();
    if let Err(e) = timing::set_timer_slack_ns(1) {
        out.push(format!(
            "timer slack 1 ns refused: {e}; continuing without it"
        ));
    }
    for w in &out {
        crate::log::stderr_line(format_args!("{}: warning: {w}", role.slug()));
    }
    out
}

/// What a follower does while its next input is not there ([`ArrivalGrid::plan`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FollowPlan {
    /// Block until the input is notified or the clock reaches this time \[ns,
    /// CLOCK_MONOTONIC\], where the poll starts.
    SleepUntil(u64),
    /// Poll: the input is due within the lead, or late within the budget.
    Poll,
    /// Wait as `[realtime] input_wait` says: no prediction yet, polling off, or the input
    /// is later than its budget.
    Wait,
}

/// A follower's prediction of when its next input arrives (`[realtime] poll_lead_us`).
///
/// The inputs of a real-time run come on the plant's tick grid, each one some delay after
/// its slot. Input `k`'s arrival offset is `arrival_k − k·period`, read on this host's
/// clock (so the publisher's clock does not enter); tick `k` is predicted due at the lowest
/// offset of the last [`ARRIVAL_WINDOW`] inputs plus `k·period`. A window rather than the
/// lowest offset ever: when the plant falls more than a period behind, its pacer skips the
/// slot (`KeepGrid`) and every later tick comes one period later than its number says; a
/// clock that runs apart from the publisher's (a target computer) drifts the offsets too.
/// The window forgets both within [`ARRIVAL_WINDOW`] inputs. One late input, not a
/// minimum, changes nothing. Pure: no clock, no I/O, no allocation.
#[derive(Debug, Clone, Copy)]
pub struct ArrivalGrid {
    period_ns: i128,
    lead_ns: i128,
    budget_ns: i128,
    /// The arrival offsets of the last inputs \[ns\] (`filled` of them, a ring at `next`).
    offsets: [i128; ARRIVAL_WINDOW],
    filled: usize,
    next: usize,
    /// The highest tick seen, and the lowest offset of the window.
    last: Option<(u64, i128)>,
}

/// Inputs over which [`ArrivalGrid`] takes its lowest arrival offset.
pub const ARRIVAL_WINDOW: usize = 32;

impl ArrivalGrid {
    /// A grid of `period_ns`, polling from `lead_ns` before an input is due until
    /// `budget_ns` after (`lead_ns = 0`: never polls).
    pub fn new(period_ns: u64, lead_ns: u64, budget_ns: u64) -> Self {
        Self {
            period_ns: i128::from(period_ns),
            lead_ns: i128::from(lead_ns),
            budget_ns: i128::from(budget_ns),
            offsets: [0; ARRIVAL_WINDOW],
            filled: 0,
            next: 0,
            last: None,
        }
    }

    /// The grid polls at all (a lead above 0).
    pub fn polls(&self) -> bool {
        self.lead_ns > 0
    }

    /// Input `tick` arrived at `arrived_ns` (CLOCK_MONOTONIC of this host).
    pub fn on_arrival(&mut self, tick: u64, arrived_ns: u64) {
        self.offsets[self.next] = i128::from(arrived_ns) - i128::from(tick) * self.period_ns;
        self.next = (self.next + 1) % ARRIVAL_WINDOW;
        self.filled = (self.filled + 1).min(ARRIVAL_WINDOW);
        let lowest = self.offsets[..self.filled]
            .iter()
            .copied()
            .min()
            .unwrap_or(0);
        let k = self.last.map_or(tick, |(k, _)| k.max(tick));
        self.last = Some((k, lowest));
    }

    /// \[ns\] when input `tick` is due, once an input was seen (None before, or before
    /// the clock's zero).
    pub fn due_ns(&self, tick: u64) -> Option<u64> {
        let (_, o) = self.last?;
        u64::try_from(o + i128::from(tick) * self.period_ns).ok()
    }

    /// Where `at_ns` falls against input `tick`'s poll window `[due − lead, due + budget]`:
    /// before it (`Less`), inside (`Equal`) or after (`Greater`); None when the grid does
    /// not poll or has no prediction yet.
    pub fn window(&self, tick: u64, at_ns: u64) -> Option<core::cmp::Ordering> {
        if !self.polls() {
            return None;
        }
        let due = i128::from(self.due_ns(tick)?);
        let at = i128::from(at_ns);
        Some(if at < due - self.lead_ns {
            core::cmp::Ordering::Less
        } else if at <= due + self.budget_ns {
            core::cmp::Ordering::Equal
        } else {
            core::cmp::Ordering::Greater
        })
    }

    /// What to do at `now_ns` while the input after the last one seen is not there: its
    /// [`Self::window`] read as a plan.
    pub fn plan(&self, now_ns: u64) -> FollowPlan {
        let Some((k, _)) = self.last else {
            return FollowPlan::Wait;
        };
        match (self.window(k + 1, now_ns), self.due_ns(k + 1)) {
            (Some(core::cmp::Ordering::Less), Some(due)) => {
                FollowPlan::SleepUntil((i128::from(due) - self.lead_ns) as u64)
            }
            (Some(core::cmp::Ordering::Equal), _) => FollowPlan::Poll,
            _ => FollowPlan::Wait,
        }
    }
}

/// One idle step of a real-time wait after an empty poll of `inputs`, under `idle`'s
/// strategy (`[realtime] input_wait`): a spin or a yield returns at once with nothing fired
/// (the caller polls again); once the strategy blocks, waits until one of `inputs` has a
/// notification or the clock reaches `deadline_ns` (CLOCK_MONOTONIC, ns precision through
/// `ppoll`) and consumes the notifications of the inputs that fired (as
/// [`crate::Waiter::wait`] does). Returns at once when the deadline has passed. Signals are
/// not reported here (`signal` stays false): the caller polls its control waiter at
/// heartbeat rate. Allocation-free.
pub fn wait_inputs_until(
    inputs: &[&dyn Wakeable],
    idle: &mut Idle,
    now_ns: u64,
    deadline_ns: u64,
) -> Result<WaitOutcome, NodeError> {
    let mut out = WaitOutcome::default();
    if idle.step() == IdleStep::Poll {
        return Ok(out);
    }
    if inputs.len() > MAX_INPUTS {
        return Err(NodeError::Protocol(format!(
            "{} inputs on one wait, at most {MAX_INPUTS}",
            inputs.len()
        )));
    }
    let mut fds = [libc::pollfd {
        fd: -1,
        events: 0,
        revents: 0,
    }; MAX_INPUTS];
    for (slot, input) in fds.iter_mut().zip(inputs) {
        // SAFETY: the descriptor belongs to the listener, which outlives this call; it is only
        // polled, never closed.
        slot.fd = unsafe { input.listener().file_descriptor().native_handle() };
        slot.events = libc::POLLIN;
    }
    let left = deadline_ns.saturating_sub(now_ns);
    let ts = libc::timespec {
        tv_sec: (left / NS_PER_S) as libc::time_t,
        tv_nsec: (left % NS_PER_S) as libc::c_long,
    };
    // SAFETY: `fds` holds `inputs.len()` valid pollfd entries; `ts` is a valid timespec; no
    // signal mask is passed.
    let rc = unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            inputs.len() as libc::nfds_t,
            &ts,
            core::ptr::null(),
        )
    };
    if rc < 0 {
        let e = std::io::Error::last_os_error();
        if e.kind() == std::io::ErrorKind::Interrupted {
            return Ok(out);
        }
        return Err(NodeError::ipc("ppoll on the input listeners", e));
    }
    for (i, input) in inputs.iter().enumerate() {
        if fds[i].revents != 0 {
            out.fired[i] = true;
            out.notes[i] = input.consume()?;
        }
    }
    Ok(out)
}

/// What one role's process measured in a real-time run: `timing-<role>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoleTiming {
    /// The role (`plant`, `guidance`, `attitude`, `wheels`).
    pub role: String,
    /// What each metric means for this role (one line).
    pub meaning: String,
    /// The loop statistics: lateness, compute, end-to-end, misses, input monitors.
    pub report: TimingReport,
    /// Real-time settings the host refused (the warnings printed at start).
    pub rt_warnings: Vec<String>,
    /// Role-specific counters (`zoh_ticks`, `late_telemetry`, `skipped_states`,
    /// `command_misses`, `late_commands`, ...).
    pub counters: std::collections::BTreeMap<String, u64>,
    /// The misses the role logged with their time (the plant: every ZOH tick), at most
    /// [`MISS_LOG_CAPACITY`]; `rig soak` attributes them to host steal.
    #[serde(default)]
    pub miss_events: Vec<timing::MissEvent>,
    /// Misses beyond [`MISS_LOG_CAPACITY`], counted but not logged.
    #[serde(default)]
    pub miss_events_dropped: u64,
    /// \[ns\] CLOCK_MONOTONIC at the loop's start: the base of the interval log's times
    /// (`timing-<role>.hlog`), so a miss's `t_ns` goes on the same axis (0 in files written
    /// before the field).
    #[serde(default)]
    pub start_monotonic_ns: u64,
}

/// Misses one role logs with their time (allocated before the loop; 16 bytes each).
pub const MISS_LOG_CAPACITY: usize = 65_536;

/// File name of a role's timing report inside the run folder.
pub fn timing_file_name(role: ipc_types::Role) -> String {
    format!("timing-{}.json", role.slug())
}

/// File name of a role's HdrHistogram interval log inside the run folder.
pub fn hlog_file_name(role: ipc_types::Role) -> String {
    format!("timing-{}.hlog", role.slug())
}

fn timing_err(e: timing::TimingError) -> NodeError {
    NodeError::Model(format!("timing: {e}"))
}

/// A role's loop statistics and its interval log (see the [module docs](self)).
pub struct RtRecorder {
    role: ipc_types::Role,
    /// The statistics (record into them on the per-tick path; allocation-free).
    pub stats: LoopStats,
    log: IntervalLog,
    log_file: File,
    log_path: PathBuf,
    dir: PathBuf,
    interval_ns: u64,
    next_flush_ns: u64,
    start_ns: u64,
    misses: Vec<timing::MissEvent>,
    misses_dropped: u64,
}

impl RtRecorder {
    /// Statistics of a loop of period `period_ns` starting at `start_ns` (CLOCK_MONOTONIC),
    /// the interval log created in `dir` (`timing-<role>.hlog`), its buffers sized for the
    /// fullest interval (`IntervalLog::prewarm`, some ms): create it before the loop's clock
    /// starts.
    pub fn new(
        role: ipc_types::Role,
        dir: &Path,
        period_ns: u64,
        start_ns: u64,
        interval_log_s: f64,
        comment: &str,
    ) -> Result<Self, NodeError> {
        let stats =
            LoopStats::new(&LoopStatsConfig::default(), period_ns, start_ns).map_err(timing_err)?;
        let mut log = IntervalLog::new(std::time::SystemTime::now(), start_ns, comment)
            .map_err(timing_err)?;
        // Buffers sized for the fullest interval now, not grown during the run.
        log.prewarm(stats.histogram(timing::Metric::Lateness), 3)
            .map_err(timing_err)?;
        let log_path = dir.join(hlog_file_name(role));
        let log_file = File::create(&log_path).map_err(|source| NodeError::Io {
            path: log_path.clone(),
            source,
        })?;
        let interval_ns = ((interval_log_s * NS_PER_S as f64) as u64).max(1);
        Ok(Self {
            role,
            stats,
            log,
            log_file,
            log_path,
            dir: dir.to_path_buf(),
            interval_ns,
            next_flush_ns: start_ns.saturating_add(interval_ns),
            start_ns,
            misses: Vec::with_capacity(MISS_LOG_CAPACITY),
            misses_dropped: 0,
        })
    }

    /// Logs a miss at `t_ns` (allocation-free: beyond [`MISS_LOG_CAPACITY`] it is only
    /// counted). `late_wakeup`: the role woke only after its budget had run out.
    pub fn log_miss(&mut self, t_ns: u64, late_wakeup: bool) {
        if self.misses.len() < MISS_LOG_CAPACITY {
            self.misses.push(timing::MissEvent { t_ns, late_wakeup });
        } else {
            self.misses_dropped += 1;
        }
    }

    /// Closes the interval and appends it to the log file when `interval_log_s` has passed
    /// (a few hundred µs of serialising once a second; call it after a tick's work).
    pub fn maybe_flush(&mut self, now_ns: u64) -> Result<(), NodeError> {
        if now_ns < self.next_flush_ns {
            return Ok(());
        }
        self.next_flush_ns = now_ns.saturating_add(self.interval_ns);
        self.flush(now_ns)
    }

    fn flush(&mut self, now_ns: u64) -> Result<(), NodeError> {
        self.stats
            .end_interval(now_ns, &mut self.log)
            .map_err(timing_err)?;
        self.log.drain_to(&mut self.log_file).map_err(timing_err)?;
        Ok(())
    }

    /// Closes the last interval and writes `timing-<role>.json`.
    pub fn finish(
        mut self,
        now_ns: u64,
        meaning: &str,
        monitors: &[(&str, &DeadlineMonitor)],
        rt_warnings: Vec<String>,
        counters: &[(&str, u64)],
    ) -> Result<RoleTiming, NodeError> {
        self.flush(now_ns)?;
        self.log_file.flush().map_err(|source| NodeError::Io {
            path: self.log_path.clone(),
            source,
        })?;
        let t = RoleTiming {
            role: self.role.slug().to_string(),
            meaning: meaning.to_string(),
            report: TimingReport::from_stats(&self.stats, monitors),
            rt_warnings,
            counters: counters
                .iter()
                .map(|(k, v)| ((*k).to_string(), *v))
                .collect(),
            miss_events: std::mem::take(&mut self.misses),
            miss_events_dropped: self.misses_dropped,
            start_monotonic_ns: self.start_ns,
        };
        let p = self.dir.join(timing_file_name(self.role));
        let text = serde_json::to_string_pretty(&t)
            .map_err(|e| NodeError::Model(format!("timing report JSON: {e}")))?;
        std::fs::write(&p, text).map_err(|source| NodeError::Io { path: p, source })?;
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_values_are_named() {
        let c = RealtimeConfig::default();
        assert_eq!(c.validate(), Ok(()));
        let mut b = c.clone();
        b.e2e_budget_fraction = 1.5;
        let e = b.validate().unwrap_err();
        assert!(
            e.contains("e2e_budget_fraction") && e.contains("1.5"),
            "{e}"
        );
        let mut b = c.clone();
        b.attitude.sched_fifo_priority = Some(0);
        let e = b.validate().unwrap_err();
        assert!(
            e.contains("realtime.attitude") && e.contains("sched_fifo_priority") && e.contains('0'),
            "{e}"
        );
        let mut b = c.clone();
        b.wheels.cpu_affinity = Some(vec![]);
        assert!(b.validate().unwrap_err().contains("cpu_affinity"));
        // A real-time wait must block in the end: yield is refused, the others are fine.
        let mut b = c;
        b.input_wait = WaitStrategy::Yield;
        let e = b.validate().unwrap_err();
        assert!(
            e.starts_with("[realtime] input_wait = \"yield\": must be \"block\" or \"backoff\""),
            "{e}"
        );
        b.input_wait = WaitStrategy::Backoff;
        assert_eq!(b.validate(), Ok(()));
    }

    #[test]
    fn period_is_control_period_over_time_scale() {
        let s = RealtimeSection {
            time_scale: 100.0,
            config: RealtimeConfig::default(),
            across_link: false,
        };
        assert_eq!(s.period_ns(1.0), 10_000_000);
        let s = RealtimeSection {
            time_scale: 1000.0,
            config: RealtimeConfig::default(),
            across_link: false,
        };
        assert_eq!(s.period_ns(1.0), 1_000_000);
        assert_eq!(s.period_ns(0.1), 100_000);
    }

    #[test]
    fn a_run_across_a_link_waits_the_allowance_longer_and_refuses_waits_past_the_tick() {
        // 1 kHz: period 1 ms; the fractions 0.5 and 0.25 give 500 and 250 µs.
        let mut s = RealtimeSection {
            time_scale: 1000.0,
            config: RealtimeConfig::default(),
            across_link: false,
        };
        let p = s.period_ns(1.0);
        assert_eq!(
            (s.e2e_budget_ns(p), s.command_wait_ns(p)),
            (500_000, 250_000)
        );
        s.config.link_allowance_us = 400.0;
        assert_eq!(s.e2e_budget_ns(p), 500_000, "all local: no allowance");
        s.across_link = true;
        assert_eq!(
            (s.e2e_budget_ns(p), s.command_wait_ns(p)),
            (900_000, 650_000)
        );
        assert_eq!(s.check_waits(p), Ok(()));
        s.config.link_allowance_us = DEFAULT_LINK_ALLOWANCE_US;
        let e = s.check_waits(p).unwrap_err();
        assert!(
            e.contains("e2e_budget_fraction")
                && e.contains("1500 µs")
                && e.contains("period 1000 µs"),
            "{e}"
        );
        // 100 Hz: the default allowance fits.
        s.time_scale = 100.0;
        assert_eq!(s.check_waits(s.period_ns(1.0)), Ok(()));
        let c = RealtimeConfig {
            link_allowance_us: -1.0,
            ..RealtimeConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("link_allowance_us"));
    }

    #[test]
    fn section_round_trips_through_toml() {
        let mut c = RealtimeConfig::default();
        c.plant.sched_fifo_priority = Some(80);
        c.plant.cpu_affinity = Some(vec![1]);
        c.plant.mlockall = true;
        let s = RealtimeSection {
            time_scale: 123.25,
            config: c,
            across_link: false,
        };
        let text = toml::to_string(&s).expect("toml");
        assert!(
            !text.contains("input_wait"),
            "the default is not written:\n{text}"
        );
        let back: RealtimeSection = toml::from_str(&text).expect("parse");
        assert_eq!(back, s);
        let mut s = s;
        s.config.input_wait = WaitStrategy::Backoff;
        let text = toml::to_string(&s).expect("toml");
        assert!(text.contains("input_wait = \"backoff\""), "{text}");
        assert!(
            !text.contains("link_allowance_us") && !text.contains("across_link"),
            "defaults are not written:\n{text}"
        );
        let back: RealtimeSection = toml::from_str(&text).expect("parse");
        assert_eq!(back, s);
        s.config.link_allowance_us = 400.0;
        s.across_link = true;
        let text = toml::to_string(&s).expect("toml");
        assert!(
            text.contains("link_allowance_us = 400") && text.contains("across_link = true"),
            "{text}"
        );
        let back: RealtimeSection = toml::from_str(&text).expect("parse");
        assert_eq!(back, s);
    }

    #[test]
    fn a_poll_lead_is_checked_and_written_only_when_set() {
        let mut s = RealtimeSection {
            time_scale: 1000.0,
            config: RealtimeConfig::default(),
            across_link: false,
        };
        let p = s.period_ns(1.0); // 1 ms
        assert_eq!(s.poll_lead_ns(), 0);
        assert!(!toml::to_string(&s).expect("toml").contains("poll_lead_us"));
        s.config.poll_lead_us = 200.0;
        assert_eq!((s.poll_lead_ns(), s.check_waits(p)), (200_000, Ok(())));
        let text = toml::to_string(&s).expect("toml");
        assert!(text.contains("poll_lead_us = 200"), "{text}");
        assert_eq!(toml::from_str::<RealtimeSection>(&text).expect("parse"), s);
        s.config.poll_lead_us = 1000.0;
        let e = s.check_waits(p).unwrap_err();
        assert!(
            e.starts_with("[realtime] poll_lead_us = 1000: must be below the period (1000 µs)"),
            "{e}"
        );
        for bad in [-1.0, f64::NAN, 2e6] {
            let c = RealtimeConfig {
                poll_lead_us: bad,
                ..RealtimeConfig::default()
            };
            let e = c.validate().unwrap_err();
            assert!(e.contains("[realtime] poll_lead_us"), "{bad}: {e}");
        }
    }

    /// Arrivals at `origin + k·period + delay_k`: the grid predicts the next one at the
    /// lowest delay of the window, and plans sleep, poll, wait around it.
    #[test]
    fn the_arrival_grid_predicts_the_next_input_from_the_lowest_offset_and_plans_around_it() {
        const P: u64 = 10_000_000; // 100 Hz
        let (origin, lead, budget) = (5_000_000_000u64, 200_000, 5_000_000);
        let mut g = ArrivalGrid::new(P, lead, budget);
        assert_eq!(
            g.plan(origin),
            FollowPlan::Wait,
            "nothing seen: no prediction"
        );
        // Delays of 40–90 µs, the lowest 40 µs at tick 3; tick 5 arrives 2 ms late.
        let delays = [70_000, 55_000, 90_000, 40_000, 60_000, 2_000_000, 65_000];
        for (k, d) in delays.iter().enumerate() {
            g.on_arrival(k as u64, origin + k as u64 * P + d);
        }
        let k = delays.len() as u64; // the next tick
        let due = g.due_ns(k).expect("due");
        assert_eq!(due, origin + k * P + 40_000);
        assert_eq!(g.plan(due - lead - 1), FollowPlan::SleepUntil(due - lead));
        assert_eq!(g.plan(due - lead), FollowPlan::Poll);
        assert_eq!(g.plan(due + budget), FollowPlan::Poll);
        assert_eq!(
            g.plan(due + budget + 1),
            FollowPlan::Wait,
            "later than its budget"
        );
        use core::cmp::Ordering::{Equal, Greater, Less};
        assert_eq!(g.window(k, due - lead - 1), Some(Less));
        assert_eq!(g.window(k, due - lead), Some(Equal));
        assert_eq!(g.window(k, due + budget), Some(Equal));
        assert_eq!(g.window(k, due + budget + 1), Some(Greater));
        // The lowest delay leaves the window after ARRIVAL_WINDOW inputs.
        for j in 0..ARRIVAL_WINDOW as u64 {
            g.on_arrival(k + j, origin + (k + j) * P + 50_000 + j);
        }
        let k = k + ARRIVAL_WINDOW as u64;
        assert_eq!(g.due_ns(k), Some(origin + k * P + 50_000));
        // Lead 0: never polls.
        let mut off = ArrivalGrid::new(P, 0, budget);
        off.on_arrival(0, origin);
        assert_eq!(off.plan(origin + P), FollowPlan::Wait);
        assert_eq!(off.window(1, origin + P), None);
    }

    /// A plant that fell behind skips a slot: every later tick comes one period later than
    /// its number says. The grid follows within its window; before, the input comes after
    /// the poll (a wasted poll per tick, never a wrong input).
    #[test]
    fn the_arrival_grid_follows_a_skipped_slot_and_a_clock_that_runs_apart() {
        const P: u64 = 1_000_000; // 1 kHz
        let (lead, budget) = (100_000, 500_000);
        let mut g = ArrivalGrid::new(P, lead, budget);
        let base = 1_000_000_000u64;
        for k in 0..100u64 {
            g.on_arrival(k, base + k * P + 30_000);
        }
        // From tick 100 on, each tick one slot later.
        let at = |k: u64| base + (k + 1) * P + 30_000;
        g.on_arrival(100, at(100));
        assert_eq!(
            g.plan(at(101) - 1),
            FollowPlan::Wait,
            "one period early: after the poll"
        );
        for k in 101..100 + ARRIVAL_WINDOW as u64 {
            g.on_arrival(k, at(k));
        }
        let k = 100 + ARRIVAL_WINDOW as u64;
        assert_eq!(g.due_ns(k), Some(at(k)), "on the new grid");
        assert_eq!(g.plan(at(k) - lead / 2), FollowPlan::Poll);
        // The arrivals drift 50 ns later each tick (50 ppm): the prediction stays within the
        // window's drift of the truth, and never after it.
        let mut d = ArrivalGrid::new(P, lead, budget);
        for k in 0..10_000u64 {
            d.on_arrival(k, base + k * P + 30_000 + 50 * k);
        }
        let truth = base + 10_000 * P + 30_000 + 50 * 10_000;
        let due = d.due_ns(10_000).expect("due");
        assert!(
            due <= truth && truth - due <= 50 * ARRIVAL_WINDOW as u64,
            "{due} {truth}"
        );
        // A resumed run: tick 5e6 at 1 ms is later than this clock has run (offset < 0).
        let mut r = ArrivalGrid::new(P, lead, budget);
        let t0 = 2_000_000_000u64; // 2 s after boot
        r.on_arrival(5_000_000, t0);
        assert_eq!(r.due_ns(5_000_001), Some(t0 + P));
        assert_eq!(r.plan(t0), FollowPlan::SleepUntil(t0 + P - lead));
    }
}
