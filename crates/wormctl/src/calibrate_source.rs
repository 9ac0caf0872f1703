//! The one loader of `wormctl calibrate`: a rig-data folder (docs/formats.md section 2), an
//! MCAP recording (`wormctl drive --mcap`), or a folder of a daemon's rotated `.mcap` files,
//! all made into the same declared actuator and `RigSample`s, so the analysis does not care
//! where the data came from.
//!
//! Owns: finding the files, caps on what is read, that a folder's files are one recording,
//! choosing the segment, turning a recording's samples into `RigSample`s and holding them to
//! the rig-data rules (naming a bad value by the recording's coordinates), pressures the
//! model can mean something at. Must not touch: the analysis, the formats
//! (`softworm-formats`) and how recordings are decoded (`softworm_record::read`).

use crate::error::bad_input;
use crate::model_cmd::MAX_MODEL_KPA;
use crate::output::{MAX_SAMPLES_BYTES, MAX_TEXT_INPUT_BYTES, read_input};
use anyhow::Result;
use softworm_formats::limits::short_num;
use softworm_formats::{
    ParsedActuator, RigSample, SampleError, check_sample, parse_actuator, parse_rig_data,
};
use softworm_record::read::{
    ReadLimits, ScalarRecording, TrackedSample, read_scalars, read_scalars_limited,
};
use softworm_record::topics;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The most bytes of MCAP read for one calibration (all files together).
pub const MAX_RECORDING_BYTES: u64 = 1 << 30;
/// The most samples taken from a recording (as for `samples.csv`); decoding stops at the
/// first tracker frame past it on any geometry topic.
pub const MAX_RECORDING_SAMPLES: usize = softworm_formats::limits::MAX_RIG_SAMPLES;
/// The most values kept from a recording (the chosen segment's set-point, pressure and
/// geometry topics together, 16 bytes each): room for a set-point and a pressure at 5 times
/// the tracker's rate at the sample limit, and a bound of 256 MiB however small the file's
/// chunks compress.
pub const MAX_RECORDING_VALUES: usize = 16 * MAX_RECORDING_SAMPLES;
/// The caps [`load`] reads recordings with.
const RECORDING_LIMITS: ReadLimits = ReadLimits {
    max_frames_per_topic: MAX_RECORDING_SAMPLES,
    max_values: MAX_RECORDING_VALUES,
};

/// What the data came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SourceKind {
    /// A rig-data folder.
    RigData,
    /// One MCAP file.
    Recording,
    /// A folder of MCAP files (a daemon's rotated recording), in name order.
    Recordings(usize),
}

/// Calibration input, wherever it came from.
#[derive(Debug)]
pub struct Source {
    /// What it is.
    pub kind: SourceKind,
    /// The declared actuator (or `--actuator`'s).
    pub actuator: ParsedActuator,
    /// Where the declared actuator came from, for messages.
    pub actuator_origin: String,
    /// The samples, time increasing.
    pub samples: Vec<RigSample>,
    /// Extra columns of a rig-data `samples.csv` (not read).
    pub extra_columns: Vec<String>,
    /// The segment taken from a recording (configured name).
    pub segment: Option<String>,
    /// Things the user should know (a recovered file).
    pub notes: Vec<String>,
}

/// The files `load` would read from `source` (for checking outputs before any work);
/// missing ones are simply not listed.
pub fn input_files(source: &Path, actuator: Option<&Path>) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = actuator.map(Path::to_path_buf).into_iter().collect();
    if source.is_dir() {
        out.push(source.join("actuator.toml"));
        out.push(source.join("samples.csv"));
        out.extend(mcap_files(source).unwrap_or_default());
    } else {
        out.push(source.to_path_buf());
    }
    out
}

fn mcap_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir)
        .map_err(|e| bad_input(format!("cannot read the folder {}: {e}", dir.display())))?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().is_some_and(|x| x == "mcap")
                // A hidden temporary file of an output being written.
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    // The daemon numbers its files `...-000.mcap`, `...-001.mcap`: name order is time order.
    files.sort();
    Ok(files)
}

