//! The plant role: the truth model ([`plant::Plant`]) behind the wire. The tick source: it
//! owns simulation time, publishes state(k) in [`Role::lead`], integrates tick k with
//! telemetry(k) in [`Role::step`], records, and writes the final errors.
//!
//! | direction | topic / file | use |
//! |---|---|---|
//! | out | `hil/plant/state` | state of tick k from `navigation()` (`header.t_s = k·Δt`) |
//! | in | `hil/wheels/telemetry` | applied torque and wheel momentum of tick k |
//! | in | `hil/guidance/command` | the command in force: step length, commanded angles for the record |
//! | out | `records.csv`, `result.json` | in a process; in process the driver's sink gets them |
//!
//! The record's pointing error is the principal angle between the truth attitude and the
//! commanded attitude `R_c(α_c, β_c, ξ, φ)` (eqs. 35–37), computed with the attitude
//! library's formula on the inputs the controller had.

use ipc_types::{plant_flags, GuidanceCommand, PlantState as WireState, Topic, WheelTelemetry};
use nalgebra::Matrix3;
use node::role::{CommandUse, Role, RunEnd, Tick};
use node::{NodeError, RoleFile, RunSection};
use plant::{Navigation, Plant, PlantSnapshot};

use crate::events::{event_row, At, EventEngine, Timeline, Transition};
use crate::record::{record_row, RowFile, TickRecord};
use crate::result::{RunFigures, RunResult};
use crate::sections::PlantSection;

/// \[s\] the pointing error is tracked from this time on (the first hour is the attitude
/// transient of the initial errors).
pub const POINTING_TRACKED_AFTER_S: f64 = 3600.0;

/// Row-major 3×3 array as a matrix.
pub fn mat(d: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(
        d[0][0], d[0][1], d[0][2], d[1][0], d[1][1], d[1][2], d[2][0], d[2][1], d[2][2],
    )
}

/// A tick's inputs to its pointing error and record, kept from [`Role::step`] until
/// [`PlantRole::settle`] (after the next state is out, or at the end).
#[derive(Debug, Clone, Copy)]
struct Pending {
    t_s: f64,
    nav: Navigation,
    alpha_c: f64,
    beta_c: f64,
    torque_b_nm: [f64; 3],
    wheel_momentum_nms: [f64; 3],
    events: u64,
    nav_err: [f64; 2],
    tracked: bool,
    recorded: bool,
}

/// The plant role.
pub struct PlantRole {
    plant: Plant,
    nav: Navigation,
    record_every: u64,
    mu_m3_s2: f64,
    r_geo_m: f64,
    max_torque: [f64; 3],
    max_err_1h: f64,
    max_h_w: [f64; 3],
    intervals: u64,
    /// The window of the command in force (t_start, t_end, τ_start, τ_end), for the τ of
    /// event conditions.
    window: [f64; 4],
    /// (`t_end_s` \[s\], final) of the command in force (`None` before the first): when the
    /// next one is due (`node::lockstep::due_by`).
    due_end: Option<(f64, bool)>,
    events: EventEngine,
    /// \[m, m/s\] |published − truth| position and velocity of the tick (nav errors).
    nav_err: [f64; 2],
    /// In process: this tick's event transitions, for the driver's sink (taken).
    transitions: Vec<Transition>,
    events_log: Option<RowFile>,
    record: Option<TickRecord>,
    /// What the last step saw, for its pointing error and record, finished off the
    /// critical path ([`Role::after_lead`]) or at the end.
    pending: Option<Pending>,
    /// \[s\] length of the last step: the guess for the next one, prepared ahead.
    last_step_s: f64,
    records: Option<RowFile>,
    result_path: Option<std::path::PathBuf>,
    result: Option<RunResult>,
}

