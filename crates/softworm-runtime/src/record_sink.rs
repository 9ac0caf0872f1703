//! A [`FrameSink`] that records into MCAP through `softworm-record` over any seekable
//! writer the shell opened.

use crate::api::Event;
use crate::control_loop::{Frame, FrameSink};
use softworm_hal::MAX_CHANNELS;
use softworm_record::{LIVE_FLUSH_INTERVAL_NS, Recorder, WormFrame, WormRecorder};
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::sync::{Arc, Mutex};

/// What a sink keeps for `wormctl replay`: the controller's events since the last step
/// (JSON), handed over with the next step's message.
#[derive(Default)]
pub struct ReplaySteps {
    pending: Vec<String>,
    inexact: u64,
}

impl ReplaySteps {
    /// Keeps an event for the next step.
    pub fn event(&mut self, e: &crate::ReplayEvent) {
        match e.to_json() {
            Ok(j) => self.pending.push(j),
            Err(err) => {
                // Recorded all the same: the replay runs and says where it parts.
                if self.inexact == 0 {
                    tracing::warn!("recording for replay: {err}; the replay may differ");
                }
                self.inexact += 1;
                if let Ok(j) = e.to_json_unchecked() {
                    self.pending.push(j);
                }
            }
        }
    }

    /// The step message of `f`, with the events since the last one (`None`: the controller
    /// did not step).
    pub fn message(&mut self, f: &Frame) -> Option<softworm_record::interfaces::ControllerStep> {
        let c = f.control?;
        Some(softworm_record::interfaces::ControllerStep::new(
            c.step,
            f.time_s,
            std::mem::take(&mut self.pending),
            c.sample.as_ref(),
            &c.command,
        ))
    }
}

/// The run report the shell fills in before shutting the runtime down (JSON text); the sink
/// writes it last.
pub type ReportSlot = Arc<Mutex<String>>;

/// Records frames (every sample's measured pressures with the set-points in force, the gait
/// stage, the contact switch, simulation truth where there is one) and closes with the
/// report.
pub struct McapSink<W: Write + Seek + Send> {
    rec: Option<WormRecorder<Recorder<W>>>,
    report: ReportSlot,
    error: Option<String>,
    disk_full: bool,
    written: u64,
    /// The tracker frame recorded last.
    last_geometry_frame: Option<u64>,
    replay: ReplaySteps,
    steps: Option<softworm_record::Channel<softworm_record::interfaces::ControllerStep>>,
}

impl<W: Write + Seek + Send> McapSink<W> {
    /// Starts a recording of a worm with these segment names.
    pub fn new(
        sink: W,
        segment_names: &[String],
        metadata: BTreeMap<String, String>,
        report: ReportSlot,
    ) -> Result<Self, String> {
        let names: Vec<&str> = segment_names.iter().map(String::as_str).collect();
        // Flushed on the wall clock, so a killed run loses at most about a second.
        let rec = WormRecorder::new(sink, &names, metadata)
            .map_err(|e| e.to_string())?
            .with_flush_interval(Some(LIVE_FLUSH_INTERVAL_NS));
        Ok(McapSink {
            rec: Some(rec),
            report,
            error: None,
            disk_full: false,
            written: 0,
            last_geometry_frame: None,
            replay: ReplaySteps::default(),
            steps: None,
        })
    }

    /// Records every segment's declared actuator (segment name -> actuator TOML text), so
    /// the recording describes itself (`softworm_record::topics::ACTUATORS_METADATA`).
    pub fn declare_actuators(
        mut self,
        actuators: BTreeMap<String, String>,
    ) -> Result<Self, String> {
        if let Some(rec) = &mut self.rec {
            rec.declare_actuators(actuators)
                .map_err(|e| e.to_string())?;
        }
        Ok(self)
    }
}

