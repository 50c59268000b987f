//! Reports of runs and campaigns (`rig report DIR`, and the end of `rig mc`): the paper's
//! Table 1 layout beside the paper's numbers (text and Markdown), a CSV per campaign and
//! PNG plots in the style of the paper's figures:
//!
//! | file | content |
//! |---|---|
//! | `report.txt`, `report.md` | Table 1: GP row, MC mean row, MC σ row, each beside the paper's |
//! | `runs.csv` | campaign: one row per run — draw, final errors, run figures, error |
//! | `plots/fig02_radius.png` … `fig05_alpha.png` | optimal r, v_r, v_t, α (figs. 2–5, from the tables' nominal) |
//! | `plots/fig07_n0p.png` … `fig16_principal_angle.png` | n0ᵖ, altitude, latitude, v_r, v_t, v_n, M_x, M_y, M_z, principal angle between R and R_c (figs. 7–16, from the recorded `records.csv`) |
//!
//! Everything is regenerated from the recorded files: a folder can be reported again at
//! any time, and `rig mc merge` output is reported like any campaign.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use guidance::tables::GuidanceTables;
use serde::Serialize;

use crate::closed_loop::RunResult;
use crate::mc::{sample_run, Campaign, CampaignSummary, Law, Paired, Quantities, RunStatus};
use crate::plots::{self, Curve, Panel};
use crate::run::tables_for;
use crate::scenario::Scenario;

/// Table 1 of the paper, GP row: Δr_f −0.010 km, Δφ_f −5.9e−9°, Δv_rf −0.050 m/s,
/// Δv_tf −0.375 m/s, Δv_nf 3.3e−5 m/s, t_f 50.36 d.
pub const PAPER_GP: Quantities = Quantities {
    dr_km: -0.010,
    dphi_deg: -5.9e-9,
    dvr_m_s: -0.050,
    dvt_m_s: -0.375,
    dvn_m_s: 3.3e-5,
    tf_days: 50.36,
};

/// Table 1 of the paper, MC mean row (100 runs).
pub const PAPER_MC_MEAN: Quantities = Quantities {
    dr_km: -1.687,
    dphi_deg: -4.2e-8,
    dvr_m_s: -0.120,
    dvt_m_s: -0.856,
    dvn_m_s: 1.9e-3,
    tf_days: 50.40,
};

/// Table 1 of the paper, MC standard-deviation row.
pub const PAPER_MC_STD: Quantities = Quantities {
    dr_km: 11.945,
    dphi_deg: 3.1e-7,
    dvr_m_s: 1.102,
    dvt_m_s: 1.774,
    dvn_m_s: 1.6e-3,
    tf_days: 0.21,
};

/// One σ bound: name, the quantity it reads, the bound, its unit.
pub type StdBound = (&'static str, fn(&Quantities) -> f64, f64, &'static str);

/// Issue 6 bounds on the campaign's spreads (the paper's, rounded): σ Δr_f ≤ 12 km,
/// σ Δv_rf ≤ 1.1 m/s, σ Δv_tf ≤ 1.8 m/s, σ t_f ≤ 0.21 d.
pub const STD_BOUNDS: [StdBound; 4] = [
    ("σ Δr_f", |q| q.dr_km, 12.0, "km"),
    ("σ Δv_rf", |q| q.dvr_m_s, 1.1, "m/s"),
    ("σ Δv_tf", |q| q.dvt_m_s, 1.8, "m/s"),
    ("σ t_f", |q| q.tf_days, 0.21, "d"),
];

const HEADERS: [&str; 6] = [
    "Δr_f (km)",
    "Δφ_f (deg)",
    "Δv_rf (m/s)",
    "Δv_tf (m/s)",
    "Δv_nf (m/s)",
    "t_f (d)",
];

/// A number with three significant-ish digits: fixed for 0.01 ≤ |v| < 1e5, else exponent.
pub fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if (1e-2..1e5).contains(&a) {
        format!("{v:.3}")
    } else {
        format!("{v:.2e}")
    }
}

/// The MC rows of one guidance law: its mean and σ over the completed runs, and the
/// outcome counts.
#[derive(Clone, Debug, Serialize)]
pub struct McRows {
    /// The law ([`McRows::label`] is the row label).
    pub law: Law,
    /// No thrust fluctuation in any run (the label says "steady thrust").
    pub steady_thrust: bool,
    /// Mean of each quantity.
    pub mean: Quantities,
    /// Sample standard deviation of each quantity.
    pub std: Quantities,
    /// Completed runs the rows are over.
    pub runs: u32,
    /// Runs recorded as failed (not in the mean and σ rows).
    pub failed: u32,
    /// Runs that reached τ = 1 within 1 km of GEO's radius.
    pub within_1km: u32,
    /// Runs that reached τ = 1 within 20 km.
    pub within_20km: u32,
    /// Runs beyond 20 km, short of τ = 1, or failed (see `CampaignSummary::beyond_20km`).
    pub beyond_20km: u32,
    /// Runs that reached τ = 1.
    pub reached_tau1: u32,
}

