//! The daemon's recording: rotating MCAP files in the configured folder, with the live node's
//! topic names and types, the events (lifecycle, service calls, action goals and results,
//! faults) and the configuration as attachments. Runs on the runtime's recorder thread.
//!
//! A request that asks for a goal (crawl, insert) is an action goal, recorded on
//! `events/action_goals` with its fields, whether it was accepted, its goal id and the
//! node's answer; every other request is a service call on `events/service_calls`.

use crate::config::Recording;
use softworm_record::events::Event as RecEvent;
use softworm_record::interfaces::WormState;
use softworm_record::msgs::{Float64, FluidPressure, Header, RosString, Time};
use softworm_record::scene::{MarkerArray, TfMessage, WormShape};
use softworm_record::{Attachment, Channel, RecordError, RotatingRecorder, RotationPolicy, topics};
use softworm_runtime::{Event, Frame, FrameSink, GoalKind, GoalRequest, Handle, RecordingState};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::PathBuf;

type Files = Box<dyn FnMut(u32) -> std::io::Result<BufWriter<std::fs::File>> + Send>;

/// What the recording keeps of a runtime event (`None`: nothing), with the node's names
/// under `ns`: goal requests as action goals, other requests as service calls.
fn record_of(ns: &str, e: &Event) -> Option<RecEvent> {
    Some(match e {
        Event::Lifecycle {
            from,
            to,
            transition,
        } => RecEvent::Lifecycle {
            transition: transition.to_string(),
            from: from.label().to_string(),
            to: to.label().to_string(),
        },
        Event::Handled {
            reply,
            goal: Some(goal),
            ..
        } => RecEvent::ActionGoal {
            action: format!("{ns}/{}", action_name(goal.kind())),
            goal_id: reply.goal_id.map(|id| id.to_string()),
            goal: match *goal {
                GoalRequest::Crawl { distance_m, cycles } => {
                    serde_json::json!({ "distance_m": distance_m, "cycles": cycles })
                }
                GoalRequest::Insert {
                    hole_angle_rad,
                    tolerance_rad,
                } => serde_json::json!({
                    "hole_angle_rad": hole_angle_rad, "tolerance_rad": tolerance_rad,
                }),
            },
            accepted: reply.ok,
            message: reply.message.clone(),
        },
        Event::Handled {
            request,
            reply,
            goal: None,
        } => RecEvent::ServiceCall {
            service: format!("{ns}/{}", request.split(' ').next().unwrap_or("request")),
            request: serde_json::json!({ "request": request }),
            response: serde_json::json!({ "success": reply.ok, "message": reply.message, "goal_id": reply.goal_id }),
        },
        Event::GoalResult(r) => RecEvent::ActionResult {
            action: format!("{ns}/{}", action_name(r.kind)),
            goal_id: r.id.to_string(),
            status: if r.canceled {
                "canceled"
            } else if r.success {
                "succeeded"
            } else {
                "aborted"
            }
            .to_string(),
            result: serde_json::json!({
                "success": r.success, "distance_m": r.distance_m, "cycles": r.cycles,
                "attempts": r.attempts, "twist_angle_rad": r.twist_angle_rad, "message": r.message,
            }),
        },
        Event::Fault { kind, message } => RecEvent::Fault {
            source: "controller".into(),
            message: format!("{kind}: {message}"),
        },
        Event::Info {
            warning: true,
            message,
        } => RecEvent::Fault {
            source: "daemon".into(),
            message: message.clone(),
        },
        Event::Supervision {
            subject,
            level,
            message,
        } if *level > 0 => RecEvent::Fault {
            source: format!("supervision: {subject}"),
            message: message.clone(),
        },
        _ => return None,
    })
}

/// The recorder thread's sink.
pub struct DaemonSink {
    rec: Option<RotatingRecorder<Files>>,
    namespace: String,
    node: String,
    names: Vec<String>,
    pressure: Vec<(Channel<FluidPressure>, Channel<FluidPressure>)>,
    /// Per segment, its tracked-geometry topics once a tracker frame arrived.
    geometry: Vec<Option<[Channel<Float64>; 3]>>,
    last_geometry_frame: Option<u64>,
    state: Channel<WormState>,
    stage: Channel<RosString>,
    last_stage: &'static str,
    state_every_ns: u64,
    last_state_ns: u64,
    /// The worm in 3D (`/tf`, `<ns>/scene`), as the live node publishes it.
    scene: Option<Scene>,
    /// Every control step with the controller's events, for `wormctl replay`.
    steps: Channel<softworm_record::interfaces::ControllerStep>,
    replay: softworm_runtime::ReplaySteps,
    handle: Handle,
    error: Option<String>,
    disk_full: bool,
    /// Where the files go, for the log.
    pub folder: PathBuf,
}

