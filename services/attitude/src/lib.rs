//! PD-RM attitude control of the paper (Pontani & Celani, "PD-like control based on rotation
//! matrices"): the commanded attitude built from the guidance's thrust angles, the PD-like
//! torque law on rotation matrices, its gains and the per-axis torque saturation.
//!
//! This crate is the model only: a deterministic, allocation-free [`Controller::step`] over
//! plain data; no IPC, no clock, no I/O.
//!
//! | equation | what | code |
//! |---|---|---|
//! | 35 | commanded thrust axis `x̂_b^(c)` from `(α_c, β_c)` and `(ξ, φ)` | [`commanded_thrust_axis_eci`] |
//! | 36–37 | `ẑ_b^(c) = ĉ3 × x̂_b^(c)/|…|`, `ŷ_b^(c) = ẑ × x̂`, rows of `R_c` | [`commanded_attitude`] |
//! | 41 | per-axis saturation `sat_M̄(M̃)` | [`saturate`] |
//! | 42 | `M̃_c = −K_p Σ_i e_i × (R_c Rᵀ e_i) − K_d ω` | [`attitude_error_vector`], [`pd_rm_torque`] |
//! | 43–46 | linearisation and gain selection `k_p = ω_n² Ī/2`, `k_d = 2 ζ ω_n Ī` | [`Gains::from_bandwidth`] |
//! | 47–48 | actual thrust angles `(α_a, β_a)` from `R`, `ξ`, `φ` | [`actual_thrust_angles`] |
//!
//! Conventions (`frames` crate, `docs/plant-models.md`): rows of `R` (ECI → body) are the body
//! axes in ECI, `Ṙ = −ω× R` with `ω` in body axes; the thrust is along `x̂_b`.
//!
//! ## I/O of the attitude service (one call of [`Controller::step`] per control period)
//! | direction | data | unit, frame |
//! |---|---|---|
//! | in | `dcm_body_eci` (`R`) | ECI → body |
//! | in | `omega_b_rad_s` (`ω`) | rad/s, body axes |
//! | in | `xi_rad`, `phi_rad` (longitude, latitude of the spacecraft) | rad |
//! | in | `alpha_c`, `beta_c` (commanded thrust angles from the guidance) | rad, local `(r̂, t̂, n̂)` |
//! | out | `torque_b_nm` (saturated, eq. 41) | N m, body axes |
//! | out | `dcm_cmd` (`R_c`), `principal_angle_rad` between `R` and `R_c` | ECI → commanded, rad |
//!
//! ## Gains: the paper's printed values and its stated bounds disagree
//! The paper prints `k_px = 11.76`, `k_dx = 151.2`, `k_py = k_pz = 7.84`,
//! `k_dy = k_dz = 100.8` and says they follow from eq. 46 with `ω_n = 0.03 rad/s` and
//! `ζ = 0.7` at `Ī = (1200, 800, 800) kg m²`. Eq. 46 with those bounds gives instead
//! `k_px = 0.54`, `k_dx = 50.4`. The printed gains follow from eq. 46 exactly with
//! `ω_n = 0.14 rad/s` and `ζ = 0.45` (the only solution: `ω_n = √(2 k_p/Ī)`,
//! `ζ = k_d/(2 Ī ω_n)`). [`AttitudeConfig::default`] follows the text and the rig's issue
//! (ω_n = 0.03 rad/s, ζ = 0.7); a scenario that wants the printed gains sets
//! `omega_n_rad_s = 0.14`, `zeta = 0.45` ([`Gains::paper`]).
//!
//! ## Rate feedforward (option, off by default)
//! Eq. 42 damps the absolute body rate, `−K_d ω`. The commanded attitude turns at about the
//! orbital rate n (it follows the local frame), so eq. 42 tracks it with a steady lag of
//! `asin(k_d n/(2k_p))` (3.0° at LEO with the text's gains, 0.42° with the printed ones).
//! With `rate_feedforward = true` the damping acts on the rate error `ω − ω_c`, where
//! `ω_c` (the commanded frame's rate, in body axes) is the backward difference of `R_c`
//! over one control period; a difference larger than `FEEDFORWARD_MAX_RATE_RAD_S` is a
//! command jump (a new guidance interval) and contributes nothing.
//!
//! ```
//! use attitude::{AttitudeConfig, AttitudeInput, Controller};
//! use nalgebra::{Matrix3, Vector3};
//! let mut ctl = Controller::new(AttitudeConfig::default()).unwrap();
//! let (alpha_c, beta_c, xi, phi) = (0.1, 0.02, 0.3, 0.0);
//! let r_c = attitude::commanded_attitude(alpha_c, beta_c, xi, phi);
//! let nav = AttitudeInput {
//!     dcm_body_eci: r_c,
//!     omega_b_rad_s: Vector3::zeros(),
//!     xi_rad: xi,
//!     phi_rad: phi,
//! };
//! let out = ctl.step(&nav, alpha_c, beta_c);
//! assert!(out.torque_b_nm.norm() < 1e-12 && out.principal_angle_rad < 1e-7);
//! ```
#![deny(missing_docs)]

