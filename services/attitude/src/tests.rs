//! Unit tests of the PD-RM controller. Each test names where its truth comes from.

use super::*;
use frames::{orthonormalize, r1, r2, r3, skew};
use std::f64::consts::{FRAC_PI_2, PI};

/// Round-off level for identities evaluated with a handful of flops.
const ROUNDOFF: f64 = 1e-12;
/// Relative tolerance of a central finite difference with step `FD_STEP` (error O(h²)).
const FD_REL_TOL: f64 = 1e-6;
/// Finite-difference step [rad] (or [rad/s]).
const FD_STEP: f64 = 1e-5;
/// Principal angle [deg] below which the loop counts as converged (issue 3).
const CONVERGED_DEG: f64 = 0.1;
/// Closed-loop simulations: integrator sub-step [s] of the test's rigid-body RK4.
const RK4_STEP_S: f64 = 0.1;
/// The paper's inertia at t = 0 [kg m²] (eq. 50).
const INERTIA0_KG_M2: [f64; 3] = [1200.0, 800.0, 800.0];
/// The paper's inertia rates as printed [kg m²/s] (eq. 50).
const INERTIA_RATE_PRINTED_KG_M2_S: [f64; 3] = [-3.92e-4, -2.61e-4, -2.61e-4];
/// LEO orbital rate used by the tracking test [rad/s] (issue brief: 1.13e-3 rad/s).
const LEO_RATE_RAD_S: f64 = 1.13e-3;

fn deg(x: f64) -> f64 {
    x.to_radians()
}

fn max_abs(m: &Matrix3<f64>) -> f64 {
    m.abs().max()
}

fn assert_rotation(r: &Matrix3<f64>, tol: f64) {
    assert!(
        max_abs(&(r * r.transpose() - Matrix3::identity())) < tol,
        "not orthonormal: {r}"
    );
    assert!(
        (r.determinant() - 1.0).abs() < tol,
        "not right-handed: det {}",
        r.determinant()
    );
}

// ---------------------------------------------------------------------------------------
// Gains (eq. 46 and the paper's printed values)
// ---------------------------------------------------------------------------------------

#[test]
fn printed_bandwidth_gives_the_papers_printed_gains() {
    // Truth: the paper's printed gains k_px = 11.76, k_dx = 151.2, k_py = k_pz = 7.84,
    // k_dy = k_dz = 100.8.
    let ctl = Controller::new(AttitudeConfig {
        omega_n_rad_s: 0.14,
        zeta: 0.45,
        ..AttitudeConfig::default()
    })
    .unwrap();
    let g = ctl.gains();
    for i in 0..3 {
        assert!(
            (g.kp_nm[i] - PAPER_KP_NM[i]).abs() < ROUNDOFF * PAPER_KP_NM[i],
            "kp {i}"
        );
        assert!(
            (g.kd_nm_s[i] - PAPER_KD_NM_S[i]).abs() < ROUNDOFF * PAPER_KD_NM_S[i],
            "kd {i}"
        );
    }
    assert_eq!(
        Gains::paper(),
        Gains {
            kp_nm: PAPER_KP_NM,
            kd_nm_s: PAPER_KD_NM_S
        }
    );
}

