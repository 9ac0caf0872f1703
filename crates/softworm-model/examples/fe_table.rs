//! FE table check (scratch).
use softworm_model::*;
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(32);
    let g = Geometry::worm_section(25e-3);
    let base = ActuatorParams::with_kevlar(g, &[70.0, -70.0]).with_ends(Ends::Plugged);
    let num = Numerics {
        segment_elements: n,
        ..Numerics::default()
    };
    let free = Actuator::new(base.clone(), num).unwrap();
    let mut tp = base.clone();
    tp.tube = Some(Tube {
        inner_radius_m: 6.5e-3,
    });
    let tube = Actuator::new(tp, num).unwrap();
    for p in [90e3, 100e3, 110e3, 120e3] {
        let t0 = std::time::Instant::now();
        let f = free.solve(p);
        let t = tube.solve(p);
        let dt = t0.elapsed();
        match (f, t) {
            (Ok(f), Ok(t)) => println!(
                "{:.0} kPa: free OD {:.3} mm | N {:.3} N, lc {:.2} mm, pc {:.2} kPa, lam {:.4} | {:?}",
                p / 1e3,
                f.outer_diameter_m * 1e3,
                t.contact_normal_force_n,
                t.contact_length_m * 1e3,
                t.contact_pressure_pa / 1e3,
                t.axial_stretch,
                dt
            ),
            (a, b) => println!("{p}: {:?} {:?}", a.err(), b.err()),
        }
    }
    let w = tube.solve(97e3).unwrap();
    let t0 = std::time::Instant::now();
    for _ in 0..100 {
        let _ = tube.solve_from(&w.state, 98e3).unwrap();
    }
    println!("warm in contact {:?}", t0.elapsed() / 100);
    let w = free.solve(60e3).unwrap();
    let t0 = std::time::Instant::now();
    for _ in 0..100 {
        let _ = free.solve_from(&w.state, 61e3).unwrap();
    }
    println!("warm free {:?}", t0.elapsed() / 100);
    let c = Characteristic::new(tube.clone(), 150e3).unwrap();
    println!("onset {:?}", c.contact_onset_pa());
    let r = free.solve(100e3).unwrap();
    for pt in free.profile(&r).iter().take(n / 2 + 1) {
        println!(
            "  Z {:.2} z {:.2} OD {:.3}",
            pt.reference_z_m * 1e3,
            pt.z_m * 1e3,
            pt.outer_diameter_m * 1e3
        );
    }
    let r = tube.solve(110e3).unwrap();
    for pt in tube.profile(&r).iter() {
        if pt.contact_pressure_pa > 0.0 {
            println!(
                "  Z {:.2} pc {:.3} kPa",
                pt.reference_z_m * 1e3,
                pt.contact_pressure_pa / 1e3
            );
        }
    }
}
#[allow(dead_code)]
fn timing() {}
