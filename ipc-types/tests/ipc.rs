//! In-process IPC tests through the real topology functions: two (or more) nodes in one
//! process, each test on its own rig prefix. Waits use a watchdog (fail after
//! `WATCHDOG`), never a maximum-runtime assertion.
//!
//! Truth: what was published (bytes compared exactly), the schema values each side was given,
//! and the QoS constants of `ipc_types::topology`.

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use ipc_types::topology::{open_topic_with_schema, TICK_EVENT_DEADLINE, TICK_QOS};
use ipc_types::*;

/// Deadlock guard for every wait in these tests.
const WATCHDOG: Duration = Duration::from_secs(10);

/// A rig prefix no other test (or concurrently running test binary) uses. On drop (after the
/// test's nodes, which are declared later and so dropped first) it removes the per-prefix
/// files iceoryx2 leaves in /dev/shm (one 16-byte node-management file per prefix), so runs
/// with ever-new prefixes do not accumulate litter.
struct TestRig {
    prefix: String,
    config: iceoryx2::config::Config,
}

impl TestRig {
    fn new(test: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let prefix = format!(
            "it{}_{}_{}_",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed),
            test
        );
        let config = rig_config(&prefix).expect("config");
        Self { prefix, config }
    }
}

impl Drop for TestRig {
    fn drop(&mut self) {
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for entry in entries.flatten() {
                if entry
                    .file_name()
                    .to_string_lossy()
                    .starts_with(&self.prefix)
                {
                    let _ = std::fs::remove_file(entry.path());
                }
            }
        }
    }
}

fn node(config: &iceoryx2::config::Config, name: &str) -> Node<ipc::Service> {
    create_node(config, name).expect("node")
}

