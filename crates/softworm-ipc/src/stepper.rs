//! The one-phase stepper of teleop's `n` key: pure decisions on the state's mode and stage.
//! (The dead-man guard that teleop's heartbeat feeds is the runtime's: `softworm_runtime::Guard`.)

/// What the stepper asks the runtime for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepAction {
    /// Pause the gait (it ran: stepping starts by stopping).
    Pause,
    /// Resume and pause again at the next stage.
    Resume,
    /// Start a crawl goal (no limit) and pause at the next stage.
    StartCrawl,
}

/// Steps the gait one phase at a time: on a step, resume (or start); when the stage name
/// changes, pause.
#[derive(Clone, Debug, Default)]
pub struct Stepper {
    /// The stage the running step started from.
    from: Option<String>,
    /// The runtime has accepted the step's request: from then on a mode other than running
    /// or paused means the gait ended under us (before, it is the state from before the
    /// request, and giving up then loses the step: the gait would run on unpaused).
    applied: bool,
}

impl Stepper {
    /// A step was asked for, with the controller in `mode` at `stage`.
    pub fn step(&mut self, mode: &str, stage: &str) -> StepAction {
        match mode {
            "running" if self.from.is_none() => StepAction::Pause,
            "paused" | "running" => {
                self.from = Some(stage.to_string());
                self.applied = false;
                StepAction::Resume
            }
            _ => {
                self.from = Some(stage.to_string());
                self.applied = false;
                StepAction::StartCrawl
            }
        }
    }

    /// The runtime accepted the step's request.
    pub fn applied(&mut self) {
        self.applied = true;
    }

    /// The step did not start (refused): forget it.
    pub fn cancel(&mut self) {
        self.from = None;
    }

    /// Called with every state: `true` once the stage moved on and the gait should pause.
    pub fn poll(&mut self, mode: &str, stage: &str) -> bool {
        match &self.from {
            Some(f) if mode == "running" && f != stage => {
                self.from = None;
                true
            }
            // The gait ended or was stopped under us: nothing left to pause.
            Some(_) if self.applied && !matches!(mode, "running" | "paused") => {
                self.from = None;
                false
            }
            _ => false,
        }
    }

    /// A step is under way.
    pub fn stepping(&self) -> bool {
        self.from.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_pauses_at_the_next_stage() {
        let mut s = Stepper::default();
        assert_eq!(s.step("idle", "rear anchor on"), StepAction::StartCrawl);
        assert!(!s.poll("running", "rear anchor on"));
        assert!(s.poll("running", "front anchor off"));
        assert!(!s.stepping());
        assert_eq!(s.step("paused", "front anchor off"), StepAction::Resume);
        assert!(!s.poll("paused", "front anchor off"));
        assert!(s.poll("running", "extend"));
        assert_eq!(s.step("running", "extend"), StepAction::Pause);
        assert_eq!(s.step("holding", "rear anchor on"), StepAction::StartCrawl);
        // A state from before the crawl was accepted does not end the step.
        assert!(!s.poll("holding", "rear anchor on"));
        assert!(s.stepping());
        s.applied();
        assert!(!s.poll("stopped", "rear anchor on"));
        assert!(!s.stepping());
    }
}