#[test]
fn eq46_inverts_eq45_and_the_texts_bounds_do_not_give_the_printed_gains() {
    // Truth: eq. 45 — the linearised loop has ω_n = √(2k_p/I), ζ = k_d/(2Iω_n); eq. 46 must
    // invert it at I = Ī.
    for &(wn, zeta) in &[(0.03, 0.7), (0.14, 0.45), (0.2, 1.0)] {
        let g = Gains::from_bandwidth(wn, zeta, INERTIA0_KG_M2);
        let wn_back = g.natural_frequency_rad_s(INERTIA0_KG_M2);
        let z_back = g.damping_ratio(INERTIA0_KG_M2);
        for i in 0..3 {
            assert!((wn_back[i] - wn).abs() < ROUNDOFF, "ω_n axis {i}");
            assert!((z_back[i] - zeta).abs() < ROUNDOFF, "ζ axis {i}");
        }
        // eq. 46's promise: at any smaller inertia, ω_n and ζ are at least the bounds.
        let smaller = INERTIA0_KG_M2.map(|i| 0.8 * i);
        let (wn_s, z_s) = (g.natural_frequency_rad_s(smaller), g.damping_ratio(smaller));
        assert!(wn_s.iter().all(|&w| w >= wn) && z_s.iter().all(|&z| z >= zeta));
    }
    // The printed gains, read through eq. 45 at Ī, have ω_n = 0.14 rad/s and ζ = 0.45, not the
    // 0.03 rad/s and 0.7 the paper's text states.
    let p = Gains::paper();
    let (wn_p, z_p) = (
        p.natural_frequency_rad_s(INERTIA0_KG_M2),
        p.damping_ratio(INERTIA0_KG_M2),
    );
    for i in 0..3 {
        assert!((wn_p[i] - 0.14).abs() < ROUNDOFF && (z_p[i] - 0.45).abs() < ROUNDOFF);
    }
    let text = Gains::from_bandwidth(0.03, 0.7, INERTIA0_KG_M2);
    assert!(
        (text.kp_nm[0] - PAPER_KP_NM[0]).abs() > 1.0,
        "text bounds unexpectedly match"
    );
    println!(
        "eq. 46 with the text's ω_n = 0.03, ζ = 0.7: kp = {:?}, kd = {:?}; printed gains ⇔ ω_n = {:.4}, ζ = {:.4}",
        text.kp_nm, text.kd_nm_s, wn_p[0], z_p[0]
    );
}

// ---------------------------------------------------------------------------------------
// Commanded attitude (eqs. 35–37)
// ---------------------------------------------------------------------------------------

#[test]
fn commanded_attitude_is_a_rotation_whose_x_row_is_the_thrust_direction() {
    // Truth: eq. 37 (rows are an orthonormal right-handed triad) and eq. 35 read back through
    // the independent inverse frames::thrust_angles_local on the local-frame components.
    for &alpha in &[-2.5, -0.7, 0.0, 0.4, 1.9, 3.0] {
        for &beta in &[-1.2, -0.3, 0.0, 0.25, 1.4] {
            for &(xi, phi) in &[(0.0, 0.0), (1.3, 0.2), (-2.0, -0.6), (40.0, 0.01)] {
                let rc = commanded_attitude(alpha, beta, xi, phi);
                assert_rotation(&rc, ROUNDOFF);
                let x_local = local_frame(xi, phi) * rc.row(0).transpose();
                let (a, b) = thrust_angles_local(&x_local);
                assert!((a - alpha).abs() < ROUNDOFF && (b - beta).abs() < ROUNDOFF);
                assert!(
                    (rc.row(0).transpose() - commanded_thrust_axis_eci(alpha, beta, xi, phi))
                        .norm()
                        < ROUNDOFF
                );
                // eq. 36: ẑ ⊥ ĉ3 and ẑ ⊥ x̂; ŷ = ẑ × x̂.
                let (x, y, z) = (
                    rc.row(0).transpose(),
                    rc.row(1).transpose(),
                    rc.row(2).transpose(),
                );
                assert!(z.z.abs() < ROUNDOFF && z.dot(&x).abs() < ROUNDOFF);
                assert!((y - z.cross(&x)).norm() < ROUNDOFF);
                // Eqs. 47–48 give back the commanded angles when R = R_c.
                let (aa, ba) = actual_thrust_angles(&rc, xi, phi);
                assert!((aa - alpha).abs() < ROUNDOFF && (ba - beta).abs() < ROUNDOFF);
            }
        }
    }
}

