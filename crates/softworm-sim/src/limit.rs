//! The plant-limited crawl: the fastest cycle the plant's own physics allows while every
//! anchor that must hold grips above its load times the safety factor.
//!
//! The cycle is the paper's (rear anchor on, front anchor off, extend, front anchor on, rear
//! anchor off, retract), each transition driven as fast as the plant can: a fill with the
//! set-point stepped to the segment's limit (the regulator wide open) until the cavity
//! reaches the pressure the phase needs, a release with the dump valve open until the
//! cavity is below the pressure where the phase is over. The extender is the exception:
//! its set-point is stepped to the stroke's pressure, and the fill ends within
//! [`LAG_SETTLED_PA`] of it. Driven at its limit it would overshoot the stroke, and the
//! overshoot would push with more force than the anchors are planned to hold. The rest
//! of the stroke, arriving while the front anchor is gripping, drags it. The timed gait
//! slips at every earlier end it was tried with (1.5, 3 and 6 kPa short: 47-94 slips per
//! run). The times are measured on the
//! plant itself (its regulator, dump valve, supply line, cavity volumes from the model,
//! contact with the tube), one transition at a time, from the state the cycle leaves it in.
//!
//! What each phase needs, from the model:
//! - an anchor on: the pressure at which its grip, with the friction coefficient divided
//!   by the safety factor, holds the extender's end-cap force at the stroke's pressure (the
//!   plan's bound on the push; the tether and the bend drag are below it on this route);
//! - an anchor off: the pressure below its contact onset (no normal force, no grip, no
//!   drag);
//! - extend: the pressure of the stroke, to within [`LAG_SETTLED_PA`]; retract: the
//!   pressure at which 2 % of the stroke is left.
//!
//! What may overlap without any grip falling below its load: an anchor that must go on
//! next may fill up to its contact onset while the phase before it runs (it touches
//! nothing until then): the front anchor while the extender extends, the rear anchor while
//! it retracts. Nothing else: the extender may not push while the front anchor still grips
//! (it would drag it), nor retract while the rear one grips.
//!
//! Pure: no files, no clock; the plant's simulated time is the only time.

use crate::error::SimError;
use softworm_config::Scenario;
use softworm_config::sim_rig::crawl_bench;
use softworm_control::gait::LAG_SETTLED_PA;
use softworm_control::{CrawlThresholds, Role};

/// The six transitions of one cycle, as the plant makes them (s).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CycleTimes {
    /// Rear anchor from vented to its hold pressure.
    pub rear_on_s: f64,
    /// ... of which the part up to its contact onset (may run during the retraction).
    pub rear_to_onset_s: f64,
    /// Front anchor from its hold pressure to below its contact onset.
    pub front_off_s: f64,
    /// Extender from vented to the stroke's pressure.
    pub extend_s: f64,
    /// Front anchor from vented to its hold pressure.
    pub front_on_s: f64,
    /// ... of which the part up to its contact onset (may run during the extension).
    pub front_to_onset_s: f64,
    /// Rear anchor from its hold pressure to below its contact onset.
    pub rear_off_s: f64,
    /// Extender from the stroke's pressure to 2 % of the stroke.
    pub retract_s: f64,
}

impl CycleTimes {
    /// The cycle with the overlaps the grip allows (s).
    pub fn cycle_s(&self) -> f64 {
        let rear_on = self.rear_on_s - self.rear_to_onset_s.min(self.retract_s);
        let front_on = self.front_on_s - self.front_to_onset_s.min(self.extend_s);
        rear_on + self.front_off_s + self.extend_s + front_on + self.rear_off_s + self.retract_s
    }

    /// The same six transitions one after the other, with no overlap (s).
    pub fn sequential_s(&self) -> f64 {
        self.rear_on_s
            + self.front_off_s
            + self.extend_s
            + self.front_on_s
            + self.rear_off_s
            + self.retract_s
    }
}

/// The plant-limited crawl of one scenario.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PlantLimit {
    /// Extender stroke per cycle (m).
    pub stroke_m: f64,
    /// Extender pressure of the stroke (Pa).
    pub extend_pa: f64,
    /// The load each anchor must hold: the extender's end-cap force at `extend_pa` (N).
    pub load_n: f64,
    /// Safety factor on the friction coefficient.
    pub safety_factor: f64,
    /// Rear and front anchor pressures at which they hold `load_n` (Pa).
    pub hold_pa: [f64; 2],
    /// Rear and front anchor contact onsets (Pa).
    pub onset_pa: [f64; 2],
    /// Extender pressure with 2 % of the stroke left (Pa).
    pub retracted_pa: f64,
    /// Supply pressure (Pa, gauge).
    pub supply_pa: f64,
    /// The transitions as the plant makes them.
    pub times: CycleTimes,
    /// Fastest cycle (s).
    pub cycle_s: f64,
    /// Plant-limited speed: the stroke over the fastest cycle (m/s).
    pub speed_m_per_s: f64,
    /// The same transitions without overlap (s), for comparison.
    pub sequential_cycle_s: f64,
}

