//! Scripted events of a scenario (`[[event]]`): what happens, when, and for how long.
//!
//! One place decides when an event is active: the plant, which owns simulation time. At
//! the start of tick k ([`EventEngine::advance`], called from the plant role's `lead`) it
//! evaluates every pending event's trigger on the truth state of tick k, the time, the tick
//! and the τ of the command in force, and publishes the set of active events as the bit set
//! `PlantState::events` (bit i: event i of the scenario). Attitude copies the bits into
//! `TorqueCommand::events`, so every role reads the same bits for tick k and applies the
//! actions that are its own:
//!
//! | action | role | effect while active |
//! |---|---|---|
//! | `thrust_outage` | plant | thrust off (a missed-thrust window); on again at the end |
//! | `thrust_scale` | plant | thrust level (and mass flow) × `factor` |
//! | `nav_error` | plant | the published navigation state (what guidance and attitude receive) carries a bias and white noise in the local frame; the truth and the error are recorded |
//! | `wheel_fault` | wheels | wheel `axis`: `stuck` (rotor seized: no torque, momentum frozen), `no_reply` (the wheel keeps the last set-point it confirmed) or `friction` (the realistic model's friction law of that wheel × `factor`) |
//! | `guidance_hold` | guidance | open loop: no measurement; each update flies on the state its own linear law predicted (`OnlineGuidance::poll_open_loop`), no re-plan |
//! | `link_delay` | `role` (attitude or wheels) | real time only: the role uses each input `delay_us` after its publish stamp (the loop sleeps until then) |
//! | `role_restart` | guidance or attitude (the plant times it, every role waits for it) | active on the tick before the first sampling tick at or after the trigger and on that tick: at the sampling tick the role saves its state and the part of that tick's input it reads and kills itself; the rig starts it again, and it finishes the tick from the saved state (`crate::restart`; through the processes, lockstep only) |
//! | `role_kill` | the `role` named | its process kills itself (SIGKILL) at the first tick it sees the event: a crash the supervisor must name (through the processes only) |
//!
//! The in-process driver and the processes run the same code on the same bits, so a run
//! with events stays bit-identical between the two modes. Nothing here allocates per tick.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Most events a scenario may hold (the width of the wire's bit set).
pub const MAX_EVENTS: usize = 64;

/// \[s\] longest event window and latest trigger time accepted (1000 days).
pub const MAX_TIME_S: f64 = 1000.0 * 86_400.0;

/// One `[[event]]` entry as written in a scenario (and in the role file's `[events]`).
/// Exactly one of `at_s`, `at_days`, `at_tick` and `when` says when it starts; `duration_s`
/// how long it lasts (to the end of the run when absent); `action` what it does, with the
/// parameters of that action only.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventSpec {
    /// \[s\] start at the first tick with t ≥ `at_s`, in [0, 1000 d].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_s: Option<f64>,
    /// \[d\] start at the first tick with t ≥ `at_days`·86400 s, in [0, 1000].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_days: Option<f64>,
    /// [-] start at this tick index.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_tick: Option<u64>,
    /// A condition on the state of the tick, `"<quantity> <op> <value>"`: quantity one of
    /// [`Quantity::NAMES`], op one of `>=`, `<=`, `>`, `<`; for example `"tau >= 0.5"` or
    /// `"r_km >= 20000"`. Start at the first tick where it holds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub when: Option<String>,
    /// \[s\] how long the event lasts, in (0, 1000 d]; absent: to the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// One of [`ACTIONS`].
    pub action: String,
    /// `thrust_scale`: \[-\] thrust-level factor, in [0, 2]; `wheel_fault` with
    /// `fault = "friction"`: \[-\] the factor k on the wheel's friction, in [0, 100].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factor: Option<f64>,
    /// `wheel_fault`: the wheel, `"x"`, `"y"` or `"z"` (body axis).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<String>,
    /// `wheel_fault`: `"stuck"`, `"no_reply"` or `"friction"` (with `factor`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
    /// `nav_error`: \[m\] position bias along (r̂, t̂, n̂), each in [−1e5, 1e5].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pos_bias_rtn_m: Option<[f64; 3]>,
    /// `nav_error`: \[m/s\] velocity bias along (r̂, t̂, n̂), each in [−100, 100].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vel_bias_rtn_m_s: Option<[f64; 3]>,
    /// `nav_error`: \[m\] σ of the white position noise per axis (a fresh draw every tick),
    /// in [0, 1e5].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pos_sigma_m: Option<f64>,
    /// `nav_error`: \[m/s\] σ of the white velocity noise per axis, in [0, 100].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vel_sigma_m_s: Option<f64>,
    /// `role_kill`: the process, `"plant"`, `"guidance"`, `"attitude"` or `"wheels"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub role: Option<String>,
    /// `link_delay`: \[µs\] the delay, in (0, 1e6].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_us: Option<f64>,
    /// `nav_error`: seed of the noise (default 0); the draws of event i come from a
    /// ChaCha8 generator seeded by (`seed`, i).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

/// Ticks a `role_restart` is active: the tick before the sampling tick and the sampling
/// tick.
pub const RESTART_TICKS: u8 = 2;

/// The actions an event can take.
pub const ACTIONS: [&str; 8] = [
    "thrust_outage",
    "link_delay",
    "guidance_hold",
    "thrust_scale",
    "wheel_fault",
    "nav_error",
    "role_kill",
    "role_restart",
];

