//! End-to-end tests of the real-time mode and of segments through the processes (issue 5):
//! real processes, each test in its own sandbox and on its own iceoryx2 prefix, every wait
//! under the harness watchdog. Nothing here asserts a speed or a latency (the machine is
//! shared and noisy): counts, structure and equality only.
//!
//! Truth:
//! - segments: the in-process segment from the same checkpoint (`rig run --inprocess
//!   --from-checkpoint`), compared byte for byte as the lockstep tests do;
//! - counts: the plant's tick grid (`stop_after_days` over the control period), the
//!   injected delays (every k-th state answered later than the plant's budget), the
//!   reports' own counters against each other and against the HdrHistogram interval log
//!   decoded by the hdrhistogram crate.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Child;

use e2e::*;

/// \[s\] sampling interval of the guidance before τ = 0.995 (OnlineConfig default, 2 h).
const SAMPLING_S: f64 = 7200.0;
/// \[tick\] length of the real-time segments (at Δt = 1 s).
const RT_TICKS: u64 = 200;

struct Rig {
    child: Child,
    out: PathBuf,
    err: PathBuf,
}

impl Rig {
    fn run(sb: &Sandbox, name: &str, args: &[&str]) -> Self {
        let out = sb.path(&format!("{name}.stdout"));
        let err = sb.path(&format!("{name}.stderr"));
        let mut child = rig()
            .args(args)
            .stdout(File::create(&out).expect("stdout file"))
            .stderr(File::create(&err).expect("stderr file"))
            .spawn()
            .expect("spawning rig");
        let st = wait_exit(&mut child, name);
        let r = Self { child, out, err };
        assert!(st.success(), "{name} failed: {st}\n{}", read(&r.err));
        r
    }

    fn json(&self) -> serde_json::Value {
        let text = read(&self.out);
        let line = text
            .lines()
            .last()
            .unwrap_or_else(|| panic!("no stdout; stderr:\n{}", read(&self.err)));
        serde_json::from_str(line).expect("JSON line")
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = self.child.try_wait();
    }
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// gp.toml with `[run]` values set (`key = value` TOML snippets) and extra tables appended.
fn scenario(sb: &Sandbox, name: &str, run: &[(&str, toml::Value)], extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(workspace().join("scenarios/gp.toml")).expect("gp.toml");
    let mut doc: toml::Table = toml::from_str(&text).expect("gp.toml parses");
    let t = doc
        .entry("run".to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .expect("[run]");
    for (k, v) in run {
        t.insert(k.to_string(), v.clone());
    }
    let mut out = toml::to_string(&doc).expect("scenario text");
    out.push_str(extra);
    let p = sb.path(&format!("{name}.toml"));
    std::fs::write(&p, out).expect("scenario file");
    p
}

/// A checkpoint at the first sampling time after t = 0 (τ ≥ 0.001 at t = 2 h), written by an
/// in-process run of gp.toml stopped at `stop_s`; returns (scenario, checkpoint path).
fn checkpoint(sb: &Sandbox, stop_s: f64) -> (PathBuf, PathBuf) {
    let sc = scenario(
        sb,
        "gp-ck",
        &[
            ("stop_after_days", toml::Value::Float(stop_s / 86400.0)),
            ("checkpoint_at_tau", toml::Value::Float(0.001)),
        ],
        "",
    );
    let dir = sb.path("full");
    Rig::run(
        sb,
        "full",
        &["run", s(&sc), "--inprocess", "--json", "--out", s(&dir)],
    );
    let ck = dir.join("checkpoint.bin");
    assert!(ck.is_file(), "no checkpoint in {}", dir.display());
    (sc, ck)
}

#[test]
fn lockstep_segment_through_the_processes_equals_the_in_process_segment() {
    prepare_tables();
    let sb = Sandbox::new("rt_segment_lockstep");
    // 10 h: the segment from t = 2 h holds four more guidance updates and 48 records.
    let (sc, ck) = checkpoint(&sb, 36_000.0);
    let ip = sb.path("seg-inprocess");
    Rig::run(
        &sb,
        "seg-inprocess",
        &[
            "run",
            s(&sc),
            "--inprocess",
            "--json",
            "--from-checkpoint",
            s(&ck),
            "--out",
            s(&ip),
        ],
    );
    let ls = sb.path("seg-lockstep");
    let r = Rig::run(
        &sb,
        "seg-lockstep",
        &[
            "run",
            s(&sc),
            "--json",
            "--from-checkpoint",
            s(&ck),
            "--out",
            s(&ls),
        ],
    );
    let v = r.json();
    assert_eq!(v["mode"], "lockstep");
    assert_eq!(v["tick_start"], SAMPLING_S as u64, "{v}");
    assert_same_flight(&ip, &ls, &[]);
    // The segment starts at the checkpoint: its first record is at t = 2 h.
    let first = read(&ls.join("records.csv"));
    let row = first.lines().nth(1).expect("a record");
    assert!(row.starts_with("7200,"), "{row}");
    for role in ["plant", "guidance", "attitude", "wheels"] {
        assert_eq!(v["health"][role]["missed_deadlines"], 0, "{role}");
        assert_eq!(v["health"][role]["lost_messages"], 0, "{role}");
    }
}

fn report<'a>(t: &'a serde_json::Value, role: &str) -> &'a serde_json::Value {
    &t["roles"][role]["report"]
}

fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

/// Sum of the counts of tag `tag` in an HdrHistogram interval log.
fn hlog_count(path: &Path, tag: &str) -> u64 {
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;
    let text = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut de = Deserializer::new();
    let mut n = 0;
    let mut intervals = 0;
    for e in IntervalLogIterator::new(&text) {
        if let LogEntry::Interval(h) = e.expect("log entry") {
            if h.tag().map(|t| t.as_str()) == Some(tag) {
                let b = base64_decode(h.encoded_histogram());
                let hist: hdrhistogram::Histogram<u64> =
                    de.deserialize(&mut b.as_slice()).expect("histogram");
                n += hist.len();
                intervals += 1;
            }
        }
    }
    assert!(intervals >= 1, "no {tag} interval in {}", path.display());
    n
}

fn base64_decode(s: &str) -> Vec<u8> {
    const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = Vec::new();
    let (mut acc, mut bits) = (0u32, 0u32);
    for c in s.bytes().filter(|c| *c != b'=') {
        let v = A.iter().position(|x| *x == c).expect("base64 digit") as u32;
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}

#[test]
fn realtime_segment_through_the_processes_counts_every_tick_and_writes_its_reports() {
    prepare_tables();
    let sb = Sandbox::new("rt_segment_realtime");
    let (_, ck) = checkpoint(&sb, 36_000.0);
    // The same mission, real time at 200 Hz (Δt = 1 s, time_scale 200), 200 ticks from the
    // checkpoint at t = 2 h.
    let rt = scenario(
        &sb,
        "gp-rt",
        &[
            (
                "stop_after_days",
                // Half a tick short of the end, so the day conversion cannot add one.
                toml::Value::Float((SAMPLING_S + RT_TICKS as f64 - 0.5) / 86400.0),
            ),
            ("mode", toml::Value::String("realtime".into())),
            ("time_scale", toml::Value::Float(200.0)),
        ],
        "\n[realtime]\ninterval_log_s = 0.25\n",
    );
    let dir = sb.path("seg-realtime");
    let r = Rig::run(
        &sb,
        "seg-realtime",
        &[
            "run",
            s(&rt),
            "--json",
            "--from-checkpoint",
            s(&ck),
            "--out",
            s(&dir),
        ],
    );
    let v = r.json();
    assert_eq!(v["mode"], "realtime");
    assert_eq!(u(&v["tick_start"]), SAMPLING_S as u64);
    assert_eq!(u(&v["ticks"]), SAMPLING_S as u64 + RT_TICKS, "{v}");
    let t = json(&dir.join("timing.json"));
    assert_eq!(t, v["timing"], "timing.json and the --json output agree");
    assert_eq!(t["mode"], "realtime");
    assert_eq!(t["rate_hz"].as_f64(), Some(200.0));
    let plant = report(&t, "plant");
    assert_eq!(u(&plant["ticks"]), RT_TICKS);
    // Every tick either applied its own telemetry (an e2e sample) or held the last (a miss).
    assert_eq!(
        u(&plant["e2e_us"]["count"]) + u(&plant["misses"]),
        RT_TICKS,
        "{plant}"
    );
    assert_eq!(
        u(&plant["misses"]),
        u(&t["roles"]["plant"]["counters"]["zoh_ticks"])
    );
    assert_eq!(u(&plant["lateness_us"]["count"]), RT_TICKS);
    // Attitude answered every state it took (ticks) and skipped the others.
    let att = &t["roles"]["attitude"];
    assert!(
        att["counters"].get("polled_inputs").is_none(),
        "no poll lead, no poll counters: {att}"
    );
    assert!(u(&att["report"]["ticks"]) + u(&att["counters"]["skipped_states"]) <= RT_TICKS);
    assert!(u(&att["report"]["ticks"]) >= 1);
    // Guidance: the update at the checkpoint tick at least (t = 2 h is a sampling time).
    assert!(u(&report(&t, "guidance")["ticks"]) >= 1, "{t}");
    for role in ["plant", "guidance", "attitude", "wheels"] {
        let p = dir.join(format!("timing-{role}.json"));
        assert_eq!(json(&p), t["roles"][role], "{role}");
        // The interval log holds exactly the samples of the report.
        let n = hlog_count(&dir.join(format!("timing-{role}.hlog")), "lateness");
        assert_eq!(n, u(&report(&t, role)["lateness_us"]["count"]), "{role}");
        let n = hlog_count(&dir.join(format!("timing-{role}.hlog")), "e2e");
        assert_eq!(n, u(&report(&t, role)["e2e_us"]["count"]), "{role}");
    }
    let text = read(&dir.join("timing.txt"));
    for role in ["plant", "guidance", "attitude", "wheels"] {
        assert!(text.contains(&format!("== {role} ==")), "{text}");
    }
    assert!(
        text.contains("p99.9") && text.contains("lateness"),
        "{text}"
    );
    // The segment's records start at the checkpoint and the result is finite.
    let rec = read(&dir.join("records.csv"));
    assert!(
        rec.lines().nth(1).is_some_and(|l| l.starts_with("7200,")),
        "{rec}"
    );
    let res = json(&dir.join("result.json"));
    assert!(res["final_polar"]
        .as_array()
        .expect("polar")
        .iter()
        .all(|x| x.as_f64().is_some_and(f64::is_finite)));
}

#[test]
fn a_slow_controller_produces_misses_that_are_counted_and_reported() {
    prepare_tables();
    let sb = Sandbox::new("rt_slow_controller");
    // The standard soak for 1 s at 100 Hz (budget 5 ms), attitude sleeping 8 ms before
    // answering every 5th state: each of those ticks gets its torque after the budget.
    let dir = sb.path("soak");
    let soak = workspace().join("scenarios/soak.toml");
    let r = Rig::run(
        &sb,
        "soak",
        &[
            "soak",
            s(&soak),
            "--duration",
            "1s",
            "--rate",
            "100",
            "--json",
            "--out",
            s(&dir),
            "--inject-delay-us",
            "8000",
            "--inject-delay-every",
            "5",
        ],
    );
    let v = r.json();
    let keys: Vec<&str> = [
        "rate_hz",
        "ticks",
        "misses",
        "lateness_us",
        "e2e_us",
        "baseline_lateness_us",
    ]
    .to_vec();
    for k in &keys {
        assert!(v.get(*k).is_some(), "soak JSON lacks {k}: {v}");
    }
    for k in ["p50", "p99", "p999", "max"] {
        assert!(v["lateness_us"][k].is_number(), "{v}");
        assert!(v["e2e_us"][k].is_number(), "{v}");
    }
    assert!(v["baseline_lateness_us"].is_null(), "no --baseline: {v}");
    assert_eq!(v["rate_hz"].as_f64(), Some(100.0));
    assert_eq!(u(&v["ticks"]), 100);
    let t = json(&dir.join("timing.json"));
    let injected = u(&t["roles"]["attitude"]["counters"]["injected_delays"]);
    // Ticks 0, 5, ..., 95: every one of them is a miss, answered late or not at all.
    assert!((1..=20).contains(&injected), "{injected}");
    assert!(u(&v["misses"]) >= 20, "{v}");
    assert_eq!(u(&v["misses"]), u(&report(&t, "plant")["misses"]));
    assert_eq!(
        u(&v["misses"]),
        u(&t["roles"]["plant"]["counters"]["zoh_ticks"])
    );
    assert_eq!(u(&v["misses_by_role"]["plant"]), u(&v["misses"]));
    // Every miss is logged and attributed exactly once (issue 13): with or without steal,
    // and late wake-up or chain late. The injected ones woke in time (the delay is the
    // controller's), so at least those 20 are chain late.
    let misses = u(&v["misses"]);
    assert_eq!(u(&v["misses_not_logged"]), 0, "{v}");
    assert_eq!(
        u(&v["misses_with_steal"]) + u(&v["misses_without_steal"]),
        misses,
        "{v}"
    );
    assert!(
        u(&v["late_wakeup_with_steal"]) <= u(&v["misses_with_steal"]),
        "{v}"
    );
    assert!(
        u(&v["late_wakeup_without_steal"]) <= u(&v["misses_without_steal"]),
        "{v}"
    );
    assert_eq!(
        u(&v["chain_late"]) + u(&v["late_wakeup_with_steal"]) + u(&v["late_wakeup_without_steal"]),
        misses,
        "{v}"
    );
    assert!(u(&v["chain_late"]) >= 20, "{v}");
    assert_eq!(
        t["roles"]["plant"]["miss_events"].as_array().map(Vec::len),
        Some(misses as usize),
        "{t}"
    );
    assert!(v["steal_ms"].as_f64().is_some_and(|x| x >= 0.0), "{v}");
    assert!(
        v["ratios_concurrent"].is_null(),
        "no --baseline concurrent: {v}"
    );
    // The late answers arrived after the plant had moved on: counted, not applied.
    assert!(
        u(&t["roles"]["plant"]["counters"]["late_telemetry"]) >= 1,
        "{t}"
    );
    assert!(read(&dir.join("timing.txt")).contains("zoh_ticks"));
    // Memory was sampled for every role.
    for role in ["plant", "guidance", "attitude", "wheels"] {
        assert!(u(&v["rss_kb"][role]["start"]) > 0, "{role}: {v}");
    }
}

#[test]
fn soak_without_cyclictest_says_so_and_still_soaks() {
    prepare_tables();
    let sb = Sandbox::new("rt_soak_no_cyclictest");
    let dir = sb.path("soak");
    let soak = workspace().join("scenarios/soak.toml");
    let out = sb.path("soak.stdout");
    let err = sb.path("soak.stderr");
    // No PATH: the rig starts its processes by absolute path, cyclictest cannot be found.
    let mut child = rig()
        .env("PATH", "")
        .args([
            "soak",
            s(&soak),
            "--duration",
            "0.5s",
            "--rate",
            "100",
            "--baseline",
            "--json",
            "--out",
            s(&dir),
        ])
        .stdout(File::create(&out).expect("stdout"))
        .stderr(File::create(&err).expect("stderr"))
        .spawn()
        .expect("rig soak");
    let st = wait_exit(&mut child, "rig soak without cyclictest");
    assert!(st.success(), "{st}\n{}", read(&err));
    let v: serde_json::Value =
        serde_json::from_str(read(&out).lines().last().expect("JSON line")).expect("JSON");
    assert!(v["baseline_lateness_us"].is_null(), "{v}");
    assert!(v["ratios"].is_null(), "{v}");
    assert!(
        v["baseline_command"]
            .as_str()
            .is_some_and(|c| c.contains("cyclictest not found") && c.contains("rt-tests")),
        "{v}"
    );
    assert!(read(&err).contains("rt-tests"), "{}", read(&err));
    assert_eq!(u(&v["ticks"]), 50);
    assert_eq!(json(&dir.join("soak.json"))["ticks"], v["ticks"]);
}

/// A scripted `link_delay` (issue 15): attitude uses each state 3 ms after its publish
/// stamp for ticks [1000, 2000) of a 3000-tick real-time run at 100 Hz. Truth: the event
/// window (events.csv), and the delay as a lower bound: a delayed state is answered no
/// earlier than its stamp plus 3 ms, so the attitude's largest e2e is at least 3000 µs,
/// and no input outside the window is delayed. No latency upper bound is asserted.
#[test]
fn a_scripted_link_delay_holds_each_input_of_its_window_for_its_delay() {
    prepare_tables();
    let sb = Sandbox::new("rt_link_delay");
    let base = read(&workspace().join("scenarios/soak.toml"));
    let text = base.replace(
        "record_every_s = 600.0",
        "record_every_s = 600.0\nstop_after_days = 0.034722222222222224",
    );
    let sc = sb.path("delay.toml");
    std::fs::write(
        &sc,
        format!("{text}\n[[event]]\nat_s = 1000.0\nduration_s = 1000.0\naction = \"link_delay\"\nrole = \"attitude\"\ndelay_us = 3000.0\n"),
    )
    .expect("scenario");
    let dir = sb.path("run");
    Rig::run(&sb, "delay", &["run", s(&sc), "--json", "--out", s(&dir)]);
    let ev = read(&dir.join("events.csv"));
    assert!(
        ev.contains("\n1000,1000,0,link_delay,role=attitude;delay_us=3000,start\n"),
        "{ev}"
    );
    assert!(
        ev.contains("\n2000,2000,0,link_delay,role=attitude;delay_us=3000,end\n"),
        "{ev}"
    );
    let t = json(&dir.join("timing-attitude.json"));
    let delayed = u(&t["counters"]["delayed_inputs"]);
    let skipped = u(&t["counters"]["skipped_states"]);
    // Every state of the window is delayed, unless a newer one replaced it first.
    assert!(
        delayed <= 1000 && delayed + skipped >= 1000,
        "{delayed} delayed, {skipped} skipped"
    );
    assert!(
        t["report"]["e2e_us"]["max"].as_f64().unwrap() >= 3000.0,
        "{}",
        t["report"]
    );
    // Lockstep cannot delay a link: refused at load.
    let lock = sb.path("lockstep.toml");
    std::fs::write(
        &lock,
        read(&sc).replace("mode = \"realtime\"", "mode = \"lockstep\""),
    )
    .unwrap();
    let out = rig()
        .args(["run", s(&lock), "--out", s(&sb.path("refused"))])
        .output()
        .expect("rig run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("a link delay needs mode = \"realtime\""),
        "{stderr}"
    );
}