impl PlantRole {
    /// The role at the start of a run (or of a segment, from `snapshot`).
    pub fn new(
        sec: &PlantSection,
        run: &RunSection,
        timeline: Timeline,
        snapshot: Option<&PlantSnapshot>,
    ) -> Result<Self, NodeError> {
        let plant = match snapshot {
            Some(s) => Plant::restore(&sec.config, s),
            None => Plant::new(&sec.config, sec.initial),
        }
        .map_err(crate::model_err)?;
        Ok(Self {
            nav: plant.navigation(),
            plant,
            record_every: run.record_every_ticks.max(1),
            mu_m3_s2: run.mu_m3_s2,
            r_geo_m: run.r_geo_m,
            max_torque: [0.0; 3],
            max_err_1h: 0.0,
            max_h_w: [0.0; 3],
            intervals: 0,
            window: [0.0; 4],
            due_end: None,
            transitions: Vec::with_capacity(2 * timeline.events.len()),
            events: EventEngine::new(timeline),
            nav_err: [0.0; 2],
            events_log: None,
            record: None,
            pending: None,
            last_step_s: run.control_period_s,
            records: None,
            result_path: None,
            result: None,
        })
    }

    /// The role of the `plant` process: from the role file (segment part included), its
    /// records appended to the run folder's `records.csv`, its result to `result.json`.
    pub fn from_role_file(file: &RoleFile, run: &RunSection) -> Result<Self, NodeError> {
        let sec: PlantSection = file.section("plant")?;
        let snap = node::segment::part::<PlantSnapshot>(file, "plant")?;
        let timeline = crate::sections::timeline_of(file)?;
        let mut r = Self::new(&sec, run, timeline, snap.as_ref())?;
        r.records = Some(RowFile::append(&run.run_dir.join("records.csv"))?);
        r.events_log = Some(RowFile::append(&run.run_dir.join("events.csv"))?);
        r.result_path = Some(run.run_dir.join("result.json"));
        Ok(r)
    }

    /// The truth model.
    pub fn model(&self) -> &Plant {
        &self.plant
    }

    /// The record of the last tick, if it was a recorded one (taken).
    pub fn take_record(&mut self) -> Option<TickRecord> {
        self.record.take()
    }

    /// The event transitions of the last tick (in process; taken), each with its event.
    pub fn take_transitions(
        &mut self,
    ) -> impl Iterator<Item = (Transition, &crate::events::Event)> {
        let tl = self.events.timeline();
        self.transitions
            .drain(..)
            .map(move |t| (t, &tl.events[t.index]))
    }

    /// The result, once [`Role::finish`] ran.
    pub fn result(&self) -> Option<&RunResult> {
        self.result.as_ref()
    }

    /// Saves the model (for a checkpoint).
    pub fn save(&self) -> PlantSnapshot {
        self.plant.save()
    }

    /// Finishes the bookkeeping of the last step, if it is pending: the pointing error
    /// (the principal angle between the truth attitude and `R_c(α_c, β_c, ξ, φ)`), its
    /// maximum after the first hour, and the record of a recorded tick (to `records.csv`, or
    /// for [`Self::take_record`] in process).
    fn settle(&mut self) -> Result<(), NodeError> {
        let Some(p) = self.pending.take() else {
            return Ok(());
        };
        let r = mat(&p.nav.dcm_body_eci);
        let (xi, phi) = (p.nav.polar[1], p.nav.polar[2]);
        let err = frames::principal_angle(
            &r,
            &attitude::commanded_attitude(p.alpha_c, p.beta_c, xi, phi),
        );
        if p.tracked {
            self.max_err_1h = self.max_err_1h.max(err);
        }
        if p.recorded {
            let (alpha_a, beta_a) = attitude::actual_thrust_angles(&r, xi, phi);
            let rec = TickRecord {
                t_s: p.t_s,
                nav: p.nav,
                alpha_c: p.alpha_c,
                beta_c: p.beta_c,
                alpha_a,
                beta_a,
                pointing_err_rad: err,
                torque_b_nm: p.torque_b_nm,
                n0p_m_s2: self.plant.n0p_m_s2(p.t_s),
                events: p.events,
                nav_err_m: p.nav_err[0],
                nav_err_m_s: p.nav_err[1],
                wheel_momentum_nms: p.wheel_momentum_nms,
            };
            match self.records.as_mut() {
                Some(f) => f.write(record_row, &rec)?,
                None => self.record = Some(rec),
            }
        }
        Ok(())
    }
}

