//! Validation of received messages: every `f64` finite, every value in its physical range,
//! every enum and bit set known. A reader validates each message before using it; an invalid
//! message is dropped (never integrated, never acted on) and counted in a [`RejectCounter`],
//! whose totals each process reports in its [`crate::Heartbeat`].
//!
//! Validation allocates nothing and is cheap (a `PlantState` costs one 3×3 product for the
//! orthonormality check), so it runs on the per-tick path.

use core::fmt;

/// Physical bounds used by the validators. They are sanity bounds that catch corrupt or
/// unit-confused data, far outside anything this mission flies; they are not mission limits.
pub mod limits {
    /// \[m\] largest accepted orbit radius: 1e6 km, ~2.6 Earth–Moon distances (GEO is 42 164 km).
    pub const R_MAX_M: f64 = 1.0e9;
    /// [m/s] largest accepted speed component or norm: 100 km/s (LEO escape speed is ~11 km/s).
    pub const SPEED_MAX_M_S: f64 = 1.0e5;
    /// \[kg\] largest accepted spacecraft mass (the paper's spacecraft has 2400 kg).
    pub const MASS_MAX_KG: f64 = 1.0e5;
    /// [kg m²] largest accepted principal moment of inertia (the paper's largest is 1200 kg m²).
    pub const INERTIA_MAX_KG_M2: f64 = 1.0e6;
    /// [rad/s] largest accepted body-rate component (the paper disperses up to 10 °/s = 0.17 rad/s).
    pub const OMEGA_MAX_RAD_S: f64 = 10.0;
    /// [N m] largest accepted torque component, requested or applied (the paper's torques stay
    /// below 1 N m; an HR16-class wheel gives 0.2 N m).
    pub const TORQUE_MAX_NM: f64 = 100.0;
    /// [rad/s] largest accepted wheel speed (≈ 95 000 rpm; real wheels fault near 6000 rpm).
    pub const WHEEL_SPEED_MAX_RAD_S: f64 = 1.0e4;
    /// [N m s] largest accepted wheel angular momentum.
    pub const WHEEL_MOMENTUM_MAX_NMS: f64 = 1.0e4;
    /// \[rad\] largest accepted |α| and |β| in a guidance command. The paper's angles lie in
    /// [−π, π] and [−π/2, π/2]; nominal plus correction may step slightly outside, so the
    /// bound is one full turn.
    pub const THRUST_ANGLE_MAX_RAD: f64 = core::f64::consts::TAU;
    /// [-] tolerance of the attitude-matrix check: every entry of `R Rᵀ − I` within it and
    /// `|det R − 1|` within it.
    pub const DCM_ORTHONORMAL_TOL: f64 = 1.0e-6;
    /// \[s\] largest accepted simulation time or time of flight: ~31.7 years.
    pub const TIME_MAX_S: f64 = 1.0e9;
    /// \[s\] largest accepted control period or input deadline in a run control message.
    pub const PERIOD_MAX_S: f64 = 1.0e4;
    /// [-] largest accepted real-time scale factor.
    pub const TIME_SCALE_MAX: f64 = 1.0e6;
}

/// Why a message was rejected. The discriminant indexes [`RejectCounter`] and the
/// `rejected` array of [`crate::Heartbeat`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Reason {
    /// A floating-point field is NaN or ±∞.
    NonFinite = 0,
    /// A value is finite but outside its accepted range.
    OutOfRange = 1,
    /// An enum field holds a value that names no variant, or a bit set holds an unknown bit.
    UnknownValue = 2,
    /// The attitude matrix is not a proper rotation within tolerance.
    NotOrthonormal = 3,
    /// Fields contradict each other (e.g. window start ≥ end, cut-off outside the window).
    Inconsistent = 4,
    /// The message is valid but older than the one expected (tick or sequence number behind);
    /// counted by the reading process, not by [`Validate`].
    Stale = 5,
}

/// Number of [`Reason`] variants (length of the per-reason counter arrays).
pub const REJECT_REASON_COUNT: usize = 6;

