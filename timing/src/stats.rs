//! Loop statistics on hdrhistogram, and the reports made from them.
//!
//! [`LoopStats`] keeps three histograms of nanosecond values — wake-up lateness (period
//! jitter), compute time, end-to-end latency (state published → torque applied) — each twice:
//! for the whole run and for the current interval of the [`IntervalLog`]. Histograms are sized
//! at creation (`1 ns ..= highest_trackable_ns`, auto-resize off), so recording allocates
//! nothing; a value above the highest trackable one is recorded as that value and counted in
//! `clamped`.
//!
//! Reports:
//! * [`TimingReport`]: serde struct (JSON round-trips to an equal value) and a text table
//!   (`Display`) with count, p50, p90, p99, p99.9, max (µs) and the miss counters.
//! * [`IntervalLog`]: an HdrHistogram interval log (Java `HistogramLogWriter` layout, V2
//!   compressed histograms in base64, one tag per metric), readable by `HistogramLogProcessor`
//!   and the hdrhistogram crate's `IntervalLogIterator`. Values in the log are nanoseconds.
//!
//! Percentiles are HdrHistogram values: exact to `significant_digits` (default 3, i.e. within
//! 0.1 %), reported as the highest value equivalent to the bucket.

use std::time::{Duration, SystemTime};

use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use crate::deadline::DeadlineMonitor;
use crate::pacer::Tick;
use crate::{TimingError, NS_PER_S, NS_PER_US};

/// Histogram sizing for [`LoopStats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopStatsConfig {
    /// Largest value recorded as is (ns); larger values are clamped to it and counted.
    /// Default 60 s: anything longer is a stall, not jitter.
    pub highest_trackable_ns: u64,
    /// HdrHistogram significant decimal digits (1..=5). Default 3 (0.1 % value resolution).
    pub significant_digits: u8,
}

impl Default for LoopStatsConfig {
    fn default() -> Self {
        LoopStatsConfig {
            highest_trackable_ns: 60 * NS_PER_S,
            significant_digits: 3,
        }
    }
}

/// The measured quantities.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// Wake-up lateness: woke − deadline (ns) (period jitter).
    Lateness,
    /// Compute time of one tick (ns).
    Compute,
    /// End-to-end latency, state published → torque applied (ns).
    EndToEnd,
}

impl Metric {
    /// All metrics, in report order.
    pub const ALL: [Metric; 3] = [Metric::Lateness, Metric::Compute, Metric::EndToEnd];

    /// Short name, also the interval-log tag.
    pub fn tag(self) -> &'static str {
        match self {
            Metric::Lateness => "lateness",
            Metric::Compute => "compute",
            Metric::EndToEnd => "e2e",
        }
    }
}

/// One metric's histograms.
#[derive(Debug, Clone)]
struct Series {
    total: Histogram<u64>,
    interval: Histogram<u64>,
    clamped: u64,
}

impl Series {
    fn new(cfg: &LoopStatsConfig) -> Result<Self, TimingError> {
        let make = || {
            Histogram::<u64>::new_with_bounds(1, cfg.highest_trackable_ns, cfg.significant_digits)
                .map_err(|source| TimingError::Histogram {
                    highest_trackable_ns: cfg.highest_trackable_ns,
                    significant_digits: cfg.significant_digits,
                    source,
                })
        };
        Ok(Series {
            total: make()?,
            interval: make()?,
            clamped: 0,
        })
    }

    /// Record one value (ns); no allocation (pre-sized, no auto-resize).
    #[inline]
    fn record(&mut self, value_ns: u64) {
        let high = self.total.high();
        let v = if value_ns > high {
            self.clamped = self.clamped.saturating_add(1);
            high
        } else {
            value_ns
        };
        // v <= high, so these never clamp further; saturating_record cannot fail or resize.
        self.total.saturating_record(v);
        self.interval.saturating_record(v);
    }
}

/// Statistics of one paced loop. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct LoopStats {
    period_ns: u64,
    lateness: Series,
    compute: Series,
    e2e: Series,
    ticks: u64,
    misses: u64,
    missed_slots: u64,
    overruns: u64,
    interval_start_ns: u64,
}

