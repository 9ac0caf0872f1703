//! Reading recordings back: the scalar series of one or more MCAP files (one run, e.g. a
//! daemon's rotated files in order) and, from them, one segment's calibration samples.
//!
//! Pure: the caller hands in the files' bytes. Every file is read in one pass by the scan
//! of [`crate::recover`], so a file without its footer (a killed run) or with damage gives
//! exactly what `wormctl recover` would keep, and the caller is told so
//! ([`ScalarRecording::recovered`]); chunks are decoded as streams and only the kept
//! topics' values are held, within [`ReadLimits`].

use crate::interfaces::ControllerStep;
use crate::msgs::{Float64, FluidPressure, RosMessage, decode};
use crate::recover::{Visit, check_magic, scan};
use crate::{RecoverReport, topics};
use std::collections::{BTreeMap, HashMap};

/// Why recordings could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// A file is not MCAP at all (or so damaged that nothing of it survives).
    #[error("file {file}: not an MCAP recording: {why}")]
    NotMcap {
        /// Index of the file among those given.
        file: usize,
        /// What was found instead.
        why: String,
    },
    /// A message on a pressure or geometry topic does not decode as its declared type.
    #[error("file {file}: a message on {topic} does not decode: {why}")]
    Decode {
        /// Index of the file.
        file: usize,
        /// The topic.
        topic: String,
        /// The decoder's reason.
        why: String,
    },
    /// Decoding stopped at a cap of [`ReadLimits`].
    #[error(
        "file {file}: more than {limit} {what}, the limit; calibrate a shorter stretch of the run"
    )]
    TooMany {
        /// Index of the file.
        file: usize,
        /// What was counted.
        what: String,
        /// The cap.
        limit: usize,
    },
}

/// What was done to a file that did not read as a whole.
#[derive(Clone, Debug, PartialEq)]
pub struct RecoveredFile {
    /// Index of the file among those given.
    pub file: usize,
    /// The file ended properly (only a damaged middle was skipped).
    pub had_footer: bool,
    /// Messages kept.
    pub messages: u64,
    /// Chunks left out (torn, failing their CRC).
    pub chunks_discarded: u64,
    /// Bytes left out.
    pub bytes_discarded: u64,
}

impl RecoveredFile {
    /// What the scan of file `file` reported, if it did not read as a whole.
    fn of(file: usize, report: &RecoverReport) -> Option<RecoveredFile> {
        let whole =
            report.had_footer && report.bytes_discarded == 0 && report.chunks_discarded == 0;
        (!whole).then_some(RecoveredFile {
            file,
            had_footer: report.had_footer,
            messages: report.messages,
            chunks_discarded: report.chunks_discarded,
            bytes_discarded: report.bytes_discarded,
        })
    }
}

/// The scalar messages of a recording (`sensor_msgs/FluidPressure` and `std_msgs/Float64`
/// topics), with its metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScalarRecording {
    /// Metadata records by name; a name repeated in later files (rotation repeats them) keeps
    /// its first entries.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Per topic, `(log time ns, value)` sorted by time: the pressure of a `FluidPressure`
    /// (Pa), the `data` of a `Float64`.
    pub series: BTreeMap<String, Vec<(u64, f64)>>,
    /// Every topic with a message, with its schema name.
    pub topics: BTreeMap<String, String>,
    /// Files that had to be recovered first.
    pub recovered: Vec<RecoveredFile>,
}

/// Caps on what reading recordings keeps, so memory follows what is decoded and asked
/// for, never the input's word (a small compressed chunk can hold millions of messages).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReadLimits {
    /// The most messages kept on one tracked-geometry topic (each is a tracker frame).
    pub max_frames_per_topic: usize,
    /// The most values kept over all kept topics and files together (each costs 16 bytes,
    /// up to twice that while its series grows).
    pub max_values: usize,
}

impl ReadLimits {
    /// No cap (for callers that bound their input otherwise, such as tests).
    pub const NONE: ReadLimits = ReadLimits {
        max_frames_per_topic: usize::MAX,
        max_values: usize::MAX,
    };
}

/// Reads the files of one run, in the order given, into one [`ScalarRecording`], keeping
/// the series of the topics `keep` accepts (every topic is listed in
/// [`ScalarRecording::topics`] all the same), so memory grows with what is asked for.
pub fn read_scalars(
    files: &[&[u8]],
    keep: &dyn Fn(&str) -> bool,
) -> Result<ScalarRecording, ReadError> {
    read_scalars_limited(files, keep, ReadLimits::NONE)
}

