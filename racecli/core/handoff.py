"""Chunk hand-off under asynchronous inference: which waypoints of a new chunk are already stale.

While a chunk is inferred the robot keeps moving, so when it becomes ready its first waypoints lie
behind the arm (paper App. E.2: "discard the portion already executed during inference").
"""

from __future__ import annotations

import numpy as np

from racecli.errors import UnknownNameError

DISCARD_MODES = ("elapsed", "nearest", "none")


def discard_count(waypoints, q, t_obs: float, t_takeover: float, dt: float, mode: str = "elapsed") -> int:
    """Number of leading waypoints to drop (always leaves at least one).

    - ``elapsed``: floor((t_takeover - t_obs) / dt), the paper's rule at the nominal rate;
    - ``nearest``: up to and including the waypoint nearest the measured position ``q`` (for an
      arm that runs faster than the nominal rate);
    - ``none``: keep every waypoint.
    """
    w = np.asarray(waypoints, dtype=float)
    L = w.shape[0]
    if mode == "none":
        n = 0
    elif mode == "elapsed":
        n = int(np.floor(max(0.0, t_takeover - t_obs) / dt + 1e-9))
    elif mode == "nearest":
        n = int(np.argmin(np.linalg.norm(w - np.asarray(q, dtype=float)[None, :], axis=1))) + 1
    else:
        raise UnknownNameError("discard mode", mode, DISCARD_MODES)
    return int(min(max(n, 0), L - 1))
