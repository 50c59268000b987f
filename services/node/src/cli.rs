//! The command line every lockstep process shares (flattened into each binary's clap parser).
//!
//! Every numeric option is checked by its value parser, so a bad value is refused by clap (one
//! line naming the flag, the value and the allowed range; exit status 2) before the process
//! opens anything: `--start-timeout-s` in [`START_TIMEOUT_RANGE`], `--cpu` an online CPU.

use std::path::PathBuf;

use ipc_types::range::Range;

/// \[s\] allowed `--start-timeout-s`: finite, > 0, at most a day.
pub const START_TIMEOUT_RANGE: Range = Range::open_closed(0.0, START_TIMEOUT_MAX_S).unit("s");
/// \[s\] the longest `--start-timeout-s`: a day.
pub const START_TIMEOUT_MAX_S: f64 = 86_400.0;

/// \[s\] how much longer than the rig's own `--start-timeout-s` the processes it starts
/// wait for its Start: when a role is missing, the rig (which knows which one) decides
/// first, and the processes it did start do not time out before it.
pub const CHILD_START_MARGIN_S: f64 = 10.0;

/// The `--start-timeout-s` of the processes a rig with start timeout `rig_s` starts:
/// [`CHILD_START_MARGIN_S`] longer, within [`START_TIMEOUT_RANGE`].
pub fn child_start_timeout_s(rig_s: f64) -> f64 {
    (rig_s + CHILD_START_MARGIN_S).min(START_TIMEOUT_MAX_S)
}

/// Parses a `--start-timeout-s` value (seconds in [`START_TIMEOUT_RANGE`]).
pub fn parse_start_timeout_s(s: &str) -> Result<f64, String> {
    START_TIMEOUT_RANGE.parse(s)
}

/// Common arguments of `plant`, `guidance`, `attitude` and `wheels`. `rig run` passes all of
/// them; for a role left to `--external`, it prints the exact command line.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct NodeArgs {
    /// iceoryx2 prefix of the rig (`config.global.prefix`): isolates one rig from another on
    /// the same host, e.g. `rig4711_`.
    #[arg(long)]
    pub prefix: String,
    /// Role file written by `rig run` into the run folder (`roles.toml`): the resolved
    /// configuration of every role; each process reads its own section.
    #[arg(long)]
    pub config: PathBuf,
    /// Run identifier the rig's Start must carry (`rig run` passes it); a Start of another run
    /// is refused. Any run when omitted.
    #[arg(long)]
    pub run_id: Option<u64>,
    /// CPU to pin this process to (an index below the number of online CPUs), or `none` to
    /// leave its affinity alone. `rig run` pins every lockstep process to one CPU (only one is
    /// runnable at a time; docs/iceoryx2.md 2(ii)).
    #[arg(long, default_value = "none")]
    pub cpu: Cpu,
    /// Seconds to wait for the rig's Start before giving up, in (0, 86400].
    #[arg(long, default_value_t = 120.0, value_parser = parse_start_timeout_s, allow_negative_numbers = true)]
    pub start_timeout_s: f64,
    /// Log filter (`tracing` directives, e.g. `info` or `node=debug`); default `RUST_LOG`,
    /// else warnings and this workspace's info lines.
    #[arg(long, value_parser = crate::log::check_filter)]
    pub log_level: Option<String>,
    /// Process id of the rig that supervises this process (`rig run` passes its own): the
    /// process stops (exit 5) within a heartbeat period once that process is gone, and
    /// removes what the rig left on the prefix. Not watched when omitted.
    #[arg(long)]
    pub rig_pid: Option<u32>,
}

/// A `--cpu` value: a CPU index, or `none` (leave the affinity alone).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Cpu(pub Option<usize>);

impl core::str::FromStr for Cpu {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        parse_cpu(s).map(Cpu)
    }
}

impl core::fmt::Display for Cpu {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.0 {
            Some(c) => write!(f, "{c}"),
            None => f.write_str("none"),
        }
    }
}

