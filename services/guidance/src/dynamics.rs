//! Guidance model of the VTD-NOG: unperturbed polar dynamics of the low-thrust transfer and
//! their first and second derivatives (seed paper eqs. 1, 3–6, 12, 14, 24–28; math
//! specification `docs/vtd-nog.md` §§1–3).
//!
//! State `x = [r, ξ, φ, v_r, v_t, v_n]` (radius, absolute longitude, latitude, radial,
//! transverse and normal velocity components in the rotating frame `(r̂, t̂, n̂)`), control
//! `u = [α, β]` (in-plane and out-of-plane thrust angles, rad), thrust unit vector in
//! `(r̂, t̂, n̂)`: `d(u) = [sinα cosβ, cosα cosβ, sinβ]`.
//!
//! Units: any consistent system (length L, time T). The guidance uses canonical units
//! DU = R_LEO, TU = √(DU³/μ), so `μ = 1`, but `μ` is kept explicit everywhere. Angles are in
//! radians. Costates carry the units implied by `H = λᵀf` being dimensionless per unit τ.
//!
//! Real-time dynamics `dx/dt = g(x, u, t)` are eqs. (3)–(6) with `a_r = a_t = a_n = 0` and the
//! thrust acceleration `n(t) = n₀c/(c − n₀t)` of eq. (1). The τ-domain dynamics (τ = t/t_f,
//! parameter `a = t_f`) are `f(x, u, a, τ) = a·g(x, u, aτ)` (eq. 12), with Hamiltonian
//! `H = λᵀf` (eq. 14).
//!
//! Everything here works on nalgebra static matrices and allocates nothing.

use nalgebra::{Matrix2, Matrix6, SMatrix, SVector, Vector6};

/// 6×2 matrix (state × control), e.g. `∂g/∂u`.
pub type Mat62 = SMatrix<f64, 6, 2>;
/// 2×6 matrix (control × state), e.g. `H_ux`.
pub type Mat26 = SMatrix<f64, 2, 6>;

/// Thrust unit vector `d = [sinα cosβ, cosα cosβ, sinβ]` in `(r̂, t̂, n̂)` and its first and
/// second derivatives with respect to `u = [α, β]`.
#[derive(Clone, Copy, Debug)]
struct ThrustDir {
    /// `d(u)`.
    d: [f64; 3],
    /// `∂d/∂α`.
    d_a: [f64; 3],
    /// `∂d/∂β`.
    d_b: [f64; 3],
    /// `∂²d/∂α²`.
    d_aa: [f64; 3],
    /// `∂²d/∂α∂β`.
    d_ab: [f64; 3],
    /// `∂²d/∂β²`.
    d_bb: [f64; 3],
}

impl ThrustDir {
    fn new(u: &[f64; 2]) -> Self {
        let (sa, ca) = u[0].sin_cos();
        let (sb, cb) = u[1].sin_cos();
        Self {
            d: [sa * cb, ca * cb, sb],
            d_a: [ca * cb, -sa * cb, 0.0],
            d_b: [-sa * sb, -ca * sb, cb],
            d_aa: [-sa * cb, -ca * cb, 0.0],
            d_ab: [-ca * sb, sa * sb, 0.0],
            d_bb: [-sa * cb, -ca * cb, -sb],
        }
    }
}

/// Dot product of the velocity costates `λ_v = (λ₄, λ₅, λ₆)` with a vector in `(r̂, t̂, n̂)`.
fn lam_v_dot(lam: &Vector6<f64>, w: &[f64; 3]) -> f64 {
    lam[3] * w[0] + lam[4] * w[1] + lam[5] * w[2]
}

/// Six-vector `[0, 0, 0, s·w]` (a thrust-like term acting on the velocity rows only).
fn velocity_rows(s: f64, w: &[f64; 3]) -> Vector6<f64> {
    Vector6::new(0.0, 0.0, 0.0, s * w[0], s * w[1], s * w[2])
}

/// Guidance model: the unperturbed polar dynamics of eqs. (3)–(6) with the thrust acceleration
/// of eq. (1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Model {
    /// Gravitational parameter μ (L³/T²) (1 in canonical units).
    pub mu: f64,
    /// Initial thrust acceleration n₀ (L/T²).
    pub n0: f64,
    /// Effective exhaust velocity c (L/T).
    pub c: f64,
}

impl Model {
    /// Thrust acceleration `n(t) = n₀c/(c − n₀t)` (L/T²) at time `t` (T) (eq. 1). Valid for
    /// `t < c/n₀` (before the mass would run out).
    pub fn thrust_acc(&self, t: f64) -> f64 {
        self.n0 * self.c / (self.c - self.n0 * t)
    }

    /// First time derivative of the thrust acceleration, `ṅ = n²/c` (L/T³).
    pub fn thrust_acc_rate(&self, t: f64) -> f64 {
        let n = self.thrust_acc(t);
        n * n / self.c
    }

    /// Second time derivative of the thrust acceleration, `n̈ = 2n³/c²` (L/T⁴).
    pub fn thrust_acc_rate2(&self, t: f64) -> f64 {
        let n = self.thrust_acc(t);
        2.0 * n * n * n / (self.c * self.c)
    }

    /// Real-time dynamics `dx/dt = g(x, u, t)` (eqs. 3–6 with `a_r = a_t = a_n = 0`).
    /// `x = [r, ξ, φ, v_r, v_t, v_n]` (L, rad, rad, L/T, L/T, L/T), `u = [α, β]` (rad),
    /// `t` (T). Returns `[ṙ, ξ̇, φ̇, v̇_r, v̇_t, v̇_n]`.
    pub fn g(&self, x: &Vector6<f64>, u: &[f64; 2], t: f64) -> Vector6<f64> {
        let (r, phi, vr, vt, vn) = (x[0], x[2], x[3], x[4], x[5]);
        let (sphi, cphi) = phi.sin_cos();
        let tphi = sphi / cphi;
        let n = self.thrust_acc(t);
        let d = ThrustDir::new(u).d;
        Vector6::new(
            vr,
            vt / (r * cphi),
            vn / r,
            -self.mu / (r * r) + (vt * vt + vn * vn) / r + n * d[0],
            vt * (vn * tphi - vr) / r + n * d[1],
            -(vt * vt * tphi + vr * vn) / r + n * d[2],
        )
    }

