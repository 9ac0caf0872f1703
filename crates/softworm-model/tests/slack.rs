//! Fiber slack (`Effects::fiber_slack_strain`): the fibers carry load only past a slack
//! strain. Zero slack is the nominal model; slack softens the low-pressure response and
//! shifts the high-pressure one; both solvers agree; the tangent and the parameter
//! sensitivity are exact.

// Index loops over parallel fixed-size arrays read clearer than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use softworm_model::solver::{SLACK_ONSET_FRACTION, slack_ramp};
use softworm_model::{
    Actuator, ActuatorParams, Ends, FitParameter, Geometry, Numerics, Response, Tube,
};

/// The labelled sets' actuators: the paper's 30 and 70 deg tubes (uniform), the worm's
/// anchor (in its tube), extender and twister (plugged), with a pressure near the top of
/// their protocol.
fn actuators() -> Vec<(&'static str, ActuatorParams, f64)> {
    let plugged = |len: f64, angles: &[f64]| {
        ActuatorParams::with_kevlar(Geometry::worm_section(len), angles).with_ends(Ends::Plugged)
    };
    let mut anchor = plugged(25e-3, &[70.0, -70.0]);
    anchor.tube = Some(Tube {
        inner_radius_m: 6.5e-3,
    });
    vec![
        (
            "paper 30",
            ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[30.0]),
            50e3,
        ),
        (
            "paper 70",
            ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[70.0]),
            50e3,
        ),
        ("anchor", anchor, 110e3),
        ("extender", plugged(40e-3, &[7.0, -7.0]), 60e3),
        ("twister", plugged(30e-3, &[10.0]), 80e3),
    ]
}

fn with_slack(p: &ActuatorParams, slack: f64) -> ActuatorParams {
    let mut q = p.clone();
    q.effects.fiber_slack_strain = slack;
    q
}

fn sweep(p: ActuatorParams, pressures: &[f64]) -> Vec<Response> {
    let act = Actuator::new(p, Numerics::default()).unwrap();
    act.sweep(pressures)
        .into_iter()
        .map(|r| r.expect("converges"))
        .collect()
}

fn outputs(r: &Response) -> [f64; 8] {
    [
        r.axial_stretch,
        r.radial_stretch,
        r.twist_rad_per_m,
        r.cavity_volume_m3,
        r.contact_normal_force_n,
        r.fiber_stretch[0],
        r.fiber_tension_n[0],
        r.d_dp.cavity_volume_m3,
    ]
}

#[test]
fn the_ramp_is_the_taut_fiber_at_zero_slack_and_c2_otherwise() {
    // Zero slack: the nominal fiber, in compression too.
    for e in [-0.03, -1e-6, 0.0, 1e-4, 0.05] {
        assert_eq!(slack_ramp(e, 0.0), [e, 1.0, 0.0]);
    }
    let s = 0.02;
    let w = SLACK_ONSET_FRACTION * s;
    // Loose below the onset, a shifted taut fiber above it.
    assert_eq!(slack_ramp(-0.01, s), [0.0; 3]);
    assert_eq!(slack_ramp(s - 0.5 * w - 1e-9, s), [0.0; 3]);
    let [r, dr, ddr] = slack_ramp(0.04, s);
    assert!((r - 0.02).abs() < 1e-15 && dr == 1.0 && ddr == 0.0);
    // Continuous value, slope and curvature at both ends of the onset, and the derivatives
    // are those of the value (central differences) inside it.
    for edge in [s - 0.5 * w, s + 0.5 * w] {
        let (a, b) = (slack_ramp(edge - 1e-10, s), slack_ramp(edge + 1e-10, s));
        // Curvature scale 1.5 / w; 1e-10 either side moves it by 6e-10 / w^2.
        for (k, tol) in [1e-9, 1e-8, 1e-9 / (w * w)].into_iter().enumerate() {
            assert!(
                (a[k] - b[k]).abs() < tol,
                "edge {edge} order {k}: {a:?} {b:?}"
            );
        }
    }
    let h = 1e-7;
    for e in [0.016, 0.019, 0.02, 0.023] {
        let [_, dr, ddr] = slack_ramp(e, s);
        let (p, m) = (slack_ramp(e + h, s), slack_ramp(e - h, s));
        assert!(((p[0] - m[0]) / (2.0 * h) - dr).abs() < 1e-6, "{e}");
        assert!(
            ((p[1] - m[1]) / (2.0 * h) - ddr).abs() < 1e-4 * ddr.abs().max(1.0),
            "{e}"
        );
    }
}

