//! Step halving over the whole transfer: 50.33 days from LEO with every perturbation on,
//! the paper's thrust, ideal tangential pointing (α = β = 0, a spiral close to the optimal
//! one), flown at dt and dt/2; prints the final differences and the wall time.
//!
//! `cargo run --release -p plant --example halving_50d [-- --dt S]` (default S = 1: compares
//! dt = S against S/2).
//!
//! The inertia rates are those proportional to the mass (−3.92e−5, −2.61e−5 kg m²/s): the
//! paper's printed ones make I_x vanish at day 35.4 (see `plant::InertiaConfig`).

use plant::{
    InertiaConfig, Plant, PlantConfig, PlantError, PlantState, ThrustPointing, PAPER_TF_S,
};
use std::time::Instant;

fn fly(dt: f64) -> Result<(PlantState, [f64; 6], f64), PlantError> {
    let cfg = PlantConfig {
        inertia: InertiaConfig {
            ix_rate_kg_m2_s: -3.92e-5,
            iy_rate_kg_m2_s: -2.61e-5,
            iz_rate_kg_m2_s: -2.61e-5,
            ..InertiaConfig::default()
        },
        ..PlantConfig::default()
    };
    let r0 = frames::consts::R_EARTH_M + frames::consts::LEO_ALTITUDE_M;
    let v0 = (cfg.mu_earth_m3_s2 / r0).sqrt();
    let dcm = [[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]];
    let mut p = Plant::new(
        &cfg,
        PlantState::from_polar(0.0, &[r0, 0.0, 0.0, 0.0, v0, 0.0], 2400.0, dcm, [0.0; 3]),
    )?;
    p.set_thrust_pointing(ThrustPointing::LocalAngles {
        alpha_rad: 0.0,
        beta_rad: 0.0,
    })?;
    let n = (PAPER_TF_S / dt).floor() as usize;
    let start = Instant::now();
    for _ in 0..n {
        p.step(dt, [0.0; 3], [0.0; 3])?;
    }
    let rest = PAPER_TF_S - p.state().t_s;
    if rest > 0.0 {
        p.step(rest, [0.0; 3], [0.0; 3])?;
    }
    Ok((
        *p.state(),
        p.navigation().polar,
        start.elapsed().as_secs_f64(),
    ))
}

fn main() -> Result<(), PlantError> {
    let args: Vec<String> = std::env::args().collect();
    let dt = args
        .iter()
        .position(|a| a == "--dt")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(1.0);
    let (a, pa, wa) = fly(dt)?;
    let (b, pb, wb) = fly(0.5 * dt)?;
    let d = |x: &[f64; 3], y: &[f64; 3]| {
        ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt()
    };
    println!("50.33 d, all perturbations, tangential thrust: final r = {:.3} km, ξ = {:.2} rev, m = {:.3} kg", pa[0] / 1e3, pa[1] / std::f64::consts::TAU, a.mass_kg);
    println!("dt {dt} s vs {} s: |Δr| = {:.4e} m, |Δv| = {:.4e} m/s; Δ(r, v_r, v_t, v_n) = ({:.3e} m, {:.3e}, {:.3e}, {:.3e} m/s)",
        0.5 * dt, d(&a.r_eci_m, &b.r_eci_m), d(&a.v_eci_m_s, &b.v_eci_m_s), pa[0] - pb[0], pa[3] - pb[3], pa[4] - pb[4], pa[5] - pb[5]);
    println!(
        "wall: {wa:.2} s at dt {dt} s ({:.0} ns/step), {wb:.2} s at dt {} s",
        wa / (PAPER_TF_S / dt) * 1e9,
        0.5 * dt
    );
    Ok(())
}
