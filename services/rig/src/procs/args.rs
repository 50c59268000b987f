//! The command-line options of the lockstep mode of `rig run` and the role-name parser.

use ipc_types::Role;
use node::lockstep::DEFAULT_INPUT_DEADLINE_S;

use super::ROLES;

/// Options of the lockstep mode of `rig run`.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct LockstepArgs {
    /// Roles left to processes started elsewhere (`plant`, `guidance`, `attitude`,
    /// `wheels`; repeat or comma-separate): the rig prints the exact command line for each
    /// and waits for it (`--start-timeout-s`).
    #[arg(long, value_delimiter = ',', value_parser = parse_role)]
    pub external: Vec<Role>,
    /// iceoryx2 prefix of this rig (default `rig<pid>_`): rigs with different prefixes run
    /// side by side without cross-talk.
    #[arg(long)]
    pub prefix: Option<String>,
    /// Where the processes run: a CPU for all of them, `none` (unpinned), or `A,B` (plant
    /// and wheels on A, attitude and guidance on B). Default: `0,1` for the yield strategy
    /// in lockstep on two CPUs or more, else `0`.
    #[arg(long)]
    pub cpu: Option<node::Placement>,
    /// How the lockstep processes wait for their inputs (overrides the scenario's `[run]
    /// wait`): `yield`, `block` or `backoff`.
    #[arg(long, value_enum)]
    pub wait: Option<node::WaitStrategy>,
    /// SCHED_FIFO priority of every lockstep process, in [0, 98] (overrides the scenario's
    /// `[run] lockstep_priority`; default and 0: none). The processes then run on one CPU;
    /// 10 keeps a yielding chain fast next to busy programs.
    #[arg(long, value_parser = clap::value_parser!(u8).range(0..=98))]
    pub lockstep_priority: Option<u8>,
    /// Input deadline of every lockstep wait, in seconds, in (0, 10000]; a miss is a fault.
    #[arg(long, default_value_t = DEFAULT_INPUT_DEADLINE_S, value_parser = crate::options::parse_deadline_s, allow_negative_numbers = true)]
    pub deadline_s: f64,
    /// Seconds to wait for the processes (external ones included) to come up, in (0, 86400].
    #[arg(long, default_value_t = 120.0, value_parser = node::cli::parse_start_timeout_s, allow_negative_numbers = true)]
    pub start_timeout_s: f64,
    /// Test only: the wheels publish one NaN telemetry at this tick (see the `wheels` binary).
    #[arg(long, hide = true)]
    pub inject_nan_at_tick: Option<u64>,
    /// Test only (real time): attitude sleeps this many µs before answering a state.
    #[arg(long, hide = true, default_value_t = 0)]
    pub inject_delay_us: u64,
    /// Test only: the delay at the ticks that are multiples of this.
    #[arg(long, hide = true, default_value_t = 1)]
    pub inject_delay_every: u64,
    /// Show a progress line on stderr while the run goes (set by `rig run` and `rig soak`
    /// when stderr is a terminal and there is no `--json`; not a flag).
    #[arg(skip)]
    pub progress: bool,
    /// Remote roles over Zenoh (`--remote`, `--listen`, `--connect`, `--remote-loopback`).
    #[command(flatten)]
    pub remote: super::remote::RemoteArgs,
}

impl Default for LockstepArgs {
    fn default() -> Self {
        Self {
            external: Vec::new(),
            prefix: None,
            cpu: None,
            wait: None,
            lockstep_priority: None,
            deadline_s: DEFAULT_INPUT_DEADLINE_S,
            start_timeout_s: 120.0,
            inject_nan_at_tick: None,
            inject_delay_us: 0,
            inject_delay_every: 1,
            progress: false,
            remote: super::remote::RemoteArgs::default(),
        }
    }
}

impl LockstepArgs {
    /// The placement of a run whose lockstep waits are `wait` (`realtime`: a real-time run,
    /// whose waits are paced and whose default is everything on CPU 0). A lockstep run
    /// resolves it with its priority first ([`Self::lockstep_plan`]).
    pub fn placement(&self, wait: node::WaitStrategy, realtime: bool) -> node::Placement {
        self.cpu.unwrap_or_else(|| {
            if realtime {
                node::Placement::All(node::cli::Cpu(Some(0)))
            } else {
                node::Placement::default_for(wait)
            }
        })
    }

    /// The SCHED_FIFO priority and placement of a lockstep chain waiting under `wait`, the
    /// scenario asking `asked` (`--lockstep-priority` wins): `node::sched::lockstep_plan`
    /// with this process's permission.
    pub fn lockstep_plan(
        &self,
        asked: Option<u8>,
        wait: node::WaitStrategy,
    ) -> Result<(u8, node::Placement), String> {
        node::sched::lockstep_plan(
            self.lockstep_priority.or(asked),
            wait,
            self.cpu,
            node::sched::fifo_allowed,
        )
    }
}

/// Parses a role name (`plant`, `guidance`, `attitude`, `wheels`).
pub fn parse_role(s: &str) -> Result<Role, String> {
    ROLES
        .iter()
        .copied()
        .find(|r| r.slug() == s)
        .ok_or_else(|| format!("`{s}` is not a role (plant, guidance, attitude, wheels)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn role_names_parse_and_bad_ones_are_named() {
        for r in ROLES {
            assert_eq!(parse_role(r.slug()), Ok(r));
        }
        let e = parse_role("rig").unwrap_err();
        assert!(e.contains("`rig`"), "{e}");
    }
}
