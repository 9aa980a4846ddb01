"""What both Drake peer scripts share (``peer_drake_script.py``, ``peer_drake_swingup_script.py``).

The scripts run as plain ``python <script> < spec.json`` in the peers' environment, which has
no lienewton: they import this module as ``peer_drake_common`` from their own directory
(``sys.path[0]``). It imports only the standard library and numpy.
"""

import json
import re
import sys
from collections.abc import Callable
from importlib import metadata

import numpy as np


def versions() -> dict:
    """The peer's library versions, {distribution: version}."""
    out = {}
    for dist in ("drake", "numpy"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def interp(t_src, values, t):
    """Columns of ``values`` (T, k) at times ``t``, linear in time."""
    values = np.asarray(values, float)
    return np.column_stack([np.interp(t, t_src, values[:, j]) for j in range(values.shape[1])])


def ipopt_iterations(path: str) -> int | None:
    """IPOPT's iteration count from its output file, None if it cannot be read."""
    try:
        text = open(path).read()
    except OSError:
        return None
    found = re.findall(r"Number of Iterations\.+:\s*(\d+)", text)
    return int(found[-1]) if found else None


def run(check: Callable[[dict], dict], solve: Callable[[dict], dict]) -> None:
    """The scripts' main: the spec from stdin, the answer (with ``versions``) to stdout."""
    spec = json.load(sys.stdin)
    out = check(spec) if spec["mode"] == "check" else solve(spec)
    out["versions"] = versions()
    json.dump(out, sys.stdout)
