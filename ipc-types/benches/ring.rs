//! Raw iceoryx2 3-hop ring, the baseline the rig's per-tick overhead is compared against:
//! plant → ctrl → wheel → plant, with the real payloads (`PlantState` 264 B out,
//! `TorqueCommand` 64 B, `WheelTelemetry` 144 B back), the real services and QoS of
//! `ipc_types::topology`, and event wake-ups through a WaitSet (no busy polling). Each hop
//! only copies the header's tick forward: no model, no validation unless `--validate`.
//!
//! ```text
//! cargo bench -p ipc-types --bench ring -- [--cycles N] [--warmup N] [--runs R]
//!     [--placement one-core|split|unpinned] [--cpu C] [--threads] [--validate] [--json]
//! ```
//! - `--cycles` measured cycles per run (default 50000), `--warmup` (default 5000), `--runs`
//!   repeated measurements with the same processes (default 3; the median is printed last).
//! - `--placement`: `one-core` (default; all three on CPU `--cpu`, default 0: only one
//!   process is runnable at a time, so this avoids the VM's ~35 µs cross-vCPU wake-up, see
//!   docs/iceoryx2.md sec. 2(ii)), `split` (ctrl on the other CPU), `unpinned`.
//! - `--threads`: three threads in one process instead of three processes.
//! - `--validate`: every publish and receive validates (the cost the rig adds for checks).
//! - `--json`: also print one JSON line with the figures.
//!
//! Exit: 0 on success, 1 on a failure (watchdog: a hop silent for 10 s aborts the run).

use std::process::{Child, Command, ExitCode};
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use ipc_types::{
    create_node, open_plant_state, open_torque_command, open_wheel_telemetry, rig_config,
    PlantState, RejectCounter, TopicPublisher, TopicSubscriber, TorqueCommand, WheelTelemetry,
    WirePayload,
};

/// Tick value that tells ctrl and wheel to forward it once more and exit.
const STOP_TICK: u64 = u64::MAX;
/// A hop silent for this long aborts the run (deadlock guard, not a timing assertion).
const WATCHDOG: Duration = Duration::from_secs(10);
/// Resend period of the start-up handshake (history is 0: samples before connection are lost).
const HANDSHAKE_RESEND: Duration = Duration::from_millis(10);

type BoxError = Box<dyn std::error::Error>;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Placement {
    OneCore,
    Split,
    Unpinned,
}

#[derive(Debug, Clone)]
struct Args {
    cycles: usize,
    warmup: usize,
    runs: usize,
    placement: Placement,
    cpu: usize,
    threads: bool,
    validate: bool,
    json: bool,
    role: Option<String>,
    prefix: Option<String>,
}

fn main() -> ExitCode {
    init_tracing();
    match parse_args().and_then(run) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("ring: {e}");
            ExitCode::FAILURE
        }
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

fn run(args: Args) -> Result<(), BoxError> {
    match (args.role.as_deref(), args.prefix.clone()) {
        (Some("ctrl"), Some(prefix)) => ctrl_role(&prefix, args.validate, pin_arg(&args)),
        (Some("wheel"), Some(prefix)) => wheel_role(&prefix, args.validate, pin_arg(&args)),
        (Some(r), _) => Err(format!("unknown role {r:?} or missing --prefix").into()),
        (None, _) => driver(&args),
    }
}

/// CPU for a child role: `--cpu` as passed by the driver (negative = unpinned).
fn pin_arg(args: &Args) -> Option<usize> {
    (args.placement != Placement::Unpinned).then_some(args.cpu)
}

fn cpus_for(args: &Args) -> (Option<usize>, Option<usize>, Option<usize>) {
    let other = if args.cpu == 0 { 1 } else { 0 };
    match args.placement {
        Placement::OneCore => (Some(args.cpu), Some(args.cpu), Some(args.cpu)),
        Placement::Split => (Some(args.cpu), Some(other), Some(args.cpu)),
        Placement::Unpinned => (None, None, None),
    }
}

/// [ns] mean cost of one `validate()` of `msg`, over `n` calls.
fn validate_ns<T: WirePayload>(msg: &T, n: u32) -> f64 {
    let t0 = Instant::now();
    for _ in 0..n {
        let _ = std::hint::black_box(std::hint::black_box(msg).validate());
    }
    t0.elapsed().as_nanos() as f64 / n as f64
}

