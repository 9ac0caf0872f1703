//! Faults the controller detects, each named for what it saw.

/// A fault ends the run: the controller vents every segment and reports this.
#[derive(Clone, Debug, PartialEq, thiserror::Error, serde::Serialize, serde::Deserialize)]
pub enum Fault {
    /// The gait could not be planned (e.g. the tube is too wide to anchor in).
    #[error("cannot plan the gait: {0}")]
    Plan(String),
    /// A channel gave no valid reading for too long.
    #[error("sensor dropout on {segment}: no valid pressure reading for {silent_s:.3} s")]
    SensorDropout {
        /// Segment name.
        segment: String,
        /// How long it has been silent (s).
        silent_s: f64,
    },
    /// A channel repeats exactly the same value: a real sensor always shows noise.
    #[error("sensor frozen on {segment}: {samples} identical readings of {value_kpa:.3} kPa")]
    SensorFrozen {
        /// Segment name.
        segment: String,
        /// Identical readings in a row.
        samples: u32,
        /// The repeated value (kPa).
        value_kpa: f64,
    },
    /// The supply pressure fell below the minimum while the gait needs it.
    #[error("supply pressure lost: {supply_kpa:.1} kPa < {min_kpa:.1} kPa")]
    SupplyLost {
        /// Measured supply (kPa).
        supply_kpa: f64,
        /// Required minimum (kPa).
        min_kpa: f64,
    },
    /// The pressure did not respond to a set-point change: stuck valve or regulator.
    #[error(
        "stuck valve on {segment}: pressure stayed at {measured_kpa:.1} kPa for {waited_s:.2} s after the set-point went to {setpoint_kpa:.1} kPa"
    )]
    ValveStuck {
        /// Segment name.
        segment: String,
        /// Commanded (kPa).
        setpoint_kpa: f64,
        /// Measured (kPa).
        measured_kpa: f64,
        /// How long it waited (s).
        waited_s: f64,
    },
    /// The segment loses air: the pressure sags below its target while held, or stalls
    /// below it while the regulator is wide open.
    #[error(
        "leak on {segment}: holding {measured_kpa:.1} kPa against a target of {target_kpa:.1} kPa"
    )]
    Leak {
        /// Segment name.
        segment: String,
        /// Target (kPa).
        target_kpa: f64,
        /// Filtered measured (kPa).
        measured_kpa: f64,
    },
    /// A phase did not settle in time for a reason not identified above.
    #[error(
        "{segment} did not settle at {target_kpa:.1} kPa within {timeout_s:.1} s (at {measured_kpa:.1} kPa)"
    )]
    SettleTimeout {
        /// Segment name.
        segment: String,
        /// Target (kPa).
        target_kpa: f64,
        /// Measured (kPa).
        measured_kpa: f64,
        /// Timeout (s).
        timeout_s: f64,
    },
    /// A reading above the segment's limit.
    #[error("over-pressure on {segment}: {measured_kpa:.1} kPa > limit {limit_kpa:.1} kPa")]
    OverPressure {
        /// Segment name.
        segment: String,
        /// Measured (kPa).
        measured_kpa: f64,
        /// Limit (kPa).
        limit_kpa: f64,
    },
    /// Crawled further than the route without touching the end plate.
    #[error(
        "end of tube not found after an estimated {distance_mm:.0} mm (route {route_mm:.0} mm)"
    )]
    EndNotFound {
        /// Estimated distance travelled (mm).
        distance_mm: f64,
        /// Known route (mm).
        route_mm: f64,
    },
    /// Pushed at the plate without the tips meeting it.
    #[error("end plate lost: the push to {pressure_kpa:.1} kPa met no resistance")]
    PlateLost {
        /// Extender pressure reached (kPa).
        pressure_kpa: f64,
    },
    /// Every twist angle within the tolerance was tried.
    #[error(
        "holes not found: tried {tried} twist angles within {tolerance_deg:.1} deg of {estimate_deg:.1} deg"
    )]
    HolesNotFound {
        /// Angles tried.
        tried: u32,
        /// Estimate (deg).
        estimate_deg: f64,
        /// Tolerance (deg).
        tolerance_deg: f64,
    },
    /// The rig link failed.
    #[error("rig: {0}")]
    Rig(String),
}

impl Fault {
    /// Short machine-readable kind, e.g. for JSON reports and tests.
    pub fn kind(&self) -> &'static str {
        match self {
            Fault::Plan(_) => "plan",
            Fault::SensorDropout { .. } => "sensor_dropout",
            Fault::SensorFrozen { .. } => "sensor_frozen",
            Fault::SupplyLost { .. } => "supply_lost",
            Fault::ValveStuck { .. } => "valve_stuck",
            Fault::Leak { .. } => "leak",
            Fault::SettleTimeout { .. } => "settle_timeout",
            Fault::OverPressure { .. } => "over_pressure",
            Fault::EndNotFound { .. } => "end_not_found",
            Fault::PlateLost { .. } => "plate_lost",
            Fault::HolesNotFound { .. } => "holes_not_found",
            Fault::Rig(_) => "rig",
        }
    }
}
