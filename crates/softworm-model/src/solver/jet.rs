//! A second-order jet in five variables with fixed-size storage: value, gradient and
//! Hessian of a function, propagated through arithmetic. The resolved model's neo-Hookean
//! element energy was written with it (num-dual's general duals clone optional matrices at
//! every operation); the closed form that replaced it is tested against that formulation,
//! so it is built for tests only.

// Index loops over parallel fixed-size arrays (unknowns, gradient, band rows) read
// clearer than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use std::ops::{Add, Mul, Sub};

/// Number of variables.
pub(crate) const N: usize = 5;

/// `f`, `df/dx_i`, `d2f/dx_i dx_j` at one point.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Jet {
    pub(crate) v: f64,
    pub(crate) g: [f64; N],
    pub(crate) h: [[f64; N]; N],
}

impl Jet {
    pub(crate) fn constant(v: f64) -> Self {
        Self {
            v,
            g: [0.0; N],
            h: [[0.0; N]; N],
        }
    }

    /// Variable `i` at value `v`.
    pub(crate) fn var(i: usize, v: f64) -> Self {
        let mut j = Self::constant(v);
        j.g[i] = 1.0;
        j
    }

    /// A function of variables 0 and 1 from its value, gradient `[f_0, f_1]` and Hessian
    /// `[f_00, f_01, f_11]`.
    pub(crate) fn of_first_two(t: &[f64; 6]) -> Self {
        let mut j = Self::constant(t[0]);
        j.g[0] = t[1];
        j.g[1] = t[2];
        j.h[0][0] = t[3];
        j.h[0][1] = t[4];
        j.h[1][0] = t[4];
        j.h[1][1] = t[5];
        j
    }

    /// `phi(self)` from `phi`, `phi'`, `phi''` at `self.v`.
    pub(crate) fn chain(&self, f: f64, d1: f64, d2: f64) -> Self {
        let mut out = Self::constant(f);
        for i in 0..N {
            out.g[i] = d1 * self.g[i];
            for j in 0..N {
                out.h[i][j] = d1 * self.h[i][j] + d2 * self.g[i] * self.g[j];
            }
        }
        out
    }

    pub(crate) fn recip(&self) -> Self {
        let f = 1.0 / self.v;
        self.chain(f, -f * f, 2.0 * f * f * f)
    }

    pub(crate) fn sqrt(&self) -> Self {
        let f = self.v.sqrt();
        self.chain(f, 0.5 / f, -0.25 / (f * self.v))
    }

    pub(crate) fn scale(&self, k: f64) -> Self {
        let mut out = *self;
        out.v *= k;
        out.g.iter_mut().for_each(|x| *x *= k);
        out.h.iter_mut().flatten().for_each(|x| *x *= k);
        out
    }

    pub(crate) fn plus(&self, k: f64) -> Self {
        let mut out = *self;
        out.v += k;
        out
    }
}

impl Add for Jet {
    type Output = Jet;
    fn add(mut self, o: Jet) -> Jet {
        self.v += o.v;
        for i in 0..N {
            self.g[i] += o.g[i];
            for j in 0..N {
                self.h[i][j] += o.h[i][j];
            }
        }
        self
    }
}

impl Sub for Jet {
    type Output = Jet;
    fn sub(self, o: Jet) -> Jet {
        self + o.scale(-1.0)
    }
}

impl Mul for Jet {
    type Output = Jet;
    fn mul(self, o: Jet) -> Jet {
        let mut out = Jet::constant(self.v * o.v);
        for i in 0..N {
            out.g[i] = self.g[i] * o.v + self.v * o.g[i];
            for j in 0..N {
                out.h[i][j] = self.h[i][j] * o.v
                    + self.v * o.h[i][j]
                    + self.g[i] * o.g[j]
                    + o.g[i] * self.g[j];
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_quotients_and_roots_have_their_calculus_derivatives() {
        // f = x0 * x1 / sqrt(x0 + x2) at (2, 3, 7): check against hand derivatives.
        let (x0, x1, x2) = (2.0, 3.0, 7.0);
        let [a, b, c] = [Jet::var(0, x0), Jet::var(1, x1), Jet::var(2, x2)];
        let f = a * b * (a + c).sqrt().recip();
        let s = (x0 + x2).sqrt();
        assert!((f.v - x0 * x1 / s).abs() < 1e-14);
        // df/dx0 = x1/s - x0 x1 / (2 s^3)
        let d0 = x1 / s - x0 * x1 / (2.0 * s * s * s);
        assert!((f.g[0] - d0).abs() < 1e-14, "{} vs {d0}", f.g[0]);
        // d2f/dx1 dx2 = -x0 / (2 s^3)
        let h12 = -x0 / (2.0 * s * s * s);
        assert!((f.h[1][2] - h12).abs() < 1e-14 && (f.h[2][1] - h12).abs() < 1e-14);
        // d2f/dx2^2 = 3 x0 x1 / (4 s^5)
        let h22 = 3.0 * x0 * x1 / (4.0 * s.powi(5));
        assert!((f.h[2][2] - h22).abs() < 1e-14);
        assert_eq!(f.h[1][1], 0.0);
    }
}
