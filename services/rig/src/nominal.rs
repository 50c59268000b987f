//! `rig nominal`: compute or load the guidance tables and summarise them.

use std::path::Path;
use std::time::Instant;

use guidance::tables::{self, CacheOutcome, GuidanceTables};
use serde::Serialize;

/// The JSON object printed by `rig nominal --json`.
#[derive(Debug, Serialize)]
pub struct NominalReport {
    /// Nominal time of flight [d].
    pub tf_days: f64,
    /// Revolutions of the nominal.
    pub revolutions: f64,
    /// Largest scaled (canonical, dimensionless) terminal residual of the BVP.
    pub bvp_residual: f64,
    /// H_t(t_f) after costate scaling (−1).
    pub ht_final: f64,
    /// Smallest eigenvalue of H_uu along the path (canonical; > 0: strengthened Legendre).
    pub huu_min: f64,
    /// Largest |Ŝ| entry over [0, τ_sw] (canonical).
    pub gain_max_abs: f64,
    /// Largest |Ŝ| entry over (τ_sw, τ_last] (canonical), τ_last = 1 − 3 min/t_f.
    pub gain_max_abs_final: f64,
    /// τ_last.
    pub tau_last: f64,
    /// Table interpolation error against the integrator at interval midpoints: position [m].
    pub interp_err_r_m: f64,
    /// Same, velocity [m/s].
    pub interp_err_v_m_s: f64,
    /// Same, costates, relative to |λ|.
    pub interp_err_lam_rel: f64,
    /// Nodes of the nominal table.
    pub nodes: usize,
    /// Earth radius used [km].
    pub r_earth_km: f64,
    /// GEO radius used [km].
    pub r_geo_km: f64,
    /// Rocket-equation estimate of t_f [d].
    pub tf_rocket_eq_days: f64,
    /// Wall time of the computation that produced the tables [s] (0-cost reuse on a hit).
    pub compute_s: f64,
    /// Wall time of this command [s].
    pub wall_s: f64,
    /// "hit" or "miss".
    pub cache: &'static str,
    /// Why an existing cache file was rejected (miss only).
    pub cache_reason: Option<String>,
    /// Table file.
    pub path: String,
}

/// Runs the command.
pub fn run(scenario: Option<&Path>, cache: &Path, json: bool, force: bool) -> anyhow::Result<()> {
    let start = Instant::now();
    let sc = crate::load_scenario(scenario)?;
    if force {
        let p = tables::cache_path(cache, &sc.mission, &sc.tables);
        let _ = std::fs::remove_file(&p);
    }
    let (t, outcome, path) = tables::load_or_compute(cache, &sc.mission, &sc.tables)?;
    if let CacheOutcome::Miss { reason: Some(r) } = &outcome {
        tracing::warn!("rig: cache file rejected, recomputed: {r}");
    }
    let report = summarise(&t, &outcome, &path, start.elapsed().as_secs_f64());
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_text(&report);
    }
    Ok(())
}

/// The report of a table set.
pub fn summarise(
    t: &GuidanceTables,
    outcome: &CacheOutcome,
    path: &Path,
    wall_s: f64,
) -> NominalReport {
    let ie = t.interpolation_error(64);
    NominalReport {
        tf_days: t.tf_s() / frames::consts::DAY_S,
        revolutions: t.stats.revolutions,
        bvp_residual: t.stats.bvp_residual,
        ht_final: t.stats.ht_final,
        huu_min: t.stats.huu_min,
        gain_max_abs: t.stats.gain_max_abs,
        gain_max_abs_final: t.stats.gain_max_abs_final,
        tau_last: t.stats.tau_last,
        interp_err_r_m: ie.r_m,
        interp_err_v_m_s: ie.v_m_s,
        interp_err_lam_rel: ie.lam_rel,
        nodes: t.nominal.len(),
        r_earth_km: t.params.r_earth_m / 1e3,
        r_geo_km: t.params.r_geo_m / 1e3,
        tf_rocket_eq_days: t.params.rocket_equation_tf_s() / frames::consts::DAY_S,
        compute_s: t.stats.compute_s,
        wall_s,
        cache: match outcome {
            CacheOutcome::Hit => "hit",
            CacheOutcome::Miss { .. } => "miss",
        },
        cache_reason: match outcome {
            CacheOutcome::Miss { reason } => reason.clone(),
            CacheOutcome::Hit => None,
        },
        path: path.display().to_string(),
    }
}

fn print_text(r: &NominalReport) {
    println!(
        "minimum-time LEO->GEO nominal (R_E {:.4} km, R_GEO {:.4} km)",
        r.r_earth_km, r.r_geo_km
    );
    println!(
        "  t_f                {:.5} d  (rocket-equation estimate {:.5} d)",
        r.tf_days, r.tf_rocket_eq_days
    );
    println!("  revolutions        {:.2}", r.revolutions);
    println!(
        "  BVP residual       {:.3e} (scaled)   H_t(t_f) = {:.12}",
        r.bvp_residual, r.ht_final
    );
    println!(
        "  min eig H_uu       {:.4e} (canonical, > 0 along the path)",
        r.huu_min
    );
    println!(
        "  max |S_hat|        {:.4e} on [0, tau_sw], {:.4e} up to tau_last = {:.6}",
        r.gain_max_abs, r.gain_max_abs_final, r.tau_last
    );
    println!(
        "  interpolation err  {:.3e} m, {:.3e} m/s, {:.3e} rel. costates ({} nodes)",
        r.interp_err_r_m, r.interp_err_v_m_s, r.interp_err_lam_rel, r.nodes
    );
    println!(
        "  cache              {} ({}), computed in {:.2} s, this command {:.2} s",
        r.cache, r.path, r.compute_s, r.wall_s
    );
}
