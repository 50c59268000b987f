//! The lockstep rules every role applies identically.
//!
//! **When a guidance command is due.** `OnlineGuidance::poll` samples at the first tick with
//! `t_k ≥ t_next`, and the command it writes ends exactly at `t_next` of the following
//! sampling (`GuidanceCommand::t_end_s`); the last command (final interval) is never
//! followed by another. So, from the command in force alone, a new command is due at `t_k`
//! iff there is none yet (tick 0) or the current one is not final and `t_k ≥ t_end_s`
//! ([`command_due`]). Attitude waits for a command whose `header.tick` is `k` exactly when
//! this holds, and guidance publishes exactly then: the handshake needs no per-tick
//! message from guidance, and guidance need not wake on every state (it reads states
//! whenever it likes; the chain cannot pass a due tick without it).
//!
//! Note the `≥`: at `t_k = t_end_s` the in-process loop already uses the new command
//! (`poll` runs before `angles_at`), so attitude must wait for it at that tick, not after.

use core::time::Duration;

use ipc_types::GuidanceCommand;

/// True when a new guidance command is due at simulation time `t_s` \[s\], given the command
/// in force (`None` before the first). See the [module docs](self).
pub fn command_due(current: Option<&GuidanceCommand>, t_s: f64) -> bool {
    due_by(current.map(|c| (c.t_end_s, c.final_interval != 0)), t_s)
}

/// [`command_due`] on the two fields it reads: `end` = (`t_end_s` \[s\], final interval)
/// of the command in force, `None` before the first.
pub fn due_by(end: Option<(f64, bool)>, t_s: f64) -> bool {
    match end {
        None => true,
        Some((t_end_s, last)) => !last && t_s >= t_end_s,
    }
}

/// \[s\] simulation time of tick `tick` on the grid: `tick·Δt`, computed exactly as the
/// in-process loop does (`tick as f64 * dt`). Every process uses the plant's
/// `header.t_s`, which the plant computes with this function.
pub fn tick_time_s(tick: u64, control_period_s: f64) -> f64 {
    tick as f64 * control_period_s
}

/// \[tick\] the first tick that does not run: the smallest `k` with `k·Δt ≥ stop_t_s`
/// (`tick_time_s(k) ≥ stop_t`, evaluated exactly). The rig sends it in the Start
/// (`RunControl::tick_end`); the in-process driver uses it too.
pub fn tick_end(stop_t_s: f64, dt_s: f64) -> u64 {
    let mut k = (stop_t_s / dt_s).ceil().max(0.0) as u64;
    while k > 0 && tick_time_s(k - 1, dt_s) >= stop_t_s {
        k -= 1;
    }
    while tick_time_s(k, dt_s) < stop_t_s {
        k += 1;
    }
    k
}

/// Where the message of tick `got` stands when a lockstep loop waits for tick `want` of
/// `topic`: `Ok(true)` it is that tick's, `Ok(false)` an older one (stale: dropped and
/// counted), and a later tick breaks the protocol. **The input order rule, written once**
/// (the pulling loop's [`crate::wait::Input::await_tick`] and the pushed
/// [`crate::follow::Follower`]).
pub fn input_order(topic: &str, got: u64, want: u64) -> Result<bool, crate::NodeError> {
    match got.cmp(&want) {
        core::cmp::Ordering::Equal => Ok(true),
        core::cmp::Ordering::Less => Ok(false),
        core::cmp::Ordering::Greater => Err(crate::NodeError::Protocol(format!(
            "{topic}: message for tick {got} while waiting for tick {want}"
        ))),
    }
}

/// A command not newer than the one in force is the command topic's history replayed to a
/// subscriber that joined late (a restarted attitude): dropped as stale.
pub fn is_replayed_command(in_force: Option<&GuidanceCommand>, got: &GuidanceCommand) -> bool {
    in_force.is_some_and(|f| got.header.tick <= f.header.tick)
}

/// A command that arrived for an awaiting role (attitude) at tick `tick`, where one is `due`
/// or not: it must be this tick's, and one must be due; otherwise guidance and the role
/// disagree on the sampling times.
pub fn check_arrived_command(
    got: &GuidanceCommand,
    tick: u64,
    due: bool,
) -> Result<(), crate::NodeError> {
    if got.header.tick == tick && due {
        return Ok(());
    }
    Err(crate::NodeError::Protocol(format!(
        "guidance command for tick {} (interval {}) at tick {tick}, where {}",
        got.header.tick,
        got.interval_j,
        if due {
            "one was due for this tick"
        } else {
            "none was due"
        }
    )))
}

/// The error of a tick reached without any command in force.
pub fn no_command_in_force(tick: u64) -> crate::NodeError {
    crate::NodeError::Protocol(format!("no guidance command in force at tick {tick}"))
}

/// Wall-clock period of the heartbeats every process publishes (the rig's health monitor
/// reads them; ~10 Hz per `ipc_types::Heartbeat`).
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);

