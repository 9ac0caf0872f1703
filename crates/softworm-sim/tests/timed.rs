//! The timed gait (`gait.mode = "timed"`): phases end on the model's state, the next anchor
//! pre-fills below its contact onset, the lines' lags measured on the plant before the run.
//! On the default tube with the set-point rate limit at 2,000 kPa/s (`config/worm-timed.toml`)
//! it inserts on every seed and hole angle tried, never slips, crawls several times faster
//! than the sequential gait and never faster than the plant-limited speed.

use softworm_control::{Controller, GaitMode, Mode};
use softworm_sim::{Scenario, plant_limit, run};

fn timed() -> Scenario {
    let mut sc = Scenario::paper_worm();
    for s in &mut sc.segments {
        s.max_rate_pa_per_s = 2_000e3;
    }
    sc.gait.mode = GaitMode::Timed;
    sc
}

#[test]
fn the_timed_gait_inserts_without_a_slip_faster_than_the_sequential_and_below_the_limit() {
    let limit_mm_s = plant_limit(&timed()).unwrap().speed_m_per_s * 1e3;
    let sequential_mm_s = run(&Scenario::paper_worm(), &mut |_, _| {})
        .unwrap()
        .report
        .mean_speed_mm_s;
    for (seed, hole_deg) in [(1, -30.0f64), (2, -12.0), (3, -50.0), (4, 140.0)] {
        let mut sc = timed();
        sc.plant.seed = seed;
        sc.plant.route.plate.hole_offset_rad = hole_deg.to_radians();
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        println!(
            "seed {seed}, holes {hole_deg} deg: {:.2} mm/s in {:.1} s, {} cycles, slips {:?}, \
             attempts {}, faults {:?} (sequential {sequential_mm_s:.2} mm/s, limit \
             {limit_mm_s:.2} mm/s)",
            r.mean_speed_mm_s, r.sim_time_s, r.cycles, r.slips, r.insertion_attempts, r.faults
        );
        assert!(r.peg_inserted && r.controller_inserted, "{:?}", r.faults);
        assert!(r.faults.is_empty(), "{:?}", r.faults);
        assert_eq!(r.slips, [0; 4], "an anchor slid while gripping");
        assert_eq!(
            (r.slips_detected, r.backoff),
            (0, 0),
            "a slip seen where none was"
        );
        assert!(r.mean_speed_mm_s > 4.0 * sequential_mm_s);
        assert!(r.mean_speed_mm_s < limit_mm_s);
    }
}

#[test]
fn the_timed_gait_refuses_to_run_without_knowing_the_lines() {
    // The controller alone, with no measured lags: it would read the manifolds' pressures
    // as the actuators' and end its phases early.
    let sc = timed();
    let ctl = Controller::new(&sc.segments, sc.gait.clone());
    assert_eq!(ctl.mode(), Mode::Faulted);
    let why = ctl.fault().unwrap().to_string();
    assert!(why.contains("line_time_ms"), "{why}");
}

/// Under a wrong belief (the closed-loop cases' hidden-truth plants, the controller told
/// the nominal worm) the timed gait stays safe: it inserts or ends vented, never commands
/// above a limit; how often an anchor slips is printed (the calibrated belief is the
/// closed loop's to give).
#[test]
fn under_a_wrong_belief_the_timed_gait_inserts_or_vents_and_never_exceeds_a_limit() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    for name in [
        "worm-hidden-anchor.toml",
        "worm-hidden-extender.toml",
        "worm-hidden-twister.toml",
    ] {
        let text = std::fs::read_to_string(dir.join(name)).unwrap();
        let mut sc = softworm_config::load_scenario(&text, &|f| {
            std::fs::read_to_string(dir.join(f)).map_err(|e| e.to_string())
        })
        .unwrap();
        for s in &mut sc.segments {
            s.max_rate_pa_per_s = 2_000e3;
        }
        sc.gait.mode = GaitMode::Timed;
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        println!(
            "{name}, nominal belief: inserted {}, {:.2} mm/s, slips {:?}, faults {:?}",
            r.peg_inserted, r.mean_speed_mm_s, r.slips, r.faults
        );
        assert!(r.peg_inserted || r.vented_at_end, "{name}: {:?}", r.faults);
        for i in 0..4 {
            assert!(
                r.max_commanded_pa[i] <= r.limit_pa[i],
                "{name}: segment {i}"
            );
        }
    }
}