impl LoopStats {
    /// Empty statistics for a loop of period `period_ns` (ns) whose first interval starts at
    /// `start_ns` [ns, clock axis]. Allocates the six histograms now.
    pub fn new(cfg: &LoopStatsConfig, period_ns: u64, start_ns: u64) -> Result<Self, TimingError> {
        Ok(LoopStats {
            period_ns,
            lateness: Series::new(cfg)?,
            compute: Series::new(cfg)?,
            e2e: Series::new(cfg)?,
            ticks: 0,
            misses: 0,
            missed_slots: 0,
            overruns: 0,
            interval_start_ns: start_ns,
        })
    }

    fn series(&self, m: Metric) -> &Series {
        match m {
            Metric::Lateness => &self.lateness,
            Metric::Compute => &self.compute,
            Metric::EndToEnd => &self.e2e,
        }
    }

    /// Count a tick and record its lateness, missed slots and overrun. No allocation.
    #[inline]
    pub fn record_tick(&mut self, tick: &Tick) {
        self.ticks = self.ticks.saturating_add(1);
        self.missed_slots = self.missed_slots.saturating_add(tick.missed_slots);
        if tick.overrun {
            self.overruns = self.overruns.saturating_add(1);
        }
        self.lateness.record(tick.lateness_ns);
    }

    /// Record a wake-up lateness (ns) without counting a tick. No allocation.
    #[inline]
    pub fn record_lateness_ns(&mut self, lateness_ns: u64) {
        self.lateness.record(lateness_ns);
    }

    /// Record a tick's compute time (ns). No allocation.
    #[inline]
    pub fn record_compute_ns(&mut self, compute_ns: u64) {
        self.compute.record(compute_ns);
    }

    /// Record an end-to-end latency, state published → torque applied (ns). No allocation.
    #[inline]
    pub fn record_e2e_ns(&mut self, e2e_ns: u64) {
        self.e2e.record(e2e_ns);
    }

    /// Count one deadline miss (e.g. a late torque replaced by the last one). No allocation.
    #[inline]
    pub fn record_miss(&mut self) {
        self.misses = self.misses.saturating_add(1);
    }

    /// Count `n` deadline misses. No allocation.
    #[inline]
    pub fn record_misses(&mut self, n: u64) {
        self.misses = self.misses.saturating_add(n);
    }

    /// Loop period (ns).
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }
    /// Ticks counted.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }
    /// Deadline misses counted.
    pub fn misses(&self) -> u64 {
        self.misses
    }
    /// Grid slots skipped by the pacer.
    pub fn missed_slots(&self) -> u64 {
        self.missed_slots
    }
    /// Ticks whose deadline had passed before the pacer was asked to wait.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }
    /// The whole-run histogram of a metric (ns).
    pub fn histogram(&self, m: Metric) -> &Histogram<u64> {
        &self.series(m).total
    }
    /// The current interval's histogram of a metric (ns).
    pub fn interval_histogram(&self, m: Metric) -> &Histogram<u64> {
        &self.series(m).interval
    }
    /// Values of a metric that were clamped to the highest trackable value.
    pub fn clamped(&self, m: Metric) -> u64 {
        self.series(m).clamped
    }

    /// Summary of one metric over the whole run (µs).
    pub fn summary(&self, m: Metric) -> MetricSummary {
        let s = self.series(m);
        MetricSummary::from_histogram(&s.total, s.clamped)
    }

    /// Close the current interval at `now_ns` [ns, clock axis]: append its three histograms to
    /// `log` (tags `lateness`, `compute`, `e2e`) and start a new interval. Not for the per-tick
    /// path (serialising allocates): call it at a low rate (e.g. 1 Hz) between ticks, or once at
    /// the end of the run.
    pub fn end_interval(&mut self, now_ns: u64, log: &mut IntervalLog) -> Result<(), TimingError> {
        let start = self.interval_start_ns;
        let duration_ns = now_ns.saturating_sub(start);
        for m in Metric::ALL {
            log.append(m.tag(), start, duration_ns, &self.series(m).interval)?;
        }
        self.lateness.interval.reset();
        self.compute.interval.reset();
        self.e2e.interval.reset();
        self.interval_start_ns = now_ns;
        Ok(())
    }
}

/// Percentiles of one metric (µs) and its counts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricSummary {
    /// Values recorded.
    pub count: u64,
    /// Median (µs).
    pub p50: f64,
    /// 90th percentile (µs).
    pub p90: f64,
    /// 99th percentile (µs).
    pub p99: f64,
    /// 99.9th percentile (µs).
    pub p999: f64,
    /// Largest value (µs).
    pub max: f64,
    /// Mean (µs).
    pub mean: f64,
    /// Values clamped to the histogram's highest trackable value (so `max` is a lower bound
    /// when this is > 0).
    pub clamped: u64,
}

