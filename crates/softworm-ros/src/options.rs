//! How the node is named and reached: namespace, name, DDS domain, discovery range, rates.

use crate::RosError;

/// Where DDS discovery may reach (`ROS_AUTOMATIC_DISCOVERY_RANGE`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DiscoveryRange {
    /// Every packet stays on loopback (`LOCALHOST`).
    Localhost,
    /// The default multicast discovery on every interface (`SUBNET`, `SYSTEM_DEFAULT`, unset).
    Subnet,
    /// No automatic discovery (`OFF`): the node is only reachable on loopback, as rmw's
    /// Fast DDS does with discovery off and no static peers.
    Off,
}

/// The publishing rates (Hz).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rates {
    /// `<segment>/pressure` and `<segment>/setpoint`.
    pub pressure_hz: f64,
    /// `state`.
    pub state_hz: f64,
    /// `/diagnostics`.
    pub diagnostics_hz: f64,
}

impl Default for Rates {
    fn default() -> Rates {
        Rates {
            pressure_hz: 100.0,
            state_hz: 50.0,
            diagnostics_hz: 1.0,
        }
    }
}

/// How the node starts.
#[derive(Clone, Debug, PartialEq)]
pub struct RosOptions {
    /// Namespace of every name but `/diagnostics`, `/rosout` and `/parameter_events`
    /// (default `/softworm`).
    pub namespace: String,
    /// The node's name (default `wormd`); private names are `<namespace>/<node_name>/...`.
    pub node_name: String,
    /// DDS domain (0 to 232; default 0).
    pub domain_id: u16,
    /// Keep every DDS packet on loopback.
    pub localhost_only: bool,
    /// Publishing rates.
    pub rates: Rates,
    /// Where the daemon records (a folder or file, shown on `/diagnostics`); `None` when the
    /// shell does not say (the recorder's dropped frames are shown either way).
    pub recording: Option<String>,
    /// At the first start, how long to listen for another node of the same name on the
    /// domain before declaring this one up (0 = do not check).
    pub duplicate_check: std::time::Duration,
    /// How a node whose DDS participant died comes back.
    pub restart: softworm_runtime::RestartPolicy,
    /// The board and the segments' channels, for `/diagnostics`' hardware ids.
    pub hardware: crate::translate::Hardware,
    /// The loop's clock is a simulation's (the simulated worm): the node publishes `/clock`
    /// (`rosgraph_msgs/msg/Clock`) at it, and stamps with it while `use_sim_time` is true.
    /// On a board: wall time, no `/clock`.
    pub sim_clock: bool,
    /// `use_sim_time`'s start value (a ROS parameter from then on).
    pub use_sim_time: bool,
    /// The worm and its tube for the 3D topics (`/tf`, `scene`); `None`: not published.
    pub scene: Option<softworm_record::scene::WormShape>,
}

impl Default for RosOptions {
    fn default() -> RosOptions {
        RosOptions {
            namespace: "/softworm".into(),
            node_name: "wormd".into(),
            domain_id: 0,
            localhost_only: false,
            rates: Rates::default(),
            recording: None,
            duplicate_check: std::time::Duration::from_millis(1500),
            restart: softworm_runtime::RestartPolicy::default(),
            hardware: crate::translate::Hardware::default(),
            sim_clock: false,
            use_sim_time: false,
            scene: None,
        }
    }
}

/// Highest domain id ROS 2 allows with the default port mapping.
pub const MAX_DOMAIN_ID: u16 = 232;

impl RosOptions {
    /// The defaults with `ROS_DOMAIN_ID` and `ROS_AUTOMATIC_DISCOVERY_RANGE` applied, as a ROS
    /// user expects (ros2-client reads neither).
    pub fn from_env() -> Result<RosOptions, RosError> {
        RosOptions::from_vars(|k| std::env::var(k).ok())
    }

