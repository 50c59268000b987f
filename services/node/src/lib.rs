//! `node`: the process runtime shared by the rig's four lockstep processes (`plant`,
//! `guidance`, `attitude`, `wheels`) and by the `rig` orchestrator, so the four binaries stay
//! thin adapters over their model libraries.
//!
//! | module | what |
//! |---|---|
//! | [`cli`] | the common command line (`--prefix`, `--config`, `--run-id`, `--cpu`, `--start-timeout-s`, `--rig-pid`) |
//! | [`config`] | the role file `roles.toml` the rig writes into the run folder, its hash, its `[run]` section |
//! | [`process`] | a process's iceoryx2 node, heartbeat publisher and run-control subscriber; Start handshake, Stop/Abort, health counters; the rig's liveness (`--rig-pid`) and the parent-death signal of its children |
//! | [`wait`] | a WaitSet over a process's inputs: per-input wake-ups, notifications consumed, signals (SIGTERM/SIGINT) reported |
//! | [`log`] | logging through `tracing` (`--log-level`, `RUST_LOG`), iceoryx2's log forwarded with bursts collapsed into one counted line |
//! | [`hooks`] | test hooks as a wrapper around a role (`--inject-delay-us`, `--inject-nan-at-tick`) |
//! | [`link`] | what the rig and `hil-link` share about a link to a target: endpoints, `link-<role>.json` |
//! | [`lockstep`] | the lockstep rules every role applies identically (when a guidance command is due), time grid, deadlines |
//! | [`realtime`] | the real-time mode: `[realtime]` settings, precise input waits (`ppoll`), loop statistics and `timing-<role>.json` |
//! | [`role`] | the [`Role`] trait: the model-facing contract of a process (inputs, one step per tick, outputs, snapshot, counters) |
//! | [`runtime`] | [`runtime::serve`]: start-up, the lockstep loop, the real-time loop, guidance's when-due loop; heartbeats, run control, faults, the end-of-run rule and the segment check, once |
//! | [`segment`] | segments: the `[segment]` table of the role file (a checkpoint's parts) |
//! | [`sched`] | CPU placement of a process |
//! | [`stale`] | dead iceoryx2 nodes of crashed runs: listing and cleanup |
//! | [`follow`] | a lockstep follower driven by arrivals (a transport with callbacks: the link's target runs attitude in its Zenoh process), on the same rules as the pulling loop |
//! | [`error`] | [`NodeError`] and the process exit codes ([`exit`]) |
//!
//! The lockstep protocol (docs/architecture.md, "Lockstep mode"), tick `k` at `t_k = k·Δt`:
//!
//! ```text
//! plant     publish state(k) ─► wait telemetry(k) ─► integrate [t_k, t_k + dt_k] ─► k+1
//! attitude  wait state(k); if command_due(cmd, t_k): wait command(k); publish torque(k)
//! wheels    wait torque(k); step with dt_k = cmd.step_dt(t_k, Δt); publish telemetry(k)
//! guidance  reads states; at the first state with t_k ≥ t_end of its last command (and at
//!           k = 0) publishes command(k) with header.tick = k
//! ```
//!
//! Attitude blocks at exactly the ticks where guidance publishes (the same rule,
//! [`lockstep::command_due`]), so the chain cannot pass a sampling tick before its command
//! exists: every value crossing the wire is a plain copy and the run is bit-identical to
//! the in-process loop.
#![deny(missing_docs)]

pub mod cli;
pub mod config;
pub mod error;
pub mod follow;
pub mod hooks;
pub mod link;
pub mod lockstep;
pub mod log;
pub mod process;
pub mod realtime;
pub mod role;
pub mod runtime;
pub mod sched;
pub mod segment;
pub mod stale;
pub mod wait;

pub use cli::{NodeArgs, Placement};
pub use config::{RoleFile, RunSection, ROLE_FILE_NAME};
pub use error::{exit, NodeError};
pub use lockstep::{command_due, tick_time_s};
pub use process::{Health, Process, Started, StopReason};
pub use role::{CommandUse, InputUse, Role, RunEnd, Tick};
/// The `timing` crate, re-exported for the role binaries (pacer, monitors, statistics).
pub use timing;
pub use wait::{WaitOutcome, WaitStrategy, Waiter, Wakeable};
