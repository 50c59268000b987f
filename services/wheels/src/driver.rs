//! [`SerialWheels`]: the hardware backend of the wheel service — three wheels on one serial
//! line (RS-485 through a USB adapter, or the `wheel-sim` pty), driven with
//! [`crate::protocol`], behind the same per-tick step as the emulator ([`WheelModel`]).
//!
//! # One tick (`step(dt_s, torque_request_b_nm)`)
//! For each wheel `i` (address `addresses[i]`, along body axis `i`), in order x, y, z:
//! 1. APP-COMMAND, torque mode: motor torque `u_i = −M_i` (crate doc, sign convention), hold
//!    time `dt_s`, sequence number `seq` (one per tick, the same for the three wheels);
//! 2. APP-TELEMETRY, standard block: speed, momentum, mean motor and friction torque over the
//!    hold, limit and fault bits, and the `seq` of the last set-point the wheel applied.
//!
//! Before the set-point of wheel `i`, when a scripted wheel fault of that wheel started or
//! ended (its friction factor, [`WheelModel::set_friction_scale`]; stuck or no reply,
//! [`WheelModel::inject_faults`]), one SIM-FAULT exchange per change
//! ([`crate::protocol::message::SimFault`]) tells the simulated wheel (it applies it from
//! that set-point on); an exchange without a reply is tried again at the next tick, a NACK (a
//! flight wheel, which has no fault injector) is counted ([`SerialStats::sim_faults_refused`])
//! and not repeated. The driver does not act out the fault itself: what it reports is what
//! the bus shows (a silent wheel's timeouts as [`FAULT_NO_REPLY`], a seized one's stall as
//! [`FAULT_STUCK`]).
//!
//! Each exchange waits `reply_timeout_s` for its reply and is retried up to `retries` times
//! (the set-point's `seq` makes the retry idempotent); replies that fail the CRC or the
//! framing are counted and ignored, as are replies that do not match the request (wrong
//! source, command or `seq`: e.g. a late reply to an earlier attempt). When the set-point got
//! no reply at all, the telemetry is asked once only (to learn whether the set-point landed
//! and only its ACK was lost). Worst case per wheel: `max(retries + 2, 2 retries + 1) ×
//! reply_timeout_s`, i.e. 30 ms with the defaults and 90 ms for the three wheels (a silent
//! bus); a healthy exchange costs one serial round trip.
//!
//! # Output, per wheel
//! | wheel answered | `torque_b_nm[i]` | speed, momentum | fault bits |
//! |---|---|---|---|
//! | telemetry with this tick's `seq` | `−(motor + friction)` from the telemetry | telemetry | wheel's over-speed → [`FAULT_OVERSPEED`], stall → [`FAULT_STUCK`] |
//! | telemetry with an older `seq` (set-point not taken) | 0 (the wheel did not run this tick's command) | telemetry | [`FAULT_NO_REPLY`] (+ [`FAULT_CRC`] if corrupted replies were seen) |
//! | nothing valid within the retries | 0 | last known | [`FAULT_NO_REPLY`] (+ [`FAULT_CRC`] if corrupted replies were seen) |
//! | device gone | 0 | last known | [`FAULT_DRIVER_OFFLINE`] |
//!
//! Zero torque is never reported for a wheel that did not confirm its set-point without one of
//! these flags. A corrupted reply that a retry recovered is counted
//! ([`SerialStats::crc_errors`]) but is no fault.
//!
//! **No momentum is lost.** A tick reported with 0 torque may still have moved the wheel (the
//! set-point arrived, only the replies were lost). On the wheel's next confirmed tick the
//! driver compares the momentum at the start of that tick's hold (`h − (motor + friction)·dt`
//! from the telemetry) with the momentum after the last confirmed tick; a difference above
//! [`CATCH_UP_MIN_NMS`] is added to this tick's body torque (`−Δh/dt`) and counted in
//! [`SerialStats::catch_ups`]: the plant receives the missed impulse one tick late instead of
//! never, and the body-plus-wheel angular momentum stays consistent.
//!
//! # Device loss and reconnection
//! A hang-up of the tty ([`crate::serial`], "Device loss") closes the port; every later tick
//! first tries to reopen the same path (at most once per `reconnect_interval_s`) and, until it
//! succeeds, returns at once with [`FAULT_DRIVER_OFFLINE`]. A successful reopen is counted in
//! [`SerialStats::reconnects`]. Give the driver a stable path (`/dev/serial/by-id/…` for a USB
//! adapter, the `--link` of `wheel-sim`): a re-plugged adapter may come back as another
//! `/dev/ttyUSBn`.
//!
//! # Cost
//! [`SerialWheels::step`] allocates nothing and logs nothing (fixed buffers, pre-sized
//! histograms; reopening uses a path prepared at construction). It reads the monotonic clock
//! through `timing` for timeouts and the latency histograms.

