//! Host steal time, sampled during a soak, and the attribution of each missed tick.
//!
//! On a virtual machine, "steal" is the time a vCPU was runnable but the host ran something
//! else (`/proc/stat`, the 8th number of each `cpuN` line, in `USER_HZ` ticks, 10 ms on
//! Linux). A tick missed while the host stole the CPU says nothing about the rig; a tick
//! missed without steal does. [`StealSampler`] reads every CPU's steal once per period (1 s
//! in `rig soak`) on a thread of its own, stamped with `CLOCK_MONOTONIC` (the clock of the
//! processes' miss stamps); [`attribute`] sorts every miss into the classes of issue 13.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::clock::{Clock, MonotonicClock};

/// \[ns\] one `USER_HZ` tick of `/proc/stat` (Linux: `USER_HZ` is 100 on every architecture).
pub const USER_HZ_TICK_NS: u64 = 10_000_000;

/// One missed tick as a process saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MissEvent {
    /// \[ns\] `CLOCK_MONOTONIC` when the miss was decided.
    pub t_ns: u64,
    /// The process woke up only after its budget had run out (the chain had no time at
    /// all); otherwise it woke in time and the chain answered late.
    pub late_wakeup: bool,
}

/// Steal counters of every CPU at one instant.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StealSample {
    /// \[ns\] `CLOCK_MONOTONIC` of the reading.
    pub t_ns: u64,
    /// \[USER_HZ ticks\] cumulative steal per CPU (index = CPU number).
    pub steal_ticks: Vec<u64>,
}

/// The steal of every CPU over a soak: samples in time order.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StealSeries {
    /// Samples, oldest first.
    pub samples: Vec<StealSample>,
}

impl StealSeries {
    /// CPUs with a counter.
    pub fn cpus(&self) -> usize {
        self.samples.first().map_or(0, |s| s.steal_ticks.len())
    }

    /// \[ns\] steal of `cpu` (`None`: of every CPU) between the first and the last sample.
    pub fn total_ns(&self, cpu: Option<usize>) -> u64 {
        match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => delta(a, b, cpu) * USER_HZ_TICK_NS,
            _ => 0,
        }
    }

    /// \[ns\] steal of `cpu` (`None`: of every CPU) during the sample interval that holds
    /// `t_ns` (0 outside the series, or when `cpu` has no counter).
    pub fn at_ns(&self, cpu: Option<usize>, t_ns: u64) -> u64 {
        let i = self.samples.partition_point(|s| s.t_ns <= t_ns);
        if i == 0 || i >= self.samples.len() {
            return 0;
        }
        delta(&self.samples[i - 1], &self.samples[i], cpu) * USER_HZ_TICK_NS
    }
}

fn delta(a: &StealSample, b: &StealSample, cpu: Option<usize>) -> u64 {
    let one = |c: usize| match (a.steal_ticks.get(c), b.steal_ticks.get(c)) {
        (Some(x), Some(y)) => y.saturating_sub(*x),
        _ => 0,
    };
    match cpu {
        Some(c) => one(c),
        None => (0..a.steal_ticks.len()).map(one).sum(),
    }
}

/// Parses the per-CPU steal counters of a `/proc/stat` text (the aggregate `cpu` line is
/// skipped; a CPU's index is its number, missing numbers read as 0).
pub fn parse_proc_stat(text: &str) -> Vec<u64> {
    let mut out = Vec::new();
    for line in text.lines() {
        let mut f = line.split_ascii_whitespace();
        let Some(name) = f.next() else { continue };
        let Some(n) = name
            .strip_prefix("cpu")
            .and_then(|n| n.parse::<usize>().ok())
        else {
            continue;
        };
        // user nice system idle iowait irq softirq steal
        let steal = f.nth(7).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
        if out.len() <= n {
            out.resize(n + 1, 0);
        }
        out[n] = steal;
    }
    out
}

/// Reads `/proc/stat` now.
pub fn read_steal() -> std::io::Result<StealSample> {
    let text = std::fs::read_to_string("/proc/stat")?;
    Ok(StealSample {
        t_ns: MonotonicClock::new().map_or(0, |c| c.now_ns()),
        steal_ticks: parse_proc_stat(&text),
    })
}

/// A thread that samples the steal every `period` until [`StealSampler::stop`].
pub struct StealSampler {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<StealSeries>,
}

impl StealSampler {
    /// Starts sampling (a first sample at once).
    pub fn start(period: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = std::thread::spawn(move || {
            let mut series = StealSeries::default();
            let step = Duration::from_millis(20).min(period);
            loop {
                if let Ok(s) = read_steal() {
                    series.samples.push(s);
                }
                let mut slept = Duration::ZERO;
                while slept < period {
                    if flag.load(Ordering::Relaxed) {
                        if let Ok(s) = read_steal() {
                            series.samples.push(s);
                        }
                        return series;
                    }
                    std::thread::sleep(step);
                    slept += step;
                }
            }
        });
        Self { stop, handle }
    }