#[test]
fn zero_slack_matches_the_nominal_model_exactly_on_a_sweep() {
    for (name, params, p_max) in actuators() {
        let pressures: Vec<f64> = (0..=10).map(|i| p_max * i as f64 / 10.0).collect();
        let nominal = sweep(params.clone(), &pressures);
        // Zero slack given explicitly, both as an effect and on the families.
        let zero = sweep(with_slack(&params, 0.0), &pressures);
        let on_families = sweep(params.with(FitParameter::FiberSlackStrain, 0.0), &pressures);
        // A vanishing slack differs from zero slack only by its size: no jump at zero.
        let tiny = sweep(with_slack(&params, 1e-9), &pressures);
        for i in 0..pressures.len() {
            let (n, z, f, t) = (
                outputs(&nominal[i]),
                outputs(&zero[i]),
                outputs(&on_families[i]),
                outputs(&tiny[i]),
            );
            assert_eq!(n, z, "{name} at {} Pa", pressures[i]);
            assert_eq!(n, f, "{name} at {} Pa", pressures[i]);
            for k in 0..6 {
                assert!(
                    (n[k] - t[k]).abs() <= 1e-6 * n[k].abs().max(1.0),
                    "{name} at {} Pa output {k}: {} vs {}",
                    pressures[i],
                    n[k],
                    t[k]
                );
            }
        }
    }
}

#[test]
fn slack_softens_the_low_pressure_response_and_shifts_the_high_pressure_one() {
    let s = 0.02;
    for (name, params, p_max) in actuators() {
        let dp = 0.01 * p_max;
        let (p_lo, p_hi) = (0.05 * p_max, p_max - dp);
        let pressures = [p_lo, p_lo + dp, p_hi, p_hi + dp];
        let nominal = sweep(params.clone(), &pressures);
        let slack = sweep(with_slack(&params, s), &pressures);
        // Compliance along the fibers: d(fiber stretch)/dp.
        let along =
            |r: &[Response], i: usize| (r[i + 1].fiber_stretch[0] - r[i].fiber_stretch[0]) / dp;
        let (n_lo, s_lo, n_hi, s_hi) = (&nominal[0], &slack[0], &nominal[2], &slack[2]);
        println!(
            "{name}: at {:.1} kPa fiber compliance {:.3e} -> {:.3e} /Pa, volume {:.3e} -> \
             {:.3e} m^3/Pa; at {:.0} kPa fiber compliance {:.3e} -> {:.3e} /Pa, stretch \
             {:.5} -> {:.5}, tension {:.3} -> {:.3} N",
            p_lo / 1e3,
            along(&nominal, 0),
            along(&slack, 0),
            n_lo.d_dp.cavity_volume_m3,
            s_lo.d_dp.cavity_volume_m3,
            p_hi / 1e3,
            along(&nominal, 2),
            along(&slack, 2),
            n_hi.fiber_stretch[0],
            s_hi.fiber_stretch[0],
            n_hi.fiber_tension_n[0],
            s_hi.fiber_tension_n[0]
        );
        // Low pressure: the fibers have not engaged (no tension, stretched less than the
        // slack) and the tube is the elastomer alone: far more compliant along the fibers,
        // and (losing stiffness, never gaining it) at least as compliant in volume.
        assert_eq!(s_lo.fiber_tension_n[0], 0.0, "{name}");
        assert!(n_lo.fiber_tension_n[0] > 0.0, "{name}");
        assert!(s_lo.fiber_stretch[0] - 1.0 < s, "{name}");
        assert!(along(&slack, 0) > 20.0 * along(&nominal, 0), "{name}");
        assert!(
            s_lo.d_dp.cavity_volume_m3 >= n_lo.d_dp.cavity_volume_m3,
            "{name}: {} vs {}",
            s_lo.d_dp.cavity_volume_m3,
            n_lo.d_dp.cavity_volume_m3
        );
        // High pressure: taut fibers one slack longer, carrying nearly the nominal load,
        // with nearly the nominal compliance along them.
        let shift = s_hi.fiber_stretch[0] - n_hi.fiber_stretch[0];
        assert!((shift - s).abs() < 0.1 * s, "{name}: shift {shift}");
        let t = s_hi.fiber_tension_n[0] / n_hi.fiber_tension_n[0];
        assert!((t - 1.0).abs() < 0.2, "{name}: tension ratio {t}");
        let c = along(&slack, 2) / along(&nominal, 2);
        assert!((c - 1.0).abs() < 0.15, "{name}: compliance ratio {c}");
    }
}

