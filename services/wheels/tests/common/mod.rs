//! Shared helpers of the pty tests: start `wheel-sim`, read its event lines, stop it and read
//! its `STATS`, a watchdog against deadlocks (never a maximum-runtime assertion), and the
//! in-process reference fed what the wire carries.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::Duration;

use wheels::protocol::message::{from_fixed, to_fixed, TORQUE_UNITS_PER_NM};

/// Longest a test may hang before the watchdog aborts the process (deadlock guard only).
pub const WATCHDOG: Duration = Duration::from_secs(300);
/// Longest wait for one line of the simulator (deadlock guard only).
pub const LINE_WAIT: Duration = Duration::from_secs(60);

/// Aborts the whole test process if not dropped within `WATCHDOG`.
pub struct Watchdog(Option<Sender<()>>);

impl Watchdog {
    pub fn new(name: &'static str) -> Self {
        let (tx, rx) = mpsc::channel::<()>();
        std::thread::spawn(move || {
            if let Err(RecvTimeoutError::Timeout) = rx.recv_timeout(WATCHDOG) {
                eprintln!("watchdog: test `{name}` hung for {WATCHDOG:?}; aborting");
                std::process::abort();
            }
        });
        Self(Some(tx))
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        if let Some(tx) = self.0.take() {
            let _ = tx.send(());
        }
    }
}

/// A running `wheel-sim`.
pub struct Sim {
    child: Child,
    lines: Receiver<String>,
    /// Slave device announced first.
    pub pty: PathBuf,
    /// Stable link, when asked for.
    pub link: Option<PathBuf>,
}

impl Sim {
    /// Starts `wheel-sim --pty --exit-on-stdin-close ARGS` and reads its `PTY` (and `LINK`)
    /// line.
    pub fn start(args: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_wheel-sim"))
            .arg("--pty")
            .arg("--exit-on-stdin-close")
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn wheel-sim");
        let out = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut sim = Sim {
            child,
            lines: rx,
            pty: PathBuf::new(),
            link: None,
        };
        let first = sim.next_line();
        sim.pty = PathBuf::from(first.strip_prefix("PTY ").expect("first line is PTY"));
        if args.contains(&"--link") {
            let l = sim.next_line();
            sim.link = Some(PathBuf::from(l.strip_prefix("LINK ").expect("LINK line")));
        }
        sim
    }

    /// The next event line (panics after `LINE_WAIT`).
    pub fn next_line(&mut self) -> String {
        self.lines
            .recv_timeout(LINE_WAIT)
            .expect("wheel-sim line within LINE_WAIT")
    }

    /// An event line if one is there now.
    pub fn try_line(&mut self) -> Option<String> {
        self.lines.try_recv().ok()
    }

    /// The path a driver should open: the link if any, else the pty.
    pub fn device(&self) -> PathBuf {
        self.link.clone().unwrap_or_else(|| self.pty.clone())
    }

    /// SIGTERM, then the `STATS` JSON.
    pub fn stop(mut self) -> serde_json::Value {
        // SAFETY: signalling our own child by its pid.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        loop {
            let l = self.next_line();
            if let Some(j) = l.strip_prefix("STATS ") {
                let v = serde_json::from_str(j).expect("STATS json");
                let _ = self.child.wait();
                return v;
            }
        }
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The body-torque request as the wheel receives it: `u = −M` rounded to the wire's 1e-7 N m,
/// back to a body torque. Feeding this to the in-process model reproduces the simulator
/// bit for bit.
pub fn wire_request(m_b_nm: [f64; 3]) -> [f64; 3] {
    m_b_nm.map(|m| -from_fixed(to_fixed(-m, TORQUE_UNITS_PER_NM), TORQUE_UNITS_PER_NM))
}

/// A deterministic request sequence (N m, body axes) at tick `k` of period `dt_s`: sinusoids
/// above the 0.2 N m clip on x, through zero on y, a slow ramp with a deadband visit on z.
pub fn request(k: u64, dt_s: f64) -> [f64; 3] {
    let t = k as f64 * dt_s;
    [
        0.25 * (std::f64::consts::TAU * t / 7.0).sin(),
        0.05 * (std::f64::consts::TAU * t / 3.0).cos() + 0.01,
        if k % 50 < 5 {
            3e-6
        } else {
            0.02 * (t / 10.0) - 0.05
        },
    ]
}