/// A tube far more slippery than the controller believes (friction 0.23 against 0.6): the
/// insertion's pushes slide the rear anchor. With the tether encoder the gait sees the first
/// slip and raises the rear anchor to its limit, and the next push holds; without one it
/// sees nothing, and slips again. It never faults for it, never exceeds a limit.
#[test]
fn a_slip_seen_on_the_tether_encoder_backs_the_gait_off_and_the_next_push_holds() {
    let slippery = |encoder: bool| {
        let mut sc = timed();
        sc.plant.mechanics.static_friction = 0.23;
        sc.plant.mechanics.kinetic_friction = 0.18;
        if !encoder {
            sc.plant.sensor.tether_quantum_m = None;
        }
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        println!(
            "encoder {encoder}: slips {:?} at {:?}, seen {}, back-off {}, inserted {}, {:.2} mm/s, \
             highest set-points {:?} kPa",
            r.slips,
            r.slip_events
                .iter()
                .map(|e| (e.time_s, e.stage.as_str()))
                .collect::<Vec<_>>(),
            r.slips_detected,
            r.backoff,
            r.peg_inserted,
            r.mean_speed_mm_s,
            r.max_commanded_pa.map(|p| (p / 1e3).round())
        );
        assert!(r.faults.is_empty(), "{:?}", r.faults);
        assert!(r.peg_inserted && r.controller_inserted);
        for (p, l) in r.max_commanded_pa.iter().zip(r.limit_pa) {
            assert!(*p <= l + 1e-6, "{p} > {l}");
        }
        r
    };
    let seen = slippery(true);
    let blind = slippery(false);
    assert_eq!((blind.slips_detected, blind.backoff), (0, 0));
    assert!(seen.slips_detected >= 1);
    assert_eq!(seen.backoff, softworm_control::MAX_BACKOFF);
    let total = |r: &softworm_sim::RunReport| r.slips.iter().sum::<u32>();
    assert!(
        total(&blind) >= 2,
        "the blind run slips more than once: {:?}",
        blind.slips
    );
    assert!(
        total(&seen) < total(&blind),
        "{:?} against {:?}",
        seen.slips,
        blind.slips
    );
    // At the limit less two settle bands after the slip (the plan's pressure is lower).
    let limit = seen.limit_pa[0];
    assert!(seen.max_commanded_pa[0] > seen.plan.unwrap().rear_anchor_kpa * 1e3 + 1e3);
    assert!(seen.max_commanded_pa[0] <= limit);
}

/// Longer strokes bring the tips to the plate in other places; the insertion's pushes then
/// judge "in" from the model's tip advance, read through the supply line's lag (the timed
/// gait's ramps let the manifold lead the extender's cavity by 20 kPa at the touch, which
/// once called these misses "in"). Where the gait believes the prongs are in, they are.
#[test]
fn at_longer_strokes_the_gait_believes_the_prongs_in_only_when_they_are() {
    for (stroke_mm, hole_deg) in [(7.5, -20.0f64), (8.0, -20.0), (7.5, 140.0)] {
        let mut sc = timed();
        sc.gait.stroke_m = stroke_mm * 1e-3;
        sc.plant.route.plate.hole_offset_rad = hole_deg.to_radians();
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        println!(
            "stroke {stroke_mm} mm, holes {hole_deg} deg: controller {}, plant {}, {} attempts, \
             {:.2} mm/s, faults {:?}",
            r.controller_inserted,
            r.peg_inserted,
            r.insertion_attempts,
            r.mean_speed_mm_s,
            r.faults
        );
        assert_eq!(r.controller_inserted, r.peg_inserted, "a false \"in\"");
        assert!(r.peg_inserted, "{:?}", r.faults);
    }
}

