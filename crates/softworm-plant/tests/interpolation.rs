//! The Hermite interpolation of the segment characteristics against the exact model, and
//! the stability-limit clamp.

mod common;

use common::*;
use softworm_model::{ActuatorParams, Geometry};
use softworm_plant::{PlantConfig, ShapeTable};

/// Documented bounds (see the crate documentation).
const VOLUME_REL: f64 = 1e-4;
const LENGTH_REL: f64 = 1e-4;
const COMPLIANCE_REL: f64 = 2e-3;
const DIAMETER_M: f64 = 1e-6;
const TWIST_RAD: f64 = 2e-4;
const FORCE_N: f64 = 1e-3;

/// Pressures to check: the midpoints and quarter points of every table interval (where
/// a cubic interpolant errs most) and a dense sweep around every contact onset.
fn probe_pressures(t: &ShapeTable, spacing: f64) -> Vec<f64> {
    let mut ps = Vec::new();
    let top = t.max_pressure_pa();
    let mut p = 0.0;
    while p < top {
        for f in [0.25, 0.5, 0.75] {
            ps.push(p + f * spacing);
        }
        p += spacing;
    }
    for onset in t.contact_onsets_pa() {
        for k in -200..=200 {
            ps.push(onset + k as f64 * 10.0);
        }
    }
    ps.retain(|&p| p > 0.0 && p <= top);
    ps
}

#[test]
fn hermite_interpolation_matches_the_exact_model() {
    let p = plant(PlantConfig::paper_worm());
    for i in 0..p.config().segments.len() {
        let c = p.characteristic(i);
        let t = p.shape_table(i);
        let table = c.table();
        let spacing = table[1].pressure_pa - table[0].pressure_pa;
        let force_scale = table.last().unwrap().contact_normal_force_n.max(1.0);
        let probes = probe_pressures(t, spacing);
        assert!(probes.len() > 150);
        for &pr in &probes {
            let r = c.solve(pr, None).unwrap();
            let s = t.shape(pr);
            let what = format!("segment {i} at {pr:.1} Pa");
            let rel = |a: f64, b: f64| ((a - b) / b).abs();
            assert!(
                rel(s.volume_m3, r.cavity_volume_m3) < VOLUME_REL,
                "volume, {what}"
            );
            assert!(rel(s.length_m, r.length_m) < LENGTH_REL, "length, {what}");
            let cr = r.d_dp.cavity_volume_m3;
            assert!(
                (s.compliance_m3_per_pa - cr).abs() < COMPLIANCE_REL * cr.max(1e-13),
                "compliance {} vs {cr}, {what}",
                s.compliance_m3_per_pa
            );
            assert!(
                (s.outer_diameter_m - r.outer_diameter_m).abs() < DIAMETER_M,
                "diameter, {what}"
            );
            assert!(
                (s.twist_angle_rad - r.twist_angle_rad).abs() < TWIST_RAD,
                "twist, {what}"
            );
            assert!(
                (s.contact_force_n - r.contact_normal_force_n).abs() < FORCE_N * force_scale,
                "contact force {} vs {}, {what}",
                s.contact_force_n,
                r.contact_normal_force_n
            );
            assert_eq!(
                s.contact_force_n > 0.0,
                r.contact_normal_force_n > 0.0,
                "contact state, {what}"
            );
        }
    }
}

#[test]
fn anchors_touch_the_tube_where_the_model_says() {
    let p = plant(PlantConfig::paper_worm());
    for i in [REAR, FRONT] {
        let onsets: Vec<f64> = p.shape_table(i).contact_onsets_pa().collect();
        assert_eq!(onsets.len(), 1);
        let on = onsets[0];
        assert!((75e3..85e3).contains(&on), "onset {on}");
        let c = p.characteristic(i);
        assert!(!c.solve(on * (1.0 - 1e-6), None).unwrap().state.in_contact());
        assert!(c.solve(on * (1.0 + 1e-6), None).unwrap().state.in_contact());
        // ~0.47 N/kPa above onset.
        let t = p.shape_table(i);
        let slope =
            (t.shape(on + 20e3).contact_force_n - t.shape(on + 10e3).contact_force_n) / 10.0;
        assert!((0.4..0.55).contains(&slope), "{slope} N/kPa");
    }
    // The extender and twister stay clear of the wall below the supply.
    for i in [EXTENDER, TWISTER] {
        assert!(p.shape_table(i).contact_onsets_pa().all(|on| on > 200e3));
    }
}

#[test]
fn shape_is_clamped_outside_the_table() {
    let p = plant(PlantConfig::paper_worm());
    let t = p.shape_table(EXTENDER);
    assert_eq!(t.shape(-5e3), t.shape(0.0));
    let top = t.max_pressure_pa();
    assert_eq!(t.shape(top * 2.0).length_m, t.shape(top).length_m);
    let rest = t.shape(0.0);
    assert!((rest.length_m - 40e-3).abs() < 1e-15);
    assert!((rest.volume_m3 - std::f64::consts::PI * 9e-6 * 40e-3).abs() < 1e-15);
}

#[test]
fn pressure_above_the_stability_limit_sets_over_limit_and_clamps_the_geometry() {
    // Nearly axial fibers in a wide tube: the segment balloons (run-away) at ~84 kPa.
    let mut cfg = PlantConfig::paper_worm();
    cfg.route.inner_radius_m = 0.05;
    cfg.segments[REAR].actuator =
        ActuatorParams::with_kevlar(Geometry::worm_section(25e-3), &[85.0, -85.0]);
    let mut p = plant(cfg);
    let limit = p
        .shape_table(REAR)
        .stability_limit_pa()
        .expect("a limit below the supply");
    assert!(limit < 150e3);
    hold(&mut p, &[(REAR, limit - 10e3)], 2.0);
    assert!(!p.truth().over_limit());
    hold(&mut p, &[(REAR, limit + 30e3)], 2.0);
    let t = p.truth();
    assert!(t.segments[REAR].cavity_pa > limit);
    assert!(t.over_limit() && t.segments[REAR].over_limit);
    let last = p.characteristic(REAR).actuator().solve(limit).unwrap();
    assert!((t.segments[REAR].outer_diameter_m - last.outer_diameter_m).abs() < 1e-9);
    assert!(t.segments[REAR].length_m.is_finite());
    // Latched.
    hold(&mut p, &[], 6.0);
    assert!(p.truth().segments[REAR].over_limit);
    assert!(p.truth().segments[REAR].cavity_pa < 1e3);
}
