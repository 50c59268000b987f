//! `rig soak FILE --duration D [--rate HZ] [--json] [--baseline [sequential|concurrent]]`: a real-time run of the
//! four processes for a fixed wall time (the scenario forced to `mode = "realtime"`, the
//! time scale set from the rate, the stop time from the duration), its timing table, and
//! with `--baseline` a `cyclictest` run (package rt-tests) at the same rate, SCHED_FIFO
//! priority, CPU and mlockall as the plant, on the same machine, right after it, with each
//! lateness percentile as a ratio rig / cyclictest.
//!
//! `--json` prints one object:
//! `{"rate_hz","ticks","misses","lateness_us":{"p50","p99","p999","max"},"e2e_us":{...},
//! "baseline_lateness_us":{...}}` (baseline `null` without `--baseline` or without
//! cyclictest), plus `duration_s`, `run_dir`, `ratios` (p50/p90/p99/p999/max),
//! `rss_kb` (per role `start`/`end`), `misses_by_role`, `baseline_command`.
//! `lateness`, `e2e` and `misses` are the plant's: wake-up lateness on its absolute grid,
//! state published → telemetry applied, ticks flown on held (ZOH) telemetry.
//!
//! **Steal.** During the soak a thread reads every CPU's steal time from `/proc/stat` once a
//! second (`timing::StealSampler`). The plant logs each miss with its time and whether it
//! woke up only after its budget; each is attributed (`timing::attribute`) to "with steal"
//! (the plant's CPU had steal in that second) or "without steal", and to "late wake-up" or
//! "chain late": `steal_ms`, `steal_ms_by_cpu`, `misses_with_steal`, `misses_without_steal`,
//! `late_wakeup_with_steal`, `late_wakeup_without_steal`, `chain_late`. Issue 5's misses
//! target is judged on `misses_without_steal`; with `--baseline concurrent`, its p99 target
//! on `ratios_concurrent`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use timing::{BaselineRatios, CyclictestOptions, MetricSummary};

use crate::procs::{run_processes, LockstepArgs, RunTiming};
use crate::run::default_run_dir;
use crate::scenario::{RunModeConfig, Scenario};
use crate::UsageError;

/// `rig soak` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct SoakCli {
    /// Scenario file (TOML), e.g. scenarios/soak.toml; run in real-time mode whatever its
    /// `[run] mode`.
    pub file: PathBuf,
    /// Wall time of the soak: seconds, or with a unit (`90s`, `10m`, `1h`); at most 30 days.
    #[arg(long, value_parser = parse_duration_s, allow_negative_numbers = true)]
    pub duration: f64,
    /// Plant tick rate in Hz, in (0, 10000] (default: the scenario's time_scale /
    /// control_period_s).
    #[arg(long, value_parser = crate::options::parse_rate_hz, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Also run cyclictest at the same rate, priority, CPU and mlockall for the same time,
    /// and print the ratios rig / cyclictest: `sequential` (the default of a bare
    /// `--baseline`) after the soak; `concurrent` also during it, on the plant's CPU at one
    /// priority above the plant, and reports both.
    #[arg(long, value_enum, num_args = 0..=1, default_missing_value = "sequential")]
    pub baseline: Option<BaselineMode>,
    /// Run folder (default runs/<scenario>-<time>-<pid>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Process options of `rig run` (prefix, CPU, deadline, test flags).
    #[command(flatten)]
    pub procs: LockstepArgs,
}

/// When `rig soak --baseline` runs cyclictest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BaselineMode {
    /// After the soak, for the same time.
    Sequential,
    /// During the soak (same CPU, one priority higher), then after it as well.
    Concurrent,
}

/// How often the soak samples every CPU's steal time (`/proc/stat`).
pub const STEAL_PERIOD: std::time::Duration = std::time::Duration::from_secs(1);

/// Parses `600`, `600s`, `10m`, `1h`, `1.5m` into seconds.
pub fn parse_duration_s(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let (num, mul) = if let Some(n) = t.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = t.strip_suffix('s') {
        (n, 1.0)
    } else if let Some(n) = t.strip_suffix('m') {
        (n, 60.0)
    } else if let Some(n) = t.strip_suffix('h') {
        (n, 3600.0)
    } else {
        (t, 1.0)
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a duration (seconds, or 90s, 10m, 1h)"))?;
    let d = v * mul;
    if !crate::options::SOAK_DURATION_RANGE.contains(d) {
        return Err(format!("must be {}", crate::options::SOAK_DURATION_RANGE));
    }
    Ok(d)
}

/// Percentiles in the soak JSON (µs).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Pcts {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Values.
    pub count: u64,
}

