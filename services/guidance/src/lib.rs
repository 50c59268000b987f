//! VTD-NOG guidance for the minimum-time low-thrust LEO→GEO transfer of Pontani & Celani.
//!
//! Offline: the nominal extremal by indirect shooting ([`nominal`], eqs. 3–16), the
//! second-order quantities ([`dynamics`], eqs. 24–28), the classical and modified sweeps
//! ([`sweep`], eqs. 25, 29, 32–34 as reconstructed in docs/vtd-nog.md §§4–5), stored in a
//! versioned, hashed table file ([`tables`]).
#![deny(missing_docs)]

pub mod dynamics;
pub mod flight;
pub mod hermite;
pub mod mission;
pub mod neighboring;
pub mod nominal;
pub mod ode;
pub mod online;
pub mod sweep;
pub mod tables;
