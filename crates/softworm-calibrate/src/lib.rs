#![doc = include_str!("../README.md")]

pub mod diagnosis;
pub mod eval;
pub mod lm;
pub mod markdown;
pub mod synth;

use eval::{OUTPUTS, Scales, StaticModel, predict};
use nalgebra::DMatrix;
use softworm_formats::{
    CalibrationReport, Candidate, Effect, IdentifiedEffect, RigSample, RmsByOutput,
};
use softworm_model::effects::{PRESTEP_PARAMETERS, PreStepParameter};
use softworm_model::{ActuatorParams, EffectiveLoad, Effects, FitParameter, LoadSample};
use std::cell::OnceCell;
use std::collections::BTreeMap;

/// Fewest samples an analysis accepts.
pub const MIN_SAMPLES: usize = 60;
/// Nominal held-out RMS, in units of the noise, below which the data need no effect.
pub const NONE_BELOW_NOISE_RATIO: f64 = 1.5;
/// Held-out RMS, in units of the noise, above which the best candidate has not explained
/// the data (the answer is then `unexplained`).
pub const EXPLAINED_BELOW_NOISE_RATIO: f64 = 2.0;
/// Largest structure left in the held-out residual of a named effect: the root mean square,
/// over held-out samples, of the mean normalized residual of their command level and
/// loading direction (a right model leaves only noise, which averages out within a level;
/// a model that fits the data's average but not its shape leaves level-by-level misses).
pub const STRUCTURE_BELOW_NOISE_RATIO: f64 = 0.5;
/// A named effect must bring the held-out RMS at least this far below the nominal model's
/// (a few percent better is the extra parameter fitting the noise's detail, not an effect).
const MATERIAL_GAIN: f64 = 0.85;
/// Normalized residual given to a sample the model has no equilibrium for.
const NO_EQUILIBRIUM_RESIDUAL: f64 = 30.0;

/// Why an analysis could not be made. Messages name the sample's line in `samples.csv`
/// (the header is line 1) or the field.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrateError {
    /// Too few samples to fit and hold out.
    #[error("too few samples to fit: {got}, at least {MIN_SAMPLES} are needed")]
    TooFewSamples {
        /// Samples given.
        got: usize,
    },
    /// Fewer than two loading cycles: nothing to hold out.
    #[error(
        "the data hold {got} loading cycle(s) (the command rising from zero); at least 2 are needed to fit on some and test on others"
    )]
    TooFewCycles {
        /// Cycles found.
        got: usize,
    },
    /// A value that is not a finite number.
    #[error("samples.csv line {line}: {column} is not a finite number ({value})")]
    NotFinite {
        /// Line in `samples.csv`.
        line: usize,
        /// Column name.
        column: &'static str,
        /// The value.
        value: f64,
    },
    /// Time that does not increase.
    #[error("samples.csv line {line}: time_s does not increase")]
    TimeOrder {
        /// Line in `samples.csv`.
        line: usize,
    },
    /// No output measured at all.
    #[error("samples.csv: no axial_stretch, radial_stretch or twist_rad_per_m was measured")]
    NothingMeasured,
    /// The declared actuator cannot be modelled.
    #[error("the model rejects the declared actuator: {0}")]
    Model(String),
}

/// Where the analysis is, for a progress display.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The nominal model's residual and the noise.
    Nominal,
    /// Fitting one candidate.
    Fitting(Effect),
    /// Fitting models of this many effects at once.
    Combining(usize),
}

/// The candidate effects, in the order they are fitted.
pub const CANDIDATES: [Effect; 8] = [
    Effect::SensorOffset,
    Effect::PneumaticLag,
    Effect::Leak,
    Effect::Hysteresis,
    Effect::ModulusDrift,
    Effect::FiberAngleOffset,
    Effect::Gent,
    Effect::FiberSlack,
];

/// How a member's parameters are read where a datasheet's convention is not known.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Convention {
    /// The effect has one reading.
    Only,
    /// Hysteresis: the declared modulus is the instantaneous one; the material relaxes
    /// below it during a hold.
    Instantaneous,
    /// Hysteresis: the declared modulus is the long-term (relaxed) one; right after a change
    /// the response is stiffer (`modulus_scale = 1 / (1 - g)` at the instant of loading).
    LongTerm,
}

impl Convention {
    /// The report's word for it (`None` for an effect with one reading).
    pub fn as_str(self) -> Option<&'static str> {
        match self {
            Convention::Only => None,
            Convention::Instantaneous => Some("declared_modulus_instantaneous"),
            Convention::LongTerm => Some("declared_modulus_long_term"),
        }
    }
}

/// One effect of a model, with the reading of its parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Member {
    /// The effect.
    pub effect: Effect,
    /// How its parameters are read.
    pub convention: Convention,
}

impl Member {
    const fn only(effect: Effect) -> Member {
        Member {
            effect,
            convention: Convention::Only,
        }
    }
}

/// Every single-effect model fitted: each candidate effect, hysteresis in both readings of
/// the declared modulus.
pub const MEMBERS: [Member; 9] = [
    Member::only(Effect::SensorOffset),
    Member::only(Effect::PneumaticLag),
    Member::only(Effect::Leak),
    Member {
        effect: Effect::Hysteresis,
        convention: Convention::Instantaneous,
    },
    Member {
        effect: Effect::Hysteresis,
        convention: Convention::LongTerm,
    },
    Member::only(Effect::ModulusDrift),
    Member::only(Effect::FiberAngleOffset),
    Member::only(Effect::Gent),
    Member::only(Effect::FiberSlack),
];

/// Largest relaxation fraction fitted in the long-term reading (instantaneous modulus scale
/// `1 / (1 - g)` up to 1.67).
const LONG_TERM_FRACTION_MAX: f64 = 0.4;

/// Most effects in one model.
pub const MAX_EFFECTS: usize = 3;

/// Whether two members can be in one model: never one effect twice, and a long-term
/// relaxation already carries a modulus scale (with a free one the two are the same).
fn compatible(a: Member, b: Member) -> bool {
    if a.effect == b.effect {
        return false;
    }
    let long_term_and_scale = |x: Member, y: Member| {
        x.convention == Convention::LongTerm && y.effect == Effect::ModulusDrift
    };
    !(long_term_and_scale(a, b) || long_term_and_scale(b, a))
}

/// Estimated measurement noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    /// Of the pressure reading (Pa).
    pub pressure_pa: f64,
    /// Of each output, in its unit.
    pub outputs: [f64; OUTPUTS],
}

