//! The Zenoh session of either side: peer mode, one TCP endpoint to listen on or to connect
//! to, no scouting (the two sides find each other only through the endpoint given), a short
//! link lease (a silent link is noticed in [`LEASE_MS`]).

use std::time::Duration;

use zenoh::{Config, Session, Wait};

/// \[ms\] the Zenoh link lease: a peer that sends nothing (not even its keep-alives, four
/// per lease) for this long is taken as gone, and its liveliness tokens are removed. Zenoh's
/// default is 10 s; the rig's input deadline defaults to 1 s.
pub const LEASE_MS: u64 = 1000;

/// An endpoint and what to do with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// Listen on it (`tcp/0.0.0.0:7447`, `tcp/127.0.0.1:0`).
    Listen(String),
    /// Connect to it (`tcp/HOST:7447`); retried until the other side is there.
    Connect(String),
}

impl Endpoint {
    /// From `--listen` / `--connect` (exactly one of them).
    pub fn from_flags(listen: Option<&str>, connect: Option<&str>) -> Result<Self, String> {
        match (listen, connect) {
            (Some(l), None) => Ok(Self::Listen(check(l)?)),
            (None, Some(c)) => Ok(Self::Connect(check(c)?)),
            (Some(_), Some(_)) => Err("give --listen or --connect, not both".into()),
            (None, None) => Err("give --listen ENDPOINT or --connect ENDPOINT".into()),
        }
    }

    /// The endpoint string.
    pub fn as_str(&self) -> &str {
        match self {
            Self::Listen(e) | Self::Connect(e) => e,
        }
    }

    /// The command-line flags that give this endpoint (`--listen E` / `--connect E`).
    pub fn to_args(&self) -> [String; 2] {
        match self {
            Self::Listen(e) => ["--listen".into(), e.clone()],
            Self::Connect(e) => ["--connect".into(), e.clone()],
        }
    }
}

/// Refuses anything but a TCP endpoint `tcp/HOST:PORT` (the only transport this build has;
/// the rule is `node::link::check_endpoint`, which the rig applies to its flags too).
pub fn check(e: &str) -> Result<String, String> {
    node::link::check_endpoint(e).map(|()| e.to_string())
}

/// The session's configuration for `endpoint`.
pub fn config(endpoint: &Endpoint) -> Result<Config, String> {
    let mut c = Config::default();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| format!("zenoh configuration {key} = {value}: {e}"))
    };
    set("mode", "\"peer\"".into())?;
    set("scouting/multicast/enabled", "false".into())?;
    set("transport/link/tx/lease", LEASE_MS.to_string())?;
    set("transport/link/tx/keep_alive", "4".into())?;
    let list = format!("[\"{}\"]", endpoint.as_str());
    match endpoint {
        Endpoint::Listen(_) => set("listen/endpoints", list)?,
        Endpoint::Connect(_) => {
            set("connect/endpoints", list)?;
            // Keep trying in the background: the other side may start later.
            set("connect/timeout_ms", "-1".into())?;
            set("connect/exit_on_failure", "false".into())?;
        }
    }
    Ok(c)
}

/// Opens the session (for a listener: the port is bound when this returns).
pub fn open(endpoint: &Endpoint) -> Result<Session, String> {
    let c = config(endpoint)?;
    zenoh::open(c)
        .wait()
        .map_err(|e| format!("zenoh session on {}: {e}", endpoint.as_str()))
}

/// A reply to a query: its key and payload, or the error the answering side gave.
pub type Reply = Result<(String, Vec<u8>), String>;

/// Waits up to `timeout` for a reply on `selector` (sent with `payload`); `Ok(None)` when
/// nobody answered in time. Each try waits at most `per_try`.
pub fn query_until(
    session: &Session,
    selector: &str,
    payload: &[u8],
    timeout: Duration,
    per_try: Duration,
) -> Result<Option<Reply>, String> {
    let t0 = std::time::Instant::now();
    while t0.elapsed() < timeout {
        let replies = session
            .get(selector)
            .payload(payload)
            .timeout(per_try)
            .wait()
            .map_err(|e| format!("zenoh query {selector}: {e}"))?;
        let tried = std::time::Instant::now();
        if let Ok(reply) = replies.recv() {
            return Ok(Some(match reply.result() {
                Ok(sample) => Ok((
                    sample.key_expr().as_str().to_string(),
                    sample.payload().to_bytes().into_owned(),
                )),
                Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
            }));
        }
        // No answer yet (the other side is not there): try again, not faster than per_try.
        if let Some(rest) = per_try.checked_sub(tried.elapsed()) {
            std::thread::sleep(rest.min(Duration::from_millis(200)));
        }
    }
    Ok(None)
}