/// Actions of the vocabulary this build does not have (refused at load, naming
/// why).
pub const NOT_BUILT: [(&str, &str); 0] = [];

/// An event the scenario cannot hold: its index (0-based, in file order), the key, the
/// value and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("[[event]] #{} ({action}): {key} = {value}: {why}", index + 1)]
pub struct EventError {
    /// 0-based index of the event in the file (shown 1-based: `[[event]] #1` is the first).
    pub index: usize,
    /// Its action (as written).
    pub action: String,
    /// The key at fault.
    pub key: String,
    /// Its value, as written.
    pub value: String,
    /// What is wrong.
    pub why: String,
}

/// A quantity a `when` condition can test (the truth state of the tick).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// \[s\] t_k.
    TS,
    /// \[d\] t_k / 86400.
    TDays,
    /// [-] tick index k.
    Tick,
    /// \[km\] radius r.
    RKm,
    /// \[km\] r − 6378.1363 km (EGM2008 equatorial radius).
    AltitudeKm,
    /// [-] normalised time τ of the command in force at t_k (0 before the first one).
    Tau,
    /// \[kg\] mass.
    MassKg,
    /// \[m/s\] radial velocity.
    VrMS,
    /// \[m/s\] transverse velocity.
    VtMS,
    /// \[m/s\] normal velocity.
    VnMS,
    /// \[deg\] latitude.
    PhiDeg,
}

impl Quantity {
    /// The names a condition can use, in the order of [`Self::ALL`].
    pub const NAMES: [&'static str; 11] = [
        "t_s",
        "t_days",
        "tick",
        "r_km",
        "altitude_km",
        "tau",
        "mass_kg",
        "v_r_m_s",
        "v_t_m_s",
        "v_n_m_s",
        "phi_deg",
    ];
    const ALL: [Quantity; 11] = [
        Quantity::TS,
        Quantity::TDays,
        Quantity::Tick,
        Quantity::RKm,
        Quantity::AltitudeKm,
        Quantity::Tau,
        Quantity::MassKg,
        Quantity::VrMS,
        Quantity::VtMS,
        Quantity::VnMS,
        Quantity::PhiDeg,
    ];

    fn parse(s: &str) -> Option<Self> {
        Self::NAMES
            .iter()
            .position(|n| *n == s)
            .map(|i| Self::ALL[i])
    }

    /// Its value at `at`.
    pub fn of(self, at: &At) -> f64 {
        let x = &at.polar;
        match self {
            Quantity::TS => at.t_s,
            Quantity::TDays => at.t_s / 86_400.0,
            Quantity::Tick => at.tick as f64,
            Quantity::RKm => x[0] / 1e3,
            Quantity::AltitudeKm => x[0] / 1e3 - EARTH_RADIUS_KM,
            Quantity::Tau => at.tau,
            Quantity::MassKg => at.mass_kg,
            Quantity::VrMS => x[3],
            Quantity::VtMS => x[4],
            Quantity::VnMS => x[5],
            Quantity::PhiDeg => x[2].to_degrees(),
        }
    }
}

/// \[km\] the Earth's equatorial radius of EGM2008 (altitudes of `altitude_km`).
pub const EARTH_RADIUS_KM: f64 = 6378.1363;

/// What a trigger sees at the start of a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct At {
    /// Tick index.
    pub tick: u64,
    /// \[s\] t_k.
    pub t_s: f64,
    /// Truth polar state `[r m, ξ rad, φ rad, v_r, v_t, v_n m/s]`.
    pub polar: [f64; 6],
    /// \[kg\] mass.
    pub mass_kg: f64,
    /// τ of the command in force (0 before the first).
    pub tau: f64,
    /// True when tick k + 1 is a guidance sampling tick and k is not (a new command is due
    /// at t_{k+1} by the command in force, `node::lockstep::command_due`): where a
    /// `role_restart` begins (see [`Action::RoleRestart`]).
    pub before_sampling: bool,
}

/// A comparison of a `when` condition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    /// `>=`
    Ge,
    /// `<=`
    Le,
    /// `>`
    Gt,
    /// `<`
    Lt,
}

/// When an event starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trigger {
    /// \[s\] the first tick with t ≥ this.
    Time(f64),
    /// This tick.
    Tick(u64),
    /// The first tick where `quantity op value` holds.
    When(Quantity, Op, f64),
}

impl Trigger {
    fn holds(&self, at: &At) -> bool {
        match *self {
            Trigger::Time(t) => at.t_s >= t,
            Trigger::Tick(k) => at.tick >= k,
            Trigger::When(q, op, v) => {
                let x = q.of(at);
                match op {
                    Op::Ge => x >= v,
                    Op::Le => x <= v,
                    Op::Gt => x > v,
                    Op::Lt => x < v,
                }
            }
        }
    }
}

/// A wheel fault of [`Action::WheelFault`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WheelFault {
    /// The rotor is seized at the speed it had: no torque on that axis, momentum frozen.
    Stuck,
    /// The wheel answers no more set-points: it keeps applying the last one it confirmed.
    NoReply,
    /// The wheel's bearing friction law × k (`F_c`, `F_s`, `c_v`; realistic model only).
    Friction(f64),
}

/// \[-\] largest friction factor of a `friction` wheel fault.
pub const MAX_FRICTION_FACTOR: f64 = 100.0;

