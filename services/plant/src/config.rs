//! Configuration of the truth model (serde, unknown keys rejected, defaults = the paper).
//!
//! Every struct has `#[serde(default)]`, so a scenario file names only what it changes.

use serde::{Deserialize, Serialize};

use crate::ephemeris;
use crate::error::PlantError;
use crate::geopotential::egm2008;
use frames::consts;
use ipc_types::range::{InvalidValue, Range};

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
    /// (m³/s²) gravitational parameter of the central term, in [0, 1e16] (default the
    /// paper's 398600.4 km³/s², `frames::consts::MU_EARTH_M3_S2`). Also used by the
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
    /// Integrator sub-steps per call of `step`, in [1, 1000] (default 1). Each sub-step is
    /// one RK4 step of length `dt_s / substeps`.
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
    /// Year (Gregorian), in [1900, 2100], default 2020.
    pub year: i32,
    /// Month, in [1, 12], default 1.
    pub month: u32,
    /// Day of month, in [1, days of that month], default 1.
    pub day: u32,
    /// Hour UTC, in [0, 23], default 12.
    pub hour: u32,
    /// Minute, in [0, 59], default 0.
    pub minute: u32,
    /// (s) seconds of the minute, in [0, 61), default 0.
    pub second_s: f64,
    /// (s) UT1 − UTC at the epoch, in [−1, 1] (default −0.1774 s, IERS value for
    /// 2020-01-01), used by the sidereal time.
    pub ut1_minus_utc_s: f64,
    /// (s) TT − UTC, in [−200, 200] (default 69.184 s = 37 leap seconds + 32.184 s), used
    /// by the Moon and Sun mean elements.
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
    /// (m³/s²) GM multiplying the harmonic terms, in (0, 1e16] (default EGM2008's own,
    /// 398600.4415 km³/s², with which its coefficients were estimated).
    pub harmonics_gm_m3_s2: f64,
    /// (m) reference radius of the harmonics, in (0, 1e8] (default EGM2008's, 6378.1363 km).
    pub harmonics_radius_m: f64,
    /// (m³/s²) GM of the Moon, in [0, 1e16] (default 4902.800076 km³/s²).
    pub moon_gm_m3_s2: f64,
    /// (m) radius of the circular lunar orbit, in (0, 1e10] (default 384400 km, the paper's).
    pub moon_orbit_radius_m: f64,
    /// (m³/s²) GM of the Sun, in [0, 1e21] (default 1.32712440041e11 km³/s²).
    pub sun_gm_m3_s2: f64,
    /// (m) Earth–Sun distance, in (0, 1e13] (default 1 AU = 149597870.7 km, the paper's).
    pub sun_distance_m: f64,
    /// (deg) obliquity of the ecliptic δ_E, in [−90, 90] (default 23.45°, the paper's),
    /// used for the Sun and to rotate the lunar elements to the equator.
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
    /// (m/s²) thrust acceleration at the initial mass, n0, in [0, 0.1] (0: no thrust)
    /// (default 1e−4 g0, g0 = 9.8 m/s²; in a scenario, the `[mission] n0_m_s2` unless set).
    pub n0_m_s2: f64,
    /// (m/s) effective exhaust velocity c, in (0, 1e6] (default 30 km/s; in a scenario, the
    /// `[mission] c_m_s` unless set).
    pub exhaust_velocity_m_s: f64,
    /// (kg) reference mass m̃0 of eq. 55: thrust force = n0ᵖ m̃0, in (0, 1e5] (default
    /// 2400 kg).
    pub reference_mass_kg: f64,
    /// (-) fluctuation coefficients ã1…ã10 of eq. 54, each in [−1, 1]: ã1…ã5 multiply
    /// sin(2kπt/t_f*), ã6…ã10 multiply cos(2kπt/t_f*) (default zeros: the nominal thrust).
    pub fluctuation_coeffs: [f64; 10],
    /// (s) period t_f* of the fluctuation series, in (0, 3.1536e8] (3650 d) (default
    /// 50.33 d, the paper's nominal time of flight; pass the guidance's nominal t_f).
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
    /// (kg m²) I_x at t = 0, in (0, 1e6] (default 1200).
    pub ix0_kg_m2: f64,
    /// (kg m²) I_y at t = 0, in (0, 1e6] (default 800).
    pub iy0_kg_m2: f64,
    /// (kg m²) I_z at t = 0, in (0, 1e6] (default 800).
    pub iz0_kg_m2: f64,
    /// (kg m²/s) dI_x/dt, in [−1, 1] (default −3.92e−5; eq. 50 prints −3.92e−4, see above).
    /// A scenario also requires `I_x` to stay positive until its run stops.
    pub ix_rate_kg_m2_s: f64,
    /// (kg m²/s) dI_y/dt, in [−1, 1] (default −2.61e−5; eq. 50 prints −2.61e−4); `I_y`
    /// stays positive as for `ix_rate_kg_m2_s`.
    pub iy_rate_kg_m2_s: f64,
    /// (kg m²/s) dI_z/dt, in [−1, 1] (default −2.61e−5; eq. 50 prints −2.61e−4); `I_z`
    /// stays positive as for `ix_rate_kg_m2_s`.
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

