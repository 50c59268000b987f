//! `rig domain`: the domain of convergence of a guidance law. The law of a scenario's
//! `[guidance]` section (for the paper's law alone, scenarios/mc-paper-law.toml) is flown
//! from every point of a grid of initial displacements, and the final radius error of each
//! flight is mapped: `domain.csv` (one row per point: the two axis values under their keys,
//! then the final errors `final_dr_km` … `final_dvn_m_s`, `tf_days`, `reached_tau1`, the
//! largest correction and the steering loss), `domain.png` (log colour of |Δr_f|)
//! and `domain.json` (the boundary along each row of the grid).
//!
//! Two truths can be flown (`--model`):
//! - `guidance`: the guidance's own model (`guidance::flight`): a point mass, no
//!   perturbation, the nominal thrust, steering exactly to the commanded angles;
//! - `rig`: the in-process closed loop of the scenario: its truth plant (perturbations,
//!   thrust fluctuation coefficients as set), the PD-RM attitude loop and the wheels, with
//!   no dispersion and no attitude error. A scenario without perturbations isolates the
//!   attitude loop's part.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::Context;
use guidance::flight::{fly, FlightOptions};
use guidance::tables::GuidanceTables;
use plotters::prelude::*;
use serde::Serialize;

use crate::closed_loop::{self, NullSink};
use crate::run::tables_for;
use crate::scenario::Scenario;

/// An initial-displacement component a grid axis may vary.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Component {
    /// [km] δr₀.
    DrKm,
    /// [deg] δφ₀.
    DphiDeg,
    /// [m/s] δv_r0.
    DvrMS,
    /// [m/s] δv_t0.
    DvtMS,
    /// [m/s] δv_n0.
    DvnMS,
}

impl Component {
    const ALL: [(&'static str, Component); 5] = [
        ("dr_km", Component::DrKm),
        ("dphi_deg", Component::DphiDeg),
        ("dvr_m_s", Component::DvrMS),
        ("dvt_m_s", Component::DvtMS),
        ("dvn_m_s", Component::DvnMS),
    ];

    /// The axis name (and CSV column) of the component.
    pub fn key(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(_, c)| *c == self)
            .map_or("?", |(k, _)| k)
    }

    /// Axis label with its unit.
    fn label(self) -> &'static str {
        match self {
            Component::DrKm => "initial radius error [km]",
            Component::DphiDeg => "initial latitude error [deg]",
            Component::DvrMS => "initial radial velocity error [m/s]",
            Component::DvtMS => "initial transverse velocity error [m/s]",
            Component::DvnMS => "initial normal velocity error [m/s]",
        }
    }

    /// Adds `v` (in the component's unit) to an SI polar displacement
    /// `[m, rad, rad, m/s, m/s, m/s]`.
    fn add_to(self, dx: &mut [f64; 6], v: f64) {
        match self {
            Component::DrKm => dx[0] += v * 1e3,
            Component::DphiDeg => dx[2] += v.to_radians(),
            Component::DvrMS => dx[3] += v,
            Component::DvtMS => dx[4] += v,
            Component::DvnMS => dx[5] += v,
        }
    }
}

/// One grid axis: `KEY=MIN:MAX:N`, N ≥ 2 equally spaced values from MIN to MAX.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Axis {
    /// The component.
    pub component: Component,
    /// First value.
    pub min: f64,
    /// Last value.
    pub max: f64,
    /// Number of values.
    pub n: usize,
}

impl Axis {
    /// The axis values.
    pub fn values(&self) -> Vec<f64> {
        (0..self.n)
            .map(|i| self.min + (self.max - self.min) * i as f64 / (self.n - 1) as f64)
            .collect()
    }
}

