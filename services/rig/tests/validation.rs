//! Every numeric key of the scenario schema against bad values (issue 12, item 3).
//!
//! The keys are not listed by hand: they are the numeric leaves (and array elements) of the
//! resolved default scenario, walked as a TOML tree, plus the optional keys that the
//! defaults leave out. A key added to any section is covered without touching this file.
//! Each key is fed, alone in a scenario file, NaN, +∞, −∞, a negative value, zero and 1e308
//! (TOML `nan`, `inf`, `-inf`, `-1`, `0`, `1e308`); each case must either be refused with one
//! line naming the file, the key, the value and what it must be, or be accepted with the value
//! in place. NaN, ±∞ and 1e308 are refused everywhere.

use std::path::Path;

use rig::scenario::Scenario;
use toml::Value;

/// A numeric key of the schema: its table path and name, the element for an array.
#[derive(Clone, Debug)]
struct Leaf {
    path: Vec<String>,
    index: Option<usize>,
    integer: bool,
    /// The default array (for an element).
    array: Option<Vec<Value>>,
}

impl Leaf {
    fn dotted(&self) -> String {
        let mut s = self.path.join(".");
        if let Some(i) = self.index {
            s.push_str(&format!("[{i}]"));
        }
        s
    }

    fn name(&self) -> &str {
        self.path.last().expect("key")
    }
}

fn walk(v: &Value, path: &mut Vec<String>, out: &mut Vec<Leaf>) {
    match v {
        Value::Table(t) => {
            for (k, v) in t {
                path.push(k.clone());
                walk(v, path, out);
                path.pop();
            }
        }
        Value::Integer(_) | Value::Float(_) => out.push(Leaf {
            path: path.clone(),
            index: None,
            integer: v.is_integer(),
            array: None,
        }),
        Value::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                if e.is_integer() || e.is_float() {
                    out.push(Leaf {
                        path: path.clone(),
                        index: Some(i),
                        integer: e.is_integer(),
                        array: Some(a.clone()),
                    });
                }
            }
        }
        _ => {}
    }
}

fn insert(root: &mut Value, path: &[&str], v: Value) {
    let mut t = root.as_table_mut().expect("table");
    for p in &path[..path.len() - 1] {
        t = t
            .entry(p.to_string())
            .or_insert_with(|| Value::Table(Default::default()))
            .as_table_mut()
            .expect("table");
    }
    t.insert(path[path.len() - 1].to_string(), v);
}

/// Every numeric key: the resolved defaults, plus the optional keys they leave out.
fn schema_leaves() -> Vec<Leaf> {
    let mut root = Value::try_from(Scenario::default()).expect("defaults serialise");
    for role in ["plant", "guidance", "attitude", "wheels"] {
        insert(
            &mut root,
            &["realtime", role, "sched_fifo_priority"],
            Value::Integer(50),
        );
        insert(
            &mut root,
            &["realtime", role, "cpu_affinity"],
            Value::Array(vec![Value::Integer(0)]),
        );
    }
    insert(
        &mut root,
        &["wheels", "sim", "silent_after"],
        Value::Integer(10),
    );
    insert(
        &mut root,
        &["wheels", "sim", "unplug_after"],
        Value::Integer(10),
    );
    // Written only when set (campaign hashes of the scenarios that do not set it).
    insert(
        &mut root,
        &["wheels", "serial", "max_offline_ticks"],
        Value::Integer(0),
    );
    insert(
        &mut root,
        &["guidance", "max_du_fine_deg"],
        Value::Float(0.0),
    );
    let mut out = Vec::new();
    walk(&root, &mut Vec::new(), &mut out);
    out
}

/// The scenario text with only `leaf` set to `v` (the rest of its array as by default).
fn probe_text(leaf: &Leaf, v: &Value) -> String {
    let value = match (&leaf.array, leaf.index) {
        (Some(a), Some(i)) => {
            let mut a = a.clone();
            a[i] = v.clone();
            Value::Array(a)
        }
        _ => v.clone(),
    };
    let mut root = Value::Table(Default::default());
    let path: Vec<&str> = leaf.path.iter().map(String::as_str).collect();
    insert(&mut root, &path, value);
    let text = toml::to_string(&root).expect("probe serialises");
    // The serialiser spells 1e308 out in 309 digits; a scenario file would say `1e308`.
    let mut one = toml::Table::new();
    one.insert("x".into(), Value::Float(1e308));
    let long = toml::to_string(&one).expect("serialises");
    let long = long.trim().trim_start_matches("x = ");
    text.replace(long, "1e308")
}

