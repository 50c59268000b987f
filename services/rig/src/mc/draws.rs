//! The dispersed runs of a campaign: one generator per run index, the fixed order of the
//! draws, and the scenario of run i (and of the undispersed GP reference).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::scenario::{DispersionConfig, Scenario};

/// One draw of the dispersions of a run (all zero-mean Gaussian, paper §"Monte Carlo").
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Draw {
    /// [m] initial radius error δr0 (σ `r0_sigma_m`).
    pub dr0_m: f64,
    /// [deg] initial latitude φ0 (σ `phi0_sigma_deg`).
    pub dphi0_deg: f64,
    /// [m/s] initial velocity error in the local frame (r̂, t̂, n̂): signed magnitude
    /// ~ N(0, `v0_sigma_m_s`) along a direction uniform on the unit sphere.
    pub dv0_rtn_m_s: [f64; 3],
    /// [deg] initial attitude error, 3-2-1 Euler angles ψ, θ, φ (σ `euler_sigma_deg` each).
    pub euler_321_deg: [f64; 3],
    /// [deg/s] initial body rates (σ `omega_sigma_deg_s` each).
    pub omega0_deg_s: [f64; 3],
    /// [-] thrust fluctuation coefficients ã1…ã10 of eq. 54 (σ `thrust_coeff_sigma` each).
    pub thrust_coeffs: [f64; 10],
}

/// The generator of run `index` of a campaign: ChaCha20 keyed by `seed`
/// (`seed_from_u64`), stream `index`. Independent streams per run; no shared state.
pub fn run_rng(seed: u64, index: u32) -> ChaCha20Rng {
    let mut rng = ChaCha20Rng::seed_from_u64(seed);
    rng.set_stream(u64::from(index));
    rng
}

