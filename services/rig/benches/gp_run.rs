//! Benchmark: the full 50-day GP run in process (issue 3 target: ≤ 10 s on this machine),
//! and its cost per tick. Baseline measured in the same run: the truth plant alone, stepped
//! with all perturbations over the same number of ticks, so the printed ratio is the
//! cost of the whole loop relative to its truth-model share.
//!
//! `cargo bench -p rig --bench gp_run [-- REPEATS]` (default 3). Uses ./cache for the tables.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use plant::{Plant, ThrustPointing};
use rig::closed_loop::{self, initial_state, plant_config, NullSink};
use rig::scenario::Scenario;

fn median(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

fn main() {
    let repeats: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(3);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let sc = Scenario::load(&root.join("scenarios/gp.toml")).expect("gp.toml");
    let (t, _, _) = guidance::tables::load_or_compute(&root.join("cache"), &sc.mission, &sc.tables)
        .expect("tables");
    let t = Arc::new(t);
    let mut loop_s = Vec::new();
    let mut ticks = 0;
    for _ in 0..repeats {
        let mut lp = closed_loop::closed_loop(&sc, t.clone()).expect("loop");
        let t0 = Instant::now();
        let r = lp.run(&mut NullSink).expect("run");
        loop_s.push(t0.elapsed().as_secs_f64());
        ticks = r.ticks;
        std::hint::black_box(r);
    }
    let mut plant_s = Vec::new();
    for _ in 0..repeats {
        let mut p = Plant::new(&plant_config(&sc, &t), initial_state(&sc, &t)).expect("plant");
        // Tangential thrust keeps the spiral physical without a controller in the loop.
        p.set_thrust_pointing(ThrustPointing::LocalAngles {
            alpha_rad: 0.0,
            beta_rad: 0.0,
        })
        .expect("pointing");
        let t0 = Instant::now();
        for _ in 0..ticks {
            p.step(1.0, [0.0; 3], [0.0; 3]).expect("step");
        }
        plant_s.push(t0.elapsed().as_secs_f64());
        std::hint::black_box(p.state());
    }
    let (lmin, lmed) = median(&mut loop_s);
    let (pmin, pmed) = median(&mut plant_s);
    println!("GP run in process, {ticks} ticks ({repeats} runs): min {lmin:.3} s, median {lmed:.3} s (target <= 10 s)");
    println!(
        "  cost per tick: {:.3} us (median)",
        lmed * 1e6 / ticks as f64
    );
    println!("baseline, truth plant alone over the same ticks: min {pmin:.3} s, median {pmed:.3} s ({:.3} us/tick)", pmed * 1e6 / ticks as f64);
    println!("ratio loop/plant (median): {:.2}", lmed / pmed);
}
