//! CPU placement and scheduling class of a lockstep process.
//!
//! In lockstep only one process of the chain is runnable at a time, so the rig pins all of
//! them to one CPU by default: a wake-up on the same CPU costs ~4 µs on this VM, one across
//! CPUs ~35 µs (docs/iceoryx2.md, 2(i)–(ii)).
//!
//! **Yielding under SCHED_FIFO** ([`lockstep_plan`]). Under the default scheduler a
//! `sched_yield` hands the CPU to any runnable task for its whole slice: next to a busy
//! (even niced) program a yielding chain slowed from ~20 µs to 1.25 ms a tick, 60 times
//! (docs/iceoryx2.md §2(iv)). Under SCHED_FIFO a yield goes only to another runnable task
//! of the same priority on that CPU, which in a lockstep chain is the process that has work,
//! and ordinary tasks cannot take the CPU from it. So a chain given a priority
//! (`[run] lockstep_priority`) runs on one CPU, every process at that FIFO priority. The
//! same priority matters: a higher one that yields keeps the CPU and starves the process it
//! waits for. The price is why it is not the default: while the chain runs, ordinary tasks
//! pinned to that CPU (another rig's processes under the default scheduler, a real-time
//! soak's monitor) get only what the kernel's real-time throttling leaves them (5 % of each
//! second by default), too little for their heartbeats; a test run beside a FIFO chain on
//! the same CPU missed its deadlines.

use crate::error::NodeError;
use crate::{Placement, WaitStrategy};

/// The SCHED_FIFO priority suggested for a lockstep chain on a busy machine
/// (`--lockstep-priority 10`): low (real-time runs use 70–80), one for all four processes.
pub const SUGGESTED_LOCKSTEP_PRIORITY: u8 = 10;

/// Largest `[run] lockstep_priority` (99 is left to the kernel's own threads).
pub const MAX_LOCKSTEP_PRIORITY: u8 = 98;

/// Whether this process may run a thread under SCHED_FIFO at `priority` (tried on a
/// short-lived thread, so the caller's own scheduling is untouched).
pub fn fifo_allowed(priority: u8) -> bool {
    std::thread::spawn(move || timing::rt::set_current_thread_fifo(priority).is_ok())
        .join()
        .unwrap_or(false)
}

/// Puts the calling process (its only thread, before any other is spawned) under
/// SCHED_FIFO at `priority`; 0 leaves the scheduling alone.
pub fn enter_lockstep_priority(priority: u8) -> Result<(), NodeError> {
    if priority > 0 {
        timing::rt::set_current_thread_fifo(priority)?;
    }
    Ok(())
}

/// How a lockstep chain waiting under `wait` runs: its SCHED_FIFO priority (0: the default
/// scheduler) and its placement, from the scenario's `asked` priority (`None` or `Some(0)`:
/// none) and the `cpu` the user gave (`None`: the default). `fifo_ok(p)` says whether
/// priority `p` can be set ([`fifo_allowed`]). See the module doc.
///
/// - No priority: the placement as given or [`Placement::default_for`] the strategy.
/// - `Some(p)`: FIFO `p` on one CPU (CPU 0 unless one is given), or an error naming why not
///   (no permission, a placement over more than one CPU).
pub fn lockstep_plan(
    asked: Option<u8>,
    wait: WaitStrategy,
    cpu: Option<Placement>,
    fifo_ok: impl Fn(u8) -> bool,
) -> Result<(u8, Placement), String> {
    let one_cpu = match cpu {
        None => Some(Placement::All(crate::cli::Cpu(Some(0)))),
        Some(p @ Placement::All(crate::cli::Cpu(Some(_)))) => Some(p),
        Some(_) => None,
    };
    let plain = (0, cpu.unwrap_or_else(|| Placement::default_for(wait)));
    match asked {
        None | Some(0) => Ok(plain),
        Some(n) => {
            let Some(p) = one_cpu else {
                return Err(format!(
                    "[run] lockstep_priority = {n}: the chain must be on one CPU under SCHED_FIFO (give --cpu N, or lockstep_priority = 0)"
                ));
            };
            if !fifo_ok(n) {
                return Err(format!(
                    "[run] lockstep_priority = {n}: this user may not set SCHED_FIFO (needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {n}); set lockstep_priority = 0"
                ));
            }
            Ok((n, p))
        }
    }
}

