"""The plan types of per-chunk retiming: the time law, the limit ratios of a dense check, the
plan returned for a chunk, and the error a solver raises when it has no profile."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from racecli.core.path import ChunkPath

STATUS_OK = "ok"
STATUS_FALLBACK = "fallback"


@dataclass(frozen=True)
class Timing:
    """A piecewise constant-``sddot`` time law ``s(t)`` on gridpoints ``s`` with path velocities ``sd``."""

    s: np.ndarray  # (N+1,)
    sd: np.ndarray  # (N+1,)
    t: np.ndarray = field(init=False)
    u: np.ndarray = field(init=False)

    def __post_init__(self):
        ds = np.diff(self.s)
        denom = self.sd[:-1] + self.sd[1:]
        with np.errstate(divide="ignore", invalid="ignore"):
            dts = np.where(denom > 0, 2.0 * ds / denom, np.inf)
            u = np.where(ds > 0, (self.sd[1:] ** 2 - self.sd[:-1] ** 2) / (2.0 * ds), 0.0)
        object.__setattr__(self, "t", np.concatenate([[0.0], np.cumsum(dts)]))
        object.__setattr__(self, "u", u)

    @classmethod
    def _solved(cls, s, sd, t, u) -> Timing:
        """From arrays the compiled solver already computed (the same formulas as __post_init__)."""
        obj = object.__new__(cls)
        for name, value in (("s", s), ("sd", sd), ("t", t), ("u", u)):
            object.__setattr__(obj, name, value)
        return obj

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, sdot, sddot) at times ``t`` (clipped to [0, duration])."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.u) - 1)
        tau = t - self.t[i]
        u = self.u[i]
        s = self.s[i] + self.sd[i] * tau + 0.5 * u * tau * tau
        sd = self.sd[i] + u * tau
        return np.minimum(s, self.s[-1]), np.maximum(sd, 0.0), u

    def time_at(self, s) -> float:
        """The time at which the law reaches path position ``s`` (clipped to [s_0, s_N]): the
        inverse of ``evaluate`` within the segment holding ``s``."""
        s = float(np.clip(s, self.s[0], self.s[-1]))
        i = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.u) - 1))
        ds, v, u = s - self.s[i], self.sd[i], self.u[i]
        if ds <= 0.0:
            return float(self.t[i])
        if abs(u) < 1e-12:
            tau = ds / v if v > 0 else np.inf
        else:  # s_i + v tau + u tau^2 / 2 = s, the root on the segment (stable form)
            tau = 2.0 * ds / (v + np.sqrt(max(v * v + 2.0 * u * ds, 0.0)))
        return float(min(self.t[i] + tau, self.t[i + 1]))


@dataclass(frozen=True)
class LimitRatios:
    velocity: float
    acceleration: float
    torque: float

    @property
    def max(self) -> float:
        return max(self.velocity, self.acceleration, self.torque)

    def as_array(self) -> np.ndarray:
        return np.array([self.velocity, self.acceleration, self.torque])


@dataclass(frozen=True)
class RetimeResult:
    """A plan for one chunk. ``sample(t)`` gives joint position, velocity, acceleration at time t
    (seconds since the plan's start; clipped to [0, duration])."""

    status: str  # "ok" | "fallback"
    reason: str
    duration: float
    nominal_duration: float
    k0: tuple[float, float]  # initial controllable set (squared path velocity); NaN when unknown
    path: ChunkPath
    timing: Timing
    ratios: LimitRatios  # dense check of this plan against the margin-scaled limits
    rows_added: int  # constraint rows added between gridpoints to certify the plan (core.certification)
    gridpoints: int  # points of the time law (for the nominal timing: the chunk's knots)
    fallback_kind: str = ""  # a fallback's kind, one of core.retime.FALLBACK_KINDS; "" for an "ok" plan

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def speedup(self) -> float:
        return self.nominal_duration / self.duration if self.duration > 0 else float("inf")

    @property
    def times(self) -> np.ndarray:
        """Times of the plan's gridpoints (for a fallback: the chunk's knots)."""
        return self.timing.t

    @property
    def k0_size(self) -> float:
        lo, hi = self.k0
        return float(hi - lo) if np.isfinite(lo) and np.isfinite(hi) else 0.0

    def sample(self, t):
        s, sd, u = self.timing.evaluate(t)
        p1 = self.path(s, 1)
        q = self.path(s, 0)
        sd_ = np.asarray(sd)[..., None]
        qd = p1 * sd_
        qdd = self.path(s, 2) * sd_**2 + p1 * np.asarray(u)[..., None]
        return q, qd, qdd

    def summary(self) -> dict:
        return {
            "status": self.status,
            "duration": self.duration,
            "nominal_duration": self.nominal_duration,
            "speedup": self.speedup,
            "k0": [float(self.k0[0]), float(self.k0[1])],
            "reason": self.reason,
        }


class ProfileError(Exception):
    """Internal: no profile for this problem (turned into a fallback by retime_chunk)."""

    def __init__(self, message: str, k0=(np.nan, np.nan)):
        super().__init__(message)
        self.k0 = (float(k0[0]), float(k0[1]))
