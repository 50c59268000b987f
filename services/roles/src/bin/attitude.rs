//! `attitude`: the PD-RM attitude-controller process of the rig:
//! [`roles::attitude::AttitudeRole`] (paper eqs. 35–37, 41–42) run by the node runtime
//! ([`node::runtime::serve`]). See `docs/architecture.md`, "Role runtime".

use std::process::ExitCode;

use clap::Parser;
use node::hooks::{HookArgs, Hooked};
use node::NodeArgs;
use roles::attitude::AttitudeRole;

#[derive(Parser, Debug)]
#[command(
    name = "attitude",
    about = "PD-RM attitude-controller process of the HIL rig"
)]
struct Cli {
    #[command(flatten)]
    node: NodeArgs,
    #[command(flatten)]
    hooks: HookArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    node::runtime::serve(&cli.node, |file, _run| {
        let role = AttitudeRole::from_role_file(file)?;
        Ok(Hooked::new(role, cli.hooks.clone(), |q| {
            q.torque_b_nm[0] = f64::NAN
        }))
    })
}
