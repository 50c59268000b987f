//! Rigid-body attitude: kinematics (eq. 39), Euler's equations with wheel momentum
//! (eq. 40 extended) and the gravity-gradient torque (the `M_e` the paper bounds in eq. 52).
//!
//! Attitude matrix `dcm_body_eci`: row `i` is body axis `i` expressed in ECI (eq. 38),
//! so body components of an ECI vector `a` are `dcm · a`.

/// (1/s) `Ṙ = −ω× R` (eq. 39) for `dcm` (rows = body axes in ECI) and body rates
/// `omega_b_rad_s` (rad/s); returned row-major like `dcm`.
#[inline]
pub fn dcm_rate(dcm: &[[f64; 3]; 3], omega_b_rad_s: &[f64; 3]) -> [[f64; 3]; 3] {
    let [wx, wy, wz] = *omega_b_rad_s;
    let [b0, b1, b2] = *dcm;
    let mut out = [[0.0; 3]; 3];
    for j in 0..3 {
        out[0][j] = wz * b1[j] - wy * b2[j];
        out[1][j] = wx * b2[j] - wz * b0[j];
        out[2][j] = wy * b0[j] - wx * b1[j];
    }
    out
}

/// (rad/s²) `ω̇` from `I ω̇ + ω×(I ω + h_w) = M` (eq. 40 with the wheels' stored momentum
/// `h_wheel_b_nms` (N m s) in body axes), principal inertia `inertia_kg_m2` (kg m²),
/// total body torque `torque_b_nm` (N m).
#[inline]
pub fn omega_rate(
    inertia_kg_m2: &[f64; 3],
    omega_b_rad_s: &[f64; 3],
    h_wheel_b_nms: &[f64; 3],
    torque_b_nm: &[f64; 3],
) -> [f64; 3] {
    let w = omega_b_rad_s;
    let i = inertia_kg_m2;
    let h = [
        i[0] * w[0] + h_wheel_b_nms[0],
        i[1] * w[1] + h_wheel_b_nms[1],
        i[2] * w[2] + h_wheel_b_nms[2],
    ];
    let wxh = [
        w[1] * h[2] - w[2] * h[1],
        w[2] * h[0] - w[0] * h[2],
        w[0] * h[1] - w[1] * h[0],
    ];
    [
        (torque_b_nm[0] - wxh[0]) / i[0],
        (torque_b_nm[1] - wxh[1]) / i[1],
        (torque_b_nm[2] - wxh[2]) / i[2],
    ]
}

/// (N m) gravity-gradient torque in body axes, `3μ/r⁵ (r_b × I r_b)` with `r_b = R r`
/// (Sidi 1997; the paper's bound is eq. 52). `mu_m3_s2` (m³/s²), `r_eci_m` (m).
#[inline]
pub fn gravity_gradient_torque_b_nm(
    mu_m3_s2: f64,
    r_eci_m: &[f64; 3],
    dcm: &[[f64; 3]; 3],
    inertia_kg_m2: &[f64; 3],
) -> [f64; 3] {
    let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let rb = [
        dot(&dcm[0], r_eci_m),
        dot(&dcm[1], r_eci_m),
        dot(&dcm[2], r_eci_m),
    ];
    let r2 = dot(r_eci_m, r_eci_m);
    let k = 3.0 * mu_m3_s2 / (r2 * r2 * r2.sqrt());
    let i = inertia_kg_m2;
    let irb = [i[0] * rb[0], i[1] * rb[1], i[2] * rb[2]];
    [
        k * (rb[1] * irb[2] - rb[2] * irb[1]),
        k * (rb[2] * irb[0] - rb[0] * irb[2]),
        k * (rb[0] * irb[1] - rb[1] * irb[0]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    fn dcm_from(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
        let mut d = [[0.0; 3]; 3];
        for (i, row) in d.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = m[(i, j)];
            }
        }
        d
    }

    #[test]
    fn dcm_rate_equals_minus_skew_times_r() {
        // Truth: eq. 39 with frames::skew.
        let r = frames::r1(0.3) * frames::r3(-1.1) * frames::r2(0.7);
        let w = Vector3::new(0.01, -0.2, 0.05);
        let want = -frames::skew(&w) * r;
        let got = dcm_rate(&dcm_from(&r), &[w.x, w.y, w.z]);
        for i in 0..3 {
            for j in 0..3 {
                assert!((got[i][j] - want[(i, j)]).abs() < 1e-16);
            }
        }
    }

    #[test]
    fn gravity_gradient_is_minus_derivative_of_maccullagh_potential() {
        // Truth: MacCullagh's force potential U = (μ/2r³)(tr I − 3 r̂_bᵀ I r̂_b) (potential
        // energy V = −U); a body rotation by ε about body axis k changes R to (1 − ε e_k×) R,
        // and the work done gives M_k = −dV/dε = dU/dε (central FD).
        const GG_FD_REL_TOL: f64 = 1e-7;
        let mu = frames::consts::MU_EARTH_M3_S2;
        let inertia = [1200.0, 800.0, 650.0];
        let r = [5.1e6, -3.9e6, 2.2e6];
        let rm = frames::r1(0.4) * frames::r3(0.9) * frames::r2(-0.3);
        let pot = |m: &Matrix3<f64>| {
            let rv = Vector3::new(r[0], r[1], r[2]);
            let rb = m * rv / rv.norm();
            let q = inertia[0] * rb.x * rb.x + inertia[1] * rb.y * rb.y + inertia[2] * rb.z * rb.z;
            mu / (2.0 * rv.norm().powi(3)) * (inertia.iter().sum::<f64>() - 3.0 * q)
        };
        let m = gravity_gradient_torque_b_nm(mu, &r, &dcm_from(&rm), &inertia);
        let eps = 1e-5;
        for k in 0..3 {
            let mut e = Vector3::zeros();
            e[k] = eps;
            let plus = (Matrix3::identity() - frames::skew(&e)) * rm;
            let minus = (Matrix3::identity() + frames::skew(&e)) * rm;
            let fd = (pot(&frames::orthonormalize(&plus)) - pot(&frames::orthonormalize(&minus)))
                / (2.0 * eps);
            let scale = m.iter().map(|v| v.abs()).fold(0.0, f64::max);
            assert!(
                (m[k] - fd).abs() < GG_FD_REL_TOL * scale,
                "axis {k}: {} vs {fd}",
                m[k]
            );
        }
    }
}
