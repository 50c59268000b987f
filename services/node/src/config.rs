//! The role file: one TOML file, written by `rig run` into the run folder, that holds the
//! resolved configuration of every role (`[run]`, `[plant]`, `[guidance]`, `[attitude]`,
//! `[wheels]`). Each process reads the `[run]` section ([`RunSection`]) and its own section
//! with its model library's serde types, so every process starts from exactly the values the
//! in-process loop would use (TOML carries `f64` exactly: shortest round-trip formatting,
//! correctly rounded parsing; `rig`'s tests check the round trip bit for bit).
//!
//! The file's FNV-1a hash travels in `RunControl::scenario_hash`; a process that loaded
//! another file refuses the Start.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::NodeError;

/// Name of the role file inside the run folder.
pub const ROLE_FILE_NAME: &str = "roles.toml";

/// The `[run]` section: what every role needs to know about the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// \[s\] control period Δt: tick `k` is at `t_k = k·Δt` (scenario `run.control_period_s`).
    pub control_period_s: f64,
    /// \[s\] the run ends before the first tick with `t_k ≥ stop_t_s` (scenario
    /// `run.stop_after_days`, capped by `run.max_duration_days`), unless the cut-off ends it
    /// first.
    pub stop_t_s: f64,
    /// \[tick\] a row of `records.csv` every this many ticks (scenario `run.record_every_s`
    /// over Δt, rounded, at least 1).
    pub record_every_ticks: u64,
    /// \[m³/s²\] gravitational parameter μ of the mission (final errors).
    pub mu_m3_s2: f64,
    /// \[m\] GEO radius of the mission (final errors).
    pub r_geo_m: f64,
    /// Run folder (absolute): `records.csv` and `result.json` (plant), `guidance.csv`
    /// (guidance) are appended there.
    pub run_dir: PathBuf,
    /// How the lockstep waits for an input pass the time (scenario `run.wait`, `rig run
    /// --wait`); absent in a role file: the default strategy.
    #[serde(default)]
    pub wait: crate::wait::WaitStrategy,
    /// SCHED_FIFO priority of every lockstep process, resolved by the rig
    /// ([`crate::sched::lockstep_plan`]); 0 (absent): the default scheduler.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub lockstep_priority: u8,
}

fn is_zero(p: &u8) -> bool {
    *p == 0
}

/// A loaded role file: its path, its hash and its parsed table.
#[derive(Debug, Clone)]
pub struct RoleFile {
    path: PathBuf,
    hash: u64,
    table: toml::Table,
}

/// FNV-1a 64-bit hash of a role file's bytes (the value of `RunControl::scenario_hash`).
pub fn role_file_hash(bytes: &[u8]) -> u64 {
    ipc_types::schema::fnv1a64(ipc_types::schema::FNV_OFFSET_BASIS, bytes)
}

impl RoleFile {
    /// Reads and parses `path`.
    pub fn load(path: &Path) -> Result<Self, NodeError> {
        let bytes = std::fs::read(path).map_err(|source| NodeError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&bytes, path)
    }

    /// Parses role-file bytes; `path` names the source in errors.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Self, NodeError> {
        let text = std::str::from_utf8(bytes).map_err(|e| NodeError::Config {
            path: path.to_path_buf(),
            message: format!("not UTF-8: {e}"),
        })?;
        let table: toml::Table = toml::from_str(text).map_err(|e| NodeError::Config {
            path: path.to_path_buf(),
            message: one_line(&e.to_string()),
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            hash: role_file_hash(bytes),
            table,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// FNV-1a hash of the file's bytes.
    pub fn hash(&self) -> u64 {
        self.hash
    }

    /// Whether the file has a section `key`.
    pub fn has_section(&self, key: &str) -> bool {
        self.table.contains_key(key)
    }

    /// Section `key` deserialized as `T` (the section must exist).
    pub fn section<T: DeserializeOwned>(&self, key: &str) -> Result<T, NodeError> {
        let value = self.table.get(key).ok_or_else(|| NodeError::Config {
            path: self.path.clone(),
            message: format!("missing section [{key}]"),
        })?;
        value
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| NodeError::Config {
                path: self.path.clone(),
                message: format!("[{key}]: {}", one_line(&e.to_string())),
            })
    }

    /// The `[run]` section.
    pub fn run(&self) -> Result<RunSection, NodeError> {
        self.section("run")
    }

    /// The parsed table (for optional sections: `[realtime]`, `[segment]`).
    pub fn table(&self) -> &toml::Table {
        &self.table
    }

    /// The `[realtime]` section, present only in real-time runs.
    pub fn realtime(&self) -> Result<Option<crate::realtime::RealtimeSection>, NodeError> {
        if self.table.contains_key("realtime") {
            self.section("realtime").map(Some)
        } else {
            Ok(None)
        }
    }
}

/// Collapses a multi-line parser message into one line.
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

    fn run_section() -> RunSection {
        RunSection {
            control_period_s: 0.1,
            stop_t_s: 8640.000000000002,
            record_every_ticks: 600,
            mu_m3_s2: 398600.4e9,
            r_geo_m: 42164169.6,
            run_dir: PathBuf::from("/tmp/x"),
            wait: crate::wait::WaitStrategy::Backoff,
            lockstep_priority: 10,
        }
    }

    #[test]
    fn run_section_round_trips_bit_for_bit() {
        // Truth: the values written; f64 compared by bit pattern.
        let r = run_section();
        let mut doc = toml::Table::new();
        doc.insert("run".into(), toml::Value::try_from(&r).expect("serialize"));
        let text = toml::to_string(&doc).expect("text");
        let f = RoleFile::parse(text.as_bytes(), Path::new("roles.toml")).expect("parse");
        let back = f.run().expect("run section");
        assert_eq!(
            back.control_period_s.to_bits(),
            r.control_period_s.to_bits()
        );
        assert_eq!(back.stop_t_s.to_bits(), r.stop_t_s.to_bits());
        assert_eq!(back, r);
        assert_eq!(f.hash(), role_file_hash(text.as_bytes()));
    }

    #[test]
    fn missing_section_and_unknown_key_are_named() {
        let f = RoleFile::parse(b"[run]\ncontrol_period_s = 1.0\n", Path::new("r.toml"))
            .expect("parse");
        let e = f.section::<RunSection>("plant").unwrap_err().to_string();
        assert!(e.contains("r.toml") && e.contains("[plant]"), "{e}");
        let e = f.run().unwrap_err().to_string();
        assert!(e.contains("[run]") && e.contains("stop_t_s"), "{e}");
        let bad = "[run]\ncontrol_period_s = 1.0\nstop_t_s = 1.0\nrecord_every_ticks = 1\n\
                   mu_m3_s2 = 1.0\nr_geo_m = 1.0\nrun_dir = \"/x\"\nextra_s = 2.0\n";
        let f = RoleFile::parse(bad.as_bytes(), Path::new("r.toml")).expect("parse");
        let e = f.run().unwrap_err().to_string();
        assert!(e.contains("extra_s"), "{e}");
    }

    #[test]
    fn hash_is_fnv1a_of_the_bytes() {
        // FNV-1a 64 of the empty input is the offset basis; of "a" the published test vector
        // 0xaf63dc4c8601ec8c (Fowler/Noll/Vo reference values).
        assert_eq!(role_file_hash(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(role_file_hash(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
