//! End-to-end tests of the four-process lockstep rig (issue 4): real processes, each test in
//! its own sandbox (`target/e2e/<test>`) and on its own iceoryx2 prefix, every wait under the
//! harness watchdog. Shortened GP scenarios (`[run] stop_after_days`) keep CI short.
//!
//! Truth:
//! - results: the same scenario run in one process (`rig run --inprocess`), compared byte for
//!   byte (`records.csv`, `guidance.csv`, `result.json` except `wall_s`) and `final_polar` bit
//!   for bit;
//! - faults: the process the test killed (its pid, the signal), the CLOCK_MONOTONIC time of
//!   the kill against the rig's detection stamp, and the in-process records (every recorded
//!   row must be one of them, in order);
//! - schema: `ipc_types::SCHEMA_ATTRIBUTE` of this build and the other build's attribute;
//! - NaN: the wheels' test flag injects exactly one message with a NaN torque.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;

use e2e::*;

/// \[s\] input deadline of the fault tests.
const DEADLINE_S: f64 = 1.0;
/// The detection bound, in input deadlines.
const DETECTION_DEADLINES: f64 = 2.0;
/// Rows of `records.csv` (600 s apart) to wait for before a kill: the run is well under way.
const ROWS_BEFORE_KILL: usize = 30;

struct Rig {
    child: Child,
    out: PathBuf,
    err: PathBuf,
}

impl Rig {
    fn spawn(sb: &Sandbox, name: &str, args: &[&str]) -> Self {
        let out = sb.path(&format!("{name}.stdout"));
        let err = sb.path(&format!("{name}.stderr"));
        let child = rig()
            .args(args)
            .stdout(File::create(&out).expect("stdout file"))
            .stderr(File::create(&err).expect("stderr file"))
            .spawn()
            .expect("spawning rig");
        Self { child, out, err }
    }

    fn wait(&mut self, what: &str) -> std::process::ExitStatus {
        wait_exit(&mut self.child, what)
    }

    fn stderr(&self) -> String {
        read(&self.err)
    }

    fn json(&self) -> serde_json::Value {
        let text = read(&self.out);
        let line = text
            .lines()
            .last()
            .unwrap_or_else(|| panic!("no stdout; stderr:\n{}", self.stderr()));
        serde_json::from_str(line).expect("JSON line")
    }
}

/// `rig run --inprocess` of `sc` into `<sandbox>/<name>`.
fn inprocess(sb: &Sandbox, sc: &Path, name: &str) -> PathBuf {
    let dir = sb.path(name);
    let mut r = Rig::spawn(
        sb,
        name,
        &[
            "run",
            path_str(sc),
            "--inprocess",
            "--json",
            "--out",
            path_str(&dir),
        ],
    );
    let st = r.wait("rig run --inprocess");
    assert!(st.success(), "in-process run failed: {st}\n{}", r.stderr());
    dir
}

/// A successful lockstep run of `sc` into `<sandbox>/<name>`; returns the folder and the JSON.
fn lockstep(sb: &Sandbox, sc: &Path, name: &str, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let dir = sb.path(name);
    let mut args = vec!["run", path_str(sc), "--json", "--out", path_str(&dir)];
    args.extend_from_slice(extra);
    let mut r = Rig::spawn(sb, name, &args);
    let st = r.wait("rig run (lockstep)");
    assert!(st.success(), "lockstep run failed: {st}\n{}", r.stderr());
    (dir, r.json())
}

fn assert_healthy(v: &serde_json::Value) {
    for role in ["plant", "guidance", "attitude", "wheels"] {
        let h = &v["health"][role];
        assert_eq!(h["state"], "Stopping", "{role}: {h}");
        assert_eq!(h["missed_deadlines"], 0, "{role}: {h}");
        assert_eq!(h["lost_messages"], 0, "{role}: {h}");
    }
}

#[test]
fn lockstep_gp_is_bit_identical_to_the_in_process_loop() {
    prepare_tables();
    let sb = Sandbox::new("bit_identical");
    let sc = sb.scenario("gp", "gp.toml", 0.1, &[]);
    let ip = inprocess(&sb, &sc, "inprocess");
    let (ls, v) = lockstep(&sb, &sc, "lockstep", &[]);
    assert_same_run(&ip, &ls);
    assert_healthy(&v);
    for role in ["plant", "guidance", "attitude", "wheels"] {
        assert_eq!(
            v["health"][role]["rejected"],
            serde_json::json!({}),
            "{role}"
        );
    }
    assert_eq!(v["mode"], "lockstep");
    assert!(v["wall_s"].as_f64().is_some_and(|w| w > 0.0));
    let prefix = v["prefix"].as_str().expect("prefix");
    assert!(shm_files(prefix).is_empty(), "{:?}", shm_files(prefix));
}

