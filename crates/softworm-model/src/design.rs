//! Design-space exploration over fiber angles: the search the paper does by hand with its
//! Fig. 2a ("most twist with little change in radius", "similar twist, one extends and one
//! contracts").
//!
//! Every design on a grid of one or two fiber angles is solved at one pressure; designs
//! that break a bound or lose stability are dropped; the rest are ranked by the goal. Work is
//! split over scoped threads (pure computation, no I/O); progress is reported through a
//! callback so the caller can draw a bar.

use crate::Numerics;
use crate::params::{ActuatorParams, FiberFamily};
use crate::solver::{Actuator, Response, SolveError};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A scalar the search can rank or bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// `l/L`.
    AxialStretch,
    /// `b/B`.
    RadialStretch,
    /// `|b/B - 1|`.
    RadialChange,
    /// `|l/L - 1|`.
    AxialChange,
    /// Signed twist (rad/m).
    Twist,
    /// `|twist|` (rad/m).
    AbsTwist,
}

impl Quantity {
    /// Value of the quantity in a response.
    pub fn of(&self, r: &Response) -> f64 {
        match self {
            Self::AxialStretch => r.axial_stretch,
            Self::RadialStretch => r.radial_stretch,
            Self::RadialChange => (r.radial_stretch - 1.0).abs(),
            Self::AxialChange => (r.axial_stretch - 1.0).abs(),
            Self::Twist => r.twist_rad_per_m,
            Self::AbsTwist => r.twist_rad_per_m.abs(),
        }
    }

    /// Parses the command-line spelling (`axial-stretch`, `radial-change`, `abs-twist`, ...).
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "axial-stretch" => Self::AxialStretch,
            "radial-stretch" => Self::RadialStretch,
            "radial-change" => Self::RadialChange,
            "axial-change" => Self::AxialChange,
            "twist" => Self::Twist,
            "abs-twist" => Self::AbsTwist,
            _ => return None,
        })
    }

    /// Every spelling [`Quantity::parse`] accepts.
    pub const NAMES: &'static [&'static str] = &[
        "axial-stretch",
        "radial-stretch",
        "radial-change",
        "axial-change",
        "twist",
        "abs-twist",
    ];
}

/// What to optimise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Goal {
    /// Largest value first.
    Maximize(Quantity),
    /// Smallest value first.
    Minimize(Quantity),
}

impl Goal {
    fn score(&self, r: &Response) -> f64 {
        match self {
            Self::Maximize(q) => q.of(r),
            Self::Minimize(q) => -q.of(r),
        }
    }
}

/// `min <= quantity <= max`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bound {
    /// Bounded quantity.
    pub quantity: Quantity,
    /// Lower bound (may be -inf).
    pub min: f64,
    /// Upper bound (may be +inf).
    pub max: f64,
}

/// A design search.
#[derive(Clone, Debug)]
pub struct DesignQuery {
    /// Geometry, elastomer and tube; the first fiber family gives the fiber properties
    /// (modulus, diameter, density) every candidate family uses.
    pub template: ActuatorParams,
    /// 1 or 2 fiber families.
    pub families: usize,
    /// Grid spacing of the angles (degrees); angles run over [-90, 90].
    pub angle_step_deg: f64,
    /// Pressure at which designs are compared (Pa).
    pub pressure_pa: f64,
    /// Ranking.
    pub goal: Goal,
    /// Constraints every kept design satisfies.
    pub bounds: Vec<Bound>,
    /// How many designs to keep.
    pub top: usize,
    /// Solver settings.
    pub numerics: Numerics,
    /// Worker threads (0 = all cores).
    pub threads: usize,
}

/// One evaluated design.
#[derive(Clone, Debug)]
pub struct Design {
    /// Fiber angles (degrees).
    pub angles_deg: Vec<f64>,
    /// Model response at the query pressure.
    pub response: Response,
    /// Goal value (larger is better; minimised goals are negated).
    pub score: f64,
}

/// Result of a search.
#[derive(Clone, Debug)]
pub struct DesignReport {
    /// Best designs, best first.
    pub best: Vec<Design>,
    /// Designs evaluated.
    pub evaluated: usize,
    /// Designs that met every bound.
    pub feasible: usize,
    /// Designs with no stable equilibrium at the query pressure.
    pub unstable: usize,
}

