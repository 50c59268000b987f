//! End-to-end tests of the hardware-wheel path (issue 7, item 6): `rig run` of
//! `scenarios/serial-wheel.toml` starts `wheel-sim --pty` and the serial wheel driver itself,
//! and reports the bus figures. Lockstep (every tick has its exchange, so the counts are
//! exact); nothing asserts a latency. A bus lost for more ticks than `[wheels.serial]
//! max_offline_ticks` is a fault of the wheels naming the bus, fewer a degraded verdict
//! (issue 12, item 7).
//!
//! Truth: the simulator's own `STATS` (what it injected) against the driver's counters, and
//! the tick grid (`stop_after_days` over the 0.1 s control period).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Child;

use e2e::*;

/// Ticks of the segments: 3 s at 10 Hz.
const TICKS: u64 = 30;

/// One bus run at a time: the exact counts (a silent wheel's faulted ticks) need replies
/// within the 10 ms timeout, which a concurrent real-time run (SCHED_FIFO on CPU 1) can
/// starve; held by each test for its whole run.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static BUS: std::sync::Mutex<()> = std::sync::Mutex::new(());
    BUS.lock().unwrap_or_else(|e| e.into_inner())
}

/// `scenarios/serial-wheel.toml` for `TICKS` ticks, with `[wheels.sim]` `faults`, in lockstep
/// unless `realtime` (the file's own mode: 10 Hz at 1x).
fn scenario(sb: &Sandbox, name: &str, faults: &str, realtime: bool) -> PathBuf {
    let mut text = read(&workspace().join("scenarios/serial-wheel.toml"));
    if !realtime {
        text = text.replace("mode = \"realtime\"", "mode = \"lockstep\"");
    }
    let text = text
        .replace(
            "stop_after_days = 0.000694444444444",
            &format!("stop_after_days = {}", TICKS as f64 * 0.1 / 86_400.0),
        )
        .replace("[attitude]", &format!("[wheels.sim]\n{faults}\n[attitude]"));
    let p = sb.path(&format!("{name}.toml"));
    std::fs::write(&p, text).expect("scenario");
    p
}

/// Starts `rig run FILE --json --out <sandbox>/<name>` (stdout, stderr to files).
fn spawn(sb: &Sandbox, name: &str, file: &Path) -> Child {
    prepare_tables();
    rig()
        .arg("run")
        .arg(file)
        .arg("--json")
        .arg("--out")
        .arg(sb.path(name))
        .stdout(File::create(sb.path(&format!("{name}.stdout"))).expect("stdout"))
        .stderr(File::create(sb.path(&format!("{name}.stderr"))).expect("stderr"))
        .spawn()
        .expect("rig run")
}

/// The last line of the run's stdout, as JSON.
fn json_line(sb: &Sandbox, name: &str) -> serde_json::Value {
    let text = read(&sb.path(&format!("{name}.stdout")));
    serde_json::from_str(text.lines().last().expect("JSON line")).expect("JSON")
}

/// The scenario file `file` with `[wheels.serial] max_offline_ticks = max` (the shipped 10
/// replaced).
fn tolerating(file: PathBuf, max: u64) -> PathBuf {
    let text = read(&file);
    assert!(
        text.contains("max_offline_ticks = 10 "),
        "the shipped tolerance changed"
    );
    let text = text.replace(
        "max_offline_ticks = 10 ",
        &format!("max_offline_ticks = {max} "),
    );
    std::fs::write(&file, text).expect("scenario");
    file
}

fn run(sb: &Sandbox, name: &str, faults: &str, realtime: bool) -> serde_json::Value {
    run_file(sb, name, &scenario(sb, name, faults, realtime))
}

/// `rig run FILE --json`, which must succeed; its JSON line.
fn run_file(sb: &Sandbox, name: &str, file: &Path) -> serde_json::Value {
    let mut child = spawn(sb, name, file);
    let st = wait_exit(&mut child, name);
    let err = read(&sb.path(&format!("{name}.stderr")));
    assert!(st.success(), "{name}: {st}\n{err}");
    json_line(sb, name)
}

