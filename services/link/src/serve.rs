//! The target side of a remote role (`hil-link serve`): one command on the target computer
//! that runs the role behind the link.
//!
//! 1. Opens the Zenoh session (`--connect` to the rig's endpoint, or `--listen`), asks the
//!    rig side for the session (`hil/v1/*/link/session/<role>`, sending this build's schema
//!    attribute): run id and `roles.toml`. A rig of another wire contract is refused with
//!    both hashes named (exit 4); so is this target by the rig.
//! 2. Writes the role file into its own folder (`--work-dir`, default
//!    `./hil-target/<role>-<run id>`), with `[run] run_dir` set to that folder (the role
//!    writes its fault line and reports there); the run control it republishes carries that
//!    file's hash in place of the rig's (after checking the rig's hash against the bytes it
//!    received).
//! 3. Creates a fresh iceoryx2 prefix of its own and there a mirror of the rig side: the
//!    role's inputs and run control arrive from Zenoh and are published on iceoryx2 (run
//!    control once per distinct message: the rig side repeats it); the role's output and
//!    heartbeat are read from iceoryx2 and put on Zenoh.
//! 4. Starts the role's binary (next to `hil-link`) on that prefix with the run id, and
//!    ends with it: its exit code is this process's. The rig side's liveliness token going
//!    away (the rig gone, or the link cut) sends the role an Abort.

use std::fs;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use ipc_types::{
    create_node, rig_config, Heartbeat, ProcessState, Role, RunCommand, RunControl, Topic,
};
use node::{exit, NodeArgs};
use timing::{Clock, MonotonicClock};
use tracing::{info, warn};
use zenoh::Wait;

use crate::bridge::TargetStats;
use crate::forward::{
    inbound, is_tick_topic, outbound, publisher, subscribe_data, watch_peer, Event, Latency,
    LinkRejects, Out, Outbound, PrePut,
};
use crate::keys::{self, SessionInfo};
use crate::zsession::{self, Endpoint};
use crate::{fail, Fail};

/// How often the target reports its latency histogram to the rig side.
pub const STATS_EVERY: Duration = Duration::from_secs(1);

/// What `hil-link serve` is told.
#[derive(Debug, Clone)]
pub struct ServeArgs {
    /// The role to run.
    pub role: Role,
    /// Where the rig side is (or where to wait for it).
    pub endpoint: Endpoint,
    /// The role's folder (default `./hil-target/<role>-<run id>`).
    pub work_dir: Option<PathBuf>,
    /// Guidance tables cache (guidance only).
    pub cache_dir: PathBuf,
    /// CPU of the role's process.
    pub cpu: node::cli::Cpu,
    /// How long to wait for the rig side and for the Start.
    pub start_timeout_s: f64,
    /// The folder of the role binaries (default: `hil-link`'s).
    pub bin_dir: Option<PathBuf>,
    /// The schema attribute of the keys (this build's; a test may pretend another).
    pub schema: String,
    /// Run the role's binary behind an iceoryx2 mirror even where the role could run inside
    /// this process ([`crate::embedded::applies`]).
    pub process: bool,
}

/// Runs the target side; returns the exit code.
pub fn run(a: &ServeArgs) -> u8 {
    crate::exit_code(run_inner(a), "hil-link serve", a.role)
}

#[derive(Default)]
struct Flags {
    rig_seen: AtomicBool,
    rig_gone: AtomicBool,
}

