//! Layout and validation tests for every payload.
//!
//! Truth sources: the C layout rules applied by hand to each field list (sizes, offsets);
//! IEEE 754 non-finite values; the bounds in `validate::limits` (each out-of-range case sits
//! just past its bound).

use core::mem::{align_of, offset_of, size_of};

use super::*;
use crate::schema::{is_tightly_packed, layout_of, WireLayout};
use crate::validate::{limits, FieldIndex, FieldValue, InvalidField, Reason, Validate};
use iceoryx2::prelude::ZeroCopySend;

/// Sizes from the field lists, summed by hand (8-byte fields first, small ones packed at the
/// end with explicit reserved bytes, so there is no padding).
#[test]
fn layout_sizes_and_alignments_match_hand_computed_c_layout() {
    assert_eq!((size_of::<Header>(), align_of::<Header>()), (32, 8));
    // 32 + 6·8 + 3·8 + 3·8 + 8 + 9·8 + 3·8 + 3·8 + 8 + 4 + 1 + 3
    assert_eq!(
        (size_of::<PlantState>(), align_of::<PlantState>()),
        (272, 8)
    );
    // 32 + 8 + 6·8 + 4 + 1 + 3 + 2·512·8
    assert_eq!(
        (size_of::<GuidanceCommand>(), align_of::<GuidanceCommand>()),
        (8288, 8)
    );
    // 32 + 3·8 + 8 + 8
    assert_eq!(
        (size_of::<TorqueCommand>(), align_of::<TorqueCommand>()),
        (72, 8)
    );
    // 32 + 4·3·8 + 8 + 4 + 1 + 3
    assert_eq!(
        (size_of::<WheelTelemetry>(), align_of::<WheelTelemetry>()),
        (144, 8)
    );
    // 32 + 5·8 + 6·8 + 4 + 1 + 1 + 2
    assert_eq!((size_of::<Heartbeat>(), align_of::<Heartbeat>()), (128, 8));
    // 32 + 4·8 + 3·8 + 1 + 1 + 6
    assert_eq!((size_of::<RunControl>(), align_of::<RunControl>()), (96, 8));
}

#[test]
fn layout_offsets_match_hand_computed_c_layout() {
    assert_eq!(offset_of!(Header, t_s), 8);
    assert_eq!(offset_of!(Header, seq), 24);
    assert_eq!(offset_of!(PlantState, nav_polar), 32);
    assert_eq!(offset_of!(PlantState, dcm_body_eci), 136);
    assert_eq!(offset_of!(PlantState, events), 256);
    assert_eq!(offset_of!(PlantState, flags), 264);
    assert_eq!(offset_of!(PlantState, thrust_on), 268);
    assert_eq!(offset_of!(TorqueCommand, events), 64);
    assert_eq!(offset_of!(GuidanceCommand, n_samples), 88);
    assert_eq!(offset_of!(GuidanceCommand, alpha_rad), 96);
    assert_eq!(
        offset_of!(GuidanceCommand, beta_rad),
        96 + 8 * COMMAND_SAMPLES
    );
    assert_eq!(offset_of!(WheelTelemetry, cmd_tick), 128);
    assert_eq!(offset_of!(WheelTelemetry, saturated), 140);
    assert_eq!(offset_of!(Heartbeat, rt_misses), 64);
    assert_eq!(offset_of!(Heartbeat, pid), 120);
    assert_eq!(offset_of!(RunControl, command), 88);
    // Every payload starts with the header.
    assert_eq!(offset_of!(PlantState, header), 0);
    assert_eq!(offset_of!(GuidanceCommand, header), 0);
    assert_eq!(offset_of!(TorqueCommand, header), 0);
    assert_eq!(offset_of!(WheelTelemetry, header), 0);
    assert_eq!(offset_of!(Heartbeat, header), 0);
    assert_eq!(offset_of!(RunControl, header), 0);
}

#[test]
fn field_tables_tile_every_struct_and_type_names_are_the_wire_names() {
    fn check<T: WireLayout + ZeroCopySend>(expected_name: &str) {
        assert!(is_tightly_packed(&layout_of::<T>()), "{expected_name}");
        assert_eq!(T::TYPE_NAME, expected_name);
        // The name iceoryx2 compares on open is the one given by #[type_name].
        // SAFETY: `type_name` is unsafe only because it must not be overridden by hand.
        assert_eq!(unsafe { <T as ZeroCopySend>::type_name() }, expected_name);
        assert!(T::DESCRIPTOR.starts_with(expected_name));
        for f in T::FIELDS {
            assert!(T::DESCRIPTOR.contains(&format!(" {}: {};", f.name, f.ty)));
        }
    }
    check::<Header>("hil::Header");
    check::<PlantState>("hil::PlantState");
    check::<GuidanceCommand>("hil::GuidanceCommand");
    check::<TorqueCommand>("hil::TorqueCommand");
    check::<WheelTelemetry>("hil::WheelTelemetry");
    check::<Heartbeat>("hil::Heartbeat");
    check::<RunControl>("hil::RunControl");
}

