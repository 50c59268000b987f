//! One lockstep process: its iceoryx2 node, heartbeat publisher and run-control subscriber,
//! the Start handshake, Stop/Abort handling and the health counters its heartbeats carry.
//!
//! Life cycle (what the rig relies on):
//! 1. [`Process::open`]: pin the CPU, create node `hil-<role>` on the rig prefix, open the
//!    heartbeat and run-control topics. The process then opens its own topics.
//! 2. [`Process::await_start`]: heartbeats `Starting` every [`HEARTBEAT_PERIOD`] until the
//!    rig's `Start` for this run arrives (run control keeps it as history, so a late joiner
//!    sees it). The rig sends Start only after every role's `Starting` heartbeat, i.e. after
//!    every process has created its ports: no tick sample can be lost before a subscriber
//!    connects.
//! 3. Running: the role's loop; [`Process::beat_if_due`] keeps the heartbeat going,
//!    [`Process::poll_control`] sees Stop/Abort.
//! 4. End: a `Stopping` (or `Faulted`) heartbeat, ports dropped, exit code of [`crate::exit`].

use core::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use ipc_types::{
    create_node, open_heartbeat, open_run_control, rig_config, Header, Heartbeat, ProcessState,
    RejectCounter, Role, RunCommand, RunControl, RunMode, TopicPublisher, TopicSubscriber,
};
use timing::{Clock, MonotonicClock};

use crate::cli::NodeArgs;
use crate::error::NodeError;
use crate::lockstep::HEARTBEAT_PERIOD;
use crate::wait::{waitset, Waiter};

/// Why a process stops before finishing its part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The rig's Stop (normal end of the run).
    Stop,
    /// The rig's Abort (a fault elsewhere).
    Abort,
    /// SIGTERM or SIGINT.
    Signal,
}

impl StopReason {
    /// The exit code for this reason.
    pub fn exit_code(self) -> u8 {
        match self {
            StopReason::Stop => crate::exit::OK,
            StopReason::Abort => crate::exit::ABORTED,
            StopReason::Signal => crate::exit::SIGNALLED,
        }
    }
}

/// The accepted Start of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Started {
    /// The rig's Start message.
    pub control: RunControl,
    /// Input deadline of the run (`input_deadline_s`).
    pub deadline: Duration,
}

impl Started {
    /// True for a real-time run (`RunMode::Realtime`).
    pub fn realtime(&self) -> bool {
        self.control.mode() == Some(RunMode::Realtime)
    }
}

/// Health counters of a process, carried by its heartbeats.
#[derive(Debug, Clone, Copy)]
pub struct Health {
    /// \[tick\] last tick handled.
    pub tick: u64,
    /// \[s\] its simulation time.
    pub t_s: f64,
    /// Life-cycle state.
    pub state: ProcessState,
    /// Messages rejected by validation (and stale ones), per reason.
    pub rejects: RejectCounter,
    /// Input deadlines missed.
    pub missed_deadlines: u64,
    /// Messages lost on the inputs (gaps in `header.seq`).
    pub lost_messages: u64,
    /// Real-time misses since the Start (the loop statistics' count; 0 in lockstep).
    pub rt_misses: u64,
    counter: u64,
    last_beat_ns: Option<u64>,
    /// \[ns\] the process's CPU time when it took the Start ([`Health::mark_start`]).
    cpu_at_start_ns: Option<u64>,
}

impl Default for Health {
    fn default() -> Self {
        Self {
            tick: 0,
            t_s: 0.0,
            state: ProcessState::Starting,
            rejects: RejectCounter::new(),
            missed_deadlines: 0,
            lost_messages: 0,
            rt_misses: 0,
            counter: 0,
            last_beat_ns: None,
            cpu_at_start_ns: None,
        }
    }
}

/// \[ns\] CPU time (user + system, all threads) this process has used
/// (`CLOCK_PROCESS_CPUTIME_ID`; a system call, not vDSO: read it per heartbeat, not per tick).
pub fn process_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant the kernel knows.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64).saturating_mul(1_000_000_000) + ts.tv_nsec as u64
}

impl Health {
    /// The heartbeat of `role`'s process `pid` with these counters at `now_ns` \[ns\]; counts
    /// it (the next one's `counter`) and remembers its time ([`Self::beat_due`]). **The
    /// heartbeat's content, written once:** every transport publishes what this returns.
    pub fn heartbeat(&mut self, role: Role, pid: u32, now_ns: u64) -> Heartbeat {
        let hb = Heartbeat {
            header: Header::new(self.tick, self.t_s, now_ns, self.counter),
            counter: self.counter,
            missed_deadlines: self.missed_deadlines,
            lost_messages: self.lost_messages,
            cpu_ns: self.cpu_since_start_ns(),
            rt_misses: self.rt_misses,
            rejected: self.rejects.as_array(),
            pid,
            role: role.to_wire(),
            state: self.state.to_wire(),
            reserved: [0; 2],
        };
        self.counter = self.counter.wrapping_add(1);
        self.last_beat_ns = Some(now_ns);
        hb
    }

