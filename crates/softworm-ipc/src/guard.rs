//! The manual-mode heartbeat guard and the one-phase stepper: pure decisions, the caller's
//! clock passed in as seconds.

/// Watches the session that holds pressures by hand: when it falls silent for longer than the
/// timeout, [`Guard::poll`] says "vent now" once.
#[derive(Clone, Debug)]
pub struct Guard {
    timeout_s: f64,
    /// The armed session and when it was last heard of.
    armed: Option<(u64, f64)>,
}

impl Guard {
    /// A guard that vents after `timeout_s` of silence.
    pub fn new(timeout_s: f64) -> Guard {
        Guard {
            timeout_s,
            armed: None,
        }
    }

    /// The session holding pressures, if any.
    pub fn session(&self) -> Option<u64> {
        self.armed.map(|a| a.0)
    }

    /// Any command of a session is a sign of life; a motion command accepted from it arms the
    /// guard (`arms`). Session 0 (scripts' one-shot commands) is never guarded.
    pub fn heard(&mut self, session: u64, arms: bool, now_s: f64) {
        if session == 0 {
            return;
        }
        match &mut self.armed {
            Some((s, t)) if *s == session => *t = now_s,
            // A new session takes over the guard (the old one is no longer the operator).
            _ if arms => self.armed = Some((session, now_s)),
            _ => {}
        }
    }

    /// Everything was vented by someone: nothing left to guard.
    pub fn disarm(&mut self) {
        self.armed = None;
    }

    /// `Some(session)` once, when the armed session has been silent past the timeout.
    pub fn poll(&mut self, now_s: f64) -> Option<u64> {
        match self.armed {
            Some((s, t)) if now_s - t > self.timeout_s => {
                self.armed = None;
                Some(s)
            }
            _ => None,
        }
    }
}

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
    fn silence_past_the_timeout_vents_once() {
        let mut g = Guard::new(0.5);
        g.heard(0, true, 0.0);
        assert_eq!(g.session(), None, "session 0 is never guarded");
        g.heard(7, false, 0.0);
        assert_eq!(g.session(), None, "a heartbeat alone arms nothing");
        g.heard(7, true, 1.0);
        g.heard(7, false, 1.4);
        assert_eq!(g.poll(1.8), None, "0.4 s of silence");
        assert_eq!(g.poll(1.95), Some(7));
        assert_eq!(g.poll(5.0), None, "once");
    }

    #[test]
    fn another_session_does_not_keep_the_first_alive() {
        let mut g = Guard::new(0.5);
        g.heard(1, true, 0.0);
        g.heard(2, false, 0.4);
        assert_eq!(g.poll(0.6), Some(1));
        g.heard(1, true, 1.0);
        g.disarm();
        assert_eq!(g.poll(9.0), None);
    }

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
