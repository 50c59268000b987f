//! Checks with verdicts (`[[check]]` of a scenario): what a run must show, judged from its
//! run folder after it ends.
//!
//! ```toml
//! [[check]]
//! what = "final_dr_km"      # a quantity of CHECKS below
//! max_abs = 0.05            # one bound: max_abs, min and/or max, or equals
//! ```
//!
//! A check reads only the files of the run folder (`result.json`, `records.csv`,
//! `events.csv`, `health.json`, `fault.json`), so it judges a run in process and a run
//! through the processes alike, and a folder written earlier can be judged again.
//!
//! | `what` | value | source |
//! |---|---|---|
//! | `final_dr_km`, `final_dphi_deg`, `final_dv_r_m_s`, `final_dv_t_m_s`, `final_dv_n_m_s` | final errors against GEO | `result.json` |
//! | `tf_days` | \[d\] cut-off (final) time | `result.json` |
//! | `reached_tau1` | true/false | `result.json` |
//! | `guidance_intervals` | count | `result.json` |
//! | `mass_final_kg` | \[kg\] | `result.json` |
//! | `max_torque_nm` | \[N m\] largest applied torque over the axes | `result.json` |
//! | `max_wheel_momentum_nms` | \[N m s\] largest wheel momentum over the axes | `result.json` |
//! | `max_pointing_err_deg` | \[deg\] largest principal angle between R and R_c: after 1 h from every tick (`result.json`); with `after_s`, from the recorded rows at t ≥ `after_s` | `result.json` / `records.csv` |
//! | `r_km`, `altitude_km`, `mass_kg`, `v_r_m_s`, `v_t_m_s`, `v_n_m_s`, `phi_deg`, `pointing_err_deg` | the recorded value at the first row with t ≥ `at_days` (required) | `records.csv` |
//! | `max_nav_err_m` | \[m\] largest recorded |published − truth| position | `records.csv` |
//! | `events_started` | count of events that started | `events.csv` |
//! | `deadline_misses` | input deadlines missed, summed over the roles (0 in process) | `health.json` |
//! | `fault` | the role named in `fault.json`, or `"none"`; use `equals` | `fault.json` |
//!
//! A quantity that cannot be read (no `result.json` after a fault, say) fails its check with
//! the reason as its value, except `fault`, which is what such a run is judged by.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::report::RunRecords;

/// The quantities a check can name.
pub const CHECKS: [&str; 25] = [
    "final_dr_km",
    "final_dphi_deg",
    "final_dv_r_m_s",
    "final_dv_t_m_s",
    "final_dv_n_m_s",
    "tf_days",
    "reached_tau1",
    "guidance_intervals",
    "mass_final_kg",
    "max_torque_nm",
    "max_wheel_momentum_nms",
    "max_pointing_err_deg",
    "r_km",
    "altitude_km",
    "mass_kg",
    "v_r_m_s",
    "v_t_m_s",
    "v_n_m_s",
    "phi_deg",
    "pointing_err_deg",
    "max_nav_err_m",
    "events_started",
    "deadline_misses",
    "fault",
    "ticks",
];

/// Quantities read at a time (`at_days`).
const AT_TIME: [&str; 8] = [
    "r_km",
    "altitude_km",
    "mass_kg",
    "v_r_m_s",
    "v_t_m_s",
    "v_n_m_s",
    "phi_deg",
    "pointing_err_deg",
];

/// A value a check compares with `equals`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Expected {
    /// true / false.
    Bool(bool),
    /// A number (compared exactly).
    Number(f64),
    /// A name (`fault`).
    Text(String),
}

impl std::fmt::Display for Expected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Expected::Bool(b) => write!(f, "{b}"),
            Expected::Number(x) => write!(f, "{x}"),
            Expected::Text(s) => write!(f, "{s:?}"),
        }
    }
}

/// One `[[check]]` entry.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckSpec {
    /// The quantity, one of [`CHECKS`].
    pub what: String,
    /// |value| ≤ this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_abs: Option<f64>,
    /// value ≥ this (with `max`: a range).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// value ≤ this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    /// value = this (a flag, a number, a role name or `"none"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub equals: Option<Expected>,
    /// \[s\] `max_pointing_err_deg` only: from this time on (recorded rows).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub after_s: Option<f64>,
    /// \[d\] the values at a time: the first recorded row with t ≥ this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_days: Option<f64>,
    /// Why the bound is what it is (shown in reports and in the JUnit message).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub why: Option<String>,
}

