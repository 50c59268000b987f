//! The rig side of a remote role (`hil-link bridge`): a process in the rig's iceoryx2 prefix
//! that stands in for the role. It is started by `rig run --remote ROLE` in place of the
//! role's binary, with the same node arguments, and creates the role's node (`hil-<role>`),
//! so the rig supervises it as it would the role (its exit, its node, the heartbeats).
//!
//! - **Inputs** of the role (and run control) are read from iceoryx2 and put on their Zenoh
//!   keys; run control is put again every [`REPEAT`] (the link's history: a target that
//!   joins late, or after a reconnect, still gets the Start).
//! - **Outputs** of the role (its topic and its heartbeat) arrive from Zenoh, are decoded and
//!   validated, and are published on iceoryx2 with the topic's QoS and schema attribute.
//! - **Session**: a queryable hands the target the run id and the rig's `roles.toml`; a
//!   target that asks with another schema hash is refused, both hashes named, and so is
//!   this process (exit 4).
//! - **Link cut**: the target's liveliness token going away before the rig's Stop/Abort
//!   (its session closed, or its lease of [`crate::zsession::LEASE_MS`] expired) is a fault
//!   of the role: the line goes to `fault-<role>.txt` and stderr, and the bridge publishes
//!   `Faulted` heartbeats for the role until the rig's Abort (exit 3).
//! - **End**: after the rig's Stop or Abort is forwarded, it waits for the target to leave
//!   (at most [`END_WAIT`]), then writes `link-<role>.json` (latency per direction,
//!   rejections) into the run folder.

use std::fs;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use ipc_types::{
    create_node, rig_config, Header, Heartbeat, PlantState, ProcessState, Role, RunCommand,
    RunControl, Topic,
};
use node::{exit, NodeArgs};
use serde::{Deserialize, Serialize};
use timing::{Clock, MonotonicClock};
use tracing::{error, info};
use zenoh::Wait;

use crate::forward::{
    inbound, is_tick_topic, outbound, subscribe_data, subscribe_text, watch_peer, Event, Latency,
    LatencyUs, LinkRejects, Out, Outbound, PrePut, RejectsReport,
};
use crate::keys::{self, SessionInfo};
use crate::zsession::{self, Endpoint, LEASE_MS};
use crate::{fail, Fail};

/// How often run control is put again (the link's history).
pub const REPEAT: Duration = Duration::from_millis(100);
/// After the rig's Stop or Abort: how long the bridge waits for the target to leave.
pub const END_WAIT: Duration = Duration::from_millis(2500);
/// After the target's token went away at the end: how long its last data may still come.
pub const GONE_GRACE: Duration = Duration::from_millis(500);

/// What `hil-link bridge` is told.
#[derive(Debug, Clone)]
pub struct BridgeArgs {
    /// The role it stands in for.
    pub role: Role,
    /// The role's node arguments (`rig run` passes the same as to the role's binary).
    pub node: NodeArgs,
    /// Where the target joins.
    pub endpoint: Endpoint,
    /// The schema attribute of the keys (this build's; a test may pretend another).
    pub schema: String,
}

/// The target's report, put on `link/stats/<role>`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TargetStats {
    /// Rig → target latency of the tick topics (put to arrival) \[µs\].
    pub to_target: LatencyUs,
    /// Payloads the target rejected.
    pub rejected: RejectsReport,
    /// The role's process id on the target.
    pub pid: u32,
    /// The last report, sent after the role exited and its files went back.
    #[serde(default)]
    pub last: bool,
}

impl TargetStats {
    /// The report of a target with latency `to_target` and rejections `rejected` (process
    /// `pid`; `last`: the final one), put on `stats_pub` as JSON. **The report, written
    /// once** for both target paths.
    pub(crate) fn put(
        stats_pub: &zenoh::pubsub::Publisher<'static>,
        to_target: &Latency,
        rejected: &LinkRejects,
        pid: u32,
        last: bool,
    ) {
        let s = Self {
            to_target: to_target.summary(),
            rejected: rejected.into(),
            pid,
            last,
        };
        if let Ok(text) = serde_json::to_vec(&s) {
            let _ = stats_pub.put(text).wait();
        }
    }
}

pub use node::link::LinkReport;

/// Slots of [`PutTimes`]: ticks in flight on the link at once, far more than lockstep's one.
const PUT_SLOTS: usize = 4096;

