//! `hil-link`: a role on another host over Zenoh (issue 14, milestone A). The only crate of
//! the workspace that depends on `zenoh`; `rig` starts its binary as a process.
//!
//! | module | what |
//! |---|---|
//! | [`codec`] | payloads as their raw `ipc-types` layout; size and validation checks |
//! | [`keys`] | the Zenoh keys (`hil/v1/<schema hash>/<topic>`), the topics of each role, the session payload |
//! | [`zsession`] | the Zenoh session: endpoints, lease, query |
//! | [`forward`] | iceoryx2 → Zenoh ([`forward::Out`]) and Zenoh → iceoryx2 ([`forward::In`]), latency histograms |
//! | [`bridge`] | the rig side: `hil-link bridge`, in place of the role in the rig's prefix |
//! | [`serve`] | the target side: `hil-link serve`, the role behind the link in a prefix of its own |
//! | [`embedded`] | the target side with the role inside `hil-link serve`'s Zenoh process (attitude, lockstep) |
//! | [`ping`] | `hil-link ping`: a plain Zenoh round trip, the yardstick |
//! | [`tunnel`] | `hil-link tunnel-ping`: the same round trip through iceoryx2's own link tunnel |
#![deny(missing_docs)]

pub mod bridge;
pub mod codec;
pub mod embedded;
pub mod forward;
pub mod keys;
pub mod ping;
pub mod serve;
pub mod tunnel;
pub mod zsession;

pub use node::link::free_port;

/// A side's failure: its exit code and the one line that says why.
pub(crate) type Fail = (u8, String);

/// Maps an error to a [`Fail`] with exit code `code`.
pub(crate) fn fail<E: std::fmt::Display>(code: u8) -> impl Fn(E) -> Fail {
    move |e| (code, e.to_string())
}

/// The exit code of a side's run: `Ok`'s, or a failure's after its line is logged as
/// `<who>: <role>: <line>`.
pub(crate) fn exit_code(r: Result<u8, Fail>, who: &str, role: ipc_types::Role) -> u8 {
    match r {
        Ok(code) => code,
        Err((code, line)) => {
            tracing::error!("{who}: {}: {line}", role.slug());
            code
        }
    }
}
