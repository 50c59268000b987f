//! The schema hash: one 64-bit FNV-1a hash over the version number, every payload's descriptor
//! (type name, field names and types), every field's offset and size, every enum and bit set,
//! and the command sample count. It travels in the service attribute [`SCHEMA_KEY`] with the
//! value [`SCHEMA_ATTRIBUTE`] (`"hil/v<version>/<16 hex digits>"`); every process requires it
//! when it opens a service, so two builds that disagree on any layout detail refuse each other
//! with both values named (iceoryx2's own check compares only type name, size and alignment).
//!
//! Bump [`SCHEMA_VERSION`] on any deliberate change of meaning that leaves the layout alone
//! (a unit, a frame, a sign convention); layout changes change the hash by themselves.

use crate::msg::{
    command::COMMAND_SAMPLES, heartbeat::ProcessState, plant_flags, run_control::RunCommand,
    run_control::RunMode, wheel_fault, GuidanceCommand, Header, Heartbeat, PlantState, Role,
    RunControl, TorqueCommand, WheelTelemetry,
};
use crate::validate::REJECT_REASON_COUNT;

/// Version of the wire contract's meaning; part of the hash and of the attribute value.
pub const SCHEMA_VERSION: u32 = 1;

/// The service attribute key under which the schema travels.
pub const SCHEMA_KEY: &str = "schema";

/// FNV-1a 64-bit offset basis.
pub const FNV_OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a 64-bit prime.
pub const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// One field of a wire struct: name, byte offset and byte size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldLayout {
    /// Field name as written in the struct.
    pub name: &'static str,
    /// Field type as written in the struct (e.g. `"[f64; 3]"`); also part of the descriptor.
    pub ty: &'static str,
    /// \[bytes\] offset from the start of the struct (`core::mem::offset_of!`).
    pub offset: usize,
    /// \[bytes\] size of the field's type.
    pub size: usize,
}

/// Implemented (by the crate's `wire_struct!` macro) for every wire struct.
pub trait WireLayout: Sized {
    /// The iceoryx2 type name given with `#[type_name(..)]`, e.g. `"hil::PlantState"`.
    const TYPE_NAME: &'static str;
    /// `"<type name> { field: type; ... }"`, generated from the struct definition itself.
    const DESCRIPTOR: &'static str;
    /// Every field with offset and size, in declaration order.
    const FIELDS: &'static [FieldLayout];
}

/// Layout of one wire struct as hashed into the schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TypeLayout {
    /// The struct's descriptor ([`WireLayout::DESCRIPTOR`]).
    pub descriptor: &'static str,
    /// \[bytes\] `size_of`.
    pub size: usize,
    /// \[bytes\] `align_of`.
    pub align: usize,
    /// Every field ([`WireLayout::FIELDS`]).
    pub fields: &'static [FieldLayout],
}

/// The [`TypeLayout`] of a wire struct.
pub const fn layout_of<T: WireLayout>() -> TypeLayout {
    TypeLayout {
        descriptor: T::DESCRIPTOR,
        size: core::mem::size_of::<T>(),
        align: core::mem::align_of::<T>(),
        fields: T::FIELDS,
    }
}

/// True when the fields tile the struct exactly, in order, with no implicit padding anywhere
/// (so every byte on the wire belongs to a named field, and records are byte-deterministic).
pub const fn is_tightly_packed(layout: &TypeLayout) -> bool {
    let mut expected_offset = 0;
    let mut i = 0;
    while i < layout.fields.len() {
        if layout.fields[i].offset != expected_offset {
            return false;
        }
        expected_offset += layout.fields[i].size;
        i += 1;
    }
    expected_offset == layout.size
}

/// Every wire struct, in a fixed order (the order is part of the hash).
pub const WIRE_TYPES: [TypeLayout; 7] = [
    layout_of::<Header>(),
    layout_of::<PlantState>(),
    layout_of::<GuidanceCommand>(),
    layout_of::<TorqueCommand>(),
    layout_of::<WheelTelemetry>(),
    layout_of::<Heartbeat>(),
    layout_of::<RunControl>(),
];

