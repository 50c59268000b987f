//! The byte protocol a flight reaction wheel speaks on its RS-485 bus, in the shape of the
//! NewSpace-style "NSP" wheels (`docs/plant-models.md`, "A hardware wheel protocol to speak").
//! Pure data and functions: no I/O, no clock, no allocation.
//!
//! # Layers
//! | layer | module | what |
//! |---|---|---|
//! | check | [`crc`] | CRC-16/IBM-SDLC (poly 0x1021 reflected, init 0xFFFF, xorout 0xFFFF, check 0x906E), FCS sent LSB first |
//! | framing | [`slip`] | SLIP: `END` 0xC0, `ESC` 0xDB, `ESC_END` 0xDC, `ESC_ESC` 0xDD; streaming [`Decoder`] that resynchronises after garbage |
//! | frame | [`Frame`] | `[dest, src, ctrl, data…, fcs_lo, fcs_hi]`, `ctrl = poll (0x80) \| ACK (0x20) \| 5-bit command` |
//! | messages | [`message`] | PING, APP-TELEMETRY (standard block), APP-COMMAND (mode + set-point), CLEAR-FAULT; big-endian fixed point |
//!
//! # Transactions
//! One master (the driver, address [`MASTER_ADDRESS`]) and up to 31 wheels on one bus (this
//! rig: three wheels at addresses 1, 2, 3 along body x, y, z). The master sends a request with
//! the poll bit set; the addressed wheel answers with the poll bit clear, the same command
//! code, and the ACK bit set (accepted) or clear (NACK, one reason byte). Wheels ignore frames
//! addressed to others and every frame whose poll bit is clear (so an RS-485 adapter that
//! echoes the master's own bytes is harmless: the master ignores requests).
//!
//! ```
//! use wheels::protocol::{message::{Request, Reply, SetPoint}, Decoder, MASTER_ADDRESS};
//! let req = Request::SetPoint(SetPoint::torque(0.05, 0.1, 7));
//! let bytes = req.to_frame(2, MASTER_ADDRESS).encode();
//! let mut dec = Decoder::new();
//! let frame = bytes.as_bytes().iter().find_map(|&b| dec.push(b)).unwrap().unwrap();
//! assert_eq!(Request::from_frame(&frame).unwrap(), req);
//! assert_eq!(frame.dest, 2);
//! ```

pub mod crc;
pub mod message;
pub mod slip;

pub use slip::{encode, Decoder, Encoded};

/// Address of the bus master (the driver).
pub const MASTER_ADDRESS: u8 = 0x11;
/// Largest data field of a frame (bytes).
pub const MAX_DATA: usize = 32;
/// Smallest frame: dest, src, ctrl and the two FCS bytes.
pub const MIN_FRAME: usize = 5;
/// Largest frame before stuffing: header (3), data, FCS (2).
pub const MAX_FRAME: usize = 3 + MAX_DATA + 2;
/// Largest frame on the wire: every byte stuffed, plus the two delimiters.
pub const MAX_ENCODED: usize = 2 * MAX_FRAME + 2;

/// `ctrl` bit 7: poll — the sender expects a reply (set on requests).
pub const CTRL_POLL: u8 = 0x80;
/// `ctrl` bit 6: reserved ("B" bit), sent as 0.
pub const CTRL_RESERVED: u8 = 0x40;
/// `ctrl` bit 5: ACK — set on a reply that accepts the request, clear on a NACK.
pub const CTRL_ACK: u8 = 0x20;
/// `ctrl` bits 4..0: the command code.
pub const CTRL_COMMAND_MASK: u8 = 0x1F;

/// Builds a `ctrl` byte. `command` is masked to 5 bits.
pub const fn ctrl_byte(poll: bool, ack: bool, command: u8) -> u8 {
    (if poll { CTRL_POLL } else { 0 })
        | (if ack { CTRL_ACK } else { 0 })
        | (command & CTRL_COMMAND_MASK)
}

/// Why a delimited chunk of bytes is not a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Fewer than [`MIN_FRAME`] bytes between two `END`s.
    #[error("frame too short ({len} bytes, at least {MIN_FRAME})")]
    TooShort {
        /// Bytes received.
        len: usize,
    },
    /// More than [`MAX_FRAME`] bytes before the `END`.
    #[error("frame longer than {MAX_FRAME} bytes")]
    TooLong,
    /// `ESC` followed by something other than `ESC_END`/`ESC_ESC` (`END` for a dangling `ESC`).
    #[error("bad SLIP escape (ESC followed by {byte:#04x})")]
    BadEscape {
        /// The byte after `ESC`.
        byte: u8,
    },
    /// The FCS does not match.
    #[error("CRC mismatch: computed {computed:#06x}, received {received:#06x}")]
    Crc {
        /// FCS of the received bytes.
        computed: u16,
        /// FCS carried by the frame.
        received: u16,
    },
    /// More than [`MAX_DATA`] bytes of data given to [`Frame::new`].
    #[error("data field of {len} bytes exceeds {MAX_DATA}")]
    DataTooLong {
        /// Bytes given.
        len: usize,
    },
}

/// One addressed frame (without its FCS, which [`Frame::encode`] adds and the decoder checks).
/// Fixed size, `Copy`, no allocation.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// Destination address.
    pub dest: u8,
    /// Source address.
    pub src: u8,
    /// Control byte: [`CTRL_POLL`] | [`CTRL_ACK`] | command ([`CTRL_COMMAND_MASK`]).
    pub ctrl: u8,
    data: [u8; MAX_DATA],
    len: u8,
}

impl Frame {
    /// A frame with the given fields; errors if `data` exceeds [`MAX_DATA`].
    pub fn new(dest: u8, src: u8, ctrl: u8, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > MAX_DATA {
            return Err(FrameError::DataTooLong { len: data.len() });
        }
        let mut d = [0u8; MAX_DATA];
        d[..data.len()].copy_from_slice(data);
        Ok(Self::from_parts(dest, src, ctrl, d, data.len()))
    }

    pub(crate) fn from_parts(
        dest: u8,
        src: u8,
        ctrl: u8,
        data: [u8; MAX_DATA],
        len: usize,
    ) -> Self {
        debug_assert!(len <= MAX_DATA);
        Self {
            dest,
            src,
            ctrl,
            data,
            len: len as u8,
        }
    }

    /// The data field.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// The poll bit.
    pub fn poll(&self) -> bool {
        self.ctrl & CTRL_POLL != 0
    }

    /// The ACK bit.
    pub fn ack(&self) -> bool {
        self.ctrl & CTRL_ACK != 0
    }

    /// The 5-bit command code.
    pub fn command(&self) -> u8 {
        self.ctrl & CTRL_COMMAND_MASK
    }

    /// SLIP-encoded bytes with the FCS ([`slip::encode`]).
    pub fn encode(&self) -> Encoded {
        slip::encode(self)
    }

    /// Writes `dest, src, ctrl, data…` into `out`; returns the length.
    fn write_body(&self, out: &mut [u8; MAX_FRAME]) -> usize {
        out[0] = self.dest;
        out[1] = self.src;
        out[2] = self.ctrl;
        let d = self.data();
        out[3..3 + d.len()].copy_from_slice(d);
        3 + d.len()
    }
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Frame {{ dest: {}, src: {}, ctrl: {:#04x}, data: {:02x?} }}",
            self.dest,
            self.src,
            self.ctrl,
            self.data()
        )
    }
}
