"""The C source of a robot model, and libraries that export it to Python.

Every generated arm module has a C twin beside it, printed from the same
SymPy derivation by :mod:`fjctl.symbolic.ccode`: ``fjctl/_generated/<name>.c``
for a built-in arm (committed), ``<cache_dir>/<name>_<digest>.c`` for one
derived at run time (written with its Python module).  :func:`model_c_source`
finds it; :func:`export_source` and :func:`build_model_library` wrap its
``static`` functions in exported ones, for callers (and tests) in Python.

The functions of a model and their arguments are listed in
:data:`C_INTERFACE` (from :mod:`fjctl._c_interface`, which the code
generator prints from; reading it needs no SymPy).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from .._c_interface import C_INTERFACE, c_parameters
from .build import Library, build_library

__all__ = [
    "C_INTERFACE",
    "ModelSource",
    "build_model_library",
    "compare_with_module",
    "export_source",
    "model_c_source",
    "read_model_source",
]

_PREFIX_RE = re.compile(r"^// prefix: ([A-Za-z_][A-Za-z0-9_]*)$", re.MULTILINE)
_HASH_RE = re.compile(r"^// inputs-sha256: ([0-9a-f]{64})$", re.MULTILINE)


@dataclass(frozen=True)
class ModelSource:
    """The C source of one robot model.

    Attributes
    ----------
    prefix : str
        Prefix of every function and macro name (``fj_planar_2_``; the size
        macro is its upper-case form followed by ``N``).
    n : int
        Number of links.
    source : str
        The C text: ``static`` functions, to paste into a translation unit.
    path : pathlib.Path
        The file it was read from.
    n_parameters : int
        Length of the parameter vector ``p``.
    has_potential : bool
        Whether the model defines ``<prefix>potential_energy``.
    has_coriolis_vector : bool
        Whether it defines ``<prefix>coriolis_vector`` (a Newton-Euler arm).
    """

    prefix: str
    n: int
    source: str
    path: Path
    n_parameters: int
    has_potential: bool
    has_coriolis_vector: bool = False

    @property
    def functions(self) -> tuple[str, ...]:
        """Names (without prefix) of the functions the source defines."""
        optional = {"potential_energy": self.has_potential,
                    "coriolis_vector": self.has_coriolis_vector}
        return tuple(name for name in C_INTERFACE if optional.get(name, True))


def _module_of(robot_or_module: Any) -> ModuleType:
    if isinstance(robot_or_module, ModuleType):
        return robot_or_module
    module = getattr(robot_or_module, "module", None)
    if isinstance(module, ModuleType):
        return module
    raise TypeError(
        "expected a FlexibleJointRobot or a generated arm module, got "
        f"{type(robot_or_module).__name__}"
    )


def read_model_source(path: str | Path, module: ModuleType) -> ModelSource | None:
    """The C source at ``path`` if it is the twin of ``module``, else None.

    Parameters
    ----------
    path : str or pathlib.Path
        A ``.c`` file written by :mod:`fjctl.symbolic.ccode`.
    module : module
        A generated arm module.

    Returns
    -------
    ModelSource or None
        None when the file is missing, has no prefix line, or records
        another inputs hash than ``module.INPUTS_SHA256``.
    """
    path = Path(path)
    if not path.exists():
        return None
    text = path.read_text()
    digest = _HASH_RE.search(text)
    prefix = _PREFIX_RE.search(text)
    if digest is None or prefix is None or digest.group(1) != module.INPUTS_SHA256:
        return None
    return ModelSource(prefix.group(1), int(module.N), text, path, len(module.PARAMETERS),
                       bool(module.HAS_POTENTIAL), hasattr(module, "coriolis_vector"))


def model_c_source(robot_or_module: Any) -> ModelSource:
    """The C source of a robot's model.

    Parameters
    ----------
    robot_or_module : FlexibleJointRobot or module
        A robot, or a generated arm module (``fjctl._generated.*`` or one
        derived at run time).

    Returns
    -------
    ModelSource
        Read from the ``.c`` file beside the module's ``.py``; for a model
        derived at run time whose ``.c`` is missing or stale (a cache written
        before the C twin existed), generated first.

    Raises
    ------
    TypeError
        For anything but a robot or a module.
    FileNotFoundError
        When the module has no fresh C twin and this process cannot derive
        it: a built-in arm whose committed ``.c`` is missing or stale (run
        ``fjctl derive``), or a module loaded from a file whose model was not
        derived in this process.

    Examples
    --------
    >>> import fjctl
    >>> from fjctl.ccore import model_c_source
    >>> src = model_c_source(fjctl.models.paper_two_link())
    >>> src.prefix, src.n
    ('fj_paper_two_link_', 2)
    """
    module = _module_of(robot_or_module)
    file = getattr(module, "__file__", None)
    if file is None:
        raise FileNotFoundError(f"the arm module {module.__name__!r} has no file, so no C twin")
    path = Path(file).with_suffix(".c")
    found = read_model_source(path, module)
    if found is not None:
        return found
    from .._twins import write_c_twin

    if not write_c_twin(module):
        state = "is stale" if path.exists() else "is missing"
        hint = (f"regenerate it with: fjctl derive {module.MODEL_NAME}"
                if module.__name__.startswith("fjctl._generated.")
                else "construct the robot again in this process to derive it")
        raise FileNotFoundError(f"the C source {path} of model {module.MODEL_NAME!r} {state}; "
                                f"{hint}")
    found = read_model_source(path, module)
    if found is None:  # pragma: no cover - write_c_twin just wrote it
        raise FileNotFoundError(f"the C source {path} just written does not match its module")
    return found


def export_source(model: ModelSource, export_prefix: str = "export_") -> tuple[str, str]:
    """Exported wrappers of every function of ``model``, and their declarations.

    Parameters
    ----------
    model : ModelSource
    export_prefix : str
        Put before each wrapped name: the wrapper of ``fj_x_bias`` is
        ``export_fj_x_bias`` by default.

    Returns
    -------
    source : str
        C definitions of non-static functions with the arguments of
        :data:`C_INTERFACE`, each calling its ``static`` twin (append it
        after ``model.source``).
    cdef : str
        Their prototypes, for :func:`fjctl.ccore.build_library`.
    """
    table = C_INTERFACE
    prototypes, bodies = [], []
    for name in model.functions:
        args = table[name]
        signature = c_parameters(name)
        prototype = f"void {export_prefix}{model.prefix}{name}({signature})"
        call = ", ".join(arg for _, arg, _ in args)
        prototypes.append(prototype + ";")
        bodies.append(f"{prototype}\n{{\n    {model.prefix}{name}({call});\n}}\n")
    cdef = "\n".join(prototypes) + "\n"
    return cdef + "\n" + "\n".join(bodies), cdef


def build_model_library(
    model: ModelSource,
    *,
    extra_flags: tuple[str, ...] = (),
    export_prefix: str = "export_",
) -> Library:
    """Compile ``model`` with the wrappers of :func:`export_source` and load it.

    Parameters
    ----------
    model : ModelSource
    extra_flags : tuple of str
        Passed to :func:`fjctl.ccore.build_library` (warnings, sanitizers).
    export_prefix : str
        As for :func:`export_source`.

    Returns
    -------
    Library
        ``lib.<export_prefix><prefix><name>`` for every name of
        ``model.functions``.
    """
    wrappers, cdef = export_source(model, export_prefix)
    return build_library(model.source + "\n" + wrappers, cdef,
                         name=model.prefix.rstrip("_"), extra_flags=extra_flags)


#: The functions :func:`compare_with_module` evaluates (every other one is
#: called by them).
COMPARED = ("mass_matrix", "coriolis_matrix", "coriolis_vector", "gravity", "d_mass_a_dq",
            "d_coriolis_dq",
            "d_coriolis_ddq", "d_gravity_dq", "potential_energy", "dynamics_conventional",
            "dynamics_new", "jacobian_conventional", "jacobian_new_exact",
            "jacobian_new_paper", "slow_manifold")


def compare_with_module(model: ModelSource, module: ModuleType, *, points: int = 20,
                        seed: int = 0) -> dict[str, float]:
    """Largest relative difference of the C functions from the module's, at random points.

    At ``points`` states drawn by ``numpy.random.default_rng(seed)`` (with
    random positive parameters, ``K``, ``J`` and scale factors), each
    function of :data:`COMPARED` is evaluated in C and in ``module``.

    Parameters
    ----------
    model : ModelSource
        The C twin of ``module``.
    module : module
        A generated arm module.
    points : int
        Number of random points.
    seed : int
        Seed of the points.

    Returns
    -------
    dict of str to float
        For each function, ``max |c - python| / max |python|`` over its
        entries and the points (absolute when the Python result is zero).

    Raises
    ------
    CompilerError
        When the model does not compile.
    """
    library = build_model_library(model)
    ffi, lib = library.ffi, library.lib
    n, n_par = model.n, model.n_parameters
    rng = np.random.default_rng(seed)
    worst = {name: 0.0 for name in COMPARED if name in model.functions}

    def c(name: str, out_size: int, *arrays: np.ndarray) -> np.ndarray:
        out = np.full(out_size, np.nan)
        pointers = [ffi.from_buffer("double[]", np.ascontiguousarray(a, dtype=float))
                    if np.size(a) else ffi.NULL for a in arrays]
        getattr(lib, f"export_{model.prefix}{name}")(*pointers, ffi.from_buffer("double[]", out))
        return out

    for _ in range(points):
        p = rng.uniform(0.5, 2.0, n_par)
        k, j = rng.uniform(1.0e2, 1.0e4, n), rng.uniform(0.05, 0.5, n)
        scale = rng.uniform(0.8, 1.2, 3)
        q, dq, a = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n), rng.uniform(-10, 10, n)
        x = np.concatenate([rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n),
                            rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)])
        u = rng.uniform(-20, 20, n)
        cases = {
            "mass_matrix": ((q, p), n * n), "coriolis_matrix": ((q, dq, p), n * n),
            "coriolis_vector": ((q, dq, p), n),
            "gravity": ((q, p), n), "d_mass_a_dq": ((q, a, p), n * n),
            "d_coriolis_dq": ((q, dq, p), n * n), "d_coriolis_ddq": ((q, dq, p), n * n),
            "d_gravity_dq": ((q, p), n * n), "potential_energy": ((q, p), 1),
            "slow_manifold": ((q, dq, u, p, j, scale), n),
        }
        for name in ("dynamics_conventional", "dynamics_new"):
            cases[name] = ((x, u, p, k, j, scale), 4 * n)
        for name in ("jacobian_conventional", "jacobian_new_exact", "jacobian_new_paper"):
            cases[name] = ((x, u, p, k, j, scale), 16 * n * n)
        for name in worst:
            args, size = cases[name]
            expected = np.asarray(getattr(module, name)(*args), dtype=float).ravel()
            got = c(name, size, *args)
            size_of = float(np.max(np.abs(expected)))
            error = float(np.max(np.abs(got - expected))) / (size_of if size_of > 0 else 1.0)
            worst[name] = max(worst[name], error if np.isfinite(error) else np.inf)
    return worst
