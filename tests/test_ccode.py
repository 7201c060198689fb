"""The C twin of every robot model against its generated Python module.

Every function of a model's C source (:data:`fjctl._c_interface.C_INTERFACE`)
is called through an exported wrapper and compared with the function of the
same name in the Python module, at seeded random states and inputs, for the
nominal robot and a perturbed one (scaled ``M``, ``C``, ``G``; other ``K``,
``J``).  The two evaluate the same expressions in the same order (same
``cse``, same summation order, same elimination), so they agree to a few
ulps; the tolerance is relative to the size of each result.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose, assert_array_equal

import fjctl
from fjctl import _twins, derive
from fjctl._c_interface import C_INTERFACE, c_parameters
from fjctl.ccore import CompilerError, build_library, find_compiler, model_c_source
from fjctl.ccore.models import build_model_library, export_source
from fjctl.symbolic import BUILTIN_ARMS, inputs_hash, planar_arm_symbolic
from fjctl.symbolic.ccode import c_prefix, generate_c_source, size_macro

N_STATES = 20
RTOL = 1e-12
#: atol = ATOL_FACTOR * max |expected|: guards entries that cancel to ~0.
ATOL_FACTOR = 1e-12
WARNINGS = ("-Wall", "-Wextra", "-Wpedantic", "-Werror")

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def _custom_robot(name: str = "c_twin_custom"):
    q = sp.symbols("q0:2", real=True)
    dq = sp.symbols("dq0:2", real=True)
    m, length, g = sp.symbols("m ell g", positive=True)
    M = sp.Matrix([[m * length**2 * (2 + sp.cos(q[1])), length * sp.cos(q[1])],
                   [length * sp.cos(q[1]), m + 1]])
    G = sp.Matrix([m * g * length * sp.sin(q[0]), g * sp.sin(q[0] + q[1]) / 3])
    return fjctl.models.custom_robot(M, G, q, dq, K=[800.0, 500.0], J=[0.05, 0.02],
                                     parameters={m: 1.7, length: 0.6, g: 9.81},
                                     name=name)


ROBOTS = {
    "paper_two_link": lambda: fjctl.models.paper_two_link(),
    "paper_two_link_payload": lambda: fjctl.models.paper_two_link_payload(1.5),
    "planar_2": lambda: fjctl.models.planar_arm([2.0, 1.2], [0.8, 0.6]),
    "planar_3": lambda: fjctl.models.three_link_arm(),
    # derived at run time (n = 1 is not built in), and a custom M, C, G
    "planar_1": lambda: fjctl.models.planar_arm([1.5], [0.7], gravity=9.0),
    "custom": _custom_robot,
    # a Newton-Euler arm from URDF, with its coriolis_vector piece
    "urdf_3": lambda: _urdf_robot(),
}


def _urdf_robot():
    from test_urdf import _planar_urdf

    from fjctl.urdf import from_urdf

    return from_urdf(_planar_urdf([2.0, 1.5, 1.0], [0.8, 0.6, 0.4], [0.3, 0.25, 0.2],
                                  [0.05, 0.03, 0.02]), stiffness=[3e3, 2e3, 1e3],
                     motor_inertia=[0.1, 0.08, 0.05], name="ccode_urdf_3")


def perturb(robot):
    """The robot with scaled M, C, G and other (non-uniform) K and J."""
    n = robot.n
    return robot.perturbed(1.2, 0.9, 1.1).with_joints(
        K=robot.K * np.linspace(0.5, 1.5, n), J=robot.J * np.linspace(1.3, 0.7, n))


# -- calling the C ----------------------------------------------------------------


def _length(expr: str, n: int, n_par: int, m: int) -> int:
    """Value of a length of the interface table: a product such as ``16*n*n``."""
    values = {"n": n, "np": n_par, "m": m}
    return int(np.prod([values[f] if f in values else int(f) for f in expr.split("*")]))


def _pointer(ffi, ctype: str, array: np.ndarray):
    if array.size == 0:
        return ffi.NULL
    return ffi.from_buffer("int[]" if "int" in ctype else "double[]", array)


#: Arguments a function overwrites in place (every other non-const one is an output).
IN_PLACE = {("lu_factor_in_place", "a"), ("lu_solve_columns_in_place", "b"),
            ("solve_owned", "a"), ("inverse_owned", "a")}


def _is_input(name: str, ctype: str, arg: str) -> bool:
    return ctype.startswith("const") or (name, arg) in IN_PLACE


def call_c(lib, ffi, symbol: str, name: str, inputs: dict, n: int, n_par: int):
    """Call the exported ``symbol`` (the wrapper of ``name``) with ``inputs``.

    Returns every non-const array argument after the call (the outputs, and
    the arrays a function overwrites in place), by argument name.
    """
    m = int(inputs.get("m", n))
    args, written = [], {}
    for ctype, arg, length in C_INTERFACE[name]:
        if ctype == "int":
            args.append(m)
            continue
        size = _length(length, n, n_par, m)
        dtype = np.intc if "int" in ctype else np.float64
        if _is_input(name, ctype, arg):
            array = np.array(inputs[arg], dtype=dtype).ravel().copy()
            assert array.size == size, (name, arg, array.size, size)
        else:
            # NaN-filled outputs: an entry the C never writes cannot pass.
            array = np.full(size, -1 if dtype is np.intc else np.nan, dtype=dtype)
        if not ctype.startswith("const"):
            written[arg] = array
        args.append(_pointer(ffi, ctype, array))
    getattr(lib, symbol)(*args)
    return written


def call_python(module, name: str, inputs: dict):
    """The Python kernel ``name`` on copies of ``inputs``; returns outputs by C name."""
    py_args = {arg: np.array(inputs[arg], copy=True) for ctype, arg, _ in C_INTERFACE[name]
               if ctype != "int" and _is_input(name, ctype, arg)}
    result = getattr(module, name)(*py_args.values())
    if name == "lu_factor_in_place":
        return {"a": py_args["a"], "piv": result}
    if name == "lu_factor":
        return {"lu": result[0], "piv": result[1]}
    if name == "lu_solve_columns_in_place":
        return {"b": result}
    if name == "link_acceleration_partials":
        return dict(zip(("out_q", "out_dq", "out_m"), result, strict=True))
    out = {"out": np.asarray(result, dtype=float)}
    if name in ("solve_owned", "inverse_owned"):
        out["a"] = py_args["a"]  # overwritten with its LU factors
    return out


def random_inputs(robot, rng: np.random.Generator) -> dict:
    """Every argument any function takes, at one random state of ``robot``."""
    n = robot.n
    p, k, j, scale = robot.kernel_args
    q = rng.uniform(-np.pi, np.pi, n)
    dq = rng.uniform(-3.0, 3.0, n)
    z = rng.uniform(-40.0, 40.0, n)
    theta = rng.uniform(-np.pi, np.pi, n)
    dtheta = rng.uniform(-3.0, 3.0, n)
    a = rng.normal(size=(n, n)) + 0.1 * np.eye(n)  # pivoting is exercised for n > 1
    lu, piv = robot.module.lu_factor(a)
    return {
        "q": q, "dq": dq, "a": a, "ddq": rng.uniform(-10.0, 10.0, n), "z": z,
        "u": rng.uniform(-20.0, 20.0, n), "u_s": rng.uniform(-20.0, 20.0, n),
        "p": p, "k": k, "j": j, "scale": scale,
        "b": rng.normal(size=n), "lu": lu, "piv": piv, "x_vec": rng.normal(size=n),
        # [q, dq, theta, dtheta] or [Z, dZ, theta, dtheta]: both read from x
        "x_conventional": np.concatenate([q, dq, q - z / k, dtheta]),
        "x_new": np.concatenate([z, rng.uniform(-300.0, 300.0, n), theta, dtheta]),
    }


def inputs_for(name: str, state: dict, rng: np.random.Generator) -> dict:
    inputs = dict(state)
    if name == "matvec":
        inputs["x"] = state["x_vec"]
    elif name.startswith(("dynamics_", "jacobian_")):
        inputs["x"] = state["x_conventional" if name.endswith("conventional") else "x_new"]
    if name == "d_mass_a_dq":
        inputs["a"] = state["ddq"]
    if name == "lu_solve_columns_in_place":
        m = 3  # a right-hand side of another width than n
        inputs["m"] = m
        inputs["b"] = rng.normal(size=(len(state["q"]), m))
    return inputs


def compare_robot(robot, library, model, seed: int, n_states: int = N_STATES) -> int:
    """Compare every C function of ``model`` with the Python module; returns the count."""
    rng = np.random.default_rng(seed)
    n, n_par = robot.n, len(robot.parameters)
    checked = 0
    for _ in range(n_states):
        state = random_inputs(robot, rng)
        for name in model.functions:
            inputs = inputs_for(name, state, rng)
            got = call_c(library.lib, library.ffi, f"export_{model.prefix}{name}", name,
                         inputs, n, n_par)
            expected = call_python(robot.module, name, inputs)
            assert set(expected) == set(got), name
            for arg, value in expected.items():
                value = np.asarray(value).ravel()
                if arg == "piv":
                    assert_array_equal(got[arg], value, err_msg=name)
                    continue
                scale = float(np.max(np.abs(value))) if value.size else 0.0
                assert_allclose(got[arg], value, rtol=RTOL, atol=ATOL_FACTOR * scale,
                                err_msg=f"{model.prefix}{name} ({arg})")
            checked += 1
    return checked


# -- tests ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robots():
    return {name: make() for name, make in ROBOTS.items()}


@pytest.mark.parametrize("variant", ["nominal", "perturbed"])
@pytest.mark.parametrize("name", list(ROBOTS))
def test_c_twin_matches_python_module(robots, name, variant):
    robot = robots[name]
    if variant == "perturbed":
        robot = perturb(robot)
        assert not np.allclose(robot.scale, 1.0)
    model = model_c_source(robot)
    assert model.n == robot.n
    assert model.n_parameters == len(robot.parameters)
    library = build_model_library(model)
    checked = compare_robot(robot, library, model, seed=20220513 + robot.n)
    # every function of the interface, potential_energy where the model has one and
    # coriolis_vector where it has one (a Newton-Euler arm)
    expected_functions = (len(C_INTERFACE) - (0 if robot.module.HAS_POTENTIAL else 1)
                          - (0 if hasattr(robot.module, "coriolis_vector") else 1))
    assert checked == N_STATES * expected_functions


def test_sources_compile_without_warnings(robots):
    """All model sources in one translation unit: -Wall -Wextra -Wpedantic -Werror.

    The wrappers call every static function, so -Wunused-function is on too
    (a function the interface forgot would fail the build).  Pasting the
    models together also checks that their names do not collide.
    """
    models = [model_c_source(robot) for robot in robots.values()]
    assert len({m.prefix for m in models}) == len(models)
    parts, cdefs = [], []
    for model in models:
        wrappers, cdef = export_source(model)
        parts += [model.source, wrappers]
        cdefs.append(cdef)
    library = build_library("\n".join(parts), "\n".join(cdefs), name="c-twin-warnings",
                            extra_flags=WARNINGS)
    for model in models:
        for name in model.functions:
            assert hasattr(library.lib, f"export_{model.prefix}{name}")


def test_warnings_are_errors_in_that_build():
    """The flags of the test above do reject a warning (an unused static function)."""
    with pytest.raises(CompilerError, match="unused"):
        build_library("static void f(void) {}\nint g(void);\nint g(void) { return 1; }\n",
                      "int g(void);", name="c-twin-warning-probe", extra_flags=WARNINGS)


@pytest.mark.parametrize("name", derive.BUILTIN_MODELS)
def test_committed_c_is_fresh(name):
    path = derive.generated_c_path(name)
    text = path.read_text()
    arm = BUILTIN_ARMS[name]()
    assert derive.read_header_hash(path) == inputs_hash(arm)
    assert derive.read_header_hash(derive.generated_path(name)) == inputs_hash(arm)
    header = "\n".join(text.splitlines()[:8])
    assert "DO NOT EDIT" in header
    assert f"// sympy {sp.__version__}; codegen version " in header
    assert f"#define {size_macro(c_prefix(name))} {arm.n}\n" in text
    assert derive.check_builtin(name)[0]
    # the committed text is what the generator prints today (same SymPy)
    assert text == generate_c_source(arm)


def test_check_builtin_compares_the_c_with_a_fresh_derivation(tmp_path, monkeypatch):
    """A hand edit that keeps the header (one coefficient, 9.77 -> 9.78) is caught."""
    fresh, message = derive.check_builtin("paper_two_link")
    assert fresh, message
    assert "C matches a fresh derivation" in message
    committed = derive.generated_c_path("paper_two_link").read_text()
    assert committed.count("9.77") == 1
    edited = tmp_path / "paper_two_link.c"
    edited.write_text(committed.replace("9.77", "9.78"))
    monkeypatch.setattr(derive, "generated_c_path", lambda name: edited)
    assert derive.check_builtin("paper_two_link", numeric=False)[0]
    fresh, message = derive.check_builtin("paper_two_link")
    assert not fresh
    assert "differs from a fresh derivation" in message and "mass_matrix" in message


def test_model_source_of_builtin_and_its_interface():
    robot = fjctl.models.planar_arm([1.0, 1.0], [0.5, 0.5])
    model = model_c_source(robot)
    assert model.path == derive.generated_c_path("planar_2")
    assert model.prefix == "fj_planar_2_"
    assert model_c_source(robot.module) == model
    for name in model.functions:
        args = c_parameters(name)
        assert f"static void fj_planar_2_{name}({args})" in re.sub(r"\s+", " ", model.source)
    with pytest.raises(TypeError, match="FlexibleJointRobot"):
        model_c_source("planar_2")


def test_derived_robot_writes_its_c_beside_its_module(cache_dir, monkeypatch):
    robot = _custom_robot("c_twin_derived")
    py_path = Path(robot.module.__file__)
    c_path = py_path.with_suffix(".c")
    assert py_path.parent == cache_dir and c_path.exists()
    digest = robot.module.INPUTS_SHA256
    assert derive.read_header_hash(c_path) == digest
    model = model_c_source(robot)
    assert model.path == c_path
    # the prefix of a derived model carries its digest: models of one name
    # (two "custom" robots) can share a translation unit
    assert model.prefix == c_prefix("c_twin_derived", digest[:16])
    # a cache written before the C twin existed: generated when asked for
    c_path.unlink()
    assert model_c_source(robot) == model
    # a planar arm is derived again from its n, even in a process that
    # only loaded its module (an unpickled robot)
    planar = fjctl.models.planar_arm([1.0], [0.5])
    planar_c = Path(planar.module.__file__).with_suffix(".c")
    expected = model_c_source(planar)
    planar_c.unlink()
    monkeypatch.setattr(_twins, "_BUILDERS", {})
    assert model_c_source(planar) == expected


def test_missing_c_that_cannot_be_derived_is_a_clear_error(cache_dir, monkeypatch):
    robot = _custom_robot("c_twin_lost")
    c_path = Path(robot.module.__file__).with_suffix(".c")
    c_path.unlink()
    monkeypatch.setattr(_twins, "_BUILDERS", {})  # as in a process that unpickled it
    with pytest.raises(FileNotFoundError, match="is missing; construct the robot again"):
        model_c_source(robot)
    c_path.write_text("// inputs-sha256: " + "0" * 64 + "\n")
    with pytest.raises(FileNotFoundError, match="is stale"):
        model_c_source(robot)
    # a built-in module is never rewritten at run time: its C is committed
    builtin = types.ModuleType("fjctl._generated.paper_two_link")
    builtin.__file__ = str(cache_dir / "paper_two_link.py")
    for attr in ("MODEL_NAME", "N", "PARAMETERS", "INPUTS_SHA256", "HAS_POTENTIAL"):
        setattr(builtin, attr, getattr(fjctl.models.paper_two_link().module, attr))
    with pytest.raises(FileNotFoundError, match="regenerate it with: fjctl derive paper_two_link"):
        model_c_source(builtin)


def test_generated_c_of_planar_1_has_no_pow_and_double_literals():
    source = generate_c_source(planar_arm_symbolic(1))
    body = source.split("#define", 1)[1]
    assert "pow(" not in body
    assert "M_PI" not in body
    # no integer literal can meet another in a division
    assert not re.search(r"(?<![\w.])\d+\s*/\s*\d+(?![\w.])", body)


_SANITIZED_RUN = """
import sys
sys.path.insert(0, {tests!r})
import test_ccode as t
from fjctl.ccore import build_library, model_c_source
from fjctl.ccore.models import build_model_library
if sys.argv[1] == "probe-address":
    # a heap-buffer overflow, built with ASan alone, so that ASan reports it
    lib = build_library(
        "#include <stdlib.h>\\nvoid probe(double *o);\\n"
        "void probe(double *o) {{ double *a = malloc(2 * sizeof(double)); volatile int i = 2;"
        " a[i] = 1.0; o[0] = a[0]; free(a); }}",
        "void probe(double *o);", name="asan-probe", extra_flags=t.SANITIZE[:1] + ("-g",)).lib
    import cffi
    lib.probe(cffi.FFI().new("double[1]"))
    raise SystemExit(0)
