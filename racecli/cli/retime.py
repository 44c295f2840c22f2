"""`race retime CHUNK.json`: retime one chunk."""

from __future__ import annotations

from pathlib import Path

from rich.table import Table

from racecli.cli._common import (
    arg,
    command,
    json_opt,
    opt,
    overwrite_opt,
    print_json,
    print_table,
    provenance,
)

MAX_SAMPLES = 10_000_000
POSITION_TOLERANCE = 1e-3  # rad beyond a joint limit still accepted (rounding in logged states)


def check_joint_vectors(path, robot, c) -> None:
    """The chunk's positions lie within the robot's joint limits (a plan through them is unsafe)."""
    import numpy as np

    from racecli.errors import InputError

    if any(arr.shape[-1] != robot.nq for arr in (c.q0, c.qd0, c.waypoints)):
        return  # the retimer names the shapes it expected
    lo, hi = robot.limits.lower - POSITION_TOLERANCE, robot.limits.upper + POSITION_TOLERANCE
    for key, arr in (("q0", c.q0[None]), ("waypoints", c.waypoints)):
        bad = np.argwhere((arr < lo) | (arr > hi))
        if len(bad):
            k, j = bad[0]
            raise InputError(f"{path}: {key} row {k} puts {robot.joint_names[j]} at {arr[k, j]:.6g} rad, outside its "
                             f"limits [{robot.limits.lower[j]:.4g}, {robot.limits.upper[j]:.4g}]")


def _retime(chunk: Path, *, out=None, overwrite=False, json_out=False, **settings):
    """Time-optimal retiming of one action chunk (TOPP-RA, velocity/acceleration/torque limits)."""
    import numpy as np

    from racecli.config import from_cli
    from racecli.core import RetimeSettings, retime_chunk, verify_trajectory
    from racecli.errors import InputError
    from racecli.io.atomic import check_output
    from racecli.io.chunk_json import read_chunk_json
    from racecli.io.npz import write_trajectory_npz
    from racecli.robots.config import RetimeConfig

    cfg = from_cli(RetimeConfig, settings)
    gridpoints, solver, hz, margin = cfg.gridpoints, cfg.solver, cfg.hz, cfg.margin
    if out is not None:
        check_output(out, overwrite, (chunk,))
    c = read_chunk_json(chunk)
    rb = cfg.robot_at(margin)
    check_joint_vectors(chunk, rb, c)
    res = retime_chunk(rb, c.waypoints, c.q0, c.qd0, c.dt, RetimeSettings(solver, gridpoints))
    rep = verify_trajectory(rb, res)
    summary = {**res.summary(), "max_limit_ratio": rep.max_ratio}
    prov = provenance({"chunk": str(chunk)}, {"robot": rb.name, "margin": margin, "gridpoints": res.gridpoints})
    if out is not None:
        n = max(2, int(np.floor(res.duration * hz)) + 1)
        if n > MAX_SAMPLES:
            raise InputError(f"--out at --hz {hz:g} would hold {n} samples of a {res.duration:.3g} s plan; "
                             f"at most {MAX_SAMPLES} (lower --hz)")
        t = np.linspace(0.0, res.duration, n)
        q, qd, qdd = res.sample(t)
        write_trajectory_npz(out, t, q, qd, qdd, {**prov, "result": summary}, overwrite)
    if json_out:
        print_json({**summary, **prov})
        return
    table = Table(title=f"retime {chunk.name} on {rb.name}")
    table.add_column("field")
    table.add_column("value", justify="right")
    table.add_row("status", f"[green]{res.status}[/]" if res.ok else f"[yellow]{res.status}[/]")
    table.add_row("duration (s)", f"{res.duration:.4f}")
    table.add_row("nominal (s)", f"{res.nominal_duration:.4f}")
    table.add_row("speedup", f"{res.speedup:.3f}x")
    table.add_row("K0", f"[{res.k0[0]:.4g}, {res.k0[1]:.4g}]")
    table.add_row("max limit ratio", f"{rep.max_ratio:.4f} ({rep.worst})")
    if res.reason:
        table.add_row("reason", res.reason)
    if out is not None:
        table.add_row("trajectory", str(out))
    print_table(table)


def _retime_command():
    from racecli.config import cli_parameters
    from racecli.robots.config import RetimeConfig

    return command(_retime, arg("chunk", Path, "CHUNK.json: {q0, qd0, dt, waypoints}."), cli_parameters(RetimeConfig),
                   json_opt(), opt("out", Path | None, None, "--out", help="Write the sampled plan to TRAJ.npz (arrays t, q, qd, qdd)."),
                   overwrite_opt())


retime = _retime_command()
