//! `rig`: the command line of the HIL rig.
//!
//! - `rig nominal [--scenario FILE] [--json]`: compute or load the guidance tables.
//! - `rig test PATH… [--junit FILE] [--json] [--jobs N] [--quick]`: scripted scenarios
//!   with checks, judged (`rig::suite`).
//! - `rig check-neighboring [--scenario FILE] [--json]`: the neighboring-optimal law against
//!   re-solved optimal paths and the linear neighboring extremal.
//!
//! Errors print one line and exit with status 2 (bad input) or 1 (failure). Everything
//! else on stderr goes through `tracing` (`node::log`), filtered by `--log-level`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use rig::{neighboring, nominal, run, scenario, UsageError};

#[derive(Parser, Debug)]
#[command(
    name = "rig",
    version,
    about = "HIL rig for VTD-NOG + PD-RM low-thrust LEO->GEO guidance and control"
)]
struct Cli {
    /// Folder of the guidance-table cache (default: $HIL_RIG_CACHE or ./cache).
    #[arg(long, global = true)]
    cache_dir: Option<PathBuf>,
    /// What goes to stderr: a `tracing` filter such as `debug` or `rig=debug,iceoryx2=info`
    /// (default: $RUST_LOG, else info for the rig's own messages and warn for the rest).
    #[arg(long, global = true, value_parser = node::log::check_filter)]
    log_level: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Compute (or load from the cache) the nominal trajectory and the VTD-NOG gain tables.
    Nominal {
        /// Scenario file (TOML); the paper's mission when omitted.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Print one JSON object instead of the text summary.
        #[arg(long)]
        json: bool,
        /// Recompute from scratch even when a valid cache file exists.
        #[arg(long)]
        force: bool,
    },
    /// Run one scenario through the closed loop (guidance, attitude, wheels, truth plant).
    Run {
        /// Scenario file (TOML).
        file: PathBuf,
        /// Step the four models in this process instead of the four lockstep processes.
        #[arg(long)]
        inprocess: bool,
        /// Print one JSON object with the final errors.
        #[arg(long)]
        json: bool,
        /// Run folder (default runs/<scenario>-<time>-<pid>); a folder that is not empty
        /// is refused (it would mix two runs) unless --force.
        #[arg(long)]
        out: Option<PathBuf>,
        /// With --out: empty a folder that is not empty before the run.
        #[arg(long)]
        force: bool,
        /// Start from a checkpoint written by an earlier run of this scenario
        /// (`[run] checkpoint_at_tau`).
        #[arg(long)]
        from_checkpoint: Option<PathBuf>,
        #[command(flatten)]
        lockstep: rig::procs::LockstepArgs,
    },
    /// Real-time soak: the four processes paced for a fixed wall time, the timing table, and
    /// with --baseline cyclictest at the same rate and priority, as ratios.
    Soak(rig::soak::SoakCli),
    /// A live, read-only terminal view of a running rig (q quits): roles, rates, guidance,
    /// wheels, real-time lateness, and the verdict when the run ends.
    Top(rig::top::TopCli),
    /// Run the scenarios that have [[check]] entries and judge them: a table, JUnit XML,
    /// JSON; exit status 0 only when every check passes.
    Test(rig::suite::TestCli),
    /// Monte Carlo campaign of a scenario's [dispersions] (Table 1, MC row), or `merge`.
    Mc(rig::mc::McCli),
    /// Domain of convergence of a scenario's guidance law: flights from a grid of initial
    /// displacements, their final radius errors as a CSV, a PNG map and the boundary.
    Domain(rig::domain::DomainCli),
    /// Table 1 report, CSV and plots of a run or campaign folder, from its recorded files.
    Report(rig::report::ReportCli),
    /// Ticks/s in process, through the four lockstep processes and over a raw 3-hop
    /// iceoryx2 ring with the same payloads, measured in one run; the rig's overhead ratio.
    BenchIpc(rig::bench_ipc::BenchArgs),
    /// What a role on a target computer costs a lockstep tick, measured in one run: all
    /// local, over hil-link's Zenoh transport, iceoryx2's link tunnel and a plain Zenoh
    /// round trip; the ratio to the target (1.3 × the round trip + the local tick).
    BenchLink(rig::bench_link::BenchLinkArgs),
    /// One hop of `bench-ipc`'s raw ring (started by `bench-ipc`).
    #[command(hide = true)]
    RingHop(rig::bench_ipc::HopArgs),
    /// Check the first-order time-of-flight law against re-solved optimal paths, and the
    /// linear neighboring extremal against the terminal conditions.
    CheckNeighboring {
        /// Scenario file (TOML); the paper's mission when omitted.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Print one JSON object instead of the text table.
        #[arg(long)]
        json: bool,
        /// Only these displacements (`KEY=V[,KEY=V...]`, KEY one of dr_km, dphi_deg,
        /// dvr_m_s, dvt_m_s, dvn_m_s; repeatable), each with the first thrust-angle
        /// correction of the law against the re-solved optimum's.
        #[arg(long)]
        case: Vec<rig::domain::TracePoint>,
    },
}

fn cache_dir(cli: &Cli) -> PathBuf {
    cli.cache_dir
        .clone()
        .or_else(|| std::env::var_os("HIL_RIG_CACHE").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("cache"))
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        // --help, --version: clap prints them and exits 0.
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            eprintln!("rig: error: {}", rig::options::one_line_clap_error(&e));
            return ExitCode::from(2);
        }
    };
    node::log::init("rig", cli.log_level.as_deref());
    let cache = cache_dir(&cli);
    let result = match &cli.command {
        Command::Nominal {
            scenario,
            json,
            force,
        } => nominal::run(scenario.as_deref(), &cache, *json, *force),
        Command::Mc(a) => rig::mc::main(a, &cache),
        Command::Test(a) => rig::suite::main(a, &cache),
        Command::Soak(a) => rig::soak::main(a, &cache),
        Command::Top(a) => rig::top::main(a),
        Command::Report(a) => rig::report::main(a, &cache),
        Command::Domain(a) => rig::domain::main(a, &cache),
        Command::BenchIpc(a) => rig::bench_ipc::main(a, &cache),
        Command::RingHop(a) => rig::bench_ipc::hop_main(a),
        Command::BenchLink(a) => rig::bench_link::main(a, &cache),
        Command::CheckNeighboring {
            scenario,
            json,
            case,
        } => {
            if case.is_empty() {
                neighboring::run(scenario.as_deref(), &cache, *json)
            } else {
                neighboring::run_cases(scenario.as_deref(), &cache, case, *json)
            }
        }
        Command::Run {
            file,
            inprocess,
            json,
            out,
            force,
            from_checkpoint,
            lockstep,
        } => {
            let out = out.as_deref().map(|dir| run::OutDir { dir, force: *force });
            if *inprocess {
                run::run(file, &cache, *json, out, from_checkpoint.as_deref())
            } else {
                rig::procs::run(
                    file,
                    &cache,
                    *json,
                    out,
                    from_checkpoint.as_deref(),
                    lockstep,
                )
            }
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let usage = e.downcast_ref::<UsageError>().is_some()
                || e.downcast_ref::<scenario::ScenarioError>().is_some()
                || e.downcast_ref::<roles::CheckpointError>().is_some();
            eprintln!("rig: error: {e:#}");
            ExitCode::from(if usage { 2 } else { 1 })
        }
    }
}
