//! Properties of the wheel protocol (`wheels::protocol`): round trips of arbitrary frames and
//! messages, detection of every single-byte corruption (exhaustive over positions and values
//! for a set of frames), resynchronisation after garbage.
//!
//! Truth: the frame layout and SLIP rules of `protocol/mod.rs` and `protocol/slip.rs`; a
//! round trip must give back exactly what was encoded.

use proptest::prelude::*;
use wheels::protocol::message::{
    Mode, NackReason, Reply, Request, SetPoint, StandardTelemetry, BLOCK_STANDARD,
};
use wheels::protocol::slip::{END, ESC};
use wheels::protocol::{ctrl_byte, Decoder, Frame, FrameError, MASTER_ADDRESS, MAX_DATA};

fn decode_all(bytes: &[u8]) -> Vec<Result<Frame, FrameError>> {
    let mut d = Decoder::new();
    bytes.iter().filter_map(|&b| d.push(b)).collect()
}

fn arb_frame() -> impl Strategy<Value = Frame> {
    (
        any::<u8>(),
        any::<u8>(),
        any::<u8>(),
        prop::collection::vec(any::<u8>(), 0..=MAX_DATA),
    )
        .prop_map(|(d, s, c, data)| Frame::new(d, s, c, &data).unwrap())
}

fn arb_mode() -> impl Strategy<Value = Mode> {
    prop_oneof![Just(Mode::Idle), Just(Mode::Torque), Just(Mode::Speed)]
}

fn arb_set_point() -> impl Strategy<Value = SetPoint> {
    (arb_mode(), any::<i32>(), 1..=u32::MAX, any::<u16>()).prop_map(
        |(mode, value, hold_us, seq)| SetPoint {
            mode,
            value,
            hold_us,
            seq,
        },
    )
}

fn arb_telemetry() -> impl Strategy<Value = StandardTelemetry> {
    (
        arb_mode(),
        any::<u8>(),
        any::<u16>(),
        any::<[i32; 4]>(),
        any::<i16>(),
        any::<u16>(),
    )
        .prop_map(
            |(mode, limit_flags, fault, v, temperature, seq)| StandardTelemetry {
                mode,
                limit_flags,
                fault,
                speed: v[0],
                momentum: v[1],
                motor_torque: v[2],
                friction: v[3],
                temperature,
                seq,
            },
        )
}

fn arb_request() -> impl Strategy<Value = Request> {
    prop_oneof![
        Just(Request::Ping),
        Just(Request::ClearFault),
        Just(Request::Telemetry {
            block: BLOCK_STANDARD
        }),
        arb_set_point().prop_map(Request::SetPoint),
    ]
}

