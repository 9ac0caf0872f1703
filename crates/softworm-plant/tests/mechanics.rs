//! Mechanics in the tube: inching, gripping, the bend, the prongs at the plate.

mod common;

use common::*;
use softworm_hal::PressureRig;
use softworm_model::Target;
use softworm_plant::{Plant, PlantConfig};

const KPA: f64 = 1e3;
/// Anchor pressure that holds the extender's push at 100 kPa with margin: 130 kPa presses
/// the plugged 25 mm anchor on the tube with about 11 N (110 kPa: 5.2 N, 0.6 x 5.2 N about
/// the extender's 3 N end-cap force, too close).
const ANCHOR_KPA: f64 = 130.0;
const UM: f64 = 1e-6;

/// Free length of segment `i` at its present cavity pressure, from the exact model.
fn exact_length_m(p: &Plant, i: usize) -> f64 {
    let c = p.truth().segments[i].cavity_pa.max(0.0);
    p.characteristic(i).solve(c, None).unwrap().length_m
}

fn rest_length_m(p: &Plant, i: usize) -> f64 {
    p.config().segments[i].actuator.geometry.length_m
}

#[test]
fn starts_at_rest_where_configured() {
    let p = plant(PlantConfig::paper_worm());
    let t = p.truth();
    let cfg = p.config();
    assert_eq!(t.rear_m, cfg.mechanics.start_rear_m);
    let tip = cfg.mechanics.start_rear_m + cfg.rest_body_length_m();
    assert!((t.tip_m - tip).abs() < 1e-12);
    assert!(!t.tip_contact && !t.aligned && !t.peg_inserted && !t.over_limit());
    for s in &t.segments {
        assert_eq!(s.cavity_pa, 0.0);
        assert!(!s.gripping && s.slips == 0 && s.stalls == 0);
    }
}

#[test]
fn anchor_grips_above_contact_onset() {
    let mut p = plant(PlantConfig::paper_worm());
    hold(&mut p, &[(REAR, 70.0 * KPA)], 1.5);
    assert!(!p.truth().segments[REAR].gripping);
    hold(&mut p, &[(REAR, 110.0 * KPA)], 1.5);
    let s = &p.truth().segments[REAR];
    assert!(s.gripping);
    assert!((s.outer_diameter_m - 13e-3).abs() < 1e-9);
    // Resolved between the plugs: 5.17 N at 110 kPa (onset 91.1 kPa; the 3D FE: 5.30 N).
    assert!(
        s.contact_force_n > 4.5 && s.contact_force_n < 6.0,
        "{}",
        s.contact_force_n
    );
}

#[test]
fn extender_pushes_the_front_forward_while_the_rear_anchor_holds() {
    let mut p = plant(PlantConfig::paper_worm());
    hold(&mut p, &[(REAR, ANCHOR_KPA * KPA)], 1.5);
    assert!(p.truth().segments[REAR].gripping);
    let (rear0, tip0) = (p.truth().rear_m, p.truth().tip_m);
    hold(
        &mut p,
        &[(REAR, ANCHOR_KPA * KPA), (EXTENDER, 100.0 * KPA)],
        1.5,
    );
    let t = p.truth();
    let stroke = exact_length_m(&p, EXTENDER) - rest_length_m(&p, EXTENDER);
    assert!(stroke > 8e-3, "stroke {stroke}");
    assert!(
        ((t.tip_m - tip0) - stroke).abs() < 0.01 * stroke,
        "tips moved {} for a stroke of {stroke}",
        t.tip_m - tip0
    );
    assert!(
        (t.rear_m - rear0).abs() < UM,
        "rear moved {}",
        t.rear_m - rear0
    );
    assert_eq!(t.segments[REAR].slips, 0);
    assert_eq!(
        t.segments[EXTENDER].length_m,
        t.segments[EXTENDER].free_length_m
    );
}

