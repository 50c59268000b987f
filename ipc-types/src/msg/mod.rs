//! The payloads, one per file. Every payload starts with a [`Header`].

pub mod command;
pub mod header;
pub mod heartbeat;
pub mod plant_state;
pub mod role;
pub mod run_control;
pub mod torque;
pub mod wheel_telemetry;

pub use command::{CommandWindow, GuidanceCommand, COMMAND_SAMPLES};
pub use header::Header;
pub use heartbeat::{Heartbeat, ProcessState};
pub use plant_state::{plant_flags, polar, PlantState};
pub use role::Role;
pub use run_control::{RunCommand, RunControl, RunMode};
pub use torque::TorqueCommand;
pub use wheel_telemetry::{wheel_fault, WheelTelemetry, SATURATED_AXES_MASK};

/// A message type that can travel on a rig topic: a wire struct with a header that validates
/// itself. Implemented for the six payloads.
pub trait WirePayload:
    crate::schema::WireLayout
    + crate::validate::Validate
    + iceoryx2::prelude::ZeroCopySend
    + Copy
    + core::fmt::Debug
    + Send
    + 'static
{
    /// The common header.
    fn header(&self) -> &Header;
    /// The common header, mutable (to stamp `seq`/`stamp_ns` before publishing).
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! impl_wire_payload {
    ($($t:ty),+) => {$(
        impl WirePayload for $t {
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
        }
    )+};
}

impl_wire_payload!(
    PlantState,
    GuidanceCommand,
    TorqueCommand,
    WheelTelemetry,
    Heartbeat,
    RunControl
);

#[cfg(test)]
mod tests;