/// A run that ended with a fault of the wheels naming the serial bus (issue 12, item 7): exit
/// status 1, the rig's one fault line, `fault.json` naming the wheels, the bus device and the
/// tolerance, the wheels `Faulted` in `health.json`, and no `result.json`. Returns the
/// fault's detail.
fn assert_bus_fault(sb: &Sandbox, name: &str, st: std::process::ExitStatus, max: u64) -> String {
    let dir = sb.path(name);
    let err = read(&sb.path(&format!("{name}.stderr")));
    assert_eq!(st.code(), Some(1), "{name}: {st}\n{err}");
    let f = json(&dir.join("fault.json"));
    assert_eq!(f["role"], "wheels", "{f}");
    assert_eq!(f["kind"], "faulted", "{f}");
    let detail = f["detail"].as_str().expect("detail").to_string();
    let bus = dir.join("wheels.tty");
    for w in [
        "serial bus ".to_string(),
        bus.display().to_string(),
        format!("more than [wheels.serial] max_offline_ticks = {max}"),
    ] {
        assert!(
            detail.contains(&w),
            "`{w}` not in the fault's detail: {detail}"
        );
    }
    // One more offline tick than tolerated.
    assert!(
        detail.contains(&format!("offline for {} ticks", max + 1)),
        "{detail}"
    );
    assert!(
        err.lines()
            .any(|l| l.starts_with("rig: error: fault: wheels (pid ") && l.contains(&detail)),
        "{err}"
    );
    assert_eq!(json(&dir.join("health.json"))["wheels"]["state"], "Faulted");
    assert!(
        !dir.join("result.json").exists(),
        "a faulted run wrote result.json"
    );
    let v = json_line(sb, name);
    assert_eq!(v["fault"]["role"], "wheels", "{v}");
    detail
}

/// The pid of the `wheel-sim` the rig `rig_pid` started (its child named `wheel-sim`).
fn wheel_sim_of(rig_pid: u32) -> Option<u32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let stat = read(&e.path().join("stat"));
        // pid (comm) state ppid ...
        let Some((head, rest)) = stat.rsplit_once(") ") else {
            continue;
        };
        let ppid = rest.split(' ').nth(1).and_then(|p| p.parse::<u32>().ok());
        if head.ends_with("(wheel-sim") && ppid == Some(rig_pid) {
            return Some(pid);
        }
    }
    None
}

/// The scenario file `p` recording every tick (0.1 s), with `extra` (e.g. an `[[event]]`)
/// appended.
fn every_tick(p: PathBuf, extra: &str) -> PathBuf {
    let text = read(&p).replace("record_every_s = 1.0", "record_every_s = 0.1");
    std::fs::write(&p, format!("{text}{extra}")).expect("scenario");
    p
}

/// `(t_s, col)` of every row of the run `name`'s records.csv.
fn column(sb: &Sandbox, name: &str, col: &str) -> Vec<(f64, f64)> {
    let text = read(&sb.path(name).join("records.csv"));
    let mut lines = text.lines();
    let h: Vec<&str> = lines.next().expect("header").split(',').collect();
    let i = h.iter().position(|c| *c == col).expect(col);
    lines
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect();
            (v[0], v[i])
        })
        .collect()
}

