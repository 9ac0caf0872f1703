//! [`LimitedRig`]: the one place every command's limits are enforced, around whatever rig the
//! loop drives (the simulated plant, a board's driver), as openrr wraps its hardware.
//!
//! Policies, each once, for every surface and every rig:
//! - a set-point above its channel's limit, or not finite, is never sent: that channel is
//!   vented instead and the violation is reported (the loop faults on it). The controller
//!   refuses such a request with the limit long before; reaching here is a bug, and the
//!   hardware never sees it.
//! - a negative set-point is sent as 0 (the boards have no vacuum source).
//! - a rise faster than the channel's rate limit is slowed to it (falls and vents are
//!   immediate: venting is always allowed).
//! - channels the robot does not use are vented.
//!
//! It also keeps the truth of what is published: [`LimitedRig::applied`] is what the rig says
//! it applies (a board's acknowledged state), never merely what was asked.

use softworm_hal::{
    Command, EmergencyVent, LinkInfo, MAX_CHANNELS, PressureRig, RigError, Sample, SimTruth,
    TrackedGeometry,
};

/// One channel's limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelLimit {
    /// Highest set-point (Pa).
    pub max_pa: f64,
    /// Fastest rise (Pa/s).
    pub max_rate_pa_per_s: f64,
}

/// A command that broke a limit (what was asked, on which rig channel).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Violation {
    /// The rig channel.
    pub channel: usize,
    /// The set-point asked (Pa; may be NaN).
    pub asked_pa: f64,
    /// The channel's limit (Pa).
    pub limit_pa: f64,
}

/// A rig behind the limits.
pub struct LimitedRig {
    inner: Box<dyn PressureRig + Send>,
    limits: [Option<ChannelLimit>; MAX_CHANNELS],
    /// What was last passed to the rig, and when (loop time, s).
    sent: Command,
    sent_at_s: Option<f64>,
    now_s: f64,
}

impl LimitedRig {
    /// Wraps `inner`; `limits[c]` for rig channel `c` (`None`: unused, always vented).
    pub fn new(
        inner: Box<dyn PressureRig + Send>,
        limits: [Option<ChannelLimit>; MAX_CHANNELS],
    ) -> Self {
        LimitedRig {
            inner,
            limits,
            sent: Command::VENT_ALL,
            sent_at_s: None,
            now_s: 0.0,
        }
    }

    /// New limits (the tunables changed a rate).
    pub fn set_limits(&mut self, limits: [Option<ChannelLimit>; MAX_CHANNELS]) {
        self.limits = limits;
    }

    /// The command that goes to the rig for `cmd` at `now_s`, and the first violation.
    pub fn limit(&self, cmd: &Command, now_s: f64) -> (Command, Option<Violation>) {
        let mut out = Command::VENT_ALL;
        let mut violation = None;
        let dt = self
            .sent_at_s
            .map_or(f64::INFINITY, |t| (now_s - t).max(0.0));
        for c in 0..MAX_CHANNELS {
            let Some(l) = self.limits[c] else { continue };
            if cmd.vented(c) {
                continue;
            }
            let asked = cmd.setpoint_pa[c];
            if !asked.is_finite() || asked > l.max_pa {
                violation.get_or_insert(Violation {
                    channel: c,
                    asked_pa: asked,
                    limit_pa: l.max_pa,
                });
                continue;
            }
            let mut sp = asked.max(0.0);
            let before = if self.sent.vented(c) {
                0.0
            } else {
                self.sent.setpoint_pa[c]
            };
            if l.max_rate_pa_per_s.is_finite() && l.max_rate_pa_per_s > 0.0 {
                // A little slack so the controller's own ramp (the same rate) never rounds
                // into the backstop.
                sp = sp.min(before + l.max_rate_pa_per_s * dt * 1.001 + 1.0);
            }
            out.vent_mask &= !(1 << c);
            out.setpoint_pa[c] = sp;
        }
        (out, violation)
    }

    /// Limits and sends `cmd`; the violation (if any) is reported after the safe command went.
    pub fn send_limited(&mut self, cmd: &Command) -> Result<Option<Violation>, RigError> {
        let (out, violation) = self.limit(cmd, self.now_s);
        self.sent = out;
        self.sent_at_s = Some(self.now_s);
        self.inner.send(&out).map(|()| violation)
    }

    /// What was last passed to the rig.
    pub fn sent(&self) -> Command {
        self.sent
    }

    /// What the rig says it applies (a board: acknowledged), `None` when it cannot say.
    pub fn applied(&self) -> Option<Command> {
        self.inner.acknowledged()
    }

    /// The wrapped rig's emergency vent.
    pub fn emergency_vent(&self) -> Option<EmergencyVent> {
        self.inner.emergency_vent()
    }

    /// The loop's clock, for the rig and the rate limits.
    pub fn set_time(&mut self, now_s: f64) {
        self.now_s = now_s;
        self.inner.set_time(now_s);
    }

    /// The newest sample.
    pub fn poll(&mut self) -> Result<Option<Sample>, RigError> {
        self.inner.poll()
    }

