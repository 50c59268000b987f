//! The rig's watch over a run: the Start once every role has said `Starting`, then every
//! [`MONITOR_PERIOD`] the children's exits, their heartbeats (a `Faulted` state, or
//! silence), and dead nodes; the first of them is the run's [`Fault`]. Also Stop/Abort and
//! the escalation to SIGTERM/SIGKILL, the RunControl messages, and the memory samples.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use ipc_types::{
    Header, ProcessState, RejectCounter, Role, RunCommand, RunControl, RunMode, TopicPublisher,
};
use node::lockstep::HEARTBEAT_PERIOD;
use serde::Serialize;
use timing::{Clock, MonotonicClock};
use tracing::warn;

use super::output::{health_of, RoleHealth};
use super::resources::{sample_rss, RssTrack, RSS_FIRST_SAMPLE, RSS_PERIOD, RSS_WARM};
use super::spawn::Member;
use super::{KILL_GRACE, MONITOR_PERIOD, ROLES, SWEEP_PERIOD};

/// \[s\] silence after which a role's heartbeats count as stopped: two input deadlines,
/// at least one second.
pub fn heartbeat_timeout(deadline_s: f64) -> Duration {
    Duration::from_secs_f64((2.0 * deadline_s).max(1.0))
}

/// Silence after which a role is taken to have stopped answering when another role reports
/// a missed input deadline waiting for it (directly or further down the chain): half an
/// input deadline, at least three heartbeat periods. A live process beats every
/// [`HEARTBEAT_PERIOD`] while it waits; the one that stopped has been quiet for about a
/// whole deadline when the first wait downstream of it expires.
pub fn stopped_after(deadline_s: f64) -> Duration {
    Duration::from_secs_f64((0.5 * deadline_s).max(3.0 * HEARTBEAT_PERIOD.as_secs_f64()))
}

/// A fault of the run, as `fault.json` and the error line give it.
#[derive(Debug, Clone, Serialize)]
pub struct Fault {
    /// The role at fault (`plant`, `guidance`, `attitude`, `wheels`).
    pub role: String,
    /// Its process id, when known.
    pub pid: Option<u32>,
    /// What happened: `died` (killed by a signal), `exited` (non-zero or early exit),
    /// `faulted` (it reported a fault), `silent` (no heartbeat), `node-dead` (found dead).
    pub kind: String,
    /// One line of detail (`faulted`: the role's own line, e.g. `wheels: fault at tick 15:
    /// serial bus … offline for 6 ticks, more than [wheels.serial] max_offline_ticks = 5`).
    pub detail: String,
    /// \[tick\] the last tick of the run: the newest tick in the roles' last heartbeats
    /// (each carries the last tick its role handled, i.e. of the last data message it
    /// answered).
    pub tick: u64,
    /// \[ns\] CLOCK_MONOTONIC when the rig detected it.
    pub detected_monotonic_ns: u64,
    /// \[s\] since the Start.
    pub detected_after_start_s: f64,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.role)?;
        if let Some(p) = self.pid {
            write!(f, " (pid {p})")?;
        }
        write!(
            f,
            " {}: {} (run at tick {})",
            self.kind, self.detail, self.tick
        )
    }
}

/// The run failed with a fault (the error `rig run` ends with).
#[derive(Debug, thiserror::Error)]
#[error("fault: {fault}; stopped the other processes; records kept in {}", run_dir.display())]
pub struct RunFault {
    /// The fault.
    pub fault: Fault,
    /// The run folder.
    pub run_dir: PathBuf,
    /// The prefix of the run.
    pub prefix: String,
    /// Each role's last heartbeat.
    pub health: BTreeMap<String, RoleHealth>,
}

fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}{}", signal_name(s)),
        _ => "unknown status".into(),
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGKILL => " (SIGKILL)",
        libc::SIGTERM => " (SIGTERM)",
        libc::SIGSEGV => " (SIGSEGV)",
        libc::SIGABRT => " (SIGABRT)",
        libc::SIGINT => " (SIGINT)",
        _ => "",
    }
}