/// Where the lockstep processes of a rig run (`rig run --cpu`, `rig bench-ipc --cpu`).
///
/// Measured on this project's 2-core VM (docs/iceoryx2.md §2(iv)): blocking waits are
/// fastest with the whole chain on one CPU (no cross-CPU wake-ups); yielding waits are
/// fastest with the chain split over two CPUs, where two of the three hops of a tick find
/// their reader already polling on the other CPU and only one needs a context switch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// Every process on one CPU, or unpinned (`none`).
    All(Cpu),
    /// `A,B`: plant and wheels on CPU A, attitude and guidance on CPU B (the chain plant →
    /// attitude → wheels → plant alternates between the two).
    Split(usize, usize),
}

impl Placement {
    /// The default for waits under `wait`: split over CPUs 0 and 1 for yielding waits on a
    /// machine with two CPUs or more, else everything on CPU 0.
    pub fn default_for(wait: crate::wait::WaitStrategy) -> Self {
        if wait == crate::wait::WaitStrategy::Yield && online_cpus() >= 2 {
            Self::Split(0, 1)
        } else {
            Self::All(Cpu(Some(0)))
        }
    }

    /// The CPU of `role`'s process.
    pub fn cpu_of(self, role: ipc_types::Role) -> Cpu {
        match self {
            Self::All(c) => c,
            Self::Split(a, b) => match role {
                ipc_types::Role::Attitude | ipc_types::Role::Guidance => Cpu(Some(b)),
                _ => Cpu(Some(a)),
            },
        }
    }

    /// Every CPU the placement pins to (empty for `none`).
    pub fn cpus(self) -> Vec<usize> {
        match self {
            Self::All(Cpu(c)) => c.into_iter().collect(),
            Self::Split(a, b) => vec![a, b],
        }
    }
}

impl core::str::FromStr for Placement {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.split_once(',') {
            None => parse_cpu(s).map(|c| Self::All(Cpu(c))),
            Some((a, b)) => {
                let cpu = |x: &str| match parse_cpu(x)? {
                    Some(c) => Ok(c),
                    None => Err(format!("`{s}`: a split placement names two CPU indices")),
                };
                let (a, b) = (cpu(a)?, cpu(b)?);
                if a == b {
                    return Err(format!(
                        "`{s}`: the two CPUs of a split placement must differ"
                    ));
                }
                Ok(Self::Split(a, b))
            }
        }
    }
}

impl core::fmt::Display for Placement {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::All(c) => write!(f, "{c}"),
            Self::Split(a, b) => write!(f, "{a},{b}"),
        }
    }
}

/// Number of online CPUs (`sysconf(_SC_NPROCESSORS_ONLN)`, at least 1).
pub fn online_cpus() -> usize {
    // SAFETY: sysconf reads a system constant; no memory is passed.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    usize::try_from(n).ok().filter(|&n| n > 0).unwrap_or(1)
}

/// Parses `--cpu`: `none`, or a CPU index below the number of online CPUs (a CPU that does not
/// exist is refused here, naming the range, instead of failing `sched_setaffinity` later in
/// every process).
pub fn parse_cpu(s: &str) -> Result<Option<usize>, String> {
    if s.eq_ignore_ascii_case("none") {
        return Ok(None);
    }
    let n = online_cpus();
    let range = format!("`none` or a CPU index in [0, {}] ({n} online CPUs)", n - 1);
    match s.trim().parse::<usize>() {
        Ok(c) if c < n => Ok(Some(c)),
        Ok(_) => Err(format!("must be {range}")),
        Err(_) => Err(format!(
            "`{s}` is neither a CPU index nor `none`: must be {range}"
        )),
    }
}

