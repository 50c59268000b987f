//! The rig's topology: service names, the QoS every process uses, the rig prefix, and the one
//! function per topic that opens a publish-subscribe service together with its event service.
//!
//! Every process must open services only through these functions: iceoryx2 fixes QoS when a
//! service is created, and an opener with different values fails (`DoesNotSupport…` /
//! `Incompatible…`); plain `open()` would skip the schema check (it ignores attributes).

use core::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::node_name::NodeName;
use iceoryx2::node::{Node, NodeBuilder, NodeCreationFailure};
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::update_connections::{ConnectionFailure, UpdateConnections};
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::{
    ipc, AttributeVerifier, EventId, FileName, MessagingPattern, SemanticString,
    SemanticStringError,
};
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::service_name::ServiceName;
use iceoryx2::service::Service as _;

use crate::msg::{
    GuidanceCommand, Heartbeat, PlantState, Role, RunControl, TorqueCommand, WheelTelemetry,
    WirePayload,
};
use crate::schema::{WireLayout, SCHEMA_ATTRIBUTE, SCHEMA_KEY};
use crate::validate::{InvalidField, RejectCounter};

/// Default rig prefix (iceoryx2 `config.global.prefix`) when a scenario names none.
pub const DEFAULT_RIG_PREFIX: &str = "hil_";

/// A rig topic: one publish-subscribe service plus its event service of the same name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// `hil/plant/state`, [`PlantState`].
    PlantState,
    /// `hil/guidance/command`, [`GuidanceCommand`].
    GuidanceCommand,
    /// `hil/attitude/torque_cmd`, [`TorqueCommand`].
    TorqueCommand,
    /// `hil/wheels/telemetry`, [`WheelTelemetry`].
    WheelTelemetry,
    /// `hil/<role>/heartbeat`, [`Heartbeat`], one service per role.
    Heartbeat(Role),
    /// `hil/rig/control`, [`RunControl`].
    RunControl,
}

impl Topic {
    /// Every topic (heartbeats of every role included).
    pub const ALL: [Topic; 10] = [
        Topic::PlantState,
        Topic::GuidanceCommand,
        Topic::TorqueCommand,
        Topic::WheelTelemetry,
        Topic::Heartbeat(Role::Plant),
        Topic::Heartbeat(Role::Guidance),
        Topic::Heartbeat(Role::Attitude),
        Topic::Heartbeat(Role::Wheels),
        Topic::Heartbeat(Role::Rig),
        Topic::RunControl,
    ];

    /// The iceoryx2 service name (used for both the pub-sub and the event service).
    pub const fn service_name(self) -> &'static str {
        service_name(self)
    }

    /// The QoS of this topic.
    pub const fn qos(self) -> Qos {
        match self {
            Topic::PlantState | Topic::TorqueCommand | Topic::WheelTelemetry => TICK_QOS,
            Topic::GuidanceCommand => COMMAND_QOS,
            Topic::Heartbeat(_) => HEARTBEAT_QOS,
            Topic::RunControl => CONTROL_QOS,
        }
    }

    /// The wire type name of the payload this topic carries.
    pub const fn payload_type_name(self) -> &'static str {
        match self {
            Topic::PlantState => PlantState::TYPE_NAME,
            Topic::GuidanceCommand => GuidanceCommand::TYPE_NAME,
            Topic::TorqueCommand => TorqueCommand::TYPE_NAME,
            Topic::WheelTelemetry => WheelTelemetry::TYPE_NAME,
            Topic::Heartbeat(_) => Heartbeat::TYPE_NAME,
            Topic::RunControl => RunControl::TYPE_NAME,
        }
    }
}

/// The service name of `topic`: `"hil/plant/state"`, `"hil/guidance/command"`,
/// `"hil/attitude/torque_cmd"`, `"hil/wheels/telemetry"`, `"hil/<role>/heartbeat"`,
/// `"hil/rig/control"`.
pub const fn service_name(topic: Topic) -> &'static str {
    match topic {
        Topic::PlantState => "hil/plant/state",
        Topic::GuidanceCommand => "hil/guidance/command",
        Topic::TorqueCommand => "hil/attitude/torque_cmd",
        Topic::WheelTelemetry => "hil/wheels/telemetry",
        Topic::Heartbeat(Role::Plant) => "hil/plant/heartbeat",
        Topic::Heartbeat(Role::Guidance) => "hil/guidance/heartbeat",
        Topic::Heartbeat(Role::Attitude) => "hil/attitude/heartbeat",
        Topic::Heartbeat(Role::Wheels) => "hil/wheels/heartbeat",
        Topic::Heartbeat(Role::Rig) => "hil/rig/heartbeat",
        Topic::RunControl => "hil/rig/control",
    }
}

