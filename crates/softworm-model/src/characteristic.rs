//! A segment's loading path tabulated once, for fast warm starts and the inverse map.
//!
//! The controller asks "what pressure gives this stroke / this holding force?" every
//! control step. The table (built at construction, fixed size, no heap) brackets the answer
//! on the stable branch from rest; a safeguarded Newton iteration on the exact model then
//! finishes it in a few warm-started forward solves.

use crate::solver::{Actuator, Instability, Response, SolveError, State};

/// Number of intervals in the table.
pub const TABLE_INTERVALS: usize = 64;

/// A motion or force to achieve by choosing the pressure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Target {
    /// Axial stretch `l/L`.
    AxialStretch(f64),
    /// Radial stretch `b/B`.
    RadialStretch(f64),
    /// Outer diameter (m).
    OuterDiameterM(f64),
    /// Twist per deformed length (rad/m), signed.
    TwistRadPerM(f64),
    /// Rotation of the free end (rad), signed.
    TwistAngleRad(f64),
    /// Friction force the segment can hold against the surrounding tube (N).
    AnchoringForceN {
        /// Holding force wanted (N).
        force_n: f64,
        /// Coulomb friction coefficient between segment and tube.
        friction_coefficient: f64,
    },
}

impl Target {
    /// `(value - target, d value / dp)` at a response.
    fn residual(&self, r: &Response) -> (f64, f64) {
        match *self {
            Self::AxialStretch(t) => (r.axial_stretch - t, r.d_dp.axial_stretch),
            Self::RadialStretch(t) => (r.radial_stretch - t, r.d_dp.radial_stretch),
            Self::OuterDiameterM(t) => (r.outer_diameter_m - t, r.d_dp.outer_diameter_m),
            Self::TwistRadPerM(t) => (r.twist_rad_per_m - t, r.d_dp.twist_rad_per_m),
            Self::TwistAngleRad(t) => (r.twist_angle_rad - t, r.d_dp.twist_angle_rad),
            Self::AnchoringForceN {
                force_n,
                friction_coefficient,
            } => (
                r.anchoring_force_n(friction_coefficient) - force_n,
                friction_coefficient * r.d_dp.contact_normal_force_n,
            ),
        }
    }

    fn value(&self) -> f64 {
        match *self {
            Self::AxialStretch(t)
            | Self::RadialStretch(t)
            | Self::OuterDiameterM(t)
            | Self::TwistRadPerM(t)
            | Self::TwistAngleRad(t) => t,
            Self::AnchoringForceN { force_n, .. } => force_n,
        }
    }

    /// Convergence tolerance on the residual: relative, with a tiny absolute floor so a
    /// zero target (no twist) still converges.
    fn tolerance(&self) -> f64 {
        1e-12 + 1e-10 * self.value().abs()
    }

    /// Short human name with unit.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::AxialStretch(_) => "axial stretch",
            Self::RadialStretch(_) => "radial stretch b/B",
            Self::OuterDiameterM(_) => "outer diameter (m)",
            Self::TwistRadPerM(_) => "twist (rad/m)",
            Self::TwistAngleRad(_) => "twist angle (rad)",
            Self::AnchoringForceN { .. } => "anchoring force (N)",
        }
    }
}

/// Outputs read off the tabulated path by cubic Hermite interpolation (no solve).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Interpolated {
    /// Pressure (Pa).
    pub pressure_pa: f64,
    /// `l/L`.
    pub axial_stretch: f64,
    /// Deformed length end to end (m); `axial_stretch * L` with uniform ends, less with
    /// plugged ends (the wall at the plugs does not stretch).
    pub length_m: f64,
    /// `b/B`.
    pub radial_stretch: f64,
    /// Outer diameter (m): of the uniform section, or at mid-length with plugged ends.
    pub outer_diameter_m: f64,
    /// End twist angle (rad).
    pub twist_angle_rad: f64,
    /// Twist per deformed length (rad/m), as [`crate::Response::twist_rad_per_m`].
    pub twist_rad_per_m: f64,
    /// Cavity volume (m^3).
    pub cavity_volume_m3: f64,
    /// `dV/dp` (m^3/Pa).
    pub compliance_m3_per_pa: f64,
    /// Normal force on the tube (N).
    pub contact_normal_force_n: f64,
    /// Inner radius (m).
    pub inner_radius_m: f64,
}

