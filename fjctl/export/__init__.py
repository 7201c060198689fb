r"""Export the digital controller and its EKF as a standalone C99 library.

:func:`export_c` writes what a real-time computer or a microcontroller
runs once per sampling period -- the discrete controller (its RBF weights,
its filter and observer states, the quantiser and the computational delay
when the block has them) and, optionally, the discrete EKF -- as
``NAME.h`` and ``NAME.c``, with a ``Makefile``, a ``CMakeLists.txt``, an
``example_main.c`` and a ``README.md``.  The C is the C core's (the code
``fjctl.simulate`` runs, :mod:`fjctl.ccore`), so the exported torques
equal the Python blocks' to rounding.  The interface::

    #define NAME_NR ...   /* reference inputs: qd, dqd, ddqd, n each, in this order */
    #define NAME_NY ...   /* measurement inputs, in the order listed in the header */
    #define NAME_NU ...   /* torques */
    typedef struct { ... } NAME_params;  /* named fields, one per declared parameter */
    typedef struct { ... } NAME_state;   /* every state of the unit; owned by the caller */
    void NAME_default_params(NAME_params *p);
    int  NAME_init(NAME_state *s, const NAME_params *p);
    void NAME_step(NAME_state *s, const NAME_params *p,
                   const double r[NAME_NR], const double y[NAME_NY], double u[NAME_NU]);

(macros in upper case).  Given ``plant=``, the zero-order-hold plant is
exported beside it (``NAME_plant``, with ``NAME_plant_output`` and a
``NAME_plant_step`` that takes the held inputs), and ``example_main.c``
closes the loop in C alone.

Initial state
-------------
``NAME_init`` sets each block's own initial state (``block.x0``: the
filter's estimate and covariance, zero RBF weights, the derivative filter
at zero).  ``fjctl.simulate`` starts the derivative filter of ``dh_s/dt``
at ``h_s(0)`` from the first samples (and SMC+DO's momentum observer at
``(M + J) dq(0)``); a caller who wants that start writes ``s.x`` after
``NAME_init`` (the state order is the unit's, listed in the README).
"""

from __future__ import annotations

import re
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..ccore.compiler import Compiler, find_compiler
from ..robot import FlexibleJointRobot
from .csource import FieldDoc, Sources, c_identifier, export_sources, to_single
from .loaded import ExportedLibrary, exported_block, replay
from .project import cmake_lists, example_main, makefile, readme
from .prune import prune_unused
from .unit import SUPPORTED, ExportError, Signal, Unit, controller_unit, plant_unit

__all__ = [
    "SUPPORTED",
    "Export",
    "ExportError",
    "ExportedLibrary",
    "FieldDoc",
    "Signal",
    "Unit",
    "export_c",
    "export_plant",
    "exported_block",
    "replay",
    "stack_usage",
    "to_single",
]


@dataclass
class Export:
    """What :func:`export_c` wrote.

    Attributes
    ----------
    name : str
    directory : pathlib.Path
    unit : Unit
        The exported blocks, wired.
    sources : Sources
        The text of ``NAME.h`` and ``NAME.c``, the params fields.
    precision : str
    files : list of pathlib.Path
    figures : dict
        The memory and time figures of the README.
    plant : Export or None
        The plant exported beside the controller.
    """

    name: str
    directory: Path
    unit: Unit
    sources: Sources
    precision: str
    files: list[Path] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    plant: Export | None = None

    def load(self, extra_flags: tuple[str, ...] = ()) -> ExportedLibrary:
        """Compile the export and load it with cffi (:class:`ExportedLibrary`).

        Parameters
        ----------
        extra_flags : tuple of str
            More compiler flags (sanitizers, warnings).

        Returns
        -------
        ExportedLibrary
        """
        return ExportedLibrary(self.sources, self.unit, self.name, self.precision, extra_flags)


def _generate(unit: Unit, name: str, precision: str, params: Any = None) -> Sources:
    sources = export_sources(unit, name, precision, params)
    sources.source = prune_unused(sources.source)
    return sources


