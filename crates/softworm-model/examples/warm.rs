//! scratch timing
use softworm_model::*;
fn main() {
    let n: usize = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(24);
    let k: usize = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(1000);
    let g = Geometry::worm_section(25e-3);
    let mut tp = ActuatorParams::with_kevlar(g, &[70.0, -70.0]).with_ends(Ends::Plugged);
    tp.tube = Some(Tube { inner_radius_m: 6.5e-3 });
    let tube = Actuator::new(tp, Numerics { segment_elements: n, ..Numerics::default() }).unwrap();
    let w = tube.solve(97e3).unwrap();
    let mut s = 0.0;
    for _ in 0..k { s += tube.solve_from(&w.state, 98e3).unwrap().contact_normal_force_n; }
    println!("{s}");
}
