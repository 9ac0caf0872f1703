//! What can stop a simulated run, a limit or a step test before it starts.

use softworm_config::sim_rig::StepTestError;
use softworm_plant::PlantError;
use softworm_plant::bench::BenchError;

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

impl From<BenchError> for SimError {
    fn from(e: BenchError) -> Self {
        match e {
            BenchError::Plant(p) => Self::Plant(p),
            BenchError::Transition(s) => Self::Scenario(s),
        }
    }
}

impl From<StepTestError> for SimError {
    fn from(e: StepTestError) -> Self {
        match e {
            StepTestError::Plan(s) => Self::Scenario(s),
            StepTestError::Bench(b) => b.into(),
        }
    }
}
