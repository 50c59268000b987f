//! What the rig and `hil-link` (crate `services/link`, the only one with Zenoh) share about
//! a link to a target computer, written once: the endpoint rule, a free loopback port, and
//! `link-<role>.json`, which the bridge writes into the run folder and the rig reads back
//! for its report and `--json` (`remote_roles`, `link_latency_us`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Checks an endpoint as the link takes it: `tcp/HOST:PORT` (the build has Zenoh's TCP
/// transport only); the error is one line naming the value.
pub fn check_endpoint(e: &str) -> Result<(), String> {
    match e.strip_prefix("tcp/").and_then(|r| r.rsplit_once(':')) {
        Some((h, p)) if !h.is_empty() && p.parse::<u16>().is_ok() => Ok(()),
        _ => Err(format!(
            "endpoint `{e}`: expected tcp/HOST:PORT (e.g. tcp/192.0.2.7:7447); this build has the TCP transport only"
        )),
    }
}

/// A TCP port of 127.0.0.1 free at the time of the call (bound, then released for the
/// link to take).
pub fn free_port() -> std::io::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}

/// A latency summary \[µs\].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencyUs {
    /// Samples.
    pub count: u64,
    /// \[µs\] median.
    pub p50: f64,
    /// \[µs\] 99th percentile.
    pub p99: f64,
    /// \[µs\] largest.
    #[serde(default)]
    pub max: f64,
}

/// Payloads that came over the link and were not published, as a report gives them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RejectsReport {
    /// Wrong size for the key's wire struct.
    pub size: u64,
    /// Failed validation, per reason index (docs/wire.md §4).
    pub invalid: Vec<u64>,
}

/// `<run>/link-<role>.json`: the link of one remote role over the run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkReport {
    /// The remote role.
    pub role: String,
    /// The endpoint.
    pub endpoint: String,
    /// Rig → target \[µs\]: Zenoh put to arrival of the tick topics, measured on the
    /// target against the rig's stamp (meaningful where the two share a clock: one host).
    pub to_target: LatencyUs,
    /// Target → rig \[µs\], measured on the rig the same way.
    pub to_rig: LatencyUs,
    /// Round trip \[µs\] on the rig's clock alone: the put of the role's input of tick k to
    /// the arrival of its output of tick k, the target's compute included (valid across
    /// hosts without a common clock).
    #[serde(default)]
    pub round_trip: LatencyUs,
    /// Payloads rejected on the rig (from the target).
    pub rejected_here: RejectsReport,
    /// Payloads rejected on the target (from the rig).
    pub rejected_on_target: RejectsReport,
    /// The link was lost during the run.
    pub lost: bool,
}

impl LinkReport {
    /// Where it lies in the run folder.
    pub fn path(run_dir: &Path, role: ipc_types::Role) -> PathBuf {
        run_dir.join(format!("link-{}.json", role.slug()))
    }

    /// The report of `role` in `run_dir`, when the bridge wrote one.
    pub fn read(run_dir: &Path, role: ipc_types::Role) -> Option<Self> {
        serde_json::from_str(&std::fs::read_to_string(Self::path(run_dir, role)).ok()?).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_tcp_host_port_and_the_refusal_names_the_value() {
        assert_eq!(check_endpoint("tcp/127.0.0.1:7447"), Ok(()));
        assert_eq!(check_endpoint("tcp/[::1]:7447"), Ok(()));
        for bad in [
            "udp/1.2.3.4:7447",
            "tcp/:7447",
            "tcp/host",
            "tcp/host:99999",
            "",
        ] {
            let e = check_endpoint(bad).unwrap_err();
            assert!(
                e.contains(&format!("`{bad}`")) && e.contains("tcp/HOST:PORT"),
                "{e}"
            );
        }
    }

    #[test]
    fn a_link_report_reads_back_what_was_written_and_an_older_one_without_round_trip() {
        let dir = std::env::temp_dir().join(format!("hil-linkreport-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let r = LinkReport {
            role: "attitude".into(),
            endpoint: "tcp/127.0.0.1:1".into(),
            to_target: LatencyUs {
                count: 3,
                p50: 1.5,
                p99: 2.5,
                max: 3.0,
            },
            round_trip: LatencyUs {
                count: 3,
                p50: 10.0,
                p99: 20.0,
                max: 30.0,
            },
            ..LinkReport::default()
        };
        std::fs::write(
            LinkReport::path(&dir, ipc_types::Role::Attitude),
            serde_json::to_string(&r).expect("json"),
        )
        .expect("write");
        assert_eq!(LinkReport::read(&dir, ipc_types::Role::Attitude), Some(r));
        assert_eq!(LinkReport::read(&dir, ipc_types::Role::Guidance), None);
        let mut v = serde_json::to_value(LinkReport::default()).expect("json");
        v.as_object_mut().expect("object").remove("round_trip");
        let old: LinkReport = serde_json::from_value(v).expect("older report");
        assert_eq!(old.round_trip, LatencyUs::default());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
