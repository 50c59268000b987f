//! `hil/guidance/command`: VTD-NOG's commanded thrust angles for one guidance interval.

use iceoryx2::prelude::ZeroCopySend;

use crate::msg::Header;
use crate::schema::WireLayout;
use crate::validate::{limits, Check, FieldValue, InvalidField, Validate};

/// Number of angle samples a [`GuidanceCommand`] can carry (fixed array length on the wire).
pub const COMMAND_SAMPLES: usize = 512;

wire_struct! {
    #[type_name("hil::GuidanceCommand")]
    /// Commanded thrust angles over one guidance interval `[t_j, t_{j+1}]`: nominal plus the
    /// VTD-NOG correction (paper eqs. 23–31), sampled at equal time steps; the attitude
    /// controller turns them into the commanded attitude (eqs. 35–37) with [`Self::angles_at`].
    ///
    /// | | |
    /// |---|---|
    /// | service | `hil/guidance/command` ([`crate::Topic::GuidanceCommand`]) |
    /// | publisher | guidance, exactly one |
    /// | readers | attitude (every tick, through `angles_at`), rig (recording) |
    /// | rate | once per guidance interval: every 2 h of simulation time while τ ≤ 0.995, every 3 min after (paper sec. 5); the service keeps the latest command as history for late joiners |
    /// | late | lockstep: attitude whose command has expired (`t > t_end_s`) waits for the next one; past its deadline that is a fault. Real time: attitude keeps using the expired command clamped at its end (`angles_at` clamps) and counts a miss |
    /// | invalid | attitude drops it, counts it, keeps the previous command (as if late) |
    ///
    /// Angles are the paper's thrust angles (eq. 35): the thrust unit vector in the local frame
    /// (r̂, t̂, n̂) is `(cos β sin α, cos β cos α, sin β)`.
    #[derive(PartialEq)]
    pub struct GuidanceCommand {
        /// Common header; `header.tick` and `header.t_s` are those of the plant state the
        /// command was computed from (the state at sampling time t_j).
        pub header: Header,
        /// [-] guidance interval index j (0 for the first interval, +1 per interval). Echoed
        /// in every `TorqueCommand::interval_j` computed with this command.
        pub interval_j: u64,
        /// \[s\] simulation time t_j where the window starts (the sampling time), in
        /// [0, `TIME_MAX_S`].
        pub t_start_s: f64,
        /// \[s\] simulation time t_{j+1} where the window ends (next sampling time, or the
        /// cut-off time in the final interval); > `t_start_s`.
        pub t_end_s: f64,
        /// [-] normalized time τ_j at `t_start_s` (paper eq. 30), in [0, 1].
        pub tau_start: f64,
        /// [-] normalized time τ_{j+1} at `t_end_s`, in [`tau_start`, 1].
        pub tau_end: f64,
        /// \[s\] current estimate of the time of flight t_f^(j) (updated at each sampling time,
        /// paper eq. 29), in (0, `TIME_MAX_S`].
        pub tf_s: f64,
        /// \[s\] exact thrust cut-off time (τ = 1) when `final_interval` = 1, within
        /// [`t_start_s`, `t_end_s`]; must be 0 when `final_interval` = 0. The plant cuts the
        /// thrust at this time (a partial last step).
        pub cutoff_t_s: f64,
        /// [-] number of valid samples in `alpha_rad`/`beta_rad`, in 1..=`COMMAND_SAMPLES`.
        /// Sample k is at time [`Self::sample_time_s`]`(k)`: equal steps, both endpoints
        /// included.
        pub n_samples: u32,
        /// [-] 1 when this is the last interval (it ends at the cut-off), 0 otherwise.
        pub final_interval: u8,
        /// Reserved, written as zero, ignored by readers.
        pub reserved: [u8; 3],
        /// \[rad\] in-plane thrust angle α at the sample times (index < `n_samples`), each within
        /// ±`THRUST_ANGLE_MAX_RAD`; entries at or beyond `n_samples` are written as 0 and must
        /// be finite too.
        pub alpha_rad: [f64; COMMAND_SAMPLES],
        /// \[rad\] out-of-plane thrust angle β at the sample times, as `alpha_rad`.
        pub beta_rad: [f64; COMMAND_SAMPLES],
    }
}