    /// [`RosOptions::from_env`] over any variable lookup (for tests and config loaders).
    pub fn from_vars(get: impl Fn(&str) -> Option<String>) -> Result<RosOptions, RosError> {
        let mut o = RosOptions::default();
        if let Some(v) = get("ROS_DOMAIN_ID").filter(|v| !v.trim().is_empty()) {
            o.domain_id = v
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|d| *d <= MAX_DOMAIN_ID)
                .ok_or_else(|| {
                    RosError::Options(format!(
                        "ROS_DOMAIN_ID={v:?}: must be a whole number from 0 to {MAX_DOMAIN_ID}"
                    ))
                })?;
        }
        let range = match get("ROS_AUTOMATIC_DISCOVERY_RANGE") {
            None => DiscoveryRange::Subnet,
            Some(v) => parse_range(&v)?,
        };
        o.localhost_only = range != DiscoveryRange::Subnet;
        Ok(o)
    }

    pub(crate) fn validate(&self) -> Result<(), RosError> {
        if self.domain_id > MAX_DOMAIN_ID {
            return Err(RosError::Options(format!(
                "domain id {} is above {MAX_DOMAIN_ID}",
                self.domain_id
            )));
        }
        for (what, hz) in [
            ("pressure", self.rates.pressure_hz),
            ("state", self.rates.state_hz),
            ("diagnostics", self.rates.diagnostics_hz),
        ] {
            if !(hz.is_finite() && (0.1..=1000.0).contains(&hz)) {
                return Err(RosError::Options(format!(
                    "{what} rate must be 0.1 to 1000 Hz, got {hz}"
                )));
            }
        }
        Ok(())
    }
}

