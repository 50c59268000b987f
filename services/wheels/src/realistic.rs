//! Three HR16-class reaction wheels along the body axes (`docs/plant-models.md`, "Reaction
//! wheels"; the shape follows established wheel simulators such as Basilisk's reaction-wheel
//! effector and flight wheel electronics).

use crate::{
    WheelModel, WheelOutput, WheelsError, FAULT_DELAY_OVERFLOW, FAULT_INVALID_COMMAND,
    FAULT_INVALID_STEP, FAULT_OVERSPEED, LIMIT_CLIP, LIMIT_DEADBAND, LIMIT_FAULT, LIMIT_POWER,
    LIMIT_SPEED, N_WHEELS,
};
use ipc_types::range::{InvalidValue, Range};
use serde::{Deserialize, Serialize};

/// Capacity of the dead-time line: at most this many commands can be in flight, i.e. the
/// step must satisfy `dt_s > dead_time_s / (DELAY_CAPACITY − 1)` (0.08 ms for 5 ms).
pub const DELAY_CAPACITY: usize = 64;

/// [s] times closer than this are the same instant (dead-time bookkeeping).
const TIME_EPS_S: f64 = 1e-12;

/// Per sub-step constants of the three wheels (one `exp` each per segment and wheel).
#[derive(Debug, Clone, Copy)]
struct Substep {
    /// [s] sub-step length.
    h: f64,
    /// `e^{−h/τ} − 1` of the lag (0 when the lag is off).
    lag_em1: f64,
    /// Per wheel, `1 − e^{−c_v h/J_s}` (0 without viscous friction).
    visc_frac: [f64; N_WHEELS],
    /// Per wheel, [N m s/rad] `c_v/(1 − e^{−c_v h/J_s})`, or `J_s/h` without viscous
    /// friction.
    cut_gain: [f64; N_WHEELS],
}

/// The friction law's levels of one wheel: the configuration's, times the wheel's friction
/// factor ([`RealisticWheels::set_friction_scale`]).
#[derive(Debug, Clone, Copy)]
struct Friction {
    /// [N m] Coulomb level `F_c`.
    coulomb_nm: f64,
    /// [N m] static (breakaway) level `F_s`.
    static_nm: f64,
    /// [N m s/rad] viscous coefficient `c_v`.
    viscous_nm_s: f64,
}

/// [rad/s] 6000 rpm.
const RPM_6000_RAD_S: f64 = 6000.0 * std::f64::consts::TAU / 60.0;

