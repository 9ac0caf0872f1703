//! Checks of the solver against equations it does not use: the Cauchy-stress form of
//! radial, axial and torque equilibrium of the tube with its fiber membrane, and the closed
//! form of plane-strain inflation of a neo-Hookean tube.

use softworm_model::{Actuator, ActuatorParams, FiberFamily, Geometry, Numerics, Response, Tube};
use std::f64::consts::PI;

struct Resid {
    radial: f64,
    axial: f64,
    torque: f64,
}

/// Equilibrium residuals (relative) of a neo-Hookean tube from its deformed state alone.
fn residuals(params: &ActuatorParams, r: &Response) -> Resid {
    let mu = match params.elastomer {
        softworm_model::Elastomer::NeoHookean(m) => m.shear_modulus_pa,
        _ => unreachable!(),
    };
    let (ra, rb) = (
        params.geometry.inner_radius_m,
        params.geometry.outer_radius_m(),
    );
    let lam = r.axial_stretch;
    let gam = r.twist_rad_per_m * lam; // per reference length
    let a = r.inner_radius_m;
    let b = r.outer_diameter_m / 2.0;
    let p = r.pressure_pa;
    // Left Cauchy-Green components at deformed radius rr.
    let big_r = |rr: f64| (ra * ra + lam * (rr * rr - a * a)).sqrt();
    let bc = |rr: f64| {
        let rr0 = big_r(rr);
        let brr = (rr0 / (lam * rr)).powi(2);
        let btt = (rr / rr0).powi(2) + (rr * gam).powi(2);
        (brr, btt, rr * gam * lam)
    };
    // Fiber membrane tensions (force per deformed length) at r = b.
    let js = (b / rb) * lam;
    let (mut ntt, mut nzz, mut ntz) = (0.0, 0.0, 0.0);
    for f in &params.fibers {
        let (c, s) = (f.angle_rad.cos(), f.angle_rad.sin());
        let ft = b / rb * c + b * gam * s;
        let fz = lam * s;
        let lf = (ft * ft + fz * fz).sqrt();
        let k = f.membrane_stiffness_n_per_m() * (lf - 1.0) / lf / js;
        ntt += k * ft * ft;
        nzz += k * fz * fz;
        ntz += k * ft * fz;
    }
    // sigma_rr(r) = -p + int_a^r mu (btt - brr) / rho d rho; composite Simpson.
    let n = 4000;
    let h = (b - a) / n as f64;
    let mut srr = -p;
    let (mut axial, mut torque) = (0.0, 0.0);
    let f_hoop = |rr: f64| {
        let (brr, btt, _) = bc(rr);
        mu * (btt - brr) / rr
    };
    let mut prev = a;
    for i in 0..n {
        let (r0, r1) = (prev, a + h * (i + 1) as f64);
        let rm = 0.5 * (r0 + r1);
        let srr_m =
            srr + (rm - r0) / 6.0 * (f_hoop(r0) + 4.0 * f_hoop(0.5 * (r0 + rm)) + f_hoop(rm));
        let srr_1 = srr + (r1 - r0) / 6.0 * (f_hoop(r0) + 4.0 * f_hoop(rm) + f_hoop(r1));
        let szz = |rr: f64, s_rr: f64| {
            let (brr, _, _) = bc(rr);
            s_rr + mu * (lam * lam - brr)
        };
        let stz = |rr: f64| mu * bc(rr).2;
        axial += (r1 - r0) / 6.0
            * (2.0 * PI * r0 * szz(r0, srr)
                + 4.0 * 2.0 * PI * rm * szz(rm, srr_m)
                + 2.0 * PI * r1 * szz(r1, srr_1));
        torque += (r1 - r0) / 6.0
            * (2.0 * PI * r0 * r0 * stz(r0)
                + 4.0 * 2.0 * PI * rm * rm * stz(rm)
                + 2.0 * PI * r1 * r1 * stz(r1));
        srr = srr_1;
        prev = r1;
    }
    let scale = p.abs().max(1.0);
    Resid {
        // Outer surface: sigma_rr(b) = -N_tt / b (the fiber membrane squeezes the wall).
        radial: (srr + ntt / b) / scale,
        // End cap: wall + fibers carry p pi a^2.
        axial: (axial + 2.0 * PI * b * nzz - p * PI * a * a) / (scale * PI * a * a),
        // Free end: no torque.
        torque: (torque + 2.0 * PI * b * b * ntz) / (scale * PI * a * a * b),
    }
}