use frames::{local_frame, principal_angle, thrust_angles_local, thrust_direction_local};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Below this value of `|ĉ3 × x̂_b^(c)|` (the sine of the angle between the commanded thrust
/// axis and the polar axis `ĉ3`) eq. 36 is treated as degenerate and the fallback of
/// [`commanded_attitude`] is used. At 1e-9 the normalisation in eq. 36 still keeps about
/// seven significant digits, so the switch does not degrade the regular branch.
pub const DEGENERATE_SIN: f64 = 1e-9;

/// The paper's printed gains (section "VTD-NOG & PD-RM applied…"): `k_p` [N m] per body axis.
pub const PAPER_KP_NM: [f64; 3] = [11.76, 7.84, 7.84];
/// The paper's printed gains: `k_d` [N m s/rad] per body axis.
pub const PAPER_KD_NM_S: [f64; 3] = [151.2, 100.8, 100.8];

/// Errors of this crate (configuration only; the per-tick path is infallible).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AttitudeError {
    /// A configuration value is outside its range.
    #[error("attitude config: {0}")]
    InvalidConfig(ipc_types::range::InvalidValue),
}

/// Configuration of the attitude controller (scenario section `[attitude]`).
///
/// Every default is the paper's text (see the crate doc on the printed gains).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttitudeConfig {
    /// [rad/s] natural-frequency bound `ω_n` of eq. 46 at the maximum inertia, in (0, 1].
    /// Default 0.03 (the paper's text; 0.14 with `zeta` = 0.45 reproduces its printed
    /// gains).
    pub omega_n_rad_s: f64,
    /// [-] damping-ratio bound `ζ` of eq. 46, in (0, 10]. Default 0.7 (the paper's text).
    pub zeta: f64,
    /// [kg m²] maximum principal inertias `Ī = (I_x0, I_y0, I_z0)` (eq. 50, the inertias
    /// at t = 0), each in (0, 1e6]. Default `[1200, 800, 800]`.
    pub inertia_max_kg_m2: [f64; 3],
    /// [N m] per-axis torque bound `M̄_c` of eq. 41, in (0, 1000] (above the wire limit of a
    /// torque command, 100 N m: no saturation). Default 0.5 (the paper's wheels).
    pub max_torque_nm: f64,
    /// [s] control period (one [`Controller::step`] per period, torque held in between), in
    /// [0.001, 60] (as `[run] control_period_s`). Default 1.0 (the rig's tick).
    pub control_period_s: f64,
    /// Damp the rate error `ω − ω_c` instead of `ω` (see the crate doc). Default false
    /// (eq. 42 as printed).
    pub rate_feedforward: bool,
}

/// [rad/s] a backward-difference commanded rate above this is a command jump, not motion
/// (ten times the LEO orbital rate).
pub const FEEDFORWARD_MAX_RATE_RAD_S: f64 = 0.0113;

impl Default for AttitudeConfig {
    fn default() -> Self {
        Self {
            omega_n_rad_s: 0.03,
            zeta: 0.7,
            inertia_max_kg_m2: [1200.0, 800.0, 800.0],
            max_torque_nm: 0.5,
            control_period_s: 1.0,
            rate_feedforward: false,
        }
    }
}

