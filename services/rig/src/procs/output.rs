//! What `rig run` prints and the health records: the result as text or one JSON object
//! (`--json`), a fault's JSON, each role's [`RoleHealth`] from its last heartbeat, and the
//! serial-wheel fields and line.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use ipc_types::{Heartbeat, Reason};
use serde::Serialize;
use tracing::info;

use super::{LockstepRun, RunFault};
use crate::scenario::Scenario;
use crate::serial_rig;

/// Health of one role at the end of the run, from its last heartbeat.
#[derive(Debug, Clone, Serialize)]
pub struct RoleHealth {
    /// Last state reported.
    pub state: String,
    /// Input deadlines it missed.
    pub missed_deadlines: u64,
    /// Messages it lost (sequence gaps).
    pub lost_messages: u64,
    /// Messages it rejected, by reason (only reasons with a count).
    pub rejected: BTreeMap<String, u64>,
    /// \[tick\] its last tick.
    pub tick: u64,
    /// \[s\] CPU time (user + system) it used since the Start, from its last heartbeat.
    pub cpu_s: f64,
}

/// A role's health from its heartbeat.
pub(super) fn health_of(h: &Heartbeat) -> RoleHealth {
    RoleHealth {
        state: h.state().map_or("?", |s| s.name()).to_string(),
        missed_deadlines: h.missed_deadlines,
        lost_messages: h.lost_messages,
        rejected: Reason::ALL
            .iter()
            .filter(|r| h.rejected[**r as usize] > 0)
            .map(|r| (r.name().to_string(), h.rejected[*r as usize]))
            .collect(),
        tick: h.header.tick,
        cpu_s: h.cpu_ns as f64 * 1e-9,
    }
}

/// Prints a finished run: one JSON object (the in-process fields plus `run_dir`, `mode`,
/// `tick_start`, `timing`, `prefix`, the wall times, `health` and the wheel fields), or the
/// text lines.
pub(super) fn print_finished(
    sc: &Scenario,
    r: &LockstepRun,
    mode: &str,
    json: bool,
) -> anyhow::Result<()> {
    let result = &r.result;
    if json {
        let mut v = serde_json::to_value(result)?;
        if let Some(o) = v.as_object_mut() {
            o.insert("run_dir".into(), r.run_dir.display().to_string().into());
            o.insert("mode".into(), mode.into());
            o.insert("tick_start".into(), r.tick_start.into());
            if let Some(t) = &r.timing {
                o.insert("timing".into(), serde_json::to_value(t)?);
            }
            o.insert("prefix".into(), r.prefix.clone().into());
            o.insert("wall_total_s".into(), r.wall_total_s.into());
            o.insert("wall_supervised_s".into(), r.wall_supervised_s.into());
            o.insert("cpu_s".into(), r.cpu_s().into());
            o.insert("cpu_us_per_tick".into(), r.cpu_us_per_tick().into());
            o.insert("health".into(), serde_json::to_value(&r.health)?);
            o.insert("verdict".into(), r.verdict().into());
            o.insert("degraded".into(), r.degraded.clone().into());
            remote_json(r, o)?;
            wheel_json(sc, &r.run_dir, o)?;
        }
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!("{}", result.final_errors_line());
        println!(
            "{} ticks, {} guidance intervals, tau=1 reached: {}; four processes in {mode}: loop {:.2} s ({:.3} us/tick, cpu {:.3} us/tick of all roles), total {:.2} s; folder {}",
            result.ticks,
            result.guidance_intervals,
            result.reached_tau1,
            result.wall_s,
            result.wall_s * 1e6 / r.ticks_flown() as f64,
            r.cpu_us_per_tick(),
            r.wall_total_s,
            r.run_dir.display()
        );
        if let Some(t) = &r.timing {
            print!("{}", t.text());
        }
        if let Some(l) = wheel_line(sc, &r.run_dir) {
            println!("{l}");
        }
        if !r.degraded.is_empty() {
            println!("verdict: degraded: {}", r.degraded.join("; "));
        }
        for role in &r.remote_roles {
            if let Some(l) = node::link::LinkReport::read(&r.run_dir, *role) {
                println!(
                    "remote {}: link latency rig -> target p50 {:.1} us, p99 {:.1} us; target -> rig p50 {:.1} us, p99 {:.1} us; round trip on the rig's clock (input put -> output back) p50 {:.1} us, p99 {:.1} us",
                    role.slug(),
                    l.to_target.p50,
                    l.to_target.p99,
                    l.to_rig.p50,
                    l.to_rig.p99,
                    l.round_trip.p50,
                    l.round_trip.p99
                );
            }
        }
        if let Some(p) = &r.zenoh_rtt {
            println!(
                "plain zenoh round trip (272 B, 127.0.0.1): p50 {} us, p99 {} us",
                p["rtt_us"]["p50"], p["rtt_us"]["p99"]
            );
        }
    }
    Ok(())
}

