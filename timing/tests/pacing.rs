//! Pacer tests. Truth: the grid definition `deadline_k = origin + k·period` and the overrun
//! policy in `timing::pacer`'s docs, worked by hand for each scenario below.

use timing::{
    run_paced, set_timer_slack_ns, Clock, DeadlineMonitor, FakeClock, LoopStats, LoopStatsConfig,
    Metric, MonotonicClock, OverrunPolicy, Pacer, TimingReport,
};

/// A period that is not a round number, so any rounding in the deadline arithmetic would show.
const ODD_PERIOD_NS: u64 = 1_000_003;

#[test]
fn deadlines_stay_on_the_grid_for_a_million_periods() {
    const N: u64 = 1_000_000;
    const ORIGIN_NS: u64 = 17;
    const OVERSLEEP_NS: u64 = 7;
    let clock = FakeClock::new(0);
    clock.set_oversleep_ns(OVERSLEEP_NS);
    let mut pacer = Pacer::new(ODD_PERIOD_NS, ORIGIN_NS, OverrunPolicy::KeepGrid).unwrap();
    for k in 0..N {
        let tick = pacer.wait(&clock).unwrap();
        // Closed form: no accumulation of the 7 ns oversleep nor of the per-tick work below.
        assert_eq!(tick.deadline_ns, ORIGIN_NS + k * ODD_PERIOD_NS, "tick {k}");
        assert_eq!(tick.slot, k);
        assert_eq!(tick.seq, k);
        assert_eq!(tick.lateness_ns, OVERSLEEP_NS, "tick {k}");
        assert_eq!(tick.missed_slots, 0);
        assert!(!tick.overrun);
        // Variable "work" shorter than the period.
        clock.advance_ns((k * 7_919) % 900_000);
    }
    assert_eq!(pacer.ticks(), N);
    assert_eq!(pacer.missed_slots(), 0);
    assert_eq!(pacer.overruns(), 0);
    assert_eq!(clock.sleeps(), N);
    assert_eq!(pacer.next_deadline_ns(), ORIGIN_NS + N * ODD_PERIOD_NS);
}

#[test]
fn lateness_is_recorded_when_the_fake_clock_is_advanced_late() {
    const P: u64 = 1_000_000;
    let clock = FakeClock::new(0);
    let mut pacer = Pacer::new(P, P, OverrunPolicy::KeepGrid).unwrap();
    let mut stats = LoopStats::new(&LoopStatsConfig::default(), P, 0).unwrap();

    let t0 = pacer.wait(&clock).unwrap();
    stats.record_tick(&t0);
    assert_eq!((t0.deadline_ns, t0.lateness_ns, t0.overrun), (P, 0, false));

    // The "work" of tick 0 runs 300 µs past the next deadline: tick 1 starts at once, late.
    clock.advance_to_ns(2 * P + 300_000);
    let t1 = pacer.wait(&clock).unwrap();
    stats.record_tick(&t1);
    assert_eq!(t1.deadline_ns, 2 * P);
    assert_eq!(t1.woke_ns, 2 * P + 300_000);
    assert_eq!(t1.lateness_ns, 300_000);
    assert!(t1.overrun);
    assert_eq!(
        t1.missed_slots, 0,
        "late by less than a period is no missed slot"
    );
    assert_eq!(pacer.next_deadline_ns(), 3 * P, "grid unchanged");

    // A late wake-up from the sleep itself (kernel latency), 45 µs.
    clock.set_oversleep_ns(45_000);
    let t2 = pacer.wait(&clock).unwrap();
    stats.record_tick(&t2);
    assert_eq!(
        (t2.deadline_ns, t2.lateness_ns, t2.overrun),
        (3 * P, 45_000, false)
    );

    let h = stats.histogram(Metric::Lateness);
    assert_eq!(h.len(), 3);
    assert!(h.equivalent(h.max(), 300_000));
    assert_eq!(h.count_at(0), 1);
    assert_eq!(stats.overruns(), 1);
    assert_eq!(stats.missed_slots(), 0);
}

