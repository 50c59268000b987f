//! Time scales, Greenwich sidereal time and the paper's circular Moon and Sun models
//! (eqs. 20–22), with epoch values computed from the epoch (`docs/plant-models.md`).
//!
//! Time `t` (s) everywhere is elapsed time since the epoch; it is used as elapsed TT for
//! the Moon and Sun and as elapsed UT1 for the Earth's rotation (their difference in rate
//! is nil over a mission).

use crate::config::EpochConfig;
use std::f64::consts::TAU;

/// (m³/s²) GM of the Moon (4902.800076 km³/s²).
pub const MOON_GM_M3_S2: f64 = 4902.800076e9;
/// (m) radius of the paper's circular lunar orbit (384400 km).
pub const MOON_ORBIT_RADIUS_M: f64 = 384_400.0e3;
/// (m³/s²) GM of the Sun (1.32712440041e11 km³/s²).
pub const SUN_GM_M3_S2: f64 = 1.327_124_400_41e20;
/// (m) astronomical unit (149597870.7 km), the paper's Earth–Sun distance.
pub const AU_M: f64 = 149_597_870_700.0;
/// (deg) the paper's obliquity of the ecliptic δ_E.
pub const OBLIQUITY_PAPER_DEG: f64 = 23.45;
/// (deg) mean inclination of the lunar orbit on the ecliptic (Meeus).
pub const MOON_INCLINATION_ECLIPTIC_DEG: f64 = 5.145396;
/// (s) seconds per Julian century.
pub const JULIAN_CENTURY_S: f64 = 36525.0 * 86400.0;

/// Number of days of a month of the Gregorian calendar.
pub fn days_in_month(year: i32, month: u32) -> u32 {
    match month {
        1 | 3 | 5 | 7 | 8 | 10 | 12 => 31,
        4 | 6 | 9 | 11 => 30,
        2 => {
            let leap = (year % 4 == 0 && year % 100 != 0) || year % 400 == 0;
            if leap {
                29
            } else {
                28
            }
        }
        _ => 0,
    }
}

/// Julian day number (integer, the day that starts at noon) of a Gregorian date
/// (Fliegel & Van Flandern 1968).
pub fn julian_day_number(year: i32, month: u32, day: u32) -> i64 {
    let (y, m, d) = (year as i64, month as i64, day as i64);
    let a = (m - 14) / 12; // −1 for Jan/Feb, 0 otherwise (truncating division)
    (1461 * (y + 4800 + a)) / 4 + (367 * (m - 2 - 12 * a)) / 12 - (3 * ((y + 4900 + a) / 100)) / 4
        + d
        - 32075
}

/// The epoch expressed in the time arguments the models need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochTimes {
    /// (d) days of UTC since J2000.0 (2000-01-01 12:00) at the epoch.
    pub days_j2000_utc: f64,
    /// (Julian centuries) UT1 since J2000.0 (argument of the GMST formula).
    pub t_ut1_centuries: f64,
    /// (Julian centuries) TT since J2000.0 (argument of the Meeus mean elements).
    pub t_tt_centuries: f64,
}

impl EpochTimes {
    /// Time arguments of an epoch given as UTC calendar date plus UT1−UTC and TT−UTC.
    pub fn from_config(e: &EpochConfig) -> Self {
        let jdn = julian_day_number(e.year, e.month, e.day);
        let sec_from_noon = (e.hour as f64 - 12.0) * 3600.0 + e.minute as f64 * 60.0 + e.second_s;
        let days = (jdn - 2_451_545) as f64 + sec_from_noon / 86400.0;
        Self {
            days_j2000_utc: days,
            t_ut1_centuries: (days + e.ut1_minus_utc_s / 86400.0) / 36525.0,
            t_tt_centuries: (days + e.tt_minus_utc_s / 86400.0) / 36525.0,
        }
    }
}

