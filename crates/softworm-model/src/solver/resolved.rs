//! The model resolved along the segment, for plugged ends ([`crate::Ends::Plugged`]).
//!
//! # Kinematics
//! Planes `Z = const` stay planes `z = z(Z)` and rotate rigidly by `phi(Z)`; within each
//! plane the wall keeps the uniform model's exact incompressible through-wall map
//! `r(R, Z)^2 = b(Z)^2 - (B^2 - R^2) / lambda(Z)`, with `lambda = dz/dZ` and twist rate
//! `gamma = dphi/dZ`. The deformation gradient gains one entry, `dr/dZ` (the wall's
//! meridional slope and its transverse shear near the plugs), and the fibers on the outer
//! surface the meridional slope `db/dZ`; [`Actuator`]'s section energy takes both, so the
//! uniform and the resolved model integrate the same energy density.
//!
//! # Discretisation
//! `N` elements along `Z` (`Numerics::segment_elements`): `b` and `lambda` linear between
//! nodes, `gamma` constant per element (the derivative of a linear twist angle), the energy
//! integrated at each element's midpoint. The unknowns `[b_0, lambda_0, gamma_0, b_1, ...,
//! b_N, lambda_N]` couple only within an element, so the Hessian is banded (half-bandwidth 4)
//! and a banded Cholesky solve keeps the cost linear in `N`. Derivatives of the element
//! energy are exact (closed form for the neo-Hookean wall, dual numbers otherwise): an exact
//! Newton tangent, as in the uniform model.
//!
//! # Ends, load and contact
//! Bonded to rigid plugs, the wall keeps `r = R` at both end faces: `b = B` and
//! `lambda = 1` (the map then gives `a = A`). Rigid-body axial motion and rotation do not
//! enter the energy, so one end is fixed and the other slides and turns freely; the
//! pressure's work `p * cavity volume` includes the cap load `p pi A^2` on the sliding plug.
//! A tube of radius `R_t` is a unilateral constraint `b_i <= R_t` at every node, solved by an
//! active set: the nodal reaction `-dPi/db_i` of a node on the tube must be non-negative,
//! a free node must not penetrate. The normal force is the sum of the reactions, which for
//! consistent nodal forces is `int 2 pi b p_c dz`; the nodal contact pressure divides each
//! reaction by its tributary ring area.
//!
//! # Neglected
//! The wall's normal does not rotate relative to the plane `Z = const` (no meridional
//! bending of the director: the wall resists the slope near the plugs in shear, which makes
//! the boundary layer somewhat stiffer than a shell's); friction with the tube during
//! inflation; the fibers' own bending; the plugs' own deformation.

// Index loops over parallel fixed-size arrays (unknowns, gradient, band rows) read
// clearer than zipped iterators here.
#![allow(clippy::needless_range_loop)]

#[cfg(test)]
use super::jet::Jet;
use super::*;
use crate::material::Elastomer;
use crate::params::MAX_SEGMENT_ELEMENTS;

/// Largest number of unknowns of the resolved model.
pub(crate) const MAX_DOF: usize = 3 * MAX_SEGMENT_ELEMENTS + 2;
const MAX_NODES: usize = MAX_SEGMENT_ELEMENTS + 1;
/// Half-bandwidth of the Hessian.
const HB: usize = 4;
// The band solves carry the last four unknowns in locals.
const _: () = assert!(HB == 4);
/// Active-set passes per corrector before giving up.
const MAX_ACTIVE_SET_PASSES: usize = 2 * MAX_SEGMENT_ELEMENTS;
/// Inverse-iteration steps for the stability margin.
const MARGIN_ITERATIONS: usize = 6;

/// The resolved model's unknowns and their pressure derivative (scaled as the uniform
/// model's: `b/B`, `lambda`, `gamma B`; per scaled pressure `p / mu_ref`... stored per Pa).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Field {
    x: [f64; MAX_DOF],
    dxdp: [f64; MAX_DOF],
}

impl Field {
    pub(crate) const ZERO: Self = Self {
        x: [0.0; MAX_DOF],
        dxdp: [0.0; MAX_DOF],
    };
}

/// One node of a resolved state, for profiles along the segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProfilePoint {
    /// Reference position from the fixed end (m).
    pub reference_z_m: f64,
    /// Deformed position from the fixed end (m).
    pub z_m: f64,
    /// Deformed outer diameter (m).
    pub outer_diameter_m: f64,
    /// Pressure of the tube on the segment at this node (Pa); 0 off the tube.
    pub contact_pressure_pa: f64,
}

/// Symmetric banded matrix, upper band: `a[i][k] = H[i][i + k]`.
#[derive(Clone, Copy)]
struct Band {
    n: usize,
    a: [[f64; HB + 1]; MAX_DOF],
}

impl Band {
    fn zero(n: usize) -> Self {
        Self {
            n,
            a: [[0.0; HB + 1]; MAX_DOF],
        }
    }

    /// `y = H x`.
    fn mul(&self, x: &[f64], y: &mut [f64]) {
        let n = self.n;
        let (a, x) = (&self.a[..n], &x[..n]);
        for i in 0..n {
            let mut s = a[i][0] * x[i];
            for k in 1..HB.min(n - 1 - i) + 1 {
                s += a[i][k] * x[i + k];
            }
            for k in 1..HB.min(i) + 1 {
                s += a[i - k][k] * x[i - k];
            }
            y[i] = s;
        }
    }

    /// Pins unknown `i`: identity row and column.
    fn pin(&mut self, i: usize) {
        for k in 1..=HB {
            if i >= k {
                self.a[i - k][k] = 0.0;
            }
            self.a[i][k] = 0.0;
        }
        self.a[i][0] = 1.0;
    }

    /// Zeroes the first `n` rows and makes the matrix `n x n`.
    fn reset(&mut self, n: usize) {
        self.n = n;
        self.a[..n].iter_mut().for_each(|r| *r = [0.0; HB + 1]);
    }

    /// A factor of a copy (see [`Band::factor_in_place`]).
    fn cholesky(mut self) -> Option<Self> {
        self.factor_in_place().then_some(self)
    }

    /// In-place banded factorisation `H = V^T D V`, `V` unit upper (the Cholesky factor
    /// `U = D^1/2 V`); false unless positive definite (every pivot `D_i > 0`). The band
    /// holds `V` off the diagonal and `1 / D_i` on it, so each substitution step is one
    /// multiply-subtract on the previous unknown, and factoring needs no square roots.
    fn factor_in_place(&mut self) -> bool {
        let n = self.n;
        let a = &mut self.a[..n];
        // Rows `W = D V` of the last HB rows (the products the next rows subtract).
        let mut w = [[0.0; HB + 1]; HB];
        for i in 0..n {
            // Full-band rows with a constant trip count (unrolled); the first HB partial.
            let ok = if i >= HB {
                ldl_row(a, &mut w, i, HB)
            } else {
                ldl_row(a, &mut w, i, i)
            };
            if !ok {
                return false;
            }
        }
        true
    }

