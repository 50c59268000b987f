//! Checks of the neighboring-optimal law against independent truths (docs/vtd-nog.md §7):
//! the linear neighboring extremal of eqs. (26)–(28) must meet ψ = 0, and the first-order
//! time-of-flight change Wᵀδx₀ must match the optimal path re-solved from the displaced
//! state, with a second-order (quadratic) error.

use nalgebra::Vector6;

use crate::dynamics::SweepMatrices;
use crate::nominal::{self, ShootingError, ShootingOptions};
use crate::ode::{Dopri5, OdeError, Tolerances};
use crate::tables::GuidanceTables;

/// Right-hand side of the linear neighboring system (eqs. 26–28) in τ, with `da` constant:
/// `y = [δx (6), δλ (6), δμ]`.
pub fn linear_rhs(sm: &SweepMatrices, y: &[f64; 13], da: f64, dy: &mut [f64; 13]) {
    let dx = Vector6::from_column_slice(&y[0..6]);
    let dl = Vector6::from_column_slice(&y[6..12]);
    let ddx = sm.a * dx - sm.b * dl + sm.d * da;
    let ddl = -sm.c * dx - sm.a.transpose() * dl - sm.e * da;
    dy[0..6].copy_from_slice(ddx.as_slice());
    dy[6..12].copy_from_slice(ddl.as_slice());
    dy[12] = -sm.e.dot(&dx) - sm.d.dot(&dl) - sm.f * da;
}

/// Result of propagating the linear neighboring extremal from τ = 0 to 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearExtremal {
    /// δx(1) (canonical).
    pub dx_final: [f64; 6],
    /// δμ(1).
    pub dmu_final: f64,
    /// δλ_ξ(1) (must stay 0).
    pub dlam_xi_final: f64,
    /// da = dt_f [TU].
    pub da: f64,
    /// Largest position-like terminal miss: max(|δr_f|, R_GEO·|δφ_f|) [m].
    pub dpsi_r_m: f64,
    /// Largest velocity terminal miss: max(|δv_rf|, |δv_tf|, |δv_nf|) [m/s].
    pub dpsi_v_m_s: f64,
}

/// Starts eqs. (26)–(28) at τ = 0 with δλ₀ = Ŝ(0)δx₀, da = W(0)ᵀδx₀ (δμ₀ = 0) and
/// integrates to τ = 1. `dx0` is canonical.
pub fn linear_extremal(
    t: &GuidanceTables,
    dx0: &[f64; 6],
    tol: f64,
) -> Result<LinearExtremal, OdeError> {
    let g = t.gains_at(0.0).ok_or(OdeError {
        t: 0.0,
        reason: "no gains at tau = 0",
    })?;
    let dx = Vector6::from_column_slice(dx0);
    let dl = g.s_hat * dx;
    let da = g.w.dot(&dx);
    let mut y0 = [0.0; 13];
    y0[0..6].copy_from_slice(dx0);
    y0[6..12].copy_from_slice(dl.as_slice());
    let mut f = |tau: f64, y: &[f64; 13], dy: &mut [f64; 13]| {
        let sm = t.sweep_matrices_at(tau);
        linear_rhs(&sm, y, da, dy);
    };
    let tol = Tolerances {
        rtol: tol,
        atol: tol * 1e-3,
        ..Tolerances::uniform(tol)
    };
    let mut s = Dopri5::new(&mut f, 0.0, y0, 1e-6, tol);
    // Advance node by node so the integrator never steps across many revolutions.
    for &tau in t.nominal.t.iter().skip(1) {
        s.advance_to(&mut f, tau)?;
    }
    let u = t.units;
    let r_geo = t.params.r_geo_m / u.du_m;
    let dxf: [f64; 6] = s.y[0..6].try_into().unwrap_or([0.0; 6]);
    let dpsi_r_m = dxf[0].abs().max(r_geo * dxf[2].abs()) * u.du_m;
    let vu = u.vu_m_s();
    let dpsi_v_m_s = dxf[3].abs().max(dxf[4].abs()).max(dxf[5].abs()) * vu;
    Ok(LinearExtremal {
        dx_final: dxf,
        dmu_final: s.y[12],
        dlam_xi_final: s.y[7],
        da,
        dpsi_r_m,
        dpsi_v_m_s,
    })
}

