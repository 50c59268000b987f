//! Frames, elementary rotations and physical constants shared by the plant (truth model),
//! the guidance and the attitude controller.
//!
//! Conventions (paper eqs. 2, 35, 38; `docs/plant-models.md`):
//! - ECI: triad `(ĉ1, ĉ2, ĉ3)`, equator and equinox of the epoch.
//! - `R_j(η)` is the counter-clockwise elementary rotation about axis `j`, written as a
//!   *frame* rotation: the rows of `R_j(η)` are the rotated axes expressed in the old ones.
//! - Local frame (eq. 2): `[r̂ t̂ n̂]ᵀ = R2(−φ) R3(ξ) [ĉ1 ĉ2 ĉ3]ᵀ`, i.e. the rows of
//!   [`local_frame`] are `r̂` (radial), `t̂` (east), `n̂` (north) in ECI.
//! - Polar state `[r, ξ, φ, v_r, v_t, v_n]`: radius, absolute longitude, latitude, and the
//!   velocity components along `r̂, t̂, n̂`.
//! - Thrust angles (eq. 35): thrust unit vector in `(r̂, t̂, n̂)` is
//!   `(cos β sin α, cos β cos α, sin β)`.
//! - Attitude (eq. 38): rows of `R` are the body axes in ECI; kinematics `Ṙ = −ω× R`.
//!
//! Every function is unit-agnostic unless its name carries a unit.
//!
//! ```
//! use frames::{polar_to_cartesian, cartesian_to_polar};
//! let x = [7.0e6, 0.3, 0.01, 10.0, 7500.0, -3.0];
//! let (r, v) = polar_to_cartesian(&x);
//! let y = cartesian_to_polar(&r, &v, 0.0);
//! assert!((x[1] - y[1]).abs() < 1e-12 && (x[4] - y[4]).abs() < 1e-9);
//! ```
#![deny(missing_docs)]

use nalgebra::{Matrix3, Vector3};

/// Physical and mission constants (SI unless the name says otherwise).
pub mod consts {
    /// [m³/s²] Earth gravitational parameter of the paper (398600.4 km³/s²).
    pub const MU_EARTH_M3_S2: f64 = 398_600.4e9;
    /// [m/s²] standard gravity used by the paper to express n0 (9.8 m/s²).
    pub const G0_M_S2: f64 = 9.8;
    /// [m] Earth equatorial radius: the EGM2008 reference radius 6378.1363 km.
    pub const R_EARTH_M: f64 = 6_378_136.3;
    /// [m] LEO altitude of the paper.
    pub const LEO_ALTITUDE_M: f64 = 400.0e3;
    /// [m] GEO radius (42164.1696 km, a common choice; the paper does not state one).
    pub const R_GEO_M: f64 = 42_164_169.6;
    /// [m/s²] initial thrust acceleration n0 = 1e-4 g0.
    pub const N0_M_S2: f64 = 1.0e-4 * G0_M_S2;
    /// [m/s] effective exhaust velocity c = 30 km/s.
    pub const C_EXHAUST_M_S: f64 = 30.0e3;
    /// [kg] initial spacecraft mass.
    pub const MASS0_KG: f64 = 2400.0;
    /// [rad/s] Earth rotation rate.
    pub const OMEGA_EARTH_RAD_S: f64 = 7.292115e-5;
    /// [s] one day.
    pub const DAY_S: f64 = 86_400.0;
}

/// Frame rotation about axis 1 by `eta` [rad] (counter-clockwise).
pub fn r1(eta: f64) -> Matrix3<f64> {
    let (s, c) = eta.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, s, 0.0, -s, c)
}

/// Frame rotation about axis 2 by `eta` [rad] (counter-clockwise).
pub fn r2(eta: f64) -> Matrix3<f64> {
    let (s, c) = eta.sin_cos();
    Matrix3::new(c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c)
}

/// Frame rotation about axis 3 by `eta` [rad] (counter-clockwise).
pub fn r3(eta: f64) -> Matrix3<f64> {
    let (s, c) = eta.sin_cos();
    Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)
}

/// ECI → local `(r̂, t̂, n̂)` matrix (eq. 2): rows are `r̂, t̂, n̂` expressed in ECI.
/// `xi` is the absolute longitude and `phi` the latitude [rad].
pub fn local_frame(xi: f64, phi: f64) -> Matrix3<f64> {
    let (sx, cx) = xi.sin_cos();
    let (sp, cp) = phi.sin_cos();
    Matrix3::new(
        cp * cx,
        cp * sx,
        sp, // r̂
        -sx,
        cx,
        0.0, // t̂
        -sp * cx,
        -sp * sx,
        cp, // n̂
    )
}

/// Polar state `[r, ξ, φ, v_r, v_t, v_n]` → ECI position and velocity (same length unit).
pub fn polar_to_cartesian(x: &[f64; 6]) -> (Vector3<f64>, Vector3<f64>) {
    let l = local_frame(x[1], x[2]);
    let rhat = l.row(0).transpose();
    let that = l.row(1).transpose();
    let nhat = l.row(2).transpose();
    (rhat * x[0], rhat * x[3] + that * x[4] + nhat * x[5])
}

