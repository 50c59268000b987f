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

/// The session the rig side hands the target: run id, hash of the rig's role file, and the
/// role file itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionInfo {
    /// The run id every Start of the run carries.
    pub run_id: u64,
    /// FNV-1a 64 of `roles_toml` (`RunControl::scenario_hash`).
    pub roles_hash: u64,
    /// The bytes of the rig's `roles.toml`.
    pub roles_toml: Vec<u8>,
}

impl SessionInfo {
    /// `run_id`, `roles_hash` (8 bytes little endian each), then the file.
    pub fn encode(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(16 + self.roles_toml.len());
        v.extend_from_slice(&self.run_id.to_le_bytes());
        v.extend_from_slice(&self.roles_hash.to_le_bytes());
        v.extend_from_slice(&self.roles_toml);
        v
    }

    /// The inverse of [`Self::encode`]; refuses a short payload and a file whose hash is not
    /// the one announced.
    pub fn decode(bytes: &[u8]) -> Result<Self, String> {
        if bytes.len() < 16 {
            return Err(format!(
                "session reply of {} bytes, at least 16 expected",
                bytes.len()
            ));
        }
        let u = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
        let s = Self {
            run_id: u(0),
            roles_hash: u(8),
            roles_toml: bytes[16..].to_vec(),
        };
        let h = node::config::role_file_hash(&s.roles_toml);
        if h != s.roles_hash {
            return Err(format!(
                "role file damaged on the way: hash {h:016x}, announced {:016x}",
                s.roles_hash
            ));
        }
        Ok(s)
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
        };
        let bytes = s.encode();
        assert_eq!(SessionInfo::decode(&bytes), Ok(s));
        let mut bad = bytes.clone();
        *bad.last_mut().expect("bytes") ^= 1;
        assert!(SessionInfo::decode(&bad).unwrap_err().contains("damaged"));
        assert!(SessionInfo::decode(&bytes[..10]).is_err());
    }
}
