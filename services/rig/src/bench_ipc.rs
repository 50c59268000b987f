//! `rig bench-ipc`: in one run, the closed loop's speed in process, through the four
//! lockstep processes, and a raw iceoryx2 3-hop ring with the rig's payloads, and the
//! per-tick overhead of the rig relative to the ring.
//!
//! ```text
//! rig bench-ipc [--scenario FILE] [--days D] [--runs R] [--ring-cycles N] [--cpu C|none|A,B]
//!               [--strategies block,yield,backoff] [--ring-validate] [--json]
//! ```
//! Every figure below is measured once per wait strategy (`node::WaitStrategy`, all three
//! by default), each with its default placement unless `--cpu` is given; per run, the
//! strategies follow each other, so they all see the same machine. The top-level JSON keys
//! are the default strategy's; `strategies` lists them all, and `lockstep_ratio_to_block_ring`
//! compares the default's tick with the blocking ring's cycle of the same run.
//! - **in process**: `ClosedLoop` over `D` simulated days (`[run] stop_after_days = D`),
//!   records dropped, median of `R` runs.
//! - **lockstep**: the same scenario through `rig run`'s four processes (a run folder under
//!   `runs/`), the plant's loop time; median of `R` runs.
//! - **raw ring**: plant → ctrl → wheel → plant, three processes placed as plant, attitude
//!   and wheels, with the rig's topics, QoS and payloads (`PlantState` 272 B, `TorqueCommand`
//!   72 B, `WheelTelemetry` 144 B), waiting under the same strategy through the same
//!   `Waiter::pause` as the rig; each hop copies the header forward and does
//!   nothing else (no validation unless `--ring-validate`); `N` cycles after a warm-up (the
//!   same design as `ipc-types/benches/ring.rs`), measured after each lockstep run (the two
//!   interleaved, so both see the same machine); median of `R`.
//!
//! - **CPU time**: the lockstep roles' from their heartbeats (`CLOCK_PROCESS_CPUTIME_ID`
//!   since the Start), the ring's from `getrusage` (its hops as reaped children, its plant
//!   side as a thread), per tick or cycle.
//!
//! Overhead per tick = lockstep µs/tick − in-process µs/tick (what the rig adds to the
//! models' own cost); ratio = overhead / ring µs/cycle (issue 4 target ≤ 1.3).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use ipc_types::Role;
use ipc_types::{
    create_node, open_plant_state, open_torque_command, open_wheel_telemetry, rig_config,
    PlantState, RejectCounter, TopicPublisher, TopicSubscriber, TorqueCommand, WheelTelemetry,
    WirePayload,
};
use node::cli::Cpu;
use node::wait::{waitset, Waiter};
use node::{Placement, WaitStrategy};
use serde::Serialize;

use crate::closed_loop::{self, NullSink};
use crate::procs::{run_lockstep, LockstepArgs};
use crate::run::tables_for;
use crate::scenario::Scenario;

/// Tick that tells the ring's hops to forward it once more and exit.
const STOP_TICK: u64 = u64::MAX;
/// A ring hop silent this long aborts the benchmark (deadlock guard, not a timing assertion).
const WATCHDOG: Duration = Duration::from_secs(10);
/// Resend period of the ring's start-up handshake (history 0: samples before a subscriber
/// connects are lost).
const HANDSHAKE_RESEND: Duration = Duration::from_millis(10);
/// Ring warm-up cycles before each measurement.
const RING_WARMUP: usize = 5_000;

/// Options of `rig bench-ipc`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Scenario flown by the in-process and lockstep runs.
    #[arg(long, default_value = "scenarios/gp.toml")]
    pub scenario: PathBuf,
    /// Simulated days of the in-process and lockstep runs.
    #[arg(long, default_value_t = 2.0)]
    pub days: f64,
    /// Measured runs of each kind (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Cycles per measured ring run.
    #[arg(long, default_value_t = 50_000)]
    pub ring_cycles: usize,
    /// Placement of every process, as `rig run --cpu` (default: each strategy's default,
    /// `0,1` for yield on two CPUs or more, else `0`); the ring's hops follow the same
    /// placement (its plant side as the plant, ctrl as attitude, wheel as the wheels).
    #[arg(long)]
    pub cpu: Option<Placement>,
    /// Validate every ring message as the rig does (the raw baseline does not).
    #[arg(long)]
    pub ring_validate: bool,
    /// Wait strategies to measure (comma-separated; default: all, `block,yield,backoff`).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub strategies: Vec<WaitStrategy>,
    /// Also print one JSON object with the figures.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of a ring hop process (`rig ring-hop`, started by `rig bench-ipc`).