impl PlantRole {
    /// The events' phases at tick `t` (the truth state, the τ of the command in force), the
    /// rows of their transitions, and the plant's own actions (thrust on/off and level).
    fn apply_events(&mut self, t: &Tick) -> Result<(), NodeError> {
        let [t0, t1, tau0, tau1] = self.window;
        let tau = if t1 > t0 {
            (tau0 + (tau1 - tau0) * ((t.t_s - t0) / (t1 - t0)).clamp(0.0, 1.0)).clamp(0.0, 1.0)
        } else {
            tau0
        };
        let nav = self.plant.navigation();
        let at = At {
            tick: t.tick,
            t_s: t.t_s,
            polar: nav.polar,
            mass_kg: nav.mass_kg,
            tau,
            before_sampling: !node::lockstep::due_by(self.due_end, t.t_s)
                && node::lockstep::due_by(self.due_end, node::tick_time_s(t.tick + 1, t.step_s)),
        };
        self.events.advance(&at);
        let trs = self.events.transitions();
        if trs.is_empty() {
            return Ok(());
        }
        let tl = self.events.timeline();
        for tr in trs {
            let e = &tl.events[tr.index];
            tracing::info!(
                "plant: event {} ({}) {} at tick {} (t = {} s)",
                tr.index,
                e.name,
                if tr.started { "starts" } else { "ends" },
                tr.tick,
                tr.t_s
            );
            match self.events_log.as_mut() {
                Some(f) => f.write(event_row, &(*tr, e))?,
                None => self.transitions.push(*tr),
            }
        }
        let (on, k) = self.events.thrust();
        if on != self.plant.thrust_on() {
            self.plant.set_thrust(on);
        }
        self.plant.set_throttle(k).map_err(crate::model_err)
    }

    /// Adds the active navigation errors to the published state (ECI position and
    /// velocity, then the polar state from them, ξ on the truth's branch); keeps the size
    /// of the error for the record.
    fn corrupt_navigation(&mut self, out: &mut WireState) {
        let (xi, phi) = (self.nav.polar[1], self.nav.polar[2]);
        if !self
            .events
            .corrupt_navigation(xi, phi, &mut out.r_eci_m, &mut out.v_eci_m_s)
        {
            return;
        }
        let r = nalgebra::Vector3::from(out.r_eci_m);
        let v = nalgebra::Vector3::from(out.v_eci_m_s);
        out.nav_polar = frames::cartesian_to_polar(&r, &v, xi);
        let d = |a: &[f64; 3], b: &[f64; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        self.nav_err = [
            d(&out.r_eci_m, &self.nav.r_eci_m),
            d(&out.v_eci_m_s, &self.nav.v_eci_m_s),
        ];
    }
}

/// The wire state of tick `t` from the plant's navigation output (plain copies; R flattened
/// row-major).
fn wire_state(nav: &Navigation, out: &mut WireState) {
    let r = &nav.dcm_body_eci;
    out.nav_polar = nav.polar;
    out.r_eci_m = nav.r_eci_m;
    out.v_eci_m_s = nav.v_eci_m_s;
    out.mass_kg = nav.mass_kg;
    out.dcm_body_eci = [
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
    ];
    out.omega_b_rad_s = nav.omega_b_rad_s;
    out.inertia_kg_m2 = nav.inertia_kg_m2;
    out.thrust_on = u8::from(nav.thrust_on);
    out.reserved = [0; 3];
}

impl Role for PlantRole {
    const ID: ipc_types::Role = ipc_types::Role::Plant;
    const INPUT_TOPIC: Topic = Topic::WheelTelemetry;
    const OUTPUT_TOPIC: Topic = Topic::PlantState;
    const COMMAND: CommandUse = CommandUse::InForce;
    const SOURCE: bool = true;
    type Input = WheelTelemetry;
    type Output = WireState;

    /// The wait for telemetry(k) of a tick whose events hold a `role_restart`.
    fn awaits_restart(&self, _w: Option<&WheelTelemetry>) -> bool {
        let m = self.events.mask();
        m != 0 && self.events.timeline().restart_at_hand(m)
    }

    fn lead(&mut self, t: &Tick, out: &mut WireState) -> Result<(), NodeError> {
        if !self.events.timeline().is_empty() {
            self.apply_events(t)?;
        }
        self.nav = self.plant.navigation();
        wire_state(&self.nav, out);
        out.events = self.events.mask();
        if self.events.timeline().kills(out.events, Self::ID) {
            self.settle()?; // the last tick's row survives the scripted kill
        }
        crate::events::kill_if_scripted(self.events.timeline(), out.events, Self::ID);
        self.nav_err = [0.0; 2];
        if out.events != 0 {
            self.corrupt_navigation(out);
        }
        let mut flags = 0;
        if t.last {
            flags |= plant_flags::FINAL_TICK;
        }
        if t.rejected_inputs {
            flags |= plant_flags::INPUT_REJECTED;
        }
        out.flags = flags;
        Ok(())
    }