/// `[test]`: how `rig test` runs a scenario.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TestConfig {
    /// Run by `rig test --quick` (short cases for CI).
    pub ci: bool,
    /// Through the four processes (lockstep) instead of in process. A case with a
    /// `role_kill` event always runs through them.
    pub processes: bool,
}

impl TestConfig {
    /// True when every value is the default (the key is then not serialised).
    pub fn is_default(&self) -> bool {
        self == &Self::default()
    }
}

impl CheckSpec {
    /// The quantity is known, its bound fits it, its options fit it, every number is
    /// finite; the error is the key, the value and why.
    pub fn validate(&self) -> Result<(), String> {
        if !CHECKS.contains(&self.what.as_str()) {
            return Err(format!(
                "what = {:?}: unknown quantity; one of {}",
                self.what,
                CHECKS.join(", ")
            ));
        }
        for (key, v) in [
            ("max_abs", self.max_abs),
            ("min", self.min),
            ("max", self.max),
            ("after_s", self.after_s),
            ("at_days", self.at_days),
        ] {
            if let Some(v) = v {
                if !v.is_finite() {
                    return Err(format!("{key} = {v}: must be a finite number"));
                }
            }
        }
        if let Some(m) = self.max_abs {
            if m < 0.0 {
                return Err(format!("max_abs = {m}: must be ≥ 0"));
            }
        }
        if let (Some(lo), Some(hi)) = (self.min, self.max) {
            if lo > hi {
                return Err(format!("min = {lo}: above max = {hi}"));
            }
        }
        let numeric = self.max_abs.is_some() || self.min.is_some() || self.max.is_some();
        match (numeric, &self.equals) {
            (false, None) => {
                return Err("no bound: give max_abs, min and/or max, or equals".into());
            }
            (true, Some(e)) => {
                return Err(format!(
                    "equals = {e}: give either equals or max_abs/min/max, not both"
                ))
            }
            (true, None)
                if self.max_abs.is_some() && (self.min.is_some() || self.max.is_some()) =>
            {
                return Err("max_abs together with min/max: give one kind of bound".into());
            }
            _ => {}
        }
        let kind_ok = match (self.what.as_str(), &self.equals) {
            ("fault", Some(Expected::Text(_))) => true,
            ("fault", _) => false,
            ("reached_tau1", Some(Expected::Bool(_))) => true,
            ("reached_tau1", _) => false,
            (_, Some(Expected::Bool(_) | Expected::Text(_))) => false,
            _ => true,
        };
        if !kind_ok {
            return Err(match self.what.as_str() {
                "fault" => "fault takes equals = \"<role>\" or \"none\"".into(),
                "reached_tau1" => "reached_tau1 takes equals = true or false".into(),
                w => format!(
                    "{w} is a number: bound it with max_abs, min, max or a number in equals"
                ),
            });
        }
        if let Some(Expected::Text(t)) = &self.equals {
            if !["none", "plant", "guidance", "attitude", "wheels", "rig"].contains(&t.as_str()) {
                return Err(format!(
                    "equals = {t:?}: a role (plant, guidance, attitude, wheels, rig) or \"none\""
                ));
            }
        }
        let at = AT_TIME.contains(&self.what.as_str());
        match (at, self.at_days) {
            (true, None) => return Err(format!("{} needs at_days", self.what)),
            (false, Some(d)) => {
                return Err(format!(
                    "at_days = {d}: applies to {} only",
                    AT_TIME.join(", ")
                ))
            }
            _ => {}
        }
        if self.after_s.is_some() && self.what != "max_pointing_err_deg" {
            return Err("after_s applies to max_pointing_err_deg only".into());
        }
        Ok(())
    }

    /// The bound in words (`|x| <= 0.05`, `50.2 <= x <= 50.5`, `= "attitude"`).
    pub fn bound(&self) -> String {
        match (self.max_abs, self.min, self.max, &self.equals) {
            (Some(m), ..) => format!("|x| <= {m}"),
            (_, Some(lo), Some(hi), _) => format!("{lo} <= x <= {hi}"),
            (_, Some(lo), None, _) => format!("x >= {lo}"),
            (_, None, Some(hi), _) => format!("x <= {hi}"),
            (_, _, _, Some(e)) => format!("x = {e}"),
            _ => "?".into(),
        }
    }

