//! A WaitSet over a process's inputs.
//!
//! A subscriber has no file descriptor; each topic's paired event listener does
//! (docs/iceoryx2.md §1). [`Waiter::wait`] blocks until a listener fires, the timeout passes
//! or a signal arrives, then **consumes** the notifications of every listener that fired (or
//! the WaitSet would wake again at once), so the caller only drains its subscribers.
//!
//! A listener's notification state stays "notified" until it is consumed, and while it is,
//! further notifies cost the publisher only an atomic operation (no system call). A process
//! that does not want to be woken by an input for a while simply does not wait on it
//! (guidance between its sampling times, see the `guidance` binary).

use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{ipc, CallbackProgression, WaitSet};
use iceoryx2::waitset::WaitSetGuard;
use iceoryx2::waitset::WaitSetRunResult;
use ipc_types::{Notifications, TopicSubscriber, WirePayload};

use crate::error::NodeError;

/// How a lockstep wait passes the time until its input is there (`[run] wait`, `rig run
/// --wait`). The measured costs on this project's 2-core VM are in docs/iceoryx2.md §2(iv).
///
/// Every strategy detects the same things within the same deadline: a missed input deadline
/// (the clock is read on every poll), the rig's Stop/Abort and a dead or closed upstream (the
/// WaitSet is checked, without blocking, at least every [`CHECK_EVERY`] idle steps, counted
/// across waits), SIGTERM/SIGINT.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// Block on the WaitSet at once: one event wake-up (a system call on each side) per hop.
    Block,
    /// `sched_yield` between polls, never block (LMAX Disruptor's yielding strategy). With
    /// the chain on one CPU a yield hands the CPU to the process that has work; it keeps the
    /// CPU busy while the chain waits elsewhere (guidance's sampling, a slow neighbour).
    #[default]
    Yield,
    /// Spin [`BACKOFF_SPINS`] polls, yield [`BACKOFF_YIELDS`] times, then block (the shape
    /// of Agrona's backoff idle strategy).
    Backoff,
}

impl WaitStrategy {
    /// Every strategy, in the order `rig bench-ipc` measures them.
    pub const ALL: [WaitStrategy; 3] = [Self::Block, Self::Yield, Self::Backoff];

    /// The name used in scenarios and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Block => "block",
            Self::Yield => "yield",
            Self::Backoff => "backoff",
        }
    }
}

impl core::fmt::Display for WaitStrategy {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// [`WaitStrategy::Backoff`]: busy polls before yielding (Agrona's default: 10).
pub const BACKOFF_SPINS: u32 = 10;
/// [`WaitStrategy::Backoff`]: yields before blocking (Agrona's default: 5).
pub const BACKOFF_YIELDS: u32 = 5;
/// Idle steps (spins or yields) of a [`Waiter`] between two non-blocking checks of its
/// WaitSet, counted across waits: a chain that flows never blocks, and still sees the rig's
/// Abort within this many of its waits.
pub const CHECK_EVERY: u32 = 64;

/// What to do after a poll that found nothing ([`Idle::step`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdleStep {
    /// The idle step was taken (a spin or a yield): poll again.
    Poll,
    /// Block on the WaitSet until something fires or the timeout passes.
    Block,
}

/// The idle state of one wait under a [`WaitStrategy`]: a new one per wait.
#[derive(Debug, Clone, Copy)]
pub struct Idle {
    strategy: WaitStrategy,
    polls: u32,
}

impl Idle {
    /// A fresh wait.
    pub const fn new(strategy: WaitStrategy) -> Self {
        Self { strategy, polls: 0 }
    }

    /// Takes one idle step after an empty poll (a spin hint or a `sched_yield`, per the
    /// strategy) and says what the caller does next. Allocation-free, no logging.
    pub fn step(&mut self) -> IdleStep {
        let n = self.polls;
        self.polls = self.polls.saturating_add(1);
        match self.strategy {
            WaitStrategy::Block => IdleStep::Block,
            WaitStrategy::Backoff if n >= BACKOFF_SPINS + BACKOFF_YIELDS => IdleStep::Block,
            WaitStrategy::Backoff if n < BACKOFF_SPINS => {
                core::hint::spin_loop();
                IdleStep::Poll
            }
            WaitStrategy::Backoff | WaitStrategy::Yield => {
                std::thread::yield_now();
                IdleStep::Poll
            }
        }
    }
}