    /// Vents everything at once (no limit applies to venting).
    pub fn vent_all(&mut self) -> Result<(), RigError> {
        self.sent = Command::VENT_ALL;
        self.sent_at_s = Some(self.now_s);
        self.inner.send(&Command::VENT_ALL)
    }

    /// The rig's simulation truth.
    pub fn sim_truth(&self) -> Option<SimTruth> {
        self.inner.sim_truth()
    }

    /// The rig's tracker frame.
    pub fn tracked_geometry(&self) -> Option<TrackedGeometry> {
        self.inner.tracked_geometry()
    }

    /// The rig's link.
    pub fn link(&self) -> LinkInfo {
        self.inner.link()
    }
}

/// The decorator as a rig of its own, for any caller: a violation is an
/// `Err(RigError::Rejected)` naming the channel, after the safe command (that channel
/// vented) has gone to the rig.
impl PressureRig for LimitedRig {
    fn channels(&self) -> usize {
        self.inner.channels()
    }

    fn send(&mut self, cmd: &Command) -> Result<(), RigError> {
        match self.send_limited(cmd)? {
            None => Ok(()),
            Some(v) => Err(RigError::Rejected(
                format!(
                    "rig channel {}: set-point {} Pa is not finite or above its limit {} Pa: \
                     vented instead",
                    v.channel, v.asked_pa, v.limit_pa
                )
                .into(),
            )),
        }
    }

    fn poll(&mut self) -> Result<Option<Sample>, RigError> {
        self.inner.poll()
    }

    fn set_time(&mut self, now_s: f64) {
        LimitedRig::set_time(self, now_s);
    }

    fn sim_truth(&self) -> Option<SimTruth> {
        self.inner.sim_truth()
    }

    fn tracked_geometry(&self) -> Option<TrackedGeometry> {
        self.inner.tracked_geometry()
    }

    fn link(&self) -> LinkInfo {
        self.inner.link()
    }

    fn acknowledged(&self) -> Option<Command> {
        self.inner.acknowledged()
    }

    fn emergency_vent(&self) -> Option<EmergencyVent> {
        self.inner.emergency_vent()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Null;
    impl PressureRig for Null {
        fn channels(&self) -> usize {
            2
        }
        fn send(&mut self, _: &Command) -> Result<(), RigError> {
            Ok(())
        }
        fn poll(&mut self) -> Result<Option<Sample>, RigError> {
            Ok(None)
        }
    }

    fn rig() -> LimitedRig {
        let mut l = [None; MAX_CHANNELS];
        l[0] = Some(ChannelLimit {
            max_pa: 100e3,
            max_rate_pa_per_s: 200e3,
        });
        l[1] = Some(ChannelLimit {
            max_pa: 50e3,
            max_rate_pa_per_s: f64::INFINITY,
        });
        LimitedRig::new(Box::new(Null), l)
    }

    fn cmd(a: f64, b: f64) -> Command {
        let mut c = Command::VENT_ALL;
        c.vent_mask = !0b11;
        c.setpoint_pa[0] = a;
        c.setpoint_pa[1] = b;
        c
    }

    #[test]
    fn above_the_limit_or_nan_is_vented_and_reported_never_sent() {
        let mut r = rig();
        r.set_time(0.0);
        let v = r.send_limited(&cmd(10e3, 60e3)).unwrap();
        assert_eq!(
            v,
            Some(Violation {
                channel: 1,
                asked_pa: 60e3,
                limit_pa: 50e3
            })
        );
        assert!(r.sent().vented(1) && !r.sent().vented(0));
        let v = r.send_limited(&cmd(f64::NAN, 10e3)).unwrap();
        assert!(v.is_some_and(|v| v.channel == 0 && v.asked_pa.is_nan()));
        assert!(r.sent().vented(0));
        // As a rig of its own: the violation is a rejection, the safe command went out.
        let e = PressureRig::send(&mut r, &cmd(10e3, 70e3)).unwrap_err();
        assert!(
            matches!(&e, RigError::Rejected(m) if m.contains("channel 1")),
            "{e}"
        );
        assert!(r.sent().vented(1) && !r.sent().vented(0));
        // Unused channels are vented whatever was asked.
        let mut c = cmd(0.0, 0.0);
        c.vent_mask = 0;
        c.setpoint_pa[5] = 1e9;
        r.send_limited(&c).unwrap();
        assert!(r.sent().vented(5));
    }

    #[test]
    fn rises_are_rate_limited_falls_are_not_negative_is_zero() {
        let mut r = rig();
        r.set_time(0.0);
        r.send_limited(&cmd(0.0, -5e3)).unwrap();
        assert_eq!(r.sent().setpoint_pa[1], 0.0);
        r.set_time(0.01);
        r.send_limited(&cmd(90e3, 40e3)).unwrap();
        // 200 kPa/s for 10 ms: about 2 kPa; channel 1 has no rate limit.
        assert!(
            (r.sent().setpoint_pa[0] - 2e3).abs() < 10.0,
            "{:?}",
            r.sent()
        );
        assert_eq!(r.sent().setpoint_pa[1], 40e3);
        r.set_time(0.02);
        r.send_limited(&cmd(0.0, 40e3)).unwrap();
        assert_eq!(r.sent().setpoint_pa[0], 0.0, "falls at once");
    }
}
