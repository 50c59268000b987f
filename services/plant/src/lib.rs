//! Truth model of the low-thrust LEO→GEO transfer of Pontani & Celani: orbit in Cartesian
//! ECI with gravitational perturbations, thrust and mass flow, rigid-body attitude.
//!
//! It is written independently of the guidance's polar model (architecture principle 3):
//! state `(r, v, m, R, ω)` in ECI/body axes, SI units, integrated by a fixed-step
//! classical Runge–Kutta 4 over the coupled state, `substeps` steps per call.
//!
//! | model | paper | code |
//! |---|---|---|
//! | central gravity `−μ r/r³`, μ = 398600.4 km³/s² | eqs. 4–6 | `Model::derivative` |
//! | geopotential J2, J3, J4, J22, J31 (EGM2008), gradient | eqs. 17–18 | [`geopotential`] |
//! | Greenwich sidereal time θ_G = θ_G0 + ω_E t, θ_G0 by IAU-1982 | eq. 17 (λ_g = ξ − θ_G) | [`ephemeris::gmst_iau1982_rad`] |
//! | third body by Battin–Giorgi | eq. 19 | [`third_body::battin_giorgi`] |
//! | circular Moon, (Ω_M, i_M, θ_M) linear in time | eq. 20 | [`ephemeris::MoonModel`] |
//! | circular Earth orbit, Sun = −r_E | eqs. 21–22 | [`ephemeris::SunModel`] |
//! | thrust along body x̂, `T/m = n0ᵖ m̃0/m` | eqs. 1, 54–55 | [`Plant::n0p_m_s2`] |
//! | mass `ṁ = −m̃0 n0ᵖ/c` in closed form, `m = m_on − (m̃0/c)∫n0ᵖ dt` | eq. 55 | [`Plant::thrust_integral_m_s`] |
//! | ideal pointing option: thrust along (α, β) in `(r̂, t̂, n̂)` | eqs. 2, 35 | [`ThrustPointing`] |
//! | kinematics `Ṙ = −ω× R` | eq. 39 | [`rigid_body::dcm_rate`] |
//! | `I ω̇ + ω×(I ω + h_w) = M` | eq. 40 (+ wheel momentum) | [`rigid_body::omega_rate`] |
//! | `I(t) = I0 + İ t` | eqs. 49–50 | [`InertiaConfig::at`] |
//! | gravity-gradient torque (optional, off as in the paper) | eq. 52 | [`rigid_body::gravity_gradient_torque_b_nm`] |
//!
//! Choices (`docs/plant-models.md` closes the rest):
//! - The central term uses the paper's μ ([`PlantConfig::mu_earth_m3_s2`]); the harmonic
//!   terms use EGM2008's own GM = 398600.4415 km³/s² and R = 6378.1363 km, with which its
//!   coefficients were estimated ([`PerturbationConfig::harmonics_gm_m3_s2`]). The
//!   difference between the two GMs changes the harmonic terms by 1e−7 of themselves.
//! - ECI is the mean equator and equinox of the epoch; ECEF = R3(θ_G) ECI (no precession,
//!   nutation or polar motion). Earth rate ω_E = 7.292115e−5 rad/s.
//! - Thrust is on from t = 0 until [`Plant::set_thrust`]`(false)`; the runner cuts it at
//!   the guidance's final time with a partial last step.
//! - The mass equation depends on time only and is evaluated in closed form rather than
//!   integrated (no accumulated rounding bias; see [`Plant::step`]).
//! - [`PlantSnapshot`] carries what a plant needs to continue bit for bit.
//! - The inertia follows eq. 49 in time with the paper's printed rates; these make `I_x`
//!   vanish at t ≈ 35.4 d (see [`InertiaConfig`]): the step then fails with
//!   [`PlantError::InertiaNotPositive`] rather than integrate nonsense.
//!
//! ## I/O of one [`Plant::step`]
//! | direction | quantity | unit, frame |
//! |---|---|---|
//! | in | `dt_s` (any > 0; the last step of a run is partial) | s |
//! | in | `torque_b_nm`, total torque on the body, held over the step | N m, body |
//! | in | `h_wheel_b_nms`, wheel momentum, held over the step | N m s, body |
//! | out | [`PlantState`]: t, r, v, m, R, ω | s, m, m/s, kg, –, rad/s |
//! | out | [`Navigation`]: the state plus polar `[r, ξ, φ, v_r, v_t, v_n]`, inertia, thrust acceleration | SI |
//!
//! `step` allocates nothing and reads no clock; the same inputs give the same bits.
//!
//! ```
//! use plant::{Plant, PlantConfig, PlantState};
//! let cfg = PlantConfig::default();
//! let r0 = frames::consts::R_EARTH_M + frames::consts::LEO_ALTITUDE_M;
//! let v0 = (cfg.mu_earth_m3_s2 / r0).sqrt();
//! // x̂_b along t̂ (the thrust direction for α = β = 0), ẑ_b = ĉ3 × x̂_b, ŷ_b = ẑ_b × x̂_b.
//! let dcm = [[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]];
//! let s0 = PlantState::from_polar(0.0, &[r0, 0.0, 0.0, 0.0, v0, 0.0], 2400.0, dcm, [0.0; 3]);
//! let mut p = Plant::new(&cfg, s0).unwrap();
//! for _ in 0..60 {
//!     p.step(1.0, [0.0; 3], [0.0; 3]).unwrap();
//! }
//! let nav = p.navigation();
//! assert!((nav.t_s - 60.0).abs() < 1e-12 && nav.mass_kg < 2400.0);
//! assert!((nav.polar[0] - r0).abs() < 100.0);
//! ```
#![deny(missing_docs)]