/// `rig run FILE --inprocess --out <sandbox>/<name>` (the emulator), which must succeed.
fn run_emulator(sb: &Sandbox, name: &str, file: &Path) {
    let out = rig()
        .args(["run", path_str(file), "--inprocess", "--out"])
        .arg(sb.path(name))
        .output()
        .expect("rig run");
    assert!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A scripted wheel fault of wheel y from t = 1 s for 1 s (ticks 10 … 19).
fn wheel_y_event(fault: &str) -> String {
    format!(
        "\n[[event]]\nat_s = 1.0\nduration_s = 1.0\naction = \"wheel_fault\"\naxis = \"y\"\n{fault}\n"
    )
}

/// The lockstep runs of a fault test: `name` (the scenario with wheel y's scripted `fault`,
/// [`wheel_y_event`]) and `base` (without it) through the processes with the serial
/// backend, and both again with the in-process emulator (`name-emul`, `base-emul`). The
/// fault must reach wheel-sim as two SIM-FAULTs (start and end), acknowledged by the wheel
/// and applied by wheel-sim, with no bus fault. Returns the serial fault run's JSON.
fn fault_and_base_runs(sb: &Sandbox, name: &str, fault: &str) -> serde_json::Value {
    let with = every_tick(scenario(sb, name, "seed = 1", false), &wheel_y_event(fault));
    let base = every_tick(scenario(sb, "base", "seed = 1", false), "");
    let v = run_file(sb, name, &with);
    assert_eq!(v["wheel_backend"], "serial", "{v}");
    assert_eq!(u(&v, &["serial", "sim_faults"]), 2, "{v}");
    assert_eq!(u(&v, &["serial", "sim_faults_refused"]), 0, "{v}");
    assert_eq!(u(&v, &["wheel_sim", "bus", "sim_faults"]), 2, "{v}");
    assert_eq!(u(&v, &["serial", "faulted_ticks"]), 0, "no bus fault: {v}");
    run_file(sb, "base", &base);
    run_emulator(sb, &format!("{name}-emul"), &with);
    run_emulator(sb, "base-emul", &base);
    v
}

/// What the fault of [`fault_and_base_runs`]'s `name` changes (the run minus `base`), wheel
/// y's momentum and the body torque y, agrees between the serial backend and the emulator
/// on ticks `0..upto`, nothing changes before the fault (tick 10), and the change is far
/// above the bounds. Bounds: two telemetry momenta each rounded to half of 1e-6 N m s,
/// plus the requests' wire rounding (1e-7 N m) over the 30 ticks of 0.1 s; two body
/// torques each within 1e-7 N m (`services/wheels/tests/serial_sim.rs`).
fn assert_change_agrees(sb: &Sandbox, name: &str, upto: usize) {
    let emul = format!("{name}-emul");
    let momentum_tol = 1e-6 + TICKS as f64 * 1e-7 * 0.1;
    for (col, tol) in [("hy_nms", momentum_tol), ("my_nm", 2e-7)] {
        let (fs, bs) = (column(sb, name, col), column(sb, "base", col));
        let (fe, be) = (column(sb, &emul, col), column(sb, "base-emul", col));
        assert_eq!(fs.len() as u64, TICKS, "{col}: a row per tick");
        let mut largest = 0.0f64;
        for i in 0..upto {
            let (ds, de) = (fs[i].1 - bs[i].1, fe[i].1 - be[i].1);
            if i < 10 {
                assert_eq!(ds, 0.0, "{col} at tick {i}: changed before the fault");
            }
            assert!(
                (ds - de).abs() <= tol,
                "{col} at tick {i}: serial change {ds:e}, emulator change {de:e}, tol {tol:e}"
            );
            largest = largest.max(de.abs());
        }
        assert!(largest > 100.0 * tol, "{col}: largest change {largest:e}");
    }
}

fn u(v: &serde_json::Value, path: &[&str]) -> u64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_u64()
        .unwrap_or_else(|| panic!("{path:?} missing in {v}"))
}

#[test]
fn corrupted_replies_are_counted_and_the_run_goes_on() {
    let sb = Sandbox::new("serial-corrupt");
    let _bus = one_at_a_time();
    let v = run(&sb, "corrupt", "corrupt_rate = 0.05\nseed = 3", false);
    assert_eq!(v["wheel_backend"], "serial", "{v}");
    assert_eq!(u(&v, &["ticks"]), TICKS);
    assert_eq!(u(&v, &["serial", "ticks"]), TICKS);
    assert!(v["serial_latency_us"]["p50"].as_f64().unwrap() > 0.0);
    assert!(
        v["serial_latency_us"]["p99"].as_f64().unwrap()
            >= v["serial_latency_us"]["p50"].as_f64().unwrap()
    );
    let corrupted = u(&v, &["wheel_sim", "replies_corrupted"]);
    let rejected = u(&v, &["crc_errors"]) + u(&v, &["serial", "framing_errors"]);
    assert!(corrupted > 0, "no reply corrupted at 5 %: {v}");
    // Every rejected chunk is a corrupted reply; a corrupted delimiter can merge two
    // replies into one rejected chunk, never the other way round.
    assert!(rejected > 0 && rejected <= corrupted, "{v}");
    // Every request the driver sent reached the simulator, and the driver accepted no reply
    // the simulator did not send intact: accepted + rejected + unexpected ≤ sent.
    assert_eq!(
        u(&v, &["serial", "exchanges"]),
        u(&v, &["wheel_sim", "bus", "requests"]),
        "{v}"
    );
    assert!(
        u(&v, &["serial", "replies"]) + rejected + u(&v, &["serial", "unexpected_frames"])
            <= u(&v, &["wheel_sim", "replies_sent"]),
        "{v}"
    );
    // The rejected attempts were retried, and the run went on to its last tick.
    assert!(u(&v, &["serial", "retries"]) > 0, "{v}");
}