#[test]
fn one_gait_cycle_moves_the_rear_forward_by_the_stroke() {
    let mut p = plant(PlantConfig::paper_worm());
    let ra = (REAR, ANCHOR_KPA * KPA);
    let ex = (EXTENDER, 100.0 * KPA);
    let fa = (FRONT, ANCHOR_KPA * KPA);
    hold(&mut p, &[ra], 1.5);
    hold(&mut p, &[ra, ex], 1.5);
    let stroke = exact_length_m(&p, EXTENDER) - rest_length_m(&p, EXTENDER);
    hold(&mut p, &[ra, ex, fa], 1.5);
    assert!(p.truth().segments[FRONT].gripping);
    let start = p.truth().clone();

    // Vent the rear anchor: it lets go and regrows backward; the front anchor holds.
    hold(&mut p, &[ex, fa], 1.5);
    let t = p.truth().clone();
    assert!(!t.segments[REAR].gripping);
    assert!((t.tip_m - start.tip_m).abs() < UM);
    assert!(
        t.rear_m < start.rear_m,
        "the anchor's regrowth pushes the rear back"
    );

    // Vent the extender: it pulls the rear forward by its stroke.
    hold(&mut p, &[fa], 1.5);
    let u = p.truth();
    assert!((u.tip_m - start.tip_m).abs() < UM, "the front anchor held");
    let pulled = u.rear_m - t.rear_m;
    assert!(
        (pulled - stroke).abs() < 0.02 * stroke,
        "rear pulled {pulled} for a stroke of {stroke}"
    );
    assert_eq!(u.segments[FRONT].slips, 0);
    assert_eq!(u.segments[REAR].slips, 0);
}

#[test]
fn gait_crawls_through_the_bend_to_the_plate() {
    let mut p = plant(PlantConfig::paper_worm());
    let ra = (REAR, ANCHOR_KPA * KPA);
    let ex = (EXTENDER, 100.0 * KPA);
    let fa = (FRONT, ANCHOR_KPA * KPA);
    let route = p.config().route;
    let mut cycles = 0;
    let mut in_bend = false;
    // The gait's order, with phases long enough for an anchor to fill to 130 kPa and to
    // vent below its contact onset (91 kPa) before the extender retracts: otherwise the
    // venting rear anchor still grips, and with the tether behind it out-pulls the front.
    while !p.truth().tip_contact && cycles < 40 {
        hold(&mut p, &[ra], 0.8);
        hold(&mut p, &[ra, ex], 0.4);
        hold(&mut p, &[ra, ex, fa], 0.8);
        hold(&mut p, &[ex, fa], 0.6);
        hold(&mut p, &[fa], 0.5);
        cycles += 1;
        in_bend |= p.truth().rear_m > route.bend_start_m();
    }
    let t = p.truth();
    assert!(in_bend, "the whole body went into the bend");
    // With the plugged anchors this open-loop gait ends 0.016 mm short of the plate: the
    // venting extender cannot recoil its last fraction of a millimetre against the tether
    // (its force capacity p V / l vanishes as it vents), so the switch stays open. The
    // closed-loop controller does reach the plate (softworm-sim's tube runs).
    assert!(
        t.tip_contact || (route.end_m() - t.tip_m) < 0.1e-3,
        "tips at {} after {cycles} cycles",
        t.tip_m
    );
    assert!(t.tip_m <= route.end_m() + 1e-9);
    // Roughly a stroke minus the anchors' shortening per cycle.
    let per_cycle = (t.rear_m - p.config().mechanics.start_rear_m) / cycles as f64;
    assert!(
        per_cycle > 5e-3 && per_cycle < 12e-3,
        "{per_cycle} m per cycle"
    );
}

/// A straight tube whose plate is 4 mm in front of the resting prong tips.
fn short_tube() -> PlantConfig {
    let mut cfg = PlantConfig::paper_worm();
    let tip0 = cfg.mechanics.start_rear_m + cfg.rest_body_length_m();
    cfg.route.straight_in_m = tip0 + 4e-3;
    cfg.route.bend_angle_rad = 0.0;
    cfg.route.straight_out_m = 0.0;
    cfg
}

