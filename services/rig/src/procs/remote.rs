//! Remote roles (`rig run --remote ROLE`): a role on a target computer, joined over Zenoh by
//! `hil-link` (crate `services/link`, the only one that depends on zenoh; the rig starts it
//! as a process). In place of the role the rig starts `hil-link bridge` with the role's node
//! arguments: it creates the role's node in the rig's prefix, relays the role's inputs and
//! run control to the target and its output and heartbeats back, so the rest of the rig
//! (Start, supervision, faults, Stop) treats it as the role. With `--remote-loopback` the
//! rig also starts the target side, `hil-link serve`, as a separate process with an
//! iceoryx2 prefix of its own, joined over 127.0.0.1 on a free port.

use std::path::Path;

use anyhow::Context;
use ipc_types::Role;

use super::args::parse_role;

/// The link's binary, next to the rig's.
pub const LINK_BINARY: &str = "hil-link";
/// The roles that can be remote in this build.
pub const REMOTE_ROLES: [Role; 2] = [Role::Guidance, Role::Attitude];

/// `rig run` options of remote roles.
#[derive(clap::Args, Debug, Clone, Default, PartialEq)]
pub struct RemoteArgs {
    /// Roles on a target computer over Zenoh (`guidance`, `attitude`; comma-separate): the
    /// rig runs the others and, in place of each, a `hil-link` bridge. On the target:
    /// `hil-link serve --role ROLE --connect tcp/<rig host>:7447`.
    #[arg(long, value_delimiter = ',', value_parser = parse_role)]
    pub remote: Vec<Role>,
    /// The rig side listens for the target here (default `tcp/0.0.0.0:7447`).
    #[arg(long, conflicts_with = "connect")]
    pub listen: Option<String>,
    /// The rig side connects to a target listening here (`hil-link serve --listen ...`).
    #[arg(long)]
    pub connect: Option<String>,
    /// Start the target side too, as a separate process with its own iceoryx2 prefix, joined
    /// over 127.0.0.1 on a free port (one command for tests, CI and a first try).
    #[arg(long)]
    pub remote_loopback: bool,
}

/// Where one remote role's link runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct RemoteLink {
    /// `--listen E` or `--connect E` for the bridge.
    pub(super) bridge_endpoint: [String; 2],
    /// With `--remote-loopback`: the target side's endpoint flags.
    pub(super) loopback: Option<[String; 2]>,
}

impl RemoteArgs {
    /// Refuses what cannot work, in one line naming the flag.
    pub(super) fn check(&self, external: &[Role]) -> Result<(), String> {
        if self.remote.is_empty() {
            if self.listen.is_some() || self.connect.is_some() || self.remote_loopback {
                return Err("--listen, --connect and --remote-loopback need --remote ROLE".into());
            }
            return Ok(());
        }
        for r in &self.remote {
            if !REMOTE_ROLES.contains(r) {
                return Err(format!(
                    "--remote {}: only guidance and attitude can run on a target in this build",
                    r.slug()
                ));
            }
            if external.contains(r) {
                return Err(format!(
                    "--remote {0} and --external {0}: choose one",
                    r.slug()
                ));
            }
        }
        if self.remote.len() > 1 && !self.remote_loopback {
            return Err(
                "--remote with several roles: only with --remote-loopback in this build (one endpoint per remote role)"
                    .into(),
            );
        }
        if self.remote_loopback && (self.listen.is_some() || self.connect.is_some()) {
            return Err("--remote-loopback picks its own endpoint: drop --listen/--connect".into());
        }
        for e in self.listen.iter().chain(&self.connect) {
            node::link::check_endpoint(e)?;
        }
        Ok(())
    }

    /// The link of `role` (`None`: not remote).
    pub(super) fn link_of(&self, role: Role) -> anyhow::Result<Option<RemoteLink>> {
        if !self.remote.contains(&role) {
            return Ok(None);
        }
        if self.remote_loopback {
            let port = node::link::free_port()
                .context("a free port of 127.0.0.1 for the loopback link")?;
            let e = format!("tcp/127.0.0.1:{port}");
            return Ok(Some(RemoteLink {
                bridge_endpoint: ["--listen".into(), e.clone()],
                loopback: Some(["--connect".into(), e]),
            }));
        }
        let flags = match (&self.listen, &self.connect) {
            (_, Some(c)) => ["--connect".into(), c.clone()],
            (Some(l), None) => ["--listen".into(), l.clone()],
            (None, None) => ["--listen".into(), "tcp/0.0.0.0:7447".into()],
        };
        Ok(Some(RemoteLink {
            bridge_endpoint: flags,
            loopback: None,
        }))
    }
}

