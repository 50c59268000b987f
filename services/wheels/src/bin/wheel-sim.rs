//! `wheel-sim --pty`: three simulated HR16-class reaction wheels ([`wheels::sim::WheelSim`]
//! over [`wheels::RealisticWheels`]) behind a pseudo-terminal, speaking the wheel protocol
//! ([`wheels::protocol`]) as the wheel side of an RS-485 bus, with fault injection.
//!
//! ```text
//! wheel-sim --pty [--link PATH] [--config FILE] [--seed S]
//!           [--drop-rate P] [--corrupt-rate P] [--delay-ms D] [--stuck AXIS]...
//!           [--silent-after N [--silent-axis AXIS]...] [--unplug-after N --replug-after MS]
//!           [--exit-on-stdin-close]
//! ```
//!
//! Standard output, one event per line (flushed):
//! - `PTY /dev/pts/N` — first line: the slave device to give the driver (again after a replug);
//! - `LINK PATH` — with `--link`: the stable symbolic link to the slave;
//! - `UNPLUG` — the pty was closed (`--unplug-after`);
//! - `STATS {json}` — last line, at exit (SIGINT, SIGTERM, or stdin closed with
//!   `--exit-on-stdin-close`): bus counters and injected faults.
//!
//! Standard error: diagnostics through `tracing` (filter `RUST_LOG`, default `info`).
//!
//! Time: each wheel's model advances by the hold time of each new set-point it takes (the
//! driver's simulation time), never by wall time ([`wheels::sim`]).
//!
//! Faults (all random draws from one ChaCha8 generator seeded by `--seed`, default 1):
//! - `--drop-rate P`: each reply is not sent with probability P;
//! - `--corrupt-rate P`: each reply sent gets one byte (uniform position, delimiters
//!   included) XORed with a uniform non-zero value, with probability P;
//! - `--delay-ms D`: every reply is sent D ms late (the bus is blocked meanwhile);
//! - `--stuck AXIS` (0/1/2 or x/y/z, repeatable): that wheel's rotor is seized;
//! - `--silent-after N`: once N bus ticks (distinct set-point `seq`s) are done, the wheels of
//!   `--silent-axis` (default: all) stop answering and stop taking set-points;
//! - `--unplug-after N --replug-after MS`: when tick N + 1 begins, the pty is closed (the link
//!   removed first; the driver sees a hang-up: `POLLHUP`, `read` → `EIO`), and MS ms later a
//!   new pty is opened (a new `/dev/pts/M`, the link re-pointed, a new `PTY` line). The
//!   wheels keep their state. The set-point that triggered the unplug is lost.
//!
//! Faults the driver asks for during a run, over the bus (SIM-FAULT, command 0x1E,
//! [`wheels::protocol::message::SimFault`]; the scripted `wheel_fault`s): a wheel's friction
//! factor, its rotor seized or freed, the wheel silent or answering again, each from its
//! next set-point on (counted as `sim_faults` in `STATS`; a silent wheel's unanswered
//! requests as `silent_requests`). The flags above are the bus faults fixed at start.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use wheels::protocol::Decoder;
use wheels::pty::Pty;
use wheels::sim::{SimConfig, SimCounters, WheelSim};

/// \[ns\] longest wait for bytes before looking at the clock, the stop flag and stdin again.
const POLL_NS: u64 = 50_000_000;

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

fn main() -> std::process::ExitCode {
    init_tracing();
    let args = Args::parse();
    match run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("wheel-sim: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

/// Diagnostics go to stderr through `tracing`, filtered by `RUST_LOG` (default `info`:
/// errors and warnings stay visible as before). Standard output keeps the event lines.
fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .without_time()
        .init();
}

/// Injected faults and bus errors seen, reported in the `STATS` line.
#[derive(Debug, Default, Serialize)]
struct Report {
    bus: SimCounters,
    bus_ticks: u64,
    replies_sent: u64,
    replies_dropped: u64,
    replies_corrupted: u64,
    replies_lost_queue_full: u64,
    silent_ignored: u64,
    rx_crc_errors: u64,
    rx_framing_errors: u64,
    unplugs: u64,
    replugs: u64,
}

fn announce(pty: &Pty) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "PTY {}", pty.slave_path().display())?;
    if let Some(l) = pty.link() {
        writeln!(out, "LINK {}", l.display())?;
    }
    out.flush()?;
    Ok(())
}

