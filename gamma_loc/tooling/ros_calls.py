"""Service calls from a CLI session: wait for the server, call, wait for the answer.

Used by ``gamma-loc param`` (the nodes' parameter services) and ``gamma-loc service call``
(our ``std_srvs/Trigger`` services). A missing server is reported with the close names that
are on the graph, not as a silent wait.
"""

from __future__ import annotations

import difflib
from typing import Any

from gamma_loc.errors import CliError
from gamma_loc.tooling.ros_context import RosSession


def close_names(name: str, known: list[str]) -> str:
    others = sorted(set(known) - {name})  # our own client makes the asked-for name visible
    close = difflib.get_close_matches(name, others, n=3, cutoff=0.5)
    return f" (did you mean {', '.join(close)}?)" if close else ""


def node_names(session: RosSession) -> list[str]:
    return [
        f"{ns.rstrip('/')}/{n}" for n, ns in session.node.get_node_names_and_namespaces()
    ]


def service_names(session: RosSession) -> dict[str, list[str]]:
    return {n: list(t) for n, t in session.node.get_service_names_and_types()}


def call(
    session: RosSession, srv_type: Any, name: str, request: Any, timeout: float, what: str
) -> Any:
    """The response, or CliError(code 1) naming ``what`` and the close names on the graph."""
    client = session.node.create_client(srv_type, name)
    try:
        if not session.spin_until(client.service_is_ready, timeout, step=0.1):
            if session.stop.is_set():
                raise CliError("interrupted", code=130)
            known = list(service_names(session)) if what == "service" else node_names(session)
            target = name if what == "service" else name.rsplit("/", 1)[0]
            hint = close_names(target, known)
            raise CliError(f"{target}: no such {what} on the graph after {timeout:g} s{hint}", 1)
        future = client.call_async(request)
        if not session.spin_until(future.done, timeout, step=0.05):
            raise CliError(f"{name}: no answer within {timeout:g} s", code=1)
        return future.result()
    finally:
        session.node.destroy_client(client)
