//! The nominal residual's structure, in words: its dependence on pressure level, on the
//! loading direction, on time within a hold and over the run, and its value at zero
//! pressure, each with the candidates it points to.

use crate::eval::OUTPUTS;
use softworm_formats::RigSample;

const NAMES: [&str; OUTPUTS] = ["axial stretch", "radial stretch", "twist rate"];
/// Correlations above this count as a dependence.
const CORRELATED: f64 = 0.3;
/// Means above this (in units of the noise) count as an offset.
const OFFSET: f64 = 1.0;

fn corr(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.len() < 3 {
        return 0.0;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx <= 0.0 || syy <= 0.0 {
        0.0
    } else {
        sxy / (sxx * syy).sqrt()
    }
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Sentences describing the nominal residual `pred` (normalized by `weights`).
pub fn describe(
    samples: &[RigSample],
    pred: &[Option<[f64; OUTPUTS]>],
    weights: &[[f64; OUTPUTS]],
) -> Vec<String> {
    let mut out = Vec::new();
    // Per sample: loading direction (sign of the last command change) and time in the hold.
    let mut direction = vec![0.0; samples.len()];
    let mut in_hold = vec![0.0; samples.len()];
    let (mut dir, mut since) = (0.0, samples.first().map_or(0.0, |s| s.time_s));
    for i in 0..samples.len() {
        if i > 0 {
            let d = samples[i].pressure_cmd_pa - samples[i - 1].pressure_cmd_pa;
            if d.abs() > 1.0 {
                dir = d.signum();
                since = samples[i].time_s;
            }
        }
        direction[i] = dir;
        in_hold[i] = samples[i].time_s - since;
    }
    for k in 0..OUTPUTS {
        let mut e = Vec::new();
        let mut p = Vec::new();
        let mut t = Vec::new();
        let mut hold = Vec::new();
        let (mut zero, mut up, mut down) = (Vec::new(), Vec::new(), Vec::new());
        for (i, s) in samples.iter().enumerate() {
            let y = [s.axial_stretch, s.radial_stretch, s.twist_rad_per_m][k];
            let (Some(y), Some(m)) = (y, pred[i]) else {
                continue;
            };
            let r = (y - m[k]) * weights[i][k];
            let pr = s.pressure_pa.unwrap_or(s.pressure_cmd_pa);
            if s.pressure_cmd_pa < 1e3 {
                zero.push(r);
                continue;
            }
            e.push(r);
            p.push(pr);
            t.push(s.time_s);
            hold.push(in_hold[i]);
            if direction[i] > 0.0 {
                up.push(r);
            } else if direction[i] < 0.0 {
                down.push(r);
            }
        }
        if e.is_empty() {
            continue;
        }
        let name = NAMES[k];
        let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
        let mut said = false;
        let mut say = |s: String| {
            out.push(s);
            said = true;
        };
        let z = mean(&zero);
        if z.abs() > OFFSET {
            say(format!(
                "{name}: at zero commanded pressure the residual is {z:+.1} x noise, an offset at rest: points to sensor_offset (the gauge reads a pressure that is not there), or hysteresis (creep still recovering)"
            ));
        }
        let cp = corr(&p, &e);
        if cp.abs() > CORRELATED {
            say(format!(
                "{name}: the residual grows with the pressure level (correlation {cp:+.2}): points to gent, fiber_angle_offset or a sensor gain (sensor_offset)"
            ));
        }
        // Slack acts at low pressure (the fibers engage late: a step in the response right
        // above zero, then a shift), Gent at high: compare the lowest and highest levels.
        let p_top = p.iter().copied().fold(0.0, f64::max);
        let level = |lo: f64, hi: f64| -> Vec<f64> {
            p.iter()
                .zip(&e)
                .filter(|(pr, _)| (lo * p_top..=hi * p_top).contains(*pr))
                .map(|(_, r)| *r)
                .collect()
        };
        let (low, high) = (mean(&level(0.0, 0.3)), mean(&level(0.7, 1.0)));
        if low.abs() > OFFSET && z.abs() <= OFFSET && low.abs() >= 0.5 * high.abs() {
            say(format!(
                "{name}: at the lowest pressures the residual is already {low:+.1} x noise (at the highest {high:+.1}) and none at rest, a step right above zero: points to fiber_slack (the fibers engage late), or a sensor_offset that reads low (zero at rest is then clamped)"
            ));
        }
        let dl = mean(&up) - mean(&down);
        if dl.abs() > OFFSET && !up.is_empty() && !down.is_empty() {
            say(format!(
                "{name}: loading and unloading differ by {dl:+.1} x noise: points to hysteresis or pneumatic_lag"
            ));
        }
        let ch = corr(&hold, &e);
        if ch.abs() > CORRELATED {
            say(format!(
                "{name}: the residual changes with time within a hold (correlation {ch:+.2}): points to hysteresis (creep), leak or pneumatic_lag"
            ));
        }
        let ct = corr(&t, &e);
        if ct.abs() > CORRELATED {
            say(format!(
                "{name}: the residual changes over the run (correlation {ct:+.2} with time): points to modulus_drift"
            ));
        }
        if !said {
            out.push(format!(
                "{name}: residual {rms:.1} x noise with no structure in pressure, direction, hold time, run time or at rest"
            ));
        }
    }
    out
}
