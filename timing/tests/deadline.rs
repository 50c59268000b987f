//! Deadline monitor counts. Truth: the counting rule in `timing::deadline`'s docs (the n-th
//! period after an input is missed once `now − last_seen > n·deadline`), worked by hand.

use timing::{DeadlineMonitor, DeadlineStatus, TimingError};

const D: u64 = 10_000_000; // 10 ms deadline

#[test]
fn not_armed_before_the_first_input() {
    let mut m = DeadlineMonitor::new(D).unwrap();
    // A long startup gap (other processes still starting) is no miss.
    for t in [0, D, 100 * D, u64::MAX / 2] {
        assert_eq!(m.check(t), DeadlineStatus::NotArmed);
    }
    assert!(!m.is_armed());
    assert_eq!(m.misses(), 0);
    // The first input arms it and is not late, however long after creation it comes.
    assert_eq!(m.on_input(1_000 * D), DeadlineStatus::NotArmed);
    assert!(m.is_armed());
    assert_eq!(m.last_seen_ns(), Some(1_000 * D));
    assert_eq!(m.due_ns(), Some(1_001 * D));
    assert_eq!(m.misses(), 0);
}

#[test]
fn misses_are_counted_once_per_period_and_reset_on_input() {
    let t0 = 5 * D;
    let mut m = DeadlineMonitor::new(D).unwrap();
    m.on_input(t0);
    assert_eq!(
        m.check(t0 + D),
        DeadlineStatus::Met,
        "exactly at the deadline is on time"
    );
    assert_eq!(
        m.check(t0 + D + 1),
        DeadlineStatus::Missed {
            new_misses: 1,
            consecutive_misses: 1
        }
    );
    // Same period again: nothing new.
    assert_eq!(
        m.check(t0 + 2 * D),
        DeadlineStatus::Missed {
            new_misses: 0,
            consecutive_misses: 1
        }
    );
    // 3.5 deadlines of silence: periods 2 and 3 are newly missed.
    assert_eq!(
        m.check(t0 + 7 * D / 2),
        DeadlineStatus::Missed {
            new_misses: 2,
            consecutive_misses: 3
        }
    );
    assert_eq!((m.misses(), m.consecutive_misses()), (3, 3));
    // The input resets the consecutive count, keeps the total.
    let t1 = t0 + 4 * D;
    let before = m.on_input(t1);
    assert!(before.is_missed());
    assert_eq!(
        (
            m.misses(),
            m.consecutive_misses(),
            m.max_consecutive_misses()
        ),
        (3, 0, 3)
    );
    assert_eq!(m.check(t1 + D), DeadlineStatus::Met);
    assert_eq!(m.inputs(), 2);
}

#[test]
fn polling_often_does_not_double_count() {
    let mut m = DeadlineMonitor::new(D).unwrap();
    m.on_input(0);
    const POLL_NS: u64 = 250_000; // 40 polls per deadline
    let mut t = 0;
    while t <= 10 * D {
        m.check(t);
        t += POLL_NS;
    }
    // ⌊(10·D − 1)/D⌋ = 9 periods missed by t = 10·D.
    assert_eq!(m.misses(), 9);
    assert_eq!(m.consecutive_misses(), 9);
}

#[test]
fn a_late_input_counts_its_missed_periods_without_a_check() {
    let mut m = DeadlineMonitor::new(D).unwrap();
    m.on_input(0);
    assert_eq!(
        m.on_input(5 * D + 1),
        DeadlineStatus::Missed {
            new_misses: 5,
            consecutive_misses: 5
        }
    );
    assert_eq!(m.misses(), 5);
    assert_eq!(m.max_consecutive_misses(), 5);
    // Two separate gaps: max consecutive is the longer one, total the sum.
    m.on_input(5 * D + 1 + 2 * D + 1);
    assert_eq!((m.misses(), m.max_consecutive_misses()), (7, 5));
}

#[test]
fn disarm_waits_for_the_next_real_input_and_zero_deadline_is_refused() {
    let mut m = DeadlineMonitor::new(D).unwrap();
    m.on_input(0);
    m.disarm();
    assert_eq!(m.check(100 * D), DeadlineStatus::NotArmed);
    assert_eq!(m.on_input(100 * D), DeadlineStatus::NotArmed);
    assert_eq!(m.misses(), 0);
    assert!(matches!(
        DeadlineMonitor::new(0),
        Err(TimingError::ZeroDuration {
            what: "deadline_ns"
        })
    ));
}