impl AttitudeConfig {
    /// Checks every value against the range of its field doc.
    pub fn validate(&self) -> Result<(), AttitudeError> {
        self.check_ranges().map_err(AttitudeError::InvalidConfig)
    }

    fn check_ranges(&self) -> Result<(), ipc_types::range::InvalidValue> {
        use ipc_types::range::Range;
        Range::open_closed(0.0, 1.0)
            .unit("rad/s")
            .check("omega_n_rad_s", self.omega_n_rad_s)?;
        Range::open_closed(0.0, 10.0).check("zeta", self.zeta)?;
        Range::open_closed(0.0, 1e6)
            .unit("kg m²")
            .check_each("inertia_max_kg_m2", &self.inertia_max_kg_m2)?;
        Range::open_closed(0.0, 1000.0)
            .unit("N m")
            .check("max_torque_nm", self.max_torque_nm)?;
        Range::closed(1e-3, 60.0)
            .unit("s")
            .check("control_period_s", self.control_period_s)
    }
}

/// Diagonal PD gains of eq. 42, one value per body axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// [N m] proportional gains `(k_px, k_py, k_pz)` (they multiply the dimensionless error
    /// vector of eq. 42, which is `2 sin θ` times the rotation axis).
    pub kp_nm: [f64; 3],
    /// [N m s/rad] derivative gains `(k_dx, k_dy, k_dz)`.
    pub kd_nm_s: [f64; 3],
}

impl Gains {
    /// Eq. 46 on each axis: `k_p = ω_n² Ī/2`, `k_d = 2 ζ ω_n Ī`, so that the linearised loop
    /// (eqs. 43–45) has natural frequency `ω_n` [rad/s] and damping `ζ` at the inertia
    /// `Ī` [kg m²] (and at least those for any smaller inertia).
    pub fn from_bandwidth(omega_n_rad_s: f64, zeta: f64, inertia_max_kg_m2: [f64; 3]) -> Self {
        let kp = inertia_max_kg_m2.map(|i| 0.5 * omega_n_rad_s * omega_n_rad_s * i);
        let kd = inertia_max_kg_m2.map(|i| 2.0 * zeta * omega_n_rad_s * i);
        Self {
            kp_nm: kp,
            kd_nm_s: kd,
        }
    }

    /// The gains printed in the paper ([`PAPER_KP_NM`], [`PAPER_KD_NM_S`]).
    pub fn paper() -> Self {
        Self {
            kp_nm: PAPER_KP_NM,
            kd_nm_s: PAPER_KD_NM_S,
        }
    }

    /// [rad/s] natural frequency of the linearised loop (eq. 45), `√(2 k_p/I)`, at the
    /// inertias `inertia_kg_m2`.
    pub fn natural_frequency_rad_s(&self, inertia_kg_m2: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| (2.0 * self.kp_nm[i] / inertia_kg_m2[i]).sqrt())
    }

    /// [-] damping ratio of the linearised loop (eq. 45), `k_d/(2 I ω_n)`, at the inertias
    /// `inertia_kg_m2`.
    pub fn damping_ratio(&self, inertia_kg_m2: [f64; 3]) -> [f64; 3] {
        let wn = self.natural_frequency_rad_s(inertia_kg_m2);
        [0, 1, 2].map(|i| self.kd_nm_s[i] / (2.0 * inertia_kg_m2[i] * wn[i]))
    }
}

/// Commanded thrust axis `x̂_b^(c)` in ECI (eq. 35): `[r̂ t̂ n̂]ᵀ` of the local frame at
/// longitude `xi` and latitude `phi` [rad], weighted by `(cβ sα, cβ cα, sβ)`. Unit vector.
pub fn commanded_thrust_axis_eci(alpha_c: f64, beta_c: f64, xi: f64, phi: f64) -> Vector3<f64> {
    local_frame(xi, phi).transpose() * thrust_direction_local(alpha_c, beta_c)
}

