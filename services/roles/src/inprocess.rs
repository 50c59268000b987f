//! The in-process driver: the four roles of a run stepped in one process, in the order of
//! the lockstep protocol, with the same [`Tick`] the process loops build:
//!
//! ```text
//! tick k at t_k = k·Δt, while k < tick_end:
//!   plant.lead      → state(k)                 (navigation of the truth model)
//!   plant.after_lead                           (tick k−1's record; step k prepared)
//!   guidance.step   (state(k))  → command(k)   (at its sampling times; the command in force)
//!   attitude.step   (state(k), command)  → torque(k)
//!   wheels.step     (torque(k), command) → telemetry(k)
//!   plant.step      (telemetry(k), command)    (integrate [t_k, t_k + dt_k], ZOH)
//!   the end-of-run rule of Tick::new: the cut-off or the stop time
//! ```
//!
//! Messages are handed on as the same plain copies the wire carries, so the lockstep run
//! through the processes is bit-identical to this one by construction. The per-tick path
//! allocates nothing.

use std::sync::Arc;

use anyhow::Context;
use attitude::ControllerSnapshot;
use guidance::online::GuidanceSnapshot;
use guidance::tables::GuidanceTables;
use ipc_types::schema::{fnv1a64, FNV_OFFSET_BASIS};
use ipc_types::{GuidanceCommand, Header, PlantState, TorqueCommand, WheelTelemetry};
use node::role::{Role, RunEnd, Tick};
use node::segment::CommandSnapshot;
use plant::PlantSnapshot;
use serde::{Deserialize, Serialize};
use wheels::{Wheels, WheelsSnapshot};

use crate::attitude::AttitudeRole;
use crate::guidance::GuidanceRole;
use crate::plant::PlantRole;
use crate::record::Sink;
use crate::result::RunResult;
use crate::sections::Sections;
use crate::wheels::WheelsRole;

/// Version of [`LoopCheckpoint`]'s layout. 2: the run's [`CheckpointBasis`], and the
/// file ends with a checksum. 3: the plant's thrust-level factor.
pub const CHECKPOINT_VERSION: u32 = 3;

/// A checkpoint that cannot be used: unreadable, damaged (its checksum), of another layout,
/// or written by a run the scenario does not continue (naming what differs, with both
/// values). Bad input: `rig run` exits with 2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckpointError(pub String);

impl std::fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CheckpointError {}

/// What a run continued from a checkpoint must share with the run that wrote it (the
/// tables are checked by their key): the step, the mission and the plant configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointBasis {
    /// \[s\] `[run] control_period_s`.
    pub control_period_s: f64,
    /// `[mission]`.
    pub mission: guidance::mission::MissionParams,
    /// The plant's resolved configuration (`[plant]` of the role file).
    pub plant: plant::PlantConfig,
}

impl CheckpointBasis {
    /// The basis of a run of `s`.
    pub fn of(s: &Sections) -> Self {
        Self {
            control_period_s: s.run.control_period_s,
            mission: s.guidance.mission,
            plant: s.plant.config.clone(),
        }
    }

    /// Every value that differs between `self` (the checkpoint's) and `other` (the
    /// scenario's), as `key: checkpoint A, scenario B` with the scenario's key names
    /// (`run.control_period_s`, `mission.*`, `plant.*`).
    pub fn differences(&self, other: &Self) -> Vec<String> {
        let mut out = Vec::new();
        if self.control_period_s.to_bits() != other.control_period_s.to_bits() {
            out.push(format!(
                "run.control_period_s: checkpoint {}, scenario {}",
                self.control_period_s, other.control_period_s
            ));
        }
        diff(
            "mission",
            &as_value(&self.mission),
            &as_value(&other.mission),
            &mut out,
        );
        diff(
            "plant",
            &as_value(&self.plant),
            &as_value(&other.plant),
            &mut out,
        );
        out
    }
}

/// A configuration as a JSON value (every field a number, flag, string or table).
fn as_value<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or_else(|e| serde_json::Value::String(format!("<{e}>")))
}

/// Pushes `path: checkpoint a, scenario b` for every leaf where `a` and `b` differ.
fn diff(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value as V;
    match (a, b) {
        (V::Object(x), V::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            let none = V::String("(none)".into());
            for k in keys {
                let (va, vb) = (x.get(k).unwrap_or(&none), y.get(k).unwrap_or(&none));
                diff(&format!("{path}.{k}"), va, vb, out);
            }
        }
        (x, y) if x == y => {}
        (x, y) => out.push(format!("{path}: checkpoint {x}, scenario {y}")),
    }
}

