//! Backward sweep for the VTD-NOG gains (docs/vtd-nog.md §§4–5; paper eqs. 25, 29, 32–34).
//!
//! On [τ_sw, 1] the classical sweep (Hull) of
//! `δλ = Sδx + R dν + m da`, `dψ = Rᵀδx + Q dν + n da`, `dΩ = mᵀδx + nᵀdν + α da`:
//!
//! ```text
//! Ṡ = −SA − AᵀS + SBS − C          S(1) = 0
//! Ṙ = (SB − Aᵀ) R                   R(1) = ψ_xᵀ
//! ṁ = (SB − Aᵀ) m − SD − E          m(1) = 0
//! Q̇ = RᵀBR                          Q(1) = 0
//! ṅ = Rᵀ(Bm − D)                    n(1) = 0
//! α̇ = mᵀBm − 2Dᵀm − F               α(1) = 0
//! ```
//!
//! On [0, τ_sw] the closed (Ŝ, W, γ) system, started from Ŝ = S − UV⁻¹Uᵀ, W = −UV⁻¹Θ,
//! γ = ΘᵀV⁻¹Θ with U = [R m], V = [[Q, n], [nᵀ, α]], Θ = [0₅; 1] (G := ŜD + E):
//!
//! ```text
//! dŜ/dτ = −ŜA − AᵀŜ + ŜBŜ − C − GWᵀ − WGᵀ − F WWᵀ
//! dW/dτ = (ŜB − Aᵀ)W − W(DᵀW) + (G + WF)γ
//! dγ/dτ = −WᵀBW − 2γDᵀW + Fγ²
//! ```
//!
//! The paper's eqs. (32)–(34) cannot be integrated as printed for this problem (Q is
//! exactly singular, so the (m, α) form blows up; docs/vtd-nog.md §5); this is the equivalent
//! closed form. Q⁻¹ is never formed.

use nalgebra::{Matrix6, SMatrix, Vector6};

use crate::dynamics::{second_order, sweep_matrices, Model, SweepMatrices};
use crate::hermite::HermiteTable;
use crate::ode::{Dopri5, OdeError, Tolerances};

/// 6×5 matrix.
pub type Mat65 = SMatrix<f64, 6, 5>;
/// 5×5 matrix.
pub type Mat55 = SMatrix<f64, 5, 5>;
/// 5-vector.
pub type Vec5 = SMatrix<f64, 5, 1>;

/// Length of the packed classical sweep state: S (36), R (30), m (6), Q (25), n (5), α (1).
pub const CLASSICAL_DIM: usize = 103;
/// Length of the packed modified sweep state: Ŝ (36), W (6), γ (1).
pub const MODIFIED_DIM: usize = 43;
/// Indices of the constrained final-state components in ψ (eq. 9): r, φ, v_r, v_t, v_n.
pub const PSI_COMPONENTS: [usize; 5] = [0, 2, 3, 4, 5];

/// Sub-nodes per nominal table interval in the classical table on [τ_sw, 1].
pub const CLASSICAL_REFINE: usize = 8;

/// Classical sweep quantities at one τ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Classical {
    /// S (6×6).
    pub s: Matrix6<f64>,
    /// R (6×5).
    pub r: Mat65,
    /// m (6).
    pub m: Vector6<f64>,
    /// Q (5×5).
    pub q: Mat55,
    /// n (5).
    pub n: Vec5,
    /// α.
    pub alpha: f64,
}

impl Classical {
    /// Boundary values at τ = 1.
    pub fn terminal() -> Self {
        let mut r = Mat65::zeros();
        for (k, &i) in PSI_COMPONENTS.iter().enumerate() {
            r[(i, k)] = 1.0;
        }
        Self {
            s: Matrix6::zeros(),
            r,
            m: Vector6::zeros(),
            q: Mat55::zeros(),
            n: Vec5::zeros(),
            alpha: 0.0,
        }
    }

    /// Packs into a flat array (column-major blocks).
    pub fn pack(&self) -> [f64; CLASSICAL_DIM] {
        let mut y = [0.0; CLASSICAL_DIM];
        y[0..36].copy_from_slice(self.s.as_slice());
        y[36..66].copy_from_slice(self.r.as_slice());
        y[66..72].copy_from_slice(self.m.as_slice());
        y[72..97].copy_from_slice(self.q.as_slice());
        y[97..102].copy_from_slice(self.n.as_slice());
        y[102] = self.alpha;
        y
    }

