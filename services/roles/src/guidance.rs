//! The guidance role: online VTD-NOG ([`guidance::online::OnlineGuidance::poll`], paper
//! eqs. 23–31) behind the wire. It reads the plant states (only the one at each sampling
//! time matters: [`InputUse::WhenDue`]) and publishes the command of each interval with the
//! state's tick; in a process each update is appended to `guidance.csv`.
//!
//! **Restart** (`role_restart`, [`crate::restart`]): at the first sampling tick whose
//! state carries an active restart of guidance, the process saves its state before the
//! update and the part of that tick's state the update reads ([`GuidanceResume`]) and
//! kills itself; the restarted process restores the guidance from it and first finishes
//! that tick ([`Role::resume`]): the same state and the same input give the same update,
//! bit for bit, so the run continues as if nothing happened.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use guidance::online::{GuidanceSnapshot, OnlineGuidance, UpdateInfo};
use guidance::tables::{self, CacheOutcome, GuidanceTables};
use ipc_types::{GuidanceCommand, PlantState, Topic};
use node::lockstep::CommandSlot;
use node::role::{CommandUse, InputUse, Role, Tick};
use node::{NodeError, RoleFile, RunSection};

use crate::record::{guidance_row, RowFile};
use crate::restart::Restarter;
use crate::sections::GuidanceSection;

/// The guidance role.
pub struct GuidanceRole {
    g: OnlineGuidance,
    timeline: crate::events::Timeline,
    update: Option<UpdateInfo>,
    log: Option<RowFile>,
    /// Scripted restarts: done, where the point goes, the point this process resumes from.
    restart: Restarter<GuidanceResume>,
    /// Event bits of the last state read.
    last_events: u64,
}

/// The guidance's part of its restart point ([`crate::restart`]): the guidance state
/// before the update of the sampling tick and the part of that tick's plant state the
/// update reads.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GuidanceResume {
    /// Navigation state of that tick `[r m, ξ rad, φ rad, v_r, v_t, v_n m/s]`.
    pub nav_polar: [f64; 6],
    /// \[kg\] mass of that tick.
    pub mass_kg: f64,
    /// The event bits of that tick.
    pub events: u64,
    /// The guidance state before the update.
    pub state: GuidanceSnapshot,
}

/// The table cache folder: `dir`, else `$HIL_RIG_CACHE`, else `./cache`.
pub fn cache_dir(dir: Option<&Path>) -> PathBuf {
    dir.map(Path::to_path_buf)
        .or_else(|| std::env::var_os("HIL_RIG_CACHE").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("cache"))
}

impl GuidanceRole {
    /// The role over `tables`, at the start or restored from `snapshot`.
    pub fn new(
        tables: Arc<GuidanceTables>,
        sec: &GuidanceSection,
        timeline: crate::events::Timeline,
        snapshot: Option<GuidanceSnapshot>,
    ) -> Result<Self, NodeError> {
        let g = match snapshot {
            Some(st) => OnlineGuidance::restore(tables, sec.online, st)
                .map_err(|e| NodeError::Model(format!("guidance segment state: {e}")))?,
            None => OnlineGuidance::new(tables, sec.online),
        };
        Ok(Self {
            g,
            timeline,
            update: None,
            log: None,
            restart: Restarter::in_process(ipc_types::Role::Guidance),
            last_events: 0,
        })
    }

    /// The role of the `guidance` process: tables from the cache in `cache` (computed there
    /// when missing), the segment part of the role file, updates appended to `guidance.csv`.
    pub fn from_role_file(
        file: &RoleFile,
        run: &RunSection,
        cache: &Path,
    ) -> Result<Self, NodeError> {
        let sec: GuidanceSection = file.section("guidance")?;
        let (t, outcome, path) =
            tables::load_or_compute(cache, &sec.mission, &sec.tables).map_err(crate::model_err)?;
        if let CacheOutcome::Miss { reason } = outcome {
            tracing::warn!(
                "guidance: computed the tables into {}{}",
                path.display(),
                reason.map(|r| format!(" ({r})")).unwrap_or_default()
            );
        }
        let mut snap = node::segment::part::<GuidanceSnapshot>(file, "guidance")?;
        let timeline = crate::sections::timeline_of(file)?;
        // A restart point in the run folder: this process is a restarted one.
        let restart =
            Restarter::<GuidanceResume>::from_run_dir(ipc_types::Role::Guidance, &run.run_dir)?;
        if let Some(p) = restart.resuming() {
            snap = Some(p.state.state);
        }
        let mut r = Self::new(Arc::new(t), &sec, timeline, snap)?;
        r.log = Some(RowFile::append(&run.run_dir.join("guidance.csv"))?);
        r.restart = restart;
        Ok(r)
    }

