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

/// `base` with `[run] wait = "<w>"`, as `<sandbox>/<w>.toml`.
fn with_wait(sb: &Sandbox, base: &Path, w: &str) -> PathBuf {
    let text = read(base);
    let with = text.replace("[run]\n", &format!("[run]\nwait = \"{w}\"\n"));
    assert_ne!(with, text, "the sandbox scenario has a [run] table");
    let p = sb.path(&format!("{w}.toml"));
    std::fs::write(&p, with).expect("scenario");
    p
}

/// The `[run]` section of the role file the rig wrote into `dir`.
fn role_file_run(dir: &Path) -> toml::Value {
    let t: toml::Table = toml::from_str(&read(&dir.join("roles.toml"))).expect("roles.toml");
    t["run"].clone()
}

fn role_file_wait(dir: &Path) -> String {
    role_file_run(dir)["wait"]
        .as_str()
        .expect("run.wait")
        .to_string()
}

#[test]
fn every_wait_strategy_flies_the_in_process_run_bit_for_bit() {
    let _alone = alone();
    prepare_tables();
    let sb = Sandbox::new("wait_strategies_bits");
    let base = sb.scenario("gp", "gp.toml", 0.1, &[]);
    for w in STRATEGIES {
        // The strategy in the scenario, so both runs resolve the same scenario.
        let sc = with_wait(&sb, &base, w);
        let ip = sb.path(&format!("inprocess-{w}"));
        run_ok(&sc, &ip, &["--inprocess"]);
        let dir: PathBuf = sb.path(w);
        let v = run_ok(&sc, &dir, &[]);
        assert_eq!(role_file_wait(&dir), w);
        assert_same_run(&ip, &dir);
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
    let _alone = alone();
    prepare_tables();
    let sb = Sandbox::new("wait_strategies_key");
    let base = sb.scenario("gp", "gp.toml", 0.01, &[]);
    let sc = with_wait(&sb, &base, "backoff");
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
    let _alone = alone();
    let sb = Sandbox::new("wait_strategies_bad");
    let base = sb.scenario("gp", "gp.toml", 0.01, &[]);
    let sc = with_wait(&sb, &base, "spin");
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

/// The SCHED_FIFO policy number of process `pid` now (`/proc/PID/stat` field 41), if it
/// is alive.
fn policy_of(pid: u64) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // pid (comm) state … : fields after the command name, which may hold spaces.
    let (_, rest) = stat.rsplit_once(") ")?;
    rest.split(' ').nth(38)?.parse().ok()
}

/// `--lockstep-priority 10` runs every lockstep process under SCHED_FIFO 10 on one CPU (issue
/// 13: a yielding chain that stays fast next to a busy program) and still flies the
/// in-process run bit for bit; by default no process is under SCHED_FIFO; a priority the
/// chain cannot have is refused before anything starts.
///
/// Truth: the role file; each role process's scheduling policy read from `/proc` while the
/// run goes (SCHED_FIFO = 1); the in-process run.
#[test]
fn a_chain_given_a_priority_runs_under_sched_fifo_and_flies_the_same_run() {
    let _alone = alone();
    prepare_tables();
    let sb = Sandbox::new("wait_strategies_fifo");
    let sc = sb.scenario("gp", "gp.toml", 1.0, &[]);
    let ip = sb.path("inprocess");
    run_ok(&sc, &ip, &["--inprocess"]);
    let dir = sb.path("fifo");
    let args = [
        "run",
        path_str(&sc),
        "--json",
        "--lockstep-priority",
        "10",
        "--out",
        path_str(&dir),
    ];
    if !node_fifo_allowed() {
        let o = run_rig(&args);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
        assert!(
            text(&o.stderr).contains("CAP_SYS_NICE"),
            "{}",
            text(&o.stderr)
        );
        return;
    }
    let mut child = rig()
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("rig run");
    let mut seen = std::collections::BTreeMap::new();
    let started = std::time::Instant::now();
    while child.try_wait().expect("rig").is_none() && started.elapsed().as_secs() < 600 {
        if let Ok(t) = std::fs::read_to_string(dir.join("processes.json")) {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&t) {
                for role in ["plant", "guidance", "attitude", "wheels"] {
                    if let Some(p) = v["pids"][role].as_u64().and_then(policy_of) {
                        if p == 1 || !seen.contains_key(role) {
                            seen.insert(role, p);
                        }
                    }
                }
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let out = child.wait_with_output().expect("rig");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let prio = role_file_run(&dir)
        .get("lockstep_priority")
        .and_then(|p| p.as_integer());
    assert_eq!(prio, Some(10), "the role file's priority");
    for role in ["plant", "guidance", "attitude", "wheels"] {
        assert_eq!(
            seen.get(role),
            Some(&1),
            "{role} under SCHED_FIFO: {seen:?}"
        );
    }
    assert!(text(&out.stderr).contains("lockstep waits yield on 0, every process SCHED_FIFO 10"));
    assert_same_run(&ip, &dir);
    // By default: no priority in the role file.
    let plain = sb.path("plain");
    run_ok(&sc, &plain, &[]);
    assert!(role_file_run(&plain).get("lockstep_priority").is_none());
    // A FIFO chain spread over two CPUs is refused, naming the key and the fix.
    let never = sb.path("never");
    let o = run_rig(&[
        "run",
        path_str(&sc),
        "--lockstep-priority",
        "20",
        "--cpu",
        "0,1",
        "--out",
        path_str(&never),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("lockstep_priority = 20") && err.contains("one CPU"),
        "{err}"
    );
    assert!(!never.exists(), "a refused run created {}", never.display());
}

/// One test of this file at a time: a chain under SCHED_FIFO takes its CPU from the
/// processes of another test's chain pinned there under the default scheduler (they would
/// miss their deadlines; docs/architecture.md, "Placement and priority").
fn alone() -> std::sync::MutexGuard<'static, ()> {
    static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Whether this test process may set SCHED_FIFO 10 (as the rig it starts may).
fn node_fifo_allowed() -> bool {
    std::thread::spawn(|| {
        let p = libc::sched_param { sched_priority: 10 };
        // SAFETY: valid param for the calling thread, which ends right after.
        unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) == 0 }
    })
    .join()
    .unwrap_or(false)
}