fn install_signals() {
    let handler: extern "C" fn(libc::c_int) = on_signal;
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores into an atomic (async-signal-safe); the sigaction is
        // fully initialised (zeroed, then the handler set).
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = handler as libc::sighandler_t;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

/// True when stdin has hung up (its writer is gone).
fn stdin_closed() -> bool {
    let mut p = libc::pollfd {
        fd: 0,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd, zero timeout.
    let rc = unsafe { libc::poll(&mut p, 1, 0) };
    if rc <= 0 {
        return false;
    }
    if p.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
        return true;
    }
    let mut b = [0u8; 64];
    // SAFETY: reading into a valid local buffer.
    let n = unsafe { libc::read(0, b.as_mut_ptr().cast(), b.len()) };
    n == 0
}

fn run(args: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.pty, "only --pty is implemented (give --pty)");
    for (name, p) in [
        ("--drop-rate", args.drop_rate),
        ("--corrupt-rate", args.corrupt_rate),
    ] {
        anyhow::ensure!((0.0..=1.0).contains(&p), "{name} {p} must be in [0, 1]");
    }
    anyhow::ensure!(
        args.unplug_after.is_none() || args.replug_after.is_some(),
        "--unplug-after needs --replug-after MS"
    );
    let cfg: SimConfig = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("{}", p.display()))?
        }
        None => SimConfig::default(),
    };
    let mut stuck = [false; 3];
    for &a in &args.stuck {
        stuck[a] = true;
    }
    let mut silent = [args.silent_axis.is_empty(); 3];
    for &a in &args.silent_axis {
        silent[a] = true;
    }
    let mut sim = WheelSim::new(cfg, stuck).context("wheel model")?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut report = Report::default();
    install_signals();

    let link = args.link.as_deref();
    let mut pty = Some(Pty::open(link).context("opening the pty")?);
    if let Some(p) = &pty {
        announce(p)?;
    }
    let mut replug_at: Option<Instant> = None;
    let mut unplugged_once = false;
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 512];

    while !STOP.load(Ordering::SeqCst) {
        if args.exit_on_stdin_close && stdin_closed() {
            break;
        }
        let Some(p) = pty.as_mut() else {
            let at = replug_at.unwrap_or_else(Instant::now);
            let now = Instant::now();
            if now >= at {
                let p = Pty::open(link).context("re-opening the pty")?;
                announce(&p)?;
                pty = Some(p);
                replug_at = None;
                report.replugs += 1;
                decoder.reset();
            } else {
                std::thread::sleep((at - now).min(Duration::from_nanos(POLL_NS)));
            }
            continue;
        };
        let n = p
            .read_timeout(&mut buf, POLL_NS)
            .context("reading the pty")?;
        let mut unplug = false;
        for &b in &buf[..n] {
            let frame = match decoder.push(b) {
                None => continue,
                Some(Err(wheels::protocol::FrameError::Crc { .. })) => {
                    report.rx_crc_errors += 1;
                    continue;
                }
                Some(Err(_)) => {
                    report.rx_framing_errors += 1;
                    continue;
                }
                Some(Ok(f)) => f,
            };
            let ticks = sim.note_bus_tick(&frame);
            if let Some(nu) = args.unplug_after {
                if !unplugged_once && ticks > nu {
                    unplugged_once = true;
                    unplug = true;
                    break;
                }
            }
            if let (Some(ns), Some(i)) = (args.silent_after, sim.wheel_of(frame.dest)) {
                if silent[i] && ticks > ns {
                    report.silent_ignored += 1;
                    continue;
                }
            }
            let Some((_, reply)) = sim.handle(&frame) else {
                continue;
            };
            if args.drop_rate > 0.0 && rng.gen_bool(args.drop_rate) {
                report.replies_dropped += 1;
                continue;
            }
            let mut enc = reply.encode();
            if args.corrupt_rate > 0.0 && rng.gen_bool(args.corrupt_rate) {
                let bytes = enc.as_bytes_mut();
                let k = rng.gen_range(0..bytes.len());
                bytes[k] ^= rng.gen_range(1..=255u8);
                report.replies_corrupted += 1;
            }
            if args.delay_ms > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(args.delay_ms / 1e3));
            }
            if p.write(enc.as_bytes()).context("writing the pty")? {
                report.replies_sent += 1;
            } else {
                report.replies_lost_queue_full += 1;
            }
        }
        if unplug {
            pty = None; // Drop: link removed, slave and master closed.
            report.unplugs += 1;
            println!("UNPLUG");
            std::io::stdout().flush()?;
            let ms = args.replug_after.unwrap_or(0.0);
            replug_at = Some(Instant::now() + Duration::from_secs_f64(ms / 1e3));
        }
    }
    report.bus = sim.counters();
    report.bus_ticks = sim.bus_ticks();
    println!("STATS {}", serde_json::to_string(&report)?);
    std::io::stdout().flush()?;
    Ok(())
}

/// Parses an axis: 0/1/2 or x/y/z.
fn parse_axis(s: &str) -> Result<usize, String> {
    match s {
        "0" | "x" | "X" => Ok(0),
        "1" | "y" | "Y" => Ok(1),
        "2" | "z" | "Z" => Ok(2),
        _ => Err(format!("axis `{s}`: expected 0, 1, 2 or x, y, z")),
    }
}

#[derive(Parser, Debug)]
#[command(
    name = "wheel-sim",
    about = "Three simulated HR16-class reaction wheels behind a pseudo-terminal (wheel protocol, fault injection)"
)]
struct Args {
    /// Serve on a new pseudo-terminal (prints `PTY /dev/pts/N` first).
    #[arg(long)]
    pty: bool,
    /// Keep a symbolic link at PATH pointing to the current slave (survives replugs).
    #[arg(long)]
    link: Option<PathBuf>,
    /// TOML file with the wheel parameters (`wheels::sim::SimConfig`: `[realistic]`, addresses, ...).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed of the fault-injection generator.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Probability of not sending a reply.
    #[arg(long, default_value_t = 0.0)]
    drop_rate: f64,
    /// Probability of flipping one byte of a reply.
    #[arg(long, default_value_t = 0.0)]
    corrupt_rate: f64,
    /// Delay of every reply (ms).
    #[arg(long, default_value_t = 0.0)]
    delay_ms: f64,
    /// Seize the rotor of this wheel (0/1/2 or x/y/z); repeatable.
    #[arg(long, value_parser = parse_axis)]
    stuck: Vec<usize>,
    /// Stop answering once N bus ticks are done.
    #[arg(long)]
    silent_after: Option<u64>,
    /// Wheel that goes silent (repeatable; default all).
    #[arg(long, value_parser = parse_axis)]
    silent_axis: Vec<usize>,
    /// Close the pty when bus tick N + 1 begins.
    #[arg(long)]
    unplug_after: Option<u64>,
    /// Re-open a pty this many ms after the unplug.
    #[arg(long)]
    replug_after: Option<f64>,
    /// Exit when stdin closes (tests pass a pipe so a dead parent does not leave the sim behind).
    #[arg(long)]
    exit_on_stdin_close: bool,
}