/// Quality-of-service settings of one topic, applied identically by every process to the
/// pub-sub service and its event service (see [`open_topic`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// \[samples\] subscriber buffer (service maximum, and the size every subscriber port uses).
    pub subscriber_buffer_size: usize,
    /// \[samples\] history kept for late-joining subscribers (delivered on the publisher's next
    /// send or [`TopicPublisher::update_connections`]).
    pub history_size: usize,
    /// \[samples\] samples a subscriber may hold at once.
    pub subscriber_max_borrowed_samples: usize,
    /// \[samples\] samples a publisher may have loaned at once.
    pub publisher_max_loaned_samples: usize,
    /// Publishers (and notifiers) allowed: 1 everywhere, so a second writer on a topic (e.g. an
    /// emulator and a hardware driver at once) is refused.
    pub max_publishers: usize,
    /// Subscribers (and listeners) allowed.
    pub max_subscribers: usize,
    /// Nodes allowed to open the service.
    pub max_nodes: usize,
    /// true: a full subscriber buffer overwrites its oldest sample, the publisher never blocks
    /// (the default `RetryUntilDelivered` strategy would deadlock a lockstep loop on a stalled
    /// reader). Readers detect the loss by `header.seq`.
    pub safe_overflow: bool,
    /// Event deadline contract: the longest a publisher may go between notifications. A later
    /// notification is still delivered but reported as missed ([`Delivery::deadline_missed`]);
    /// listeners use it as their default WaitSet deadline ([`TopicSubscriber::deadline`]).
    /// `None` for topics without a fixed rate.
    pub event_deadline: Option<Duration>,
}

/// Nodes allowed per service: the five roles, the rig's monitor/recorder and tools, with room.
pub const MAX_NODES: usize = 16;

/// \[s\] event deadline of the per-tick topics: twice the default control period (1 s), so a
/// real-time run at 1× never trips it and a lockstep run (ticks of ~15 µs) trips it only on a
/// hang. Runs set tighter per-input deadlines with `RunControl::input_deadline_s`.
pub const TICK_EVENT_DEADLINE: Duration = Duration::from_secs(2);

/// \[s\] event deadline of the heartbeats: ten periods of the nominal 10 Hz rate.
pub const HEARTBEAT_EVENT_DEADLINE: Duration = Duration::from_secs(1);

/// QoS of the per-tick topics (plant state, torque command, wheel telemetry): buffer 4 (slack
/// for a real-time reader one or two ticks behind; lockstep has one sample in flight), no
/// history (a stale state must not replay into a new run), single publisher, 8 subscribers.
pub const TICK_QOS: Qos = Qos {
    subscriber_buffer_size: 4,
    history_size: 0,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 2,
    max_publishers: 1,
    max_subscribers: 8,
    max_nodes: MAX_NODES,
    safe_overflow: true,
    event_deadline: Some(TICK_EVENT_DEADLINE),
};

/// QoS of the guidance command: buffer 2, history 1 (an attitude process that (re)joins gets
/// the command in force), no deadline (its period is 2 h or 3 min of simulation time).
pub const COMMAND_QOS: Qos = Qos {
    subscriber_buffer_size: 2,
    history_size: 1,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 2,
    max_publishers: 1,
    max_subscribers: 8,
    max_nodes: MAX_NODES,
    safe_overflow: true,
    event_deadline: None,
};

/// QoS of the heartbeats: buffer 8 (the rig may read them in bursts), no history, deadline
/// [`HEARTBEAT_EVENT_DEADLINE`].
pub const HEARTBEAT_QOS: Qos = Qos {
    subscriber_buffer_size: 8,
    history_size: 0,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 2,
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: MAX_NODES,
    safe_overflow: true,
    event_deadline: Some(HEARTBEAT_EVENT_DEADLINE),
};

/// QoS of run control: buffer 4, history 1 (a process that starts after Start still gets it),
/// 16 subscribers (every process and tools), no deadline.
pub const CONTROL_QOS: Qos = Qos {
    subscriber_buffer_size: 4,
    history_size: 1,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 2,
    max_publishers: 1,
    max_subscribers: 16,
    max_nodes: MAX_NODES,
    safe_overflow: true,
    event_deadline: None,
};

