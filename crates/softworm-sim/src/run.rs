//! The closed loop: controller and plant stepping together on one simulated clock.

use serde::Serialize;
use softworm_config::Scenario;
use softworm_control::replay::{Event, Setup, Step};
use softworm_control::{Controller, GaitMode, Mode, Plan, Request, Role, Stage};
use softworm_hal::{MAX_CHANNELS, PressureRig};
use softworm_plant::{Plant, Truth};

pub use crate::error::SimError;

/// A cavity below this is vented (Pa).
pub const VENTED_BELOW_PA: f64 = 2.5e3;
/// How long after a fault or stop the run goes on to show the segments venting (s).
pub const VENT_WATCH_S: f64 = 10.0;
/// How long after insertion the run goes on holding (s).
pub const HOLD_AFTER_DONE_S: f64 = 0.5;

/// One row of the recorded trace.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TraceRow {
    /// Simulated time (s).
    pub time_s: f64,
    /// Path coordinate of the rear end (m).
    pub rear_m: f64,
    /// Path coordinate of the prong tips (m).
    pub tip_m: f64,
    /// Cavity pressure per segment (Pa).
    pub cavity_pa: [f64; 4],
    /// Latest gauge reading per segment, as read (Pa; NaN when none): with a hidden sensor
    /// offset this is the offset reading, not the manifold's pressure.
    pub measured_pa: [f64; 4],
    /// Commanded set-point per segment (Pa; 0 when vented).
    pub commanded_pa: [f64; 4],
    /// Gait stage code (see `softworm_control::Stage::code`).
    pub stage: u8,
    /// Prong contact switch.
    pub tip_contact: bool,
}

/// What a run achieved.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunReport {
    /// The prong tips reached the end plate.
    pub reached_end: bool,
    /// The prongs are in the holes at the end (plant truth).
    pub peg_inserted: bool,
    /// The controller believes they are in.
    pub controller_inserted: bool,
    /// Distance the prong tips advanced (m).
    pub distance_m: f64,
    /// Simulated time (s).
    pub sim_time_s: f64,
    /// Simulated time when the tips first touched the plate (s).
    pub end_reached_at_s: Option<f64>,
    /// Completed crawl cycles.
    pub cycles: u32,
    /// Crawl speed: tip advance over the time to reach the plate (or the whole run) (mm/s).
    pub mean_speed_mm_s: f64,
    /// Tip advance per completed crawl cycle (mm).
    pub mm_per_cycle: f64,
    /// `mm_per_cycle` over the worm's rest length.
    pub body_lengths_per_cycle: f64,
    /// Faults, as "kind: message".
    pub faults: Vec<String>,
    /// Machine-readable fault kinds.
    pub fault_kinds: Vec<String>,
    /// Final controller mode.
    pub final_mode: String,
    /// Every cavity ended below [`VENTED_BELOW_PA`].
    pub vented_at_end: bool,
    /// Twist angles tried at the plate.
    pub insertion_attempts: u32,
    /// Highest set-point commanded per segment over the run (Pa).
    pub max_commanded_pa: [f64; 4],
    /// Each segment's limit (Pa).
    pub limit_pa: [f64; 4],
    /// Episodes per segment in which it slid along the wall while gripping (plant truth).
    pub slips: [u32; 4],
    /// Each slip episode as the plant counted it, in order (plant truth; at most
    /// [`MAX_SLIP_EVENTS`] are listed, `slips` counts them all).
    pub slip_events: Vec<SlipEvent>,
    /// Slips the controller saw on the tether encoder (0 without one: `sensor.tether_encoder
    /// = false`).
    pub slips_detected: u32,
    /// The timed gait's back-off level at the end (see `softworm_control::MAX_BACKOFF`).
    pub backoff: u8,
    /// Episodes per segment in which its length change could move neither end of the body,
    /// so its shape lagged the pressure (plant truth).
    pub stalls: [u32; 4],
    /// The pressures the controller chose from the model.
    pub plan: Option<PlanReport>,
    /// Twist off: the largest difference between the end twist the controller's model
    /// gives at the twister's true pressure and the plant's true end twist, at the end of
    /// each twist stage (deg; `None` when it never twisted): the model's error, not the
    /// transient of a twist the holes cut short.
    pub twist_error_deg: Option<f64>,
    /// Simulated time spent in each gait stage kind, longest first (stage, s).
    pub time_by_stage: Vec<(String, f64)>,
    /// Sensor-noise seed.
    pub seed: u64,
}