/// An 8 mm stroke leaves the tips 2.7 mm clear of the plate after the back-off, less than the
/// calibration twist lengthens the twister (4 mm): they reach the plate while turning past
/// the holes and drop in with no contact. The calibration push then meets the twister's face,
/// an insertion depth past where the crawl touched the plate; taken for the plate, it made
/// every later push look short (`holes_not_found` at 140 and -40 deg, seed 1). The gait now
/// knows it from the crawl's touch, read through the model (the front anchor's lengthening
/// as it vents included), and stops there with the prongs in.
#[test]
fn a_calibration_twist_that_drops_the_prongs_in_is_seen_as_in() {
    for (seed, hole_deg) in [(1, 140.0f64), (1, -40.0), (3, 140.0), (5, -40.0)] {
        let mut sc = timed();
        sc.gait.stroke_m = 8e-3;
        sc.plant.seed = seed;
        sc.plant.route.plate.hole_offset_rad = hole_deg.to_radians();
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        println!(
            "seed {seed}, holes {hole_deg} deg: controller {}, plant {}, {} attempts, \
             {:.2} mm/s, slips {:?}, faults {:?}",
            r.controller_inserted,
            r.peg_inserted,
            r.insertion_attempts,
            r.mean_speed_mm_s,
            r.slips,
            r.faults
        );
        assert!(r.peg_inserted && r.controller_inserted, "{:?}", r.faults);
        assert!(r.faults.is_empty(), "{:?}", r.faults);
        assert_eq!(r.slips, [0; 4], "an anchor slid while gripping");
        // In during the calibration twist: no candidate angle was needed.
        assert_eq!(r.insertion_attempts, 0);
    }
}

/// Holes lined up with the untwisted prongs (0 and -2 deg, within the 6 deg alignment
/// tolerance) at 7 and 8 mm strokes: the crawl's last extension puts the prongs in, the
/// touch is the twister's face, and the back-off (2-3 mm against a 4 mm depth) leaves them
/// in, aligned through every twist. Every candidate then meets the same face; the gait
/// walks the body back out of the holes (the backward cycles) and searches again. Before,
/// these ended `holes_not_found` with the prongs in the holes the whole time.
#[test]
fn prongs_left_in_the_holes_by_the_back_off_are_walked_out_and_found_again() {
    for (stroke_mm, hole_deg) in [(7.0f64, 0.0f64), (8.0, 0.0), (8.0, -2.0)] {
        let mut sc = timed();
        sc.gait.stroke_m = stroke_mm / 1e3;
        sc.plant.route.plate.hole_offset_rad = hole_deg.to_radians();
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        let withdraw_s: f64 = r
            .time_by_stage
            .iter()
            .filter(|(name, _)| name.starts_with("withdraw"))
            .map(|(_, t)| t)
            .sum();
        println!(
            "stroke {stroke_mm} mm, holes {hole_deg} deg: controller {}, plant {}, {} attempts, \
             {withdraw_s:.2} s walking back, slips {:?}, faults {:?}",
            r.controller_inserted, r.peg_inserted, r.insertion_attempts, r.slips, r.faults
        );
        assert!(r.peg_inserted && r.controller_inserted, "{:?}", r.faults);
        assert!(r.faults.is_empty(), "{:?}", r.faults);
        assert_eq!(r.slips, [0; 4], "an anchor slid while gripping");
        assert!(withdraw_s > 0.0, "found without walking back");
        // A first search of every candidate, then the second one.
        assert!(
            r.insertion_attempts > 7,
            "the default belief has 7 candidates"
        );
    }
}

/// The stroke left to the planner (`stroke_mm = "auto"`, `longest_stroke_m`): 9.82 mm
/// on the default worm, the insertion's push at the extender's limit. At every hole angle
/// tried, on several seeds, the prongs go in without a slip, and where the gait believes
/// them in, they are; the crawl is faster than at the 6 mm default.
#[test]
fn the_planner_s_longest_stroke_inserts_without_a_slip_faster() {
    let six = run(&timed(), &mut |_, _| {})
        .unwrap()
        .report
        .mean_speed_mm_s;
    let mut sc = timed();
    sc.gait.stroke_auto = true;
    for (seed, hole_deg) in [(1, -30.0f64), (2, -55.0), (3, -5.0), (4, 0.0), (5, 140.0)] {
        let mut sc = sc.clone();
        sc.plant.seed = seed;
        sc.plant.route.plate.hole_offset_rad = hole_deg.to_radians();
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        println!(
            "stroke {:.2} mm, seed {seed}, holes {hole_deg} deg: {:.2} mm/s (6 mm: {six:.2}), \
             in {:.1} s, {} attempts, slips {:?}, faults {:?}",
            r.plan.as_ref().map_or(f64::NAN, |p| p.stroke_mm),
            r.mean_speed_mm_s,
            r.sim_time_s,
            r.insertion_attempts,
            r.slips,
            r.faults
        );
        assert!(r.peg_inserted && r.controller_inserted, "{:?}", r.faults);
        assert!(r.faults.is_empty(), "{:?}", r.faults);
        assert_eq!(r.slips, [0; 4], "an anchor slid while gripping");
        assert!(r.mean_speed_mm_s > six, "{} <= {six}", r.mean_speed_mm_s);
        assert!(r.plan.as_ref().is_some_and(|p| p.stroke_mm > 9.5));
    }
}