#[derive(clap::Args, Debug, Clone)]
pub struct HopArgs {
    /// `ctrl` (state → torque) or `wheel` (torque → telemetry).
    #[arg(long)]
    pub role: String,
    /// iceoryx2 prefix of the ring.
    #[arg(long)]
    pub prefix: String,
    /// CPU to pin to, or `none`.
    #[arg(long, default_value = "none")]
    pub cpu: Cpu,
    /// Validate every message.
    #[arg(long)]
    pub validate: bool,
    /// Wait strategy of the hop.
    #[arg(long, value_enum, default_value = "block")]
    pub wait: WaitStrategy,
    /// SCHED_FIFO priority of the hop (0: the default scheduler).
    #[arg(long, default_value_t = 0)]
    pub fifo: u8,
}

/// One measured configuration: a wait strategy, and the SCHED_FIFO priority of every
/// process (0: none). `yield` is measured both ways when the rig may set SCHED_FIFO
/// (`rig run --lockstep-priority`, `node::sched`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Variant {
    wait: WaitStrategy,
    fifo: u8,
}

impl Variant {
    fn name(self) -> String {
        self.to_string()
    }
}

impl core::fmt::Display for Variant {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.fifo {
            0 => write!(f, "{}", self.wait),
            p => write!(f, "{}+fifo{p}", self.wait),
        }
    }
}

/// The figures of one wait strategy in one `rig bench-ipc`.
#[derive(Debug, Clone, Serialize)]
pub struct StrategyFigures {
    /// `block`, `yield` or `backoff`, with `+fifoN` when every process (the ring's too) ran
    /// under SCHED_FIFO N.
    pub strategy: String,
    /// The placement of the processes (`rig run --cpu`).
    pub placement: String,
    /// \[µs\] per tick, four processes in lockstep (median).
    pub lockstep_us_per_tick: f64,
    /// \[µs\] CPU time (user + system) of the four processes per tick (median), from their
    /// heartbeats (`CLOCK_PROCESS_CPUTIME_ID` since the Start).
    pub cpu_us_per_tick: f64,
    /// \[µs\] per raw ring cycle with the same strategy (median).
    pub ring_us_per_cycle: f64,
    /// \[µs\] CPU time of the ring's three processes per cycle (median; warm-up and the hops'
    /// start-up included).
    pub ring_cpu_us_per_cycle: f64,
    /// \[-\] lockstep tick / same-strategy ring cycle (issue 13 target ≤ 1.3).
    pub lockstep_ratio_to_ring: f64,
    /// \[µs\] per tick of each lockstep run, in the order run.
    pub lockstep_us_per_tick_runs: Vec<f64>,
    /// \[µs\] per cycle of each ring run; ring run i came right after lockstep run i.
    pub ring_us_per_cycle_runs: Vec<f64>,
    /// \[-\] median over the runs of lockstep run i / ring run i: the ratio of runs that
    /// saw the same seconds of the host, beside the ratio of the medians.
    pub lockstep_ratio_to_ring_paired: f64,
    /// Every lockstep run of this strategy bit-identical to in process.
    pub bit_identical: bool,
}