fn run_inner(a: &ServeArgs) -> Result<u8, Fail> {
    let role = a.role;
    if !keys::REMOTE_ROLES.contains(&role) {
        return Err((
            exit::USAGE,
            format!(
                "`{}` cannot run on a target in this build (guidance or attitude)",
                role.slug()
            ),
        ));
    }
    let z = zsession::open(&a.endpoint).map_err(fail(exit::FAILURE))?;
    let timeout = Duration::from_secs_f64(a.start_timeout_s);
    info!(
        "hil-link serve: {}: asking the rig side on {} for the run (up to {} s)",
        role.slug(),
        a.endpoint.as_str(),
        a.start_timeout_s
    );
    let reply = zsession::query_until(
        &z,
        &keys::session_query(role),
        a.schema.as_bytes(),
        timeout,
        Duration::from_secs(1),
    )
    .map_err(fail(exit::FAILURE))?;
    let (key, bytes) = match reply {
        None => {
            return Err((
                exit::FAILURE,
                format!(
                    "no rig side answered for {} on {} within {} s",
                    role.slug(),
                    a.endpoint.as_str(),
                    a.start_timeout_s
                ),
            ))
        }
        Some(Err(line)) => return Err((exit::REFUSED, format!("the rig side {line}"))),
        Some(Ok(kb)) => kb,
    };
    let theirs = keys::schema_of_key(&key).unwrap_or("?");
    if theirs != a.schema {
        return Err((
            exit::REFUSED,
            format!(
                "refused the rig: it runs the wire contract {theirs}, this target {} (rebuild from the same ipc-types)",
                a.schema
            ),
        ));
    }
    let info = SessionInfo::decode(&bytes).map_err(fail(exit::REFUSED))?;
    let work = a.work_dir.clone().unwrap_or_else(|| {
        PathBuf::from("hil-target").join(format!("{}-{:016x}", role.slug(), info.run_id))
    });
    let (role_path, local_hash) =
        write_local_role_file(&info, &work).map_err(fail(exit::FAILURE))?;
    info!(
        "hil-link serve: {}: run {:016x}, role file {} (rig's {:016x})",
        role.slug(),
        info.run_id,
        role_path.display(),
        info.roles_hash
    );
    let file = node::RoleFile::load(&role_path).map_err(fail(exit::FAILURE))?;
    if !a.process && crate::embedded::applies(role, &file).map_err(fail(exit::FAILURE))? {
        let work = fs::canonicalize(&work).unwrap_or(work);
        let r = crate::embedded::run(a, &z, &info, file, &work);
        let _ = z.close().wait();
        return r;
    }

    let prefix = ipc_types::owner::fresh_prefix("rig");
    let flags = Arc::new(Flags::default());
    let latency = Arc::new(Mutex::new(Latency::default()));
    let rejects = Arc::new(Mutex::new(LinkRejects::default()));
    let (tx, rx) = mpsc::channel::<Event>();
    let ins: Vec<Topic> = keys::inputs(role)
        .iter()
        .copied()
        .chain([Topic::RunControl])
        .collect();
    let mut subs = Vec::new();
    for (i, t) in ins.iter().enumerate() {
        subs.push(
            subscribe_data(&z, keys::topic_key_with(&a.schema, *t), i, tx.clone())
                .map_err(fail(exit::FAILURE))?,
        );
    }
    subs.push(
        watch_peer(
            &z,
            keys::link_key_with(&a.schema, "alive/rig", role),
            tx.clone(),
        )
        .map_err(fail(exit::FAILURE))?,
    );
    let ctx = InCtx {
        prefix: prefix.clone(),
        topics: ins,
        rig_hash: info.roles_hash,
        local_hash,
        run_id: info.run_id,
        flags: flags.clone(),
        latency: latency.clone(),
        rejects: rejects.clone(),
    };
    let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
    let inbound_thread = std::thread::Builder::new()
        .name("link-in".into())
        .spawn(move || ctx.run(rx, ready_tx))
        .map_err(|e| (exit::FAILURE, format!("starting the inbound thread: {e}")))?;
    // The inputs' publishers exist before the role subscribes.
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err((exit::FAILURE, e)),
        Err(_) => return Err((exit::FAILURE, "the inbound thread ended".into())),
    }
    let result = outbound_and_role(
        a, &z, &prefix, &role_path, &work, &info, &flags, &latency, &rejects,
    );
    let _ = tx.send(Event::Quit);
    let _ = inbound_thread.join();
    drop(subs);
    let _ = z.close().wait();
    let _ = node::stale::remove_prefix_leftovers(&prefix);
    result
}

