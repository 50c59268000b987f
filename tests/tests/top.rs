//! End-to-end tests of the operator's view (issue 17): `rig top` in a real terminal (tmux:
//! `new-session -d`, `send-keys`, `capture-pane -p`) on a live real-time soak, asserting on
//! what the screen shows; the progress line on a terminal and its silence on a file; and
//! iceoryx2's own `iox2 service list` run from a run folder with no edit, when `iox2` is on
//! the PATH (otherwise the test says it skipped that check; it never passes it by pretending).
//!
//! Truth: the soak's own files (its prefix in `processes.json`, the verdict in
//! `result.json`), the topology's service names (`ipc_types::Topic::ALL`), and the
//! prefix's shared memory being gone after everybody left.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use e2e::*;

fn on_path(exe: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join(exe))
            .find(|f| f.is_file())
    })
}

fn tmux(args: &[&str]) -> String {
    let o = Command::new("tmux").args(args).output().expect("tmux runs");
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// One tmux server of its own (`-L`), so a user's sessions are never touched.
struct Tmux {
    socket: String,
}

impl Tmux {
    fn new(name: &str, width: u32, height: u32, cmd: &str) -> Self {
        let socket = format!("hil-e2e-{name}-{}", std::process::id());
        let t = Self { socket };
        let (w, h) = (width.to_string(), height.to_string());
        let st = Command::new("tmux")
            .args([
                "-L",
                &t.socket,
                "new-session",
                "-d",
                "-s",
                "t",
                "-x",
                &w,
                "-y",
                &h,
                cmd,
            ])
            .status()
            .expect("tmux new-session");
        assert!(st.success(), "tmux new-session failed");
        t
    }
    /// Opens a second window running `cmd`. tmux's own refusal is retried a few times
    /// (once, in a clean-clone CI run, `new-window` failed while the session was there and
    /// the next run passed); what tmux said and its sessions go into the failure.
    fn window(&self, cmd: &str) {
        let mut said = String::new();
        for _ in 0..5 {
            let o = Command::new("tmux")
                .args(["-L", &self.socket, "new-window", "-t", "t", cmd])
                .output()
                .expect("tmux new-window");
            if o.status.success() {
                return;
            }
            said = format!(
                "{}: {}",
                o.status,
                String::from_utf8_lossy(&o.stderr).trim()
            );
            std::thread::sleep(Duration::from_millis(300));
        }
        let sessions = tmux(&["-L", &self.socket, "list-sessions"]);
        panic!("tmux new-window failed 5 times ({said}); sessions: {sessions:?}");
    }
    fn capture(&self, window: u32) -> String {
        tmux(&[
            "-L",
            &self.socket,
            "capture-pane",
            "-p",
            "-t",
            &format!("t:{window}"),
        ])
    }
    fn keys(&self, window: u32, keys: &str) {
        tmux(&[
            "-L",
            &self.socket,
            "send-keys",
            "-t",
            &format!("t:{window}"),
            keys,
        ]);
    }
    /// Waits until window `w`'s screen satisfies `ok`; returns that screen.
    fn wait_for(&self, w: u32, what: &str, ok: impl Fn(&str) -> bool) -> String {
        let t0 = Instant::now();
        loop {
            let s = self.capture(w);
            if ok(&s) {
                return s;
            }
            assert!(
                t0.elapsed() < WATCHDOG,
                "watchdog: {what} never shown; last screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        tmux(&["-L", &self.socket, "kill-server"]);
    }
}

fn prefix_of(dir: &Path) -> String {
    json(&dir.join("processes.json"))["prefix"]
        .as_str()
        .expect("prefix")
        .to_string()
}

#[test]
fn rig_top_in_a_terminal_shows_the_live_soak_and_its_verdict_and_leaves_with_q() {
    assert!(
        on_path("tmux").is_some(),
        "tmux is needed for this test (apt-get install -y tmux; .ci/run installs it)"
    );
    prepare_tables();
    let sb = Sandbox::new("top-tmux");
    let run = sb.path("soak");
    let rig_bin = bin_dir().join("rig");
    // The soak's stderr is the terminal of window 0: its progress line shows there.
    let soak = format!(
        "cd {} && HIL_RIG_CACHE={} {} soak scenarios/soak.toml --duration 12s --rate 100 --out {}; echo SOAK-EXIT $?; sleep 600",
        path_str(&workspace()),
        path_str(&cache_dir()),
        path_str(&rig_bin),
        path_str(&run),
    );
    let t = Tmux::new("top", 132, 44, &soak);
    wait_until("the soak's processes.json", || {
        run.join("processes.json").is_file().then_some(())
    });
    let prefix = prefix_of(&run);
    t.window(&format!(
        "{} top {}; echo TOP-EXIT $?; sleep 600",
        path_str(&rig_bin),
        path_str(&run)
    ));
    // Live: every role running, the real-time section with a logged interval, rates.
    let live = t.wait_for(1, "the live view", |s| {
        ["plant", "guidance", "attitude", "wheels"]
            .iter()
            .all(|r| s.contains(&format!("{r:<9} Running")))
            && s.contains("real time x100")
            && s.contains("ticks/s")
            && s.contains("lateness of the last logged interval")
            && !s.contains("no interval logged yet")
    });
    println!("rig top during the soak:\n{live}");
    assert!(live.contains(&format!("prefix {prefix}")), "{live}");
    assert!(live.contains("mission time"), "{live}");
    // The soak's own terminal shows the progress line while it runs.
    let progress = t.capture(0);
    assert!(
        progress.contains("ticks/s | ETA"),
        "no progress line on the soak's terminal:\n{progress}"
    );
    // The end: the verdict the rig wrote.
    let end = t.wait_for(1, "the verdict", |s| s.contains("RUN ENDED | verdict: OK"));
    println!("rig top after the soak:\n{end}");
    assert!(
        json(&run.join("result.json"))
            .get("verdict")
            .is_none_or(|v| v == "ok"),
        "the folder's verdict is not ok"
    );
    t.wait_for(0, "the soak's exit", |s| s.contains("SOAK-EXIT 0"));
    // q leaves, exit status 0, and nothing of the prefix is left behind.
    t.keys(1, "q");
    t.wait_for(1, "rig top's exit", |s| s.contains("TOP-EXIT 0"));
    wait_until("the prefix's shared memory is gone", || {
        shm_files(&prefix).is_empty().then_some(())
    });
}

#[test]
fn iox2_lists_the_live_rigs_services_from_the_run_folder_and_progress_is_silent_off_a_terminal() {
    prepare_tables();
    let sb = Sandbox::new("top-iox2");
    let run = sb.path("soak");
    let err = sb.path("soak.stderr");
    let mut child = rig()
        .args([
            "soak",
            "scenarios/soak.toml",
            "--duration",
            "6s",
            "--rate",
            "50",
            "--out",
        ])
        .arg(&run)
        .current_dir(workspace())
        .stdout(File::create(sb.path("soak.stdout")).expect("stdout"))
        .stderr(File::create(&err).expect("stderr"))
        .spawn()
        .expect("rig soak");
    wait_until("the soak's processes.json", || {
        run.join("processes.json").is_file().then_some(())
    });
    let cfg = read(&run.join("config/iceoryx2.toml"));
    let prefix = prefix_of(&run);
    assert!(
        cfg.contains(&prefix),
        "config/iceoryx2.toml lacks the prefix:\n{cfg}"
    );
    match on_path("iox2") {
        None => println!(
            "SKIPPED the iox2 check: iox2 is not on the PATH \
             (cargo install iceoryx2-cli --version 0.10.0 --locked); nothing was asserted about it"
        ),
        Some(iox2) => {
            let o = Command::new(&iox2)
                .args(["service", "list"])
                .current_dir(&run)
                .output()
                .expect("iox2 runs");
            let out = String::from_utf8_lossy(&o.stdout);
            println!("iox2 service list in {}:\n{out}", run.display());
            assert!(o.status.success(), "iox2 failed: {o:?}");
            for t in ipc_types::Topic::ALL {
                if t == ipc_types::Topic::Heartbeat(ipc_types::Role::Rig) {
                    continue; // defined, not opened by anybody
                }
                assert!(
                    out.contains(t.service_name()),
                    "{} missing in iox2's list:\n{out}",
                    t.service_name()
                );
            }
        }
    }
    let st = wait_exit(&mut child, "rig soak");
    let stderr = read(&err);
    assert!(st.success(), "soak failed: {st}\n{stderr}");
    // stderr is a file: the recipe line, no progress line.
    assert!(stderr.contains("iox2 service list"), "{stderr}");
    assert!(
        !stderr.contains("ETA"),
        "a progress line on a file:\n{stderr}"
    );
    assert!(shm_files(&prefix).is_empty(), "{:?}", shm_files(&prefix));
}

/// Issue 17 item 1: `rig top` only reads. A lockstep run (6 h of GP) through the four
/// processes that `rig top` watches from before its first tick to its verdict is the same
/// run, bit for bit, as the scenario flown in one process. The wheels are external (`--external wheels`), so
/// the run cannot start before the view is up, however fast the machine. Truth: the
/// in-process run (records, guidance log, events, resolved scenario, result without the wall
/// time, `final_polar` bits). The tick rates with and without the view are figures,
/// measured in docs/architecture.md ("Watching a run"), not asserted here.
#[test]
fn a_run_watched_by_rig_top_is_the_same_run_as_in_one_process() {
    assert!(
        on_path("tmux").is_some(),
        "tmux is needed for this test (apt-get install -y tmux; .ci/run installs it)"
    );
    prepare_tables();
    let sb = Sandbox::new("top-same-run");
    let sc = sb.scenario("gp", "gp.toml", 0.25, &[]);
    let ip = sb.path("inprocess");
    let st = rig()
        .args(["run", path_str(&sc), "--inprocess", "--json", "--out"])
        .arg(&ip)
        .stdout(File::create(sb.path("inprocess.stdout")).expect("stdout"))
        .stderr(File::create(sb.path("inprocess.stderr")).expect("stderr"))
        .status()
        .expect("rig run --inprocess");
    assert!(st.success(), "{}", read(&sb.path("inprocess.stderr")));
    let ls = sb.path("lockstep");
    let err = sb.path("lockstep.stderr");
    let mut child = rig()
        .args([
            "run",
            path_str(&sc),
            "--json",
            "--external",
            "wheels",
            "--out",
        ])
        .arg(&ls)
        .stdout(File::create(sb.path("lockstep.stdout")).expect("stdout"))
        .stderr(File::create(&err).expect("stderr"))
        .spawn()
        .expect("rig run");
    let cmd = wait_until("the rig prints the external command", || {
        external_command(&read(&err), "wheels")
    });
    let t = Tmux::new(
        "same-run",
        132,
        44,
        &format!(
            "{} top {}; echo TOP-EXIT $?; sleep 600",
            path_str(&bin_dir().join("rig")),
            path_str(&ls)
        ),
    );
    // The view is up before the first tick: the three started roles beat, the wheels not yet.
    let before = t.wait_for(0, "the view before the Start", |s| {
        ["plant", "guidance", "attitude"]
            .iter()
            .all(|r| s.contains(&format!("{r:<9} Starting")))
            && s.contains(&format!("{:<9} -", "wheels"))
    });
    println!("rig top before the Start:\n{before}");
    let mut wheels = Command::new(&cmd[0])
        .args(&cmd[1..])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(File::create(sb.path("wheels.stderr")).expect("stderr file"))
        .spawn()
        .expect("the external wheels");
    let st = wait_exit(&mut child, "the watched run");
    assert!(st.success(), "{}", read(&err));
    assert!(wait_exit(&mut wheels, "the external wheels").success());
    let end = t.wait_for(0, "the verdict", |s| s.contains("RUN ENDED | verdict: OK"));
    println!("rig top after the run:\n{end}");
    t.keys(0, "q");
    t.wait_for(0, "rig top's exit", |s| s.contains("TOP-EXIT 0"));
    assert_same_run(&ip, &ls);
}