/// Pins the calling process (its only thread, called before any thread is spawned) to `cpu`;
/// `None` leaves the affinity alone.
pub fn place(cpu: Option<usize>) -> Result<(), NodeError> {
    match cpu {
        Some(c) => Ok(timing::pin_current_thread_to_core(c)?),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::Cpu;

    #[test]
    fn a_chain_given_a_priority_runs_under_fifo_on_one_cpu_and_nothing_else_changes() {
        // Truth: the rules of `lockstep_plan`'s doc, case by case.
        let one = |c| Placement::All(Cpu(Some(c)));
        let yes = |_| true;
        let no = |_| false;
        let y = WaitStrategy::Yield;
        let split = Placement::Split(0, 1);
        // No priority: the strategy's default placement, or the one given.
        for asked in [None, Some(0)] {
            let plain = (0, Placement::default_for(y));
            assert_eq!(lockstep_plan(asked, y, None, yes).unwrap(), plain);
            assert_eq!(
                lockstep_plan(asked, y, Some(one(1)), yes).unwrap(),
                (0, one(1))
            );
            for w in [WaitStrategy::Block, WaitStrategy::Backoff] {
                assert_eq!(lockstep_plan(asked, w, None, yes).unwrap(), (0, one(0)));
            }
        }
        // A priority: one CPU, 0 unless given.
        for w in WaitStrategy::ALL {
            assert_eq!(lockstep_plan(Some(20), w, None, yes).unwrap(), (20, one(0)));
        }
        assert_eq!(
            lockstep_plan(Some(30), y, Some(one(1)), yes).unwrap(),
            (30, one(1))
        );
        let e = lockstep_plan(Some(30), y, None, no).unwrap_err();
        assert!(
            e.contains("lockstep_priority = 30") && e.contains("CAP_SYS_NICE"),
            "{e}"
        );
        let e = lockstep_plan(Some(30), y, Some(split), yes).unwrap_err();
        assert!(e.contains("one CPU"), "{e}");
        let e = lockstep_plan(Some(30), y, Some(Placement::All(Cpu(None))), yes).unwrap_err();
        assert!(e.contains("one CPU"), "{e}");
    }

    #[test]
    fn entering_the_lockstep_priority_sets_sched_fifo_or_says_why_not() {
        // Truth: pthread_getschedparam after the call, on a fresh thread.
        let got = std::thread::spawn(|| {
            enter_lockstep_priority(0).expect("0 changes nothing");
            let before = timing::rt::current_thread_scheduling().expect("sched");
            let r = enter_lockstep_priority(SUGGESTED_LOCKSTEP_PRIORITY);
            (
                before,
                r.is_ok(),
                timing::rt::current_thread_scheduling().expect("sched"),
            )
        })
        .join()
        .expect("thread");
        assert_eq!(got.0 .0, libc::SCHED_OTHER);
        assert_eq!(got.1, fifo_allowed(SUGGESTED_LOCKSTEP_PRIORITY));
        if got.1 {
            assert_eq!(
                got.2,
                (libc::SCHED_FIFO, i32::from(SUGGESTED_LOCKSTEP_PRIORITY))
            );
        } else {
            assert_eq!(got.2 .0, libc::SCHED_OTHER);
        }
    }

    #[test]
    fn pinning_to_an_allowed_cpu_restricts_the_affinity_to_it() {
        // Truth: sched_getaffinity after the call. Done on a fresh thread so the test
        // harness's other threads keep their affinity.
        let allowed = timing::rt::current_thread_affinity().expect("affinity");
        let cpu = *allowed.last().expect("at least one CPU");
        let got = std::thread::spawn(move || {
            place(Some(cpu)).expect("pin");
            timing::rt::current_thread_affinity().expect("affinity")
        })
        .join()
        .expect("thread");
        assert_eq!(got, vec![cpu]);
        assert!(place(None).is_ok());
        let e = std::thread::spawn(|| place(Some(1 << 20)))
            .join()
            .expect("thread")
            .unwrap_err();
        assert!(e.to_string().contains("1048576"), "{e}");
    }
}