/// Event ids used on every event service.
pub mod event_id {
    /// A new sample was published on the paired pub-sub service (notifiers' default id).
    pub const DATA: usize = 0;
    /// A notifier (i.e. a publisher) was created.
    pub const PUBLISHER_CREATED: usize = 1;
    /// A notifier was dropped (its process closed the port cleanly).
    pub const PUBLISHER_DROPPED: usize = 2;
    /// A notifier was found dead (its process crashed) and cleaned up.
    pub const PUBLISHER_DEAD: usize = 3;
    /// Largest id in use.
    pub const MAX: usize = 3;
}

/// Errors of [`rig_config`] and [`create_node`].
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The prefix is not a valid iceoryx2 file name (empty, too long, or contains `/`).
    #[error("invalid rig prefix {prefix:?}: {reason:?}")]
    InvalidPrefix {
        /// The prefix given.
        prefix: String,
        /// iceoryx2's reason.
        reason: SemanticStringError,
    },
    /// The node name is not a valid iceoryx2 node name.
    #[error("invalid node name {name:?}: {reason:?}")]
    InvalidNodeName {
        /// The name given.
        name: String,
        /// iceoryx2's reason.
        reason: SemanticStringError,
    },
    /// iceoryx2's root folder for this user ([`crate::owner::root_dir`]) is not a private
    /// folder of this user.
    #[error("iceoryx2 root folder {0}")]
    UnsafeRoot(crate::owner::Foreign),
    /// iceoryx2 could not create the node.
    #[error("creating node {name:?}: {source}")]
    Node {
        /// The node name.
        name: String,
        /// iceoryx2's error.
        #[source]
        source: NodeCreationFailure,
    },
}

/// The iceoryx2 configuration of a rig with prefix `prefix`: `Config::default()` (no config
/// file lookup, hence no "no config file" warning) with `global.prefix = prefix`. Rigs with
/// different prefixes share nothing (services, nodes, shared memory), so they run side by
/// side on one host. Pass the same config to `Node::list`/`Service::list`.
///
/// Its root path (node and service metadata) is this user's private folder
/// ([`crate::owner::ensure_root_dir`]: `/tmp/hil-rig-<uid>/`, 0700, created when missing and
/// refused when it is not ours), so users do not share or block each other's metadata.
pub fn rig_config(prefix: &str) -> Result<Config, ConfigError> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|reason| ConfigError::InvalidPrefix {
            prefix: prefix.to_string(),
            reason,
        })?;
    let root = crate::owner::ensure_root_dir().map_err(ConfigError::UnsafeRoot)?;
    let root = iceoryx2::prelude::Path::new(root.as_os_str().as_encoded_bytes()).map_err(|_| {
        ConfigError::UnsafeRoot(crate::owner::Foreign {
            path: root.clone(),
            uid: crate::owner::euid(),
            mode: 0,
            why: "is not a valid iceoryx2 path",
        })
    })?;
    config.global.set_root_path(&root);
    Ok(config)
}

/// Creates a node named `name` (e.g. `"hil-plant"`) on `config`, then makes the prefix's
/// files in `/dev/shm` owner-only ([`crate::owner::restrict_prefix_files`]).
pub fn create_node(config: &Config, name: &str) -> Result<Node<ipc::Service>, ConfigError> {
    let node_name = NodeName::new(name).map_err(|reason| ConfigError::InvalidNodeName {
        name: name.to_string(),
        reason,
    })?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .create::<ipc::Service>()
        .map_err(|source| ConfigError::Node {
            name: name.to_string(),
            source,
        })?;
    // The first node of a prefix creates iceoryx2's node-management file 0666: owner-only.
    crate::owner::restrict_prefix_files(&config.global.prefix.to_string());
    Ok(node)
}