if sys.argv[1] == "probe-undefined":
    lib = build_library("int probe(int x);\\nint probe(int x) {{ return x + 1; }}",
                        "int probe(int x);", name="ubsan-probe", extra_flags=t.SANITIZE).lib
    lib.probe(2147483647)
    raise SystemExit(0)
total = 0
for name, make in t.ROBOTS.items():
    for robot in (make(), t.perturb(make())):
        model = model_c_source(robot)
        library = build_model_library(model, extra_flags=t.SANITIZE)
        total += t.compare_robot(robot, library, model, seed=7, n_states=5)
print("checked", total)
"""

SANITIZE = ("-fsanitize=address", "-fsanitize=undefined", "-fno-sanitize-recover=all",
            "-fno-omit-frame-pointer", "-g")


@pytest.mark.slow
def test_c_twin_under_address_and_undefined_sanitizers(tmp_path):
    """The comparison of every model, built with -fsanitize=address,undefined.

    A child process: the ASan runtime (and libstdc++, whose C++ exceptions
    ASan intercepts) must be loaded before Python (LD_PRELOAD); any report
    aborts it (no recovery).  Two probes, an out-of-bounds write and a
    signed overflow, check that reports do fire in this set-up.
    """
    compiler = find_compiler()
    assert compiler is not None

    def runtime(name: str) -> str:
        return subprocess.run([*compiler.command, f"-print-file-name={name}"],
                              capture_output=True, text=True, check=True).stdout.strip()

    preload = [runtime("libasan.so"), runtime("libstdc++.so")]
    if not os.path.isabs(preload[0]):
        pytest.skip(f"{compiler.command[0]} has no shared ASan runtime")
    env = dict(os.environ, LD_PRELOAD=" ".join(p for p in preload if os.path.isabs(p)),
               FJCTL_CACHE_DIR=str(tmp_path), ASAN_OPTIONS="detect_leaks=0",
               UBSAN_OPTIONS="print_stacktrace=1")
    script = _SANITIZED_RUN.format(tests=str(Path(__file__).parent))

    def run(mode: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", script, mode], capture_output=True,
                              text=True, env=env, timeout=900, check=False)

    # the set-up does report: an out-of-bounds write, a signed overflow
    probe = run("probe-address")
    assert probe.returncode != 0 and "heap-buffer-overflow" in probe.stderr, probe.stderr[-2000:]
    probe = run("probe-undefined")
    assert probe.returncode != 0 and "signed integer overflow" in probe.stderr, probe.stderr[-2000:]
    done = run("compare")
    assert done.returncode == 0, done.stderr[-4000:]
    assert "AddressSanitizer" not in done.stderr
    assert "runtime error" not in done.stderr
    match = re.search(r"checked (\d+)", done.stdout)
    # 6 robots x (nominal, perturbed) x 5 states x every function
    assert match is not None and int(match.group(1)) >= 6 * 2 * 5 * (len(C_INTERFACE) - 1)
