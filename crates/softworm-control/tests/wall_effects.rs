//! The gait with calibrated wall effects (leak, relaxation, modulus drift) against a scripted
//! rig whose walls have them: each test runs the nominal controller (told nothing) and the
//! one that believes the effect on the same rig, and checks that the nominal one misses what
//! the plan wants of the wall and the effect-aware one hits it.
//!
//! The rig's pressures follow the set-points with a 40 ms lag; its walls use the model's own
//! leak and wall stages ([`LeakState`], [`WallState`]), as the simulated plant does: a leak's
//! deficit grows while the set-point is unchanged (a new one refills), a relaxing wall feels
//! `p + g/(1-g) q`, a drifting one has its modulus `1 + r t` times the declared.

mod common;

use common::segments;
use softworm_control::gait::{RELAX_VENT_FLOOR_PA, WALL_SETTLED_PA};
use softworm_control::{Controller, GaitConfig, Mode, Request, Role, SegmentSpec, Stage};
use softworm_hal::{Command, MAX_CHANNELS, Sample};
use softworm_model::{Effects, LeakState, WallState};

struct WallRig {
    p: [f64; 4],
    t: f64,
    seq: u32,
    effects: [Effects; 4],
    leak: [LeakState; 4],
    wall: [WallState; 4],
    last: Option<Command>,
    /// What each wall feels (Pa) and its modulus factor.
    wall_pa: [f64; 4],
    modulus: [f64; 4],
}

impl WallRig {
    fn new(t0_s: f64, role: Role, e: Effects) -> Self {
        let mut effects = [Effects::default(); 4];
        effects[role.index()] = e;
        Self {
            p: [0.0; 4],
            t: t0_s,
            seq: 0,
            effects,
            leak: [LeakState::default(); 4],
            wall: [WallState::default(); 4],
            last: None,
            wall_pa: [0.0; 4],
            modulus: [1.0; 4],
        }
    }

    fn advance(&mut self, cmd: &Command, dt: f64) {
        for ch in 0..4 {
            let target = if cmd.vented(ch) {
                0.0
            } else {
                cmd.setpoint_pa[ch]
            };
            self.p[ch] += (target - self.p[ch]) * (dt / 0.04).min(1.0);
            let new_command = self.last.is_some_and(|l| {
                (l.setpoint_pa[ch] - cmd.setpoint_pa[ch]).abs() > 1.0
                    || l.vented(ch) != cmd.vented(ch)
            });
            let e = &self.effects[ch];
            let p_wall = self.leak[ch].step(e, dt, new_command, self.p[ch]);
            let load = self.wall[ch].step(e, dt, self.t + dt, p_wall);
            self.wall_pa[ch] = load.pressure_pa;
            self.modulus[ch] = load.modulus_scale;
        }
        self.last = Some(*cmd);
        self.t += dt;
    }

    fn sample(&mut self) -> Sample {
        self.seq += 1;
        let mut pressure_pa = [None; MAX_CHANNELS];
        for (ch, p) in self.p.iter().enumerate() {
            // A little deterministic noise, so no reading repeats bit for bit.
            let n = 50.0 * (((self.seq as usize * 7919 + ch * 104_729) % 13) as f64 - 6.0);
            pressure_pa[ch] = Some(((p + n) / 10.0).round() * 10.0);
        }
        Sample {
            time_s: self.t,
            seq: self.seq,
            pressure_pa,
            supply_pa: Some(200e3),
            tip_contact: false,
            travel_m: None,
        }
    }
}

/// The segments in the 6.5 mm tube, `role` believed to have `believed`.
fn believing(role: Role, believed: Effects) -> Vec<SegmentSpec> {
    let mut segs = segments(6.5e-3);
    for s in &mut segs {
        if s.role == role {
            s.actuator.effects = believed;
        }
    }
    segs
}

/// Runs a controller on the rig for `seconds` from `t0_s`, calling `each` after every
/// millisecond with the controller, the rig and the stage.
fn run(
    segs: &[SegmentSpec],
    rig: &mut WallRig,
    seconds: f64,
    mut each: impl FnMut(&Controller, &WallRig),
) -> Controller {
    let mut ctl = Controller::new(segs, GaitConfig::default());
    ctl.request(Request::Start, rig.t);
    for _ in 0..(seconds / 1e-3) as usize {
        let s = rig.sample();
        let cmd = ctl.step(rig.t, Some(&s));
        rig.advance(&cmd, 1e-3);
        each(&ctl, rig);
    }
    ctl
}

/// A rear anchor leaking 30 %/s: the nominal gait's anchor loses a fifth of its grip while
/// it holds (the gauge never sees it: the regulator holds the manifold); the gait that
/// believes the leak tops it up and keeps the wall within `LEAK_TOPUP_PA` of the plan.
#[test]
fn a_believed_leak_is_topped_up_so_the_anchor_keeps_its_grip() {
    let leak = Effects {
        leak_rate_per_s: 0.3,
        ..Effects::default()
    };
    let r = Role::RearAnchor.index();
    let lowest = |segs: &[SegmentSpec]| {
        let mut rig = WallRig::new(0.0, Role::RearAnchor, leak);
        let mut low = f64::INFINITY;
        let mut planned = 0.0;
        let ctl = run(segs, &mut rig, 12.0, |ctl, rig| {
            planned = ctl.plan().unwrap().rear_anchor_pa;
            // While the rear anchor holds the worm (the front is off or filling).
            if matches!(ctl.stage(), Stage::Crawl(1..=3)) {
                low = low.min(rig.wall_pa[r]);
            }
        });
        assert_eq!(ctl.mode(), Mode::Running, "{:?}", ctl.status().fault);
        assert!(ctl.cycles() >= 2, "{} cycles", ctl.cycles());
        (low, planned)
    };
    let (nominal, planned) = lowest(&segments(6.5e-3));
    let (aware, planned_aware) = lowest(&believing(Role::RearAnchor, leak));
    assert_eq!(planned, planned_aware);
    assert!(
        nominal < 0.9 * planned,
        "nominal: lowest wall {nominal:.0} Pa of {planned:.0}"
    );
    assert!(
        aware >= planned - 100.0,
        "believed: lowest wall {aware:.0} Pa of {planned:.0}"
    );
}