pub mod config;
pub mod ephemeris;
pub mod error;
pub mod geopotential;
pub mod rigid_body;
pub mod third_body;

pub use config::{
    EpochConfig, InertiaConfig, PerturbationConfig, PlantConfig, ThrustConfig, PAPER_TF_S,
};
pub use error::PlantError;

use ephemeris::{EpochTimes, MoonModel, SunModel};
use geopotential::{Geopotential, HarmonicCoefficients, HarmonicSelection};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// The integrated state of the spacecraft.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantState {
    /// (s) time since the epoch.
    pub t_s: f64,
    /// (m) ECI position.
    pub r_eci_m: [f64; 3],
    /// (m/s) ECI velocity.
    pub v_eci_m_s: [f64; 3],
    /// (kg) spacecraft mass m̃.
    pub mass_kg: f64,
    /// (-) attitude matrix ECI→body: row `i` is body axis `i` (x̂_b, ŷ_b, ẑ_b) in ECI (eq. 38).
    pub dcm_body_eci: [[f64; 3]; 3],
    /// (rad/s) body angular velocity in body axes.
    pub omega_b_rad_s: [f64; 3],
}

impl PlantState {
    /// State from the polar navigation variables `[r, ξ, φ, v_r, v_t, v_n]` (m, rad, rad,
    /// m/s, m/s, m/s; eq. 2 and `frames::polar_to_cartesian`).
    pub fn from_polar(
        t_s: f64,
        polar: &[f64; 6],
        mass_kg: f64,
        dcm_body_eci: [[f64; 3]; 3],
        omega_b_rad_s: [f64; 3],
    ) -> Self {
        let (r, v) = frames::polar_to_cartesian(polar);
        Self {
            t_s,
            r_eci_m: [r.x, r.y, r.z],
            v_eci_m_s: [v.x, v.y, v.z],
            mass_kg,
            dcm_body_eci,
            omega_b_rad_s,
        }
    }

    fn validate(&self) -> Result<(), PlantError> {
        let bad = |field, reason| Err(PlantError::InvalidState { field, reason });
        if !self.t_s.is_finite() {
            return bad("t_s", "not finite");
        }
        if !self.r_eci_m.iter().all(|v| v.is_finite()) || norm(&self.r_eci_m) <= 0.0 {
            return bad("r_eci_m", "not finite or zero");
        }
        if !self.v_eci_m_s.iter().all(|v| v.is_finite()) {
            return bad("v_eci_m_s", "not finite");
        }
        if !(self.mass_kg.is_finite() && self.mass_kg > 0.0) {
            return bad("mass_kg", "must be finite and > 0");
        }
        if !self.omega_b_rad_s.iter().all(|v| v.is_finite()) {
            return bad("omega_b_rad_s", "not finite");
        }
        let m = to_matrix(&self.dcm_body_eci);
        let err = (m * m.transpose() - Matrix3::identity()).abs().max();
        if !err.is_finite() || err > ORTHONORMAL_TOL || m.determinant() <= 0.0 {
            return bad(
                "dcm_body_eci",
                "not a proper rotation (|R Rᵀ − I| > 1e−9 or det ≤ 0)",
            );
        }
        Ok(())
    }
}

/// What the plant publishes each tick: the state plus derived navigation quantities.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Navigation {
    /// (s) time since the epoch.
    pub t_s: f64,
    /// Polar state `[r, ξ, φ, v_r, v_t, v_n]` (m, rad, rad, m/s, m/s, m/s): ξ is the
    /// absolute longitude, unwrapped (continuous over revolutions), φ the latitude,
    /// velocity components along `(r̂, t̂, n̂)` of eq. 2.
    pub polar: [f64; 6],
    /// (m) ECI position.
    pub r_eci_m: [f64; 3],
    /// (m/s) ECI velocity.
    pub v_eci_m_s: [f64; 3],
    /// (kg) mass.
    pub mass_kg: f64,
    /// (-) attitude matrix, rows = body axes in ECI.
    pub dcm_body_eci: [[f64; 3]; 3],
    /// (rad/s) body rates in body axes.
    pub omega_b_rad_s: [f64; 3],
    /// (kg m²) principal inertia `[I_x, I_y, I_z]` at `t_s` (eq. 49).
    pub inertia_kg_m2: [f64; 3],
    /// (m/s²) thrust acceleration magnitude T/m̃ (eq. 55; 0 when thrust is off).
    pub thrust_accel_m_s2: f64,
    /// Thrust on.
    pub thrust_on: bool,
}

/// Where the thrust points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum ThrustPointing {
    /// Along body x̂ (row 0 of R), the paper's spacecraft (default).
    BodyX,
    /// Ideal pointing: along `(cos β sin α, cos β cos α, sin β)` in the local frame
    /// `(r̂, t̂, n̂)` of eq. 2 (eq. 35), evaluated at each integrator stage from the stage
    /// position. For open-loop checks of the orbit dynamics against the guidance's model;
    /// the attitude is still integrated but no longer steers the thrust.
    LocalAngles {
        /// (rad) in-plane angle α (from t̂ towards r̂).
        alpha_rad: f64,
        /// (rad) out-of-plane angle β (towards n̂).
        beta_rad: f64,
    },
}

/// [-] largest thrust-level factor [`Plant::set_throttle`] accepts.
pub const THROTTLE_MAX: f64 = 2.0;

/// Largest `|R Rᵀ − I|` entry accepted for an initial attitude.
pub const ORTHONORMAL_TOL: f64 = 1e-9;

