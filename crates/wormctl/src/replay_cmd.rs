//! `wormctl replay RECORDING.mcap`: a recorded run's control steps fed back through a new
//! controller built from the recorded setup, and its commands compared with the recorded
//! ones bit for bit (`softworm_control::replay` does the work; this is the shell: the file,
//! the conversions, the report, exit codes). Also the conversions `sim tube-run --mcap`
//! records with.

use crate::error::{bad_input, run_failed};
use anyhow::{Context, Result};
use clap::Args;
use softworm_control::replay::{Event, Replayer, Step};
use softworm_hal::MAX_CHANNELS;
use softworm_record::interfaces::ControllerStep;
use softworm_record::msgs::RosMessage;
use std::io::Write;
use std::path::PathBuf;

/// Largest recording `replay` reads (bytes): a 20-million-step run (the simulator's own
/// limit) is about 3 GiB before compression, well under a GiB in zstd chunks.
pub const MAX_RECORDING_BYTES: u64 = 2 << 30;
/// Most steps `replay` takes (the simulator's limit per run).
pub const MAX_STEPS: usize = 20_000_000;

/// Arguments of `wormctl replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Recordings of one run, in order (a daemon's rotated files), made by `wormctl sim
    /// tube-run --mcap`, `wormctl drive --mcap` or wormd: they carry every control step on
    /// <namespace>/controller_steps, with the controller's setup where it was built. At most
    /// 2 GiB each.
    #[arg(required = true)]
    recordings: Vec<PathBuf>,
    /// Write the result as JSON (steps, differing steps, the first differences).
    #[arg(long)]
    json: Option<PathBuf>,
}

/// A step as the recording carries it.
pub fn to_message(k: u64, s: &Step) -> Result<ControllerStep> {
    let events = s
        .events
        .iter()
        .map(|e| e.to_json().context("recording the controller's events"))
        .collect::<Result<Vec<_>>>()?;
    Ok(ControllerStep::new(
        k,
        s.time_s,
        events,
        s.sample.as_ref(),
        &s.command,
    ))
}