/// One candidate's fit: a model of one to [`MAX_EFFECTS`] effects.
#[derive(Clone, Debug)]
pub struct CandidateFit {
    /// The model's effects, in the order their parameters are in `theta`.
    pub members: Vec<Member>,
    /// The fitted parameter vector (the fitter's own coordinates).
    pub theta: Vec<f64>,
    /// Its parameters, by report name, with one-sigma uncertainty (all members').
    pub parameters: Vec<(&'static str, f64, f64)>,
    /// The same, member by member.
    pub member_parameters: Vec<Vec<(&'static str, f64, f64)>>,
    /// Held-out RMS per output (unnormalized), for `heldout_rms_without`.
    pub heldout_rms: RmsByOutput,
    /// Held-out RMS per output in units of the noise (`None` where not measured).
    pub heldout_output_ratio: [Option<f64>; OUTPUTS],
    /// The model's effects with these parameters.
    pub effects: Effects,
    /// Held-out RMS in units of the noise.
    pub heldout_rms_normalized: f64,
    /// BIC-style score on the held-out cycles (lower is better).
    pub score: f64,
    /// Per-sample predictions (all samples).
    pub predictions: Vec<Option<[f64; OUTPUTS]>>,
    /// Structure left in the held-out residual, in units of the noise (see
    /// [`STRUCTURE_BELOW_NOISE_RATIO`]).
    pub structure: f64,
    /// The first parameter (report name) that ended on a bound of its search range: the
    /// fit is then the edge of what the candidate can represent, not an optimum of it.
    pub at_bound: Option<&'static str>,
}

impl CandidateFit {
    /// The model's effects, by name.
    pub fn effect_names(&self) -> Vec<Effect> {
        self.members.iter().map(|m| m.effect).collect()
    }

    /// The model in words (`sensor_offset + pneumatic_lag`; a reading in brackets).
    pub fn label(&self) -> String {
        self.members
            .iter()
            .map(|m| match m.convention {
                Convention::LongTerm => format!("{} (long-term modulus)", m.effect.as_str()),
                _ => m.effect.as_str().to_string(),
            })
            .collect::<Vec<_>>()
            .join(" + ")
    }
}

/// The result of an analysis.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The report (format section 4), with the diagnosis, noise, uncertainties and ranking
    /// as extra keys.
    pub report: CalibrationReport,
    /// The effects to add to the declared actuator (default for `none` / `unexplained`).
    pub effects: Effects,
    /// The diagnosis, sentence by sentence.
    pub diagnosis: Vec<String>,
    /// The noise the residuals were judged against.
    pub noise: Noise,
    /// Nominal held-out RMS in units of the noise.
    pub heldout_rms_normalized_before: f64,
    /// Whether each sample was held out (not fitted).
    pub heldout: Vec<bool>,
    /// Nominal predictions per sample.
    pub before: Vec<Option<[f64; OUTPUTS]>>,
    /// Predictions with the identified effect (the nominal ones for `none`/`unexplained`).
    pub after: Vec<Option<[f64; OUTPUTS]>>,
    /// Every candidate fitted, best first.
    pub candidates: Vec<CandidateFit>,
}

fn measured(s: &RigSample) -> [Option<f64>; OUTPUTS] {
    [s.axial_stretch, s.radial_stretch, s.twist_rad_per_m]
}

fn check(samples: &[RigSample]) -> Result<(), CalibrateError> {
    if samples.len() < MIN_SAMPLES {
        return Err(CalibrateError::TooFewSamples { got: samples.len() });
    }
    let mut any = false;
    for (i, s) in samples.iter().enumerate() {
        let line = i + 2;
        let cols: [(&'static str, Option<f64>); 6] = [
            ("time_s", Some(s.time_s)),
            ("pressure_cmd_kpa", Some(s.pressure_cmd_pa)),
            ("pressure_kpa", s.pressure_pa),
            ("axial_stretch", s.axial_stretch),
            ("radial_stretch", s.radial_stretch),
            ("twist_rad_per_m", s.twist_rad_per_m),
        ];
        for (column, v) in cols {
            if let Some(v) = v
                && !v.is_finite()
            {
                return Err(CalibrateError::NotFinite {
                    line,
                    column,
                    value: v,
                });
            }
        }
        any |= measured(s).iter().any(Option::is_some);
        if i > 0 && s.time_s <= samples[i - 1].time_s {
            return Err(CalibrateError::TimeOrder { line });
        }
    }
    if any {
        Ok(())
    } else {
        Err(CalibrateError::NothingMeasured)
    }
}

/// Cycle index of every sample: a cycle starts where the command rises from (near) zero.
pub fn cycles(samples: &[RigSample]) -> (Vec<usize>, usize) {
    const ZERO_PA: f64 = 1e3;
    let mut out = Vec::with_capacity(samples.len());
    let (mut c, mut started, mut at_zero) = (0usize, false, true);
    for s in samples {
        if s.pressure_cmd_pa > ZERO_PA {
            if at_zero {
                if started {
                    c += 1;
                }
                started = true;
            }
            at_zero = false;
        } else {
            at_zero = true;
        }
        out.push(c);
    }
    (out, if started { c + 1 } else { 0 })
}

/// Robust standard deviation of sample-to-sample differences within holds.
fn scatter(samples: &[RigSample], value: impl Fn(&RigSample) -> Option<f64>) -> Option<f64> {
    let mut d: Vec<f64> = samples
        .windows(2)
        .filter(|w| (w[1].pressure_cmd_pa - w[0].pressure_cmd_pa).abs() < 1.0)
        .filter_map(|w| Some(value(&w[1])? - value(&w[0])?))
        .collect();
    if d.len() < 10 {
        return None;
    }
    let med = median(&mut d);
    let mut dev: Vec<f64> = d.iter().map(|x| (x - med).abs()).collect();
    Some(1.4826 * median(&mut dev) / std::f64::consts::SQRT_2)
}

/// How the gauge reads against the command: `reading = gain * c_tau + offset`, with `c_tau`
/// the command through a first-order response of time `response_time_s` (the regulator,
/// and any valve or line lag ahead of the gauge), by least squares over every sample with a
/// reading, the response time chosen on a grid; with one-sigma uncertainties. Taking the
/// response into account rather than the "settled" end of each hold keeps a gauge behind a
/// slow line from reading as an offset it does not have. `None` without a pressure column
/// or with fewer than two command levels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaugeAgreement {
    /// Reading per commanded pressure.
    pub gain: f64,
    /// Reading at zero command (Pa).
    pub offset_pa: f64,
    /// One-sigma uncertainty of `gain`.
    pub gain_sigma: f64,
    /// One-sigma uncertainty of `offset_pa` (Pa).
    pub offset_sigma_pa: f64,
    /// How long the reading takes to follow the command (s, first-order).
    pub response_time_s: f64,
    /// The readings' curvature against the command: how far a quadratic fit's middle lies
    /// off the straight line between the ends of the range (Pa), and its one sigma. A
    /// linear gauge (every sensor error of the library) has none.
    pub curvature_pa: f64,
    /// One-sigma uncertainty of `curvature_pa`.
    pub curvature_sigma_pa: f64,
}

/// Response times tried by [`gauge_agreement`] (s): 0 and 10 ms to 3 s.
fn response_grid() -> impl Iterator<Item = f64> {
    std::iter::once(0.0).chain((0..=40).map(|i| 0.01 * 300f64.powf(f64::from(i) / 40.0)))
}

/// [`GaugeAgreement`] of a data set.
pub fn gauge_agreement(samples: &[RigSample]) -> Option<GaugeAgreement> {
    let n_read = samples.iter().filter(|s| s.pressure_pa.is_some()).count();
    if n_read < 10 {
        return None;
    }
    let lagged = |tau: f64| -> Vec<f64> {
        let mut out = Vec::with_capacity(samples.len());
        let mut c = samples[0].pressure_cmd_pa;
        for (i, s) in samples.iter().enumerate() {
            if i > 0 {
                let dt = s.time_s - samples[i - 1].time_s;
                let held = samples[i - 1].pressure_cmd_pa;
                c = if tau > 0.0 {
                    held + (c - held) * (-dt / tau).exp()
                } else {
                    s.pressure_cmd_pa
                };
            }
            out.push(if tau > 0.0 { c } else { s.pressure_cmd_pa });
        }
        out
    };
    let mut best: Option<(f64, f64, Vec<f64>)> = None;
    for tau in response_grid() {
        let c = lagged(tau);
        let pts: Vec<(f64, f64)> = samples
            .iter()
            .zip(&c)
            .filter_map(|(s, c)| Some((*c, s.pressure_pa?)))
            .collect();
        let (_, _, rss) = line_fit(&pts)?;
        if best.as_ref().is_none_or(|b| rss < b.1) {
            best = Some((tau, rss, c));
        }
    }
    let (tau, _, c) = best?;
    let pts: Vec<(f64, f64)> = samples
        .iter()
        .zip(&c)
        .filter_map(|(s, c)| Some((*c, s.pressure_pa?)))
        .collect();
    let n = pts.len() as f64;
    let (gain, offset_pa, rss) = line_fit(&pts)?;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let var = rss / (n - 2.0).max(1.0);
    let (curvature_pa, curvature_sigma_pa) = curvature(&pts).unwrap_or((0.0, f64::INFINITY));
    Some(GaugeAgreement {
        gain,
        offset_pa,
        gain_sigma: (var / sxx).sqrt(),
        offset_sigma_pa: (var * (1.0 / n + mx * mx / sxx)).sqrt(),
        response_time_s: tau,
        curvature_pa,
        curvature_sigma_pa,
    })
}

/// Least-squares line `y = a x + b`: `(a, b, rss)`; `None` without spread in `x`.
fn line_fit(pts: &[(f64, f64)]) -> Option<(f64, f64, f64)> {
    let n = pts.len() as f64;
    if pts.len() < 3 {
        return None;
    }
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx <= 1e-9 * n * mx.abs().max(1.0).powi(2) {
        return None;
    }
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let a = sxy / sxx;
    let b = my - a * mx;
    let rss = pts.iter().map(|p| (p.1 - a * p.0 - b).powi(2)).sum();
    Some((a, b, rss))
}

/// The quadratic term of `y = a + b x + q x^2` as the sag at the middle of the x range
/// (`q (range / 2)^2`, Pa) and its one sigma.
fn curvature(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
    let (lo, hi) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
        (a.0.min(p.0), a.1.max(p.0))
    });
    let half = 0.5 * (hi - lo);
    if half <= 0.0 || pts.len() < 6 {
        return None;
    }
    let mid = 0.5 * (hi + lo);
    // In u = (x - mid) / half, in [-1, 1]: well conditioned.
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut aty = nalgebra::Vector3::<f64>::zeros();
    for p in pts {
        let u = (p.0 - mid) / half;
        let row = nalgebra::Vector3::new(1.0, u, u * u);
        ata += row * row.transpose();
        aty += row * p.1;
    }
    let inv = ata.try_inverse()?;
    let coef = inv * aty;
    let rss: f64 = pts
        .iter()
        .map(|p| {
            let u = (p.0 - mid) / half;
            (p.1 - coef[0] - coef[1] * u - coef[2] * u * u).powi(2)
        })
        .sum();
    let var = rss / (pts.len() as f64 - 3.0);
    Some((coef[2], (var * inv[(2, 2)]).sqrt()))
}

/// Gain difference allowed between a fitted sensor error and the gauge's agreement with
/// the command (the regulator's own sensing tolerance).
const GAUGE_GAIN_TOLERANCE: f64 = 0.02;
/// Offset difference allowed likewise (Pa).
const GAUGE_OFFSET_TOLERANCE_PA: f64 = 1e3;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Smallest noise assumed per output: the model's own interpolation error is far below.
const NOISE_FLOOR: [f64; OUTPUTS] = [2e-5, 2e-5, 2e-4];

/// Everything the residual needs, fixed before fitting.
struct Problem<'a> {
    samples: &'a [RigSample],
    history: Vec<LoadSample>,
    /// Per sample and output, 1/sigma (0 where not measured).
    weights: Vec<[f64; OUTPUTS]>,
    heldout: Vec<bool>,
    /// The declared actuator, its declared `[effects]` (the starting belief) included.
    declared: ActuatorParams,
    /// The declared effects: what every model starts from and fits on top of.
    base: Effects,
    max_pressure_pa: f64,
    nominal: StaticModel,
    /// The declared model at a grid of modulus scales, built the first time a modulus
    /// candidate needs it (`None` if it cannot be built).
    modulus_grid: OnceCell<Option<StaticModel>>,
    run_s: f64,
    /// Median time between samples (s).
    sample_interval_s: f64,
    noise: Noise,
}

