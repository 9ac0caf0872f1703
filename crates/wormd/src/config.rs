//! `wormd.toml`: what the daemon runs, read and checked before anything moves.

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The whole file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// The rig.
    pub backend: Backend,
    /// The robot.
    pub robot: Robot,
    /// The ROS 2 node.
    pub ros: Ros,
    /// The control loop.
    #[serde(rename = "loop")]
    pub control: Loop,
    /// MCAP recording.
    pub recording: Recording,
    /// The iceoryx2 local fast path.
    pub ipc: Ipc,
    /// The Foxglove live view.
    pub foxglove: Foxglove,
    /// Stalls, the dead-man guard's timeouts, surface restarts.
    #[serde(default)]
    pub supervision: Supervision,
    /// `[parameters]`: the ROS parameters' start values, by their ROS names (`stroke_m =
    /// 0.007`); over `worm.toml`'s and `robot.gait_mode`, under the command line's.
    #[serde(default)]
    pub parameters: toml::Table,
}

/// `[supervision]` (optional: every key has a default).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Supervision {
    /// The control loop silent this long is a stall: a board's driver vents it (s).
    pub stall_timeout_s: f64,
    /// The control loop silent this long ends the daemon (vented, exit 70) (s).
    pub stall_exit_s: f64,
    /// A one-shot manual set-point (ROS service, `wormctl set-pressure`) is vented after this
    /// long unless set again (s; 0 = held until changed).
    pub manual_hold_s: f64,
    /// A surface (ROS node, iceoryx2 relay, Foxglove) that dies is restarted at most this
    /// many times in 10 minutes; beyond, the daemon vents and exits 70.
    pub surface_restarts: u32,
    /// At start, listen this long for another node of the same name on the ROS domain (s;
    /// 0 = do not check).
    pub ros_duplicate_check_s: f64,
}

impl Default for Supervision {
    fn default() -> Self {
        let r = softworm_runtime::Supervision::default();
        Supervision {
            stall_timeout_s: r.stall_timeout_s,
            stall_exit_s: r.stall_exit_s,
            manual_hold_s: r.manual_hold_s,
            surface_restarts: 5,
            ros_duplicate_check_s: 1.5,
        }
    }
}

/// `[backend]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Backend {
    /// `sim`, `serial`, `slcan` or `socketcan`.
    pub kind: BackendKind,
    /// Serial device or CAN interface (not for `sim`).
    #[serde(default)]
    pub device: String,
    /// The board's CAN node id.
    #[serde(default)]
    pub node_id: u8,
    /// Loop clock relative to the wall (`sim` only).
    #[serde(default = "one")]
    pub speed: f64,
    /// How long configure waits for a board (s).
    #[serde(default = "five")]
    pub connect_timeout_s: f64,
}

/// Which rig.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// The simulated worm in real time.
    Sim,
    /// A board on a serial port (firmware-proto framing).
    Serial,
    /// A board on CAN through an SLCAN adapter.
    Slcan,
    /// A board on a SocketCAN interface.
    Socketcan,
}

/// `[robot]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    /// `worm.toml`, relative to the daemon's config file; empty = the built-in worm.
    #[serde(default)]
    pub worm: String,
    /// Calibrated actuator files (`wormctl calibrate --out-actuator`), by segment name: the
    /// controller plans that segment's pressures with this description instead of the one in
    /// `worm.toml` (the tube stays the world's). Relative to the daemon's config file.
    #[serde(default)]
    pub calibrated: std::collections::BTreeMap<String, String>,
    /// How the crawl cycle is timed (`sequential` | `timed`), over `worm.toml`'s
    /// `[gait] mode`; empty = as `worm.toml` says.
    #[serde(default)]
    pub gait_mode: String,
}

/// `[ros]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros {
    /// Offer the ROS 2 node.
    pub enabled: bool,
    /// Namespace of every topic, service and action.
    pub namespace: String,
    /// The node's name.
    pub node_name: String,
    /// Per-segment pressure topics (Hz).
    pub pressure_hz: f64,
    /// `state` (Hz).
    pub state_hz: f64,
    /// `/diagnostics` (Hz).
    pub diagnostics_hz: f64,
}

/// `[loop]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Loop {
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// SCHED_FIFO priority (0 = normal).
    pub realtime_priority: u8,
    /// mlockall.
    pub lock_memory: bool,
    /// With SCHED_FIFO, spin this long before each period instead of sleeping (us).
    #[serde(default = "spin_default")]
    pub spin_us: u32,
}

fn spin_default() -> u32 {
    100
}

/// `[recording]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recording {
    /// Record.
    pub enabled: bool,
    /// Folder of the files.
    pub folder: PathBuf,
    /// Rotate past this size (MB).
    pub max_file_mb: f64,
    /// Rotate past this duration (s).
    pub max_file_s: f64,
    /// Flush at least this often (s).
    pub flush_interval_s: f64,
}