/// A navigation error of [`Action::NavError`] (local frame r̂, t̂, n̂).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavError {
    /// \[m\] position bias.
    pub pos_bias_m: [f64; 3],
    /// \[m/s\] velocity bias.
    pub vel_bias_m_s: [f64; 3],
    /// \[m\] σ of the white position noise per axis.
    pub pos_sigma_m: f64,
    /// \[m/s\] σ of the white velocity noise per axis.
    pub vel_sigma_m_s: f64,
    /// Noise seed.
    pub seed: u64,
}

/// What an event does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Thrust off.
    ThrustOutage,
    /// Thrust level × factor.
    ThrustScale(f64),
    /// A wheel fault on body axis 0, 1 or 2.
    WheelFault(usize, WheelFault),
    /// A navigation error on the published state.
    NavError(NavError),
    /// The process of a role kills itself.
    RoleKill(ipc_types::Role),
    /// The guidance flies open loop (no measurement).
    GuidanceHold,
    /// The process of a role (guidance or attitude) is killed at the first sampling tick at
    /// or after the trigger and started again from the state it saved there. The event is active on the
    /// tick before that sampling tick and on the sampling tick ([`RESTART_TICKS`]): every
    /// role's lockstep waits of those ticks allow the restart time, and the restarted
    /// process finishes the sampling tick.
    RoleRestart(ipc_types::Role),
    /// A role uses its inputs this many ns after their stamp (real time).
    LinkDelay(ipc_types::Role, u64),
}

/// One event of the timeline.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// When it starts.
    pub trigger: Trigger,
    /// \[s\] how long it lasts (`f64::INFINITY`: to the end).
    pub duration_s: f64,
    /// What it does.
    pub action: Action,
    /// The action's name (for logs and `events.csv`).
    pub name: &'static str,
    /// Its parameters in one `key=value;...` string (for `events.csv`).
    pub params: String,
}

/// The role of `allowed` whose name ([`ipc_types::Role::slug`]) is `name`.
fn role_named(name: &str, allowed: &[ipc_types::Role]) -> Option<ipc_types::Role> {
    allowed.iter().copied().find(|r| r.slug() == name)
}

/// A scenario's events, checked.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timeline {
    /// The events, in file order (event i is bit i of the wire's bit set).
    pub events: Vec<Event>,
}

impl Timeline {
    /// Checks `specs` (ranges, one trigger each, the parameters of the action and only
    /// those) and compiles them; the first fault found names the event, the key and the
    /// value.
    pub fn new(specs: &[EventSpec]) -> Result<Self, EventError> {
        if specs.len() > MAX_EVENTS {
            return Err(EventError {
                index: MAX_EVENTS,
                action: specs[MAX_EVENTS].action.clone(),
                key: "[[event]]".into(),
                value: specs.len().to_string(),
                why: format!("at most {MAX_EVENTS} events"),
            });
        }
        let events = specs
            .iter()
            .enumerate()
            .map(|(i, s)| compile(i, s))
            .collect::<Result<_, _>>()?;
        Ok(Self { events })
    }

    /// True when no event is scripted.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }

    /// Whether an event of the timeline kills a role (such a run needs the processes).
    pub fn kills_a_role(&self) -> bool {
        self.events
            .iter()
            .any(|e| matches!(e.action, Action::RoleKill(_)))
    }

    /// Whether an event of the timeline restarts a role (such a run needs the processes,
    /// in lockstep).
    pub fn restarts_a_role(&self) -> bool {
        self.events
            .iter()
            .any(|e| matches!(e.action, Action::RoleRestart(_)))
    }

    /// The events (bit set) that restart `role`.
    pub fn restart_events(&self, role: ipc_types::Role) -> u64 {
        self.events
            .iter()
            .enumerate()
            .filter(|(_, e)| e.action == Action::RoleRestart(role))
            .fold(0, |m, (i, _)| m | 1 << i)
    }

    /// Whether the bit set `mask` holds an active `role_restart` (of any role): the
    /// lockstep waits of this tick allow the restart time.
    pub fn restart_at_hand(&self, mask: u64) -> bool {
        self.active(mask)
            .any(|e| matches!(e.action, Action::RoleRestart(_)))
    }

    /// Whether an event of the timeline delays a link (such a run needs real time).
    pub fn delays_a_link(&self) -> bool {
        self.events
            .iter()
            .any(|e| matches!(e.action, Action::LinkDelay(..)))
    }

    /// The events active in the bit set `mask`, in file order (none when `mask` is 0).
    pub fn active(&self, mask: u64) -> impl Iterator<Item = &Event> {
        let n = if mask == 0 { 0 } else { self.events.len() };
        self.events[..n]
            .iter()
            .enumerate()
            .filter(move |(i, _)| mask & (1 << i) != 0)
            .map(|(_, e)| e)
    }

    /// \[ns\] the input delay of `role` in the bit set `mask` (the sum of its active
    /// `link_delay` events).
    pub fn link_delay_ns(&self, mask: u64, role: ipc_types::Role) -> u64 {
        self.active(mask)
            .map(|e| match e.action {
                Action::LinkDelay(r, ns) if r == role => ns,
                _ => 0,
            })
            .sum()
    }

