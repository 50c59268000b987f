//! SLIP framing (RFC 1055 byte stuffing) of addressed frames, and the streaming decoder.
//!
//! On the wire a frame is `END, stuffed(dest, src, ctrl, data…, fcs_lo, fcs_hi), END`: inside
//! the frame `END` (0xC0) is sent as `ESC ESC_END` (0xDB 0xDC) and `ESC` (0xDB) as
//! `ESC ESC_ESC` (0xDB 0xDD). The leading `END` flushes whatever line noise preceded the
//! frame: the receiver sees it as the end of a (bad) frame and starts afresh, which is how the
//! decoder resynchronises after garbage.

use super::crc::{crc_register, fcs, CRC_INIT, CRC_XOR_OUT};
use super::{Frame, FrameError, MAX_DATA, MAX_ENCODED, MAX_FRAME, MIN_FRAME};

/// Frame delimiter.
pub const END: u8 = 0xC0;
/// Escape byte.
pub const ESC: u8 = 0xDB;
/// `ESC ESC_END` stands for a data byte 0xC0.
pub const ESC_END: u8 = 0xDC;
/// `ESC ESC_ESC` stands for a data byte 0xDB.
pub const ESC_ESC: u8 = 0xDD;

/// A frame as bytes on the wire (fixed buffer, no allocation).
#[derive(Clone, Copy)]
pub struct Encoded {
    buf: [u8; MAX_ENCODED],
    len: usize,
}

impl Encoded {
    /// The bytes to send, delimiters included.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }

    /// The bytes, mutable (fault injection flips one of them).
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        &mut self.buf[..self.len]
    }

    fn push(&mut self, b: u8) {
        self.buf[self.len] = b;
        self.len += 1;
    }

    fn push_stuffed(&mut self, b: u8) {
        match b {
            END => {
                self.push(ESC);
                self.push(ESC_END);
            }
            ESC => {
                self.push(ESC);
                self.push(ESC_ESC);
            }
            _ => self.push(b),
        }
    }
}

impl std::fmt::Debug for Encoded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Encoded({:02x?})", self.as_bytes())
    }
}

/// SLIP-encodes `frame` with its FCS (module doc). At most [`MAX_ENCODED`] bytes.
pub fn encode(frame: &Frame) -> Encoded {
    let mut raw = [0u8; MAX_FRAME];
    let n = frame.write_body(&mut raw);
    let f = fcs(&raw[..n]);
    let mut out = Encoded {
        buf: [0; MAX_ENCODED],
        len: 0,
    };
    out.push(END);
    for &b in raw[..n].iter().chain(f.to_le_bytes().iter()) {
        out.push_stuffed(b);
    }
    out.push(END);
    out
}

/// Streaming SLIP decoder: feed bytes one at a time with [`Decoder::push`]; a complete frame
/// (or the reason a delimited chunk was rejected) comes out at each `END`.
///
/// Rules, which make it resynchronise after any garbage:
/// - `END` always ends the current chunk, whatever came before (even a dangling `ESC`);
///   an empty chunk (two `END`s in a row) yields nothing;
/// - after the first error in a chunk (bad escape, overlong) the rest of the chunk is
///   ignored and the error is reported at its `END`;
/// - a chunk shorter than [`MIN_FRAME`] or whose FCS does not match is rejected.
///
/// The decoder holds one fixed buffer of [`MAX_FRAME`] bytes and never allocates.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_FRAME],
    len: usize,
    escaped: bool,
    error: Option<FrameError>,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder (between frames).
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            escaped: false,
            error: None,
        }
    }

    /// Drops any partial frame.
    pub fn reset(&mut self) {
        self.len = 0;
        self.escaped = false;
        self.error = None;
    }

    /// True when bytes of an unfinished frame are buffered.
    pub fn in_frame(&self) -> bool {
        self.len > 0 || self.escaped || self.error.is_some()
    }

    /// Feeds one byte. Returns `Some` at the `END` of a non-empty chunk: the frame, or why the
    /// chunk was rejected.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, FrameError>> {
        if byte == END {
            let result = self.finish();
            self.reset();
            return result;
        }
        if self.error.is_some() {
            return None;
        }
        let data = if self.escaped {
            self.escaped = false;
            match byte {
                ESC_END => END,
                ESC_ESC => ESC,
                other => {
                    self.error = Some(FrameError::BadEscape { byte: other });
                    return None;
                }
            }
        } else if byte == ESC {
            self.escaped = true;
            return None;
        } else {
            byte
        };
        if self.len == MAX_FRAME {
            self.error = Some(FrameError::TooLong);
            return None;
        }
        self.buf[self.len] = data;
        self.len += 1;
        None
    }

    fn finish(&self) -> Option<Result<Frame, FrameError>> {
        if self.escaped {
            return Some(Err(FrameError::BadEscape { byte: END }));
        }
        if let Some(e) = self.error {
            return Some(Err(e));
        }
        let n = self.len;
        if n == 0 {
            return None;
        }
        if n < MIN_FRAME {
            return Some(Err(FrameError::TooShort { len: n }));
        }
        let body = &self.buf[..n - 2];
        let computed = crc_register(CRC_INIT, body) ^ CRC_XOR_OUT;
        let received = u16::from_le_bytes([self.buf[n - 2], self.buf[n - 1]]);
        if computed != received {
            return Some(Err(FrameError::Crc { computed, received }));
        }
        let mut data = [0u8; MAX_DATA];
        let dlen = body.len() - 3;
        data[..dlen].copy_from_slice(&body[3..]);
        Some(Ok(Frame::from_parts(body[0], body[1], body[2], data, dlen)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_all(bytes: &[u8]) -> Vec<Result<Frame, FrameError>> {
        let mut d = Decoder::new();
        bytes.iter().filter_map(|&b| d.push(b)).collect()
    }

    #[test]
    fn special_bytes_are_stuffed_as_rfc_1055_says() {
        // dest = END, src = ESC: both must appear escaped, never raw, between the delimiters.
        let f = Frame::new(END, ESC, 0x80, &[END, ESC, 0x00]).unwrap();
        let e = encode(&f);
        let b = e.as_bytes();
        assert_eq!(b[0], END);
        assert_eq!(*b.last().unwrap(), END);
        let inner = &b[1..b.len() - 1];
        assert!(!inner.contains(&END));
        assert_eq!(&inner[..4], &[ESC, ESC_END, ESC, ESC_ESC]);
        assert_eq!(decode_all(b), vec![Ok(f)]);
    }

    #[test]
    fn short_overlong_and_bad_escape_chunks_are_rejected() {
        assert_eq!(
            decode_all(&[END, 1, 2, 3, END]),
            vec![Err(FrameError::TooShort { len: 3 })]
        );
        let mut long = vec![END];
        long.extend(std::iter::repeat_n(0x55, MAX_FRAME + 1));
        long.push(END);
        assert_eq!(decode_all(&long), vec![Err(FrameError::TooLong)]);
        assert_eq!(
            decode_all(&[END, 1, ESC, 7, 3, 4, 5, 6, END]),
            vec![Err(FrameError::BadEscape { byte: 7 })]
        );
        assert_eq!(
            decode_all(&[END, 1, 2, 3, 4, ESC, END]),
            vec![Err(FrameError::BadEscape { byte: END })]
        );
        // Empty chunks between delimiters are line idle, not errors.
        assert!(decode_all(&[END, END, END]).is_empty());
    }
}
