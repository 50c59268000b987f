//! `plant`: the truth-model process of the rig: [`roles::plant::PlantRole`] (the tick
//! source: simulation time, the tick counter, `records.csv` and `result.json`) run by the
//! node runtime. See `docs/architecture.md`, "Role runtime".

use node::runtime::NoArgs;
use roles::plant::PlantRole;

fn main() -> std::process::ExitCode {
    node::runtime::main(
        "Truth-plant process of the HIL rig",
        |s: &mut ipc_types::PlantState| s.mass_kg = f64::NAN,
        |_: &NoArgs, _, file, run| PlantRole::from_role_file(file, run),
    )
}