/// Why no pressure was found.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum InverseError {
    /// The target or the pressure bound is not a usable number.
    #[error("invalid inverse request: {0}")]
    InvalidRequest(&'static str),
    /// An anchoring force was asked of a segment with no surrounding tube.
    #[error("anchoring force needs a surrounding tube in the actuator description")]
    NoTube,
    /// No pressure in `[0, max]` on the stable branch gives the target.
    #[error(
        "{what} = {target:.6} is not reachable below {:.1} kPa on the stable branch (reachable: {reachable_min:.6} to {reachable_max:.6})",
        .max_pressure_pa / 1e3
    )]
    Unreachable {
        /// Which quantity.
        what: &'static str,
        /// Wanted value.
        target: f64,
        /// Highest pressure searched (Pa): the given maximum or the stability limit.
        max_pressure_pa: f64,
        /// Smallest value seen on `[0, max]`.
        reachable_min: f64,
        /// Largest value seen on `[0, max]`.
        reachable_max: f64,
    },
    /// The forward solve failed.
    #[error(transparent)]
    Solve(#[from] SolveError),
}

/// The loading path of one segment, tabulated from 0 to a maximum pressure.
#[derive(Clone, Debug)]
pub struct Characteristic {
    actuator: Actuator,
    table: [Response; TABLE_INTERVALS + 1],
    /// Entries `0..n_valid` are stable equilibria.
    n_valid: usize,
    spacing_pa: f64,
    limit: Option<(Instability, f64)>,
    /// Where contact with the tube begins, seen from the free side and from the contact side:
    /// the path has a kink there, so interpolation splits its interval at it.
    onset: Option<(Response, Response)>,
}

/// Characteristics built in this process, by the actuator's content (its parameters and
/// numerics, as their exact `Debug` text: every `f64` there round-trips) and the table's
/// range. Building one costs thousands of solves; the plant, the controller, a sweep and a
/// test all build the same few.
static BUILT: std::sync::Mutex<Vec<(String, Characteristic)>> = std::sync::Mutex::new(Vec::new());

/// Most characteristics [`Characteristic::shared`] keeps (the oldest goes first).
pub const SHARED_CAPACITY: usize = 32;

impl Characteristic {
    /// [`Characteristic::new`], built once per process for each actuator content and range
    /// and copied from then on: the copy is the same, bit for bit, as a fresh build (the
    /// build is deterministic). Errors are not kept: a failing build is tried again.
    pub fn shared(actuator: Actuator, max_pressure_pa: f64) -> Result<Self, SolveError> {
        let key = format!(
            "{:?}|{:?}|{:#x}",
            actuator.params(),
            actuator.numerics(),
            max_pressure_pa.to_bits()
        );
        let lock = || BUILT.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((_, c)) = lock().iter().find(|(k, _)| *k == key) {
            return Ok(c.clone());
        }
        // Built outside the lock: two threads may both build the same one, never wait.
        let c = Self::new(actuator, max_pressure_pa)?;
        let mut built = lock();
        if !built.iter().any(|(k, _)| *k == key) {
            if built.len() >= SHARED_CAPACITY {
                built.remove(0);
            }
            built.push((key, c.clone()));
        }
        Ok(c)
    }

    /// Forgets every table [`Characteristic::shared`] kept (their memory, or to time a
    /// build from nothing); the next call builds again.
    pub fn clear_shared() {
        BUILT.lock().unwrap_or_else(|p| p.into_inner()).clear();
    }

