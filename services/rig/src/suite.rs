//! `rig test PATH… [--junit FILE] [--json] [--jobs N] [--quick] [--out DIR]`: runs every
//! scenario with `[[check]]` entries and judges its checks ([`crate::verdict`]).
//!
//! Each case is a child `rig run FILE --out DIR/<case> --force` (with `--inprocess` unless
//! its `[test] processes = true` or an event needs the processes), so a case runs exactly as
//! a user's run would, and its folder stays for inspection. The checks read that folder. A
//! case whose run is refused (a bad file: exit status 2) fails every check with the
//! refusal. The table goes to stdout; `--junit` writes a testsuite per file and a testcase
//! per check, a `<failure>` carrying the measured value and the bound; `--json` prints
//! `{cases, checks, passed, failed, wall_s, results}`. Exit status 0 only when every check
//! passes.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::{bail, Context};

use crate::scenario::Scenario;
use crate::verdict::{RunFolder, Verdict};
use crate::UsageError;

/// `rig test` arguments.
#[derive(clap::Args, Debug)]
pub struct TestCli {
    /// Scenario files, or folders whose `*.toml` files are taken (sorted).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Write JUnit XML here.
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Cases run at the same time (each is one process, or five through the processes).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub jobs: u32,
    /// Only the cases marked `[test] ci = true`.
    #[arg(long)]
    pub quick: bool,
    /// Folder of the cases' run folders (default runs/test-<time>-<pid>); refused when not
    /// empty unless --force.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// With --out: empty it first.
    #[arg(long)]
    pub force: bool,
}

/// One case: a scenario file with checks.
struct Case {
    file: PathBuf,
    name: String,
    scenario: Scenario,
    processes: bool,
}

/// A case's outcome.
struct Outcome {
    name: String,
    file: PathBuf,
    dir: PathBuf,
    exit: Option<i32>,
    wall_s: f64,
    verdicts: Vec<Verdict>,
}

fn cases(paths: &[PathBuf], quick: bool) -> anyhow::Result<Vec<Case>> {
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| p.display().to_string())?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "toml"))
                .collect();
            v.sort();
            files.extend(v);
        } else if p.is_file() {
            files.push(p.clone());
        } else {
            return Err(UsageError(format!("{}: no such file or folder", p.display())).into());
        }
    }
    let mut out: Vec<Case> = Vec::new();
    for f in files {
        let sc = Scenario::load(&f)?;
        if sc.check.is_empty() || (quick && !sc.test.ci) {
            continue;
        }
        let name = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "case".into());
        if out.iter().any(|c| c.name == name) {
            return Err(UsageError(format!(
                "{}: a second case named {name} (case names are file stems)",
                f.display()
            ))
            .into());
        }
        let kills = roles::events::Timeline::new(&sc.event)
            .map(|t| t.kills_a_role() || t.restarts_a_role())
            .unwrap_or(false);
        out.push(Case {
            processes: sc.test.processes || kills,
            file: f,
            name,
            scenario: sc,
        });
    }
    if out.is_empty() {
        return Err(UsageError(format!(
            "no scenario with [[check]] entries{} in {}",
            if quick { " and [test] ci = true" } else { "" },
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ))
        .into());
    }
    Ok(out)
}

/// Runs `case` as a child `rig run` into `dir`.
fn run_case(case: &Case, dir: &Path, cache: &Path) -> anyhow::Result<Outcome> {
    let exe = std::env::current_exe().context("the rig's own executable")?;
    let log = dir.with_extension("log");
    let logf = std::fs::File::create(&log).with_context(|| log.display().to_string())?;
    let mut cmd = Command::new(exe);
    cmd.arg("--cache-dir")
        .arg(cache)
        .arg("run")
        .arg(&case.file)
        .arg("--out")
        .arg(dir)
        .arg("--force");
    if !case.processes {
        cmd.arg("--inprocess");
    }
    cmd.stdout(logf.try_clone()?).stderr(logf);
    let t0 = std::time::Instant::now();
    let status = cmd
        .status()
        .with_context(|| format!("starting rig run {}", case.file.display()))?;
    let wall_s = t0.elapsed().as_secs_f64();
    let exit = status.code();
    let verdicts = if exit == Some(2) {
        let why = std::fs::read_to_string(&log)
            .ok()
            .and_then(|t| {
                t.lines()
                    .rev()
                    .find(|l| l.contains("error"))
                    .map(String::from)
            })
            .unwrap_or_else(|| "the run was refused (exit 2)".into());
        case.scenario
            .check
            .iter()
            .map(|c| Verdict {
                check: c.label(),
                measured: crate::verdict::Measured::Missing(why.clone()),
                bound: c.bound(),
                pass: false,
                why: c.why.clone(),
            })
            .collect()
    } else {
        let f = RunFolder::read(dir);
        case.scenario.check.iter().map(|c| f.judge(c)).collect()
    };
    Ok(Outcome {
        name: case.name.clone(),
        file: case.file.clone(),
        dir: dir.to_path_buf(),
        exit,
        wall_s,
        verdicts,
    })
}

