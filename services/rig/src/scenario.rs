//! Scenario files: TOML, unknown keys rejected, every default the paper's value.
//!
//! ```toml
//! [mission]            # guidance::mission::MissionParams (SI units in the key names)
//! r_geo_m = 42164169.6
//! [tables]             # guidance::tables::TableOptions
//! nodes_per_rev = 128
//! ```

use std::path::{Path, PathBuf};

use attitude::AttitudeConfig;
use guidance::mission::MissionParams;
use guidance::online::OnlineConfig;
use guidance::tables::TableOptions;
use plant::PlantConfig;
use serde::{Deserialize, Serialize};
use wheels::WheelsConfig;

/// A scenario as resolved (file values over defaults).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Mission parameters of the nominal transfer.
    pub mission: MissionParams,
    /// Settings of the offline guidance tables.
    pub tables: TableOptions,
    /// Online VTD-NOG: sampling, on/off.
    pub guidance: OnlineConfig,
    /// Truth model (perturbations, thrust fluctuations, inertia, integrator).
    pub plant: PlantConfig,
    /// PD-RM attitude controller.
    pub attitude: AttitudeConfig,
    /// Reaction-wheel model.
    pub wheels: WheelsConfig,
    /// Initial conditions and their errors.
    pub initial: InitialConfig,
    /// Run settings.
    pub run: RunConfig,
    /// Monte Carlo dispersions (used by `rig mc`; zero = none).
    pub dispersions: DispersionConfig,
    /// Real-time mode settings (`[run] mode = "realtime"`): budgets, monitors, interval
    /// log, and per role (`[realtime.plant]`, ...) SCHED_FIFO priority, CPU affinity,
    /// mlockall. See `node::realtime::RealtimeConfig` for every default.
    pub realtime: node::realtime::RealtimeConfig,
}

/// How `rig run` paces the four processes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunModeConfig {
    /// Deterministic, as fast as possible, bit-identical to the in-process loop (default).
    #[default]
    Lockstep,
    /// Paced against the wall clock at `control_period_s / time_scale`; late inputs are
    /// held (zero-order hold) and counted (processes only; `--inprocess` ignores it).
    Realtime,
}

/// \[s\] shortest wall period of a real-time tick the rig accepts (10 kHz).
pub const REALTIME_PERIOD_MIN_S: f64 = 1e-4;

/// Monte Carlo dispersions, all Gaussian with zero mean (paper, MC row of Table 1). Run i of
/// a campaign draws from a generator seeded by (`seed`, i). All zero by default (no
/// dispersion); `scenarios/mc.toml` sets the paper's values.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DispersionConfig {
    /// Number of runs of the campaign (paper: 100).
    pub runs: u32,
    /// Campaign seed.
    pub seed: u64,
    /// [m] σ of the initial radius (paper: 10 km).
    pub r0_sigma_m: f64,
    /// [deg] σ of the initial latitude (paper: 0.085°).
    pub phi0_sigma_deg: f64,
    /// [m/s] σ of the initial velocity error magnitude, direction uniform on the sphere
    /// (paper: 30 m/s).
    pub v0_sigma_m_s: f64,
    /// [deg] σ of each initial 3-2-1 Euler angle (paper: 10°).
    pub euler_sigma_deg: f64,
    /// [deg/s] σ of each initial body rate (paper: 10°/s).
    pub omega_sigma_deg_s: f64,
    /// [-] σ of each thrust fluctuation coefficient ã_k, eq. 54 (paper: 0.01).
    pub thrust_coeff_sigma: f64,
}