impl Default for GuidanceCommand {
    fn default() -> Self {
        Self::ZERO
    }
}

/// The window and bookkeeping of a [`GuidanceCommand`], everything except the samples and the
/// header; input of [`GuidanceCommand::fill_from`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandWindow {
    /// [-] guidance interval index j.
    pub interval_j: u64,
    /// \[s\] window start t_j.
    pub t_start_s: f64,
    /// \[s\] window end t_{j+1} (> `t_start_s`).
    pub t_end_s: f64,
    /// [-] τ_j.
    pub tau_start: f64,
    /// [-] τ_{j+1}.
    pub tau_end: f64,
    /// \[s\] current time-of-flight estimate t_f^(j).
    pub tf_s: f64,
    /// [-] number of samples, 1..=`COMMAND_SAMPLES`.
    pub n_samples: u32,
    /// True for the final interval.
    pub final_interval: bool,
    /// \[s\] exact cut-off time when `final_interval`; ignored (written as 0) otherwise.
    pub cutoff_t_s: f64,
}

impl GuidanceCommand {
    /// An all-zero command (not valid: `n_samples` = 0), to be filled in.
    pub const ZERO: Self = Self {
        header: Header::new(0, 0.0, 0, 0),
        interval_j: 0,
        t_start_s: 0.0,
        t_end_s: 0.0,
        tau_start: 0.0,
        tau_end: 0.0,
        tf_s: 0.0,
        cutoff_t_s: 0.0,
        n_samples: 0,
        final_interval: 0,
        reserved: [0; 3],
        alpha_rad: [0.0; COMMAND_SAMPLES],
        beta_rad: [0.0; COMMAND_SAMPLES],
    };

    /// Number of samples in use, clamped to `1..=COMMAND_SAMPLES` (so the accessors below never
    /// index out of bounds, even on an unvalidated message).
    pub fn samples_in_use(&self) -> usize {
        (self.n_samples as usize).clamp(1, COMMAND_SAMPLES)
    }

    /// \[s\] time of sample `k`: `t_start_s + (t_end_s − t_start_s)·k/(n−1)` for `k < n−1`, and
    /// exactly `t_end_s` for `k ≥ n−1` (`n` = [`Self::samples_in_use`]; with `n = 1` every
    /// sample time is `t_start_s`). These are the times at which [`Self::fill_from`] evaluates
    /// its closure.
    pub fn sample_time_s(&self, k: usize) -> f64 {
        let n = self.samples_in_use();
        if n == 1 {
            self.t_start_s
        } else if k + 1 >= n {
            self.t_end_s
        } else {
            self.t_start_s + (self.t_end_s - self.t_start_s) * (k as f64) / ((n - 1) as f64)
        }
    }

    /// Commanded thrust angles `(α, β)` \[rad\] at simulation time `t_s` \[s\]. **This is the
    /// definition** of the command as a function of time: the attitude controller calls it in
    /// process and across processes alike, so both give bit-identical angles.
    ///
    /// With `n` = [`Self::samples_in_use`], `t0 = t_start_s`, `t1 = t_end_s`:
    /// - `n == 1`, or a degenerate window (`!(t1 > t0)`): sample 0.
    /// - `t_s ≤ t0`: sample 0; `t_s ≥ t1`: sample `n−1` (clamped, no extrapolation).
    /// - otherwise `u = (t_s − t0) · ((n−1)/(t1 − t0))`, `k = min(⌊u⌋, n−2)`,
    ///   `w = min(u − k, 1)`, and each angle is `a[k] + w·(a[k+1] − a[k])` (linear
    ///   interpolation in time between the samples bracketing `t_s`).
    /// - `t_s` NaN: NaN angles (none of the comparisons hold; the caller validated its time).
    ///
    /// Allocation-free, constant time.
    pub fn angles_at(&self, t_s: f64) -> (f64, f64) {
        let n = self.samples_in_use();
        let (t0, t1) = (self.t_start_s, self.t_end_s);
        let (a, b) = (&self.alpha_rad, &self.beta_rad);
        let degenerate = t0.is_nan() || t1.is_nan() || t1 <= t0;
        if n == 1 || degenerate || t_s <= t0 {
            return (a[0], b[0]);
        }
        if t_s >= t1 {
            return (a[n - 1], b[n - 1]);
        }
        let u = (t_s - t0) * (((n - 1) as f64) / (t1 - t0));
        // `u` is NaN only when `t_s` is NaN; `as usize` maps NaN to 0, and `w` stays NaN.
        let k = (u as usize).min(n - 2);
        let w = u - k as f64;
        // Rounding can put `u` a hair past n−1 just below `t1`; keep w ≤ 1 (and NaN as NaN,
        // which `f64::min` would not).
        let w = if w > 1.0 { 1.0 } else { w };
        (a[k] + w * (a[k + 1] - a[k]), b[k] + w * (b[k + 1] - b[k]))
    }

