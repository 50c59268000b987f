//! A lockstep follower driven by arrivals: for a transport that hands each message to a
//! callback (the link's target side, `hil-link serve`, runs attitude inside its Zenoh
//! process this way) instead of a loop that waits on its ports.
//!
//! [`Follower`] owns the role, its health counters and the command in force. The transport
//! calls [`Follower::on_input`] and [`Follower::on_command`] as messages arrive; each returns
//! the output of the tick when it could be made, to be sent at once. A timer calls
//! [`Follower::check_deadline`]. The rules are those of the pulling loop of
//! [`crate::runtime`], from the same functions: the input order
//! ([`crate::lockstep::input_order`]), the command due ([`crate::command_due`]), its checks
//! ([`crate::lockstep::check_arrived_command`], [`crate::lockstep::is_replayed_command`]),
//! the end-of-run rule ([`Tick::new`]), the sequence accounting ([`Health::account_seq`]),
//! so the same messages give the same outputs, bit for bit.
//!
//! Scope: every-tick roles that are not the tick source and that await the command when due
//! or ignore it (attitude). A role that reads the command in force without waiting (wheels,
//! plant) or reads its input only when due (guidance) is refused by [`Follower::new`]; it
//! runs in its own process. No scripted restart of the role itself ([`Role::resume`]).
//!
//! Allocation-free per message.

use core::time::Duration;

use ipc_types::{GuidanceCommand, Header, Topic, WirePayload};

use crate::error::NodeError;
use crate::lockstep::{
    check_arrived_command, command_due, input_order, is_replayed_command, no_command_in_force,
    CommandSlot,
};
use crate::process::{Health, Started};
use crate::role::{CommandUse, InputUse, Role, Tick};
use crate::runtime::publisher_of;

/// What the follower waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waiting {
    /// The input of the next tick.
    Input,
    /// The command of the tick whose input is held (one is due).
    Command,
    /// Nothing: the role finished its part (its last tick is answered).
    Done,
}

/// A lockstep follower driven by arrivals (see the [module docs](self)).
pub struct Follower<R: Role> {
    role: R,
    dt_s: f64,
    tick_end: u64,
    /// \[tick\] the tick to answer next.
    tick: u64,
    deadline: Duration,
    restart_deadline: Duration,
    /// Armed after the first tick (the first input may take as long as the rig's start).
    armed: bool,
    cmd: CommandSlot,
    /// A command that arrived before the input of its tick.
    early_cmd: bool,
    input: Box<R::Input>,
    out: Box<R::Output>,
    waiting: Waiting,
    /// \[ns\] since when the follower waits for what [`Self::waiting`] says.
    since_ns: u64,
    next_input_seq: Option<u64>,
    next_cmd_seq: Option<u64>,
    seq: u64,
    /// The health counters the heartbeats carry.
    pub h: Health,
}

impl<R: Role> Follower<R> {
    /// The follower of `role` for the accepted Start `started` of a run with control period
    /// `dt_s`, the command in force `cmd` (a segment's), at `now_ns` \[ns\]; `restart_deadline`
    /// is the wait allowed while a scripted restart up the chain is at hand.
    pub fn new(
        role: R,
        started: &Started,
        dt_s: f64,
        cmd: CommandSlot,
        restart_deadline: Duration,
        now_ns: u64,
    ) -> Result<Self, NodeError> {
        if R::SOURCE || R::INPUT != InputUse::EveryTick || R::COMMAND == CommandUse::InForce {
            return Err(NodeError::Protocol(format!(
                "{} cannot be driven by arrivals (only a follower that awaits its command or has none)",
                R::ID.slug()
            )));
        }
        let mut h = Health::default();
        h.state = ipc_types::ProcessState::Running;
        h.mark_start();
        Ok(Self {
            role,
            dt_s,
            tick_end: started.control.tick_end,
            tick: started.control.tick_start,
            deadline: started.deadline,
            restart_deadline,
            armed: false,
            cmd,
            early_cmd: false,
            input: Box::default(),
            out: Box::default(),
            waiting: Waiting::Input,
            since_ns: now_ns,
            next_input_seq: None,
            next_cmd_seq: None,
            seq: 0,
            h,
        })
    }

    /// What the follower waits for now.
    pub fn waiting(&self) -> Waiting {
        self.waiting
    }