impl Problem<'_> {
    /// Normalized residuals of `pred` on the fit (`heldout = false`) or held-out samples.
    fn residuals(&self, pred: &[Option<[f64; OUTPUTS]>], heldout: bool, out: &mut Vec<f64>) {
        self.residuals_weighted(pred, heldout, &self.weights, out);
    }

    /// [`Problem::residuals`] with other weights (a candidate's own noise propagation).
    fn residuals_weighted(
        &self,
        pred: &[Option<[f64; OUTPUTS]>],
        heldout: bool,
        weights: &[[f64; OUTPUTS]],
        out: &mut Vec<f64>,
    ) {
        out.clear();
        for (i, s) in self.samples.iter().enumerate() {
            if self.heldout[i] != heldout {
                continue;
            }
            let m = measured(s);
            for k in 0..OUTPUTS {
                if let Some(y) = m[k] {
                    out.push(match pred[i] {
                        Some(p) => (y - p[k]) * weights[i][k],
                        None => NO_EQUILIBRIUM_RESIDUAL,
                    });
                }
            }
        }
    }

    /// The level-by-level structure of `pred`'s held-out residual (see
    /// [`STRUCTURE_BELOW_NOISE_RATIO`]), in units of the noise.
    fn structure(&self, pred: &[Option<[f64; OUTPUTS]>], weights: &[[f64; OUTPUTS]]) -> f64 {
        // (command level in Pa, rising into it, output) -> (sum, count)
        let mut bins: BTreeMap<(i64, bool, usize), (f64, usize)> = BTreeMap::new();
        let mut rising = true;
        for (i, s) in self.samples.iter().enumerate() {
            if i > 0 {
                let prev = self.samples[i - 1].pressure_cmd_pa;
                if (s.pressure_cmd_pa - prev).abs() > 1.0 {
                    rising = s.pressure_cmd_pa > prev;
                }
            }
            if !self.heldout[i] {
                continue;
            }
            let Some(p) = pred[i] else { continue };
            for (k, y) in measured(s).iter().enumerate() {
                if let Some(y) = y {
                    let key = (s.pressure_cmd_pa.round() as i64, rising, k);
                    let e = bins.entry(key).or_insert((0.0, 0));
                    e.0 += (y - p[k]) * weights[i][k];
                    e.1 += 1;
                }
            }
        }
        let (mut sum, mut n) = (0.0, 0usize);
        for (total, count) in bins.values() {
            // A level with too few samples has a mean that is mostly noise.
            if *count >= 8 {
                let mean = total / *count as f64;
                sum += *count as f64 * mean * mean;
                n += count;
            }
        }
        if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
    }

    fn rms_by_output(&self, pred: &[Option<[f64; OUTPUTS]>], heldout: bool) -> RmsByOutput {
        let mut sum = [0.0; OUTPUTS];
        let mut n = [0usize; OUTPUTS];
        for (i, s) in self.samples.iter().enumerate() {
            if self.heldout[i] != heldout {
                continue;
            }
            let Some(p) = pred[i] else { continue };
            for (k, y) in measured(s).iter().enumerate() {
                if let Some(y) = y {
                    sum[k] += (y - p[k]).powi(2);
                    n[k] += 1;
                }
            }
        }
        let rms = |k: usize| (n[k] > 0).then(|| (sum[k] / n[k] as f64).sqrt());
        RmsByOutput {
            axial_stretch: rms(0),
            radial_stretch: rms(1),
            twist_rad_per_m: rms(2),
        }
    }

    /// Held-out RMS per output in units of the noise (with `weights`).
    fn normalized_by_output(
        &self,
        pred: &[Option<[f64; OUTPUTS]>],
        weights: &[[f64; OUTPUTS]],
    ) -> [Option<f64>; OUTPUTS] {
        let mut sum = [0.0; OUTPUTS];
        let mut n = [0usize; OUTPUTS];
        for (i, s) in self.samples.iter().enumerate() {
            if !self.heldout[i] {
                continue;
            }
            for (k, y) in measured(s).iter().enumerate() {
                if let Some(y) = y {
                    let r = match pred[i] {
                        Some(p) => (y - p[k]) * weights[i][k],
                        None => NO_EQUILIBRIUM_RESIDUAL,
                    };
                    sum[k] += r * r;
                    n[k] += 1;
                }
            }
        }
        std::array::from_fn(|k| (n[k] > 0).then(|| (sum[k] / n[k] as f64).sqrt()))
    }

    /// The declared model at the grid of modulus scales.
    fn modulus_grid(&self) -> Option<&StaticModel> {
        self.modulus_grid
            .get_or_init(|| {
                StaticModel::new(&self.declared, self.max_pressure_pa, Scales::Grid).ok()
            })
            .as_ref()
    }

    /// The static model for a candidate's effects and the modulus scale to apply on top of
    /// its tables: the nominal table, the modulus grid (for a modulus scale or drift), or a
    /// table rebuilt for a fiber-angle offset, Gent law or fiber slack.
    fn model_for<'m>(
        &'m self,
        e: &Effects,
        built: &'m mut Option<StaticModel>,
    ) -> Option<(&'m StaticModel, f64)> {
        // The nominal table and the modulus grid hold the declared (base) static effects.
        let b = &self.base;
        let static_on = e.fiber_angle_offset_rad != b.fiber_angle_offset_rad
            || e.gent_locking_jm != b.gent_locking_jm
            || e.fiber_slack_strain != b.fiber_slack_strain;
        let modulus = e.modulus_drift_per_s != 0.0 || e.modulus_scale != b.modulus_scale;
        if static_on {
            let mut p = self.declared.clone();
            p.effects = *e;
            let scales = if e.modulus_drift_per_s != 0.0 {
                Scales::Grid
            } else {
                Scales::Declared
            };
            let m = built.insert(StaticModel::new(&p, self.max_pressure_pa, scales).ok()?);
            Some((m, 1.0))
        } else if modulus {
            Some((self.modulus_grid()?, e.modulus_scale / b.modulus_scale))
        } else {
            Some((&self.nominal, 1.0))
        }
    }

    /// The exact Jacobian of [`Problem::residuals`] on the fitted samples with respect to a
    /// candidate's parameters at `t`, written into `jac`; `None` where the candidate has no
    /// exact sensitivities (see [`directions`]) or the model cannot be built.
    fn jacobian(&self, members: &[Member], t: &[f64], jac: &mut DMatrix<f64>) -> Option<()> {
        let dirs = directions(&self.base, members, t)?;
        let e = effects_of(&self.base, members, t);
        let mut built = None;
        let has_fiber = members.iter().any(|m| m.effect == Effect::FiberAngleOffset);
        let scale_moves =
            dirs.iter().any(|d| d.modulus_scale != 0.0) || e.modulus_drift_per_s != 0.0;
        let (model, extra_scale) = if has_fiber {
            // No table has both a fiber-angle sensitivity and a modulus grid.
            if scale_moves {
                return None;
            }
            let mut p = self.declared.clone();
            p.effects = e;
            let m = StaticModel::with_sensitivity(
                &p,
                self.max_pressure_pa,
                FitParameter::FiberAngleOffsetRad,
            )
            .ok()?;
            (&*built.insert(m), 1.0)
        } else if scale_moves && !static_differs(&self.base, &e) {
            // Even at the declared modulus (the start), whose table has no modulus slope.
            (
                self.modulus_grid()?,
                e.modulus_scale / self.base.modulus_scale,
            )
        } else if scale_moves {
            return None;
        } else {
            self.model_for(&e, &mut built)?
        };
        let base_scale = self.base.modulus_scale;
        let mut loads = Vec::new();
        e.effective_loads_with_sensitivities(&self.history, &mut loads);
        let mut row = 0;
        for (i, s) in self.samples.iter().enumerate() {
            if self.heldout[i] {
                continue;
            }
            let l = &loads[i];
            let point = model.point(l.load.pressure_pa, l.load.modulus_scale * extra_scale);
            // Per direction: d p_eff / d theta and d (total modulus scale) / d theta.
            let chain: Vec<(f64, f64, f64)> = dirs
                .iter()
                .map(|d| {
                    let (mut dp, mut ds) = (0.0, 0.0);
                    for q in 0..PRESTEP_PARAMETERS {
                        dp += d.prestep[q] * l.d_pressure_pa[q];
                        ds += d.prestep[q] * l.d_modulus_scale[q] * extra_scale;
                    }
                    ds += d.modulus_scale / base_scale * l.load.modulus_scale;
                    (dp, ds, d.r#static)
                })
                .collect();
            for (k, y) in measured(s).iter().enumerate() {
                if y.is_none() {
                    continue;
                }
                for (j, &(dp, ds, dt)) in chain.iter().enumerate() {
                    // A sample without equilibrium has a constant residual.
                    jac[(row, j)] = point.map_or(0.0, |pt| {
                        -self.weights[i][k]
                            * (pt.d_pressure[k] * dp
                                + pt.d_modulus_scale[k] * ds
                                + pt.d_static[k] * dt)
                    });
                }
                row += 1;
            }
        }
        (row == jac.nrows()).then_some(())
    }

    /// The weights (1/sigma) of every sample with a candidate's effects: the pressure
    /// reading's noise propagated through that candidate's own slope at its effective load
    /// (a softer modulus is steeper, so the same gauge noise moves the outputs more). The
    /// nominal weights where the candidate has no equilibrium.
    fn weights_for(&self, e: &Effects) -> Option<Vec<[f64; OUTPUTS]>> {
        let mut built = None;
        let (model, extra_scale) = self.model_for(e, &mut built)?;
        let mut loads = Vec::new();
        e.effective_loads(&self.history, &mut loads);
        Some(
            loads
                .iter()
                .enumerate()
                .map(
                    |(i, l)| match model.point(l.pressure_pa, l.modulus_scale * extra_scale) {
                        Some(pt) => weights_from(&self.noise, &pt.d_pressure),
                        None => self.weights[i],
                    },
                )
                .collect(),
        )
    }

    /// `-2 sum ln(w)` over the held-out measured values: the part of the Gaussian
    /// log-likelihood that depends on the weights, so candidates judged with their own
    /// weights stay comparable (none can win by claiming more noise).
    fn log_weight_penalty(&self, weights: &[[f64; OUTPUTS]]) -> f64 {
        let mut sum = 0.0;
        for (i, s) in self.samples.iter().enumerate() {
            if !self.heldout[i] {
                continue;
            }
            for (k, y) in measured(s).iter().enumerate() {
                if y.is_some() {
                    sum -= 2.0 * weights[i][k].ln();
                }
            }
        }
        sum
    }

    /// Predictions with a candidate's effects.
    fn predict(&self, e: &Effects) -> Option<Vec<Option<[f64; OUTPUTS]>>> {
        let mut built = None;
        let (model, extra_scale) = self.model_for(e, &mut built)?;
        let mut scratch: Vec<EffectiveLoad> = Vec::new();
        let mut out = Vec::new();
        predict(model, e, extra_scale, &self.history, &mut scratch, &mut out);
        Some(out)
    }
}

