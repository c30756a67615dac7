"""Real HTTP requests to a service's health endpoint, and its port from the service's log."""

from __future__ import annotations

import re
import urllib.error
import urllib.request


def get(port: int, path: str, method: str = "GET") -> tuple[int, str, str]:
    """Status, content type and body of one request to ``127.0.0.1:port``."""
    request = urllib.request.Request(f"http://127.0.0.1:{port}{path}", method=method)
    try:
        with urllib.request.urlopen(request, timeout=10) as reply:
            return reply.status, reply.headers["Content-Type"], reply.read().decode()
    except urllib.error.HTTPError as err:
        return err.code, err.headers["Content-Type"], err.read().decode()


def served_port(output: str) -> int:
    """The port of the ``metrics_serving port=N`` event in a service's log."""
    found = re.findall(r"metrics_serving port=(\d+)", output)
    if not found:
        raise AssertionError(f"no metrics_serving event in:\n{output}")
    return int(found[0])