    /// A label: the quantity and its options (`max_pointing_err_deg after_s=7200`).
    pub fn label(&self) -> String {
        let mut s = self.what.clone();
        if let Some(a) = self.after_s {
            s.push_str(&format!(" after_s={a}"));
        }
        if let Some(d) = self.at_days {
            s.push_str(&format!(" at_days={d}"));
        }
        s
    }
}

/// A measured value.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Measured {
    /// A number.
    Number(f64),
    /// A flag.
    Bool(bool),
    /// A name.
    Text(String),
    /// Not measurable, and why.
    Missing(String),
}

impl std::fmt::Display for Measured {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Measured::Number(x) => write!(f, "{x:.6e}"),
            Measured::Bool(b) => write!(f, "{b}"),
            Measured::Text(s) => write!(f, "{s:?}"),
            Measured::Missing(why) => write!(f, "(none: {why})"),
        }
    }
}

/// A check and its verdict.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    /// The check's label ([`CheckSpec::label`]).
    pub check: String,
    /// What was measured.
    pub measured: Measured,
    /// The bound in words.
    pub bound: String,
    /// Passed.
    pub pass: bool,
    /// Why the bound is what it is (the check's `why`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub why: Option<String>,
}

/// What a check can read of a run folder, read once.
pub struct RunFolder {
    result: Result<serde_json::Value, String>,
    records: Result<RunRecords, String>,
    events_started: Result<f64, String>,
    misses: f64,
    fault: String,
}

impl RunFolder {
    /// Reads what the checks need of `dir` (missing files are remembered, not errors).
    pub fn read(dir: &Path) -> Self {
        let json = |name: &str| -> Result<serde_json::Value, String> {
            let p = dir.join(name);
            let t = std::fs::read_to_string(&p).map_err(|e| format!("{name}: {e}"))?;
            serde_json::from_str(&t).map_err(|e| format!("{name}: {e}"))
        };
        let events_started = std::fs::read_to_string(dir.join("events.csv"))
            .map(|t| t.lines().filter(|l| l.ends_with(",start")).count() as f64)
            .map_err(|e| format!("events.csv: {e}"));
        let misses = json("health.json")
            .ok()
            .and_then(|h| {
                h.as_object().map(|o| {
                    o.values()
                        .filter_map(|r| r.get("missed_deadlines").and_then(|m| m.as_f64()))
                        .sum::<f64>()
                })
            })
            .unwrap_or(0.0);
        let fault = json("fault.json")
            .ok()
            .and_then(|f| f.get("role").and_then(|r| r.as_str()).map(String::from))
            .unwrap_or_else(|| "none".into());
        Self {
            result: json("result.json"),
            records: RunRecords::load(dir, None).map_err(|e| format!("{e:#}")),
            events_started,
            misses,
            fault,
        }
    }

    fn result_f64(&self, key: &str) -> Result<f64, String> {
        let r = self.result.as_ref().map_err(Clone::clone)?;
        r.get(key)
            .and_then(|v| v.as_f64())
            .ok_or_else(|| format!("result.json has no number {key}"))
    }

