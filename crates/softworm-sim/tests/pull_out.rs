//! The pull-out test ([`pull_out`]) confirms the model's grip on the plant: an anchor at a
//! pressure, the tether pulled with a rising force until the body slides.
//!
//! What the plant's force should be, on the default worm (whose plant truth is the model):
//! the model's hold `mu_s N(p)` at the cavity pressure, plus the drag of the three vented
//! segments the pull drags along (`segment_drag_n` each; none is in the bend at the start).
//! It may differ from that by
//! - the ramp's resolution: the pull is constant within each 0.25 ms step, so the slide
//!   starts at most `rate x STEP_S` above the threshold (0.5 mN at 2 N/s), never below;
//! - the plant's table of the normal force against the model's (`Characteristic::interpolate`
//!   of the same actuator, other knots): the plant's crate doc measures 2e-4 of the anchor's
//!   largest tabulated force; allowed here 5e-4 of it (times `mu_s`), about 20 mN of hold.
//!
//! Nothing else enters: the anchor has settled (its cavity steady within 1 Pa over 50 ms) and
//! nothing moves during the ramp, so the cavity pressure the model is read at is the one the
//! plant grips with; the tether's own drag acts between the puller and the rear end.

use softworm_control::Role;
use softworm_sim::pull_out::STEP_S;
use softworm_sim::{PullOutError, Scenario, pull_out, pull_out_pressures};

const RATE_N_PER_S: f64 = 2.0;
const KPA: f64 = 1e3;

/// The allowed difference between the plant's pull-out force and the model's hold plus the
/// drag, below and above (N).
fn tolerance_n(sc: &Scenario, anchor: Role) -> (f64, f64) {
    let ch = sc
        .segments
        .iter()
        .find(|s| s.role == anchor)
        .unwrap()
        .channel;
    let plant = softworm_plant::Plant::new(sc.plant.clone()).unwrap();
    let largest_n = plant
        .characteristic(ch)
        .table()
        .iter()
        .map(|r| r.contact_normal_force_n)
        .fold(0.0, f64::max);
    let table = sc.plant.mechanics.static_friction * 5e-4 * largest_n;
    (table, table + RATE_N_PER_S * STEP_S)
}

#[test]
fn the_plant_holds_what_the_model_says_plus_the_drag_of_the_rest_of_the_body() {
    let sc = Scenario::paper_worm();
    let drag_n = 3.0 * sc.plant.mechanics.segment_drag_n;
    for (anchor, kpa) in [
        (Role::RearAnchor, 100.0),
        (Role::RearAnchor, 120.0),
        (Role::RearAnchor, 140.0),
        (Role::FrontAnchor, 110.0),
    ] {
        let (below, above) = tolerance_n(&sc, anchor);
        let r = pull_out(&sc, anchor, kpa * KPA, RATE_N_PER_S).unwrap();
        let expected = r.model_hold_n + drag_n;
        println!(
            "{} at {kpa} kPa: model {:.4} N (+ drag {drag_n:.3} N = {expected:.4} N), plant \
             {:.4} N, ratio {:.4}, off by {:+.4} N (allowed -{below:.4} / +{above:.4} N)",
            r.anchor,
            r.model_hold_n,
            r.pull_out_n,
            r.ratio.unwrap(),
            r.pull_out_n - expected
        );
        assert!((r.cavity_pa - kpa * KPA).abs() < 0.01 * KPA, "{r:?}");
        assert!(
            r.pull_out_n > expected - below && r.pull_out_n < expected + above,
            "{r:?}"
        );
        // The ratio is above 1 by the drag, not by the friction: the plant uses the same
        // static coefficient as the model's hold.
        let ratio = r.ratio.unwrap();
        assert!(ratio > 1.0 && ratio < 1.0 + (drag_n + above) / r.model_hold_n);
        assert_eq!(r.slips, 1, "the slide is one slip of the anchor");
    }
}

