//! Quasi-static 1-D mechanics of the body along the tube's path coordinate.

use crate::config::{MechanicsConfig, PlantConfig, TubeRoute};
use crate::shape::Shape;
use softworm_hal::MAX_CHANNELS;
use std::f64::consts::PI;

/// A stall counts as an event only once the segment lags its free length by this much (m):
/// near 0 Pa the end-cap force vanishes, so a deflating segment always stalls for the last
/// few micrometres; that is not worth reporting.
pub const STALL_COUNT_MIN_M: f64 = 5e-4;

/// A gripping segment that slides again within this time of its last slide continues the
/// same slip episode (s): stick-slip while an anchor deflates counts as one slip.
pub const SLIP_EPISODE_GAP_S: f64 = 0.02;

/// A slip episode counts as a slip only once the gripping segment has slid this far in it
/// (m): an actuator behind a pneumatic lag approaches its pressure exponentially, so its
/// last creep always moves a gripping neighbour by micrometres, which is not an anchor
/// losing its grip (as [`STALL_COUNT_MIN_M`] is for stalls).
pub const SLIP_COUNT_MIN_M: f64 = 1e-4;

/// Tolerance for "the tips are at the plate / the face is home" (m).
pub const CONTACT_TOLERANCE_M: f64 = 1e-7;

/// The contact switch closes with the tips this close to where they stop (m): a real
/// switch's travel. Tighter, a body that creeps while the tips rest on their stop (a
/// pre-filling front anchor shrinks by tenths of a micrometre per millisecond, and the
/// extender refills the gap) kept it open for 25 ms after the tips met the twister's face,
/// while the extender's pressure rose 10 kPa: the touch read 2 mm past where it was.
pub const SWITCH_TRAVEL_M: f64 = 2e-6;

/// Speed at which the body slides backward while a tether pull
/// ([`Plant::set_tether_pull_n`](crate::Plant::set_tether_pull_n)) exceeds everything that
/// holds it (m/s). The body has no inertia to set a speed, so this is the puller's: the
/// tether pays out at most this fast once the grip is lost (a pull-out rig's winch).
pub const PULL_SLIDE_SPEED_M_PER_S: f64 = 0.01;

#[derive(Clone, Debug)]
pub(crate) struct Body {
    mech: MechanicsConfig,
    route: TubeRoute,
    /// Number of segments.
    n: usize,
    connector_m: [f64; MAX_CHANNELS],
    /// Path coordinate of the rear end (m).
    pub rear_m: f64,
    /// Effective (actual) length of each segment (m).
    pub length_m: [f64; MAX_CHANNELS],
    pub stalled: [bool; MAX_CHANNELS],
    stall_counted: [bool; MAX_CHANNELS],
    /// Slid in the last update (kinetic friction applies).
    sliding: [bool; MAX_CHANNELS],
    /// Time of the last slide while gripping (s), for counting episodes.
    last_slip_s: [f64; MAX_CHANNELS],
    /// Distance slid in the current slip episode (m) and whether it has been counted.
    episode_slid_m: [f64; MAX_CHANNELS],
    episode_counted: [bool; MAX_CHANNELS],
    end_m: f64,
    /// Last twist seen and whether it lined up (saves the modulo when nothing turns).
    twist_seen: f64,
    lined_up_seen: bool,
    /// Rear position and tether tension at it (saves the exponential).
    tether_at_m: f64,
    tether_n: f64,
    /// External pull on the tether at the rear end, backward (N, >= 0).
    pub pull_n: f64,
    pub slips: [u32; MAX_CHANNELS],
    pub stalls: [u32; MAX_CHANNELS],
    pub aligned: bool,
}

impl Body {
    pub fn new(cfg: &PlantConfig, rest: &[Shape]) -> Self {
        let n = cfg.segments.len();
        let mut connector_m = [0.0; MAX_CHANNELS];
        let mut length_m = [0.0; MAX_CHANNELS];
        for i in 0..n {
            connector_m[i] = cfg.segments[i].connector_length_m;
            length_m[i] = rest[i].length_m;
        }
        Self {
            mech: cfg.mechanics,
            route: cfg.route,
            n,
            connector_m,
            rear_m: cfg.mechanics.start_rear_m,
            length_m,
            stalled: [false; MAX_CHANNELS],
            stall_counted: [false; MAX_CHANNELS],
            sliding: [false; MAX_CHANNELS],
            last_slip_s: [f64::NEG_INFINITY; MAX_CHANNELS],
            episode_slid_m: [0.0; MAX_CHANNELS],
            episode_counted: [false; MAX_CHANNELS],
            end_m: cfg.route.end_m(),
            twist_seen: f64::NAN,
            lined_up_seen: false,
            tether_at_m: f64::NAN,
            tether_n: 0.0,
            pull_n: 0.0,
            slips: [0; MAX_CHANNELS],
            stalls: [0; MAX_CHANNELS],
            aligned: false,
        }
    }