#[test]
fn z_axis_is_equatorial_and_nadir_on_a_circular_equatorial_orbit() {
    // Truth: the paper's remark after eq. 36 — in nominal flight ẑ_b^(c) lies in the
    // equatorial plane, and coincides with the nadir −r̂ on a circular orbit (α = β = 0).
    for &xi in &[0.0, 0.8, 2.9, -1.7] {
        for &alpha in &[-0.5, 0.0, 0.3] {
            let rc = commanded_attitude(alpha, 0.0, xi, 0.0);
            let z = rc.row(2).transpose();
            assert!(z.dot(&Vector3::z()).abs() < ROUNDOFF, "ẑ not equatorial");
        }
        let rc = commanded_attitude(0.0, 0.0, xi, 0.0);
        let nadir = -local_frame(xi, 0.0).row(0).transpose();
        assert!(
            (rc.row(2).transpose() - nadir).norm() < ROUNDOFF,
            "ẑ not nadir"
        );
    }
}

#[test]
fn degenerate_thrust_along_the_polar_axis_uses_the_documented_fallback() {
    // Truth: the fallback documented on commanded_attitude — ẑ = unit component of −r̂
    // orthogonal to x̂, which is the limit of eq. 36 along α = 0, β → ±90° at φ = 0.
    let xi = 0.7;
    for &sign in &[1.0, -1.0] {
        let rc = commanded_attitude(0.0, sign * FRAC_PI_2, xi, 0.0);
        assert_rotation(&rc, ROUNDOFF);
        assert!((rc.row(0).transpose() - sign * Vector3::z()).norm() < ROUNDOFF);
        let nadir = -local_frame(xi, 0.0).row(0).transpose();
        assert!((rc.row(2).transpose() - nadir).norm() < ROUNDOFF);
        // Continuity with the regular branch just off the pole along α = 0.
        let near = commanded_attitude(0.0, sign * (FRAC_PI_2 - 1e-7), xi, 0.0);
        assert!(
            max_abs(&(near - rc)) < 2e-7,
            "jump at the pole: {}",
            max_abs(&(near - rc))
        );
    }
    // Off the equator: choose (α, β) so that x̂ = ĉ3 exactly at φ = 0.4.
    let (xi, phi) = (-1.1, 0.4);
    let (a, b) = thrust_angles_local(&(local_frame(xi, phi) * Vector3::z()));
    let rc = commanded_attitude(a, b, xi, phi);
    assert_rotation(&rc, ROUNDOFF);
    let x = rc.row(0).transpose();
    let nadir = -local_frame(xi, phi).row(0).transpose();
    let expect = (nadir - x * x.dot(&nadir)).normalize();
    assert!((rc.row(2).transpose() - expect).norm() < 1e-9);
    // At the pole φ = 90° with x̂ = r̂ = ĉ3, the second fallback uses ĉ1.
    let rc = commanded_attitude(FRAC_PI_2, 0.0, 0.3, FRAC_PI_2);
    assert!((rc.row(0).transpose() - Vector3::z()).norm() < ROUNDOFF);
    assert_rotation(&rc, ROUNDOFF);
    assert!((rc.row(2).transpose() - Vector3::x()).norm() < 1e-9);
}

// ---------------------------------------------------------------------------------------
// Torque law (eq. 42) and its linearisation (eq. 43)
// ---------------------------------------------------------------------------------------

fn some_attitudes() -> [Matrix3<f64>; 3] {
    [
        r1(0.3) * r2(-1.1) * r3(2.0),
        r3(0.01) * r1(-0.02),
        r2(3.0) * r3(-0.4) * r1(1.7),
    ]
}

