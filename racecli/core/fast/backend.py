"""The fast backend's profile solver and dense evaluation (same problem as the toppra backend)."""

from __future__ import annotations

import weakref

import numpy as np

from racecli.core.fast.spline_maps import spline_maps
from racecli.core.fast.topp import backward, forward

# per Robot object, for as long as it lives (nothing is attached to the robot itself)
_CHAINS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_LIMITS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_NOT_A_CHAIN = object()


def chain_for(robot):
    """The robot's compiled RNEA (built and validated once per Robot), or None."""
    chain = _CHAINS.get(robot, _NOT_A_CHAIN)
    if chain is _NOT_A_CHAIN:
        from racecli.core.fast.rnea import compile_rnea

        chain = _CHAINS[robot] = compile_rnea(robot.model)
    return chain


def y_matrix(path) -> np.ndarray:
    return path.stacked


def fast_problem(robot, chain, path, G: int, scale=(1.0, 1.0, 1.0)):
    """(grid, problem): the stage lines the compiled passes work on (for tests and diagnostics)."""
    from racecli.core.fast.topp import _alloc, _build

    maps = spline_maps(path.n_waypoints, path.dt, G)
    bufs = _alloc(G, path.q0.shape[0])
    _build(maps.ET, y_matrix(path), chain.args, *_limits(robot, scale), _deltas(maps), bufs)  # type: ignore[call-arg]
    Lns, cnt, box = bufs[2], bufs[3], bufs[4]
    return maps.grid, (Lns[0], Lns[1], Lns[2], cnt, box, _deltas(maps))


def fast_controllable_sets(problem, terminal=(0.0, 1.0)) -> np.ndarray:
    CL, CU, S, cnt, box, deltas = problem
    K = np.empty((len(cnt), 2))
    backward(CL, CU, S, cnt, box, deltas, float(terminal[0]), float(terminal[1]), K)
    return K


def fast_forward(problem, K, x0: float) -> np.ndarray:
    CL, CU, S, cnt, box, deltas = problem
    xs = np.empty(len(cnt))
    forward(CL, CU, S, cnt, box, deltas, K, float(x0), xs)
    return xs


def fast_torque_coefficients(chain, path, s) -> np.ndarray:
    """(A, B, C) (3, n, K) at path positions ``s`` (K,): M q', M q'' + q'^T C q', g(q)."""
    A, B, C = chain.coefficients(path(s, 0), path(s, 1), path(s, 2))
    return np.ascontiguousarray(np.stack([A.T, B.T, C.T]))


def fast_certify(robot, chain, path, G: int, x0: float, terminal, method, slow_entry: bool = False):
    """The certification loop in one compiled call (see fast.certify.certify; ``method`` a
    core.certification.CertifyMethod): (status, solves, cuts, grid, K, (sd, t, u), ratios,
    nominal ratios, entry (4,): the x0 entered at, K0 and rows at the refusal, NaN where none)."""
    from racecli.core.fast.certify import certify, path_coefficients

    maps = spline_maps(path.n_waypoints, path.dt, G)
    coef = np.empty((4, path.n_waypoints, robot.nq))
    path_coefficients(maps.coef, y_matrix(path), coef)
    vlim, alim, tlim = _limits(robot, (1.0, 1.0, 1.0))
    m = method
    entry = np.empty(4)
    status, solves, cuts, grid, K, _, sd, t, u, ratios, nominal = certify(
        coef, float(path.dt), maps.grid, m.torque_points, chain.args, vlim, alim, tlim, float(terminal[0]),
        float(terminal[1]), float(x0), m.max_solves, m.tolerance, m.cut_above, m.slack, m.screen, m.refine_above,
        m.max_points(G), m.room, True, bool(slow_entry), entry)
    return status, solves, cuts, grid, K, (sd, t, u), ratios, nominal, entry