    /// Rear end of segment `i` (m).
    pub fn segment_rear_m(&self, i: usize) -> f64 {
        self.rear_m
            + self.length_m[..i].iter().sum::<f64>()
            + self.connector_m[..i].iter().sum::<f64>()
    }

    /// Path coordinate of the prong tips (m).
    pub fn tip_m(&self) -> f64 {
        self.segment_rear_m(self.n) + self.mech.prong_length_m
    }

    /// Whether the prong angle `theta` lines up with the holes (modulo pi).
    pub fn lined_up(&self, theta_rad: f64) -> bool {
        let plate = &self.route.plate;
        let mut d = (theta_rad - plate.hole_offset_rad).rem_euclid(PI);
        if d > PI / 2.0 {
            d -= PI;
        }
        d.abs() <= plate.align_tolerance_rad
    }

    /// How far the tips may go (m).
    fn tip_limit_m(&self) -> f64 {
        let end = self.route.end_m();
        if self.aligned {
            end + self.route.plate.insert_depth_m
        } else {
            end
        }
    }

    pub fn tip_contact(&self) -> bool {
        let tip = self.tip_m();
        let end = self.route.end_m();
        if self.aligned {
            tip >= end + self.route.plate.insert_depth_m - SWITCH_TRAVEL_M
        } else {
            tip >= end - SWITCH_TRAVEL_M
        }
    }

    pub fn peg_inserted(&self) -> bool {
        self.aligned
            && self.tip_m()
                >= self.route.end_m() + 0.9 * self.route.plate.insert_depth_m - CONTACT_TOLERANCE_M
    }

    /// Tether tension resisting forward motion of the rear end (N): the drag of the
    /// length pulled in, amplified by the capstan factor of the bend angle behind the rear.
    fn tether_n(&mut self) -> f64 {
        if self.rear_m.to_bits() != self.tether_at_m.to_bits() {
            let s = self.rear_m.max(0.0);
            let wrap = ((s - self.route.bend_start_m()) / self.route.bend_radius_m)
                .clamp(0.0, self.route.bend_angle_rad);
            let capstan = if wrap > 0.0 {
                (self.mech.tether_capstan_friction * wrap).exp()
            } else {
                1.0
            };
            self.tether_n = self.mech.tether_drag_n_per_m * s * capstan;
            self.tether_at_m = self.rear_m;
        }
        self.tether_n
    }

    /// Resistance of every segment at its present position.
    fn resistances(&self, shapes: &[Shape], out: &mut [f64; MAX_CHANNELS]) {
        let mut s = self.rear_m;
        for (j, r) in out.iter_mut().enumerate().take(self.n) {
            *r = self.resistance(j, s, &shapes[j]);
            s += self.length_m[j] + self.connector_m[j];
        }
    }

    /// Force to move segment `j` (whose rear end is at `rear_m`) along the wall (N).
    #[inline]
    fn resistance(&self, j: usize, rear_m: f64, shape: &Shape) -> f64 {
        let m = &self.mech;
        let mut r = if shape.contact_force_n > 0.0 {
            let mu = if self.sliding[j] {
                m.kinetic_friction
            } else {
                m.static_friction
            };
            mu * shape.contact_force_n
        } else {
            m.segment_drag_n
        };
        let front = rear_m + self.length_m[j];
        if front > self.route.bend_start_m() && rear_m < self.route.bend_end_m() {
            r += m.bend_drag_n;
        }
        r
    }