    /// State Jacobian `∂g/∂x` (full 3-D expression, `docs/vtd-nog.md` §3). Rows are
    /// `ṙ, ξ̇, φ̇, v̇_r, v̇_t, v̇_n`, columns `r, ξ, φ, v_r, v_t, v_n`. The thrust term does not
    /// depend on `x`, so the result is independent of `u` and `t`.
    pub fn g_x(&self, x: &Vector6<f64>, _u: &[f64; 2], _t: f64) -> Matrix6<f64> {
        let (r, phi, vr, vt, vn) = (x[0], x[2], x[3], x[4], x[5]);
        let (sphi, cphi) = phi.sin_cos();
        let tphi = sphi / cphi;
        let sec2 = 1.0 / (cphi * cphi);
        let r2 = r * r;
        let w = vn * tphi - vr;
        let mut j = Matrix6::zeros();
        // row 1: ṙ = v_r
        j[(0, 3)] = 1.0;
        // row 2: ξ̇ = v_t/(r cosφ)
        j[(1, 0)] = -vt / (r2 * cphi);
        j[(1, 2)] = vt * sphi * sec2 / r;
        j[(1, 4)] = 1.0 / (r * cphi);
        // row 3: φ̇ = v_n/r
        j[(2, 0)] = -vn / r2;
        j[(2, 5)] = 1.0 / r;
        // row 4: v̇_r = −μ/r² + (v_t² + v_n²)/r + n d₁
        j[(3, 0)] = 2.0 * self.mu / (r2 * r) - (vt * vt + vn * vn) / r2;
        j[(3, 4)] = 2.0 * vt / r;
        j[(3, 5)] = 2.0 * vn / r;
        // row 5: v̇_t = v_t (v_n tanφ − v_r)/r + n d₂
        j[(4, 0)] = -vt * w / r2;
        j[(4, 2)] = vt * vn * sec2 / r;
        j[(4, 3)] = -vt / r;
        j[(4, 4)] = w / r;
        j[(4, 5)] = vt * tphi / r;
        // row 6: v̇_n = −(v_t² tanφ + v_r v_n)/r + n d₃
        j[(5, 0)] = (vt * vt * tphi + vr * vn) / r2;
        j[(5, 2)] = -vt * vt * sec2 / r;
        j[(5, 3)] = -vn / r;
        j[(5, 4)] = -2.0 * vt * tphi / r;
        j[(5, 5)] = -vr / r;
        j
    }

    /// Real-time costate rate `dλ/dt = −(∂g/∂x)ᵀλ` (multiply by `a = t_f` for `dλ/dτ`).
    pub fn costate_rate(
        &self,
        x: &Vector6<f64>,
        lam: &Vector6<f64>,
        t: f64,
        u: &[f64; 2],
    ) -> Vector6<f64> {
        -(self.g_x(x, u, t).transpose() * lam)
    }

    /// Minimum-principle control: thrust opposite the primer vector `λ_v = (λ₄, λ₅, λ₆)`,
    /// `α* = atan2(−λ₄, −λ₅)`, `β* = atan2(−λ₆, √(λ₄² + λ₅²))` (rad). Then `λ_vᵀd = −|λ_v|`.
    pub fn optimal_control(lam: &Vector6<f64>) -> [f64; 2] {
        [
            (-lam[3]).atan2(-lam[4]),
            (-lam[5]).atan2(lam[3].hypot(lam[4])),
        ]
    }

    /// Real-time Hamiltonian `H_t = λᵀg(x, u, t)` (the τ-domain Hamiltonian is `a·H_t`).
    pub fn hamiltonian_t(&self, x: &Vector6<f64>, lam: &Vector6<f64>, u: &[f64; 2], t: f64) -> f64 {
        lam.dot(&self.g(x, u, t))
    }

    /// Control Jacobian `∂g/∂u` (6×2): only the velocity rows, `n(t)·[∂d/∂α, ∂d/∂β]`.
    pub fn g_u(&self, _x: &Vector6<f64>, u: &[f64; 2], t: f64) -> Mat62 {
        let n = self.thrust_acc(t);
        let td = ThrustDir::new(u);
        let mut j = Mat62::zeros();
        j.set_column(0, &velocity_rows(n, &td.d_a));
        j.set_column(1, &velocity_rows(n, &td.d_b));
        j
    }

    /// Explicit time derivative `∂g/∂t = ṅ·[0, 0, 0, d]` (only the thrust term depends on t).
    pub fn g_t(&self, _x: &Vector6<f64>, u: &[f64; 2], t: f64) -> Vector6<f64> {
        velocity_rows(self.thrust_acc_rate(t), &ThrustDir::new(u).d)
    }

    /// Second explicit time derivative `∂²g/∂t² = n̈·[0, 0, 0, d]`.
    pub fn g_tt(&self, _x: &Vector6<f64>, u: &[f64; 2], t: f64) -> Vector6<f64> {
        velocity_rows(self.thrust_acc_rate2(t), &ThrustDir::new(u).d)
    }

    /// `Σᵢ λᵢ ∂²gᵢ/∂x²` (6×6, symmetric), full 3-D expression. The thrust term is independent
    /// of `x` and `λ₁` multiplies the linear `ṙ = v_r`, so only `λ₂..λ₆` contribute.
    pub fn lam_g_xx(
        &self,
        x: &Vector6<f64>,
        lam: &Vector6<f64>,
        _u: &[f64; 2],
        _t: f64,
    ) -> Matrix6<f64> {
        let (r, phi, vr, vt, vn) = (x[0], x[2], x[3], x[4], x[5]);
        let (l2, l3, l4, l5, l6) = (lam[1], lam[2], lam[3], lam[4], lam[5]);
        let (sphi, cphi) = phi.sin_cos();
        let tp = sphi / cphi;
        let sec = 1.0 / cphi;
        let sec2 = sec * sec;
        let (r2, r3) = (r * r, r * r * r);
        let w = vn * tp - vr;
        let mu = self.mu;
        // Indices: 0 r, 1 ξ, 2 φ, 3 v_r, 4 v_t, 5 v_n. ξ does not appear in g: row/column 1 = 0.
        let rr = l2 * 2.0 * vt * sec / r3
            + l3 * 2.0 * vn / r3
            + l4 * (-6.0 * mu / (r3 * r) + 2.0 * (vt * vt + vn * vn) / r3)
            + l5 * 2.0 * vt * w / r3
            - l6 * 2.0 * (vt * vt * tp + vr * vn) / r3;
        let r_phi = -l2 * vt * sec * tp / r2 - l5 * vt * vn * sec2 / r2 + l6 * vt * vt * sec2 / r2;
        let r_vr = (l5 * vt + l6 * vn) / r2;
        let r_vt = (-l2 * sec - 2.0 * l4 * vt - l5 * w + 2.0 * l6 * vt * tp) / r2;
        let r_vn = (-l3 - 2.0 * l4 * vn - l5 * vt * tp + l6 * vr) / r2;
        // d²(secφ)/dφ² = secφ (tan²φ + sec²φ); d(sec²φ)/dφ = 2 sec²φ tanφ.
        let phi_phi =
            l2 * vt * sec * (tp * tp + sec2) / r + 2.0 * sec2 * tp * vt * (l5 * vn - l6 * vt) / r;
        let phi_vt = (l2 * sec * tp + l5 * vn * sec2 - 2.0 * l6 * vt * sec2) / r;
        let phi_vn = l5 * vt * sec2 / r;
        let vr_vt = -l5 / r;
        let vr_vn = -l6 / r;
        let vt_vt = 2.0 * (l4 - l6 * tp) / r;
        let vt_vn = l5 * tp / r;
        let vn_vn = 2.0 * l4 / r;
        let mut h = Matrix6::zeros();
        h[(0, 0)] = rr;
        h[(2, 2)] = phi_phi;
        h[(4, 4)] = vt_vt;
        h[(5, 5)] = vn_vn;
        for &(i, j, v) in &[
            (0, 2, r_phi),
            (0, 3, r_vr),
            (0, 4, r_vt),
            (0, 5, r_vn),
            (2, 4, phi_vt),
            (2, 5, phi_vn),
            (3, 4, vr_vt),
            (3, 5, vr_vn),
            (4, 5, vt_vn),
        ] {
            h[(i, j)] = v;
            h[(j, i)] = v;
        }
        h
    }