/// ECI position and velocity → polar state `[r, ξ, φ, v_r, v_t, v_n]`.
///
/// The longitude is unwrapped to the branch closest to `xi_ref` [rad] (pass the previous
/// value to obtain a continuous, multi-revolution longitude).
pub fn cartesian_to_polar(r: &Vector3<f64>, v: &Vector3<f64>, xi_ref: f64) -> [f64; 6] {
    let rn = r.norm();
    let phi = (r.z / rn).clamp(-1.0, 1.0).asin();
    let xi0 = r.y.atan2(r.x);
    let xi = unwrap_near(xi0, xi_ref);
    let l = local_frame(xi0, phi);
    let vl = l * v;
    [rn, xi, phi, vl.x, vl.y, vl.z]
}

/// The angle `a + 2πk` closest to `reference`.
pub fn unwrap_near(a: f64, reference: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    a + two_pi * ((reference - a) / two_pi).round()
}

/// Thrust unit vector in the local frame `(r̂, t̂, n̂)` from the thrust angles (eq. 35).
pub fn thrust_direction_local(alpha: f64, beta: f64) -> Vector3<f64> {
    let (sa, ca) = alpha.sin_cos();
    let (sb, cb) = beta.sin_cos();
    Vector3::new(cb * sa, cb * ca, sb)
}

/// Thrust angles `(α, β)` [rad] of a unit vector given in the local frame (inverse of
/// [`thrust_direction_local`]).
pub fn thrust_angles_local(d: &Vector3<f64>) -> (f64, f64) {
    let alpha = d.x.atan2(d.y);
    let beta = d.z.atan2((d.x * d.x + d.y * d.y).sqrt());
    (alpha, beta)
}

/// Cross-product matrix `ω×` (eq. 39): `skew(a) * b == a × b`.
pub fn skew(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Principal angle [rad] of the rotation between two attitude matrices (Schaub & Junkins),
/// `acos((tr(R_a R_bᵀ) − 1)/2)`, evaluated robustly through the skew part near zero.
pub fn principal_angle(ra: &Matrix3<f64>, rb: &Matrix3<f64>) -> f64 {
    let e = ra * rb.transpose();
    let cos = 0.5 * (e.trace() - 1.0);
    let sin_v = Vector3::new(
        e[(1, 2)] - e[(2, 1)],
        e[(2, 0)] - e[(0, 2)],
        e[(0, 1)] - e[(1, 0)],
    );
    let sin = 0.5 * sin_v.norm();
    sin.atan2(cos)
}

/// Re-orthonormalises a nearly orthogonal matrix (one symmetric correction step,
/// `R ← R (3I − RᵀR)/2`), used by integrators of `Ṙ = −ω× R`.
pub fn orthonormalize(r: &Matrix3<f64>) -> Matrix3<f64> {
    let e = r.transpose() * r;
    r * (Matrix3::identity() * 3.0 - e) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_frame_is_r2_r3_product() {
        // eq. 2 as printed: R2(−φ) R3(ξ).
        let (xi, phi) = (1.1, -0.4);
        let d = local_frame(xi, phi) - r2(-phi) * r3(xi);
        assert!(d.abs().max() < 1e-15);
        let l = local_frame(xi, phi);
        assert!((l * l.transpose() - Matrix3::identity()).abs().max() < 1e-15);
        assert!((l.determinant() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn polar_round_trip_and_unwrap() {
        let x = [
            4.2e7,
            20.0 * std::f64::consts::TAU + 0.7,
            -0.2,
            3.0,
            3070.0,
            1.5,
        ];
        let (r, v) = polar_to_cartesian(&x);
        let y = cartesian_to_polar(&r, &v, x[1] - 0.1);
        for i in 0..6 {
            assert!(
                (x[i] - y[i]).abs() <= 1e-9 * x[i].abs().max(1.0),
                "{i}: {} {}",
                x[i],
                y[i]
            );
        }
    }

    #[test]
    fn velocity_components_match_time_derivative_of_position() {
        // Independent check of the polar velocity definition: d/dt of r r̂(ξ, φ) with
        // ξ̇ = v_t/(r cosφ), φ̇ = v_n/r (eq. 3), by central differences.
        let x = [7.0e6, 0.3, 0.2, 11.0, 7400.0, -40.0];
        let rate = |x: &[f64; 6], h: f64| {
            [
                x[0] + h * x[3],
                x[1] + h * x[4] / (x[0] * x[2].cos()),
                x[2] + h * x[5] / x[0],
                x[3],
                x[4],
                x[5],
            ]
        };
        let h = 1e-3;
        let (rp, _) = polar_to_cartesian(&rate(&x, h));
        let (rm, _) = polar_to_cartesian(&rate(&x, -h));
        let (_, v) = polar_to_cartesian(&x);
        let fd = (rp - rm) / (2.0 * h);
        assert!((fd - v).norm() < 1e-4, "{} vs {}", fd, v);
    }

    #[test]
    fn thrust_angles_round_trip() {
        let d = thrust_direction_local(0.3, -0.2);
        let (a, b) = thrust_angles_local(&d);
        assert!((a - 0.3).abs() < 1e-15 && (b + 0.2).abs() < 1e-15);
    }

    #[test]
    fn principal_angle_of_elementary_rotation() {
        let a = principal_angle(&r3(0.123), &Matrix3::identity());
        assert!((a - 0.123).abs() < 1e-14);
        let tiny = principal_angle(&r1(1e-9), &Matrix3::identity());
        assert!((tiny - 1e-9).abs() < 1e-20);
    }
}
