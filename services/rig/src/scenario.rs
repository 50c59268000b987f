//! Scenario files: TOML, unknown keys rejected, every default the paper's value.
//!
//! ```toml
//! [mission]            # guidance::mission::MissionParams (SI units in the key names)
//! r_geo_m = 42164169.6
//! [tables]             # guidance::tables::TableOptions
//! nodes_per_rev = 128
//! ```

use std::path::{Path, PathBuf};

use guidance::mission::MissionParams;
use guidance::tables::TableOptions;
use serde::{Deserialize, Serialize};

/// A scenario as resolved (file values over defaults).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Mission parameters of the nominal transfer.
    pub mission: MissionParams,
    /// Settings of the offline guidance tables.
    pub tables: TableOptions,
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
