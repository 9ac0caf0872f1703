//! The ISO 6358 restriction: the flow law of a valve, a supply line or a leak, shared by
//! the simulated plant (which integrates it) and the controller (which estimates an
//! actuator's pressure behind its supply line with it). Pure: no state, no I/O.

/// Specific gas constant of air (J/(kg K)).
pub const GAS_CONSTANT_J_PER_KG_K: f64 = 287.05;
/// ISO 6358 reference density (kg/m^3).
pub const ISO_REFERENCE_DENSITY_KG_PER_M3: f64 = 1.185;
/// ISO 6358 reference temperature (K).
pub const ISO_REFERENCE_TEMPERATURE_K: f64 = 293.15;
/// Critical pressure ratio of a leak (a sharp-edged hole).
pub const LEAK_CRITICAL_RATIO: f64 = 0.5;

/// ISO 6358 mass flow (kg/s) through a restriction of sonic conductance `c_m3_per_s_pa`
/// and critical ratio `b`, from absolute pressure `p1_pa` to `p2_pa` (negative when the
/// gas flows from 2 to 1), at gas temperature `temperature_k`.
///
/// `q = C p_up rho0 sqrt(T0/T) phi`, `phi = 1` if `r = p_down/p_up <= b` (choked), else
/// `phi = sqrt(1 - ((r - b)/(1 - b))^2)`.
pub fn iso6358_mass_flow_kg_per_s(
    c_m3_per_s_pa: f64,
    b: f64,
    p1_pa: f64,
    p2_pa: f64,
    temperature_k: f64,
) -> f64 {
    Orifice::new(c_m3_per_s_pa, b, temperature_k).flow(p1_pa, p2_pa)
}

/// Pressure differences at or below this carry no flow (Pa): far below anything that
/// matters, it lets a settled channel come to rest exactly instead of exchanging
/// round-off forever.
pub const DEAD_ZONE_PA: f64 = 1e-6;

/// An ISO 6358 restriction with its constants folded for speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Orifice {
    /// `C rho0 sqrt(T0/T)` (kg/(s Pa)).
    k: f64,
    b: f64,
    /// `1 / (1 - b)`.
    inv_1mb: f64,
}

impl Orifice {
    /// A restriction of sonic conductance `c_m3_per_s_pa` and critical ratio `b`, for
    /// gas at `temperature_k`.
    pub fn new(c_m3_per_s_pa: f64, b: f64, temperature_k: f64) -> Self {
        Self {
            k: c_m3_per_s_pa * k_scale(temperature_k),
            b,
            inv_1mb: 1.0 / (1.0 - b),
        }
    }

    /// Mass flow from `p1` to `p2` (absolute), negative when reversed.
    #[inline]
    pub fn flow(&self, p1: f64, p2: f64) -> f64 {
        if (p1 - p2).abs() <= DEAD_ZONE_PA {
            return 0.0;
        }
        let (up, down, k) = if p1 > p2 {
            (p1, p2, self.k)
        } else {
            (p2, p1, -self.k)
        };
        if up <= 0.0 {
            return 0.0;
        }
        // r > b  <=>  down > b up: no division in the choked case.
        if down <= self.b * up {
            return k * up;
        }
        let x = (down / up - self.b) * self.inv_1mb;
        k * up * (1.0 - x * x).max(0.0).sqrt()
    }
}

/// Clamps a mass flow `q` (kg/s, positive from node 1 to node 2) so that within one step
/// it alone cannot carry node 1 past `gap_pa` relative to node 2. `dp_per_q` is the change
/// of the pressure difference per unit flow over the step, `h (1/K1 + 1/K2)` with
/// `K = dm/dp` of each node (1/K = 0 for a reservoir). Divides only when it clamps.
#[inline]
pub fn limit(q: f64, gap_pa: f64, dp_per_q: f64) -> f64 {
    if q > 0.0 {
        let gap = gap_pa.max(0.0);
        if q * dp_per_q > gap {
            gap / dp_per_q
        } else {
            q
        }
    } else if q < 0.0 {
        let gap = gap_pa.min(0.0);
        if q * dp_per_q < gap {
            gap / dp_per_q
        } else {
            q
        }
    } else {
        0.0
    }
}

/// Scale from conductance to `k = C rho0 sqrt(T0/T)`.
pub fn k_scale(temperature_k: f64) -> f64 {
    ISO_REFERENCE_DENSITY_KG_PER_M3 * (ISO_REFERENCE_TEMPERATURE_K / temperature_k).sqrt()
}
