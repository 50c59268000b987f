//! What a running rig shows to an observer: the one model behind `rig top` and the progress
//! line of `rig run`.
//!
//! - [`Watch`]: read-only iceoryx2 observers ([`ipc_types::Channel::observer`]: subscribers
//!   without a listener, so the publishers' notifications never reach it) on the heartbeats,
//!   the plant state, the guidance command, the wheel telemetry and run control of a prefix.
//!   Polled a few times a second, it never takes part in a tick.
//! - [`LiveState`]: what was seen, with the rates ([`Rate`]: ticks per wall second and
//!   simulated seconds per wall second, from the plant's heartbeats) and the ETA.
//! - Readers of the run folder for what is not on the wire: the last guidance update's
//!   displacement from the nominal (`guidance.csv`: δr, δv), the last interval of each role's
//!   HdrHistogram log (`timing-<role>.hlog`), the verdict (`result.json`, `fault.json`).

use std::collections::VecDeque;
use std::fs;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use ipc_types::{
    create_node, open_guidance_command, open_heartbeat, open_plant_state, open_run_control,
    open_wheel_telemetry, GuidanceCommand, Heartbeat, PlantState, ProcessState, RejectCounter,
    Role, RunCommand, RunControl, RunMode, TopicObserver, WheelTelemetry,
};

use crate::procs::ROLES;

/// \[s\] window of the rate estimates.
pub const RATE_WINDOW: Duration = Duration::from_secs(2);

/// Ticks and simulated time per wall second, over the last [`RATE_WINDOW`].
#[derive(Debug, Default, Clone)]
pub struct Rate {
    samples: VecDeque<(Instant, u64, f64)>,
}

impl Rate {
    /// A sample: at wall time `at`, tick `tick` and simulated time `t_s` \[s\].
    pub fn push(&mut self, at: Instant, tick: u64, t_s: f64) {
        if self.samples.back().is_some_and(|(_, k, _)| *k == tick) {
            return;
        }
        self.samples.push_back((at, tick, t_s));
        while self.samples.len() > 2 && at.duration_since(self.samples[1].0) >= RATE_WINDOW {
            self.samples.pop_front();
        }
    }

    fn span(&self) -> Option<(f64, u64, f64)> {
        let (a, b) = (self.samples.front()?, self.samples.back()?);
        let wall = b.0.duration_since(a.0).as_secs_f64();
        (wall > 0.0 && b.1 > a.1).then(|| (wall, b.1 - a.1, b.2 - a.2))
    }

    /// \[ticks/s\] ticks per wall second.
    pub fn ticks_per_s(&self) -> Option<f64> {
        self.span().map(|(w, k, _)| k as f64 / w)
    }

    /// \[s/s\] simulated seconds per wall second.
    pub fn sim_per_wall(&self) -> Option<f64> {
        self.span().map(|(w, _, t)| t / w)
    }
}

/// One role as seen through its heartbeats.
#[derive(Debug, Default, Clone)]
pub struct RoleView {
    /// Its last heartbeat.
    pub last: Option<Heartbeat>,
    /// When it arrived.
    pub seen_at: Option<Instant>,
    /// (when, `rt_misses`) of the heartbeats of the last second or so.
    misses: VecDeque<(Instant, u64)>,
}

impl RoleView {
    fn seen(&mut self, h: Heartbeat, at: Instant) {
        self.last = Some(h);
        self.seen_at = Some(at);
        self.misses.push_back((at, h.rt_misses));
        while self.misses.len() > 2 && at.duration_since(self.misses[1].0) >= Duration::from_secs(1)
        {
            self.misses.pop_front();
        }
    }

    /// \[s\] since its last heartbeat arrived.
    pub fn age_s(&self, now: Instant) -> Option<f64> {
        self.seen_at.map(|t| now.duration_since(t).as_secs_f64())
    }

    /// Real-time misses over about the last second (from the heartbeats' `rt_misses`).
    pub fn recent_misses(&self) -> u64 {
        match (self.misses.front(), self.misses.back()) {
            (Some(a), Some(b)) => b.1.saturating_sub(a.1),
            _ => 0,
        }
    }

    /// Its state's name (`-` before its first heartbeat).
    pub fn state(&self) -> &'static str {
        self.last
            .and_then(|h| h.state())
            .map_or("-", ProcessState::name)
    }
}