/// How one fitted parameter moves the model: coefficients of the chain
/// `d y/d theta = (d y/d p_eff)(d p_eff/d theta) + (d y/d s)(d s/d theta) + (d y/d theta)|_p`.
#[derive(Clone, Copy, Debug, Default)]
struct Direction {
    /// `d (pre-step parameter) / d theta`, indexed by [`PreStepParameter::index`].
    prestep: [f64; PRESTEP_PARAMETERS],
    /// `d (static modulus scale) / d theta`.
    modulus_scale: f64,
    /// `d (static parameter of the sensitivity table) / d theta`.
    r#static: f64,
}

/// The directions of a candidate's parameters at `t`; `None` where no exact sensitivity
/// exists (Gent's `Jm` is not a [`FitParameter`] of the model: finite differences) or is
/// not accurate enough: fiber slack's tabulated sensitivity, interpolated between
/// equilibria across the onset ramp, is off by up to 1e-2 of the column, so it too takes
/// finite differences of the exact cost.
fn directions(base: &Effects, members: &[Member], t: &[f64]) -> Option<Vec<Direction>> {
    let mut out = Vec::with_capacity(t.len());
    let mut at = 0;
    for m in members {
        let n = member_len(m.effect);
        out.extend(member_directions(base, *m, &t[at..at + n])?);
        at += n;
    }
    Some(out)
}

/// Whether `e`'s table-changing static effects (fiber angle, Gent, slack) differ from the
/// declared ones.
fn static_differs(base: &Effects, e: &Effects) -> bool {
    e.fiber_angle_offset_rad != base.fiber_angle_offset_rad
        || e.gent_locking_jm != base.gent_locking_jm
        || e.fiber_slack_strain != base.fiber_slack_strain
}

/// Number of fitted parameters of an effect.
fn member_len(effect: Effect) -> usize {
    match effect {
        Effect::SensorOffset | Effect::Hysteresis | Effect::ModulusDrift => 2,
        _ => 1,
    }
}

fn member_directions(base: &Effects, member: Member, t: &[f64]) -> Option<Vec<Direction>> {
    let effect = member.effect;
    let ln10 = std::f64::consts::LN_10;
    let pre = |p: PreStepParameter, k: f64| {
        let mut d = Direction::default();
        d.prestep[p.index()] = k;
        d
    };
    use PreStepParameter as P;
    Some(match effect {
        Effect::SensorOffset => vec![pre(P::SensorOffsetPa, 1.0), pre(P::SensorGain, 1.0)],
        Effect::PneumaticLag => vec![pre(P::LagTimeS, 10f64.powf(t[0]) * ln10)],
        Effect::Leak => vec![pre(P::LeakRatePerS, 10f64.powf(t[0]) * ln10)],
        Effect::Hysteresis => {
            let mut g = pre(P::RelaxationFraction, 1.0);
            if member.convention == Convention::LongTerm {
                // modulus_scale = base / (1 - g): the declared modulus is the relaxed one.
                g.modulus_scale = base.modulus_scale / (1.0 - t[0]).powi(2);
            }
            vec![g, pre(P::RelaxationTimeS, 10f64.powf(t[1]) * ln10)]
        }
        Effect::ModulusDrift => vec![
            Direction {
                modulus_scale: 1.0,
                ..Direction::default()
            },
            pre(P::ModulusDriftPerS, 1.0),
        ],
        Effect::FiberAngleOffset => vec![Direction {
            r#static: 1f64.to_radians(),
            ..Direction::default()
        }],
        _ => return None,
    })
}

/// How one candidate's parameters map to the model's effects.
struct Spec {
    starts: Vec<Vec<f64>>,
    bounds: Vec<lm::Bound>,
}

fn bound(lo: f64, hi: f64, step: f64) -> lm::Bound {
    lm::Bound { lo, hi, step }
}

fn spec(effect: Effect, run_s: f64, sample_interval_s: f64) -> Spec {
    // A relaxation faster than a few samples cannot be seen as one: its only trace is a
    // softer static response, which is a modulus scale (modulus_drift), not hysteresis.
    let fastest_relaxation = (3.0 * sample_interval_s).max(0.03).log10();
    let (starts, bounds) = match effect {
        Effect::SensorOffset => (
            vec![vec![0.0, 1.0]],
            vec![bound(-30e3, 30e3, 5.0), bound(0.6, 1.6, 1e-4)],
        ),
        Effect::PneumaticLag => (
            vec![vec![-1.5], vec![-0.5], vec![0.3]],
            vec![bound(-2.5, 1.5, 1e-3)],
        ),
        Effect::Leak => (
            vec![vec![-3.0], vec![-2.0], vec![-1.0]],
            vec![bound(-5.0, 0.5, 1e-3)],
        ),
        Effect::Hysteresis => (
            vec![vec![0.1, -0.5], vec![0.1, 0.5], vec![0.1, 1.5]],
            vec![
                bound(0.0, 0.6, 1e-4),
                bound(fastest_relaxation.min(2.0), 2.5, 1e-3),
            ],
        ),
        // Modulus at t = 0 (a batch softer or stiffer than declared) and its drift.
        Effect::ModulusDrift => (
            vec![vec![1.0, 0.0]],
            vec![
                bound(0.5, 2.0, 1e-4),
                bound(-0.18 / run_s, 0.22 / run_s, 1e-4 / run_s),
            ],
        ),
        Effect::FiberAngleOffset => (vec![vec![0.0]], vec![bound(-15.0, 15.0, 1e-3)]),
        Effect::Gent => (vec![vec![0.03], vec![0.3]], vec![bound(1e-3, 2.0, 1e-5)]),
        // Slack strain in percent (the model takes up to 10 %).
        Effect::FiberSlack => (
            vec![vec![0.3], vec![1.0], vec![3.0]],
            vec![bound(0.0, 9.0, 1e-3)],
        ),
        _ => (vec![], vec![]),
    };
    Spec { starts, bounds }
}

/// The model's effects for a model's parameter vector: the declared effects with each
/// member's fields replaced by its fitted values.
fn effects_of(base: &Effects, members: &[Member], t: &[f64]) -> Effects {
    let mut e = *base;
    let mut at = 0;
    for m in members {
        let n = member_len(m.effect);
        apply(&mut e, base, *m, &t[at..at + n]);
        at += n;
    }
    e
}

fn apply(e: &mut Effects, base: &Effects, member: Member, t: &[f64]) {
    let d = *e;
    *e = match member.effect {
        Effect::SensorOffset => Effects {
            sensor_offset_pa: t[0],
            sensor_gain: t[1],
            ..d
        },
        Effect::PneumaticLag => Effects {
            lag_time_s: 10f64.powf(t[0]),
            ..d
        },
        Effect::Leak => Effects {
            leak_rate_per_s: 10f64.powf(t[0]),
            ..d
        },
        Effect::Hysteresis => Effects {
            relaxation_fraction: t[0],
            relaxation_time_s: 10f64.powf(t[1]),
            modulus_scale: if member.convention == Convention::LongTerm {
                base.modulus_scale / (1.0 - t[0])
            } else {
                d.modulus_scale
            },
            ..d
        },
        Effect::ModulusDrift => Effects {
            modulus_scale: t[0],
            modulus_drift_per_s: t[1],
            ..d
        },
        Effect::FiberAngleOffset => Effects {
            fiber_angle_offset_rad: t[0].to_radians(),
            ..d
        },
        Effect::Gent => Effects {
            gent_locking_jm: Some(1.0 / t[0]),
            ..d
        },
        Effect::FiberSlack => Effects {
            fiber_slack_strain: t[0] / 100.0,
            ..d
        },
        _ => d,
    };
}

/// The report's parameters (name, value, one-sigma) from a fitted vector.
fn report_parameters(
    base: &Effects,
    member: Member,
    t: &[f64],
    s: &[f64],
) -> Vec<(&'static str, f64, f64)> {
    let ln10 = std::f64::consts::LN_10;
    match member.effect {
        Effect::SensorOffset => vec![
            ("sensor_offset_kpa", t[0] / 1e3, s[0] / 1e3),
            ("sensor_gain", t[1], s[1]),
        ],
        Effect::PneumaticLag => {
            let v = 10f64.powf(t[0]);
            vec![("lag_time_s", v, v * ln10 * s[0])]
        }
        Effect::Leak => {
            let v = 10f64.powf(t[0]);
            vec![("leak_rate_per_s", v, v * ln10 * s[0])]
        }
        Effect::Hysteresis => {
            let v = 10f64.powf(t[1]);
            let mut p = vec![
                ("relaxation_fraction", t[0], s[0]),
                ("relaxation_time_s", v, v * ln10 * s[1]),
            ];
            if member.convention == Convention::LongTerm {
                let k = base.modulus_scale / (1.0 - t[0]);
                p.push(("instantaneous_modulus_scale", k, k / (1.0 - t[0]) * s[0]));
            }
            p
        }
        Effect::ModulusDrift => vec![
            ("modulus_scale", t[0], s[0]),
            ("modulus_drift_per_s", t[1], s[1]),
        ],
        Effect::FiberAngleOffset => vec![("fiber_angle_offset_deg", t[0], s[0])],
        Effect::Gent => vec![("gent_jm", 1.0 / t[0], s[0] / (t[0] * t[0]))],
        Effect::FiberSlack => vec![("fiber_slack_strain", t[0] / 100.0, s[0] / 100.0)],
        _ => vec![],
    }
}

/// 1/sigma of each output: its own noise and the pressure reading's through `slope`.
fn weights_from(noise: &Noise, slope: &[f64; OUTPUTS]) -> [f64; OUTPUTS] {
    let mut w = [0.0; OUTPUTS];
    for k in 0..OUTPUTS {
        let var = noise.outputs[k].powi(2) + (slope[k] * noise.pressure_pa).powi(2);
        w[k] = 1.0 / var.sqrt();
    }
    w
}