/// One standard normal deviate.
fn normal(rng: &mut ChaCha20Rng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

/// Draws one run's dispersions. The order of the draws is fixed (and part of the
/// campaign's definition): δr0, φ0, δv magnitude, δv direction (three normals,
/// normalised), ψ θ φ, ω_x ω_y ω_z, ã1…ã10. Every value is drawn even when its σ is 0,
/// so changing one σ leaves the other draws unchanged.
pub fn draw(d: &DispersionConfig, rng: &mut ChaCha20Rng) -> Draw {
    let dr0_m = d.r0_sigma_m * normal(rng);
    let dphi0_deg = d.phi0_sigma_deg * normal(rng);
    let dv_mag = d.v0_sigma_m_s * normal(rng);
    // Direction uniform on the sphere: an isotropic Gaussian vector, normalised.
    let dir = loop {
        let u = [normal(rng), normal(rng), normal(rng)];
        let n = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        if n > 1e-12 {
            break u.map(|c| c / n);
        }
    };
    let euler_321_deg = [(); 3].map(|_| d.euler_sigma_deg * normal(rng));
    let omega0_deg_s = [(); 3].map(|_| d.omega_sigma_deg_s * normal(rng));
    let thrust_coeffs = [(); 10].map(|_| d.thrust_coeff_sigma * normal(rng));
    Draw {
        dr0_m,
        dphi0_deg,
        dv0_rtn_m_s: dir.map(|c| dv_mag * c),
        euler_321_deg,
        omega0_deg_s,
        thrust_coeffs,
    }
}

/// Run `index` of the campaign defined by `base`: the base scenario with the draw of
/// [`run_rng`]`(base.dispersions.seed, index)` added to `[initial]` (δr0, φ0, δv, Euler
/// angles, body rates) and to `[plant.thrust] fluctuation_coeffs`. The result carries no
/// dispersions (`[dispersions]` at its all-zero default): it is one deterministic run,
/// which `rig run` reproduces from its `scenario.resolved.toml`.
pub fn sample_run(base: &Scenario, index: u32) -> Scenario {
    let mut rng = run_rng(base.dispersions.seed, index);
    let d = draw(&base.dispersions, &mut rng);
    let mut sc = base.clone();
    sc.dispersions = DispersionConfig::default();
    let i = &mut sc.initial;
    i.dr0_m += d.dr0_m;
    i.dphi0_deg += d.dphi0_deg;
    for k in 0..3 {
        i.dv0_rtn_m_s[k] += d.dv0_rtn_m_s[k];
        i.euler_321_deg[k] += d.euler_321_deg[k];
        i.omega0_deg_s[k] += d.omega0_deg_s[k];
    }
    for (a, da) in sc
        .plant
        .thrust
        .fluctuation_coeffs
        .iter_mut()
        .zip(d.thrust_coeffs)
    {
        *a += da;
    }
    sc
}

/// The GP reference of a campaign: the base scenario without dispersion.
pub fn gp_run(base: &Scenario) -> Scenario {
    let mut sc = base.clone();
    sc.dispersions = DispersionConfig::default();
    sc
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's dispersions (MC section).
    fn paper() -> DispersionConfig {
        DispersionConfig {
            runs: 100,
            seed: 7,
            r0_sigma_m: 10e3,
            phi0_sigma_deg: 0.085,
            v0_sigma_m_s: 30.0,
            euler_sigma_deg: 10.0,
            omega_sigma_deg_s: 10.0,
            thrust_coeff_sigma: 0.01,
        }
    }

    /// Draws for the moment checks.
    const N_DRAWS: usize = 40_000;
    /// A sample moment is within this many of its standard errors of the truth.
    const Z_MAX: f64 = 5.0;

    /// Mean, standard deviation of a sample.
    fn moments(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let m = x.iter().sum::<f64>() / n;
        let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, v.sqrt())
    }

    /// Checks a Gaussian sample of σ `sigma` against its zero mean (standard error σ/√n) and
    /// its σ (standard error of s ≈ σ/√(2n)).
    fn check_gaussian(name: &str, x: &[f64], sigma: f64) {
        let n = x.len() as f64;
        let (m, s) = moments(x);
        assert!(
            m.abs() < Z_MAX * sigma / n.sqrt(),
            "{name}: mean {m} (σ {sigma})"
        );
        assert!(
            (s - sigma).abs() < Z_MAX * sigma / (2.0 * n).sqrt(),
            "{name}: std {s} vs σ {sigma}"
        );
    }

    fn draws() -> Vec<Draw> {
        let d = paper();
        (0..N_DRAWS as u32)
            .map(|i| draw(&d, &mut run_rng(d.seed, i)))
            .collect()
    }

    #[test]
    fn moments_of_the_draws_match_the_papers_sigmas() {
        let d = paper();
        let w = draws();
        check_gaussian(
            "dr0",
            &w.iter().map(|x| x.dr0_m).collect::<Vec<_>>(),
            d.r0_sigma_m,
        );
        check_gaussian(
            "phi0",
            &w.iter().map(|x| x.dphi0_deg).collect::<Vec<_>>(),
            d.phi0_sigma_deg,
        );
        for k in 0..3 {
            check_gaussian(
                "euler",
                &w.iter().map(|x| x.euler_321_deg[k]).collect::<Vec<_>>(),
                d.euler_sigma_deg,
            );
            check_gaussian(
                "omega",
                &w.iter().map(|x| x.omega0_deg_s[k]).collect::<Vec<_>>(),
                d.omega_sigma_deg_s,
            );
        }
        for k in 0..10 {
            check_gaussian(
                "a_k",
                &w.iter().map(|x| x.thrust_coeffs[k]).collect::<Vec<_>>(),
                d.thrust_coeff_sigma,
            );
        }
    }

    #[test]
    fn velocity_error_has_sigma_magnitude_and_isotropic_direction() {
        let d = paper();
        let w = draws();
        let n = N_DRAWS as f64;
        // |δv|² = m² with m ~ N(0, σ): E = σ², Var = 2σ⁴ (closed form for a Gaussian).
        let sq: Vec<f64> = w
            .iter()
            .map(|x| x.dv0_rtn_m_s.iter().map(|c| c * c).sum())
            .collect();
        let (m2, _) = moments(&sq);
        let s2 = d.v0_sigma_m_s.powi(2);
        assert!(
            (m2 - s2).abs() < Z_MAX * (2.0f64).sqrt() * s2 / n.sqrt(),
            "E|dv|^2 = {m2} vs {s2}"
        );
        // Uniform direction: each component of the unit vector has mean 0 and E[u_k²] = 1/3,
        // Var(u_k²) = E[u⁴] − 1/9 = 1/5 − 1/9 (moments of the uniform sphere).
        for k in 0..3 {
            let u: Vec<f64> = w
                .iter()
                .map(|x| {
                    let v = x.dv0_rtn_m_s;
                    v[k] / (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
                })
                .collect();
            let (mu, _) = moments(&u);
            assert!(
                mu.abs() < Z_MAX * (1.0f64 / 3.0).sqrt() / n.sqrt(),
                "u{k} mean {mu}"
            );
            let u2: Vec<f64> = u.iter().map(|c| c * c).collect();
            let (m, _) = moments(&u2);
            let sd = (1.0f64 / 5.0 - 1.0 / 9.0).sqrt();
            assert!(
                (m - 1.0 / 3.0).abs() < Z_MAX * sd / n.sqrt(),
                "E u{k}^2 = {m}"
            );
        }
    }

    #[test]
    fn same_seed_and_index_give_the_same_run_and_others_differ() {
        let base = Scenario {
            dispersions: paper(),
            ..Scenario::default()
        };
        let a = sample_run(&base, 3);
        assert_eq!(a, sample_run(&base, 3));
        assert_ne!(a, sample_run(&base, 4));
        let mut other = base.clone();
        other.dispersions.seed += 1;
        assert_ne!(a, sample_run(&other, 3));
        // The draw lands in the scenario, and the sampled scenario carries no dispersion.
        let w = draw(&base.dispersions, &mut run_rng(base.dispersions.seed, 3));
        assert_eq!(a.initial.dr0_m, w.dr0_m);
        assert_eq!(a.initial.omega0_deg_s, w.omega0_deg_s);
        assert_eq!(a.plant.thrust.fluctuation_coeffs, w.thrust_coeffs);
        assert_eq!(a.dispersions, DispersionConfig::default());
    }

    #[test]
    fn a_zero_sigma_leaves_the_other_draws_unchanged() {
        let d = paper();
        let mut no_rates = d.clone();
        no_rates.omega_sigma_deg_s = 0.0;
        let a = draw(&d, &mut run_rng(d.seed, 11));
        let b = draw(&no_rates, &mut run_rng(d.seed, 11));
        assert_eq!(b.omega0_deg_s, [0.0; 3]);
        assert_eq!(a.thrust_coeffs, b.thrust_coeffs);
        assert_eq!(a.dv0_rtn_m_s, b.dv0_rtn_m_s);
    }
}
