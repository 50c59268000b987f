//! `Input::await_tick` against real iceoryx2 ports on a private prefix: the message of the
//! tick waited for, stale and future ticks, invalid messages, sequence gaps, a missed
//! deadline, Stop, and a dead publisher.
//!
//! Truth: what the test published (ticks, sequence numbers, one NaN), the deadline it set
//! (a wait is at least that long; no upper bound is asserted), and `node::exit`.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use ipc_types::{
    create_node, open_run_control, open_torque_command, rig_config, Header, Reason, Role,
    RunCommand, RunControl, RunMode, TopicPublisher, TopicSubscriber, TorqueCommand,
};
use node::cli::Cpu;
use node::wait::{waitset, Awaited, Input, Waiter};
use node::{Health, NodeArgs, NodeError, Process, StopReason};

/// Deadline of the waits that must time out.
const SHORT_DEADLINE: Duration = Duration::from_millis(50);
/// Deadline of the waits that must not (a deadlock guard).
const LONG_DEADLINE: Duration = Duration::from_secs(10);
const RUN_ID: u64 = 77;

struct Prefix(String);

impl Prefix {
    fn new(name: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        Self(format!(
            "nodet{}_{}_{name}_",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ))
    }
}

impl Drop for Prefix {
    fn drop(&mut self) {
        if let Ok(d) = std::fs::read_dir("/dev/shm") {
            for e in d.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.0) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }
}

fn args(prefix: &str) -> NodeArgs {
    NodeArgs {
        prefix: prefix.to_string(),
        config: PathBuf::from("unused.toml"),
        run_id: Some(RUN_ID),
        cpu: Cpu(None),
        start_timeout_s: 1.0,
        log_level: None,
        rig_pid: None,
    }
}

fn torque(tick: u64, seq: u64, x: f64) -> TorqueCommand {
    TorqueCommand {
        header: Header::new(tick, tick as f64, 0, seq),
        torque_b_nm: [x, 0.0, 0.0],
        interval_j: 0,
        events: 0,
    }
}

/// A process of `role` on `p` subscribed to the torque command, and a torque publisher on a
/// second node of the prefix (the attitude's side). The node is returned to keep it alive.
fn torque_link(
    p: &Prefix,
    role: Role,
) -> (
    Process,
    TopicSubscriber<TorqueCommand>,
    iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    TopicPublisher<TorqueCommand>,
) {
    let proc = Process::open(role, &args(&p.0)).expect("process");
    let sub = open_torque_command(proc.node())
        .expect("topic")
        .subscriber()
        .expect("sub");
    let other = create_node(&rig_config(&p.0).expect("cfg"), "test-attitude").expect("node");
    let publ = open_torque_command(&other)
        .expect("topic")
        .publisher()
        .expect("pub");
    (proc, sub, other, publ)
}

#[test]
fn await_tick_takes_its_tick_drops_stale_rejects_invalid_and_counts_gaps() {
    let p = Prefix::new("take");
    let (proc, sub, _other, publ) = torque_link(&p, Role::Wheels);
    let ws = waitset().expect("ws");
    let waiter = Waiter::new(&ws, &[&sub, proc.control()]).expect("waiter");
    let mut input = Input::new(&sub, 0, Role::Attitude);
    let mut h = Health::default();

    // Stale tick 0, then tick 1: tick 1 is returned, tick 0 counted as stale.
    publ.publish(&torque(0, 0, 0.1)).expect("send");
    publ.publish(&torque(1, 1, 0.2)).expect("send");
    let got = input
        .await_tick(&proc, &mut h, &waiter, 1, RUN_ID, 1, Some(LONG_DEADLINE))
        .expect("await");
    assert_eq!(got, Awaited::Got(torque(1, 1, 0.2)));
    assert_eq!(h.rejects.get(Reason::Stale), 1);

    // A NaN message (sent unvalidated) then a valid one: the NaN is rejected, not lost.
    publ.publish_unchecked(&torque(2, 2, f64::NAN))
        .expect("send");
    publ.publish(&torque(2, 3, 0.3)).expect("send");
    let got = input
        .await_tick(&proc, &mut h, &waiter, 1, RUN_ID, 2, Some(LONG_DEADLINE))
        .expect("await");
    assert_eq!(got, Awaited::Got(torque(2, 3, 0.3)));
    assert_eq!(h.rejects.get(Reason::NonFinite), 1);
    assert_eq!(h.lost_messages, 0);

    // Sequence 4 and 5 never sent: two messages lost.
    publ.publish(&torque(3, 6, 0.4)).expect("send");
    let got = input
        .await_tick(&proc, &mut h, &waiter, 1, RUN_ID, 3, Some(LONG_DEADLINE))
        .expect("await");
    assert_eq!(got, Awaited::Got(torque(3, 6, 0.4)));
    assert_eq!(h.lost_messages, 2);

    // A message for a later tick than the one waited for breaks the protocol.
    publ.publish(&torque(9, 7, 0.5)).expect("send");
    let e = input
        .await_tick(&proc, &mut h, &waiter, 1, RUN_ID, 4, Some(LONG_DEADLINE))
        .unwrap_err();
    assert!(matches!(e, NodeError::Protocol(_)), "{e}");
    assert_eq!(e.exit_code(), node::exit::FAULT);
}

