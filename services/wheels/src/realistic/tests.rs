//! Tests of the realistic wheel model. Each names the source of its truth.
#![allow(clippy::needless_range_loop)] // parallel per-axis arrays read clearer indexed

use super::*;

/// Relative round-off level of a few thousand flops.
const ROUNDOFF_REL: f64 = 1e-12;

/// A wheel with every non-ideal effect off, so that each test turns on only what it checks.
fn bare() -> RealisticConfig {
    RealisticConfig {
        min_torque_nm: 0.0,
        max_power_w: 0.0,
        coulomb_friction_nm: 0.0,
        static_friction_nm: 0.0,
        viscous_friction_nm_s: 0.0,
        torque_lsb_nm: 0.0,
        dead_time_s: 0.0,
        lag_time_constant_s: 0.0,
        ..RealisticConfig::default()
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn momentum_integrates_a_constant_torque() {
    // Truth: closed form h(t) = −M t for a constant body-torque request M (ḣ = −M), no
    // friction, no lag.
    let mut w = RealisticWheels::new(bare()).unwrap();
    let m = [0.1, -0.05, 0.02];
    let dt = 0.1;
    for k in 1..=100 {
        let out = w.step(dt, m);
        let t = k as f64 * dt;
        for i in 0..3 {
            let h = -m[i] * t;
            assert!(
                close(out.wheel_momentum_nms[i], h, ROUNDOFF_REL * h.abs()),
                "h[{i}] at {t}"
            );
            assert!(close(
                out.torque_b_nm[i],
                m[i],
                1e3 * ROUNDOFF_REL * m[i].abs()
            ));
            assert!(close(
                out.wheel_speed_rad_s[i],
                h / w.spin_inertia_kg_m2(),
                1e-9
            ));
        }
    }
}

#[test]
fn momentum_with_dead_time_and_lag_follows_the_closed_form() {
    // Truth: h(t) = −M [(t − T_d) − τ (1 − e^{−(t−T_d)/τ})] for t > T_d (integral of the
    // delayed first-order step response), 0 before.
    let cfg = RealisticConfig {
        dead_time_s: 0.005,
        lag_time_constant_s: 0.02,
        ..bare()
    };
    let (td, tau) = (cfg.dead_time_s, cfg.lag_time_constant_s);
    let mut w = RealisticWheels::new(cfg).unwrap();
    let m = 0.15;
    let dt = 0.003; // not a divisor of T_d: the dead time falls inside a step
    for k in 1..=200 {
        let out = w.step(dt, [m, 0.0, 0.0]);
        let t = k as f64 * dt;
        let s = (t - td).max(0.0);
        let h = -m * (s - tau * (1.0 - (-s / tau).exp()));
        assert!(
            close(out.wheel_momentum_nms[0], h, 1e-12),
            "t {t}: {} vs {h}",
            out.wheel_momentum_nms[0]
        );
    }
}

#[test]
fn coulomb_and_viscous_friction_under_constant_torque_follow_the_closed_form() {
    // Truth: J Ω̇ = u − F_c − c_v Ω ⇒ Ω(t) = Ω∞ + (Ω0 − Ω∞) e^{−c_v t/J}, Ω∞ = (u − F_c)/c_v.
    // Checked with the default friction and with a 1 s and a 1 ms sub-step (exact either way).
    for &sub in &[1.0, 1e-3] {
        let cfg = RealisticConfig {
            coulomb_friction_nm: 5e-4,
            static_friction_nm: 5e-4,
            viscous_friction_nm_s: 2e-5,
            max_substep_s: sub,
            initial_speed_rad_s: [50.0, 0.0, 0.0],
            ..bare()
        };
        let mut w = RealisticWheels::new(cfg).unwrap();
        let j = w.spin_inertia_kg_m2();
        let u = 0.05; // motor torque, i.e. body request −0.05
        let w_inf = (u - cfg.coulomb_friction_nm) / cfg.viscous_friction_nm_s;
        let exact = |t: f64| w_inf + (50.0 - w_inf) * (-cfg.viscous_friction_nm_s * t / j).exp();
        for k in 1..=60 {
            let out = w.step(1.0, [-u, 0.0, 0.0]);
            let t = k as f64;
            assert!(
                close(out.wheel_speed_rad_s[0], exact(t), ROUNDOFF_REL * 1e3),
                "sub {sub}, t {t}"
            );
            // body torque is −ḣ over the step, from the closed form.
            let tb = -j * (exact(t) - exact(t - 1.0));
            assert!(close(out.torque_b_nm[0], tb, 1e-11));
            // friction on the wheel = −(F_c + c_v Ω̄), Ω̄ the closed-form mean over the step.
            let k_s = cfg.viscous_friction_nm_s / j;
            let mean = w_inf + (exact(t - 1.0) - w_inf) * (-(-k_s).exp_m1()) / k_s;
            let f = -cfg.coulomb_friction_nm - cfg.viscous_friction_nm_s * mean;
            assert!(
                close(out.friction_nm[0], f, 1e-9),
                "{} vs {f}",
                out.friction_nm[0]
            );
        }
    }
}

#[test]
fn friction_stops_a_free_wheel_at_the_closed_form_time_and_it_stays_stopped() {
    // Truth: free wheel J Ω̇ = −F_c − c_v Ω ⇒ Ω(t) = (Ω0 + F_c/c_v) e^{−c_v t/J} − F_c/c_v,
    // stopping at t_s = (J/c_v) ln(1 + c_v Ω0/F_c); then stiction holds it (|u| = 0 ≤ F_s).
    for &sign in &[1.0, -1.0] {
        let cfg = RealisticConfig {
            coulomb_friction_nm: 5e-4,
            static_friction_nm: 5e-4,
            viscous_friction_nm_s: 2e-5,
            initial_speed_rad_s: [10.0 * sign, 0.0, 0.0],
            ..bare()
        };
        let mut w = RealisticWheels::new(cfg).unwrap();
        let j = w.spin_inertia_kg_m2();
        let (fc, cv, w0) = (cfg.coulomb_friction_nm, cfg.viscous_friction_nm_s, 10.0);
        let exact = |t: f64| ((w0 + fc / cv) * (-cv * t / j).exp() - fc / cv).max(0.0) * sign;
        let t_stop = j / cv * (1.0 + cv * w0 / fc).ln();
        let mut stopped_at = None;
        for k in 1..=4000 {
            let t = k as f64;
            let out = w.step(1.0, [0.0; 3]);
            assert!(close(out.wheel_speed_rad_s[0], exact(t), 1e-9), "t {t}");
            assert!(
                out.friction_nm[0] * sign <= 0.0,
                "friction must oppose the rotation"
            );
            if stopped_at.is_none() && out.wheel_speed_rad_s[0] == 0.0 {
                stopped_at = Some(t);
            }
        }
        let stopped_at = stopped_at.unwrap();
        println!("free wheel from {w0} rad/s: stops in step ending {stopped_at} s (closed form {t_stop:.3} s)");
        assert!(stopped_at - 1.0 < t_stop && t_stop <= stopped_at);
    }
}

#[test]
fn stribeck_breakaway_needs_the_static_friction() {
    // Truth: the documented friction law — at rest the wheel moves only when |u| > F_s, and
    // just above rest the kinetic friction is F_c + (F_s − F_c) e^{−(Ω/Ω_st)²}.
    let cfg = RealisticConfig {
        coulomb_friction_nm: 5e-4,
        static_friction_nm: 2e-3,
        stribeck_speed_rad_s: 0.1,
        ..bare()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    // F_c < |u| < F_s: stuck.
    let out = w.step(1.0, [-1.5e-3, 1.5e-3, 0.0]);
    assert_eq!(out.wheel_speed_rad_s, [0.0; 3]);
    assert!(
        close(out.friction_nm[0], -1.5e-3, 1e-15),
        "stiction balances the motor"
    );
    // |u| > F_s: breaks away.
    let out = w.step(1.0, [-2.5e-3, 2.5e-3, 0.0]);
    assert!(out.wheel_speed_rad_s[0] > 0.0 && out.wheel_speed_rad_s[1] < 0.0);
    // Free deceleration at 0.05 rad/s over 0.1 ms: rate from the Stribeck level.
    let cfg = RealisticConfig {
        initial_speed_rad_s: [0.05, 0.0, 0.0],
        ..cfg
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    let out = w.step(1e-4, [0.0; 3]);
    let level = 5e-4 + (2e-3 - 5e-4) * (-(0.05f64 / 0.1).powi(2)).exp();
    assert!(
        close(out.friction_nm[0], -level, 1e-12 + 1e-9 * level),
        "{} vs {level}",
        out.friction_nm[0]
    );
}

#[test]
fn speed_cut_removes_only_torque_that_would_exceed_the_speed_limit() {
    // Truth: the definition of the one-sided speed cut. Wheel x starts just below Ω_max and is
    // pushed outward: it must reach Ω_max, never exceed it, and then the motor only balances
    // friction (F_c + c_v Ω_max). Wheel y, at the same speed, is braked: full torque.
    let omax = RealisticConfig::default().max_speed_rad_s;
    let cfg = RealisticConfig {
        initial_speed_rad_s: [omax - 0.5, omax - 0.5, -(omax - 0.5)],
        lag_time_constant_s: 0.0,
        dead_time_s: 0.0,
        max_power_w: 0.0,
        torque_lsb_nm: 0.0,
        ..RealisticConfig::default()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    let hold = cfg.coulomb_friction_nm + cfg.viscous_friction_nm_s * omax;
    // body −0.2 on x ⇒ u = +0.2 (outward); +0.2 on y ⇒ u = −0.2 (braking);
    // −0.2 on z ⇒ u = +0.2 while Ω_z < 0 (braking).
    for k in 0..20 {
        let out = w.step(1.0, [-0.2, 0.2, -0.2]);
        let s = out.wheel_speed_rad_s;
        assert!(s[0] <= omax * (1.0 + ROUNDOFF_REL), "over Ω_max: {}", s[0]);
        assert!(
            close(out.motor_torque_nm[1], -0.2, 1e-15) && close(out.motor_torque_nm[2], 0.2, 1e-15)
        );
        assert_eq!(out.limit_flags[1] & LIMIT_SPEED, 0);
        assert_eq!(out.limit_flags[2] & LIMIT_SPEED, 0);
        if k == 0 {
            assert_ne!(out.limit_flags[0] & LIMIT_SPEED, 0);
            assert_ne!(out.saturated_mask & 1, 0);
        }
        if k >= 1 {
            assert!(close(s[0], omax, ROUNDOFF_REL * omax), "not held at Ω_max");
            assert!(
                close(out.motor_torque_nm[0], hold, 1e-9),
                "{} vs {hold}",
                out.motor_torque_nm[0]
            );
            assert!(close(out.torque_b_nm[0], 0.0, 1e-9));
        }
    }
}

#[test]
fn deadband_zeroes_commands_below_u_min() {
    // Truth: the documented deadband |u| < u_min ⇒ 0.
    let cfg = RealisticConfig {
        min_torque_nm: 1e-5,
        ..bare()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    let out = w.step(1.0, [0.9e-5, -0.9e-5, 1.1e-5]);
    assert_eq!(&out.torque_b_nm[..2], &[0.0, 0.0]);
    assert!(close(out.torque_b_nm[2], 1.1e-5, 1e-18));
    assert_ne!(out.limit_flags[0] & LIMIT_DEADBAND, 0);
    assert_eq!(out.limit_flags[2] & LIMIT_DEADBAND, 0);
    assert_eq!(out.saturated_mask, 0, "the deadband is not a saturation");
}

#[test]
fn clip_limits_the_motor_torque_to_u_max() {
    let mut w = RealisticWheels::new(bare()).unwrap();
    let out = w.step(1.0, [0.5, -0.3, 0.1]);
    assert!(close(out.torque_b_nm[0], 0.2, 1e-15) && close(out.torque_b_nm[1], -0.2, 1e-15));
    assert!(close(out.torque_b_nm[2], 0.1, 1e-15));
    assert_eq!(out.saturated_mask, 0b011);
    assert_ne!(out.limit_flags[0] & LIMIT_CLIP, 0);
}

#[test]
fn quantization_rounds_the_command_to_the_lsb() {
    // Truth: q(u) = LSB · round(u/LSB); the applied torques are integer multiples of the LSB
    // and the error is at most LSB/2.
    let lsb = 1e-3;
    let cfg = RealisticConfig {
        torque_lsb_nm: lsb,
        ..bare()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    let mut levels = Vec::new();
    for k in 0..=100 {
        let m = -0.005 + 1e-4 * k as f64;
        let out = w.step(1.0, [m, 0.0, 0.0]);
        let t = out.torque_b_nm[0];
        let n = t / lsb;
        assert!(
            (n - n.round()).abs() < 1e-9,
            "{t} is not a multiple of the LSB"
        );
        assert!((t - m).abs() <= 0.5 * lsb + 1e-15);
        assert!(close(t, lsb * (m / lsb).round(), 1e-12));
        if levels.last().is_none_or(|&l: &f64| (l - t).abs() > 1e-12) {
            levels.push(t);
        }
    }
    // −5 … +5 mN m in 0.1 mN m increments gives the 11 levels −5 … 5 LSB.
    assert_eq!(levels.len(), 11, "{levels:?}");
}

#[test]
fn lag_reaches_63_percent_at_one_time_constant() {
    // Truth: first-order step response x(t) = U (1 − e^{−t/τ}); the step average over
    // [t, t+dt] is U [1 − (τ/dt)(e^{−t/τ} − e^{−(t+dt)/τ})], and x(τ) = 63.2 % of U.
    let tau = 0.05;
    let cfg = RealisticConfig {
        lag_time_constant_s: tau,
        ..bare()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    let (u, dt) = (0.1, 1e-3);
    let mut h_at_tau = 0.0;
    for k in 0..200 {
        let t = k as f64 * dt;
        let out = w.step(dt, [u, 0.0, 0.0]);
        let avg = u * (1.0 - tau / dt * ((-t / tau).exp() - (-(t + dt) / tau).exp()));
        assert!(close(out.torque_b_nm[0], avg, 1e-12), "t {t}");
        if k + 1 == (tau / dt).round() as usize {
            h_at_tau = -out.wheel_momentum_nms[0];
        }
    }
    // ∫₀^τ x dt = U τ e^{−1}; the lag state at τ is U(1 − e^{−1}).
    assert!(close(h_at_tau, u * tau * (-1.0f64).exp(), 1e-12));
    // The torque over [τ − dt, τ] and [τ, τ + dt] brackets x(τ) = 63.2 % of U.
    let x_tau = 1.0 - (-1.0f64).exp();
    let mut w = RealisticWheels::new(cfg).unwrap();
    for _ in 0..49 {
        w.step(dt, [u, 0.0, 0.0]);
    }
    let before = w.step(dt, [u, 0.0, 0.0]).torque_b_nm[0] / u;
    let after = w.step(dt, [u, 0.0, 0.0]).torque_b_nm[0] / u;
    println!("lag τ = {tau} s: torque/U over the steps around τ: {before:.4} | {after:.4} (x(τ)/U = {x_tau:.4})");
    assert!(before < x_tau && x_tau < after);
}

#[test]
fn dead_time_delays_each_command() {
    // Truth: the command of step k acts from t_k + T_d (exact, inside the step).
    let cfg = RealisticConfig {
        dead_time_s: 0.005,
        ..bare()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    for k in 0..10 {
        let out = w.step(1e-3, [0.1, 0.0, 0.0]);
        let expect = if k < 5 { 0.0 } else { 0.1 };
        assert!(
            close(out.torque_b_nm[0], expect, 1e-12),
            "step {k}: {}",
            out.torque_b_nm[0]
        );
    }
    // Long step: the first 5 ms of each step still carry the previous command.
    let mut w = RealisticWheels::new(cfg).unwrap();
    let out = w.step(1.0, [0.1, 0.0, 0.0]);
    assert!(close(out.torque_b_nm[0], 0.1 * (1.0 - 0.005), 1e-15));
    let out = w.step(1.0, [-0.1, 0.0, 0.0]);
    assert!(close(
        out.torque_b_nm[0],
        0.1 * 0.005 - 0.1 * (1.0 - 0.005),
        1e-15
    ));
}

#[test]
fn dead_time_line_overflow_is_flagged() {
    // DELAY_CAPACITY commands in flight at most: 5 ms at 10 µs steps is 500.
    let cfg = RealisticConfig {
        dead_time_s: 0.005,
        ..bare()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    let mut flagged = false;
    for _ in 0..100 {
        flagged |= w.step(1e-5, [0.1, 0.0, 0.0]).fault_bits & FAULT_DELAY_OVERFLOW != 0;
    }
    assert!(flagged);
    // At 1 ms steps the line never overflows.
    let mut w = RealisticWheels::new(cfg).unwrap();
    for _ in 0..100 {
        assert_eq!(
            w.step(1e-3, [0.1, 0.0, 0.0]).fault_bits & FAULT_DELAY_OVERFLOW,
            0
        );
    }
}

#[test]
fn power_limit_caps_mechanical_power() {
    // Truth: |u Ω| ≤ P_max. At 600 rad/s and 100 W the motor gives at most 0.1667 N m; at
    // 100 rad/s the clip (0.2 N m) binds first.
    let p = 100.0;
    let cfg = RealisticConfig {
        max_power_w: p,
        initial_speed_rad_s: [600.0, 100.0, 600.0],
        ..bare()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    let j = w.spin_inertia_kg_m2();
    for _ in 0..5 {
        let before = w.wheel_speed_rad_s();
        // x: accelerate (u > 0), y: accelerate, z: brake (u < 0) — the limit is symmetric.
        let out = w.step(1.0, [-0.2, -0.2, 0.2]);
        for &i in &[0usize, 2] {
            let (s0, s1) = (before[i].abs(), out.wheel_speed_rad_s[i].abs());
            // Each sub-step applies P/|Ω| at its start speed, so the step mean lies between
            // P/s0 and P/s1.
            let u = out.motor_torque_nm[i].abs();
            assert!(
                u <= p / s0.min(s1) * (1.0 + ROUNDOFF_REL)
                    && u >= p / s0.max(s1) * (1.0 - ROUNDOFF_REL)
            );
            assert!(u * s0.min(s1) <= p * (1.0 + ROUNDOFF_REL));
            assert_ne!(out.limit_flags[i] & LIMIT_POWER, 0);
        }
        assert!(close(out.motor_torque_nm[1], 0.2, 1e-15));
        assert_eq!(out.limit_flags[1] & LIMIT_POWER, 0);
        assert!(out.wheel_speed_rad_s[1] * j <= cfg.max_momentum_nms);
    }
}

#[test]
fn overspeed_fault_latches_disables_the_motor_and_clears_on_command() {
    // Truth: the documented latch — set when |Ω| > threshold, motor off while set, kept when
    // the speed drops back, cleared only by clear_faults.
    let cfg = RealisticConfig {
        overspeed_fault_rad_s: 100.0,
        coulomb_friction_nm: 5e-4,
        static_friction_nm: 5e-4,
        viscous_friction_nm_s: 2e-5,
        ..bare()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    let mut latched_at = None;
    for k in 0..200 {
        let out = w.step(1.0, [-0.2, 0.0, 0.0]);
        if out.fault_bits & FAULT_OVERSPEED[0] != 0 {
            latched_at = Some(k);
            break;
        }
    }
    let k = latched_at.expect("fault never latched");
    let s = w.wheel_speed_rad_s()[0];
    // Latched within the sub-step that crossed 100 rad/s (overshoot ≤ u h/J), then the wheel
    // coasted for the rest of the step (slowdown ≤ (F_c + c_v Ω) dt/J).
    let j = w.spin_inertia_kg_m2();
    let overshoot = 0.2 * cfg.max_substep_s / j;
    let coast = (cfg.coulomb_friction_nm + cfg.viscous_friction_nm_s * 101.0) * 1.0 / j;
    assert!(s > 100.0 - coast && s < 100.0 + overshoot, "{s}");
    println!("over-speed latched in step {k} at {s:.4} rad/s");
    // Motor disabled: only friction acts, the wheel slows below the threshold, fault stays.
    for _ in 0..2000 {
        let out = w.step(1.0, [-0.2, 0.0, 0.0]);
        assert_eq!(out.motor_torque_nm[0], 0.0);
        assert_ne!(out.limit_flags[0] & LIMIT_FAULT, 0);
        assert_ne!(out.fault_bits & FAULT_OVERSPEED[0], 0);
    }
    assert!(w.wheel_speed_rad_s()[0] < 100.0);
    w.clear_faults();
    let out = w.step(1.0, [-0.2, 0.0, 0.0]);
    assert_eq!(out.fault_bits, 0);
    assert!(close(out.motor_torque_nm[0], 0.2, 1e-15));
    // Clearing while the condition persists: latched again by the next step.
    let cfg = RealisticConfig {
        initial_speed_rad_s: [150.0, 0.0, 0.0],
        ..cfg
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    assert_ne!(w.step(1.0, [0.0; 3]).fault_bits & FAULT_OVERSPEED[0], 0);
    w.clear_faults();
    assert_eq!(w.latched_faults(), 0);
    assert_ne!(w.step(1.0, [0.0; 3]).fault_bits & FAULT_OVERSPEED[0], 0);
}

#[test]
fn body_torque_is_minus_the_momentum_rate_with_every_effect_on() {
    // Truth: angular-momentum exchange — torque on the body = −ḣ_w, i.e. over a step
    // torque_b dt = −Δh_w; and the balance torque_b = −(motor + friction) computed from the
    // separately accumulated motor and friction integrals. Default (HR16) parameters, a
    // request that crosses zero and saturates, 0.1 s steps.
    let cfg = RealisticConfig {
        initial_speed_rad_s: [3.0, -0.02, 0.0],
        ..RealisticConfig::default()
    };
    let mut w = RealisticWheels::new(cfg).unwrap();
    let dt = 0.1;
    let mut h_prev = w.wheel_momentum_nms();
    for k in 0..3000 {
        let t = k as f64 * dt;
        let req = [0.3 * (0.01 * t).sin(), 1e-4 * (0.05 * t).cos(), -0.15];
        let out = w.step(dt, req);
        for i in 0..3 {
            let dh = out.wheel_momentum_nms[i] - h_prev[i];
            let scale = out.wheel_momentum_nms[i].abs().max(1.0);
            assert!(
                close(out.torque_b_nm[i] * dt, -dh, 1e-13 * scale),
                "k {k} axis {i}"
            );
            let balance = -(out.motor_torque_nm[i] + out.friction_nm[i]);
            assert!(
                close(out.torque_b_nm[i], balance, 1e-12 * scale / dt),
                "k {k} axis {i}"
            );
        }
        h_prev = out.wheel_momentum_nms;
    }
}

#[test]
fn same_inputs_give_bit_identical_outputs_and_reset_restarts() {
    let run = |w: &mut RealisticWheels| {
        let mut acc = Vec::new();
        for k in 0..500 {
            let t = k as f64 * 0.05;
            let o = w.step(0.05, [0.25 * t.sin(), -0.1 * t.cos(), 1e-3 * t]);
            acc.extend(
                o.torque_b_nm
                    .iter()
                    .chain(o.wheel_speed_rad_s.iter())
                    .map(|x| x.to_bits()),
            );
        }
        acc
    };
    let mut a = RealisticWheels::new(RealisticConfig::default()).unwrap();
    let mut b = RealisticWheels::new(RealisticConfig::default()).unwrap();
    let ra = run(&mut a);
    assert_eq!(ra, run(&mut b));
    a.reset();
    assert_eq!(ra, run(&mut a));
}

#[test]
fn invalid_inputs_are_flagged_and_harmless() {
    let mut w = RealisticWheels::new(RealisticConfig {
        initial_speed_rad_s: [1.0, 0.0, 0.0],
        ..bare()
    })
    .unwrap();
    let out = w.step(f64::NAN, [0.1; 3]);
    assert_ne!(out.fault_bits & FAULT_INVALID_STEP, 0);
    assert_eq!(out.torque_b_nm, [0.0; 3]);
    assert_eq!(out.wheel_speed_rad_s, [1.0, 0.0, 0.0]);
    let out = w.step(1.0, [f64::INFINITY, 0.1, 0.0]);
    assert_ne!(out.fault_bits & FAULT_INVALID_COMMAND, 0);
    assert_eq!(out.torque_b_nm[0], 0.0);
    assert!(close(out.torque_b_nm[1], 0.1, 1e-15));
    assert!(RealisticWheels::new(RealisticConfig {
        static_friction_nm: 1e-4,
        ..RealisticConfig::default()
    })
    .is_err());
}

#[test]
fn a_friction_factor_scales_one_wheels_friction_law_by_k() {
    // Truth: the closed form of the test above with F_c, F_s and c_v × k on wheel y only:
    // J Ω̇ = u − k F_c − k c_v Ω; the friction over a step is −k (F_c + c_v Ω̄). Wheels x and z
    // keep the configured law, and k = 1 gives back the unscaled model bit for bit.
    let cfg = RealisticConfig {
        coulomb_friction_nm: 5e-4,
        static_friction_nm: 5e-4,
        viscous_friction_nm_s: 2e-5,
        initial_speed_rad_s: [50.0, 50.0, 50.0],
        ..bare()
    };
    let u = 0.05;
    for k in [0.0, 0.5, 3.0, 10.0] {
        let mut w = RealisticWheels::new(cfg).unwrap();
        let mut plain = RealisticWheels::new(cfg).unwrap();
        w.set_friction_scale([1.0, k, 1.0]);
        assert_eq!(w.friction_scale(), [1.0, k, 1.0]);
        let j = w.spin_inertia_kg_m2();
        let (fc, cv) = (k * cfg.coulomb_friction_nm, k * cfg.viscous_friction_nm_s);
        let exact = |t: f64| {
            if cv > 0.0 {
                let w_inf = (u - fc) / cv;
                w_inf + (50.0 - w_inf) * (-cv * t / j).exp()
            } else {
                50.0 + u * t / j
            }
        };
        for s in 1..=30 {
            let out = w.step(1.0, [-u; 3]);
            let ref_out = plain.step(1.0, [-u; 3]);
            let t = s as f64;
            assert!(
                close(out.wheel_speed_rad_s[1], exact(t), ROUNDOFF_REL * 1e3),
                "k {k}, t {t}: {} vs {}",
                out.wheel_speed_rad_s[1],
                exact(t)
            );
            let f = if cv > 0.0 {
                let (w_inf, k_s) = ((u - fc) / cv, cv / j);
                let mean = w_inf + (exact(t - 1.0) - w_inf) * (-(-k_s).exp_m1()) / k_s;
                -fc - cv * mean
            } else {
                0.0
            };
            assert!(
                close(out.friction_nm[1], f, 1e-9),
                "k {k}: {} vs {f}",
                out.friction_nm[1]
            );
            for i in [0, 2] {
                assert_eq!(
                    out.friction_nm[i].to_bits(),
                    ref_out.friction_nm[i].to_bits()
                );
                assert_eq!(
                    out.wheel_speed_rad_s[i].to_bits(),
                    ref_out.wheel_speed_rad_s[i].to_bits()
                );
            }
        }
    }
    // Back to 1: the same law as never scaled (same speeds from the same state).
    let mut w = RealisticWheels::new(cfg).unwrap();
    let mut plain = RealisticWheels::new(cfg).unwrap();
    w.set_friction_scale([2.0; 3]);
    w.set_friction_scale([1.0; 3]);
    let (a, b) = (w.step(1.0, [-u; 3]), plain.step(1.0, [-u; 3]));
    assert_eq!(
        a.friction_nm.map(f64::to_bits),
        b.friction_nm.map(f64::to_bits)
    );
    // Invalid factors are ignored.
    w.set_friction_scale([f64::NAN, -1.0, f64::INFINITY]);
    assert_eq!(w.friction_scale(), [1.0; 3]);
}
