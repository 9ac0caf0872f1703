//! The gait state machine: peristaltic crawl, then twist-and-insert at the end plate.
//!
//! Crawl cycle (the paper's Fig. 4b): rear anchor on, front anchor off, extend, front
//! anchor on, rear anchor off, retract. Each phase changes one segment's target and ends when
//! the measured pressure has settled there (within a band, for a dwell), not on a timer.
//!
//! At the end plate (the prong contact switch closes while extending) the worm backs off,
//! twists to an angle sure to be misaligned and pushes once to learn where the plate is
//! (from the model: the prong tip advance is a function of the extender and twister
//! pressures). Then it tries twist angles around the estimate, pushing each time: if the
//! tips stop where the plate is, they are misaligned; if they stop an insertion depth
//! further (the twister's face on the plate), the prongs are in.
//!
//! The twister lengthens as it twists (by 8 mm at 92 kPa for a 5 deg winding, 4 mm at
//! 59 kPa for 10 deg), often more than the back-off leaves: then the tips reach the plate
//! while it turns, and the stalled twister is shorter than the model says. So the tip
//! advance is read only on a rising edge of the contact switch (up to that instant the
//! motion was free and the model holds): the calibration's reference is taken when the
//! calibration twist first presses the tips on the plate, if it does; a push that starts
//! with the tips already pressed is a miss; and tips pressed on the plate that then drop
//! through it while the twister still lengthens have found the holes (the twist stops
//! there and the extender pushes the face home). Reading the model at the pressed,
//! stalled state instead was what tuned the search to the 10 deg twister.
//!
//! How a crawl goal ends ([`Mode::Holding`], the extender always vented):
//! - on its distance or cycles, after the cycle under way is complete (the check is made
//!   once the extender has retracted, and the hold begins once the rear anchor is on again):
//!   both anchors on;
//! - on a cancel, the same: the cycle under way is completed, then both anchors on (the rear
//!   one alone if cancelled while the very first cycle's rear anchor was still filling,
//!   before any front anchor had gone on);
//! - at the end plate: the tips touch it while extending, when the front anchor is vented by
//!   design, and the gait backs the extender off and holds on the rear anchor alone. The
//!   front anchor stays vented because the insertion's pushes must move the front: the
//!   extender pushes the tips against the plate from the rear anchor, and the insertion's
//!   model of the tip advance (extender plus twister length) assumes exactly that.
//!
//! After the prongs are in ([`Mode::Done`]) everything stays where it is: the rear anchor
//! on, the twister at the angle that found the holes, the extender at its push (vented if
//! the twist alone put the prongs in), the front anchor vented. A cancelled insertion backs
//! the extender off and vents the twister, the rear anchor holding.
//!
//! Distances in the gait ([`Status::distance_estimate_m`], [`Outcome::distance_m`], the
//! outcome messages) are the model's estimate, and the messages say so: the sum of the
//! strokes the model gives at the extender pressure each extension settled at (an extension
//! cut short by the plate is not counted). What the worm really moved is the rig's to tell
//! (a simulated plant's truth).

use crate::config::{GaitConfig, GaitMode, Role, SegmentSpec, SupplyLine};
use crate::fault::Fault;
use crate::plan::{CrawlThresholds, Plan, PlanError, crawl_thresholds, plan};
use softworm_hal::{Command, MAX_CHANNELS, Sample};
use softworm_model::orifice::{GAS_CONSTANT_J_PER_KG_K, Orifice, limit};
use softworm_model::{Characteristic, Effects, LeakState, Target, WallState};
use std::f64::consts::PI;

/// Operator requests.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Request {
    /// Start walking from the vented state: crawl to the end plate, then insert (the whole
    /// autonomous run of `sim tube-run`).
    Start,
    /// Hold every set-point where it is and stop the phase clocks.
    Pause,
    /// Continue after a pause.
    Resume,
    /// Vent everything and stop.
    Stop,
    /// A crawl goal: from the vented state or from a hold, crawl until `cycles` more cycles
    /// (0 = no limit) or `distance_m` more distance (0 = no limit, the model's estimate) or
    /// the end plate, then hold: both anchors on and the extender vented after a distance or
    /// cycle count; at the plate the rear anchor on, the front anchor and the extender vented
    /// (the front free for the insertion's pushes).
    Crawl {
        /// Cycles to do (0 = no limit).
        cycles: u32,
        /// Distance to cover (m; 0 = no limit).
        distance_m: f64,
    },
    /// An insert goal: at the end plate (after a crawl goal reached it), twist and push until
    /// the prongs are in, trying angles within `tolerance_rad` of `hole_angle_rad`.
    Insert {
        /// Believed hole angle relative to the prongs (rad).
        hole_angle_rad: f64,
        /// The true angle lies within this of the belief (rad).
        tolerance_rad: f64,
    },
    /// End the running goal at a safe state: a crawl completes its cycle and holds with both
    /// anchors on and the extender vented (the rear anchor alone if cancelled before the
    /// first cycle's front anchor went on; at the plate, if it reaches it meanwhile, as a
    /// crawl ending there); an insertion backs the extender off and vents the twister, the
    /// rear anchor holding.
    Cancel,
    /// Forget a fault: back to the vented, stopped state (not if the gait cannot be planned).
    ClearFaults,
    /// Hold one segment at a pressure by hand (Pa). Only while no goal runs; out of range is
    /// refused, never clamped.
    SetPressure {
        /// Which segment.
        role: Role,
        /// Gauge pressure (Pa).
        pressure_pa: f64,
    },
    /// Vent one segment by hand.
    VentSegment(Role),
}

/// Why a request was not taken, in words that say what to do.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Refused(pub String);

/// What a goal was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Operation {
    /// `Request::Start`: crawl to the plate and insert.
    Auto,
    /// `Request::Crawl`.
    Crawl,
    /// `Request::Insert`.
    Insert,
}

/// How the last goal ended (taken once with [`Controller::take_outcome`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Which goal.
    pub operation: Operation,
    /// It reached its aim.
    pub success: bool,
    /// It was cancelled.
    pub canceled: bool,
    /// Cycles done during the goal.
    pub cycles: u32,
    /// Distance covered during the goal (m): the model's estimate
    /// ([`Status::distance_estimate_m`]).
    pub distance_m: f64,
    /// Twist attempts during the goal.
    pub attempts: u32,
    /// Why it ended.
    pub message: String,
}

/// Top-level mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Not started; everything vented.
    Idle,
    /// Walking or inserting.
    Running,
    /// Holding still on request.
    Paused,
    /// The prongs are in; pressures held.
    Done,
    /// Stopped on request; everything vented.
    Stopped,
    /// A fault was detected; everything vented.
    Faulted,
    /// A goal ended at a safe state, extender vented: both anchors on after a crawl's distance,
    /// cycles or cancel; the rear anchor alone at the end plate (front vented, free for the
    /// insertion) and after a cancelled insertion. Ready for the next goal.
    Holding,
    /// Segments held by hand ([`Request::SetPressure`]).
    Manual,
}

impl Mode {
    /// Lower-case name for telemetry.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Idle => "idle",
            Mode::Running => "running",
            Mode::Paused => "paused",
            Mode::Done => "done",
            Mode::Stopped => "stopped",
            Mode::Faulted => "faulted",
            Mode::Holding => "holding",
            Mode::Manual => "manual",
        }
    }
}

/// Where in the gait the controller is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Crawl cycle step 0..6.
    Crawl(u8),
    /// At the plate: vent the extender to back the prongs off.
    Backoff,
    /// Twist to an angle sure to miss the holes.
    CalibrationTwist,
    /// Push once to find where the plate is.
    CalibrationPush,
    /// Back off after the calibration push.
    CalibrationRetract,
    /// Twist to candidate angle k.
    Twist(u16),
    /// Push at candidate k.
    Push(u16),
    /// Back off after a miss at candidate k.
    Retract(u16),
    /// Prongs in.
    Inserted,
    /// A crawl cycle backward, step 0..6 (front anchor on, rear anchor off, extend, rear
    /// anchor on, front anchor off, retract), before a second calibration: the timed gait's
    /// search failed with the back-off having left the tips less than an insertion depth
    /// and its margin behind where they touched, which may have been the twister's face
    /// with the prongs already in.
    Withdraw(u8),
}

/// How many [`Stage::code`]s there are (one past the largest).
pub const STAGE_CODES: usize = 20;

