//! `rig top [RUN_DIR | --prefix P]`: a live, read-only terminal view of a running rig.
//!
//! It is one more iceoryx2 participant on the run's prefix that only reads: observers
//! without listeners ([`crate::live::Watch`]) on the heartbeats, the plant state, the
//! guidance command, the wheel telemetry and run control, polled every [`REFRESH`]; the run
//! folder for the last guidance update (δr, δv), the HdrHistogram interval logs (real time)
//! and the verdict. It runs with `SCHED_IDLE` (it only gets a CPU nobody else wants) and
//! away from the CPUs the roles are pinned to when any other is left. `q` (or Esc, Ctrl-C)
//! leaves. When the run ends (Stop or Abort on run control, or every role silent), it
//! closes its ports and node, removes the prefix's files if it was the last one out, and
//! keeps the verdict on screen until `q`.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Paragraph};
use ratatui::Frame;

use crate::live::{self, LiveState, Watch};
use crate::procs::ROLES;
use crate::scenario::Scenario;
use crate::UsageError;

/// How often the view polls and redraws.
pub const REFRESH: Duration = Duration::from_millis(250);
/// Every role silent this long: the rig is gone.
pub const GONE_AFTER: Duration = Duration::from_secs(3);

/// `rig top` command line.
#[derive(clap::Args, Debug, Clone)]
pub struct TopCli {
    /// The run folder of a running `rig run` or `rig soak` (its `processes.json` names the
    /// prefix).
    pub run_dir: Option<PathBuf>,
    /// The iceoryx2 prefix instead of a folder (printed by `rig run`); the run folder is then
    /// found from the plant's command line.
    #[arg(long, conflicts_with = "run_dir")]
    pub prefix: Option<String>,
}

/// What the view knows besides the wire.
struct Context_ {
    prefix: String,
    dir: Option<PathBuf>,
    scenario: Option<Scenario>,
}

/// Runs `rig top`.
pub fn main(cli: &TopCli) -> anyhow::Result<()> {
    let (prefix, dir) = match (&cli.prefix, &cli.run_dir) {
        (Some(p), _) => (p.clone(), None),
        (None, Some(d)) => {
            if !d.is_dir() {
                return Err(UsageError(format!(
                    "rig top: run folder {}: not a folder",
                    d.display()
                ))
                .into());
            }
            (
                live::prefix_of_run_dir(d).map_err(|e| UsageError(format!("rig top: {e:#}")))?,
                Some(d.clone()),
            )
        }
        (None, None) => {
            return Err(UsageError(
                "rig top: name a run folder (rig top RUN_DIR) or a prefix (rig top --prefix P)"
                    .into(),
            )
            .into())
        }
    };
    if let Some(v) = dir.as_deref().and_then(live::verdict) {
        return Err(UsageError(format!(
            "rig top: the run in {} has ended (its health.json is written): {v}",
            dir.as_deref()
                .map_or(String::new(), |d| d.display().to_string())
        ))
        .into());
    }
    if !std::io::stdout().is_terminal() {
        return Err(UsageError("rig top: stdout is not a terminal".into()).into());
    }
    stay_out_of_the_way();
    node::log::set_iceoryx2_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let watch = Watch::open(
        &prefix,
        &format!("rig-top-{}", std::process::id()),
        true,
        true,
    )
    .with_context(|| format!("rig top: prefix {prefix}"))?;
    let mut ctx = Context_ {
        prefix,
        scenario: dir.as_deref().and_then(load_scenario),
        dir,
    };
    let mut terminal = ratatui::init();
    let r = run_view(&mut terminal, watch, &mut ctx);
    ratatui::restore();
    r
}

fn load_scenario(dir: &Path) -> Option<Scenario> {
    Scenario::load(&dir.join("scenario.resolved.toml")).ok()
}

/// `SCHED_IDLE`, and the CPUs no role is pinned to when there are any (checked again once
/// the roles' pids are known).
fn stay_out_of_the_way() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain sched_setscheduler on this process with a valid parameter.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
}

fn move_off_cpus_of(pids: &[u32]) {
    let Ok(mine) = timing::rt::current_thread_affinity() else {
        return;
    };
    let mut used = Vec::new();
    for p in pids {
        if let Ok(c) = timing::rt::affinity_of(*p) {
            if c.len() < mine.len() {
                used.extend(c); // a pinned role
            }
        }
    }
    let free: Vec<usize> = mine.into_iter().filter(|c| !used.contains(c)).collect();
    if !used.is_empty() && !free.is_empty() {
        let _ = timing::rt::set_current_thread_affinity(&free);
    }
}