#[test]
fn nan_telemetry_is_rejected_counted_and_never_integrated() {
    prepare_tables();
    let sb = Sandbox::new("nan");
    let sc = sb.scenario("gp", "gp.toml", 0.1, &[]);
    let ip = inprocess(&sb, &sc, "inprocess");
    let (ls, v) = lockstep(&sb, &sc, "lockstep", &["--inject-nan-at-tick", "100"]);
    // The plant dropped the NaN message and integrated the valid one that followed: the run
    // is still the in-process run, bit for bit.
    assert_same_run(&ip, &ls);
    assert_eq!(
        v["health"]["plant"]["rejected"],
        serde_json::json!({"non-finite": 1})
    );
    assert_eq!(v["health"]["plant"]["lost_messages"], 0);
}

/// A kill -9 of `role` (an external process when `external`) under the wait strategy
/// `wait` (`None`: the default).
fn kill_case(role: &str, external: bool, wait: Option<&str>) {
    prepare_tables();
    let name = format!(
        "kill_{role}{}{}",
        if external { "_external" } else { "" },
        wait.map_or(String::new(), |w| format!("_{w}"))
    );
    let sb = Sandbox::new(&name);
    let sc = sb.scenario("gp", "gp.toml", 5.0, &[]);
    let ip = inprocess(&sb, &sc, "inprocess");
    let ls = sb.path("lockstep");
    let deadline = DEADLINE_S.to_string();
    let mut args = vec![
        "run",
        path_str(&sc),
        "--json",
        "--out",
        path_str(&ls),
        "--deadline-s",
        &deadline,
    ];
    if external {
        args.extend(["--external", role]);
    }
    if let Some(w) = wait {
        args.extend(["--wait", w]);
    }
    let mut r = Rig::spawn(&sb, "lockstep", &args);
    let mut ext = external.then(|| {
        let cmd = wait_until("the rig prints the external command", || {
            external_command(&r.stderr(), role)
        });
        Command::new(&cmd[0])
            .args(&cmd[1..])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(File::create(sb.path("external.stderr")).expect("stderr file"))
            .spawn()
            .expect("starting the external process")
    });
    wait_until("the run is under way", || {
        (read(&ls.join("records.csv")).lines().count() > ROWS_BEFORE_KILL).then_some(())
    });
    let procs = json(&ls.join("processes.json"));
    let pid = match &ext {
        Some(c) => c.id(),
        None => procs["pids"][role].as_u64().expect("pid") as u32,
    };
    let killed_ns = monotonic_ns();
    kill(pid, libc::SIGKILL);
    let st = r.wait("rig after a kill");
    if let Some(c) = ext.as_mut() {
        let _ = wait_exit(c, "the killed external process");
    }
    assert!(!st.success(), "the rig must fail after {role} was killed");
    let f = json(&ls.join("fault.json"));
    assert_eq!(
        f["role"],
        role,
        "fault names the killed service: {f}\n{}",
        r.stderr()
    );
    assert_eq!(f["pid"].as_u64(), Some(u64::from(pid)), "{f}");
    let kind = f["kind"].as_str().expect("kind");
    if external {
        assert!(kind == "node-dead" || kind == "silent", "{f}");
    } else {
        assert_eq!(kind, "died", "{f}");
        assert!(
            f["detail"].as_str().expect("detail").contains("signal 9"),
            "{f}"
        );
    }
    let detected_ns = f["detected_monotonic_ns"].as_u64().expect("stamp");
    let latency_s = detected_ns.saturating_sub(killed_ns) as f64 * 1e-9;
    println!("{name}: detected {latency_s:.3} s after the kill ({kind})");
    assert!(detected_ns >= killed_ns, "detected before the kill? {f}");
    assert!(
        latency_s <= DETECTION_DEADLINES * DEADLINE_S,
        "detected {latency_s} s after the kill, more than {DETECTION_DEADLINES} deadlines of {DEADLINE_S} s"
    );
    assert!(r.stderr().contains("fault:"), "{}", r.stderr());
    // Every record written before the fault is intact: the in-process rows, in order.
    let got = read(&ls.join("records.csv"));
    let want = read(&ip.join("records.csv"));
    let got: Vec<&str> = got.lines().collect();
    assert!(got.len() > ROWS_BEFORE_KILL, "{} rows", got.len());
    assert!(
        got.len() < want.lines().count(),
        "the run was not cut short"
    );
    for (i, (g, w)) in got.iter().zip(want.lines()).enumerate() {
        assert_eq!(*g, w, "records.csv row {i}");
    }
    for (r2, p) in procs["pids"].as_object().expect("pids") {
        if let Some(p) = p.as_u64() {
            assert!(
                !alive(p as u32),
                "{r2} (pid {p}) still running after the rig exited"
            );
        }
    }
    let prefix = procs["prefix"].as_str().expect("prefix");
    assert!(shm_files(prefix).is_empty(), "{:?}", shm_files(prefix));
}