    /// Whether the bit set `mask` holds an active `guidance_hold`.
    pub fn holds_guidance(&self, mask: u64) -> bool {
        self.active(mask).any(|e| e.action == Action::GuidanceHold)
    }

    /// Whether the bit set `mask` holds an active `role_kill` of `role`.
    pub fn kills(&self, mask: u64, role: ipc_types::Role) -> bool {
        self.active(mask)
            .any(|e| e.action == Action::RoleKill(role))
    }

    /// The wheel-fault events: (0-based event index, axis, fault), in file order.
    pub fn wheel_fault_events(&self) -> impl Iterator<Item = (usize, usize, WheelFault)> + '_ {
        self.events
            .iter()
            .enumerate()
            .filter_map(|(i, e)| match e.action {
                Action::WheelFault(axis, f) => Some((i, axis, f)),
                _ => None,
            })
    }

    /// The first event (its 0-based index) that changes a wheel's friction, if any.
    pub fn friction_fault(&self) -> Option<usize> {
        self.wheel_fault_events()
            .find(|(_, _, f)| matches!(f, WheelFault::Friction(_)))
            .map(|(i, _, _)| i)
    }

    /// The wheel faults active in the bit set `mask`: per axis, the fault (the later event
    /// wins when two overlap).
    pub fn wheel_faults(&self, mask: u64) -> [Option<WheelFault>; 3] {
        let mut out = [None; 3];
        for e in self.active(mask) {
            if let Action::WheelFault(axis, f) = e.action {
                out[axis] = Some(f);
            }
        }
        out
    }
}

