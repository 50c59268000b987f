//! Scenario files: TOML, unknown keys rejected, every default the paper's value.
//!
//! ```toml
//! [mission]            # guidance::mission::MissionParams (SI units in the key names)
//! r_geo_m = 42164169.6
//! [tables]             # guidance::tables::TableOptions
//! nodes_per_rev = 128
//! ```
//!
//! **Ranges.** Every numeric value has an allowed range, stated with its unit in the doc of
//! its field (here and in the configuration types the sections embed) and checked by
//! [`Scenario::load`] before anything starts: a bad value is refused with one line naming
//! the file, the table, the key, the value and the range,
//!
//! ```text
//! scenario scenarios/x.toml: [run] control_period_s = -1: must be in [0.001, 60] s
//! ```
//!
//! (`rig` exits with status 2, no run folder is created). NaN and ±∞ (TOML `nan`, `inf`,
//! `-inf`) are outside every range. The "0 = off" conventions are part of the ranges
//! (`stop_after_days`, `checkpoint_at_tau`, `[wheels.realistic] max_power_w`, ...).
//!
//! **Values that follow another section.** `[plant.thrust] n0_m_s2` and
//! `exhaust_velocity_m_s` (the truth plant's thrust) default to `[mission] n0_m_s2` and
//! `c_m_s` (the guidance's model) unless the file sets them; `scenario.resolved.toml` marks
//! such a value with `# from [mission] <key>` ([`Scenario::resolved_toml`]).

use std::path::{Path, PathBuf};

use attitude::AttitudeConfig;
use guidance::mission::MissionParams;
use guidance::online::OnlineConfig;
use guidance::tables::TableOptions;
use ipc_types::range::{InvalidValue, Range};
use plant::PlantConfig;
use serde::{Deserialize, Serialize};
use wheels::WheelsConfig;

/// A scenario as resolved (file values over defaults).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Mission parameters of the nominal transfer.
    pub mission: MissionParams,
    /// Settings of the offline guidance tables.
    pub tables: TableOptions,
    /// Online VTD-NOG: sampling, on/off.
    pub guidance: OnlineConfig,
    /// Truth model (perturbations, thrust fluctuations, inertia, integrator).
    pub plant: PlantConfig,
    /// PD-RM attitude controller.
    pub attitude: AttitudeConfig,
    /// Reaction-wheel model.
    pub wheels: WheelsConfig,
    /// Initial conditions and their errors.
    pub initial: InitialConfig,
    /// Run settings.
    pub run: RunConfig,
    /// Monte Carlo dispersions (used by `rig mc`; zero = none).
    pub dispersions: DispersionConfig,
    /// Real-time mode settings (`[run] mode = "realtime"`): budgets, monitors, interval
    /// log, and per role (`[realtime.plant]`, ...) SCHED_FIFO priority, CPU affinity,
    /// mlockall. See `node::realtime::RealtimeConfig` for every default and
    /// `RealtimeConfig::validate` for the ranges.
    pub realtime: node::realtime::RealtimeConfig,
    /// Scripted events (`[[event]]`, see `roles::events`): what happens during the run, when.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub event: Vec<roles::events::EventSpec>,
    /// Checks with verdicts (`[[check]]`, see `crate::verdict`), judged after the run by
    /// `rig test` and `rig run`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub check: Vec<crate::verdict::CheckSpec>,
    /// How `rig test` runs this scenario as a test case (`[test]`).
    #[serde(skip_serializing_if = "crate::verdict::TestConfig::is_default")]
    pub test: crate::verdict::TestConfig,
    /// Which values were not in the file and follow another section (not serialised; the
    /// resolved file spells the values out and says where they came from).
    #[serde(skip)]
    pub derived: Derived,
}

/// Values of a scenario that were not in its file and follow another section: the truth
/// plant's thrust level and exhaust velocity follow `[mission]` unless `[plant.thrust]`
/// sets them. Provenance only: it takes no part in comparing two scenarios (`==` is always
/// true), which compare by their values.
#[derive(Clone, Copy, Debug)]
pub struct Derived {
    /// `[plant.thrust] n0_m_s2` is `[mission] n0_m_s2`.
    pub plant_n0_from_mission: bool,
    /// `[plant.thrust] exhaust_velocity_m_s` is `[mission] c_m_s`.
    pub plant_c_from_mission: bool,
}

