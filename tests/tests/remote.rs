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
/// The issue's detection bound, in input deadlines.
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
    let remote = sb.path("remote");
    let (st, out, err) = Run::spawn(
        &sb,
        "remote",
        &[
            "run",
            path_str(&sc),
            "--json",
            "--out",
            path_str(&remote),
            "--remote",
            role,
            "--remote-loopback",
        ],
    )
    .finish("remote");
    assert!(st.success(), "remote failed: {st}\n{err}");
    let v = last_json(&out, &err);
    // Which target side ran: attitude inside hil-link serve's Zenoh process, guidance as
    // its binary behind an iceoryx2 mirror (serve's log lines).
    let path = if role == "attitude" {
        "the role runs in this process"
    } else {
        "started pid"
    };
    assert!(err.contains(path), "expected `{path}` in the log:\n{err}");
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
    assert!(
        !alive(target),
        "the target side (pid {target}) still running"
    );
    let prefix = procs["prefix"].as_str().expect("prefix");
    assert!(shm_files(prefix).is_empty(), "{:?}", shm_files(prefix));
    (f, err)
}

/// `hil-link serve --role attitude --connect ENDPOINT --work-dir <sandbox>/NAME EXTRA`, its
/// stderr in the sandbox.
fn spawn_serve(
    sb: &Sandbox,
    name: &str,
    flag: &str,
    endpoint: &str,
    extra: &[&str],
) -> (Child, PathBuf) {
    let err = sb.path(&format!("{name}.stderr"));
    let child = Command::new(hil_link())
        .args(["serve", "--role", "attitude", flag, endpoint])
        .args(extra)
        .arg("--work-dir")
        .arg(sb.path(name))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(File::create(&err).expect("stderr file"))
        .spawn()
        .expect("hil-link serve");
    (child, err)
}

#[test]
fn the_attitude_binary_behind_an_iceoryx2_mirror_flies_the_same_run_as_the_embedded_role() {
    // Truth: the in-process run. `hil-link serve --process` takes the other target path for
    // attitude (the role's binary in a prefix of the target's own, as guidance and real
    // time always do); both paths must fly the in-process run bit for bit.
    prepare_tables();
    let sb = Sandbox::new("remote_process_path");
    let sc = sb.scenario("gp", "gp.toml", 0.02, &[]);
    let (ip, _) = run_ok(&sb, &sc, "inprocess", &["--inprocess"]);
    let endpoint = free_endpoint();
    let dir = sb.path("rig");
    let r = rig_listening(&sb, &sc, &dir, &endpoint, &["--start-timeout-s", "60"]);
    let (mut target, target_err) =
        spawn_serve(&sb, "target", "--connect", &endpoint, &["--process"]);
    let tst = wait_exit(&mut target, "hil-link serve --process");
    let terr = read(&target_err);
    assert!(tst.success(), "{tst}\n{terr}");
    assert!(
        terr.contains("started pid"),
        "the role's binary ran:\n{terr}"
    );
    let (st, _, err) = r.finish("the rig with a --process target");
    assert!(st.success(), "{st}\n{err}");
    assert_same_run(&ip, &dir);
}

/// Puts `n` rounds of garbage on this build's state key through a Zenoh peer connected to
/// `endpoint`: each round one payload of the wrong size and one of the right size with
/// every byte 0xff (NaN fields, out-of-range integers), 20 ms apart.
fn spawn_garbage(sb: &Sandbox, endpoint: &str, n: u32) -> Child {
    let size = std::mem::size_of::<ipc_types::PlantState>();
    let key = format!("{}/plant/state", ipc_types::SCHEMA_ATTRIBUTE);
    let script = format!(
        r#"
import json, time, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"peer"')
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("connect/endpoints", json.dumps(["{endpoint}"]))
s = zenoh.open(c)
p = s.declare_publisher("{key}")
time.sleep(0.3)
for i in range({n}):
    p.put(b"garbage")
    p.put(bytes([255]) * {size})
    time.sleep(0.02)
s.close()
"#
    );
    python3()
        .args(["-c", &script])
        .stdout(Stdio::null())
        .stderr(File::create(sb.path("garbage.stderr")).expect("stderr file"))
        .spawn()
        .expect("python3 garbage")
}