fn check(angles: &[f64], geometry: Geometry, pressures: &[f64]) {
    let params = ActuatorParams::with_kevlar(geometry, angles);
    let act = Actuator::new(
        params.clone(),
        Numerics {
            wall_layers: 8,
            ..Numerics::default()
        },
    )
    .unwrap();
    for r in act.sweep(pressures) {
        let r = r.unwrap();
        let e = residuals(&params, &r);
        assert!(
            e.radial.abs() < 1e-6,
            "{angles:?} at {} Pa: radial residual {}",
            r.pressure_pa,
            e.radial
        );
        assert!(
            e.axial.abs() < 1e-6,
            "{angles:?} at {} Pa: axial residual {}",
            r.pressure_pa,
            e.axial
        );
        assert!(
            e.torque.abs() < 1e-6,
            "{angles:?} at {} Pa: torque residual {}",
            r.pressure_pa,
            e.torque
        );
    }
}

#[test]
fn cauchy_equilibrium_holds_for_single_families() {
    for a in [0.0, 10.0, 30.0, 45.0, 70.0, 90.0, -20.0] {
        check(
            &[a],
            Geometry::paper_characterisation(),
            &[10e3, 31e3, 62e3],
        );
    }
}

#[test]
fn cauchy_equilibrium_holds_for_two_families_and_thick_walls() {
    check(
        &[17.0, -67.0],
        Geometry::paper_characterisation(),
        &[20e3, 62e3],
    );
    check(
        &[60.0, -11.0],
        Geometry::paper_characterisation(),
        &[20e3, 62e3],
    );
    let thick = Geometry {
        inner_radius_m: 2e-3,
        wall_m: 4e-3,
        length_m: 50e-3,
    };
    check(&[30.0], thick, &[50e3, 150e3]);
    check(
        &[70.0, -70.0],
        Geometry::worm_section(20e-3),
        &[50e3, 100e3],
    );
}

#[test]
fn the_residual_check_detects_a_wrong_state() {
    // Guard against a check that cannot fail: perturb a correct state and see it flagged.
    let params = ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[30.0]);
    let act = Actuator::new(params.clone(), Numerics::default()).unwrap();
    let mut r = act.solve(40e3).unwrap();
    r.axial_stretch *= 1.001;
    let e = residuals(&params, &r);
    assert!(e.radial.abs().max(e.axial.abs()).max(e.torque.abs()) > 1e-4);
}

#[test]
fn axial_fibers_reduce_to_plane_strain_inflation() {
    // With (nearly) inextensible axial fibers the tube cannot lengthen: plane-strain
    // inflation, p = mu [ln(la/lb) + (lb^-2 - la^-2)/2] with la = a/A, lb = b/B.
    let g = Geometry::paper_characterisation();
    let mut params = ActuatorParams::with_kevlar(g, &[90.0]);
    params.fibers[0] = FiberFamily {
        modulus_pa: 31.067e9 * 1e4,
        ..params.fibers[0]
    };
    let act = Actuator::new(params, Numerics::default()).unwrap();
    let mu = 240e3;
    for p in [5e3, 20e3, 40e3, 60e3, 64e3] {
        let r = act.solve(p).unwrap();
        assert!((r.axial_stretch - 1.0).abs() < 1e-6);
        let la = r.inner_radius_m / g.inner_radius_m;
        let lb = r.outer_diameter_m / 2.0 / g.outer_radius_m();
        let closed = mu * ((la / lb).ln() + 0.5 * (lb.powi(-2) - la.powi(-2)));
        assert!((closed - p).abs() < 1e-6 * p, "p {p}: closed form {closed}");
    }
    // The closed form's asymptote mu ln(B/A) bounds the stable range.
    let asym = mu * (g.outer_radius_m() / g.inner_radius_m).ln();
    assert!(act.solve(asym * 1.01).is_err());
}