/// Largest number of inputs one [`Waiter`] serves.
pub const MAX_INPUTS: usize = 6;

/// Something with a listener that can wake a WaitSet: a topic subscriber.
pub trait Wakeable {
    /// The listener to attach.
    fn listener(&self) -> &Listener<ipc::Service>;
    /// Consumes the pending notifications (without blocking), counted by kind.
    fn consume(&self) -> Result<Notifications, NodeError>;
}

impl<T: WirePayload> Wakeable for TopicSubscriber<T> {
    fn listener(&self) -> &Listener<ipc::Service> {
        TopicSubscriber::listener(self)
    }
    fn consume(&self) -> Result<Notifications, NodeError> {
        self.take_notifications()
            .map_err(|e| NodeError::ipc("consuming notifications", e))
    }
}

/// What one [`Waiter::wait`] saw, per input index (the order given to [`Waiter::new`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WaitOutcome {
    /// Input `i` fired (its notifications were consumed into `notes[i]`).
    pub fired: [bool; MAX_INPUTS],
    /// The consumed notifications of input `i`.
    pub notes: [Notifications; MAX_INPUTS],
    /// SIGTERM or SIGINT arrived (iceoryx2's WaitSet signal handling).
    pub signal: bool,
}

impl WaitOutcome {
    /// True when input `i` fired.
    pub fn fired(&self, i: usize) -> bool {
        self.fired.get(i).copied().unwrap_or(false)
    }
    /// Input `i`'s publisher was found dead (a crashed process cleaned up by someone).
    pub fn publisher_dead(&self, i: usize) -> bool {
        self.notes.get(i).is_some_and(|n| n.publisher_dead > 0)
    }
    /// Input `i`'s publisher closed its port cleanly (its process finished or stopped).
    pub fn publisher_dropped(&self, i: usize) -> bool {
        self.notes.get(i).is_some_and(|n| n.publisher_dropped > 0)
    }
}

/// A WaitSet with a fixed set of inputs attached.
pub struct Waiter<'w, 'a> {
    ws: &'w WaitSet<ipc::Service>,
    guards: Vec<WaitSetGuard<'w, 'a, ipc::Service>>,
    inputs: Vec<&'a dyn Wakeable>,
    strategy: WaitStrategy,
    /// Idle steps since the WaitSet was last looked at (see [`CHECK_EVERY`]).
    since_check: core::cell::Cell<u32>,
}

