//! The ROS 2 command line a node takes (`--ros-args ... [--]`) and the standard parameter
//! file (`<node>: ros__parameters: ...`, with `*` and `**` wildcards), parsed as rcl parses
//! them. Pure: the shell reads the files, resolves the node's name and applies the values
//! (see `wormd`).
//!
//! Supported in a `--ros-args` section: `-p`/`--param [node:]name:=value` (the value read as
//! YAML: `0.007` a double, `7` an integer, `true` a bool, `timed` a string),
//! `--params-file FILE`, `-r`/`--remap [node:]__node:=NAME` (also `__name`) and
//! `[node:]__ns:=/NS`, `--log-level [logger:=]LEVEL`. Anything else (topic remaps,
//! enclaves, log config files) is refused with what is supported: wormd would otherwise
//! run with a setting its user believes is in force.

use yaml_rust2::Yaml;

/// A parameter value as ROS reads it from a command line or a YAML file.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// `true` / `false`.
    Bool(bool),
    /// A YAML integer (`7`): ROS does not turn it into a double.
    Integer(i64),
    /// A YAML float (`0.007`, `7.0`).
    Double(f64),
    /// A string.
    Text(String),
    /// Anything else (an array, a mapping, null), by the name of its kind.
    Other(&'static str),
}

/// One item of a `--ros-args` section, in command-line order.
#[derive(Clone, Debug, PartialEq)]
pub enum Item {
    /// `-p [node:]name:=value`.
    Param {
        /// The node it is for (`None`: every node of the process).
        node: Option<String>,
        /// Parameter name.
        name: String,
        /// Its value.
        value: Value,
        /// As typed, for messages.
        text: String,
    },
    /// `--params-file FILE`.
    ParamsFile(String),
    /// `-r [node:]__node:=NAME` (`__name` too).
    NodeName {
        /// The node it is for.
        node: Option<String>,
        /// The new name.
        name: String,
    },
    /// `-r [node:]__ns:=/NS`.
    Namespace {
        /// The node it is for.
        node: Option<String>,
        /// The new namespace.
        namespace: String,
    },
    /// `--log-level [logger:=]LEVEL`.
    LogLevel {
        /// The logger (`None`: all).
        logger: Option<String>,
        /// `debug`, `info`, `warn`, `error` or `fatal` (lower case).
        level: String,
    },
}

/// A parameter found for the node, with where it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct Found {
    /// Parameter name (nested YAML keys joined with `.`).
    pub name: String,
    /// Its value.
    pub value: Value,
    /// The node key that matched (`/**`, `/softworm/wormd`, ...).
    pub key: String,
    /// Whether the key ends in the node's own name (`/softworm/wormd`, `/**/wormd`): an
    /// unknown name there is a mistake, while `/**`'s parameters may be for other nodes.
    pub exact: bool,
}

/// Splits a process's arguments (without the program name) into the node's own and the
/// items of its `--ros-args` sections. A section runs to `--` or the end; there may be
/// several.
pub fn split(args: &[String]) -> Result<(Vec<String>, Vec<Item>), String> {
    let mut own = Vec::new();
    let mut items = Vec::new();
    let mut it = args.iter();
    let mut in_ros = false;
    while let Some(a) = it.next() {
        if a == "--ros-args" {
            in_ros = true;
            continue;
        }
        if !in_ros {
            own.push(a.clone());
            continue;
        }
        let mut operand = |flag: &str| {
            it.next()
                .cloned()
                .ok_or_else(|| format!("--ros-args: {flag} needs a value"))
        };
        match a.as_str() {
            "--" => in_ros = false,
            "-p" | "--param" => items.push(param(&operand(a)?)?),
            "--params-file" => items.push(Item::ParamsFile(operand(a)?)),
            "-r" | "--remap" => items.push(remap(&operand(a)?)?),
            "--log-level" => items.push(log_level(&operand(a)?)?),
            other => {
                return Err(format!(
                    "--ros-args: {other:?} is not supported by wormd (it takes -p/--param, \
                     --params-file, -r/--remap __node:= and __ns:=, --log-level)"
                ));
            }
        }
    }
    Ok((own, items))
}