    /// Sets the window fields from `window` and fills the samples by calling `f(t)` at every
    /// sample time `t` = [`Self::sample_time_s`]`(k)`, `k = 0..n` (in increasing `k`), storing
    /// `f(t) = (α, β)` \[rad\]. Samples beyond `n` are set to 0. The header is left as it is.
    ///
    /// Returns the first field that makes the command invalid, checked after filling
    /// (window consistency, sample count, angles finite and in range), so a guidance library
    /// never publishes what a reader would reject. On error the command is partly written.
    pub fn fill_from(
        &mut self,
        window: &CommandWindow,
        mut f: impl FnMut(f64) -> (f64, f64),
    ) -> Result<(), InvalidField> {
        self.interval_j = window.interval_j;
        self.t_start_s = window.t_start_s;
        self.t_end_s = window.t_end_s;
        self.tau_start = window.tau_start;
        self.tau_end = window.tau_end;
        self.tf_s = window.tf_s;
        self.n_samples = window.n_samples;
        self.final_interval = u8::from(window.final_interval);
        self.cutoff_t_s = if window.final_interval {
            window.cutoff_t_s
        } else {
            0.0
        };
        self.reserved = [0; 3];
        // Check the count before sampling, so a bad count never drives the loop.
        Check::new(Self::TYPE_NAME).int_within(
            "n_samples",
            self.n_samples as u64,
            1,
            COMMAND_SAMPLES as u64,
        )?;
        let n = self.n_samples as usize;
        for k in 0..COMMAND_SAMPLES {
            let (alpha, beta) = if k < n {
                f(self.sample_time_s(k))
            } else {
                (0.0, 0.0)
            };
            self.alpha_rad[k] = alpha;
            self.beta_rad[k] = beta;
        }
        self.validate_body()
    }

    /// [s] length of the plant step that starts at `t_s` under this command, and whether it
    /// is the last one: the control period, or the remainder up to the cut-off when this is
    /// the final interval and the cut-off falls within the period (a partial last step).
    /// The plant, the attitude controller and the wheels all use this one rule, in process
    /// and across processes.
    pub fn step_dt(&self, t_s: f64, period_s: f64) -> (f64, bool) {
        if self.final_interval != 0 && t_s + period_s >= self.cutoff_t_s {
            ((self.cutoff_t_s - t_s).max(0.0), true)
        } else {
            (period_s, false)
        }
    }

    /// A command with header `header`, window `window` and samples from `f` (see
    /// [`Self::fill_from`]).
    pub fn sampled(
        header: Header,
        window: &CommandWindow,
        f: impl FnMut(f64) -> (f64, f64),
    ) -> Result<Self, InvalidField> {
        let mut cmd = Self {
            header,
            ..Self::ZERO
        };
        cmd.fill_from(window, f)?;
        Ok(cmd)
    }

