//! Online VTD-NOG (paper eqs. 23–31, steps 1–8 of docs/vtd-nog.md §6): at each sampling time
//! the displacement from the nominal at the *normalized* time τ_k gives the time-of-flight
//! correction and the costate displacement; the linear neighboring system (26)–(28) is
//! integrated over the interval and turned into control corrections (eq. 24), and the
//! command over the whole interval is nominal + correction.
//!
//! The command of one interval is written into an `ipc_types::GuidanceCommand` (angles
//! sampled at equal time steps over the window, linearly interpolated by
//! `GuidanceCommand::angles_at`), the same object in process and on the wire.

use std::sync::Arc;

use ipc_types::range::{InvalidValue, Range};
use ipc_types::{CommandWindow, GuidanceCommand, InvalidField, COMMAND_SAMPLES};
use nalgebra::Vector6;
use serde::{Deserialize, Serialize};

use crate::dynamics::control_correction;
use crate::mission::MissionParams;
use crate::neighboring::linear_rhs;
use crate::nominal;
use crate::ode::rk4_step;
use crate::tables::{GuidanceTables, ShootLimits, TableOptions};

/// Sampling and mode of the online guidance (paper sec. "VTD-NOG & PD-RM applied").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnlineConfig {
    /// VTD-NOG on (default). Off: open loop, the nominal angles u*(t/t_f*) and cut-off at
    /// t_f*, for comparison.
    pub enabled: bool,
    /// [s] sampling interval while τ_k ≤ `fine_after_tau`, in [1, 864000] (10 d) and at
    /// least `[run] control_period_s` (paper: 2 h).
    pub coarse_interval_s: f64,
    /// [s] sampling interval after, in [1, 86400] and at least `[run] control_period_s`
    /// (paper: 3 min).
    pub fine_interval_s: f64,
    /// [-] τ beyond which the fine interval is used, in (0, 1) (paper: 0.995).
    pub fine_after_tau: f64,
    /// [-] angle samples per command window, in [2, 512] (default 512).
    pub command_samples: u32,
    /// [-] RK4 steps of the linear neighboring system between two command samples, in
    /// [1, 64] (default 1).
    pub substeps_per_sample: u32,
    /// [deg] bound on each control correction |δα|, |δβ|, in (0, 180] (default 60°: well
    /// beyond the GP case's 2.3°, far below a reversal).
    pub max_du_deg: f64,
    /// [deg] the bound on |δα|, |δβ| in the fine-sampling phase (the end game), in
    /// [0, 180]; 0 (the default, and not written when 0): `max_du_deg` throughout. With a
    /// tight `max_du_deg` (the saturated law of docs/vtd-nog.md §10), the end game keeps
    /// the authority its short horizon needs.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub max_du_fine_deg: f64,
    /// [-] bound on |dt_f^(k)| as a fraction of the plan's t_f*, in (0, 1] (default 0.5).
    pub max_dtf_fraction: f64,
    /// Re-plan: when the displacement from the nominal leaves the linear regime, solve a
    /// new minimum-time path from the measured state and continue VTD-NOG around it
    /// (default on; never triggered in the GP case, whose displacements stay below the
    /// thresholds). Off: the paper's VTD-NOG alone.
    pub replan: bool,
    /// [m] re-plan when |δr_k| exceeds this, in (0, 1e8] (default 50 km: twice the largest
    /// J2-driven displacement of the GP case).
    pub replan_dr_m: f64,
    /// [m/s] re-plan when the in-plane |(δv_r, δv_t)| exceeds this, in (0, 1e4] (default
    /// 40 m/s).
    pub replan_dv_m_s: f64,
    /// [s] at least this much time between two re-plans, in (0, 3.1536e8] (3650 d)
    /// (default 1 d).
    pub replan_spacing_s: f64,
    /// [s] no re-plan with less time to go than this, in (0, 3.1536e8] (default 6 h: the
    /// fine-sampling phase flies on the current plan).
    pub replan_min_time_to_go_s: f64,
    /// Thrust estimate: the thrust acceleration of the spacecraft, a = T/m = −c ṁ/m, from
    /// the mass flow measured between two sampling times (the mass the plant publishes),
    /// is used as the initial acceleration of every re-plan instead of the nominal
    /// n0 c/(c − n0 t) (default on). Off: re-plans assume the nominal thrust.
    pub estimate_thrust: bool,
    /// [-] re-plan also when the estimated thrust acceleration differs from the plan's by
    /// more than this fraction, in (0, 1] (default 0.01; same spacing and time-to-go rules).
    pub replan_thrust_fraction: f64,
    /// [s] the thrust trigger acts only with less time to go than this, in (0, 3.1536e8]
    /// (default 5 d: the end game, where the linear law has too little time left to absorb
    /// a thrust-level error; earlier the displacement thresholds decide).
    pub replan_thrust_window_s: f64,
    /// [s] correlation time assumed for the thrust deviation when a re-plan predicts the
    /// thrust over its time to go, in (0, 3.1536e8] (default 2 d).
    pub thrust_correlation_s: f64,
    /// [-] Newton iterations allowed to a re-plan, in [1, 100] (default 15; the offline
    /// nominal's solver keeps its own limit). A re-plan that does not converge keeps the
    /// plan.
    pub replan_max_iter: u32,
    /// [-] Newton iterations of the direct re-plan attempt from the plan's costates, in
    /// [1, 100] (default 6); when it fails the re-plan continues from the plan's own state.
    pub replan_direct_iter: u32,
    /// [-] integrator tolerance of a re-plan's nominal, in [1e-15, 1e-6] (default 1e-11;
    /// the offline nominal uses 1e-13). A re-plan's path guides one flight, and 1e-11
    /// leaves a terminal residual far below the guidance's other errors.
    pub replan_tol: f64,
    /// [-] integrator steps allowed per canonical time unit in a re-plan's shooting, in
    /// [1, 1e4] (default 40, about 6 times what a converging trial uses; a Newton trial
    /// that needs more is a failure).
    pub replan_max_steps_per_tu: f64,
}

