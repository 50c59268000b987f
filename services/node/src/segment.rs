//! Segments through the processes: a run that starts from a checkpoint written by an
//! earlier run (`rig run FILE --from-checkpoint PATH`). The rig reads the checkpoint and
//! writes each role's part into the role file's `[segment]` table:
//!
//! | key | content | read by |
//! |---|---|---|
//! | `segment.tick` | the first tick of the segment | every role (also `RunControl::tick_start`) |
//! | `segment.cmd` | the guidance command in force at that tick ([`CommandSnapshot`]) | plant, attitude, wheels |
//! | `segment.plant` | `plant::PlantSnapshot` | plant |
//! | `segment.guidance` | `guidance::online::GuidanceSnapshot` | guidance |
//! | `segment.attitude` | `attitude::ControllerSnapshot` | attitude |
//! | `segment.wheels` | `wheels::WheelsSnapshot` | wheels |
//!
//! TOML carries every `f64` exactly (the rig checks the role file reads back equal), so a
//! lockstep segment through the processes is bit-identical to the in-process segment.

use ipc_types::{GuidanceCommand, Header, COMMAND_SAMPLES};
use serde::{Deserialize, Serialize};

use crate::config::RoleFile;
use crate::error::NodeError;

/// A guidance command as plain serde data: every field of [`GuidanceCommand`], copied
/// exactly both ways.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandSnapshot {
    /// Header: tick, t_s, stamp_ns, seq.
    pub header: (u64, f64, u64, u64),
    /// Interval index j.
    pub interval_j: u64,
    /// \[s\] window start.
    pub t_start_s: f64,
    /// \[s\] window end.
    pub t_end_s: f64,
    /// τ at the window start.
    pub tau_start: f64,
    /// τ at the window end.
    pub tau_end: f64,
    /// \[s\] t_f^(j).
    pub tf_s: f64,
    /// \[s\] cut-off time (final interval).
    pub cutoff_t_s: f64,
    /// Samples in use.
    pub n_samples: u32,
    /// Final-interval flag (0/1).
    pub final_interval: u8,
    /// \[rad\] α samples (all [`COMMAND_SAMPLES`]).
    pub alpha_rad: Vec<f64>,
    /// \[rad\] β samples (all [`COMMAND_SAMPLES`]).
    pub beta_rad: Vec<f64>,
}

impl CommandSnapshot {
    /// Copies a command.
    pub fn of(c: &GuidanceCommand) -> Self {
        Self {
            header: (c.header.tick, c.header.t_s, c.header.stamp_ns, c.header.seq),
            interval_j: c.interval_j,
            t_start_s: c.t_start_s,
            t_end_s: c.t_end_s,
            tau_start: c.tau_start,
            tau_end: c.tau_end,
            tf_s: c.tf_s,
            cutoff_t_s: c.cutoff_t_s,
            n_samples: c.n_samples,
            final_interval: c.final_interval,
            alpha_rad: c.alpha_rad.to_vec(),
            beta_rad: c.beta_rad.to_vec(),
        }
    }

    /// The command back (the same bits in every field).
    pub fn to_command(&self) -> Result<GuidanceCommand, String> {
        if self.alpha_rad.len() != COMMAND_SAMPLES || self.beta_rad.len() != COMMAND_SAMPLES {
            return Err(format!(
                "segment command has {}/{} samples, this build carries {COMMAND_SAMPLES}",
                self.alpha_rad.len(),
                self.beta_rad.len()
            ));
        }
        let mut c = GuidanceCommand::ZERO;
        c.header = Header::new(self.header.0, self.header.1, self.header.2, self.header.3);
        c.interval_j = self.interval_j;
        c.t_start_s = self.t_start_s;
        c.t_end_s = self.t_end_s;
        c.tau_start = self.tau_start;
        c.tau_end = self.tau_end;
        c.tf_s = self.tf_s;
        c.cutoff_t_s = self.cutoff_t_s;
        c.n_samples = self.n_samples;
        c.final_interval = self.final_interval;
        c.alpha_rad.copy_from_slice(&self.alpha_rad);
        c.beta_rad.copy_from_slice(&self.beta_rad);
        Ok(c)
    }
}

/// Where a segment starts: its first tick and the command in force then.
#[derive(Debug, Clone)]
pub struct SegmentStart {
    /// \[tick\] first tick.
    pub tick: u64,
    /// The command in force (`None` before the first guidance update: `n_samples = 0`).
    pub cmd: Option<Box<GuidanceCommand>>,
}