/// `[prefix:]left:=right`, the prefix split off at the first `:` of the left side.
fn assignment<'a>(
    flag: &str,
    text: &'a str,
) -> Result<(Option<&'a str>, &'a str, &'a str), String> {
    let Some((left, right)) = text.split_once(":=") else {
        return Err(format!("--ros-args: {flag} {text:?} must be NAME:=VALUE"));
    };
    let (node, name) = match left.split_once(':') {
        Some((n, rest)) => (Some(n), rest),
        None => (None, left),
    };
    if name.is_empty() || node.is_some_and(str::is_empty) {
        return Err(format!("--ros-args: {flag} {text:?} must be NAME:=VALUE"));
    }
    Ok((node, name, right))
}

fn param(text: &str) -> Result<Item, String> {
    let (node, name, value) = assignment("-p", text)?;
    let value = scalar(value).map_err(|e| format!("--ros-args: -p {text:?}: {e}"))?;
    Ok(Item::Param {
        node: node.map(str::to_string),
        name: name.to_string(),
        value,
        text: text.to_string(),
    })
}

fn remap(text: &str) -> Result<Item, String> {
    let (node, from, to) = assignment("-r", text)?;
    let node = node.map(str::to_string);
    match from {
        "__node" | "__name" => Ok(Item::NodeName {
            node,
            name: to.to_string(),
        }),
        "__ns" => Ok(Item::Namespace {
            node,
            namespace: to.to_string(),
        }),
        _ => Err(format!(
            "--ros-args: -r {text:?}: wormd does not remap topic or service names; it takes \
             __node:= and __ns:= (the topics follow the namespace)"
        )),
    }
}

fn log_level(text: &str) -> Result<Item, String> {
    let (logger, level) = match text.split_once(":=") {
        Some((l, v)) => (Some(l.to_string()), v),
        None => (None, text),
    };
    let level = level.trim().to_ascii_lowercase();
    if !["debug", "info", "warn", "error", "fatal"].contains(&level.as_str()) {
        return Err(format!(
            "--ros-args: --log-level {text:?}: the level must be debug, info, warn, error or fatal"
        ));
    }
    Ok(Item::LogLevel { logger, level })
}

/// A command-line value read as YAML, as rcl does.
fn scalar(text: &str) -> Result<Value, String> {
    let docs = load(text)?;
    Ok(match docs.into_iter().next() {
        // `-p name:=` is an empty string.
        None | Some(Yaml::Null) => Value::Text(String::new()),
        Some(y) => value(&y),
    })
}

fn value(y: &Yaml) -> Value {
    match y {
        Yaml::Boolean(b) => Value::Bool(*b),
        Yaml::Integer(i) => Value::Integer(*i),
        Yaml::Real(_) => y.as_f64().map_or(Value::Other("float"), Value::Double),
        Yaml::String(s) => Value::Text(s.clone()),
        Yaml::Array(_) => Value::Other("array"),
        Yaml::Hash(_) => Value::Other("mapping"),
        Yaml::Null => Value::Other("null"),
        _ => Value::Other("value"),
    }
}

/// Parses YAML, refusing anchors and aliases: an alias is copied where it is used, so a
/// small file could stand for an endless one.
fn load(text: &str) -> Result<Vec<Yaml>, String> {
    use yaml_rust2::parser::{Event, Parser};
    let mut parser = Parser::new_from_str(text);
    loop {
        match parser.next_token() {
            Ok((Event::StreamEnd, _)) => break,
            Ok((Event::Alias(_), mark)) => {
                return Err(format!(
                    "line {}: aliases (*name) are not taken; write the values out",
                    mark.line()
                ));
            }
            Ok(_) => {}
            Err(e) => return Err(e.to_string()),
        }
    }
    yaml_rust2::YamlLoader::load_from_str(text).map_err(|e| e.to_string())
}