/// What an observer has seen of a run.
#[derive(Debug, Default, Clone)]
pub struct LiveState {
    /// Per role, in [`ROLES`] order.
    pub roles: [RoleView; 4],
    /// The plant's progress.
    pub rate: Rate,
    /// The newest plant state.
    pub state: Option<PlantState>,
    /// The newest guidance command (its header, window and τ; the samples are not kept).
    pub command: Option<CommandView>,
    /// The newest wheel telemetry.
    pub telemetry: Option<WheelTelemetry>,
    /// The run's Start, when seen.
    pub start: Option<RunControl>,
    /// Stop or Abort, when seen.
    pub end: Option<RunCommand>,
    /// Messages the observer rejected.
    pub rejects: RejectCounter,
}

/// The parts of a [`GuidanceCommand`] a live view shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandView {
    /// \[-\] the interval's index j (updates so far: j + 1).
    pub interval_j: u64,
    /// \[-\] τ at the interval's start.
    pub tau_start: f64,
    /// \[s\] the time of flight t_f the update predicts.
    pub tf_s: f64,
    /// \[s\] the interval's start.
    pub t_start_s: f64,
    /// The last interval (the cut-off is in it).
    pub final_interval: bool,
    /// \[s\] the cut-off time (final interval only).
    pub cutoff_t_s: f64,
}

impl CommandView {
    /// The view of `c`.
    pub fn of(c: &GuidanceCommand) -> Self {
        Self {
            interval_j: c.interval_j,
            tau_start: c.tau_start,
            tf_s: c.tf_s,
            t_start_s: c.t_start_s,
            final_interval: c.final_interval != 0,
            cutoff_t_s: c.cutoff_t_s,
        }
    }
}

impl LiveState {
    /// The plant's view.
    pub fn plant(&self) -> &RoleView {
        &self.roles[0]
    }

    /// Takes a heartbeat of `role` seen at `at`.
    pub fn heartbeat(&mut self, role: Role, h: Heartbeat, at: Instant) {
        if let Some(i) = ROLES.iter().position(|r| *r == role) {
            if role == Role::Plant {
                self.rate.push(at, h.header.tick, h.header.t_s);
            }
            self.roles[i].seen(h, at);
        }
    }

    /// \[s\] the simulated time the run will end at: the cut-off (final interval), else
    /// the predicted t_f, capped by the Start's last tick.
    pub fn end_t_s(&self) -> Option<f64> {
        let by_ticks = self
            .start
            .map(|s| s.tick_end as f64 * s.control_period_s)
            .filter(|t| *t > 0.0);
        let by_guidance = self.command.map(|c| {
            if c.final_interval && c.cutoff_t_s > 0.0 {
                c.cutoff_t_s
            } else {
                c.tf_s
            }
        });
        match (by_ticks, by_guidance) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// \[s\] the newest simulated time (plant heartbeat or state, whichever is newer).
    pub fn t_s(&self) -> Option<f64> {
        let hb = self.plant().last.map(|h| h.header.t_s);
        let st = self.state.map(|s| s.header.t_s);
        match (hb, st) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    /// \[tick\] the newest tick.
    pub fn tick(&self) -> Option<u64> {
        let hb = self.plant().last.map(|h| h.header.tick);
        let st = self.state.map(|s| s.header.tick);
        hb.max(st)
    }

    /// \[s\] wall time left at the current pace.
    pub fn eta_s(&self) -> Option<f64> {
        let left = self.end_t_s()? - self.t_s()?;
        let pace = self.rate.sim_per_wall()?;
        (pace > 0.0).then(|| left.max(0.0) / pace)
    }

    /// True in a real-time run (from the Start).
    pub fn realtime(&self) -> bool {
        self.start.and_then(|s| s.mode()) == Some(RunMode::Realtime)
    }

    /// The progress line of `rig run`: simulated days, τ, ticks/s, ETA.
    pub fn progress_line(&self) -> String {
        let days = self.t_s().map_or(0.0, |t| t / frames::consts::DAY_S);
        let end = self.end_t_s().map_or(String::new(), |t| {
            format!(" of {:.2}", t / frames::consts::DAY_S)
        });
        let tau = self
            .command
            .map_or("-".into(), |c| format!("{:.4}", c.tau_start));
        let rate = self
            .rate
            .ticks_per_s()
            .map_or("-".into(), |r| format!("{r:.0}"));
        let eta = self.eta_s().map_or("-".into(), fmt_duration);
        format!("day {days:.2}{end} | tau {tau} | {rate} ticks/s | ETA {eta}")
    }
}

/// `1h02m03s`, `4m05s`, `6s`.
pub fn fmt_duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match (s / 3600, (s % 3600) / 60, s % 60) {
        (0, 0, x) => format!("{x}s"),
        (0, m, x) => format!("{m}m{x:02}s"),
        (h, m, x) => format!("{h}h{m:02}m{x:02}s"),
    }
}

/// Read-only observers on a rig's topics (see the [module docs](self)).
pub struct Watch {
    heartbeats: Vec<(Role, TopicObserver<Heartbeat>)>,
    state: Option<TopicObserver<PlantState>>,
    command: TopicObserver<GuidanceCommand>,
    telemetry: Option<TopicObserver<WheelTelemetry>>,
    control: TopicObserver<RunControl>,
    // Dropped last: the ports above belong to it.
    _node: Node<ipc::Service>,
}

impl Watch {
    /// Observers on prefix `prefix`, as node `name`. `full`: also the per-tick state and
    /// telemetry (`rig top`); without it only heartbeats, command and run control (the
    /// progress line of `rig run`, which has the heartbeats already and passes none).
    pub fn open(prefix: &str, name: &str, heartbeats: bool, full: bool) -> anyhow::Result<Self> {
        let config = ipc_types::rig_config(prefix)?;
        let node = create_node(&config, name)?;
        let mut hb = Vec::new();
        if heartbeats {
            for r in ROLES {
                hb.push((r, open_heartbeat(&node, r)?.observer()?));
            }
        }
        let (state, telemetry) = if full {
            (
                Some(open_plant_state(&node)?.observer()?),
                Some(open_wheel_telemetry(&node)?.observer()?),
            )
        } else {
            (None, None)
        };
        Ok(Self {
            heartbeats: hb,
            state,
            command: open_guidance_command(&node)?.observer()?,
            telemetry,
            control: open_run_control(&node)?.observer()?,
            _node: node,
        })
    }