impl Default for OnlineConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            coarse_interval_s: 7200.0,
            fine_interval_s: 180.0,
            fine_after_tau: 0.995,
            command_samples: COMMAND_SAMPLES as u32,
            substeps_per_sample: 1,
            max_du_deg: 60.0,
            max_du_fine_deg: 0.0,
            max_dtf_fraction: 0.5,
            replan: true,
            replan_dr_m: 50e3,
            replan_dv_m_s: 40.0,
            replan_spacing_s: 86_400.0,
            replan_min_time_to_go_s: 21_600.0,
            estimate_thrust: true,
            replan_thrust_fraction: 0.01,
            replan_thrust_window_s: 432_000.0,
            thrust_correlation_s: 172_800.0,
            replan_max_iter: 15,
            replan_direct_iter: 6,
            replan_tol: 1e-11,
            replan_max_steps_per_tu: 40.0,
        }
    }
}

impl OnlineConfig {
    /// Checks every value against the range of its field doc (the relation of the sampling
    /// intervals to the control period is the scenario's); the error names the key.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        /// [s] 3650 d, the longest run a scenario may ask for.
        const LONG_S: f64 = 3650.0 * 86_400.0;
        Range::closed(1.0, 864_000.0)
            .unit("s")
            .check("coarse_interval_s", self.coarse_interval_s)?;
        Range::closed(1.0, 86_400.0)
            .unit("s")
            .check("fine_interval_s", self.fine_interval_s)?;
        Range::open(0.0, 1.0).check("fine_after_tau", self.fine_after_tau)?;
        Range::closed(2.0, COMMAND_SAMPLES as f64)
            .check_int("command_samples", self.command_samples)?;
        Range::closed(1.0, 64.0).check_int("substeps_per_sample", self.substeps_per_sample)?;
        Range::open_closed(0.0, 180.0)
            .unit("deg")
            .check("max_du_deg", self.max_du_deg)?;
        Range::closed(0.0, 180.0)
            .unit("deg")
            .check("max_du_fine_deg", self.max_du_fine_deg)?;
        let fraction = Range::open_closed(0.0, 1.0);
        fraction.check("max_dtf_fraction", self.max_dtf_fraction)?;
        Range::open_closed(0.0, 1e8)
            .unit("m")
            .check("replan_dr_m", self.replan_dr_m)?;
        Range::open_closed(0.0, 1e4)
            .unit("m/s")
            .check("replan_dv_m_s", self.replan_dv_m_s)?;
        let long = Range::open_closed(0.0, LONG_S).unit("s");
        long.check("replan_spacing_s", self.replan_spacing_s)?;
        long.check("replan_min_time_to_go_s", self.replan_min_time_to_go_s)?;
        fraction.check("replan_thrust_fraction", self.replan_thrust_fraction)?;
        long.check("replan_thrust_window_s", self.replan_thrust_window_s)?;
        long.check("thrust_correlation_s", self.thrust_correlation_s)?;
        let iterations = Range::closed(1.0, 100.0);
        iterations.check_int("replan_max_iter", self.replan_max_iter)?;
        iterations.check_int("replan_direct_iter", self.replan_direct_iter)?;
        Range::closed(1e-15, 1e-6).check("replan_tol", self.replan_tol)?;
        Range::closed(1.0, 1e4).check("replan_max_steps_per_tu", self.replan_max_steps_per_tu)
    }
}

/// Serde's `skip_serializing_if` for keys written only when set.
fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// What one guidance update computed (for records and reports).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UpdateInfo {
    /// Interval index k.
    pub k: u64,
    /// [s] sampling time t_k.
    pub t_s: f64,
    /// τ_k.
    pub tau: f64,
    /// τ_{k+1}.
    pub tau_next: f64,
    /// [s] t_f^(k).
    pub tf_s: f64,
    /// [s] predicted final time t_k + (1 − τ_k) t_f^(k).
    pub t_final_pred_s: f64,
    /// [s] dt_f^(k) = da_k.
    pub dtf_s: f64,
    /// [m] δr_k.
    pub dr_m: f64,
    /// [m/s] |δv_k|.
    pub dv_m_s: f64,
    /// δμ_k (start of the interval).
    pub dmu: f64,
    /// [rad] largest |δα| over the interval.
    pub max_dalpha_rad: f64,
    /// [rad] largest |δβ| over the interval.
    pub max_dbeta_rad: f64,
    /// True for the last interval.
    pub last: bool,
    /// True when this update re-planned the nominal from the measured state.
    pub replanned: bool,
    /// [m/s²] thrust acceleration estimated from the mass flow since the previous sampling
    /// (0 before the second sampling or with `estimate_thrust` off).
    pub accel_est_m_s2: f64,
    /// [m/s²] thrust acceleration of the plan in force at t_k (its model n0 c/(c − n0 t)).
    pub accel_plan_m_s2: f64,
}

