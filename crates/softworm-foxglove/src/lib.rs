#![doc = include_str!("../README.md")]

use foxglove::{
    Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use softworm_record::msgs::{self, Bool, FluidPressure, Header, RosMessage, RosString, Time};
use softworm_record::topics;
use softworm_runtime::{Handle, Snapshot};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Why the live view could not start, in words that say what to fix.
#[derive(Debug, thiserror::Error)]
pub enum LiveViewError {
    /// The options are off.
    #[error("foxglove live view: {0}")]
    Config(String),
    /// The server could not start (address in use, not permitted).
    #[error("foxglove live view: cannot serve on {addr}: {message}")]
    Serve {
        /// Where.
        addr: String,
        /// Why.
        message: String,
    },
}

/// How the live view runs.
#[derive(Clone, Debug)]
pub struct LiveViewOptions {
    /// Address to bind (an IP address; loopback by default).
    pub bind: String,
    /// TCP port (0 = any free port; see [`LiveView::port`]).
    pub port: u16,
    /// Messages per second per topic.
    pub rate_hz: f64,
}

impl Default for LiveViewOptions {
    fn default() -> Self {
        LiveViewOptions {
            bind: "127.0.0.1".into(),
            port: 8765,
            rate_hz: 50.0,
        }
    }
}

/// The running live view. Dropping it stops the server and its thread.
pub struct LiveView {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    server: Option<WebSocketServerHandle>,
    port: u16,
    _runtime: tokio::runtime::Runtime,
}

/// The channels of one robot.
struct Channels {
    /// The channels close when their context goes: it lives as long as they do.
    _ctx: Arc<Context>,
    pressure: Vec<Arc<RawChannel>>,
    setpoint: Vec<Arc<RawChannel>>,
    stage: Arc<RawChannel>,
    tip_contact: Arc<RawChannel>,
}

fn channel<M: RosMessage>(
    ctx: &Arc<Context>,
    topic: &str,
) -> Result<Arc<RawChannel>, LiveViewError> {
    ctx.channel_builder(topic)
        .message_encoding("cdr")
        .schema(Schema::new(
            M::TYPE_NAME,
            "ros2msg",
            M::DEFINITION.as_bytes(),
        ))
        .build_raw()
        .map_err(|e| LiveViewError::Config(format!("channel {topic}: {e}")))
}

impl LiveView {
    /// Starts the server and the sampling thread for the segments named in the runtime's
    /// state.
    pub fn start(h: Handle, o: LiveViewOptions) -> Result<LiveView, LiveViewError> {
        if !(o.rate_hz.is_finite() && (0.1..=1000.0).contains(&o.rate_hz)) {
            return Err(LiveViewError::Config(format!(
                "rate must be 0.1 to 1000 Hz, got {}",
                o.rate_hz
            )));
        }
        if o.bind.parse::<std::net::IpAddr>().is_err() {
            return Err(LiveViewError::Config(format!(
                "bind must be an IP address such as 127.0.0.1, got {:?}",
                o.bind
            )));
        }
        let ctx = Context::new();
        let names = h.snapshot().segment_names;
        let per = |what: &str| -> Result<Vec<Arc<RawChannel>>, LiveViewError> {
            names
                .iter()
                .map(|n| channel::<FluidPressure>(&ctx, &topics::segment(n, what)))
                .collect()
        };
        let ch = Channels {
            pressure: per(topics::PRESSURE)?,
            setpoint: per(topics::SETPOINT)?,
            stage: channel::<RosString>(&ctx, topics::GAIT_STAGE)?,
            tip_contact: channel::<Bool>(&ctx, topics::TIP_CONTACT)?,
            _ctx: ctx.clone(),
        };
        // One worker: the control loop shares two cores with everything else.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("softworm-foxglove")
            .enable_all()
            .build()
            .map_err(|e| LiveViewError::Config(format!("cannot start its runtime: {e}")))?;
        let addr = format!("{}:{}", o.bind, o.port);
        let server = WebSocketServer::new()
            .name("wormd")
            .context(&ctx)
            .bind(o.bind.clone(), o.port)
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|e| LiveViewError::Serve {
                addr: addr.clone(),
                message: e.to_string(),
            })?;
        let port = server.port();
        let stop = Arc::new(AtomicBool::new(false));
        let st = stop.clone();
        let period = Duration::from_secs_f64(1.0 / o.rate_hz);
        // Supervised: a panic while sampling is reported and the sampler started again (the
        // server and its channels stay).
        let reporter = h.surface("foxglove");
        let hh = h.clone();
        let thread = softworm_runtime::spawn_supervised(
            &h,
            reporter,
            softworm_runtime::RestartPolicy::default(),
            stop.clone(),
            move |rep, _attempt| {
                rep.up(format!("ws://{addr}"));
                sample(&hh, &ch, period, &st);
                Ok(())
            },
        )
        .map_err(|e| LiveViewError::Config(format!("cannot start its thread: {e}")))?;
        Ok(LiveView {
            stop,
            thread: Some(thread),
            server: Some(server),
            port,
            _runtime: runtime,
        })
    }

    /// The TCP port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Stops the thread and the server.
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(s) = self.server.take() {
            drop(s.stop());
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.halt();
    }
}