impl McRows {
    /// The rows of a campaign's summary.
    pub fn of(s: &CampaignSummary) -> Self {
        Self {
            law: s.law,
            steady_thrust: s.steady_thrust,
            mean: s.mean,
            std: s.std,
            runs: s.completed,
            failed: s.failed,
            within_1km: s.within_1km,
            within_20km: s.within_20km,
            beyond_20km: s.beyond_20km,
            reached_tau1: s.reached_tau1,
        }
    }

    /// The row label: the law's ([`Law::label`]), with ", steady thrust" when no run had
    /// a thrust fluctuation.
    pub fn label(&self) -> String {
        if self.steady_thrust {
            format!("{}, steady thrust", self.law.label())
        } else {
            self.law.label().to_string()
        }
    }
}

/// The rows of a Table 1 report: the GP run, then the MC rows of each law beside the
/// paper's (the paper's MC rows are its law's, 100 runs).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Table1 {
    /// GP row of this rig (a single run's errors), with its label.
    pub gp: Option<(String, Quantities)>,
    /// MC rows, one set per law.
    pub mc: Vec<McRows>,
}

impl Table1 {
    fn rows(&self) -> Vec<(String, Quantities)> {
        let mut rows = Vec::new();
        if let Some((label, q)) = &self.gp {
            rows.push((format!("GP        {label}"), *q));
            rows.push(("GP        paper".into(), PAPER_GP));
        }
        if self.mc.is_empty() {
            return rows;
        }
        for m in &self.mc {
            rows.push((format!("MC mean   {} ({} runs)", m.label(), m.runs), m.mean));
        }
        rows.push(("MC mean   paper (100 runs)".into(), PAPER_MC_MEAN));
        for m in &self.mc {
            rows.push((format!("MC σ      {} ({} runs)", m.label(), m.runs), m.std));
        }
        rows.push(("MC σ      paper (100 runs)".into(), PAPER_MC_STD));
        rows
    }

    fn label_width(&self) -> usize {
        self.rows()
            .iter()
            .map(|(l, _)| l.chars().count() + 2)
            .max()
            .unwrap_or(0)
            .max(28)
    }

    /// Plain-text table, then one line of outcome counts per law.
    pub fn text(&self) -> String {
        let w = self.label_width();
        let mut s = String::new();
        let _ = write!(s, "{:<w$}", "Table 1");
        for h in HEADERS {
            let _ = write!(s, "{h:>13}");
        }
        s.push('\n');
        for (label, q) in self.rows() {
            let _ = write!(s, "{label:<w$}");
            for v in q.to_array() {
                let _ = write!(s, "{:>13}", fmt_num(v));
            }
            s.push('\n');
        }
        for line in self.count_lines() {
            let _ = writeln!(s, "{line}");
        }
        s
    }

    /// One line per law: runs within 1 km, within 20 km, beyond, and reaching τ = 1.
    pub fn count_lines(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .mc
            .iter()
            .map(|m| {
                format!(
                    "{}: {} runs{}, within 1 km {}, within 20 km {}, beyond 20 km or failed {}, reached tau = 1 {}",
                    m.label(),
                    m.runs + m.failed,
                    if m.failed > 0 {
                        format!(" ({} failed, not in the mean and σ rows)", m.failed)
                    } else {
                        String::new()
                    },
                    m.within_1km,
                    m.within_20km,
                    m.beyond_20km,
                    m.reached_tau1
                )
            })
            .collect();
        if !self.mc.is_empty() {
            v.push("paper (its law): 100 runs, all reached GEO (σ Δr_f 11.9 km)".into());
        }
        v
    }

    /// Markdown table, then the outcome counts as a list.
    pub fn markdown(&self) -> String {
        let mut s = String::from("| Table 1 |");
        for h in HEADERS {
            let _ = write!(s, " {h} |");
        }
        s.push_str("\n|---|");
        s.push_str(&"---:|".repeat(HEADERS.len()));
        s.push('\n');
        for (label, q) in self.rows() {
            let label = label.split_whitespace().collect::<Vec<_>>().join(" ");
            let _ = write!(s, "| {label} |");
            for v in q.to_array() {
                let _ = write!(s, " {} |", fmt_num(v));
            }
            s.push('\n');
        }
        let counts = self.count_lines();
        if !counts.is_empty() {
            s.push('\n');
            for line in counts {
                let _ = writeln!(s, "- {line}");
            }
        }
        s
    }

    /// The σ bounds, one line each (`ok` / `EXCEEDED`), for each law.
    pub fn bound_lines(&self) -> Vec<String> {
        let mut out = Vec::new();
        for m in &self.mc {
            for (name, get, max, unit) in STD_BOUNDS.iter() {
                let v = get(&m.std);
                let verdict = if v <= *max { "ok" } else { "EXCEEDED" };
                let prefix = if self.mc.len() > 1 {
                    format!("{}: ", m.label())
                } else {
                    String::new()
                };
                out.push(format!(
                    "{prefix}{name} = {} {unit} (bound {max} {unit}): {verdict}",
                    fmt_num(v)
                ));
            }
        }
        out
    }
}

