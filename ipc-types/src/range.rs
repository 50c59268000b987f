//! Allowed ranges of configuration values (scenario files, role files, command lines) and the
//! one error every refusal produces, [`InvalidValue`]:
//!
//! ```text
//! control_period_s = -1: must be in [0.001, 60] s
//! ```
//!
//! A scenario loader prefixes the file and the table (`scenario x.toml: [run] ...`); a command
//! line parser the flag. Every configuration type checks each of its numeric values with
//! [`Range::check`] (or reports a relation between values with [`InvalidValue::new`]), so the
//! messages read the same whatever the section.
//!
//! NaN and ±∞ are outside every range. A range may also accept exactly 0 with a stated
//! meaning ([`Range::or_zero`]), for the "0 = off" conventions of the scenario files.
//!
//! ```
//! use ipc_types::range::Range;
//! const PERIOD: Range = Range::closed(1e-3, 60.0).unit("s");
//! assert!(PERIOD.check("control_period_s", 1.0).is_ok());
//! let e = PERIOD.check("control_period_s", -1.0).unwrap_err();
//! assert_eq!(e.to_string(), "control_period_s = -1: must be in [0.001, 60] s");
//! let e = PERIOD.check("control_period_s", f64::NAN).unwrap_err();
//! assert_eq!(e.to_string(), "control_period_s = nan: must be in [0.001, 60] s");
//! ```

use core::fmt;

/// One end of a [`Range`].
#[derive(Clone, Copy, Debug, PartialEq)]
struct Bound {
    value: f64,
    inclusive: bool,
    /// The key the bound comes from, for a bound that is another value of the same
    /// configuration (printed as `name = value`).
    name: Option<&'static str>,
}

/// The finite values a configuration key accepts: an interval (each end open or closed,
/// possibly given by another key), its unit, and optionally the value 0 with a meaning.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    lo: Bound,
    hi: Bound,
    unit: &'static str,
    zero: Option<&'static str>,
}

const fn bound(value: f64, inclusive: bool) -> Bound {
    Bound {
        value,
        inclusive,
        name: None,
    }
}

impl Range {
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Self::new(bound(lo, true), bound(hi, true))
    }

    /// `(lo, hi]`.
    pub const fn open_closed(lo: f64, hi: f64) -> Self {
        Self::new(bound(lo, false), bound(hi, true))
    }

    /// `[lo, hi)`.
    pub const fn closed_open(lo: f64, hi: f64) -> Self {
        Self::new(bound(lo, true), bound(hi, false))
    }

    /// `(lo, hi)`.
    pub const fn open(lo: f64, hi: f64) -> Self {
        Self::new(bound(lo, false), bound(hi, false))
    }

    const fn new(lo: Bound, hi: Bound) -> Self {
        Self {
            lo,
            hi,
            unit: "",
            zero: None,
        }
    }

    /// The same range, printed with `unit` (e.g. `"s"`, `"m/s"`).
    pub const fn unit(mut self, unit: &'static str) -> Self {
        self.unit = unit;
        self
    }

    /// The same range, and also exactly 0, which means `meaning` (e.g. `"off"`).
    pub const fn or_zero(mut self, meaning: &'static str) -> Self {
        self.zero = Some(meaning);
        self
    }

    /// The same range with its lower end the value of the key `name` (a relation between
    /// two keys, printed `[name = value, hi]`).
    pub const fn lo_from(mut self, name: &'static str) -> Self {
        self.lo.name = Some(name);
        self
    }

    /// The same range with its upper end the value of the key `name`.
    pub const fn hi_from(mut self, name: &'static str) -> Self {
        self.hi.name = Some(name);
        self
    }

    /// True when `v` is finite and in the range (or is 0 and the range accepts 0).
    pub fn contains(&self, v: f64) -> bool {
        if !v.is_finite() {
            return false;
        }
        if v == 0.0 && self.zero.is_some() {
            return true;
        }
        let above = if self.lo.inclusive {
            v >= self.lo.value
        } else {
            v > self.lo.value
        };
        let below = if self.hi.inclusive {
            v <= self.hi.value
        } else {
            v < self.hi.value
        };
        above && below
    }

    /// `Ok` when `value` is in the range, else the error naming `key`, the value and the range.
    pub fn check(&self, key: &'static str, value: f64) -> Result<(), InvalidValue> {
        if self.contains(value) {
            Ok(())
        } else {
            Err(InvalidValue::out_of(key, Value::F64(value), *self))
        }
    }

    /// [`Range::check`] of an integer (its range given in the same `f64` terms; every
    /// integer of the configuration types is exactly representable).
    pub fn check_int(&self, key: &'static str, value: impl Into<i128>) -> Result<(), InvalidValue> {
        let v: i128 = value.into();
        if self.contains(v as f64) {
            Ok(())
        } else {
            Err(InvalidValue::out_of(key, Value::Int(v), *self))
        }
    }

    /// [`Range::check`] of each element of an array; the key of element `i` is `key[i]`.
    pub fn check_each(&self, key: &'static str, values: &[f64]) -> Result<(), InvalidValue> {
        for (i, &v) in values.iter().enumerate() {
            if !self.contains(v) {
                return Err(InvalidValue::out_of(key, Value::F64(v), *self).at(i));
            }
        }
        Ok(())
    }

    /// A value parser for a command-line option: the number (TOML or Rust spelling), in the
    /// range, or the message `` `text`: must be in ... `` (clap adds the flag).
    pub fn parse(&self, text: &str) -> Result<f64, String> {
        let v: f64 = text
            .trim()
            .parse()
            .map_err(|_| format!("`{text}` is not a number"))?;
        if self.contains(v) {
            Ok(v)
        } else {
            Err(format!("must be {self}"))
        }
    }

    /// [`Range::parse`] of an integer option (`T` any integer type the range fits in).
    pub fn parse_int<T: TryFrom<i128>>(&self, text: &str) -> Result<T, String> {
        let v: i128 = text
            .trim()
            .parse()
            .map_err(|_| format!("`{text}` is not an integer"))?;
        if !self.contains(v as f64) {
            return Err(format!("must be {self}"));
        }
        T::try_from(v).map_err(|_| format!("must be {self}"))
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(z) = self.zero {
            write!(f, "0 ({z}) or ")?;
        }
        let end = |b: &Bound| match b.name {
            Some(n) => format!("{n} = {}", fmt_f64(b.value)),
            None => fmt_f64(b.value),
        };
        write!(
            f,
            "in {}{}, {}{}",
            if self.lo.inclusive { '[' } else { '(' },
            end(&self.lo),
            end(&self.hi),
            if self.hi.inclusive { ']' } else { ')' },
        )?;
        if !self.unit.is_empty() {
            write!(f, " {}", self.unit)?;
        }
        Ok(())
    }
}

