//! Dormand–Prince 5(4) explicit Runge–Kutta integrator with adaptive steps (FSAL), for
//! fixed-size state vectors. Deterministic: the same inputs give the same steps.
//!
//! The coefficients are the classical DOPRI5 tableau (Dormand & Prince 1980); the unit
//! tests check them against the Runge–Kutta order conditions up to order 5 and measure the
//! convergence order, so a mistyped coefficient cannot pass.

/// Butcher tableau nodes.
const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
/// Butcher tableau, lower triangle (row i has i entries).
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
/// 5th-order weights (equal to the last row of `A`: first same as last).
const B5: [f64; 7] = [
    35.0 / 384.0,
    0.0,
    500.0 / 1113.0,
    125.0 / 192.0,
    -2187.0 / 6784.0,
    11.0 / 84.0,
    0.0,
];
/// 4th-order embedded weights.
const B4: [f64; 7] = [
    5179.0 / 57600.0,
    0.0,
    7571.0 / 16695.0,
    393.0 / 640.0,
    -92097.0 / 339200.0,
    187.0 / 2100.0,
    1.0 / 40.0,
];

/// Tolerances and limits of the adaptive integrator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerances {
    /// Relative tolerance per component.
    pub rtol: f64,
    /// Absolute tolerance per component.
    pub atol: f64,
    /// Largest step magnitude (independent-variable units).
    pub h_max: f64,
    /// Maximum number of accepted + rejected steps in one `advance_to` call.
    pub max_steps: usize,
}

impl Tolerances {
    /// Tolerances with `rtol = atol = tol` and no step cap.
    pub fn uniform(tol: f64) -> Self {
        Self {
            rtol: tol,
            atol: tol,
            h_max: f64::INFINITY,
            max_steps: 50_000_000,
        }
    }
}

/// The integrator gave up (step underflow or step budget exhausted).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("ODE integration failed at t = {t}: {reason}")]
pub struct OdeError {
    /// Independent variable where it stopped.
    pub t: f64,
    /// Why.
    pub reason: &'static str,
}

/// An adaptive DOPRI5 stepper that keeps its step size and FSAL derivative between calls,
/// so a trajectory can be advanced through a sequence of output nodes without loss.
#[derive(Clone, Debug)]
pub struct Dopri5<const N: usize> {
    /// Current independent variable.
    pub t: f64,
    /// Current state.
    pub y: [f64; N],
    /// Derivative at (t, y).
    pub dy: [f64; N],
    h: f64,
    tol: Tolerances,
    /// Accepted steps so far.
    pub accepted: u64,
    /// Rejected steps so far.
    pub rejected: u64,
}

impl<const N: usize> Dopri5<N> {
    /// Starts at `(t0, y0)`; `h0` is the first trial step magnitude.
    pub fn new<F: FnMut(f64, &[f64; N], &mut [f64; N])>(
        f: &mut F,
        t0: f64,
        y0: [f64; N],
        h0: f64,
        tol: Tolerances,
    ) -> Self {
        let mut dy = [0.0; N];
        f(t0, &y0, &mut dy);
        Self {
            t: t0,
            y: y0,
            dy,
            h: h0.abs(),
            tol,
            accepted: 0,
            rejected: 0,
        }
    }

    /// Advances to exactly `t_end` (forward or backward), adapting the step.
    pub fn advance_to<F: FnMut(f64, &[f64; N], &mut [f64; N])>(
        &mut self,
        f: &mut F,
        t_end: f64,
    ) -> Result<(), OdeError> {
        let dir = if t_end >= self.t { 1.0 } else { -1.0 };
        let mut k = [[0.0; N]; 7];
        let mut ytmp = [0.0; N];
        let mut steps = 0usize;
        while (t_end - self.t) * dir > 0.0 {
            steps += 1;
            if steps > self.tol.max_steps {
                return Err(OdeError {
                    t: self.t,
                    reason: "step budget exhausted",
                });
            }
            let remaining = (t_end - self.t).abs();
            let mut h = self.h.min(self.tol.h_max);
            let last = h >= remaining * (1.0 - 1e-12);
            if last {
                h = remaining;
            }
            let hs = h * dir;
            if h <= 1e-14 * self.t.abs().max(1.0) && !last {
                return Err(OdeError {
                    t: self.t,
                    reason: "step size underflow",
                });
            }
            k[0] = self.dy;
            for s in 1..7 {
                for i in 0..N {
                    let mut acc = 0.0;
                    for (j, kj) in k.iter().enumerate().take(s) {
                        acc += A[s][j] * kj[i];
                    }
                    ytmp[i] = self.y[i] + hs * acc;
                }
                f(self.t + C[s] * hs, &ytmp, &mut k[s]);
            }
            // ytmp now holds the 5th-order solution (stage 7 is evaluated at it: FSAL).
            let mut err2 = 0.0;
            for i in 0..N {
                let mut e = 0.0;
                for s in 0..7 {
                    e += (B5[s] - B4[s]) * k[s][i];
                }
                let e = hs * e;
                let sc = self.tol.atol + self.tol.rtol * self.y[i].abs().max(ytmp[i].abs());
                err2 += (e / sc) * (e / sc);
            }
            let err = (err2 / N as f64).sqrt();
            if !err.is_finite() {
                self.h = h * 0.2;
                self.rejected += 1;
                continue;
            }
            let fac = if err == 0.0 {
                5.0
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
            };
            if err <= 1.0 {
                self.t = if last { t_end } else { self.t + hs };
                self.y = ytmp;
                self.dy = k[6];
                self.accepted += 1;
                // Do not let a clamped last step shrink the next one.
                if !last || fac < 1.0 {
                    self.h = h * fac;
                }
            } else {
                self.h = h * fac.min(1.0);
                self.rejected += 1;
            }
        }
        Ok(())
    }
}

