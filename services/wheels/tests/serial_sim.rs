//! The serial backend against the pty wheel simulator, end to end: `SerialWheels` talks to
//! `wheel-sim --pty` over a real tty and is compared with the in-process `RealisticWheels`.
//!
//! Truth: the in-process model fed the same requests as the wire carries them (rounded to
//! 1e-7 N m) gives the simulator's results bit for bit, so the driver's outputs may differ
//! from it only by the telemetry's fixed-point rounding (half an LSB per field, named below).
//! Each test has a watchdog against deadlocks; none asserts a maximum runtime.

mod common;

use common::{request, wire_request, Sim, Watchdog};
use wheels::driver::{FaultSummary, SerialConfig, SerialWheels};
use wheels::protocol::message::{
    MOMENTUM_UNITS_PER_NMS, SPEED_UNITS_PER_RAD_S, TORQUE_UNITS_PER_NM,
};
use wheels::{
    RealisticConfig, RealisticWheels, WheelModel, WheelOutput, FAULT_DRIVER_OFFLINE,
    FAULT_NO_REPLY, FAULT_STUCK,
};

/// [s] control period of the tests (10 Hz).
const DT_S: f64 = 0.1;
/// Baud rate given to the pty (ignored by a pty, checked by termios).
const BAUD: u32 = 460_800;
/// Float slack on top of the fixed-point rounding bounds (sums of a few f64 roundings of
/// values below 1e3).
const FLOAT_SLACK: f64 = 1e-9;
/// [N m] body torque: `−(motor + friction)`, each rounded to half an LSB of 1e-7 N m.
const TORQUE_TOL_NM: f64 = 1.0 / TORQUE_UNITS_PER_NM + FLOAT_SLACK;
/// [N m] motor or friction torque: half an LSB.
const HALF_TORQUE_LSB_NM: f64 = 0.5 / TORQUE_UNITS_PER_NM + FLOAT_SLACK;
/// [N m] body torque of a tick that catches up earlier flagged ticks: the momentum difference
/// of two values rounded to 1e-6 N m s over `DT_S`, plus the torque rounding, twice.
const CATCH_UP_TOL_NM: f64 = 1.0 / MOMENTUM_UNITS_PER_NMS / DT_S + 2.0 * TORQUE_TOL_NM;
/// [rad/s] speed: half an LSB of 1e-4 rad/s.
const SPEED_TOL_RAD_S: f64 = 0.5 / SPEED_UNITS_PER_RAD_S + FLOAT_SLACK;
/// [N m s] momentum: half an LSB of 1e-6 N m s.
const MOMENTUM_TOL_NMS: f64 = 0.5 / MOMENTUM_UNITS_PER_NMS + FLOAT_SLACK;

/// Driver settings of the correctness tests: a reply timeout far above any scheduling delay
/// of a loaded machine (a guard against a hang, not a timing requirement), so a late reply
/// never turns into a fault and the comparison covers every tick.
fn patient() -> SerialConfig {
    SerialConfig {
        reply_timeout_s: 1.0,
        retries: 3,
        ..SerialConfig::default()
    }
}

fn open(sim: &Sim, cfg: SerialConfig) -> SerialWheels {
    SerialWheels::open(sim.device(), BAUD, cfg).expect("open the pty slave")
}

fn reference() -> RealisticWheels {
    RealisticWheels::new(RealisticConfig::default()).unwrap()
}

/// Checks wheel `i` of a driver output against the reference output, to the telemetry's
/// rounding.
fn assert_wheel_matches(k: u64, i: usize, got: &WheelOutput, want: &WheelOutput) {
    assert_wheel_matches_tol(k, i, got, want, TORQUE_TOL_NM);
}