#[test]
fn examples_are_valid() {
    assert_eq!(PlantState::example().validate(), Ok(()));
    assert_eq!(GuidanceCommand::example().validate(), Ok(()));
    assert_eq!(TorqueCommand::example().validate(), Ok(()));
    assert_eq!(WheelTelemetry::example().validate(), Ok(()));
    assert_eq!(Heartbeat::example().validate(), Ok(()));
    assert_eq!(RunControl::example().validate(), Ok(()));
}

#[test]
fn zeroed_messages_are_invalid() {
    // An unwritten (all-zero) message must never pass: 0 is no role/command/mode, r = 0 ...
    assert!(PlantState::default().validate().is_err());
    assert!(GuidanceCommand::default().validate().is_err());
    assert!(Heartbeat::default().validate().is_err());
    assert!(RunControl::default().validate().is_err());
}

/// Writes `v` over the `f64` at byte `offset` of `msg`.
fn poke_f64<T: Copy>(msg: &mut T, offset: usize, v: f64) {
    assert!(offset + 8 <= size_of::<T>());
    // SAFETY: `T` is a `#[repr(C)]` plain-data wire struct and `offset` is the offset of an
    // `f64` element inside it (taken from its field table), so the write is in bounds, aligned
    // and produces a valid value.
    unsafe { core::ptr::write_unaligned((msg as *mut T as *mut u8).add(offset) as *mut f64, v) }
}