    /// Tabulates the path from rest to `max_pressure_pa` (or to the stability limit, if the
    /// path ends before).
    pub fn new(actuator: Actuator, max_pressure_pa: f64) -> Result<Self, SolveError> {
        if !(max_pressure_pa.is_finite() && max_pressure_pa > 0.0) {
            return Err(SolveError::InvalidPressure(max_pressure_pa));
        }
        let rest = actuator.solve(0.0)?;
        let mut table = [rest; TABLE_INTERVALS + 1];
        let spacing_pa = max_pressure_pa / TABLE_INTERVALS as f64;
        let mut n_valid = 1;
        let mut limit = None;
        for i in 1..=TABLE_INTERVALS {
            match actuator.solve_from(&table[i - 1].state, spacing_pa * i as f64) {
                Ok(r) => {
                    table[i] = r;
                    n_valid = i + 1;
                }
                Err(SolveError::Unstable {
                    kind,
                    last_stable_pressure_pa,
                    ..
                }) => {
                    limit = Some((kind, last_stable_pressure_pa));
                    // Keep the last stable state as the table's final entry, so lookups
                    // and interpolation reach the end of the branch.
                    if last_stable_pressure_pa > table[i - 1].pressure_pa
                        && let Ok(r) =
                            actuator.solve_from(&table[i - 1].state, last_stable_pressure_pa)
                    {
                        table[i] = r;
                        n_valid = i + 1;
                    }
                    break;
                }
                Err(e) => return Err(e),
            }
        }
        let mut c = Self {
            actuator,
            table,
            n_valid,
            spacing_pa,
            limit,
            onset: None,
        };
        c.onset = c.find_onset()?;
        Ok(c)
    }

    fn find_onset(&self) -> Result<Option<(Response, Response)>, SolveError> {
        if self.actuator.params().tube.is_none() {
            return Ok(None);
        }
        let t = self.table();
        let Some(i) = t.iter().position(|r| r.state.in_contact()) else {
            return Ok(None);
        };
        if i == 0 {
            return Ok(None);
        }
        // Bisect on the contact state: tens of solves, once.
        let (mut free, mut contact) = (t[i - 1], t[i]);
        for _ in 0..60 {
            if contact.pressure_pa - free.pressure_pa <= 1e-9 * contact.pressure_pa {
                break;
            }
            let mid = self
                .actuator
                .solve_from(&free.state, 0.5 * (free.pressure_pa + contact.pressure_pa))?;
            if mid.state.in_contact() {
                contact = mid;
            } else {
                free = mid;
            }
        }
        Ok((!free.state.in_contact()).then_some((free, contact)))
    }

    /// The underlying model.
    pub fn actuator(&self) -> &Actuator {
        &self.actuator
    }

    /// Where the stable branch ends, if it ends below the tabulated maximum.
    pub fn stability_limit(&self) -> Option<(Instability, f64)> {
        self.limit
    }

    /// Pressure at which the outer surface first touches the tube, if it does within the
    /// table (found to 1e-9 relative at construction).
    pub fn contact_onset_pa(&self) -> Option<f64> {
        self.onset.as_ref().map(|(_, contact)| contact.pressure_pa)
    }

    /// The tabulated responses, from rest upward.
    pub fn table(&self) -> &[Response] {
        &self.table[..self.n_valid]
    }