#[test]
fn a_silent_wheel_is_flagged_on_every_tick_it_misses() {
    let sb = Sandbox::new("serial-silent");
    let _bus = one_at_a_time();
    let v = run(
        &sb,
        "silent",
        "silent_after = 10\nsilent_axes = [false, true, false]",
        false,
    );
    assert_eq!(v["wheel_backend"], "serial", "{v}");
    // Bus ticks 11.. get no reply from wheel y: each of those ticks is faulted (NO_REPLY),
    // none before.
    assert_eq!(u(&v, &["serial", "faulted_ticks"]), TICKS - 10, "{v}");
    assert!(u(&v, &["timeouts"]) >= TICKS - 10);
    assert!(u(&v, &["wheel_sim", "silent_ignored"]) > 0);
    // The wheels name the wheel: wheel y flagged `no_reply` at tick 10, nothing else.
    let faults = v["wheel_faults"].as_array().expect("wheel_faults");
    assert_eq!(faults.len(), 1, "{v}");
    assert_eq!(faults[0]["wheel"], "y");
    assert_eq!(faults[0]["fault"], "no_reply");
    assert_eq!(faults[0]["on"], true);
    assert_eq!(faults[0]["step"], 10);
}

/// In real time (the replug and the driver's reconnect attempts take wall time, which a
/// lockstep run of 30 ticks does not give them). The bus is back within the tolerance
/// (`max_offline_ticks`, here more than the 20 ticks left after the unplug): the run finishes,
/// degraded.
#[test]
fn an_unplugged_device_is_reconnected_and_the_run_is_degraded() {
    let sb = Sandbox::new("serial-unplug");
    let _bus = one_at_a_time();
    let file = scenario(
        &sb,
        "unplug",
        "unplug_after = 10\nreplug_after_ms = 300.0",
        true,
    );
    let v = run_file(&sb, "unplug", &tolerating(file, 25));
    assert_eq!(u(&v, &["wheel_sim", "unplugs"]), 1, "{v}");
    assert_eq!(u(&v, &["wheel_sim", "replugs"]), 1, "{v}");
    assert_eq!(u(&v, &["serial", "disconnects"]), 1, "{v}");
    assert_eq!(u(&v, &["serial", "reconnects"]), 1, "{v}");
    let offline = u(&v, &["serial", "offline_ticks"]);
    assert!(offline >= 1, "{v}");
    assert_eq!(u(&v, &["ticks"]), TICKS);
    // The verdict: degraded, in --json and in result.json (the plant's fields kept).
    let reason = format!(
        "serial bus offline for {offline} of {TICKS} ticks (tolerated: [wheels.serial] max_offline_ticks = 25)"
    );
    assert_eq!(v["verdict"], "degraded", "{v}");
    assert_eq!(v["degraded"], serde_json::json!([reason]), "{v}");
    let r = json(&sb.path("unplug").join("result.json"));
    assert_eq!(r["verdict"], "degraded", "{r}");
    assert_eq!(r["degraded"], serde_json::json!([reason]), "{r}");
    assert_eq!(r["ticks"], TICKS, "{r}");
    assert!(!sb.path("unplug").join("fault.json").exists());
}

/// A healthy bus: the verdict is ok, and result.json has none of the verdict fields.
#[test]
fn a_healthy_bus_gives_an_ok_verdict() {
    let sb = Sandbox::new("serial-healthy");
    let _bus = one_at_a_time();
    let v = run(&sb, "healthy", "seed = 1", false);
    assert_eq!(u(&v, &["serial", "offline_ticks"]), 0, "{v}");
    assert_eq!(v["verdict"], "ok", "{v}");
    let r = json(&sb.path("healthy").join("result.json"));
    assert!(
        r.get("verdict").is_none() && r.get("degraded").is_none(),
        "{r}"
    );
}

/// The bus unplugged at bus tick 10 and not back within the run (lockstep: the 30 ticks take
/// far less than the minute before the replug): the 6th tick without it ends the run as a
/// fault of the wheels naming the bus.
#[test]
fn a_bus_lost_beyond_the_tolerance_is_a_fault_naming_the_wheels_and_the_bus() {
    let sb = Sandbox::new("serial-lost");
    let _bus = one_at_a_time();
    let file = scenario(
        &sb,
        "lost",
        "unplug_after = 10\nreplug_after_ms = 60000.0",
        false,
    );
    let mut child = spawn(&sb, "lost", &tolerating(file, 5));
    let st = wait_exit(&mut child, "rig run with a lost bus");
    assert_bus_fault(&sb, "lost", st, 5);
    let pids = json(&sb.path("lost").join("processes.json"))["pids"]
        .as_object()
        .expect("pids")
        .values()
        .filter_map(|p| p.as_u64().map(|p| p as u32))
        .collect::<Vec<_>>();
    assert_gone_and_clean(&sb.path("lost"), pids);
}

