//! The inverse map: wanted motion or force -> pressure, on the stable branch.

use softworm_model::{
    Actuator, ActuatorParams, Characteristic, Geometry, InverseError, Numerics, Target, Tube,
};

fn character(angles: &[f64], tube: Option<f64>, max_pa: f64) -> Characteristic {
    let g = if tube.is_some() {
        Geometry::worm_section(20e-3)
    } else {
        Geometry::paper_characterisation()
    };
    let mut p = ActuatorParams::with_kevlar(g, angles);
    p.tube = tube.map(|r| Tube { inner_radius_m: r });
    Characteristic::new(Actuator::new(p, Numerics::default()).unwrap(), max_pa).unwrap()
}

#[test]
fn forward_then_inverse_returns_the_pressure() {
    let c = character(&[10.0], None, 62e3);
    for p in [5e3, 23e3, 47e3, 61e3] {
        let r = c.solve(p, None).unwrap();
        for t in [
            Target::AxialStretch(r.axial_stretch),
            Target::RadialStretch(r.radial_stretch),
            Target::OuterDiameterM(r.outer_diameter_m),
            Target::TwistRadPerM(r.twist_rad_per_m),
            Target::TwistAngleRad(r.twist_angle_rad),
        ] {
            let back = c.inverse(t, 62e3).unwrap();
            assert!(
                (back.pressure_pa - p).abs() < 1e-3,
                "{t:?}: {} vs {p}",
                back.pressure_pa
            );
        }
    }
}

#[test]
fn non_monotonic_stretch_gives_the_lowest_pressure() {
    // alpha = 70: the length dips below 1 then rises; a target below 1 is met twice.
    let c = character(&[70.0], None, 62e3);
    let dip = c
        .table()
        .iter()
        .map(|r| r.axial_stretch)
        .fold(f64::INFINITY, f64::min);
    let t = 0.5 * (1.0 + dip);
    let r = c.inverse(Target::AxialStretch(t), 62e3).unwrap();
    assert!((r.axial_stretch - t).abs() < 1e-9);
    let first_below = c
        .table()
        .iter()
        .find(|r| r.axial_stretch <= t)
        .unwrap()
        .pressure_pa;
    assert!(
        r.pressure_pa <= first_below,
        "{} > {first_below}",
        r.pressure_pa
    );
    // A target just below the minimum needs the interior extremum search to miss nothing.
    let deep = dip + 1e-5;
    assert!(c.inverse(Target::AxialStretch(deep), 62e3).is_ok());
    assert!(matches!(
        c.inverse(Target::AxialStretch(dip - 1e-3), 62e3),
        Err(InverseError::Unreachable { .. })
    ));
}

#[test]
fn unreachable_targets_say_what_is_reachable() {
    let c = character(&[-3.0], None, 62e3);
    match c.inverse(Target::AxialStretch(1.5), 62e3) {
        Err(
            e @ InverseError::Unreachable {
                reachable_max,
                max_pressure_pa,
                ..
            },
        ) => {
            assert!(reachable_max > 1.1 && reachable_max < 1.5);
            assert!((max_pressure_pa - 62e3).abs() < 1e-9);
            let msg = e.to_string();
            assert!(
                msg.contains("axial stretch") && msg.contains("not reachable"),
                "{msg}"
            );
        }
        other => panic!("{other:?}"),
    }
    // Reachable below 62 kPa but not below 10 kPa.
    assert!(c.inverse(Target::AxialStretch(1.1), 10e3).is_err());
    assert!(c.inverse(Target::AxialStretch(1.1), 62e3).is_ok());
}

#[test]
fn targets_beyond_the_stability_limit_are_unreachable() {
    let c = character(&[90.0], None, 100e3);
    let (_, limit) = c.stability_limit().expect("axial fibers run away");
    assert!(limit < 70e3);
    // The stable branch ends at b/B of about 3.3 (stability margin -> 0 there).
    let last = c.table().last().unwrap().radial_stretch;
    assert!(c.inverse(Target::RadialStretch(last), 100e3).is_ok());
    assert!(c.inverse(Target::RadialStretch(4.0), 100e3).is_err());
    assert!(c.solve(90e3, None).is_err());
}