#[test]
fn below_contact_onset_only_the_drag_holds() {
    let sc = Scenario::paper_worm();
    let p = pull_out_pressures(&sc, Role::RearAnchor).unwrap();
    let onset_pa = p[1];
    assert!((p[0] - (onset_pa - 10.0 * KPA)).abs() < 1e-6, "{p:?}");
    let r = pull_out(&sc, Role::RearAnchor, p[0], RATE_N_PER_S).unwrap();
    let drag_n = 4.0 * sc.plant.mechanics.segment_drag_n;
    assert_eq!(r.model_hold_n, 0.0);
    assert_eq!(r.ratio, None);
    assert!(
        r.pull_out_n >= drag_n && r.pull_out_n <= drag_n + RATE_N_PER_S * STEP_S + 1e-12,
        "{r:?}"
    );
    // Nothing grips, so nothing slips: the slide is seen by the distance alone.
    assert_eq!(r.slips, 0);
    assert!(r.slid_m > softworm_sim::pull_out::SLIDE_THRESHOLD_M);
}

#[test]
fn a_hidden_sensor_offset_shows_as_the_gauge_promising_more_grip_than_the_plant_has() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let text = std::fs::read_to_string(dir.join("worm-hidden-anchor.toml")).unwrap();
    let sc = softworm_config::load_scenario(&text, &|f| {
        std::fs::read_to_string(dir.join(f)).map_err(|e| e.to_string())
    })
    .unwrap();
    // The rear anchor's gauge reads 8 kPa high; its grip is the model's.
    let r = pull_out(&sc, Role::RearAnchor, 110.0 * KPA, RATE_N_PER_S).unwrap();
    let gauge = r.gauge_pa.unwrap();
    assert!((gauge - r.cavity_pa - 8.0 * KPA).abs() < 0.5 * KPA, "{r:?}");
    let at_gauge = r.model_hold_at_gauge_n.unwrap();
    println!(
        "hidden offset: plant {:.3} N, model at the cavity {:.3} N, at the gauge {at_gauge:.3} N",
        r.pull_out_n, r.model_hold_n
    );
    assert!(at_gauge > 1.3 * r.pull_out_n, "{r:?}");
    assert!(r.ratio.unwrap() < 1.05);
}

#[test]
fn bad_requests_are_refused_before_any_work() {
    let sc = Scenario::paper_worm();
    let e = pull_out(&sc, Role::RearAnchor, 160.0 * KPA, 2.0).unwrap_err();
    assert!(
        matches!(e, PullOutError::Pressure { .. }) && e.to_string().contains("150.0 kPa"),
        "{e}"
    );
    for p in [-1.0, f64::NAN] {
        assert!(matches!(
            pull_out(&sc, Role::RearAnchor, p, 2.0),
            Err(PullOutError::Pressure { .. })
        ));
    }
    for rate in [0.0, 1e-3, 1e3, f64::INFINITY] {
        let e = pull_out(&sc, Role::FrontAnchor, 110.0 * KPA, rate).unwrap_err();
        assert!(matches!(e, PullOutError::Rate { .. }), "{e}");
    }
    // A rate within the bounds that would not reach the ramp's ceiling in 600 s.
    let e = pull_out(&sc, Role::FrontAnchor, 110.0 * KPA, 0.02).unwrap_err();
    assert!(e.to_string().contains("too slow"), "{e}");
    let e = pull_out(&sc, Role::Extender, 50.0 * KPA, 2.0).unwrap_err();
    assert!(matches!(e, PullOutError::NotAnAnchor { .. }), "{e}");
    let mut weak = Scenario::paper_worm();
    weak.plant.supply_pa = 100.0 * KPA;
    let e = pull_out(&weak, Role::RearAnchor, 120.0 * KPA, 2.0).unwrap_err();
    assert!(e.to_string().contains("supply"), "{e}");
}