fn compile(index: usize, s: &EventSpec) -> Result<Event, EventError> {
    let err = |key: &str, value: String, why: String| EventError {
        index,
        action: s.action.clone(),
        key: key.to_string(),
        value,
        why,
    };
    let in_range = |key: &str, v: f64, lo: f64, hi: f64, unit: &str| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(err(
                key,
                v.to_string(),
                format!("must be in [{lo}, {hi}] {unit}"),
            ))
        }
    };
    // When.
    let mut triggers = Vec::new();
    if let Some(v) = s.at_s {
        triggers.push((
            "at_s",
            Trigger::Time(in_range("at_s", v, 0.0, MAX_TIME_S, "s")?),
        ));
    }
    if let Some(v) = s.at_days {
        let d = in_range("at_days", v, 0.0, MAX_TIME_S / 86_400.0, "d")?;
        triggers.push(("at_days", Trigger::Time(d * 86_400.0)));
    }
    if let Some(k) = s.at_tick {
        triggers.push(("at_tick", Trigger::Tick(k)));
    }
    if let Some(w) = &s.when {
        triggers.push((
            "when",
            parse_when(w).map_err(|why| err("when", format!("{w:?}"), why))?,
        ));
    }
    let trigger = match triggers.as_slice() {
        [(_, t)] => *t,
        [] => {
            return Err(err(
                "at_s",
                "(none)".into(),
                "one of at_s, at_days, at_tick or when must say when the event starts".into(),
            ))
        }
        [(a, _), (b, _), ..] => {
            return Err(err(
                b,
                "(also set)".into(),
                format!("only one of at_s, at_days, at_tick, when (`{a}` is set too)"),
            ))
        }
    };
    let duration_s = match s.duration_s {
        Some(d) => {
            if !(d.is_finite() && d > 0.0 && d <= MAX_TIME_S) {
                return Err(err(
                    "duration_s",
                    d.to_string(),
                    format!("must be in (0, {MAX_TIME_S}] s (absent: to the end of the run)"),
                ));
            }
            d
        }
        None => f64::INFINITY,
    };
    // What, and with which parameters.
    let given: [(&str, bool); 10] = [
        ("role", s.role.is_some()),
        ("delay_us", s.delay_us.is_some()),
        ("factor", s.factor.is_some()),
        ("axis", s.axis.is_some()),
        ("fault", s.fault.is_some()),
        ("pos_bias_rtn_m", s.pos_bias_rtn_m.is_some()),
        ("vel_bias_rtn_m_s", s.vel_bias_rtn_m_s.is_some()),
        ("pos_sigma_m", s.pos_sigma_m.is_some()),
        ("vel_sigma_m_s", s.vel_sigma_m_s.is_some()),
        ("seed", s.seed.is_some()),
    ];
    let allowed: &[&str] = match s.action.as_str() {
        "thrust_outage" | "guidance_hold" => &[],
        "thrust_scale" => &["factor"],
        "wheel_fault" => &["axis", "fault", "factor"],
        "role_kill" | "role_restart" => &["role"],
        "link_delay" => &["role", "delay_us"],
        "nav_error" => &[
            "pos_bias_rtn_m",
            "vel_bias_rtn_m_s",
            "pos_sigma_m",
            "vel_sigma_m_s",
            "seed",
        ],
        other => {
            let why = match NOT_BUILT.iter().find(|(n, _)| *n == other) {
                Some((_, why)) => why.to_string(),
                None => format!("unknown action; one of {}", ACTIONS.join(", ")),
            };
            return Err(err("action", format!("{other:?}"), why));
        }
    };
    if let Some((key, _)) = given.iter().find(|(k, set)| *set && !allowed.contains(k)) {
        return Err(err(
            key,
            "(set)".into(),
            format!(
                "does not apply to {}; its keys: {}",
                s.action,
                if allowed.is_empty() {
                    "none".to_string()
                } else {
                    allowed.join(", ")
                }
            ),
        ));
    }
    let mut params = String::new();
    let (name, action) = match s.action.as_str() {
        "thrust_outage" => ("thrust_outage", Action::ThrustOutage),
        "guidance_hold" => ("guidance_hold", Action::GuidanceHold),
        "thrust_scale" => {
            let f = s.factor.ok_or_else(|| {
                err(
                    "factor",
                    "(none)".into(),
                    "thrust_scale needs a factor".into(),
                )
            })?;
            let f = in_range("factor", f, 0.0, 2.0, "")?;
            params = format!("factor={f}");
            ("thrust_scale", Action::ThrustScale(f))
        }
        "wheel_fault" => {
            let axis = s.axis.as_deref().unwrap_or("(none)");
            let a = ["x", "y", "z"]
                .iter()
                .position(|n| *n == axis)
                .ok_or_else(|| {
                    err(
                        "axis",
                        format!("{axis:?}"),
                        "one of \"x\", \"y\", \"z\"".into(),
                    )
                })?;
            let fault = s.fault.as_deref().unwrap_or("(none)");
            let f = match (fault, s.factor) {
                ("friction", Some(k)) => {
                    WheelFault::Friction(in_range("factor", k, 0.0, MAX_FRICTION_FACTOR, "")?)
                }
                ("friction", None) => {
                    return Err(err(
                        "factor",
                        "(none)".into(),
                        "a friction fault needs a factor k (friction × k)".into(),
                    ))
                }
                ("stuck" | "no_reply", Some(k)) => {
                    return Err(err(
                        "factor",
                        k.to_string(),
                        format!("does not apply to fault = {fault:?} (only to \"friction\")"),
                    ))
                }
                ("stuck", None) => WheelFault::Stuck,
                ("no_reply", None) => WheelFault::NoReply,
                _ => {
                    return Err(err(
                        "fault",
                        format!("{fault:?}"),
                        "one of \"stuck\", \"no_reply\", \"friction\"".into(),
                    ))
                }
            };
            params = match f {
                WheelFault::Friction(k) => format!("axis={axis};fault={fault};factor={k}"),
                _ => format!("axis={axis};fault={fault}"),
            };
            ("wheel_fault", Action::WheelFault(a, f))
        }
        "link_delay" => {
            let r = s.role.as_deref().unwrap_or("(none)");
            let Some(role) = role_named(r, &[ipc_types::Role::Attitude, ipc_types::Role::Wheels])
            else {
                return Err(err(
                    "role",
                    format!("{r:?}"),
                    "\"attitude\" or \"wheels\" (the roles that answer every tick)".into(),
                ));
            };
            let d = s.delay_us.ok_or_else(|| {
                err(
                    "delay_us",
                    "(none)".into(),
                    "link_delay needs delay_us".into(),
                )
            })?;
            if !(d.is_finite() && d > 0.0 && d <= 1e6) {
                return Err(err(
                    "delay_us",
                    d.to_string(),
                    "must be in (0, 1e6] µs".into(),
                ));
            }
            params = format!("role={r};delay_us={d}");
            (
                "link_delay",
                Action::LinkDelay(role, (d * 1e3).round() as u64),
            )
        }
        "role_restart" => {
            let r = s.role.as_deref().unwrap_or("(none)");
            let Some(role) = role_named(r, &[ipc_types::Role::Guidance, ipc_types::Role::Attitude])
            else {
                return Err(err(
                    "role",
                    format!("{r:?}"),
                        "only \"guidance\" and \"attitude\" can restart (they save their state at the sampling tick and finish it after the restart); a restart of plant or wheels is not built (the plant is the tick source and holds the truth, the wheels the only copy of the wheel state between ticks)".into(),
                ));
            };
            if let Some(d) = s.duration_s {
                return Err(err(
                    "duration_s",
                    d.to_string(),
                    "a restart has no duration (it happens at the first sampling tick at or after the trigger)".into(),
                ));
            }
            params = format!("role={r}");
            ("role_restart", Action::RoleRestart(role))
        }
        "role_kill" => {
            let r = s.role.as_deref().unwrap_or("(none)");
            let role = role_named(
                r,
                &[
                    ipc_types::Role::Plant,
                    ipc_types::Role::Guidance,
                    ipc_types::Role::Attitude,
                    ipc_types::Role::Wheels,
                ],
            )
            .ok_or_else(|| {
                err(
                    "role",
                    format!("{r:?}"),
                    "one of \"plant\", \"guidance\", \"attitude\", \"wheels\"".into(),
                )
            })?;
            params = format!("role={r}");
            ("role_kill", Action::RoleKill(role))
        }
        _ => {
            let each = |key: &str, v: Option<[f64; 3]>, lim: f64, unit: &str| {
                let v = v.unwrap_or([0.0; 3]);
                for x in v {
                    in_range(key, x, -lim, lim, unit)?;
                }
                Ok::<_, EventError>(v)
            };
            let n = NavError {
                pos_bias_m: each("pos_bias_rtn_m", s.pos_bias_rtn_m, 1e5, "m")?,
                vel_bias_m_s: each("vel_bias_rtn_m_s", s.vel_bias_rtn_m_s, 100.0, "m/s")?,
                pos_sigma_m: in_range("pos_sigma_m", s.pos_sigma_m.unwrap_or(0.0), 0.0, 1e5, "m")?,
                vel_sigma_m_s: in_range(
                    "vel_sigma_m_s",
                    s.vel_sigma_m_s.unwrap_or(0.0),
                    0.0,
                    100.0,
                    "m/s",
                )?,
                seed: s.seed.unwrap_or(0),
            };
            params = format!(
                "pos_bias_rtn_m={:?};vel_bias_rtn_m_s={:?};pos_sigma_m={};vel_sigma_m_s={};seed={}",
                n.pos_bias_m, n.vel_bias_m_s, n.pos_sigma_m, n.vel_sigma_m_s, n.seed
            );
            ("nav_error", Action::NavError(n))
        }
    };
    Ok(Event {
        trigger,
        duration_s,
        action,
        name,
        params,
    })
}