#[test]
fn a_silent_input_misses_its_deadline_and_the_fault_names_topic_publisher_and_tick() {
    let p = Prefix::new("deadline");
    let proc = Process::open(Role::Plant, &args(&p.0)).expect("process");
    let sub = open_torque_command(proc.node())
        .expect("topic")
        .subscriber()
        .expect("sub");
    let ws = waitset().expect("ws");
    let waiter = Waiter::new(&ws, &[&sub, proc.control()]).expect("waiter");
    let mut input = Input::new(&sub, 0, Role::Attitude);
    let mut h = Health::default();
    let t0 = Instant::now();
    let e = input
        .await_tick(&proc, &mut h, &waiter, 1, RUN_ID, 42, Some(SHORT_DEADLINE))
        .unwrap_err();
    assert!(t0.elapsed() >= SHORT_DEADLINE);
    match &e {
        NodeError::Deadline {
            topic, from, tick, ..
        } => {
            assert_eq!(*topic, "hil/attitude/torque_cmd");
            assert_eq!(*from, Role::Attitude);
            assert_eq!(*tick, 42);
        }
        other => panic!("not a deadline: {other}"),
    }
    assert_eq!(h.missed_deadlines, 1);
    assert_eq!(e.exit_code(), node::exit::FAULT);
}

#[test]
fn stop_of_this_run_ends_a_wait_and_other_runs_are_ignored() {
    let p = Prefix::new("stop");
    let proc = Process::open(Role::Attitude, &args(&p.0)).expect("process");
    let sub = open_torque_command(proc.node())
        .expect("topic")
        .subscriber()
        .expect("sub");
    let rig = create_node(&rig_config(&p.0).expect("cfg"), "test-rig").expect("node");
    let control = open_run_control(&rig)
        .expect("topic")
        .publisher()
        .expect("pub");
    let ws = waitset().expect("ws");
    let waiter = Waiter::new(&ws, &[&sub, proc.control()]).expect("waiter");
    let mut input = Input::new(&sub, 0, Role::Attitude);
    let mut h = Health::default();
    let msg = |run_id, command: RunCommand| RunControl {
        header: Header::new(0, 0.0, 0, 0),
        run_id,
        scenario_hash: 0,
        tick_start: 0,
        tick_end: 10,
        control_period_s: 1.0,
        time_scale: 0.0,
        input_deadline_s: 1.0,
        command: command.to_wire(),
        mode: RunMode::Lockstep.to_wire(),
        reserved: [0; 6],
    };
    control
        .publish(&msg(RUN_ID + 1, RunCommand::Abort))
        .expect("send");
    control
        .publish(&msg(RUN_ID, RunCommand::Stop))
        .expect("send");
    let got = input
        .await_tick(&proc, &mut h, &waiter, 1, RUN_ID, 0, Some(LONG_DEADLINE))
        .expect("await");
    assert_eq!(got, Awaited::Stopped(StopReason::Stop));
    assert_eq!(StopReason::Stop.exit_code(), node::exit::OK);
}