fn bic(rss: f64, n: usize, k: usize) -> f64 {
    let n = n.max(1) as f64;
    n * (rss.max(1e-300) / n).ln() + k as f64 * n.ln()
}

/// Analyses one data set of the declared actuator: the nominal residual, its diagnosis,
/// every candidate fitted on the even cycles and judged on the odd ones, the choice.
/// `progress` is called before each stage.
pub fn calibrate(
    declared: &ActuatorParams,
    samples: &[RigSample],
    progress: &mut dyn FnMut(Stage),
) -> Result<Calibration, CalibrateError> {
    check(samples)?;
    let (cycle, n_cycles) = cycles(samples);
    if n_cycles < 2 {
        return Err(CalibrateError::TooFewCycles { got: n_cycles });
    }
    progress(Stage::Nominal);
    let problem = Problem::new(declared, samples, &cycle)?;
    let noise = problem.noise;
    let samples = problem.samples;
    calibrate_problem(problem, noise, samples, n_cycles, progress)
}

impl<'a> Problem<'a> {
    /// The fixed part of an analysis: history, noise, weights, held-out cycles, tables.
    fn new(
        declared: &ActuatorParams,
        samples: &'a [RigSample],
        cycle: &[usize],
    ) -> Result<Self, CalibrateError> {
        // Time from the first sample: a drift's modulus scale is the one at the start of the
        // data, whatever clock the rig's time column counts from.
        let t0 = samples[0].time_s;
        let history: Vec<LoadSample> = samples
            .iter()
            .map(|s| LoadSample {
                time_s: s.time_s - t0,
                measured_pa: s.pressure_pa.unwrap_or(s.pressure_cmd_pa),
                commanded_pa: s.pressure_cmd_pa,
            })
            .collect();
        let p_top = history
            .iter()
            .map(|h| h.measured_pa.max(h.commanded_pa))
            .fold(0.0, f64::max);
        // Effects can put more load on the wall than was measured (a relaxing modulus, a sensor
        // that reads high): tabulate beyond the data.
        let max_pressure_pa = (p_top * 1.6).max(10e3);
        let declared = declared.clone();
        let base = declared.effects;
        let nominal = StaticModel::new(&declared, max_pressure_pa, Scales::Declared)?;

        let pressure_noise = scatter(samples, |s| s.pressure_pa).unwrap_or(0.0);
        let mut output_noise = [0.0; OUTPUTS];
        for (k, n) in output_noise.iter_mut().enumerate() {
            *n = scatter(samples, |s| measured(s)[k])
                .unwrap_or(0.0)
                .max(NOISE_FLOOR[k]);
        }
        let noise = Noise {
            pressure_pa: pressure_noise,
            outputs: output_noise,
        };
        let weights: Vec<[f64; OUTPUTS]> = history
            .iter()
            .map(|h| weights_from(&noise, &nominal.slopes(h.measured_pa.max(0.0))))
            .collect();
        let run_s = (samples[samples.len() - 1].time_s - t0).max(1e-3);
        let mut dts: Vec<f64> = samples
            .windows(2)
            .map(|w| w[1].time_s - w[0].time_s)
            .collect();
        let sample_interval_s = median(&mut dts);
        Ok(Problem {
            samples,
            history,
            weights,
            heldout: cycle.iter().map(|c| c % 2 == 1).collect(),
            declared,
            base,
            max_pressure_pa,
            nominal,
            modulus_grid: OnceCell::new(),
            run_s,
            sample_interval_s,
            noise,
        })
    }
}

/// A fitted model must beat the one it extends (or the one without a member) by this much
/// on the held-out score, beyond BIC's own penalty, in units of `ln n`: an effect pays for
/// itself twice over or is not added (a spurious one fits the fitting cycles' noise and
/// gains nothing held out).
const ADD_MARGIN_LN_N: f64 = 2.0;
/// An added effect must bring the held-out RMS at least this far below the model it extends.
const ADD_GAIN: f64 = 0.95;
/// Most singles a model is extended with (best first: all of them).
const EXTEND_FROM: usize = MEMBERS.len();
/// Any output whose nominal held-out RMS is this many noises or more stands out (even when
/// the others hide it in the overall ratio): the answer is then never `none`.
pub const OUTPUT_STANDS_OUT_NOISE_RATIO: f64 = 3.0;
/// Nominal level-by-level structure (see [`STRUCTURE_BELOW_NOISE_RATIO`]) from which a
/// residual under [`NONE_BELOW_NOISE_RATIO`] is still looked at.
const NONE_STRUCTURE_NOISE_RATIO: f64 = 1.0;
/// Largest held-out RMS, in noises, left on any one output by a named model.
pub const OUTPUT_EXPLAINED_NOISE_RATIO: f64 = 3.0;

