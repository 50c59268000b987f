//! Real-time settings: serde shape, warnings for refused settings (naming the setting and the
//! OS error), and pinning. Each test changes only a thread it spawns. Truth: the Linux
//! semantics of sched_setaffinity / pthread_setschedparam (EINVAL for a CPU outside the
//! machine or a SCHED_FIFO priority outside 1..=99, EPERM without CAP_SYS_NICE).

use timing::rt::{
    apply, current_thread_affinity, current_thread_scheduling, pin_current_thread_to_core,
};
use timing::{RtSetting, RtSettings};

#[test]
fn settings_parse_with_defaults_and_refuse_unknown_keys() {
    let s: RtSettings = serde_json::from_str(
        r#"{"sched_fifo_priority": 50, "cpu_affinity": [0, 1], "mlockall": true}"#,
    )
    .unwrap();
    assert_eq!(
        s,
        RtSettings {
            sched_fifo_priority: Some(50),
            cpu_affinity: Some(vec![0, 1]),
            mlockall: true
        }
    );
    let d: RtSettings = serde_json::from_str("{}").unwrap();
    assert_eq!(d, RtSettings::default());
    assert_eq!(
        d,
        RtSettings {
            sched_fifo_priority: None,
            cpu_affinity: None,
            mlockall: false
        }
    );
    assert!(serde_json::from_str::<RtSettings>(r#"{"priority": 5}"#).is_err());
    let back: RtSettings = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
    assert_eq!(back, s);
}

#[test]
fn nothing_requested_nothing_warned() {
    assert!(apply(&RtSettings::default()).is_empty());
}

#[test]
fn refused_settings_warn_with_the_setting_and_the_os_error_and_the_rest_is_applied() {
    std::thread::spawn(|| {
        let allowed = current_thread_affinity().unwrap();
        let w = apply(&RtSettings {
            sched_fifo_priority: Some(0),   // SCHED_FIFO needs 1..=99: EINVAL
            cpu_affinity: Some(vec![1000]), // < CPU_SETSIZE but not a CPU of this machine: EINVAL
            mlockall: false,
        });
        assert_eq!(w.len(), 2, "{w:?}");
        assert_eq!(w[0].setting, RtSetting::CpuAffinity);
        assert_eq!(w[0].os_error, Some(libc::EINVAL));
        assert_eq!(w[1].setting, RtSetting::SchedFifoPriority);
        assert_eq!(w[1].os_error, Some(libc::EINVAL));
        let line = w[0].to_string();
        assert!(line.contains("cpu_affinity = [1000]"), "{line}");
        assert!(line.contains("os error 22"), "{line}");
        assert!(line.contains("continuing"), "{line}");
        assert!(w[1].to_string().contains("sched_fifo_priority = 0"));
        // Nothing changed.
        assert_eq!(current_thread_affinity().unwrap(), allowed);
        assert_eq!(current_thread_scheduling().unwrap().0, libc::SCHED_OTHER);

        // A CPU beyond CPU_SETSIZE is not even tried: the warning says why, with no errno.
        let w = apply(&RtSettings {
            cpu_affinity: Some(vec![1 << 20]),
            ..Default::default()
        });
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].os_error, None);
        assert!(w[0].to_string().contains("CPU_SETSIZE"), "{}", w[0]);
        let w = apply(&RtSettings {
            cpu_affinity: Some(vec![]),
            ..Default::default()
        });
        assert!(w[0].to_string().contains("empty CPU list"));

        // One refused, one accepted: the accepted one is applied.
        let core = allowed[0];
        let w = apply(&RtSettings {
            sched_fifo_priority: Some(200),
            cpu_affinity: Some(vec![core]),
            mlockall: false,
        });
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].setting, RtSetting::SchedFifoPriority);
        assert_eq!(current_thread_affinity().unwrap(), vec![core]);
    })
    .join()
    .unwrap();
}

#[test]
fn sched_fifo_is_applied_or_refused_with_eperm() {
    std::thread::spawn(|| {
        let w = apply(&RtSettings {
            sched_fifo_priority: Some(1),
            ..Default::default()
        });
        if w.is_empty() {
            assert_eq!(current_thread_scheduling().unwrap(), (libc::SCHED_FIFO, 1));
        } else {
            assert_eq!(w.len(), 1);
            assert_eq!(w[0].setting, RtSetting::SchedFifoPriority);
            assert_eq!(w[0].os_error, Some(libc::EPERM), "{}", w[0]);
        }
    })
    .join()
    .unwrap();
}

#[test]
fn pin_to_one_core() {
    std::thread::spawn(|| {
        let allowed = current_thread_affinity().unwrap();
        let core = *allowed.last().unwrap();
        pin_current_thread_to_core(core).unwrap();
        assert_eq!(current_thread_affinity().unwrap(), vec![core]);
        // SAFETY: sched_getcpu has no preconditions.
        let running_on = unsafe { libc::sched_getcpu() };
        assert_eq!(running_on, core as i32);
    })
    .join()
    .unwrap();
}