/// Most slip episodes a report lists one by one.
pub const MAX_SLIP_EVENTS: usize = 100;

/// One slip episode: when the plant counted it, which segment, in which gait stage.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SlipEvent {
    /// Simulated time the episode was counted (s).
    pub time_s: f64,
    /// Segment index, rear to front.
    pub segment: usize,
    /// The gait stage then (its name).
    pub stage: String,
    /// The tips were on the end plate (contact switch closed).
    pub tip_contact: bool,
}

/// The controller's plan, in the report's units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PlanReport {
    /// Rear anchor pressure (kPa).
    pub rear_anchor_kpa: f64,
    /// Front anchor pressure (kPa).
    pub front_anchor_kpa: f64,
    /// Extender pressure per stroke (kPa).
    pub extend_kpa: f64,
    /// Stroke per cycle (mm).
    pub stroke_mm: f64,
    /// Largest extender push the anchors must hold (N).
    pub push_force_n: f64,
    /// Holding force at the anchor pressure with the nominal friction (N).
    pub anchor_hold_n: f64,
}

impl From<&Plan> for PlanReport {
    fn from(p: &Plan) -> Self {
        Self {
            rear_anchor_kpa: p.rear_anchor_pa / 1e3,
            front_anchor_kpa: p.front_anchor_pa / 1e3,
            extend_kpa: p.extend_pa / 1e3,
            stroke_mm: p.stroke_m * 1e3,
            push_force_n: p.push_force_n,
            anchor_hold_n: p.rear_hold_n.min(p.front_hold_n),
        }
    }
}

/// The result of a run.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Summary.
    pub report: RunReport,
    /// Trace at the scenario's trace rate.
    pub trace: Vec<TraceRow>,
    /// Plant truth at the end.
    pub truth: Truth,
    /// What the controller was built from (the timed gait's measured line constants
    /// included): with the steps [`run_logged`] gives, enough to replay the run.
    pub setup: Setup,
}

/// Runs the scenario to the end: insertion, a fault, or the time limit. Deterministic: the
/// same scenario gives the same outcome, bit for bit. `progress(sim_time_s, fraction)` is
/// called once per simulated second with the fraction of the route the tips have covered.
pub fn run(sc: &Scenario, progress: &mut dyn FnMut(f64, f64)) -> Result<Outcome, SimError> {
    run_logged(sc, progress, &mut |_| {})
}

