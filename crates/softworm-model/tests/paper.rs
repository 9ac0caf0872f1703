//! The paper's statements about Fig. 2a, Fig. 3 and the worm's anchor, reproduced by the
//! reduced model.

use softworm_model::{Actuator, ActuatorParams, Geometry, Numerics, Response, SolveError};

fn paper(angles: &[f64]) -> Actuator {
    Actuator::new(
        ActuatorParams::with_kevlar(Geometry::paper_characterisation(), angles),
        Numerics::default(),
    )
    .unwrap()
}

fn at62(angles: &[f64]) -> Response {
    paper(angles).solve(62e3).unwrap()
}

fn path(angles: &[f64], n: usize, max_pa: f64) -> Vec<Response> {
    let ps: Vec<f64> = (0..=n).map(|i| max_pa * i as f64 / n as f64).collect();
    paper(angles)
        .sweep(&ps)
        .into_iter()
        .map(|r| r.unwrap())
        .collect()
}

#[test]
fn hoop_fibers_extend_most_and_barely_expand() {
    let r0 = at62(&[0.0]);
    assert!(
        (r0.radial_stretch - 1.0).abs() < 0.01,
        "b/B = {}",
        r0.radial_stretch
    );
    for a in (10..=90).step_by(10) {
        let r = at62(&[a as f64]);
        assert!(
            r0.axial_stretch > r.axial_stretch,
            "alpha {a}: {} >= {}",
            r.axial_stretch,
            r0.axial_stretch
        );
    }
    assert!(
        r0.axial_stretch > 1.1,
        "alpha 0 extends: {}",
        r0.axial_stretch
    );
}

#[test]
fn expansion_grows_and_extension_falls_with_angle() {
    let rs: Vec<Response> = (0..=90).step_by(10).map(|a| at62(&[a as f64])).collect();
    for w in rs.windows(2) {
        assert!(
            w[1].radial_stretch > w[0].radial_stretch,
            "{} !> {}",
            w[1].radial_stretch,
            w[0].radial_stretch
        );
        assert!(
            w[1].axial_stretch < w[0].axial_stretch,
            "{} !< {}",
            w[1].axial_stretch,
            w[0].axial_stretch
        );
    }
}

#[test]
fn axial_fibers_expand_most_without_extension() {
    let r90 = at62(&[90.0]);
    assert!(
        (r90.axial_stretch - 1.0).abs() < 0.005,
        "lambda_z = {}",
        r90.axial_stretch
    );
    for a in (0..90).step_by(10) {
        assert!(r90.radial_stretch > at62(&[a as f64]).radial_stretch);
    }
}

#[test]
fn steep_fibers_first_shorten_then_lengthen() {
    for a in [50.0, 60.0, 70.0, 80.0] {
        let p = path(&[a], 62, 62e3);
        let (imin, min) = p
            .iter()
            .enumerate()
            .map(|(i, r)| (i, r.axial_stretch))
            .fold(
                (0, f64::INFINITY),
                |m, (i, v)| if v < m.1 { (i, v) } else { m },
            );
        assert!(min < 1.0, "alpha {a}: never below 1 (min {min})");
        assert!(
            imin > 0 && imin < p.len() - 1,
            "alpha {a}: minimum at the end of the range"
        );
        assert!(
            p[1].axial_stretch < 1.0,
            "alpha {a}: does not shorten first"
        );
        assert!(
            p.last().unwrap().axial_stretch > min + 0.005,
            "alpha {a}: does not rise again"
        );
    }
}

#[test]
fn twist_vanishes_at_0_and_90_and_peaks_between_20_and_40() {
    assert!(at62(&[0.0]).twist_rad_per_m.abs() < 1e-9);
    assert!(at62(&[90.0]).twist_rad_per_m.abs() < 1e-9);
    let (best, _) = (1..90)
        .map(|a| (a, at62(&[a as f64]).twist_rad_per_m.abs()))
        .fold((0, 0.0), |m, (a, s)| if s > m.1 { (a, s) } else { m });
    assert!((20..=40).contains(&best), "peak twist at {best} deg");
}