/// Parses `"<quantity> <op> <value>"`.
fn parse_when(s: &str) -> Result<Trigger, String> {
    let ops = [(">=", Op::Ge), ("<=", Op::Le), (">", Op::Gt), ("<", Op::Lt)];
    let Some((op_text, op)) = ops.iter().find(|(t, _)| s.contains(t)) else {
        return Err("a condition `<quantity> <op> <value>` with op one of >=, <=, >, <".into());
    };
    let (q, v) = s.split_once(op_text).unwrap_or((s, ""));
    let q = Quantity::parse(q.trim()).ok_or_else(|| {
        format!(
            "unknown quantity `{}`; one of {}",
            q.trim(),
            Quantity::NAMES.join(", ")
        )
    })?;
    let v: f64 = v
        .trim()
        .parse()
        .ok()
        .filter(|v: &f64| v.is_finite())
        .ok_or_else(|| format!("`{}` is not a finite number", v.trim()))?;
    Ok(Trigger::When(q, *op, v))
}

/// Kills this process (SIGKILL to itself) when `mask` holds an active `role_kill` of
/// `role`: the crash a `role_kill` event scripts.
pub fn kill_if_scripted(timeline: &Timeline, mask: u64, role: ipc_types::Role) {
    if timeline.kills(mask, role) {
        tracing::warn!("{role:?}: killed by a scripted role_kill event");
        kill_self();
    }
}

/// SIGKILL to this process (a scripted crash: `role_kill`, `role_restart`).
pub fn kill_self() {
    node::log::flush();
    // SAFETY: raise(2) with a valid signal number has no memory-safety preconditions.
    unsafe {
        libc::raise(libc::SIGKILL);
    }
}

/// Where an event is in its life.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Not started.
    Pending,
    /// Active until the first tick with t ≥ the end \[s\].
    Active { end_s: f64 },
    /// A `role_restart` whose trigger held: it waits for the tick before a sampling tick.
    Armed,
    /// A `role_restart` in progress: active for this many more ticks after this one.
    Ticks(u8),
    /// Over.
    Done,
}

/// An event that started or ended at a tick (a row of `events.csv`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Tick.
    pub tick: u64,
    /// \[s\] its time.
    pub t_s: f64,
    /// Event index.
    pub index: usize,
    /// True: started; false: ended.
    pub started: bool,
}

/// Header line of `events.csv` (without the newline).
pub const EVENTS_HEADER: &str = "tick,t_s,index,action,params,outcome";

/// Appends the `events.csv` row of a transition of `e` (with its newline).
pub fn event_row(out: &mut String, (tr, e): &(Transition, &Event)) {
    use std::fmt::Write as _;
    let _ = writeln!(
        out,
        "{},{},{},{},{},{}",
        tr.tick,
        tr.t_s,
        tr.index,
        e.name,
        e.params,
        if tr.started { "start" } else { "end" }
    );
}

/// The plant's side of the timeline: the phase of every event, the active bit set, the
/// noise generators. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct EventEngine {
    timeline: Timeline,
    phase: Vec<Phase>,
    mask: u64,
    rng: Vec<ChaCha8Rng>,
    transitions: Vec<Transition>,
}

