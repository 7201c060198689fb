"""The committed generated modules: correct, fresh, and free of SymPy at run time.

Correctness is checked the way DESIGN.md asks for: not by a byte diff (``cse``
output changes between SymPy versions) but numerically, against a fresh
SymPy derivation lambdified independently of the code generator, and by the
inputs hash recorded in each file's header.
"""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose

from fjctl import derive
from fjctl.symbolic import BUILTIN_ARMS, custom_arm, inputs_hash
from fjctl.symbolic import codegen as codegen_module

REPO_ROOT = Path(__file__).resolve().parents[1]
N_STATES = 20
# Generated code and lambdify evaluate the same expressions in a different
# order (cse, float literals), so they agree to a few ulps, not bit for bit.
RTOL = 1e-12
GENERATED_PIECES = (
    "mass_matrix",
    "coriolis_matrix",
    "gravity",
    "d_gravity_dq",
    "d_mass_a_dq",
    "d_coriolis_dq",
    "d_coriolis_ddq",
    "potential_energy",
)


def random_parameters(arm, rng: np.random.Generator) -> np.ndarray:
    """Physical-looking values for a planar arm's ``(m.., l.., lc.., I.., g)``."""
    values = []
    lengths = {}
    for sym in arm.parameters:
        name = str(sym)
        if name.startswith("m"):
            values.append(rng.uniform(0.5, 5.0))
        elif name.startswith("lc"):
            values.append(rng.uniform(0.1, 0.9) * lengths[name[2:]])
        elif name.startswith("l"):
            lengths[name[1:]] = rng.uniform(0.2, 1.0)
            values.append(lengths[name[1:]])
        elif name.startswith("I"):
            values.append(rng.uniform(0.01, 0.5))
        elif name == "g":
            values.append(rng.uniform(9.0, 10.0))
        else:  # pragma: no cover - a new parameter kind needs a sampler
            raise AssertionError(f"no sampler for parameter {name}")
    return np.array(values)


def reference_pieces(arm):
    """Fresh SymPy expressions for every generated function, lambdified.

    The derivatives are formed here from ``arm.M``, ``arm.C``, ``arm.G``
    (not taken from the code generator) so that a wrong derivative in the
    generator shows up as a mismatch.
    """
    n = arm.n
    q, dq = sp.Matrix(arm.q), sp.Matrix(arm.dq)
    a = sp.Matrix(sp.symbols(f"acc0:{n}", real=True))
    Cdq = arm.C * dq
    exprs = {
        "mass_matrix": arm.M,
        "coriolis_matrix": arm.C,
        "gravity": arm.G,
        "d_gravity_dq": arm.G.jacobian(q),
        "d_mass_a_dq": (arm.M * a).jacobian(q),
        "d_coriolis_dq": Cdq.jacobian(q),
        "d_coriolis_ddq": Cdq.jacobian(dq),
    }
    if arm.V is not None:
        exprs["potential_energy"] = arm.V
    signature = [list(q), list(dq), list(a), list(arm.parameters)]
    return {name: sp.lambdify(signature, expr, modules="numpy") for name, expr in exprs.items()}


def generated_call(module, name, q, dq, a, p):
    f = getattr(module, name)
    if name in ("mass_matrix", "gravity", "d_gravity_dq", "potential_energy"):
        return f(q, p)
    if name == "d_mass_a_dq":
        return f(q, a, p)
    return f(q, dq, p)


@pytest.mark.parametrize("name", derive.BUILTIN_MODELS)
def test_generated_code_matches_fresh_sympy_derivation(name):
    arm = BUILTIN_ARMS[name]()
    module = derive.load_generated(name)
    assert module.N == arm.n
    assert module.PARAMETERS == tuple(str(s) for s in arm.parameters)
    assert module.HAS_POTENTIAL == (arm.V is not None)
    reference = reference_pieces(arm)
    # every arm-specific piece the code generator emits is checked here; the
    # composition kernels appended to it are checked in test_robot.py
    assert set(reference) == set(GENERATED_PIECES[: 8 if arm.V is not None else 7])
    for piece in reference:
        assert callable(getattr(module, piece))
    rng = np.random.default_rng(20220513 + arm.n)
    n = arm.n
    for _ in range(N_STATES):
        p = random_parameters(arm, rng) if arm.parameters else np.zeros(0)
        q = rng.uniform(-np.pi, np.pi, n)
        dq = rng.uniform(-3.0, 3.0, n)
        a = rng.uniform(-10.0, 10.0, n)
        for piece, ref_fn in reference.items():
            expected = np.array(ref_fn(q, dq, a, p), dtype=float)
            got = np.asarray(generated_call(module, piece, q, dq, a, p), dtype=float)
            expected = expected.reshape(got.shape)
            # atol only guards entries that cancel to ~0 (e.g. M01 - M11 terms)
            scale = max(1.0, float(np.max(np.abs(expected))))
            assert_allclose(got, expected, rtol=RTOL, atol=1e-13 * scale, err_msg=f"{name}.{piece}")


