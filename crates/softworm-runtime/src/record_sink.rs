//! A [`FrameSink`] that records into MCAP through `softworm-record` over any seekable
//! writer the shell opened.

use crate::api::Event;
use crate::control_loop::{Frame, FrameSink};
use softworm_hal::MAX_CHANNELS;
use softworm_record::{WormFrame, WormRecorder};
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::sync::{Arc, Mutex};

/// The run report the shell fills in before shutting the runtime down (JSON text); the sink
/// writes it last.
pub type ReportSlot = Arc<Mutex<String>>;

/// Records frames (every sample's measured pressures with the set-points in force, the gait
/// stage, the contact switch, simulation truth where there is one) and closes with the
/// report.
pub struct McapSink<W: Write + Seek + Send> {
    rec: Option<WormRecorder<W>>,
    report: ReportSlot,
    error: Option<String>,
    written: u64,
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
        let rec = WormRecorder::new(sink, &names, metadata).map_err(|e| e.to_string())?;
        Ok(McapSink {
            rec: Some(rec),
            report,
            error: None,
            written: 0,
        })
    }
}

impl<W: Write + Seek + Send> FrameSink for McapSink<W> {
    fn frame(&mut self, f: &Frame) {
        if !f.fresh_sample || self.error.is_some() {
            return;
        }
        let Some(rec) = &mut self.rec else { return };
        let n = f.segments.min(MAX_CHANNELS);
        let cavity = f.truth.map(|t| t.cavity_pa);
        let wf = WormFrame {
            time_ns: f.unix_ns,
            measured_pa: &f.measured_pa[..n],
            commanded_pa: &f.commanded_pa[..n],
            cavity_pa: cavity.as_ref().map(|c| &c[..n]),
            positions_m: f.truth.map(|t| (t.tip_m, t.rear_m)),
            stage: f.stage,
            tip_contact: Some(f.tip_contact),
        };
        match rec.write(&wf) {
            Ok(()) => self.written += 1,
            Err(e) => {
                self.error = Some(format!(
                    "recording stopped after {} frames: {e}",
                    self.written
                ))
            }
        }
    }

    fn event(&mut self, _unix_ns: u64, _e: &Event) {}

    fn tick(&mut self, _unix_ns: u64) {}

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
