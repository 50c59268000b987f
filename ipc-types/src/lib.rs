//! `ipc-types`: the wire contract of the hardware-in-the-loop rig for the low-thrust LEO→GEO
//! transfer of Pontani & Celani (VTD-NOG guidance + PD-RM attitude control).
//!
//! Everything a process needs to talk to the rig over iceoryx2, and nothing heavier (no
//! nalgebra), so a hardware driver or a target computer can depend on this crate alone:
//!
//! - **Payloads** ([`msg`], one per file): `#[repr(C)]`, `ZeroCopySend`, fixed `#[type_name]`,
//!   no implicit padding (checked at compile time), SI units and named frames on every field.
//!   Every payload starts with a [`Header`] (tick, simulation time, publish stamp, sequence).
//! - **Validation** ([`Validate`], [`RejectCounter`]): every received field finite and in
//!   range; an [`InvalidField`] names the message, the field and the value.
//! - **Topology** ([`topology`]): service names, the QoS every process uses, the rig prefix
//!   ([`rig_config`]), and one `open_*` function per topic that opens the pub-sub service and
//!   its paired event service with identical QoS and the schema attribute.
//! - **Schema** ([`schema`]): a compile-time FNV-1a hash over every layout detail, carried in
//!   the service attribute `schema = "hil/v1/<hash>"` and required on open; a mismatch is
//!   refused with both values named.
//!
//! | topic (service) | payload | publisher → readers | rate |
//! |---|---|---|---|
//! | `hil/plant/state` | [`PlantState`] | plant → guidance, attitude, rig | every tick |
//! | `hil/guidance/command` | [`GuidanceCommand`] | guidance → attitude, rig | once per guidance interval (2 h, 3 min after τ = 0.995) |
//! | `hil/attitude/torque_cmd` | [`TorqueCommand`] | attitude → wheels, rig | every tick |
//! | `hil/wheels/telemetry` | [`WheelTelemetry`] | wheels → plant, rig | every tick |
//! | `hil/<role>/heartbeat` | [`Heartbeat`] | every process → rig | ~10 Hz |
//! | `hil/rig/control` | [`RunControl`] | rig → all | on events |
//!
//! Paper equations behind the fields: polar state and local frame (eq. 2), thrust angles α, β
//! (eq. 35) and their interpolation over a guidance interval ([`GuidanceCommand::angles_at`]),
//! normalized time τ and time of flight t_f (eqs. 29–30), attitude matrix R with rows = body
//! axes in ECI (eq. 38), body rates (eqs. 39–40), inertia (eqs. 49–50), control torque and its
//! saturation (eqs. 41–42).
//!
//! ```
//! use ipc_types::{CommandWindow, GuidanceCommand, Header, Validate};
//!
//! // Guidance fills a command by sampling its control law over the interval [0 s, 7200 s].
//! let window = CommandWindow {
//!     interval_j: 0, t_start_s: 0.0, t_end_s: 7200.0, tau_start: 0.0, tau_end: 0.0016,
//!     tf_s: 4.4e6, n_samples: 512, final_interval: false, cutoff_t_s: 0.0,
//! };
//! let cmd = GuidanceCommand::sampled(Header::new(0, 0.0, 0, 0), &window, |t| (1e-5 * t, 0.0))?;
//! assert!(cmd.validate().is_ok());
//! // The attitude controller reads it back at any time inside the window (clamped outside).
//! let (alpha, beta) = cmd.angles_at(3600.0);
//! assert!((alpha - 0.036).abs() < 1e-12 && beta == 0.0);
//! # Ok::<(), ipc_types::InvalidField>(())
//! ```
//!
//! Opening a topic (every process does the same, with its rig's prefix):
//!
//! ```
//! use ipc_types::{create_node, open_plant_state, rig_config};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let prefix = format!("doc_{}_", std::process::id());
//! let config = rig_config(&prefix)?;      // e.g. "rigA_": isolates this rig on the host
//! let node = create_node(&config, "hil-plant")?;
//! let state = open_plant_state(&node)?;
//! let publisher = state.publisher()?;
//! let subscriber = state.subscriber()?;
//! # drop((publisher, subscriber, state, node));
//! # for e in std::fs::read_dir("/dev/shm")?.flatten() {
//! #     if e.file_name().to_string_lossy().starts_with(&prefix) { std::fs::remove_file(e.path())?; }
//! # }
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

#[macro_use]
mod macros;

pub mod msg;
pub mod owner;
pub mod range;
pub mod schema;
pub mod topology;
pub mod validate;

pub use msg::{
    plant_flags, polar, wheel_fault, CommandWindow, GuidanceCommand, Header, Heartbeat, PlantState,
    ProcessState, Role, RunCommand, RunControl, RunMode, TorqueCommand, WheelTelemetry,
    WirePayload, COMMAND_SAMPLES, SATURATED_AXES_MASK,
};
pub use schema::{WireLayout, SCHEMA_ATTRIBUTE, SCHEMA_HASH, SCHEMA_KEY, SCHEMA_VERSION};
pub use topology::{
    create_node, open_guidance_command, open_heartbeat, open_plant_state, open_run_control,
    open_topic, open_torque_command, open_wheel_telemetry, rig_config, service_name, Channel,
    ConfigError, Delivery, Notifications, OpenError, PortError, PublishError, Qos, Topic,
    TopicObserver, TopicPublisher, TopicSubscriber,
};
pub use validate::{
    limits, Expected, FieldIndex, FieldValue, InvalidField, Reason, RejectCounter, Validate,
    REJECT_REASON_COUNT,
};