    /// Solves `V^T D V x = rhs` in place with a factor from [`Band::cholesky`].
    fn solve(&self, x: &mut [f64]) {
        let n = self.n;
        let (a, x) = (&self.a[..n], &mut x[..n]);
        let head = HB.min(n);
        // V^T z = rhs. The nearest unknown is subtracted last (it was just computed) and the
        // last four are carried in locals, so the chain from row to row is one step.
        for i in 0..head {
            let mut s = x[i];
            for k in (1..i + 1).rev() {
                s -= a[i - k][k] * x[i - k];
            }
            x[i] = s;
        }
        if n > HB {
            let (mut z1, mut z2, mut z3, mut z4) = (x[HB - 1], x[HB - 2], x[HB - 3], x[HB - 4]);
            for i in HB..n {
                let z = x[i]
                    - a[i - 4][4] * z4
                    - a[i - 3][3] * z3
                    - a[i - 2][2] * z2
                    - a[i - 1][1] * z1;
                x[i] = z;
                (z4, z3, z2, z1) = (z3, z2, z1, z);
            }
        }
        // V x = D^-1 z, from the last row up.
        if n <= HB {
            for i in (0..n).rev() {
                let mut s = a[i][0] * x[i];
                for j in (1..n - i).rev() {
                    s -= a[i][j] * x[i + j];
                }
                x[i] = s;
            }
            return;
        }
        // By columns: each new unknown is subtracted at once from the four rows above it,
        // whose partial sums are carried in `q` (row i, i - 1, ...). Every row still
        // subtracts its farthest term first; reading V by columns keeps the compiler from
        // pairing the row's entries into vectors, which put a shuffle on the chain.
        let mut q = [
            a[n - 1][0] * x[n - 1],
            a[n - 2][0] * x[n - 2],
            a[n - 3][0] * x[n - 3],
            a[n - 4][0] * x[n - 4],
        ];
        for i in (HB..n).rev() {
            let xi = q[0];
            x[i] = xi;
            q = [
                q[1] - a[i - 1][1] * xi,
                q[2] - a[i - 2][2] * xi,
                q[3] - a[i - 3][3] * xi,
                a[i - 4][0] * x[i - 4] - a[i - 4][4] * xi,
            ];
        }
        for i in (0..HB).rev() {
            let xi = q[0];
            x[i] = xi;
            for k in 1..i + 1 {
                q[k - 1] = q[k] - a[i - k][k] * xi;
            }
        }
    }
}

/// Row `i` of [`Band::factor_in_place`] from the `kmax` rows above it:
/// `W_ij = H_ij - sum_k W_(i-k)i V_(i-k)j`, `D_i = W_ii`, `V_ij = W_ij / D_i`.
#[inline(always)]
fn ldl_row(a: &mut [[f64; HB + 1]], w: &mut [[f64; HB + 1]; HB], i: usize, kmax: usize) -> bool {
    let n = a.len();
    let mut s = a[i];
    // The row just above last: its entries are the newest.
    for k in (1..kmax + 1).rev() {
        let (wk, v) = (w[(i - k) % HB][k], a[i - k]);
        for j in 0..HB + 1 - k {
            s[j] -= wk * v[k + j];
        }
    }
    let d = s[0];
    if !(d > 0.0 && d.is_finite()) {
        return false;
    }
    let inv_d = 1.0 / d;
    for j in 1..HB + 1 {
        if i + j >= n {
            s[j] = 0.0;
        }
        a[i][j] = s[j] * inv_d;
    }
    a[i][0] = inv_d;
    w[i % HB] = s;
    true
}

/// A converged resolved equilibrium (also the corrector's workspace: it iterates in place,
/// so the matrices are neither zeroed nor copied per corrector pass).
struct FieldCorrected {
    x: [f64; MAX_DOF],
    /// Gradient of the scaled energy at `x` (first-order updated to the final step).
    g: [f64; MAX_DOF],
    /// Unconstrained Hessian at the last iterate.
    h: Band,
    /// Factor of the constrained Hessian at the last iterate.
    factor: Band,
    active: [bool; MAX_NODES],
    iterations: usize,
    damped: bool,
}

impl FieldCorrected {
    fn new(n: usize) -> Self {
        Self {
            x: [0.0; MAX_DOF],
            g: [0.0; MAX_DOF],
            h: Band::zero(n),
            factor: Band::zero(n),
            active: [false; MAX_NODES],
            iterations: 0,
            damped: false,
        }
    }
}

const fn b_dof(i: usize) -> usize {
    3 * i
}
const fn l_dof(i: usize) -> usize {
    3 * i + 1
}

/// Integration points along an element, in `[-1, 1]`, equally weighted: the midpoint alone
/// (reduced integration). Two Gauss points lock in the plugs' boundary layer (the wall's
/// shear through `dr/dZ` cannot vanish in a linear element): measured on the 25 mm anchor,
/// first contact at 95.4, 92.1 and 91.6 kPa with 24, 96 and 192 elements, against 91.15,
/// 91.06 and 91.16 kPa with 12, 24 and 48 at the midpoint. The price is a nearly free
/// alternating mode of the nodal values where the boundary layer is under-resolved (long
/// segments, few elements): the midpoint values stay right, so mid-length outputs are read
/// from the two central elements' midpoints.
const GAUSS_Z: [f64; 1] = [0.0];

/// Values `[b, lambda, gamma, b', lambda']` at `xi` in `[-1, 1]` from the element's five
/// unknowns `[b_i, lambda_i, gamma, b_j, lambda_j]`, by columns: unknown `k` enters values
/// `MAP_ROWS[k]` with weights `element_map(h, xi)[k]` (two each; gamma's second is a zero).
/// Sparse, and the rows constant, so the element's gradient and Hessian map to the unknowns
/// without 5x5 products or index lookups.
const MAP_ROWS: [[usize; 2]; 5] = [[0, 3], [1, 4], [2, 2], [0, 3], [1, 4]];

fn element_map(h: f64, xi: f64) -> [[f64; 2]; 5] {
    let (ni, nj) = (0.5 * (1.0 - xi), 0.5 * (1.0 + xi));
    [
        [ni, -1.0 / h],
        [ni, -1.0 / h],
        [1.0, 0.0],
        [nj, 1.0 / h],
        [nj, 1.0 / h],
    ]
}

/// Value, gradient and (symmetric) Hessian of an element's energy density in its five
/// midpoint values.
#[derive(Clone, Copy, Debug, Default)]
struct ElementDerivs {
    e: f64,
    g: [f64; 5],
    h: [[f64; 5]; 5],
}

impl ElementDerivs {
    /// Adds `q(b, lambda) y_i y_j` (`i <= j` among gamma, b', lambda': 2, 3, 4), `q` a jet
    /// `[q, q_b, q_l, q_bb, q_bl, q_ll]`; upper triangle only, and only the entries the
    /// product reaches.
    #[inline(always)]
    fn add_product(&mut self, q: &[f64; 6], i: usize, j: usize, yi: f64, yj: f64) {
        let m = yi * yj;
        self.e += q[0] * m;
        self.g[0] += q[1] * m;
        self.g[1] += q[2] * m;
        self.h[0][0] += q[3] * m;
        self.h[0][1] += q[4] * m;
        self.h[1][1] += q[5] * m;
        if i == j {
            let d = 2.0 * yi;
            self.g[i] += q[0] * d;
            self.h[0][i] += q[1] * d;
            self.h[1][i] += q[2] * d;
            self.h[i][i] += 2.0 * q[0];
        } else {
            self.g[i] += q[0] * yj;
            self.g[j] += q[0] * yi;
            self.h[0][i] += q[1] * yj;
            self.h[0][j] += q[1] * yi;
            self.h[1][i] += q[2] * yj;
            self.h[1][j] += q[2] * yi;
            self.h[i][j] += q[0];
        }
    }

    /// Copies the upper triangle to the lower.
    fn mirror(&mut self) {
        for i in 0..5 {
            for j in 0..i {
                self.h[i][j] = self.h[j][i];
            }
        }
    }
}

/// Product of two jets in `(b, lambda)` (layout as in [`ElementDerivs::add_jet`]).
#[inline]
fn j2_mul(a: &[f64; 6], c: &[f64; 6]) -> [f64; 6] {
    [
        a[0] * c[0],
        a[1] * c[0] + a[0] * c[1],
        a[2] * c[0] + a[0] * c[2],
        a[3] * c[0] + 2.0 * a[1] * c[1] + a[0] * c[3],
        a[4] * c[0] + a[1] * c[2] + a[2] * c[1] + a[0] * c[4],
        a[5] * c[0] + 2.0 * a[2] * c[2] + a[0] * c[5],
    ]
}