/// (rad) Greenwich mean sidereal time, IAU-1982 (Aoki et al. 1982), in `[0, 2π)`:
/// `GMST = 67310.54841 s + (876600 h + 8640184.812866 s) T + 0.093104 s T² − 6.2e−6 s T³`,
/// `T` in Julian centuries of UT1 from J2000.0.
pub fn gmst_iau1982_rad(t_ut1_centuries: f64) -> f64 {
    let t = t_ut1_centuries;
    let sec = 67310.54841 + (876600.0 * 3600.0 + 8640184.812866) * t + 0.093104 * t * t
        - 6.2e-6 * t * t * t;
    let sec = sec.rem_euclid(86400.0);
    sec / 86400.0 * TAU
}

/// Meeus' mean lunar elements on the ecliptic of date: `(Ω_L, F)` (rad), the longitude
/// of the ascending node and the argument of latitude, `T` in Julian centuries of TT.
pub fn moon_mean_elements_ecliptic_rad(t_tt_centuries: f64) -> (f64, f64) {
    let t = t_tt_centuries;
    let raan_deg = 125.0445479 - 1934.1362891 * t;
    let f_deg = 93.2720950 + 483202.0175233 * t;
    (raan_deg.to_radians(), f_deg.to_radians())
}

/// Apply `R1(−a)` (ecliptic → equatorial for `a = δ_E`) to a vector.
fn rot1_neg(a: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = a.sin_cos();
    [v[0], c * v[1] - s * v[2], s * v[1] + c * v[2]]
}

/// Apply `R3(−a)` to a vector.
fn rot3_neg(a: f64, v: [f64; 3]) -> [f64; 3] {
    let (s, c) = a.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
}

/// Unit vectors `(position, orbit normal)` of the Moon in ECI from Meeus' ecliptic
/// elements: `R1(−δ_E) R3(−Ω_L) R1(−i_L) [cos F, sin F, 0]ᵀ` (the reference chain).
pub fn moon_meeus_unit_vectors_eci(
    t_tt_centuries: f64,
    obliquity_rad: f64,
) -> ([f64; 3], [f64; 3]) {
    let (raan, f) = moon_mean_elements_ecliptic_rad(t_tt_centuries);
    let inc = MOON_INCLINATION_ECLIPTIC_DEG.to_radians();
    let (sf, cf) = f.sin_cos();
    let p = rot1_neg(obliquity_rad, rot3_neg(raan, rot1_neg(inc, [cf, sf, 0.0])));
    let h = rot1_neg(
        obliquity_rad,
        rot3_neg(raan, rot1_neg(inc, [0.0, 0.0, 1.0])),
    );
    (p, h)
}

/// Equatorial elements of the circular lunar orbit (eq. 20) (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoonElements {
    /// Right ascension of the ascending node on the equator, Ω_M, in `[0, 2π)`.
    pub raan_rad: f64,
    /// Inclination on the equator, i_M.
    pub inclination_rad: f64,
    /// Argument of latitude from the equatorial node, θ_M, in `[0, 2π)`.
    pub arg_latitude_rad: f64,
}

/// Equatorial elements of the Meeus-based lunar orbit at `T` (Julian centuries of TT).
pub fn moon_equatorial_elements(t_tt_centuries: f64, obliquity_rad: f64) -> MoonElements {
    let (p, h) = moon_meeus_unit_vectors_eci(t_tt_centuries, obliquity_rad);
    let inc = h[2].clamp(-1.0, 1.0).acos();
    let raan = h[0].atan2(-h[1]);
    let n = [raan.cos(), raan.sin(), 0.0];
    // sin θ = (n × p)·h, cos θ = n·p
    let nxp = [
        n[1] * p[2] - n[2] * p[1],
        n[2] * p[0] - n[0] * p[2],
        n[0] * p[1] - n[1] * p[0],
    ];
    let s = nxp[0] * h[0] + nxp[1] * h[1] + nxp[2] * h[2];
    let c = n[0] * p[0] + n[1] * p[1] + n[2] * p[2];
    MoonElements {
        raan_rad: raan.rem_euclid(TAU),
        inclination_rad: inc,
        arg_latitude_rad: s.atan2(c).rem_euclid(TAU),
    }
}