use std::ffi::CString;
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;
use ipc_types::range::{InvalidValue, Range, Value};
use serde::{Deserialize, Serialize};
use timing::{Clock, MetricSummary, MonotonicClock};

use crate::protocol::message::{
    friction_scale_units, Reply, Request, SetPoint, SimFault, BLOCK_STANDARD, FRICTION_SCALE_UNITS,
    WHEEL_FAULT_OVERSPEED, WHEEL_FAULT_STALL,
};
use crate::protocol::{Decoder, Frame, FrameError, MASTER_ADDRESS};
use crate::serial::{path_cstring, termios_speed, SerialError, SerialPort};
use crate::{
    WheelModel, WheelOutput, WheelsError, FAULT_CRC, FAULT_DRIVER_OFFLINE, FAULT_INVALID_COMMAND,
    FAULT_INVALID_STEP, FAULT_NO_REPLY, FAULT_OVERSPEED, FAULT_STUCK, LIMIT_CLIP, LIMIT_POWER,
    LIMIT_SPEED, N_WHEELS,
};

/// \[N m s\] smallest unreported wheel-momentum change that is caught up after a flagged tick
/// (two LSBs of the telemetry's momentum, so rounding noise is never injected as torque).
pub const CATCH_UP_MIN_NMS: f64 = 2.0 / crate::protocol::message::MOMENTUM_UNITS_PER_NMS;

/// Receive buffer (bytes per `read`).
const RX_BUF: usize = 256;
/// \[ns\] largest latency recorded as is (10 s); larger values are clamped and counted.
const HIST_HIGH_NS: u64 = 10_000_000_000;
/// HdrHistogram significant digits (0.1 % value resolution).
const HIST_DIGITS: u8 = 3;

/// Settings of the serial backend (`[wheels.serial]`-style TOML; the device path and baud rate
/// are given to [`SerialWheels::open`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SerialConfig {
    /// Bus addresses of the wheels along body x, y, z, each in [0, 255], all different and
    /// different from `master_address`. Default `[1, 2, 3]`.
    pub addresses: [u8; N_WHEELS],
    /// Address of this driver on the bus, in [0, 255]. Default 0x11 ([`MASTER_ADDRESS`]).
    pub master_address: u8,
    /// \[s\] reply timeout of one attempt, in (0, 10]. Default 0.01 (twice the ~5 ms reply time of
    /// NSP-style wheels, `docs/plant-models.md`).
    pub reply_timeout_s: f64,
    /// Retries of an exchange after the first attempt, in [0, 10]. Default 1.
    pub retries: u32,
    /// \[s\] shortest interval between two attempts to reopen a lost device, in [0, 60].
    /// Default 0.05.
    pub reconnect_interval_s: f64,
    /// \[tick\] most ticks of a run the driver may spend with the device gone (counted over
    /// the whole run, [`SerialStats::offline_ticks`]), in [0, 1e9]. One more ends the run as a
    /// fault naming the bus ([`BusFault`]); a run that lost the bus for fewer ticks finishes
    /// with a degraded verdict. Default 0: any tick without the bus is a fault. Written only
    /// when not 0, so scenarios that do not set it serialise (and hash) as before.
    #[serde(skip_serializing_if = "is_zero")]
    pub max_offline_ticks: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

impl Default for SerialConfig {
    fn default() -> Self {
        Self {
            addresses: [1, 2, 3],
            master_address: MASTER_ADDRESS,
            reply_timeout_s: 0.01,
            retries: 1,
            reconnect_interval_s: 0.05,
            max_offline_ticks: 0,
        }
    }
}

impl SerialConfig {
    /// Checks every value against the range of its field doc (keys `serial.*`).
    pub fn validate(&self) -> Result<(), WheelsError> {
        Ok(self.check_ranges().map_err(|e| e.within("serial"))?)
    }

