//! End-to-end tests of a role on a target computer over Zenoh (issue 14): the real `rig`,
//! the role binaries and `hil-link` (the rig side's bridge and the target side, `hil-link
//! serve`, in separate processes with separate iceoryx2 prefixes, joined over 127.0.0.1 by
//! `--remote-loopback`, or by hand for the schema refusal).
//!
//! Truth:
//! - results: the same scenario in one process (`rig run --inprocess`), byte for byte
//!   (`records.csv`, `guidance.csv`, `result.json` but `wall_s`) and `final_polar` bit for bit;
//! - the link cut: the target side the test killed (`processes.json`'s `loopback_targets`),
//!   the CLOCK_MONOTONIC time of the kill against the rig's detection stamp, the in-process
//!   records (every row written must be one of them, in order);
//! - the refusal: this build's `ipc_types::SCHEMA_ATTRIBUTE` and the attribute the test's
//!   target pretends to have.
//!
//! Speed figures are printed, never asserted.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use e2e::*;

/// \[s\] input deadline of the link-cut test.
const DEADLINE_S: f64 = 1.0;
/// The detection bound, in input deadlines.
const DETECTION_DEADLINES: f64 = 2.0;

fn hil_link() -> PathBuf {
    let p = bin_dir().join("hil-link");
    assert!(p.is_file(), "{} missing", p.display());
    p
}

struct Run {
    child: Child,
    out: PathBuf,
    err: PathBuf,
}

impl Run {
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

    fn finish(mut self, what: &str) -> (std::process::ExitStatus, String, String) {
        let st = wait_exit(&mut self.child, what);
        (st, read(&self.out), read(&self.err))
    }
}

fn last_json(stdout: &str, stderr: &str) -> serde_json::Value {
    let line = stdout
        .lines()
        .last()
        .unwrap_or_else(|| panic!("no stdout; stderr:\n{stderr}"));
    serde_json::from_str(line).expect("JSON line")
}

/// `rig run FILE --json --out <sandbox>/<name> EXTRA`, which must succeed.
fn run_ok(sb: &Sandbox, sc: &Path, name: &str, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let dir = sb.path(name);
    let mut args = vec!["run", path_str(sc), "--json", "--out", path_str(&dir)];
    args.extend_from_slice(extra);
    let (st, out, err) = Run::spawn(sb, name, &args).finish(name);
    assert!(st.success(), "{name} failed: {st}\n{err}");
    (dir, last_json(&out, &err))
}

fn us_per_tick(v: &serde_json::Value) -> f64 {
    v["wall_s"].as_f64().expect("wall_s") * 1e6 / v["ticks"].as_f64().expect("ticks")
}

/// A remote `role` over the loopback link flies the in-process run bit for bit.
fn remote_case(role: &str) {
    prepare_tables();
    let sb = Sandbox::new(&format!("remote_{role}"));
    // 0.1 day: 8640 ticks with two guidance updates (at 0 and 2 h), so the command and a
    // sampling-tick wait cross the link too.
    let sc = sb.scenario("gp", "gp.toml", 0.1, &[]);
    let (ip, _) = run_ok(&sb, &sc, "inprocess", &["--inprocess"]);
    let (local, lv) = run_ok(&sb, &sc, "local", &[]);
    let (remote, v) = run_ok(&sb, &sc, "remote", &["--remote", role, "--remote-loopback"]);
    assert_same_run(&ip, &remote);
    assert_same_run(&ip, &local);
    assert_eq!(v["remote_roles"], serde_json::json!([role]), "{v}");
    for r in ["plant", "guidance", "attitude", "wheels"] {
        let h = &v["health"][r];
        assert_eq!(h["state"], "Stopping", "{r}: {h}");
        assert_eq!(h["missed_deadlines"], 0, "{r}: {h}");
        assert_eq!(h["lost_messages"], 0, "{r}: {h}");
        assert_eq!(h["rejected"], serde_json::json!({}), "{r}: {h}");
    }
    let lat = &v["link_latency_us"][role];
    let ticks = v["ticks"].as_u64().expect("ticks");
    // Target → rig carries every output. Rig → target carries every state for attitude
    // (the chain waits for its torque each tick, plus the commands); for guidance, which the
    // chain waits for only at sampling ticks, the bridge's subscriber (buffer 4, oldest
    // overwritten, as for the local guidance) may skip states in between, never the newest.
    let to_target = lat["to_target"]["count"].as_u64().expect("count");
    let to_rig = lat["to_rig"]["count"].as_u64().expect("count");
    let intervals = v["guidance_intervals"].as_u64().expect("intervals");
    if role == "attitude" {
        assert!(to_target >= ticks + intervals, "{lat}");
        assert_eq!(to_rig, ticks, "{lat}");
    } else {
        assert!(to_target >= intervals && to_target <= ticks, "{lat}");
        assert_eq!(to_rig, intervals, "{lat}");
    }
    let link = json(&remote.join(format!("link-{role}.json")));
    assert_eq!(link["rejected_here"]["size"], 0, "{link}");
    assert_eq!(link["lost"], false, "{link}");
    let rtt = &v["zenoh_rtt_us"];
    println!(
        "remote {role}: {:.1} us/tick (all local, same scenario: {:.1} us/tick); link rig->target p50 {} p99 {} us, target->rig p50 {} p99 {} us; plain zenoh RTT p50 {} p99 {} us",
        us_per_tick(&v),
        us_per_tick(&lv),
        lat["to_target"]["p50"],
        lat["to_target"]["p99"],
        lat["to_rig"]["p50"],
        lat["to_rig"]["p99"],
        rtt["p50"],
        rtt["p99"]
    );
    let prefix = v["prefix"].as_str().expect("prefix");
    assert!(shm_files(prefix).is_empty(), "{:?}", shm_files(prefix));
}