fn calibrate_problem(
    problem: Problem<'_>,
    noise: Noise,
    samples: &[RigSample],
    n_cycles: usize,
    progress: &mut dyn FnMut(Stage),
) -> Result<Calibration, CalibrateError> {
    let before = problem
        .predict(&problem.base)
        .ok_or_else(|| CalibrateError::Model("the nominal model cannot be evaluated".into()))?;
    let mut r = Vec::new();
    problem.residuals(&before, true, &mut r);
    let n_ho = r.len();
    let rss0_ho: f64 = r.iter().map(|x| x * x).sum();
    let r0 = (rss0_ho / n_ho.max(1) as f64).sqrt();
    let r0_by_output = problem.normalized_by_output(&before, &problem.weights);
    let structure_before = problem.structure(&before, &problem.weights);
    let mut diagnosis = diagnosis::describe(samples, &before, &problem.weights);
    if problem.base != Effects::default() {
        diagnosis.push(
            "the declared [effects] are the starting belief: the nominal model includes them, and every fit starts from them and replaces only the fields of the effects it names".into(),
        );
    }
    let margin = ADD_MARGIN_LN_N * (n_ho.max(2) as f64).ln();

    let gauge = gauge_agreement(samples);
    if let Some(g) = &gauge
        && nonlinear_gauge(g)
    {
        diagnosis.push(format!(
            "the gauge reads the commanded pressure along a curve ({:+.2} kPa at mid-range against a straight line, {:.0} sigma): a nonlinear gauge, which no sensor error of the library (a gain and an offset) is; no model is named",
            g.curvature_pa / 1e3,
            g.curvature_pa.abs() / g.curvature_sigma_pa.max(1e-12)
        ));
    }
    let mut fits: Vec<CandidateFit> = Vec::new();
    let mut singles: Vec<CandidateFit> = Vec::new();
    for m in MEMBERS {
        progress(Stage::Fitting(m.effect));
        let mut starts = spec(m.effect, problem.run_s, problem.sample_interval_s).starts;
        // The long-term reading from the instantaneous one's optimum only: its every step
        // visits another modulus scale (a table built for each, costly for a resolved
        // segment), and the relaxation's time is the same in both readings.
        if m.convention == Convention::LongTerm
            && let Some(inst) = singles
                .iter()
                .find(|f| f.members[0].convention == Convention::Instantaneous)
        {
            let g = inst.theta[0].clamp(0.0, LONG_TERM_FRACTION_MAX);
            starts = vec![vec![g.max(0.02), inst.theta[1]]];
        }
        let Some(f) = fit_model(&problem, &[m], starts) else {
            continue;
        };
        // Judged now (said in the diagnosis), but kept as a member for models of several:
        // an effect's fit alone is pulled off by another effect it does not model (a gauge
        // offset fitted without the lag beside it disagrees with the gauge).
        admissible(&f, gauge.as_ref(), &mut diagnosis);
        singles.push(f.clone());
        fits.push(f);
    }
    let none_score = bic(rss0_ho, n_ho, 0) + problem.log_weight_penalty(&problem.weights);
    singles.sort_by(|a, b| a.score.total_cmp(&b.score));
    // Every effect may extend a model: one hidden behind a stronger one (a leak under a
    // drift) fits to nothing alone, and shows only once the stronger one is modelled.
    let pool: Vec<&CandidateFit> = singles.iter().take(EXTEND_FROM).collect();

    // Forward selection, from the best single and from the best single the data support
    // (a sensor error the gauge does not show may be another effect in disguise, or pulled
    // off by the effect beside it): the best addition while it pays. The better end wins.
    let mut starts_at: Vec<CandidateFit> = pool.first().map(|f| (*f).clone()).into_iter().collect();
    if let Some(f) = pool
        .iter()
        .filter(|f| f.score < none_score)
        .find(|f| admissible(f, gauge.as_ref(), &mut Vec::new()))
        && !starts_at.iter().any(|g| same_model(&g.members, &f.members))
    {
        starts_at.push((*f).clone());
    }
    let mut ends: Vec<CandidateFit> = Vec::new();
    for start in starts_at {
        let mut cur = start;
        loop {
            if cur.members.len() >= MAX_EFFECTS || leaves_only_noise(&cur) {
                break;
            }
            progress(Stage::Combining(cur.members.len() + 1));
            let mut best: Option<(CandidateFit, bool)> = None;
            for add in &pool {
                let m = add.members[0];
                if !cur.members.iter().all(|c| compatible(*c, m)) {
                    continue;
                }
                let mut members = cur.members.clone();
                members.push(m);
                let known = fits
                    .iter()
                    .find(|f| same_model(&f.members, &members))
                    .cloned();
                let f = match known {
                    Some(f) => f,
                    None => {
                        // From the two fits' values, and from the added effect's own middle
                        // start (its fit alone may be pulled far off by what it does not
                        // model).
                        let own = &spec(m.effect, problem.run_s, problem.sample_interval_s).starts;
                        let starts: Vec<Vec<f64>> = [add.theta.clone(), own[own.len() / 2].clone()]
                            .into_iter()
                            .map(|t| cur.theta.iter().chain(&t).copied().collect())
                            .collect();
                        let Some(f) = fit_model(&problem, &members, starts) else {
                            continue;
                        };
                        fits.push(f.clone());
                        f
                    }
                };
                // An addition the data support before one that needs what they do not show.
                let ok = admissible(&f, gauge.as_ref(), &mut Vec::new());
                let better = match &best {
                    None => true,
                    Some((b, b_ok)) => (ok && !b_ok) || (ok == *b_ok && f.score < b.score),
                };
                if better {
                    best = Some((f, ok));
                }
            }
            match best.map(|b| b.0) {
                Some(b)
                    if b.score < cur.score - margin
                        && b.heldout_rms_normalized <= ADD_GAIN * cur.heldout_rms_normalized =>
                {
                    cur = b;
                }
                _ => break,
            }
        }
        ends.push(cur);
    }
    // The admissible end with the best score, else the best end.
    ends.sort_by(|a, b| {
        let (oa, ob) = (
            admissible(a, gauge.as_ref(), &mut Vec::new()),
            admissible(b, gauge.as_ref(), &mut Vec::new()),
        );
        ob.cmp(&oa).then(a.score.total_cmp(&b.score))
    });
    let mut current: Option<CandidateFit> = ends.into_iter().next();

    // The model searched for may sit on an edge or need a gauge error the readings do not
    // show: then the best model that does not.
    if let Some(cur) = &current
        && !admissible(cur, gauge.as_ref(), &mut Vec::new())
    {
        let mut ok: Vec<&CandidateFit> = fits
            .iter()
            .filter(|f| admissible(f, gauge.as_ref(), &mut Vec::new()))
            .collect();
        ok.sort_by(|a, b| a.score.total_cmp(&b.score));
        current = ok.first().map(|f| (*f).clone());
    }

    // Backward elimination: drop a member the others do without, and measure what each
    // member contributes (the model refitted without it).
    let mut without: Vec<(Member, CandidateFit)> = Vec::new();
    while let Some(cur) = current.clone() {
        without.clear();
        if cur.members.len() < 2 {
            break;
        }
        progress(Stage::Combining(cur.members.len() - 1));
        for (i, m) in cur.members.iter().enumerate() {
            let rest: Vec<Member> = cur
                .members
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, m)| *m)
                .collect();
            let known = fits.iter().find(|f| same_model(&f.members, &rest)).cloned();
            let sub = known.or_else(|| {
                let start = theta_without(&cur, i);
                let f = fit_model(&problem, &rest, vec![start])?;
                fits.push(f.clone());
                Some(f)
            });
            if let Some(sub) = sub {
                without.push((*m, sub));
            }
        }
        // A member stays only if it pays as an addition would: the score margin and 5 %
        // of the held-out RMS.
        let weakest = without
            .iter()
            .filter(|(_, sub)| {
                sub.score - margin <= cur.score
                    || sub.heldout_rms_normalized * ADD_GAIN <= cur.heldout_rms_normalized
            })
            .min_by(|a, b| a.1.score.total_cmp(&b.1.score));
        match weakest {
            Some((m, sub)) => {
                diagnosis.push(format!(
                    "{} dropped from {}: the model without it scores as well held out",
                    m.effect.as_str(),
                    cur.label()
                ));
                current = Some(sub.clone());
            }
            None => break,
        }
    }

    let stands_out = r0_by_output
        .iter()
        .flatten()
        .any(|r| *r >= OUTPUT_STANDS_OUT_NOISE_RATIO);
    let quiet =
        r0 < NONE_BELOW_NOISE_RATIO && !stands_out && structure_before < NONE_STRUCTURE_NOISE_RATIO;
    let mut chosen: Option<CandidateFit> = None;
    let mut found: Option<CandidateFit> = None;
    if !quiet {
        if let Some(c) = &current {
            let worst_output = c
                .heldout_output_ratio
                .iter()
                .flatten()
                .fold(0.0, |a: f64, b| a.max(*b));
            let explained = c.score < none_score
                && c.heldout_rms_normalized <= EXPLAINED_BELOW_NOISE_RATIO
                && c.heldout_rms_normalized <= MATERIAL_GAIN * r0
                && c.structure <= STRUCTURE_BELOW_NOISE_RATIO
                && worst_output <= OUTPUT_EXPLAINED_NOISE_RATIO;
            if explained {
                chosen = Some(c.clone());
            } else {
                if c.heldout_rms_normalized <= EXPLAINED_BELOW_NOISE_RATIO
                    && c.structure > STRUCTURE_BELOW_NOISE_RATIO
                {
                    diagnosis.push(format!(
                        "{} would bring the held-out residual to {:.2} x noise, but what remains still depends on the pressure level and loading direction ({:.2} x noise between levels): not taken",
                        c.label(),
                        c.heldout_rms_normalized,
                        c.structure
                    ));
                } else if worst_output > OUTPUT_EXPLAINED_NOISE_RATIO {
                    diagnosis.push(format!(
                        "{} leaves {worst_output:.2} x noise on one output held out: not taken",
                        c.label()
                    ));
                }
                if c.heldout_rms_normalized <= MATERIAL_GAIN * r0 {
                    found = Some(c.clone());
                }
            }
        }
        if chosen.is_none() {
            diagnosis.push(format!(
                "unexplained: the nominal held-out residual is {r0:.2} x noise (by output {}); no model of up to {MAX_EFFECTS} effects of the library brings it within the noise",
                ratios_text(&r0_by_output)
            ));
        }
    } else if current.is_some() && r0 >= 1.0 {
        diagnosis.push(format!(
            "none: the nominal held-out residual is {r0:.2} x noise (by output {}), within what the noise explains",
            ratios_text(&r0_by_output)
        ));
    }
    let identified = match (&chosen, quiet) {
        (_, true) => Effect::None,
        (Some(c), _) if c.members.len() == 1 => c.members[0].effect,
        (Some(_), _) => Effect::Combined,
        (None, _) => Effect::Unexplained,
    };
    let after = chosen
        .as_ref()
        .map_or_else(|| before.clone(), |c| c.predictions.clone());

    // Dedupe (a model can be reached twice) and rank.
    let mut ranked: Vec<CandidateFit> = Vec::new();
    for f in fits {
        if !ranked.iter().any(|g| same_model(&g.members, &f.members)) {
            ranked.push(f);
        }
    }
    ranked.sort_by(|a, b| a.score.total_cmp(&b.score));

    let mut report = CalibrationReport::new_v2();
    report.identified_effect = identified;
    let listed = chosen.as_ref().or(found.as_ref());
    if let Some(c) = listed {
        let mut entries: Vec<(f64, IdentifiedEffect)> = Vec::new();
        for (i, m) in c.members.iter().enumerate() {
            let params = &c.member_parameters[i];
            let (rise, rms_without) = if c.members.len() == 1 {
                (r0, report_rms(&problem, &before))
            } else {
                without
                    .iter()
                    .find(|(w, _)| w == m)
                    .map_or((f64::INFINITY, RmsByOutput::default()), |(_, sub)| {
                        (sub.heldout_rms_normalized, sub.heldout_rms)
                    })
            };
            let mut extra = BTreeMap::new();
            if let Some(conv) = m.convention.as_str() {
                extra.insert("convention".into(), serde_json::json!(conv));
            }
            if let Some(text) = convention_note(m.effect) {
                extra.insert("convention_note".into(), serde_json::json!(text));
            }
            entries.push((
                rise,
                IdentifiedEffect {
                    effect: m.effect,
                    parameters: params
                        .iter()
                        .map(|(n, v, _)| ((*n).to_string(), *v))
                        .collect(),
                    standard_errors: params
                        .iter()
                        .filter(|(_, _, s)| s.is_finite())
                        .map(|(n, _, s)| ((*n).to_string(), *s))
                        .collect(),
                    heldout_rms_without: rms_without,
                    extra,
                },
            ));
        }
        // Strongest first: the largest held-out RMS without it.
        entries.sort_by(|a, b| b.0.total_cmp(&a.0));
        report.identified_effects = Some(entries.into_iter().map(|(_, e)| e).collect());
    }
    if let Some(c) = listed {
        for (name, v, _) in &c.parameters {
            report.parameters.insert((*name).to_string(), *v);
        }
        let unc: serde_json::Map<String, serde_json::Value> = c
            .parameters
            .iter()
            .filter(|(_, _, s)| s.is_finite())
            .map(|(n, _, s)| ((*n).to_string(), serde_json::json!(s)))
            .collect();
        report
            .extra
            .insert("parameter_uncertainty".into(), unc.into());
    }
    report.noise = Some(RmsByOutput {
        axial_stretch: Some(noise.outputs[0]),
        radial_stretch: Some(noise.outputs[1]),
        twist_rad_per_m: Some(noise.outputs[2]),
    });
    report.rms_before = problem.rms_by_output(&before, false);
    report.rms_after = problem.rms_by_output(&after, false);
    report.heldout_rms_before = problem.rms_by_output(&before, true);
    report.heldout_rms_after = problem.rms_by_output(&after, true);
    report.candidates = ranked
        .iter()
        .map(|f| {
            let mut extra = BTreeMap::new();
            let params: serde_json::Map<String, serde_json::Value> = f
                .parameters
                .iter()
                .map(|(n, v, _)| ((*n).to_string(), serde_json::json!(v)))
                .collect();
            extra.insert("parameters".into(), params.into());
            extra.insert(
                "heldout_rms_noise_ratio".into(),
                serde_json::json!(f.heldout_rms_normalized),
            );
            let conventions: serde_json::Map<String, serde_json::Value> = f
                .members
                .iter()
                .filter_map(|m| {
                    Some((
                        m.effect.as_str().to_string(),
                        serde_json::json!(m.convention.as_str()?),
                    ))
                })
                .collect();
            if !conventions.is_empty() {
                extra.insert("conventions".into(), conventions.into());
            }
            Candidate {
                effect: (f.members.len() == 1).then(|| f.members[0].effect),
                effects: f.effect_names(),
                heldout_rms_normalized: f.heldout_rms_normalized / r0.max(1e-12),
                bic: f.score,
                extra,
            }
        })
        .collect();
    if let Some(g) = &gauge {
        report.extra.insert(
            "gauge_against_command".into(),
            serde_json::json!({
                "gain": g.gain,
                "offset_kpa": g.offset_pa / 1e3,
                "response_time_s": g.response_time_s,
                "curvature_kpa": g.curvature_pa / 1e3,
                "curvature_sigma_kpa": g.curvature_sigma_pa / 1e3,
            }),
        );
    }
    report.extra.insert(
        "pressure_noise_kpa".into(),
        serde_json::json!(noise.pressure_pa / 1e3),
    );
    report.extra.insert(
        "heldout_rms_noise_ratio_before".into(),
        serde_json::json!(r0),
    );
    report.extra.insert(
        "heldout_rms_noise_ratio_by_output_before".into(),
        ratios_json(&r0_by_output),
    );
    if let Some(c) = listed {
        report.extra.insert(
            "heldout_rms_noise_ratio_after".into(),
            serde_json::json!(c.heldout_rms_normalized),
        );
        report.extra.insert(
            "heldout_rms_noise_ratio_by_output_after".into(),
            ratios_json(&c.heldout_output_ratio),
        );
    }
    if problem.base != Effects::default() {
        report.extra.insert(
            "declared_effects".into(),
            serde_json::json!("kept: the starting belief, fitted on top"),
        );
    }
    report
        .extra
        .insert("none_bic".into(), serde_json::json!(none_score));
    report.extra.insert(
        "heldout_structure_noise_ratio".into(),
        serde_json::json!({
            "before": structure_before,
            "best_candidate": current.as_ref().map(|c| c.structure),
            "limit": STRUCTURE_BELOW_NOISE_RATIO,
        }),
    );
    report
        .extra
        .insert("diagnosis".into(), serde_json::json!(diagnosis));
    report.extra.insert(
        "cycles".into(),
        serde_json::json!({ "total": n_cycles, "fitted": "even (0, 2, ...)", "held_out": "odd (1, 3, ...)" }),
    );
    let effects = chosen.as_ref().map_or(problem.base, |c| c.effects);
    Ok(Calibration {
        report,
        effects,
        diagnosis,
        noise,
        heldout_rms_normalized_before: r0,
        heldout: problem.heldout.clone(),
        before,
        after,
        candidates: ranked,
    })
}