/// Every enum and bit set carried in raw integer fields, in a fixed order.
pub const WIRE_VALUE_SETS: [&str; 6] = [
    Role::DESCRIPTOR,
    ProcessState::DESCRIPTOR,
    RunCommand::DESCRIPTOR,
    RunMode::DESCRIPTOR,
    plant_flags::DESCRIPTOR,
    wheel_fault::DESCRIPTOR,
];

/// Test-only salt: non-empty with the `alt-schema` feature, so such a build is refused.
#[cfg(feature = "alt-schema")]
pub const SCHEMA_SALT: &str = "alt-schema";
/// Test-only salt: non-empty with the `alt-schema` feature, so such a build is refused.
#[cfg(not(feature = "alt-schema"))]
pub const SCHEMA_SALT: &str = "";

/// FNV-1a over `bytes`, continuing from `hash` (start with [`FNV_OFFSET_BASIS`]).
///
/// The workspace's one FNV-1a implementation: the schema hash, the role-file hash, the
/// guidance table key, checksum and mission hash all call it (their values are persisted
/// or compared across processes, so the function must never change).
pub const fn fnv1a64(mut hash: u64, bytes: &[u8]) -> u64 {
    let mut i = 0;
    while i < bytes.len() {
        hash ^= bytes[i] as u64;
        hash = hash.wrapping_mul(FNV_PRIME);
        i += 1;
    }
    hash
}

/// Mixes a `u64` (as 8 little-endian bytes) into an FNV-1a hash.
pub const fn fnv1a64_u64(hash: u64, value: u64) -> u64 {
    fnv1a64(hash, &value.to_le_bytes())
}

/// Mixes a string with a length prefix, so concatenations cannot collide.
const fn mix_str(hash: u64, s: &str) -> u64 {
    fnv1a64(fnv1a64_u64(hash, s.len() as u64), s.as_bytes())
}

/// The schema hash of a contract: `version`, `salt`, the integer `constants`, the value sets
/// and every type layout (descriptor, size, alignment, each field's name, type, offset and
/// size).
pub const fn schema_hash(
    version: u32,
    salt: &str,
    constants: &[u64],
    value_sets: &[&str],
    types: &[TypeLayout],
) -> u64 {
    let mut h = mix_str(FNV_OFFSET_BASIS, "hil-wire-contract");
    h = fnv1a64_u64(h, version as u64);
    h = mix_str(h, salt);
    let mut i = 0;
    while i < constants.len() {
        h = fnv1a64_u64(h, constants[i]);
        i += 1;
    }
    i = 0;
    while i < value_sets.len() {
        h = mix_str(h, value_sets[i]);
        i += 1;
    }
    i = 0;
    while i < types.len() {
        let t = &types[i];
        h = mix_str(h, t.descriptor);
        h = fnv1a64_u64(h, t.size as u64);
        h = fnv1a64_u64(h, t.align as u64);
        let mut f = 0;
        while f < t.fields.len() {
            h = mix_str(h, t.fields[f].name);
            h = mix_str(h, t.fields[f].ty);
            h = fnv1a64_u64(h, t.fields[f].offset as u64);
            h = fnv1a64_u64(h, t.fields[f].size as u64);
            f += 1;
        }
        i += 1;
    }
    h
}

/// Integer constants of the contract that shape arrays (hashed explicitly, besides sizes).
pub const WIRE_CONSTANTS: [u64; 2] = [COMMAND_SAMPLES as u64, REJECT_REASON_COUNT as u64];

/// The schema hash of this build.
pub const SCHEMA_HASH: u64 = schema_hash(
    SCHEMA_VERSION,
    SCHEMA_SALT,
    &WIRE_CONSTANTS,
    &WIRE_VALUE_SETS,
    &WIRE_TYPES,
);