impl From<&MetricSummary> for Pcts {
    fn from(m: &MetricSummary) -> Self {
        Self {
            p50: m.p50,
            p90: m.p90,
            p99: m.p99,
            p999: m.p999,
            max: m.max,
            count: m.count,
        }
    }
}

/// Ratios rig / cyclictest of the lateness percentiles.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Ratios {
    /// p50.
    pub p50: f64,
    /// p90.
    pub p90: f64,
    /// p99.
    pub p99: f64,
    /// p99.9.
    pub p999: f64,
    /// max.
    pub max: f64,
}

/// The soak's result (the `--json` object).
#[derive(Debug, Clone, Serialize)]
pub struct SoakResult {
    /// \[Hz\] plant tick rate.
    pub rate_hz: f64,
    /// Plant ticks run.
    pub ticks: u64,
    /// Plant ticks flown on held telemetry (ZOH).
    pub misses: u64,
    /// Plant wake-up lateness (µs).
    pub lateness_us: Pcts,
    /// State published → telemetry applied (µs).
    pub e2e_us: Pcts,
    /// cyclictest's lateness at the same settings (µs), `None` without a baseline.
    pub baseline_lateness_us: Option<Pcts>,
    /// Rig / cyclictest lateness ratios.
    pub ratios: Option<Ratios>,
    /// cyclictest's samples above its histogram range.
    pub baseline_overflows: Option<u64>,
    /// \[µs\] the plant's e2e budget (`e2e_budget_fraction` of the period).
    pub budget_us: f64,
    /// Plant ticks whose wake-up came after the budget had run out.
    pub wakeups_after_budget: u64,
    /// ZOH misses among those (the chain had no time at all).
    pub misses_after_late_wakeup: u64,
    /// cyclictest wake-ups at least the budget late: what the same machine would have made
    /// the plant miss with no chain at all.
    pub baseline_wakeups_after_budget: Option<u64>,
    /// The cyclictest command line, or why there is no baseline.
    pub baseline_command: String,
    /// \[s\] requested wall time.
    pub duration_s: f64,
    /// \[s\] wall time of the plant's loop.
    pub loop_wall_s: f64,
    /// Misses per role (each role's own deadlines).
    pub misses_by_role: BTreeMap<String, u64>,
    /// Grid slots the plant skipped (a tick late by a period or more).
    pub missed_slots: u64,
    /// VmRSS per role at start and end (kB).
    pub rss_kb: BTreeMap<String, crate::procs::RssKb>,
    /// cyclictest's lateness while the soak ran (`--baseline concurrent`), µs.
    pub baseline_concurrent_lateness_us: Option<Pcts>,
    /// Rig / concurrent cyclictest lateness ratios (the one issue 5's p99 target is judged
    /// on).
    pub ratios_concurrent: Option<Ratios>,
    /// The concurrent cyclictest command line, or why there is none.
    pub baseline_concurrent_command: String,
    /// The plant's CPU, whose steal the misses are attributed to (`None`: unpinned, the
    /// steal of every CPU is summed).
    pub plant_cpu: Option<usize>,
    /// \[ms\] steal of the plant's CPU during the soak (`/proc/stat`, 10 ms resolution).
    pub steal_ms: f64,
    /// \[ms\] steal of each CPU during the soak.
    pub steal_ms_by_cpu: Vec<f64>,
    /// The plant's misses by cause: with steal in their 1-s sample interval or without,
    /// late wake-up or chain late.
    #[serde(flatten)]
    pub attribution: timing::Attribution,
    /// Misses the plant counted beyond its miss log (not attributed).
    pub misses_not_logged: u64,
    /// Run folder.
    pub run_dir: String,
}

