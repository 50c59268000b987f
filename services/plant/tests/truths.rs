//! Truth-model checks through the public API; each names where its truth comes from.
//! Measured figures are printed (run with `--nocapture` to see them).

use plant::geopotential::{self, egm2008, HarmonicCoefficients, HarmonicSelection};
use plant::{
    InertiaConfig, PerturbationConfig, Plant, PlantConfig, PlantError, PlantState, ThrustPointing,
};

const MU: f64 = frames::consts::MU_EARTH_M3_S2;
const R_LEO_M: f64 = frames::consts::R_EARTH_M + frames::consts::LEO_ALTITUDE_M;

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn norm(a: &[f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn unit(a: &[f64; 3]) -> [f64; 3] {
    let n = norm(a);
    [a[0] / n, a[1] / n, a[2] / n]
}

/// Attitude with x̂_b along `x`, ẑ_b = ĉ3 × x̂_b (normalised), ŷ_b = ẑ_b × x̂_b.
fn dcm_along(x: &[f64; 3]) -> [[f64; 3]; 3] {
    let xb = unit(x);
    let zb = unit(&cross(&[0.0, 0.0, 1.0], &xb));
    let yb = cross(&zb, &xb);
    [xb, yb, zb]
}

fn orthonormality_error(d: &[[f64; 3]; 3]) -> f64 {
    let mut e: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let want = if i == j { 1.0 } else { 0.0 };
            e = e.max((dot(&d[i], &d[j]) - want).abs());
        }
    }
    e
}

fn central_only() -> PlantConfig {
    PlantConfig {
        perturbations: PerturbationConfig::none(),
        ..PlantConfig::default()
    }
}

fn constant_inertia(ix: f64, iy: f64, iz: f64) -> InertiaConfig {
    InertiaConfig {
        ix0_kg_m2: ix,
        iy0_kg_m2: iy,
        iz0_kg_m2: iz,
        ix_rate_kg_m2_s: 0.0,
        iy_rate_kg_m2_s: 0.0,
        iz_rate_kg_m2_s: 0.0,
    }
}

fn leo_state(omega: [f64; 3]) -> PlantState {
    let v0 = (MU / R_LEO_M).sqrt();
    PlantState::from_polar(
        0.0,
        &[R_LEO_M, 0.0, 0.0, 0.0, v0, 0.0],
        2400.0,
        dcm_along(&[0.0, 1.0, 0.0]),
        omega,
    )
}

fn run(p: &mut Plant, dt: f64, n: usize, torque: [f64; 3], h: [f64; 3]) {
    for _ in 0..n {
        p.step(dt, torque, h).unwrap();
    }
}

fn tumbling(cfg: &PlantConfig, h_w: [f64; 3], dt: f64) -> (PlantState, PlantState) {
    let v_p = 1.2 * (MU / R_LEO_M).sqrt();
    let s0 = PlantState::from_polar(
        0.0,
        &[R_LEO_M, 0.3, 0.0, 0.0, v_p * 0.9, v_p * 0.43589],
        2400.0,
        dcm_along(&[0.2, 1.0, 0.3]),
        [0.05, -0.02, 0.03],
    );
    let mut p = Plant::new(cfg, s0).unwrap();
    p.set_thrust(false);
    run(&mut p, dt, (86_400.0 / dt) as usize, [0.0; 3], h_w);
    (s0, *p.state())
}

#[test]
fn conservation_central_gravity_thrust_off_torque_free() {
    // Truth: two-body energy v²/2 − μ/r and angular momentum r × v are constants of the
    // motion; with constant inertia and no torque, ½ωᵀIω and the inertial angular momentum
    // Rᵀ(Iω + h_w) are too (with and without a constant wheel momentum h_w). RK4 is not
    // symplectic: the rotational invariants drift by its truncation error (|ω| h ≈ 0.06
    // here), so the bound is paired with step halving (drift / 16 at h/2 shows truncation,
    // not a modelling error, which would not shrink).
    const ORBIT_ENERGY_REL_TOL: f64 = 1e-12;
    const ORBIT_H_REL_TOL: f64 = 1e-12;
    const ROT_DRIFT_REL_TOL: f64 = 2e-6;
    const ROT_HALVING_RATIO_MIN: f64 = 12.0;
    const ORTHONORMAL_TOL: f64 = 1e-14;
    let inertia = [1200.0, 800.0, 600.0];
    let cfg = PlantConfig {
        inertia: constant_inertia(inertia[0], inertia[1], inertia[2]),
        ..central_only()
    };
    let energy = |s: &PlantState| 0.5 * dot(&s.v_eci_m_s, &s.v_eci_m_s) - MU / norm(&s.r_eci_m);
    let ang = |s: &PlantState| cross(&s.r_eci_m, &s.v_eci_m_s);
    let rot_e = |s: &PlantState| {
        let w = s.omega_b_rad_s;
        0.5 * (inertia[0] * w[0] * w[0] + inertia[1] * w[1] * w[1] + inertia[2] * w[2] * w[2])
    };
    let h_eci = |s: &PlantState, h_w: &[f64; 3]| {
        let w = s.omega_b_rad_s;
        let hb = [
            inertia[0] * w[0] + h_w[0],
            inertia[1] * w[1] + h_w[1],
            inertia[2] * w[2] + h_w[2],
        ];
        let d = s.dcm_body_eci;
        [0, 1, 2].map(|j| d[0][j] * hb[0] + d[1][j] * hb[1] + d[2][j] * hb[2])
    };
    for h_w in [[0.0; 3], [5.0, -3.0, 8.0]] {
        let mut drifts = [[0.0; 2]; 2];
        for (k, dt) in [1.0, 0.5].into_iter().enumerate() {
            let (s0, s1) = tumbling(&cfg, h_w, dt);
            let de = ((energy(&s1) - energy(&s0)) / energy(&s0)).abs();
            let dh = norm(&sub(&ang(&s1), &ang(&s0))) / norm(&ang(&s0));
            let dre = ((rot_e(&s1) - rot_e(&s0)) / rot_e(&s0)).abs();
            let drh = norm(&sub(&h_eci(&s1, &h_w), &h_eci(&s0, &h_w))) / norm(&h_eci(&s0, &h_w));
            let orth = orthonormality_error(&s1.dcm_body_eci);
            eprintln!(
                "conservation over 1 d (dt {dt} s, h_w {h_w:?}): orbit energy {de:.2e}, orbit h {dh:.2e}, \
                 rot. energy {dre:.2e}, inertial H {drh:.2e}, |RRᵀ−I| {orth:.1e}"
            );
            assert!(de < ORBIT_ENERGY_REL_TOL, "orbit energy {de:e}");
            assert!(dh < ORBIT_H_REL_TOL, "orbit angular momentum {dh:e}");
            assert!(
                dre < ROT_DRIFT_REL_TOL && drh < ROT_DRIFT_REL_TOL,
                "rotational drift {dre:e} {drh:e}"
            );
            assert!(orth < ORTHONORMAL_TOL, "orthonormality {orth:e}");
            drifts[k] = [dre, drh];
        }
        for (coarse, fine) in drifts[0].iter().zip(drifts[1]) {
            let ratio = coarse / fine;
            assert!(
                ratio > ROT_HALVING_RATIO_MIN,
                "rotational drift halving ratio {ratio}"
            );
        }
    }
}