/// The case: `scenarios/serial-wheel.toml` (real time, 10 Hz, tolerance 10 ticks),
/// `wheel-sim` killed mid-run. Killed once the run is under way (two record rows, 1 s apart)
/// with more than 100 of its 150 ticks to go: a fault of the wheels naming the bus.
#[test]
fn killing_wheel_sim_mid_run_is_a_fault_naming_the_wheels_and_the_bus() {
    let sb = Sandbox::new("serial-killed");
    let _bus = one_at_a_time();
    let text = read(&workspace().join("scenarios/serial-wheel.toml")).replace(
        "stop_after_days = 0.000694444444444",
        &format!("stop_after_days = {}", 150.0 * 0.1 / 86_400.0),
    );
    let file = sb.path("killed.toml");
    std::fs::write(&file, text).expect("scenario");
    let mut child = spawn(&sb, "killed", &tolerating(file, 10));
    let records = sb.path("killed").join("records.csv");
    wait_until("the run is under way", || {
        (read(&records).lines().count() >= 3).then_some(())
    });
    let sim = wait_until("the rig's wheel-sim", || wheel_sim_of(child.id()));
    kill(sim, libc::SIGKILL);
    let st = wait_exit(&mut child, "rig run after wheel-sim was killed");
    assert_bus_fault(&sb, "killed", st, 10);
}

/// A scripted `friction` fault on wheel y (×10 from t = 1 s for 1 s) with the serial
/// backend (issue 15): the driver sends the factor to wheel-sim over the bus (SIM-FAULT
/// friction) on the tick the fault starts and k = 1 on the tick it ends, wheel-sim applies
/// it to its wheel, no wheel fault is flagged.
///
/// Truth: wheel-sim's own `STATS` (the friction changes it applied) against the driver's
/// counters; for the effect, the in-process realistic emulator with the same event (its
/// friction law × k has a closed form, `services/wheels/src/realistic/tests.rs`): what the
/// fault changes — the run with the event minus the run without, wheel y's momentum and
/// the body torque — agrees between the two backends to the payload rounding. Bounds: two
/// telemetry momenta each rounded to half of 1e-6 N m s, plus the requests' wire rounding
/// (1e-7 N m) over the 30 ticks of 0.1 s; two body torques each within 1e-7 N m
/// (`services/wheels/tests/serial_sim.rs`). Measured: 9.0e-7 N m s and 7.0e-8 N m.
#[test]
fn a_friction_fault_reaches_wheel_sim_over_the_bus_as_the_emulator_applies_it() {
    let sb = Sandbox::new("serial-friction");
    let _bus = one_at_a_time();
    let v = fault_and_base_runs(&sb, "fric", "fault = \"friction\"\nfactor = 10.0");
    assert_eq!(v["verdict"], "ok", "{v}");
    assert_change_agrees(&sb, "fric", TICKS as usize);
    let column = |name: &str, col: &str| column(&sb, name, col);
    // While active the extra friction of wheel y is on the body (torque change ≈ −9 F);
    // once the fault ends (t ≥ 2 s) k = 1 again: the torque change falls back to the
    // rounding level plus the effect of the slower wheel.
    let (fs, bs) = (column("fric", "my_nm"), column("base", "my_nm"));
    let active = (fs[15].1 - bs[15].1).abs();
    for i in 20..fs.len() {
        let after = (fs[i].1 - bs[i].1).abs();
        assert!(
            after < 1e-3 * active,
            "t = {}: {after:e} vs {active:e}",
            fs[i].0
        );
    }
}