/// A number as a scenario file spells it: `nan`, `inf`, `-inf`, integers without a
/// fraction (`-1`, `600`), anything else in Rust's shortest round-trip form (`0.001`,
/// `1e308`, `1e-13`).
pub fn fmt_f64(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else if v == v.trunc() && v.abs() < 1e16 {
        format!("{v}")
    } else {
        format!("{v:?}")
    }
}

/// Deepest key path an [`InvalidValue`] holds (`table.sub.key`).
const MAX_DEPTH: usize = 4;

/// The value of an [`InvalidValue`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// A float (printed by [`fmt_f64`]).
    F64(f64),
    /// An integer.
    Int(i128),
    /// A value spelt out (e.g. `[]`).
    Text(&'static str),
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::F64(v) => f.write_str(&fmt_f64(*v)),
            Value::Int(v) => write!(f, "{v}"),
            Value::Text(t) => f.write_str(t),
        }
    }
}

/// What a refused value must be: in a range, or satisfy a relation stated in words.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Must {
    /// In this range.
    Range(Range),
    /// This relation (e.g. "different from master_address").
    Relation(&'static str),
}

impl fmt::Display for Must {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Must::Range(r) => r.fmt(f),
            Must::Relation(s) => f.write_str(s),
        }
    }
}

/// A configuration value that is refused: the key (a dotted path inside the section that
/// checked it, e.g. `thrust.n0_m_s2`, with `[i]` for an array element), the value, and what
/// it must be. Displayed as `key = value: must be ...`. One pointer wide (the detail is
/// boxed), so an error type of a per-tick path can carry it at no cost to its `Ok` path.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{}{} = {}: must be {}", self.key(), self.index_text(), self.0.value, self.0.must)]
pub struct InvalidValue(Box<Detail>);

#[derive(Clone, Debug, PartialEq)]
struct Detail {
    path: [&'static str; MAX_DEPTH],
    depth: u8,
    index: Option<u32>,
    value: Value,
    must: Must,
}

impl InvalidValue {
    fn out_of(key: &'static str, value: Value, range: Range) -> Self {
        Self::new(key, value, Must::Range(range))
    }

    fn new(key: &'static str, value: Value, must: Must) -> Self {
        let mut path = [""; MAX_DEPTH];
        path[MAX_DEPTH - 1] = key;
        Self(Box::new(Detail {
            path,
            depth: 1,
            index: None,
            value,
            must,
        }))
    }

    /// A value that violates the relation `must` (a range violation comes from
    /// [`Range::check`]).
    pub fn relation(key: &'static str, value: Value, must: &'static str) -> Self {
        Self::new(key, value, Must::Relation(must))
    }

    /// The same error for element `i` of the array `key`.
    pub fn at(mut self, i: usize) -> Self {
        self.0.index = Some(i as u32);
        self
    }

    /// The same error with its key placed in the sub-table `table` (`n0_m_s2` in `thrust`
    /// becomes `thrust.n0_m_s2`); beyond the deepest path the outermost tables are dropped.
    pub fn within(mut self, table: &'static str) -> Self {
        let d = &mut *self.0;
        if usize::from(d.depth) < MAX_DEPTH {
            d.depth += 1;
            d.path[MAX_DEPTH - usize::from(d.depth)] = table;
        }
        self
    }

