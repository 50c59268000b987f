//! The lockstep wait strategies (issue 13): every strategy flies the same run as the
//! in-process loop, bit for bit; the scenario key and `--wait` reach every process through
//! the role file; a bad value is refused at load; every role reports its CPU time.
//!
//! Truth: the same scenario run in one process (`rig run --inprocess`), compared byte for
//! byte (`records.csv`, `guidance.csv`, `result.json` except `wall_s`) and `final_polar`
//! bit for bit; the role file the rig wrote (`<run>/roles.toml`).

use std::path::{Path, PathBuf};
use std::process::Output;

use e2e::*;

const STRATEGIES: [&str; 3] = ["block", "yield", "backoff"];

fn path_str(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

fn run_rig(args: &[&str]) -> Output {
    rig().args(args).output().expect("running rig")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `rig run <sc> --json --out <dir> <extra>`; asserts success, returns the JSON line.
fn run_ok(sc: &Path, dir: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["run", path_str(sc), "--json", "--out", path_str(dir)];
    args.extend_from_slice(extra);
    let o = run_rig(&args);
    assert!(
        o.status.success(),
        "rig {args:?}: {}\n{}",
        o.status,
        text(&o.stderr)
    );
    let out = text(&o.stdout);
    serde_json::from_str(out.lines().last().expect("a JSON line")).expect("JSON")
}

fn final_polar_bits(dir: &Path) -> Vec<u64> {
    json(&dir.join("result.json"))["final_polar"]
        .as_array()
        .expect("final_polar")
        .iter()
        .map(|v| v.as_f64().expect("f64").to_bits())
        .collect()
}

fn role_file_wait(dir: &Path) -> String {
    let t: toml::Table = toml::from_str(&read(&dir.join("roles.toml"))).expect("roles.toml");
    t["run"]["wait"].as_str().expect("run.wait").to_string()
}

#[test]
fn every_wait_strategy_flies_the_in_process_run_bit_for_bit() {
    prepare_tables();
    let sb = Sandbox::new("wait_strategies_bits");
    let sc = sb.scenario("gp", "gp.toml", 0.1, &[]);
    let ip = sb.path("inprocess");
    run_ok(&sc, &ip, &["--inprocess"]);
    for w in STRATEGIES {
        let dir: PathBuf = sb.path(w);
        let v = run_ok(&sc, &dir, &["--wait", w]);
        assert_eq!(role_file_wait(&dir), w);
        for f in ["records.csv", "guidance.csv"] {
            let (a, b) = (read(&ip.join(f)), read(&dir.join(f)));
            assert!(a.lines().count() > 1, "{f} has no rows");
            assert!(a == b, "{f} differs in process and with --wait {w}");
        }
        assert_eq!(result_without_wall(&ip), result_without_wall(&dir), "{w}");
        assert_eq!(final_polar_bits(&ip), final_polar_bits(&dir), "{w}");
        for role in ["plant", "guidance", "attitude", "wheels"] {
            let h = &v["health"][role];
            assert_eq!(h["state"], "Stopping", "{w} {role}: {h}");
            assert_eq!(h["missed_deadlines"], 0, "{w} {role}: {h}");
            assert_eq!(h["lost_messages"], 0, "{w} {role}: {h}");
            // Every role used some CPU after the Start, and no more than the whole wall
            // time of the run on every CPU of the machine.
            let cpu = h["cpu_s"].as_f64().expect("cpu_s");
            let wall = v["wall_total_s"].as_f64().expect("wall_total_s");
            let cpus = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
            assert!(
                cpu > 0.0 && cpu <= wall * cpus,
                "{w} {role}: cpu {cpu} s, wall {wall} s"
            );
        }
        let total: f64 = ["plant", "guidance", "attitude", "wheels"]
            .iter()
            .map(|r| v["health"][r]["cpu_s"].as_f64().expect("cpu_s"))
            .sum();
        let ticks = v["ticks"].as_f64().expect("ticks");
        let per_tick = v["cpu_us_per_tick"].as_f64().expect("cpu_us_per_tick");
        assert!(
            (per_tick - total * 1e6 / ticks).abs() <= 1e-9 * per_tick.abs().max(1.0),
            "{w}: cpu_us_per_tick {per_tick} is not the roles' sum {total} s over {ticks} ticks"
        );
        let prefix = v["prefix"].as_str().expect("prefix");
        assert!(shm_files(prefix).is_empty(), "{w}: {:?}", shm_files(prefix));
    }
}

#[test]
fn the_scenario_key_sets_the_strategy_and_the_command_line_overrides_it() {
    prepare_tables();
    let sb = Sandbox::new("wait_strategies_key");
    let base = sb.scenario("gp", "gp.toml", 0.01, &[]);
    let with_key = read(&base).replace("[run]\n", "[run]\nwait = \"backoff\"\n");
    assert_ne!(
        with_key,
        read(&base),
        "the sandbox scenario has a [run] table"
    );
    let sc = sb.path("backoff.toml");
    std::fs::write(&sc, with_key).expect("scenario");
    let a = sb.path("from-key");
    run_ok(&sc, &a, &[]);
    assert_eq!(role_file_wait(&a), "backoff");
    let b = sb.path("overridden");
    run_ok(&sc, &b, &["--wait", "block"]);
    assert_eq!(role_file_wait(&b), "block");
    let c = sb.path("default");
    run_ok(&base, &c, &[]);
    assert_eq!(role_file_wait(&c), "yield");
}

#[test]
fn an_unknown_strategy_is_refused_at_load_naming_the_file_the_key_and_the_choices() {
    let sb = Sandbox::new("wait_strategies_bad");
    let base = sb.scenario("gp", "gp.toml", 0.01, &[]);
    let sc = sb.path("spin.toml");
    std::fs::write(
        &sc,
        read(&base).replace("[run]\n", "[run]\nwait = \"spin\"\n"),
    )
    .expect("scenario");
    let out = sb.path("never");
    let o = run_rig(&["run", path_str(&sc), "--out", path_str(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    let line = err.lines().last().expect("an error line");
    for needle in ["spin.toml", "wait", "spin", "block", "yield", "backoff"] {
        assert!(line.contains(needle), "{needle:?} missing from {line:?}");
    }
    assert!(
        !out.exists(),
        "a refused scenario created {}",
        out.display()
    );
    let o = run_rig(&["run", path_str(&base), "--wait", "spin"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
}