    /// Everything except the header.
    fn validate_body(&self) -> Result<(), InvalidField> {
        let c = Check::new(Self::TYPE_NAME);
        c.within("t_start_s", None, self.t_start_s, 0.0, limits::TIME_MAX_S)?;
        c.within("t_end_s", None, self.t_end_s, 0.0, limits::TIME_MAX_S)?;
        if self.t_end_s <= self.t_start_s {
            c.relation(
                "t_end_s",
                FieldValue::F64(self.t_end_s),
                "t_end_s > t_start_s",
            )?;
        }
        c.within("tau_start", None, self.tau_start, 0.0, 1.0)?;
        c.within("tau_end", None, self.tau_end, 0.0, 1.0)?;
        if self.tau_end < self.tau_start {
            c.relation(
                "tau_end",
                FieldValue::F64(self.tau_end),
                "tau_end >= tau_start",
            )?;
        }
        c.above_up_to("tf_s", None, self.tf_s, 0.0, limits::TIME_MAX_S)?;
        c.int_within(
            "n_samples",
            self.n_samples as u64,
            1,
            COMMAND_SAMPLES as u64,
        )?;
        c.int_within("final_interval", self.final_interval as u64, 0, 1)?;
        c.finite("cutoff_t_s", None, self.cutoff_t_s)?;
        if self.final_interval == 1 {
            if self.cutoff_t_s < self.t_start_s || self.cutoff_t_s > self.t_end_s {
                c.relation(
                    "cutoff_t_s",
                    FieldValue::F64(self.cutoff_t_s),
                    "t_start_s <= cutoff_t_s <= t_end_s in the final interval",
                )?;
            }
        } else if self.cutoff_t_s != 0.0 {
            c.relation(
                "cutoff_t_s",
                FieldValue::F64(self.cutoff_t_s),
                "cutoff_t_s = 0 unless final_interval = 1",
            )?;
        }
        let bound = limits::THRUST_ANGLE_MAX_RAD;
        c.each_within("alpha_rad", &self.alpha_rad, bound)?;
        c.each_within("beta_rad", &self.beta_rad, bound)?;
        Ok(())
    }
}

impl GuidanceCommand {
    /// The window of [`Self::example`]: interval 0, `[0 s, 7200 s]`, 512 samples, not final.
    pub const EXAMPLE_WINDOW: CommandWindow = CommandWindow {
        interval_j: 0,
        t_start_s: 0.0,
        t_end_s: 7_200.0,
        tau_start: 0.0,
        tau_end: 0.0016,
        tf_s: 4.4e6,
        n_samples: COMMAND_SAMPLES as u32,
        final_interval: false,
        cutoff_t_s: 0.0,
    };

    /// A valid command over [`Self::EXAMPLE_WINDOW`] with `α(t) = 0.1 + 1e-5·t`,
    /// `β(t) = −0.02 + 2e-6·t` \[rad\], for tests and examples.
    pub fn example() -> Self {
        let mut cmd = Self {
            header: Header::new(0, 0.0, 0, 0),
            ..Self::ZERO
        };
        let window = Self::EXAMPLE_WINDOW;
        // The window and angles are valid by construction; on the impossible failure the
        // partly filled command is returned and fails validation in the caller's test.
        let _ = cmd.fill_from(&window, |t| (0.1 + 1.0e-5 * t, -0.02 + 2.0e-6 * t));
        cmd
    }
}

impl Validate for GuidanceCommand {
    fn validate(&self) -> Result<(), InvalidField> {
        self.header.validate_in(Self::TYPE_NAME)?;
        self.validate_body()
    }
}

#[cfg(test)]
mod tests {
    //! `angles_at` and `fill_from`. Truth: closed-form linear functions (interpolation of
    //! linear data reproduces them), the chord of the two bracketing samples for nonlinear
    //! data, and the sample-time formula of `sample_time_s`.

    use super::*;
    use crate::validate::Reason;

    /// \[rad\] rounding tolerance for interpolating linear data with general (non-dyadic) times:
    /// a handful of roundings of values of order 0.2 rad.
    const LINEAR_TOL_RAD: f64 = 1.0e-14;

    fn window(t0: f64, t1: f64, n: u32) -> CommandWindow {
        CommandWindow {
            t_start_s: t0,
            t_end_s: t1,
            n_samples: n,
            ..GuidanceCommand::EXAMPLE_WINDOW
        }
    }

    #[test]
    fn interpolation_is_exact_on_linear_data_with_dyadic_times() {
        // Window of length n−1 seconds: the time scale is exactly 1, samples at integer
        // seconds, angles k/1024 and −k/2048: every operation below is exact in binary.
        let n = COMMAND_SAMPLES as u32;
        let w = window(0.0, (n - 1) as f64, n);
        let cmd = GuidanceCommand::sampled(Header::default(), &w, |t| (t / 1024.0, -t / 2048.0))
            .expect("valid window");
        for i in 0..(4 * (n - 1)) {
            let t = i as f64 * 0.25;
            assert_eq!(cmd.angles_at(t), (t / 1024.0, -t / 2048.0), "t = {t}");
        }
    }