/// A scripted `stuck` fault of wheel y (t = 1 s for 1 s, ticks 10 … 19) with the serial
/// backend (issue 15): the driver tells wheel-sim over the bus (SIM-FAULT stuck, on and off),
/// wheel-sim seizes its wheel y, and what the run records is what the bus showed.
///
/// Truth: wheel-sim's own `STATS` (the faults it applied) against the driver's counters; for
/// the effect, the in-process emulator with the same event. While seized, the wheel keeps
/// the momentum it had at tick 9 and passes no torque to the body, with both backends; and
/// what the fault changes (the run with the event minus the run without, before the wheel is
/// freed) agrees between the backends to the payload rounding (bounds as in the friction
/// test). After it is freed the two differ by design: the emulator's model ran on with no
/// torque asked (docs/architecture.md, scripted events), wheel-sim's rotor did not move.
#[test]
fn a_stuck_wheel_fault_reaches_wheel_sim_over_the_bus_and_seizes_its_wheel() {
    let sb = Sandbox::new("serial-stuck");
    let _bus = one_at_a_time();
    fault_and_base_runs(&sb, "stuck", "fault = \"stuck\"");
    let column = |name: &str, col: &str| column(&sb, name, col);
    for name in ["stuck", "stuck-emul"] {
        let (h, m) = (column(name, "hy_nms"), column(name, "my_nm"));
        assert_eq!(h.len() as u64, TICKS, "{name}: a row per tick");
        for k in 10..20 {
            assert_eq!(h[k].1, h[9].1, "{name} tick {k}: momentum frozen");
            assert_eq!(m[k].1, 0.0, "{name} tick {k}: no torque on the body");
        }
        assert_ne!(h[20].1, h[9].1, "{name}: the wheel turns again once freed");
    }
    assert_change_agrees(&sb, "stuck", 20);
}

/// A scripted `no_reply` fault of wheel y (t = 1 s for 1 s, ticks 10 … 19) with the serial
/// backend (issue 15): the driver tells wheel-sim over the bus (SIM-FAULT no reply), wheel-sim
/// stops answering wheel y's commands and keeps running its last set-point; the driver finds
/// the silence itself (timeouts), flags `no_reply` on each of the 10 ticks and reports no
/// torque for them, and on the first tick the wheel answers again passes the impulse it
/// missed to the plant (the catch-up).
///
/// Truth: wheel-sim's own `STATS` (it applied 2 faults and left 10 × 3 requests unanswered:
/// per tick the set-point and its one retry, then one telemetry request; the driver's
/// documented worst case) against the driver's counters; the wheels role's fault events; and
/// the conservation of angular momentum the catch-up exists for: the body impulse recorded
/// over ticks 10 … 20 is minus the change of wheel y's momentum from tick 9 to tick 20. The
/// catch-up is built to make this hold to floating point (driver doc, "No momentum is
/// lost"); the test shows it reaches the records, and that the silent wheel did move.
#[test]
fn a_no_reply_wheel_fault_silences_wheel_sim_and_the_driver_finds_it_on_the_bus() {
    let sb = Sandbox::new("serial-noreply");
    let _bus = one_at_a_time();
    let event = wheel_y_event("fault = \"no_reply\"");
    let file = every_tick(scenario(&sb, "silent", "seed = 1", false), &event);
    let v = run_file(&sb, "silent", &file);
    assert_eq!(u(&v, &["serial", "sim_faults"]), 2, "{v}");
    assert_eq!(u(&v, &["wheel_sim", "bus", "sim_faults"]), 2, "{v}");
    assert_eq!(u(&v, &["wheel_sim", "bus", "silent_requests"]), 30, "{v}");
    assert_eq!(u(&v, &["serial", "faulted_ticks"]), 10, "{v}");
    assert_eq!(u(&v, &["serial", "catch_ups"]), 1, "{v}");
    assert_eq!(u(&v, &["serial", "timeouts"]), 30, "{v}");
    let stats = json(&sb.path("silent").join("wheels-serial.json"));
    let events: Vec<(u64, String, String, bool)> = stats["fault_events"]
        .as_array()
        .expect("fault_events")
        .iter()
        .map(|e| {
            (
                e["step"].as_u64().expect("step"),
                e["wheel"].as_str().expect("wheel").to_string(),
                e["fault"].as_str().expect("fault").to_string(),
                e["on"].as_bool().expect("on"),
            )
        })
        .collect();
    assert_eq!(
        events,
        [
            (10, "y".into(), "no_reply".into(), true),
            (20, "y".into(), "no_reply".into(), false)
        ],
        "{stats}"
    );
    let (h, m) = (
        column(&sb, "silent", "hy_nms"),
        column(&sb, "silent", "my_nm"),
    );
    for k in 10..20 {
        assert_eq!(
            m[k].1, 0.0,
            "tick {k}: an unconfirmed tick reports no torque"
        );
        assert_eq!(h[k].1, h[9].1, "tick {k}: the last known momentum");
    }
    let impulse: f64 = m[10..=20].iter().map(|(_, my)| my * 0.1).sum();
    let dh = h[20].1 - h[9].1;
    assert!(
        (impulse + dh).abs() <= 1e-12,
        "body impulse {impulse:e} N m s, wheel momentum change {dh:e} N m s"
    );
    assert!(
        impulse.abs() > 1e-4,
        "the silent wheel ran: {impulse:e} N m s"
    );
}