#[test]
fn error_term_is_the_sum_of_cross_products_and_two_sine_theta() {
    // Truth: eq. 42's Σ e_i × (R_c Rᵀ e_i) evaluated literally, and the closed form 2 sin θ â
    // for a rotation by θ about the body axis â (Rodrigues).
    let rc = commanded_attitude(0.3, -0.1, 1.0, 0.05);
    for r in some_attitudes() {
        let r = r * rc;
        let e = rc * r.transpose();
        let mut literal = Vector3::zeros();
        for i in 0..3 {
            let ei = Vector3::ith(i, 1.0);
            literal += ei.cross(&(e * ei));
        }
        assert!((attitude_error_vector(&r, &rc) - literal).norm() < ROUNDOFF);
    }
    assert!(
        attitude_error_vector(&rc, &rc).norm() < ROUNDOFF,
        "error term not zero at R = R_c"
    );
    for &theta in &[1e-3, 0.5, 2.0, PI - 1e-3] {
        for (i, rot) in [r1(theta), r2(theta), r3(theta)].iter().enumerate() {
            let v = attitude_error_vector(&(rot * rc), &rc);
            let expect = Vector3::ith(i, 2.0 * theta.sin());
            assert!((v - expect).norm() < ROUNDOFF, "θ {theta}, axis {i}: {v}");
        }
    }
    // The 180° equilibrium: zero error term although R ≠ R_c (the doc's sign pitfall).
    assert!(attitude_error_vector(&(r1(PI) * rc), &rc).norm() < ROUNDOFF);
}

#[test]
fn linearisation_of_eq42_gives_eq43_by_finite_differences() {
    // Truth: eq. 43 — about R = R_c, ω = 0 the torque is −2 K_p δθ − K_d ω. Checked by central
    // differences of the unsaturated torque w.r.t. a small rotation δθ about each body axis
    // (R = R_i(δθ) R_c) and w.r.t. each rate component.
    let g = Gains::paper();
    let rc = commanded_attitude(-0.4, 0.2, 2.2, -0.1);
    let rots: [fn(f64) -> Matrix3<f64>; 3] = [r1, r2, r3];
    for (i, rot) in rots.iter().enumerate() {
        let tp = pd_rm_torque(&g, &(rot(FD_STEP) * rc), &rc, &Vector3::zeros());
        let tm = pd_rm_torque(&g, &(rot(-FD_STEP) * rc), &rc, &Vector3::zeros());
        let col = (tp - tm) / (2.0 * FD_STEP);
        let expect = Vector3::ith(i, -2.0 * g.kp_nm[i]);
        assert!(
            (col - expect).norm() < FD_REL_TOL * g.kp_nm[i],
            "δθ axis {i}: {col}"
        );
        let wp = pd_rm_torque(&g, &rc, &rc, &Vector3::ith(i, FD_STEP));
        let wm = pd_rm_torque(&g, &rc, &rc, &Vector3::ith(i, -FD_STEP));
        let col = (wp - wm) / (2.0 * FD_STEP);
        let expect = Vector3::ith(i, -g.kd_nm_s[i]);
        assert!(
            (col - expect).norm() < FD_REL_TOL * g.kd_nm_s[i],
            "ω axis {i}: {col}"
        );
    }
}

#[test]
fn saturation_is_per_axis_and_configurable() {
    // Truth: eq. 41.
    let (t, f) = saturate(&Vector3::new(0.7, -0.2, -3.0), 0.5);
    assert_eq!(t, Vector3::new(0.5, -0.2, -0.5));
    assert_eq!(f, [true, false, true]);
    let cfg = AttitudeConfig {
        max_torque_nm: 0.1,
        ..AttitudeConfig::default()
    };
    let mut ctl = Controller::new(cfg).unwrap();
    let rc = commanded_attitude(0.0, 0.0, 0.0, 0.0);
    let nav = AttitudeInput {
        dcm_body_eci: r3(0.5) * rc,
        omega_b_rad_s: Vector3::new(0.1, 0.0, 0.0),
        xi_rad: 0.0,
        phi_rad: 0.0,
    };
    let out = ctl.step(&nav, 0.0, 0.0);
    assert!(out.valid);
    assert_eq!(out.saturated, [true, false, true]);
    assert!(
        (out.torque_b_nm.x + 0.1).abs() < ROUNDOFF && (out.torque_b_nm.z + 0.1).abs() < ROUNDOFF
    );
    assert_eq!(ctl.saturated_ticks(), [1, 0, 1]);
}

