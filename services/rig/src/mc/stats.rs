//! The numbers of a campaign: Table 1's six quantities, their mean and sample standard
//! deviation over the completed runs, and the [`CampaignSummary`] of a folder as recorded.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use super::runlog::read_id;
use super::{read_entries, CampaignId, RunEntry, RunStatus};
use crate::closed_loop::RunResult;

/// The six quantities of Table 1.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Quantities {
    /// [km] Δr_f.
    pub dr_km: f64,
    /// [deg] Δφ_f.
    pub dphi_deg: f64,
    /// [m/s] Δv_rf.
    pub dvr_m_s: f64,
    /// [m/s] Δv_tf.
    pub dvt_m_s: f64,
    /// [m/s] Δv_nf.
    pub dvn_m_s: f64,
    /// [d] t_f.
    pub tf_days: f64,
}

impl Quantities {
    /// The quantities of one run.
    pub fn of(r: &RunResult) -> Self {
        Self {
            dr_km: r.dr_km,
            dphi_deg: r.dphi_deg,
            dvr_m_s: r.dvr_m_s,
            dvt_m_s: r.dvt_m_s,
            dvn_m_s: r.dvn_m_s,
            tf_days: r.tf_days,
        }
    }

    /// As an array in the column order of Table 1.
    pub fn to_array(self) -> [f64; 6] {
        [
            self.dr_km,
            self.dphi_deg,
            self.dvr_m_s,
            self.dvt_m_s,
            self.dvn_m_s,
            self.tf_days,
        ]
    }

    /// From an array in the column order of Table 1.
    pub fn from_array(a: [f64; 6]) -> Self {
        Self {
            dr_km: a[0],
            dphi_deg: a[1],
            dvr_m_s: a[2],
            dvt_m_s: a[3],
            dvn_m_s: a[4],
            tf_days: a[5],
        }
    }
}

/// Mean and sample standard deviation (n − 1 in the denominator; 0 for n < 2) of each
/// quantity over `results`, accumulated in the order given.
pub fn mean_std<'a>(results: impl IntoIterator<Item = &'a RunResult>) -> (Quantities, Quantities) {
    let rows: Vec<[f64; 6]> = results
        .into_iter()
        .map(|r| Quantities::of(r).to_array())
        .collect();
    let n = rows.len();
    let mut mean = [0.0; 6];
    let mut std = [0.0; 6];
    if n == 0 {
        return (Quantities::from_array(mean), Quantities::from_array(std));
    }
    for k in 0..6 {
        mean[k] = rows.iter().map(|r| r[k]).sum::<f64>() / n as f64;
        if n > 1 {
            let ss: f64 = rows.iter().map(|r| (r[k] - mean[k]).powi(2)).sum();
            std[k] = (ss / (n - 1) as f64).sqrt();
        }
    }
    (Quantities::from_array(mean), Quantities::from_array(std))
}

/// Which guidance law a campaign flies, from its `[guidance]` section.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Law {
    /// VTD-NOG as the paper specifies it: no re-plan, no thrust estimate, the correction
    /// bounds open (`max_du_deg` 180°, in the end game too).
    PaperLaw,
    /// The paper's law with its corrections bounded below 180° (the saturated law of
    /// docs/vtd-nog.md §10, or the default 60°).
    PaperLawBounded,
    /// VTD-NOG plus this rig's re-plans (and thrust estimate when on).
    #[default]
    Replan,
    /// The guidance off (`enabled = false`): the nominal angles, open loop.
    OpenLoop,
    /// Re-plans off but the thrust estimate on (it only acts in re-plans, so the flights
    /// are the paper law's).
    Other,
}

impl Law {
    /// The law of an online configuration.
    pub fn of(g: &guidance::online::OnlineConfig) -> Self {
        match (g.enabled, g.replan, g.estimate_thrust) {
            (false, _, _) => Law::OpenLoop,
            (true, true, _) => Law::Replan,
            (true, false, false) => {
                let open = |d: f64| d >= 180.0;
                let fine_open = g.max_du_fine_deg == 0.0 || open(g.max_du_fine_deg);
                if open(g.max_du_deg) && fine_open {
                    Law::PaperLaw
                } else {
                    Law::PaperLawBounded
                }
            }
            (true, false, true) => Law::Other,
        }
    }

    /// The row label of Table 1.
    pub fn label(self) -> &'static str {
        match self {
            Law::PaperLaw => "VTD-NOG, the paper's law",
            Law::PaperLawBounded => "VTD-NOG, the paper's law, bounded corrections",
            Law::Replan => "VTD-NOG + re-plan (this rig)",
            Law::OpenLoop => "open loop (nominal angles)",
            Law::Other => "VTD-NOG, no re-plan",
        }
    }
}

