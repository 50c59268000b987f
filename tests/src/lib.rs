//! Harness of the rig's end-to-end tests (`tests/tests/e2e.rs`): the real `rig`, `plant`,
//! `guidance`, `attitude` and `wheels` executables, each test in its own sandbox folder and
//! on its own iceoryx2 prefix, every wait under a watchdog (a deadlock guard that fails the
//! test; no test asserts how long a run takes).
//!
//! The binaries are those of this test executable's target folder (`target/<profile>/`),
//! brought up to date once per test binary by `cargo test --workspace --no-run` (the build
//! `cargo test --workspace` has just done, so a no-op there: every one of the five packages
//! has an integration test, which makes cargo build its binaries: `rig`, `roles` (plant, guidance, attitude, wheels) and `wheels` (wheel-sim)), so a test never runs a
//! stale process. Run alone (`cargo test -p e2e`) that first builds the workspace's tests.
#![deny(missing_docs)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Deadlock guard of every wait (generous: CI machines are slow and shared).
pub const WATCHDOG: Duration = Duration::from_secs(300);

/// The packages whose binaries the tests run.
pub const PACKAGES: [&str; 5] = ["rig", "plant", "guidance", "attitude", "wheels"];

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

/// The guidance-table cache the tests share with the rig's own tests (`<workspace>/cache`).
pub fn cache_dir() -> PathBuf {
    workspace().join("cache")
}

/// `target/<profile>` of this test executable, and the cargo profile that builds into it
/// (`test` for `target/debug`, `release` for `target/release`).
fn target_profile() -> (PathBuf, &'static str) {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/e2e-<hash>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf();
    let profile = match dir.file_name().and_then(|n| n.to_str()) {
        Some("release") => "release",
        _ => "test",
    };
    (dir, profile)
}

/// The folder of the binaries under test, built (or found up to date) once.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let (dir, profile) = target_profile();
        let target = dir.parent().expect("target folder").to_path_buf();
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(workspace())
            .args(["test", "--quiet", "--workspace", "--no-run", "--target-dir"])
            .arg(&target);
        if profile == "release" {
            cmd.arg("--release");
        }
        let out = cmd.output().expect("running cargo for the rig binaries");
        assert!(
            out.status.success(),
            "building the rig binaries failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        for b in PACKAGES {
            assert!(dir.join(b).is_file(), "{} missing", dir.join(b).display());
        }
        dir
    })
}

/// A `rig` command with the shared table cache.
pub fn rig() -> Command {
    let mut c = Command::new(bin_dir().join("rig"));
    c.arg("--cache-dir").arg(cache_dir()).stdin(Stdio::null());
    c
}

/// Makes sure the guidance tables of the paper's mission are in the cache (computed once
/// by `rig nominal` if missing), so concurrent tests do not all compute them.
pub fn prepare_tables() {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        let st = rig()
            .args(["nominal", "--scenario"])
            .arg(workspace().join("scenarios/gp.toml"))
            .stdout(Stdio::null())
            .status()
            .expect("rig nominal");
        assert!(st.success(), "rig nominal failed: {st}");
    });
}

/// A test's own folder under `target/e2e/`, emptied at creation (kept after the test for
/// post-mortems).
pub struct Sandbox {
    /// The folder.
    pub dir: PathBuf,
}

impl Sandbox {
    /// `target/e2e/<name>`, emptied.
    pub fn new(name: &str) -> Self {
        let (dir, _) = target_profile();
        let dir = dir.parent().expect("target folder").join("e2e").join(name);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("sandbox");
        Self { dir }
    }