impl EventEngine {
    /// The engine of `timeline`, every event pending.
    pub fn new(timeline: Timeline) -> Self {
        let n = timeline.events.len();
        let rng = timeline
            .events
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let seed = match e.action {
                    Action::NavError(n) => n.seed,
                    _ => 0,
                };
                ChaCha8Rng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
            })
            .collect();
        Self {
            timeline,
            phase: vec![Phase::Pending; n],
            mask: 0,
            rng,
            transitions: Vec::with_capacity(2 * n),
        }
    }

    /// The timeline.
    pub fn timeline(&self) -> &Timeline {
        &self.timeline
    }

    /// Bit set of the active events.
    pub fn mask(&self) -> u64 {
        self.mask
    }

    /// Moves every event to its phase at tick `at.tick` (an event ends at the first tick
    /// with t ≥ start + duration; one that starts and ends within one tick is active for
    /// that tick); [`Self::transitions`] then gives this tick's transitions.
    pub fn advance(&mut self, at: &At) {
        self.transitions.clear();
        for (i, e) in self.timeline.events.iter().enumerate() {
            let p = &mut self.phase[i];
            if let Phase::Active { end_s } = *p {
                if at.t_s >= end_s {
                    *p = Phase::Done;
                    self.mask &= !(1 << i);
                    self.transitions.push(Transition {
                        tick: at.tick,
                        t_s: at.t_s,
                        index: i,
                        started: false,
                    });
                }
            }
            if let Phase::Ticks(n) = *p {
                *p = if n > 0 {
                    Phase::Ticks(n - 1)
                } else {
                    Phase::Done
                };
                if *p == Phase::Done {
                    self.mask &= !(1 << i);
                    self.transitions.push(Transition {
                        tick: at.tick,
                        t_s: at.t_s,
                        index: i,
                        started: false,
                    });
                }
            }
            let restart = matches!(e.action, Action::RoleRestart(_));
            if *p == Phase::Pending && restart && e.trigger.holds(at) {
                *p = Phase::Armed;
            }
            if *p == Phase::Armed && at.before_sampling {
                // Active on the tick before the sampling tick and on the sampling tick.
                *p = Phase::Ticks(RESTART_TICKS - 1);
                self.mask |= 1 << i;
                self.transitions.push(Transition {
                    tick: at.tick,
                    t_s: at.t_s,
                    index: i,
                    started: true,
                });
            }
            if *p == Phase::Pending && !restart && e.trigger.holds(at) {
                *p = Phase::Active {
                    end_s: at.t_s + e.duration_s,
                };
                self.mask |= 1 << i;
                self.transitions.push(Transition {
                    tick: at.tick,
                    t_s: at.t_s,
                    index: i,
                    started: true,
                });
            }
        }
    }

    /// The transitions of the last [`Self::advance`].
    pub fn transitions(&self) -> &[Transition] {
        &self.transitions
    }

    /// Thrust on (false while an outage is active) and the thrust factor (product of the
    /// active `thrust_scale` factors).
    pub fn thrust(&self) -> (bool, f64) {
        let mut on = true;
        let mut k = 1.0;
        for e in self.timeline.active(self.mask) {
            match e.action {
                Action::ThrustOutage => on = false,
                Action::ThrustScale(f) => k *= f,
                _ => {}
            }
        }
        (on, k)
    }

    /// Adds the active navigation errors to the ECI position \[m\] and velocity \[m/s\] of
    /// a state at longitude `xi`, latitude `phi` \[rad\] (bias + one fresh draw of each
    /// event's noise); returns whether any was active.
    pub fn corrupt_navigation(
        &mut self,
        xi: f64,
        phi: f64,
        r_eci_m: &mut [f64; 3],
        v_eci_m_s: &mut [f64; 3],
    ) -> bool {
        let mut any = false;
        let l = frames::local_frame(xi, phi);
        for (i, e) in self.timeline.events.iter().enumerate() {
            let Action::NavError(n) = e.action else {
                continue;
            };
            if self.mask & (1 << i) == 0 {
                continue;
            }
            any = true;
            let rng = &mut self.rng[i];
            let mut draw = |s: f64| -> f64 {
                let z: f64 = StandardNormal.sample(rng);
                s * z
            };
            let dr: [f64; 3] = std::array::from_fn(|a| n.pos_bias_m[a] + draw(n.pos_sigma_m));
            let dv: [f64; 3] = std::array::from_fn(|a| n.vel_bias_m_s[a] + draw(n.vel_sigma_m_s));
            // Local → ECI: the rows of `l` are r̂, t̂, n̂ in ECI, so x_eci = lᵀ x_rtn.
            for c in 0..3 {
                r_eci_m[c] += l[(0, c)] * dr[0] + l[(1, c)] * dr[1] + l[(2, c)] * dr[2];
                v_eci_m_s[c] += l[(0, c)] * dv[0] + l[(1, c)] * dv[1] + l[(2, c)] * dv[2];
            }
        }
        any
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(action: &str) -> EventSpec {
        EventSpec {
            at_s: Some(10.0),
            action: action.into(),
            ..EventSpec::default()
        }
    }

    fn at(tick: u64) -> At {
        At {
            tick,
            t_s: tick as f64,
            polar: [7e6, 0.0, 0.0, 0.0, 7.5e3, 0.0],
            mass_kg: 1000.0,
            tau: tick as f64 / 100.0,
            before_sampling: tick % 10 == 9,
        }
    }

    #[test]
    fn a_window_is_active_from_its_start_tick_for_its_duration() {
        let mut s = spec("thrust_outage");
        s.duration_s = Some(5.0);
        let mut e = EventEngine::new(Timeline::new(&[s]).unwrap());
        let mut on = Vec::new();
        for k in 0..30 {
            e.advance(&at(k));
            let tr = e.transitions().to_vec();
            on.push(e.thrust().0);
            if k == 10 {
                assert_eq!(tr.len(), 1);
                assert!(tr[0].started);
            }
            if k == 15 {
                assert_eq!(tr.len(), 1);
                assert!(!tr[0].started);
            }
        }
        // Off for ticks 10..15 (t in [10, 15)), on before and after; never again.
        let off: Vec<usize> = (0..30).filter(|&k| !on[k]).collect();
        assert_eq!(off, vec![10, 11, 12, 13, 14]);
    }

    #[test]
    fn a_restart_is_active_on_the_tick_before_the_next_sampling_tick_and_on_it() {
        // Truth: the rule of `Action::RoleRestart`; `at` marks ticks 9, 19, 29 as the ticks
        // before a sampling tick. Triggered at t = 10 s: active on 19 and 20, ended at 21.
        let s = EventSpec {
            role: Some("guidance".into()),
            ..spec("role_restart")
        };
        let mut e = EventEngine::new(Timeline::new(&[s]).unwrap());
        let mut on = Vec::new();
        let mut trs = Vec::new();
        for k in 0..40 {
            e.advance(&at(k));
            if e.mask() != 0 {
                on.push(k);
            }
            trs.extend(e.transitions().iter().map(|t| (t.tick, t.started)));
        }
        assert_eq!(on, vec![19, 20]);
        assert_eq!(trs, vec![(19, true), (21, false)]);
        assert!(e.timeline().restart_at_hand(1));
        assert_eq!(e.timeline().restart_events(ipc_types::Role::Guidance), 1);
        assert!(e.timeline().restarts_a_role());
        // A duration is refused (a restart is an instant).
        let d = EventSpec {
            role: Some("guidance".into()),
            duration_s: Some(5.0),
            ..spec("role_restart")
        };
        let err = Timeline::new(&[d]).unwrap_err().to_string();
        assert!(
            err.contains("duration_s = 5: a restart has no duration"),
            "{err}"
        );
    }

    #[test]
    fn a_condition_fires_once_at_the_first_tick_where_it_holds_and_lasts_to_the_end() {
        let mut s = spec("thrust_scale");
        s.at_s = None;
        s.when = Some("tau >= 0.25".into());
        s.factor = Some(0.95);
        let mut e = EventEngine::new(Timeline::new(&[s]).unwrap());
        for k in 0..100 {
            e.advance(&at(k));
            assert_eq!(e.thrust().1, if k >= 25 { 0.95 } else { 1.0 }, "tick {k}");
        }
    }

    #[test]
    fn bad_events_are_refused_naming_the_index_the_key_and_the_value() {
        let mut two = spec("thrust_outage");
        two.at_days = Some(1.0);
        let mut neg = spec("thrust_outage");
        neg.duration_s = Some(-1.0);
        let mut nan = spec("thrust_scale");
        nan.factor = Some(f64::NAN);
        let mut stray = spec("thrust_outage");
        stray.factor = Some(1.0);
        let mut when = spec("thrust_outage");
        when.at_s = None;
        when.when = Some("speed > 3".into());
        let wheel = |fault: &str, factor: Option<f64>| EventSpec {
            axis: Some("y".into()),
            fault: Some(fault.into()),
            factor,
            ..spec("wheel_fault")
        };
        let cases: [(EventSpec, &str); 11] = [
            (
                wheel("friction", None),
                "[[event]] #2 (wheel_fault): factor = (none): a friction fault needs a factor",
            ),
            (
                wheel("friction", Some(101.0)),
                "[[event]] #2 (wheel_fault): factor = 101: must be in [0, 100]",
            ),
            (
                wheel("stuck", Some(2.0)),
                "[[event]] #2 (wheel_fault): factor = 2: does not apply to fault = \"stuck\"",
            ),
            (
                wheel("wobble", None),
                "[[event]] #2 (wheel_fault): fault = \"wobble\": one of \"stuck\", \"no_reply\", \"friction\"",
            ),
            (
                spec("warp_drive"),
                "[[event]] #2 (warp_drive): action = \"warp_drive\": unknown action",
            ),
            (
                EventSpec {
                    role: Some("wheels".into()),
                    ..spec("role_restart")
                },
                "[[event]] #2 (role_restart): role = \"wheels\": only \"guidance\" and \"attitude\" can restart",
            ),
            (
                two,
                "[[event]] #2 (thrust_outage): at_days = (also set): only one of",
            ),
            (
                neg,
                "[[event]] #2 (thrust_outage): duration_s = -1: must be in (0",
            ),
            (
                nan,
                "[[event]] #2 (thrust_scale): factor = NaN: must be in [0, 2]",
            ),
            (
                stray,
                "[[event]] #2 (thrust_outage): factor = (set): does not apply to thrust_outage",
            ),
            (
                when,
                "[[event]] #2 (thrust_outage): when = \"speed > 3\": unknown quantity `speed`",
            ),
        ];
        for (bad, want) in cases {
            let e = Timeline::new(&[spec("thrust_outage"), bad]).unwrap_err();
            assert!(e.to_string().starts_with(want), "{e}\nwant: {want}");
        }
    }

    #[test]
    fn navigation_noise_is_the_bias_plus_a_seeded_draw_in_the_local_frame() {
        let mut s = spec("nav_error");
        s.at_s = Some(0.0);
        s.pos_bias_rtn_m = Some([10.0, 0.0, 0.0]);
        s.vel_sigma_m_s = Some(0.1);
        s.seed = Some(7);
        let tl = Timeline::new(&[s]).unwrap();
        let run = || {
            let mut e = EventEngine::new(tl.clone());
            e.advance(&at(0));
            let (mut r, mut v) = ([7e6, 0.0, 0.0], [0.0, 7.5e3, 0.0]);
            assert!(e.corrupt_navigation(0.0, 0.0, &mut r, &mut v));
            (r, v)
        };
        let (r, v) = run();
        // At ξ = φ = 0, r̂ = x̂: the radial bias moves x only.
        assert_eq!(r, [7e6 + 10.0, 0.0, 0.0]);
        assert!(v[0] != 0.0 && (v[1] - 7.5e3).abs() < 1.0 && v[2] != 0.0);
        assert_eq!(run(), (r, v), "the same seed gives the same draws");
    }
}
