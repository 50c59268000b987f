//! `hil-link ping`: a plain Zenoh round trip of a payload of the link's size, the yardstick
//! of issue 14's target (a lockstep tick with the attitude remote costs at most 1.3 × this
//! round trip plus the all-local tick). It starts `hil-link echo` as a second process that
//! listens on 127.0.0.1 (or joins `--connect`), connects to it, and times `count` round
//! trips: a put from here, a put back from the echo's subscriber callback, a blocking
//! receive here.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;
use zenoh::Wait;

use crate::forward::{publisher, Latency, LatencyUs};
use crate::zsession::{self, Endpoint};

/// The ping's key (the echo answers on [`PONG`]).
pub const PING: &str = "hil/link/ping";
/// The echo's key.
pub const PONG: &str = "hil/link/pong";

/// What `hil-link ping --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct PingResult {
    /// \[B\] payload.
    pub size: usize,
    /// Round trips timed (after the warm-up).
    pub count: usize,
    /// Round-trip time \[µs\].
    pub rtt_us: LatencyUs,
}

/// Runs the echo side until killed (or `for_s` seconds pass).
pub fn echo(endpoint: &Endpoint, for_s: f64) -> Result<(), String> {
    let z = zsession::open(endpoint)?;
    let back = publisher(&z, PONG.to_string())?;
    let _sub = z
        .declare_subscriber(PING)
        .callback(move |s| {
            let _ = back.put(s.payload().clone()).wait();
        })
        .wait()
        .map_err(|e| format!("zenoh subscriber {PING}: {e}"))?;
    std::thread::sleep(Duration::from_secs_f64(for_s));
    Ok(())
}

/// Times `count` round trips of `size` bytes against an echo process it starts itself
/// (listening on a free port of 127.0.0.1).
pub fn ping(size: usize, count: usize) -> Result<PingResult, String> {
    let port = crate::free_port().map_err(|e| format!("a free port: {e}"))?;
    let listen = format!("tcp/127.0.0.1:{port}");
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut child = Command::new(exe)
        .args(["echo", "--listen", &listen, "--for-s", "120"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| format!("starting hil-link echo: {e}"))?;
    let r = ping_against(&Endpoint::Connect(listen), size, count);
    let _ = child.kill();
    let _ = child.wait();
    r
}

fn ping_against(endpoint: &Endpoint, size: usize, count: usize) -> Result<PingResult, String> {
    let z = zsession::open(endpoint)?;
    let out = publisher(&z, PING.to_string())?;
    let sub = z
        .declare_subscriber(PONG)
        .wait()
        .map_err(|e| format!("zenoh subscriber {PONG}: {e}"))?;
    let payload = vec![0x5au8; size];
    // Until the echo answers (its session and subscriber are up).
    let t0 = Instant::now();
    loop {
        out.put(payload.clone()).wait().map_err(|e| e.to_string())?;
        if sub
            .recv_timeout(Duration::from_millis(100))
            .map_err(|e| e.to_string())?
            .is_some()
        {
            break;
        }
        if t0.elapsed() > Duration::from_secs(20) {
            return Err("the echo did not answer within 20 s".into());
        }
    }
    while sub.try_recv().map_err(|e| e.to_string())?.is_some() {}
    let warm = count / 10;
    let mut lat = Latency::default();
    for i in 0..count + warm {
        let t = Instant::now();
        out.put(payload.clone()).wait().map_err(|e| e.to_string())?;
        let s = sub
            .recv_timeout(Duration::from_secs(5))
            .map_err(|e| e.to_string())?
            .ok_or("a round trip took more than 5 s")?;
        let dt = t.elapsed();
        if s.payload().len() != size {
            return Err(format!("echo of {} bytes, sent {size}", s.payload().len()));
        }
        if i >= warm {
            lat.record(dt.as_nanos() as u64);
        }
    }
    Ok(PingResult {
        size,
        count,
        rtt_us: lat.summary(),
    })
}