/// Computes the plant-limited crawl of `sc`: its worm, tube, pneumatics, stroke and safety
/// factor (`sc.gait`). Errors when the gait cannot be planned or a transition does not
/// happen within 10 s.
pub fn plant_limit(sc: &Scenario) -> Result<PlantLimit, SimError> {
    let (p, th, mut b) = crawl_bench(sc)?;
    let spec = |r: Role| {
        sc.segments
            .iter()
            .find(|s| s.role == r)
            .expect("plan checked one per role")
    };
    let ch = |r: Role| spec(r).channel;
    let CrawlThresholds {
        load_n,
        hold_pa,
        onset_pa,
        retracted_pa,
        ..
    } = th;
    let (rear, extender, front) = (
        ch(Role::RearAnchor),
        ch(Role::Extender),
        ch(Role::FrontAnchor),
    );
    let limit = |r: Role| spec(r).max_pressure_pa;
    // The cycle in order, from the state the one before leaves: the first cycle's front
    // anchor is filled first, as the previous cycle's would be.
    b.fill(front, limit(Role::FrontAnchor), hold_pa[1], "front anchor")?;
    let rear_to_onset_s = b.fill(rear, limit(Role::RearAnchor), onset_pa[0], "rear anchor")?;
    let rear_on_s =
        rear_to_onset_s + b.fill(rear, limit(Role::RearAnchor), hold_pa[0], "rear anchor")?;
    let front_off_s = b.release(front, onset_pa[1], "front anchor")?;
    b.release(front, 0.02 * onset_pa[1], "front anchor")?;
    let extend_s = b.fill(
        extender,
        p.extend_pa,
        p.extend_pa - LAG_SETTLED_PA,
        "extender",
    )?;
    let front_to_onset_s = b.fill(front, limit(Role::FrontAnchor), onset_pa[1], "front anchor")?;
    let front_on_s =
        front_to_onset_s + b.fill(front, limit(Role::FrontAnchor), hold_pa[1], "front anchor")?;
    let rear_off_s = b.release(rear, onset_pa[0], "rear anchor")?;
    let retract_s = b.release(extender, retracted_pa, "extender")?;
    let times = CycleTimes {
        rear_on_s,
        rear_to_onset_s,
        front_off_s,
        extend_s,
        front_on_s,
        front_to_onset_s,
        rear_off_s,
        retract_s,
    };
    let cycle_s = times.cycle_s();
    Ok(PlantLimit {
        stroke_m: p.stroke_m,
        extend_pa: p.extend_pa,
        load_n,
        safety_factor: sc.gait.friction_safety_factor,
        hold_pa,
        onset_pa,
        retracted_pa,
        supply_pa: sc.plant.supply_pa,
        times,
        cycle_s,
        speed_m_per_s: p.stroke_m / cycle_s,
        sequential_cycle_s: times.sequential_s(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limit_of(edit: impl Fn(&mut Scenario)) -> PlantLimit {
        let mut sc = Scenario::paper_worm();
        edit(&mut sc);
        plant_limit(&sc).unwrap()
    }

    #[test]
    fn the_overlaps_only_shorten_the_cycle_and_never_below_the_unoverlappable_part() {
        let l = limit_of(|_| {});
        let t = l.times;
        assert!(l.cycle_s <= l.sequential_cycle_s);
        let floor = t.front_off_s + t.extend_s + t.rear_off_s + t.retract_s;
        assert!(l.cycle_s >= floor, "{} < {floor}", l.cycle_s);
        assert!(t.rear_to_onset_s < t.rear_on_s && t.front_to_onset_s < t.front_on_s);
        // The anchors hold the crawl's push below the plan's pressure (which holds the
        // insertion's larger push too).
        assert!(l.hold_pa[0] > l.onset_pa[0] && l.hold_pa[0] < 150e3);
    }

    #[test]
    fn the_limit_moves_the_way_the_physics_says() {
        let base = limit_of(|_| {});
        let safer = limit_of(|sc| sc.gait.friction_safety_factor = 2.5);
        assert!(safer.hold_pa[0] > base.hold_pa[0]);
        assert!(safer.cycle_s > base.cycle_s);
        let weak = limit_of(|sc| sc.plant.supply_pa = 150e3);
        assert!(
            weak.cycle_s > base.cycle_s,
            "{} vs {}",
            weak.cycle_s,
            base.cycle_s
        );
        let long = limit_of(|sc| {
            for s in &mut sc.plant.segments {
                s.line.volume_m3 *= 3.0;
                s.line.conductance_m3_per_s_pa /= 3.0;
            }
        });
        assert!(long.cycle_s > base.cycle_s);
    }
}
