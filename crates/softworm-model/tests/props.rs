//! Property tests: no valid input makes the model panic, and every answer is either a
//! finite stable equilibrium or a typed error.

use proptest::prelude::*;
use softworm_model::{
    Actuator, ActuatorParams, Characteristic, Elastomer, FiberFamily, Geometry, Numerics, Target,
    Tube,
};

fn valid_params() -> impl Strategy<Value = ActuatorParams> {
    (
        (0.5e-3..20e-3f64, 0.2e-3..10e-3f64, 5e-3..500e-3f64),
        10e3..5e6f64,
        prop::collection::vec(
            (
                -90.0..=90.0f64,
                1e6..1e11f64,
                0.02e-3..0.5e-3f64,
                10.0..2000.0f64,
            ),
            1..=2,
        ),
        prop::option::of(1.0..3.0f64),
    )
        .prop_map(|((a, w, l), mu, fibers, tube)| {
            let geometry = Geometry {
                inner_radius_m: a,
                wall_m: w,
                length_m: l,
            };
            ActuatorParams {
                geometry,
                elastomer: Elastomer::neo_hookean(mu),
                fibers: fibers
                    .into_iter()
                    .map(|(ang, e, d, rho)| FiberFamily {
                        angle_rad: ang.to_radians(),
                        modulus_pa: e,
                        diameter_m: d,
                        density_per_m: rho,
                        slack_strain: 0.0,
                    })
                    .collect(),
                tube: tube.map(|k| Tube {
                    inner_radius_m: k * geometry.outer_radius_m(),
                }),
                contact_length_fraction: 2.0 / 3.0,
                ends: softworm_model::Ends::Uniform,
                effects: softworm_model::Effects::default(),
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn any_valid_actuator_solves_or_reports(params in valid_params(), p_rel in 0.0..3.0f64) {
        let mu = 1.0 * params.elastomer_shear();
        let act = Actuator::new(params, Numerics::default()).unwrap();
        match act.solve(p_rel * mu) {
            Ok(r) => {
                prop_assert!(r.stability_margin > 0.0);
                prop_assert!(r.axial_stretch.is_finite() && r.radial_stretch.is_finite() && r.twist_rad_per_m.is_finite());
                prop_assert!(r.radial_stretch <= Numerics::default().max_radial_stretch);
                prop_assert!(r.contact_pressure_pa >= 0.0);
                prop_assert!(r.cavity_volume_m3 > 0.0);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn any_inverse_request_returns(params in valid_params(), t in -10.0..10.0f64, kind in 0..6usize) {
        let mu = params.elastomer_shear();
        let act = Actuator::new(params, Numerics::default()).unwrap();
        if let Ok(c) = Characteristic::new(act, mu) {
            let target = match kind {
                0 => Target::AxialStretch(1.0 + 0.1 * t),
                1 => Target::RadialStretch(1.0 + 0.1 * t),
                2 => Target::OuterDiameterM(t.abs() * 1e-3),
                3 => Target::TwistRadPerM(t),
                4 => Target::TwistAngleRad(0.1 * t),
                _ => Target::AnchoringForceN { force_n: t.abs(), friction_coefficient: 0.5 },
            };
            if let Ok(r) = c.inverse(target, mu) {
                prop_assert!(r.pressure_pa >= 0.0 && r.pressure_pa <= mu * (1.0 + 1e-12));
            }
        }
    }

    #[test]
    fn invalid_numbers_are_rejected_not_panicked(
        params in valid_params(),
        which in 0..6usize,
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-1.0), Just(0.0), Just(-1e-9)],
    ) {
        let mut p = params;
        match which {
            0 => p.geometry.inner_radius_m = bad,
            1 => p.geometry.wall_m = bad,
            2 => p.geometry.length_m = bad,
            3 => p.fibers[0].modulus_pa = bad,
            4 => p.fibers[0].angle_rad = if bad.is_finite() { 2.0 } else { bad },
            _ => p.elastomer = Elastomer::neo_hookean(bad),
        }
        prop_assert!(Actuator::new(p, Numerics::default()).is_err());
    }
}

trait Shear {
    fn elastomer_shear(&self) -> f64;
}
impl Shear for ActuatorParams {
    fn elastomer_shear(&self) -> f64 {
        use softworm_model::StrainEnergy;
        self.elastomer.initial_shear_modulus_pa()
    }
}
