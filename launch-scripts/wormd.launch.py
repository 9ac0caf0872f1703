"""ROS 2 launch file for wormd, the softworm daemon (a ROS 2 node written in Rust).

    ros2 launch launch-scripts/wormd.launch.py
    ros2 launch launch-scripts/wormd.launch.py config:=config/wormd-hil.toml
    ros2 launch launch-scripts/wormd.launch.py speed:=4 autostart:=true ros_domain_id:=7
    ros2 launch launch-scripts/wormd.launch.py parameters:=params.yaml namespace:=/worm2 name:=worm

wormd takes `--ros-args` as any ROS 2 node does, so the launch gives it its name, namespace
and parameters the way launch_ros's `Node` does: `-r __node:=`, `-r __ns:=`, and one
`--params-file` per parameter file or dict (a dict is written to a temporary YAML file under
`/**:`). With launch_ros installed it is a launch_ros `Node` (its `executable` the binary's
path, no package); without it, the same command line as a plain process
(`node_command`). From Python:

    from wormd_launch import wormd_node   # this file, loaded as a module
    wormd_node(parameters=[{"stroke_m": 0.007}, "params.yaml"], namespace="/worm2")

Arguments:

- `wormd`: the binary (default: this repository's target/release/wormd).
- `config`: the daemon's config (default: config/wormd.toml, the simulated worm).
- `speed`: the simulated worm's clock relative to the wall (sim backend only; default: the
  config's).
- `namespace`: the node's namespace, `-r __ns:=` (empty, the default: the config's
  `ros.namespace`).
- `name`: the node's name, `-r __node:=` (empty, the default: the config's `ros.node_name`).
- `parameters`: parameter files (the standard YAML, `/**:` or the node's name, then
  `ros__parameters:`), separated by commas; later ones win, as on a command line.
- `ros_domain_id`: the DDS domain, passed to wormd as ROS_DOMAIN_ID (default: the
  environment's ROS_DOMAIN_ID, else 0).
- `autostart`: configure and activate at start, without a lifecycle manager (default: false).
- `record_dir`: where recordings go (default: the config's `recording.folder`).

Stopping the launch (Ctrl-C) sends wormd SIGINT, which vents every channel and flushes the
recording; SIGTERM follows after `sigterm_timeout` seconds only if it has not exited. When
wormd exits by itself, the launch shuts down with it.
"""

import os
import tempfile

try:
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, Shutdown
    from launch.substitutions import EnvironmentVariable, LaunchConfiguration
except ImportError:  # node_command alone needs nothing of launch (tests build it without)
    LaunchDescription = None

try:
    from launch_ros.actions import Node
except ImportError:
    Node = None

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))


def _truthy(text):
    value = text.strip().lower()
    if value in ("true", "1", "yes", "on"):
        return True
    if value in ("false", "0", "no", "off", ""):
        return False
    raise ValueError(f"autostart must be true or false, got {text!r}")