fn driver(args: &Args) -> Result<(), BoxError> {
    println!(
        "validate() cost, ns/call: PlantState {:.1}, TorqueCommand {:.1}, WheelTelemetry {:.1}, GuidanceCommand {:.1}",
        validate_ns(&PlantState::example(), 1_000_000),
        validate_ns(&TorqueCommand::example(), 1_000_000),
        validate_ns(&WheelTelemetry::example(), 1_000_000),
        validate_ns(&ipc_types::GuidanceCommand::example(), 100_000),
    );
    let prefix = format!("ring{}_", std::process::id());
    let (plant_cpu, ctrl_cpu, wheel_cpu) = cpus_for(args);
    let mut children: Vec<Child> = Vec::new();
    let mut threads = Vec::new();
    if args.threads {
        let (p1, p2, v) = (prefix.clone(), prefix.clone(), args.validate);
        threads.push(std::thread::spawn(move || {
            ctrl_role(&p1, v, ctrl_cpu).map_err(|e| e.to_string())
        }));
        threads.push(std::thread::spawn(move || {
            wheel_role(&p2, v, wheel_cpu).map_err(|e| e.to_string())
        }));
    } else {
        let exe = std::env::current_exe()?;
        for (role, cpu) in [("ctrl", ctrl_cpu), ("wheel", wheel_cpu)] {
            let mut cmd = Command::new(&exe);
            cmd.args(["--role", role, "--prefix", &prefix]);
            match cpu {
                Some(c) => cmd.args(["--cpu", &c.to_string()]),
                None => cmd.args(["--placement", "unpinned"]),
            };
            if args.validate {
                cmd.arg("--validate");
            }
            children.push(cmd.spawn()?);
        }
    }
    let result = plant_role(&prefix, args, plant_cpu);
    for mut child in children {
        if result.is_err() {
            let _ = child.kill();
        }
        let _ = child.wait();
    }
    for t in threads {
        if let Ok(Err(e)) = t.join() {
            tracing::error!("ring: role thread: {e}");
        }
    }
    cleanup_shm(&prefix);
    result
}

/// Removes the per-prefix node-management file iceoryx2 leaves in /dev/shm.
fn cleanup_shm(prefix: &str) {
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

fn pin(cpu: Option<usize>) -> Result<(), BoxError> {
    let Some(cpu) = cpu else { return Ok(()) };
    // SAFETY: `set` is a plain bit set initialised by CPU_ZERO; sched_setaffinity(0, ..)
    // applies to the calling thread and only reads `set`.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        return Err(format!(
            "sched_setaffinity(cpu {cpu}): {}",
            std::io::Error::last_os_error()
        )
        .into());
    }
    Ok(())
}

fn node_for(prefix: &str, name: &str) -> Result<Node<ipc::Service>, BoxError> {
    let config = rig_config(prefix)?;
    Ok(create_node(&config, name)?)
}

