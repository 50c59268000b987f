//! Errors of the plant library. Every variant the per-tick [`crate::Plant::step`] can return
//! carries its context without allocating; [`PlantError::InvalidConfig`], returned only when
//! a plant is built, boxes its detail.

use thiserror::Error;

/// What can go wrong when building or stepping the plant.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlantError {
    /// A configuration value is out of its range (the key is a dotted path of
    /// [`crate::PlantConfig`]).
    #[error("plant config {0}")]
    InvalidConfig(ipc_types::range::InvalidValue),
    /// The initial state is not usable.
    #[error("plant initial state `{field}`: {reason}")]
    InvalidState {
        /// The field of [`crate::PlantState`].
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// `step` was called with a step that is not finite and positive.
    #[error("plant step dt_s = {dt_s}: must be finite and > 0")]
    InvalidStep {
        /// (s) the step that was refused.
        dt_s: f64,
    },
    /// A step input (torque or wheel momentum) is not finite.
    #[error("plant step input `{input}` is not finite")]
    NonFiniteInput {
        /// Which input.
        input: &'static str,
    },
    /// A principal moment of inertia (eq. 49) is not positive at the time reached.
    #[error(
        "inertia I_{axis} = {inertia_kg_m2} kg m^2 at t = {t_s} s is not positive \
         (eq. 49 rates too large for this duration?)"
    )]
    InertiaNotPositive {
        /// Body axis: 'x', 'y' or 'z'.
        axis: char,
        /// (kg m²) the value reached.
        inertia_kg_m2: f64,
        /// (s) the time at which it was reached.
        t_s: f64,
    },
    /// The integrated state became non-finite or the mass non-positive; the state was
    /// left as it was before the call.
    #[error("plant state diverged at t = {t_s} s (non-finite value or mass <= 0)")]
    Diverged {
        /// (s) time at the start of the refused step.
        t_s: f64,
    },
}