/// The value at `leaf` in a parsed scenario, as f64.
fn value_at(s: &Scenario, leaf: &Leaf) -> f64 {
    let mut v = Value::try_from(s).expect("serialise");
    for p in &leaf.path {
        v = match v.get(p) {
            Some(x) => x.clone(),
            // Keys written only when not 0 (see `schema_leaves`).
            None if leaf.dotted() == "wheels.serial.max_offline_ticks"
                || leaf.dotted() == "guidance.max_du_fine_deg" =>
            {
                return 0.0
            }
            None => panic!("{} missing", leaf.dotted()),
        };
    }
    if let Some(i) = leaf.index {
        v = v.as_array().expect("array")[i].clone();
    }
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .expect("number")
}

struct Probe {
    spelt: &'static str,
    float: f64,
    /// Refused by every key (never a valid configuration value).
    always_refused: bool,
}

const PROBES: [Probe; 6] = [
    Probe {
        spelt: "nan",
        float: f64::NAN,
        always_refused: true,
    },
    Probe {
        spelt: "inf",
        float: f64::INFINITY,
        always_refused: true,
    },
    Probe {
        spelt: "-inf",
        float: f64::NEG_INFINITY,
        always_refused: true,
    },
    Probe {
        spelt: "-1",
        float: -1.0,
        always_refused: false,
    },
    Probe {
        spelt: "0",
        float: 0.0,
        always_refused: false,
    },
    Probe {
        spelt: "1e308",
        float: 1e308,
        always_refused: true,
    },
];

fn toml_value(leaf: &Leaf, p: &Probe) -> Value {
    if leaf.integer && p.float.is_finite() && p.float.abs() < 1e18 {
        Value::Integer(p.float as i64)
    } else {
        Value::Float(p.float)
    }
}

/// `Ok(())` when accepted, the one-line message when refused.
fn outcome(leaf: &Leaf, p: &Probe) -> Result<(), String> {
    let text = probe_text(leaf, &toml_value(leaf, p));
    match Scenario::parse(&text, Path::new("probe.toml")) {
        Ok(s) => {
            let got = value_at(&s, leaf);
            assert_eq!(
                got,
                p.float,
                "{} = {}: accepted as {got}",
                leaf.dotted(),
                p.spelt
            );
            Ok(())
        }
        Err(e) => Err(e.to_string()),
    }
}

#[test]
fn every_numeric_key_refuses_nan_infinities_and_1e308_and_names_file_key_value_and_range() {
    let leaves = schema_leaves();
    assert!(
        leaves.len() > 120,
        "only {} numeric keys found in the resolved scenario",
        leaves.len()
    );
    let mut refused = 0;
    let mut accepted = 0;
    for leaf in &leaves {
        for p in &PROBES {
            match outcome(leaf, p) {
                Ok(()) => {
                    assert!(
                        !p.always_refused,
                        "{} = {} accepted",
                        leaf.dotted(),
                        p.spelt
                    );
                    accepted += 1;
                }
                Err(e) => {
                    refused += 1;
                    let case = format!("{} = {}", leaf.dotted(), p.spelt);
                    assert!(!e.contains('\n'), "{case}: not one line: {e}");
                    assert!(e.starts_with("scenario probe.toml: "), "{case}: {e}");
                    assert!(e.contains(leaf.name()), "{case}: key not named: {e}");
                    let value_named = if leaf.index.is_some() {
                        e.contains(p.spelt)
                    } else {
                        e.contains(&format!("= {}", p.spelt))
                    };
                    assert!(value_named, "{case}: value not named: {e}");
                    assert!(
                        e.contains(": must be ") || e.contains("expected"),
                        "{case}: no range: {e}"
                    );
                    let table = &leaf.path[..leaf.path.len() - 1];
                    assert!(
                        e.contains(&format!("[{}]", table.join("."))),
                        "{case}: table not named: {e}"
                    );
                }
            }
        }
    }
    eprintln!(
        "{} numeric keys x {} values: {refused} refused, {accepted} accepted",
        leaves.len(),
        PROBES.len()
    );
}

fn leaf(dotted: &str) -> Leaf {
    schema_leaves()
        .into_iter()
        .find(|l| l.dotted() == dotted)
        .unwrap_or_else(|| panic!("{dotted} is not a numeric key"))
}

