//! The design search finds what the paper found by hand.

use softworm_model::design::{Bound, DesignQuery, Goal, Quantity, search};
use softworm_model::{ActuatorParams, Geometry, Numerics};

fn query(families: usize, goal: Goal, bounds: Vec<Bound>) -> DesignQuery {
    DesignQuery {
        template: ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[0.0]),
        families,
        angle_step_deg: 1.0,
        pressure_pa: 62e3,
        goal,
        bounds,
        top: 5,
        numerics: Numerics::default(),
        threads: 2,
    }
}

#[test]
fn single_family_twist_peaks_between_20_and_40_degrees() {
    let rep = search(
        &query(1, Goal::Maximize(Quantity::AbsTwist), vec![]),
        &|_| {},
    )
    .unwrap();
    assert_eq!(rep.evaluated, 181);
    let best = rep.best[0].angles_deg[0].abs();
    assert!((20.0..=40.0).contains(&best), "{best}");
    // Scores are sorted, best first.
    assert!(rep.best.windows(2).all(|w| w[0].score >= w[1].score));
}

#[test]
fn most_twist_with_small_radius_change_respects_the_bound() {
    let bound = Bound {
        quantity: Quantity::RadialChange,
        min: 0.0,
        max: 0.02,
    };
    let rep = search(
        &query(2, Goal::Maximize(Quantity::AbsTwist), vec![bound]),
        &|_| {},
    )
    .unwrap();
    assert_eq!(rep.evaluated, 181 * 182 / 2);
    assert!(rep.feasible > 0 && rep.feasible < rep.evaluated);
    for d in &rep.best {
        assert!((d.response.radial_stretch - 1.0).abs() <= 0.02);
    }
    // Beats every single-family design that meets the same bound.
    let single = search(
        &query(1, Goal::Maximize(Quantity::AbsTwist), vec![bound]),
        &|_| {},
    )
    .unwrap();
    assert!(rep.best[0].score >= single.best[0].score);
    // And the paper's hand-picked 17/-67 is feasible but not better.
    let paper = softworm_model::Actuator::new(
        ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[17.0, -67.0]),
        Numerics::default(),
    )
    .unwrap()
    .solve(62e3)
    .unwrap();
    assert!(paper.twist_rad_per_m.abs() <= rep.best[0].score + 1e-9);
}

#[test]
fn bad_queries_are_errors() {
    let mut q = query(3, Goal::Minimize(Quantity::AxialStretch), vec![]);
    assert!(search(&q, &|_| {}).is_err());
    q.families = 1;
    q.angle_step_deg = 0.0;
    assert!(search(&q, &|_| {}).is_err());
    q.angle_step_deg = 1.0;
    q.pressure_pa = f64::NAN;
    assert!(search(&q, &|_| {}).is_err());
}

#[test]
fn grids_beyond_the_limit_are_refused_before_they_are_built() {
    use softworm_model::design::{DesignError, MAX_DESIGN_CANDIDATES, candidate_count};
    assert_eq!(candidate_count(1, 1.0), Some(181));
    assert_eq!(candidate_count(2, 1.0), Some(181 * 182 / 2));
    assert_eq!(candidate_count(2, 1e-300), Some(u64::MAX));
    assert_eq!(candidate_count(3, 1.0), None);
    for (families, step) in [(2, 1e-300), (2, 0.001), (2, 0.2), (1, 1e-4)] {
        let mut q = query(families, Goal::Maximize(Quantity::AbsTwist), vec![]);
        q.angle_step_deg = step;
        match q.candidates() {
            Err(DesignError::TooMany {
                count,
                limit,
                min_step_deg,
            }) => {
                assert!(count > limit && limit == MAX_DESIGN_CANDIDATES);
                // The step the message suggests is within the limit, and only just.
                let ok = candidate_count(families, min_step_deg).unwrap();
                assert!(ok <= MAX_DESIGN_CANDIDATES, "{ok}");
                assert!(ok > MAX_DESIGN_CANDIDATES * 9 / 10, "{ok}");
            }
            other => panic!("{families} families at {step} deg: {other:?}"),
        }
    }
    let mut q = query(2, Goal::Maximize(Quantity::AbsTwist), vec![]);
    q.angle_step_deg = 0.3;
    assert!(q.candidates().unwrap().len() as u64 <= MAX_DESIGN_CANDIDATES);
    // Resolved designs cost more each: a tighter limit, which the default grid meets.
    q.template.ends = softworm_model::Ends::Plugged;
    assert!(matches!(
        q.candidates(),
        Err(DesignError::TooMany { limit: 20_000, .. })
    ));
    q.angle_step_deg = 1.0;
    assert_eq!(q.candidates().unwrap().len(), 181 * 182 / 2);
}

/// The smallest steps the README and `--help` give are the real ones: they fit the
/// limits, and 0.0001 deg less does not.
#[test]
fn the_documented_smallest_steps_are_the_real_ones() {
    use softworm_model::design::{
        MAX_DESIGN_CANDIDATES, MAX_RESOLVED_DESIGN_CANDIDATES, candidate_count, smallest_step_deg,
    };
    for (families, limit, documented) in [
        (2, MAX_DESIGN_CANDIDATES, 0.2853),
        (1, MAX_DESIGN_CANDIDATES, 0.0010),
        (2, MAX_RESOLVED_DESIGN_CANDIDATES, 0.9046),
        (1, MAX_RESOLVED_DESIGN_CANDIDATES, 0.0091),
    ] {
        let step = smallest_step_deg(families, limit);
        assert!(
            (step - documented).abs() < 1e-9,
            "{families} families, {limit}: {step}"
        );
        let fits = candidate_count(families, step).unwrap();
        assert!(
            fits <= limit,
            "{families} families at {step}: {fits} > {limit}"
        );
        let over = candidate_count(families, step - 1e-4).unwrap();
        assert!(
            over > limit,
            "{families} families at {}: {over}",
            step - 1e-4
        );
    }
}