#[test]
fn non_finite_input_gives_zero_torque_and_is_counted() {
    let mut ctl = Controller::new(AttitudeConfig::default()).unwrap();
    let nav = AttitudeInput {
        dcm_body_eci: Matrix3::identity(),
        omega_b_rad_s: Vector3::new(f64::NAN, 0.0, 0.0),
        xi_rad: 0.0,
        phi_rad: 0.0,
    };
    let out = ctl.step(&nav, 0.0, 0.0);
    assert!(!out.valid && out.torque_b_nm == Vector3::zeros());
    assert_eq!(ctl.invalid_ticks(), 1);
}

#[test]
fn config_rejects_unknown_keys_and_bad_values_and_defaults_fill_in() {
    let cfg: AttitudeConfig = toml::from_str("max_torque_nm = 0.3").unwrap();
    assert_eq!(
        cfg,
        AttitudeConfig {
            max_torque_nm: 0.3,
            ..AttitudeConfig::default()
        }
    );
    assert!(toml::from_str::<AttitudeConfig>("max_torque = 0.3").is_err());
    let bad = AttitudeConfig {
        zeta: -1.0,
        ..AttitudeConfig::default()
    };
    assert!(matches!(
        Controller::new(bad),
        Err(AttitudeError::InvalidConfig(e)) if e.key() == "zeta"
    ));
    let bad = AttitudeConfig {
        control_period_s: f64::NAN,
        ..AttitudeConfig::default()
    };
    assert!(Controller::new(bad).is_err());
}

// ---------------------------------------------------------------------------------------
// Closed loop with a self-contained rigid body (test scaffolding; the plant has the real one)
// ---------------------------------------------------------------------------------------

/// Rigid body of eqs. 39–40 with the inertia of eq. 49, integrated by RK4.
struct RigidBody {
    r: Matrix3<f64>,
    w: Vector3<f64>,
    t_s: f64,
    inertia0: Vector3<f64>,
    inertia_rate: Vector3<f64>,
}

impl RigidBody {
    fn inertia(&self, t_s: f64) -> Vector3<f64> {
        self.inertia0 + self.inertia_rate * t_s
    }

    fn deriv(
        &self,
        r: &Matrix3<f64>,
        w: &Vector3<f64>,
        t_s: f64,
        m: &Vector3<f64>,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let i = self.inertia(t_s);
        let iw = i.component_mul(w);
        (-skew(w) * r, (m - w.cross(&iw)).component_div(&i))
    }

    fn step(&mut self, m: &Vector3<f64>, h: f64) {
        let (r, w, t) = (self.r, self.w, self.t_s);
        let (k1r, k1w) = self.deriv(&r, &w, t, m);
        let (k2r, k2w) = self.deriv(
            &(r + k1r * (h / 2.0)),
            &(w + k1w * (h / 2.0)),
            t + h / 2.0,
            m,
        );
        let (k3r, k3w) = self.deriv(
            &(r + k2r * (h / 2.0)),
            &(w + k2w * (h / 2.0)),
            t + h / 2.0,
            m,
        );
        let (k4r, k4w) = self.deriv(&(r + k3r * h), &(w + k3w * h), t + h, m);
        self.r = orthonormalize(&(r + (k1r + k2r * 2.0 + k3r * 2.0 + k4r) * (h / 6.0)));
        self.w = w + (k1w + k2w * 2.0 + k3w * 2.0 + k4w) * (h / 6.0);
        self.t_s = t + h;
    }
}

/// Result of a closed-loop run.
struct Run {
    /// [s] time after which the principal angle stayed below CONVERGED_DEG.
    settled_s: Option<f64>,
    final_angle_deg: f64,
    max_torque_nm: f64,
    saturated_ticks: [u64; 3],
    /// [deg] largest principal angle over the last `tail_s` seconds.
    tail_max_deg: f64,
}

