//! Levenberg-Marquardt on a residual function of a few bounded parameters, with the
//! caller's exact Jacobian ([`minimise_with_jacobian`]) or, where no sensitivity exists, a
//! forward-difference one ([`minimise`]).

use nalgebra::{DMatrix, DVector};

/// A fitted parameter vector.
#[derive(Clone, Debug)]
pub struct Fit {
    /// Parameter values.
    pub theta: Vec<f64>,
    /// One-sigma uncertainty of each (from the Gauss-Newton covariance scaled by the
    /// residual variance); NaN where the Jacobian is singular.
    pub sigma: Vec<f64>,
    /// Sum of squared residuals at the optimum.
    pub cost: f64,
}

/// Bounds and step of one parameter.
#[derive(Clone, Copy, Debug)]
pub struct Bound {
    /// Lowest value.
    pub lo: f64,
    /// Highest value.
    pub hi: f64,
    /// Finite-difference step (used only by [`minimise`]).
    pub step: f64,
}

/// Minimises `sum r(theta)^2` from `start` with a forward-difference Jacobian (step
/// [`Bound::step`]); `residuals` returns `None` where the model has no answer (the step is
/// then rejected).
pub fn minimise(
    start: &[f64],
    bounds: &[Bound],
    max_iterations: usize,
    residuals: impl FnMut(&[f64]) -> Option<Vec<f64>>,
) -> Option<Fit> {
    core(
        start,
        bounds,
        max_iterations,
        residuals,
        None::<fn(&[f64], &mut DMatrix<f64>) -> Option<()>>,
    )
}

/// As [`minimise`], with `jacobian(theta, out)` writing `d r_i / d theta_j` into `out`
/// (rows: residuals in `residuals`' order; columns: parameters), `None` where it cannot.
pub fn minimise_with_jacobian(
    start: &[f64],
    bounds: &[Bound],
    max_iterations: usize,
    residuals: impl FnMut(&[f64]) -> Option<Vec<f64>>,
    jacobian: impl FnMut(&[f64], &mut DMatrix<f64>) -> Option<()>,
) -> Option<Fit> {
    core(start, bounds, max_iterations, residuals, Some(jacobian))
}

/// The Jacobian at `theta` (residuals `r` there): the caller's, or forward differences.
fn fill_jacobian<R, J>(
    residuals: &mut R,
    jacobian: &mut Option<J>,
    bounds: &[Bound],
    theta: &[f64],
    r: &[f64],
    jac: &mut DMatrix<f64>,
) -> Option<()>
where
    R: FnMut(&[f64]) -> Option<Vec<f64>>,
    J: FnMut(&[f64], &mut DMatrix<f64>) -> Option<()>,
{
    if let Some(j) = jacobian.as_mut() {
        return j(theta, jac);
    }
    for j in 0..theta.len() {
        let mut t = theta.to_vec();
        // Step away from a bound rather than across it.
        let h = if t[j] + bounds[j].step > bounds[j].hi {
            -bounds[j].step
        } else {
            bounds[j].step
        };
        t[j] += h;
        let rj = residuals(&t)?;
        for i in 0..r.len() {
            jac[(i, j)] = (rj[i] - r[i]) / h;
        }
    }
    Some(())
}