impl NodeArgs {
    /// The arguments as a command line (`--prefix P --config F ...`), the inverse of the
    /// parser; used by `rig run` to spawn a process or to print how to start it.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = vec![
            "--prefix".to_string(),
            self.prefix.clone(),
            "--config".to_string(),
            self.config.display().to_string(),
        ];
        if let Some(id) = self.run_id {
            v.push("--run-id".into());
            v.push(id.to_string());
        }
        v.push("--cpu".into());
        v.push(self.cpu.to_string());
        v.push("--start-timeout-s".into());
        v.push(format!("{}", self.start_timeout_s));
        if let Some(l) = &self.log_level {
            v.push("--log-level".into());
            v.push(l.clone());
        }
        if let Some(p) = self.rig_pid {
            v.push("--rig-pid".into());
            v.push(p.to_string());
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        args: NodeArgs,
    }

    #[test]
    fn to_args_is_the_inverse_of_the_parser() {
        for cpu in [Cpu(None), Cpu(Some(0)), Cpu(Some(online_cpus() - 1))] {
            for run_id in [None, Some(u64::MAX)] {
                let a = NodeArgs {
                    prefix: "rig42_".into(),
                    config: PathBuf::from("/tmp/run dir/roles.toml"),
                    log_level: run_id.map(|_| "node=debug,warn".to_string()),
                    run_id,
                    cpu,
                    start_timeout_s: 2.5,
                    rig_pid: run_id.map(|_| 4711),
                };
                let mut argv = vec!["x".to_string()];
                argv.extend(a.to_args());
                let back = Wrap::try_parse_from(argv).expect("parses").args;
                assert_eq!(back, a);
            }
        }
    }

    #[test]
    fn cpu_accepts_an_online_index_or_none_and_names_a_bad_value() {
        assert_eq!(parse_cpu("none"), Ok(None));
        assert_eq!(parse_cpu("NONE"), Ok(None));
        assert_eq!(parse_cpu("0"), Ok(Some(0)));
        let last = online_cpus() - 1;
        assert_eq!(parse_cpu(&last.to_string()), Ok(Some(last)));
        let e = parse_cpu("x1").unwrap_err();
        assert!(e.contains("x1"), "{e}");
        let e = parse_cpu(&online_cpus().to_string()).unwrap_err();
        assert!(e.contains(&format!("[0, {last}]")), "{e}");
        assert!(parse_cpu("99999").is_err());
    }

    #[test]
    fn a_placement_parses_one_cpu_none_or_two_different_cpus_and_maps_the_chain() {
        use ipc_types::Role;
        assert_eq!("none".parse(), Ok(Placement::All(Cpu(None))));
        assert_eq!("0".parse(), Ok(Placement::All(Cpu(Some(0)))));
        if online_cpus() >= 2 {
            let p: Placement = "1,0".parse().expect("split");
            assert_eq!(p, Placement::Split(1, 0));
            assert_eq!(p.to_string(), "1,0");
            assert_eq!(p.to_string().parse(), Ok(p));
            // Plant and wheels on the first CPU, attitude and guidance on the second: the
            // chain plant -> attitude -> wheels -> plant alternates.
            assert_eq!(p.cpu_of(Role::Plant), Cpu(Some(1)));
            assert_eq!(p.cpu_of(Role::Wheels), Cpu(Some(1)));
            assert_eq!(p.cpu_of(Role::Attitude), Cpu(Some(0)));
            assert_eq!(p.cpu_of(Role::Guidance), Cpu(Some(0)));
            assert_eq!(p.cpus(), vec![1, 0]);
        }
        for bad in ["0,0", "0,none", "0,x", &format!("0,{}", online_cpus())] {
            let e = bad.parse::<Placement>().unwrap_err();
            assert!(!e.is_empty(), "{bad}");
        }
        assert!("0,0".parse::<Placement>().unwrap_err().contains("differ"));
    }

    #[test]
    fn a_bad_start_timeout_is_refused_by_the_parser_naming_value_and_range() {
        for bad in ["-5", "nan", "0", "inf", "1e308"] {
            let e = Wrap::try_parse_from([
                "x",
                "--prefix",
                "p_",
                "--config",
                "r.toml",
                &format!("--start-timeout-s={bad}"),
            ])
            .err()
            .unwrap_or_else(|| panic!("{bad} accepted"));
            let text = e.to_string();
            assert_eq!(e.kind(), clap::error::ErrorKind::ValueValidation, "{text}");
            assert!(
                text.contains(bad) && text.contains("(0, 86400] s"),
                "{text}"
            );
        }
        let ok = Wrap::try_parse_from([
            "x",
            "--prefix",
            "p_",
            "--config",
            "r.toml",
            "--start-timeout-s",
            "0.5",
        ])
        .unwrap();
        assert_eq!(ok.args.start_timeout_s, 0.5);
    }
}
