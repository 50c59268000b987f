//! `hil/plant/state`: the plant's navigation and attitude output, every tick.

use iceoryx2::prelude::ZeroCopySend;

use crate::msg::Header;
use crate::schema::WireLayout;
use crate::validate::{limits, Check, FieldValue, InvalidField, Validate};

/// Indices into [`PlantState::nav_polar`] (the polar state `[r, ξ, φ, v_r, v_t, v_n]` of the
/// paper, eq. 2 and eqs. 3–8).
pub mod polar {
    /// \[m\] radius r.
    pub const R_M: usize = 0;
    /// \[rad\] absolute longitude ξ, continuous (unwrapped: grows by 2π per revolution).
    pub const XI_RAD: usize = 1;
    /// \[rad\] latitude φ, in [−π/2, π/2].
    pub const PHI_RAD: usize = 2;
    /// [m/s] radial velocity v_r (along r̂).
    pub const VR_M_S: usize = 3;
    /// [m/s] transverse (eastward) velocity v_t (along t̂).
    pub const VT_M_S: usize = 4;
    /// [m/s] normal (northward) velocity v_n (along n̂).
    pub const VN_M_S: usize = 5;
    /// Field names used in validation errors, by index.
    pub const NAMES: [&str; 6] = [
        "nav_polar.r_m",
        "nav_polar.xi_rad",
        "nav_polar.phi_rad",
        "nav_polar.v_r_m_s",
        "nav_polar.v_t_m_s",
        "nav_polar.v_n_m_s",
    ];
}

wire_bits! {
    /// Bits of [`PlantState::flags`].
    pub mod plant_flags: u32 {
        /// Thrust has been cut off for good: the guidance's cut-off time (τ = 1) has passed.
        /// Set from the tick at or after `GuidanceCommand::cutoff_t_s` on; `thrust_on` is 0.
        const THRUST_CUT_OFF = 1 << 0;
        /// This is the last tick of the run (tick limit or cut-off reached): readers process it,
        /// answer it, and then finish.
        const FINAL_TICK = 1 << 1;
        /// Real-time mode: the wheel telemetry for the previous tick was late or invalid, so the
        /// plant integrated it with the last valid applied torque (zero-order hold).
        const TORQUE_HELD = 1 << 2;
        /// The plant rejected at least one input message (failed validation) since the previous
        /// tick; see its heartbeat counters.
        const INPUT_REJECTED = 1 << 3;
    }
}

wire_struct! {
    #[type_name("hil::PlantState")]
    /// Plant state of one tick: navigation state, mass and attitude.
    ///
    /// | | |
    /// |---|---|
    /// | service | `hil/plant/state` ([`crate::Topic::PlantState`]) |
    /// | publisher | plant (the truth model), exactly one |
    /// | readers | guidance (navigation at its sampling times), attitude (navigation, attitude, rates every tick), rig (recording), optionally wheels |
    /// | rate | every tick (control period, default 1 s of simulation time; in lockstep as fast as the loop runs) |
    /// | late | lockstep: a reader waits; past its input deadline it reports a fault and the rig stops the run. Real time: attitude holds its last torque command and counts a miss |
    /// | invalid | the reader drops it, counts it ([`crate::RejectCounter`]) and treats the tick as late |
    ///
    /// Frames (see the `frames` crate): ECI is the equator and equinox of the epoch; the local
    /// frame (r̂, t̂, n̂) is radial, east, north (paper eq. 2); the body frame is the
    /// spacecraft's principal axes, thrust along body x̂.
    #[derive(Default, PartialEq)]
    pub struct PlantState {
        /// Common header; `header.tick` is this state's tick and `header.t_s` its time.
        pub header: Header,
        /// Polar navigation state `[r_m, xi_rad, phi_rad, v_r_m_s, v_t_m_s, v_n_m_s]`, indices
        /// in [`polar`]: radius \[m\] in (0, `R_MAX_M`]; longitude ξ \[rad\], continuous
        /// (unwrapped), finite; latitude φ \[rad\] in [−π/2, π/2]; velocity components [m/s] along
        /// the local r̂, t̂, n̂, each within ±`SPEED_MAX_M_S`. Read by guidance (state deviation
        /// at sampling times, paper eq. 23) and attitude (commanded attitude, eqs. 35–37).
        pub nav_polar: [f64; 6],
        /// \[m\] ECI position, each component within ±`R_MAX_M` and norm > 0. Read by the rig
        /// (recording, final errors) and by consumers that want Cartesian data.
        pub r_eci_m: [f64; 3],
        /// [m/s] ECI velocity, each component within ±`SPEED_MAX_M_S`. Read as `r_eci_m`.
        pub v_eci_m_s: [f64; 3],
        /// \[kg\] spacecraft mass, in (0, `MASS_MAX_KG`]. Read by the rig (recording).
        pub mass_kg: f64,
        /// [-] attitude matrix R, row-major: row i is body axis i expressed in ECI (paper
        /// eq. 38), so `v_body = R · v_eci`. A proper rotation within `DCM_ORTHONORMAL_TOL`.
        /// Read by attitude (attitude error, eq. 42).
        pub dcm_body_eci: [f64; 9],
        /// [rad/s] body angular velocity relative to ECI, in body axes (ω of eqs. 39–40),
        /// each component within ±`OMEGA_MAX_RAD_S`. Read by attitude (rate term of eq. 42).
        pub omega_b_rad_s: [f64; 3],
        /// [kg m²] principal moments of inertia `[I_x, I_y, I_z]` (diagonal of I in body axes,
        /// eqs. 49–50), each in (0, `INERTIA_MAX_KG_M2`]. Read by attitude and wheels when
        /// they need it (gain scheduling, momentum management).
        pub inertia_kg_m2: [f64; 3],
        /// [-] bit set of the scenario's scripted events active at this tick (bit i: the
        /// i-th `[[event]]`); 0 without events. Every role applies the actions that are its
        /// own from these bits, so all of them act on the same ticks (`roles::events`).
        pub events: u64,
        /// [-] bit set of [`plant_flags`]; unknown bits make the message invalid.
        pub flags: u32,
        /// [-] 1 while the engine thrusts along body x̂, 0 after cut-off; other values invalid;
        /// 1 together with `THRUST_CUT_OFF` is inconsistent.
        pub thrust_on: u8,
        /// Reserved, written as zero, ignored by readers.
        pub reserved: [u8; 3],
    }
}

