//! What can stop a simulated run, a limit or a step test before it starts.

use softworm_plant::PlantError;

/// Why a run could not take place.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The plant rejected its configuration.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The scenario's own settings are off.
    #[error("scenario: {0}")]
    Scenario(String),
}