/// An extender relaxing by 25 % in 1 s: the nominal gait's stroke creeps on after the
/// extension (while the front anchor grips) and the vented extender is still stretched
/// when the next cycle's rear anchor grips; the gait that believes the relaxation aims the
/// wall at the planned load (the set-point sinks as it relaxes) and retracts only once the
/// relaxed load has recovered (to what its vent's floor leaves).
#[test]
fn a_believed_relaxation_keeps_the_stroke_and_waits_for_the_wall_to_recover() {
    let relax = Effects {
        relaxation_fraction: 0.25,
        relaxation_time_s: 1.0,
        ..Effects::default()
    };
    let e = Role::Extender.index();
    // Over the front-anchor phases the largest gap of the wall from the planned extension,
    // and the wall's load left when the retract ends.
    let measure = |segs: &[SegmentSpec]| {
        let mut rig = WallRig::new(0.0, Role::Extender, relax);
        let (mut gap, mut left, mut prev) = (0.0f64, 0.0f64, Stage::Crawl(0));
        let mut planned = 0.0;
        let ctl = run(segs, &mut rig, 30.0, |ctl, rig| {
            planned = ctl.plan().unwrap().extend_pa;
            if matches!(ctl.stage(), Stage::Crawl(3 | 4)) {
                gap = gap.max((rig.wall_pa[e] - planned).abs());
            }
            if prev == Stage::Crawl(5) && ctl.stage() == Stage::Crawl(0) {
                // The relaxed part: what the wall feels beyond the gas.
                left = left.max(rig.wall_pa[e] - rig.p[e].max(0.0));
            }
            prev = ctl.stage();
        });
        assert_eq!(ctl.mode(), Mode::Running, "{:?}", ctl.status().fault);
        assert!(ctl.cycles() >= 2, "{} cycles", ctl.cycles());
        (gap, left, planned)
    };
    let (gap_n, left_n, planned) = measure(&segments(6.5e-3));
    let (gap_a, left_a, _) = measure(&believing(Role::Extender, relax));
    // The believing vent holds RELAX_VENT_FLOOR_PA until the relaxed load is within
    // WALL_SETTLED_PA of the floor's own share, g/(1-g) of it.
    let floor_share_pa = 0.25 / 0.75 * RELAX_VENT_FLOOR_PA;
    assert!(
        gap_n > 0.1 * planned && left_n > 2.0 * (floor_share_pa + WALL_SETTLED_PA),
        "nominal: wall {gap_n:.0} Pa off the plan's {planned:.0}, {left_n:.0} Pa relaxed left"
    );
    assert!(
        gap_a < 1.5e3 && left_a < floor_share_pa + WALL_SETTLED_PA + 200.0,
        "believed: wall {gap_a:.0} Pa off the plan's {planned:.0}, {left_a:.0} Pa relaxed left"
    );
}

/// The extender and the rear anchor stiffening by 0.4 %/s, 100 s into the run (40 % stiffer):
/// the nominal gait's planned pressures give a short stroke and a weak grip; the gait that
/// believes the drift recomputes both at the current time.
#[test]
fn a_believed_modulus_drift_retargets_stroke_and_grip_at_the_current_time() {
    let drift = Effects {
        modulus_drift_per_s: 0.004,
        ..Effects::default()
    };
    for role in [Role::Extender, Role::RearAnchor] {
        let i = role.index();
        // The planned model's shape at the wall's load over its modulus factor: the rig's
        // drifted shape (the modulus as a gain on the load).
        let measure = |segs: &[SegmentSpec]| {
            let mut rig = WallRig::new(100.0, role, drift);
            let mut got: Vec<(f64, f64)> = Vec::new();
            let mut prev = Stage::Crawl(0);
            let ctl = run(segs, &mut rig, 10.0, |ctl, rig| {
                let plan = ctl.plan().unwrap();
                let end = match role {
                    Role::Extender => prev == Stage::Crawl(3) && ctl.stage() == Stage::Crawl(4),
                    _ => prev == Stage::Crawl(2) && ctl.stage() == Stage::Crawl(3),
                };
                if end {
                    let m = rig.modulus[i];
                    let now = ctl.predict(role, rig.wall_pa[i] / m).unwrap();
                    let want = match role {
                        Role::Extender => ctl.predict(role, plan.extend_pa).unwrap(),
                        _ => ctl.predict(role, plan.rear_anchor_pa).unwrap(),
                    };
                    got.push(match role {
                        Role::Extender => (now.axial_stretch - 1.0, want.axial_stretch - 1.0),
                        // The contact force scales with the modulus at a scaled load.
                        _ => (m * now.contact_normal_force_n, want.contact_normal_force_n),
                    });
                }
                prev = ctl.stage();
            });
            assert_eq!(ctl.mode(), Mode::Running, "{:?}", ctl.status().fault);
            assert!(!got.is_empty());
            got
        };
        for (now, want) in measure(&segments(6.5e-3)) {
            assert!(now < 0.85 * want, "{role:?} nominal: {now:.4} of {want:.4}");
        }
        for (now, want) in measure(&believing(role, drift)) {
            assert!(
                (now / want - 1.0).abs() < 0.02,
                "{role:?} believed: {now:.4} of {want:.4}"
            );
        }
    }
}
