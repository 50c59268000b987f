//! Third-body perturbation by the Battin–Giorgi formula (paper eq. 19).

/// (m/s²) perturbing acceleration of a third body of GM `mu3_m3_s2` (m³/s²) at `s_m` (m)
/// (from the Earth) on a spacecraft at `r_m` (m), both in the same inertial frame:
///
/// `a = −μ3 / (s³ (1+q)^(3/2)) [ r + s q (3 + 3q + q²) / (1 + (1+q)^(3/2)) ]`,
/// `q = (r² − 2 r·s)/s²` (eq. 19).
///
/// Equal to the direct difference `−μ3 [(r − s)/|r − s|³ + s/s³]` without its
/// cancellation.
#[inline]
pub fn battin_giorgi(mu3_m3_s2: f64, r_m: &[f64; 3], s_m: &[f64; 3]) -> [f64; 3] {
    let s2 = s_m[0] * s_m[0] + s_m[1] * s_m[1] + s_m[2] * s_m[2];
    let r2 = r_m[0] * r_m[0] + r_m[1] * r_m[1] + r_m[2] * r_m[2];
    let rs = r_m[0] * s_m[0] + r_m[1] * s_m[1] + r_m[2] * s_m[2];
    let inv_s2 = 1.0 / s2;
    let q = (r2 - 2.0 * rs) * inv_s2;
    let one_q = 1.0 + q;
    let p32 = one_q * one_q.sqrt(); // (1+q)^(3/2)
    let f = q * (3.0 + 3.0 * q + q * q) / (1.0 + p32);
    let k = -mu3_m3_s2 * inv_s2 * inv_s2.sqrt() / p32;
    [
        k * (r_m[0] + f * s_m[0]),
        k * (r_m[1] + f * s_m[1]),
        k * (r_m[2] + f * s_m[2]),
    ]
}

/// (m/s²) the direct difference formula `−μ3 [(r − s)/|r − s|³ + s/s³]` (reference for
/// tests; it loses digits when `r ≪ s`).
pub fn direct_difference(mu3_m3_s2: f64, r_m: &[f64; 3], s_m: &[f64; 3]) -> [f64; 3] {
    let d = [r_m[0] - s_m[0], r_m[1] - s_m[1], r_m[2] - s_m[2]];
    let d3 = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).powf(1.5);
    let s3 = (s_m[0] * s_m[0] + s_m[1] * s_m[1] + s_m[2] * s_m[2]).powf(1.5);
    [
        -mu3_m3_s2 * (d[0] / d3 + s_m[0] / s3),
        -mu3_m3_s2 * (d[1] / d3 + s_m[1] / s3),
        -mu3_m3_s2 * (d[2] / d3 + s_m[2] / s3),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ephemeris::{AU_M, MOON_GM_M3_S2, MOON_ORBIT_RADIUS_M, SUN_GM_M3_S2};

    /// Relative agreement where the direct formula keeps its digits (r/s ≥ 0.1: it loses
    /// at most ~ s/r · ε ≈ 1e−15).
    const WELL_CONDITIONED_REL_TOL: f64 = 1e-13;
    /// Relative agreement for the mission geometries (doc: ~1e−11; the direct formula
    /// loses ~ s/r ε: up to ~1e−12 for the Sun seen from LEO).
    const MISSION_REL_TOL: f64 = 1e-11;

    fn rel(a: &[f64; 3], b: &[f64; 3]) -> f64 {
        let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        d / (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt()
    }

    #[test]
    fn battin_giorgi_equals_direct_difference() {
        // Truth: the direct difference formula, first where it is well conditioned
        // (spacecraft at a sizeable fraction of the third-body distance), then in the
        // mission geometries (LEO and GEO vs Moon and Sun), where it loses ~ s/r ε.
        let well = [
            ([1.0e8, 2.0e7, -3.0e7], [3.8e8, 1.0e7, 2.0e7]),
            ([-2.0e8, 1.0e8, 5.0e7], [1.0e8, 3.5e8, -4.0e7]),
            ([0.5e8, -0.5e8, 0.2e8], [-2.0e8, -2.0e8, 1.0e8]),
        ];
        for (r, s) in well {
            let e = rel(
                &battin_giorgi(MOON_GM_M3_S2, &r, &s),
                &direct_difference(MOON_GM_M3_S2, &r, &s),
            );
            assert!(e < WELL_CONDITIONED_REL_TOL, "{r:?} {s:?}: {e:e}");
        }
        let moon = [
            MOON_ORBIT_RADIUS_M * 0.3,
            MOON_ORBIT_RADIUS_M * 0.9,
            MOON_ORBIT_RADIUS_M * 0.3,
        ];
        let sun = [-0.2 * AU_M, -0.9 * AU_M, -0.38 * AU_M];
        let mut worst: f64 = 0.0;
        for r in [
            [6.778e6, 0.0, 0.0],
            [0.0, 4.2164e7, 0.0],
            [-2.0e7, 1.0e7, 3.0e6],
        ] {
            for (mu, s) in [(MOON_GM_M3_S2, moon), (SUN_GM_M3_S2, sun)] {
                let e = rel(&battin_giorgi(mu, &r, &s), &direct_difference(mu, &r, &s));
                worst = worst.max(e);
                assert!(e < MISSION_REL_TOL, "{r:?}: {e:e}");
            }
        }
        let _ = tracing_subscriber::fmt().with_test_writer().try_init();
        tracing::info!(
            "Battin–Giorgi vs direct difference, mission geometries: worst rel {worst:e}"
        );
    }

    #[test]
    fn tidal_limit_closed_form() {
        // Truth: for r ≪ s the leading term is the tidal acceleration
        // (μ3/s³)(3 (r·ŝ) ŝ − r); relative remainder O(r/s).
        let s = [AU_M, 0.0, 0.0];
        let r = [3.0e6, 4.0e6, 1.0e6];
        let a = battin_giorgi(SUN_GM_M3_S2, &r, &s);
        let k = SUN_GM_M3_S2 / AU_M.powi(3);
        let want = [k * (3.0 * r[0] - r[0]), -k * r[1], -k * r[2]];
        assert!(rel(&a, &want) < 10.0 * 5.1e6 / AU_M, "{:e}", rel(&a, &want));
    }
}
