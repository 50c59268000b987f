//! Rigs of several users on one host (issue 12, item 9): everything a run creates is
//! owner-only, a planted or foreign file is refused naming it and its owner, and two users
//! each run their own rig side by side.
//!
//! The other user is `nobody` (uid 65534, or 65533 for the planted-folder case), entered with
//! `setpriv --reuid=U --regid=U --clear-groups` (util-linux); the tests need root for that and
//! to plant files, and are skipped with a message otherwise. Each run waits for an
//! `--external wheels` process before its Start, a pause without any timing: its other
//! processes have created their nodes and ports, so their files in `/dev/shm` exist.
//!
//! Truth: the owner and the mode bits of the files (`stat`), the exit statuses, `fault.json`,
//! `result.json` and the error lines.

use std::fs::File;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use e2e::*;

/// The second user (`nobody`).
const NOBODY: u32 = 65534;

/// Why the test cannot run here, if it cannot (not root, or no `setpriv`).
fn cannot_switch_users() -> Option<&'static str> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Some("not root: cannot run a process as another user or plant files");
    }
    let found = Command::new("setpriv")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    (!found).then_some("setpriv (util-linux) not found")
}

macro_rules! skip_unless_users {
    () => {
        if let Some(why) = cannot_switch_users() {
            eprintln!("SKIPPED: {why}");
            return;
        }
    };
}

/// A folder of the sandbox owned by `uid` (for its run folders).
fn home(sb: &Sandbox, uid: u32) -> PathBuf {
    let d = sb.path(&format!("home-{uid}"));
    std::fs::create_dir_all(&d).expect("home");
    chown(&d, uid);
    d
}

fn chown(p: &Path, uid: u32) {
    let c = std::ffi::CString::new(path_str(p)).expect("path");
    // SAFETY: a valid NUL-terminated path.
    let rc = unsafe { libc::chown(c.as_ptr(), uid, uid) };
    assert_eq!(
        rc,
        0,
        "chown {}: {}",
        p.display(),
        std::io::Error::last_os_error()
    );
}

/// A copy of the table cache every user can read.
fn shared_cache(sb: &Sandbox) -> PathBuf {
    prepare_tables();
    let d = sb.path("cache");
    std::fs::create_dir_all(&d).expect("cache copy");
    for e in std::fs::read_dir(cache_dir()).expect("cache").flatten() {
        let to = d.join(e.file_name());
        std::fs::copy(e.path(), &to).expect("copying a table");
        std::fs::set_permissions(&to, std::fs::Permissions::from_mode(0o644)).expect("chmod");
    }
    std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    d
}

/// `rig --cache-dir CACHE ARGS…` as `uid` (through setpriv unless root), stdout and stderr
/// to `<sandbox>/<name>.stdout|.stderr`.
fn rig_as(sb: &Sandbox, name: &str, uid: u32, cache: &Path, args: &[&str]) -> Child {
    let rig = bin_dir().join("rig");
    let mut c = if uid == 0 {
        Command::new(&rig)
    } else {
        let mut c = Command::new("setpriv");
        c.arg(format!("--reuid={uid}"))
            .arg(format!("--regid={uid}"))
            .arg("--clear-groups")
            .arg("--")
            .arg(&rig);
        c
    };
    c.arg("--cache-dir")
        .arg(cache)
        .args(args)
        .stdin(Stdio::null())
        .stdout(File::create(sb.path(&format!("{name}.stdout"))).expect("stdout"))
        .stderr(File::create(sb.path(&format!("{name}.stderr"))).expect("stderr"))
        .spawn()
        .expect("starting rig")
}