/// Polls `f` until it returns `Some`, failing the test after the watchdog.
fn wait_for<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(
            start.elapsed() < WATCHDOG,
            "watchdog: {what} did not happen"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn bytes_of<T: Copy>(v: &T) -> Vec<u8> {
    // SAFETY: wire payloads are `#[repr(C)]` and tightly packed (no padding, checked at
    // compile time), so every byte is initialised.
    unsafe { std::slice::from_raw_parts(v as *const T as *const u8, size_of::<T>()).to_vec() }
}

/// Publishes `msg` from node `a` on `topic` and receives it on node `b`, waking on the event.
fn round_trip<T: WirePayload + PartialEq>(
    a: &Node<ipc::Service>,
    b: &Node<ipc::Service>,
    topic: Topic,
    msg: T,
) {
    let ca = open_topic::<T>(a, topic).expect("open on a");
    let cb = open_topic::<T>(b, topic).expect("open on b");
    let subscriber = cb.subscriber().expect("subscriber");
    let publisher = ca.publisher().expect("publisher");
    let delivery = publisher.publish(&msg).expect("publish");
    assert_eq!(delivery.subscribers, 1, "{topic:?}");
    let n = wait_for("data notification", || {
        let n = subscriber.take_notifications().expect("listener");
        (n.data > 0).then_some(n)
    });
    assert!(n.data >= 1);
    let mut rejects = RejectCounter::new();
    let got = subscriber
        .receive(&mut rejects)
        .expect("receive")
        .expect("a sample after its notification");
    assert_eq!(bytes_of(&got), bytes_of(&msg), "{topic:?}: bytes differ");
    assert!(got == msg);
    assert_eq!(rejects.total(), 0);
    assert!(subscriber.receive(&mut rejects).expect("receive").is_none());
}

#[test]
fn every_payload_round_trips_between_two_nodes() {
    let rig_config = TestRig::new("rt");
    let config = &rig_config.config;
    let a = node(config, "hil-a");
    let b = node(config, "hil-b");
    let mut state = PlantState::example();
    state.header.stamp_ns = 123_456_789;
    round_trip(&a, &b, Topic::PlantState, state);
    round_trip(&a, &b, Topic::GuidanceCommand, GuidanceCommand::example());
    round_trip(&a, &b, Topic::TorqueCommand, TorqueCommand::example());
    round_trip(&a, &b, Topic::WheelTelemetry, WheelTelemetry::example());
    for role in Role::ALL {
        let mut hb = Heartbeat::example();
        hb.role = role.to_wire();
        round_trip(&a, &b, Topic::Heartbeat(*role), hb);
    }
    round_trip(&a, &b, Topic::RunControl, RunControl::example());
}

#[test]
fn service_names_are_the_documented_ones() {
    let names: Vec<&str> = Topic::ALL.iter().map(|t| service_name(*t)).collect();
    assert_eq!(
        names,
        [
            "hil/plant/state",
            "hil/guidance/command",
            "hil/attitude/torque_cmd",
            "hil/wheels/telemetry",
            "hil/plant/heartbeat",
            "hil/guidance/heartbeat",
            "hil/attitude/heartbeat",
            "hil/wheels/heartbeat",
            "hil/rig/heartbeat",
            "hil/rig/control",
        ]
    );
}

#[test]
fn schema_mismatch_is_refused_and_names_both_values() {
    let rig_config = TestRig::new("schema");
    let config = &rig_config.config;
    let foreign = node(config, "hil-foreign");
    let ours = node(config, "hil-ours");
    let foreign_schema = "hil/v1/0123456789abcdef";
    assert_ne!(foreign_schema, SCHEMA_ATTRIBUTE);
    // A foreign build creates the service first ...
    let _held = open_topic_with_schema::<PlantState>(&foreign, Topic::PlantState, foreign_schema)
        .expect("foreign build creates the service");
    // ... and this build is refused, with both values named.
    let err = open_plant_state(&ours).expect_err("must be refused");
    match &err {
        OpenError::SchemaMismatch {
            service,
            pattern,
            ours,
            theirs,
        } => {
            assert_eq!(*service, "hil/plant/state");
            assert_eq!(*pattern, "publish-subscribe");
            assert_eq!(ours, SCHEMA_ATTRIBUTE);
            assert_eq!(theirs, foreign_schema);
        }
        other => panic!("expected SchemaMismatch, got {other}"),
    }
    let text = err.to_string();
    assert!(
        text.contains(SCHEMA_ATTRIBUTE) && text.contains(foreign_schema),
        "{text}"
    );

    // The other way round: a foreign build opening a service this build created.
    let _ours_held = open_torque_command(&ours).expect("ours creates torque_cmd");
    let err =
        open_topic_with_schema::<TorqueCommand>(&foreign, Topic::TorqueCommand, foreign_schema)
            .expect_err("foreign refused");
    match err {
        OpenError::SchemaMismatch { ours, theirs, .. } => {
            assert_eq!(
                (ours.as_str(), theirs.as_str()),
                (foreign_schema, SCHEMA_ATTRIBUTE)
            );
        }
        other => panic!("expected SchemaMismatch, got {other}"),
    }
}

#[test]
fn schema_mismatch_on_the_event_service_and_missing_attribute_are_refused() {
    let rig_config = TestRig::new("schemaev");
    let config = &rig_config.config;
    let raw = node(config, "hil-raw");
    let ours = node(config, "hil-ours");
    let name = ServiceName::new("hil/wheels/telemetry").expect("name");
    // Only the event service exists, created by a foreign build with the same QoS otherwise.
    let key = AttributeKey::new(SCHEMA_KEY.as_bytes()).expect("key");
    let value = AttributeValue::new(b"hil/v1/ffffffffffffffff").expect("value");
    let _event = raw
        .service_builder(&name)
        .event()
        .create_with_attributes(
            &AttributeSpecifier::new()
                .define(&key, &value)
                .expect("define"),
        )
        .expect("raw event service");
    match open_wheel_telemetry(&ours).expect_err("refused") {
        OpenError::SchemaMismatch {
            pattern, theirs, ..
        } => {
            assert_eq!(
                (pattern, theirs.as_str()),
                ("event", "hil/v1/ffffffffffffffff")
            );
        }
        other => panic!("expected SchemaMismatch, got {other}"),
    }
    // A service without any schema attribute (a raw iceoryx2 program) is refused too.
    let name = ServiceName::new("hil/attitude/torque_cmd").expect("name");
    let _pubsub = raw
        .service_builder(&name)
        .publish_subscribe::<TorqueCommand>()
        .create()
        .expect("raw pub-sub");
    match open_torque_command(&ours).expect_err("refused") {
        OpenError::SchemaMismatch { theirs, .. } => assert_eq!(theirs, "<no schema attribute>"),
        other => panic!("expected SchemaMismatch, got {other}"),
    }
}

#[test]
fn other_qos_or_payload_type_is_refused_by_name() {
    let rig_config = TestRig::new("qos");
    let config = &rig_config.config;
    let raw = node(config, "hil-raw");
    let ours = node(config, "hil-ours");
    let key = AttributeKey::new(SCHEMA_KEY.as_bytes()).expect("key");
    let value = AttributeValue::new(SCHEMA_ATTRIBUTE.as_bytes()).expect("value");
    let attrs = AttributeSpecifier::new()
        .define(&key, &value)
        .expect("define");
    // Right schema, smaller subscriber buffer than TICK_QOS.
    let _small = raw
        .service_builder(&ServiceName::new("hil/plant/state").expect("name"))
        .publish_subscribe::<PlantState>()
        .subscriber_max_buffer_size(TICK_QOS.subscriber_buffer_size - 1)
        .create_with_attributes(&attrs)
        .expect("raw");
    match open_plant_state(&ours).expect_err("refused") {
        OpenError::QosMismatch { detail, .. } => {
            assert_eq!(detail, "DoesNotSupportRequestedMinBufferSize")
        }
        other => panic!("expected QosMismatch, got {other}"),
    }
    // Right schema, another payload type on the service.
    let _other_type = raw
        .service_builder(&ServiceName::new("hil/wheels/telemetry").expect("name"))
        .publish_subscribe::<u64>()
        .create_with_attributes(&attrs)
        .expect("raw");
    match open_wheel_telemetry(&ours).expect_err("refused") {
        OpenError::IncompatibleType { ours, size, .. } => {
            assert_eq!(
                (ours, size),
                ("hil::WheelTelemetry", size_of::<WheelTelemetry>())
            )
        }
        other => panic!("expected IncompatibleType, got {other}"),
    }
    // A payload type that does not belong to the topic is caught before iceoryx2.
    match open_topic::<TorqueCommand>(&ours, Topic::PlantState).expect_err("refused") {
        OpenError::WrongPayload { expected, .. } => assert_eq!(expected, "hil::PlantState"),
        other => panic!("expected WrongPayload, got {other}"),
    }
}

#[test]
fn two_prefixes_do_not_cross_talk() {
    let rig_cfg_a = TestRig::new("rigA");
    let cfg_a = &rig_cfg_a.config;
    let rig_cfg_b = TestRig::new("rigB");
    let cfg_b = &rig_cfg_b.config;
    let (a1, a2) = (node(cfg_a, "hil-plant"), node(cfg_a, "hil-attitude"));
    let (b1, b2) = (node(cfg_b, "hil-plant"), node(cfg_b, "hil-attitude"));
    let pub_a = open_plant_state(&a1)
        .expect("a")
        .publisher()
        .expect("pub a");
    let pub_b = open_plant_state(&b1)
        .expect("b")
        .publisher()
        .expect("pub b");
    let sub_a = open_plant_state(&a2)
        .expect("a")
        .subscriber()
        .expect("sub a");
    let sub_b = open_plant_state(&b2)
        .expect("b")
        .subscriber()
        .expect("sub b");
    // Each rig has exactly its own publisher and subscriber (same service name, same host).
    assert_eq!(
        pub_a
            .publish(&PlantState::example())
            .expect("send")
            .subscribers,
        1
    );
    let mut state_b = PlantState::example();
    state_b.header.tick = 99;
    assert_eq!(pub_b.publish(&state_b).expect("send").subscribers, 1);
    let mut rejects = RejectCounter::new();
    let got_a = wait_for("sample on rig A", || {
        sub_a.receive(&mut rejects).expect("rx")
    });
    let got_b = wait_for("sample on rig B", || {
        sub_b.receive(&mut rejects).expect("rx")
    });
    assert_eq!((got_a.header.tick, got_b.header.tick), (3, 99));
    assert!(sub_a.receive(&mut rejects).expect("rx").is_none());
    assert!(sub_b.receive(&mut rejects).expect("rx").is_none());
    // A node of rig B does not see rig A's service at all.
    let name = ServiceName::new("hil/guidance/command").expect("name");
    let _only_a = open_guidance_command(&a1).expect("a");
    assert!(
        !ipc::Service::does_exist(&name, cfg_b, MessagingPattern::PublishSubscribe).expect("query")
    );
    assert!(
        ipc::Service::does_exist(&name, cfg_a, MessagingPattern::PublishSubscribe).expect("query")
    );
}

#[test]
fn invalid_messages_are_refused_on_send_and_dropped_and_counted_on_receive() {
    let rig_config = TestRig::new("nan");
    let config = &rig_config.config;
    let (a, b) = (node(config, "hil-wheels"), node(config, "hil-plant"));
    let publisher = open_wheel_telemetry(&a)
        .expect("open")
        .publisher()
        .expect("pub");
    let subscriber = open_wheel_telemetry(&b)
        .expect("open")
        .subscriber()
        .expect("sub");
    let mut bad = WheelTelemetry::example();
    bad.torque_b_nm[1] = f64::NAN;
    // publish() validates and sends nothing.
    match publisher.publish(&bad).expect_err("refused") {
        PublishError::Invalid { source, .. } => {
            assert_eq!(
                (source.field, source.reason),
                ("torque_b_nm", Reason::NonFinite)
            )
        }
        other => panic!("expected Invalid, got {other}"),
    }
    let mut rejects = RejectCounter::new();
    assert!(subscriber.receive(&mut rejects).expect("rx").is_none());
    // A faulty publisher that skips validation: the reader drops and counts it.
    publisher.publish_unchecked(&bad).expect("raw send");
    let mut good = WheelTelemetry::example();
    good.header.seq = 4;
    publisher.publish(&good).expect("send");
    let got = wait_for("the valid sample", || {
        subscriber.receive(&mut rejects).expect("rx")
    });
    assert_eq!(got.header.seq, 4);
    assert_eq!(rejects.get(Reason::NonFinite), 1);
    assert_eq!(rejects.total(), 1);
    let last = rejects.last().expect("latest rejection");
    assert_eq!(
        (last.message, last.field, last.index.0),
        ("hil::WheelTelemetry", "torque_b_nm", Some(1))
    );
}

#[test]
fn one_publisher_per_topic_and_qos_visible_to_listeners() {
    let rig_config = TestRig::new("single");
    let config = &rig_config.config;
    let (a, b) = (node(config, "hil-a"), node(config, "hil-b"));
    let first = open_torque_command(&a)
        .expect("open")
        .publisher()
        .expect("first");
    match open_torque_command(&b).expect("open").publisher() {
        Err(PortError::Publisher { service, .. }) => assert_eq!(service, "hil/attitude/torque_cmd"),
        Ok(_) => panic!("a second publisher must be refused"),
        Err(other) => panic!("unexpected {other}"),
    }
    drop(first);
    let sub = open_torque_command(&b)
        .expect("open")
        .subscriber()
        .expect("sub");
    assert_eq!(sub.deadline(), Some(TICK_EVENT_DEADLINE));
    let cmd_sub = open_guidance_command(&b)
        .expect("open")
        .subscriber()
        .expect("sub");
    assert_eq!(cmd_sub.deadline(), None);
}

#[test]
fn publisher_life_cycle_reaches_listeners() {
    let rig_config = TestRig::new("life");
    let config = &rig_config.config;
    let (a, b) = (node(config, "hil-a"), node(config, "hil-b"));
    let sub = open_plant_state(&b)
        .expect("open")
        .subscriber()
        .expect("sub");
    let publisher = open_plant_state(&a)
        .expect("open")
        .publisher()
        .expect("pub");
    wait_for("publisher-created event", || {
        (sub.take_notifications()
            .expect("listener")
            .publisher_created
            > 0)
        .then_some(())
    });
    drop(publisher);
    wait_for("publisher-dropped event", || {
        (sub.take_notifications()
            .expect("listener")
            .publisher_dropped
            > 0)
        .then_some(())
    });
}

#[test]
fn guidance_command_history_reaches_a_late_subscriber() {
    let rig_config = TestRig::new("hist");
    let config = &rig_config.config;
    let (a, b) = (node(config, "hil-guidance"), node(config, "hil-attitude"));
    let publisher = open_guidance_command(&a)
        .expect("open")
        .publisher()
        .expect("pub");
    let mut cmd = GuidanceCommand::example();
    cmd.interval_j = 7;
    assert_eq!(publisher.publish(&cmd).expect("send").subscribers, 0);
    // Attitude joins after the command was published (e.g. after a restart).
    let sub = open_guidance_command(&b)
        .expect("open")
        .subscriber()
        .expect("sub");
    publisher.update_connections().expect("update");
    let mut rejects = RejectCounter::new();
    let got = wait_for("history sample", || sub.receive(&mut rejects).expect("rx"));
    assert_eq!(got.interval_j, 7);
}

#[test]
fn invalid_prefix_is_refused_with_its_text() {
    match rig_config("bad/prefix") {
        Err(ConfigError::InvalidPrefix { prefix, .. }) => assert_eq!(prefix, "bad/prefix"),
        Err(other) => panic!("unexpected {other}"),
        Ok(_) => panic!("a prefix with '/' must be refused"),
    }
    assert!(rig_config(topology::DEFAULT_RIG_PREFIX).is_ok());
}