    fn check_ranges(&self) -> Result<(), InvalidValue> {
        Range::open_closed(0.0, 10.0)
            .unit("s")
            .check("reply_timeout_s", self.reply_timeout_s)?;
        Range::closed(0.0, 10.0).check_int("retries", self.retries)?;
        Range::closed(0.0, 60.0)
            .unit("s")
            .check("reconnect_interval_s", self.reconnect_interval_s)?;
        Range::closed(0.0, 1e9)
            .unit("tick")
            .check_int("max_offline_ticks", self.max_offline_ticks)?;
        let a = self.addresses;
        for i in 0..N_WHEELS {
            if a[..i].contains(&a[i]) || a[i] == self.master_address {
                return Err(InvalidValue::relation(
                    "addresses",
                    Value::Int(a[i].into()),
                    "different from the other wheels' addresses and from master_address",
                )
                .at(i));
            }
        }
        Ok(())
    }
}

/// The bus was gone for more ticks than `[wheels.serial] max_offline_ticks` allows
/// ([`SerialWheels::bus_fault`]): the run cannot go on as a test of the wheels.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "serial bus {} offline for {offline_ticks} ticks, more than [wheels.serial] max_offline_ticks = {max_offline_ticks}",
    device.display()
)]
pub struct BusFault {
    /// The device of the bus.
    pub device: PathBuf,
    /// \[tick\] ticks of the run without the device so far.
    pub offline_ticks: u64,
    /// \[tick\] the tolerance.
    pub max_offline_ticks: u64,
}

/// Errors of [`SerialWheels::open`].
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] WheelsError),
    /// The serial device could not be opened or configured.
    #[error(transparent)]
    Serial(#[from] SerialError),
    /// The latency histograms could not be created.
    #[error("serial wheels: histogram: {0}")]
    Histogram(#[from] hdrhistogram::CreationError),
    /// The monotonic clock is unavailable.
    #[error("serial wheels: {0}")]
    Clock(#[from] timing::TimingError),
}

/// Counters and latency percentiles of the serial backend ([`SerialWheels::stats`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SerialStats {
    /// Ticks stepped.
    pub ticks: u64,
    /// Request frames sent (attempts, retries included).
    pub exchanges: u64,
    /// Valid, matching replies received (NACKs included).
    pub replies: u64,
    /// Attempts that got no valid matching reply in time.
    pub timeouts: u64,
    /// Attempts after the first one of an exchange.
    pub retries: u64,
    /// Received chunks rejected by the CRC.
    pub crc_errors: u64,
    /// Received chunks rejected by the framing (too short, too long, bad escape).
    pub framing_errors: u64,
    /// Valid frames that did not answer the current request (wrong source, command, `seq`).
    pub unexpected_frames: u64,
    /// NACK replies.
    pub nacks: u64,
    /// Times the device was lost (hang-up).
    pub disconnects: u64,
    /// Attempts to reopen a lost device.
    pub reconnect_attempts: u64,
    /// Successful reopenings.
    pub reconnects: u64,
    /// Ticks with at least one wheel fault flagged by the driver (no reply, CRC, offline).
    pub faulted_ticks: u64,
    /// Ticks during which the device was gone.
    pub offline_ticks: u64,
    /// Confirmed ticks that carried the impulse of earlier unconfirmed ticks (module doc).
    pub catch_ups: u64,
    /// SIM-FAULT changes (friction, stuck, no reply) the wheels acknowledged (module doc).
    #[serde(default)]
    pub sim_faults: u64,
    /// SIM-FAULT changes a wheel refused (NACK: no fault injector).
    #[serde(default)]
    pub sim_faults_refused: u64,
    /// \[µs\] serial round trip of one successful exchange (request written → reply decoded).
    pub round_trip_us: MetricSummary,
    /// \[µs\] duration of a whole `step` (all exchanges of the three wheels).
    pub tick_us: MetricSummary,
}

/// Which kinds of fault a `WheelOutput::fault_bits` carries (for mapping onto the wire's
/// `wheel_fault` bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultSummary {
    /// Any [`FAULT_OVERSPEED`] bit.
    pub over_speed: bool,
    /// Any [`FAULT_NO_REPLY`] bit.
    pub no_reply: bool,
    /// Any [`FAULT_CRC`] bit.
    pub crc: bool,
    /// Any [`FAULT_STUCK`] bit.
    pub stuck: bool,
    /// [`FAULT_DRIVER_OFFLINE`].
    pub driver_offline: bool,
}