#[test]
fn a_long_plugged_segment_with_slack_tends_to_the_uniform_solution() {
    let s = 0.015;
    for (angles, p) in [
        (vec![70.0, -70.0], 60e3),
        (vec![10.0], 40e3),
        (vec![30.0], 40e3),
    ] {
        let uniform = |len: f64| {
            let params = ActuatorParams::with_kevlar(Geometry::worm_section(len), &angles);
            Actuator::new(with_slack(&params, s), Numerics::default())
                .unwrap()
                .solve(p)
                .unwrap()
        };
        let u = uniform(25e-3);
        let params = ActuatorParams::with_kevlar(Geometry::worm_section(400e-3), &angles)
            .with_ends(Ends::Plugged);
        let numerics = Numerics {
            segment_elements: 48,
            ..Numerics::default()
        };
        let r = Actuator::new(with_slack(&params, s), numerics)
            .unwrap()
            .solve(p)
            .unwrap();
        let nominal = uniform_nominal(&angles, p);
        let err = [
            (r.axial_stretch - u.axial_stretch).abs(),
            (r.radial_stretch - u.radial_stretch).abs(),
            (r.twist_rad_per_m - u.twist_rad_per_m).abs() * 4e-3,
            (r.fiber_stretch[0] - u.fiber_stretch[0]).abs(),
        ];
        let effect = [
            (u.axial_stretch - nominal.axial_stretch).abs(),
            (u.radial_stretch - nominal.radial_stretch).abs(),
            (u.twist_rad_per_m - nominal.twist_rad_per_m).abs() * 4e-3,
            (u.fiber_stretch[0] - nominal.fiber_stretch[0]).abs(),
        ];
        println!("{angles:?}: resolved - uniform {err:?}; slack's own effect {effect:?}");
        for i in 0..4 {
            assert!(err[i] <= 2e-3, "{angles:?} output {i}: {err:?}");
        }
        // The agreement is not that of two models the slack does not reach.
        assert!(effect[3] > 0.01, "{angles:?}: {effect:?}");
    }
}

fn uniform_nominal(angles: &[f64], p: f64) -> Response {
    Actuator::new(
        ActuatorParams::with_kevlar(Geometry::worm_section(25e-3), angles),
        Numerics::default(),
    )
    .unwrap()
    .solve(p)
    .unwrap()
}

#[test]
fn the_energy_tangent_with_slack_matches_finite_differences() {
    let s = 0.02;
    for angles in [vec![30.0], vec![70.0], vec![10.0, -40.0]] {
        let params = with_slack(
            &ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &angles),
            s,
        );
        let act = Actuator::new(params, Numerics::default()).unwrap();
        // Below, inside and beyond the fibers' onset.
        for p in [3e3, 10e3, 20e3, 45e3] {
            let r = act.solve(p).unwrap();
            let x = Actuator::unknowns(&r.state);
            let x = [x[0] * 1.002, x[1] * 0.999, x[2] + 0.002];
            let (gr, he) = (act.debug_gradient(x, p), act.debug_hessian(x, p));
            let h = 1e-7;
            for i in 0..3 {
                let (mut xp, mut xm) = (x, x);
                xp[i] += h;
                xm[i] -= h;
                let de = (act.debug_energy(xp, p) - act.debug_energy(xm, p)) / (2.0 * h);
                assert!(
                    (de - gr[i]).abs() <= 1e-6 * gr[i].abs().max(1e-3),
                    "{angles:?} at {p}: grad {i}: {} vs {de}",
                    gr[i]
                );
                let (gp, gm) = (act.debug_gradient(xp, p), act.debug_gradient(xm, p));
                for j in 0..3 {
                    let dh = (gp[j] - gm[j]) / (2.0 * h);
                    assert!(
                        (dh - he[i][j]).abs() <= 1e-5 * he[i][j].abs().max(1.0),
                        "{angles:?} at {p}: hess {i}{j}: {} vs {dh}",
                        he[i][j]
                    );
                }
            }
        }
    }
}