/// Why an update could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OnlineError {
    /// The guidance has already reached τ = 1.
    #[error("guidance already terminated (tau = 1)")]
    Finished,
    /// A non-finite or non-physical navigation state.
    #[error("invalid navigation state: {0}")]
    BadState(String),
    /// The computed command would be rejected by its readers.
    #[error("computed command invalid: {0}")]
    BadCommand(#[from] InvalidField),
    /// V singular (τ_k = 1).
    #[error("no gains at tau = {0}")]
    NoGains(f64),
    /// A re-plan could not be solved.
    #[error("re-plan failed: {0}")]
    Replan(String),
    /// The time-of-flight update left no time to fly: the law has diverged.
    #[error("the law diverged: dt_f^(k) = {dtf_s:.0} s makes t_f^(k) = {tf_s:.0} s, which leaves no interval at t = {t_s:.0} s (tau_k = {tau:.6})")]
    Diverged {
        /// [s] t_k.
        t_s: f64,
        /// τ_k.
        tau: f64,
        /// [s] dt_f^(k).
        dtf_s: f64,
        /// [s] t_f^(k).
        tf_s: f64,
    },
}

/// Serializable state of the online guidance (for checkpoints).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GuidanceSnapshot {
    /// Next interval index.
    pub k: u64,
    /// τ at the next sampling time.
    pub tau_next: f64,
    /// [s] the next sampling time.
    pub t_next_s: f64,
    /// δμ at the end of the last interval.
    pub dmu: f64,
    /// True once τ reached 1.
    pub finished: bool,
    /// [s] thrust cut-off time, once known.
    pub cutoff_t_s: f64,
    /// Re-plans so far (0: flying the original nominal).
    pub replans: u32,
    /// Re-plans that failed to converge (the guidance kept its plan).
    pub replan_failures: u32,
    /// [s] start time of the current plan (0 for the original).
    pub plan_start_s: f64,
    /// Initial state of the current plan (canonical; re-plans only).
    pub plan_x0: [f64; 6],
    /// [m/s²] thrust acceleration at the plan's start (re-plans only).
    pub plan_n0_m_s2: f64,
    /// Newton's costate guess for the plan (re-plans only).
    pub plan_lam_guess: [f64; 6],
    /// Newton's t_f guess [TU] (re-plans only).
    pub plan_tf_guess: f64,
    /// [s] time of the last re-plan attempt (−1e30: none).
    pub replan_attempt_s: f64,
    /// [s] time of the previous mass measurement (−1: none yet).
    pub mass_prev_t_s: f64,
    /// [kg] mass measured at `mass_prev_t_s`.
    pub mass_prev_kg: f64,
    /// [m/s²] latest thrust-acceleration estimate −c ṁ/m (0: none yet).
    pub accel_est_m_s2: f64,
    /// δx the linear law predicts at the next sampling time (canonical, ξ entry 0): the end
    /// of the last interval's integration of eqs. 26–28 (what [`OnlineGuidance::poll_open_loop`]
    /// flies on).
    pub dx_pred: [f64; 6],
}

/// The online guidance: tables plus the sampling state.
#[derive(Clone, Debug)]
pub struct OnlineGuidance {
    /// The plan in force (the offline tables, or the latest re-plan).
    tables: Arc<GuidanceTables>,
    /// The offline tables (nominal t_f* of the mission, fine-phase rule).
    base: Arc<GuidanceTables>,
    cfg: OnlineConfig,
    state: GuidanceSnapshot,
}

impl OnlineGuidance {
    /// A guidance at t = 0, τ = 0, δμ₀ = 0.
    pub fn new(tables: Arc<GuidanceTables>, cfg: OnlineConfig) -> Self {
        let state = GuidanceSnapshot {
            k: 0,
            tau_next: 0.0,
            t_next_s: 0.0,
            dmu: 0.0,
            finished: false,
            cutoff_t_s: 0.0,
            replans: 0,
            replan_failures: 0,
            plan_start_s: 0.0,
            plan_x0: [0.0; 6],
            plan_n0_m_s2: 0.0,
            plan_lam_guess: [0.0; 6],
            plan_tf_guess: 0.0,
            replan_attempt_s: -1e30,
            mass_prev_t_s: -1.0,
            mass_prev_kg: 0.0,
            accel_est_m_s2: 0.0,
            dx_pred: [0.0; 6],
        };
        Self {
            base: tables.clone(),
            tables,
            cfg,
            state,
        }
    }

    /// Restores a checkpointed state (re-computing the plan in force, deterministically,
    /// when the state was taken after a re-plan).
    pub fn restore(
        tables: Arc<GuidanceTables>,
        cfg: OnlineConfig,
        state: GuidanceSnapshot,
    ) -> Result<Self, OnlineError> {
        let mut g = Self {
            base: tables.clone(),
            tables,
            cfg,
            state,
        };
        if state.replans > 0 {
            g.tables = Arc::new(g.solve_plan(
                state.plan_n0_m_s2,
                &state.plan_x0,
                &state.plan_lam_guess,
                state.plan_tf_guess,
            )?);
        }
        Ok(g)
    }

