//! Starting the four role processes: where their binaries are, each one's command line,
//! the printed command of an `--external` role, the serial wheels' `wheel-sim`, and
//! [`Member`], the rig's handle on one role (child, heartbeat subscriber, last heartbeat).

use std::collections::BTreeMap;
use std::fs;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Instant;

use anyhow::{bail, Context};
use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use ipc_types::{open_heartbeat, Heartbeat, ProcessState, RejectCounter, Role, TopicSubscriber};
use node::NodeArgs;
use tracing::{info, warn};

use super::{LockstepArgs, ROLES};
use crate::scenario::Scenario;
use crate::serial_rig::WheelSimProcess;

/// Quotes one argument for a POSIX shell when needed.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The folder holding the role binaries: the `rig` executable's.
pub fn binary_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the rig executable")?;
    exe.parent()
        .map(Path::to_path_buf)
        .context("the rig executable has no folder")
}

/// `p` made absolute against the current folder.
pub(super) fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    Ok(if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    })
}

/// The folder of the role binaries, refused when one the rig must start is missing.
pub(super) fn role_binaries(args: &LockstepArgs) -> anyhow::Result<PathBuf> {
    let bin_dir = binary_dir()?;
    if !args.remote.remote.is_empty() && !bin_dir.join(super::LINK_BINARY).is_file() {
        bail!(
            "{} not found next to the rig executable: build it (cargo build --release -p link)",
            bin_dir.join(super::LINK_BINARY).display()
        );
    }
    for r in ROLES {
        let p = bin_dir.join(r.slug());
        if !args.external.contains(&r) && !args.remote.remote.contains(&r) && !p.is_file() {
            bail!(
                "{} not found next to the rig executable: build the workspace (cargo build --release)",
                p.display()
            );
        }
    }
    Ok(bin_dir)
}

/// Serial wheels: the wheel side is a `wheel-sim` on a pty this rig starts, unless the
/// wheels process is external (a real bus: its device is given by hand).
pub(super) fn start_wheel_sim(
    sc: &Scenario,
    args: &LockstepArgs,
    bin_dir: &Path,
    dir: &Path,
) -> anyhow::Result<Option<WheelSimProcess>> {
    if sc.wheels.backend != wheels::WheelBackend::Serial || args.external.contains(&Role::Wheels) {
        return Ok(None);
    }
    let ws = WheelSimProcess::start(bin_dir, dir, &sc.wheels)?;
    info!(
        "rig: wheel-sim on {} (link {}) for the serial wheel driver",
        ws.pty.display(),
        ws.device.display()
    );
    Ok(Some(ws))
}

/// Stops the rig's `wheel-sim` (after the wheels process is gone) and keeps its statistics
/// in the run folder; a simulator that cannot report is named, the run's results stand.
pub(super) fn stop_wheel_sim(ws: &mut Option<WheelSimProcess>) {
    if let Some(ws) = ws.take() {
        if let Err(e) = ws.stop() {
            warn!("rig: wheel-sim statistics lost: {e:#}");
        }
    }
}

/// What every role's command line is made of.
pub(super) struct Launch<'a> {
    /// Folder of the role binaries.
    pub(super) bin_dir: &'a Path,
    /// iceoryx2 prefix of the run.
    pub(super) prefix: &'a str,
    /// The role file (absolute).
    pub(super) role_path: &'a Path,
    /// Run id of the Start.
    pub(super) run_id: u64,
    /// Guidance-table cache (absolute).
    pub(super) cache: &'a Path,
    /// Serial wheels: the device the wheels process opens.
    pub(super) wheel_device: Option<&'a Path>,
    /// The `rig run` options.
    pub(super) args: &'a LockstepArgs,
}