/// The 3D topics' channels and what they are drawn from.
struct Scene {
    shape: WormShape,
    tf: Channel<TfMessage>,
    markers: Channel<MarkerArray>,
    last_ns: u64,
}

/// The 3D topics' rate in a recording (Hz), as the live node's.
const SCENE_EVERY_NS: u64 = 100_000_000;

/// The action a goal of this kind is served on (under the namespace).
fn action_name(kind: GoalKind) -> &'static str {
    match kind {
        GoalKind::Crawl => "crawl",
        GoalKind::Insert => "insert",
    }
}

/// UTC `YYYYmmdd-HHMMSS` of a Unix time, for file names (no calendar crate needed).
fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    // Civil from days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

impl DaemonSink {
    /// Opens the first file in `cfg.folder` (created if missing) and declares every topic.
    pub fn new(
        cfg: &Recording,
        namespace: &str,
        node: &str,
        segment_names: &[String],
        state_hz: f64,
        attachments: Vec<(String, String)>,
        handle: Handle,
    ) -> anyhow::Result<DaemonSink> {
        use anyhow::Context;
        std::fs::create_dir_all(&cfg.folder).with_context(|| {
            format!(
                "cannot create the recording folder {}",
                cfg.folder.display()
            )
        })?;
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        let prefix = format!("wormd-{}", utc_stamp(now.as_secs()));
        let folder = cfg.folder.clone();
        let dir = folder.clone();
        let files: Files = Box::new(move |i| {
            let p = dir.join(format!("{prefix}-{i:03}.mcap"));
            let f = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&p)?;
            tracing::info!("recording to {}", p.display());
            Ok(BufWriter::new(f))
        });
        let policy = RotationPolicy {
            max_bytes: Some((cfg.max_file_mb * 1e6) as u64),
            max_duration_ns: Some((cfg.max_file_s * 1e9) as u64),
        };
        let mut rec = RotatingRecorder::new(
            files,
            policy,
            Some((cfg.flush_interval_s * 1e9 * 0.9) as u64),
        )
        .map_err(|e| anyhow::anyhow!("cannot start the recording in {}: {e}", folder.display()))?;
        let t = now.as_nanos() as u64;
        let mut meta = BTreeMap::new();
        meta.insert("source".to_string(), "wormd".to_string());
        meta.insert("wormd".to_string(), env!("CARGO_PKG_VERSION").to_string());
        meta.insert("segments".to_string(), segment_names.join(","));
        meta.insert("namespace".to_string(), namespace.to_string());
        rec.metadata(topics::RUN_METADATA, meta)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        for (name, text) in attachments {
            rec.attach(Attachment::toml(&name, &text, t))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        let ns = namespace.trim_end_matches('/').to_string();
        let mut pressure = Vec::new();
        for n in segment_names {
            let c = topics::component(n);
            let p = rec
                .channel(&format!("{ns}/{c}/pressure"))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let s = rec
                .channel(&format!("{ns}/{c}/setpoint"))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            pressure.push((p, s));
        }
        let state = rec
            .channel(&format!("{ns}/state"))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let stage = rec
            .channel(&format!("{ns}/gait/stage"))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let steps = rec
            .channel(&softworm_record::interfaces::controller_steps_topic(&ns))
            .map_err(|e| anyhow::anyhow!("{e}"))?;

        Ok(DaemonSink {
            rec: Some(rec),
            namespace: ns,
            node: node.to_string(),
            names: segment_names.iter().map(|n| topics::component(n)).collect(),
            pressure,
            geometry: vec![None; segment_names.len()],
            last_geometry_frame: None,
            state,
            stage,
            last_stage: "",
            state_every_ns: (1e9 / state_hz.max(0.1)) as u64,
            last_state_ns: 0,
            scene: None,
            steps,
            replay: softworm_runtime::ReplaySteps::default(),
            handle,
            error: None,
            disk_full: false,
            folder,
        })
    }