/// `[realtime] poll_lead_us` (issue 13 item 5): attitude and the wheels predict each input
/// from the earlier arrivals and poll for it. Truth: the plant's tick grid, through the
/// followers' own counts: every input they took after the first (which has no prediction)
/// falls before, inside or after its poll window, so the three counters add up to the
/// inputs taken minus one. Inside the window must be most of them; a prediction that is off
/// by a period or more (a grid on tick numbers after a skipped slot, a wrong origin) puts
/// nearly all of them outside, as it did while this was built. The window here is generous
/// (a 1 ms lead and the 2.5 ms budget of a 5 ms period), so a busy machine stays inside.
/// A lead of a period or more is refused before anything starts.
#[test]
fn followers_that_poll_ahead_find_their_inputs_inside_the_predicted_window() {
    prepare_tables();
    let sb = Sandbox::new("rt_poll_lead");
    const TICKS: u64 = 600; // 3 s at 200 Hz
    let run = |name: &str, lead_us: f64| {
        scenario(
            &sb,
            name,
            &[
                (
                    "stop_after_days",
                    toml::Value::Float((TICKS as f64 - 0.5) / 86400.0),
                ),
                ("mode", toml::Value::String("realtime".into())),
                ("time_scale", toml::Value::Float(200.0)),
            ],
            &format!("\n[realtime]\npoll_lead_us = {lead_us:?}\n"),
        )
    };
    let sc = run("lead", 1000.0);
    let dir = sb.path("lead-run");
    let r = Rig::run(&sb, "lead", &["run", s(&sc), "--json", "--out", s(&dir)]);
    let t = r.json()["timing"].clone();
    assert_eq!(u(&report(&t, "plant")["ticks"]), TICKS, "{t}");
    for role in ["attitude", "wheels"] {
        let c = &t["roles"][role]["counters"];
        let taken = u(&report(&t, role)["ticks"]);
        let (inside, before, after) = (
            u(&c["polled_inputs"]),
            u(&c["inputs_before_poll"]),
            u(&c["inputs_after_poll"]),
        );
        assert_eq!(inside + before + after, taken - 1, "{role}: {c}");
        assert!(taken > TICKS / 2, "{role} took {taken} of {TICKS}: {c}");
        assert!(
            inside * 4 >= taken * 3,
            "{role}: {inside} of {taken} inside: {c}"
        );
    }
    // The role file carries the lead to every process (without one it holds no key, and
    // the counters are not written: the segment test above).
    let roles = read(&dir.join("roles.toml"));
    assert!(roles.contains("poll_lead_us = 1000"), "{roles}");
    // A lead of the whole period (5 ms) is refused in one line naming the key.
    let bad = run("bad", 5000.0);
    let out = rig()
        .args(["run", s(&bad), "--out", s(&sb.path("bad-run"))])
        .output()
        .expect("rig run");
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.lines()
            .any(|l| l
                .contains("[realtime] poll_lead_us = 5000: must be below the period (5000 µs)")),
        "{err}"
    );
}