/// The per-tick columns the plots use, read from a run's `records.csv`.
#[derive(Clone, Debug, Default)]
pub struct RunRecords {
    /// Run index (None: GP or a single run).
    pub index: Option<u32>,
    /// [d] time.
    pub t_days: Vec<f64>,
    /// [m] radius.
    pub r_m: Vec<f64>,
    /// [rad] latitude.
    pub phi_rad: Vec<f64>,
    /// [m/s] radial velocity.
    pub vr_m_s: Vec<f64>,
    /// [m/s] transverse velocity.
    pub vt_m_s: Vec<f64>,
    /// [m/s] normal velocity.
    pub vn_m_s: Vec<f64>,
    /// [N m] applied body torques.
    pub torque_nm: [Vec<f64>; 3],
    /// [rad] principal angle between R and R_c.
    pub pointing_err_rad: Vec<f64>,
    /// [m/s²] n0ᵖ (eq. 54).
    pub n0p_m_s2: Vec<f64>,
    /// [kg] mass.
    pub mass_kg: Vec<f64>,
    /// [m] |published − truth| position (empty for a folder recorded before the column).
    pub nav_err_m: Vec<f64>,
    /// [d] times of the scripted events' starts and ends, from `events.csv` (empty: none,
    /// or no file).
    pub event_days: Vec<f64>,
}

impl RunRecords {
    /// Reads `dir/records.csv` (columns found by header name).
    pub fn load(dir: &Path, index: Option<u32>) -> anyhow::Result<Self> {
        let p = dir.join("records.csv");
        let text = fs::read_to_string(&p).with_context(|| format!("{}", p.display()))?;
        let mut lines = text.lines();
        let header: HashMap<&str, usize> = lines
            .next()
            .unwrap_or("")
            .split(',')
            .enumerate()
            .map(|(k, h)| (h.trim(), k))
            .collect();
        let col = |name: &str| -> anyhow::Result<usize> {
            header
                .get(name)
                .copied()
                .with_context(|| format!("{}: no column `{name}`", p.display()))
        };
        let c = [
            col("t_s")?,
            col("r_m")?,
            col("phi_rad")?,
            col("vr_m_s")?,
            col("vt_m_s")?,
            col("vn_m_s")?,
            col("mx_nm")?,
            col("my_nm")?,
            col("mz_nm")?,
            col("pointing_err_rad")?,
            col("n0p_m_s2")?,
            col("mass_kg")?,
        ];
        let nav = header.get("nav_err_m").copied();
        let mut r = Self {
            index,
            ..Self::default()
        };
        let width = header.len();
        for line in lines {
            let f: Vec<&str> = line.split(',').collect();
            if f.len() != width {
                continue; // a row cut by an interrupted run
            }
            let v: Result<Vec<f64>, _> = c.iter().map(|&k| f[k].trim().parse::<f64>()).collect();
            let Ok(v) = v else { continue };
            r.t_days.push(v[0] / frames::consts::DAY_S);
            r.r_m.push(v[1]);
            r.phi_rad.push(v[2]);
            r.vr_m_s.push(v[3]);
            r.vt_m_s.push(v[4]);
            r.vn_m_s.push(v[5]);
            for k in 0..3 {
                r.torque_nm[k].push(v[6 + k]);
            }
            r.pointing_err_rad.push(v[9]);
            r.n0p_m_s2.push(v[10]);
            r.mass_kg.push(v[11]);
            if let Some(k) = nav {
                r.nav_err_m.push(f[k].trim().parse().unwrap_or(f64::NAN));
            }
        }
        if let Ok(ev) = fs::read_to_string(dir.join("events.csv")) {
            // tick,t_s,index,action,params,outcome
            r.event_days = ev
                .lines()
                .skip(1)
                .filter_map(|l| l.split(',').nth(1)?.parse::<f64>().ok())
                .map(|t| t / frames::consts::DAY_S)
                .collect();
        }
        Ok(r)
    }

    fn curve(&self, y: &[f64], f: impl Fn(f64) -> f64) -> Curve {
        self.t_days
            .iter()
            .zip(y)
            .map(|(t, v)| (*t, f(*v)))
            .collect()
    }
}

/// Nominal (optimal) histories from the tables, against t in days: r (m), v_r, v_t (m/s),
/// α (rad), at `n` points evenly spaced in τ.
fn nominal_histories(tables: &GuidanceTables, n: usize) -> [Curve; 4] {
    let du = tables.units.du_m;
    let vu = tables.units.vu_m_s();
    let tf_days = tables.tf_s() / frames::consts::DAY_S;
    let mut out: [Curve; 4] = Default::default();
    for k in 0..=n {
        let tau = k as f64 / n as f64;
        let p = tables.nominal_at(tau);
        let t = tau * tf_days;
        out[0].push((t, p.x[0] * du));
        out[1].push((t, p.x[3] * vu));
        out[2].push((t, p.x[4] * vu));
        out[3].push((t, p.u[0]));
    }
    out
}

/// Points of the nominal curves of figs. 2–5 (~600 per revolution: a dense band, no moiré).
const NOMINAL_POINTS: usize = 200_000;
/// [d] zoom window on the torques and the principal angle. The paper's figs. 13 and 15
/// insets zoom on the first 5 days; here the attitude transient from the initial rates is
/// over in minutes and the first guidance updates (every 2 h) follow, so the zoom shows the
/// first 6 hours (recorded densely by `rig mc --dense-days`).
const ZOOM_DAYS: f64 = 0.25;
/// [d] a curve is drawn in the zoom panel when its samples there are this close (15 min).
const ZOOM_MAX_SPACING_DAYS: f64 = 15.0 / 1440.0;

