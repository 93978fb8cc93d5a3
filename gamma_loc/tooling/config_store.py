"""Store what a replay needs in the bag being recorded: ``/gamma_loc/config``.

``gamma-loc record`` and ``gamma-loc demo`` both call :func:`store_config` as their recording
ends: it asks the gamma_loc nodes still running for the parameters in
``msg_adapters.bag_config.SOURCES`` (camera mount, bounds, voxel size, isotopes, map frame) and
writes one message with ``msg_adapters.bag_config.config_message`` (the one encoder).
"""

from __future__ import annotations

import time
from typing import Any


def node_parameters(session, node_name: str, names: list[str], timeout: float = 3.0) -> dict:
    """``names`` of a running node through its parameter service ({} if it does not answer)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    client = session.node.create_client(GetParameters, f"/{node_name}/get_parameters")
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            return {}
        future = client.call_async(GetParameters.Request(names=names))
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            session.executor.spin_once(timeout_sec=0.05)  # also after Ctrl-C: stop is set
        if not future.done() or future.result() is None:
            return {}
        values = [parameter_value_to_python(v) for v in future.result().values]
        return {n: v for n, v in zip(names, values, strict=False) if v is not None}
    finally:
        session.node.destroy_client(client)


def live_config(session) -> tuple[dict[str, Any], dict[str, str]]:
    """(values, origin) of the bag config from the nodes on the graph now (only those there
    are asked: no waiting for absent ones)."""
    from msg_adapters.bag_config import SOURCES

    by_node: dict[str, list[str]] = {}
    for pairs in SOURCES.values():
        for node, param in pairs:
            by_node.setdefault(node, []).append(param)
    running = set(session.node.get_node_names())
    answers = {
        node: node_parameters(session, node, names) if node in running else {}
        for node, names in by_node.items()
    }
    values, origin = {}, {}
    for key, pairs in SOURCES.items():
        for node, param in pairs:
            v = answers[node].get(param)
            if v is not None and v != []:
                values[key] = list(v) if isinstance(v, list | tuple) else v
                origin[key] = f"/{node} {param}"
                break
    return values, origin


def store_config(session, recorder) -> list[str]:
    """Write ``/gamma_loc/config`` from the live nodes into ``recorder``'s bag (at its clock);
    returns the keys stored (none written if no node answered)."""
    from msg_adapters.bag import serialize
    from msg_adapters.bag_config import CONFIG_TOPIC, CONFIG_TYPE, config_message

    values, origin = live_config(session)
    if values:
        raw = serialize(config_message(values, origin))
        recorder.writer.write_raw(CONFIG_TOPIC, recorder.clock(), raw, CONFIG_TYPE)
    return sorted(values)
