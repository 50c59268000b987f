//! The closed loop in one process: truth plant, online VTD-NOG, PD-RM and wheels stepped
//! together on the control-period grid (architecture.md "Data flow per tick"):
//!
//! ```text
//! tick k at t = k·Δt:  nav(k) = plant.navigation()
//!                      guidance: at its sampling times, command(j) from nav(k)
//!                      attitude: torque_cmd(k) from nav(k) and command(j).angles_at(t)
//!                      wheels:   telemetry(k) from torque_cmd(k)
//!                      plant:    integrate [t, t + Δt] with telemetry(k) held (ZOH);
//!                                the last step is partial and ends at the cut-off.
//! ```
//!
//! The same order, with the same data, is what the four processes do in lockstep.

use std::sync::Arc;

use anyhow::{bail, Context};
use attitude::{AttitudeInput, Controller};
use guidance::online::{OnlineGuidance, UpdateInfo};
use guidance::tables::GuidanceTables;
use ipc_types::GuidanceCommand;
use nalgebra::{Matrix3, Vector3};
use plant::{Navigation, Plant, PlantConfig, PlantState};
use serde::{Deserialize, Serialize};
use wheels::{WheelModel, WheelOutput, Wheels, WheelsSnapshot};

use attitude::ControllerState;
use guidance::online::OnlineState;
use ipc_types::{CommandWindow, Header};
use plant::PlantCheckpoint;

use crate::scenario::Scenario;

/// Final errors against GEO and run figures (the JSON of `rig run --json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// [km] r_f − R_GEO.
    pub dr_km: f64,
    /// [deg] φ_f.
    pub dphi_deg: f64,
    /// [m/s] v_rf.
    pub dvr_m_s: f64,
    /// [m/s] v_tf − √(μ/R_GEO).
    pub dvt_m_s: f64,
    /// [m/s] v_nf.
    pub dvn_m_s: f64,
    /// [d] final (cut-off) time.
    pub tf_days: f64,
    /// [s] wall time of the loop.
    pub wall_s: f64,
    /// Plant ticks integrated.
    pub ticks: u64,
    /// Guidance intervals commanded.
    pub guidance_intervals: u64,
    /// True when the guidance reached τ = 1 (false: stopped early or by the safety limit).
    pub reached_tau1: bool,
    /// [N m] largest |applied torque| per body axis.
    pub max_torque_nm: [f64; 3],
    /// [deg] largest principal angle between R and R_c after the first hour.
    pub max_pointing_err_deg_after_1h: f64,
    /// [kg] final mass.
    pub mass_final_kg: f64,
    /// Final polar state [m, rad, rad, m/s, m/s, m/s].
    pub final_polar: [f64; 6],
}

/// One decimated per-tick record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickRecord {
    /// [s] time.
    pub t_s: f64,
    /// Navigation at the tick.
    pub nav: Navigation,
    /// [rad] commanded thrust angles.
    pub alpha_c: f64,
    /// [rad] commanded β.
    pub beta_c: f64,
    /// [rad] actual thrust angles (eqs. 47–48).
    pub alpha_a: f64,
    /// [rad] actual β.
    pub beta_a: f64,
    /// [rad] principal angle between R and R_c.
    pub pointing_err_rad: f64,
    /// [N m] applied body torque.
    pub torque_b_nm: [f64; 3],
    /// [m/s²] perturbed thrust acceleration parameter n0ᵖ (eq. 54).
    pub n0p_m_s2: f64,
}

/// Where a run's records go (files, memory, nowhere). Called only on recorded ticks, at
/// guidance updates and at the checkpoint, never on every tick.
pub trait Sink {
    /// A recorded tick.
    fn tick(&mut self, r: &TickRecord) -> anyhow::Result<()>;
    /// A guidance update.
    fn interval(&mut self, info: &UpdateInfo) -> anyhow::Result<()>;
    /// The loop's checkpoint at `run.checkpoint_at_tau` (default: dropped).
    fn checkpoint(&mut self, _c: &LoopCheckpoint) -> anyhow::Result<()> {
        Ok(())
    }
}

/// Version of [`LoopCheckpoint`]'s layout.
pub const CHECKPOINT_VERSION: u32 = 1;