/// Parameters of [`RealisticWheels`] (scenario section `[wheels.realistic]`); the three
/// wheels share them. Defaults: an HR16-class wheel (`docs/plant-models.md`); values marked
/// "choice" are not datasheet figures but plausible values of this class, stated here.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealisticConfig {
    /// [N m s] momentum capacity `H_max` at `max_speed_rad_s`, in (0, 1e4]. Default 100 (the largest of the
    /// HR16's 50/75/100 N m s options). Sets the spin inertia `J_s = H_max/Ω_max`
    /// (0.159 kg m² by default).
    pub max_momentum_nms: f64,
    /// [rad/s] speed limit `Ω_max` of the speed cut, in (0, 1e4]. Default 628.3 (6000 rpm,
    /// HR16).
    pub max_speed_rad_s: f64,
    /// [N m] motor torque clip `u_max`, in (0, 100]. Default 0.2 (HR16 class 0.1–0.2 N m; the upper value,
    /// as in Basilisk's HR16 preset).
    pub max_torque_nm: f64,
    /// [N m] deadband `u_min`: smaller commands give no torque, in [0, max_torque_nm).
    /// Default 1e-5 (HR16 preset).
    pub min_torque_nm: f64,
    /// [W] mechanical power limit `|u Ω| ≤ P_max`, 0 (no limit) or in (0, 1e5]. Default 100
    /// (choice: full
    /// torque up to 4775 rpm, 0.159 N m at 6000 rpm).
    pub max_power_w: f64,
    /// [N m] Coulomb friction `F_c`, in [0, 1]. Default 5e-4 (HR16 preset).
    pub coulomb_friction_nm: f64,
    /// [N m] static (breakaway) friction `F_s`, in [coulomb_friction_nm, 1]; with `F_s > F_c` the kinetic friction
    /// follows the Stribeck curve `F_c + (F_s − F_c) exp(−(Ω/Ω_st)²)`. Default 5e-4 (= F_c,
    /// i.e. no Stribeck effect).
    pub static_friction_nm: f64,
    /// [rad/s] Stribeck speed `Ω_st`, in (0, 1e4]. Default 0.1 (choice; inactive while `F_s = F_c`).
    pub stribeck_speed_rad_s: f64,
    /// [N m s/rad] viscous friction coefficient `c_v`, in [0, 1]. Default 2e-5 (choice: 12.6 mN m and
    /// 7.9 W of drag at 6000 rpm, the order of a wheel of this class).
    pub viscous_friction_nm_s: f64,
    /// [N m] torque command resolution (LSB), 0 (continuous) or in (0, max_torque_nm]. Default 0.2/2¹⁵ = 6.1035e-6
    /// (choice: a 16-bit signed command word over ±`max_torque_nm`).
    pub torque_lsb_nm: f64,
    /// [s] command dead time (transport + processing), in [0, 1]. Default 0.005 (middle of the 2–10 ms
    /// of `docs/plant-models.md`).
    pub dead_time_s: f64,
    /// [s] time constant of the first-order lag of the motor torque, 0 (no lag) or in
    /// (0, 10]. Default 0.02 (choice).
    pub lag_time_constant_s: f64,
    /// [rad/s] over-speed fault threshold: above it the fault latches and the motor is
    /// disabled until a clear-fault command; in (0, 1e4]. Default 691.2 (choice: 110 % of 6000 rpm).
    pub overspeed_fault_rad_s: f64,
    /// [s] longest internal integration sub-step, in [1e-6, 1]. Default 0.01 (limits and friction are
    /// re-evaluated every sub-step; lag, dead time and friction are otherwise exact).
    pub max_substep_s: f64,
    /// [rad/s] wheel speeds at start and after a reset, each in [−1e4, 1e4]. Default 0.
    pub initial_speed_rad_s: [f64; N_WHEELS],
}

impl Default for RealisticConfig {
    fn default() -> Self {
        Self {
            max_momentum_nms: 100.0,
            max_speed_rad_s: RPM_6000_RAD_S,
            max_torque_nm: 0.2,
            min_torque_nm: 1e-5,
            max_power_w: 100.0,
            coulomb_friction_nm: 5e-4,
            static_friction_nm: 5e-4,
            stribeck_speed_rad_s: 0.1,
            viscous_friction_nm_s: 2e-5,
            torque_lsb_nm: 0.2 / 32768.0,
            dead_time_s: 0.005,
            lag_time_constant_s: 0.02,
            overspeed_fault_rad_s: 1.1 * RPM_6000_RAD_S,
            max_substep_s: 0.01,
            initial_speed_rad_s: [0.0; N_WHEELS],
        }
    }
}

impl RealisticConfig {
    /// Checks every parameter against the range of its field doc (keys `realistic.*`).
    pub fn validate(&self) -> Result<(), WheelsError> {
        Ok(self.check_ranges().map_err(|e| e.within("realistic"))?)
    }

