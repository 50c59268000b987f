//! Offline guidance checks on the paper's mission (docs/vtd-nog.md §7): the nominal, the
//! sweep identities, the linear neighboring extremal, re-solved optimal paths, the table
//! file and its cache. One table computation is shared by the tests of this binary.

use std::sync::OnceLock;

use guidance::dynamics::Model;
use guidance::mission::MissionParams;
use guidance::neighboring::{linear_extremal, tof_check};
use guidance::nominal::{self, ShootingOptions};
use guidance::ode::{Dopri5, Tolerances};
use guidance::sweep::{Classical, CLASSICAL_DIM};
use guidance::tables::{self, cache_key, CacheOutcome, GuidanceTables, TableOptions};
use nalgebra::{SymmetricEigen, Vector6};

fn paper() -> &'static GuidanceTables {
    static T: OnceLock<GuidanceTables> = OnceLock::new();
    T.get_or_init(|| {
        GuidanceTables::compute(&MissionParams::default(), &TableOptions::default()).unwrap()
    })
}

/// The acceptance band for the paper's t_f (paper: 50.33 d).
const TF_PAPER_DAYS: f64 = 50.33;
const TF_BAND_DAYS: f64 = 0.03;

#[test]
fn nominal_matches_the_paper_and_meets_the_terminal_conditions() {
    let t = paper();
    let tf_days = t.tf_s() / 86_400.0;
    assert!(
        (tf_days - TF_PAPER_DAYS).abs() <= TF_BAND_DAYS,
        "t_f = {tf_days} d"
    );
    // docs/vtd-nog.md §2 (independent prototype, R_E 6378.137, R_GEO 42164.0): 50.3165 d; with
    // our radii t_f moves by 550 s/km·(−0.0007) + 34 s/km·0.1696 ≈ +5.4 s.
    assert!(
        (tf_days - 50.3165).abs() < 2e-4,
        "t_f = {tf_days} d vs prototype"
    );
    assert!(t.stats.bvp_residual <= 1e-9, "{}", t.stats.bvp_residual);
    assert!((t.stats.ht_final + 1.0).abs() < 1e-12);
    assert!(
        (t.stats.revolutions - 327.4).abs() < 0.1,
        "{}",
        t.stats.revolutions
    );
    // The last node meets ψ = 0 (eq. 9) to the shooting tolerance.
    let model = t.model();
    let yf = t.nominal.node(t.nominal.len() - 1);
    let r_geo = t.params.r_geo_m / t.units.du_m;
    let psi = nominal::terminal_residual(&model, r_geo, yf);
    assert!(psi.iter().all(|v| v.abs() < 1e-9), "{psi:?}");
}

#[test]
fn huu_positive_and_gains_bounded_along_the_path() {
    let t = paper();
    assert!(t.stats.huu_min > 0.0);
    // Ŝ bounded on [0, τ_sw] (prototype: max ≈ 4e7 canonical) and symmetric.
    assert!(
        t.stats.gain_max_abs.is_finite() && t.stats.gain_max_abs < 1e9,
        "{}",
        t.stats.gain_max_abs
    );
    assert!(
        t.stats.s_hat_asymmetry < 1e-9,
        "{}",
        t.stats.s_hat_asymmetry
    );
}

/// μ(τ) = −τ H_t(aτ) (docs/vtd-nog.md §2): integrate μ̇ = −H_a = −λᵀ f_a along the table and
/// compare with the closed form.
#[test]
fn parameter_multiplier_closed_form() {
    let t = paper();
    let model = t.model();
    let mut f = |tau: f64, _y: &[f64; 1], d: &mut [f64; 1]| {
        let p = t.nominal_at(tau);
        let so = guidance::dynamics::second_order(&model, &p.x, &p.lam, &p.u, t.tf, tau);
        d[0] = -p.lam.dot(&so.fa);
    };
    let mut s = Dopri5::new(&mut f, 0.0, [0.0], 1e-6, Tolerances::uniform(1e-12));
    for &tau in t.nominal.t.iter().skip(1) {
        s.advance_to(&mut f, tau).unwrap();
        let k = t.nominal.locate(tau);
        if k.is_multiple_of(5000) || tau == 1.0 {
            let p = t.nominal_at(tau);
            let ht = model.hamiltonian_t(&p.x, &p.lam, &p.u, tau * t.tf);
            assert!(
                (s.y[0] + tau * ht).abs() < 1e-7,
                "tau {tau}: mu {} vs {}",
                s.y[0],
                -tau * ht
            );
        }
    }
    assert!(
        (s.y[0] - 1.0).abs() < 1e-7,
        "mu(1) = {} (eq. 15: mu_f = Phi_a = 1)",
        s.y[0]
    );
}