impl Default for Derived {
    /// Nothing set explicitly: both follow `[mission]` (and the defaults agree).
    fn default() -> Self {
        Self {
            plant_n0_from_mission: true,
            plant_c_from_mission: true,
        }
    }
}

impl PartialEq for Derived {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// How `rig run` paces the four processes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunModeConfig {
    /// Deterministic, as fast as possible, bit-identical to the in-process loop (default).
    #[default]
    Lockstep,
    /// Paced against the wall clock at `control_period_s / time_scale`; late inputs are
    /// held (zero-order hold) and counted (processes only; `--inprocess` ignores it).
    Realtime,
}

/// \[s\] shortest wall period of a real-time tick the rig accepts (10 kHz).
pub const REALTIME_PERIOD_MIN_S: f64 = 1e-4;

/// Monte Carlo dispersions, all Gaussian with zero mean (paper, MC row of Table 1). Run i of
/// a campaign draws from a generator seeded by (`seed`, i). All zero by default (no
/// dispersion); `scenarios/mc.toml` sets the paper's values. Each σ is at most a tenth of the
/// range of the key it disperses, so a run's values stay in range (to 10 σ).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DispersionConfig {
    /// Number of runs of the campaign, in [0, 1e6] (paper: 100).
    pub runs: u32,
    /// Campaign seed, any u64.
    pub seed: u64,
    /// [m] σ of the initial radius, in [0, 1e5] (paper: 10 km).
    pub r0_sigma_m: f64,
    /// [deg] σ of the initial latitude, in [0, 9] (paper: 0.085°).
    pub phi0_sigma_deg: f64,
    /// [m/s] σ of the initial velocity error magnitude, direction uniform on the sphere, in
    /// [0, 100] (paper: 30 m/s).
    pub v0_sigma_m_s: f64,
    /// [deg] σ of each initial 3-2-1 Euler angle, in [0, 36] (paper: 10°).
    pub euler_sigma_deg: f64,
    /// [deg/s] σ of each initial body rate, in [0, 18] (paper: 10°/s).
    pub omega_sigma_deg_s: f64,
    /// [-] σ of each thrust fluctuation coefficient ã_k, eq. 54, in [0, 0.1] (paper: 0.01).
    pub thrust_coeff_sigma: f64,
}

/// Initial conditions: the nominal LEO state (eq. 8) plus deterministic errors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialConfig {
    /// [deg] initial absolute longitude ξ_i, in [−360, 360] (paper GP case: 0).
    pub xi0_deg: f64,
    /// [m] error of the initial radius, in [−1e6, 1e6].
    pub dr0_m: f64,
    /// [deg] initial latitude φ0 (error; nominal 0), in [−90, 90].
    pub dphi0_deg: f64,
    /// [m/s] velocity error in the local frame (r̂, t̂, n̂), each in [−1000, 1000].
    pub dv0_rtn_m_s: [f64; 3],
    /// [deg] initial attitude error, 3-2-1 Euler angles (ψ about z, θ about y, φ about x) of
    /// the body frame relative to the commanded attitude at t = 0, each in [−360, 360].
    pub euler_321_deg: [f64; 3],
    /// [deg/s] initial body rates, each in [−180, 180].
    pub omega0_deg_s: [f64; 3],
}

