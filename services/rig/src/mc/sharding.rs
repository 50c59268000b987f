//! Splitting a campaign over folders: a [`Shard`] holds the runs i with i mod N = I, and a
//! folder's [`CampaignId`] (`campaign.json`) says which campaign and shard it holds.

use serde::{Deserialize, Serialize};

use crate::UsageError;

/// A shard: the runs i with i mod `count` = `index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, 0 ≤ index < count.
    pub index: u32,
    /// Number of shards.
    pub count: u32,
}

impl Shard {
    /// Parses `I/N`.
    pub fn parse(s: &str) -> Result<Self, UsageError> {
        let bad = || UsageError(format!("--shard `{s}`: expected I/N with 0 <= I < N"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: u32 = i.trim().parse().map_err(|_| bad())?;
        let count: u32 = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    /// True when run `i` belongs to this shard.
    pub fn holds(&self, i: u32) -> bool {
        i % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What makes two campaign folders parts of the same campaign (`campaign.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignId {
    /// The scenario file the campaign was started from (informative).
    pub scenario_file: String,
    /// [`scenario_hash`](super::scenario_hash) of the base scenario.
    pub scenario_hash: String,
    /// Campaign seed.
    pub seed: u64,
    /// Number of runs of the whole campaign.
    pub runs: u32,
    /// The shard this folder holds (`None`: all runs, or a merge).
    pub shard: Option<Shard>,
}

impl CampaignId {
    /// The run indices this folder is meant to hold.
    pub fn indices(&self) -> Vec<u32> {
        (0..self.runs)
            .filter(|i| self.shard.is_none_or(|s| s.holds(*i)))
            .collect()
    }

    /// True when this folder holds the GP reference run (unsharded, or shard 0).
    pub fn holds_gp(&self) -> bool {
        self.shard.is_none_or(|s| s.index == 0)
    }

    /// Same campaign (hash, seed, runs), whatever the shard.
    pub fn same_campaign(&self, o: &CampaignId) -> bool {
        self.scenario_hash == o.scenario_hash && self.seed == o.seed && self.runs == o.runs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_runs() {
        let mut seen = vec![0u32; 23];
        for k in 0..4 {
            let id = CampaignId {
                scenario_file: String::new(),
                scenario_hash: String::new(),
                seed: 0,
                runs: 23,
                shard: Some(Shard { index: k, count: 4 }),
            };
            for i in id.indices() {
                seen[i as usize] += 1;
            }
        }
        assert!(seen.iter().all(|&c| c == 1), "{seen:?}");
        assert_eq!(
            Shard::parse("3/10").unwrap(),
            Shard {
                index: 3,
                count: 10
            }
        );
        assert!(Shard::parse("10/10").is_err() && Shard::parse("1/0").is_err());
    }
}