/// The parts of the curves inside the zoom window, in hours, for the curves recorded
/// densely there.
fn zoom_curves(curves: &[Curve]) -> Vec<Curve> {
    curves
        .iter()
        .map(|c| {
            c.iter()
                .filter(|(t, _)| *t <= ZOOM_DAYS)
                .map(|(t, v)| (t * 24.0, *v))
                .collect::<Curve>()
        })
        .filter(|c| {
            c.len() > 2
                && c.windows(2)
                    .all(|w| w[1].0 - w[0].0 <= ZOOM_MAX_SPACING_DAYS * 24.0 + 1e-9)
        })
        .collect()
}

fn map(c: &Curve, f: impl Fn(f64) -> f64) -> Curve {
    c.iter().map(|(t, v)| (*t, f(*v))).collect()
}

/// Writes figs. 2–5 (the optimal transfer) into `plots`.
pub fn nominal_figures(tables: &GuidanceTables, plots: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let [r, vr, vt, alpha] = nominal_histories(tables, NOMINAL_POINTS);
    let t = "t (days)";
    let figs: [(&str, &str, &str, Curve); 4] = [
        (
            "fig02_radius.png",
            "Fig. 2 — optimal time history of the radius",
            "r (km)",
            map(&r, |v| v / 1e3),
        ),
        (
            "fig03_radial_velocity.png",
            "Fig. 3 — optimal time history of the radial velocity",
            "v_r (km/s)",
            map(&vr, |v| v / 1e3),
        ),
        (
            "fig04_transverse_velocity.png",
            "Fig. 4 — optimal time history of the transverse velocity",
            "v_t (km/s)",
            map(&vt, |v| v / 1e3),
        ),
        (
            "fig05_alpha.png",
            "Fig. 5 — optimal time history of the thrust pointing angle α",
            "α (deg)",
            map(&alpha, f64::to_degrees),
        ),
    ];
    let mut out = Vec::new();
    for (file, title, y, c) in figs {
        let p = plots.join(file);
        plots::draw(
            &p,
            &[Panel {
                title,
                x_label: t,
                y_label: y,
                runs: &[],
                runs_label: "",
                nominal: Some(&c),
                nominal_label: "optimal (nominal)",
                markers: &[],
                y_from_x: f64::NEG_INFINITY,
                ..Panel::default()
            }],
        )?;
        out.push(p);
    }
    Ok(out)
}

