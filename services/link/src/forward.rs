//! The two directions of a link side, generic over the payload:
//!
//! - [`Out`]: an iceoryx2 subscriber drained on its listener's wake-up, each valid sample put
//!   on its Zenoh key as raw bytes (with the send stamp as attachment on tick topics);
//! - [`In`]: bytes that arrived on a Zenoh key, decoded and validated ([`crate::codec`]) into
//!   a preallocated struct and published on iceoryx2 with the topic's QoS and schema
//!   attribute (`ipc_types::open_topic`); a rejected payload is counted ([`LinkRejects`]),
//!   logged once per reason and topic, and never published.
//!
//! Zenoh allocates on the per-tick path, where it cannot be avoided here: each put turns the
//! payload into a `ZBytes` (one heap copy of its bytes) and its 8-byte attachment into
//! another; each received sample arrives in a buffer Zenoh allocated. The iceoryx2 side of
//! either direction allocates nothing (one copy into or out of shared memory).

use std::any::Any;
use std::cell::{Cell, RefCell};
use std::sync::{Arc, Mutex};

use hdrhistogram::Histogram;
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use ipc_types::{
    open_topic, GuidanceCommand, Heartbeat, PlantState, RejectCounter, RunControl, Topic,
    TopicPublisher, TopicSubscriber, TorqueCommand, WheelTelemetry, WirePayload,
};
use timing::{Clock, MonotonicClock};
use tracing::warn;
use zenoh::bytes::ZBytes;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::{Session, Wait};

use crate::codec::{decode_into, encode, Reject};
pub use node::link::{LatencyUs, RejectsReport};

/// True for the topics whose latency the link measures (every tick or guidance interval).
pub fn is_tick_topic(t: Topic) -> bool {
    matches!(
        t,
        Topic::PlantState | Topic::GuidanceCommand | Topic::TorqueCommand | Topic::WheelTelemetry
    )
}

/// One direction's latency: from the sender's put to the receiver's arrival, in ns.
#[derive(Debug, Clone)]
pub struct Latency(Histogram<u64>);

impl Default for Latency {
    fn default() -> Self {
        Self(Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("bounds"))
    }
}

impl Latency {
    /// Records one latency \[ns\] (clamped into the histogram's range).
    pub fn record(&mut self, ns: u64) {
        let _ = self.0.record(ns.clamp(1, 60_000_000_000));
    }

    /// The summary in µs.
    pub fn summary(&self) -> LatencyUs {
        let q = |p: f64| self.0.value_at_quantile(p) as f64 * 1e-3;
        LatencyUs {
            count: self.0.len(),
            p50: q(0.5),
            p99: q(0.99),
            max: self.0.max() as f64 * 1e-3,
        }
    }
}

/// Payloads that came over the link and were not published.
#[derive(Debug, Clone, Default)]
pub struct LinkRejects {
    /// Wrong size for the key's wire struct.
    pub size: u64,
    /// Failed validation, by reason (docs/wire.md §4).
    pub invalid: RejectCounter,
}

impl LinkRejects {
    /// Every rejection.
    pub fn total(&self) -> u64 {
        self.size + self.invalid.total()
    }
}

impl From<&LinkRejects> for RejectsReport {
    fn from(r: &LinkRejects) -> Self {
        Self {
            size: r.size,
            invalid: r.invalid.as_array().to_vec(),
        }
    }
}

/// A Zenoh publisher for a tick or control key: reliable, blocking on congestion (a
/// lockstep sample must never be dropped), sent at once (`express`: no batching).
pub fn publisher(
    session: &Session,
    key: String,
) -> Result<zenoh::pubsub::Publisher<'static>, String> {
    session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Block)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(|e| format!("zenoh publisher {key}: {e}"))
}

/// A hook run on each valid sample before it is put.
pub type PrePut<T> = Box<dyn FnMut(&T)>;

/// iceoryx2 → Zenoh for one topic. Its methods take `&self` (the side's WaitSet holds its
/// listener borrowed); the message buffer and counters are cells.
pub struct Out<T: WirePayload> {
    topic: Topic,
    sub: TopicSubscriber<T>,
    zpub: zenoh::pubsub::Publisher<'static>,
    msg: RefCell<Box<T>>,
    rejects: RefCell<RejectCounter>,
    hook: RefCell<Option<PrePut<T>>>,
    forwarded: Cell<u64>,
}