#[test]
fn garbage_on_the_state_key_is_refused_and_counted_by_the_embedded_target_and_changes_nothing() {
    // Truth: the in-process run (what the target steps on), and the number of payloads
    // the test put (the target counts every one it received, by kind; the link may join
    // late and miss the first ones, never count more).
    prepare_tables();
    let sb = Sandbox::new("remote_garbage");
    let sc = sb.scenario("gp", "gp.toml", 0.1, &[]);
    let (ip, _) = run_ok(&sb, &sc, "inprocess", &["--inprocess"]);
    // The target listens; the rig side and the garbage peer connect to it.
    let endpoint = free_endpoint();
    let (mut target, target_err) = spawn_serve(
        &sb,
        "target",
        "--listen",
        &endpoint,
        &["--start-timeout-s", "60"],
    );
    let dir = sb.path("rig");
    let mut args = vec!["run", path_str(&sc), "--json", "--out", path_str(&dir)];
    args.extend(["--remote", "attitude", "--connect", &endpoint]);
    let r = Run::spawn(&sb, "rig", &args);
    let rounds = 100;
    let mut g = spawn_garbage(&sb, &endpoint, rounds);
    let gst = wait_exit(&mut g, "the garbage peer");
    assert!(gst.success(), "{}", read(&sb.path("garbage.stderr")));
    let (st, out, err) = r.finish("the rig with garbage on the link");
    let tst = wait_exit(&mut target, "hil-link serve");
    let terr = read(&target_err);
    assert!(st.success(), "{st}\n{err}\n{terr}");
    assert!(tst.success(), "{tst}\n{terr}");
    assert!(terr.contains("the role runs in this process"), "{terr}");
    assert_same_run(&ip, &dir);
    let link = json(&dir.join("link-attitude.json"));
    let got = &link["rejected_on_target"];
    let size = got["size"].as_u64().expect("size");
    let invalid: u64 = got["invalid"]
        .as_array()
        .expect("invalid")
        .iter()
        .map(|x| x.as_u64().expect("count"))
        .sum();
    assert!(size >= 1 && size <= rounds as u64, "{link}");
    assert!(invalid >= 1 && invalid <= rounds as u64, "{link}");
    let v = last_json(&out, &err);
    assert_eq!(v["health"]["attitude"]["missed_deadlines"], 0, "{v}");
    println!("garbage: {size} wrong-size and {invalid} invalid states refused by the target; run unchanged");
}

#[test]
fn a_target_of_another_wire_contract_is_refused_naming_both_hashes() {
    prepare_tables();
    let sb = Sandbox::new("remote_schema");
    let sc = sb.scenario("gp", "gp.toml", 0.01, &[]);
    let listen = free_endpoint();
    let dir = sb.path("rig");
    let r = rig_listening(&sb, &sc, &dir, &listen, &["--start-timeout-s", "60"]);
    let other = "hil/v1/0123456789abcdef";
    assert_ne!(other, ipc_types::SCHEMA_ATTRIBUTE);
    let (mut target, target_err) = spawn_serve(
        &sb,
        "target",
        "--connect",
        &listen,
        &["--pretend-schema", other, "--start-timeout-s", "60"],
    );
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

// ---------------------------------------------------------------------------------------
// A client in another language: the Python attitude target (issue 14, item 7)
// ---------------------------------------------------------------------------------------

/// `services/link/python/attitude_target.py`: the attitude role in Python over
/// `eclipse-zenoh`, written from docs/wire.md and the formulas of `services/attitude`.
fn python_target() -> PathBuf {
    workspace().join("services/link/python/attitude_target.py")
}

/// `python3`, checked to import `zenoh` (CI installs `eclipse-zenoh==1.10.2`); one clear
/// failure otherwise.
fn python3() -> Command {
    let ok = Command::new("python3")
        .args(["-c", "import zenoh"])
        .stdin(Stdio::null())
        .output();
    match ok {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "the Python target needs the eclipse-zenoh package: `python3 -c \"import zenoh\"` failed ({}); install it with `pip install eclipse-zenoh==1.10.2`\n{}",
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => panic!(
            "the Python target needs python3 with eclipse-zenoh==1.10.2: python3 not found ({e})"
        ),
    }
    let mut c = Command::new("python3");
    c.stdin(Stdio::null());
    c
}

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("a free port");
    format!("tcp/127.0.0.1:{}", l.local_addr().expect("address").port())
}