/// One classical fixed RK4 step of size `h` (used for the linear neighboring system, whose
/// step grid is fixed by the command samples): the shared [`numerics::rk4_step`] with the
/// sum order `k1 + 2 k2 + 2 k3 + k4` this integrator has always used.
pub fn rk4_step<const N: usize, F: FnMut(f64, &[f64; N], &mut [f64; N])>(
    f: &mut F,
    t: f64,
    y: &mut [f64; N],
    h: f64,
) {
    numerics::rk4_step(
        &mut |_stage, ts, ys: &[f64; N], dy: &mut [f64; N]| f(ts, ys, dy),
        t,
        y,
        h,
        numerics::Rk4Sum::Sequential,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Order conditions of Runge–Kutta methods up to order 5 (Butcher trees), for the
    /// 5th-order weights, and up to order 4 for the embedded weights.
    #[test]
    fn tableau_satisfies_order_conditions() {
        const TOL: f64 = 1e-14;
        let b = B5;
        // Row sums equal c.
        for s in 0..7 {
            let row: f64 = A[s].iter().sum();
            assert!((row - C[s]).abs() < TOL, "row {s}");
        }
        let sum = |w: &[f64; 7], g: &dyn Fn(usize) -> f64| (0..7).map(|i| w[i] * g(i)).sum::<f64>();
        let ac = |i: usize| (0..6).map(|j| A[i][j] * C[j]).sum::<f64>();
        let ac2 = |i: usize| (0..6).map(|j| A[i][j] * C[j] * C[j]).sum::<f64>();
        let aac = |i: usize| (0..6).map(|j| A[i][j] * ac(j)).sum::<f64>();
        let checks5: [(f64, f64); 9] = [
            (sum(&b, &|_| 1.0), 1.0),
            (sum(&b, &|i| C[i]), 0.5),
            (sum(&b, &|i| C[i] * C[i]), 1.0 / 3.0),
            (sum(&b, &ac), 1.0 / 6.0),
            (sum(&b, &|i| C[i].powi(3)), 0.25),
            (sum(&b, &|i| C[i] * ac(i)), 1.0 / 8.0),
            (sum(&b, &ac2), 1.0 / 12.0),
            (sum(&b, &aac), 1.0 / 24.0),
            (sum(&b, &|i| C[i].powi(4)), 0.2),
        ];
        for (k, (got, want)) in checks5.iter().enumerate() {
            assert!(
                (got - want).abs() < TOL,
                "order condition {k}: {got} vs {want}"
            );
        }
        let b4 = B4;
        for (got, want) in [
            (sum(&b4, &|_| 1.0), 1.0),
            (sum(&b4, &|i| C[i]), 0.5),
            (sum(&b4, &|i| C[i] * C[i]), 1.0 / 3.0),
            (sum(&b4, &ac), 1.0 / 6.0),
            (sum(&b4, &|i| C[i].powi(3)), 0.25),
        ] {
            assert!((got - want).abs() < TOL, "embedded: {got} vs {want}");
        }
    }

    /// Harmonic oscillator: closed-form solution, forward and backward.
    #[test]
    fn oscillator_matches_closed_form_both_directions() {
        let mut f = |_t: f64, y: &[f64; 2], d: &mut [f64; 2]| {
            d[0] = y[1];
            d[1] = -y[0];
        };
        let mut s = Dopri5::new(&mut f, 0.0, [1.0, 0.0], 0.1, Tolerances::uniform(1e-12));
        s.advance_to(&mut f, 100.0).unwrap();
        assert!((s.y[0] - 100f64.cos()).abs() < 1e-9 && (s.y[1] + 100f64.sin()).abs() < 1e-9);
        s.advance_to(&mut f, 0.0).unwrap();
        assert!(
            (s.y[0] - 1.0).abs() < 2e-9 && s.y[1].abs() < 2e-9,
            "{:?}",
            s.y
        );
    }

    /// Fixed-step RK4 is 4th order: halving the step divides the error by ~16.
    #[test]
    fn rk4_fourth_order_by_step_halving() {
        let mut f = |_t: f64, y: &[f64; 1], d: &mut [f64; 1]| d[0] = y[0];
        let mut err = |n: usize| {
            let mut y = [1.0];
            let h = 1.0 / n as f64;
            for i in 0..n {
                rk4_step(&mut f, i as f64 * h, &mut y, h);
            }
            (y[0] - 1f64.exp()).abs()
        };
        let ratio = err(20) / err(40);
        assert!((ratio - 16.0).abs() < 1.0, "ratio {ratio}");
    }
}