/// [`run`], handing every control step to `on_step` as it happens: its time, the requests
/// the controller took since the step before, the sample it read and the command it gave
/// (what [`softworm_control::replay`] feeds back).
pub fn run_logged(
    sc: &Scenario,
    progress: &mut dyn FnMut(f64, f64),
    on_step: &mut dyn FnMut(&Step),
) -> Result<Outcome, SimError> {
    if !(sc.control_rate_hz.is_finite()
        && sc.control_rate_hz >= 10.0
        && sc.control_rate_hz <= 100e3)
    {
        return Err(SimError::Scenario(format!(
            "control rate must be 10 Hz to 100 kHz, got {}",
            sc.control_rate_hz
        )));
    }
    if !(sc.max_sim_time_s.is_finite() && sc.max_sim_time_s > 0.0) {
        return Err(SimError::Scenario("max_sim_time_s must be positive".into()));
    }
    if sc.segments.len() != 4 || sc.plant.segments.len() != 4 {
        return Err(SimError::Scenario("the worm has four segments".into()));
    }
    let mut plant = Plant::new(sc.plant.clone())?;
    let mut gait = sc.gait.clone();
    // The timed gait reads each actuator through its supply line: unless the scenario
    // gives the lines' time constants, they are measured as a lab would, by a step test
    // on the rig (the plant), before the run.
    if gait.mode == GaitMode::Timed
        && gait
            .line_time_s
            .iter()
            .chain(&gait.vent_time_s)
            .all(|t| *t == 0.0)
    {
        (gait.line_time_s, gait.vent_time_s) = softworm_config::line_time_constants(sc)?;
    }
    if gait.mode == GaitMode::Timed && gait.supply_lines.iter().all(Option::is_none) {
        gait.supply_lines = softworm_config::supply_lines(sc);
    }
    let setup = Setup {
        segments: sc.segments.clone(),
        gait,
    };
    let mut ctl = Controller::new(&setup.segments, setup.gait.clone());
    let dt = 1.0 / sc.control_rate_hz;
    let trace_every = ((sc.control_rate_hz / sc.trace_rate_hz.max(1e-3)).round() as u64).max(1);
    let end_m = sc.plant.route.end_m();
    let tip0 = plant.truth().tip_m;
    let chan: Vec<usize> = sc
        .segments
        .iter()
        .map(|s| s.channel.min(MAX_CHANNELS - 1))
        .collect();
    let mut max_cmd = [0.0f64; 4];
    let mut measured = [f64::NAN; 4];
    let mut trace =
        Vec::with_capacity((sc.max_sim_time_s * sc.trace_rate_hz.min(1e4)) as usize + 1);
    let mut end_at: Option<f64> = None;
    let mut finished_at: Option<f64> = None;
    let mut timed_out = false;
    let mut next_progress = 1.0;
    let mut stage_time = [0.0f64; softworm_control::STAGE_CODES];
    let twister = sc.segments.iter().position(|s| s.role == Role::Twister);
    let mut twist_error_rad: Option<f64> = None;
    let mut prev_stage = ctl.stage();
    let mut slips_seen = [0u32; 4];
    let mut slip_events = Vec::new();
    ctl.request(Request::Start, 0.0);
    let mut events = vec![
        Event::Build(setup.clone()),
        Event::Request {
            request: Request::Start,
            time_s: 0.0,
        },
    ];
    let mut k: u64 = 0;
    loop {
        let t = k as f64 * dt;
        // The controller turns the readings back into manifold pressures with its own
        // belief about each gauge (a calibrated `[effects]` offset and gain); the plant's
        // sensor truth is not consulted.
        let sample = plant.poll().ok().flatten();
        if let Some(s) = &sample {
            for (i, &c) in chan.iter().enumerate() {
                measured[i] = s.pressure_pa[c].unwrap_or(f64::NAN);
            }
        }
        let cmd = ctl.step(t, sample.as_ref());
        on_step(&Step {
            time_s: t,
            events: std::mem::take(&mut events),
            sample,
            command: cmd,
        });
        for (i, &c) in chan.iter().enumerate() {
            if !cmd.vented(c) {
                max_cmd[i] = max_cmd[i].max(cmd.setpoint_pa[c]);
            }
        }
        // A rig error here would be the simulated plant rejecting a command: it never does.
        let _ = plant.send(&cmd);
        if k.is_multiple_of(trace_every) {
            let tr = plant.truth();
            trace.push(TraceRow {
                time_s: t,
                rear_m: tr.rear_m,
                tip_m: tr.tip_m,
                cavity_pa: std::array::from_fn(|i| tr.segments[i].cavity_pa),
                measured_pa: measured,
                commanded_pa: std::array::from_fn(|i| {
                    if cmd.vented(chan[i]) {
                        0.0
                    } else {
                        cmd.setpoint_pa[chan[i]]
                    }
                }),
                stage: ctl.stage().code(),
                tip_contact: tr.tip_contact,
            });
        }
        plant.advance(dt);
        k += 1;
        let t = k as f64 * dt;
        let tr = plant.truth();
        if end_at.is_none() && (tr.tip_contact || tr.tip_m >= end_m - 1e-4) {
            end_at = Some(t);
        }
        let stage_now = ctl.stage();
        if matches!(prev_stage, Stage::Twist(_) | Stage::CalibrationTwist)
            && stage_now != prev_stage
            && let Some(i) = twister
            && let Some(belief) = ctl.predict(Role::Twister, tr.segments[i].cavity_pa)
        {
            let e = (belief.twist_angle_rad - tr.segments[i].twist_angle_rad).abs();
            twist_error_rad = Some(twist_error_rad.map_or(e, |m: f64| m.max(e)));
        }
        prev_stage = stage_now;
        for (i, seen) in slips_seen.iter_mut().enumerate() {
            let n = tr.segments[i].slips;
            if n > *seen {
                *seen = n;
                if slip_events.len() < MAX_SLIP_EVENTS {
                    slip_events.push(SlipEvent {
                        time_s: t,
                        segment: i,
                        stage: stage_now.name().to_string(),
                        tip_contact: tr.tip_contact,
                    });
                }
            }
        }
        stage_time[ctl.stage().code() as usize] += dt;
        if t >= next_progress {
            progress(
                t,
                ((tr.tip_m - tip0) / sc.gait.route_length_m).clamp(0.0, 1.0),
            );
            next_progress += 1.0;
        }
        match ctl.mode() {
            Mode::Done => {
                let f = *finished_at.get_or_insert(t);
                if t - f >= HOLD_AFTER_DONE_S {
                    break;
                }
            }
            Mode::Faulted | Mode::Stopped => {
                let f = *finished_at.get_or_insert(t);
                let vented = tr.segments.iter().all(|s| s.cavity_pa < VENTED_BELOW_PA);
                if (vented && t - f >= 0.2) || t - f >= VENT_WATCH_S {
                    break;
                }
            }
            _ => {
                if t >= sc.max_sim_time_s {
                    timed_out = true;
                    ctl.request(Request::Stop, t);
                    events.push(Event::Request {
                        request: Request::Stop,
                        time_s: t,
                    });
                }
            }
        }
    }
    let tr = plant.truth().clone();
    let st = ctl.status();
    let sim_time_s = k as f64 * dt;
    let distance_m = tr.tip_m - tip0;
    let crawl_time = end_at.unwrap_or(sim_time_s).max(dt);
    let mut faults = Vec::new();
    let mut fault_kinds = Vec::new();
    if let Some(f) = &st.fault {
        faults.push(format!("{}: {f}", f.kind()));
        fault_kinds.push(f.kind().to_string());
    }
    if timed_out {
        faults.push(format!(
            "timeout: no insertion within {:.0} s of simulated time",
            sc.max_sim_time_s
        ));
        fault_kinds.push("timeout".into());
    }
    let body = sc.plant.rest_body_length_m();
    let mm_per_cycle = if st.cycles > 0 {
        distance_m * 1e3 / st.cycles as f64
    } else {
        0.0
    };
    let report = RunReport {
        reached_end: end_at.is_some(),
        peg_inserted: tr.peg_inserted,
        controller_inserted: st.inserted,
        distance_m,
        sim_time_s,
        end_reached_at_s: end_at,
        cycles: st.cycles,
        mean_speed_mm_s: distance_m.max(0.0) * 1e3 / crawl_time,
        mm_per_cycle,
        body_lengths_per_cycle: mm_per_cycle / (body * 1e3),
        faults,
        fault_kinds,
        final_mode: format!("{:?}", st.mode),
        vented_at_end: tr.segments.iter().all(|s| s.cavity_pa < VENTED_BELOW_PA),
        insertion_attempts: st.attempts,
        max_commanded_pa: max_cmd,
        limit_pa: std::array::from_fn(|i| sc.segments[i].max_pressure_pa),
        slips: std::array::from_fn(|i| tr.segments[i].slips),
        slip_events,
        slips_detected: st.slips_detected,
        backoff: st.backoff,
        stalls: std::array::from_fn(|i| tr.segments[i].stalls),
        plan: ctl.plan().map(PlanReport::from),
        twist_error_deg: twist_error_rad.map(f64::to_degrees),
        time_by_stage: {
            let mut v: Vec<(String, f64)> = stage_time
                .iter()
                .enumerate()
                .filter(|(_, t)| **t > 0.0)
                .map(|(i, t)| (Stage::from_code(i as u8).name().to_string(), *t))
                .collect();
            v.sort_by(|a, b| b.1.total_cmp(&a.1));
            v
        },
        seed: sc.plant.seed,
    };
    Ok(Outcome {
        report,
        trace,
        truth: tr,
        setup,
    })
}