impl Reason {
    /// Every reason, in discriminant order.
    pub const ALL: [Reason; REJECT_REASON_COUNT] = [
        Reason::NonFinite,
        Reason::OutOfRange,
        Reason::UnknownValue,
        Reason::NotOrthonormal,
        Reason::Inconsistent,
        Reason::Stale,
    ];
    /// Short name used in messages and reports.
    pub const fn name(self) -> &'static str {
        match self {
            Reason::NonFinite => "non-finite",
            Reason::OutOfRange => "out of range",
            Reason::UnknownValue => "unknown value",
            Reason::NotOrthonormal => "not orthonormal",
            Reason::Inconsistent => "inconsistent",
            Reason::Stale => "stale",
        }
    }
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The value found in the offending field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FieldValue {
    /// A floating-point value (printed with `{:e}`-style precision by `Display`).
    F64(f64),
    /// An unsigned integer value (enums and bit sets are printed in hex).
    U64(u64),
}

impl fmt::Display for FieldValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FieldValue::F64(v) => write!(f, "{v:?}"),
            FieldValue::U64(v) => write!(f, "{v} (0x{v:x})"),
        }
    }
}

/// What the field should have held.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Expected {
    /// Any finite number.
    Finite,
    /// A finite number in `[lo, hi]` (inclusive).
    Within {
        /// Lower bound (inclusive).
        lo: f64,
        /// Upper bound (inclusive).
        hi: f64,
    },
    /// A finite number `> lo` and `≤ hi`.
    AboveUpTo {
        /// Exclusive lower bound.
        lo: f64,
        /// Inclusive upper bound.
        hi: f64,
    },
    /// An integer in `[lo, hi]`.
    IntWithin {
        /// Lower bound (inclusive).
        lo: u64,
        /// Upper bound (inclusive).
        hi: u64,
    },
    /// A value naming an enum variant (the descriptor of the enum).
    OneOf(&'static str),
    /// A bit set with no bits outside `mask`.
    BitsWithin {
        /// The union of the defined bits.
        mask: u64,
    },
    /// A proper rotation matrix within `tol` (entries of `R Rᵀ − I` and `det R − 1`).
    Orthonormal {
        /// The tolerance.
        tol: f64,
    },
    /// A relation between fields, stated in words.
    Relation(&'static str),
}

impl fmt::Display for Expected {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Expected::Finite => f.write_str("a finite number"),
            Expected::Within { lo, hi } => write!(f, "a finite number in [{lo:e}, {hi:e}]"),
            Expected::AboveUpTo { lo, hi } => write!(f, "a finite number in ({lo:e}, {hi:e}]"),
            Expected::IntWithin { lo, hi } => write!(f, "an integer in [{lo}, {hi}]"),
            Expected::OneOf(d) => write!(f, "one of {d}"),
            Expected::BitsWithin { mask } => write!(f, "no bits outside 0x{mask:x}"),
            Expected::Orthonormal { tol } => write!(f, "a proper rotation within {tol:e}"),
            Expected::Relation(r) => f.write_str(r),
        }
    }
}

/// Optional element index of an array field, printed as `[i]` (nothing when absent).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldIndex(pub Option<u16>);

impl fmt::Display for FieldIndex {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(i) => write!(f, "[{i}]"),
            None => Ok(()),
        }
    }
}

/// A rejected message: which message type, which field (and element), the value found, why,
/// and what was expected. `Copy` and allocation-free, so it can be produced and stored on the
/// per-tick path.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("invalid {message}.{field}{index} = {value}: {reason}, expected {expected}")]
pub struct InvalidField {
    /// The wire type name of the message, e.g. `"hil::PlantState"`.
    pub message: &'static str,
    /// The field path, e.g. `"nav_polar.r_m"` or `"dcm_body_eci"`.
    pub field: &'static str,
    /// Element index for array fields.
    pub index: FieldIndex,
    /// The offending value.
    pub value: FieldValue,
    /// Why it was rejected.
    pub reason: Reason,
    /// What the field should have held.
    pub expected: Expected,
}

/// A message that can check itself after it crossed the wire.
pub trait Validate {
    /// `Ok(())` when every field is finite, in range and consistent; otherwise the first
    /// offending field (fields are checked in declaration order).
    fn validate(&self) -> Result<(), InvalidField>;
}

/// Plain per-reason counters of rejected messages, kept by every reading process and
/// reported in its heartbeat. Also keeps the most recent rejection for a log line outside the
/// per-tick path.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RejectCounter {
    counts: [u64; REJECT_REASON_COUNT],
    /// Sum of `counts` (saturating), kept so [`Self::total`] is one load: every lockstep
    /// poll reads it twice.
    total: u64,
    last: Option<InvalidField>,
}

