//! Replay: a recorded run's inputs (every control step's time, the sample it read, and what
//! was done to the controller between steps: built, asked, given a plan, faulted from
//! outside) fed through a new controller, and its commands compared with the recorded ones,
//! bit for bit.
//!
//! The controller is deterministic: time comes in as an argument, and nothing else is read.
//! So a run on the simulated plant replays exactly; where a command differs, the controller,
//! its setup or the recording changed, and the first differing step says where to look.
//! Pure: the caller reads the recording.

pub use crate::config::Setup;
use crate::fault::Fault;
use crate::gait::{Controller, Request};
use softworm_hal::{Command, MAX_CHANNELS, Sample};

/// What was done to the controller between two steps (every call that changes it but
/// [`Controller::step`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Event {
    /// A new controller, built from this setup, took over ([`Controller::new`]).
    Build(Setup),
    /// [`Controller::request`].
    Request {
        /// The request.
        request: Request,
        /// Its time (s).
        time_s: f64,
    },
    /// [`Controller::try_request`] (refused or not: a replay gives the same answer).
    TryRequest {
        /// The request.
        request: Request,
        /// Its time (s).
        time_s: f64,
    },
    /// [`Controller::adopt_plan`] of a controller built from this setup.
    Adopt(Setup),
    /// [`Controller::fault_from_outside`].
    Fault(Fault),
}

/// Why an event cannot be recorded for replay.
#[derive(Debug, thiserror::Error)]
pub enum EventError {
    /// JSON could not hold it.
    #[error("a controller event does not serialise: {0}")]
    Json(#[from] serde_json::Error),
    /// It does not read back as itself (a value that is not a finite number?).
    #[error(
        "a controller event does not read back from JSON exactly (a value that is not a finite number?)"
    )]
    NotExact,
}

impl Event {
    /// The event as JSON that reads back to exactly this event (checked).
    pub fn to_json(&self) -> Result<String, EventError> {
        let text = serde_json::to_string(self)?;
        let back: Event = serde_json::from_str(&text)?;
        if &back != self {
            return Err(EventError::NotExact);
        }
        Ok(text)
    }

    /// The event as JSON, not checked (for an event [`Event::to_json`] refused: recorded all
    /// the same, the replay says where it parts).
    pub fn to_json_unchecked(&self) -> Result<String, EventError> {
        Ok(serde_json::to_string(self)?)
    }

    /// The inverse of [`Event::to_json`].
    pub fn from_json(text: &str) -> Result<Event, serde_json::Error> {
        serde_json::from_str(text)
    }
}

/// One control step as recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The step's time on the controller's clock (s).
    pub time_s: f64,
    /// What was done to the controller since the previous step, in order.
    pub events: Vec<Event>,
    /// The sample the step read (`None`: none new).
    pub sample: Option<Sample>,
    /// The command the step gave.
    pub command: Command,
}

/// A stretch of consecutive steps in which one channel's replayed command differs from the
/// recorded one. (Steps count every recorded step, replayed or skipped.)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Difference {
    /// The first differing step (from 0).
    pub step: u64,
    /// Its time (s).
    pub time_s: f64,
    /// The last differing step of the stretch.
    pub last_step: u64,
    /// Its time (s).
    pub last_time_s: f64,
    /// Rig channel.
    pub channel: usize,
    /// Recorded set-point at the first step (Pa; `None`: vented).
    pub recorded_pa: Option<f64>,
    /// Replayed set-point at the first step (Pa; `None`: vented).
    pub replayed_pa: Option<f64>,
    /// The largest |recorded - replayed| over the stretch where both set a pressure (Pa;
    /// 0 when every difference was vented against not vented).
    pub largest_gap_pa: f64,
}

/// Most stretches of differences a replay lists ([`Replay::differing_steps`] counts every
/// differing step).
pub const MAX_LISTED: usize = 20;