/// Everything a run needs to continue bit for bit from the start of a tick: every role's
/// snapshot and the command in force.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopCheckpoint {
    /// [`CHECKPOINT_VERSION`].
    pub version: u32,
    /// Key of the guidance tables the run used (a checkpoint is refused with other tables).
    pub tables_key: u64,
    /// What the continuing run must share with this one.
    pub basis: CheckpointBasis,
    /// Next tick index.
    pub tick: u64,
    /// Truth plant.
    pub plant: PlantSnapshot,
    /// Online guidance.
    pub guidance: GuidanceSnapshot,
    /// The command in force.
    pub cmd: CommandSnapshot,
    /// Attitude controller.
    pub controller: ControllerSnapshot,
    /// Wheels.
    pub wheels: WheelsSnapshot,
}

impl LoopCheckpoint {
    /// Writes the checkpoint: bincode (exact bits), then the FNV-1a checksum of those
    /// bytes (`ipc_types::schema::fnv1a64`, little endian).
    pub fn write(&self, path: &std::path::Path) -> anyhow::Result<()> {
        let mut bytes = bincode::serialize(self)?;
        let sum = fnv1a64(FNV_OFFSET_BASIS, &bytes);
        bytes.extend_from_slice(&sum.to_le_bytes());
        std::fs::write(path, bytes).with_context(|| format!("{}", path.display()))
    }

    /// Reads a checkpoint written by [`Self::write`]: its layout version, then its
    /// checksum, then its content; each refusal is a [`CheckpointError`] naming the file.
    pub fn read(path: &std::path::Path) -> anyhow::Result<Self> {
        let refuse = |m: String| CheckpointError(format!("checkpoint {}: {m}", path.display()));
        let bytes = std::fs::read(path).map_err(|e| refuse(e.to_string()))?;
        Ok(Self::from_bytes(&bytes).map_err(refuse)?)
    }

    /// [`Self::read`] of a file's bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        const SUM: usize = std::mem::size_of::<u64>();
        if bytes.len() < 4 + SUM {
            return Err(format!("{} bytes: not a checkpoint file", bytes.len()));
        }
        let version = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
        if version != CHECKPOINT_VERSION {
            return Err(format!(
                "layout version {version} (this build reads {CHECKPOINT_VERSION}): write it again with this build"
            ));
        }
        let (body, tail) = bytes.split_at(bytes.len() - SUM);
        let mut stored = [0u8; SUM];
        stored.copy_from_slice(tail);
        let (stored, computed) = (u64::from_le_bytes(stored), fnv1a64(FNV_OFFSET_BASIS, body));
        if stored != computed {
            return Err(format!(
                "checksum {stored:016x}, its content hashes to {computed:016x}: the file is damaged"
            ));
        }
        bincode::deserialize(body).map_err(|e| format!("not a checkpoint file ({e})"))
    }

    /// Refuses the checkpoint for a run of `basis` over tables with key `tables_key` when
    /// it was written by a run this one does not continue: names every value that differs
    /// (step, mission, plant configuration) with both values, else the tables' keys.
    pub fn check_fits(
        &self,
        basis: &CheckpointBasis,
        tables_key: u64,
    ) -> Result<(), CheckpointError> {
        let mut d = self.basis.differences(basis);
        if d.is_empty() && self.tables_key != tables_key {
            d.push(format!(
                "guidance tables: checkpoint {:016x}, scenario {tables_key:016x}",
                self.tables_key
            ));
        }
        if d.is_empty() {
            return Ok(());
        }
        const SHOWN: usize = 4;
        let more = d.len().saturating_sub(SHOWN);
        d.truncate(SHOWN);
        let tail = if more > 0 {
            format!(" (and {more} more)")
        } else {
            String::new()
        };
        Err(CheckpointError(format!(
            "written by a run this scenario does not continue: {}{tail}",
            d.join("; ")
        )))
    }
}

/// The four roles of one run in one process.
pub struct InProcess {
    /// Truth plant.
    pub plant: PlantRole,
    /// Online guidance.
    pub guidance: GuidanceRole,
    /// Attitude controller.
    pub attitude: AttitudeRole,
    /// Wheels (the emulator).
    pub wheels: WheelsRole<Wheels>,
    /// The command in force.
    pub cmd: Box<GuidanceCommand>,
    /// Next tick index.
    pub tick: u64,
    tick_end: u64,
    dt: f64,
    checkpoint_tau: f64,
    checkpoint_done: bool,
    tables_key: u64,
    basis: CheckpointBasis,
}