#[test]
fn misaligned_prongs_stop_at_the_plate() {
    let mut p = plant(short_tube());
    let end = p.config().route.end_m();
    hold(&mut p, &[(REAR, ANCHOR_KPA * KPA)], 1.5);
    assert!(!p.truth().tip_contact);
    hold(
        &mut p,
        &[(REAR, ANCHOR_KPA * KPA), (EXTENDER, 100.0 * KPA)],
        1.5,
    );
    let t = p.truth();
    assert!(!t.aligned, "twist {} rad", t.twist_angle_rad);
    assert!(
        (t.tip_m - end).abs() < 1e-6,
        "tips at {} m, plate at {end} m",
        t.tip_m
    );
    assert!(t.tip_contact && !t.peg_inserted);
    let ext = &t.segments[EXTENDER];
    assert!(ext.stalled && ext.stalls >= 1);
    assert!(ext.length_m < ext.free_length_m - 5e-3);
    // The rear anchor held: nothing was pushed back.
    assert_eq!(t.segments[REAR].slips, 0);
    let s = p.poll().unwrap().unwrap();
    assert!(s.tip_contact, "the contact switch reports it");
    // Backing off opens the switch again.
    hold(&mut p, &[(REAR, ANCHOR_KPA * KPA)], 1.5);
    assert!(!p.truth().tip_contact);
}

#[test]
fn aligned_prongs_go_into_the_holes() {
    let mut p = plant(short_tube());
    let end = p.config().route.end_m();
    let plate = p.config().route.plate;
    // The twister pressure that turns the prongs onto the holes.
    let tw = p
        .characteristic(TWISTER)
        .inverse(Target::TwistAngleRad(plate.hole_offset_rad), 200e3)
        .unwrap()
        .pressure_pa;
    assert!(tw > 10e3 && tw < 60e3, "{tw}");
    hold(&mut p, &[(REAR, ANCHOR_KPA * KPA), (TWISTER, tw)], 1.5);
    let t = p.truth();
    assert!(t.aligned, "twist {} rad", t.twist_angle_rad);
    assert!(t.tip_m < end && !t.tip_contact);
    hold(
        &mut p,
        &[
            (REAR, ANCHOR_KPA * KPA),
            (TWISTER, tw),
            (EXTENDER, 100.0 * KPA),
        ],
        1.5,
    );
    let t = p.truth();
    assert!(t.peg_inserted);
    assert!((t.tip_m - (end + plate.insert_depth_m)).abs() < 1e-6);
    assert!(t.tip_contact, "the face is home");
    // Held in the holes: more twist does not pull the prongs out of alignment.
    hold(
        &mut p,
        &[
            (REAR, ANCHOR_KPA * KPA),
            (TWISTER, tw + 15e3),
            (EXTENDER, 100.0 * KPA),
        ],
        1.0,
    );
    assert!(p.truth().aligned && p.truth().peg_inserted);
}

#[test]
fn twist_outside_the_tolerance_is_not_aligned() {
    let mut p = plant(short_tube());
    let plate = p.config().route.plate;
    let c = p.characteristic(TWISTER).clone();
    // Twist just beyond the tolerance on either side, and half a turn away (the prongs
    // are symmetric, so that lines up again).
    let at = |angle: f64| {
        c.inverse(Target::TwistAngleRad(angle), 200e3)
            .unwrap()
            .pressure_pa
    };
    let off = plate.hole_offset_rad;
    let tol = plate.align_tolerance_rad;
    for (angle, aligned) in [
        (off + 1.5 * tol, false),
        (off - 1.5 * tol, false),
        (off - 0.5 * tol, true),
        (off - std::f64::consts::PI, true),
    ] {
        hold(&mut p, &[(TWISTER, at(angle))], 1.5);
        let t = p.truth();
        assert_eq!(t.aligned, aligned, "twist {} rad", t.twist_angle_rad);
    }
}

#[test]
fn an_extender_blocked_on_both_sides_stalls() {
    let mut p = plant(PlantConfig::paper_worm());
    hold(
        &mut p,
        &[(REAR, ANCHOR_KPA * KPA), (FRONT, ANCHOR_KPA * KPA)],
        1.5,
    );
    let before = p.truth().clone();
    hold(
        &mut p,
        &[
            (REAR, ANCHOR_KPA * KPA),
            (FRONT, ANCHOR_KPA * KPA),
            (EXTENDER, 40.0 * KPA),
        ],
        1.5,
    );
    let t = p.truth();
    // 40 kPa on a 3.1 mm cavity pushes ~1.2 N: less than either anchor holds.
    let ext = &t.segments[EXTENDER];
    assert!(ext.stalled && ext.stalls == 1);
    assert_eq!(ext.length_m, before.segments[EXTENDER].length_m);
    assert_eq!((t.rear_m, t.tip_m), (before.rear_m, before.tip_m));
}

