//! A worm run's recording: the topics of [`crate::topics`] filled from one frame at a time,
//! the same for a simulated run, a driven rig and (later) the ROS node.

use crate::msgs::{Bool, Float64, FluidPressure, Header, RosString, Time};
use crate::recorder::{Channel, Recorder};
use crate::rotate::{FileSummary, RotatingRecorder, SinkFactory};
use crate::target::RecordTarget;
use crate::{RecordError, topics};
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// One moment of a run. Slices are per segment, in the order of the names given to
/// [`WormRecorder::new`]; `None` fields are simply not recorded (a live rig has no cavity
/// pressures or positions).
#[derive(Clone, Copy, Debug)]
pub struct WormFrame<'a> {
    /// Stamp (ns since the run's epoch).
    pub time_ns: u64,
    /// Measured pressure per segment (Pa); `None` = no reading (no message).
    pub measured_pa: &'a [Option<f64>],
    /// Set-point per segment as the rig has it (Pa; 0 when vented; NaN, not recorded, while
    /// the rig cannot say).
    pub commanded_pa: &'a [f64],
    /// Cavity pressure per segment (Pa), where known (simulation truth).
    pub cavity_pa: Option<&'a [f64]>,
    /// Path coordinates of the prong tips and the rear end (m), where known.
    pub positions_m: Option<(f64, f64)>,
    /// The gait stage's name (recorded on change).
    pub stage: &'a str,
    /// The prong contact switch (recorded on change), where known.
    pub tip_contact: Option<bool>,
    /// A new geometry-tracker sample per segment, `[axial stretch, radial stretch, twist
    /// rate rad/m]` (see [`topics::GEOMETRY`]); `None` when the tracker has nothing new (or
    /// there is no tracker), a segment's `None` when it is not tracked. Non-finite values
    /// are not recorded.
    pub geometry: Option<&'a [Option<[f64; 3]>]>,
}

struct SegmentChannels {
    name: String,
    measured: Channel<FluidPressure>,
    commanded: Channel<FluidPressure>,
    cavity: Option<Channel<FluidPressure>>,
    geometry: Option<[Channel<Float64>; 3]>,
}

/// Records frames of a worm run (see [`crate::topics`] for the topics) into one MCAP file
/// ([`WormRecorder::new`]) or into any [`RecordTarget`], e.g. a [`RotatingRecorder`]
/// ([`WormRecorder::over`]).
pub struct WormRecorder<R: RecordTarget> {
    rec: R,
    segments: Vec<SegmentChannels>,
    positions: Option<(Channel<Float64>, Channel<Float64>)>,
    stage: Channel<RosString>,
    contact: Channel<Bool>,
    last_stage: Option<String>,
    last_contact: Option<bool>,
    last_time_ns: u64,
}

impl<W: Write + Seek> WormRecorder<Recorder<W>> {
    /// Starts a recording of a worm whose segments have these names on `sink`, with a
    /// metadata record `softworm.run` holding `metadata` (seed, configuration, versions, ...).
    pub fn new(
        sink: W,
        segment_names: &[&str],
        metadata: BTreeMap<String, String>,
    ) -> Result<WormRecorder<Recorder<W>>, RecordError> {
        WormRecorder::over(Recorder::new(sink)?, segment_names, metadata)
    }

    /// Flush at least every `interval_ns` of the times given to
    /// [`WormRecorder::flush_if_due`] (see [`Recorder::flush_if_due`]).
    pub fn with_flush_interval(mut self, interval_ns: Option<u64>) -> WormRecorder<Recorder<W>> {
        self.rec = self.rec.with_flush_interval(interval_ns);
        self
    }

    /// Records the run's report (JSON text) at the last frame's time and closes the file.
    pub fn finish(mut self, report_json: &str) -> Result<W, RecordError> {
        self.write_report(report_json)?;
        self.rec.finish()
    }
}

impl<F: SinkFactory> WormRecorder<RotatingRecorder<F>> {
    /// Records the run's report (JSON text) at the last frame's time and completes the last
    /// file; returns every file's summary.
    pub fn finish(mut self, report_json: &str) -> Result<Vec<FileSummary>, RecordError> {
        self.write_report(report_json)?;
        self.rec.finish()
    }
}

