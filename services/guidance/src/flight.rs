//! The online law flown on the guidance's own model: a point mass under the thrust of eq. 1
//! (no perturbation), steered exactly to the commanded angles (no attitude loop), the
//! dynamics of eqs. 3–6 integrated with classical RK4 at a fixed step in real time.
//!
//! This is the truth-free baseline of the law: what VTD-NOG does when the only departure
//! from the nominal is the initial displacement. `rig domain` maps its final errors over a
//! grid of initial displacements (docs/vtd-nog.md §10), and the per-interval records
//! ([`IntervalRecord`]) show where the law leaves its linear regime: each interval's flown
//! displacement against the one eqs. 26–28 predicted for it, and the thrust the steering
//! corrections cost along the nominal direction (a second-order term the linear model
//! leaves out).

use std::sync::Arc;

use ipc_types::GuidanceCommand;
use nalgebra::Vector6;

use crate::online::{OnlineConfig, OnlineError, OnlineGuidance, UpdateInfo};
use crate::tables::GuidanceTables;

/// How a flight is integrated and when it is given up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlightOptions {
    /// [s] RK4 step in real time; the sampling intervals (2 h, 3 min) must be multiples of
    /// it so that every update falls on a step (default 10 s).
    pub step_s: f64,
    /// The flight is given up (not reaching τ = 1) at this multiple of t_f* (default 1.2).
    pub max_time_factor: f64,
}

impl Default for FlightOptions {
    fn default() -> Self {
        Self {
            step_s: 10.0,
            max_time_factor: 1.2,
        }
    }
}

/// One guidance interval of a flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntervalRecord {
    /// What the update computed.
    pub info: UpdateInfo,
    /// [m, -, rad, m/s, m/s, m/s] measured δx_k minus the δx_k that the previous interval's
    /// integration of eqs. 26–28 predicted (ξ entry 0; all 0 for k = 0): the linear
    /// model's error over one interval.
    pub residual_si: [f64; 6],
    /// [J/kg] the residual's specific orbital energy, v·δv + μ/r²·δr on the nominal at τ_k.
    pub residual_energy_j_kg: f64,
    /// [m/s] thrust lost along the nominal direction by the steering corrections over the
    /// previous interval, ∫ n (1 − d(u)·d(u*)) dt (0 for k = 0).
    pub steering_loss_m_s: f64,
}

/// The end of a flight.
#[derive(Clone, Debug, PartialEq)]
pub struct Flight {
    /// True when the guidance reached τ = 1 (thrust cut off) before the time limit.
    pub reached_tau1: bool,
    /// [s] cut-off time (or the time limit).
    pub tf_s: f64,
    /// Final polar state, SI `[r m, ξ rad, φ rad, v_r, v_t, v_n m/s]`.
    pub final_si: [f64; 6],
    /// [m] r_f − R_GEO.
    pub dr_m: f64,
    /// [rad] φ_f.
    pub dphi_rad: f64,
    /// [m/s] v_rf.
    pub dvr_m_s: f64,
    /// [m/s] v_tf − √(μ/R_GEO).
    pub dvt_m_s: f64,
    /// [m/s] v_nf.
    pub dvn_m_s: f64,
    /// [rad] largest |δα| or |δβ| the law commanded (after its bound).
    pub max_du_rad: f64,
    /// [m/s] total steering loss, Σ of [`IntervalRecord::steering_loss_m_s`].
    pub steering_loss_m_s: f64,
    /// One record per guidance interval.
    pub intervals: Vec<IntervalRecord>,
    /// Why the guidance stopped before τ = 1, when an update was refused (for example a
    /// time-of-flight estimate driven to zero, which leaves no valid command): the flight
    /// ends there, with the state reached.
    pub stopped: Option<OnlineError>,
}