impl RejectCounter {
    /// All counters zero.
    pub const fn new() -> Self {
        Self {
            counts: [0; REJECT_REASON_COUNT],
            total: 0,
            last: None,
        }
    }
    /// Counts one rejected message under its reason and remembers it as the latest.
    pub fn record(&mut self, err: &InvalidField) {
        self.bump(err.reason);
        self.last = Some(*err);
    }
    /// Counts one message dropped because it was older than expected ([`Reason::Stale`]).
    pub fn record_stale(&mut self) {
        self.bump(Reason::Stale);
    }
    fn bump(&mut self, reason: Reason) {
        let slot = &mut self.counts[reason as usize];
        *slot = slot.saturating_add(1);
        self.total = self.total.saturating_add(1);
    }
    /// The count for one reason.
    pub const fn get(&self, reason: Reason) -> u64 {
        self.counts[reason as usize]
    }
    /// Sum over all reasons.
    pub const fn total(&self) -> u64 {
        self.total
    }
    /// The counters indexed by `Reason as usize` (the layout of `Heartbeat::rejected`).
    pub const fn as_array(&self) -> [u64; REJECT_REASON_COUNT] {
        self.counts
    }
    /// The most recent rejection recorded with [`RejectCounter::record`], if any.
    pub const fn last(&self) -> Option<&InvalidField> {
        self.last.as_ref()
    }
}

/// Field checkers bound to one message type name. Private to the crate's validators.
pub(crate) struct Check {
    pub(crate) message: &'static str,
}

impl Check {
    pub(crate) const fn new(message: &'static str) -> Self {
        Self { message }
    }

    fn err(
        &self,
        field: &'static str,
        index: Option<usize>,
        value: FieldValue,
        reason: Reason,
        expected: Expected,
    ) -> InvalidField {
        InvalidField {
            message: self.message,
            field,
            index: FieldIndex(index.map(|i| i.min(u16::MAX as usize) as u16)),
            value,
            reason,
            expected,
        }
    }

