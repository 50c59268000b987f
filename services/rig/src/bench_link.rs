//! `rig bench-link`: in one run, what a role on a target computer costs a lockstep tick,
//! over the rig's own Zenoh transport and, beside it, over iceoryx2's own link tunnel, with
//! a plain Zenoh round trip as the yardstick (issue 14's target: a tick with the attitude
//! remote costs at most 1.3 × that round trip plus the all-local tick).
//!
//! ```text
//! rig bench-link [--scenario FILE] [--days D] [--runs R] [--remote attitude[,guidance]]
//!                [--tunnel PATH] [--tunnel-trips N] [--json]
//! ```
//! Per run, in this order, so every figure of a run sees the same machine:
//! - **all local**: the scenario through the four lockstep processes, µs per tick;
//! - **remote ROLE**: the same with `--remote ROLE --remote-loopback` (the target side in
//!   its own iceoryx2 domain, joined over 127.0.0.1), µs per tick, bit-identity of
//!   `final_polar` with the all-local run, and the link's round trip on the rig's clock
//!   (`link-<role>.json`);
//! - **plain Zenoh**: the rig's ping of a state's size over 127.0.0.1 (`hil-link ping`,
//!   2000 trips);
//! - **tunnel**: `hil-link tunnel-ping`, a state's round trip between two iceoryx2
//!   domains through two `iox2-link-tunnel-zenoh` processes (skipped, and said so, when the
//!   tunnel's CLI is not installed).
//!
//! The medians over the runs are reported. The tunnel does not carry the rig's services
//! (they allow one publisher, the tunnel opens a second on each), so its per-tick figure is
//! derived: the all-local tick plus its measured round trip, which is what a lockstep tick
//! crossing it once each way would cost at least.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use ipc_types::Role;
use node::link::{LatencyUs, LinkReport};
use serde::Serialize;

use crate::procs::{
    binary_dir, parse_role, ping_loopback, run_lockstep, LockstepArgs, RemoteArgs, LINK_BINARY,
};
use crate::scenario::Scenario;

/// The target's factor on the plain Zenoh round trip (issue 14).
pub const TARGET_RTT_FACTOR: f64 = 1.3;

/// Options of `rig bench-link`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchLinkArgs {
    /// Scenario flown (lockstep).
    #[arg(long, default_value = "scenarios/remote-attitude.toml")]
    pub scenario: PathBuf,
    /// Simulated days of each run, in (0, 10].
    #[arg(long, default_value_t = 0.05, allow_negative_numbers = true)]
    pub days: f64,
    /// Measured runs of each kind (the median is reported), in [1, 50].
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Roles put on the target, one configuration each (comma-separated).
    #[arg(long, value_delimiter = ',', value_parser = parse_role, default_value = "attitude")]
    pub remote: Vec<Role>,
    /// iceoryx2's tunnel CLI (default: `iox2-link-tunnel-zenoh` on PATH or in ~/.cargo/bin).
    #[arg(long)]
    pub tunnel: Option<PathBuf>,
    /// Round trips of each tunnel measurement, in [10, 100000].
    #[arg(long, default_value_t = 1000)]
    pub tunnel_trips: usize,
    /// Lockstep wait strategy of every run (default: the rig's, `rig run --wait`).
    #[arg(long, value_enum)]
    pub wait: Option<node::WaitStrategy>,
    /// Placement of every run's processes, as `rig run --cpu`.
    #[arg(long)]
    pub cpu: Option<node::Placement>,
    /// Also print one JSON object with the figures.
    #[arg(long)]
    pub json: bool,
}

/// One remote configuration's figures (medians).
#[derive(Debug, Clone, Serialize)]
pub struct RemoteFigures {
    /// The role on the target.
    pub role: String,
    /// \[µs\] lockstep tick.
    pub us_per_tick: f64,
    /// `final_polar` bit for bit equal to the all-local run's, in every run.
    pub bit_identical: bool,
    /// \[µs\] the link's round trip on the rig's clock (input put → output back).
    pub round_trip_us: LatencyUs,
    /// \[µs\] the target: 1.3 × the plain Zenoh round trip's p50 + the all-local tick.
    pub target_us_per_tick: f64,
    /// `us_per_tick / target_us_per_tick` (≤ 1 meets it).
    pub ratio_to_target: f64,
}

/// The tunnel's figures, or why there are none.
#[derive(Debug, Clone, Serialize)]
pub struct TunnelFigures {
    /// \[µs\] a state's round trip through the tunnel (median of the runs' p50 and p99).
    pub rtt_us: Option<LatencyUs>,
    /// \[µs\] derived: the all-local tick + the tunnel's round-trip p50.
    pub derived_us_per_tick: Option<f64>,
    /// `derived_us_per_tick / target` of the first remote role.
    pub ratio_to_target: Option<f64>,
    /// Why it was not measured.
    pub skipped: Option<String>,
}