/// When the role's per-tick input of each tick was put on Zenoh (this host's clock), for
/// the round trip on the rig's clock alone ([`LinkReport::round_trip`]): written by the
/// outbound thread, read by the inbound thread when the output of the same tick arrives.
pub struct PutTimes {
    tick: Vec<AtomicU64>,
    ns: Vec<AtomicU64>,
}

impl Default for PutTimes {
    fn default() -> Self {
        Self {
            tick: (0..PUT_SLOTS).map(|_| AtomicU64::new(u64::MAX)).collect(),
            ns: (0..PUT_SLOTS).map(|_| AtomicU64::new(0)).collect(),
        }
    }
}

impl PutTimes {
    /// Input of `tick` put at `ns`.
    pub fn put(&self, tick: u64, ns: u64) {
        let i = (tick % PUT_SLOTS as u64) as usize;
        self.tick[i].store(u64::MAX, Ordering::Release);
        self.ns[i].store(ns, Ordering::Release);
        self.tick[i].store(tick, Ordering::Release);
    }

    /// \[ns\] from the put of `tick`'s input to `now_ns`, if that put is still on record.
    pub fn round_trip(&self, tick: u64, now_ns: u64) -> Option<u64> {
        let i = (tick % PUT_SLOTS as u64) as usize;
        let ns = self.ns[i].load(Ordering::Acquire);
        (self.tick[i].load(Ordering::Acquire) == tick).then(|| now_ns.saturating_sub(ns))
    }
}

#[derive(Default)]
struct Flags {
    put_times: PutTimes,
    peer_seen: AtomicBool,
    peer_gone: AtomicBool,
    last_report: AtomicBool,
    ending: AtomicBool,
    lost: AtomicBool,
    refused: Mutex<Option<String>>,
}

/// Runs the bridge; returns the exit code.
pub fn run(a: &BridgeArgs) -> u8 {
    crate::exit_code(run_inner(a), "hil-link", a.role)
}

fn run_inner(a: &BridgeArgs) -> Result<u8, Fail> {
    let role = a.role;
    let bytes = fs::read(&a.node.config)
        .map_err(|e| (exit::USAGE, format!("{}: {e}", a.node.config.display())))?;
    let file = node::RoleFile::parse(&bytes, &a.node.config).map_err(fail(exit::REFUSED))?;
    let run_dir = file.run().map_err(fail(exit::REFUSED))?.run_dir;
    let mut files = Vec::new();
    for name in keys::run_files(role) {
        let p = run_dir.join(name);
        let b = fs::read(&p).map_err(|e| (exit::FAILURE, format!("{}: {e}", p.display())))?;
        files.push((name.to_string(), b));
    }
    let info = SessionInfo {
        run_id: a.node.run_id.unwrap_or(0),
        roles_hash: file.hash(),
        roles_toml: bytes,
        files,
    };
    node::sched::place(a.node.cpu.0).map_err(fail(exit::FAILURE))?;
    let z = zsession::open(&a.endpoint).map_err(fail(exit::FAILURE))?;
    let flags = Arc::new(Flags::default());
    let (tx, rx) = mpsc::channel::<Event>();

    // The session for the target; a target of another contract is refused here.
    let schema = a.schema.clone();
    let session_key = keys::link_key_with(&schema, "session", role);
    let answer = info.encode();
    let f = flags.clone();
    let qtx = tx.clone();
    let _queryable = z
        .declare_queryable(session_key.clone())
        .callback(move |q| {
            let theirs = q
                .payload()
                .map(|p| String::from_utf8_lossy(&p.to_bytes()).into_owned())
                .unwrap_or_default();
            if theirs == schema {
                let _ = q.reply(session_key.clone(), answer.clone()).wait();
            } else {
                let line = format!(
                    "refused the target: it runs the wire contract {theirs}, this rig {schema} (rebuild the target from the same ipc-types)"
                );
                let _ = q.reply_err(line.clone()).wait();
                *f.refused.lock().expect("lock") = Some(line);
                let _ = qtx.send(Event::Text {
                    what: "refused",
                    bytes: Vec::new(),
                });
            }
        })
        .wait()
        .map_err(|e| (exit::FAILURE, format!("zenoh queryable: {e}")))?;
    let _token = z
        .liveliness()
        .declare_token(keys::link_key_with(&a.schema, "alive/rig", role))
        .wait()
        .map_err(|e| (exit::FAILURE, format!("zenoh liveliness token: {e}")))?;

    // Target → rig: the role's output and heartbeat.
    let ins: Vec<Topic> = keys::output(role)
        .into_iter()
        .chain([Topic::Heartbeat(role)])
        .collect();
    let mut subs = Vec::new();
    for (i, t) in ins.iter().enumerate() {
        subs.push(
            subscribe_data(&z, keys::topic_key_with(&a.schema, *t), i, tx.clone())
                .map_err(fail(exit::FAILURE))?,
        );
    }
    subs.push(
        subscribe_text(
            &z,
            keys::link_key_with(&a.schema, "stats", role),
            "stats",
            tx.clone(),
        )
        .map_err(fail(exit::FAILURE))?,
    );
    subs.push(
        subscribe_text(
            &z,
            keys::link_key_with(&a.schema, "fault", role),
            "fault",
            tx.clone(),
        )
        .map_err(fail(exit::FAILURE))?,
    );
    subs.push(
        subscribe_text(
            &z,
            keys::link_key_with(&a.schema, "file", role),
            "file",
            tx.clone(),
        )
        .map_err(fail(exit::FAILURE))?,
    );
    subs.push(
        watch_peer(
            &z,
            keys::link_key_with(&a.schema, "alive/target", role),
            tx.clone(),
        )
        .map_err(fail(exit::FAILURE))?,
    );

    let ctx = InCtx {
        role,
        prefix: a.node.prefix.clone(),
        topics: ins,
        run_dir: run_dir.clone(),
        endpoint: a.endpoint.as_str().to_string(),
        flags: flags.clone(),
    };
    let inbound_thread = std::thread::Builder::new()
        .name("link-in".into())
        .spawn(move || ctx.run(rx))
        .map_err(|e| (exit::FAILURE, format!("starting the inbound thread: {e}")))?;

    let code = outbound_loop(a, &z, &flags);
    let _ = tx.send(Event::Quit);
    let joined = inbound_thread.join();
    drop(subs);
    let _ = z.close().wait();
    match (code, joined) {
        (Ok(c), Ok(Ok(()))) => Ok(c),
        (Err(e), _) => Err(e),
        (Ok(_), Ok(Err(e))) => Err((exit::FAILURE, e)),
        (Ok(_), Err(_)) => Err((exit::FAILURE, "the inbound thread panicked".into())),
    }
}

