//! Monte Carlo campaigns (issue 6): resume after a kill, shards + merge against the
//! unsharded campaign, same seed → same table, reports and plots from the recorded files.
//! Runs are shortened with `[run] stop_after_days` (the physics is the full closed loop).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rig::mc::{self, CampaignOptions, CampaignSummary, RunEntry, RunStatus, Shard};
use rig::scenario::Scenario;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn cache_dir() -> PathBuf {
    repo().join("cache")
}

/// A clean scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rig-mc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// scenarios/mc.toml (the paper's dispersions) cut at `stop_days`, written into `dir`.
fn short_campaign(dir: &Path, stop_days: f64, runs: u32) -> PathBuf {
    let mut sc = Scenario::load(&repo().join("scenarios/mc.toml")).unwrap();
    sc.run.stop_after_days = stop_days;
    sc.dispersions.runs = runs;
    let p = dir.join("short.toml");
    std::fs::write(&p, toml::to_string(&sc).unwrap()).unwrap();
    p
}

fn opts(out: &Path, jobs: usize, shard: Option<Shard>) -> CampaignOptions {
    CampaignOptions {
        jobs,
        shard,
        out: Some(out.to_path_buf()),
        detail_runs: 2,
        dense_days: 0.1,
        ..CampaignOptions::default()
    }
}