impl FaultSummary {
    /// Summarises `fault_bits`.
    pub fn of(fault_bits: u32) -> Self {
        let any = |bits: [u32; N_WHEELS]| bits.iter().any(|&b| fault_bits & b != 0);
        Self {
            over_speed: any(FAULT_OVERSPEED),
            no_reply: any(FAULT_NO_REPLY),
            crc: any(FAULT_CRC),
            stuck: any(FAULT_STUCK),
            driver_offline: fault_bits & FAULT_DRIVER_OFFLINE != 0,
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Counters {
    ticks: u64,
    exchanges: u64,
    replies: u64,
    timeouts: u64,
    retries: u64,
    crc_errors: u64,
    framing_errors: u64,
    unexpected_frames: u64,
    nacks: u64,
    disconnects: u64,
    reconnect_attempts: u64,
    reconnects: u64,
    faulted_ticks: u64,
    offline_ticks: u64,
    catch_ups: u64,
    sim_faults: u64,
    sim_faults_refused: u64,
}

/// How an exchange ended.
#[derive(Debug, Clone, Copy)]
enum Outcome {
    /// A valid, matching reply (not a NACK).
    Reply(Reply),
    /// A NACK.
    Nack,
    /// Nothing valid within the attempts; `corrupt`: at least one chunk failed CRC/framing.
    NoReply { corrupt: bool },
    /// The device is gone.
    Offline,
}

/// A pre-sized histogram and its clamp count.
#[derive(Debug, Clone)]
struct Latency {
    h: Histogram<u64>,
    clamped: u64,
}

impl Latency {
    fn new() -> Result<Self, hdrhistogram::CreationError> {
        Ok(Self {
            h: Histogram::new_with_bounds(1, HIST_HIGH_NS, HIST_DIGITS)?,
            clamped: 0,
        })
    }

    fn record(&mut self, ns: u64) {
        let v = if ns > HIST_HIGH_NS {
            self.clamped += 1;
            HIST_HIGH_NS
        } else {
            ns.max(1)
        };
        self.h.saturating_record(v);
    }

    fn summary(&self) -> MetricSummary {
        MetricSummary::from_histogram(&self.h, self.clamped)
    }
}

/// Is `f` the reply to `req` from `addr`? Returns the parsed reply.
fn matching_reply(f: &Frame, master: u8, addr: u8, req: &Request) -> Option<Reply> {
    if f.poll() || f.dest != master || f.src != addr {
        return None;
    }
    let r = Reply::from_frame(f).ok()?;
    if r.code() != req.command().code() {
        return None;
    }
    match (req, &r) {
        (Request::SetPoint(sp), Reply::SetPointAck { seq }) if *seq != sp.seq => None,
        (Request::SimFault(a), Reply::SimFaultAck(b)) if a != b => None,
        _ => Some(r),
    }
}

/// The faults of one wheel's fault injector (SIM-FAULT): what the wheel has been told, or
/// what the run wants it to have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Injected {
    /// Friction factor in SIM-FAULT units ([`FRICTION_SCALE_UNITS`] = 1).
    friction: u32,
    stuck: bool,
    no_reply: bool,
}

impl Injected {
    const NONE: Self = Self {
        friction: FRICTION_SCALE_UNITS as u32,
        stuck: false,
        no_reply: false,
    };

    /// The SIM-FAULTs that take these faults to `want`, in the order friction, stuck, no
    /// reply (`None` where that kind is already as wanted).
    fn changes_to(self, want: Self) -> [Option<SimFault>; 3] {
        [
            (self.friction != want.friction).then_some(SimFault::Friction(want.friction)),
            (self.stuck != want.stuck).then_some(SimFault::Stuck(want.stuck)),
            (self.no_reply != want.no_reply).then_some(SimFault::NoReply(want.no_reply)),
        ]
    }

    /// These faults once the wheel took `fault`.
    fn apply(&mut self, fault: SimFault) {
        match fault {
            SimFault::Friction(k) => self.friction = k,
            SimFault::Stuck(on) => self.stuck = on,
            SimFault::NoReply(on) => self.no_reply = on,
        }
    }
}

/// Three wheels behind a serial line (module doc).
pub struct SerialWheels {
    path: PathBuf,
    cpath: CString,
    speed: libc::speed_t,
    baud: u32,
    cfg: SerialConfig,
    timeout_ns: u64,
    reconnect_ns: u64,
    port: Option<SerialPort>,
    decoder: Decoder,
    rx: [u8; RX_BUF],
    rx_pos: usize,
    rx_len: usize,
    clock: MonotonicClock,
    seq: u16,
    last_speed_rad_s: [f64; N_WHEELS],
    last_momentum_nms: [f64; N_WHEELS],
    /// Momentum after the last tick whose torque was reported, per wheel.
    confirmed_momentum_nms: [Option<f64>; N_WHEELS],
    /// A tick was reported unconfirmed (0 torque) since then.
    unconfirmed: [bool; N_WHEELS],
    /// Per wheel, the injected faults the wheel has, and the ones wanted.
    injected: [Injected; N_WHEELS],
    injected_want: [Injected; N_WHEELS],
    last_reconnect_try_ns: u64,
    c: Counters,
    round_trip: Latency,
    tick: Latency,
}

impl std::fmt::Debug for SerialWheels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialWheels")
            .field("path", &self.path)
            .field("baud", &self.baud)
            .field("online", &self.port.is_some())
            .field("config", &self.cfg)
            .finish_non_exhaustive()
    }
}

