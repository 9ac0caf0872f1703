//! Gas flow: the ISO 6358 restriction and one channel's two-node network.

use crate::config::{SegmentConfig, ValveConfig};
use crate::shape::Shape;

pub use softworm_model::orifice::{
    DEAD_ZONE_PA, GAS_CONSTANT_J_PER_KG_K, ISO_REFERENCE_DENSITY_KG_PER_M3,
    ISO_REFERENCE_TEMPERATURE_K, LEAK_CRITICAL_RATIO, iso6358_mass_flow_kg_per_s,
};
use softworm_model::orifice::{Orifice, limit};

/// How the channel's valve is driven.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Valve {
    Regulator {
        orifice: Orifice,
        /// `1 / proportional band` (1/Pa).
        inv_band_pa: f64,
        /// Signed opening: > 0 toward supply, < 0 toward exhaust.
        opening: f64,
    },
    Pair {
        inlet_orifice: Orifice,
        exhaust_orifice: Orifice,
        deadband_pa: f64,
        inlet: bool,
        exhaust: bool,
    },
}

/// One channel: supply -> valve -> manifold -> line -> cavity (+ line volume), with the
/// dump valve on the manifold and an optional leak on the cavity.
#[derive(Clone, Debug)]
pub(crate) struct Channel {
    /// Manifold pressure (Pa, absolute).
    pub p_m: f64,
    /// Cavity pressure (Pa, absolute); with a hidden pneumatic lag, the pressure at the
    /// line's segment end, in front of the actuator's inlet restriction.
    pub p_c: f64,
    /// With a hidden pneumatic lag: the actuator's own pressure behind its inlet
    /// restriction (Pa, absolute); otherwise equal to `p_c` and unused.
    pub p_a: f64,
    /// The lag's time constant (s); 0 = no inlet restriction (the nominal channel).
    lag_time_s: f64,
    pub valve: Valve,
    pub stuck: bool,
    vent: Orifice,
    line: Orifice,
    /// Total leak conductance (m^3/(s Pa)) and its orifice.
    leak_c: f64,
    leak: Option<Orifice>,
    temperature_k: f64,
    /// `R T / V_m` (Pa/kg): the manifold's inverse capacity.
    inv_cap_m: f64,
    v_line: f64,
}

/// Inputs to one channel step that come from outside the channel.
pub(crate) struct StepInput {
    pub h: f64,
    /// `1 / (R T)` (kg/J).
    pub inv_rt: f64,
    pub atm: f64,
    /// Supply pressure (Pa, absolute).
    pub p_s: f64,
    /// Set-point (Pa, absolute); atmosphere when vented.
    pub target: f64,
    pub vented: bool,
}

impl Channel {
    pub fn new(cfg: &SegmentConfig, temperature_k: f64, atm: f64) -> Self {
        let rt = GAS_CONSTANT_J_PER_KG_K * temperature_k;
        let valve = match cfg.valve {
            ValveConfig::Regulator {
                conductance_m3_per_s_pa,
                critical_ratio,
                proportional_band_pa,
            } => Valve::Regulator {
                orifice: Orifice::new(conductance_m3_per_s_pa, critical_ratio, temperature_k),
                inv_band_pa: 1.0 / proportional_band_pa,
                opening: 0.0,
            },
            ValveConfig::ValvePair {
                inlet_conductance_m3_per_s_pa,
                exhaust_conductance_m3_per_s_pa,
                critical_ratio,
                deadband_pa,
            } => Valve::Pair {
                inlet_orifice: Orifice::new(
                    inlet_conductance_m3_per_s_pa,
                    critical_ratio,
                    temperature_k,
                ),
                exhaust_orifice: Orifice::new(
                    exhaust_conductance_m3_per_s_pa,
                    critical_ratio,
                    temperature_k,
                ),
                deadband_pa,
                inlet: false,
                exhaust: false,
            },
        };
        let lag_time_s = cfg.actuator.effects.lag_time_s;
        Self {
            p_m: atm,
            p_c: atm,
            p_a: atm,
            lag_time_s,
            valve,
            stuck: false,
            vent: Orifice::new(
                cfg.vent_conductance_m3_per_s_pa,
                cfg.valve.critical_ratio(),
                temperature_k,
            ),
            line: Orifice::new(
                cfg.line.conductance_m3_per_s_pa,
                cfg.line.critical_ratio,
                temperature_k,
            ),
            leak_c: 0.0,
            leak: None,
            temperature_k,
            inv_cap_m: rt / cfg.manifold_volume_m3,
            v_line: cfg.line.volume_m3,
        }
    }

    /// The pressure the segment's wall is under (Pa, absolute): the cavity's, or with a
    /// hidden pneumatic lag the actuator's behind its inlet restriction.
    #[inline]
    pub fn actuator_abs_pa(&self) -> f64 {
        if self.lag_time_s > 0.0 {
            self.p_a
        } else {
            self.p_c
        }
    }