impl Actuator {
    /// Energy density of an element's midpoint section, its gradient and Hessian in the
    /// five midpoint values `[b, lambda, gamma, b', lambda']`.
    ///
    /// For a neo-Hookean wall `W = mu/2 (I1 - 3)` is linear in `I1`, so the through-wall
    /// sum of [`Actuator::section_energy`] collapses to four sums `sum_q alpha_q / s_q` over
    /// the quadrature points (`s = (r/B)^2 = b^2 - c/lambda`), functions of `(b, lambda)`
    /// alone whose derivatives are closed-form. The energy is then
    /// `P + gamma^2 F + b'^2 G00 + b' lambda' G01 + lambda'^2 G11` with `P, F, G..` functions
    /// of `(b, lambda)` (two-variable jets), plus the fibers, each a function of one scalar
    /// `u = lambda_f^2`: both have closed-form derivatives, an order of magnitude cheaper
    /// than five-variable duals. Other laws take the general path (the same energy, tested).
    fn element_eval(&self, v: &[f64; 5], p_scaled: f64) -> ElementDerivs {
        let Elastomer::NeoHookean(m) = self.params.elastomer else {
            return self.element_eval_general(v, p_scaled);
        };
        let [b, lam, gam, db, dl] = *v;
        let half_mu = 0.5 * m.shear_modulus_pa;
        let inv_l = 1.0 / lam;
        let il2 = inv_l * inv_l;
        // Moments sum_q w c^m / s^n (t1, t2, t3 for n = 1, 2, 3) and, for A, sum_q w r2 c^m
        // / s^n: the derivatives of 1/s = 1/(b^2 - c/lam) are these times powers of b and
        // 1/lam, so the per-point work is the moments alone.
        let (mut t1, mut t2, mut t3, mut ta) = ([0.0; 3], [0.0; 4], [0.0; 5], [0.0; 6]);
        for q in 0..self.nq {
            let c = self.q_c[q];
            let w = self.q_w[q] * half_mu;
            let f = 1.0 / (b * b - c * inv_l);
            let (f2, f3) = (f * f, f * f * f);
            let mut wc = [w; 5];
            for m in 1..5 {
                wc[m] = wc[m - 1] * c;
            }
            for m in 0..3 {
                t1[m] += wc[m] * f;
            }
            for m in 0..4 {
                t2[m] += wc[m] * f2;
            }
            for m in 0..5 {
                t3[m] += wc[m] * f3;
            }
            let wr = w * self.q_r2[q];
            let wrc = wr * c;
            let wa = [wr * f, wr * f2, wrc * f2, wr * f3, wrc * f3, wrc * c * f3];
            for j in 0..6 {
                ta[j] += wa[j];
            }
        }
        // [A = sum w r2/s, S0 = sum w/s, S1 = sum w c/s, S2 = sum w c^2/s] as jets in
        // (b, lam): d/db (1/s) = -2b/s^2, d/dlam = -c/(lam^2 s^2), and so on.
        let jet = |m1: f64, m2: f64, m2c: f64, m3: f64, m3c: f64, m3cc: f64| {
            [
                m1,
                -2.0 * b * m2,
                -il2 * m2c,
                8.0 * b * b * m3 - 2.0 * m2,
                4.0 * b * il2 * m3c,
                2.0 * il2 * il2 * m3cc + 2.0 * il2 * inv_l * m2c,
            ]
        };
        let sums = [
            jet(ta[0], ta[1], ta[2], ta[3], ta[4], ta[5]),
            jet(t1[0], t2[0], t2[1], t3[0], t3[1], t3[2]),
            jet(t1[1], t2[1], t2[2], t3[1], t3[2], t3[3]),
            jet(t1[2], t2[2], t2[3], t3[2], t3[3], t3[4]),
        ];
        let [k_r, k_cr, w0, k_c] = self.q_moments.map(|v| v * half_mu);
        let [a, s0, s1, s2] = sums;
        // Powers of lambda and b as jets.
        let l_pow =
            |k: f64, ik: f64| [ik, 0.0, -k * ik * inv_l, 0.0, 0.0, k * (k + 1.0) * ik * il2];
        let inv_l2 = l_pow(2.0, il2);
        let inv_l4 = l_pow(4.0, il2 * il2);
        let pq = PI * p_scaled;
        // sum_q w (I1 - 3), I1 = r2/(s lam^2) + s/r2 + s gamma^2 + lam^2 + t^2/s, with
        // t = b b' + c lam' / (2 lam^2); minus the pressure's work.
        let mut p_part = j2_mul(&a, &inv_l2);
        let closed = [
            k_r * b * b - k_cr * inv_l + w0 * lam * lam
                - 3.0 * w0
                - pq * (b * b * lam - self.wall_c),
            2.0 * k_r * b - 2.0 * pq * b * lam,
            k_cr * il2 + 2.0 * w0 * lam - pq * b * b,
            2.0 * k_r - 2.0 * pq * lam,
            -2.0 * pq * b,
            -2.0 * k_cr * il2 * inv_l + 2.0 * w0,
        ];
        for j in 0..6 {
            p_part[j] += closed[j];
        }
        let f_part = [
            w0 * b * b - k_c * inv_l,
            2.0 * w0 * b,
            k_c * il2,
            2.0 * w0,
            0.0,
            -2.0 * k_c * il2 * inv_l,
        ];
        let g00 = j2_mul(&[b * b, 2.0 * b, 0.0, 2.0, 0.0, 0.0], &s0);
        let g01 = j2_mul(&j2_mul(&[b, 1.0, 0.0, 0.0, 0.0, 0.0], &s1), &inv_l2);
        let g11 = j2_mul(&s2, &inv_l4).map(|x| 0.25 * x);
        let mut out = ElementDerivs {
            e: p_part[0],
            g: [p_part[1], p_part[2], 0.0, 0.0, 0.0],
            h: [[0.0; 5]; 5],
        };
        (out.h[0][0], out.h[0][1], out.h[1][1]) = (p_part[3], p_part[4], p_part[5]);
        out.add_product(&f_part, 2, 2, gam, gam);
        out.add_product(&g00, 3, 3, db, db);
        out.add_product(&g01, 3, 4, db, dl);
        out.add_product(&g11, 4, 4, dl, dl);
        // The fibers as in `add_fibers` (slope form): kappa R(sqrt(u) - 1)^2 with
        // u = (b (gamma sin + cos))^2 + sin^2 (lam^2 + b'^2).
        for f in 0..self.nf {
            let (sn, cs) = (self.f_sin[f], self.f_cos[f]);
            let hh = gam * sn + cs;
            let sn2 = sn * sn;
            let u = b * b * hh * hh + sn2 * (lam * lam + db * db);
            let lf = u.sqrt();
            let [r, dr, ddr] = super::slack_ramp(lf - 1.0, self.f_slack[f]);
            let kf = self.f_kappa[f];
            // d/du and d2/du2 of kappa R^2 through lf = sqrt(u).
            let (e1, e2) = (2.0 * kf * r * dr, 2.0 * kf * (dr * dr + r * ddr));
            let il = 1.0 / lf;
            let (l1, l2) = (0.5 * il, -0.25 * il * il * il);
            let (p1, p2) = (e1 * l1, e2 * l1 * l1 + e1 * l2);
            let du = [
                2.0 * b * hh * hh,
                2.0 * sn2 * lam,
                2.0 * b * b * hh * sn,
                2.0 * sn2 * db,
            ];
            out.e += kf * r * r;
            for i in 0..4 {
                out.g[i] += p1 * du[i];
                for j in i..4 {
                    out.h[i][j] += p2 * du[i] * du[j];
                }
            }
            out.h[0][0] += p1 * 2.0 * hh * hh;
            out.h[0][2] += p1 * 4.0 * b * hh * sn;
            out.h[1][1] += p1 * 2.0 * sn2;
            out.h[2][2] += p1 * 2.0 * b * b * sn2;
            out.h[3][3] += p1 * 2.0 * sn2;
        }
        out.mirror();
        out
    }