impl<'w, 'a> Waiter<'w, 'a> {
    /// Attaches the listeners of `inputs` (at most [`MAX_INPUTS`]) to `ws`.
    pub fn new(
        ws: &'w WaitSet<ipc::Service>,
        inputs: &[&'a dyn Wakeable],
    ) -> Result<Self, NodeError> {
        if inputs.len() > MAX_INPUTS {
            return Err(NodeError::Protocol(format!(
                "{} inputs on one waiter, at most {MAX_INPUTS}",
                inputs.len()
            )));
        }
        let mut guards = Vec::with_capacity(inputs.len());
        for input in inputs {
            guards.push(
                ws.attach_notification(input.listener())
                    .map_err(|e| NodeError::ipc("attaching a listener", e))?,
            );
        }
        Ok(Self {
            ws,
            guards,
            inputs: inputs.to_vec(),
            strategy: WaitStrategy::Block,
            since_check: core::cell::Cell::new(0),
        })
    }

    /// The same waiter, with [`Input::await_tick`] waiting under `strategy` (default
    /// [`WaitStrategy::Block`]).
    pub fn with_strategy(mut self, strategy: WaitStrategy) -> Self {
        self.strategy = strategy;
        self
    }

    /// The strategy of [`Input::await_tick`] on this waiter.
    pub const fn strategy(&self) -> WaitStrategy {
        self.strategy
    }

    /// A fresh idle state for one wait under this waiter's strategy.
    pub const fn idle(&self) -> Idle {
        Idle::new(self.strategy)
    }

    /// One idle step of a wait after an empty poll: `None` after a spin or a yield (poll
    /// again), else what the WaitSet showed, checked without blocking or after blocking for
    /// up to `timeout`. The one place where a strategy meets the WaitSet (the lockstep
    /// inputs and `rig bench-ipc`'s raw ring both wait through it). Allocation-free.
    pub fn pause(
        &self,
        idle: &mut Idle,
        timeout: Duration,
    ) -> Result<Option<WaitOutcome>, NodeError> {
        match idle.step() {
            IdleStep::Block => {
                self.since_check.set(0);
                self.wait(timeout).map(Some)
            }
            IdleStep::Poll => {
                let n = self.since_check.get() + 1;
                if n >= CHECK_EVERY {
                    self.since_check.set(0);
                    return self.wait(Duration::ZERO).map(Some);
                }
                self.since_check.set(n);
                Ok(None)
            }
        }
    }

    /// Blocks until an input fires, `timeout` passes or a signal arrives; consumes the
    /// notifications of the inputs that fired. Allocation-free on our side (iceoryx2's
    /// WaitSet collects the triggered descriptors in a small vector of its own).
    pub fn wait(&self, timeout: Duration) -> Result<WaitOutcome, NodeError> {
        let mut out = WaitOutcome::default();
        let guards = &self.guards;
        let result = self
            .ws
            .wait_and_process_once_with_timeout(
                |id| {
                    for (i, g) in guards.iter().enumerate() {
                        if id.has_event_from(g) {
                            out.fired[i] = true;
                        }
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| NodeError::ipc("waiting on the WaitSet", e))?;
        out.signal = matches!(
            result,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        );
        for (i, input) in self.inputs.iter().enumerate() {
            if out.fired[i] {
                out.notes[i] = input.consume()?;
            }
        }
        Ok(out)
    }
}

/// A new WaitSet (default signal handling: SIGTERM and SIGINT end a wait).
pub fn waitset() -> Result<WaitSet<ipc::Service>, NodeError> {
    iceoryx2::prelude::WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| NodeError::ipc("creating a WaitSet", e))
}

/// One tick-driven input of a lockstep loop: a subscriber, its index on the [`Waiter`], the
/// role that publishes it, and the sequence bookkeeping.
pub struct Input<'s, T: WirePayload> {
    sub: &'s TopicSubscriber<T>,
    index: usize,
    from: ipc_types::Role,
    next_seq: Option<u64>,
    /// Messages rejected since the last valid one: a rejected message used a sequence
    /// number, so it is not a lost one, even when the valid message after it is taken by a
    /// later call (the two can be published on either side of a drain).
    rejected_since_valid: u64,
    gone: bool,
    /// A scripted restart of the publisher is under way: its death (the dead-node cleanup's
    /// event) is not a fault, the restarted process takes the topic over.
    restarting: bool,
}

/// What [`Input::await_tick`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Awaited<T> {
    /// The message of the tick waited for.
    Got(T),
    /// The run was stopped meanwhile.
    Stopped(crate::process::StopReason),
    /// The publisher closed its port cleanly and nothing more is buffered: its process
    /// finished (or stopped after a fault of its own); wait for the rig's Stop/Abort.
    UpstreamGone,
}

impl<'s, T: WirePayload> Input<'s, T> {
    /// Input `sub`, attached as input `index` of the waiter, published by `from`.
    pub fn new(sub: &'s TopicSubscriber<T>, index: usize, from: ipc_types::Role) -> Self {
        Self {
            sub,
            index,
            from,
            next_seq: None,
            rejected_since_valid: 0,
            gone: false,
            restarting: false,
        }
    }

    /// Marks a scripted restart of the publisher as under way (or over): while it is, a
    /// dead publisher is not a fault (see [`Self::await_tick`]).
    pub fn set_restarting(&mut self, on: bool) {
        self.restarting = on;
    }

    /// The subscriber.
    pub fn subscriber(&self) -> &TopicSubscriber<T> {
        self.sub
    }