impl Launch<'_> {
    /// The node arguments of `role`'s process.
    fn node_args(&self, role: Role) -> NodeArgs {
        let args = self.args;
        NodeArgs {
            prefix: self.prefix.to_string(),
            config: self.role_path.to_path_buf(),
            run_id: Some(self.run_id),
            // Resolved by `run_processes` (never `None` here).
            cpu: args
                .placement(node::WaitStrategy::Block, false)
                .cpu_of(role),
            // Longer than the rig's own: the rig names a missing role before a child
            // gives up waiting.
            start_timeout_s: node::cli::child_start_timeout_s(args.start_timeout_s),
            log_level: None, // the children inherit RUST_LOG
            rig_pid: Some(std::process::id()),
        }
    }

    /// The arguments of `role`'s binary.
    fn argv(&self, role: Role) -> Vec<String> {
        let args = self.args;
        let mut argv = self.node_args(role).to_args();
        if role == Role::Guidance {
            argv.push("--cache-dir".into());
            argv.push(self.cache.display().to_string());
        }
        if role == Role::Attitude && args.inject_delay_us > 0 {
            argv.push("--inject-delay-us".into());
            argv.push(args.inject_delay_us.to_string());
            argv.push("--inject-delay-every".into());
            argv.push(args.inject_delay_every.to_string());
        }
        if role == Role::Wheels {
            if let Some(d) = self.wheel_device {
                argv.push("--device".into());
                argv.push(d.display().to_string());
            }
            if let Some(k) = args.inject_nan_at_tick {
                argv.push("--inject-nan-at-tick".into());
                argv.push(k.to_string());
            }
        }
        argv
    }

    /// Step 3 of a run: for each role in [`ROLES`] order, subscribes to its heartbeats and
    /// starts its binary (stdout discarded, stderr shared with the rig), or for an
    /// `--external` role prints the exact command line to start it with.
    pub(super) fn start_members(
        &self,
        rig_node: &Node<ipc::Service>,
    ) -> anyhow::Result<Vec<Member>> {
        let mut members = Vec::new();
        for role in ROLES {
            let heartbeat = open_heartbeat(rig_node, role)?.subscriber()?;
            let link = self.args.remote.link_of(role)?;
            let (program, argv) = match &link {
                // A remote role: its bridge stands in for it, with its node arguments.
                Some(l) => (
                    self.bin_dir.join(super::LINK_BINARY),
                    super::remote::bridge_argv(role, self.node_args(role).to_args(), l),
                ),
                None => (self.bin_dir.join(role.slug()), self.argv(role)),
            };
            let external = self.args.external.contains(&role);
            let child = if external {
                let line: Vec<String> = std::iter::once(program.display().to_string())
                    .chain(argv.iter().cloned())
                    .map(|a| shell_quote(&a))
                    .collect();
                info!(
                    "rig: waiting for an external {} process (up to {} s); start it with:\n  {}",
                    role.slug(),
                    self.args.start_timeout_s,
                    line.join(" ")
                );
                None
            } else {
                Some(spawn_role(&program, &argv)?)
            };
            let companion = match link.as_ref().and_then(|l| l.loopback.as_ref()) {
                Some(endpoint) => Some(self.start_loopback_target(role, endpoint)?),
                None => {
                    if let Some(l) = &link {
                        info!(
                            "rig: {} is remote: start it on the target with\n  hil-link serve --role {} {} (the rig side: {} {})",
                            role.slug(),
                            role.slug(),
                            match l.bridge_endpoint[0].as_str() {
                                "--listen" => format!("--connect {}", l.bridge_endpoint[1].replace("0.0.0.0", "<this host>")),
                                _ => "--listen <the endpoint given to --connect>".to_string(),
                            },
                            l.bridge_endpoint[0],
                            l.bridge_endpoint[1]
                        );
                    }
                    None
                }
            };
            members.push(Member {
                role,
                external,
                remote: link.is_some(),
                companion,
                child,
                status: None,
                heartbeat,
                last: None,
                last_at: None,
                command: (!external).then_some((program, argv)),
                restarts: 0,
                old_pids: Vec::new(),
                restart_grace: None,
            });
        }
        Ok(members)
    }
}

impl Launch<'_> {
    /// `--remote-loopback`: the target side of `role`, `hil-link serve`, a separate process
    /// with a prefix of its own, its folder `<run>/target-<role>`, joined over `endpoint`.
    fn start_loopback_target(&self, role: Role, endpoint: &[String; 2]) -> anyhow::Result<Child> {
        let run_dir = self
            .role_path
            .parent()
            .context("the role file has no folder")?;
        let argv = super::remote::serve_argv(
            role,
            endpoint,
            &run_dir.join(format!("target-{}", role.slug())),
            self.cache,
            self.node_args(role).cpu,
            node::cli::child_start_timeout_s(self.args.start_timeout_s),
        );
        info!(
            "rig: {} over a loopback link ({}): target side started as its own process",
            role.slug(),
            endpoint[1]
        );
        spawn_role(&self.bin_dir.join(super::LINK_BINARY), &argv)
    }
}

/// Starts a role binary: stdout discarded, stderr shared with the rig, dying with the rig.
fn spawn_role(program: &Path, argv: &[String]) -> anyhow::Result<Child> {
    let mut cmd = Command::new(program);
    cmd.args(argv)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    let rig = std::process::id();
    // SAFETY: the closure runs in the forked child before exec and only makes two
    // async-signal-safe system calls (node::process::die_with_parent).
    unsafe {
        cmd.pre_exec(move || node::process::die_with_parent(rig));
    }
    cmd.spawn()
        .with_context(|| format!("starting {}", program.display()))
}

