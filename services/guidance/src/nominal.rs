//! The minimum-time nominal (paper eqs. 3–16): first-order necessary conditions solved by
//! indirect shooting with a damped Newton method (docs/vtd-nog.md §2).
//!
//! Unknowns: the initial costates and t_f. The costate ODE is homogeneous and the control
//! depends only on the direction of λ_v, so λ₅(0) = −1 fixes the scale; λ₂ ≡ 0 (ξ is free at
//! t_f). Planar problems shoot on z = (λ₁, λ₄, t_f) against (r_f − R_GEO, v_rf, v_tf − v_GEO);
//! out-of-plane initial states add (λ₃, λ₆) and (φ_f, v_nf). After convergence every costate
//! is rescaled by k = −1/H_t(t_f), so that H_t(t_f) = −1 (the parameter condition, eq. 15,
//! in the closed form μ(τ) = −τH_t).

use nalgebra::{DMatrix, DVector, Vector6};

use crate::dynamics::Model;
use crate::hermite::HermiteTable;
use crate::ode::{Dopri5, OdeError, Tolerances};

/// Integration state: `[x (6), λ (6)]`.
pub type Augmented = [f64; 12];

/// Options of the shooting method.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShootingOptions {
    /// Integrator tolerance (relative and absolute, canonical units).
    pub ode_tol: f64,
    /// Converged when the largest scaled residual is below this.
    pub residual_tol: f64,
    /// Newton iterations allowed.
    pub max_iter: usize,
    /// Forward-difference step on the costate unknowns.
    pub fd_step: f64,
    /// Integrator step budget per canonical time unit of t_f (∞: the integrator's own
    /// limit). An online re-plan sets one: a Newton trial far from the solution can make
    /// the adaptive steps collapse, and such a trial is a failure, not a reason to wait.
    pub max_steps_per_tu: f64,
}

impl Default for ShootingOptions {
    fn default() -> Self {
        Self {
            ode_tol: 1e-12,
            residual_tol: 1e-11,
            max_iter: 30,
            fd_step: 1e-7,
            max_steps_per_tu: f64::INFINITY,
        }
    }
}

/// The shooting did not converge or an integration failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShootingError {
    /// Integration failure.
    #[error(transparent)]
    Ode(#[from] OdeError),
    /// Newton stalled.
    #[error("shooting did not converge after {iterations} iterations (residual {residual:.3e})")]
    NoConvergence {
        /// Iterations done.
        iterations: usize,
        /// Best residual reached.
        residual: f64,
    },
    /// Singular Newton matrix.
    #[error("singular shooting Jacobian at iteration {0}")]
    Singular(usize),
}

/// Right-hand side of the state–costate system in real time (eqs. 3–6, λ̇ = −g_xᵀλ, optimal
/// control from the minimum principle).
pub fn augmented_rhs(model: &Model, t: f64, y: &Augmented, dy: &mut Augmented) {
    let x = Vector6::from_column_slice(&y[0..6]);
    let lam = Vector6::from_column_slice(&y[6..12]);
    let u = Model::optimal_control(&lam);
    let gx = model.g(&x, &u, t);
    let gl = model.costate_rate(&x, &lam, t, &u);
    dy[0..6].copy_from_slice(gx.as_slice());
    dy[6..12].copy_from_slice(gl.as_slice());
}

/// Propagates `[x0, λ0]` from t = 0 to `tf` (canonical), returning the final augmented state.
pub fn propagate(model: &Model, y0: &Augmented, tf: f64, tol: f64) -> Result<Augmented, OdeError> {
    propagate_budget(model, y0, tf, tol, f64::INFINITY)
}

/// [`propagate`] with at most `max_steps_per_tu`·t_f integrator steps (at least 10 000).
pub fn propagate_budget(
    model: &Model,
    y0: &Augmented,
    tf: f64,
    tol: f64,
    max_steps_per_tu: f64,
) -> Result<Augmented, OdeError> {
    let mut f = |t: f64, y: &Augmented, d: &mut Augmented| augmented_rhs(model, t, y, d);
    let mut tols = Tolerances::uniform(tol);
    if max_steps_per_tu.is_finite() {
        let budget = (max_steps_per_tu * tf.abs()).max(10_000.0);
        tols.max_steps = tols.max_steps.min(budget as usize);
    }
    let mut s = Dopri5::new(&mut f, 0.0, *y0, 1e-3, tols);
    s.advance_to(&mut f, tf)?;
    Ok(s.y)
}

