//! Configuration of the truth model (serde, unknown keys rejected, defaults = the paper).
//!
//! Every struct has `#[serde(default)]`, so a scenario file names only what it changes.

use serde::{Deserialize, Serialize};

use crate::ephemeris;
use crate::error::PlantError;
use crate::geopotential::egm2008;
use frames::consts;

/// (s) the paper's nominal time of flight, 50.33 days (used as the default period `t_f*`
/// of the thrust fluctuation series, eq. 54; a runner should pass the nominal `t_f` of
/// its guidance tables instead).
pub const PAPER_TF_S: f64 = 50.33 * consts::DAY_S;

/// Full configuration of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Epoch of `t = 0` (default 2020-01-01 12:00 UTC, the paper's).
    pub epoch: EpochConfig,
    /// (m³/s²) gravitational parameter of the central term (default the paper's
    /// 398600.4 km³/s², `frames::consts::MU_EARTH_M3_S2`). Also used by the
    /// gravity-gradient torque. Zero gives field-free space (used by tests).
    pub mu_earth_m3_s2: f64,
    /// Gravitational perturbations (default: all on, as in the paper's GP and MC runs).
    pub perturbations: PerturbationConfig,
    /// Thrust and mass flow (eqs. 1, 54, 55).
    pub thrust: ThrustConfig,
    /// Principal moments of inertia (eqs. 49, 50).
    pub inertia: InertiaConfig,
    /// Gravity-gradient torque on (default `false`: the paper neglects M_e, eq. 52).
    pub gravity_gradient: bool,
    /// Integrator sub-steps per call of `step` (default 1). Each sub-step is one RK4 step
    /// of length `dt_s / substeps`.
    pub substeps: u32,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            epoch: EpochConfig::default(),
            mu_earth_m3_s2: consts::MU_EARTH_M3_S2,
            perturbations: PerturbationConfig::default(),
            thrust: ThrustConfig::default(),
            inertia: InertiaConfig::default(),
            gravity_gradient: false,
            substeps: 1,
        }
    }
}

/// Epoch of `t = 0`, UTC calendar date, plus the two time-scale offsets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpochConfig {
    /// Year (Gregorian), default 2020.
    pub year: i32,
    /// Month 1–12, default 1.
    pub month: u32,
    /// Day of month, default 1.
    pub day: u32,
    /// Hour 0–23 UTC, default 12.
    pub hour: u32,
    /// Minute 0–59, default 0.
    pub minute: u32,
    /// (s) seconds of the minute, 0 ≤ s < 61, default 0.
    pub second_s: f64,
    /// (s) UT1 − UTC at the epoch (default −0.1774 s, IERS value for 2020-01-01), used
    /// by the sidereal time.
    pub ut1_minus_utc_s: f64,
    /// (s) TT − UTC (default 69.184 s = 37 leap seconds + 32.184 s), used by the Moon
    /// and Sun mean elements.
    pub tt_minus_utc_s: f64,
}

impl Default for EpochConfig {
    fn default() -> Self {
        Self {
            year: 2020,
            month: 1,
            day: 1,
            hour: 12,
            minute: 0,
            second_s: 0.0,
            ut1_minus_utc_s: -0.1774,
            tt_minus_utc_s: 69.184,
        }
    }
}

/// Which gravitational perturbations act, and their constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbationConfig {
    /// Zonal J2 (default on).
    pub j2: bool,
    /// Zonal J3 (default on).
    pub j3: bool,
    /// Zonal J4 (default on).
    pub j4: bool,
    /// Sectorial J22 (default on).
    pub j22: bool,
    /// Tesseral J31 (default on).
    pub j31: bool,
    /// Moon third body, circular orbit (eq. 20; default on).
    pub moon: bool,
    /// Sun third body, circular Earth orbit (eqs. 21–22; default on).
    pub sun: bool,
    /// (m³/s²) GM multiplying the harmonic terms (default EGM2008's own,
    /// 398600.4415 km³/s², with which its coefficients were estimated).
    pub harmonics_gm_m3_s2: f64,
    /// (m) reference radius of the harmonics (default EGM2008's, 6378.1363 km).
    pub harmonics_radius_m: f64,
    /// (m³/s²) GM of the Moon (default 4902.800076 km³/s²).
    pub moon_gm_m3_s2: f64,
    /// (m) radius of the circular lunar orbit (default 384400 km, the paper's).
    pub moon_orbit_radius_m: f64,
    /// (m³/s²) GM of the Sun (default 1.32712440041e11 km³/s²).
    pub sun_gm_m3_s2: f64,
    /// (m) Earth–Sun distance (default 1 AU = 149597870.7 km, the paper's).
    pub sun_distance_m: f64,
    /// (deg) obliquity of the ecliptic δ_E (default 23.45°, the paper's), used for the
    /// Sun and to rotate the lunar elements to the equator.
    pub obliquity_deg: f64,
}