/// Writes figs. 7–16 (time histories of the runs) into `plots`; `what` names the runs in
/// titles and legends ("MC campaign", "run"), `of` the number of runs they were drawn from
/// (failed runs have no complete records and are not drawn; the legend says so).
pub fn run_figures(
    runs: &[RunRecords],
    tables: &GuidanceTables,
    r_earth_m: f64,
    what: &str,
    of: Option<u32>,
    plots: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let [r, vr, vt, _] = nominal_histories(tables, NOMINAL_POINTS / 4);
    let nom_h = map(&r, |v| (v - r_earth_m) / 1e3);
    let nom_vr = vr;
    let nom_vt = map(&vt, |v| v / 1e3);
    let label = match (runs.len(), of) {
        (1, _) => what.to_string(),
        (n, Some(total)) if total as usize > n => {
            format!("{what}: the {n} completed of {total} runs")
        }
        (n, _) => format!("{what}: {n} runs"),
    };
    let curves = |f: &dyn Fn(&RunRecords) -> Curve| runs.iter().map(f).collect::<Vec<_>>();
    // Every run's event times (a campaign's runs share a timeline; times that differ, as
    // with `when` conditions, are all drawn), in days and, for the zoom, in hours.
    let mut markers: Vec<f64> = runs
        .iter()
        .flat_map(|r| r.event_days.iter().copied())
        .collect();
    markers.sort_by(f64::total_cmp);
    markers.dedup();
    let markers_h: Vec<f64> = markers.iter().map(|d| d * 24.0).collect();
    type Spec<'a> = (
        &'a str,
        String,
        &'a str,
        Vec<Curve>,
        Option<&'a Curve>,
        bool,
    );
    let specs: Vec<Spec> = vec![
        (
            "fig07_n0p.png",
            format!("Fig. 7 — thrust acceleration parameter n0ᵖ (eq. 54), {what}"),
            "n0ᵖ (mm/s²)",
            curves(&|r| r.curve(&r.n0p_m_s2, |v| v * 1e3)),
            None,
            false,
        ),
        (
            "fig08_altitude.png",
            format!("Fig. 8 — altitude, {what}"),
            "h = r − R_E (km)",
            curves(&|r| r.curve(&r.r_m, |v| (v - r_earth_m) / 1e3)),
            Some(&nom_h),
            false,
        ),
        (
            "fig09_latitude.png",
            format!("Fig. 9 — latitude, {what}"),
            "φ (deg)",
            curves(&|r| r.curve(&r.phi_rad, f64::to_degrees)),
            None,
            false,
        ),
        (
            "fig10_radial_velocity.png",
            format!("Fig. 10 — radial velocity, {what}"),
            "v_r (m/s)",
            curves(&|r| r.curve(&r.vr_m_s, |v| v)),
            Some(&nom_vr),
            false,
        ),
        (
            "fig11_transverse_velocity.png",
            format!("Fig. 11 — transverse velocity, {what}"),
            "v_t (km/s)",
            curves(&|r| r.curve(&r.vt_m_s, |v| v / 1e3)),
            Some(&nom_vt),
            false,
        ),
        (
            "fig12_normal_velocity.png",
            format!("Fig. 12 — normal velocity, {what}"),
            "v_n (m/s)",
            curves(&|r| r.curve(&r.vn_m_s, |v| v)),
            None,
            false,
        ),
        (
            "fig13_torque_mx.png",
            format!("Fig. 13 — torque component M_x, {what}"),
            "M_x (N m)",
            curves(&|r| r.curve(&r.torque_nm[0], |v| v)),
            None,
            true,
        ),
        (
            "fig14_torque_my.png",
            format!("Fig. 14 — torque component M_y, {what}"),
            "M_y (N m)",
            curves(&|r| r.curve(&r.torque_nm[1], |v| v)),
            None,
            true,
        ),
        (
            "fig15_torque_mz.png",
            format!("Fig. 15 — torque component M_z, {what}"),
            "M_z (N m)",
            curves(&|r| r.curve(&r.torque_nm[2], |v| v)),
            None,
            true,
        ),
        (
            "fig16_principal_angle.png",
            format!("Fig. 16 — principal angle between R and R_c, {what}"),
            "principal angle (deg)",
            curves(&|r| r.curve(&r.pointing_err_rad, f64::to_degrees)),
            None,
            true,
        ),
    ];
    let mut out = Vec::new();
    for (file, title, y, runs_c, nominal, zoom) in &specs {
        let p = plots.join(file);
        let full = Panel {
            title,
            x_label: "t (days)",
            y_label: y,
            runs: runs_c,
            runs_label: &label,
            nominal: *nominal,
            nominal_label: "optimal (nominal)",
            markers: &markers,
            // The y range follows the transfer, not the initial transient (zoomed below).
            y_from_x: if *zoom { ZOOM_DAYS } else { f64::NEG_INFINITY },
            ..Panel::default()
        };
        if *zoom {
            let dense = zoom_curves(runs_c);
            let zoom_label = format!("runs recorded densely: {}", dense.len());
            let zoom_title = format!("zoom on the first {} hours", ZOOM_DAYS * 24.0);
            let zoomed = Panel {
                title: &zoom_title,
                x_label: "t (hours)",
                y_label: y,
                runs: &dense,
                runs_label: &zoom_label,
                nominal: None,
                nominal_label: "",
                markers: &markers_h,
                y_from_x: f64::NEG_INFINITY,
                ..Panel::default()
            };
            plots::draw(&p, &[full, zoomed])?;
        } else {
            plots::draw(&p, &[full])?;
        }
        out.push(p);
    }
    Ok(out)
}

/// What a report wrote.
#[derive(Clone, Debug, Serialize)]
pub struct ReportOutput {
    /// The folder reported.
    pub dir: String,
    /// "campaign" or "run".
    pub kind: &'static str,
    /// The table.
    pub table: Table1,
    /// The σ bound checks (campaigns).
    pub bounds: Vec<String>,
    /// Campaign summary (campaigns).
    pub summary: Option<CampaignSummary>,
    /// Plot files written.
    pub plots: Vec<String>,
    /// `latency.png` of a real-time run folder (`crate::latency`), when written.
    pub latency_plot: Option<String>,
    /// Report text (also in `report.txt`).
    pub text: String,
}

/// Writes the report of a run folder (`result.json`) or a campaign folder
/// (`campaign.json`); `plots` = false skips the PNG files.
pub fn write_report(dir: &Path, cache: &Path, with_plots: bool) -> anyhow::Result<ReportOutput> {
    if dir.join("campaign.json").is_file() {
        campaign_report(dir, cache, with_plots)
    } else if dir.join("result.json").is_file() {
        run_report(dir, cache, with_plots)
    } else {
        bail!(crate::UsageError(format!(
            "{}: neither a campaign folder (campaign.json) nor a run folder (result.json)",
            dir.display()
        )))
    }
}

fn write_text(dir: &Path, text: &str, md: &str) -> anyhow::Result<()> {
    fs::write(dir.join("report.txt"), text).with_context(|| format!("{}", dir.display()))?;
    fs::write(dir.join("report.md"), md).with_context(|| format!("{}", dir.display()))?;
    Ok(())
}