/// `rig test`.
pub fn main(a: &TestCli, cache: &Path) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let cases = cases(&a.paths, a.quick)?;
    let root = crate::run::run_dir(
        Path::new("test"),
        a.out.as_deref().map(|dir| crate::run::OutDir {
            dir,
            force: a.force,
        }),
    )?;
    std::fs::create_dir_all(&root).with_context(|| root.display().to_string())?;
    // The tables once, here, before the cases share the cache.
    for c in &cases {
        crate::run::tables_for(&c.scenario, cache)?;
    }
    tracing::info!("rig test: {} cases into {}", cases.len(), root.display());
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<Option<anyhow::Result<Outcome>>>> =
        Mutex::new((0..cases.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..a.jobs.min(cases.len() as u32) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(c) = cases.get(i) else { break };
                let r = run_case(c, &root.join(&c.name), cache);
                if let Ok(o) = &r {
                    let failed = o.verdicts.iter().filter(|v| !v.pass).count();
                    tracing::info!(
                        "rig test: {} done in {:.1} s: {} checks, {failed} failed",
                        o.name,
                        o.wall_s,
                        o.verdicts.len()
                    );
                }
                if let Ok(mut d) = done.lock() {
                    d[i] = Some(r);
                }
            });
        }
    });
    let outcomes: Vec<Outcome> = done
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a case thread panicked"))?
        .into_iter()
        .map(|o| o.unwrap_or_else(|| bail!("a case did not run")))
        .collect::<anyhow::Result<_>>()?;
    let wall_s = t0.elapsed().as_secs_f64();
    let checks: usize = outcomes.iter().map(|o| o.verdicts.len()).sum();
    let failed: usize = outcomes
        .iter()
        .map(|o| o.verdicts.iter().filter(|v| !v.pass).count())
        .sum();
    if let Some(j) = &a.junit {
        std::fs::write(j, junit(&outcomes)).with_context(|| j.display().to_string())?;
    }
    if a.json {
        let v = serde_json::json!({
            "cases": outcomes.len(),
            "checks": checks,
            "passed": checks - failed,
            "failed": failed,
            "wall_s": wall_s,
            "out": root.display().to_string(),
            "results": outcomes.iter().map(|o| serde_json::json!({
                "case": o.name,
                "file": o.file.display().to_string(),
                "run_dir": o.dir.display().to_string(),
                "exit_code": o.exit,
                "wall_s": o.wall_s,
                "checks": o.verdicts,
            })).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", table(&outcomes));
        println!(
            "{} cases, {checks} checks: {} passed, {failed} failed in {wall_s:.1} s (run folders in {})",
            outcomes.len(),
            checks - failed,
            root.display()
        );
    }
    if failed > 0 {
        bail!("{failed} of {checks} checks failed");
    }
    Ok(())
}

/// The text table: case, check, measured value, bound, verdict.
fn table(outcomes: &[Outcome]) -> String {
    let mut rows = vec![[
        "case".to_string(),
        "check".into(),
        "measured".into(),
        "bound".into(),
        "verdict".into(),
    ]];
    for o in outcomes {
        for v in &o.verdicts {
            rows.push([
                o.name.clone(),
                v.check.clone(),
                v.measured.to_string(),
                v.bound.clone(),
                if v.pass { "pass" } else { "FAIL" }.into(),
            ]);
        }
    }
    let mut w = [0usize; 5];
    for r in &rows {
        for (i, c) in r.iter().enumerate() {
            w[i] = w[i].max(c.chars().count());
        }
    }
    let mut out = String::new();
    for r in &rows {
        for (i, c) in r.iter().enumerate() {
            let pad = w[i] - c.chars().count();
            let _ = write!(out, "{c}{}", " ".repeat(pad + 2));
        }
        out.truncate(out.trim_end().len());
        out.push('\n');
    }
    out
}

/// XML text with `&`, `<`, `>`, `"` and `'` escaped.
fn xml(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c if (c as u32) < 0x20 && c != '\n' && c != '\t' => {}
            c => o.push(c),
        }
    }
    o
}

/// JUnit XML: a testsuite per scenario file, a testcase per check.
fn junit(outcomes: &[Outcome]) -> String {
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let total: usize = outcomes.iter().map(|o| o.verdicts.len()).sum();
    let failed: usize = outcomes
        .iter()
        .map(|o| o.verdicts.iter().filter(|v| !v.pass).count())
        .sum();
    let _ = writeln!(
        s,
        "<testsuites name=\"rig test\" tests=\"{total}\" failures=\"{failed}\">"
    );
    for o in outcomes {
        let f = o.verdicts.iter().filter(|v| !v.pass).count();
        let _ = writeln!(
            s,
            "  <testsuite name=\"{}\" file=\"{}\" tests=\"{}\" failures=\"{f}\" time=\"{:.3}\">",
            xml(&o.name),
            xml(&o.file.display().to_string()),
            o.verdicts.len(),
            o.wall_s
        );
        for v in &o.verdicts {
            let _ = write!(
                s,
                "    <testcase classname=\"{}\" name=\"{}\"",
                xml(&o.name),
                xml(&v.check)
            );
            if v.pass {
                s.push_str("/>\n");
            } else {
                let _ = writeln!(
                    s,
                    ">\n      <failure message=\"measured {} ; bound {}\">measured: {}\nbound: {}\nrun folder: {}{}</failure>\n    </testcase>",
                    xml(&v.measured.to_string()),
                    xml(&v.bound),
                    xml(&v.measured.to_string()),
                    xml(&v.bound),
                    xml(&o.dir.display().to_string()),
                    v.why.as_deref().map(|w| format!("\nwhy: {}", xml(w))).unwrap_or_default()
                );
            }
        }
        s.push_str("  </testsuite>\n");
    }
    s.push_str("</testsuites>\n");
    s
}
