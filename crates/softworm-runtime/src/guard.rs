//! The dead-man guard: what a request set in motion is held only while its holder lives.
//!
//! One guard for every surface (ROS, iceoryx2, the CLI): a surface only says who asks
//! ([`Lease`]); the guard decides what that arms and when it expires. Time is wall time (s)
//! passed in: a human's silence is measured on the wall whatever the loop clock's speed.

use crate::api::{Lease, Request};

/// What expired.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Expiry {
    /// The session that held the motion was silent for longer than the session timeout.
    Session {
        /// Its id.
        id: u64,
        /// How long it had been silent (s).
        silent_s: f64,
    },
    /// A one-shot manual set-point was held for the manual hold time.
    ManualHold {
        /// How long it was held (s).
        held_s: f64,
    },
}

/// The guard's state.
#[derive(Clone, Debug)]
pub struct Guard {
    session_timeout_s: f64,
    manual_hold_s: f64,
    /// The session holding motion: (id, last heard).
    session: Option<(u64, f64)>,
    /// A one-shot manual set-point held since.
    manual_since: Option<f64>,
}

/// Whether an accepted request leaves something pressurised that its holder must keep alive.
fn sets_in_motion(r: &Request) -> bool {
    matches!(
        r,
        Request::SetSegmentPressure { .. }
            | Request::Crawl { .. }
            | Request::Insert { .. }
            | Request::Resume
            | Request::Pause
    )
}

impl Guard {
    /// A guard: sessions time out after `session_timeout_s`, one-shot manual set-points after
    /// `manual_hold_s` (0 = held until changed).
    pub fn new(session_timeout_s: f64, manual_hold_s: f64) -> Guard {
        Guard {
            session_timeout_s,
            manual_hold_s,
            session: None,
            manual_since: None,
        }
    }

    /// Any request from `lease` at `now_s`: a heartbeat of the session that holds motion
    /// keeps it alive.
    pub fn heard(&mut self, lease: Lease, now_s: f64) {
        if let (Lease::Session(id), Some((held, t))) = (lease, &mut self.session)
            && *held == id
        {
            *t = now_s;
        }
    }

    /// `request` from `lease` was accepted at `now_s`.
    pub fn accepted(&mut self, lease: Lease, request: &Request, now_s: f64) {
        match request {
            Request::Vent | Request::Stop | Request::ClearFaults => self.disarm(),
            Request::Lifecycle(_) => self.disarm(),
            r if sets_in_motion(r) => match lease {
                Lease::Session(id) if id != 0 => {
                    self.session = Some((id, now_s));
                    self.manual_since = None;
                }
                _ => {
                    if matches!(r, Request::SetSegmentPressure { .. }) {
                        self.manual_since = Some(now_s);
                    }
                }
            },
            _ => {}
        }
    }

    /// Nothing is held any more (everything vented, or the controller stopped on its own).
    pub fn disarm(&mut self) {
        self.session = None;
        self.manual_since = None;
    }

    /// The gait or a goal took over from manual mode: a one-shot hold no longer applies.
    pub fn end_manual(&mut self) {
        self.manual_since = None;
    }

    /// What expired at `now_s`, once (the caller vents).
    pub fn poll(&mut self, now_s: f64) -> Option<Expiry> {
        if let Some((id, t)) = self.session
            && now_s - t > self.session_timeout_s
        {
            self.disarm();
            return Some(Expiry::Session {
                id,
                silent_s: now_s - t,
            });
        }
        if let Some(t) = self.manual_since
            && self.manual_hold_s > 0.0
            && now_s - t > self.manual_hold_s
        {
            self.disarm();
            return Some(Expiry::ManualHold { held_s: now_s - t });
        }
        None
    }

    /// The session holding motion, if any.
    pub fn session(&self) -> Option<u64> {
        self.session.map(|(id, _)| id)
    }

    /// Seconds left of a one-shot manual hold, if one is held (and limited).
    pub fn manual_left_s(&self, now_s: f64) -> Option<f64> {
        match self.manual_since {
            Some(t) if self.manual_hold_s > 0.0 => {
                Some((self.manual_hold_s - (now_s - t)).max(0.0))
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set() -> Request {
        Request::SetSegmentPressure {
            segment: "extender".into(),
            pressure_pa: 10e3,
        }
    }

    #[test]
    fn a_silent_session_expires_once() {
        let mut g = Guard::new(0.5, 60.0);
        g.heard(Lease::Session(7), 0.0);
        assert_eq!(g.session(), None, "a heartbeat alone arms nothing");
        g.accepted(Lease::Session(7), &set(), 1.0);
        g.heard(Lease::Session(7), 1.4);
        assert_eq!(g.poll(1.8), None, "0.4 s of silence");
        assert!(matches!(g.poll(1.95), Some(Expiry::Session { id: 7, .. })));
        assert_eq!(g.poll(5.0), None, "once");
    }

    #[test]
    fn another_session_does_not_keep_the_first_alive() {
        let mut g = Guard::new(0.5, 60.0);
        g.accepted(Lease::Session(1), &Request::Resume, 0.0);
        g.heard(Lease::Session(2), 0.4);
        assert!(matches!(g.poll(0.6), Some(Expiry::Session { id: 1, .. })));
        g.accepted(Lease::Session(1), &set(), 1.0);
        g.accepted(Lease::OneShot, &Request::Vent, 1.1);
        assert_eq!(g.poll(9.0), None, "a vent leaves nothing to guard");
    }

    #[test]
    fn a_one_shot_set_point_is_held_for_the_manual_hold_then_expires() {
        let mut g = Guard::new(0.5, 60.0);
        g.accepted(Lease::OneShot, &set(), 0.0);
        assert_eq!(g.manual_left_s(10.0), Some(50.0));
        assert_eq!(g.poll(59.0), None);
        g.accepted(Lease::OneShot, &set(), 30.0);
        assert_eq!(g.poll(89.0), None, "set again: held 60 s from then");
        assert!(matches!(g.poll(90.5), Some(Expiry::ManualHold { .. })));
        // A crawl from a script is not guarded; 0 means held until changed.
        let mut g = Guard::new(0.5, 0.0);
        g.accepted(
            Lease::OneShot,
            &Request::Crawl {
                distance_m: 0.0,
                cycles: 0,
            },
            0.0,
        );
        g.accepted(Lease::OneShot, &set(), 0.0);
        assert_eq!(g.poll(1e6), None);
    }
}
