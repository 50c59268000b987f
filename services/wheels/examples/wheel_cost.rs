//! Cost per tick of the realistic wheel model (release): `cargo run --release -p wheels --example wheel_cost`.
use std::time::Instant;
use wheels::{RealisticConfig, RealisticWheels, WheelModel};

fn main() -> Result<(), wheels::WheelsError> {
    for &dt in &[1.0, 0.1] {
        let mut w = RealisticWheels::new(RealisticConfig::default())?;
        let ticks = 200_000;
        let start = Instant::now();
        let mut acc = 0.0;
        for k in 0..ticks {
            let t = k as f64 * dt;
            let out = w.step(dt, [0.1 * (1e-3 * t).sin(), -0.05 * (2e-3 * t).cos(), 0.01]);
            acc += out.torque_b_nm[0];
        }
        let el = start.elapsed().as_secs_f64();
        println!(
            "dt {dt} s: {:.2} µs per tick ({} ticks, checksum {acc:.3e})",
            el / ticks as f64 * 1e6,
            ticks
        );
    }
    Ok(())
}