    /// Takes everything that arrived since the last poll into `s`.
    pub fn poll(&self, s: &mut LiveState) -> anyhow::Result<()> {
        let now = Instant::now();
        for (role, o) in &self.heartbeats {
            let mut seen = Vec::new();
            o.each(&mut s.rejects, |h| {
                if h.role() == Some(*role) {
                    seen.push(h);
                }
            })
            .map_err(|e| anyhow::anyhow!("receiving heartbeats: {e:?}"))?;
            for h in seen {
                s.heartbeat(*role, h, now);
            }
        }
        let rejects = &mut s.rejects;
        if let Some(o) = &self.state {
            if let Some(x) = o.newest(rejects).map_err(rx("plant state"))? {
                s.state = Some(x);
            }
        }
        if let Some(o) = &self.telemetry {
            if let Some(x) = o.newest(rejects).map_err(rx("wheel telemetry"))? {
                s.telemetry = Some(x);
            }
        }
        if let Some(c) = self
            .command
            .newest(rejects)
            .map_err(rx("guidance command"))?
        {
            s.command = Some(CommandView::of(&c));
        }
        let mut controls = Vec::new();
        self.control
            .each(rejects, |c| controls.push(c))
            .map_err(rx("run control"))?;
        for c in controls {
            match c.command() {
                Some(RunCommand::Start) if s.start.is_none_or(|old| old.run_id != c.run_id) => {
                    s.start = Some(c);
                    s.end = None;
                }
                Some(RunCommand::Start) => {}
                Some(other) if s.start.is_none_or(|st| st.run_id == c.run_id) => {
                    s.end = Some(other);
                }
                _ => {}
            }
        }
        Ok(())
    }
}

fn rx(what: &'static str) -> impl Fn(iceoryx2::port::ReceiveError) -> anyhow::Error {
    move |e| anyhow::anyhow!("receiving {what}: {e:?}")
}

/// δr, δv of the last guidance update, from `guidance.csv` (columns found by name).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LastUpdate {
    /// \[s\] the update's time.
    pub t_s: f64,
    /// \[-\] τ at the update.
    pub tau: f64,
    /// \[m\] |δr|, the position displacement from the nominal at the update.
    pub dr_m: f64,
    /// \[m/s\] |δv|, the velocity displacement.
    pub dv_m_s: f64,
    /// \[-\] the update's index k.
    pub k: u64,
}