/// The parameters a parameter file gives the node `fqn` (`/ns/name`), in file order. Node
/// keys are joined down to `ros__parameters` (`softworm: wormd: ros__parameters:` is
/// `/softworm/wormd`), a key without a leading `/` counts from the root, and `*` matches
/// one name, `**` any number, as rcl matches them.
pub fn params_for_node(text: &str, fqn: &str) -> Result<Vec<Found>, String> {
    let docs = load(text)?;
    let mut out = Vec::new();
    match docs.first() {
        None | Some(Yaml::Null) => {}
        Some(Yaml::Hash(h)) => walk(h, &mut Vec::new(), fqn, &mut out)?,
        Some(_) => {
            return Err("a parameter file is a mapping of node names to `ros__parameters:`".into());
        }
    }
    if docs.len() > 1 {
        return Err("a parameter file holds one YAML document".into());
    }
    Ok(out)
}

fn walk(
    map: &yaml_rust2::yaml::Hash,
    path: &mut Vec<String>,
    fqn: &str,
    out: &mut Vec<Found>,
) -> Result<(), String> {
    for (k, v) in map {
        let Some(key) = k.as_str() else {
            return Err(format!("node names are strings, got {k:?}"));
        };
        if key == "ros__parameters" {
            let pattern = format!("/{}", path.join("/"));
            let Yaml::Hash(params) = v else {
                return Err(format!("{pattern}: ros__parameters must be a mapping"));
            };
            if matches(&pattern, fqn) {
                // A key that ends in the node's own name (`/**/wormd` too) is for this
                // node; one that ends in a wildcard is for every node.
                let named = path.last().is_some_and(|t| t != "*" && t != "**");
                flatten(params, "", &pattern, named, out)?;
            }
            continue;
        }
        let Yaml::Hash(inner) = v else {
            return Err(format!(
                "{key:?}: expected a node name with `ros__parameters:` below it"
            ));
        };
        let n = path.len();
        path.extend(key.split('/').filter(|t| !t.is_empty()).map(str::to_string));
        walk(inner, path, fqn, out)?;
        path.truncate(n);
    }
    Ok(())
}

fn flatten(
    map: &yaml_rust2::yaml::Hash,
    prefix: &str,
    key: &str,
    exact: bool,
    out: &mut Vec<Found>,
) -> Result<(), String> {
    for (k, v) in map {
        let Some(name) = k.as_str() else {
            return Err(format!("{key}: parameter names are strings, got {k:?}"));
        };
        let full = if prefix.is_empty() {
            name.to_string()
        } else {
            format!("{prefix}.{name}")
        };
        match v {
            Yaml::Hash(inner) => flatten(inner, &full, key, exact, out)?,
            _ => out.push(Found {
                name: full,
                value: value(v),
                key: key.to_string(),
                exact,
            }),
        }
    }
    Ok(())
}