/// Errors of the `open_*` functions.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The service exists with another schema: built from another version of `ipc-types`.
    #[error(
        "service {service} ({pattern}) speaks schema {theirs}, but this process speaks {ours}: \
         rebuild one side against the same ipc-types"
    )]
    SchemaMismatch {
        /// Service name.
        service: &'static str,
        /// `"publish-subscribe"` or `"event"`.
        pattern: &'static str,
        /// This build's schema attribute value.
        ours: String,
        /// The existing service's schema attribute value (or why it could not be read).
        theirs: String,
    },
    /// The service exists with another payload type (name, size or alignment).
    #[error(
        "service {service} carries another payload type than {ours} ({size} bytes, align \
         {align})"
    )]
    IncompatibleType {
        /// Service name.
        service: &'static str,
        /// This build's type name.
        ours: &'static str,
        /// \[bytes\] this build's size.
        size: usize,
        /// \[bytes\] this build's alignment.
        align: usize,
    },
    /// The service exists with other QoS: its creator did not use this crate's settings.
    #[error("service {service} ({pattern}) exists with other QoS ({detail}): every process must open it through ipc-types")]
    QosMismatch {
        /// Service name.
        service: &'static str,
        /// `"publish-subscribe"` or `"event"`.
        pattern: &'static str,
        /// iceoryx2's error variant.
        detail: String,
    },
    /// The payload type requested does not belong to the topic.
    #[error("topic {service} carries {expected}, not {requested}")]
    WrongPayload {
        /// Service name.
        service: &'static str,
        /// Type name the topic carries.
        expected: &'static str,
        /// Type name requested.
        requested: &'static str,
    },
    /// A name or attribute value is not accepted by iceoryx2.
    #[error("invalid {what} {value:?}")]
    InvalidName {
        /// What was being converted.
        what: &'static str,
        /// The string.
        value: String,
    },
    /// Any other failure to open or create the publish-subscribe service.
    #[error("opening publish-subscribe service {service}: {source}")]
    PubSub {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// Any other failure to open or create the event service.
    #[error("opening event service {service}: {source}")]
    Event {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: EventOpenOrCreateError,
    },
}

/// A topic opened by this process: the pub-sub service and its event service, both with the
/// topic's QoS and this build's schema attribute. Create ports with [`Channel::publisher`] and
/// [`Channel::subscriber`].
#[derive(Debug)]
pub struct Channel<T: WirePayload> {
    topic: Topic,
    pubsub: PubSubFactory<ipc::Service, T, ()>,
    event: EventFactory<ipc::Service>,
}

/// Opens (or creates) the plant-state topic on `node`.
pub fn open_plant_state(node: &Node<ipc::Service>) -> Result<Channel<PlantState>, OpenError> {
    open_topic(node, Topic::PlantState)
}

/// Opens (or creates) the guidance-command topic on `node`.
pub fn open_guidance_command(
    node: &Node<ipc::Service>,
) -> Result<Channel<GuidanceCommand>, OpenError> {
    open_topic(node, Topic::GuidanceCommand)
}

/// Opens (or creates) the torque-command topic on `node`.
pub fn open_torque_command(node: &Node<ipc::Service>) -> Result<Channel<TorqueCommand>, OpenError> {
    open_topic(node, Topic::TorqueCommand)
}

/// Opens (or creates) the wheel-telemetry topic on `node`.
pub fn open_wheel_telemetry(
    node: &Node<ipc::Service>,
) -> Result<Channel<WheelTelemetry>, OpenError> {
    open_topic(node, Topic::WheelTelemetry)
}

/// Opens (or creates) the heartbeat topic of `role` on `node`.
pub fn open_heartbeat(
    node: &Node<ipc::Service>,
    role: Role,
) -> Result<Channel<Heartbeat>, OpenError> {
    open_topic(node, Topic::Heartbeat(role))
}

/// Opens (or creates) the run-control topic on `node`.
pub fn open_run_control(node: &Node<ipc::Service>) -> Result<Channel<RunControl>, OpenError> {
    open_topic(node, Topic::RunControl)
}

/// Opens (or creates) `topic` with payload `T`, this build's schema and the topic's QoS.
/// The typed `open_*` functions above are the usual entry points.
pub fn open_topic<T: WirePayload>(
    node: &Node<ipc::Service>,
    topic: Topic,
) -> Result<Channel<T>, OpenError> {
    open_topic_with_schema(node, topic, SCHEMA_ATTRIBUTE)
}

