//! `guidance`: the VTD-NOG process of the rig: [`roles::guidance::GuidanceRole`] (paper
//! eqs. 23–31; `guidance.csv`) run by the node runtime ([`node::runtime::serve`]), which
//! reads the plant states only near the sampling times. See `docs/architecture.md`, "Role
//! runtime".

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use node::hooks::{HookArgs, Hooked};
use node::NodeArgs;
use roles::guidance::{cache_dir, GuidanceRole};

#[derive(Parser, Debug)]
#[command(name = "guidance", about = "VTD-NOG guidance process of the HIL rig")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    #[command(flatten)]
    hooks: HookArgs,
    /// Folder of the guidance-table cache (default: $HIL_RIG_CACHE or ./cache); the tables
    /// are computed there when missing.
    #[arg(long)]
    cache_dir: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let cache = cache_dir(cli.cache_dir.as_deref());
    node::runtime::serve(&cli.node, |file, run| {
        let role = GuidanceRole::from_role_file(file, run, &cache)?;
        Ok(Hooked::new(role, cli.hooks.clone(), |c| c.tf_s = f64::NAN))
    })
}