/// Whether a node key (`/**`, `/*/wormd`, `/softworm/wormd`) matches a node's full name.
pub fn matches(pattern: &str, fqn: &str) -> bool {
    fn go(p: &[&str], n: &[&str]) -> bool {
        match p.split_first() {
            None => n.is_empty(),
            Some((&"**", rest)) => (0..=n.len()).any(|k| go(rest, &n[k..])),
            Some((&"*", rest)) => !n.is_empty() && go(rest, &n[1..]),
            Some((t, rest)) => n.first() == Some(t) && go(rest, &n[1..]),
        }
    }
    let tokens = |s: &str| -> Vec<String> {
        s.split('/')
            .filter(|t| !t.is_empty())
            .map(str::to_string)
            .collect()
    };
    let (p, n) = (tokens(pattern), tokens(fqn));
    let p: Vec<&str> = p.iter().map(String::as_str).collect();
    let n: Vec<&str> = n.iter().map(String::as_str).collect();
    go(&p, &n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_string).collect()
    }

    #[test]
    fn a_ros_section_is_split_off_and_ends_at_a_double_dash() {
        let (own, items) = split(&args(
            "--config w.toml --ros-args -p stroke_m:=0.007 -r __ns:=/worm2 -r __node:=worm \
             --params-file p.yaml --log-level DEBUG -- --autostart",
        ))
        .unwrap();
        assert_eq!(own, args("--config w.toml --autostart"));
        assert_eq!(
            items,
            vec![
                Item::Param {
                    node: None,
                    name: "stroke_m".into(),
                    value: Value::Double(0.007),
                    text: "stroke_m:=0.007".into()
                },
                Item::Namespace {
                    node: None,
                    namespace: "/worm2".into()
                },
                Item::NodeName {
                    node: None,
                    name: "worm".into()
                },
                Item::ParamsFile("p.yaml".into()),
                Item::LogLevel {
                    logger: None,
                    level: "debug".into()
                },
            ]
        );
    }

    #[test]
    fn values_are_read_as_yaml() {
        let v = |s: &str| match param(&format!("x:={s}")).unwrap() {
            Item::Param { value, .. } => value,
            _ => unreachable!(),
        };
        assert_eq!(v("7"), Value::Integer(7));
        assert_eq!(v("7.0"), Value::Double(7.0));
        assert_eq!(v("1e-3"), Value::Double(1e-3));
        assert_eq!(v("true"), Value::Bool(true));
        assert_eq!(v("timed"), Value::Text("timed".into()));
        assert_eq!(v("'0.5'"), Value::Text("0.5".into()));
        assert_eq!(v(""), Value::Text(String::new()));
        assert_eq!(v("[1, 2]"), Value::Other("array"));
        match param("wormd:stroke_m:=0.005").unwrap() {
            Item::Param { node, name, .. } => {
                assert_eq!(node.as_deref(), Some("wormd"));
                assert_eq!(name, "stroke_m");
            }
            _ => unreachable!(),
        }
    }

    #[test]
    fn what_wormd_cannot_honour_is_refused_with_what_it_takes() {
        for bad in [
            "--ros-args -r chatter:=talk",
            "--ros-args -e /enclave",
            "--ros-args -p stroke_m",
            "--ros-args -p :=1",
            "--ros-args --params-file",
            "--ros-args --log-level loud",
        ] {
            assert!(split(&args(bad)).is_err(), "{bad}");
        }
        let e = split(&args("--ros-args -r chatter:=talk")).unwrap_err();
        assert!(e.contains("__node:= and __ns:="), "{e}");
    }

    #[test]
    fn wildcards_match_as_rcl_matches_them() {
        let fqn = "/softworm/wormd";
        for (p, m) in [
            ("/**", true),
            ("/**/wormd", true),
            ("/*/wormd", true),
            ("/softworm/wormd", true),
            ("softworm/wormd", true),
            ("/softworm/**", true),
            ("/wormd", false),
            ("/*", false),
            ("/softworm/*/wormd", false),
            ("/**/softworm/**/wormd", true),
        ] {
            assert_eq!(matches(p, fqn), m, "{p}");
        }
        assert!(matches("/wormd", "/wormd"));
    }

    #[test]
    fn a_parameter_file_gives_what_matches_the_node_in_file_order() {
        let text = "\
/**:
  ros__parameters:
    settle_dwell_s: 0.2
    use_sim_time: false
softworm:
  wormd:
    ros__parameters:
      stroke_m: 0.007
      nested:
        value: 1
/other/node:
  ros__parameters:
    stroke_m: 0.001
";
        let found = params_for_node(text, "/softworm/wormd").unwrap();
        let names: Vec<_> = found
            .iter()
            .map(|f| (f.name.as_str(), f.key.as_str(), f.exact))
            .collect();
        assert_eq!(
            names,
            [
                ("settle_dwell_s", "/**", false),
                ("use_sim_time", "/**", false),
                ("stroke_m", "/softworm/wormd", true),
                ("nested.value", "/softworm/wormd", true),
            ]
        );
        assert_eq!(found[2].value, Value::Double(0.007));
        assert!(params_for_node("", "/a/b").unwrap().is_empty());
    }

    #[test]
    fn malformed_files_are_refused_with_the_reason() {
        for bad in [
            "- a\n- b\n",
            "wormd: 3\n",
            "wormd:\n  ros__parameters: 3\n",
            "a: &x [1, 2]\nb: *x\n",
            "wormd: {ros__parameters: {x: 1}\n",
            "a: 1\n---\nb: 2\n",
        ] {
            assert!(params_for_node(bad, "/wormd").is_err(), "{bad:?}");
        }
        let e = params_for_node("a: &x [1]\nb: *x\n", "/wormd").unwrap_err();
        assert!(e.contains("aliases"), "{e}");
    }
}