impl MetricSummary {
    /// Summarise a histogram of nanosecond values; zeros when it is empty.
    pub fn from_histogram(h: &Histogram<u64>, clamped: u64) -> Self {
        if h.is_empty() {
            return MetricSummary {
                count: 0,
                p50: 0.0,
                p90: 0.0,
                p99: 0.0,
                p999: 0.0,
                max: 0.0,
                mean: 0.0,
                clamped,
            };
        }
        let us = |ns: u64| ns as f64 / NS_PER_US;
        MetricSummary {
            count: h.len(),
            p50: us(h.value_at_quantile(0.50)),
            p90: us(h.value_at_quantile(0.90)),
            p99: us(h.value_at_quantile(0.99)),
            p999: us(h.value_at_quantile(0.999)),
            max: us(h.max()),
            mean: h.mean() / NS_PER_US,
            clamped,
        }
    }
}

/// One deadline monitor in a report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorSummary {
    /// What is watched (e.g. the service name `wheels/telemetry`).
    pub name: String,
    /// The deadline (µs).
    pub deadline_us: f64,
    /// Inputs seen.
    pub inputs: u64,
    /// Missed deadline periods.
    pub misses: u64,
    /// Longest run of missed periods.
    pub max_consecutive_misses: u64,
    /// Whether the monitor had been armed by a real input.
    pub armed: bool,
}

impl MonitorSummary {
    /// Summary of `monitor` under `name`.
    pub fn new(name: &str, monitor: &DeadlineMonitor) -> Self {
        MonitorSummary {
            name: name.to_owned(),
            deadline_us: monitor.deadline_ns() as f64 / NS_PER_US,
            inputs: monitor.inputs(),
            misses: monitor.misses(),
            max_consecutive_misses: monitor.max_consecutive_misses(),
            armed: monitor.is_armed(),
        }
    }
}

/// The timing report of one loop: what the rig prints and writes beside a run's results.
/// JSON field names carry the unit (`*_us`, `*_hz`); the percentile fields inside a
/// `*_us` object are µs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingReport {
    /// Loop rate (Hz) = 1e9 / period_ns.
    pub rate_hz: f64,
    /// Loop period (µs).
    pub period_us: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Deadline misses (compute over budget, late inputs replaced by the last value, ...).
    pub misses: u64,
    /// Grid slots skipped because a tick was late by a period or more.
    pub missed_slots: u64,
    /// Ticks that started without sleeping because the previous one overran.
    pub overruns: u64,
    /// Wake-up lateness (period jitter) (µs).
    pub lateness_us: MetricSummary,
    /// Compute time per tick (µs).
    pub compute_us: MetricSummary,
    /// End-to-end latency, state published → torque applied (µs).
    pub e2e_us: MetricSummary,
    /// Per-input deadline monitors.
    pub monitors: Vec<MonitorSummary>,
}

