//! `hil-link`: the Zenoh link of a remote role (see the library's docs and README.md, "A
//! role on a target computer").

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use ipc_types::{Role, SCHEMA_ATTRIBUTE};
use link::zsession::Endpoint;
use node::NodeArgs;

#[derive(Parser)]
#[command(
    name = "hil-link",
    about = "Zenoh link of a remote role of the HIL rig"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Args, Clone)]
struct EndpointArgs {
    /// Listen on this endpoint (tcp/HOST:PORT, e.g. tcp/0.0.0.0:7447).
    #[arg(long)]
    listen: Option<String>,
    /// Connect to this endpoint (tcp/HOST:PORT), retried until the other side is there.
    #[arg(long)]
    connect: Option<String>,
}

impl EndpointArgs {
    fn endpoint(&self) -> Result<Endpoint, String> {
        Endpoint::from_flags(self.listen.as_deref(), self.connect.as_deref())
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Rig side (started by `rig run --remote ROLE`): stands in for ROLE in the rig's prefix.
    Bridge {
        /// The remote role (guidance or attitude).
        #[arg(long, value_parser = parse_role)]
        role: Role,
        #[command(flatten)]
        node: NodeArgs,
        #[command(flatten)]
        endpoint: EndpointArgs,
        /// Test only: the schema attribute to announce (another build's contract).
        #[arg(long, hide = true)]
        pretend_schema: Option<String>,
    },
    /// Target side: runs ROLE behind the link. Attitude in a lockstep run runs inside this
    /// process, stepped from the arrivals of its Zenoh keys; guidance, real time, and runs
    /// that kill or restart a role run the role's binary in an iceoryx2 prefix of its own.
    Serve {
        /// The role to run (guidance or attitude).
        #[arg(long, value_parser = parse_role)]
        role: Role,
        #[command(flatten)]
        endpoint: EndpointArgs,
        /// The role's folder (role file, fault line, reports); default
        /// ./hil-target/<role>-<run id>.
        #[arg(long)]
        work_dir: Option<PathBuf>,
        /// Guidance tables cache (guidance only; computed there when missing).
        #[arg(long, default_value = "cache")]
        cache_dir: PathBuf,
        /// CPU of the role's process (`none`: unpinned). With the role inside this process,
        /// the CPU of its main thread (heartbeats, deadlines); the role steps on Zenoh's
        /// receiving thread, which Zenoh places.
        #[arg(long, default_value = "none")]
        cpu: node::cli::Cpu,
        /// Seconds to wait for the rig side and its Start, in (0, 86400].
        #[arg(long, default_value_t = 120.0, value_parser = node::cli::parse_start_timeout_s)]
        start_timeout_s: f64,
        /// Folder of the role binaries (default: hil-link's own).
        #[arg(long)]
        bin_dir: Option<PathBuf>,
        /// Test only: the schema attribute to announce (another build's contract).
        #[arg(long, hide = true)]
        pretend_schema: Option<String>,
        /// Run the role's binary behind an iceoryx2 mirror of the rig's topics even where
        /// the role could run inside this process (attitude, lockstep).
        #[arg(long)]
        process: bool,
    },
    /// A plain Zenoh round trip of SIZE bytes against an echo process on 127.0.0.1.
    Ping {
        /// Payload size [B] (272: a plant state).
        #[arg(long, default_value_t = 272)]
        size: usize,
        /// Round trips.
        #[arg(long, default_value_t = 5000)]
        count: usize,
        /// One JSON object.
        #[arg(long)]
        json: bool,
    },
    /// A round trip of a plant state (272 B) through iceoryx2's own link tunnel
    /// (`iox2-link-tunnel-zenoh`), between two iceoryx2 domains on this host.
    TunnelPing {
        /// The tunnel's CLI (default: `iox2-link-tunnel-zenoh` on PATH or in ~/.cargo/bin;
        /// `cargo install iceoryx2-integrations-zenoh-link-tunnel-cli --version 0.10.0`).
        #[arg(long)]
        tunnel: Option<PathBuf>,
        /// Round trips.
        #[arg(long, default_value_t = 1000)]
        count: usize,
        /// [ms] the tunnels' polling period, in [1, 1000].
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1000))]
        poll_ms: u64,
        /// One JSON object.
        #[arg(long)]
        json: bool,
    },
    /// The echo of `tunnel-ping` (started by it, in the other domain).
    #[command(hide = true)]
    TunnelEcho {
        /// iceoryx2 prefix of the echo's domain.
        #[arg(long)]
        prefix: String,
        /// Seconds to live.
        #[arg(long, default_value_t = 60.0)]
        for_s: f64,
    },
    /// The echo of `ping` (started by it).
    #[command(hide = true)]
    Echo {
        #[command(flatten)]
        endpoint: EndpointArgs,
        /// Seconds to live.
        #[arg(long, default_value_t = 60.0)]
        for_s: f64,
    },
}