    fn check_ranges(&self) -> Result<(), InvalidValue> {
        let speed = Range::open_closed(0.0, 1e4).unit("rad/s");
        let torque = Range::open_closed(0.0, 100.0).unit("N m");
        let friction = Range::closed(0.0, 1.0).unit("N m");
        Range::open_closed(0.0, 1e4)
            .unit("N m s")
            .check("max_momentum_nms", self.max_momentum_nms)?;
        speed.check("max_speed_rad_s", self.max_speed_rad_s)?;
        torque.check("max_torque_nm", self.max_torque_nm)?;
        Range::closed_open(0.0, self.max_torque_nm)
            .hi_from("max_torque_nm")
            .unit("N m")
            .check("min_torque_nm", self.min_torque_nm)?;
        Range::open_closed(0.0, 1e5)
            .or_zero("no limit")
            .unit("W")
            .check("max_power_w", self.max_power_w)?;
        friction.check("coulomb_friction_nm", self.coulomb_friction_nm)?;
        Range::closed(self.coulomb_friction_nm, 1.0)
            .lo_from("coulomb_friction_nm")
            .unit("N m")
            .check("static_friction_nm", self.static_friction_nm)?;
        speed.check("stribeck_speed_rad_s", self.stribeck_speed_rad_s)?;
        Range::closed(0.0, 1.0)
            .unit("N m s/rad")
            .check("viscous_friction_nm_s", self.viscous_friction_nm_s)?;
        Range::open_closed(0.0, self.max_torque_nm)
            .hi_from("max_torque_nm")
            .or_zero("continuous")
            .unit("N m")
            .check("torque_lsb_nm", self.torque_lsb_nm)?;
        Range::closed(0.0, 1.0)
            .unit("s")
            .check("dead_time_s", self.dead_time_s)?;
        Range::open_closed(0.0, 10.0)
            .or_zero("no lag")
            .unit("s")
            .check("lag_time_constant_s", self.lag_time_constant_s)?;
        speed.check("overspeed_fault_rad_s", self.overspeed_fault_rad_s)?;
        Range::closed(1e-6, 1.0)
            .unit("s")
            .check("max_substep_s", self.max_substep_s)?;
        Range::closed(-1e4, 1e4)
            .unit("rad/s")
            .check_each("initial_speed_rad_s", &self.initial_speed_rad_s)
    }

    /// [kg m²] spin-axis inertia `J_s = H_max/Ω_max`.
    pub fn spin_inertia_kg_m2(&self) -> f64 {
        self.max_momentum_nms / self.max_speed_rad_s
    }
}

/// The evolving state of [`RealisticWheels`] (serde), see [`RealisticWheels::snapshot`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealisticSnapshot {
    /// [rad/s] wheel speeds.
    pub omega_rad_s: [f64; N_WHEELS],
    /// [N m] first-order lag states.
    pub lag_nm: [f64; N_WHEELS],
    /// [N m] command out of the dead time.
    pub active_cmd_nm: [f64; N_WHEELS],
    /// [s] release times of the commands in flight (ring buffer, `DELAY_CAPACITY` long).
    pub pending_s: Vec<f64>,
    /// [N m] commands in flight.
    pub pending_cmd: Vec<[f64; N_WHEELS]>,
    /// Ring head.
    pub pending_head: usize,
    /// Ring length.
    pub pending_len: usize,
    /// Latched fault bits.
    pub latched: u32,
}

/// Three wheels, wheel `i` along body axis `i`.
///
/// Per wheel and per step, the body-torque request `M_i` becomes the motor torque through:
///
/// 1. motor command `u = −M_i` (sign convention of the crate doc); a non-finite request is
///    replaced by 0 (`FAULT_INVALID_COMMAND`);
/// 2. quantization of the command word to `torque_lsb_nm` (round to nearest);
/// 3. dead time: the command takes effect `dead_time_s` after the start of the step
///    (the previous command applies until then; exact, the step is split there);
/// 4. first-order lag `τ ẋ = u_cmd − x` (integrated exactly);
/// 5. torque clip at `±u_max` → deadband (`|u| < u_min` gives 0) → power limit
///    (`|u| ≤ P_max/|Ω|`) → one-sided speed cut (torque that would drive `|Ω|` beyond
///    `Ω_max` within the sub-step is removed; braking torque is never cut);
/// 6. a latched over-speed fault disables the motor (`u = 0`).
///
/// The wheel obeys `J_s Ω̇ = u − f(Ω)` with `f = sgn(Ω)(F_c + (F_s − F_c) e^{−(Ω/Ω_st)²}) +
/// c_v Ω` while it turns, and sticks at `Ω = 0` while `|u| ≤ F_s`. Within a sub-step the
/// motor torque and the Coulomb/Stribeck level are held and the linear ODE is solved in
/// closed form, including a zero crossing; so for a constant torque, Coulomb and viscous
/// friction are exact at any sub-step. Limits and the Stribeck level are re-evaluated each
/// sub-step (at most `max_substep_s`).
#[derive(Debug, Clone)]
pub struct RealisticWheels {
    config: RealisticConfig,
    j_s: f64,
    omega_rad_s: [f64; N_WHEELS],
    lag_nm: [f64; N_WHEELS],
    active_cmd_nm: [f64; N_WHEELS],
    pending_s: [f64; DELAY_CAPACITY],
    pending_cmd: [[f64; N_WHEELS]; DELAY_CAPACITY],
    pending_head: usize,
    pending_len: usize,
    latched: u32,
    /// Per wheel, the factor on its friction levels (1: the configuration's); an input
    /// set by [`Self::set_friction_scale`], not evolving state.
    friction_scale: [f64; N_WHEELS],
}

