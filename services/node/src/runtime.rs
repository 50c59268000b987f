//! The role runtime: everything a rig process does around its [`Role`], written once.
//!
//! [`serve`] loads the role file, builds the role, opens the process's ports, waits for the
//! rig's Start, checks the segment tick against it and runs one of three loops:
//!
//! | loop | roles | what it owns |
//! |---|---|---|
//! | [`lockstep`] | every-tick roles (plant, attitude, wheels) | input of tick k awaited with the run's deadline; the command in force or awaited when due; end-of-run rule ([`Tick::new`]) |
//! | [`realtime`] | every-tick roles | the plant on the absolute-deadline grid ([`timing::Pacer`]) with zero-order hold of late telemetry; the others on the newest input; statistics and `timing-<role>.json` |
//! | [`when_due`] | guidance ([`InputUse::WhenDue`]) | reading states late on purpose (far/near waits, see below), both modes |
//!
//! Heartbeats, Stop/Abort, signals, faults (`Faulted` heartbeats, one line on stderr) and
//! header stamping are done here too. The in-process driver (`roles::InProcess`) calls the
//! same [`Role::lead`]/[`Role::after_lead`]/[`Role::step`]/[`Role::finish`] in the ring
//! order, with the same
//! [`Tick`], so a lockstep run through the processes equals it by construction.
//!
//! **Guidance's far/near waits.** Guidance needs the state only at its sampling ticks, and
//! the chain cannot pass one without it (attitude waits for the command there). Far from the
//! next sampling tick (expected later than [`NEAR_WINDOW`] at the observed tick rate) it
//! takes a timed sleep of at most [`FAR_SLEEP_MAX`] with only run control attached, its
//! state listener left "notified" (the plant's per-tick notify then costs one atomic
//! operation); near it, every state wakes it. Lateness costs latency, never a value.

use std::time::{Duration, Instant};

use ipc_types::{
    open_guidance_command, open_topic, GuidanceCommand, Header, ProcessState, Topic,
    TopicPublisher, TopicSubscriber, WirePayload,
};
use timing::{Clock, DeadlineMonitor, MonotonicClock, OverrunPolicy, Pacer};

use crate::config::{RoleFile, RunSection};
use crate::error::{exit, NodeError};
use crate::lockstep::{
    check_arrived_command, command_due, is_replayed_command, no_command_in_force, refresh_command,
    tick_time_s, CommandSlot, HEARTBEAT_PERIOD,
};
use crate::process::{Health, Process, Started, StopReason};
use crate::realtime::{
    prepare_thread, wait_inputs_until, ArrivalGrid, FollowPlan, RealtimeSection, RtRecorder,
};
use crate::role::{CommandUse, InputUse, Role, RunEnd, Tick};
use crate::wait::{waitset, Awaited, Idle, Input, WaitStrategy, Waiter};
use crate::NodeArgs;

/// Guidance: switch to per-state wake-ups when the next sampling tick is expected within this.
pub const NEAR_WINDOW: Duration = Duration::from_millis(2);
/// Guidance: longest timed sleep while far from the next sampling tick.
pub const FAR_SLEEP_MAX: Duration = Duration::from_millis(20);
/// Shortest timed sleep worth taking (the WaitSet's epoll timeout has 1 ms granularity).
pub const FAR_SLEEP_MIN: Duration = Duration::from_millis(1);

/// The role that publishes `topic` (for deadline and fault messages).
pub fn publisher_of(topic: Topic) -> ipc_types::Role {
    match topic {
        Topic::PlantState => ipc_types::Role::Plant,
        Topic::GuidanceCommand => ipc_types::Role::Guidance,
        Topic::TorqueCommand => ipc_types::Role::Attitude,
        Topic::WheelTelemetry => ipc_types::Role::Wheels,
        Topic::Heartbeat(r) => r,
        Topic::RunControl => ipc_types::Role::Rig,
    }
}

/// Runs a role process to its end and returns its exit code: loads `args.config`, builds
/// the role with `build` (from the role file and its `[run]` section), opens the ports,
/// waits for the Start and runs the role's loop. An error before the Start is printed as
/// one line `<role>: error: …` and ends the process with its exit code.
pub fn serve<R: Role>(
    args: &NodeArgs,
    build: impl FnOnce(&RoleFile, &RunSection) -> Result<R, NodeError>,
) -> std::process::ExitCode {
    crate::log::init(R::ID.slug(), args.log_level.as_deref());
    let code = match serve_inner(args, build) {
        Ok(c) => c,
        Err(e) => {
            crate::log::stderr_line(format_args!("{}: error: {e}", R::ID.slug()));
            e.exit_code()
        }
    };
    // The ports and the node are closed now. Without the rig nobody removes what it left
    // (its dead node, the prefix's files): the last process of the run to get here does.
    if args
        .rig_pid
        .is_some_and(|p| !crate::process::process_alive(p))
    {
        if let Some(s) = crate::stale::remove_prefix_leftovers(&args.prefix) {
            tracing::info!(
                "{}: the rig is gone; removed what it left on prefix {} ({} dead node(s))",
                R::ID.slug(),
                args.prefix,
                s.removed.len()
            );
        }
    }
    crate::log::flush();
    std::process::ExitCode::from(code)
}

/// No role-specific command-line options.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct NoArgs {}

