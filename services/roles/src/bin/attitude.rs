//! `attitude`: the PD-RM attitude-controller process of the rig:
//! [`roles::attitude::AttitudeRole`] (paper eqs. 35–37, 41–42) run by the node runtime.
//! See `docs/architecture.md`, "Role runtime".

fn main() -> std::process::ExitCode {
    node::runtime::main(
        "PD-RM attitude-controller process of the HIL rig",
        |q: &mut ipc_types::TorqueCommand| q.torque_b_nm[0] = f64::NAN,
        |_: &node::runtime::NoArgs, _, file, run| {
            roles::attitude::AttitudeRole::from_role_file(file, run)
        },
    )
}
