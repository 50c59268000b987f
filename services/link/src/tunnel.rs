//! `hil-link tunnel-ping`: the round trip of a plant state through iceoryx2's own link
//! tunnel (`iox2-link-tunnel-zenoh`, crate `iceoryx2-integrations-zenoh-link-tunnel-cli`
//! 0.10), the yardstick that `rig bench-link` sets beside the rig's own Zenoh transport and
//! a plain Zenoh round trip.
//!
//! ```text
//! domain A (prefix hilta<pid>_)                      domain B (prefix hiltb<pid>_)
//! this process ── hil/probe/ping ──▶ tunnel A ══ zenoh tcp/127.0.0.1 ══ tunnel B ──▶ echo
//! this process ◀── hil/probe/pong ── tunnel A ══════════════════════════ tunnel B ◀── echo
//! ```
//!
//! Each direction is a publish-subscribe service carrying a `PlantState` (272 B) and an
//! event service of the same name that wakes its reader; the tunnel relays both. The
//! services have iceoryx2's default QoS (two publishers: the tunnel opens one on every
//! service it bridges, which the rig's own services, `max_publishers(1)`, do not allow).
//! Each tunnel reads its domain from `./config/iceoryx2.toml` in a folder of its own
//! (iceoryx2's default root and the domain's prefix; with the rig's root the round trip was
//! about six times longer, not yet understood) and runs with
//! `--poll 1 --reactive --listener <its outgoing event service>`, the settings that gave
//! the tunnel's lowest latency here (README, "A role on a target computer"). The tunnels and
//! the echo are killed at the end, and the shared-memory files they leave on both prefixes
//! are removed (`node::stale::remove_prefix_leftovers`).

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ipc, FileName, SemanticString, ServiceName};
use ipc_types::PlantState;

use crate::forward::Latency;
use crate::ping::PingResult;

/// Rig → target direction of the probe.
pub const PING_SERVICE: &str = "hil/probe/ping";
/// Target → rig direction of the probe.
pub const PONG_SERVICE: &str = "hil/probe/pong";
/// The tunnel's CLI, looked up on `PATH` (or `~/.cargo/bin`) unless `--tunnel` names it.
pub const TUNNEL_CLI: &str = "iox2-link-tunnel-zenoh";
/// How long discovery through the tunnel may take before the probe gives up.
const DISCOVERY: Duration = Duration::from_secs(30);

/// What `hil-link tunnel-ping` is told.
#[derive(Debug, Clone)]
pub struct TunnelArgs {
    /// The tunnel's CLI.
    pub tunnel: PathBuf,
    /// Measured round trips (a tenth more are run first as a warm-up).
    pub count: usize,
    /// \[ms\] the tunnels' polling period (`--poll`).
    pub poll_ms: u64,
}

/// The tunnel's CLI: `explicit`, else the first `iox2-link-tunnel-zenoh` on `PATH` or in
/// `~/.cargo/bin`.
pub fn find_tunnel(explicit: Option<&Path>) -> Option<PathBuf> {
    if let Some(p) = explicit {
        return p.is_file().then(|| p.to_path_buf());
    }
    let mut dirs: Vec<PathBuf> = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).collect())
        .unwrap_or_default();
    if let Some(home) = std::env::var_os("HOME") {
        dirs.push(Path::new(&home).join(".cargo/bin"));
    }
    dirs.into_iter()
        .map(|d| d.join(TUNNEL_CLI))
        .find(|p| p.is_file())
}

/// One direction's ports in a domain.
struct Ends {
    publisher: Publisher<ipc::Service, PlantState, ()>,
    notifier: Notifier<ipc::Service>,
    subscriber: Subscriber<ipc::Service, PlantState, ()>,
    listener: Listener<ipc::Service>,
}

fn node_on(prefix: &str) -> Result<Node<ipc::Service>, String> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| format!("prefix {prefix}: {e:?}"))?;
    NodeBuilder::new()
        .config(&config)
        .create::<ipc::Service>()
        .map_err(|e| format!("iceoryx2 node on {prefix}: {e:?}"))
}