/// `rig run SC --json --out DIR --remote attitude --listen ENDPOINT` and `extra`: the rig
/// side waiting for a target the test starts.
fn rig_listening(sb: &Sandbox, sc: &Path, dir: &Path, endpoint: &str, extra: &[&str]) -> Run {
    let mut args = vec![
        "run",
        path_str(sc),
        "--json",
        "--out",
        path_str(dir),
        "--remote",
        "attitude",
        "--listen",
        endpoint,
    ];
    args.extend_from_slice(extra);
    Run::spawn(sb, "rig", &args)
}

/// The Python target started against the rig side at `endpoint`, its stderr in the sandbox.
fn spawn_python(sb: &Sandbox, name: &str, endpoint: &str, extra: &[&str]) -> (Child, PathBuf) {
    let err = sb.path(&format!("{name}.stderr"));
    let child = python3()
        .arg(python_target())
        .args(["--connect", endpoint])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(File::create(&err).expect("stderr file"))
        .spawn()
        .expect("python3 attitude_target.py");
    (child, err)
}

#[test]
fn the_python_target_s_layout_and_schema_are_this_build_s_and_its_unit_tests_pass() {
    // Truth: ipc_types's own layouts (offset_of!, size_of) and SCHEMA_ATTRIBUTE. The
    // Python program hard-codes the contract it was written against; this is where a
    // change of the contract finds it out of date.
    use ipc_types::schema::{layout_of, TypeLayout};
    use ipc_types::{GuidanceCommand, Header, Heartbeat, PlantState, RunControl, TorqueCommand};
    let out = python3()
        .arg(python_target())
        .arg("--print-layout")
        .output()
        .expect("attitude_target.py --print-layout");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(
        v["schema"],
        ipc_types::SCHEMA_ATTRIBUTE,
        "the Python target's contract"
    );
    let check = |name: &str, l: TypeLayout| {
        let t = &v["types"][name];
        assert_eq!(t["size"].as_u64(), Some(l.size as u64), "{name} size");
        let want: Vec<serde_json::Value> = l
            .fields
            .iter()
            .map(|f| serde_json::json!([f.name, f.offset, f.size]))
            .collect();
        assert_eq!(
            t["fields"].as_array().expect("fields"),
            &want,
            "{name} fields"
        );
    };
    check("hil::Header", layout_of::<Header>());
    check("hil::PlantState", layout_of::<PlantState>());
    check("hil::GuidanceCommand", layout_of::<GuidanceCommand>());
    check("hil::TorqueCommand", layout_of::<TorqueCommand>());
    check("hil::Heartbeat", layout_of::<Heartbeat>());
    check("hil::RunControl", layout_of::<RunControl>());
    let t = python3()
        .arg(workspace().join("services/link/python/test_attitude_target.py"))
        .output()
        .expect("test_attitude_target.py");
    assert!(
        t.status.success(),
        "the Python target's unit tests failed:\n{}",
        String::from_utf8_lossy(&t.stderr)
    );
}

/// The bits of a CSV cell written by the rig (`{:e}`, shortest round trip) or by Python
/// (`repr`): the f64 it parses to.
fn bits(cell: &str) -> u64 {
    cell.parse::<f64>()
        .unwrap_or_else(|e| panic!("`{cell}`: {e}"))
        .to_bits()
}

