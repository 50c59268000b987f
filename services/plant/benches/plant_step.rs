//! Cost of one `Plant::step` (dt = 1 s, one RK4 step): everything on (J2, J3, J4, J22,
//! J31, Moon, Sun, thrust fluctuation, gravity gradient) against central gravity only
//! (thrust and attitude still integrated), measured in the same process.
//!
//! `cargo bench -p plant --bench plant_step [-- --steps N --reps R]`
//! (defaults: 200000 steps per repetition, 7 repetitions, one warm-up). Each repetition
//! flies the same arc from a fresh plant; prints min and median ns per step.

use plant::{PerturbationConfig, Plant, PlantConfig, PlantState};
use std::hint::black_box;
use std::time::Instant;

fn arg(name: &str, default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn initial(cfg: &PlantConfig) -> PlantState {
    let r0 = frames::consts::R_EARTH_M + frames::consts::LEO_ALTITUDE_M;
    let v0 = (cfg.mu_earth_m3_s2 / r0).sqrt();
    let dcm = [[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]];
    PlantState::from_polar(
        0.0,
        &[r0, 0.0, 0.01, 0.0, v0, 1.0],
        2400.0,
        dcm,
        [0.001, -0.002, 0.0005],
    )
}

fn run(cfg: &PlantConfig, steps: usize, reps: usize) -> (f64, f64) {
    let mut per_step = Vec::with_capacity(reps);
    for rep in 0..=reps {
        let mut p = Plant::new(cfg, initial(cfg)).expect("bench config is valid");
        let torque = black_box([0.01, -0.02, 0.005]);
        let h = black_box([0.0, 0.0, 0.0]);
        let t0 = Instant::now();
        for _ in 0..steps {
            p.step(black_box(1.0), torque, h).expect("step");
        }
        let ns = t0.elapsed().as_nanos() as f64 / steps as f64;
        black_box(p.state());
        if rep > 0 {
            per_step.push(ns); // repetition 0 is the warm-up
        }
    }
    per_step.sort_by(f64::total_cmp);
    (per_step[0], per_step[per_step.len() / 2])
}

/// Per step \[ns\] (min and median over the repetitions) of `step` alone, timed one call
/// at a time, with `prepare_step` called before each (untimed) when `prepared`: the part of
/// a step left on a lockstep tick's critical path when the plant prepares while it waits.
fn run_timed_calls(cfg: &PlantConfig, steps: usize, reps: usize, prepared: bool) -> (f64, f64) {
    let mut per_step = Vec::with_capacity(reps);
    for rep in 0..=reps {
        let mut p = Plant::new(cfg, initial(cfg)).expect("bench config is valid");
        let torque = black_box([0.01, -0.02, 0.005]);
        let h = black_box([0.0, 0.0, 0.0]);
        let mut in_step = std::time::Duration::ZERO;
        for _ in 0..steps {
            if prepared {
                p.prepare_step(black_box(1.0));
            }
            let t0 = Instant::now();
            p.step(black_box(1.0), torque, h).expect("step");
            in_step += t0.elapsed();
        }
        black_box(p.state());
        if rep > 0 {
            per_step.push(in_step.as_nanos() as f64 / steps as f64);
        }
    }
    per_step.sort_by(f64::total_cmp);
    (per_step[0], per_step[per_step.len() / 2])
}

fn main() {
    let steps = arg("--steps", 200_000);
    let reps = arg("--reps", 7).max(1);
    let mut full = PlantConfig {
        gravity_gradient: true,
        ..PlantConfig::default()
    };
    full.thrust.fluctuation_coeffs = [
        0.01, -0.005, 0.002, 0.0, 0.003, -0.01, 0.004, 0.0, -0.002, 0.001,
    ];
    let central = PlantConfig {
        perturbations: PerturbationConfig::none(),
        ..PlantConfig::default()
    };
    let (fmin, fmed) = run(&full, steps, reps);
    let (cmin, cmed) = run(&central, steps, reps);
    println!("plant_step: {steps} steps x {reps} repetitions, dt = 1 s, substeps = 1 (RK4)");
    println!("  all perturbations on : min {fmin:8.1} ns/step   median {fmed:8.1} ns/step");
    println!("  central gravity only : min {cmin:8.1} ns/step   median {cmed:8.1} ns/step");
    println!(
        "  ratio all/central    : min {:8.2}            median {:8.2}",
        fmin / cmin,
        fmed / cmed
    );
    println!(
        "  50-day run (4.35e6 steps) with all on: {:.2} s at the median",
        fmed * 4.35e6 * 1e-9
    );
    // Interleaved, so both see the same machine.
    let (mut plain, mut ahead) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        plain.push(run_timed_calls(&full, steps / 4, reps, false));
        ahead.push(run_timed_calls(&full, steps / 4, reps, true));
    }
    let best = |v: &[(f64, f64)]| v.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
    let med = |v: &mut Vec<(f64, f64)>| {
        v.sort_by(|a, b| a.1.total_cmp(&b.1));
        v[v.len() / 2].1
    };
    let (pmin, amin) = (best(&plain), best(&ahead));
    let (pmed, amed) = (med(&mut plain), med(&mut ahead));
    println!("  step timed per call, all on (prepare_step excluded): plain min {pmin:.1} median {pmed:.1} ns; prepared min {amin:.1} median {amed:.1} ns; prepared/plain min {:.2} median {:.2}", amin / pmin, amed / pmed);
}
