//! The closed loop in one process: the four roles of `roles` driven by
//! [`roles::InProcess`] over the scenario's resolved sections — the same sections the rig
//! writes into the role file of a run through the processes ([`sections`]), so both modes
//! start from the same values and step the same code in the same order
//! (`docs/architecture.md`, "Data flow per tick").

use std::path::Path;
use std::sync::Arc;

use guidance::tables::GuidanceTables;
use nalgebra::Matrix3;
use plant::{PlantConfig, PlantState};
use roles::{GuidanceSection, PlantSection, Sections};

pub use roles::{
    InProcess as ClosedLoop, LoopCheckpoint, NullSink, RunResult, Sink, TickRecord,
    CHECKPOINT_VERSION,
};

use crate::scenario::Scenario;

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

/// Rotation of the 3-2-1 Euler sequence (ψ about z, then θ about y, then φ about x):
/// R1(φ) R2(θ) R3(ψ), angles in rad.
pub fn euler_321(psi: f64, theta: f64, phi: f64) -> Matrix3<f64> {
    frames::r1(phi) * frames::r2(theta) * frames::r3(psi)
}

/// The plant configuration a run uses: the scenario's, with the fluctuation period set to
/// the guidance's nominal t_f* (eq. 54 uses t_f*).
pub fn plant_config(sc: &Scenario, tables: &GuidanceTables) -> PlantConfig {
    let mut cfg = sc.plant.clone();
    cfg.thrust.fluctuation_period_s = tables.tf_s();
    cfg
}

/// Initial truth state: the LEO of eq. 8 plus the scenario's errors; attitude = the
/// commanded attitude of the nominal control at t = 0 rotated by the Euler-angle error.
pub fn initial_state(sc: &Scenario, tables: &GuidanceTables) -> PlantState {
    let m = &sc.mission;
    let i = &sc.initial;
    let r0 = m.r_leo_m() + i.dr0_m;
    let v0 = (m.mu_m3_s2 / m.r_leo_m()).sqrt();
    let xi0 = i.xi0_deg.to_radians();
    let phi0 = i.dphi0_deg.to_radians();
    let polar = [
        r0,
        xi0,
        phi0,
        i.dv0_rtn_m_s[0],
        v0 + i.dv0_rtn_m_s[1],
        i.dv0_rtn_m_s[2],
    ];
    let u0 = tables.nominal_at(0.0).u;
    let rc = attitude::commanded_attitude(u0[0], u0[1], xi0, phi0);
    let e = i.euler_321_deg;
    let r = euler_321(e[0].to_radians(), e[1].to_radians(), e[2].to_radians()) * rc;
    let w = i.omega0_deg_s.map(f64::to_radians);
    PlantState::from_polar(0.0, &polar, sc.plant.thrust.reference_mass_kg, rows(&r), w)
}

/// \[s\] the time before which the run stops: `stop_after_days` capped by
/// `max_duration_days`, or the latter when 0.
pub fn stop_time_s(sc: &Scenario) -> f64 {
    sc.run.stop_s()
}

/// Every role's resolved section of a scenario (run folder `run_dir`): what the rig writes
/// into the role file and what the in-process driver starts from.
pub fn sections(sc: &Scenario, tables: &GuidanceTables, run_dir: &Path) -> Sections {
    let dt = sc.run.control_period_s;
    Sections {
        run: node::RunSection {
            control_period_s: dt,
            stop_t_s: stop_time_s(sc),
            record_every_ticks: ((sc.run.record_every_s / dt).round() as u64).max(1),
            mu_m3_s2: sc.mission.mu_m3_s2,
            r_geo_m: sc.mission.r_geo_m,
            run_dir: run_dir.to_path_buf(),
            wait: sc.run.wait,
            // Resolved for the processes by the rig (procs::Plan); no use in process.
            lockstep_priority: 0,
        },
        plant: PlantSection {
            config: plant_config(sc, tables),
            initial: initial_state(sc, tables),
        },
        guidance: GuidanceSection {
            mission: sc.mission,
            tables: sc.tables,
            online: sc.guidance,
        },
        attitude: sc.attitude,
        wheels: sc.wheels,
        events: roles::sections::EventsSection {
            list: sc.event.clone(),
        },
    }
}

/// The in-process run of a scenario from its start.
pub fn closed_loop(sc: &Scenario, tables: Arc<GuidanceTables>) -> anyhow::Result<ClosedLoop> {
    let s = sections(sc, &tables, Path::new(""));
    ClosedLoop::new(&s, tables, sc.run.checkpoint_at_tau)
}

/// The in-process run of a scenario continued from a checkpoint of an earlier run of it.
pub fn closed_loop_restored(
    sc: &Scenario,
    tables: Arc<GuidanceTables>,
    c: &LoopCheckpoint,
) -> anyhow::Result<ClosedLoop> {
    let s = sections(sc, &tables, Path::new(""));
    ClosedLoop::restore(&s, tables, c)
}