/// Commanded attitude `R_c` (ECI → commanded body), eqs. 35–37: row 0 is `x̂_b^(c)` (eq. 35),
/// row 2 is `ẑ_b^(c) = ĉ3 × x̂_b^(c)/|ĉ3 × x̂_b^(c)|` (eq. 36), row 1 is
/// `ŷ_b^(c) = ẑ_b^(c) × x̂_b^(c)`, which makes the triad right-handed. Angles in rad: `alpha_c`,
/// `beta_c` thrust angles, `xi` longitude, `phi` latitude.
///
/// Degenerate case: eq. 36 is undefined when `x̂_b^(c) ∥ ĉ3`. When
/// `|ĉ3 × x̂_b^(c)| ≤` [`DEGENERATE_SIN`], `ẑ_b^(c)` is the unit component of the nadir
/// direction `−r̂` orthogonal to `x̂_b^(c)`. That keeps the paper's nominal choice ("ẑ_b^(c)
/// coincides with the nadir direction") and is the limit of eq. 36 along `α_c = 0`,
/// `β_c → ±90°` at `φ = 0`. If `−r̂` is also parallel to `x̂_b^(c)` (only at a pole,
/// `φ = ±90°`), `ẑ_b^(c)` is the unit component of `ĉ1` orthogonal to `x̂_b^(c)`.
pub fn commanded_attitude(alpha_c: f64, beta_c: f64, xi: f64, phi: f64) -> Matrix3<f64> {
    let l = local_frame(xi, phi);
    let x = l.transpose() * thrust_direction_local(alpha_c, beta_c);
    let c3 = Vector3::z();
    let z_raw = c3.cross(&x);
    let z_norm = z_raw.norm();
    let z = if z_norm > DEGENERATE_SIN {
        z_raw / z_norm
    } else {
        let nadir = -l.row(0).transpose();
        let z_nadir = nadir - x * x.dot(&nadir);
        let n = z_nadir.norm();
        if n > DEGENERATE_SIN {
            z_nadir / n
        } else {
            let c1 = Vector3::x();
            let z_c1 = c1 - x * x.dot(&c1);
            z_c1 / z_c1.norm()
        }
    };
    let y = z.cross(&x);
    Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()])
}

/// The error term of eq. 42, `Σ_i e_i × (R_c Rᵀ e_i)` (dimensionless, body axes), written
/// out as `(E₃₂ − E₂₃, E₁₃ − E₃₁, E₂₁ − E₁₂)` with `E = R_c Rᵀ`. For `R` rotated from `R_c` by
/// the angle `θ` about the body axis `â` it equals `2 sin θ â` (zero at θ = 0 and at 180°).
pub fn attitude_error_vector(dcm_body_eci: &Matrix3<f64>, dcm_cmd: &Matrix3<f64>) -> Vector3<f64> {
    let e = dcm_cmd * dcm_body_eci.transpose();
    Vector3::new(
        e[(2, 1)] - e[(1, 2)],
        e[(0, 2)] - e[(2, 0)],
        e[(1, 0)] - e[(0, 1)],
    )
}

/// Unsaturated PD-RM torque `M̃_c` [N m, body axes] of eq. 42:
/// `−K_p Σ_i e_i × (R_c Rᵀ e_i) − K_d ω`, with `omega_b_rad_s` the body rate [rad/s, body].
pub fn pd_rm_torque(
    gains: &Gains,
    dcm_body_eci: &Matrix3<f64>,
    dcm_cmd: &Matrix3<f64>,
    omega_b_rad_s: &Vector3<f64>,
) -> Vector3<f64> {
    let v = attitude_error_vector(dcm_body_eci, dcm_cmd);
    Vector3::from_fn(|i, _| -gains.kp_nm[i] * v[i] - gains.kd_nm_s[i] * omega_b_rad_s[i])
}

/// Per-axis saturation of eq. 41 at `max_torque_nm` [N m]; returns the saturated torque and,
/// per axis, whether the bound was active.
pub fn saturate(torque_nm: &Vector3<f64>, max_torque_nm: f64) -> (Vector3<f64>, [bool; 3]) {
    let mut flags = [false; 3];
    let out = Vector3::from_fn(|i, _| {
        let t = torque_nm[i];
        if t > max_torque_nm {
            flags[i] = true;
            max_torque_nm
        } else if t < -max_torque_nm {
            flags[i] = true;
            -max_torque_nm
        } else {
            t
        }
    });
    (out, flags)
}