    /// Unpacks from [`Self::pack`]'s layout.
    pub fn unpack(y: &[f64]) -> Self {
        Self {
            s: Matrix6::from_column_slice(&y[0..36]),
            r: Mat65::from_column_slice(&y[36..66]),
            m: Vector6::from_column_slice(&y[66..72]),
            q: Mat55::from_column_slice(&y[72..97]),
            n: Vec5::from_column_slice(&y[97..102]),
            alpha: y[102],
        }
    }

    /// Time derivative d/dτ given the sweep matrices at τ.
    pub fn rate(&self, sm: &SweepMatrices) -> Self {
        let (a, b, c, d, e, f) = (&sm.a, &sm.b, &sm.c, &sm.d, &sm.e, sm.f);
        let sb = self.s * b;
        let k = sb - a.transpose();
        Self {
            s: -self.s * a - a.transpose() * self.s + sb * self.s - c,
            r: k * self.r,
            m: k * self.m - self.s * d - e,
            q: self.r.transpose() * b * self.r,
            n: self.r.transpose() * (b * self.m - d),
            alpha: (self.m.transpose() * b * self.m)[0] - 2.0 * d.dot(&self.m) - f,
        }
    }

    /// V = [[Q, n], [nᵀ, α]] and U = [R m].
    pub fn u_v(&self) -> (Matrix6<f64>, Matrix6<f64>) {
        let mut u = Matrix6::zeros();
        u.fixed_view_mut::<6, 5>(0, 0).copy_from(&self.r);
        u.set_column(5, &self.m);
        let mut v = Matrix6::zeros();
        v.fixed_view_mut::<5, 5>(0, 0).copy_from(&self.q);
        v.fixed_view_mut::<5, 1>(0, 5).copy_from(&self.n);
        v.fixed_view_mut::<1, 5>(5, 0)
            .copy_from(&self.n.transpose());
        v[(5, 5)] = self.alpha;
        (u, v)
    }

    /// The VTD-NOG gains from the classical quantities: Ŝ = S − UV⁻¹Uᵀ, W = −UV⁻¹Θ,
    /// γ = ΘᵀV⁻¹Θ (docs/vtd-nog.md §5). `None` when V is singular (τ = 1).
    pub fn gains(&self) -> Option<Gains> {
        let (u, v) = self.u_v();
        let vinv = v.try_inverse()?;
        let s_hat = self.s - u * vinv * u.transpose();
        let w = -(u * vinv.column(5));
        Some(Gains {
            s_hat: 0.5 * (s_hat + s_hat.transpose()),
            w,
            gamma: vinv[(5, 5)],
        })
    }
}

/// VTD-NOG gains at one τ: δλ_k = Ŝδx_k − W dΩ_k, da_k = Wᵀδx_k + γ dΩ_k (eqs. 25, 29).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// Ŝ (6×6, symmetric).
    pub s_hat: Matrix6<f64>,
    /// W (6).
    pub w: Vector6<f64>,
    /// γ.
    pub gamma: f64,
}

impl Gains {
    /// Packs into a flat array.
    pub fn pack(&self) -> [f64; MODIFIED_DIM] {
        let mut y = [0.0; MODIFIED_DIM];
        y[0..36].copy_from_slice(self.s_hat.as_slice());
        y[36..42].copy_from_slice(self.w.as_slice());
        y[42] = self.gamma;
        y
    }

    /// Unpacks from [`Self::pack`]'s layout.
    pub fn unpack(y: &[f64]) -> Self {
        Self {
            s_hat: Matrix6::from_column_slice(&y[0..36]),
            w: Vector6::from_column_slice(&y[36..42]),
            gamma: y[42],
        }
    }

    /// d/dτ of the modified sweep given the sweep matrices at τ.
    pub fn rate(&self, sm: &SweepMatrices) -> Self {
        let (a, b, c, d, e, f) = (&sm.a, &sm.b, &sm.c, &sm.d, &sm.e, sm.f);
        let s = &self.s_hat;
        let w = &self.w;
        let g = s * d + e;
        let dtw = d.dot(w);
        Self {
            s_hat: -s * a - a.transpose() * s + s * b * s
                - c
                - g * w.transpose()
                - w * g.transpose()
                - f * w * w.transpose(),
            w: (s * b - a.transpose()) * w - w * dtw + (g + w * f) * self.gamma,
            gamma: -(w.transpose() * b * w)[0] - 2.0 * self.gamma * dtw
                + f * self.gamma * self.gamma,
        }
    }
}