/// The rig's role file with `[run] run_dir` set to `work`, written there; returns its path
/// and hash.
fn write_local_role_file(info: &SessionInfo, work: &Path) -> Result<(PathBuf, u64), String> {
    fs::create_dir_all(work).map_err(|e| format!("{}: {e}", work.display()))?;
    let work = fs::canonicalize(work).map_err(|e| format!("{}: {e}", work.display()))?;
    let text = std::str::from_utf8(&info.roles_toml).map_err(|e| format!("role file: {e}"))?;
    let mut table: toml::Table = toml::from_str(text).map_err(|e| format!("role file: {e}"))?;
    let run = table
        .get_mut("run")
        .and_then(|v| v.as_table_mut())
        .ok_or("role file without [run]")?;
    run.insert(
        "run_dir".into(),
        toml::Value::String(work.display().to_string()),
    );
    let out = toml::to_string(&table).map_err(|e| format!("role file: {e}"))?;
    let path = work.join(node::ROLE_FILE_NAME);
    fs::write(&path, &out).map_err(|e| format!("{}: {e}", path.display()))?;
    for (name, bytes) in &info.files {
        fs::write(work.join(name), bytes).map_err(|e| format!("{name}: {e}"))?;
    }
    // TOML carries every f64 exactly; the file must read back as the rig's, but run_dir.
    let back: toml::Table = toml::from_str(&out).map_err(|e| format!("role file: {e}"))?;
    let mut orig: toml::Table = toml::from_str(text).map_err(|e| format!("role file: {e}"))?;
    if let Some(r) = orig.get_mut("run").and_then(|v| v.as_table_mut()) {
        r.insert(
            "run_dir".into(),
            toml::Value::String(work.display().to_string()),
        );
    }
    if back != orig {
        return Err("the local role file does not read back equal to the rig's".into());
    }
    Ok((path, node::config::role_file_hash(out.as_bytes())))
}

