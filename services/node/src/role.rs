//! The model-facing contract of a rig process: a [`Role`].
//!
//! A role is a model behind the wire: it takes one input message per tick (the plant state,
//! a torque request, the wheel telemetry), may use the guidance command, fills one output
//! message, and can save and restore its part of a checkpoint. It never waits, never
//! publishes and never reads a clock: the loops of [`crate::runtime`] (one lockstep loop,
//! one real-time loop) and the in-process driver (`roles::InProcess`) do that, so the
//! per-tick order, the end-of-run rule and the segment check are written once.
//!
//! | role | input | output | command | kind |
//! |---|---|---|---|---|
//! | plant | `hil/wheels/telemetry` | `hil/plant/state` | in force (step length) | tick source: publishes state(k) in [`Role::lead`] before it waits for telemetry(k) |
//! | guidance | `hil/plant/state` | `hil/guidance/command` | — (it makes it) | [`InputUse::WhenDue`]: only the states at its sampling times matter |
//! | attitude | `hil/plant/state` | `hil/attitude/torque_cmd` | awaited when due ([`crate::command_due`]) | every tick |
//! | wheels | `hil/attitude/torque_cmd` | `hil/wheels/telemetry` | in force (step length) | every tick |
//!
//! Headers are stamped by the caller after [`Role::step`]: `Header::new(k, t_k, stamp, seq)`.

use ipc_types::{GuidanceCommand, Topic, WirePayload};

use crate::error::NodeError;

/// How a role uses the guidance command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandUse {
    /// Not at all (guidance makes it).
    Ignore,
    /// The newest command, read without waiting (it was published before the tick's input
    /// could exist): plant and wheels, for the step length.
    InForce,
    /// Waited for at the ticks where one is due ([`crate::command_due`]): attitude.
    AwaitWhenDue,
}

/// Which input messages a role needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputUse {
    /// The message of every tick, in order.
    EveryTick,
    /// Only the first message at or after [`Role::due_s`] (guidance's sampling times); the
    /// others are read and passed over.
    WhenDue,
}

/// One tick as a role sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// \[tick\] index k.
    pub tick: u64,
    /// \[s\] grid time t_k = k·Δt ([`crate::tick_time_s`]).
    pub t_s: f64,
    /// \[s\] integration step of this tick: `cmd.step_dt(t_k, Δt)` (Δt without a command).
    pub step_s: f64,
    /// This tick's step ends at the cut-off (τ = 1).
    pub cutoff: bool,
    /// The last tick of the run: the cut-off or the stop time ([`Tick::is_last`]).
    pub last: bool,
    /// Inputs were rejected since the previous tick (the source flags its output).
    pub rejected_inputs: bool,
}

impl Tick {
    /// The tick `tick` at `t_s` of a run whose first tick not run is `tick_end`, with the
    /// command in force `cmd` and control period `dt_s`. **The end-of-run rule, written
    /// once:** a tick is the last when its step ends at the cut-off or `tick + 1 ≥ tick_end`.
    pub fn new(
        tick: u64,
        t_s: f64,
        dt_s: f64,
        tick_end: u64,
        cmd: Option<&GuidanceCommand>,
    ) -> Self {
        let (step_s, cutoff) = cmd.map_or((dt_s, false), |c| c.step_dt(t_s, dt_s));
        Self {
            tick,
            t_s,
            step_s,
            cutoff,
            last: Self::is_last(tick, tick_end, cutoff),
            rejected_inputs: false,
        }
    }

    /// The end-of-run rule: `cutoff || tick + 1 ≥ tick_end`.
    pub fn is_last(tick: u64, tick_end: u64, cutoff: bool) -> bool {
        cutoff || tick.saturating_add(1) >= tick_end
    }
}

/// How a run ended, for [`Role::finish`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunEnd {
    /// The cut-off was reached (τ = 1); false: stopped at the stop time.
    pub reached_cutoff: bool,
    /// \[tick\] next tick index (ticks integrated from 0).
    pub ticks: u64,
    /// \[s\] wall time of the loop.
    pub wall_s: f64,
}