fn run_view(
    terminal: &mut ratatui::DefaultTerminal,
    watch: Watch,
    ctx: &mut Context_,
) -> anyhow::Result<()> {
    let mut watch = Some(watch);
    let mut s = LiveState::default();
    let opened = Instant::now();
    let mut placed = false;
    let mut ended_at: Option<Instant> = None;
    loop {
        if let Some(w) = &watch {
            w.poll(&mut s)?;
            let now = Instant::now();
            if !placed && s.roles.iter().all(|r| r.last.is_some()) {
                placed = true;
                let pids: Vec<u32> = s
                    .roles
                    .iter()
                    .filter_map(|r| r.last.map(|h| h.pid))
                    .collect();
                move_off_cpus_of(&pids);
                if ctx.dir.is_none() {
                    ctx.dir = s.plant().last.and_then(|h| live::run_dir_of_pid(h.pid));
                    ctx.scenario = ctx.dir.as_deref().and_then(load_scenario);
                }
            }
            let newest = s.roles.iter().filter_map(|r| r.seen_at).max();
            let silent = match newest {
                Some(t) => now.duration_since(t) >= GONE_AFTER,
                // Nobody has answered on this prefix at all.
                None => now.duration_since(opened) >= 2 * GONE_AFTER,
            };
            if s.end.is_some() || silent {
                // The run is over: leave the prefix (the last one out cleans it).
                watch = None;
                ended_at = Some(now);
                let _ = node::stale::remove_prefix_leftovers(&ctx.prefix);
            }
        }
        let verdict = ctx.dir.as_deref().and_then(live::verdict);
        terminal.draw(|f| draw(f, &s, ctx, ended_at, verdict.as_deref()))?;
        if event::poll(REFRESH)? {
            if let Event::Key(k) = event::read()? {
                let ctrl_c =
                    k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                if k.kind == KeyEventKind::Press
                    && (matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) || ctrl_c)
                {
                    break;
                }
            }
        }
    }
    // Left with q during the run, or after it: the last one out cleans the prefix.
    drop(watch);
    let _ = node::stale::remove_prefix_leftovers(&ctx.prefix);
    let _ = std::io::stdout().flush();
    Ok(())
}

fn opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map_or_else(|| "-".into(), f)
}