/// Writes `processes.json` (prefix, run id, each started role's pid, the loopback targets'
/// pids) into the run folder,
/// through a temporary file renamed over it: `rig top`, the tests and a user's script look
/// for the file while the run starts, and must never find it half written.
pub(super) fn write_processes_json(
    dir: &Path,
    prefix: &str,
    run_id: u64,
    members: &[Member],
) -> anyhow::Result<()> {
    let pids: BTreeMap<&str, Option<u32>> = members
        .iter()
        .map(|m| (m.role.slug(), m.child.as_ref().map(Child::id)))
        .collect();
    // --remote-loopback: the pid of each remote role's target side (`hil-link serve`).
    let targets: BTreeMap<&str, u32> = members
        .iter()
        .filter_map(|m| m.companion.as_ref().map(|c| (m.role.slug(), c.id())))
        .collect();
    let text = serde_json::to_string_pretty(&serde_json::json!({
        "prefix": prefix, "run_id": run_id, "pids": pids, "loopback_targets": targets,
    }))?;
    let tmp = dir.join("processes.json.tmp");
    fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    fs::rename(&tmp, dir.join("processes.json"))
        .with_context(|| format!("renaming {} to processes.json", tmp.display()))?;
    Ok(())
}

/// One role's process as the rig sees it.
pub(super) struct Member {
    pub(super) role: Role,
    pub(super) external: bool,
    /// On a target computer: `child` is its `hil-link` bridge.
    pub(super) remote: bool,
    /// `--remote-loopback`: the target side's process (`hil-link serve`).
    pub(super) companion: Option<Child>,
    pub(super) child: Option<Child>,
    pub(super) status: Option<ExitStatus>,
    heartbeat: TopicSubscriber<Heartbeat>,
    pub(super) last: Option<Heartbeat>,
    pub(super) last_at: Option<Instant>,
    /// The program and arguments it was started with (`None` for an external role).
    command: Option<(PathBuf, Vec<String>)>,
    /// Scripted restarts done (`role_restart`).
    pub(super) restarts: u32,
    /// The pids of its processes before the restarts (their dead nodes are not faults).
    pub(super) old_pids: Vec<u32>,
    /// Until when its silence is the restart's, not a fault.
    pub(super) restart_grace: Option<Instant>,
}

impl Member {
    /// The process id: the child's, or an external process's from its heartbeats.
    pub(super) fn pid(&self) -> Option<u32> {
        self.child
            .as_ref()
            .map(Child::id)
            .or_else(|| self.last.map(|h| h.pid))
    }

    /// Drains the heartbeats; returns the first `Faulted` one seen.
    pub(super) fn drain(&mut self, rejects: &mut RejectCounter) -> anyhow::Result<bool> {
        let _ = self.heartbeat.take_notifications();
        let mut faulted = false;
        while let Some(h) = self
            .heartbeat
            .receive(rejects)
            .map_err(|e| anyhow::anyhow!("receiving heartbeats: {e:?}"))?
        {
            if h.role() != Some(self.role) {
                continue;
            }
            faulted |= h.state() == Some(ProcessState::Faulted);
            if self.restart_grace.is_some() && self.child.as_ref().map(Child::id) == Some(h.pid) {
                self.restart_grace = None; // the restarted process is back
            }
            self.last = Some(h);
            self.last_at = Some(Instant::now());
        }
        Ok(faulted)
    }

    /// Starts the role's process again (a scripted restart) with the command line of its
    /// first start; `grace` is how long it may take to heartbeat again.
    pub(super) fn respawn(&mut self, grace: std::time::Duration) -> anyhow::Result<()> {
        let (program, argv) = self.command.as_ref().ok_or_else(|| {
            anyhow::anyhow!("{} is external: it cannot be restarted", self.role.slug())
        })?;
        if let Some(pid) = self.pid() {
            self.old_pids.push(pid);
        }
        self.child = Some(spawn_role(program, argv)?);
        self.status = None;
        self.restarts += 1;
        self.last_at = Some(Instant::now());
        self.restart_grace = Some(Instant::now() + grace);
        Ok(())
    }

    /// The child's exit status once it has exited (`None` while it runs, and for an
    /// external role).
    pub(super) fn poll_exit(&mut self) -> anyhow::Result<Option<ExitStatus>> {
        if self.status.is_none() {
            if let Some(c) = self.child.as_mut() {
                self.status = c.try_wait().context("waiting for a child")?;
            }
        }
        Ok(self.status)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_quoting_survives_spaces_and_quotes() {
        assert_eq!(shell_quote("--prefix"), "--prefix");
        assert_eq!(shell_quote("/a b/c"), "'/a b/c'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }
}
