//! Reports: JSON round trip, percentiles against sorted raw data, clamping, text table, and the
//! HdrHistogram interval log read back with the hdrhistogram crate's own reader.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use base64::Engine as _;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::Histogram;
use timing::{
    DeadlineMonitor, IntervalLog, LoopStats, LoopStatsConfig, Metric, MetricSummary, TimingReport,
};

const P: u64 = 1_000_000;

/// Deterministic pseudo-random values [ns] (64-bit LCG, Knuth's MMIX constants) spread over
/// `lo..lo+span`.
fn values(seed: u64, n: usize, lo: u64, span: u64) -> Vec<u64> {
    let mut x = seed;
    (0..n)
        .map(|_| {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            lo + (x >> 11) % span
        })
        .collect()
}

fn filled_stats() -> (LoopStats, DeadlineMonitor) {
    let mut s = LoopStats::new(&LoopStatsConfig::default(), P, 0).unwrap();
    for v in values(1, 5_000, 1_000, 200_000) {
        s.record_lateness_ns(v);
    }
    for v in values(2, 5_000, 50_000, 400_000) {
        s.record_compute_ns(v);
    }
    for v in values(3, 5_000, 20_000, 3_000_000) {
        s.record_e2e_ns(v);
    }
    s.record_misses(3);
    let mut m = DeadlineMonitor::new(20_000_000).unwrap();
    m.on_input(0);
    m.on_input(45_000_001); // 2 misses
    (s, m)
}

#[test]
fn report_json_round_trips_to_an_equal_value() {
    let (stats, mon) = filled_stats();
    let never = DeadlineMonitor::new(5_000_000).unwrap();
    let report = TimingReport::from_stats(
        &stats,
        &[("wheels/telemetry", &mon), ("guidance/command", &never)],
    );
    let json = report.to_json().unwrap();
    let back = TimingReport::from_json(&json).unwrap();
    assert_eq!(back, report);
    // The soak JSON layout of issue 5: unit in the object key, p50/p99/p999/max inside.
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    for key in ["p50", "p90", "p99", "p999", "max", "count"] {
        assert!(
            v["lateness_us"][key].is_number(),
            "lateness_us.{key} in {json}"
        );
    }
    assert_eq!(v["rate_hz"].as_f64(), Some(1000.0));
    assert_eq!(v["misses"].as_u64(), Some(3));
    assert_eq!(v["monitors"][0]["misses"].as_u64(), Some(2));
    assert_eq!(v["monitors"][1]["armed"].as_bool(), Some(false));
    // Unknown fields are refused.
    let mut bad = v.clone();
    bad["lateness_us"]["p42"] = serde_json::json!(1.0);
    assert!(TimingReport::from_json(&bad.to_string()).is_err());
}

#[test]
fn summary_percentiles_match_sorted_raw_data() {
    // Truth: nearest-rank percentiles of the sorted raw values; the histogram reports the
    // highest value equivalent to that sample's bucket (3 significant digits).
    let (stats, _) = filled_stats();
    let mut raw = values(2, 5_000, 50_000, 400_000);
    raw.sort_unstable();
    let h = stats.histogram(Metric::Compute);
    let s = stats.summary(Metric::Compute);
    let rank = |q: f64| raw[((q * raw.len() as f64).ceil() as usize).max(1) - 1];
    for (q, got_us) in [
        (0.5, s.p50),
        (0.9, s.p90),
        (0.99, s.p99),
        (0.999, s.p999),
        (1.0, s.max),
    ] {
        let want_ns = h.highest_equivalent(rank(q));
        assert_eq!(got_us, want_ns as f64 / 1_000.0, "q = {q}");
    }
    let mean_ns = raw.iter().map(|&v| v as f64).sum::<f64>() / raw.len() as f64;
    // 3 significant digits: each value is known to 1 part in 1000 (HdrHistogram's guarantee).
    const REL_TOL_3_DIGITS: f64 = 1e-3;
    assert!((s.mean * 1_000.0 - mean_ns).abs() <= REL_TOL_3_DIGITS * mean_ns);
    assert_eq!(s.count, 5_000);
}

#[test]
fn values_above_the_range_are_clamped_and_counted() {
    const HIGH_NS: u64 = 1_000_000;
    let cfg = LoopStatsConfig {
        highest_trackable_ns: HIGH_NS,
        significant_digits: 3,
    };
    let mut s = LoopStats::new(&cfg, P, 0).unwrap();
    s.record_e2e_ns(10);
    s.record_e2e_ns(HIGH_NS); // at the limit: not clamped
    for _ in 0..3 {
        s.record_e2e_ns(5 * HIGH_NS);
    }
    s.record_e2e_ns(u64::MAX);
    let h = s.histogram(Metric::EndToEnd);
    assert_eq!(h.len(), 6);
    assert_eq!(s.clamped(Metric::EndToEnd), 4);
    assert!(h.equivalent(h.max(), HIGH_NS));
    let sum = s.summary(Metric::EndToEnd);
    assert_eq!(sum.clamped, 4);
    assert_eq!(s.clamped(Metric::Lateness), 0);
}