impl FromStr for Axis {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let keys = || {
            Component::ALL
                .iter()
                .map(|(k, _)| *k)
                .collect::<Vec<_>>()
                .join(", ")
        };
        let (key, range) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}`: expected KEY=MIN:MAX:N with KEY one of {}", keys()))?;
        let component = Component::ALL
            .iter()
            .find(|(k, _)| *k == key.trim())
            .map(|(_, c)| *c)
            .ok_or_else(|| format!("`{key}`: unknown component (one of {})", keys()))?;
        let parts: Vec<&str> = range.split(':').collect();
        let [lo, hi, n] = parts[..] else {
            return Err(format!("`{range}`: expected MIN:MAX:N"));
        };
        let num = |t: &str| -> Result<f64, String> {
            let v: f64 = t
                .trim()
                .parse()
                .map_err(|_| format!("`{t}`: not a number"))?;
            // 1e6 of any unit here (km, deg, m/s) is far beyond any sensible displacement.
            if !v.is_finite() || v.abs() > 1e6 {
                return Err(format!("`{t}`: must be finite and within ±1e6"));
            }
            Ok(v)
        };
        let (min, max) = (num(lo)?, num(hi)?);
        let n: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("`{n}`: N must be a whole number"))?;
        if !(2..=401).contains(&n) {
            return Err(format!("N = {n}: must be in [2, 401]"));
        }
        if max <= min {
            return Err(format!("{min}:{max}: MAX must be above MIN"));
        }
        Ok(Axis {
            component,
            min,
            max,
            n,
        })
    }
}

/// One point to trace: `KEY=V[,KEY=V...]`, the components not named being 0.
#[derive(Clone, Debug, PartialEq)]
pub struct TracePoint {
    /// The components and their values.
    pub parts: Vec<(Component, f64)>,
}

impl TracePoint {
    /// The SI polar displacement.
    pub fn dx_si(&self) -> [f64; 6] {
        let mut dx = [0.0; 6];
        for (c, v) in &self.parts {
            c.add_to(&mut dx, *v);
        }
        dx
    }

    /// `KEY=V,...` as given.
    pub fn label(&self) -> String {
        self.parts
            .iter()
            .map(|(c, v)| format!("{}={v}", c.key()))
            .collect::<Vec<_>>()
            .join(",")
    }
}

impl FromStr for TracePoint {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let mut parts = Vec::new();
        for item in s.split(',') {
            // Reuse the axis grammar for the key and the number: KEY=V is KEY=V:V+1:2.
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| format!("`{item}`: expected KEY=VALUE"))?;
            let a: Axis = format!(
                "{k}={v}:{}:2",
                v.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("`{v}`: not a number"))?
                    + 1.0
            )
            .parse()?;
            if parts.iter().any(|(c, _)| *c == a.component) {
                return Err(format!("`{k}` given twice"));
            }
            parts.push((a.component, a.min));
        }
        Ok(Self { parts })
    }
}

/// Which truth the flights use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Truth {
    /// The guidance's own model: point mass, no perturbation, exact steering.
    Guidance,
    /// The scenario's in-process closed loop: truth plant, attitude loop, wheels.
    Rig,
}

/// `rig domain` arguments.
#[derive(clap::Args, Debug)]
pub struct DomainCli {
    /// Scenario file: the mission, tables and [guidance] law (with --truth rig also the
    /// plant, attitude and wheels), e.g. scenarios/mc-paper-law.toml.
    pub file: PathBuf,
    /// Horizontal grid axis, KEY=MIN:MAX:N (KEY: dr_km, dphi_deg, dvr_m_s, dvt_m_s, dvn_m_s).
    #[arg(long, default_value = "dvt_m_s=-60:60:13")]
    pub x: Axis,
    /// Vertical grid axis, KEY=MIN:MAX:N.
    #[arg(long, default_value = "dr_km=-30:30:13")]
    pub y: Axis,
    /// What the law is flown on.
    #[arg(long, value_enum, default_value = "guidance")]
    pub truth: Truth,
    /// Output folder (domain.csv, domain.png, domain.json); created if missing, its
    /// domain.* files are replaced.
    #[arg(long)]
    pub out: PathBuf,
    /// Parallel flights, in [1, 1024] (default: the available cores).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    pub jobs: Option<u16>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Instead of the grid: fly these points (`KEY=V[,KEY=V...]`, repeatable) on the
    /// guidance model and write each guidance interval (trace.csv) and the growth of the
    /// displacement, the time-of-flight estimate and the corrections (trace.png).
    #[arg(long)]
    pub trace: Vec<TracePoint>,
}

/// One flight of the grid.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Point {
    /// Value on the x axis.
    pub x: f64,
    /// Value on the y axis.
    pub y: f64,
    /// [km] Δr_f.
    pub dr_km: f64,
    /// [deg] Δφ_f.
    pub dphi_deg: f64,
    /// [m/s] Δv_rf.
    pub dvr_m_s: f64,
    /// [m/s] Δv_tf.
    pub dvt_m_s: f64,
    /// [m/s] Δv_nf.
    pub dvn_m_s: f64,
    /// [d] t_f (the time limit when τ = 1 was not reached).
    pub tf_days: f64,
    /// The guidance reached τ = 1.
    pub reached_tau1: bool,
    /// [deg] largest commanded correction |δα|, |δβ| (guidance truth only; NaN otherwise).
    pub max_du_deg: f64,
    /// [m/s] thrust the corrections lost along the nominal direction (guidance truth only).
    pub steering_loss_m_s: f64,
    /// The flight failed outright (the message is in the CSV).
    pub failed: bool,
}

impl Point {
    /// Within `km` of GEO's radius and at τ = 1.
    pub fn within(&self, km: f64) -> bool {
        !self.failed && self.reached_tau1 && self.dr_km.abs() <= km
    }
}

/// Along one row of the grid (y fixed): the converged stretch around the x nearest 0.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct RowBoundary {
    /// The row's y value.
    pub y: f64,
    /// Smallest x of the stretch within 20 km (None: the point nearest x = 0 is outside).
    pub x_min_in: Option<f64>,
    /// The grid point below it that is outside (None: the stretch reaches the grid's edge).
    pub x_min_out: Option<f64>,
    /// Largest x of the stretch.
    pub x_max_in: Option<f64>,
    /// The grid point above it that is outside.
    pub x_max_out: Option<f64>,
}

/// The JSON of `rig domain --json` (and `domain.json`).
#[derive(Debug, Serialize)]
pub struct Summary {
    /// Scenario file.
    pub file: String,
    /// Truth flown.
    pub truth: Truth,
    /// The x axis.
    pub x: Axis,
    /// The y axis.
    pub y: Axis,
    /// Points flown.
    pub points: usize,
    /// Points within 1 km of GEO's radius at τ = 1.
    pub within_1km: usize,
    /// Points within 20 km.
    pub within_20km: usize,
    /// Points that reached τ = 1.
    pub reached_tau1: usize,
    /// The converged stretch of each row.
    pub boundary: Vec<RowBoundary>,
    /// Files written.
    pub files: Vec<String>,
    /// [s] wall time.
    pub wall_s: f64,
}

/// The converged (≤ 20 km) stretch of a row around its point nearest x = 0.
fn row_boundary(y: f64, row: &[Point]) -> RowBoundary {
    let mut b = RowBoundary {
        y,
        x_min_in: None,
        x_min_out: None,
        x_max_in: None,
        x_max_out: None,
    };
    let Some(c) = (0..row.len()).min_by(|&i, &j| row[i].x.abs().total_cmp(&row[j].x.abs())) else {
        return b;
    };
    if !row[c].within(20.0) {
        return b;
    }
    let mut lo = c;
    while lo > 0 && row[lo - 1].within(20.0) {
        lo -= 1;
    }
    let mut hi = c;
    while hi + 1 < row.len() && row[hi + 1].within(20.0) {
        hi += 1;
    }
    b.x_min_in = Some(row[lo].x);
    b.x_min_out = lo.checked_sub(1).map(|i| row[i].x);
    b.x_max_in = Some(row[hi].x);
    b.x_max_out = row.get(hi + 1).map(|p| p.x);
    b
}

/// Flies one grid point.
fn fly_point(
    cli: &DomainCli,
    sc: &Scenario,
    tables: &Arc<GuidanceTables>,
    x: f64,
    y: f64,
) -> (Point, String) {
    let mut dx = [0.0; 6];
    cli.x.component.add_to(&mut dx, x);
    cli.y.component.add_to(&mut dx, y);
    let mut p = Point {
        x,
        y,
        dr_km: f64::NAN,
        dphi_deg: f64::NAN,
        dvr_m_s: f64::NAN,
        dvt_m_s: f64::NAN,
        dvn_m_s: f64::NAN,
        tf_days: f64::NAN,
        reached_tau1: false,
        max_du_deg: f64::NAN,
        steering_loss_m_s: f64::NAN,
        failed: false,
    };
    let day = frames::consts::DAY_S;
    match cli.truth {
        Truth::Guidance => {
            let u = tables.units;
            let mut x0 = u.state_to_si(&tables.x0);
            for (a, d) in x0.iter_mut().zip(dx) {
                *a += d;
            }
            match fly(tables.clone(), sc.guidance, &x0, &FlightOptions::default()) {
                Ok(f) => {
                    p.dr_km = f.dr_m / 1e3;
                    p.dphi_deg = f.dphi_rad.to_degrees();
                    p.dvr_m_s = f.dvr_m_s;
                    p.dvt_m_s = f.dvt_m_s;
                    p.dvn_m_s = f.dvn_m_s;
                    p.tf_days = f.tf_s / day;
                    p.reached_tau1 = f.reached_tau1;
                    p.max_du_deg = f.max_du_rad.to_degrees();
                    p.steering_loss_m_s = f.steering_loss_m_s;
                    let why = f
                        .stopped
                        .map_or(String::new(), |e| format!("guidance stopped: {e}"));
                    (p, why)
                }
                Err(e) => {
                    p.failed = true;
                    (p, e.to_string())
                }
            }
        }
        Truth::Rig => {
            let mut s = sc.clone();
            s.initial.dr0_m = dx[0];
            s.initial.dphi0_deg = dx[2].to_degrees();
            s.initial.dv0_rtn_m_s = [dx[3], dx[4], dx[5]];
            s.initial.euler_321_deg = [0.0; 3];
            s.initial.omega0_deg_s = [0.0; 3];
            let r = closed_loop::closed_loop(&s, tables.clone())
                .and_then(|mut lp| lp.run(&mut NullSink));
            match r {
                Ok(r) => {
                    p.dr_km = r.dr_km;
                    p.dphi_deg = r.dphi_deg;
                    p.dvr_m_s = r.dvr_m_s;
                    p.dvt_m_s = r.dvt_m_s;
                    p.dvn_m_s = r.dvn_m_s;
                    p.tf_days = r.tf_days;
                    p.reached_tau1 = r.reached_tau1;
                    (p, String::new())
                }
                Err(e) => {
                    p.failed = true;
                    (p, format!("{e:#}"))
                }
            }
        }
    }
}

/// Colour of log10 |Δr_f| [km] on the map's scale, from 1e-3 km (blue) to 1e5 km (red).
fn colour(log_km: f64) -> RGBColor {
    let s = ((log_km - LOG_LO) / (LOG_HI - LOG_LO)).clamp(0.0, 1.0);
    // A blue–cyan–green–yellow–red ramp.
    let stops: [(f64, [f64; 3]); 5] = [
        (0.0, [40.0, 60.0, 200.0]),
        (0.25, [40.0, 190.0, 220.0]),
        (0.5, [60.0, 190.0, 70.0]),
        (0.75, [240.0, 210.0, 40.0]),
        (1.0, [210.0, 40.0, 30.0]),
    ];
    let k = stops
        .windows(2)
        .position(|w| s <= w[1].0)
        .unwrap_or(stops.len() - 2);
    let (a, b) = (stops[k], stops[k + 1]);
    let f = (s - a.0) / (b.0 - a.0);
    let c = |i: usize| (a.1[i] + f * (b.1[i] - a.1[i])).round() as u8;
    RGBColor(c(0), c(1), c(2))
}

/// log10 of the colour scale's ends, km.
const LOG_LO: f64 = -3.0;
const LOG_HI: f64 = 5.0;

fn draw_map(path: &Path, title: &str, cli: &DomainCli, pts: &[Point]) -> anyhow::Result<()> {
    crate::plots::ensure_font()?;
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("{}: {x}", path.display());
    let root = BitMapBackend::new(path, (1100, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (map, bar) = root.split_horizontally(960);
    let xs = cli.x.values();
    let ys = cli.y.values();
    let hx = (xs[1] - xs[0]) / 2.0;
    let hy = (ys[1] - ys[0]) / 2.0;
    let mut ch = ChartBuilder::on(&map)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (cli.x.min - hx)..(cli.x.max + hx),
            (cli.y.min - hy)..(cli.y.max + hy),
        )
        .map_err(|x| e(&x))?;
    ch.configure_mesh()
        .disable_mesh()
        .x_desc(cli.x.component.label())
        .y_desc(cli.y.component.label())
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|x| e(&x))?;
    ch.draw_series(pts.iter().map(|p| {
        let c = if p.failed || !p.dr_km.is_finite() {
            RGBColor(90, 90, 90)
        } else {
            colour(p.dr_km.abs().max(1e-12).log10())
        };
        Rectangle::new([(p.x - hx, p.y - hy), (p.x + hx, p.y + hy)], c.filled())
    }))
    .map_err(|x| e(&x))?;
    // Cells that never reached τ = 1: a black cross.
    ch.draw_series(
        pts.iter()
            .filter(|p| !p.reached_tau1)
            .map(|p| Cross::new((p.x, p.y), 6, BLACK.stroke_width(2))),
    )
    .map_err(|x| e(&x))?;
    // The 20 km boundary: a black outline around each cell within it.
    for p in pts.iter().filter(|p| p.within(20.0)) {
        ch.draw_series(std::iter::once(Rectangle::new(
            [(p.x - hx, p.y - hy), (p.x + hx, p.y + hy)],
            BLACK.stroke_width(1),
        )))
        .map_err(|x| e(&x))?;
    }
    // Colour bar.
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(44)
        .margin_bottom(62)
        .margin_right(8)
        .y_label_area_size(60)
        .caption("log10 |dr_f| [km]", ("sans-serif", 13))
        .build_cartesian_2d(0.0..1.0, LOG_LO..LOG_HI)
        .map_err(|x| e(&x))?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|x| e(&x))?;
    let steps = 80;
    cb.draw_series((0..steps).map(|i| {
        let a = LOG_LO + (LOG_HI - LOG_LO) * i as f64 / steps as f64;
        let b = LOG_LO + (LOG_HI - LOG_LO) * (i + 1) as f64 / steps as f64;
        Rectangle::new([(0.0, a), (1.0, b)], colour(0.5 * (a + b)).filled())
    }))
    .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// `rig domain FILE --trace P... --out DIR`: each point's intervals and their plot.
fn trace(cli: &DomainCli, sc: &Scenario, tables: &Arc<GuidanceTables>) -> anyhow::Result<()> {
    let day = frames::consts::DAY_S;
    let mut csv = String::from(
        "point,k,t_days,tau,tf_k_days,t_final_pred_days,dr_km,dv_m_s,max_dalpha_deg,max_dbeta_deg,residual_dr_m,residual_dvt_m_s,residual_energy_j_kg,steering_loss_m_s\n",
    );
    let mut curves: [Vec<crate::plots::Curve>; 4] = Default::default();
    let mut lines = Vec::new();
    for p in &cli.trace {
        let mut x0 = tables.units.state_to_si(&tables.x0);
        for (a, d) in x0.iter_mut().zip(p.dx_si()) {
            *a += d;
        }
        let f = fly(tables.clone(), sc.guidance, &x0, &FlightOptions::default())
            .map_err(|e| anyhow::anyhow!("trace {}: {e}", p.label()))?;
        let mut loss = 0.0;
        let mut c: [crate::plots::Curve; 4] = Default::default();
        for r in &f.intervals {
            let i = &r.info;
            loss += r.steering_loss_m_s;
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                p.label(),
                i.k,
                i.t_s / day,
                i.tau,
                i.tf_s / day,
                i.t_final_pred_s / day,
                i.dr_m / 1e3,
                i.dv_m_s,
                i.max_dalpha_rad.to_degrees(),
                i.max_dbeta_rad.to_degrees(),
                r.residual_si[0],
                r.residual_si[4],
                r.residual_energy_j_kg,
                r.steering_loss_m_s
            );
            let t = i.t_s / day;
            c[0].push((t, i.t_final_pred_s / day));
            c[1].push((t, i.dr_m / 1e3));
            c[2].push((t, i.max_dalpha_rad.to_degrees()));
            c[3].push((t, loss));
        }
        for (k, cv) in c.into_iter().enumerate() {
            curves[k].push(cv);
        }
        lines.push(format!(
            "{}: dr_f {:.3} km, t_f {:.4} d, reached tau = 1 {}{}, max correction {:.1} deg, steering loss {:.2} m/s",
            p.label(),
            f.dr_m / 1e3,
            f.tf_s / day,
            f.reached_tau1,
            f.stopped
                .as_ref()
                .map_or(String::new(), |e| format!(" (guidance stopped: {e})")),
            f.max_du_rad.to_degrees(),
            f.steering_loss_m_s
        ));
    }
    let csv_path = cli.out.join("trace.csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("{}", csv_path.display()))?;
    let labels = cli
        .trace
        .iter()
        .map(TracePoint::label)
        .collect::<Vec<_>>()
        .join("; ");
    let runs_label = format!("from {labels}");
    let trace_labels: Vec<String> = cli.trace.iter().map(TracePoint::label).collect();
    let titles = [
        (
            "predicted final time t_k + (1 - tau_k) t_f^(k)",
            "final time [d]",
        ),
        ("radius displacement at the sampling times", "dr_k [km]"),
        (
            "largest commanded |d alpha| of each interval",
            "|d alpha| [deg]",
        ),
        (
            "cumulative steering loss along the nominal direction",
            "loss [m/s]",
        ),
    ];
    let panels: Vec<crate::plots::Panel> = titles
        .iter()
        .zip(curves.iter())
        .map(|((title, y), runs)| crate::plots::Panel {
            title,
            x_label: "time [d]",
            y_label: y,
            runs,
            runs_label: &runs_label,
            nominal: None,
            nominal_label: "",
            markers: &[],
            y_from_x: f64::NEG_INFINITY,
            run_labels: &trace_labels,
            ..crate::plots::Panel::default()
        })
        .collect();
    let png = cli.out.join("trace.png");
    crate::plots::draw(&png, &panels)?;
    for l in lines {
        println!("{l}");
    }
    println!("wrote {}\nwrote {}", csv_path.display(), png.display());
    Ok(())
}

/// `rig domain FILE --out DIR`.
pub fn main(cli: &DomainCli, cache: &Path) -> anyhow::Result<()> {
    let start = Instant::now();
    let sc = Scenario::load(&cli.file)?;
    if !cli.trace.is_empty() {
        let tables = tables_for(&sc, cache)?;
        std::fs::create_dir_all(&cli.out)
            .with_context(|| format!("creating {}", cli.out.display()))?;
        return trace(cli, &sc, &tables);
    }
    if cli.x.component == cli.y.component {
        return Err(crate::UsageError(format!(
            "--x and --y both vary {}: give two different components",
            cli.x.component.key()
        ))
        .into());
    }
    let tables = tables_for(&sc, cache)?;
    std::fs::create_dir_all(&cli.out).with_context(|| format!("creating {}", cli.out.display()))?;
    let xs = cli.x.values();
    let ys = cli.y.values();
    let grid: Vec<(f64, f64)> = ys
        .iter()
        .flat_map(|&y| xs.iter().map(move |&x| (x, y)))
        .collect();
    let jobs = cli.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        usize::from,
    );
    let bar = if cli.json || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(grid.len() as u64)
    };
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<(Point, String)>>> = Mutex::new(vec![None; grid.len()]);
    std::thread::scope(|s| {
        for _ in 0..jobs.min(grid.len()) {
            s.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(&(x, y)) = grid.get(k) else { break };
                let r = fly_point(cli, &sc, &tables, x, y);
                if let Ok(mut o) = out.lock() {
                    o[k] = Some(r);
                }
                bar.inc(1);
            });
        }
    });
    bar.finish_and_clear();
    let results: Vec<(Point, String)> = out
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a flight thread panicked"))?
        .into_iter()
        .collect::<Option<Vec<_>>>()
        .context("a flight thread panicked")?;
    let pts: Vec<Point> = results.iter().map(|(p, _)| *p).collect();
    let mut csv = format!(
        "{},{},final_dr_km,final_dphi_deg,final_dvr_m_s,final_dvt_m_s,final_dvn_m_s,tf_days,reached_tau1,max_du_deg,steering_loss_m_s,error\n",
        cli.x.component.key(),
        cli.y.component.key()
    );
    for (p, err) in &results {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},\"{}\"",
            p.x,
            p.y,
            p.dr_km,
            p.dphi_deg,
            p.dvr_m_s,
            p.dvt_m_s,
            p.dvn_m_s,
            p.tf_days,
            p.reached_tau1,
            p.max_du_deg,
            p.steering_loss_m_s,
            err.replace('"', "'")
        );
    }
    let csv_path = cli.out.join("domain.csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("{}", csv_path.display()))?;
    let boundary: Vec<RowBoundary> = ys
        .iter()
        .enumerate()
        .map(|(j, &y)| row_boundary(y, &pts[j * xs.len()..(j + 1) * xs.len()]))
        .collect();
    let png = cli.out.join("domain.png");
    let title = format!(
        "final |dr_f| of {} on the {} truth",
        cli.file.display(),
        match cli.truth {
            Truth::Guidance => "guidance-model",
            Truth::Rig => "closed-loop",
        }
    );
    draw_map(&png, &title, cli, &pts)?;
    let summary = Summary {
        file: cli.file.display().to_string(),
        truth: cli.truth,
        x: cli.x,
        y: cli.y,
        points: pts.len(),
        within_1km: pts.iter().filter(|p| p.within(1.0)).count(),
        within_20km: pts.iter().filter(|p| p.within(20.0)).count(),
        reached_tau1: pts.iter().filter(|p| p.reached_tau1).count(),
        boundary,
        files: vec![
            csv_path.display().to_string(),
            png.display().to_string(),
            cli.out.join("domain.json").display().to_string(),
        ],
        wall_s: start.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_string(&summary)?;
    std::fs::write(cli.out.join("domain.json"), &json)?;
    if cli.json {
        println!("{json}");
    } else {
        println!(
            "{} points: {} within 1 km, {} within 20 km, {} reached tau = 1 ({:.1} s)",
            summary.points,
            summary.within_1km,
            summary.within_20km,
            summary.reached_tau1,
            summary.wall_s
        );
        for b in &summary.boundary {
            let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v}"));
            println!(
                "{} = {}: within 20 km for {} in [{}, {}] (outside at {} and {})",
                cli.y.component.key(),
                b.y,
                cli.x.component.key(),
                f(b.x_min_in),
                f(b.x_max_in),
                f(b.x_min_out),
                f(b.x_max_out)
            );
        }
        for f in &summary.files {
            println!("wrote {f}");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_axis_reads_key_range_and_count_and_refuses_bad_ones_naming_the_value() {
        let a: Axis = "dvt_m_s=-60:60:13".parse().unwrap();
        assert_eq!(a.component, Component::DvtMS);
        let v = a.values();
        assert_eq!(v.len(), 13);
        assert_eq!((v[0], v[6], v[12]), (-60.0, 0.0, 60.0));
        for (bad, names) in [
            ("dvt=-1:1:3", "`dvt`"),
            ("dr_km=1:-1:3", "1:-1"),
            ("dr_km=-1:1:1", "N = 1"),
            ("dr_km=-1:nan:3", "`nan`"),
            ("dr_km=-1:1e308:3", "`1e308`"),
            ("dr_km=-1:1", "`-1:1`"),
            ("dr_km", "`dr_km`"),
        ] {
            let e = bad.parse::<Axis>().unwrap_err();
            assert!(e.contains(names) && !e.contains('\n'), "{bad}: {e}");
        }
    }

    #[test]
    fn a_trace_point_sums_its_components_in_si() {
        let p: TracePoint = "dr_km=-13.5,dvt_m_s=-27.69,dphi_deg=0.1".parse().unwrap();
        let dx = p.dx_si();
        assert_eq!(dx[0], -13_500.0);
        assert_eq!(dx[4], -27.69);
        assert!((dx[2] - 0.1_f64.to_radians()).abs() < 1e-18);
        assert!("dr_km=1,dr_km=2"
            .parse::<TracePoint>()
            .unwrap_err()
            .contains("twice"));
    }

    #[test]
    fn the_row_boundary_brackets_the_converged_stretch_around_zero() {
        let pt = |x: f64, dr_km: f64| Point {
            x,
            y: 0.0,
            dr_km,
            dphi_deg: 0.0,
            dvr_m_s: 0.0,
            dvt_m_s: 0.0,
            dvn_m_s: 0.0,
            tf_days: 50.0,
            reached_tau1: true,
            max_du_deg: 0.0,
            steering_loss_m_s: 0.0,
            failed: false,
        };
        let row = [
            pt(-20.0, 9e3),
            pt(-10.0, 1e-3),
            pt(0.0, 0.0),
            pt(10.0, 5.0),
            pt(20.0, 30.0),
        ];
        let b = row_boundary(0.0, &row);
        assert_eq!((b.x_min_out, b.x_min_in), (Some(-20.0), Some(-10.0)));
        assert_eq!((b.x_max_in, b.x_max_out), (Some(10.0), Some(20.0)));
        // The point nearest 0 outside: no stretch.
        let row = [pt(-10.0, 0.0), pt(0.0, 50.0), pt(10.0, 0.0)];
        assert_eq!(row_boundary(0.0, &row).x_min_in, None);
    }
}
