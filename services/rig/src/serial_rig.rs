//! Hardware wheels in the rig (issue 7): for `[wheels] backend = "serial"`, `rig run` starts
//! the wheel side itself — `wheel-sim --pty`, three HR16-class wheels behind a
//! pseudo-terminal speaking the wheel protocol — and hands its device to the `wheels`
//! process (`--device`), which then runs the serial driver ([`wheels::driver::SerialWheels`])
//! instead of the emulator. With a real bus, leave the wheels out (`--external wheels`) and
//! start the printed `wheels` command by hand with `--device` (the adapter's device) and
//! `--baud` appended; the backend comes from the role file, not from a flag.
//!
//! Files in the run folder:
//!
//! | file | written by | content |
//! |---|---|---|
//! | `wheel-sim.toml` | rig | the simulated wheels (`[wheels.realistic]` and the bus addresses) |
//! | `wheels.tty` | wheel-sim | symbolic link to the current pty slave (survives a replug) |
//! | `wheels-serial.json` | wheels | the driver's counters and latencies ([`wheels::driver::SerialStats`]) |
//! | `wheel-sim-stats.json` | rig | the simulator's `STATS` line: bus counters, injected faults |

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use wheels::driver::SerialStats;
use wheels::sim::SimConfig;
use wheels::WheelsConfig;

/// File the `wheels` process writes its serial statistics to, in the run folder.
pub const SERIAL_STATS_FILE: &str = "wheels-serial.json";
/// Link to the simulator's pty slave, in the run folder.
pub const DEVICE_LINK: &str = "wheels.tty";
/// The simulator's statistics, in the run folder.
pub const SIM_STATS_FILE: &str = "wheel-sim-stats.json";

/// Longest wait for the simulator's `PTY`/`LINK` lines, and for its `STATS` line at the end.
const LINE_WAIT: Duration = Duration::from_secs(10);

/// A `wheel-sim --pty` started by the rig for one run.
pub struct WheelSimProcess {
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
    /// Device the driver opens: the stable link in the run folder.
    pub device: PathBuf,
    /// Slave announced first (`/dev/pts/N`).
    pub pty: PathBuf,
    run_dir: PathBuf,
}

impl WheelSimProcess {
    /// Writes `wheel-sim.toml` from the scenario's wheels and starts
    /// `wheel-sim --pty --link RUN_DIR/wheels.tty --config … --exit-on-stdin-close` plus the
    /// `[wheels.sim]` fault flags; returns once it has announced its pty.
    pub fn start(bin_dir: &Path, run_dir: &Path, cfg: &WheelsConfig) -> anyhow::Result<Self> {
        let bin = bin_dir.join("wheel-sim");
        if !bin.is_file() {
            bail!(
                "{}: not found (build it: cargo build --release -p wheels)",
                bin.display()
            );
        }
        let sim = SimConfig {
            realistic: cfg.realistic,
            addresses: cfg.serial.addresses,
            ..SimConfig::default()
        };
        let conf = run_dir.join("wheel-sim.toml");
        std::fs::write(&conf, toml::to_string(&sim)?)
            .with_context(|| conf.display().to_string())?;
        let link = run_dir.join(DEVICE_LINK);
        let mut child = Command::new(&bin)
            .arg("--pty")
            .arg("--link")
            .arg(&link)
            .arg("--config")
            .arg(&conf)
            .arg("--exit-on-stdin-close")
            .args(cfg.sim.args())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting {}", bin.display()))?;
        let out = child.stdout.take().context("wheel-sim stdout")?;
        let stdin = child.stdin.take();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut p = Self {
            child,
            stdin,
            lines,
            device: link,
            pty: PathBuf::new(),
            run_dir: run_dir.to_path_buf(),
        };
        let first = p.line_starting("PTY ")?;
        p.pty = PathBuf::from(first.trim_start_matches("PTY ").trim());
        p.line_starting("LINK ")?;
        Ok(p)
    }