/// A role binary's command line: the common options, the test hooks, the role's own.
#[derive(clap::Parser, Debug)]
struct Cli<A: clap::Args> {
    #[command(flatten)]
    node: NodeArgs,
    #[command(flatten)]
    hooks: crate::hooks::HookArgs,
    #[command(flatten)]
    role: A,
}

/// The whole `main` of a role binary: parses the command line (common options, hidden test
/// hooks, the role's own options `A`), builds the role with `build` and [`serve`]s it
/// wrapped in [`crate::hooks::Hooked`]; `corrupt` makes the corrupted output of
/// `--inject-nan-at-tick`.
pub fn main<R: Role, A: clap::Args>(
    about: &'static str,
    corrupt: fn(&mut R::Output),
    build: impl FnOnce(&A, &NodeArgs, &RoleFile, &RunSection) -> Result<R, NodeError>,
) -> std::process::ExitCode {
    use clap::{CommandFactory, FromArgMatches};
    let cmd = Cli::<A>::command().name(R::ID.slug()).about(about);
    let cli = match Cli::<A>::from_arg_matches(&cmd.get_matches()) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    serve(&cli.node, |file, run| {
        let role = build(&cli.role, &cli.node, file, run)?;
        Ok(crate::hooks::Hooked::new(role, cli.hooks.clone(), corrupt))
    })
}

/// The ports of a role's process.
struct Ports<R: Role> {
    input: TopicSubscriber<R::Input>,
    output: TopicPublisher<R::Output>,
    command: Option<TopicSubscriber<GuidanceCommand>>,
}

/// One run as the loops see it.
struct Run<'a, R: Role> {
    proc: &'a Process,
    ports: &'a Ports<R>,
    run: &'a RunSection,
    started: &'a Started,
    run_id: u64,
    tick_end: u64,
    /// How long a lockstep wait may last while a scripted restart is at hand
    /// ([`Role::awaits_restart`]): the start timeout, as for the first start.
    restart_deadline: Duration,
}

impl<R: Role> Run<'_, R> {
    fn fault(&self, h: &mut Health, e: &NodeError) -> u8 {
        self.proc.fault(self.run_id, h, e)
    }
    fn stopped(&self, h: &mut Health, r: StopReason) -> u8 {
        h.state = ProcessState::Stopping;
        let _ = self.proc.beat(h);
        r.exit_code()
    }
    /// Stamps `out` as the message of tick `tick` at `t_s` and publishes it (after the
    /// role's test-hook message, if any).
    fn publish(
        &self,
        role: &mut R,
        t: &Tick,
        out: &mut R::Output,
        seq: &mut u64,
        stamp_ns: u64,
    ) -> Result<(), NodeError> {
        if let Some(mut bad) = role.before_publish(t, out) {
            *bad.header_mut() = Header::new(t.tick, t.t_s, stamp_ns, *seq);
            self.ports.output.publish_unchecked(&bad)?;
            *seq += 1;
        }
        *out.header_mut() = Header::new(t.tick, t.t_s, stamp_ns, *seq);
        self.ports.output.publish(out)?;
        *seq += 1;
        Ok(())
    }
}

impl<R: Role> Run<'_, R> {
    /// A restarted process first finishes the tick it was killed at ([`Role::resume`]):
    /// publishes that tick's output and returns the tick (`None`: not a restarted process).
    fn resume(
        &self,
        role: &mut R,
        h: &mut Health,
        cmd: &mut CommandSlot,
        out: &mut R::Output,
        seq: &mut u64,
    ) -> Result<Option<Tick>, NodeError> {
        let Some(tk) = role.resume(self.run.control_period_s, self.tick_end, cmd, out)? else {
            return Ok(None);
        };
        self.publish(role, &tk, out, seq, self.proc.now_ns())?;
        h.tick = tk.tick;
        h.t_s = tk.t_s;
        tracing::info!("{}: restarted; finished tick {}", R::ID.slug(), tk.tick);
        Ok(Some(tk))
    }
}

fn serve_inner<R: Role>(
    args: &NodeArgs,
    build: impl FnOnce(&RoleFile, &RunSection) -> Result<R, NodeError>,
) -> Result<u8, NodeError> {
    let file = RoleFile::load(&args.config)?;
    let run = file.run()?;
    let mut role = build(&file, &run)?;
    let segment = crate::segment::start(&file)?;
    let proc = Process::open(R::ID, args)?;
    let ports = Ports::<R> {
        input: open_topic(proc.node(), R::INPUT_TOPIC)?.subscriber()?,
        output: open_topic(proc.node(), R::OUTPUT_TOPIC)?.publisher()?,
        command: match R::COMMAND {
            CommandUse::Ignore => None,
            _ => Some(open_guidance_command(proc.node())?.subscriber()?),
        },
    };
    let mut h = Health::default();
    let timeout = Duration::from_secs_f64(args.start_timeout_s);
    let started = match proc.await_start(&mut h, file.hash(), timeout)? {
        Ok(s) => s,
        Err(r) => return Ok(r.exit_code()),
    };
    let r = Run {
        proc: &proc,
        ports: &ports,
        run: &run,
        started: &started,
        run_id: started.control.run_id,
        tick_end: started.control.tick_end,
        restart_deadline: timeout,
    };
    let rt = match check_start(&file, segment.as_ref(), &started) {
        Ok(rt) => rt,
        Err(e) => return Ok(r.fault(&mut h, &e)),
    };
    h.state = ProcessState::Running;
    h.mark_start();
    proc.beat(&mut h)?;
    let mut cmd = CommandSlot::new(segment.and_then(|s| s.cmd));
    if rt.is_none() {
        if let Err(e) = crate::sched::enter_lockstep_priority(r.run.lockstep_priority) {
            return Ok(r.fault(&mut h, &e));
        }
    }
    let code = match (R::INPUT, rt) {
        (InputUse::WhenDue, rt) => when_due(&r, &mut role, &mut h, rt.as_ref()),
        (InputUse::EveryTick, None) => lockstep(&r, &mut role, &mut h, &mut cmd),
        (InputUse::EveryTick, Some(rt)) => realtime(&r, &mut role, &mut h, &mut cmd, &rt),
    };
    code.or_else(|e| Ok(r.fault(&mut h, &e)))
}