/// The figures of one `rig bench-ipc`. The top-level lockstep and ring keys are those of
/// the default strategy (`default_strategy`); `strategies` has one entry per strategy run.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Ticks per run of the closed loop.
    pub ticks: u64,
    /// \[ticks/s\] in process (median).
    pub inprocess_ticks_per_s: f64,
    /// \[ticks/s\] four processes in lockstep (median, plant loop).
    pub lockstep_ticks_per_s: f64,
    /// \[cycles/s\] raw 3-hop ring (median).
    pub ring_cycles_per_s: f64,
    /// \[µs\] per tick in process.
    pub inprocess_us_per_tick: f64,
    /// \[µs\] per tick in lockstep.
    pub lockstep_us_per_tick: f64,
    /// \[µs\] CPU time of the four processes per tick in lockstep.
    pub cpu_us_per_tick: f64,
    /// \[µs\] per ring cycle.
    pub ring_us_per_cycle: f64,
    /// \[µs\] lockstep − in process per tick.
    pub overhead_us_per_tick: f64,
    /// \[-\] overhead / ring cycle (issue 4 target ≤ 1.3).
    pub overhead_ratio_to_ring: f64,
    /// \[-\] lockstep tick / ring cycle.
    pub lockstep_ratio_to_ring: f64,
    /// The strategy of the keys above (the rig's default).
    pub default_strategy: String,
    /// \[µs\] the blocking ring's cycle in this run (when `block` was measured).
    pub ring_block_us_per_cycle: Option<f64>,
    /// \[-\] lockstep tick (default strategy) / blocking ring cycle (issue 13 target ≤ 0.4).
    pub lockstep_ratio_to_block_ring: Option<f64>,
    /// Ring hops validated.
    pub ring_validate: bool,
    /// The placement of the default strategy's processes.
    pub cpu: String,
    /// Every lockstep run bit-identical to in process (final polar state compared by bits).
    pub bit_identical: bool,
    /// One entry per strategy measured.
    pub strategies: Vec<StrategyFigures>,
}

/// The placement of strategy `w`'s runs: `--cpu`, else the strategy's default.
fn placement_of(a: &BenchArgs, v: Variant) -> Placement {
    match (a.cpu, v.fifo) {
        (Some(p), _) => p,
        (None, 0) => Placement::default_for(v.wait),
        (None, _) => Placement::All(Cpu(Some(0))),
    }
}