/// Run settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// [s] control period: plant tick, attitude and wheel rate, in [0.001, 60] (paper: 1 s).
    pub control_period_s: f64,
    /// [s] simulation time between two recorded rows of `records.csv`, in
    /// [control_period_s, 3.1536e8] (3650 d), rounded to whole ticks (`control_period_s`:
    /// every tick).
    pub record_every_s: f64,
    /// [d] safety stop if τ = 1 is not reached by then, in (0, 3650].
    pub max_duration_days: f64,
    /// [d] stop early at this simulation time (a shortened run for tests), 0 (fly to τ = 1)
    /// or in (0, 3650]; a value beyond `max_duration_days` stops at the latter.
    pub stop_after_days: f64,
    /// [-] write `checkpoint.bin` at the first guidance sampling time with τ_k ≥ this
    /// (e.g. 0.995, the start of the final approach), 0 (none) or in (0, 1).
    pub checkpoint_at_tau: f64,
    /// `"lockstep"` (default) or `"realtime"`.
    pub mode: RunModeConfig,
    /// How a process of the lockstep chain waits for its input: `"yield"` (default),
    /// `"block"` or `"backoff"` (docs/architecture.md, "Wait strategies"); `rig run --wait`
    /// overrides it. No effect in process. Written into a resolved scenario only when not
    /// the default, so the identity of scenarios written before the key existed (a
    /// campaign's `scenario_hash`) is unchanged.
    #[serde(skip_serializing_if = "is_default_wait")]
    pub wait: node::WaitStrategy,
    /// SCHED_FIFO priority of the four lockstep processes, in [0, 98]: absent or 0 (none,
    /// the default), or a priority, with the chain on one CPU (refused when it cannot be
    /// set). `rig run --lockstep-priority` overrides it; no effect in process or in real
    /// time (`node::sched`, docs/iceoryx2.md §2(iv)). Written into a resolved scenario only
    /// when set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lockstep_priority: Option<u8>,
    /// [-] simulation seconds per wall second in real-time mode, in (0, 1e6] and, in
    /// real-time mode, at most `control_period_s / 1e-4 s` (default 1: 1×); the plant ticks
    /// every `control_period_s / time_scale` of wall time.
    pub time_scale: f64,
}

fn is_default_wait(w: &node::WaitStrategy) -> bool {
    *w == node::WaitStrategy::default()
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            control_period_s: 1.0,
            record_every_s: 600.0,
            max_duration_days: 60.0,
            stop_after_days: 0.0,
            checkpoint_at_tau: 0.0,
            mode: RunModeConfig::Lockstep,
            wait: node::WaitStrategy::default(),
            lockstep_priority: None,
            time_scale: 1.0,
        }
    }
}

/// A scenario file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("scenario {path}: {err}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        err: std::io::Error,
    },
    /// TOML syntax, unknown key or wrong type (the message names the line, the table, the
    /// key and the value as written).
    #[error("scenario {path}: {message}")]
    Parse {
        /// File.
        path: PathBuf,
        /// Parser message, flattened to one line.
        message: String,
    },
    /// A value out of its range, or two values that contradict each other.
    #[error("scenario {path}: {}", .err.in_table())]
    Invalid {
        /// File.
        path: PathBuf,
        /// The key (placed in its top-level table), the value and the allowed range.
        err: InvalidValue,
    },
    /// A refusal phrased by the section itself (`[realtime]`: `RealtimeConfig::validate`
    /// states the table, the key, the value and the range).
    #[error("scenario {path}: {message}")]
    Refused {
        /// File.
        path: PathBuf,
        /// The one-line message.
        message: String,
    },
}

/// \[d\] longest run a scenario may ask for (`max_duration_days`, `stop_after_days`).
pub const DURATION_MAX_DAYS: f64 = 3650.0;