    /// A path inside the sandbox.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Writes `scenarios/<base>` with `[run] stop_after_days = days` and the `(table, key,
    /// value)` overrides to `<sandbox>/<name>.toml`.
    pub fn scenario(
        &self,
        name: &str,
        base: &str,
        days: f64,
        overrides: &[(&str, &str, f64)],
    ) -> PathBuf {
        let text = std::fs::read_to_string(workspace().join("scenarios").join(base))
            .expect("base scenario");
        let mut doc: toml::Table = toml::from_str(&text).expect("base scenario parses");
        let mut set = |table: &str, key: &str, v: f64| {
            let t = doc
                .entry(table.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            t.as_table_mut()
                .expect("a table")
                .insert(key.to_string(), toml::Value::Float(v));
        };
        set("run", "stop_after_days", days);
        for (t, k, v) in overrides {
            set(t, k, *v);
        }
        let p = self.path(&format!("{name}.toml"));
        std::fs::write(&p, toml::to_string(&doc).expect("scenario text")).expect("scenario file");
        p
    }
}

/// A path as `&str` for a command line (the sandboxes are UTF-8).
pub fn path_str(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// The two run folders hold the same run: records, guidance log and resolved scenario byte
/// for byte, the same result except the wall time, `final_polar` bit for bit.
pub fn assert_same_run(ip: &Path, ls: &Path) {
    assert_same_flight(ip, ls, &["scenario.resolved.toml"]);
}

/// As [`assert_same_run`] without the resolved scenario (segments resolve differently), plus
/// the `extra` files byte for byte.
pub fn assert_same_flight(ip: &Path, ls: &Path, extra: &[&str]) {
    for f in ["records.csv", "guidance.csv", "events.csv"]
        .iter()
        .chain(extra)
    {
        let (a, b) = (read(&ip.join(f)), read(&ls.join(f)));
        assert!(
            a.lines().count() > 1 || *f == "events.csv",
            "{f} has no rows"
        );
        assert!(
            a == b,
            "{f} differs between {} and {}",
            ip.display(),
            ls.display()
        );
    }
    assert_eq!(result_without_wall(ip), result_without_wall(ls));
    let bits = |d: &Path| -> Vec<u64> {
        json(&d.join("result.json"))["final_polar"]
            .as_array()
            .expect("final_polar")
            .iter()
            .map(|v| v.as_f64().expect("f64").to_bits())
            .collect()
    };
    assert_eq!(bits(ip), bits(ls));
}

/// Every process of `pids` has exited and the run folder's prefix (`processes.json`) left
/// nothing in `/dev/shm`.
pub fn assert_gone_and_clean(run_dir: &Path, pids: impl IntoIterator<Item = u32>) {
    for p in pids {
        wait_until("the processes are gone", || (!alive(p)).then_some(()));
    }
    let prefix = json(&run_dir.join("processes.json"))["prefix"]
        .as_str()
        .expect("prefix")
        .to_string();
    assert!(shm_files(&prefix).is_empty(), "{:?}", shm_files(&prefix));
}

/// Waits for `child` under the watchdog; on expiry kills it and fails the test.
pub fn wait_exit(child: &mut Child, what: &str) -> ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait().expect("try_wait") {
            return st;
        }
        if t0.elapsed() > WATCHDOG {
            let _ = child.kill();
            let _ = child.wait();
            panic!("watchdog: {what} still running after {WATCHDOG:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Polls `f` every 5 ms until it returns `Some`, failing the test after the watchdog.
pub fn wait_until<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(t0.elapsed() < WATCHDOG, "watchdog: {what} did not happen");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// \[ns\] CLOCK_MONOTONIC (the clock the rig stamps its fault detection with).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid, writable timespec and a valid clock id.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// True when process `pid` exists and is not a zombie.
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => s
            .rsplit_once(')')
            .map(|(_, rest)| !rest.trim_start().starts_with('Z'))
            .unwrap_or(false),
        Err(_) => false,
    }
}

/// Sends `signal` to `pid`.
pub fn kill(pid: u32, signal: i32) {
    // SAFETY: plain kill(2).
    let rc = unsafe { libc::kill(pid as i32, signal) };
    assert_eq!(
        rc,
        0,
        "kill({pid}, {signal}): {}",
        std::io::Error::last_os_error()
    );
}

/// The files of iceoryx2 prefix `prefix` in `/dev/shm`.
pub fn shm_files(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// A file's text (empty when it does not exist).
pub fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

/// A JSON file.
pub fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&read(p)).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `result.json` without its `wall_s` line (the one field that differs between runs).
pub fn result_without_wall(run_dir: &Path) -> String {
    read(&run_dir.join("result.json"))
        .lines()
        .filter(|l| !l.contains("\"wall_s\""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The command line the rig printed for an external role (the line after "start it with:").
pub fn external_command(rig_stderr: &str, role: &str) -> Option<Vec<String>> {
    let mut lines = rig_stderr.lines();
    while let Some(l) = lines.next() {
        if l.contains(&format!("waiting for an external {role} process")) {
            let cmd = lines.next()?;
            return Some(split_shell(cmd.trim()));
        }
    }
    None
}

/// Splits a command line quoted by the rig (`procs::shell_quote`: words, or `'...'` with
/// `'\''` for a quote).
pub fn split_shell(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut in_word = false;
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\'' => {
                in_word = true;
                for q in chars.by_ref() {
                    if q == '\'' {
                        break;
                    }
                    cur.push(q);
                }
            }
            '\\' => {
                in_word = true;
                if let Some(n) = chars.next() {
                    cur.push(n);
                }
            }
            ' ' => {
                if in_word {
                    out.push(std::mem::take(&mut cur));
                    in_word = false;
                }
            }
            _ => {
                in_word = true;
                cur.push(c);
            }
        }
    }
    if in_word {
        out.push(cur);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_split_undoes_the_rigs_quoting() {
        assert_eq!(
            split_shell("/a/b --x 'c d' 'it'\\''s' ''"),
            vec!["/a/b", "--x", "c d", "it's", ""]
        );
    }
}
