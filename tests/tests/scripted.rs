//! Scripted scenario runs end to end: events through the processes against the in-process
//! loop, `rig test` with its table, JUnit and JSON, an impossible bound, bad events.
//!
//! Truth sources: the in-process loop for the processes (bit for bit); the shipped suite's
//! own derived bounds (each case's opening comment) for `rig test`; the event vocabulary of
//! `roles::events` for the refusals.

use e2e::*;

/// `scenarios/gp.toml` flown to `days`, with `extra` TOML appended (events, checks).
fn scenario_with(sb: &Sandbox, name: &str, days: f64, extra: &str) -> std::path::PathBuf {
    let base = read(&workspace().join("scenarios/gp.toml"));
    let text = base.replace(
        "record_every_s = 600.0",
        &format!("record_every_s = 60.0\nstop_after_days = {days}"),
    );
    let p = sb.path(&format!("{name}.toml"));
    std::fs::write(&p, format!("{text}\n{extra}")).expect("scenario");
    p
}

/// `rig run sc --inprocess --out dir`, which must succeed (its stderr otherwise).
fn fly_in_process(sc: &std::path::Path, dir: &std::path::Path) {
    let out = rig()
        .args(["run", path_str(sc), "--inprocess", "--out", path_str(dir)])
        .output()
        .expect("rig run --inprocess");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

const EVENTS: &str = r#"
[[event]]
at_s = 3600.0
duration_s = 1800.0
action = "thrust_outage"

[[event]]
at_s = 2000.0
action = "nav_error"
pos_bias_rtn_m = [5.0, -3.0, 1.0]
pos_sigma_m = 5.0
vel_sigma_m_s = 0.02
seed = 9

[[event]]
at_s = 5000.0
duration_s = 300.0
action = "wheel_fault"
axis = "z"
fault = "no_reply"

[[event]]
when = "t_days >= 0.1"
action = "thrust_scale"
factor = 0.9
"#;

#[test]
fn events_through_the_processes_are_bit_identical_to_the_in_process_loop() {
    prepare_tables();
    let sb = Sandbox::new("scripted-bits");
    let sc = scenario_with(&sb, "events", 0.15, EVENTS);
    let (ip, ls) = (sb.path("ip"), sb.path("ls"));
    for (dir, inprocess) in [(&ip, true), (&ls, false)] {
        let mut c = rig();
        c.args(["run", path_str(&sc), "--out", path_str(dir)]);
        if inprocess {
            c.arg("--inprocess");
        }
        let out = c.output().expect("rig run");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert_same_run(&ip, &ls);
    let ev = read(&ip.join("events.csv"));
    let starts: Vec<&str> = ev.lines().filter(|l| l.ends_with(",start")).collect();
    let ends = ev.lines().filter(|l| l.ends_with(",end")).count();
    assert_eq!(starts.len(), 4, "{ev}");
    assert_eq!(ends, 2, "the outage and the wheel fault end; {ev}");
    // The outage starts at tick 3600 and ends at 5400; the condition fires at 0.1 d.
    assert!(ev.contains("\n3600,3600,0,thrust_outage,,start\n"), "{ev}");
    assert!(ev.contains("\n5400,5400,0,thrust_outage,,end\n"), "{ev}");
    assert!(
        ev.contains("\n8640,8640,3,thrust_scale,factor=0.9,start\n"),
        "{ev}"
    );
    // The recorded navigation error is non-zero from t = 2000 s on, and zero before.
    let rec = read(&ip.join("records.csv"));
    let header: Vec<&str> = rec.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "nav_err_m").unwrap();
    for l in rec.lines().skip(1) {
        let v: Vec<&str> = l.split(',').collect();
        let (t, e): (f64, f64) = (v[0].parse().unwrap(), v[col].parse().unwrap());
        assert_eq!(e > 0.0, t >= 2000.0, "t = {t}: nav_err_m = {e}");
    }
}

#[test]
fn a_scripted_plant_kill_keeps_every_row_up_to_the_tick_before_it() {
    // Truth: the in-process run of the same scenario without the kill (a kill cannot run in
    // process). The plant finishes a tick's row after the next state is out; the kill comes
    // in the lead of tick 3001, so the row of tick 3000 (recorded: every 60 s) must be
    // written before it. The rows up to t = 3000 s are kept byte for byte, none after.
    prepare_tables();
    let sb = Sandbox::new("scripted-plant-kill-rows");
    let ip = sb.path("ip");
    fly_in_process(&scenario_with(&sb, "plain", 0.1, ""), &ip);
    let kill = "[[event]]\nat_tick = 3001\naction = \"role_kill\"\nrole = \"plant\"\n";
    let sc = scenario_with(&sb, "kill", 0.1, kill);
    let dir = sb.path("out");
    let out = rig()
        .args(["run", path_str(&sc), "--out", path_str(&dir)])
        .output()
        .expect("rig run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let f = json(&dir.join("fault.json"));
    assert_eq!(f["role"], "plant", "{f}");
    let want: Vec<String> = read(&ip.join("records.csv"))
        .lines()
        .take(1 + 3000 / 60 + 1) // the header, t = 0, 60, ..., 3000 s
        .map(str::to_owned)
        .collect();
    assert!(
        want.last().is_some_and(|l| l.starts_with("3000,")),
        "{want:?}"
    );
    let got: Vec<String> = read(&dir.join("records.csv"))
        .lines()
        .map(str::to_owned)
        .collect();
    assert_eq!(got, want, "{stderr}");
}

#[test]
fn the_quick_suite_passes_with_junit_and_json() {
    prepare_tables();
    let sb = Sandbox::new("scripted-suite");
    let xml = sb.path("suite.xml");
    let out = rig()
        .args([
            "test",
            path_str(&workspace().join("scenarios/tests")),
            "--quick",
            "--json",
            "--jobs",
            "2",
            "--junit",
            path_str(&xml),
            "--out",
            path_str(&sb.path("runs")),
        ])
        .output()
        .expect("rig test");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("JSON");
    let (checks, passed) = (v["checks"].as_u64().unwrap(), v["passed"].as_u64().unwrap());
    assert!(v["cases"].as_u64().unwrap() >= 5, "{v}");
    assert_eq!((passed, v["failed"].as_u64().unwrap()), (checks, 0), "{v}");
    let x = read(&xml);
    assert_eq!(
        x.matches("<testsuite ").count() as u64,
        v["cases"].as_u64().unwrap()
    );
    assert_eq!(x.matches("<testcase ").count() as u64, checks);
    assert!(!x.contains("<failure"), "{x}");
}

#[test]
fn an_impossible_bound_fails_with_the_value_and_the_bound_in_the_junit() {
    prepare_tables();
    let sb = Sandbox::new("scripted-impossible");
    let sc = scenario_with(
        &sb,
        "impossible",
        0.01,
        "[[check]]\nwhat = \"final_dr_km\"\nmax_abs = 1e-30\n\n[[check]]\nwhat = \"fault\"\nequals = \"none\"\n",
    );
    let xml = sb.path("x.xml");
    let out = rig()
        .args(["test", path_str(&sc), "--junit", path_str(&xml)])
        .args(["--out", path_str(&sb.path("runs"))])
        .output()
        .expect("rig test");
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("1 of 2 checks failed"), "{stderr}");
    let x = read(&xml);
    assert_eq!(x.matches("<failure").count(), 1, "{x}");
    assert!(
        x.contains("bound |x| &lt;= 0.00000000000000000000000000000"),
        "{x}"
    );
}

#[test]
fn bad_events_and_checks_are_refused_naming_the_file_the_entry_the_key_and_the_value() {
    let sb = Sandbox::new("scripted-bad");
    let cases = [
        (
            "[[event]]\nat_s = 10.0\naction = \"warp\"\n",
            "[[event]] #1 (warp): action = \"warp\": unknown action",
        ),
        (
            "[[event]]\nat_s = 10.0\naction = \"thrust_scale\"\nfactor = 5.0\n",
            "[[event]] #1 (thrust_scale): factor = 5: must be in [0, 2]",
        ),
        (
            "[[event]]\nat_s = 10.0\naction = \"thrust_outage\"\n[[event]]\nat_s = -1.0\naction = \"thrust_outage\"\n",
            "[[event]] #2 (thrust_outage): at_s = -1: must be in [0,",
        ),
        (
            "[[event]]\nwhen = \"tau >= x\"\naction = \"thrust_outage\"\n",
            "when = \"tau >= x\": `x` is not a finite number",
        ),
        (
            "[[check]]\nwhat = \"final_dr_km\"\nmax_abs = nan\n",
            "[[check]] #1 (final_dr_km): max_abs = NaN: must be a finite number",
        ),
        (
            "[[event]]\nat_s = 10.0\naction = \"wheel_fault\"\naxis = \"x\"\nfault = \"friction\"\nfactor = 2.0\n",
            "[[event]] #1 (wheel_fault): fault = \"friction\": the ideal wheel model has no friction",
        ),
        (
            "[wheels]\nmodel = \"realistic\"\nbackend = \"serial\"\n[wheels.sim]\nstuck = [false, true, false]\n\
             [[event]]\nat_s = 10.0\nduration_s = 5.0\naction = \"wheel_fault\"\naxis = \"y\"\nfault = \"stuck\"\n",
            "[[event]] #1 (wheel_fault): axis = \"y\": [wheels.sim] stuck seizes that wheel from the start already",
        ),
    ];
    for (i, (extra, want)) in cases.iter().enumerate() {
        let sc = scenario_with(&sb, &format!("bad{i}"), 0.01, extra);
        let dir = sb.path(&format!("out{i}"));
        let out = rig()
            .args(["run", path_str(&sc), "--inprocess", "--out", path_str(&dir)])
            .output()
            .expect("rig run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(path_str(&sc)), "{stderr}");
        assert!(stderr.contains(want), "{stderr}\nwant: {want}");
        assert!(!dir.exists(), "no run folder for a refused scenario");
    }
    // A role_kill cannot run in process: refused before the run starts.
    let sc = scenario_with(
        &sb,
        "kill",
        0.01,
        "[[event]]\nat_s = 10.0\naction = \"role_kill\"\nrole = \"attitude\"\n",
    );
    let out = rig()
        .args(["run", path_str(&sc), "--inprocess"])
        .args(["--out", path_str(&sb.path("kill-out"))])
        .output()
        .expect("rig run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("role_kill or role_restart event needs the processes"),
        "{stderr}"
    );
    assert!(!sb.path("kill-out").exists());
    // A restart is refused in process, in real time and for plant and wheels, one line
    // naming the file, the entry, the key and the value.
    let cases = [
        (
            restart_events("guidance", 10.0, ""),
            true,
            "role_restart event needs the processes",
        ),
        (
            restart_events("attitude", 10.0, ""),
            true,
            "role_restart event needs the processes",
        ),
        (
            restart_events("attitude", 10.0, ""),
            false,
            "a restart is built for lockstep only",
        ),
        (
            restart_events("wheels", 10.0, ""),
            false,
            "[[event]] #1 (role_restart): role = \"wheels\": only \"guidance\" and \"attitude\" can restart",
        ),
        (
            restart_events("plant", 10.0, ""),
            false,
            "[[event]] #1 (role_restart): role = \"plant\": only \"guidance\" and \"attitude\" can restart",
        ),
    ];
    for (i, (extra, inprocess, want)) in cases.iter().enumerate() {
        let sc = scenario_with(&sb, &format!("restart{i}"), 0.01, extra);
        if i == 2 {
            let text = read(&sc).replace("stop_after_days", "mode = \"realtime\"\nstop_after_days");
            std::fs::write(&sc, text).expect("scenario");
        }
        let dir = sb.path(&format!("restart-out{i}"));
        let mut c = rig();
        c.args(["run", path_str(&sc), "--out", path_str(&dir)]);
        if *inprocess {
            c.arg("--inprocess");
        }
        let out = c.output().expect("rig run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(want), "{stderr}\nwant: {want}");
        if want.starts_with("[[event]]") {
            assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
            assert!(stderr.contains(path_str(&sc)), "{stderr}");
        }
        assert!(!dir.exists(), "no run folder for a refused scenario");
    }
    // The rig cannot restart a process it did not start.
    let sc = scenario_with(
        &sb,
        "restart-ext",
        0.01,
        &restart_events("attitude", 10.0, ""),
    );
    let out = rig()
        .args(["run", path_str(&sc), "--external", "attitude"])
        .args(["--out", path_str(&sb.path("restart-ext-out"))])
        .output()
        .expect("rig run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr
            .contains("--external attitude: a role_restart event needs the rig to start attitude"),
        "{stderr}"
    );
}

/// A restart of `role` at `at_s` (and `extra` events after it).
fn restart_events(role: &str, at_s: f64, extra: &str) -> String {
    format!("[[event]]\nat_s = {at_s}\naction = \"role_restart\"\nrole = \"{role}\"\n{extra}")
}

#[test]
fn a_guidance_restart_rejoins_the_lockstep_run_bit_identical_but_the_event_bits() {
    restart_rejoins_the_run_bit_identical("guidance", "");
}

#[test]
fn an_attitude_restart_rejoins_the_lockstep_run_bit_identical_but_the_event_bits() {
    // With the rate feedforward, PD-RM's torque depends on its state (the previous
    // commanded attitude): a restart that lost it would change the torque of the tick it
    // finishes and the flight after it (`roles::attitude` tests show that it does).
    restart_rejoins_the_run_bit_identical("attitude", "[attitude]\nrate_feedforward = true\n");
}

/// Truth: the same scenario without the event, in process. After a restart of `role` the
/// run is the same flight: guidance.csv and result.json byte for byte (but the wall time),
/// records.csv too except its `events` column, which shows the restart's bit on the
/// restart's ticks. Those are derived from the undisturbed run's guidance.csv: the first
/// sampling tick at or after the trigger, and the tick before it. `config`: TOML for both
/// runs.
fn restart_rejoins_the_run_bit_identical(role: &str, config: &str) {
    prepare_tables();
    let sb = Sandbox::new(&format!("scripted-restart-{role}"));
    let at_s = 10_000.0;
    let base = scenario_with(&sb, "base", 0.3, config);
    let rs = scenario_with(
        &sb,
        "restart",
        0.3,
        &format!("{config}{}", restart_events(role, at_s, "")),
    );
    let (ip, ls) = (sb.path("ip"), sb.path("ls"));
    fly_in_process(&base, &ip);
    let out = rig()
        .args(["run", path_str(&rs), "--out", path_str(&ls)])
        .output()
        .expect("rig run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // The sampling tick of the restart, from the undisturbed guidance log (its `t_s`
    // column; Δt = 1 s, so the tick is t_s).
    let glog = read(&ip.join("guidance.csv"));
    let k_s: u64 = glog
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse::<f64>().unwrap())
        .find(|&t| t >= at_s)
        .expect("a sampling tick after the trigger") as u64;
    assert!(
        stderr.contains(&format!(
            "{role} killed at tick {k_s} by its scripted role_restart"
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!("{role}: restarted; finished tick {k_s}")),
        "{stderr}"
    );
    let procs = json(&ls.join("processes.json"));
    assert!(procs["pids"][role].as_u64().is_some(), "{procs}");
    assert!(
        !ls.join("fault.json").exists(),
        "a scripted restart is not a fault"
    );
    let ev = read(&ls.join("events.csv"));
    assert!(
        ev.contains(&format!(
            "\n{},{},0,role_restart,role={role},start\n",
            k_s - 1,
            k_s - 1
        )),
        "{ev}"
    );
    assert!(
        ev.contains(&format!(
            "\n{},{},0,role_restart,role={role},end\n",
            k_s + 1,
            k_s + 1
        )),
        "{ev}"
    );
    assert!(
        read(&ip.join("guidance.csv")) == read(&ls.join("guidance.csv")),
        "guidance.csv differs"
    );
    assert_eq!(result_without_wall(&ip), result_without_wall(&ls));
    // records.csv: the same rows but for the events column on the restart's ticks.
    let (a, b) = (read(&ip.join("records.csv")), read(&ls.join("records.csv")));
    let col = a
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == "events")
        .unwrap();
    assert_eq!(a.lines().count(), b.lines().count());
    let mut marked = 0;
    for (ra, rb) in a.lines().zip(b.lines()).skip(1) {
        let (va, vb): (Vec<&str>, Vec<&str>) = (ra.split(',').collect(), rb.split(',').collect());
        let tick: u64 = va[0].parse().unwrap();
        let on = tick + 1 == k_s || tick == k_s;
        assert_eq!(vb[col], if on { "1" } else { "0" }, "tick {tick}");
        marked += usize::from(on);
        let (mut ma, mut mb) = (va.clone(), vb.clone());
        ma.remove(col);
        mb.remove(col);
        assert_eq!(ma, mb, "tick {tick}: a record differs after the restart");
    }
    assert!(
        marked >= 1,
        "the restart tick {k_s} is a recorded row (every 60 s)"
    );
    // Every role's deadlines held: none missed.
    let h = json(&ls.join("health.json"));
    for r in ["plant", "guidance", "attitude", "wheels"] {
        assert_eq!(h[r]["missed_deadlines"], 0, "{r}: {h}");
    }
}

#[test]
fn a_guidance_crash_after_its_restart_is_still_a_named_fault() {
    crash_after_restart_is_a_fault("guidance");
}

#[test]
fn an_attitude_crash_after_its_restart_is_still_a_named_fault() {
    crash_after_restart_is_a_fault("attitude");
}

/// Truth: the supervision rule: only a death that left a restart point one generation
/// newer than the restarts done is a restart; a role_kill of `role` after its restart is a
/// crash.
fn crash_after_restart_is_a_fault(role: &str) {
    prepare_tables();
    let sb = Sandbox::new(&format!("scripted-restart-crash-{role}"));
    let kill = format!("[[event]]\nat_s = 20000.0\naction = \"role_kill\"\nrole = \"{role}\"\n");
    let sc = scenario_with(&sb, "crash", 0.3, &restart_events(role, 10_000.0, &kill));
    let dir = sb.path("out");
    let out = rig()
        .args(["run", path_str(&sc), "--out", path_str(&dir)])
        .output()
        .expect("rig run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("{role}: restarted; finished tick")),
        "{stderr}"
    );
    let f = json(&dir.join("fault.json"));
    assert_eq!(f["role"], role, "{f}");
    assert_eq!(f["kind"], "died", "{f}");
    // The kill is at tick 20 000 at the earliest (Δt = 1 s; attitude: that tick, guidance:
    // its next sampling tick), long after the restart (tick 14 400); the fault names the
    // newest tick the heartbeats had completed, one before at least.
    assert!(f["tick"].as_u64().unwrap() >= 19_999, "{f}");
    assert!(
        read(&dir.join("records.csv")).lines().count() > 300,
        "records kept"
    );
}