#[test]
fn empty_metrics_summarise_to_zero() {
    let s = LoopStats::new(&LoopStatsConfig::default(), P, 0).unwrap();
    let z = s.summary(Metric::EndToEnd);
    assert_eq!(
        z,
        MetricSummary {
            count: 0,
            p50: 0.0,
            p90: 0.0,
            p99: 0.0,
            p999: 0.0,
            max: 0.0,
            mean: 0.0,
            clamped: 0
        }
    );
}

#[test]
fn text_table_has_every_column_and_counter() {
    let (stats, mon) = filled_stats();
    let r = TimingReport::from_stats(&stats, &[("wheels/telemetry", &mon)]);
    let t = r.text_table();
    for col in [
        "count", "p50", "p90", "p99", "p99.9", "max", "clamped", "[µs]",
    ] {
        assert!(t.contains(col), "column {col} missing:\n{t}");
    }
    for row in ["lateness", "compute", "e2e", "wheels/telemetry"] {
        assert!(t.contains(row), "row {row} missing:\n{t}");
    }
    assert!(t.contains("ticks 0, misses 3"), "{t}");
    // The lateness row shows its p99 with one decimal, in µs.
    assert!(t.contains(&format!("{:.1}", r.lateness_us.p99)), "{t}");
}

/// Decode one interval line's histogram with the crate's own reader path.
fn decode(b64: &str) -> Histogram<u64> {
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(b64)
        .unwrap();
    Deserializer::new().deserialize(&mut &bytes[..]).unwrap()
}

#[test]
fn interval_log_reads_back_with_the_same_counts() {
    const BASE_NS: u64 = 7_000_000_000; // monotonic time of the run start
    let start_time = UNIX_EPOCH + Duration::from_secs(1_700_000_000);
    let mut log = IntervalLog::new(start_time, BASE_NS, "run test-0001").unwrap();
    let mut stats = LoopStats::new(&LoopStatsConfig::default(), P, BASE_NS).unwrap();
    // Three 1-s intervals with different data; keep copies of what each interval held.
    let mut expected: Vec<(String, Duration, Histogram<u64>)> = Vec::new();
    for i in 0..3_u64 {
        for v in values(10 + i, 1_000, 1_000, 100_000 * (i + 1)) {
            stats.record_lateness_ns(v);
        }
        for v in values(20 + i, 500, 100_000, 50_000) {
            stats.record_compute_ns(v);
        }
        if i != 1 {
            stats.record_e2e_ns(1_234_567 * (i + 1)); // interval 1 has an empty e2e histogram
        }
        for m in Metric::ALL {
            expected.push((
                m.tag().to_string(),
                Duration::from_secs(i),
                stats.interval_histogram(m).clone(),
            ));
        }
        stats
            .end_interval(BASE_NS + (i + 1) * 1_000_000_000, &mut log)
            .unwrap();
        assert!(
            stats.interval_histogram(Metric::Lateness).is_empty(),
            "interval reset"
        );
    }
    let text = std::str::from_utf8(log.as_bytes()).unwrap();
    assert!(text.contains("#[Histogram log format version 1.3]"));
    assert!(text.contains("\"StartTimestamp\",\"Interval_Length\""));

    let mut start_seen = None;
    let mut base_seen = None;
    let mut got = Vec::new();
    for e in IntervalLogIterator::new(log.as_bytes()) {
        match e.unwrap() {
            LogEntry::StartTime(t) => start_seen = Some(t),
            LogEntry::BaseTime(t) => base_seen = Some(t),
            LogEntry::Interval(ilh) => {
                assert_eq!(ilh.duration(), Duration::from_secs(1));
                got.push((
                    ilh.tag()
                        .map(|t| t.as_str().to_string())
                        .unwrap_or_default(),
                    ilh.start_timestamp(),
                    ilh.max(),
                    decode(ilh.encoded_histogram()),
                ));
            }
        }
    }
    let epoch = start_time.duration_since(SystemTime::UNIX_EPOCH).unwrap();
    assert_eq!(start_seen, Some(epoch));
    assert_eq!(base_seen, Some(epoch));
    assert_eq!(got.len(), expected.len());
    for ((tag, start, max, h), (etag, estart, eh)) in got.iter().zip(&expected) {
        assert_eq!(tag, etag);
        assert_eq!(start, estart);
        assert_eq!(h.len(), eh.len(), "{tag} @ {start:?}");
        assert_eq!(*max, eh.max() as f64, "max column, ns");
        let counts: Vec<(u64, u64)> = h
            .iter_recorded()
            .map(|v| (v.value_iterated_to(), v.count_at_value()))
            .collect();
        let ecounts: Vec<(u64, u64)> = eh
            .iter_recorded()
            .map(|v| (v.value_iterated_to(), v.count_at_value()))
            .collect();
        assert_eq!(counts, ecounts, "{tag} @ {start:?}");
    }
    // The intervals add up to the whole-run histogram.
    let total_lateness: u64 = got
        .iter()
        .filter(|g| g.0 == "lateness")
        .map(|g| g.3.len())
        .sum();
    assert_eq!(total_lateness, stats.histogram(Metric::Lateness).len());
    let mut out = Vec::new();
    log.write_to(&mut out).unwrap();
    assert_eq!(out, log.as_bytes());
}

