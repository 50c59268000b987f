//! Piecewise cubic Hermite tables: values and derivatives stored at nodes, so the
//! interpolant is C¹ and 4th-order accurate in the node spacing. The guidance stores the
//! nominal and the gains this way, with nodes placed per orbital revolution (see
//! `nominal`), because a uniform 10 000-point table with linear interpolation is far too
//! coarse for 327 revolutions (docs/vtd-nog.md §6).

use serde::{Deserialize, Serialize};

/// A table of `dim`-vectors `y(t)` with derivatives, on strictly increasing nodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HermiteTable {
    /// Components per node.
    pub dim: usize,
    /// Node abscissae, strictly increasing.
    pub t: Vec<f64>,
    /// Values, node-major (`y[i*dim + j]`).
    pub y: Vec<f64>,
    /// Derivatives dy/dt, node-major.
    pub dy: Vec<f64>,
}

impl HermiteTable {
    /// An empty table of `dim` components.
    pub fn new(dim: usize) -> Self {
        Self {
            dim,
            t: Vec::new(),
            y: Vec::new(),
            dy: Vec::new(),
        }
    }

    /// Appends a node (nodes may be pushed in decreasing order and then [`Self::finish`]ed).
    pub fn push(&mut self, t: f64, y: &[f64], dy: &[f64]) {
        debug_assert_eq!(y.len(), self.dim);
        self.t.push(t);
        self.y.extend_from_slice(&y[..self.dim]);
        self.dy.extend_from_slice(&dy[..self.dim]);
    }

    /// Sorts the nodes into increasing order (they are pushed monotonically, so this is a
    /// reversal when they were pushed backwards).
    pub fn finish(&mut self) {
        if self.t.len() > 1 && self.t[0] > self.t[self.t.len() - 1] {
            self.t.reverse();
            let d = self.dim;
            let n = self.t.len();
            for v in [&mut self.y, &mut self.dy] {
                let mut out = Vec::with_capacity(v.len());
                for i in (0..n).rev() {
                    out.extend_from_slice(&v[i * d..(i + 1) * d]);
                }
                *v = out;
            }
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True when the table has no node.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// First and last abscissa.
    pub fn span(&self) -> (f64, f64) {
        (self.t[0], self.t[self.t.len() - 1])
    }

    /// Index `i` of the interval `[t_i, t_{i+1}]` holding `t` (clamped to the table).
    pub fn locate(&self, t: f64) -> usize {
        let n = self.t.len();
        if n < 2 || t <= self.t[0] {
            return 0;
        }
        if t >= self.t[n - 1] {
            return n - 2;
        }
        // Largest i with t_i <= t.
        let i = self.t.partition_point(|&ti| ti <= t);
        (i - 1).min(n - 2)
    }

    /// Interpolated value at `t` into `out` (length `dim`); allocation-free. Outside the
    /// table the end cubic is extrapolated (callers stay inside).
    pub fn eval_into(&self, t: f64, out: &mut [f64]) {
        let i = self.locate(t);
        let d = self.dim;
        let (t0, t1) = (self.t[i], self.t[i + 1]);
        let h = t1 - t0;
        let s = (t - t0) / h;
        let s2 = s * s;
        let s3 = s2 * s;
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = (s3 - 2.0 * s2 + s) * h;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = (s3 - s2) * h;
        let (y0, y1) = (
            &self.y[i * d..(i + 1) * d],
            &self.y[(i + 1) * d..(i + 2) * d],
        );
        let (d0, d1) = (
            &self.dy[i * d..(i + 1) * d],
            &self.dy[(i + 1) * d..(i + 2) * d],
        );
        for j in 0..d {
            out[j] = h00 * y0[j] + h10 * d0[j] + h01 * y1[j] + h11 * d1[j];
        }
    }

    /// Values at node `i`.
    pub fn node(&self, i: usize) -> &[f64] {
        &self.y[i * self.dim..(i + 1) * self.dim]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact on cubics (the interpolant's defining property).
    #[test]
    fn exact_on_cubic_polynomials() {
        let p = |t: f64| 1.0 - 2.0 * t + 0.5 * t * t + 0.25 * t * t * t;
        let dp = |t: f64| -2.0 + t + 0.75 * t * t;
        let mut tab = HermiteTable::new(1);
        for k in (0..=10).rev() {
            let t = 0.3 * k as f64;
            tab.push(t, &[p(t)], &[dp(t)]);
        }
        tab.finish();
        let mut out = [0.0];
        for k in 0..97 {
            let t = 0.031 * k as f64;
            tab.eval_into(t, &mut out);
            assert!((out[0] - p(t)).abs() < 1e-12, "t={t}");
        }
    }

    /// Fourth order: halving the spacing divides the error of sin by ~16.
    #[test]
    fn fourth_order_convergence_on_sine() {
        let err = |n: usize| {
            let mut tab = HermiteTable::new(1);
            for k in 0..=n {
                let t = 10.0 * k as f64 / n as f64;
                tab.push(t, &[t.sin()], &[t.cos()]);
            }
            let mut out = [0.0];
            (0..1000)
                .map(|k| {
                    let t = 0.00999 * k as f64;
                    tab.eval_into(t, &mut out);
                    (out[0] - t.sin()).abs()
                })
                .fold(0.0, f64::max)
        };
        let ratio = err(50) / err(100);
        assert!((ratio - 16.0).abs() < 2.0, "ratio {ratio}");
    }
}