    fn solve_plan(
        &self,
        n0: f64,
        x0: &[f64; 6],
        lam: &[f64; 6],
        tf: f64,
    ) -> Result<GuidanceTables, OnlineError> {
        self.solve_plan_limited(n0, x0, lam, tf, self.replan_limits())
    }

    fn solve_plan_limited(
        &self,
        n0: f64,
        x0: &[f64; 6],
        lam: &[f64; 6],
        tf: f64,
        limits: ShootLimits,
    ) -> Result<GuidanceTables, OnlineError> {
        let params = MissionParams {
            n0_m_s2: n0,
            ..self.base.params
        };
        let options = TableOptions {
            nominal_tol: self.cfg.replan_tol,
            ..self.base.options
        };
        GuidanceTables::compute_from_limited(&params, &options, x0, lam, tf, limits)
            .map_err(|e| OnlineError::Replan(e.to_string()))
    }

    /// Work limits of a re-plan's shooting.
    fn replan_limits(&self) -> ShootLimits {
        ShootLimits {
            max_iter: self.cfg.replan_max_iter as usize,
            max_steps_per_tu: self.cfg.replan_max_steps_per_tu,
            // The terminal residual an integration at `replan_tol` can reach: 100 times it
            // (1e-9 DU = 7 mm, 1e-9 VU = 8 µm/s at the default).
            residual_tol: 100.0 * self.cfg.replan_tol,
        }
    }

    /// Solves the re-plan from `x0`: first directly from the plan's costates (`lam`,
    /// `tf`) with `replan_direct_iter` Newton iterations; when that fails, by continuation
    /// from the plan's own state `x_plan` (where the plan's costates solve the problem up
    /// to the thrust change) along x_plan + s (x0 − x_plan), s = 1/4, 1/2, 3/4, each
    /// shooting started from the last, and the tables from the s = 3/4 solution. Returns
    /// the tables and the guess they were computed from (what a checkpoint restores).
    fn replan_solve(
        &self,
        n0: f64,
        x_plan: &[f64; 6],
        x0: &[f64; 6],
        lam: [f64; 6],
        tf: f64,
    ) -> Result<(GuidanceTables, [f64; 6], f64), OnlineError> {
        let direct = ShootLimits {
            max_iter: self.cfg.replan_direct_iter as usize,
            ..self.replan_limits()
        };
        if let Ok(plan) = self.solve_plan_limited(n0, x0, &lam, tf, direct) {
            return Ok((plan, lam, tf));
        }
        let params = MissionParams {
            n0_m_s2: n0,
            ..self.base.params
        };
        let units = params.units();
        let model = params.model();
        let r_geo = params.r_geo_m / units.du_m;
        let limits = self.replan_limits();
        let shoot = limits.shooting_options(self.cfg.replan_tol);
        let (mut lam, mut tf) = (lam, tf);
        for s in [0.25, 0.5, 0.75] {
            let xs: [f64; 6] = std::array::from_fn(|i| x_plan[i] + s * (x0[i] - x_plan[i]));
            let ext = nominal::solve(&model, &xs, r_geo, &lam, tf, &shoot)
                .map_err(|e| OnlineError::Replan(format!("continuation at s = {s}: {e}")))?;
            lam = ext.lam0;
            (lam[2], lam[5]) = (0.0, 0.0);
            tf = ext.tf;
        }
        let plan = self.solve_plan_limited(n0, x0, &lam, tf, limits)?;
        Ok((plan, lam, tf))
    }

    /// [m/s²] thrust acceleration the plan in force assumes at time `t_s`: n c/(c − n t')
    /// with n its initial acceleration and t' the time since its start.
    pub fn plan_accel_m_s2(&self, t_s: f64) -> f64 {
        let c = self.base.params.c_m_s;
        let (n, t0) = if self.state.replans == 0 {
            (self.base.params.n0_m_s2, 0.0)
        } else {
            (self.state.plan_n0_m_s2, self.state.plan_start_s)
        };
        n * c / (c - n * (t_s - t0))
    }

    /// Takes the mass measured at a sampling time: the thrust acceleration −c ṁ/m, with ṁ
    /// the mean mass flow since the previous sampling (a two-point difference: the rate at
    /// the mid-interval, half an interval late, where the thrust fluctuation of eq. 54
    /// changes by ≲ 3e-4 per hour). A non-positive or non-finite mass is ignored.
    fn measure_mass(&mut self, t_s: f64, mass_kg: f64) {
        if !(self.cfg.estimate_thrust && mass_kg.is_finite() && mass_kg > 0.0) {
            return;
        }
        let st = &mut self.state;
        if st.mass_prev_t_s >= 0.0 {
            let c = self.base.params.c_m_s;
            if let Some(a) =
                thrust_accel_from_mass(c, st.mass_prev_t_s, st.mass_prev_kg, t_s, mass_kg)
            {
                st.accel_est_m_s2 = a;
            }
        }
        st.mass_prev_t_s = t_s;
        st.mass_prev_kg = mass_kg;
    }

    /// Saves the guidance state, for [`Self::restore`] (the whole state: it is small).
    pub fn save(&self) -> GuidanceSnapshot {
        self.state
    }

    /// Current sampling state.
    pub fn state(&self) -> &GuidanceSnapshot {
        &self.state
    }

    /// The tables.
    pub fn tables(&self) -> &GuidanceTables {
        &self.tables
    }

