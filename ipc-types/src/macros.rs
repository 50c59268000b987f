//! Declarative macros that define wire types together with their schema descriptors, so the
//! descriptor hashed into [`crate::schema::SCHEMA_HASH`] can never drift from the struct.

/// Defines a wire struct: `#[repr(C)]`, `Debug + Clone + Copy + ZeroCopySend`, the given
/// `#[type_name(..)]`, plus an implementation of [`crate::schema::WireLayout`] whose descriptor
/// lists the type name and every field name and type, and whose field table holds every
/// field's offset and size (so array lengths reach the hash even when written as constants).
///
/// The `#[type_name(..)]` attribute must come first; docs and extra derives follow it.
/// `ZeroCopySend` must be in scope at the call site (the derive refers to it unqualified).
macro_rules! wire_struct {
    (
        #[type_name($tn:literal)]
        $(#[$attr:meta])*
        pub struct $name:ident {
            $(
                $(#[$fattr:meta])*
                pub $field:ident : $ty:ty
            ),* $(,)?
        }
    ) => {
        $(#[$attr])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, ZeroCopySend)]
        #[type_name($tn)]
        pub struct $name {
            $(
                $(#[$fattr])*
                pub $field: $ty,
            )*
        }

        impl $crate::schema::WireLayout for $name {
            const TYPE_NAME: &'static str = $tn;
            const DESCRIPTOR: &'static str = concat!(
                $tn, " {", $(" ", stringify!($field), ": ", stringify!($ty), ";",)* " }"
            );
            const FIELDS: &'static [$crate::schema::FieldLayout] = &[
                $(
                    $crate::schema::FieldLayout {
                        name: stringify!($field),
                        ty: stringify!($ty),
                        offset: ::core::mem::offset_of!($name, $field),
                        size: ::core::mem::size_of::<$ty>(),
                    },
                )*
            ];
        }
    };
}

/// Defines a wire enum carried as a raw integer field: `#[repr(<int>)]`, the discriminants
/// given, `from_wire`/`to_wire`/`name`, `ALL` and a schema `DESCRIPTOR` that lists every
/// variant with its value. Payload structs store the raw integer (never the enum itself), so
/// a corrupt byte on the wire is a validation error and not undefined behaviour.
macro_rules! wire_enum {
    (
        $(#[$attr:meta])*
        pub enum $name:ident : $repr:ident {
            $(
                $(#[$vattr:meta])*
                $var:ident = $val:literal
            ),+ $(,)?
        }
    ) => {
        $(#[$attr])*
        #[repr($repr)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum $name {
            $(
                $(#[$vattr])*
                $var = $val,
            )+
        }

        impl $name {
            /// Every variant, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$var),+];
            /// Schema descriptor: the enum name, its wire integer type and every variant with
            /// its value (hashed into the schema).
            pub const DESCRIPTOR: &'static str = concat!(
                stringify!($name), ": ", stringify!($repr), " {",
                $(" ", stringify!($var), " = ", stringify!($val), ";",)+ " }"
            );
            /// Decodes a wire value; `None` for a value that names no variant.
            pub const fn from_wire(value: $repr) -> Option<Self> {
                $(
                    if value == $val {
                        return Some(Self::$var);
                    }
                )+
                None
            }
            /// The wire value of this variant.
            pub const fn to_wire(self) -> $repr {
                self as $repr
            }
            /// The variant's name, for messages.
            pub const fn name(self) -> &'static str {
                match self {
                    $(Self::$var => stringify!($var),)+
                }
            }
        }
    };
}

/// Defines a module of bit-flag constants for a raw integer field, with `ALL` (the union of
/// the defined bits; any other bit set on the wire is a validation error), `NAMES` and a schema
/// `DESCRIPTOR` listing every bit.
macro_rules! wire_bits {
    (
        $(#[$attr:meta])*
        pub mod $name:ident : $repr:ident {
            $(
                $(#[$battr:meta])*
                const $bit:ident = $val:expr;
            )+
        }
    ) => {
        $(#[$attr])*
        pub mod $name {
            $(
                $(#[$battr])*
                pub const $bit: $repr = $val;
            )+
            /// Union of every defined bit. A wire value with any other bit set is invalid.
            pub const ALL: $repr = 0 $(| $bit)+;
            /// Every bit with its name, in declaration order.
            pub const NAMES: &[(&str, $repr)] = &[$((stringify!($bit), $bit)),+];
            /// Schema descriptor: the set name, its wire integer type and every bit with its
            /// value expression (hashed into the schema).
            pub const DESCRIPTOR: &str = concat!(
                stringify!($name), ": ", stringify!($repr), " {",
                $(" ", stringify!($bit), " = ", stringify!($val), ";",)+ " }"
            );
        }
    };
}