impl SerialWheels {
    /// Opens the serial device `path` at `baud` (raw tty, [`crate::serial`]) for the wheels of
    /// `config`. Fails if the configuration is invalid or the device cannot be opened now;
    /// later losses are handled by reconnecting (module doc). Sends nothing.
    pub fn open(
        path: impl AsRef<Path>,
        baud: u32,
        config: SerialConfig,
    ) -> Result<Self, DriverError> {
        config.validate()?;
        let path = path.as_ref().to_path_buf();
        let port = SerialPort::open(&path, baud)?;
        Ok(Self {
            cpath: path_cstring(&path)?,
            speed: termios_speed(baud)?,
            path,
            baud,
            timeout_ns: (config.reply_timeout_s * 1e9).round() as u64,
            reconnect_ns: (config.reconnect_interval_s * 1e9).round() as u64,
            cfg: config,
            port: Some(port),
            decoder: Decoder::new(),
            rx: [0; RX_BUF],
            rx_pos: 0,
            rx_len: 0,
            clock: MonotonicClock::new()?,
            seq: 0,
            last_speed_rad_s: [0.0; N_WHEELS],
            last_momentum_nms: [0.0; N_WHEELS],
            confirmed_momentum_nms: [None; N_WHEELS],
            unconfirmed: [false; N_WHEELS],
            injected: [Injected::NONE; N_WHEELS],
            injected_want: [Injected::NONE; N_WHEELS],
            last_reconnect_try_ns: 0,
            c: Counters::default(),
            round_trip: Latency::new()?,
            tick: Latency::new()?,
        })
    }

    /// The device path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// True while the device is open.
    pub fn is_online(&self) -> bool {
        self.port.is_some()
    }

    /// The configuration in use.
    pub fn config(&self) -> &SerialConfig {
        &self.cfg
    }

    /// The bus fault, once the device has been gone for more ticks of the run than
    /// `max_offline_ticks` (the one rule of that tolerance); `None` before. Allocates only
    /// when it returns a fault.
    pub fn bus_fault(&self) -> Option<BusFault> {
        (self.c.offline_ticks > self.cfg.max_offline_ticks).then(|| BusFault {
            device: self.path.clone(),
            offline_ticks: self.c.offline_ticks,
            max_offline_ticks: self.cfg.max_offline_ticks,
        })
    }