#[test]
fn kill_9_of_the_plant_is_a_named_fault_with_records_kept() {
    kill_case("plant", false, None);
}

#[test]
fn kill_9_of_guidance_is_a_named_fault_with_records_kept() {
    kill_case("guidance", false, None);
}

#[test]
fn kill_9_of_attitude_is_a_named_fault_with_records_kept() {
    kill_case("attitude", false, None);
}

#[test]
fn kill_9_of_the_wheels_is_a_named_fault_with_records_kept() {
    kill_case("wheels", false, None);
}

#[test]
fn kill_9_of_an_external_wheels_process_is_found_dead_and_named() {
    kill_case("wheels", true, None);
}

/// The wheels binary built with `ipc-types/alt-schema` (another schema hash), in its own
/// target folder.
fn alt_schema_wheels() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let target = bin_dir().parent().expect("target").join("e2e-alt-schema");
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        // Debug info off: the build is only for this refusal and costs a minute less.
        let out = Command::new(cargo)
            .current_dir(workspace())
            .env("CARGO_PROFILE_DEV_DEBUG", "0")
            .args([
                "build",
                "--quiet",
                "-p",
                "roles",
                "--bin",
                "wheels",
                "--features",
                "ipc-types/alt-schema",
                "--target-dir",
            ])
            .arg(&target)
            .output()
            .expect("cargo build of the alt-schema wheels");
        assert!(
            out.status.success(),
            "alt-schema build failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        target.join("debug").join("wheels")
    })
}