    /// Finite, any value.
    pub(crate) fn finite(
        &self,
        field: &'static str,
        index: Option<usize>,
        v: f64,
    ) -> Result<(), InvalidField> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(self.err(
                field,
                index,
                FieldValue::F64(v),
                Reason::NonFinite,
                Expected::Finite,
            ))
        }
    }

    /// Finite and in `[lo, hi]`.
    pub(crate) fn within(
        &self,
        field: &'static str,
        index: Option<usize>,
        v: f64,
        lo: f64,
        hi: f64,
    ) -> Result<(), InvalidField> {
        let expected = Expected::Within { lo, hi };
        if !v.is_finite() {
            return Err(self.err(
                field,
                index,
                FieldValue::F64(v),
                Reason::NonFinite,
                expected,
            ));
        }
        if v < lo || v > hi {
            return Err(self.err(
                field,
                index,
                FieldValue::F64(v),
                Reason::OutOfRange,
                expected,
            ));
        }
        Ok(())
    }

    /// Finite, `> lo` and `≤ hi`.
    pub(crate) fn above_up_to(
        &self,
        field: &'static str,
        index: Option<usize>,
        v: f64,
        lo: f64,
        hi: f64,
    ) -> Result<(), InvalidField> {
        let expected = Expected::AboveUpTo { lo, hi };
        if !v.is_finite() {
            return Err(self.err(
                field,
                index,
                FieldValue::F64(v),
                Reason::NonFinite,
                expected,
            ));
        }
        if v <= lo || v > hi {
            return Err(self.err(
                field,
                index,
                FieldValue::F64(v),
                Reason::OutOfRange,
                expected,
            ));
        }
        Ok(())
    }

    /// Every element finite and `|v| ≤ bound`.
    pub(crate) fn each_within(
        &self,
        field: &'static str,
        values: &[f64],
        bound: f64,
    ) -> Result<(), InvalidField> {
        for (i, &v) in values.iter().enumerate() {
            self.within(field, Some(i), v, -bound, bound)?;
        }
        Ok(())
    }

    /// Integer in `[lo, hi]`.
    pub(crate) fn int_within(
        &self,
        field: &'static str,
        v: u64,
        lo: u64,
        hi: u64,
    ) -> Result<(), InvalidField> {
        if v < lo || v > hi {
            return Err(self.err(
                field,
                None,
                FieldValue::U64(v),
                Reason::OutOfRange,
                Expected::IntWithin { lo, hi },
            ));
        }
        Ok(())
    }

    /// `known` is true when the raw value names a variant of the enum described by `descriptor`.
    pub(crate) fn known(
        &self,
        field: &'static str,
        v: u64,
        known: bool,
        descriptor: &'static str,
    ) -> Result<(), InvalidField> {
        if known {
            Ok(())
        } else {
            Err(self.err(
                field,
                None,
                FieldValue::U64(v),
                Reason::UnknownValue,
                Expected::OneOf(descriptor),
            ))
        }
    }

    /// No bits outside `mask`.
    pub(crate) fn bits(&self, field: &'static str, v: u64, mask: u64) -> Result<(), InvalidField> {
        if v & !mask == 0 {
            Ok(())
        } else {
            Err(self.err(
                field,
                None,
                FieldValue::U64(v),
                Reason::UnknownValue,
                Expected::BitsWithin { mask },
            ))
        }
    }

    /// A relation between fields failed; `value` is the field named.
    pub(crate) fn relation(
        &self,
        field: &'static str,
        value: FieldValue,
        relation: &'static str,
    ) -> Result<(), InvalidField> {
        Err(self.err(
            field,
            None,
            value,
            Reason::Inconsistent,
            Expected::Relation(relation),
        ))
    }

    /// Row-major 3×3 matrix, finite entries, `R Rᵀ = I` and `det R = +1` within `tol`.
    /// On failure the value reported is the largest deviation found.
    pub(crate) fn rotation(
        &self,
        field: &'static str,
        m: &[f64; 9],
        tol: f64,
    ) -> Result<(), InvalidField> {
        for (i, &v) in m.iter().enumerate() {
            self.finite(field, Some(i), v)?;
        }
        let mut worst = 0.0f64;
        for i in 0..3 {
            for j in 0..3 {
                let dot =
                    m[3 * i] * m[3 * j] + m[3 * i + 1] * m[3 * j + 1] + m[3 * i + 2] * m[3 * j + 2];
                let target = if i == j { 1.0 } else { 0.0 };
                worst = worst.max((dot - target).abs());
            }
        }
        let det = m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
            + m[2] * (m[3] * m[7] - m[4] * m[6]);
        worst = worst.max((det - 1.0).abs());
        if worst <= tol {
            Ok(())
        } else {
            Err(self.err(
                field,
                None,
                FieldValue::F64(worst),
                Reason::NotOrthonormal,
                Expected::Orthonormal { tol },
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(reason: Reason) -> InvalidField {
        InvalidField {
            message: "hil::PlantState",
            field: "omega_b_rad_s",
            index: FieldIndex(Some(2)),
            value: FieldValue::F64(f64::NAN),
            reason,
            expected: Expected::Within {
                lo: -10.0,
                hi: 10.0,
            },
        }
    }

    #[test]
    fn invalid_field_message_names_type_field_index_and_value() {
        let text = sample(Reason::NonFinite).to_string();
        assert_eq!(
            text,
            "invalid hil::PlantState.omega_b_rad_s[2] = NaN: non-finite, expected a finite \
             number in [-1e1, 1e1]"
        );
    }

    #[test]
    fn reject_counter_counts_per_reason_and_keeps_the_latest() {
        let mut c = RejectCounter::new();
        assert_eq!((c.total(), c.last()), (0, None));
        c.record(&sample(Reason::NonFinite));
        c.record(&sample(Reason::NonFinite));
        c.record(&sample(Reason::OutOfRange));
        c.record_stale();
        assert_eq!(c.get(Reason::NonFinite), 2);
        assert_eq!(c.get(Reason::OutOfRange), 1);
        assert_eq!(c.get(Reason::Stale), 1);
        assert_eq!(c.get(Reason::UnknownValue), 0);
        assert_eq!(c.total(), 4);
        assert_eq!(c.as_array(), [2, 1, 0, 0, 0, 1]);
        assert_eq!(c.last().map(|e| e.reason), Some(Reason::OutOfRange));
        for (i, r) in Reason::ALL.iter().enumerate() {
            assert_eq!(*r as usize, i);
        }
    }
}