/// Reads `source`: a rig-data folder, an `.mcap` file or a folder of `.mcap` files.
/// `segment` picks the segment of a recording (needed when it has several); `actuator`
/// replaces the declared actuator.
pub fn load(source: &Path, segment: Option<&str>, actuator: Option<&Path>) -> Result<Source> {
    let meta = std::fs::metadata(source)
        .map_err(|e| bad_input(format!("cannot read {}: {e}", source.display())))?;
    let override_actuator = match actuator {
        Some(p) => {
            let text = read_input(p, MAX_TEXT_INPUT_BYTES, "--actuator")?;
            let parsed = parse_actuator(&text)
                .map_err(|e| bad_input(format!("--actuator {}: {e}", p.display())))?;
            Some((parsed, p.display().to_string()))
        }
        None => None,
    };
    if meta.is_dir() && source.join("samples.csv").exists() {
        if segment.is_some() {
            return Err(bad_input(format!(
                "--segment is for recordings; {} is a rig-data folder of one actuator",
                source.display()
            )));
        }
        return load_rig_data(source, override_actuator);
    }
    let (files, kind) = if meta.is_dir() {
        let files = mcap_files(source)?;
        if files.is_empty() {
            return Err(bad_input(format!(
                "{}: neither a rig-data folder (actuator.toml and samples.csv) nor a folder of .mcap recordings",
                source.display()
            )));
        }
        let n = files.len();
        (files, SourceKind::Recordings(n))
    } else {
        (vec![source.to_path_buf()], SourceKind::Recording)
    };
    let mut bytes = Vec::with_capacity(files.len());
    let mut total = 0u64;
    for f in &files {
        let b = read_capped(f, MAX_RECORDING_BYTES - total)?;
        total += b.len() as u64;
        bytes.push(b);
    }
    let slices: Vec<&[u8]> = bytes.iter().map(Vec::as_slice).collect();
    if files.len() > 1 {
        check_one_run(&files, &slices, source)?;
    }
    let read = |keep: &dyn Fn(&str) -> bool| {
        read_scalars_limited(&slices, keep, RECORDING_LIMITS)
            .map_err(|e| read_error(e, &files, source))
    };
    // Only the chosen segment's series are kept (memory grows with one segment, not the
    // whole recording); without --segment, a first pass reads only the metadata and names.
    let wanted = match segment {
        Some(s) => s.to_string(),
        None => choose_segment(&read(&|_| false)?, None, source)?,
    };
    // `/<namespace>/<segment>/<what>`: the segment is the second-to-last component (the
    // configured and the ROS name give the same component).
    let component = topics::component(&wanted);
    let rec = read(&|t: &str| t.rsplit('/').nth(1) == Some(component.as_str()))?;
    let mut notes = Vec::new();
    for r in &rec.recovered {
        notes.push(format!(
            "{}: {} (read as `wormctl recover` would: {} messages kept, {} chunks and {} bytes left out)",
            files[r.file].display(),
            if r.had_footer {
                "damaged"
            } else {
                "unfinished, no footer"
            },
            r.messages,
            r.chunks_discarded,
            r.bytes_discarded
        ));
    }
    let name = choose_segment(&rec, Some(&wanted), source)?;
    let (actuator, actuator_origin) = match override_actuator {
        Some(a) => a,
        None => {
            let text = rec.declared_actuator(&name).ok_or_else(|| {
                bad_input(format!(
                    "{}: the recording declares no actuator for segment {name:?} (no `{}` metadata record): give --actuator FILE",
                    source.display(),
                    topics::ACTUATORS_METADATA
                ))
            })?;
            let parsed = parse_actuator(text).map_err(|e| {
                bad_input(format!(
                    "{}: the declared actuator of {name:?}: {e}",
                    source.display()
                ))
            })?;
            (
                parsed,
                format!("{} (declared for {name:?})", source.display()),
            )
        }
    };
    let tracked = rec
        .segment_samples(&name)
        .map_err(|e| bad_input(format!("{}: segment {name:?}: {e}", source.display())))?;
    if tracked.len() > MAX_RECORDING_SAMPLES {
        return Err(bad_input(format!(
            "{}: {} tracker frames of {name:?}, more than the limit of {MAX_RECORDING_SAMPLES} samples",
            source.display(),
            tracked.len()
        )));
    }
    let t0 = tracked.first().map_or(0, |s| s.time_ns);
    let samples: Vec<RigSample> = tracked
        .iter()
        .map(|s| RigSample {
            // Relative first, so Unix-time stamps keep their nanoseconds in an f64.
            time_s: (s.time_ns - t0) as f64 * 1e-9,
            pressure_cmd_pa: s.command_pa,
            pressure_pa: s.measured_pa,
            axial_stretch: s.geometry[0],
            radial_stretch: s.geometry[1],
            twist_rad_per_m: s.geometry[2],
        })
        .collect();
    // The rules a rig-data folder is held to, before anything uses the samples, named by
    // the recording's own coordinates (the user never saw a samples.csv).
    let base = format!("{}/{}", rec.namespace(), topics::component(&name));
    check_values(&samples, &|i, column| {
        recording_place(&files, &slices, &rec, &base, &tracked, i, column)
    })?;
    Ok(Source {
        kind,
        actuator,
        actuator_origin,
        samples,
        extra_columns: Vec::new(),
        segment: Some(name),
        notes,
    })
}

