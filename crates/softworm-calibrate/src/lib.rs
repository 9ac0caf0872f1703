//! Calibration against measured data: where the nominal model and the rig disagree, which
//! physical effect the model lacks, that effect fitted, and the error before and after.
//!
//! **Owns**: the nominal model's residual per output ([`calibrate`]), the noise it is judged
//! against (estimated from the data: sample-to-sample scatter within holds, with the pressure
//! sensor's noise propagated through the model's slope, so steep responses are not mistaken
//! for misfit), the diagnosis of the residual's structure in words ([`diagnosis`]), fitting
//! each candidate effect of [`softworm_model::Effects`] by Levenberg-Marquardt ([`lm`]),
//! choosing among them on held-out cycles with a BIC-style penalty, the report
//! (format section 4, [`softworm_formats::CalibrationReport`]) and its Markdown form
//! ([`markdown`]), and a generator of labelled data sets for tests ([`synth`]).
//!
//! **Sensitivities**: every candidate but Gent and fiber slack is fitted with its exact
//! Jacobian, the chain
//! `d y/d theta = (d y/d p_eff)(d p_eff/d theta) + (d y/d s)(d s/d theta) + (d y/d theta)|_p`:
//! the pre-step's derivatives from
//! [`softworm_model::Effects::effective_loads_with_sensitivities`], the path's pressure slope,
//! the modulus grid's slope and the tabulated fiber-angle sensitivity from [`eval`]. Gent's
//! `Jm` is not a [`softworm_model::FitParameter`] of the model, and the slack's tabulated
//! sensitivity is off by up to 1e-2 across the fibers' onset ramp (interpolated between
//! equilibria), so these two keep forward differences ([`lm::minimise`]), one table build
//! per step.
//!
//! **Choosing**: each fitted candidate is judged on the held-out cycles with its own noise
//! propagation (the gauge's noise through its own slope) and the likelihood term of those
//! weights, so a softer candidate cannot win by claiming more noise. The best candidate is
//! named only if it beats `none` on that score, brings the held-out RMS within
//! [`EXPLAINED_BELOW_NOISE_RATIO`] of the noise and below 0.85 of the nominal's, and leaves
//! no level-by-level structure ([`STRUCTURE_BELOW_NOISE_RATIO`]); otherwise `unexplained`.
//! Set aside before that: a fit with a parameter on the edge of its range (for hysteresis:
//! relaxation faster than three samples, which looks only like a static modulus change),
//! and a sensor offset or gain that the gauge's settled readings against the command do not
//! show ([`gauge_agreement`]; for stiff fibers a modulus scale acts as a gain).
//!
//! Time is taken from the first sample, so a drift's `modulus_scale` is the modulus at the
//! start of the data (a batch of elastomer softer than declared is `modulus_drift` with
//! `modulus_scale` below 1 and no drift).
//!
//! **Must not touch**: files, clocks, terminals, threads (the CLI reads the folder, shows
//! progress and writes the outputs), and the model's physics (it uses
//! [`softworm_model::Effects`], it does not redefine them).

pub mod diagnosis;
pub mod eval;
pub mod lm;
pub mod markdown;
pub mod synth;

use eval::{OUTPUTS, Scales, StaticModel, predict};
use nalgebra::DMatrix;
use softworm_formats::{CalibrationReport, Candidate, Effect, RigSample, RmsByOutput};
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

/// Estimated measurement noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    /// Of the pressure reading (Pa).
    pub pressure_pa: f64,
    /// Of each output, in its unit.
    pub outputs: [f64; OUTPUTS],
}