/// `rig bench-link --json`.
#[derive(Debug, Clone, Serialize)]
pub struct BenchLink {
    /// The scenario.
    pub scenario: String,
    /// Ticks of each run.
    pub ticks: u64,
    /// Runs of each kind.
    pub runs: usize,
    /// \[µs\] the all-local lockstep tick.
    pub local_us_per_tick: f64,
    /// \[µs\] plain Zenoh round trip of 272 B over 127.0.0.1 (`hil-link ping`).
    pub zenoh_rtt_us: LatencyUs,
    /// Each remote configuration.
    pub remote: Vec<RemoteFigures>,
    /// iceoryx2's link tunnel.
    pub tunnel: TunnelFigures,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn median_latency(v: &[LatencyUs]) -> LatencyUs {
    LatencyUs {
        count: v.iter().map(|l| l.count).sum(),
        p50: median(v.iter().map(|l| l.p50).collect()),
        p99: median(v.iter().map(|l| l.p99).collect()),
        max: v.iter().map(|l| l.max).fold(0.0, f64::max),
    }
}

fn latency_of(v: &serde_json::Value) -> Option<LatencyUs> {
    serde_json::from_value(v.clone()).ok()
}

/// One `hil-link tunnel-ping`; `Err` with the reason when it cannot run.
fn tunnel_ping(a: &BenchLinkArgs) -> Result<LatencyUs, String> {
    let exe = binary_dir().map_err(|e| e.to_string())?.join(LINK_BINARY);
    let mut cmd = std::process::Command::new(exe);
    cmd.args(["tunnel-ping", "--json", "--count"])
        .arg(a.tunnel_trips.to_string());
    if let Some(t) = &a.tunnel {
        cmd.arg("--tunnel").arg(t);
    }
    let out = cmd
        .stderr(std::process::Stdio::piped())
        .output()
        .map_err(|e| format!("hil-link tunnel-ping: {e}"))?;
    if !out.status.success() {
        // Its last line, without the log level and the program's name.
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("failed");
        return Err(last
            .split_once("tunnel-ping: ")
            .map_or(last, |(_, why)| why)
            .to_string());
    }
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| format!("tunnel-ping's JSON: {e}"))?;
    latency_of(&v["rtt_us"]).ok_or_else(|| "tunnel-ping's JSON has no rtt_us".into())
}