impl RealisticWheels {
    /// Validates `config` and starts at `initial_speed_rad_s`, with no command in flight.
    pub fn new(config: RealisticConfig) -> Result<Self, WheelsError> {
        config.validate()?;
        Ok(Self {
            j_s: config.spin_inertia_kg_m2(),
            omega_rad_s: config.initial_speed_rad_s,
            lag_nm: [0.0; N_WHEELS],
            active_cmd_nm: [0.0; N_WHEELS],
            pending_s: [0.0; DELAY_CAPACITY],
            pending_cmd: [[0.0; N_WHEELS]; DELAY_CAPACITY],
            pending_head: 0,
            pending_len: 0,
            latched: 0,
            friction_scale: [1.0; N_WHEELS],
            config,
        })
    }

    /// Everything that evolves (speeds, lag, command in flight, latched faults), for a
    /// checkpoint; [`Self::restore`] continues bit for bit.
    pub fn save(&self) -> RealisticSnapshot {
        RealisticSnapshot {
            omega_rad_s: self.omega_rad_s,
            lag_nm: self.lag_nm,
            active_cmd_nm: self.active_cmd_nm,
            pending_s: self.pending_s.to_vec(),
            pending_cmd: self.pending_cmd.to_vec(),
            pending_head: self.pending_head,
            pending_len: self.pending_len,
            latched: self.latched,
        }
    }

    /// Rebuilds a model from its configuration and a [`Self::snapshot`].
    pub fn restore(config: RealisticConfig, st: &RealisticSnapshot) -> Result<Self, WheelsError> {
        let mut w = Self::new(config)?;
        if st.pending_s.len() != DELAY_CAPACITY || st.pending_cmd.len() != DELAY_CAPACITY {
            return Err(WheelsError::Checkpoint(
                "dead-time buffer length differs from DELAY_CAPACITY",
            ));
        }
        w.omega_rad_s = st.omega_rad_s;
        w.lag_nm = st.lag_nm;
        w.active_cmd_nm = st.active_cmd_nm;
        w.pending_s.copy_from_slice(&st.pending_s);
        w.pending_cmd.copy_from_slice(&st.pending_cmd);
        w.pending_head = st.pending_head % DELAY_CAPACITY;
        w.pending_len = st.pending_len.min(DELAY_CAPACITY);
        w.latched = st.latched;
        Ok(w)
    }

    /// The configuration in use.
    pub fn config(&self) -> &RealisticConfig {
        &self.config
    }

    /// [kg m²] spin inertia `J_s` of each wheel.
    pub fn spin_inertia_kg_m2(&self) -> f64 {
        self.j_s
    }

    /// [rad/s] current wheel speeds relative to the body.
    pub fn wheel_speed_rad_s(&self) -> [f64; N_WHEELS] {
        self.omega_rad_s
    }

    /// Per wheel, the factor on the friction levels (1: the configuration's).
    pub fn friction_scale(&self) -> [f64; N_WHEELS] {
        self.friction_scale
    }