#[test]
fn keep_grid_skips_missed_slots_and_keeps_phase() {
    const P: u64 = 1_000;
    let clock = FakeClock::new(0);
    let mut pacer = Pacer::new(P, P, OverrunPolicy::KeepGrid).unwrap();
    let t0 = pacer.wait(&clock).unwrap();
    assert_eq!(t0.woke_ns, 1_000);
    // Work of 3.5 periods: ends at 4500. Slot 1 (2000) runs late by 2500; slots 2 (3000) and
    // 3 (4000) have passed too and are missed; the next tick is slot 4 at 5000.
    clock.advance_ns(3_500);
    let t1 = pacer.wait(&clock).unwrap();
    assert_eq!(t1.slot, 1);
    assert_eq!(t1.deadline_ns, 2_000);
    assert_eq!(t1.lateness_ns, 2_500);
    assert_eq!(t1.missed_slots, 2);
    assert!(t1.overrun);
    assert_eq!(pacer.next_deadline_ns(), 5_000);
    let t2 = pacer.wait(&clock).unwrap();
    assert_eq!(
        (t2.slot, t2.deadline_ns, t2.woke_ns, t2.lateness_ns),
        (4, 5_000, 5_000, 0)
    );
    assert_eq!(pacer.missed_slots(), 2);
    assert_eq!(pacer.overruns(), 1);
    assert_eq!(pacer.rephases(), 0);

    // Late by exactly one period: the next slot's deadline is "now", it has passed: 1 missed.
    clock.advance_ns(2 * P); // now 7000, slot 5 due at 6000
    let t3 = pacer.wait(&clock).unwrap();
    assert_eq!((t3.slot, t3.lateness_ns, t3.missed_slots), (5, 1_000, 1));
    assert_eq!(
        pacer.next_deadline_ns(),
        8_000,
        "slot 7 at 8000; slot 6 (7000) missed"
    );
}

#[test]
fn rephase_restarts_the_grid_after_the_late_wake_up() {
    const P: u64 = 1_000;
    let clock = FakeClock::new(0);
    let mut pacer = Pacer::new(P, P, OverrunPolicy::Rephase).unwrap();
    pacer.wait(&clock).unwrap();
    clock.advance_ns(3_500); // now 4500
    let t1 = pacer.wait(&clock).unwrap();
    assert_eq!(
        (t1.slot, t1.deadline_ns, t1.lateness_ns, t1.missed_slots),
        (1, 2_000, 2_500, 2)
    );
    // New grid: slot 2 one period after the wake-up.
    assert_eq!(pacer.next_deadline_ns(), 5_500);
    let t2 = pacer.wait(&clock).unwrap();
    assert_eq!((t2.slot, t2.deadline_ns, t2.lateness_ns), (2, 5_500, 0));
    let t3 = pacer.wait(&clock).unwrap();
    assert_eq!((t3.slot, t3.deadline_ns), (3, 6_500));
    assert_eq!(pacer.rephases(), 1);
    assert_eq!(pacer.missed_slots(), 2);
    // A lateness under one period does not re-phase.
    clock.advance_ns(1_400); // now 7900, slot 4 due at 7500
    let t4 = pacer.wait(&clock).unwrap();
    assert_eq!((t4.lateness_ns, t4.missed_slots), (400, 0));
    assert_eq!(pacer.next_deadline_ns(), 8_500);
    assert_eq!(pacer.rephases(), 1);
}