/// What the data cannot tell apart for an effect, said in the report.
fn convention_note(effect: Effect) -> Option<&'static str> {
    match effect {
        Effect::SensorOffset => Some(
            "the gauge is taken ahead of any lag (at the regulator's manifold); a gauge at the actuator behind a line lag reads the same once settled, and its lag then shows only between the command and the reading, which the model takes as measured",
        ),
        Effect::PneumaticLag => Some(
            "a lag between the gauge and the actuator (the supply line): the outputs lag the reading; a lag the gauge itself sees (a slow valve or regulator) needs no model term, the model takes the reading as measured",
        ),
        _ => None,
    }
}

fn ratios_text(r: &[Option<f64>; OUTPUTS]) -> String {
    let names = ["axial", "radial", "twist"];
    let parts: Vec<String> = r
        .iter()
        .zip(names)
        .filter_map(|(v, n)| Some(format!("{n} {:.2}", (*v)?)))
        .collect();
    parts.join(", ")
}

fn ratios_json(r: &[Option<f64>; OUTPUTS]) -> serde_json::Value {
    serde_json::json!({
        "axial_stretch": r[0],
        "radial_stretch": r[1],
        "twist_rad_per_m": r[2],
    })
}

fn report_rms(problem: &Problem<'_>, pred: &[Option<[f64; OUTPUTS]>]) -> RmsByOutput {
    problem.rms_by_output(pred, true)
}

/// A model whose held-out residual is this close to the noise overall is not extended.
const EXTEND_ABOVE_NOISE_RATIO: f64 = 1.15;
/// Nor one whose every output is within this many noises.
const EXTEND_ABOVE_OUTPUT_NOISE_RATIO: f64 = 1.5;

/// Whether a model leaves nothing for another effect to explain: its held-out residual is
/// noise, overall and on every output (extending it could only fit the noise, and costs a
/// joint fit per effect).
fn leaves_only_noise(f: &CandidateFit) -> bool {
    f.heldout_rms_normalized <= EXTEND_ABOVE_NOISE_RATIO
        && f.structure <= STRUCTURE_BELOW_NOISE_RATIO
        && f.heldout_output_ratio
            .iter()
            .flatten()
            .all(|r| *r <= EXTEND_ABOVE_OUTPUT_NOISE_RATIO)
}

/// Whether two member lists are the same model (in any order).
fn same_model(a: &[Member], b: &[Member]) -> bool {
    a.len() == b.len() && a.iter().all(|m| b.contains(m))
}

/// `fit.theta` without member `i`'s slice.
fn theta_without(fit: &CandidateFit, i: usize) -> Vec<f64> {
    let mut out = Vec::new();
    let mut at = 0;
    for (j, m) in fit.members.iter().enumerate() {
        let n = member_len(m.effect);
        if j != i {
            out.extend_from_slice(&fit.theta[at..at + n]);
        }
        at += n;
    }
    out
}

/// Whether a fit is a model's optimum the data support: no parameter on the edge of its
/// range, and a sensor error the gauge's settled readings show. Says why not.
fn admissible(
    f: &CandidateFit,
    gauge: Option<&GaugeAgreement>,
    diagnosis: &mut Vec<String>,
) -> bool {
    if let Some(name) = f.at_bound {
        let why = if f.members.iter().any(|m| m.effect == Effect::Hysteresis) {
            " (a relaxation faster than three samples looks only like a static modulus change)"
        } else {
            ""
        };
        if f.members.len() == 1 {
            diagnosis.push(format!(
                "{} set aside: its best fit puts {name} on the edge of its search range, not at an optimum{why}",
                f.label()
            ));
        }
        return false;
    }
    // The gauge sits at the manifold and the regulator settles it on the command: a sensor
    // error shows as a reading off the command. A fit that needs a gain or offset the
    // readings do not show is another effect in disguise (for stiff fibers a modulus scale
    // acts exactly as a gain on the pressure).
    if let Some(g) = gauge
        && nonlinear_gauge(g)
    {
        // Every model reads the gauge as linear; with a curved one, whatever fits is
        // compensating for an effect outside the library.
        return false;
    }
    if f.members.iter().any(|m| m.effect == Effect::SensorOffset)
        && let Some(g) = gauge
    {
        let gain = f.effects.sensor_gain;
        let off = f.effects.sensor_offset_pa;
        if (gain - g.gain).abs() > GAUGE_GAIN_TOLERANCE + 3.0 * g.gain_sigma
            || (off - g.offset_pa).abs() > GAUGE_OFFSET_TOLERANCE_PA + 3.0 * g.offset_sigma_pa
        {
            if f.members.len() == 1 {
                diagnosis.push(format!(
                    "sensor_offset set aside: its fit (gain {gain:.3}, offset {:.2} kPa) disagrees with the gauge's settled readings against the command (gain {:.3}, offset {:.2} kPa)",
                    off / 1e3,
                    g.gain,
                    g.offset_pa / 1e3
                ));
            }
            return false;
        }
    }
    true
}

/// Smallest curvature of the readings against the command taken as a nonlinear gauge (Pa),
/// also at least [`CURVED_SIGMAS`] standard errors.
const CURVED_GAUGE_PA: f64 = 300.0;
const CURVED_SIGMAS: f64 = 8.0;

/// Whether the gauge reads the commanded pressure along a curve (outside the library: its
/// sensor error is a gain and an offset).
fn nonlinear_gauge(g: &GaugeAgreement) -> bool {
    g.curvature_pa.abs() > CURVED_GAUGE_PA.max(CURVED_SIGMAS * g.curvature_sigma_pa)
}

/// Whether a model's parameters all have exact sensitivities here (see [`directions`] and
/// [`Problem::jacobian`]).
fn exact_jacobian(members: &[Member]) -> bool {
    let has = |e: Effect| members.iter().any(|m| m.effect == e);
    let scale =
        has(Effect::ModulusDrift) || members.iter().any(|m| m.convention == Convention::LongTerm);
    !(has(Effect::Gent) || has(Effect::FiberSlack) || (has(Effect::FiberAngleOffset) && scale))
}

