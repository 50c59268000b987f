//! Monte Carlo campaigns (`rig mc`): the MC row of the paper's Table 1.
//!
//! A campaign is a base scenario with a `[dispersions]` section. Its run i is
//! [`sample_run`]`(base, i)`: the base with dispersed initial conditions and thrust
//! fluctuation coefficients ã_k (eq. 54), drawn from ChaCha20 keyed by the campaign seed on
//! stream i ([`run_rng`]). A run's draw is a function of (seed, i) alone, so neither the
//! thread, the shard nor the order of the runs changes it.
//!
//! What a campaign folder holds:
//!
//! | file | content |
//! |---|---|
//! | `campaign.json` | [`CampaignId`]: scenario hash, seed, runs, shard |
//! | `base.resolved.toml` | the base scenario with every default filled in |
//! | `runs.jsonl` | one [`RunEntry`] per finished run, appended and flushed as it ends |
//! | `runs/NNNN/` | run NNNN's folder (`scenario.resolved.toml`, `records.csv`, `guidance.csv`, `result.json`) |
//! | `gp/` | the GP reference: the base scenario without dispersion (Table 1, GP row) |
//! | `scenarios/NNNN.toml` | `--processes` only: the scenario file given to the child `rig run` |
//! | `summary.json`, `report.*`, `runs.csv`, `plots/` | written by [`crate::report`] |
//!
//! `rig mc` on an existing folder resumes: it reads `runs.jsonl` (cutting off a torn last
//! line, left by a kill in mid-write), skips every index recorded and runs the others. A
//! run that fails (an error or a panic) is recorded as failed with its message and rerun
//! only with `--retry-failed`; the last entry of an index is the one that counts.
//!
//! Every run records its per-tick rows (`records.csv`) every `--record-every-s` (3600 s by
//! default); the first `--detail-runs` runs and the GP run record at the scenario's
//! `run.record_every_s` for the first `--dense-days` (the paper zooms on the first days of
//! the torques, figs. 13 and 15), then at the coarse interval. With `--processes` each run
//! is a child `rig run` whose result is read from its run folder's `result.json`.
//!
//! | file | what |
//! |---|---|
//! | `draws.rs` | [`Draw`], [`run_rng`], [`draw`], [`sample_run`], [`gp_run`] |
//! | `hashing.rs` | [`scenario_hash`] |
//! | `sharding.rs` | [`Shard`], [`CampaignId`] |
//! | `runlog.rs` | [`RunStatus`], [`RunEntry`], [`read_entries`], the append-only log |
//! | `stats.rs` | [`Quantities`], [`mean_std`], [`CampaignSummary`], [`Failure`], [`Campaign`] |
//! | `executor.rs` | [`CampaignOptions`], [`run_campaign`]: the worker threads and the log writer |
//! | `child.rs` | one `--processes` run as a child `rig run` ([`REPLAN_DEADLINE_S`]) |
//! | `merge.rs` | [`merge`] of shard folders |
//! | `cli.rs` | [`McCli`], [`McCommand`], [`main`] |

mod child;
mod cli;
mod draws;
mod executor;
mod hashing;
mod merge;
mod runlog;
mod sharding;
mod stats;

pub use child::REPLAN_DEADLINE_S;
pub use cli::{main, McCli, McCommand};
pub use draws::{draw, gp_run, run_rng, sample_run, Draw};
pub use executor::{default_campaign_dir, run_campaign, CampaignOptions};
pub use hashing::scenario_hash;
pub use merge::merge;
pub use runlog::{read_entries, RunEntry, RunStatus};
pub use sharding::{CampaignId, Shard};
pub use stats::{
    mean_std, outcome_counts, within_km, Campaign, CampaignSummary, Failure, Law, Paired,
    Quantities,
};
