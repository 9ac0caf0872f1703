//! A pneumatic lag in the plant, believed or not by the controller: the nominal gait moves
//! on before the lagging extender has extended and misses; the gait that believes the lag
//! leads the extender's set-point (within its limit), waits for the believed actuator
//! pressure, and crawls with the planned stroke, no slip and a bounded cost in time.

use softworm_sim::{Scenario, run};

fn with_lag(believed_s: f64) -> Scenario {
    let mut sc = Scenario::paper_worm();
    let e = softworm_config::segment_index(&sc, "extender").expect("the worm has an extender");
    sc.plant.segments[e].actuator.effects.lag_time_s = 0.6;
    sc.segments[e].actuator.effects.lag_time_s = believed_s;
    sc
}

#[test]
fn a_believed_lag_is_led_and_waited_for() {
    let nominal = run(&with_lag(0.0), &mut |_, _| {}).expect("runs").report;
    assert!(
        !nominal.peg_inserted,
        "the nominal gait should miss: {nominal:?}"
    );
    assert!(
        nominal.mm_per_cycle < 4.0,
        "stroke {} mm",
        nominal.mm_per_cycle
    );

    let believed = run(&with_lag(0.6), &mut |_, _| {}).expect("runs").report;
    assert!(believed.peg_inserted, "{believed:?}");
    assert!(
        (believed.mm_per_cycle - 6.0).abs() < 0.2,
        "stroke {} mm, planned 6",
        believed.mm_per_cycle
    );
    assert_eq!(believed.slips, [0; 4], "slips {:?}", believed.slips);
    // The lead: above the 60 kPa target, never above the extender's 120 kPa limit.
    let e = 1;
    assert!(
        believed.max_commanded_pa[e] > 80e3 && believed.max_commanded_pa[e] <= believed.limit_pa[e],
        "extender commanded at most {} Pa (limit {})",
        believed.max_commanded_pa[e],
        believed.limit_pa[e]
    );
    // Venting through a 0.6 s lag cannot be led; the run costs less than 2.5 times the
    // default's 144 s (simulated time).
    let default = run(&Scenario::paper_worm(), &mut |_, _| {})
        .expect("runs")
        .report;
    assert!(
        believed.sim_time_s < 2.5 * default.sim_time_s,
        "{} s against {} s without a lag",
        believed.sim_time_s,
        default.sim_time_s
    );
}