/// What every RunControl of a run carries besides the command.
#[derive(Debug, Clone, Copy)]
pub(super) struct RunParams {
    pub(super) run_id: u64,
    pub(super) hash: u64,
    pub(super) tick_start: u64,
    pub(super) tick_end: u64,
    pub(super) dt: f64,
    pub(super) deadline_s: f64,
    /// 0 in lockstep; the time scale in real time.
    pub(super) time_scale: f64,
}

fn run_control(p: &RunParams, command: RunCommand, seq: u64) -> RunControl {
    RunControl {
        header: Header::new(0, 0.0, 0, seq),
        run_id: p.run_id,
        scenario_hash: p.hash,
        tick_start: p.tick_start,
        tick_end: p.tick_end,
        control_period_s: p.dt,
        time_scale: p.time_scale,
        input_deadline_s: p.deadline_s,
        command: command.to_wire(),
        mode: if p.time_scale > 0.0 {
            RunMode::Realtime
        } else {
            RunMode::Lockstep
        }
        .to_wire(),
        reserved: [0; 6],
    }
}

/// Keeps the monitor off the CPUs of the chain when there is another one (its wake-ups
/// would preempt the chain); the children have pinned themselves already.
pub(super) fn keep_monitor_off_chain(
    realtime: Option<&node::realtime::RealtimeSection>,
    placement: node::Placement,
) {
    let mut chain_cpus: Vec<usize> = Vec::new();
    for r in ROLES {
        let own = realtime.and_then(|rt| rt.config.settings(r).cpu_affinity.clone());
        match (own, placement.cpu_of(r).0) {
            (Some(v), _) => chain_cpus.extend(v),
            (None, Some(c)) => chain_cpus.push(c),
            (None, None) => {}
        }
    }
    if !chain_cpus.is_empty() {
        if let Ok(cpus) = timing::rt::current_thread_affinity() {
            let others: Vec<usize> = cpus
                .into_iter()
                .filter(|x| !chain_cpus.contains(x))
                .collect();
            if !others.is_empty() {
                let _ = timing::rt::set_current_thread_affinity(&others);
            }
        }
    }
}

/// How the supervision of a run ended.
pub(super) enum Outcome {
    /// The plant exited cleanly after the Start.
    Finished {
        /// \[s\] from the Start to the plant's exit.
        loop_wall_s: f64,
    },
    /// A fault (see [`Fault`]).
    Fault(Fault),
    /// The rig itself got SIGTERM or SIGINT.
    Signal,
}

/// The rig's side of a run: the members, the RunControl publisher, the prefix's
/// configuration (for dead-node sweeps) and the memory samples.
pub(super) struct Rig {
    pub(super) members: Vec<Member>,
    pub(super) control: TopicPublisher<RunControl>,
    pub(super) config: iceoryx2::config::Config,
    pub(super) clock: MonotonicClock,
    pub(super) rejects: RejectCounter,
    pub(super) params: RunParams,
    pub(super) deadline_s: f64,
    pub(super) seq: u64,
    /// Per role: the VmRSS samples \[kB\].
    pub(super) rss: BTreeMap<String, RssTrack>,
    /// The first role that reported a fault, and when the rig saw it.
    pub(super) reported: Option<(usize, Instant)>,
    /// The run folder (where a faulted role writes its line).
    pub(super) dir: PathBuf,
    /// The progress line on a terminal (`rig run` without `--json`).
    pub(super) progress: Option<ProgressLine>,
}

/// The progress line of `rig run` on a terminal: simulated days, τ, ticks/s and ETA
/// ([`crate::live::LiveState::progress_line`]), from the heartbeats the monitor reads anyway
/// and an observer of the guidance command and run control (no per-tick topic), redrawn
/// every [`ProgressLine::EVERY`] on stderr.
pub(super) struct ProgressLine {
    watch: crate::live::Watch,
    state: crate::live::LiveState,
    last_seq: [Option<u64>; 4],
    drawn: Option<Instant>,
}

impl ProgressLine {
    /// Redraw period.
    pub(super) const EVERY: Duration = Duration::from_millis(500);