    /// The input `m` arrived at `now_ns` \[ns\] (validated by the transport). Returns the
    /// output of its tick when it could be made (a due command may still be missing), header
    /// stamped with `now_ns`; an older tick's input is stale (counted), a later one breaks the
    /// protocol.
    pub fn on_input(&mut self, m: &R::Input, now_ns: u64) -> Result<Option<&R::Output>, NodeError> {
        let hd = *m.header();
        self.next_input_seq = Some(self.h.account_seq(self.next_input_seq, hd.seq, 0));
        let topic = R::INPUT_TOPIC.service_name();
        let this_tick = match self.waiting {
            Waiting::Input => input_order(topic, hd.tick, self.tick)?,
            // Its state is held: the same tick again, or an older one, is stale; a later one
            // means the chain went on without this tick's command.
            Waiting::Command => {
                input_order(topic, hd.tick, self.tick)?;
                false
            }
            Waiting::Done => false,
        };
        if !this_tick {
            self.h.rejects.record_stale();
            return Ok(None);
        }
        *self.input = *m;
        self.try_step(now_ns)
    }

    /// A guidance command `c` arrived at `now_ns` \[ns\] (validated by the transport). A
    /// replayed one (not newer than the one in force) is stale; one that arrives while another
    /// waits for its tick, or for a tick other than the one held, breaks the protocol.
    pub fn on_command(
        &mut self,
        c: &GuidanceCommand,
        now_ns: u64,
    ) -> Result<Option<&R::Output>, NodeError> {
        self.next_cmd_seq = Some(self.h.account_seq(self.next_cmd_seq, c.header.seq, 0));
        if R::COMMAND == CommandUse::Ignore {
            return Ok(None);
        }
        if is_replayed_command(self.cmd.get(), c) {
            self.h.rejects.record_stale();
            return Ok(None);
        }
        if self.early_cmd {
            let held = self.cmd.scratch().header.tick;
            return Err(NodeError::Protocol(format!(
                "guidance command for tick {} while the one for tick {held} waits for its state",
                c.header.tick
            )));
        }
        *self.cmd.scratch() = *c;
        self.early_cmd = true;
        match self.waiting {
            Waiting::Command => self.try_step(now_ns),
            // Checked against its tick when that tick's input is there (as the pulling loop
            // takes a buffered command).
            Waiting::Input | Waiting::Done => Ok(None),
        }
    }

    /// The held input's tick: install the command that arrived (checked), or wait for a due
    /// one, then step.
    fn try_step(&mut self, now_ns: u64) -> Result<Option<&R::Output>, NodeError> {
        let tick = self.tick;
        let t = self.input.header().t_s;
        if R::COMMAND == CommandUse::AwaitWhenDue {
            let due = command_due(self.cmd.get(), t);
            if self.early_cmd {
                check_arrived_command(self.cmd.scratch(), tick, due)?;
                self.cmd.install();
                self.early_cmd = false;
            } else if due {
                if self.waiting != Waiting::Command {
                    self.waiting = Waiting::Command;
                    self.since_ns = now_ns;
                }
                return Ok(None);
            }
            if self.cmd.get().is_none() {
                return Err(no_command_in_force(tick));
            }
        }
        let tk = Tick::new(tick, t, self.dt_s, self.tick_end, self.cmd.get());
        let publish = self
            .role
            .step(&tk, &self.input, self.cmd.get(), &mut self.out)?;
        *self.out.header_mut() = Header::new(tick, t, now_ns, self.seq);
        self.h.tick = tick;
        self.h.t_s = t;
        self.tick += 1;
        self.armed = true;
        self.since_ns = now_ns;
        self.waiting = if tk.last {
            self.h.state = ipc_types::ProcessState::Stopping;
            Waiting::Done
        } else {
            Waiting::Input
        };
        if !publish {
            return Ok(None);
        }
        self.seq += 1;
        Ok(Some(&self.out))
    }