/// Starts the external wheels process the rig of `name` printed, as `uid`.
fn external_wheels(sb: &Sandbox, name: &str, uid: u32) -> Child {
    let err = sb.path(&format!("{name}.stderr"));
    let cmd = wait_until("the rig prints the wheels command", || {
        external_command(&read(&err), "wheels")
    });
    let mut c = if uid == 0 {
        Command::new(&cmd[0])
    } else {
        let mut c = Command::new("setpriv");
        c.arg(format!("--reuid={uid}"))
            .arg(format!("--regid={uid}"))
            .arg("--clear-groups")
            .arg("--")
            .arg(&cmd[0]);
        c
    };
    c.args(&cmd[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(File::create(sb.path(&format!("{name}-wheels.stderr"))).expect("stderr"))
        .spawn()
        .expect("starting the external wheels")
}

/// The prefix of a run (its `processes.json`, written once its processes are started).
fn prefix_of(run: &Path) -> String {
    let p = run.join("processes.json");
    wait_until("processes.json", || {
        serde_json::from_str::<serde_json::Value>(&read(&p))
            .ok()
            .and_then(|v| v["prefix"].as_str().map(str::to_string))
    })
}

/// Every file of `prefix` in `/dev/shm` belongs to `uid` and gives nobody else any access;
/// the node-management file (0666 in iceoryx2) among them. Returns `ls -l`-like lines.
fn assert_owner_only(prefix: &str, uid: u32) -> Vec<String> {
    let files = shm_files(prefix);
    assert!(
        files.iter().any(|f| f.ends_with(".global_mgmt")),
        "no node-management file for {prefix}: {files:?}"
    );
    let mut lines = Vec::new();
    for f in &files {
        let md = std::fs::metadata(Path::new("/dev/shm").join(f)).expect("stat");
        assert_eq!(md.uid(), uid, "/dev/shm/{f} belongs to uid {}", md.uid());
        assert_eq!(
            md.mode() & 0o077,
            0,
            "/dev/shm/{f} is mode {:04o}",
            md.mode() & 0o7777
        );
        lines.push(format!(
            "{:04o} {} /dev/shm/{f}",
            md.mode() & 0o7777,
            md.uid()
        ));
    }
    lines
}

/// iceoryx2's root folder of `uid` is a 0700 folder of that user.
fn assert_private_root(uid: u32) {
    let d = PathBuf::from(format!("/tmp/hil-rig-{uid}"));
    let md = std::fs::symlink_metadata(&d).expect("the user's iceoryx2 root");
    assert!(md.file_type().is_dir(), "{}", d.display());
    assert_eq!(md.uid(), uid, "{}", d.display());
    assert_eq!(
        md.mode() & 0o777,
        0o700,
        "{} mode {:o}",
        d.display(),
        md.mode()
    );
}

fn pids(run: &Path) -> Vec<u32> {
    json(&run.join("processes.json"))["pids"]
        .as_object()
        .expect("pids")
        .values()
        .filter_map(|p| p.as_u64().map(|p| p as u32))
        .collect()
}

#[test]
fn two_users_run_their_own_rigs_side_by_side_and_every_file_is_owner_only() {
    skip_unless_users!();
    let sb = Sandbox::new("shared_two_users");
    let cache = shared_cache(&sb);
    let sc = sb.scenario("gp", "gp.toml", 0.05, &[]);
    let mut runs = Vec::new();
    for (uid, name) in [(0, "root"), (NOBODY, "nobody")] {
        let run = home(&sb, uid).join("run");
        let args = [
            "run",
            path_str(&sc),
            "--json",
            "--out",
            path_str(&run),
            "--external",
            "wheels",
            "--start-timeout-s",
            "250",
        ];
        let child = rig_as(&sb, name, uid, &cache, &args);
        runs.push((uid, name, run, child));
    }
    // Both rigs wait for their wheels: their other processes and ports exist.
    let mut prefixes = Vec::new();
    for (uid, name, run, _) in &runs {
        let prefix = prefix_of(run);
        wait_until("the rig prints the wheels command", || {
            external_command(&read(&sb.path(&format!("{name}.stderr"))), "wheels")
        });
        let lines = assert_owner_only(&prefix, *uid);
        eprintln!(
            "{name} ({prefix}), while waiting for its wheels:\n{}",
            lines.join("\n")
        );
        assert_private_root(*uid);
        prefixes.push(prefix);
    }
    assert_ne!(prefixes[0], prefixes[1]);
    let mut wheels: Vec<Child> = runs
        .iter()
        .map(|(uid, name, _, _)| external_wheels(&sb, name, *uid))
        .collect();
    for ((uid, name, run, child), w) in runs.iter_mut().zip(&mut wheels) {
        let st = wait_exit(child, name);
        let err = read(&sb.path(&format!("{name}.stderr")));
        assert!(st.success(), "{name}: {st}\n{err}");
        assert!(
            wait_exit(w, "the external wheels").success(),
            "{name} wheels"
        );
        let v = json(&run.join("result.json"));
        assert!(v["ticks"].as_u64().expect("ticks") > 0, "{v}");
        assert_eq!(
            std::fs::metadata(run.join("result.json"))
                .expect("stat")
                .uid(),
            *uid
        );
        assert!(!err.contains("InsufficientPermissions"), "{err}");
        let mut p = pids(run);
        p.push(w.id());
        assert_gone_and_clean(run, p);
    }
}

#[test]
fn a_planted_file_for_the_prefix_is_refused_naming_it_and_its_owner() {
    skip_unless_users!();
    let sb = Sandbox::new("shared_planted_file");
    let sc = sb.scenario("gp", "gp.toml", 0.01, &[]);
    let prefix = format!("planted{}_", std::process::id());
    // What another user can do in advance: the file iceoryx2 opens for the prefix's first node.
    let planted = PathBuf::from(format!("/dev/shm/{prefix}node.0_10_0.global_mgmt"));
    std::fs::write(&planted, b"not iceoryx2's").expect("planting");
    std::fs::set_permissions(&planted, std::fs::Permissions::from_mode(0o666)).expect("chmod");
    chown(&planted, NOBODY);
    let run = sb.path("run");
    let args = [
        "run",
        path_str(&sc),
        "--out",
        path_str(&run),
        "--prefix",
        &prefix,
    ];
    let mut child = rig_as(&sb, "root", 0, &cache_dir(), &args);
    let st = wait_exit(&mut child, "rig on a planted prefix");
    let err = read(&sb.path("root.stderr"));
    let _ = std::fs::remove_file(&planted);
    assert_eq!(st.code(), Some(1), "{st}\n{err}");
    let line = format!(
        "rig: error: prefix {prefix}: {} (owner uid 65534 (nobody), mode 0666) belongs to another user (planted, or another user's rig): refusing to start on it; choose another --prefix",
        planted.display()
    );
    assert_eq!(err.trim_end().lines().last(), Some(line.as_str()), "{err}");
    assert!(
        !run.join("processes.json").exists(),
        "processes were started"
    );
    assert!(shm_files(&prefix).is_empty(), "{:?}", shm_files(&prefix));
}

#[test]
fn a_planted_iceoryx2_folder_is_refused_naming_it_and_its_owner() {
    skip_unless_users!();
    // A user of its own (no other test runs as it): its folder planted by root.
    const UID: u32 = 65533;
    let sb = Sandbox::new("shared_planted_root");
    let cache = shared_cache(&sb);
    let sc = sb.scenario("gp", "gp.toml", 0.01, &[]);
    let root = PathBuf::from(format!("/tmp/hil-rig-{UID}"));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir(&root).expect("planting the folder");
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let run = home(&sb, UID).join("run");
    let args = ["run", path_str(&sc), "--out", path_str(&run)];
    let mut child = rig_as(&sb, "planted", UID, &cache, &args);
    let st = wait_exit(&mut child, "rig with a planted iceoryx2 folder");
    let err = read(&sb.path("planted.stderr"));
    let _ = std::fs::remove_dir_all(&root);
    assert_eq!(st.code(), Some(1), "{st}\n{err}");
    let line = err
        .trim_end()
        .lines()
        .last()
        .unwrap_or_default()
        .to_string();
    for w in [
        "rig: error: ",
        "iceoryx2 root folder /tmp/hil-rig-65533/ (owner uid 0 (root), mode 0755) belongs to another user",
    ] {
        assert!(line.contains(w), "`{w}` not in: {line}\n{err}");
    }
    assert!(
        !run.join("processes.json").exists(),
        "processes were started"
    );
}
