//! The in-process driver: the four roles of a run stepped in one process, in the order of
//! the lockstep protocol, with the same [`Tick`] the process loops build:
//!
//! ```text
//! tick k at t_k = k·Δt, while k < tick_end:
//!   plant.lead      → state(k)                 (navigation of the truth model)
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

use anyhow::{bail, Context};
use attitude::ControllerSnapshot;
use guidance::online::GuidanceSnapshot;
use guidance::tables::GuidanceTables;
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

/// Version of [`LoopCheckpoint`]'s layout.
pub const CHECKPOINT_VERSION: u32 = 1;

/// Everything a run needs to continue bit for bit from the start of a tick: every role's
/// snapshot and the command in force.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopCheckpoint {
    /// [`CHECKPOINT_VERSION`].
    pub version: u32,
    /// Key of the guidance tables the run used (a checkpoint is refused with other tables).
    pub tables_key: u64,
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
    /// Writes the checkpoint (bincode, exact bits).
    pub fn write(&self, path: &std::path::Path) -> anyhow::Result<()> {
        let bytes = bincode::serialize(self)?;
        std::fs::write(path, bytes).with_context(|| format!("{}", path.display()))
    }

    /// Reads a checkpoint written by [`Self::write`].
    pub fn read(path: &std::path::Path) -> anyhow::Result<Self> {
        let bytes =
            std::fs::read(path).with_context(|| format!("checkpoint {}", path.display()))?;
        let c: Self = bincode::deserialize(&bytes)
            .with_context(|| format!("checkpoint {}: not a checkpoint file", path.display()))?;
        if c.version != CHECKPOINT_VERSION {
            bail!(
                "checkpoint {}: version {} (this build reads {CHECKPOINT_VERSION})",
                path.display(),
                c.version
            );
        }
        Ok(c)
    }

    /// Refuses a checkpoint written with other tables than `tables`.
    pub fn check_tables(&self, tables: &GuidanceTables) -> anyhow::Result<()> {
        let key = guidance::tables::cache_key(&tables.params, &tables.options);
        if self.tables_key != key {
            bail!(
                "checkpoint was written with guidance tables {:016x}, this scenario uses {key:016x}",
                self.tables_key
            );
        }
        Ok(())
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
        c.check_tables(&tables)?;
        Self::build(s, tables, 0.0, Some(c))
    }

    fn build(
        s: &Sections,
        tables: Arc<GuidanceTables>,
        checkpoint_at_tau: f64,
        c: Option<&LoopCheckpoint>,
    ) -> anyhow::Result<Self> {
        let tables_key = guidance::tables::cache_key(&tables.params, &tables.options);
        let wheels = match c {
            Some(c) => Wheels::restore(&s.wheels, &c.wheels).context("wheels checkpoint")?,
            None => Wheels::new(&s.wheels).context("wheels")?,
        };
        let cmd = match c {
            Some(c) => c.cmd.to_command().map_err(anyhow::Error::msg)?,
            None => GuidanceCommand::ZERO,
        };
        Ok(Self {
            plant: PlantRole::new(&s.plant, &s.run, c.map(|c| &c.plant)).context("plant")?,
            guidance: GuidanceRole::new(tables, &s.guidance, c.map(|c| c.guidance))
                .context("guidance")?,
            attitude: AttitudeRole::new(s.attitude, c.map(|c| &c.controller))
                .context("attitude")?,
            wheels: WheelsRole::new(wheels),
            cmd: Box::new(cmd),
            tick: c.map_or(0, |c| c.tick),
            tick_end: node::lockstep::tick_end(s.run.stop_t_s, s.run.control_period_s),
            dt: s.run.control_period_s,
            checkpoint_tau: checkpoint_at_tau,
            checkpoint_done: c.is_some(),
            tables_key,
        })
    }

    /// The run at the start of its next tick.
    pub fn save(&self) -> LoopCheckpoint {
        LoopCheckpoint {
            version: CHECKPOINT_VERSION,
            tables_key: self.tables_key,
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
            if let Some(r) = self.plant.take_record() {
                sink.tick(&r)?;
            }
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
        self.plant
            .result()
            .cloned()
            .context("the plant wrote no result")
    }
}
