//! `guidance`: the VTD-NOG process of the rig: [`roles::guidance::GuidanceRole`] (paper
//! eqs. 23–31; `guidance.csv`) run by the node runtime, which reads the plant states only
//! near the sampling times. See `docs/architecture.md`, "Role runtime".

use std::path::PathBuf;

use roles::guidance::{cache_dir, GuidanceRole};

/// The guidance's own option.
#[derive(clap::Args, Debug)]
struct Tables {
    /// Folder of the guidance-table cache (default: $HIL_RIG_CACHE or ./cache); the tables
    /// are computed there when missing.
    #[arg(long)]
    cache_dir: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    node::runtime::main(
        "VTD-NOG guidance process of the HIL rig",
        |c: &mut ipc_types::GuidanceCommand| c.tf_s = f64::NAN,
        |t: &Tables, _, file, run| {
            GuidanceRole::from_role_file(file, run, &cache_dir(t.cache_dir.as_deref()))
        },
    )
}
