//! The payload codec of the link: a wire struct travels as its raw bytes, exactly the
//! `#[repr(C)]` layout `ipc-types` documents field by field (docs/wire.md §1–3), little
//! endian. Nothing is serialised: [`encode`] is a view of the struct's bytes and [`decode`]
//! one copy into a struct, then the same [`Validate`] check the iceoryx2 path applies
//! (docs/wire.md §4). A payload of the wrong size, or one that fails validation, is
//! rejected ([`Reject`]) and never published.

use ipc_types::{InvalidField, WirePayload};

#[cfg(target_endian = "big")]
compile_error!("the link's payloads are the little-endian layout of ipc-types");

/// Why a payload that came over the link was not published.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Reject {
    /// The payload is not the size of the wire struct of its key (another contract, a
    /// truncated or padded message).
    #[error("{type_name}: {got} bytes, expected {expected}")]
    Size {
        /// The wire type name of the key's topic.
        type_name: &'static str,
        /// \[B\] the struct's size.
        expected: usize,
        /// \[B\] what arrived.
        got: usize,
    },
    /// The right size, but a field failed validation.
    #[error("{0}")]
    Invalid(InvalidField),
}

/// The bytes of `msg` as they travel: its in-memory layout, every byte a named field (the
/// wire structs have no implicit padding, a compile-time assertion of `ipc-types`).
/// Allocation-free.
pub fn encode<T: WirePayload>(msg: &T) -> &[u8] {
    // SAFETY: `T` is a `#[repr(C)]` wire struct without padding (checked at compile time in
    // ipc-types, and by `layouts_are_tightly_packed` below), so all `size_of::<T>()` bytes
    // behind the reference are initialised; the slice borrows `msg`.
    unsafe { std::slice::from_raw_parts((msg as *const T).cast::<u8>(), size_of::<T>()) }
}

/// The wire struct in `bytes`, validated: the size must be exactly `size_of::<T>()` and
/// every field valid. Allocation-free (one copy of the bytes into `out`).
pub fn decode_into<T: WirePayload>(bytes: &[u8], out: &mut T) -> Result<(), Reject> {
    if bytes.len() != size_of::<T>() {
        return Err(Reject::Size {
            type_name: T::TYPE_NAME,
            expected: size_of::<T>(),
            got: bytes.len(),
        });
    }
    // SAFETY: the lengths are equal (checked above); every field of a wire struct is an
    // integer, a float or an array of them (enums and bit sets travel as raw integers), so
    // any bit pattern is a valid `T`; the destination is a distinct, aligned `T`.
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), (out as *mut T).cast::<u8>(), bytes.len());
    }
    out.validate().map_err(Reject::Invalid)
}