impl TimingReport {
    /// Build the report of `stats`, with the given named monitors.
    pub fn from_stats(stats: &LoopStats, monitors: &[(&str, &DeadlineMonitor)]) -> Self {
        let period_ns = stats.period_ns();
        TimingReport {
            rate_hz: if period_ns == 0 {
                0.0
            } else {
                NS_PER_S as f64 / period_ns as f64
            },
            period_us: period_ns as f64 / NS_PER_US,
            ticks: stats.ticks(),
            misses: stats.misses(),
            missed_slots: stats.missed_slots(),
            overruns: stats.overruns(),
            lateness_us: stats.summary(Metric::Lateness),
            compute_us: stats.summary(Metric::Compute),
            e2e_us: stats.summary(Metric::EndToEnd),
            monitors: monitors
                .iter()
                .map(|(name, m)| MonitorSummary::new(name, m))
                .collect(),
        }
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> Result<String, TimingError> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    /// Parse JSON written by [`to_json`](TimingReport::to_json); unknown fields are refused.
    pub fn from_json(s: &str) -> Result<Self, TimingError> {
        Ok(serde_json::from_str(s)?)
    }

    /// The text table (same as `Display`).
    pub fn text_table(&self) -> String {
        self.to_string()
    }
}

/// Header and one row per metric of the text table.
fn write_metric_rows(
    f: &mut std::fmt::Formatter<'_>,
    rows: &[(&str, &MetricSummary)],
) -> std::fmt::Result {
    writeln!(
        f,
        "{:<10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>8}",
        "[µs]", "count", "p50", "p90", "p99", "p99.9", "max", "clamped"
    )?;
    for (name, s) in rows {
        writeln!(
            f,
            "{:<10} {:>10} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>8}",
            name, s.count, s.p50, s.p90, s.p99, s.p999, s.max, s.clamped
        )?;
    }
    Ok(())
}

impl std::fmt::Display for TimingReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "rate {:.3} Hz (period {:.3} µs): ticks {}, misses {}, missed slots {}, overruns {}",
            self.rate_hz, self.period_us, self.ticks, self.misses, self.missed_slots, self.overruns
        )?;
        write_metric_rows(
            f,
            &[
                ("lateness", &self.lateness_us),
                ("compute", &self.compute_us),
                ("e2e", &self.e2e_us),
            ],
        )?;
        if !self.monitors.is_empty() {
            writeln!(
                f,
                "{:<24} {:>12} {:>10} {:>8} {:>16} {:>6}",
                "input", "deadline_us", "inputs", "misses", "max_consecutive", "armed"
            )?;
            for m in &self.monitors {
                writeln!(
                    f,
                    "{:<24} {:>12.1} {:>10} {:>8} {:>16} {:>6}",
                    m.name, m.deadline_us, m.inputs, m.misses, m.max_consecutive_misses, m.armed
                )?;
            }
        }
        Ok(())
    }
}

/// An HdrHistogram interval log held in memory, written with the hdrhistogram crate's
/// `IntervalLogWriter` and `V2DeflateSerializer` ("V2 compressed", base64), in the layout of the
/// Java `HistogramLogWriter`: a format-version comment, `#[StartTime: ..]`, `#[BaseTime: ..]`
/// (both the run's start, so interval timestamps are seconds since the start), the CSV legend,
/// then one `Tag=<metric>,start,duration,max,histogram` line per metric and interval.
/// Values are nanoseconds; the `max` column is in nanoseconds too (no divisor).
pub struct IntervalLog {
    buf: Vec<u8>,
    serializer: V2DeflateSerializer,
    base_ns: u64,
}

impl std::fmt::Debug for IntervalLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IntervalLog")
            .field("bytes", &self.buf.len())
            .field("base_ns", &self.base_ns)
            .finish()
    }
}

impl IntervalLog {
    /// Start a log. `start_time` is the wall-clock time of the run's start (written as StartTime
    /// and BaseTime), `base_ns` the same instant on the monotonic clock axis, `comment` a free
    /// line (e.g. the run id; newlines become separate comment lines).
    pub fn new(start_time: SystemTime, base_ns: u64, comment: &str) -> Result<Self, TimingError> {
        let mut buf = Vec::with_capacity(64 * 1024);
        let mut serializer = V2DeflateSerializer::new();
        {
            let mut builder = IntervalLogWriterBuilder::new();
            builder
                .add_comment(comment)
                .add_comment("[Histogram log format version 1.3]")
                .add_comment("[values in nanoseconds; tags: lateness, compute, e2e]")
                .with_start_time(start_time)
                .with_base_time(start_time);
            builder
                .begin_log_with(&mut buf, &mut serializer)
                .map_err(|e| TimingError::IntervalLog(e.to_string()))?;
        }
        buf.extend_from_slice(
            b"\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\"\n",
        );
        Ok(IntervalLog {
            buf,
            serializer,
            base_ns,
        })
    }

    /// Append one interval histogram under `tag`, starting at `start_ns` [ns, clock axis] and
    /// lasting `duration_ns` (ns).
    pub fn append(
        &mut self,
        tag: &str,
        start_ns: u64,
        duration_ns: u64,
        histogram: &Histogram<u64>,
    ) -> Result<(), TimingError> {
        let tag = Tag::new(tag).ok_or_else(|| {
            TimingError::IntervalLog(format!("tag {tag:?} contains ',', ' ', CR or LF"))
        })?;
        let offset_ns = start_ns.saturating_sub(self.base_ns);
        // An empty builder writes no header lines: it only appends the histogram line.
        let mut writer = IntervalLogWriterBuilder::new()
            .begin_log_with(&mut self.buf, &mut self.serializer)
            .map_err(|e| TimingError::IntervalLog(e.to_string()))?;
        writer
            .write_histogram(
                histogram,
                Duration::from_nanos(offset_ns),
                Duration::from_nanos(duration_ns),
                Some(tag),
            )
            .map_err(|e| TimingError::IntervalLog(e.to_string()))
    }