/// \[s\] allowed `[run] control_period_s` (1 kHz to one minute).
pub const CONTROL_PERIOD_RANGE: Range = Range::closed(1e-3, 60.0).unit("s");

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|err| ScenarioError::Io {
            path: path.to_path_buf(),
            err,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates scenario text; `path` names the source in errors. Values that
    /// follow another section and are not in the text are filled in (see [`Derived`]).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let mut s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: path.to_path_buf(),
            message: parse_message(text, &e),
        })?;
        let table: toml::Table = text.parse().map_err(|e| ScenarioError::Parse {
            path: path.to_path_buf(),
            message: parse_message(text, &e),
        })?;
        let thrust = table
            .get("plant")
            .and_then(|p| p.get("thrust"))
            .and_then(|t| t.as_table());
        let set = |key: &str| thrust.is_some_and(|t| t.contains_key(key));
        s.derived = Derived {
            plant_n0_from_mission: !set("n0_m_s2"),
            plant_c_from_mission: !set("exhaust_velocity_m_s"),
        };
        s.apply_derived();
        s.validate().map_err(|err| match err {
            Refusal::Value(err) => ScenarioError::Invalid {
                path: path.to_path_buf(),
                err,
            },
            Refusal::Line(message) => ScenarioError::Refused {
                path: path.to_path_buf(),
                message,
            },
        })?;
        Ok(s)
    }

    /// Sets the values [`Scenario::derived`] marks from their sources (`[plant.thrust]` from
    /// `[mission]`). [`Scenario::parse`] calls it; call it again after changing `[mission]`
    /// in code.
    pub fn apply_derived(&mut self) {
        if self.derived.plant_n0_from_mission {
            self.plant.thrust.n0_m_s2 = self.mission.n0_m_s2;
        }
        if self.derived.plant_c_from_mission {
            self.plant.thrust.exhaust_velocity_m_s = self.mission.c_m_s;
        }
    }

    /// The scenario with every value spelt out, as `scenario.resolved.toml`: loadable by
    /// [`Scenario::load`] with the same values bit for bit; a value that followed another
    /// section carries a comment naming it (`n0_m_s2 = 0.00196 # from [mission] n0_m_s2`).
    pub fn resolved_toml(&self) -> Result<String, toml::ser::Error> {
        let text = toml::to_string(self)?;
        let mut out = String::with_capacity(text.len() + 512);
        out.push_str(
            "# Resolved scenario: every default filled in. `# from [mission] ...` marks a value\n\
             # the scenario file did not set, taken from that key.\n",
        );
        let mut table = String::new();
        for line in text.lines() {
            out.push_str(line);
            let t = line.trim();
            if t.starts_with('[') {
                table = t.to_string();
            } else if table == "[plant.thrust]" {
                let key = t.split('=').next().unwrap_or("").trim();
                let from = match key {
                    "n0_m_s2" if self.derived.plant_n0_from_mission => Some("n0_m_s2"),
                    "exhaust_velocity_m_s" if self.derived.plant_c_from_mission => Some("c_m_s"),
                    _ => None,
                };
                if let Some(k) = from {
                    out.push_str(" # from [mission] ");
                    out.push_str(k);
                }
            }
            out.push('\n');
        }
        Ok(out)
    }

    /// Every range of every section, then the relations between sections.
    fn validate(&self) -> Result<(), Refusal> {
        let ctx = |section: &'static str| move |e: InvalidValue| Refusal::Value(e.within(section));
        self.mission.validate().map_err(ctx("mission"))?;
        self.tables.validate().map_err(ctx("tables"))?;
        self.guidance.validate().map_err(ctx("guidance"))?;
        self.plant.validate().map_err(|e| match e {
            plant::PlantError::InvalidConfig(v) => Refusal::Value(v.within("plant")),
            other => Refusal::Line(format!("[plant] {other}")),
        })?;
        self.attitude.validate().map_err(|e| match e {
            attitude::AttitudeError::InvalidConfig(v) => Refusal::Value(v.within("attitude")),
        })?;
        self.wheels.validate().map_err(|e| match e {
            wheels::WheelsError::InvalidConfig(v) => Refusal::Value(v.within("wheels")),
            other => Refusal::Line(format!("[wheels] {other}")),
        })?;
        self.initial.validate().map_err(ctx("initial"))?;
        self.run.validate().map_err(ctx("run"))?;
        self.dispersions.validate().map_err(ctx("dispersions"))?;
        self.realtime.validate().map_err(Refusal::Line)?;
        let timeline =
            roles::events::Timeline::new(&self.event).map_err(|e| Refusal::Line(e.to_string()))?;
        if timeline.delays_a_link() && self.run.mode != RunModeConfig::Realtime {
            return Err(Refusal::Line(format!(
                "[[event]] link_delay: [run] mode = {:?}: a link delay needs mode = \"realtime\"",
                self.run.mode
            )));
        }
        if timeline.restarts_a_role() && self.run.mode != RunModeConfig::Lockstep {
            return Err(Refusal::Line(format!(
                "[[event]] role_restart: [run] mode = {:?}: a restart is built for lockstep only (mode = \"lockstep\")",
                self.run.mode
            )));
        }
        if let Some(i) = timeline.friction_fault() {
            // With backend = "serial" the driver sends the factor to wheel-sim (SIM-FAULT),
            // whose wheels are the realistic model.
            let why = (self.wheels.model != wheels::WheelModelKind::Realistic).then_some(
                "the ideal wheel model has no friction; it needs [wheels] model = \"realistic\"",
            );
            if let Some(why) = why {
                return Err(Refusal::Line(format!(
                    "[[event]] #{} (wheel_fault): fault = \"friction\": {why}",
                    i + 1
                )));
            }
        }
        if self.wheels.backend == wheels::WheelBackend::Serial {
            // wheel-sim frees a wheel when the scripted stuck fault ends: one seized from
            // its start ([wheels.sim] stuck) would come free.
            let seized = timeline.wheel_fault_events().find(|&(_, axis, f)| {
                f == roles::events::WheelFault::Stuck && self.wheels.sim.stuck[axis]
            });
            if let Some((i, axis, _)) = seized {
                return Err(Refusal::Line(format!(
                    "[[event]] #{} (wheel_fault): axis = \"{}\": [wheels.sim] stuck seizes that wheel from the start already; its end would free it",
                    i + 1,
                    ["x", "y", "z"][axis]
                )));
            }
        }
        if !timeline.is_empty() && self.run.checkpoint_at_tau > 0.0 {
            return Err(Refusal::Line(format!(
                "[run] checkpoint_at_tau = {}: a run with [[event]] entries cannot write a checkpoint (the events' state is not in it); set it to 0",
                self.run.checkpoint_at_tau
            )));
        }
        for (i, c) in self.check.iter().enumerate() {
            c.validate()
                .map_err(|e| Refusal::Line(format!("[[check]] #{} ({}): {e}", i + 1, c.what)))?;
        }
        // The guidance samples at ticks: an interval shorter than a tick would fall behind.
        let dt = self.run.control_period_s;
        Range::closed(dt, 864_000.0)
            .lo_from("[run] control_period_s")
            .unit("s")
            .check("coarse_interval_s", self.guidance.coarse_interval_s)
            .map_err(ctx("guidance"))?;
        Range::closed(dt, 86_400.0)
            .lo_from("[run] control_period_s")
            .unit("s")
            .check("fine_interval_s", self.guidance.fine_interval_s)
            .map_err(ctx("guidance"))?;
        // The plant refuses to step once a moment of inertia (eq. 49) is no longer positive:
        // every one must stay positive until the run stops.
        let i = &self.plant.inertia;
        let t_end = self.run.stop_s();
        for (key, i0, rate) in [
            ("ix_rate_kg_m2_s", i.ix0_kg_m2, i.ix_rate_kg_m2_s),
            ("iy_rate_kg_m2_s", i.iy0_kg_m2, i.iy_rate_kg_m2_s),
            ("iz_rate_kg_m2_s", i.iz0_kg_m2, i.iz_rate_kg_m2_s),
        ] {
            Range::open_closed(-i0 / t_end, 1.0)
                .lo_from("-I0 / run length (the moment must stay > 0)")
                .unit("kg m²/s")
                .check(key, rate)
                .map_err(|e| Refusal::Value(e.within("inertia").within("plant")))?;
        }
        Ok(())
    }
}