fn halving_config() -> PlantConfig {
    let mut cfg = PlantConfig {
        gravity_gradient: true,
        ..PlantConfig::default()
    };
    cfg.thrust.fluctuation_coeffs = [
        0.01, -0.005, 0.002, 0.0, 0.003, -0.01, 0.004, 0.0, -0.002, 0.001,
    ];
    cfg.thrust.fluctuation_period_s = 10.0 * 86_400.0;
    cfg
}

fn halving_run(dt: f64) -> PlantState {
    let cfg = halving_config();
    let v0 = (MU / R_LEO_M).sqrt();
    let s0 = PlantState::from_polar(
        0.0,
        &[R_LEO_M, 0.0, 0.01, 5.0, v0, 3.0],
        2400.0,
        dcm_along(&[0.1, 1.0, 0.05]),
        [2e-3, -1e-3, 3e-3],
    );
    let mut p = Plant::new(&cfg, s0).unwrap();
    let n = (86_400.0 / dt).round() as usize;
    run(&mut p, dt, n, [1e-4, -2e-4, 5e-5], [0.5, 0.0, -0.3]);
    *p.state()
}

fn state_diff(a: &PlantState, b: &PlantState) -> (f64, f64, f64, f64) {
    let dr = norm(&sub(&a.r_eci_m, &b.r_eci_m));
    let dv = norm(&sub(&a.v_eci_m_s, &b.v_eci_m_s));
    let mut dq: f64 = 0.0;
    for i in 0..3 {
        dq = dq.max(norm(&sub(&a.dcm_body_eci[i], &b.dcm_body_eci[i])));
    }
    let dw = norm(&sub(&a.omega_b_rad_s, &b.omega_b_rad_s));
    (dr, dv, dq, dw)
}

#[test]
fn step_halving_one_day_all_perturbations_and_thrust() {
    // Truth: step halving (Richardson). 1-day arc from LEO, all perturbations, thrust with
    // fluctuation, gravity gradient, a tumbling body under constant torque and wheel
    // momentum. RK4 is 4th order: differences at h, h/2, h/4 shrink by ≈ 16. The order is
    // estimated at h = 8, 4, 2 s: at 1 s the orbit difference (≈ 5e−5 m) is already at the
    // round-off floor of 86400 steps (velocity ulp ≈ 1e−12 m/s random-walking into along-track
    // position). The attitude (R, ω) converges at 16. The orbit shows ≈ 20: besides the
    // h⁴ t phase error, RK4's O(h⁶)-per-step energy error makes a semi-major-axis drift
    // ∝ h⁵ t and an along-track error ∝ h⁵ t², whose weight relative to the first is
    // ≈ n h · n t (≈ 0.5 at h = 8 s over 15 revolutions); the same ratio appears for pure
    // Kepler motion, thrust off and attitude frozen. The windows separate order 4 from
    // orders 3 (ratio 8) and 5 (32).
    const HALVING_DR_TOL_M: f64 = 1e-3;
    const HALVING_DV_TOL_M_S: f64 = 1e-6;
    const ATTITUDE_ORDER_RATIO: (f64, f64) = (14.0, 18.0);
    const ORBIT_ORDER_RATIO: (f64, f64) = (14.0, 24.0);
    let s8 = halving_run(8.0);
    let s4 = halving_run(4.0);
    let s2 = halving_run(2.0);
    let s1 = halving_run(1.0);
    let s05 = halving_run(0.5);
    let (dr, dv, dq, dw) = state_diff(&s1, &s05);
    eprintln!("step halving, 1 d, dt 1 s vs 0.5 s: |Δr| = {dr:.3e} m, |Δv| = {dv:.3e} m/s, |ΔR| = {dq:.3e}, |Δω| = {dw:.3e} rad/s");
    assert!(
        dr < HALVING_DR_TOL_M && dv < HALVING_DV_TOL_M_S,
        "dr {dr:e} dv {dv:e}"
    );
    let (dr84, dv84, dq84, dw84) = state_diff(&s8, &s4);
    let (dr42, dv42, dq42, dw42) = state_diff(&s4, &s2);
    let ratios = [dr84 / dr42, dv84 / dv42, dq84 / dq42, dw84 / dw42];
    let (dr21, dv21, _, _) = state_diff(&s2, &s1);
    eprintln!(
        "differences h = 8|4 s: r {dr84:.3e} m, v {dv84:.3e} m/s, R {dq84:.3e}, ω {dw84:.3e}; \
         h = 4|2 s: r {dr42:.3e}, v {dv42:.3e}, R {dq42:.3e}, ω {dw42:.3e}; ratios r, v, R, ω {ratios:.2?} \
         (order {:.2?}); h = 2|1 s: r {dr21:.3e} m, v {dv21:.3e} m/s",
        ratios.map(f64::log2)
    );
    for (i, q) in ratios.into_iter().enumerate() {
        let (lo, hi) = if i < 2 {
            ORBIT_ORDER_RATIO
        } else {
            ATTITUDE_ORDER_RATIO
        };
        assert!((lo..hi).contains(&q), "ratio {i}: {q}");
    }
}

