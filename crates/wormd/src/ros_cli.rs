//! What a ROS 2 user gives the node at start: `--ros-args` (name, namespace, `-p`,
//! `--params-file`, `--log-level`) and `wormd.toml`'s `[parameters]`, applied with the checks
//! a `set_parameters` call gets (the parameter's name and type, its range, then planning
//! with the model).
//!
//! Precedence, lowest first: `worm.toml`'s `[gait]` and the segments' rate limits,
//! `wormd.toml`'s `robot.gait_mode`, `wormd.toml`'s `[parameters]`, then each `-p` and
//! `--params-file` in command-line order (the last one given wins, as in rcl); at run time
//! `set_parameters` changes them again. For the name: `[ros]`, then `--namespace`, then
//! `-r __ns:=` / `-r __node:=`.

use crate::config::{BackendKind, DaemonConfig};
use softworm_ros::ros_args::{self, Item, Value};
use softworm_ros::translate::{self, PARAMETERS, ParamValue};
use softworm_runtime::Tunables;
use std::path::Path;

/// `-r __node:=` and `-r __ns:=` for this node (no prefix, or the node's own name from the
/// config), checked as the file's keys are.
pub fn apply_names(cfg: &mut DaemonConfig, items: &[Item]) -> Result<(), String> {
    let own = cfg.ros.node_name.clone();
    let mine = |node: &Option<String>| for_node(node, &own);
    for item in items {
        match item {
            Item::NodeName { node, name } if mine(node) => {
                let mut c = cfg.clone();
                c.ros.node_name = name.clone();
                c.check_node_name("")
                    .map_err(|_| format!("--ros-args -r __node:={name}: a node name is letters, digits and '_', not starting with a digit"))?;
                cfg.ros.node_name = name.clone();
            }
            Item::Namespace { node, namespace } if mine(node) => {
                let mut c = cfg.clone();
                c.ros.namespace = namespace.clone();
                c.check_namespace("").map_err(|_| {
                    format!(
                        "--ros-args -r __ns:={namespace}: the namespace must be an absolute ROS name such as /softworm"
                    )
                })?;
                cfg.ros.namespace = namespace.clone();
            }
            _ => {}
        }
    }
    Ok(())
}

/// Whether an item with this node prefix (`wormd:__ns:=...`) is for the node named `own` (its
/// name in the config, before any remap, as rcl matches prefixes); no prefix: every node.
fn for_node(prefix: &Option<String>, own: &str) -> bool {
    prefix.as_deref().is_none_or(|n| n == own)
}

/// The log filter `--log-level` asks for (the last one for all loggers or for this node), in
/// `tracing`'s words; `None` when none is given.
pub fn log_filter(items: &[Item], node_name: &str) -> Option<String> {
    items.iter().rev().find_map(|i| match i {
        Item::LogLevel { logger, level }
            if logger
                .as_deref()
                .is_none_or(|l| l == node_name || l == "wormd") =>
        {
            let l = match level.as_str() {
                "fatal" => "error",
                other => other,
            };
            Some(format!(
                "{l},rustdds=error,ros2_client=error,rosout_raw=off"
            ))
        }
        _ => None,
    })
}

/// One value to apply, with where it came from (for messages).
struct Given {
    source: String,
    name: String,
    value: Value,
    /// An unknown name is a mistake (not a wildcard's parameter for another node).
    exact: bool,
}