    /// [s] time of the next sampling (when a new command is due).
    pub fn next_sampling_s(&self) -> f64 {
        self.state.t_next_s
    }

    /// True once the last interval has been commanded.
    pub fn finished(&self) -> bool {
        self.state.finished
    }

    /// Called at every plant tick with the tick time, the measured polar state and mass:
    /// runs [`Self::update`] when a sampling time is due (t ≥ t_k), otherwise does nothing.
    pub fn poll(
        &mut self,
        t_s: f64,
        x_si: &[f64; 6],
        mass_kg: f64,
        cmd: &mut GuidanceCommand,
    ) -> Result<Option<UpdateInfo>, OnlineError> {
        if self.state.finished || t_s < self.state.t_next_s {
            return Ok(None);
        }
        self.update(t_s, x_si, mass_kg, cmd).map(Some)
    }

    /// [`Self::poll`] without a measurement (guidance open loop, a scripted hold): at a due
    /// sampling time the update flies on the state the linear law predicted for it at the
    /// end of the previous interval, `x*(τ_k) + δx_pred`, with no re-plan and no mass
    /// measurement; before the first update the prediction is the nominal (δx = 0).
    pub fn poll_open_loop(
        &mut self,
        t_s: f64,
        cmd: &mut GuidanceCommand,
    ) -> Result<Option<UpdateInfo>, OnlineError> {
        if self.state.finished || t_s < self.state.t_next_s {
            return Ok(None);
        }
        let t = &*self.tables;
        let mut x = t.nominal_at(self.state.tau_next).x;
        for (xi, d) in x.iter_mut().zip(self.state.dx_pred) {
            *xi += d;
        }
        let x_si = t.units.state_to_si(&[x[0], x[1], x[2], x[3], x[4], x[5]]);
        self.update_with(t_s, &x_si, f64::NAN, cmd, false).map(Some)
    }

    /// One sampling step at t_k = [`Self::next_sampling_s`] with the state measured at
    /// `t_s` (the tick at or after t_k): polar `x_si` = `[r m, ξ rad, φ rad, v_r, v_t,
    /// v_n m/s]` and `mass_kg` (for the thrust estimate; NaN: none); writes the command of
    /// the interval into `cmd` (header untouched) and returns what it computed.
    pub fn update(
        &mut self,
        t_s: f64,
        x_si: &[f64; 6],
        mass_kg: f64,
        cmd: &mut GuidanceCommand,
    ) -> Result<UpdateInfo, OnlineError> {
        self.update_with(t_s, x_si, mass_kg, cmd, true)
    }

