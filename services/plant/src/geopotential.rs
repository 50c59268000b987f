//! Geopotential harmonics J2, J3, J4, J22, J31 (paper eqs. 17–18), EGM2008 coefficients.
//!
//! Eq. 17 with the `μ/r` factor restored in its tesseral sum (`docs/plant-models.md`, pitfall 1):
//!
//! `U = μ/r − (μ/r) Σ_l (R/r)^l J_l P_l0(sin φ) + (μ/r) Σ_l Σ_m (R/r)^l J_lm P_lm(sin φ) cos m(λ_g − λ_lm)`
//!
//! with associated Legendre functions **without** the Condon–Shortley phase (pitfall 2).
//! Writing `C_lm = J_lm cos mλ_lm`, `S_lm = J_lm sin mλ_lm`, `C_l0 = −J_l`, each degree is
//! `(μ/r)(R/r)^l Σ_m P_lm (C_lm cos mλ + S_lm sin mλ) = μ R^l W_l(x, y, z) / r^(2l+1)`, where
//! `W_l` is a homogeneous harmonic polynomial of degree `l` in the ECEF coordinates
//! (a solid harmonic). The gradient (eq. 18) is then evaluated in Cartesian form,
//! `∇(W_l / r^(2l+1)) = ∇W_l / r^(2l+1) − (2l+1) W_l r / r^(2l+3)`: one square root and one
//! division per evaluation, no trigonometry. [`potential_eq17`] is the literal spherical
//! form of eq. 17 (recurrence Legendre functions, `sin φ`, `λ_g`), kept as the independent
//! reference the tests compare against.

/// EGM2008 (tide-free, fully normalized) coefficients used by the paper's cut
/// `|J| > 1e−6`, with the model's own GM and reference radius.
pub mod egm2008 {
    /// (m³/s²) GM of EGM2008 (398600.4415 km³/s²).
    pub const GM_M3_S2: f64 = 3.986_004_415e14;
    /// (m) reference radius of EGM2008 (6378.1363 km).
    pub const RADIUS_M: f64 = 6_378_136.3;
    /// C̄20.
    pub const C20_BAR: f64 = -4.84165143790815e-4;
    /// C̄30.
    pub const C30_BAR: f64 = 9.57161207093473e-7;
    /// C̄40.
    pub const C40_BAR: f64 = 5.39965866638991e-7;
    /// C̄22.
    pub const C22_BAR: f64 = 2.43938357328313e-6;
    /// S̄22.
    pub const S22_BAR: f64 = -1.40027370385934e-6;
    /// C̄31.
    pub const C31_BAR: f64 = 2.03046201047864e-6;
    /// S̄31.
    pub const S31_BAR: f64 = 2.48200415856872e-7;
}

/// Normalization factor `N_lm = sqrt((2 − δ_m0)(2l+1)(l−m)!/(l+m)!)`, so that the
/// un-normalized coefficient is `C_lm = N_lm C̄_lm`.
pub fn normalization_factor(l: u32, m: u32) -> f64 {
    let fact = |n: u32| (1..=n).fold(1.0_f64, |a, k| a * k as f64);
    let delta = if m == 0 { 1.0 } else { 2.0 };
    (delta * (2 * l + 1) as f64 * fact(l - m) / fact(l + m)).sqrt()
}

/// Un-normalized coefficients in the paper's form (eq. 17).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HarmonicCoefficients {
    /// J2 = −C20.
    pub j2: f64,
    /// J3 = −C30.
    pub j3: f64,
    /// J4 = −C40.
    pub j4: f64,
    /// J22 = hypot(C22, S22).
    pub j22: f64,
    /// (rad) λ22 = atan2(S22, C22)/2.
    pub lambda22_rad: f64,
    /// J31 = hypot(C31, S31).
    pub j31: f64,
    /// (rad) λ31 = atan2(S31, C31).
    pub lambda31_rad: f64,
}