/// The bridge's command line: `bridge --role ROLE <node args> --listen|--connect E`.
pub(super) fn bridge_argv(role: Role, node_args: Vec<String>, link: &RemoteLink) -> Vec<String> {
    let mut v = vec!["bridge".to_string(), "--role".into(), role.slug().into()];
    v.extend(node_args);
    v.extend(link.bridge_endpoint.iter().cloned());
    v
}

/// The loopback target's command line.
pub(super) fn serve_argv(
    role: Role,
    endpoint: &[String; 2],
    work_dir: &Path,
    cache: &Path,
    cpu: node::cli::Cpu,
    start_timeout_s: f64,
) -> Vec<String> {
    let mut v = vec!["serve".to_string(), "--role".into(), role.slug().into()];
    v.extend(endpoint.iter().cloned());
    v.extend([
        "--work-dir".into(),
        work_dir.display().to_string(),
        "--cache-dir".into(),
        cache.display().to_string(),
        "--cpu".into(),
        cpu.to_string(),
        "--start-timeout-s".into(),
        start_timeout_s.to_string(),
    ]);
    v
}

/// A plain Zenoh round trip of a state's size over 127.0.0.1 (`hil-link ping --json`, 2000
/// trips), the yardstick of the link's cost per tick; `None` (and a warning) when it fails.
pub fn ping_loopback() -> Option<serde_json::Value> {
    let exe = super::spawn::binary_dir().ok()?.join(LINK_BINARY);
    let out = std::process::Command::new(exe)
        .args(["ping", "--json", "--count", "2000", "--size", "272"])
        .stderr(std::process::Stdio::inherit())
        .output();
    match out {
        Ok(o) if o.status.success() => serde_json::from_slice(&o.stdout).ok(),
        Ok(o) => {
            tracing::warn!("rig: hil-link ping failed ({})", o.status);
            None
        }
        Err(e) => {
            tracing::warn!("rig: hil-link ping: {e}");
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_remote_options_are_refused_naming_the_flag() {
        let a = |remote: Vec<Role>| RemoteArgs {
            remote,
            ..RemoteArgs::default()
        };
        assert!(a(vec![]).check(&[]).is_ok());
        assert!(a(vec![Role::Attitude]).check(&[]).is_ok());
        let e = a(vec![Role::Plant]).check(&[]).unwrap_err();
        assert!(e.contains("--remote plant"), "{e}");
        let e = a(vec![Role::Attitude])
            .check(&[Role::Attitude])
            .unwrap_err();
        assert!(e.contains("--external attitude"), "{e}");
        let e = a(vec![Role::Attitude, Role::Guidance])
            .check(&[])
            .unwrap_err();
        assert!(e.contains("--remote-loopback"), "{e}");
        let two = RemoteArgs {
            remote: vec![Role::Attitude, Role::Guidance],
            remote_loopback: true,
            ..RemoteArgs::default()
        };
        assert!(two.check(&[]).is_ok());
        let bad = RemoteArgs {
            remote: vec![Role::Attitude],
            listen: Some("udp/1.2.3.4".into()),
            ..RemoteArgs::default()
        };
        assert!(bad.check(&[]).unwrap_err().contains("tcp/HOST:PORT"));
        let lone = RemoteArgs {
            listen: Some("tcp/127.0.0.1:7447".into()),
            ..RemoteArgs::default()
        };
        assert!(lone.check(&[]).unwrap_err().contains("need --remote"));
    }

    #[test]
    fn a_loopback_link_listens_on_a_free_port_and_the_target_connects_to_it() {
        let a = RemoteArgs {
            remote: vec![Role::Attitude],
            remote_loopback: true,
            ..RemoteArgs::default()
        };
        let l = a.link_of(Role::Attitude).expect("port").expect("remote");
        assert_eq!(l.bridge_endpoint[0], "--listen");
        assert!(l.bridge_endpoint[1].starts_with("tcp/127.0.0.1:"));
        assert_eq!(
            l.loopback.as_ref().expect("loopback")[1],
            l.bridge_endpoint[1]
        );
        assert_eq!(a.link_of(Role::Guidance).expect("ok"), None);
    }
}
