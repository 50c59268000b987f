//! Errors of the process runtime and the exit codes of the lockstep processes.

use std::path::PathBuf;

use ipc_types::Role;

/// Exit codes of `plant`, `guidance`, `attitude` and `wheels` (the rig reads them).
pub mod exit {
    /// Finished its part of the run, or stopped by the rig's Stop.
    pub const OK: u8 = 0;
    /// An unexpected failure (I/O, iceoryx2 error, model error).
    pub const FAILURE: u8 = 1;
    /// Bad command line.
    pub const USAGE: u8 = 2;
    /// A lockstep fault: an input deadline missed, an input's publisher dead, a protocol
    /// violation (a message for the wrong tick), a device beyond its tolerance.
    pub const FAULT: u8 = 3;
    /// Refused to join: another schema (built from another ipc-types), other QoS, another
    /// run id or role file than the rig's Start, or an unusable configuration.
    pub const REFUSED: u8 = 4;
    /// Stopped by the rig's Abort (a fault elsewhere), or because the rig is gone
    /// (`--rig-pid`).
    pub const ABORTED: u8 = 5;
    /// Stopped by SIGTERM or SIGINT (128 + 15, the shell convention for SIGTERM; iceoryx2's
    /// WaitSet reports both signals alike).
    pub const SIGNALLED: u8 = 143;
}

/// What can go wrong in a lockstep process.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The role file is unusable (parse error, missing section, unknown key, bad value).
    #[error("role file {}: {message}", path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The rig prefix or node name is invalid, or the node could not be created.
    #[error(transparent)]
    Node(#[from] ipc_types::ConfigError),
    /// A topic could not be opened (schema, type or QoS mismatch among them).
    #[error(transparent)]
    Open(#[from] ipc_types::OpenError),
    /// A port could not be created.
    #[error(transparent)]
    Port(#[from] ipc_types::PortError),
    /// A publish failed.
    #[error(transparent)]
    Publish(#[from] ipc_types::PublishError),
    /// iceoryx2 failed: receiving, waiting, a WaitSet call.
    #[error("{what}: {detail}")]
    Ipc {
        /// The operation.
        what: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// The rig's Start does not match this process (another run, another role file).
    #[error("refusing the rig's Start: {0}")]
    StartMismatch(String),
    /// No Start arrived in time.
    #[error("no Start from the rig within {timeout_s} s (prefix {prefix:?})")]
    StartTimeout {
        /// \[s\] how long it waited.
        timeout_s: f64,
        /// The rig prefix it waited on.
        prefix: String,
    },
    /// A lockstep input did not arrive within its deadline.
    #[error(
        "input deadline missed: no {topic} from {} for tick {tick} within {deadline_s} s",
        .from.slug()
    )]
    Deadline {
        /// Service name of the input.
        topic: &'static str,
        /// Role that publishes it.
        from: Role,
        /// \[tick\] the tick waited for.
        tick: u64,
        /// \[s\] the deadline.
        deadline_s: f64,
    },
    /// The publisher of an input was found dead (its process crashed and was cleaned up).
    #[error("the publisher of {topic} ({}) is dead", .from.slug())]
    PublisherDead {
        /// Service name of the input.
        topic: &'static str,
        /// Role that publishes it.
        from: Role,
    },
    /// A message broke the lockstep protocol (a future tick, a command for a tick already
    /// answered, no command in force).
    #[error("lockstep protocol violation: {0}")]
    Protocol(String),
    /// The model library refused a step or a configuration.
    #[error("{0}")]
    Model(String),
    /// A device the role drives failed beyond what the scenario tolerates (the serial wheel
    /// bus offline for more than `[wheels.serial] max_offline_ticks`): a fault of the run.
    #[error("{0}")]
    Device(String),
    /// CPU placement failed.
    #[error("placing the process: {0}")]
    Sched(#[from] timing::TimingError),
    /// The rig that supervises this process (`--rig-pid`) is gone: nobody will send Stop.
    #[error("the rig (pid {pid}) is gone: stopping")]
    RigGone {
        /// Its process id.
        pid: u32,
    },
}

impl NodeError {
    /// The exit code for this error ([`exit`]).
    pub fn exit_code(&self) -> u8 {
        use ipc_types::OpenError as O;
        match self {
            NodeError::Deadline { .. }
            | NodeError::PublisherDead { .. }
            | NodeError::Protocol(_)
            | NodeError::Device(_) => exit::FAULT,
            NodeError::Open(
                O::SchemaMismatch { .. } | O::IncompatibleType { .. } | O::QosMismatch { .. },
            )
            | NodeError::StartMismatch(_)
            | NodeError::Config { .. } => exit::REFUSED,
            NodeError::RigGone { .. } => exit::ABORTED,
            _ => exit::FAILURE,
        }
    }

    /// An iceoryx2 failure with context.
    pub fn ipc(what: &'static str, e: impl core::fmt::Debug) -> Self {
        NodeError::Ipc {
            what,
            detail: format!("{e:?}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_refusals_and_failures_have_distinct_exit_codes() {
        let fault = NodeError::Deadline {
            topic: "hil/wheels/telemetry",
            from: Role::Wheels,
            tick: 7,
            deadline_s: 0.5,
        };
        assert_eq!(fault.exit_code(), exit::FAULT);
        let msg = fault.to_string();
        assert!(
            msg.contains("hil/wheels/telemetry") && msg.contains("tick 7"),
            "{msg}"
        );
        let refused = NodeError::Open(ipc_types::OpenError::SchemaMismatch {
            service: "hil/plant/state",
            pattern: "publish-subscribe",
            ours: "hil/v1/a".into(),
            theirs: "hil/v1/b".into(),
        });
        assert_eq!(refused.exit_code(), exit::REFUSED);
        assert_eq!(NodeError::Model("x".into()).exit_code(), exit::FAILURE);
        let codes = [
            exit::OK,
            exit::FAILURE,
            exit::USAGE,
            exit::FAULT,
            exit::REFUSED,
            exit::ABORTED,
            exit::SIGNALLED,
        ];
        for (i, a) in codes.iter().enumerate() {
            for b in &codes[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }
}