    /// Observers on `prefix`; `None` (and a warning) when they cannot be opened: the run
    /// goes on without a progress line.
    pub(super) fn open(prefix: &str) -> Option<Self> {
        match crate::live::Watch::open(prefix, "rig-progress", false, false) {
            Ok(watch) => Some(Self {
                watch,
                state: crate::live::LiveState::default(),
                last_seq: [None; 4],
                drawn: None,
            }),
            Err(e) => {
                warn!("rig: no progress line: {e:#}");
                None
            }
        }
    }

    fn update(&mut self, members: &[Member]) {
        for (i, m) in members.iter().enumerate().take(4) {
            if let (Some(h), Some(at)) = (m.last, m.last_at) {
                if self.last_seq[i] != Some(h.header.seq) {
                    self.last_seq[i] = Some(h.header.seq);
                    self.state.heartbeat(m.role, h, at);
                }
            }
        }
        let _ = self.watch.poll(&mut self.state);
        if self.drawn.is_none_or(|t| t.elapsed() >= Self::EVERY) {
            self.drawn = Some(Instant::now());
            let mut e = std::io::stderr().lock();
            let _ = write!(e, "\r\x1b[2K{}", self.state.progress_line());
            let _ = e.flush();
        }
    }

    /// Clears the line (before anything else is printed).
    fn clear(&mut self) {
        if self.drawn.take().is_some() {
            let mut e = std::io::stderr().lock();
            let _ = write!(e, "\r\x1b[2K");
            let _ = e.flush();
        }
    }
}

impl Rig {
    fn send(&mut self, command: RunCommand) -> anyhow::Result<()> {
        let msg = run_control(&self.params, command, self.seq);
        self.control.publish(&msg)?;
        self.seq += 1;
        Ok(())
    }

    /// The newest tick in the roles' last heartbeats.
    pub(super) fn newest_tick(&self) -> u64 {
        self.members
            .iter()
            .filter_map(|m| m.last.map(|h| h.header.tick))
            .max()
            .unwrap_or(0)
    }

    fn fault(&self, m: &Member, kind: &str, detail: String, start: Option<Instant>) -> Fault {
        Fault {
            role: m.role.slug().to_string(),
            pid: m.pid(),
            kind: kind.to_string(),
            detail,
            tick: self.newest_tick(),
            detected_monotonic_ns: self.clock.now_ns(),
            detected_after_start_s: start.map_or(0.0, |s| s.elapsed().as_secs_f64()),
        }
    }

    /// A child killed by SIGKILL after the Start that left a restart point of its role one
    /// generation newer than the restarts done ([`roles::restart::read_head`]): a
    /// scripted `role_restart`. Starts it again (with `grace` to heartbeat again) and
    /// returns true; any other exit returns false (a fault for the caller).
    fn scripted_restart(
        &mut self,
        i: usize,
        started: Option<Instant>,
        grace: Duration,
    ) -> anyhow::Result<bool> {
        use std::os::unix::process::ExitStatusExt;
        let m = &self.members[i];
        let killed = m.status.is_some_and(|s| s.signal() == Some(libc::SIGKILL));
        if started.is_none() || !killed {
            return Ok(false);
        }
        let p = match roles::restart::read_head(&self.dir, m.role) {
            Ok(Some(p)) if p.generation == m.restarts + 1 => p,
            Ok(_) => return Ok(false),
            Err(e) => {
                warn!("rig: {e}");
                return Ok(false);
            }
        };
        tracing::info!(
            "rig: {} killed at tick {} by its scripted role_restart (restart {}): starting it again",
            m.role.slug(),
            p.tick,
            p.generation
        );
        self.members[i].respawn(grace)?;
        let prefix = self.config.global.prefix.to_string();
        super::spawn::write_processes_json(&self.dir, &prefix, self.params.run_id, &self.members)?;
        Ok(true)
    }