/// [`read_scalars`] within `limits`: decoding stops at the first value past a cap, with
/// [`ReadError::TooMany`]. Each file is read in one pass as [`crate::recover`] reads it
/// (a file without its footer or with damage gets a [`RecoveredFile`]): at most one chunk
/// is decoded at a time and no message is held but the kept values.
pub fn read_scalars_limited(
    files: &[&[u8]],
    keep: &dyn Fn(&str) -> bool,
    limits: ReadLimits,
) -> Result<ScalarRecording, ReadError> {
    let mut out = ScalarRecording::default();
    let mut kept = 0usize;
    for (i, bytes) in files.iter().enumerate() {
        check_magic(bytes).map_err(|e| ReadError::NotMcap {
            file: i,
            why: e.to_string(),
        })?;
        let mut part = ScalarRecording::default();
        let mut v = Scalars {
            file: i,
            keep,
            limits,
            kept: &mut kept,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            out: &mut part,
        };
        let mut report = RecoverReport::default();
        scan(bytes, &mut v, &mut report)?;
        part.recovered.extend(RecoveredFile::of(i, &report));
        out.recovered.append(&mut part.recovered);
        for (name, m) in part.metadata {
            out.metadata.entry(name).or_insert(m);
        }
        for (topic, schema) in part.topics {
            out.topics.entry(topic).or_insert(schema);
        }
        for (topic, mut s) in part.series {
            out.series.entry(topic).or_default().append(&mut s);
        }
    }
    for s in out.series.values_mut() {
        // Stable: equal stamps keep file order.
        s.sort_by_key(|(t, _)| *t);
    }
    Ok(out)
}

/// How a channel's messages are read.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Pressure,
    Float64,
    /// Listed, not decoded.
    Other,
}

/// One file's scalars, collected as the scan hands its records on.
struct Scalars<'a, 'k> {
    file: usize,
    keep: &'k dyn Fn(&str) -> bool,
    limits: ReadLimits,
    kept: &'a mut usize,
    schemas: HashMap<u16, String>,
    /// Topic, schema name, how to read, whether kept.
    channels: HashMap<u16, (String, String, Kind, bool)>,
    out: &'a mut ScalarRecording,
}

impl Visit for Scalars<'_, '_> {
    type Error = ReadError;
    fn schema(&mut self, h: &mcap::records::SchemaHeader, _: &[u8]) -> Result<(), ReadError> {
        self.schemas.insert(h.id, h.name.clone());
        Ok(())
    }
    fn channel(&mut self, c: &mcap::records::Channel) -> Result<(), ReadError> {
        let schema = self.schemas.get(&c.schema_id).map_or("", String::as_str);
        let kind = if schema == FluidPressure::TYPE_NAME {
            Kind::Pressure
        } else if schema == Float64::TYPE_NAME {
            Kind::Float64
        } else {
            Kind::Other
        };
        let keep = kind != Kind::Other && (self.keep)(&c.topic);
        self.channels
            .insert(c.id, (c.topic.clone(), schema.to_string(), kind, keep));
        Ok(())
    }
    fn message(&mut self, h: &mcap::records::MessageHeader, data: &[u8]) -> Result<(), ReadError> {
        let Some((topic, schema, kind, keep)) = self.channels.get(&h.channel_id) else {
            return Ok(());
        };
        if !self.out.topics.contains_key(topic) {
            self.out.topics.insert(topic.clone(), schema.clone());
        }
        if !*keep {
            return Ok(());
        }
        let value = match kind {
            Kind::Pressure => decode::<FluidPressure>(data).map(|p| p.fluid_pressure),
            _ => decode::<Float64>(data).map(|p| p.data),
        }
        .map_err(|e| ReadError::Decode {
            file: self.file,
            topic: topic.clone(),
            why: e.to_string(),
        })?;
        let series = self.out.series.entry(topic.clone()).or_default();
        let geometry = topic
            .rsplit('/')
            .next()
            .is_some_and(|w| topics::GEOMETRY.contains(&w));
        if geometry && series.len() >= self.limits.max_frames_per_topic {
            return Err(ReadError::TooMany {
                file: self.file,
                what: format!("tracker frames on {topic}"),
                limit: self.limits.max_frames_per_topic,
            });
        }
        if *self.kept >= self.limits.max_values {
            return Err(ReadError::TooMany {
                file: self.file,
                what: "values on the kept topics (all files together)".into(),
                limit: self.limits.max_values,
            });
        }
        *self.kept += 1;
        series.push((h.log_time, value));
        Ok(())
    }
    fn attachment(&mut self, _: &mcap::Attachment<'_>) -> Result<(), ReadError> {
        Ok(())
    }
    fn metadata(&mut self, m: &mcap::records::Metadata) -> Result<(), ReadError> {
        if !self.out.metadata.contains_key(&m.name) {
            self.out.metadata.insert(m.name.clone(), m.metadata.clone());
        }
        Ok(())
    }
}