    /// The path at `pressure_pa` by cubic Hermite interpolation between the tabulated
    /// equilibria, using their exact pressure derivatives: tens of nanoseconds instead of
    /// microseconds, for hot loops (the plant's integrator, the controller's position
    /// estimates). Interpolation error on the default 64-interval table is below 1e-5 on the
    /// stretches (tested). The path has a kink where contact with the tube begins; that
    /// interval is split at the exact onset, found once at construction.
    /// Pressures above the table are clamped to its last entry; `None` for NaN or negative.
    pub fn interpolate(&self, pressure_pa: f64) -> Option<Interpolated> {
        if pressure_pa.is_nan() || pressure_pa < 0.0 {
            return None;
        }
        let last = self.n_valid - 1;
        let p = pressure_pa.min(self.table[last].pressure_pa);
        let i = ((p / self.spacing_pa).floor() as usize).min(last.saturating_sub(1));
        let (mut a, mut b) = (&self.table[i], &self.table[(i + 1).min(last)]);
        if let Some((free, contact)) = &self.onset
            && a.pressure_pa < contact.pressure_pa
            && contact.pressure_pa < b.pressure_pa
        {
            if p <= free.pressure_pa {
                b = free;
            } else {
                a = contact;
            }
        }
        let h = b.pressure_pa - a.pressure_pa;
        if h <= 0.0 {
            return Some(Interpolated {
                pressure_pa: p,
                axial_stretch: a.axial_stretch,
                length_m: a.length_m,
                radial_stretch: a.radial_stretch,
                outer_diameter_m: a.outer_diameter_m,
                twist_angle_rad: a.twist_angle_rad,
                twist_rad_per_m: a.twist_rad_per_m,
                cavity_volume_m3: a.cavity_volume_m3,
                compliance_m3_per_pa: a.d_dp.cavity_volume_m3,
                contact_normal_force_n: a.contact_normal_force_n,
                inner_radius_m: a.inner_radius_m,
            });
        }
        let t = (p - a.pressure_pa) / h;
        if self.limit.is_some() && i + 1 == last {
            // Toward a limit point the pressure derivatives diverge: interpolate linearly.
            let lin = |y0: f64, y1: f64| y0 + t * (y1 - y0);
            return Some(Interpolated {
                pressure_pa: p,
                axial_stretch: lin(a.axial_stretch, b.axial_stretch),
                length_m: lin(a.length_m, b.length_m),
                radial_stretch: lin(a.radial_stretch, b.radial_stretch),
                outer_diameter_m: lin(a.outer_diameter_m, b.outer_diameter_m),
                twist_angle_rad: lin(a.twist_angle_rad, b.twist_angle_rad),
                twist_rad_per_m: lin(a.twist_rad_per_m, b.twist_rad_per_m),
                cavity_volume_m3: lin(a.cavity_volume_m3, b.cavity_volume_m3),
                compliance_m3_per_pa: (b.cavity_volume_m3 - a.cavity_volume_m3) / h,
                contact_normal_force_n: lin(a.contact_normal_force_n, b.contact_normal_force_n)
                    .max(0.0),
                inner_radius_m: lin(a.inner_radius_m, b.inner_radius_m),
            });
        }
        let (t2, t3) = (t * t, t * t * t);
        let (h00, h10, h01, h11) = (
            2.0 * t3 - 3.0 * t2 + 1.0,
            t3 - 2.0 * t2 + t,
            -2.0 * t3 + 3.0 * t2,
            t3 - t2,
        );
        let herm =
            |y0: f64, m0: f64, y1: f64, m1: f64| h00 * y0 + h10 * h * m0 + h01 * y1 + h11 * h * m1;
        let dherm = |y0: f64, m0: f64, y1: f64, m1: f64| {
            ((6.0 * t2 - 6.0 * t) * y0
                + (3.0 * t2 - 4.0 * t + 1.0) * h * m0
                + (-6.0 * t2 + 6.0 * t) * y1
                + (3.0 * t2 - 2.0 * t) * h * m1)
                / h
        };
        let contact = match (a.state.in_contact(), b.state.in_contact()) {
            (true, true) | (false, false) => herm(
                a.contact_normal_force_n,
                a.d_dp.contact_normal_force_n,
                b.contact_normal_force_n,
                b.d_dp.contact_normal_force_n,
            ),
            _ => (b.contact_normal_force_n + b.d_dp.contact_normal_force_n * (p - b.pressure_pa))
                .max(0.0),
        };
        Some(Interpolated {
            pressure_pa: p,
            axial_stretch: herm(
                a.axial_stretch,
                a.d_dp.axial_stretch,
                b.axial_stretch,
                b.d_dp.axial_stretch,
            ),
            length_m: herm(a.length_m, a.d_dp.length_m, b.length_m, b.d_dp.length_m),
            radial_stretch: herm(
                a.radial_stretch,
                a.d_dp.radial_stretch,
                b.radial_stretch,
                b.d_dp.radial_stretch,
            ),
            outer_diameter_m: herm(
                a.outer_diameter_m,
                a.d_dp.outer_diameter_m,
                b.outer_diameter_m,
                b.d_dp.outer_diameter_m,
            ),
            twist_angle_rad: herm(
                a.twist_angle_rad,
                a.d_dp.twist_angle_rad,
                b.twist_angle_rad,
                b.d_dp.twist_angle_rad,
            ),
            twist_rad_per_m: herm(
                a.twist_rad_per_m,
                a.d_dp.twist_rad_per_m,
                b.twist_rad_per_m,
                b.d_dp.twist_rad_per_m,
            ),
            cavity_volume_m3: herm(
                a.cavity_volume_m3,
                a.d_dp.cavity_volume_m3,
                b.cavity_volume_m3,
                b.d_dp.cavity_volume_m3,
            ),
            compliance_m3_per_pa: dherm(
                a.cavity_volume_m3,
                a.d_dp.cavity_volume_m3,
                b.cavity_volume_m3,
                b.d_dp.cavity_volume_m3,
            )
            .max(0.0),
            contact_normal_force_n: contact.max(0.0),
            // No pressure derivative of the inner radius is carried: linear is enough for
            // the end-cap force it feeds.
            inner_radius_m: a.inner_radius_m + t * (b.inner_radius_m - a.inner_radius_m),
        })
    }