    /// Lists the prefix's nodes; a dead one of a role (its resources removed) is a fault,
    /// unless it is the node of a process killed by a scripted restart.
    fn dead_member(
        &mut self,
        started: Option<Instant>,
        grace: Duration,
    ) -> anyhow::Result<Option<Fault>> {
        let s = node::stale::sweep(&self.config)?;
        for dead in s.removed.iter().chain(&s.failed) {
            if let Some(i) = self
                .members
                .iter()
                .position(|m| node::process::node_name(m.role) == dead.name)
            {
                if self.members[i]
                    .old_pids
                    .iter()
                    .any(|&p| i64::from(p) == i64::from(dead.pid))
                {
                    continue;
                }
                // Died since the exits were looked at: a scripted restart is not a fault.
                if self.members[i].poll_exit()?.is_some()
                    && self.scripted_restart(i, started, grace)?
                {
                    continue;
                }
                let m = &self.members[i];
                return Ok(Some(self.fault(
                    m,
                    "node-dead",
                    format!("its node was found dead (process {} gone)", dead.pid),
                    started,
                )));
            }
        }
        Ok(None)
    }

    /// Startup, Start, and monitoring until the plant's exit or a fault.
    pub(super) fn supervise(&mut self, start_timeout_s: f64) -> anyhow::Result<Outcome> {
        let r = self.supervise_inner(start_timeout_s);
        if let Some(p) = self.progress.as_mut() {
            p.clear();
        }
        // Its observers leave the prefix before the rig removes the prefix's files.
        self.progress = None;
        r
    }

    fn supervise_inner(&mut self, start_timeout_s: f64) -> anyhow::Result<Outcome> {
        let ws = node::wait::waitset()?;
        let _tick = ws
            .attach_interval(MONITOR_PERIOD)
            .map_err(|e| anyhow::anyhow!("attaching the monitor interval: {e:?}"))?;
        let t0 = Instant::now();
        let start_timeout = Duration::from_secs_f64(start_timeout_s);
        let hb_timeout = heartbeat_timeout(self.deadline_s);
        let mut started: Option<Instant> = None;
        let mut last_sweep = Instant::now();
        let mut last_rss: Option<Instant> = None;
        loop {
            if let Some(st) = started {
                self.sample_rss_when_due(st, &mut last_rss);
            }
            let r = ws
                .wait_and_process_once(|_| CallbackProgression::Continue)
                .map_err(|e| anyhow::anyhow!("rig WaitSet: {e:?}"))?;
            if matches!(
                r,
                WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
            ) {
                return Ok(Outcome::Signal);
            }
            // A restarted process subscribed to run control after the Start: iceoryx2 hands
            // it the Start (history) only when the publisher updates its connections.
            if self.members.iter().any(|m| m.restart_grace.is_some()) {
                self.control.update_connections().map_err(|e| {
                    anyhow::anyhow!("run control: connecting a restarted process: {e:?}")
                })?;
            }
            // Children first: an exit is the most precise diagnosis.
            if let Some(o) = self.check_exits(started, start_timeout)? {
                return Ok(o);
            }
            if let Some(f) = self.check_heartbeats(started, &mut last_sweep, start_timeout)? {
                return Ok(Outcome::Fault(f));
            }
            let f = match started {
                None => self.start_when_ready(t0, start_timeout, start_timeout_s, &mut started)?,
                Some(s) => self.silent_member(s, hb_timeout),
            };
            if let Some(f) = f {
                return Ok(Outcome::Fault(f));
            }
            if started.is_some() {
                // A late observer (`rig top`, iceoryx2's tools) gets the Start from the
                // history now, not at the Stop.
                let _ = self.control.update_connections();
            }
            if let (Some(p), Some(_)) = (self.progress.as_mut(), started) {
                p.update(&self.members);
            }
        }
    }

    /// The first memory sample once the loops run (their mlockall and first ticks done),
    /// then one every [`RSS_PERIOD`].
    fn sample_rss_when_due(&mut self, started: Instant, last_rss: &mut Option<Instant>) {
        let due = match *last_rss {
            None => started.elapsed() >= RSS_FIRST_SAMPLE,
            Some(t) => t.elapsed() >= RSS_PERIOD,
        };
        if due {
            *last_rss = Some(Instant::now());
            self.sample_rss(started.elapsed() >= RSS_WARM);
        }
    }