    /// True when [`HEARTBEAT_PERIOD`] has passed since the last heartbeat at `now_ns` \[ns\]
    /// (or there was none).
    pub fn beat_due(&self, now_ns: u64) -> bool {
        self.last_beat_ns
            .is_none_or(|last| now_ns.saturating_sub(last) >= HEARTBEAT_PERIOD.as_nanos() as u64)
    }

    /// Marks the Start: the heartbeats' `cpu_ns` counts from here.
    pub fn mark_start(&mut self) {
        self.cpu_at_start_ns = Some(process_cpu_ns());
    }

    /// \[ns\] CPU time used since [`Self::mark_start`] (0 before it).
    pub fn cpu_since_start_ns(&self) -> u64 {
        self.cpu_at_start_ns
            .map_or(0, |s| process_cpu_ns().saturating_sub(s))
    }

    /// Counts the messages lost before a message with sequence number `seq` when `expected`
    /// was due next, and returns the next expected number. `rejected_between` messages of
    /// the same stream were received but rejected since the previous valid one: they are
    /// not lost (they are counted as rejected).
    pub fn account_seq(&mut self, expected: Option<u64>, seq: u64, rejected_between: u64) -> u64 {
        if let Some(e) = expected {
            if seq > e {
                let gap = (seq - e).saturating_sub(rejected_between);
                self.lost_messages = self.lost_messages.saturating_add(gap);
            }
        }
        seq.wrapping_add(1)
    }
}

/// A lockstep process's own ports (see the [module docs](self)).
pub struct Process {
    role: Role,
    prefix: String,
    run_id: Option<u64>,
    node: Node<ipc::Service>,
    heartbeat: TopicPublisher<Heartbeat>,
    control: TopicSubscriber<RunControl>,
    clock: MonotonicClock,
    pid: u32,
    rig_pid: Option<u32>,
    /// Where a fault's line goes besides stderr ([`fault_file`] in the role file's folder).
    fault_file: std::path::PathBuf,
}