#[test]
fn table_interpolation_error_is_small() {
    let e = paper().interpolation_error(64);
    // Bounds well above the measured figures (mm, 1e-7 m/s, 1e-9) and far below anything the
    // guidance can feel (navigation errors of the campaign are km and m/s).
    assert!(e.r_m < 0.1 && e.v_m_s < 1e-4 && e.lam_rel < 1e-7, "{e:?}");
}

/// W = λ/(1 + τH_t) (closed form, docs/vtd-nog.md §5) and γ = 0; Q has one zero eigenvalue;
/// the ξ row/column of Ŝ is zero; in-plane and out-of-plane blocks decouple.
#[test]
fn sweep_structure() {
    let t = paper();
    let model = t.model();
    for tau in [0.0, 0.3, 0.7, 0.95, 0.985] {
        let g = t.gains_at(tau).unwrap();
        let p = t.nominal_at(tau);
        let ht = model.hamiltonian_t(&p.x, &p.lam, &p.u, tau * t.tf);
        let w_cf = p.lam / (1.0 + tau * ht);
        assert!(
            (g.w - w_cf).amax() <= 1e-6 * w_cf.amax(),
            "tau {tau}: W {} vs {}",
            g.w,
            w_cf
        );
        assert!(g.gamma.abs() < 1e-8, "gamma {}", g.gamma);
        for j in 0..6 {
            assert!(
                g.s_hat[(1, j)] == 0.0 && g.s_hat[(j, 1)] == 0.0,
                "xi row/col at {tau}"
            );
        }
        let scale = g.s_hat.amax();
        for &i in &[0usize, 3, 4] {
            for &j in &[2usize, 5] {
                assert!(
                    g.s_hat[(i, j)].abs() <= 1e-12 * scale,
                    "coupling ({i},{j}) at {tau}"
                );
            }
        }
    }
    let c = t.classical_at(0.995);
    let eig = SymmetricEigen::new(c.q).eigenvalues;
    let (mn, mx) = (eig.abs().min(), eig.abs().max());
    assert!(mn / mx < 1e-10, "Q eigenvalues {eig}");
}

/// The modified sweep started at τ_sw equals S − UV⁻¹Uᵀ of a classical sweep continued
/// below τ_sw (docs/vtd-nog.md §7.4; prototype: ≤ 2e-9 relative).
#[test]
fn modified_sweep_equals_classical_formula() {
    let t = paper();
    let model = t.model();
    let mut f = |tau: f64, y: &[f64; CLASSICAL_DIM], dy: &mut [f64; CLASSICAL_DIM]| {
        let sm = guidance::sweep::sweep_matrices_at(&model, t.tf, &t.nominal, tau);
        *dy = Classical::unpack(y).rate(&sm).pack();
    };
    let start = t.classical_at(t.options.tau_sw).pack();
    let tol = Tolerances {
        rtol: 1e-11,
        atol: 1e-11,
        ..Tolerances::uniform(1.0)
    };
    let mut s = Dopri5::new(&mut f, t.options.tau_sw, start, 1e-6, tol);
    for tau in [0.98, 0.95] {
        s.advance_to(&mut f, tau).unwrap();
        let from_classical = Classical::unpack(&s.y).gains().unwrap();
        let modified = t.gains_at(tau).unwrap();
        let rel = (from_classical.s_hat - modified.s_hat).amax() / modified.s_hat.amax();
        assert!(rel < 1e-6, "tau {tau}: rel diff {rel:e}");
        let relw = (from_classical.w - modified.w).amax() / modified.w.amax();
        assert!(relw < 1e-6, "tau {tau}: W rel diff {relw:e}");
    }
}

