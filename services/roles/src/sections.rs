//! The role file's sections, one schema for the rig (which writes `roles.toml` from the
//! scenario) and the roles (which read their own section). The in-process driver starts
//! from the same [`Sections`], so both modes start from exactly the same values.

use node::{NodeError, RoleFile, RunSection};
use serde::{Deserialize, Serialize};

/// `[plant]`: the resolved plant configuration and initial state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// The scenario's plant configuration (fluctuation period set to the nominal t_f*).
    pub config: plant::PlantConfig,
    /// The initial truth state (LEO plus the scenario's errors).
    pub initial: plant::PlantState,
}

/// `[guidance]`: the scenario's `[mission]`, `[tables]` and `[guidance]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuidanceSection {
    /// Mission parameters.
    pub mission: guidance::mission::MissionParams,
    /// Table options.
    pub tables: guidance::tables::TableOptions,
    /// Online VTD-NOG settings.
    pub online: guidance::online::OnlineConfig,
}

/// `[events]`: the scenario's `[[event]]` entries, read by every role (each applies the
/// actions that are its own; see [`crate::events`]). Absent from the role file: none.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventsSection {
    /// The events, in file order.
    #[serde(default)]
    pub list: Vec<crate::events::EventSpec>,
}

impl EventsSection {
    /// True without events (the role file then has no `[events]`).
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }
}

/// The checked timeline of a role file's `[events]` (none when the section is absent).
pub fn timeline_of(file: &RoleFile) -> Result<crate::events::Timeline, NodeError> {
    let sec: EventsSection = if file.has_section("events") {
        file.section("events")?
    } else {
        EventsSection::default()
    };
    crate::events::Timeline::new(&sec.list).map_err(|e| NodeError::Model(e.to_string()))
}

/// Every role's section of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct Sections {
    /// `[run]`.
    pub run: RunSection,
    /// `[plant]`.
    pub plant: PlantSection,
    /// `[guidance]`.
    pub guidance: GuidanceSection,
    /// `[attitude]`.
    pub attitude: attitude::AttitudeConfig,
    /// `[wheels]`.
    pub wheels: wheels::WheelsConfig,
    /// `[events]`.
    pub events: EventsSection,
}

impl Sections {
    /// The sections of a role file.
    pub fn of(file: &RoleFile) -> Result<Self, NodeError> {
        Ok(Self {
            run: file.run()?,
            plant: file.section("plant")?,
            guidance: file.section("guidance")?,
            attitude: file.section("attitude")?,
            wheels: file.section("wheels")?,
            events: if file.has_section("events") {
                file.section("events")?
            } else {
                EventsSection::default()
            },
        })
    }
}
