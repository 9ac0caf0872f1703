//! Test support shared by the controller's tests and benches: the paper's worm as the
//! controller is told it.

use softworm_control::{Role, SegmentSpec};
use softworm_model::{ActuatorParams, Geometry, Tube};

/// The four segments (OD 8 mm, wall 1 mm) in a tube of the given inner radius, with the
/// default limits.
pub fn segments(tube_radius_m: f64) -> Vec<SegmentSpec> {
    let g = Geometry::worm_section;
    let mk = |name: &str, role, ch, l, angles: &[f64], max_kpa: f64| {
        let mut a = ActuatorParams::with_kevlar(g(l), angles);
        a.tube = Some(Tube {
            inner_radius_m: tube_radius_m,
        });
        SegmentSpec {
            name: name.into(),
            role,
            channel: ch,
            actuator: a,
            max_pressure_pa: max_kpa * 1e3,
            max_rate_pa_per_s: 200e3,
        }
    };
    vec![
        mk(
            "rear anchor",
            Role::RearAnchor,
            0,
            25e-3,
            &[70.0, -70.0],
            150.0,
        ),
        mk("extender", Role::Extender, 1, 40e-3, &[7.0, -7.0], 120.0),
        mk(
            "front anchor",
            Role::FrontAnchor,
            2,
            25e-3,
            &[70.0, -70.0],
            150.0,
        ),
        mk("twister", Role::Twister, 3, 30e-3, &[10.0], 100.0),
    ]
}