    /// `Σᵢ λᵢ ∂²gᵢ/∂u²` (2×2, symmetric) `= n·λ_vᵀ[[d_αα, d_αβ], [d_αβ, d_ββ]]`.
    pub fn lam_g_uu(
        &self,
        _x: &Vector6<f64>,
        lam: &Vector6<f64>,
        u: &[f64; 2],
        t: f64,
    ) -> Matrix2<f64> {
        let n = self.thrust_acc(t);
        let td = ThrustDir::new(u);
        let ab = n * lam_v_dot(lam, &td.d_ab);
        Matrix2::new(
            n * lam_v_dot(lam, &td.d_aa),
            ab,
            ab,
            n * lam_v_dot(lam, &td.d_bb),
        )
    }

    /// `Σᵢ λᵢ ∂²gᵢ/∂x∂u` (6×2). `∂g/∂u = n(t)·[0; ∂d/∂u]` contains no state variable, so
    /// every entry of `∂(g_uᵀλ)/∂x` is zero for this model (checked by finite differences in
    /// the tests); it is kept as a function so that the general sweep formulas use it.
    pub fn lam_g_xu(
        &self,
        _x: &Vector6<f64>,
        _lam: &Vector6<f64>,
        _u: &[f64; 2],
        _t: f64,
    ) -> Mat62 {
        Mat62::zeros()
    }

    /// `λᵀ ∂²g/∂u∂t = ṅ·[λ_vᵀ∂d/∂α, λ_vᵀ∂d/∂β]`.
    pub fn lam_g_ut(
        &self,
        _x: &Vector6<f64>,
        lam: &Vector6<f64>,
        u: &[f64; 2],
        t: f64,
    ) -> SVector<f64, 2> {
        let nd = self.thrust_acc_rate(t);
        let td = ThrustDir::new(u);
        SVector::<f64, 2>::new(nd * lam_v_dot(lam, &td.d_a), nd * lam_v_dot(lam, &td.d_b))
    }
}

/// Second-order quantities in the τ-domain (eq. 12: `f = a·g(x, u, aτ)`, `a = t_f`,
/// `H = λᵀf`), with Hull's definitions (`docs/vtd-nog.md` §3). Subscripts are partial
/// derivatives at fixed τ; `t = aτ`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecondOrder {
    /// `f_x = a·g_x`.
    pub fx: Matrix6<f64>,
    /// `f_u = a·g_u`.
    pub fu: Mat62,
    /// `f_a = g + t·g_t`.
    pub fa: Vector6<f64>,
    /// `H_xx = a·Σλᵢ∂²gᵢ/∂x²`.
    pub hxx: Matrix6<f64>,
    /// `H_xu = a·Σλᵢ∂²gᵢ/∂x∂u` (zero for this model).
    pub hxu: Mat62,
    /// `H_uu = a·Σλᵢ∂²gᵢ/∂u²`.
    pub huu: Matrix2<f64>,
    /// `H_xa = g_xᵀλ + t·(∂g_x/∂t)ᵀλ` (the second term is zero: g_x does not depend on t).
    pub hxa: Vector6<f64>,
    /// `H_ua = g_uᵀλ + t·(∂g_u/∂t)ᵀλ`.
    pub hua: SVector<f64, 2>,
    /// `H_aa = 2τ·λᵀg_t + aτ²·λᵀg_tt`.
    pub haa: f64,
}

/// Evaluates [`SecondOrder`] at state `x`, costate `λ`, control `u` (rad), parameter `a = t_f`
/// (T) and normalised time `τ` (dimensionless), i.e. real time `t = aτ`.
pub fn second_order(
    m: &Model,
    x: &Vector6<f64>,
    lam: &Vector6<f64>,
    u: &[f64; 2],
    a: f64,
    tau: f64,
) -> SecondOrder {
    let t = a * tau;
    let g = m.g(x, u, t);
    let gx = m.g_x(x, u, t);
    let gu = m.g_u(x, u, t);
    let gt = m.g_t(x, u, t);
    let gtt = m.g_tt(x, u, t);
    SecondOrder {
        fx: gx * a,
        fu: gu * a,
        fa: g + gt * t,
        hxx: m.lam_g_xx(x, lam, u, t) * a,
        hxu: m.lam_g_xu(x, lam, u, t) * a,
        huu: m.lam_g_uu(x, lam, u, t) * a,
        // ∂g_x/∂t = 0 (the thrust term does not depend on x).
        hxa: gx.transpose() * lam,
        hua: gu.transpose() * lam + m.lam_g_ut(x, lam, u, t) * t,
        haa: 2.0 * tau * lam.dot(&gt) + a * tau * tau * lam.dot(&gtt),
    }
}

/// Reciprocal-condition threshold below which `H_uu` is treated as singular:
/// `|det H_uu| ≤ HUU_SINGULAR_RCOND · max|H_uu,ij|²` (or any non-finite entry).
pub const HUU_SINGULAR_RCOND: f64 = 1e-12;

/// Matrices A..F of eqs. (26)–(28) in general form (Hull), plus the pieces of the feedback
/// law of eq. (24):
/// `A = f_x − f_u H_uu⁻¹ H_ux`, `B = f_u H_uu⁻¹ f_uᵀ`, `C = H_xx − H_xu H_uu⁻¹ H_ux`,
/// `D = f_a − f_u H_uu⁻¹ H_ua`, `E = H_xa − H_xu H_uu⁻¹ H_ua`, `F = H_aa − H_au H_uu⁻¹ H_ua`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepMatrices {
    /// `A` (6×6).
    pub a: Matrix6<f64>,
    /// `B` (6×6, symmetric).
    pub b: Matrix6<f64>,
    /// `C` (6×6, symmetric).
    pub c: Matrix6<f64>,
    /// `D` (6).
    pub d: Vector6<f64>,
    /// `E` (6).
    pub e: Vector6<f64>,
    /// `F` (scalar).
    pub f: f64,
    /// `H_uu⁻¹` (2×2).
    pub huu_inv: Matrix2<f64>,
    /// `H_ux = H_xuᵀ` (2×6).
    pub hux: Mat26,
    /// `H_ua` (2).
    pub hua: SVector<f64, 2>,
    /// `f_u` (6×2); `H_uλ = f_uᵀ`.
    pub fu: Mat62,
}

/// Builds [`SweepMatrices`] from [`SecondOrder`]; `None` if `H_uu` is singular (see
/// [`HUU_SINGULAR_RCOND`]) or not finite.
pub fn sweep_matrices(so: &SecondOrder) -> Option<SweepMatrices> {
    let h = &so.huu;
    let det = h[(0, 0)] * h[(1, 1)] - h[(0, 1)] * h[(1, 0)];
    let scale = h.amax();
    if !det.is_finite() || !scale.is_finite() || det.abs() <= HUU_SINGULAR_RCOND * scale * scale {
        return None;
    }
    let huu_inv = Matrix2::new(h[(1, 1)], -h[(0, 1)], -h[(1, 0)], h[(0, 0)]) / det;
    let hux: Mat26 = so.hxu.transpose();
    let fu_hi = so.fu * huu_inv; // f_u H_uu⁻¹ (6×2)
    let hxu_hi = so.hxu * huu_inv; // H_xu H_uu⁻¹ (6×2)
    Some(SweepMatrices {
        a: so.fx - fu_hi * hux,
        b: fu_hi * so.fu.transpose(),
        c: so.hxx - hxu_hi * hux,
        d: so.fa - fu_hi * so.hua,
        e: so.hxa - hxu_hi * so.hua,
        f: so.haa - so.hua.dot(&(huu_inv * so.hua)),
        huu_inv,
        hux,
        hua: so.hua,
        fu: so.fu,
    })
}

