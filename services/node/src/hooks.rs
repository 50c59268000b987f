//! Test hooks as a wrapper around a role, never as branches in the loops: [`Hooked`]
//! delegates everything to the role it wraps and adds, when asked on the command line,
//! - a delay before a step (`--inject-delay-us`, every `--inject-delay-every` ticks): a
//!   deliberately slow role whose late outputs the real-time loop must count as misses;
//! - a corrupted copy of the output, published unvalidated just before the real one
//!   (`--inject-nan-at-tick`): the receiver must reject and count it.

use ipc_types::GuidanceCommand;

use crate::error::NodeError;
use crate::role::{CommandUse, Counter, InputUse, Role, RunEnd, Tick};

/// The hooks of the command line (hidden options; all off by default).
#[derive(clap::Args, Debug, Clone, Default, PartialEq)]
pub struct HookArgs {
    /// Test only: sleep this many µs before each step (real-time runs: a slow role).
    #[arg(long, hide = true, default_value_t = 0)]
    pub inject_delay_us: u64,
    /// Test only: inject the delay at the ticks that are multiples of this (1: every tick).
    #[arg(long, hide = true, default_value_t = 1)]
    pub inject_delay_every: u64,
    /// Test only: at this tick, publish a corrupted (NaN) copy of the output before the
    /// real one.
    #[arg(long, hide = true)]
    pub inject_nan_at_tick: Option<u64>,
}

/// A role with the test hooks of [`HookArgs`].
pub struct Hooked<R: Role> {
    inner: R,
    args: HookArgs,
    corrupt: fn(&mut R::Output),
    delays: u64,
}

impl<R: Role> Hooked<R> {
    /// Wraps `inner`; `corrupt` makes the corrupted copy (e.g. a NaN in one field).
    pub fn new(inner: R, args: HookArgs, corrupt: fn(&mut R::Output)) -> Self {
        Self {
            inner,
            args,
            corrupt,
            delays: 0,
        }
    }
}

impl<R: Role> Role for Hooked<R> {
    const ID: ipc_types::Role = R::ID;
    const INPUT_TOPIC: ipc_types::Topic = R::INPUT_TOPIC;
    const OUTPUT_TOPIC: ipc_types::Topic = R::OUTPUT_TOPIC;
    const COMMAND: CommandUse = R::COMMAND;
    const INPUT: InputUse = R::INPUT;
    const SOURCE: bool = R::SOURCE;
    type Input = R::Input;
    type Output = R::Output;

    fn lead(&mut self, t: &Tick, out: &mut R::Output) -> Result<(), NodeError> {
        self.inner.lead(t, out)
    }

    fn after_lead(&mut self) -> Result<(), NodeError> {
        self.inner.after_lead()
    }

    fn step(
        &mut self,
        t: &Tick,
        input: &R::Input,
        cmd: Option<&GuidanceCommand>,
        out: &mut R::Output,
    ) -> Result<bool, NodeError> {
        if self.args.inject_delay_us > 0
            && t.tick.is_multiple_of(self.args.inject_delay_every.max(1))
        {
            std::thread::sleep(std::time::Duration::from_micros(self.args.inject_delay_us));
            self.delays += 1;
        }
        self.inner.step(t, input, cmd, out)
    }

    fn due_s(&self) -> Option<f64> {
        self.inner.due_s()
    }

    fn input_delay_ns(&self, input: &R::Input) -> u64 {
        self.inner.input_delay_ns(input)
    }

    fn awaits_restart(&self, input: Option<&R::Input>) -> bool {
        self.inner.awaits_restart(input)
    }

    fn resume(
        &mut self,
        dt_s: f64,
        tick_end: u64,
        cmd: &mut crate::lockstep::CommandSlot,
        out: &mut R::Output,
    ) -> Result<Option<Tick>, NodeError> {
        self.inner.resume(dt_s, tick_end, cmd, out)
    }

    fn before_publish(&mut self, t: &Tick, out: &R::Output) -> Option<R::Output> {
        if self.args.inject_nan_at_tick != Some(t.tick) {
            return self.inner.before_publish(t, out);
        }
        let mut bad = *out;
        (self.corrupt)(&mut bad);
        tracing::warn!(
            "{}: injected a corrupted output at tick {} (test flag)",
            R::ID.slug(),
            t.tick
        );
        Some(bad)
    }

    fn finish(&mut self, end: &RunEnd) -> Result<(), NodeError> {
        self.inner.finish(end)
    }

    fn counters(&self) -> Vec<Counter> {
        let mut c = self.inner.counters();
        c.push(("injected_delays", self.delays));
        c
    }
}