/// A search that cannot run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// Bad query.
    #[error("design query: {0}")]
    Invalid(&'static str),
    /// The grid is larger than [`max_candidates`].
    #[error(
        "design query: {count} candidate designs is more than the limit of {limit}; use a coarser angle step (at least {min_step_deg:.4} deg for this many families)"
    )]
    TooMany {
        /// Candidates the query would evaluate (saturating).
        count: u64,
        /// The limit.
        limit: u64,
        /// Smallest angle step of 4 decimals within the limit ([`smallest_step_deg`]).
        min_step_deg: f64,
    },
    /// The template actuator is invalid.
    #[error(transparent)]
    Params(#[from] crate::ParamError),
}

/// Most candidate designs one search evaluates: 200,000 (two families at a 0.2853 deg step,
/// 12 times the default grid). Work is sized by the user's step, so it is estimated and
/// refused before anything is allocated.
pub const MAX_DESIGN_CANDIDATES: u64 = 200_000;

/// Most candidates for a template with plugged ends: 20,000 (the default two-family 1 deg
/// grid fits). A resolved design costs about 40 times a uniform one, so the same wall-time
/// budget holds a tenth of the designs.
pub const MAX_RESOLVED_DESIGN_CANDIDATES: u64 = 20_000;

/// The candidate limit for designs like `template`: [`MAX_RESOLVED_DESIGN_CANDIDATES`] with
/// plugged ends, [`MAX_DESIGN_CANDIDATES`] otherwise.
pub fn max_candidates(template: &ActuatorParams) -> u64 {
    match template.ends {
        crate::Ends::Uniform => MAX_DESIGN_CANDIDATES,
        crate::Ends::Plugged => MAX_RESOLVED_DESIGN_CANDIDATES,
    }
}

/// Candidates on a grid of `step_deg` over [-90, 90] with `families` families, computed
/// without building the grid (saturating; `None` for a step or family count that
/// [`DesignQuery::candidates`] refuses anyway).
pub fn candidate_count(families: usize, step_deg: f64) -> Option<u64> {
    if !(step_deg.is_finite() && step_deg > 0.0 && step_deg <= 90.0) {
        return None;
    }
    // In f64 first: 180 / 1e-300 does not fit any integer.
    let points = (180.0 / step_deg).floor() + 1.0;
    let count = match families {
        1 => points,
        2 => points * (points + 1.0) / 2.0,
        _ => return None,
    };
    Some(if count >= u64::MAX as f64 {
        u64::MAX
    } else {
        count as u64
    })
}

/// The angle step at and below which the grid holds more than `limit` candidates: a step
/// just above it fits (a grid of `P` points per family needs `180 / step < P`).
pub fn min_step_deg(families: usize, limit: u64) -> f64 {
    let points = match families {
        1 => limit as f64,
        // points (points + 1) / 2 <= limit
        _ => ((8.0 * limit as f64 + 1.0).sqrt() - 1.0) / 2.0,
    };
    180.0 / points.floor()
}

/// The smallest step of 4 decimals whose grid fits `limit` (what a refusal suggests and
/// the documentation gives).
pub fn smallest_step_deg(families: usize, limit: u64) -> f64 {
    let mut step = (min_step_deg(families, limit) * 1e4).ceil() / 1e4;
    // Rounding can land on the bound itself, which does not fit.
    while candidate_count(families, step).is_none_or(|n| n > limit) {
        step += 1e-4;
    }
    step
}

