//! Numerical quality: through-wall resolution, exact tangent, derivatives.

use softworm_model::{Actuator, ActuatorParams, Geometry, Numerics, Response, Tube};

fn outputs(r: &Response) -> [f64; 6] {
    [
        r.axial_stretch,
        r.radial_stretch,
        r.twist_rad_per_m,
        r.cavity_volume_m3,
        r.fiber_stretch[0],
        r.contact_pressure_pa,
    ]
}

fn designs() -> Vec<(Geometry, Vec<f64>)> {
    let paper = Geometry::paper_characterisation();
    let anchor = Geometry::worm_section(20e-3);
    let thick = Geometry {
        inner_radius_m: 2e-3,
        wall_m: 5e-3,
        length_m: 60e-3,
    };
    vec![
        (paper, vec![0.0]),
        (paper, vec![-3.0]),
        (paper, vec![30.0]),
        (paper, vec![70.0]),
        (paper, vec![90.0]),
        (paper, vec![17.0, -67.0]),
        (anchor, vec![70.0, -70.0]),
        (thick, vec![40.0]),
    ]
}

#[test]
fn doubling_the_wall_resolution_changes_no_output_by_more_than_0_1_percent() {
    for (g, angles) in designs() {
        let params = ActuatorParams::with_kevlar(g, &angles);
        for layers in [
            Numerics::default().wall_layers,
            2 * Numerics::default().wall_layers,
        ] {
            let coarse = Actuator::new(
                params.clone(),
                Numerics {
                    wall_layers: layers,
                    ..Numerics::default()
                },
            )
            .unwrap();
            let fine = Actuator::new(
                params.clone(),
                Numerics {
                    wall_layers: 2 * layers,
                    ..Numerics::default()
                },
            )
            .unwrap();
            for p in [15e3, 40e3, 62e3] {
                let (c, f) = (coarse.solve(p).unwrap(), fine.solve(p).unwrap());
                for (i, (x, y)) in outputs(&c).iter().zip(outputs(&f)).enumerate() {
                    // 0.1 % of the value, and also of the change from rest (floored, so that
                    // a near-zero deformation is not judged by its rounding).
                    let rest = [1.0, 1.0, 0.0, 0.0, 1.0, 0.0][i];
                    assert!(
                        (x - y).abs() <= 1e-3 * y.abs(),
                        "{angles:?} layers {layers}: output {i} {x} vs {y}"
                    );
                    let floor = [1e-3, 1e-3, 0.1, 0.0, 1e-4, 1.0][i];
                    let scale = (y - rest)
                        .abs()
                        .max(floor)
                        .max(1e-3 * y.abs() * (i == 3) as u8 as f64);
                    assert!(
                        (x - y).abs() <= 1e-3 * scale,
                        "{angles:?} layers {layers}: output {i} {x} vs {y} (vs deformation)"
                    );
                }
            }
        }
    }
}

#[test]
fn pressure_derivatives_match_finite_differences() {
    let mut cases = designs();
    let anchor = Geometry::worm_section(20e-3);
    cases.push((anchor, vec![70.0, -70.0]));
    for (k, (g, angles)) in cases.into_iter().enumerate() {
        let mut params = ActuatorParams::with_kevlar(g, &angles);
        let p = if k == 8 {
            params.tube = Some(Tube {
                inner_radius_m: 6.5e-3,
            });
            120e3 // in contact
        } else {
            40e3
        };
        let act = Actuator::new(params, Numerics::default()).unwrap();
        let h = 1.0;
        let (r, rp, rm) = (
            act.solve(p).unwrap(),
            act.solve(p + h).unwrap(),
            act.solve(p - h).unwrap(),
        );
        let fd = |f: fn(&Response) -> f64| (f(&rp) - f(&rm)) / (2.0 * h);
        let pairs: [(f64, f64, &str); 6] = [
            (r.d_dp.axial_stretch, fd(|r| r.axial_stretch), "axial"),
            (r.d_dp.radial_stretch, fd(|r| r.radial_stretch), "radial"),
            (r.d_dp.twist_rad_per_m, fd(|r| r.twist_rad_per_m), "twist"),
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
                "contact force",
            ),
        ];
        for (an, num, what) in pairs {
            assert!(
                (an - num).abs() <= 1e-5 * an.abs().max(num.abs()) + 1e-14,
                "{angles:?} {what}: {an} vs {num}"
            );
        }
    }
}

#[test]
fn energy_tangent_matches_finite_differences() {
    for (g, angles) in designs() {
        let act =
            Actuator::new(ActuatorParams::with_kevlar(g, &angles), Numerics::default()).unwrap();
        let x = Actuator::unknowns(&act.solve(30e3).unwrap().state);
        let x = [x[0] * 1.01, x[1] * 0.995, x[2] + 0.01]; // off equilibrium
        let (gr, he) = (act.debug_gradient(x, 30e3), act.debug_hessian(x, 30e3));
        let h = 1e-6;
        for i in 0..3 {
            let (mut xp, mut xm) = (x, x);
            xp[i] += h;
            xm[i] -= h;
            let de = (act.debug_energy(xp, 30e3) - act.debug_energy(xm, 30e3)) / (2.0 * h);
            assert!(
                (de - gr[i]).abs() <= 1e-6 * gr[i].abs().max(1e-3),
                "{angles:?} grad {i}: {} vs {de}",
                gr[i]
            );
            let (gp, gm) = (act.debug_gradient(xp, 30e3), act.debug_gradient(xm, 30e3));
            for j in 0..3 {
                let dh = (gp[j] - gm[j]) / (2.0 * h);
                assert!(
                    (dh - he[i][j]).abs() <= 1e-5 * he[i][j].abs().max(1.0),
                    "{angles:?} hess {i}{j}: {} vs {dh}",
                    he[i][j]
                );
            }
        }
    }
}