#[test]
fn the_zero_and_negative_conventions_are_the_documented_ones() {
    let zero = &PROBES[4];
    let minus_one = &PROBES[3];
    // 0 = off / none / fly to τ = 1 / no dispersion / coast.
    for key in [
        "run.stop_after_days",
        "run.checkpoint_at_tau",
        "plant.mu_earth_m3_s2",
        "plant.thrust.n0_m_s2",
        "wheels.realistic.max_power_w",
        "wheels.realistic.torque_lsb_nm",
        "wheels.realistic.lag_time_constant_s",
        "wheels.realistic.dead_time_s",
        "wheels.serial.retries",
        "wheels.serial.max_offline_ticks",
        "guidance.max_du_fine_deg",
        "dispersions.runs",
        "dispersions.r0_sigma_m",
        "dispersions.thrust_coeff_sigma",
        "initial.dr0_m",
        "initial.dv0_rtn_m_s[2]",
    ] {
        assert_eq!(outcome(&leaf(key), zero), Ok(()), "{key} = 0");
    }
    for key in [
        "run.control_period_s",
        "run.record_every_s",
        "run.max_duration_days",
        "run.time_scale",
        "mission.n0_m_s2",
        "mission.c_m_s",
        "mission.mu_m3_s2",
        "tables.nodes_per_rev",
        "guidance.fine_interval_s",
        "attitude.control_period_s",
        "plant.substeps",
        "plant.epoch.day",
        "wheels.realistic.max_substep_s",
        "realtime.interval_log_s",
        "realtime.plant.sched_fifo_priority",
    ] {
        assert!(outcome(&leaf(key), zero).is_err(), "{key} = 0 accepted");
    }
    for key in [
        "initial.dr0_m",
        "initial.xi0_deg",
        "initial.euler_321_deg[0]",
        "plant.epoch.ut1_minus_utc_s",
    ] {
        assert_eq!(outcome(&leaf(key), minus_one), Ok(()), "{key} = -1");
    }
    for key in [
        "run.control_period_s",
        "run.stop_after_days",
        "run.max_duration_days",
        "run.record_every_s",
        "run.checkpoint_at_tau",
        "dispersions.v0_sigma_m_s",
        // I_x = 1200 kg m² would reach 0 after 20 min of a 60-day run.
        "plant.inertia.ix_rate_kg_m2_s",
    ] {
        assert!(
            outcome(&leaf(key), minus_one).is_err(),
            "{key} = -1 accepted"
        );
    }
}

#[test]
fn the_faults_of_the_issue_are_refused_with_one_line_each() {
    for (text, line) in [
        (
            "[run]\ncontrol_period_s = -1\n",
            "scenario x.toml: [run] control_period_s = -1: must be in [0.001, 60] s",
        ),
        (
            "[run]\ncontrol_period_s = 0\n",
            "scenario x.toml: [run] control_period_s = 0: must be in [0.001, 60] s",
        ),
        (
            "[run]\ncontrol_period_s = nan\n",
            "scenario x.toml: [run] control_period_s = nan: must be in [0.001, 60] s",
        ),
        (
            "[run]\ncontrol_period_s = 1e6\n",
            "scenario x.toml: [run] control_period_s = 1000000: must be in [0.001, 60] s",
        ),
        (
            "[run]\nstop_after_days = -1\n",
            "scenario x.toml: [run] stop_after_days = -1: must be 0 (fly to τ = 1) or in (0, 3650] d",
        ),
        (
            "[run]\nstop_after_days = nan\n",
            "scenario x.toml: [run] stop_after_days = nan: must be 0 (fly to τ = 1) or in (0, 3650] d",
        ),
        (
            "[run]\nstop_after_days = 1e308\nmax_duration_days = 1e308\n",
            "scenario x.toml: [run] max_duration_days = 1e308: must be in (0, 3650] d",
        ),
        (
            "[run]\nmax_duration_days = -1\n",
            "scenario x.toml: [run] max_duration_days = -1: must be in (0, 3650] d",
        ),
        (
            "[run]\nrecord_every_s = -5\n",
            "scenario x.toml: [run] record_every_s = -5: must be in [control_period_s = 1, 315360000] s",
        ),
        (
            "[run]\nrecord_every_s = nan\n",
            "scenario x.toml: [run] record_every_s = nan: must be in [control_period_s = 1, 315360000] s",
        ),
    ] {
        let e = Scenario::parse(text, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert_eq!(e, line);
    }
}