#[allow(clippy::too_many_arguments)]
fn outbound_and_role(
    a: &ServeArgs,
    z: &zenoh::Session,
    prefix: &str,
    role_path: &Path,
    work: &Path,
    info: &SessionInfo,
    flags: &Flags,
    latency: &Mutex<Latency>,
    rejects: &Mutex<LinkRejects>,
) -> Result<u8, Fail> {
    let role = a.role;
    let config = rig_config(prefix).map_err(fail(exit::FAILURE))?;
    let node = create_node(&config, "hil-link").map_err(fail(exit::FAILURE))?;
    let mut outs: Vec<Box<dyn Outbound>> = Vec::new();
    if let Some(t) = keys::output(role) {
        outs.push(
            outbound(&node, t, z, keys::topic_key_with(&a.schema, t))
                .map_err(fail(exit::REFUSED))?,
        );
    }
    // The heartbeat: the role's fault line goes over before its first Faulted heartbeat.
    let fault_pub =
        publisher(z, keys::link_key_with(&a.schema, "fault", role)).map_err(fail(exit::FAILURE))?;
    let fault_file = node::process::fault_file(work, role);
    let mut sent_fault = false;
    let hook: PrePut<Heartbeat> = Box::new(move |h: &Heartbeat| {
        if !sent_fault && h.state() == Some(ProcessState::Faulted) {
            sent_fault = true;
            let line = fs::read_to_string(&fault_file).unwrap_or_default();
            if !line.is_empty() {
                let _ = fault_pub.put(line).wait();
            }
        }
    });
    let hb = Topic::Heartbeat(role);
    outs.push(Box::new(
        Out::<Heartbeat>::open(
            &node,
            hb,
            z,
            keys::topic_key_with(&a.schema, hb),
            Some(hook),
        )
        .map_err(fail(exit::REFUSED))?,
    ));
    let stats_pub =
        publisher(z, keys::link_key_with(&a.schema, "stats", role)).map_err(fail(exit::FAILURE))?;
    // Declared now: a publisher declared just before its one put may lose it (its matching
    // subscribers are not known yet).
    let file_pub =
        publisher(z, keys::link_key_with(&a.schema, "file", role)).map_err(fail(exit::FAILURE))?;
    let _token = z
        .liveliness()
        .declare_token(keys::link_key_with(&a.schema, "alive/target", role))
        .wait()
        .map_err(|e| (exit::FAILURE, format!("zenoh liveliness token: {e}")))?;

    let mut child = start_role(a, prefix, role_path, info.run_id).map_err(fail(exit::FAILURE))?;
    let pid = child.id();
    info!(
        "hil-link serve: {}: started pid {pid} on prefix {prefix}",
        role.slug()
    );
    let clock = MonotonicClock::new().map_err(fail(exit::FAILURE))?;
    let ws = node::wait::waitset().map_err(fail(exit::FAILURE))?;
    let mut guards = Vec::new();
    for o in &outs {
        guards.push(
            ws.attach_notification(o.listener())
                .map_err(|e| (exit::FAILURE, format!("attaching a listener: {e:?}")))?,
        );
    }
    let _interval = ws
        .attach_interval(Duration::from_millis(100))
        .map_err(|e| (exit::FAILURE, format!("attaching the interval: {e:?}")))?;
    let put_stats = |pid: u32, last: bool| {
        let (lat, rej) = (latency.lock().expect("lock"), rejects.lock().expect("lock"));
        TargetStats::put(&stats_pub, &lat, &rej, pid, last);
    };
    let mut last_stats = Instant::now();
    let code = loop {
        let r = ws
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(|e| (exit::FAILURE, format!("WaitSet: {e:?}")))?;
        for o in &outs {
            o.pump(&clock).map_err(fail(exit::FAILURE))?;
        }
        if matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            // SAFETY: plain kill(2) on our own child.
            unsafe { libc::kill(pid as i32, libc::SIGTERM) };
            let _ = child.wait();
            break exit::SIGNALLED;
        }
        if last_stats.elapsed() >= STATS_EVERY {
            last_stats = Instant::now();
            put_stats(pid, false);
        }
        if let Some(st) = child.try_wait().map_err(fail(exit::FAILURE))? {
            // Its last heartbeats, then the final report.
            for o in &outs {
                o.pump(&clock).map_err(fail(exit::FAILURE))?;
            }
            let code = st.code().map_or(exit::FAILURE, |c| c as u8);
            info!("hil-link serve: {}: the role exited ({st})", role.slug());
            break code;
        }
        if flags.rig_gone.load(Ordering::SeqCst) && !flags.rig_seen.load(Ordering::SeqCst) {
            warn!(
                "hil-link serve: {}: the rig side left before the run",
                role.slug()
            );
        }
    };
    // The role's part of the records goes back to the rig's run folder, then the last
    // report (the rig side waits for it).
    send_results(role, work, &file_pub);
    put_stats(pid, true);
    tracing::debug!("hil-link serve: {}: last report sent", role.slug());
    drop(guards);
    Ok(code)
}

/// Puts the files of `role` in `work` that go back to the rig's run folder
/// ([`keys::result_files`]) on `file_pub`; a missing timing file is no error (they exist in a
/// real-time run only).
pub(crate) fn send_results(role: Role, work: &Path, file_pub: &zenoh::pubsub::Publisher<'static>) {
    for name in keys::result_files(role) {
        match fs::read(work.join(&name)) {
            Ok(b) => {
                let _ = file_pub.put(keys::encode_file(&name, &b)).wait();
            }
            Err(e)
                if e.kind() == std::io::ErrorKind::NotFound
                    && !keys::run_files(role).contains(&name.as_str()) => {}
            Err(e) => warn!("hil-link serve: {}: {name}: {e}", role.slug()),
        }
    }
}