    /// The five-variable-jet form of [`Actuator::element_eval`] (its former body): a
    /// second, independent derivation the closed form is tested against.
    #[cfg(test)]
    fn element_eval_jet(&self, v: &[f64; 5], p_scaled: f64) -> ElementDerivs {
        let Elastomer::NeoHookean(m) = self.params.elastomer else {
            return self.element_eval_general(v, p_scaled);
        };
        let (b, lam) = (v[0], v[1]);
        let half_mu = 0.5 * m.shear_modulus_pa;
        // [A = sum w r2/s, S0 = sum w/s, S1 = sum w c/s, S2 = sum w c^2/s], each with
        // value, d/db, d/dlam, d2/db2, d2/db dlam, d2/dlam2.
        let mut sums = [[0.0; 6]; 4];
        let (mut k_r, mut k_cr, mut w0, mut k_c) = (0.0, 0.0, 0.0, 0.0);
        let inv_l = 1.0 / lam;
        for q in 0..self.nq {
            let (r2, c) = (self.q_r2[q], self.q_c[q]);
            let w = self.q_w[q] * half_mu;
            let s = b * b - c * inv_l;
            let f = 1.0 / s;
            let (sb, sl, sll) = (2.0 * b, c * inv_l * inv_l, -2.0 * c * inv_l * inv_l * inv_l);
            let f2 = f * f;
            let f3 = f2 * f;
            let d = [
                f,
                -sb * f2,
                -sl * f2,
                2.0 * sb * sb * f3 - 2.0 * f2,
                2.0 * sb * sl * f3,
                2.0 * sl * sl * f3 - sll * f2,
            ];
            for (k, alpha) in [w * r2, w, w * c, w * c * c].into_iter().enumerate() {
                for j in 0..6 {
                    sums[k][j] += alpha * d[j];
                }
            }
            k_r += w / r2;
            k_cr += w * c / r2;
            w0 += w;
            k_c += w * c;
        }
        let [bd, ld, gd, dbd, dld] = std::array::from_fn(|i| Jet::var(i, v[i]));
        let [a, s0, s1, s2] = sums.map(|t| Jet::of_first_two(&t));
        let inv_ld = ld.recip();
        let inv_l2 = inv_ld * inv_ld;
        let b2 = bd * bd;
        let kappa = dld * inv_l2.scale(0.5);
        let bbp = bd * dbd;
        // sum_q w (I1 - 3), I1 = r2/(s lam^2) + s/r2 + s gamma^2 + lam^2 + t^2/s.
        let mut e = a * inv_l2 + b2.scale(k_r) - inv_ld.scale(k_cr)
            + gd * gd * (b2.scale(w0) - inv_ld.scale(k_c))
            + (ld * ld).scale(w0).plus(-3.0 * w0)
            + bbp * bbp * s0
            + (bbp * kappa * s1).scale(2.0)
            + kappa * kappa * s2;
        // The fibers as in `add_fibers` (slope form), and the pressure's work.
        let merid2 = ld * ld + dbd * dbd;
        for f in 0..self.nf {
            let hoop = bd * (gd.scale(self.f_sin[f]).plus(self.f_cos[f]));
            let lf = (hoop * hoop + merid2.scale(self.f_sin[f] * self.f_sin[f])).sqrt();
            let mut ext = lf.plus(-1.0);
            if self.f_slack[f] != 0.0 {
                let [r, dr, ddr] = super::slack_ramp(ext.v, self.f_slack[f]);
                ext = ext.chain(r, dr, ddr);
            }
            e = e + (ext * ext).scale(self.f_kappa[f]);
        }
        e = e - (b2 * ld).plus(-self.wall_c).scale(PI * p_scaled);
        ElementDerivs {
            e: e.v,
            g: e.g,
            h: e.h,
        }
    }

    /// [`Actuator::element_eval`] through the section energy with five-variable duals.
    fn element_eval_general(&self, v: &[f64; 5], p_scaled: f64) -> ElementDerivs {
        let (e, g, h) = hessian(
            |y: SVector<Dual2SVec64<5>, 5>| {
                self.section_energy(y[0], y[1], y[2], Some((y[3], y[4])), p_scaled)
            },
            &SVector::<f64, 5>::from(*v),
        );
        ElementDerivs {
            e,
            g: std::array::from_fn(|i| g[i]),
            h: std::array::from_fn(|i| std::array::from_fn(|j| h[(i, j)])),
        }
    }

    /// Total potential energy (J) of the state of `r`: strain energy minus the pressure's
    /// work on the cavity (for tests of the contact force as the tube's work-conjugate).
    #[doc(hidden)]
    pub fn debug_potential_energy_j(&self, r: &Response) -> f64 {
        let b = self.outer_radius_m;
        let p = r.pressure_pa / self.mu_ref_pa;
        if self.params.ends == crate::params::Ends::Plugged {
            self.field_energy(&r.state.field.x, p) * self.mu_ref_pa * b * b * b
        } else {
            self.energy(r.state.x, p) * self.mu_ref_pa * b * b * self.params.geometry.length_m
        }
    }

    /// Both element evaluations at the same point (for the test that they agree).
    #[doc(hidden)]
    pub fn debug_element_evals(
        &self,
        v: [f64; 5],
        pressure_pa: f64,
    ) -> [(f64, [f64; 5], [[f64; 5]; 5]); 2] {
        let p = pressure_pa / self.mu_ref_pa;
        let pack = |d: ElementDerivs| (d.e, d.g, d.h);
        [
            pack(self.element_eval(&v, p)),
            pack(self.element_eval_general(&v, p)),
        ]
    }

    fn n_el(&self) -> usize {
        self.numerics.segment_elements
    }

    fn n_dof(&self) -> usize {
        3 * self.n_el() + 2
    }

    /// Element length, scaled by `B`.
    fn el_h(&self) -> f64 {
        self.params.geometry.length_m / self.outer_radius_m / self.n_el() as f64
    }

    /// Whether unknown `i` is held: the plugs' `b` and `lambda`, or `b` of a node on the tube.
    fn pinned(&self, i: usize, active: &[bool; MAX_NODES]) -> bool {
        let n = self.n_el();
        if i % 3 == 2 {
            return false;
        }
        let node = i / 3;
        node == 0 || node == n || (i.is_multiple_of(3) && active[node])
    }

    /// Midpoint values of element `e`.
    fn element_values(&self, x: &[f64], e: usize) -> [f64; 5] {
        self.element_point(x, e, 0.0)
    }

    /// Values of element `e` at `xi` in `[-1, 1]`.
    fn element_point(&self, x: &[f64], e: usize, xi: f64) -> [f64; 5] {
        let h = self.el_h();
        let (ni, nj) = (0.5 * (1.0 - xi), 0.5 * (1.0 + xi));
        let (bi, li, g, bj, lj) = (
            x[3 * e],
            x[3 * e + 1],
            x[3 * e + 2],
            x[3 * e + 3],
            x[3 * e + 4],
        );
        [
            ni * bi + nj * bj,
            ni * li + nj * lj,
            g,
            (bj - bi) / h,
            (lj - li) / h,
        ]
    }

    fn field_admissible(&self, x: &[f64]) -> bool {
        let n = self.n_el();
        let ok = |b: f64, l: f64| {
            b.is_finite() && l.is_finite() && l > 1e-3 && b > 0.0 && b * b - self.wall_c / l > 1e-9
        };
        (0..=n).all(|i| ok(x[b_dof(i)], x[l_dof(i)]))
            && (0..n).all(|e| {
                GAUSS_Z.iter().all(|&xi| {
                    let v = self.element_point(x, e, xi);
                    ok(v[0], v[1]) && v[2].is_finite()
                })
            })
    }