/// Rig → target: the role's inputs and run control, until the run ends.
fn outbound_loop(a: &BridgeArgs, z: &zenoh::Session, flags: &Arc<Flags>) -> Result<u8, Fail> {
    let role = a.role;
    let config = rig_config(&a.node.prefix).map_err(fail(exit::FAILURE))?;
    let node =
        create_node(&config, &node::process::node_name(role)).map_err(fail(exit::FAILURE))?;
    let mut outs: Vec<Box<dyn Outbound>> = Vec::new();
    for t in keys::inputs(role)
        .iter()
        .copied()
        .chain([Topic::RunControl])
    {
        let key = keys::topic_key_with(&a.schema, t);
        outs.push(if t == Topic::PlantState {
            // The per-tick input: its put time starts the round trip of its tick.
            let f = flags.clone();
            let clock = MonotonicClock::new().map_err(fail(exit::FAILURE))?;
            let hook: PrePut<PlantState> =
                Box::new(move |m: &PlantState| f.put_times.put(m.header.tick, clock.now_ns()));
            Box::new(
                Out::<PlantState>::open(&node, t, z, key, Some(hook))
                    .map_err(fail(exit::REFUSED))?,
            )
        } else {
            outbound(&node, t, z, key).map_err(fail(exit::REFUSED))?
        });
    }
    let control = outs.len() - 1;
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
        .attach_interval(REPEAT)
        .map_err(|e| (exit::FAILURE, format!("attaching the interval: {e:?}")))?;
    info!(
        "hil-link: {} on {}: standing in for the remote {} (start the target with: hil-link serve --role {} {} ...)",
        role.slug(),
        a.endpoint.as_str(),
        role.slug(),
        role.slug(),
        match &a.endpoint {
            Endpoint::Listen(e) => format!("--connect {}", e.replace("0.0.0.0", "<this host>")),
            Endpoint::Connect(e) => format!("--listen {e}"),
        }
    );
    let mut last_repeat = Instant::now();
    let mut ending: Option<(Instant, u8)> = None;
    let mut gone_at: Option<Instant> = None;
    loop {
        let r = ws
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(|e| (exit::FAILURE, format!("WaitSet: {e:?}")))?;
        if matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            return Ok(exit::SIGNALLED);
        }
        for o in &outs {
            o.pump(&clock).map_err(fail(exit::FAILURE))?;
        }
        if let Some(line) = flags.refused.lock().expect("lock").clone() {
            let _ = fs::write(
                node::process::fault_file(&run_dir_of(a), role),
                format!("{}: {line}\n", role.slug()),
            );
            return Err((exit::REFUSED, line));
        }
        if ending.is_none() {
            let mut code = None;
            outs[control].with_last(&mut |m| {
                if let Some(c) = m.and_then(|m| m.downcast_ref::<RunControl>()) {
                    if a.node.run_id.is_none_or(|id| id == c.run_id) {
                        code = match c.command() {
                            Some(RunCommand::Stop) => Some(exit::OK),
                            Some(RunCommand::Abort) => Some(exit::ABORTED),
                            _ => None,
                        };
                    }
                }
            });
            if let Some(code) = code {
                flags.ending.store(true, Ordering::SeqCst);
                ending = Some((Instant::now(), code));
            }
        }
        if last_repeat.elapsed() >= REPEAT {
            last_repeat = Instant::now();
            outs[control].repeat(&clock).map_err(fail(exit::FAILURE))?;
            if let Some(pid) = a.node.rig_pid {
                if !node::process::process_alive(pid) {
                    return Err((exit::ABORTED, format!("the rig (pid {pid}) is gone")));
                }
            }
        }
        if let Some((since, code)) = ending {
            // Done when the target's last report is in (it follows the role's files), or
            // a little after the target left without one, or after END_WAIT. Zenoh may
            // deliver the removal of its token before its last data (declarations travel at
            // a higher priority), hence the grace.
            let lost = flags.lost.load(Ordering::SeqCst);
            if flags.peer_gone.load(Ordering::SeqCst) && gone_at.is_none() {
                gone_at = Some(Instant::now());
            }
            let done = flags.last_report.load(Ordering::SeqCst)
                || gone_at.is_some_and(|t| t.elapsed() >= GONE_GRACE)
                || since.elapsed() >= END_WAIT
                || lost;
            if done {
                tracing::debug!(
                    "hil-link: {}: the end: last report {}, target gone {gone_at:?}, {:?} after the rig's Stop/Abort, lost {lost}",
                    role.slug(),
                    flags.last_report.load(Ordering::SeqCst),
                    since.elapsed()
                );
                return Ok(if lost { exit::FAULT } else { code });
            }
        }
    }
}