    fn line_starting(&mut self, prefix: &str) -> anyhow::Result<String> {
        let end = Instant::now() + LINE_WAIT;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) if l.starts_with(prefix) => return Ok(l),
                Ok(_) => continue,
                Err(RecvTimeoutError::Timeout) => {
                    bail!("wheel-sim: no `{prefix}…` line within {LINE_WAIT:?}")
                }
                Err(RecvTimeoutError::Disconnected) => {
                    let status = self.child.wait().ok();
                    bail!("wheel-sim exited before its `{prefix}…` line ({status:?})")
                }
            }
        }
    }

    /// Closes the simulator's stdin (it exits and prints `STATS {json}`), waits for it and
    /// writes the statistics to `wheel-sim-stats.json`; returns them.
    pub fn stop(mut self) -> anyhow::Result<serde_json::Value> {
        drop(self.stdin.take());
        let line = self.line_starting("STATS ");
        let _ = self.child.wait();
        let line = line?;
        let v: serde_json::Value = serde_json::from_str(line.trim_start_matches("STATS "))
            .context("wheel-sim STATS line")?;
        let p = self.run_dir.join(SIM_STATS_FILE);
        std::fs::write(&p, serde_json::to_string_pretty(&v)?)
            .with_context(|| p.display().to_string())?;
        Ok(v)
    }
}

impl Drop for WheelSimProcess {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            drop(self.stdin.take());
            let end = Instant::now() + Duration::from_secs(2);
            while Instant::now() < end {
                if self.child.try_wait().ok().flatten().is_some() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The serial statistics the `wheels` process wrote into `run_dir` (None when it wrote
/// none: emulator backend, or it died first).
pub fn read_serial_stats(run_dir: &Path) -> anyhow::Result<Option<SerialStats>> {
    let p = run_dir.join(SERIAL_STATS_FILE);
    match std::fs::read_to_string(&p) {
        Ok(text) => Ok(Some(
            serde_json::from_str(&text).with_context(|| p.display().to_string())?,
        )),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| p.display().to_string()),
    }
}

/// Why a finished serial-wheel run is degraded: the bus was gone for some of its ticks (fewer
/// than `[wheels.serial] max_offline_ticks`, or the run would have ended as a fault,
/// [`wheels::driver::SerialWheels::bus_fault`]). Empty when nothing was lost.
pub fn degradations(stats: &SerialStats, cfg: &wheels::driver::SerialConfig) -> Vec<String> {
    let mut out = Vec::new();
    if stats.offline_ticks > 0 {
        out.push(format!(
            "serial bus offline for {} of {} ticks (tolerated: [wheels.serial] max_offline_ticks = {})",
            stats.offline_ticks, stats.ticks, cfg.max_offline_ticks
        ));
    }
    out
}

/// Marks the run folder's `result.json` as degraded: appends `"verdict": "degraded"` and
/// `"degraded": [reasons]` to the plant's object, its own fields kept byte for byte (a run
/// that is not degraded keeps the plant's file as written).
pub fn mark_degraded(run_dir: &Path, reasons: &[String]) -> anyhow::Result<()> {
    let p = run_dir.join("result.json");
    let text = std::fs::read_to_string(&p).with_context(|| p.display().to_string())?;
    let body = text
        .trim_end()
        .strip_suffix('}')
        .filter(|_| {
            serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(&text).is_ok()
        })
        .with_context(|| format!("{}: not a JSON object", p.display()))?;
    let marked = format!(
        "{},\n  \"verdict\": \"degraded\",\n  \"degraded\": {}\n}}",
        body.trim_end(),
        serde_json::to_string(reasons)?
    );
    std::fs::write(&p, marked).with_context(|| p.display().to_string())
}

/// The per-wheel fault transitions the `wheels` process recorded (`fault_events` of
/// `wheels-serial.json`: step, wheel, fault, on); empty when none or no file.
pub fn read_fault_events(run_dir: &Path) -> anyhow::Result<Vec<serde_json::Value>> {
    let p = run_dir.join(SERIAL_STATS_FILE);
    let text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| p.display().to_string()),
    };
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| p.display().to_string())?;
    Ok(v["fault_events"].as_array().cloned().unwrap_or_default())
}

/// The fields `rig run --json` adds for a serial-wheel run (issue 7): `wheel_backend`,
/// `serial_latency_us` {p50, p99} of one exchange, `crc_errors`, `timeouts`, and the rest of
/// the driver's counters under `serial`.
pub fn json_fields(stats: &SerialStats) -> serde_json::Map<String, serde_json::Value> {
    let mut m = serde_json::Map::new();
    m.insert("wheel_backend".into(), "serial".into());
    m.insert(
        "serial_latency_us".into(),
        serde_json::json!({"p50": stats.round_trip_us.p50, "p99": stats.round_trip_us.p99}),
    );
    m.insert("crc_errors".into(), stats.crc_errors.into());
    m.insert("timeouts".into(), stats.timeouts.into());
    m.insert(
        "serial".into(),
        serde_json::to_value(stats).unwrap_or(serde_json::Value::Null),
    );
    m
}