impl HarmonicCoefficients {
    /// The EGM2008 values, un-normalized from the C̄/S̄ table.
    pub fn egm2008() -> Self {
        use egm2008::*;
        let (c22, s22) = (
            normalization_factor(2, 2) * C22_BAR,
            normalization_factor(2, 2) * S22_BAR,
        );
        let (c31, s31) = (
            normalization_factor(3, 1) * C31_BAR,
            normalization_factor(3, 1) * S31_BAR,
        );
        Self {
            j2: -normalization_factor(2, 0) * C20_BAR,
            j3: -normalization_factor(3, 0) * C30_BAR,
            j4: -normalization_factor(4, 0) * C40_BAR,
            j22: c22.hypot(s22),
            lambda22_rad: s22.atan2(c22) / 2.0,
            j31: c31.hypot(s31),
            lambda31_rad: s31.atan2(c31),
        }
    }
}

/// Which of the five terms are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HarmonicSelection {
    /// J2.
    pub j2: bool,
    /// J3.
    pub j3: bool,
    /// J4.
    pub j4: bool,
    /// J22.
    pub j22: bool,
    /// J31.
    pub j31: bool,
}

impl HarmonicSelection {
    /// All five terms.
    pub const ALL: Self = Self {
        j2: true,
        j3: true,
        j4: true,
        j22: true,
        j31: true,
    };
    /// True when at least one term is on.
    pub fn any(&self) -> bool {
        self.j2 || self.j3 || self.j4 || self.j22 || self.j31
    }
}

/// The perturbing part of the geopotential (everything but `μ/r`), ready to evaluate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geopotential {
    gm_m3_s2: f64,
    radius_m: f64,
    inv_radius_m: f64,
    /// Selected coefficients (zero when off), un-normalized.
    j2: f64,
    j3: f64,
    j4: f64,
    c22: f64,
    s22: f64,
    c31: f64,
    s31: f64,
    deg2: bool,
    deg3: bool,
    deg4: bool,
}

impl Geopotential {
    /// Builds the selected terms of `coeffs` with the harmonics' GM (m³/s²) and
    /// reference radius (m).
    pub fn new(
        coeffs: &HarmonicCoefficients,
        sel: HarmonicSelection,
        gm_m3_s2: f64,
        radius_m: f64,
    ) -> Self {
        let on = |b: bool, v: f64| if b { v } else { 0.0 };
        let (s2l, c2l) = (2.0 * coeffs.lambda22_rad).sin_cos();
        let (s1l, c1l) = coeffs.lambda31_rad.sin_cos();
        Self {
            gm_m3_s2,
            radius_m,
            inv_radius_m: 1.0 / radius_m,
            j2: on(sel.j2, coeffs.j2),
            j3: on(sel.j3, coeffs.j3),
            j4: on(sel.j4, coeffs.j4),
            c22: on(sel.j22, coeffs.j22 * c2l),
            s22: on(sel.j22, coeffs.j22 * s2l),
            c31: on(sel.j31, coeffs.j31 * c1l),
            s31: on(sel.j31, coeffs.j31 * s1l),
            deg2: sel.j2 || sel.j22,
            deg3: sel.j3 || sel.j31,
            deg4: sel.j4,
        }
    }

    /// (m²/s²) perturbing potential (eq. 17 without `μ/r`) at `r_ecef_m` (m).
    pub fn potential_ecef(&self, r_ecef_m: &[f64; 3]) -> f64 {
        let x = r_ecef_m[0] * self.inv_radius_m;
        let y = r_ecef_m[1] * self.inv_radius_m;
        let z = r_ecef_m[2] * self.inv_radius_m;
        let s2 = x * x + y * y;
        let z2 = z * z;
        let rho2 = s2 + z2;
        let inv_rho2 = 1.0 / rho2;
        let inv_rho = inv_rho2.sqrt();
        let p5 = inv_rho * inv_rho2 * inv_rho2; // ρ^−5
        let w2 = -0.5 * self.j2 * (2.0 * z2 - s2)
            + 3.0 * self.c22 * (x * x - y * y)
            + 6.0 * self.s22 * x * y;
        let w3 = -0.5 * self.j3 * z * (2.0 * z2 - 3.0 * s2)
            + 1.5 * (4.0 * z2 - s2) * (self.c31 * x + self.s31 * y);
        let w4 = -0.125 * self.j4 * (8.0 * z2 * z2 - 24.0 * z2 * s2 + 3.0 * s2 * s2);
        self.gm_m3_s2 * self.inv_radius_m * (w2 * p5 + (w3 + w4 * inv_rho2) * p5 * inv_rho2)
    }