    fn result_max(&self, key: &str) -> Result<f64, String> {
        let r = self.result.as_ref().map_err(Clone::clone)?;
        r.get(key)
            .and_then(|v| v.as_array())
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_f64())
                    .fold(0.0, |m: f64, x| m.max(x.abs()))
            })
            .ok_or_else(|| format!("result.json has no array {key}"))
    }

    /// The value of `c`'s quantity in this run.
    pub fn measure(&self, c: &CheckSpec) -> Measured {
        let num = |r: Result<f64, String>| match r {
            Ok(x) => Measured::Number(x),
            Err(e) => Measured::Missing(e),
        };
        match c.what.as_str() {
            "final_dr_km" => num(self.result_f64("dr_km")),
            "final_dphi_deg" => num(self.result_f64("dphi_deg")),
            "final_dv_r_m_s" => num(self.result_f64("dvr_m_s")),
            "final_dv_t_m_s" => num(self.result_f64("dvt_m_s")),
            "final_dv_n_m_s" => num(self.result_f64("dvn_m_s")),
            "tf_days" => num(self.result_f64("tf_days")),
            "guidance_intervals" => num(self.result_f64("guidance_intervals")),
            "mass_final_kg" => num(self.result_f64("mass_final_kg")),
            "ticks" => num(self.result_f64("ticks")),
            "reached_tau1" => match self
                .result
                .as_ref()
                .map(|r| r.get("reached_tau1").and_then(|b| b.as_bool()))
            {
                Ok(Some(b)) => Measured::Bool(b),
                Ok(None) => Measured::Missing("result.json has no reached_tau1".into()),
                Err(e) => Measured::Missing(e.clone()),
            },
            "max_torque_nm" => num(self.result_max("max_torque_nm")),
            "max_wheel_momentum_nms" => num(self.result_max("max_wheel_momentum_nms")),
            "max_pointing_err_deg" => match c.after_s {
                None => num(self.result_f64("max_pointing_err_deg_after_1h")),
                Some(after) => num(self.records.as_ref().map_err(Clone::clone).and_then(|r| {
                    let after_d = after / frames::consts::DAY_S;
                    let m = r
                        .t_days
                        .iter()
                        .zip(&r.pointing_err_rad)
                        .filter(|(t, _)| **t >= after_d)
                        .map(|(_, e)| e.to_degrees())
                        .fold(f64::NAN, f64::max);
                    if m.is_nan() {
                        Err(format!("no recorded row at t >= {after} s"))
                    } else {
                        Ok(m)
                    }
                })),
            },
            "max_nav_err_m" => num(self.records.as_ref().map_err(Clone::clone).and_then(|r| {
                if r.nav_err_m.is_empty() {
                    return Err("records.csv has no column nav_err_m".into());
                }
                Ok(r.nav_err_m.iter().fold(0.0, |m: f64, x| m.max(*x)))
            })),
            "events_started" => num(self.events_started.clone()),
            "deadline_misses" => Measured::Number(self.misses),
            "fault" => Measured::Text(self.fault.clone()),
            q => num(self.at_time(q, c.at_days.unwrap_or(0.0))),
        }
    }

    /// A recorded quantity at the first row with t ≥ `days`.
    fn at_time(&self, q: &str, days: f64) -> Result<f64, String> {
        let r = self.records.as_ref().map_err(Clone::clone)?;
        let i = r
            .t_days
            .iter()
            .position(|t| *t >= days)
            .ok_or_else(|| format!("no recorded row at t >= {days} d"))?;
        Ok(match q {
            "r_km" => r.r_m[i] / 1e3,
            "altitude_km" => r.r_m[i] / 1e3 - roles::events::EARTH_RADIUS_KM,
            "mass_kg" => r.mass_kg[i],
            "v_r_m_s" => r.vr_m_s[i],
            "v_t_m_s" => r.vt_m_s[i],
            "v_n_m_s" => r.vn_m_s[i],
            "phi_deg" => r.phi_rad[i].to_degrees(),
            "pointing_err_deg" => r.pointing_err_rad[i].to_degrees(),
            other => return Err(format!("unknown quantity {other}")),
        })
    }

    /// The verdict of `c` on this run.
    pub fn judge(&self, c: &CheckSpec) -> Verdict {
        let measured = self.measure(c);
        let pass = match (&measured, &c.equals) {
            (Measured::Number(x), None) => {
                c.max_abs.is_none_or(|m| x.abs() <= m)
                    && c.min.is_none_or(|lo| *x >= lo)
                    && c.max.is_none_or(|hi| *x <= hi)
            }
            (Measured::Number(x), Some(Expected::Number(e))) => x == e,
            (Measured::Bool(b), Some(Expected::Bool(e))) => b == e,
            (Measured::Text(s), Some(Expected::Text(e))) => s == e,
            _ => false,
        };
        Verdict {
            check: c.label(),
            measured,
            bound: c.bound(),
            pass,
            why: c.why.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str, result: &str, records: &str, fault: Option<&str>) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("rig-verdict-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("result.json"), result).unwrap();
        std::fs::write(d.join("records.csv"), records).unwrap();
        std::fs::write(d.join("events.csv"), "tick,t_s,index,action,params,outcome\n3,3,0,thrust_outage,,start\n9,9,0,thrust_outage,,end\n").unwrap();
        if let Some(f) = fault {
            std::fs::write(d.join("fault.json"), f).unwrap();
        }
        d
    }

    /// A `records.csv` in the rig's own format (`roles::record::RECORDS_HEADER`) with the
    /// rows (t_s, r_m, pointing_err_rad) and every other column 0.
    fn records(rows: &[(f64, f64, f64)]) -> String {
        let header = roles::record::RECORDS_HEADER;
        let cols: Vec<&str> = header.split(',').collect();
        let mut s = format!("{header}\n");
        for (t, r, e) in rows {
            let v: Vec<String> = cols
                .iter()
                .map(|c| match *c {
                    "t_s" => t.to_string(),
                    "r_m" => r.to_string(),
                    "pointing_err_rad" => e.to_string(),
                    _ => "0".to_string(),
                })
                .collect();
            s.push_str(&v.join(","));
            s.push('\n');
        }
        s
    }

    fn check(what: &str) -> CheckSpec {
        CheckSpec {
            what: what.into(),
            ..CheckSpec::default()
        }
    }

    #[test]
    fn bounds_pass_and_fail_on_the_measured_value() {
        let d = folder(
            "bounds",
            r#"{"dr_km": -0.02, "tf_days": 50.36, "reached_tau1": true, "max_torque_nm": [0.1, -0.4, 0.2]}"#,
            &records(&[
                (0.0, 7e6, 0.5),
                (86_400.0, 8e6, 0.01),
                (172_800.0, 9e6, 0.02),
            ]),
            None,
        );
        let f = RunFolder::read(&d);
        let mut c = check("final_dr_km");
        c.max_abs = Some(0.05);
        assert!(f.judge(&c).pass);
        c.max_abs = Some(0.01);
        let v = f.judge(&c);
        assert!(!v.pass);
        assert_eq!(v.measured, Measured::Number(-0.02));
        let mut c = check("tf_days");
        (c.min, c.max) = (Some(50.3), Some(50.4));
        assert!(f.judge(&c).pass);
        c.max = Some(50.35);
        assert!(!f.judge(&c).pass);
        let mut c = check("reached_tau1");
        c.equals = Some(Expected::Bool(true));
        assert!(f.judge(&c).pass);
        let mut c = check("max_torque_nm");
        c.max = Some(0.4);
        assert_eq!(f.judge(&c).measured, Measured::Number(0.4));
        // At a time: the first row at or after 1 d.
        let mut c = check("r_km");
        c.at_days = Some(1.0);
        c.min = Some(8000.0);
        assert_eq!(f.judge(&c).measured, Measured::Number(8000.0));
        // The pointing error after 1 d ignores the first row's 0.5 rad.
        let mut c = check("max_pointing_err_deg");
        c.after_s = Some(86_400.0);
        c.max = Some(1.2);
        assert!(f.judge(&c).pass, "{:?}", f.judge(&c));
        let mut c = check("events_started");
        c.equals = Some(Expected::Number(1.0));
        assert!(f.judge(&c).pass);
        let mut c = check("fault");
        c.equals = Some(Expected::Text("none".into()));
        assert!(f.judge(&c).pass);
    }

    #[test]
    fn a_faulted_run_is_judged_by_its_fault_and_fails_what_it_could_not_measure() {
        let d = folder(
            "fault",
            "",
            "t_s\n",
            Some(r#"{"role": "attitude", "kind": "died"}"#),
        );
        std::fs::remove_file(d.join("result.json")).unwrap();
        let f = RunFolder::read(&d);
        let mut c = check("fault");
        c.equals = Some(Expected::Text("attitude".into()));
        assert!(f.judge(&c).pass);
        let mut c = check("final_dr_km");
        c.max_abs = Some(1e9);
        let v = f.judge(&c);
        assert!(!v.pass);
        assert!(matches!(v.measured, Measured::Missing(_)), "{v:?}");
    }

    #[test]
    fn bad_checks_are_refused_naming_the_key_and_the_value() {
        let cases: [(CheckSpec, &str); 6] = [
            (
                check("final_speed"),
                "what = \"final_speed\": unknown quantity",
            ),
            (check("final_dr_km"), "no bound"),
            (
                CheckSpec {
                    max_abs: Some(f64::NAN),
                    ..check("final_dr_km")
                },
                "max_abs = NaN: must be a finite number",
            ),
            (
                CheckSpec {
                    min: Some(2.0),
                    max: Some(1.0),
                    ..check("tf_days")
                },
                "min = 2: above max = 1",
            ),
            (
                CheckSpec {
                    equals: Some(Expected::Text("pilot".into())),
                    ..check("fault")
                },
                "equals = \"pilot\": a role",
            ),
            (
                CheckSpec {
                    max: Some(1.0),
                    ..check("r_km")
                },
                "r_km needs at_days",
            ),
        ];
        for (c, want) in cases {
            let e = c.validate().unwrap_err();
            assert!(e.starts_with(want), "{e}\nwant: {want}");
        }
    }
}