/// \[-\] median over the runs (at least one) of `lockstep_us[i] / ring_us[i]`.
fn paired_ratio(lockstep_us: &[f64], ring_us: &[f64]) -> f64 {
    median(
        lockstep_us
            .iter()
            .zip(ring_us)
            .map(|(l, r)| l / r)
            .collect(),
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The samples of one strategy, collected over the interleaved runs.
#[derive(Default)]
struct Samples {
    lockstep_ticks_per_s: Vec<f64>,
    cpu_us_per_tick: Vec<f64>,
    ring_cycles_per_s: Vec<f64>,
    ring_cpu_us_per_cycle: Vec<f64>,
    bit_identical: bool,
}

/// Runs the benchmark and prints its figures.
pub fn main(a: &BenchArgs, cache: &std::path::Path) -> anyhow::Result<()> {
    if a.days.is_nan() || a.days <= 0.0 || a.runs == 0 || a.ring_cycles == 0 {
        return Err(
            crate::UsageError("--days, --runs and --ring-cycles must be > 0".into()).into(),
        );
    }
    let waits: Vec<WaitStrategy> = if a.strategies.is_empty() {
        WaitStrategy::ALL.to_vec()
    } else {
        a.strategies.clone()
    };
    // Yield is also measured under SCHED_FIFO when the rig may set it (one CPU, the
    // choice for a busy machine); the default is the plain strategy.
    let fifo = node::sched::SUGGESTED_LOCKSTEP_PRIORITY;
    let mut strategies: Vec<Variant> = waits
        .iter()
        .map(|&wait| Variant { wait, fifo: 0 })
        .collect();
    if waits.contains(&WaitStrategy::Yield)
        && !matches!(
            a.cpu,
            Some(Placement::Split(..)) | Some(Placement::All(Cpu(None)))
        )
        && node::sched::fifo_allowed(fifo)
    {
        strategies.push(Variant {
            wait: WaitStrategy::Yield,
            fifo,
        });
    }
    let default = Variant {
        wait: WaitStrategy::default(),
        fifo: 0,
    };
    let mut sc = Scenario::load(&a.scenario)?;
    sc.run.stop_after_days = a.days;
    sc.run.checkpoint_at_tau = 0.0;
    let tables = tables_for(&sc, cache)?;

    // In process.
    let mut ip = Vec::new();
    let mut ticks = 0;
    let mut polar_ip = [0.0; 6];
    for _ in 0..a.runs {
        let mut lp = closed_loop::closed_loop(&sc, tables.clone())?;
        let t0 = Instant::now();
        let r = lp.run(&mut NullSink)?;
        ip.push(r.ticks as f64 / t0.elapsed().as_secs_f64());
        ticks = r.ticks;
        polar_ip = r.final_polar;
    }
    let inprocess = median(ip);
    tracing::info!("bench-ipc: in process {inprocess:.0} ticks/s ({ticks} ticks)");

    // Per run, every strategy: the four processes, then the raw ring with the same
    // strategy (interleaved, so every figure sees the same machine).
    let mut samples: Vec<Samples> = strategies
        .iter()
        .map(|_| Samples {
            bit_identical: true,
            ..Samples::default()
        })
        .collect();
    for i in 0..a.runs {
        for (s, w) in samples.iter_mut().zip(&strategies) {
            let dir =
                PathBuf::from("runs").join(format!("bench-ipc-{}-{i}-{w}", std::process::id()));
            let args = LockstepArgs {
                cpu: Some(placement_of(a, *w)),
                wait: Some(w.wait),
                lockstep_priority: Some(w.fifo),
                ..LockstepArgs::default()
            };
            let r = run_lockstep(&sc, cache, &dir, &args, Instant::now())?;
            if r.result.ticks != ticks {
                bail!(
                    "lockstep ({w}) ran {} ticks, in process {ticks}",
                    r.result.ticks
                );
            }
            s.bit_identical &= r
                .result
                .final_polar
                .iter()
                .zip(&polar_ip)
                .all(|(x, y)| x.to_bits() == y.to_bits());
            s.lockstep_ticks_per_s
                .push(r.result.ticks as f64 / r.result.wall_s);
            s.cpu_us_per_tick.push(r.cpu_us_per_tick());
            let _ = std::fs::remove_dir_all(&dir);
            let (rate, cpu) = ring(a, *w)?;
            s.ring_cycles_per_s.push(rate);
            s.ring_cpu_us_per_cycle.push(cpu);
            tracing::info!(
                "bench-ipc: run {i} ({}): lockstep {:.0} ticks/s (cpu {:.2} us/tick), raw ring {rate:.0} cycles/s",
                w.name(),
                s.lockstep_ticks_per_s[i],
                s.cpu_us_per_tick[i],
            );
        }
    }
    let figures: Vec<StrategyFigures> = samples
        .into_iter()
        .zip(&strategies)
        .map(|(s, w)| {
            let ls_runs: Vec<f64> = s.lockstep_ticks_per_s.iter().map(|r| 1e6 / r).collect();
            let ring_runs: Vec<f64> = s.ring_cycles_per_s.iter().map(|r| 1e6 / r).collect();
            let paired = paired_ratio(&ls_runs, &ring_runs);
            let ls_us = 1e6 / median(s.lockstep_ticks_per_s);
            let ring_us = 1e6 / median(s.ring_cycles_per_s);
            StrategyFigures {
                strategy: w.name(),
                placement: placement_of(a, *w).to_string(),
                lockstep_us_per_tick: ls_us,
                cpu_us_per_tick: median(s.cpu_us_per_tick),
                ring_us_per_cycle: ring_us,
                ring_cpu_us_per_cycle: median(s.ring_cpu_us_per_cycle),
                lockstep_ratio_to_ring: ls_us / ring_us,
                lockstep_us_per_tick_runs: ls_runs,
                ring_us_per_cycle_runs: ring_runs,
                lockstep_ratio_to_ring_paired: paired,
                bit_identical: s.bit_identical,
            }
        })
        .collect();
    let main = figures
        .iter()
        .find(|f| f.strategy == default.name())
        .unwrap_or(&figures[0]);
    let block_ring = figures
        .iter()
        .find(|f| f.strategy == WaitStrategy::Block.name())
        .map(|f| f.ring_us_per_cycle);
    let (ip_us, ls_us, ring_us) = (
        1e6 / inprocess,
        main.lockstep_us_per_tick,
        main.ring_us_per_cycle,
    );
    let report = BenchReport {
        ticks,
        inprocess_ticks_per_s: inprocess,
        lockstep_ticks_per_s: 1e6 / ls_us,
        ring_cycles_per_s: 1e6 / ring_us,
        inprocess_us_per_tick: ip_us,
        lockstep_us_per_tick: ls_us,
        cpu_us_per_tick: main.cpu_us_per_tick,
        ring_us_per_cycle: ring_us,
        overhead_us_per_tick: ls_us - ip_us,
        overhead_ratio_to_ring: (ls_us - ip_us) / ring_us,
        lockstep_ratio_to_ring: ls_us / ring_us,
        default_strategy: main.strategy.clone(),
        ring_block_us_per_cycle: block_ring,
        lockstep_ratio_to_block_ring: block_ring.map(|b| ls_us / b),
        ring_validate: a.ring_validate,
        cpu: main.placement.clone(),
        bit_identical: figures.iter().all(|f| f.bit_identical),
        strategies: figures.clone(),
    };
    println!(
        "in process     {:>10.0} ticks/s  {:>8.3} us/tick   ({} ticks, median of {})",
        inprocess, ip_us, ticks, a.runs
    );
    println!(
        "payloads {} B -> {} B -> {} B, ring validate {}",
        size_of::<PlantState>(),
        size_of::<TorqueCommand>(),
        size_of::<WheelTelemetry>(),
        a.ring_validate,
    );
    println!("strategy     cpus  lockstep us/tick  cpu us/tick  ring us/cycle  ring cpu us/cycle  lockstep/ring  paired  bit-identical");
    for f in &figures {
        println!(
            "{:<11}  {:<4}  {:>16.3}  {:>11.3}  {:>13.3}  {:>17.3}  {:>13.3}  {:>6.3}  {}",
            f.strategy,
            f.placement,
            f.lockstep_us_per_tick,
            f.cpu_us_per_tick,
            f.ring_us_per_cycle,
            f.ring_cpu_us_per_cycle,
            f.lockstep_ratio_to_ring,
            f.lockstep_ratio_to_ring_paired,
            f.bit_identical
        );
    }
    for f in &figures {
        let runs = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.2}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!(
            "{:<11}  runs: lockstep {} us/tick; ring {} us/cycle",
            f.strategy,
            runs(&f.lockstep_us_per_tick_runs),
            runs(&f.ring_us_per_cycle_runs)
        );
    }
    println!(
        "default ({}): rig overhead per tick {:.3} us = {:.3} x the same-strategy ring cycle; lockstep tick = {:.3} x ring cycle{}",
        report.default_strategy,
        report.overhead_us_per_tick,
        report.overhead_ratio_to_ring,
        report.lockstep_ratio_to_ring,
        match report.lockstep_ratio_to_block_ring {
            Some(r) => format!(" = {r:.3} x the blocking ring cycle (target <= 0.4)"),
            None => String::new(),
        }
    );
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}

fn node_for(
    prefix: &str,
    name: &str,
) -> anyhow::Result<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>> {
    Ok(create_node(&rig_config(prefix)?, name)?)
}

/// `rig ring-hop`: one forwarding hop of the raw ring.
pub fn hop_main(a: &HopArgs) -> anyhow::Result<()> {
    node::sched::place(a.cpu.0)?;
    node::sched::enter_lockstep_priority(a.fifo)?;
    let node = node_for(&a.prefix, &format!("ring-{}", a.role))?;
    match a.role.as_str() {
        "ctrl" => {
            let input = open_plant_state(&node)?.subscriber()?;
            let output = open_torque_command(&node)?.publisher()?;
            let mut m = TorqueCommand::example();
            forward(&input, &output, a.validate, a.wait, |s: &PlantState| {
                m.header = s.header;
                m
            })
        }
        "wheel" => {
            let input = open_torque_command(&node)?.subscriber()?;
            let output = open_wheel_telemetry(&node)?.publisher()?;
            let mut m = WheelTelemetry::example();
            forward(&input, &output, a.validate, a.wait, |c: &TorqueCommand| {
                m.header = c.header;
                m.cmd_tick = c.header.tick;
                m
            })
        }
        r => bail!("unknown ring role {r:?}"),
    }
}

/// Waits for the next message on `input` under `waiter`'s strategy, as the rig's lockstep
/// inputs do (`Waiter::pause`; the clock read on every poll for the watchdog). `None`: a
/// signal ended the wait.
fn next<T: WirePayload>(
    input: &TopicSubscriber<T>,
    waiter: &Waiter,
    validate: bool,
    rejects: &mut RejectCounter,
    resend: Option<Duration>,
) -> anyhow::Result<Next<T>> {
    let mut idle = waiter.idle();
    let t0 = Instant::now();
    loop {
        if let Some(m) = input.receive_validated_if(validate, rejects)? {
            return Ok(Next::Got(m));
        }
        let waited = t0.elapsed();
        if let Some(r) = resend {
            if waited >= r {
                return Ok(Next::Resend);
            }
        }
        if waited >= WATCHDOG {
            bail!("watchdog: {} silent", input.topic().service_name());
        }
        let timeout = resend.unwrap_or(WATCHDOG).saturating_sub(waited);
        if let Some(o) = waiter.pause(&mut idle, timeout)? {
            if o.signal {
                bail!("interrupted");
            }
        }
    }
}

/// What [`next`] returns.
enum Next<T> {
    Got(T),
    Resend,
}

fn forward<In: WirePayload, Out: WirePayload>(
    input: &TopicSubscriber<In>,
    output: &TopicPublisher<Out>,
    validate: bool,
    wait: WaitStrategy,
    mut make: impl FnMut(&In) -> Out,
) -> anyhow::Result<()> {
    let ws = waitset()?;
    let waiter = Waiter::new(&ws, &[input])?.with_strategy(wait);
    let mut rejects = RejectCounter::new();
    loop {
        if let Next::Got(m) = next(input, &waiter, validate, &mut rejects, None)? {
            output.publish_validated_if(&make(&m), validate)?;
            if m.header().tick == STOP_TICK {
                return Ok(());
            }
        }
    }
}

/// \[s\] CPU time (user + system) of this process's reaped children.
fn children_cpu_s() -> f64 {
    rusage_s(libc::RUSAGE_CHILDREN)
}

fn rusage_s(who: libc::c_int) -> f64 {
    // SAFETY: an all-zero rusage is a valid value; getrusage writes into it.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, writable rusage.
    if unsafe { libc::getrusage(who, &mut u) } != 0 {
        return 0.0;
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// One ring measurement (three fresh processes, warm-up, `ring_cycles` cycles, all waits
/// under `wait`): \[cycles/s\] and \[µs\] CPU time of the three processes per cycle.
fn ring(a: &BenchArgs, v: Variant) -> anyhow::Result<(f64, f64)> {
    let wait = v.wait;
    let prefix = ipc_types::owner::fresh_prefix("ring");
    let exe = std::env::current_exe()?;
    let cpu_children0 = children_cpu_s();
    let mut children: Vec<Child> = Vec::new();
    let placement = placement_of(a, v);
    for (role, as_role) in [("ctrl", Role::Attitude), ("wheel", Role::Wheels)] {
        let mut cmd = Command::new(&exe);
        cmd.args(["ring-hop", "--role", role, "--prefix", &prefix, "--cpu"])
            .arg(placement.cpu_of(as_role).to_string())
            .args(["--wait", wait.name()])
            .args(["--fifo", &v.fifo.to_string()])
            .stdin(Stdio::null());
        if a.ring_validate {
            cmd.arg("--validate");
        }
        children.push(cmd.spawn().context("starting a ring hop")?);
    }
    let (cpu, validate, cycles) = (
        placement.cpu_of(Role::Plant),
        a.ring_validate,
        a.ring_cycles,
    );
    let p = prefix.clone();
    let fifo = v.fifo;
    let result = std::thread::spawn(move || ring_driver(&p, cpu, fifo, validate, cycles, wait))
        .join()
        .map_err(|_| anyhow::anyhow!("ring driver panicked"))?;
    for mut c in children {
        if result.is_err() {
            let _ = c.kill();
        }
        let _ = c.wait();
    }
    let hops_cpu_s = children_cpu_s() - cpu_children0;
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    let (rate, driver_cpu_s) = result?;
    let all_cycles = (RING_WARMUP + cycles) as f64;
    Ok((rate, (hops_cpu_s + driver_cpu_s) * 1e6 / all_cycles))
}

/// The ring's plant side (a thread of `rig`): \[cycles/s\] and its own CPU time \[s\].
fn ring_driver(
    prefix: &str,
    cpu: Cpu,
    fifo: u8,
    validate: bool,
    cycles: usize,
    wait: WaitStrategy,
) -> anyhow::Result<(f64, f64)> {
    node::sched::place(cpu.0)?;
    node::sched::enter_lockstep_priority(fifo)?;
    let node = node_for(prefix, "ring-plant")?;
    let state = open_plant_state(&node)?.publisher()?;
    let tm = open_wheel_telemetry(&node)?.subscriber()?;
    let ws = waitset()?;
    let mut rejects = RejectCounter::new();
    let mut msg = PlantState::example();
    // The start-up handshake blocks (history 0: resend until the sample comes around).
    let handshake = Waiter::new(&ws, &[&tm])?;
    msg.header.tick = 0;
    state.publish_validated_if(&msg, validate)?;
    let t0 = Instant::now();
    loop {
        match next(
            &tm,
            &handshake,
            validate,
            &mut rejects,
            Some(HANDSHAKE_RESEND),
        )? {
            Next::Got(t) if t.header.tick == 0 => break,
            Next::Got(_) => {}
            Next::Resend => {
                state.publish_validated_if(&msg, validate)?;
            }
        }
        if t0.elapsed() > WATCHDOG {
            bail!("ring watchdog in the handshake");
        }
    }
    drop(handshake);
    let cpu0 = rusage_s(libc::RUSAGE_THREAD);
    let waiter = Waiter::new(&ws, &[&tm])?.with_strategy(wait);
    let mut cycle = |tick: u64| -> anyhow::Result<()> {
        msg.header.tick = tick;
        msg.header.seq = tick;
        state.publish_validated_if(&msg, validate)?;
        loop {
            if let Next::Got(t) = next(&tm, &waiter, validate, &mut rejects, None)? {
                if t.header.tick == tick {
                    return Ok(());
                }
            }
        }
    };
    let mut tick = 0;
    for _ in 0..RING_WARMUP {
        tick += 1;
        cycle(tick)?;
    }
    let t0 = Instant::now();
    for _ in 0..cycles {
        tick += 1;
        cycle(tick)?;
    }
    let rate = cycles as f64 / t0.elapsed().as_secs_f64();
    cycle(STOP_TICK)?;
    let cpu_s = rusage_s(libc::RUSAGE_THREAD) - cpu0;
    if rejects.total() > 0 {
        bail!("{} ring messages rejected", rejects.total());
    }
    Ok((rate, cpu_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paired_ratio_divides_each_run_by_its_own_ring_run() {
        // Truth, by hand: runs 10, 20, 12 µs against rings 8, 10, 12 µs are the ratios
        // 1.25, 2 and 1, median 1.25; the ratio of the medians (12 / 10) is 1.2.
        let (ls, ring) = ([10.0, 20.0, 12.0], [8.0, 10.0, 12.0]);
        assert_eq!(paired_ratio(&ls, &ring), 1.25);
        assert_eq!(median(ls.to_vec()) / median(ring.to_vec()), 1.2);
        assert_eq!(paired_ratio(&[9.0], &[6.0]), 1.5);
    }
}