#[test]
fn a_weak_anchor_slips() {
    let mut p = plant(PlantConfig::paper_worm());
    // Just above contact onset the anchor holds little; the front half of the worm drags
    // in the tube, so the extender pushes the rear anchor back instead.
    let mut cfg = PlantConfig::paper_worm();
    cfg.mechanics.segment_drag_n = 0.5;
    let mut q = plant(cfg);
    for (p, slips) in [(&mut p, false), (&mut q, true)] {
        hold(p, &[(REAR, 93.0 * KPA)], 1.5);
        assert!(p.truth().segments[REAR].gripping);
        let rear0 = p.truth().rear_m;
        hold(p, &[(REAR, 93.0 * KPA), (EXTENDER, 100.0 * KPA)], 1.5);
        let t = p.truth();
        assert_eq!(t.segments[REAR].slips > 0, slips);
        assert_eq!(t.rear_m < rear0 - 1e-3, slips);
    }
}

#[test]
fn a_tether_pull_slides_the_body_only_beyond_its_static_grip() {
    let mut p = plant(PlantConfig::paper_worm());
    hold(&mut p, &[(REAR, 110.0 * KPA)], 1.5);
    let m = p.config().mechanics;
    let grip = &p.truth().segments[REAR];
    assert!(grip.gripping);
    // What holds the body against a pull: the anchor's static friction and the drag of the
    // three segments that do not touch the wall (no segment is in the bend at the start).
    let holds_n = m.static_friction * grip.contact_force_n + 3.0 * m.segment_drag_n;
    let rear0 = p.truth().rear_m;
    p.set_tether_pull_n(0.99 * holds_n);
    assert_eq!(p.tether_pull_n(), 0.99 * holds_n);
    run(&mut p, 0.5);
    assert_eq!(p.truth().rear_m, rear0, "held below its grip");
    assert_eq!(p.truth().segments[REAR].slips, 0);
    p.set_tether_pull_n(1.01 * holds_n);
    run(&mut p, 0.1);
    let slid = rear0 - p.truth().rear_m;
    // 0.1 s at the puller's speed (the first sub-step's decision is taken before it ends).
    let expected = softworm_plant::PULL_SLIDE_SPEED_M_PER_S * 0.1;
    assert!(
        (slid - expected).abs() < 1e-9,
        "slid {slid} m, not {expected} m"
    );
    assert_eq!(p.truth().segments[REAR].slips, 1, "one slip episode");
    // Kinetic friction is lower than static: a pull between the two keeps it sliding, and
    // a pull below the kinetic friction stops it.
    p.set_tether_pull_n(0.9 * holds_n);
    run(&mut p, 0.1);
    assert!(
        rear0 - p.truth().rear_m > slid + 0.9 * expected,
        "kept sliding"
    );
    p.set_tether_pull_n(0.5 * holds_n);
    run(&mut p, 0.01);
    let stopped = p.truth().rear_m;
    run(&mut p, 0.2);
    assert_eq!(
        p.truth().rear_m,
        stopped,
        "stopped below the kinetic friction"
    );
    // NaN and negative pulls read as none.
    p.set_tether_pull_n(f64::NAN);
    assert_eq!(p.tether_pull_n(), 0.0);
    p.set_tether_pull_n(-1.0);
    assert_eq!(p.tether_pull_n(), 0.0);
}

#[test]
fn a_tether_pull_resists_the_rear_being_drawn_forward() {
    // The retraction of the gait cycle (front anchor on, rear off, extender venting) drags
    // the rear forward; a pull larger than the extender's end-cap force stalls it.
    let mut p = plant(PlantConfig::paper_worm());
    hold(&mut p, &[(EXTENDER, 100.0 * KPA)], 1.5);
    hold(
        &mut p,
        &[(EXTENDER, 100.0 * KPA), (FRONT, ANCHOR_KPA * KPA)],
        1.5,
    );
    let rear0 = p.truth().rear_m;
    p.set_tether_pull_n(5.0);
    hold(
        &mut p,
        &[(EXTENDER, 50.0 * KPA), (FRONT, ANCHOR_KPA * KPA)],
        1.5,
    );
    let t = p.truth();
    assert!(
        t.rear_m <= rear0,
        "the rear was not drawn forward against 5 N"
    );
    assert!(t.segments[EXTENDER].stalled, "{:?}", t.segments[EXTENDER]);
}