fn service_name(s: &str) -> Result<ServiceName, String> {
    ServiceName::new(s).map_err(|e| format!("service name {s}: {e:?}"))
}

/// Publishes on `out`, reads `inp` (both with iceoryx2's default QoS).
fn ends(node: &Node<ipc::Service>, out: &str, inp: &str) -> Result<Ends, String> {
    let po = node
        .service_builder(&service_name(out)?)
        .publish_subscribe::<PlantState>()
        .open_or_create()
        .map_err(|x| format!("publish-subscribe {out}: {x:?}"))?;
    let pi = node
        .service_builder(&service_name(inp)?)
        .publish_subscribe::<PlantState>()
        .open_or_create()
        .map_err(|x| format!("publish-subscribe {inp}: {x:?}"))?;
    let eo = node
        .service_builder(&service_name(out)?)
        .event()
        .open_or_create()
        .map_err(|x| format!("event {out}: {x:?}"))?;
    let ei = node
        .service_builder(&service_name(inp)?)
        .event()
        .open_or_create()
        .map_err(|x| format!("event {inp}: {x:?}"))?;
    Ok(Ends {
        publisher: po
            .publisher_builder()
            .create()
            .map_err(|x| format!("publisher {out}: {x:?}"))?,
        notifier: eo
            .notifier_builder()
            .create()
            .map_err(|x| format!("notifier {out}: {x:?}"))?,
        subscriber: pi
            .subscriber_builder()
            .create()
            .map_err(|x| format!("subscriber {inp}: {x:?}"))?,
        listener: ei
            .listener_builder()
            .create()
            .map_err(|x| format!("listener {inp}: {x:?}"))?,
    })
}

impl Ends {
    fn send(&self, msg: &PlantState) -> Result<(), String> {
        self.publisher
            .send_copy(*msg)
            .map_err(|e| format!("send: {e:?}"))?;
        self.notifier
            .notify()
            .map_err(|e| format!("notify: {e:?}"))?;
        Ok(())
    }

    /// Waits up to `timeout` for a sample; returns the newest one that came.
    fn recv(&self, timeout: Duration) -> Result<Option<PlantState>, String> {
        let t0 = Instant::now();
        loop {
            let mut got = None;
            while let Some(s) = self
                .subscriber
                .receive()
                .map_err(|e| format!("receive: {e:?}"))?
            {
                got = Some(*s);
            }
            if got.is_some() {
                return Ok(got);
            }
            let left = timeout.saturating_sub(t0.elapsed());
            if left.is_zero() {
                return Ok(None);
            }
            self.listener
                .timed_wait(|_| {}, left.min(Duration::from_millis(50)))
                .map_err(|e| format!("listener: {e:?}"))?;
        }
    }
}

/// The echo in domain B (`hil-link tunnel-echo`, started by [`tunnel_ping`]): every ping
/// goes back as a pong, for `for_s` seconds.
pub fn echo(prefix: &str, for_s: f64) -> Result<(), String> {
    let node = node_on(prefix)?;
    let ends = ends(&node, PONG_SERVICE, PING_SERVICE)?;
    let until = Instant::now() + Duration::from_secs_f64(for_s);
    while Instant::now() < until {
        if let Some(m) = ends.recv(Duration::from_millis(100))? {
            ends.send(&m)?;
        }
    }
    Ok(())
}

/// A tunnel process, killed on drop.
struct Tunnel {
    child: Child,
}