/// Runs the benchmark and prints its figures.
pub fn main(a: &BenchLinkArgs, cache: &std::path::Path) -> anyhow::Result<()> {
    let usage = |m: &str| -> anyhow::Error { crate::UsageError(m.to_string()).into() };
    if !(a.days > 0.0 && a.days <= 10.0) {
        return Err(usage(&format!("--days {}: must be in (0, 10]", a.days)));
    }
    if !(1..=50).contains(&a.runs) {
        return Err(usage(&format!("--runs {}: must be in [1, 50]", a.runs)));
    }
    if !(10..=100_000).contains(&a.tunnel_trips) {
        return Err(usage(&format!(
            "--tunnel-trips {}: must be in [10, 100000]",
            a.tunnel_trips
        )));
    }
    if a.remote.is_empty() {
        return Err(usage("--remote: give at least one role"));
    }
    let mut sc = Scenario::load(&a.scenario)?;
    if sc.run.mode != crate::scenario::RunModeConfig::Lockstep {
        return Err(usage(&format!(
            "{}: [run] mode must be \"lockstep\" for bench-link",
            a.scenario.display()
        )));
    }
    sc.run.stop_after_days = a.days;
    sc.run.checkpoint_at_tau = 0.0;

    let mut local = Vec::new();
    let mut ticks = 0;
    let mut zenoh = Vec::new();
    let mut remote: Vec<(Vec<f64>, Vec<LatencyUs>, bool)> = a
        .remote
        .iter()
        .map(|_| (Vec::new(), Vec::new(), true))
        .collect();
    let mut tunnel = Vec::new();
    let mut tunnel_skipped = None;
    let pid = std::process::id();
    for i in 0..a.runs {
        let dir = PathBuf::from("runs").join(format!("bench-link-{pid}-{i}-local"));
        let base = LockstepArgs {
            wait: a.wait,
            cpu: a.cpu,
            ..LockstepArgs::default()
        };
        let r = run_lockstep(&sc, cache, &dir, &base, Instant::now())?;
        ticks = r.result.ticks;
        local.push(r.result.wall_s / r.result.ticks as f64 * 1e6);
        let polar = r.result.final_polar;
        let _ = std::fs::remove_dir_all(&dir);
        for (role, fig) in a.remote.iter().zip(remote.iter_mut()) {
            let dir = PathBuf::from("runs").join(format!("bench-link-{pid}-{i}-{}", role.slug()));
            let args = LockstepArgs {
                remote: RemoteArgs {
                    remote: vec![*role],
                    remote_loopback: true,
                    ..RemoteArgs::default()
                },
                ..base.clone()
            };
            let r = run_lockstep(&sc, cache, &dir, &args, Instant::now())
                .with_context(|| format!("the run with {} remote", role.slug()))?;
            if r.result.ticks != ticks {
                bail!(
                    "with {} remote the run flew {} ticks, all local {ticks}",
                    role.slug(),
                    r.result.ticks
                );
            }
            fig.0.push(r.result.wall_s / r.result.ticks as f64 * 1e6);
            let link = LinkReport::read(&r.run_dir, *role)
                .with_context(|| format!("no link-{}.json in {}", role.slug(), dir.display()))?;
            fig.1.push(link.round_trip);
            fig.2 &= r
                .result
                .final_polar
                .iter()
                .zip(&polar)
                .all(|(x, y)| x.to_bits() == y.to_bits());
            let _ = std::fs::remove_dir_all(&dir);
        }
        if let Some(z) = ping_loopback()
            .as_ref()
            .and_then(|v| latency_of(&v["rtt_us"]))
        {
            zenoh.push(z);
        }
        if tunnel_skipped.is_none() {
            match tunnel_ping(a) {
                Ok(l) => tunnel.push(l),
                Err(e) => {
                    tracing::warn!("rig: bench-link: the tunnel is not measured: {e}");
                    tunnel_skipped = Some(e);
                }
            }
        }
        tracing::info!("bench-link: run {} of {} done", i + 1, a.runs);
    }
    if zenoh.is_empty() {
        bail!("the plain Zenoh ping failed in every run (see the warnings above)");
    }
    let local_us = median(local);
    let zenoh_rtt = median_latency(&zenoh);
    let target = TARGET_RTT_FACTOR * zenoh_rtt.p50 + local_us;
    let remote: Vec<RemoteFigures> = a
        .remote
        .iter()
        .zip(remote)
        .map(|(role, (us, rt, same))| {
            let us = median(us);
            RemoteFigures {
                role: role.slug().to_string(),
                us_per_tick: us,
                bit_identical: same,
                round_trip_us: median_latency(&rt),
                target_us_per_tick: target,
                ratio_to_target: us / target,
            }
        })
        .collect();
    let tunnel = if tunnel.is_empty() {
        TunnelFigures {
            rtt_us: None,
            derived_us_per_tick: None,
            ratio_to_target: None,
            skipped: tunnel_skipped,
        }
    } else {
        let rtt = median_latency(&tunnel);
        let derived = local_us + rtt.p50;
        TunnelFigures {
            rtt_us: Some(rtt),
            derived_us_per_tick: Some(derived),
            ratio_to_target: Some(derived / target),
            skipped: None,
        }
    };
    let out = BenchLink {
        scenario: a.scenario.display().to_string(),
        ticks,
        runs: a.runs,
        local_us_per_tick: local_us,
        zenoh_rtt_us: zenoh_rtt,
        remote,
        tunnel,
    };
    print_text(&out);
    if a.json {
        println!("{}", serde_json::to_string(&out)?);
    }
    Ok(())
}

fn print_text(b: &BenchLink) {
    println!(
        "bench-link: {} ticks, median of {} runs; plain zenoh round trip (272 B, 127.0.0.1) p50 {:.1} us, p99 {:.1} us",
        b.ticks, b.runs, b.zenoh_rtt_us.p50, b.zenoh_rtt_us.p99
    );
    println!(
        "  all local                 {:>9.1} us/tick",
        b.local_us_per_tick
    );
    for r in &b.remote {
        println!(
            "  {:<9} over hil-link    {:>9.1} us/tick  (target {:.1}: ratio {:.2}; link round trip p50 {:.1} us, p99 {:.1} us; bit-identical {})",
            r.role,
            r.us_per_tick,
            r.target_us_per_tick,
            r.ratio_to_target,
            r.round_trip_us.p50,
            r.round_trip_us.p99,
            r.bit_identical
        );
    }
    match (&b.tunnel.rtt_us, b.tunnel.derived_us_per_tick) {
        (Some(rtt), Some(d)) => println!(
            "  iceoryx2 tunnel (derived) {:>9.1} us/tick  (ratio {:.2}; its round trip p50 {:.1} us, p99 {:.1} us)",
            d,
            b.tunnel.ratio_to_target.unwrap_or(f64::NAN),
            rtt.p50,
            rtt.p99
        ),
        _ => println!(
            "  iceoryx2 tunnel: not measured ({})",
            b.tunnel.skipped.as_deref().unwrap_or("no figures")
        ),
    }
}