#[test]
fn other_elastomer_laws_reduce_to_neo_hookean_in_their_limits() {
    use softworm_model::{Elastomer, Gent, MooneyRivlin};
    let g = Geometry::paper_characterisation();
    let nh = ActuatorParams::with_kevlar(g, &[30.0]);
    let gent = ActuatorParams {
        elastomer: Elastomer::Gent(Gent {
            shear_modulus_pa: 240e3,
            locking_jm: 1e9,
        }),
        ..nh.clone()
    };
    let mr = ActuatorParams {
        elastomer: Elastomer::MooneyRivlin(MooneyRivlin {
            c10_pa: 120e3,
            c01_pa: 0.0,
        }),
        ..nh.clone()
    };
    let stiff_gent = ActuatorParams {
        elastomer: Elastomer::Gent(Gent {
            shear_modulus_pa: 240e3,
            locking_jm: 2.0,
        }),
        ..nh.clone()
    };
    let mr2 = ActuatorParams {
        elastomer: Elastomer::MooneyRivlin(MooneyRivlin {
            c10_pa: 90e3,
            c01_pa: 30e3,
        }),
        ..nh.clone()
    };
    let solve = |p: ActuatorParams| {
        Actuator::new(p, Numerics::default())
            .unwrap()
            .solve(62e3)
            .unwrap()
    };
    let (a, b, c) = (solve(nh), solve(gent), solve(mr));
    for (x, y) in outputs(&a)
        .iter()
        .zip(outputs(&b))
        .chain(outputs(&a).iter().zip(outputs(&c)))
    {
        assert!((x - y).abs() <= 1e-6 * x.abs().max(1e-9));
    }
    // Strain stiffening (Gent) and the I2 term (Mooney-Rivlin) both reduce the expansion.
    assert!(solve(stiff_gent).radial_stretch < a.radial_stretch - 1e-3);
    assert!((solve(mr2).radial_stretch - a.radial_stretch).abs() > 1e-4);
}

#[test]
fn parameter_sensitivities_match_finite_differences_of_whole_solves() {
    use softworm_model::FitParameter;
    let anchor = Geometry::worm_section(20e-3);
    let cases = [
        (
            ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[30.0]),
            40e3,
        ),
        (
            ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[17.0, -67.0]),
            60e3,
        ),
        (
            {
                let mut p = ActuatorParams::with_kevlar(anchor, &[70.0, -70.0]);
                p.tube = Some(Tube {
                    inner_radius_m: 6.5e-3,
                });
                p
            },
            120e3,
        ),
    ];
    for (params, p) in cases {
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
                Actuator::new(params.with(fp, v), Numerics::default())
                    .unwrap()
                    .solve(p)
                    .unwrap()
            };
            let (rp, rm) = (solve_at(theta + h), solve_at(theta - h));
            let fd = |f: fn(&Response) -> f64| (f(&rp) - f(&rm)) / (2.0 * h);
            for (an, num, what) in [
                (s.axial_stretch, fd(|r| r.axial_stretch), "axial"),
                (s.radial_stretch, fd(|r| r.radial_stretch), "radial"),
                (s.twist_rad_per_m, fd(|r| r.twist_rad_per_m), "twist"),
                (s.cavity_volume_m3, fd(|r| r.cavity_volume_m3), "volume"),
                (
                    s.contact_pressure_pa,
                    fd(|r| r.contact_pressure_pa),
                    "contact",
                ),
                (
                    s.contact_normal_force_n,
                    fd(|r| r.contact_normal_force_n),
                    "normal force",
                ),
            ] {
                let scale = an.abs().max(num.abs());
                assert!(
                    (an - num).abs() <= 1e-3 * scale + 1e-15,
                    "{fp:?} {what}: {an} vs {num}"
                );
                // Axial stretch and volume always move with these parameters (b/B is pinned in
                // contact, twist vanishes for symmetric fibers): a zero there would check nothing.
                // (An angle offset on a symmetric pair is second order by symmetry.)
                let moduli = fp != FitParameter::FiberAngleOffsetRad;
                assert!(
                    !(moduli && matches!(what, "axial" | "volume")) || an.abs() > 0.0,
                    "{fp:?} {what}: zero derivative"
                );
                // In contact the wall pressure moves with the moduli (the anchor's holding force
                // is what a fitter of friction data varies them for).
                assert!(
                    !(moduli && r.contact_pressure_pa > 0.0 && what == "contact") || an.abs() > 0.0,
                    "{fp:?} {what}: zero derivative in contact"
                );
            }
        }
    }
}
