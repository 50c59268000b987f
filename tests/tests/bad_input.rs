//! Bad input is refused before anything starts (issue 12, items 3 and 4): the real `rig` and
//! role executables, each case one line on stderr naming what is wrong and the allowed range,
//! exit status 2, and no run folder.
//!
//! Truth: the exit status, the exact stderr line, and the absence of the folder the command
//! would have created (`--out`, or `runs/` under the test's working directory).

use std::fs::File;
use std::path::Path;
use std::process::{Command, Stdio};

use e2e::*;

/// Runs `cmd` in `sb` (stdout, stderr to files), waits under the watchdog, asserts exit
/// status 2 and returns stderr.
fn refused(sb: &Sandbox, name: &str, mut cmd: Command) -> String {
    let err = sb.path(&format!("{name}.stderr"));
    let mut child = cmd
        .current_dir(&sb.dir)
        .stdout(File::create(sb.path(&format!("{name}.stdout"))).expect("stdout file"))
        .stderr(File::create(&err).expect("stderr file"))
        .spawn()
        .expect("spawn");
    let st = wait_exit(&mut child, name);
    let text = read(&err);
    assert_eq!(st.code(), Some(2), "{name}: {st}; stderr:\n{text}");
    text
}

/// [`refused`] of a `rig` command: stderr is exactly one line.
fn rig_refused(sb: &Sandbox, name: &str, args: &[&str]) -> String {
    let mut c = rig();
    c.args(args);
    let text = refused(sb, name, c);
    assert_eq!(text.lines().count(), 1, "{name}: not one line:\n{text}");
    text.trim_end().to_string()
}