    /// Latched fault bits (`FAULT_OVERSPEED`).
    pub fn latched_faults(&self) -> u32 {
        self.latched
    }

    fn quantize(&self, u: f64) -> f64 {
        let lsb = self.config.torque_lsb_nm;
        if lsb > 0.0 {
            (u / lsb).round() * lsb
        } else {
            u
        }
    }

    fn push_command(&mut self, cmd: [f64; N_WHEELS]) -> bool {
        let mut overflow = false;
        if self.pending_len == DELAY_CAPACITY {
            // Apply the oldest command early rather than lose the newest one.
            self.active_cmd_nm = self.pending_cmd[self.pending_head];
            self.pending_head = (self.pending_head + 1) % DELAY_CAPACITY;
            self.pending_len -= 1;
            overflow = true;
        }
        let k = (self.pending_head + self.pending_len) % DELAY_CAPACITY;
        self.pending_s[k] = self.config.dead_time_s;
        self.pending_cmd[k] = cmd;
        self.pending_len += 1;
        overflow
    }

    /// The friction levels of wheel `i` (the configuration's × its friction factor).
    fn friction(&self, i: usize) -> Friction {
        let (c, k) = (&self.config, self.friction_scale[i]);
        Friction {
            coulomb_nm: c.coulomb_friction_nm * k,
            static_nm: c.static_friction_nm * k,
            viscous_nm_s: c.viscous_friction_nm_s * k,
        }
    }

    /// Kinetic friction level [N m] at speed magnitude `s` [rad/s] (Coulomb + Stribeck).
    fn kinetic_nm(&self, f: &Friction, s: f64) -> f64 {
        let bump = f.static_nm - f.coulomb_nm;
        if bump > 0.0 {
            let x = s / self.config.stribeck_speed_rad_s;
            f.coulomb_nm + bump * (-x * x).exp()
        } else {
            f.coulomb_nm
        }
    }

    fn substep_consts(&self, h: f64) -> Substep {
        let c = &self.config;
        let lag_em1 = if c.lag_time_constant_s > 0.0 {
            (-h / c.lag_time_constant_s).exp_m1()
        } else {
            0.0
        };
        let mut visc_frac = [0.0; N_WHEELS];
        let mut cut_gain = [self.j_s / h; N_WHEELS];
        for i in 0..N_WHEELS {
            let f = self.friction(i);
            if f.viscous_nm_s > 0.0 {
                visc_frac[i] = self.visc_frac(&f, h);
                cut_gain[i] = f.viscous_nm_s / visc_frac[i];
            }
        }
        Substep {
            h,
            lag_em1,
            visc_frac,
            cut_gain,
        }
    }

    /// Speed after `h` [s] of `J_s Ω̇ = a − c_v Ω` from `w0` (closed form); `visc_frac` is
    /// `1 − e^{−c_v h/J_s}` for this `h`.
    fn linear(&self, f: &Friction, w0: f64, a_nm: f64, h: f64, visc_frac: f64) -> f64 {
        let cv = f.viscous_nm_s;
        if cv > 0.0 {
            w0 + (a_nm / cv - w0) * visc_frac
        } else {
            w0 + a_nm * h / self.j_s
        }
    }

    /// `1 − e^{−c_v h/J_s}` for an arbitrary `h` [s].
    fn visc_frac(&self, f: &Friction, h: f64) -> f64 {
        -(-(f.viscous_nm_s / self.j_s) * h).exp_m1()
    }

    /// Time [s] at which `J_s Ω̇ = a − c_v Ω` from `w0` reaches 0 (`a` opposes `w0`).
    fn crossing_time(&self, f: &Friction, w0: f64, a_nm: f64) -> f64 {
        let cv = f.viscous_nm_s;
        if cv > 0.0 {
            let w_inf = a_nm / cv;
            (-w0 / w_inf).ln_1p() * self.j_s / cv
        } else {
            -w0 * self.j_s / a_nm
        }
    }