fn run_dir_of(a: &BridgeArgs) -> PathBuf {
    node::RoleFile::load(&a.node.config)
        .and_then(|f| f.run())
        .map(|r| r.run_dir)
        .unwrap_or_else(|_| PathBuf::from("."))
}

/// Target → rig: the inbound thread's context.
struct InCtx {
    role: Role,
    prefix: String,
    topics: Vec<Topic>,
    run_dir: PathBuf,
    endpoint: String,
    flags: Arc<Flags>,
}

impl InCtx {
    fn run(self, rx: mpsc::Receiver<Event>) -> Result<(), String> {
        let role = self.role;
        let config = rig_config(&self.prefix).map_err(|e| e.to_string())?;
        let node =
            create_node(&config, &node::process::node_name(role)).map_err(|e| e.to_string())?;
        let mut ins = Vec::new();
        for t in &self.topics {
            ins.push(inbound(&node, *t)?);
        }
        let hb_idx = ins.len() - 1;
        let clock = MonotonicClock::new().map_err(|e| e.to_string())?;
        let mut latency = Latency::default();
        let mut round_trip = Latency::default();
        let mut rejects = LinkRejects::default();
        let mut target = TargetStats::default();
        let mut last_hb: Option<Heartbeat> = None;
        let mut lost_line: Option<String> = None;
        let mut fault_written = false;
        loop {
            let ev = if lost_line.is_some() {
                match rx.recv_timeout(node::lockstep::HEARTBEAT_PERIOD) {
                    Ok(ev) => Some(ev),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            } else {
                match rx.recv() {
                    Ok(ev) => Some(ev),
                    Err(_) => break,
                }
            };
            match ev {
                Some(Event::Data {
                    idx,
                    payload,
                    stamp,
                }) => {
                    let now = clock.now_ns();
                    let bytes = payload.to_bytes();
                    if !ins[idx].decode(&bytes, now, &mut rejects) {
                        continue;
                    }
                    if let (true, Some(s)) = (is_tick_topic(ins[idx].topic()), stamp) {
                        latency.record(now.saturating_sub(s));
                    }
                    if idx != hb_idx {
                        if let Some(ns) = self.flags.put_times.round_trip(ins[idx].tick(), now) {
                            round_trip.record(ns);
                        }
                    }
                    if idx == hb_idx {
                        last_hb = ins[idx].msg().downcast_ref::<Heartbeat>().copied();
                        if lost_line.is_some() {
                            continue; // the link's own Faulted heartbeats stand now
                        }
                    }
                    ins[idx].publish()?;
                }
                Some(Event::Text {
                    what: "stats",
                    bytes,
                }) => {
                    if let Ok(s) = serde_json::from_slice::<TargetStats>(&bytes) {
                        if s.last {
                            self.flags.last_report.store(true, Ordering::SeqCst);
                        }
                        target = s;
                    }
                }
                Some(Event::Text {
                    what: "fault",
                    bytes,
                }) => {
                    // The target role's own fault line, for the rig's report.
                    let line = String::from_utf8_lossy(&bytes).into_owned();
                    let _ = fs::write(node::process::fault_file(&self.run_dir, role), line);
                    fault_written = true;
                }
                Some(Event::Text {
                    what: "file",
                    bytes,
                }) => {
                    // The role's part of the records, back from the target at its end.
                    match keys::decode_file(&bytes) {
                        Ok((name, b)) if keys::result_files(role).contains(&name) => {
                            fs::write(self.run_dir.join(&name), b)
                                .map_err(|e| format!("writing {name}: {e}"))?;
                        }
                        Ok((name, _)) => {
                            error!("hil-link: refused the file {name} from the target")
                        }
                        Err(e) => error!("hil-link: a file from the target: {e}"),
                    }
                }
                Some(Event::Text { .. }) => {}
                Some(Event::Peer(true)) => {
                    self.flags.peer_seen.store(true, Ordering::SeqCst);
                    self.flags.peer_gone.store(false, Ordering::SeqCst);
                }
                Some(Event::Peer(false)) => {
                    self.flags.peer_gone.store(true, Ordering::SeqCst);
                    let seen = self.flags.peer_seen.load(Ordering::SeqCst);
                    if seen && !self.flags.ending.load(Ordering::SeqCst) && lost_line.is_none() {
                        let tick = last_hb.map_or(0, |h| h.header.tick);
                        let line = format!(
                            "{}: link to the remote target lost after tick {tick}: its Zenoh session on {} closed or was silent for the lease ({LEASE_MS} ms)",
                            role.slug(),
                            self.endpoint
                        );
                        error!("hil-link: {line}");
                        if !fault_written {
                            let _ = fs::write(
                                node::process::fault_file(&self.run_dir, role),
                                format!("{line}\n"),
                            );
                        }
                        self.flags.lost.store(true, Ordering::SeqCst);
                        lost_line = Some(line);
                    }
                }
                Some(Event::Quit) => break,
                None => {}
            }
            if lost_line.is_some() {
                // Faulted heartbeats for the role, in place of the target's.
                let mut h = last_hb.unwrap_or_default();
                h.role = role.to_wire();
                h.state = ProcessState::Faulted.to_wire();
                h.pid = std::process::id();
                h.counter += 1;
                h.header = Header::new(h.header.tick, h.header.t_s, clock.now_ns(), h.counter);
                last_hb = Some(h);
                if let Some(m) = ins[hb_idx].msg().downcast_mut::<Heartbeat>() {
                    *m = h;
                }
                ins[hb_idx].publish()?;
            }
        }
        let report = LinkReport {
            role: role.slug().to_string(),
            endpoint: self.endpoint.clone(),
            to_target: target.to_target,
            to_rig: latency.summary(),
            round_trip: round_trip.summary(),
            rejected_here: (&rejects).into(),
            rejected_on_target: target.rejected,
            lost: lost_line.is_some(),
        };
        let text = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
        fs::write(LinkReport::path(&self.run_dir, role), text)
            .map_err(|e| format!("writing link-{}.json: {e}", role.slug()))?;
        Ok(())
    }
}
