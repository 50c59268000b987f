//! The per-tick path allocates nothing. Truth: a counting global allocator; only allocations
//! made by the measuring thread are counted (the test harness's threads are left out).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use timing::{
    run_paced, Clock, DeadlineMonitor, FakeClock, LoopStats, LoopStatsConfig, MonotonicClock,
    OverrunPolicy, Pacer,
};

struct CountingAlloc;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn note_alloc() {
    // try_with: no panic during thread teardown. Const-initialised Cells need no allocation.
    let counting = COUNTING.try_with(|c| c.get()).unwrap_or(false);
    if counting {
        let _ = ALLOCS.try_with(|a| a.set(a.get() + 1));
    }
}

unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_alloc();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_alloc();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_alloc();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Count the allocations `f` makes on this thread.
fn allocations_in(f: impl FnOnce()) -> u64 {
    let before = ALLOCS.with(|a| a.get());
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCS.with(|a| a.get()) - before
}

#[test]
fn the_counter_sees_an_allocation() {
    // Guard against a counter that never counts.
    let n = allocations_in(|| {
        let v: Vec<u64> = Vec::with_capacity(16);
        std::hint::black_box(&v);
    });
    assert_eq!(n, 1);
}

#[test]
fn per_tick_recording_pacing_and_monitoring_allocate_nothing() {
    const P: u64 = 1_000_000;
    const TICKS: u64 = 100_000;
    let cfg = LoopStatsConfig {
        highest_trackable_ns: 10 * P, // small, so the clamping path is exercised
        significant_digits: 3,
    };
    // Setup may allocate.
    let clock = FakeClock::new(0);
    let mut pacer = Pacer::new(P, P, OverrunPolicy::KeepGrid).unwrap();
    let mut rephasing = Pacer::new(P, P, OverrunPolicy::Rephase).unwrap();
    let mut stats = LoopStats::new(&cfg, P, 0).unwrap();
    let mut monitor = DeadlineMonitor::new(2 * P).unwrap();

    let n = allocations_in(|| {
        for k in 0..TICKS {
            let tick = pacer.wait(&clock).unwrap();
            stats.record_tick(&tick);
            monitor.check(clock.now_ns());
            // Work that sometimes overruns by several periods and sometimes exceeds the range.
            let work = match k % 1000 {
                0 => 30 * P,
                1 => 3 * P,
                _ => (k * 7_919) % 900_000,
            };
            clock.advance_ns(work);
            stats.record_compute_ns(work);
            stats.record_e2e_ns(work / 2);
            if work > P / 2 {
                stats.record_miss();
            }
            if k % 3 != 0 {
                monitor.on_input(clock.now_ns());
            }
            let t2 = rephasing.wait(&clock).unwrap();
            stats.record_lateness_ns(t2.lateness_ns);
        }
        run_paced(&clock, &mut pacer, &mut stats, 1_000, P / 2, |tick, s| {
            s.record_e2e_ns(tick.lateness_ns + 1);
            clock.advance_ns(tick.seq % 700_000);
        })
        .unwrap();
    });
    assert_eq!(n, 0, "{n} allocations on the per-tick path");
    // The loop really ran the paths above.
    assert!(stats.ticks() >= TICKS);
    assert!(stats.misses() > 0 && stats.missed_slots() > 0 && monitor.misses() > 0);
    assert!(stats.clamped(timing::Metric::Compute) > 0);
}

#[test]
fn monotonic_clock_sleeping_allocates_nothing() {
    const P: u64 = 100_000; // 10 kHz, 50 ticks = 5 ms
    let clock = MonotonicClock::new().unwrap();
    let mut pacer = Pacer::starting_now(&clock, P, OverrunPolicy::KeepGrid).unwrap();
    let mut stats = LoopStats::new(&LoopStatsConfig::default(), P, clock.now_ns()).unwrap();
    let n = allocations_in(|| {
        for _ in 0..50 {
            let t = pacer.wait(&clock).unwrap();
            stats.record_tick(&t);
            stats.record_compute_ns(clock.now_ns() - t.woke_ns);
        }
    });
    assert_eq!(n, 0);
    assert_eq!(stats.ticks(), 50);
}