/// The per-segment `[axial, radial, twist]` of `f`'s tracker frame if it is newer than
/// `last_frame` (which it then becomes): what a recorder writes once per tracker frame.
pub fn fresh_geometry(
    f: &Frame,
    last_frame: &mut Option<u64>,
) -> Option<[Option<[f64; 3]>; MAX_CHANNELS]> {
    let g = f.geometry?;
    if *last_frame == Some(g.frame) {
        return None;
    }
    *last_frame = Some(g.frame);
    Some(
        g.segments
            .map(|s| s.map(|s| [s.axial_stretch, s.radial_stretch, s.twist_rad_per_m])),
    )
}

impl<W: Write + Seek + Send> FrameSink for McapSink<W> {
    fn frame(&mut self, f: &Frame) {
        if self.error.is_some() {
            return;
        }
        let Some(rec) = &mut self.rec else { return };
        if let Some(m) = self.replay.message(f) {
            let ch = match self.steps {
                Some(c) => Ok(c),
                None => rec
                    .target()
                    .channel(&softworm_record::interfaces::controller_steps_topic(
                        "/softworm",
                    )),
            };
            match ch.and_then(|c| {
                self.steps = Some(c);
                rec.target().write(c, f.unix_ns, &m)
            }) {
                Ok(()) => {}
                Err(e) => {
                    self.disk_full = e.is_disk_full();
                    self.error = Some(format!("recording stopped: {e}"));
                    return;
                }
            }
        }
        if !f.fresh_sample {
            return;
        }
        let n = f.segments.min(MAX_CHANNELS);
        let cavity = f.truth.map(|t| t.cavity_pa);
        let geometry = fresh_geometry(f, &mut self.last_geometry_frame);
        let wf = WormFrame {
            time_ns: f.unix_ns,
            measured_pa: &f.measured_pa[..n],
            commanded_pa: &f.commanded_pa[..n],
            cavity_pa: cavity.as_ref().map(|c| &c[..n]),
            positions_m: f.truth.map(|t| (t.tip_m, t.rear_m)),
            stage: f.stage,
            tip_contact: Some(f.tip_contact),
            geometry: geometry.as_ref().map(|g| &g[..n]),
        };
        match rec.write(&wf) {
            Ok(()) => self.written += 1,
            Err(e) => {
                self.disk_full = e.is_disk_full();
                self.error = Some(format!(
                    "recording stopped after {} frames: {e}{}",
                    self.written,
                    e.io_error()
                        .map(|io| format!(" ({io})"))
                        .unwrap_or_default()
                ))
            }
        }
    }

    fn event(&mut self, _unix_ns: u64, _e: &Event) {}

    fn control_event(&mut self, e: &crate::ReplayEvent) {
        self.replay.event(e);
    }

    fn tick(&mut self, unix_ns: u64) {
        if self.error.is_some() {
            return;
        }
        if let Some(rec) = &mut self.rec
            && let Err(e) = rec.flush_if_due(unix_ns)
        {
            self.disk_full = e.is_disk_full();
            self.error = Some(format!(
                "recording stopped after {} frames: {e}{}",
                self.written,
                e.io_error()
                    .map(|io| format!(" ({io})"))
                    .unwrap_or_default()
            ));
        }
    }

    fn failure(&self) -> Option<(crate::RecordingState, &str)> {
        let e = self.error.as_deref()?;
        Some((
            if self.disk_full {
                crate::RecordingState::DiskFull
            } else {
                crate::RecordingState::Stopped
            },
            e,
        ))
    }

    fn finish(&mut self) -> Result<(), String> {
        let report = self.report.lock().map(|r| r.clone()).unwrap_or_default();
        if let Some(rec) = self.rec.take() {
            let report = if report.is_empty() {
                "{}".to_string()
            } else {
                report
            };
            let mut w = rec.finish(&report).map_err(|e| e.to_string())?;
            w.flush().map_err(|e| e.to_string())?;
        }
        match self.error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}