    /// (m/s²) perturbing acceleration `∇U` (eq. 18 minus the central term) in ECEF at
    /// `r_ecef_m` (m), in Cartesian form (see the module doc).
    #[inline]
    pub fn acceleration_ecef(&self, r_ecef_m: &[f64; 3]) -> [f64; 3] {
        let x = r_ecef_m[0] * self.inv_radius_m;
        let y = r_ecef_m[1] * self.inv_radius_m;
        let z = r_ecef_m[2] * self.inv_radius_m;
        let s2 = x * x + y * y;
        let z2 = z * z;
        let rho2 = s2 + z2;
        let inv_rho2 = 1.0 / rho2;
        let inv_rho = inv_rho2.sqrt();
        let mut p = inv_rho * inv_rho2 * inv_rho2; // ρ^−5 = ρ^−(2l+1) for l = 2
        let mut g = [0.0; 3];
        // Degree 2: W2 = −J2/2 (2z² − s²) + 3 C22 (x² − y²) + 6 S22 x y.
        if self.deg2 {
            let w = -0.5 * self.j2 * (2.0 * z2 - s2)
                + 3.0 * self.c22 * (x * x - y * y)
                + 6.0 * self.s22 * x * y;
            let gx = self.j2 * x + 6.0 * (self.c22 * x + self.s22 * y);
            let gy = self.j2 * y + 6.0 * (self.s22 * x - self.c22 * y);
            let gz = -2.0 * self.j2 * z;
            let k = 5.0 * w * inv_rho2;
            g[0] += p * (gx - k * x);
            g[1] += p * (gy - k * y);
            g[2] += p * (gz - k * z);
        }
        p *= inv_rho2; // ρ^−7
                       // Degree 3: W3 = −J3/2 z (2z² − 3s²) + 3/2 (4z² − s²)(C31 x + S31 y).
        if self.deg3 {
            let lin = self.c31 * x + self.s31 * y;
            let q = 4.0 * z2 - s2;
            let w = -0.5 * self.j3 * z * (2.0 * z2 - 3.0 * s2) + 1.5 * q * lin;
            let gx = 3.0 * self.j3 * x * z + 1.5 * (q * self.c31 - 2.0 * x * lin);
            let gy = 3.0 * self.j3 * y * z + 1.5 * (q * self.s31 - 2.0 * y * lin);
            let gz = self.j3 * (1.5 * s2 - 3.0 * z2) + 12.0 * z * lin;
            let k = 7.0 * w * inv_rho2;
            g[0] += p * (gx - k * x);
            g[1] += p * (gy - k * y);
            g[2] += p * (gz - k * z);
        }
        p *= inv_rho2; // ρ^−9
                       // Degree 4: W4 = −J4/8 (8z⁴ − 24 z² s² + 3 s⁴).
        if self.deg4 {
            let w = -0.125 * self.j4 * (8.0 * z2 * z2 - 24.0 * z2 * s2 + 3.0 * s2 * s2);
            let h = self.j4 * (6.0 * z2 - 1.5 * s2);
            let gz = self.j4 * z * (6.0 * s2 - 4.0 * z2);
            let k = 9.0 * w * inv_rho2;
            g[0] += p * (h * x - k * x);
            g[1] += p * (h * y - k * y);
            g[2] += p * (gz - k * z);
        }
        let scale = self.gm_m3_s2 * self.inv_radius_m * self.inv_radius_m;
        [g[0] * scale, g[1] * scale, g[2] * scale]
    }

    /// (m³/s²) GM of the harmonic terms.
    pub fn gm_m3_s2(&self) -> f64 {
        self.gm_m3_s2
    }

    /// (m) reference radius.
    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }
}

