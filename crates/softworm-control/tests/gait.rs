//! The controller against a scripted first-order "rig": sequencing, settling, faults,
//! pause/resume/stop and limits. (The full physics run is in softworm-sim's tests.)

use proptest::prelude::*;
mod common;

use common::segments;
use softworm_control::{Controller, Fault, GaitConfig, Mode, Request, Role, Stage};
use softworm_hal::{Command, MAX_CHANNELS, Sample};

/// Pressures follow set-points with a 40 ms lag; vent drains fast. Faults are scripted.
struct FakeRig {
    p: [f64; 4],
    t: f64,
    seq: u32,
    leak: Option<usize>,
    stuck: Option<usize>,
    drop: Option<usize>,
    freeze: Option<(usize, f64)>,
    supply_pa: f64,
    contact: bool,
    noise: u64,
    tau_s: f64,
    /// The gauges read this much high (Pa).
    gauge_offset_pa: f64,
    /// The tether encoder's reading (m), if the rig has one.
    travel_m: Option<f64>,
}

impl FakeRig {
    fn new() -> Self {
        Self {
            p: [0.0; 4],
            t: 0.0,
            seq: 0,
            leak: None,
            stuck: None,
            drop: None,
            freeze: None,
            supply_pa: 200e3,
            contact: false,
            noise: 1,
            tau_s: 0.04,
            gauge_offset_pa: 0.0,
            travel_m: None,
        }
    }
    fn advance(&mut self, cmd: &Command, dt: f64) {
        for ch in 0..4 {
            if self.stuck == Some(ch) && !cmd.vented(ch) {
                continue;
            }
            let target = if cmd.vented(ch) {
                0.0
            } else {
                cmd.setpoint_pa[ch].min(self.supply_pa)
            };
            self.p[ch] += (target - self.p[ch]) * (dt / self.tau_s).min(1.0);
            if self.leak == Some(ch) {
                self.p[ch] -= 8e3 * (dt / 0.04).min(1.0); // sags 8 kPa below target
            }
        }
        self.t += dt;
    }
    fn sample(&mut self) -> Sample {
        self.seq += 1;
        let mut pressure_pa = [None; MAX_CHANNELS];
        #[allow(clippy::needless_range_loop)]
        // ch indexes both the pressures and the fault channels
        for ch in 0..4 {
            // Deterministic pseudo-noise, quantised to 0.1 kPa.
            self.noise = self
                .noise
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let n = ((self.noise >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 600.0;
            let mut v = ((self.p[ch] + self.gauge_offset_pa + n) / 100.0).round() * 100.0;
            if let Some((c, fv)) = self.freeze
                && c == ch
            {
                v = fv;
            }
            pressure_pa[ch] = if self.drop == Some(ch) { None } else { Some(v) };
        }
        Sample {
            time_s: self.t,
            seq: self.seq,
            pressure_pa,
            supply_pa: Some(self.supply_pa),
            tip_contact: self.contact,
            travel_m: self.travel_m,
        }
    }
}

struct Run {
    ctl: Controller,
    rig: FakeRig,
    max_seen: [f64; 4],
    stages: Vec<Stage>,
}

impl Run {
    fn new(tube: f64) -> Self {
        let mut ctl = Controller::new(&segments(tube), GaitConfig::default());
        ctl.request(Request::Start, 0.0);
        Self {
            ctl,
            rig: FakeRig::new(),
            max_seen: [0.0; 4],
            stages: vec![],
        }
    }
    fn run_for(&mut self, seconds: f64, mut each: impl FnMut(&mut Self)) {
        let n = (seconds / 1e-3) as usize;
        for _ in 0..n {
            let s = self.rig.sample();
            let cmd = self.ctl.step(self.rig.t, Some(&s));
            for ch in 0..4 {
                if !cmd.vented(ch) {
                    self.max_seen[ch] = self.max_seen[ch].max(cmd.setpoint_pa[ch]);
                }
            }
            if self.stages.last() != Some(&self.ctl.stage()) {
                self.stages.push(self.ctl.stage());
            }
            self.rig.advance(&cmd, 1e-3);
            each(self);
        }
    }
}

#[test]
fn crawls_through_the_cycle_in_order_on_settled_pressures() {
    let mut r = Run::new(6.5e-3);
    let plan = *r.ctl.plan().expect("planned");
    assert!(
        plan.rear_anchor_pa > 80e3 && plan.rear_anchor_pa < 150e3,
        "{plan:?}"
    );
    assert!(plan.rear_hold_n >= plan.push_force_n * 1.5 * 0.999);
    r.run_for(20.0, |_| {});
    assert_eq!(r.ctl.mode(), Mode::Running, "{:?}", r.ctl.status().fault);
    let expect: Vec<Stage> = (0..6).map(Stage::Crawl).collect();
    assert_eq!(&r.stages[..6], &expect[..]);
    assert_eq!(&r.stages[6..12], &expect[..]);
    assert!(r.ctl.status().cycles >= 2);
    // A slower plant makes the phases longer: completion follows the pressure, not a clock.
    let mut slow = Run::new(6.5e-3);
    slow.rig.tau_s = 0.25;
    slow.run_for(20.0, |_| {});
    assert_eq!(
        slow.ctl.mode(),
        Mode::Running,
        "{:?}",
        slow.ctl.status().fault
    );
    let (fast_n, slow_n) = (r.ctl.status().cycles, slow.ctl.status().cycles);
    assert!(
        slow_n >= 1 && slow_n < fast_n,
        "slow plant {slow_n} cycles, fast {fast_n}"
    );
}

#[test]
fn phase_ends_only_when_the_pressure_is_in_band() {
    let mut r = Run::new(6.5e-3);
    // Supply too low for the anchor's target: the phase must not complete, then time out.
    r.rig.supply_pa = 60e3;
    let cfg_min = GaitConfig {
        min_supply_pa: 10e3,
        ..GaitConfig::default()
    };
    r.ctl = Controller::new(&segments(6.5e-3), cfg_min);
    r.ctl.request(Request::Start, 0.0);
    r.run_for(3.0, |_| {});
    assert_eq!(
        r.ctl.stage(),
        Stage::Crawl(0),
        "moved on without reaching the target"
    );
    r.run_for(10.0, |_| {});
    assert_eq!(r.ctl.mode(), Mode::Faulted);
    assert!(
        matches!(
            r.ctl.status().fault,
            Some(Fault::Leak { .. } | Fault::SettleTimeout { .. })
        ),
        "{:?}",
        r.ctl.status().fault
    );
}

/// A gauge that reads 8 kPa high: the nominal controller waits for a reading the regulator
/// never gives (it holds the manifold at the set-point) and faults; a controller that
/// believes the offset (a calibrated `[effects] sensor_offset_pa`) reads the manifold's
/// pressure and crawls on.
#[test]
fn a_believed_sensor_offset_turns_readings_back_into_manifold_pressures() {
    let run = |believed_pa: f64| {
        let mut segs = segments(6.5e-3);
        for s in &mut segs {
            s.actuator.effects.sensor_offset_pa = believed_pa;
        }
        let mut r = Run::new(6.5e-3);
        r.ctl = Controller::new(&segs, GaitConfig::default());
        r.ctl.request(Request::Start, 0.0);
        r.rig.gauge_offset_pa = 8e3;
        r.run_for(12.0, |_| {});
        r
    };
    let nominal = run(0.0);
    assert_eq!(nominal.ctl.mode(), Mode::Faulted, "{:?}", nominal.stages);
    let believed = run(8e3);
    assert_eq!(
        believed.ctl.status().fault,
        None,
        "stages {:?}",
        believed.stages
    );
    assert!(
        believed.stages.len() >= 4,
        "the calibrated controller should crawl on: {:?}",
        believed.stages
    );
}

#[test]
fn a_tube_too_wide_to_anchor_in_is_refused_with_the_reason_and_vented() {
    let mut ctl = Controller::new(&segments(20e-3), GaitConfig::default());
    assert_eq!(ctl.mode(), Mode::Faulted);
    let msg = ctl.status().fault.unwrap().to_string();
    assert!(
        msg.contains("too wide") && msg.contains("40.0 mm tube"),
        "{msg}"
    );
    ctl.request(Request::Start, 0.0);
    let cmd = ctl.step(0.0, None);
    assert_eq!(cmd.vent_mask, u8::MAX);
}

fn fault_after(
    setup: impl FnOnce(&mut FakeRig),
    at_s: f64,
    total_s: f64,
    change: impl Fn(&mut FakeRig),
) -> (Fault, [f64; 4]) {
    let mut r = Run::new(6.5e-3);
    setup(&mut r.rig);
    let mut done = false;
    r.run_for(total_s, |s| {
        if !done && s.rig.t >= at_s {
            change(&mut s.rig);
            done = true;
        }
    });
    assert_eq!(
        r.ctl.mode(),
        Mode::Faulted,
        "no fault; stage {:?}",
        r.ctl.stage()
    );
    // Safe state: vented, and the fake rig drains.
    let cmd = r.ctl.step(r.rig.t, None);
    assert_eq!(cmd.vent_mask, u8::MAX);
    (r.ctl.status().fault.unwrap(), r.rig.p)
}

#[test]
fn each_fault_is_detected_named_and_vented() {
    let (f, _) = fault_after(|_| {}, 3.0, 6.0, |r| r.drop = Some(2));
    assert_eq!(f.kind(), "sensor_dropout", "{f}");
    let (f, _) = fault_after(|_| {}, 3.0, 6.0, |r| r.freeze = Some((0, r.p[0])));
    assert_eq!(f.kind(), "sensor_frozen", "{f}");
    let (f, _) = fault_after(|_| {}, 3.0, 6.0, |r| r.supply_pa = 20e3);
    assert_eq!(f.kind(), "supply_lost", "{f}");
    let (f, _) = fault_after(|r| r.stuck = Some(1), 0.0, 8.0, |_| {});
    assert_eq!(f.kind(), "valve_stuck", "{f}");
    assert!(f.to_string().contains("extender"));
    let (f, _) = fault_after(|_| {}, 0.5, 12.0, |r| r.leak = Some(0));
    assert_eq!(f.kind(), "leak", "{f}");
    assert!(f.to_string().contains("rear anchor"));
}

/// A link that dies just as a phase changes a set-point is a dropout, not a stuck valve,
/// even where the sample timeout is as long as the follow time (the HIL configurations'
/// 0.5 s): the reading that "stayed" is only the last one before the link went.
#[test]
fn a_link_lost_at_a_set_point_change_is_a_dropout_not_a_stuck_valve() {
    let cfg = GaitConfig {
        sample_timeout_s: 0.5,
        ..GaitConfig::default()
    };
    let mut r = Run::new(6.5e-3);
    r.ctl = Controller::new(&segments(6.5e-3), cfg);
    r.ctl.request(Request::Start, 0.0);
    // The first phase raises the rear anchor (channel 0) at t = 0; its readings stop at once.
    r.run_for(0.002, |_| {});
    r.rig.drop = Some(0);
    r.run_for(2.0, |_| {});
    let f = r.ctl.status().fault.expect("faulted");
    assert_eq!(f.kind(), "sensor_dropout", "{f}");
}

/// One reading far above the limit (a corrupted frame on a link without a checksum, a
/// spike) does not vent the worm; the same reading twice in a row does. Likewise a single
/// supply reading of 0.
#[test]
fn a_single_wild_reading_is_not_a_fault_but_a_repeated_one_is() {
    let spike = |repeats: u32, supply: bool| {
        let mut r = Run::new(6.5e-3);
        r.run_for(3.0, |_| {});
        assert_eq!(r.ctl.mode(), Mode::Running);
        for _ in 0..repeats {
            let mut s = r.rig.sample();
            if supply {
                s.supply_pa = Some(0.0);
            } else {
                s.pressure_pa[0] = Some(260e3);
            }
            let cmd = r.ctl.step(r.rig.t, Some(&s));
            r.rig.advance(&cmd, 1e-3);
        }
        r.run_for(0.5, |_| {});
        (r.ctl.mode(), r.ctl.status().fault)
    };
    assert_eq!(spike(1, false).0, Mode::Running);
    let (mode, fault) = spike(2, false);
    assert_eq!(mode, Mode::Faulted);
    assert_eq!(fault.unwrap().kind(), "over_pressure");
    assert_eq!(spike(1, true).0, Mode::Running);
    let (mode, fault) = spike(2, true);
    assert_eq!(mode, Mode::Faulted);
    assert_eq!(fault.unwrap().kind(), "supply_lost");
}

#[test]
fn pause_holds_resume_continues_stop_vents() {
    let mut r = Run::new(6.5e-3);
    r.run_for(0.3, |_| {});
    let held = r.ctl.commanded_pa(Role::RearAnchor);
    assert!(held > 0.0);
    r.ctl.request(Request::Pause, r.rig.t);
    r.run_for(20.0, |_| {}); // far longer than any timeout: the clocks are stopped
    assert_eq!(r.ctl.mode(), Mode::Paused);
    assert_eq!(r.ctl.commanded_pa(Role::RearAnchor), held);
    assert_eq!(
        r.stages.len(),
        1,
        "no progress while paused: {:?}",
        r.stages
    );
    r.ctl.request(Request::Resume, r.rig.t);
    r.run_for(3.0, |_| {});
    assert_eq!(r.ctl.mode(), Mode::Running);
    assert!(r.stages.len() >= 3, "{:?}", r.stages);
    r.ctl.request(Request::Stop, r.rig.t);
    let cmd = r.ctl.step(r.rig.t, None);
    assert_eq!(r.ctl.mode(), Mode::Stopped);
    assert_eq!(cmd.vent_mask, u8::MAX);
}

#[test]
fn reaching_the_plate_starts_the_insertion() {
    let mut r = Run::new(6.5e-3);
    r.run_for(10.0, |s| {
        // Touch the plate the second time the extender inflates.
        if s.ctl.status().cycles >= 1 && s.ctl.stage() == Stage::Crawl(2) && s.rig.p[1] > 20e3 {
            s.rig.contact = true;
        }
        if s.ctl.stage() == Stage::Backoff {
            s.rig.contact = false;
        }
    });
    let st = r.ctl.status();
    assert!(r.stages.contains(&Stage::Backoff), "{:?}", r.stages);
    assert!(
        r.stages.contains(&Stage::CalibrationTwist),
        "{:?} {:?}",
        r.stages,
        st.fault
    );
}

impl Run {
    /// A controller left idle (no Start): goals come by request.
    fn idle(tube: f64) -> Self {
        Self {
            ctl: Controller::new(&segments(tube), GaitConfig::default()),
            rig: FakeRig::new(),
            max_seen: [0.0; 4],
            stages: vec![],
        }
    }
}

#[test]
fn a_crawl_goal_ends_holding_with_the_anchors_on_and_an_outcome() {
    let mut r = Run::idle(6.5e-3);
    r.ctl
        .try_request(
            Request::Crawl {
                cycles: 2,
                distance_m: 0.0,
            },
            0.0,
        )
        .unwrap();
    let busy = r.ctl.try_request(
        Request::Crawl {
            cycles: 1,
            distance_m: 0.0,
        },
        0.0,
    );
    assert!(busy.unwrap_err().0.contains("running"));
    r.run_for(30.0, |_| {});
    assert_eq!(r.ctl.mode(), Mode::Holding, "{:?}", r.ctl.status());
    let out = r.ctl.take_outcome().expect("an outcome");
    assert!(out.success && !out.canceled && out.cycles == 2, "{out:?}");
    assert!(r.ctl.take_outcome().is_none(), "taken once");
    // Holding: both anchors inflated, extender vented, nothing moves on; the message says
    // so, and names its distance as the model's estimate (the outcome's).
    assert!(r.ctl.commanded_pa(Role::RearAnchor) > 80e3);
    assert!(r.ctl.commanded_pa(Role::FrontAnchor) > 80e3);
    assert_eq!(r.ctl.commanded_pa(Role::Extender), 0.0);
    assert_eq!(
        out.message,
        format!(
            "crawled {:.1} mm by the model's estimate in 2 cycles; holding: both anchors on, \
             extender vented",
            out.distance_m * 1e3
        )
    );
    assert_eq!(out.distance_m, r.ctl.status().distance_estimate_m);
    let stages = r.stages.len();
    r.run_for(10.0, |_| {});
    assert_eq!(r.stages.len(), stages);
    // From the hold a distance goal goes on with the cycle.
    r.ctl
        .try_request(
            Request::Crawl {
                cycles: 0,
                distance_m: 1e-3,
            },
            r.rig.t,
        )
        .unwrap();
    r.run_for(10.0, |_| {});
    let out = r.ctl.take_outcome().expect("an outcome");
    assert!(
        out.success && out.cycles == 1 && out.distance_m >= 1e-3,
        "{out:?}"
    );
}

#[test]
fn cancel_ends_at_a_hold_and_says_so() {
    let mut r = Run::idle(6.5e-3);
    assert!(
        r.ctl.try_request(Request::Cancel, 0.0).is_err(),
        "nothing to cancel"
    );
    r.ctl
        .try_request(
            Request::Crawl {
                cycles: 0,
                distance_m: 0.0,
            },
            0.0,
        )
        .unwrap();
    r.run_for(1.2, |_| {});
    r.ctl.try_request(Request::Cancel, r.rig.t).unwrap();
    r.run_for(8.0, |_| {});
    assert_eq!(r.ctl.mode(), Mode::Holding);
    let out = r.ctl.take_outcome().unwrap();
    assert!(out.canceled && !out.success, "{out:?}");
    // Cancelled while extending: the cycle completes, then both anchors hold.
    assert_eq!(out.cycles, 1, "{out:?}");
    assert!(r.ctl.commanded_pa(Role::RearAnchor) > 80e3, "anchor holds");
    assert!(r.ctl.commanded_pa(Role::FrontAnchor) > 80e3, "anchor holds");
    assert_eq!(
        r.ctl.commanded_pa(Role::Extender),
        0.0,
        "nothing half-pressurised"
    );
    assert!(
        out.message.starts_with("cancelled: crawled ")
            && out.message.contains("by the model's estimate in 1 cycles")
            && out
                .message
                .ends_with("holding: both anchors on, extender vented"),
        "{out:?}"
    );
}

#[test]
fn a_cancel_in_the_first_phase_holds_on_the_rear_anchor_and_says_so() {
    let mut r = Run::idle(6.5e-3);
    r.ctl
        .try_request(
            Request::Crawl {
                cycles: 0,
                distance_m: 0.0,
            },
            0.0,
        )
        .unwrap();
    // The rear anchor is still filling; the front one has never been on.
    r.run_for(0.2, |_| {});
    assert_eq!(r.ctl.stage(), Stage::Crawl(0));
    r.ctl.try_request(Request::Cancel, r.rig.t).unwrap();
    r.run_for(3.0, |_| {});
    assert_eq!(r.ctl.mode(), Mode::Holding);
    let out = r.ctl.take_outcome().unwrap();
    assert!(out.canceled && out.cycles == 0, "{out:?}");
    assert!(r.ctl.commanded_pa(Role::RearAnchor) > 80e3);
    assert_eq!(r.ctl.commanded_pa(Role::FrontAnchor), 0.0);
    assert_eq!(r.ctl.commanded_pa(Role::Extender), 0.0);
    assert!(
        out.message
            .ends_with("holding: rear anchor on, front anchor and extender vented"),
        "{out:?}"
    );
}

#[test]
fn insert_needs_the_plate_and_manual_pressure_is_refused_with_the_limit() {
    let mut r = Run::idle(6.5e-3);
    let e = r
        .ctl
        .try_request(
            Request::Insert {
                hole_angle_rad: -0.5,
                tolerance_rad: 0.4,
            },
            0.0,
        )
        .unwrap_err();
    assert!(e.0.contains("end plate"), "{e}");
    for bad in [f64::NAN, -1.0, 121e3, f64::INFINITY] {
        let e = r
            .ctl
            .try_request(
                Request::SetPressure {
                    role: Role::Extender,
                    pressure_pa: bad,
                },
                0.0,
            )
            .unwrap_err();
        assert!(e.0.contains("120.0 kPa"), "{bad}: {e}");
    }
    assert_eq!(r.ctl.mode(), Mode::Idle, "nothing changed");
    r.ctl
        .try_request(
            Request::SetPressure {
                role: Role::Extender,
                pressure_pa: 30e3,
            },
            0.0,
        )
        .unwrap();
    r.run_for(1.0, |_| {});
    assert_eq!(r.ctl.mode(), Mode::Manual);
    assert!((r.rig.p[1] - 30e3).abs() < 2e3, "{}", r.rig.p[1]);
    let e = r
        .ctl
        .try_request(
            Request::Crawl {
                cycles: 1,
                distance_m: 0.0,
            },
            r.rig.t,
        )
        .unwrap_err();
    assert!(e.0.contains("vent first"), "{e}");
    r.ctl
        .try_request(Request::VentSegment(Role::Extender), r.rig.t)
        .unwrap();
    assert_eq!(r.ctl.mode(), Mode::Stopped);
}

#[test]
fn a_crawl_goal_stops_at_the_plate_and_an_insert_goal_takes_over() {
    let mut r = Run::idle(6.5e-3);
    r.ctl
        .try_request(
            Request::Crawl {
                cycles: 0,
                distance_m: 0.0,
            },
            0.0,
        )
        .unwrap();
    r.run_for(10.0, |s| {
        if s.ctl.status().cycles >= 1 && s.ctl.stage() == Stage::Crawl(2) && s.rig.p[1] > 20e3 {
            s.rig.contact = true;
        }
        if s.ctl.stage() == Stage::Backoff {
            s.rig.contact = false;
        }
    });
    let st = r.ctl.status();
    assert_eq!(st.mode, Mode::Holding, "{st:?}");
    assert!(st.at_plate);
    // At the plate the hold is on the rear anchor: the front one stays vented (it was off
    // while extending, when the tips touched) because the insertion pushes the front.
    assert!(r.ctl.commanded_pa(Role::RearAnchor) > 80e3);
    assert_eq!(r.ctl.commanded_pa(Role::FrontAnchor), 0.0);
    assert_eq!(r.ctl.commanded_pa(Role::Extender), 0.0);
    let out = r.ctl.take_outcome().unwrap();
    assert!(out.success, "{out:?}");
    assert_eq!(
        out.message,
        format!(
            "reached the end plate after {:.1} mm by the model's estimate ({} cycles); holding: \
             rear anchor on, front anchor and extender vented (the front free for the \
             insertion's pushes); ready to insert",
            out.distance_m * 1e3,
            out.cycles
        )
    );
    assert!(
        !r.stages.contains(&Stage::CalibrationTwist),
        "the crawl goal does not insert"
    );
    let e = r
        .ctl
        .try_request(
            Request::Crawl {
                cycles: 1,
                distance_m: 0.0,
            },
            r.rig.t,
        )
        .unwrap_err();
    assert!(e.0.contains("end plate"), "{e}");
    r.ctl
        .try_request(
            Request::Insert {
                hole_angle_rad: -0.5,
                tolerance_rad: 0.4,
            },
            r.rig.t,
        )
        .unwrap();
    r.run_for(3.0, |_| {});
    assert!(
        r.stages.contains(&Stage::CalibrationTwist),
        "{:?}",
        r.stages
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
    /// Whatever the samples and requests, set-points stay within limits and rates.
    #[test]
    fn commands_never_exceed_limits(
        events in prop::collection::vec((0..14u8, prop::array::uniform4(prop::option::of(-50e3..400e3f64)), any::<bool>(), 0.0..300e3f64), 1..400),
        seed_gap in 1e-4..5e-3f64,
    ) {
        let segs = segments(6.5e-3);
        let mut ctl = Controller::new(&segs, GaitConfig::default());
        let mut t = 0.0;
        let mut last = [0.0f64; 4];
        for (i, (req, pressures, contact, supply)) in events.into_iter().enumerate() {
            match req {
                0 => ctl.request(Request::Start, t),
                1 => ctl.request(Request::Pause, t),
                2 => ctl.request(Request::Resume, t),
                3 if i % 17 == 0 => ctl.request(Request::Stop, t),
                // Goals and manual requests with values from the sample: refusals are fine,
                // limits must hold whatever is asked.
                6 => ctl.request(Request::Crawl { cycles: (i % 3) as u32, distance_m: 0.0 }, t),
                7 => ctl.request(Request::Insert { hole_angle_rad: -0.5, tolerance_rad: 0.4 }, t),
                8 => ctl.request(Request::Cancel, t),
                9 => ctl.request(Request::ClearFaults, t),
                10 => ctl.request(Request::SetPressure { role: Role::ALL[i % 4], pressure_pa: pressures[0].unwrap_or(f64::NAN) }, t),
                11 => ctl.request(Request::VentSegment(Role::ALL[i % 4]), t),
                _ => {}
            }
            let mut p = [None; MAX_CHANNELS];
            p[..4].copy_from_slice(&pressures);
            let s = Sample { time_s: t, seq: i as u32, pressure_pa: p, supply_pa: Some(supply), tip_contact: contact, travel_m: None };
            let cmd = ctl.step(t, Some(&s));
            for (k, seg) in segs.iter().enumerate() {
                let sp = if cmd.vented(seg.channel) { 0.0 } else { cmd.setpoint_pa[seg.channel] };
                prop_assert!(sp <= seg.max_pressure_pa, "{} commanded {sp}", seg.name);
                prop_assert!(sp >= 0.0);
                let dt = if i == 0 { 0.0 } else { seed_gap };
                prop_assert!(sp - last[k] <= seg.max_rate_pa_per_s * dt + 1e-6, "{} rose {} in {dt}", seg.name, sp - last[k]);
                last[k] = sp;
            }
            t += seed_gap;
        }
    }
}

/// Steps until the controller enters `stage` (at most `max_s` seconds).
fn run_until(r: &mut Run, stage: Stage, max_s: f64) {
    for _ in 0..(max_s / 1e-3) as usize {
        r.run_for(1e-3, |_| {});
        if r.ctl.stage() == stage {
            return;
        }
    }
    panic!("never reached {stage:?}: at {:?}", r.ctl.stage());
}

#[test]
fn a_rear_slip_on_the_tether_encoder_is_seen_and_the_gait_backs_off_instead_of_faulting() {
    let mut r = Run::new(6.5e-3);
    r.rig.travel_m = Some(0.10);
    let band = GaitConfig::default().settle_band_pa;
    let limit = r.ctl.limit_pa(Role::RearAnchor);
    let plan = *r.ctl.plan().expect("planned");
    // A held rear anchor with a still tether: nothing is seen, whatever the rest does.
    r.run_for(12.0, |_| {});
    assert!(r.ctl.cycles() >= 1, "{:?}", r.ctl.stage());
    assert_eq!(r.ctl.status().slips_detected, 0);
    // The rear end goes back 0.5 mm while the rear anchor holds the extension: one slip.
    run_until(&mut r, Stage::Crawl(2), 15.0);
    r.rig.travel_m = Some(0.0995);
    r.run_for(0.05, |_| {});
    let st = r.ctl.status();
    assert_eq!(st.slips_detected, 1);
    assert_eq!(
        st.mode,
        Mode::Running,
        "backs off, does not fault: {:?}",
        st.fault
    );
    assert_eq!(st.backoff, 0, "a cycle keeps the rules it began with");
    run_until(&mut r, Stage::Crawl(1), 15.0);
    assert_eq!(r.ctl.status().backoff, 1);
    // Another slip: from the next cycle the anchors fill to their limit (less two bands).
    run_until(&mut r, Stage::Crawl(2), 15.0);
    r.rig.travel_m = Some(0.0990);
    r.run_for(0.05, |_| {});
    assert_eq!(r.ctl.status().slips_detected, 2);
    run_until(&mut r, Stage::Crawl(1), 15.0);
    assert_eq!(r.ctl.status().backoff, 2);
    assert!(
        (r.ctl.commanded_pa(Role::RearAnchor) - (limit - 2.0 * band)).abs() < 1.0,
        "rear at {} Pa, limit {limit}, plan {}",
        r.ctl.commanded_pa(Role::RearAnchor),
        plan.rear_anchor_pa
    );
    // Never above the limit, and still crawling.
    r.run_for(10.0, |_| {});
    assert!(r.max_seen[0] <= limit + 1e-9, "{:?}", r.max_seen);
    assert_eq!(r.ctl.mode(), Mode::Running, "{:?}", r.ctl.status().fault);
    assert_eq!(r.ctl.status().backoff, 2, "at most two levels");
}

#[test]
fn without_a_tether_encoder_nothing_is_judged() {
    let mut r = Run::new(6.5e-3);
    r.run_for(20.0, |_| {});
    let st = r.ctl.status();
    assert_eq!((st.slips_detected, st.backoff), (0, 0));
    // A reading that is not a number is no reading.
    let mut r = Run::new(6.5e-3);
    r.rig.travel_m = Some(f64::NAN);
    r.run_for(20.0, |_| {});
    assert_eq!(r.ctl.status().slips_detected, 0);
    assert_eq!(r.ctl.mode(), Mode::Running);
}

/// `stroke_mm = "auto"`: the longest stroke the plan takes is one it takes, and 0.01 mm more
/// is refused for the reason that bounds it (the extender's reach for the insertion's push
/// on the default worm); a wider tube, where the anchors need more pressure for the same
/// push, bounds it by the anchors instead, or refuses the worm outright.
#[test]
fn the_longest_stroke_is_planned_and_a_hundredth_of_a_millimetre_more_is_not() {
    let segs = segments(6.5e-3);
    let gait = GaitConfig::default();
    let s = softworm_control::longest_stroke_m(&segs, &gait).unwrap();
    println!("longest stroke {:.2} mm", s * 1e3);
    assert!(s > gait.stroke_m, "no longer than the 6 mm default: {s}");
    let at = |stroke_m: f64| {
        softworm_control::plan(
            &segs,
            &GaitConfig {
                stroke_m,
                ..gait.clone()
            },
        )
    };
    let (p, _) = at(s).unwrap();
    assert!((p.stroke_m - s).abs() < 1e-6);
    assert!(p.push_max_pa <= segs[1].max_pressure_pa);
    match at(s + 1e-5) {
        Err(softworm_control::PlanError::Stroke { .. }) => {}
        other => panic!("0.01 mm more: {:?}", other.map(|(p, _)| p)),
    }
    // The anchors bound it in a wider tube (16 mm), where the push costs more grip.
    let wide = segments(8.0e-3);
    let w = softworm_control::longest_stroke_m(&wide, &gait).unwrap();
    println!("in a 16 mm tube: {:.2} mm", w * 1e3);
    assert!(w < s);
    softworm_control::plan(
        &wide,
        &GaitConfig {
            stroke_m: w,
            ..gait.clone()
        },
    )
    .unwrap();
    assert!(matches!(
        softworm_control::plan(
            &wide,
            &GaitConfig {
                stroke_m: w + 1e-5,
                ..gait.clone()
            }
        ),
        Err(softworm_control::PlanError::CannotAnchor { .. })
    ));
}
