"""The on-disk cache of fused diagrams: a second process loads, not compiles.

numba caches machine code only for functions defined in files; a fused
diagram is therefore written to ``$FJCTL_CACHE_DIR/fused/`` under a digest
of its structure, and numba's own cache next to it.  These tests run the
same diagram in two fresh processes and read numba's dispatcher statistics
(``cache_hits``/``cache_misses``), so they check the mechanism, not a time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np

import fjctl
from fjctl.closedloop import closed_loop
from fjctl.fused import fuse
from fjctl.reference import paper_trajectory_74, reference_system

_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from numba.core import event
    import fjctl

    compiled_names = []

    class Names(event.Listener):
        def on_start(self, ev):
            d = ev.data["dispatcher"]
            compiled_names.append(getattr(d, "py_func", d).__qualname__)

        def on_end(self, ev):
            pass

    event.register("numba:compile", Names())
    from fjctl.baselines import spc_ffc_controller
    from fjctl.closedloop import SolverSettings, closed_loop, closed_loop_x0, simulate
    from fjctl.fused import fuse

    robot = fjctl.models.paper_two_link()
    loop = closed_loop(robot, spc_ffc_controller(robot))
    fused = fuse(loop)
    fused._update_params({})
    x0 = closed_loop_x0(loop)
    dx = fused._rhs(0.1, x0, np.zeros(0))
    # the compiled BDF and RK45 loops of fjctl.integrators
    resp = simulate(loop, 0.02, x0, solver=SolverSettings("BDF"))
    simulate(loop, 0.002, x0, solver=SolverSettings("RK45"))
    from fjctl.integrators import compiled_loop

    stats = [fused._compiled["fused_eval"].stats,
             compiled_loop("BDF").stats, compiled_loop("RK45").stats]
    kernels = [k for sub in loop.syslist for k in sub.block.kernels_for_fusion()]
    kernel_stats = [k.stats for k in kernels if k.stats.cache_hits or k.stats.cache_misses]
    # a diagram of block types compiled before, wired differently (with a disturbance)
    from fjctl.signals import disturbance_pulse

    pulse = disturbance_pulse(robot.n)
    for kernel in pulse.block.kernels_for_fusion():
        kernel(0.0, np.zeros(0), np.zeros(0), pulse.block.pack({}))
    before = len(compiled_names)
    other = fuse(closed_loop(robot, spc_ffc_controller(robot), disturbance=pulse))
    other._update_params({})
    other._rhs(0.1, x0, np.zeros(0))
    print(json.dumps({
        "kernel_hits": [sum(s.cache_hits.values()) for s in kernel_stats],
        "kernel_misses": [sum(s.cache_misses.values()) for s in kernel_stats],
        "other_compiled": compiled_names[before:],
        "cache_file": str(fused.cache_file),
        "hits": [sum(s.cache_hits.values()) for s in stats],
        "misses": [sum(s.cache_misses.values()) for s in stats],
        # helpers inlined into the solvers' loops are never compiled apart
        # (the finite-difference Jacobian is compiled apart, once, and cached)
        "inlined": [n for n in compiled_names if n in ("initial_step", "bdf_jacobian")],
        "dx": dx.tolist(),
        # numba's formatted shape-error message of a slice assignment
        "shape_error_message": any("raise_with_shape_context" in n for n in compiled_names),
        "compiled": len(compiled_names),
        "x_end": resp.states[:, -1].tolist(),
    }))
    """
)