#[test]
fn a_service_built_with_another_schema_is_refused_naming_both_and_the_right_build_joins() {
    prepare_tables();
    let alt = alt_schema_wheels();
    let sb = Sandbox::new("schema");
    let sc = sb.scenario("gp", "gp.toml", 0.1, &[]);
    let ip = inprocess(&sb, &sc, "inprocess");
    let ls = sb.path("lockstep");
    let mut r = Rig::spawn(
        &sb,
        "lockstep",
        &[
            "run",
            path_str(&sc),
            "--json",
            "--out",
            path_str(&ls),
            "--external",
            "wheels",
        ],
    );
    let cmd = wait_until("the rig prints the external command", || {
        external_command(&r.stderr(), "wheels")
    });
    // The foreign build is refused when it opens the rig's services, with both schemas named.
    let out = Command::new(alt)
        .args(&cmd[1..])
        .stdin(Stdio::null())
        .output()
        .expect("alt-schema wheels");
    let msg = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "refused (exit 4): {msg}");
    let ours = ipc_types::SCHEMA_ATTRIBUTE;
    assert!(
        msg.contains(ours),
        "names this build's schema {ours}: {msg}"
    );
    let other = msg
        .split(|c: char| c.is_whitespace() || c == ',')
        .map(|w| w.trim_end_matches([':', '.', ';']))
        .find(|w| w.starts_with("hil/v") && *w != ours)
        .unwrap_or_else(|| panic!("names the other schema: {msg}"));
    println!("refused: this build {ours}, the other {other}");
    // The rig keeps waiting; the right build, started with the printed command, joins.
    let mut good = Command::new(&cmd[0])
        .args(&cmd[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(File::create(sb.path("wheels.stderr")).expect("stderr file"))
        .spawn()
        .expect("wheels");
    let st = r.wait("rig with an external wheels");
    assert!(st.success(), "{st}\n{}", r.stderr());
    assert!(wait_exit(&mut good, "external wheels").success());
    assert_same_run(&ip, &ls);
    assert_healthy(&r.json());
}

#[test]
fn two_rigs_with_different_prefixes_run_side_by_side_without_cross_talk() {
    prepare_tables();
    let sb = Sandbox::new("two_rigs");
    let a = sb.scenario("a", "gp.toml", 0.2, &[]);
    let b = sb.scenario("b", "gp.toml", 0.2, &[("initial", "xi0_deg", 45.0)]);
    let (ip_a, ip_b) = (inprocess(&sb, &a, "ip_a"), inprocess(&sb, &b, "ip_b"));
    assert_ne!(result_without_wall(&ip_a), result_without_wall(&ip_b));
    let pid = std::process::id();
    let (pa, pb) = (format!("e2eA{pid}_"), format!("e2eB{pid}_"));
    let (la, lb) = (sb.path("ls_a"), sb.path("ls_b"));
    let mut ra = Rig::spawn(
        &sb,
        "ls_a",
        &[
            "run",
            path_str(&a),
            "--json",
            "--out",
            path_str(&la),
            "--prefix",
            &pa,
        ],
    );
    let mut rb = Rig::spawn(
        &sb,
        "ls_b",
        &[
            "run",
            path_str(&b),
            "--json",
            "--out",
            path_str(&lb),
            "--prefix",
            &pb,
        ],
    );
    let (sa, sb_) = (ra.wait("rig A"), rb.wait("rig B"));
    assert!(sa.success(), "{}", ra.stderr());
    assert!(sb_.success(), "{}", rb.stderr());
    assert_same_run(&ip_a, &la);
    assert_same_run(&ip_b, &lb);
    assert_eq!(ra.json()["prefix"], pa.as_str());
    assert_eq!(rb.json()["prefix"], pb.as_str());
}

/// Starts a rig on `sc` (with `extra` arguments), waits until it is under way, then crashes
/// it and its four processes with SIGKILL so that nobody cleans up: the rig is stopped
/// (SIGSTOP) first, its processes are killed, then the rig (a process whose rig dies stops
/// and cleans up by itself); returns the crashed run's prefix.
fn crash_a_rig(sb: &Sandbox, name: &str, sc: &Path, extra: &[&str]) -> String {
    let dir = sb.path(name);
    let mut args = vec!["run", path_str(sc), "--json", "--out", path_str(&dir)];
    args.extend_from_slice(extra);
    let mut r = Rig::spawn(sb, name, &args);
    wait_until("the run is under way", || {
        (read(&dir.join("records.csv")).lines().count() > ROWS_BEFORE_KILL).then_some(())
    });
    kill(r.child.id(), libc::SIGSTOP);
    let procs = json(&dir.join("processes.json"));
    let pids: Vec<u32> = procs["pids"]
        .as_object()
        .expect("pids")
        .values()
        .map(|p| p.as_u64().expect("pid") as u32)
        .collect();
    for &p in &pids {
        if alive(p) {
            kill(p, libc::SIGKILL);
        }
    }
    for &p in &pids {
        wait_until("the killed process is gone", || (!alive(p)).then_some(()));
    }
    kill(r.child.id(), libc::SIGKILL);
    let _ = r.wait("killed rig");
    let prefix = procs["prefix"].as_str().expect("prefix").to_string();
    assert!(
        !shm_files(&prefix).is_empty(),
        "a crash leaves shared memory behind on {prefix}"
    );
    prefix
}

#[test]
fn what_crashed_rigs_left_is_removed_at_the_next_start() {
    prepare_tables();
    let sb = Sandbox::new("stale");
    let long = sb.scenario("long", "gp.toml", 5.0, &[]);
    let short = sb.scenario("short", "gp.toml", 0.1, &[]);
    let prefix = format!("e2eS{}_", std::process::id());
    // One crashed rig on a prefix of its own, one on the default prefix rig<pid>_.
    assert_eq!(
        crash_a_rig(&sb, "crashed", &long, &["--prefix", &prefix]),
        prefix
    );
    let default = crash_a_rig(&sb, "crashed_default", &long, &[]);
    assert!(default.starts_with("rig"), "{default}");
    // The next rig on the first prefix removes its five dead nodes (rig + four roles), and
    // what the crashed default-prefix run left, then runs as usual.
    let ip = inprocess(&sb, &short, "inprocess");
    let (ls, _) = lockstep(&sb, &short, "next", &["--prefix", &prefix]);
    assert_same_run(&ip, &ls);
    let err = read(&sb.path("next.stderr"));
    assert!(err.contains("removed what 5 dead node(s) left"), "{err}");
    assert!(shm_files(&prefix).is_empty(), "{:?}", shm_files(&prefix));
    // Another test's rig may have cleaned the default prefix first; either way it is gone.
    assert!(shm_files(&default).is_empty(), "{:?}", shm_files(&default));
}

/// The result fields of a `runs.jsonl` entry or a `result.json`, without the loop's wall
/// time (the one field that differs between two runs of the same scenario).
fn without_wall(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("wall_s");
    }
    v
}