    /// Stops and returns the series (a last sample taken at the stop).
    pub fn stop(self) -> StealSeries {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

/// The misses of a soak, sorted by what explains them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Attribution {
    /// Misses in a sample interval where the host stole time from the CPU.
    pub misses_with_steal: u64,
    /// Misses in an interval without steal: what no steal explains.
    pub misses_without_steal: u64,
    /// Of those with steal: the process woke up late.
    pub late_wakeup_with_steal: u64,
    /// Of those without steal: the process woke up late.
    pub late_wakeup_without_steal: u64,
    /// Misses where the process woke in time and the chain answered late.
    pub chain_late: u64,
}

/// Sorts `misses` of a process on `cpu` by the steal `series` of that CPU (`None`, an
/// unpinned process: of any CPU).
pub fn attribute(misses: &[MissEvent], series: &StealSeries, cpu: Option<usize>) -> Attribution {
    let mut a = Attribution::default();
    for m in misses {
        let stolen = series.at_ns(cpu, m.t_ns) > 0;
        if stolen {
            a.misses_with_steal += 1;
            a.late_wakeup_with_steal += u64::from(m.late_wakeup);
        } else {
            a.misses_without_steal += 1;
            a.late_wakeup_without_steal += u64::from(m.late_wakeup);
        }
        a.chain_late += u64::from(!m.late_wakeup);
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    // Truth: the layout of /proc/stat (proc(5)): name, user, nice, system, idle, iowait,
    // irq, softirq, steal, guest, guest_nice.
    const STAT: &str = "cpu  632940 0 57034 41384 2714 0 485 3515 0 0\n\
                        cpu0 315098 0 35317 16116 764 0 45 1758 0 0\n\
                        cpu1 317842 0 21717 25268 1950 0 440 1757 0 0\n\
                        intr 1 2 3\n";

    #[test]
    fn proc_stat_steal_is_the_eighth_counter_of_each_cpu_line() {
        assert_eq!(parse_proc_stat(STAT), vec![1758, 1757]);
        assert_eq!(parse_proc_stat("cpu3 1 2 3 4 5 6 7 9\n"), vec![0, 0, 0, 9]);
        assert!(parse_proc_stat("garbage\ncpuX 1 2\n").is_empty());
    }

    #[test]
    fn the_machine_reports_a_steal_counter_per_cpu() {
        let s = read_steal().expect("/proc/stat");
        assert!(!s.steal_ticks.is_empty());
        assert!(s.t_ns > 0);
    }

    fn series() -> StealSeries {
        let s = |t_s: u64, c0: u64, c1: u64| StealSample {
            t_ns: t_s * 1_000_000_000,
            steal_ticks: vec![c0, c1],
        };
        // CPU 1 stolen from during [1 s, 2 s) (3 ticks = 30 ms); CPU 0 during [2 s, 3 s).
        StealSeries {
            samples: vec![s(0, 10, 20), s(1, 10, 20), s(2, 10, 23), s(3, 12, 23)],
        }
    }

    #[test]
    fn steal_is_looked_up_in_the_interval_that_holds_the_instant() {
        let s = series();
        assert_eq!(s.total_ns(Some(1)), 30_000_000);
        assert_eq!(s.total_ns(Some(0)), 20_000_000);
        assert_eq!(s.at_ns(Some(1), 1_500_000_000), 30_000_000);
        assert_eq!(s.at_ns(Some(1), 2_500_000_000), 0);
        assert_eq!(s.at_ns(Some(0), 2_500_000_000), 20_000_000);
        // Outside the series and for a CPU without a counter: nothing known, no steal.
        assert_eq!(s.at_ns(Some(1), 3_500_000_000), 0);
        assert_eq!(s.at_ns(Some(7), 1_500_000_000), 0);
        // Every CPU.
        assert_eq!(s.total_ns(None), 50_000_000);
        assert_eq!(s.at_ns(None, 2_500_000_000), 20_000_000);
    }

    #[test]
    fn misses_are_sorted_by_steal_and_by_wake_up() {
        let m = |t_ms: u64, late_wakeup| MissEvent {
            t_ns: t_ms * 1_000_000,
            late_wakeup,
        };
        let misses = [m(500, true), m(1500, true), m(1600, false), m(2500, false)];
        let a = attribute(&misses, &series(), Some(1));
        assert_eq!(
            a,
            Attribution {
                misses_with_steal: 2,
                misses_without_steal: 2,
                late_wakeup_with_steal: 1,
                late_wakeup_without_steal: 1,
                chain_late: 2,
            }
        );
    }
}