#[test]
fn thrust_and_mass_closed_form_eq1() {
    // Truth: eq. 1 and eq. 55 with ã = 0: m = m0 (1 − n0 t/c) (linear, so RK4 is exact) and
    // T/m = n0 c/(c − n0 t). Attitude frozen (ω = 0, no torque) with x̂_b along the initial
    // velocity; central gravity on. The plant evaluates the mass in closed form (no
    // accumulation), so both agree to a few ulps after 14400 steps.
    const MASS_REL_TOL: f64 = 4.0 * f64::EPSILON;
    const ACCEL_REL_TOL: f64 = 8.0 * f64::EPSILON;
    let cfg = central_only();
    let (n0, c, m0) = (
        cfg.thrust.n0_m_s2,
        cfg.thrust.exhaust_velocity_m_s,
        cfg.thrust.reference_mass_kg,
    );
    let mut p = Plant::new(&cfg, leo_state([0.0; 3])).unwrap();
    let dcm0 = p.state().dcm_body_eci;
    let mut worst_m: f64 = 0.0;
    let mut worst_a: f64 = 0.0;
    for _ in 0..240 {
        run(&mut p, 60.0, 60, [0.0; 3], [0.0; 3]);
        let nav = p.navigation();
        let t = nav.t_s;
        worst_m = worst_m.max((nav.mass_kg / (m0 * (1.0 - n0 * t / c)) - 1.0).abs());
        worst_a = worst_a.max((nav.thrust_accel_m_s2 / (n0 * c / (c - n0 * t)) - 1.0).abs());
    }
    eprintln!(
        "thrust/mass over 10 d: worst rel. mass error {worst_m:.2e}, thrust accel {worst_a:.2e}"
    );
    assert!(worst_m < MASS_REL_TOL && worst_a < ACCEL_REL_TOL);
    assert_eq!(
        p.state().dcm_body_eci,
        dcm0,
        "attitude must stay frozen without rates or torque"
    );
}

#[test]
fn rocket_equation_in_field_free_space() {
    // Truth: Tsiolkovsky with constant mass flow q = m0 n0/c along a fixed x̂_b (μ = 0, no
    // perturbations): Δv = c ln(m0/m), Δx = c t − (c m/q) ln(m0/m).
    const DV_REL_TOL: f64 = 1e-12;
    const DX_REL_TOL: f64 = 1e-12;
    let cfg = PlantConfig {
        mu_earth_m3_s2: 0.0,
        ..central_only()
    };
    let (n0, c, m0) = (
        cfg.thrust.n0_m_s2,
        cfg.thrust.exhaust_velocity_m_s,
        cfg.thrust.reference_mass_kg,
    );
    let x_dir = unit(&[0.3, -0.5, 0.8]);
    let s0 = PlantState {
        t_s: 0.0,
        r_eci_m: [7.0e6, 0.0, 0.0],
        v_eci_m_s: [0.0; 3],
        mass_kg: m0,
        dcm_body_eci: dcm_along(&x_dir),
        omega_b_rad_s: [0.0; 3],
    };
    let mut p = Plant::new(&cfg, s0).unwrap();
    run(&mut p, 100.0, 8640, [0.0; 3], [0.0; 3]);
    let s = p.state();
    let t = s.t_s;
    let q = m0 * n0 / c;
    let m = m0 - q * t;
    let dv_want = c * (m0 / m).ln();
    let dx_want = c * t - c * m / q * (m0 / m).ln();
    let dv = dot(&s.v_eci_m_s, &x_dir);
    let dx = dot(&sub(&s.r_eci_m, &[7.0e6, 0.0, 0.0]), &x_dir);
    eprintln!(
        "rocket equation, 10 d at dt 100 s: Δv {dv:.6} m/s (rel err {:.1e}), Δx rel err {:.1e}",
        dv / dv_want - 1.0,
        dx / dx_want - 1.0
    );
    assert!((dv / dv_want - 1.0).abs() < DV_REL_TOL);
    assert!((dx / dx_want - 1.0).abs() < DX_REL_TOL);
}