/// Role-specific counters for the timing report (name, value).
pub type Counter = (&'static str, u64);

/// The roles whose output a process of role `R` waits for tick by tick: its input's
/// publisher, and guidance when it awaits the command when due. A missed input deadline of
/// `R` is one of these not answering (or one further up the chain).
pub fn awaited_roles<R: Role>() -> Vec<ipc_types::Role> {
    let mut v = vec![crate::runtime::publisher_of(R::INPUT_TOPIC)];
    if R::COMMAND == CommandUse::AwaitWhenDue {
        v.push(ipc_types::Role::Guidance);
    }
    v
}

/// The model-facing contract of a rig process (see the [module docs](self)).
pub trait Role {
    /// Which process this is.
    const ID: ipc_types::Role;
    /// The input topic.
    const INPUT_TOPIC: Topic;
    /// The output topic.
    const OUTPUT_TOPIC: Topic;
    /// How the guidance command is used.
    const COMMAND: CommandUse;
    /// Which inputs are needed.
    const INPUT: InputUse = InputUse::EveryTick;
    /// The tick source (the plant): [`Role::lead`] publishes before the input is awaited.
    const SOURCE: bool = false;
    /// The input payload.
    type Input: WirePayload + Default;
    /// The output payload.
    type Output: WirePayload + Default;

    /// Tick source only: the output of tick `t` before its input (state(k)).
    fn lead(&mut self, _t: &Tick, _out: &mut Self::Output) -> Result<(), NodeError> {
        Ok(())
    }

    /// Tick source only: work kept off the chain's critical path, done after the output of
    /// [`Role::lead`] is published and before the tick's input is awaited (the plant
    /// finishes the last tick's bookkeeping and prepares its next step here, while the
    /// chain computes). Every loop calls it at that point, in process too, so it may change
    /// only when a result is computed, never which. Default: nothing (a wrapper such as
    /// `node::hooks::Hooked` forwards it, as every method).
    fn after_lead(&mut self) -> Result<(), NodeError> {
        Ok(())
    }

    /// One tick: `input` of tick `t`, the command in force `cmd` (per [`Role::COMMAND`]).
    /// Fills `out`'s body (not its header) and returns whether to publish it. A tick
    /// source returns false (its output went out in [`Role::lead`]).
    fn step(
        &mut self,
        t: &Tick,
        input: &Self::Input,
        cmd: Option<&GuidanceCommand>,
        out: &mut Self::Output,
    ) -> Result<bool, NodeError>;

    /// [`InputUse::WhenDue`] only: \[s\] the time from which the next input is needed;
    /// `None` when none is (the role has finished its part).
    fn due_s(&self) -> Option<f64> {
        None
    }

    /// Real time only: \[ns\] how long after its publish stamp `input` may be used (a
    /// scripted link delay; 0: at once). The real-time loop of a follower sleeps until
    /// the input's stamp plus this before it steps.
    fn input_delay_ns(&self, _input: &Self::Input) -> u64 {
        0
    }

    /// Lockstep: whether a scripted restart of a process is at hand, judged from `input`
    /// (the input of this tick, for the command wait) or, with `None`, from what the role
    /// saw last (for the wait for this tick's input). Then the runtime waits up to the
    /// restart allowance instead of the input deadline, and a dead guidance publisher is
    /// not a fault (the restarted process takes over its topic).
    fn awaits_restart(&self, _input: Option<&Self::Input>) -> bool {
        false
    }

    /// A restarted process (`role_restart`): the output of the tick it was killed at,
    /// made from the state and the input it saved then: that tick (made with the control
    /// period `dt_s` and `tick_end`), `out` filled, and `cmd` holding the command in force
    /// at that tick when the role uses one; the runtime publishes `out` before its loop
    /// and goes on from the next tick. `None` for a process that was not restarted.
    fn resume(
        &mut self,
        _dt_s: f64,
        _tick_end: u64,
        _cmd: &mut crate::lockstep::CommandSlot,
        _out: &mut Self::Output,
    ) -> Result<Option<Tick>, NodeError> {
        Ok(None)
    }

    /// Test hooks only: a message to publish, unvalidated, just before `out`.
    fn before_publish(&mut self, _t: &Tick, _out: &Self::Output) -> Option<Self::Output> {
        None
    }

    /// The run ended (the source writes its result).
    fn finish(&mut self, _end: &RunEnd) -> Result<(), NodeError> {
        Ok(())
    }

    /// Role-specific counters for the timing report.
    fn counters(&self) -> Vec<Counter> {
        Vec::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{CommandWindow, Header};

    #[test]
    fn last_tick_rule_is_cutoff_or_stop() {
        // Truth: the in-process loop's `while !done { if t >= stop_t break }` with tick_end
        // the first tick at or after the stop time.
        assert!(!Tick::is_last(3, 10, false));
        assert!(Tick::is_last(9, 10, false));
        assert!(Tick::is_last(3, 10, true));
        assert!(Tick::is_last(u64::MAX, u64::MAX, false));
    }

    #[test]
    fn step_is_the_commands_step_or_the_period_without_one() {
        let w = CommandWindow {
            interval_j: 0,
            t_start_s: 0.0,
            t_end_s: 100.5,
            tau_start: 0.9,
            tau_end: 1.0,
            tf_s: 100.5,
            n_samples: 2,
            final_interval: true,
            cutoff_t_s: 100.5,
        };
        let c = GuidanceCommand::sampled(Header::default(), &w, |_| (0.0, 0.0)).expect("valid");
        let t = Tick::new(100, 100.0, 1.0, 1000, Some(&c));
        assert_eq!(t.step_s, 0.5);
        assert!(t.cutoff && t.last);
        let t = Tick::new(5, 5.0, 1.0, 1000, None);
        assert_eq!((t.step_s, t.cutoff, t.last), (1.0, false, false));
    }
}