impl DesignQuery {
    /// All candidate angle sets: single angles, or unordered pairs (a1 <= a2). A grid
    /// over [`max_candidates`] is refused before it is built.
    pub fn candidates(&self) -> Result<Vec<Vec<f64>>, DesignError> {
        let step = self.angle_step_deg;
        if !(step.is_finite() && step > 0.0 && step <= 90.0) {
            return Err(DesignError::Invalid(
                "angle step must be in (0, 90] degrees",
            ));
        }
        if self.families != 1 && self.families != 2 {
            return Err(DesignError::Invalid("families must be 1 or 2"));
        }
        let limit = max_candidates(&self.template);
        if let Some(count) = candidate_count(self.families, step)
            && count > limit
        {
            return Err(DesignError::TooMany {
                count,
                limit,
                min_step_deg: smallest_step_deg(self.families, limit),
            });
        }
        let n = (180.0 / step).floor() as usize;
        let grid: Vec<f64> = (0..=n).map(|i| -90.0 + step * i as f64).collect();
        Ok(match self.families {
            1 => grid.iter().map(|&a| vec![a]).collect(),
            2 => {
                let mut v = Vec::with_capacity(grid.len() * (grid.len() + 1) / 2);
                for (i, &a) in grid.iter().enumerate() {
                    for &b in &grid[i..] {
                        v.push(vec![a, b]);
                    }
                }
                v
            }
            _ => return Err(DesignError::Invalid("families must be 1 or 2")),
        })
    }
}

/// Runs the search; `progress(done)` is called from worker threads as designs finish.
pub fn search(
    q: &DesignQuery,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<DesignReport, DesignError> {
    q.template.validate()?;
    if !(q.pressure_pa.is_finite() && q.pressure_pa >= 0.0) {
        return Err(DesignError::Invalid("pressure must be finite and >= 0"));
    }
    if q.top == 0 {
        return Err(DesignError::Invalid("top must be at least 1"));
    }
    let cands = q.candidates()?;
    let fiber = q.template.fibers[0];
    let threads = if q.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        q.threads
    };
    let chunk = cands.len().div_ceil(threads).max(1);
    let done = AtomicUsize::new(0);
    let mut partials = Vec::new();
    std::thread::scope(|s| {
        let handles: Vec<_> = cands
            .chunks(chunk)
            .map(|part| {
                let done = &done;
                s.spawn(move || {
                    let mut best: Vec<Design> = Vec::new();
                    let (mut feasible, mut unstable) = (0usize, 0usize);
                    let mut params = q.template.clone();
                    for angles in part {
                        params.fibers = angles
                            .iter()
                            .map(|a| FiberFamily {
                                angle_rad: a.to_radians(),
                                ..fiber
                            })
                            .collect();
                        let r = Actuator::new(params.clone(), q.numerics)
                            .map_err(|_| SolveError::NotConverged {
                                pressure_pa: q.pressure_pa,
                            })
                            .and_then(|act| act.solve(q.pressure_pa));
                        match r {
                            Ok(r) => {
                                let ok = q.bounds.iter().all(|b| {
                                    let v = b.quantity.of(&r);
                                    v >= b.min && v <= b.max
                                });
                                if ok {
                                    feasible += 1;
                                    insert_top(
                                        &mut best,
                                        Design {
                                            angles_deg: angles.clone(),
                                            response: r,
                                            score: q.goal.score(&r),
                                        },
                                        q.top,
                                    );
                                }
                            }
                            Err(_) => unstable += 1,
                        }
                        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                        if n.is_multiple_of(64) {
                            progress(n);
                        }
                    }
                    (best, feasible, unstable)
                })
            })
            .collect();
        for h in handles {
            partials.push(h.join().expect("design worker panicked"));
        }
    });
    progress(cands.len());
    let mut best = Vec::new();
    let (mut feasible, mut unstable) = (0, 0);
    for (b, f, u) in partials {
        feasible += f;
        unstable += u;
        for d in b {
            insert_top(&mut best, d, q.top);
        }
    }
    Ok(DesignReport {
        best,
        evaluated: cands.len(),
        feasible,
        unstable,
    })
}

fn insert_top(best: &mut Vec<Design>, d: Design, top: usize) {
    let pos = best.partition_point(|x| x.score >= d.score);
    if pos < top {
        best.insert(pos, d);
        best.truncate(top);
    }
}

/// The answer to "how long must an anchor be to hold this force below this pressure in
/// this tube" ([`anchor_length_for_hold`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnchorLength {
    /// Shortest length between the plugs that holds the force (m), to the tolerance asked.
    pub length_m: f64,
    /// Friction force it then holds at the pressure limit (N): at least the force asked.
    pub holding_force_n: f64,
    /// Normal force on the tube at the pressure limit (N).
    pub normal_force_n: f64,
    /// Pressure at which it first touches the tube at that length (Pa).
    pub first_contact_pa: Option<f64>,
}