    /// A child that exited: the plant's clean exit after the Start finishes the run, any
    /// other exit is a fault.
    fn check_exits(
        &mut self,
        started: Option<Instant>,
        grace: Duration,
    ) -> anyhow::Result<Option<Outcome>> {
        // A loopback target that failed before the Start (during the run its bridge names
        // the cut link).
        if started.is_none() {
            let mut failed = None;
            for (i, m) in self.members.iter_mut().enumerate() {
                if let Some(c) = m.companion.as_mut() {
                    match c.try_wait() {
                        Ok(Some(st)) if !st.success() => failed = Some((i, st)),
                        _ => {}
                    }
                }
            }
            if let Some((i, st)) = failed {
                let detail = format!(
                    "its loopback target (hil-link serve) ended before the run started: {}",
                    describe(&st)
                );
                let f = self.fault(&self.members[i], "exited", detail, None);
                return Ok(Some(Outcome::Fault(f)));
            }
        }
        for i in 0..self.members.len() {
            let Some(status) = self.members[i].poll_exit()? else {
                continue;
            };
            if self.scripted_restart(i, started, grace)? {
                continue;
            }
            let m = &self.members[i];
            if m.role == Role::Plant && status.success() {
                if started.is_none() {
                    let f = self.fault(m, "exited", "before the run started".into(), None);
                    return Ok(Some(Outcome::Fault(f)));
                }
                // Read the plant's final heartbeat for the report.
                let mut rj = RejectCounter::new();
                let _ = self.members[i].drain(&mut rj);
                let s = started.map_or(0.0, |s| s.elapsed().as_secs_f64());
                return Ok(Some(Outcome::Finished { loop_wall_s: s }));
            }
            let when = if started.is_some() {
                "during the run"
            } else {
                "before the run started"
            };
            let kind = if status.code().is_some() {
                "exited"
            } else {
                "died"
            };
            let f = self.fault(m, kind, format!("{} {when}", describe(&status)), started);
            return Ok(Some(Outcome::Fault(f)));
        }
        Ok(None)
    }

    /// Drains every heartbeat; a reported fault, or a dead node (looked for every
    /// [`SWEEP_PERIOD`] and whenever a fault is reported), is the run's fault.
    fn check_heartbeats(
        &mut self,
        started: Option<Instant>,
        last_sweep: &mut Instant,
        grace: Duration,
    ) -> anyhow::Result<Option<Fault>> {
        let mut rejects = std::mem::take(&mut self.rejects);
        let mut reporter = None;
        for i in 0..self.members.len() {
            if self.members[i].drain(&mut rejects)? && reporter.is_none() {
                reporter = Some(i);
            }
        }
        self.rejects = rejects;
        if let (Some(i), None) = (reporter, self.reported) {
            self.reported = Some((i, Instant::now()));
        }
        // A reported fault is usually a symptom (an input went silent): look for a dead
        // node first, so the fault names the cause.
        if reporter.is_some() || last_sweep.elapsed() >= SWEEP_PERIOD {
            *last_sweep = Instant::now();
            if let Some(f) = self.dead_member(started, grace)? {
                return Ok(Some(f));
            }
        }
        let Some((i, at)) = self.reported else {
            return Ok(None);
        };
        // A missed input deadline: the role that stopped answering is up the chain of
        // waits, silent; the reporter is only its first victim.
        if self.members[i].last.is_some_and(|h| h.missed_deadlines > 0) {
            let threshold = stopped_after(self.deadline_s);
            if let Some(f) = self.stopped_upstream(i, threshold, started) {
                return Ok(Some(f));
            }
            if at.elapsed() < threshold {
                return Ok(None); // its silence may not be long enough yet
            }
        }
        let m = &self.members[i];
        Ok(Some(self.fault(
            m,
            "faulted",
            self.reported_line(m),
            started,
        )))
    }

    /// The line a faulted role wrote with its fault ([`node::process::fault_file`]; the
    /// same it printed), or a pointer to its stderr when it wrote none.
    fn reported_line(&self, m: &Member) -> String {
        std::fs::read_to_string(node::process::fault_file(&self.dir, m.role))
            .ok()
            .and_then(|t| t.lines().next().map(str::to_string))
            .filter(|l| !l.is_empty())
            .unwrap_or_else(|| {
                "reported a fault (its line above names the input and the tick)".into()
            })
    }