/// The outcome counts of Table 1's row of a law: how many ok runs reached τ = 1 within
/// 1 km and within 20 km of GEO's radius, and how many did not (beyond 20 km or short of
/// τ = 1).
pub fn outcome_counts<'a>(results: impl IntoIterator<Item = &'a RunResult>) -> (u32, u32, u32) {
    let (mut w1, mut w20, mut beyond) = (0, 0, 0);
    for r in results {
        if within_km(r, 1.0) {
            w1 += 1;
        }
        if within_km(r, 20.0) {
            w20 += 1;
        } else {
            beyond += 1;
        }
    }
    (w1, w20, beyond)
}

/// The rule of Table 1's outcome counts: the run reached τ = 1 and ended within `km` of
/// GEO's radius.
pub fn within_km(r: &RunResult, km: f64) -> bool {
    r.reached_tau1 && r.dr_km.abs().is_finite() && r.dr_km.abs() <= km
}

/// Two campaigns of the same seed and runs compared run by run (the same index is the same
/// draw of every dispersion whose σ both share, [`super::draw`]): which runs end within
/// 20 km at τ = 1 in both, in only one, or in neither (a failed run is never within).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Paired {
    /// Runs within 20 km in both.
    pub both: u32,
    /// Indices within 20 km in the first campaign only.
    pub only_first: Vec<u32>,
    /// Indices within 20 km in the second campaign only.
    pub only_second: Vec<u32>,
    /// Indices within 20 km in neither.
    pub neither: Vec<u32>,
}

impl Paired {
    /// `a` and `b` run by run over the indices both hold; `None` unless they have the same
    /// seed and the same number of runs.
    pub fn of(a: &Campaign, b: &Campaign) -> Option<Self> {
        if a.id.seed != b.id.seed || a.id.runs != b.id.runs {
            return None;
        }
        let within = |c: &Campaign, i: u32| {
            c.entries
                .get(&i)
                .and_then(|e| e.result.as_ref().filter(|_| e.status == RunStatus::Ok))
                .is_some_and(|r| within_km(r, 20.0))
        };
        let mut p = Self {
            both: 0,
            only_first: Vec::new(),
            only_second: Vec::new(),
            neither: Vec::new(),
        };
        for &i in a.entries.keys().filter(|i| b.entries.contains_key(i)) {
            match (within(a, i), within(b, i)) {
                (true, true) => p.both += 1,
                (true, false) => p.only_first.push(i),
                (false, true) => p.only_second.push(i),
                (false, false) => p.neither.push(i),
            }
        }
        Some(p)
    }
}

/// A failed run, for the summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// Run index (`None`: the GP run).
    pub index: Option<u32>,
    /// Its error message.
    pub error: String,
}

/// The JSON of `rig mc --json` (and `summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CampaignSummary {
    /// Runs this folder is meant to hold (the shard's share of the campaign).
    pub runs: u32,
    /// Runs finished with a result.
    pub completed: u32,
    /// Runs recorded as failed.
    pub failed: u32,
    /// Ok runs that reached τ = 1.
    pub reached_tau1: u32,
    /// The guidance law of the campaign ([`Law::of`]).
    #[serde(default)]
    pub law: Law,
    /// The plant's thrust is the nominal one in every run: no fluctuation of eq. 54 drawn
    /// (`thrust_coeff_sigma` = 0) nor set (`[plant.thrust] fluctuation_coeffs` all 0), as in
    /// scenarios/mc-paper-law-steady-thrust.toml.
    #[serde(default)]
    pub steady_thrust: bool,
    /// Ok runs that reached τ = 1 within 1 km of GEO's radius (|Δr_f| ≤ 1 km).
    #[serde(default)]
    pub within_1km: u32,
    /// Ok runs that reached τ = 1 within 20 km of GEO's radius.
    #[serde(default)]
    pub within_20km: u32,
    /// Runs that did not end within 20 km at τ = 1: ok runs beyond 20 km or short of τ = 1,
    /// and failed runs (a law that diverges until its t_f estimate leaves no interval stops
    /// its run with an error).
    #[serde(default)]
    pub beyond_20km: u32,
    /// Mean of each quantity over the completed runs (index order).
    pub mean: Quantities,
    /// Sample standard deviation of each quantity over the completed runs.
    pub std: Quantities,
    /// [s] wall time of this invocation (0 for a summary regenerated from records).
    pub wall_s: f64,
    /// [s] sum of the runs' own loop wall times (in-process) over the completed runs.
    pub runs_wall_s: f64,
    /// The GP reference run (None when this folder does not hold it or it failed).
    pub gp: Option<Quantities>,
    /// Whether the GP run reached τ = 1.
    pub gp_reached_tau1: Option<bool>,
    /// Runs of the whole campaign.
    pub campaign_runs: u32,
    /// The shard (`I/N`) or none.
    pub shard: Option<String>,
    /// Campaign seed.
    pub seed: u64,
    /// Campaign folder.
    pub dir: String,
    /// Failed runs with their messages.
    pub failures: Vec<Failure>,
    /// Indices of ok runs that did not reach τ = 1.
    pub not_reached_tau1: Vec<u32>,
}