impl<R: RecordTarget> WormRecorder<R> {
    /// Starts recording a worm whose segments have these names into `rec`, with a metadata
    /// record `softworm.run` holding `metadata`.
    pub fn over(
        mut rec: R,
        segment_names: &[&str],
        metadata: BTreeMap<String, String>,
    ) -> Result<WormRecorder<R>, RecordError> {
        let mut meta = metadata;
        meta.insert("segments".into(), segment_names.join(","));
        rec.metadata(topics::RUN_METADATA, meta)?;
        let mut segments = Vec::with_capacity(segment_names.len());
        for name in segment_names {
            segments.push(SegmentChannels {
                name: name.to_string(),
                measured: rec.channel(&topics::segment(name, topics::PRESSURE))?,
                commanded: rec.channel(&topics::segment(name, topics::SETPOINT))?,
                cavity: None,
                geometry: None,
            });
        }
        let stage = rec.channel(topics::GAIT_STAGE)?;
        let contact = rec.channel(topics::TIP_CONTACT)?;
        Ok(WormRecorder {
            rec,
            segments,
            positions: None,
            stage,
            contact,
            last_stage: None,
            last_contact: None,
            last_time_ns: 0,
        })
    }

    /// Records every segment's declared actuator (segment name -> the actuator file's TOML
    /// text) as the metadata record [`topics::ACTUATORS_METADATA`].
    pub fn declare_actuators(
        &mut self,
        actuators: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.rec.metadata(topics::ACTUATORS_METADATA, actuators)
    }

    /// Records one frame.
    pub fn write(&mut self, f: &WormFrame) -> Result<(), RecordError> {
        let t = f.time_ns;
        self.last_time_ns = self.last_time_ns.max(t);
        for (i, seg) in self.segments.iter_mut().enumerate() {
            let msg = |pa: f64| FluidPressure {
                header: Header {
                    stamp: Time::from_nanos(t),
                    frame_id: seg.name.clone(),
                },
                fluid_pressure: pa,
                variance: 0.0,
            };
            if let Some(Some(pa)) = f.measured_pa.get(i)
                && pa.is_finite()
            {
                self.rec.write(seg.measured, t, &msg(*pa))?;
            }
            // NaN: the rig cannot say what it has (the link is down): no message.
            if let Some(pa) = f.commanded_pa.get(i).filter(|p| p.is_finite()) {
                self.rec.write(seg.commanded, t, &msg(*pa))?;
            }
            if let Some(pa) = f.cavity_pa.and_then(|c| c.get(i)) {
                let ch = match seg.cavity {
                    Some(ch) => ch,
                    None => {
                        let ch = self
                            .rec
                            .channel(&topics::sim_segment(&seg.name, topics::CAVITY_PRESSURE))?;
                        seg.cavity = Some(ch);
                        ch
                    }
                };
                self.rec.write(ch, t, &msg(*pa))?;
            }
            if let Some(g) = f.geometry.and_then(|g| g.get(i).copied().flatten()) {
                let chans = match seg.geometry {
                    Some(c) => c,
                    None => {
                        let c = [
                            self.rec
                                .channel(&topics::segment(&seg.name, topics::GEOMETRY[0]))?,
                            self.rec
                                .channel(&topics::segment(&seg.name, topics::GEOMETRY[1]))?,
                            self.rec
                                .channel(&topics::segment(&seg.name, topics::GEOMETRY[2]))?,
                        ];
                        seg.geometry = Some(c);
                        c
                    }
                };
                for (ch, v) in chans.into_iter().zip(g) {
                    if v.is_finite() {
                        self.rec.write(ch, t, &Float64 { data: v })?;
                    }
                }
            }
        }
        if let Some((tip_m, rear_m)) = f.positions_m {
            let (tip, rear) = match self.positions {
                Some(p) => p,
                None => {
                    let p = (
                        self.rec.channel(topics::SIM_TIP_POSITION)?,
                        self.rec.channel(topics::SIM_REAR_POSITION)?,
                    );
                    self.positions = Some(p);
                    p
                }
            };
            self.rec.write(tip, t, &Float64 { data: tip_m })?;
            self.rec.write(rear, t, &Float64 { data: rear_m })?;
        }
        if self.last_stage.as_deref() != Some(f.stage) {
            self.last_stage = Some(f.stage.to_string());
            self.rec.write(
                self.stage,
                t,
                &RosString {
                    data: f.stage.to_string(),
                },
            )?;
        }
        if let Some(c) = f.tip_contact
            && self.last_contact != Some(c)
        {
            self.last_contact = Some(c);
            self.rec.write(self.contact, t, &Bool { data: c })?;
        }
        Ok(())
    }

    /// Flushes if the interval has passed at `now_ns`; returns whether it did.
    pub fn flush_if_due(&mut self, now_ns: u64) -> Result<bool, RecordError> {
        self.rec.flush_if_due(now_ns)
    }

    /// The recorder underneath (for events, attachments, further topics).
    pub fn target(&mut self) -> &mut R {
        &mut self.rec
    }

    fn write_report(&mut self, report_json: &str) -> Result<(), RecordError> {
        let ch = self.rec.channel::<RosString>(topics::RUN_REPORT)?;
        self.rec.write(
            ch,
            self.last_time_ns,
            &RosString {
                data: report_json.to_string(),
            },
        )
    }
}