/// One sample of a segment for calibration: at a tracker frame, the set-point in force and
/// the newest measured pressure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackedSample {
    /// The tracker frame's log time (ns since the run's epoch).
    pub time_ns: u64,
    /// The set-point in force (Pa; 0 when vented).
    pub command_pa: f64,
    /// The newest measured pressure no older than [`MAX_PRESSURE_AGE_NS`] (Pa); `None` when
    /// the sensor gave none.
    pub measured_pa: Option<f64>,
    /// `[axial stretch, radial stretch, twist rate rad/m]`; `None` for an output the tracker
    /// did not give in this frame.
    pub geometry: [Option<f64>; 3],
}

/// A measured pressure older than this at a tracker frame is not paired with it (ns): at a
/// board's 1 kHz a reading is never more than a millisecond old, so this means no sensor.
pub const MAX_PRESSURE_AGE_NS: u64 = 100_000_000;

/// Why a segment's samples could not be assembled.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SegmentError {
    /// A topic calibration needs is not in the recording.
    #[error("the recording has no {topic} ({what}); its topics for this segment: {present}")]
    MissingTopic {
        /// The topic looked for.
        topic: String,
        /// What it would have carried.
        what: &'static str,
        /// The segment's topics that are there (or `none`).
        present: String,
    },
    /// Geometry was tracked but never while a set-point was recorded.
    #[error("no tracker frame of {segment} falls after its first set-point")]
    NoOverlap {
        /// The segment's ROS name.
        segment: String,
    },
}

impl ScalarRecording {
    /// The topic namespace: the `namespace` of the run's metadata (the daemon's), else
    /// `/softworm`.
    pub fn namespace(&self) -> String {
        self.metadata
            .get(topics::RUN_METADATA)
            .and_then(|m| m.get("namespace"))
            .map_or(topics::NAMESPACE.to_string(), |n| {
                n.trim_end_matches('/').to_string()
            })
    }

    /// The segments' configured names: those of the declared actuators, else the run's
    /// `segments` entry.
    pub fn segment_names(&self) -> Vec<String> {
        if let Some(a) = self.metadata.get(topics::ACTUATORS_METADATA)
            && !a.is_empty()
        {
            return a.keys().cloned().collect();
        }
        self.metadata
            .get(topics::RUN_METADATA)
            .and_then(|m| m.get("segments"))
            .map(|s| {
                s.split(',')
                    .filter(|n| !n.is_empty())
                    .map(str::to_string)
                    .collect()
            })
            .unwrap_or_default()
    }

    /// The declared actuator's TOML text of a segment (by configured name).
    pub fn declared_actuator(&self, segment: &str) -> Option<&str> {
        self.metadata
            .get(topics::ACTUATORS_METADATA)
            .and_then(|m| m.get(segment))
            .map(String::as_str)
    }

