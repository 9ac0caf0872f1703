//! The model resolved along the segment (plugged ends): the 3D FE reference for the worm's
//! anchor, convergence with the elements, end conditions, the long-segment limit, contact
//! force and derivatives.

// Index loops over parallel fixed-size arrays (unknowns, gradient, band rows) read
// clearer than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use softworm_model::{
    Actuator, ActuatorParams, Characteristic, Ends, FitParameter, Geometry, Numerics, Response,
    Tube,
};

fn anchor(length_m: f64, tube: bool) -> ActuatorParams {
    let mut p = ActuatorParams::with_kevlar(Geometry::worm_section(length_m), &[70.0, -70.0])
        .with_ends(Ends::Plugged);
    if tube {
        p.tube = Some(Tube {
            inner_radius_m: 6.5e-3,
        });
    }
    p
}

fn elements(n: usize) -> Numerics {
    Numerics {
        segment_elements: n,
        ..Numerics::default()
    }
}

fn first_contact_pa(act: Actuator) -> f64 {
    Characteristic::new(act, 150e3)
        .unwrap()
        .contact_onset_pa()
        .expect("touches the tube below 150 kPa")
}

/// The 3D FE of the 25 mm anchor in its 13 mm tube (neo-Hookean 240 kPa, +-70 deg
/// Kevlar, bonded rigid plugs, frictionless tube): p, normal force, contact length, free
/// mid-length OD.
const FE: [(f64, f64, f64, f64); 4] = [
    (90e3, 0.0, 0.0, 12.93e-3),
    (100e3, 2.22, 4.64e-3, 13.45e-3),
    (110e3, 5.30, 6.27e-3, 13.89e-3),
    (120e3, 8.68, 7.70e-3, 14.25e-3),
];
const FE_FIRST_CONTACT_PA: f64 = 91.2e3;

#[test]
fn the_anchor_agrees_with_the_3d_finite_element_reference() {
    let free = Actuator::new(anchor(25e-3, false), Numerics::default()).unwrap();
    let tube = Actuator::new(anchor(25e-3, true), Numerics::default()).unwrap();
    let onset = first_contact_pa(tube.clone());
    println!(
        "first contact: FE {:.1} kPa, model {:.2} kPa",
        FE_FIRST_CONTACT_PA / 1e3,
        onset / 1e3
    );
    assert!((onset - FE_FIRST_CONTACT_PA).abs() <= 3e3, "{onset}");
    println!("p [kPa] | N [N] FE / model | contact [mm] FE / model | free mid OD [mm] FE / model");
    for (p, n_fe, lc_fe, od_fe) in FE {
        let (f, t) = (free.solve(p).unwrap(), tube.solve(p).unwrap());
        println!(
            "{:.0} | {n_fe:.2} / {:.2} | {:.2} / {:.2} | {:.2} / {:.3}",
            p / 1e3,
            t.contact_normal_force_n,
            lc_fe * 1e3,
            t.contact_length_m * 1e3,
            od_fe * 1e3,
            f.outer_diameter_m * 1e3
        );
        assert!(
            (f.outer_diameter_m - od_fe).abs() <= 0.03 * od_fe,
            "free OD at {p}: {}",
            f.outer_diameter_m
        );
        if p >= 110e3 {
            assert!(
                (t.contact_normal_force_n - n_fe).abs() <= 0.2 * n_fe,
                "normal force at {p}: {}",
                t.contact_normal_force_n
            );
        }
        if n_fe == 0.0 {
            assert_eq!(t.contact_normal_force_n, 0.0);
        }
    }
}

