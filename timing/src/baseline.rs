//! A `cyclictest` baseline (package rt-tests): the same wake-up lateness measured by the
//! reference tool, at the same rate and priority on the same machine, so the rig's figures
//! can be given as ratios.
//!
//! cyclictest's latency is `now − next` with `next` advanced by the interval on an absolute
//! `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` grid — the same quantity as
//! [`Tick::lateness_ns`](crate::Tick::lateness_ns). Its histogram (`-h US`) has 1 µs buckets;
//! samples above the histogram range are "overflows" and are recorded here at cyclictest's
//! reported maximum (an upper bound).

use std::process::Command;

use hdrhistogram::Histogram;

use crate::stats::MetricSummary;
use crate::TimingError;

/// How to run cyclictest.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CyclictestOptions {
    /// Wake-up rate (Hz); the interval is `1e6 / rate_hz` µs (integer).
    pub rate_hz: u32,
    /// Number of wake-ups (`-l`).
    pub loops: u64,
    /// SCHED_FIFO priority (`-p N`); `None` runs SCHED_OTHER (`--policy=other`), as the rig
    /// does without `sched_fifo_priority`.
    pub sched_fifo_priority: Option<u8>,
    /// Lock memory (`-m`).
    pub mlockall: bool,
    /// Pin the measuring thread to this CPU (`-a N`).
    pub cpu: Option<usize>,
    /// Histogram range (µs) (`-h`); larger samples count as overflows.
    pub histogram_max_us: u32,
    /// Let cyclictest tune the system (`/dev/cpu_dma_latency = 0`). `false` passes
    /// `--default-system`, so it runs on the machine as the rig finds it.
    pub tune_system: bool,
}

impl CyclictestOptions {
    /// Options for `duration_s` seconds at `rate_hz`, SCHED_OTHER, no mlock, no pinning,
    /// histogram up to 100 ms, no system tuning.
    pub fn new(rate_hz: u32, duration_s: f64) -> Self {
        CyclictestOptions {
            rate_hz,
            loops: (f64::from(rate_hz) * duration_s).round().max(1.0) as u64,
            sched_fifo_priority: None,
            mlockall: false,
            cpu: None,
            histogram_max_us: 100_000,
            tune_system: false,
        }
    }

    /// The command-line arguments (without the program name).
    pub fn args(&self) -> Result<Vec<String>, TimingError> {
        if self.rate_hz == 0 || self.rate_hz > 1_000_000 {
            return Err(TimingError::InvalidArgument {
                what: "rate_hz",
                detail: format!("{} Hz: cyclictest needs 1..=1e6 Hz", self.rate_hz),
            });
        }
        let interval_us = 1_000_000 / self.rate_hz;
        let mut a = vec![
            "-q".to_string(),
            "-t1".into(),
            format!("-i{interval_us}"),
            format!("-l{}", self.loops),
            format!("-h{}", self.histogram_max_us),
        ];
        match self.sched_fifo_priority {
            Some(p) => {
                a.push("--policy=fifo".into());
                a.push(format!("-p{p}"));
            }
            None => {
                a.push("--policy=other".into());
                a.push("-p0".into());
            }
        }
        if self.mlockall {
            a.push("-m".into());
        }
        if let Some(cpu) = self.cpu {
            a.push(format!("-a{cpu}"));
        }
        if !self.tune_system {
            a.push("--default-system".into());
        }
        Ok(a)
    }
}

/// What one cyclictest run measured.
#[derive(Debug, Clone)]
pub struct CyclictestResult {
    /// Wake-up lateness (ns) (1 µs buckets, recorded at the bucket's value).
    pub histogram: Histogram<u64>,
    /// Samples above the histogram range (recorded at `max_us`).
    pub overflows: u64,
    /// cyclictest's own maximum (µs).
    pub max_us: u64,
    /// The command line that was run.
    pub command: String,
}

impl CyclictestResult {
    /// Summary in the same form as the rig's lateness.
    pub fn summary(&self) -> MetricSummary {
        MetricSummary::from_histogram(&self.histogram, 0)
    }
}