def stack_usage(source: Path, function: str, compiler: Compiler | None = None,
                flags: tuple[str, ...] = ("-O2",)) -> int | None:
    """Worst-case stack of ``function`` (bytes) from GCC's call graph with stack sizes.

    Compiles ``source`` with ``-fcallgraph-info=su`` and takes the largest
    sum of frames along a call chain from ``function`` (the export has no
    recursion and no function pointers beyond the integrator's right-hand
    side, whose callees are counted as possible from its caller).

    Parameters
    ----------
    source : pathlib.Path
        The C file.
    function : str
    compiler : Compiler, optional
        Default :func:`fjctl.ccore.compiler.find_compiler`.
    flags : tuple of str

    Returns
    -------
    int or None
        None when the compiler gives no call graph (it is not GCC).
    """
    compiler = compiler or find_compiler()
    if compiler is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        obj = Path(tmp) / "unit.o"
        cmd = [*compiler.command, "-std=c99", *flags, "-fcallgraph-info=su", "-c",
               str(source), "-o", str(obj), f"-I{source.parent}"]
        done = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp, check=False)
        graphs = list(Path(tmp).glob("*.ci"))
        if done.returncode != 0 or not graphs:
            return None
        text = graphs[0].read_text()
    frames = {m.group(1): int(m.group(2)) for m in re.finditer(
        r'node: \{ title: "([^"]+)" label: "[^"]*?\\n[^"]*?\\n(\d+) bytes', text)}
    edges: dict[str, list[str]] = {}
    for m in re.finditer(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
        edges.setdefault(m.group(1), []).append(m.group(2))
    callers_of_pointer = [a for a, targets in edges.items() if "__indirect_call" in targets]
    pointed = [f for f in frames if f.endswith("_rhs") or f.endswith("_model")]
    for caller in callers_of_pointer:
        edges[caller] = [t for t in edges[caller] if t != "__indirect_call"] + pointed
    memo: dict[str, int] = {}

    def deepest(f: str, seen: frozenset[str]) -> int:
        if f in memo:
            return memo[f]
        below = [deepest(g, seen | {f}) for g in edges.get(f, []) if g not in seen]
        memo[f] = frames.get(f, 0) + max(below, default=0)
        return memo[f]

    if function not in frames:
        return None
    return deepest(function, frozenset())


def _write(directory: Path, files: dict[str, str]) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for filename, text in files.items():
        path = directory / filename
        path.write_text(text)
        written.append(path)
    return written


def _measure(export: Export, sample_steps: int = 20000) -> dict[str, Any]:
    """Sizes, stack and the time of one step on this machine (when it has a compiler)."""
    real = 4 if export.precision == "single" else 8
    figures: dict[str, Any] = {
        "state (sizeof NAME_state)": f"{export.sources.nx * real + 8} bytes "
                                     f"({export.sources.nx} states)",
        "params (sizeof NAME_params)": f"{sum(f.size for f in export.sources.fields) * real} "
                                       "bytes",
    }
    if find_compiler() is None:
        figures["timing"] = "not measured (no C compiler at export)"
        return figures
    stack = stack_usage(export.directory / f"{export.name}.c", f"{export.name}_step")
    figures["stack of NAME_step (gcc -O2, -fcallgraph-info=su)"] = \
        f"{stack} bytes" if stack is not None else "not measured (needs gcc)"
    if export.unit.kind == "controller":
        library = export.load()
        if library.init() != 0:
            raise ExportError(f"the exported defaults fail {export.name}_init")
        r = np.zeros(len(export.unit.r))
        y = np.zeros(len(export.unit.y))
        library.repeat_steps(100, r, y)
        times = []
        for _ in range(5):
            library.init()
            start = time.perf_counter()
            library.repeat_steps(sample_steps, r, y)
            times.append((time.perf_counter() - start) / sample_steps)
        figures["time of NAME_step (median of 5 runs, at rest)"] = \
            f"{np.median(times) * 1e6:.3f} us on the exporting machine"
    return figures


def export_plant(plant: Any, *, dt: Any = None, out: Any, name: str = "fjctl_plant",
                 precision: str = "double") -> Export:
    """Export a zero-order-hold plant (software-in-the-loop), as :func:`export_c` does a controller.

    Parameters
    ----------
    plant : KernelSystem or FlexibleJointRobot
        :func:`fjctl.plant` with ``dt=Ts``, or the robot to build it from.
    dt : float, optional
        The sampling period (s); required for a robot.
    out : str or pathlib.Path
        Directory to write ``NAME.h`` and ``NAME.c`` into.
    name : str
    precision : {"double"}

    Returns
    -------
    Export

    Raises
    ------
    ExportError
        As :func:`export_c`.
    """
    from ..plant import plant as make_plant

    name = c_identifier(name)
    if isinstance(plant, FlexibleJointRobot):
        if dt is None:
            raise ExportError("dt is required to export the plant of a robot")
        plant = make_plant(plant, dt=float(dt))
    unit = plant_unit(plant, dt)
    sources = _generate(unit, name, precision)
    directory = Path(out)
    files = _write(directory, {f"{name}.h": sources.header, f"{name}.c": sources.source})
    return Export(name, directory, unit, sources, precision, files)


def export_c(controller: Any, *, estimator: Any = None, dt: Any = None, out: Any,
             name: str = "fjctl_ctrl", precision: str = "double", plant: Any = None,
             params: Any = None, measure: bool = True) -> Export:
    """Export the discrete controller (and EKF) as a standalone C99 library.

    Parameters
    ----------
    controller : KernelSystem
        A discrete fjctl controller (:func:`fjctl.smc.smc_controller`,
        :func:`fjctl.baselines.smc_do_controller` or
        :func:`fjctl.baselines.spc_ffc_controller` with ``dt=Ts``), or a
        continuous one, rebuilt with ``dt``.
    estimator : KernelSystem, optional
        A discrete EKF (:func:`fjctl.ekf.ekf` with ``dt=Ts``).  Single
        precision needs its prediction in fixed RK4 steps (``substeps=N``).
    dt : float, optional
        The sampling period (s); by default the blocks'.
    out : str or pathlib.Path
        Directory to write into (created).
    name : str
        Prefix of every symbol and file name (a C identifier).
    precision : {"double", "single"}
        ``"single"``: ``float`` throughout.
    plant : KernelSystem or FlexibleJointRobot, optional
        A zero-order-hold plant (or the robot to build it from at ``dt``)
        to export beside, as ``<name>_plant``, for the pure-C loop of
        ``example_main.c``.
    params : mapping, optional
        Parameter values over the blocks' (prefixed keys: ``"smc.eps_s"``,
        ``"ekf.substeps"``), checked by the blocks' validators; they become
        ``NAME_default_params``.
    measure : bool
        Compile the export once to measure its stack and the time of a
        step for the README.

    Returns
    -------
    Export

    Raises
    ------
    ExportError
        For unsupported blocks, a bad name, period or precision, or
        defaults that the exported checks reject.
    """
    name = c_identifier(name)
    unit = controller_unit(controller, estimator, dt)
    sources = _generate(unit, name, precision, params)
    directory = Path(out)
    plant_export = None
    if plant is not None:
        plant_export = export_plant(plant, dt=unit.dt, out=directory, name=f"{name}_plant")
        if not np.isclose(plant_export.unit.dt, unit.dt, rtol=1e-12, atol=0.0):
            raise ExportError(f"the plant's period {plant_export.unit.dt!r} differs from the "
                              f"controller's {unit.dt!r}")
    plant_name = plant_export.name if plant_export else None
    export = Export(name, directory, unit, sources, precision, plant=plant_export)
    files = {f"{name}.h": sources.header, f"{name}.c": sources.source,
             "Makefile": makefile(name, plant_name),
             "CMakeLists.txt": cmake_lists(name, plant_name),
             "example_main.c": example_main(name, unit, plant_export.unit if plant_export
                                            else None, plant_name,
                                            "float" if precision == "single" else "double")}
    export.files = _write(directory, files)
    if measure:
        export.figures = _measure(export)
    export.files += _write(directory, {"README.md": readme(name, unit, sources, export.figures,
                                                           plant_name)})
    if plant_export is not None:
        export.files += plant_export.files
    return export