/// Fits a model (its members' parameters jointly) from each of `starts`, keeps the best,
/// and judges it on the held-out cycles.
fn fit_model(
    problem: &Problem<'_>,
    members: &[Member],
    mut starts: Vec<Vec<f64>>,
) -> Option<CandidateFit> {
    let mut bounds = Vec::new();
    for m in members {
        let mut b = spec(m.effect, problem.run_s, problem.sample_interval_s).bounds;
        if m.convention == Convention::LongTerm {
            // The wall at most 1.67 x stiffer at the instant of loading than declared (a
            // relaxation of 40 % of it): beyond, the modulus grid's tables would cost more
            // than any data set here needs.
            b[0].hi = LONG_TERM_FRACTION_MAX;
        }
        bounds.extend(b);
    }
    let k = bounds.len();
    starts.retain(|s| s.len() == k);
    // Starts inside the bounds (a refit from a neighbour's optimum can sit on an edge).
    for s in &mut starts {
        for (x, b) in s.iter_mut().zip(&bounds) {
            *x = x.clamp(b.lo, b.hi);
        }
    }
    let base = problem.base;
    let mut best: Option<lm::Fit> = None;
    let mut scratch = Vec::new();
    // Static candidates rebuild the model's table at every evaluation: start them only from
    // the best of their starting points (one evaluation each).
    let is_static = members.iter().any(|m| {
        matches!(
            m.effect,
            Effect::FiberAngleOffset | Effect::Gent | Effect::FiberSlack
        )
    });
    if is_static && starts.len() > 1 {
        let cost = |t: &[f64]| {
            let mut r = Vec::new();
            problem
                .predict(&effects_of(&base, members, t))
                .map_or(f64::INFINITY, |pred| {
                    problem.residuals(&pred, false, &mut r);
                    r.iter().map(|x| x * x).sum()
                })
        };
        starts.sort_by(|a, b| cost(a).total_cmp(&cost(b)));
        starts.truncate(1);
    }
    let exact = exact_jacobian(members);
    // (80 steps for joint fits changed no fitted value on the independent sets: converged.)
    let iterations = 30;
    for start in &starts {
        let residuals = |t: &[f64]| {
            let pred = problem.predict(&effects_of(&base, members, t))?;
            let mut r = Vec::new();
            problem.residuals(&pred, false, &mut r);
            Some(r)
        };
        // Exact sensitivities where the model has them; finite differences otherwise.
        let fit = if exact {
            lm::minimise_with_jacobian(start, &bounds, iterations, residuals, |t, jac| {
                problem.jacobian(members, t, jac)
            })
        } else {
            lm::minimise(start, &bounds, iterations, residuals)
        };
        if let Some(f) = fit
            && best.as_ref().is_none_or(|b| f.cost < b.cost)
        {
            best = Some(f);
        }
    }
    let fit = best?;
    let effects = effects_of(&base, members, &fit.theta);
    let predictions = problem.predict(&effects)?;
    // Judged on the held-out cycles with its own noise propagation.
    let weights = problem.weights_for(&effects)?;
    problem.residuals_weighted(&predictions, true, &weights, &mut scratch);
    let n = scratch.len();
    let rss: f64 = scratch.iter().map(|x| x * x).sum();
    let mut member_parameters = Vec::new();
    let mut at = 0;
    for m in members {
        let n = member_len(m.effect);
        member_parameters.push(report_parameters(
            &base,
            *m,
            &fit.theta[at..at + n],
            &fit.sigma[at..at + n],
        ));
        at += n;
    }
    let parameters: Vec<(&'static str, f64, f64)> =
        member_parameters.iter().flatten().copied().collect();
    // The first parameter on a bound, by report name (one name per fitted coordinate but
    // for the long-term reading's derived scale, which comes last).
    let names: Vec<&'static str> = member_parameters
        .iter()
        .flat_map(|p| {
            p.iter()
                .map(|x| x.0)
                .filter(|n| *n != "instantaneous_modulus_scale")
        })
        .collect();
    let at_bound = fit
        .theta
        .iter()
        .zip(&bounds)
        .zip(names)
        .find(|((t, b), _)| {
            let tol = 1e-6 * (b.hi - b.lo);
            *t - b.lo < tol || b.hi - *t < tol
        })
        .map(|(_, name)| name);
    Some(CandidateFit {
        members: members.to_vec(),
        theta: fit.theta.clone(),
        heldout_rms: problem.rms_by_output(&predictions, true),
        heldout_output_ratio: problem.normalized_by_output(&predictions, &weights),
        parameters,
        member_parameters,
        effects,
        heldout_rms_normalized: (rss / n.max(1) as f64).sqrt(),
        score: bic(rss, n, k) + problem.log_weight_penalty(&weights),
        structure: problem.structure(&predictions, &weights),
        at_bound,
        predictions,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{Protocol, SynthNoise, generate};

    /// A gauge reading 5 % high and 2 kPa over the command at settled holds is measured as
    /// such; without a pressure column there is nothing to measure.
    #[test]
    fn the_gauge_agreement_recovers_a_reading_gain_and_offset() {
        let declared = softworm_formats::parse_actuator(include_str!(
            "../../../config/actuators/paper-alpha-30.toml"
        ))
        .unwrap()
        .params;
        let truth = Effects {
            sensor_gain: 1.05,
            sensor_offset_pa: 2e3,
            ..Effects::default()
        };
        let samples = generate(
            &declared,
            &truth,
            &Protocol::stepped(50e3),
            &SynthNoise::default(),
            3,
        )
        .unwrap();
        let g = gauge_agreement(&samples).unwrap();
        assert!((g.gain - 1.05).abs() < 3.0 * g.gain_sigma + 1e-3, "{g:?}");
        assert!(
            (g.offset_pa - 2e3).abs() < 3.0 * g.offset_sigma_pa + 30.0,
            "{g:?}"
        );
        let unread: Vec<RigSample> = samples
            .iter()
            .map(|s| RigSample {
                pressure_pa: None,
                ..*s
            })
            .collect();
        assert!(gauge_agreement(&unread).is_none());
    }

    /// The exact Jacobian of every candidate against central differences of the residuals,
    /// on a synthetic folder (uniform and plugged ends), at parameters away from the
    /// nominal ones. Gent and fiber slack take finite differences: `jacobian` must say so
    /// (`None`).
    #[test]
    fn the_exact_jacobian_matches_central_differences_for_every_candidate() {
        let actuators = [
            (
                include_str!("../../../config/actuators/paper-alpha-30.toml"),
                50e3,
            ),
            (
                include_str!("../../../config/actuators/worm-twister.toml"),
                80e3,
            ),
            (
                include_str!("../../../config/actuators/worm-rear-anchor.toml"),
                110e3,
            ),
        ];
        for (text, max_pa) in actuators {
            let declared = softworm_formats::parse_actuator(text).unwrap().params;
            let truth = Effects {
                relaxation_fraction: 0.15,
                relaxation_time_s: 1.2,
                ..Effects::default()
            };
            let protocol = Protocol {
                cycles: 2,
                ..Protocol::stepped(max_pa)
            };
            let samples =
                generate(&declared, &truth, &protocol, &SynthNoise::default(), 5).unwrap();
            let (cycle, _) = cycles(&samples);
            let problem = Problem::new(&declared, &samples, &cycle).unwrap();
            let run_s = problem.run_s;
            let one = |e| vec![Member::only(e)];
            let long_term = Member {
                effect: Effect::Hysteresis,
                convention: Convention::LongTerm,
            };
            let at: Vec<(Vec<Member>, Vec<f64>)> = vec![
                (one(Effect::SensorOffset), vec![1.2e3, 1.03]),
                (one(Effect::PneumaticLag), vec![0.4f64.log10()]),
                (one(Effect::Leak), vec![0.03f64.log10()]),
                (one(Effect::Hysteresis), vec![0.12, 0.9f64.log10()]),
                (vec![long_term], vec![0.12, 0.9f64.log10()]),
                (one(Effect::ModulusDrift), vec![0.9, 0.05 / run_s]),
                (one(Effect::FiberAngleOffset), vec![2.5]),
                (one(Effect::Gent), vec![0.3]),
                (one(Effect::FiberSlack), vec![1.5]),
                // Models of several effects: the pre-step's chain with a modulus grid, and a
                // fiber-angle table with the pre-step's.
                (
                    vec![
                        Member::only(Effect::SensorOffset),
                        Member::only(Effect::PneumaticLag),
                        Member::only(Effect::ModulusDrift),
                    ],
                    vec![1.2e3, 1.03, 0.4f64.log10(), 0.9, 0.05 / run_s],
                ),
                (
                    vec![
                        Member::only(Effect::Leak),
                        long_term,
                        Member::only(Effect::SensorOffset),
                    ],
                    vec![0.03f64.log10(), 0.12, 0.9f64.log10(), 1.2e3, 1.03],
                ),
                (
                    vec![
                        Member::only(Effect::FiberAngleOffset),
                        Member::only(Effect::Hysteresis),
                    ],
                    vec![2.5, 0.12, 0.9f64.log10()],
                ),
            ];
            // At the chosen parameters and at every candidate's starting points.
            let starts = MEMBERS.iter().flat_map(|m| {
                spec(m.effect, run_s, problem.sample_interval_s)
                    .starts
                    .into_iter()
                    .map(move |mut t| {
                        // A zero offset puts every reading of exactly 0 on the kink of the
                        // clamp at zero pressure (one-sided derivative): step off it.
                        if m.effect == Effect::SensorOffset {
                            t[0] += 1.85;
                        }
                        (vec![*m], t)
                    })
            });
            let all: Vec<(Vec<Member>, Vec<f64>)> = at.iter().cloned().chain(starts).collect();
            let base = problem.base;
            for (members, t) in all {
                let name = members
                    .iter()
                    .map(|m| format!("{:?}", m))
                    .collect::<Vec<_>>()
                    .join("+");
                let r = {
                    let pred = problem.predict(&effects_of(&base, &members, &t)).unwrap();
                    let mut r = Vec::new();
                    problem.residuals(&pred, false, &mut r);
                    r
                };
                let mut exact = DMatrix::zeros(r.len(), t.len());
                if !exact_jacobian(&members) {
                    assert!(problem.jacobian(&members, &t, &mut exact).is_none());
                    continue;
                }
                problem.jacobian(&members, &t, &mut exact).unwrap();
                let bounds: Vec<lm::Bound> = members
                    .iter()
                    .flat_map(|m| spec(m.effect, run_s, problem.sample_interval_s).bounds)
                    .collect();
                for j in 0..t.len() {
                    let step = bounds[j].step;
                    let h = if t[j] == 0.0 { step } else { 1e-5 * t[j].abs() };
                    let side = |sign: f64| {
                        let mut tt = t.clone();
                        tt[j] += sign * h;
                        let pred = problem.predict(&effects_of(&base, &members, &tt)).unwrap();
                        let mut r = Vec::new();
                        problem.residuals(&pred, false, &mut r);
                        r
                    };
                    let (up, down) = (side(1.0), side(-1.0));
                    let fd: Vec<f64> = up
                        .iter()
                        .zip(&down)
                        .map(|(a, b)| (a - b) / (2.0 * h))
                        .collect();
                    // Relative to the column's size: entries near zero have no relative
                    // accuracy of their own.
                    let size = fd.iter().map(|x| x * x).sum::<f64>().sqrt();
                    let err = (0..fd.len())
                        .map(|i| (exact[(i, j)] - fd[i]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    eprintln!("{name} col {j}: {:.2e} (size {size:.2e})", err / size);
                    assert!(size > 0.0, "{name} column {j} is zero");
                    assert!(
                        err / size < 1e-4,
                        "{name} column {j}: relative error {:.2e}",
                        err / size
                    );
                }
            }
        }
    }
}
