//! The runtime on the simulated plant, faster than real time: lifecycle, goals, refusals.

use softworm_config::Scenario;
use softworm_runtime::*;
use std::time::{Duration, Instant};

fn runtime(speed: f64) -> Runtime {
    runtime_of(Scenario::paper_worm(), speed)
}

fn runtime_of(sc: Scenario, speed: f64) -> Runtime {
    Runtime::spawn(
        RuntimeConfig {
            segments: sc.segments.clone(),
            gait: sc.gait.clone(),
            rate_hz: 1000.0,
            speed,
            realtime: RealtimePolicy::OFF,
            recorder: None,
            autostart: false,
            supervision: Default::default(),
            test_hooks: Default::default(),
        },
        Box::new(SimBackend::new(sc.plant.clone())),
    )
    .expect("runtime starts")
}

fn ask(h: &Handle, r: Request) -> Reply {
    h.request_blocking(r, Duration::from_secs(10))
        .expect("the loop answers")
}

fn wait_for(h: &Handle, what: &str, limit: Duration, f: impl Fn(&Snapshot) -> bool) -> Snapshot {
    let t0 = Instant::now();
    loop {
        let s = h.snapshot();
        if f(&s) {
            return s;
        }
        assert!(
            t0.elapsed() < limit,
            "{what}: not within {limit:?}; last state {s:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn lifecycle_goals_and_refusals_on_the_simulated_worm() {
    let rt = runtime(8.0);
    let h = rt.handle();
    let events = h.subscribe(10_000);
    let r = ask(
        &h,
        Request::Crawl {
            distance_m: 0.0,
            cycles: 1,
        },
    );
    assert!(!r.ok && r.message.contains("unconfigured"), "{r:?}");
    assert_eq!(r.refusal, Some(Refusal::State));
    let r = ask(&h, Request::Lifecycle(Transition::Configure));
    assert!(r.ok, "{r:?}");
    assert_eq!(r.refusal, None);
    let again = ask(&h, Request::Lifecycle(Transition::Configure));
    assert_eq!(again.refusal, Some(Refusal::State), "{again:?}");
    assert_eq!(h.snapshot().lifecycle, Lifecycle::Inactive);
    let r = ask(
        &h,
        Request::SetSegmentPressure {
            segment: "extender".into(),
            pressure_pa: 10e3,
        },
    );
    assert!(!r.ok && r.message.contains("inactive"), "{r:?}");
    assert!(ask(&h, Request::Lifecycle(Transition::Activate)).ok);
    // Out of range and NaN: refused with the limit, nothing commanded.
    let r = ask(
        &h,
        Request::SetSegmentPressure {
            segment: "extender".into(),
            pressure_pa: 500e3,
        },
    );
    assert!(!r.ok && r.message.contains("120.0 kPa"), "{r:?}");
    assert_eq!(r.refusal, Some(Refusal::Controller));
    let r = ask(
        &h,
        Request::SetSegmentPressure {
            segment: "extender".into(),
            pressure_pa: f64::NAN,
        },
    );
    assert!(!r.ok, "{r:?}");
    let r = ask(
        &h,
        Request::SetSegmentPressure {
            segment: "nose".into(),
            pressure_pa: 1e3,
        },
    );
    assert!(!r.ok && r.message.contains("unknown segment"), "{r:?}");
    assert_eq!(r.refusal, Some(Refusal::Value));
    assert!(h.snapshot().segments.iter().all(|s| s.vented));
    // Manual pressure, then vent.
    let r = ask(
        &h,
        Request::SetSegmentPressure {
            segment: "rear_anchor".into(),
            pressure_pa: 40e3,
        },
    );
    assert!(r.ok, "{r:?}");
    wait_for(&h, "rear anchor at 40 kPa", Duration::from_secs(10), |s| {
        (s.segments[0].pressure_pa - 40e3).abs() < 3e3
    });
    assert!(ask(&h, Request::Vent).ok);
    // A crawl goal of two cycles ends holding, with a result.
    let r = ask(
        &h,
        Request::Crawl {
            distance_m: 0.0,
            cycles: 2,
        },
    );
    assert!(r.ok, "{r:?}");
    let id = r.goal_id.expect("goal id");
    let r2 = ask(
        &h,
        Request::Crawl {
            distance_m: 0.0,
            cycles: 2,
        },
    );
    assert!(!r2.ok, "a second goal is refused: {r2:?}");
    assert_eq!(r2.refusal, Some(Refusal::Busy));
    let s = wait_for(&h, "crawl done", Duration::from_secs(20), |s| {
        s.goal.is_none()
    });
    assert_eq!(s.mode, Mode::Holding, "{s:?}");
    assert_eq!(s.cycles, 2);
    assert!(s.distance_m > 0.005, "{s:?}");
    let seen: Vec<_> = events.try_iter().collect();
    let results: Vec<_> = seen
        .iter()
        .filter_map(|e| match e {
            Event::GoalResult(r) => Some(r),
            _ => None,
        })
        .collect();
    assert_eq!(results.len(), 1, "{results:?}");
    assert!(
        results[0].success && results[0].id == id && results[0].cycles == 2,
        "{results:?}"
    );
    // The result's distance is the simulation's truth (the state's source); its message
    // quotes the model's estimate and says so, and says what is held.
    assert_eq!(s.distance_source, DistanceSource::SimTruth);
    let m = &results[0].message;
    assert!(
        m.starts_with("crawled ")
            && m.contains(" mm by the model's estimate in 2 cycles")
            && m.ends_with("holding: both anchors on, extender vented"),
        "{m}"
    );
    println!(
        "2 cycles: distance_m {:.2} mm (sim truth), message: {m}",
        results[0].distance_m * 1e3
    );
    // Goal requests carry the goal (for the recording of action goals), accepted or not;
    // other requests do not.
    let goals: Vec<_> = seen
        .iter()
        .filter_map(|e| match e {
            Event::Handled { goal, reply, .. } => Some((*goal, reply.ok, reply.goal_id)),
            _ => None,
        })
        .collect();
    let crawl2 = Some(GoalRequest::Crawl {
        distance_m: 0.0,
        cycles: 2,
    });
    assert!(goals.contains(&(crawl2, true, Some(id))), "{goals:?}");
    assert!(goals.contains(&(crawl2, false, None)), "{goals:?}");
    assert!(
        goals.iter().any(|g| g.0.is_none()),
        "vent and the lifecycle are not goals: {goals:?}"
    );
    // Insert before the plate: refused.
    let r = ask(
        &h,
        Request::Insert {
            hole_angle_rad: -0.5,
            tolerance_rad: 0.4,
        },
    );
    assert!(!r.ok && r.message.contains("end plate"), "{r:?}");
    // Cancel mid-crawl ends at a hold.
    assert!(
        ask(
            &h,
            Request::Crawl {
                distance_m: 0.0,
                cycles: 0
            }
        )
        .ok
    );
    std::thread::sleep(Duration::from_millis(300));
    assert!(ask(&h, Request::CancelGoal).ok);
    let s = wait_for(&h, "cancel done", Duration::from_secs(10), |s| {
        s.goal.is_none()
    });
    assert_eq!(s.mode, Mode::Holding);
    assert!(ask(&h, Request::Lifecycle(Transition::Deactivate)).ok);
    let s = wait_for(&h, "vented", Duration::from_secs(5), |s| {
        s.segments.iter().all(|x| x.vented)
    });
    assert_eq!(s.lifecycle, Lifecycle::Inactive);
    assert!(
        s.timing.iterations > 100 && s.timing.p50_s > 0.0,
        "{:?}",
        s.timing
    );
    rt.shutdown();
}

/// The operator's requests (teleop): vent one segment, pause and resume a goal.
#[test]
fn vent_one_segment_pause_and_resume() {
    let rt = runtime(8.0);
    let h = rt.handle();
    let r = ask(&h, Request::Pause);
    assert!(!r.ok && r.message.contains("unconfigured"), "{r:?}");
    assert!(ask(&h, Request::Lifecycle(Transition::Configure)).ok);
    assert!(ask(&h, Request::Lifecycle(Transition::Activate)).ok);
    for seg in ["rear anchor", "extender"] {
        let r = ask(
            &h,
            Request::SetSegmentPressure {
                segment: seg.into(),
                pressure_pa: 30e3,
            },
        );
        assert!(r.ok, "{r:?}");
    }
    wait_for(&h, "both at 30 kPa", Duration::from_secs(10), |s| {
        (s.segments[0].pressure_pa - 30e3).abs() < 3e3
            && (s.segments[1].pressure_pa - 30e3).abs() < 3e3
    });
    let r = ask(
        &h,
        Request::VentSegment {
            segment: "extender".into(),
        },
    );
    assert!(r.ok, "{r:?}");
    let s = wait_for(&h, "extender vented", Duration::from_secs(10), |s| {
        s.segments[1].pressure_pa < 3e3
    });
    assert!(
        (s.segments[0].pressure_pa - 30e3).abs() < 3e3 && s.mode == Mode::Manual,
        "the rear anchor keeps its pressure: {s:?}"
    );
    let r = ask(
        &h,
        Request::VentSegment {
            segment: "nose".into(),
        },
    );
    assert!(!r.ok && r.message.contains("unknown segment"), "{r:?}");
    assert!(ask(&h, Request::Vent).ok);
    let r = ask(&h, Request::Resume);
    assert!(!r.ok, "nothing paused: {r:?}");
    assert!(
        ask(
            &h,
            Request::Crawl {
                distance_m: 0.0,
                cycles: 0
            }
        )
        .ok
    );
    let r = ask(&h, Request::Pause);
    assert!(r.ok, "{r:?}");
    let s = wait_for(&h, "paused", Duration::from_secs(5), |s| {
        s.mode == Mode::Paused
    });
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        h.snapshot().stage,
        s.stage,
        "the stage does not move while paused"
    );
    let r = ask(
        &h,
        Request::VentSegment {
            segment: "extender".into(),
        },
    );
    assert!(!r.ok && r.message.contains("goal is running"), "{r:?}");
    assert!(ask(&h, Request::Resume).ok);
    wait_for(&h, "running again", Duration::from_secs(5), |s| {
        s.mode == Mode::Running
    });
    assert!(ask(&h, Request::Stop).ok);
}

/// A rig that refuses every command that pressurises (as a board's driver refuses one above
/// its configured limit).
struct Refusing(Box<dyn softworm_hal::PressureRig + Send>);

impl softworm_hal::PressureRig for Refusing {
    fn channels(&self) -> usize {
        self.0.channels()
    }
    fn send(&mut self, cmd: &softworm_hal::Command) -> Result<(), softworm_hal::RigError> {
        if (0..self.channels()).any(|c| !cmd.vented(c)) {
            return Err(softworm_hal::RigError::Rejected(
                "channel 0: the board's limit is lower".into(),
            ));
        }
        self.0.send(cmd)
    }
    fn poll(&mut self) -> Result<Option<softworm_hal::Sample>, softworm_hal::RigError> {
        self.0.poll()
    }
    fn set_time(&mut self, now_s: f64) {
        self.0.set_time(now_s);
    }
    fn acknowledged(&self) -> Option<softworm_hal::Command> {
        self.0.acknowledged()
    }
}

struct RefusingBackend(SimBackend);

impl softworm_hal::RigBackend for RefusingBackend {
    fn connect(
        &mut self,
    ) -> Result<Box<dyn softworm_hal::PressureRig + Send>, softworm_hal::RigError> {
        Ok(Box::new(Refusing(self.0.connect()?)))
    }
    fn disconnect(&mut self) {}
    fn describe(&self) -> String {
        "a refusing rig".into()
    }
}

#[test]
fn a_command_the_rig_rejects_is_a_fault_and_never_shown_as_the_set_point() {
    let sc = Scenario::paper_worm();
    let rt = Runtime::spawn(
        RuntimeConfig {
            segments: sc.segments.clone(),
            gait: sc.gait.clone(),
            rate_hz: 1000.0,
            speed: 1.0,
            realtime: RealtimePolicy::OFF,
            recorder: None,
            autostart: true,
            supervision: Default::default(),
            test_hooks: Default::default(),
        },
        Box::new(RefusingBackend(SimBackend::new(sc.plant.clone()))),
    )
    .unwrap();
    let h = rt.handle();
    wait_for(&h, "active", Duration::from_secs(20), |s| {
        s.lifecycle == Lifecycle::Active
    });
    let events = h.subscribe(1000);
    let r = ask(
        &h,
        Request::SetSegmentPressure {
            segment: "extender".into(),
            pressure_pa: 40e3,
        },
    );
    assert!(r.ok, "the controller accepts it: {r:?}");
    let s = wait_for(&h, "faulted", Duration::from_secs(10), |s| {
        !s.faults.is_empty()
    });
    assert!(s.faults[0].contains("rejected"), "{:?}", s.faults);
    // What the rig has, not what was asked: never 40 kPa.
    assert_eq!(s.segments[1].setpoint_pa, 0.0, "{s:?}");
    let fault = events.try_iter().find_map(|e| match e {
        Event::Fault { message, .. } => Some(message),
        _ => None,
    });
    assert!(
        fault.is_some_and(|m| m.contains("the board's limit is lower")),
        "the fault names the rig's reason"
    );
    wait_for(&h, "error processed", Duration::from_secs(10), |s| {
        s.lifecycle == Lifecycle::Unconfigured
    });
}

#[test]
fn the_gait_mode_is_a_tunable_and_the_timed_gait_needs_the_lines_lags() {
    let rt = runtime(8.0);
    let h = rt.handle();
    assert_eq!(h.tunables().gait_mode, GaitMode::Sequential);
    let mut t = h.tunables();
    t.gait_mode = GaitMode::Timed;
    // The built-in worm gives no supply-line lags: the timed gait cannot read its actuators.
    let r = ask(&h, Request::SetTunables(t));
    assert!(!r.ok && r.message.contains("line_time_ms"), "{r:?}");
    assert_eq!(h.tunables().gait_mode, GaitMode::Sequential);
    drop(rt);

    // With the lags measured on the plant (as wormd does on the simulated worm) it is taken,
    // and the crawl that follows is timed: a cycle well under the sequential gait's 3.55 s.
    let mut sc = Scenario::paper_worm();
    (sc.gait.line_time_s, sc.gait.vent_time_s) =
        softworm_config::line_time_constants(&sc).expect("the lines' step test");
    let rt = runtime_of(sc, 8.0);
    let h = rt.handle();
    let r = ask(&h, Request::SetTunables(t));
    assert!(r.ok, "{r:?}");
    assert_eq!(h.tunables().gait_mode, GaitMode::Timed);
    assert!(ask(&h, Request::Lifecycle(Transition::Configure)).ok);
    assert!(ask(&h, Request::Lifecycle(Transition::Activate)).ok);
    let r = ask(
        &h,
        Request::Crawl {
            distance_m: 0.0,
            cycles: 3,
        },
    );
    assert!(r.ok, "{r:?}");
    let t0 = h.snapshot().time_s;
    let s = wait_for(&h, "three timed cycles", Duration::from_secs(60), |s| {
        s.cycles >= 3
    });
    let per_cycle_s = (s.time_s - t0) / 3.0;
    println!("timed cycle on the runtime: {per_cycle_s:.3} s (simulated)");
    assert!(per_cycle_s < 2.0, "{per_cycle_s} s per cycle");
}

#[test]
fn tunables_are_refused_by_kind_with_the_message_a_user_reads() {
    let sc = Scenario::paper_worm();
    let base = Tunables::of(&sc.segments, &sc.gait);
    let short = Tunables {
        stroke_m: 0.1e-3,
        ..base
    };
    let e = short.validate().unwrap_err();
    assert!(
        matches!(e, TunableError::OutOfRange { name: "stroke", .. }),
        "{e:?}"
    );
    assert_eq!(e.to_string(), "stroke must be 0.5 to 30 mm, got 0.1");
    // In range, but more than the extender gives below its limit.
    let long = Tunables {
        stroke_m: 29e-3,
        ..base
    };
    assert!(long.validate().is_ok());
    let e = long.planned(&sc.segments, &sc.gait).unwrap_err();
    assert!(matches!(e, TunableError::Unplannable(_)), "{e:?}");
    assert!(
        e.to_string()
            .starts_with("the model cannot honour these values: "),
        "{e}"
    );
    assert!(base.planned(&sc.segments, &sc.gait).is_ok());
}
