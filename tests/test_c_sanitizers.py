"""The compiled loops of the catalogue, built with AddressSanitizer and UBSan, run clean.

Every library fjctl compiles (the diagrams and the integrators) is built
with ``-fsanitize=address,undefined -fno-sanitize-recover=all`` through
``$FJCTL_CFLAGS``, in a fresh Python process with gcc's ASan runtime
preloaded, and every diagram of the catalogue (continuous and sampled, and
random ones) is simulated over a short horizon through :func:`fjctl.simulate`:
an out-of-bounds access, a use after free or undefined behaviour aborts the
process with the sanitizer's report.  Each run also checks the C path was
taken and that its trajectory equals the interpreted one: the link angles
within the integration tolerances (continuous), every state to round-off
(sampled).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

HERE = Path(__file__).resolve().parent

SCRIPT = textwrap.dedent(
    """
    import re
    import sys
    import numpy as np
    import fjctl
    from diagram_catalogue import CATALOGUE, TS, random_diagram

    cases = [(name, make) for name, make in sorted(CATALOGUE.items())]
    cases += [(f"random{s}", lambda s=s: random_diagram(s)) for s in range(3)]
    cases += [(f"random{s}_sampled", lambda s=s: random_diagram(s, dt=TS)) for s in range(3)]
    for name, make in cases:
        case = make()
        sampled = bool(case.diagram.dt)
        horizon = 0.005 if sampled else 0.02
        resp = fjctl.simulate(case.diagram, horizon, x0=case.x0, params=case.params)
        if resp.solver.get("backend") != "c":
            continue  # a loop with a Python block: nothing compiled to check
        plain = fjctl.simulate(case.diagram, horizon, x0=case.x0, params=case.params,
                               fused=False)
        if sampled:  # the same evaluations in the same order: round-off apart
            size = np.maximum(np.max(np.abs(plain.states), axis=1, keepdims=True), 1e-6)
            gap = float(np.max(np.abs(resp.states - plain.states) / size))
            limit = 1e-9
        else:  # BDF in C against python-control's RK45: the link angles, to the tolerances
            rows = [i for i, label in enumerate(resp.state_labels)
                    if re.fullmatch(r".*_q\\[\\d+\\]", label)]
            assert rows, (name, "no link angles among the states")
            q, q_plain = resp.states[rows], plain.states[rows]
            gap = float(np.max(np.abs(q - q_plain)) / max(float(np.max(np.abs(q_plain))), 1e-3))
            limit = 1e-3
        assert gap <= limit, (name, gap)
        print("ran", name, flush=True)
    print("ALL CLEAN")
    """
)


def _preload() -> str:
    """gcc's ASan runtime, and libstdc++ beside it (ASan must find the real
    ``__cxa_throw`` when a C++ extension of the process throws)."""
    gcc = shutil.which("gcc")
    assert gcc is not None, "the sanitizer run needs gcc (its libasan)"
    paths = []
    for library in ("libasan.so", "libstdc++.so"):
        path = subprocess.run([gcc, f"-print-file-name={library}"], capture_output=True,
                              text=True, check=True).stdout.strip()
        assert os.path.isabs(path), f"gcc has no {library} ({path!r})"
        paths.append(path)
    return " ".join(paths)


def test_catalogue_runs_clean_under_address_and_undefined_sanitizers(tmp_path):
    env = dict(os.environ)
    env.update(
        CC="gcc",
        FJCTL_CFLAGS="-fsanitize=address,undefined -fno-sanitize-recover=all "
                     "-fno-omit-frame-pointer -g",
        FJCTL_CACHE_DIR=str(tmp_path / "cache"),
        LD_PRELOAD=_preload(),
        # Python's own allocations are not ours to report; abort on the first error
        ASAN_OPTIONS="detect_leaks=0:abort_on_error=1",
        UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1",
        PYTHONPATH=os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")]),
        MPLBACKEND="Agg",
    )
    result = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                            text=True, timeout=3600, cwd=tmp_path)
    report = result.stdout[-3000:] + result.stderr[:6000]
    assert result.returncode == 0, report
    assert "ALL CLEAN" in result.stdout, report
    assert "runtime error" not in result.stderr, report
    assert result.stdout.count("ran ") >= 10, report