/// [`decode_into`] returning the struct by value (small payloads).
pub fn decode<T: WirePayload + Default>(bytes: &[u8]) -> Result<T, Reject> {
    let mut out = T::default();
    decode_into(bytes, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::schema::{is_tightly_packed, layout_of};
    use ipc_types::{
        GuidanceCommand, Header, Heartbeat, PlantState, Reason, RunControl, TorqueCommand,
        WheelTelemetry,
    };

    fn state() -> PlantState {
        let mut s = PlantState {
            header: Header::new(7, 7.0, 123, 7),
            mass_kg: 1000.0,
            ..PlantState::default()
        };
        s.nav_polar = [6.778e6, 0.1, 0.0, 1.0, 7.6e3, 0.0];
        s.r_eci_m = [6.778e6, 0.0, 0.0];
        s.v_eci_m_s = [0.0, 7.6e3, 0.0];
        s.dcm_body_eci = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        s.inertia_kg_m2 = [10.0, 20.0, 30.0];
        s.thrust_on = 1;
        s
    }

    #[test]
    fn layouts_are_tightly_packed() {
        // The soundness of `encode` rests on this: no padding byte in any wire struct.
        assert!(is_tightly_packed(&layout_of::<PlantState>()));
        assert!(is_tightly_packed(&layout_of::<GuidanceCommand>()));
        assert!(is_tightly_packed(&layout_of::<TorqueCommand>()));
        assert!(is_tightly_packed(&layout_of::<WheelTelemetry>()));
        assert!(is_tightly_packed(&layout_of::<Heartbeat>()));
        assert!(is_tightly_packed(&layout_of::<RunControl>()));
    }

    #[test]
    fn a_state_round_trips_bit_for_bit_with_the_documented_offsets() {
        let s = state();
        let bytes = encode(&s);
        assert_eq!(bytes.len(), 272, "docs/wire.md §1: PlantState is 272 B");
        // Header first: tick at 0, t_s at 8, stamp at 16, seq at 24 (docs/wire.md §2).
        assert_eq!(&bytes[0..8], &7u64.to_le_bytes());
        assert_eq!(&bytes[8..16], &7.0f64.to_le_bytes());
        assert_eq!(&bytes[16..24], &123u64.to_le_bytes());
        // nav_polar[0] right after the 32-byte header.
        assert_eq!(&bytes[32..40], &6.778e6f64.to_le_bytes());
        let back: PlantState = decode(bytes).expect("valid");
        assert_eq!(encode(&back), bytes);
    }

    #[test]
    fn a_payload_of_another_size_is_rejected_naming_both_sizes() {
        let s = state();
        let bytes = encode(&s);
        let e = decode::<PlantState>(&bytes[..271]).unwrap_err();
        assert_eq!(
            e,
            Reject::Size {
                type_name: "hil::PlantState",
                expected: 272,
                got: 271
            }
        );
        assert_eq!(e.to_string(), "hil::PlantState: 271 bytes, expected 272");
        let mut longer = bytes.to_vec();
        longer.push(0);
        assert!(matches!(
            decode::<PlantState>(&longer),
            Err(Reject::Size { got: 273, .. })
        ));
        // A torque command is not a state.
        let t = TorqueCommand::default();
        assert!(matches!(
            decode::<PlantState>(encode(&t)),
            Err(Reject::Size { got: 72, .. })
        ));
    }

    #[test]
    fn an_invalid_field_is_rejected_with_the_validator_s_reason() {
        let mut s = state();
        s.omega_b_rad_s[2] = f64::NAN;
        match decode::<PlantState>(encode(&s)) {
            Err(Reject::Invalid(f)) => {
                assert_eq!(f.reason, Reason::NonFinite);
                assert!(f.to_string().contains("omega_b_rad_s[2]"), "{f}");
            }
            other => panic!("expected a rejection, got {other:?}"),
        }
        let mut t = TorqueCommand::default();
        t.torque_b_nm[0] = 1e3; // beyond ±100 N m
        assert!(matches!(
            decode::<TorqueCommand>(encode(&t)),
            Err(Reject::Invalid(f)) if f.reason == Reason::OutOfRange
        ));
        // A flipped bit in a bit set is an unknown value, not undefined behaviour.
        let mut bytes = encode(&state()).to_vec();
        let flags_at = 272 - 8; // flags: u32 before thrust_on and 3 reserved bytes
        bytes[flags_at + 3] = 0x80;
        assert!(matches!(
            decode::<PlantState>(&bytes),
            Err(Reject::Invalid(f)) if f.reason == Reason::UnknownValue
        ));
    }

    #[test]
    fn the_large_command_decodes_in_place() {
        let mut c = GuidanceCommand::ZERO;
        c.t_end_s = 7200.0;
        c.n_samples = 512;
        c.tf_s = 4.4e6;
        let bytes = encode(&c).to_vec();
        assert_eq!(bytes.len(), 8288);
        let mut out = GuidanceCommand::ZERO;
        decode_into(&bytes, &mut out).expect("valid");
        assert_eq!(encode(&out), &bytes[..]);
    }
}