/// Actual thrust angles `(α_a, β_a)` [rad] (eqs. 47–48): the body axis `x̂_b` (row 0 of
/// `dcm_body_eci`) resolved in the local frame at longitude `xi` and latitude `phi` [rad].
pub fn actual_thrust_angles(dcm_body_eci: &Matrix3<f64>, xi: f64, phi: f64) -> (f64, f64) {
    let x_b = dcm_body_eci.row(0).transpose();
    thrust_angles_local(&(local_frame(xi, phi) * x_b))
}

/// [rad/s] body axes — rate of the commanded frame from two successive `R_c` one period
/// `h` apart (`Ṙ_c = −ω_c× R_c`, backward difference), zero when it exceeds
/// [`FEEDFORWARD_MAX_RATE_RAD_S`] (a command jump).
pub fn commanded_rate_body(
    prev: &Matrix3<f64>,
    cur: &Matrix3<f64>,
    dcm_body_eci: &Matrix3<f64>,
    h: f64,
) -> Vector3<f64> {
    // Relative rotation from prev to cur, in commanded axes: E = R_c(k) R_c(k−1)ᵀ = exp(−θ×).
    let e = cur * prev.transpose();
    let v = Vector3::new(
        e[(1, 2)] - e[(2, 1)],
        e[(2, 0)] - e[(0, 2)],
        e[(0, 1)] - e[(1, 0)],
    ) * 0.5;
    let s = v.norm();
    let angle = s.atan2(0.5 * (e.trace() - 1.0));
    let w_c = if s > 0.0 {
        v * (angle / (s * h))
    } else {
        Vector3::zeros()
    };
    if w_c.norm() > FEEDFORWARD_MAX_RATE_RAD_S {
        return Vector3::zeros();
    }
    dcm_body_eci * cur.transpose() * w_c
}

/// Navigation data the controller reads each control period (from `plant/state`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeInput {
    /// `R`, ECI → body: rows are the body axes in ECI (eq. 38).
    pub dcm_body_eci: Matrix3<f64>,
    /// [rad/s] body rate `ω` relative to ECI, body axes.
    pub omega_b_rad_s: Vector3<f64>,
    /// [rad] absolute longitude `ξ` of the spacecraft.
    pub xi_rad: f64,
    /// [rad] latitude `φ` of the spacecraft.
    pub phi_rad: f64,
}

/// What one [`Controller::step`] produces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// [N m] body axes — commanded torque `M_c` after the saturation of eq. 41 (what goes to
    /// `attitude/torque_cmd`). Zero when `valid` is false.
    pub torque_b_nm: Vector3<f64>,
    /// [N m] body axes — torque `M̃_c` of eq. 42 before saturation.
    pub torque_unsat_b_nm: Vector3<f64>,
    /// Per body axis: the saturation bound was active.
    pub saturated: [bool; 3],
    /// `R_c`, ECI → commanded body (eq. 37).
    pub dcm_cmd: Matrix3<f64>,
    /// [rad] principal angle between `R` and `R_c` (0 … π).
    pub principal_angle_rad: f64,
    /// False when an input was not finite; the torque is then zero.
    pub valid: bool,
}

/// Evolving state of a [`Controller`] (serde), see [`Controller::snapshot`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControllerSnapshot {
    /// Previous commanded attitude (rows = commanded body axes in ECI), rate feedforward.
    pub prev_dcm_cmd: Option<[[f64; 3]; 3]>,
    /// Steps taken.
    pub ticks: u64,
    /// Saturated steps per axis.
    pub saturated_ticks: [u64; 3],
    /// Steps with invalid input.
    pub invalid_ticks: u64,
}

/// The PD-RM controller: configuration, gains and a few counters (no allocation per step).
#[derive(Debug, Clone)]
pub struct Controller {
    config: AttitudeConfig,
    gains: Gains,
    ticks: u64,
    saturated_ticks: [u64; 3],
    invalid_ticks: u64,
    /// `R_c` of the previous step (rate feedforward).
    prev_dcm_cmd: Option<Matrix3<f64>>,
}