    /// At `now_ns` \[ns\]: a missed deadline (counted) when the input, or a due command, has
    /// been waited for longer than the run's deadline (the restart allowance while a scripted
    /// restart up the chain is at hand). The first input is waited for without limit.
    pub fn check_deadline(&mut self, now_ns: u64) -> Result<(), NodeError> {
        let (topic, restart) = match self.waiting {
            Waiting::Done => return Ok(()),
            Waiting::Input if !self.armed => return Ok(()),
            Waiting::Input => (R::INPUT_TOPIC, self.role.awaits_restart(None)),
            Waiting::Command => (
                Topic::GuidanceCommand,
                self.role.awaits_restart(Some(&self.input)),
            ),
        };
        let d = if restart {
            self.restart_deadline
        } else {
            self.deadline
        };
        if Duration::from_nanos(now_ns.saturating_sub(self.since_ns)) < d {
            return Ok(());
        }
        self.h.missed_deadlines = self.h.missed_deadlines.saturating_add(1);
        Err(NodeError::Deadline {
            topic: topic.service_name(),
            from: publisher_of(topic),
            tick: self.tick,
            deadline_s: d.as_secs_f64(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lockstep::{tick_end, tick_time_s};
    use ipc_types::{CommandWindow, PlantState, RunCommand, RunControl, RunMode, TorqueCommand};

    /// A stand-in attitude: torque x = t_k + the command's first angle (so the output shows
    /// which command was in force), awaiting the command when due.
    #[derive(Default)]
    struct Echo;

    impl Role for Echo {
        const ID: ipc_types::Role = ipc_types::Role::Attitude;
        const INPUT_TOPIC: Topic = Topic::PlantState;
        const OUTPUT_TOPIC: Topic = Topic::TorqueCommand;
        const COMMAND: CommandUse = CommandUse::AwaitWhenDue;
        type Input = PlantState;
        type Output = TorqueCommand;
        fn step(
            &mut self,
            t: &Tick,
            _s: &PlantState,
            cmd: Option<&GuidanceCommand>,
            out: &mut TorqueCommand,
        ) -> Result<bool, NodeError> {
            let c = cmd.ok_or_else(|| no_command_in_force(t.tick))?;
            out.torque_b_nm = [t.t_s + c.alpha_rad[0], 0.0, 0.0];
            out.interval_j = c.interval_j;
            Ok(true)
        }
    }

    fn started(tick_start: u64, tick_end: u64) -> Started {
        let c = RunControl {
            run_id: 7,
            command: RunCommand::Start.to_wire(),
            mode: RunMode::Lockstep.to_wire(),
            tick_start,
            tick_end,
            input_deadline_s: 1.0,
            ..RunControl::default()
        };
        Started {
            control: c,
            deadline: Duration::from_secs(1),
        }
    }

    fn state(k: u64) -> PlantState {
        PlantState {
            header: Header::new(k, tick_time_s(k, 1.0), 0, k),
            ..PlantState::default()
        }
    }

    /// A command from tick `k` (interval `j`) ending at `t_end`, first angle `a`.
    fn command(k: u64, j: u64, t_end: f64, a: f64) -> GuidanceCommand {
        let w = CommandWindow {
            interval_j: j,
            t_start_s: tick_time_s(k, 1.0),
            t_end_s: t_end,
            tau_start: 0.0,
            tau_end: 0.1,
            tf_s: 1.0e6,
            n_samples: 2,
            final_interval: false,
            cutoff_t_s: 0.0,
        };
        GuidanceCommand::sampled(Header::new(k, tick_time_s(k, 1.0), 0, j), &w, |_| (a, 0.0))
            .expect("valid")
    }

    fn follower(end: u64) -> Follower<Echo> {
        Follower::new(
            Echo,
            &started(0, end),
            1.0,
            CommandSlot::new(None),
            Duration::from_secs(30),
            0,
        )
        .expect("a follower")
    }

    #[test]
    fn a_due_command_is_waited_for_in_either_order_and_ends_at_the_last_tick() {
        // Truth: the pulling loop's order (runtime::lockstep): tick k's torque needs
        // state(k) and, at a sampling tick, command(k), whichever arrives first; the end-of-run
        // rule (Tick::new) ends the part at tick_end - 1.
        let end = tick_end(6.0, 1.0);
        let mut f = follower(end);
        // Tick 0: the state first, then its command.
        assert!(f.on_input(&state(0), 10).unwrap().is_none());
        assert_eq!(f.waiting(), Waiting::Command);
        let out = *f
            .on_command(&command(0, 0, 3.0, 0.5), 20)
            .unwrap()
            .expect("torque(0)");
        assert_eq!(
            (out.header.tick, out.header.seq, out.torque_b_nm[0]),
            (0, 0, 0.5)
        );
        // Ticks 1, 2: no command due.
        for k in 1..3 {
            let out = *f.on_input(&state(k), 30).unwrap().expect("torque");
            assert_eq!(out.torque_b_nm[0], k as f64 + 0.5);
        }
        // Tick 3 is a sampling tick: its command arrives before its state.
        assert!(f
            .on_command(&command(3, 1, 100.0, 0.25), 40)
            .unwrap()
            .is_none());
        let out = *f.on_input(&state(3), 50).unwrap().expect("torque(3)");
        assert_eq!((out.interval_j, out.torque_b_nm[0]), (1, 3.25));
        for k in 4..end {
            assert!(f.on_input(&state(k), 60).unwrap().is_some());
        }
        assert_eq!(f.waiting(), Waiting::Done);
        assert_eq!(f.h.tick, end - 1);
        assert!(f.check_deadline(u64::MAX).is_ok(), "no deadline once done");
    }

    #[test]
    fn stale_inputs_and_replayed_commands_are_counted_a_future_tick_is_a_protocol_fault() {
        let mut f = follower(100);
        f.on_input(&state(0), 0).unwrap();
        f.on_command(&command(0, 0, 50.0, 0.0), 0)
            .unwrap()
            .expect("torque(0)");
        assert!(f.on_input(&state(0), 0).unwrap().is_none(), "tick 0 again");
        assert!(
            f.on_command(&command(0, 0, 50.0, 0.0), 0)
                .unwrap()
                .is_none(),
            "replayed"
        );
        assert_eq!(f.h.rejects.total(), 2);
        let e = f
            .on_input(&state(2), 0)
            .expect_err("tick 2 while waiting for 1");
        assert!(
            e.to_string()
                .contains("message for tick 2 while waiting for tick 1"),
            "{e}"
        );
    }

    #[test]
    fn a_command_for_another_tick_or_where_none_is_due_is_refused() {
        // Truth: the pulling loop's check_arrived_command messages.
        let mut f = follower(100);
        f.on_command(&command(1, 0, 50.0, 0.0), 0).unwrap();
        let e = f
            .on_input(&state(0), 0)
            .expect_err("command of tick 1 at tick 0");
        assert!(e.to_string().contains("where one was due"), "{e}");
        let mut f = follower(100);
        f.on_input(&state(0), 0).unwrap();
        f.on_command(&command(0, 0, 50.0, 0.0), 0).unwrap();
        f.on_command(&command(1, 1, 60.0, 0.0), 0).unwrap();
        let e = f.on_input(&state(1), 0).expect_err("none due at tick 1");
        assert!(e.to_string().contains("where none was due"), "{e}");
    }

    #[test]
    fn deadlines_arm_after_the_first_tick_and_name_the_publisher_waited_for() {
        let mut f = follower(100);
        assert!(
            f.check_deadline(10_000_000_000).is_ok(),
            "the first state: no limit"
        );
        f.on_input(&state(0), 0).unwrap();
        let e = f
            .check_deadline(1_000_000_000)
            .expect_err("the command is late");
        assert!(
            matches!(
                e,
                NodeError::Deadline {
                    from: ipc_types::Role::Guidance,
                    tick: 0,
                    ..
                }
            ),
            "{e}"
        );
        let mut f = follower(100);
        f.on_input(&state(0), 0).unwrap();
        f.on_command(&command(0, 0, 50.0, 0.0), 100).unwrap();
        assert!(f.check_deadline(999_999_999 + 100).is_ok(), "just inside");
        let e = f
            .check_deadline(1_000_000_100)
            .expect_err("state(1) is late");
        assert!(
            matches!(
                e,
                NodeError::Deadline {
                    from: ipc_types::Role::Plant,
                    tick: 1,
                    ..
                }
            ),
            "{e}"
        );
        assert_eq!(f.h.missed_deadlines, 1);
    }

    #[test]
    fn a_later_state_while_a_due_command_is_awaited_is_a_protocol_fault() {
        let mut f = follower(100);
        f.on_input(&state(0), 0).unwrap();
        assert_eq!(f.waiting(), Waiting::Command);
        assert!(
            f.on_input(&state(0), 0).unwrap().is_none(),
            "the held tick again"
        );
        assert_eq!(f.h.rejects.total(), 1);
        let e = f
            .on_input(&state(1), 0)
            .expect_err("tick 1 before command 0");
        assert!(
            e.to_string()
                .contains("message for tick 1 while waiting for tick 0"),
            "{e}"
        );
    }

    #[test]
    fn a_lost_input_is_counted_from_the_sequence_gap() {
        let mut f = follower(100);
        f.on_input(&state(0), 0).unwrap();
        f.on_command(&command(0, 0, 50.0, 0.0), 0).unwrap();
        let mut s = state(1);
        s.header.seq = 3; // seq 1 and 2 never arrived
        f.on_input(&s, 0).unwrap().expect("torque(1)");
        assert_eq!(f.h.lost_messages, 2);
    }
}