fn run_report(dir: &Path, cache: &Path, with_plots: bool) -> anyhow::Result<ReportOutput> {
    let p = dir.join("result.json");
    let result: RunResult =
        serde_json::from_str(&fs::read_to_string(&p).with_context(|| format!("{}", p.display()))?)
            .with_context(|| format!("{}", p.display()))?;
    let table = Table1 {
        gp: Some(("this run".into(), Quantities::of(&result))),
        mc: Vec::new(),
    };
    let mut text = format!("Run {}\n\n", dir.display());
    text.push_str(&table.text());
    let _ = writeln!(
        text,
        "\ntau = 1 reached: {}; {} ticks; {} guidance intervals; loop wall {:.2} s",
        result.reached_tau1, result.ticks, result.guidance_intervals, result.wall_s
    );
    let md = format!("# Run `{}`\n\n{}", dir.display(), table.markdown());
    write_text(dir, &text, &md)?;
    let mut plot_files = Vec::new();
    if with_plots {
        let sc = Scenario::load(&dir.join("scenario.resolved.toml"))?;
        let tables = tables_for(&sc, cache)?;
        let pdir = dir.join("plots");
        fs::create_dir_all(&pdir)?;
        plot_files.extend(nominal_figures(&tables, &pdir)?);
        let rec = RunRecords::load(dir, None)?;
        plot_files.extend(run_figures(
            &[rec],
            &tables,
            sc.mission.r_earth_m,
            "run",
            None,
            &pdir,
        )?);
    }
    let latency_plot = if with_plots {
        crate::latency::latency_png(dir)?
    } else {
        None
    };
    Ok(ReportOutput {
        latency_plot: latency_plot.map(|p| p.display().to_string()),
        dir: dir.display().to_string(),
        kind: "run",
        table,
        bounds: Vec::new(),
        summary: None,
        plots: plot_files.iter().map(|p| p.display().to_string()).collect(),
        text,
    })
}

/// `runs.csv`: one row per run of the campaign, in index order.
fn runs_csv(c: &Campaign, base: &Scenario) -> String {
    let mut s = String::from(
        "index,status,dr_km,dphi_deg,dvr_m_s,dvt_m_s,dvn_m_s,tf_days,reached_tau1,ticks,guidance_intervals,wall_s,max_mx_nm,max_my_nm,max_mz_nm,max_pointing_err_deg_after_1h,mass_final_kg,dr0_m,dphi0_deg,dv0_r_m_s,dv0_t_m_s,dv0_n_m_s,euler_psi_deg,euler_theta_deg,euler_phi_deg,omega0_x_deg_s,omega0_y_deg_s,omega0_z_deg_s,error\n",
    );
    for i in c.id.indices() {
        let sc = sample_run(base, i);
        let d = &sc.initial;
        let draw = format!(
            "{},{},{},{},{},{},{},{},{},{},{}",
            d.dr0_m,
            d.dphi0_deg,
            d.dv0_rtn_m_s[0],
            d.dv0_rtn_m_s[1],
            d.dv0_rtn_m_s[2],
            d.euler_321_deg[0],
            d.euler_321_deg[1],
            d.euler_321_deg[2],
            d.omega0_deg_s[0],
            d.omega0_deg_s[1],
            d.omega0_deg_s[2]
        );
        match c.entries.get(&i) {
            None => {
                let _ = writeln!(s, "{i},missing,,,,,,,,,,,,,,,,{draw},");
            }
            Some(e) => match (&e.status, &e.result) {
                (RunStatus::Ok, Some(r)) => {
                    let _ = writeln!(
                        s,
                        "{i},ok,{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{draw},",
                        r.dr_km,
                        r.dphi_deg,
                        r.dvr_m_s,
                        r.dvt_m_s,
                        r.dvn_m_s,
                        r.tf_days,
                        r.reached_tau1,
                        r.ticks,
                        r.guidance_intervals,
                        r.wall_s,
                        r.max_torque_nm[0],
                        r.max_torque_nm[1],
                        r.max_torque_nm[2],
                        r.max_pointing_err_deg_after_1h,
                        r.mass_final_kg
                    );
                }
                _ => {
                    let msg = e
                        .error
                        .clone()
                        .unwrap_or_default()
                        .replace(['"', '\n'], " ");
                    let _ = writeln!(s, "{i},failed,,,,,,,,,,,,,,,,{draw},\"{msg}\"");
                }
            },
        }
    }
    s
}

/// One line: does every run of the folder have a result that reached τ = 1?
fn verdict(s: &CampaignSummary) -> String {
    let missing = s.runs - s.completed - s.failed;
    if s.failed == 0 && missing == 0 && s.reached_tau1 == s.runs {
        format!(
            "every run reached tau = 1 ({} of {})",
            s.reached_tau1, s.runs
        )
    } else {
        format!(
            "NOT every run reached tau = 1: {} failed, {} not run yet, {} ended before tau = 1 (of {}); the mean and σ rows cover the completed runs only",
            s.failed,
            missing,
            s.completed - s.reached_tau1,
            s.runs
        )
    }
}