fn online_cpus() -> usize {
    // SAFETY: sysconf reads a system constant.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    usize::try_from(n).unwrap_or(1).max(1)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

#[test]
fn a_scenario_value_out_of_range_is_one_line_and_exit_2_before_any_folder_for_run_mc_and_soak() {
    let sb = Sandbox::new("bad_input_scenario");
    let file = sb.path("bad.toml");
    std::fs::write(&file, "[run]\ncontrol_period_s = -1\n").expect("scenario");
    let line = format!(
        "rig: error: scenario {}: [run] control_period_s = -1: must be in [0.001, 60] s",
        file.display()
    );
    let out = sb.path("out");
    for (name, args) in [
        ("run-processes", vec!["run", s(&file)]),
        ("run-inprocess", vec!["run", s(&file), "--inprocess"]),
        ("run-out", vec!["run", s(&file), "--out", s(&out)]),
        ("mc", vec!["mc", s(&file), "--out", s(&out)]),
        (
            "soak",
            vec!["soak", s(&file), "--duration", "5", "--out", s(&out)],
        ),
    ] {
        assert_eq!(rig_refused(&sb, name, &args), line, "{name}");
        assert!(!out.exists(), "{name} created {}", out.display());
        assert!(!sb.path("runs").exists(), "{name} created runs/");
    }
    // The other faults of the issue, through the in-process runner.
    for (i, (text, msg)) in [
        (
            "[run]\ncontrol_period_s = nan\n",
            "[run] control_period_s = nan: must be in [0.001, 60] s",
        ),
        (
            "[run]\nstop_after_days = -1\n",
            "[run] stop_after_days = -1: must be 0 (fly to τ = 1) or in (0, 3650] d",
        ),
        (
            "[run]\nstop_after_days = 1e308\nmax_duration_days = 1e308\n",
            "[run] max_duration_days = 1e308: must be in (0, 3650] d",
        ),
        (
            "[run]\nrecord_every_s = -5\n",
            "[run] record_every_s = -5: must be in [control_period_s = 1, 315360000] s",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let f = sb.path(&format!("bad{i}.toml"));
        std::fs::write(&f, text).expect("scenario");
        let got = rig_refused(&sb, &format!("case{i}"), &["run", s(&f), "--inprocess"]);
        assert_eq!(got, format!("rig: error: scenario {}: {msg}", f.display()));
        assert!(!sb.path("runs").exists());
    }
}

#[test]
fn bad_numeric_options_of_rig_are_one_line_and_exit_2_before_anything_starts() {
    let sb = Sandbox::new("bad_input_options");
    let gp = workspace().join("scenarios/gp.toml");
    let soak = workspace().join("scenarios/soak.toml");
    let mc = workspace().join("scenarios/mc.toml");
    let out = sb.path("out");
    let cpu = online_cpus().to_string();
    let cpus = format!(
        "must be `none` or a CPU index in [0, {}] ({} online CPUs)",
        online_cpus() - 1,
        online_cpus()
    );
    for (name, args, line) in [
        (
            "timeout-neg",
            vec!["run", s(&gp), "--start-timeout-s=-5", "--out", s(&out)],
            "invalid value '-5' for '--start-timeout-s <START_TIMEOUT_S>': must be in (0, 86400] s".to_string(),
        ),
        (
            "timeout-nan",
            vec!["run", s(&gp), "--start-timeout-s=nan", "--out", s(&out)],
            "invalid value 'nan' for '--start-timeout-s <START_TIMEOUT_S>': must be in (0, 86400] s".to_string(),
        ),
        (
            "timeout-neg-spaced",
            vec!["run", s(&gp), "--start-timeout-s", "-5", "--out", s(&out)],
            "invalid value '-5' for '--start-timeout-s <START_TIMEOUT_S>': must be in (0, 86400] s".to_string(),
        ),
        (
            "cpu",
            vec!["run", s(&gp), "--cpu", &cpu, "--out", s(&out)],
            format!("invalid value '{cpu}' for '--cpu <CPU>': {cpus}"),
        ),
        (
            "deadline",
            vec!["run", s(&gp), "--deadline-s", "0", "--out", s(&out)],
            "invalid value '0' for '--deadline-s <DEADLINE_S>': must be in (0, 10000] s".to_string(),
        ),
        (
            "soak-duration",
            vec!["soak", s(&soak), "--duration", "-1", "--out", s(&out)],
            "invalid value '-1' for '--duration <DURATION>': must be in (0, 2592000] s".to_string(),
        ),
        (
            "soak-rate",
            vec!["soak", s(&soak), "--duration", "5", "--rate", "nan", "--out", s(&out)],
            "invalid value 'nan' for '--rate <RATE>': must be in (0, 10000] Hz".to_string(),
        ),
        (
            "mc-runs",
            vec!["mc", s(&mc), "--runs", "0", "--out", s(&out)],
            "invalid value '0' for '--runs <RUNS>': must be in [1, 1000000]".to_string(),
        ),
        (
            "mc-jobs",
            vec!["mc", s(&mc), "--jobs", "0", "--out", s(&out)],
            "invalid value '0' for '--jobs <JOBS>': must be in [1, 1024]".to_string(),
        ),
    ] {
        let got = rig_refused(&sb, name, &args);
        assert_eq!(got, format!("rig: error: {line}"), "{name}");
        assert!(!out.exists(), "{name} created {}", out.display());
    }
}

#[test]
fn bad_cpu_and_start_timeout_of_a_role_process_exit_2_naming_the_range() {
    let sb = Sandbox::new("bad_input_roles");
    let cpu = online_cpus().to_string();
    for role in ["plant", "guidance", "attitude", "wheels"] {
        for (flag, value, range) in [
            ("--start-timeout-s", "-5", "must be in (0, 86400] s"),
            ("--start-timeout-s", "nan", "must be in (0, 86400] s"),
            ("--cpu", cpu.as_str(), "online CPUs"),
        ] {
            let mut c = Command::new(bin_dir().join(role));
            c.args(["--prefix", "bad_input_", "--config"])
                .arg(sb.path("roles.toml"))
                .arg(format!("{flag}={value}"))
                .stdin(Stdio::null());
            let text = refused(&sb, &format!("{role}{flag}"), c);
            // clap's own report: the error line first (then its --help tip).
            let first = text.lines().next().unwrap_or("");
            assert!(
                first.starts_with(&format!("error: invalid value '{value}' for '{flag} "))
                    && first.contains(range),
                "{role}: {text}"
            );
            assert!(!text.contains("sched_setaffinity"), "{role}: {text}");
        }
    }
}

/// Issue 12 item 6: `rig run --out DIR` on a folder that is not empty is refused naming it
/// (in process and through the processes, before anything runs, the folder untouched);
/// with `--force` it is emptied first, so nothing of the old run stays beside the new one.
/// Truth: the old files, the exact line, the exit status.
#[test]
fn out_on_a_non_empty_folder_is_refused_naming_it_unless_force_empties_it() {
    prepare_tables();
    let sb = Sandbox::new("bad_input_out");
    let short = sb.scenario("short", "gp.toml", 0.1, &[]);
    let out = sb.path("old run");
    std::fs::create_dir_all(out.join("plots")).expect("old run folder");
    std::fs::write(out.join("fault.json"), "{\"role\": \"old\"}").expect("old fault");
    std::fs::write(out.join("result.json"), "old").expect("old result");
    let line = format!(
        "rig: error: --out {}: the folder is not empty (3 entries: fault.json, plots, result.json); choose another folder, or add --force to empty it first",
        out.display()
    );
    for (name, extra) in [("inprocess", vec!["--inprocess"]), ("processes", vec![])] {
        let mut args = vec!["run", s(&short), "--out", s(&out)];
        args.extend(extra);
        assert_eq!(rig_refused(&sb, name, &args), line, "{name}");
        assert_eq!(read(&out.join("result.json")), "old", "{name}");
    }
    for (name, extra) in [
        ("inprocess-force", vec!["--inprocess"]),
        ("processes-force", vec![]),
    ] {
        std::fs::write(out.join("fault.json"), "{\"role\": \"old\"}").expect("old fault");
        let mut c = rig();
        c.args(["run", s(&short), "--out", s(&out), "--force"])
            .args(extra)
            .current_dir(&sb.dir)
            .stdout(Stdio::null())
            .stderr(File::create(sb.path(&format!("{name}.stderr"))).expect("stderr file"));
        let mut child = c.spawn().expect("spawn");
        let st = wait_exit(&mut child, name);
        let err = read(&sb.path(&format!("{name}.stderr")));
        assert!(st.success(), "{name}: {st}\n{err}");
        assert!(
            !out.join("fault.json").exists(),
            "{name}: the old fault.json stayed"
        );
        assert!(!out.join("plots").exists(), "{name}: the old plots/ stayed");
        let r = json(&out.join("result.json"));
        assert!(r["ticks"].as_u64().is_some_and(|t| t > 0), "{name}: {r}");
    }
}

/// Issue 12 item 5: a checkpoint is refused when one byte of it is flipped (its FNV-1a
/// checksum) and when the scenario does not continue the run that wrote it (a 1 s-step
/// checkpoint for a 0.5 s-step scenario), in process and through the processes: one line
/// naming the file and what differs with both values, exit status 2. Truth: the bytes the
/// test wrote and their FNV-1a (`ipc_types::schema::fnv1a64`), the two steps.
#[test]
fn a_damaged_or_foreign_checkpoint_is_refused_naming_what_differs() {
    use ipc_types::schema::{fnv1a64, FNV_OFFSET_BASIS};
    prepare_tables();
    let sb = Sandbox::new("bad_input_checkpoint");
    let sc = sb.scenario(
        "gp-ck",
        "gp.toml",
        0.1,
        &[("run", "checkpoint_at_tau", 0.001)],
    );
    let dir = sb.path("full");
    let mut child = rig()
        .args(["run", s(&sc), "--inprocess", "--out", s(&dir)])
        .stdout(Stdio::null())
        .stderr(File::create(sb.path("full.stderr")).expect("stderr file"))
        .spawn()
        .expect("spawn");
    let st = wait_exit(&mut child, "the run writing the checkpoint");
    assert!(st.success(), "{}", read(&sb.path("full.stderr")));
    let ck = dir.join("checkpoint.bin");
    let mut bytes = std::fs::read(&ck).expect("checkpoint.bin");
    // One byte in the middle flipped: the stored checksum (the last 8 bytes) no longer
    // matches the content.
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x5a;
    let flipped = sb.path("flipped.bin");
    std::fs::write(&flipped, &bytes).expect("flipped checkpoint");
    let (body, tail) = bytes.split_at(bytes.len() - 8);
    let stored = u64::from_le_bytes(tail.try_into().expect("8 bytes"));
    let damaged = format!(
        "rig: error: checkpoint {}: checksum {stored:016x}, its content hashes to {:016x}: the file is damaged",
        flipped.display(),
        fnv1a64(FNV_OFFSET_BASIS, body)
    );
    // The scenarios that read it write no checkpoint of their own (a run through the
    // processes would note that it cannot).
    let plain = sb.scenario("gp", "gp.toml", 0.1, &[]);
    let half = sb.scenario(
        "gp-half",
        "gp.toml",
        0.1,
        &[("run", "control_period_s", 0.5)],
    );
    let foreign = format!(
        "rig: error: checkpoint {}: written by a run this scenario does not continue: run.control_period_s: checkpoint 1, scenario 0.5",
        ck.display()
    );
    for (name, file, from, line) in [
        ("flipped", &plain, &flipped, &damaged),
        ("foreign", &half, &ck, &foreign),
    ] {
        for (mode, extra) in [("inprocess", Some("--inprocess")), ("processes", None)] {
            let out = sb.path(&format!("{name}-{mode}"));
            let mut args = vec![
                "run",
                s(file),
                "--from-checkpoint",
                s(from),
                "--out",
                s(&out),
            ];
            args.extend(extra);
            let got = rig_refused(&sb, &format!("{name}-{mode}"), &args);
            assert_eq!(&got, line, "{name} {mode}");
            assert!(
                !out.join("records.csv").is_file()
                    || read(&out.join("records.csv")).lines().count() <= 1
            );
        }
    }
}