    /// Counters and latency percentiles so far (allocates the summary; not per tick).
    pub fn stats(&self) -> SerialStats {
        let c = &self.c;
        SerialStats {
            ticks: c.ticks,
            exchanges: c.exchanges,
            replies: c.replies,
            timeouts: c.timeouts,
            retries: c.retries,
            crc_errors: c.crc_errors,
            framing_errors: c.framing_errors,
            unexpected_frames: c.unexpected_frames,
            nacks: c.nacks,
            disconnects: c.disconnects,
            reconnect_attempts: c.reconnect_attempts,
            reconnects: c.reconnects,
            faulted_ticks: c.faulted_ticks,
            offline_ticks: c.offline_ticks,
            catch_ups: c.catch_ups,
            sim_faults: c.sim_faults,
            sim_faults_refused: c.sim_faults_refused,
            round_trip_us: self.round_trip.summary(),
            tick_us: self.tick.summary(),
        }
    }

    /// The round-trip histogram (ns), e.g. for an HdrHistogram log.
    pub fn round_trip_histogram_ns(&self) -> &Histogram<u64> {
        &self.round_trip.h
    }

    /// PINGs wheel `i` (0..3); returns its protocol version, or `None` if it did not answer.
    pub fn ping(&mut self, i: usize) -> Option<u8> {
        if self.port.is_none() {
            self.try_reconnect(self.clock.now_ns());
        }
        match self.exchange(i, &Request::Ping, self.cfg.retries + 1) {
            Outcome::Reply(Reply::Ping { version }) => Some(version),
            _ => None,
        }
    }

    fn drop_port(&mut self) {
        self.port = None;
        self.c.disconnects += 1;
        self.decoder.reset();
        self.rx_pos = 0;
        self.rx_len = 0;
        self.last_reconnect_try_ns = self.clock.now_ns();
    }

    fn try_reconnect(&mut self, now_ns: u64) {
        if self.port.is_some()
            || now_ns.saturating_sub(self.last_reconnect_try_ns) < self.reconnect_ns
        {
            return;
        }
        self.last_reconnect_try_ns = now_ns;
        self.c.reconnect_attempts += 1;
        if let Ok(p) = SerialPort::open_cstr(&self.cpath, self.speed) {
            self.port = Some(p);
            self.c.reconnects += 1;
            self.decoder.reset();
            self.rx_pos = 0;
            self.rx_len = 0;
        }
    }

    /// One request to wheel `i` with up to `attempts` attempts (module doc).
    fn exchange(&mut self, i: usize, req: &Request, attempts: u32) -> Outcome {
        let addr = self.cfg.addresses[i];
        let master = self.cfg.master_address;
        let enc = req.to_frame(addr, master).encode();
        let mut corrupt = false;
        for attempt in 0..attempts {
            if attempt > 0 {
                self.c.retries += 1;
            }
            let Some(port) = self.port.as_mut() else {
                return Outcome::Offline;
            };
            self.c.exchanges += 1;
            let t0 = self.clock.now_ns();
            match port.write_all(enc.as_bytes(), self.timeout_ns) {
                Ok(()) => {}
                Err(SerialError::Disconnected { .. }) => {
                    self.drop_port();
                    return Outcome::Offline;
                }
                Err(_) => {
                    self.c.timeouts += 1;
                    continue;
                }
            }
            let deadline = t0.saturating_add(self.timeout_ns);
            loop {
                while self.rx_pos < self.rx_len {
                    let b = self.rx[self.rx_pos];
                    self.rx_pos += 1;
                    match self.decoder.push(b) {
                        None => {}
                        Some(Err(FrameError::Crc { .. })) => {
                            self.c.crc_errors += 1;
                            corrupt = true;
                        }
                        Some(Err(_)) => {
                            self.c.framing_errors += 1;
                            corrupt = true;
                        }
                        Some(Ok(f)) => match matching_reply(&f, master, addr, req) {
                            Some(r) => {
                                self.round_trip
                                    .record(self.clock.now_ns().saturating_sub(t0));
                                self.c.replies += 1;
                                if matches!(r, Reply::Nack { .. }) {
                                    self.c.nacks += 1;
                                    return Outcome::Nack;
                                }
                                return Outcome::Reply(r);
                            }
                            None => self.c.unexpected_frames += 1,
                        },
                    }
                }
                let now = self.clock.now_ns();
                if now >= deadline {
                    self.c.timeouts += 1;
                    break;
                }
                let Some(port) = self.port.as_mut() else {
                    return Outcome::Offline;
                };
                match port.read_timeout(&mut self.rx, deadline - now) {
                    Ok(n) => {
                        self.rx_pos = 0;
                        self.rx_len = n;
                    }
                    Err(SerialError::Disconnected { .. }) => {
                        self.drop_port();
                        return Outcome::Offline;
                    }
                    Err(_) => {
                        self.c.timeouts += 1;
                        break;
                    }
                }
            }
        }
        Outcome::NoReply { corrupt }
    }