/// `true` if a `cyclictest` executable is on `PATH`.
pub fn cyclictest_available() -> bool {
    Command::new("cyclictest")
        .arg("--help")
        .output()
        .map(|o| !o.stdout.is_empty() || !o.stderr.is_empty())
        .unwrap_or(false)
}

/// Run cyclictest with `opts` and parse its histogram. Blocks for the run's duration.
pub fn run_cyclictest(opts: &CyclictestOptions) -> Result<CyclictestResult, TimingError> {
    let args = opts.args()?;
    let command = format!("cyclictest {}", args.join(" "));
    let out = Command::new("cyclictest")
        .args(&args)
        .output()
        .map_err(|e| TimingError::Baseline(format!("cannot start `{command}`: {e}")))?;
    if !out.status.success() {
        return Err(TimingError::Baseline(format!(
            "`{command}` exited with {}: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let (histogram, overflows, max_us) = parse_cyclictest_histogram(&text)?;
    Ok(CyclictestResult {
        histogram,
        overflows,
        max_us,
        command,
    })
}

/// Parse the output of `cyclictest -q -t1 -h US`: lines `LATENCY_US COUNT` and the summary
/// comments `# Max Latencies: N`, `# Histogram Overflows: N`. Returns the histogram (ns),
/// the overflow count and the maximum (µs). Only the first thread's column is read.
pub fn parse_cyclictest_histogram(text: &str) -> Result<(Histogram<u64>, u64, u64), TimingError> {
    let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)
        .map_err(|e| TimingError::Baseline(format!("histogram: {e}")))?;
    let mut overflows = 0_u64;
    let mut max_us: Option<u64> = None;
    let first_number = |rest: &str, line: &str| -> Result<u64, TimingError> {
        rest.split_whitespace()
            .next()
            .and_then(|t| t.parse::<u64>().ok())
            .ok_or_else(|| TimingError::Baseline(format!("cannot parse line {line:?}")))
    };
    for line in text.lines() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max_us = Some(first_number(rest, line)?);
        } else if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            overflows = first_number(rest, line)?;
        } else if line.starts_with('#') {
            continue;
        } else {
            let mut it = line.split_whitespace();
            let (Some(lat), Some(cnt)) = (it.next(), it.next()) else {
                continue; // e.g. "defaulting realtime priority to 2"
            };
            let (Ok(lat_us), Ok(count)) = (lat.parse::<u64>(), cnt.parse::<u64>()) else {
                continue;
            };
            if count > 0 {
                h.saturating_record_n(lat_us.saturating_mul(1_000), count);
            }
        }
    }
    let max_us = max_us.ok_or_else(|| {
        TimingError::Baseline("no `# Max Latencies:` line in cyclictest output".into())
    })?;
    if overflows > 0 {
        h.saturating_record_n(max_us.saturating_mul(1_000), overflows);
    }
    Ok((h, overflows, max_us))
}

/// Rig / baseline ratios of the lateness percentiles (rig value divided by baseline value;
/// `NaN` where the baseline is 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineRatios {
    /// p50 ratio.
    pub p50: f64,
    /// p90 ratio.
    pub p90: f64,
    /// p99 ratio.
    pub p99: f64,
    /// p99.9 ratio.
    pub p999: f64,
    /// max ratio.
    pub max: f64,
}

impl BaselineRatios {
    /// Ratios `rig / baseline`.
    pub fn new(rig: &MetricSummary, baseline: &MetricSummary) -> Self {
        let r = |a: f64, b: f64| if b == 0.0 { f64::NAN } else { a / b };
        BaselineRatios {
            p50: r(rig.p50, baseline.p50),
            p90: r(rig.p90, baseline.p90),
            p99: r(rig.p99, baseline.p99),
            p999: r(rig.p999, baseline.p999),
            max: r(rig.max, baseline.max),
        }
    }

