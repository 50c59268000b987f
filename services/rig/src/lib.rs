//! The rig's library: scenarios, the in-process closed loop, run folders and the
//! commands behind the `rig` binary (`nominal`, `check-neighboring`, `run`).
#![deny(missing_docs)]

pub mod bench_ipc;
pub mod bench_link;
pub mod closed_loop;
pub mod domain;
pub mod latency;
pub mod live;
pub mod mc;
pub mod neighboring;
pub mod nominal;
pub mod options;
pub mod plots;
pub mod procs;
pub mod report;
pub mod run;
pub mod scenario;
pub mod serial_rig;
pub mod soak;
pub mod suite;
pub mod top;
pub mod verdict;

/// An error that is the user's input (exit status 2), as opposed to a failure (1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// Loads the scenario named on the command line, or the defaults.
pub fn load_scenario(path: Option<&std::path::Path>) -> anyhow::Result<scenario::Scenario> {
    match path {
        Some(p) => Ok(scenario::Scenario::load(p)?),
        None => Ok(scenario::Scenario::default()),
    }
}