/// `runs.jsonl` of a campaign folder, by run index.
fn campaign_entries(dir: &Path) -> Vec<serde_json::Value> {
    read(&dir.join("runs.jsonl"))
        .lines()
        .map(|l| serde_json::from_str(l).expect("runs.jsonl line"))
        .collect()
}

#[test]
fn mc_processes_records_each_childs_result_json_and_matches_the_in_process_campaign() {
    // Truth: the run folders' result.json (written by the plant process; the child's stdout
    // is not read), and the same campaign stepped in process (bit-identical but wall_s).
    prepare_tables();
    let sb = Sandbox::new("mc_processes");
    let sc = sb.scenario("mc", "mc.toml", 0.05, &[]);
    let campaign = |name: &str, extra: &[&str]| -> PathBuf {
        let dir = sb.path(name);
        let mut args = vec![
            "mc",
            path_str(&sc),
            "--runs",
            "2",
            "--no-gp",
            "--jobs",
            "1",
            "--json",
            "--no-report",
            "--out",
            path_str(&dir),
        ];
        args.extend_from_slice(extra);
        let mut r = Rig::spawn(&sb, name, &args);
        let st = r.wait(name);
        assert!(st.success(), "{name} failed: {st}\n{}", r.stderr());
        let summary = r.json();
        assert_eq!(summary["completed"], 2, "{summary}\n{}", r.stderr());
        assert_eq!(summary["failed"], 0, "{summary}");
        dir
    };
    let ip = campaign("inprocess", &[]);
    let ps = campaign("processes", &["--processes"]);
    let (ip_e, ps_e) = (campaign_entries(&ip), campaign_entries(&ps));
    assert_eq!(ps_e.len(), 2, "{ps_e:?}");
    for e in &ps_e {
        assert_eq!(e["status"], "ok", "{e}");
        let run_dir = ps.join(e["run_dir"].as_str().expect("run_dir"));
        let file = json(&run_dir.join("result.json"));
        assert_eq!(e["result"], file, "{}", run_dir.display());
        let twin = ip_e
            .iter()
            .find(|x| x["index"] == e["index"])
            .unwrap_or_else(|| panic!("run {} in process", e["index"]));
        assert_eq!(
            without_wall(twin["result"].clone()),
            without_wall(e["result"].clone()),
            "run {}",
            e["index"]
        );
    }
}

/// A process of `lockstep` (`processes.json`), by role.
fn pids_of(run_dir: &Path) -> Vec<(String, u32)> {
    json(&run_dir.join("processes.json"))["pids"]
        .as_object()
        .expect("pids")
        .iter()
        .filter_map(|(r, p)| p.as_u64().map(|p| (r.clone(), p as u32)))
        .collect()
}