/// The checks of an accepted Start against the role file `file` (its `[segment]` start
/// `segment`), for every role and transport: the Start's first tick is the segment's (0
/// without one), and its mode and time scale are the file's. Returns the `[realtime]`
/// section of a real-time run.
pub fn check_start(
    file: &RoleFile,
    segment: Option<&crate::segment::SegmentStart>,
    started: &Started,
) -> Result<Option<RealtimeSection>, NodeError> {
    let seg_tick = segment.map_or(0, |s| s.tick);
    if started.control.tick_start != seg_tick {
        return Err(NodeError::StartMismatch(format!(
            "run {} starts at tick {}, the role file's segment at tick {seg_tick}",
            started.control.run_id, started.control.tick_start
        )));
    }
    crate::realtime::section_for(file, started)
}

/// The lockstep loop of an every-tick role (see the [module docs](self) and
/// [`crate::lockstep`]). Allocation-free per tick.
fn lockstep<R: Role>(
    r: &Run<'_, R>,
    role: &mut R,
    h: &mut Health,
    cmd: &mut CommandSlot,
) -> Result<u8, NodeError> {
    let (proc, ports, run_id) = (r.proc, r.ports, r.run_id);
    let dt = r.run.control_period_s;
    let ws = waitset()?;
    let awaits_cmd = R::COMMAND == CommandUse::AwaitWhenDue;
    let waiter = match (&ports.command, awaits_cmd) {
        (Some(c), true) => Waiter::new(&ws, &[&ports.input, c, proc.control()])?,
        _ => Waiter::new(&ws, &[&ports.input, proc.control()])?,
    }
    .with_strategy(r.run.wait);
    let control = if awaits_cmd { 2 } else { 1 };
    let mut input = Input::new(&ports.input, 0, publisher_of(R::INPUT_TOPIC));
    let mut cmd_in = ports
        .command
        .as_ref()
        .map(|c| Input::new(c, 1, ipc_types::Role::Guidance));
    let mut out = R::Output::default();
    let mut seq = 0u64;
    let mut tick = r.started.control.tick_start;
    let mut deadline = None; // armed after the first tick
    if let Some(tk) = r.resume(role, h, cmd, &mut out, &mut seq)? {
        if tk.last {
            return Ok(proc.wait_for_stop(run_id, h));
        }
        tick = tk.tick + 1;
        deadline = Some(r.started.deadline);
    }
    let mut rejected_before = 0u64;
    let mut reached_cutoff = false;
    let wall = Instant::now();
    loop {
        if R::SOURCE && tick >= r.tick_end {
            break;
        }
        let t_grid = tick_time_s(tick, dt);
        if R::SOURCE {
            let mut lead = Tick::new(tick, t_grid, dt, r.tick_end, None);
            lead.rejected_inputs = h.rejects.total() != rejected_before;
            rejected_before = h.rejects.total();
            role.lead(&lead, &mut out)?;
            *out.header_mut() = Header::new(tick, t_grid, proc.now_ns(), seq);
            ports.output.publish(&out)?;
            seq += 1;
            role.after_lead()?;
        }
        // A restart up the chain: its death is not a fault, its silence allowed for.
        let restart = role.awaits_restart(None);
        input.set_restarting(restart);
        let d = deadline.map(|d| if restart { r.restart_deadline } else { d });
        let m = match input.await_tick(proc, h, &waiter, control, run_id, tick, d)? {
            Awaited::Got(m) => m,
            Awaited::Stopped(s) => return Ok(r.stopped(h, s)),
            Awaited::UpstreamGone if R::SOURCE => {
                return Err(NodeError::Protocol(format!(
                    "{} closed {} before tick {tick}",
                    publisher_of(R::INPUT_TOPIC).slug(),
                    R::INPUT_TOPIC.service_name()
                )))
            }
            Awaited::UpstreamGone => return Ok(proc.wait_for_stop(run_id, h)),
        };
        let t = if R::SOURCE { t_grid } else { m.header().t_s };
        match (R::COMMAND, cmd_in.as_mut()) {
            (CommandUse::InForce, Some(c)) => {
                if let Some(e) =
                    refresh_command(c.subscriber(), &mut h.rejects, cmd, tick, "answering")?
                {
                    return Err(e);
                }
            }
            (CommandUse::AwaitWhenDue, Some(c)) => {
                // A command still buffered for another tick was published after that tick
                // was answered: guidance and attitude disagree on the sampling times.
                let due = command_due(cmd.get(), t);
                if take_new_command(c, h, cmd)? {
                    check_arrived_command(cmd.scratch(), tick, due)?;
                    cmd.install();
                } else if due {
                    let restart = role.awaits_restart(Some(&m));
                    c.set_restarting(restart);
                    let d = Some(if restart {
                        r.restart_deadline
                    } else {
                        r.started.deadline
                    });
                    match c.await_tick(proc, h, &waiter, control, run_id, tick, d)? {
                        Awaited::Got(got) => {
                            *cmd.scratch() = got;
                            cmd.install();
                        }
                        Awaited::Stopped(s) => return Ok(r.stopped(h, s)),
                        Awaited::UpstreamGone => return Ok(proc.wait_for_stop(run_id, h)),
                    }
                }
                if cmd.get().is_none() {
                    return Err(no_command_in_force(tick));
                }
            }
            _ => {}
        }
        let tk = Tick::new(tick, t, dt, r.tick_end, cmd.get());
        if role.step(&tk, &m, cmd.get(), &mut out)? {
            r.publish(role, &tk, &mut out, &mut seq, proc.now_ns())?;
        }
        h.tick = tick;
        h.t_s = t;
        deadline = Some(r.started.deadline);
        tick += 1;
        if tk.last {
            reached_cutoff = tk.cutoff;
            if !R::SOURCE {
                return Ok(proc.wait_for_stop(run_id, h));
            }
            break;
        }
    }
    role.finish(&RunEnd {
        reached_cutoff,
        ticks: tick,
        wall_s: wall.elapsed().as_secs_f64(),
    })?;
    h.state = ProcessState::Stopping;
    proc.beat(h)?;
    Ok(exit::OK)
}