/// Fraction of the first-order costate change Ŝδx₀ added to the nominal costates in the
/// re-solve guess.
pub const GUESS_GAIN: f64 = 0.0;

/// Predicted against re-solved time-of-flight change for one initial displacement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TofCheck {
    /// Predicted dt_f = W(0)ᵀδx₀ [s].
    pub predicted_s: f64,
    /// Re-solved t_f' − t_f* [s].
    pub resolved_s: f64,
    /// |re-solved(tol) − re-solved(tol/10)| [s]: the numerical noise of `resolved_s`.
    pub noise_s: f64,
    /// [rad] the first command correction δα(0) of eq. 24 with δλ₀ = Ŝ(0)δx₀ (eq. 29).
    pub dalpha0_pred_rad: f64,
    /// [rad] α(0) of the re-solved optimal path minus the nominal's α*(0).
    pub dalpha0_resolved_rad: f64,
    /// [rad] |α(0) re-solved at tol − at tol/10|: the numerical noise of
    /// `dalpha0_resolved_rad` (the shooting over 327 revolutions is ill-conditioned).
    pub dalpha0_noise_rad: f64,
}

/// Re-solves the minimum-time problem from `x0* + dx0` (SI displacement: m, rad, m/s) and
/// compares its t_f change with the first-order prediction.
pub fn tof_check(
    t: &GuidanceTables,
    dx0_si: &[f64; 6],
    opts: &ShootingOptions,
) -> Result<TofCheck, ShootingError> {
    let u = t.units;
    let dx0 = u.state_to_canonical(dx0_si);
    let g = t.gains_at(0.0).ok_or(ShootingError::Singular(0))?;
    let dx = Vector6::from_column_slice(&dx0);
    let predicted = g.w.dot(&dx);
    let mut x0 = t.x0;
    for i in 0..6 {
        x0[i] += dx0[i];
    }
    let lam_guess: Vector6<f64> = Vector6::from_column_slice(&t.lam0) + g.s_hat * dx * GUESS_GAIN;
    let mut guess = [0.0; 6];
    guess.copy_from_slice(lam_guess.as_slice());
    let model = t.model();
    let r_geo = t.params.r_geo_m / u.du_m;
    let a = nominal::solve(&model, &x0, r_geo, &guess, t.tf + predicted, opts)?;
    let fine = ShootingOptions {
        ode_tol: opts.ode_tol * 0.1,
        ..*opts
    };
    let b = nominal::solve(&model, &x0, r_geo, &a.lam0, a.tf, &fine)?;
    let sm = t.sweep_matrices_at(0.0);
    let du = crate::dynamics::control_correction(&sm, &dx, &(g.s_hat * dx), predicted);
    let alpha0 = |lam: &[f64; 6]| {
        crate::dynamics::Model::optimal_control(&Vector6::from_column_slice(lam))[0]
    };
    let a_res = alpha0(&b.lam0);
    let a_nom = t.nominal_at(0.0).u[0];
    let wrap = |d: f64| {
        (d + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
    };
    Ok(TofCheck {
        predicted_s: predicted * u.tu_s,
        resolved_s: (b.tf - t.tf) * u.tu_s,
        noise_s: (a.tf - b.tf).abs() * u.tu_s,
        dalpha0_pred_rad: du[0],
        dalpha0_resolved_rad: wrap(a_res - a_nom),
        dalpha0_noise_rad: wrap(a_res - alpha0(&a.lam0)).abs(),
    })
}