/// Control correction of eq. (24), `δu = −H_uu⁻¹(H_ux δx + H_ua da + f_uᵀ δλ)` (rad), for state
/// displacement `δx`, costate displacement `δλ` and parameter correction `da = dt_f` (T).
pub fn control_correction(
    sm: &SweepMatrices,
    dx: &Vector6<f64>,
    dlam: &Vector6<f64>,
    da: f64,
) -> [f64; 2] {
    let rhs = sm.hux * dx + sm.hua * da + sm.fu.transpose() * dlam;
    let du = -(sm.huu_inv * rhs);
    [du[0], du[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative central-difference step for first derivatives (truncation ~h², round-off ~ε/h).
    const FD_STEP: f64 = 1e-6;
    /// Tolerance on `max|analytic − FD| / max|FD|` for first derivatives by central
    /// differences with step `FD_STEP` (truncation ~1e-12, round-off ~1e-10).
    const FD_REL_TOL: f64 = 1e-7;
    /// Relative step for second derivatives by second differences of a scalar / vector
    /// (truncation ~h², round-off ~ε/h²).
    const FD2_STEP: f64 = 1e-4;
    /// Tolerance on `max|analytic − FD| / max|FD|` for second derivatives obtained by second
    /// differences with step `FD2_STEP` (truncation ~1e-8, round-off ~1e-8).
    const FD2_REL_TOL: f64 = 1e-6;
    /// Tolerance for identities that hold exactly up to floating-point round-off
    /// (a few ulps accumulated over short sums).
    const ROUNDOFF_REL_TOL: f64 = 1e-14;
    /// Tolerance for linear-algebra identities over 6×6 products (round-off accumulated over
    /// matrix products with entries of mixed size).
    const LINALG_REL_TOL: f64 = 1e-12;
    /// Parameter a = t_f (T) for τ-domain tests (≠ 1).
    const A_TEST: f64 = 7.3;
    /// Normalised time for τ-domain tests.
    const TAU_TEST: f64 = 0.37;

    /// Test model with a thrust large enough for its time derivatives to be resolvable by
    /// finite differences (consistent but non-physical units).
    fn test_model() -> Model {
        Model {
            mu: 1.0,
            n0: 0.05,
            c: 0.4,
        }
    }

    /// Off-plane, off-optimal state.
    fn x_test() -> Vector6<f64> {
        Vector6::new(1.3, 0.7, 0.05, 0.01, 0.85, 0.02)
    }

    /// Costates with all six components nonzero.
    fn lam_test() -> Vector6<f64> {
        Vector6::new(-0.8, 0.3, 0.45, -0.6, -1.1, 0.25)
    }

    /// Control different from the optimal one for `lam_test`.
    const U_TEST: [f64; 2] = [0.4, -0.3];
    /// Test time (T), nonzero.
    const T_TEST: f64 = 2.7;

    /// `max|a − b| / max(max|b|, floor)`.
    fn rel_err<const R: usize, const C: usize>(
        a: &SMatrix<f64, R, C>,
        b: &SMatrix<f64, R, C>,
    ) -> f64 {
        (a - b).amax() / b.amax().max(1e-300)
    }

    fn step(v: f64) -> f64 {
        FD_STEP * v.abs().max(1.0)
    }

    /// Central difference of `g` with respect to the state.
    fn fd_g_x(m: &Model, x: &Vector6<f64>, u: &[f64; 2], t: f64) -> Matrix6<f64> {
        let mut j = Matrix6::zeros();
        for k in 0..6 {
            let h = step(x[k]);
            let (mut xp, mut xm) = (*x, *x);
            xp[k] += h;
            xm[k] -= h;
            j.set_column(k, &((m.g(&xp, u, t) - m.g(&xm, u, t)) / (2.0 * h)));
        }
        j
    }

    #[test]
    fn thrust_acc_matches_eq1_and_derivatives_match_fd() {
        // Truth: eq. (1) directly and central differences in t.
        let m = test_model();
        let n = m.thrust_acc(T_TEST);
        let n_eq1 = 0.05 * 0.4 / (0.4 - 0.05 * T_TEST);
        assert!((n - n_eq1).abs() <= ROUNDOFF_REL_TOL * n_eq1);
        assert!((m.thrust_acc(0.0) - m.n0).abs() <= ROUNDOFF_REL_TOL * m.n0);
        let h = step(T_TEST);
        let fd1 = (m.thrust_acc(T_TEST + h) - m.thrust_acc(T_TEST - h)) / (2.0 * h);
        let fd2 = (m.thrust_acc_rate(T_TEST + h) - m.thrust_acc_rate(T_TEST - h)) / (2.0 * h);
        let e1 = (m.thrust_acc_rate(T_TEST) - fd1).abs() / fd1.abs();
        let e2 = (m.thrust_acc_rate2(T_TEST) - fd2).abs() / fd2.abs();
        println!("n_dot rel err {e1:.2e}, n_ddot rel err {e2:.2e}");
        assert!(e1 <= FD_REL_TOL && e2 <= FD_REL_TOL);
    }

    #[test]
    fn g_matches_cartesian_two_body_with_thrust() {
        // Truth: independent Cartesian model. Position/velocity from the polar state with
        // r̂ = [cφcξ, cφsξ, sφ], t̂ = [−sξ, cξ, 0], n̂ = r̂ × t̂; then
        // d(r_vec, v_vec)/dt = (∂P/∂x)·g must equal (v_vec, −μ r_vec/r³ + n d_eci).
        let m = test_model();
        let x = x_test();
        let to_cart = |x: &Vector6<f64>| -> Vector6<f64> {
            let (sx, cx) = x[1].sin_cos();
            let (sp, cp) = x[2].sin_cos();
            let rh = [cp * cx, cp * sx, sp];
            let th = [-sx, cx, 0.0];
            let nh = [-sp * cx, -sp * sx, cp];
            let mut p = Vector6::zeros();
            for i in 0..3 {
                p[i] = x[0] * rh[i];
                p[3 + i] = x[3] * rh[i] + x[4] * th[i] + x[5] * nh[i];
            }
            p
        };
        let mut jp = Matrix6::zeros();
        for k in 0..6 {
            let h = step(x[k]);
            let (mut xp, mut xm) = (x, x);
            xp[k] += h;
            xm[k] -= h;
            jp.set_column(k, &((to_cart(&xp) - to_cart(&xm)) / (2.0 * h)));
        }
        let lhs = jp * m.g(&x, &U_TEST, T_TEST);
        let p = to_cart(&x);
        let (sx, cx) = x[1].sin_cos();
        let (sp, cp) = x[2].sin_cos();
        let rh = [cp * cx, cp * sx, sp];
        let th = [-sx, cx, 0.0];
        let nh = [-sp * cx, -sp * sx, cp];
        let d = ThrustDir::new(&U_TEST).d;
        let n = m.thrust_acc(T_TEST);
        let r3 = x[0].powi(3);
        let mut rhs = Vector6::zeros();
        for i in 0..3 {
            rhs[i] = p[3 + i];
            rhs[3 + i] = -m.mu * p[i] / r3 + n * (d[0] * rh[i] + d[1] * th[i] + d[2] * nh[i]);
        }
        let e = rel_err(&lhs, &rhs);
        println!("g vs Cartesian rel err {e:.2e}");
        assert!(e <= FD_REL_TOL);
    }

    #[test]
    fn g_x_matches_central_differences() {
        // Truth: central differences of g in x at an off-plane, off-optimal point.
        let m = test_model();
        let x = x_test();
        let e = rel_err(
            &m.g_x(&x, &U_TEST, T_TEST),
            &fd_g_x(&m, &x, &U_TEST, T_TEST),
        );
        println!("g_x rel err {e:.2e}");
        assert!(e <= FD_REL_TOL);
    }

    #[test]
    fn costate_rate_matches_fd_of_hamiltonian() {
        // Truth: dλ/dt = −∂(λᵀg)/∂x by central differences of the scalar H_t.
        let m = test_model();
        let (x, lam) = (x_test(), lam_test());
        let mut fd = Vector6::zeros();
        for k in 0..6 {
            let h = step(x[k]);
            let (mut xp, mut xm) = (x, x);
            xp[k] += h;
            xm[k] -= h;
            fd[k] = -(m.hamiltonian_t(&xp, &lam, &U_TEST, T_TEST)
                - m.hamiltonian_t(&xm, &lam, &U_TEST, T_TEST))
                / (2.0 * h);
        }
        let e = rel_err(&m.costate_rate(&x, &lam, T_TEST, &U_TEST), &fd);
        println!("costate_rate rel err {e:.2e}");
        assert!(e <= FD_REL_TOL);
    }

    #[test]
    fn optimal_control_minimises_hamiltonian_on_grid() {
        // Truth: brute-force minimisation of λᵀg over a (α, β) grid.
        const N_ALPHA: usize = 720;
        const N_BETA: usize = 360;
        /// Round-off slack on H_t comparisons.
        const H_SLACK: f64 = 1e-14;
        let m = test_model();
        let (x, lam) = (x_test(), lam_test());
        let u_opt = Model::optimal_control(&lam);
        let h_opt = m.hamiltonian_t(&x, &lam, &u_opt, T_TEST);
        let (da, db) = (
            2.0 * std::f64::consts::PI / N_ALPHA as f64,
            std::f64::consts::PI / N_BETA as f64,
        );
        let (mut h_min, mut u_min) = (f64::INFINITY, [0.0; 2]);
        for i in 0..N_ALPHA {
            for k in 0..=N_BETA {
                let u = [
                    -std::f64::consts::PI + i as f64 * da,
                    -std::f64::consts::FRAC_PI_2 + k as f64 * db,
                ];
                let h = m.hamiltonian_t(&x, &lam, &u, T_TEST);
                assert!(h_opt <= h + H_SLACK, "grid point {u:?} beats u*");
                if h < h_min {
                    h_min = h;
                    u_min = u;
                }
            }
        }
        assert!((u_min[0] - u_opt[0]).abs() <= da && (u_min[1] - u_opt[1]).abs() <= db);
        // Closed form at the optimum: λ_vᵀd = −|λ_v|.
        let d = ThrustDir::new(&u_opt).d;
        let lam_v_norm = (lam[3] * lam[3] + lam[4] * lam[4] + lam[5] * lam[5]).sqrt();
        assert!((lam_v_dot(&lam, &d) + lam_v_norm).abs() <= H_SLACK);
        println!("u* = {u_opt:?}, grid argmin = {u_min:?}, H* = {h_opt}, grid min = {h_min}");
    }

    /// Central difference of a vector function of time.
    fn fd_t(f: impl Fn(f64) -> Vector6<f64>, t: f64, h: f64) -> Vector6<f64> {
        (f(t + h) - f(t - h)) / (2.0 * h)
    }

    #[test]
    fn g_u_g_t_g_tt_match_central_differences() {
        // Truth: central differences of g in u and t; g_tt also by the second difference of g.
        let m = test_model();
        let x = x_test();
        let mut fd_u = Mat62::zeros();
        for k in 0..2 {
            let h = step(U_TEST[k]);
            let (mut up, mut um) = (U_TEST, U_TEST);
            up[k] += h;
            um[k] -= h;
            fd_u.set_column(
                k,
                &((m.g(&x, &up, T_TEST) - m.g(&x, &um, T_TEST)) / (2.0 * h)),
            );
        }
        let e_u = rel_err(&m.g_u(&x, &U_TEST, T_TEST), &fd_u);
        let ht = step(T_TEST);
        let fd_t1 = fd_t(|t| m.g(&x, &U_TEST, t), T_TEST, ht);
        let e_t = rel_err(&m.g_t(&x, &U_TEST, T_TEST), &fd_t1);
        let fd_tt1 = fd_t(|t| m.g_t(&x, &U_TEST, t), T_TEST, ht);
        let e_tt1 = rel_err(&m.g_tt(&x, &U_TEST, T_TEST), &fd_tt1);
        let h2 = FD2_STEP * T_TEST.abs().max(1.0);
        let fd_tt2 = (m.g(&x, &U_TEST, T_TEST + h2) - m.g(&x, &U_TEST, T_TEST) * 2.0
            + m.g(&x, &U_TEST, T_TEST - h2))
            / (h2 * h2);
        let e_tt2 = rel_err(&m.g_tt(&x, &U_TEST, T_TEST), &fd_tt2);
        println!("g_u {e_u:.2e}, g_t {e_t:.2e}, g_tt (FD of g_t) {e_tt1:.2e}, g_tt (2nd diff of g) {e_tt2:.2e}");
        assert!(e_u <= FD_REL_TOL && e_t <= FD_REL_TOL && e_tt1 <= FD_REL_TOL);
        assert!(e_tt2 <= FD2_REL_TOL);
    }

    #[test]
    fn lam_second_derivatives_match_fd_of_first_derivatives() {
        // Truth: central differences of the analytic first derivatives g_xᵀλ, g_uᵀλ.
        let m = test_model();
        let (x, lam) = (x_test(), lam_test());
        let gx_l = |x: &Vector6<f64>, u: &[f64; 2], t: f64| m.g_x(x, u, t).transpose() * lam;
        let gu_l = |x: &Vector6<f64>, u: &[f64; 2], t: f64| m.g_u(x, u, t).transpose() * lam;
        let mut fd_xx = Matrix6::zeros();
        let mut fd_xu = Mat62::zeros(); // ∂(g_uᵀλ)/∂x, transposed
        for k in 0..6 {
            let h = step(x[k]);
            let (mut xp, mut xm) = (x, x);
            xp[k] += h;
            xm[k] -= h;
            fd_xx.set_column(
                k,
                &((gx_l(&xp, &U_TEST, T_TEST) - gx_l(&xm, &U_TEST, T_TEST)) / (2.0 * h)),
            );
            let col = (gu_l(&xp, &U_TEST, T_TEST) - gu_l(&xm, &U_TEST, T_TEST)) / (2.0 * h);
            fd_xu[(k, 0)] = col[0];
            fd_xu[(k, 1)] = col[1];
        }
        let mut fd_uu = Matrix2::zeros();
        let mut fd_ux = Mat62::zeros(); // ∂(g_xᵀλ)/∂u
        for k in 0..2 {
            let h = step(U_TEST[k]);
            let (mut up, mut um) = (U_TEST, U_TEST);
            up[k] += h;
            um[k] -= h;
            fd_uu.set_column(
                k,
                &((gu_l(&x, &up, T_TEST) - gu_l(&x, &um, T_TEST)) / (2.0 * h)),
            );
            fd_ux.set_column(
                k,
                &((gx_l(&x, &up, T_TEST) - gx_l(&x, &um, T_TEST)) / (2.0 * h)),
            );
        }
        let ht = step(T_TEST);
        let fd_ut = (gu_l(&x, &U_TEST, T_TEST + ht) - gu_l(&x, &U_TEST, T_TEST - ht)) / (2.0 * ht);
        let hxx = m.lam_g_xx(&x, &lam, &U_TEST, T_TEST);
        let hxu = m.lam_g_xu(&x, &lam, &U_TEST, T_TEST);
        let e_xx = rel_err(&hxx, &fd_xx);
        let e_uu = rel_err(&m.lam_g_uu(&x, &lam, &U_TEST, T_TEST), &fd_uu);
        let e_ut = rel_err(&m.lam_g_ut(&x, &lam, &U_TEST, T_TEST), &fd_ut);
        // H_xu is zero: measure absolute FD values against the scale of the other second
        // derivatives, from both orders of differentiation.
        let scale = fd_xx.amax().max(fd_uu.amax());
        let e_xu = (hxu - fd_xu).amax().max((hxu - fd_ux).amax()) / scale;
        let asym = (hxx - hxx.transpose()).amax() / hxx.amax();
        println!("lam_g_xx {e_xx:.2e} (asym {asym:.1e}), lam_g_uu {e_uu:.2e}, lam_g_xu {e_xu:.2e} (abs/scale), lam_g_ut {e_ut:.2e}");
        assert!(
            e_xx <= FD_REL_TOL && e_uu <= FD_REL_TOL && e_ut <= FD_REL_TOL && e_xu <= FD_REL_TOL
        );
        assert_eq!(asym, 0.0);
    }

    /// Number of τ-domain variables z = (x, u, a).
    const NZ: usize = 9;

    /// τ-domain Hamiltonian H = λᵀ a g(x, u, aτ) as a function of z = (x, u, a) at fixed τ.
    fn h_tau(m: &Model, lam: &Vector6<f64>, z: &[f64; NZ], tau: f64) -> f64 {
        let x = Vector6::new(z[0], z[1], z[2], z[3], z[4], z[5]);
        z[8] * m.hamiltonian_t(&x, lam, &[z[6], z[7]], z[8] * tau)
    }

    /// τ-domain dynamics f = a g(x, u, aτ) as a function of z at fixed τ.
    fn f_tau(m: &Model, z: &[f64; NZ], tau: f64) -> Vector6<f64> {
        let x = Vector6::new(z[0], z[1], z[2], z[3], z[4], z[5]);
        m.g(&x, &[z[6], z[7]], z[8] * tau) * z[8]
    }

    #[test]
    fn second_order_matches_fd_of_tau_domain_f_and_h() {
        // Truth: central differences of f = a g(x, u, aτ) (first derivatives) and second
        // differences of the scalar H = λᵀf (all second derivatives, including those in a at
        // fixed τ), at an off-plane, off-optimal point with a ≠ 1.
        let m = test_model();
        let (x, lam) = (x_test(), lam_test());
        let so = second_order(&m, &x, &lam, &U_TEST, A_TEST, TAU_TEST);
        let z0 = [
            x[0], x[1], x[2], x[3], x[4], x[5], U_TEST[0], U_TEST[1], A_TEST,
        ];
        // First derivatives of f.
        let mut jf = SMatrix::<f64, 6, NZ>::zeros();
        for k in 0..NZ {
            let h = step(z0[k]);
            let (mut zp, mut zm) = (z0, z0);
            zp[k] += h;
            zm[k] -= h;
            jf.set_column(
                k,
                &((f_tau(&m, &zp, TAU_TEST) - f_tau(&m, &zm, TAU_TEST)) / (2.0 * h)),
            );
        }
        let fd_fx: Matrix6<f64> = jf.fixed_columns::<6>(0).into_owned();
        let fd_fu: Mat62 = jf.fixed_columns::<2>(6).into_owned();
        let fd_fa: Vector6<f64> = jf.column(8).into_owned();
        // Full Hessian of H in z by second differences.
        let mut hz = SMatrix::<f64, NZ, NZ>::zeros();
        let hs: [f64; NZ] = core::array::from_fn(|k| FD2_STEP * z0[k].abs().max(1.0));
        let h0 = h_tau(&m, &lam, &z0, TAU_TEST);
        for i in 0..NZ {
            for j in 0..NZ {
                hz[(i, j)] = if i == j {
                    let (mut zp, mut zm) = (z0, z0);
                    zp[i] += hs[i];
                    zm[i] -= hs[i];
                    (h_tau(&m, &lam, &zp, TAU_TEST) - 2.0 * h0 + h_tau(&m, &lam, &zm, TAU_TEST))
                        / (hs[i] * hs[i])
                } else {
                    let mut acc = 0.0;
                    for (si, sj, w) in [
                        (1.0, 1.0, 1.0),
                        (1.0, -1.0, -1.0),
                        (-1.0, 1.0, -1.0),
                        (-1.0, -1.0, 1.0),
                    ] {
                        let mut z = z0;
                        z[i] += si * hs[i];
                        z[j] += sj * hs[j];
                        acc += w * h_tau(&m, &lam, &z, TAU_TEST);
                    }
                    acc / (4.0 * hs[i] * hs[j])
                };
            }
        }
        let fd_hxx: Matrix6<f64> = hz.fixed_view::<6, 6>(0, 0).into_owned();
        let fd_hxu: Mat62 = hz.fixed_view::<6, 2>(0, 6).into_owned();
        let fd_huu: Matrix2<f64> = hz.fixed_view::<2, 2>(6, 6).into_owned();
        let fd_hxa: Vector6<f64> = hz.fixed_view::<6, 1>(0, 8).into_owned();
        let fd_hua: SVector<f64, 2> = hz.fixed_view::<2, 1>(6, 8).into_owned();
        let fd_haa = hz[(8, 8)];
        let e = [
            ("f_x", rel_err(&so.fx, &fd_fx), FD_REL_TOL),
            ("f_u", rel_err(&so.fu, &fd_fu), FD_REL_TOL),
            ("f_a", rel_err(&so.fa, &fd_fa), FD_REL_TOL),
            ("H_xx", rel_err(&so.hxx, &fd_hxx), FD2_REL_TOL),
            // H_xu = 0: FD values against the scale of the whole Hessian.
            ("H_xu", (so.hxu - fd_hxu).amax() / hz.amax(), FD2_REL_TOL),
            ("H_uu", rel_err(&so.huu, &fd_huu), FD2_REL_TOL),
            ("H_xa", rel_err(&so.hxa, &fd_hxa), FD2_REL_TOL),
            ("H_ua", rel_err(&so.hua, &fd_hua), FD2_REL_TOL),
            ("H_aa", (so.haa - fd_haa).abs() / fd_haa.abs(), FD2_REL_TOL),
        ];
        for (name, err, tol) in e {
            println!("{name}: rel err {err:.2e} (tol {tol:.0e})");
        }
        for (name, err, tol) in e {
            assert!(err <= tol, "{name}: {err:e} > {tol:e}");
        }
    }

    /// Physical problem data of docs/vtd-nog.md §1 in canonical units (DU = R_LEO,
    /// TU = √(DU³/μ)): returns (model, t_f* in TU).
    fn canonical_model() -> (Model, f64) {
        const MU_KM3_S2: f64 = 398600.4;
        const R_LEO_KM: f64 = 6378.137 + 400.0;
        const N0_KM_S2: f64 = 1e-4 * 9.8e-3;
        const C_KM_S: f64 = 30.0;
        const TF_S: f64 = 4.3473484e6;
        let tu_s = (R_LEO_KM.powi(3) / MU_KM3_S2).sqrt();
        let vu_km_s = R_LEO_KM / tu_s;
        let m = Model {
            mu: 1.0,
            n0: N0_KM_S2 * tu_s * tu_s / R_LEO_KM,
            c: C_KM_S / vu_km_s,
        };
        (m, TF_S / tu_s)
    }

    #[test]
    fn planar_optimal_point_matches_doc_closed_forms() {
        // Truth: planar closed forms of docs/vtd-nog.md §3 (φ = v_n = λ₂ = λ₃ = λ₆ = β = 0,
        // optimal α), typed independently of the general 3-D code.
        let (m, a) = canonical_model();
        let tau = TAU_TEST;
        let t = a * tau;
        let x = Vector6::new(1.3, 0.7, 0.0, 0.01, 0.85, 0.0);
        let lam = Vector6::new(-7646.95, 0.0, 0.0, -51.04, -7589.3, 0.0);
        let u = Model::optimal_control(&lam);
        assert_eq!(u[1], 0.0);
        let so = second_order(&m, &x, &lam, &u, a, tau);
        let sm = sweep_matrices(&so).expect("H_uu = a n Λ I is regular");
        let (r, vr, vt, mu) = (x[0], x[3], x[4], m.mu);
        let (l1, l4, l5) = (lam[0], lam[3], lam[4]);
        let big_l = l4.hypot(l5);
        let (sa, ca) = (-l4 / big_l, -l5 / big_l);
        let n = m.thrust_acc(t);
        let c = m.c;
        // H_uu = a n Λ I, H_ua = 0.
        let huu_cf = Matrix2::identity() * (a * n * big_l);
        let e_huu = rel_err(&so.huu, &huu_cf);
        let e_hua = so.hua.amax() / (n * big_l);
        // B λ = 0.
        let e_bl = (sm.b * lam).amax() / (sm.b.amax() * lam.amax());
        let mut a_cf = Matrix6::zeros();
        for &(i, j, v) in &[
            (0, 3, 1.0),
            (1, 0, -vt / (r * r)),
            (1, 4, 1.0 / r),
            (2, 5, 1.0 / r),
            (3, 0, 2.0 * mu / r.powi(3) - vt * vt / (r * r)),
            (3, 4, 2.0 * vt / r),
            (4, 0, vt * vr / (r * r)),
            (4, 3, -vt / r),
            (4, 4, -vr / r),
            (5, 2, -vt * vt / r),
            (5, 5, -vr / r),
        ] {
            a_cf[(i, j)] = a * v;
        }
        let mut b_cf = Matrix6::zeros();
        let kb = a * n / big_l;
        b_cf[(3, 3)] = kb * ca * ca;
        b_cf[(3, 4)] = -kb * sa * ca;
        b_cf[(4, 3)] = -kb * sa * ca;
        b_cf[(4, 4)] = kb * sa * sa;
        b_cf[(5, 5)] = kb;
        let mut c_cf = Matrix6::zeros();
        for &(i, j, v) in &[
            (
                0,
                0,
                l4 * (-6.0 * mu / r.powi(4) + 2.0 * vt * vt / r.powi(3))
                    - 2.0 * l5 * vt * vr / r.powi(3),
            ),
            (0, 3, l5 * vt / (r * r)),
            (0, 4, -2.0 * l4 * vt / (r * r) + l5 * vr / (r * r)),
            (3, 4, -l5 / r),
            (4, 4, 2.0 * l4 / r),
            (2, 5, l5 * vt / r),
            (5, 5, 2.0 * l4 / r),
        ] {
            c_cf[(i, j)] = a * v;
            c_cf[(j, i)] = a * v;
        }
        let nd = n * n / c;
        let d_cf = Vector6::new(
            vr,
            vt / r,
            0.0,
            -mu / (r * r) + vt * vt / r + n * sa + t * nd * sa,
            -vr * vt / r + n * ca + t * nd * ca,
            0.0,
        );
        let e_cf = Vector6::new(
            l4 * (2.0 * mu / r.powi(3) - vt * vt / (r * r)) + l5 * vt * vr / (r * r),
            0.0,
            0.0,
            l1 - l5 * vt / r,
            2.0 * l4 * vt / r - l5 * vr / r,
            0.0,
        );
        let f_cf = -big_l * (2.0 * tau * n * n / c + 2.0 * a * tau * tau * n.powi(3) / (c * c));
        let errs = [
            ("H_uu", e_huu),
            ("H_ua (abs / nΛ)", e_hua),
            ("B λ (rel)", e_bl),
            ("A", rel_err(&sm.a, &a_cf)),
            ("B", rel_err(&sm.b, &b_cf)),
            ("C", rel_err(&sm.c, &c_cf)),
            ("D", rel_err(&sm.d, &d_cf)),
            ("E", rel_err(&sm.e, &e_cf)),
            ("F", (sm.f - f_cf).abs() / f_cf.abs()),
        ];
        for (name, err) in errs {
            println!("planar {name}: {err:.2e}");
        }
        for (name, err) in errs {
            assert!(err <= ROUNDOFF_REL_TOL, "{name}: {err:e}");
        }
        // Eq. (24) on the planar nominal: δα = −(cosα δλ₄ − sinα δλ₅)/Λ, δβ = −δλ₆/Λ.
        let dx = Vector6::new(1e-3, 2e-3, -3e-4, 4e-4, -5e-4, 6e-4);
        let dlam = Vector6::new(3.0, -2.0, 1.5, -4.0, 2.5, 7.0);
        let du = control_correction(&sm, &dx, &dlam, 0.3);
        let du_cf = [-(ca * dlam[3] - sa * dlam[4]) / big_l, -dlam[5] / big_l];
        let e_du = (du[0] - du_cf[0]).abs().max((du[1] - du_cf[1]).abs())
            / du_cf[0].abs().max(du_cf[1].abs());
        println!("planar δu: {e_du:.2e}");
        assert!(e_du <= ROUNDOFF_REL_TOL);
    }

    #[test]
    fn optimal_control_annihilates_f_u_transpose_lambda_in_3d() {
        // Truth: minimum principle ⇒ H_u = a λᵀg_u = 0 at u*, hence B λ = 0 (3-D, λ₃, λ₆ ≠ 0).
        let m = test_model();
        let (x, lam) = (x_test(), lam_test());
        let u = Model::optimal_control(&lam);
        let so = second_order(&m, &x, &lam, &u, A_TEST, TAU_TEST);
        let hu = so.fu.transpose() * lam;
        let sm = sweep_matrices(&so).expect("H_uu regular at u*");
        let e_hu = hu.amax() / (so.fu.amax() * lam.amax());
        let e_bl = (sm.b * lam).amax() / (sm.b.amax() * lam.amax());
        // H_uu is positive definite at the minimum; closed form (λ_v = −Λ d(u*)):
        // H_uu = a n Λ diag(cos²β*, 1).
        let pd = so.huu[(0, 0)] > 0.0 && so.huu.determinant() > 0.0;
        let big_l = (lam[3] * lam[3] + lam[4] * lam[4] + lam[5] * lam[5]).sqrt();
        let anl = A_TEST * m.thrust_acc(A_TEST * TAU_TEST) * big_l;
        let huu_cf = Matrix2::new(anl * u[1].cos().powi(2), 0.0, 0.0, anl);
        let e_huu = rel_err(&so.huu, &huu_cf);
        println!("3-D u*: H_uu vs a n Λ diag(cos²β, 1): {e_huu:.2e}");
        assert!(e_huu <= ROUNDOFF_REL_TOL);
        println!(
            "3-D u*: |H_u| {e_hu:.2e}, |B λ| {e_bl:.2e}, H_uu = {:?}",
            so.huu
        );
        assert!(e_hu <= ROUNDOFF_REL_TOL && e_bl <= ROUNDOFF_REL_TOL && pd);
    }

    /// Deterministic filler values in [−1, 1] for synthetic matrices.
    fn filler(k: usize) -> f64 {
        (1.7 * k as f64 + 0.3).sin()
    }

    /// Checks that δu of eq. (24) inserted into the variational equations reproduces
    /// eqs. (26)–(28) with A..F, and that it solves the linearised H_u = 0.
    /// Returns the largest relative residual.
    fn eliminated_system_residual(so: &SecondOrder) -> f64 {
        let sm = sweep_matrices(so).expect("regular H_uu");
        let dx = Vector6::from_fn(|i, _| filler(40 + i));
        let dlam = Vector6::from_fn(|i, _| filler(50 + i));
        let da = 0.37;
        let du_arr = control_correction(&sm, &dx, &dlam, da);
        let du = SVector::<f64, 2>::new(du_arr[0], du_arr[1]);
        let hu_lin = so.hxu.transpose() * dx + so.huu * du + so.hua * da + so.fu.transpose() * dlam;
        let lhs26 = so.fx * dx + so.fu * du + so.fa * da;
        let rhs26 = sm.a * dx - sm.b * dlam + sm.d * da;
        let lhs27 = -(so.hxx * dx + so.hxu * du + so.hxa * da + so.fx.transpose() * dlam);
        let rhs27 = -(sm.c * dx) - sm.a.transpose() * dlam - sm.e * da;
        let lhs28 = -(so.hxa.dot(&dx) + so.hua.dot(&du) + so.haa * da + so.fa.dot(&dlam));
        let rhs28 = -sm.e.dot(&dx) - sm.d.dot(&dlam) - sm.f * da;
        let r_hu = hu_lin.amax() / (so.huu * du).amax();
        let r26 = rel_err(&lhs26, &rhs26);
        let r27 = rel_err(&lhs27, &rhs27);
        let r28 = (lhs28 - rhs28).abs() / rhs28.abs();
        let sym = (sm.b - sm.b.transpose()).amax() / sm.b.amax()
            + (sm.c - sm.c.transpose()).amax() / sm.c.amax();
        let inv = (sm.huu_inv * so.huu - Matrix2::identity()).amax();
        println!("residuals: H_u {r_hu:.1e}, (26) {r26:.1e}, (27) {r27:.1e}, (28) {r28:.1e}, sym {sym:.1e}, inv {inv:.1e}");
        r_hu.max(r26).max(r27).max(r28).max(sym).max(inv)
    }

    #[test]
    fn sweep_matrices_reproduce_eliminated_variational_system() {
        // Truth: eqs. (26)–(28) must equal the variational equations δẋ = f_xδx + f_uδu + f_a da,
        // δλ̇ = −(H_xxδx + H_xuδu + H_xa da + f_xᵀδλ), δμ̇ = −(H_axδx + H_auδu + H_aa da + f_aᵀδλ)
        // with δu from eq. (24) (the solution of the linearised H_u = 0).
        // (1) the model at the off-plane, off-optimal point (H_ua ≠ 0, H_xu = 0);
        let m = test_model();
        let so = second_order(&m, &x_test(), &lam_test(), &U_TEST, A_TEST, TAU_TEST);
        assert!(so.hua.amax() > 0.0);
        assert!(eliminated_system_residual(&so) <= LINALG_REL_TOL);
        // (2) a synthetic SecondOrder with H_xu ≠ 0 to exercise every term of the general form.
        let sym6 = Matrix6::from_fn(|i, j| filler(7 * i.max(j) + i.min(j)));
        let syn = SecondOrder {
            fx: Matrix6::from_fn(|i, j| filler(6 * i + j + 100)),
            fu: Mat62::from_fn(|i, j| filler(2 * i + j + 200)),
            fa: Vector6::from_fn(|i, _| filler(i + 300)),
            hxx: sym6,
            hxu: Mat62::from_fn(|i, j| filler(2 * i + j + 400)),
            huu: Matrix2::new(2.0, 0.3, 0.3, 1.5),
            hxa: Vector6::from_fn(|i, _| filler(i + 500)),
            hua: SVector::<f64, 2>::new(0.7, -0.4),
            haa: -0.9,
        };
        assert!(eliminated_system_residual(&syn) <= LINALG_REL_TOL);
    }

    #[test]
    fn sweep_matrices_reject_singular_huu() {
        // Truth: a rank-1 H_uu and an all-zero H_uu (λ_v = 0) have no inverse.
        let m = test_model();
        let mut so = second_order(&m, &x_test(), &lam_test(), &U_TEST, A_TEST, TAU_TEST);
        so.huu = Matrix2::new(1.0, 2.0, 2.0, 4.0);
        assert!(sweep_matrices(&so).is_none());
        let lam0 = Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let so0 = second_order(&m, &x_test(), &lam0, &U_TEST, A_TEST, TAU_TEST);
        assert!(sweep_matrices(&so0).is_none());
        so.huu = Matrix2::new(f64::NAN, 0.0, 0.0, 1.0);
        assert!(sweep_matrices(&so).is_none());
    }

    #[test]
    fn costate_rate_matches_doc_component_formulas() {
        // Truth: the component list of docs/vtd-nog.md §2 typed independently.
        let m = test_model();
        let (x, l) = (x_test(), lam_test());
        let (r, phi, vr, vt, vn) = (x[0], x[2], x[3], x[4], x[5]);
        let (tp, cp, sp) = (phi.tan(), phi.cos(), phi.sin());
        let mu = m.mu;
        let doc = Vector6::new(
            -(-l[1] * vt / (r * r * cp) - l[2] * vn / (r * r)
                + l[3] * (2.0 * mu / r.powi(3) - (vt * vt + vn * vn) / (r * r))
                - l[4] * vt * (vn * tp - vr) / (r * r)
                + l[5] * (vt * vt * tp + vr * vn) / (r * r)),
            0.0,
            -(l[1] * vt * sp / (r * cp * cp) + l[4] * vt * vn / (r * cp * cp)
                - l[5] * vt * vt / (r * cp * cp)),
            -l[0] + l[4] * vt / r + l[5] * vn / r,
            -l[1] / (r * cp) - 2.0 * l[3] * vt / r - l[4] * (vn * tp - vr) / r
                + 2.0 * l[5] * vt * tp / r,
            -l[2] / r - 2.0 * l[3] * vn / r - l[4] * vt * tp / r + l[5] * vr / r,
        );
        let e = rel_err(&m.costate_rate(&x, &l, T_TEST, &U_TEST), &doc);
        println!("costate_rate vs doc §2 rel err {e:.2e}");
        assert!(e <= 1e-14);
    }
}