#[test]
fn remote_attitude_over_the_loopback_link_is_bit_identical_to_the_in_process_loop() {
    remote_case("attitude");
}

#[test]
fn remote_guidance_over_the_loopback_link_is_bit_identical_to_the_in_process_loop() {
    remote_case("guidance");
}

#[test]
fn killing_the_target_side_is_a_fault_of_the_remote_role_within_two_deadlines() {
    let (f, _) = target_fault_case("remote_link_cut", libc::SIGKILL);
    assert_eq!(f["kind"], "faulted", "{f}");
    let detail = f["detail"].as_str().expect("detail");
    assert!(
        detail.contains("attitude: link to the remote target lost"),
        "{f}"
    );
}

/// A target side frozen (SIGSTOP: a hung target computer) is named as the remote role
/// within 2 deadlines too: the plant's wait for telemetry expires first, and the rig
/// goes up the chain to attitude, silent or with its link lost, whichever it sees first.
#[test]
fn a_frozen_target_side_is_named_as_the_remote_role_within_two_deadlines() {
    let (f, err) = target_fault_case("remote_frozen", libc::SIGSTOP);
    let detail = f["detail"].as_str().expect("detail");
    assert!(
        (f["kind"] == "silent" && detail.contains("stopped answering"))
            || (f["kind"] == "faulted" && detail.contains("link to the remote target lost")),
        "{f}\n{err}"
    );
}

