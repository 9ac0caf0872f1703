//! The one-phase stepper of teleop's `n` key: pure decisions on the state's mode and stage.
//! (The dead-man guard that teleop's heartbeat feeds is the runtime's: `softworm_runtime::Guard`.)

use softworm_runtime::{Mode, Stage};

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
/// changes, pause (by name: the candidates of one search step share theirs).
#[derive(Clone, Debug, Default)]
pub struct Stepper {
    /// The name of the stage the running step started from.
    from: Option<&'static str>,
    /// The runtime has accepted the step's request: from then on a mode other than running
    /// or paused means the gait ended under us (before, it is the state from before the
    /// request, and giving up then loses the step: the gait would run on unpaused).
    applied: bool,
}

impl Stepper {
    /// A step was asked for, with the controller in `mode` at `stage`.
    pub fn step(&mut self, mode: Mode, stage: Stage) -> StepAction {
        match mode {
            Mode::Running if self.from.is_none() => StepAction::Pause,
            Mode::Paused | Mode::Running => {
                self.from = Some(stage.name());
                self.applied = false;
                StepAction::Resume
            }
            _ => {
                self.from = Some(stage.name());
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
    pub fn poll(&mut self, mode: Mode, stage: Stage) -> bool {
        match self.from {
            Some(f) if mode == Mode::Running && f != stage.name() => {
                self.from = None;
                true
            }
            // The gait ended or was stopped under us: nothing left to pause.
            Some(_) if self.applied && !matches!(mode, Mode::Running | Mode::Paused) => {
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
        use Mode::*;
        let (on, off, extend) = (Stage::Crawl(0), Stage::Crawl(1), Stage::Crawl(2));
        let mut s = Stepper::default();
        assert_eq!(s.step(Idle, on), StepAction::StartCrawl);
        assert!(!s.poll(Running, on));
        assert!(s.poll(Running, off));
        assert!(!s.stepping());
        assert_eq!(s.step(Paused, off), StepAction::Resume);
        assert!(!s.poll(Paused, off));
        assert!(s.poll(Running, extend));
        assert_eq!(s.step(Running, extend), StepAction::Pause);
        assert_eq!(s.step(Holding, on), StepAction::StartCrawl);
        // A state from before the crawl was accepted does not end the step.
        assert!(!s.poll(Holding, on));
        assert!(s.stepping());
        s.applied();
        assert!(!s.poll(Stopped, on));
        assert!(!s.stepping());
        // The search's candidates share a name: twist 3 -> twist 4 is no new stage.
        assert_eq!(s.step(Paused, Stage::Twist(3)), StepAction::Resume);
        assert!(!s.poll(Running, Stage::Twist(4)));
        assert!(s.poll(Running, Stage::Push(4)));
    }
}
