"""An exported unit loaded back into Python: for processor-in-the-loop tests and timing.

:class:`ExportedLibrary` compiles an export's ``NAME.c`` (with the C core's
compiler and cache, :func:`fjctl.ccore.build.build_library`) and calls its
interface through cffi: :meth:`~ExportedLibrary.step` is one ``NAME_step``.
:func:`exported_block` wraps it as a discrete
:class:`control.NonlinearIOSystem`, so that the exported C can take the
place of the Python blocks in a python-control diagram.
"""

from __future__ import annotations

import re
from typing import Any

import control as ct
import numpy as np

from ..ccore.build import build_library
from .csource import Sources
from .unit import Unit

__all__ = ["ExportedLibrary", "exported_block", "replay"]


def _cdef(sources: Sources, name: str, kind: str, real: str) -> str:
    """The declarations cffi needs: the header without its preprocessor lines and comments."""
    text = re.sub(r"/\*.*?\*/", "", sources.header, flags=re.DOTALL)
    text = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#")
                     and 'extern "C"' not in line and line.strip() != "}")
    macros = dict(re.findall(r"#define (\w+) \(?([-\d]+)\)?\s", sources.header))
    text = re.sub(r"\b[A-Z][A-Z0-9_]*_N[RYUX]\b", lambda m: macros[m.group(0)], text)
    timing = (f"void fjx_repeat_steps(long count, {name}_state *s, const {name}_params *p, "
              f"const {real} *r, const {real} *y, {real} *u);\n"
              f"void fjx_replay(long count, {name}_state *s, const {name}_params *p, "
              f"const {real} *R, const {real} *Y, {real} *U, {real} *X, const {real} *X_in);"
              if kind == "controller" else "")
    return text + "\n" + timing


def _timing_source(name: str, kind: str, real: str) -> str:
    if kind != "controller":
        return ""
    return f"""
void fjx_repeat_steps(long count, {name}_state *s, const {name}_params *p, const {real} *r,
                      const {real} *y, {real} *u);
void fjx_repeat_steps(long count, {name}_state *s, const {name}_params *p, const {real} *r,
                      const {real} *y, {real} *u) {{
    for (long k = 0; k < count; ++k) {name}_step(s, p, r, y, u);
}}

/* count steps with the k-th reference and measurements R[k], Y[k]: the
 * torques U[k] and the states after the step X[k] (rows); with X_in, each
 * step starts from the state X_in[k] of sample k. */
void fjx_replay(long count, {name}_state *s, const {name}_params *p, const {real} *R,
                const {real} *Y, {real} *U, {real} *X, const {real} *X_in);
void fjx_replay(long count, {name}_state *s, const {name}_params *p, const {real} *R,
                const {real} *Y, {real} *U, {real} *X, const {real} *X_in) {{
    for (long k = 0; k < count; ++k) {{
        if (X_in) {{
            for (long i = 0; i < {name.upper()}_NX; ++i) s->x[i] = X_in[k * {name.upper()}_NX + i];
            s->k = (uint64_t)k;
        }}
        {name}_step(s, p, R + k * {name.upper()}_NR, Y + k * {name.upper()}_NY,
                    U + k * {name.upper()}_NU);
        for (long i = 0; i < {name.upper()}_NX; ++i) X[k * {name.upper()}_NX + i] = s->x[i];
    }}
}}
"""