/// As [`open_topic`] but with an explicit schema attribute value instead of
/// [`SCHEMA_ATTRIBUTE`]. For tests and diagnostic tools that must play a foreign build (the
/// refusal test); a rig process never calls it.
pub fn open_topic_with_schema<T: WirePayload>(
    node: &Node<ipc::Service>,
    topic: Topic,
    schema: &str,
) -> Result<Channel<T>, OpenError> {
    let service = topic.service_name();
    if T::TYPE_NAME != topic.payload_type_name() {
        return Err(OpenError::WrongPayload {
            service,
            expected: topic.payload_type_name(),
            requested: T::TYPE_NAME,
        });
    }
    let name = ServiceName::new(service).map_err(|_| OpenError::InvalidName {
        what: "service name",
        value: service.to_string(),
    })?;
    let verifier = schema_verifier(schema)?;
    let q = topic.qos();

    let pubsub = node
        .service_builder(&name)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(q.subscriber_buffer_size)
        .history_size(q.history_size)
        .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .max_nodes(q.max_nodes)
        .enable_safe_overflow(q.safe_overflow)
        .open_or_create_with_attributes(&verifier)
        .map_err(|source| classify_pubsub::<T>(node, &name, service, schema, source))?;

    let builder = node
        .service_builder(&name)
        .event()
        .max_notifiers(q.max_publishers)
        .max_listeners(q.max_subscribers)
        .max_nodes(q.max_nodes)
        .event_id_max_value(event_id::MAX)
        .notifier_created_event(EventId::new(event_id::PUBLISHER_CREATED))
        .notifier_dropped_event(EventId::new(event_id::PUBLISHER_DROPPED))
        .notifier_dead_event(EventId::new(event_id::PUBLISHER_DEAD));
    let builder = match q.event_deadline {
        Some(d) => builder.deadline(d),
        None => builder.disable_deadline(),
    };
    let event = builder
        .open_or_create_with_attributes(&verifier)
        .map_err(|source| classify_event(node, &name, service, schema, source))?;

    Ok(Channel {
        topic,
        pubsub,
        event,
    })
}

fn schema_verifier(schema: &str) -> Result<AttributeVerifier, OpenError> {
    let key = AttributeKey::new(SCHEMA_KEY.as_bytes()).map_err(|_| OpenError::InvalidName {
        what: "attribute key",
        value: SCHEMA_KEY.to_string(),
    })?;
    let value = AttributeValue::new(schema.as_bytes()).map_err(|_| OpenError::InvalidName {
        what: "schema attribute value",
        value: schema.to_string(),
    })?;
    AttributeVerifier::new()
        .require(&key, &value)
        .map_err(|_| OpenError::InvalidName {
            what: "schema attribute",
            value: schema.to_string(),
        })
}

/// Reads the schema attribute of an existing service, for the mismatch message.
fn existing_schema(config: &Config, name: &ServiceName, pattern: MessagingPattern) -> String {
    let Ok(key) = AttributeKey::new(SCHEMA_KEY.as_bytes()) else {
        return "<unreadable>".to_string();
    };
    match ipc::Service::details(name, config, pattern) {
        Ok(Some(details)) => match details.static_details.attributes().key_value(&key, 0) {
            Some(value) => value.to_string(),
            None => "<no schema attribute>".to_string(),
        },
        Ok(None) => "<service vanished>".to_string(),
        Err(e) => format!("<unreadable: {e}>"),
    }
}

fn classify_pubsub<T: WirePayload>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    service: &'static str,
    schema: &str,
    source: PublishSubscribeOpenOrCreateError,
) -> OpenError {
    use PublishSubscribeOpenError as E;
    match source {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(E::IncompatibleAttributes) => {
            OpenError::SchemaMismatch {
                service,
                pattern: "publish-subscribe",
                ours: schema.to_string(),
                theirs: existing_schema(node.config(), name, MessagingPattern::PublishSubscribe),
            }
        }
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(E::IncompatibleTypes) => {
            OpenError::IncompatibleType {
                service,
                ours: T::TYPE_NAME,
                size: core::mem::size_of::<T>(),
                align: core::mem::align_of::<T>(),
            }
        }
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            e @ (E::DoesNotSupportRequestedMinBufferSize
            | E::DoesNotSupportRequestedMinHistorySize
            | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | E::DoesNotSupportRequestedAmountOfPublishers
            | E::DoesNotSupportRequestedAmountOfSubscribers
            | E::DoesNotSupportRequestedAmountOfNodes
            | E::IncompatibleOverflowBehavior),
        ) => OpenError::QosMismatch {
            service,
            pattern: "publish-subscribe",
            detail: format!("{e:?}"),
        },
        source => OpenError::PubSub { service, source },
    }
}

