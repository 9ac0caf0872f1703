//! What the simulated rig implies for the controller: its supply lines as its tubing's
//! datasheet gives them, and their lags as a bench step test on the plant measures them
//! (what a lab measures once per rig). The daemon and the tube runs take these when a
//! scenario's simulated worm is driven and the config does not give them.
//!
//! Pure: no files, no clock; the plant's simulated time is the only time.

use crate::scenario::Scenario;
use softworm_control::gait::LAG_SETTLED_PA;
use softworm_control::{CrawlThresholds, Plan, Role, SupplyLine, crawl_thresholds, plan};
use softworm_plant::bench::{BenchError, StepBench};

/// Why the simulated rig's lines could not be measured.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StepTestError {
    /// The gait cannot be planned with this scenario (the steps' pressures come from the
    /// plan).
    #[error("scenario: {0}")]
    Plan(String),
    /// The bench failed (the plant's configuration, a transition that does not happen).
    #[error(transparent)]
    Bench(#[from] BenchError),
}

/// The simulated rig's supply lines, by role, as its tubing's datasheet gives them (the
/// line's volume from its bore and length, its restriction's ISO 6358 constants): through
/// them the timed gait reads the model at the cavity's pressure ([`SupplyLine`]).
pub fn supply_lines(sc: &Scenario) -> [Option<SupplyLine>; 4] {
    let mut out = [None; 4];
    for s in &sc.segments {
        if let Some(seg) = sc.plant.segments.get(s.channel) {
            out[s.role.index()] = Some(SupplyLine {
                volume_m3: seg.line.volume_m3,
                conductance_m3_per_s_pa: seg.line.conductance_m3_per_s_pa,
                critical_ratio: seg.line.critical_ratio,
                temperature_k: sc.plant.temperature_k,
                atmosphere_pa: sc.plant.atmosphere_pa,
            });
        }
    }
    out
}

/// The supply lines' lags behind the manifolds, by role, as a bench step test on the plant
/// measures them (what a lab measures once per rig): `(fill, vent)` time constants (s) of
/// the first-order lag through which the timed gait reads each actuator, fitted to the very
/// transitions the crawl makes. A fill is the set-point stepped from vented to the phase's
/// pressure `T`, timed until the cavity passes the phase's threshold `X`:
/// `tau = t / ln(T / (T - X))`; a vent from `T` until the cavity is below `X`:
/// `tau = t / ln(T / X)`. The manifold itself moves less than a step, so the lag read
/// through these is never ahead of the cavity on these transitions (the line's flow is
/// choked going down, which no single time constant fits over the whole range).
pub fn line_time_constants(sc: &Scenario) -> Result<([f64; 4], [f64; 4]), StepTestError> {
    let (p, th, mut b) = crawl_bench(sc)?;
    let band = sc.gait.settle_band_pa;
    let (mut fill, mut vent) = ([0.0; 4], [0.0; 4]);
    for (r, target, up, down) in [
        (
            Role::RearAnchor,
            p.rear_anchor_pa,
            (th.hold_pa[0] + band).min(p.rear_anchor_pa - band),
            th.onset_pa[0] - band,
        ),
        (
            Role::FrontAnchor,
            p.front_anchor_pa,
            (th.hold_pa[1] + band).min(p.front_anchor_pa - band),
            th.onset_pa[1] - band,
        ),
        (
            Role::Extender,
            p.extend_pa,
            p.extend_pa - LAG_SETTLED_PA,
            th.retracted_pa.max(LAG_SETTLED_PA),
        ),
    ] {
        let Some(s) = sc.segments.iter().find(|s| s.role == r) else {
            continue;
        };
        let name = r.name();
        let t_up = b.fill(s.channel, target, up, name)?;
        // Let it settle at the target, as the phase's set-point would.
        b.set_setpoint(s.channel, target);
        b.until(
            s.channel,
            |c| (c - target).abs() < 0.1e3,
            name,
            "settle at",
            target,
        )?;
        let top = b.cavity_pa(s.channel);
        b.record_manifold();
        let t_down = b.release(s.channel, down, name)?;
        let trace = b.take_manifold_trace();
        b.release(s.channel, 0.5e3, name)?;
        fill[r.index()] = t_up / (target / (target - up)).ln();
        vent[r.index()] = vent_time_constant(&trace, top, down, t_down);
    }
    Ok((fill, vent))
}

/// The vent time constant through which the controller, filtering the manifold's readings
/// (not the command: a venting manifold stays above atmosphere while the line drains into
/// it), sees the cavity fall below `down_pa` when the cavity does, `t_cross_s` after the
/// dump valve opened at `top_pa`. The largest such constant, found by bisection: the
/// filter is then never earlier than the cavity on this transition. `trace` holds
/// `(time since the valve opened, manifold pressure)`.
fn vent_time_constant(trace: &[(f64, f64)], top_pa: f64, down_pa: f64, t_cross_s: f64) -> f64 {
    let crosses_by = |tau: f64| {
        let (mut est, mut prev) = (top_pa, 0.0);
        for &(t, m) in trace {
            est = m + (est - m) * (-(t - prev) / tau).exp();
            prev = t;
            if est < down_pa {
                return t <= t_cross_s;
            }
        }
        false
    };
    // The first-order step from the top (the manifold at atmosphere) is the slowest a
    // filter of these readings can be and still cross in time: an upper bound.
    let step = t_cross_s / (top_pa / down_pa).ln();
    let (mut lo, mut hi) = (1e-5, step);
    if crosses_by(hi) {
        return hi;
    }
    if !crosses_by(lo) {
        return step;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if crosses_by(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// The plan, the crawl's thresholds from the model, and a bench of the plant without its
/// injected faults: what both the plant-limited cycle and the lines' step test start from.
pub fn crawl_bench(sc: &Scenario) -> Result<(Plan, CrawlThresholds, StepBench), StepTestError> {
    let (p, chars) = plan(&sc.segments, &sc.gait)
        .map_err(|e| StepTestError::Plan(format!("the gait cannot be planned: {e}")))?;
    let th = crawl_thresholds(&p, &chars, &sc.segments, &sc.gait)
        .map_err(|e| StepTestError::Plan(format!("the crawl's thresholds: {e}")))?;
    Ok((p, th, StepBench::new(&sc.plant)?))
}
