//! `rig mc --processes`: one run of the campaign as a child `rig run` (the four-process
//! rig). The child gets the run's scenario file and its run folder (`--out`); its result
//! is the `result.json` the plant writes there, and a failed run is described by the last
//! lines of the child's stderr.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};

use super::executor::{Job, JobError};
use crate::closed_loop::RunResult;
use crate::scenario::Scenario;

/// [s] lockstep input deadline of a `--processes` run: covers the longest re-plan the
/// guidance may do on a sampling tick (direct attempt, three continuation steps and the final
/// solve, each with a bounded Newton count and integrator step budget), which the attitude,
/// wheels and plant processes wait for in turn. Measured: 1–5 s per re-plan on this machine;
/// with the default 1 s, 2 of 4 `--processes` runs faulted on a re-plan tick.
pub const REPLAN_DEADLINE_S: f64 = 60.0;

/// Lines of a failed `rig run`'s stderr kept in its `runs.jsonl` entry.
const STDERR_LINES_KEPT: usize = 4;

/// Where and how a child run is started.
pub(super) struct ChildRun<'a> {
    /// The `rig` executable.
    pub(super) exe: &'a Path,
    /// Guidance-table cache.
    pub(super) cache: &'a Path,
    /// Campaign folder (the scenario files go to its `scenarios/`).
    pub(super) campaign_dir: &'a Path,
    /// [s] the record interval of the child's `records.csv`.
    pub(super) record_every_s: f64,
}

impl ChildRun<'_> {
    /// `rig run <scenarios/NNNN.toml> --json --out <run folder> --deadline-s 60`, then
    /// the run's `result.json`.
    pub(super) fn execute(
        &self,
        job: Job,
        mut sc: Scenario,
        dir: &Path,
    ) -> Result<RunResult, JobError> {
        // The child records at one interval: the coarse one.
        sc.run.record_every_s = self.record_every_s;
        let file = self.write_scenario(job, &sc)?;
        let out = Command::new(self.exe)
            .arg("--cache-dir")
            .arg(self.cache)
            .arg("run")
            .arg(&file)
            .arg("--json")
            .arg("--out")
            .arg(dir)
            // A re-plan solves a new minimum-time transfer inside the guidance's tick (1–5 s
            // typically, bounded work ≤ ~1 min): the lockstep chain waits for it.
            .arg("--deadline-s")
            .arg(REPLAN_DEADLINE_S.to_string())
            .stdin(Stdio::null())
            // The result is read from the run folder, not from what the child prints.
            .stdout(Stdio::null())
            .output()
            .map_err(|e| JobError::Fatal(format!("spawning {}: {e}", self.exe.display())))?;
        child_outcome(
            out.status,
            &String::from_utf8_lossy(&out.stderr),
            &file,
            dir,
        )
    }

    /// Writes the run's scenario to `scenarios/NNNN.toml` (`gp.toml`) of the campaign.
    fn write_scenario(&self, job: Job, sc: &Scenario) -> Result<PathBuf, JobError> {
        let sdir = self.campaign_dir.join("scenarios");
        let file = sdir.join(format!(
            "{}.toml",
            job.index().map_or("gp".to_string(), |i| format!("{i:04}"))
        ));
        let write = || -> anyhow::Result<()> {
            fs::create_dir_all(&sdir)?;
            fs::write(&file, toml::to_string(sc)?)?;
            Ok(())
        };
        write().map_err(|e| JobError::Fatal(format!("{}: {e:#}", file.display())))?;
        Ok(file)
    }
}

/// The outcome of a child `rig run` of scenario `file` into the run folder `dir` that
/// ended with `status` and wrote `stderr`: exit 0 gives the run's `result.json`; exit 2
/// (the rig refused the run: a bad scenario or option) stops the campaign; any other end
/// fails the run with the last [`STDERR_LINES_KEPT`] lines of its stderr.
pub(super) fn child_outcome(
    status: ExitStatus,
    stderr: &str,
    file: &Path,
    dir: &Path,
) -> Result<RunResult, JobError> {
    // The rig's own error line comes last; the faulting process's line (which names the
    // input and the tick) comes before it: keep the last few, in order.
    let mut tail: Vec<&str> = stderr
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .rev()
        .take(STDERR_LINES_KEPT)
        .collect();
    tail.reverse();
    let last_err = tail.join(" | ");
    match status.code() {
        Some(0) => read_result(dir),
        Some(2) => Err(JobError::Fatal(format!(
            "`rig run {}` refused the run (exit 2): {last_err}",
            file.display()
        ))),
        code => Err(JobError::Run(format!(
            "`rig run` exited with {}: {last_err}",
            code.map_or("a signal".to_string(), |c| c.to_string())
        ))),
    }
}