/// The type-erased [`Out`].
pub trait Outbound {
    /// The topic.
    fn topic(&self) -> Topic;
    /// Its listener, for the side's WaitSet.
    fn listener(&self) -> &Listener<ipc::Service>;
    /// Drains the subscriber and puts every valid sample; returns how many.
    fn pump(&self, clock: &MonotonicClock) -> Result<u64, String>;
    /// Puts the last sample again (run control: the link's history).
    fn repeat(&self, clock: &MonotonicClock) -> Result<(), String>;
    /// Runs `f` on the last valid sample (`None` before the first), as `Any` (downcast to
    /// the payload).
    fn with_last(&self, f: &mut dyn FnMut(Option<&dyn Any>));
    /// Rejected samples on the iceoryx2 side.
    fn rejected(&self) -> u64;
}

impl<T: WirePayload + Default> Out<T> {
    /// Subscribes `topic` on `node` and declares its Zenoh publisher on `key`.
    pub fn open(
        node: &Node<ipc::Service>,
        topic: Topic,
        session: &Session,
        key: String,
        hook: Option<PrePut<T>>,
    ) -> Result<Self, String> {
        let sub = open_topic::<T>(node, topic)
            .map_err(|e| e.to_string())?
            .subscriber()
            .map_err(|e| e.to_string())?;
        Ok(Self {
            topic,
            sub,
            zpub: publisher(session, key)?,
            msg: RefCell::new(Box::default()),
            rejects: RefCell::new(RejectCounter::new()),
            hook: RefCell::new(hook),
            forwarded: Cell::new(0),
        })
    }

    fn put(&self, msg: &T, clock: &MonotonicClock) -> Result<(), String> {
        put_msg(&self.zpub, self.topic, msg, clock)
    }
}

impl<T: WirePayload + Default> Outbound for Out<T> {
    fn topic(&self) -> Topic {
        self.topic
    }
    fn listener(&self) -> &Listener<ipc::Service> {
        self.sub.listener()
    }
    fn pump(&self, clock: &MonotonicClock) -> Result<u64, String> {
        let _ = self.sub.take_notifications();
        let mut msg = self.msg.borrow_mut();
        let mut rejects = self.rejects.borrow_mut();
        let mut hook = self.hook.borrow_mut();
        let mut n = 0;
        while self
            .sub
            .receive_into(&mut msg, &mut rejects)
            .map_err(|e| format!("receiving {}: {e:?}", self.topic.service_name()))?
        {
            if let Some(h) = hook.as_mut() {
                h(&msg);
            }
            self.put(&msg, clock)?;
            n += 1;
        }
        self.forwarded.set(self.forwarded.get() + n);
        Ok(n)
    }
    fn repeat(&self, clock: &MonotonicClock) -> Result<(), String> {
        if self.forwarded.get() == 0 {
            return Ok(());
        }
        self.put(&self.msg.borrow(), clock)
    }
    fn with_last(&self, f: &mut dyn FnMut(Option<&dyn Any>)) {
        let m = self.msg.borrow();
        f((self.forwarded.get() > 0).then_some(&**m as &dyn Any));
    }
    fn rejected(&self) -> u64 {
        self.rejects.borrow().total()
    }
}

/// The [`Out`] of `topic`, type-erased.
pub fn outbound(
    node: &Node<ipc::Service>,
    topic: Topic,
    session: &Session,
    key: String,
) -> Result<Box<dyn Outbound>, String> {
    Ok(match topic {
        Topic::PlantState => Box::new(Out::<PlantState>::open(node, topic, session, key, None)?),
        Topic::GuidanceCommand => Box::new(Out::<GuidanceCommand>::open(
            node, topic, session, key, None,
        )?),
        Topic::TorqueCommand => {
            Box::new(Out::<TorqueCommand>::open(node, topic, session, key, None)?)
        }
        Topic::WheelTelemetry => Box::new(Out::<WheelTelemetry>::open(
            node, topic, session, key, None,
        )?),
        Topic::Heartbeat(_) => Box::new(Out::<Heartbeat>::open(node, topic, session, key, None)?),
        Topic::RunControl => Box::new(Out::<RunControl>::open(node, topic, session, key, None)?),
    })
}