/// The truth model: configuration-derived constants plus the current state.
#[derive(Debug, Clone)]
pub struct Plant {
    model: Model,
    state: PlantState,
    thrust_on: bool,
    /// [-] thrust-level factor (1: the configured thrust; scripted events change it).
    throttle: f64,
    pointing: ThrustPointing,
    xi_unwrapped_rad: f64,
    /// Mass anchor: time and mass at the last thrust switch-on (or construction), and the
    /// thrust integral P = ∫n0ᵖ dt there; the mass is `m_on − (m̃0/c)(P(t) − P_on)`.
    mass_anchor_t_s: f64,
    mass_anchor_kg: f64,
    mass_anchor_p_m_s: f64,
    /// The environment at the end of the last sub-step (the next step's first stage).
    cache: Option<Env>,
    /// The environments of the next step's first sub-step (mid-point and end), evaluated
    /// ahead of it by [`Plant::prepare_step`].
    ahead: [Option<Env>; 2],
}

/// Everything a plant needs to continue bit for bit from where it was (serde), e.g. to
/// start a run segment from a checkpoint. A plant rebuilt from its bare [`PlantState`]
/// continues too, but its mass re-anchors (see [`Plant::step`]) and its ξ restarts on the
/// principal branch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantSnapshot {
    /// The state.
    pub state: PlantState,
    /// Thrust on.
    pub thrust_on: bool,
    /// [-] thrust-level factor ([`Plant::set_throttle`]).
    pub throttle: f64,
    /// Thrust pointing mode.
    pub pointing: ThrustPointing,
    /// (rad) the unwrapped longitude ξ of the state.
    pub xi_unwrapped_rad: f64,
    /// (s) time of the mass anchor (last thrust switch-on or construction).
    pub mass_anchor_t_s: f64,
    /// (kg) mass at the anchor.
    pub mass_anchor_kg: f64,
}

impl Plant {
    /// Builds the plant from a validated configuration and an initial state.
    pub fn new(cfg: &PlantConfig, initial: PlantState) -> Result<Plant, PlantError> {
        cfg.validate()?;
        initial.validate()?;
        let model = Model::new(cfg);
        for (axis, v) in ['x', 'y', 'z'].into_iter().zip(cfg.inertia.at(initial.t_s)) {
            if v <= 0.0 {
                return Err(PlantError::InertiaNotPositive {
                    axis,
                    inertia_kg_m2: v,
                    t_s: initial.t_s,
                });
            }
        }
        let xi = initial.r_eci_m[1].atan2(initial.r_eci_m[0]);
        let p_on = model.thrust_profile(initial.t_s).1;
        Ok(Plant {
            model,
            state: initial,
            thrust_on: true,
            throttle: 1.0,
            pointing: ThrustPointing::BodyX,
            xi_unwrapped_rad: xi,
            mass_anchor_t_s: initial.t_s,
            mass_anchor_kg: initial.mass_kg,
            mass_anchor_p_m_s: p_on,
            cache: None,
            ahead: [None; 2],
        })
    }

    /// Rebuilds a plant that continues bit for bit from `ckpt` (see [`Plant::save`]).
    pub fn restore(cfg: &PlantConfig, ckpt: &PlantSnapshot) -> Result<Plant, PlantError> {
        let mut p = Plant::new(cfg, ckpt.state)?;
        if !(ckpt.mass_anchor_t_s.is_finite() && ckpt.mass_anchor_t_s <= ckpt.state.t_s) {
            return Err(PlantError::InvalidState {
                field: "mass_anchor_t_s",
                reason: "not finite or later than the state",
            });
        }
        if !(ckpt.mass_anchor_kg.is_finite() && ckpt.mass_anchor_kg >= ckpt.state.mass_kg) {
            return Err(PlantError::InvalidState {
                field: "mass_anchor_kg",
                reason: "not finite or below the current mass",
            });
        }
        p.set_thrust_pointing(ckpt.pointing)?;
        p.thrust_on = ckpt.thrust_on;
        if !(ckpt.throttle.is_finite() && (0.0..=THROTTLE_MAX).contains(&ckpt.throttle)) {
            return Err(PlantError::InvalidState {
                field: "throttle",
                reason: "not finite or outside [0, 2]",
            });
        }
        p.throttle = ckpt.throttle;
        p.xi_unwrapped_rad = ckpt.xi_unwrapped_rad;
        p.set_longitude_reference(ckpt.xi_unwrapped_rad);
        p.mass_anchor_t_s = ckpt.mass_anchor_t_s;
        p.mass_anchor_kg = ckpt.mass_anchor_kg;
        p.mass_anchor_p_m_s = p.model.thrust_profile(ckpt.mass_anchor_t_s).1;
        Ok(p)
    }

    /// Everything needed to continue bit for bit ([`Plant::restore`]).
    pub fn save(&self) -> PlantSnapshot {
        PlantSnapshot {
            state: self.state,
            thrust_on: self.thrust_on,
            throttle: self.throttle,
            pointing: self.pointing,
            xi_unwrapped_rad: self.xi_unwrapped_rad,
            mass_anchor_t_s: self.mass_anchor_t_s,
            mass_anchor_kg: self.mass_anchor_kg,
        }
    }