#[test]
fn results_converge_with_the_number_of_elements() {
    // Free mid-length OD, normal force and first contact at 12, 24 and 48 elements: each
    // doubling moves them less, and the default (24) is within 2 % of 48.
    let outputs = |n: usize| {
        let free = Actuator::new(anchor(25e-3, false), elements(n)).unwrap();
        let tube = Actuator::new(anchor(25e-3, true), elements(n)).unwrap();
        [
            free.solve(100e3).unwrap().outer_diameter_m,
            tube.solve(120e3).unwrap().contact_normal_force_n,
            first_contact_pa(tube),
        ]
    };
    let (c, m, f) = (outputs(12), outputs(24), outputs(48));
    for i in 0..3 {
        println!(
            "{i}: 12 -> {:.6}, 24 -> {:.6}, 48 -> {:.6}",
            c[i], m[i], f[i]
        );
        // Converged to 0.2 % already at 12 elements: only then may the error stop shrinking
        // (first contact wanders by about 0.1 kPa with which node touches first).
        assert!(
            (m[i] - f[i]).abs() < (c[i] - f[i]).abs() || (c[i] - f[i]).abs() < 2e-3 * f[i].abs(),
            "output {i} does not converge: {c:?} {m:?} {f:?}"
        );
        assert!(
            (m[i] - f[i]).abs() <= 0.02 * f[i].abs(),
            "output {i}: {m:?} {f:?}"
        );
    }
    // The coarse mesh is measurably off for the contact force: the test can fail.
    assert!((c[1] - f[1]).abs() > 0.01 * f[1]);
}

#[test]
fn plugged_ends_do_not_move_radially() {
    let act = Actuator::new(anchor(25e-3, false), Numerics::default()).unwrap();
    let outer_d = 2.0 * act.params().geometry.outer_radius_m();
    for p in [30e3, 90e3] {
        let r = act.solve(p).unwrap();
        let prof = act.profile(&r);
        assert_eq!(prof.len(), Numerics::default().segment_elements + 1);
        let (first, last) = (prof[0], prof[prof.len() - 1]);
        assert_eq!(first.outer_diameter_m, outer_d);
        assert_eq!(last.outer_diameter_m, outer_d);
        assert_eq!(first.z_m, 0.0);
        // The wall between the plugs does expand, most at mid-length.
        let mid = prof[prof.len() / 2].outer_diameter_m;
        assert!(mid > 1.1 * outer_d, "{mid}");
        // The reported mid-length OD is read from the central elements' midpoints (see
        // the resolved module on reduced integration): between the central nodes' values.
        let c = prof.len() / 2;
        let (lo, hi) = prof[c - 1..=c + 1]
            .iter()
            .fold((f64::MAX, 0.0f64), |(l, h), q| {
                (l.min(q.outer_diameter_m), h.max(q.outer_diameter_m))
            });
        assert!(
            r.outer_diameter_m >= lo && r.outer_diameter_m <= hi,
            "{} not in [{lo}, {hi}]",
            r.outer_diameter_m
        );
        assert!((last.z_m - r.length_m).abs() < 1e-12);
        // Symmetric about mid-length (the segment is, under a half turn about a transverse
        // axis).
        for (a, b) in prof.iter().zip(prof.iter().rev()) {
            assert!((a.outer_diameter_m - b.outer_diameter_m).abs() < 1e-9);
        }
    }
}

#[test]
fn a_long_plugged_segment_tends_to_the_uniform_solution() {
    // Over the middle two-thirds of a segment 50 diameters long the plugs are far away: the
    // stretches and twist match the uniform model's, and the error shrinks with length.
    for (angles, p) in [
        (vec![70.0, -70.0], 60e3),
        (vec![10.0], 40e3),
        (vec![7.0, -7.0], 60e3),
        (vec![30.0], 40e3),
    ] {
        let uniform = Actuator::new(
            ActuatorParams::with_kevlar(Geometry::worm_section(25e-3), &angles),
            Numerics::default(),
        )
        .unwrap()
        .solve(p)
        .unwrap();
        let err = |len: f64| {
            let params = ActuatorParams::with_kevlar(Geometry::worm_section(len), &angles)
                .with_ends(Ends::Plugged);
            let r = Actuator::new(params, elements(48))
                .unwrap()
                .solve(p)
                .unwrap();
            [
                (r.axial_stretch - uniform.axial_stretch).abs(),
                (r.radial_stretch - uniform.radial_stretch).abs(),
                (r.twist_rad_per_m - uniform.twist_rad_per_m).abs() * 4e-3,
                (r.outer_diameter_m - uniform.outer_diameter_m).abs() / 8e-3,
            ]
        };
        let (short, long) = (err(50e-3), err(400e-3));
        println!("{angles:?}: 50 mm {short:?}, 400 mm {long:?}");
        for i in 0..4 {
            assert!(long[i] <= 2e-3, "{angles:?} output {i}: {long:?}");
            assert!(
                long[i] <= short[i].max(1e-4),
                "{angles:?} output {i}: {short:?} {long:?}"
            );
        }
    }
}

