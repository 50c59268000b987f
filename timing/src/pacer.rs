//! Absolute-deadline periodic pacing.
//!
//! Slot `k` of the grid has the deadline `origin_ns + k·period_ns`, computed by one
//! multiplication, so rounding and late wake-ups never accumulate into drift (a relative
//! `sleep(period)` loop drifts by the sum of its wake-up latencies and compute times).
//!
//! # Overrun policy
//! A tick is *late* by `lateness_ns = woke_ns − deadline_ns`. When the lateness reaches a whole
//! period, later slots' deadlines have already passed too. The pacer never runs those slots
//! back to back (that is the coalescing the iceoryx2 WaitSet interval does): with
//! `m = ⌊lateness_ns / period_ns⌋`, the current tick runs at once, the `m` slots after it are
//! **missed** (reported in [`Tick::missed_slots`] and counted), and the next tick waits for the
//! first deadline still in the future. What happens to the grid is the [`OverrunPolicy`]:
//! * [`OverrunPolicy::KeepGrid`] (default): the grid keeps its phase; the next deadline is
//!   `origin + (k + m + 1)·period`. Wall-clock slot `k` always means the same instant, which is
//!   what the plant needs to keep simulation time tied to wall time (`t_sim = k·period·scale`).
//! * [`OverrunPolicy::Rephase`]: the grid restarts at the late wake-up; the next deadline is
//!   `woke + period` and slot numbering continues with `k + 1`. Use it when only the spacing
//!   between ticks matters.
//!
//! A lateness under one period is no miss: the tick runs late and the next deadline is the
//! next grid slot.

use crate::clock::Clock;
use crate::stats::LoopStats;
use crate::TimingError;

/// What the pacer does to its grid after a tick that was late by at least one period.
/// See the [module docs](self).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OverrunPolicy {
    /// Skip the missed slots and stay on the original grid (default).
    #[default]
    KeepGrid,
    /// Skip the missed slots and restart the grid one period after the late wake-up.
    Rephase,
}

/// One wake-up of a [`Pacer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Number of ticks returned before this one (0, 1, 2, ...).
    pub seq: u64,
    /// Grid slot this tick serves; `deadline_ns = origin_ns + slot·period_ns` of the current phase.
    pub slot: u64,
    /// The absolute deadline this tick waited for [ns, clock axis].
    pub deadline_ns: u64,
    /// When the tick started: the clock after the sleep returned [ns, clock axis].
    pub woke_ns: u64,
    /// `woke_ns − deadline_ns` (ns) (≥ 0: absolute sleeps never return early).
    pub lateness_ns: u64,
    /// Slots after this one whose deadlines had passed by `woke_ns` and that will get no tick.
    pub missed_slots: u64,
    /// The deadline had already passed when [`Pacer::wait`] was called (the previous tick's
    /// work overran), so the pacer did not sleep.
    pub overrun: bool,
}

/// Absolute-deadline periodic pacer. See the [module docs](self) for the grid and the
/// overrun policy. It owns no clock: each [`wait`](Pacer::wait) is given one, so the loop body
/// can use the same clock.
#[derive(Debug, Clone)]
pub struct Pacer {
    period_ns: u64,
    origin_ns: u64,
    next_slot: u64,
    policy: OverrunPolicy,
    ticks: u64,
    missed_slots: u64,
    overruns: u64,
    rephases: u64,
}

impl Pacer {
    /// A pacer with period `period_ns` (ns) whose slot 0 is due at `first_deadline_ns`
    /// [ns, clock axis]. Errors if `period_ns` is 0.
    pub fn new(
        period_ns: u64,
        first_deadline_ns: u64,
        policy: OverrunPolicy,
    ) -> Result<Self, TimingError> {
        if period_ns == 0 {
            return Err(TimingError::ZeroDuration { what: "period_ns" });
        }
        Ok(Pacer {
            period_ns,
            origin_ns: first_deadline_ns,
            next_slot: 0,
            policy,
            ticks: 0,
            missed_slots: 0,
            overruns: 0,
            rephases: 0,
        })
    }

    /// A pacer whose first deadline is one period after `clock.now_ns()`.
    pub fn starting_now<C: Clock + ?Sized>(
        clock: &C,
        period_ns: u64,
        policy: OverrunPolicy,
    ) -> Result<Self, TimingError> {
        Self::new(period_ns, clock.now_ns().saturating_add(period_ns), policy)
    }