    /// Integrates over `dt_s` (s) (> 0, any value: the last step of a run is partial) in
    /// `substeps` RK4 steps, with the body torque `torque_b_nm` (N m) and the wheel
    /// momentum `h_wheel_b_nms` (N m s) (body axes) held constant; R is re-orthonormalised
    /// after each sub-step. On error the state is left unchanged.
    ///
    /// The mass is not integrated: its equation (eq. 55) depends on time only, so it is
    /// evaluated in closed form, `m(t) = m_on − (m̃0/c) ∫_{t_on}^t n0ᵖ dt'` from the last
    /// thrust switch-on, at every stage. Integrating it step by step would accumulate a
    /// systematic rounding bias (every step rounds the same `m − ṁ h`): ~1e−10 of the mass
    /// over 50 days, which the spiral's phase amplifies to tens of metres.
    pub fn step(
        &mut self,
        dt_s: f64,
        torque_b_nm: [f64; 3],
        h_wheel_b_nms: [f64; 3],
    ) -> Result<(), PlantError> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(PlantError::InvalidStep { dt_s });
        }
        if !torque_b_nm.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFiniteInput {
                input: "torque_b_nm",
            });
        }
        if !h_wheel_b_nms.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFiniteInput {
                input: "h_wheel_b_nms",
            });
        }
        let pointing = match self.pointing {
            ThrustPointing::BodyX => None,
            ThrustPointing::LocalAngles {
                alpha_rad,
                beta_rad,
            } => {
                let (sa, ca) = alpha_rad.sin_cos();
                let (sb, cb) = beta_rad.sin_cos();
                Some([cb * sa, cb * ca, sb])
            }
        };
        let inputs = Inputs {
            torque_b_nm,
            h_wheel_b_nms,
            thrust_on: self.thrust_on,
            throttle: self.throttle,
            pointing_local: pointing,
            mass_on_kg: self.mass_anchor_kg,
            p_on_m_s: self.mass_anchor_p_m_s,
        };
        let n = self.model.substeps;
        let t_start = self.state.t_s;
        let t_end = t_start + dt_s;
        // I(t) is linear: positive at both ends means positive throughout.
        self.model.check_inertia(t_end)?;
        let mut x = pack(&self.state);
        let mut t0 = t_start;
        let mut cache = self.cache;
        let ahead = core::mem::take(&mut self.ahead);
        // A stage's environment evaluated before (exactly the same time: the same bits).
        let env_at =
            |t: f64, known: &[Option<Env>]| match known.iter().flatten().find(|e| e.t_s == t) {
                Some(e) => *e,
                None => self.model.env(t),
            };
        for k in 0..n {
            let (t1, tm) = substep_times(t_start, dt_s, n, k, t0);
            let h = t1 - t0;
            let e0 = env_at(t0, &[cache]);
            let em = env_at(tm, &ahead);
            let e1 = env_at(t1, &ahead);
            x = self.model.rk4(&x, h, &e0, &em, &e1, &inputs);
            x[IM] = self.model.mass_kg(&e1, &inputs, x[IM]);
            orthonormalize_packed(&mut x);
            cache = Some(e1);
            t0 = t1;
        }
        if !x.iter().all(|v| v.is_finite()) || x[IM] <= 0.0 {
            return Err(PlantError::Diverged { t_s: t_start });
        }
        self.cache = cache;
        self.state = unpack(&x, t_end);
        let xi0 = self.state.r_eci_m[1].atan2(self.state.r_eci_m[0]);
        self.xi_unwrapped_rad = frames::unwrap_near(xi0, self.xi_unwrapped_rad);
        Ok(())
    }

    /// Evaluates ahead of time what the next [`Plant::step`] over `dt_s` (s) needs that
    /// depends on time only: the environment (Earth rotation angle, Moon and Sun positions,
    /// thrust profile, inertia) at the mid-point and the end of its first sub-step. A caller
    /// does this while it waits for the step's inputs (the torque and wheel momentum), so
    /// that the step, once they are there, takes less time. The step's result is the same bit
    /// for bit with or without it (the same function of the same times); a step over another
    /// length than `dt_s` evaluates its own. Allocation-free.
    pub fn prepare_step(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let t0 = self.state.t_s;
        let (t1, tm) = substep_times(t0, dt_s, self.model.substeps, 0, t0);
        self.ahead = [Some(self.model.env(tm)), Some(self.model.env(t1))];
    }

    /// Thrust on or off (on at construction). Takes effect from the next step; switching
    /// on re-anchors the closed-form mass at the current time and mass.
    pub fn set_thrust(&mut self, on: bool) {
        if on && !self.thrust_on {
            self.mass_anchor_t_s = self.state.t_s;
            self.mass_anchor_kg = self.state.mass_kg;
            self.mass_anchor_p_m_s = self.model.thrust_profile(self.state.t_s).1;
        }
        self.thrust_on = on;
    }

    /// Sets the thrust-level factor `k` in [0, 2] (1 at construction): the thrust
    /// acceleration is `k n0ᵖ m̃0/m` and the mass flow `k` times the nominal, from the next
    /// step; re-anchors the closed-form mass at the current time and mass, as a switch-on
    /// does. A factor outside [0, 2] or not finite is refused.
    pub fn set_throttle(&mut self, k: f64) -> Result<(), PlantError> {
        if !(k.is_finite() && (0.0..=THROTTLE_MAX).contains(&k)) {
            return Err(PlantError::NonFiniteInput {
                input: "throttle (finite, in [0, 2])",
            });
        }
        if k.to_bits() != self.throttle.to_bits() {
            self.mass_anchor_t_s = self.state.t_s;
            self.mass_anchor_kg = self.state.mass_kg;
            self.mass_anchor_p_m_s = self.model.thrust_profile(self.state.t_s).1;
            self.throttle = k;
        }
        Ok(())
    }

    /// [-] the thrust-level factor.
    pub fn throttle(&self) -> f64 {
        self.throttle
    }

    /// Thrust pointing mode ([`ThrustPointing::BodyX`] at construction), held from the
    /// next step on. The angles must be finite.
    pub fn set_thrust_pointing(&mut self, pointing: ThrustPointing) -> Result<(), PlantError> {
        if let ThrustPointing::LocalAngles {
            alpha_rad,
            beta_rad,
        } = pointing
        {
            if !(alpha_rad.is_finite() && beta_rad.is_finite()) {
                return Err(PlantError::NonFiniteInput {
                    input: "thrust pointing angles",
                });
            }
        }
        self.pointing = pointing;
        Ok(())
    }

    /// Unwraps the reported longitude ξ to the branch nearest `xi_ref_rad` (rad) (e.g. the
    /// last ξ of a run this plant continues from a checkpoint); later steps keep it
    /// continuous.
    pub fn set_longitude_reference(&mut self, xi_ref_rad: f64) {
        let xi0 = self.state.r_eci_m[1].atan2(self.state.r_eci_m[0]);
        self.xi_unwrapped_rad = frames::unwrap_near(xi0, xi_ref_rad);
    }

    /// Whether thrust is on.
    pub fn thrust_on(&self) -> bool {
        self.thrust_on
    }

    /// The current state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Navigation output at the current state (polar with continuous ξ, ECI, mass, R, ω,
    /// inertia, thrust acceleration).
    pub fn navigation(&self) -> Navigation {
        let s = &self.state;
        let r = Vector3::from(s.r_eci_m);
        let v = Vector3::from(s.v_eci_m_s);
        let polar = frames::cartesian_to_polar(&r, &v, self.xi_unwrapped_rad);
        Navigation {
            t_s: s.t_s,
            polar,
            r_eci_m: s.r_eci_m,
            v_eci_m_s: s.v_eci_m_s,
            mass_kg: s.mass_kg,
            dcm_body_eci: s.dcm_body_eci,
            omega_b_rad_s: s.omega_b_rad_s,
            inertia_kg_m2: self.model.inertia.at(s.t_s),
            thrust_accel_m_s2: if self.thrust_on {
                self.throttle * self.thrust_accel_m_s2(s.t_s, s.mass_kg)
            } else {
                0.0
            },
            thrust_on: self.thrust_on,
        }
    }

    /// (m/s²) sum of all enabled gravitational perturbations (harmonics, Moon, Sun; not
    /// the central term) at time `t_s` (s) and ECI position `r_eci_m` (m), in ECI.
    pub fn perturbing_acceleration_eci(&self, t_s: f64, r_eci_m: &[f64; 3]) -> [f64; 3] {
        self.model.perturbing_accel(&self.model.env(t_s), r_eci_m)
    }

    /// (m/s²) perturbed thrust parameter n0ᵖ(t) of eq. 54 at `t_s` (s).
    pub fn n0p_m_s2(&self, t_s: f64) -> f64 {
        self.model.thrust_profile(t_s).0
    }

    /// (m/s) thrust integral `P(t) = ∫_0^t n0ᵖ dt'` of eq. 54 in closed form,
    /// `n0 [t + Σ ã_k (1 − cos kωt)/(kω) + Σ ã_{k+5} sin(kωt)/(kω)]`, ω = 2π/t_f*.
    pub fn thrust_integral_m_s(&self, t_s: f64) -> f64 {
        self.model.thrust_profile(t_s).1
    }

    /// (m/s²) thrust acceleration magnitude `n0ᵖ m̃0 / m̃` (eq. 55) at `t_s` for `mass_kg`.
    pub fn thrust_accel_m_s2(&self, t_s: f64, mass_kg: f64) -> f64 {
        self.model.thrust_profile(t_s).0 * self.model.ref_mass_kg / mass_kg
    }

    /// (rad) Greenwich sidereal angle θ_G(t) = θ_G0 + ω_E t (not wrapped).
    pub fn theta_g_rad(&self, t_s: f64) -> f64 {
        self.model.theta_g0_rad + frames::consts::OMEGA_EARTH_RAD_S * t_s
    }

    /// (m) Moon position from the Earth in ECI at `t_s` (eq. 20), whether or not the Moon
    /// perturbation is enabled.
    pub fn moon_position_eci_m(&self, t_s: f64) -> [f64; 3] {
        self.model.moon.position_eci_m(t_s)
    }

    /// (m) Sun position from the Earth in ECI at `t_s` (eqs. 21–22), whether or not the
    /// Sun perturbation is enabled.
    pub fn sun_position_eci_m(&self, t_s: f64) -> [f64; 3] {
        self.model.sun.position_eci_m(t_s)
    }
}

