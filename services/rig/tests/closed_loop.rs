//! Closed-loop checks in one process (issue 3): the GP case against the paper's Table 1
//! and the bounds, open loop for comparison, integrator step halving, determinism,
//! the truth plant flying the nominal open loop against the guidance's own model, and
//! attitude convergence from 10° / 10°/s.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use guidance::online::UpdateInfo;
use guidance::tables::{self, GuidanceTables};
use plant::{Plant, PlantConfig, PlantState, ThrustPointing};
use rig::closed_loop::{self, LoopCheckpoint, NullSink, RunResult, Sink, TickRecord};
use rig::scenario::Scenario;

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios")
}

fn cache_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cache")
}

fn gp() -> Scenario {
    Scenario::load(&scenarios().join("gp.toml")).unwrap()
}

fn tables_for(sc: &Scenario) -> Arc<GuidanceTables> {
    static T: OnceLock<Arc<GuidanceTables>> = OnceLock::new();
    let t = T.get_or_init(|| {
        Arc::new(
            tables::load_or_compute(&cache_dir(), &sc.mission, &sc.tables)
                .unwrap()
                .0,
        )
    });
    assert_eq!(t.params, sc.mission);
    t.clone()
}

fn run(sc: &Scenario) -> RunResult {
    closed_loop::closed_loop(sc, tables_for(sc))
        .unwrap()
        .run(&mut NullSink)
        .unwrap()
}

struct CheckpointSink(Option<LoopCheckpoint>);

impl Sink for CheckpointSink {
    fn tick(&mut self, _r: &TickRecord) -> anyhow::Result<()> {
        Ok(())
    }
    fn interval(&mut self, _info: &UpdateInfo) -> anyhow::Result<()> {
        Ok(())
    }
    fn checkpoint(&mut self, c: &LoopCheckpoint) -> anyhow::Result<()> {
        self.0 = Some(c.clone());
        Ok(())
    }
}

/// The full GP run, with a checkpoint taken at τ = 0.995 (taking it changes nothing).
fn gp_full() -> &'static (RunResult, LoopCheckpoint) {
    static R: OnceLock<(RunResult, LoopCheckpoint)> = OnceLock::new();
    R.get_or_init(|| {
        let mut sc = gp();
        sc.run.checkpoint_at_tau = 0.995;
        let mut sink = CheckpointSink(None);
        let r = closed_loop::closed_loop(&sc, tables_for(&sc))
            .unwrap()
            .run(&mut sink)
            .unwrap();
        (r, sink.0.expect("checkpoint at tau 0.995"))
    })
}

fn gp_result() -> &'static RunResult {
    &gp_full().0
}