#[test]
fn a_python_attitude_target_flies_the_rust_role_s_run_bit_for_bit() {
    // Truth: the same scenario in one process with the Rust attitude role (`--inprocess`),
    // recorded every tick. The bound is zero, derived, not chosen: the Python law performs
    // the Rust law's IEEE-754 double operations in the Rust order (nalgebra's 3x3 products
    // summed left to right, its cross product and norms, eq. 46's gains as
    // ((0.5·ω)·ω)·I), and sin, cos, atan2 and sqrt come from the same C library, so each
    // torque is the same double; the rest of the loop is the rig's own. Any one-ulp
    // difference of a torque would show in the body rates and so in records.csv.
    prepare_tables();
    let sb = Sandbox::new("remote_python");
    let sc = sb.scenario("gp", "gp.toml", 0.1, &[("run", "record_every_s", 1.0)]);
    let (ip, iv) = run_ok(&sb, &sc, "inprocess", &["--inprocess"]);
    let endpoint = free_endpoint();
    let dir = sb.path("python");
    let log = sb.path("python-torques.csv");
    let r = rig_listening(&sb, &sc, &dir, &endpoint, &[]);
    let (mut py, py_err) =
        spawn_python(&sb, "python", &endpoint, &["--torque-log", path_str(&log)]);
    let (st, out, err) = r.finish("the rig with the Python target");
    let pst = wait_exit(&mut py, "the Python target");
    let perr = read(&py_err);
    assert!(
        st.success(),
        "rig failed: {st}\n{err}\nPython target:\n{perr}"
    );
    assert!(pst.success(), "the Python target failed: {pst}\n{perr}");
    let v = last_json(&out, &err);
    assert_same_run(&ip, &dir);
    // Torque by torque: the Python command of tick k against the Rust role's torque in the
    // in-process records (ideal wheels apply the command as it is, 0.5 N m bound).
    let recs = read(&ip.join("records.csv"));
    let mut lines = recs.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let mx = head.iter().position(|c| *c == "mx_nm").expect("mx_nm");
    let rust: Vec<[u64; 3]> = lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            [bits(c[mx]), bits(c[mx + 1]), bits(c[mx + 2])]
        })
        .collect();
    let logged = read(&log);
    let python: Vec<(u64, [u64; 3])> = logged
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[0].parse().expect("tick"),
                [bits(c[2]), bits(c[3]), bits(c[4])],
            )
        })
        .collect();
    let ticks = v["ticks"].as_u64().expect("ticks");
    assert_eq!(python.len() as u64, ticks, "one torque per tick");
    assert_eq!(rust.len() as u64, ticks, "records every tick");
    let nonzero = rust
        .iter()
        .filter(|t| t.iter().any(|b| *b << 1 != 0))
        .count();
    assert!(nonzero as u64 > ticks / 2, "the torques are not all zero");
    for (k, (tick, p)) in python.iter().enumerate() {
        assert_eq!(*tick, k as u64);
        assert_eq!(
            *p, rust[k],
            "tick {k}: Python torque {p:?} against the Rust role's {:?} (bits)",
            rust[k]
        );
    }
    assert_eq!(v["remote_roles"], serde_json::json!(["attitude"]), "{v}");
    let h = &v["health"]["attitude"];
    assert_eq!(h["state"], "Stopping", "{h}");
    assert_eq!(h["missed_deadlines"], 0, "{h}");
    assert_eq!(h["lost_messages"], 0, "{h}");
    assert_eq!(h["rejected"], serde_json::json!({}), "{h}");
    let lat = &v["link_latency_us"]["attitude"];
    let intervals = v["guidance_intervals"].as_u64().expect("intervals");
    assert_eq!(lat["to_rig"]["count"].as_u64(), Some(ticks), "{lat}");
    assert!(
        lat["to_target"]["count"].as_u64().expect("count") >= ticks + intervals,
        "{lat}"
    );
    let link = json(&dir.join("link-attitude.json"));
    assert_eq!(link["lost"], false, "{link}");
    assert_eq!(link["rejected_here"]["size"], 0, "{link}");
    println!(
        "Python attitude target: {:.1} us/tick (in process, Rust role: {:.1} us/tick); link rig->target p50 {} p99 {} us, target->rig p50 {} p99 {} us; {}",
        us_per_tick(&v),
        us_per_tick(&iv),
        lat["to_target"]["p50"],
        lat["to_target"]["p99"],
        lat["to_rig"]["p50"],
        lat["to_rig"]["p99"],
        perr.lines().find(|l| l.contains("ticks in")).unwrap_or("")
    );
}