impl InProcess {
    /// The run of `sections` over `tables` from its start; a checkpoint is offered to the
    /// sink at the first sampling time with τ ≥ `checkpoint_at_tau` (0: none).
    pub fn new(
        s: &Sections,
        tables: Arc<GuidanceTables>,
        checkpoint_at_tau: f64,
    ) -> anyhow::Result<Self> {
        Self::build(s, tables, checkpoint_at_tau, None)
    }

    /// The run of `sections` continued from `c` (a segment of a longer run).
    pub fn restore(
        s: &Sections,
        tables: Arc<GuidanceTables>,
        c: &LoopCheckpoint,
    ) -> anyhow::Result<Self> {
        let key = guidance::tables::cache_key(&tables.params, &tables.options);
        c.check_fits(&CheckpointBasis::of(s), key)?;
        Self::build(s, tables, 0.0, Some(c))
    }

    fn build(
        s: &Sections,
        tables: Arc<GuidanceTables>,
        checkpoint_at_tau: f64,
        c: Option<&LoopCheckpoint>,
    ) -> anyhow::Result<Self> {
        let tables_key = guidance::tables::cache_key(&tables.params, &tables.options);
        let timeline = crate::events::Timeline::new(&s.events.list)?;
        if timeline.kills_a_role() {
            anyhow::bail!("a role_kill event needs the processes (run without --inprocess)");
        }
        if timeline.delays_a_link() {
            anyhow::bail!("a link_delay event needs the processes in real time");
        }
        if c.is_some() && !timeline.is_empty() {
            anyhow::bail!("a run with scripted events cannot continue from a checkpoint (the events' state is not in it)");
        }
        let wheels = match c {
            Some(c) => Wheels::restore(&s.wheels, &c.wheels).context("wheels checkpoint")?,
            None => Wheels::new(&s.wheels).context("wheels")?,
        };
        let cmd = match c {
            Some(c) => c.cmd.to_command().map_err(anyhow::Error::msg)?,
            None => GuidanceCommand::ZERO,
        };
        Ok(Self {
            plant: PlantRole::new(&s.plant, &s.run, timeline.clone(), c.map(|c| &c.plant))
                .context("plant")?,
            guidance: GuidanceRole::new(
                tables,
                &s.guidance,
                timeline.clone(),
                c.map(|c| c.guidance),
            )
            .context("guidance")?,
            attitude: AttitudeRole::new(s.attitude, timeline.clone(), c.map(|c| &c.controller))
                .context("attitude")?,
            wheels: WheelsRole::new(wheels, timeline),
            cmd: Box::new(cmd),
            tick: c.map_or(0, |c| c.tick),
            tick_end: node::lockstep::tick_end(s.run.stop_t_s, s.run.control_period_s),
            dt: s.run.control_period_s,
            checkpoint_tau: checkpoint_at_tau,
            checkpoint_done: c.is_some(),
            tables_key,
            basis: CheckpointBasis::of(s),
        })
    }

    /// The run at the start of its next tick.
    pub fn save(&self) -> LoopCheckpoint {
        LoopCheckpoint {
            version: CHECKPOINT_VERSION,
            tables_key: self.tables_key,
            basis: self.basis.clone(),
            tick: self.tick,
            plant: self.plant.save(),
            guidance: self.guidance.save(),
            cmd: CommandSnapshot::of(&self.cmd),
            controller: self.attitude.save(),
            wheels: self.wheels.model().save(),
        }
    }