#[test]
fn deliberately_slow_controller_produces_counted_and_reported_misses() {
    const P: u64 = 1_000_000; // 1 kHz
    const BUDGET_NS: u64 = 500_000; // compute budget: half the period
    const SLOW_NS: u64 = 800_000; // injected delay on every 10th tick: over budget, under a period
    const STALL_NS: u64 = 2_500_000; // injected delay on tick 50: 2.5 periods
    const TICKS: u64 = 100;
    const MONITOR_DEADLINE_NS: u64 = 2_000_000;
    let clock = FakeClock::new(0);
    let mut pacer = Pacer::new(P, P, OverrunPolicy::KeepGrid).unwrap();
    let mut stats = LoopStats::new(&LoopStatsConfig::default(), P, 0).unwrap();
    // Watches the controller's output ("torque"), fed when the body finishes.
    let mut torque_monitor = DeadlineMonitor::new(MONITOR_DEADLINE_NS).unwrap();

    run_paced(
        &clock,
        &mut pacer,
        &mut stats,
        TICKS,
        BUDGET_NS,
        |tick, _stats| {
            let delay = match tick.seq {
                50 => STALL_NS,
                s if s % 10 == 0 => SLOW_NS,
                _ => 0,
            };
            clock.advance_ns(delay);
            torque_monitor.on_input(clock.now_ns());
        },
    )
    .unwrap();

    // By hand: ticks 0,10,...,90 exceed the budget (tick 50 by the stall) -> 10 misses.
    // Tick 50 ends 2.5 ms after its deadline: tick 51 starts at once, 1.5 ms late, and slot 52
    // (due 2 ms after slot 50) has passed -> 1 missed slot, 1 overrun.
    // Torque gaps: 1.8 ms after each 0.8 ms tick (on time), 3.5 ms across the stall -> 1 miss.
    let report = TimingReport::from_stats(&stats, &[("attitude/torque_cmd", &torque_monitor)]);
    assert_eq!(report.ticks, TICKS);
    assert_eq!(report.misses, 10);
    assert_eq!(report.missed_slots, 1);
    assert_eq!(report.overruns, 1);
    assert_eq!(report.compute_us.count, TICKS);
    let h = stats.histogram(Metric::Compute);
    assert!(h.equivalent(h.max(), STALL_NS));
    let late = stats.histogram(Metric::Lateness);
    assert!(late.equivalent(late.max(), STALL_NS - P));
    assert_eq!(late.count_at(0), TICKS - 1);
    assert_eq!(report.monitors[0].misses, 1);
    assert_eq!(report.monitors[0].inputs, TICKS);
    let table = report.text_table();
    assert!(table.contains("misses 10"), "{table}");
    assert!(table.contains("missed slots 1"), "{table}");
    let json = report.to_json().unwrap();
    assert_eq!(TimingReport::from_json(&json).unwrap().misses, 10);
}

#[test]
fn monotonic_pacer_at_1khz_for_0_2_s_accounts_for_every_slot() {
    // Real clock on a shared, noisy machine: only counts and structure are asserted, never a
    // maximum latency or runtime.
    const P: u64 = 1_000_000;
    const WINDOW_SLOTS: u64 = 200; // 0.2 s at 1 kHz
    const MIN_TICKS: u64 = 100; // generous: the VM misses ~0.5 % of slots at 1 kHz
    let handle = std::thread::spawn(|| {
        set_timer_slack_ns(1).unwrap();
        let clock = MonotonicClock::new().unwrap();
        let start = clock.now_ns();
        let mut pacer = Pacer::new(P, start + P, OverrunPolicy::KeepGrid).unwrap();
        let mut stats = LoopStats::new(&LoopStatsConfig::default(), P, start).unwrap();
        let mut last = pacer.wait(&clock).unwrap();
        stats.record_tick(&last);
        while last.slot + last.missed_slots + 1 < WINDOW_SLOTS {
            let t = pacer.wait(&clock).unwrap();
            assert!(t.woke_ns >= t.deadline_ns, "absolute sleep returned early");
            assert_eq!(t.deadline_ns, start + P + t.slot * P, "off the grid");
            assert_eq!(t.slot, last.slot + last.missed_slots + 1);
            stats.record_tick(&t);
            last = t;
        }
        let elapsed = clock.now_ns() - start;
        (stats, pacer, elapsed, start)
    });
    let (stats, pacer, elapsed_ns, start) = handle.join().unwrap();
    // Every slot up to the next one is either ticked or counted as missed (the last tick may
    // have skipped slots past the window, so the next slot is >= the window's end).
    let next_slot = (pacer.next_deadline_ns() - (start + P)) / P;
    assert_eq!(pacer.ticks() + pacer.missed_slots(), next_slot);
    assert!(next_slot >= WINDOW_SLOTS);
    assert!(pacer.ticks() >= MIN_TICKS, "only {} ticks", pacer.ticks());
    assert_eq!(stats.histogram(Metric::Lateness).len(), pacer.ticks());
    // Slot 199 is due 200 periods after start, and no sleep returns early.
    assert!(elapsed_ns >= WINDOW_SLOTS * P);
    let report = TimingReport::from_stats(&stats, &[]);
    eprintln!("{report}");
}