/// A converged extremal: initial state, scaled initial costates, t_f (canonical units).
#[derive(Clone, Debug, PartialEq)]
pub struct Extremal {
    /// Initial polar state (canonical).
    pub x0: [f64; 6],
    /// Initial costates scaled so that H_t(t_f) = −1.
    pub lam0: [f64; 6],
    /// Final time [TU].
    pub tf: f64,
    /// Final augmented state (scaled costates).
    pub yf: Augmented,
    /// Largest scaled terminal residual.
    pub residual: f64,
    /// Newton iterations used.
    pub iterations: usize,
    /// H_t(t_f) after scaling (−1 up to round-off).
    pub ht_final: f64,
}

/// Terminal conditions ψ (eq. 9) in canonical units: `[r_f − R_GEO, φ_f, v_rf, v_tf − √(μ/R_GEO), v_nf]`.
pub fn terminal_residual(model: &Model, r_geo: f64, xf: &[f64]) -> [f64; 5] {
    [
        xf[0] - r_geo,
        xf[2],
        xf[3],
        xf[4] - (model.mu / r_geo).sqrt(),
        xf[5],
    ]
}

/// Solves the minimum-time problem from `x0` (canonical) to the circular orbit of radius
/// `r_geo`, starting Newton from the costate guess `lam_guess` (any scale; λ₅ < 0) and
/// `tf_guess`.
pub fn solve(
    model: &Model,
    x0: &[f64; 6],
    r_geo: f64,
    lam_guess: &[f64; 6],
    tf_guess: f64,
    opts: &ShootingOptions,
) -> Result<Extremal, ShootingError> {
    let planar = x0[2] == 0.0 && x0[5] == 0.0 && lam_guess[2] == 0.0 && lam_guess[5] == 0.0;
    // Unknown costate indices and residual indices.
    let lam_idx: &[usize] = if planar { &[0, 3] } else { &[0, 2, 3, 5] };
    let res_idx: &[usize] = if planar { &[0, 2, 3] } else { &[0, 1, 2, 3, 4] };
    let nz = lam_idx.len() + 1;
    let scale = -1.0 / lam_guess[4];
    let mut z = DVector::<f64>::zeros(nz);
    for (k, &i) in lam_idx.iter().enumerate() {
        z[k] = lam_guess[i] * scale;
    }
    z[nz - 1] = tf_guess;

    let build = |z: &DVector<f64>| -> Augmented {
        let mut y = [0.0; 12];
        y[..6].copy_from_slice(x0);
        y[6 + 4] = -1.0;
        for (k, &i) in lam_idx.iter().enumerate() {
            y[6 + i] = z[k];
        }
        y
    };
    let residual = |yf: &Augmented| -> DVector<f64> {
        let r = terminal_residual(model, r_geo, &yf[..6]);
        DVector::from_iterator(res_idx.len(), res_idx.iter().map(|&i| r[i]))
    };

    let mut yf = propagate_budget(
        model,
        &build(&z),
        z[nz - 1],
        opts.ode_tol,
        opts.max_steps_per_tu,
    )?;
    let mut f = residual(&yf);
    let mut iterations = 0;
    while f.amax() > opts.residual_tol {
        if iterations >= opts.max_iter {
            return Err(ShootingError::NoConvergence {
                iterations,
                residual: f.amax(),
            });
        }
        iterations += 1;
        // Jacobian: forward differences in the costates, exact ẋ(t_f) column for t_f.
        let mut jac = DMatrix::<f64>::zeros(nz, nz);
        for k in 0..nz - 1 {
            let mut zp = z.clone();
            zp[k] += opts.fd_step;
            let yp = propagate_budget(
                model,
                &build(&zp),
                zp[nz - 1],
                opts.ode_tol,
                opts.max_steps_per_tu,
            )?;
            let fp = residual(&yp);
            jac.set_column(k, &((fp - &f) / opts.fd_step));
        }
        let mut dyf = [0.0; 12];
        augmented_rhs(model, z[nz - 1], &yf, &mut dyf);
        for (row, &i) in res_idx.iter().enumerate() {
            let comp = [0usize, 2, 3, 4, 5][i];
            jac[(row, nz - 1)] = dyf[comp];
        }
        let step = jac
            .lu()
            .solve(&(-&f))
            .ok_or(ShootingError::Singular(iterations))?;
        // Damped Newton: backtrack on the residual norm.
        let mut lambda = 1.0;
        let f_norm = f.norm();
        loop {
            let zt = &z + &step * lambda;
            let trial = propagate_budget(
                model,
                &build(&zt),
                zt[nz - 1],
                opts.ode_tol,
                opts.max_steps_per_tu,
            );
            if let Ok(yt) = trial {
                let ft = residual(&yt);
                if ft.norm() < f_norm || lambda < 1.0 / 64.0 {
                    z = zt;
                    yf = yt;
                    f = ft;
                    break;
                }
            }
            lambda *= 0.5;
            if lambda < 1.0 / 1024.0 {
                return Err(ShootingError::NoConvergence {
                    iterations,
                    residual: f.amax(),
                });
            }
        }
    }
    // Rescale the costates so that H_t(t_f) = −1.
    let tf = z[nz - 1];
    let ht = hamiltonian_at(model, tf, &yf);
    let k = -1.0 / ht;
    let y0 = build(&z);
    let mut lam0 = [0.0; 6];
    for i in 0..6 {
        lam0[i] = y0[6 + i] * k;
    }
    for v in yf[6..].iter_mut() {
        *v *= k;
    }
    let ht_final = hamiltonian_at(model, tf, &yf);
    Ok(Extremal {
        x0: *x0,
        lam0,
        tf,
        yf,
        residual: f.amax(),
        iterations,
        ht_final,
    })
}