    /// Period (ns).
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The overrun policy.
    pub fn policy(&self) -> OverrunPolicy {
        self.policy
    }

    /// Deadline of grid slot `slot` in the current phase: `origin + slot·period` (ns)
    /// (saturating at `u64::MAX`).
    pub fn deadline_of_slot(&self, slot: u64) -> u64 {
        self.origin_ns
            .saturating_add(slot.saturating_mul(self.period_ns))
    }

    /// The deadline the next [`wait`](Pacer::wait) sleeps to (ns).
    pub fn next_deadline_ns(&self) -> u64 {
        self.deadline_of_slot(self.next_slot)
    }

    /// Ticks returned so far.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Slots skipped so far (sum of [`Tick::missed_slots`]).
    pub fn missed_slots(&self) -> u64 {
        self.missed_slots
    }

    /// Ticks whose deadline had passed before `wait` was called.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Times the grid was re-phased ([`OverrunPolicy::Rephase`] only).
    pub fn rephases(&self) -> u64 {
        self.rephases
    }

    /// Sleep until the next slot's deadline (at once if it has passed) and return the tick.
    /// Allocates nothing.
    pub fn wait<C: Clock + ?Sized>(&mut self, clock: &C) -> Result<Tick, TimingError> {
        let slot = self.next_slot;
        let deadline_ns = self.deadline_of_slot(slot);
        let before_ns = clock.now_ns();
        let overrun = before_ns >= deadline_ns;
        let woke_ns = if overrun {
            before_ns
        } else {
            clock.sleep_until(deadline_ns)?;
            clock.now_ns()
        };
        let lateness_ns = woke_ns.saturating_sub(deadline_ns);
        let missed_slots = lateness_ns / self.period_ns;

        match self.policy {
            OverrunPolicy::KeepGrid => {
                self.next_slot = slot.saturating_add(missed_slots).saturating_add(1);
            }
            OverrunPolicy::Rephase => {
                if missed_slots > 0 {
                    // New origin so that slot + 1 is due one period after the wake-up:
                    // origin + (slot+1)·P = woke + P  <=>  origin = woke − slot·P.
                    self.origin_ns = woke_ns.saturating_sub(slot.saturating_mul(self.period_ns));
                    self.rephases += 1;
                }
                self.next_slot = slot.saturating_add(1);
            }
        }

        let tick = Tick {
            seq: self.ticks,
            slot,
            deadline_ns,
            woke_ns,
            lateness_ns,
            missed_slots,
            overrun,
        };
        self.ticks += 1;
        self.missed_slots = self.missed_slots.saturating_add(missed_slots);
        if overrun {
            self.overruns += 1;
        }
        Ok(tick)
    }
}

/// Drive a paced loop for `ticks` ticks: wait for each tick, record its lateness and missed
/// slots in `stats`, call `body`, then record the compute time (`clock.now_ns()` after the body
/// minus `tick.woke_ns`) and count a miss when it exceeds `compute_budget_ns`.
///
/// `body` receives the tick and the stats (to record, e.g., end-to-end latency). The loop itself
/// allocates nothing.
pub fn run_paced<C, F>(
    clock: &C,
    pacer: &mut Pacer,
    stats: &mut LoopStats,
    ticks: u64,
    compute_budget_ns: u64,
    mut body: F,
) -> Result<(), TimingError>
where
    C: Clock + ?Sized,
    F: FnMut(&Tick, &mut LoopStats),
{
    for _ in 0..ticks {
        let tick = pacer.wait(clock)?;
        stats.record_tick(&tick);
        body(&tick, stats);
        let compute_ns = clock.now_ns().saturating_sub(tick.woke_ns);
        stats.record_compute_ns(compute_ns);
        if compute_ns > compute_budget_ns {
            stats.record_miss();
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::FakeClock;

    #[test]
    fn zero_period_is_refused() {
        assert!(matches!(
            Pacer::new(0, 0, OverrunPolicy::KeepGrid),
            Err(TimingError::ZeroDuration { .. })
        ));
    }

    #[test]
    fn starting_now_puts_slot_zero_one_period_ahead() {
        let c = FakeClock::new(5_000);
        let p = Pacer::starting_now(&c, 1_000, OverrunPolicy::KeepGrid).unwrap();
        assert_eq!(p.next_deadline_ns(), 6_000);
    }
}