/// Every `f64` element of every field (the header's `t_s` included), set in turn to NaN, +∞
/// and −∞, makes validation fail as non-finite, naming the message, the field and the element.
fn sweep_non_finite<T: WirePayload>(valid: T) {
    let header_t_s = offset_of!(Header, t_s);
    let mut checked = 0;
    for f in T::FIELDS {
        let elements: Vec<(usize, Option<u16>)> = if f.name == "header" {
            vec![(f.offset + header_t_s, None)]
        } else if f.ty.contains("f64") {
            let n = f.size / 8;
            (0..n)
                .map(|i| (f.offset + 8 * i, (n > 1).then_some(i as u16)))
                .collect()
        } else {
            continue;
        };
        for (offset, index) in elements {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut m = valid;
                poke_f64(&mut m, offset, bad);
                let e: InvalidField = m.validate().expect_err(f.name);
                assert_eq!(e.message, T::TYPE_NAME);
                assert_eq!(e.reason, Reason::NonFinite, "{e}");
                assert!(e.field.starts_with(f.name), "{} vs {}", e.field, f.name);
                if f.name == "nav_polar" {
                    // Named per element instead of indexed.
                    let k = index.map_or(0, usize::from);
                    assert_eq!(e.field, polar::NAMES[k]);
                } else {
                    assert_eq!(e.index, FieldIndex(index), "{e}");
                }
                match e.value {
                    FieldValue::F64(v) => assert!(v.is_nan() == bad.is_nan() && !v.is_finite()),
                    FieldValue::U64(_) => panic!("non-finite reported as integer: {e}"),
                }
                // The message names the field and the value.
                let text = e.to_string();
                assert!(
                    text.contains(T::TYPE_NAME) && text.contains(e.field),
                    "{text}"
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 0);
}

#[test]
fn every_f64_of_every_payload_rejects_nan_and_infinities() {
    sweep_non_finite(PlantState::example());
    sweep_non_finite(GuidanceCommand::example());
    sweep_non_finite(TorqueCommand::example());
    sweep_non_finite(WheelTelemetry::example());
    sweep_non_finite(Heartbeat::example());
    sweep_non_finite(RunControl::example());
}

/// Applies `change` to a valid message and checks the rejection.
fn rejects<T: WirePayload>(
    valid: T,
    change: impl FnOnce(&mut T),
    field: &str,
    index: Option<u16>,
    reason: Reason,
) {
    let mut m = valid;
    change(&mut m);
    let e = m.validate().expect_err(field);
    assert_eq!(
        (e.message, e.field, e.index, e.reason),
        (T::TYPE_NAME, field, FieldIndex(index), reason),
        "{e}"
    );
}

/// The smallest step past a bound: the next representable double beyond `x` away from zero.
fn past(x: f64) -> f64 {
    let next = f64::from_bits(x.abs().to_bits() + 1);
    if x < 0.0 {
        -next
    } else {
        next
    }
}

#[test]
fn plant_state_range_checks_name_the_field() {
    use Reason::*;
    let v = PlantState::example;
    rejects(v(), |m| m.header.t_s = -1.0, "header.t_s", None, OutOfRange);
    rejects(
        v(),
        |m| m.nav_polar[0] = 0.0,
        "nav_polar.r_m",
        None,
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.nav_polar[0] = -7e6,
        "nav_polar.r_m",
        None,
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.nav_polar[0] = past(limits::R_MAX_M),
        "nav_polar.r_m",
        None,
        OutOfRange,
    );
    let half_pi = core::f64::consts::FRAC_PI_2;
    rejects(
        v(),
        |m| m.nav_polar[2] = past(half_pi),
        "nav_polar.phi_rad",
        None,
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.nav_polar[2] = past(-half_pi),
        "nav_polar.phi_rad",
        None,
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.nav_polar[4] = 2e5,
        "nav_polar.v_t_m_s",
        None,
        OutOfRange,
    );
    rejects(v(), |m| m.r_eci_m[1] = -2e9, "r_eci_m", Some(1), OutOfRange);
    rejects(v(), |m| m.r_eci_m = [0.0; 3], "r_eci_m", None, Inconsistent);
    rejects(
        v(),
        |m| m.v_eci_m_s[2] = 1e6,
        "v_eci_m_s",
        Some(2),
        OutOfRange,
    );
    rejects(v(), |m| m.mass_kg = 0.0, "mass_kg", None, OutOfRange);
    rejects(
        v(),
        |m| m.mass_kg = past(limits::MASS_MAX_KG),
        "mass_kg",
        None,
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.omega_b_rad_s[0] = past(limits::OMEGA_MAX_RAD_S),
        "omega_b_rad_s",
        Some(0),
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.inertia_kg_m2[2] = 0.0,
        "inertia_kg_m2",
        Some(2),
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.inertia_kg_m2[1] = -800.0,
        "inertia_kg_m2",
        Some(1),
        OutOfRange,
    );
    rejects(v(), |m| m.flags = 1 << 7, "flags", None, UnknownValue);
    rejects(v(), |m| m.thrust_on = 2, "thrust_on", None, OutOfRange);
    rejects(
        v(),
        |m| m.flags = plant_flags::THRUST_CUT_OFF,
        "thrust_on",
        None,
        Inconsistent,
    );
    // Bounds themselves are accepted.
    let mut m = v();
    m.nav_polar[2] = half_pi;
    m.omega_b_rad_s = [limits::OMEGA_MAX_RAD_S, -limits::OMEGA_MAX_RAD_S, 0.0];
    m.flags = plant_flags::ALL;
    m.thrust_on = 0;
    assert_eq!(m.validate(), Ok(()));
}

#[test]
fn plant_state_dcm_must_be_a_proper_rotation_within_tolerance() {
    let tol = limits::DCM_ORTHONORMAL_TOL;
    let base = PlantState::example();
    // A deviation of 10·tol in one entry breaks R Rᵀ = I by about that much: rejected.
    let mut m = base;
    m.dcm_body_eci[0] += 10.0 * tol;
    let e = m.validate().expect_err("scaled row");
    assert_eq!(
        (e.field, e.reason),
        ("dcm_body_eci", Reason::NotOrthonormal)
    );
    match e.value {
        FieldValue::F64(worst) => assert!(worst > tol && worst < 100.0 * tol, "{worst}"),
        FieldValue::U64(_) => panic!(),
    }
    // A deviation of tol/10 is accepted (2·δ ≪ tol to first order).
    let mut m = base;
    m.dcm_body_eci[0] += 0.1 * tol;
    assert_eq!(m.validate(), Ok(()));
    // A reflection (det = −1) is orthonormal but not a rotation: rejected.
    let mut m = base;
    for k in 6..9 {
        m.dcm_body_eci[k] = -m.dcm_body_eci[k];
    }
    assert_eq!(
        m.validate().map_err(|e| e.reason),
        Err(Reason::NotOrthonormal)
    );
    // The identity is accepted.
    let mut m = base;
    m.dcm_body_eci = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    assert_eq!(m.validate(), Ok(()));
}

#[test]
fn guidance_command_range_checks_name_the_field() {
    use Reason::*;
    let v = GuidanceCommand::example;
    rejects(
        v(),
        |m| m.t_end_s = m.t_start_s,
        "t_end_s",
        None,
        Inconsistent,
    );
    rejects(v(), |m| m.t_start_s = -1.0, "t_start_s", None, OutOfRange);
    rejects(
        v(),
        |m| m.tau_start = past(1.0),
        "tau_start",
        None,
        OutOfRange,
    );
    rejects(v(), |m| m.tau_end = -0.1, "tau_end", None, OutOfRange);
    rejects(
        v(),
        |m| {
            m.tau_start = 0.5;
            m.tau_end = 0.4
        },
        "tau_end",
        None,
        Inconsistent,
    );
    rejects(v(), |m| m.tf_s = 0.0, "tf_s", None, OutOfRange);
    rejects(v(), |m| m.n_samples = 0, "n_samples", None, OutOfRange);
    rejects(
        v(),
        |m| m.n_samples = COMMAND_SAMPLES as u32 + 1,
        "n_samples",
        None,
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.final_interval = 2,
        "final_interval",
        None,
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.cutoff_t_s = 10.0,
        "cutoff_t_s",
        None,
        Inconsistent,
    );
    rejects(
        v(),
        |m| {
            m.final_interval = 1;
            m.cutoff_t_s = m.t_end_s + 1.0
        },
        "cutoff_t_s",
        None,
        Inconsistent,
    );
    rejects(
        v(),
        |m| m.alpha_rad[17] = past(limits::THRUST_ANGLE_MAX_RAD),
        "alpha_rad",
        Some(17),
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.beta_rad[511] = -7.0,
        "beta_rad",
        Some(511),
        OutOfRange,
    );
    let mut m = v();
    m.final_interval = 1;
    m.cutoff_t_s = m.t_end_s;
    m.n_samples = 1;
    assert_eq!(m.validate(), Ok(()));
}

#[test]
fn torque_and_telemetry_range_checks_name_the_field() {
    use Reason::*;
    let t = limits::TORQUE_MAX_NM;
    rejects(
        TorqueCommand::example(),
        |m| m.torque_b_nm[2] = past(t),
        "torque_b_nm",
        Some(2),
        OutOfRange,
    );
    rejects(
        TorqueCommand::example(),
        |m| m.torque_b_nm[0] = past(-t),
        "torque_b_nm",
        Some(0),
        OutOfRange,
    );
    let v = WheelTelemetry::example;
    rejects(
        v(),
        |m| m.torque_b_nm[1] = past(t),
        "torque_b_nm",
        Some(1),
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.wheel_speed_rad_s[0] = past(limits::WHEEL_SPEED_MAX_RAD_S),
        "wheel_speed_rad_s",
        Some(0),
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.wheel_momentum_nms[2] = -1e5,
        "wheel_momentum_nms",
        Some(2),
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.friction_nm[1] = 1e3,
        "friction_nm",
        Some(1),
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.cmd_tick = m.header.tick + 1,
        "cmd_tick",
        None,
        Inconsistent,
    );
    rejects(v(), |m| m.fault = 1 << 5, "fault", None, UnknownValue);
    rejects(
        v(),
        |m| m.saturated = 0b1000,
        "saturated",
        None,
        UnknownValue,
    );
    let mut m = v();
    m.fault = wheel_fault::ALL;
    m.saturated = SATURATED_AXES_MASK;
    m.torque_b_nm = [t, -t, 0.0];
    assert_eq!(m.validate(), Ok(()));
}

#[test]
fn enum_fields_accept_exactly_their_variants() {
    for raw in 0..=u8::MAX {
        let mut h = Heartbeat::example();
        h.role = raw;
        assert_eq!(
            h.validate().is_ok(),
            Role::from_wire(raw).is_some(),
            "role {raw}"
        );
        let mut h = Heartbeat::example();
        h.state = raw;
        assert_eq!(h.validate().is_ok(), ProcessState::from_wire(raw).is_some());
        let mut r = RunControl::example();
        r.command = raw;
        assert_eq!(r.validate().is_ok(), RunCommand::from_wire(raw).is_some());
    }
    assert_eq!(Role::ALL.len(), 5);
    for r in Role::ALL {
        assert_eq!(Role::from_wire(r.to_wire()), Some(*r));
    }
    let mut h = Heartbeat::example();
    h.role = 9;
    let e = h.validate().expect_err("role 9");
    assert_eq!(
        (e.field, e.reason, e.value),
        ("role", Reason::UnknownValue, FieldValue::U64(9))
    );
}

#[test]
fn run_control_range_checks_name_the_field() {
    use Reason::*;
    let v = RunControl::example;
    rejects(
        v(),
        |m| {
            m.tick_start = 5;
            m.tick_end = 4
        },
        "tick_end",
        None,
        Inconsistent,
    );
    rejects(
        v(),
        |m| m.control_period_s = 0.0,
        "control_period_s",
        None,
        OutOfRange,
    );
    rejects(
        v(),
        |m| m.input_deadline_s = -1.0,
        "input_deadline_s",
        None,
        OutOfRange,
    );
    rejects(v(), |m| m.mode = 3, "mode", None, UnknownValue);
    rejects(
        v(),
        |m| m.time_scale = 1.0,
        "time_scale",
        None,
        Inconsistent,
    );
    rejects(
        v(),
        |m| m.mode = RunMode::Realtime.to_wire(),
        "time_scale",
        None,
        OutOfRange,
    );
    let mut m = v();
    m.mode = RunMode::Realtime.to_wire();
    m.time_scale = 100.0;
    assert_eq!(m.validate(), Ok(()));
}