    /// Scaled total energy `Pi / (mu_ref B^3)` only.
    fn field_energy(&self, x: &[f64], p_scaled: f64) -> f64 {
        let w = self.el_h() / GAUSS_Z.len() as f64;
        (0..self.n_el())
            .flat_map(|e| GAUSS_Z.map(|xi| (e, xi)))
            .map(|(e, xi)| {
                let v = self.element_point(x, e, xi);
                w * self.section_energy(v[0], v[1], v[2], Some((v[3], v[4])), p_scaled)
            })
            .sum()
    }

    /// Scaled total energy, gradient and (unconstrained) banded Hessian.
    fn field_eval(&self, x: &[f64], p_scaled: f64, g: &mut [f64]) -> Option<(f64, Band)> {
        let mut band = Band::zero(self.n_dof());
        let e = self.field_eval_into(x, p_scaled, g, &mut band)?;
        Some((e, band))
    }

    /// [`Actuator::field_eval`] into a given matrix (no copies of it).
    fn field_eval_into(
        &self,
        x: &[f64],
        p_scaled: f64,
        g: &mut [f64],
        band: &mut Band,
    ) -> Option<f64> {
        let h = self.el_h();
        let maps = GAUSS_Z.map(|xi| (xi, element_map(h, xi)));
        let w = h / GAUSS_Z.len() as f64;
        band.reset(self.n_dof());
        g[..self.n_dof()].iter_mut().for_each(|v| *v = 0.0);
        let mut energy = 0.0;
        for e in 0..self.n_el() {
            let o = 3 * e;
            for (xi, t) in &maps {
                let v = self.element_point(x, e, *xi);
                let d = self.element_eval(&v, p_scaled);
                energy += d.e * w;
                // T^T g w and T^T H T w, T the (sparse) element map.
                for i in 0..5 {
                    let ([ri, si], [ci, di]) = (MAP_ROWS[i], t[i]);
                    g[o + i] += (ci * d.g[ri] + di * d.g[si]) * w;
                    for j in i..5 {
                        let ([rj, sj], [cj, dj]) = (MAP_ROWS[j], t[j]);
                        let hij = ci * (cj * d.h[ri][rj] + dj * d.h[ri][sj])
                            + di * (cj * d.h[si][rj] + dj * d.h[si][sj]);
                        band.a[o + i][j - i] += hij * w;
                    }
                }
            }
        }
        let finite = energy.is_finite()
            && g[..self.n_dof()].iter().all(|v| v.is_finite())
            && band.a[..self.n_dof()]
                .iter()
                .flatten()
                .all(|v| v.is_finite());
        finite.then_some(energy)
    }

    /// Gradient of the scaled cavity volume `int pi (b^2 lambda - (1 - A^2/B^2)) dZ`.
    fn field_dvolume(&self, x: &[f64], dv: &mut [f64]) {
        let h = self.el_h();
        dv[..self.n_dof()].iter_mut().for_each(|v| *v = 0.0);
        for e in 0..self.n_el() {
            for xi in GAUSS_Z {
                let t = element_map(h, xi);
                let v = self.element_point(x, e, xi);
                let dvv = [2.0 * PI * v[0] * v[1], PI * v[0] * v[0], 0.0, 0.0, 0.0];
                for i in 0..5 {
                    let ([ri, si], [ci, di]) = (MAP_ROWS[i], t[i]);
                    dv[3 * e + i] += (ci * dvv[ri] + di * dvv[si]) * (h / GAUSS_Z.len() as f64);
                }
            }
        }
    }

    /// The constrained Hessian's factor.
    fn constrained_factor(&self, h: &Band, active: &[bool; MAX_NODES]) -> Option<Band> {
        let mut c = *h;
        for i in 0..self.n_dof() {
            if self.pinned(i, active) {
                c.pin(i);
            }
        }
        c.cholesky()
    }