/// Zenoh → iceoryx2 for one topic.
pub struct In<T: WirePayload> {
    topic: Topic,
    publisher: TopicPublisher<T>,
    msg: Box<T>,
    warned: Warned,
}

/// The type-erased [`In`].
pub trait Inbound {
    /// The topic.
    fn topic(&self) -> Topic;
    /// Decodes and validates `bytes` into the message; a rejection is counted in `rejects`
    /// and logged the first time per reason. A tick topic's header takes `arrival_ns`, this
    /// side's `CLOCK_MONOTONIC` at arrival, as its `stamp_ns`: the consumers on this side
    /// time their waits from it (a real-time role's command wait, its input monitor), and
    /// another host's clock means nothing here. The sender's stamp came in the attachment.
    fn decode(&mut self, bytes: &[u8], arrival_ns: u64, rejects: &mut LinkRejects) -> bool;
    /// The decoded message's tick (its header).
    fn tick(&self) -> u64;
    /// The decoded message, to look at or amend before [`Self::publish`].
    fn msg(&mut self) -> &mut dyn Any;
    /// Publishes the decoded message (validated again by `TopicPublisher::publish`).
    fn publish(&mut self) -> Result<(), String>;
    /// Delivers the history to subscribers that connected since the last publish.
    fn update_connections(&self);
}

impl<T: WirePayload + Default> In<T> {
    /// Opens `topic`'s publisher on `node`.
    pub fn open(node: &Node<ipc::Service>, topic: Topic) -> Result<Self, String> {
        let publisher = open_topic::<T>(node, topic)
            .map_err(|e| e.to_string())?
            .publisher()
            .map_err(|e| e.to_string())?;
        Ok(Self {
            topic,
            publisher,
            msg: Box::default(),
            warned: [false; 8],
        })
    }
}

