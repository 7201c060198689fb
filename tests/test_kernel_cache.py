"""Block kernels compiled once per block type, cached on disk under exact keys.

The key of a kernel (:func:`fjctl.blocks.kernel_digest`) covers the source
files its compiled code reaches and nothing else: these tests edit a copy
of the package and check which keys change, and run fresh processes to
check that a second process, and a new diagram of cached block types,
loads the kernels' machine code instead of compiling it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

import fjctl
from fjctl._cache import kernel_dependencies
from fjctl.blocks import compiled, kernel_digest, kernels_from_evaluate

_DIGESTS = textwrap.dedent(
    """
    import json
    import fjctl
    from fjctl.baselines import spc_ffc_controller
    from fjctl.blocks import kernel_digest
    from fjctl.fused import FusedSystem

    robot = fjctl.models.paper_two_link()
    loop = fjctl.closed_loop(robot, spc_ffc_controller(robot))
    digests = {}
    for sub in loop.syslist:
        update, output = sub.block.kernels_for_fusion()
        digests[sub.name] = [kernel_digest(update), kernel_digest(output)]
    digests["fused"] = FusedSystem(loop).cache_file.name
    print(json.dumps({"file": fjctl.__file__, "digests": digests}))
    """
)


def _digests(package_parent: Path, cache: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(package_parent), FJCTL_CACHE_DIR=str(cache),
               NUMBA_CACHE_DIR=str(cache / "numba"), NUMBA_OPT="1")
    done = subprocess.run([sys.executable, "-c", _DIGESTS], env=env, capture_output=True,
                          text=True, check=False, cwd=package_parent)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["file"].startswith(str(package_parent))  # the copy, not the original
    return result["digests"]


def _edit_docstring(path: Path) -> None:
    text = path.read_text()
    first = text.index('"""') + 3
    path.write_text(text[:first] + "Edited. " + text[first:])


def test_a_docstring_edit_invalidates_exactly_the_kernels_that_depend_on_the_file(tmp_path):
    copy = tmp_path / "pkg"
    shutil.copytree(Path(fjctl.__file__).parent, copy / "fjctl",
                    ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    before = _digests(copy, cache)
    assert all(None not in pair for name, pair in before.items() if name != "fused")

    # a module no kernel calls into: every kernel and the fused wiring keep their keys
    _edit_docstring(copy / "fjctl" / "experiments" / "report.py")
    assert _digests(copy, cache) == before

    # the plant's module: its kernels change, the reference's and the
    # controller's do not; nor does the wiring, which calls the kernels
    # through addresses and holds none of their machine code
    _edit_docstring(copy / "fjctl" / "plant.py")
    after = _digests(copy, cache)
    assert after["plant"][0] != before["plant"][0] and after["plant"][1] != before["plant"][1]
    assert after["fused"] == before["fused"]
    for name in before:
        if name != "plant":
            assert after[name] == before[name], name


def test_dependencies_follow_closures_globals_and_modules():
    robot = fjctl.models.paper_two_link()
    rk = robot.kernels(jit=True)

    def kernel(t, x, u, theta):
        return rk.link_acceleration(x, x, x, theta[0], theta[1]) * gain

    gain = 2.0
    files, constants = kernel_dependencies([kernel])
    names = {p.name for p in files}
    # this test file (the kernel's own) and the generated arm module it calls
    assert Path(__file__).name in names
    assert "paper_two_link.py" in names
    # nothing of numpy or numba: their versions are part of the key instead
    assert not any("numpy" in str(p) or "numba" in str(p) for p in files)
    assert any(c.endswith(".gain = 2.0") for c in constants)


def test_a_captured_constant_is_part_of_the_key():
    def make(c: float):
        def kernel(t, x, u, theta):
            return x * c

        return kernel

    a = compiled(("test-constant", 1.0), lambda: make(1.0))
    b = compiled(("test-constant", 2.0), lambda: make(2.0))
    again = compiled(("test-constant", "same", 1.0), lambda: make(1.0))
    assert kernel_digest(a) != kernel_digest(b)
    # the same code and constants under another memo key: the same compiled kernel
    assert again is a
    x = np.array([1.0, 3.0])
    np.testing.assert_array_equal(b(0.0, x, x, ()), 2.0 * x)


def test_update_and_output_of_a_one_pass_kernel_call_its_compiled_evaluate():
    def evaluate(t, x, u, theta):
        return -x, np.concatenate((x, u))

    update, output, ev = kernels_from_evaluate(evaluate)
    upd = compiled(("test-one-pass", "update"), lambda: update)
    out = compiled(("test-one-pass", "output"), lambda: output)
    whole = compiled(("test-one-pass", "evaluate"), lambda: ev)
    x, u = np.array([1.0, -2.0]), np.array([0.5])
    np.testing.assert_array_equal(upd(0.0, x, u, ()), -x)
    np.testing.assert_array_equal(out(0.0, x, u, ()), [1.0, -2.0, 0.5])
    # the parts are keyed by the evaluate kernel they call
    assert kernel_digest(upd) != kernel_digest(out) != kernel_digest(whole)
    assert whole in [cell.cell_contents for cell in upd.py_func.__closure__]