/// The paper's circular Moon (eq. 20) with `(Ω_M, i_M, θ_M)` linear in time: values at
/// the epoch and rates from the Meeus chain (central difference over ±1 day).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoonModel {
    /// Elements at the epoch.
    pub elements0: MoonElements,
    /// (rad/s) dΩ_M/dt.
    pub raan_rate_rad_s: f64,
    /// (rad/s) di_M/dt.
    pub inclination_rate_rad_s: f64,
    /// (rad/s) dθ_M/dt.
    pub arg_latitude_rate_rad_s: f64,
    /// (m) orbit radius r_M.
    pub radius_m: f64,
}

impl MoonModel {
    /// Builds the linear-in-time model at the epoch `times`.
    pub fn from_epoch(times: &EpochTimes, obliquity_rad: f64, radius_m: f64) -> Self {
        let t0 = times.t_tt_centuries;
        let half_span_s = 86400.0;
        let dt_c = half_span_s / JULIAN_CENTURY_S;
        let e0 = moon_equatorial_elements(t0, obliquity_rad);
        let ep = moon_equatorial_elements(t0 + dt_c, obliquity_rad);
        let em = moon_equatorial_elements(t0 - dt_c, obliquity_rad);
        let rate = |p: f64, m: f64, c: f64| {
            (frames::unwrap_near(p, c) - frames::unwrap_near(m, c)) / (2.0 * half_span_s)
        };
        Self {
            elements0: e0,
            raan_rate_rad_s: rate(ep.raan_rad, em.raan_rad, e0.raan_rad),
            inclination_rate_rad_s: (ep.inclination_rad - em.inclination_rad) / (2.0 * half_span_s),
            arg_latitude_rate_rad_s: rate(
                ep.arg_latitude_rad,
                em.arg_latitude_rad,
                e0.arg_latitude_rad,
            ),
            radius_m,
        }
    }

    /// Elements at `t_s` (s) after the epoch (angles not wrapped).
    #[inline]
    pub fn elements_at(&self, t_s: f64) -> MoonElements {
        MoonElements {
            raan_rad: self.elements0.raan_rad + self.raan_rate_rad_s * t_s,
            inclination_rad: self.elements0.inclination_rad + self.inclination_rate_rad_s * t_s,
            arg_latitude_rad: self.elements0.arg_latitude_rad + self.arg_latitude_rate_rad_s * t_s,
        }
    }

    /// (m) Moon position from the Earth in ECI at `t_s` (s) (eq. 20).
    #[inline]
    pub fn position_eci_m(&self, t_s: f64) -> [f64; 3] {
        let e = self.elements_at(t_s);
        let (so, co) = e.raan_rad.sin_cos();
        let (si, ci) = e.inclination_rad.sin_cos();
        let (st, ct) = e.arg_latitude_rad.sin_cos();
        let r = self.radius_m;
        [
            r * (co * ct - so * st * ci),
            r * (so * ct + co * st * ci),
            r * st * si,
        ]
    }
}

/// The paper's circular Earth orbit about the Sun (eqs. 21–22): ecliptic longitude of
/// the Earth `θ_E = θ_E0 + θ̇_E t` with θ_E0 = Meeus' mean longitude of the Sun + 180°.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SunModel {
    /// (rad) Earth's ecliptic longitude θ_E0 at the epoch, in `[0, 2π)`.
    pub theta0_rad: f64,
    /// (rad/s) θ̇_E.
    pub rate_rad_s: f64,
    /// (m) Earth–Sun distance r_E.
    pub distance_m: f64,
    cos_obl: f64,
    sin_obl: f64,
}