// ---------------------------------------------------------------------------------------
// Model and integrator.

/// Packed state layout: r (0..3), v (3..6), m (6, carried, set in closed form after each
/// step), R row-major (7..16), ω (16..19).
const N: usize = 19;
const IR: usize = 0;
const IV: usize = 3;
const IM: usize = 6;
const IQ: usize = 7;
const IW: usize = 16;
type Packed = [f64; N];

fn pack(s: &PlantState) -> Packed {
    let mut x = [0.0; N];
    x[IR..IR + 3].copy_from_slice(&s.r_eci_m);
    x[IV..IV + 3].copy_from_slice(&s.v_eci_m_s);
    x[IM] = s.mass_kg;
    for i in 0..3 {
        x[IQ + 3 * i..IQ + 3 * i + 3].copy_from_slice(&s.dcm_body_eci[i]);
    }
    x[IW..IW + 3].copy_from_slice(&s.omega_b_rad_s);
    x
}

fn unpack(x: &Packed, t_s: f64) -> PlantState {
    let v3 = |i: usize| [x[i], x[i + 1], x[i + 2]];
    PlantState {
        t_s,
        r_eci_m: v3(IR),
        v_eci_m_s: v3(IV),
        mass_kg: x[IM],
        dcm_body_eci: [v3(IQ), v3(IQ + 3), v3(IQ + 6)],
        omega_b_rad_s: v3(IW),
    }
}