/// As [`assert_wheel_matches`] with the body-torque tolerance `torque_tol`.
fn assert_wheel_matches_tol(
    k: u64,
    i: usize,
    got: &WheelOutput,
    want: &WheelOutput,
    torque_tol: f64,
) {
    let close = |what: &str, a: f64, b: f64, tol: f64| {
        assert!(
            (a - b).abs() <= tol,
            "tick {k} wheel {i} {what}: serial {a:e}, model {b:e}, tol {tol:e}"
        );
    };
    close(
        "torque_b_nm",
        got.torque_b_nm[i],
        want.torque_b_nm[i],
        torque_tol,
    );
    close(
        "motor_torque_nm",
        got.motor_torque_nm[i],
        want.motor_torque_nm[i],
        HALF_TORQUE_LSB_NM,
    );
    close(
        "friction_nm",
        got.friction_nm[i],
        want.friction_nm[i],
        HALF_TORQUE_LSB_NM,
    );
    close(
        "wheel_speed_rad_s",
        got.wheel_speed_rad_s[i],
        want.wheel_speed_rad_s[i],
        SPEED_TOL_RAD_S,
    );
    close(
        "wheel_momentum_nms",
        got.wheel_momentum_nms[i],
        want.wheel_momentum_nms[i],
        MOMENTUM_TOL_NMS,
    );
    assert_eq!(
        got.limit_flags[i], want.limit_flags[i],
        "tick {k} wheel {i} limit flags"
    );
    assert_eq!(
        got.saturated_mask & (1 << i),
        want.saturated_mask & (1 << i),
        "tick {k} wheel {i} saturation"
    );
}

#[test]
fn serial_wheels_equal_the_in_process_model_to_the_payload_rounding() {
    let _w = Watchdog::new("equivalence");
    let sim = Sim::start(&[]);
    let mut hw = open(&sim, patient());
    let mut exact = reference(); // fed the wire-rounded requests
    let mut raw = reference(); // fed the requests as computed
    let ticks = 400;
    let (mut max_dtorque_raw, mut saturated_ticks) = (0.0f64, 0);
    let mut h_raw = [0.0; 3];
    let mut h_hw = [0.0; 3];
    for k in 0..ticks {
        let m = request(k, DT_S);
        let got = hw.step(DT_S, m);
        let want = exact.step(DT_S, wire_request(m));
        let want_raw = raw.step(DT_S, m);
        assert_eq!(got.fault_bits, want.fault_bits, "tick {k} fault bits");
        for i in 0..3 {
            assert_wheel_matches(k, i, &got, &want);
            max_dtorque_raw =
                max_dtorque_raw.max((got.torque_b_nm[i] - want_raw.torque_b_nm[i]).abs());
        }
        if got.saturated_mask != 0 {
            saturated_ticks += 1;
        }
        h_raw = want_raw.wheel_momentum_nms;
        h_hw = got.wheel_momentum_nms;
    }
    // The sequence must have exercised the limits (x goes beyond the 0.2 N m clip).
    assert!(saturated_ticks > 0, "no tick hit a limit");
    let dh: Vec<f64> = (0..3).map(|i| h_hw[i] - h_raw[i]).collect();
    // Against the unrounded requests: a 1e-7 N m difference in the command can move the
    // model's own 6.1e-6 N m command quantization by one LSB on some ticks; the torque
    // difference per tick stays within that LSB plus the wire rounding.
    let model_lsb = RealisticConfig::default().torque_lsb_nm;
    assert!(
        max_dtorque_raw <= model_lsb + TORQUE_TOL_NM,
        "torque vs unrounded requests differs by {max_dtorque_raw:e} N m"
    );
    let st = hw.stats();
    println!(
        "{ticks} ticks: max |Δtorque| vs the unrounded model {max_dtorque_raw:.3e} N m, final Δh {dh:?} N m s; \
         round trip p50 {:.1} µs p99 {:.1} µs; tick (3 wheels, 6 exchanges) p50 {:.1} µs p99 {:.1} µs; stats {st:?}",
        st.round_trip_us.p50, st.round_trip_us.p99, st.tick_us.p50, st.tick_us.p99
    );
    assert_eq!(
        (st.crc_errors, st.framing_errors, st.faulted_ticks),
        (0, 0, 0)
    );
    assert_eq!(st.replies, 6 * ticks);
    let s = sim.stop();
    assert_eq!(s["bus"]["set_points"], 3 * ticks);
}

