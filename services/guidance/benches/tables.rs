//! Benchmark: nominal + gain tables from scratch for the paper's mission (issue target:
//! ≤ 10 s on this machine). Baseline measured in the same run: one propagation of the
//! converged state–costate system over the whole transfer, so the printed ratio says how
//! many full-length integrations the complete computation costs.
//!
//! `cargo bench -p guidance --bench tables [-- REPEATS]` (default 5).

use std::time::Instant;

use guidance::mission::MissionParams;
use guidance::nominal;
use guidance::tables::{GuidanceTables, TableOptions};

fn stats(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

fn main() {
    let repeats: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(5);
    let p = MissionParams::default();
    let o = TableOptions::default();
    let mut full = Vec::new();
    let mut last = None;
    for _ in 0..repeats {
        let t0 = Instant::now();
        let t = GuidanceTables::compute(&p, &o).expect("tables");
        full.push(t0.elapsed().as_secs_f64());
        last = Some(t);
    }
    let Some(t) = last else { return };
    let model = t.model();
    let mut y0 = [0.0; 12];
    y0[..6].copy_from_slice(&t.x0);
    y0[6..].copy_from_slice(&t.lam0);
    let mut base = Vec::new();
    for _ in 0..repeats {
        let t0 = Instant::now();
        let yf = nominal::propagate(&model, &y0, t.tf, o.nominal_tol).expect("propagate");
        base.push(t0.elapsed().as_secs_f64());
        std::hint::black_box(yf);
    }
    let (fmin, fmed) = stats(&mut full);
    let (bmin, bmed) = stats(&mut base);
    println!("nominal + sweep + tables from scratch ({repeats} runs): min {fmin:.3} s, median {fmed:.3} s (target <= 10 s)");
    println!("baseline: one full-transfer state-costate propagation: min {bmin:.3} s, median {bmed:.3} s");
    println!("ratio full/baseline (median): {:.1}", fmed / bmed);
    println!(
        "tables: {} nominal nodes, {} modified, {} classical; Newton iterations {}",
        t.nominal.len(),
        t.modified.len(),
        t.classical.len(),
        t.stats.iterations
    );
}