/// The last complete line of `path` and its header line (the first), reading at most the
/// last 16 KiB besides the header: a file being appended to is read cheaply.
fn header_and_last_line(path: &Path) -> Option<(String, String)> {
    let mut f = fs::File::open(path).ok()?;
    let mut head = String::new();
    {
        let mut buf = [0u8; 512];
        let n = f.read(&mut buf).ok()?;
        let text = String::from_utf8_lossy(&buf[..n]);
        head.push_str(text.lines().next()?);
    }
    let len = f.metadata().ok()?.len();
    let from = len.saturating_sub(16 * 1024);
    f.seek(SeekFrom::Start(from)).ok()?;
    let mut tail = Vec::new();
    f.read_to_end(&mut tail).ok()?;
    let text = String::from_utf8_lossy(&tail);
    // Only complete lines (a row being written has no newline yet).
    let complete = &text[..text.rfind('\n')?];
    let last = complete.rsplit('\n').next()?.to_string();
    (last != head).then_some((head, last))
}

/// The last row of `guidance.csv` in `dir`.
pub fn last_update(dir: &Path) -> Option<LastUpdate> {
    let (head, last) = header_and_last_line(&dir.join("guidance.csv"))?;
    let cols: Vec<&str> = head.split(',').map(str::trim).collect();
    let vals: Vec<&str> = last.split(',').collect();
    if vals.len() != cols.len() {
        return None;
    }
    let get = |name: &str| -> Option<f64> {
        let i = cols.iter().position(|c| *c == name)?;
        vals[i].trim().parse().ok()
    };
    Some(LastUpdate {
        t_s: get("t_s")?,
        tau: get("tau")?,
        dr_m: get("dr_m")?,
        dv_m_s: get("dv_m_s")?,
        k: get("k")? as u64,
    })
}

/// Lateness of a role's last logged interval \[µs\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalLateness {
    /// \[s\] the interval's start since the role's loop start.
    pub start_s: f64,
    /// \[µs\] median.
    pub p50_us: f64,
    /// \[µs\] 99th percentile.
    pub p99_us: f64,
    /// \[µs\] largest.
    pub max_us: f64,
    /// Samples.
    pub count: u64,
}

/// The last `lateness` interval of `timing-<role>.hlog` in `dir`: the last 64 KiB of the
/// file are read and only the newest complete `Tag=lateness` line is decoded (a view that
/// refreshes several times a second must not decode the whole log each time).
pub fn last_lateness(dir: &Path, role: Role) -> Option<IntervalLateness> {
    let p = dir.join(node::realtime::hlog_file_name(role));
    let mut f = fs::File::open(p).ok()?;
    let len = f.metadata().ok()?.len();
    let from = len.saturating_sub(64 * 1024);
    f.seek(SeekFrom::Start(from)).ok()?;
    let mut tail = Vec::new();
    f.read_to_end(&mut tail).ok()?;
    // Complete lines only: the writer may be in the middle of the last one.
    let end = tail.iter().rposition(|b| *b == b'\n')?;
    let tag = format!("Tag={},", timing::Metric::Lateness.tag());
    let last = tail[..end]
        .split(|b| *b == b'\n')
        .rev()
        .filter(|l| l.starts_with(tag.as_bytes()))
        .find_map(|l| timing::read_intervals(l).pop())?;
    let us = |q: f64| last.hist.value_at_quantile(q) as f64 / timing::NS_PER_US;
    Some(IntervalLateness {
        start_s: last.start_s,
        p50_us: us(0.5),
        p99_us: us(0.99),
        max_us: last.hist.max() as f64 / timing::NS_PER_US,
        count: last.hist.len(),
    })
}

/// The verdict of a run that ended, from its folder: `None` while the rig has not written
/// it yet (no `health.json`).
pub fn verdict(dir: &Path) -> Option<String> {
    if !dir.join("health.json").exists() {
        return None;
    }
    if let Ok(t) = fs::read_to_string(dir.join("fault.json")) {
        let v: serde_json::Value = serde_json::from_str(&t).ok()?;
        let s = |k: &str| v.get(k).and_then(|x| x.as_str()).unwrap_or("?").to_string();
        return Some(format!(
            "FAULT: {} {}: {} (run at tick {})",
            s("role"),
            s("kind"),
            s("detail"),
            v.get("tick")
                .and_then(serde_json::Value::as_u64)
                .unwrap_or(0)
        ));
    }
    let t = fs::read_to_string(dir.join("result.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&t).ok()?;
    let f = |k: &str| {
        v.get(k)
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(f64::NAN)
    };
    let word = v.get("verdict").and_then(|x| x.as_str()).unwrap_or("ok");
    let why = v
        .get("degraded")
        .and_then(|x| x.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_str())
                .collect::<Vec<_>>()
                .join("; ")
        })
        .filter(|s| !s.is_empty())
        .map_or(String::new(), |s| format!(" ({s})"));
    Some(format!(
        "{}{why}: t_f {:.3} d, {} ticks, final dr {:.3} km, dv_r {:.3} m/s, dv_t {:.3} m/s",
        word.to_uppercase(),
        f("tf_days"),
        v.get("ticks")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0),
        f("dr_km"),
        f("dvr_m_s"),
        f("dvt_m_s"),
    ))
}

