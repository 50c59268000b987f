//! CPU placement of a lockstep process.
//!
//! In lockstep only one process of the chain is runnable at a time, so the rig pins all of
//! them to one CPU by default: a wake-up on the same CPU costs ~4 µs on this VM, one across
//! CPUs ~35 µs (docs/iceoryx2.md, 2(i)–(ii)).

use crate::error::NodeError;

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