    /// The dotted key (without the element index).
    pub fn key(&self) -> String {
        self.0.path[MAX_DEPTH - usize::from(self.0.depth)..].join(".")
    }

    /// The key's last component (the name in its own table).
    pub fn leaf(&self) -> &'static str {
        self.0.path[MAX_DEPTH - 1]
    }

    /// The refused value.
    pub fn value(&self) -> Value {
        self.0.value
    }

    /// What the value must be.
    pub fn must(&self) -> Must {
        self.0.must
    }

    /// The error as a scenario file locates it: the tables of the key as a TOML table header,
    /// then the key's own name, `[plant.thrust] n0_m_s2 = -1: must be in [0, 0.1] m/s²`
    /// (place the key in its top table with [`InvalidValue::within`] first).
    pub fn in_table(&self) -> String {
        let start = MAX_DEPTH - usize::from(self.0.depth);
        let tables = self.0.path[start..MAX_DEPTH - 1].join(".");
        let head = if tables.is_empty() {
            String::new()
        } else {
            format!("[{tables}] ")
        };
        format!(
            "{head}{}{} = {}: must be {}",
            self.leaf(),
            self.index_text(),
            self.0.value,
            self.0.must
        )
    }

    fn index_text(&self) -> String {
        self.0.index.map(|i| format!("[{i}]")).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_print_their_ends_unit_and_zero_meaning() {
        let r = Range::open_closed(0.0, 60.0).unit("s");
        assert_eq!(r.to_string(), "in (0, 60] s");
        let r = Range::closed(0.0, 3650.0).unit("d").or_zero("fly to τ = 1");
        assert_eq!(r.to_string(), "0 (fly to τ = 1) or in [0, 3650] d");
        let r = Range::closed(1.0, 3.0e8)
            .lo_from("control_period_s")
            .unit("s");
        assert_eq!(r.to_string(), "in [control_period_s = 1, 300000000] s");
        assert_eq!(Range::open(1e-15, 1e-6).to_string(), "in (1e-15, 1e-6)");
    }

    #[test]
    fn nan_and_infinities_are_outside_every_range_and_spelt_as_in_toml() {
        let r = Range::closed(-1e300, 1e300).or_zero("off");
        for (v, s) in [
            (f64::NAN, "nan"),
            (f64::INFINITY, "inf"),
            (-f64::INFINITY, "-inf"),
        ] {
            let e = r.check("k", v).unwrap_err();
            assert_eq!(e.value().to_string(), s);
            assert!(
                e.to_string().starts_with(&format!("k = {s}: must be ")),
                "{e}"
            );
        }
        assert_eq!(fmt_f64(1e308), "1e308");
        assert_eq!(fmt_f64(-1.0), "-1");
        assert_eq!(fmt_f64(0.5), "0.5");
    }

    #[test]
    fn open_and_closed_ends_and_zero_are_honoured() {
        let r = Range::open_closed(0.0, 1.0);
        assert!(!r.contains(0.0) && r.contains(1.0) && r.contains(1e-300));
        let r = Range::closed_open(0.0, 1.0);
        assert!(r.contains(0.0) && !r.contains(1.0));
        let r = Range::closed(5.0, 6.0).or_zero("off");
        assert!(r.contains(0.0) && !r.contains(1.0) && r.contains(5.0));
        assert!(Range::closed(1.0, 64.0).check_int("n", 0u32).is_err());
        assert!(Range::closed(1.0, 64.0).check_int("n", 64u32).is_ok());
        let e = Range::closed(-1.0, 1.0)
            .check_each("v", &[0.0, 2.0])
            .unwrap_err();
        assert_eq!(e.to_string(), "v[1] = 2: must be in [-1, 1]");
        assert_eq!(
            e.clone().within("a").to_string(),
            "a.v[1] = 2: must be in [-1, 1]"
        );
        assert_eq!(e.within("a").within("b").key(), "b.a.v");
        let e = InvalidValue::relation("x", Value::Int(3), "odd").within("t");
        assert_eq!(e.to_string(), "t.x = 3: must be odd");
        assert_eq!(e.clone().within("s").in_table(), "[s.t] x = 3: must be odd");
        assert_eq!(e.at(2).in_table(), "[t] x[2] = 3: must be odd");
    }

    #[test]
    fn the_option_parser_names_the_value_and_the_range() {
        let r = Range::open_closed(0.0, 10.0).unit("s");
        assert_eq!(r.parse("2.5"), Ok(2.5));
        assert_eq!(r.parse("-5").unwrap_err(), "must be in (0, 10] s");
        assert_eq!(r.parse("nan").unwrap_err(), "must be in (0, 10] s");
        assert!(r.parse("x").unwrap_err().contains("`x`"));
        let n = Range::closed(1.0, 8.0);
        assert_eq!(n.parse_int::<u32>("8"), Ok(8));
        assert_eq!(n.parse_int::<u32>("0").unwrap_err(), "must be in [1, 8]");
        assert!(n
            .parse_int::<u32>("1.5")
            .unwrap_err()
            .contains("not an integer"));
    }
}
