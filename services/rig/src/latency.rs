//! `latency.png` of a real-time run folder (`rig soak`, `rig report`): the field's view of
//! jitter tails, drawn with the report's plot code (`crate::plots`).
//!
//! 1. **Lateness, percentile distribution.** Per role, the wake-up lateness of the whole run
//!    (every interval of `timing-<role>.hlog` added up) against 1/(1 − percentile) on a log
//!    axis, the convention of HdrHistogram's percentile plots: x = 10 is p90, 100 is p99,
//!    1000 is p99.9; the curve ends at the sample count (the maximum). Latency on a log
//!    axis too (µs). With a baseline (`cyclictest.hlog`, written by `rig soak --baseline`)
//!    cyclictest's lateness at the plant's rate, priority and CPU is on the same axes.
//! 2. **End-to-end latency, percentile distribution**, per role, the same axes.
//! 3. **Per interval** (`[realtime] interval_log_s`, 1 s by default): each role's lateness
//!    p99 and max against the time since its loop started, with every logged miss
//!    (`timing-<role>.json`, `miss_events`) as a dashed vertical line.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::Context;
use hdrhistogram::Histogram;
use timing::{LoggedInterval, Metric, NS_PER_US};

use crate::plots::{self, Curve, Panel};
use crate::procs::ROLES;

/// The baseline's interval log in a run folder (one `lateness` interval: cyclictest's
/// histogram, ns).
pub const BASELINE_HLOG: &str = "cyclictest.hlog";
/// The plot's file name.
pub const LATENCY_PNG: &str = "latency.png";
/// A role's distribution is drawn from this many samples on (guidance wakes once per
/// sampling time: a short soak gives it one or two).
const MIN_SAMPLES: u64 = 10;
/// Dashed miss lines drawn at most (a run with more misses shows the first ones).
const MAX_MISS_LINES: usize = 400;

/// Writes cyclictest's histogram (ns) as a one-interval log `cyclictest.hlog` in `dir`.
pub fn write_baseline_hlog(
    dir: &Path,
    hist: &Histogram<u64>,
    duration_s: f64,
    command: &str,
) -> anyhow::Result<PathBuf> {
    let mut log = timing::IntervalLog::new(
        std::time::SystemTime::now(),
        0,
        &format!("cyclictest baseline: {command}"),
    )?;
    log.append(Metric::Lateness.tag(), 0, (duration_s * 1e9) as u64, hist)?;
    let p = dir.join(BASELINE_HLOG);
    let mut f = fs::File::create(&p).with_context(|| p.display().to_string())?;
    log.write_to(&mut f)?;
    Ok(p)
}

/// The percentile distribution of `h` (ns) as (log10 of 1/(1 − q), log10 of µs) points:
/// 20 points per decade of 1/(1 − q), up to the sample count, then the maximum there.
pub fn percentile_curve(h: &Histogram<u64>) -> Curve {
    let n = h.len();
    if n == 0 {
        return Curve::new();
    }
    let top = (n as f64).log10();
    let us = |v: u64| (v.max(1) as f64 / NS_PER_US).log10();
    let mut c = Curve::new();
    let mut i = 0u32;
    loop {
        let x = f64::from(i) / 20.0;
        if x >= top {
            break;
        }
        let q = 1.0 - 10f64.powf(-x);
        c.push((x, us(h.value_at_quantile(q))));
        i += 1;
    }
    c.push((top.max(0.0), us(h.max())));
    c
}

/// Every interval of a log, by tag, and the whole-run sum of tag `tag`.
fn sum_of(intervals: &[LoggedInterval], tag: &str) -> Option<Histogram<u64>> {
    let mut it = intervals.iter().filter(|i| i.tag == tag);
    let mut total = it.next()?.hist.clone();
    for i in it {
        total.add(&i.hist).ok()?;
    }
    Some(total)
}

