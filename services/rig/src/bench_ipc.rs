//! `rig bench-ipc`: in one run, the closed loop's speed in process, through the four
//! lockstep processes, and a raw iceoryx2 3-hop ring with the rig's payloads, and the
//! per-tick overhead of the rig relative to the ring.
//!
//! ```text
//! rig bench-ipc [--scenario FILE] [--days D] [--runs R] [--ring-cycles N] [--cpu C|none]
//!               [--ring-validate] [--json]
//! ```
//! - **in process**: `ClosedLoop` over `D` simulated days (`[run] stop_after_days = D`),
//!   records dropped, median of `R` runs.
//! - **lockstep**: the same scenario through `rig run`'s four processes (a run folder under
//!   `runs/`), the plant's loop time; median of `R` runs.
//! - **raw ring**: plant → ctrl → wheel → plant, three processes on the same CPU, with the
//!   rig's topics, QoS and payloads (`PlantState` 264 B, `TorqueCommand` 64 B,
//!   `WheelTelemetry` 144 B), WaitSet wake-ups; each hop copies the header forward and does
//!   nothing else (no validation unless `--ring-validate`); `N` cycles after a warm-up (the
//!   same design as `ipc-types/benches/ring.rs`), measured after each lockstep run (the two
//!   interleaved, so both see the same machine); median of `R`.
//!
//! Overhead per tick = lockstep µs/tick − in-process µs/tick (what the rig adds to the
//! models' own cost); ratio = overhead / ring µs/cycle (issue 4 target ≤ 1.3).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use iceoryx2::prelude::CallbackProgression;
use ipc_types::{
    create_node, open_plant_state, open_torque_command, open_wheel_telemetry, rig_config,
    PlantState, RejectCounter, TopicPublisher, TopicSubscriber, TorqueCommand, WheelTelemetry,
    WirePayload,
};
use node::cli::Cpu;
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
    /// CPU of every process (rig's lockstep default: 0), or `none`.
    #[arg(long, default_value = "0")]
    pub cpu: Cpu,
    /// Validate every ring message as the rig does (the raw baseline does not).
    #[arg(long)]
    pub ring_validate: bool,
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
}

/// The figures of one `rig bench-ipc`.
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
    /// \[µs\] per ring cycle.
    pub ring_us_per_cycle: f64,
    /// \[µs\] lockstep − in process per tick.
    pub overhead_us_per_tick: f64,
    /// \[-\] overhead / ring cycle (target ≤ 1.3).
    pub overhead_ratio_to_ring: f64,
    /// \[-\] lockstep tick / ring cycle.
    pub lockstep_ratio_to_ring: f64,
    /// Ring hops validated.
    pub ring_validate: bool,
    /// CPU of the processes.
    pub cpu: String,
    /// Lockstep results bit-identical to in process (final polar state compared by bits).
    pub bit_identical: bool,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs the benchmark and prints its figures.