fn campaign_report(dir: &Path, cache: &Path, with_plots: bool) -> anyhow::Result<ReportOutput> {
    let c = Campaign::load(dir)?;
    let base = Scenario::load(&dir.join("base.resolved.toml"))?;
    let mut summary = c.summary();
    // Keep the wall time of the invocation that wrote summary.json, if any.
    if let Ok(t) = fs::read_to_string(dir.join("summary.json")) {
        if let Ok(old) = serde_json::from_str::<CampaignSummary>(&t) {
            summary.wall_s = old.wall_s;
        }
    }
    let table = Table1 {
        gp: summary.gp.map(|q| ("rig".to_string(), q)),
        mc: vec![McRows::of(&summary)],
    };
    let bounds = table.bound_lines();
    let mut text = format!(
        "Campaign {} (seed {}, {} runs{})\n\n",
        dir.display(),
        c.id.seed,
        c.id.runs,
        c.id.shard.map_or(String::new(), |s| format!(", shard {s}"))
    );
    text.push_str(&table.text());
    text.push('\n');
    let _ = writeln!(
        text,
        "runs {}: completed {}, failed {}, reached tau = 1: {} of {}{}",
        summary.runs,
        summary.completed,
        summary.failed,
        summary.reached_tau1,
        summary.completed,
        match summary.gp_reached_tau1 {
            Some(b) => format!("; GP reached tau = 1: {b}"),
            None => String::new(),
        }
    );
    if !summary.not_reached_tau1.is_empty() {
        let _ = writeln!(
            text,
            "did not reach tau = 1: runs {:?}",
            summary.not_reached_tau1
        );
    }
    for f in &summary.failures {
        let _ = writeln!(
            text,
            "FAILED run {}: {}",
            f.index.map_or("gp".to_string(), |i| i.to_string()),
            f.error
        );
    }
    let verdict = verdict(&summary);
    let _ = writeln!(text, "{verdict}");
    for b in &bounds {
        let _ = writeln!(text, "{b} (over the {} completed runs)", summary.completed);
    }
    let _ = writeln!(
        text,
        "wall time {:.1} s (this invocation); sum of the runs' loop times {:.1} s",
        summary.wall_s, summary.runs_wall_s
    );
    let mut md = format!(
        "# Campaign `{}`\n\nSeed {}, {} runs; completed {}, failed {}, reached τ = 1: {}.\n\n",
        dir.display(),
        c.id.seed,
        summary.runs,
        summary.completed,
        summary.failed,
        summary.reached_tau1
    );
    md.push_str(&table.markdown());
    md.push('\n');
    let _ = writeln!(md, "**{verdict}**\n");
    for b in &bounds {
        let _ = writeln!(md, "- {b} (over the {} completed runs)", summary.completed);
    }
    write_text(dir, &text, &md)?;
    fs::write(dir.join("runs.csv"), runs_csv(&c, &base))?;
    let mut plot_files = Vec::new();
    if with_plots {
        let tables = tables_for(&base, cache)?;
        let pdir = dir.join("plots");
        fs::create_dir_all(&pdir)?;
        plot_files.extend(nominal_figures(&tables, &pdir)?);
        let mut recs = Vec::new();
        for (i, e) in &c.entries {
            if e.status != RunStatus::Ok {
                continue;
            }
            let rd = dir.join(&e.run_dir);
            if rd.join("records.csv").is_file() {
                recs.push(RunRecords::load(&rd, Some(*i))?);
            }
        }
        if !recs.is_empty() {
            plot_files.extend(run_figures(
                &recs,
                &tables,
                base.mission.r_earth_m,
                "MC campaign",
                Some(summary.runs),
                &pdir,
            )?);
        }
    }
    Ok(ReportOutput {
        dir: dir.display().to_string(),
        kind: "campaign",
        latency_plot: None,
        table,
        bounds,
        summary: Some(summary),
        plots: plot_files.iter().map(|p| p.display().to_string()).collect(),
        text,
    })
}

/// `rig report` arguments.
#[derive(clap::Args, Debug)]
pub struct ReportCli {
    /// A run folder (`rig run --out`) or a campaign folder (`rig mc`, `rig mc merge`); with
    /// several campaign folders (for example one per guidance law), each gets its own report
    /// and the output adds Table 1 with the MC rows of every folder side by side.
    #[arg(required = true, num_args = 1..)]
    pub dirs: Vec<PathBuf>,
    /// Skip the PNG plots (tables and CSV only).
    #[arg(long)]
    pub no_plots: bool,
    /// Print one JSON object (table, bounds, summary, plot files) instead of the text; with
    /// several folders `{reports: [...], table}`.
    #[arg(long)]
    pub json: bool,
}

/// Table 1 with the rows of several reports: the first GP row, every campaign's MC rows.
pub fn combined_table(reports: &[ReportOutput]) -> Table1 {
    Table1 {
        gp: reports.iter().find_map(|r| r.table.gp.clone()),
        mc: reports.iter().flat_map(|r| r.table.mc.clone()).collect(),
    }
}

/// The first campaign folder of `dirs` against each other campaign folder of the same seed
/// and runs, run by run ([`Paired`]): `(first, other, comparison)`.
fn paired_campaigns(dirs: &[PathBuf]) -> anyhow::Result<Vec<(String, String, Paired)>> {
    let mut campaigns = Vec::new();
    for d in dirs {
        if d.join("campaign.json").is_file() {
            campaigns.push(Campaign::load(d)?);
        }
    }
    let Some((first, rest)) = campaigns.split_first() else {
        return Ok(Vec::new());
    };
    Ok(rest
        .iter()
        .filter_map(|c| {
            Paired::of(first, c).map(|p| {
                (
                    first.dir.display().to_string(),
                    c.dir.display().to_string(),
                    p,
                )
            })
        })
        .collect())
}

