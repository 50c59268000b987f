//! The `rig mc` command line: `rig mc FILE [flags]` runs or resumes a campaign, `rig mc
//! merge DIR...` combines shard folders; either ends with the report or one JSON summary.

use std::path::{Path, PathBuf};

use anyhow::bail;

use super::{default_campaign_dir, merge, run_campaign, Campaign, CampaignOptions};
use super::{CampaignSummary, Shard};
use crate::UsageError;

/// `rig mc` arguments: `rig mc FILE [flags]` or `rig mc merge DIR... [--out DIR]`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct McCli {
    /// `merge`: combine shard folders.
    #[command(subcommand)]
    pub command: Option<McCommand>,
    /// Scenario file with a `[dispersions]` section (e.g. scenarios/mc.toml).
    pub file: Option<PathBuf>,
    /// Number of runs, in [1, 1e6] (default: the scenario's `dispersions.runs`).
    #[arg(long, value_parser = crate::options::parse_runs, allow_negative_numbers = true)]
    pub runs: Option<u32>,
    /// Parallel runs, in [1, 1024] (default: the available cores; with --processes, half).
    #[arg(long, value_parser = crate::options::parse_jobs, allow_negative_numbers = true)]
    pub jobs: Option<usize>,
    /// Send each run through the four-process rig (`rig run FILE --json`) instead of
    /// stepping it in this process.
    #[arg(long)]
    pub processes: bool,
    /// Only the runs i with i mod N = I (`I/N`), e.g. one array task of a batch job.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<Shard>,
    /// Print the summary as one JSON object (and no progress bar).
    #[arg(long)]
    pub json: bool,
    /// Campaign folder (default runs/mc-<stem>, or runs/mc-<stem>-shard-IofN); rerunning
    /// on the same folder resumes.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// [s] record interval of the runs' records.csv (a multiple of run.record_every_s).
    #[arg(long, default_value_t = 3600.0, value_parser = crate::options::parse_record_every_s, allow_negative_numbers = true)]
    pub record_every_s: f64,
    /// Runs 0..K (and the GP run) record at run.record_every_s during the first --dense-days.
    #[arg(long, default_value_t = 5)]
    pub detail_runs: u32,
    /// [d] dense recording window of the detail runs, in [0, 3650].
    #[arg(long, default_value_t = 2.0, value_parser = crate::options::parse_dense_days, allow_negative_numbers = true)]
    pub dense_days: f64,
    /// Rerun the runs recorded as failed.
    #[arg(long)]
    pub retry_failed: bool,
    /// Do not run the GP reference (the base scenario without dispersion).
    #[arg(long)]
    pub no_gp: bool,
    /// Do not write the report (tables, CSV, plots) at the end.
    #[arg(long)]
    pub no_report: bool,
    /// Skip only the plots of the report.
    #[arg(long)]
    pub no_plots: bool,
}

/// Subcommands of `rig mc`.
#[derive(clap::Subcommand, Debug)]
pub enum McCommand {
    /// Combine shard folders of one campaign (same scenario hash, seed and runs).
    Merge {
        /// Shard folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Merged folder (default runs/mc-<stem>-merged).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as one JSON object.
        #[arg(long)]
        json: bool,
        /// Do not write the report at the end.
        #[arg(long)]
        no_report: bool,
        /// Skip only the plots of the report.
        #[arg(long)]
        no_plots: bool,
    },
}

/// `--shard I/N`.
fn parse_shard(s: &str) -> Result<Shard, String> {
    Shard::parse(s).map_err(|e| e.0)
}

/// Writes the report (unless `report` is off; `plots`: with its figures) and prints the
/// summary: its text, one JSON object (`json`), or one line without a report.
fn print_outcome(
    summary: &CampaignSummary,
    dir: &Path,
    cache: &Path,
    json: bool,
    report: bool,
    plots: bool,
) -> anyhow::Result<()> {
    let text = if report {
        Some(crate::report::write_report(dir, cache, plots)?.text)
    } else {
        None
    };
    if json {
        println!("{}", serde_json::to_string(summary)?);
    } else if let Some(t) = text {
        print!("{t}");
        println!("folder {}", dir.display());
    } else {
        println!(
            "{} of {} runs completed ({} failed, {} reached tau = 1); wall {:.1} s; folder {}",
            summary.completed,
            summary.runs,
            summary.failed,
            summary.reached_tau1,
            summary.wall_s,
            dir.display()
        );
    }
    Ok(())
}

/// `rig mc ...`.
pub fn main(cli: &McCli, cache: &Path) -> anyhow::Result<()> {
    if let Some(McCommand::Merge {
        dirs,
        out,
        json,
        no_report,
        no_plots,
    }) = &cli.command
    {
        let out = match out {
            Some(o) => o.clone(),
            None => {
                let first = Campaign::load(&dirs[0])?;
                let stem = Path::new(&first.id.scenario_file)
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("mc")
                    .to_string();
                PathBuf::from("runs").join(format!("mc-{stem}-merged"))
            }
        };
        let summary = merge(dirs, &out)?;
        return print_outcome(&summary, &out, cache, *json, !no_report, !no_plots);
    }
    let Some(file) = &cli.file else {
        bail!(UsageError(
            "rig mc: give a scenario file (rig mc FILE) or `rig mc merge DIR...`".into()
        ));
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let opts = CampaignOptions {
        runs: cli.runs,
        jobs: cli.jobs.unwrap_or(if cli.processes {
            (cores / 2).max(1)
        } else {
            cores
        }),
        processes: cli.processes,
        shard: cli.shard,
        out: cli.out.clone(),
        record_every_s: cli.record_every_s,
        detail_runs: cli.detail_runs,
        dense_days: cli.dense_days,
        retry_failed: cli.retry_failed,
        gp: !cli.no_gp,
        progress: !cli.json,
    };
    let dir = opts
        .out
        .clone()
        .unwrap_or_else(|| default_campaign_dir(file, opts.shard));
    let summary = run_campaign(file, cache, &opts)?;
    print_outcome(
        &summary,
        &dir,
        cache,
        cli.json,
        !cli.no_report,
        !cli.no_plots,
    )
}
