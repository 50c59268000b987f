//! Real-time settings of a process (issue 5, item 2): SCHED_FIFO priority, CPU affinity,
//! mlockall. A host that refuses one (no CAP_SYS_NICE, a CPU that does not exist, RLIMIT_MEMLOCK)
//! yields an [`RtWarning`] naming the setting and the OS error, and the run goes on without it.
//!
//! Scope: `mlockall` is process-wide; the scheduling policy and the affinity are set for the
//! **calling thread** (Linux tasks), and threads it creates afterwards inherit them, so call
//! [`apply`] from the loop thread, early.

use serde::{Deserialize, Serialize};

use crate::TimingError;

/// Real-time knobs of one rig process, as a scenario file gives them.
/// Defaults (none in the paper; these are the "touch nothing" values): no SCHED_FIFO
/// (`sched_fifo_priority = None`, the thread stays SCHED_OTHER), no affinity change
/// (`cpu_affinity = None`), no memory locking (`mlockall = false`).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtSettings {
    /// SCHED_FIFO priority (1..=99 on Linux) for the calling thread; `None` leaves the policy.
    pub sched_fifo_priority: Option<u8>,
    /// CPUs (indices as in `/proc/cpuinfo`) the calling thread may run on; `None` leaves it.
    pub cpu_affinity: Option<Vec<usize>>,
    /// Lock all current and future pages in RAM (`mlockall(MCL_CURRENT | MCL_FUTURE)`).
    pub mlockall: bool,
}

/// Which setting a warning is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RtSetting {
    /// [`RtSettings::sched_fifo_priority`].
    SchedFifoPriority,
    /// [`RtSettings::cpu_affinity`].
    CpuAffinity,
    /// [`RtSettings::mlockall`].
    Mlockall,
}

impl RtSetting {
    /// The setting's key in the scenario file.
    pub fn key(self) -> &'static str {
        match self {
            RtSetting::SchedFifoPriority => "sched_fifo_priority",
            RtSetting::CpuAffinity => "cpu_affinity",
            RtSetting::Mlockall => "mlockall",
        }
    }
}

/// A real-time setting the host refused. `Display` gives one line such as
/// ``real-time setting `sched_fifo_priority = 50` refused: Operation not permitted (os error 1); continuing without it``.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("real-time setting `{} = {requested}` refused: {reason}; continuing without it", setting.key())]
pub struct RtWarning {
    /// The setting.
    pub setting: RtSetting,
    /// The requested value as written in the scenario (`50`, `[0, 1]`, `true`).
    pub requested: String,
    /// The OS error text (or why the value was not even tried).
    pub reason: String,
    /// The OS error number, when the OS refused it.
    pub os_error: Option<i32>,
}

impl RtWarning {
    fn from_timing_error(setting: RtSetting, requested: String, e: &TimingError) -> Self {
        let os_error = match e {
            TimingError::Os { source, .. } => source.raw_os_error(),
            _ => None,
        };
        RtWarning {
            setting,
            requested,
            reason: e.to_string(),
            os_error,
        }
    }
}

/// Apply `settings` in the order mlockall, affinity, SCHED_FIFO (so the FIFO thread never runs
/// on a CPU it should not). Each refused setting yields a warning; the others are still applied.
/// An empty vector means everything requested was applied.
pub fn apply(settings: &RtSettings) -> Vec<RtWarning> {
    let mut warnings = Vec::new();
    if settings.mlockall {
        if let Err(e) = lock_all_memory() {
            warnings.push(RtWarning::from_timing_error(
                RtSetting::Mlockall,
                "true".into(),
                &e,
            ));
        }
    }
    if let Some(cpus) = &settings.cpu_affinity {
        if let Err(e) = set_current_thread_affinity(cpus) {
            warnings.push(RtWarning::from_timing_error(
                RtSetting::CpuAffinity,
                format!("{cpus:?}"),
                &e,
            ));
        }
    }
    if let Some(prio) = settings.sched_fifo_priority {
        if let Err(e) = set_current_thread_fifo(prio) {
            warnings.push(RtWarning::from_timing_error(
                RtSetting::SchedFifoPriority,
                prio.to_string(),
                &e,
            ));
        }
    }
    warnings
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
pub fn lock_all_memory() -> Result<(), TimingError> {
    // SAFETY: mlockall takes flags only.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc != 0 {
        return Err(TimingError::last_os("mlockall(MCL_CURRENT | MCL_FUTURE)"));
    }
    Ok(())
}

/// Restrict the calling thread to the CPUs in `cpus` (`sched_setaffinity(0, ..)`).
pub fn set_current_thread_affinity(cpus: &[usize]) -> Result<(), TimingError> {
    if cpus.is_empty() {
        return Err(TimingError::InvalidArgument {
            what: "cpu_affinity",
            detail: "empty CPU list".into(),
        });
    }
    let max = libc::CPU_SETSIZE as usize;
    // SAFETY: cpu_set_t is plain data; all-zero is the empty set (what CPU_ZERO makes).
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &cpu in cpus {
        if cpu >= max {
            return Err(TimingError::InvalidArgument {
                what: "cpu_affinity",
                detail: format!("CPU {cpu} is beyond CPU_SETSIZE = {max}"),
            });
        }
        // SAFETY: cpu < CPU_SETSIZE, so the bit is inside the set.
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    // SAFETY: `set` is a valid cpu_set_t of the size passed; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc != 0 {
        return Err(TimingError::last_os("sched_setaffinity"));
    }
    Ok(())
}

/// The CPUs the calling thread may run on (`sched_getaffinity(0, ..)`), ascending.
pub fn current_thread_affinity() -> Result<Vec<usize>, TimingError> {
    affinity_of(0)
}

/// The CPUs thread (or process) `tid` may run on (`sched_getaffinity(tid, ..)`; 0: the
/// calling thread), ascending.
pub fn affinity_of(tid: u32) -> Result<Vec<usize>, TimingError> {
    // SAFETY: all-zero is a valid (empty) cpu_set_t.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `set` is a valid, writable cpu_set_t of the size passed.
    let rc = unsafe {
        libc::sched_getaffinity(
            tid as libc::pid_t,
            std::mem::size_of::<libc::cpu_set_t>(),
            &mut set,
        )
    };
    if rc != 0 {
        return Err(TimingError::last_os("sched_getaffinity"));
    }
    let max = libc::CPU_SETSIZE as usize;
    // SAFETY: each index is < CPU_SETSIZE.
    Ok((0..max)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect())
}

/// Pin the calling thread to one core (a new process's first thread is the process: pinning it
/// before spawning threads pins the whole process).
pub fn pin_current_thread_to_core(core: usize) -> Result<(), TimingError> {
    set_current_thread_affinity(&[core])
}

/// Set the calling thread to SCHED_FIFO at `priority` (`pthread_setschedparam`).
pub fn set_current_thread_fifo(priority: u8) -> Result<(), TimingError> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pthread_self() is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(TimingError::from_code(
            "pthread_setschedparam(SCHED_FIFO)",
            rc,
        ));
    }
    Ok(())
}

/// The calling thread's scheduling policy (`libc::SCHED_*`) and priority.
pub fn current_thread_scheduling() -> Result<(i32, i32), TimingError> {
    let mut policy: i32 = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pointers are valid for the call; pthread_self() is the calling thread.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    if rc != 0 {
        return Err(TimingError::from_code("pthread_getschedparam", rc));
    }
    Ok((policy, param.sched_priority))
}