/// Takes a buffered command newer than the one in force into `cmd`'s scratch buffer (true)
/// without waiting. A command not newer than the one in force is the history of the
/// command topic replayed to a subscriber that joined late (a restarted attitude, which
/// has the command in force from its restart point): dropped as stale.
fn take_new_command(
    c: &mut Input<'_, GuidanceCommand>,
    h: &mut Health,
    cmd: &mut CommandSlot,
) -> Result<bool, NodeError> {
    while c.take_into(h, cmd.scratch())? {
        let (in_force, got) = cmd.in_force_and_scratch();
        if is_replayed_command(in_force, got) {
            h.rejects.record_stale();
            continue;
        }
        return Ok(true);
    }
    Ok(false)
}

/// What the real-time metrics mean, per kind of loop (written into the timing report).
fn meaning<R: Role>() -> &'static str {
    match (R::SOURCE, R::COMMAND, R::INPUT) {
        (_, _, InputUse::WhenDue) => "ticks: guidance updates; lateness: state(k) publish stamp -> read for the update (guidance reads far-off states late on purpose); compute: the update; e2e: state(k) published -> command(k) published; misses: updates published later than attitude's command wait (command_wait_fraction of the period)",
        (true, _, _) => "lateness: wake-up - slot deadline (clock_nanosleep TIMER_ABSTIME); compute: tick work without the wait for the input; e2e: output(k) published -> input(k) applied; misses: ticks stepped with the held (ZOH) input",
        (false, CommandUse::AwaitWhenDue, _) => "lateness: wake-up - input(k) publish stamp; compute: input taken -> output published, without the wait for a due command; e2e: input(k) published -> output(k) published; misses: due commands not there within command_wait_fraction of the period (the old one kept), ticks without any command",
        _ => "lateness: wake-up - input(k) publish stamp; compute: input taken -> output published; e2e: input(k) published -> output(k) published; misses: inputs skipped because a newer one was already there",
    }
}

/// A follower's tick for the statistics: its lateness is the time from the input's publish
/// stamp `stamp_ns` to the wake-up (or read) `woke_ns` \[ns\].
fn input_tick(seq: u64, slot: u64, stamp_ns: u64, woke_ns: u64) -> timing::Tick {
    timing::Tick {
        seq,
        slot,
        deadline_ns: stamp_ns,
        woke_ns,
        lateness_ns: woke_ns.saturating_sub(stamp_ns),
        missed_slots: 0,
        overrun: false,
    }
}

/// Counters of a real-time loop.
#[derive(Default)]
struct RtCounts {
    zoh: u64,
    late_wakes: u64,
    zoh_after_late_wake: u64,
    late_inputs: u64,
    future_inputs: u64,
    skipped_inputs: u64,
    command_misses: u64,
    command_updates: u64,
    no_cmd: u64,
    delayed_inputs: u64,
    /// Inputs a follower took inside their poll window (`[realtime] poll_lead_us`).
    polled_inputs: u64,
    /// Inputs taken before their poll window began (the prediction was late).
    inputs_before_poll: u64,
    /// Inputs taken after their poll window ended (the budget after the due time).
    inputs_after_poll: u64,
}