pub fn main(a: &BenchArgs, cache: &std::path::Path) -> anyhow::Result<()> {
    if a.days.is_nan() || a.days <= 0.0 || a.runs == 0 || a.ring_cycles == 0 {
        return Err(
            crate::UsageError("--days, --runs and --ring-cycles must be > 0".into()).into(),
        );
    }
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

    // Four processes and the raw ring, interleaved (each lockstep run followed by a ring
    // measurement), so both see the same machine.
    let mut ls = Vec::new();
    let mut rings = Vec::new();
    let mut identical = true;
    for i in 0..a.runs {
        let dir = PathBuf::from("runs").join(format!("bench-ipc-{}-{i}", std::process::id()));
        let args = LockstepArgs {
            cpu: a.cpu,
            ..LockstepArgs::default()
        };
        let r = run_lockstep(&sc, cache, &dir, &args, Instant::now())?;
        if r.result.ticks != ticks {
            bail!("lockstep ran {} ticks, in process {ticks}", r.result.ticks);
        }
        identical &= r
            .result
            .final_polar
            .iter()
            .zip(&polar_ip)
            .all(|(x, y)| x.to_bits() == y.to_bits());
        ls.push(r.result.ticks as f64 / r.result.wall_s);
        let _ = std::fs::remove_dir_all(&dir);
        rings.push(ring(a)?);
        tracing::info!(
            "bench-ipc: run {i}: lockstep {:.0} ticks/s, raw ring {:.0} cycles/s",
            ls[i],
            rings[i]
        );
    }
    let lockstep = median(ls);
    let ring = median(rings);

    let (ip_us, ls_us, ring_us) = (1e6 / inprocess, 1e6 / lockstep, 1e6 / ring);
    let report = BenchReport {
        ticks,
        inprocess_ticks_per_s: inprocess,
        lockstep_ticks_per_s: lockstep,
        ring_cycles_per_s: ring,
        inprocess_us_per_tick: ip_us,
        lockstep_us_per_tick: ls_us,
        ring_us_per_cycle: ring_us,
        overhead_us_per_tick: ls_us - ip_us,
        overhead_ratio_to_ring: (ls_us - ip_us) / ring_us,
        lockstep_ratio_to_ring: ls_us / ring_us,
        ring_validate: a.ring_validate,
        cpu: a.cpu.to_string(),
        bit_identical: identical,
    };
    println!(
        "in process     {:>10.0} ticks/s  {:>8.3} us/tick   ({} ticks, median of {})",
        inprocess, ip_us, ticks, a.runs
    );
    println!(
        "lockstep (4 p) {:>10.0} ticks/s  {:>8.3} us/tick   (cpu {}, bit-identical final state: {})",
        lockstep, ls_us, a.cpu, identical
    );
    println!(
        "raw 3-hop ring {:>10.0} cycles/s {:>8.3} us/cycle  (payloads {} B -> {} B -> {} B, validate {})",
        ring,
        ring_us,
        size_of::<PlantState>(),
        size_of::<TorqueCommand>(),
        size_of::<WheelTelemetry>(),
        a.ring_validate
    );
    println!(
        "rig overhead per tick {:.3} us = {:.3} x the raw ring cycle (target <= 1.3); lockstep tick = {:.3} x ring cycle",
        report.overhead_us_per_tick, report.overhead_ratio_to_ring, report.lockstep_ratio_to_ring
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

fn send<T: WirePayload>(p: &TopicPublisher<T>, m: &T, validate: bool) -> anyhow::Result<()> {
    if validate {
        p.publish(m)?;
    } else {
        p.publish_unchecked(m)?;
    }
    Ok(())
}

fn recv<T: WirePayload>(
    s: &TopicSubscriber<T>,
    validate: bool,
    rejects: &mut RejectCounter,
) -> anyhow::Result<Option<T>> {
    Ok(if validate {
        s.receive(rejects).map_err(|e| anyhow::anyhow!("{e:?}"))?
    } else {
        s.receive_unchecked()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?
    })
}

/// `rig ring-hop`: one forwarding hop of the raw ring.
pub fn hop_main(a: &HopArgs) -> anyhow::Result<()> {
    node::sched::place(a.cpu.0)?;
    let node = node_for(&a.prefix, &format!("ring-{}", a.role))?;
    match a.role.as_str() {
        "ctrl" => {
            let input = open_plant_state(&node)?.subscriber()?;
            let output = open_torque_command(&node)?.publisher()?;
            let mut m = TorqueCommand::example();
            forward(&input, &output, a.validate, |s: &PlantState| {
                m.header = s.header;
                m
            })
        }
        "wheel" => {
            let input = open_torque_command(&node)?.subscriber()?;
            let output = open_wheel_telemetry(&node)?.publisher()?;
            let mut m = WheelTelemetry::example();
            forward(&input, &output, a.validate, |c: &TorqueCommand| {
                m.header = c.header;
                m.cmd_tick = c.header.tick;
                m
            })
        }
        r => bail!("unknown ring role {r:?}"),
    }
}

fn forward<In: WirePayload, Out: WirePayload>(
    input: &TopicSubscriber<In>,
    output: &TopicPublisher<Out>,
    validate: bool,
    mut make: impl FnMut(&In) -> Out,
) -> anyhow::Result<()> {
    let ws = node::wait::waitset()?;
    let g = ws
        .attach_deadline(input.listener(), WATCHDOG)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut rejects = RejectCounter::new();
    let mut failure = None;
    let mut stop = false;
    ws.wait_and_process(|id| {
        if id.has_missed_deadline(&g) {
            failure = Some(anyhow::anyhow!("watchdog: input silent"));
            return CallbackProgression::Stop;
        }
        let mut step = || -> anyhow::Result<bool> {
            let _ = input.take_notifications();
            while let Some(m) = recv(input, validate, &mut rejects)? {
                send(output, &make(&m), validate)?;
                if m.header().tick == STOP_TICK {
                    return Ok(true);
                }
            }
            Ok(false)
        };
        match step() {
            Ok(true) => stop = true,
            Ok(false) => {}
            Err(e) => failure = Some(e),
        }
        if stop || failure.is_some() {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    })
    .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    match failure {
        Some(e) => Err(e),
        None if stop => Ok(()),
        None => bail!("interrupted"),
    }
}

/// \[cycles/s\] one ring measurement (three fresh processes, warm-up, `ring_cycles` cycles).
fn ring(a: &BenchArgs) -> anyhow::Result<f64> {
    let prefix = format!("ring{}_", std::process::id());
    let exe = std::env::current_exe()?;
    let mut children: Vec<Child> = Vec::new();
    for role in ["ctrl", "wheel"] {
        let mut cmd = Command::new(&exe);
        cmd.args(["ring-hop", "--role", role, "--prefix", &prefix, "--cpu"])
            .arg(a.cpu.to_string())
            .stdin(Stdio::null());
        if a.ring_validate {
            cmd.arg("--validate");
        }
        children.push(cmd.spawn().context("starting a ring hop")?);
    }
    let (cpu, validate, cycles, runs) = (a.cpu, a.ring_validate, a.ring_cycles, 1);
    let p = prefix.clone();
    let result = std::thread::spawn(move || ring_driver(&p, cpu, validate, cycles, runs))
        .join()
        .map_err(|_| anyhow::anyhow!("ring driver panicked"))?;
    for mut c in children {
        if result.is_err() {
            let _ = c.kill();
        }
        let _ = c.wait();
    }
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    result
}

fn ring_driver(
    prefix: &str,
    cpu: Cpu,
    validate: bool,
    cycles: usize,
    runs: usize,
) -> anyhow::Result<f64> {
    node::sched::place(cpu.0)?;
    let node = node_for(prefix, "ring-plant")?;
    let state = open_plant_state(&node)?.publisher()?;
    let tm = open_wheel_telemetry(&node)?.subscriber()?;
    let ws = node::wait::waitset()?;
    let g = ws
        .attach_notification(tm.listener())
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut rejects = RejectCounter::new();
    let mut msg = PlantState::example();
    let mut cycle = |tick: u64, resend: Option<Duration>| -> anyhow::Result<()> {
        msg.header.tick = tick;
        msg.header.seq = tick;
        send(&state, &msg, validate)?;
        let t0 = Instant::now();
        loop {
            let mut got = false;
            ws.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&g) {
                        let _ = tm.take_notifications();
                    }
                    CallbackProgression::Continue
                },
                resend.unwrap_or(WATCHDOG),
            )
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            while let Some(t) = recv(&tm, validate, &mut rejects)? {
                got |= t.header.tick == tick;
            }
            if got {
                return Ok(());
            }
            if t0.elapsed() > WATCHDOG {
                bail!("ring watchdog at tick {tick}");
            }
            if resend.is_some() {
                send(&state, &msg, validate)?;
            }
        }
    };
    cycle(0, Some(HANDSHAKE_RESEND))?;
    let mut tick = 0;
    for _ in 0..RING_WARMUP {
        tick += 1;
        cycle(tick, None)?;
    }
    let mut rates = Vec::new();
    for _ in 0..runs {
        let t0 = Instant::now();
        for _ in 0..cycles {
            tick += 1;
            cycle(tick, None)?;
        }
        rates.push(cycles as f64 / t0.elapsed().as_secs_f64());
    }
    cycle(STOP_TICK, None)?;
    if rejects.total() > 0 {
        bail!("{} ring messages rejected", rejects.total());
    }
    Ok(median(rates))
}