/// Runs the loop with the controller stepped every control period (torque held, ZOH) and the
/// body integrated with RK4 steps of RK4_STEP_S. `rc_of_t` gives (α_c, β_c, ξ, φ) at time t.
fn closed_loop(
    cfg: AttitudeConfig,
    rk4_step_s: f64,
    body: &mut RigidBody,
    duration_s: f64,
    tail_s: f64,
    rc_of_t: impl Fn(f64) -> (f64, f64, f64, f64),
) -> Run {
    let mut ctl = Controller::new(cfg).unwrap();
    let period = cfg.control_period_s;
    let sub = (period / rk4_step_s).round().max(1.0) as usize;
    let h = period / sub as f64;
    let ticks = (duration_s / period).round() as usize;
    let (mut last_bad, mut max_torque, mut tail_max) = (None, 0.0_f64, 0.0_f64);
    let t_start = body.t_s;
    let mut angle_deg = f64::NAN;
    for k in 0..ticks {
        let t = t_start + k as f64 * period;
        let (a, b, xi, phi) = rc_of_t(t - t_start);
        let nav = AttitudeInput {
            dcm_body_eci: body.r,
            omega_b_rad_s: body.w,
            xi_rad: xi,
            phi_rad: phi,
        };
        let out = ctl.step(&nav, a, b);
        assert!(out.valid);
        angle_deg = out.principal_angle_rad.to_degrees();
        if angle_deg >= CONVERGED_DEG {
            last_bad = Some(t - t_start);
        }
        if t - t_start >= duration_s - tail_s {
            tail_max = tail_max.max(angle_deg);
        }
        max_torque = max_torque.max(out.torque_b_nm.abs().max());
        for _ in 0..sub {
            body.step(&out.torque_b_nm, h);
        }
    }
    let settled_s = match last_bad {
        None => Some(0.0),
        Some(t) if t + period < duration_s - tail_s => Some(t + period),
        Some(_) => None,
    };
    Run {
        settled_s,
        final_angle_deg: angle_deg,
        max_torque_nm: max_torque,
        saturated_ticks: ctl.saturated_ticks(),
        tail_max_deg: tail_max,
    }
}

/// Simulated time [min] of the convergence runs.
const CONVERGENCE_SIM_MIN: f64 = 60.0;
/// The loop must have converged before the last TAIL_MIN minutes and stay converged in them
/// (the measured N is printed; the requirement is only "converges and stays").
const TAIL_MIN: f64 = 10.0;

fn convergence_case(
    label: &str,
    cfg: AttitudeConfig,
    rk4_step_s: f64,
    t0_s: f64,
    inertia_rate: [f64; 3],
) -> f64 {
    // Commanded attitude of the test: a generic constant thrust direction at a generic point.
    let (alpha, beta, xi, phi) = (0.3, -0.1, 1.2, 0.05);
    let rc = commanded_attitude(alpha, beta, xi, phi);
    // 10° on each Euler angle (3-2-1 sequence of the body w.r.t. the commanded frame) and
    // 10°/s on each body axis.
    let r0 = r1(deg(10.0)) * r2(deg(10.0)) * r3(deg(10.0)) * rc;
    let mut body = RigidBody {
        r: r0,
        w: Vector3::repeat(deg(10.0)),
        t_s: t0_s,
        inertia0: Vector3::from(INERTIA0_KG_M2),
        inertia_rate: Vector3::from(inertia_rate),
    };
    let run = closed_loop(
        cfg,
        rk4_step_s,
        &mut body,
        CONVERGENCE_SIM_MIN * 60.0,
        TAIL_MIN * 60.0,
        |_| (alpha, beta, xi, phi),
    );
    let settled_min = run.settled_s.map(|s| s / 60.0).unwrap_or(f64::INFINITY);
    println!(
        "{label}: principal angle < {CONVERGED_DEG}° from N = {settled_min:.2} min on; final {:.3e}°; \
         max |M| = {} N m; saturated ticks {:?}",
        run.final_angle_deg, run.max_torque_nm, run.saturated_ticks
    );
    assert!(
        settled_min.is_finite(),
        "{label}: not converged before the last {TAIL_MIN} min"
    );
    assert!(
        run.tail_max_deg < CONVERGED_DEG,
        "{label}: left the converged band"
    );
    // Converged to R_c, not to the 180° equilibrium.
    assert!(
        run.final_angle_deg < CONVERGED_DEG,
        "{label}: final angle {}°",
        run.final_angle_deg
    );
    // Eq. 41: torques never exceed the bound, and the bound was actually reached.
    assert!(
        run.max_torque_nm <= cfg.max_torque_nm,
        "{label}: torque {}",
        run.max_torque_nm
    );
    assert!(
        run.saturated_ticks.iter().all(|&n| n > 0),
        "{label}: saturation never active"
    );
    settled_min
}