    /// The samples of one segment (by configured name): one per tracker frame (the stamps of
    /// its geometry topics) after its first set-point, with the set-point in force and the
    /// newest measured pressure.
    pub fn segment_samples(&self, segment: &str) -> Result<Vec<TrackedSample>, SegmentError> {
        let base = format!("{}/{}", self.namespace(), topics::component(segment));
        let topic = |what: &str| format!("{base}/{what}");
        let missing = |t: String, what: &'static str| {
            let prefix = format!("{base}/");
            let present: Vec<&str> = self
                .topics
                .keys()
                .filter(|k| k.starts_with(&prefix))
                .map(String::as_str)
                .collect();
            SegmentError::MissingTopic {
                topic: t,
                what,
                present: if present.is_empty() {
                    "none".into()
                } else {
                    present.join(", ")
                },
            }
        };
        let setpoint = self
            .series
            .get(&topic(topics::SETPOINT))
            .ok_or_else(|| missing(topic(topics::SETPOINT), "the commanded pressure"))?;
        let empty = Vec::new();
        let pressure = self.series.get(&topic(topics::PRESSURE)).unwrap_or(&empty);
        let geometry: Vec<&Vec<(u64, f64)>> = topics::GEOMETRY
            .iter()
            .map(|w| self.series.get(&topic(w)).unwrap_or(&empty))
            .collect();
        if geometry.iter().all(|g| g.is_empty()) {
            return Err(missing(
                topic("{axial_stretch,radial_stretch,twist_rad_per_m}"),
                "tracked geometry: a tracker's, or the simulated plant's with `drive --transport sim` or wormd's sim backend",
            ));
        }
        // Tracker frames: the union of the three topics' stamps.
        let mut frames: Vec<u64> = geometry
            .iter()
            .flat_map(|g| g.iter().map(|x| x.0))
            .collect();
        frames.sort_unstable();
        frames.dedup();
        let mut cursors = [0usize; 3];
        let (mut si, mut pi) = (0usize, 0usize);
        let mut out = Vec::with_capacity(frames.len());
        for t in frames {
            while si < setpoint.len() && setpoint[si].0 <= t {
                si += 1;
            }
            while pi < pressure.len() && pressure[pi].0 <= t {
                pi += 1;
            }
            let mut g = [None; 3];
            for k in 0..3 {
                let s = geometry[k];
                while cursors[k] < s.len() && s[cursors[k]].0 < t {
                    cursors[k] += 1;
                }
                if let Some(&(tk, v)) = s.get(cursors[k])
                    && tk == t
                {
                    g[k] = Some(v);
                }
            }
            let Some(&(_, command_pa)) = si.checked_sub(1).and_then(|i| setpoint.get(i)) else {
                continue;
            };
            let measured_pa = pi
                .checked_sub(1)
                .and_then(|i| pressure.get(i))
                .filter(|(tp, _)| t - tp <= MAX_PRESSURE_AGE_NS)
                .map(|p| p.1);
            out.push(TrackedSample {
                time_ns: t,
                command_pa,
                measured_pa,
                geometry: g,
            });
        }
        if out.is_empty() {
            return Err(SegmentError::NoOverlap {
                segment: topics::component(segment),
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{WormFrame, WormRecorder};
    use std::io::Cursor;

    fn recording(with_geometry: bool) -> Vec<u8> {
        let mut rec = WormRecorder::new(
            Cursor::new(Vec::new()),
            &["rear anchor", "twister"],
            BTreeMap::new(),
        )
        .unwrap();
        let mut actuators = BTreeMap::new();
        actuators.insert("rear anchor".to_string(), "# toml".to_string());
        actuators.insert("twister".to_string(), "# other".to_string());
        rec.declare_actuators(actuators).unwrap();
        for k in 0..100u64 {
            let t = 1_000_000_000 + k * 1_000_000;
            let g = [Some([1.0 + k as f64 * 1e-3, 1.1, f64::NAN]), None];
            rec.write(&WormFrame {
                time_ns: t,
                measured_pa: &[Some(k as f64), None],
                commanded_pa: &[10.0 * k as f64, 0.0],
                cavity_pa: None,
                positions_m: None,
                stage: "idle",
                tip_contact: None,
                geometry: (with_geometry && k % 20 == 5).then_some(&g[..]),
            })
            .unwrap();
        }
        rec.finish("{}").unwrap().into_inner()
    }

    #[test]
    fn pairs_each_tracker_frame_with_the_command_and_pressure_in_force() {
        let bytes = recording(true);
        let r = read_scalars(&[&bytes], &|_| true).unwrap();
        assert!(r.recovered.is_empty());
        assert_eq!(r.segment_names(), ["rear anchor", "twister"]);
        assert_eq!(r.declared_actuator("twister"), Some("# other"));
        let s = r.segment_samples("rear anchor").unwrap();
        assert_eq!(s.len(), 5);
        for (j, x) in s.iter().enumerate() {
            let k = (20 * j + 5) as f64;
            assert_eq!(x.command_pa, 10.0 * k);
            assert_eq!(x.measured_pa, Some(k));
            assert_eq!(x.geometry[0], Some(1.0 + k * 1e-3));
            assert_eq!(x.geometry[1], Some(1.1));
            // Not finite: not recorded, so not measured.
            assert_eq!(x.geometry[2], None);
        }
        let e = r.segment_samples("twister").unwrap_err();
        assert!(e.to_string().contains("tracked geometry"), "{e}");
        assert!(e.to_string().contains("/softworm/twister/setpoint"), "{e}");
    }

    #[test]
    fn a_truncated_file_is_recovered_and_said_so() {
        let bytes = recording(true);
        let r = read_scalars(&[&bytes[..bytes.len() - 100]], &|_| true).unwrap();
        assert_eq!(r.recovered.len(), 1);
        assert!(!r.recovered[0].had_footer);
        let e = read_scalars(&[b"not an mcap file at all"], &|_| true).unwrap_err();
        assert!(matches!(e, ReadError::NotMcap { file: 0, .. }), "{e}");
    }

    #[test]
    fn only_the_kept_topics_have_series() {
        let bytes = recording(true);
        let r = read_scalars(&[&bytes], &|t| t.starts_with("/softworm/rear_anchor/")).unwrap();
        assert!(
            r.series
                .keys()
                .all(|t| t.starts_with("/softworm/rear_anchor/"))
        );
        assert!(r.topics.contains_key("/softworm/twister/setpoint"));
        assert_eq!(r.segment_samples("rear anchor").unwrap().len(), 5);
        let none = read_scalars(&[&bytes], &|_| false).unwrap();
        assert!(none.series.is_empty());
        assert_eq!(none.segment_names(), ["rear anchor", "twister"]);
    }

    #[test]
    fn without_geometry_the_missing_topics_are_named() {
        let bytes = recording(false);
        let r = read_scalars(&[&bytes], &|_| true).unwrap();
        let e = r.segment_samples("rear anchor").unwrap_err().to_string();
        assert!(e.contains("/softworm/rear_anchor/pressure"), "{e}");
        assert!(e.contains("axial_stretch"), "{e}");
    }
}

/// A recording's control steps (see [`crate::interfaces::CONTROLLER_STEPS`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ControllerLog {
    /// The topic they were on (the first channel of their type).
    pub topic: Option<String>,
    /// The steps, in the file's order.
    pub steps: Vec<ControllerStep>,
    /// The file did not read as a whole (see [`RecoveredFile`]).
    pub recovered: Option<RecoveredFile>,
}

/// Reads a recording's control steps, the messages of type [`ControllerStep`] on the first
/// channel that has them (at most `max_steps`, else [`ReadError::TooMany`]), in one pass as
/// [`read_scalars`] reads (a chunk at a time).
pub fn read_controller_log(bytes: &[u8], max_steps: usize) -> Result<ControllerLog, ReadError> {
    check_magic(bytes).map_err(|e| ReadError::NotMcap {
        file: 0,
        why: e.to_string(),
    })?;
    let mut v = Steps {
        max_steps,
        schemas: HashMap::new(),
        channels: std::collections::HashSet::new(),
        out: ControllerLog::default(),
    };
    let mut report = RecoverReport::default();
    scan(bytes, &mut v, &mut report)?;
    v.out.recovered = RecoveredFile::of(0, &report);
    Ok(v.out)
}

struct Steps {
    max_steps: usize,
    schemas: HashMap<u16, String>,
    /// Channels on the steps topic with the steps' type.
    channels: std::collections::HashSet<u16>,
    out: ControllerLog,
}

impl Visit for Steps {
    type Error = ReadError;
    fn schema(&mut self, h: &mcap::records::SchemaHeader, _: &[u8]) -> Result<(), ReadError> {
        self.schemas.insert(h.id, h.name.clone());
        Ok(())
    }
    fn channel(&mut self, c: &mcap::records::Channel) -> Result<(), ReadError> {
        let schema = self.schemas.get(&c.schema_id).map_or("", String::as_str);
        if schema == ControllerStep::TYPE_NAME {
            let topic = self.out.topic.get_or_insert_with(|| c.topic.clone());
            if *topic == c.topic {
                self.channels.insert(c.id);
            }
        }
        Ok(())
    }
    fn message(&mut self, h: &mcap::records::MessageHeader, data: &[u8]) -> Result<(), ReadError> {
        if !self.channels.contains(&h.channel_id) {
            return Ok(());
        }
        if self.out.steps.len() >= self.max_steps {
            return Err(ReadError::TooMany {
                file: 0,
                what: format!(
                    "control steps on {}",
                    self.out.topic.as_deref().unwrap_or("?")
                ),
                limit: self.max_steps,
            });
        }
        let step = decode::<ControllerStep>(data).map_err(|e| ReadError::Decode {
            file: 0,
            topic: self.out.topic.clone().unwrap_or_default(),
            why: e.to_string(),
        })?;
        self.out.steps.push(step);
        Ok(())
    }
    fn attachment(&mut self, _: &mcap::Attachment<'_>) -> Result<(), ReadError> {
        Ok(())
    }
    fn metadata(&mut self, _: &mcap::records::Metadata) -> Result<(), ReadError> {
        Ok(())
    }
}