/// Why [`Scenario::validate`] refused.
enum Refusal {
    /// A value of a section (key relative to the scenario).
    Value(InvalidValue),
    /// A complete one-line message (the `[realtime]` table's own).
    Line(String),
}

impl InitialConfig {
    /// Checks every value against the range of its field doc.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let turn = Range::closed(-360.0, 360.0).unit("deg");
        turn.check("xi0_deg", self.xi0_deg)?;
        Range::closed(-1e6, 1e6)
            .unit("m")
            .check("dr0_m", self.dr0_m)?;
        Range::closed(-90.0, 90.0)
            .unit("deg")
            .check("dphi0_deg", self.dphi0_deg)?;
        Range::closed(-1e3, 1e3)
            .unit("m/s")
            .check_each("dv0_rtn_m_s", &self.dv0_rtn_m_s)?;
        turn.check_each("euler_321_deg", &self.euler_321_deg)?;
        Range::closed(-180.0, 180.0)
            .unit("deg/s")
            .check_each("omega0_deg_s", &self.omega0_deg_s)
    }
}

impl RunConfig {
    /// \[s\] the simulation time at which the run stops at the latest: `stop_after_days`
    /// capped by `max_duration_days`, or the latter when 0.
    pub fn stop_s(&self) -> f64 {
        let max_d = self.max_duration_days;
        let d = if self.stop_after_days > 0.0 {
            self.stop_after_days.min(max_d)
        } else {
            max_d
        };
        d * frames::consts::DAY_S
    }

