//! `roles`: the four roles of the rig as [`node::Role`] implementations, and the in-process
//! driver.
//!
//! Each role is a thin adapter between a model library and the wire: it turns the input
//! message into the model's input, steps the model once, and fills the output message. The
//! process loops of `node::runtime` and [`InProcess`] call the same methods in the same
//! order with the same [`node::role::Tick`], so a lockstep run through the four processes
//! is bit-identical to the in-process run by construction.
//!
//! | module | what |
//! |---|---|
//! | [`sections`] | the role file's sections (one schema for the rig that writes it and the roles that read it) |
//! | [`record`] | the per-tick record and the guidance-update row: their CSV formats, written once |
//! | [`restart`] | scripted restarts (`role_restart`): the restart point, one mechanism for guidance and attitude |
//! | [`result`] | the final errors against GEO (`result.json`) |
//! | [`plant`], [`guidance`], [`attitude`], [`wheels`] | the roles |
//! | [`inprocess`] | the driver that runs the four roles in one process; the run checkpoint |
#![deny(missing_docs)]

pub mod attitude;
pub mod events;
pub mod guidance;
pub mod inprocess;
pub mod plant;
pub mod record;
pub mod restart;
pub mod result;
pub mod sections;
pub mod wheels;

pub use inprocess::{
    CheckpointBasis, CheckpointError, InProcess, LoopCheckpoint, CHECKPOINT_VERSION,
};
pub use record::{NullSink, Sink, TickRecord};
pub use result::RunResult;
pub use sections::{GuidanceSection, PlantSection, Sections};

/// The roles whose output `role`'s process waits for tick by tick
/// ([`node::role::awaited_roles`] of its [`node::Role`]); none for the rig.
pub fn awaited_roles(role: ipc_types::Role) -> Vec<ipc_types::Role> {
    use node::role::awaited_roles as of;
    match role {
        ipc_types::Role::Plant => of::<plant::PlantRole>(),
        ipc_types::Role::Guidance => of::<guidance::GuidanceRole>(),
        ipc_types::Role::Attitude => of::<attitude::AttitudeRole>(),
        ipc_types::Role::Wheels => of::<wheels::WheelsRole<::wheels::Wheels>>(),
        ipc_types::Role::Rig => Vec::new(),
    }
}

/// A model error as a node error (the runtime reports it as the role's fault).
pub(crate) fn model_err(what: impl std::fmt::Display) -> node::NodeError {
    node::NodeError::Model(what.to_string())
}