/// `[ipc]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ipc {
    /// Offer the iceoryx2 services.
    pub enabled: bool,
    /// Service-name prefix (`<prefix>/state`, `/command`, `/events`).
    pub service_prefix: String,
    /// A guarded teleop session silent this long has everything vented (s).
    pub heartbeat_timeout_s: f64,
}

/// `[foxglove]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Foxglove {
    /// Serve the Foxglove WebSocket protocol.
    pub enabled: bool,
    /// Address to bind (loopback unless you mean otherwise).
    pub bind: String,
    /// TCP port (0 = any free port, printed at start).
    pub port: u16,
    /// Messages per second per topic.
    pub rate_hz: f64,
}

fn one() -> f64 {
    1.0
}
fn five() -> f64 {
    5.0
}

/// A config error: the file, where in it, and what to fix.
#[derive(Debug)]
pub struct ConfigError(pub String);

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ConfigError {}

/// Letters, digits, '_' and '/', no empty component, no component starting with a digit.
fn ros_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
        && !s.contains("//")
        && s.split('/')
            .all(|c| !c.chars().next().is_some_and(|c| c.is_ascii_digit()))
}

/// Where a byte offset falls: "line L, column C".
fn at(text: &str, offset: usize) -> String {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!("line {line}, column {col}")
}

/// Finds the line of `key` inside `[table]` (for errors about values, which serde gives no
/// span for once parsed).
fn line_of(text: &str, table: &str, key: &str) -> String {
    let mut in_table = false;
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if t.starts_with('[') {
            in_table = t.trim_matches(|c| c == '[' || c == ']').trim() == table;
            continue;
        }
        if in_table && t.split('=').next().map(str::trim) == Some(key) {
            return format!("line {}", i + 1);
        }
    }
    format!("[{table}]")
}

impl DaemonConfig {
    /// Reads and checks a file; every error names the file, the line and the key.
    pub fn load(path: &Path) -> Result<DaemonConfig, ConfigError> {
        const MAX_BYTES: u64 = 1 << 20;
        let shown = path.display();
        let text = softworm_runtime::input::read_text_file(path, MAX_BYTES)
            .map_err(|e| ConfigError(format!("cannot read {shown}: {e}")))?;
        Self::parse(&text).map_err(|e| ConfigError(format!("{shown}: {e}")))
    }

    /// Parses and checks the text of a `wormd.toml`.
    pub fn parse(text: &str) -> Result<DaemonConfig, String> {
        let c: DaemonConfig = toml::from_str(text).map_err(|e| {
            let msg = e.message().lines().next().unwrap_or("invalid").to_string();
            match e.span() {
                Some(sp) => format!("{}: {msg}", at(text, sp.start)),
                None => msg,
            }
        })?;
        c.check(text)?;
        Ok(c)
    }

    /// `ros.namespace` is an absolute ROS name.
    pub fn check_namespace(&self, text: &str) -> Result<(), String> {
        let ns = &self.ros.namespace;
        if ns.starts_with('/') && ns.len() > 1 && !ns.ends_with('/') && ros_name(ns) {
            Ok(())
        } else {
            Err(format!(
                "{}: ros.namespace must be an absolute ROS name such as \"/softworm\", got {:?}",
                line_of(text, "ros", "namespace"),
                ns
            ))
        }
    }

    /// `ros.node_name` is one ROS name component.
    pub fn check_node_name(&self, text: &str) -> Result<(), String> {
        if !ros_name(&self.ros.node_name) || self.ros.node_name.contains('/') {
            return Err(format!(
                "{}: ros.node_name must be letters, digits and '_', got {:?}",
                line_of(text, "ros", "node_name"),
                self.ros.node_name
            ));
        }
        Ok(())
    }