    /// The role that stopped answering behind `reporter`'s missed input deadline: going up
    /// the chain of waits from `reporter` ([`roles::awaited_roles`]: whose output each role
    /// waits for), the first running role silent for at least `threshold`, as a `silent`
    /// fault naming the waits that led to it.
    fn stopped_upstream(
        &self,
        reporter: usize,
        threshold: Duration,
        started: Option<Instant>,
    ) -> Option<Fault> {
        let start = self.members[reporter].role;
        // (role, the role that waited for it)
        let mut queue: std::collections::VecDeque<(Role, Role)> = roles::awaited_roles(start)
            .into_iter()
            .map(|r| (r, start))
            .collect();
        let mut waited_by: Vec<(Role, Role)> = Vec::new();
        while let Some((r, by)) = queue.pop_front() {
            if r == start || waited_by.iter().any(|(x, _)| *x == r) {
                continue;
            }
            waited_by.push((r, by));
            let Some(m) = self.members.iter().find(|m| m.role == r) else {
                continue;
            };
            // A role up the chain that reported a fault of its own (not a missed input
            // deadline: a link to its target lost, a bad input) is the cause. It may have
            // reported after the reporter, whose wait for it expired first.
            if m.last.is_some_and(|h| {
                h.state() == Some(ProcessState::Faulted) && h.missed_deadlines == 0
            }) {
                return Some(self.fault(m, "faulted", self.reported_line(m), started));
            }
            let answering = m.status.is_some()
                || m.last
                    .and_then(|h| h.state())
                    .is_some_and(|st| matches!(st, ProcessState::Stopping | ProcessState::Faulted));
            let quiet = m.last_at.map_or(Duration::ZERO, |t| t.elapsed());
            if !answering && quiet >= threshold {
                // The waits from the reporter to `r`, in order.
                let (mut chain, mut cur) = (vec![r], r);
                while cur != start {
                    let Some(&(_, by)) = waited_by.iter().find(|(x, _)| *x == cur) else {
                        break;
                    };
                    chain.push(by);
                    cur = by;
                }
                chain.reverse();
                // "a missed its input deadline waiting for b, b for c, ..."
                let waits: Vec<String> = chain
                    .windows(2)
                    .enumerate()
                    .map(|(k, w)| {
                        let how = if k == 0 {
                            " missed its input deadline waiting"
                        } else {
                            ""
                        };
                        format!("{}{how} for {}", w[0].slug(), w[1].slug())
                    })
                    .collect();
                return Some(self.fault(
                    m,
                    "silent",
                    format!(
                        "stopped answering: no heartbeat for {:.2} s and its output is missing ({})",
                        quiet.as_secs_f64(),
                        waits.join(", ")
                    ),
                    started,
                ));
            }
            queue.extend(roles::awaited_roles(r).into_iter().map(|u| (u, r)));
        }
        None
    }

    /// Before the Start: sends it once every role has sent a heartbeat (and sets
    /// `started`); a role still silent after `start_timeout` (`start_timeout_s`) is a fault.
    fn start_when_ready(
        &mut self,
        t0: Instant,
        start_timeout: Duration,
        start_timeout_s: f64,
        started: &mut Option<Instant>,
    ) -> anyhow::Result<Option<Fault>> {
        if self.members.iter().all(|m| m.last.is_some()) {
            // Every process has its ports: every file of the prefix exists, and each must be
            // owner-only (node creation already fixed iceoryx2's 0666 management file).
            let prefix = self.config.global.prefix.to_string();
            for (p, mode) in ipc_types::owner::restrict_prefix_files(&prefix) {
                warn!(
                    "rig: {} was mode {mode:04o}: made owner-only (0600)",
                    p.display()
                );
            }
            self.send(RunCommand::Start)?;
            *started = Some(Instant::now());
            for m in &mut self.members {
                m.last_at = Some(Instant::now());
            }
        } else if t0.elapsed() >= start_timeout {
            let missing: Vec<&Member> = self.members.iter().filter(|m| m.last.is_none()).collect();
            let m = missing[0];
            let names: Vec<&str> = missing.iter().map(|m| m.role.slug()).collect();
            let detail = format!(
                "no heartbeat within {start_timeout_s} s ({}{})",
                names.join(", "),
                if m.external {
                    ": start the external process with the command printed above"
                } else {
                    ""
                }
            );
            return Ok(Some(self.fault(m, "silent", detail, None)));
        }
        Ok(None)
    }