/// Length of a schema attribute value `"hil/v<d>/<16 hex>"` for a one-digit version.
const ATTR_LEN: usize = 23;

const fn attribute_bytes(version: u32, hash: u64) -> [u8; ATTR_LEN] {
    assert!(
        version < 10,
        "SCHEMA_VERSION must be one digit for the fixed attribute format"
    );
    let mut out = *b"hil/v0/0000000000000000";
    out[5] = b'0' + version as u8;
    let digits = b"0123456789abcdef";
    let mut i = 0;
    while i < 16 {
        let nibble = (hash >> (60 - 4 * i)) & 0xf;
        out[7 + i] = digits[nibble as usize];
        i += 1;
    }
    out
}

const SCHEMA_ATTRIBUTE_BYTES: [u8; ATTR_LEN] = attribute_bytes(SCHEMA_VERSION, SCHEMA_HASH);

/// The schema attribute value of this build, `"hil/v<SCHEMA_VERSION>/<SCHEMA_HASH as 16 hex>"`.
pub const SCHEMA_ATTRIBUTE: &str = match core::str::from_utf8(&SCHEMA_ATTRIBUTE_BYTES) {
    Ok(s) => s,
    Err(_) => panic!("schema attribute is ASCII by construction"),
};

/// Formats the attribute value for an arbitrary version and hash (for tests and tools that
/// need a foreign schema value). Allocates; not for the per-tick path.
pub fn schema_attribute_for(version: u32, hash: u64) -> String {
    format!("hil/v{version}/{hash:016x}")
}

// Compile-time guarantees: every wire struct is tightly packed (no implicit padding).
const _: () = {
    let mut i = 0;
    while i < WIRE_TYPES.len() {
        assert!(
            is_tightly_packed(&WIRE_TYPES[i]),
            "wire struct with implicit padding"
        );
        i += 1;
    }
};

#[cfg(test)]
mod tests {
    //! Truth: the published FNV-1a 64-bit test vectors (Fowler/Noll/Vo reference
    //! `test_fnv.c`: "" → cbf29ce484222325, "a" → af63dc4c8601ec8c, "b" → af63df4c8601f1a5,
    //! "foo" → dcb27518fed9d577, "fooba" → cac165afa2fef40a, "foobar" → 85944171f73967e8),
    //! and the hash's definition (any change of an input must change it).

    use super::*;