fn classify_event(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    service: &'static str,
    schema: &str,
    source: EventOpenOrCreateError,
) -> OpenError {
    use EventOpenError as E;
    match source {
        EventOpenOrCreateError::EventOpenError(E::IncompatibleAttributes) => {
            OpenError::SchemaMismatch {
                service,
                pattern: "event",
                ours: schema.to_string(),
                theirs: existing_schema(node.config(), name, MessagingPattern::Event),
            }
        }
        EventOpenOrCreateError::EventOpenError(
            e @ (E::IncompatibleDeadline
            | E::IncompatibleNotifierCreatedEvent
            | E::IncompatibleNotifierDroppedEvent
            | E::IncompatibleNotifierDeadEvent
            | E::DoesNotSupportRequestedAmountOfNotifiers
            | E::DoesNotSupportRequestedAmountOfListeners
            | E::DoesNotSupportRequestedMaxEventId
            | E::DoesNotSupportRequestedAmountOfNodes),
        ) => OpenError::QosMismatch {
            service,
            pattern: "event",
            detail: format!("{e:?}"),
        },
        source => OpenError::Event { service, source },
    }
}

/// Errors creating ports.
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    /// The publisher could not be created (e.g. the topic already has its one publisher).
    #[error("creating publisher on {service}: {source}")]
    Publisher {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: PublisherCreateError,
    },
    /// The notifier could not be created.
    #[error("creating notifier on {service}: {source}")]
    Notifier {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: NotifierCreateError,
    },
    /// The subscriber could not be created.
    #[error("creating subscriber on {service}: {source}")]
    Subscriber {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: SubscriberCreateError,
    },
    /// The listener could not be created.
    #[error("creating listener on {service}: {source}")]
    Listener {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: ListenerCreateError,
    },
}

impl<T: WirePayload> Channel<T> {
    /// The topic.
    pub const fn topic(&self) -> Topic {
        self.topic
    }
    /// The underlying pub-sub service (for queries such as `dynamic_config()`).
    pub const fn pubsub(&self) -> &PubSubFactory<ipc::Service, T, ()> {
        &self.pubsub
    }
    /// The underlying event service.
    pub const fn event(&self) -> &EventFactory<ipc::Service> {
        &self.event
    }

    /// A publisher with its notifier (default event id [`event_id::DATA`]).
    pub fn publisher(&self) -> Result<TopicPublisher<T>, PortError> {
        let service = self.topic.service_name();
        let q = self.topic.qos();
        let publisher = self
            .pubsub
            .publisher_builder()
            .max_loaned_samples(q.publisher_max_loaned_samples)
            .create()
            .map_err(|source| PortError::Publisher { service, source })?;
        let notifier = self
            .event
            .notifier_builder()
            .default_event_id(EventId::new(event_id::DATA))
            .create()
            .map_err(|source| PortError::Notifier { service, source })?;
        Ok(TopicPublisher {
            topic: self.topic,
            publisher,
            notifier,
        })
    }

    /// A subscriber (buffer [`Qos::subscriber_buffer_size`]) with its listener.
    pub fn subscriber(&self) -> Result<TopicSubscriber<T>, PortError> {
        let service = self.topic.service_name();
        let q = self.topic.qos();
        let subscriber = self
            .pubsub
            .subscriber_builder()
            .buffer_size(q.subscriber_buffer_size)
            .create()
            .map_err(|source| PortError::Subscriber { service, source })?;
        let listener = self
            .event
            .listener_builder()
            .create()
            .map_err(|source| PortError::Listener { service, source })?;
        Ok(TopicSubscriber {
            topic: self.topic,
            subscriber,
            listener,
        })
    }
}

impl<T: WirePayload> Channel<T> {
    /// A read-only observer: a subscriber (buffer [`Qos::subscriber_buffer_size`]) with **no**
    /// listener, for tools that look at a running rig (`rig top`). The publisher's `notify`
    /// reaches listeners only, so an observer costs the publisher no system call; with safe
    /// overflow a slow observer only loses its oldest samples. It is read by polling.
    pub fn observer(&self) -> Result<TopicObserver<T>, PortError> {
        let service = self.topic.service_name();
        let subscriber = self
            .pubsub
            .subscriber_builder()
            .buffer_size(self.topic.qos().subscriber_buffer_size)
            .create()
            .map_err(|source| PortError::Subscriber { service, source })?;
        Ok(TopicObserver {
            topic: self.topic,
            subscriber,
        })
    }
}

/// A subscriber without a listener ([`Channel::observer`]): polled, never woken.
#[derive(Debug)]
pub struct TopicObserver<T: WirePayload> {
    topic: Topic,
    subscriber: Subscriber<ipc::Service, T, ()>,
}

impl<T: WirePayload> TopicObserver<T> {
    /// The topic.
    pub const fn topic(&self) -> Topic {
        self.topic
    }