/// A guidance command in serializable form.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandSnapshot {
    /// Header (tick, t, stamp, seq).
    pub header: (u64, f64, u64, u64),
    /// Window and bookkeeping.
    pub interval_j: u64,
    /// [s] window start.
    pub t_start_s: f64,
    /// [s] window end.
    pub t_end_s: f64,
    /// τ at the start.
    pub tau_start: f64,
    /// τ at the end.
    pub tau_end: f64,
    /// [s] t_f^(j).
    pub tf_s: f64,
    /// [s] cut-off (final interval).
    pub cutoff_t_s: f64,
    /// Samples in use.
    pub n_samples: u32,
    /// Final interval flag.
    pub final_interval: bool,
    /// [rad] α samples (all COMMAND_SAMPLES).
    pub alpha_rad: Vec<f64>,
    /// [rad] β samples.
    pub beta_rad: Vec<f64>,
}

impl CommandSnapshot {
    /// Copies a command.
    pub fn of(c: &GuidanceCommand) -> Self {
        Self {
            header: (c.header.tick, c.header.t_s, c.header.stamp_ns, c.header.seq),
            interval_j: c.interval_j,
            t_start_s: c.t_start_s,
            t_end_s: c.t_end_s,
            tau_start: c.tau_start,
            tau_end: c.tau_end,
            tf_s: c.tf_s,
            cutoff_t_s: c.cutoff_t_s,
            n_samples: c.n_samples,
            final_interval: c.final_interval != 0,
            alpha_rad: c.alpha_rad.to_vec(),
            beta_rad: c.beta_rad.to_vec(),
        }
    }

    /// Rebuilds the command (validated like any received command).
    pub fn to_command(&self) -> anyhow::Result<GuidanceCommand> {
        if self.alpha_rad.len() != ipc_types::COMMAND_SAMPLES
            || self.beta_rad.len() != ipc_types::COMMAND_SAMPLES
        {
            bail!(
                "checkpoint command has {} samples, this build carries {}",
                self.alpha_rad.len(),
                ipc_types::COMMAND_SAMPLES
            );
        }
        let mut c = GuidanceCommand::ZERO;
        c.header = Header::new(self.header.0, self.header.1, self.header.2, self.header.3);
        if self.n_samples == 0 {
            return Ok(c); // before the first guidance update
        }
        let w = CommandWindow {
            interval_j: self.interval_j,
            t_start_s: self.t_start_s,
            t_end_s: self.t_end_s,
            tau_start: self.tau_start,
            tau_end: self.tau_end,
            tf_s: self.tf_s,
            n_samples: self.n_samples,
            final_interval: self.final_interval,
            cutoff_t_s: self.cutoff_t_s,
        };
        let mut k = 0usize;
        c.fill_from(&w, |_| {
            let v = (self.alpha_rad[k], self.beta_rad[k]);
            k += 1;
            v
        })?;
        Ok(c)
    }
}

/// Everything the loop needs to continue bit for bit from the start of a tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopCheckpoint {
    /// [`CHECKPOINT_VERSION`].
    pub version: u32,
    /// Key of the guidance tables the run used (a checkpoint is refused with other tables).
    pub tables_key: u64,
    /// Next tick index.
    pub tick: u64,
    /// Truth plant.
    pub plant: PlantCheckpoint,
    /// Online guidance.
    pub guidance: OnlineState,
    /// Current command.
    pub cmd: CommandSnapshot,
    /// Attitude controller.
    pub controller: ControllerState,
    /// Wheels.
    pub wheels: WheelsSnapshot,
}

impl LoopCheckpoint {
    /// Writes the checkpoint (bincode, exact bits).
    pub fn write(&self, path: &std::path::Path) -> anyhow::Result<()> {
        let bytes = bincode::serialize(self)?;
        std::fs::write(path, bytes).with_context(|| format!("{}", path.display()))
    }

    /// Reads a checkpoint written by [`Self::write`].
    pub fn read(path: &std::path::Path) -> anyhow::Result<Self> {
        let bytes =
            std::fs::read(path).with_context(|| format!("checkpoint {}", path.display()))?;
        let c: Self = bincode::deserialize(&bytes)
            .with_context(|| format!("checkpoint {}: not a checkpoint file", path.display()))?;
        if c.version != CHECKPOINT_VERSION {
            bail!(
                "checkpoint {}: version {} (this build reads {CHECKPOINT_VERSION})",
                path.display(),
                c.version
            );
        }
        Ok(c)
    }
}

/// A sink that drops everything.
pub struct NullSink;

impl Sink for NullSink {
    fn tick(&mut self, _r: &TickRecord) -> anyhow::Result<()> {
        Ok(())
    }
    fn interval(&mut self, _info: &UpdateInfo) -> anyhow::Result<()> {
        Ok(())
    }
}

