//! Computes the paper's tables from scratch and prints their figures (exploration aid).
use guidance::mission::MissionParams;
use guidance::tables::{GuidanceTables, TableOptions};

fn main() {
    let p = MissionParams::default();
    let t = std::time::Instant::now();
    let rtol: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1e-10);
    let tabs = GuidanceTables::compute(
        &p,
        &TableOptions {
            sweep_rtol: rtol,
            ..TableOptions::default()
        },
    )
    .unwrap();
    println!("{:#?}", tabs.stats);
    println!(
        "nodes nominal {} classical {} modified {}",
        tabs.nominal.len(),
        tabs.classical.len(),
        tabs.modified.len()
    );
    println!(
        "tf = {} d; total {:.2}s",
        tabs.tf_s() / 86400.0,
        t.elapsed().as_secs_f64()
    );
    for tau in [0.0, 0.5, 0.9, 0.98, 0.99, 0.995, 0.999, 0.9999] {
        let g = tabs.gains_at(tau).unwrap();
        let np = tabs.nominal_at(tau);
        let ht = tabs
            .model()
            .hamiltonian_t(&np.x, &np.lam, &np.u, tau * tabs.tf);
        let wcf = np.lam / (1.0 + tau * ht);
        println!(
            "tau {tau}: |S| {:.3e} gamma {:.3e} |W - lam/(1+tau Ht)|/|W| {:.3e}",
            g.s_hat.amax(),
            g.gamma,
            (g.w - wcf).amax() / g.w.amax()
        );
    }
}