/// True while process `pid` exists (`kill(pid, 0)`; EPERM: it exists, as another user's).
/// Allocation-free.
pub fn process_alive(pid: u32) -> bool {
    let Ok(p) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: signal 0 only checks that the process exists.
    let rc = unsafe { libc::kill(p, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// For a child about to `exec` (`CommandExt::pre_exec`): SIGTERM when the parent `parent`
/// (the thread of it that forked) dies (`PR_SET_PDEATHSIG`), and an error when it has died
/// already, i.e. before the `prctl` took effect (the child was re-parented: `getppid()` is
/// no longer `parent`). Async-signal-safe: two system calls, no allocation.
pub fn die_with_parent(parent: u32) -> std::io::Result<()> {
    // SAFETY: prctl(PR_SET_PDEATHSIG) and getppid take no pointers.
    unsafe {
        if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        if u32::try_from(libc::getppid()).ok() != Some(parent) {
            return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
        }
    }
    Ok(())
}

impl Process {
    /// Pins the CPU (`args.cpu`), creates node `hil-<role>` on `args.prefix` and opens the
    /// heartbeat (publisher) and run-control (subscriber) topics.
    pub fn open(role: Role, args: &NodeArgs) -> Result<Self, NodeError> {
        crate::sched::place(args.cpu.0)?;
        let config = rig_config(&args.prefix)?;
        let node = create_node(&config, &node_name(role))?;
        let heartbeat = open_heartbeat(&node, role)?.publisher()?;
        let control = open_run_control(&node)?.subscriber()?;
        let clock = MonotonicClock::new()?;
        Ok(Self {
            role,
            prefix: args.prefix.clone(),
            run_id: args.run_id,
            node,
            heartbeat,
            control,
            clock,
            pid: std::process::id(),
            rig_pid: args.rig_pid,
            fault_file: fault_file(
                args.config.parent().unwrap_or(std::path::Path::new(".")),
                role,
            ),
        })
    }

    /// The rig is gone (`--rig-pid` given and that process no longer exists).
    pub fn rig_gone(&self) -> Option<NodeError> {
        let pid = self.rig_pid?;
        (!process_alive(pid)).then_some(NodeError::RigGone { pid })
    }

    /// The role.
    pub fn role(&self) -> Role {
        self.role
    }
    /// The node (to open the role's topics on).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }
    /// The run-control subscriber (to put on the role's [`Waiter`]).
    pub fn control(&self) -> &TopicSubscriber<RunControl> {
        &self.control
    }
    /// \[ns\] CLOCK_MONOTONIC now.
    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    /// Publishes a heartbeat with `h`'s counters now. Every wait of the process beats at
    /// least every [`HEARTBEAT_PERIOD`], so this is also where it looks whether the rig is
    /// still there: [`NodeError::RigGone`] when it is not (one `kill(pid, 0)`).
    pub fn beat(&self, h: &mut Health) -> Result<(), NodeError> {
        if let Some(e) = self.rig_gone() {
            return Err(e);
        }
        let hb = h.heartbeat(self.role, self.pid, self.clock.now_ns());
        self.heartbeat.publish(&hb)?;
        Ok(())
    }

    /// Publishes a heartbeat if [`HEARTBEAT_PERIOD`] has passed since the last one (one clock
    /// read otherwise; allocation-free).
    pub fn beat_if_due(&self, h: &mut Health) -> Result<(), NodeError> {
        self.beat_if_due_at(h, self.clock.now_ns())
    }

    /// As [`Self::beat_if_due`] with the time `now_ns` \[ns\] already read.
    pub fn beat_if_due_at(&self, h: &mut Health, now_ns: u64) -> Result<(), NodeError> {
        if h.beat_due(now_ns) {
            self.beat(h)?;
        }
        Ok(())
    }

    /// Drains run control; returns Stop or Abort of `run_id` when one arrived. Starts (e.g.
    /// the history replay) and messages of other runs are ignored.
    pub fn poll_control(
        &self,
        run_id: u64,
        h: &mut Health,
    ) -> Result<Option<StopReason>, NodeError> {
        let mut out = None;
        while let Some(c) = self
            .control
            .receive(&mut h.rejects)
            .map_err(|e| NodeError::ipc("receiving run control", e))?
        {
            if c.run_id != run_id {
                continue;
            }
            match c.command() {
                Some(RunCommand::Stop) => out = out.or(Some(StopReason::Stop)),
                Some(RunCommand::Abort) => out = Some(StopReason::Abort),
                _ => {}
            }
        }
        Ok(out)
    }

    /// Waits for the rig's Start: heartbeats `Starting` meanwhile, accepts a Start (lockstep or
    /// real-time) of
    /// this process's run (`--run-id`, any when omitted) whose `scenario_hash` equals
    /// `config_hash` (the role file's hash), refuses a mismatching one. `Err(StopReason)`
    /// inside `Ok` when stopped first (signal, Stop/Abort).
    pub fn await_start(
        &self,
        h: &mut Health,
        config_hash: u64,
        timeout: Duration,
    ) -> Result<Result<Started, StopReason>, NodeError> {
        let ws = waitset()?;
        let waiter = Waiter::new(&ws, &[&self.control])?;
        let t0 = self.clock.now_ns();
        h.state = ProcessState::Starting;
        loop {
            while let Some(c) = self
                .control
                .receive(&mut h.rejects)
                .map_err(|e| NodeError::ipc("receiving run control", e))?
            {
                if self.run_id.is_some_and(|id| id != c.run_id) {
                    continue;
                }
                match c.command() {
                    Some(RunCommand::Start) => return accept_start(&c, config_hash).map(Ok),
                    Some(RunCommand::Stop) => return Ok(Err(StopReason::Stop)),
                    Some(RunCommand::Abort) => return Ok(Err(StopReason::Abort)),
                    None => {}
                }
            }
            self.beat_if_due(h)?;
            let waited = Duration::from_nanos(self.clock.now_ns().saturating_sub(t0));
            if waited >= timeout {
                return Err(NodeError::StartTimeout {
                    timeout_s: timeout.as_secs_f64(),
                    prefix: self.prefix.clone(),
                });
            }
            let out = waiter.wait(HEARTBEAT_PERIOD.min(timeout - waited))?;
            if out.signal {
                return Ok(Err(StopReason::Signal));
            }
        }
    }

    /// After a fault: publishes `Faulted` heartbeats until the rig's Abort/Stop, a signal,
    /// or `linger` passes, so the rig can read the state and the counters.
    pub fn linger_faulted(&self, run_id: u64, h: &mut Health, linger: Duration) {
        h.state = ProcessState::Faulted;
        let Ok(ws) = waitset() else { return };
        let Ok(waiter) = Waiter::new(&ws, &[&self.control]) else {
            return;
        };
        let t0 = self.clock.now_ns();
        loop {
            if self.beat(h).is_err() {
                return;
            }
            if !matches!(self.poll_control(run_id, h), Ok(None)) {
                return;
            }
            let waited = Duration::from_nanos(self.clock.now_ns().saturating_sub(t0));
            if waited >= linger {
                return;
            }
            match waiter.wait(HEARTBEAT_PERIOD.min(linger - waited)) {
                Ok(out) if !out.signal => {}
                _ => return,
            }
        }
    }
}

impl Process {
    /// The role finished its part of the run: heartbeats `Stopping` until the rig's Stop
    /// (exit 0), Abort, a signal, the rig's control port closing, or [`STOP_WAIT_MAX`].
    /// Returns the exit code.
    pub fn wait_for_stop(&self, run_id: u64, h: &mut Health) -> u8 {
        h.state = ProcessState::Stopping;
        let Ok(ws) = waitset() else {
            return crate::exit::FAILURE;
        };
        let Ok(waiter) = Waiter::new(&ws, &[&self.control]) else {
            return crate::exit::FAILURE;
        };
        let t0 = self.clock.now_ns();
        loop {
            if let Err(e) = self.beat(h) {
                return match e {
                    NodeError::RigGone { .. } => e.exit_code(),
                    _ => crate::exit::FAILURE,
                };
            }
            match self.poll_control(run_id, h) {
                Ok(Some(r)) => return r.exit_code(),
                Ok(None) => {}
                Err(_) => return crate::exit::FAILURE,
            }
            let waited = Duration::from_nanos(self.clock.now_ns().saturating_sub(t0));
            if waited >= STOP_WAIT_MAX {
                return crate::exit::OK;
            }
            match waiter.wait(HEARTBEAT_PERIOD) {
                Ok(out) if out.signal => return StopReason::Signal.exit_code(),
                Ok(out) if out.publisher_dropped(0) || out.publisher_dead(0) => {
                    // The rig is gone: nobody will send Stop.
                    return crate::exit::OK;
                }
                Ok(_) => {}
                Err(_) => return crate::exit::FAILURE,
            }
        }
    }

    /// Reports `err` (one line on stderr), publishes `Faulted` heartbeats until the rig
    /// stops the process (or [`crate::lockstep::FAULT_LINGER`]), and returns the exit code
    /// of the error.
    pub fn fault(&self, run_id: u64, h: &mut Health, err: &NodeError) -> u8 {
        if let NodeError::RigGone { .. } = err {
            crate::log::stderr_line(format_args!(
                "{}: at tick {}: {err}",
                self.role.slug(),
                h.tick
            ));
            return err.exit_code();
        }
        let line = fault_line(self.role, h.tick, err);
        crate::log::stderr_line(format_args!("{line}"));
        // Written before the first `Faulted` heartbeat, so the rig finds it for fault.json.
        if let Err(e) = std::fs::write(&self.fault_file, format!("{line}\n")) {
            crate::log::stderr_line(format_args!(
                "{}: {}: {e}",
                self.role.slug(),
                self.fault_file.display()
            ));
        }
        self.linger_faulted(run_id, h, crate::lockstep::FAULT_LINGER);
        err.exit_code()
    }
}

/// The rig's Start `c` taken by a process that loaded a role file of hash `config_hash`:
/// refused when the run was started with another file, or in a mode this build does not
/// know. **The Start's acceptance, written once** (every transport's process calls it).
pub fn accept_start(c: &RunControl, config_hash: u64) -> Result<Started, NodeError> {
    if c.scenario_hash != config_hash {
        return Err(NodeError::StartMismatch(format!(
            "run {} was started with role file hash {:016x}, this process loaded {:016x}",
            c.run_id, c.scenario_hash, config_hash
        )));
    }
    if c.mode().is_none() {
        return Err(NodeError::StartMismatch(format!(
            "run {} has an unknown mode {} (lockstep = {}, realtime = {})",
            c.run_id,
            c.mode,
            RunMode::Lockstep.to_wire(),
            RunMode::Realtime.to_wire()
        )));
    }
    Ok(Started {
        control: *c,
        deadline: Duration::from_secs_f64(c.input_deadline_s),
    })
}

/// The line a process prints, writes into its fault file and reports for a fault `err` at
/// tick `tick`: `<role>: fault at tick <k>: <err>`.
pub fn fault_line(role: Role, tick: u64, err: &NodeError) -> String {
    format!("{}: fault at tick {tick}: {err}", role.slug())
}

/// Longest a process that finished its part waits for the rig's Stop.
pub const STOP_WAIT_MAX: Duration = Duration::from_secs(30);

/// The file in the run folder `run_dir` where `role`'s process writes the line of its fault
/// (`fault-<role>.txt`, the line it prints on stderr): the rig puts it in `fault.json`.
pub fn fault_file(run_dir: &std::path::Path, role: Role) -> std::path::PathBuf {
    run_dir.join(format!("fault-{}.txt", role.slug()))
}

/// Node name of a role's process: `hil-<role>` (the rig recognises its processes by it).
pub fn node_name(role: Role) -> String {
    format!("hil-{}", role.slug())
}