#[test]
fn anchoring_force_inverse_finds_the_contact_pressure_needed() {
    let c = character(&[70.0, -70.0], Some(6.5e-3), 200e3);
    let mu = 0.5;
    for f in [0.1, 1.0, 3.0] {
        let r = c
            .inverse(
                Target::AnchoringForceN {
                    force_n: f,
                    friction_coefficient: mu,
                },
                200e3,
            )
            .unwrap();
        assert!(
            (r.anchoring_force_n(mu) - f).abs() < 1e-8,
            "{f}: {}",
            r.anchoring_force_n(mu)
        );
        assert!(r.state.in_contact());
    }
    // More force needs more pressure.
    let p1 = c
        .inverse(
            Target::AnchoringForceN {
                force_n: 1.0,
                friction_coefficient: mu,
            },
            200e3,
        )
        .unwrap()
        .pressure_pa;
    let p2 = c
        .inverse(
            Target::AnchoringForceN {
                force_n: 2.0,
                friction_coefficient: mu,
            },
            200e3,
        )
        .unwrap()
        .pressure_pa;
    assert!(p2 > p1);
    // The diameter target equal to the tube bore is met at contact onset, not later.
    let onset = c.inverse(Target::OuterDiameterM(13e-3), 200e3).unwrap();
    let just_below = c.solve(onset.pressure_pa * 0.999, None).unwrap();
    assert!(!just_below.state.in_contact());
    // A wide tube cannot be anchored in below the maximum pressure.
    let wide = character(&[70.0, -70.0], Some(20e-3), 150e3);
    assert!(matches!(
        wide.inverse(
            Target::AnchoringForceN {
                force_n: 1.0,
                friction_coefficient: mu
            },
            150e3
        ),
        Err(InverseError::Unreachable { .. })
    ));
    // Without a tube there is nothing to hold on to.
    let free = character(&[70.0, -70.0], None, 150e3);
    assert_eq!(
        free.inverse(
            Target::AnchoringForceN {
                force_n: 1.0,
                friction_coefficient: mu
            },
            150e3
        )
        .unwrap_err(),
        InverseError::NoTube
    );
}

#[test]
fn bad_inverse_requests_are_rejected() {
    let c = character(&[10.0], None, 62e3);
    assert!(matches!(
        c.inverse(Target::AxialStretch(f64::NAN), 62e3),
        Err(InverseError::InvalidRequest(_))
    ));
    assert!(matches!(
        c.inverse(Target::AxialStretch(1.05), -1.0),
        Err(InverseError::InvalidRequest(_))
    ));
    assert!(c.solve(f64::NAN, None).is_err());
    assert!(c.solve(-5.0, None).is_err());
}

#[test]
fn interpolation_matches_the_exact_solve() {
    for (angles, tube) in [
        (vec![10.0], None),
        (vec![7.0, -7.0], None),
        (vec![70.0, -70.0], Some(6.5e-3)),
    ] {
        let c = character(&angles, tube, 150e3);
        let mut worst = [0.0f64; 4];
        for i in 0..=600 {
            let p = 150e3 * i as f64 / 600.0;
            let (e, h) = (c.solve(p, None).unwrap(), c.interpolate(p).unwrap());
            worst[0] = worst[0].max((e.axial_stretch - h.axial_stretch).abs());
            worst[1] = worst[1].max((e.radial_stretch - h.radial_stretch).abs());
            worst[2] =
                worst[2].max((e.cavity_volume_m3 - h.cavity_volume_m3).abs() / e.cavity_volume_m3);
            worst[3] = worst[3].max((e.contact_normal_force_n - h.contact_normal_force_n).abs());
        }
        assert!(
            worst[0] < 1e-5 && worst[1] < 1e-5,
            "{angles:?}: stretch error {worst:?}"
        );
        assert!(worst[2] < 1e-4, "{angles:?}: volume error {worst:?}");
        // The contact force is exact away from onset; near onset the extrapolation errs by
        // at most a few hundredths of a newton.
        assert!(worst[3] < 0.05, "{angles:?}: contact force error {worst:?}");
    }
    let c = character(&[10.0], None, 62e3);
    assert!(c.interpolate(f64::NAN).is_none() && c.interpolate(-1.0).is_none());
}