# -- freshness -----------------------------------------------------------------


@pytest.mark.parametrize("name", derive.BUILTIN_MODELS)
def test_builtin_is_fresh_and_header_records_its_inputs(name):
    fresh, message = derive.check_builtin(name)
    assert fresh is True, message
    path = derive.generated_path(name)
    expected = inputs_hash(BUILTIN_ARMS[name]())
    assert derive.read_header_hash(path) == expected
    header = "\n".join(path.read_text().splitlines()[:6])
    assert "DO NOT EDIT" in header
    match = re.search(r"^# sympy (\d+\.\d+(?:\.\d+)?\S*); codegen version (\S+)$", header, re.M)
    assert match is not None, header
    module = derive.load_generated(name)
    assert match.group(1) == module.SYMPY_VERSION
    assert match.group(2) == module.CODEGEN_VERSION == codegen_module.CODEGEN_VERSION
    assert module.INPUTS_SHA256 == expected


def test_altered_inputs_change_the_hash(monkeypatch):
    """Staleness is detectable: any change to the derivation's inputs moves the hash."""
    arm = BUILTIN_ARMS["paper_two_link"]()
    base = inputs_hash(arm)
    assert inputs_hash(dataclasses.replace(arm, spec=arm.spec + ";altered")) != base
    # a one-digit change of one printed coefficient (9.77 -> 9.78) is seen
    M = arm.M.subs(sp.Rational("9.77"), sp.Rational("9.78"))
    assert M != arm.M
    altered = custom_arm(M, arm.G, arm.q, arm.dq, arm.C, name="paper_two_link")
    assert inputs_hash(altered) != base
    # rebuilding the same model reproduces the same hash (the hash is deterministic)
    assert inputs_hash(BUILTIN_ARMS["paper_two_link"]()) == base
    # the planar models differ from each other and from the paper's
    hashes = {inputs_hash(BUILTIN_ARMS[k]()) for k in derive.BUILTIN_MODELS}
    assert len(hashes) == len(derive.BUILTIN_MODELS)
    # a new code-generator version invalidates every generated file
    import fjctl._specs as specs_module

    monkeypatch.setattr(specs_module, "CODEGEN_VERSION", "999")
    assert inputs_hash(arm) != base


def test_check_builtin_reports_stale_and_missing_files(tmp_path, monkeypatch):
    committed = derive.generated_path("planar_2").read_text()
    stale = tmp_path / "planar_2.py"
    stale.write_text(re.sub(r"(# inputs-sha256: )[0-9a-f]{64}", r"\g<1>" + "0" * 64, committed))
    monkeypatch.setattr(derive, "generated_path", lambda name: tmp_path / f"{name}.py")
    fresh, message = derive.check_builtin("planar_2")
    assert fresh is False
    assert "stale" in message
    fresh, message = derive.check_builtin("planar_3")  # no such file in tmp_path
    assert fresh is False
    assert "missing" in message
    headerless = tmp_path / "headerless.py"
    headerless.write_text("x = 1\n")
    assert derive.read_header_hash(headerless) is None


def test_unknown_builtin_is_rejected():
    with pytest.raises(ValueError, match="unknown built-in model 'nope'"):
        derive.load_generated("nope")
    with pytest.raises(ValueError, match="unknown built-in model 'nope'"):
        derive.regenerate_builtin("nope")


def test_runtime_never_imports_sympy():
    """Built-in robots run on the committed numpy code alone (DESIGN.md: "the
    runtime never imports sympy"); a fresh interpreter proves it."""
    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        import fjctl
        from fjctl import models

        robot = models.paper_two_link()
        x = np.linspace(0.1, 0.8, 8)
        u = np.array([1.0, -2.0])
        robot.dynamics(x, u)
        robot.dynamics(robot.conventional_to_new(x), u, "new")
        for state, form in [("conventional", "exact"), ("new", "exact"), ("new", "paper")]:
            robot.jacobian(x, u, state, form)
        robot.total_energy(x)
        robot.slow_manifold(x[:2], x[2:4], u)
        robot.perturbed(1.2, 1.2, 1.2).dynamics(x, u)
        models.three_link_arm().jacobian(np.zeros(12), np.zeros(3))
        models.planar_arm([1.0, 2.0], [0.5, 0.4]).dynamics(np.zeros(8), np.zeros(2))
        assert "sympy" not in sys.modules, sorted(m for m in sys.modules if "sympy" in m)[:5]
        print("ok")
        """
    )
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO_ROOT,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