/// Writes `latency.png` into the real-time run folder `dir`; `None` when the folder has no
/// interval logs (not a real-time run).
pub fn latency_png(dir: &Path) -> anyhow::Result<Option<PathBuf>> {
    let mut late: Vec<Curve> = Vec::new();
    let mut late_labels: Vec<String> = Vec::new();
    let mut e2e: Vec<Curve> = Vec::new();
    let mut e2e_labels: Vec<String> = Vec::new();
    let mut series: Vec<Curve> = Vec::new();
    let mut series_labels: Vec<String> = Vec::new();
    let mut misses: Vec<f64> = Vec::new();
    let mut any = false;
    for role in ROLES {
        let p = dir.join(node::realtime::hlog_file_name(role));
        let Ok(bytes) = fs::read(&p) else { continue };
        any = true;
        let iv = timing::read_intervals(&bytes);
        let slug = role.slug();
        if let Some(h) = sum_of(&iv, Metric::Lateness.tag()).filter(|h| h.len() >= MIN_SAMPLES) {
            late.push(percentile_curve(&h));
            late_labels.push(format!("{slug} lateness ({} ticks)", h.len()));
        }
        if let Some(h) = sum_of(&iv, Metric::EndToEnd.tag()).filter(|h| h.len() >= MIN_SAMPLES) {
            e2e.push(percentile_curve(&h));
            e2e_labels.push(format!("{slug} e2e ({} samples)", h.len()));
        }
        let per: Vec<&LoggedInterval> = iv
            .iter()
            .filter(|i| i.tag == Metric::Lateness.tag() && !i.hist.is_empty())
            .collect();
        if per.len() >= 2 && per.iter().map(|i| i.hist.len()).sum::<u64>() >= MIN_SAMPLES {
            let at = |i: &LoggedInterval| i.start_s + i.duration_s;
            series.push(
                per.iter()
                    .map(|i| (at(i), i.hist.value_at_quantile(0.99) as f64 / NS_PER_US))
                    .collect(),
            );
            series_labels.push(format!("{slug} p99"));
            series.push(
                per.iter()
                    .map(|i| (at(i), i.hist.max() as f64 / NS_PER_US))
                    .collect(),
            );
            series_labels.push(format!("{slug} max"));
        }
        let jp = dir.join(node::realtime::timing_file_name(role));
        if let Ok(text) = fs::read_to_string(&jp) {
            let t: node::realtime::RoleTiming =
                serde_json::from_str(&text).with_context(|| jp.display().to_string())?;
            if t.start_monotonic_ns > 0 {
                misses.extend(
                    t.miss_events
                        .iter()
                        .map(|m| m.t_ns.saturating_sub(t.start_monotonic_ns) as f64 * 1e-9),
                );
            }
        }
    }
    if !any {
        return Ok(None);
    }
    if let Ok(bytes) = fs::read(dir.join(BASELINE_HLOG)) {
        let iv = timing::read_intervals(&bytes);
        if let Some(h) = sum_of(&iv, Metric::Lateness.tag()).filter(|h| h.len() >= MIN_SAMPLES) {
            late.push(percentile_curve(&h));
            late_labels.push(format!("cyclictest baseline ({} loops)", h.len()));
        }
    }
    misses.sort_by(f64::total_cmp);
    let n_misses = misses.len();
    misses.truncate(MAX_MISS_LINES);
    let miss_label = format!(
        "logged miss ({n_misses}{})",
        if n_misses > MAX_MISS_LINES {
            format!(", first {MAX_MISS_LINES} drawn")
        } else {
            String::new()
        }
    );
    let x_pct = "1/(1 - percentile): 10 = p90, 100 = p99, 1000 = p99.9 (log)";
    let panels = [
        Panel {
            title: "Wake-up lateness, percentile distribution (whole run)",
            x_label: x_pct,
            y_label: "lateness [us] (log)",
            runs: &late,
            run_labels: &late_labels,
            log_x: true,
            log_y: true,
            ..Panel::default()
        },
        Panel {
            title: "End-to-end latency, percentile distribution (whole run)",
            x_label: x_pct,
            y_label: "end-to-end [us] (log)",
            runs: &e2e,
            run_labels: &e2e_labels,
            log_x: true,
            log_y: true,
            ..Panel::default()
        },
        Panel {
            title: "Lateness per logged interval: p99 and max; misses dashed",
            x_label: "time since the role's loop started [s]",
            y_label: "lateness [us]",
            runs: &series,
            run_labels: &series_labels,
            markers: &misses,
            markers_label: &miss_label,
            ..Panel::default()
        },
    ];
    let out = dir.join(LATENCY_PNG);
    plots::draw(&out, &panels)?;
    Ok(Some(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_percentile_curve_reads_the_histogram_at_1_over_1_minus_q() {
        // Truth: 1000 samples 1..=1000 µs: p90 = 900 µs at x = 1 (10 = 1/(1 - 0.9)),
        // p99 = 990 µs at x = 2, the maximum 1000 µs at x = 3 (the count).
        let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).unwrap();
        for v in 1..=1000u64 {
            h.record(v * 1000).unwrap();
        }
        let c = percentile_curve(&h);
        let at = |x: f64| {
            c.iter()
                .find(|p| (p.0 - x).abs() < 1e-9)
                .map(|p| 10f64.powf(p.1))
                .unwrap()
        };
        assert!((at(1.0) - 900.0).abs() <= 1.0, "{}", at(1.0));
        assert!((at(2.0) - 990.0).abs() <= 1.0, "{}", at(2.0));
        let last = c.last().unwrap();
        assert!((last.0 - 3.0).abs() < 1e-9);
        assert!((10f64.powf(last.1) - 1000.0).abs() <= 1.0);
        // Monotone in both coordinates.
        assert!(c.windows(2).all(|w| w[1].0 > w[0].0 && w[1].1 >= w[0].1));
        assert!(percentile_curve(&Histogram::<u64>::new(3).unwrap()).is_empty());
    }
}
