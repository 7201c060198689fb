"""The "Writing a block" page does what it says.

* The documented patch that adds a gain to the fast law (``docs/add_a_gain.diff``)
  is three edits in two files, applies to this source tree, and gives a block
  with the new parameter whose C evaluation equals the interpreted one and
  whose torque changes by exactly ``K_s s_f`` (the term the patch adds).
* The page's Python code blocks run, and their own assertions hold.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "writing_blocks.rst"
PATCH = ROOT / "docs" / "add_a_gain.diff"

# Runs in a child process on the patched copy of the package.
_CHECK_PATCHED = r"""
import numpy as np
import fjctl
from fjctl.fused import fuse

robot = fjctl.models.paper_two_link()
controller = fjctl.smc_controller(robot, rbf=True)
assert "smc.K_s" in controller.params, sorted(controller.params)
assert np.array_equal(controller.params["smc.K_s"], np.zeros(robot.n)), "default 0"
block = controller.block
rng = np.random.default_rng(7)
x = rng.normal(size=controller.nstates) * 0.1
u = rng.normal(size=controller.ninputs) * 0.1
plain = block.output(0.0, x, u, block.pack({}))
gain = np.array([3.0, 5.0])
with_gain = block.output(0.0, x, u, block.pack({"smc.K_s": gain}))
n = robot.n
s_f = plain[4 * n : 5 * n]  # outputs u, u_s, u_f, s_s, s_f, ...
# only u and u_f change, by K_s s_f
np.testing.assert_allclose(with_gain[:n] - plain[:n], gain * s_f, rtol=1e-12, atol=1e-15)
np.testing.assert_allclose(with_gain[2 * n : 3 * n] - plain[2 * n : 3 * n], gain * s_f,
                           rtol=1e-12, atol=1e-15)
np.testing.assert_array_equal(with_gain[n : 2 * n], plain[n : 2 * n])
# the C law reads the same field: the compiled loop equals the interpreted one
loop = fjctl.closed_loop(robot, controller)
fused = fuse(loop)
for scale in (0.0, 0.01, 0.1):
    state = fjctl.closedloop.closed_loop_x0(loop) + scale * rng.normal(size=loop.nstates)
    for params in ({}, {"smc.K_s": gain}):
        cmp = fused.compare(0.01, state, params)
        assert cmp.max_error <= 1e-12, (params, cmp.max_error)
print("ok")
"""


def _hunks(patch: str) -> tuple[set[str], int]:
    files = set(re.findall(r"^\+\+\+ b/(\S+)", patch, flags=re.M))
    return files, len(re.findall(r"^@@ ", patch, flags=re.M))


def test_adding_a_gain_is_three_edits_in_two_files(tmp_path):
    git = shutil.which("git")
    if git is None:
        pytest.fail("git is needed to apply docs/add_a_gain.diff (git apply)")
    patch = PATCH.read_text()
    files, hunks = _hunks(patch)
    assert files == {"fjctl/laws.py", "fjctl/ccore/emitters.py"} and hunks == 3
    assert "add_a_gain.diff" in PAGE.read_text()
    shutil.copytree(ROOT / "fjctl", tmp_path / "fjctl",
                    ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run([git, "apply", str(PATCH)], cwd=tmp_path, check=True)
    env = dict(os.environ, PYTHONPATH=str(tmp_path), FJCTL_CACHE_DIR=str(tmp_path / "cache"))
    done = subprocess.run([sys.executable, "-c", _CHECK_PATCHED], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-3000:]


def _python_blocks(text: str) -> list[str]:
    blocks = []
    for match in re.finditer(r"^\.\. code-block:: python\n\n((?:(?:   .*)?\n)+)", text, flags=re.M):
        blocks.append(textwrap.dedent(match.group(1)))
    return blocks


def test_the_page_examples_run():
    blocks = _python_blocks(PAGE.read_text())
    assert len(blocks) >= 2
    namespace: dict = {}
    for code in blocks:
        exec(compile(code, str(PAGE), "exec"), namespace)  # noqa: S102 - our own docs
