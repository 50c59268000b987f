//! The truth plant flies the mission's thrust (issue 12, item 10): a scenario that sets only
//! `[mission] n0_m_s2` (here 2e-4 g0, g0 = 9.8 m/s² as in `frames::consts::N0_M_S2`, twice
//! the paper's thrust) gets the same thrust level in `[plant.thrust]`, so the closed loop
//! reaches GEO at the guidance's time of flight, about 25.19 d, with the paper-class final
//! errors. Before, the plant kept its default 1e-4 g0 and flew a different transfer.
//!
//! The tables of this mission are computed once (a few seconds) into the shared cache,
//! `<workspace>/cache`, the folder `closed_loop.rs` and the end-to-end tests use.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use guidance::tables;
use rig::closed_loop::NullSink;
use rig::scenario::Scenario;

fn cache_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cache")
}

#[test]
fn a_mission_only_thrust_of_2e_4_g0_is_flown_by_the_plant_and_reaches_geo_in_25_19_days() {
    let n0: f64 = 2e-4 * 9.8;
    let sc = Scenario::parse(
        &format!("[mission]\nn0_m_s2 = {n0:?}\n"),
        Path::new("mission-only.toml"),
    )
    .unwrap();
    assert_eq!(sc.plant.thrust.n0_m_s2.to_bits(), n0.to_bits());
    assert_eq!(sc.plant.thrust.exhaust_velocity_m_s, sc.mission.c_m_s);
    let resolved = sc.resolved_toml().unwrap();
    assert!(resolved.contains(" # from [mission] n0_m_s2"), "{resolved}");

    let (t, _, _) = tables::load_or_compute(&cache_dir(), &sc.mission, &sc.tables).unwrap();
    let r = rig::closed_loop::closed_loop(&sc, Arc::new(t))
        .unwrap()
        .run(&mut NullSink)
        .unwrap();
    assert!(r.reached_tau1, "{r:?}");
    assert!((r.tf_days - 25.19).abs() < 0.01, "t_f {} d", r.tf_days);
    assert!(r.dr_km.abs() < 0.005, "dr {} km", r.dr_km);
    assert!(r.dvr_m_s.abs() < 0.1 && r.dvt_m_s.abs() < 0.1, "{r:?}");
}