def _yaml_scalar(value):
    """A parameter value as YAML writes it (doubles keep their point: 7.0, not 7)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    text = str(value)
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _params_file(params, folder):
    """A dict of parameters as the file launch_ros writes for it: every node (`/**`)."""
    fd, path = tempfile.mkstemp(prefix="wormd_params_", suffix=".yaml", dir=folder)
    with os.fdopen(fd, "w") as f:
        f.write("/**:\n  ros__parameters:\n")
        for name, value in params.items():
            f.write(f"    {name}: {_yaml_scalar(value)}\n")
    return path


def node_command(
    wormd,
    config,
    parameters=(),
    name="",
    namespace="",
    speed="",
    record_dir="",
    autostart=False,
    params_folder=None,
):
    """The command line for wormd as launch_ros's Node builds one: the daemon's own
    arguments, then `--ros-args` with the name, the namespace and a `--params-file` per
    parameter file or dict, in the order given."""
    cmd = [wormd, "--config", config]
    if speed:
        cmd += ["--speed", speed]
    if record_dir:
        cmd += ["--record-dir", record_dir]
    if autostart:
        cmd.append("--autostart")
    ros = []
    if name:
        ros += ["-r", f"__node:={name}"]
    if namespace:
        ros += ["-r", f"__ns:={namespace}"]
    for p in parameters:
        if isinstance(p, dict):
            ros += ["--params-file", _params_file(p, params_folder)]
        else:
            ros += ["--params-file", os.fspath(p)]
    return cmd + (["--ros-args"] + ros if ros else [])


def wormd_node(
    wormd=os.path.join(REPO, "target", "release", "wormd"),
    config=os.path.join(REPO, "config", "wormd.toml"),
    parameters=(),
    name="",
    namespace="",
    speed="",
    record_dir="",
    autostart=False,
    domain="0",
):
    """The wormd action: a launch_ros Node where launch_ros is installed, else a process
    with the same command line."""
    env = {"ROS_DOMAIN_ID": domain}
    own = node_command(wormd, config, speed=speed, record_dir=record_dir, autostart=autostart)
    # SIGINT first (vent and flush); give it time before SIGTERM and SIGKILL.
    stopping = dict(sigterm_timeout="10", sigkill_timeout="5", on_exit=[Shutdown(reason="wormd exited")])
    if Node is not None:
        return Node(
            executable=wormd,
            name=name or None,
            namespace=namespace or None,
            parameters=list(parameters),
            arguments=own[1:],
            output="screen",
            additional_env=env,
            **stopping,
        )
    cmd = node_command(
        wormd, config, parameters, name, namespace, speed, record_dir, autostart
    )
    return ExecuteProcess(cmd=cmd, name="wormd", output="screen", additional_env=env, **stopping)


def _wormd(context):
    """The wormd action, with the arguments resolved (empty ones are left out, so that the
    config's values stand)."""

    def arg(name):
        return LaunchConfiguration(name).perform(context).strip()

    domain = arg("ros_domain_id")
    if not (domain.isdigit() and 0 <= int(domain) <= 232):
        raise ValueError(f"ros_domain_id must be 0 to 232, got {domain!r}")
    files = [f.strip() for f in arg("parameters").split(",") if f.strip()]
    return [
        wormd_node(
            wormd=arg("wormd"),
            config=arg("config"),
            parameters=files,
            name=arg("name"),
            namespace=arg("namespace"),
            speed=arg("speed"),
            record_dir=arg("record_dir"),
            autostart=_truthy(arg("autostart")),
            domain=domain,
        )
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "wormd",
                default_value=os.path.join(REPO, "target", "release", "wormd"),
                description="the wormd binary",
            ),
            DeclareLaunchArgument(
                "config",
                default_value=os.path.join(REPO, "config", "wormd.toml"),
                description="the daemon's config (wormd.toml)",
            ),
            DeclareLaunchArgument(
                "speed", default_value="", description="sim clock / wall clock (sim only)"
            ),
            DeclareLaunchArgument(
                "namespace", default_value="", description="ROS namespace (empty: the config's)"
            ),
            DeclareLaunchArgument(
                "ros_domain_id",
                default_value=EnvironmentVariable("ROS_DOMAIN_ID", default_value="0"),
                description="DDS domain, 0 to 232",
            ),
            DeclareLaunchArgument(
                "autostart", default_value="false", description="configure and activate at start"
            ),
            DeclareLaunchArgument(
                "record_dir", default_value="", description="recording folder (empty: the config's)"
            ),
            DeclareLaunchArgument(
                "name", default_value="", description="node name (empty: the config's)"
            ),
            DeclareLaunchArgument(
                "parameters",
                default_value="",
                description="parameter files (ROS 2 YAML), comma-separated; later ones win",
            ),
            OpaqueFunction(function=_wormd),
        ]
    )