#[test]
fn converges_from_10_deg_and_10_deg_per_s_with_printed_gains() {
    // Truth: closed-loop simulation of eqs. 39–42, 49–50 (RK4, inertia rates as printed in
    // eq. 50) — R → R_c, not the 180° equilibrium, with |M| ≤ 0.5 N m.
    // Step halving of the test integrator must not move the reported N by more than one
    // control period (the saturated phase is a bang-bang limit cycle, sensitive in principle).
    let cfg = AttitudeConfig::default();
    let n = convergence_case(
        "printed gains (ω_n 0.14, ζ 0.45), t0 = 0",
        cfg,
        RK4_STEP_S,
        0.0,
        INERTIA_RATE_PRINTED_KG_M2_S,
    );
    let n_half = convergence_case(
        "  same, RK4 step halved",
        cfg,
        RK4_STEP_S / 2.0,
        0.0,
        INERTIA_RATE_PRINTED_KG_M2_S,
    );
    assert!(
        (n - n_half).abs() * 60.0 <= cfg.control_period_s,
        "N {n} vs {n_half} min"
    );
}

#[test]
fn converges_from_10_deg_and_10_deg_per_s_with_the_texts_bounds() {
    let cfg = AttitudeConfig {
        omega_n_rad_s: 0.03,
        zeta: 0.7,
        ..AttitudeConfig::default()
    };
    convergence_case(
        "text bounds (ω_n 0.03, ζ 0.7), t0 = 0",
        cfg,
        RK4_STEP_S,
        0.0,
        INERTIA_RATE_PRINTED_KG_M2_S,
    );
}

#[test]
fn converges_at_the_end_of_the_transfer_with_the_smallest_inertia() {
    // Gains are sized at Ī (eq. 46); check the loop at the smallest inertia too. The printed
    // rates of eq. 50 would make I_x negative after 35 days, so this case uses inertia
    // proportional to mass (İ = Ī·ṁ/m̃0 = −Ī n0/c, i.e. −3.92e-5 and −2.61e-5 kg m²/s) at
    // t0 = 50.36 days.
    let rate = INERTIA0_KG_M2.map(|i| -i * frames::consts::N0_M_S2 / frames::consts::C_EXHAUST_M_S);
    let t0 = 50.36 * frames::consts::DAY_S;
    convergence_case(
        "printed gains, t0 = 50.36 d (I = 0.858 Ī)",
        AttitudeConfig::default(),
        RK4_STEP_S,
        t0,
        rate,
    );
}