    fn step(
        &mut self,
        t: &Tick,
        w: &WheelTelemetry,
        cmd: Option<&GuidanceCommand>,
        _out: &mut WireState,
    ) -> Result<bool, NodeError> {
        let ts = t.t_s;
        let (alpha_c, beta_c) = cmd.map_or((0.0, 0.0), |c| c.angles_at(ts));
        if let Some(c) = cmd {
            self.intervals = c.interval_j + 1;
            self.window = [c.t_start_s, c.t_end_s, c.tau_start, c.tau_end];
            self.due_end = Some((c.t_end_s, c.final_interval != 0));
        }
        for (m, tq) in self.max_torque.iter_mut().zip(w.torque_b_nm) {
            *m = m.max(tq.abs());
        }
        for (m, h) in self.max_h_w.iter_mut().zip(w.wheel_momentum_nms) {
            *m = m.max(h.abs());
        }
        let recorded = t.tick.is_multiple_of(self.record_every);
        let tracked = ts >= POINTING_TRACKED_AFTER_S;
        if tracked || recorded {
            // Kept for `settle`: the step of the truth state comes first (the chain waits
            // for the state it makes), its bookkeeping after.
            self.pending = Some(Pending {
                t_s: ts,
                nav: self.nav,
                alpha_c,
                beta_c,
                torque_b_nm: w.torque_b_nm,
                wheel_momentum_nms: w.wheel_momentum_nms,
                events: self.events.mask(),
                nav_err: self.nav_err,
                tracked,
                recorded,
            });
        }
        if t.step_s > 0.0 {
            self.last_step_s = t.step_s;
            if let Err(e) = self
                .plant
                .step(t.step_s, w.torque_b_nm, w.wheel_momentum_nms)
            {
                // The tick's record is written before the fault is reported (`Drop` would
                // write it only after); the model's error is the one reported.
                if let Err(w) = self.settle() {
                    tracing::warn!("plant: the record of t = {ts} s was not written: {w}");
                }
                return Err(NodeError::Model(format!("plant at t = {ts} s: {e}")));
            }
        }
        Ok(false)
    }

    /// The last tick's bookkeeping, then the next step prepared: what does not need the
    /// telemetry is done while the chain computes it.
    fn after_lead(&mut self) -> Result<(), NodeError> {
        self.settle()?;
        self.plant.prepare_step(self.last_step_s);
        Ok(())
    }

    /// The last tick's bookkeeping, thrust off after the cut-off, final errors from
    /// `navigation()`, `result.json` in a process. A non-finite final state is a fault.
    fn finish(&mut self, end: &RunEnd) -> Result<(), NodeError> {
        self.settle()?;
        if end.reached_cutoff {
            self.plant.set_thrust(false);
        }
        let nav = self.plant.navigation();
        let figures = RunFigures {
            wall_s: end.wall_s,
            ticks: end.ticks,
            guidance_intervals: self.intervals,
            reached_tau1: end.reached_cutoff,
            max_torque_nm: self.max_torque,
            max_pointing_err_rad_after_1h: self.max_err_1h,
            max_wheel_momentum_nms: self.max_h_w,
        };
        let result = RunResult::of(&nav, self.mu_m3_s2, self.r_geo_m, &figures)
            .ok_or_else(|| NodeError::Model(format!("non-finite final state {:?}", nav.polar)))?;
        if let Some(p) = &self.result_path {
            let text = serde_json::to_string_pretty(&result)
                .map_err(|e| NodeError::Model(format!("result.json: {e}")))?;
            std::fs::write(p, text).map_err(|source| NodeError::Io {
                path: p.clone(),
                source,
            })?;
        }
        self.result = Some(result);
        Ok(())
    }
}

/// A run that ends without [`Role::finish`] (a Stop or a signal in real time, a fault in the
/// loop around the role) still writes the row of its last stepped tick.
impl Drop for PlantRole {
    fn drop(&mut self) {
        if let Err(e) = self.settle() {
            tracing::warn!("plant: the last tick's record was not written: {e}");
        }
    }
}
