"""Command-line interface: ``fjctl derive``, ``simulate``, ``reproduce``, ``study`` and others."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

__all__ = ["main"]


def _cmd_derive_urdf(args: argparse.Namespace) -> int:
    """``fjctl derive --urdf FILE``: derive (or --check) a URDF arm's cached code."""
    from ._specs import inputs_hash
    from .derive import read_header_hash
    from .urdf import URDFError, derived_path, from_urdf, read_chain

    locked = {}
    for item in args.locked or []:
        name, sep, value = item.partition("=")
        try:
            locked[name] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name:
            print(f"--locked takes JOINT=VALUE, got {item!r}", file=sys.stderr)
            return 2
    joints = args.joints.split(",") if args.joints else None
    try:
        chain = read_chain(args.urdf, joints=joints, locked=locked, name=args.name)
    except (URDFError, TypeError) as exc:
        print(f"fjctl derive: {exc}", file=sys.stderr)
        return 2
    path = derived_path(chain)
    digest = inputs_hash(chain.spec())
    c_path = path.with_suffix(".c")
    if args.check:
        fresh = path.exists() and read_header_hash(path) == digest and c_path.exists() \
            and read_header_hash(c_path) == digest
        print(("ok    " if fresh else "STALE ") + f"{chain.name}: {path}")
        return 0 if fresh else 1
    for old in (path, c_path):
        old.unlink(missing_ok=True)
    start = time.perf_counter()
    from_urdf(args.urdf, stiffness=1.0, motor_inertia=1.0, joints=joints, locked=locked,
              name=args.name)
    print(f"{chain.name}: wrote {path} and {c_path.name} in "
          f"{time.perf_counter() - start:.2f} s")
    return 0


def _cmd_derive(args: argparse.Namespace) -> int:
    from .derive import BUILTIN_MODELS, check_builtin, regenerate_builtin

    if args.urdf is not None:
        if args.models:
            print("give either built-in models or --urdf, not both", file=sys.stderr)
            return 2
        return _cmd_derive_urdf(args)

    names = args.models or list(BUILTIN_MODELS)
    unknown = [m for m in names if m not in BUILTIN_MODELS]
    if unknown:
        print(f"unknown model(s) {unknown}; built-in models: {', '.join(BUILTIN_MODELS)}",
              file=sys.stderr)
        return 2
    if args.check:
        status = 0
        for name in names:
            fresh, message = check_builtin(name)
            print(("ok    " if fresh else "STALE ") + message)
            status |= 0 if fresh else 1
        if status:
            print("regenerate with: fjctl derive", file=sys.stderr)
        return status
    for name in names:
        start = time.perf_counter()
        path = regenerate_builtin(name)
        print(f"{name}: wrote {path} and {path.with_suffix('.c').name} in "
              f"{time.perf_counter() - start:.2f} s")
    return 0


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fjctl",
        description="Flexible-joint robot control: derivations, simulations, and the "
        "reproduction of the paper's Section 7.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    derive = sub.add_parser(
        "derive", help="regenerate (or --check) the generated arm modules and their C twins",
        epilog="Exit status: 0 when done (with --check: every module is fresh); 1 with "
        "--check when a module is stale or missing; 2 for an unknown model or bad "
        "arguments.")
    derive.add_argument("models", nargs="*", help="built-in models (default: all)")
    derive.add_argument("--check", action="store_true",
                        help="only check that the committed modules are fresh (exit 1 if stale)")
    derive.add_argument("--urdf", help="a URDF arm: derive its code into the cache (with "
                        "--check: check the cached code is fresh)")
    derive.add_argument("--joints", help="with --urdf: the actuated joints, comma-separated")
    derive.add_argument("--locked", action="append", metavar="JOINT=VALUE",
                        help="with --urdf: lock a joint at a position (repeatable)")
    derive.add_argument("--name", help="with --urdf: the model's name")
    derive.set_defaults(func=_cmd_derive)

    try:
        from .experiments.cli import add_commands
    except ImportError:  # pragma: no cover - experiments are part of the package
        pass
    else:
        add_commands(sub)
    from .experiments.chattering_map import add_command as add_chattering_map

    add_chattering_map(sub)
    from .studies.cli import add_command as add_study

    add_study(sub)
    from .export.cli import add_command as add_export

    add_export(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fjctl`` command.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status.
    """
    parser = _build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