    /// After the Start: a role (not yet stopping) silent for `hb_timeout` is a fault; a
    /// restarted one may be silent until its restart grace ends.
    fn silent_member(&self, started: Instant, hb_timeout: Duration) -> Option<Fault> {
        for m in &self.members {
            if let Some(g) = m.restart_grace {
                if Instant::now() < g {
                    continue;
                }
                return Some(self.fault(
                    m,
                    "silent",
                    format!(
                        "no heartbeat within the start timeout after its scripted restart {}",
                        m.restarts
                    ),
                    Some(started),
                ));
            }
            let quiet = m.last_at.map_or(started.elapsed(), |t| t.elapsed());
            let done = m
                .last
                .and_then(|h| h.state())
                .is_some_and(|st| st == ProcessState::Stopping);
            if quiet >= hb_timeout && !done {
                return Some(self.fault(
                    m,
                    "silent",
                    format!("no heartbeat for {:.2} s", quiet.as_secs_f64()),
                    Some(started),
                ));
            }
        }
        None
    }

    /// Sends `command` (Stop or Abort) and waits for the children: SIGTERM after
    /// [`KILL_GRACE`], SIGKILL after another.
    pub(super) fn stop_all(&mut self, command: RunCommand) {
        let _ = self.send(command);
        let t0 = Instant::now();
        let mut termed = false;
        loop {
            let mut running = 0;
            for m in &mut self.members {
                if m.poll_exit().ok().flatten().is_none() && m.child.is_some() {
                    running += 1;
                }
            }
            if running == 0 {
                break;
            }
            let waited = t0.elapsed();
            if !termed && waited >= KILL_GRACE {
                termed = true;
                for m in &self.members {
                    if let (Some(c), None) = (&m.child, m.status) {
                        // SAFETY: plain kill(2) on our own child's pid.
                        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
                    }
                }
            }
            if waited >= 2 * KILL_GRACE {
                for m in &mut self.members {
                    if let (Some(c), None) = (m.child.as_mut(), m.status) {
                        let _ = c.kill();
                        m.status = c.wait().ok();
                    }
                }
                break;
            }
            std::thread::sleep(MONITOR_PERIOD);
        }
        let mut rejects = RejectCounter::new();
        for m in &mut self.members {
            let _ = m.drain(&mut rejects);
        }
        // The loopback targets end with their role (Stop or Abort reached them over the
        // link, or the link closed with the bridge): reaped, or killed after the grace.
        for m in &mut self.members {
            if let Some(c) = m.companion.as_mut() {
                let t0 = Instant::now();
                while c.try_wait().ok().flatten().is_none() && t0.elapsed() < KILL_GRACE {
                    std::thread::sleep(MONITOR_PERIOD);
                }
                if c.try_wait().ok().flatten().is_none() {
                    let _ = c.kill();
                }
                let _ = c.wait();
            }
        }
    }

    /// Reads every running child's VmRSS (kB) into `rss`; `warm`: the run is past
    /// [`RSS_WARM`].
    fn sample_rss(&mut self, warm: bool) {
        for m in &self.members {
            let (Some(c), None) = (&m.child, m.status) else {
                continue;
            };
            sample_rss(&mut self.rss, m.role.slug(), c.id(), warm);
        }
    }

    /// Each role's last heartbeat, as `health.json` gives it.
    pub(super) fn health(&self) -> BTreeMap<String, RoleHealth> {
        self.members
            .iter()
            .filter_map(|m| m.last.map(|h| (m.role.slug().to_string(), health_of(&h))))
            .collect()
    }

    /// Per role: the memory samples \[kB\] taken during the run.
    pub(super) fn rss_kb(&self) -> BTreeMap<String, super::RssKb> {
        self.rss.iter().map(|(k, v)| (k.clone(), v.kb)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heartbeat_timeout_is_two_deadlines_at_least_a_second() {
        assert_eq!(heartbeat_timeout(0.1), Duration::from_secs(1));
        assert_eq!(heartbeat_timeout(2.0), Duration::from_secs(4));
    }
}