/// `rig soak`.
pub fn main(a: &SoakCli, cache: &Path) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let mut sc = Scenario::load(&a.file)?;
    let dt = sc.run.control_period_s;
    let rate = a.rate.unwrap_or(sc.run.time_scale / dt);
    if !(rate.is_finite() && rate > 0.0 && 1.0 / rate >= crate::scenario::REALTIME_PERIOD_MIN_S) {
        return Err(UsageError(format!(
            "--rate {rate}: must be > 0 and at most {} Hz",
            1.0 / crate::scenario::REALTIME_PERIOD_MIN_S
        ))
        .into());
    }
    let ticks = (a.duration * rate).round().max(1.0) as u64;
    sc.run.mode = RunModeConfig::Realtime;
    sc.run.time_scale = rate * dt;
    sc.run.stop_after_days = ticks as f64 * dt / frames::consts::DAY_S;
    sc.run.checkpoint_at_tau = 0.0;
    if sc.run.stop_after_days > sc.run.max_duration_days {
        sc.run.max_duration_days = sc.run.stop_after_days;
    }
    let dir = a.out.clone().unwrap_or_else(|| default_run_dir(&a.file));
    if !a.json {
        tracing::info!(
            "rig soak: {} at {rate} Hz for {} s ({ticks} ticks, time_scale {}), folder {}",
            a.file.display(),
            a.duration,
            sc.run.time_scale,
            dir.display()
        );
    }
    let settings = &sc.realtime.plant;
    let plant_cpu = settings
        .cpu_affinity
        .as_ref()
        .and_then(|v| v.first().copied())
        .or(a
            .procs
            .placement(node::WaitStrategy::Block, true)
            .cpu_of(ipc_types::Role::Plant)
            .0);
    let cyclictest = timing::cyclictest_available();
    let options = || {
        let mut o = CyclictestOptions::new(rate.round() as u32, a.duration);
        o.loops = ticks;
        o.sched_fifo_priority = settings.sched_fifo_priority;
        o.mlockall = settings.mlockall;
        o.cpu = plant_cpu;
        o
    };
    let mut concurrent_command = "no --baseline concurrent".to_string();
    let concurrent = match a.baseline {
        Some(BaselineMode::Concurrent) if cyclictest => {
            let mut o = options();
            o.sched_fifo_priority = settings
                .sched_fifo_priority
                .map(|p| p.saturating_add(1).min(99));
            concurrent_command = format!("cyclictest {}", o.args()?.join(" "));
            Some(std::thread::spawn(move || timing::run_cyclictest(&o)))
        }
        Some(BaselineMode::Concurrent) => {
            concurrent_command = "cyclictest not found: install rt-tests (apt-get install -y rt-tests) for the baseline".into();
            None
        }
        _ => None,
    };
    let steal = timing::StealSampler::start(STEAL_PERIOD);
    let procs = LockstepArgs {
        progress: !a.json && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        ..a.procs.clone()
    };
    let run = run_processes(&sc, cache, &dir, None, &procs, t0);
    let steal = steal.stop();
    let concurrent = concurrent
        .map(|h| {
            h.join()
                .map_err(|_| anyhow::anyhow!("the concurrent cyclictest thread panicked"))
        })
        .transpose()?
        .transpose()?;
    let r = run?;
    let timing = r
        .timing
        .clone()
        .context("the real-time run wrote no timing report")?;
    let plant = timing
        .roles
        .get("plant")
        .context("no plant timing report")?;
    let mut baseline = None;
    let mut baseline_command = "no --baseline".to_string();
    if a.baseline.is_some() {
        if cyclictest {
            let o = options();
            if !a.json {
                tracing::info!(
                    "rig soak: baseline: cyclictest {} ({} s)",
                    o.args()?.join(" "),
                    a.duration
                );
            }
            let c = timing::run_cyclictest(&o)?;
            crate::latency::write_baseline_hlog(&r.run_dir, &c.histogram, a.duration, &c.command)?;
            baseline_command = c.command.clone();
            baseline = Some(c);
        } else {
            baseline_command = "cyclictest not found: install rt-tests (apt-get install -y rt-tests) for the baseline".into();
            tracing::warn!("rig soak: {baseline_command}; the soak ran without it");
        }
    }
    let late = &plant.report.lateness_us;
    let base_sum = baseline.as_ref().map(|c| c.summary());
    let ratios_to = |b: &MetricSummary| {
        let q = BaselineRatios::new(late, b);
        Ratios {
            p50: q.p50,
            p90: q.p90,
            p99: q.p99,
            p999: q.p999,
            max: q.max,
        }
    };
    let ratios = base_sum.as_ref().map(ratios_to);
    let conc_sum = concurrent.as_ref().map(|c| c.summary());
    let steal_ms_by_cpu: Vec<f64> = (0..steal.cpus())
        .map(|c| steal.total_ns(Some(c)) as f64 * 1e-6)
        .collect();
    let period_ns = 1e9 / rate;
    // The plant's budget as its role file gave it (a remote role adds the link's allowance).
    let budget_ns = node::realtime::RealtimeSection {
        time_scale: sc.run.time_scale,
        config: sc.realtime.clone(),
        across_link: !a.procs.remote.remote.is_empty(),
    }
    .e2e_budget_ns(period_ns.round() as u64);
    let counter = |k: &str| plant.counters.get(k).copied().unwrap_or(0);
    let out = SoakResult {
        budget_us: budget_ns as f64 / 1e3,
        wakeups_after_budget: counter("wakeups_after_budget"),
        misses_after_late_wakeup: counter("zoh_after_late_wakeup"),
        baseline_wakeups_after_budget: baseline.as_ref().map(|c| {
            c.histogram
                .count_between(budget_ns, c.histogram.max().max(budget_ns))
        }),
        rate_hz: plant.report.rate_hz,
        ticks: plant.report.ticks,
        misses: plant.report.misses,
        lateness_us: late.into(),
        e2e_us: (&plant.report.e2e_us).into(),
        baseline_lateness_us: base_sum.as_ref().map(Pcts::from),
        ratios,
        baseline_overflows: baseline.as_ref().map(|c| c.overflows),
        baseline_command,
        duration_s: a.duration,
        loop_wall_s: r.result.wall_s,
        misses_by_role: timing
            .roles
            .iter()
            .map(|(k, t)| (k.clone(), t.report.misses))
            .collect(),
        missed_slots: plant.report.missed_slots,
        rss_kb: timing.rss_kb.clone(),
        baseline_concurrent_lateness_us: conc_sum.as_ref().map(Pcts::from),
        ratios_concurrent: conc_sum.as_ref().map(ratios_to),
        baseline_concurrent_command: concurrent_command,
        plant_cpu,
        steal_ms: steal.total_ns(plant_cpu) as f64 * 1e-6,
        steal_ms_by_cpu,
        attribution: timing::attribute(&plant.miss_events, &steal, plant_cpu),
        misses_not_logged: plant.miss_events_dropped,
        run_dir: r.run_dir.display().to_string(),
    };
    std::fs::write(
        r.run_dir.join("soak.json"),
        serde_json::to_string_pretty(&out)?,
    )?;
    let plot = crate::latency::latency_png(&r.run_dir)?;
    if a.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        print!("{}", soak_text(&out, &timing, base_sum.as_ref()));
        if let Some(p) = plot {
            println!("latency plot: {}", p.display());
        }
    }
    Ok(())
}