#[test]
fn a_publisher_that_closes_cleanly_ends_the_wait_as_upstream_gone() {
    let p = Prefix::new("gone");
    let proc = Process::open(Role::Wheels, &args(&p.0)).expect("process");
    let sub = open_torque_command(proc.node())
        .expect("topic")
        .subscriber()
        .expect("sub");
    let ws = waitset().expect("ws");
    let waiter = Waiter::new(&ws, &[&sub, proc.control()]).expect("waiter");
    let mut input = Input::new(&sub, 0, Role::Attitude);
    let mut h = Health::default();
    {
        let other = create_node(&rig_config(&p.0).expect("cfg"), "test-attitude").expect("node");
        let publ = open_torque_command(&other)
            .expect("topic")
            .publisher()
            .expect("pub");
        publ.publish(&torque(0, 0, 0.1)).expect("send");
        // The tick sent before closing is still delivered...
        let got = input
            .await_tick(&proc, &mut h, &waiter, 1, RUN_ID, 0, Some(LONG_DEADLINE))
            .expect("await");
        assert_eq!(got, Awaited::Got(torque(0, 0, 0.1)));
    }
    // ...and after the publisher's clean exit the next wait ends without a fault.
    let got = input
        .await_tick(&proc, &mut h, &waiter, 1, RUN_ID, 1, Some(LONG_DEADLINE))
        .expect("await");
    assert_eq!(got, Awaited::UpstreamGone);
    assert_eq!(h.missed_deadlines, 0);
}

/// The real-time input wait (`node::realtime::wait_inputs_until`, `[realtime] input_wait`)
/// against real ports. Truth: the strategy's definition (`BACKOFF_SPINS` spins and
/// `BACKOFF_YIELDS` yields return at once, then the wait blocks) and what the test sent.
/// Times are only bounded from below (a wait is at least its deadline), never from above.
#[test]
fn the_real_time_wait_spins_and_yields_then_blocks_until_its_deadline_or_an_input() {
    use node::realtime::wait_inputs_until;
    use node::wait::{Idle, WaitStrategy, BACKOFF_SPINS, BACKOFF_YIELDS};
    use timing::Clock as _;
    let p = Prefix::new("rtwait");
    let (_proc, sub, _other, publ) = torque_link(&p, Role::Wheels);
    let clock = timing::MonotonicClock::new().expect("clock");
    let short = SHORT_DEADLINE.as_nanos() as u64;
    // Consume what the port set-up notified (a zero-length blocking step: ppoll, timeout 0).
    let now = clock.now_ns();
    let _ =
        wait_inputs_until(&[&sub], &mut Idle::new(WaitStrategy::Block), now, now).expect("drain");

    // Backoff, nothing sent: the first spins and yields return at once with nothing fired,
    // however far the deadline; the next step blocks until the deadline.
    let mut idle = Idle::new(WaitStrategy::Backoff);
    let far = clock.now_ns() + LONG_DEADLINE.as_nanos() as u64;
    for _ in 0..BACKOFF_SPINS + BACKOFF_YIELDS {
        let o = wait_inputs_until(&[&sub], &mut idle, clock.now_ns(), far).expect("wait");
        assert!(!o.fired(0));
    }
    let t0 = clock.now_ns();
    let o = wait_inputs_until(&[&sub], &mut idle, t0, t0 + short).expect("wait");
    assert!(!o.fired(0));
    assert!(
        clock.now_ns() - t0 >= short,
        "the blocking step ended early"
    );

    // Block: the first step blocks; a pending input ends it at once (fired, consumed).
    publ.publish(&torque(1, 0, 0.1)).expect("send");
    let mut idle = Idle::new(WaitStrategy::Block);
    let o = wait_inputs_until(&[&sub], &mut idle, clock.now_ns(), far).expect("wait");
    assert!(o.fired(0), "the pending input did not end the wait");
    assert!(
        sub.receive_unchecked().expect("receive").is_some(),
        "the message is still there"
    );

    // Block with nothing pending: the first step waits its whole deadline.
    let mut idle = Idle::new(WaitStrategy::Block);
    let t0 = clock.now_ns();
    let o = wait_inputs_until(&[&sub], &mut idle, t0, t0 + short).expect("wait");
    assert!(!o.fired(0));
    assert!(clock.now_ns() - t0 >= short);
}