    /// Forward solve at `pressure_pa`, warm-started from `warm` if it is close, else from
    /// the nearest tabulated state below. Never allocates.
    pub fn solve(&self, pressure_pa: f64, warm: Option<&State>) -> Result<Response, SolveError> {
        if !pressure_pa.is_finite() || pressure_pa < 0.0 {
            return Err(SolveError::InvalidPressure(pressure_pa));
        }
        if let Some((kind, last)) = self.limit
            && pressure_pa > last
        {
            return Err(SolveError::Unstable {
                kind,
                last_stable_pressure_pa: last,
                requested_pa: pressure_pa,
            });
        }
        let start = match warm {
            Some(w) if (w.pressure_pa - pressure_pa).abs() <= self.spacing_pa => w,
            _ => &self.nearest_below(pressure_pa).state,
        };
        self.actuator.solve_from(start, pressure_pa)
    }

    fn nearest_below(&self, pressure_pa: f64) -> &Response {
        let i = ((pressure_pa / self.spacing_pa).floor() as usize).min(self.n_valid - 1);
        &self.table[i]
    }

    /// The lowest pressure in `[0, max_pressure_pa]` on the stable branch at which the
    /// segment reaches `target`. Never allocates.
    pub fn inverse(&self, target: Target, max_pressure_pa: f64) -> Result<Response, InverseError> {
        let t = target.value();
        if !t.is_finite() {
            return Err(InverseError::InvalidRequest("target must be finite"));
        }
        if !(max_pressure_pa.is_finite() && max_pressure_pa > 0.0) {
            return Err(InverseError::InvalidRequest(
                "maximum pressure must be finite and > 0",
            ));
        }
        if let Target::AnchoringForceN {
            force_n,
            friction_coefficient,
        } = target
        {
            if self.actuator.params().tube.is_none() {
                return Err(InverseError::NoTube);
            }
            if !(friction_coefficient.is_finite() && friction_coefficient > 0.0) || force_n < 0.0 {
                return Err(InverseError::InvalidRequest(
                    "friction coefficient must be > 0 and force >= 0",
                ));
            }
        }
        let p_hi = match self.limit {
            Some((_, last)) => max_pressure_pa.min(last),
            None => max_pressure_pa,
        };
        let mut lo = self.table[0];
        let (f0, _) = target.residual(&lo);
        let (mut vmin, mut vmax) = (f0 + t, f0 + t);
        if f0 == 0.0 {
            return Ok(lo);
        }
        let mut i = 1;
        loop {
            let hi = if i < self.n_valid && self.table[i].pressure_pa < p_hi {
                self.table[i]
            } else {
                self.actuator.solve_from(&lo.state, p_hi)?
            };
            let (fl, dl) = target.residual(&lo);
            let (fh, dh) = target.residual(&hi);
            vmin = vmin.min(fh + t);
            vmax = vmax.max(fh + t);
            if fh.abs() <= target.tolerance() || fl.signum() != fh.signum() {
                return self.refine(target, lo, hi);
            }
            // An extremum inside the interval may cross the target and come back.
            let heading_toward = (fl > 0.0 && dl < 0.0) || (fl < 0.0 && dl > 0.0);
            if heading_toward && dl.signum() != dh.signum() {
                let e = self.extremum(target, lo, hi)?;
                let (fe, _) = target.residual(&e);
                vmin = vmin.min(fe + t);
                vmax = vmax.max(fe + t);
                if fe.signum() != fl.signum() {
                    return self.refine(target, lo, e);
                }
            }
            if hi.pressure_pa >= p_hi {
                break;
            }
            lo = hi;
            i += 1;
        }
        Err(InverseError::Unreachable {
            what: target.describe(),
            target: t,
            max_pressure_pa: p_hi,
            reachable_min: vmin,
            reachable_max: vmax,
        })
    }