/// The parameters of `wormd.toml` and of the command line, applied in order of precedence
/// onto the robot's tunables, then planned with the model. Returns the tunables in force and
/// a line per value applied; `read` reads a parameter file.
pub fn apply_parameters(
    cfg: &DaemonConfig,
    base: Tunables,
    items: &[Item],
    read: &dyn Fn(&Path) -> Result<String, String>,
) -> Result<Applied, String> {
    let fqn = format!(
        "{}/{}",
        cfg.ros.namespace.trim_end_matches('/'),
        cfg.ros.node_name
    );
    let mut given = Vec::new();
    for (name, v) in &cfg.parameters {
        given.push(Given {
            source: "wormd.toml [parameters]".into(),
            name: name.clone(),
            value: toml_value(v),
            exact: true,
        });
    }
    let own = cfg.ros.node_name.clone();
    for item in items {
        match item {
            Item::Param {
                node,
                name,
                value,
                text,
            } if for_node(node, &own) => given.push(Given {
                source: format!("--ros-args -p {text}"),
                name: name.clone(),
                value: value.clone(),
                exact: true,
            }),
            Item::ParamsFile(f) => {
                let text = read(Path::new(f))?;
                let found = ros_args::params_for_node(&text, &fqn)
                    .map_err(|e| format!("--params-file {f}: {e}"))?;
                given.extend(found.into_iter().map(|p| Given {
                    source: format!("--params-file {f} ({})", p.key),
                    name: p.name,
                    value: p.value,
                    exact: p.exact,
                }));
            }
            _ => {}
        }
    }
    let mut t = base;
    let mut applied = Vec::new();
    let mut use_sim_time = false;
    for g in given {
        if g.name == "use_sim_time" {
            // On the simulated worm the node publishes /clock and stamps with it; a board
            // has no simulated clock to follow.
            match g.value {
                Value::Bool(true) if cfg.backend.kind != BackendKind::Sim => {
                    return Err(format!(
                        "{}: use_sim_time = true needs the simulated worm (backend.kind = \"sim\"): a board runs on wall time and there is no /clock",
                        g.source
                    ));
                }
                Value::Bool(b) => {
                    use_sim_time = b;
                    applied.push(format!("use_sim_time = {b} ({})", g.source));
                    continue;
                }
                other => {
                    return Err(format!(
                        "{}: use_sim_time is a bool (true or false), got {other:?}",
                        g.source
                    ));
                }
            }
        }
        if !PARAMETERS.contains(&g.name.as_str()) {
            if g.exact {
                return Err(format!(
                    "{}: unknown parameter {:?}; wormd has {}, use_sim_time",
                    g.source,
                    g.name,
                    PARAMETERS.join(", ")
                ));
            }
            tracing::info!(
                "{}: {} is not a parameter of wormd (for another node): ignored",
                g.source,
                g.name
            );
            continue;
        }
        let v = match &g.value {
            Value::Double(x) => ParamValue::Double(*x),
            Value::Text(s) if !translate::is_text_parameter(&g.name) => {
                return Err(format!(
                    "{}: {} is a double (for example 0.005), got the string {s:?} (YAML reads 0.005, 1e-3, .nan and .inf as doubles)",
                    g.source, g.name
                ));
            }
            Value::Text(s) => ParamValue::Text(s.clone()),
            Value::Integer(i) if !translate::is_text_parameter(&g.name) => {
                return Err(format!(
                    "{}: {} is a double: write {i}.0 (ROS reads {i} as an integer, and a double parameter refuses it)",
                    g.source, g.name
                ));
            }
            Value::Integer(i) => {
                return Err(format!(
                    "{}: {}",
                    g.source,
                    translate::wrong_type(&g.name, i)
                ));
            }
            Value::Bool(b) => {
                return Err(format!(
                    "{}: {}",
                    g.source,
                    translate::wrong_type(&g.name, b)
                ));
            }
            Value::Other(kind) => {
                return Err(format!(
                    "{}: {} (got a YAML {kind})",
                    g.source,
                    translate::wrong_type(&g.name, kind)
                ));
            }
        };
        t = translate::with_tunable(&t, &g.name, &v).map_err(|e| format!("{}: {e}", g.source))?;
        t.validate().map_err(|e| format!("{}: {e}", g.source))?;
        applied.push(format!("{} = {} ({})", g.name, shown(&v), g.source));
    }
    Ok(Applied {
        tunables: t,
        lines: applied,
        use_sim_time,
    })
}

/// What [`apply_parameters`] found.
#[derive(Debug)]
pub struct Applied {
    /// The tunables in force.
    pub tunables: Tunables,
    /// A line per value applied, with its source.
    pub lines: Vec<String>,
    /// `use_sim_time`'s start value.
    pub use_sim_time: bool,
}

fn shown(v: &ParamValue) -> String {
    match v {
        ParamValue::Double(x) => x.to_string(),
        ParamValue::Text(s) => format!("{s:?}"),
    }
}