def fast_certify_batch(robot, chain, Ys: np.ndarray, dt: float, x0: float, method, settings):
    """Certified duration (inf unless certified), status and K0 of N candidates Ys (N, L+2, n)
    on the grid and into the terminal set of ``settings`` (a RetimeSettings); with
    ``settings.threads`` > 1 the candidates are split into that many contiguous groups, certified
    at once on a thread pool (the compiled loop holds no GIL)."""
    from racecli.core.fast.certify import certify_batch

    G, terminal, threads = settings.grid_size(Ys.shape[1] - 2), settings.terminal, settings.threads
    maps = spline_maps(Ys.shape[1] - 2, dt, G)
    N = Ys.shape[0]
    Ys = np.ascontiguousarray(Ys, dtype=float)
    status, duration, k0 = np.empty(N, dtype=np.int64), np.empty(N), np.empty((N, 2))
    vlim, alim, tlim = _limits(robot, (1.0, 1.0, 1.0))
    m = method

    def run(a: int, b: int) -> None:
        certify_batch(maps.coef, Ys[a:b], float(dt), maps.grid, m.torque_points, chain.args, vlim, alim, tlim,
                      float(terminal[0]), float(terminal[1]), float(x0), m.max_solves, m.tolerance, m.cut_above, m.slack,
                      m.screen, m.refine_above, m.max_points(G), m.room, status[a:b], duration[a:b], k0[a:b])

    groups = min(int(threads), N)
    if groups <= 1:
        run(0, N)
    else:
        cuts = np.linspace(0, N, groups + 1).round().astype(int)
        for f in [_pool(groups).submit(run, int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:])]:
            f.result()
    return status, duration, k0


_POOLS: dict = {}


def _pool(n: int):
    """A thread pool of ``n`` threads, made at its first use (importing race starts no thread)."""
    pool = _POOLS.get(n)
    if pool is None:
        from concurrent.futures import ThreadPoolExecutor

        pool = _POOLS[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="race-best-of-n")
    return pool


def fast_profile(robot, chain, path, G: int, scale, x0: float, terminal):
    """(status, K, xs, (sd, t, u)) from one compiled call (see topp.solve_profile for the status codes)."""
    from racecli.core.fast.topp import solve_profile

    maps = spline_maps(path.n_waypoints, path.dt, G)
    deltas = _deltas(maps)
    K = np.empty((G, 2))
    xs, sd, t, u = np.empty(G), np.empty(G), np.empty(G), np.empty(G - 1)
    vlim, alim, tlim = _limits(robot, scale)
    status = solve_profile(maps.ET, y_matrix(path), chain.args, vlim, alim, tlim, deltas,
                           float(terminal[0]), float(terminal[1]), float(x0), maps.grid, K, xs, sd, t, u)
    return status, K, xs, (sd, t, u)


def fast_batch(robot, chain, Ys: np.ndarray, dt: float, G: int, x0: float, with_forward: bool = True,
               terminal=(0.0, 1.0)):
    """K0 (N, 2), status (N,) and time-optimal duration (N,) of N candidates Ys (N, L+2, n) that
    share (L, dt, G), in one compiled call, into the terminal set sdot_N^2 in ``terminal``."""
    from racecli.core.fast.topp import solve_batch

    maps = spline_maps(Ys.shape[1] - 2, dt, G)
    N = Ys.shape[0]
    k0, status, duration = np.empty((N, 2)), np.empty(N, dtype=np.int64), np.empty(N)
    vlim, alim, tlim = _limits(robot, (1.0, 1.0, 1.0))
    solve_batch(maps.ET, np.ascontiguousarray(Ys, dtype=float), chain.args, vlim, alim, tlim,
                _deltas(maps), float(terminal[0]), float(terminal[1]), float(x0), maps.grid, k0, status, duration,
                bool(with_forward))
    return k0, status, duration


def _limits(robot, scale):
    """The robot's (velocity, acceleration, effort) limits times ``scale``, as contiguous arrays."""
    per_robot = _LIMITS.setdefault(robot, {})
    key = tuple(float(f) for f in scale)
    lims = per_robot.get(key)
    if lims is None:
        if len(per_robot) > 64:  # the certification loop's tightened scales: a bounded few
            per_robot.clear()
        lims = per_robot[key] = tuple(np.ascontiguousarray(x * f, dtype=float) for x, f in
                                      zip((robot.velocity_limit, robot.acceleration_limit, robot.effort_limit), key))
    return lims


_DELTAS: dict = {}


def _deltas(maps):
    key = (maps.L, maps.dt, maps.G)
    d = _DELTAS.get(key)
    if d is None:
        d = _DELTAS[key] = np.diff(maps.grid)
    return d
