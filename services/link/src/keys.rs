//! Zenoh key expressions of the link and which topics each role's link carries.
//!
//! Every key starts with the schema attribute `hil/v1/<schema hash as 16 hex digits>`
//! ([`ipc_types::SCHEMA_ATTRIBUTE`], docs/wire.md §5), so builds of different contracts never
//! exchange a payload by accident; the session handshake ([`session_query`]) names both
//! hashes when they differ.
//!
//! | key | payload | from → to |
//! |---|---|---|
//! | `hil/v1/<h>/plant/state`, `…/guidance/command`, `…/attitude/torque_cmd`, `…/wheels/telemetry` | the raw wire struct (docs/wire.md §3) | the side of its publisher → the other |
//! | `hil/v1/<h>/<role>/heartbeat` | `Heartbeat` | target → rig |
//! | `hil/v1/<h>/rig/control` | `RunControl` | rig → target (repeated every 100 ms: the link's history) |
//! | `hil/v1/<h>/link/session/<role>` | queryable of the rig side: run id, role-file hash, `roles.toml` | target asks, rig answers |
//! | `hil/v1/<h>/link/stats/<role>` | JSON of the target's latency histogram (rig → target direction) | target → rig, every second and at the end |
//! | `hil/v1/<h>/link/fault/<role>` | the target role's fault line (UTF-8) | target → rig |
//! | `hil/v1/<h>/link/alive/rig/<role>`, `…/alive/target/<role>` | liveliness tokens | each side's presence |
//!
//! Every put of a tick topic carries an attachment: the sender's `CLOCK_MONOTONIC` ns at the
//! put, 8 bytes little endian (the receiver's latency histogram; one-way figures are
//! meaningful when both sides share the clock, as with `--remote-loopback`).

use ipc_types::{Role, Topic, SCHEMA_ATTRIBUTE};

/// The Zenoh key of `topic`: `hil/v1/<hash>/<service name without "hil/">`.
pub fn topic_key(topic: Topic) -> String {
    topic_key_with(SCHEMA_ATTRIBUTE, topic)
}

/// [`topic_key`] under another schema attribute (tests, and the refusal message).
pub fn topic_key_with(schema: &str, topic: Topic) -> String {
    let name = topic.service_name();
    format!("{schema}/{}", name.strip_prefix("hil/").unwrap_or(name))
}

/// `hil/v1/<hash>/link/<what>/<role>`.
pub fn link_key(what: &str, role: Role) -> String {
    link_key_with(SCHEMA_ATTRIBUTE, what, role)
}

/// [`link_key`] under the schema attribute `schema`.
pub fn link_key_with(schema: &str, what: &str, role: Role) -> String {
    format!("{schema}/link/{what}/{}", role.slug())
}

/// What the target asks for its session: any schema (`*`), so that a target of another
/// contract still finds the rig and both sides can name both hashes.
pub fn session_query(role: Role) -> String {
    format!("hil/v1/*/link/session/{}", role.slug())
}

/// The schema attribute (`hil/v1/<hash>`) at the head of `key`, if it has one.
pub fn schema_of_key(key: &str) -> Option<&str> {
    let end = key.match_indices('/').nth(2).map_or(key.len(), |(i, _)| i);
    let head = &key[..end];
    (head.split('/').count() == 3).then_some(head)
}

/// The topics a role reads (besides run control) and writes (besides its heartbeat), as the
/// role runtime opens them (docs/wire.md §1; `node::role::Role::INPUT_TOPIC` and its
/// command use).
pub fn inputs(role: Role) -> &'static [Topic] {
    match role {
        Role::Plant => &[Topic::WheelTelemetry, Topic::GuidanceCommand],
        Role::Guidance => &[Topic::PlantState],
        Role::Attitude => &[Topic::PlantState, Topic::GuidanceCommand],
        Role::Wheels => &[Topic::TorqueCommand, Topic::GuidanceCommand],
        Role::Rig => &[],
    }
}

/// The topic a role publishes every tick or every guidance interval.
pub fn output(role: Role) -> Option<Topic> {
    match role {
        Role::Plant => Some(Topic::PlantState),
        Role::Guidance => Some(Topic::GuidanceCommand),
        Role::Attitude => Some(Topic::TorqueCommand),
        Role::Wheels => Some(Topic::WheelTelemetry),
        Role::Rig => None,
    }
}

/// The roles this build can put on a target computer.
pub const REMOTE_ROLES: [Role; 2] = [Role::Guidance, Role::Attitude];

/// The files of the run folder a role appends to (its part of the records), carried to the
/// target with the session (as the rig created them: the header) and back at the role's end.
pub fn run_files(role: Role) -> &'static [&'static str] {
    match role {
        Role::Guidance => &["guidance.csv"],
        _ => &[],
    }
}

/// The files the role writes into the run folder that go back to the rig at its end: its
/// part of the records ([`run_files`]) and, in a real-time run, its timing report and
/// interval log (`node::realtime`), which the rig's report and `rig soak` read.
pub fn result_files(role: Role) -> Vec<String> {
    let mut v: Vec<String> = run_files(role).iter().map(|s| s.to_string()).collect();
    v.push(node::realtime::timing_file_name(role));
    v.push(node::realtime::hlog_file_name(role));
    v
}