#[test]
fn the_resolved_elements_fast_energy_with_slack_matches_the_general_one() {
    // The resolved model's neo-Hookean element (fixed-size jet) against the same section
    // energy through num-dual, at states whose fibers are loose, engaging and taut.
    let mut params = with_slack(
        &ActuatorParams::with_kevlar(Geometry::worm_section(25e-3), &[70.0, -70.0]),
        0.02,
    )
    .with_ends(Ends::Plugged);
    params.tube = Some(Tube {
        inner_radius_m: 6.5e-3,
    });
    let act = Actuator::new(params, Numerics::default()).unwrap();
    // With b = lambda = 1 and no twist the fiber stretch is sqrt(1 + b'^2 sin^2 70 deg):
    // b' = 0.2128 puts both families at 1.9797 %, inside the onset (1.95-2.05 %).
    for v in [
        [1.0, 1.0, 0.0, 0.0, 0.0],
        [1.005, 1.0, 0.0, 0.05, 0.0],
        [1.0, 1.0, 0.0, 0.2128, 0.0],
        [1.0, 1.0, 0.003, 0.2128, 0.002],
        [1.02, 1.02, 0.01, 0.1, -0.01],
        [1.6, 0.9, 0.05, 0.4, -0.03],
    ] {
        let [(e1, g1, h1), (e2, g2, h2)] = act.debug_element_evals(v, 60e3);
        // The fast element's gradient against central differences of its own energy.
        let h = 1e-7;
        for i in 0..5 {
            let (mut vp, mut vm) = (v, v);
            vp[i] += h;
            vm[i] -= h;
            let fd = (act.debug_element_evals(vp, 60e3)[0].0
                - act.debug_element_evals(vm, 60e3)[0].0)
                / (2.0 * h);
            assert!(
                (fd - g1[i]).abs() <= 1e-6 * g1[i].abs().max(1e-2),
                "{v:?} g{i}: {} vs {fd}",
                g1[i]
            );
        }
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
fn the_slack_sensitivity_matches_finite_differences_of_whole_solves() {
    for (name, params, p_max) in actuators() {
        // At zero slack (a one-sided derivative: slack cannot be negative) and at 1.5 %.
        for (s, p) in [(0.0, 0.6 * p_max), (0.015, 0.6 * p_max), (0.015, p_max)] {
            let params = with_slack(&params, s);
            let act = Actuator::new(params.clone(), Numerics::default()).unwrap();
            let r = act.solve(p).unwrap();
            let sens = act
                .parameter_sensitivity(&r, FitParameter::FiberSlackStrain)
                .unwrap();
            let h = 1e-5;
            let solve_at = |extra: f64| {
                Actuator::new(with_slack(&params, s + extra), Numerics::default())
                    .unwrap()
                    .solve(p)
                    .unwrap()
            };
            // Central where both sides exist, otherwise second-order forward.
            let fd = |f: fn(&Response) -> f64| {
                if s > h {
                    (f(&solve_at(h)) - f(&solve_at(-h))) / (2.0 * h)
                } else {
                    (-3.0 * f(&r) + 4.0 * f(&solve_at(h)) - f(&solve_at(2.0 * h))) / (2.0 * h)
                }
            };
            for (an, num, what) in [
                (sens.axial_stretch, fd(|r| r.axial_stretch), "axial"),
                (sens.radial_stretch, fd(|r| r.radial_stretch), "radial"),
                (sens.twist_rad_per_m, fd(|r| r.twist_rad_per_m), "twist"),
                (sens.cavity_volume_m3, fd(|r| r.cavity_volume_m3), "volume"),
                (
                    sens.contact_normal_force_n,
                    fd(|r| r.contact_normal_force_n),
                    "normal force",
                ),
            ] {
                let scale = an.abs().max(num.abs());
                assert!(
                    (an - num).abs() <= 5e-3 * scale + 1e-9,
                    "{name} slack {s} at {p}: {what}: {an} vs {num}"
                );
            }
            assert!(sens.cavity_volume_m3.abs() > 0.0, "{name}: no sensitivity");
        }
    }
}

#[test]
fn bad_slack_is_refused_naming_the_field() {
    let base = ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[30.0]);
    for bad in [-1e-3, 0.1, 0.5, f64::NAN, f64::INFINITY] {
        let e = Actuator::new(with_slack(&base, bad), Numerics::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("effects.fiber_slack_strain"), "{bad}: {e}");
    }
    // A slack on the families plus one as an effect may not pass the bound together.
    let mut p = with_slack(&base, 0.06);
    p.fibers[0].slack_strain = 0.05;
    let e = Actuator::new(p, Numerics::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("fibers.slack_strain"), "{e}");
}