/// Total potential energy at an equilibrium (J), through the parameter sensitivity's
/// machinery would be circular: computed here from the work the tube radius does instead.
#[test]
fn the_normal_force_is_the_integral_of_the_contact_pressure_and_the_tubes_work() {
    let act = Actuator::new(anchor(25e-3, true), Numerics::default()).unwrap();
    for p in [100e3, 120e3] {
        let r = act.solve(p).unwrap();
        assert!(r.contact_normal_force_n > 0.0);
        // Trapezoidal integral of 2 pi b p_c over the deformed length, from the profile.
        let prof = act.profile(&r);
        let integral: f64 = prof
            .windows(2)
            .map(|w| {
                let f = |q: &softworm_model::ProfilePoint| {
                    std::f64::consts::PI * q.outer_diameter_m * q.contact_pressure_pa
                };
                0.5 * (f(&w[0]) + f(&w[1])) * (w[1].z_m - w[0].z_m)
            })
            .sum();
        assert!(
            (integral - r.contact_normal_force_n).abs() <= 1e-6 * r.contact_normal_force_n,
            "{integral} vs {}",
            r.contact_normal_force_n
        );
        // The contact patch is where the profile touches the tube, and contact pressure is
        // zero off it.
        let on: Vec<_> = prof
            .iter()
            .filter(|q| q.contact_pressure_pa > 0.0)
            .collect();
        assert!(
            on.iter()
                .all(|q| (q.outer_diameter_m - 13e-3).abs() < 1e-12)
        );
        assert!(
            prof.iter()
                .filter(|q| q.outer_diameter_m < 13e-3 - 1e-12)
                .all(|q| q.contact_pressure_pa == 0.0)
        );
        // Independently: the normal force is the work-conjugate of the tube's radius. The
        // potential energy at equilibrium falls by N dR_t when the tube widens by dR_t
        // (envelope theorem): the derivative of whole solves.
        let h = 1e-7;
        let energy = |rt: f64| {
            let mut params = anchor(25e-3, true);
            params.tube = Some(Tube { inner_radius_m: rt });
            let a = Actuator::new(params, Numerics::default()).unwrap();
            let s = a.solve(p).unwrap();
            a.debug_potential_energy_j(&s)
        };
        let d = (energy(6.5e-3 + h) - energy(6.5e-3 - h)) / (2.0 * h);
        assert!(
            (-d - r.contact_normal_force_n).abs() <= 2e-3 * r.contact_normal_force_n,
            "-dPi/dR_t = {} vs N = {}",
            -d,
            r.contact_normal_force_n
        );
    }
}

