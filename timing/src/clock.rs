//! Clocks: the [`Clock`] trait, the real [`MonotonicClock`] and the test [`FakeClock`], plus the
//! Linux timer slack setting that decides how precisely a sleeping thread is woken.

use std::sync::atomic::{AtomicU64, Ordering};

use crate::{TimingError, NS_PER_S};

/// A monotonic time source that can also put the caller to sleep until an absolute time.
///
/// Times are nanoseconds on the clock's own monotonic axis (for [`MonotonicClock`], nanoseconds
/// of `CLOCK_MONOTONIC`, i.e. since boot). Methods take `&self` so a loop body can hold the same
/// clock the pacer sleeps on (e.g. to inject a delay into a [`FakeClock`]).
pub trait Clock {
    /// Current time (ns), never decreasing.
    fn now_ns(&self) -> u64;

    /// Sleep until `now_ns() >= deadline_ns`. Returns at once if the deadline has passed.
    /// Must not return early (interrupted sleeps are resumed).
    fn sleep_until(&self, deadline_ns: u64) -> Result<(), TimingError>;
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
    fn sleep_until(&self, deadline_ns: u64) -> Result<(), TimingError> {
        (**self).sleep_until(deadline_ns)
    }
}

impl<C: Clock + ?Sized> Clock for std::sync::Arc<C> {
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
    fn sleep_until(&self, deadline_ns: u64) -> Result<(), TimingError> {
        (**self).sleep_until(deadline_ns)
    }
}

/// `CLOCK_MONOTONIC` read with `clock_gettime`, slept on with
/// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ..)` (absolute deadlines, so a late wake-up
/// never shifts the next one). `EINTR` is retried with the same absolute deadline.
///
/// How late the kernel wakes the thread depends on the thread's timer slack (default 50 µs):
/// call [`set_timer_slack_ns`]`(1)` on the paced thread (SCHED_FIFO threads have no slack).
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    _private: (),
}

impl MonotonicClock {
    /// Check once that `CLOCK_MONOTONIC` can be read, so [`Clock::now_ns`] need not fail later.
    pub fn new() -> Result<Self, TimingError> {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        if rc != 0 {
            return Err(TimingError::last_os("clock_gettime(CLOCK_MONOTONIC)"));
        }
        Ok(MonotonicClock { _private: () })
    }

    /// Resolution of `CLOCK_MONOTONIC` as reported by `clock_getres` (ns).
    pub fn resolution_ns(&self) -> Result<u64, TimingError> {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
        let rc = unsafe { libc::clock_getres(libc::CLOCK_MONOTONIC, &mut ts) };
        if rc != 0 {
            return Err(TimingError::last_os("clock_getres(CLOCK_MONOTONIC)"));
        }
        Ok(timespec_to_ns(&ts))
    }
}

/// Convert a non-negative timespec to nanoseconds (negative fields, which CLOCK_MONOTONIC never
/// produces, map to 0).
fn timespec_to_ns(ts: &libc::timespec) -> u64 {
    let s = u64::try_from(ts.tv_sec).unwrap_or(0);
    let ns = u64::try_from(ts.tv_nsec).unwrap_or(0);
    s.saturating_mul(NS_PER_S).saturating_add(ns)
}

/// Convert nanoseconds to a timespec (saturating at the largest `time_t`).
fn ns_to_timespec(t_ns: u64) -> libc::timespec {
    let secs = t_ns / NS_PER_S;
    let nsec = t_ns % NS_PER_S;
    libc::timespec {
        tv_sec: libc::time_t::try_from(secs).unwrap_or(libc::time_t::MAX),
        // nsec < 1e9 always fits a c_long.
        tv_nsec: nsec as libc::c_long,
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec. CLOCK_MONOTONIC was checked in `new`, and
        // with a valid pointer and clock id clock_gettime cannot fail (EFAULT/EINVAL only).
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        timespec_to_ns(&ts)
    }

    fn sleep_until(&self, deadline_ns: u64) -> Result<(), TimingError> {
        let ts = ns_to_timespec(deadline_ns);
        loop {
            // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with
            // TIMER_ABSTIME (it is unused for absolute sleeps).
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            match rc {
                0 => return Ok(()),
                libc::EINTR => continue, // a signal: sleep again to the same absolute deadline
                code => {
                    return Err(TimingError::from_code(
                        "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)",
                        code,
                    ))
                }
            }
        }
    }
}

/// A clock for tests: time moves only when told ([`advance_ns`](FakeClock::advance_ns),
/// [`advance_to_ns`](FakeClock::advance_to_ns)) or when slept on — sleeping to a deadline jumps
/// the clock to `max(now, deadline) + oversleep_ns`, where the oversleep (default 0) stands in
/// for the kernel's wake-up latency.
///
/// Thread-safe (atomics), so it can be shared with `Arc` between a loop and a test driver.
#[derive(Debug, Default)]
pub struct FakeClock {
    now_ns: AtomicU64,
    oversleep_ns: AtomicU64,
    sleeps: AtomicU64,
}

/// A simulated clock: the same type as [`FakeClock`]. A lockstep run that wants the pacing code
/// without wall-clock waits drives it by simulation time (`advance_to_ns(t_sim_ns)`).
pub type SimClock = FakeClock;

impl FakeClock {
    /// A fake clock reading `start_ns`, with no oversleep.
    pub fn new(start_ns: u64) -> Self {
        FakeClock {
            now_ns: AtomicU64::new(start_ns),
            oversleep_ns: AtomicU64::new(0),
            sleeps: AtomicU64::new(0),
        }
    }