    #[test]
    fn interpolation_reproduces_linear_data_within_rounding() {
        let w = window(1000.0, 8200.0, 512);
        let (a0, a1, b0, b1) = (0.1, 1.0e-5, -0.02, 2.0e-6);
        let cmd = GuidanceCommand::sampled(Header::default(), &w, |t| (a0 + a1 * t, b0 + b1 * t))
            .expect("valid window");
        let mut worst = 0.0f64;
        // 10 000 times spread over the window with an irrational step (no alignment to samples).
        for i in 0..10_000 {
            let t = 1000.0 + (i as f64 * core::f64::consts::SQRT_2 * 0.5).rem_euclid(7200.0);
            let (alpha, beta) = cmd.angles_at(t);
            worst = worst
                .max((alpha - (a0 + a1 * t)).abs())
                .max((beta - (b0 + b1 * t)).abs());
        }
        assert!(worst <= LINEAR_TOL_RAD, "worst error {worst:e} rad");
    }

    #[test]
    fn interpolation_is_the_chord_between_bracketing_samples() {
        let w = window(0.0, 3600.0, 100);
        let cmd = GuidanceCommand::sampled(Header::default(), &w, |t| {
            ((t / 500.0).sin(), 0.3 * (t / 700.0).cos())
        })
        .expect("valid window");
        for k in 0..99 {
            let (t_k, t_k1) = (cmd.sample_time_s(k), cmd.sample_time_s(k + 1));
            for frac in [0.25, 0.5, 0.9] {
                let t = t_k + frac * (t_k1 - t_k);
                let (alpha, beta) = cmd.angles_at(t);
                let chord_a = cmd.alpha_rad[k] + frac * (cmd.alpha_rad[k + 1] - cmd.alpha_rad[k]);
                let chord_b = cmd.beta_rad[k] + frac * (cmd.beta_rad[k + 1] - cmd.beta_rad[k]);
                assert!(
                    (alpha - chord_a).abs() <= LINEAR_TOL_RAD,
                    "k {k} frac {frac}"
                );
                assert!(
                    (beta - chord_b).abs() <= LINEAR_TOL_RAD,
                    "k {k} frac {frac}"
                );
            }
            // At a sample time the sample itself comes back.
            let (alpha, _) = cmd.angles_at(t_k);
            assert!((alpha - cmd.alpha_rad[k]).abs() <= LINEAR_TOL_RAD);
        }
    }

    #[test]
    fn interpolation_clamps_at_both_ends() {
        let cmd = GuidanceCommand::example();
        let n = cmd.n_samples as usize;
        let first = (cmd.alpha_rad[0], cmd.beta_rad[0]);
        let last = (cmd.alpha_rad[n - 1], cmd.beta_rad[n - 1]);
        for t in [
            cmd.t_start_s,
            cmd.t_start_s - 1.0,
            -1.0e9,
            f64::NEG_INFINITY,
        ] {
            assert_eq!(cmd.angles_at(t), first, "t = {t}");
        }
        for t in [cmd.t_end_s, cmd.t_end_s + 1.0e-9, 1.0e12, f64::INFINITY] {
            assert_eq!(cmd.angles_at(t), last, "t = {t}");
        }
        let (a, b) = cmd.angles_at(f64::NAN);
        assert!(a.is_nan() && b.is_nan());
    }

    #[test]
    fn single_and_two_sample_commands() {
        let one =
            GuidanceCommand::sampled(Header::default(), &window(0.0, 180.0, 1), |_| (0.2, 0.1))
                .expect("valid");
        for t in [-5.0, 0.0, 90.0, 180.0, 500.0] {
            assert_eq!(one.angles_at(t), (0.2, 0.1));
        }
        // Two samples: the straight line between the window's endpoints.
        let two =
            GuidanceCommand::sampled(Header::default(), &window(0.0, 4.0, 2), |t| (t / 8.0, 0.0))
                .expect("valid");
        assert_eq!(two.angles_at(1.0), (0.125, 0.0));
        assert_eq!(two.angles_at(3.0), (0.375, 0.0));
    }

