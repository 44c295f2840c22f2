"""The fast backend's profile solver and dense evaluation (same problem as the toppra backend)."""

from __future__ import annotations

import numpy as np

from racecli.core.fast.spline_maps import spline_maps
from racecli.core.fast.topp import backward, forward, stage_rows, velocity_xmax


def chain_for(robot):
    """The robot's compiled RNEA (built and validated once per Robot), or None."""
    chain = getattr(robot, "_fast_chain", "unset")
    if chain == "unset":
        from racecli.core.fast.rnea import compile_rnea

        chain = compile_rnea(robot.model)
        robot._fast_chain = chain
    return chain


def y_matrix(path) -> np.ndarray:
    return np.vstack([path.q0[None, :], path.waypoints, path.qd0[None, :]])


def fast_problem(robot, chain, path, G: int, scale=(1.0, 1.0, 1.0)):
    maps = spline_maps(path.n_waypoints, path.dt, G)
    Y = y_matrix(path)
    dqs = maps.E1 @ Y
    ddqs = maps.E2 @ Y
    A, B, C = chain.coefficients(maps.E0 @ Y, dqs, ddqs)
    deltas = np.diff(maps.grid)
    Ra, Rb, Rlo, Rhi = stage_rows(dqs, ddqs, A, B, C, robot.acceleration_limit * scale[1], robot.effort_limit * scale[2], deltas)
    xmax = velocity_xmax(dqs, robot.velocity_limit * scale[0])
    return maps.grid, (Ra, Rb, Rlo, Rhi, xmax, deltas)


def fast_controllable_sets(problem, terminal=(0.0, 1.0)) -> np.ndarray:
    Ra, Rb, Rlo, Rhi, xmax, deltas = problem
    K = np.empty((len(xmax), 2))
    backward(Ra, Rb, Rlo, Rhi, xmax, deltas, float(terminal[0]), float(terminal[1]), K)
    return K


def fast_forward(problem, K, x0: float) -> np.ndarray:
    Ra, Rb, Rlo, Rhi, xmax, deltas = problem
    xs = np.empty(len(xmax))
    forward(Ra, Rb, Rlo, Rhi, xmax, deltas, K, float(x0), xs)
    return xs


def fast_dense_ratios(robot, chain, path, grid, sd, samples_per_segment: int):
    from racecli.core.fast.topp import dense_ratios

    maps = spline_maps(path.n_waypoints, path.dt, len(grid))
    coef = np.ascontiguousarray(np.einsum("clk,kn->cln", maps.coef, y_matrix(path)))
    return dense_ratios(chain.args, coef, path.dt, np.asarray(grid, float), np.asarray(sd, float), samples_per_segment,
                        robot.velocity_limit, robot.acceleration_limit, robot.effort_limit)


def fast_profile(robot, chain, path, G: int, scale, x0: float, terminal):
    """(status, K, xs) from one compiled call (see topp.solve_profile for the status codes)."""
    from racecli.core.fast.topp import solve_profile

    maps = spline_maps(path.n_waypoints, path.dt, G)
    deltas = _deltas(maps)
    K = np.empty((G, 2))
    xs = np.empty(G)
    status = solve_profile(maps.E0, maps.E1, maps.E2, y_matrix(path), chain.args, robot.velocity_limit * scale[0],
                           robot.acceleration_limit * scale[1], robot.effort_limit * scale[2], deltas,
                           float(terminal[0]), float(terminal[1]), float(x0), K, xs)
    return status, K, xs


_DELTAS: dict = {}


def _deltas(maps):
    key = (maps.L, maps.dt, maps.G)
    d = _DELTAS.get(key)
    if d is None:
        d = _DELTAS[key] = np.diff(maps.grid)
    return d