/// The session the rig side hands the target: run id, hash of the rig's role file, the role
/// file itself, and the run-folder files of the role ([`run_files`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionInfo {
    /// The run id every Start of the run carries.
    pub run_id: u64,
    /// FNV-1a 64 of `roles_toml` (`RunControl::scenario_hash`).
    pub roles_hash: u64,
    /// The bytes of the rig's `roles.toml`.
    pub roles_toml: Vec<u8>,
    /// `(file name, content)` of the role's run-folder files.
    pub files: Vec<(String, Vec<u8>)>,
}

/// `name` and `bytes` as one payload: the name's length (u32 little endian), the name, the
/// bytes (the files of [`run_files`] going back to the rig).
pub fn encode_file(name: &str, bytes: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(4 + name.len() + bytes.len());
    v.extend_from_slice(&(name.len() as u32).to_le_bytes());
    v.extend_from_slice(name.as_bytes());
    v.extend_from_slice(bytes);
    v
}

/// The inverse of [`encode_file`]; refuses a name with a path separator.
pub fn decode_file(b: &[u8]) -> Result<(String, Vec<u8>), String> {
    let n = b
        .get(..4)
        .map(|x| u32::from_le_bytes(x.try_into().expect("4 bytes")) as usize)
        .ok_or("file payload of less than 4 bytes")?;
    let name = b
        .get(4..4 + n)
        .ok_or("file payload shorter than its name")?;
    let name = std::str::from_utf8(name).map_err(|e| format!("file name: {e}"))?;
    if name.is_empty() || name.contains('/') || name.starts_with('.') {
        return Err(format!("file name `{name}` refused"));
    }
    Ok((name.to_string(), b[4 + n..].to_vec()))
}

impl SessionInfo {
    /// `run_id`, `roles_hash`, the file's length (8 bytes little endian each), the file,
    /// then each run-folder file as its length (u64) and [`encode_file`].
    pub fn encode(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(24 + self.roles_toml.len());
        v.extend_from_slice(&self.run_id.to_le_bytes());
        v.extend_from_slice(&self.roles_hash.to_le_bytes());
        v.extend_from_slice(&(self.roles_toml.len() as u64).to_le_bytes());
        v.extend_from_slice(&self.roles_toml);
        for (name, bytes) in &self.files {
            let f = encode_file(name, bytes);
            v.extend_from_slice(&(f.len() as u64).to_le_bytes());
            v.extend_from_slice(&f);
        }
        v
    }

    /// The inverse of [`Self::encode`]; refuses a short payload and a file whose hash is not
    /// the one announced.
    pub fn decode(bytes: &[u8]) -> Result<Self, String> {
        let u = |i: usize| -> Result<u64, String> {
            bytes
                .get(i..i + 8)
                .map(|x| u64::from_le_bytes(x.try_into().expect("8 bytes")))
                .ok_or_else(|| format!("session reply of {} bytes: truncated", bytes.len()))
        };
        let (run_id, roles_hash, len) = (u(0)?, u(8)?, u(16)? as usize);
        let roles_toml = bytes
            .get(24..24 + len)
            .ok_or("session reply shorter than its role file")?
            .to_vec();
        let h = node::config::role_file_hash(&roles_toml);
        if h != roles_hash {
            return Err(format!(
                "role file damaged on the way: hash {h:016x}, announced {roles_hash:016x}"
            ));
        }
        let mut files = Vec::new();
        let mut at = 24 + len;
        while at < bytes.len() {
            let n = u(at)? as usize;
            let f = bytes
                .get(at + 8..at + 8 + n)
                .ok_or("session reply shorter than a file")?;
            files.push(decode_file(f)?);
            at += 8 + n;
        }
        Ok(Self {
            run_id,
            roles_hash,
            roles_toml,
            files,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_carry_the_schema_attribute_and_the_topic() {
        let k = topic_key(Topic::PlantState);
        assert_eq!(k, format!("{SCHEMA_ATTRIBUTE}/plant/state"));
        assert_eq!(k.len(), 23 + "/plant/state".len());
        assert_eq!(
            topic_key(Topic::Heartbeat(Role::Attitude)),
            format!("{SCHEMA_ATTRIBUTE}/attitude/heartbeat")
        );
        assert_eq!(
            topic_key_with("hil/v1/0000000000000000", Topic::RunControl),
            "hil/v1/0000000000000000/rig/control"
        );
        assert_eq!(schema_of_key(&k), Some(SCHEMA_ATTRIBUTE));
        assert_eq!(
            schema_of_key("hil/v1/00000000000000ff/link/session/attitude"),
            Some("hil/v1/00000000000000ff")
        );
        assert_eq!(schema_of_key("hil"), None);
    }

    #[test]
    fn the_session_round_trips_and_a_damaged_file_is_refused() {
        let toml = b"[run]\ncontrol_period_s = 1.0\n".to_vec();
        let s = SessionInfo {
            run_id: 42,
            roles_hash: node::config::role_file_hash(&toml),
            roles_toml: toml,
            files: vec![("guidance.csv".into(), b"t_s,j\n".to_vec())],
        };
        let bytes = s.encode();
        assert_eq!(SessionInfo::decode(&bytes), Ok(s));
        let mut bad = bytes.clone();
        bad[30] ^= 1; // inside the role file
        assert!(SessionInfo::decode(&bad).unwrap_err().contains("damaged"));
        assert!(SessionInfo::decode(&bytes[..10]).is_err());
        assert!(SessionInfo::decode(&bytes[..bytes.len() - 1]).is_err());
        assert!(decode_file(&encode_file("../x", b"")).is_err());
        assert_eq!(
            decode_file(&encode_file("guidance.csv", b"a")),
            Ok(("guidance.csv".into(), b"a".to_vec()))
        );
    }
}