    #[test]
    fn unvalidated_sample_counts_never_index_out_of_bounds() {
        let mut cmd = GuidanceCommand::example();
        for n in [
            0,
            1,
            2,
            COMMAND_SAMPLES as u32,
            COMMAND_SAMPLES as u32 + 1,
            u32::MAX,
        ] {
            cmd.n_samples = n;
            let (a, b) = cmd.angles_at(0.5 * (cmd.t_start_s + cmd.t_end_s));
            assert!(a.is_finite() && b.is_finite(), "n = {n}");
        }
        // A degenerate window returns the first sample instead of dividing by zero.
        cmd.n_samples = 512;
        cmd.t_end_s = cmd.t_start_s;
        assert_eq!(
            cmd.angles_at(cmd.t_start_s + 1.0),
            (cmd.alpha_rad[0], cmd.beta_rad[0])
        );
    }

    #[test]
    fn fill_from_samples_at_equal_steps_with_both_endpoints() {
        let w = window(100.0, 7300.0, 512);
        let mut times = Vec::new();
        let cmd = GuidanceCommand::sampled(Header::default(), &w, |t| {
            times.push(t);
            (0.0, 0.0)
        })
        .expect("valid");
        assert_eq!(times.len(), 512);
        assert_eq!(times[0], 100.0);
        assert_eq!(times[511], 7300.0);
        let h = 7200.0 / 511.0;
        for (k, pair) in times.windows(2).enumerate() {
            assert!(pair[1] > pair[0]);
            // Closed form t_k = t0 + k·h, to rounding of values ~1e4 s.
            assert!((pair[0] - (100.0 + k as f64 * h)).abs() < 1.0e-11, "k {k}");
        }
        for (k, &t) in times.iter().enumerate() {
            assert_eq!(t, cmd.sample_time_s(k));
        }
    }

    #[test]
    fn fill_from_zeroes_the_tail_and_forces_cutoff_to_zero_when_not_final() {
        let mut cmd = GuidanceCommand::example(); // 512 non-zero samples
        let mut w = window(0.0, 180.0, 10);
        w.cutoff_t_s = 99.0; // ignored: not final
        cmd.fill_from(&w, |t| (t / 1000.0, 0.01)).expect("valid");
        assert_eq!(cmd.n_samples, 10);
        assert_eq!(cmd.cutoff_t_s, 0.0);
        assert!(cmd.alpha_rad[10..].iter().all(|&a| a == 0.0));
        assert!(cmd.beta_rad[10..].iter().all(|&b| b == 0.0));
        assert_eq!(cmd.alpha_rad[9], 0.18);
        // Final interval: the cut-off is kept.
        w.final_interval = true;
        w.cutoff_t_s = 150.0;
        cmd.fill_from(&w, |_| (0.0, 0.0)).expect("valid");
        assert_eq!((cmd.final_interval, cmd.cutoff_t_s), (1, 150.0));
    }

    #[test]
    fn fill_from_rejects_bad_windows_and_bad_angles() {
        let mut cmd = GuidanceCommand::ZERO;
        let mut calls = 0;
        let e = cmd.fill_from(&window(0.0, 10.0, 0), |_| {
            calls += 1;
            (0.0, 0.0)
        });
        assert_eq!(
            e.map_err(|e| (e.field, e.reason)),
            Err(("n_samples", Reason::OutOfRange))
        );
        assert_eq!(calls, 0, "closure must not run on a bad sample count");
        let e = cmd.fill_from(&window(10.0, 10.0, 5), |_| (0.0, 0.0));
        assert_eq!(e.map_err(|e| e.field), Err("t_end_s"));
        let e = cmd.fill_from(&window(0.0, 10.0, 5), |t| {
            (if t > 5.0 { f64::NAN } else { 0.0 }, 0.0)
        });
        let e = e.expect_err("NaN angle");
        assert_eq!((e.field, e.reason), ("alpha_rad", Reason::NonFinite));
        assert_eq!(e.index.0, Some(3)); // samples at 0, 2.5, 5, 7.5, 10 s: first NaN at k = 3
    }
}
