//! The frame check sequence: **CRC-16/IBM-SDLC** (also catalogued as CRC-16/X-25,
//! CRC-16/ISO-HDLC), the CCITT polynomial in its HDLC form.
//!
//! | parameter | value |
//! |---|---|
//! | width | 16 |
//! | polynomial | 0x1021 (x¹⁶ + x¹² + x⁵ + 1), processed reflected (0x8408) |
//! | initial value | 0xFFFF |
//! | input/output reflected | yes (each byte least-significant bit first) |
//! | final XOR | 0xFFFF |
//! | check (`"123456789"`) | 0x906E |
//! | residue (register after a valid frame including its FCS) | 0xF0B8 |
//!
//! The FCS is transmitted least-significant byte first, as in HDLC.
//!
//! Why this variant and not CRC-16/MCRF4XX (same polynomial, init and reflection, no final
//! XOR, check 0x6F91): without the final XOR the register of a valid frame is 0, and a 0 byte
//! appended to a valid frame leaves it 0. A corrupted trailing END turned into 0x00 would then
//! deliver the frame plus one byte as valid once the next END arrives. With the final XOR no
//! single byte appended or prepended to a valid frame keeps it valid (checked for all 256 values
//! in the tests), so the exhaustive single-byte-corruption property holds.

/// Initial register value.
pub const CRC_INIT: u16 = 0xFFFF;
/// Final XOR applied to the register to form the FCS.
pub const CRC_XOR_OUT: u16 = 0xFFFF;
/// Register value after processing a valid frame including its FCS (LSB first).
pub const CRC_RESIDUE: u16 = 0xF0B8;
/// The polynomial 0x1021, bit-reversed for the LSB-first register.
const POLY_REFLECTED: u16 = 0x8408;

/// One byte through the bitwise register (the definition; the table is built from it).
const fn update_bitwise(mut crc: u16, byte: u8) -> u16 {
    crc ^= byte as u16;
    let mut k = 0;
    while k < 8 {
        crc = if crc & 1 != 0 {
            (crc >> 1) ^ POLY_REFLECTED
        } else {
            crc >> 1
        };
        k += 1;
    }
    crc
}

const fn build_table() -> [u16; 256] {
    let mut t = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = update_bitwise(0, i as u8);
        i += 1;
    }
    t
}

/// Byte-wise lookup table of the reflected register.
static TABLE: [u16; 256] = build_table();

/// Advances the register by one byte (table-driven).
#[inline]
pub fn crc_update(crc: u16, byte: u8) -> u16 {
    (crc >> 8) ^ TABLE[usize::from((crc ^ u16::from(byte)) as u8)]
}

/// Register after `data`, starting from `crc`.
#[inline]
pub fn crc_register(mut crc: u16, data: &[u8]) -> u16 {
    for &b in data {
        crc = crc_update(crc, b);
    }
    crc
}

/// The FCS of `data`: `register(CRC_INIT, data) ^ CRC_XOR_OUT`.
#[inline]
pub fn fcs(data: &[u8]) -> u16 {
    crc_register(CRC_INIT, data) ^ CRC_XOR_OUT
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bitwise reference, independent of the table.
    fn fcs_bitwise(data: &[u8]) -> u16 {
        let mut crc = CRC_INIT;
        for &b in data {
            crc = update_bitwise(crc, b);
        }
        crc ^ CRC_XOR_OUT
    }

    #[test]
    fn check_value_of_the_catalogue() {
        // Greg Cook's CRC catalogue (reveng), CRC-16/IBM-SDLC: check = 0x906E for "123456789".
        assert_eq!(fcs(b"123456789"), 0x906E);
        // The same register without the final XOR is CRC-16/MCRF4XX, check 0x6F91.
        assert_eq!(crc_register(CRC_INIT, b"123456789"), 0x6F91);
    }

    #[test]
    fn residue_of_a_valid_frame_is_the_catalogue_residue() {
        // Catalogue residue 0x0F47 (unreflected) = 0xF0B8 in the reflected register.
        for msg in [&b"123456789"[..], &[0x01, 0x11, 0x87], &[0u8; 40]] {
            let f = fcs(msg);
            let mut v = msg.to_vec();
            v.extend_from_slice(&f.to_le_bytes());
            assert_eq!(crc_register(CRC_INIT, &v), CRC_RESIDUE);
        }
    }

    #[test]
    fn table_equals_bitwise_definition() {
        let data: Vec<u8> = (0..=255u8).chain((0..=255u8).rev()).collect();
        for n in [0, 1, 2, 7, 100, data.len()] {
            assert_eq!(fcs(&data[..n]), fcs_bitwise(&data[..n]));
        }
    }

    #[test]
    fn no_single_appended_or_prepended_byte_keeps_a_frame_valid() {
        // The property that made this variant the choice (module doc): the register of a valid
        // frame (CRC_RESIDUE) is moved by every appended byte, and CRC_INIT by every prepended
        // one, so neither can yield another valid frame.
        for x in 0..=255u8 {
            assert_ne!(crc_update(CRC_RESIDUE, x), CRC_RESIDUE, "append {x:#04x}");
            assert_ne!(crc_update(CRC_INIT, x), CRC_INIT, "prepend {x:#04x}");
        }
    }
}