#[test]
fn killing_the_python_target_is_a_fault_of_the_attitude_role_within_two_deadlines() {
    prepare_tables();
    let sb = Sandbox::new("remote_python_kill");
    let sc = sb.scenario("gp", "gp.toml", 5.0, &[]);
    let endpoint = free_endpoint();
    let dir = sb.path("rig");
    let deadline = DEADLINE_S.to_string();
    let r = rig_listening(&sb, &sc, &dir, &endpoint, &["--deadline-s", &deadline]);
    let (mut py, _) = spawn_python(&sb, "python", &endpoint, &[]);
    wait_until("the run is under way", || {
        (read(&dir.join("records.csv")).lines().count() > 4).then_some(())
    });
    let killed_ns = monotonic_ns();
    py.kill().expect("SIGKILL to the Python target");
    let _ = py.wait();
    let (st, out, err) = r.finish("rig after the Python target was killed");
    assert!(
        !st.success(),
        "the rig must fail when the link is cut\n{err}"
    );
    let f = json(&dir.join("fault.json"));
    assert_eq!(
        f["role"], "attitude",
        "the fault names the remote role: {f}\n{err}"
    );
    let detail = f["detail"].as_str().expect("detail");
    assert!(
        detail.contains("attitude: link to the remote target lost"),
        "{f}"
    );
    let latency_s = (f["detected_monotonic_ns"].as_u64().expect("stamp") - killed_ns) as f64 * 1e-9;
    println!("Python target killed: detected {latency_s:.3} s after the kill: {detail}");
    assert!(
        latency_s <= DETECTION_DEADLINES * DEADLINE_S,
        "detected {latency_s} s after the kill, more than {DETECTION_DEADLINES} deadlines of {DEADLINE_S} s"
    );
    assert_eq!(last_json(&out, &err)["fault"]["role"], "attitude");
    assert_eq!(json(&dir.join("link-attitude.json"))["lost"], true);
}

#[test]
fn a_python_target_of_another_wire_contract_is_refused_naming_both_hashes() {
    prepare_tables();
    let sb = Sandbox::new("remote_python_schema");
    let sc = sb.scenario("gp", "gp.toml", 0.01, &[]);
    let endpoint = free_endpoint();
    let dir = sb.path("rig");
    let r = rig_listening(&sb, &sc, &dir, &endpoint, &[]);
    let other = "hil/v1/0123456789abcdef";
    let work = sb.path("target");
    let (mut py, py_err) = spawn_python(
        &sb,
        "python",
        &endpoint,
        &["--schema", other, "--work-dir", path_str(&work)],
    );
    let pst = wait_exit(&mut py, "the refused Python target");
    let perr = read(&py_err);
    assert_eq!(pst.code(), Some(4), "refused: exit 4\n{perr}");
    assert!(
        perr.contains(other) && perr.contains(ipc_types::SCHEMA_ATTRIBUTE),
        "the target's line names both contracts:\n{perr}"
    );
    let (st, _, err) = r.finish("the rig with a refused Python target");
    assert!(!st.success(), "{err}");
    assert_eq!(json(&dir.join("fault.json"))["role"], "attitude");
    assert!(
        err.contains(other) && err.contains(ipc_types::SCHEMA_ATTRIBUTE),
        "the rig side's line names both contracts:\n{err}"
    );
    assert!(
        !work.join("roles.toml").exists(),
        "a refused target got the role file"
    );
}