impl Stage {
    /// Short name for telemetry and plots.
    pub fn name(&self) -> &'static str {
        match self {
            Stage::Crawl(0) => "rear anchor on",
            Stage::Crawl(1) => "front anchor off",
            Stage::Crawl(2) => "extend",
            Stage::Crawl(3) => "front anchor on",
            Stage::Crawl(4) => "rear anchor off",
            Stage::Crawl(_) => "retract",
            Stage::Backoff => "back off",
            Stage::CalibrationTwist => "calibration twist",
            Stage::CalibrationPush => "calibration push",
            Stage::CalibrationRetract => "calibration retract",
            Stage::Twist(_) => "twist",
            Stage::Push(_) => "push",
            Stage::Retract(_) => "retract (insert)",
            Stage::Inserted => "inserted",
            Stage::Withdraw(0) => "withdraw: front anchor on",
            Stage::Withdraw(1) => "withdraw: rear anchor off",
            Stage::Withdraw(2) => "withdraw: extend",
            Stage::Withdraw(3) => "withdraw: rear anchor on",
            Stage::Withdraw(4) => "withdraw: front anchor off",
            Stage::Withdraw(_) => "withdraw: retract",
        }
    }

    /// A representative stage for a [`Stage::code`] (candidate indices are lost).
    pub fn from_code(code: u8) -> Stage {
        match code {
            0..=5 => Stage::Crawl(code),
            6 => Stage::Backoff,
            7 => Stage::CalibrationTwist,
            8 => Stage::CalibrationPush,
            9 => Stage::CalibrationRetract,
            10 => Stage::Twist(0),
            11 => Stage::Push(0),
            12 => Stage::Retract(0),
            14..=19 => Stage::Withdraw(code - 14),
            _ => Stage::Inserted,
        }
    }

    /// A small integer per stage kind, for plotting the phase against time.
    pub fn code(&self) -> u8 {
        match *self {
            Stage::Crawl(i) => i,
            Stage::Backoff => 6,
            Stage::CalibrationTwist => 7,
            Stage::CalibrationPush => 8,
            Stage::CalibrationRetract => 9,
            Stage::Twist(_) => 10,
            Stage::Push(_) => 11,
            Stage::Retract(_) => 12,
            Stage::Inserted => 13,
            Stage::Withdraw(k) => 14 + k.min(5),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Goal {
    Vent,
    Hold(f64),
}

#[derive(Clone, Copy, Debug)]
struct Action {
    role: Role,
    goal: Goal,
    /// Completes early when the prong contact switch closes.
    until_contact: bool,
    started_s: f64,
    start_meas_pa: f64,
    settled_since_s: Option<f64>,
}

#[derive(Clone, Debug)]
struct Channel {
    name: String,
    channel: usize,
    max_pa: f64,
    rate_pa_per_s: f64,
    length_m: f64,
    /// The believed pneumatic lag of the segment behind its manifold (s; a calibrated
    /// `pneumatic_lag`, 0 by default): the gait leads its set-point
    /// ([`LAG_LEAD_GAIN`]) and a phase waits for the believed actuator pressure
    /// ([`LAG_SETTLED_PA`]).
    lag_time_s: f64,
    /// The believed gauge (a calibrated `sensor_offset`: it reads `gain p + offset`; 0 and 1
    /// by default): every reading is turned back into the manifold's pressure on arrival,
    /// so the plant, the virtual board and a board are all read the same way.
    sensor_offset_pa: f64,
    sensor_gain: f64,
    /// The believed effects on the wall (a calibrated leak, relaxation or modulus drift;
    /// only those fields set, none by default): the model's own leak and wall stages are
    /// stepped on the samples to give `wall_pa`, and the gait aims the wall's
    /// load, not the gauge, at its targets.
    wall_effects: Effects,
    /// `wall_effects` has anything on (else the wall is the actuator's pressure).
    wall_on: bool,
    /// The believed leak's deficit, stepped as the plant's (refilled by a new command).
    leak: LeakState,
    /// The believed wall's relaxation memory and drift.
    wall: WallState,
    /// The load the wall feels as the belief has it (Pa): the actuator's pressure less the
    /// leak's deficit plus the relaxed load.
    wall_pa: f64,
    /// The believed drift's factor on the modulus at the last sample (1 + r t).
    modulus_factor: f64,
    /// The set-point and vent state last sent, to tell a new command (which refills a
    /// leaking actuator, as the model has it) the way the regulator sees it.
    sent_pa: f64,
    sent_vented: bool,
    /// A new command went out since the last sample: the next leak step refills.
    refill_pending: bool,
    /// The last command held a relaxing segment's vent at `RELAX_VENT_FLOOR_PA`.
    floored: bool,
    /// The top-up's set-point offset: toggled between 0 and `-LEAK_TOPUP_STEP_PA` to give
    /// the regulator a new command once the believed deficit passes `LEAK_TOPUP_PA`.
    topup_pa: f64,
    /// The manifold pressure the gait aims at for the goal now (Pa): the target itself,
    /// or with wall effects the pressure that puts the believed wall at the target (before
    /// any lag lead or top-up). What a held segment's gauge is checked against.
    aim_pa: f64,
    /// The wall load wanted now (Pa): the goal's model pressure converted to the believed
    /// modulus at this time (the goal itself without a drift).
    wall_target_pa: f64,
    /// The actuator's pressure as the belief has it: the reading through the believed lag
    /// (the model's lag stage, stepped on the samples' times); the reading when no lag.
    actuator_pa: f64,
    /// The supply line's time constant the timed gait reads the actuator through (s).
    line_time_s: f64,
    /// ... while it vents (s).
    vent_time_s: f64,
    /// The reading through the supply line's lag (Pa): the actuator's pressure as the timed
    /// gait has it when no pneumatic lag is believed.
    line_est_pa: f64,
    /// The supply line's flow, where the rig gives the line ([`GaitConfig::supply_lines`]).
    line: Option<LineFlow>,
    /// The cavity's pressure as that flow fills and drains it from the measured manifold
    /// (Pa, gauge; the reading where no line is given).
    cavity_est_pa: f64,
    meas_pa: Option<f64>,
    filt_pa: f64,
    last_valid_s: f64,
    last_time_s: Option<f64>,
    identical: u32,
    /// Consecutive readings above the over-pressure threshold.
    over_readings: u32,
    goal: Goal,
    held: bool,
    below_since_s: Option<f64>,
    cmd_pa: f64,
}

impl Channel {
    /// The actuator's pressure as the timed gait judges it: through a believed pneumatic
    /// lag, else through the supply line's.
    fn timed_actuator_pa(&self) -> f64 {
        if self.lag_time_s > 0.0 {
            self.actuator_pa
        } else {
            self.line_est_pa
        }
    }

    /// The actuator's pressure as the timed gait reads the model at it: through a believed
    /// pneumatic lag; else, where the rig gives the supply line, as its flow fills the
    /// cavity; else through the line's first-order lag. The lag's constants are fitted so
    /// that a phase never ends before the cavity gets there: right for ending a phase,
    /// ahead of or behind the cavity in between (a push that touched the plate read 57 kPa
    /// by the lag for a 32 kPa cavity). The flow follows the cavity itself, which is what
    /// the tips' advance at a contact needs.
    fn model_cavity_pa(&self) -> f64 {
        if self.lag_time_s > 0.0 {
            self.actuator_pa
        } else if self.line.is_some() {
            self.cavity_est_pa
        } else {
            self.line_est_pa
        }
    }
}

/// A supply line's flow into the cavity's gas, as the controller integrates it from the
/// measured manifold pressure: [`SupplyLine`] with its constants folded.
#[derive(Clone, Copy, Debug)]
struct LineFlow {
    orifice: Orifice,
    volume_m3: f64,
    /// `1 / (R T)` (kg/J).
    inv_rt: f64,
    atmosphere_pa: f64,
}

/// The line's integration step (s): the plant's sub-step, far below the lines' 30-120 ms.
const LINE_STEP_S: f64 = 2.5e-4;

impl LineFlow {
    fn new(l: &SupplyLine) -> Self {
        Self {
            orifice: Orifice::new(l.conductance_m3_per_s_pa, l.critical_ratio, l.temperature_k),
            volume_m3: l.volume_m3,
            inv_rt: 1.0 / (GAS_CONSTANT_J_PER_KG_K * l.temperature_k),
            atmosphere_pa: l.atmosphere_pa,
        }
    }

    /// The cavity's gauge pressure `dt_s` after `cavity_pa`, the manifold held at
    /// `manifold_pa` (gauge) meanwhile: the ISO 6358 flow into the line's and the cavity's
    /// gas capacity, `(V_line + V(p) + p_abs dV/dp) / (R T)`, the cavity's from the model.
    /// Bounded work: at most 400 steps (0.1 s) whatever the gap between samples.
    fn step(
        &self,
        model: Option<&Characteristic>,
        manifold_pa: f64,
        cavity_pa: f64,
        dt_s: f64,
    ) -> f64 {
        let atm = self.atmosphere_pa;
        let pm = manifold_pa.max(-atm * 0.99) + atm;
        let n = (dt_s / LINE_STEP_S).ceil().clamp(1.0, 400.0);
        let h = dt_s.min(0.1) / n;
        let mut p = cavity_pa;
        for _ in 0..n as usize {
            let (v, dv) = model
                .and_then(|m| m.interpolate(p.max(0.0)))
                .map_or((0.0, 0.0), |i| (i.cavity_volume_m3, i.compliance_m3_per_pa));
            let cap = (self.volume_m3 + v + (p + atm) * dv.max(0.0)) * self.inv_rt;
            if cap.is_nan() || cap <= 0.0 {
                return manifold_pa;
            }
            let q = limit(self.orifice.flow(pm, p + atm), pm - (p + atm), h / cap);
            p += h * q / cap;
        }
        p
    }
}

/// Lead on a segment with a believed pneumatic lag, while the gait runs: the set-point
/// is `t + K (t - p_a)`, `p_a` the believed actuator pressure behind the lag (within the
/// segment's limit and rate), so the actuator approaches the target with `tau / (1 + K)`
/// instead of `tau`. (Venting cannot lead: the manifold cannot go below atmosphere.)
pub const LAG_LEAD_GAIN: f64 = 3.0;

/// A phase on a segment with a believed pneumatic lag ends once the believed actuator
/// pressure is this close to its target (Pa), the reading in band: the actuator's last
/// creep would otherwise move the worm while the next anchor grips (0.5 kPa is about
/// 0.06 mm of the worm's extender at 60 kPa or at rest).
pub const LAG_SETTLED_PA: f64 = 500.0;

/// A phase on a segment with believed wall effects (leak, relaxation, drift) ends once the
/// believed wall load is this close to its target (Pa), beyond what the reading's own
/// error from the aim says, and a vent once the relaxed load left on the wall is below
/// it: as for a lag, a wall still creeping moves the worm while the next anchor grips.
pub const WALL_SETTLED_PA: f64 = 500.0;

/// The manifold pressure a gait's vent holds on a segment with a believed relaxation while
/// its wall recovers (Pa), until the relaxed load is within [`WALL_SETTLED_PA`] of what
/// the floor itself leaves: the plant's segment pulls the worm with its end cap's gas
/// force, so a recovering wall with no gas behind it stalls against the drag (holding 1.5
/// kPa, 0.04 N on the 3 mm bore, the 5.9 mm strokes fell to 4.7 mm in the tube's bend,
/// where the tether pulls back hardest); 5 kPa, 0.14 N, keeps them.
pub const RELAX_VENT_FLOOR_PA: f64 = 5e3;

/// A leaking segment's set-point is given anew (a top-up) once the believed deficit passes
/// this (Pa): the model, and the plant, take a new command as the regulator refilling the
/// actuator. Half of [`WALL_SETTLED_PA`], so a settling phase is not cut by the leak.
pub const LEAK_TOPUP_PA: f64 = 250.0;

/// The set-point step of a top-up (Pa): above the model's 1 Pa hold tolerance, far below
/// anything the wall notices.
pub const LEAK_TOPUP_STEP_PA: f64 = 5.0;

/// The timed gait's lead on the extender (see [`LAG_LEAD_GAIN`] for the anchors').
pub const TIMED_STROKE_LEAD_GAIN: f64 = 0.5;

/// The timed gait pre-fills the anchor that goes on next to this far below its contact
/// onset (Pa): clear of the wall (about 0.3 mm of radius on the default anchor) whatever
/// the reading's noise.
pub const PREFILL_BELOW_ONSET_PA: f64 = 5e3;

/// The rear anchor's grip point (the tether's rear end plus half the anchor's length) that
/// moved back by more than this while it held (m) is a slip:
/// twice what the plant counts as one (0.1 mm), twenty times the simulated tether
/// encoder's resolution; the default run's grip points stay within 0.02 mm of where they
/// went on.
pub const SLIP_DETECT_M: f64 = 2e-4;

/// The timed gait's back-off levels after detected slips: at the first the anchors fill to
/// the plan's pressure (the insertion's grip) and the other anchor lets go only once it is
/// there; at the second, to their limit (less two settle bands).
pub const MAX_BACKOFF: u8 = 2;

/// Largest number of twist angles tried at the plate.
pub const MAX_CANDIDATES: usize = 64;

/// Most backward crawl cycles ([`Stage::Withdraw`]) before a calibration: enough for an
/// insertion depth and its margin at the shortest stroke the plan takes.
pub const MAX_WITHDRAW_CYCLES: u8 = 8;

/// A withdrawal this close to what is needed is enough (m): a tenth of a millimetre, within
/// the model's reach of the tips.
const WITHDRAW_SLACK_M: f64 = 1e-4;

/// What the controller reports about itself.
#[derive(Clone, Debug, PartialEq)]
pub struct Status {
    /// Mode.
    pub mode: Mode,
    /// Stage.
    pub stage: Stage,
    /// Completed crawl cycles.
    pub cycles: u32,
    /// Distance crawled, the model's estimate (m): the sum of the strokes the model gives at
    /// the extender pressure each extension settled at (one cut short by the plate is not
    /// counted).
    pub distance_estimate_m: f64,
    /// The fault, if any.
    pub fault: Option<Fault>,
    /// The controller believes the prongs are in.
    pub inserted: bool,
    /// Twist angles tried at the plate.
    pub attempts: u32,
    /// The running goal, if any.
    pub operation: Option<Operation>,
    /// The tips have touched the end plate (the insertion can begin).
    pub at_plate: bool,
    /// Slips seen on the rig's tether encoder (the rear anchor's grip point went back while
    /// it held; one per stage it goes on in); always 0 on a rig without one.
    pub slips_detected: u32,
    /// How far the timed gait has backed off after slips (0 none, [`MAX_BACKOFF`] at most).
    pub backoff: u8,
}

/// The gait controller. Pure: call [`Controller::step`] every control period with the time
/// and the newest sample; send the command it returns.
#[derive(Clone, Debug)]
pub struct Controller {
    /// What it was built from (for a recording that replays it).
    built_from: crate::config::Setup,
    gait: GaitConfig,
    plan: Option<Plan>,
    /// What the crawl needs, from the model (the timed gait ends its phases on it).
    thresholds: Option<CrawlThresholds>,
    chars: Vec<Characteristic>,
    ch: Vec<Channel>,
    mode: Mode,
    stage: Stage,
    action: Option<Action>,
    last_now_s: Option<f64>,
    paused_at_s: Option<f64>,
    cycles: u32,
    distance_m: f64,
    fault: Option<Fault>,
    tip_contact: bool,
    /// The contact switch closed since the last control step (a rising edge: the motion
    /// was free until then, so the model's tip advance is where the tips are).
    contact_rose: bool,
    /// The contact switch opened since the last control step.
    contact_fell: bool,
    /// In the current twist stage the tips were pressed on the plate (a rising edge).
    pressed_in_twist: bool,
    /// The tips were pressed on the plate during a twist and then dropped: the prongs are
    /// in the holes, only the push home remains.
    in_holes: bool,
    /// The plate's reference (`tip_ref_m`) has been measured in this insertion.
    ref_set: bool,
    supply_pa: Option<f64>,
    /// The rear end's position from the rig's tether encoder (m), if it has one.
    travel_m: Option<f64>,
    /// The rear anchor's grip point when it went on to hold the body, by the tether and
    /// the model's length (m): see [`SLIP_DETECT_M`].
    rear_grip_ref_m: Option<f64>,
    slips_detected: u32,
    /// The stage (and cycle) the last slip was seen in: a slide that goes on within one
    /// stage is one slip, however many times [`SLIP_DETECT_M`] it goes back.
    slip_stage: Option<(Stage, u32)>,
    backoff: u8,
    /// A slip was seen: the back-off rises when the next crawl cycle begins (a level never
    /// changes within a cycle, whose plate rules follow the timing it began with).
    backoff_pending: bool,
    /// Consecutive supply readings below the minimum.
    supply_low_readings: u32,
    touch_pa: f64,
    /// Where the tips met the plate at the crawl's end, as the insertion's tip advance
    /// (extender plus twister by the model, the front anchor vented): the plate's place
    /// before any push has measured it.
    touch_tip_m: f64,
    /// How far backward crawl cycles have walked the body back since the touch (m, by the
    /// model): the insertion's pushes must go that much further.
    withdrawn_m: f64,
    /// Backward cycles made since the touch.
    withdraw_cycles: u8,
    /// The search failed with the tips possibly left in the holes: walking back before a
    /// second calibration and search (once per insertion).
    withdrawing: bool,
    retried: bool,
    /// The extender's pressure for the backward cycle under way (Pa).
    withdraw_pa: f64,
    /// The backward cycle's extension by the model, taken when it settled (m).
    withdraw_step_m: f64,
    push_pa: f64,
    tip_ref_m: f64,
    cal_twist_pa: f64,
    candidates: [f64; MAX_CANDIDATES],
    n_candidates: usize,
    attempts: u32,
    operation: Option<Operation>,
    /// Hold after the next "rear anchor on" (crawl) or back-off (insert) settles.
    hold_requested: bool,
    cancel_requested: bool,
    at_plate: bool,
    goal_cycles: u32,
    goal_distance_m: f64,
    goal_start_cycles: u32,
    goal_start_distance_m: f64,
    goal_start_attempts: u32,
    outcome: Option<Outcome>,
}

impl Controller {
    /// Builds the controller and plans its pressures from the model. A plan that cannot be
    /// made (e.g. the tube is too wide to anchor in) leaves the controller faulted with the
    /// explanation: it then only ever vents.
    pub fn new(segments: &[SegmentSpec], gait: GaitConfig) -> Self {
        let mut ch: Vec<Channel> = Role::ALL
            .iter()
            .map(|r| {
                let s = segments.iter().find(|s| s.role == *r);
                Channel {
                    name: s.map_or_else(|| r.name().to_string(), |s| s.name.clone()),
                    channel: s.map_or(usize::MAX, |s| s.channel),
                    max_pa: s.map_or(0.0, |s| s.max_pressure_pa),
                    rate_pa_per_s: s.map_or(0.0, |s| s.max_rate_pa_per_s),
                    length_m: s.map_or(0.0, |s| s.actuator.geometry.length_m),
                    lag_time_s: s.map_or(0.0, |s| s.actuator.effects.lag_time_s),
                    sensor_offset_pa: s.map_or(0.0, |s| s.actuator.effects.sensor_offset_pa),
                    sensor_gain: s.map_or(1.0, |s| s.actuator.effects.sensor_gain),
                    wall_effects: s
                        .map_or(Effects::default(), |s| wall_effects(&s.actuator.effects)),
                    wall_on: s.is_some_and(|s| !wall_effects(&s.actuator.effects).is_nominal()),
                    leak: LeakState::default(),
                    wall: WallState::default(),
                    wall_pa: 0.0,
                    modulus_factor: 1.0,
                    sent_pa: 0.0,
                    sent_vented: true,
                    refill_pending: false,
                    floored: false,
                    topup_pa: 0.0,
                    aim_pa: 0.0,
                    wall_target_pa: 0.0,
                    actuator_pa: 0.0,
                    line_time_s: gait.line_time_s[r.index()],
                    vent_time_s: if gait.vent_time_s[r.index()] > 0.0 {
                        gait.vent_time_s[r.index()]
                    } else {
                        gait.line_time_s[r.index()]
                    },
                    line_est_pa: 0.0,
                    line: gait.supply_lines[r.index()].as_ref().map(LineFlow::new),
                    cavity_est_pa: 0.0,
                    meas_pa: None,
                    filt_pa: 0.0,
                    last_valid_s: 0.0,
                    last_time_s: None,
                    identical: 0,
                    over_readings: 0,
                    goal: Goal::Vent,
                    held: false,
                    below_since_s: None,
                    cmd_pa: 0.0,
                }
            })
            .collect();
        let (plan, chars, mut fault) = match plan(segments, &gait) {
            Ok((p, c)) => (Some(p), c, None),
            Err(e) => (None, Vec::new(), Some(Fault::Plan(e.to_string()))),
        };
        // The timed gait needs the crawl's thresholds; the sequential one does not ask.
        // ... and each crawling segment's line lag, or it would read a manifold's pressure
        // as the actuator's and end its phases early.
        let unlagged = [Role::RearAnchor, Role::Extender, Role::FrontAnchor]
            .into_iter()
            .find(|r| {
                gait.line_time_s[r.index()] <= 0.0
                    && segments
                        .iter()
                        .find(|s| s.role == *r)
                        .is_some_and(|s| s.actuator.effects.lag_time_s <= 0.0)
            });
        let thresholds = match (&plan, gait.mode) {
            (Some(_), GaitMode::Timed) if unlagged.is_some() => {
                fault = Some(Fault::Plan(format!(
                    "the timed gait reads each actuator through its supply line, and the {}'s \
                     lag is not known: give gait.line_time_ms (a step test on the rig, or \
                     the calibration's pneumatic_lag), or use gait.mode = \"sequential\"",
                    unlagged.map_or("", Role::name)
                )));
                None
            }
            (Some(p), GaitMode::Timed) => match crawl_thresholds(p, &chars, segments, &gait) {
                Ok(t) => Some(t),
                Err(e) => {
                    fault = Some(Fault::Plan(format!("the timed gait: {e}")));
                    None
                }
            },
            _ => None,
        };
        for c in &mut ch {
            c.goal = Goal::Vent;
        }
        let mut ctl = Self {
            built_from: crate::config::Setup {
                segments: segments.to_vec(),
                gait: gait.clone(),
            },
            mode: if fault.is_some() {
                Mode::Faulted
            } else {
                Mode::Idle
            },
            plan: if thresholds.is_none() && gait.mode == GaitMode::Timed {
                None
            } else {
                plan
            },
            gait,
            thresholds,
            chars,
            ch,
            stage: Stage::Crawl(0),
            action: None,
            last_now_s: None,
            paused_at_s: None,
            cycles: 0,
            distance_m: 0.0,
            fault,
            tip_contact: false,
            contact_rose: false,
            contact_fell: false,
            pressed_in_twist: false,
            in_holes: false,
            ref_set: false,
            supply_pa: None,
            travel_m: None,
            rear_grip_ref_m: None,
            slips_detected: 0,
            slip_stage: None,
            backoff: 0,
            backoff_pending: false,
            supply_low_readings: 0,
            touch_pa: 0.0,
            touch_tip_m: 0.0,
            withdrawn_m: 0.0,
            withdraw_cycles: 0,
            withdrawing: false,
            retried: false,
            withdraw_pa: 0.0,
            withdraw_step_m: 0.0,
            push_pa: 0.0,
            tip_ref_m: 0.0,
            cal_twist_pa: 0.0,
            candidates: [0.0; MAX_CANDIDATES],
            n_candidates: 0,
            attempts: 0,
            operation: None,
            hold_requested: false,
            cancel_requested: false,
            at_plate: false,
            goal_cycles: 0,
            goal_distance_m: 0.0,
            goal_start_cycles: 0,
            goal_start_distance_m: 0.0,
            goal_start_attempts: 0,
            outcome: None,
        };
        if ctl.plan.is_some()
            && let Err(e) = ctl.plan_twists()
        {
            ctl.fault = Some(Fault::Plan(e));
            ctl.mode = Mode::Faulted;
        }
        ctl
    }

    /// The pressures planned from the model (None if planning failed).
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    /// Why planning failed, if it did.
    pub fn plan_error(segments: &[SegmentSpec], gait: &GaitConfig) -> Option<PlanError> {
        plan(segments, gait).err()
    }

    /// Current status.
    pub fn status(&self) -> Status {
        Status {
            mode: self.mode,
            stage: self.stage,
            cycles: self.cycles,
            distance_estimate_m: self.distance_m,
            fault: self.fault.clone(),
            inserted: self.stage == Stage::Inserted,
            attempts: self.attempts,
            operation: self.operation,
            at_plate: self.at_plate,
            slips_detected: self.slips_detected,
            backoff: self.backoff,
        }
    }
    /// Slips seen on the tether encoder so far (see [`Status::slips_detected`]).
    pub fn slips_detected(&self) -> u32 {
        self.slips_detected
    }

    /// The back-off level (see [`Status::backoff`]).
    pub fn backoff(&self) -> u8 {
        self.backoff
    }

    /// The fault, if any (without cloning it: [`Controller::status`] clones).
    pub fn fault(&self) -> Option<&Fault> {
        self.fault.as_ref()
    }

    /// Completed crawl cycles.
    pub fn cycles(&self) -> u32 {
        self.cycles
    }

    /// Twist angles tried at the plate.
    pub fn attempts(&self) -> u32 {
        self.attempts
    }

    /// Distance crawled by the model's estimate (m).
    pub fn distance_estimate_m(&self) -> f64 {
        self.distance_m
    }

    /// The running goal, if any.
    pub fn operation(&self) -> Option<Operation> {
        self.operation
    }

    /// The controller believes the prongs are in.
    pub fn inserted(&self) -> bool {
        self.stage == Stage::Inserted
    }

    /// The tips have touched the end plate.
    pub fn at_plate(&self) -> bool {
        self.at_plate
    }

    /// A fault found outside the controller (the rig vented on its own, refused a command,
    /// the control loop stalled): vents everything and ends any goal, as a fault of its own
    /// does. Ignored when already faulted (the first fault is the one kept).
    pub fn fault_from_outside(&mut self, f: Fault) {
        if self.mode != Mode::Faulted {
            self.enter_fault(f);
        }
    }

    /// How the last goal ended, once: `None` until a goal ends, and after it was taken.
    pub fn take_outcome(&mut self) -> Option<Outcome> {
        self.outcome.take()
    }

    /// The model's shape of a role's segment at a pressure (from the planned tables), for
    /// telemetry: `None` before a plan exists.
    pub fn predict(&self, role: Role, pressure_pa: f64) -> Option<softworm_model::Interpolated> {
        let c = self.chars.get(role.index())?;
        c.interpolate(pressure_pa.clamp(0.0, self.ch[role.index()].max_pa))
    }

    /// The gait configuration in force.
    pub fn gait(&self) -> &GaitConfig {
        &self.gait
    }

    /// A segment's pressure limit (Pa).
    pub fn limit_pa(&self, role: Role) -> f64 {
        self.ch[role.index()].max_pa
    }

    /// The segments and gait configuration it was built from ([`Controller::new`]'s
    /// arguments; an adopted plan does not change them).
    pub fn built_from(&self) -> &crate::config::Setup {
        &self.built_from
    }

    /// Takes over the plan, tables, gait configuration and segment limits of `other` (a
    /// controller built, and so planned, elsewhere: planning takes milliseconds, which a
    /// real-time loop should not spend). Refused while a goal runs.
    pub fn adopt_plan(&mut self, other: &Controller) -> Result<(), Refused> {
        if matches!(self.mode, Mode::Running | Mode::Paused) {
            return Err(Refused(
                "a gait goal is running: cancel it, then change the gait".into(),
            ));
        }
        if other.plan.is_none() {
            return Err(Refused(
                other
                    .fault
                    .as_ref()
                    .map_or("the gait cannot be planned".into(), |f| f.to_string()),
            ));
        }
        self.gait = other.gait.clone();
        self.plan = other.plan;
        self.chars = other.chars.clone();
        for (c, o) in self.ch.iter_mut().zip(&other.ch) {
            c.max_pa = o.max_pa;
            c.rate_pa_per_s = o.rate_pa_per_s;
        }
        self.candidates = other.candidates;
        self.n_candidates = other.n_candidates;
        self.cal_twist_pa = other.cal_twist_pa;
        Ok(())
    }

    fn arm_monitors(&mut self, now_s: f64) {
        for c in &mut self.ch {
            c.last_valid_s = c.last_valid_s.max(now_s);
            c.below_since_s = None;
        }
    }

    fn begin_goal(&mut self, op: Operation) {
        self.operation = Some(op);
        // A goal starts from a hold or from vented: where the anchors gripped before is
        // not known to have been kept.
        self.rear_grip_ref_m = None;
        self.slip_stage = None;
        self.hold_requested = false;
        self.cancel_requested = false;
        self.goal_start_cycles = self.cycles;
        self.goal_start_distance_m = self.distance_m;
        self.goal_start_attempts = self.attempts;
        self.outcome = None;
    }

    fn end_goal(&mut self, success: bool, message: String) {
        if let Some(op) = self.operation.take() {
            self.outcome = Some(Outcome {
                operation: op,
                success,
                canceled: self.cancel_requested,
                cycles: self.cycles - self.goal_start_cycles,
                distance_m: self.distance_m - self.goal_start_distance_m,
                attempts: self.attempts - self.goal_start_attempts,
                message,
            });
        }
        self.hold_requested = false;
        self.cancel_requested = false;
    }

    /// Handles a request, saying why when it cannot be taken.
    pub fn try_request(&mut self, r: Request, now_s: f64) -> Result<(), Refused> {
        let busy = || Refused("a gait goal is running: cancel it (or stop) first".to_string());
        let faulted = |s: &Self| {
            Refused(format!(
                "faulted ({}): clear faults first",
                s.fault.as_ref().map_or(String::new(), |f| f.to_string())
            ))
        };
        match r {
            Request::Start | Request::Pause | Request::Resume => {
                let before = self.mode;
                self.request(r, now_s);
                if before == self.mode {
                    return Err(Refused(format!(
                        "{r:?} does nothing while {}",
                        self.mode.name()
                    )));
                }
                Ok(())
            }
            Request::Stop => {
                self.request(r, now_s);
                Ok(())
            }
            Request::Crawl { cycles, distance_m } => {
                if !(distance_m.is_finite() && distance_m >= 0.0) {
                    return Err(Refused(format!(
                        "crawl distance must be a finite number >= 0 m, got {distance_m}"
                    )));
                }
                match self.mode {
                    Mode::Running | Mode::Paused => return Err(busy()),
                    Mode::Faulted => return Err(faulted(self)),
                    Mode::Manual => {
                        return Err(Refused(
                            "segments are held by hand: vent first, then crawl".into(),
                        ));
                    }
                    Mode::Done => {
                        return Err(Refused(
                            "the prongs are in: vent (or stop) before crawling again".into(),
                        ));
                    }
                    _ => {}
                }
                if self.at_plate {
                    return Err(Refused(
                        "the tips are at the end plate: insert, or vent to start over".into(),
                    ));
                }
                if self.plan.is_none() {
                    return Err(faulted(self));
                }
                let from_hold = self.mode == Mode::Holding;
                self.begin_goal(Operation::Crawl);
                self.goal_cycles = cycles;
                self.goal_distance_m = distance_m;
                self.mode = Mode::Running;
                self.arm_monitors(now_s);
                // From a hold the rear anchor is already on: go on with the cycle.
                self.stage = if from_hold {
                    Stage::Crawl(1)
                } else {
                    Stage::Crawl(0)
                };
                self.begin_stage(now_s);
                Ok(())
            }
            Request::Insert {
                hole_angle_rad,
                tolerance_rad,
            } => {
                if !(hole_angle_rad.is_finite()
                    && tolerance_rad.is_finite()
                    && (0.0..=std::f64::consts::FRAC_PI_2).contains(&tolerance_rad))
                {
                    return Err(Refused(format!(
                        "hole angle must be finite and its tolerance 0 to 90 deg, got {:.1} +- {:.1} deg",
                        hole_angle_rad.to_degrees(),
                        tolerance_rad.to_degrees()
                    )));
                }
                match self.mode {
                    Mode::Running | Mode::Paused => return Err(busy()),
                    Mode::Faulted => return Err(faulted(self)),
                    Mode::Holding if self.at_plate => {}
                    _ => {
                        return Err(Refused(
                            "the tips have not touched the end plate: crawl to it first".into(),
                        ));
                    }
                }
                let saved = (
                    self.gait.hole_offset_estimate_rad,
                    self.gait.hole_offset_tolerance_rad,
                );
                self.gait.hole_offset_estimate_rad = hole_angle_rad;
                self.gait.hole_offset_tolerance_rad = tolerance_rad;
                if let Err(e) = self.plan_twists() {
                    (
                        self.gait.hole_offset_estimate_rad,
                        self.gait.hole_offset_tolerance_rad,
                    ) = saved;
                    let _ = self.plan_twists();
                    return Err(Refused(e));
                }
                self.begin_goal(Operation::Insert);
                self.mode = Mode::Running;
                self.arm_monitors(now_s);
                if let Err(f) = self.begin_calibration(now_s) {
                    self.enter_fault(f);
                }
                Ok(())
            }
            Request::Cancel => {
                if !matches!(self.mode, Mode::Running | Mode::Paused) || self.operation.is_none() {
                    return Err(Refused("no gait goal is running".into()));
                }
                if self.mode == Mode::Paused {
                    self.request(Request::Resume, now_s);
                }
                self.cancel_requested = true;
                self.hold_requested = true;
                match self.stage {
                    // Inserting: back the extender off, let the twister go, then hold.
                    Stage::CalibrationTwist
                    | Stage::CalibrationPush
                    | Stage::CalibrationRetract
                    | Stage::Twist(_)
                    | Stage::Push(_)
                    | Stage::Retract(_) => {
                        let t = &mut self.ch[Role::Twister.index()];
                        t.goal = Goal::Vent;
                        t.held = false;
                        self.stage = Stage::Backoff;
                        self.begin_stage(now_s);
                    }
                    _ => {}
                }
                Ok(())
            }
            Request::ClearFaults => {
                if self.mode != Mode::Faulted {
                    return Err(Refused("no fault to clear".into()));
                }
                if self.plan.is_none() {
                    return Err(faulted(self));
                }
                self.fault = None;
                self.vent_all();
                self.mode = Mode::Stopped;
                self.at_plate = false;
                self.stage = Stage::Crawl(0);
                Ok(())
            }
            Request::SetPressure { role, pressure_pa } => {
                match self.mode {
                    Mode::Running | Mode::Paused => return Err(busy()),
                    Mode::Faulted => return Err(faulted(self)),
                    _ => {}
                }
                let c = &self.ch[role.index()];
                if c.channel >= MAX_CHANNELS {
                    return Err(Refused(format!("the worm has no {}", role.name())));
                }
                if !(pressure_pa.is_finite() && pressure_pa >= 0.0 && pressure_pa <= c.max_pa) {
                    return Err(Refused(format!(
                        "{}: {} kPa is out of range 0 to {:.1} kPa (its limit); nothing changed",
                        c.name,
                        if pressure_pa.is_finite() {
                            format!("{:.1}", pressure_pa / 1e3)
                        } else {
                            format!("{pressure_pa}")
                        },
                        c.max_pa / 1e3
                    )));
                }
                if !matches!(self.mode, Mode::Manual) {
                    self.arm_monitors(now_s);
                }
                let c = &mut self.ch[role.index()];
                c.goal = Goal::Hold(pressure_pa);
                c.held = false;
                self.mode = Mode::Manual;
                Ok(())
            }
            Request::VentSegment(role) => {
                match self.mode {
                    Mode::Running | Mode::Paused => return Err(busy()),
                    Mode::Faulted => return Ok(()),
                    _ => {}
                }
                let c = &mut self.ch[role.index()];
                c.goal = Goal::Vent;
                c.cmd_pa = 0.0;
                c.held = false;
                if self.ch.iter().all(|c| c.goal == Goal::Vent) {
                    if self.mode == Mode::Manual {
                        self.mode = Mode::Stopped;
                    }
                } else {
                    self.mode = Mode::Manual;
                }
                Ok(())
            }
        }
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Current stage.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// The set-point currently commanded for a role (Pa; 0 when vented).
    pub fn commanded_pa(&self, role: Role) -> f64 {
        self.ch[role.index()].cmd_pa
    }

    /// Applies an operator request at time `now_s`.
    ///
    /// Requests beyond start, pause, resume and stop go through [`Controller::try_request`],
    /// which says why one is refused; here a refusal is ignored.
    pub fn request(&mut self, r: Request, now_s: f64) {
        if !matches!(
            r,
            Request::Start | Request::Pause | Request::Resume | Request::Stop
        ) {
            let _ = self.try_request(r, now_s);
            return;
        }
        match (r, self.mode) {
            (Request::Start, Mode::Idle | Mode::Stopped) => {
                self.begin_goal(Operation::Auto);
                self.at_plate = false;
                self.mode = Mode::Running;
                for c in &mut self.ch {
                    c.last_valid_s = now_s;
                }
                self.stage = Stage::Crawl(0);
                self.begin_stage(now_s);
            }
            (Request::Pause, Mode::Running) => {
                self.mode = Mode::Paused;
                self.paused_at_s = Some(now_s);
            }
            (Request::Resume, Mode::Paused) => {
                // Phase clocks do not run while paused.
                let paused = now_s - self.paused_at_s.take().unwrap_or(now_s);
                if let Some(a) = &mut self.action {
                    a.started_s += paused;
                    a.settled_since_s = a.settled_since_s.map(|t| t + paused);
                }
                for c in &mut self.ch {
                    c.last_valid_s = c.last_valid_s.max(now_s - self.gait.sample_timeout_s * 0.5);
                    c.below_since_s = None;
                }
                self.mode = Mode::Running;
            }
            (
                Request::Stop,
                Mode::Running
                | Mode::Paused
                | Mode::Idle
                | Mode::Done
                | Mode::Holding
                | Mode::Manual
                | Mode::Stopped,
            ) => {
                self.end_goal(false, "stopped: everything vented".into());
                self.mode = Mode::Stopped;
                self.at_plate = false;
                self.stage = Stage::Crawl(0);
                self.vent_all();
            }
            _ => {}
        }
    }

    /// One control step: ingest the newest sample (if any) taken up to `now_s`, advance the
    /// gait, and return the command to send. Never commands a segment above its limit or
    /// faster than its rate.
    pub fn step(&mut self, now_s: f64, sample: Option<&Sample>) -> Command {
        let dt = self.last_now_s.map_or(0.0, |t| (now_s - t).clamp(0.0, 0.1));
        self.last_now_s = Some(now_s);
        if let Some(s) = sample {
            self.ingest(s, now_s);
            if self.mode == Mode::Running {
                self.watch_rear_grip();
            }
        }
        if matches!(
            self.mode,
            Mode::Running | Mode::Paused | Mode::Holding | Mode::Manual
        ) {
            if let Some(f) = self.monitor(now_s) {
                self.enter_fault(f);
            } else if self.mode == Mode::Running
                && let Err(f) = self.advance(now_s)
            {
                self.enter_fault(f);
            }
        }
        self.contact_rose = false;
        self.contact_fell = false;
        self.command(dt)
    }

    fn enter_fault(&mut self, f: Fault) {
        self.end_goal(false, format!("faulted: {f}"));
        self.at_plate = false;
        self.fault = Some(f);
        self.mode = Mode::Faulted;
        self.vent_all();
    }

    fn vent_all(&mut self) {
        self.action = None;
        for c in &mut self.ch {
            c.goal = Goal::Vent;
            c.cmd_pa = 0.0;
            c.held = false;
        }
    }

    fn ingest(&mut self, s: &Sample, now_s: f64) {
        self.contact_rose |= s.tip_contact && !self.tip_contact;
        self.contact_fell |= !s.tip_contact && self.tip_contact;
        self.tip_contact = s.tip_contact;
        self.supply_pa = s.supply_pa;
        self.travel_m = s.travel_m.filter(|t| t.is_finite());
        if let Some(sup) = s.supply_pa {
            self.supply_low_readings = if sup < self.gait.min_supply_pa {
                self.supply_low_readings.saturating_add(1)
            } else {
                0
            };
        }
        let tau = self.gait.monitor_filter_s;
        let over_margin_pa = self.gait.over_pressure_margin_pa;
        let chars = &self.chars;
        // Only the timed gait reads the line's flow (a controller keeps its mode).
        let timed = self.gait.mode == GaitMode::Timed;
        for (i, c) in self.ch.iter_mut().enumerate() {
            if c.channel >= MAX_CHANNELS {
                continue;
            }
            let Some(raw) = s.pressure_pa[c.channel].filter(|v| v.is_finite()) else {
                continue;
            };
            let v = (raw - c.sensor_offset_pa) / c.sensor_gain;
            // A real sensor is noisy: bit-identical repeats mean it has frozen. (An exact
            // zero is a clamped gauge reading at atmosphere and says nothing.)
            if c.meas_pa == Some(v) && raw != 0.0 {
                c.identical += 1;
            } else {
                c.identical = 0;
            }
            let dt = c.last_time_s.map_or(tau, |t| (s.time_s - t).max(0.0));
            let a = (dt / tau).min(1.0);
            c.filt_pa = if c.meas_pa.is_none() {
                v
            } else {
                c.filt_pa + a * (v - c.filt_pa)
            };
            c.over_readings = if v > c.max_pa + over_margin_pa {
                c.over_readings.saturating_add(1)
            } else {
                0
            };
            c.actuator_pa = match c.last_time_s {
                Some(t) if c.lag_time_s > 0.0 => {
                    let dt = (s.time_s - t).max(0.0);
                    v + (c.actuator_pa - v) * (-dt / c.lag_time_s).exp()
                }
                _ => v,
            };
            let line_tau = if v < c.line_est_pa {
                c.vent_time_s
            } else {
                c.line_time_s
            };
            c.line_est_pa = match c.last_time_s {
                Some(t) if line_tau > 0.0 => {
                    let dt = (s.time_s - t).max(0.0);
                    v + (c.line_est_pa - v) * (-dt / line_tau).exp()
                }
                _ => v,
            };
            c.cavity_est_pa = match (c.line.filter(|_| timed), c.last_time_s) {
                // The manifold's newest reading, held over the interval it ends.
                (Some(l), Some(t)) => {
                    l.step(chars.get(i), v, c.cavity_est_pa, (s.time_s - t).max(0.0))
                }
                _ => v,
            };
            if c.wall_on {
                let dt = c.last_time_s.map_or(0.0, |t| (s.time_s - t).max(0.0));
                let refill = std::mem::take(&mut c.refill_pending);
                let p_wall = c.leak.step(&c.wall_effects, dt, refill, c.actuator_pa);
                if c.last_time_s.is_none() {
                    c.wall.start(p_wall);
                }
                // The drift's time is the samples': the rig's run time, from which the
                // calibration's `modulus_scale` at t = 0 also counts.
                let load = c.wall.step(&c.wall_effects, dt, s.time_s, p_wall);
                c.wall_pa = load.pressure_pa;
                c.modulus_factor = load.modulus_scale;
            }
            c.meas_pa = Some(v);
            c.last_time_s = Some(s.time_s);
            c.last_valid_s = now_s;
        }
    }

    fn monitor(&mut self, now_s: f64) -> Option<Fault> {
        let g = &self.gait;
        for c in &self.ch {
            let silent = now_s - c.last_valid_s;
            if silent > g.sample_timeout_s {
                return Some(Fault::SensorDropout {
                    segment: c.name.clone(),
                    silent_s: silent,
                });
            }
            if c.identical + 1 >= g.frozen_after_samples {
                return Some(Fault::SensorFrozen {
                    segment: c.name.clone(),
                    samples: c.identical + 1,
                    value_kpa: c.meas_pa.unwrap_or(0.0) / 1e3,
                });
            }
            // Confirmed by consecutive readings: one corrupted or spiking sample (an SLCAN
            // link has no checksum) must not vent the worm.
            if let Some(m) = c.meas_pa
                && c.over_readings >= g.confirm_samples
            {
                return Some(Fault::OverPressure {
                    segment: c.name.clone(),
                    measured_kpa: m / 1e3,
                    limit_kpa: c.max_pa / 1e3,
                });
            }
        }
        let inflating = self
            .ch
            .iter()
            .any(|c| matches!(c.goal, Goal::Hold(t) if t > 0.0));
        if let Some(sup) = self.supply_pa
            && inflating
            && self.supply_low_readings >= g.confirm_samples
        {
            return Some(Fault::SupplyLost {
                supply_kpa: sup / 1e3,
                min_kpa: g.min_supply_pa / 1e3,
            });
        }
        if !matches!(self.mode, Mode::Running | Mode::Holding) {
            return None;
        }
        // Held segments must stay up: a sag below target is a leak.
        let acting = self.action.map(|a| a.role.index());
        for (i, c) in self.ch.iter_mut().enumerate() {
            if Some(i) == acting || !c.held {
                c.below_since_s = None;
                continue;
            }
            if let Goal::Hold(t) = c.goal {
                // With wall effects the manifold is aimed elsewhere than the model target.
                let t = if c.wall_on { c.aim_pa } else { t };
                if c.filt_pa < t - g.leak_margin_pa {
                    let since = *c.below_since_s.get_or_insert(now_s);
                    if now_s - since > g.leak_persist_s {
                        return Some(Fault::Leak {
                            segment: c.name.clone(),
                            target_kpa: t / 1e3,
                            measured_kpa: c.filt_pa / 1e3,
                        });
                    }
                } else {
                    c.below_since_s = None;
                }
            }
        }
        None
    }

    /// Starts the action of the current stage.
    fn begin_stage(&mut self, now_s: f64) {
        let Some(plan) = self.plan else { return };
        let timed = self.timed();
        let (role, goal, until_contact) = match self.stage {
            Stage::Crawl(0) => (Role::RearAnchor, Goal::Hold(self.anchor_fill_pa(0)), false),
            // Released, the front anchor lengthens: in the timed gait, whose cycle may bring
            // the tips to the plate here, a touch ends the crawl at once (the front then
            // stops deflating, see `on_contact`).
            Stage::Crawl(1) => (Role::FrontAnchor, Goal::Vent, timed),
            Stage::Crawl(2) => (Role::Extender, Goal::Hold(plan.extend_pa), true),
            Stage::Crawl(3) => (Role::FrontAnchor, Goal::Hold(self.anchor_fill_pa(1)), false),
            Stage::Crawl(4) => (Role::RearAnchor, Goal::Vent, false),
            Stage::Crawl(_) => (Role::Extender, Goal::Vent, false),
            Stage::Backoff | Stage::CalibrationRetract | Stage::Retract(_) => {
                (Role::Extender, Goal::Vent, false)
            }
            Stage::CalibrationTwist => (Role::Twister, Goal::Hold(self.cal_twist_pa), false),
            Stage::Twist(k) => (
                Role::Twister,
                Goal::Hold(self.candidates[k as usize]),
                false,
            ),
            Stage::CalibrationPush | Stage::Push(_) => {
                (Role::Extender, Goal::Hold(self.push_pa), true)
            }
            Stage::Withdraw(0) => (Role::FrontAnchor, Goal::Hold(self.anchor_fill_pa(1)), false),
            Stage::Withdraw(1) => (Role::RearAnchor, Goal::Vent, false),
            Stage::Withdraw(2) => (Role::Extender, Goal::Hold(self.withdraw_pa), false),
            Stage::Withdraw(3) => (Role::RearAnchor, Goal::Hold(self.anchor_fill_pa(0)), false),
            Stage::Withdraw(4) => (Role::FrontAnchor, Goal::Vent, false),
            Stage::Withdraw(_) => (Role::Extender, Goal::Vent, false),
            Stage::Inserted => {
                self.action = None;
                return;
            }
        };
        if let Stage::CalibrationTwist | Stage::Twist(_) = self.stage {
            self.pressed_in_twist = self.tip_contact;
        }
        // The timed gait fills an anchor toward the plan's pressure (the fastest fill) and,
        // once it holds, keeps it at the crawl's (see `crawl_anchor_pa`): it lets go from
        // there sooner.
        if timed {
            let gripping = match self.stage {
                Stage::Crawl(1) => Some(0),
                Stage::Crawl(4) => Some(1),
                _ => None,
            };
            if let Some(k) = gripping {
                let keep = self.crawl_anchor_pa(k);
                let c = &mut self.ch[[Role::RearAnchor, Role::FrontAnchor][k].index()];
                if matches!(c.goal, Goal::Hold(_)) {
                    c.goal = Goal::Hold(keep);
                }
            }
        }
        let c = &mut self.ch[role.index()];
        c.goal = goal;
        c.held = false;
        c.below_since_s = None;
        self.action = Some(Action {
            role,
            goal,
            until_contact,
            started_s: now_s,
            start_meas_pa: c.meas_pa.unwrap_or(0.0),
            settled_since_s: None,
        });
        // The timed gait fills the anchor that goes on next to just below its contact
        // onset while this phase runs: it touches nothing until then.
        if let (true, Some(th)) = (self.timed(), self.thresholds) {
            let prefill = match self.stage {
                Stage::Crawl(2) => Some((Role::FrontAnchor, th.onset_pa[1])),
                Stage::Crawl(5) if !self.hold_requested => Some((Role::RearAnchor, th.onset_pa[0])),
                _ => None,
            };
            if let Some((r, onset_pa)) = prefill {
                let c = &mut self.ch[r.index()];
                if !c.wall_on {
                    c.goal = Goal::Hold((onset_pa - PREFILL_BELOW_ONSET_PA).max(0.0));
                    c.held = false;
                }
            }
        }
    }

    /// The timed gait's end of a crawl phase, on the model's state: `Some(true)` done,
    /// `Some(false)` not yet, `None` not a phase it times (the sequential rule applies).
    fn timed_done(&self, a: &Action, meas: f64) -> Option<bool> {
        let (true, Some(th), Some(plan)) = (self.timed(), self.thresholds, self.plan) else {
            return None;
        };
        // A backward cycle's steps end as the crawl's that do the same (its extension on
        // its own pressure).
        let (k, extend_pa) = match self.stage {
            Stage::Crawl(k) => (k, plan.extend_pa),
            Stage::Withdraw(k) => ([3, 4, 2, 6, 1, 5][k.min(5) as usize], self.withdraw_pa),
            _ => return None,
        };
        let c = &self.ch[a.role.index()];
        if c.wall_on {
            return None;
        }
        let est = c.timed_actuator_pa();
        let band = self.gait.settle_band_pa;
        let backed_off = self.backoff > 0;
        let on = |i: usize, target: f64| {
            // Above what holds the load, by the band, and never above what is commanded;
            // backed off after a slip, the plan's own pressure.
            let need = if backed_off {
                target - band
            } else {
                (th.hold_pa[i] + band).min(target - band)
            };
            est >= need && meas >= need
        };
        let off = |i: usize| {
            let below = th.onset_pa[i] - band;
            est <= below && meas <= below
        };
        let ext_est = self.ch[Role::Extender.index()].timed_actuator_pa();
        Some(match k {
            // The rear holds, and the extender has let go of the front: what is left of
            // its retraction would drag the front back as it is released.
            0 => on(0, self.anchor_fill_pa(0)) && ext_est <= th.released_pa.max(LAG_SETTLED_PA),
            1 => off(1),
            2 => est >= extend_pa - LAG_SETTLED_PA && (meas - extend_pa).abs() <= band,
            3 => on(1, self.anchor_fill_pa(1)),
            4 => off(0),
            5 => est <= th.retracted_pa.max(LAG_SETTLED_PA) && meas <= self.gait.vent_below_pa,
            // The rear anchor on again with the extender extended (the backward cycle's).
            _ => on(0, self.anchor_fill_pa(0)),
        })
    }

    /// Checks the current action and moves to the next stage when it is done.
    fn advance(&mut self, now_s: f64) -> Result<(), Fault> {
        let Some(mut a) = self.action else {
            return Ok(());
        };
        let g = self.gait.clone();
        let i = a.role.index();
        let meas = self.ch[i].meas_pa.unwrap_or(0.0);
        let cmd = self.ch[i].cmd_pa;
        let elapsed = now_s - a.started_s;
        if a.until_contact && self.tip_contact {
            return self.on_contact(now_s);
        }
        if let Stage::CalibrationTwist | Stage::Twist(_) = self.stage {
            let tw = &self.ch[Role::Twister.index()];
            let aim = |t: f64| if tw.wall_on { tw.aim_pa } else { t };
            // The stage's own direction, not the reading's noise about a target nearly
            // reached: a shortening twister's last creep can lift the tips off the plate
            // while its reading dips below the target.
            let band = self.gait.settle_band_pa;
            let lengthening = matches!(tw.goal, Goal::Hold(t) if aim(t) > a.start_meas_pa + band);
            if self.contact_fell && self.pressed_in_twist && lengthening {
                // Pressed on the plate, then through it while the twister still lengthened
                // (a shortening one just leaves the plate): the prongs dropped into the
                // holes as they turned. Stop turning (they cannot in the holes) and push
                // home.
                let k = match self.stage {
                    Stage::Twist(k) => k,
                    _ => {
                        self.attempts += 1;
                        0
                    }
                };
                let c = &mut self.ch[Role::Twister.index()];
                c.goal = Goal::Hold(c.cmd_pa);
                self.in_holes = true;
                return self.next(Stage::Push(k), now_s);
            }
            if self.contact_rose {
                // The twister's own lengthening brought the tips to the plate while turning.
                self.pressed_in_twist = true;
                if let Some(done) = self.on_twist_contact() {
                    return done;
                }
            }
        }
        let timed = self.timed_done(&a, meas);
        if timed == Some(true) {
            self.ch[i].held = matches!(a.goal, Goal::Hold(_));
            return self.on_settled(now_s);
        }
        let lagged = self.ch[i].lag_time_s > 0.0;
        let actuator_pa = self.ch[i].actuator_pa;
        let c = &self.ch[i];
        // What the believed wall effects add to the actuator's pressure (the relaxed load
        // less the deficit), against what the aim means them to add: free of the
        // reading's noise, which the gauge's band judges.
        let wall_gap_pa = (c.wall_pa - c.actuator_pa.max(0.0)) - (c.wall_target_pa - c.aim_pa);
        let in_band = timed.is_none()
            && match a.goal {
                Goal::Vent if c.wall_on => {
                    meas <= g.vent_below_pa
                        && (!lagged || actuator_pa <= LAG_SETTLED_PA)
                        && relaxed_pa(c) <= floor_release_pa(c)
                }
                Goal::Vent => meas <= g.vent_below_pa && (!lagged || actuator_pa <= LAG_SETTLED_PA),
                Goal::Hold(_) if c.wall_on => {
                    (meas - c.aim_pa).abs() <= g.settle_band_pa
                        && wall_gap_pa.abs() <= WALL_SETTLED_PA
                        && (!lagged || (actuator_pa - c.aim_pa).abs() <= LAG_SETTLED_PA)
                }
                // With a lead the set-point is the target only once the actuator is there.
                Goal::Hold(t) if lagged => {
                    (meas - t).abs() <= g.settle_band_pa
                        && (actuator_pa - t).abs() <= LAG_SETTLED_PA
                }
                Goal::Hold(t) => cmd == t && (meas - t).abs() <= g.settle_band_pa,
            };
        if in_band {
            let since = *a.settled_since_s.get_or_insert(now_s);
            self.action = Some(a);
            if now_s - since >= g.settle_dwell_s {
                self.ch[i].held = matches!(a.goal, Goal::Hold(_));
                return self.on_settled(now_s);
            }
            return Ok(());
        }
        a.settled_since_s = None;
        self.action = Some(a);
        let name = || self.ch[i].name.clone();
        let target = match a.goal {
            Goal::Vent => 0.0,
            Goal::Hold(t) => t,
        };
        let wanted_change = (target - a.start_meas_pa).abs();
        let moved = (meas - a.start_meas_pa).abs();
        // The ramp alone needs |change| / rate; allow that on top of the follow time.
        let ramp_s = wanted_change / self.ch[i].rate_pa_per_s.max(1.0);
        // Judged on a reading taken after the follow time: a link that died just after the
        // set-point changed leaves a stale reading that has not moved either, and that is
        // the dropout's to report, not a stuck valve (it matters when the configured
        // sample timeout is not shorter than the follow time).
        if wanted_change > 2.0 * g.follow_min_change_pa
            && elapsed > g.follow_timeout_s
            && moved < g.follow_min_change_pa
            && self.ch[i].last_valid_s >= a.started_s + g.follow_timeout_s
        {
            return Err(Fault::ValveStuck {
                segment: name(),
                setpoint_kpa: cmd / 1e3,
                measured_kpa: meas / 1e3,
                waited_s: elapsed,
            });
        }
        // Venting through the lag to LAG_SETTLED_PA takes ln(p / LAG_SETTLED_PA) lags.
        let lag_s =
            (wanted_change.max(LAG_SETTLED_PA) / LAG_SETTLED_PA).ln() * self.ch[i].lag_time_s;
        // A relaxed wall recovers over ln(w q / WALL_SETTLED_PA) creep times after a vent.
        let relax_s = {
            let e = &self.ch[i].wall_effects;
            let w = e.relaxation_fraction / (1.0 - e.relaxation_fraction);
            let creep_s = e.relaxation_time_s / (1.0 - e.relaxation_fraction).max(0.1);
            if e.relaxation_fraction > 0.0 {
                (w * self.ch[i].max_pa / WALL_SETTLED_PA).max(1.0).ln() * creep_s
            } else {
                0.0
            }
        };
        if elapsed > g.phase_timeout_s + ramp_s + lag_s + relax_s {
            let aim = if self.ch[i].wall_on {
                self.ch[i].aim_pa
            } else {
                target
            };
            if let Goal::Hold(_) = a.goal
                && moved >= g.follow_min_change_pa
                && self.ch[i].filt_pa < aim - g.leak_margin_pa
            {
                return Err(Fault::Leak {
                    segment: name(),
                    target_kpa: aim / 1e3,
                    measured_kpa: self.ch[i].filt_pa / 1e3,
                });
            }
            return Err(Fault::SettleTimeout {
                segment: name(),
                target_kpa: target / 1e3,
                measured_kpa: meas / 1e3,
                timeout_s: g.phase_timeout_s,
            });
        }
        Ok(())
    }

    fn next(&mut self, stage: Stage, now_s: f64) -> Result<(), Fault> {
        self.watch_slips(stage);
        self.stage = stage;
        self.begin_stage(now_s);
        Ok(())
    }

    fn on_settled(&mut self, now_s: f64) -> Result<(), Fault> {
        let plan = self.plan.expect("running implies planned");
        if self.stage == Stage::Backoff && self.timed() && !self.front_vented_after_backoff() {
            return Ok(());
        }
        match self.stage {
            Stage::Crawl(2) => {
                // Distance from the model at the pressure the extender actually holds.
                let p = self.model_pa(Role::Extender).clamp(0.0, plan.push_max_pa);
                let stroke = self.stroke_m(p);
                self.distance_m += stroke;
                let route = self.gait.route_length_m * (1.0 + self.gait.route_margin);
                if self.distance_m > route {
                    return Err(Fault::EndNotFound {
                        distance_mm: self.distance_m * 1e3,
                        route_mm: self.gait.route_length_m * 1e3,
                    });
                }
                self.next(Stage::Crawl(3), now_s)
            }
            Stage::Crawl(5) => {
                self.cycles += 1;
                if self.operation == Some(Operation::Crawl) {
                    let done_cycles = self.goal_cycles > 0
                        && self.cycles - self.goal_start_cycles >= self.goal_cycles;
                    let done_distance = self.goal_distance_m > 0.0
                        && self.distance_m - self.goal_start_distance_m >= self.goal_distance_m;
                    if done_cycles || done_distance {
                        self.hold_requested = true;
                    }
                }
                self.next(Stage::Crawl(0), now_s)
            }
            Stage::Crawl(0) if self.hold_requested => {
                let crawled = format!(
                    "{:.1} mm by the model's estimate in {} cycles",
                    (self.distance_m - self.goal_start_distance_m) * 1e3,
                    self.cycles - self.goal_start_cycles
                );
                let held = self.crawl_hold_words();
                let msg = if self.cancel_requested {
                    format!("cancelled: crawled {crawled}; holding: {held}")
                } else {
                    format!("crawled {crawled}; holding: {held}")
                };
                self.hold(msg, !self.cancel_requested);
                Ok(())
            }
            Stage::Crawl(k) => self.next(Stage::Crawl(k + 1), now_s),
            Stage::Backoff if self.operation != Some(Operation::Auto) => {
                // A crawl goal ends at the plate; a cancelled insertion ends backed off.
                self.at_plate = true;
                let msg = if self.cancel_requested {
                    "cancelled: extender backed off, twister vented; holding: rear anchor on, \
                     front anchor vented"
                        .to_string()
                } else {
                    format!(
                        "reached the end plate after {:.1} mm by the model's estimate ({} cycles); \
                         holding: rear anchor on, front anchor and extender vented (the front \
                         free for the insertion's pushes); ready to insert",
                        (self.distance_m - self.goal_start_distance_m) * 1e3,
                        self.cycles - self.goal_start_cycles
                    )
                };
                self.hold(msg, !self.cancel_requested);
                Ok(())
            }
            Stage::Backoff => self.begin_calibration(now_s),
            Stage::Withdraw(2) => {
                let p = self.model_pa(Role::Extender).clamp(0.0, plan.push_max_pa);
                self.withdraw_step_m = self.stroke_m(p);
                self.next(Stage::Withdraw(3), now_s)
            }
            Stage::Withdraw(k @ 0..=4) => self.next(Stage::Withdraw(k + 1), now_s),
            Stage::Withdraw(_) => {
                // The rear anchor is a step further back: so is the plate, by the model.
                self.withdrawn_m += self.withdraw_step_m;
                self.touch_tip_m += self.withdraw_step_m;
                self.withdraw_step_m = 0.0;
                if self.cancel_requested {
                    self.at_plate = true;
                    let msg = format!(
                        "cancelled: walked back {:.1} mm from the end plate by the model's \
                         estimate; holding: rear anchor on, front anchor and extender vented",
                        self.withdrawn_m * 1e3
                    );
                    self.hold(msg, false);
                    return Ok(());
                }
                self.begin_calibration(now_s)
            }
            Stage::CalibrationTwist => self.next(Stage::CalibrationPush, now_s),
            Stage::CalibrationPush | Stage::Push(_) => Err(Fault::PlateLost {
                pressure_kpa: self.push_pa / 1e3,
            }),
            Stage::CalibrationRetract => self.try_candidate(0, now_s),
            Stage::Twist(k) => self.next(Stage::Push(k), now_s),
            Stage::Retract(k) => self.try_candidate(k + 1, now_s),
            Stage::Inserted => Ok(()),
        }
    }

    /// The timed gait's rules apply (it is the configured mode, and it has not backed off
    /// to the sequential timing after slips).
    fn timed(&self) -> bool {
        self.gait.mode == GaitMode::Timed
    }

    /// The pressure an anchor (0 rear, 1 front) fills toward as it goes on: the plan's, or
    /// backed off to [`MAX_BACKOFF`], its limit less two settle bands.
    fn anchor_fill_pa(&self, k: usize) -> f64 {
        let Some(plan) = self.plan else { return 0.0 };
        let (planned, role) = if k == 0 {
            (plan.rear_anchor_pa, Role::RearAnchor)
        } else {
            (plan.front_anchor_pa, Role::FrontAnchor)
        };
        if self.backoff >= MAX_BACKOFF {
            let limit = self.ch[role.index()].max_pa - 2.0 * self.gait.settle_band_pa;
            planned.max(limit)
        } else {
            planned
        }
    }

    /// Where the rear anchor meets the wall, along the path (m): the tether's rear end plus
    /// half the anchor's length by the model, at the pressure believed now. `None` without
    /// a tether encoder.
    ///
    /// The front anchor's grip point is not judged: read through the extender's length it
    /// is not where the model puts it whenever the extender is held back (the tether's pull
    /// stretches a nearly vented one: 0.43 mm by the end of the default tube, 1.1 mm on a
    /// relaxing extender, several mm against a heavy tether, with no slip at all), so a
    /// front slip needs a sensor at the front.
    fn rear_grip_point_m(&self) -> Option<f64> {
        let travel = self.travel_m?;
        let c = &self.ch[Role::RearAnchor.index()];
        // Through the supply line's lag as the timed gait reads it: the manifold's reading
        // leads the cavity by it while the anchor fills or vents.
        let p = if c.wall_on {
            self.model_pa(Role::RearAnchor)
        } else {
            c.timed_actuator_pa()
        };
        let p = p.clamp(0.0, c.max_pa);
        let len = self
            .chars
            .get(Role::RearAnchor.index())
            .and_then(|m| m.interpolate(p))
            .map_or(c.length_m, |s| s.axial_stretch * c.length_m);
        Some(travel + 0.5 * len)
    }

    /// At a phase end (entering `to`): the rear anchor's reference is taken as it goes on
    /// (between settled states, where the model's length holds) and dropped as it lets go.
    /// A back-off asked for in the crawl rises when the next cycle begins (a cycle keeps
    /// the rules it began with).
    fn watch_slips(&mut self, to: Stage) {
        self.watch_rear_grip();
        match to {
            // The rear anchor went on; the front one lets go.
            Stage::Crawl(1) if self.rear_grip_ref_m.is_none() => {
                self.rear_grip_ref_m = self.rear_grip_point_m();
            }
            // The front anchor went on; the rear one lets go.
            Stage::Crawl(4) | Stage::Withdraw(1) => self.rear_grip_ref_m = None,
            // Backward: the rear anchor went on again; the front one lets go.
            Stage::Withdraw(4) => self.rear_grip_ref_m = self.rear_grip_point_m(),
            Stage::Crawl(0) if self.backoff_pending => {
                self.backoff_pending = false;
                self.backoff = (self.backoff + 1).min(MAX_BACKOFF);
            }
            _ => {}
        }
    }

    /// On every sample and at every phase end while the rear anchor holds: its grip point
    /// gone back by more than [`SLIP_DETECT_M`] since it went on is a slip. In the crawl
    /// the back-off rises by one at the next cycle; at the plate, where the insertion's
    /// pushes are the largest load the rear anchor holds, it goes to [`MAX_BACKOFF`] at once
    /// and the rear anchor to its limit for the pushes that follow.
    fn watch_rear_grip(&mut self) {
        let (Some(r), Some(now)) = (self.rear_grip_ref_m, self.rear_grip_point_m()) else {
            return;
        };
        if now >= r - SLIP_DETECT_M {
            return;
        }
        if self.slip_stage != Some((self.stage, self.cycles)) {
            self.slips_detected = self.slips_detected.saturating_add(1);
            self.slip_stage = Some((self.stage, self.cycles));
        }
        self.rear_grip_ref_m = Some(now);
        if matches!(self.stage, Stage::Crawl(_)) {
            self.backoff_pending = true;
        } else {
            self.backoff = MAX_BACKOFF;
            let fill_pa = self.anchor_fill_pa(0);
            let r = &mut self.ch[Role::RearAnchor.index()];
            if let Goal::Hold(p) = r.goal
                && p < fill_pa
            {
                r.goal = Goal::Hold(fill_pa);
                r.held = false;
            }
        }
    }

    /// The pressure an anchor (0 rear, 1 front) goes to while crawling. The plan's holds
    /// the insertion's push, the largest. The timed gait's front anchor only needs the
    /// crawl's load held (with the safety factor), plus two settle bands, and filled less it
    /// also lets go sooner. The rear anchor keeps the plan's: it is the one holding when the
    /// tips meet the plate, whose place is only estimated, and a blocked extension (with a
    /// front anchor still lengthening as it vents) loads it with the push at once (held at
    /// the crawl's, it slid 0.07-0.12 mm there in the calibrated extender-drift case; the
    /// plan's costs the default run 1.3 % of its speed). The sequential gait keeps the plan's
    /// for both.
    fn crawl_anchor_pa(&self, k: usize) -> f64 {
        let planned = self.anchor_fill_pa(k);
        match self.thresholds {
            Some(th) if self.timed() && self.backoff == 0 && k == 1 => {
                (th.hold_pa[k] + 2.0 * self.gait.settle_band_pa).min(planned)
            }
            _ => planned,
        }
    }

    /// The timed gait held the front anchor below its onset when the tips touched the plate
    /// (venting it there would push the body back over the rear anchor); backed off, it
    /// vents now, before the insertion: false until it has.
    fn front_vented_after_backoff(&mut self) -> bool {
        let vent_below = self.gait.vent_below_pa;
        let band = self.gait.settle_band_pa;
        let rear_ready = match (self.plan, &self.ch[Role::RearAnchor.index()]) {
            (Some(plan), r) if r.goal != Goal::Vent => {
                r.meas_pa.unwrap_or(0.0) >= plan.rear_anchor_pa - band
            }
            _ => true,
        };
        let f = &mut self.ch[Role::FrontAnchor.index()];
        if f.goal != Goal::Vent {
            f.goal = Goal::Vent;
            f.held = false;
            return false;
        }
        f.meas_pa.unwrap_or(0.0) <= vent_below && rear_ready
    }

    /// What a crawl's hold at the start of a cycle (rear anchor just on, extender retracted)
    /// keeps: both anchors, unless the front one never went on (the first cycle).
    fn crawl_hold_words(&self) -> &'static str {
        if self.ch[Role::FrontAnchor.index()].goal == Goal::Vent {
            "rear anchor on, front anchor and extender vented"
        } else {
            "both anchors on, extender vented"
        }
    }

    /// Ends the goal at a safe hold: whatever is held stays held, the phase clocks stop.
    fn hold(&mut self, message: String, success: bool) {
        self.action = None;
        self.mode = Mode::Holding;
        self.end_goal(success, message);
    }

    fn try_candidate(&mut self, k: u16, now_s: f64) -> Result<(), Fault> {
        if (k as usize) < self.n_candidates {
            self.attempts += 1;
            self.next(Stage::Twist(k), now_s)
        } else if self.timed() && !self.retried && self.withdraw_needed_m() > WITHDRAW_SLACK_M {
            // Every candidate met the same face: the tips may never have left the holes
            // (see `begin_calibration`). Walk back out of them and search once more, the
            // twister vented.
            self.retried = true;
            self.withdrawing = true;
            self.ref_set = false;
            self.in_holes = false;
            let t = &mut self.ch[Role::Twister.index()];
            t.goal = Goal::Vent;
            t.held = false;
            self.begin_calibration(now_s)
        } else {
            Err(Fault::HolesNotFound {
                tried: self.attempts,
                estimate_deg: self.gait.hole_offset_estimate_rad.to_degrees(),
                tolerance_deg: self.gait.hole_offset_tolerance_rad.to_degrees(),
            })
        }
    }

    fn on_contact(&mut self, now_s: f64) -> Result<(), Fault> {
        // The model is read at the actuators' pressures (behind any believed lag).
        let pe = self.model_pa(Role::Extender).max(0.0);
        let pt = self.model_pa(Role::Twister).max(0.0);
        match self.stage {
            Stage::Crawl(_) => {
                // The insertion's pushes move the front, so a pre-filled front anchor must
                // not touch the tube; nor may it vent with the tips on the plate: deflating,
                // it lengthens, and with the tips blocked that pushes the body back over
                // the gripping rear anchor. It stays where it is, below its onset.
                if self.timed()
                    && let Some(th) = self.thresholds
                {
                    let band = self.gait.settle_band_pa;
                    let f = &mut self.ch[Role::FrontAnchor.index()];
                    let keep = f.meas_pa.unwrap_or(0.0).min(th.onset_pa[1] - band).max(0.0);
                    f.goal = Goal::Hold(keep);
                    f.held = false;
                    // The insertion's pushes are the largest load: the rear anchor holds at
                    // what it fills to for them (the plan's, or its limit backed off).
                    let fill_pa = self.anchor_fill_pa(0);
                    let r = &mut self.ch[Role::RearAnchor.index()];
                    if r.goal != Goal::Vent {
                        r.goal = Goal::Hold(fill_pa);
                        r.held = false;
                    }
                }
                self.touch_pa = pe;
                // The front anchor vents before the pushes: it lengthens by what it is
                // shorter now, and the tips with it.
                let pf = self.model_pa(Role::FrontAnchor).max(0.0);
                self.touch_tip_m = self.tip_advance_m(pe, pt)
                    + self.segment_length_m(Role::FrontAnchor, pf)
                    - self.segment_length_m(Role::FrontAnchor, 0.0);
                self.ref_set = false;
                self.in_holes = false;
                self.withdrawn_m = 0.0;
                self.withdraw_cycles = 0;
                self.withdrawing = false;
                self.retried = false;
                self.plan_insertion()?;
                self.next(Stage::Backoff, now_s)
            }
            Stage::CalibrationPush if self.contact_rose && self.past_touch(pe, pt) => {
                // The tips reached the plate during the calibration twist, aligned as it
                // turned past the holes, and dropped in without closing the switch: this
                // is the face home, not the plate.
                let c = &mut self.ch[Role::Extender.index()];
                c.goal = Goal::Hold(c.cmd_pa);
                self.finish_inserted();
                Ok(())
            }
            Stage::CalibrationPush => {
                // Already measured if the calibration twist pressed the tips on the plate
                // (the twister is stalled there now: the model's length would be wrong).
                if !self.ref_set || self.contact_rose {
                    self.tip_ref_m = self.tip_advance_m(pe, pt);
                    self.ref_set = true;
                }
                self.next(Stage::CalibrationRetract, now_s)
            }
            Stage::Push(_) if self.in_holes => {
                // The face is home.
                let c = &mut self.ch[Role::Extender.index()];
                c.goal = Goal::Hold(c.cmd_pa);
                self.finish_inserted();
                Ok(())
            }
            Stage::Push(k) if !self.contact_rose => {
                // The tips were pressed on the plate before the push began: the twist left
                // them unaligned at the plate (a face home would have ended the twist).
                self.next(Stage::Retract(k), now_s)
            }
            Stage::Push(k) => {
                let tip = self.tip_advance_m(pe, pt);
                if tip - self.tip_ref_m >= 0.5 * self.gait.insert_depth_m {
                    // Hold everything where it is: the prongs stay in.
                    let c = &mut self.ch[Role::Extender.index()];
                    c.goal = Goal::Hold(c.cmd_pa);
                    self.finish_inserted();
                    Ok(())
                } else {
                    self.next(Stage::Retract(k), now_s)
                }
            }
            _ => Ok(()),
        }
    }

    /// The contact switch closed while the twister turned (its lengthening at the twist
    /// pressure is more than the back-off left): at that instant the tips have just
    /// reached the plate, unaligned (or the face is home), so the model's tip advance is
    /// valid. In the calibration twist that is the plate's reference; in a candidate's
    /// twist the prongs are in if the tips are an insertion depth past it. `Some` ends the
    /// step (the prongs are in).
    fn on_twist_contact(&mut self) -> Option<Result<(), Fault>> {
        let meas = |r: Role| self.model_pa(r).max(0.0);
        let tip = self.tip_advance_m(meas(Role::Extender), meas(Role::Twister));
        match self.stage {
            Stage::CalibrationTwist if tip - self.touch_tip_m >= 0.5 * self.gait.insert_depth_m => {
                // In the holes already (see `past_touch`): the face is home.
                self.finish_inserted();
                Some(Ok(()))
            }
            Stage::CalibrationTwist => {
                self.tip_ref_m = tip;
                self.ref_set = true;
                None
            }
            Stage::Twist(_)
                if self.ref_set && tip - self.tip_ref_m >= 0.5 * self.gait.insert_depth_m =>
            {
                self.finish_inserted();
                Some(Ok(()))
            }
            _ => None,
        }
    }

    /// How much further back the tips must go to be an insertion depth and its margin
    /// behind where they touched (m, by the model, the extender and twister vented).
    fn withdraw_needed_m(&self) -> f64 {
        let g = &self.gait;
        let mut clear_m = self.touch_tip_m - self.tip_advance_m(0.0, 0.0);
        if self.tip_contact {
            // Pressed on whatever they touched: the vented front anchor's lengthening filled
            // what the back-off left (the model's clearance assumes it was free to).
            clear_m = clear_m.min(0.0);
        }
        g.insert_depth_m + g.insert_margin_m - clear_m
    }

    /// The calibration twist, unless the timed gait is walking the body back first, a
    /// crawl cycle at a time ([`Stage::Withdraw`]), until the tips are an insertion depth
    /// and its margin behind where they touched. It does so once, after a search in which
    /// every candidate met the same face: the touch was then the twister's face with the
    /// prongs already in (holes lined up with the untwisted prongs), and a back-off that
    /// left them in the holes kept them aligned through every twist, the calibration's
    /// too. Out of the holes, the calibration finds the plate an insertion depth short of
    /// the touch and the search goes on as usual.
    fn begin_calibration(&mut self, now_s: f64) -> Result<(), Fault> {
        let plan = self.plan.expect("running implies planned");
        let need_m = self.withdraw_needed_m();
        if !self.withdrawing
            || need_m <= WITHDRAW_SLACK_M
            || self.withdraw_cycles >= MAX_WITHDRAW_CYCLES
        {
            self.withdrawing = false;
            if self.withdrawn_m > 0.0 {
                self.plan_insertion()?;
            }
            return self.next(Stage::CalibrationTwist, now_s);
        }
        let e = Role::Extender.index();
        let want = 1.0 + need_m / self.ch[e].length_m;
        self.withdraw_pa = self.chars[e]
            .inverse(Target::AxialStretch(want), plan.extend_pa)
            .map_or(plan.extend_pa, |r| r.pressure_pa.min(plan.extend_pa));
        self.withdraw_cycles += 1;
        self.next(Stage::Withdraw(0), now_s)
    }

    /// The prongs are in: hold what is held (a vented segment stays vented).
    fn finish_inserted(&mut self) {
        self.stage = Stage::Inserted;
        self.action = None;
        self.mode = Mode::Done;
        self.end_goal(
            true,
            format!(
                "prongs in after {} twist attempts",
                self.attempts - self.goal_start_attempts
            ),
        );
    }

    /// The pressure at which the planned (static) model gives the segment's shape now: the
    /// actuator's pressure as believed; with believed wall effects the wall's load over
    /// the drift's modulus factor (for stiff fibers the modulus acts as a gain on the
    /// load, as the calibration also finds).
    ///
    /// The timed gait reads the actuator through its supply line's lag as well: its ramps
    /// are fast enough for the manifold to lead the cavity by tens of kPa (an insertion's
    /// push touching the plate read the extender 20 kPa above its cavity, and with an 8 mm
    /// stroke the tips' advance it gave called a miss "in").
    fn model_pa(&self, role: Role) -> f64 {
        let c = &self.ch[role.index()];
        if c.wall_on && self.timed() {
            // The wall's load is stepped on the actuator's pressure as believed without the
            // line; the line's lag is taken off it here (exact for a static modulus: a
            // calibrated softer twister read 89.5 kPa at the manifold for a 61.0 kPa cavity,
            // 5 mm of tip advance, and called a calibration twist "in").
            (c.wall_pa - (c.actuator_pa - c.model_cavity_pa())) / c.modulus_factor
        } else if c.wall_on {
            c.wall_pa / c.modulus_factor
        } else if self.timed() {
            c.model_cavity_pa()
        } else {
            c.actuator_pa
        }
    }

    /// Advance of the prong tips (relative, m) from the extender and twister lengths the
    /// model gives at these pressures; the rear anchor holds throughout the insertion.
    fn tip_advance_m(&self, extender_pa: f64, twister_pa: f64) -> f64 {
        self.segment_length_m(Role::Extender, extender_pa)
            + self.segment_length_m(Role::Twister, twister_pa)
    }

    /// A segment's length by the model at a pressure (m; its rest length where the model
    /// has no answer).
    fn segment_length_m(&self, role: Role, pressure_pa: f64) -> f64 {
        let c = &self.chars[role.index()];
        let p = pressure_pa.min(self.ch[role.index()].max_pa);
        c.interpolate(p).map_or(1.0, |s| s.axial_stretch) * self.ch[role.index()].length_m
    }

    /// The tips, by the model at these pressures, are half an insertion depth or more past
    /// where they met the plate at the crawl's end: a contact there is the twister's face
    /// home, the prongs in. The calibration push needs this: a calibration twist that starts
    /// clear of the plate (a long stroke backs off further) can bring the tips to it while
    /// they turn past the holes, and they drop in with no contact to say so.
    fn past_touch(&self, extender_pa: f64, twister_pa: f64) -> bool {
        self.tip_advance_m(extender_pa, twister_pa) - self.touch_tip_m
            >= 0.5 * self.gait.insert_depth_m
    }

    fn stroke_m(&self, extender_pa: f64) -> f64 {
        let c = &self.chars[Role::Extender.index()];
        c.interpolate(extender_pa).map_or(0.0, |s| {
            (s.axial_stretch - 1.0) * self.ch[Role::Extender.index()].length_m
        })
    }

    /// Chooses the push pressure for the insertion from where the tips touched the plate.
    fn plan_insertion(&mut self) -> Result<(), Fault> {
        let plan = self.plan.expect("running implies planned");
        let g = &self.gait;
        let e = Role::Extender.index();
        let ec = &self.chars[e];
        let touch = ec
            .interpolate(self.touch_pa.min(plan.push_max_pa))
            .ok_or_else(|| Fault::Plan("extender pressure reading is not a number".into()))?;
        let want = touch.axial_stretch
            + (g.insert_depth_m + g.insert_margin_m + self.withdrawn_m) / self.ch[e].length_m;
        self.push_pa = match ec.inverse(Target::AxialStretch(want), plan.push_max_pa) {
            Ok(r) => r.pressure_pa,
            Err(_) => plan.push_max_pa,
        };
        Ok(())
    }

    /// Chooses the calibration angle and the candidate twist angles through the model's
    /// inverse, once, so no control step has to.
    fn plan_twists(&mut self) -> Result<(), String> {
        let g = &self.gait;
        let t = Role::Twister.index();
        let tc = &self.chars[t];
        let tmax = self.ch[t].max_pa;
        let table = tc.table();
        let (a0, a1) = (
            table[0].twist_angle_rad,
            table[table.len() - 1].twist_angle_rad,
        );
        let (lo, hi) = (a0.min(a1), a0.max(a1));
        // Two prongs 180 deg apart: an angle and that angle plus or minus pi are the same.
        let reach = |theta: f64| -> Option<f64> {
            let mut th = theta;
            while th > hi {
                th -= PI;
            }
            while th < lo {
                th += PI;
            }
            (th <= hi).then_some(th)
        };
        let to_pa = |theta: f64| {
            reach(theta)
                .and_then(|th| tc.inverse(Target::TwistAngleRad(th), tmax).ok())
                .map(|r| r.pressure_pa)
        };
        let est = g.hole_offset_estimate_rad;
        let tol = g.hole_offset_tolerance_rad;
        let step = 1.5 * g.align_tolerance_rad;
        let miss = tol + 2.0 * g.align_tolerance_rad;
        self.cal_twist_pa = to_pa(est + miss).or_else(|| to_pa(est - miss)).ok_or(
            "the twister cannot reach an angle clear of the holes for the calibration push",
        )?;
        if !(step.is_finite() && step > 0.0) {
            return Err(format!(
                "the alignment tolerance must be positive, got {:.3} deg",
                g.align_tolerance_rad.to_degrees()
            ));
        }
        // Candidates beyond MAX_CANDIDATES are never tried: bound the loop, not just the list.
        let n_side = (tol / step).ceil().min(MAX_CANDIDATES as f64) as i32;
        self.n_candidates = 0;
        for j in 0..=(2 * n_side) {
            // 0, +1, -1, +2, -2, ...: nearest to the estimate first.
            let off = if j % 2 == 1 { (j + 1) / 2 } else { -(j / 2) };
            if let Some(p) = to_pa(est + off as f64 * step)
                && self.n_candidates < MAX_CANDIDATES
            {
                self.candidates[self.n_candidates] = p;
                self.n_candidates += 1;
            }
        }
        if self.n_candidates == 0 {
            return Err(format!(
                "the twister cannot reach any angle within {:.1} deg of the hole estimate {:.1} deg below its limit",
                tol.to_degrees(),
                est.to_degrees()
            ));
        }
        Ok(())
    }

    /// The command for this step: set-points ramped toward their goals within each
    /// segment's rate and clamped to its limit; vented channels open.
    fn command(&mut self, dt: f64) -> Command {
        let mut cmd = Command::VENT_ALL;
        let paused = self.mode == Mode::Paused;
        // Only the gait leads: an operator's manual pressure is what the manifold gets.
        let lead = self.mode == Mode::Running;
        // The gait's own holds (walking, holding, done) are aimed through the believed
        // wall effects; an operator's manual pressure is not.
        let shape = matches!(
            self.mode,
            Mode::Running | Mode::Paused | Mode::Holding | Mode::Done
        );
        // The timed gait leads the segment whose crawl phase it is through its line's lag,
        // as a believed pneumatic lag is led: the regulator opens wide until the actuator,
        // as the lag has it, nears the target (within the segment's limit and rate).
        let timed_lead = match (self.timed(), self.stage, self.action) {
            (true, Stage::Crawl(_), Some(a)) if lead => Some(a.role.index()),
            _ => None,
        };
        for (i, c) in self.ch.iter_mut().enumerate() {
            if c.channel >= MAX_CHANNELS {
                continue;
            }
            // A pause keeps what is sent, the floor included.
            let floor = c.wall_effects.relaxation_fraction > 0.0
                && shape
                && c.goal == Goal::Vent
                && if paused {
                    c.floored
                } else {
                    relaxed_pa(c) > floor_release_pa(c)
                };
            c.floored = floor;
            match c.goal {
                // A relaxed wall recovers after a vent, but a segment pulls the worm with
                // its end cap's gas force (the plant's rule, and a vented cap's is none):
                // so the gait's vent keeps a small pressure until the wall has recovered.
                Goal::Vent if floor => {
                    c.cmd_pa = RELAX_VENT_FLOOR_PA.min(c.max_pa);
                    c.aim_pa = c.cmd_pa;
                    c.wall_target_pa = c.cmd_pa;
                    cmd.setpoint_pa[c.channel] = c.cmd_pa;
                    cmd.vent_mask &= !(1 << c.channel);
                }
                Goal::Vent => c.cmd_pa = 0.0,
                Goal::Hold(t) => {
                    let mut t = t.clamp(0.0, c.max_pa);
                    if c.wall_on && shape && !paused {
                        let role = Role::ALL[i];
                        c.wall_target_pa = wall_target_pa(self.chars.get(i), role, c, t);
                        c.aim_pa = aim_pa(c);
                        t = c.aim_pa;
                    } else if !paused {
                        c.wall_target_pa = t;
                        c.aim_pa = t;
                    }
                    if lead && c.lag_time_s > 0.0 {
                        t = (t + LAG_LEAD_GAIN * (t - c.actuator_pa)).clamp(0.0, c.max_pa);
                    } else if timed_lead == Some(i) && c.line_time_s > 0.0 && !c.wall_on {
                        // An anchor's overshoot only grips harder; the extender's would
                        // push the worm past its stroke, so it is led more gently.
                        let k = if Role::ALL[i] == Role::Extender {
                            TIMED_STROKE_LEAD_GAIN
                        } else {
                            LAG_LEAD_GAIN
                        };
                        t = (t + k * (t - c.line_est_pa)).clamp(0.0, c.max_pa);
                    }
                    if !paused {
                        let max_step = c.rate_pa_per_s * dt;
                        c.cmd_pa += (t - c.cmd_pa).clamp(-max_step, max_step);
                        if (t - c.cmd_pa).abs() < 1e-9 {
                            c.cmd_pa = t;
                        }
                    }
                    c.cmd_pa = c.cmd_pa.clamp(0.0, c.max_pa);
                    let mut sent = c.cmd_pa;
                    if c.wall_effects.leak_rate_per_s > 0.0 {
                        // A top-up: the regulator refills on a new set-point only.
                        if !paused && c.leak.deficit_pa() > LEAK_TOPUP_PA {
                            c.topup_pa = if c.topup_pa == 0.0 && sent >= LEAK_TOPUP_STEP_PA {
                                -LEAK_TOPUP_STEP_PA
                            } else if c.topup_pa == 0.0 {
                                LEAK_TOPUP_STEP_PA
                            } else {
                                0.0
                            };
                        }
                        sent = (sent + c.topup_pa).clamp(0.0, c.max_pa);
                    }
                    cmd.setpoint_pa[c.channel] = sent;
                    cmd.vent_mask &= !(1 << c.channel);
                }
            }
            if c.wall_on {
                let vented = cmd.vented(c.channel);
                let sent = cmd.setpoint_pa[c.channel];
                // The model's rule for a new command (which refills a leak): the set-point
                // moved by more than its 1 Pa hold tolerance, or the vent toggled.
                if (sent - c.sent_pa).abs() > 1.0 || vented != c.sent_vented {
                    c.refill_pending = true;
                }
                c.sent_pa = sent;
                c.sent_vented = vented;
            }
        }
        cmd
    }
}

/// The effects of `e` that act on the wall (leak, relaxation, drift), the others cleared:
/// the static ones are in the planned model, the gauge and the lag handled on arrival.
fn wall_effects(e: &Effects) -> Effects {
    Effects {
        leak_rate_per_s: e.leak_rate_per_s,
        relaxation_fraction: e.relaxation_fraction,
        relaxation_time_s: e.relaxation_time_s,
        modulus_drift_per_s: e.modulus_drift_per_s,
        ..Effects::default()
    }
}

/// The wall load (Pa) that gives now what the planned model gives at `model_pa` at the
/// declared modulus: with a believed drift the modulus is `1 + r t` times it, which acts
/// as a gain on the load for stiff fibers. A shape target (stroke, twist) keeps its shape,
/// `m p`; an anchor keeps its normal force on the tube (the contact force at a scaled load
/// scales with the modulus too: `N(p, m) = m N(p / m, 1)`), solved on the planned table.
/// A believed leak adds [`LEAK_TOPUP_PA`] to an anchor's grip: the deficit a top-up lets
/// it lose.
fn wall_target_pa(chars: Option<&Characteristic>, role: Role, c: &Channel, model_pa: f64) -> f64 {
    let m = c.modulus_factor;
    let anchor = matches!(role, Role::RearAnchor | Role::FrontAnchor);
    let leak_margin_pa = if anchor && c.wall_effects.leak_rate_per_s > 0.0 && model_pa > 0.0 {
        LEAK_TOPUP_PA
    } else {
        0.0
    };
    if m == 1.0 || model_pa <= 0.0 {
        return (model_pa + leak_margin_pa).min(c.max_pa);
    }
    let scaled = (m * model_pa).min(c.max_pa);
    let Some(ch) = chars.filter(|_| anchor) else {
        return scaled;
    };
    let force = |p: f64| ch.interpolate(p).map_or(0.0, |s| s.contact_normal_force_n);
    let want_n = force(model_pa) / m;
    if want_n <= 0.0 {
        return scaled;
    }
    // Bisection on the (monotone in contact) planned table: 40 halvings of the limit.
    let (mut lo, mut hi) = (0.0, c.max_pa);
    if force(hi) < want_n {
        return (m * hi + leak_margin_pa).min(c.max_pa);
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if force(mid) >= want_n {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    (m * hi + leak_margin_pa).min(c.max_pa)
}

/// The manifold pressure that puts the believed wall at its target now: with a believed
/// relaxation the wall feels `p + g/(1-g) q` (`q` the retarded load), so the set-point is
/// the target less the relaxed part, and sinks to `(1 - g)` of it as the wall relaxes;
/// without one the target itself.
fn aim_pa(c: &Channel) -> f64 {
    (c.wall_target_pa - relaxed_pa(c)).clamp(0.0, c.max_pa)
}

/// The relaxed load at which a gait's vent on a relaxing segment stops holding
/// [`RELAX_VENT_FLOOR_PA`] and vents (Pa): the floor's own relaxed share, `g/(1-g)` of it,
/// plus [`WALL_SETTLED_PA`]. What is then left recovers with the last of the gas.
fn floor_release_pa(c: &Channel) -> f64 {
    let g = c.wall_effects.relaxation_fraction;
    g / (1.0 - g) * RELAX_VENT_FLOOR_PA + WALL_SETTLED_PA
}

/// The believed relaxed part of the wall's load, `g/(1-g) q` (Pa; 0 without relaxation).
fn relaxed_pa(c: &Channel) -> f64 {
    let g = c.wall_effects.relaxation_fraction;
    if g > 0.0 {
        g / (1.0 - g) * c.wall.retarded_pa()
    } else {
        0.0
    }
}