impl PlantState {
    /// \[m\] radius r (`nav_polar[polar::R_M]`).
    pub const fn r_m(&self) -> f64 {
        self.nav_polar[polar::R_M]
    }
    /// \[rad\] continuous longitude ξ.
    pub const fn xi_rad(&self) -> f64 {
        self.nav_polar[polar::XI_RAD]
    }
    /// \[rad\] latitude φ.
    pub const fn phi_rad(&self) -> f64 {
        self.nav_polar[polar::PHI_RAD]
    }
    /// True when `bit` (one of [`plant_flags`]) is set.
    pub const fn has_flag(&self, bit: u32) -> bool {
        self.flags & bit != 0
    }
}

impl PlantState {
    /// A valid state with plausible values (LEO departure, 3 s after start, attitude rotated
    /// 0.3 rad about ECI ẑ), for tests and examples.
    pub fn example() -> Self {
        let (s, c) = 0.3f64.sin_cos();
        Self {
            header: Header::new(3, 3.0, 0, 3),
            nav_polar: [6_778_136.3, 0.3, 0.01, 1.0, 7_668.6, -2.0],
            r_eci_m: [6_475_300.0, 2_003_000.0, 67_780.0],
            v_eci_m_s: [-2_267.0, 7_326.0, -2.0],
            mass_kg: 2_400.0,
            dcm_body_eci: [c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0],
            omega_b_rad_s: [1.0e-3, -2.0e-3, 5.0e-4],
            inertia_kg_m2: [1_200.0, 800.0, 800.0],
            events: 0,
            flags: 0,
            thrust_on: 1,
            reserved: [0; 3],
        }
    }
}

impl Validate for PlantState {
    fn validate(&self) -> Result<(), InvalidField> {
        let c = Check::new(Self::TYPE_NAME);
        self.header.validate_in(Self::TYPE_NAME)?;
        let n = &self.nav_polar;
        c.above_up_to(polar::NAMES[0], None, n[0], 0.0, limits::R_MAX_M)?;
        c.finite(polar::NAMES[1], None, n[1])?;
        let half_pi = core::f64::consts::FRAC_PI_2;
        c.within(polar::NAMES[2], None, n[2], -half_pi, half_pi)?;
        for (k, name) in polar::NAMES.iter().enumerate().skip(3) {
            c.within(
                name,
                None,
                n[k],
                -limits::SPEED_MAX_M_S,
                limits::SPEED_MAX_M_S,
            )?;
        }
        c.each_within("r_eci_m", &self.r_eci_m, limits::R_MAX_M)?;
        let r2 = self.r_eci_m.iter().map(|x| x * x).sum::<f64>();
        if r2 <= 0.0 {
            c.relation("r_eci_m", FieldValue::F64(r2.sqrt()), "|r_eci_m| > 0")?;
        }
        c.each_within("v_eci_m_s", &self.v_eci_m_s, limits::SPEED_MAX_M_S)?;
        c.above_up_to("mass_kg", None, self.mass_kg, 0.0, limits::MASS_MAX_KG)?;
        c.rotation(
            "dcm_body_eci",
            &self.dcm_body_eci,
            limits::DCM_ORTHONORMAL_TOL,
        )?;
        c.each_within(
            "omega_b_rad_s",
            &self.omega_b_rad_s,
            limits::OMEGA_MAX_RAD_S,
        )?;
        for (i, &v) in self.inertia_kg_m2.iter().enumerate() {
            c.above_up_to("inertia_kg_m2", Some(i), v, 0.0, limits::INERTIA_MAX_KG_M2)?;
        }
        c.bits("flags", self.flags as u64, plant_flags::ALL as u64)?;
        c.int_within("thrust_on", self.thrust_on as u64, 0, 1)?;
        if self.thrust_on == 1 && self.has_flag(plant_flags::THRUST_CUT_OFF) {
            c.relation(
                "thrust_on",
                FieldValue::U64(1),
                "thrust_on = 0 once THRUST_CUT_OFF is set",
            )?;
        }
        Ok(())
    }
}