#[test]
fn pressure_derivatives_match_finite_differences_of_whole_solves() {
    let cases = [
        (anchor(25e-3, false), 60e3),
        (anchor(25e-3, true), 112e3),
        (
            ActuatorParams::with_kevlar(Geometry::worm_section(30e-3), &[10.0])
                .with_ends(Ends::Plugged),
            40e3,
        ),
    ];
    for (params, p) in cases {
        let act = Actuator::new(params, Numerics::default()).unwrap();
        let r = act.solve(p).unwrap();
        let h = 2.0;
        let (rp, rm) = (
            act.solve_from(&r.state, p + h).unwrap(),
            act.solve_from(&r.state, p - h).unwrap(),
        );
        let fd = |f: fn(&Response) -> f64| (f(&rp) - f(&rm)) / (2.0 * h);
        for (an, num, what) in [
            (r.d_dp.axial_stretch, fd(|r| r.axial_stretch), "axial"),
            (r.d_dp.radial_stretch, fd(|r| r.radial_stretch), "radial"),
            (r.d_dp.twist_rad_per_m, fd(|r| r.twist_rad_per_m), "twist"),
            (r.d_dp.twist_angle_rad, fd(|r| r.twist_angle_rad), "angle"),
            (r.d_dp.outer_diameter_m, fd(|r| r.outer_diameter_m), "OD"),
            (
                r.d_dp.cavity_volume_m3,
                fd(|r| r.cavity_volume_m3),
                "volume",
            ),
            (
                r.d_dp.contact_pressure_pa,
                fd(|r| r.contact_pressure_pa),
                "contact pressure",
            ),
            (
                r.d_dp.contact_normal_force_n,
                fd(|r| r.contact_normal_force_n),
                "normal force",
            ),
        ] {
            assert!(
                (an - num).abs() <= 1e-4 * an.abs().max(num.abs()) + 1e-15,
                "{p} {what}: {an} vs {num}"
            );
        }
        if r.state.in_contact() {
            assert!(r.d_dp.contact_normal_force_n > 0.0);
        }
    }
}

#[test]
fn parameter_sensitivities_match_finite_differences_of_whole_solves() {
    for (params, p) in [(anchor(25e-3, false), 60e3), (anchor(25e-3, true), 115e3)] {
        let act = Actuator::new(params.clone(), Numerics::default()).unwrap();
        let r = act.solve(p).unwrap();
        for fp in [
            FitParameter::ShearModulusPa,
            FitParameter::FiberAngleOffsetRad,
            FitParameter::FiberModulusScale,
        ] {
            let s = act.parameter_sensitivity(&r, fp).unwrap();
            let theta = params.get(fp);
            let h = if fp == FitParameter::FiberAngleOffsetRad {
                1e-5
            } else {
                1e-4 * theta.abs().max(1.0)
            };
            let solve_at = |v: f64| {
                let a = Actuator::new(params.with(fp, v), Numerics::default()).unwrap();
                a.solve(p).unwrap()
            };
            let (rp, rm) = (solve_at(theta + h), solve_at(theta - h));
            let fd = |f: fn(&Response) -> f64| (f(&rp) - f(&rm)) / (2.0 * h);
            for (an, num, what) in [
                (s.axial_stretch, fd(|r| r.axial_stretch), "axial"),
                (s.radial_stretch, fd(|r| r.radial_stretch), "radial"),
                (s.outer_diameter_m, fd(|r| r.outer_diameter_m), "OD"),
                (s.cavity_volume_m3, fd(|r| r.cavity_volume_m3), "volume"),
                (
                    s.contact_normal_force_n,
                    fd(|r| r.contact_normal_force_n),
                    "normal force",
                ),
            ] {
                let scale = an.abs().max(num.abs());
                // A symmetric pair's angle offset is second order: both sides vanish.
                // Round-off of the 1e-9 rad perturbation (through the reactions for the
                // force): 1e-7 of the output itself, per radian.
                let value = match what {
                    "axial" => r.axial_stretch,
                    "radial" => r.radial_stretch,
                    "OD" => r.outer_diameter_m,
                    "volume" => r.cavity_volume_m3,
                    _ => r.contact_normal_force_n,
                };
                let floor = if fp == FitParameter::FiberAngleOffsetRad {
                    1e-7 * value
                } else {
                    1e-15
                };
                assert!(
                    (an - num).abs() <= 2e-3 * scale + floor,
                    "{fp:?} {what} at {p}: {an} vs {num}"
                );
                if fp != FitParameter::FiberAngleOffsetRad
                    && (what == "volume" || (what == "normal force" && r.state.in_contact()))
                {
                    assert!(an.abs() > 0.0, "{fp:?} {what}: zero");
                }
            }
        }
    }
}