#[test]
fn a_friction_factor_reaches_wheel_sim_over_the_bus_and_equals_the_scaled_model() {
    // Truth: the in-process model with the same factor ([`WheelModel::set_friction_scale`],
    // its closed form for k = 0, 0.5, 3, 10 in `realistic/tests.rs`) fed the wire-rounded
    // requests: the driver sends the factor as SIM-FAULT friction before the set-point of the
    // tick it was set on, wheel-sim applies it from that set-point, so each tick equals the
    // scaled model to the payload rounding. k = 1 afterwards puts the law back.
    let _w = Watchdog::new("friction");
    let sim = Sim::start(&[]);
    let mut hw = open(&sim, patient());
    let mut exact = reference();
    let mut unscaled = reference(); // the same requests, k = 1 throughout
    let per_k = 20;
    let ks = [0.0, 0.5, 3.0, 10.0, 1.0];
    let mut k_tick = 0;
    for k in ks {
        hw.set_friction_scale([1.0, k, 1.0]);
        exact.set_friction_scale([1.0, k, 1.0]);
        let mut apart = 0.0f64;
        for _ in 0..per_k {
            let m = request(k_tick, DT_S);
            let got = hw.step(DT_S, m);
            let want = exact.step(DT_S, wire_request(m));
            let plain = unscaled.step(DT_S, wire_request(m));
            assert_eq!(got.fault_bits, want.fault_bits, "tick {k_tick} fault bits");
            for i in 0..3 {
                assert_wheel_matches(k_tick, i, &got, &want);
            }
            apart = apart.max((got.friction_nm[1] - plain.friction_nm[1]).abs());
            k_tick += 1;
        }
        // The factor is seen: y's friction leaves the unscaled law by far more than the
        // rounding (but for k = 1, where only the speed history differs).
        if k != 1.0 {
            assert!(apart > 100.0 * HALF_TORQUE_LSB_NM, "k {k}: {apart:e} N m");
        }
    }
    let st = hw.stats();
    assert_eq!((st.sim_faults, st.sim_faults_refused), (5, 0), "{st:?}");
    assert_eq!(st.faulted_ticks, 0);
    // One SIM-FAULT per change (y only) plus the set-point and the telemetry of each wheel.
    assert_eq!(st.replies, 6 * k_tick + 5);
    let s = sim.stop();
    assert_eq!(s["bus"]["sim_faults"], 5, "{s}");
    assert_eq!(s["bus"]["set_points"], 3 * k_tick);
}

#[test]
fn corrupted_and_dropped_replies_are_counted_and_the_run_continues() {
    let _w = Watchdog::new("corruption");
    let sim = Sim::start(&[
        "--corrupt-rate",
        "0.1",
        "--drop-rate",
        "0.03",
        "--seed",
        "7",
    ]);
    let cfg = SerialConfig {
        retries: 1,
        ..SerialConfig::default()
    };
    let mut hw = open(&sim, cfg);
    let mut exact = reference();
    let ticks = 300;
    let (mut clean, mut caught_up) = (0, 0);
    let mut missed = [0.0f64; 3]; // [N m] torque of flagged ticks not yet reported
    let (mut impulse_hw, mut impulse_model) = ([0.0f64; 3], [0.0f64; 3]);
    // At least `ticks` ticks, and on until no impulse is owed (a late reply on a loaded
    // machine can flag the last tick too).
    let mut k = 0;
    while k < ticks || missed.iter().any(|&m| m != 0.0) {
        let m = request(k, DT_S);
        let got = hw.step(DT_S, m);
        // Requests reach the simulator intact (only replies are damaged) and a retried
        // set-point is applied once, so the simulated wheels advance every tick: the
        // reference does too.
        let want = exact.step(DT_S, wire_request(m));
        let f = FaultSummary::of(got.fault_bits);
        assert!(!f.driver_offline && !f.stuck && !f.over_speed);
        for (i, flag) in FAULT_NO_REPLY.iter().enumerate() {
            impulse_hw[i] += got.torque_b_nm[i] * DT_S;
            impulse_model[i] += want.torque_b_nm[i] * DT_S;
            if got.fault_bits & flag != 0 {
                // Never zero torque without the flag; with the flag, zero, and the impulse
                // is owed.
                assert_eq!(got.torque_b_nm[i], 0.0);
                missed[i] += want.torque_b_nm[i];
            } else if missed[i] != 0.0 {
                // The first confirmed tick carries what the flagged ones did not report,
                // computed from two rounded momenta and one rounded torque.
                let mut w = want;
                w.torque_b_nm[i] += missed[i];
                assert_wheel_matches_tol(k, i, &got, &w, CATCH_UP_TOL_NM);
                missed[i] = 0.0;
                caught_up += 1;
            } else {
                assert_wheel_matches(k, i, &got, &want);
            }
        }
        if got.fault_bits == 0 {
            clean += 1;
        }
        k += 1;
    }
    // The body received the same angular impulse as from the in-process model: per caught-up
    // tick one catch-up rounding, per tick the torque rounding (the last tick must be clean).
    let d_impulse: Vec<f64> = (0..3).map(|i| impulse_hw[i] - impulse_model[i]).collect();
    for (i, d) in d_impulse.iter().enumerate() {
        let tol = caught_up as f64 * CATCH_UP_TOL_NM * DT_S + k as f64 * TORQUE_TOL_NM * DT_S;
        assert!(
            d.abs() <= tol,
            "axis {i}: angular impulse differs by {d:e} N m s (tol {tol:e})"
        );
    }
    println!("angular impulse serial − model per axis: {d_impulse:?} N m s");
    assert!(caught_up > 0, "no flagged tick to catch up");
    assert_eq!(hw.stats().catch_ups, caught_up);
    let st = hw.stats();
    let s = sim.stop();
    println!("corrupt 10 % + drop 3 % of replies, {ticks} ticks: {clean} clean ticks, {caught_up} catch-ups; driver {st:?}; sim {s}");
    assert!(
        st.crc_errors + st.framing_errors > 0,
        "no corrupted reply seen"
    );
    assert!(st.timeouts > 0 && st.retries > 0);
    assert_eq!(st.ticks, k);
    let corrupted = s["replies_corrupted"].as_u64().unwrap();
    assert!(corrupted > 0);
    // Every corrupted reply the driver read was rejected (none accepted): a reply can only be
    // counted as a valid one if it was not corrupted, so valid replies ≤ replies sent − corrupted.
    let sent = s["replies_sent"].as_u64().unwrap();
    assert!(
        st.replies <= sent - corrupted,
        "replies {} > sent {sent} − corrupted {corrupted}",
        st.replies
    );
}