/// A campaign folder's contents as read back.
pub struct Campaign {
    /// The folder.
    pub dir: PathBuf,
    /// Its `campaign.json`.
    pub id: CampaignId,
    /// The last entry of each index, in index order (GP excluded).
    pub entries: BTreeMap<u32, RunEntry>,
    /// The GP entry, if recorded.
    pub gp: Option<RunEntry>,
    /// The guidance law of its base scenario (`base.resolved.toml`).
    pub law: Law,
    /// No thrust fluctuation in any run ([`CampaignSummary::steady_thrust`]).
    pub steady_thrust: bool,
}

impl Campaign {
    /// Reads a campaign folder (`campaign.json`, `runs.jsonl`).
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let id = read_id(dir)?.with_context(|| {
            format!(
                "{}: no campaign.json (not a campaign folder)",
                dir.display()
            )
        })?;
        let (entries, gp) = read_entries(&dir.join("runs.jsonl"))?;
        let base = crate::scenario::Scenario::load(&dir.join("base.resolved.toml"))?;
        let steady_thrust = base.dispersions.thrust_coeff_sigma == 0.0
            && base
                .plant
                .thrust
                .fluctuation_coeffs
                .iter()
                .all(|a| *a == 0.0);
        Ok(Self {
            law: Law::of(&base.guidance),
            steady_thrust,
            dir: dir.to_path_buf(),
            id,
            entries,
            gp,
        })
    }

    /// The summary of what is recorded (`wall_s` = 0).
    pub fn summary(&self) -> CampaignSummary {
        let law = self.law;
        let wanted = self.id.indices();
        let ok: Vec<&RunEntry> = wanted
            .iter()
            .filter_map(|i| self.entries.get(i))
            .filter(|e| e.status == RunStatus::Ok && e.result.is_some())
            .collect();
        let results: Vec<&RunResult> = ok.iter().filter_map(|e| e.result.as_ref()).collect();
        let (mean, std) = mean_std(results.iter().copied());
        let (within_1km, within_20km, beyond_ok) = outcome_counts(results.iter().copied());
        let failures: Vec<Failure> = self
            .gp
            .iter()
            .chain(wanted.iter().filter_map(|i| self.entries.get(i)))
            .filter(|e| e.status == RunStatus::Failed)
            .map(|e| Failure {
                index: e.index,
                error: e.error.clone().unwrap_or_default(),
            })
            .collect();
        let gp_result = self.gp.as_ref().and_then(|e| e.result.as_ref());
        CampaignSummary {
            runs: wanted.len() as u32,
            completed: results.len() as u32,
            failed: failures.iter().filter(|f| f.index.is_some()).count() as u32,
            beyond_20km: beyond_ok + failures.iter().filter(|f| f.index.is_some()).count() as u32,
            reached_tau1: results.iter().filter(|r| r.reached_tau1).count() as u32,
            law,
            steady_thrust: self.steady_thrust,
            within_1km,
            within_20km,
            mean,
            std,
            wall_s: 0.0,
            runs_wall_s: results.iter().map(|r| r.wall_s).sum(),
            gp: gp_result.map(Quantities::of),
            gp_reached_tau1: gp_result.map(|r| r.reached_tau1),
            campaign_runs: self.id.runs,
            shard: self.id.shard.map(|s| s.to_string()),
            seed: self.id.seed,
            dir: self.dir.display().to_string(),
            failures,
            not_reached_tau1: ok
                .iter()
                .filter(|e| e.result.as_ref().is_some_and(|r| !r.reached_tau1))
                .filter_map(|e| e.index)
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_law_of_a_campaign_follows_its_guidance_section() {
        use guidance::online::OnlineConfig;
        let paper = OnlineConfig {
            replan: false,
            estimate_thrust: false,
            max_du_deg: 180.0,
            ..OnlineConfig::default()
        };
        assert_eq!(Law::of(&OnlineConfig::default()), Law::Replan);
        assert_eq!(Law::of(&paper), Law::PaperLaw);
        let coarse = OnlineConfig {
            max_du_deg: 5.0,
            max_du_fine_deg: 180.0,
            ..paper
        };
        assert_eq!(Law::of(&coarse), Law::PaperLawBounded);
        let fine = OnlineConfig {
            max_du_fine_deg: 5.0,
            ..paper
        };
        assert_eq!(Law::of(&fine), Law::PaperLawBounded);
        let open_loop = OnlineConfig {
            enabled: false,
            ..paper
        };
        assert_eq!(Law::of(&open_loop), Law::OpenLoop);
    }

    /// A run that reached τ = 1 with every Table 1 quantity `v` and `dr_km`.
    fn result(v: f64, dr_km: f64) -> RunResult {
        RunResult {
            dr_km,
            dphi_deg: v,
            dvr_m_s: v,
            dvt_m_s: v,
            dvn_m_s: v,
            tf_days: v,
            wall_s: 0.0,
            ticks: 0,
            guidance_intervals: 0,
            reached_tau1: true,
            max_torque_nm: [0.0; 3],
            max_pointing_err_deg_after_1h: 0.0,
            max_wheel_momentum_nms: [0.0; 3],
            mass_final_kg: 0.0,
            final_polar: [0.0; 6],
        }
    }

    #[test]
    fn mean_std_against_hand_values() {
        // Values 1, 2, 3, 4: mean 2.5, sample variance 5/3 (by hand).
        let mk = |v: f64| result(v, v);
        let rs: Vec<RunResult> = [1.0, 2.0, 3.0, 4.0].map(mk).to_vec();
        let (m, s) = mean_std(&rs);
        assert_eq!(m.dr_km, 2.5);
        assert!((s.tf_days - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
    }

    /// A campaign of `runs` with the given outcomes per index: `Some(dr_km)` an ok run that
    /// reached τ = 1, `None` a failed run; `seed` its seed.
    fn campaign(seed: u64, runs: u32, outcomes: &[(u32, Option<f64>)]) -> Campaign {
        let entries = outcomes
            .iter()
            .map(|&(i, dr)| {
                let result = dr.map(|dr_km| result(0.0, dr_km));
                let e = RunEntry {
                    index: Some(i),
                    status: if dr.is_some() {
                        RunStatus::Ok
                    } else {
                        RunStatus::Failed
                    },
                    result,
                    error: dr.is_none().then(|| "diverged".to_string()),
                    run_dir: format!("runs/{i:04}"),
                };
                (i, e)
            })
            .collect();
        Campaign {
            dir: PathBuf::from(format!("c{seed}")),
            id: CampaignId {
                scenario_file: "x.toml".into(),
                scenario_hash: "0".into(),
                seed,
                runs,
                shard: None,
            },
            entries,
            gp: None,
            law: Law::PaperLaw,
            steady_thrust: false,
        }
    }

    #[test]
    fn two_campaigns_of_one_seed_compare_run_by_run_with_table_1s_rule() {
        // By hand: run 0 within in both; 1 within only in b (a: 25 km, beyond 20; b: 20 km,
        // the bound included); 2 only in a (b failed); 3 in neither (a 10 000 km off, b
        // failed); run 4 is only in a (b has not run it yet), so it is not compared.
        let a = campaign(
            7,
            5,
            &[
                (0, Some(0.1)),
                (1, Some(25.0)),
                (2, Some(-19.9)),
                (3, Some(1e4)),
                (4, Some(0.0)),
            ],
        );
        let b = campaign(
            7,
            5,
            &[(0, Some(-3.0)), (1, Some(20.0)), (2, None), (3, None)],
        );
        let p = Paired::of(&a, &b).expect("same seed and runs");
        assert_eq!(p.both, 1);
        assert_eq!(p.only_first, vec![2]);
        assert_eq!(p.only_second, vec![1]);
        assert_eq!(p.neither, vec![3]);
        // Another seed, or another number of runs, is not the same draws.
        assert!(Paired::of(&a, &campaign(8, 5, &[(0, Some(0.0))])).is_none());
        assert!(Paired::of(&a, &campaign(7, 6, &[(0, Some(0.0))])).is_none());
        // A run short of τ = 1 is never within, however close: c's run 0 (0 km, τ < 1)
        // against b's (3 km) is within only in b.
        let mut c = campaign(7, 5, &[(0, Some(0.0))]);
        c.entries
            .get_mut(&0)
            .unwrap()
            .result
            .as_mut()
            .unwrap()
            .reached_tau1 = false;
        let p = Paired::of(&c, &b).unwrap();
        assert_eq!((p.both, p.only_second.clone()), (0, vec![0]));
    }
}
