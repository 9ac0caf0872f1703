use softworm_model::*;
fn main() {
    let g = Geometry { inner_radius_m: 3e-3, wall_m: 1e-3, length_m: 20e-3 };
    let a = Actuator::new(ActuatorParams::with_kevlar(g, &[70.0, -70.0]), Numerics::default()).unwrap();
    let r = a.solve(100e3).unwrap();
    println!("anchor OD {:.4} mm lam {:.4}", r.outer_diameter_m*1e3, r.axial_stretch);
    let gp = Geometry::paper_characterisation();
    for al in (0..=90).step_by(10) {
        let a = Actuator::new(ActuatorParams::with_kevlar(gp, &[al as f64]), Numerics::default()).unwrap();
        let ps: Vec<f64> = (0..=9).map(|i| i as f64 * 62e3/9.0).collect();
        let t = std::time::Instant::now();
        let res = a.sweep(&ps);
        let dt = t.elapsed();
        let r = res.last().unwrap().as_ref().unwrap();
        println!("a={al} lam={:.4} b={:.4} s={:.3} margin={:.3e} t={:?}", r.axial_stretch, r.radial_stretch, r.twist_rad_per_m, r.stability_margin, dt);
    }
    for al in [80.0, 90.0] {
        let a = Actuator::new(ActuatorParams::with_kevlar(gp, &[al]), Numerics::default()).unwrap();
        println!("{al}: {:?}", a.solve(80e3).err());
    }
}