#[test]
fn a_silent_wheel_is_flagged_in_the_first_tick_it_misses() {
    let _w = Watchdog::new("silent");
    let silent_after = 20;
    let ticks = 30u64;
    let sim = Sim::start(&["--silent-after", "20", "--silent-axis", "y"]);
    // 100 ms per attempt: long against scheduling delays of the healthy wheels, short enough
    // to keep the test quick (each silent tick costs (retries + 2) attempts).
    let cfg = SerialConfig {
        reply_timeout_s: 0.1,
        retries: 1,
        ..SerialConfig::default()
    };
    let mut hw = open(&sim, cfg);
    let mut exact = reference();
    let mut silent_tick_ms = Vec::new();
    for k in 0..ticks {
        let m = request(k, DT_S);
        let t0 = std::time::Instant::now();
        let got = hw.step(DT_S, m);
        let el = t0.elapsed();
        let mut mq = wire_request(m);
        if k >= silent_after {
            mq[1] = 0.0; // wheel y of the reference is not compared any more
            silent_tick_ms.push(el.as_secs_f64() * 1e3);
        }
        let want = exact.step(DT_S, mq);
        let flagged = got.fault_bits & FAULT_NO_REPLY[1] != 0;
        assert_eq!(flagged, k >= silent_after, "tick {k}: flag {flagged}");
        if flagged {
            assert_eq!(got.torque_b_nm[1], 0.0);
            assert_eq!(got.fault_bits & (FAULT_NO_REPLY[0] | FAULT_NO_REPLY[2]), 0);
        }
        for i in [0, 2] {
            assert_wheel_matches(k, i, &got, &want);
        }
        if k < silent_after {
            assert_wheel_matches(k, 1, &got, &want);
        }
    }
    let st = hw.stats();
    let budget_ms = f64::from(cfg.retries + 2) * cfg.reply_timeout_s * 1e3;
    silent_tick_ms.sort_by(f64::total_cmp);
    println!(
        "silent wheel: flagged on tick {silent_after}, the first it missed; ticks with the silent wheel took {:.1} ms (median; \
         max {:.1} ms) for a budget of (retries + 2) x timeout = {budget_ms} ms for that wheel; timeouts {}",
        silent_tick_ms[silent_tick_ms.len() / 2],
        silent_tick_ms.last().unwrap(),
        st.timeouts
    );
    // Per silent tick: (retries + 1) set-point attempts and one telemetry attempt time out.
    let silent_ticks = ticks - silent_after;
    assert!(st.timeouts >= silent_ticks * u64::from(cfg.retries + 2));
    assert_eq!(st.faulted_ticks, silent_ticks);
    drop(sim.stop());
}

