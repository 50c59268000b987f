//! `wheels`: the reaction-wheel process of the rig: [`roles::wheels::WheelsRole`] run by
//! the node runtime ([`node::runtime::serve`]), started by `rig run` or by hand for
//! `rig run --external wheels` with the command line the rig prints.
//!
//! Backend (`[wheels] backend` of the scenario): `emulator` steps the model named by `model`
//! in this process (bit-identical to the in-process run); `serial` drives real wheels
//! through [`wheels::driver::SerialWheels`] on `--device PATH` at `--baud N`. Either way the
//! model is wrapped in [`roles::wheels::FaultLog`] (fault transitions named;
//! `wheels-serial.json` written on every exit).

use std::path::PathBuf;

use node::{NodeArgs, NodeError, RoleFile};
use roles::wheels::{FaultLog, WheelsRole, SERIAL_STATS_FILE};
use wheels::driver::SerialWheels;
use wheels::{WheelBackend, WheelModel, Wheels, WheelsConfig, WheelsSnapshot};

/// The serial backend's options.
#[derive(clap::Args, Debug)]
struct Bus {
    /// Serial device of the wheels (`backend = "serial"` only), e.g. `/dev/ttyUSB0`.
    #[arg(long)]
    device: Option<PathBuf>,
    /// Line speed of `--device`, in baud.
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
}

fn model_err(e: impl std::fmt::Display) -> NodeError {
    NodeError::Model(e.to_string())
}

/// The wheels of the role file: the emulator (restored in a segment) or the serial driver.
fn model_of(bus: &Bus, args: &NodeArgs, file: &RoleFile) -> Result<Box<dyn WheelModel>, NodeError> {
    let cfg: WheelsConfig = file.section("wheels")?;
    cfg.validate().map_err(model_err)?;
    let snap = node::segment::part::<WheelsSnapshot>(file, "wheels")?;
    let bad = |message: &str| NodeError::Config {
        path: args.config.clone(),
        message: message.into(),
    };
    match (cfg.backend, snap) {
        (WheelBackend::Emulator, Some(s)) => {
            Ok(Box::new(Wheels::restore(&cfg, &s).map_err(model_err)?))
        }
        (WheelBackend::Emulator, None) => Ok(Box::new(Wheels::new(&cfg).map_err(model_err)?)),
        (WheelBackend::Serial, Some(_)) => Err(bad("[segment.wheels]: a segment restores the emulated wheels only (backend = \"emulator\")")),
        (WheelBackend::Serial, None) => {
            let dev = bus.device.as_ref().ok_or_else(|| bad("[wheels] backend = \"serial\" needs --device PATH (and --baud N): start this process with `rig run --external wheels` and add them"))?;
            let w = SerialWheels::open(dev, bus.baud, cfg.serial)
                .map_err(|e| NodeError::Model(format!("{}: {e}", dev.display())))?;
            Ok(Box::new(w))
        }
    }
}

fn main() -> std::process::ExitCode {
    node::runtime::main(
        "Reaction-wheel process of the HIL rig",
        |t: &mut ipc_types::WheelTelemetry| t.torque_b_nm[0] = f64::NAN,
        |bus: &Bus, args, file, run| {
            let model = model_of(bus, args, file)?;
            let logged = FaultLog::new(model, run.run_dir.join(SERIAL_STATS_FILE));
            Ok(WheelsRole::new(logged, roles::sections::timeline_of(file)?))
        },
    )
}
