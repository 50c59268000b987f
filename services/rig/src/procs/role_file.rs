//! The role file `<run>/roles.toml`: what each of the four processes is told about the run
//! (the resolved scenario, split by role), the tick range, and its writing with a
//! read-back check.

use std::fs;
use std::path::Path;

use anyhow::{bail, Context};
use node::config::role_file_hash;
use node::RunSection;
use serde::{Deserialize, Serialize};

use crate::closed_loop::LoopCheckpoint;
use crate::scenario::{RunModeConfig, Scenario};

/// The role file's sections as the rig writes them (each process reads its own with its
/// library's types; see `node::config`).
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct RoleFileOut {
    /// Common run settings.
    pub run: RunSection,
    /// The plant's configuration and initial state.
    pub plant: PlantSection,
    /// Guidance: mission, table options, online settings.
    pub guidance: GuidanceSection,
    /// PD-RM settings.
    pub attitude: attitude::AttitudeConfig,
    /// Wheel model settings.
    pub wheels: wheels::WheelsConfig,
    /// The scripted events (absent: none).
    #[serde(
        default,
        skip_serializing_if = "roles::sections::EventsSection::is_empty"
    )]
    pub events: roles::sections::EventsSection,
    /// Real-time runs only: time scale and the scenario's `[realtime]` settings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<node::realtime::RealtimeSection>,
    /// Segments only (`--from-checkpoint`): every role's part of the checkpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segment: Option<SegmentOut>,
}

/// `[segment]` of the role file: a checkpoint split by role (see `node::segment`).
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct SegmentOut {
    /// First tick of the segment.
    pub tick: u64,
    /// The command in force at that tick.
    pub cmd: node::segment::CommandSnapshot,
    /// Truth plant.
    pub plant: plant::PlantSnapshot,
    /// Online guidance.
    pub guidance: guidance::online::GuidanceSnapshot,
    /// Attitude controller.
    pub attitude: attitude::ControllerSnapshot,
    /// Wheels.
    pub wheels: wheels::WheelsSnapshot,
}

impl SegmentOut {
    /// Splits a checkpoint written by an earlier run of the scenario of `roles` whose
    /// tables are `tables` (refused as the in-process segment refuses it:
    /// `LoopCheckpoint::check_fits`).
    pub fn of(
        c: &LoopCheckpoint,
        roles: &RoleFileOut,
        tables: &guidance::tables::GuidanceTables,
    ) -> anyhow::Result<Self> {
        if !roles.events.is_empty() {
            bail!("a run with scripted events cannot continue from a checkpoint (the events' state is not in it)");
        }
        let key = guidance::tables::cache_key(&tables.params, &tables.options);
        let basis = roles::CheckpointBasis {
            control_period_s: roles.run.control_period_s,
            mission: roles.guidance.mission,
            plant: roles.plant.config.clone(),
        };
        c.check_fits(&basis, key)?;
        Ok(Self {
            tick: c.tick,
            cmd: c.cmd.clone(),
            plant: c.plant,
            guidance: c.guidance,
            attitude: c.controller,
            wheels: c.wheels.clone(),
        })
    }
}

pub use crate::closed_loop::stop_time_s;
pub use node::lockstep::tick_end;
pub use roles::{GuidanceSection, PlantSection};

/// The resolved role file of a scenario (run folder `run_dir`, absolute).
pub fn role_file(
    sc: &Scenario,
    tables: &guidance::tables::GuidanceTables,
    run_dir: &Path,
) -> RoleFileOut {
    let s = crate::closed_loop::sections(sc, tables, run_dir);
    RoleFileOut {
        run: s.run,
        plant: s.plant,
        guidance: s.guidance,
        attitude: s.attitude,
        wheels: s.wheels,
        events: s.events,
        realtime: (sc.run.mode == RunModeConfig::Realtime).then(|| {
            node::realtime::RealtimeSection {
                time_scale: sc.run.time_scale,
                config: sc.realtime.clone(),
                across_link: false,
            }
        }),
        segment: None,
    }
}

/// Writes `roles` as TOML to `path` and checks that it reads back equal (every `f64`
/// exactly); returns the file's hash.
pub fn write_role_file(roles: &RoleFileOut, path: &Path) -> anyhow::Result<u64> {
    let text = toml::to_string(roles).context("serialising the role file")?;
    let back: RoleFileOut = toml::from_str(&text).context("reading the role file back")?;
    if &back != roles {
        bail!("the role file does not read back equal (a value TOML cannot carry exactly)");
    }
    fs::write(path, &text).with_context(|| path.display().to_string())?;
    Ok(role_file_hash(text.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procs::tests::gp;
    use node::tick_time_s;
    use node::ROLE_FILE_NAME;

    #[test]
    fn tick_end_is_the_first_tick_at_or_after_the_stop_time() {
        // Truth: the plant's check `tick_time_s(k, dt) >= stop_t`, evaluated by brute force.
        for (stop, dt) in [
            (8640.0, 1.0),
            (8640.5, 1.0),
            (0.0, 1.0),
            (1.0, 0.1),
            (0.3, 0.1),
            (0.30000000000000004, 0.1),
            (60.0 * 86400.0, 1.0),
            (123.456, 0.25),
        ] {
            let k = tick_end(stop, dt);
            assert!(tick_time_s(k, dt) >= stop, "{stop} {dt}");
            assert!(k == 0 || tick_time_s(k - 1, dt) < stop, "{stop} {dt}");
        }
    }

    #[test]
    fn the_role_file_carries_every_value_of_the_gp_scenario_exactly() {
        // Truth: the resolved values themselves (PartialEq after the TOML round trip inside
        // write_role_file, and the initial state's bits here).
        let (sc, tables) = gp();
        let dir = std::env::temp_dir().join(format!("rig-roles-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let roles = role_file(&sc, &tables, &dir);
        let path = dir.join(ROLE_FILE_NAME);
        let hash = write_role_file(&roles, &path).expect("written");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(hash, role_file_hash(text.as_bytes()));
        let back: RoleFileOut = toml::from_str(&text).expect("parse");
        let bits = |s: &plant::PlantState| -> Vec<u64> {
            let mut v = vec![s.t_s.to_bits(), s.mass_kg.to_bits()];
            v.extend(s.r_eci_m.iter().chain(&s.v_eci_m_s).map(|x| x.to_bits()));
            v.extend(s.dcm_body_eci.iter().flatten().map(|x| x.to_bits()));
            v.extend(s.omega_b_rad_s.iter().map(|x| x.to_bits()));
            v
        };
        assert_eq!(bits(&back.plant.initial), bits(&roles.plant.initial));
        assert_eq!(back, roles);
        assert_eq!(roles.run.record_every_ticks, 600);
        assert_eq!(roles.run.stop_t_s, 60.0 * frames::consts::DAY_S);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