fn draw(
    f: &mut Frame<'_>,
    s: &LiveState,
    ctx: &Context_,
    ended_at: Option<Instant>,
    verdict: Option<&str>,
) {
    let now = Instant::now();
    let rt = s.realtime();
    let rt_rows = if rt { ROLES.len() as u16 + 3 } else { 0 };
    let [title, roles, run, wheels, rtl, end] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(ROLES.len() as u16 + 3),
        Constraint::Length(6),
        Constraint::Length(6),
        Constraint::Length(rt_rows),
        Constraint::Min(2),
    ])
    .areas(f.area());
    let mode = match s.start {
        None => "waiting for the Start".to_string(),
        Some(c) if rt => format!("real time x{}", c.time_scale),
        Some(_) => "lockstep".to_string(),
    };
    f.render_widget(
        Paragraph::new(Line::from(format!(
            "rig top | prefix {} | {} | q: quit",
            ctx.prefix, mode
        )))
        .style(Style::default().add_modifier(Modifier::BOLD)),
        title,
    );

    // Roles: state, heartbeat age, rejects, misses.
    let mut lines = vec![Line::from(format!(
        "{:<9} {:<9} {:>10} {:>8} {:>8} {:>8} {:>6} {:>11} {:>8}",
        "role", "state", "tick", "hb age", "rejects", "missed", "lost", "rt misses", "cpu s"
    ))];
    for (r, v) in ROLES.iter().zip(&s.roles) {
        let h = v.last;
        lines.push(Line::from(format!(
            "{:<9} {:<9} {:>10} {:>8} {:>8} {:>8} {:>6} {:>11} {:>8}",
            r.slug(),
            v.state(),
            h.map_or("-".into(), |h| h.header.tick.to_string()),
            opt(v.age_s(now), |a| format!("{a:.2} s")),
            h.map_or("-".into(), |h| h.rejected_total().to_string()),
            h.map_or("-".into(), |h| h.missed_deadlines.to_string()),
            h.map_or("-".into(), |h| h.lost_messages.to_string()),
            h.map_or("-".into(), |h| if rt {
                format!("{} ({}/s)", h.rt_misses, v.recent_misses())
            } else {
                "-".into()
            }),
            h.map_or("-".into(), |h| format!("{:.1}", h.cpu_ns as f64 * 1e-9)),
        )));
    }
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" roles ")),
        roles,
    );

    // The run: mission time, rates, guidance, displacement.
    let day = frames::consts::DAY_S;
    let t = s.t_s();
    let tick_end = s.start.map(|c| c.tick_end);
    let mut lines = vec![
        Line::from(format!(
            "mission time {} ({}) | tick {} of {}",
            opt(t, |t| format!("{:.4} d", t / day)),
            opt(t, |t| format!("{t:.0} s")),
            s.tick().map_or("-".into(), |k| k.to_string()),
            tick_end.map_or("-".into(), |k| k.to_string()),
        )),
        Line::from(format!(
            "rate {} ticks/s | {} simulated s per wall s | ETA {}",
            opt(s.rate.ticks_per_s(), |r| format!("{r:.0}")),
            opt(s.rate.sim_per_wall(), |r| format!("{r:.1}")),
            opt(s.eta_s(), live::fmt_duration),
        )),
    ];
    lines.push(Line::from(match s.command {
        Some(c) => format!(
            "guidance: tau {:.5} | t_f {:.4} d | updates {} | interval from t = {:.3} d{}",
            c.tau_start,
            c.tf_s / day,
            c.interval_j + 1,
            c.t_start_s / day,
            if c.final_interval { " (final)" } else { "" }
        ),
        None => "guidance: no command yet".into(),
    }));
    lines.push(Line::from(
        match ctx.dir.as_deref().and_then(live::last_update) {
            Some(u) => format!(
                "from the nominal: dr (radial) {:+.3} km | |dv| {:.4} m/s (update {} at t = {:.3} d, tau {:.5})",
                u.dr_m / 1e3,
                u.dv_m_s,
                u.k,
                u.t_s / day,
                u.tau
            ),
            None => "from the nominal: no guidance update recorded yet".into(),
        },
    ));
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" run ")),
        run,
    );

    // Wheels against their limits.
    let mut lines = Vec::new();
    let realistic = ctx
        .scenario
        .as_ref()
        .filter(|sc| sc.wheels.model == wheels::WheelModelKind::Realistic)
        .map(|sc| &sc.wheels.realistic);
    match (s.telemetry, realistic) {
        (None, _) => lines.push(Line::from("no wheel telemetry yet")),
        (Some(w), Some(lim)) => {
            lines.push(Line::from(format!(
                "{:<5} {:>14} {:>7} {:>16} {:>7}   limits: {:.1} rad/s, {:.1} N m s",
                "axis",
                "speed rad/s",
                "of max",
                "momentum N m s",
                "of max",
                lim.max_speed_rad_s,
                lim.max_momentum_nms
            )));
            for (k, ax) in ["x", "y", "z"].iter().enumerate() {
                lines.push(Line::from(format!(
                    "{:<5} {:>14.2} {:>6.1}% {:>16.3} {:>6.1}%",
                    ax,
                    w.wheel_speed_rad_s[k],
                    100.0 * w.wheel_speed_rad_s[k].abs() / lim.max_speed_rad_s,
                    w.wheel_momentum_nms[k],
                    100.0 * w.wheel_momentum_nms[k].abs() / lim.max_momentum_nms,
                )));
            }
        }
        (Some(w), None) => {
            lines.push(Line::from(format!(
                "ideal wheels (no momentum): applied torque N m x {:+.4} y {:+.4} z {:+.4}",
                w.torque_b_nm[0], w.torque_b_nm[1], w.torque_b_nm[2]
            )));
            lines.push(Line::from(format!(
                "speeds rad/s {:?} | momenta N m s {:?}",
                w.wheel_speed_rad_s, w.wheel_momentum_nms
            )));
        }
    }
    if let Some(w) = s.telemetry {
        lines.push(Line::from(format!(
            "fault bits {:#x} | saturated axes {:#05b}",
            w.fault, w.saturated
        )));
    }
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" wheels ")),
        wheels,
    );

    // Real time: the last interval's lateness.
    if rt {
        let mut lines = vec![Line::from(format!(
            "{:<9} {:>12} {:>12} {:>12} {:>8} {:>14}",
            "role", "p50 us", "p99 us", "max us", "ticks", "misses (1 s)"
        ))];
        for (r, v) in ROLES.iter().zip(&s.roles) {
            let l = ctx.dir.as_deref().and_then(|d| live::last_lateness(d, *r));
            lines.push(Line::from(match l {
                Some(l) => format!(
                    "{:<9} {:>12.1} {:>12.1} {:>12.1} {:>8} {:>14}",
                    r.slug(),
                    l.p50_us,
                    l.p99_us,
                    l.max_us,
                    l.count,
                    v.recent_misses()
                ),
                None => format!("{:<9} {:>12}", r.slug(), "no interval logged yet"),
            }));
        }
        f.render_widget(
            Paragraph::new(lines).block(
                Block::default()
                    .borders(Borders::ALL)
                    .title(" real time: lateness of the last logged interval "),
            ),
            rtl,
        );
    }

    let end_line = match (ended_at, verdict) {
        (None, _) => format!(
            "running | run folder {}",
            ctx.dir
                .as_deref()
                .map_or("unknown".into(), |d| d.display().to_string())
        ),
        (Some(_), Some(v)) => format!("RUN ENDED | verdict: {v}"),
        (Some(_), None) => format!(
            "RUN ENDED ({}) | waiting for the rig's verdict in the run folder",
            match s.end {
                Some(c) => c.name(),
                None => "no heartbeat on this prefix for 3 s",
            }
        ),
    };
    f.render_widget(
        Paragraph::new(end_line).style(Style::default().add_modifier(Modifier::BOLD)),
        end,
    );
}
