//! The plant-limited speed ([`plant_limit`]) is a bound the gait cannot beat: the sequential
//! gait, its fixed timing constants pushed far past the defaults (set-point rate 10x to 50x,
//! settle dwell down to 10 ms), crawls the tube slower than the limit of its own stroke.
//! A search over the timings a gait may choose, on the simulator itself.

use softworm_sim::{Scenario, plant_limit, run};

#[test]
fn no_timing_of_the_sequential_gait_beats_the_plant_limit() {
    let mut best = 0.0f64;
    for (rate_kpa_s, dwell_s, stroke_mm) in [
        (2_000.0, 0.05, 6.0),
        (10_000.0, 0.01, 6.0),
        (10_000.0, 0.01, 8.0),
        (2_000.0, 0.02, 4.0),
    ] {
        let mut sc = Scenario::paper_worm();
        for s in &mut sc.segments {
            s.max_rate_pa_per_s = rate_kpa_s * 1e3;
        }
        sc.gait.settle_dwell_s = dwell_s;
        sc.gait.stroke_m = stroke_mm * 1e-3;
        // Long enough to cross the straight run and the bend at these speeds.
        sc.max_sim_time_s = 120.0;
        let limit = plant_limit(&sc).unwrap();
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        let speed = r.mean_speed_mm_s;
        println!(
            "rate {rate_kpa_s} kPa/s, dwell {dwell_s} s, stroke {stroke_mm} mm: {speed:.2} mm/s \
             ({} slips, faults {:?}); plant limit {:.2} mm/s",
            r.slips.iter().sum::<u32>(),
            r.fault_kinds,
            limit.speed_m_per_s * 1e3
        );
        assert!(
            speed < limit.speed_m_per_s * 1e3,
            "the gait crawled {speed:.2} mm/s, faster than the plant limit {:.2} mm/s",
            limit.speed_m_per_s * 1e3
        );
        best = best.max(speed / (limit.speed_m_per_s * 1e3));
    }
    println!(
        "best of the search: {:.0} % of the plant limit",
        best * 100.0
    );
}