    /// Checks every value against the range of its field doc.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        CONTROL_PERIOD_RANGE.check("control_period_s", self.control_period_s)?;
        Range::closed(
            self.control_period_s,
            DURATION_MAX_DAYS * frames::consts::DAY_S,
        )
        .lo_from("control_period_s")
        .unit("s")
        .check("record_every_s", self.record_every_s)?;
        let days = Range::open_closed(0.0, DURATION_MAX_DAYS).unit("d");
        days.check("max_duration_days", self.max_duration_days)?;
        days.or_zero("fly to τ = 1")
            .check("stop_after_days", self.stop_after_days)?;
        Range::open(0.0, 1.0)
            .or_zero("none")
            .check("checkpoint_at_tau", self.checkpoint_at_tau)?;
        if let Some(p) = self.lockstep_priority {
            Range::closed(0.0, f64::from(node::sched::MAX_LOCKSTEP_PRIORITY))
                .check_int("lockstep_priority", p)?;
        }
        Range::open_closed(0.0, ipc_types::limits::TIME_SCALE_MAX)
            .check("time_scale", self.time_scale)?;
        if self.mode == RunModeConfig::Realtime {
            Range::open_closed(0.0, self.control_period_s / REALTIME_PERIOD_MIN_S)
                .hi_from("control_period_s / 1e-4 s (the real-time mode needs a wall period of at least 0.1 ms)")
                .check("time_scale", self.time_scale)?;
        }
        Ok(())
    }
}

impl DispersionConfig {
    /// Checks every value against the range of its field doc.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        Range::closed(0.0, 1e6).check_int("runs", self.runs)?;
        Range::closed(0.0, 1e5)
            .unit("m")
            .check("r0_sigma_m", self.r0_sigma_m)?;
        Range::closed(0.0, 9.0)
            .unit("deg")
            .check("phi0_sigma_deg", self.phi0_sigma_deg)?;
        Range::closed(0.0, 100.0)
            .unit("m/s")
            .check("v0_sigma_m_s", self.v0_sigma_m_s)?;
        Range::closed(0.0, 36.0)
            .unit("deg")
            .check("euler_sigma_deg", self.euler_sigma_deg)?;
        Range::closed(0.0, 18.0)
            .unit("deg/s")
            .check("omega_sigma_deg_s", self.omega_sigma_deg_s)?;
        Range::closed(0.0, 0.1).check("thrust_coeff_sigma", self.thrust_coeff_sigma)
    }
}

/// One line for a TOML error: the line number, the table, the `key = value` as written and
/// the parser's message (`line 2: [tables] nodes_per_rev = nan: invalid type: ...`).
fn parse_message(text: &str, e: &toml::de::Error) -> String {
    let Some(span) = e.span() else {
        return one_line(&e.to_string());
    };
    let start = span.start.min(text.len());
    let line_no = text[..start].matches('\n').count() + 1;
    let mut table = String::new();
    for l in text[..start].lines() {
        let l = l.split('#').next().unwrap_or("").trim();
        if l.starts_with('[') && l.ends_with(']') {
            table = format!("{l} ");
        }
    }
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let full = text[line_start..].lines().next().unwrap_or("");
    let written = full.split('#').next().unwrap_or("").trim();
    let message = one_line(e.message());
    if written.is_empty() || written.starts_with('[') {
        format!("line {line_no}: {written} {message}").replace("  ", " ")
    } else {
        format!("line {line_no}: {table}{written}: {message}")
    }
}