fn mat(m: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

/// Rotation of the 3-2-1 Euler sequence (ψ about z, then θ about y, then φ about x):
/// R1(φ) R2(θ) R3(ψ), angles in rad.
pub fn euler_321(psi: f64, theta: f64, phi: f64) -> Matrix3<f64> {
    frames::r1(phi) * frames::r2(theta) * frames::r3(psi)
}

/// The plant configuration a run uses: the scenario's, with the fluctuation period set to
/// the guidance's nominal t_f* (eq. 54 uses t_f*).
pub fn plant_config(sc: &Scenario, tables: &GuidanceTables) -> PlantConfig {
    let mut cfg = sc.plant.clone();
    cfg.thrust.fluctuation_period_s = tables.tf_s();
    cfg
}

/// Initial truth state: the LEO of eq. 8 plus the scenario's errors; attitude = the
/// commanded attitude of the nominal control at t = 0 rotated by the Euler-angle error.
pub fn initial_state(sc: &Scenario, tables: &GuidanceTables) -> PlantState {
    let m = &sc.mission;
    let i = &sc.initial;
    let r0 = m.r_leo_m() + i.dr0_m;
    let v0 = (m.mu_m3_s2 / m.r_leo_m()).sqrt();
    let xi0 = i.xi0_deg.to_radians();
    let phi0 = i.dphi0_deg.to_radians();
    let polar = [
        r0,
        xi0,
        phi0,
        i.dv0_rtn_m_s[0],
        v0 + i.dv0_rtn_m_s[1],
        i.dv0_rtn_m_s[2],
    ];
    let u0 = tables.nominal_at(0.0).u;
    let rc = attitude::commanded_attitude(u0[0], u0[1], xi0, phi0);
    let e = i.euler_321_deg;
    let r = euler_321(e[0].to_radians(), e[1].to_radians(), e[2].to_radians()) * rc;
    let w = i.omega0_deg_s.map(f64::to_radians);
    PlantState::from_polar(0.0, &polar, sc.plant.thrust.reference_mass_kg, rows(&r), w)
}

/// The four models of one run, stepped together.
pub struct ClosedLoop {
    /// Truth model.
    pub plant: Plant,
    /// Online guidance.
    pub guidance: OnlineGuidance,
    /// Attitude controller.
    pub controller: Controller,
    /// Wheel model.
    pub wheels: Wheels,
    /// Current guidance command.
    pub cmd: Box<GuidanceCommand>,
    /// Next tick index.
    pub tick: u64,
    dt: f64,
    record_every: u64,
    stop_t: f64,
    checkpoint_tau: f64,
    checkpoint_done: bool,
    tables_key: u64,
    mu: f64,
    r_geo: f64,
}

impl ClosedLoop {
    /// Builds the loop from a scenario and its tables.
    pub fn new(sc: &Scenario, tables: Arc<GuidanceTables>) -> anyhow::Result<Self> {
        let plant =
            Plant::new(&plant_config(sc, &tables), initial_state(sc, &tables)).context("plant")?;
        let controller = Controller::new(sc.attitude).context("attitude")?;
        let wheels = Wheels::new(&sc.wheels).context("wheels")?;
        let dt = sc.run.control_period_s;
        let record_every = ((sc.run.record_every_s / dt).round() as u64).max(1);
        let max_t = sc.run.max_duration_days * frames::consts::DAY_S;
        let stop_t = if sc.run.stop_after_days > 0.0 {
            (sc.run.stop_after_days * frames::consts::DAY_S).min(max_t)
        } else {
            max_t
        };
        let tables_key = guidance::tables::cache_key(&tables.params, &tables.options);
        Ok(Self {
            plant,
            guidance: OnlineGuidance::new(tables, sc.guidance),
            controller,
            wheels,
            cmd: Box::new(GuidanceCommand::ZERO),
            tick: 0,
            dt,
            record_every,
            stop_t,
            checkpoint_tau: sc.run.checkpoint_at_tau,
            checkpoint_done: false,
            tables_key,
            mu: sc.mission.mu_m3_s2,
            r_geo: sc.mission.r_geo_m,
        })
    }

    /// The loop at the start of its next tick.
    pub fn checkpoint(&self) -> LoopCheckpoint {
        LoopCheckpoint {
            version: CHECKPOINT_VERSION,
            tables_key: self.tables_key,
            tick: self.tick,
            plant: self.plant.checkpoint(),
            guidance: *self.guidance.state(),
            cmd: CommandSnapshot::of(&self.cmd),
            controller: self.controller.snapshot(),
            wheels: self.wheels.snapshot(),
        }
    }

    /// A loop that continues from `c` (a segment of a longer run).
    pub fn from_checkpoint(
        sc: &Scenario,
        tables: Arc<GuidanceTables>,
        c: &LoopCheckpoint,
    ) -> anyhow::Result<Self> {
        let key = guidance::tables::cache_key(&tables.params, &tables.options);
        if c.tables_key != key {
            bail!("checkpoint was written with guidance tables {:016x}, this scenario uses {key:016x}", c.tables_key);
        }
        let mut lp = Self::new(sc, tables.clone())?;
        lp.plant = Plant::from_checkpoint(&plant_config(sc, &tables), &c.plant)
            .context("plant checkpoint")?;
        lp.guidance = OnlineGuidance::with_state(tables, sc.guidance, c.guidance)
            .context("guidance checkpoint")?;
        *lp.cmd = c.cmd.to_command()?;
        lp.controller.restore(&c.controller);
        lp.wheels = Wheels::restore(&sc.wheels, &c.wheels).context("wheels checkpoint")?;
        lp.tick = c.tick;
        lp.checkpoint_done = true;
        Ok(lp)
    }

    /// Runs to the cut-off (τ = 1) or the stop time, feeding `sink`.
    pub fn run(&mut self, sink: &mut dyn Sink) -> anyhow::Result<RunResult> {
        let start = std::time::Instant::now();
        let mut max_torque = [0.0f64; 3];
        let mut max_err_1h: f64 = 0.0;
        let mut done = false;
        while !done {
            let t = self.tick as f64 * self.dt;
            if t >= self.stop_t {
                break;
            }
            if !self.checkpoint_done
                && self.checkpoint_tau > 0.0
                && t >= self.guidance.next_sampling_s()
                && self.guidance.state().tau_next >= self.checkpoint_tau
            {
                self.checkpoint_done = true;
                sink.checkpoint(&self.checkpoint())?;
            }
            let nav = self.plant.navigation();
            if let Some(info) = self
                .guidance
                .poll(t, &nav.polar, nav.mass_kg, &mut self.cmd)
                .with_context(|| format!("guidance at t = {t} s"))?
            {
                sink.interval(&info)?;
            }
            let (alpha_c, beta_c) = self.cmd.angles_at(t);
            let input = AttitudeInput {
                dcm_body_eci: mat(&nav.dcm_body_eci),
                omega_b_rad_s: Vector3::from(nav.omega_b_rad_s),
                xi_rad: nav.polar[1],
                phi_rad: nav.polar[2],
            };
            let out = self.controller.step(&input, alpha_c, beta_c);
            let (dt, last) = self.cmd.step_dt(t, self.dt);
            done = last;
            let w: WheelOutput = self.wheels.step(
                dt.max(1e-9),
                [out.torque_b_nm.x, out.torque_b_nm.y, out.torque_b_nm.z],
            );
            for (m, tq) in max_torque.iter_mut().zip(w.torque_b_nm) {
                *m = m.max(tq.abs());
            }
            if t >= 3600.0 {
                max_err_1h = max_err_1h.max(out.principal_angle_rad);
            }
            if self.tick.is_multiple_of(self.record_every) {
                let (alpha_a, beta_a) =
                    attitude::actual_thrust_angles(&input.dcm_body_eci, nav.polar[1], nav.polar[2]);
                sink.tick(&TickRecord {
                    t_s: t,
                    nav,
                    alpha_c,
                    beta_c,
                    alpha_a,
                    beta_a,
                    pointing_err_rad: out.principal_angle_rad,
                    torque_b_nm: w.torque_b_nm,
                    n0p_m_s2: self.plant.n0p_m_s2(t),
                })?;
            }
            if dt > 0.0 {
                self.plant
                    .step(dt, w.torque_b_nm, w.wheel_momentum_nms)
                    .with_context(|| format!("plant at t = {t} s"))?;
            }
            self.tick += 1;
        }
        if done {
            self.plant.set_thrust(false);
        }
        let nav = self.plant.navigation();
        let x = nav.polar;
        if !x.iter().all(|v| v.is_finite()) {
            bail!("non-finite final state {x:?}");
        }
        Ok(RunResult {
            dr_km: (x[0] - self.r_geo) / 1e3,
            dphi_deg: x[2].to_degrees(),
            dvr_m_s: x[3],
            dvt_m_s: x[4] - (self.mu / self.r_geo).sqrt(),
            dvn_m_s: x[5],
            tf_days: nav.t_s / frames::consts::DAY_S,
            wall_s: start.elapsed().as_secs_f64(),
            ticks: self.tick,
            guidance_intervals: self.guidance.state().k,
            reached_tau1: done,
            max_torque_nm: max_torque,
            max_pointing_err_deg_after_1h: max_err_1h.to_degrees(),
            mass_final_kg: nav.mass_kg,
            final_polar: x,
        })
    }
}