/// One line of a run-by-run comparison of two campaigns.
pub fn paired_line(a: &str, b: &str, p: &Paired) -> String {
    let list = |v: &[u32]| {
        let items: Vec<String> = v.iter().map(u32::to_string).collect();
        format!("{} [{}]", v.len(), items.join(", "))
    };
    format!(
        "run by run, {a} and {b}: within 20 km in both {}; only in {a} {}; only in {b} {}; in neither {}",
        p.both,
        list(&p.only_first),
        list(&p.only_second),
        list(&p.neither)
    )
}

/// `rig report DIR...`.
pub fn main(cli: &ReportCli, cache: &Path) -> anyhow::Result<()> {
    let mut outs = Vec::new();
    for d in &cli.dirs {
        outs.push(write_report(d, cache, !cli.no_plots)?);
    }
    let combined = (outs.len() > 1).then(|| combined_table(&outs));
    let paired = paired_campaigns(&cli.dirs)?;
    if cli.json {
        match &combined {
            None => println!("{}", serde_json::to_string(&outs[0])?),
            Some(t) => {
                let paired: Vec<serde_json::Value> = paired
                    .iter()
                    .map(|(a, b, p)| serde_json::json!({ "first": a, "second": b, "runs": p }))
                    .collect();
                println!(
                    "{}",
                    serde_json::json!({
                        "reports": outs,
                        "table": t,
                        "bounds": t.bound_lines(),
                        "paired": paired
                    })
                )
            }
        }
        return Ok(());
    }
    for (out, d) in outs.iter().zip(&cli.dirs) {
        print!("{}", out.text);
        if !out.plots.is_empty() {
            println!("{} plots in {}", out.plots.len(), d.join("plots").display());
        }
        if let Some(p) = &out.latency_plot {
            println!("latency plot (real-time run): {p}");
        }
        println!();
    }
    if let Some(t) = combined {
        println!("Table 1, one row per law ({} folders)\n", outs.len());
        print!("{}", t.text());
        for b in t.bound_lines() {
            println!("{b}");
        }
        for (a, b, p) in &paired {
            println!("{}", paired_line(a, b, p));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_shows_the_papers_rows_beside_ours() {
        let t = Table1 {
            gp: Some(("rig".into(), PAPER_GP)),
            mc: vec![McRows {
                law: Law::PaperLaw,
                steady_thrust: false,
                mean: PAPER_MC_MEAN,
                std: PAPER_MC_STD,
                runs: 100,
                failed: 0,
                within_1km: 10,
                within_20km: 100,
                beyond_20km: 0,
                reached_tau1: 100,
            }],
        };
        let s = t.text();
        // The paper's numbers as printed in Table 1.
        for v in [
            "-0.010", "-5.90e-9", "50.360", "-1.687", "11.945", "1.60e-3", "0.210",
        ] {
            assert!(s.contains(v), "{v} missing in\n{s}");
        }
        // Header, 2 GP rows, 4 MC rows, the law's count line and the paper's.
        assert_eq!(s.lines().count(), 9, "{s}");
        assert!(
            s.contains("within 1 km 10, within 20 km 100, beyond 20 km or failed 0"),
            "{s}"
        );
        let md = t.markdown();
        assert_eq!(md.lines().count(), 11, "{md}");
        // The paper's own σ row passes three bounds and exceeds σ Δv_rf ≤ 1.1 (1.102).
        let b = t.bound_lines();
        assert_eq!(
            b.iter().filter(|l| l.ends_with("EXCEEDED")).count(),
            1,
            "{b:?}"
        );
    }

    #[test]
    fn two_laws_give_a_row_each_beside_the_papers() {
        let row = |law, runs, w1, w20| McRows {
            law,
            steady_thrust: false,
            mean: PAPER_MC_MEAN,
            std: PAPER_MC_STD,
            runs,
            failed: 0,
            within_1km: w1,
            within_20km: w20,
            beyond_20km: runs - w20,
            reached_tau1: runs,
        };
        let t = Table1 {
            gp: None,
            mc: vec![
                row(Law::PaperLaw, 100, 53, 53),
                row(Law::Replan, 100, 100, 100),
                McRows {
                    steady_thrust: true,
                    ..row(Law::PaperLaw, 100, 70, 70)
                },
            ],
        };
        let s = t.text();
        // Header, 3 mean rows and the paper's, 3 σ rows and the paper's, 4 count lines.
        assert_eq!(s.lines().count(), 13, "{s}");
        // The same law without thrust fluctuations is a row of its own, labelled so.
        assert!(
            s.contains("MC mean   VTD-NOG, the paper's law, steady thrust (100 runs)"),
            "{s}"
        );
        assert!(
            s.contains("the paper's law, steady thrust: 100 runs, within 1 km 70"),
            "{s}"
        );
        assert!(
            s.contains("MC mean   VTD-NOG, the paper's law (100 runs)"),
            "{s}"
        );
        assert!(
            s.contains("MC σ      VTD-NOG + re-plan (this rig) (100 runs)"),
            "{s}"
        );
        assert!(s.contains("the paper's law: 100 runs, within 1 km 53, within 20 km 53, beyond 20 km or failed 47"), "{s}");
        // Every law is judged on its own σ row, and says which it is.
        let b = t.bound_lines();
        assert_eq!(b.len(), 3 * STD_BOUNDS.len());
        assert!(b[0].starts_with("VTD-NOG, the paper's law: "), "{b:?}");
    }
}