    /// Drains the buffer and returns the newest **valid** sample (`None` when nothing new
    /// arrived); invalid samples are dropped and counted in `rejects`.
    pub fn newest(&self, rejects: &mut RejectCounter) -> Result<Option<T>, ReceiveError> {
        let mut out = None;
        while let Some(sample) = self.subscriber.receive()? {
            let msg = *sample;
            if accept(&msg, rejects) {
                out = Some(msg);
            }
        }
        Ok(out)
    }

    /// Drains the buffer, calling `f` on every valid sample in order; invalid ones are
    /// dropped and counted in `rejects`.
    pub fn each(
        &self,
        rejects: &mut RejectCounter,
        mut f: impl FnMut(T),
    ) -> Result<(), ReceiveError> {
        while let Some(sample) = self.subscriber.receive()? {
            let msg = *sample;
            if accept(&msg, rejects) {
                f(msg);
            }
        }
        Ok(())
    }
}

/// What a publish reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Delivery {
    /// Subscribers the sample was delivered to (0: nobody connected yet; with history 0 the
    /// sample is lost, so startup handshakes resend until this is > 0 or an answer comes).
    pub subscribers: usize,
    /// True when this notification came later than the topic's event deadline after the
    /// previous one on the service (it was still delivered). Count it; in lockstep it is
    /// expected after a start-up pause.
    pub deadline_missed: bool,
}

/// Errors of [`TopicPublisher::publish`].
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// The message failed validation; nothing was sent.
    #[error("refusing to publish on {service}: {source}")]
    Invalid {
        /// Service name.
        service: &'static str,
        /// The offending field.
        #[source]
        source: InvalidField,
    },
    /// No sample could be loaned.
    #[error("loaning a sample on {service}: {source}")]
    Loan {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: LoanError,
    },
    /// The sample could not be sent.
    #[error("sending on {service}: {source}")]
    Send {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: SendError,
    },
    /// The sample was sent but the notification failed (other than a missed deadline).
    #[error("notifying on {service}: {source}")]
    Notify {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: NotifierNotifyError,
    },
}

/// Publisher side of a topic: a publisher and the notifier that wakes the readers.
#[derive(Debug)]
pub struct TopicPublisher<T: WirePayload> {
    topic: Topic,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

impl<T: WirePayload> TopicPublisher<T> {
    /// The topic.
    pub const fn topic(&self) -> Topic {
        self.topic
    }

    /// Validates `msg` and, if valid, sends a copy of it (loan, write, send: one copy into
    /// shared memory) and notifies the listeners. Sends nothing when `msg` is invalid, so no
    /// process ever publishes what its readers would reject. The header is sent as given: the
    /// caller stamps `seq` and `stamp_ns`. Allocation-free.
    pub fn publish(&self, msg: &T) -> Result<Delivery, PublishError> {
        msg.validate().map_err(|source| PublishError::Invalid {
            service: self.topic.service_name(),
            source,
        })?;
        self.publish_unchecked(msg)
    }

    /// As [`Self::publish`] without validation: for fault-injection tests and the raw
    /// baseline benchmark.
    pub fn publish_unchecked(&self, msg: &T) -> Result<Delivery, PublishError> {
        let service = self.topic.service_name();
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|source| PublishError::Loan { service, source })?;
        let subscribers = sample
            .write_payload(*msg)
            .send()
            .map_err(|source| PublishError::Send { service, source })?;
        let deadline_missed = match self.notifier.notify() {
            Ok(_) => false,
            Err(NotifierNotifyError::MissedDeadline) => true,
            Err(source) => return Err(PublishError::Notify { service, source }),
        };
        Ok(Delivery {
            subscribers,
            deadline_missed,
        })
    }

    /// [`Self::publish`] when `validate`, else [`Self::publish_unchecked`] (the benchmark
    /// rings measure both).
    pub fn publish_validated_if(&self, msg: &T, validate: bool) -> Result<Delivery, PublishError> {
        if validate {
            self.publish(msg)
        } else {
            self.publish_unchecked(msg)
        }
    }

    /// Delivers the history to subscribers that connected since the last send (needed only
    /// for topics with history, when nothing is being sent).
    pub fn update_connections(&self) -> Result<(), ConnectionFailure> {
        self.publisher.update_connections()
    }

    /// The raw iceoryx2 publisher.
    pub const fn raw_publisher(&self) -> &Publisher<ipc::Service, T, ()> {
        &self.publisher
    }
    /// The raw iceoryx2 notifier.
    pub const fn raw_notifier(&self) -> &Notifier<ipc::Service> {
        &self.notifier
    }
}