#[test]
fn thrust_fluctuation_series_and_mass_closed_form_eq54_55() {
    // Truth: eq. 54 evaluated term by term with sin/cos; its integral P(t) against
    // composite Simpson quadrature of the series; the mass from its integral:
    // m = m0 − (m0 n0/c)[t + Σ ã_k (1 − cos kωt)/(kω) + Σ ã_{k+5} sin(kωt)/(kω)].
    const SERIES_REL_TOL: f64 = 1e-14;
    const INTEGRAL_REL_TOL: f64 = 1e-12;
    const MASS_REL_TOL: f64 = 4.0 * f64::EPSILON;
    let mut cfg = central_only();
    let a = [
        0.01, -0.02, 0.005, 0.01, -0.004, 0.015, 0.0, -0.01, 0.008, -0.003,
    ];
    cfg.thrust.fluctuation_coeffs = a;
    cfg.thrust.fluctuation_period_s = 2.0 * 86_400.0;
    let (n0, c, m0) = (
        cfg.thrust.n0_m_s2,
        cfg.thrust.exhaust_velocity_m_s,
        cfg.thrust.reference_mass_kg,
    );
    let w = std::f64::consts::TAU / cfg.thrust.fluctuation_period_s;
    let mut p = Plant::new(&cfg, leo_state([0.0; 3])).unwrap();
    for t in [0.0, 1234.5, 86_400.0, 1.0e6, 4.3e6] {
        let mut want = 1.0;
        for k in 1..=5 {
            let kf = k as f64;
            want += a[k - 1] * (kf * w * t).sin() + a[k + 4] * (kf * w * t).cos();
        }
        let got = p.n0p_m_s2(t) / n0;
        assert!(
            (got / want - 1.0).abs() < SERIES_REL_TOL,
            "t {t}: {got} vs {want}"
        );
    }
    // Simpson over [0, 3 d] with 30000 intervals (error ~ (h ω k)^4 ≈ 1e−15).
    let t_q = 3.0 * 86_400.0;
    let nq = 30_000;
    let hq = t_q / nq as f64;
    let simpson: f64 = (0..=nq)
        .map(|i| {
            let w_i = if i == 0 || i == nq {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            w_i * p.n0p_m_s2(i as f64 * hq)
        })
        .sum::<f64>()
        * hq
        / 3.0;
    let q_err = (p.thrust_integral_m_s(t_q) / simpson - 1.0).abs();
    assert!(q_err < INTEGRAL_REL_TOL, "P(t) vs Simpson: {q_err:e}");
    run(&mut p, 10.0, 8640, [0.0; 3], [0.0; 3]);
    let t = p.state().t_s;
    let mut integral = t;
    for k in 1..=5 {
        let kw = k as f64 * w;
        integral += a[k - 1] * (1.0 - (kw * t).cos()) / kw + a[k + 4] * (kw * t).sin() / kw;
    }
    let m_want = m0 - m0 * n0 / c * integral;
    let err = (p.state().mass_kg / m_want - 1.0).abs();
    eprintln!("fluctuating thrust: P(3 d) vs Simpson rel err {q_err:.1e}; 1 d at dt 10 s: mass rel err {err:.1e}");
    assert!(err < MASS_REL_TOL);
}

#[test]
fn partial_last_step_equals_dividing_step() {
    // Truth: the same flight sampled two ways. 1000 steps of 1 s then one of 0.5 s must
    // land where 2001 steps of 0.5 s land, within the integrator error (measured by step
    // halving, ≪ 1e−6 m here). A run that forgets the partial step (or takes a full one)
    // is ~3.8 km off, so the check can fail.
    const PARTIAL_DR_TOL_M: f64 = 1e-6;
    const PARTIAL_DV_TOL_M_S: f64 = 1e-9;
    let cfg = halving_config();
    let mk = || Plant::new(&cfg, leo_state([1e-3, 2e-3, -1e-3])).unwrap();
    let (tq, hw) = ([1e-3, 0.0, -1e-3], [0.1, 0.2, 0.0]);
    let mut a = mk();
    run(&mut a, 1.0, 1000, tq, hw);
    a.step(0.5, tq, hw).unwrap();
    let mut b = mk();
    run(&mut b, 0.5, 2001, tq, hw);
    let mut wrong = mk();
    run(&mut wrong, 1.0, 1001, tq, hw);
    assert_eq!(a.state().t_s, 1000.5);
    assert_eq!(b.state().t_s, 1000.5);
    let (dr, dv, dq, _) = state_diff(a.state(), b.state());
    let (dr_wrong, _, _, _) = state_diff(wrong.state(), b.state());
    eprintln!("partial last step: |Δr| {dr:.2e} m, |Δv| {dv:.2e} m/s, |ΔR| {dq:.1e}; full last step instead: {dr_wrong:.0} m");
    assert!(
        dr < PARTIAL_DR_TOL_M && dv < PARTIAL_DV_TOL_M_S,
        "dr {dr:e} dv {dv:e}"
    );
    assert!(dr_wrong > 1.0e3);
}

#[test]
fn a_step_prepared_ahead_is_the_unprepared_step_bit_for_bit() {
    // Truth: the same plant stepped without `prepare_step`. The environment is a function
    // of time only, so evaluating it early must not change a bit; a preparation for another
    // length (the run's partial last step), or one left unused, must not either.
    for substeps in [1, 3] {
        let cfg = PlantConfig {
            substeps,
            ..halving_config()
        };
        let mut plain = Plant::new(&cfg, leo_state([1e-3, -2e-3, 5e-4])).unwrap();
        let mut ahead = plain.clone();
        let mut prepared_other = 0;
        for k in 0..2_000u32 {
            let dt = if k % 97 == 96 { 0.37 } else { 1.0 };
            let guess = if k % 13 == 0 { 2.0 } else { dt };
            prepared_other += u32::from(guess != dt);
            ahead.prepare_step(guess);
            if k % 7 == 0 {
                ahead.prepare_step(guess); // prepared twice
            }
            let (tq, h) = ([1e-4, -2e-4, 5e-5], [0.5, 0.0, -0.3]);
            plain.step(dt, tq, h).unwrap();
            ahead.step(dt, tq, h).unwrap();
            assert_eq!(
                plain.state(),
                ahead.state(),
                "substeps {substeps}, step {k} (dt {dt} s, prepared for {guess} s)"
            );
        }
        assert!(prepared_other > 100, "mismatched preparations exercised");
        // Garbage lengths are ignored, not stored.
        ahead.prepare_step(f64::NAN);
        ahead.prepare_step(-1.0);
        plain.step(1.0, [0.0; 3], [0.0; 3]).unwrap();
        ahead.step(1.0, [0.0; 3], [0.0; 3]).unwrap();
        assert_eq!(plain.state(), ahead.state());
    }
}

#[test]
fn substeps_equal_shorter_calls() {
    // Truth: `substeps = 4` with dt = 2 s is by definition four RK4 steps of 0.5 s; the
    // time grid t0 + k dt/4 equals four calls of 0.5 s for these exact binary fractions.
    let cfg4 = PlantConfig {
        substeps: 4,
        ..halving_config()
    };
    let cfg1 = halving_config();
    let mut a = Plant::new(&cfg4, leo_state([1e-3, 0.0, 0.0])).unwrap();
    let mut b = Plant::new(&cfg1, leo_state([1e-3, 0.0, 0.0])).unwrap();
    run(&mut a, 2.0, 50, [1e-3; 3], [0.0; 3]);
    run(&mut b, 0.5, 200, [1e-3; 3], [0.0; 3]);
    assert_eq!(a.state(), b.state());
}

#[test]
fn deterministic_and_cache_transparent() {
    // Truth: the model is a pure function of (config, checkpoint, inputs). Two runs give
    // the same bits, and rebuilding the plant from its checkpoint each step (no cached
    // environment) gives the same bits as stepping one plant. Rebuilding from the bare
    // state re-anchors the closed-form mass: equal to rounding.
    const BARE_REBUILD_REL_TOL: f64 = 1e-13;
    let cfg = halving_config();
    let mut a = Plant::new(&cfg, leo_state([1e-3, 2e-3, 0.0])).unwrap();
    let mut b = Plant::new(&cfg, leo_state([1e-3, 2e-3, 0.0])).unwrap();
    let mut c = Plant::new(&cfg, leo_state([1e-3, 2e-3, 0.0])).unwrap();
    let mut d = Plant::new(&cfg, leo_state([1e-3, 2e-3, 0.0])).unwrap();
    for k in 0..500 {
        let tq = [1e-3 * (k as f64 * 0.1).sin(), 0.0, 2e-4];
        a.step(1.0, tq, [0.0; 3]).unwrap();
        b.step(1.0, tq, [0.0; 3]).unwrap();
        let ck = c.save();
        c = Plant::restore(&cfg, &ck).unwrap();
        c.step(1.0, tq, [0.0; 3]).unwrap();
        let s = *d.state();
        d = Plant::new(&cfg, s).unwrap();
        d.step(1.0, tq, [0.0; 3]).unwrap();
    }
    assert_eq!(a.state(), b.state());
    assert_eq!(a.state(), c.state());
    assert_eq!(a.navigation(), c.navigation());
    let dm = (a.state().mass_kg / d.state().mass_kg - 1.0).abs();
    let dr = norm(&sub(&a.state().r_eci_m, &d.state().r_eci_m)) / norm(&a.state().r_eci_m);
    assert!(
        dm < BARE_REBUILD_REL_TOL && dr < BARE_REBUILD_REL_TOL,
        "{dm:e} {dr:e}"
    );
}

#[test]
fn perturbing_acceleration_is_gradient_of_eq17_in_eci() {
    // Truth: central finite difference, in ECI coordinates, of eq. 17 written with the
    // geographic longitude λ_g = ξ − θ_G (ECEF = R3(θ_G) ECI built with frames::r3), at a
    // high-latitude point and a mid-latitude one, ten hours after the epoch.
    const FD_REL_TOL: f64 = 1e-7;
    let cfg = PlantConfig {
        perturbations: PerturbationConfig {
            moon: false,
            sun: false,
            ..PerturbationConfig::default()
        },
        ..PlantConfig::default()
    };
    let p = Plant::new(&cfg, leo_state([0.0; 3])).unwrap();
    let t = 36_000.0;
    let theta = p.theta_g_rad(t);
    let coeffs = HarmonicCoefficients::egm2008();
    let u = |r: &[f64; 3]| {
        let re = frames::r3(theta) * nalgebra::Vector3::new(r[0], r[1], r[2]);
        geopotential::potential_eq17(
            &coeffs,
            HarmonicSelection::ALL,
            0.0,
            egm2008::GM_M3_S2,
            egm2008::RADIUS_M,
            &[re.x, re.y, re.z],
            false,
        )
    };
    for r in [[1.1e6, 0.9e6, 6.7e6], [-4.0e6, -4.5e6, 3.1e6]] {
        let a = p.perturbing_acceleration_eci(t, &r);
        let h = 10.0;
        let mut fd = [0.0; 3];
        for i in 0..3 {
            let (mut rp, mut rm) = (r, r);
            rp[i] += h;
            rm[i] -= h;
            fd[i] = (u(&rp) - u(&rm)) / (2.0 * h);
        }
        let err = norm(&sub(&a, &fd)) / norm(&fd);
        assert!(err < FD_REL_TOL, "{r:?}: {err:e}");
    }
}

#[test]
fn perturbations_add_up_and_have_the_expected_size() {
    // Truth: eq. 51, the total is the sum of the parts; and order-of-magnitude physics at
    // LEO: J2 ≈ 1e−2 m/s², Moon tidal ≈ 1e−6, Sun tidal ≈ 5e−7 m/s².
    let none = PerturbationConfig::none();
    let one = |f: &dyn Fn(&mut PerturbationConfig)| {
        let mut pc = none.clone();
        f(&mut pc);
        Plant::new(
            &PlantConfig {
                perturbations: pc,
                ..PlantConfig::default()
            },
            leo_state([0.0; 3]),
        )
        .unwrap()
    };
    let parts = [
        one(&|p| p.j2 = true),
        one(&|p| p.j3 = true),
        one(&|p| p.j4 = true),
        one(&|p| p.j22 = true),
        one(&|p| p.j31 = true),
        one(&|p| p.moon = true),
        one(&|p| p.sun = true),
    ];
    let all = Plant::new(&PlantConfig::default(), leo_state([0.0; 3])).unwrap();
    let (t, r) = (5000.0, [3.0e6, 5.0e6, 2.5e6]);
    let mut sum = [0.0; 3];
    let mags: Vec<f64> = parts
        .iter()
        .map(|p| {
            let a = p.perturbing_acceleration_eci(t, &r);
            for i in 0..3 {
                sum[i] += a[i];
            }
            norm(&a)
        })
        .collect();
    let tot = all.perturbing_acceleration_eci(t, &r);
    assert!(norm(&sub(&tot, &sum)) < 1e-15 * norm(&tot));
    eprintln!("|a| at r = {:.0} km: J2 {:.2e}, J3 {:.2e}, J4 {:.2e}, J22 {:.2e}, J31 {:.2e}, Moon {:.2e}, Sun {:.2e} m/s²",
        norm(&r) / 1e3, mags[0], mags[1], mags[2], mags[3], mags[4], mags[5], mags[6]);
    assert!((5e-3..2e-2).contains(&mags[0]));
    assert!((3e-7..3e-6).contains(&mags[5]));
    assert!((1e-7..1.5e-6).contains(&mags[6]));
}

#[test]
fn gravity_gradient_flag_drives_the_body() {
    // Truth: with gg on, a body at rest starts with ω̇ = M_gg/I (Euler's equation at ω = 0),
    // M_gg from plant::rigid_body at the initial state; with gg off it stays at rest. Over
    // dt = 1e−4 s the orbit turns by ~1e−7 rad, which bounds the change of M_gg.
    const GG_START_REL_TOL: f64 = 1e-6;
    let cfg = PlantConfig {
        gravity_gradient: true,
        inertia: constant_inertia(1200.0, 800.0, 600.0),
        ..central_only()
    };
    let s0 = PlantState {
        dcm_body_eci: dcm_along(&[0.3, 1.0, 0.4]),
        ..leo_state([0.0; 3])
    };
    let m = plant::rigid_body::gravity_gradient_torque_b_nm(
        MU,
        &s0.r_eci_m,
        &s0.dcm_body_eci,
        &[1200.0, 800.0, 600.0],
    );
    let mut p = Plant::new(&cfg, s0).unwrap();
    let dt = 1e-4;
    p.step(dt, [0.0; 3], [0.0; 3]).unwrap();
    let w = p.state().omega_b_rad_s;
    let inertia = [1200.0, 800.0, 600.0];
    for i in 0..3 {
        let want = m[i] / inertia[i] * dt;
        assert!(
            (w[i] - want).abs() < GG_START_REL_TOL * want.abs(),
            "axis {i}: {} vs {want}",
            w[i]
        );
    }
    let mut q = Plant::new(
        &PlantConfig {
            gravity_gradient: false,
            ..cfg
        },
        s0,
    )
    .unwrap();
    q.step(dt, [0.0; 3], [0.0; 3]).unwrap();
    assert_eq!(q.state().omega_b_rad_s, [0.0; 3]);
}

#[test]
fn navigation_polar_is_continuous_over_revolutions() {
    // Truth: frames::cartesian_to_polar of the ECI state, with ξ unwrapped: over three
    // revolutions of a circular equatorial LEO ξ grows by ≈ 6π·(t/T) without jumps.
    let mut p = Plant::new(&central_only(), leo_state([0.0; 3])).unwrap();
    p.set_thrust(false);
    let period = std::f64::consts::TAU * (R_LEO_M.powi(3) / MU).sqrt();
    let mut prev = p.navigation().polar[1];
    let n = (3.0 * period / 10.0) as usize;
    for _ in 0..n {
        p.step(10.0, [0.0; 3], [0.0; 3]).unwrap();
        let xi = p.navigation().polar[1];
        assert!(xi > prev && xi - prev < 0.02, "{prev} -> {xi}");
        prev = xi;
    }
    let nav = p.navigation();
    let want = std::f64::consts::TAU * nav.t_s / period;
    assert!(
        (nav.polar[1] - want).abs() < 1e-6,
        "{} vs {want}",
        nav.polar[1]
    );
    assert!((nav.polar[0] - R_LEO_M).abs() < 1e-3 && nav.polar[3].abs() < 1e-6);
    assert_eq!(nav.thrust_accel_m_s2, 0.0);
}

#[test]
fn paper_inertia_rates_vanish_before_the_transfer_ends() {
    // Truth: eq. 50 as printed, I_x = 1200 − 3.92e−4 t, is zero at t = 1200/3.92e−4 s
    // ≈ 35.43 d < 50.33 d. The plant refuses to step past it instead of dividing by ≤ 0.
    let t_zero = 1200.0 / 3.92e-4;
    let mut cfg = central_only();
    // The printed rates (the default is the mass-proportional −3.92e−5, see InertiaConfig).
    cfg.inertia.ix_rate_kg_m2_s = -3.92e-4;
    cfg.inertia.iy_rate_kg_m2_s = -2.61e-4;
    cfg.inertia.iz_rate_kg_m2_s = -2.61e-4;
    let s = PlantState {
        t_s: t_zero - 10.0,
        ..leo_state([0.0; 3])
    };
    let mut p = Plant::new(&cfg, s).unwrap();
    p.step(5.0, [0.0; 3], [0.0; 3]).unwrap();
    let before = *p.state();
    match p.step(10.0, [0.0; 3], [0.0; 3]) {
        Err(PlantError::InertiaNotPositive { axis: 'x', .. }) => {}
        other => panic!("expected InertiaNotPositive, got {other:?}"),
    }
    assert_eq!(
        *p.state(),
        before,
        "a refused step leaves the state unchanged"
    );
    assert!(t_zero / 86_400.0 < 35.5);
}

#[test]
fn invalid_inputs_are_refused() {
    let mut p = Plant::new(&central_only(), leo_state([0.0; 3])).unwrap();
    assert!(matches!(
        p.step(0.0, [0.0; 3], [0.0; 3]),
        Err(PlantError::InvalidStep { .. })
    ));
    assert!(matches!(
        p.step(f64::NAN, [0.0; 3], [0.0; 3]),
        Err(PlantError::InvalidStep { .. })
    ));
    assert!(matches!(
        p.step(1.0, [f64::NAN, 0.0, 0.0], [0.0; 3]),
        Err(PlantError::NonFiniteInput {
            input: "torque_b_nm"
        })
    ));
    assert!(matches!(
        p.step(1.0, [0.0; 3], [0.0, f64::INFINITY, 0.0]),
        Err(PlantError::NonFiniteInput {
            input: "h_wheel_b_nms"
        })
    ));
    assert_eq!(p.state().t_s, 0.0);
    let bad_dcm = PlantState {
        dcm_body_eci: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
        ..leo_state([0.0; 3])
    };
    assert!(matches!(
        Plant::new(&central_only(), bad_dcm),
        Err(PlantError::InvalidState {
            field: "dcm_body_eci",
            ..
        })
    ));
    let bad_cfg = PlantConfig {
        substeps: 0,
        ..PlantConfig::default()
    };
    assert!(matches!(
        Plant::new(&bad_cfg, leo_state([0.0; 3])),
        Err(PlantError::InvalidConfig(e)) if e.key() == "substeps"
    ));
}

#[test]
fn config_toml_round_trip_and_unknown_keys() {
    // Truth: serde round trip of the defaults; deny_unknown_fields rejects a typo.
    let cfg = PlantConfig::default();
    let text = toml::to_string(&cfg).unwrap();
    let back: PlantConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, cfg);
    let partial: PlantConfig = toml::from_str("[perturbations]\nmoon = false\n").unwrap();
    assert!(!partial.perturbations.moon && partial.perturbations.sun && partial.substeps == 1);
    assert!(toml::from_str::<PlantConfig>("[perturbations]\nmoonn = false\n").is_err());
    assert!(toml::from_str::<PlantConfig>("substep = 2\n").is_err());
}

