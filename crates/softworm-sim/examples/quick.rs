//! Runs the default scenario and prints the report (development aid).
fn main() {
    let mut sc = softworm_sim::Scenario::paper_worm();
    if let Some(s) = std::env::args().nth(1) {
        sc.plant.seed = s.parse().unwrap();
    }
    let t = std::time::Instant::now();
    let out = softworm_sim::run(&sc, &mut |_, _| {}).unwrap();
    println!("{:#?}\nwall {:?}", out.report, t.elapsed());
    for r in out.trace.iter().step_by(50).take(400) {
        println!(
            "{:7.2} rear {:6.1} tip {:6.1} st {:2} p {:?} c {}",
            r.time_s,
            r.rear_m * 1e3,
            r.tip_m * 1e3,
            r.stage,
            r.cavity_pa.map(|p| (p / 1e2).round() / 10.0),
            r.tip_contact
        );
    }
}