/// H_t = λᵀg at time `t` of the augmented state `y`.
pub fn hamiltonian_at(model: &Model, t: f64, y: &Augmented) -> f64 {
    let x = Vector6::from_column_slice(&y[0..6]);
    let lam = Vector6::from_column_slice(&y[6..12]);
    let u = Model::optimal_control(&lam);
    model.hamiltonian_t(&x, &lam, &u, t)
}

/// Initial guess of docs/vtd-nog.md §2: energy-gradient costates λ ∝ −(μ/r², 0, 0, v) with the
/// small radial component λ₄ = −0.004, and the rocket-equation t_f.
pub fn default_guess(model: &Model, x0: &[f64; 6]) -> [f64; 6] {
    let _ = model;
    let vt = x0[4];
    [-1.0 / (x0[0] * x0[0]) / vt, 0.0, 0.0, -0.004, -1.0, 0.0]
}

/// Samples an extremal on nodes placed `nodes_per_rev` per orbital revolution (spacing
/// Δt = 2π r/(K v_t)), storing `[x, λ]` and their τ-derivatives against τ = t/t_f.
pub fn tabulate(
    model: &Model,
    ext: &Extremal,
    nodes_per_rev: usize,
    tol: f64,
) -> Result<HermiteTable, OdeError> {
    let mut table = HermiteTable::new(12);
    let mut y0 = [0.0; 12];
    y0[..6].copy_from_slice(&ext.x0);
    y0[6..].copy_from_slice(&ext.lam0);
    let mut f = |t: f64, y: &Augmented, d: &mut Augmented| augmented_rhs(model, t, y, d);
    let mut s = Dopri5::new(&mut f, 0.0, y0, 1e-3, Tolerances::uniform(tol));
    let tf = ext.tf;
    let push = |table: &mut HermiteTable, t: f64, y: &Augmented, dy: &Augmented| {
        let mut dtau = [0.0; 12];
        for i in 0..12 {
            dtau[i] = dy[i] * tf;
        }
        table.push(t / tf, y, &dtau);
    };
    push(&mut table, 0.0, &s.y, &s.dy);
    while s.t < tf {
        let dt = std::f64::consts::TAU * s.y[0] / (nodes_per_rev as f64 * s.y[4].abs().max(1e-3));
        let mut t_next = s.t + dt;
        if t_next > tf - 0.25 * dt {
            t_next = tf;
        }
        s.advance_to(&mut f, t_next)?;
        push(&mut table, s.t, &s.y, &s.dy);
    }
    Ok(table)
}
