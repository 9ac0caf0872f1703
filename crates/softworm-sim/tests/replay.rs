//! A run's recorded steps, fed back through a controller built from the recorded setup,
//! give the same commands bit for bit; a changed input is found at the step it changed.

use softworm_control::GaitMode;
use softworm_control::replay::{Replayer, Step};
use softworm_sim::{Scenario, run_logged};

fn logged(sc: &Scenario) -> (softworm_sim::Outcome, Vec<Step>) {
    let mut steps = Vec::new();
    let out = run_logged(sc, &mut |_, _| {}, &mut |s| steps.push(s.clone())).unwrap();
    (out, steps)
}

#[test]
fn both_gaits_replay_bit_for_bit_and_a_changed_input_is_found_where_it_changed() {
    let mut timed = Scenario::paper_worm();
    for s in &mut timed.segments {
        s.max_rate_pa_per_s = 2_000e3;
    }
    timed.gait.mode = GaitMode::Timed;
    for (name, sc) in [("sequential", Scenario::paper_worm()), ("timed", timed)] {
        let (out, steps) = logged(&sc);
        assert!(out.report.peg_inserted, "{name}: {:?}", out.report.faults);
        let mut r = Replayer::new();
        for s in &steps {
            r.feed(s);
        }
        assert!(
            r.controller().is_some_and(|c| c.inserted()),
            "{name}: the replay inserted too"
        );
        let rep = r.finish();
        println!(
            "{name}: {} steps, {} differing",
            rep.steps, rep.differing_steps
        );
        assert_eq!((rep.steps, rep.skipped), (steps.len() as u64, 0));
        // The run's first step builds the controller from the setup it reports.
        assert_eq!(
            steps[0].events[0],
            softworm_control::replay::Event::Build(out.setup.clone())
        );
        assert!(rep.identical(), "{name}: {:?}", rep.differences);

        // The extender's gauge silent from the middle of the run on: a dropout, so the
        // commands part there or later (the dropout's timeout), never before.
        let mut changed = steps.clone();
        let at = changed.len() / 2
            + changed[changed.len() / 2..]
                .iter()
                .position(|s| s.sample.is_some())
                .unwrap();
        for s in changed[at..].iter_mut().filter_map(|s| s.sample.as_mut()) {
            s.pressure_pa[1] = None;
        }
        let mut r = Replayer::new();
        for s in &changed {
            r.feed(s);
        }
        let rep = r.finish();
        assert!(
            !rep.identical(),
            "{name}: a changed reading changed nothing"
        );
        assert!(
            rep.differences[0].step >= at as u64,
            "{:?}",
            rep.differences[0]
        );
        assert!(rep.differences.len() <= softworm_control::replay::MAX_LISTED);
        // Stretches: each from its first to its last differing step, one channel's never
        // overlapping.
        for (i, d) in rep.differences.iter().enumerate() {
            assert!(d.last_step >= d.step && d.last_time_s >= d.time_s, "{d:?}");
            for e in &rep.differences[i + 1..] {
                assert!(
                    e.channel != d.channel || e.step > d.last_step,
                    "{d:?} {e:?}"
                );
            }
        }
    }
}
