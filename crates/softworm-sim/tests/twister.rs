//! The insertion search is not tuned to one twister: worms declared (and built) with a
//! twister wound at 5, 10 or 15 degrees all find the holes and insert, where the holes
//! are, including offsets whose twist path crosses the holes with the tips on the plate.

use softworm_sim::{Scenario, run};

fn twister_at(angle_deg: f64, hole_deg: f64, seed: u64) -> Scenario {
    let mut sc = Scenario::paper_worm();
    let t = 3;
    // Declared and built alike: no hidden truth, the controller's model is exact.
    sc.segments[t].actuator.fibers[0].angle_rad = angle_deg.to_radians();
    sc.plant.segments[t].actuator.fibers[0].angle_rad = angle_deg.to_radians();
    sc.plant.route.plate.hole_offset_rad = hole_deg.to_radians();
    sc.plant.seed = seed;
    sc
}

#[test]
fn declared_twisters_at_5_10_and_15_degrees_all_insert() {
    let mut failed = Vec::new();
    for angle in [5.0, 10.0, 15.0] {
        for (hole, seed) in [(-30.0, 1), (-50.0, 2), (-15.0, 3)] {
            let out = run(&twister_at(angle, hole, seed), &mut |_, _| {}).expect("runs");
            let r = &out.report;
            if !(r.peg_inserted && r.controller_inserted && r.faults.is_empty()) {
                failed.push(format!(
                    "{angle} deg twister, holes at {hole} deg: inserted {} (controller {}), {} attempts, {:?}",
                    r.peg_inserted, r.controller_inserted, r.insertion_attempts, r.faults
                ));
            }
        }
    }
    assert!(failed.is_empty(), "{failed:#?}");
}

/// The report's twist error is the controller's model against the plant's truth: near zero
/// when they agree (even where the holes cut a twist short), degrees when the twister was
/// wound 5 deg off its declaration.
#[test]
fn the_twist_error_is_the_models_error() {
    let exact = run(&twister_at(10.0, -30.0, 1), &mut |_, _| {}).expect("runs");
    let e = exact.report.twist_error_deg.expect("it twisted");
    assert!(
        e < 0.5,
        "model and plant agree, yet the twist error is {e} deg"
    );
    let mut sc = twister_at(10.0, -30.0, 1);
    sc.plant.segments[3].actuator.fibers[0].angle_rad = 5f64.to_radians();
    let off = run(&sc, &mut |_, _| {}).expect("runs");
    let e = off.report.twist_error_deg.expect("it twisted");
    assert!(
        e > 5.0,
        "a twister wound at 5 deg, declared 10: twist error only {e} deg"
    );
}
