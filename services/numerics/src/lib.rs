//! Fixed-step numerical integration shared by the plant truth model and the guidance (no
//! I/O, no dependencies).
//!
//! [`rk4_step`] is the one classical Runge–Kutta step of the workspace. Its floating-point
//! operation order is part of its contract: the plant and the guidance integrated with
//! their own copies before, and moving them onto this step changed no bit of any result
//! (the tests compare it with frozen copies of both former formulas by `to_bits`).

/// How the final weighted sum of [`rk4_step`] adds the four stage derivatives.
///
/// Floating-point addition is not associative, so the two orders differ in the last bits
/// in general (a test finds such inputs). Each caller keeps the order it has always used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rk4Sum {
    /// `(k1 + 2 (k2 + k3)) + k4`: the plant's truth-model order.
    Paired,
    /// `((k1 + 2 k2) + 2 k3) + k4`: the guidance's order (neighboring system).
    Sequential,
}

/// Nodes `c` of the classical RK4 tableau: stage `s` is evaluated at `t + c[s] h`.
pub const RK4_NODES: [f64; 4] = [0.0, 0.5, 0.5, 1.0];

/// One classical RK4 step of length `h` from `(t, y)`, in place.
///
/// `f(stage, t_s, y_s, dy)` writes into `dy` the derivative at stage `stage` (0 to 3), at
/// time `t_s` and state `y_s`:
///
/// | stage | `t_s`         | `y_s`              |
/// |-------|---------------|--------------------|
/// | 0     | `t`           | `y`                |
/// | 1     | `t + 0.5 * h` | `y + (0.5 * h) k1` |
/// | 2     | `t + 0.5 * h` | `y + (0.5 * h) k2` |
/// | 3     | `t + h`       | `y + h k3`         |
///
/// The stage index lets a caller that samples time-dependent inputs once per distinct stage
/// time use its sample (stages 1 and 2 share the midpoint) instead of the time. Then, per
/// component, `y ← y + (h / 6) Σ` with `Σ` added in the order `sum` says.
///
/// Operation order (results are bit-reproducible only with it, so it must not change):
/// `0.5 * h` and `h / 6.0` are each rounded once; a stage state component is
/// `y[i] + (0.5 * h) * k[i]` or `y[i] + h * k3[i]`; the doubled terms are `2.0 * (…)`.
/// No fused multiply-add is used.
#[inline]
pub fn rk4_step<const N: usize, F>(f: &mut F, t: f64, y: &mut [f64; N], h: f64, sum: Rk4Sum)
where
    F: FnMut(usize, f64, &[f64; N], &mut [f64; N]),
{
    let half = 0.5 * h;
    let t_mid = t + half;
    let mut k1 = [0.0; N];
    let mut k2 = [0.0; N];
    let mut k3 = [0.0; N];
    let mut k4 = [0.0; N];
    let mut tmp = [0.0; N];
    f(0, t, y, &mut k1);
    for i in 0..N {
        tmp[i] = y[i] + half * k1[i];
    }
    f(1, t_mid, &tmp, &mut k2);
    for i in 0..N {
        tmp[i] = y[i] + half * k2[i];
    }
    f(2, t_mid, &tmp, &mut k3);
    for i in 0..N {
        tmp[i] = y[i] + h * k3[i];
    }
    f(3, t + h, &tmp, &mut k4);
    let h6 = h / 6.0;
    match sum {
        Rk4Sum::Paired => {
            for i in 0..N {
                y[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
            }
        }
        Rk4Sum::Sequential => {
            for i in 0..N {
                y[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! Truth: frozen copies of the two RK4 formulas the plant and the guidance used before
    //! this crate (compared bit for bit on random inputs), and the 4th-order error law
    //! (halving the step divides the global error by 2⁴).

    use super::*;

    /// splitmix64: a small deterministic generator, enough to spread test inputs.
    struct Rng(u64);

    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        /// Uniform in [lo, hi).
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
        }
        /// A value with a random sign and a magnitude spread over 10^-3 .. 10^7.
        fn wide(&mut self) -> f64 {
            let m = 10f64.powf(self.uniform(-3.0, 7.0));
            if self.next_u64() & 1 == 0 {
                m
            } else {
                -m
            }
        }
    }

    const N: usize = 7;

    /// A nonlinear, time- and sample-dependent right-hand side that rounds in every term.
    fn rhs(p: f64, t: f64, y: &[f64; N]) -> [f64; N] {
        let mut d = [0.0; N];
        for i in 0..N {
            let a = y[(i + 1) % N];
            let b = y[(i + 3) % N];
            d[i] = p * (a * 1e-3).sin() - 0.37 * y[i] + b / (1.0 + a * a * 1e-8) + t * 1e-2;
        }
        d
    }

    /// The plant's former step, verbatim apart from the derivative: environment samples
    /// `e0`, `em`, `e1` at the start, middle and end; the time enters through the sample.
    fn frozen_plant_rk4(
        x: &[f64; N],
        h: f64,
        e0: (f64, f64),
        em: (f64, f64),
        e1: (f64, f64),
    ) -> [f64; N] {
        let derivative = |e: &(f64, f64), x: &[f64; N]| rhs(e.0, e.1, x);
        let axpy = |k: &[f64; N], s: f64| {
            let mut y = [0.0; N];
            for i in 0..N {
                y[i] = x[i] + s * k[i];
            }
            y
        };
        let k1 = derivative(&e0, x);
        let k2 = derivative(&em, &axpy(&k1, 0.5 * h));
        let k3 = derivative(&em, &axpy(&k2, 0.5 * h));
        let k4 = derivative(&e1, &axpy(&k3, h));
        let h6 = h / 6.0;
        let mut y = [0.0; N];
        for i in 0..N {
            y[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
        y
    }

    /// The guidance's former step, verbatim.
    fn frozen_guidance_rk4_step<const M: usize, F: FnMut(f64, &[f64; M], &mut [f64; M])>(
        f: &mut F,
        t: f64,
        y: &mut [f64; M],
        h: f64,
    ) {
        let mut k1 = [0.0; M];
        let mut k2 = [0.0; M];
        let mut k3 = [0.0; M];
        let mut k4 = [0.0; M];
        let mut tmp = [0.0; M];
        f(t, y, &mut k1);
        for i in 0..M {
            tmp[i] = y[i] + 0.5 * h * k1[i];
        }
        f(t + 0.5 * h, &tmp, &mut k2);
        for i in 0..M {
            tmp[i] = y[i] + 0.5 * h * k2[i];
        }
        f(t + 0.5 * h, &tmp, &mut k3);
        for i in 0..M {
            tmp[i] = y[i] + h * k3[i];
        }
        f(t + h, &tmp, &mut k4);
        for i in 0..M {
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }

    fn bits<const M: usize>(y: &[f64; M]) -> [u64; M] {
        y.map(f64::to_bits)
    }

    fn random_state(rng: &mut Rng) -> [f64; N] {
        std::array::from_fn(|_| rng.wide())
    }

    #[test]
    fn paired_sum_with_stage_samples_is_the_former_plant_step_bit_for_bit() {
        let mut rng = Rng(0x5eed_0001);
        for _ in 0..20_000 {
            let x = random_state(&mut rng);
            let h = rng.wide() * 1e-2;
            let t0 = rng.uniform(-1e6, 1e6);
            let samples = [
                (rng.uniform(-2.0, 2.0), t0),
                (rng.uniform(-2.0, 2.0), t0 + 0.5 * h),
                (rng.uniform(-2.0, 2.0), t0 + h),
            ];
            let want = frozen_plant_rk4(&x, h, samples[0], samples[1], samples[2]);
            let mut y = x;
            // The plant ignores the stage time and picks its sample by stage index.
            let pick = [0, 1, 1, 2];
            rk4_step(
                &mut |s, _t, ys: &[f64; N], d: &mut [f64; N]| {
                    let e = samples[pick[s]];
                    *d = rhs(e.0, e.1, ys);
                },
                0.0,
                &mut y,
                h,
                Rk4Sum::Paired,
            );
            assert_eq!(bits(&y), bits(&want), "x {x:?} h {h}");
        }
    }

    #[test]
    fn sequential_sum_is_the_former_guidance_step_bit_for_bit() {
        let mut rng = Rng(0x5eed_0002);
        for _ in 0..20_000 {
            let x = random_state(&mut rng);
            let h = rng.wide() * 1e-2;
            let t = rng.uniform(-1e6, 1e6);
            let p = rng.uniform(-2.0, 2.0);
            let mut f = |t: f64, y: &[f64; N], d: &mut [f64; N]| *d = rhs(p, t, y);
            let mut want = x;
            frozen_guidance_rk4_step(&mut f, t, &mut want, h);
            let mut y = x;
            rk4_step(
                &mut |_s, t, ys: &[f64; N], d: &mut [f64; N]| f(t, ys, d),
                t,
                &mut y,
                h,
                Rk4Sum::Sequential,
            );
            assert_eq!(bits(&y), bits(&want), "x {x:?} h {h} t {t}");
        }
    }

    /// Why [`Rk4Sum`] exists: one sum order for both callers would have changed the bits of
    /// one of them.
    #[test]
    fn the_two_sum_orders_differ_in_the_last_bits() {
        let mut rng = Rng(0x5eed_0003);
        let mut differing = 0;
        for _ in 0..1_000 {
            let x = random_state(&mut rng);
            let h = rng.wide() * 1e-2;
            let mut f = |_s: usize, t: f64, y: &[f64; N], d: &mut [f64; N]| *d = rhs(1.0, t, y);
            let (mut a, mut b) = (x, x);
            rk4_step(&mut f, 0.0, &mut a, h, Rk4Sum::Paired);
            rk4_step(&mut f, 0.0, &mut b, h, Rk4Sum::Sequential);
            if bits(&a) != bits(&b) {
                differing += 1;
            }
        }
        assert!(differing > 0, "no input told the two orders apart");
    }

    #[test]
    fn stages_are_called_in_order_at_the_documented_times() {
        let (t, h) = (3.0, 0.25);
        let mut seen = Vec::new();
        let mut y = [1.0];
        rk4_step(
            &mut |s, ts, _y: &[f64; 1], d: &mut [f64; 1]| {
                seen.push((s, ts));
                d[0] = 0.0;
            },
            t,
            &mut y,
            h,
            Rk4Sum::Paired,
        );
        let want: Vec<(usize, f64)> = (0..4).map(|s| (s, t + RK4_NODES[s] * h)).collect();
        assert_eq!(seen, want);
        assert_eq!(y, [1.0]);
    }

    /// Fixed-step RK4 is 4th order: halving the step divides the error by ~16 (y' = y on
    /// [0, 1], exact e), for both sum orders.
    #[test]
    fn fourth_order_by_step_halving() {
        for sum in [Rk4Sum::Paired, Rk4Sum::Sequential] {
            let err = |n: usize| {
                let mut y = [1.0];
                let h = 1.0 / n as f64;
                for i in 0..n {
                    rk4_step(
                        &mut |_s, _t, y: &[f64; 1], d: &mut [f64; 1]| d[0] = y[0],
                        i as f64 * h,
                        &mut y,
                        h,
                        sum,
                    );
                }
                (y[0] - 1f64.exp()).abs()
            };
            let ratio = err(20) / err(40);
            assert!((ratio - 16.0).abs() < 1.0, "{sum:?}: ratio {ratio}");
        }
    }
}