/// `remote_roles` and, per remote role, `link_latency_us` (`to_target`, `to_rig`:
/// `round_trip`: `{count, p50, p99, max}` from `link-<role>.json`); `zenoh_rtt_us` with
/// `--remote-loopback`. Nothing for a run without remote roles.
fn remote_json(
    r: &LockstepRun,
    o: &mut serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<()> {
    if r.remote_roles.is_empty() {
        return Ok(());
    }
    let names: Vec<&str> = r.remote_roles.iter().map(|x| x.slug()).collect();
    o.insert("remote_roles".into(), names.into());
    let mut lat = serde_json::Map::new();
    for role in &r.remote_roles {
        if let Some(l) = node::link::LinkReport::read(&r.run_dir, *role) {
            lat.insert(
                role.slug().into(),
                serde_json::json!({"to_target": l.to_target, "to_rig": l.to_rig, "round_trip": l.round_trip}),
            );
        }
    }
    o.insert("link_latency_us".into(), lat.into());
    if let Some(p) = &r.zenoh_rtt {
        o.insert("zenoh_rtt_us".into(), p["rtt_us"].clone());
    }
    Ok(())
}

/// `--json` only, for a failed run: a fault as one JSON object (run folder, mode, prefix,
/// the fault, health, wheel fields); another error gives the serial-wheel line (if any)
/// on stderr. The error itself is printed by `main`.
pub(super) fn print_failed(
    sc: &Scenario,
    e: &anyhow::Error,
    dir: &Path,
    mode: &str,
    json: bool,
) -> anyhow::Result<()> {
    if !json {
        return Ok(());
    }
    if let Some(f) = e.downcast_ref::<RunFault>() {
        let mut v = serde_json::json!({
            "run_dir": f.run_dir.display().to_string(), "mode": mode,
            "prefix": f.prefix, "fault": f.fault, "health": f.health,
        });
        if let Some(o) = v.as_object_mut() {
            wheel_json(sc, &f.run_dir, o)?;
        }
        println!("{}", serde_json::to_string(&v)?);
    } else if let Some(l) = wheel_line(sc, dir) {
        info!("{l}");
    }
    Ok(())
}

/// The wheel fields of `rig run --json`: `wheel_backend`, and for serial wheels
/// `serial_latency_us`, `crc_errors`, `timeouts`, the driver's counters and the simulator's.
fn wheel_json(
    sc: &Scenario,
    run_dir: &Path,
    o: &mut serde_json::Map<String, serde_json::Value>,
) -> anyhow::Result<()> {
    if sc.wheels.backend != wheels::WheelBackend::Serial {
        o.insert("wheel_backend".into(), "emulator".into());
        return Ok(());
    }
    match serial_rig::read_serial_stats(run_dir)? {
        Some(st) => o.extend(serial_rig::json_fields(&st)),
        None => {
            o.insert("wheel_backend".into(), "serial".into());
        }
    }
    o.insert(
        "wheel_faults".into(),
        serial_rig::read_fault_events(run_dir)?.into(),
    );
    let p = run_dir.join(serial_rig::SIM_STATS_FILE);
    if let Ok(text) = fs::read_to_string(&p) {
        o.insert("wheel_sim".into(), serde_json::from_str(&text)?);
    }
    Ok(())
}

/// One line on the serial wheel path for the text output (none for the emulator).
fn wheel_line(sc: &Scenario, run_dir: &Path) -> Option<String> {
    if sc.wheels.backend != wheels::WheelBackend::Serial {
        return None;
    }
    let st = serial_rig::read_serial_stats(run_dir).ok().flatten()?;
    let faults = serial_rig::read_fault_events(run_dir).unwrap_or_default();
    let named: Vec<String> = faults
        .iter()
        .take(6)
        .map(|e| {
            format!(
                "wheel {} {} {} at tick {}",
                e["wheel"].as_str().unwrap_or("?"),
                e["fault"].as_str().unwrap_or("?"),
                if e["on"].as_bool() == Some(true) {
                    "flagged"
                } else {
                    "cleared"
                },
                e["step"]
            )
        })
        .collect();
    let faults_text = if named.is_empty() {
        String::new()
    } else {
        format!("; faults: {}", named.join(", "))
    };
    Some(format!(
        "serial wheels: exchange p50 {:.0} us, p99 {:.0} us; {} exchanges, {} timeouts, {} retries, {} CRC errors, {} disconnects, {} reconnects, {} faulted ticks",
        st.round_trip_us.p50,
        st.round_trip_us.p99,
        st.exchanges,
        st.timeouts,
        st.retries,
        st.crc_errors,
        st.disconnects,
        st.reconnects,
        st.faulted_ticks
    ) + &faults_text)
}
