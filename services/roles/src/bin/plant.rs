//! `plant`: the truth-model process of the rig: [`roles::plant::PlantRole`] (the tick
//! source: simulation time, the tick counter, `records.csv` and `result.json`) run by the
//! node runtime ([`node::runtime::serve`]). See `docs/architecture.md`, "Role runtime".

use std::process::ExitCode;

use clap::Parser;
use node::hooks::{HookArgs, Hooked};
use node::NodeArgs;
use roles::plant::PlantRole;

#[derive(Parser, Debug)]
#[command(name = "plant", about = "Truth-plant process of the HIL rig")]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    #[command(flatten)]
    hooks: HookArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    node::runtime::serve(&cli.node, |file, run| {
        let role = PlantRole::from_role_file(file, run)?;
        Ok(Hooked::new(role, cli.hooks.clone(), |s| {
            s.mass_kg = f64::NAN
        }))
    })
}