    /// The next valid buffered message, if any, without waiting (sequence gaps counted,
    /// invalid messages rejected and counted).
    pub fn try_take(&mut self, h: &mut crate::process::Health) -> Result<Option<T>, NodeError> {
        let before = h.rejects.total();
        let m = self
            .sub
            .receive(&mut h.rejects)
            .map_err(|e| NodeError::ipc("receiving", e))?;
        self.account(h, before, m.as_ref());
        Ok(m)
    }

    /// As [`Self::try_take`], into `out` (true: `out` holds the message; false: nothing
    /// valid was buffered, `out` may hold a rejected one): for large payloads, see
    /// `TopicSubscriber::receive_into`.
    pub fn take_into(
        &mut self,
        h: &mut crate::process::Health,
        out: &mut T,
    ) -> Result<bool, NodeError> {
        let before = h.rejects.total();
        let got = self
            .sub
            .receive_into(out, &mut h.rejects)
            .map_err(|e| NodeError::ipc("receiving", e))?;
        self.account(h, before, got.then_some(&*out));
        Ok(got)
    }

    /// The sequence bookkeeping after a receive that started with `before` rejects.
    fn account(&mut self, h: &mut crate::process::Health, before: u64, got: Option<&T>) {
        self.rejected_since_valid += h.rejects.total() - before;
        if let Some(m) = got {
            let rejected = std::mem::take(&mut self.rejected_since_valid);
            self.next_seq = Some(h.account_seq(self.next_seq, m.header().seq, rejected));
        }
    }

    /// Waits for the message of tick `tick`: drains the subscriber (invalid messages are
    /// rejected and counted, older ticks dropped as stale, a later tick is a protocol
    /// violation), then waits on `waiter` until it arrives, `deadline` passes (a fault:
    /// [`NodeError::Deadline`], counted), the run is stopped or the publisher is gone.
    /// Keeps the heartbeat going. `deadline = None` waits without limit (before the first
    /// tick). Allocation-free.
    #[allow(clippy::too_many_arguments)]
    pub fn await_tick(
        &mut self,
        proc: &crate::process::Process,
        h: &mut crate::process::Health,
        waiter: &Waiter,
        control_index: usize,
        run_id: u64,
        tick: u64,
        deadline: Option<Duration>,
    ) -> Result<Awaited<T>, NodeError> {
        let topic = self.sub.topic().service_name();
        // The clock is read only when a wait is needed (not when the message is there).
        let mut t0: Option<u64> = None;
        let mut idle = waiter.idle();
        loop {
            while let Some(m) = self.try_take(h)? {
                if crate::lockstep::input_order(topic, m.header().tick, tick)? {
                    return Ok(Awaited::Got(m));
                }
                h.rejects.record_stale();
            }
            if self.gone {
                return Ok(Awaited::UpstreamGone);
            }
            let now = proc.now_ns();
            proc.beat_if_due_at(h, now)?;
            let waited = Duration::from_nanos(now.saturating_sub(*t0.get_or_insert(now)));
            let timeout = match deadline {
                Some(d) if waited >= d => {
                    h.missed_deadlines = h.missed_deadlines.saturating_add(1);
                    return Err(NodeError::Deadline {
                        topic,
                        from: self.from,
                        tick,
                        deadline_s: d.as_secs_f64(),
                    });
                }
                Some(d) => (d - waited).min(crate::lockstep::HEARTBEAT_PERIOD),
                None => crate::lockstep::HEARTBEAT_PERIOD,
            };
            let Some(out) = waiter.pause(&mut idle, timeout)? else {
                continue;
            };
            if out.signal {
                return Ok(Awaited::Stopped(crate::process::StopReason::Signal));
            }
            if out.fired(control_index) {
                if let Some(r) = proc.poll_control(run_id, h)? {
                    return Ok(Awaited::Stopped(r));
                }
                if out.publisher_dropped(control_index) || out.publisher_dead(control_index) {
                    // The rig is gone: stop as if aborted.
                    return Ok(Awaited::Stopped(crate::process::StopReason::Abort));
                }
            }
            if out.publisher_dead(self.index) && !self.restarting {
                return Err(NodeError::PublisherDead {
                    topic,
                    from: self.from,
                });
            }
            if out.publisher_dropped(self.index) && !self.restarting {
                // Drain once more: what it sent before closing is still buffered.
                self.gone = true;
            }
        }
    }
}