/// A `[parameters]` value as ROS would type it.
fn toml_value(v: &toml::Value) -> Value {
    match v {
        toml::Value::Float(x) => Value::Double(*x),
        toml::Value::Integer(i) => Value::Integer(*i),
        toml::Value::String(s) => Value::Text(s.clone()),
        toml::Value::Boolean(b) => Value::Bool(*b),
        toml::Value::Array(_) => Value::Other("array"),
        toml::Value::Table(_) => Value::Other("table"),
        toml::Value::Datetime(_) => Value::Other("datetime"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT: &str = include_str!("../../../config/wormd.toml");

    fn cfg(extra: &str) -> DaemonConfig {
        DaemonConfig::parse(&format!("{DEFAULT}\n{extra}")).unwrap()
    }

    fn base() -> Tunables {
        let sc = softworm_config::Scenario::paper_worm();
        Tunables::of(&sc.segments, &sc.gait)
    }

    fn items(s: &str) -> Vec<Item> {
        let a: Vec<String> = s.split_whitespace().map(str::to_string).collect();
        ros_args::split(&a).unwrap().1
    }

    fn no_file(_: &Path) -> Result<String, String> {
        Err("no file".into())
    }

    #[test]
    fn later_sources_win_in_command_line_order() {
        let c = cfg("[parameters]\nstroke_m = 0.004\nsettle_dwell_s = 0.2\n");
        let file = "/**:\n  ros__parameters:\n    stroke_m: 0.005\n    other_nodes_value: 3\n";
        let read = |_: &Path| Ok(file.to_string());
        let a = apply_parameters(
            &c,
            base(),
            &items(
                "--ros-args -p stroke_m:=0.0065 --params-file p.yaml -p friction_safety_factor:=2.0",
            ),
            &read,
        )
        .unwrap();
        let (t, applied) = (a.tunables, a.lines);
        // The file comes after the -p: its 5 mm stands.
        assert_eq!(t.stroke_m, 0.005);
        assert_eq!(t.settle_dwell_s, 0.2);
        assert_eq!(t.friction_safety_factor, 2.0);
        assert_eq!(applied.len(), 5, "{applied:?}");
        let a = apply_parameters(
            &c,
            base(),
            &items("--ros-args --params-file p.yaml -p stroke_m:=0.0065"),
            &read,
        )
        .unwrap();
        assert_eq!(a.tunables.stroke_m, 0.0065);
        assert!(!a.use_sim_time);
    }

    #[test]
    fn what_set_parameters_refuses_is_refused_with_its_source() {
        let c = cfg("");
        for (args, needle) in [
            (
                "--ros-args -p stroke_m:=7",
                "stroke_m is a double: write 7.0",
            ),
            ("--ros-args -p stroke_m:=0.5", "stroke must be 0.5 to 30 mm"),
            ("--ros-args -p gait_mode:=fast", "gait_mode must be"),
            (
                "--ros-args -p strok_m:=0.005",
                "unknown parameter \"strok_m\"",
            ),
            ("--ros-args -p use_sim_time:=1", "use_sim_time is a bool"),
            ("--ros-args --params-file nowhere.yaml", "no file"),
        ] {
            let e = apply_parameters(&c, base(), &items(args), &no_file).unwrap_err();
            assert!(e.contains(needle), "{args}: {e}");
        }
        let e = apply_parameters(&cfg("[parameters]\nstroke_m = 6\n"), base(), &[], &no_file)
            .unwrap_err();
        assert!(
            e.contains("wormd.toml [parameters]") && e.contains("a double"),
            "{e}"
        );
        // Another node's parameters are left alone.
        let a = apply_parameters(
            &c,
            base(),
            &items("--ros-args -p other:stroke_m:=0.004 -p use_sim_time:=true"),
            &no_file,
        )
        .unwrap();
        assert_eq!(a.tunables, base());
        assert!(a.use_sim_time);
        // A board has no simulated clock.
        let board = DaemonConfig::parse(
            &DEFAULT
                .replace("kind = \"sim\"", "kind = \"serial\"")
                .replace("device = \"\"", "device = \"/dev/ttyACM0\""),
        )
        .unwrap();
        let e = apply_parameters(
            &board,
            base(),
            &items("--ros-args -p use_sim_time:=true"),
            &no_file,
        )
        .unwrap_err();
        assert!(e.contains("needs the simulated worm"), "{e}");
    }

    #[test]
    fn remaps_rename_this_node_only() {
        let mut c = cfg("");
        apply_names(
            &mut c,
            &items("--ros-args -r __ns:=/worm2 -r other:__node:=x -r wormd:__node:=worm"),
        )
        .unwrap();
        assert_eq!(
            (c.ros.namespace.as_str(), c.ros.node_name.as_str()),
            ("/worm2", "worm")
        );
        assert!(apply_names(&mut c, &items("--ros-args -r __ns:=worm2")).is_err());
        assert!(apply_names(&mut c, &items("--ros-args -r __node:=9lives")).is_err());
    }
}
