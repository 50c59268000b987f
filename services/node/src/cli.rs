//! The command line every lockstep process shares (flattened into each binary's clap parser).

use std::path::PathBuf;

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
    /// CPU to pin this process to, or `none` to leave its affinity alone. `rig run` pins every
    /// lockstep process to one CPU (only one is runnable at a time; iceoryx2-notes.md 2(ii)).
    #[arg(long, default_value = "none")]
    pub cpu: Cpu,
    /// Seconds to wait for the rig's Start before giving up.
    #[arg(long, default_value_t = 120.0)]
    pub start_timeout_s: f64,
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

/// Parses `--cpu`: a CPU index or `none`.
pub fn parse_cpu(s: &str) -> Result<Option<usize>, String> {
    if s.eq_ignore_ascii_case("none") {
        return Ok(None);
    }
    s.parse::<usize>()
        .map(Some)
        .map_err(|_| format!("`{s}` is neither a CPU index nor `none`"))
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
        for cpu in [Cpu(None), Cpu(Some(0)), Cpu(Some(3))] {
            for run_id in [None, Some(u64::MAX)] {
                let a = NodeArgs {
                    prefix: "rig42_".into(),
                    config: PathBuf::from("/tmp/run dir/roles.toml"),
                    run_id,
                    cpu,
                    start_timeout_s: 2.5,
                };
                let mut argv = vec!["x".to_string()];
                argv.extend(a.to_args());
                let back = Wrap::try_parse_from(argv).expect("parses").args;
                assert_eq!(back, a);
            }
        }
    }

    #[test]
    fn cpu_accepts_an_index_or_none_and_names_a_bad_value() {
        assert_eq!(parse_cpu("none"), Ok(None));
        assert_eq!(parse_cpu("NONE"), Ok(None));
        assert_eq!(parse_cpu("1"), Ok(Some(1)));
        let e = parse_cpu("x1").unwrap_err();
        assert!(e.contains("x1"), "{e}");
    }
}