    /// Also records the worm in 3D (`/tf`, `<ns>/scene`) as the live node publishes it.
    pub fn record_scene(&mut self, shape: WormShape) -> anyhow::Result<()> {
        let Some(rec) = &mut self.rec else {
            return Ok(());
        };
        self.scene = Some(Scene {
            shape,
            tf: rec.channel("/tf").map_err(|e| anyhow::anyhow!("{e}"))?,
            markers: rec
                .channel(&format!("{}/scene", self.namespace))
                .map_err(|e| anyhow::anyhow!("{e}"))?,
            last_ns: 0,
        });
        Ok(())
    }

    /// Records every segment's declared actuator (segment name -> actuator TOML text) as
    /// the `softworm.actuators` metadata record (repeated in every rotated file).
    pub fn declare_actuators(&mut self, actuators: BTreeMap<String, String>) -> anyhow::Result<()> {
        if let Some(rec) = &mut self.rec {
            rec.metadata(topics::ACTUATORS_METADATA, actuators)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        Ok(())
    }

    fn fail(&mut self, e: RecordError) {
        if self.error.is_none() {
            self.disk_full = e.is_disk_full();
            let msg = match e.io_error() {
                Some(io) if !e.to_string().contains(&io.to_string()) => {
                    format!("recording stopped: {e} ({io})")
                }
                _ => format!("recording stopped: {e}"),
            };
            tracing::error!("{msg}");
            self.error = Some(msg);
        }
    }
}

impl FrameSink for DaemonSink {
    fn frame(&mut self, f: &Frame) {
        if self.error.is_some() {
            return;
        }
        let Some(rec) = &mut self.rec else { return };
        let t = f.unix_ns;
        let mut result = Ok(());
        if let Some(m) = self.replay.message(f) {
            result = rec.write(self.steps, t, &m);
        }
        if f.fresh_sample {
            for (i, (p, s)) in self.pressure.iter().enumerate().take(f.segments) {
                let msg = |pa: f64| FluidPressure {
                    header: Header {
                        stamp: Time::from_nanos(t),
                        frame_id: self.names[i].clone(),
                    },
                    fluid_pressure: pa,
                    variance: 0.0,
                };
                if let Some(pa) = f.measured_pa[i].filter(|v| v.is_finite()) {
                    result = result.and(rec.write(*p, t, &msg(pa)));
                }
                // What the rig has; unknown (the link down) is not written.
                if f.commanded_pa[i].is_finite() {
                    result = result.and(rec.write(*s, t, &msg(f.commanded_pa[i])));
                }
            }
            let fresh = softworm_runtime::fresh_geometry(f, &mut self.last_geometry_frame);
            for (i, g) in fresh.iter().flatten().enumerate().take(f.segments) {
                let (Some(g), Some(slot)) = (g, self.geometry.get_mut(i)) else {
                    continue;
                };
                let chans = match slot {
                    Some(c) => *c,
                    None => {
                        let mut make = |what: &str| {
                            rec.channel::<Float64>(&format!(
                                "{}/{}/{what}",
                                self.namespace, self.names[i]
                            ))
                        };
                        match (
                            make(topics::GEOMETRY[0]),
                            make(topics::GEOMETRY[1]),
                            make(topics::GEOMETRY[2]),
                        ) {
                            (Ok(a), Ok(b), Ok(c)) => *slot.insert([a, b, c]),
                            (Err(e), _, _) | (_, Err(e), _) | (_, _, Err(e)) => {
                                result = Err(e);
                                break;
                            }
                        }
                    }
                };
                for (ch, v) in chans.into_iter().zip(g) {
                    if v.is_finite() {
                        result = result.and(rec.write(ch, t, &Float64 { data: *v }));
                    }
                }
            }
        }
        if f.stage != self.last_stage {
            self.last_stage = f.stage;
            result = result.and(rec.write(
                self.stage,
                t,
                &RosString {
                    data: f.stage.to_string(),
                },
            ));
        }
        if t >= self.last_state_ns + self.state_every_ns {
            let h = &self.handle;
            self.last_state_ns = t;
            let s = h.snapshot();
            let names = self.names.clone();
            result = result.and(rec.write(
                self.state,
                t,
                &softworm_ros::translate::worm_state(&s, &names, &self.node),
            ));
        }
        if let Some(sc) = &mut self.scene
            && t >= sc.last_ns + SCENE_EVERY_NS
        {
            sc.last_ns = t;
            let s = self.handle.snapshot();
            let (tf, markers) = softworm_ros::translate::scene(&s, &sc.shape);
            result = result
                .and(rec.write(sc.tf, t, &tf))
                .and(rec.write(sc.markers, t, &markers));
        }
        if let Err(e) = result {
            self.fail(e);
        }
    }