    /// Runs to the cut-off (τ = 1) or the stop time, feeding `sink`.
    pub fn run(&mut self, sink: &mut dyn Sink) -> anyhow::Result<RunResult> {
        let wall = std::time::Instant::now();
        let mut state = PlantState::default();
        let mut next_cmd = GuidanceCommand::ZERO;
        let mut torque = TorqueCommand::default();
        let mut telemetry = WheelTelemetry::default();
        let mut have_cmd = self.cmd.n_samples > 0;
        let mut reached_cutoff = false;
        let mut seq = 0u64;
        while self.tick < self.tick_end {
            let (k, t) = (self.tick, node::tick_time_s(self.tick, self.dt));
            if !self.checkpoint_done
                && self.checkpoint_tau > 0.0
                && t >= self.guidance.model().next_sampling_s()
                && self.guidance.model().state().tau_next >= self.checkpoint_tau
            {
                self.checkpoint_done = true;
                sink.checkpoint(&self.save())?;
            }
            let stamp = |h: &mut Header, seq: &mut u64| {
                *h = Header::new(k, t, 0, *seq);
                *seq += 1;
            };
            self.plant
                .lead(&Tick::new(k, t, self.dt, self.tick_end, None), &mut state)?;
            stamp(&mut state.header, &mut seq);
            self.plant.after_lead()?;
            if let Some(r) = self.plant.take_record() {
                sink.tick(&r)?; // the last tick's, finished after this one's lead
            }
            for (tr, e) in self.plant.take_transitions() {
                sink.event(&tr, e)?;
            }
            let free = Tick::new(k, t, self.dt, self.tick_end, None);
            if self.guidance.step(&free, &state, None, &mut next_cmd)? {
                *self.cmd = next_cmd;
                stamp(&mut self.cmd.header, &mut seq);
                have_cmd = true;
                if let Some(info) = self.guidance.take_update() {
                    sink.interval(&info)?;
                }
            }
            let cmd = have_cmd.then_some(&*self.cmd);
            let tk = Tick::new(k, t, self.dt, self.tick_end, cmd);
            self.attitude.step(&tk, &state, cmd, &mut torque)?;
            stamp(&mut torque.header, &mut seq);
            self.wheels.step(&tk, &torque, cmd, &mut telemetry)?;
            stamp(&mut telemetry.header, &mut seq);
            self.plant.step(&tk, &telemetry, cmd, &mut state)?;
            self.tick += 1;
            if tk.last {
                reached_cutoff = tk.cutoff;
                break;
            }
        }
        self.plant.finish(&RunEnd {
            reached_cutoff,
            ticks: self.tick,
            wall_s: wall.elapsed().as_secs_f64(),
        })?;
        if let Some(r) = self.plant.take_record() {
            sink.tick(&r)?; // the last tick's
        }
        self.plant
            .result()
            .cloned()
            .context("the plant wrote no result")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn basis() -> CheckpointBasis {
        CheckpointBasis {
            control_period_s: 1.0,
            mission: guidance::mission::MissionParams::default(),
            plant: plant::PlantConfig::default(),
        }
    }

    #[test]
    fn a_basis_names_every_value_that_differs_with_both_values() {
        let a = basis();
        assert!(a.differences(&a.clone()).is_empty());
        let mut b = basis();
        b.control_period_s = 0.5;
        b.mission.n0_m_s2 = 1.96e-3;
        b.plant.thrust.exhaust_velocity_m_s = 25_000.0;
        b.plant.gravity_gradient = true;
        let n0 = a.mission.n0_m_s2;
        let c = a.plant.thrust.exhaust_velocity_m_s;
        assert_eq!(
            a.differences(&b),
            vec![
                "run.control_period_s: checkpoint 1, scenario 0.5".to_string(),
                format!("mission.n0_m_s2: checkpoint {n0}, scenario 0.00196"),
                "plant.gravity_gradient: checkpoint false, scenario true".to_string(),
                format!(
                    "plant.thrust.exhaust_velocity_m_s: checkpoint {}, scenario 25000.0",
                    serde_json::json!(c)
                ),
            ]
        );
    }

    #[test]
    fn bytes_of_another_layout_damaged_or_too_short_are_refused_naming_why() {
        let e = LoopCheckpoint::from_bytes(&[1, 2]).unwrap_err();
        assert_eq!(e, "2 bytes: not a checkpoint file");
        let mut v1 = 1u32.to_le_bytes().to_vec();
        v1.extend_from_slice(&[0; 64]);
        let e = LoopCheckpoint::from_bytes(&v1).unwrap_err();
        assert!(
            e.starts_with("layout version 1 (this build reads 3)"),
            "{e}"
        );
        // The right version, a body, and a checksum that is not the body's.
        let mut bytes = CHECKPOINT_VERSION.to_le_bytes().to_vec();
        bytes.extend_from_slice(&[7; 40]);
        let sum = fnv1a64(FNV_OFFSET_BASIS, &bytes);
        bytes.extend_from_slice(&(sum ^ 1).to_le_bytes());
        let e = LoopCheckpoint::from_bytes(&bytes).unwrap_err();
        assert_eq!(
            e,
            format!(
                "checksum {:016x}, its content hashes to {sum:016x}: the file is damaged",
                sum ^ 1
            )
        );
        // With its own checksum the body is read (and is not a checkpoint).
        let n = bytes.len() - 8;
        bytes[n..].copy_from_slice(&sum.to_le_bytes());
        let e = LoopCheckpoint::from_bytes(&bytes).unwrap_err();
        assert!(e.starts_with("not a checkpoint file"), "{e}");
    }
}