    fn check(&self, text: &str) -> Result<(), String> {
        let range = |table: &str, key: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(format!(
                    "{}: {table}.{key} must be {lo} to {hi} {unit}, got {v}",
                    line_of(text, table, key)
                ))
            }
        };
        let b = &self.backend;
        range("backend", "speed", b.speed, 0.01, 100.0, "times real time")?;
        if b.kind != BackendKind::Sim && b.speed != 1.0 {
            return Err(format!(
                "{}: backend.speed must be 1 for a real board (got {}); only kind = \"sim\" runs faster or slower",
                line_of(text, "backend", "speed"),
                b.speed
            ));
        }
        range(
            "backend",
            "connect_timeout_s",
            b.connect_timeout_s,
            0.1,
            600.0,
            "s",
        )?;
        if b.kind != BackendKind::Sim && b.device.trim().is_empty() {
            return Err(format!(
                "{}: backend.device is required for kind = {:?} (e.g. /dev/ttyACM0 or can0)",
                line_of(text, "backend", "device"),
                b.kind
            ));
        }
        let mode = self.robot.gait_mode.trim();
        if !mode.is_empty() && softworm_control::GaitMode::parse(mode).is_none() {
            return Err(format!(
                "{}: robot.gait_mode must be \"sequential\" or \"timed\" (or empty: as worm.toml says), got {:?}",
                line_of(text, "robot", "gait_mode"),
                self.robot.gait_mode
            ));
        }
        if b.node_id > 15 {
            return Err(format!(
                "{}: backend.node_id must be 0 to 15, got {}",
                line_of(text, "backend", "node_id"),
                b.node_id
            ));
        }
        let r = &self.ros;
        range("ros", "pressure_hz", r.pressure_hz, 0.1, 1000.0, "Hz")?;
        range("ros", "state_hz", r.state_hz, 0.1, 1000.0, "Hz")?;
        range("ros", "diagnostics_hz", r.diagnostics_hz, 0.01, 100.0, "Hz")?;
        self.check_namespace(text)?;
        self.check_node_name(text)?;
        range(
            "loop",
            "rate_hz",
            self.control.rate_hz,
            10.0,
            10_000.0,
            "Hz",
        )?;
        if self.control.spin_us > 500 {
            return Err(format!(
                "{}: loop.spin_us must be 0 to 500 us, got {}",
                line_of(text, "loop", "spin_us"),
                self.control.spin_us
            ));
        }
        if self.control.realtime_priority > 99 {
            return Err(format!(
                "{}: loop.realtime_priority must be 0 to 99, got {}",
                line_of(text, "loop", "realtime_priority"),
                self.control.realtime_priority
            ));
        }
        let rec = &self.recording;
        range("recording", "max_file_mb", rec.max_file_mb, 1.0, 1e6, "MB")?;
        range("recording", "max_file_s", rec.max_file_s, 1.0, 1e7, "s")?;
        range(
            "recording",
            "flush_interval_s",
            rec.flush_interval_s,
            0.05,
            1.0,
            "s",
        )?;
        let ipc = &self.ipc;
        let prefix_ok = !ipc.service_prefix.is_empty()
            && ipc.service_prefix.len() <= 64
            && ipc
                .service_prefix
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '/'));
        if !prefix_ok {
            return Err(format!(
                "{}: ipc.service_prefix must be 1 to 64 letters, digits, '_', '-' or '/', got {:?}",
                line_of(text, "ipc", "service_prefix"),
                ipc.service_prefix
            ));
        }
        range(
            "ipc",
            "heartbeat_timeout_s",
            ipc.heartbeat_timeout_s,
            0.05,
            10.0,
            "s",
        )?;
        let fx = &self.foxglove;
        if fx.bind.parse::<std::net::IpAddr>().is_err() {
            return Err(format!(
                "{}: foxglove.bind must be an IP address such as \"127.0.0.1\" (loopback) or \"0.0.0.0\" (every interface), got {:?}",
                line_of(text, "foxglove", "bind"),
                fx.bind
            ));
        }
        range("foxglove", "rate_hz", fx.rate_hz, 0.1, 1000.0, "Hz")?;
        let sv = &self.supervision;
        range(
            "supervision",
            "stall_timeout_s",
            sv.stall_timeout_s,
            0.005,
            0.2,
            "s (the driver's vent must come before the board's 300 ms watchdog)",
        )?;
        range(
            "supervision",
            "stall_exit_s",
            sv.stall_exit_s,
            0.5,
            600.0,
            "s",
        )?;
        if sv.stall_exit_s <= sv.stall_timeout_s {
            return Err(format!(
                "{}: supervision.stall_exit_s ({}) must be longer than supervision.stall_timeout_s ({})",
                line_of(text, "supervision", "stall_exit_s"),
                sv.stall_exit_s,
                sv.stall_timeout_s
            ));
        }
        range(
            "supervision",
            "manual_hold_s",
            sv.manual_hold_s,
            0.0,
            86_400.0,
            "s",
        )?;
        if sv.surface_restarts > 1000 {
            return Err(format!(
                "{}: supervision.surface_restarts must be 0 to 1000, got {}",
                line_of(text, "supervision", "surface_restarts"),
                sv.surface_restarts
            ));
        }
        range(
            "supervision",
            "ros_duplicate_check_s",
            sv.ros_duplicate_check_s,
            0.0,
            30.0,
            "s",
        )?;
        if rec.enabled && rec.folder.as_os_str().is_empty() {
            return Err(format!(
                "{}: recording.folder is required when recording is enabled",
                line_of(text, "recording", "folder")
            ));
        }
        Ok(())
    }
}