    /// [`Self::update`], with re-plans allowed or not.
    fn update_with(
        &mut self,
        t_s: f64,
        x_si: &[f64; 6],
        mass_kg: f64,
        cmd: &mut GuidanceCommand,
        may_replan: bool,
    ) -> Result<UpdateInfo, OnlineError> {
        if self.state.finished {
            return Err(OnlineError::Finished);
        }
        if !x_si.iter().all(|v| v.is_finite()) || x_si[0] <= 0.0 {
            return Err(OnlineError::BadState(format!("{x_si:?}")));
        }
        self.measure_mass(t_s, mass_kg);
        let replanned = may_replan && self.cfg.enabled && self.maybe_replan(x_si);
        let accel_est_m_s2 = self.state.accel_est_m_s2;
        let accel_plan_m_s2 = self.plan_accel_m_s2(self.state.t_next_s);
        let t = &*self.tables;
        let u = t.units;
        let tf_star = t.tf;
        let t_k = self.state.t_next_s;
        let tau_k = self.state.tau_next;
        // The paper's rule (fine sampling once τ_k > 0.995); after a re-plan, the same
        // time-to-go as that rule gives on the offline nominal.
        let fine = if self.state.replans == 0 {
            tau_k > self.cfg.fine_after_tau
        } else {
            (1.0 - tau_k) * t.tf_s() <= (1.0 - self.cfg.fine_after_tau) * self.base.tf_s()
        };
        let dt_s = if fine {
            self.cfg.fine_interval_s
        } else {
            self.cfg.coarse_interval_s
        };
        let n = self.cfg.command_samples;

        if !self.cfg.enabled {
            // Open loop: u*(t/t_f*), cut-off at t_f*.
            let tf_s = tf_star * u.tu_s;
            let last = t_k + dt_s >= tf_s;
            let t_end = if last { tf_s } else { t_k + dt_s };
            let window = CommandWindow {
                interval_j: self.state.k,
                t_start_s: t_k,
                t_end_s: t_end,
                tau_start: t_k / tf_s,
                tau_end: t_end / tf_s,
                tf_s,
                n_samples: n,
                final_interval: last,
                cutoff_t_s: tf_s,
            };
            cmd.fill_from(&window, |ts| {
                let p = t.nominal_at(ts / tf_s);
                (p.u[0], p.u[1])
            })?;
            let info = UpdateInfo {
                k: self.state.k,
                t_s: t_k,
                tau: t_k / tf_s,
                tau_next: t_end / tf_s,
                tf_s,
                t_final_pred_s: tf_s,
                dtf_s: 0.0,
                dr_m: 0.0,
                dv_m_s: 0.0,
                dmu: 0.0,
                max_dalpha_rad: 0.0,
                max_dbeta_rad: 0.0,
                last,
                replanned: false,
                accel_est_m_s2,
                accel_plan_m_s2,
            };
            self.state.dx_pred = [0.0; 6];
            self.advance(t_end, t_end / tf_s, 0.0, last, tf_s);
            return Ok(info);
        }

        // Step 1: δx_k = x(t_k) − x*(τ_k) (eq. 23, at the normalized time).
        let x = Vector6::from_column_slice(&u.state_to_canonical(x_si));
        let nom = t.nominal_at(tau_k);
        let mut dx = x - nom.x;
        // ξ has zero gains (its column of A, C, E is zero); its difference is reported, not used.
        dx[1] = 0.0;
        // Steps 2–3: δμ_k from the previous interval; da_k = Wᵀδx_k + γ δμ_k.
        let g = t.gains_at(tau_k).ok_or(OnlineError::NoGains(tau_k))?;
        let dmu_k = self.state.dmu;
        // The first-order time-of-flight correction, bounded so that the time to go of this
        // plan changes by at most `max_dtf_fraction` of its nominal value (W grows like
        // 1/(1 − τ) near the end, where a few km give a runaway estimate).
        let da_lin = g.w.dot(&dx) + g.gamma * dmu_k;
        let da_max = self.cfg.max_dtf_fraction * tf_star;
        let da = da_lin.clamp(-da_max, da_max);
        let tf_k = tf_star + da;
        let du_max = if fine && self.cfg.max_du_fine_deg > 0.0 {
            self.cfg.max_du_fine_deg
        } else {
            self.cfg.max_du_deg
        }
        .to_radians();
        // Step 4: τ_{k+1} (eqs. 30–31).
        let dt_can = dt_s / u.tu_s;
        let mut tau_next = tau_k + dt_can / tf_k;
        // Less than half an interval would remain after this one: fly it in this one
        // (a sliver interval would evaluate the gains where they are near-singular).
        let last = tau_next >= 1.0 || (1.0 - tau_next) * tf_k < 0.5 * dt_can;
        if last {
            tau_next = 1.0;
        }
        // Sampling times stay on the plant's tick grid: a full interval is exactly Δt_s.
        let t_end = if last {
            t_k + (1.0 - tau_k) * tf_k * u.tu_s
        } else {
            t_k + dt_s
        };
        if tf_k <= 0.0 || t_end <= t_k {
            return Err(OnlineError::Diverged {
                t_s: t_k,
                tau: tau_k,
                dtf_s: da * u.tu_s,
                tf_s: tf_k * u.tu_s,
            });
        }
        // Step 5: δλ_k = Ŝ δx_k − W δμ_k (eq. 29).
        let dl = g.s_hat * dx - g.w * dmu_k;
        // Steps 6–7: integrate eqs. 26–28 across the window, sample u* + δu.
        let mut y = [0.0; 13];
        y[0..6].copy_from_slice(dx.as_slice());
        y[6..12].copy_from_slice(dl.as_slice());
        y[12] = dmu_k;
        let window = CommandWindow {
            interval_j: self.state.k,
            t_start_s: t_k,
            t_end_s: t_end,
            tau_start: tau_k,
            tau_end: tau_next,
            tf_s: tf_k * u.tu_s,
            n_samples: n,
            final_interval: last,
            cutoff_t_s: t_end,
        };
        let tf_k_s = tf_k * u.tu_s;
        let sub = self.cfg.substeps_per_sample;
        let mut tau_cur = tau_k;
        let mut max_da: f64 = 0.0;
        let mut max_db: f64 = 0.0;
        let mut f = |tau: f64, yy: &[f64; 13], dy: &mut [f64; 13]| {
            let sm = t.sweep_matrices_at(tau);
            linear_rhs(&sm, yy, da, dy);
        };
        cmd.fill_from(&window, |ts| {
            let tau = (tau_k + (ts - t_k) / tf_k_s).min(1.0);
            let h = (tau - tau_cur) / sub as f64;
            if h > 0.0 {
                for _ in 0..sub {
                    rk4_step(&mut f, tau_cur, &mut y, h);
                    tau_cur += h;
                }
                tau_cur = tau;
            }
            let sm = t.sweep_matrices_at(tau);
            let p = t.nominal_at(tau);
            let dxv = Vector6::from_column_slice(&y[0..6]);
            let dlv = Vector6::from_column_slice(&y[6..12]);
            let mut du = control_correction(&sm, &dxv, &dlv, da);
            // Beyond the linear regime the first-order correction has no meaning (and
            // past 90° it would turn the thrust around): hold it at the limit.
            du[0] = du[0].clamp(-du_max, du_max);
            du[1] = du[1].clamp(-du_max, du_max);
            max_da = max_da.max(du[0].abs());
            max_db = max_db.max(du[1].abs());
            (p.u[0] + du[0], p.u[1] + du[1])
        })?;
        let vu = u.vu_m_s();
        let info = UpdateInfo {
            k: self.state.k,
            t_s: t_k,
            tau: tau_k,
            tau_next,
            tf_s: tf_k_s,
            t_final_pred_s: t_k + (1.0 - tau_k) * tf_k_s,
            dtf_s: da * u.tu_s,
            dr_m: dx[0] * u.du_m,
            dv_m_s: (dx[3] * dx[3] + dx[4] * dx[4] + dx[5] * dx[5]).sqrt() * vu,
            dmu: dmu_k,
            max_dalpha_rad: max_da,
            max_dbeta_rad: max_db,
            last,
            replanned,
            accel_est_m_s2,
            accel_plan_m_s2,
        };
        // Step 8 bookkeeping: δμ at the end of the interval feeds the next one, and δx
        // there is the prediction an open-loop update flies on.
        self.state.dx_pred.copy_from_slice(&y[0..6]);
        self.state.dx_pred[1] = 0.0;
        self.advance(t_end, tau_next, y[12], last, t_end);
        Ok(info)
    }