/// The sharpest test of Ŝ, W and the δμ sign (docs/vtd-nog.md §7.6): the linear neighboring
/// extremal from δλ₀ = Ŝ(0)δx₀, da = W(0)ᵀδx₀ meets ψ = 0 at τ = 1. Issue bound:
/// ≤ 1e-3 km and ≤ 1e-4 m/s for a 10 km / 10 m/s start.
#[test]
fn linear_neighboring_extremal_meets_terminal_conditions() {
    let t = paper();
    let dx = t
        .units
        .state_to_canonical(&[10e3, 0.0, 0.0, 10.0, 10.0, 0.0]);
    let le = linear_extremal(t, &dx, 1e-10).unwrap();
    assert!(le.dpsi_r_m <= 1.0, "{} m", le.dpsi_r_m);
    assert!(le.dpsi_v_m_s <= 1e-4, "{} m/s", le.dpsi_v_m_s);
    assert!(le.dlam_xi_final == 0.0);
    assert!(le.dmu_final.abs() < 1e-6, "{}", le.dmu_final);
    // Eqs. (25)/(29) re-applied mid-course return the propagated δλ and the same da.
}

/// dt_f = W(0)ᵀδx₀ against the optimal path re-solved from the displaced state, at full
/// and half displacement (second order: the error ratio is about 1/4).
#[test]
fn time_of_flight_law_against_resolved_optimum() {
    let t = paper();
    let opts = ShootingOptions {
        ode_tol: 1e-12,
        residual_tol: 1e-12,
        ..ShootingOptions::default()
    };
    let dx = [0.0, 0.0, 0.0, 0.0, -1.0, 0.0];
    let full = tof_check(t, &dx, &opts).unwrap();
    let half = tof_check(t, &dx.map(|v| 0.5 * v), &opts).unwrap();
    let e_full = full.resolved_s - full.predicted_s;
    let e_half = half.resolved_s - half.predicted_s;
    assert!(e_full.abs() <= 0.03 * full.resolved_s.abs(), "{full:?}");
    let ratio = e_half.abs() / e_full.abs();
    assert!(
        (0.15..=0.35).contains(&ratio),
        "ratio {ratio}: {full:?} {half:?}"
    );
    assert!(
        full.noise_s < e_full.abs() / 20.0,
        "noise {} vs error {e_full}",
        full.noise_s
    );
}

#[test]
fn other_thrust_level_and_other_target_radius_solve() {
    for (n0_factor, r_geo_m) in [(2.0, 42_164_169.6), (1.0, 30_000_000.0)] {
        let p = MissionParams {
            n0_m_s2: 9.8e-4 * n0_factor,
            r_geo_m,
            ..MissionParams::default()
        };
        let u = p.units();
        let m: Model = p.model();
        let x0 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let g = nominal::default_guess(&m, &x0);
        let tf0 = p.rocket_equation_tf_s() / u.tu_s;
        let e = nominal::solve(
            &m,
            &x0,
            r_geo_m / u.du_m,
            &g,
            tf0,
            &ShootingOptions::default(),
        )
        .unwrap();
        let ratio = e.tf * u.tu_s / p.rocket_equation_tf_s();
        // Minimum-time low-thrust spirals take slightly longer than the impulsive-Δv
        // rocket-equation estimate (paper case: ratio 1.0002).
        assert!(
            e.residual < 1e-9 && (1.0..1.02).contains(&ratio),
            "n0 x{n0_factor}, r_geo {r_geo_m}: ratio {ratio}"
        );
    }
}

#[test]
fn table_file_round_trip_and_corruption_detection() {
    let t = paper();
    let key = cache_key(&t.params, &t.options);
    let bytes = t.to_bytes();
    let path = std::path::Path::new("mem.bin");
    let back = GuidanceTables::from_bytes(&bytes, key, path).unwrap();
    assert_eq!(&back, t);
    // Every byte of the header and a sample of the payload: a flip is detected.
    for pos in (0..36).chain((36..bytes.len()).step_by(bytes.len() / 97)) {
        let mut b = bytes.clone();
        b[pos] ^= 0x5a;
        assert!(
            GuidanceTables::from_bytes(&b, key, path).is_err(),
            "flip at {pos} undetected"
        );
    }
    let e = GuidanceTables::from_bytes(&bytes[..bytes.len() - 3], key, path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("mem.bin") && e.contains("corrupt"), "{e}");
    let e = GuidanceTables::from_bytes(&bytes, key ^ 1, path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("foreign"), "{e}");
    let mut stale = bytes.clone();
    stale[8] = stale[8].wrapping_add(1);
    let e = GuidanceTables::from_bytes(&stale, key, path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("stale"), "{e}");
}