#[test]
fn hoop_fibers_reduce_to_constrained_extension() {
    // Inextensible hoop fibers pin b = B; the axial stretch then balances the end-cap force
    // against the wall alone: p pi a^2 = 2 pi int sigma_zz r dr. Solved here by bisection
    // on the energy derivative, independently of the model.
    let g = Geometry::paper_characterisation();
    let mut params = ActuatorParams::with_kevlar(g, &[0.0]);
    params.fibers[0].modulus_pa *= 1e4;
    let act = Actuator::new(params, Numerics::default()).unwrap();
    let (ra, rb, mu) = (g.inner_radius_m, g.outer_radius_m(), 240e3);
    let dpi = |lam: f64, p: f64| {
        // d/dlam of [2 pi int W R dR - p pi a^2 lam] with b = B, numerically.
        let pi_of = |l: f64| {
            let n = 2000;
            let h = (rb - ra) / n as f64;
            let mut u = 0.0;
            for i in 0..=n {
                let big_r = ra + h * i as f64;
                let r2 = rb * rb - (rb * rb - big_r * big_r) / l;
                let i1 = big_r * big_r / (l * l * r2) + r2 / (big_r * big_r) + l * l;
                let w = if i == 0 || i == n {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                u += w * h / 3.0 * mu / 2.0 * (i1 - 3.0) * big_r;
            }
            let a2 = rb * rb - (rb * rb - ra * ra) / l;
            2.0 * PI * u - p * PI * a2 * l
        };
        (pi_of(lam + 1e-6) - pi_of(lam - 1e-6)) / 2e-6
    };
    for p in [10e3, 40e3, 62e3] {
        let (mut lo, mut hi) = (1.0, 2.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if dpi(mid, p) < 0.0 {
                lo = mid
            } else {
                hi = mid
            }
        }
        let r = act.solve(p).unwrap();
        assert!((r.radial_stretch - 1.0).abs() < 1e-5);
        assert!(
            (r.axial_stretch - lo).abs() < 1e-5,
            "p {p}: model {} vs {lo}",
            r.axial_stretch
        );
    }
}

#[test]
fn contact_pressure_balances_the_radial_equation() {
    // In contact, the tube's pressure p_c adds to the fiber squeeze at r = b.
    let g = Geometry::worm_section(20e-3);
    let mut params = ActuatorParams::with_kevlar(g, &[70.0, -70.0]);
    params.tube = Some(Tube {
        inner_radius_m: 6.5e-3,
    });
    let act = Actuator::new(params.clone(), Numerics::default()).unwrap();
    let r = act.solve(120e3).unwrap();
    assert!(r.state.in_contact() && r.contact_pressure_pa > 0.0);
    assert!((r.outer_diameter_m - 13e-3).abs() < 1e-12);
    let free = ActuatorParams {
        tube: None,
        ..params.clone()
    };
    let e = residuals(&free, &r);
    // sigma_rr(b) = -N_tt/b - p_c: the free-surface residual equals -p_c / p.
    assert!(
        (e.radial + r.contact_pressure_pa / r.pressure_pa).abs() < 1e-6,
        "{} vs {}",
        e.radial,
        r.contact_pressure_pa / r.pressure_pa
    );
    assert!(e.axial.abs() < 1e-6 && e.torque.abs() < 1e-6);
}