/// One candidate's fit.
#[derive(Clone, Debug)]
pub struct CandidateFit {
    /// The effect.
    pub effect: Effect,
    /// Its parameters, by report name, with one-sigma uncertainty.
    pub parameters: Vec<(&'static str, f64, f64)>,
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

/// How the gauge reads against the command once the regulator has settled:
/// `reading = gain * command + offset`, by least squares over the second half of every hold,
/// with one-sigma uncertainties. `None` without a pressure column or with fewer than two
/// command levels.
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
}

/// [`GaugeAgreement`] of a data set.
pub fn gauge_agreement(samples: &[RigSample]) -> Option<GaugeAgreement> {
    let mut pts: Vec<(f64, f64)> = Vec::new();
    let mut start = 0;
    for i in 1..=samples.len() {
        let same = i < samples.len()
            && (samples[i].pressure_cmd_pa - samples[start].pressure_cmd_pa).abs() < 1.0;
        if same {
            continue;
        }
        let len = i - start;
        for s in &samples[start + len / 2..i] {
            if let Some(r) = s.pressure_pa {
                pts.push((s.pressure_cmd_pa, r));
            }
        }
        start = i;
    }
    let n = pts.len() as f64;
    if pts.len() < 10 {
        return None;
    }
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx <= 1e-9 * n.max(1.0) * mx.abs().max(1.0).powi(2) {
        return None;
    }
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let gain = sxy / sxx;
    let offset_pa = my - gain * mx;
    let rss: f64 = pts
        .iter()
        .map(|p| (p.1 - gain * p.0 - offset_pa).powi(2))
        .sum();
    let var = rss / (n - 2.0).max(1.0);
    Some(GaugeAgreement {
        gain,
        offset_pa,
        gain_sigma: (var / sxx).sqrt(),
        offset_sigma_pa: (var * (1.0 / n + mx * mx / sxx)).sqrt(),
    })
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
    declared: ActuatorParams,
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
        let static_on = e.fiber_angle_offset_rad != 0.0
            || e.gent_locking_jm.is_some()
            || e.fiber_slack_strain != 0.0;
        let modulus = e.modulus_drift_per_s != 0.0 || e.modulus_scale != 1.0;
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
            Some((self.modulus_grid()?, e.modulus_scale))
        } else {
            Some((&self.nominal, 1.0))
        }
    }

    /// The exact Jacobian of [`Problem::residuals`] on the fitted samples with respect to a
    /// candidate's parameters at `t`, written into `jac`; `None` where the candidate has no
    /// exact sensitivities (see [`directions`]) or the model cannot be built.
    fn jacobian(&self, effect: Effect, t: &[f64], jac: &mut DMatrix<f64>) -> Option<()> {
        let dirs = directions(effect, t)?;
        let e = effects_of(effect, t);
        let mut built = None;
        let (model, extra_scale) = if effect == Effect::FiberAngleOffset {
            let mut p = self.declared.clone();
            p.effects = e;
            let m = StaticModel::with_sensitivity(
                &p,
                self.max_pressure_pa,
                FitParameter::FiberAngleOffsetRad,
            )
            .ok()?;
            (&*built.insert(m), 1.0)
        } else if effect == Effect::ModulusDrift {
            // Even at the declared modulus (the start), whose table has no modulus slope.
            (self.modulus_grid()?, e.modulus_scale)
        } else {
            self.model_for(&e, &mut built)?
        };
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
                    ds += d.modulus_scale * l.load.modulus_scale;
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
fn directions(effect: Effect, t: &[f64]) -> Option<Vec<Direction>> {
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
        Effect::Hysteresis => vec![
            pre(P::RelaxationFraction, 1.0),
            pre(P::RelaxationTimeS, 10f64.powf(t[1]) * ln10),
        ],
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
    effect: Effect,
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
    Spec {
        effect,
        starts,
        bounds,
    }
}

/// The model's effects for a candidate's parameter vector.
fn effects_of(effect: Effect, t: &[f64]) -> Effects {
    let d = Effects::default();
    match effect {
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
    }
}

/// The report's parameters (name, value, one-sigma) from a fitted vector.
fn report_parameters(effect: Effect, t: &[f64], s: &[f64]) -> Vec<(&'static str, f64, f64)> {
    let ln10 = std::f64::consts::LN_10;
    match effect {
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
            vec![
                ("relaxation_fraction", t[0], s[0]),
                ("relaxation_time_s", v, v * ln10 * s[1]),
            ]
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
        let mut declared = declared.clone();
        declared.effects = Effects::default();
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
            max_pressure_pa,
            nominal,
            modulus_grid: OnceCell::new(),
            run_s,
            sample_interval_s,
            noise,
        })
    }
}