    /// Newton corrector at a fixed active set, into `c`; false if it does not converge
    /// (`c` then holds no equilibrium).
    fn field_correct(
        &self,
        x0: &[f64; MAX_DOF],
        p_scaled: f64,
        active: &[bool; MAX_NODES],
        c: &mut FieldCorrected,
    ) -> bool {
        let n = self.n_dof();
        let rt = self.tube_rb.unwrap_or(f64::INFINITY);
        let x = &mut c.x;
        *x = *x0;
        for node in 0..=self.n_el() {
            if node == 0 || node == self.n_el() {
                x[b_dof(node)] = 1.0;
                x[l_dof(node)] = 1.0;
            } else if active[node] {
                x[b_dof(node)] = rt;
            }
        }
        c.g = [0.0; MAX_DOF];
        c.active = *active;
        let (g, hband, factor) = (&mut c.g, &mut c.h, &mut c.factor);
        let mut damped = false;
        let mut prev_step = f64::INFINITY;
        let mut step = [0.0; MAX_DOF];
        // Trial points; only the first n entries are read.
        let mut xt = *x;
        for it in 0..self.numerics.max_newton_iterations {
            if !self.field_admissible(x) {
                return false;
            }
            if self.field_eval_into(x, p_scaled, g, hband).is_none() {
                return false;
            }
            factor.n = n;
            factor.a[..n].copy_from_slice(&hband.a[..n]);
            for i in 0..n {
                if self.pinned(i, active) {
                    factor.pin(i);
                }
            }
            if !factor.factor_in_place() {
                return false;
            }
            for i in 0..n {
                step[i] = if self.pinned(i, active) { 0.0 } else { -g[i] };
            }
            factor.solve(&mut step[..n]);
            let nmax = step[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if !nmax.is_finite() {
                return false;
            }
            let mut scale = 1.0;
            if nmax > MAX_NEWTON_STEP {
                scale = MAX_NEWTON_STEP / nmax;
                damped = true;
            }
            let mut t = scale;
            loop {
                for i in 0..n {
                    xt[i] = x[i] + t * step[i];
                }
                if self.field_admissible(&xt) && self.field_energy(&xt, p_scaled).is_finite() {
                    break;
                }
                t *= 0.5;
                damped = true;
                if t < 1e-6 * scale {
                    return false;
                }
            }
            // Unknowns past n stay as in x0 (they are not solved for).
            x[..n].copy_from_slice(&xt[..n]);
            let moved = t * nmax;
            // Converged when the step is below the tolerance, or when, converging
            // quadratically, what remains after it (about step^2 / previous step) is: the
            // same accuracy one Hessian earlier.
            let quadratic = t == 1.0 && prev_step.is_finite() && moved < 1e-3 * prev_step;
            let converged = moved <= self.numerics.step_tolerance
                || (quadratic && moved * moved / prev_step <= self.numerics.step_tolerance);
            prev_step = moved;
            if converged {
                // First-order update of the gradient to the final point (it gives the
                // contact reactions).
                let mut hs = [0.0; MAX_DOF];
                let ts = step.map(|v| v * t);
                hband.mul(&ts[..n], &mut hs[..n]);
                for i in 0..n {
                    g[i] += hs[i];
                }
                c.iterations = it + 1;
                c.damped = damped;
                return true;
            }
        }
        false
    }

    /// Equilibrium near `pred` with the contact active set found by passes of the corrector,
    /// into `c`; false if there is none.
    fn field_equilibrium(
        &self,
        p_scaled: f64,
        pred: &[f64; MAX_DOF],
        c: &mut FieldCorrected,
    ) -> bool {
        let n = self.n_el();
        let mut active = [false; MAX_NODES];
        let Some(rt) = self.tube_rb else {
            return self.field_correct(pred, p_scaled, &active, c);
        };
        for (node, a) in active.iter_mut().enumerate().take(n).skip(1) {
            *a = pred[b_dof(node)] >= rt;
        }
        for _ in 0..MAX_ACTIVE_SET_PASSES {
            if !self.field_correct(pred, p_scaled, &active, c) {
                return false;
            }
            let mut changed = false;
            // Take on every node inside the tube; otherwise release the node pulling
            // hardest on it (one at a time, so the set does not oscillate).
            let mut worst_pull = (0.0, 0);
            for node in 1..n {
                let b = c.x[b_dof(node)];
                if active[node] {
                    let reaction = -c.g[b_dof(node)];
                    if reaction < worst_pull.0 {
                        worst_pull = (reaction, node);
                    }
                } else if b > rt {
                    active[node] = true;
                    changed = true;
                }
            }
            if !changed && worst_pull.1 != 0 {
                active[worst_pull.1] = false;
                changed = true;
            }
            if !changed {
                return true;
            }
        }
        false
    }

    /// The unloaded resolved state.
    pub(super) fn resolved_rest(&self) -> Result<State, ParamError> {
        let mut x = [0.0; MAX_DOF];
        for node in 0..=self.n_el() {
            x[b_dof(node)] = 1.0;
            x[l_dof(node)] = 1.0;
        }
        let mut active = [false; MAX_NODES];
        if let Some(rt) = self.tube_rb {
            for a in active.iter_mut().take(self.n_el()).skip(1) {
                *a = rt <= 1.0;
            }
        }
        let mut g = [0.0; MAX_DOF];
        let bad = ParamError::Invalid {
            field: "params",
            reason: "give an unloaded state that is not stable (check moduli)",
        };
        let (_, h) = self.field_eval(&x, 0.0, &mut g).ok_or(bad.clone())?;
        let factor = self.constrained_factor(&h, &active).ok_or(bad)?;
        let dxdp = self.field_tangent(&x, &factor, &active);
        let mut field = Field::ZERO;
        field.x = x;
        field.dxdp = dxdp;
        Ok(State {
            pressure_pa: 0.0,
            x: [1.0, 1.0, 0.0],
            dxdp: [0.0; 3],
            in_contact: active.iter().any(|a| *a),
            field,
        })
    }

    /// `dx/dp` (per Pa) at a factorised equilibrium: `H dx = dV / mu_ref` on the free unknowns.
    fn field_tangent(
        &self,
        x: &[f64; MAX_DOF],
        factor: &Band,
        active: &[bool; MAX_NODES],
    ) -> [f64; MAX_DOF] {
        let n = self.n_dof();
        let mut dv = [0.0; MAX_DOF];
        self.field_dvolume(x, &mut dv);
        for (i, v) in dv.iter_mut().enumerate().take(n) {
            if self.pinned(i, active) {
                *v = 0.0;
            }
        }
        factor.solve(&mut dv[..n]);
        dv.map(|v| v / self.mu_ref_pa)
    }

    /// Pressure continuation of the resolved model (same acceptance rules as the uniform one).
    pub(super) fn resolved_continuation(
        &self,
        start: &State,
        pressure_pa: f64,
    ) -> Result<Response, SolveError> {
        let mu = self.mu_ref_pa;
        let n = self.n_dof();
        let target = pressure_pa / mu;
        let mut cur_p = start.pressure_pa / mu;
        let mut cur_x = start.field.x;
        let mut cur_dx = start.field.dxdp.map(|v| v * mu);
        if !self.field_admissible(&cur_x) {
            return Err(SolveError::NotConverged { pressure_pa });
        }
        let mut h = target - cur_p;
        let mut work = FieldCorrected::new(n);
        let unstable = |kind, last: f64| SolveError::Unstable {
            kind,
            last_stable_pressure_pa: last * mu,
            requested_pa: pressure_pa,
        };
        for _ in 0..MAX_CONTINUATION_STEPS {
            let remaining = target - cur_p;
            let mut step = if remaining.abs() <= h.abs() {
                remaining
            } else {
                h
            };
            let move_max = cur_dx[..n].iter().fold(0.0f64, |m, v| m.max(v.abs())) * step.abs();
            if move_max > MAX_PREDICTOR_STEP {
                step *= MAX_PREDICTOR_STEP / move_max;
            }
            let pt = cur_p + step;
            let mut pred = cur_x;
            for i in 0..n {
                pred[i] += cur_dx[i] * step;
            }
            let accepted = self
                .field_equilibrium(pt, &pred, &mut work)
                .then_some(&work)
                .and_then(|c| {
                    let jump = (0..n).fold(0.0f64, |m, i| m.max((c.x[i] - pred[i]).abs()));
                    let ok = !c.damped
                        && c.iterations <= ACCEPT_ITERATIONS
                        && jump <= MAX_CORRECTOR_JUMP;
                    if !ok {
                        return None;
                    }
                    self.field_response(pt * mu, c)
                });
            match accepted {
                Some(r) => {
                    let bmax = (0..=self.n_el())
                        .map(|i| r.state.field.x[b_dof(i)])
                        .fold(0.0f64, f64::max);
                    if bmax > self.numerics.max_radial_stretch {
                        return Err(unstable(Instability::RunAway, cur_p));
                    }
                    cur_p = pt;
                    cur_x = r.state.field.x;
                    cur_dx = r.state.field.dxdp.map(|v| v * mu);
                    if pt == target {
                        let mut r = r;
                        r.pressure_pa = pressure_pa;
                        r.state.pressure_pa = pressure_pa;
                        return Ok(r);
                    }
                    h = step * 2.0;
                }
                None => {
                    h = step * 0.5;
                    if h.abs() < MIN_STEP_SCALED {
                        return if step > 0.0 {
                            Err(unstable(Instability::LimitPoint, cur_p))
                        } else {
                            Err(SolveError::NotConverged {
                                pressure_pa: pt * mu,
                            })
                        };
                    }
                }
            }
        }
        Err(SolveError::NotConverged { pressure_pa })
    }

    /// Smallest eigenvalue of the constrained Hessian on the free unknowns, by inverse
    /// iteration with its factor.
    fn field_margin(&self, factor: &Band, active: &[bool; MAX_NODES]) -> f64 {
        let n = self.n_dof();
        // A smooth start with every sign pattern's component (the same for every solve: the
        // sines once per process).
        static START: std::sync::OnceLock<[f64; MAX_DOF]> = std::sync::OnceLock::new();
        let start = START.get_or_init(|| std::array::from_fn(|i| 1.0 + 0.1 * (i as f64).sin()));
        let mut v = [0.0; MAX_DOF];
        for (i, vi) in v.iter_mut().enumerate().take(n) {
            if !self.pinned(i, active) {
                *vi = start[i];
            }
        }
        let mut est = f64::INFINITY;
        for _ in 0..MARGIN_ITERATIONS {
            let norm = v[..n].iter().map(|a| a * a).sum::<f64>().sqrt();
            if norm == 0.0 || !norm.is_finite() {
                return est;
            }
            v[..n].iter_mut().for_each(|a| *a /= norm);
            factor.solve(&mut v[..n]);
            let grow = v[..n].iter().map(|a| a * a).sum::<f64>().sqrt();
            est = 1.0 / grow;
        }
        est
    }

    /// Closed-form outputs of a field (no solve): middle-two-thirds averages and ends.
    fn field_outputs(&self, x: &[f64]) -> [f64; 8] {
        let n = self.n_el();
        let big_b = self.outer_radius_m;
        let h = self.el_h();
        let total = h * n as f64;
        let (za, zb) = (total / 6.0, 5.0 * total / 6.0);
        // Integrals over [za, zb] of b, lambda (linear in each element) and gamma.
        let (mut ib, mut il, mut ig) = (0.0, 0.0, 0.0);
        let (mut len, mut phi, mut vol) = (0.0, 0.0, 0.0);
        for e in 0..n {
            let v = self.element_values(x, e);
            let (z0, z1) = (h * e as f64, h * (e + 1) as f64);
            let w = (z1.min(zb) - z0.max(za)).max(0.0);
            // Linear in the element: the mean over the overlap is the value at its middle.
            let zm = 0.5 * (z0.max(za) + z1.min(zb)) - 0.5 * (z0 + z1);
            ib += w * (v[0] + v[3] * zm);
            il += w * (v[1] + v[4] * zm);
            ig += w * v[2];
            len += h * v[1];
            phi += h * v[2];
            for xi in GAUSS_Z {
                let q = self.element_point(x, e, xi);
                vol += h / GAUSS_Z.len() as f64 * PI * (q[0] * q[0] * q[1] - self.wall_c);
            }
        }
        // Mid-length: the mean of the two central elements' midpoint values.
        let mid = n / 2;
        let (left, right) = (self.element_values(x, mid - 1), self.element_values(x, mid));
        let (bm, lm) = (0.5 * (left[0] + right[0]), 0.5 * (left[1] + right[1]));
        let span = zb - za;
        [
            il / span,
            ib / span,
            ig / il / big_b,
            phi,
            2.0 * bm * big_b,
            (bm * bm - self.wall_c / lm).max(0.0).sqrt() * big_b,
            len * big_b,
            vol * big_b.powi(3),
        ]
    }

    fn field_sensitivity(&self, x: &[f64; MAX_DOF], dx: &[f64; MAX_DOF]) -> Sensitivity {
        // The outputs are closed-form maps of the unknowns (linear or rational): their
        // directional derivative along the exact tangent, by a central difference of the map.
        let amax = dx.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if amax == 0.0 {
            return Sensitivity::default();
        }
        let eps = 1e-6 / amax;
        let (mut xp, mut xm) = (*x, *x);
        for i in 0..self.n_dof() {
            xp[i] += eps * dx[i];
            xm[i] -= eps * dx[i];
        }
        let (op, om) = (self.field_outputs(&xp), self.field_outputs(&xm));
        let d = |k: usize| (op[k] - om[k]) / (2.0 * eps);
        Sensitivity {
            axial_stretch: d(0),
            radial_stretch: d(1),
            twist_rad_per_m: d(2),
            twist_angle_rad: d(3),
            outer_diameter_m: d(4),
            length_m: d(6),
            cavity_volume_m3: d(7),
            contact_pressure_pa: 0.0,
            contact_normal_force_n: 0.0,
        }
    }

    /// Tributary deformed length of node `i` (scaled by `B`), and its derivative along `dx`.
    fn tributary(&self, x: &[f64], dx: &[f64], node: usize) -> (f64, f64) {
        let h = self.el_h();
        let mut l = 0.0;
        let mut dl = 0.0;
        for e in [node.wrapping_sub(1), node] {
            if e < self.n_el() {
                l += 0.25 * h * (x[l_dof(e)] + x[l_dof(e + 1)]);
                dl += 0.25 * h * (dx[l_dof(e)] + dx[l_dof(e + 1)]);
            }
        }
        (l, dl)
    }

    /// Contact outputs `(peak pressure Pa, length m, normal force N)` and their derivatives
    /// from the nodal reactions `-g` (scaled) and their derivatives `dr` along `dx`.
    fn field_contact(
        &self,
        x: &[f64],
        dx: &[f64],
        g: &[f64],
        dr: &[f64],
        active: &[bool; MAX_NODES],
    ) -> ([f64; 3], [f64; 3]) {
        let big_b = self.outer_radius_m;
        let force = self.mu_ref_pa * big_b * big_b;
        let mut out = [0.0; 3];
        let mut d = [0.0; 3];
        for node in 1..self.n_el() {
            if !active[node] {
                continue;
            }
            let reaction = -g[b_dof(node)] * force;
            let d_reaction = dr[b_dof(node)] * force;
            let (l, dl) = self.tributary(x, dx, node);
            let ring = 2.0 * PI * x[b_dof(node)] * big_b * l * big_b;
            let pc = reaction / ring;
            let dpc = d_reaction / ring - pc * dl / l;
            if pc > out[0] {
                out[0] = pc;
                d[0] = dpc;
            }
            out[1] += l * big_b;
            d[1] += dl * big_b;
            out[2] += reaction;
            d[2] += d_reaction;
        }
        (out, d)
    }

    /// Outputs at a converged resolved point; `None` if it is not stable.
    fn field_response(&self, pressure_pa: f64, c: &FieldCorrected) -> Option<Response> {
        let n = self.n_dof();
        let mu = self.mu_ref_pa;
        let big_b = self.outer_radius_m;
        let margin = self.field_margin(&c.factor, &c.active);
        if margin.is_nan() || margin <= 0.0 {
            return None;
        }
        let dxdp = self.field_tangent(&c.x, &c.factor, &c.active);
        // Reactions' pressure derivative: d(-g)/dp' = dV - H dx/dp' (per scaled pressure).
        let dxs = dxdp.map(|v| v * mu);
        let mut hdx = [0.0; MAX_DOF];
        c.h.mul(&dxs[..n], &mut hdx[..n]);
        let mut dv = [0.0; MAX_DOF];
        self.field_dvolume(&c.x, &mut dv);
        let mut dr = [0.0; MAX_DOF];
        for i in 0..n {
            // Per Pa: divide the scaled-pressure derivative by mu.
            dr[i] = (dv[i] - hdx[i]) / mu;
        }
        let (contact, d_contact) = self.field_contact(&c.x, &dxdp, &c.g, &dr, &c.active);
        let in_contact = c.active.iter().any(|a| *a);
        let o = self.field_outputs(&c.x);
        let mid = self.n_el() / 2;
        // Fibers at mid-length, where they are stretched most.
        let v = self.element_values(&c.x, mid.min(self.n_el() - 1));
        let mut fiber_stretch = [0.0; MAX_FIBER_FAMILIES];
        let mut fiber_tension_n = [0.0; MAX_FIBER_FAMILIES];
        for (i, f) in self.params.fibers.iter().enumerate() {
            let hoop = v[0] * (self.f_cos[i] + v[2] * self.f_sin[i]);
            let axial2 = (v[1] * v[1] + v[3] * v[3]) * self.f_sin[i] * self.f_sin[i];
            fiber_stretch[i] = (hoop * hoop + axial2).sqrt();
            fiber_tension_n[i] = super::strand_tension_n(f, fiber_stretch[i]);
        }
        let mut field = Field::ZERO;
        field.x = c.x;
        field.dxdp = dxdp;
        let summary = [c.x[b_dof(mid)], o[0], o[2] * big_b * o[0]];
        Some(Response {
            pressure_pa,
            axial_stretch: o[0],
            radial_stretch: o[1],
            twist_rad_per_m: o[2],
            twist_angle_rad: o[3],
            outer_diameter_m: o[4],
            inner_radius_m: o[5],
            length_m: o[6],
            cavity_volume_m3: o[7],
            fiber_count: self.nf,
            fiber_stretch,
            fiber_tension_n,
            contact_pressure_pa: contact[0],
            contact_length_m: contact[1],
            contact_normal_force_n: contact[2],
            d_dp: Sensitivity {
                contact_pressure_pa: d_contact[0],
                contact_normal_force_n: d_contact[2],
                ..self.field_sensitivity(&c.x, &dxdp)
            },
            stability_margin: margin,
            state: State {
                pressure_pa,
                x: summary,
                dxdp: [0.0; 3],
                in_contact,
                field,
            },
        })
    }

    /// Implicit differentiation of a resolved equilibrium with respect to a fit parameter
    /// (see [`Actuator::parameter_sensitivity`]): `dx/dtheta = -H^-1 dG/dtheta` on the free
    /// unknowns, the reactions move by `-(dG/dtheta + H dx)`.
    pub(super) fn resolved_parameter_sensitivity(
        &self,
        r: &Response,
        param: crate::FitParameter,
    ) -> Result<Sensitivity, ParamError> {
        let n = self.n_dof();
        let theta = self.params.get(param);
        let step = 1e-6
            * theta.abs().max(1.0)
            * if matches!(param, crate::FitParameter::FiberAngleOffsetRad) {
                1e-3
            } else {
                1.0
            };
        let side = |v: f64| Actuator::new(self.params.with(param, v), self.numerics);
        let (lo, hi) = self.params.difference_points(param, step);
        let (plus, minus) = (side(hi)?, side(lo)?);
        let x = r.state.field.x;
        let p = r.pressure_pa;
        let big_b3 = self.outer_radius_m.powi(3);
        // Physical energy gradients `dPi/dx` (J per scaled unknown).
        let phys = |a: &Actuator, g: &mut [f64; MAX_DOF]| {
            a.field_eval(&x, p / a.mu_ref_pa, g).map(|(_, h)| {
                g.iter_mut().for_each(|v| *v *= a.mu_ref_pa * big_b3);
                h
            })
        };
        let (mut gp, mut gm, mut g0) = ([0.0; MAX_DOF], [0.0; MAX_DOF], [0.0; MAX_DOF]);
        let fail = ParamError::Invalid {
            field: "params",
            reason: "give a perturbed model whose energy is not finite at this state",
        };
        phys(&plus, &mut gp).ok_or(fail.clone())?;
        phys(&minus, &mut gm).ok_or(fail.clone())?;
        let h = phys(self, &mut g0).ok_or(fail.clone())?;
        let scale = self.mu_ref_pa * big_b3;
        let mut dg = [0.0; MAX_DOF];
        for i in 0..n {
            dg[i] = (gp[i] - gm[i]) / (hi - lo);
        }
        let mut active = [false; MAX_NODES];
        if r.state.in_contact
            && let Some(rt) = self.tube_rb
        {
            for (node, a) in active.iter_mut().enumerate().take(self.n_el()).skip(1) {
                *a = x[b_dof(node)] >= rt;
            }
        }
        let factor = self.constrained_factor(&h, &active).ok_or(fail)?;
        let mut dx = [0.0; MAX_DOF];
        for i in 0..n {
            dx[i] = if self.pinned(i, &active) {
                0.0
            } else {
                -dg[i] / scale
            };
        }
        factor.solve(&mut dx[..n]);
        let mut kin = self.field_sensitivity(&x, &dx);
        if r.state.in_contact {
            // Reactions -G/B per node: d(-G) = -(dG/dtheta + H_phys dx), in the scaled
            // gradient's units for field_contact.
            let mut hdx = [0.0; MAX_DOF];
            h.mul(&dx[..n], &mut hdx[..n]);
            let mut dr = [0.0; MAX_DOF];
            let mut gs = [0.0; MAX_DOF];
            for i in 0..n {
                dr[i] = -(dg[i] / scale + hdx[i]);
                gs[i] = g0[i] / scale;
            }
            // field_contact scales reactions by mu_ref B^2; a modulus change alters the
            // scale itself, so express both in this model's scale.
            let (_, d) = self.field_contact(&x, &dx, &gs, &dr, &active);
            kin.contact_pressure_pa = d[0];
            kin.contact_normal_force_n = d[2];
        }
        Ok(kin)
    }

    /// The state along the segment: one point per node (plugged ends), or the uniform
    /// section at both ends and mid-length (uniform ends). Allocates: for reports.
    pub fn profile(&self, r: &Response) -> Vec<ProfilePoint> {
        let big_b = self.outer_radius_m;
        if self.params.ends != crate::params::Ends::Plugged {
            let len = self.params.geometry.length_m;
            return [0.0, 0.5, 1.0]
                .iter()
                .map(|f| ProfilePoint {
                    reference_z_m: f * len,
                    z_m: f * r.length_m,
                    outer_diameter_m: r.outer_diameter_m,
                    contact_pressure_pa: r.contact_pressure_pa,
                })
                .collect();
        }
        let x = r.state.field.x;
        let mut g = [0.0; MAX_DOF];
        let ok = self
            .field_eval(&x, r.pressure_pa / self.mu_ref_pa, &mut g)
            .is_some();
        let h = self.el_h();
        let rt = self.tube_rb.unwrap_or(f64::INFINITY);
        let force = self.mu_ref_pa * big_b * big_b;
        let mut z = 0.0;
        let mut out = Vec::with_capacity(self.n_el() + 1);
        for node in 0..=self.n_el() {
            if node > 0 {
                z += h * self.element_values(&x, node - 1)[1];
            }
            let b = x[b_dof(node)];
            let on_tube = ok && node > 0 && node < self.n_el() && r.state.in_contact && b >= rt;
            let pc = if on_tube {
                let (l, _) = self.tributary(&x, &x, node);
                (-g[b_dof(node)] * force / (2.0 * PI * b * big_b * l * big_b)).max(0.0)
            } else {
                0.0
            };
            out.push(ProfilePoint {
                reference_z_m: h * node as f64 * big_b,
                z_m: z * big_b,
                outer_diameter_m: 2.0 * b * big_b,
                contact_pressure_pa: pc,
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ActuatorParams, Ends, Geometry, Numerics};

    #[test]
    fn the_band_solve_inverts_the_band_product() {
        for n in [1, 3, 4, 5, 9, 26] {
            // Diagonally dominant, so positive definite; one pinned row.
            let mut h = Band::zero(n);
            for i in 0..n {
                h.a[i][0] = 10.0 + i as f64;
                for k in 1..=HB {
                    h.a[i][k] = if i + k < n {
                        1.0 / (1.0 + (i * k) as f64)
                    } else {
                        0.0
                    };
                }
            }
            h.pin(n / 2);
            let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin() + 0.3).collect();
            let mut x = rhs.clone();
            h.cholesky().unwrap().solve(&mut x);
            let mut back = vec![0.0; n];
            h.mul(&x, &mut back);
            for i in 0..n {
                assert!(
                    (back[i] - rhs[i]).abs() < 1e-13,
                    "n {n} row {i}: {} vs {}",
                    back[i],
                    rhs[i]
                );
            }
        }
    }

    #[test]
    fn the_closed_form_element_matches_the_jet_one() {
        let mut params = ActuatorParams::with_kevlar(Geometry::worm_section(25e-3), &[70.0, -30.0])
            .with_ends(Ends::Plugged);
        params.fibers[1].slack_strain = 0.02;
        let act = Actuator::new(params, Numerics::default()).unwrap();
        for v in [
            [1.0, 1.0, 0.0, 0.0, 0.0],
            [1.6, 0.9, 0.05, 0.4, -0.03],
            [1.2, 1.1, -0.2, -0.7, 0.2],
            [1.02, 1.02, 0.01, 0.1, -0.01],
        ] {
            let (a, b) = (act.element_eval(&v, 0.7), act.element_eval_jet(&v, 0.7));
            let close = |x: f64, y: f64| (x - y).abs() <= 1e-13 * y.abs().max(1.0);
            assert!(close(a.e, b.e), "{} vs {}", a.e, b.e);
            for i in 0..5 {
                assert!(close(a.g[i], b.g[i]), "g{i} {} vs {}", a.g[i], b.g[i]);
                for j in 0..5 {
                    assert!(
                        close(a.h[i][j], b.h[i][j]),
                        "h{i}{j} {} vs {}",
                        a.h[i][j],
                        b.h[i][j]
                    );
                }
            }
        }
    }
}