    /// Locates a stationary point of the target quantity inside `[lo, hi]` by bisection on
    /// its pressure derivative.
    fn extremum(
        &self,
        target: Target,
        mut lo: Response,
        mut hi: Response,
    ) -> Result<Response, SolveError> {
        let (_, dl0) = target.residual(&lo);
        for _ in 0..40 {
            let mid = self
                .actuator
                .solve_from(&lo.state, 0.5 * (lo.pressure_pa + hi.pressure_pa))?;
            let (_, dm) = target.residual(&mid);
            if dm.signum() == dl0.signum() {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi.pressure_pa - lo.pressure_pa < 1e-6 * hi.pressure_pa.max(1.0) {
                break;
            }
        }
        Ok(lo)
    }

    /// Safeguarded Newton on `residual(p) = 0` within a bracket whose low end has not
    /// reached the target. A residual of exactly zero means a plateau (e.g. the diameter
    /// once the segment is on the tube wall); the search then bisects toward its start so
    /// the lowest such pressure is returned.
    fn refine(
        &self,
        target: Target,
        mut lo: Response,
        mut hi: Response,
    ) -> Result<Response, InverseError> {
        let tol = target.tolerance();
        let (fl, _) = target.residual(&lo);
        let (fh0, _) = target.residual(&hi);
        let mut best = if fh0.abs() > tol && fh0.abs() < fl.abs() {
            hi
        } else {
            lo
        };
        for _ in 0..80 {
            let (fb, db) = target.residual(&best);
            let newton = best.pressure_pa - fb / db;
            let inside = fb.abs() > tol
                && newton.is_finite()
                && newton > lo.pressure_pa
                && newton < hi.pressure_pa;
            let p = if inside {
                newton
            } else {
                0.5 * (lo.pressure_pa + hi.pressure_pa)
            };
            let start = if (p - lo.pressure_pa).abs() < (hi.pressure_pa - p).abs() {
                &lo.state
            } else {
                &hi.state
            };
            let r = self.actuator.solve_from(start, p)?;
            let (fr, dr) = target.residual(&r);
            // On a plateau the derivative is exactly zero: keep bisecting toward its start.
            if fr.abs() <= tol && dr != 0.0 {
                return Ok(r);
            }
            if fr.abs() > tol && fr.signum() == fl.signum() {
                lo = r;
            } else {
                hi = r;
            }
            best = r;
            if hi.pressure_pa - lo.pressure_pa <= 1e-9 * hi.pressure_pa.max(1.0) {
                return Ok(hi);
            }
        }
        Ok(hi)
    }
}