/// Flies 5 s of gp.toml with attitude remote (deadline 1 s), sends `signal` to the target
/// side once records are being written, and checks what both cases share: the fault names
/// attitude (the bridge's process) within 2 deadlines, every record written is the
/// in-process one, no process and no shared-memory file is left. Returns `fault.json` and
/// the rig's stderr.
fn target_fault_case(name: &str, signal: i32) -> (serde_json::Value, String) {
    prepare_tables();
    let sb = Sandbox::new(name);
    let sc = sb.scenario("gp", "gp.toml", 5.0, &[]);
    let (ip, _) = run_ok(&sb, &sc, "inprocess", &["--inprocess"]);
    let ls = sb.path("remote");
    let deadline = DEADLINE_S.to_string();
    let r = Run::spawn(
        &sb,
        "remote",
        &[
            "run",
            path_str(&sc),
            "--json",
            "--out",
            path_str(&ls),
            "--deadline-s",
            &deadline,
            "--remote",
            "attitude",
            "--remote-loopback",
        ],
    );
    wait_until("the run is under way", || {
        (read(&ls.join("records.csv")).lines().count() > 6).then_some(())
    });
    let procs = json(&ls.join("processes.json"));
    let target = procs["loopback_targets"]["attitude"]
        .as_u64()
        .expect("the target's pid") as u32;
    let bridge = procs["pids"]["attitude"].as_u64().expect("bridge pid") as u32;
    let killed_ns = monotonic_ns();
    kill(target, signal);
    let (st, out, err) = r.finish("rig after the signal to the target");
    assert!(
        !st.success(),
        "the rig must fail when the target is lost\n{err}"
    );
    let f = json(&ls.join("fault.json"));
    assert_eq!(
        f["role"], "attitude",
        "the fault names the remote role: {f}\n{err}"
    );
    let detail = f["detail"].as_str().expect("detail");
    assert_eq!(f["pid"].as_u64(), Some(u64::from(bridge)), "{f}");
    let detected_ns = f["detected_monotonic_ns"].as_u64().expect("stamp");
    assert!(detected_ns >= killed_ns, "detected before the kill? {f}");
    let latency_s = (detected_ns - killed_ns) as f64 * 1e-9;
    println!("{name}: detected {latency_s:.3} s after signal {signal}: {detail}");
    assert!(
        latency_s <= DETECTION_DEADLINES * DEADLINE_S,
        "detected {latency_s} s after the kill, more than {DETECTION_DEADLINES} deadlines of {DEADLINE_S} s"
    );
    let v = last_json(&out, &err);
    assert_eq!(v["fault"]["role"], "attitude", "{v}");
    let link = json(&ls.join("link-attitude.json"));
    assert_eq!(link["lost"], true, "{link}");
    // Every record written before the cut is intact: the in-process rows, in order.
    let got = read(&ls.join("records.csv"));
    let want = read(&ip.join("records.csv"));
    let got: Vec<&str> = got.lines().collect();
    assert!(
        got.len() > 6 && got.len() < want.lines().count(),
        "{} rows",
        got.len()
    );
    for (i, (g, w)) in got.iter().zip(want.lines()).enumerate() {
        assert_eq!(*g, w, "records.csv row {i}");
    }
    for (r2, p) in procs["pids"].as_object().expect("pids") {
        if let Some(p) = p.as_u64() {
            assert!(!alive(p as u32), "{r2} (pid {p}) still running");
        }
    }
    // The target side too, stopped or not, and the role it ran.
    assert!(!alive(target), "the target side (pid {target}) still running");
    let prefix = procs["prefix"].as_str().expect("prefix");
    assert!(shm_files(prefix).is_empty(), "{:?}", shm_files(prefix));
    (f, err)
}

#[test]
fn a_target_of_another_wire_contract_is_refused_naming_both_hashes() {
    prepare_tables();
    let sb = Sandbox::new("remote_schema");
    let sc = sb.scenario("gp", "gp.toml", 0.01, &[]);
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").expect("a free port");
        l.local_addr().expect("address").port()
    };
    let listen = format!("tcp/127.0.0.1:{port}");
    let dir = sb.path("rig");
    let r = Run::spawn(
        &sb,
        "rig",
        &[
            "run",
            path_str(&sc),
            "--json",
            "--out",
            path_str(&dir),
            "--remote",
            "attitude",
            "--listen",
            &listen,
            "--start-timeout-s",
            "60",
        ],
    );
    let other = "hil/v1/0123456789abcdef";
    assert_ne!(other, ipc_types::SCHEMA_ATTRIBUTE);
    let target_err = sb.path("target.stderr");
    let mut target = Command::new(hil_link())
        .args(["serve", "--role", "attitude", "--connect", &listen])
        .args(["--pretend-schema", other, "--start-timeout-s", "60"])
        .arg("--work-dir")
        .arg(sb.path("target"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(File::create(&target_err).expect("stderr file"))
        .spawn()
        .expect("hil-link serve");
    let tst = wait_exit(&mut target, "the refused target");
    let terr = read(&target_err);
    assert_eq!(tst.code(), Some(4), "refused: exit 4\n{terr}");
    assert!(
        terr.contains(other) && terr.contains(ipc_types::SCHEMA_ATTRIBUTE),
        "the target's line names both contracts:\n{terr}"
    );
    let (st, _, err) = r.finish("the rig with a refused target");
    assert!(!st.success(), "{err}");
    let f = json(&dir.join("fault.json"));
    assert_eq!(f["role"], "attitude", "{f}");
    assert!(
        err.contains(other) && err.contains(ipc_types::SCHEMA_ATTRIBUTE),
        "the rig side's line names both contracts:\n{err}"
    );
    assert!(
        !sb.path("target").join("roles.toml").exists(),
        "a refused target got the role file"
    );
}