fn core<R, J>(
    start: &[f64],
    bounds: &[Bound],
    max_iterations: usize,
    mut residuals: R,
    mut jacobian: Option<J>,
) -> Option<Fit>
where
    R: FnMut(&[f64]) -> Option<Vec<f64>>,
    J: FnMut(&[f64], &mut DMatrix<f64>) -> Option<()>,
{
    let n = start.len();
    let clamp = |t: &mut [f64]| {
        for (v, b) in t.iter_mut().zip(bounds) {
            *v = v.clamp(b.lo, b.hi);
        }
    };
    let mut theta = start.to_vec();
    clamp(&mut theta);
    let mut r = residuals(&theta)?;
    let cost_of = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
    let mut cost = cost_of(&r);
    let mut lambda = 1e-3;
    let mut jac = DMatrix::<f64>::zeros(r.len(), n);
    fill_jacobian(&mut residuals, &mut jacobian, bounds, &theta, &r, &mut jac)?;
    for _ in 0..max_iterations {
        let jt = jac.transpose();
        let jtj = &jt * &jac;
        let g = &jt * DVector::from_column_slice(&r);
        let mut improved = false;
        let mut moved = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for j in 0..n {
                a[(j, j)] += lambda * jtj[(j, j)].max(1e-12);
            }
            let Some(step) = a.lu().solve(&(-&g)) else {
                lambda *= 10.0;
                continue;
            };
            let mut t: Vec<f64> = theta.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
            clamp(&mut t);
            if t == theta {
                // The step points out of the box and the bound clamps it back: evaluating
                // (a table build for a static effect) would only repeat the current cost.
                lambda *= 10.0;
                continue;
            }
            if let Some(rt) = residuals(&t) {
                let c = cost_of(&rt);
                if c < cost {
                    let gain = (cost - c) / cost.max(1e-300);
                    theta = t;
                    r = rt;
                    cost = c;
                    lambda = (lambda / 3.0).max(1e-9);
                    improved = gain > 1e-6;
                    moved = true;
                    break;
                }
            }
            lambda *= 10.0;
        }
        if moved {
            // The uncertainty below needs the Jacobian at the final parameters.
            fill_jacobian(&mut residuals, &mut jacobian, bounds, &theta, &r, &mut jac)?;
        }
        if !improved {
            break;
        }
    }
    let m = r.len().saturating_sub(n).max(1) as f64;
    let jtj = jac.transpose() * &jac;
    let sigma = match jtj.try_inverse() {
        Some(cov) => (0..n)
            .map(|j| (cov[(j, j)] * cost / m).max(0.0).sqrt())
            .collect(),
        None => vec![f64::NAN; n],
    };
    Some(Fit { theta, sigma, cost })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decay() -> (Vec<f64>, Vec<f64>, [Bound; 2]) {
        let ts: Vec<f64> = (0..50).map(|i| i as f64 * 0.1).collect();
        let data: Vec<f64> = ts.iter().map(|t| 3.0 * (-t / 1.7f64).exp()).collect();
        let b = [
            Bound {
                lo: 0.0,
                hi: 10.0,
                step: 1e-6,
            },
            Bound {
                lo: 0.1,
                hi: 10.0,
                step: 1e-6,
            },
        ];
        (ts, data, b)
    }

    #[test]
    fn fits_an_exponential_decay() {
        let (ts, data, b) = decay();
        let fit = minimise(&[1.0, 0.5], &b, 100, |p| {
            Some(
                ts.iter()
                    .zip(&data)
                    .map(|(t, y)| p[0] * (-t / p[1]).exp() - y)
                    .collect(),
            )
        })
        .unwrap();
        assert!((fit.theta[0] - 3.0).abs() < 1e-5, "{:?}", fit.theta);
        assert!((fit.theta[1] - 1.7).abs() < 1e-5, "{:?}", fit.theta);
    }

    #[test]
    fn fits_an_exponential_decay_with_its_exact_jacobian() {
        let (ts, data, b) = decay();
        let mut jacobian_calls = 0;
        let fit = minimise_with_jacobian(
            &[1.0, 0.5],
            &b,
            100,
            |p| {
                Some(
                    ts.iter()
                        .zip(&data)
                        .map(|(t, y)| p[0] * (-t / p[1]).exp() - y)
                        .collect(),
                )
            },
            |p, jac| {
                jacobian_calls += 1;
                for (i, t) in ts.iter().enumerate() {
                    let e = (-t / p[1]).exp();
                    jac[(i, 0)] = e;
                    jac[(i, 1)] = p[0] * e * t / (p[1] * p[1]);
                }
                Some(())
            },
        )
        .unwrap();
        assert!((fit.theta[0] - 3.0).abs() < 1e-7, "{:?}", fit.theta);
        assert!((fit.theta[1] - 1.7).abs() < 1e-7, "{:?}", fit.theta);
        assert!(jacobian_calls > 1);
    }
}