/// The text report: every role's table, RSS, and the ratio table.
pub fn soak_text(s: &SoakResult, t: &RunTiming, base: Option<&MetricSummary>) -> String {
    let mut o = t.text();
    o.push_str(&format!(
        "\nsoak: {} ticks at {:.3} Hz in {:.1} s, plant misses (ZOH) {}, missed slots {}\n",
        s.ticks, s.rate_hz, s.loop_wall_s, s.misses, s.missed_slots
    ));
    o.push_str(&format!(
        "budget {:.0} µs: plant woke after it {} times ({} of the misses); cyclictest woke that late {} times\n",
        s.budget_us,
        s.wakeups_after_budget,
        s.misses_after_late_wakeup,
        s.baseline_wakeups_after_budget
            .map_or("(no baseline)".to_string(), |n| n.to_string())
    ));
    o.push_str(&format!(
        "steal on the plant's CPU {:.0} ms; misses with steal {} (late wake-up {}), without steal {} (late wake-up {}); chain late {}\n",
        s.steal_ms,
        s.attribution.misses_with_steal,
        s.attribution.late_wakeup_with_steal,
        s.attribution.misses_without_steal,
        s.attribution.late_wakeup_without_steal,
        s.attribution.chain_late
    ));
    if let Some(r) = &s.ratios_concurrent {
        o.push_str(&format!(
            "concurrent baseline: {}; ratios p50 {:.2} p99 {:.2} p99.9 {:.2} max {:.2}\n",
            s.baseline_concurrent_command, r.p50, r.p99, r.p999, r.max
        ));
    }
    match base {
        Some(b) => {
            o.push_str(&format!("baseline: {}\n", s.baseline_command));
            if let Some(plant) = t.roles.get("plant") {
                o.push_str(&BaselineRatios::table(&plant.report.lateness_us, b));
            }
        }
        None => o.push_str(&format!("baseline: {}\n", s.baseline_command)),
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_parse_with_units_and_bad_ones_are_named() {
        assert_eq!(parse_duration_s("600"), Ok(600.0));
        assert_eq!(parse_duration_s("90s"), Ok(90.0));
        assert_eq!(parse_duration_s("10m"), Ok(600.0));
        assert_eq!(parse_duration_s("1h"), Ok(3600.0));
        assert_eq!(parse_duration_s("250ms"), Ok(0.25));
        let e = parse_duration_s("ten").unwrap_err();
        assert!(e.contains("`ten`"), "{e}");
        assert!(parse_duration_s("-1").is_err());
        assert!(parse_duration_s("0s").is_err());
        for bad in ["nan", "inf", "-inf", "1e308", "31d", "1e9"] {
            let e = parse_duration_s(bad).unwrap_err();
            assert!(
                e.contains("(0, 2592000] s") || e.contains("not a duration"),
                "{e}"
            );
        }
    }
}
