//! The per-tick path of the serial backend allocates nothing: `SerialWheels::step` against the
//! pty simulator (healthy replies, corrupted replies, a wheel that goes silent: timeouts and
//! retries) and the protocol's encode/decode, counted with a global allocator that counts
//! this thread's allocations (other threads — the simulator's line reader, the watchdog —
//! are not counted).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::{request, Sim, Watchdog};
use wheels::driver::{SerialConfig, SerialWheels};
use wheels::protocol::message::{Reply, StandardTelemetry};
use wheels::protocol::{Decoder, MASTER_ADDRESS};
use wheels::FAULT_NO_REPLY;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards to the system allocator; only bumps thread-local counters besides.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<T>(f: impl FnOnce() -> T) -> (T, u64) {
    ALLOCS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCS.with(Cell::get))
}

#[test]
fn step_encode_and_decode_allocate_nothing() {
    let _w = Watchdog::new("no_alloc");
    // The counter works: one Vec is one allocation.
    let (_v, allocs) = counted(|| vec![0u8; 16]);
    assert_eq!(allocs, 1);
    let sim = Sim::start(&[
        "--corrupt-rate",
        "0.2",
        "--silent-after",
        "60",
        "--silent-axis",
        "x",
    ]);
    let cfg = SerialConfig {
        reply_timeout_s: 0.05,
        retries: 2,
        ..SerialConfig::default()
    };
    let mut hw = SerialWheels::open(sim.device(), 115_200, cfg).unwrap();
    for k in 0..5 {
        hw.step(0.1, request(k, 0.1));
    }
    let ((flagged, silent), allocs) = counted(|| {
        let (mut flagged, mut silent) = (0, 0);
        for k in 5..80 {
            let out = hw.step(0.1, request(k, 0.1));
            if out.fault_bits != 0 {
                flagged += 1;
            }
            if out.fault_bits & FAULT_NO_REPLY[0] != 0 {
                silent += 1;
            }
        }
        (flagged, silent)
    });
    let st = hw.stats();
    println!("75 steps: {allocs} allocations; {flagged} flagged ticks ({silent} with the silent wheel); {st:?}");
    // The paths were exercised: corrupted replies, timeouts, the silent wheel.
    assert!(st.crc_errors + st.framing_errors > 0 && st.timeouts > 0 && silent >= 20);
    assert_eq!(allocs, 0, "SerialWheels::step allocated");

    let frame = Reply::Telemetry(StandardTelemetry::default()).to_frame(MASTER_ADDRESS, 2);
    let (n, allocs) = counted(|| {
        let mut d = Decoder::new();
        let mut n = 0;
        for _ in 0..1000 {
            let e = frame.encode();
            n += e.as_bytes().iter().filter_map(|&b| d.push(b)).count();
        }
        n
    });
    assert_eq!(n, 1000);
    assert_eq!(allocs, 0, "encode/decode allocated");
    drop(sim.stop());
}