impl PlantConfig {
    /// Checks every value against the range of its field doc; the first violation is
    /// returned with its dotted key (`thrust.n0_m_s2`).
    pub fn validate(&self) -> Result<(), PlantError> {
        self.check_ranges().map_err(PlantError::InvalidConfig)
    }

    fn check_ranges(&self) -> Result<(), InvalidValue> {
        self.epoch.check_ranges().map_err(|e| e.within("epoch"))?;
        Range::closed(0.0, 1e16)
            .unit("m³/s²")
            .check("mu_earth_m3_s2", self.mu_earth_m3_s2)?;
        self.perturbations
            .check_ranges()
            .map_err(|e| e.within("perturbations"))?;
        self.thrust.check_ranges().map_err(|e| e.within("thrust"))?;
        self.inertia
            .check_ranges()
            .map_err(|e| e.within("inertia"))?;
        Range::closed(1.0, 1000.0).check_int("substeps", self.substeps)
    }
}

impl EpochConfig {
    fn check_ranges(&self) -> Result<(), InvalidValue> {
        Range::closed(1900.0, 2100.0).check_int("year", self.year)?;
        Range::closed(1.0, 12.0).check_int("month", self.month)?;
        let dim = ephemeris::days_in_month(self.year, self.month);
        Range::closed(1.0, f64::from(dim))
            .hi_from("days of the month")
            .check_int("day", self.day)?;
        Range::closed(0.0, 23.0).check_int("hour", self.hour)?;
        Range::closed(0.0, 59.0).check_int("minute", self.minute)?;
        Range::closed_open(0.0, 61.0)
            .unit("s")
            .check("second_s", self.second_s)?;
        Range::closed(-1.0, 1.0)
            .unit("s")
            .check("ut1_minus_utc_s", self.ut1_minus_utc_s)?;
        Range::closed(-200.0, 200.0)
            .unit("s")
            .check("tt_minus_utc_s", self.tt_minus_utc_s)
    }
}

impl PerturbationConfig {
    fn check_ranges(&self) -> Result<(), InvalidValue> {
        let gm = |hi: f64| Range::closed(0.0, hi).unit("m³/s²");
        let length = |hi: f64| Range::open_closed(0.0, hi).unit("m");
        Range::open_closed(0.0, 1e16)
            .unit("m³/s²")
            .check("harmonics_gm_m3_s2", self.harmonics_gm_m3_s2)?;
        length(1e8).check("harmonics_radius_m", self.harmonics_radius_m)?;
        gm(1e16).check("moon_gm_m3_s2", self.moon_gm_m3_s2)?;
        length(1e10).check("moon_orbit_radius_m", self.moon_orbit_radius_m)?;
        gm(1e21).check("sun_gm_m3_s2", self.sun_gm_m3_s2)?;
        length(1e13).check("sun_distance_m", self.sun_distance_m)?;
        Range::closed(-90.0, 90.0)
            .unit("deg")
            .check("obliquity_deg", self.obliquity_deg)
    }
}

impl ThrustConfig {
    fn check_ranges(&self) -> Result<(), InvalidValue> {
        Range::closed(0.0, 0.1)
            .unit("m/s²")
            .check("n0_m_s2", self.n0_m_s2)?;
        Range::open_closed(0.0, 1e6)
            .unit("m/s")
            .check("exhaust_velocity_m_s", self.exhaust_velocity_m_s)?;
        Range::open_closed(0.0, 1e5)
            .unit("kg")
            .check("reference_mass_kg", self.reference_mass_kg)?;
        Range::closed(-1.0, 1.0).check_each("fluctuation_coeffs", &self.fluctuation_coeffs)?;
        Range::open_closed(0.0, 3650.0 * consts::DAY_S)
            .unit("s")
            .check("fluctuation_period_s", self.fluctuation_period_s)
    }
}

impl InertiaConfig {
    fn check_ranges(&self) -> Result<(), InvalidValue> {
        let moment = Range::open_closed(0.0, 1e6).unit("kg m²");
        moment.check("ix0_kg_m2", self.ix0_kg_m2)?;
        moment.check("iy0_kg_m2", self.iy0_kg_m2)?;
        moment.check("iz0_kg_m2", self.iz0_kg_m2)?;
        let rate = Range::closed(-1.0, 1.0).unit("kg m²/s");
        rate.check("ix_rate_kg_m2_s", self.ix_rate_kg_m2_s)?;
        rate.check("iy_rate_kg_m2_s", self.iy_rate_kg_m2_s)?;
        rate.check("iz_rate_kg_m2_s", self.iz_rate_kg_m2_s)
    }
}