fn parse_role(s: &str) -> Result<Role, String> {
    link::keys::REMOTE_ROLES
        .iter()
        .copied()
        .find(|r| r.slug() == s)
        .ok_or_else(|| {
            format!("`{s}` is not a role this build can put on a target (guidance, attitude)")
        })
}

/// Prints a round trip's figures (one JSON object with `json`) and gives the exit code; an
/// error is one line `hil-link <cmd>: ...`.
fn report_ping(cmd: &str, what: &str, r: Result<link::ping::PingResult, String>, json: bool) -> u8 {
    match r {
        Ok(r) if json => {
            println!("{}", serde_json::to_string(&r).unwrap_or_default());
            node::exit::OK
        }
        Ok(r) => {
            println!(
                "{what}, {} B, {} trips: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
                r.size, r.count, r.rtt_us.p50, r.rtt_us.p99, r.rtt_us.max
            );
            node::exit::OK
        }
        Err(e) => {
            tracing::error!("hil-link {cmd}: {e}");
            node::exit::FAILURE
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    node::log::init("hil-link", None);
    // iceoryx2's warnings about events it cannot deliver while a run stops (IOX2_LOG_LEVEL
    // overrides), as for the rig.
    node::log::set_iceoryx2_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let usage = |e: String| {
        tracing::error!("hil-link: {e}");
        ExitCode::from(node::exit::USAGE)
    };
    let code = match cli.cmd {
        Cmd::Bridge {
            role,
            node,
            endpoint,
            pretend_schema,
        } => {
            let endpoint = match endpoint.endpoint() {
                Ok(e) => e,
                Err(e) => return usage(e),
            };
            link::bridge::run(&link::bridge::BridgeArgs {
                role,
                node,
                endpoint,
                schema: pretend_schema.unwrap_or_else(|| SCHEMA_ATTRIBUTE.to_string()),
            })
        }
        Cmd::Serve {
            role,
            endpoint,
            work_dir,
            cache_dir,
            cpu,
            start_timeout_s,
            bin_dir,
            pretend_schema,
            process,
        } => {
            let endpoint = match endpoint.endpoint() {
                Ok(e) => e,
                Err(e) => return usage(e),
            };
            link::serve::run(&link::serve::ServeArgs {
                role,
                endpoint,
                work_dir,
                cache_dir,
                cpu,
                start_timeout_s,
                bin_dir,
                schema: pretend_schema.unwrap_or_else(|| SCHEMA_ATTRIBUTE.to_string()),
                process,
            })
        }
        Cmd::Ping { size, count, json } => report_ping(
            "ping",
            "zenoh round trip",
            link::ping::ping(size, count),
            json,
        ),
        Cmd::TunnelPing {
            tunnel,
            count,
            poll_ms,
            json,
        } => {
            let Some(found) = link::tunnel::find_tunnel(tunnel.as_deref()) else {
                if let Some(p) = &tunnel {
                    return usage(format!(
                        "tunnel-ping: --tunnel {}: no such file",
                        p.display()
                    ));
                }
                return usage(format!(
                    "tunnel-ping: no {} found (give --tunnel PATH, or cargo install iceoryx2-integrations-zenoh-link-tunnel-cli --version 0.10.0)",
                    link::tunnel::TUNNEL_CLI
                ));
            };
            let a = link::tunnel::TunnelArgs {
                tunnel: found,
                count,
                poll_ms,
            };
            let what = format!("iceoryx2 tunnel round trip (poll {poll_ms} ms)");
            report_ping("tunnel-ping", &what, link::tunnel::tunnel_ping(&a), json)
        }
        Cmd::TunnelEcho { prefix, for_s } => match link::tunnel::echo(&prefix, for_s) {
            Ok(()) => node::exit::OK,
            Err(e) => {
                tracing::error!("hil-link tunnel-echo: {e}");
                node::exit::FAILURE
            }
        },
        Cmd::Echo { endpoint, for_s } => {
            let endpoint = match endpoint.endpoint() {
                Ok(e) => e,
                Err(e) => return usage(e),
            };
            match link::ping::echo(&endpoint, for_s) {
                Ok(()) => node::exit::OK,
                Err(e) => {
                    tracing::error!("hil-link echo: {e}");
                    node::exit::FAILURE
                }
            }
        }
    };
    node::log::flush();
    ExitCode::from(code)
}