/// Issue 12 item 1: SIGSTOP of `role` mid-run (the process still exists, its node is not
/// dead, it only stops answering) is named as that role, not as the neighbour whose input
/// deadline expired first. Truth: the role the test stopped.
/// A SIGSTOP of `role` under the wait strategy `wait` (`None`: the default).
///
/// Guidance answers only at its sampling ticks (every `[guidance] coarse_interval_s`):
/// stopped just after one, nothing waits for it until the next, and at the paper's 2 h
/// (7200 ticks, about 2 s of wall time here) the heartbeat timeout (2 deadlines) and the
/// plant's input deadline (1 deadline after its wait begins) race. With a 10 s interval the
/// plant waits for guidance within 10 ticks of the stop, so the deadline, not the heartbeat,
/// names it, on any machine.
fn stop_case(role: &str, wait: Option<&str>) {
    prepare_tables();
    let sb = Sandbox::new(&format!(
        "sigstop_{role}{}",
        wait.map_or(String::new(), |w| format!("_{w}"))
    ));
    let sampling: &[(&str, &str, f64)] = if role == "guidance" {
        &[("guidance", "coarse_interval_s", 10.0)]
    } else {
        &[]
    };
    let sc = sb.scenario("gp", "gp.toml", 5.0, sampling);
    let ls = sb.path("lockstep");
    let deadline = DEADLINE_S.to_string();
    let mut args = vec![
        "run",
        path_str(&sc),
        "--out",
        path_str(&ls),
        "--deadline-s",
        &deadline,
    ];
    if let Some(w) = wait {
        args.extend(["--wait", w]);
    }
    let mut r = Rig::spawn(&sb, "lockstep", &args);
    wait_until("the run is under way", || {
        (read(&ls.join("records.csv")).lines().count() > ROWS_BEFORE_KILL).then_some(())
    });
    let pids = pids_of(&ls);
    let pid = pids.iter().find(|(r, _)| r == role).expect("pid").1;
    let stopped_ns = monotonic_ns();
    kill(pid, libc::SIGSTOP);
    let st = r.wait("rig after a SIGSTOP");
    if alive(pid) {
        kill(pid, libc::SIGKILL); // the rig kills it; never leave a stopped process
    }
    let err = r.stderr();
    assert_eq!(st.code(), Some(1), "{err}");
    let f = json(&ls.join("fault.json"));
    assert_eq!(f["role"], role, "the stopped role is named: {f}\n{err}");
    assert_eq!(f["pid"].as_u64(), Some(u64::from(pid)), "{f}");
    assert_eq!(f["kind"], "silent", "{f}");
    let detail = f["detail"].as_str().expect("detail");
    assert!(
        detail.contains("stopped answering") && detail.contains(&format!("for {role}")),
        "{f}"
    );
    let line = err
        .lines()
        .find(|l| l.starts_with("rig: error: fault:"))
        .unwrap_or_else(|| panic!("no fault line:\n{err}"));
    assert!(
        line.starts_with(&format!(
            "rig: error: fault: {role} (pid {pid}) silent: stopped answering"
        )),
        "{line}"
    );
    let latency_s = f["detected_monotonic_ns"]
        .as_u64()
        .expect("stamp")
        .saturating_sub(stopped_ns) as f64
        * 1e-9;
    println!("sigstop {role}: named {latency_s:.3} s after the stop: {line}");
    // Issue 12 item 11: the fault's tick is the run's last tick, not a heartbeat (hundreds
    // of ticks) behind it. Truth: the processes' own fault lines, "<role>: fault at tick N"
    // (the last tick each handled); the last data message is of the newest such tick or of
    // the next one (a state the plant published that was not answered).
    let handled = err
        .lines()
        .filter_map(|l| {
            l.split_once(": fault at tick ")?
                .1
                .split(':')
                .next()?
                .parse::<u64>()
                .ok()
        })
        .max()
        .unwrap_or_else(|| panic!("no process fault line:\n{err}"));
    let tick = f["tick"].as_u64().expect("tick");
    assert!(tick == handled || tick == handled + 1, "{f}\n{err}");
    assert!(line.contains(&format!("(run at tick {tick})")), "{line}");
    assert_gone_and_clean(&ls, pids.iter().map(|(_, p)| *p));
}

#[test]
fn sigstop_of_the_plant_names_the_plant() {
    stop_case("plant", None);
}

#[test]
fn sigstop_of_guidance_names_guidance() {
    stop_case("guidance", None);
}

#[test]
fn sigstop_of_attitude_names_attitude() {
    stop_case("attitude", None);
}

#[test]
fn sigstop_of_the_wheels_names_the_wheels() {
    stop_case("wheels", None);
}