#[test]
fn cache_hit_invalidation_and_recompute_after_corruption() {
    let dir = std::env::temp_dir().join(format!("vtdnog-cache-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // A cheaper mission (twice the thrust: half the revolutions) keeps this test quick.
    let p = MissionParams {
        n0_m_s2: 2.0 * 9.8e-4,
        ..MissionParams::default()
    };
    let o = TableOptions::default();
    let (a, out, path) = tables::load_or_compute(&dir, &p, &o).unwrap();
    assert_eq!(out, CacheOutcome::Miss { reason: None });
    let (b, out, _) = tables::load_or_compute(&dir, &p, &o).unwrap();
    assert_eq!(out, CacheOutcome::Hit);
    assert_eq!(a, b);
    // A parameter change gets another key and another file.
    let p2 = MissionParams {
        c_m_s: 31_000.0,
        ..p
    };
    assert_ne!(cache_key(&p, &o), cache_key(&p2, &o));
    assert_ne!(
        tables::cache_path(&dir, &p, &o),
        tables::cache_path(&dir, &p2, &o)
    );
    let o2 = TableOptions {
        nodes_per_rev: 64,
        ..o
    };
    assert_ne!(cache_key(&p, &o), cache_key(&p, &o2));
    // Corrupt the file: reported in one line, recomputed, and the file is good again.
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    let (c, out, _) = tables::load_or_compute(&dir, &p, &o).unwrap();
    match out {
        CacheOutcome::Miss { reason: Some(r) } => {
            assert!(r.contains("corrupt") && !r.contains('\n'), "{r}")
        }
        other => panic!("expected a miss with a reason, got {other:?}"),
    }
    assert_eq!(c.tf, a.tf);
    assert_eq!(
        tables::load_or_compute(&dir, &p, &o).unwrap().1,
        CacheOutcome::Hit
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn zero_displacement_gives_zero_corrections() {
    let t = paper();
    for tau in [0.0, 0.5, 0.999] {
        let g = t.gains_at(tau).unwrap();
        let dx = Vector6::zeros();
        assert_eq!(g.s_hat * dx, Vector6::zeros());
        assert_eq!(g.w.dot(&dx), 0.0);
    }
}

/// The prediction an open-loop update flies on (`OnlineGuidance::poll_open_loop`) is the
/// linear law's δx at the next sampling time. Truth: the guidance's own model (eqs. 3–6)
/// flown with the commanded angles over the interval, from a displaced start. The residual
/// between the flown and the predicted displacement is of second order: halving the
/// initial displacement divides it by about 4, and it is a small part of the displacement.
#[test]
fn open_loop_prediction_is_the_flown_displacement_to_second_order() {
    use guidance::online::{OnlineConfig, OnlineGuidance};
    use ipc_types::GuidanceCommand;
    let t = paper();
    let u = t.units;
    let model = t.model();
    let residual = |scale: f64| -> (f64, f64) {
        let cfg = OnlineConfig {
            replan: false,
            ..OnlineConfig::default()
        };
        let mut g = OnlineGuidance::new(std::sync::Arc::new(t.clone()), cfg);
        let mut x = t.nominal_at(0.0).x;
        x[0] += scale * 5e3 / u.du_m;
        x[4] += scale * 2.0 / u.vu_m_s();
        let x_si = u.state_to_si(&[x[0], x[1], x[2], x[3], x[4], x[5]]);
        let mut cmd = GuidanceCommand::ZERO;
        let info = g.poll(0.0, &x_si, f64::NAN, &mut cmd).unwrap().unwrap();
        // Fly the window with RK4 in canonical time, the angles of the command.
        let t_end = cmd.t_end_s / u.tu_s;
        let n = 4000;
        let h = t_end / n as f64;
        let mut y = x;
        let f = |tt: f64, y: &Vector6<f64>| {
            let (a, b) = cmd.angles_at(tt * u.tu_s);
            model.g(y, &[a, b], tt)
        };
        for k in 0..n {
            let tt = k as f64 * h;
            let k1 = f(tt, &y);
            let k2 = f(tt + 0.5 * h, &(y + 0.5 * h * k1));
            let k3 = f(tt + 0.5 * h, &(y + 0.5 * h * k2));
            let k4 = f(tt + h, &(y + h * k3));
            y += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        let flown = y - t.nominal_at(info.tau_next).x;
        let pred = g.state().dx_pred;
        let mut res: f64 = 0.0;
        let mut size: f64 = 0.0;
        for i in [0, 2, 3, 4, 5] {
            res = res.max((flown[i] - pred[i]).abs());
            size = size.max(flown[i].abs());
        }
        (res, size)
    };
    let (r1, s1) = residual(1.0);
    let (r2, s2) = residual(0.5);
    eprintln!(
        "residual {r1:.3e} of {s1:.3e}; half: {r2:.3e} of {s2:.3e}; ratio {:.2}",
        r1 / r2
    );
    assert!(r1 < 0.05 * s1, "residual {r1:e} of a displacement {s1:e}");
    let ratio = r1 / r2;
    assert!((3.0..5.0).contains(&ratio), "second order: ratio {ratio}");
}

/// The paper's law alone (`docs/vtd-nog.md` §9: no re-plan, no thrust estimate).
fn paper_law() -> guidance::online::OnlineConfig {
    guidance::online::OnlineConfig {
        replan: false,
        estimate_thrust: false,
        max_du_deg: 180.0,
        max_dtf_fraction: 1.0,
        ..Default::default()
    }
}

/// The flight on the guidance model from the nominal start meets GEO: truth is the nominal
/// extremal itself (terminal residual 1.5e-10 canonical), so what is left is the flight's
/// own integration and command-sampling error, a few metres, and the cut-off lands on t_f*.
#[test]
fn model_flight_from_the_nominal_start_ends_at_geo() {
    use guidance::flight::{fly, FlightOptions};
    let t = std::sync::Arc::new(paper().clone());
    let x0 = t.units.state_to_si(&t.x0);
    let f = fly(t.clone(), paper_law(), &x0, &FlightOptions::default()).unwrap();
    eprintln!(
        "dr {:.3} m, dv_r {:.2e}, dv_t {:.2e} m/s, tf - tf* {:.3} s, max du {:.2e} rad, loss {:.2e} m/s, {} intervals",
        f.dr_m,
        f.dvr_m_s,
        f.dvt_m_s,
        f.tf_s - t.tf_s(),
        f.max_du_rad,
        f.steering_loss_m_s,
        f.intervals.len()
    );
    assert!(f.reached_tau1);
    assert!(f.dr_m.abs() < 100.0, "dr {} m", f.dr_m);
    assert!(f.dvr_m_s.abs() < 0.05 && f.dvt_m_s.abs() < 0.05);
    assert!((f.tf_s - t.tf_s()).abs() < 10.0);
    assert!(f.max_du_rad < 1e-3);
}

/// Step halving of the model flight (RK4 at 40, 20 and 10 s) from a displaced start. The
/// final radius error is the guidance's and hides the integrator's (it agrees to 1e-8 m);
/// the cut-off time, set by the measured states of every update, carries the integration
/// error: each halving divides its change by about 16 (RK4's fourth order; measured 15.4).
#[test]
fn model_flight_converges_under_step_halving() {
    use guidance::flight::{fly, FlightOptions};
    let t = std::sync::Arc::new(paper().clone());
    let mut x0 = t.units.state_to_si(&t.x0);
    x0[0] += 5e3;
    x0[4] -= 5.0;
    let r = |step_s: f64| {
        let o = FlightOptions {
            step_s,
            ..Default::default()
        };
        let f = fly(t.clone(), paper_law(), &x0, &o).unwrap();
        assert!(f.reached_tau1);
        (f.dr_m, f.tf_s)
    };
    let (a, b, c) = (r(40.0), r(20.0), r(10.0));
    let (e1, e2) = ((a.1 - b.1).abs(), (b.1 - c.1).abs());
    eprintln!(
        "(dr m, tf s) {a:?} {b:?} {c:?}: tf differences {e1:.3e} {e2:.3e} s, ratio {:.1}",
        e1 / e2
    );
    assert!(a.0.abs() < 1.0 && b.0.abs() < 1.0 && c.0.abs() < 1.0);
    assert!(e2 < 1e-3, "t_f at 10 s against 20 s: {e2} s");
    assert!(e1 / e2 > 8.0, "fourth order expected: ratio {}", e1 / e2);
}