/// The real-time loop of an every-tick role (see [`crate::realtime`]): the source paced on
/// the absolute-deadline grid at `Δt / time_scale`, waiting for its input until the slot's
/// deadline plus the e2e budget and holding the last one (ZOH) otherwise; the others on the
/// newest input, a due command waited for until the input's stamp plus
/// `command_wait_fraction` of the period. Never waits longer than its budget;
/// allocation-free per tick except the interval log once per `interval_log_s`.
fn realtime<R: Role>(
    r: &Run<'_, R>,
    role: &mut R,
    h: &mut Health,
    cmd: &mut CommandSlot,
    rt: &RealtimeSection,
) -> Result<u8, NodeError> {
    let (proc, ports, run_id) = (r.proc, r.ports, r.run_id);
    let warnings = prepare_thread(R::ID, rt.config.settings(R::ID));
    let clock = MonotonicClock::new().map_err(NodeError::Sched)?;
    let dt = r.run.control_period_s;
    let period_ns = rt.period_ns(dt);
    let budget_ns = rt.e2e_budget_ns(period_ns);
    let cmd_wait_ns = rt.command_wait_ns(period_ns);
    let hb_ns = HEARTBEAT_PERIOD.as_nanos() as u64;
    let ctl_ws = waitset()?;
    let ctl = Waiter::new(&ctl_ws, &[proc.control()])?;
    let mut input = Input::new(&ports.input, 0, publisher_of(R::INPUT_TOPIC));
    let mut cmd_in = ports
        .command
        .as_ref()
        .map(|c| Input::new(c, 1, ipc_types::Role::Guidance));
    let mut monitor =
        DeadlineMonitor::new(rt.input_deadline_ns(period_ns)).map_err(NodeError::Sched)?;
    let start_ns = clock.now_ns();
    let slug = R::ID.slug();
    let mut rec = RtRecorder::new(
        R::ID,
        &r.run.run_dir,
        period_ns,
        start_ns,
        rt.config.interval_log_s,
        &format!("{slug} run {run_id:016x} time_scale {}", rt.time_scale),
    )?;
    // The source's first slot a little after the Start, so every process is in its loop.
    let mut pacer = if R::SOURCE {
        let lead_ns = period_ns.max(20_000_000);
        Some(
            Pacer::new(period_ns, clock.now_ns() + lead_ns, OverrunPolicy::KeepGrid)
                .map_err(NodeError::Sched)?,
        )
    } else {
        None
    };
    let mut n = RtCounts::default();
    let mut held = R::Input::default();
    let mut out = R::Output::default();
    let mut seq = 0u64;
    let mut tick = r.started.control.tick_start;
    let mut rejected_before = 0u64;
    let mut reached_cutoff = false;
    let mut next_ctl_ns = start_ns;
    let wall = Instant::now();
    let mut code = None;
    // The follower's wait for its next input, across the loop's turns (a spin or a yield of
    // `[realtime] input_wait` goes round the loop; a taken input starts a fresh wait).
    let mut follow_idle = Idle::new(rt.config.input_wait);
    // When the follower's next input is due, from the arrivals (`[realtime] poll_lead_us`).
    let mut grid = ArrivalGrid::new(period_ns, rt.poll_lead_ns(), budget_ns);
    loop {
        let now = clock.now_ns();
        h.rt_misses = rec.stats.misses();
        proc.beat_if_due_at(h, now)?;
        if now >= next_ctl_ns {
            next_ctl_ns = now + hb_ns;
            if ctl.wait(Duration::ZERO)?.signal {
                code = Some(r.stopped(h, StopReason::Signal));
                break;
            }
            if let Some(s) = proc.poll_control(run_id, h)? {
                code = Some(r.stopped(h, s));
                break;
            }
        }
        let (t, woke, waited_ns, in_stamp) = if let Some(pacer) = pacer.as_mut() {
            // The source: its slot, its output, its input until the budget runs out.
            if tick >= r.tick_end {
                break;
            }
            let t = tick_time_s(tick, dt);
            let tk = pacer.wait(&clock).map_err(NodeError::Sched)?;
            rec.stats.record_tick(&tk);
            let woke_late = tk.lateness_ns >= budget_ns;
            n.late_wakes += u64::from(woke_late);
            let mut lead = Tick::new(tick, t, dt, r.tick_end, None);
            lead.rejected_inputs = h.rejects.total() != rejected_before;
            rejected_before = h.rejects.total();
            role.lead(&lead, &mut out)?;
            let stamp = clock.now_ns();
            *out.header_mut() = Header::new(tick, t, stamp, seq);
            ports.output.publish(&out)?;
            seq += 1;
            role.after_lead()?;
            let budget_end = tk.deadline_ns.saturating_add(budget_ns);
            let (mut got, mut waited) = (false, 0u64);
            let mut idle = Idle::new(rt.config.input_wait);
            let applied_ns = loop {
                while let Some(m) = input.try_take(h)? {
                    monitor.on_input(m.header().stamp_ns);
                    match m.header().tick.cmp(&tick) {
                        core::cmp::Ordering::Equal => {
                            held = m;
                            got = true;
                        }
                        core::cmp::Ordering::Less => n.late_inputs += 1,
                        core::cmp::Ordering::Greater => n.future_inputs += 1,
                    }
                }
                let now = clock.now_ns();
                if got || now >= budget_end {
                    break now;
                }
                let _ = wait_inputs_until(&[&ports.input], &mut idle, now, budget_end)?;
                waited += clock.now_ns().saturating_sub(now);
            };
            if got {
                rec.stats.record_e2e_ns(applied_ns.saturating_sub(stamp));
            } else {
                n.zoh += 1;
                n.zoh_after_late_wake += u64::from(woke_late);
                rec.stats.record_miss();
                rec.log_miss(applied_ns, woke_late);
            }
            (t, tk.woke_ns, waited, stamp)
        } else {
            // A follower: the newest input; older buffered ones are skipped (counted).
            let mut newest = None;
            while let Some(m) = input.try_take(h)? {
                monitor.on_input(m.header().stamp_ns);
                if newest.is_some() {
                    n.skipped_inputs += 1;
                    if R::COMMAND == CommandUse::InForce {
                        rec.stats.record_miss();
                    }
                }
                newest = Some(m);
            }
            let Some(m) = newest else {
                let o = match grid.plan(now) {
                    FollowPlan::Poll => wait_inputs_until(
                        &[&ports.input],
                        &mut Idle::new(WaitStrategy::Yield),
                        now,
                        now,
                    )?,
                    FollowPlan::SleepUntil(t) => {
                        let until = t.min(now + hb_ns);
                        let mut block = Idle::new(WaitStrategy::Block);
                        wait_inputs_until(&[&ports.input], &mut block, now, until)?
                    }
                    FollowPlan::Wait => {
                        wait_inputs_until(&[&ports.input], &mut follow_idle, now, now + hb_ns)?
                    }
                };
                if o.publisher_dropped(0) || o.publisher_dead(0) {
                    break; // the upstream is gone: wait for the rig's Stop
                }
                continue;
            };
            let arrived = clock.now_ns();
            match grid.window(m.header().tick, arrived) {
                Some(core::cmp::Ordering::Less) => n.inputs_before_poll += 1,
                Some(core::cmp::Ordering::Equal) => n.polled_inputs += 1,
                Some(core::cmp::Ordering::Greater) => n.inputs_after_poll += 1,
                None => {}
            }
            grid.on_arrival(m.header().tick, arrived);
            held = m;
            follow_idle = Idle::new(rt.config.input_wait);
            let hd = *m.header();
            let delay_ns = role.input_delay_ns(&held);
            if delay_ns > 0 {
                clock
                    .sleep_until(hd.stamp_ns.saturating_add(delay_ns))
                    .map_err(NodeError::Sched)?;
                n.delayed_inputs += 1;
            }
            let woke = clock.now_ns();
            tick = hd.tick;
            rec.stats
                .record_tick(&input_tick(rec.stats.ticks(), hd.tick, hd.stamp_ns, woke));
            (hd.t_s, woke, 0, hd.stamp_ns)
        };
        let mut waited_ns = waited_ns;
        match (R::COMMAND, cmd_in.as_mut()) {
            (CommandUse::InForce, Some(c)) => {
                if let Some(e) =
                    refresh_command(c.subscriber(), &mut h.rejects, cmd, tick, "answering")?
                {
                    if cmd.get().is_some() {
                        return Err(e);
                    }
                    n.no_cmd += 1; // no command yet: full steps
                }
            }
            (CommandUse::AwaitWhenDue, Some(c)) => {
                let mut take = |h: &mut Health, cmd: &mut CommandSlot| {
                    while c.take_into(h, cmd.scratch())? {
                        cmd.install();
                        n.command_updates += 1;
                    }
                    Ok::<(), NodeError>(())
                };
                take(h, cmd)?;
                if command_due(cmd.get(), t) {
                    let until = in_stamp.saturating_add(cmd_wait_ns);
                    let mut idle = Idle::new(rt.config.input_wait);
                    loop {
                        let now = clock.now_ns();
                        if !command_due(cmd.get(), t) || now >= until {
                            break;
                        }
                        if let Some(s) = ports.command.as_ref() {
                            let _ = wait_inputs_until(&[s], &mut idle, now, until)?;
                        }
                        waited_ns += clock.now_ns().saturating_sub(now);
                        take(h, cmd)?;
                    }
                    if command_due(cmd.get(), t) {
                        n.command_misses += 1;
                        rec.stats.record_miss();
                    }
                }
                if cmd.get().is_none() {
                    n.no_cmd += 1;
                    rec.stats.record_miss();
                    continue;
                }
            }
            _ => {}
        }
        let tk = Tick::new(tick, t, dt, r.tick_end, cmd.get());
        let publish = role.step(&tk, &held, cmd.get(), &mut out)?;
        let stamp = clock.now_ns();
        if publish {
            r.publish(role, &tk, &mut out, &mut seq, stamp)?;
            rec.stats.record_e2e_ns(stamp.saturating_sub(in_stamp));
        }
        rec.stats
            .record_compute_ns(stamp.saturating_sub(woke).saturating_sub(waited_ns));
        h.tick = tick;
        h.t_s = t;
        rec.maybe_flush(stamp)?;
        tick += 1;
        if tk.last {
            reached_cutoff = tk.cutoff;
            break;
        }
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let mut counters: Vec<(&str, u64)> = if R::SOURCE {
        vec![
            ("zoh_ticks", n.zoh),
            ("wakeups_after_budget", n.late_wakes),
            ("zoh_after_late_wakeup", n.zoh_after_late_wake),
            ("late_telemetry", n.late_inputs),
            ("future_telemetry", n.future_inputs),
        ]
    } else if R::COMMAND == CommandUse::AwaitWhenDue {
        vec![
            ("skipped_states", n.skipped_inputs),
            ("command_misses", n.command_misses),
            ("command_updates", n.command_updates),
        ]
    } else {
        vec![("skipped_torques", n.skipped_inputs)]
    };
    counters.push(("ticks_without_command", n.no_cmd));
    if !R::SOURCE {
        counters.push(("delayed_inputs", n.delayed_inputs));
        if rt.poll_lead_ns() > 0 {
            counters.push(("polled_inputs", n.polled_inputs));
            counters.push(("inputs_before_poll", n.inputs_before_poll));
            counters.push(("inputs_after_poll", n.inputs_after_poll));
        }
    }
    counters.extend(role.counters());
    counters.push(("lost_messages", h.lost_messages));
    counters.push(("rejected", h.rejects.total()));
    let topic = R::INPUT_TOPIC.service_name();
    rec.finish(
        clock.now_ns(),
        meaning::<R>(),
        &[(topic, &monitor)],
        warnings,
        &counters,
    )?;
    if let Some(c) = code {
        return Ok(c);
    }
    if !R::SOURCE {
        return Ok(proc.wait_for_stop(run_id, h));
    }
    role.finish(&RunEnd {
        reached_cutoff,
        ticks: tick,
        wall_s,
    })?;
    h.state = ProcessState::Stopping;
    proc.beat(h)?;
    Ok(exit::OK)
}

/// Wake-up counts of [`when_due`], reported on exit.
#[derive(Debug, Default)]
struct Wakes {
    far: u64,
    near: u64,
}

/// The timed sleep to take when the next due tick is far, or `None` to wait for every
/// input: `t_due` \[s\] the next due time, `dt` \[s\] the control period, `newest` the
/// newest tick seen, `rate` the observed ticks per ns.
pub fn far_sleep(t_due: f64, dt: f64, newest: Option<u64>, rate: Option<f64>) -> Option<Duration> {
    let (k, r) = (newest?, rate?);
    if r <= 0.0 {
        return None;
    }
    let ticks_left = (t_due / dt).ceil() - k as f64;
    if ticks_left <= 1.0 {
        return None;
    }
    let eta = Duration::from_nanos((ticks_left / r) as u64);
    let sleep = eta.checked_sub(NEAR_WINDOW)?;
    if sleep < FAR_SLEEP_MIN {
        return None;
    }
    Some(sleep.min(FAR_SLEEP_MAX))
}

/// Real-time statistics of [`when_due`]: one tick per published output.
struct DueStats {
    rec: RtRecorder,
    monitor: DeadlineMonitor,
    cmd_wait_ns: u64,
    warnings: Vec<String>,
    late: u64,
    inputs: u64,
}

/// The loop of a role that needs its input only when due (guidance), in both modes: every
/// buffered input is read in order and stepped (the role does nothing until due); the
/// outputs carry the input's tick. A fault when no new input has appeared for the run's
/// deadline while one is still due.
fn when_due<R: Role>(
    r: &Run<'_, R>,
    role: &mut R,
    h: &mut Health,
    rt: Option<&RealtimeSection>,
) -> Result<u8, NodeError> {
    let (proc, ports, run_id) = (r.proc, r.ports, r.run_id);
    let dt = r.run.control_period_s;
    let mut stats = match rt {
        Some(sec) => {
            let warnings = prepare_thread(R::ID, sec.config.settings(R::ID));
            let period_ns = sec.period_ns(dt);
            Some(DueStats {
                rec: RtRecorder::new(
                    R::ID,
                    &r.run.run_dir,
                    period_ns,
                    proc.now_ns(),
                    sec.config.interval_log_s,
                    &format!(
                        "{} run {run_id:016x} time_scale {}",
                        R::ID.slug(),
                        sec.time_scale
                    ),
                )?,
                monitor: DeadlineMonitor::new(sec.input_deadline_ns(period_ns))
                    .map_err(NodeError::Sched)?,
                cmd_wait_ns: sec.command_wait_ns(period_ns),
                warnings,
                late: 0,
                inputs: 0,
            })
        }
        None => None,
    };
    let ws_near = waitset()?;
    let near = Waiter::new(&ws_near, &[&ports.input, proc.control()])?;
    let ws_far = waitset()?;
    let far = Waiter::new(&ws_far, &[proc.control()])?;
    let mut out = R::Output::default();
    let mut seq = 0u64;
    let mut wakes = Wakes::default();
    let mut newest: Option<u64> = None;
    let mut progress_ns = proc.now_ns();
    let mut last_obs: Option<(u64, u64)> = None;
    let mut next_connect_ns = 0u64;
    let mut rate: Option<f64> = None;
    let mut was_far = false;
    let mut upstream_gone = false;
    if let Some(tk) = r.resume(role, h, &mut CommandSlot::new(None), &mut out, &mut seq)? {
        newest = Some(tk.tick);
    }
    let code = loop {
        let mut advanced = None;
        // Read without sequence accounting: the states not needed are overwritten in the
        // subscriber's buffer on purpose while far, which is not a loss.
        while let Some(m) = ports
            .input
            .receive(&mut h.rejects)
            .map_err(|e| NodeError::ipc("receiving", e))?
        {
            let hd = *m.header();
            if newest.is_some_and(|k| hd.tick <= k) {
                h.rejects.record_stale();
                continue;
            }
            newest = Some(hd.tick);
            advanced = Some(hd.tick);
            h.tick = hd.tick;
            h.t_s = hd.t_s;
            let read_ns = proc.now_ns();
            if let Some(s) = stats.as_mut() {
                s.monitor.on_input(hd.stamp_ns);
                s.inputs += 1;
            }
            let tk = Tick::new(hd.tick, hd.t_s, dt, r.tick_end, None);
            let step = role.step(&tk, &m, None, &mut out);
            let publish = step.inspect_err(|_| {
                tracing::info!(
                    far = wakes.far,
                    near = wakes.near,
                    "{}: wake-ups before the fault",
                    R::ID.slug()
                );
            })?;
            if publish {
                let stamp = proc.now_ns();
                r.publish(role, &tk, &mut out, &mut seq, stamp)?;
                if let Some(s) = stats.as_mut() {
                    let n = s.rec.stats.ticks();
                    s.rec
                        .stats
                        .record_tick(&input_tick(n, hd.tick, hd.stamp_ns, read_ns));
                    s.rec
                        .stats
                        .record_compute_ns(proc.now_ns().saturating_sub(read_ns));
                    let e2e = stamp.saturating_sub(hd.stamp_ns);
                    s.rec.stats.record_e2e_ns(e2e);
                    if e2e > s.cmd_wait_ns {
                        s.late += 1;
                        s.rec.stats.record_miss();
                    }
                }
            }
        }
        let now = proc.now_ns();
        if let Some(k1) = advanced {
            if let Some((k0, t0)) = last_obs {
                if now > t0 && k1 > k0 {
                    let x = (k1 - k0) as f64 / (now - t0) as f64;
                    rate = Some(rate.map_or(x, |old| 0.5 * (old + x)));
                }
            }
            last_obs = Some((k1, now));
            progress_ns = now;
        }
        if let Some(s) = stats.as_ref() {
            h.rt_misses = s.rec.stats.misses();
        }
        if now >= next_connect_ns {
            // A late observer (`rig top`) gets the command in force from the history now,
            // not at the next update (2 h of simulated time away).
            next_connect_ns = now + HEARTBEAT_PERIOD.as_nanos() as u64;
            let _ = ports.output.update_connections();
        }
        proc.beat_if_due(h)?;
        if let Some(s) = stats.as_mut() {
            s.rec.maybe_flush(now)?;
        }
        let due = role.due_s().filter(|_| !upstream_gone);
        let stalled = Duration::from_nanos(now.saturating_sub(progress_ns));
        let deadline = if role.awaits_restart(None) {
            r.restart_deadline
        } else {
            r.started.deadline
        };
        if due.is_some() && newest.is_some() && stalled >= deadline {
            h.missed_deadlines += 1;
            return Err(NodeError::Deadline {
                topic: R::INPUT_TOPIC.service_name(),
                from: publisher_of(R::INPUT_TOPIC),
                tick: newest.map_or(0, |k| k + 1),
                deadline_s: deadline.as_secs_f64(),
            });
        }
        let sleep = match due {
            Some(t_due) => far_sleep(t_due, dt, newest, rate),
            None => Some(HEARTBEAT_PERIOD),
        };
        let (o, control) = match sleep {
            Some(d) => {
                was_far = true;
                wakes.far += 1;
                (far.wait(d)?, 0)
            }
            None => {
                if was_far {
                    // Consume what accumulated while far, so the next input wakes us, and
                    // read again: one may have come between the read and the consume.
                    ports
                        .input
                        .take_notifications()
                        .map_err(|e| NodeError::ipc("consuming notifications", e))?;
                    was_far = false;
                    continue;
                }
                wakes.near += 1;
                let left = deadline.saturating_sub(stalled);
                let o = near.wait(left.clamp(FAR_SLEEP_MIN, HEARTBEAT_PERIOD))?;
                if o.publisher_dead(0) {
                    return Err(NodeError::PublisherDead {
                        topic: R::INPUT_TOPIC.service_name(),
                        from: publisher_of(R::INPUT_TOPIC),
                    });
                }
                if o.publisher_dropped(0) {
                    upstream_gone = true;
                }
                (o, 1)
            }
        };
        if o.signal {
            break StopReason::Signal.exit_code();
        }
        if o.fired(control) {
            if let Some(s) = proc.poll_control(run_id, h)? {
                break s.exit_code();
            }
        }
    };
    h.state = ProcessState::Stopping;
    let _ = proc.beat(h);
    if let Some(s) = stats {
        let mut counters = vec![
            ("late_commands", s.late),
            ("states_read", s.inputs),
            ("wakeups_far", wakes.far),
            ("wakeups_near", wakes.near),
        ];
        counters.extend(role.counters());
        counters.push(("lost_messages", h.lost_messages));
        counters.push(("rejected", h.rejects.total()));
        s.rec.finish(
            proc.now_ns(),
            meaning::<R>(),
            &[(R::INPUT_TOPIC.service_name(), &s.monitor)],
            s.warnings,
            &counters,
        )?;
    }
    tracing::info!(
        far = wakes.far,
        near = wakes.near,
        "{}: wake-ups: timed (far), per input (near)",
        R::ID.slug()
    );
    Ok(code)
}