fn arb_reply() -> impl Strategy<Value = Reply> {
    prop_oneof![
        any::<u8>().prop_map(|version| Reply::Ping { version }),
        Just(Reply::ClearFaultAck),
        any::<u16>().prop_map(|seq| Reply::SetPointAck { seq }),
        arb_telemetry().prop_map(Reply::Telemetry),
        (
            0u8..32,
            prop_oneof![
                Just(NackReason::UnknownCommand),
                Just(NackReason::BadLength),
                Just(NackReason::BadMode),
                Just(NackReason::UnknownBlock),
                Just(NackReason::BadHold),
                Just(NackReason::Other),
            ]
        )
            .prop_map(|(code, reason)| Reply::Nack { code, reason }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn any_frame_round_trips(f in arb_frame()) {
        let enc = f.encode();
        let b = enc.as_bytes();
        // Delimited, and no raw END inside.
        prop_assert_eq!(b[0], END);
        prop_assert_eq!(*b.last().unwrap(), END);
        prop_assert!(!b[1..b.len() - 1].contains(&END));
        prop_assert_eq!(decode_all(b), vec![Ok(f)]);
    }

    #[test]
    fn any_request_and_reply_round_trip(req in arb_request(), rep in arb_reply(), a in 1u8..32) {
        let got = decode_all(req.to_frame(a, MASTER_ADDRESS).encode().as_bytes());
        let f = got[0].unwrap();
        prop_assert_eq!((f.dest, f.src), (a, MASTER_ADDRESS));
        prop_assert_eq!(Request::from_frame(&f), Ok(req));
        let got = decode_all(rep.to_frame(MASTER_ADDRESS, a).encode().as_bytes());
        let f = got[0].unwrap();
        prop_assert_eq!(Reply::from_frame(&f), Ok(rep));
    }

    #[test]
    fn decoder_resynchronises_after_any_garbage(
        garbage in prop::collection::vec(any::<u8>(), 0..300),
        between in prop::collection::vec(any::<u8>(), 0..100),
        f1 in arb_frame(),
        f2 in arb_frame(),
    ) {
        // garbage, frame 1, garbage, frame 2: both frames come out, and they are the last
        // outputs at their own END (the leading END of each frame flushes the garbage).
        let mut stream = garbage.clone();
        let e1 = f1.encode();
        stream.extend_from_slice(e1.as_bytes());
        let n1 = stream.len();
        stream.extend_from_slice(&between);
        stream.extend_from_slice(f2.encode().as_bytes());
        let mut d = Decoder::new();
        let mut last = None;
        for (k, &b) in stream.iter().enumerate() {
            if let Some(r) = d.push(b) {
                last = Some(r);
            }
            if k + 1 == n1 {
                prop_assert_eq!(last, Some(Ok(f1)));
            }
        }
        prop_assert_eq!(last, Some(Ok(f2)));
    }
}

/// Every message of the protocol with typical and extreme values (including fields that need
/// escaping), to each wheel address: `(frame, is_request)`.
fn message_corpus() -> Vec<(Frame, bool)> {
    let mut v = Vec::new();
    for a in [1u8, 2, 3] {
        for req in [
            Request::Ping,
            Request::ClearFault,
            Request::Telemetry {
                block: BLOCK_STANDARD,
            },
            Request::SetPoint(SetPoint::torque(0.123_456_7, 0.1, 1)),
            Request::SetPoint(SetPoint::torque(-0.2, 1.0, 0xC0DB)),
            Request::SetPoint(SetPoint::speed(628.3, 0.1, 0xFFFF)),
            Request::SetPoint(SetPoint::idle(0.1, 0)),
        ] {
            v.push((req.to_frame(a, MASTER_ADDRESS), true));
        }
        let t = StandardTelemetry {
            mode: Mode::Torque,
            limit_flags: 0b1001,
            fault: 1,
            speed: -6_283_185,
            momentum: 99_999_999,
            motor_torque: 2_000_000,
            friction: -5_126,
            temperature: 2000,
            seq: 0xC0C0,
        };
        let escapes = StandardTelemetry {
            mode: Mode::Speed,
            limit_flags: 0xC0,
            fault: 0xDBC0,
            speed: i32::from_be_bytes([0xC0, 0xDB, 0xC0, 0xDB]),
            momentum: i32::from_be_bytes([0xDB; 4]),
            motor_torque: i32::from_be_bytes([0xC0; 4]),
            friction: -1,
            temperature: -1,
            seq: 0xDBDB,
        };
        for rep in [
            Reply::Ping { version: 1 },
            Reply::ClearFaultAck,
            Reply::SetPointAck { seq: 0xDBC0 },
            Reply::Telemetry(t),
            Reply::Telemetry(escapes),
            Reply::Telemetry(StandardTelemetry::default()),
            Reply::Nack {
                code: 0x08,
                reason: NackReason::BadHold,
            },
        ] {
            v.push((rep.to_frame(MASTER_ADDRESS, a), false));
        }
    }
    v
}

/// Arbitrary frames: all-special bytes, empty, and 40 pseudo-random frames (a fixed linear
/// congruential sequence, so the set is the same on every run).
fn raw_corpus() -> Vec<Frame> {
    let mut v = vec![
        Frame::new(END, ESC, END, &[END; MAX_DATA]).unwrap(),
        Frame::new(ESC, END, ESC, &[ESC, END, 0xDC, 0xDD, ESC, ESC, END]).unwrap(),
        Frame::new(0, 0, 0, &[]).unwrap(),
    ];
    let mut x: u64 = 0x1234_5678;
    let mut next = || {
        x = x
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (x >> 33) as u8
    };
    for _ in 0..40 {
        let n = usize::from(next()) % (MAX_DATA + 1);
        let data: Vec<u8> = (0..n).map(|_| next()).collect();
        v.push(Frame::new(next(), next(), next(), &data).unwrap());
    }
    v
}

/// Calls `check(position, value, decoder outputs)` for every single-byte corruption of the
/// encoding of `f` (delimiters included, all 255 other values), the corrupted bytes followed
/// by an END (the start of the next frame).
fn for_each_corruption(f: &Frame, mut check: impl FnMut(usize, u8, &[Result<Frame, FrameError>])) {
    let enc = f.encode();
    let good = enc.as_bytes();
    let mut buf = good.to_vec();
    buf.push(END);
    for p in 0..good.len() {
        for v in 0..=255u8 {
            if v == good[p] {
                continue;
            }
            buf[p] = v;
            check(p, v, &decode_all(&buf));
        }
        buf[p] = good[p];
    }
}

#[test]
fn every_single_byte_corruption_of_a_message_is_rejected_exhaustively() {
    // For every message of the corpus, every byte position of its encoding and every one of
    // the 255 other values, the receiver (SLIP decoder, FCS, then the message parser with its
    // fixed length per command) accepts nothing. Truth: enumeration.
    let (mut cases, mut by_crc, mut by_framing, mut by_parser, mut nothing) = (0u64, 0, 0, 0, 0);
    for (f, is_request) in message_corpus() {
        for_each_corruption(&f, |p, v, out| {
            cases += 1;
            if out.is_empty() {
                nothing += 1;
            }
            for r in out {
                match r {
                    Err(FrameError::Crc { .. }) => by_crc += 1,
                    Err(_) => by_framing += 1,
                    Ok(g) => {
                        let accepted = if is_request {
                            Request::from_frame(g).is_ok()
                        } else {
                            Reply::from_frame(g).is_ok()
                        };
                        assert!(!accepted, "byte {p} -> {v:#04x} of {f:?} accepted as {g:?}");
                        by_parser += 1;
                    }
                }
            }
        });
    }
    println!(
        "messages: {cases} corruptions; chunks rejected: {by_crc} by CRC, {by_framing} by framing, {by_parser} by the parser (length); {nothing} corruptions left no chunk"
    );
    assert!(cases > 50_000, "corpus too small: {cases}");
}

#[test]
fn a_corrupted_frame_that_passes_the_crc_always_has_another_length() {
    // Frame level, arbitrary frames: a corruption that keeps the frame length is an error
    // burst of at most 8 bits, which the 16-bit FCS always detects. Only corruptions that
    // change the length (a byte turned into END or ESC, an ESC turned into data) can pass the
    // FCS, with probability about 2^-16 each; the message layer then refuses them by their
    // length (previous test). Truth: enumeration; the count of FCS passes is reported.
    let (mut cases, mut fcs_passes) = (0u64, 0u64);
    for f in raw_corpus() {
        let n = 3 + f.data().len();
        for_each_corruption(&f, |p, v, out| {
            cases += 1;
            for g in out.iter().flatten() {
                fcs_passes += 1;
                assert_ne!(
                    3 + g.data().len(),
                    n,
                    "byte {p} -> {v:#04x} of {f:?} gave a same-length frame {g:?}"
                );
            }
        });
    }
    println!("raw frames: {cases} corruptions, {fcs_passes} chunks passed the FCS (all of another length)");
    assert!(cases > 100_000, "corpus too small: {cases}");
}

#[test]
fn ctrl_byte_layout() {
    // Poll bit 7, ACK bit 5, command bits 4..0 (protocol doc).
    assert_eq!(ctrl_byte(true, false, 0x08), 0x88);
    assert_eq!(ctrl_byte(false, true, 0x07), 0x27);
    assert_eq!(ctrl_byte(false, false, 0xFF), 0x1F);
}