/// Associated Legendre function `P_lm(u)` **without** the Condon–Shortley phase
/// (`P_mm = (2m−1)!! (1−u²)^(m/2)`), by the standard upward recurrence in `l`.
/// With `condon_shortley = true` the `(−1)^m` factor is applied (to show the pitfall).
pub fn assoc_legendre(l: u32, m: u32, u: f64, condon_shortley: bool) -> f64 {
    if m > l {
        return 0.0;
    }
    let s = (1.0 - u * u).max(0.0).sqrt();
    let mut pmm = 1.0;
    for k in 1..=m {
        pmm *= (2 * k - 1) as f64 * s;
    }
    let phase = if condon_shortley && m % 2 == 1 {
        -1.0
    } else {
        1.0
    };
    if l == m {
        return phase * pmm;
    }
    let mut p_prev = pmm;
    let mut p = u * (2 * m + 1) as f64 * pmm;
    for ll in (m + 2)..=l {
        let next = ((2 * ll - 1) as f64 * u * p - (ll + m - 1) as f64 * p_prev) / (ll - m) as f64;
        p_prev = p;
        p = next;
    }
    phase * p
}

/// (m²/s²) eq. 17 literally, in spherical form: `mu_central/r` plus the selected
/// harmonics with GM `gm_harmonics` and radius `radius_m`, at ECEF `r_ecef_m` (m)
/// (latitude φ and geographic longitude λ_g computed from it). Reference for tests;
/// `condon_shortley` applies the `(−1)^m` phase that must *not* be used with EGM2008.
pub fn potential_eq17(
    coeffs: &HarmonicCoefficients,
    sel: HarmonicSelection,
    mu_central: f64,
    gm_harmonics: f64,
    radius_m: f64,
    r_ecef_m: &[f64; 3],
    condon_shortley: bool,
) -> f64 {
    let [x, y, z] = *r_ecef_m;
    let r = (x * x + y * y + z * z).sqrt();
    let sin_phi = z / r;
    let lam = y.atan2(x);
    let q = radius_m / r;
    let p = |l, m| assoc_legendre(l, m, sin_phi, condon_shortley);
    let mut zonal = 0.0;
    if sel.j2 {
        zonal += q.powi(2) * coeffs.j2 * p(2, 0);
    }
    if sel.j3 {
        zonal += q.powi(3) * coeffs.j3 * p(3, 0);
    }
    if sel.j4 {
        zonal += q.powi(4) * coeffs.j4 * p(4, 0);
    }
    let mut tess = 0.0;
    if sel.j22 {
        tess += q.powi(2) * coeffs.j22 * p(2, 2) * (2.0 * (lam - coeffs.lambda22_rad)).cos();
    }
    if sel.j31 {
        tess += q.powi(3) * coeffs.j31 * p(3, 1) * (lam - coeffs.lambda31_rad).cos();
    }
    mu_central / r - gm_harmonics / r * zonal + gm_harmonics / r * tess
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative agreement with the doc's J values (quoted to 11–14 digits).
    const DOC_J_REL_TOL: f64 = 1e-10;
    /// (deg) agreement with the doc's λ values (quoted to 1e−6°).
    const DOC_LAMBDA_TOL_DEG: f64 = 1e-6;
    /// Relative agreement of the Cartesian and spherical potentials (round-off only).
    const POTENTIAL_FORMS_REL_TOL: f64 = 1e-12;
    /// Relative agreement of the analytic gradient with the central finite difference of
    /// eq. 17, per term (FD truncation ~1e−14, round-off ~1e−9 of the J31 term at h = 10 m).
    const GRADIENT_FD_REL_TOL: f64 = 1e-7;
    /// (m) finite-difference step.
    const FD_STEP_M: f64 = 10.0;

    fn points() -> [[f64; 3]; 6] {
        [
            [6_778_136.3, 0.0, 0.0],   // LEO, equator
            [-3.1e6, 5.2e6, 2.9e6],    // mid latitude
            [1.2e6, -0.4e6, 6.6e6],    // high latitude (~79°)
            [0.05e6, 0.03e6, -6.9e6],  // near the south pole
            [2.0e7, 1.5e7, -4.0e6],    // transfer orbit
            [-4.2164e7, 1.0e5, 2.0e5], // GEO
        ]
    }

    #[test]
    fn doc_un_normalized_values_from_the_table() {
        // Truth: docs/plant-models.md, J values and λ computed there from the same C̄/S̄ table.
        let c = HarmonicCoefficients::egm2008();
        for (got, want) in [
            (c.j2, 1.0826261738522e-3),
            (c.j3, -2.5324105185677e-6),
            (c.j4, -1.6198975999170e-6),
            (c.j22, 1.8155989213e-6),
            (c.j31, 2.2094741440e-6),
        ] {
            assert!(
                (got / want - 1.0).abs() < DOC_J_REL_TOL,
                "{got:e} vs {want:e}"
            );
        }
        assert!((c.lambda22_rad.to_degrees() - (-14.928509)).abs() < DOC_LAMBDA_TOL_DEG);
        assert!((c.lambda31_rad.to_degrees() - 6.969170).abs() < DOC_LAMBDA_TOL_DEG);
    }

    #[test]
    fn legendre_closed_forms_without_condon_shortley() {
        // Truth: closed forms P20 = (3u²−1)/2, P22 = 3(1−u²), P31 = 3/2 (5u²−1) √(1−u²),
        // P40 = (35u⁴ − 30u² + 3)/8 (no (−1)^m phase).
        for u in [-0.93_f64, -0.2, 0.0, 0.41, 0.97] {
            let s = (1.0 - u * u).sqrt();
            let cases = [
                (2, 0, 0.5 * (3.0 * u * u - 1.0)),
                (2, 2, 3.0 * (1.0 - u * u)),
                (3, 0, 0.5 * (5.0 * u * u * u - 3.0 * u)),
                (3, 1, 1.5 * (5.0 * u * u - 1.0) * s),
                (4, 0, (35.0 * u.powi(4) - 30.0 * u * u + 3.0) / 8.0),
            ];
            for (l, m, want) in cases {
                assert!(
                    (assoc_legendre(l, m, u, false) - want).abs() < 1e-14,
                    "P{l}{m}({u})"
                );
            }
            // The phase flips odd orders only.
            assert_eq!(
                assoc_legendre(3, 1, u, true),
                -assoc_legendre(3, 1, u, false)
            );
            assert_eq!(
                assoc_legendre(2, 2, u, true),
                assoc_legendre(2, 2, u, false)
            );
        }
    }

    #[test]
    fn cartesian_potential_equals_eq17_spherical_form() {
        // Truth: eq. 17 evaluated literally (recurrence Legendre functions, φ, λ_g).
        let c = HarmonicCoefficients::egm2008();
        let g = Geopotential::new(
            &c,
            HarmonicSelection::ALL,
            egm2008::GM_M3_S2,
            egm2008::RADIUS_M,
        );
        for p in points() {
            let want = potential_eq17(
                &c,
                HarmonicSelection::ALL,
                0.0,
                egm2008::GM_M3_S2,
                egm2008::RADIUS_M,
                &p,
                false,
            );
            let got = g.potential_ecef(&p);
            assert!(
                ((got - want) / want).abs() < POTENTIAL_FORMS_REL_TOL,
                "{p:?}: {got} vs {want}"
            );
        }
    }

    fn fd_gradient(sel: HarmonicSelection, p: &[f64; 3], cs: bool) -> [f64; 3] {
        let c = HarmonicCoefficients::egm2008();
        let u = |q: &[f64; 3]| {
            potential_eq17(&c, sel, 0.0, egm2008::GM_M3_S2, egm2008::RADIUS_M, q, cs)
        };
        let mut out = [0.0; 3];
        for i in 0..3 {
            let (mut a, mut b) = (*p, *p);
            a[i] += FD_STEP_M;
            b[i] -= FD_STEP_M;
            out[i] = (u(&a) - u(&b)) / (2.0 * FD_STEP_M);
        }
        out
    }

    fn norm(a: &[f64; 3]) -> f64 {
        (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
    }

    #[test]
    fn gradient_matches_finite_difference_of_eq17_term_by_term() {
        // Truth: central finite difference of the spherical potential (eq. 17), each of the
        // five terms alone and all together, at six points including |φ| ≈ 79° and ≈ 90°.
        let c = HarmonicCoefficients::egm2008();
        let none = HarmonicSelection {
            j2: false,
            j3: false,
            j4: false,
            j22: false,
            j31: false,
        };
        let sels = [
            HarmonicSelection { j2: true, ..none },
            HarmonicSelection { j3: true, ..none },
            HarmonicSelection { j4: true, ..none },
            HarmonicSelection { j22: true, ..none },
            HarmonicSelection { j31: true, ..none },
            HarmonicSelection::ALL,
        ];
        let mut worst: f64 = 0.0;
        for sel in sels {
            let g = Geopotential::new(&c, sel, egm2008::GM_M3_S2, egm2008::RADIUS_M);
            for p in points() {
                let a = g.acceleration_ecef(&p);
                let fd = fd_gradient(sel, &p, false);
                let err = norm(&[a[0] - fd[0], a[1] - fd[1], a[2] - fd[2]]) / norm(&fd);
                worst = worst.max(err);
                assert!(
                    err < GRADIENT_FD_REL_TOL,
                    "{sel:?} at {p:?}: rel err {err:e}"
                );
            }
        }
        let _ = tracing_subscriber::fmt().with_test_writer().try_init();
        tracing::info!("geopotential gradient vs FD of eq. 17: worst relative error {worst:e}");
    }

    #[test]
    fn j31_sign_pitfall_is_detected() {
        // Truth: FD of eq. 17 with and without the Condon–Shortley phase: the J31 term
        // must match the phase-free version and be (nearly) opposite to the phased one.
        let c = HarmonicCoefficients::egm2008();
        let sel = HarmonicSelection {
            j2: false,
            j3: false,
            j4: false,
            j22: false,
            j31: true,
        };
        let g = Geopotential::new(&c, sel, egm2008::GM_M3_S2, egm2008::RADIUS_M);
        let p = [1.2e6, -0.4e6, 6.6e6];
        let a = g.acceleration_ecef(&p);
        let wrong = fd_gradient(sel, &p, true);
        let dot = a[0] * wrong[0] + a[1] * wrong[1] + a[2] * wrong[2];
        assert!(
            dot / (norm(&a) * norm(&wrong)) < -0.999_999,
            "phased gradient should be reversed"
        );
        // Un-normalized C31 keeps the sign of C̄31 (N31 > 0, no phase): λ31 in (−90°, 90°).
        assert!(c.lambda31_rad.abs() < std::f64::consts::FRAC_PI_2 && c.j31 > 0.0);
    }

    #[test]
    fn euler_homogeneity_of_solid_harmonics() {
        // Truth: U_l ∝ r^−(l+1) for each degree, so r·∇U_l = −(l+1) U_l (Euler's theorem).
        let c = HarmonicCoefficients::egm2008();
        let none = HarmonicSelection {
            j2: false,
            j3: false,
            j4: false,
            j22: false,
            j31: false,
        };
        for (sel, l) in [
            (
                HarmonicSelection {
                    j2: true,
                    j22: true,
                    ..none
                },
                2.0,
            ),
            (
                HarmonicSelection {
                    j3: true,
                    j31: true,
                    ..none
                },
                3.0,
            ),
            (HarmonicSelection { j4: true, ..none }, 4.0),
        ] {
            let g = Geopotential::new(&c, sel, egm2008::GM_M3_S2, egm2008::RADIUS_M);
            for p in points() {
                let a = g.acceleration_ecef(&p);
                let lhs = p[0] * a[0] + p[1] * a[1] + p[2] * a[2];
                let rhs = -(l + 1.0) * g.potential_ecef(&p);
                assert!(((lhs - rhs) / rhs).abs() < 1e-12, "l = {l}: {lhs} vs {rhs}");
            }
        }
    }

    #[test]
    fn j2_equatorial_acceleration_closed_form() {
        // Truth: on the equator the J2 radial acceleration is −(3/2) J2 μ R²/r⁴ (textbook).
        let c = HarmonicCoefficients::egm2008();
        let sel = HarmonicSelection {
            j2: true,
            j3: false,
            j4: false,
            j22: false,
            j31: false,
        };
        let g = Geopotential::new(&c, sel, egm2008::GM_M3_S2, egm2008::RADIUS_M);
        let r = 7.0e6;
        let a = g.acceleration_ecef(&[0.0, r, 0.0]);
        let want = -1.5 * c.j2 * egm2008::GM_M3_S2 * egm2008::RADIUS_M.powi(2) / r.powi(4);
        assert!((a[1] / want - 1.0).abs() < 1e-14 && a[0].abs() < 1e-20 && a[2].abs() < 1e-20);
    }
}