fn to_matrix(d: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(
        d[0][0], d[0][1], d[0][2], d[1][0], d[1][1], d[1][2], d[2][0], d[2][1], d[2][2],
    )
}

fn orthonormalize_packed(x: &mut Packed) {
    let m = Matrix3::new(
        x[IQ],
        x[IQ + 1],
        x[IQ + 2],
        x[IQ + 3],
        x[IQ + 4],
        x[IQ + 5],
        x[IQ + 6],
        x[IQ + 7],
        x[IQ + 8],
    );
    let o = frames::orthonormalize(&m);
    for i in 0..3 {
        for j in 0..3 {
            x[IQ + 3 * i + j] = o[(i, j)];
        }
    }
}

#[inline]
fn norm(a: &[f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Inputs held over a step.
#[derive(Debug, Clone, Copy)]
struct Inputs {
    torque_b_nm: [f64; 3],
    h_wheel_b_nms: [f64; 3],
    thrust_on: bool,
    /// [-] thrust-level factor.
    throttle: f64,
    /// Thrust direction in `(r̂, t̂, n̂)` for ideal pointing, `None` for body x̂.
    pointing_local: Option<[f64; 3]>,
    /// (kg) mass at the anchor of the closed-form mass.
    mass_on_kg: f64,
    /// (m/s) thrust integral at the anchor.
    p_on_m_s: f64,
}

/// (s) end and mid-point of sub-step `k` of `n` of a step of `dt_s` from `t_start`, the
/// sub-step starting at `t0`: the last one ends exactly at `t_start + dt_s`. The one place
/// these times are computed ([`Plant::step`], [`Plant::prepare_step`]).
fn substep_times(t_start: f64, dt_s: f64, n: u32, k: u32, t0: f64) -> (f64, f64) {
    let t1 = if k + 1 == n {
        t_start + dt_s
    } else {
        t_start + dt_s * (k + 1) as f64 / n as f64
    };
    (t1, t0 + 0.5 * (t1 - t0))
}

/// Everything that depends on time only, evaluated once per distinct stage time.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Env {
    t_s: f64,
    cos_g: f64,
    sin_g: f64,
    moon_eci_m: [f64; 3],
    sun_eci_m: [f64; 3],
    n0p_m_s2: f64,
    /// (m/s) ∫_0^t n0ᵖ dt'.
    p_m_s: f64,
    inertia_kg_m2: [f64; 3],
}

#[derive(Debug, Clone)]
struct Model {
    mu: f64,
    geo: Option<Geopotential>,
    theta_g0_rad: f64,
    moon: MoonModel,
    moon_gm: Option<f64>,
    sun: SunModel,
    sun_gm: Option<f64>,
    n0_m_s2: f64,
    exhaust_m_s: f64,
    ref_mass_kg: f64,
    /// Fluctuation coefficients ã, ω = 2π/t_f* and 1/(kω) for k = 1..5, when any ã ≠ 0.
    fluct: Option<([f64; 10], f64, [f64; 5])>,
    inertia: InertiaConfig,
    gravity_gradient: bool,
    substeps: u32,
}

impl Model {
    fn new(cfg: &PlantConfig) -> Self {
        let p = &cfg.perturbations;
        let times = EpochTimes::from_config(&cfg.epoch);
        let obl = p.obliquity_deg.to_radians();
        let sel = HarmonicSelection {
            j2: p.j2,
            j3: p.j3,
            j4: p.j4,
            j22: p.j22,
            j31: p.j31,
        };
        let geo = sel.any().then(|| {
            Geopotential::new(
                &HarmonicCoefficients::egm2008(),
                sel,
                p.harmonics_gm_m3_s2,
                p.harmonics_radius_m,
            )
        });
        let t = &cfg.thrust;
        let fluct = t.fluctuation_coeffs.iter().any(|a| *a != 0.0).then(|| {
            let w = TAU / t.fluctuation_period_s;
            (
                t.fluctuation_coeffs,
                w,
                [1, 2, 3, 4, 5].map(|k| 1.0 / (k as f64 * w)),
            )
        });
        Self {
            mu: cfg.mu_earth_m3_s2,
            geo,
            theta_g0_rad: ephemeris::gmst_iau1982_rad(times.t_ut1_centuries),
            moon: MoonModel::from_epoch(&times, obl, p.moon_orbit_radius_m),
            moon_gm: p.moon.then_some(p.moon_gm_m3_s2),
            sun: SunModel::from_epoch(&times, obl, p.sun_distance_m),
            sun_gm: p.sun.then_some(p.sun_gm_m3_s2),
            n0_m_s2: t.n0_m_s2,
            exhaust_m_s: t.exhaust_velocity_m_s,
            ref_mass_kg: t.reference_mass_kg,
            fluct,
            inertia: cfg.inertia.clone(),
            gravity_gradient: cfg.gravity_gradient,
            substeps: cfg.substeps,
        }
    }

    fn check_inertia(&self, t_s: f64) -> Result<(), PlantError> {
        for (axis, v) in ['x', 'y', 'z'].into_iter().zip(self.inertia.at(t_s)) {
            if v.is_nan() || v <= 0.0 {
                return Err(PlantError::InertiaNotPositive {
                    axis,
                    inertia_kg_m2: v,
                    t_s,
                });
            }
        }
        Ok(())
    }

    /// Eq. 54 and its integral: `(n0ᵖ(t), P(t))` with
    /// `n0ᵖ = n0 [1 + Σ ã_k sin(kθ) + Σ ã_{k+5} cos(kθ)]`, θ = ωt = 2πt/t_f*, and
    /// `P = n0 [t + Σ ã_k (1 − cos kθ)/(kω) + Σ ã_{k+5} sin(kθ)/(kω)]` (m/s², m/s); the
    /// multiples by the angle-addition recurrence (one sin_cos per evaluation).
    #[inline]
    fn thrust_profile(&self, t_s: f64) -> (f64, f64) {
        match &self.fluct {
            None => (self.n0_m_s2, self.n0_m_s2 * t_s),
            Some((a, w, inv_kw)) => {
                let (s1, c1) = (w * t_s).sin_cos();
                let (mut s, mut c) = (s1, c1);
                let mut sum = 1.0;
                let mut integral = t_s;
                for k in 0..5 {
                    sum += a[k] * s + a[k + 5] * c;
                    integral += (a[k] * (1.0 - c) + a[k + 5] * s) * inv_kw[k];
                    let (sn, cn) = (s * c1 + c * s1, c * c1 - s * s1);
                    s = sn;
                    c = cn;
                }
                (self.n0_m_s2 * sum, self.n0_m_s2 * integral)
            }
        }
    }

    /// (kg) mass at the time of `env`: closed form from the anchor when thrusting, else
    /// `coasting_kg` (the mass does not change).
    #[inline]
    fn mass_kg(&self, env: &Env, u: &Inputs, coasting_kg: f64) -> f64 {
        if u.thrust_on {
            u.mass_on_kg
                - u.throttle * self.ref_mass_kg / self.exhaust_m_s * (env.p_m_s - u.p_on_m_s)
        } else {
            coasting_kg
        }
    }

    fn env(&self, t_s: f64) -> Env {
        let (sin_g, cos_g) = if self.geo.is_some() {
            (self.theta_g0_rad + frames::consts::OMEGA_EARTH_RAD_S * t_s).sin_cos()
        } else {
            (0.0, 1.0)
        };
        let (n0p, p) = self.thrust_profile(t_s);
        Env {
            t_s,
            cos_g,
            sin_g,
            moon_eci_m: if self.moon_gm.is_some() {
                self.moon.position_eci_m(t_s)
            } else {
                [0.0; 3]
            },
            sun_eci_m: if self.sun_gm.is_some() {
                self.sun.position_eci_m(t_s)
            } else {
                [0.0; 3]
            },
            n0p_m_s2: n0p,
            p_m_s: p,
            inertia_kg_m2: self.inertia.at(t_s),
        }
    }

    #[inline]
    fn perturbing_accel(&self, env: &Env, r: &[f64; 3]) -> [f64; 3] {
        let mut a = [0.0; 3];
        if let Some(g) = &self.geo {
            // ECEF = R3(θ_G) ECI.
            let (c, s) = (env.cos_g, env.sin_g);
            let re = [c * r[0] + s * r[1], -s * r[0] + c * r[1], r[2]];
            let ae = g.acceleration_ecef(&re);
            a[0] += c * ae[0] - s * ae[1];
            a[1] += s * ae[0] + c * ae[1];
            a[2] += ae[2];
        }
        if let Some(gm) = self.moon_gm {
            let m = third_body::battin_giorgi(gm, r, &env.moon_eci_m);
            a[0] += m[0];
            a[1] += m[1];
            a[2] += m[2];
        }
        if let Some(gm) = self.sun_gm {
            let m = third_body::battin_giorgi(gm, r, &env.sun_eci_m);
            a[0] += m[0];
            a[1] += m[1];
            a[2] += m[2];
        }
        a
    }

    /// Time derivative of the packed state.
    #[inline]
    fn derivative(&self, env: &Env, x: &Packed, u: &Inputs) -> Packed {
        let r = [x[IR], x[IR + 1], x[IR + 2]];
        let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
        let kc = -self.mu / (r2 * r2.sqrt());
        let p = self.perturbing_accel(env, &r);
        let mut a = [kc * r[0] + p[0], kc * r[1] + p[1], kc * r[2] + p[2]];
        let dcm = [
            [x[IQ], x[IQ + 1], x[IQ + 2]],
            [x[IQ + 3], x[IQ + 4], x[IQ + 5]],
            [x[IQ + 6], x[IQ + 7], x[IQ + 8]],
        ];
        if u.thrust_on {
            // Thrust force n0ᵖ m̃0 (eq. 55) along x̂_b (row 0 of R) or, for ideal pointing,
            // along the eq. 35 direction in the local frame of eq. 2 at this stage.
            let dir = match u.pointing_local {
                None => dcm[0],
                Some(d) => {
                    let rn = r2.sqrt();
                    let rho = (r[0] * r[0] + r[1] * r[1]).sqrt();
                    let (cx, sx) = (r[0] / rho, r[1] / rho);
                    let (cp, sp) = (rho / rn, r[2] / rn);
                    [
                        d[0] * cp * cx - d[1] * sx - d[2] * sp * cx,
                        d[0] * cp * sx + d[1] * cx - d[2] * sp * sx,
                        d[0] * sp + d[2] * cp,
                    ]
                }
            };
            // Mass at this stage in closed form (see `Plant::step`).
            let at = u.throttle * env.n0p_m_s2 * self.ref_mass_kg / self.mass_kg(env, u, x[IM]);
            a[0] += at * dir[0];
            a[1] += at * dir[1];
            a[2] += at * dir[2];
        }
        let w = [x[IW], x[IW + 1], x[IW + 2]];
        let mut torque = u.torque_b_nm;
        if self.gravity_gradient {
            let g = rigid_body::gravity_gradient_torque_b_nm(self.mu, &r, &dcm, &env.inertia_kg_m2);
            torque = [torque[0] + g[0], torque[1] + g[1], torque[2] + g[2]];
        }
        let rd = rigid_body::dcm_rate(&dcm, &w);
        let wd = rigid_body::omega_rate(&env.inertia_kg_m2, &w, &u.h_wheel_b_nms, &torque);
        let mut d = [0.0; N];
        d[IR..IR + 3].copy_from_slice(&x[IV..IV + 3]);
        d[IV..IV + 3].copy_from_slice(&a);
        // d[IM] stays 0: the mass is evaluated in closed form, not integrated.
        for i in 0..3 {
            d[IQ + 3 * i..IQ + 3 * i + 3].copy_from_slice(&rd[i]);
        }
        d[IW..IW + 3].copy_from_slice(&wd);
        d
    }

    /// One classical RK4 step of length `h` from `x` with the environment at the start,
    /// middle and end of the step (the shared step, picking the sample by stage index; the
    /// sum order `k1 + 2 (k2 + k3) + k4` is the one this model has always used).
    #[inline]
    fn rk4(&self, x: &Packed, h: f64, e0: &Env, em: &Env, e1: &Env, u: &Inputs) -> Packed {
        let env = [e0, em, em, e1];
        let mut y = *x;
        numerics::rk4_step(
            &mut |stage, _t, xs: &Packed, d: &mut Packed| *d = self.derivative(env[stage], xs, u),
            0.0,
            &mut y,
            h,
            numerics::Rk4Sum::Paired,
        );
        y
    }
}

#[cfg(test)]
mod rk4_tests {
    //! Truth: a frozen copy of this model's RK4 step as it was before it moved onto the
    //! shared `numerics::rk4_step`, compared bit for bit on random states.

    use super::*;

    /// The former `Model::rk4`, verbatim.
    fn frozen_rk4(
        m: &Model,
        x: &Packed,
        h: f64,
        e0: &Env,
        em: &Env,
        e1: &Env,
        u: &Inputs,
    ) -> Packed {
        let axpy = |k: &Packed, s: f64| {
            let mut y = [0.0; N];
            for i in 0..N {
                y[i] = x[i] + s * k[i];
            }
            y
        };
        let k1 = m.derivative(e0, x, u);
        let k2 = m.derivative(em, &axpy(&k1, 0.5 * h), u);
        let k3 = m.derivative(em, &axpy(&k2, 0.5 * h), u);
        let k4 = m.derivative(e1, &axpy(&k3, h), u);
        let h6 = h / 6.0;
        let mut y = [0.0; N];
        for i in 0..N {
            y[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
        y
    }

    /// Uniform in [lo, hi) from a splitmix64 sequence.
    fn uniform(s: &mut u64, lo: f64, hi: f64) -> f64 {
        *s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = *s;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64)
    }

    #[test]
    fn rk4_is_the_former_step_bit_for_bit() {
        let cfg = PlantConfig {
            gravity_gradient: true,
            ..PlantConfig::default()
        };
        let model = Model::new(&cfg);
        let mut s = 0x0bad_5eed_u64;
        for k in 0..5_000 {
            let mut x = [0.0; N];
            for i in 0..3 {
                x[IR + i] = uniform(&mut s, -4.2e7, 4.2e7);
                x[IV + i] = uniform(&mut s, -8e3, 8e3);
                x[IW + i] = uniform(&mut s, -1e-2, 1e-2);
            }
            x[IR + 2] += 7.0e6; // keep clear of the origin
            x[IM] = uniform(&mut s, 500.0, 1_500.0);
            for v in &mut x[IQ..IQ + 9] {
                *v = uniform(&mut s, -1.0, 1.0);
            }
            orthonormalize_packed(&mut x);
            let t0 = uniform(&mut s, 0.0, 4.4e6);
            let h = uniform(&mut s, 0.01, 120.0);
            let (e0, em, e1) = (model.env(t0), model.env(t0 + 0.5 * h), model.env(t0 + h));
            let u = Inputs {
                torque_b_nm: [
                    uniform(&mut s, -0.1, 0.1),
                    uniform(&mut s, -0.1, 0.1),
                    uniform(&mut s, -0.1, 0.1),
                ],
                h_wheel_b_nms: [
                    uniform(&mut s, -5.0, 5.0),
                    uniform(&mut s, -5.0, 5.0),
                    uniform(&mut s, -5.0, 5.0),
                ],
                thrust_on: k % 4 != 0,
                throttle: 1.0,
                pointing_local: (k % 2 == 0).then(|| {
                    let (a, b) = (uniform(&mut s, -3.0, 3.0), uniform(&mut s, -1.5, 1.5));
                    [b.cos() * a.sin(), b.cos() * a.cos(), b.sin()]
                }),
                mass_on_kg: x[IM],
                p_on_m_s: e0.p_m_s,
            };
            let want = frozen_rk4(&model, &x, h, &e0, &em, &e1, &u);
            let got = model.rk4(&x, h, &e0, &em, &e1, &u);
            assert_eq!(
                got.map(f64::to_bits),
                want.map(f64::to_bits),
                "case {k}: x {x:?} h {h}"
            );
        }
    }
}
