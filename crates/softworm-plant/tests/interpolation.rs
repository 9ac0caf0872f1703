//! The Hermite interpolation of the segment characteristics against the exact model, and
//! the stability-limit clamp.

// Index loops over parallel fixed-size arrays (unknowns, gradient, band rows) read
// clearer than zipped iterators here.
#![allow(clippy::needless_range_loop)]

mod common;

use common::*;
use softworm_model::{ActuatorParams, Geometry};
use softworm_plant::{PlantConfig, ShapeTable};

/// Documented bounds (see the crate documentation), about twice the largest errors measured
/// on the default worm's plugged segments: larger than with uniform ends because the
/// resolved model's contact grows node by node (a kink of the path at each node that reaches
/// the tube, inside table intervals) and the twister balloons and touches the tube at
/// 240-260 kPa, above its 100 kPa limit but inside the table.
const VOLUME_REL: f64 = 5e-3;
const LENGTH_REL: f64 = 1e-3;
const COMPLIANCE_REL: f64 = 0.9;
const DIAMETER_M: f64 = 1e-5;
const TWIST_RAD: f64 = 0.05;
const FORCE_N: f64 = 0.06;
/// The same below the supply pressure (200 kPa), where the worm works: the anchors' kinks.
const COMPLIANCE_REL_WORKING: f64 = 0.35;
const VOLUME_REL_WORKING: f64 = 4e-4;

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
        // Largest error per quantity over the probes: [volume rel, length rel, compliance
        // rel, diameter m, twist rad, force / scale].
        let mut worst = [0.0f64; 6];
        let mut worst_working = [0.0f64; 2];
        for &pr in &probes {
            let r = c.solve(pr, None).unwrap();
            let s = t.shape(pr);
            let what = format!("segment {i} at {pr:.1} Pa");
            let rel = |a: f64, b: f64| ((a - b) / b).abs();
            let cr = r.d_dp.cavity_volume_m3;
            let errs = [
                rel(s.volume_m3, r.cavity_volume_m3),
                // The plant's length is `axial_stretch * L`, as the controller reads it (see
                // ShapeTable::shape).
                rel(
                    s.length_m,
                    r.axial_stretch * c.actuator().params().geometry.length_m,
                ),
                (s.compliance_m3_per_pa - cr).abs() / cr.max(1e-13),
                (s.outer_diameter_m - r.outer_diameter_m).abs(),
                (s.twist_angle_rad - r.twist_angle_rad).abs(),
                (s.contact_force_n - r.contact_normal_force_n).abs() / force_scale,
            ];
            for k in 0..6 {
                worst[k] = worst[k].max(errs[k]);
            }
            if pr <= 200e3 {
                worst_working[0] = worst_working[0].max(errs[0]);
                worst_working[1] = worst_working[1].max(errs[2]);
            }
            assert_eq!(
                s.contact_force_n > 0.0,
                r.contact_normal_force_n > 0.0,
                "contact state, {what}"
            );
        }
        println!("segment {i}: worst {worst:?}, below 200 kPa {worst_working:?}");
        let bounds = [
            VOLUME_REL,
            LENGTH_REL,
            COMPLIANCE_REL,
            DIAMETER_M,
            TWIST_RAD,
            FORCE_N,
        ];
        for k in 0..6 {
            assert!(
                worst[k] < bounds[k],
                "segment {i}: quantity {k} errs {}",
                worst[k]
            );
        }
        assert!(
            worst_working[0] < VOLUME_REL_WORKING,
            "segment {i}: {worst_working:?}"
        );
        assert!(
            worst_working[1] < COMPLIANCE_REL_WORKING,
            "segment {i}: {worst_working:?}"
        );
        for k in 0..6 {
            // Not vacuous: the interpolant is not the model itself.
            assert!(
                i == 1 || k == 4 || worst[k] > 0.0,
                "segment {i}: quantity {k}"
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
        // Resolved between the plugs (the uniform section said 80.4 kPa; the 3D FE 91.2).
        assert!((90e3..92e3).contains(&on), "onset {on}");
        let c = p.characteristic(i);
        assert!(!c.solve(on * (1.0 - 1e-6), None).unwrap().state.in_contact());
        assert!(c.solve(on * (1.0 + 1e-6), None).unwrap().state.in_contact());
        // ~0.3 N/kPa 10-20 kPa above onset (2.17 N at 100 kPa, 5.17 N at 110 kPa).
        let t = p.shape_table(i);
        let slope =
            (t.shape(on + 20e3).contact_force_n - t.shape(on + 10e3).contact_force_n) / 10.0;
        assert!((0.27..0.34).contains(&slope), "{slope} N/kPa");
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