    #[test]
    fn fnv1a64_matches_reference_vectors() {
        assert_eq!(fnv1a64(FNV_OFFSET_BASIS, b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(FNV_OFFSET_BASIS, b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(FNV_OFFSET_BASIS, b"b"), 0xaf63_df4c_8601_f1a5);
        assert_eq!(fnv1a64(FNV_OFFSET_BASIS, b"foo"), 0xdcb2_7518_fed9_d577);
        assert_eq!(fnv1a64(FNV_OFFSET_BASIS, b"fooba"), 0xcac1_65af_a2fe_f40a);
        assert_eq!(fnv1a64(FNV_OFFSET_BASIS, b"foobar"), 0x8594_4171_f739_67e8);
        // Streaming equals one shot.
        assert_eq!(
            fnv1a64(fnv1a64(FNV_OFFSET_BASIS, b"foo"), b"bar"),
            0x8594_4171_f739_67e8
        );
    }

    fn hash_of(types: &[TypeLayout]) -> u64 {
        schema_hash(
            SCHEMA_VERSION,
            SCHEMA_SALT,
            &WIRE_CONSTANTS,
            &WIRE_VALUE_SETS,
            types,
        )
    }

    #[test]
    fn const_hash_equals_runtime_recomputation() {
        assert_eq!(SCHEMA_HASH, hash_of(&WIRE_TYPES));
        assert_eq!(
            SCHEMA_ATTRIBUTE,
            schema_attribute_for(SCHEMA_VERSION, SCHEMA_HASH)
        );
        assert!(SCHEMA_ATTRIBUTE.starts_with("hil/v1/") && SCHEMA_ATTRIBUTE.len() == 23);
    }

    #[test]
    fn hash_changes_when_a_field_descriptor_changes() {
        let base = SCHEMA_HASH;
        // Rename one field in the PlantState descriptor (same layout otherwise).
        let mut types = WIRE_TYPES;
        types[1].descriptor = "hil::PlantState { header: Header; nav_polar: [f64; 6]; RENAMED }";
        assert_ne!(hash_of(&types), base);
        // Swap two fields' offsets (what iceoryx2's name/size/align check cannot see).
        let mut fields = WIRE_TYPES[3].fields.to_vec();
        let (a, b) = (fields[1].offset, fields[2].offset);
        fields[1].offset = b;
        fields[2].offset = a;
        let leaked: &'static [FieldLayout] = Box::leak(fields.into_boxed_slice());
        let mut types = WIRE_TYPES;
        types[3].fields = leaked;
        assert_ne!(hash_of(&types), base);
        // Change an array length as seen through a field size.
        let mut fields = WIRE_TYPES[2].fields.to_vec();
        let last = fields.len() - 1;
        fields[last].size -= 8;
        let leaked: &'static [FieldLayout] = Box::leak(fields.into_boxed_slice());
        let mut types = WIRE_TYPES;
        types[2].fields = leaked;
        assert_ne!(hash_of(&types), base);
        // Change a type name in a field type string.
        let mut fields = WIRE_TYPES[4].fields.to_vec();
        fields[0].ty = "OtherHeader";
        let leaked: &'static [FieldLayout] = Box::leak(fields.into_boxed_slice());
        let mut types = WIRE_TYPES;
        types[4].fields = leaked;
        assert_ne!(hash_of(&types), base);
    }

    #[test]
    fn hash_changes_with_version_salt_constants_and_value_sets() {
        let h = |v: u32, salt: &str, c: &[u64], sets: &[&str]| {
            schema_hash(v, salt, c, sets, &WIRE_TYPES)
        };
        let base = h(
            SCHEMA_VERSION,
            SCHEMA_SALT,
            &WIRE_CONSTANTS,
            &WIRE_VALUE_SETS,
        );
        assert_eq!(base, SCHEMA_HASH);
        assert_ne!(
            h(
                SCHEMA_VERSION + 1,
                SCHEMA_SALT,
                &WIRE_CONSTANTS,
                &WIRE_VALUE_SETS
            ),
            base
        );
        assert_ne!(
            h(SCHEMA_VERSION, "x", &WIRE_CONSTANTS, &WIRE_VALUE_SETS),
            base
        );
        assert_ne!(
            h(SCHEMA_VERSION, SCHEMA_SALT, &[256, 6], &WIRE_VALUE_SETS),
            base
        );
        let mut sets = WIRE_VALUE_SETS;
        sets[0] = "Role: u8 { Plant = 1; Guidance = 2; Attitude = 3; Wheels = 4; Rig = 6; }";
        assert_ne!(h(SCHEMA_VERSION, SCHEMA_SALT, &WIRE_CONSTANTS, &sets), base);
    }

    #[test]
    fn alt_schema_feature_changes_the_hash() {
        let without_salt = schema_hash(
            SCHEMA_VERSION,
            "",
            &WIRE_CONSTANTS,
            &WIRE_VALUE_SETS,
            &WIRE_TYPES,
        );
        assert_eq!(SCHEMA_HASH == without_salt, !cfg!(feature = "alt-schema"));
    }

    #[test]
    fn value_set_descriptors_list_every_variant() {
        assert_eq!(
            Role::DESCRIPTOR,
            "Role: u8 { Plant = 1; Guidance = 2; Attitude = 3; Wheels = 4; Rig = 5; }"
        );
        assert!(wheel_fault::DESCRIPTOR.contains("DRIVER_OFFLINE = 1 << 4;"));
        assert_eq!(wheel_fault::ALL, 0b1_1111);
        assert_eq!(plant_flags::ALL, 0b1111);
    }
}