    /// Adds a leak of conductance `c` from the cavity to atmosphere.
    pub fn add_leak(&mut self, c_m3_per_s_pa: f64) {
        self.leak_c += c_m3_per_s_pa;
        self.leak = Some(Orifice::new(
            self.leak_c,
            LEAK_CRITICAL_RATIO,
            self.temperature_k,
        ));
    }

    /// One explicit Euler step of length `inp.h` with the cavity geometry `shape` (at the
    /// current cavity pressure).
    #[inline]
    pub fn step(&mut self, inp: &StepInput, shape: &Shape) {
        let (h, atm, p_s, target) = (inp.h, inp.atm, inp.p_s, inp.target);
        let p_m = self.p_m;
        let p_c = self.p_c;
        let inv_m = self.inv_cap_m;
        let m_rate = h * inv_m;

        // Valve: flow from supply into the manifold and from the manifold to exhaust.
        let mut q_supply = 0.0;
        let mut q_exhaust = 0.0;
        // Pressure the exhaust flows may bring the manifold down to: atmosphere, or the
        // set-point where the regulator's own loop closes.
        let mut exhaust_floor = atm;
        match &mut self.valve {
            Valve::Regulator {
                orifice,
                inv_band_pa,
                opening,
            } => {
                if !self.stuck {
                    let err = target - p_m;
                    *opening = if err.abs() <= DEAD_ZONE_PA {
                        0.0
                    } else {
                        (err * *inv_band_pa).clamp(-1.0, 1.0)
                    };
                }
                let o = *opening;
                if o > 0.0 {
                    let q = o * orifice.flow(p_s, p_m);
                    // The regulator's loop stops the flow at the set-point.
                    let ceiling = if self.stuck { p_s } else { p_s.min(target) };
                    let gap = if q >= 0.0 { ceiling - p_m } else { p_s - p_m };
                    q_supply = limit(q, gap, m_rate);
                } else if o < 0.0 {
                    q_exhaust = -o * orifice.flow(p_m, atm);
                    if !self.stuck {
                        exhaust_floor = target.max(atm);
                    }
                }
            }
            Valve::Pair {
                inlet_orifice,
                exhaust_orifice,
                deadband_pa,
                inlet,
                exhaust,
            } => {
                if !self.stuck {
                    if *inlet && p_m >= target {
                        *inlet = false;
                    }
                    if *exhaust && p_m <= target {
                        *exhaust = false;
                    }
                    if p_m < target - *deadband_pa {
                        *inlet = true;
                        *exhaust = false;
                    } else if p_m > target + *deadband_pa {
                        *exhaust = true;
                        *inlet = false;
                    }
                }
                // The board switches far faster than the sub-step: within one step a valve
                // carries the manifold at most to the set-point, where the loop would have
                // closed it (otherwise a 0.5 mL manifold overshoots the deadband every step
                // and the pair chatters around a biased mean). A stuck valve has no loop.
                if *inlet {
                    let ceiling = if self.stuck { p_s } else { p_s.min(target) };
                    q_supply = limit(inlet_orifice.flow(p_s, p_m), ceiling - p_m, m_rate);
                }
                if *exhaust {
                    q_exhaust = exhaust_orifice.flow(p_m, atm);
                    if !self.stuck {
                        exhaust_floor = target.max(atm);
                    }
                }
            }
        }
        if inp.vented {
            q_exhaust += self.vent.flow(p_m, atm);
            exhaust_floor = atm;
        }
        let q_exhaust = limit(q_exhaust, p_m - exhaust_floor, m_rate);
        let q_line = self.line.flow(p_m, p_c);
        let q_leak = match &self.leak {
            Some(o) => o.flow(p_c, atm),
            None => 0.0,
        };
        if q_supply == 0.0
            && q_exhaust == 0.0
            && q_line == 0.0
            && q_leak == 0.0
            && (self.lag_time_s == 0.0 || (self.p_c - self.p_a).abs() <= DEAD_ZONE_PA)
        {
            // Nothing flows (e.g. a vented channel at atmosphere): nothing changes.
            return;
        }
        if self.lag_time_s > 0.0 {
            self.step_lagged(inp, q_supply, q_exhaust, q_line, shape);
            return;
        }
        let cap_c = (self.v_line + shape.volume_m3 + p_c * shape.compliance_m3_per_pa) * inp.inv_rt;
        let inv_c = 1.0 / cap_c;
        let q_line = limit(q_line, p_m - p_c, h * (inv_m + inv_c));
        let q_leak = limit(q_leak, p_c - atm, h * inv_c);

        let new_m = p_m + h * inv_m * (q_supply - q_exhaust - q_line);
        let new_c = p_c + h * inv_c * (q_line - q_leak);
        self.p_m = within_exchange(new_m, p_m, p_c, &[(q_supply, p_s), (q_exhaust, atm)]);
        self.p_c = within_exchange(new_c, p_m, p_c, &[(q_leak, atm)]);
    }
}