/// A path from the config, relative to the config's folder.
pub fn relative_to(config_path: &Path, p: &str) -> PathBuf {
    let p = PathBuf::from(p);
    if p.is_absolute() {
        p
    } else {
        config_path.parent().unwrap_or(Path::new(".")).join(p)
    }
}

/// The robot file a config names, relative to the config's folder.
pub fn robot_path(config_path: &Path, c: &DaemonConfig) -> Option<PathBuf> {
    if c.robot.worm.trim().is_empty() {
        return None;
    }
    Some(relative_to(config_path, &c.robot.worm))
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT: &str = include_str!("../../../config/wormd.toml");

    #[test]
    fn the_shipped_config_is_valid() {
        let c = DaemonConfig::parse(DEFAULT).unwrap();
        assert_eq!(c.backend.kind, BackendKind::Sim);
        assert_eq!(c.ros.namespace, "/softworm");
        assert!(c.ipc.enabled && c.ipc.service_prefix == "softworm");
        assert!(!c.foxglove.enabled && c.foxglove.bind == "127.0.0.1");
    }

    #[test]
    fn unknown_keys_and_bad_values_name_line_and_key() {
        let line_of = |prefix: &str| {
            let n = DEFAULT
                .lines()
                .position(|l| l.starts_with(prefix))
                .expect("in the default config");
            format!("line {}", n + 1)
        };
        let e =
            DaemonConfig::parse(&DEFAULT.replace("[ros]\n", "[ros]\ncolour = 1\n")).unwrap_err();
        // "colour" lands on the line right after "[ros]", where "enabled" was.
        assert!(
            e.contains(&line_of("enabled = true")) && e.contains("colour"),
            "{e}"
        );
        let e =
            DaemonConfig::parse(&DEFAULT.replace("rate_hz = 1000.0", "rate_hz = 1e9")).unwrap_err();
        assert!(
            e.contains("loop.rate_hz") && e.contains(&line_of("rate_hz")),
            "{e}"
        );
        let e =
            DaemonConfig::parse(&DEFAULT.replace("kind = \"sim\"", "kind = \"usb\"")).unwrap_err();
        assert!(e.contains(&line_of("kind")) && e.contains("usb"), "{e}");
        let e = DaemonConfig::parse(&DEFAULT.replace("kind = \"sim\"", "kind = \"serial\""))
            .unwrap_err();
        assert!(e.contains("backend.device is required"), "{e}");
        let e = DaemonConfig::parse(&DEFAULT.replace("gait_mode = \"\"", "gait_mode = \"fast\""))
            .unwrap_err();
        assert!(
            e.contains(&line_of("gait_mode")) && e.contains("\"timed\"") && e.contains("fast"),
            "{e}"
        );
        let c = DaemonConfig::parse(&DEFAULT.replace("gait_mode = \"\"", "gait_mode = \"timed\""))
            .unwrap();
        assert_eq!(c.robot.gait_mode, "timed");
        let e =
            DaemonConfig::parse(&DEFAULT.replace("flush_interval_s = 1.0", "flush_interval_s = 5"))
                .unwrap_err();
        assert!(e.contains("recording.flush_interval_s"), "{e}");
        let e = DaemonConfig::parse(
            &DEFAULT.replace("namespace = \"/softworm\"", "namespace = \"x y\""),
        )
        .unwrap_err();
        assert!(e.contains("ros.namespace"), "{e}");
        let e = DaemonConfig::parse(
            &DEFAULT.replace("service_prefix = \"softworm\"", "service_prefix = \"a b\""),
        )
        .unwrap_err();
        assert!(
            e.contains("ipc.service_prefix") && e.contains(&line_of("service_prefix")),
            "{e}"
        );
        let e = DaemonConfig::parse(
            &DEFAULT.replace("heartbeat_timeout_s = 0.5", "heartbeat_timeout_s = 0"),
        )
        .unwrap_err();
        assert!(
            e.contains("ipc.heartbeat_timeout_s") && e.contains(&line_of("heartbeat_timeout_s")),
            "{e}"
        );
        let e = DaemonConfig::parse(&DEFAULT.replace("bind = \"127.0.0.1\"", "bind = \"robot\""))
            .unwrap_err();
        assert!(
            e.contains("foxglove.bind") && e.contains(&line_of("bind")),
            "{e}"
        );
        let e = DaemonConfig::parse(&DEFAULT.replace("[foxglove]\n", "[foxglove]\nport_x = 1\n"))
            .unwrap_err();
        // "port_x" lands on the line right after "[foxglove]".
        let after = DEFAULT
            .lines()
            .position(|l| l.starts_with("[foxglove]"))
            .unwrap()
            + 2;
        assert!(
            e.contains("port_x") && e.contains(&format!("line {after}")),
            "{e}"
        );
        let e = DaemonConfig::parse("[backend]\nkind = \"sim\"\n").unwrap_err();
        assert!(e.contains("missing"), "{e}");
    }
}