fn calibrate_problem(
    problem: Problem<'_>,
    noise: Noise,
    samples: &[RigSample],
    n_cycles: usize,
    progress: &mut dyn FnMut(Stage),
) -> Result<Calibration, CalibrateError> {
    let before = problem
        .predict(&Effects::default())
        .ok_or_else(|| CalibrateError::Model("the nominal model cannot be evaluated".into()))?;
    let mut r = Vec::new();
    problem.residuals(&before, true, &mut r);
    let n_ho = r.len();
    let rss0_ho: f64 = r.iter().map(|x| x * x).sum();
    let r0 = (rss0_ho / n_ho.max(1) as f64).sqrt();
    let diagnosis = diagnosis::describe(samples, &before, &problem.weights);

    let gauge = gauge_agreement(samples);
    let mut diagnosis = diagnosis;
    let mut fits: Vec<CandidateFit> = Vec::new();
    for effect in CANDIDATES {
        progress(Stage::Fitting(effect));
        let Some(f) = fit_candidate(&problem, effect) else {
            continue;
        };
        if let Some(name) = f.at_bound {
            let why = if effect == Effect::Hysteresis {
                " (a relaxation faster than three samples looks only like a static modulus change)"
            } else {
                ""
            };
            diagnosis.push(format!(
                "{} set aside: its best fit puts {name} on the edge of its search range, not at an optimum{why}",
                effect.as_str()
            ));
            continue;
        }
        // The gauge sits at the manifold and the regulator settles it on the command: a
        // sensor error shows as a reading off the command. A fit that needs a gain or
        // offset the readings do not show is another effect in disguise (for stiff fibers
        // a modulus scale acts exactly as a gain on the pressure).
        if effect == Effect::SensorOffset
            && let Some(g) = gauge
        {
            let gain = f.effects.sensor_gain;
            let off = f.effects.sensor_offset_pa;
            if (gain - g.gain).abs() > GAUGE_GAIN_TOLERANCE + 3.0 * g.gain_sigma
                || (off - g.offset_pa).abs() > GAUGE_OFFSET_TOLERANCE_PA + 3.0 * g.offset_sigma_pa
            {
                diagnosis.push(format!(
                    "sensor_offset set aside: its fit (gain {gain:.3}, offset {:.2} kPa) disagrees with the gauge's settled readings against the command (gain {:.3}, offset {:.2} kPa)",
                    off / 1e3,
                    g.gain,
                    g.offset_pa / 1e3
                ));
                continue;
            }
        }
        fits.push(f);
    }
    fits.sort_by(|a, b| a.score.total_cmp(&b.score));
    let none_score = bic(rss0_ho, n_ho, 0) + problem.log_weight_penalty(&problem.weights);

    let best = fits.first();
    let best_structure = best.map(|b| b.structure);
    let (identified, chosen) = if r0 < NONE_BELOW_NOISE_RATIO {
        (Effect::None, None)
    } else {
        match (best, best_structure) {
            (Some(b), Some(structure))
                if b.score < none_score
                    && b.heldout_rms_normalized <= EXPLAINED_BELOW_NOISE_RATIO
                    && b.heldout_rms_normalized <= MATERIAL_GAIN * r0
                    && structure <= STRUCTURE_BELOW_NOISE_RATIO =>
            {
                (b.effect, Some(b))
            }
            (Some(b), Some(structure)) => {
                if b.heldout_rms_normalized <= EXPLAINED_BELOW_NOISE_RATIO
                    && structure > STRUCTURE_BELOW_NOISE_RATIO
                {
                    diagnosis.push(format!(
                        "{} would bring the held-out residual to {:.2} x noise, but what remains still depends on the pressure level and loading direction ({structure:.2} x noise between levels): not taken",
                        b.effect.as_str(),
                        b.heldout_rms_normalized
                    ));
                }
                (Effect::Unexplained, None)
            }
            _ => (Effect::Unexplained, None),
        }
    };
    let after = chosen.map_or_else(|| before.clone(), |c| c.predictions.clone());

    let mut report = CalibrationReport::new(identified);
    if let Some(c) = chosen {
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
    report.rms_before = problem.rms_by_output(&before, false);
    report.rms_after = problem.rms_by_output(&after, false);
    report.heldout_rms_before = problem.rms_by_output(&before, true);
    report.heldout_rms_after = problem.rms_by_output(&after, true);
    report.candidates = fits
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
            Candidate {
                effect: f.effect,
                heldout_rms_normalized: f.heldout_rms_normalized / r0.max(1e-12),
                bic: f.score,
                extra,
            }
        })
        .collect();
    report.extra.insert(
        "noise".into(),
        serde_json::json!({
            "pressure_kpa": noise.pressure_pa / 1e3,
            "axial_stretch": noise.outputs[0],
            "radial_stretch": noise.outputs[1],
            "twist_rad_per_m": noise.outputs[2],
        }),
    );
    report.extra.insert(
        "heldout_rms_noise_ratio_before".into(),
        serde_json::json!(r0),
    );
    report
        .extra
        .insert("none_bic".into(), serde_json::json!(none_score));
    report.extra.insert(
        "heldout_structure_noise_ratio".into(),
        serde_json::json!({
            "before": problem.structure(&before, &problem.weights),
            "best_candidate": best_structure,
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
    Ok(Calibration {
        report,
        effects: chosen.map_or_else(Effects::default, |c| c.effects),
        diagnosis,
        noise,
        heldout_rms_normalized_before: r0,
        heldout: problem.heldout.clone(),
        before,
        after,
        candidates: fits,
    })
}

fn fit_candidate(problem: &Problem<'_>, effect: Effect) -> Option<CandidateFit> {
    let spec = spec(effect, problem.run_s, problem.sample_interval_s);
    let mut best: Option<lm::Fit> = None;
    let mut scratch = Vec::new();
    // Static candidates rebuild the model's table at every evaluation: start them only from
    // the best of their starting points (one evaluation each).
    let is_static = matches!(
        effect,
        Effect::FiberAngleOffset | Effect::Gent | Effect::FiberSlack
    );
    let mut starts = spec.starts.clone();
    if is_static && starts.len() > 1 {
        let cost = |t: &[f64]| {
            let mut r = Vec::new();
            problem
                .predict(&effects_of(effect, t))
                .map_or(f64::INFINITY, |pred| {
                    problem.residuals(&pred, false, &mut r);
                    r.iter().map(|x| x * x).sum()
                })
        };
        starts.sort_by(|a, b| cost(a).total_cmp(&cost(b)));
        starts.truncate(1);
    }
    for start in &starts {
        let residuals = |t: &[f64]| {
            let pred = problem.predict(&effects_of(effect, t))?;
            let mut r = Vec::new();
            problem.residuals(&pred, false, &mut r);
            Some(r)
        };
        // Exact sensitivities where the model has them; finite differences for Gent only.
        let fit = if directions(effect, start).is_some() {
            lm::minimise_with_jacobian(start, &spec.bounds, 30, residuals, |t, jac| {
                problem.jacobian(effect, t, jac)
            })
        } else {
            lm::minimise(start, &spec.bounds, 30, residuals)
        };
        if let Some(f) = fit
            && best.as_ref().is_none_or(|b| f.cost < b.cost)
        {
            best = Some(f);
        }
    }
    let fit = best?;
    let effects = effects_of(spec.effect, &fit.theta);
    let predictions = problem.predict(&effects)?;
    // Judged on the held-out cycles with its own noise propagation.
    let weights = problem.weights_for(&effects)?;
    problem.residuals_weighted(&predictions, true, &weights, &mut scratch);
    let n = scratch.len();
    let rss: f64 = scratch.iter().map(|x| x * x).sum();
    Some(CandidateFit {
        effect,
        parameters: report_parameters(effect, &fit.theta, &fit.sigma),
        effects,
        heldout_rms_normalized: (rss / n.max(1) as f64).sqrt(),
        score: bic(rss, n, spec.starts[0].len()) + problem.log_weight_penalty(&weights),
        structure: problem.structure(&predictions, &weights),
        at_bound: fit
            .theta
            .iter()
            .zip(&spec.bounds)
            .zip(report_parameters(effect, &fit.theta, &fit.sigma))
            .find(|((t, b), _)| {
                let tol = 1e-6 * (b.hi - b.lo);
                *t - b.lo < tol || b.hi - *t < tol
            })
            .map(|(_, (name, _, _))| name),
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
            let at: [(Effect, Vec<f64>); 8] = [
                (Effect::SensorOffset, vec![1.2e3, 1.03]),
                (Effect::PneumaticLag, vec![0.4f64.log10()]),
                (Effect::Leak, vec![0.03f64.log10()]),
                (Effect::Hysteresis, vec![0.12, 0.9f64.log10()]),
                (Effect::ModulusDrift, vec![0.9, 0.05 / run_s]),
                (Effect::FiberAngleOffset, vec![2.5]),
                (Effect::Gent, vec![0.3]),
                (Effect::FiberSlack, vec![1.5]),
            ];
            // At the chosen parameters and at every candidate's starting points.
            let starts = at.iter().flat_map(|(effect, _)| {
                spec(*effect, run_s, problem.sample_interval_s)
                    .starts
                    .into_iter()
                    .map(move |mut t| {
                        // A zero offset puts every reading of exactly 0 on the kink of the
                        // clamp at zero pressure (one-sided derivative): step off it.
                        if *effect == Effect::SensorOffset {
                            t[0] += 1.85;
                        }
                        (*effect, t)
                    })
            });
            let all: Vec<(Effect, Vec<f64>)> = at.iter().cloned().chain(starts).collect();
            for (effect, t) in all {
                let r = {
                    let pred = problem.predict(&effects_of(effect, &t)).unwrap();
                    let mut r = Vec::new();
                    problem.residuals(&pred, false, &mut r);
                    r
                };
                let mut exact = DMatrix::zeros(r.len(), t.len());
                if matches!(effect, Effect::Gent | Effect::FiberSlack) {
                    assert!(problem.jacobian(effect, &t, &mut exact).is_none());
                    continue;
                }
                problem.jacobian(effect, &t, &mut exact).unwrap();
                for j in 0..t.len() {
                    let step = spec(effect, run_s, problem.sample_interval_s).bounds[j].step;
                    let h = if t[j] == 0.0 { step } else { 1e-5 * t[j].abs() };
                    let side = |sign: f64| {
                        let mut tt = t.clone();
                        tt[j] += sign * h;
                        let pred = problem.predict(&effects_of(effect, &tt)).unwrap();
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
                    eprintln!(
                        "{} col {j}: {:.2e} (size {size:.2e})",
                        effect.as_str(),
                        err / size
                    );
                    assert!(size > 0.0, "{effect:?} column {j} is zero");
                    assert!(
                        err / size < 1e-4,
                        "{} column {j}: relative error {:.2e}",
                        effect.as_str(),
                        err / size
                    );
                }
            }
        }
    }
}