/// Parses `ROS_AUTOMATIC_DISCOVERY_RANGE` (case-insensitive; empty = the default).
pub fn parse_range(v: &str) -> Result<DiscoveryRange, RosError> {
    match v.trim().to_ascii_uppercase().as_str() {
        "LOCALHOST" => Ok(DiscoveryRange::Localhost),
        "" | "SUBNET" | "SYSTEM_DEFAULT" => Ok(DiscoveryRange::Subnet),
        "OFF" => Ok(DiscoveryRange::Off),
        _ => Err(RosError::Options(format!(
            "ROS_AUTOMATIC_DISCOVERY_RANGE={v:?}: use LOCALHOST, SUBNET, OFF or SYSTEM_DEFAULT"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let m: Vec<(String, String)> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| m.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone())
    }

    #[test]
    fn environment_is_honoured() {
        let o = RosOptions::from_vars(vars(&[])).unwrap();
        assert_eq!((o.domain_id, o.localhost_only), (0, false));
        assert_eq!(o.namespace, "/softworm");
        let o = RosOptions::from_vars(vars(&[
            ("ROS_DOMAIN_ID", "42"),
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "localhost"),
        ]))
        .unwrap();
        assert_eq!((o.domain_id, o.localhost_only), (42, true));
        let o = RosOptions::from_vars(vars(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")])).unwrap();
        assert!(o.localhost_only);
        let o =
            RosOptions::from_vars(vars(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")])).unwrap();
        assert!(!o.localhost_only);
    }

    #[test]
    fn bad_environment_is_refused_with_what_to_use() {
        let e = RosOptions::from_vars(vars(&[("ROS_DOMAIN_ID", "300")])).unwrap_err();
        assert!(e.to_string().contains("0 to 232"), "{e}");
        let e = RosOptions::from_vars(vars(&[("ROS_DOMAIN_ID", "x")])).unwrap_err();
        assert!(e.to_string().contains("ROS_DOMAIN_ID"), "{e}");
        let e =
            RosOptions::from_vars(vars(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "lan")])).unwrap_err();
        assert!(e.to_string().contains("LOCALHOST, SUBNET"), "{e}");
    }

    #[test]
    fn rates_are_checked() {
        let mut o = RosOptions::default();
        assert!(o.validate().is_ok());
        o.rates.state_hz = f64::NAN;
        assert!(o.validate().is_err());
    }
}

/// Longest DDS topic name a ROS 2 peer carries (Fast DDS holds topic names in 255-byte
/// strings; RTPS discovery carries no more).
pub const MAX_DDS_TOPIC: usize = 255;

/// Every DDS topic name the node creates for this namespace, node and segment names (ROS
/// names mangled as rmw does: `rt/` topics, `rq/...Request` and `rr/...Reply` services).
pub fn dds_topic_names(namespace: &str, node: &str, segments: &[String]) -> Vec<String> {
    let ns = namespace.trim_end_matches('/');
    let mut topics: Vec<String> = segments
        .iter()
        .flat_map(|s| ["pressure", "setpoint"].map(|t| format!("{ns}/{s}/{t}")))
        .collect();
    topics.extend(
        [
            "state",
            "crawl/_action/feedback",
            "insert/_action/feedback",
            "crawl/_action/status",
        ]
        .map(|t| format!("{ns}/{t}")),
    );
    topics.push(format!("{ns}/{node}/transition_event"));
    let mut out: Vec<String> = topics.into_iter().map(|t| format!("rt{t}")).collect();
    let mut services: Vec<String> = [
        "change_state",
        "get_state",
        "get_available_states",
        "get_available_transitions",
        "get_parameters",
        "get_parameter_types",
        "set_parameters_atomically",
        "describe_parameters",
        "list_parameters",
    ]
    .iter()
    .map(|s| format!("{ns}/{node}/{s}"))
    .collect();
    services.extend(
        [
            "vent",
            "stop",
            "clear_faults",
            "set_segment_pressure",
            "crawl/_action/send_goal",
            "crawl/_action/cancel_goal",
            "crawl/_action/get_result",
            "insert/_action/send_goal",
            "insert/_action/cancel_goal",
            "insert/_action/get_result",
        ]
        .map(|s| format!("{ns}/{s}")),
    );
    for s in services {
        out.push(format!("rq{s}Request"));
        out.push(format!("rr{s}Reply"));
    }
    out
}

/// Refuses names whose DDS topics a peer cannot carry, saying which and by how much.
pub fn check_dds_names(namespace: &str, node: &str, segments: &[String]) -> Result<(), RosError> {
    let names = dds_topic_names(namespace, node, segments);
    if let Some(longest) = names.iter().max_by_key(|n| n.len())
        && longest.len() > MAX_DDS_TOPIC
    {
        return Err(RosError::Options(format!(
            "namespace {:?} ({} characters) with node {node:?} makes DDS topic names of up to {} \
             characters (e.g. {}...), more than the {MAX_DDS_TOPIC} a DDS peer carries: no \
             ROS 2 peer would see them; use a namespace of at most {} characters",
            if namespace.len() > 40 {
                format!("{}...", namespace.chars().take(40).collect::<String>())
            } else {
                namespace.to_string()
            },
            namespace.len(),
            longest.len(),
            longest.chars().take(60).collect::<String>(),
            namespace
                .len()
                .saturating_sub(longest.len() - MAX_DDS_TOPIC)
        )));
    }
    Ok(())
}

#[cfg(test)]
mod dds_tests {
    use super::*;

    #[test]
    fn names_a_dds_peer_cannot_carry_are_refused() {
        let segs = vec!["rear_anchor".to_string(), "twister".to_string()];
        assert!(check_dds_names("/softworm", "wormd", &segs).is_ok());
        let long = format!("/{}", "a".repeat(10_000));
        let e = check_dds_names(&long, "wormd", &segs)
            .unwrap_err()
            .to_string();
        assert!(e.contains("10001 characters") && e.contains("255"), "{e}");
        // The edge: the longest name is exactly 255.
        let longest = |ns: &str| {
            dds_topic_names(ns, "wormd", &segs)
                .into_iter()
                .map(|n| n.len())
                .max()
                .unwrap()
        };
        let base = longest("/a");
        let ns = format!("/{}", "a".repeat(1 + MAX_DDS_TOPIC - base));
        assert_eq!(longest(&ns), MAX_DDS_TOPIC);
        assert!(check_dds_names(&ns, "wormd", &segs).is_ok());
        let ns = format!("{ns}b");
        assert!(check_dds_names(&ns, "wormd", &segs).is_err());
    }
}