/// Evaluates the nominal `[x, λ]` at τ from its table and the sweep matrices there.
pub fn sweep_matrices_at(
    model: &Model,
    tf: f64,
    nominal: &HermiteTable,
    tau: f64,
) -> SweepMatrices {
    let mut y = [0.0; 12];
    nominal.eval_into(tau, &mut y);
    sweep_matrices_from_point(model, tf, &y, tau)
}

/// Sweep matrices at a nominal point `[x, λ]` (canonical) at τ.
pub fn sweep_matrices_from_point(model: &Model, tf: f64, y: &[f64; 12], tau: f64) -> SweepMatrices {
    let x = Vector6::from_column_slice(&y[0..6]);
    let lam = Vector6::from_column_slice(&y[6..12]);
    let u = Model::optimal_control(&lam);
    let so = second_order(model, &x, &lam, &u, tf, tau);
    // H_uu = a n Λ I > 0 along the nominal; a singular H_uu is a broken nominal.
    sweep_matrices(&so).unwrap_or_else(|| panic!("H_uu singular on the nominal at tau = {tau}"))
}

/// Output of the backward sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepTables {
    /// Classical quantities on [τ_sw, 1] (packed, [`CLASSICAL_DIM`]).
    pub classical: HermiteTable,
    /// Ŝ, W, γ on [0, τ_sw] (packed, [`MODIFIED_DIM`]).
    pub modified: HermiteTable,
    /// Switching time.
    pub tau_sw: f64,
}

/// Integrates the classical sweep from τ = 1 down to `tau_sw` and the modified sweep from
/// `tau_sw` down to 0, storing every node of the nominal table (plus τ_sw).
pub fn run_sweep(
    model: &Model,
    tf: f64,
    nominal: &HermiteTable,
    tau_sw: f64,
    tol: Tolerances,
) -> Result<SweepTables, OdeError> {
    let mut fc = |tau: f64, y: &[f64; CLASSICAL_DIM], dy: &mut [f64; CLASSICAL_DIM]| {
        let sm = sweep_matrices_at(model, tf, nominal, tau);
        *dy = Classical::unpack(y).rate(&sm).pack();
    };
    let mut classical = HermiteTable::new(CLASSICAL_DIM);
    let mut st = Dopri5::new(&mut fc, 1.0, Classical::terminal().pack(), 1e-6, tol);
    classical.push(1.0, &st.y, &st.dy);
    // The final fine-sampling phase evaluates these at arbitrary τ: refine the nominal
    // spacing by CLASSICAL_REFINE.
    let mut prev = 1.0;
    for &tau in nominal.t.iter().rev().filter(|&&t| t < 1.0 && t > tau_sw) {
        for k in 1..=CLASSICAL_REFINE {
            let tk = prev + (tau - prev) * k as f64 / CLASSICAL_REFINE as f64;
            st.advance_to(&mut fc, tk)?;
            classical.push(tk, &st.y, &st.dy);
        }
        prev = tau;
    }
    st.advance_to(&mut fc, tau_sw)?;
    classical.push(tau_sw, &st.y, &st.dy);
    classical.finish();

    let start = Classical::unpack(&st.y).gains().ok_or(OdeError {
        t: tau_sw,
        reason: "V singular at tau_sw",
    })?;
    let mut fm = |tau: f64, y: &[f64; MODIFIED_DIM], dy: &mut [f64; MODIFIED_DIM]| {
        let sm = sweep_matrices_at(model, tf, nominal, tau);
        *dy = Gains::unpack(y).rate(&sm).pack();
    };
    let mut modified = HermiteTable::new(MODIFIED_DIM);
    let mut sm = Dopri5::new(&mut fm, tau_sw, start.pack(), 1e-6, tol);
    modified.push(tau_sw, &sm.y, &sm.dy);
    for &tau in nominal.t.iter().rev().filter(|&&t| t < tau_sw) {
        sm.advance_to(&mut fm, tau)?;
        modified.push(tau, &sm.y, &sm.dy);
    }
    modified.finish();
    Ok(SweepTables {
        classical,
        modified,
        tau_sw,
    })
}