/// A cancel while the body walks back out of the holes completes the backward cycle (an
/// anchor always on) and holds on the rear anchor, the extender vented; an insertion asked
/// for afterwards starts from there and puts the prongs in.
#[test]
fn a_cancel_while_walking_back_holds_on_the_rear_anchor_and_the_insertion_resumes() {
    use softworm_control::{Operation, Request, Stage};
    use softworm_hal::PressureRig;
    let mut sc = timed();
    sc.gait.stroke_m = 8e-3;
    sc.plant.route.plate.hole_offset_rad = 0.0;
    let mut gait = sc.gait.clone();
    (gait.line_time_s, gait.vent_time_s) = softworm_config::line_time_constants(&sc).unwrap();
    gait.supply_lines = softworm_config::supply_lines(&sc);
    let mut ctl = Controller::new(&sc.segments, gait);
    let mut plant = softworm_plant::Plant::new(sc.plant.clone()).unwrap();
    let dt = 1.0 / sc.control_rate_hz;
    let step = |ctl: &mut Controller, plant: &mut softworm_plant::Plant, k: &mut u64| {
        let t = *k as f64 * dt;
        let sample = plant.poll().ok().flatten();
        let cmd = ctl.step(t, sample.as_ref());
        plant.send(&cmd).unwrap();
        plant.advance(dt);
        *k += 1;
        (t, plant.truth().clone())
    };
    let mut k = 0;
    ctl.request(Request::Start, 0.0);
    let mut cancelled_at = None;
    while k < 120_000 {
        let (t, _) = step(&mut ctl, &mut plant, &mut k);
        if cancelled_at.is_none() && matches!(ctl.stage(), Stage::Withdraw(2)) {
            ctl.request(Request::Cancel, t);
            cancelled_at = Some(t);
        }
        if cancelled_at.is_some() && ctl.mode() != Mode::Running {
            break;
        }
    }
    let at = cancelled_at.expect("the search walked back");
    let s = ctl.status();
    println!(
        "cancelled at {at:.3} s; {:?} {:?} at {:.3} s",
        s.mode,
        s.stage,
        k as f64 * dt
    );
    assert_eq!(s.mode, Mode::Holding);
    assert_eq!(
        s.stage,
        Stage::Withdraw(5),
        "the backward cycle was completed"
    );
    assert!(s.fault.is_none(), "{:?}", s.fault);
    // Let the hold settle, then ask for the insertion again: it starts where it stands.
    for _ in 0..500 {
        step(&mut ctl, &mut plant, &mut k);
    }
    let tr = plant.truth().clone();
    assert!(
        tr.segments[0].cavity_pa > 100e3,
        "the rear anchor holds: {tr:?}"
    );
    assert!(tr.segments[1].cavity_pa < 3e3, "the extender is vented");
    let t = k as f64 * dt;
    ctl.request(
        Request::Insert {
            hole_angle_rad: sc.gait.hole_offset_estimate_rad,
            tolerance_rad: sc.gait.hole_offset_tolerance_rad,
        },
        t,
    );
    assert_eq!(ctl.status().operation, Some(Operation::Insert));
    while k < 200_000 && ctl.mode() == Mode::Running {
        step(&mut ctl, &mut plant, &mut k);
    }
    let s = ctl.status();
    println!(
        "insert: {:?} {:?}, inserted {}, plant {}",
        s.mode,
        s.stage,
        s.inserted,
        plant.truth().peg_inserted
    );
    assert!(s.inserted && plant.truth().peg_inserted, "{:?}", s.fault);
}