    /// Speed after one sub-step of wheel `i` from `w0` with motor torque `u` held,
    /// friction included (closed form, with the zero crossing and stiction handled).
    fn integrate(&self, i: usize, w0: f64, u: f64, sub: &Substep) -> f64 {
        let f = self.friction(i);
        let (h, frac) = (sub.h, sub.visc_frac[i]);
        if w0 == 0.0 {
            if u.abs() <= f.static_nm {
                return 0.0;
            }
            let a = u - u.signum() * self.kinetic_nm(&f, 0.0);
            return self.linear(&f, 0.0, a, h, frac);
        }
        let d = w0.signum();
        let a = u - d * self.kinetic_nm(&f, w0.abs());
        let w1 = self.linear(&f, w0, a, h, frac);
        if w1 * d > 0.0 {
            return w1;
        }
        let rest = h - self.crossing_time(&f, w0, a).min(h);
        if u.abs() <= f.static_nm || rest <= 0.0 {
            return 0.0;
        }
        let a = u - u.signum() * self.kinetic_nm(&f, 0.0);
        self.linear(&f, 0.0, a, rest, self.visc_frac(&f, rest))
    }

    /// Largest torque magnitude [N m] along the rotation that keeps `|Ω_i|` ≤ `Ω_max` at the
    /// end of a sub-step, from the speed magnitude `s` [rad/s] (same closed form as
    /// [`Self::integrate`]); never negative.
    fn speed_cut_allowance_nm(&self, i: usize, s: f64, sub: &Substep) -> f64 {
        let f = self.friction(i);
        let allowance = self.kinetic_nm(&f, s)
            + f.viscous_nm_s * s
            + (self.config.max_speed_rad_s - s) * sub.cut_gain[i];
        allowance.max(0.0)
    }

    fn check_overspeed(&mut self, i: usize) {
        if self.omega_rad_s[i].abs() > self.config.overspeed_fault_rad_s {
            self.latched |= FAULT_OVERSPEED[i];
        }
    }

    /// One sub-step of wheel `i`; accumulates `∫u dt` and `∫f dt` [N m s].
    fn substep(
        &mut self,
        i: usize,
        sub: &Substep,
        motor: &mut f64,
        friction: &mut f64,
        flags: &mut u8,
    ) {
        let c = self.config;
        let h = sub.h;
        let cmd = self.active_cmd_nm[i];
        let x0 = self.lag_nm[i];
        let mut u = if c.lag_time_constant_s > 0.0 {
            let em1 = sub.lag_em1; // e^{−h/τ} − 1
            self.lag_nm[i] = cmd + (x0 - cmd) * (1.0 + em1);
            cmd - (x0 - cmd) * (c.lag_time_constant_s / h) * em1
        } else {
            self.lag_nm[i] = cmd;
            cmd
        };
        let w = self.omega_rad_s[i];
        if u.abs() > c.max_torque_nm {
            u = c.max_torque_nm.copysign(u);
            *flags |= LIMIT_CLIP;
        }
        if u.abs() < c.min_torque_nm {
            if u != 0.0 {
                *flags |= LIMIT_DEADBAND;
            }
            u = 0.0;
        }
        if c.max_power_w > 0.0 && (u * w).abs() > c.max_power_w {
            u = (c.max_power_w / w.abs()).copysign(u);
            *flags |= LIMIT_POWER;
        }
        if u * w > 0.0 {
            let allow = self.speed_cut_allowance_nm(i, w.abs(), sub);
            if u.abs() > allow {
                u = allow.copysign(u);
                *flags |= LIMIT_SPEED;
            }
        }
        self.check_overspeed(i);
        if self.latched & FAULT_OVERSPEED[i] != 0 {
            if u != 0.0 {
                *flags |= LIMIT_FAULT;
            }
            u = 0.0;
        }
        let w1 = self.integrate(i, w, u, sub);
        *motor += u * h;
        *friction += self.j_s * (w1 - w) - u * h;
        self.omega_rad_s[i] = w1;
        self.check_overspeed(i);
    }