/// `[segment]` of `file`: `None` for a run from the start.
pub fn start(file: &RoleFile) -> Result<Option<SegmentStart>, NodeError> {
    #[derive(Deserialize)]
    struct Head {
        tick: u64,
        cmd: CommandSnapshot,
    }
    let Some(v) = file.table().get("segment") else {
        return Ok(None);
    };
    let bad = |m: String| NodeError::Config {
        path: file.path().to_path_buf(),
        message: format!("[segment]: {m}"),
    };
    // Only the two keys this reads; the role parts are read by `part`.
    let mut t = v
        .as_table()
        .ok_or_else(|| bad("not a table".into()))?
        .clone();
    t.retain(|k, _| k == "tick" || k == "cmd");
    let h: Head = toml::Value::Table(t)
        .try_into()
        .map_err(|e: toml::de::Error| bad(e.to_string()))?;
    let c = h.cmd.to_command().map_err(bad)?;
    Ok(Some(SegmentStart {
        tick: h.tick,
        cmd: (c.n_samples > 0).then(|| Box::new(c)),
    }))
}

/// The role part `[segment.<part>]` of `file` (`None` for a run from the start; an error
/// when `[segment]` exists without the part).
pub fn part<T: serde::de::DeserializeOwned>(
    file: &RoleFile,
    part: &str,
) -> Result<Option<T>, NodeError> {
    let Some(v) = file.table().get("segment") else {
        return Ok(None);
    };
    let bad = |m: String| NodeError::Config {
        path: file.path().to_path_buf(),
        message: format!("[segment.{part}]: {m}"),
    };
    let p = v
        .get(part)
        .ok_or_else(|| bad("missing (the rig writes every role's part)".into()))?;
    p.clone()
        .try_into()
        .map(Some)
        .map_err(|e: toml::de::Error| bad(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::CommandWindow;

    #[test]
    fn command_round_trips_bit_for_bit_through_toml() {
        // Truth: the command's own bytes before and after.
        let w = CommandWindow {
            interval_j: 7,
            t_start_s: 0.1 + 0.2,
            t_end_s: 7200.000000000001,
            tau_start: 0.995,
            tau_end: 0.9950000000000001,
            tf_s: 4.35e6,
            n_samples: 17,
            final_interval: true,
            cutoff_t_s: 7200.000000000001,
        };
        let c = GuidanceCommand::sampled(Header::new(5, 5.0, 123, 9), &w, |t| {
            (t.sin() * 1e-3, (t * 0.37).cos())
        })
        .expect("valid");
        let s = CommandSnapshot::of(&c);
        let text = toml::to_string(&s).expect("toml");
        let back: CommandSnapshot = toml::from_str(&text).expect("parse");
        let c2 = back.to_command().expect("command");
        let bytes = |c: &GuidanceCommand| {
            let mut v = vec![
                c.header.tick,
                c.header.t_s.to_bits(),
                c.header.stamp_ns,
                c.header.seq,
            ];
            v.extend(c.alpha_rad.iter().chain(&c.beta_rad).map(|x| x.to_bits()));
            v.extend(
                [
                    c.t_start_s,
                    c.t_end_s,
                    c.tau_start,
                    c.tau_end,
                    c.tf_s,
                    c.cutoff_t_s,
                ]
                .map(f64::to_bits),
            );
            v.extend([
                c.interval_j,
                u64::from(c.n_samples),
                u64::from(c.final_interval),
            ]);
            v
        };
        assert_eq!(bytes(&c2), bytes(&c));
    }

    #[test]
    fn missing_part_is_named_and_no_segment_is_none() {
        let f = RoleFile::parse(b"[run]\n", std::path::Path::new("r.toml")).expect("parse");
        assert!(start(&f).expect("ok").is_none());
        assert!(part::<u64>(&f, "plant").expect("ok").is_none());
        let f = RoleFile::parse(b"[segment]\ntick = 3\n", std::path::Path::new("r.toml"))
            .expect("parse");
        let e = part::<u64>(&f, "plant").unwrap_err().to_string();
        assert!(e.contains("r.toml") && e.contains("segment.plant"), "{e}");
        let e = start(&f).unwrap_err().to_string();
        assert!(e.contains("cmd"), "{e}");
    }
}