/// Feeds recorded steps through a controller built as the recording says.
#[derive(Default)]
pub struct Replayer {
    ctl: Option<Controller>,
    channels: usize,
    /// Steps before the first [`Event::Build`] (a recording begun mid-run): not replayed.
    skipped: u64,
    steps: u64,
    differing_steps: u64,
    differences: Vec<Difference>,
    /// Per channel, the listed stretch that the last step extended.
    open: [Option<usize>; MAX_CHANNELS],
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// Steps replayed.
    pub steps: u64,
    /// Steps before the recording's first [`Event::Build`]: nothing to replay them with.
    pub skipped: u64,
    /// Steps with at least one differing channel.
    pub differing_steps: u64,
    /// The first [`MAX_LISTED`] stretches of differences, in the order they began.
    pub differences: Vec<Difference>,
}

impl Replay {
    /// Every command replayed was the same, bit for bit (and at least one was).
    pub fn identical(&self) -> bool {
        self.differing_steps == 0 && self.steps > 0
    }
}

/// A channel's command: its set-point, or `None` when vented (a vented channel's set-point
/// means nothing).
fn channel_command(c: &Command, ch: usize) -> Option<f64> {
    (!c.vented(ch)).then_some(c.setpoint_pa[ch])
}

impl Replayer {
    /// A replayer with no controller yet: the first [`Event::Build`] makes one.
    pub fn new() -> Replayer {
        Replayer::default()
    }

    /// Applies one event.
    fn apply(&mut self, e: &Event) {
        match e {
            Event::Build(setup) => {
                self.open = [None; MAX_CHANNELS];
                self.channels = setup
                    .segments
                    .iter()
                    .map(|s| s.channel.saturating_add(1))
                    .max()
                    .unwrap_or(0)
                    .min(MAX_CHANNELS);
                self.ctl = Some(Controller::new(&setup.segments, setup.gait.clone()));
            }
            Event::Request { request, time_s } => {
                if let Some(c) = &mut self.ctl {
                    c.request(*request, *time_s);
                }
            }
            Event::TryRequest { request, time_s } => {
                if let Some(c) = &mut self.ctl {
                    let _ = c.try_request(*request, *time_s);
                }
            }
            Event::Adopt(setup) => {
                if let Some(c) = &mut self.ctl {
                    let _ = c.adopt_plan(&Controller::new(&setup.segments, setup.gait.clone()));
                }
            }
            Event::Fault(f) => {
                if let Some(c) = &mut self.ctl {
                    c.fault_from_outside(f.clone());
                }
            }
        }
    }

    /// Replays one step: its events, then the step, then the comparison.
    pub fn feed(&mut self, s: &Step) {
        for e in &s.events {
            self.apply(e);
        }
        let Some(ctl) = &mut self.ctl else {
            self.skipped += 1;
            return;
        };
        let cmd = ctl.step(s.time_s, s.sample.as_ref());
        let mut differs = false;
        let step = self.skipped + self.steps;
        for ch in 0..self.channels {
            let (rec, rep) = (channel_command(&s.command, ch), channel_command(&cmd, ch));
            if rec.map(f64::to_bits) == rep.map(f64::to_bits) {
                self.open[ch] = None;
                continue;
            }
            differs = true;
            let gap = match (rec, rep) {
                (Some(a), Some(b)) => (a - b).abs(),
                _ => 0.0,
            };
            match self.open[ch] {
                Some(i) => {
                    let d = &mut self.differences[i];
                    d.last_step = step;
                    d.last_time_s = s.time_s;
                    d.largest_gap_pa = d.largest_gap_pa.max(gap);
                }
                None if self.differences.len() < MAX_LISTED => {
                    self.open[ch] = Some(self.differences.len());
                    self.differences.push(Difference {
                        step,
                        time_s: s.time_s,
                        last_step: step,
                        last_time_s: s.time_s,
                        channel: ch,
                        recorded_pa: rec,
                        replayed_pa: rep,
                        largest_gap_pa: gap,
                    });
                }
                None => {}
            }
        }
        self.differing_steps += u64::from(differs);
        self.steps += 1;
    }

    /// The controller as the replay left it (its mode, stage, outcome), once built.
    pub fn controller(&self) -> Option<&Controller> {
        self.ctl.as_ref()
    }

    /// What the replay found.
    pub fn finish(self) -> Replay {
        Replay {
            steps: self.steps,
            skipped: self.skipped,
            differing_steps: self.differing_steps,
            differences: self.differences,
        }
    }
}
