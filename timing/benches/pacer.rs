//! Pacing jitter bench: a `MonotonicClock` pacer (absolute `clock_nanosleep`, timer slack 1 ns)
//! at a fixed rate for a few seconds, printing the wake-up lateness table; then, when
//! `cyclictest` (package rt-tests) is installed, the same rate and priority under cyclictest on
//! the same machine, and the ratios rig / cyclictest.
//!
//! ```text
//! cargo bench -p timing --bench pacer -- [--seconds S] [--rate HZ] [--priority P] [--cpu N]
//!                                        [--mlockall] [--default-slack] [--no-baseline]
//!                                        [--hlog FILE]
//! ```
//! Defaults: 5 s at 1000 Hz, SCHED_OTHER, unpinned, no mlockall, slack 1 ns, baseline on.

use std::time::SystemTime;

use timing::baseline::{cyclictest_available, run_cyclictest};
use timing::{
    rt, set_timer_slack_ns, BaselineRatios, Clock, CyclictestOptions, IntervalLog, LoopStats,
    LoopStatsConfig, MonotonicClock, OverrunPolicy, Pacer, RtSettings, TimingReport, NS_PER_S,
};

struct Args {
    seconds: f64,
    rate_hz: u32,
    priority: Option<u8>,
    cpu: Option<usize>,
    mlockall: bool,
    default_slack: bool,
    baseline: bool,
    hlog: Option<String>,
}

fn main() {
    init_tracing();
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            tracing::error!("pacer bench: {e}");
            std::process::exit(2);
        }
    };
    if let Err(e) = run(&args) {
        tracing::error!("pacer bench: {e}");
        std::process::exit(1);
    }
}

/// Diagnostics go to stderr through `tracing`, filtered by `RUST_LOG` (default `info`).
fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .without_time()
        .init();
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let period_ns = NS_PER_S / u64::from(args.rate_hz);
    let ticks = (args.seconds * f64::from(args.rate_hz)).round() as u64;
    let settings = RtSettings {
        sched_fifo_priority: args.priority,
        cpu_affinity: args.cpu.map(|c| vec![c]),
        mlockall: args.mlockall,
    };
    // The paced loop runs in its own thread so the settings apply to it alone.
    let rt_settings = settings.clone();
    let default_slack = args.default_slack;
    let hlog = args.hlog.clone();
    let report = std::thread::spawn(move || -> Result<TimingReport, String> {
        for w in rt::apply(&rt_settings) {
            tracing::warn!("{w}");
        }
        if !default_slack {
            set_timer_slack_ns(1).map_err(|e| e.to_string())?;
        }
        let clock = MonotonicClock::new().map_err(|e| e.to_string())?;
        let start = clock.now_ns();
        let mut log = IntervalLog::new(SystemTime::now(), start, "timing pacer bench")
            .map_err(|e| e.to_string())?;
        let mut stats = LoopStats::new(&LoopStatsConfig::default(), period_ns, start)
            .map_err(|e| e.to_string())?;
        let mut pacer = Pacer::new(period_ns, start + period_ns, OverrunPolicy::KeepGrid)
            .map_err(|e| e.to_string())?;
        let mut next_interval_ns = start + NS_PER_S;
        for _ in 0..ticks {
            let tick = pacer.wait(&clock).map_err(|e| e.to_string())?;
            stats.record_tick(&tick);
            let end = clock.now_ns();
            stats.record_compute_ns(end - tick.woke_ns);
            if end >= next_interval_ns {
                // Once a second, between ticks (serialising allocates).
                stats
                    .end_interval(end, &mut log)
                    .map_err(|e| e.to_string())?;
                next_interval_ns += NS_PER_S;
            }
        }
        stats
            .end_interval(clock.now_ns(), &mut log)
            .map_err(|e| e.to_string())?;
        if let Some(path) = hlog {
            std::fs::write(&path, log.as_bytes()).map_err(|e| format!("{path}: {e}"))?;
            tracing::info!("interval log written to {path}");
        }
        Ok(TimingReport::from_stats(&stats, &[]))
    })
    .join()
    .map_err(|_| "paced thread panicked")??;

    println!(
        "== timing pacer: {} Hz for {} s, priority {:?}, cpu {:?}, mlockall {}, slack {}",
        args.rate_hz,
        args.seconds,
        args.priority,
        args.cpu,
        args.mlockall,
        if args.default_slack {
            "default"
        } else {
            "1 ns"
        }
    );
    print!("{report}");

    if !args.baseline {
        return Ok(());
    }
    if !cyclictest_available() {
        println!("cyclictest not installed (package rt-tests): no baseline");
        return Ok(());
    }
    let mut opts = CyclictestOptions::new(args.rate_hz, args.seconds);
    opts.sched_fifo_priority = args.priority;
    opts.mlockall = args.mlockall;
    opts.cpu = args.cpu;
    let base = run_cyclictest(&opts)?;
    println!(
        "== baseline: {} (overflows {}, max {} µs)",
        base.command, base.overflows, base.max_us
    );
    print!(
        "{}",
        BaselineRatios::table(&report.lateness_us, &base.summary())
    );
    Ok(())
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        seconds: 5.0,
        rate_hz: 1000,
        priority: None,
        cpu: None,
        mlockall: false,
        default_slack: false,
        baseline: true,
        hlog: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match flag.as_str() {
            "--bench" => {} // passed by `cargo bench`
            "--seconds" => {
                a.seconds = value("--seconds")?
                    .parse()
                    .map_err(|e| format!("--seconds: {e}"))?
            }
            "--rate" => {
                a.rate_hz = value("--rate")?
                    .parse()
                    .map_err(|e| format!("--rate: {e}"))?
            }
            "--priority" => {
                a.priority = Some(
                    value("--priority")?
                        .parse()
                        .map_err(|e| format!("--priority: {e}"))?,
                )
            }
            "--cpu" => a.cpu = Some(value("--cpu")?.parse().map_err(|e| format!("--cpu: {e}"))?),
            "--hlog" => a.hlog = Some(value("--hlog")?),
            "--mlockall" => a.mlockall = true,
            "--default-slack" => a.default_slack = true,
            "--no-baseline" => a.baseline = false,
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    if a.rate_hz == 0 || a.seconds.is_nan() || a.seconds <= 0.0 {
        return Err("--rate and --seconds must be > 0".into());
    }
    Ok(a)
}