    /// Re-plans from the measured state when the displacement from the plan in force has
    /// left the linear regime (`replan_dr_m`, `replan_dv_m_s`), at most every
    /// `replan_spacing_s` and not within `replan_min_time_to_go_s` of the end. The new
    /// plan is planar: it starts from (r, v_r, v_t) with φ = v_n = 0, and the out-of-plane
    /// displacement stays with the linear law. Newton starts from the plan's costates at
    /// τ_k and its remaining time. On success τ restarts at 0 on the new plan, δμ = 0.
    fn maybe_replan(&mut self, x_si: &[f64; 6]) -> bool {
        if !self.cfg.replan {
            return false;
        }
        let t = &*self.tables;
        let u = t.units;
        let tau_k = self.state.tau_next;
        let t_k = self.state.t_next_s;
        let x = u.state_to_canonical(x_si);
        let nom = t.nominal_at(tau_k);
        let dr_m = (x[0] - nom.x[0]).abs() * u.du_m;
        // In-plane velocity only: the re-plan is planar, so an out-of-plane velocity error
        // (which the linear law removes with the plane) would trigger it again and again.
        let dv_m_s = ((x[3] - nom.x[3]).powi(2) + (x[4] - nom.x[4]).powi(2)).sqrt() * u.vu_m_s();
        let time_to_go_s = (1.0 - tau_k) * t.tf_s();
        let a_est = self.state.accel_est_m_s2;
        let thrust_off = a_est > 0.0
            && time_to_go_s < self.cfg.replan_thrust_window_s
            && (a_est / self.plan_accel_m_s2(t_k) - 1.0).abs() > self.cfg.replan_thrust_fraction;
        let due = (dr_m > self.cfg.replan_dr_m || dv_m_s > self.cfg.replan_dv_m_s || thrust_off)
            && time_to_go_s > self.cfg.replan_min_time_to_go_s
            && t_k - self.state.replan_attempt_s >= self.cfg.replan_spacing_s;
        if !due {
            return false;
        }
        self.state.replan_attempt_s = t_k;
        let p = &self.base.params;
        // The plan's initial thrust acceleration: the nominal n0 c/(c − n0 t_k), moved
        // towards the estimate by the mean over the time to go T of a deviation that decays
        // with the correlation time τ_c: w = (τ_c/T)(1 − e^(−T/τ_c)). A long plan keeps the
        // nominal level (the fluctuation averages out), an end-game plan flies the measured
        // one.
        let a_nom = p.n0_m_s2 * p.c_m_s / (p.c_m_s - p.n0_m_s2 * t_k);
        let n0 = if a_est > 0.0 {
            predicted_thrust_accel(a_nom, a_est, time_to_go_s, self.cfg.thrust_correlation_s)
        } else {
            a_nom
        };
        let x0 = [x[0], 0.0, 0.0, x[3], x[4], 0.0];
        let mut lam = [0.0; 6];
        lam.copy_from_slice(nom.lam.as_slice());
        lam[2] = 0.0;
        lam[5] = 0.0;
        // Time to go at the new thrust level for the Δv the plan in force has left:
        // Δv = −c ln(1 − a_plan T/c) at a_plan, T' = c (1 − e^(−Δv/c))/n0 at n0.
        let a_plan = self.plan_accel_m_s2(t_k);
        let tf_guess = time_for_same_dv(p.c_m_s, a_plan, time_to_go_s, n0) / u.tu_s;
        let x_plan = [nom.x[0], 0.0, 0.0, nom.x[3], nom.x[4], 0.0];
        match self.replan_solve(n0, &x_plan, &x0, lam, tf_guess) {
            Ok((plan, lam, tf_guess)) => {
                self.tables = Arc::new(plan);
                let st = &mut self.state;
                st.replans += 1;
                st.plan_start_s = t_k;
                st.plan_x0 = x0;
                st.plan_n0_m_s2 = n0;
                st.plan_lam_guess = lam;
                st.plan_tf_guess = tf_guess;
                st.tau_next = 0.0;
                st.dmu = 0.0;
                true
            }
            Err(_) => {
                self.state.replan_failures += 1;
                false
            }
        }
    }

    fn advance(&mut self, t_end: f64, tau_next: f64, dmu: f64, last: bool, cutoff: f64) {
        self.state.k += 1;
        self.state.t_next_s = t_end;
        self.state.tau_next = tau_next;
        self.state.dmu = dmu;
        if last {
            self.state.finished = true;
            self.state.cutoff_t_s = cutoff;
        }
    }
}

/// [m/s²] thrust acceleration T/m = −c ṁ/m at the second of two mass measurements
/// (t0, m0), (t1, m1), ṁ from their difference; `None` unless t1 > t0 and the mass fell.
pub fn thrust_accel_from_mass(
    c_m_s: f64,
    t0_s: f64,
    m0_kg: f64,
    t1_s: f64,
    m1_kg: f64,
) -> Option<f64> {
    if !(t1_s > t0_s && m1_kg > 0.0) {
        return None;
    }
    let mdot = (m1_kg - m0_kg) / (t1_s - t0_s);
    let a = -c_m_s * mdot / m1_kg;
    (a.is_finite() && a > 0.0).then_some(a)
}