/// Notifications consumed by [`TopicSubscriber::take_notifications`], by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Notifications {
    /// Data notifications (samples may be waiting).
    pub data: u64,
    /// A publisher of the topic was created.
    pub publisher_created: u64,
    /// A publisher was dropped cleanly.
    pub publisher_dropped: u64,
    /// A publisher was found dead (crashed process cleaned up).
    pub publisher_dead: u64,
}

/// True when `msg` is valid; else counts it in `rejects`.
fn accept<T: WirePayload>(msg: &T, rejects: &mut RejectCounter) -> bool {
    match msg.validate() {
        Ok(()) => true,
        Err(e) => {
            rejects.record(&e);
            false
        }
    }
}

/// Subscriber side of a topic: a subscriber and the listener that a WaitSet waits on.
///
/// Pattern: attach [`Self::listener`] to a WaitSet (with a deadline, e.g. [`Self::deadline`]);
/// on wake-up call [`Self::take_notifications`] (it must be consumed, or the WaitSet wakes
/// again at once), then drain [`Self::receive`] until `None`.
#[derive(Debug)]
pub struct TopicSubscriber<T: WirePayload> {
    topic: Topic,
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
}

impl<T: WirePayload> TopicSubscriber<T> {
    /// The topic.
    pub const fn topic(&self) -> Topic {
        self.topic
    }
    /// The listener, to attach to a WaitSet (`attach_notification` / `attach_deadline`).
    pub const fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
    /// The topic's event deadline (QoS), the default WaitSet deadline for this input.
    pub fn deadline(&self) -> Option<Duration> {
        self.listener.deadline()
    }

    /// Consumes the pending notifications without blocking, counted by kind.
    pub fn take_notifications(&self) -> Result<Notifications, ListenerWaitError> {
        let mut n = Notifications::default();
        self.listener.try_wait(|activation| {
            let slot = match activation.id.as_value() {
                event_id::PUBLISHER_CREATED => &mut n.publisher_created,
                event_id::PUBLISHER_DROPPED => &mut n.publisher_dropped,
                event_id::PUBLISHER_DEAD => &mut n.publisher_dead,
                _ => &mut n.data,
            };
            *slot = slot.saturating_add(activation.count);
        })?;
        Ok(n)
    }

    /// The next sample, copied out, not validated (`None` when the buffer is empty).
    pub fn receive_unchecked(&self) -> Result<Option<T>, ReceiveError> {
        Ok(self.subscriber.receive()?.map(|sample| *sample))
    }

    /// The next **valid** sample (`None` when the buffer is empty). Invalid samples met on the
    /// way are dropped and counted in `rejects` (which also keeps the latest one for a log
    /// line). Allocation-free.
    pub fn receive(&self, rejects: &mut RejectCounter) -> Result<Option<T>, ReceiveError> {
        while let Some(sample) = self.subscriber.receive()? {
            let msg = *sample;
            if accept(&msg, rejects) {
                return Ok(Some(msg));
            }
        }
        Ok(None)
    }

    /// As [`Self::receive`], copying the next valid sample into `out` (true) or finding
    /// none (false; `out` may then hold a rejected sample). For large payloads
    /// (`GuidanceCommand`, 8 KiB): returning `Result<Option<T>>` by value moves the whole
    /// payload through every `?` and `map_err` on each call, also when nothing is there
    /// (measured: the largest user-space cost of the plant and wheels per lockstep tick).
    /// The sample is copied out of shared memory before it is validated, as in
    /// [`Self::receive`], so a publisher cannot change it after the check.
    pub fn receive_into(
        &self,
        out: &mut T,
        rejects: &mut RejectCounter,
    ) -> Result<bool, ReceiveError> {
        while let Some(sample) = self.subscriber.receive()? {
            *out = *sample;
            if accept(out, rejects) {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// [`Self::receive`] when `validate`, else [`Self::receive_unchecked`] (the benchmark
    /// rings measure both).
    pub fn receive_validated_if(
        &self,
        validate: bool,
        rejects: &mut RejectCounter,
    ) -> Result<Option<T>, ReceiveError> {
        if validate {
            self.receive(rejects)
        } else {
            self.receive_unchecked()
        }
    }

    /// The raw iceoryx2 subscriber.
    pub const fn raw_subscriber(&self) -> &Subscriber<ipc::Service, T, ()> {
        &self.subscriber
    }
}