/// One forwarding hop: waits for `In`, answers each sample with `make(tick)` on `Out`.
fn hop<In: WirePayload, Out: WirePayload>(
    input: &TopicSubscriber<In>,
    output: &TopicPublisher<Out>,
    validate: bool,
    mut make: impl FnMut(&In) -> Out,
) -> Result<(), BoxError> {
    let ws = WaitSetBuilder::new().create::<ipc::Service>()?;
    let guard = ws.attach_deadline(input.listener(), WATCHDOG)?;
    let mut rejects = RejectCounter::new();
    let mut failure: Option<BoxError> = None;
    let mut stop = false;
    ws.wait_and_process(|id| {
        if id.has_missed_deadline(&guard) {
            failure = Some("watchdog: input silent".into());
            return CallbackProgression::Stop;
        }
        if id.has_event_from(&guard) {
            let mut step = || -> Result<bool, BoxError> {
                input.take_notifications()?;
                while let Some(msg) = input.receive_validated_if(validate, &mut rejects)? {
                    output.publish_validated_if(&make(&msg), validate)?;
                    if msg.header().tick == STOP_TICK {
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
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    })?;
    match failure {
        Some(e) => Err(e),
        None if stop => Ok(()),
        None => Err("interrupted".into()),
    }
}

fn ctrl_role(prefix: &str, validate: bool, cpu: Option<usize>) -> Result<(), BoxError> {
    pin(cpu)?;
    let node = node_for(prefix, "ring-ctrl")?;
    let state = open_plant_state(&node)?.subscriber()?;
    let torque = open_torque_command(&node)?.publisher()?;
    let mut cmd = TorqueCommand::example();
    hop(&state, &torque, validate, |s: &PlantState| {
        cmd.header = s.header;
        cmd
    })
}

fn wheel_role(prefix: &str, validate: bool, cpu: Option<usize>) -> Result<(), BoxError> {
    pin(cpu)?;
    let node = node_for(prefix, "ring-wheel")?;
    let torque = open_torque_command(&node)?.subscriber()?;
    let telemetry = open_wheel_telemetry(&node)?.publisher()?;
    let mut tm = WheelTelemetry::example();
    hop(&torque, &telemetry, validate, |c: &TorqueCommand| {
        tm.header = c.header;
        tm.cmd_tick = c.header.tick;
        tm
    })
}

struct RunFigures {
    cycles: usize,
    wall_s: f64,
    cycles_per_s: f64,
    p50_us: f64,
    p90_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
}

fn percentile_us(sorted_ns: &[u64], q: f64) -> f64 {
    let idx = ((sorted_ns.len() as f64 - 1.0) * q).round() as usize;
    sorted_ns[idx.min(sorted_ns.len() - 1)] as f64 / 1e3
}

fn plant_role(prefix: &str, args: &Args, cpu: Option<usize>) -> Result<(), BoxError> {
    pin(cpu)?;
    let node = node_for(prefix, "ring-plant")?;
    let state_pub = open_plant_state(&node)?.publisher()?;
    let tm_sub = open_wheel_telemetry(&node)?.subscriber()?;
    let ws = WaitSetBuilder::new().create::<ipc::Service>()?;
    let guard = ws.attach_notification(tm_sub.listener())?;
    let validate = args.validate;
    let mut rejects = RejectCounter::new();
    let mut msg = PlantState::example();

    // Publishes tick `tick` and blocks until its telemetry returns; with `resend`, resends
    // every `resend` until then (start-up handshake). Ok(false) on watchdog expiry.
    let mut cycle = |tick: u64, resend: Option<Duration>| -> Result<bool, BoxError> {
        msg.header.tick = tick;
        msg.header.seq = tick;
        state_pub.publish_validated_if(&msg, validate)?;
        let start = Instant::now();
        let mut done = false;
        let mut failure: Option<BoxError> = None;
        while !done {
            ws.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&guard) {
                        let mut step = || -> Result<bool, BoxError> {
                            tm_sub.take_notifications()?;
                            let mut got = false;
                            while let Some(t) =
                                tm_sub.receive_validated_if(validate, &mut rejects)?
                            {
                                got |= t.header.tick == tick;
                            }
                            Ok(got)
                        };
                        match step() {
                            Ok(got) => done |= got,
                            Err(e) => failure = Some(e),
                        }
                    }
                    CallbackProgression::Continue
                },
                resend.unwrap_or(WATCHDOG),
            )?;
            if let Some(e) = failure.take() {
                return Err(e);
            }
            if !done {
                if start.elapsed() > WATCHDOG {
                    return Ok(false);
                }
                if resend.is_some() {
                    state_pub.publish_validated_if(&msg, validate)?;
                }
            }
        }
        Ok(true)
    };

    // Handshake: resend tick 0 until it comes back around the ring.
    if !cycle(0, Some(HANDSHAKE_RESEND))? {
        return Err("handshake: the ring did not close within the watchdog".into());
    }
    let mut tick = 0u64;
    for _ in 0..args.warmup {
        tick += 1;
        if !cycle(tick, None)? {
            return Err(format!("watchdog at warm-up tick {tick}").into());
        }
    }
    let mut samples_ns: Vec<u64> = Vec::with_capacity(args.cycles);
    let mut figures = Vec::new();
    for run in 0..args.runs {
        samples_ns.clear();
        let t_run = Instant::now();
        for _ in 0..args.cycles {
            tick += 1;
            let t0 = Instant::now();
            if !cycle(tick, None)? {
                return Err(format!("watchdog at tick {tick}").into());
            }
            samples_ns.push(t0.elapsed().as_nanos() as u64);
        }
        let wall_s = t_run.elapsed().as_secs_f64();
        samples_ns.sort_unstable();
        let f = RunFigures {
            cycles: args.cycles,
            wall_s,
            cycles_per_s: args.cycles as f64 / wall_s,
            p50_us: percentile_us(&samples_ns, 0.50),
            p90_us: percentile_us(&samples_ns, 0.90),
            p99_us: percentile_us(&samples_ns, 0.99),
            p999_us: percentile_us(&samples_ns, 0.999),
            max_us: percentile_us(&samples_ns, 1.0),
        };
        println!(
            "run {run}: {} cycles in {:.3} s = {:.0} cycles/s; cycle µs p50 {:.2} p90 {:.2} p99 {:.2} p99.9 {:.2} max {:.1}",
            f.cycles, f.wall_s, f.cycles_per_s, f.p50_us, f.p90_us, f.p99_us, f.p999_us, f.max_us
        );
        figures.push(f);
    }
    // Stop the ring: the stop tick travels once around.
    if !cycle(STOP_TICK, None)? {
        return Err("stop tick did not come back".into());
    }
    if rejects.total() > 0 {
        return Err(format!("{} telemetry messages rejected", rejects.total()).into());
    }
    figures.sort_by(|a, b| a.cycles_per_s.total_cmp(&b.cycles_per_s));
    let median = &figures[figures.len() / 2];
    let mode = if args.threads { "threads" } else { "processes" };
    println!(
        "ring median of {} runs ({mode}, placement {:?}, cpu {}, validate {}, payloads {} B -> {} B -> {} B): \
         {:.0} cycles/s, {:.2} µs/cycle mean; p50 {:.2} µs, p99 {:.2} µs",
        figures.len(),
        args.placement,
        args.cpu,
        args.validate,
        size_of::<PlantState>(),
        size_of::<TorqueCommand>(),
        size_of::<WheelTelemetry>(),
        median.cycles_per_s,
        1e6 / median.cycles_per_s,
        median.p50_us,
        median.p99_us
    );
    if args.json {
        println!(
            "{{\"mode\":\"{mode}\",\"placement\":\"{:?}\",\"validate\":{},\"runs\":{},\"cycles\":{},\
             \"cycles_per_s\":{:.1},\"p50_us\":{:.3},\"p90_us\":{:.3},\"p99_us\":{:.3},\"p999_us\":{:.3},\"max_us\":{:.3}}}",
            args.placement, args.validate, figures.len(), median.cycles, median.cycles_per_s,
            median.p50_us, median.p90_us, median.p99_us, median.p999_us, median.max_us
        );
    }
    Ok(())
}

fn parse_args() -> Result<Args, BoxError> {
    let mut a = Args {
        cycles: 50_000,
        warmup: 5_000,
        runs: 3,
        placement: Placement::OneCore,
        cpu: 0,
        threads: false,
        validate: false,
        json: false,
        role: None,
        prefix: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--cycles" => a.cycles = value()?.parse()?,
            "--warmup" => a.warmup = value()?.parse()?,
            "--runs" => a.runs = value()?.parse::<usize>()?.max(1),
            "--cpu" => a.cpu = value()?.parse()?,
            "--placement" => {
                a.placement = match value()?.as_str() {
                    "one-core" => Placement::OneCore,
                    "split" => Placement::Split,
                    "unpinned" => Placement::Unpinned,
                    other => return Err(format!("unknown placement {other:?}").into()),
                }
            }
            "--threads" => a.threads = true,
            "--validate" => a.validate = true,
            "--json" => a.json = true,
            "--role" => a.role = Some(value()?),
            "--prefix" => a.prefix = Some(value()?),
            "--bench" => {} // passed by `cargo bench`
            other => return Err(format!("unknown argument {other:?}").into()),
        }
    }
    if a.cycles == 0 {
        return Err("--cycles must be > 0".into());
    }
    Ok(a)
}
