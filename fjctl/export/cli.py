"""``fjctl export-c``: the export from the command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..scenario.robots import robot_by_name

__all__ = ["CONTROLLERS", "add_command", "robot_by_name"]

#: The controllers ``--controller`` names, as (factory, estimator?).
CONTROLLERS = ("smc", "smc_rbf", "smc_rbf_ekf", "smc_do", "spc_ffc")


def _params(path: str | None) -> dict[str, Any]:
    """``--params FILE.toml``: a table per block, ``[smc] eps_s = [0.5, 0.5]``."""
    if path is None:
        return {}
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    with Path(path).open("rb") as handle:
        data = tomllib.load(handle)
    out = {}
    for block, table in data.items():
        if not isinstance(table, dict):
            raise ValueError(f"--params {path}: {block!r} must be a table of parameters "
                             "([block] key = value)")
        for key, value in table.items():
            out[f"{block}.{key}"] = value
    return out


def _run(args: argparse.Namespace) -> int:
    from ..baselines import smc_do_controller, spc_ffc_controller
    from ..ekf import ekf
    from ..smc import smc_controller
    from . import ExportError, export_c

    try:
        robot = robot_by_name(args.robot, "--robot")
        dt = float(args.dt)
        kind = args.controller
        if kind == "smc":
            controller = smc_controller(robot, dt=dt, rbf=False)
        elif kind in ("smc_rbf", "smc_rbf_ekf"):
            controller = smc_controller(robot, dt=dt)
        elif kind == "smc_do":
            controller = smc_do_controller(robot, dt=dt)
        else:
            controller = spc_ffc_controller(robot, dt=dt)
        estimator = ekf(robot, "new", "paper", dt=dt) if kind == "smc_rbf_ekf" else None
        plant = robot if args.plant else None
        export = export_c(controller, estimator=estimator, out=args.out, name=args.name,
                          precision=args.precision, plant=plant, params=_params(args.params))
    except (ExportError, ValueError, TypeError, OSError) as exc:
        print(f"fjctl export-c: {exc}", file=sys.stderr)
        return 2
    for path in export.files:
        print(f"wrote {path}")
    for key, value in export.figures.items():
        print(f"  {key}: {value}")
    return 0


def add_command(sub: Any) -> None:
    """Register ``fjctl export-c`` on the CLI's subparsers.

    Parameters
    ----------
    sub : argparse._SubParsersAction
    """
    parser = sub.add_parser(
        "export-c", help="export the digital controller (and EKF) as a standalone C99 library",
        epilog="Exit status: 0 when written; 2 for bad arguments or what cannot be exported.")
    parser.add_argument("--controller", choices=CONTROLLERS, default="smc_rbf_ekf")
    parser.add_argument("--robot", default="paper_two_link",
                        help="a built-in robot (fjctl.models) or module:function")
    parser.add_argument("--dt", type=float, default=1e-4, help="sampling period (s)")
    parser.add_argument("--out", required=True, help="directory to write")
    parser.add_argument("--name", default="fjctl_ctrl", help="prefix of the symbols and files")
    parser.add_argument("--precision", choices=("double", "single"), default="double")
    parser.add_argument("--params", help="TOML file: [block] key = value, over the defaults")
    parser.add_argument("--plant", action="store_true",
                        help="export the ZOH plant of the nominal robot beside it (for "
                        "example_main.c's loop in C)")
    parser.set_defaults(func=_run)