#[test]
fn positive_angles_twist_negatively() {
    for a in [5.0, 30.0, 70.0, 85.0] {
        assert!(at62(&[a]).twist_rad_per_m < 0.0, "alpha {a}");
        assert!(at62(&[-a]).twist_rad_per_m > 0.0, "alpha -{a}");
        let (p, m) = (at62(&[a]), at62(&[-a]));
        assert!((p.twist_rad_per_m + m.twist_rad_per_m).abs() < 1e-9 * p.twist_rad_per_m.abs());
        assert!((p.axial_stretch - m.axial_stretch).abs() < 1e-12);
    }
}

#[test]
fn symmetric_pair_cancels_twist() {
    let sym = at62(&[3.0, -3.0]);
    let single = at62(&[-3.0]);
    assert!(
        sym.twist_rad_per_m.abs() < 1e-9,
        "twist {}",
        sym.twist_rad_per_m
    );
    assert!(single.twist_rad_per_m.abs() > 1.0);
    // Extends with a slight radial expansion, much like one family at 3 deg.
    assert!(sym.axial_stretch > 1.1 && (sym.radial_stretch - 1.0).abs() < 0.01);
    assert!((sym.axial_stretch - single.axial_stretch).abs() < 0.02);
}

#[test]
fn two_designs_share_a_twist_curve_but_move_oppositely() {
    let a = path(&[17.0, -67.0], 8, 62e3);
    let b = path(&[60.0, -11.0], 8, 62e3);
    // "Nearly the same curve": within 15 % of the curves' full scale at every pressure.
    let full = a
        .iter()
        .chain(&b)
        .fold(0.0f64, |m, r| m.max(r.twist_rad_per_m.abs()));
    for (ra, rb) in a.iter().zip(&b).skip(1) {
        let (sa, sb) = (ra.twist_rad_per_m.abs(), rb.twist_rad_per_m.abs());
        assert!(
            (sa - sb).abs() < 0.15 * full,
            "twist {sa} vs {sb} at {} Pa",
            ra.pressure_pa
        );
        assert!((ra.radial_stretch - 1.0).abs() < 0.03 && (rb.radial_stretch - 1.0).abs() < 0.03);
    }
    let (ea, eb) = (
        a.last().unwrap().axial_stretch,
        b.last().unwrap().axial_stretch,
    );
    assert!(
        (ea - 1.0) * (eb - 1.0) < 0.0,
        "one must extend and one contract: {ea}, {eb}"
    );
    assert!((ea - 1.0).abs() > 0.01 && (eb - 1.0).abs() > 0.01);
}

#[test]
fn worm_anchor_reaches_14_5_mm_at_100_kpa() {
    let g = Geometry::worm_section(20e-3);
    let act = Actuator::new(
        ActuatorParams::with_kevlar(g, &[70.0, -70.0]),
        Numerics::default(),
    )
    .unwrap();
    let r = act.solve(100e3).unwrap();
    let od_mm = r.outer_diameter_m * 1e3;
    assert!((od_mm - 14.5).abs() <= 0.02 * 14.5, "OD {od_mm} mm");
}

#[test]
fn axial_fibers_lose_stability_above_about_65_kpa() {
    // The paper's quasi-static Abaqus runs for 80 and 90 deg went unstable at higher
    // pressures; the model must say so rather than return numbers.
    for a in [80.0, 90.0] {
        match paper(&[a]).solve(80e3) {
            Err(SolveError::Unstable {
                last_stable_pressure_pa,
                ..
            }) => {
                assert!(
                    last_stable_pressure_pa > 62e3 && last_stable_pressure_pa < 70e3,
                    "{last_stable_pressure_pa}"
                )
            }
            other => panic!("alpha {a}: expected instability, got {other:?}"),
        }
    }
}