/// Collapses a multi-line parser message (toml prints a source excerpt) into one line.
fn one_line(s: &str) -> String {
    s.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('|'))
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_the_papers_defaults() {
        let s = Scenario::parse("", Path::new("x.toml")).unwrap();
        assert_eq!(s, Scenario::default());
        assert_eq!(s.mission.n0_m_s2, 1e-4 * 9.8);
        assert_eq!(s.mission.c_m_s, 30e3);
    }

    #[test]
    fn unknown_key_is_rejected_with_file_and_key_named() {
        let e = Scenario::parse("[mission]\nr_geo_km = 42164.0\n", Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains("r_geo_km"), "{e}");
        assert!(!e.contains('\n'), "one line: {e}");
    }

    #[test]
    fn out_of_range_value_is_rejected_with_key_and_value() {
        let e = Scenario::parse("[mission]\nn0_m_s2 = -1.0\n", Path::new("neg.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("neg.toml") && e.contains("n0_m_s2") && e.contains("-1"),
            "{e}"
        );
        let e = Scenario::parse("[tables]\ntau_sw = 1.5\n", Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("tau_sw") && e.contains("1.5"), "{e}");
    }

    #[test]
    fn realtime_keys_are_checked_and_errors_name_file_key_and_value() {
        let ok = Scenario::parse(
            "[run]\nmode = \"realtime\"\ntime_scale = 100.0\n[realtime.plant]\nsched_fifo_priority = 80\ncpu_affinity = [1]\n",
            Path::new("rt.toml"),
        )
        .unwrap();
        assert_eq!(ok.run.mode, RunModeConfig::Realtime);
        assert_eq!(ok.run.time_scale, 100.0);
        assert_eq!(ok.realtime.plant.sched_fifo_priority, Some(80));
        assert_eq!(Scenario::default().run.mode, RunModeConfig::Lockstep);
        for (text, words) in [
            ("[run]\nmode = \"fast\"\n", &["rt.toml", "mode", "fast"][..]),
            (
                "[run]\ntime_scale = -2.0\n",
                &["rt.toml", "time_scale", "-2"],
            ),
            (
                "[run]\nmode = \"realtime\"\ntime_scale = 1e5\n",
                &["rt.toml", "time_scale", "100000", "wall period"],
            ),
            (
                "[realtime]\ne2e_budget_fraction = 2.0\n",
                &["rt.toml", "[realtime]", "e2e_budget_fraction", "2"],
            ),
            (
                "[realtime.attitude]\nsched_fifo_priority = 0\n",
                &["rt.toml", "realtime.attitude", "sched_fifo_priority", "0"],
            ),
            (
                "[run]\nlockstep_priority = 99\n",
                &["rt.toml", "[run] lockstep_priority", "99", "[0, 98]"],
            ),
            (
                "[run]\nlockstep_priority = -1\n",
                &["rt.toml", "lockstep_priority"],
            ),
            (
                "[realtime.wheels]\ncpu_affinity = []\n",
                &["rt.toml", "realtime.wheels", "cpu_affinity"],
            ),
            (
                "[realtime.plant]\nsched_fifo = 3\n",
                &["rt.toml", "sched_fifo"],
            ),
        ] {
            let e = Scenario::parse(text, Path::new("rt.toml"))
                .unwrap_err()
                .to_string();
            for w in words {
                assert!(e.contains(w), "`{w}` not in: {e}");
            }
            assert!(!e.contains('\n'), "one line: {e}");
        }
    }

    #[test]
    fn plant_thrust_follows_the_mission_unless_set_and_the_resolved_file_says_so() {
        let only_mission = "[mission]\nn0_m_s2 = 1.96e-3\nc_m_s = 25000.0\n";
        let s = Scenario::parse(only_mission, Path::new("m.toml")).unwrap();
        assert_eq!(s.plant.thrust.n0_m_s2, 1.96e-3);
        assert_eq!(s.plant.thrust.exhaust_velocity_m_s, 25000.0);
        assert!(s.derived.plant_n0_from_mission && s.derived.plant_c_from_mission);
        let text = s.resolved_toml().unwrap();
        assert!(
            text.contains("n0_m_s2 = 0.00196 # from [mission] n0_m_s2"),
            "{text}"
        );
        assert!(text.contains("exhaust_velocity_m_s = 25000.0 # from [mission] c_m_s"));
        // The resolved file loads back to the same values, bit for bit, and its own resolved
        // form spells them out (now explicit: no comment).
        let back = Scenario::parse(&text, Path::new("scenario.resolved.toml")).unwrap();
        assert_eq!(back, s);
        assert_eq!(
            toml::to_string(&back).unwrap(),
            toml::to_string(&s).unwrap()
        );
        assert!(!back.derived.plant_n0_from_mission);
        assert!(!back
            .resolved_toml()
            .unwrap()
            .contains(" # from [mission] n0_m_s2"));

        let explicit = "[mission]\nn0_m_s2 = 1.96e-3\n[plant.thrust]\nn0_m_s2 = 1.5e-3\n";
        let s = Scenario::parse(explicit, Path::new("e.toml")).unwrap();
        assert_eq!(s.plant.thrust.n0_m_s2, 1.5e-3);
        assert_eq!(s.plant.thrust.exhaust_velocity_m_s, s.mission.c_m_s);
        assert!(!s.derived.plant_n0_from_mission && s.derived.plant_c_from_mission);
        let text = s.resolved_toml().unwrap();
        assert!(text.contains("n0_m_s2 = 0.0015\n"), "{text}");
    }

    #[test]
    fn shipped_scenarios_fly_the_plant_thrust_they_flew_before() {
        // Before [plant.thrust] followed [mission] it always had the plant's defaults: no
        // shipped scenario may change its truth thrust through the new rule.
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
        let old = plant::PlantConfig::default().thrust;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == "toml") {
                let s = Scenario::load(&p).unwrap();
                if s.derived.plant_n0_from_mission {
                    assert_eq!(s.plant.thrust.n0_m_s2.to_bits(), old.n0_m_s2.to_bits());
                }
                if s.derived.plant_c_from_mission {
                    assert_eq!(
                        s.plant.thrust.exhaust_velocity_m_s.to_bits(),
                        old.exhaust_velocity_m_s.to_bits(),
                        "{}",
                        p.display()
                    );
                }
            }
        }
    }

    #[test]
    fn a_parse_error_names_the_line_the_table_the_key_and_the_value() {
        let e = Scenario::parse(
            "[run]\nmode = \"lockstep\"\n[tables]\nnodes_per_rev = nan\n",
            Path::new("p.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("scenario p.toml: line 4: [tables] nodes_per_rev = nan: "),
            "{e}"
        );
        assert!(!e.contains('\n'), "{e}");
    }

    #[test]
    fn the_steady_thrust_campaign_is_the_paper_law_campaign_without_its_fluctuations() {
        // docs/vtd-nog.md §10 compares the two campaigns run by run: they may differ in
        // nothing but the σ of the thrust coefficients (the draws then differ only there,
        // mc::draws::tests::a_zero_sigma_leaves_the_other_draws_unchanged).
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
        let paper = Scenario::load(&dir.join("mc-paper-law.toml")).unwrap();
        let mut steady = Scenario::load(&dir.join("mc-paper-law-steady-thrust.toml")).unwrap();
        assert_eq!(steady.dispersions.thrust_coeff_sigma, 0.0);
        assert!(paper.dispersions.thrust_coeff_sigma > 0.0);
        steady.dispersions.thrust_coeff_sigma = paper.dispersions.thrust_coeff_sigma;
        assert_eq!(
            steady.resolved_toml().unwrap(),
            paper.resolved_toml().unwrap()
        );
    }

    #[test]
    fn every_shipped_scenario_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
        for (dir, least) in [(dir.clone(), 1), (dir.join("tests"), 8)] {
            let mut n = 0;
            for entry in std::fs::read_dir(&dir).unwrap() {
                let p = entry.unwrap().path();
                if p.extension().is_some_and(|e| e == "toml") {
                    let sc = Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
                    n += 1;
                    // Every case of the suite says what it shows (its opening comment)
                    // and has checks.
                    if least > 1 {
                        let text = std::fs::read_to_string(&p).unwrap();
                        assert!(
                            text.starts_with("# "),
                            "{}: no opening comment",
                            p.display()
                        );
                        assert!(!sc.check.is_empty(), "{}: no [[check]]", p.display());
                    }
                }
            }
            assert!(n >= least, "{n} scenarios in {}", dir.display());
        }
    }
}