    /// The log text so far.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf
    }

    /// Size every buffer of the log for the largest interval it can hold: serialises a
    /// histogram with every bucket of `like`'s range occupied, `tags` times (the lines one
    /// interval adds), then forgets the output. After this, appending and
    /// [`drain_to`](Self::drain_to) reuse the buffers instead of growing them as the
    /// histograms fill up, so a long real-time run's memory stays flat. Allocates (once).
    pub fn prewarm(&mut self, like: &Histogram<u64>, tags: usize) -> Result<(), TimingError> {
        let mut worst = Histogram::<u64>::new_with_bounds(like.low(), like.high(), like.sigfig())
            .map_err(|e| TimingError::IntervalLog(e.to_string()))?;
        let mut v = like.low().max(1);
        let mut n = 1u64;
        while v <= like.high() {
            // Distinct counts per bucket, so the encoding cannot collapse runs.
            worst.saturating_record_n(v, n);
            n = n % 1000 + 1;
            let next = worst.next_non_equivalent(v);
            if next <= v {
                break;
            }
            v = next;
        }
        let len = self.buf.len();
        for _ in 0..tags {
            self.append("prewarm", self.base_ns, 0, &worst)?;
        }
        self.buf.truncate(len);
        Ok(())
    }

    /// Write what the log holds so far to `out` and forget it (the buffer keeps its
    /// capacity), so a long run can append its intervals to a file with flat memory. The
    /// lines written by successive calls concatenate to the whole log.
    pub fn drain_to<W: std::io::Write>(&mut self, out: &mut W) -> Result<(), TimingError> {
        out.write_all(&self.buf)
            .map_err(|e| TimingError::IntervalLog(e.to_string()))?;
        self.buf.clear();
        Ok(())
    }

    /// Write the log to `out` (e.g. a `timing.hlog` file beside a run's results).
    pub fn write_to<W: std::io::Write>(&self, out: &mut W) -> Result<(), TimingError> {
        out.write_all(&self.buf)
            .map_err(|e| TimingError::IntervalLog(e.to_string()))
    }
}
/// One interval of an HdrHistogram interval log, decoded ([`read_intervals`]).
#[derive(Debug, Clone)]
pub struct LoggedInterval {
    /// The metric's tag (`lateness`, `compute`, `e2e`).
    pub tag: String,
    /// \[s\] start of the interval, since the log's base time (the loop's start).
    pub start_s: f64,
    /// \[s\] length of the interval.
    pub duration_s: f64,
    /// The interval's histogram (values in ns).
    pub hist: Histogram<u64>,
}

/// Decodes the interval lines of an interval log (the whole file, or its tail from a line
/// start: `rig top` reads the last kilobytes of a log still being written). A line cut by
/// the writer or otherwise unreadable is skipped, so a log being appended to reads cleanly.
pub fn read_intervals(bytes: &[u8]) -> Vec<LoggedInterval> {
    use base64::Engine as _;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;
    let mut de = Deserializer::new();
    let mut out = Vec::new();
    // Line by line, so one bad line does not end the iteration.
    for line in bytes.split(|b| *b == b'\n') {
        if line.is_empty() || line[0] == b'#' || line.starts_with(b"\"StartTimestamp") {
            continue;
        }
        let mut with_nl = line.to_vec();
        with_nl.push(b'\n');
        let Some(Ok(LogEntry::Interval(ilh))) = IntervalLogIterator::new(&with_nl).next() else {
            continue;
        };
        let Ok(raw) = base64::engine::general_purpose::STANDARD.decode(ilh.encoded_histogram())
        else {
            continue;
        };
        let Ok(hist) = de.deserialize::<u64, _>(&mut raw.as_slice()) else {
            continue;
        };
        out.push(LoggedInterval {
            tag: ilh
                .tag()
                .map(|t| t.as_str().to_string())
                .unwrap_or_default(),
            start_s: ilh.start_timestamp().as_secs_f64(),
            duration_s: ilh.duration().as_secs_f64(),
            hist,
        });
    }
    out
}
