//! Allowed ranges and value parsers of the rig's numeric command-line options. A value out of
//! range is refused by clap before anything starts; `rig` prints it as one line
//! (`rig: error: invalid value '-5' for '--deadline-s <DEADLINE_S>': must be in (0, 10000] s`)
//! and exits with status 2. The options of the role processes (`--cpu`,
//! `--start-timeout-s`) are `node::cli`'s.

use ipc_types::range::Range;

/// \[s\] `rig run --deadline-s` (input deadline of every lockstep wait).
pub const DEADLINE_RANGE: Range =
    Range::open_closed(0.0, ipc_types::limits::PERIOD_MAX_S).unit("s");
/// \[s\] `rig soak --duration` (wall time): at most 30 days.
pub const SOAK_DURATION_RANGE: Range = Range::open_closed(0.0, 30.0 * 86_400.0).unit("s");
/// \[Hz\] `rig soak --rate`: a real-time wall period of at least
/// [`crate::scenario::REALTIME_PERIOD_MIN_S`].
pub const SOAK_RATE_RANGE: Range =
    Range::open_closed(0.0, 1.0 / crate::scenario::REALTIME_PERIOD_MIN_S).unit("Hz");
/// `rig mc --runs`.
pub const MC_RUNS_RANGE: Range = Range::closed(1.0, 1e6);
/// `rig mc --jobs` (parallel runs).
pub const MC_JOBS_RANGE: Range = Range::closed(1.0, 1024.0);
/// \[s\] `rig mc --record-every-s`: at most 3650 days.
pub const MC_RECORD_EVERY_RANGE: Range = Range::open_closed(0.0, 3650.0 * 86_400.0).unit("s");
/// \[d\] `rig mc --dense-days`: 0 (no dense window) to 3650 days.
pub const MC_DENSE_DAYS_RANGE: Range = Range::closed(0.0, 3650.0).unit("d");

/// `--deadline-s`.
pub fn parse_deadline_s(s: &str) -> Result<f64, String> {
    DEADLINE_RANGE.parse(s)
}

/// `rig soak --rate`.
pub fn parse_rate_hz(s: &str) -> Result<f64, String> {
    SOAK_RATE_RANGE.parse(s)
}

/// `rig mc --runs`.
pub fn parse_runs(s: &str) -> Result<u32, String> {
    MC_RUNS_RANGE.parse_int(s)
}

/// `rig mc --jobs`.
pub fn parse_jobs(s: &str) -> Result<usize, String> {
    MC_JOBS_RANGE.parse_int(s)
}

/// `rig mc --record-every-s`.
pub fn parse_record_every_s(s: &str) -> Result<f64, String> {
    MC_RECORD_EVERY_RANGE.parse(s)
}

/// `rig mc --dense-days`.
pub fn parse_dense_days(s: &str) -> Result<f64, String> {
    MC_DENSE_DAYS_RANGE.parse(s)
}

/// A clap error as one line (`invalid value '-5' for '--x <X>': must be ...`): the first line
/// of clap's message without its `error: ` prefix (the usage and the `--help` tip dropped).
pub fn one_line_clap_error(e: &clap::Error) -> String {
    let text = e.to_string();
    let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
    first.strip_prefix("error: ").unwrap_or(first).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn option_parsers_refuse_nan_infinities_zero_and_negatives_naming_the_range() {
        for bad in ["nan", "inf", "-inf", "-5", "0", "1e308", "x"] {
            assert!(parse_deadline_s(bad).is_err(), "{bad}");
            assert!(parse_rate_hz(bad).is_err(), "{bad}");
            assert!(parse_runs(bad).is_err(), "{bad}");
            assert!(parse_jobs(bad).is_err(), "{bad}");
            assert!(parse_record_every_s(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_deadline_s("60"), Ok(60.0));
        assert_eq!(parse_rate_hz("1000"), Ok(1000.0));
        assert_eq!(parse_runs("100"), Ok(100));
        assert_eq!(parse_jobs("2"), Ok(2));
        assert_eq!(parse_dense_days("0"), Ok(0.0));
        assert!(parse_dense_days("-1").is_err());
        assert_eq!(
            parse_deadline_s("-5").unwrap_err(),
            "must be in (0, 10000] s"
        );
        assert_eq!(parse_jobs("0").unwrap_err(), "must be in [1, 1024]");
    }
}