impl Default for PerturbationConfig {
    fn default() -> Self {
        Self {
            j2: true,
            j3: true,
            j4: true,
            j22: true,
            j31: true,
            moon: true,
            sun: true,
            harmonics_gm_m3_s2: egm2008::GM_M3_S2,
            harmonics_radius_m: egm2008::RADIUS_M,
            moon_gm_m3_s2: ephemeris::MOON_GM_M3_S2,
            moon_orbit_radius_m: ephemeris::MOON_ORBIT_RADIUS_M,
            sun_gm_m3_s2: ephemeris::SUN_GM_M3_S2,
            sun_distance_m: ephemeris::AU_M,
            obliquity_deg: ephemeris::OBLIQUITY_PAPER_DEG,
        }
    }
}

impl PerturbationConfig {
    /// Everything off: central gravity only.
    pub fn none() -> Self {
        Self {
            j2: false,
            j3: false,
            j4: false,
            j22: false,
            j31: false,
            moon: false,
            sun: false,
            ..Self::default()
        }
    }
}

/// Thrust magnitude and mass flow (eqs. 1, 54, 55).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThrustConfig {
    /// (m/s²) thrust acceleration at the initial mass, n0 (default 1e−4 g0, g0 = 9.8 m/s²).
    pub n0_m_s2: f64,
    /// (m/s) effective exhaust velocity c (default 30 km/s).
    pub exhaust_velocity_m_s: f64,
    /// (kg) reference mass m̃0 of eq. 55: thrust force = n0ᵖ m̃0 (default 2400 kg).
    pub reference_mass_kg: f64,
    /// (-) fluctuation coefficients ã1…ã10 of eq. 54: ã1…ã5 multiply sin(2kπt/t_f*),
    /// ã6…ã10 multiply cos(2kπt/t_f*) (default zeros: the nominal thrust).
    pub fluctuation_coeffs: [f64; 10],
    /// (s) period t_f* of the fluctuation series (default 50.33 d, the paper's nominal
    /// time of flight; pass the guidance's nominal t_f).
    pub fluctuation_period_s: f64,
}

impl Default for ThrustConfig {
    fn default() -> Self {
        Self {
            n0_m_s2: consts::N0_M_S2,
            exhaust_velocity_m_s: consts::C_EXHAUST_M_S,
            reference_mass_kg: consts::MASS0_KG,
            fluctuation_coeffs: [0.0; 10],
            fluctuation_period_s: PAPER_TF_S,
        }
    }
}

/// Principal moments of inertia, linear in time (eq. 49): `I = I0 + İ t`.
///
/// The rates default to −3.92e−5 and −2.61e−5 kg m²/s, ten times smaller than eq. 50 as
/// printed (−3.92e−4, −2.61e−4). With the printed rates `I_x` reaches zero at t ≈ 35.43 d
/// and `I_y = I_z` at ≈ 35.48 d, before the 50.33-day transfer ends (the plant then refuses
/// to step, [`PlantError::InertiaNotPositive`]); the smaller rates make `I` exactly
/// proportional to the mass (`I0 ṁ/m̃0` for the nominal mass flow), the evident intent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InertiaConfig {
    /// (kg m²) I_x at t = 0 (default 1200).
    pub ix0_kg_m2: f64,
    /// (kg m²) I_y at t = 0 (default 800).
    pub iy0_kg_m2: f64,
    /// (kg m²) I_z at t = 0 (default 800).
    pub iz0_kg_m2: f64,
    /// (kg m²/s) dI_x/dt (default −3.92e−5; eq. 50 prints −3.92e−4, see above).
    pub ix_rate_kg_m2_s: f64,
    /// (kg m²/s) dI_y/dt (default −2.61e−5; eq. 50 prints −2.61e−4).
    pub iy_rate_kg_m2_s: f64,
    /// (kg m²/s) dI_z/dt (default −2.61e−5; eq. 50 prints −2.61e−4).
    pub iz_rate_kg_m2_s: f64,
}

impl Default for InertiaConfig {
    fn default() -> Self {
        Self {
            ix0_kg_m2: 1200.0,
            iy0_kg_m2: 800.0,
            iz0_kg_m2: 800.0,
            ix_rate_kg_m2_s: -3.92e-5,
            iy_rate_kg_m2_s: -2.61e-5,
            iz_rate_kg_m2_s: -2.61e-5,
        }
    }
}

impl InertiaConfig {
    /// (kg m²) principal moments `[I_x, I_y, I_z]` at time `t_s` (s) (eq. 49).
    #[inline]
    pub fn at(&self, t_s: f64) -> [f64; 3] {
        [
            self.ix0_kg_m2 + self.ix_rate_kg_m2_s * t_s,
            self.iy0_kg_m2 + self.iy_rate_kg_m2_s * t_s,
            self.iz0_kg_m2 + self.iz_rate_kg_m2_s * t_s,
        ]
    }
}