/// [m/s²] the constant-mass-flow acceleration a re-plan assumes at its start: the nominal
/// `a_nom` moved towards the estimate `a_est` by w = (τ_c/T)(1 − e^(−T/τ_c)), the mean over
/// the time to go T of a deviation that decays with correlation time τ_c (w → 1 as T → 0,
/// w ≈ τ_c/T for T ≫ τ_c).
pub fn predicted_thrust_accel(a_nom: f64, a_est: f64, time_to_go_s: f64, tc_s: f64) -> f64 {
    if time_to_go_s <= 0.0 {
        return a_est;
    }
    let w = tc_s / time_to_go_s * (1.0 - (-time_to_go_s / tc_s).exp());
    a_nom + (a_est - a_nom) * w
}

/// [s] burn time at initial acceleration `a1` (constant mass flow, exhaust speed c) that
/// gives the Δv of a burn of `t0_s` at initial acceleration `a0`: Δv = −c ln(1 − a0 t0/c),
/// t1 = c (1 − e^(−Δv/c))/a1.
pub fn time_for_same_dv(c_m_s: f64, a0: f64, t0_s: f64, a1: f64) -> f64 {
    let dv = -c_m_s * (1.0 - a0 * t0_s / c_m_s).ln();
    c_m_s * (1.0 - (-dv / c_m_s).exp()) / a1
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Constant thrust T, exhaust speed c: m(t) = m0 − (T/c) t is linear, so the two-point
    /// mass flow is exact and the estimate is T/m(t1) (truth: the rocket model of eq. 1).
    #[test]
    fn mass_flow_gives_the_thrust_acceleration_of_a_constant_thrust() {
        let (c, thrust, m0) = (30_000.0, 2.352, 2400.0);
        let m = |t: f64| m0 - thrust / c * t;
        for (t0, t1) in [(0.0, 7200.0), (4.0e6, 4.0e6 + 180.0), (1e5, 1e5 + 1.0)] {
            let a = thrust_accel_from_mass(c, t0, m(t0), t1, m(t1)).unwrap();
            let truth = thrust / m(t1);
            // The only error is the rounding of the two masses, amplified by m/Δm.
            let tol = 1e-13 + 4.0 * f64::EPSILON * m(t1) / (m(t0) - m(t1));
            assert!((a / truth - 1.0).abs() < tol, "{t0}: {a} vs {truth}");
        }
        // No time elapsed, mass not falling, or a non-physical mass: no estimate.
        assert_eq!(thrust_accel_from_mass(c, 10.0, 2000.0, 10.0, 1999.0), None);
        assert_eq!(thrust_accel_from_mass(c, 10.0, 2000.0, 20.0, 2000.0), None);
        assert_eq!(thrust_accel_from_mass(c, 10.0, 2000.0, 20.0, 0.0), None);
    }

    #[test]
    fn predicted_thrust_is_the_estimate_at_the_end_and_the_nominal_far_from_it() {
        let (a_nom, a_est, tc) = (1.0e-3, 0.95e-3, 172_800.0);
        assert!((predicted_thrust_accel(a_nom, a_est, 0.0, tc) - a_est).abs() < 1e-18);
        let far = predicted_thrust_accel(a_nom, a_est, 1000.0 * tc, tc);
        assert!((far - a_nom).abs() < 1e-3 * (a_nom - a_est), "{far}");
        // The weight is the mean of e^(−s/τ_c) over [0, T] (midpoint rule, 1e5 cells).
        let big_t = 1.5 * tc;
        let n = 100_000;
        let mean: f64 = (0..n)
            .map(|i| (-(i as f64 + 0.5) / n as f64 * big_t / tc).exp())
            .sum::<f64>()
            / n as f64;
        let w = (predicted_thrust_accel(a_nom, a_est, big_t, tc) - a_nom) / (a_est - a_nom);
        assert!((w - mean).abs() < 1e-9, "{w} vs {mean}");
    }

    /// Δv of a constant-mass-flow burn, integrated numerically (midpoint rule), is the same
    /// for (a0, t0) and (a1, time_for_same_dv(a0, t0, a1)).
    #[test]
    fn same_dv_burn_time_conserves_the_velocity_change() {
        let c = 30_000.0;
        let dv = |a: f64, t: f64| {
            let n = 200_000;
            let h = t / n as f64;
            (0..n)
                .map(|i| {
                    let s = (i as f64 + 0.5) * h;
                    a * c / (c - a * s) * h
                })
                .sum::<f64>()
        };
        let (a0, t0) = (1.05e-3, 2.0e6);
        for a1 in [1.05e-3, 0.98e-3, 1.12e-3] {
            let t1 = time_for_same_dv(c, a0, t0, a1);
            let (d0, d1) = (dv(a0, t0), dv(a1, t1));
            assert!((d1 / d0 - 1.0).abs() < 1e-8, "{a1}: {d0} vs {d1}");
        }
        assert!((time_for_same_dv(c, a0, t0, a0) / t0 - 1.0).abs() < 1e-14);
    }
}