/// The paper's polar equations of motion (eqs. 3–6, a_r = a_t = a_n = 0) with the thrust
/// acceleration of eq. 1, written here independently of the plant and of frames.
fn polar_rate(x: &[f64; 6], t: f64, alpha: f64, beta: f64, n0: f64, c: f64) -> [f64; 6] {
    let [r, _xi, phi, vr, vt, vn] = *x;
    let a = n0 * c / (c - n0 * t);
    let tp = phi.tan();
    [
        vr,
        vt / (r * phi.cos()),
        vn / r,
        -MU / (r * r) + (vt * vt + vn * vn) / r + a * alpha.sin() * beta.cos(),
        vt / r * (vn * tp - vr) + a * alpha.cos() * beta.cos(),
        -vt * vt / r * tp - vr * vn / r + a * beta.sin(),
    ]
}

#[test]
fn cartesian_plant_matches_polar_equations_of_motion() {
    // Truth: eqs. 3–6 with eq. 1 integrated in polar coordinates by a separate RK4 (above),
    // against the Cartesian plant with ideal pointing at the same (α, β), no perturbations,
    // over one day at dt = 1 s from a 30°-inclined LEO. The two differ by their integration errors (≈ 1e−4 m, from
    // the step-halving test) and round-off only.
    const POLAR_POS_TOL_M: f64 = 1e-2;
    const POLAR_VEL_TOL_M_S: f64 = 1e-5;
    let cfg = central_only();
    let (n0, c) = (cfg.thrust.n0_m_s2, cfg.thrust.exhaust_velocity_m_s);
    let (alpha, beta) = (0.1, 0.05);
    let v0 = (MU / R_LEO_M).sqrt();
    // 30° inclination, so that φ sweeps ±30° and the tan φ terms of eqs. 5–6 matter.
    let inc = 30f64.to_radians();
    let x0 = [R_LEO_M, 0.2, 0.0, 0.0, v0 * inc.cos(), v0 * inc.sin()];
    let mut p = Plant::new(
        &cfg,
        PlantState::from_polar(0.0, &x0, 2400.0, dcm_along(&[0.0, 1.0, 0.0]), [0.0; 3]),
    )
    .unwrap();
    p.set_thrust_pointing(ThrustPointing::LocalAngles {
        alpha_rad: alpha,
        beta_rad: beta,
    })
    .unwrap();
    let mut x = x0;
    let h = 1.0;
    for k in 0..86_400 {
        let t = k as f64 * h;
        let add = |x: &[f64; 6], k: &[f64; 6], s: f64| [0, 1, 2, 3, 4, 5].map(|i| x[i] + s * k[i]);
        let k1 = polar_rate(&x, t, alpha, beta, n0, c);
        let k2 = polar_rate(&add(&x, &k1, 0.5 * h), t + 0.5 * h, alpha, beta, n0, c);
        let k3 = polar_rate(&add(&x, &k2, 0.5 * h), t + 0.5 * h, alpha, beta, n0, c);
        let k4 = polar_rate(&add(&x, &k3, h), t + h, alpha, beta, n0, c);
        x = [0, 1, 2, 3, 4, 5]
            .map(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        p.step(h, [0.0; 3], [0.0; 3]).unwrap();
    }
    let y = p.navigation().polar;
    let dpos = [
        y[0] - x[0],
        x[0] * (y[1] - x[1]) * x[2].cos(),
        x[0] * (y[2] - x[2]),
    ];
    let dvel = [y[3] - x[3], y[4] - x[4], y[5] - x[5]];
    eprintln!(
        "Cartesian plant vs polar eqs. 3–6 after 1 d ({:.1} revolutions): Δ(r, r cosφ Δξ, r Δφ) = ({:.2e}, {:.2e}, {:.2e}) m, \
         Δ(v_r, v_t, v_n) = ({:.2e}, {:.2e}, {:.2e}) m/s; r grew by {:.1} km, final φ {:.2}°",
        x[1] / std::f64::consts::TAU,
        dpos[0],
        dpos[1],
        dpos[2],
        dvel[0],
        dvel[1],
        dvel[2],
        (x[0] - R_LEO_M) / 1e3,
        x[2].to_degrees()
    );
    assert!(norm(&dpos) < POLAR_POS_TOL_M && norm(&dvel) < POLAR_VEL_TOL_M_S);
}

#[test]
fn longitude_reference_for_a_restarted_plant() {
    // Truth: a plant rebuilt from a checkpointed state with the checkpoint's ξ as
    // reference reports the same continuous ξ as the plant it replaces.
    let mut a = Plant::new(&central_only(), leo_state([0.0; 3])).unwrap();
    run(&mut a, 10.0, 2000, [0.0; 3], [0.0; 3]);
    let nav = a.navigation();
    assert!(nav.polar[1] > std::f64::consts::TAU * 3.0);
    let mut b = Plant::new(&central_only(), *a.state()).unwrap();
    assert!((b.navigation().polar[1] - nav.polar[1]).abs() > 1.0);
    b.set_longitude_reference(nav.polar[1]);
    assert_eq!(b.navigation().polar[1], nav.polar[1]);
}

#[test]
fn coasting_keeps_mass_and_thrust_resumes_from_it() {
    // Truth: eq. 55 with thrust off gives ṁ = 0; after switching on again the mass follows
    // m_cut − (m̃0 n0/c)(t − t_on) (closed form, ã = 0).
    const MASS_REL_TOL: f64 = 4.0 * f64::EPSILON;
    let cfg = central_only();
    let q = cfg.thrust.reference_mass_kg * cfg.thrust.n0_m_s2 / cfg.thrust.exhaust_velocity_m_s;
    let mut p = Plant::new(&cfg, leo_state([0.0; 3])).unwrap();
    run(&mut p, 1.0, 1000, [0.0; 3], [0.0; 3]);
    p.set_thrust(false);
    let m_cut = p.state().mass_kg;
    run(&mut p, 1.0, 500, [0.0; 3], [0.0; 3]);
    assert_eq!(p.state().mass_kg, m_cut);
    assert_eq!(p.navigation().thrust_accel_m_s2, 0.0);
    p.set_thrust(true);
    let t_on = p.state().t_s;
    run(&mut p, 1.0, 700, [0.0; 3], [0.0; 3]);
    let want = m_cut - q * (p.state().t_s - t_on);
    assert!((p.state().mass_kg / want - 1.0).abs() < MASS_REL_TOL);
    // The checkpoint round-trips through serde and carries the anchor.
    let ck = p.save();
    assert_eq!(ck.mass_anchor_t_s, t_on);
    assert_eq!(ck.mass_anchor_kg, m_cut);
}
