//! The guidance role: online VTD-NOG ([`guidance::online::OnlineGuidance::poll`], paper
//! eqs. 23–31) behind the wire. It reads the plant states (only the one at each sampling
//! time matters: [`InputUse::WhenDue`]) and publishes the command of each interval with the
//! state's tick; in a process each update is appended to `guidance.csv`.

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
        let snap = node::segment::part::<GuidanceSnapshot>(file, "guidance")?;
        let timeline = crate::sections::timeline_of(file)?;
        let mut r = Self::new(Arc::new(t), &sec, timeline, snap)?;
        r.log = Some(RowFile::append(&run.run_dir.join("guidance.csv"))?);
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

    fn counters(&self) -> Vec<node::role::Counter> {
        vec![("guidance_updates", self.g.state().k)]
    }
}