/// Every line of runs.jsonl, in file order.
fn lines(dir: &Path) -> Vec<RunEntry> {
    let text = std::fs::read_to_string(dir.join("runs.jsonl")).unwrap_or_default();
    let complete = text.rfind('\n').map_or("", |k| &text[..k]);
    complete
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The entries by index with the loop wall time zeroed (the only non-deterministic field).
fn outcomes(dir: &Path) -> BTreeMap<Option<u32>, RunEntry> {
    lines(dir)
        .into_iter()
        .map(|mut e| {
            if let Some(r) = e.result.as_mut() {
                r.wall_s = 0.0;
            }
            (e.index, e)
        })
        .collect()
}

fn table(s: &CampaignSummary) -> ([f64; 6], [f64; 6], u32) {
    (s.mean.to_array(), s.std.to_array(), s.completed)
}

/// Runs of the killed campaign; enough that the kill lands in the middle.
const RESUME_RUNS: u32 = 40;
/// [d] their length (about 0.1 s each optimised).
const RESUME_STOP_DAYS: f64 = 1.0;
/// Kill once this many runs are recorded.
const KILL_AFTER: usize = 3;
/// Watchdog against a hung child (not a runtime bound on the test).
const WATCHDOG: Duration = Duration::from_secs(600);

#[test]
fn a_killed_campaign_resumes_without_redoing_finished_runs() {
    let dir = scratch("resume");
    let file = short_campaign(&dir, RESUME_STOP_DAYS, RESUME_RUNS);
    let out = dir.join("campaign");
    let rig = env!("CARGO_BIN_EXE_rig");
    let cmd = || {
        let mut c = Command::new(rig);
        c.arg("--cache-dir")
            .arg(cache_dir())
            .arg("mc")
            .arg(&file)
            .args(["--jobs", "1", "--json", "--no-report", "--out"])
            .arg(&out)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c
    };
    let mut child = cmd().spawn().unwrap();
    let start = Instant::now();
    loop {
        if lines(&out).len() >= KILL_AFTER {
            break;
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("rig mc ended before the kill: {status}");
        }
        assert!(start.elapsed() < WATCHDOG, "watchdog: no runs recorded");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before: Vec<Option<u32>> = lines(&out).iter().map(|e| e.index).collect();
    assert!(
        before.len() < RESUME_RUNS as usize,
        "the kill must land mid-campaign ({} of {RESUME_RUNS} recorded)",
        before.len()
    );
    // The GP run went first and was recorded by the first invocation.
    assert!(before.contains(&None), "{before:?}");

    let done = cmd().output().unwrap();
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let summary: CampaignSummary = serde_json::from_slice(&done.stdout).unwrap();
    assert_eq!(summary.runs, RESUME_RUNS);
    assert_eq!(summary.completed + summary.failed, RESUME_RUNS);
    let all = lines(&out);
    // Each index (and the GP run) once: nothing recorded before the kill was redone.
    let mut count: BTreeMap<Option<u32>, usize> = BTreeMap::new();
    for e in &all {
        *count.entry(e.index).or_default() += 1;
    }
    assert_eq!(count.len(), RESUME_RUNS as usize + 1);
    assert!(count.values().all(|&c| c == 1), "{count:?}");
    // The lines from before the kill are still the first ones, unchanged in order.
    let after: Vec<Option<u32>> = all.iter().map(|e| e.index).collect();
    assert_eq!(&after[..before.len()], &before[..]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Runs of the shard / seed checks.
const SMALL_RUNS: u32 = 6;
/// [d] their length.
const SMALL_STOP_DAYS: f64 = 0.5;

#[test]
fn shards_merged_equal_the_unsharded_campaign_and_the_same_seed_gives_the_same_table() {
    let dir = scratch("shards");
    let file = short_campaign(&dir, SMALL_STOP_DAYS, SMALL_RUNS);
    let cache = cache_dir();
    let full = mc::run_campaign(&file, &cache, &opts(&dir.join("full"), 2, None)).unwrap();
    assert_eq!(full.completed, SMALL_RUNS, "{:?}", full.failures);
    assert!(full.gp.is_some());
    // Shards run one job each, in an order unrelated to the unsharded campaign's.
    let mut parts = Vec::new();
    for k in [1, 0] {
        let shard = Shard { index: k, count: 2 };
        let d = dir.join(format!("shard{k}"));
        let s = mc::run_campaign(&file, &cache, &opts(&d, 1, Some(shard))).unwrap();
        assert_eq!(s.runs, SMALL_RUNS / 2);
        assert_eq!(s.gp.is_some(), k == 0, "the GP run goes with shard 0");
        parts.push(d);
    }
    let merged_dir = dir.join("merged");
    let merged = mc::merge(&parts, &merged_dir).unwrap();
    // Bit-identical per-run results (wall time aside) and table.
    assert_eq!(outcomes(&merged_dir), outcomes(&dir.join("full")));
    assert_eq!(table(&merged), table(&full));
    assert_eq!(merged.gp, full.gp);

    // Same seed, another folder, one job: the same table, bit for bit.
    let again = mc::run_campaign(&file, &cache, &opts(&dir.join("again"), 1, None)).unwrap();
    assert_eq!(table(&again), table(&full));
    // Another seed gives another table, and merge refuses to mix the two campaigns,
    // naming the foreign folder.
    let mut other = Scenario::load(&file).unwrap();
    other.dispersions.seed += 1;
    let other_file = dir.join("other.toml");
    std::fs::write(&other_file, toml::to_string(&other).unwrap()).unwrap();
    let o = mc::run_campaign(&other_file, &cache, &opts(&dir.join("other"), 2, None)).unwrap();
    assert_ne!(table(&o), table(&full));
    let e = mc::merge(&[parts[0].clone(), dir.join("other")], &dir.join("bad"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("other"), "{e}");
    // Restarting a finished campaign runs nothing and changes nothing.
    let before = lines(&dir.join("full")).len();
    let re = mc::run_campaign(&file, &cache, &opts(&dir.join("full"), 2, None)).unwrap();
    assert_eq!(lines(&dir.join("full")).len(), before);
    assert_eq!(table(&re), table(&full));
    // A different campaign into the same folder is refused.
    let e = mc::run_campaign(&other_file, &cache, &opts(&dir.join("full"), 2, None))
        .unwrap_err()
        .to_string();
    assert!(e.contains("another campaign"), "{e}");

    // The report of the merged folder, regenerated from its files: table, CSV, plots.
    let rep = rig::report::write_report(&merged_dir, &cache, true).unwrap();
    assert!(rep.text.contains("MC σ      paper"), "{}", rep.text);
    let csv = std::fs::read_to_string(merged_dir.join("runs.csv")).unwrap();
    assert_eq!(csv.lines().count(), SMALL_RUNS as usize + 1);
    assert!(csv
        .lines()
        .skip(1)
        .all(|l| l.split(',').nth(1) == Some("ok")));
    // Figs. 2-5 and 7-16.
    assert_eq!(rep.plots.len(), 14, "{:?}", rep.plots);
    for p in &rep.plots {
        let bytes = std::fs::read(p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{p}");
        // A blank 1400x800 PNG compresses to a few kB; a drawn figure is much larger.
        assert!(bytes.len() > 20_000, "{p}: {} bytes", bytes.len());
    }
    // Failed runs would be counted, not dropped.
    let c = mc::Campaign::load(&merged_dir).unwrap();
    assert!(c.entries.values().all(|e| e.status == RunStatus::Ok));
    std::fs::remove_dir_all(&dir).unwrap();
}
