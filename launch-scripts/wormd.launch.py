"""ROS 2 launch file for wormd, the softworm daemon (a ROS 2 node written in Rust).

    ros2 launch launch-scripts/wormd.launch.py
    ros2 launch launch-scripts/wormd.launch.py config:=config/wormd-hil.toml
    ros2 launch launch-scripts/wormd.launch.py speed:=4 autostart:=true ros_domain_id:=7

wormd is started as a plain process (ExecuteProcess), not a launch_ros Node: it is not an
rclcpp/rclpy node and does not read `--ros-args`; its name, namespace and rates come from its
config file ([ros] in wormd.toml). Arguments:

- `wormd`: the binary (default: this repository's target/release/wormd).
- `config`: the daemon's config (default: config/wormd.toml, the simulated worm).
- `speed`: the simulated worm's clock relative to the wall (sim backend only; default: the
  config's).
- `namespace`: passed as `--namespace` (empty, the default: the config's `ros.namespace`).
- `ros_domain_id`: the DDS domain, passed to wormd as ROS_DOMAIN_ID (default: the
  environment's ROS_DOMAIN_ID, else 0).
- `autostart`: configure and activate at start, without a lifecycle manager (default: false).
- `record_dir`: where recordings go (default: the config's `recording.folder`).

Stopping the launch (Ctrl-C) sends wormd SIGINT, which vents every channel and flushes the
recording; SIGTERM follows after `sigterm_timeout` seconds only if it has not exited. When
wormd exits by itself, the launch shuts down with it.
"""

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, Shutdown
from launch.substitutions import EnvironmentVariable, LaunchConfiguration

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))


def _truthy(text):
    value = text.strip().lower()
    if value in ("true", "1", "yes", "on"):
        return True
    if value in ("false", "0", "no", "off", ""):
        return False
    raise ValueError(f"autostart must be true or false, got {text!r}")


def _wormd(context):
    """The wormd process, with the arguments resolved (empty ones are left out, so that the
    config's values stand)."""

    def arg(name):
        return LaunchConfiguration(name).perform(context).strip()

    domain = arg("ros_domain_id")
    if not (domain.isdigit() and 0 <= int(domain) <= 232):
        raise ValueError(f"ros_domain_id must be 0 to 232, got {domain!r}")
    cmd = [arg("wormd"), "--config", arg("config")]
    if arg("speed"):
        cmd += ["--speed", arg("speed")]
    if arg("namespace"):
        cmd += ["--namespace", arg("namespace")]
    if arg("record_dir"):
        cmd += ["--record-dir", arg("record_dir")]
    if _truthy(arg("autostart")):
        cmd.append("--autostart")
    return [
        ExecuteProcess(
            cmd=cmd,
            name="wormd",
            output="screen",
            additional_env={"ROS_DOMAIN_ID": domain},
            # SIGINT first (vent and flush); give it time before SIGTERM and SIGKILL.
            sigterm_timeout="10",
            sigkill_timeout="5",
            on_exit=[Shutdown(reason="wormd exited")],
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
            OpaqueFunction(function=_wormd),
        ]
    )
