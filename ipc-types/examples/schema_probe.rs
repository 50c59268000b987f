//! Opens `hil/plant/state` (pub-sub + event) on a rig prefix with this build's schema, prints
//! the schema, and holds the service for a while, or reports the refusal and exits with 2.
//!
//! Used to show the cross-build refusal end to end: build it once with
//! `--features alt-schema`, once without, and run one while the other holds the service:
//!
//! ```text
//! cargo run -p ipc-types --example schema_probe --features alt-schema -- PREFIX 5 &
//! cargo run -p ipc-types --example schema_probe -- PREFIX 0     # refused, both hashes named
//! ```
//!
//! Arguments: `PREFIX` (rig prefix), `HOLD_S` (seconds to keep the service open).

use std::process::ExitCode;
use std::time::Duration;

fn main() -> ExitCode {
    init_tracing();
    let mut args = std::env::args().skip(1);
    let prefix = args.next().unwrap_or_else(|| "probe_".to_string());
    let hold_s: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    println!("schema of this build: {}", ipc_types::SCHEMA_ATTRIBUTE);
    let result = ipc_types::rig_config(&prefix)
        .map_err(|e| e.to_string())
        .and_then(|cfg| ipc_types::create_node(&cfg, "hil-probe").map_err(|e| e.to_string()))
        .and_then(|node| {
            ipc_types::open_plant_state(&node)
                .map(|ch| (node, ch))
                .map_err(|e| e.to_string())
        });
    match result {
        Ok(_held) => {
            println!("opened hil/plant/state on prefix {prefix:?}; holding {hold_s} s");
            std::thread::sleep(Duration::from_secs(hold_s));
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("refused: {e}");
            ExitCode::from(2)
        }
    }
}

/// Diagnostics go to stderr through `tracing`, filtered by `RUST_LOG` (default `info`).
fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .without_time()
        .init();
}
