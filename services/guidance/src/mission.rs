//! Mission parameters (SI, scenario-facing) and the canonical unit system the guidance
//! works in (DU = R_LEO, TU = √(DU³/μ), so μ = 1).

use frames::consts;
use ipc_types::range::{InvalidValue, Range};
use ipc_types::schema::{fnv1a64_u64, FNV_OFFSET_BASIS};
use serde::{Deserialize, Serialize};

use crate::dynamics::Model;

/// Parameters of the minimum-time coplanar LEO→GEO transfer (paper eqs. 1, 8–9).
/// Every default is the paper's value, or the stated choice where the paper is silent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionParams {
    /// [m³/s²] gravitational parameter of the guidance model, in (0, 1e16]; default
    /// 398600.4 km³/s² (paper).
    pub mu_m3_s2: f64,
    /// [m/s²] initial thrust acceleration n0, in (0, 0.1] (low thrust); default 1e-4·g0 with
    /// g0 = 9.8 m/s² (paper). The truth plant's `[plant.thrust] n0_m_s2` follows it unless
    /// set.
    pub n0_m_s2: f64,
    /// [m/s] effective exhaust velocity c, in (0, 1e6]; default 30 km/s (paper). The truth
    /// plant's `[plant.thrust] exhaust_velocity_m_s` follows it unless set.
    pub c_m_s: f64,
    /// [m] Earth equatorial radius, in (0, 1e8]; default 6378.1363 km (EGM2008 reference
    /// radius; the paper does not state one).
    pub r_earth_m: f64,
    /// [m] initial circular orbit altitude, in (0, 1e8]; default 400 km (paper).
    pub leo_altitude_m: f64,
    /// [m] final circular orbit radius, in (1.05 · (r_earth_m + leo_altitude_m), 1e9];
    /// default 42164.1696 km (not stated in the paper).
    pub r_geo_m: f64,
}

impl Default for MissionParams {
    fn default() -> Self {
        Self {
            mu_m3_s2: consts::MU_EARTH_M3_S2,
            n0_m_s2: consts::N0_M_S2,
            c_m_s: consts::C_EXHAUST_M_S,
            r_earth_m: consts::R_EARTH_M,
            leo_altitude_m: consts::LEO_ALTITUDE_M,
            r_geo_m: consts::R_GEO_M,
        }
    }
}

/// Allowed range of `mu_m3_s2`.
pub const MU_RANGE: Range = Range::open_closed(0.0, 1e16).unit("m³/s²");
/// Allowed range of `n0_m_s2`.
pub const N0_RANGE: Range = Range::open_closed(0.0, 0.1).unit("m/s²");
/// Allowed range of `c_m_s`.
pub const C_RANGE: Range = Range::open_closed(0.0, 1e6).unit("m/s");

impl MissionParams {
    /// Checks that the parameters describe a transfer the solver can attack (the ranges of
    /// the field docs); the error names the key (as in the scenario file) and the value.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        MU_RANGE.check("mu_m3_s2", self.mu_m3_s2)?;
        N0_RANGE.check("n0_m_s2", self.n0_m_s2)?;
        C_RANGE.check("c_m_s", self.c_m_s)?;
        let length = Range::open_closed(0.0, 1e8).unit("m");
        length.check("r_earth_m", self.r_earth_m)?;
        length.check("leo_altitude_m", self.leo_altitude_m)?;
        Range::open_closed(1.05 * self.r_leo_m(), ipc_types::limits::R_MAX_M)
            .lo_from("1.05 (r_earth_m + leo_altitude_m)")
            .unit("m")
            .check("r_geo_m", self.r_geo_m)
    }

    /// [m] LEO radius R_E + altitude.
    pub fn r_leo_m(&self) -> f64 {
        self.r_earth_m + self.leo_altitude_m
    }

    /// The canonical unit system of this mission.
    pub fn units(&self) -> Units {
        let du = self.r_leo_m();
        let tu = (du * du * du / self.mu_m3_s2).sqrt();
        Units { du_m: du, tu_s: tu }
    }

    /// The guidance model in canonical units (μ = 1).
    pub fn model(&self) -> Model {
        let u = self.units();
        Model {
            mu: 1.0,
            n0: self.n0_m_s2 * u.tu_s * u.tu_s / u.du_m,
            c: self.c_m_s * u.tu_s / u.du_m,
        }
    }

    /// Edelbaum-type (rocket-equation) estimate of the transfer time [s]: the time to spend
    /// Δv = v_LEO − v_GEO at the constant mass flow of eq. 1, (c/n0)(1 − e^{−Δv/c}).
    pub fn rocket_equation_tf_s(&self) -> f64 {
        let dv = (self.mu_m3_s2 / self.r_leo_m()).sqrt() - (self.mu_m3_s2 / self.r_geo_m).sqrt();
        self.c_m_s / self.n0_m_s2 * (1.0 - (-dv / self.c_m_s).exp())
    }

    /// Stable 64-bit hash of every parameter (FNV-1a over the IEEE bit patterns), the key
    /// of the gain-table cache.
    pub fn hash(&self) -> u64 {
        let mut h = FNV_OFFSET_BASIS;
        for v in [
            self.mu_m3_s2,
            self.n0_m_s2,
            self.c_m_s,
            self.r_earth_m,
            self.leo_altitude_m,
            self.r_geo_m,
        ] {
            h = fnv1a64_u64(h, v.to_bits());
        }
        h
    }
}

/// Canonical units: DU = R_LEO, TU = √(DU³/μ), VU = DU/TU.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Units {
    /// [m] distance unit.
    pub du_m: f64,
    /// [s] time unit.
    pub tu_s: f64,
}

impl Units {
    /// [m/s] velocity unit.
    pub fn vu_m_s(&self) -> f64 {
        self.du_m / self.tu_s
    }

    /// SI polar state `[r m, ξ rad, φ rad, v_r, v_t, v_n m/s]` → canonical.
    pub fn state_to_canonical(&self, x: &[f64; 6]) -> [f64; 6] {
        let vu = self.vu_m_s();
        [
            x[0] / self.du_m,
            x[1],
            x[2],
            x[3] / vu,
            x[4] / vu,
            x[5] / vu,
        ]
    }

    /// Canonical polar state → SI.
    pub fn state_to_si(&self, x: &[f64; 6]) -> [f64; 6] {
        let vu = self.vu_m_s();
        [
            x[0] * self.du_m,
            x[1],
            x[2],
            x[3] * vu,
            x[4] * vu,
            x[5] * vu,
        ]
    }
}
