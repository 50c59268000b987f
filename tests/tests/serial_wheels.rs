//! End-to-end tests of the hardware-wheel path (issue 7, item 6): `rig run` of
//! `scenarios/serial-wheel.toml` starts `wheel-sim --pty` and the serial wheel driver itself,
//! and reports the bus figures. Lockstep (every tick has its exchange, so the counts are
//! exact); nothing asserts a latency.
//!
//! Truth: the simulator's own `STATS` (what it injected) against the driver's counters, and
//! the tick grid (`stop_after_days` over the 0.1 s control period).

use std::fs::File;
use std::path::PathBuf;

use e2e::*;

/// Ticks of the segments: 3 s at 10 Hz.
const TICKS: u64 = 30;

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

fn run(sb: &Sandbox, name: &str, faults: &str, realtime: bool) -> serde_json::Value {
    prepare_tables();
    let file = scenario(sb, name, faults, realtime);
    let out = sb.path(&format!("{name}.stdout"));
    let err = sb.path(&format!("{name}.stderr"));
    let mut child = rig()
        .arg("run")
        .arg(&file)
        .arg("--json")
        .arg("--out")
        .arg(sb.path(name))
        .stdout(File::create(&out).expect("stdout"))
        .stderr(File::create(&err).expect("stderr"))
        .spawn()
        .expect("rig run");
    let st = wait_exit(&mut child, name);
    assert!(st.success(), "{name}: {st}\n{}", read(&err));
    let text = read(&out);
    serde_json::from_str(text.lines().last().expect("JSON line")).expect("JSON")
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
/// lockstep run of 30 ticks does not give them).
#[test]
fn an_unplugged_device_is_reconnected() {
    let sb = Sandbox::new("serial-unplug");
    let v = run(
        &sb,
        "unplug",
        "unplug_after = 10\nreplug_after_ms = 300.0",
        true,
    );
    assert_eq!(u(&v, &["wheel_sim", "unplugs"]), 1, "{v}");
    assert_eq!(u(&v, &["wheel_sim", "replugs"]), 1, "{v}");
    assert_eq!(u(&v, &["serial", "disconnects"]), 1, "{v}");
    assert_eq!(u(&v, &["serial", "reconnects"]), 1, "{v}");
    assert!(u(&v, &["serial", "offline_ticks"]) >= 1, "{v}");
    assert_eq!(u(&v, &["ticks"]), TICKS);
}
