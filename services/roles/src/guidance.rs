//! The guidance role: online VTD-NOG ([`guidance::online::OnlineGuidance::poll`], paper
//! eqs. 23–31) behind the wire. It reads the plant states (only the one at each sampling
//! time matters: [`InputUse::WhenDue`]) and publishes the command of each interval with the
//! state's tick; in a process each update is appended to `guidance.csv`.
//!
//! **Restart** (`role_restart`, see [`RestartPoint`]): at the first sampling tick whose
//! state carries an active restart of guidance, the process writes its state before the
//! update and the state message of that tick to `RUN_DIR/restart-guidance.bin` (bincode,
//! written to a temporary file and renamed) and kills itself (SIGKILL). The rig finds the
//! file, tells the death from a crash by its generation, and starts the process again;
//! the new process restores the guidance from the file and first finishes that tick
//! ([`Role::resume`]): the same state and the same input give the same update, bit for
//! bit, so the run continues as if nothing happened.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use guidance::online::{GuidanceSnapshot, OnlineGuidance, UpdateInfo};
use guidance::tables::{self, CacheOutcome, GuidanceTables};
use ipc_types::{GuidanceCommand, PlantState, Topic};
use node::role::{CommandUse, InputUse, Role, Tick};
use node::{NodeError, RoleFile, RunSection};

use crate::record::{guidance_row, RowFile};
use crate::sections::GuidanceSection;

/// The guidance role.
pub struct GuidanceRole {
    g: OnlineGuidance,
    timeline: crate::events::Timeline,
    update: Option<UpdateInfo>,
    log: Option<RowFile>,
    /// The run folder (processes only): where a restart point goes.
    run_dir: Option<PathBuf>,
    /// The restart this process resumes from, until [`Role::resume`] takes it.
    resume: Option<RestartPoint>,
    /// Restarts so far (0 in the first process) and the `role_restart` events done.
    generation: u32,
    restarted: u64,
}

/// File of the guidance's restart point in the run folder.
pub const RESTART_FILE: &str = "restart-guidance.bin";

/// What a guidance process saves just before a scripted `role_restart` kills it: the
/// guidance state before the update of the sampling tick and the part of that tick's
/// plant state the update reads (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RestartPoint {
    /// Restarts of the run, this one included (1 for the first): the rig restarts the
    /// process only when this is one more than the restarts it has done, so a crash after a
    /// restart is still a fault.
    pub generation: u32,
    /// The `role_restart` events carried out, this one included (bit set).
    pub done: u64,
    /// \[tick\] the sampling tick.
    pub tick: u64,
    /// \[s\] its time.
    pub t_s: f64,
    /// Navigation state of that tick `[r m, ξ rad, φ rad, v_r, v_t, v_n m/s]`.
    pub nav_polar: [f64; 6],
    /// \[kg\] mass of that tick.
    pub mass_kg: f64,
    /// The event bits of that tick.
    pub events: u64,
    /// The guidance state before the update.
    pub state: GuidanceSnapshot,
}

impl RestartPoint {
    /// Writes `dir/`[`RESTART_FILE`] (a temporary file renamed over it: never half written).
    pub fn write(&self, dir: &Path) -> Result<(), NodeError> {
        let bytes = bincode::serialize(self).map_err(crate::model_err)?;
        let tmp = dir.join(format!("{RESTART_FILE}.tmp"));
        std::fs::write(&tmp, bytes)
            .and_then(|()| std::fs::rename(&tmp, dir.join(RESTART_FILE)))
            .map_err(|source| NodeError::Io { path: tmp, source })
    }

    /// Reads `dir/`[`RESTART_FILE`]: `None` when there is none; a damaged one is an error
    /// naming it.
    pub fn read(dir: &Path) -> Result<Option<Self>, String> {
        let path = dir.join(RESTART_FILE);
        match std::fs::read(&path) {
            Ok(b) => bincode::deserialize(&b)
                .map(Some)
                .map_err(|e| format!("{}: not a guidance restart point ({e})", path.display())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(format!("{}: {e}", path.display())),
        }
    }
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
            run_dir: None,
            resume: None,
            generation: 0,
            restarted: 0,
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
        let resume = RestartPoint::read(&run.run_dir).map_err(|m| NodeError::Config {
            path: run.run_dir.join(RESTART_FILE),
            message: m,
        })?;
        if let Some(p) = &resume {
            snap = Some(p.state);
            tracing::info!(
                "guidance: restart {} from the state saved at tick {} (t = {} s)",
                p.generation,
                p.tick,
                p.t_s
            );
        }
        let mut r = Self::new(Arc::new(t), &sec, timeline, snap)?;
        r.log = Some(RowFile::append(&run.run_dir.join("guidance.csv"))?);
        r.run_dir = Some(run.run_dir.clone());
        if let Some(p) = resume {
            (r.generation, r.restarted) = (p.generation, p.done);
            r.resume = Some(p);
        }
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

    /// Saves the restart point of sampling tick `t` (state `s`, restart events `restart`)
    /// and kills this process (see the [module docs](self)).
    fn restart_now(&mut self, t: &Tick, s: &PlantState, restart: u64) -> Result<(), NodeError> {
        let dir = self.run_dir.as_deref().ok_or_else(|| {
            NodeError::Model("role_restart needs the processes (no run folder in process)".into())
        })?;
        RestartPoint {
            generation: self.generation + 1,
            done: self.restarted | restart,
            tick: t.tick,
            t_s: t.t_s,
            nav_polar: s.nav_polar,
            mass_kg: s.mass_kg,
            events: s.events,
            state: self.g.save(),
        }
        .write(dir)?;
        tracing::warn!(
            "guidance: killed by a scripted role_restart at tick {} (t = {} s); state saved in {}",
            t.tick,
            t.t_s,
            dir.join(RESTART_FILE).display()
        );
        crate::events::kill_self();
        Ok(())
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
        let restart = s.events & self.timeline.restart_events(Self::ID) & !self.restarted;
        if restart != 0 && !self.g.finished() && t.t_s >= self.g.next_sampling_s() {
            self.restart_now(t, s, restart)?;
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

    fn resume(
        &mut self,
        dt_s: f64,
        tick_end: u64,
        out: &mut GuidanceCommand,
    ) -> Result<Option<Tick>, NodeError> {
        let Some(p) = self.resume.take() else {
            return Ok(None);
        };
        let mut s = PlantState {
            nav_polar: p.nav_polar,
            mass_kg: p.mass_kg,
            events: p.events,
            ..PlantState::default()
        };
        s.header.tick = p.tick;
        s.header.t_s = p.t_s;
        let t = Tick::new(p.tick, p.t_s, dt_s, tick_end, None);
        if !self.step(&t, &s, None, out)? {
            return Err(NodeError::Protocol(format!(
                "restarted guidance: no update at the saved sampling tick {}",
                p.tick
            )));
        }
        Ok(Some(t))
    }

    fn counters(&self) -> Vec<node::role::Counter> {
        vec![("guidance_updates", self.g.state().k)]
    }
}
