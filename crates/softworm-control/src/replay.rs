//! Replay: a recorded run's inputs (every control step's time, the sample it read and the
//! operator requests it took) fed through a new controller built from the recorded setup,
//! and its commands compared with the recorded ones, bit for bit.
//!
//! The controller is deterministic: time comes in as an argument, and nothing else is read.
//! So a run on the simulated plant replays exactly; where a command differs, the controller,
//! its setup or the recording changed, and the first differing step says where to look.
//! Pure: the caller reads the recording.

use crate::config::{GaitConfig, SegmentSpec};
use crate::gait::{Controller, Request};
use softworm_hal::{Command, MAX_CHANNELS, Sample};

/// What a controller is built from: [`Controller::new`]'s arguments, as the run used them
/// (the timed gait's supply-line constants included, measured or given).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Setup {
    /// The segments, rear to front.
    pub segments: Vec<SegmentSpec>,
    /// The gait's configuration.
    pub gait: GaitConfig,
}

/// One control step as recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The step's time on the controller's clock (s).
    pub time_s: f64,
    /// Operator requests taken since the previous step, each with the time it was given.
    pub requests: Vec<(Request, f64)>,
    /// The sample the step read (`None`: none new).
    pub sample: Option<Sample>,
    /// The command the step gave.
    pub command: Command,
}

/// One channel of one step whose replayed command differs from the recorded one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Difference {
    /// Step index (from 0).
    pub step: u64,
    /// The step's time (s).
    pub time_s: f64,
    /// Rig channel.
    pub channel: usize,
    /// Recorded set-point (Pa; `None`: vented).
    pub recorded_pa: Option<f64>,
    /// Replayed set-point (Pa; `None`: vented).
    pub replayed_pa: Option<f64>,
}

/// Most differences a replay lists one by one ([`Replay::differing_steps`] counts them all).
pub const MAX_LISTED: usize = 20;

/// Feeds recorded steps through a controller built from the recorded setup.
pub struct Replayer {
    ctl: Controller,
    channels: usize,
    steps: u64,
    differing_steps: u64,
    differences: Vec<Difference>,
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// Steps replayed.
    pub steps: u64,
    /// Steps with at least one differing channel.
    pub differing_steps: u64,
    /// The first [`MAX_LISTED`] differences, in order.
    pub differences: Vec<Difference>,
}

impl Replay {
    /// Every command was the same, bit for bit.
    pub fn identical(&self) -> bool {
        self.differing_steps == 0
    }
}

/// A channel's command: its set-point, or `None` when vented (a vented channel's set-point
/// means nothing).
fn channel_command(c: &Command, ch: usize) -> Option<f64> {
    (!c.vented(ch)).then_some(c.setpoint_pa[ch])
}

impl Replayer {
    /// A fresh controller from the setup.
    pub fn new(setup: &Setup) -> Replayer {
        let channels = setup
            .segments
            .iter()
            .map(|s| s.channel + 1)
            .max()
            .unwrap_or(0)
            .min(MAX_CHANNELS);
        Replayer {
            ctl: Controller::new(&setup.segments, setup.gait.clone()),
            channels,
            steps: 0,
            differing_steps: 0,
            differences: Vec::new(),
        }
    }

    /// Replays one step: its requests, then the step, then the comparison.
    pub fn feed(&mut self, s: &Step) {
        for (r, t) in &s.requests {
            self.ctl.request(*r, *t);
        }
        let cmd = self.ctl.step(s.time_s, s.sample.as_ref());
        let mut differs = false;
        for ch in 0..self.channels {
            let (rec, rep) = (channel_command(&s.command, ch), channel_command(&cmd, ch));
            if rec.map(f64::to_bits) != rep.map(f64::to_bits) {
                differs = true;
                if self.differences.len() < MAX_LISTED {
                    self.differences.push(Difference {
                        step: self.steps,
                        time_s: s.time_s,
                        channel: ch,
                        recorded_pa: rec,
                        replayed_pa: rep,
                    });
                }
            }
        }
        self.differing_steps += u64::from(differs);
        self.steps += 1;
    }

    /// The controller as the replay left it (its mode, stage, outcome).
    pub fn controller(&self) -> &Controller {
        &self.ctl
    }

    /// What the replay found.
    pub fn finish(self) -> Replay {
        Replay {
            steps: self.steps,
            differing_steps: self.differing_steps,
            differences: self.differences,
        }
    }
}