def _run(cache: str) -> dict:
    # numba caches optimised code only (the suite otherwise compiles at level 0)
    env = dict(
        os.environ,
        FJCTL_CACHE_DIR=cache,
        NUMBA_CACHE_DIR=os.path.join(cache, "numba"),
        NUMBA_OPT="1",
        # this process compiles the step loops itself (tests/test_background_compile.py
        # covers the helper process that otherwise compiles them)
        FJCTL_BACKGROUND_COMPILE="0",
    )
    done = subprocess.run(
        [sys.executable, "-c", _SCRIPT], env=env, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_second_process_loads_the_fused_diagram_from_the_disk_cache(tmp_path):
    cache = str(tmp_path / "cache")
    first = _run(cache)
    second = _run(cache)
    assert first["cache_file"].startswith(cache)
    assert first["cache_file"] == second["cache_file"]
    # the evaluation and the compiled integrators miss first, then hit
    assert all(m >= 1 for m in first["misses"]) and not any(first["hits"])
    assert all(h >= 1 for h in second["hits"]) and not any(second["misses"])
    assert not any(first["inlined"]) and not any(second["inlined"])
    # compiled code copies arrays element by element: compiling the formatted
    # error message of a slice assignment took 12-15 s in every process
    assert first["compiled"] > 0 and not first["shape_error_message"]
    # the block kernels: compiled once, then loaded by the next process
    assert first["kernel_misses"] and all(m >= 1 for m in first["kernel_misses"])
    assert all(h >= 1 for h in second["kernel_hits"]) and not any(second["kernel_misses"])
    # a second diagram of the same block types compiles nothing but its wiring
    # (in the first process; in the second even that comes from the cache)
    assert first["other_compiled"] and all(
        name.startswith("fused_") for name in first["other_compiled"]
    ), first["other_compiled"]
    assert not second["other_compiled"]
    # the cached machine code computes the same right-hand side and solution
    np.testing.assert_allclose(second["dx"], first["dx"], rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(second["x_end"], first["x_end"], rtol=1e-12, atol=0.0)


def test_a_block_without_kernel_key_keeps_the_wiring_cacheable(cache_dir, monkeypatch):
    # The wiring calls the kernels through addresses passed at run time, so
    # its machine code holds none of theirs: a block of the user's own
    # (without a kernel_key, its kernels compiled in this process only)
    # still gets a wiring cached on disk.
    from fjctl.baselines import spc_ffc_controller

    monkeypatch.setattr("fjctl.fused._optimisation_level", lambda: 3)
    robot = fjctl.models.paper_two_link()
    ref = reference_system(paper_trajectory_74())
    ref.block.kernel_key = None  # as for a user's block
    fused = fuse(closed_loop(robot, spc_ffc_controller(robot), reference=ref))
    assert fused.cache_file is not None and fused.cache_file.parent == cache_dir / "fused"


def _signatures(loop) -> list:
    from fjctl.fused import _kernel_signature

    return [_kernel_signature(kernel, sub.block)
            for sub in loop.syslist for kernel in sub.block.kernels_for_fusion()]


def test_cache_key_covers_the_structure_and_the_kernels_signatures_not_their_code(monkeypatch):
    from fjctl.baselines import smc_do_controller, spc_ffc_controller
    from fjctl.fused import _disk_digest

    monkeypatch.setattr("fjctl.fused._optimisation_level", lambda: 3)
    robot = fjctl.models.paper_two_link()
    signatures = _signatures(closed_loop(robot, spc_ffc_controller(robot)))
    base = _disk_digest("source", signatures)
    assert base is not None
    json.dumps(base)  # a plain string, usable as a file name
    # another structure, or kernels of other signatures: another key
    assert _disk_digest("source ", signatures) != base
    assert _disk_digest("source", signatures[::-1]) != base
    smc_do = closed_loop(robot, smc_do_controller(robot))
    assert _disk_digest("source", _signatures(smc_do)) != base
    # the key is a function of the source and the signatures alone
    again = closed_loop(robot, spc_ffc_controller(robot))
    assert _disk_digest("source", _signatures(again)) == base


def test_fusing_a_cached_structure_again_in_one_process_reuses_its_functions(
    cache_dir, monkeypatch
):
    # When the in-process memo misses
    # for a structure whose module is already imported (same digest), the
    # already decorated functions are reused instead of decorated again.
    from fjctl import fused as fused_module
    from fjctl.baselines import spc_ffc_controller

    monkeypatch.setattr("fjctl.fused._optimisation_level", lambda: 3)
    robot = fjctl.models.paper_two_link()
    first = fuse(closed_loop(robot, spc_ffc_controller(robot)))
    monkeypatch.setattr(fused_module, "_FUSED_CACHE", {})
    second = fuse(closed_loop(robot, spc_ffc_controller(robot)))
    assert second.cache_file == first.cache_file is not None
    assert second._eval_fn is first._eval_fn


def test_a_new_structure_reuses_the_compiled_integrator_loop(monkeypatch):
    # the loops take the evaluation as a function pointer: a second closed
    # loop compiles its own evaluation but not the solver's loop again
    from numba.core import event

    from fjctl import fused as fused_module
    from fjctl.baselines import spc_ffc_controller
    from fjctl.closedloop import SolverSettings, simulate
    from fjctl.integrators import compiled_loop

    # the numba path, which loops with a block that has no C take
    monkeypatch.setattr("fjctl.closedloop.compiled.c_obstacle", lambda sys: "a test")
    robot = fjctl.models.paper_two_link()
    first = simulate(closed_loop(robot, spc_ffc_controller(robot)), 0.01,
                     solver=SolverSettings("BDF"))
    assert first.fused and first.solver["compiled"] and "backend" not in first.solver
    loop_before = compiled_loop("BDF")
    # Whatever other tests built in this process: with the memo of fused
    # diagrams emptied and the on-disk cache off (level 0: no digest, no
    # reuse of an imported module), the next diagram's evaluation is compiled
    # afresh here, as that of a structure never seen before would be.
    monkeypatch.setattr(fused_module, "_FUSED_CACHE", {})
    monkeypatch.setattr("fjctl.fused._optimisation_level", lambda: 0)
    names: list[str] = []

    class Names(event.Listener):
        def on_start(self, ev):
            d = ev.data["dispatcher"]
            names.append(getattr(d, "py_func", d).__qualname__)

        def on_end(self, ev):
            pass

    listener = Names()
    event.register("numba:compile", listener)
    try:
        second = simulate(closed_loop(robot, spc_ffc_controller(robot)), 0.01,
                          solver=SolverSettings("BDF"))
    finally:
        event.unregister("numba:compile", listener)
    assert "fused_eval" in names  # the evaluation was compiled ...
    assert not [n for n in names if "advance" in n], names  # ... the step loop was not
    assert compiled_loop("BDF") is loop_before
    assert second.solver["compiled"] and second.rhs_calls == first.rhs_calls
    # the fresh compilation computes what the first one did
    np.testing.assert_allclose(second.states, first.states, rtol=1e-12, atol=0.0)



def _user_block(name: str, output, inputs: list[str], value: float):
    from fjctl.blocks import KernelBlock, KernelSystem

    block = KernelBlock(name=name, states=[], inputs=inputs, outputs=["y"], output=output,
                        params={"value": np.array([value])}, jit=True)
    return KernelSystem(block)


def test_diagrams_of_one_structure_share_the_wiring_and_call_their_own_kernels(cache_dir):
    # The kernels' addresses are data of the wiring: two user blocks with
    # kernels of the same signature, in diagrams of the same structure, run
    # one compiled wiring, each calling its own kernel (checked against the
    # interpreted diagram).
    import control as ct
    import numba

    @numba.njit
    def constant(t, x, u, theta):
        return theta[0].copy()

    @numba.njit
    def sine(t, x, u, theta):
        return theta[0] * np.sin(t + u)

    @numba.njit
    def cosine(t, x, u, theta):
        return theta[0] * np.cos(t + u)

    diagrams = {}
    for shape, kernel in (("sin", sine), ("cos", cosine)):
        phase = _user_block("phase", constant, [], 0.5)
        wave = _user_block("wave", kernel, ["u"], 2.0)
        diagrams[shape] = ct.interconnect([phase, wave], connections=[["wave.u", "phase.y"]],
                                          outlist=["wave.y"], outputs=["y"], name="wave_loop")
    fused = {shape: fuse(d) for shape, d in diagrams.items()}
    assert fused["sin"]._eval_fn is fused["cos"]._eval_fn
    for shape, f in fused.items():
        f._update_params({})
        for t in (0.0, 0.3, 1.7):
            y = f._out(t, np.zeros(0), np.zeros(0))
            np.testing.assert_allclose(y, [2.0 * getattr(np, shape)(t + 0.5)], rtol=1e-15)
            np.testing.assert_array_equal(y, diagrams[shape].output(t, np.zeros(0), np.zeros(0)))


def test_a_jitable_python_kernel_is_compiled_once_per_process(cache_dir):
    # a user block may give plain (numba-jitable) Python functions as kernels:
    # fusing its diagrams again reuses the one dispatcher made for each
    import control as ct

    def constant(t, x, u, theta):
        return theta[0].copy()

    def fuse_once():
        block = _user_block("c", constant, [], 1.5)
        return fuse(ct.interconnect([block], outlist=["c.y"], outputs=["y"], name="c_loop"))

    first, second = fuse_once(), fuse_once()
    assert first._kernels[0] is second._kernels[0]
    first._update_params({})
    np.testing.assert_array_equal(first._out(0.0, np.zeros(0), np.zeros(0)), [1.5])
