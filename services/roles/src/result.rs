//! The final errors against GEO: `result.json` of a run, and `rig run --json`.

use serde::{Deserialize, Serialize};

/// Final errors against GEO and run figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// \[km\] r_f − R_GEO.
    pub dr_km: f64,
    /// \[deg\] φ_f.
    pub dphi_deg: f64,
    /// \[m/s\] v_rf.
    pub dvr_m_s: f64,
    /// \[m/s\] v_tf − √(μ/R_GEO).
    pub dvt_m_s: f64,
    /// \[m/s\] v_nf.
    pub dvn_m_s: f64,
    /// \[d\] final (cut-off) time.
    pub tf_days: f64,
    /// \[s\] wall time of the loop.
    pub wall_s: f64,
    /// Plant ticks integrated.
    pub ticks: u64,
    /// Guidance intervals commanded.
    pub guidance_intervals: u64,
    /// True when the guidance reached τ = 1 (false: stopped early or by the safety limit).
    pub reached_tau1: bool,
    /// \[N m\] largest |applied torque| per body axis.
    pub max_torque_nm: [f64; 3],
    /// \[deg\] largest principal angle between R and R_c after the first hour.
    pub max_pointing_err_deg_after_1h: f64,
    /// \[N m s\] largest |wheel momentum| per body axis (0 for the ideal wheels).
    #[serde(default)]
    pub max_wheel_momentum_nms: [f64; 3],
    /// \[kg\] final mass.
    pub mass_final_kg: f64,
    /// Final polar state \[m, rad, rad, m/s, m/s, m/s\].
    pub final_polar: [f64; 6],
}

/// What the final errors are computed from, besides the final navigation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunFigures {
    /// \[s\] wall time.
    pub wall_s: f64,
    /// Ticks integrated.
    pub ticks: u64,
    /// Guidance intervals commanded.
    pub guidance_intervals: u64,
    /// The cut-off was reached.
    pub reached_tau1: bool,
    /// \[N m\] largest |applied torque| per axis.
    pub max_torque_nm: [f64; 3],
    /// \[rad\] largest pointing error after the first hour.
    pub max_pointing_err_rad_after_1h: f64,
    /// \[N m s\] largest |wheel momentum| per axis.
    pub max_wheel_momentum_nms: [f64; 3],
}

impl RunResult {
    /// The one-line summary of the final errors that `rig run` prints (both modes).
    pub fn final_errors_line(&self) -> String {
        format!(
            "final errors: dr {:.4} km, dphi {:.3e} deg, dv_r {:.4} m/s, dv_t {:.4} m/s, dv_n {:.3e} m/s; t_f {:.4} d",
            self.dr_km, self.dphi_deg, self.dvr_m_s, self.dvt_m_s, self.dvn_m_s, self.tf_days
        )
    }

    /// The final errors of `nav` against the circular orbit of radius `r_geo_m` \[m\] about
    /// μ = `mu_m3_s2` \[m³/s²\]; `None` for a non-finite final state.
    pub fn of(
        nav: &plant::Navigation,
        mu_m3_s2: f64,
        r_geo_m: f64,
        f: &RunFigures,
    ) -> Option<Self> {
        let x = nav.polar;
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(Self {
            dr_km: (x[0] - r_geo_m) / 1e3,
            dphi_deg: x[2].to_degrees(),
            dvr_m_s: x[3],
            dvt_m_s: x[4] - (mu_m3_s2 / r_geo_m).sqrt(),
            dvn_m_s: x[5],
            tf_days: nav.t_s / frames::consts::DAY_S,
            wall_s: f.wall_s,
            ticks: f.ticks,
            guidance_intervals: f.guidance_intervals,
            reached_tau1: f.reached_tau1,
            max_torque_nm: f.max_torque_nm,
            max_pointing_err_deg_after_1h: f.max_pointing_err_rad_after_1h.to_degrees(),
            max_wheel_momentum_nms: f.max_wheel_momentum_nms,
            mass_final_kg: nav.mass_kg,
            final_polar: x,
        })
    }
}