/// Issue 12 item 2: after a kill -9 of the rig, every process it started stops by itself
/// (parent-death signal) and so does an external one (it watches `--rig-pid` in its
/// waits, exit 5); the last of them removes what the rig left, so nothing of the prefix
/// stays in `/dev/shm`. Truth: the processes' existence and exit status, the prefix's files.
#[test]
fn a_killed_rig_takes_its_processes_and_its_shared_memory_with_it() {
    prepare_tables();
    let sb = Sandbox::new("rig_killed");
    let sc = sb.scenario("gp", "gp.toml", 5.0, &[]);
    let ls = sb.path("lockstep");
    let prefix = format!("e2eK{}_", std::process::id());
    let args = [
        "run",
        path_str(&sc),
        "--out",
        path_str(&ls),
        "--prefix",
        &prefix,
        "--external",
        "wheels",
    ];
    let mut r = Rig::spawn(&sb, "lockstep", &args);
    let cmd = wait_until("the rig prints the external command", || {
        external_command(&r.stderr(), "wheels")
    });
    assert!(cmd.iter().any(|a| a == "--rig-pid"), "{cmd:?}");
    let mut ext = Command::new(&cmd[0])
        .args(&cmd[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(File::create(sb.path("external.stderr")).expect("stderr file"))
        .spawn()
        .expect("starting the external wheels");
    wait_until("the run is under way", || {
        (read(&ls.join("records.csv")).lines().count() > ROWS_BEFORE_KILL).then_some(())
    });
    let pids = pids_of(&ls);
    assert_eq!(pids.len(), 3, "{pids:?}");
    let killed_ns = monotonic_ns();
    kill(r.child.id(), libc::SIGKILL);
    let _ = r.wait("the killed rig");
    for (role, p) in &pids {
        wait_until(&format!("{role} (pid {p}) stops without its rig"), || {
            (!alive(*p)).then_some(())
        });
    }
    let st = wait_exit(&mut ext, "the external wheels without its rig");
    let gone_s = monotonic_ns().saturating_sub(killed_ns) as f64 * 1e-9;
    println!("rig killed: its processes were gone {gone_s:.3} s later");
    let ext_err = read(&sb.path("external.stderr"));
    // 5: it saw the rig gone (`--rig-pid`), or the rig's control port found dead.
    assert_eq!(st.code(), Some(5), "external wheels: {st}\n{ext_err}");
    wait_until("the prefix's shared memory is removed", || {
        shm_files(&prefix).is_empty().then_some(())
    });
}

/// Issue 12 item 8: an `--external` role nobody starts is named when the rig's start
/// timeout expires; the processes the rig started wait longer than the rig, so none of
/// them is blamed first. Truth: the role left external.
#[test]
fn a_missing_external_role_is_named_not_the_plant() {
    prepare_tables();
    let sb = Sandbox::new("external_missing");
    let sc = sb.scenario("gp", "gp.toml", 0.1, &[]);
    let ls = sb.path("lockstep");
    let args = [
        "run",
        path_str(&sc),
        "--out",
        path_str(&ls),
        "--external",
        "wheels",
        "--start-timeout-s",
        "3",
    ];
    let mut r = Rig::spawn(&sb, "lockstep", &args);
    let st = r.wait("rig waiting for a missing external role");
    let err = r.stderr();
    assert_eq!(st.code(), Some(1), "{err}");
    let f = json(&ls.join("fault.json"));
    assert_eq!(f["role"], "wheels", "{f}\n{err}");
    assert_eq!(f["kind"], "silent", "{f}");
    assert!(
        err.lines().any(|l| l.starts_with(
            "rig: error: fault: wheels silent: no heartbeat within 3 s (wheels: start the external process"
        )),
        "{err}"
    );
    let pids = pids_of(&ls);
    assert!(pids.iter().all(|(role, _)| role != "wheels"), "{pids:?}");
    assert_gone_and_clean(&ls, pids.iter().map(|(_, p)| *p));
}

// Every wait strategy detects a dead or a stopped neighbour within the same bound (issue
// 13): the default (yield) is covered above, block and backoff here.

#[test]
fn kill_9_of_attitude_under_blocking_waits_is_a_named_fault() {
    kill_case("attitude", false, Some("block"));
}

#[test]
fn kill_9_of_the_wheels_under_backoff_waits_is_a_named_fault() {
    kill_case("wheels", false, Some("backoff"));
}

#[test]
fn sigstop_of_the_plant_under_backoff_waits_names_the_plant() {
    stop_case("plant", Some("backoff"));
}

#[test]
fn sigstop_of_attitude_under_blocking_waits_names_attitude() {
    stop_case("attitude", Some("block"));
}