impl SunModel {
    /// Builds the model at the epoch `times`; Meeus: L0 = 280.46646° + 36000.76983° T
    /// + 0.0003032° T².
    pub fn from_epoch(times: &EpochTimes, obliquity_rad: f64, distance_m: f64) -> Self {
        let t = times.t_tt_centuries;
        let l0_deg = 280.46646 + 36000.76983 * t + 0.0003032 * t * t;
        let rate_deg_per_century = 36000.76983 + 2.0 * 0.0003032 * t;
        let (s, c) = obliquity_rad.sin_cos();
        Self {
            theta0_rad: (l0_deg + 180.0).to_radians().rem_euclid(TAU),
            rate_rad_s: rate_deg_per_century.to_radians() / JULIAN_CENTURY_S,
            distance_m,
            cos_obl: c,
            sin_obl: s,
        }
    }

    /// (m) Sun position from the Earth in ECI at `t_s` (s): `−r_E` with
    /// `r_E = r_E [cos θ_E, cos δ_E sin θ_E, sin δ_E sin θ_E]` (eqs. 21–22).
    #[inline]
    pub fn position_eci_m(&self, t_s: f64) -> [f64; 3] {
        let (s, c) = (self.theta0_rad + self.rate_rad_s * t_s).sin_cos();
        let d = self.distance_m;
        [-d * c, -d * self.cos_obl * s, -d * self.sin_obl * s]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::EpochConfig;

    /// (deg) the doc quotes its angles to 1e−7° (GMST) and 1e−6° (elements).
    const DOC_GMST_TOL_DEG: f64 = 1e-7;
    const DOC_ELEMENT_TOL_DEG: f64 = 1e-6;
    /// Relative agreement with the doc's rounded rates (5 significant digits).
    const DOC_RATE_REL_TOL: f64 = 5e-5;

    fn deg_diff(a_rad: f64, b_deg: f64) -> f64 {
        let d = a_rad.to_degrees() - b_deg;
        (d + 180.0).rem_euclid(360.0) - 180.0
    }

    #[test]
    fn julian_day_number_of_known_dates() {
        // Truth: J2000.0 is JD 2451545.0 (2000-01-01 12:00); Meeus ex. 7.a: 1957-10-04.81
        // is JD 2436116.31, so JDN(1957-10-04) = 2436116.
        assert_eq!(julian_day_number(2000, 1, 1), 2_451_545);
        assert_eq!(julian_day_number(1957, 10, 4), 2_436_116);
        assert_eq!(julian_day_number(2020, 1, 1), 2_458_850);
        assert_eq!(days_in_month(2020, 2), 29);
        assert_eq!(days_in_month(2100, 2), 28);
    }

    #[test]
    fn doc_gmst_at_epoch() {
        // Truth: docs/plant-models.md, θ_G0 = 280.6139035° at 2020-01-01 12:00 UTC, UT1−UTC = −0.1774 s.
        let t = EpochTimes::from_config(&EpochConfig::default());
        let g = gmst_iau1982_rad(t.t_ut1_centuries);
        let d = deg_diff(g, 280.6139035);
        assert!(
            d.abs() < DOC_GMST_TOL_DEG,
            "GMST {} deg, diff {d:e}",
            g.to_degrees()
        );
    }

    #[test]
    fn doc_gmst_vallado_example() {
        // Truth: Vallado, Fundamentals of Astrodynamics, ex. 3-5: 1992-08-20 12:14 UT1
        // gives GMST = 152.578787810° (the formula evaluated in exact rational arithmetic
        // gives 152.5787878517°: the book's figure carries ~4e−8° of its own rounding).
        let e = EpochConfig {
            year: 1992,
            month: 8,
            day: 20,
            hour: 12,
            minute: 14,
            second_s: 0.0,
            ut1_minus_utc_s: 0.0,
            ..EpochConfig::default()
        };
        let t = EpochTimes::from_config(&e);
        let d = deg_diff(gmst_iau1982_rad(t.t_ut1_centuries), 152.578787810);
        assert!(d.abs() < DOC_GMST_TOL_DEG, "diff {d:e} deg");
    }

    #[test]
    fn doc_moon_and_sun_at_epoch() {
        // Truth: docs/plant-models.md: Ω_M = 12.996339°, i_M = 23.247009°, θ_M = 339.963313°,
        // θ̇_M ≈ 2.6619e−6 rad/s; θ_E0 = 100.621227°, θ̇_E = 1.99106e−7 rad/s.
        let t = EpochTimes::from_config(&EpochConfig::default());
        let obl = OBLIQUITY_PAPER_DEG.to_radians();
        let m = MoonModel::from_epoch(&t, obl, MOON_ORBIT_RADIUS_M);
        for (got, want) in [
            (m.elements0.raan_rad, 12.996339),
            (m.elements0.inclination_rad, 23.247009),
            (m.elements0.arg_latitude_rad, 339.963313),
        ] {
            assert!(
                deg_diff(got, want).abs() < DOC_ELEMENT_TOL_DEG,
                "{} vs {want}",
                got.to_degrees()
            );
        }
        assert!((m.arg_latitude_rate_rad_s / 2.6619e-6 - 1.0).abs() < DOC_RATE_REL_TOL);
        let s = SunModel::from_epoch(&t, obl, AU_M);
        assert!(deg_diff(s.theta0_rad, 100.621227).abs() < DOC_ELEMENT_TOL_DEG);
        assert!((s.rate_rad_s / 1.99106e-7 - 1.0).abs() < DOC_RATE_REL_TOL);
    }

    #[test]
    fn moon_linear_model_tracks_meeus_chain_over_60_days() {
        // Truth: the full Meeus rotation chain; docs/plant-models.md says the linear model stays
        // within 0.007° over 60 days.
        const LINEAR_MOON_TOL_DEG: f64 = 0.007;
        let t = EpochTimes::from_config(&EpochConfig::default());
        let obl = OBLIQUITY_PAPER_DEG.to_radians();
        let m = MoonModel::from_epoch(&t, obl, 1.0);
        let mut worst: f64 = 0.0;
        let mut k = 0;
        while k <= 60 * 24 {
            let ts = k as f64 * 3600.0;
            let (p, _) = moon_meeus_unit_vectors_eci(t.t_tt_centuries + ts / JULIAN_CENTURY_S, obl);
            let q = m.position_eci_m(ts);
            let c = (p[0] * q[0] + p[1] * q[1] + p[2] * q[2]).clamp(-1.0, 1.0);
            let s = ((p[1] * q[2] - p[2] * q[1]).powi(2)
                + (p[2] * q[0] - p[0] * q[2]).powi(2)
                + (p[0] * q[1] - p[1] * q[0]).powi(2))
            .sqrt();
            worst = worst.max(s.atan2(c).to_degrees());
            k += 1;
        }
        let _ = tracing_subscriber::fmt().with_test_writer().try_init();
        tracing::info!("moon linear model: worst angle over 60 d = {worst:.6}°");
        assert!(worst < LINEAR_MOON_TOL_DEG, "worst {worst}°");
    }

    #[test]
    fn sun_direction_at_epoch_is_near_winter_solstice() {
        // Truth: on 1 January the Sun's right ascension is ≈ 18.8 h (≈ 282°) and its
        // declination ≈ −23°: check the sign conventions of eqs. 21–22.
        let t = EpochTimes::from_config(&EpochConfig::default());
        let s = SunModel::from_epoch(&t, OBLIQUITY_PAPER_DEG.to_radians(), 1.0).position_eci_m(0.0);
        let ra = s[1].atan2(s[0]).to_degrees().rem_euclid(360.0);
        let dec = s[2].asin().to_degrees();
        assert!((ra - 281.4).abs() < 1.0, "RA {ra}");
        assert!((dec + 23.0).abs() < 0.5, "dec {dec}");
    }
}