impl Drop for Tunnel {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn spawn_tunnel(
    a: &TunnelArgs,
    dir: &Path,
    prefix: &str,
    zenoh: &str,
    wake_on: &str,
) -> Result<Tunnel, String> {
    fs::create_dir_all(dir.join("config")).map_err(|e| format!("{}: {e}", dir.display()))?;
    fs::write(
        dir.join("config/iceoryx2.toml"),
        format!("[global]\nprefix = \"{prefix}\"\n"),
    )
    .map_err(|e| format!("{}: {e}", dir.display()))?;
    fs::write(dir.join("zenoh.json5"), zenoh).map_err(|e| format!("{}: {e}", dir.display()))?;
    let log =
        fs::File::create(dir.join("tunnel.log")).map_err(|e| format!("{}: {e}", dir.display()))?;
    let child = Command::new(&a.tunnel)
        .current_dir(dir)
        .args(["--zenoh-config", "zenoh.json5", "--poll"])
        .arg(a.poll_ms.to_string())
        .args([
            "--reactive",
            "--listener",
            wake_on,
            "--allow",
            "hil/probe/*",
        ])
        .env("IOX2_LOG_LEVEL", "Warn")
        .stdin(Stdio::null())
        .stdout(log.try_clone().map_err(|e| e.to_string())?)
        .stderr(log)
        .spawn()
        .map_err(|e| format!("starting {}: {e}", a.tunnel.display()))?;
    Ok(Tunnel { child })
}

/// Zenoh's configuration of one tunnel: peer mode, no multicast scouting, and the endpoint.
fn zenoh_config(listen: bool, endpoint: &str) -> String {
    let side = if listen { "listen" } else { "connect" };
    format!(
        "{{ mode: \"peer\", scouting: {{ multicast: {{ enabled: false }} }}, {side}: {{ endpoints: [\"{endpoint}\"] }} }}\n"
    )
}

/// `count` round trips of a plant state, domain A → tunnel → domain B's echo → tunnel → A.
pub fn tunnel_ping(a: &TunnelArgs) -> Result<PingResult, String> {
    let pid = std::process::id();
    let root = std::env::temp_dir().join(format!("hil-tunnel-{pid}"));
    let (pa, pb) = (format!("hilta{pid}_"), format!("hiltb{pid}_"));
    let port = crate::free_port().map_err(|e| format!("a free port: {e}"))?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let result = (|| {
        let _ta = spawn_tunnel(
            a,
            &root.join("a"),
            &pa,
            &zenoh_config(true, &endpoint),
            PING_SERVICE,
        )?;
        let _tb = spawn_tunnel(
            a,
            &root.join("b"),
            &pb,
            &zenoh_config(false, &endpoint),
            PONG_SERVICE,
        )?;
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        let mut echo = Command::new(exe)
            .args(["tunnel-echo", "--prefix", &pb, "--for-s", "300"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| format!("starting hil-link tunnel-echo: {e}"))?;
        let r = measure(a, &pa);
        let _ = echo.kill();
        let _ = echo.wait();
        r
    })();
    // The tunnels are killed by now (dropped above); their nodes, the echo's and this
    // process's ports are dead or gone.
    for p in [&pa, &pb] {
        let _ = node::stale::remove_prefix_leftovers(p);
    }
    let _ = fs::remove_dir_all(&root);
    result
}

fn measure(a: &TunnelArgs, prefix: &str) -> Result<PingResult, String> {
    let node = node_on(prefix)?;
    let ends = ends(&node, PING_SERVICE, PONG_SERVICE)?;
    let mut msg = PlantState::example();
    // Discovery: the tunnels find each other's services and open their ports; a ping
    // before that is lost (history 0), so it is sent again until one comes back.
    let t0 = Instant::now();
    loop {
        msg.header.tick = u64::MAX;
        ends.send(&msg)?;
        if ends.recv(Duration::from_millis(200))?.is_some() {
            break;
        }
        if t0.elapsed() > DISCOVERY {
            return Err(format!(
                "no pong through the tunnel within {} s (see its log in {})",
                DISCOVERY.as_secs(),
                std::env::temp_dir().display()
            ));
        }
    }
    while ends.recv(Duration::from_millis(50))?.is_some() {}
    let warm = a.count / 10;
    let mut lat = Latency::default();
    for i in 0..(a.count + warm) as u64 {
        msg.header.tick = i;
        let t = Instant::now();
        ends.send(&msg)?;
        // The pong of this ping (a late one of an earlier ping is passed over).
        loop {
            let got = ends
                .recv(Duration::from_secs(5))?
                .ok_or("a round trip through the tunnel took more than 5 s")?;
            if got.header.tick == i {
                break;
            }
        }
        if i >= warm as u64 {
            lat.record(t.elapsed().as_nanos() as u64);
        }
    }
    Ok(PingResult {
        size: size_of::<PlantState>(),
        count: a.count,
        rtt_us: lat.summary(),
    })
}