#[test]
fn small_angle_response_follows_eq44() {
    // Truth: eq. 44's closed-form damped oscillation Φ(t) for a 0.5° initial error about x̂_b,
    // constant inertia, unsaturated (max torque raised), controller run at 10 ms so that the
    // zero-order hold is negligible.
    let cfg = AttitudeConfig {
        max_torque_nm: 1e3,
        control_period_s: 0.01,
        ..AttitudeConfig::default()
    };
    let g = Gains::from_bandwidth(cfg.omega_n_rad_s, cfg.zeta, cfg.inertia_max_kg_m2);
    let (ix, phi0) = (INERTIA0_KG_M2[0], deg(0.5));
    let rc = commanded_attitude(0.0, 0.0, 0.0, 0.0);
    let mut body = RigidBody {
        r: r1(phi0) * rc,
        w: Vector3::zeros(),
        t_s: 0.0,
        inertia0: Vector3::from(INERTIA0_KG_M2),
        inertia_rate: Vector3::zeros(),
    };
    let wn = (2.0 * g.kp_nm[0] / ix).sqrt();
    let zeta = g.kd_nm_s[0] / (2.0 * ix * wn);
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    let exact =
        |t: f64| phi0 * (-zeta * wn * t).exp() * ((wd * t).cos() + zeta * wn / wd * (wd * t).sin());
    let mut ctl = Controller::new(cfg).unwrap();
    // Tolerance: ZOH delay of half a period (phase error ≈ ω_n T/2 relative) plus the
    // sin θ ≈ θ nonlinearity (θ²/6 relative).
    let tol = phi0 * (wn * cfg.control_period_s + phi0 * phi0 / 6.0);
    let mut worst = 0.0_f64;
    for k in 0..6000 {
        let t = k as f64 * cfg.control_period_s;
        let nav = AttitudeInput {
            dcm_body_eci: body.r,
            omega_b_rad_s: body.w,
            xi_rad: 0.0,
            phi_rad: 0.0,
        };
        let out = ctl.step(&nav, 0.0, 0.0);
        // attitude_error_vector = 2 sin Φ x̂ for a rotation about x̂: Φ = asin(v_x/2).
        let phi_meas = (attitude_error_vector(&body.r, &rc).x / 2.0).asin();
        worst = worst.max((phi_meas - exact(t)).abs());
        body.step(&out.torque_b_nm, cfg.control_period_s);
    }
    println!(
        "eq. 44 small-angle response: worst |Φ − Φ_exact| = {:.3e} rad (tol {:.3e})",
        worst, tol
    );
    assert!(worst < tol);
}

#[test]
fn tracks_a_commanded_attitude_rotating_at_the_leo_orbital_rate() {
    // Truth: closed-form steady state of eq. 42 for R_c spinning at the constant rate n about
    // a principal axis (here ŷ_b: R_c(ξ = n t) on an equatorial circular orbit). The body must
    // co-rotate with zero net torque, so 2 k_p sin δ = k_d n: the lag is δ = asin(k_d n/(2 k_p)).
    // Checked for both gain sets.
    for cfg in [
        AttitudeConfig::default(),
        AttitudeConfig {
            omega_n_rad_s: 0.03,
            zeta: 0.7,
            ..AttitudeConfig::default()
        },
    ] {
        let rc0 = commanded_attitude(0.0, 0.0, 0.0, 0.0);
        // Angular velocity of R_c: rotation n about ĉ3, in commanded-body axes.
        let w_c = rc0 * Vector3::z() * LEO_RATE_RAD_S;
        let mut body = RigidBody {
            r: rc0,
            w: w_c,
            t_s: 0.0,
            inertia0: Vector3::from(INERTIA0_KG_M2),
            inertia_rate: Vector3::from(INERTIA_RATE_PRINTED_KG_M2_S),
        };
        let run = closed_loop(cfg, RK4_STEP_S, &mut body, 3600.0, 600.0, |t| {
            (0.0, 0.0, LEO_RATE_RAD_S * t, 0.0)
        });
        let g = Gains::from_bandwidth(cfg.omega_n_rad_s, cfg.zeta, cfg.inertia_max_kg_m2);
        // The rotation is about body ŷ (row 1 of R_c is −ĉ3).
        let lag_deg = (g.kd_nm_s[1] * LEO_RATE_RAD_S / (2.0 * g.kp_nm[1]))
            .asin()
            .to_degrees();
        println!(
            "tracking at n = {LEO_RATE_RAD_S} rad/s, ω_n {} ζ {}: steady error {:.4}° (closed form {:.4}°), max torque {:.3e} N m",
            cfg.omega_n_rad_s, cfg.zeta, run.final_angle_deg, lag_deg, run.max_torque_nm
        );
        // Steady state reached (transient decays like exp(−ζ ω_n t), negligible after 50 min)
        // to the closed form, to the RK4/ZOH error level (relative).
        const TRACK_REL_TOL: f64 = 1e-3;
        assert!((run.final_angle_deg - lag_deg).abs() < TRACK_REL_TOL * lag_deg);
        assert!(run.tail_max_deg < lag_deg * (1.0 + TRACK_REL_TOL));
        assert!(run.max_torque_nm <= cfg.max_torque_nm);
    }
}