class ExportedLibrary:
    """An export compiled and loaded with cffi.

    Parameters
    ----------
    sources : Sources
        The export's text (:func:`fjctl.export.csource.export_sources`).
    unit : Unit
        What it exports.
    name : str
        Its symbol prefix.
    precision : {"double", "single"}
    extra_flags : tuple of str
        More compiler flags (sanitizers).
    """

    def __init__(self, sources: Sources, unit: Unit, name: str, precision: str = "double",
                 extra_flags: tuple[str, ...] = ()) -> None:
        self.unit = unit
        self.name = name
        self.real = "float" if precision == "single" else "double"
        self.dtype = np.float32 if precision == "single" else np.float64
        body = sources.source.replace(f'#include "{name}.h"', sources.header)
        self.library = build_library(body + _timing_source(name, unit.kind, self.real),
                                     _cdef(sources, name, unit.kind, self.real),
                                     name=f"export-{name}", extra_flags=extra_flags)
        self.ffi, self.lib = self.library.ffi, self.library.lib
        self.params = self.ffi.new(f"{name}_params *")
        self.state = self.ffi.new(f"{name}_state *")
        getattr(self.lib, f"{name}_default_params")(self.params)
        self.nx = sources.nx

    def _fn(self, suffix: str) -> Any:
        return getattr(self.lib, f"{self.name}_{suffix}")

    def _buffer(self, values: Any, size: int, what: str) -> Any:
        arr = np.ascontiguousarray(values, dtype=self.dtype).reshape(-1)
        if arr.size != size:
            raise ValueError(f"{what} must have {size} entries, got {arr.size}")
        return arr, self.ffi.cast(f"{self.real} *", arr.ctypes.data)

    def init(self) -> int:
        """``NAME_init`` with the current parameters: 0, or the failing field's code."""
        return int(self._fn("init")(self.state, self.params))

    @property
    def x(self) -> np.ndarray:
        """A copy of the states (``NAME_state.x``)."""
        return np.frombuffer(self.ffi.buffer(self.state.x), dtype=self.dtype).astype(float)

    @x.setter
    def x(self, values: Any) -> None:
        arr, _ = self._buffer(values, self.nx, "x")
        self.ffi.memmove(self.state.x, arr.tobytes(), arr.nbytes)

    def set_param(self, path: str, values: Any) -> None:
        """Write a params field (``"smc.c.eps_s"``), as a C caller would.

        Parameters
        ----------
        path : str
            The member path of :attr:`fjctl.export.csource.FieldDoc.path`.
        values : array_like
        """
        target = self.params
        for part in path.split("."):
            target = getattr(target, part)
        arr = np.asarray(values, dtype=self.dtype).reshape(-1)
        if len(target) != arr.size:
            raise ValueError(f"{path} has {len(target)} entries, got {arr.size}")
        for i, v in enumerate(arr):
            target[i] = float(v)

    def step(self, r: Any = (), y: Any = (), u: Any = ()) -> np.ndarray:
        """One ``NAME_step``: the torques (a controller) or the outputs before the step (a plant).

        Parameters
        ----------
        r, y : array_like
            A controller's reference and measurements.
        u : array_like
            A plant's inputs.

        Returns
        -------
        ndarray
        """
        if self.unit.kind == "controller":
            _, rp = self._buffer(r, len(self.unit.r), "r")
            _, yp = self._buffer(y, len(self.unit.y), "y")
            out = np.empty(len(self.unit.u), dtype=self.dtype)
            self._fn("step")(self.state, self.params, rp, yp,
                             self.ffi.cast(f"{self.real} *", out.ctypes.data))
            return out.astype(float)
        out = np.empty(len(self.unit.y), dtype=self.dtype)
        self._fn("output")(self.state, self.params,
                           self.ffi.cast(f"{self.real} *", out.ctypes.data))
        _, up = self._buffer(u, len(self.unit.u), "u")
        self._fn("step")(self.state, self.params, up)
        return out.astype(float)

    def repeat_steps(self, count: int, r: Any, y: Any) -> np.ndarray:
        """``count`` steps inside C at fixed ``r``, ``y`` (timing); the last torques."""
        _, rp = self._buffer(r, len(self.unit.r), "r")
        _, yp = self._buffer(y, len(self.unit.y), "y")
        out = np.empty(len(self.unit.u), dtype=self.dtype)
        self.lib.fjx_repeat_steps(int(count), self.state, self.params, rp, yp,
                                  self.ffi.cast(f"{self.real} *", out.ctypes.data))
        return out.astype(float)


def replay(library: ExportedLibrary, R: Any, Y: Any,
           states: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Step an exported controller through given samples, inside C.

    Parameters
    ----------
    library : ExportedLibrary
        A controller export, its state set (:attr:`ExportedLibrary.x`).
    R, Y : array_like, shape (N, NR) and (N, NY)
        The reference and the measurements of each sample.
    states : array_like, shape (N, NX), optional
        Start each step from the state of its sample (one step per sample,
        compared with a recorded loop); by default the steps follow on.

    Returns
    -------
    U : ndarray, shape (N, NU)
        The torques of each sample.
    X : ndarray, shape (N, NX)
        The states after each step (those of the next sample).
    """
    unit = library.unit
    R = np.ascontiguousarray(R, dtype=library.dtype)
    Y = np.ascontiguousarray(Y, dtype=library.dtype)
    count = R.shape[0]
    if R.shape != (count, len(unit.r)) or Y.shape != (count, len(unit.y)):
        raise ValueError(f"R and Y must have shapes (N, {len(unit.r)}) and (N, {len(unit.y)}), "
                         f"got {R.shape} and {Y.shape}")
    U = np.empty((count, len(unit.u)), dtype=library.dtype)
    X = np.empty((count, library.nx), dtype=library.dtype)
    ffi = library.ffi
    start = ffi.NULL
    if states is not None:
        states = np.ascontiguousarray(states, dtype=library.dtype)
        if states.shape != (count, library.nx):
            raise ValueError(f"states must have shape ({count}, {library.nx}), "
                             f"got {states.shape}")
        start = ffi.cast(f"{library.real} *", states.ctypes.data)
    library.lib.fjx_replay(count, library.state, library.params,
                           *(ffi.cast(f"{library.real} *", a.ctypes.data) for a in (R, Y, U, X)),
                           start)
    return U.astype(float), X.astype(float)


def exported_block(library: ExportedLibrary, name: str = "exported") -> ct.NonlinearIOSystem:
    """The exported controller as a discrete python-control block.

    Its inputs are the export's ``r`` then ``y`` signals, its outputs the
    torques ``u[i]``, its states those of the unit; each update and output
    copies the state into the C struct and calls ``NAME_step``.

    Parameters
    ----------
    library : ExportedLibrary
        A controller export.
    name : str

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    TypeError
        For a plant export.
    """
    if library.unit.kind != "controller":
        raise TypeError("exported_block takes a controller export")
    unit = library.unit
    nr = len(unit.r)

    def run(t: float, x: Any, u: Any) -> tuple[np.ndarray, np.ndarray]:
        del t
        library.x = x
        torques = library.step(u[:nr], u[nr:])
        return library.x, torques

    return ct.NonlinearIOSystem(
        lambda t, x, u, params: run(t, x, u)[0],
        lambda t, x, u, params: run(t, x, u)[1],
        inputs=[s.label for s in unit.r + unit.y], outputs=[s.label for s in unit.u],
        states=list(unit.system.state_labels), dt=unit.dt, name=name)