/// The run folder of a role process `pid`: the folder of the `--config` role file on its
/// command line (`/proc/<pid>/cmdline`).
pub fn run_dir_of_pid(pid: u32) -> Option<PathBuf> {
    let raw = fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let args: Vec<String> = raw
        .split(|b| *b == 0)
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect();
    let i = args.iter().position(|a| a == "--config")?;
    let p = PathBuf::from(args.get(i + 1)?);
    p.parent().map(Path::to_path_buf)
}

/// The prefix of the run in `dir` (`processes.json`, written when its processes started).
pub fn prefix_of_run_dir(dir: &Path) -> anyhow::Result<String> {
    let p = dir.join("processes.json");
    let t = fs::read_to_string(&p).with_context(|| {
        format!(
            "{}: no such file: is {} the folder of a run through the processes (`rig run` without --inprocess)?",
            p.display(),
            dir.display()
        )
    })?;
    let v: serde_json::Value =
        serde_json::from_str(&t).with_context(|| format!("{}", p.display()))?;
    v.get("prefix")
        .and_then(|x| x.as_str())
        .map(str::to_string)
        .with_context(|| format!("{}: key `prefix` missing or not a string", p.display()))
}

/// \[m\] radius, and the polar latitude \[deg\], of a plant state.
pub fn r_phi(s: &PlantState) -> (f64, f64) {
    (s.r_m(), s.phi_rad().to_degrees())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_and_eta_come_from_the_samples_in_the_window() {
        // Truth: hand arithmetic on the pushed samples.
        let t0 = Instant::now();
        let mut s = LiveState::default();
        let mut hb = Heartbeat::example();
        hb.role = Role::Plant.to_wire();
        for k in 0..=10u64 {
            hb.header.tick = 1000 * k;
            hb.header.t_s = 1000.0 * k as f64; // dt = 1 s
            s.heartbeat(Role::Plant, hb, t0 + Duration::from_millis(100 * k));
        }
        // 10 000 ticks in 1 s of wall time.
        let r = s.rate.ticks_per_s().expect("rate");
        assert!((r - 10_000.0).abs() < 1e-6, "{r}");
        assert!((s.rate.sim_per_wall().unwrap() - 10_000.0).abs() < 1e-6);
        s.command = Some(CommandView {
            interval_j: 3,
            tau_start: 0.25,
            tf_s: 110_000.0,
            t_start_s: 9_000.0,
            final_interval: false,
            cutoff_t_s: 0.0,
        });
        // 100 000 s of simulated time left at 10 000 s/s: 10 s.
        assert!((s.eta_s().unwrap() - 10.0).abs() < 1e-6);
        let line = s.progress_line();
        assert!(
            line.contains("tau 0.2500") && line.contains("10000 ticks/s"),
            "{line}"
        );
        assert!(line.contains("ETA 10s"), "{line}");
        assert_eq!(fmt_duration(3723.0), "1h02m03s");
        assert_eq!(fmt_duration(65.0), "1m05s");
    }

    #[test]
    fn the_last_guidance_row_is_read_by_column_name_and_a_cut_row_is_ignored() {
        let dir = std::env::temp_dir().join(format!("live-guidance-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let head = roles::record::GUIDANCE_HEADER;
        let n = head.split(',').count();
        let row = |k: u64, dr: f64| {
            let mut v = vec!["0".to_string(); n];
            for (i, c) in head.split(',').enumerate() {
                v[i] = match c {
                    "k" => k.to_string(),
                    "t_s" => (7200.0 * k as f64).to_string(),
                    "tau" => "0.5".into(),
                    "dr_m" => dr.to_string(),
                    "dv_m_s" => "0.25".into(),
                    _ => "0".into(),
                };
            }
            v.join(",")
        };
        let text = format!("{head}\n{}\n{}\n{}", row(1, 10.0), row(2, 20.0), "3,72");
        fs::write(dir.join("guidance.csv"), text).unwrap();
        let u = last_update(&dir).expect("a row");
        assert_eq!((u.k, u.dr_m, u.dv_m_s, u.t_s), (2, 20.0, 0.25, 14_400.0));
        fs::write(dir.join("guidance.csv"), format!("{head}\n")).unwrap();
        assert_eq!(last_update(&dir), None);
        let _ = fs::remove_dir_all(&dir);
    }
}