#[test]
fn a_stuck_wheel_is_flagged_and_passes_no_torque() {
    let _w = Watchdog::new("stuck");
    let sim = Sim::start(&["--stuck", "z"]);
    let mut hw = open(&sim, patient());
    let out = hw.step(DT_S, [0.0, 0.0, 0.1]);
    assert_ne!(out.fault_bits & FAULT_STUCK[2], 0);
    assert_eq!(out.torque_b_nm[2], 0.0);
    assert_eq!(out.wheel_momentum_nms[2], 0.0);
    assert_eq!(out.motor_torque_nm[2], -0.1);
    let out = hw.step(DT_S, [0.0, 0.0, 0.0]);
    assert_eq!(
        out.fault_bits & FAULT_STUCK[2],
        0,
        "no stall without torque"
    );
    drop(sim.stop());
}

#[test]
fn unplug_and_replug_is_seen_as_offline_then_reconnected_and_the_wheels_continue() {
    let _w = Watchdog::new("unplug");
    let dir = std::env::temp_dir().join(format!("wheel-sim-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("wheels");
    let link_s = link.to_str().unwrap().to_owned();
    let unplug_after = 10u64;
    let mut sim = Sim::start(&[
        "--link",
        &link_s,
        "--unplug-after",
        "10",
        "--replug-after",
        "300",
    ]);
    let first_pty = sim.pty.clone();
    let cfg = SerialConfig {
        max_offline_ticks: 2,
        ..patient()
    };
    let mut hw = open(&sim, cfg);
    let mut exact = reference();
    let (mut offline_ticks, mut k, mut after) = (0u64, 0u64, 0u64);
    let mut events = Vec::new();
    // Pace at 10 ms of wall time per tick until 20 ticks after the reconnection.
    while after < 20 {
        let m = request(k, DT_S);
        let got = hw.step(DT_S, m);
        if got.fault_bits & FAULT_DRIVER_OFFLINE != 0 {
            assert!(k >= unplug_after, "offline too early at tick {k}");
            assert_eq!(got.torque_b_nm, [0.0; 3], "offline reports zero torque");
            offline_ticks += 1;
            // The tolerance: a bus fault from the first offline tick past max_offline_ticks.
            assert_eq!(hw.bus_fault().is_some(), offline_ticks > 2, "tick {k}");
        } else {
            assert_eq!(got.fault_bits, 0, "tick {k}");
            // The simulator applied exactly the set-points of the ticks that came back clean.
            let want = exact.step(DT_S, wire_request(m));
            for i in 0..3 {
                assert_wheel_matches(k, i, &got, &want);
            }
            if hw.stats().reconnects > 0 {
                after += 1;
            }
        }
        while let Some(l) = sim.try_line() {
            events.push(l);
        }
        k += 1;
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let st = hw.stats();
    println!(
        "unplug after {unplug_after} ticks, replug 300 ms later: {offline_ticks} offline ticks, events {events:?}, \
         {} reconnect attempts; stats {st:?}",
        st.reconnect_attempts
    );
    assert_eq!((st.disconnects, st.reconnects), (1, 1));
    assert!(offline_ticks >= 1);
    assert_eq!(st.offline_ticks, offline_ticks);
    if let Some(f) = hw.bus_fault() {
        assert_eq!(f.offline_ticks, offline_ticks);
        let line = f.to_string();
        assert!(
            line.contains(&format!("serial bus {}", sim.device().display()))
                && line.ends_with("more than [wheels.serial] max_offline_ticks = 2"),
            "{line}"
        );
    }
    assert!(events.iter().any(|e| e == "UNPLUG"));
    let new_pty = events
        .iter()
        .find_map(|e| e.strip_prefix("PTY "))
        .expect("a new PTY line");
    println!("pty before {} after {new_pty}", first_pty.display());
    let s = sim.stop();
    assert_eq!(
        (s["unplugs"].as_u64(), s["replugs"].as_u64()),
        (Some(1), Some(1))
    );
    let _ = std::fs::remove_dir_all(&dir);
}