/// Initial conditions: the nominal LEO state (eq. 8) plus deterministic errors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialConfig {
    /// [deg] initial absolute longitude ξ_i (paper GP case: 0).
    pub xi0_deg: f64,
    /// [m] error of the initial radius.
    pub dr0_m: f64,
    /// [deg] initial latitude φ0 (error; nominal 0).
    pub dphi0_deg: f64,
    /// [m/s] velocity error in the local frame (r̂, t̂, n̂).
    pub dv0_rtn_m_s: [f64; 3],
    /// [deg] initial attitude error, 3-2-1 Euler angles (ψ about z, θ about y, φ about x) of
    /// the body frame relative to the commanded attitude at t = 0.
    pub euler_321_deg: [f64; 3],
    /// [deg/s] initial body rates.
    pub omega0_deg_s: [f64; 3],
}

/// Run settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// [s] control period: plant tick, attitude and wheel rate (paper: 1 s).
    pub control_period_s: f64,
    /// [s] simulation time between two recorded rows of `records.csv`.
    pub record_every_s: f64,
    /// [d] safety stop if τ = 1 is not reached by then.
    pub max_duration_days: f64,
    /// [d] stop early at this simulation time (a shortened run for tests); 0 = fly to τ = 1.
    pub stop_after_days: f64,
    /// [-] write `checkpoint.bin` at the first guidance sampling time with τ_k ≥ this
    /// (e.g. 0.995, the start of the final approach); 0 = none.
    pub checkpoint_at_tau: f64,
    /// `"lockstep"` (default) or `"realtime"`.
    pub mode: RunModeConfig,
    /// [-] simulation seconds per wall second in real-time mode (default 1: 1×); the
    /// plant ticks every `control_period_s / time_scale` of wall time.
    pub time_scale: f64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            control_period_s: 1.0,
            record_every_s: 600.0,
            max_duration_days: 60.0,
            stop_after_days: 0.0,
            checkpoint_at_tau: 0.0,
            mode: RunModeConfig::Lockstep,
            time_scale: 1.0,
        }
    }
}

/// A scenario file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("scenario {path}: {err}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        err: std::io::Error,
    },
    /// TOML syntax, unknown key or wrong type (the message names the key and the line).
    #[error("scenario {path}: {message}")]
    Parse {
        /// File.
        path: PathBuf,
        /// Parser message, flattened to one line.
        message: String,
    },
    /// A value out of range.
    #[error("scenario {path}: [{section}] {message}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// Table of the offending key.
        section: &'static str,
        /// What is wrong (names the key and the value).
        message: String,
    },
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|err| ScenarioError::Io {
            path: path.to_path_buf(),
            err,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates scenario text; `path` names the source in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: path.to_path_buf(),
            message: one_line(&e.to_string()),
        })?;
        s.validate(path)?;
        Ok(s)
    }

    fn validate(&self, path: &Path) -> Result<(), ScenarioError> {
        let invalid = |section, message: String| ScenarioError::Invalid {
            path: path.to_path_buf(),
            section,
            message,
        };
        self.mission
            .validate()
            .map_err(|e| invalid("mission", e.to_string()))?;
        let t = &self.tables;
        if !(16..=4096).contains(&t.nodes_per_rev) {
            return Err(invalid(
                "tables",
                format!("`nodes_per_rev` = {} must be in 16..=4096", t.nodes_per_rev),
            ));
        }
        if !(t.tau_sw > 0.5 && t.tau_sw < 1.0) {
            return Err(invalid(
                "tables",
                format!("`tau_sw` = {} must be in (0.5, 1)", t.tau_sw),
            ));
        }
        for (key, v) in [("nominal_tol", t.nominal_tol), ("sweep_rtol", t.sweep_rtol)] {
            if !(v > 1e-15 && v < 1e-6) {
                return Err(invalid(
                    "tables",
                    format!("`{key}` = {v} must be in (1e-15, 1e-6)"),
                ));
            }
        }
        let r = &self.run;
        if !(r.time_scale > 0.0 && r.time_scale <= ipc_types::limits::TIME_SCALE_MAX) {
            return Err(invalid(
                "run",
                format!(
                    "`time_scale` = {} must be in (0, {}]",
                    r.time_scale,
                    ipc_types::limits::TIME_SCALE_MAX
                ),
            ));
        }
        if r.mode == RunModeConfig::Realtime {
            let wall = r.control_period_s / r.time_scale;
            if wall.is_nan() || wall < REALTIME_PERIOD_MIN_S {
                return Err(invalid(
                    "run",
                    format!(
                        "`time_scale` = {} gives a wall period of {wall} s (control_period_s {} / time_scale); the real-time mode needs at least {REALTIME_PERIOD_MIN_S} s",
                        r.time_scale, r.control_period_s
                    ),
                ));
            }
        }
        self.realtime
            .validate()
            .map_err(|m| invalid("realtime", m))?;
        Ok(())
    }
}