impl Controller {
    /// Validates `config` and computes the gains with eq. 46.
    pub fn new(config: AttitudeConfig) -> Result<Self, AttitudeError> {
        config.validate()?;
        Ok(Self {
            gains: Gains::from_bandwidth(
                config.omega_n_rad_s,
                config.zeta,
                config.inertia_max_kg_m2,
            ),
            config,
            ticks: 0,
            saturated_ticks: [0; 3],
            invalid_ticks: 0,
            prev_dcm_cmd: None,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &AttitudeConfig {
        &self.config
    }

    /// The gains in use (eq. 46).
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// [s] control period from the configuration.
    pub fn control_period_s(&self) -> f64 {
        self.config.control_period_s
    }

    /// Number of steps taken since creation or [`Controller::reset`].
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Per body axis, the number of steps whose torque was saturated.
    pub fn saturated_ticks(&self) -> [u64; 3] {
        self.saturated_ticks
    }

    /// Number of steps with a non-finite input (zero torque was commanded).
    pub fn invalid_ticks(&self) -> u64 {
        self.invalid_ticks
    }

    /// The controller's evolving state (previous `R_c` for the rate feedforward, counters),
    /// for a checkpoint.
    pub fn save(&self) -> ControllerSnapshot {
        ControllerSnapshot {
            prev_dcm_cmd: self.prev_dcm_cmd.map(|m| {
                [
                    [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                    [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                    [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
                ]
            }),
            ticks: self.ticks,
            saturated_ticks: self.saturated_ticks,
            invalid_ticks: self.invalid_ticks,
        }
    }

    /// Continues from a [`Self::snapshot`].
    pub fn restore(&mut self, st: &ControllerSnapshot) {
        self.prev_dcm_cmd = st.prev_dcm_cmd.map(|r| {
            Matrix3::new(
                r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
            )
        });
        self.ticks = st.ticks;
        self.saturated_ticks = st.saturated_ticks;
        self.invalid_ticks = st.invalid_ticks;
    }

    /// Clears the counters.
    pub fn reset(&mut self) {
        self.prev_dcm_cmd = None;
        self.ticks = 0;
        self.saturated_ticks = [0; 3];
        self.invalid_ticks = 0;
    }

    /// One control period: `R_c` from the commanded thrust angles `alpha_c`, `beta_c` [rad] and
    /// the current `(ξ, φ)` (eqs. 35–37), the torque of eq. 42, the saturation of eq. 41.
    /// Allocation-free. A non-finite input gives zero torque and `valid = false`.
    pub fn step(&mut self, nav: &AttitudeInput, alpha_c: f64, beta_c: f64) -> Output {
        self.ticks += 1;
        let dcm_cmd = commanded_attitude(alpha_c, beta_c, nav.xi_rad, nav.phi_rad);
        let omega_err = if self.config.rate_feedforward {
            let w_c = self.prev_dcm_cmd.map_or(Vector3::zeros(), |prev| {
                commanded_rate_body(
                    &prev,
                    &dcm_cmd,
                    &nav.dcm_body_eci,
                    self.config.control_period_s,
                )
            });
            self.prev_dcm_cmd = Some(dcm_cmd);
            nav.omega_b_rad_s - w_c
        } else {
            nav.omega_b_rad_s
        };
        let unsat = pd_rm_torque(&self.gains, &nav.dcm_body_eci, &dcm_cmd, &omega_err);
        let angle = principal_angle(&nav.dcm_body_eci, &dcm_cmd);
        let valid = unsat.iter().all(|t| t.is_finite()) && angle.is_finite();
        if !valid {
            self.invalid_ticks += 1;
            return Output {
                torque_b_nm: Vector3::zeros(),
                torque_unsat_b_nm: unsat,
                saturated: [false; 3],
                dcm_cmd,
                principal_angle_rad: angle,
                valid,
            };
        }
        let (torque, saturated) = saturate(&unsat, self.config.max_torque_nm);
        for (count, &s) in self.saturated_ticks.iter_mut().zip(saturated.iter()) {
            *count += u64::from(s);
        }
        Output {
            torque_b_nm: torque,
            torque_unsat_b_nm: unsat,
            saturated,
            dcm_cmd,
            principal_angle_rad: angle,
            valid,
        }
    }
}

#[cfg(test)]
mod tests;