    fn telemetry(&self) -> WheelOutput {
        WheelOutput {
            wheel_speed_rad_s: self.omega_rad_s,
            wheel_momentum_nms: self.omega_rad_s.map(|w| self.j_s * w),
            fault_bits: self.latched,
            ..WheelOutput::default()
        }
    }
}

impl WheelModel for RealisticWheels {
    fn step(&mut self, dt_s: f64, torque_request_b_nm: [f64; N_WHEELS]) -> WheelOutput {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            let mut out = self.telemetry();
            out.fault_bits |= FAULT_INVALID_STEP;
            return out;
        }
        let mut transient = 0;
        let mut cmd = [0.0; N_WHEELS];
        for (c, &req) in cmd.iter_mut().zip(torque_request_b_nm.iter()) {
            if req.is_finite() {
                *c = self.quantize(-req);
            } else {
                transient |= FAULT_INVALID_COMMAND;
            }
        }
        if self.push_command(cmd) {
            transient |= FAULT_DELAY_OVERFLOW;
        }

        let omega0 = self.omega_rad_s;
        let mut motor = [0.0; N_WHEELS];
        let mut friction = [0.0; N_WHEELS];
        let mut flags = [0u8; N_WHEELS];
        let mut t = 0.0;
        loop {
            while self.pending_len > 0 && self.pending_s[self.pending_head] <= t + TIME_EPS_S {
                self.active_cmd_nm = self.pending_cmd[self.pending_head];
                self.pending_head = (self.pending_head + 1) % DELAY_CAPACITY;
                self.pending_len -= 1;
            }
            let next = if self.pending_len > 0 {
                self.pending_s[self.pending_head]
            } else {
                f64::INFINITY
            };
            let seg_end = if next < dt_s - TIME_EPS_S { next } else { dt_s };
            let seg = seg_end - t;
            let n = (seg / self.config.max_substep_s).ceil().max(1.0) as usize;
            let sub = self.substep_consts(seg / n as f64);
            for _ in 0..n {
                for i in 0..N_WHEELS {
                    self.substep(i, &sub, &mut motor[i], &mut friction[i], &mut flags[i]);
                }
            }
            t = seg_end;
            if seg_end >= dt_s {
                break;
            }
        }
        for k in 0..self.pending_len {
            self.pending_s[(self.pending_head + k) % DELAY_CAPACITY] -= dt_s;
        }

        let mut out = self.telemetry();
        out.fault_bits |= transient;
        for i in 0..N_WHEELS {
            out.torque_b_nm[i] = -self.j_s * (self.omega_rad_s[i] - omega0[i]) / dt_s;
            out.motor_torque_nm[i] = motor[i] / dt_s;
            out.friction_nm[i] = friction[i] / dt_s;
            out.limit_flags[i] = flags[i];
            if flags[i] & (LIMIT_CLIP | LIMIT_POWER | LIMIT_SPEED) != 0 {
                out.saturated_mask |= 1 << i;
            }
        }
        out
    }

    fn clear_faults(&mut self) {
        self.latched = 0;
    }

    /// Wheel `i`'s friction law becomes `k_i · f(Ω)`: `F_c`, `F_s` and `c_v` all × `k_i`
    /// (the Stribeck speed unchanged). Non-finite or negative factors are ignored (the
    /// scenario refuses them at load).
    fn set_friction_scale(&mut self, scale: [f64; N_WHEELS]) {
        for (s, k) in self.friction_scale.iter_mut().zip(scale) {
            if k.is_finite() && k >= 0.0 {
                *s = k;
            }
        }
    }

    fn reset(&mut self) {
        self.omega_rad_s = self.config.initial_speed_rad_s;
        self.lag_nm = [0.0; N_WHEELS];
        self.active_cmd_nm = [0.0; N_WHEELS];
        self.pending_head = 0;
        self.pending_len = 0;
        self.latched = 0;
    }

    fn wheel_momentum_nms(&self) -> [f64; N_WHEELS] {
        self.omega_rad_s.map(|w| self.j_s * w)
    }
}

#[cfg(test)]
mod tests;