/// \[s\] default input deadline of a lockstep run (`RunControl::input_deadline_s`): far above
/// a tick (~15 µs) and a guidance update (ms), far below a human's patience.
pub const DEFAULT_INPUT_DEADLINE_S: f64 = 1.0;

/// How long a faulted process keeps publishing `Faulted` heartbeats while waiting for the
/// rig's Abort (or a signal) before it exits on its own.
pub const FAULT_LINGER: Duration = Duration::from_secs(5);

/// The command in force, and the buffer the next one is received into: a new command is
/// copied into the scratch buffer, checked, then swapped in, so no 8 KiB command is copied
/// per tick and nothing is allocated after the first command.
#[derive(Debug)]
pub struct CommandSlot {
    cmd: Option<Box<GuidanceCommand>>,
    scratch: Box<GuidanceCommand>,
}

impl CommandSlot {
    /// A slot holding `cmd` (a segment's command in force, or none).
    pub fn new(cmd: Option<Box<GuidanceCommand>>) -> Self {
        Self {
            cmd,
            scratch: Box::new(GuidanceCommand::ZERO),
        }
    }
    /// The command in force.
    pub fn get(&self) -> Option<&GuidanceCommand> {
        self.cmd.as_deref()
    }
    /// The buffer to receive the next command into.
    pub fn scratch(&mut self) -> &mut GuidanceCommand {
        &mut self.scratch
    }
    /// The command in force and the scratch buffer, together.
    pub fn in_force_and_scratch(&self) -> (Option<&GuidanceCommand>, &GuidanceCommand) {
        (self.cmd.as_deref(), &self.scratch)
    }

    /// Puts the scratch buffer's command in force.
    pub fn install(&mut self) {
        match &mut self.cmd {
            Some(c) => std::mem::swap(c, &mut self.scratch),
            None => {
                self.cmd = Some(std::mem::replace(
                    &mut self.scratch,
                    Box::new(GuidanceCommand::ZERO),
                ))
            }
        }
    }
}

/// Brings the command in force up to date for tick `tick`: drains `sub` (invalid messages
/// rejected and counted in `rejects`), keeps the newest command in `cmd` and consumes the
/// notifications when something arrived. Plant and wheels read the command this way
/// without waiting (guidance published it before attitude could answer the tick).
///
/// `Err` is an IPC failure; `Ok(Some(e))` a protocol fault to report (a command for a later
/// tick than `tick`, or none in force at all), `doing` naming the caller's activity in it.
pub fn refresh_command(
    sub: &ipc_types::TopicSubscriber<GuidanceCommand>,
    rejects: &mut ipc_types::RejectCounter,
    cmd: &mut CommandSlot,
    tick: u64,
    doing: &str,
) -> Result<Option<crate::NodeError>, crate::NodeError> {
    use crate::NodeError;
    let mut got = false;
    while sub
        .receive_into(cmd.scratch(), rejects)
        .map_err(|e| NodeError::ipc("receiving commands", e))?
    {
        let t = cmd.scratch().header.tick;
        if t > tick {
            return Ok(Some(NodeError::Protocol(format!(
                "command for tick {t} while {doing} tick {tick}"
            ))));
        }
        cmd.install();
        got = true;
    }
    if got {
        sub.take_notifications()
            .map_err(|e| NodeError::ipc("consuming notifications", e))?;
    }
    if cmd.get().is_none() {
        return Ok(Some(no_command_in_force(tick)));
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{CommandWindow, Header};

    fn cmd(t0: f64, t1: f64, last: bool) -> GuidanceCommand {
        let w = CommandWindow {
            interval_j: 0,
            t_start_s: t0,
            t_end_s: t1,
            tau_start: 0.0,
            tau_end: 0.1,
            tf_s: 1.0e6,
            n_samples: 2,
            final_interval: last,
            cutoff_t_s: if last { t1 } else { 0.0 },
        };
        GuidanceCommand::sampled(Header::default(), &w, |_| (0.0, 0.0)).expect("valid")
    }

    #[test]
    fn due_at_start_at_the_window_end_and_never_after_the_final_command() {
        // Truth: OnlineGuidance::poll's condition `t >= t_next` with t_next = t_end_s, and
        // `finished` after the final interval.
        assert!(command_due(None, 0.0));
        let c = cmd(0.0, 7200.0, false);
        assert!(!command_due(Some(&c), 0.0));
        assert!(!command_due(Some(&c), 7199.0));
        assert!(command_due(Some(&c), 7200.0));
        assert!(command_due(Some(&c), 7201.0));
        let f = cmd(4.0e6, 4.0e6 + 100.5, true);
        assert!(!command_due(Some(&f), 4.0e6 + 100.0));
        assert!(!command_due(Some(&f), 4.0e6 + 1.0e3));
    }

    #[test]
    fn grid_time_is_tick_times_period() {
        assert_eq!(tick_time_s(0, 1.0), 0.0);
        assert_eq!(tick_time_s(7200, 1.0), 7200.0);
        // Not an accumulated sum: 3·0.1 is 0.30000000000000004, the same as the loop's.
        assert_eq!(tick_time_s(3, 0.1), 3.0 * 0.1);
    }
}