    /// Clears latched faults in every wheel (CLEAR-FAULT); returns which wheels acknowledged.
    pub fn clear_wheel_faults(&mut self) -> [bool; N_WHEELS] {
        let mut ok = [false; N_WHEELS];
        for (i, k) in ok.iter_mut().enumerate() {
            *k = matches!(
                self.exchange(i, &Request::ClearFault, self.cfg.retries + 1),
                Outcome::Reply(Reply::ClearFaultAck)
            );
        }
        ok
    }

    /// The SIM-FAULT exchanges of wheel `i` whose wanted state differs from the wheel's
    /// (module doc). `Err` when the device is gone.
    fn send_sim_faults(&mut self, i: usize, attempts: u32) -> Result<(), ()> {
        for fault in self.injected[i]
            .changes_to(self.injected_want[i])
            .into_iter()
            .flatten()
        {
            let took = match self.exchange(i, &Request::SimFault(fault), attempts) {
                Outcome::Offline => return Err(()),
                Outcome::Reply(_) => {
                    self.c.sim_faults += 1;
                    true
                }
                Outcome::Nack => {
                    self.c.sim_faults_refused += 1;
                    true
                }
                Outcome::NoReply { .. } => false, // again at the next tick
            };
            if took {
                self.injected[i].apply(fault);
            }
        }
        Ok(())
    }

    /// The body torque to report for a confirmed tick of wheel `i`: the telemetry's, plus the
    /// catch-up of an impulse left unreported by earlier flagged ticks (module doc).
    fn confirm(&mut self, i: usize, dt_s: f64, torque_b_nm: f64, h_end_nms: f64) -> f64 {
        let mut torque = torque_b_nm;
        if self.unconfirmed[i] {
            if let Some(h_conf) = self.confirmed_momentum_nms[i] {
                // −ḣ = M on the body, so the hold started at h_end + M·dt.
                let missed = h_end_nms + torque_b_nm * dt_s - h_conf;
                if missed.abs() > CATCH_UP_MIN_NMS {
                    torque -= missed / dt_s;
                    self.c.catch_ups += 1;
                }
            }
        }
        self.unconfirmed[i] = false;
        self.confirmed_momentum_nms[i] = Some(h_end_nms);
        torque
    }