/// Starts the role's binary on `prefix` with the local role file; it dies with this process.
fn start_role(a: &ServeArgs, prefix: &str, role_path: &Path, run_id: u64) -> Result<Child, String> {
    let bin_dir = match &a.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()
            .map_err(|e| format!("locating hil-link: {e}"))?
            .parent()
            .map(Path::to_path_buf)
            .ok_or("hil-link has no folder")?,
    };
    let program = bin_dir.join(a.role.slug());
    if !program.is_file() {
        return Err(format!(
            "{} not found next to hil-link: build the workspace (cargo build --release)",
            program.display()
        ));
    }
    let me = std::process::id();
    let node_args = NodeArgs {
        prefix: prefix.to_string(),
        config: role_path.to_path_buf(),
        run_id: Some(run_id),
        cpu: a.cpu,
        start_timeout_s: a.start_timeout_s,
        log_level: None,
        rig_pid: Some(me),
    };
    let mut argv = node_args.to_args();
    if a.role == Role::Guidance {
        argv.push("--cache-dir".into());
        argv.push(a.cache_dir.display().to_string());
    }
    let mut cmd = Command::new(&program);
    cmd.args(&argv)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    // SAFETY: the closure runs in the forked child before exec and makes two
    // async-signal-safe system calls (node::process::die_with_parent).
    unsafe {
        cmd.pre_exec(move || node::process::die_with_parent(me));
    }
    cmd.spawn()
        .map_err(|e| format!("starting {}: {e}", program.display()))
}

/// Rig → target: the inbound thread's context.
struct InCtx {
    prefix: String,
    topics: Vec<Topic>,
    rig_hash: u64,
    local_hash: u64,
    run_id: u64,
    flags: Arc<Flags>,
    latency: Arc<Mutex<Latency>>,
    rejects: Arc<Mutex<LinkRejects>>,
}

impl InCtx {
    fn run(
        self,
        rx: mpsc::Receiver<Event>,
        ready: mpsc::Sender<Result<(), String>>,
    ) -> Result<(), String> {
        let opened = (|| {
            let config = rig_config(&self.prefix).map_err(|e| e.to_string())?;
            let node = create_node(&config, "hil-link").map_err(|e| e.to_string())?;
            let mut ins = Vec::new();
            for t in &self.topics {
                ins.push(inbound(&node, *t)?);
            }
            Ok::<_, String>((node, ins))
        })();
        let (_node, mut ins) = match opened {
            Ok(x) => {
                let _ = ready.send(Ok(()));
                x
            }
            Err(e) => {
                let _ = ready.send(Err(e.clone()));
                return Err(e);
            }
        };
        let control = ins.len() - 1;
        let clock = MonotonicClock::new().map_err(|e| e.to_string())?;
        let mut last_control: Option<RunControl> = None;
        while let Ok(ev) = rx.recv() {
            match ev {
                Event::Data {
                    idx,
                    payload,
                    stamp,
                } => {
                    let now = clock.now_ns();
                    let bytes = payload.to_bytes();
                    let ok = ins[idx].decode(&bytes, now, &mut self.rejects.lock().expect("lock"));
                    if !ok {
                        continue;
                    }
                    if let (true, Some(s)) = (is_tick_topic(ins[idx].topic()), stamp) {
                        self.latency
                            .lock()
                            .expect("lock")
                            .record(now.saturating_sub(s));
                    }
                    if idx == control {
                        let Some(c) = ins[idx].msg().downcast_mut::<RunControl>() else {
                            continue;
                        };
                        if last_control.is_some_and(|l| l == *c) {
                            continue; // the rig side's repetition
                        }
                        last_control = Some(*c);
                        if c.scenario_hash == self.rig_hash {
                            c.scenario_hash = self.local_hash;
                        }
                    }
                    ins[idx].publish()?;
                    if idx == control {
                        ins[idx].update_connections();
                    }
                }
                Event::Peer(true) => self.flags.rig_seen.store(true, Ordering::SeqCst),
                Event::Peer(false) => {
                    self.flags.rig_gone.store(true, Ordering::SeqCst);
                    // The rig (or the link) is gone: the role is told to stop.
                    if let Some(mut c) = last_control {
                        if c.run_id == self.run_id && c.command() == Some(RunCommand::Start) {
                            warn!("hil-link serve: the rig side is gone: aborting the role");
                            c.command = RunCommand::Abort.to_wire();
                            c.header.seq += 1;
                            if c.scenario_hash == self.rig_hash {
                                c.scenario_hash = self.local_hash;
                            }
                            if let Some(m) = ins[control].msg().downcast_mut::<RunControl>() {
                                *m = c;
                            }
                            ins[control].publish()?;
                            last_control = Some(c);
                        }
                    }
                }
                Event::Text { .. } => {}
                Event::Quit => break,
            }
        }
        Ok(())
    }
}