    /// One quasi-static update over the sub-step `h_s` ending at time `now_s`: every
    /// segment tries to reach its free length `shape.length_m` at its cavity pressure
    /// `p_pa` (gauge), then the whole body slides backward if the tether pull exceeds what
    /// holds it. Returns whether anything moved; if nothing did and neither a shape nor the
    /// pull changes, the next update would do nothing either and may be skipped.
    pub fn update(&mut self, shapes: &[Shape], p_pa: &[f64], now_s: f64, h_s: f64) -> bool {
        let n = self.n;
        let end = self.end_m;
        let mut tip = self.tip_m();
        // Prongs in the holes cannot turn out of them: alignment holds while inserted.
        let inserted = self.aligned && tip > end + CONTACT_TOLERANCE_M;
        let twist = shapes[n - 1].twist_angle_rad;
        if twist.to_bits() != self.twist_seen.to_bits() {
            self.twist_seen = twist;
            self.lined_up_seen = self.lined_up(twist);
        }
        self.aligned = inserted || self.lined_up_seen;
        let limit = self.tip_limit_m();

        // Resistance of each segment where it is at the start of the update (moves within
        // one update are micrometres; a segment entering the bend counts from the next).
        let mut res = [0.0; MAX_CHANNELS];
        self.resistances(shapes, &mut res);
        let total: f64 = res[..n].iter().sum();
        let mut behind = 0.0;
        let mut moved = [false; MAX_CHANNELS];
        // How far each segment was carried in this update (m).
        let mut carried = [0.0f64; MAX_CHANNELS];
        let mut changed = false;
        for k in 0..n {
            let rear_sum = behind;
            behind += res[k];
            let target = shapes[k].length_m;
            let delta = target - self.length_m[k];
            if delta == 0.0 {
                self.stalled[k] = false;
                self.stall_counted[k] = false;
                continue;
            }
            let mut rear_res = rear_sum;
            let mut front_res = (total - rear_sum - res[k]).max(0.0);
            if delta > 0.0 {
                // Growth: rear side backward or front side forward (unless the plate or
                // the twister's face blocks the tips).
                if tip >= limit - CONTACT_TOLERANCE_M {
                    front_res = f64::INFINITY;
                }
                // A pull on the tether helps the rear side backward.
                if self.pull_n > 0.0 {
                    rear_res = (rear_res - self.pull_n).max(0.0);
                }
            } else {
                // Shrinking: rear side forward (dragging the tether, against any pull) or
                // front side backward.
                rear_res += self.tether_n();
                if self.pull_n > 0.0 {
                    rear_res += self.pull_n;
                }
            }
            let capacity = p_pa[k].max(0.0) * shapes[k].volume_m3 / target;
            let front = front_res <= rear_res;
            if front_res.min(rear_res) > capacity {
                self.stalled[k] = true;
                if !self.stall_counted[k] && delta.abs() >= STALL_COUNT_MIN_M {
                    self.stalls[k] += 1;
                    self.stall_counted[k] = true;
                }
                continue;
            }
            self.stalled[k] = false;
            self.stall_counted[k] = false;
            if !front {
                self.rear_m -= delta;
                self.length_m[k] = target;
                moved[..k].iter_mut().for_each(|m| *m = true);
                carried[..k].iter_mut().for_each(|c| *c += delta.abs());
                changed = true;
            } else if delta > 0.0 {
                let allowed = delta.min(limit - tip);
                if allowed > 0.0 {
                    if allowed >= delta {
                        self.length_m[k] = target;
                    } else {
                        self.length_m[k] += allowed;
                    }
                    tip += allowed;
                    moved[k + 1..n].iter_mut().for_each(|m| *m = true);
                    carried[k + 1..n].iter_mut().for_each(|c| *c += allowed);
                    changed = true;
                }
            } else {
                self.length_m[k] = target;
                tip += delta;
                moved[k + 1..n].iter_mut().for_each(|m| *m = true);
                carried[k + 1..n].iter_mut().for_each(|c| *c += delta.abs());
                changed = true;
            }
        }
        // A pull beyond the whole body's resistance (static, or kinetic for segments that
        // slid in the last update) slides it backward, every segment with it.
        if self.pull_n > 0.0 && self.pull_n > total {
            let slide = PULL_SLIDE_SPEED_M_PER_S * h_s;
            self.rear_m -= slide;
            moved[..n].iter_mut().for_each(|m| *m = true);
            carried[..n].iter_mut().for_each(|c| *c += slide);
            changed = true;
        }
        for (j, shape) in shapes.iter().enumerate().take(n) {
            let slipping = moved[j] && shape.contact_force_n > 0.0;
            if slipping {
                if now_s - self.last_slip_s[j] > SLIP_EPISODE_GAP_S {
                    self.episode_slid_m[j] = 0.0;
                    self.episode_counted[j] = false;
                }
                self.episode_slid_m[j] += carried[j];
                if !self.episode_counted[j] && self.episode_slid_m[j] >= SLIP_COUNT_MIN_M {
                    self.slips[j] += 1;
                    self.episode_counted[j] = true;
                }
                self.last_slip_s[j] = now_s;
            }
            self.sliding[j] = slipping;
        }
        changed
    }
}
