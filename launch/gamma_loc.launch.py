"""The gamma_loc node graph for apt / colcon installs (``gamma-loc up`` is the pip-side twin).

    ros2 launch gamma_loc gamma_loc.launch.py                                # Polaris on TCP
    ros2 launch gamma_loc gamma_loc.launch.py host:=192.168.1.20
    ros2 launch gamma_loc gamma_loc.launch.py transport:=udp udp_port:=11503
    ros2 launch gamma_loc gamma_loc.launch.py transport:=serial serial_device:=/dev/ttyUSB0
    ros2 launch gamma_loc gamma_loc.launch.py transport:=file file:=/data/run.plm.gz
    ros2 launch gamma_loc gamma_loc.launch.py sim:=true scenario:=/path/to/scenario.yaml rviz:=true

Parameters come from the same files as ``gamma-loc up``: ``share/gamma_loc/config/<node>.yaml``,
then (``sim:=true``) the values the scenario implies (bounds, robot start, camera mount,
isotopes; ``gamma_loc.tooling.node_graph.scenario_parameters``), then ``params_file``, then the
transport arguments. With ``sim:=true`` the simulated camera (``gamma-loc sim-camera``, which
follows /odom) serves ``port``/``control_port`` on 127.0.0.1 and ``sim_robot`` drives.
"""

import os
import tempfile
from pathlib import Path

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = "gamma_loc"

# (name, default, description). Defaults are strings, as launch arguments are.
ARGUMENTS = [
    ("transport", "tcp", "camera stream: tcp | udp | serial | file (ignored with sim:=true)"),
    ("host", "127.0.0.1", "Polaris address (tcp)"),
    ("port", "11503", "Polaris data port (tcp; the simulated camera's with sim:=true)"),
    ("control_port", "11502", "Polaris control port (tcp); 0 = do not use it"),
    ("udp_bind", "127.0.0.1", "address to receive list-mode datagrams on (udp)"),
    ("udp_port", "11503", "port to receive list-mode datagrams on (udp)"),
    ("serial_device", "/dev/ttyUSB0", "serial device (serial)"),
    ("file", "", "recording to replay, .plm or .plm.gz (file)"),
    ("sim", "false", "simulated camera (gamma-loc sim-camera) and sim_robot"),
    ("scenario", "", "scenario YAML for sim:=true (default: config/scenarios/cs137_room.yaml)"),
    ("seed", "0", "Monte Carlo seed for sim:=true"),
    ("params_file", "", "extra ROS 2 params file, applied after the shipped ones"),
    ("use_sim_time", "false", "all nodes on /clock (e.g. while ros2 bag play --clock)"),
    ("planner", "true", "start fim_planner (active localization)"),
    ("rviz", "false", "start rviz2 with config/gamma_loc.rviz"),
]

CORE_NODES = ("camera_driver", "mlem_imager", "radiation_mapper", "fim_planner")
SIM_NODES = ("sim_robot",)
DEFAULT_SCENARIO = "cs137_room.yaml"
TRUE = ("true", "1", "yes", "on")


def _arg(context, name):
    return context.launch_configurations[name]


def _flag(context, name):
    return _arg(context, name).strip().lower() in TRUE


def _check_params_file(path):
    """A typo (unknown node or parameter, wrong type, out of range) stops the launch with one
    line naming file, key and the closest valid name, as ``gamma-loc up --params`` does."""
    from gamma_loc.errors import InputError
    from gamma_loc.tooling.params_check import check_params_file

    try:
        check_params_file(Path(path))
    except InputError as err:
        raise RuntimeError(str(err)) from None


def _transport_parameters(context):
    """camera_driver parameters that the transport arguments decide."""
    transport = _arg(context, "transport")
    params = {"transport": transport}
    if transport == "tcp":
        params.update(
            host=_arg(context, "host"),
            port=int(_arg(context, "port")),
            control_port=int(_arg(context, "control_port")),
        )
    elif transport == "udp":
        params.update(udp_bind=_arg(context, "udp_bind"), udp_port=int(_arg(context, "udp_port")))
    elif transport == "serial":
        params.update(serial_device=_arg(context, "serial_device"))
    elif transport == "file":
        params.update(file=_arg(context, "file"))
    else:
        raise RuntimeError(f"transport:={transport}: expected tcp, udp, serial or file")
    return params


def _graph(context):
    from gamma_loc.tooling import node_graph

    share = get_package_share_directory(PACKAGE)
    config = os.path.join(share, "config")
    sim = _flag(context, "sim")
    nodes = list(CORE_NODES) + (list(SIM_NODES) if sim else [])
    if not _flag(context, "planner"):
        nodes.remove("fim_planner")
    overrides = {n: {"use_sim_time": _flag(context, "use_sim_time")} for n in nodes}
    actions = []
    scenario_file = None
    if sim:
        scenario = _arg(context, "scenario") or os.path.join(config, "scenarios", DEFAULT_SCENARIO)
        from gamma_loc.sim.scenario import load_scenario

        derived = node_graph.scenario_parameters(load_scenario(scenario))
        workdir = tempfile.mkdtemp(prefix="gamma_loc_launch_")
        scenario_file = node_graph.write_params_file(
            Path(workdir) / "scenario_params.yaml", derived
        )
        overrides["camera_driver"].update(
            transport="tcp",
            host="127.0.0.1",
            port=int(_arg(context, "port")),
            control_port=int(_arg(context, "control_port")),
        )
        gamma_loc = os.path.join(get_package_prefix(PACKAGE), "lib", PACKAGE, "gamma-loc")
        actions.append(
            ExecuteProcess(
                cmd=[
                    gamma_loc,
                    "sim-camera",
                    "--scenario",
                    scenario,
                    "--tcp",
                    _arg(context, "port"),
                    "--control-port",
                    _arg(context, "control_port"),
                    "--seed",
                    _arg(context, "seed"),
                ],
                name="sim_camera",
                output="screen",
            )
        )
    else:
        overrides["camera_driver"].update(_transport_parameters(context))
    extra = _arg(context, "params_file")
    if extra:
        _check_params_file(extra)
    for node in nodes:
        parameters = []
        shipped = os.path.join(config, f"{node}.yaml")
        if os.path.isfile(shipped):
            parameters.append(shipped)
        if scenario_file is not None:
            parameters.append(str(scenario_file))
        if extra:
            parameters.append(extra)
        parameters.append(overrides[node])
        actions.append(
            Node(
                package=PACKAGE,
                executable=node,
                name=node,
                parameters=parameters,
                output="screen",
                emulate_tty=True,
            )
        )
    if _flag(context, "rviz"):
        actions.append(
            Node(
                package="rviz2",
                executable="rviz2",
                name="rviz2",
                arguments=["-d", os.path.join(config, "gamma_loc.rviz")],
                output="screen",
            )
        )
    return actions


def generate_launch_description():
    declared = [
        DeclareLaunchArgument(name, default_value=default, description=description)
        for name, default, description in ARGUMENTS
    ]
    return LaunchDescription([*declared, OpaqueFunction(function=_graph)])