impl<T: WirePayload + Default> Inbound for In<T> {
    fn topic(&self) -> Topic {
        self.topic
    }
    fn decode(&mut self, bytes: &[u8], arrival_ns: u64, rejects: &mut LinkRejects) -> bool {
        arrived(
            self.topic,
            bytes,
            arrival_ns,
            &mut *self.msg,
            rejects,
            &mut self.warned,
        )
    }
    fn tick(&self) -> u64 {
        self.msg.header().tick
    }
    fn msg(&mut self) -> &mut dyn Any {
        &mut *self.msg
    }
    fn publish(&mut self) -> Result<(), String> {
        self.publisher
            .publish(&self.msg)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
    fn update_connections(&self) {
        let _ = self.publisher.update_connections();
    }
}

/// Reject kinds logged once each by [`arrived`] (the reasons of docs/wire.md §4, and size).
pub type Warned = [bool; 8];

/// A payload that arrived on `topic`'s key at `arrival_ns` \[ns\] (this side's clock),
/// decoded and validated into `out`. **The receiving rule of the link, written once:** a
/// rejection is counted in `rejects` and logged the first time per kind (`warned`); a tick
/// topic's header takes the arrival time as its `stamp_ns` (the sender's stamp rode in the
/// attachment). Allocation-free.
pub fn arrived<T: WirePayload>(
    topic: Topic,
    bytes: &[u8],
    arrival_ns: u64,
    out: &mut T,
    rejects: &mut LinkRejects,
    warned: &mut Warned,
) -> bool {
    match decode_into(bytes, out) {
        Ok(()) => {
            if is_tick_topic(topic) {
                out.header_mut().stamp_ns = arrival_ns;
            }
            true
        }
        Err(r) => {
            let slot = match &r {
                Reject::Size { .. } => {
                    rejects.size += 1;
                    7
                }
                Reject::Invalid(f) => {
                    rejects.invalid.record(f);
                    f.reason as usize
                }
            };
            if !warned[slot] {
                warned[slot] = true;
                warn!(
                    "hil-link: rejected a payload on {} from the link: {r} (counted; further ones of this kind are counted only)",
                    topic.service_name()
                );
            }
            false
        }
    }
}

/// Puts `msg` of `topic` on `zpub`: its raw bytes, with the send stamp (`clock` now) as the
/// attachment on a tick topic. **The sending rule of the link, written once.**
pub fn put_msg<T: WirePayload>(
    zpub: &zenoh::pubsub::Publisher<'static>,
    topic: Topic,
    msg: &T,
    clock: &MonotonicClock,
) -> Result<(), String> {
    let put = zpub.put(encode(msg));
    let put = if is_tick_topic(topic) {
        put.attachment(clock.now_ns().to_le_bytes())
    } else {
        put
    };
    put.wait()
        .map_err(|e| format!("zenoh put on {}: {e}", zpub.key_expr()))
}

/// The [`In`] of `topic`, type-erased.
pub fn inbound(node: &Node<ipc::Service>, topic: Topic) -> Result<Box<dyn Inbound>, String> {
    Ok(match topic {
        Topic::PlantState => Box::new(In::<PlantState>::open(node, topic)?),
        Topic::GuidanceCommand => Box::new(In::<GuidanceCommand>::open(node, topic)?),
        Topic::TorqueCommand => Box::new(In::<TorqueCommand>::open(node, topic)?),
        Topic::WheelTelemetry => Box::new(In::<WheelTelemetry>::open(node, topic)?),
        Topic::Heartbeat(_) => Box::new(In::<Heartbeat>::open(node, topic)?),
        Topic::RunControl => Box::new(In::<RunControl>::open(node, topic)?),
    })
}

/// What the Zenoh callbacks hand the side's iceoryx2 publishing thread.
pub enum Event {
    /// A payload on the inbound key of index `idx`, with the sender's stamp.
    Data {
        /// Index into the side's inbound list.
        idx: usize,
        /// The bytes as Zenoh delivered them.
        payload: ZBytes,
        /// \[ns\] the sender's CLOCK_MONOTONIC at the put (tick topics).
        stamp: Option<u64>,
    },
    /// A text message (`link/stats`, `link/fault`).
    Text {
        /// Which key.
        what: &'static str,
        /// Its bytes.
        bytes: Vec<u8>,
    },
    /// The other side's liveliness token appeared (true) or went away (false).
    Peer(bool),
    /// Stop the thread.
    Quit,
}

/// The sender's stamp in a sample's attachment (8 bytes little endian).
pub fn stamp_of(sample: &zenoh::sample::Sample) -> Option<u64> {
    let a = sample.attachment()?.to_bytes();
    Some(u64::from_le_bytes(a.as_ref().try_into().ok()?))
}

/// Subscribes `key`, handing each sample to `tx` as [`Event::Data`] with index `idx`.
pub fn subscribe_data(
    session: &Session,
    key: String,
    idx: usize,
    tx: std::sync::mpsc::Sender<Event>,
) -> Result<zenoh::pubsub::Subscriber<()>, String> {
    session
        .declare_subscriber(key.clone())
        .callback(move |s| {
            let stamp = stamp_of(&s);
            let _ = tx.send(Event::Data {
                idx,
                payload: s.payload().clone(),
                stamp,
            });
        })
        .wait()
        .map_err(|e| format!("zenoh subscriber {key}: {e}"))
}

/// Subscribes `key`, handing each sample's bytes to `tx` as [`Event::Text`].
pub fn subscribe_text(
    session: &Session,
    key: String,
    what: &'static str,
    tx: std::sync::mpsc::Sender<Event>,
) -> Result<zenoh::pubsub::Subscriber<()>, String> {
    session
        .declare_subscriber(key.clone())
        .callback(move |s| {
            let _ = tx.send(Event::Text {
                what,
                bytes: s.payload().to_bytes().into_owned(),
            });
        })
        .wait()
        .map_err(|e| format!("zenoh subscriber {key}: {e}"))
}

/// Watches the liveliness token `key` of the other side: [`Event::Peer`] on its arrival
/// (also when it exists already) and its removal (the other side's session closed, or its
/// link lease expired, [`crate::zsession::LEASE_MS`]).
pub fn watch_peer(
    session: &Session,
    key: String,
    tx: std::sync::mpsc::Sender<Event>,
) -> Result<zenoh::pubsub::Subscriber<()>, String> {
    session
        .liveliness()
        .declare_subscriber(key.clone())
        .history(true)
        .callback(move |s| {
            let up = s.kind() == zenoh::sample::SampleKind::Put;
            let _ = tx.send(Event::Peer(up));
        })
        .wait()
        .map_err(|e| format!("zenoh liveliness subscriber {key}: {e}"))
}

/// A latency histogram shared between a side's threads.
pub type SharedLatency = Arc<Mutex<Latency>>;