#[test]
fn the_fast_neo_hookean_element_matches_the_general_energy() {
    let act = Actuator::new(anchor(25e-3, true), Numerics::default()).unwrap();
    for v in [
        [1.0, 1.0, 0.0, 0.0, 0.0],
        [1.6, 0.9, 0.05, 0.4, -0.03],
        [1.2, 1.1, -0.2, -0.7, 0.2],
    ] {
        let [(e1, g1, h1), (e2, g2, h2)] = act.debug_element_evals(v, 100e3);
        assert!((e1 - e2).abs() <= 1e-12 * e2.abs().max(1.0), "{e1} vs {e2}");
        for i in 0..5 {
            assert!((g1[i] - g2[i]).abs() <= 1e-11 * g2[i].abs().max(1.0));
            for j in 0..5 {
                assert!(
                    (h1[i][j] - h2[i][j]).abs() <= 1e-10 * h2[i][j].abs().max(1.0),
                    "{v:?} h{i}{j}: {} vs {}",
                    h1[i][j],
                    h2[i][j]
                );
            }
        }
    }
}

#[test]
fn the_default_worms_anchor_grips_far_less_than_the_uniform_model_says() {
    // The consequence: at 97.5 kPa the uniform model (2/3 contact) promises 4.82 N of
    // friction at mu = 0.6; the resolved model gives what the FE does (about 1.5 N normal
    // force at 97.5 kPa, from 0 at 91.2 to 2.22 at 100: about 0.9 N of friction).
    let uniform = {
        let mut p = anchor(25e-3, true);
        p.ends = Ends::Uniform;
        Actuator::new(p, Numerics::default()).unwrap()
    };
    let plugged = Actuator::new(anchor(25e-3, true), Numerics::default()).unwrap();
    let (u, r) = (
        uniform.solve(97.5e3).unwrap(),
        plugged.solve(97.5e3).unwrap(),
    );
    println!(
        "97.5 kPa: uniform {:.2} N, resolved {:.2} N normal force",
        u.contact_normal_force_n, r.contact_normal_force_n
    );
    assert!(u.anchoring_force_n(0.6) > 4.8);
    assert!(r.contact_normal_force_n > 0.8 && r.contact_normal_force_n < 2.2);
    assert!(r.anchoring_force_n(0.6) < 1.3);
}

#[test]
fn the_anchor_length_question_has_an_answer_that_holds_and_one_shorter_does_not() {
    use softworm_model::design::anchor_length_for_hold;
    let a = anchor_length_for_hold(
        &anchor(25e-3, true),
        Numerics::default(),
        3.21,
        0.4,
        100e3,
        (10e-3, 80e-3),
        0.1e-3,
    )
    .unwrap();
    println!("{a:?}");
    assert!(a.holding_force_n >= 3.21);
    // 0.2 mm shorter holds less than asked.
    let mut p = anchor(a.length_m - 0.2e-3, true);
    p.geometry.length_m = a.length_m - 0.2e-3;
    let r = Actuator::new(p, Numerics::default())
        .unwrap()
        .solve(100e3)
        .unwrap();
    assert!(r.anchoring_force_n(0.4) < 3.21);
    // The 25 mm anchor does not hold it below 100 kPa (it needs about 118 kPa).
    assert!(a.length_m > 25e-3);
    // Asking for the impossible says so.
    let e = anchor_length_for_hold(
        &anchor(25e-3, true),
        Numerics::default(),
        500.0,
        0.4,
        100e3,
        (10e-3, 40e-3),
        0.1e-3,
    )
    .unwrap_err();
    assert!(e.to_string().contains("no anchor up to 40.0 mm"), "{e}");
}