/// The inverse of [`to_message`].
pub fn from_message(m: &ControllerStep) -> Result<Step> {
    let events = m
        .events
        .iter()
        .map(|j| {
            Event::from_json(j).map_err(|e| {
                bad_input(format!(
                    "step {}: a controller event does not read: {e}; was it recorded by \
                     another version?",
                    m.step
                ))
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Step {
        time_s: m.time_s,
        events,
        sample: m.sample(),
        command: m.command(),
    })
}

fn kpa(p: Option<f64>) -> String {
    p.map_or_else(|| "vented".to_string(), |p| format!("{:.4} kPa", p / 1e3))
}

/// Runs `wormctl replay`.
pub fn run(a: ReplayArgs) -> Result<()> {
    let inputs: Vec<&std::path::Path> = a.recordings.iter().map(PathBuf::as_path).collect();
    if let Some(j) = &a.json {
        crate::output::check_outputs(&[("--json", j)], &inputs)?;
    }
    let mut steps = Vec::new();
    let mut topic: Option<String> = None;
    let mut recovered = Vec::new();
    for path in &a.recordings {
        let bytes =
            softworm_runtime::input::read_file_capped(path, MAX_RECORDING_BYTES).map_err(|e| {
                bad_input(format!(
                    "cannot read {}: {e}; give the recording's file (at most 2 GiB)",
                    path.display()
                ))
            })?;
        let log = softworm_record::read::read_controller_log(
            &bytes,
            MAX_STEPS.saturating_sub(steps.len()),
        )
        .map_err(|e| bad_input(format!("{}: {e}", path.display())))?;
        if let Some(rec) = log.recovered {
            recovered.push((path.display().to_string(), rec));
        }
        if topic.is_none() {
            topic = log.topic;
        }
        steps.extend(log.steps);
    }
    let name = if a.recordings.len() == 1 {
        a.recordings[0].display().to_string()
    } else {
        format!(
            "{} recordings ({} ...)",
            a.recordings.len(),
            a.recordings[0].display()
        )
    };
    let Some(topic) = topic else {
        return Err(bad_input(format!(
            "{name} carries no control steps (no {} channel): it was not recorded for \
             replay; record with `wormctl sim tube-run --mcap`, `wormctl drive --mcap` or \
             wormd",
            ControllerStep::TYPE_NAME
        )));
    };
    let mut r = Replayer::new();
    let mut gaps = 0u64;
    let mut names: Vec<(usize, String)> = Vec::new();
    // Steps count from each build of the controller.
    let mut expected: Option<u64> = None;
    for m in &steps {
        let step = from_message(m)?;
        let built = step.events.iter().any(|e| matches!(e, Event::Build(_)));
        if built {
            expected = Some(0);
        }
        gaps += u64::from(expected.is_some_and(|k| k != m.step));
        expected = Some(m.step + 1);
        for e in &step.events {
            if let Event::Build(s) = e {
                if let Some(bad) = s.segments.iter().find(|s| s.channel >= MAX_CHANNELS) {
                    return Err(bad_input(format!(
                        "{name}: step {}: segment {} is on channel {}, beyond the rig's \
                         {MAX_CHANNELS}",
                        m.step,
                        softworm_formats::limits::printable(&bad.name),
                        bad.channel
                    )));
                }
                names = s
                    .segments
                    .iter()
                    .map(|s| (s.channel, softworm_formats::limits::printable(&s.name)))
                    .collect();
            }
        }
        r.feed(&step);
    }
    if r.controller().is_none() {
        return Err(bad_input(format!(
            "{name}: none of its {} control steps on {topic} builds the controller (the \
             recording began after the daemon configured): nothing to replay; start the \
             recording before configure",
            steps.len()
        )));
    }
    let ctl = r.controller().expect("built above");
    let ctl_mode = format!("{:?}", ctl.mode());
    let inserted = ctl.inserted();
    let rep = r.finish();
    let mut o = std::io::stdout().lock();
    for (file, rec) in &recovered {
        writeln!(
            o,
            "note: {file} did not read as a whole (footer {}, {} chunks and {} bytes left \
             out): the steps kept are replayed",
            if rec.had_footer { "present" } else { "missing" },
            rec.chunks_discarded,
            rec.bytes_discarded
        )?;
    }
    if gaps > 0 {
        writeln!(
            o,
            "note: {gaps} steps out of sequence (lost from the recording): the replay \
             differs from there on"
        )?;
    }
    if rep.skipped > 0 {
        writeln!(
            o,
            "note: the first {} steps came before the controller was built (the recording \
             began mid-run): not replayed",
            rep.skipped
        )?;
    }
    if rep.identical() {
        writeln!(
            o,
            "replay of {name}: {} steps, every command the same bit for bit; the replayed \
             controller ends {ctl_mode}{}",
            rep.steps,
            if inserted { ", prongs in" } else { "" }
        )?;
    } else {
        writeln!(
            o,
            "replay of {name}: {} steps, {} with a different command; where they differ \
             (the first {} stretches):",
            rep.steps,
            rep.differing_steps,
            rep.differences.len()
        )?;
        for d in &rep.differences {
            let seg = names
                .iter()
                .find(|(c, _)| *c == d.channel)
                .map_or_else(|| format!("channel {}", d.channel), |(_, n)| n.clone());
            let gap = if d.largest_gap_pa > 0.0 {
                format!("largest gap {:.4} kPa", d.largest_gap_pa / 1e3)
            } else {
                "vented against a set-point throughout".to_string()
            };
            writeln!(
                o,
                "  {seg}: steps {}-{} (t = {:.3}-{:.3} s, {} steps): from recorded {}, \
                 replayed {}; {gap}",
                d.step,
                d.last_step,
                d.time_s,
                d.last_time_s,
                d.last_step - d.step + 1,
                kpa(d.recorded_pa),
                kpa(d.replayed_pa),
            )?;
        }
    }
    if let Some(j) = &a.json {
        let diffs: Vec<serde_json::Value> = rep
            .differences
            .iter()
            .map(|d| {
                serde_json::json!({
                    "step": d.step,
                    "time_s": d.time_s,
                    "last_step": d.last_step,
                    "last_time_s": d.last_time_s,
                    "channel": d.channel,
                    "recorded_pa": d.recorded_pa,
                    "replayed_pa": d.replayed_pa,
                    "largest_gap_pa": d.largest_gap_pa,
                })
            })
            .collect();
        let v = serde_json::json!({
            "recordings": a.recordings.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "topic": topic,
            "steps": rep.steps,
            "skipped": rep.skipped,
            "differing_steps": rep.differing_steps,
            "identical": rep.identical(),
            "out_of_sequence": gaps,
            "differences": diffs,
            "replayed_mode": ctl_mode,
            "replayed_inserted": inserted,
        });
        crate::output::AtomicOutput::write_all_and_commit(
            j,
            (serde_json::to_string_pretty(&v)? + "\n").as_bytes(),
        )?;
        writeln!(o, "wrote {}", j.display())?;
    }
    if rep.identical() {
        Ok(())
    } else {
        Err(run_failed(format!(
            "the replay differs from the recording at {} of {} steps (the first at step {})",
            rep.differing_steps,
            rep.steps,
            rep.differences.first().map_or(0, |d| d.step)
        )))
    }
}