fn load_rig_data(
    dir: &Path,
    override_actuator: Option<(ParsedActuator, String)>,
) -> Result<Source> {
    let actuator_path = dir.join("actuator.toml");
    let samples_path = dir.join("samples.csv");
    // The folder's actuator is read (and must be valid) even when replaced, so a broken
    // folder is not silently half-used.
    let toml = read_input(&actuator_path, MAX_TEXT_INPUT_BYTES, "")?;
    let csv = read_input(&samples_path, MAX_SAMPLES_BYTES, "")?;
    let data =
        parse_rig_data(&toml, &csv).map_err(|e| bad_input(format!("{}: {e}", dir.display())))?;
    // The folder reader applied the rig-data rules already; this adds the pressure bound.
    check_values(&data.samples, &|i, column| {
        format!(
            "{}: samples.csv line {}, column {column}",
            dir.display(),
            sample_lines(&csv).get(i).copied().unwrap_or(i + 2)
        )
    })?;
    let (actuator, actuator_origin) = match override_actuator {
        Some(a) => a,
        None => (data.actuator, actuator_path.display().to_string()),
    };
    Ok(Source {
        kind: SourceKind::RigData,
        actuator,
        actuator_origin,
        samples: data.samples,
        extra_columns: data.extra_columns,
        segment: None,
        notes: Vec::new(),
    })
}

/// The line number (from 1) of each sample row of `samples.csv`, as its reader counts
/// them (blank lines are skipped).
fn sample_lines(csv: &str) -> Vec<usize> {
    csv.lines()
        .enumerate()
        .skip(1)
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, _)| i + 1)
        .collect()
}

