//! `rig check-neighboring`: the first-order time-of-flight law dt_f = W(0)ᵀδx₀ against the
//! optimal path re-solved from the displaced state (each case also at half the
//! displacement, to show the error is second order), and the linear neighboring extremal.

use std::path::Path;
use std::time::Instant;

use anyhow::Context as _;
use guidance::neighboring::{linear_extremal, tof_check, TofCheck};
use guidance::nominal::ShootingOptions;
use guidance::tables;
use serde::Serialize;

/// One displacement case.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    /// Name in the report.
    /// Case name.
    pub name: &'static str,
    /// Displacement of the initial polar state [m, rad, rad, m/s, m/s, m/s].
    pub dx0: [f64; 6],
    /// "quadratic": small enough that the t_f error is second order (the ratio test
    /// applies); "large": km-level, where only the relative-error test applies.
    /// "quadratic" or "large" (see [`CASES`]).
    pub regime: &'static str,
}

/// The standard cases. The quadratic-regime cases are a few hundred metres and about a
/// metre per second: for this 327-revolution transfer the re-solved t_f(ε) carries
/// cubic and higher terms that reach the size of the quadratic one near 1 km and 1 m/s
/// (the prototype's own figures in docs/vtd-nog.md §7.6b show the same), so the half-displacement
/// ratio is only meaningful below that. The km-level cases of the issue are kept as the
/// "large" regime, where the 3 % test applies.
pub const CASES: [Case; 7] = [
    Case {
        name: "r-400m",
        dx0: [-400.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        regime: "quadratic",
    },
    Case {
        name: "vt-1m/s",
        dx0: [0.0, 0.0, 0.0, 0.0, -1.0, 0.0],
        regime: "quadratic",
    },
    Case {
        name: "vr+2m/s",
        dx0: [0.0, 0.0, 0.0, 2.0, 0.0, 0.0],
        regime: "quadratic",
    },
    Case {
        name: "mixed(r-400m,vr+1,vt-1)",
        dx0: [-400.0, 0.0, 0.0, 1.0, -1.0, 0.0],
        regime: "quadratic",
    },
    Case {
        name: "r+4km",
        dx0: [4000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        regime: "large",
    },
    Case {
        name: "vt+4m/s",
        dx0: [0.0, 0.0, 0.0, 0.0, 4.0, 0.0],
        regime: "large",
    },
    Case {
        name: "prototype(r+1km,vr+0.5,vt+1)",
        dx0: [1000.0, 0.0, 0.0, 0.5, 1.0, 0.0],
        regime: "large",
    },
];

/// One row of the JSON report.
#[derive(Debug, Serialize)]
pub struct CaseReport {
    /// Case name.
    pub name: &'static str,
    /// "quadratic" or "large" (see [`CASES`]).
    pub regime: &'static str,
    /// [s] predicted dt_f = W(0)ᵀδx₀.
    pub dtf_pred_s: f64,
    /// [s] re-solved t_f − t_f*.
    pub dtf_resolved_s: f64,
    /// [s] predicted, at half the displacement.
    pub dtf_pred_half_s: f64,
    /// [s] re-solved, at half the displacement.
    pub dtf_resolved_half_s: f64,
    /// |resolved − predicted| / |resolved|.
    pub rel_err: f64,
    /// |error at half| / |error at full| (≈ 0.25 when second order).
    pub half_ratio: f64,
    /// Numerical noise of the re-solved t_f (tolerance halving by 10) [s], largest of both.
    pub noise_s: f64,
}

/// The linear extremal result.
#[derive(Debug, Serialize)]
pub struct LinearReport {
    /// [km] largest position-like terminal miss of the linear extremal.
    pub dpsi_r_km: f64,
    /// [m/s] largest velocity terminal miss.
    pub dpsi_v_m_s: f64,
    /// δμ(1) (≈ 0).
    pub dmu_final: f64,
    /// [s] da = W(0)ᵀδx₀ of the 10 km / 10 m/s start.
    pub dtf_s: f64,
}

/// The JSON object of `rig check-neighboring --json`.
#[derive(Debug, Serialize)]
pub struct Report {
    /// One row per case.
    pub cases: Vec<CaseReport>,
    /// The linear neighboring extremal.
    pub linear: LinearReport,
    /// [s] wall time.
    pub wall_s: f64,
}

/// The scenario's tables and the shooting options both checks re-solve with.
fn tables_and_options(
    scenario: Option<&Path>,
    cache: &Path,
) -> anyhow::Result<(tables::GuidanceTables, ShootingOptions)> {
    let sc = crate::load_scenario(scenario)?;
    let (t, _, _) = tables::load_or_compute(cache, &sc.mission, &sc.tables)?;
    let opts = ShootingOptions {
        ode_tol: 1e-12,
        residual_tol: 1e-12,
        ..ShootingOptions::default()
    };
    Ok((t, opts))
}

/// One displacement given on the command line (`--case`), against the re-solved optimum.
#[derive(Debug, Serialize)]
pub struct UserCase {
    /// The displacement as given.
    pub case: String,
    /// [s] predicted dt_f = W(0)ᵀδx₀.
    pub dtf_pred_s: f64,
    /// [s] re-solved t_f − t_f* (None: the re-solve did not converge; `error` says why).
    pub dtf_resolved_s: Option<f64>,
    /// [deg] first correction δα(0) the law commands (Ŝ(0)δx₀ through eq. 24).
    pub dalpha0_pred_deg: Option<f64>,
    /// [deg] α(0) − α*(0) of the re-solved optimal path.
    pub dalpha0_resolved_deg: Option<f64>,
    /// [deg] its numerical noise (re-solve at a tenth of the tolerance).
    pub dalpha0_noise_deg: Option<f64>,
    /// Why the re-solve failed.
    pub error: Option<String>,
}

/// `rig check-neighboring --case P...`: the given displacements only, each against the
/// optimal path re-solved from it (t_f and the first thrust angle).
pub fn run_cases(
    scenario: Option<&Path>,
    cache: &Path,
    cases: &[crate::domain::TracePoint],
    json: bool,
) -> anyhow::Result<()> {
    let (t, opts) = tables_and_options(scenario, cache)?;
    for c in cases {
        let dx = c.dx_si();
        let g = t.gains_at(0.0).context("no gains at tau = 0")?;
        let dxc = nalgebra::Vector6::from_column_slice(&t.units.state_to_canonical(&dx));
        let pred = g.w.dot(&dxc) * t.units.tu_s;
        let row = match tof_check(&t, &dx, &opts) {
            Ok(r) => UserCase {
                case: c.label(),
                dtf_pred_s: r.predicted_s,
                dtf_resolved_s: Some(r.resolved_s),
                dalpha0_pred_deg: Some(r.dalpha0_pred_rad.to_degrees()),
                dalpha0_resolved_deg: Some(r.dalpha0_resolved_rad.to_degrees()),
                dalpha0_noise_deg: Some(r.dalpha0_noise_rad.to_degrees()),
                error: None,
            },
            Err(e) => UserCase {
                case: c.label(),
                dtf_pred_s: pred,
                dtf_resolved_s: None,
                dalpha0_pred_deg: None,
                dalpha0_resolved_deg: None,
                dalpha0_noise_deg: None,
                error: Some(e.to_string()),
            },
        };
        if json {
            println!("{}", serde_json::to_string(&row)?);
        } else {
            let f = |v: Option<f64>, p: usize| v.map_or("-".into(), |v| format!("{v:.p$}"));
            println!(
                "{}: dt_f predicted {:.1} s, re-solved {} s; first correction d_alpha(0) predicted {} deg, re-solved {} deg (noise {} deg){}",
                row.case,
                row.dtf_pred_s,
                f(row.dtf_resolved_s, 1),
                f(row.dalpha0_pred_deg, 3),
                f(row.dalpha0_resolved_deg, 3),
                f(row.dalpha0_noise_deg, 4),
                row.error.as_ref().map_or(String::new(), |e| format!(" (re-solve failed: {e})"))
            );
        }
    }
    Ok(())
}

/// Runs the command.
pub fn run(scenario: Option<&Path>, cache: &Path, json: bool) -> anyhow::Result<()> {
    let start = Instant::now();
    let (t, opts) = tables_and_options(scenario, cache)?;
    let mut cases = Vec::new();
    for c in CASES {
        let full: TofCheck = tof_check(&t, &c.dx0, &opts)?;
        let half_dx = c.dx0.map(|v| 0.5 * v);
        let half: TofCheck = tof_check(&t, &half_dx, &opts)?;
        let e_full = full.resolved_s - full.predicted_s;
        let e_half = half.resolved_s - half.predicted_s;
        let row = CaseReport {
            name: c.name,
            regime: c.regime,
            dtf_pred_s: full.predicted_s,
            dtf_resolved_s: full.resolved_s,
            dtf_pred_half_s: half.predicted_s,
            dtf_resolved_half_s: half.resolved_s,
            rel_err: e_full.abs() / full.resolved_s.abs(),
            half_ratio: e_half.abs() / e_full.abs(),
            noise_s: full.noise_s.max(half.noise_s),
        };
        if !json {
            tracing::info!("rig: {} done", c.name);
        }
        cases.push(row);
    }
    let u = t.units;
    let dx = u.state_to_canonical(&[10e3, 0.0, 0.0, 10.0, 10.0, 0.0]);
    let le = linear_extremal(&t, &dx, 1e-10)?;
    let report = Report {
        cases,
        linear: LinearReport {
            dpsi_r_km: le.dpsi_r_m / 1e3,
            dpsi_v_m_s: le.dpsi_v_m_s,
            dmu_final: le.dmu_final,
            dtf_s: le.da * u.tu_s,
        },
        wall_s: start.elapsed().as_secs_f64(),
    };
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{:<30} {:>9} {:>12} {:>12} {:>9} {:>10} {:>10}",
            "case", "regime", "pred [s]", "resolved [s]", "rel err", "half ratio", "noise [s]"
        );
        for r in &report.cases {
            println!(
                "{:<30} {:>9} {:>12.3} {:>12.3} {:>9.2e} {:>10.3} {:>10.1e}",
                r.name,
                r.regime,
                r.dtf_pred_s,
                r.dtf_resolved_s,
                r.rel_err,
                r.half_ratio,
                r.noise_s
            );
        }
        println!(
            "linear extremal from 10 km / 10 m/s: |dpsi| = {:.3e} km, {:.3e} m/s; dmu(1) = {:.2e}; dt_f = {:.1} s",
            report.linear.dpsi_r_km, report.linear.dpsi_v_m_s, report.linear.dmu_final, report.linear.dtf_s
        );
    }
    Ok(())
}