/// Collapses a multi-line parser message (toml prints a source excerpt) into one line.
fn one_line(s: &str) -> String {
    s.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('|'))
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_the_papers_defaults() {
        let s = Scenario::parse("", Path::new("x.toml")).unwrap();
        assert_eq!(s, Scenario::default());
        assert_eq!(s.mission.n0_m_s2, 1e-4 * 9.8);
        assert_eq!(s.mission.c_m_s, 30e3);
    }

    #[test]
    fn unknown_key_is_rejected_with_file_and_key_named() {
        let e = Scenario::parse("[mission]\nr_geo_km = 42164.0\n", Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains("r_geo_km"), "{e}");
        assert!(!e.contains('\n'), "one line: {e}");
    }

    #[test]
    fn out_of_range_value_is_rejected_with_key_and_value() {
        let e = Scenario::parse("[mission]\nn0_m_s2 = -1.0\n", Path::new("neg.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("neg.toml") && e.contains("n0_m_s2") && e.contains("-1"),
            "{e}"
        );
        let e = Scenario::parse("[tables]\ntau_sw = 1.5\n", Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("tau_sw") && e.contains("1.5"), "{e}");
    }

    #[test]
    fn realtime_keys_are_checked_and_errors_name_file_key_and_value() {
        let ok = Scenario::parse(
            "[run]\nmode = \"realtime\"\ntime_scale = 100.0\n[realtime.plant]\nsched_fifo_priority = 80\ncpu_affinity = [1]\n",
            Path::new("rt.toml"),
        )
        .unwrap();
        assert_eq!(ok.run.mode, RunModeConfig::Realtime);
        assert_eq!(ok.run.time_scale, 100.0);
        assert_eq!(ok.realtime.plant.sched_fifo_priority, Some(80));
        assert_eq!(Scenario::default().run.mode, RunModeConfig::Lockstep);
        for (text, words) in [
            ("[run]\nmode = \"fast\"\n", &["rt.toml", "mode", "fast"][..]),
            (
                "[run]\ntime_scale = -2.0\n",
                &["rt.toml", "time_scale", "-2"],
            ),
            (
                "[run]\nmode = \"realtime\"\ntime_scale = 1e5\n",
                &["rt.toml", "time_scale", "100000", "wall period"],
            ),
            (
                "[realtime]\ne2e_budget_fraction = 2.0\n",
                &["rt.toml", "[realtime]", "e2e_budget_fraction", "2"],
            ),
            (
                "[realtime.attitude]\nsched_fifo_priority = 0\n",
                &["rt.toml", "realtime.attitude", "sched_fifo_priority", "0"],
            ),
            (
                "[realtime.wheels]\ncpu_affinity = []\n",
                &["rt.toml", "realtime.wheels", "cpu_affinity"],
            ),
            (
                "[realtime.plant]\nsched_fifo = 3\n",
                &["rt.toml", "sched_fifo"],
            ),
        ] {
            let e = Scenario::parse(text, Path::new("rt.toml"))
                .unwrap_err()
                .to_string();
            for w in words {
                assert!(e.contains(w), "`{w}` not in: {e}");
            }
            assert!(!e.contains('\n'), "one line: {e}");
        }
    }

    #[test]
    fn every_shipped_scenario_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == "toml") {
                Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 1, "no scenario found in {}", dir.display());
    }
}