    /// The online guidance.
    pub fn model(&self) -> &OnlineGuidance {
        &self.g
    }

    /// The update of the last step, if there was one (taken).
    pub fn take_update(&mut self) -> Option<UpdateInfo> {
        self.update.take()
    }

    /// Saves the guidance state (for a checkpoint).
    pub fn save(&self) -> GuidanceSnapshot {
        self.g.save()
    }
}

impl Role for GuidanceRole {
    const ID: ipc_types::Role = ipc_types::Role::Guidance;
    const INPUT_TOPIC: Topic = Topic::PlantState;
    const OUTPUT_TOPIC: Topic = Topic::GuidanceCommand;
    const COMMAND: CommandUse = CommandUse::Ignore;
    const INPUT: InputUse = InputUse::WhenDue;
    type Input = PlantState;
    type Output = GuidanceCommand;

    fn step(
        &mut self,
        t: &Tick,
        s: &PlantState,
        _cmd: Option<&GuidanceCommand>,
        out: &mut GuidanceCommand,
    ) -> Result<bool, NodeError> {
        crate::events::kill_if_scripted(&self.timeline, s.events, Self::ID);
        self.last_events = s.events;
        let restart = self.restart.pending(&self.timeline, s.events);
        if restart != 0 && !self.g.finished() && t.t_s >= self.g.next_sampling_s() {
            let part = GuidanceResume {
                nav_polar: s.nav_polar,
                mass_kg: s.mass_kg,
                events: s.events,
                state: self.g.save(),
            };
            self.restart.restart_now(restart, t.tick, t.t_s, part)?;
        }
        let info = if self.timeline.holds_guidance(s.events) {
            self.g.poll_open_loop(t.t_s, out)
        } else {
            self.g.poll(t.t_s, &s.nav_polar, s.mass_kg, out)
        }
        .map_err(|e| NodeError::Model(format!("guidance at t = {} s: {e}", t.t_s)))?;
        let Some(info) = info else {
            return Ok(false);
        };
        match self.log.as_mut() {
            Some(f) => f.write(guidance_row, &info)?,
            None => self.update = Some(info),
        }
        Ok(true)
    }

    fn due_s(&self) -> Option<f64> {
        (!self.g.finished()).then(|| self.g.next_sampling_s())
    }

    /// The wait for the next state after a state whose events hold a `role_restart` (of
    /// attitude: the chain stops while it restarts).
    fn awaits_restart(&self, _s: Option<&PlantState>) -> bool {
        self.last_events != 0 && self.timeline.restart_at_hand(self.last_events)
    }

    fn resume(
        &mut self,
        dt_s: f64,
        tick_end: u64,
        _cmd: &mut CommandSlot,
        out: &mut GuidanceCommand,
    ) -> Result<Option<Tick>, NodeError> {
        let Some(p) = self.restart.take_resume() else {
            return Ok(None);
        };
        let mut s = PlantState {
            nav_polar: p.state.nav_polar,
            mass_kg: p.state.mass_kg,
            events: p.state.events,
            ..PlantState::default()
        };
        s.header.tick = p.head.tick;
        s.header.t_s = p.head.t_s;
        let t = Tick::new(p.head.tick, p.head.t_s, dt_s, tick_end, None);
        if !self.step(&t, &s, None, out)? {
            return Err(NodeError::Protocol(format!(
                "restarted guidance: no update at the saved sampling tick {}",
                p.head.tick
            )));
        }
        Ok(Some(t))
    }

    fn counters(&self) -> Vec<node::role::Counter> {
        vec![("guidance_updates", self.g.state().k)]
    }
}