    /// One tick: set-point and telemetry of each wheel (module doc). Allocation-free.
    pub fn step(&mut self, dt_s: f64, torque_request_b_nm: [f64; N_WHEELS]) -> WheelOutput {
        let t_start = self.clock.now_ns();
        self.c.ticks += 1;
        self.seq = self.seq.wrapping_add(1);
        let seq = self.seq;
        let mut out = WheelOutput {
            wheel_speed_rad_s: self.last_speed_rad_s,
            wheel_momentum_nms: self.last_momentum_nms,
            ..WheelOutput::default()
        };
        self.try_reconnect(t_start);
        let mut confirmed = [false; N_WHEELS];
        if !(dt_s.is_finite() && dt_s > 0.0) {
            out.fault_bits |= FAULT_INVALID_STEP;
        } else if self.port.is_some() {
            let full = self.cfg.retries + 1;
            for i in 0..N_WHEELS {
                let mut m = torque_request_b_nm[i];
                if !m.is_finite() {
                    out.fault_bits |= FAULT_INVALID_COMMAND;
                    m = 0.0;
                }
                if self.send_sim_faults(i, full).is_err() {
                    break;
                }
                let sp = SetPoint::torque(-m, dt_s, seq);
                let set = self.exchange(i, &Request::SetPoint(sp), full);
                let mut corrupt = matches!(set, Outcome::NoReply { corrupt: true });
                if matches!(set, Outcome::Offline) {
                    break;
                }
                let tel_attempts = if matches!(set, Outcome::NoReply { .. }) {
                    1
                } else {
                    full
                };
                let tel = self.exchange(
                    i,
                    &Request::Telemetry {
                        block: BLOCK_STANDARD,
                    },
                    tel_attempts,
                );
                match tel {
                    Outcome::Offline => break,
                    Outcome::Reply(Reply::Telemetry(t)) => {
                        self.last_speed_rad_s[i] = t.speed_rad_s();
                        self.last_momentum_nms[i] = t.momentum_nms();
                        out.wheel_speed_rad_s[i] = self.last_speed_rad_s[i];
                        out.wheel_momentum_nms[i] = self.last_momentum_nms[i];
                        if t.fault & WHEEL_FAULT_OVERSPEED != 0 {
                            out.fault_bits |= FAULT_OVERSPEED[i];
                        }
                        if t.fault & WHEEL_FAULT_STALL != 0 {
                            out.fault_bits |= FAULT_STUCK[i];
                        }
                        if t.seq == seq {
                            confirmed[i] = true;
                            out.torque_b_nm[i] =
                                self.confirm(i, dt_s, t.body_torque_nm(), t.momentum_nms());
                            out.motor_torque_nm[i] = t.motor_torque_nm();
                            out.friction_nm[i] = t.friction_nm();
                            out.limit_flags[i] = t.limit_flags;
                            if t.limit_flags & (LIMIT_CLIP | LIMIT_POWER | LIMIT_SPEED) != 0 {
                                out.saturated_mask |= 1 << i;
                            }
                        } else {
                            out.fault_bits |= FAULT_NO_REPLY[i];
                        }
                    }
                    Outcome::NoReply { corrupt: c } => {
                        corrupt |= c;
                        out.fault_bits |= FAULT_NO_REPLY[i];
                    }
                    Outcome::Nack | Outcome::Reply(_) => out.fault_bits |= FAULT_NO_REPLY[i],
                }
                if corrupt && out.fault_bits & FAULT_NO_REPLY[i] != 0 {
                    out.fault_bits |= FAULT_CRC[i];
                }
            }
        }
        if self.port.is_none() {
            out.fault_bits |= FAULT_DRIVER_OFFLINE;
            self.c.offline_ticks += 1;
        }
        for (u, c) in self.unconfirmed.iter_mut().zip(confirmed) {
            *u |= !c;
        }
        let driver_faults = FaultSummary::of(out.fault_bits);
        if driver_faults.no_reply || driver_faults.crc || driver_faults.driver_offline {
            self.c.faulted_ticks += 1;
        }
        self.tick
            .record(self.clock.now_ns().saturating_sub(t_start));
        out
    }
}

impl WheelModel for SerialWheels {
    fn step(&mut self, dt_s: f64, torque_request_b_nm: [f64; N_WHEELS]) -> WheelOutput {
        SerialWheels::step(self, dt_s, torque_request_b_nm)
    }

    /// Sends CLEAR-FAULT to every wheel.
    fn clear_faults(&mut self) {
        let _ = self.clear_wheel_faults();
    }

    /// Hardware cannot be put back to an initial state: this only clears the wheels' latched
    /// faults (CLEAR-FAULT). Speeds stay what they are.
    fn reset(&mut self) {
        let _ = self.clear_wheel_faults();
    }

    /// Last known wheel momenta (N m s, body axes).
    fn wheel_momentum_nms(&self) -> [f64; N_WHEELS] {
        self.last_momentum_nms
    }

    /// The factors go to the wheels (SIM-FAULT friction, to 1e-6) before their next
    /// set-points (module doc). Non-finite or negative factors are ignored (the scenario
    /// refuses them at load).
    fn set_friction_scale(&mut self, scale: [f64; N_WHEELS]) {
        for (w, k) in self.injected_want.iter_mut().zip(scale) {
            if k.is_finite() && k >= 0.0 {
                w.friction = friction_scale_units(k);
            }
        }
    }

    /// The faults go to the wheels' fault injector (SIM-FAULT stuck and no reply) before
    /// their next set-points (module doc).
    fn inject_faults(&mut self, stuck: [bool; N_WHEELS], no_reply: [bool; N_WHEELS]) -> bool {
        for (i, w) in self.injected_want.iter_mut().enumerate() {
            w.stuck = stuck[i];
            w.no_reply = no_reply[i];
        }
        true
    }

    fn serial_stats(&self) -> Option<SerialStats> {
        Some(self.stats())
    }

    fn bus_fault(&self) -> Option<BusFault> {
        SerialWheels::bus_fault(self)
    }
}