/// Why no anchor length answers the question.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum AnchorLengthError {
    /// The template has no surrounding tube to grip.
    #[error("anchor length: the actuator has no [tube] to grip; give the tube's diameter")]
    NoTube,
    /// A request value that is not a positive finite number.
    #[error("anchor length: {0} must be a positive finite number")]
    Invalid(&'static str),
    /// Even the longest length searched does not hold the force.
    #[error(
        "no anchor up to {max_length_m_mm:.1} mm holds {force_n:.3} N below {max_pressure_kpa:.1} kPa: at that length it holds {holding_n:.3} N (raise the pressure limit, the friction or lower the force)"
    )]
    TooWeak {
        /// Force asked (N).
        force_n: f64,
        /// Pressure limit (kPa).
        max_pressure_kpa: f64,
        /// Longest length searched (mm).
        max_length_m_mm: f64,
        /// What that length holds (N).
        holding_n: f64,
    },
    /// The model rejects a candidate.
    #[error("anchor length: {0}")]
    Param(#[from] crate::ParamError),
    /// A candidate has no equilibrium at the pressure limit.
    #[error("anchor length: {0}")]
    Solve(#[from] SolveError),
}

/// The shortest segment like `template` (its section, material, fibers, ends and tube; the
/// length is what is searched) that holds `force_n` by Coulomb friction
/// `friction_coefficient` times its normal force at `max_pressure_pa`, between
/// `min_length_m` and `max_length_m`, to `tolerance_m`. Holding force grows with length at
/// a given pressure (more of the wall reaches the tube), so bisection finds the boundary.
pub fn anchor_length_for_hold(
    template: &ActuatorParams,
    numerics: Numerics,
    force_n: f64,
    friction_coefficient: f64,
    max_pressure_pa: f64,
    (min_length_m, max_length_m): (f64, f64),
    tolerance_m: f64,
) -> Result<AnchorLength, AnchorLengthError> {
    let checks = [
        ("force", force_n),
        ("friction coefficient", friction_coefficient),
        ("pressure limit", max_pressure_pa),
        ("shortest length", min_length_m),
        ("length tolerance", tolerance_m),
    ];
    for (what, v) in checks {
        if !(v.is_finite() && v > 0.0) {
            return Err(AnchorLengthError::Invalid(what));
        }
    }
    if !(max_length_m.is_finite() && max_length_m > min_length_m) {
        return Err(AnchorLengthError::Invalid(
            "longest length (above the shortest)",
        ));
    }
    if template.tube.is_none() {
        return Err(AnchorLengthError::NoTube);
    }
    let at = |len: f64| -> Result<(f64, Actuator), AnchorLengthError> {
        let mut p = template.clone();
        p.geometry.length_m = len;
        let act = Actuator::new(p, numerics)?;
        let r = act.solve(max_pressure_pa)?;
        Ok((r.anchoring_force_n(friction_coefficient), act))
    };
    let (hold_hi, _) = at(max_length_m)?;
    if hold_hi < force_n {
        return Err(AnchorLengthError::TooWeak {
            force_n,
            max_pressure_kpa: max_pressure_pa / 1e3,
            max_length_m_mm: max_length_m * 1e3,
            holding_n: hold_hi,
        });
    }
    let (mut lo, mut hi) = (min_length_m, max_length_m);
    if at(lo)?.0 >= force_n {
        hi = lo;
    }
    while hi - lo > tolerance_m {
        let mid = 0.5 * (lo + hi);
        if at(mid)?.0 >= force_n {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let (holding_force_n, act) = at(hi)?;
    let first_contact_pa =
        crate::Characteristic::new(act.clone(), max_pressure_pa)?.contact_onset_pa();
    Ok(AnchorLength {
        length_m: hi,
        holding_force_n,
        normal_force_n: holding_force_n / friction_coefficient,
        first_contact_pa,
    })
}