    /// Move time forward by `dt_ns` (saturating at `u64::MAX`).
    pub fn advance_ns(&self, dt_ns: u64) {
        // fetch_update never fails with a closure that always returns Some.
        let _ = self
            .now_ns
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |t| {
                Some(t.saturating_add(dt_ns))
            });
    }

    /// Move time forward to `t_ns`; a `t_ns` in the past leaves the clock unchanged (the clock is
    /// monotonic).
    pub fn advance_to_ns(&self, t_ns: u64) {
        self.now_ns.fetch_max(t_ns, Ordering::SeqCst);
    }

    /// Set how much later than its deadline every subsequent sleep wakes (ns).
    pub fn set_oversleep_ns(&self, oversleep_ns: u64) {
        self.oversleep_ns.store(oversleep_ns, Ordering::SeqCst);
    }

    /// Number of `sleep_until` calls that had to wait (deadline in the future).
    pub fn sleeps(&self) -> u64 {
        self.sleeps.load(Ordering::SeqCst)
    }
}

impl Clock for FakeClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::SeqCst)
    }

    fn sleep_until(&self, deadline_ns: u64) -> Result<(), TimingError> {
        let now = self.now_ns();
        if deadline_ns > now {
            self.sleeps.fetch_add(1, Ordering::SeqCst);
            let over = self.oversleep_ns.load(Ordering::SeqCst);
            self.advance_to_ns(deadline_ns.saturating_add(over));
        }
        Ok(())
    }
}

/// Set the calling thread's timer slack (`prctl(PR_SET_TIMERSLACK)`) (ns).
///
/// The kernel may delay a timer wake-up by up to the slack to batch wake-ups; the default is
/// 50 µs. On this VM, slack 1 ns cut the 1 kHz wake-up lateness p50 from ~88 µs to 37 µs
/// (docs/iceoryx2.md §2(iii)). `0` is refused because for PR_SET_TIMERSLACK it means "reset to the
/// default", not "no slack"; use 1. Threads created afterwards inherit the value.
pub fn set_timer_slack_ns(slack_ns: u64) -> Result<(), TimingError> {
    if slack_ns == 0 {
        return Err(TimingError::InvalidArgument {
            what: "timer slack",
            detail: "0 resets the slack to the default (50 µs); use 1 ns for the lowest".into(),
        });
    }
    let arg = libc::c_ulong::try_from(slack_ns).map_err(|_| TimingError::InvalidArgument {
        what: "timer slack",
        detail: format!("{slack_ns} ns does not fit an unsigned long"),
    })?;
    // SAFETY: PR_SET_TIMERSLACK takes one unsigned long argument; the rest are ignored.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, arg, 0, 0, 0) };
    if rc != 0 {
        return Err(TimingError::last_os("prctl(PR_SET_TIMERSLACK)"));
    }
    Ok(())
}

/// The calling thread's timer slack (`prctl(PR_GET_TIMERSLACK)`) (ns).
pub fn timer_slack_ns() -> Result<u64, TimingError> {
    // SAFETY: PR_GET_TIMERSLACK takes no arguments and returns the slack.
    let rc = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    if rc < 0 {
        return Err(TimingError::last_os("prctl(PR_GET_TIMERSLACK)"));
    }
    // rc >= 0 was checked above.
    Ok(rc as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fake_clock_moves_only_when_told_or_slept_on() {
        let c = FakeClock::new(100);
        assert_eq!(c.now_ns(), 100);
        assert_eq!(c.now_ns(), 100, "reading must not advance time");
        c.advance_ns(5);
        assert_eq!(c.now_ns(), 105);
        c.advance_to_ns(50); // in the past: ignored, the clock is monotonic
        assert_eq!(c.now_ns(), 105);
        c.sleep_until(200).unwrap();
        assert_eq!(c.now_ns(), 200);
        assert_eq!(c.sleeps(), 1);
        c.sleep_until(150).unwrap(); // past deadline: returns at once, no time passes
        assert_eq!(c.now_ns(), 200);
        assert_eq!(c.sleeps(), 1);
        c.set_oversleep_ns(7);
        c.sleep_until(300).unwrap();
        assert_eq!(c.now_ns(), 307);
    }

    #[test]
    fn timespec_conversion_round_trips() {
        // Truth: the definition ns = s·1e9 + nsec.
        for t in [0_u64, 1, 999_999_999, 1_000_000_000, 1_234_567_890_123] {
            assert_eq!(timespec_to_ns(&ns_to_timespec(t)), t);
        }
    }

    #[test]
    fn monotonic_clock_never_goes_back_and_sleeps_at_least_to_the_deadline() {
        let c = MonotonicClock::new().unwrap();
        let mut prev = c.now_ns();
        for _ in 0..1000 {
            let t = c.now_ns();
            assert!(t >= prev, "CLOCK_MONOTONIC went back: {prev} -> {t}");
            prev = t;
        }
        // clock_nanosleep(TIMER_ABSTIME) must not return before the deadline (POSIX); no upper
        // bound is asserted (shared, noisy machine).
        let deadline = c.now_ns() + 2_000_000;
        c.sleep_until(deadline).unwrap();
        assert!(c.now_ns() >= deadline);
        // A past deadline returns without error.
        c.sleep_until(deadline - 1_000_000).unwrap();
        assert!(c.resolution_ns().unwrap() >= 1);
    }

    #[test]
    fn timer_slack_is_set_and_read_back() {
        // Run in a fresh thread so the test thread's slack is left alone.
        std::thread::spawn(|| {
            set_timer_slack_ns(1).unwrap();
            assert_eq!(timer_slack_ns().unwrap(), 1);
            set_timer_slack_ns(20_000).unwrap();
            assert_eq!(timer_slack_ns().unwrap(), 20_000);
            assert!(matches!(
                set_timer_slack_ns(0),
                Err(TimingError::InvalidArgument { .. })
            ));
        })
        .join()
        .unwrap();
    }
}