/// A segment started from the checkpoint (file round trip included) ends bit-identical to
/// the uninterrupted run: the basis of real-time segments of the final approach.
#[test]
fn segment_from_checkpoint_is_bit_identical() {
    let (full, ck) = gp_full();
    let path = std::env::temp_dir().join(format!("gp-ck-{}.bin", std::process::id()));
    ck.write(&path).unwrap();
    let back = LoopCheckpoint::read(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(&back, ck);
    // The first sampling time at or beyond 0.995: within one 2-hour interval (Δτ ≈ 0.00166).
    assert!(back.guidance.tau_next >= 0.995 && back.guidance.tau_next < 0.995 + 7200.0 / 4.3e6);
    let sc = gp();
    let seg = closed_loop::closed_loop_restored(&sc, tables_for(&sc), &back)
        .unwrap()
        .run(&mut NullSink)
        .unwrap();
    for i in 0..6 {
        assert_eq!(
            seg.final_polar[i].to_bits(),
            full.final_polar[i].to_bits(),
            "component {i}"
        );
    }
    assert_eq!(seg.ticks, full.ticks);
    assert_eq!(seg.tf_days.to_bits(), full.tf_days.to_bits());
}

/// Issue 3 bounds for the GP case, the paper's GP row or better (paper: −0.010 km,
/// −0.050 m/s, −0.375 m/s, 3.3e−5 m/s, 50.36 d).
const DR_MAX_KM: f64 = 0.1;
const DV_RT_MAX_M_S: f64 = 0.5;
const DV_N_MAX_M_S: f64 = 1e-3;
const TF_PAPER_DAYS: f64 = 50.36;
const TF_BAND_DAYS: f64 = 0.1;

#[test]
fn gp_case_meets_the_papers_row_and_open_loop_misses_far_more() {
    let r = gp_result();
    println!("GP closed loop: {r:?}");
    assert!(r.reached_tau1);
    assert!(r.dr_km.abs() <= DR_MAX_KM, "dr {}", r.dr_km);
    assert!(
        r.dvr_m_s.abs() <= DV_RT_MAX_M_S && r.dvt_m_s.abs() <= DV_RT_MAX_M_S,
        "{r:?}"
    );
    assert!(r.dvn_m_s.abs() <= DV_N_MAX_M_S, "dvn {}", r.dvn_m_s);
    assert!(
        (r.tf_days - TF_PAPER_DAYS).abs() <= TF_BAND_DAYS,
        "tf {}",
        r.tf_days
    );
    // Torques never exceed the wheels' 0.5 N m (eq. 41).
    assert!(
        r.max_torque_nm.iter().all(|&m| m <= 0.5 + 1e-12),
        "{:?}",
        r.max_torque_nm
    );

    let mut off = gp();
    off.guidance.enabled = false;
    let o = run(&off);
    println!("GP open loop (nominal angles): {o:?}");
    assert!(
        o.dr_km.abs() > 100.0 * r.dr_km.abs().max(1e-3),
        "open loop {} km vs closed {}",
        o.dr_km,
        r.dr_km
    );
    assert!(o.dvt_m_s.abs() > 100.0 * r.dvt_m_s.abs().max(1e-3));
}

/// Step halving of the truth integrator (RK4 1 s → 0.5 s via `plant.substeps`) changes the
/// GP final state by ≤ 10 m and ≤ 1 mm/s (issue 3).
#[test]
fn integrator_step_halving_changes_the_gp_final_state_little() {
    let a = gp_result();
    let mut sc = gp();
    sc.plant.substeps = 2;
    let b = run(&sc);
    let (xa, xb) = (a.final_polar, b.final_polar);
    let dpos = ((xa[0] - xb[0]).powi(2)
        + (xa[0] * (xa[1] - xb[1])).powi(2)
        + (xa[0] * (xa[2] - xb[2])).powi(2))
    .sqrt();
    let dvel = ((xa[3] - xb[3]).powi(2) + (xa[4] - xb[4]).powi(2) + (xa[5] - xb[5]).powi(2)).sqrt();
    let dt_cut = (a.tf_days - b.tf_days).abs() * 86_400.0;
    println!("step halving: |dpos| = {dpos:.4e} m, |dvel| = {dvel:.4e} m/s, cut-off moved {dt_cut:.4e} s");
    assert!(
        dpos <= 10.0 && dvel <= 1e-3,
        "dpos {dpos} m, dvel {dvel} m/s"
    );
}

fn short_gp(days: f64) -> Scenario {
    let mut sc = gp();
    sc.run.stop_after_days = days;
    sc
}

#[test]
fn same_scenario_twice_is_bit_identical() {
    let sc = short_gp(0.25);
    let mut a = run(&sc);
    let mut b = run(&sc);
    a.wall_s = 0.0;
    b.wall_s = 0.0;
    assert_eq!(a, b);
    for i in 0..6 {
        assert_eq!(a.final_polar[i].to_bits(), b.final_polar[i].to_bits());
    }
}

/// The truth plant (Cartesian ECI, no perturbation) flying the nominal control open loop
/// reproduces the guidance's nominal (polar model, shooting) at t_f*: an independent check
/// of both models and of the table.
#[test]
fn unperturbed_plant_flying_the_nominal_reaches_geo() {
    let sc = gp();
    let t = tables_for(&sc);
    let mut cfg: PlantConfig = sc.plant.clone();
    cfg.perturbations = plant::PerturbationConfig::none();
    let m = &sc.mission;
    let polar = [
        m.r_leo_m(),
        0.0,
        0.0,
        0.0,
        (m.mu_m3_s2 / m.r_leo_m()).sqrt(),
        0.0,
    ];
    let eye = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut p = Plant::new(
        &cfg,
        PlantState::from_polar(0.0, &polar, 2400.0, eye, [0.0; 3]),
    )
    .unwrap();
    let tf = t.tf_s();
    let dt = 1.0;
    let mut k = 0u64;
    loop {
        let t0 = k as f64 * dt;
        let h = (tf - t0).min(dt);
        if h <= 0.0 {
            break;
        }
        // Control held at its mid-step value (2nd-order accurate sampling).
        let u = t.nominal_at((t0 + 0.5 * h) / tf).u;
        p.set_thrust_pointing(ThrustPointing::LocalAngles {
            alpha_rad: u[0],
            beta_rad: u[1],
        })
        .unwrap();
        p.step(h, [0.0; 3], [0.0; 3]).unwrap();
        k += 1;
    }
    let x = p.navigation().polar;
    let r_geo = m.r_geo_m;
    let v_geo = (m.mu_m3_s2 / r_geo).sqrt();
    let (dr, dvr, dvt) = (x[0] - r_geo, x[3], x[4] - v_geo);
    // Along-track: the guidance's own final longitude.
    let xi_nom = t.nominal.node(t.nominal.len() - 1)[1];
    let dxi_m = (x[1] - xi_nom) * r_geo;
    println!("open-loop truth vs nominal at t_f*: dr {dr:.3} m, dv_r {dvr:.3e} m/s, dv_t {dvt:.3e} m/s, along-track {dxi_m:.1} m");
    // Bounds: 327 revolutions open loop amplify any model difference; the two models agree
    // to metres and mm/s (a wrong sign or term anywhere gives km and m/s).
    assert!(
        dr.abs() < 50.0 && dvr.abs() < 5e-3 && dvt.abs() < 5e-3,
        "{dr} {dvr} {dvt}"
    );
    assert!(dxi_m.abs() < 5e3, "{dxi_m}");
}

struct PointingSink {
    samples: Vec<(f64, f64, [f64; 3])>,
}

impl Sink for PointingSink {
    fn tick(&mut self, r: &TickRecord) -> anyhow::Result<()> {
        self.samples
            .push((r.t_s, r.pointing_err_rad.to_degrees(), r.torque_b_nm));
        Ok(())
    }
    fn interval(&mut self, _info: &UpdateInfo) -> anyhow::Result<()> {
        Ok(())
    }
}

/// Time [min] after which the principal angle stays below `limit_deg`.
fn settle_minutes(samples: &[(f64, f64, [f64; 3])], limit_deg: f64) -> Option<f64> {
    let last_above = samples.iter().rposition(|s| s.1 >= limit_deg);
    match last_above {
        None => Some(0.0),
        Some(i) if i + 1 < samples.len() => Some(samples[i + 1].0 / 60.0),
        Some(_) => None,
    }
}

fn attitude_run(feedforward: bool) -> Vec<(f64, f64, [f64; 3])> {
    let mut sc = short_gp(2.0 / 24.0);
    sc.initial.euler_321_deg = [10.0, 10.0, 10.0];
    sc.initial.omega0_deg_s = [10.0, 10.0, 10.0];
    sc.attitude.rate_feedforward = feedforward;
    sc.run.record_every_s = 1.0;
    let mut sink = PointingSink {
        samples: Vec::new(),
    };
    closed_loop::closed_loop(&sc, tables_for(&sc))
        .unwrap()
        .run(&mut sink)
        .unwrap();
    sink.samples
}

/// From 10° Euler-angle and 10°/s rate errors about every axis, PD-RM converges; torques
/// stay within 0.5 N m. Eq. 42 as printed settles onto the steady tracking lag of the
/// rotating commanded frame, asin(k_d n/(2 k_p)) ≈ 3.0° for the text's gains at LEO (n =
/// orbital rate); with rate feedforward the angle falls below 0.1°.
#[test]
fn attitude_converges_from_10_deg_and_10_deg_per_s() {
    let paper = attitude_run(false);
    let ff = attitude_run(true);
    for s in paper.iter().chain(ff.iter()) {
        assert!(
            s.2.iter().all(|m| m.abs() <= 0.5 + 1e-12),
            "torque {:?} at {}",
            s.2,
            s.0
        );
    }
    let n = (398_600.4e9f64 / 6_778_136.3f64.powi(3)).sqrt();
    let (kp, kd) = (0.5 * 0.03f64.powi(2) * 800.0, 2.0 * 0.7 * 0.03 * 800.0);
    let lag = (kd * n / (2.0 * kp)).asin().to_degrees();
    let tail: Vec<f64> = paper.iter().filter(|s| s.0 > 3600.0).map(|s| s.1).collect();
    let (lo, hi) = tail
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    let n_paper = settle_minutes(&paper, lag + 0.1);
    let n_ff = settle_minutes(&ff, 0.1);
    println!(
        "eq. 42: settles within 0.1 deg of the lag {lag:.3} deg after {n_paper:?} min (last hour {lo:.3}..{hi:.3} deg); \
         with rate feedforward: below 0.1 deg after {n_ff:?} min"
    );
    assert!(
        hi < lag + 0.1 && lo > lag - 0.5,
        "lag {lag}: tail {lo}..{hi}"
    );
    assert!(n_paper.is_some_and(|m| m < 60.0));
    assert!(n_ff.is_some_and(|m| m < 60.0), "{n_ff:?}");
}

/// An initial transverse-velocity error of −22 m/s (inside the paper's 30 m/s dispersion)
/// takes pure VTD-NOG out of its linear regime: the displacement from the nominal grows
/// (phase drift of the orbital oscillation) until the commanded angles leave ±2π and the
/// run stops. With re-planning from the measured state the same case reaches GEO.
#[test]
fn replanning_rescues_a_case_outside_the_linear_regime() {
    let mut sc = gp();
    sc.plant.perturbations = plant::PerturbationConfig::none();
    sc.initial.dv0_rtn_m_s = [0.0, -22.0, 0.0];
    let r = run(&sc);
    println!("dv_t0 = -22 m/s with re-planning: {r:?}");
    assert!(r.reached_tau1);
    assert!(
        r.dr_km.abs() < 0.01 && r.dvr_m_s.abs() < 0.01 && r.dvt_m_s.abs() < 0.01,
        "{r:?}"
    );
    let mut pure = sc.clone();
    pure.guidance.replan = false;
    pure.guidance.max_du_deg = 360.0;
    let e = closed_loop::closed_loop(&pure, tables_for(&pure))
        .unwrap()
        .run(&mut NullSink);
    let diverged = match &e {
        Err(err) => format!("{err:#}").contains("out of range"),
        Ok(r) => r.dr_km.abs() > 100.0,
    };
    assert!(
        diverged,
        "pure VTD-NOG unexpectedly converged: {:?}",
        e.map(|r| r.dr_km)
    );
}

/// A thrust-level error in the end game (the fluctuation coefficients of campaign run 38 of
/// `runs/mc-v2`: the thrust is 5.5 % below nominal at t_f*, eq. 54) on the GP case. The
/// linear law cannot absorb it in the last day: with re-plans that assume the nominal thrust
/// the run ends tens of km short of GEO. With the thrust acceleration estimated from the
/// mass flow (−c ṁ/m between two samplings) the re-plans fly the measured thrust level and
/// the run reaches GEO.
#[test]
fn thrust_estimate_absorbs_an_end_game_thrust_level_error() {
    let mut sc = gp();
    sc.plant.thrust.fluctuation_coeffs = [
        0.0023857202233862544,
        -0.0003480750464581558,
        0.008063088998720495,
        -0.007681859881541758,
        0.009601608006594427,
        -0.015334033267374038,
        -0.022722635628090324,
        -0.007325567414355746,
        0.003930734661713832,
        -0.013940303140944209,
    ];
    // With a checkpoint once the plan in force passes τ = 0.5 (after re-plans: restoring it
    // must re-solve that plan from the stored guess, bit for bit).
    sc.run.checkpoint_at_tau = 0.5;
    let mut sink = CheckpointSink(None);
    let r = closed_loop::closed_loop(&sc, tables_for(&sc))
        .unwrap()
        .run(&mut sink)
        .unwrap();
    println!("with the thrust estimate: {r:?}");
    assert!(r.reached_tau1);
    assert!(
        r.dr_km.abs() < 0.01 && r.dvr_m_s.abs() < 0.01 && r.dvt_m_s.abs() < 0.01,
        "{r:?}"
    );
    let ck = sink.0.expect("checkpoint");
    assert!(ck.guidance.replans > 0, "{:?}", ck.guidance);
    assert!(ck.guidance.accel_est_m_s2 > 0.0);
    let seg = closed_loop::closed_loop_restored(&sc, tables_for(&sc), &ck)
        .unwrap()
        .run(&mut NullSink)
        .unwrap();
    for i in 0..6 {
        assert_eq!(
            seg.final_polar[i].to_bits(),
            r.final_polar[i].to_bits(),
            "segment after {} re-plans, component {i}",
            ck.guidance.replans
        );
    }
    let mut blind = sc.clone();
    blind.guidance.estimate_thrust = false;
    let b = run(&blind);
    println!("re-plans at the nominal thrust: {b:?}");
    assert!(
        b.dr_km.abs() > 10.0,
        "the nominal-thrust re-plans unexpectedly reached GEO: {b:?}"
    );
}
