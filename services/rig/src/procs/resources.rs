//! What the children use: resident memory read from `/proc/<pid>/status` during the run,
//! and the timing reports of a real-time run gathered into `timing.json` / `timing.txt`.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use serde::{Deserialize, Serialize};

use super::ROLES;

/// How often the rig samples its children's resident memory during a run.
pub const RSS_PERIOD: Duration = Duration::from_secs(1);
/// When, after the Start, the rig takes the first ("start") memory sample.
pub const RSS_FIRST_SAMPLE: Duration = Duration::from_millis(200);
/// When, after the Start, a memory sample counts as "warm" (see [`RssKb::warm`]).
pub const RSS_WARM: Duration = Duration::from_secs(10);

/// VmRSS of process `pid` in kB (`/proc/<pid>/status`), `None` when unreadable.
pub fn rss_kb(pid: u32) -> Option<u64> {
    status_kb(pid, "VmRSS:")
}

/// A `kB` line of `/proc/<pid>/status` (`VmRSS:`, `RssAnon:`, `RssShmem:`).
pub fn status_kb(pid: u32, key: &str) -> Option<u64> {
    let text = fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// The timing of a real-time run: every role's `timing-<role>.json`, as `timing.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunTiming {
    /// `"realtime"`.
    pub mode: String,
    /// \[-\] simulation seconds per wall second.
    pub time_scale: f64,
    /// \[Hz\] plant tick rate.
    pub rate_hz: f64,
    /// Per role (`plant`, `guidance`, `attitude`, `wheels`).
    pub roles: BTreeMap<String, node::realtime::RoleTiming>,
    /// Per role: VmRSS \[kB\] 0.2 s after the Start and at the last sample (every second)
    /// before the end.
    pub rss_kb: BTreeMap<String, RssKb>,
}

/// Resident memory of a process over a run (VmRSS sampled every [`RSS_PERIOD`]).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct RssKb {
    /// \[kB\] first sample, [`RSS_FIRST_SAMPLE`] after the Start.
    pub start: u64,
    /// \[kB\] first sample at least [`RSS_WARM`] after the Start (one-time growth of the
    /// first interval-log flushes done), or the last one in a shorter run.
    pub warm: u64,
    /// \[kB\] last sample (≤ 1 s before the plant finished).
    pub end: u64,
    /// \[kB\] largest sample.
    pub max: u64,
    /// Samples taken.
    pub samples: u64,
    /// \[kB\] of `start`: anonymous memory (heap, stacks) and shared memory (iceoryx2
    /// segments, mapped as pages are first touched).
    pub start_anon_shmem: (u64, u64),
    /// \[kB\] the same at the end.
    pub end_anon_shmem: (u64, u64),
}

/// Rig-side record of a child's memory samples.
#[derive(Debug, Clone, Copy)]
pub(super) struct RssTrack {
    pub(super) kb: RssKb,
    warm_done: bool,
}

/// Samples process `pid` (role `role`) into `rss`; `warm`: the run is past [`RSS_WARM`].
/// An unreadable process (just exited) is skipped.
pub(super) fn sample_rss(rss: &mut BTreeMap<String, RssTrack>, role: &str, pid: u32, warm: bool) {
    let Some(kb) = rss_kb(pid) else {
        return;
    };
    let parts = (
        status_kb(pid, "RssAnon:").unwrap_or(0),
        status_kb(pid, "RssShmem:").unwrap_or(0),
    );
    let e = rss.entry(role.to_string()).or_insert(RssTrack {
        kb: RssKb {
            start: kb,
            warm: kb,
            end: kb,
            max: kb,
            samples: 0,
            start_anon_shmem: parts,
            end_anon_shmem: parts,
        },
        warm_done: false,
    });
    e.kb.end = kb;
    e.kb.end_anon_shmem = parts;
    e.kb.max = e.kb.max.max(kb);
    e.kb.samples += 1;
    if !e.warm_done {
        e.kb.warm = kb;
        e.warm_done = warm;
    }
}

impl RunTiming {
    /// The text table of every role (`timing.txt`).
    pub fn text(&self) -> String {
        use std::fmt::Write as _;
        let mut s = format!(
            "real-time run: {:.3} Hz, time_scale {}\n",
            self.rate_hz, self.time_scale
        );
        for (role, t) in &self.roles {
            let _ = writeln!(s, "\n== {role} ==  ({})", t.meaning);
            s.push_str(&t.report.text_table());
            let c: Vec<String> = t.counters.iter().map(|(k, v)| format!("{k} {v}")).collect();
            let _ = writeln!(s, "counters: {}", c.join(", "));
            for w in &t.rt_warnings {
                let _ = writeln!(s, "warning: {w}");
            }
            if let Some(r) = self.rss_kb.get(role) {
                let _ = writeln!(
                    s,
                    "rss: {} kB at start, {} kB after {} s, {} kB at end (max {} kB, {} samples; anon/shmem {}/{} -> {}/{} kB)",
                    r.start,
                    r.warm,
                    RSS_WARM.as_secs(),
                    r.end,
                    r.max,
                    r.samples,
                    r.start_anon_shmem.0,
                    r.start_anon_shmem.1,
                    r.end_anon_shmem.0,
                    r.end_anon_shmem.1
                );
            }
        }
        s
    }

    /// Reads the roles' reports from the run folder `dir`.
    pub fn collect(
        dir: &Path,
        time_scale: f64,
        rss: &BTreeMap<String, RssKb>,
    ) -> anyhow::Result<Self> {
        let mut roles = BTreeMap::new();
        for r in ROLES {
            let p = dir.join(node::realtime::timing_file_name(r));
            let text = fs::read_to_string(&p).with_context(|| p.display().to_string())?;
            let t: node::realtime::RoleTiming =
                serde_json::from_str(&text).with_context(|| p.display().to_string())?;
            roles.insert(r.slug().to_string(), t);
        }
        let rate_hz = roles.get("plant").map_or(0.0, |t| t.report.rate_hz);
        Ok(Self {
            mode: "realtime".into(),
            time_scale,
            rate_hz,
            roles,
            rss_kb: rss.clone(),
        })
    }
}
