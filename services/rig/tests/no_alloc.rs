//! The per-tick path allocates nothing: a counting global allocator around
//! `ClosedLoop::run` (guidance updates included) on a shortened GP scenario.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use rig::closed_loop::{self, NullSink};
use rig::scenario::Scenario;

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn closed_loop_run_allocates_nothing() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut sc = Scenario::load(&root.join("scenarios/gp.toml")).unwrap();
    sc.run.stop_after_days = 0.5; // 43 200 ticks, 6 guidance updates
    let (t, _, _) =
        guidance::tables::load_or_compute(&root.join("cache"), &sc.mission, &sc.tables).unwrap();
    let mut lp = closed_loop::closed_loop(&sc, Arc::new(t)).unwrap();
    // Guard: the counter does count.
    COUNTING.store(true, Ordering::SeqCst);
    drop(std::hint::black_box(vec![1u8; 16]));
    let guard = ALLOCS.swap(0, Ordering::SeqCst);
    let r = lp.run(&mut NullSink).unwrap();
    COUNTING.store(false, Ordering::SeqCst);
    assert_eq!(guard, 1);
    assert!(r.ticks >= 43_200 && r.guidance_intervals >= 6, "{r:?}");
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        0,
        "allocations during {} ticks",
        r.ticks
    );
}