/// Checks every sample before the analysis: the rig-data rules (`check_sample`, what the
/// folder reader applies to each row) and pressures the model can mean something at.
/// `place(i, column)` names where sample `i`'s value came from.
fn check_values(
    samples: &[RigSample],
    place: &dyn Fn(usize, &'static str) -> String,
) -> Result<()> {
    let mut previous = None;
    for (i, s) in samples.iter().enumerate() {
        check_sample(s, previous)
            .map_err(|e| bad_input(format!("{}: {}", place(i, e.column()), problem(&e))))?;
        previous = Some(s.time_s);
        for (column, v) in [
            ("pressure_cmd_kpa", Some(s.pressure_cmd_pa)),
            ("pressure_kpa", s.pressure_pa),
        ] {
            // Orders of magnitude past any actuator's burst pressure: a unit or channel
            // mix-up, and the analysis's squares would overflow.
            if let Some(pa) = v
                && pa.abs() > MAX_MODEL_KPA * 1e3
            {
                return Err(bad_input(format!(
                    "{}: {} kPa is beyond what the model is meant for (at most {MAX_MODEL_KPA} kPa either way; elastomer actuators burst at hundreds): fix the value (a unit or channel mix-up?)",
                    place(i, column),
                    short_num(pa / 1e3)
                )));
            }
        }
    }
    Ok(())
}

/// A sample's problem in the file's units (kPa for pressures).
fn problem(e: &SampleError) -> String {
    match e {
        SampleError::NotFinite { value, .. } => format!("not a finite number ({value})"),
        e => e.to_string(),
    }
}

/// Where sample `i`'s `column` came from in a recording: the file, the topic, the message's
/// place among that topic's messages in the file and its log time.
fn recording_place(
    files: &[PathBuf],
    slices: &[&[u8]],
    rec: &ScalarRecording,
    base: &str,
    tracked: &[TrackedSample],
    i: usize,
    column: &'static str,
) -> String {
    let frame = tracked.get(i).map_or(0, |s| s.time_ns);
    let what = match column {
        "pressure_cmd_kpa" => topics::SETPOINT,
        "pressure_kpa" => topics::PRESSURE,
        "radial_stretch" => topics::GEOMETRY[1],
        "twist_rad_per_m" => topics::GEOMETRY[2],
        _ => topics::GEOMETRY[0],
    };
    let topic = format!("{base}/{what}");
    // The pressures in force are the newest message at or before the tracker frame.
    let series = rec.series.get(&topic).map_or(&[][..], Vec::as_slice);
    let log_ns = match series.partition_point(|(t, _)| *t <= frame) {
        0 => frame,
        n => series[n - 1].0,
    };
    let t0 = tracked.first().map_or(0, |s| s.time_ns);
    let when = format!(
        "log time {log_ns} ns, {:.3} s after the first tracker frame",
        log_ns.saturating_sub(t0) as f64 * 1e-9
    );
    // Only on this error path: each file read again for that one topic, to say which
    // file and which of its messages.
    for (f, bytes) in slices.iter().enumerate() {
        let Ok(one) = read_scalars(&[bytes], &|t: &str| t == topic) else {
            continue;
        };
        if let Some(s) = one.series.get(&topic)
            && let Some(k) = s.iter().position(|(t, _)| *t == log_ns)
        {
            return format!(
                "{}: {topic}, message {} of {} in the file ({when})",
                files[f].display(),
                k + 1,
                s.len()
            );
        }
    }
    format!("{topic} ({when})")
}

/// Refuses a folder whose files are not one recording (a daemon's rotated files: one
/// `softworm.run` and `softworm.actuators`, rotation indices following on in name order),
/// listing the recordings found: merged, their samples would be analysed as one run.
fn check_one_run(files: &[PathBuf], slices: &[&[u8]], source: &Path) -> Result<()> {
    type Record = Option<BTreeMap<String, String>>;
    struct Identity {
        rotation: Option<String>,
        run: Record,
        actuators: Record,
    }
    let mut ids = Vec::with_capacity(files.len());
    for (i, bytes) in slices.iter().enumerate() {
        let r =
            read_scalars(&[bytes], &|_| false).map_err(|e| read_error(e, &files[i..], source))?;
        let get = |name: &str| r.metadata.get(name).cloned();
        ids.push(Identity {
            rotation: get(softworm_record::ROTATION_METADATA)
                .and_then(|m| m.get("file_index").cloned()),
            run: get(topics::RUN_METADATA),
            actuators: get(topics::ACTUATORS_METADATA),
        });
    }
    let mut groups: Vec<(Vec<usize>, Option<&str>)> = vec![(vec![0], None)];
    let mut last = 0;
    for i in 1..files.len() {
        let (a, b) = (&ids[last], &ids[i]);
        if b.rotation.is_none() && b.run.is_none() && b.actuators.is_none() {
            // Nothing of the file's start survived: nothing to tell it by; read with the rest.
            if let Some(g) = groups.last_mut() {
                g.0.push(i);
            }
            continue;
        }
        let follows = match (&a.rotation, &b.rotation) {
            (Some(x), Some(y)) => x.parse::<u64>().ok().map(|x| x + 1) == y.parse().ok(),
            _ => false,
        };
        let why = if a.run != b.run {
            Some("another run: its `softworm.run` record differs")
        } else if a.actuators != b.actuators {
            Some("other actuators: its `softworm.actuators` record differs")
        } else if a.rotation.is_none() || b.rotation.is_none() {
            Some("not a rotated file of the one before: no `softworm.rotation` record")
        } else if !follows {
            Some("another recording: its `softworm.rotation` index does not follow on")
        } else {
            None
        };
        match why {
            None => {
                if let Some(g) = groups.last_mut() {
                    g.0.push(i);
                }
            }
            Some(w) => groups.push((vec![i], Some(w))),
        }
        last = i;
    }
    if groups.len() == 1 {
        return Ok(());
    }
    let name = |i: usize| {
        files[i]
            .file_name()
            .map_or(files[i].display().to_string(), |n| {
                n.to_string_lossy().into_owned()
            })
    };
    let list = groups
        .iter()
        .enumerate()
        .map(|(k, (g, why))| {
            format!(
                "recording {}: {}{}",
                k + 1,
                g.iter().map(|&i| name(i)).collect::<Vec<_>>().join(", "),
                why.map_or(String::new(), |w| format!(" ({w})"))
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    Err(bad_input(format!(
        "{}: its .mcap files are not one recording but {}, which would be analysed as one run: {list}; pass one of them (a file, or a folder holding only one recording's files)",
        source.display(),
        groups.len()
    )))
}

/// A reading error as bad input naming the file by its path.
fn read_error(
    e: softworm_record::read::ReadError,
    files: &[PathBuf],
    source: &Path,
) -> anyhow::Error {
    let which = match &e {
        softworm_record::read::ReadError::NotMcap { file, .. }
        | softworm_record::read::ReadError::Decode { file, .. }
        | softworm_record::read::ReadError::TooMany { file, .. } => *file,
    };
    let path = files.get(which).map_or(source, PathBuf::as_path);
    // The error names the file by index; the path says it better.
    let msg = e.to_string();
    let msg = msg.split_once(": ").map_or(msg.as_str(), |(_, m)| m);
    bad_input(format!("{}: {msg}", path.display()))
}

/// The segment to calibrate: `wanted` (its configured or ROS name), or the only one.
fn choose_segment(rec: &ScalarRecording, wanted: Option<&str>, source: &Path) -> Result<String> {
    let names = rec.segment_names();
    if names.is_empty() {
        return Err(bad_input(format!(
            "{}: not a softworm recording: no `{}` or `{}` metadata record names its segments",
            source.display(),
            topics::ACTUATORS_METADATA,
            topics::RUN_METADATA
        )));
    }
    let list = || {
        names
            .iter()
            .map(|n| format!("{n:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match wanted {
        Some(w) => names
            .iter()
            .find(|n| topics::same_segment(n, w))
            .cloned()
            .ok_or_else(|| {
                bad_input(format!(
                    "--segment {w:?} is not in {}; its segments: {}",
                    source.display(),
                    list()
                ))
            }),
        None if names.len() == 1 => Ok(names[0].clone()),
        None => Err(bad_input(format!(
            "{} records {} segments: choose one with --segment (one of {})",
            source.display(),
            names.len(),
            list()
        ))),
    }
}

/// The samples at least `settle_s` after the command last changed (by more than 1 Pa, the
/// calibration's own hold rule): the settled end of each hold, as a static rig reads it.
/// The transients left out are where a supply line's lag shows (the simulated plant's
/// manifold-to-cavity line, about 40 ms), which the calibration's one-effect candidates
/// cannot combine with another effect.
pub fn settled(samples: &[RigSample], settle_s: f64) -> Vec<RigSample> {
    let mut out = Vec::with_capacity(samples.len());
    let mut since = f64::NEG_INFINITY;
    let mut prev: Option<f64> = None;
    for s in samples {
        if prev.is_none_or(|p| (s.pressure_cmd_pa - p).abs() > 1.0) {
            since = s.time_s;
        }
        prev = Some(s.pressure_cmd_pa);
        if s.time_s - since >= settle_s {
            out.push(*s);
        }
    }
    out
}

/// A whole file, refused (bad input) beyond `limit` bytes.
fn read_capped(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let f = softworm_runtime::input::open_regular(path)
        .map_err(|e| bad_input(format!("cannot read {}: {e}", path.display())))?;
    let cannot = |e: std::io::Error| bad_input(format!("cannot read {}: {e}", path.display()));
    let too_large = || {
        bad_input(format!(
            "{}: the recording is larger than the limit of {} MiB for one calibration",
            path.display(),
            MAX_RECORDING_BYTES >> 20
        ))
    };
    let size = f.metadata().map_or(0, |m| m.len());
    let mut f = f.take(limit.saturating_add(1));
    // The magic first: anything else is refused before the rest is read.
    let mut buf = Vec::new();
    (&mut f).take(8).read_to_end(&mut buf).map_err(cannot)?;
    if !buf.starts_with(b"\x89MCAP0\r\n") {
        return Err(bad_input(format!(
            "{}: not an MCAP recording (it does not start with the 8-byte MCAP magic); give a \
             recording written by `wormctl drive --mcap` or wormd",
            path.display()
        )));
    }
    // Then its size, before the rest is read.
    if size > limit {
        return Err(too_large());
    }
    // Sized once from the file's length, so the buffer never doubles.
    buf.try_reserve_exact(size.saturating_sub(8) as usize + 1)
        .map_err(|e| {
            bad_input(format!(
                "{}: cannot hold the recording: {e}",
                path.display()
            ))
        })?;
    f.read_to_end(&mut buf).map_err(cannot)?;
    if buf.len() as u64 > limit {
        return Err(too_large());
    }
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(time_s: f64, cmd_kpa: f64) -> RigSample {
        RigSample {
            time_s,
            pressure_cmd_pa: cmd_kpa * 1e3,
            pressure_pa: Some(cmd_kpa * 1e3),
            axial_stretch: Some(1.0),
            radial_stretch: None,
            twist_rad_per_m: None,
        }
    }

    #[test]
    fn settled_keeps_the_end_of_each_hold() {
        // Holds of 1 s at 0, 10 (reached through a ramp sample at 5) and 0 kPa, 10 Hz.
        let mut v = Vec::new();
        for i in 0..30 {
            let t = i as f64 * 0.1;
            let cmd = match i {
                0..10 => 0.0,
                10 => 5.0,
                11..20 => 10.0,
                _ => 0.0,
            };
            v.push(sample(t, cmd));
        }
        let kept = settled(&v, 0.45);
        let times: Vec<i64> = kept
            .iter()
            .map(|s| (s.time_s * 10.0).round() as i64)
            .collect();
        // The first hold counts from the first sample; the 10 kPa hold from 1.1 s (after the
        // ramp sample), the last from 2.0 s.
        assert_eq!(times, [5, 6, 7, 8, 9, 16, 17, 18, 19, 25, 26, 27, 28, 29]);
        assert_eq!(settled(&v, 0.0).len(), v.len());
    }
}