/// Flies the online law `cfg` from the polar SI state `x0_si` at t = 0 to the cut-off, the
/// time limit, or an update the guidance refuses ([`Flight::stopped`]), on the guidance
/// model of `tables`. An error is a state the model cannot integrate (r ≤ 0, not finite).
pub fn fly(
    tables: Arc<GuidanceTables>,
    cfg: OnlineConfig,
    x0_si: &[f64; 6],
    opts: &FlightOptions,
) -> Result<Flight, OnlineError> {
    let u = tables.units;
    let model = tables.model();
    let vu = u.vu_m_s();
    let t_limit_s = opts.max_time_factor * tables.tf_s();
    let mut g = OnlineGuidance::new(tables.clone(), cfg);
    let mut cmd = GuidanceCommand::ZERO;
    let mut x = Vector6::from_column_slice(&u.state_to_canonical(x0_si));
    let mut t_s = 0.0_f64;
    let mut intervals: Vec<IntervalRecord> = Vec::new();
    let mut loss_interval = 0.0_f64;
    let mut loss_total = 0.0_f64;
    let mut max_du: f64 = 0.0;
    // The window of the command in force: τ_k, t_k and t_f^(k), to evaluate u*(τ(t)).
    let mut window: Option<(f64, f64, f64)> = None;
    let mut stopped = None;
    let rhs = |tt: f64, y: &[f64; 6], dy: &mut [f64; 6], cmd: &GuidanceCommand| {
        let (a, b) = cmd.angles_at(tt * u.tu_s);
        let d = model.g(&Vector6::from_column_slice(y), &[a, b], tt);
        dy.copy_from_slice(d.as_slice());
    };
    loop {
        if !g.finished() && t_s >= g.next_sampling_s() {
            let t = g.tables();
            let pred = g.state().dx_pred;
            let tau_k = g.state().tau_next;
            let k = g.state().k;
            let nom = t.nominal_at(tau_k);
            let x_si = u.state_to_si(&[x[0], x[1], x[2], x[3], x[4], x[5]]);
            let info = match g.poll(t_s, &x_si, f64::NAN, &mut cmd) {
                Ok(Some(i)) => i,
                Ok(None) => return Err(OnlineError::Finished),
                Err(e) => {
                    stopped = Some(e);
                    break;
                }
            };
            let mut res = [0.0; 6];
            if k > 0 {
                for i in [0, 2, 3, 4, 5] {
                    res[i] = (x[i] - nom.x[i]) - pred[i];
                }
            }
            let (r, vr, vt, vn) = (nom.x[0], nom.x[3], nom.x[4], nom.x[5]);
            // Canonical μ = 1: δε = v_r δv_r + v_t δv_t + v_n δv_n + δr/r².
            let de = vr * res[3] + vt * res[4] + vn * res[5] + res[0] / (r * r);
            intervals.push(IntervalRecord {
                info,
                residual_si: u.state_to_si(&res),
                residual_energy_j_kg: de * vu * vu,
                steering_loss_m_s: loss_interval,
            });
            max_du = max_du.max(info.max_dalpha_rad).max(info.max_dbeta_rad);
            loss_interval = 0.0;
            window = Some((info.tau, info.t_s, info.tf_s));
        }
        let cutoff = g.finished().then(|| g.state().cutoff_t_s);
        if cutoff.is_some_and(|c| t_s >= c) || t_s >= t_limit_s {
            break;
        }
        // Next step end: the step grid, the next sampling, the cut-off, the limit.
        let mut t_end = t_s + opts.step_s;
        if !g.finished() {
            t_end = t_end.min(g.next_sampling_s());
        }
        if let Some(c) = cutoff {
            t_end = t_end.min(c);
        }
        t_end = t_end.min(t_limit_s);
        let h = t_end - t_s;
        if h <= 0.0 {
            break;
        }
        // Steering loss over the step (midpoint rule): n (1 − d(u)·d(u*)).
        if let Some((tau_k, t_k, tf_k)) = window {
            let tm = t_s + 0.5 * h;
            let (a, b) = cmd.angles_at(tm);
            let tau = (tau_k + (tm - t_k) / tf_k).min(1.0);
            let us = g.tables().nominal_at(tau).u;
            let dot = b.cos() * us[1].cos() * (a - us[0]).cos() + b.sin() * us[1].sin();
            let n = model.thrust_acc(tm / u.tu_s) * vu / u.tu_s;
            let l = n * (1.0 - dot) * h;
            loss_interval += l;
            loss_total += l;
        }
        let mut y = [x[0], x[1], x[2], x[3], x[4], x[5]];
        crate::ode::rk4_step(
            &mut |tt, yy: &[f64; 6], dy: &mut [f64; 6]| rhs(tt, yy, dy, &cmd),
            t_s / u.tu_s,
            &mut y,
            h / u.tu_s,
        );
        x = Vector6::from_column_slice(&y);
        t_s = t_end;
        if !x.iter().all(|v| v.is_finite()) || x[0] <= 0.0 {
            return Err(OnlineError::BadState(format!(
                "the flight left the model's domain at t = {t_s} s: {x:?}"
            )));
        }
    }
    let final_si = u.state_to_si(&[x[0], x[1], x[2], x[3], x[4], x[5]]);
    let p = &tables.params;
    let v_geo = (p.mu_m3_s2 / p.r_geo_m).sqrt();
    Ok(Flight {
        reached_tau1: g.finished() && t_s >= g.state().cutoff_t_s,
        tf_s: t_s,
        final_si,
        dr_m: final_si[0] - p.r_geo_m,
        dphi_rad: final_si[2],
        dvr_m_s: final_si[3],
        dvt_m_s: final_si[4] - v_geo,
        dvn_m_s: final_si[5],
        max_du_rad: max_du,
        steering_loss_m_s: loss_total,
        intervals,
        stopped,
    })
}