    fn control_event(&mut self, e: &softworm_runtime::ReplayEvent) {
        self.replay.event(e);
    }

    fn event(&mut self, unix_ns: u64, e: &Event) {
        let Some(ev) = record_of(&self.namespace, e) else {
            return;
        };
        if self.error.is_some() {
            return;
        }
        if let Some(rec) = &mut self.rec
            && let Err(err) = rec.write_on(ev.topic(), unix_ns, &ev.message())
        {
            self.fail(err);
        }
    }

    fn tick(&mut self, unix_ns: u64) {
        if self.error.is_some() {
            return;
        }
        if let Some(rec) = &mut self.rec
            && let Err(e) = rec.flush_if_due(unix_ns)
        {
            self.fail(e);
        }
    }

    fn failure(&self) -> Option<(RecordingState, &str)> {
        let e = self.error.as_deref()?;
        Some((
            if self.disk_full {
                RecordingState::DiskFull
            } else {
                RecordingState::Stopped
            },
            e,
        ))
    }

    fn finish(&mut self) -> Result<(), String> {
        if let Some(rec) = self.rec.take() {
            match rec.finish() {
                Ok(files) => {
                    for f in files {
                        tracing::info!("recorded {f:?}");
                    }
                }
                Err(e) => return Err(format!("closing the recording: {e}")),
            }
        }
        match self.error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softworm_record::events::{ACTION_GOALS, ACTION_RESULTS, SERVICE_CALLS};
    use softworm_runtime::{GoalResult, Reply, Request};

    fn handled(request: Request, ok: bool, message: &str, goal_id: Option<u64>) -> Event {
        Event::Handled {
            request: format!("{request:?}"),
            goal: GoalRequest::of(&request),
            reply: Reply {
                ok,
                message: message.into(),
                goal_id,
                refusal: (!ok).then_some(softworm_runtime::Refusal::Controller),
            },
        }
    }

    fn json(e: &RecEvent) -> serde_json::Value {
        serde_json::from_str(&e.message().data).unwrap()
    }

    #[test]
    fn goal_requests_are_action_goals_and_other_requests_service_calls() {
        let crawl = Request::Crawl {
            distance_m: 0.0,
            cycles: 2,
        };
        let e = record_of(
            "/softworm",
            &handled(crawl, true, "goal 7 accepted", Some(7)),
        )
        .unwrap();
        assert_eq!(e.topic(), ACTION_GOALS);
        assert_eq!(
            json(&e),
            serde_json::json!({"event": "action_goal", "action": "/softworm/crawl",
                "goal_id": "7", "goal": {"distance_m": 0.0, "cycles": 2}, "accepted": true,
                "message": "goal 7 accepted"})
        );
        let insert = Request::Insert {
            hole_angle_rad: -0.5,
            tolerance_rad: 0.25,
        };
        let e = record_of(
            "/softworm",
            &handled(insert, false, "crawl to it first", None),
        )
        .unwrap();
        assert_eq!(e.topic(), ACTION_GOALS);
        assert_eq!(
            json(&e),
            serde_json::json!({"event": "action_goal", "action": "/softworm/insert",
                "goal_id": null, "goal": {"hole_angle_rad": -0.5, "tolerance_rad": 0.25},
                "accepted": false, "message": "crawl to it first"})
        );
        for r in [Request::Vent, Request::CancelGoal, Request::Stop] {
            let e = record_of("/softworm", &handled(r, true, "done", None)).unwrap();
            assert_eq!(e.topic(), SERVICE_CALLS, "{e:?}");
        }
        // The result names the goal as its goal record did.
        let e = record_of(
            "/softworm",
            &Event::GoalResult(GoalResult {
                id: 7,
                kind: GoalKind::Crawl,
                success: true,
                canceled: false,
                distance_m: 0.009,
                cycles: 2,
                attempts: 0,
                twist_angle_rad: 0.0,
                message: "crawled".into(),
            }),
        )
        .unwrap();
        assert_eq!(e.topic(), ACTION_RESULTS);
        assert_eq!(json(&e)["goal_id"], "7");
        assert_eq!(json(&e)["action"], "/softworm/crawl");
    }

    #[test]
    fn utc_stamps() {
        assert_eq!(super::utc_stamp(0), "19700101-000000");
        assert_eq!(super::utc_stamp(1_797_326_955), "20261215-092915");
        assert_eq!(super::utc_stamp(951_782_400), "20000229-000000");
    }
}