fn check(key: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<(), PlantError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(PlantError::InvalidConfig { key, value, reason })
    }
}

impl PlantConfig {
    /// Checks every value's domain; the first violation is returned with its key.
    pub fn validate(&self) -> Result<(), PlantError> {
        let e = &self.epoch;
        check(
            "epoch.month",
            e.month as f64,
            (1..=12).contains(&e.month),
            "must be 1..=12",
        )?;
        let dim = ephemeris::days_in_month(e.year, e.month);
        check(
            "epoch.day",
            e.day as f64,
            e.day >= 1 && e.day <= dim,
            "not a day of that month",
        )?;
        check("epoch.hour", e.hour as f64, e.hour < 24, "must be 0..=23")?;
        check(
            "epoch.minute",
            e.minute as f64,
            e.minute < 60,
            "must be 0..=59",
        )?;
        check(
            "epoch.second_s",
            e.second_s,
            (0.0..61.0).contains(&e.second_s),
            "must be in [0, 61)",
        )?;
        check(
            "epoch.ut1_minus_utc_s",
            e.ut1_minus_utc_s,
            e.ut1_minus_utc_s.abs() <= 1.0,
            "|UT1-UTC| <= 1 s",
        )?;
        check(
            "epoch.tt_minus_utc_s",
            e.tt_minus_utc_s,
            e.tt_minus_utc_s.abs() <= 200.0,
            "|TT-UTC| <= 200 s",
        )?;
        check(
            "mu_earth_m3_s2",
            self.mu_earth_m3_s2,
            self.mu_earth_m3_s2 >= 0.0,
            "must be >= 0",
        )?;
        let p = &self.perturbations;
        check(
            "perturbations.harmonics_gm_m3_s2",
            p.harmonics_gm_m3_s2,
            p.harmonics_gm_m3_s2 > 0.0,
            "must be > 0",
        )?;
        check(
            "perturbations.harmonics_radius_m",
            p.harmonics_radius_m,
            p.harmonics_radius_m > 0.0,
            "must be > 0",
        )?;
        check(
            "perturbations.moon_gm_m3_s2",
            p.moon_gm_m3_s2,
            p.moon_gm_m3_s2 >= 0.0,
            "must be >= 0",
        )?;
        check(
            "perturbations.moon_orbit_radius_m",
            p.moon_orbit_radius_m,
            p.moon_orbit_radius_m > 0.0,
            "must be > 0",
        )?;
        check(
            "perturbations.sun_gm_m3_s2",
            p.sun_gm_m3_s2,
            p.sun_gm_m3_s2 >= 0.0,
            "must be >= 0",
        )?;
        check(
            "perturbations.sun_distance_m",
            p.sun_distance_m,
            p.sun_distance_m > 0.0,
            "must be > 0",
        )?;
        check(
            "perturbations.obliquity_deg",
            p.obliquity_deg,
            p.obliquity_deg.abs() <= 90.0,
            "|δ_E| <= 90°",
        )?;
        let t = &self.thrust;
        check(
            "thrust.n0_m_s2",
            t.n0_m_s2,
            t.n0_m_s2 >= 0.0,
            "must be >= 0",
        )?;
        check(
            "thrust.exhaust_velocity_m_s",
            t.exhaust_velocity_m_s,
            t.exhaust_velocity_m_s > 0.0,
            "must be > 0",
        )?;
        check(
            "thrust.reference_mass_kg",
            t.reference_mass_kg,
            t.reference_mass_kg > 0.0,
            "must be > 0",
        )?;
        check(
            "thrust.fluctuation_period_s",
            t.fluctuation_period_s,
            t.fluctuation_period_s > 0.0,
            "must be > 0",
        )?;
        for a in t.fluctuation_coeffs {
            check("thrust.fluctuation_coeffs", a, true, "must be finite")?;
        }
        let i = &self.inertia;
        for (key, v) in [
            ("inertia.ix0_kg_m2", i.ix0_kg_m2),
            ("inertia.iy0_kg_m2", i.iy0_kg_m2),
            ("inertia.iz0_kg_m2", i.iz0_kg_m2),
        ] {
            check(key, v, v > 0.0, "must be > 0")?;
        }
        for (key, v) in [
            ("inertia.ix_rate_kg_m2_s", i.ix_rate_kg_m2_s),
            ("inertia.iy_rate_kg_m2_s", i.iy_rate_kg_m2_s),
            ("inertia.iz_rate_kg_m2_s", i.iz_rate_kg_m2_s),
        ] {
            check(key, v, true, "must be finite")?;
        }
        check(
            "substeps",
            self.substeps as f64,
            self.substeps >= 1,
            "must be >= 1",
        )?;
        Ok(())
    }
}
