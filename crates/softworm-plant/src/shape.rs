//! Fast geometry of a segment at any cavity pressure, read off the model's tabulated
//! loading path by [`Characteristic::interpolate`] (cubic Hermite with the exact pressure
//! derivatives, split at the contact onset), in the quantities the plant integrates.

use softworm_model::{Characteristic, SolveError};

/// Geometry and pneumatic compliance of one segment at one cavity pressure.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Shape {
    /// Cavity volume (m^3).
    pub volume_m3: f64,
    /// Pressure derivative of the cavity volume (m^3/Pa).
    pub compliance_m3_per_pa: f64,
    /// Length of the segment (m).
    pub length_m: f64,
    /// Outer diameter (m).
    pub outer_diameter_m: f64,
    /// End twist angle (rad).
    pub twist_angle_rad: f64,
    /// Normal force on the tube wall (N); exactly 0 out of contact.
    pub contact_force_n: f64,
    /// Axial stretch (of the middle two-thirds with plugged ends), as a rig's tracker
    /// reports it.
    pub axial_stretch: f64,
    /// Outer-radius stretch, as a rig's tracker reports it.
    pub radial_stretch: f64,
    /// Twist per unit length (rad/m), as a rig's tracker reports it.
    pub twist_rad_per_m: f64,
}

/// A segment's tabulated characteristic, read as [`Shape`]s.
#[derive(Clone, Debug)]
pub struct ShapeTable {
    characteristic: Characteristic,
    length0_m: f64,
}

impl ShapeTable {
    /// Wraps a characteristic (the table and its contact onset are already computed).
    pub fn new(c: &Characteristic) -> Result<Self, SolveError> {
        Ok(Self {
            characteristic: c.clone(),
            length0_m: c.actuator().params().geometry.length_m,
        })
    }

    /// Highest pressure covered; above it the shape stays at this pressure's.
    pub fn max_pressure_pa(&self) -> f64 {
        self.characteristic
            .table()
            .last()
            .map_or(0.0, |r| r.pressure_pa)
    }

    /// Where the stable branch ends, if it ends inside the table.
    pub fn stability_limit_pa(&self) -> Option<f64> {
        self.characteristic.stability_limit().map(|(_, p)| p)
    }

    /// Pressures at which the segment starts pressing on the tube.
    pub fn contact_onsets_pa(&self) -> impl Iterator<Item = f64> + '_ {
        self.characteristic.contact_onset_pa().into_iter()
    }

    /// The shape at cavity pressure `p_pa` (clamped to `[0, max_pressure_pa]`).
    #[inline]
    pub fn shape(&self, p_pa: f64) -> Shape {
        let p = if p_pa > 0.0 { p_pa } else { 0.0 };
        let i = self.characteristic.interpolate(p).unwrap_or_default();
        Shape {
            volume_m3: i.cavity_volume_m3,
            compliance_m3_per_pa: i.compliance_m3_per_pa,
            // The controller (softworm-control's gait) reads lengths as `axial_stretch * L`;
            // with plugged ends that is the middle two-thirds' stretch, within 0.5 % of the
            // end-to-end `i.length_m` on the default worm. The plant uses the same so the
            // two agree; switch both to `length_m` together.
            length_m: i.axial_stretch * self.length0_m,
            outer_diameter_m: i.outer_diameter_m,
            twist_angle_rad: i.twist_angle_rad,
            contact_force_n: i.contact_normal_force_n,
            axial_stretch: i.axial_stretch,
            radial_stretch: i.radial_stretch,
            twist_rad_per_m: i.twist_rad_per_m,
        }
    }
}