/// Keeps a node's new pressure `x` inside the range spanned by the two line nodes `a`, `b`
/// and each of `others`' pressures whose flow is not zero (the nodes it exchanged gas with):
/// several limited flows on one node must not add up past a neighbour.
fn within_exchange(x: f64, a: f64, b: f64, others: &[(f64, f64)]) -> f64 {
    let (mut lo, mut hi) = (a.min(b), a.max(b));
    for &(flow, p) in others {
        if flow != 0.0 {
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    x.clamp(lo, hi)
}

impl Channel {
    /// The rest of [`Channel::step`] for a channel with a hidden pneumatic lag: a third
    /// node. The line's gas (`V_line`) stays at the line's end (`p_c`); the actuator
    /// (`V(p) + p dV/dp`, at `p_a`) fills from it through an inlet restriction that gives
    /// it the time constant `tau` at every pressure: a laminar (linear) restriction of
    /// conductance `cap_a / tau`, stepped exactly, `p_a <- p_c + (p_a - p_c) e^(-h/tau)`
    /// (the mass it takes leaves the line's node). Leaks drain the actuator.
    fn step_lagged(
        &mut self,
        inp: &StepInput,
        q_supply: f64,
        q_exhaust: f64,
        q_line: f64,
        shape: &Shape,
    ) {
        let (h, atm) = (inp.h, inp.atm);
        let (p_m, p_l, p_a) = (self.p_m, self.p_c, self.p_a);
        let inv_m = self.inv_cap_m;
        // Validation keeps the line's volume positive when a lag is set.
        let inv_l = 1.0 / (self.v_line.max(1e-12) * inp.inv_rt);
        let cap_a = (shape.volume_m3 + p_a * shape.compliance_m3_per_pa) * inp.inv_rt;
        let inv_a = 1.0 / cap_a;
        let q_line = limit(q_line, p_m - p_l, h * (inv_m + inv_l));
        let q_inlet = if (p_l - p_a).abs() <= DEAD_ZONE_PA {
            0.0
        } else {
            let q = cap_a * (p_l - p_a) * -(-h / self.lag_time_s).exp_m1() / h;
            limit(q, p_l - p_a, h * (inv_l + inv_a))
        };
        let q_leak = match &self.leak {
            Some(o) => limit(o.flow(p_a, atm), p_a - atm, h * inv_a),
            None => 0.0,
        };
        let new_m = p_m + h * inv_m * (q_supply - q_exhaust - q_line);
        let new_l = p_l + h * inv_l * (q_line - q_inlet);
        let new_a = p_a + h * inv_a * (q_inlet - q_leak);
        self.p_m = within_exchange(new_m, p_m, p_l, &[(q_supply, inp.p_s), (q_exhaust, atm)]);
        // The line's node lies between both its neighbours whatever flowed.
        self.p_c = within_exchange(new_l, p_m, p_l, &[(1.0, p_a)]);
        self.p_a = within_exchange(new_a, p_l, p_a, &[(q_leak, atm)]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PlantConfig;

    fn shape() -> Shape {
        Shape {
            volume_m3: 1e-6,
            compliance_m3_per_pa: 5e-12,
            length_m: 0.04,
            ..Shape::default()
        }
    }

    /// Even with sub-steps 20x the default the limiter keeps every node between its
    /// neighbours: no overshoot, no oscillation.
    #[test]
    fn coarse_steps_neither_overshoot_nor_oscillate() {
        let cfg = PlantConfig::paper_worm();
        let atm = cfg.atmosphere_pa;
        let mut c = Channel::new(&cfg.segments[1], cfg.temperature_k, atm);
        let target = atm + 120e3;
        let mut inp = StepInput {
            h: 5e-3,
            inv_rt: 1.0 / (GAS_CONSTANT_J_PER_KG_K * cfg.temperature_k),
            atm,
            p_s: atm + cfg.supply_pa,
            target,
            vented: false,
        };
        let mut last_c = c.p_c;
        for _ in 0..400 {
            c.step(&inp, &shape());
            assert!(c.p_m <= target + 1e-6 && c.p_m >= atm);
            assert!(
                c.p_c <= c.p_m + 1e-6,
                "cavity {} above manifold {}",
                c.p_c,
                c.p_m
            );
            assert!(c.p_c >= last_c - 1e-6, "filling cavity fell");
            last_c = c.p_c;
        }
        assert!((c.p_c - target).abs() < 1.0);
        // Vent: the cavity falls monotonically to atmosphere (after the first step, which
        // may still carry the last pascal of the fill), the manifold stays between it and
        // atmosphere.
        inp.vented = true;
        inp.target = atm;
        c.step(&inp, &shape());
        let mut last_c = c.p_c;
        for _ in 0..400 {
            c.step(&inp, &shape());
            assert!(c.p_m >= atm && c.p_c >= atm);
            assert!(c.p_c <= last_c + 1e-6, "venting cavity rose");
            assert!(
                c.p_m <= c.p_c + 1e-6,
                "manifold {} above cavity {}",
                c.p_m,
                c.p_c
            );
            last_c = c.p_c;
        }
        assert!(c.p_c - atm < 1.0);
    }
}