    /// A three-row table: rig, baseline (µs), ratio.
    pub fn table(rig: &MetricSummary, baseline: &MetricSummary) -> String {
        let q = Self::new(rig, baseline);
        let mut s = format!(
            "{:<12} {:>10} {:>10} {:>10} {:>10} {:>10}\n",
            "lateness", "p50", "p90", "p99", "p99.9", "max"
        );
        for (name, v) in [("rig [µs]", rig), ("cyclictest", baseline)] {
            s.push_str(&format!(
                "{:<12} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1}\n",
                name, v.p50, v.p90, v.p99, v.p999, v.max
            ));
        }
        s.push_str(&format!(
            "{:<12} {:>10.2} {:>10.2} {:>10.2} {:>10.2} {:>10.2}\n",
            "ratio", q.p50, q.p90, q.p99, q.p999, q.max
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cyclictest output written by hand (layout copied from a real run on this VM):
    /// 3 samples at 15 µs, 5 at 16 µs, 1 at 40 µs, 1 overflow above 200 µs, max 322 µs.
    const SAMPLE: &str = "defaulting realtime priority to 2\n\
        # /dev/cpu_dma_latency set to 0us\n\
        # Histogram\n\
        000014 000000\n\
        000015 000003\n\
        000016 000005\n\
        000040 000001\n\
        # Total: 000000009\n\
        # Min Latencies: 00015\n\
        # Avg Latencies: 00018\n\
        # Max Latencies: 00322\n\
        # Histogram Overflows: 00001\n\
        # Histogram Overflow at cycle number:\n\
        # Thread 0: 00271\n";

    #[test]
    fn parses_hand_written_histogram() {
        let (h, overflows, max_us) = parse_cyclictest_histogram(SAMPLE).unwrap();
        assert_eq!(overflows, 1);
        assert_eq!(max_us, 322);
        assert_eq!(h.len(), 3 + 5 + 1 + 1);
        assert_eq!(h.count_at(15_000), 3);
        assert_eq!(h.count_at(16_000), 5);
        assert_eq!(h.count_at(40_000), 1);
        assert!(h.equivalent(h.max(), 322_000));
        // median of [15,15,15,16,16,16,16,16,40,322] is 16 µs (5th/6th values)
        assert!(h.equivalent(h.value_at_quantile(0.5), 16_000));
    }

    #[test]
    fn missing_summary_is_an_error() {
        assert!(parse_cyclictest_histogram("000015 000003\n").is_err());
    }

    #[test]
    fn args_match_rate_and_policy() {
        let mut o = CyclictestOptions::new(1000, 2.0);
        assert_eq!(o.loops, 2000);
        let a = o.args().unwrap();
        assert!(a.contains(&"-i1000".to_string()));
        assert!(a.contains(&"-l2000".to_string()));
        assert!(a.contains(&"--policy=other".to_string()));
        assert!(a.contains(&"--default-system".to_string()));
        o.sched_fifo_priority = Some(50);
        o.rate_hz = 100;
        let a = o.args().unwrap();
        assert!(a.contains(&"-p50".to_string()));
        assert!(a.contains(&"--policy=fifo".to_string()));
        assert!(a.contains(&"-i10000".to_string()));
        o.rate_hz = 0;
        assert!(o.args().is_err());
    }

    #[test]
    fn ratios_divide_rig_by_baseline() {
        let rig = MetricSummary {
            count: 10,
            p50: 40.0,
            p90: 60.0,
            p99: 120.0,
            p999: 300.0,
            max: 2000.0,
            mean: 45.0,
            clamped: 0,
        };
        let base = MetricSummary {
            p50: 20.0,
            p90: 30.0,
            p99: 100.0,
            p999: 0.0,
            ..rig
        };
        let q = BaselineRatios::new(&rig, &base);
        assert_eq!(q.p50, 2.0);
        assert_eq!(q.p90, 2.0);
        assert_eq!(q.p99, 1.2);
        assert!(q.p999.is_nan());
        assert_eq!(q.max, 1.0);
    }
}