#[test]
fn bad_tag_is_refused() {
    let mut log = IntervalLog::new(UNIX_EPOCH, 0, "x").unwrap();
    let h = Histogram::<u64>::new_with_bounds(1, 1_000, 3).unwrap();
    assert!(log.append("two words", 0, 1, &h).is_err());
}

#[test]
fn prewarm_leaves_the_log_unchanged_and_drain_concatenates_to_the_whole_log() {
    // Truth: the same intervals written without prewarm and without draining.
    let start_time = UNIX_EPOCH + Duration::from_secs(1_700_000_000);
    let run = |prewarm: bool, drain: bool| -> Vec<u8> {
        let mut log = IntervalLog::new(start_time, 0, "run prewarm").unwrap();
        let mut stats = LoopStats::new(&LoopStatsConfig::default(), P, 0).unwrap();
        if prewarm {
            log.prewarm(stats.histogram(Metric::Lateness), 3).unwrap();
        }
        let mut out = Vec::new();
        for i in 0..4_u64 {
            for v in values(40 + i, 2_000, 1_000, 5_000_000 * (i + 1)) {
                stats.record_lateness_ns(v);
                stats.record_e2e_ns(v / 2);
            }
            stats
                .end_interval((i + 1) * 1_000_000_000, &mut log)
                .unwrap();
            if drain {
                log.drain_to(&mut out).unwrap();
                assert!(log.as_bytes().is_empty());
            }
        }
        if !drain {
            out.extend_from_slice(log.as_bytes());
        }
        out
    };
    let plain = run(false, false);
    assert!(!String::from_utf8_lossy(&plain).contains("prewarm,"));
    assert_eq!(run(true, false), plain);
    assert_eq!(run(true, true), plain);
    assert_eq!(
        IntervalLogIterator::new(&plain)
            .filter(|e| matches!(e, Ok(LogEntry::Interval(_))))
            .count(),
        12
    );
}

#[test]
fn read_intervals_gives_back_every_interval_and_skips_a_cut_line() {
    // Truth: the histograms appended (their counts and max), in order, and a tail read from
    // a line start (as `rig top` does) giving the same last intervals.
    let base = 5_000_000_000u64;
    let mut log = IntervalLog::new(SystemTime::now(), base, "read back").unwrap();
    let mut expect = Vec::new();
    for k in 0..4u64 {
        let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).unwrap();
        for v in values(k + 1, 200 + 10 * k as usize, 1_000 * (k + 1), 50_000) {
            h.record(v).unwrap();
        }
        for tag in ["lateness", "e2e"] {
            log.append(tag, base + k * P * 1000, P * 1000, &h).unwrap();
            expect.push((tag, k as f64, h.len(), h.max()));
        }
    }
    let all = timing::read_intervals(log.as_bytes());
    assert_eq!(all.len(), expect.len());
    for (got, (tag, start_s, n, max)) in all.iter().zip(&expect) {
        assert_eq!(got.tag, *tag);
        assert!(
            (got.start_s - start_s).abs() < 1e-3,
            "{} vs {start_s}",
            got.start_s
        );
        assert!((got.duration_s - 1.0).abs() < 1e-3);
        assert_eq!((got.hist.len(), got.hist.max()), (*n, *max));
    }
    // A log cut in the middle of its last line (the writer is appending): that line is
    // skipped, the others read.
    let bytes = log.as_bytes();
    let cut = &bytes[..bytes.len() - 20];
    assert_eq!(timing::read_intervals(cut).len(), expect.len() - 1);
    // The tail from the start of the third-last line.
    let text = std::str::from_utf8(bytes).unwrap();
    let starts: Vec<usize> = text.match_indices('\n').map(|(i, _)| i + 1).collect();
    let tail = &bytes[starts[starts.len() - 4]..];
    let last = timing::read_intervals(tail);
    assert_eq!(last.len(), 3);
    assert_eq!(last[2].hist.max(), expect[7].3);
}