/// What one sample logs: `(channel index, payload)` pairs, pure (the caller's time in).
fn messages(s: &Snapshot, unix_ns: u64, last: &mut Last, now_s: f64) -> Vec<(Target, Vec<u8>)> {
    let mut out = Vec::new();
    let stamp = Time::from_nanos(unix_ns);
    let fp = |name: &str, pa: f64| FluidPressure {
        header: Header {
            stamp,
            frame_id: name.to_string(),
        },
        fluid_pressure: pa,
        variance: 0.0,
    };
    for (i, (seg, name)) in s.segments.iter().zip(&s.segment_names).enumerate() {
        if seg.pressure_pa.is_finite()
            && let Ok(b) = msgs::encode(&fp(name, seg.pressure_pa))
        {
            out.push((Target::Pressure(i), b));
        }
        // What the rig has; nothing while it cannot say.
        let set = if seg.vented { 0.0 } else { seg.setpoint_pa };
        if set.is_finite()
            && let Ok(b) = msgs::encode(&fp(name, set))
        {
            out.push((Target::Setpoint(i), b));
        }
    }
    let refresh = now_s - last.at_s >= 1.0;
    if refresh || last.stage.as_deref() != Some(s.stage.name()) {
        if let Ok(b) = msgs::encode(&RosString {
            data: s.stage.name().to_string(),
        }) {
            out.push((Target::Stage, b));
        }
        last.stage = Some(s.stage.name().to_string());
    }
    if refresh || last.tip != Some(s.tip_contact) {
        if let Ok(b) = msgs::encode(&Bool {
            data: s.tip_contact,
        }) {
            out.push((Target::Tip, b));
        }
        last.tip = Some(s.tip_contact);
    }
    if refresh {
        last.at_s = now_s;
    }
    out
}

/// Which channel a message goes to.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Target {
    Pressure(usize),
    Setpoint(usize),
    Stage,
    Tip,
}

/// What was last sent of the on-change topics.
#[derive(Default)]
struct Last {
    stage: Option<String>,
    tip: Option<bool>,
    at_s: f64,
}

fn sample(h: &Handle, ch: &Channels, period: Duration, stop: &AtomicBool) {
    let t0 = Instant::now();
    let mut last = Last {
        at_s: -1.0,
        ..Default::default()
    };
    let mut next = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        h.test_hook_surface("foxglove");
        let s = h.snapshot();
        let unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        for (t, bytes) in messages(&s, unix_ns, &mut last, t0.elapsed().as_secs_f64()) {
            let c = match t {
                Target::Pressure(i) => ch.pressure.get(i),
                Target::Setpoint(i) => ch.setpoint.get(i),
                Target::Stage => Some(&ch.stage),
                Target::Tip => Some(&ch.tip_contact),
            };
            if let Some(c) = c {
                c.log_with_meta(
                    &bytes,
                    PartialMetadata {
                        log_time: Some(unix_ns),
                    },
                );
            }
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softworm_runtime::SegmentState;

    fn snapshot() -> Snapshot {
        // The runtime's own initial state would do, but it is private: build one by hand.
        Snapshot {
            time_s: 1.0,
            unix_ns: 0,
            lifecycle: softworm_runtime::Lifecycle::Active,
            mode: softworm_runtime::Mode::Manual,
            stage: softworm_runtime::Stage::Crawl(2),
            segments: vec![
                SegmentState {
                    pressure_pa: 40e3,
                    setpoint_pa: 40e3,
                    ..Default::default()
                },
                SegmentState {
                    pressure_pa: f64::NAN,
                    setpoint_pa: 9e3,
                    vented: true,
                    ..Default::default()
                },
            ],
            segment_names: vec!["rear anchor".into(), "extender".into()],
            cycles: 0,
            distance_m: 0.0,
            distance_source: softworm_runtime::DistanceSource::Model,
            inserted: false,
            at_plate: false,
            tip_contact: false,
            faults: vec![],
            goal: None,
            timing: Default::default(),
            link: Default::default(),
            dropped_events: 0,
            dropped_frames: 0,
            health: Default::default(),
        }
    }

    #[test]
    fn the_recordings_messages_on_change_and_once_a_second() {
        let s = snapshot();
        let mut last = Last {
            at_s: -1.0,
            ..Default::default()
        };
        let m = messages(&s, 1_500_000_000, &mut last, 0.0);
        let targets: Vec<Target> = m.iter().map(|x| x.0).collect();
        // No pressure message for the segment whose sensor gave none; its set-point is 0.
        assert_eq!(
            targets,
            [
                Target::Pressure(0),
                Target::Setpoint(0),
                Target::Setpoint(1),
                Target::Stage,
                Target::Tip
            ]
        );
        let p: FluidPressure = msgs::decode(&m[0].1).unwrap();
        assert_eq!(
            (p.fluid_pressure, p.header.frame_id.as_str()),
            (40e3, "rear anchor")
        );
        assert_eq!(p.header.stamp.as_nanos(), 1_500_000_000);
        let vented: FluidPressure = msgs::decode(&m[2].1).unwrap();
        assert_eq!(vented.fluid_pressure, 0.0);
        let m = messages(&s, 0, &mut last, 0.5);
        assert_eq!(m.len(), 3, "stage and contact only on change");
        let m = messages(&s, 0, &mut last, 1.1);
        assert_eq!(m.len(), 5, "and once a second");
    }
}