/// The `result.json` of the finished run in `dir`.
fn read_result(dir: &Path) -> Result<RunResult, JobError> {
    let p = dir.join("result.json");
    let text = fs::read_to_string(&p).map_err(|e| {
        JobError::Run(format!(
            "`rig run` succeeded but {} is unreadable: {e}",
            p.display()
        ))
    })?;
    serde_json::from_str::<RunResult>(&text)
        .map_err(|e| JobError::Run(format!("{} not understood ({e})", p.display())))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    fn exited(code: i32) -> ExitStatus {
        ExitStatus::from_raw(code << 8)
    }

    fn result(dr_km: f64) -> RunResult {
        RunResult {
            dr_km,
            dphi_deg: 1e-3,
            dvr_m_s: 0.25,
            dvt_m_s: -0.5,
            dvn_m_s: 1e-4,
            tf_days: 58.123456789,
            wall_s: 1.5,
            ticks: 8640,
            guidance_intervals: 12,
            reached_tau1: false,
            max_torque_nm: [0.1, 0.2, 0.3],
            max_pointing_err_deg_after_1h: 0.05,
            max_wheel_momentum_nms: [0.0; 3],
            mass_final_kg: 1234.5,
            final_polar: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rig-mc-child-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_finished_child_run_gives_the_result_json_of_its_run_folder() {
        // Truth: the file the plant wrote, whatever the child printed.
        let dir = scratch("ok");
        let want = result(0.123456789012345);
        fs::write(
            dir.join("result.json"),
            serde_json::to_string_pretty(&want).unwrap(),
        )
        .unwrap();
        let stderr = "INFO rig: wheel-sim on /dev/pts/9\n{\"dr_km\": 99.0}\n";
        let got = match child_outcome(exited(0), stderr, Path::new("s.toml"), &dir) {
            Ok(r) => r,
            Err(JobError::Run(m) | JobError::Fatal(m)) => panic!("{m}"),
        };
        assert_eq!(got, want);
        assert_eq!(got.dr_km.to_bits(), want.dr_km.to_bits());
        // Without result.json a successful exit is a failed run naming the file.
        fs::remove_file(dir.join("result.json")).unwrap();
        match child_outcome(exited(0), "", Path::new("s.toml"), &dir) {
            Err(JobError::Run(m)) => assert!(m.contains("result.json"), "{m}"),
            _ => panic!("a run without result.json must fail"),
        }
        fs::write(dir.join("result.json"), "{\"dr_km\": ").unwrap();
        match child_outcome(exited(0), "", Path::new("s.toml"), &dir) {
            Err(JobError::Run(m)) => assert!(m.contains("not understood"), "{m}"),
            _ => panic!("a torn result.json must fail"),
        }
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_child_run_keeps_the_last_four_stderr_lines_in_order() {
        let dir = scratch("failed");
        let stderr = "one\n\n  two\nthree\nWARN attitude: input torque silent at tick 12\n\nfour\nrig: error: fault: attitude\n";
        match child_outcome(exited(1), stderr, Path::new("s.toml"), &dir) {
            Err(JobError::Run(m)) => assert_eq!(
                m,
                "`rig run` exited with 1: three | WARN attitude: input torque silent at tick 12 | four | rig: error: fault: attitude"
            ),
            _ => panic!("exit 1 is a failed run"),
        }
        match child_outcome(
            ExitStatus::from_raw(libc::SIGKILL),
            "x\n",
            Path::new("s.toml"),
            &dir,
        ) {
            Err(JobError::Run(m)) => assert_eq!(m, "`rig run` exited with a signal: x"),
            _ => panic!("a killed child is a failed run"),
        }
        match child_outcome(exited(2), "rig: error: bad\n", Path::new("s.toml"), &dir) {
            Err(JobError::Fatal(m)) => {
                assert_eq!(
                    m,
                    "`rig run s.toml` refused the run (exit 2): rig: error: bad"
                )
            }
            _ => panic!("exit 2 stops the campaign"),
        }
        fs::remove_dir_all(&dir).unwrap();
    }
}
