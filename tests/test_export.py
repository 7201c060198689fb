"""The C99 export (fjctl.export): the exported unit against the Python blocks, in the loop."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

import fjctl
import fjctl.cli
from fjctl.baselines import smc_do_controller
from fjctl.ccore.compiler import find_compiler
from fjctl.closedloop import PerformanceWarning
from fjctl.ekf import ekf
from fjctl.export import ExportError, export_c, export_plant, exported_block, replay, to_single
from fjctl.reference import sinusoid
from fjctl.signals import disturbance_pulse, measurement_noise
from fjctl.smc import smc_controller

TS = 1e-4
HORIZON = 10.0
PAPER = fjctl.models.paper_two_link()
THREE = fjctl.models.three_link_arm()
#: The three-link arm's sampled loop needs a shorter period than 0.1 ms
#: (fjctl.digital.stability.sampling_limit: about 0.077 ms).
PERIOD = {PAPER.name: TS, THREE.name: 5e-5}
#: The plant's errors and the disturbance (link, motor torques, N m): the
#: paper's for its arm (Section 7).  The three-link arm's sampled EKF loop
#: loses the arm under those (and under a third of the pulse on the
#: nominal robot), so it runs on the nominal robot without the pulse: the
#: test is of the export, not of robustness.
PLANT_ERROR = {PAPER.name: 1.2, THREE.name: 1.0}
#: Seconds simulated: Section 7's 10 s for the paper's arm; 2 s (40,000
#: samples at its shorter period) for the three-link arm, whose loop has
#: no pulse to reach.
RUN = {PAPER.name: HORIZON, THREE.name: 2.0}
PULSE = {PAPER.name: (15.0, 5.0), THREE.name: (0.0, 0.0)}
STRICT = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror")


def _reference(n):
    """(74) for two joints; the same form, phase pi / (6 + i), for more (as example_main.c)."""
    return sinusoid(np.full(n, 1.0 / (5.0 * np.pi)), omega=5.0 * np.pi,
                    phase=[np.pi / (6.0 + i) for i in range(n)])


def _blocks(robot, kind, jacobian=("new", "paper")):
    dt = PERIOD[robot.name]
    if kind == "smc":
        controller = smc_controller(robot, dt=dt, rbf=False)
    elif kind == "smc_rbf_ekf_delay_quantised":
        # a one-sample computational delay and 2^-16 rad encoders
        controller = smc_controller(robot, dt=dt, delay=True,
                                    quantisation=np.full(robot.n, 2.0 * np.pi / 2**16))
    elif kind == "smc_do":
        controller = smc_do_controller(robot, dt=dt)
    else:
        controller = smc_controller(robot, dt=dt)
    estimator = ekf(robot, jacobian[0], jacobian[1], dt=dt) \
        if kind.startswith("smc_rbf_ekf") else None
    return controller, estimator


def _loop(robot, controller, estimator, noise=True):
    n, dt = robot.n, PERIOD[robot.name]
    error = PLANT_ERROR[robot.name]
    plant = fjctl.plant(robot.perturbed(error, error, error), dt=dt,
                        disturbance=disturbance_pulse(n, *PULSE[robot.name]))
    noise_block = measurement_noise(n, 1e-3, duration=HORIZON + 0.5, seed=0, dt=dt,
                                    rate=1.0 / dt) if noise else None
    return fjctl.closed_loop(robot, controller, plant=plant, estimator=estimator,
                             reference=_reference(n), noise=noise_block, dt=dt)


def _block_inputs(loop, resp, name):
    """Each sample's inputs of the block ``name``, rebuilt from the loop's recorded outputs."""
    outputs = np.asarray(resp.outputs)
    # which recorded output is each block output (closed_loop records each once)
    recorded = {int(np.flatnonzero(row)[0]): r for r, row in enumerate(loop.output_map)
                if np.count_nonzero(row) == 1 and row[np.flatnonzero(row)[0]] == 1}
    b = [s.name for s in loop.syslist].index(name)
    start = loop.input_offset[b]
    rows = []
    for i in range(loop.syslist[b].ninputs):
        weights = loop.connect_map[start + i]
        rows.append(sum(w * outputs[recorded[int(j)]] for j, w in
                        zip(np.flatnonzero(weights), weights[np.flatnonzero(weights)],
                            strict=True)))
    return np.array(rows).T


def _block_states(loop, resp, names):
    parts = []
    for name in names:
        b = [s.name for s in loop.syslist].index(name)
        start = loop.state_offset[b]
        parts.append(np.asarray(resp.states)[start:start + loop.syslist[b].nstates])
    return np.concatenate(parts).T


def _relative(a, b):
    """Largest difference per signal over its largest magnitude."""
    scale = np.maximum(np.max(np.abs(b), axis=0), 1e-300)
    return float(np.max(np.abs(a - b) / scale))


def _replay_against_loop(export, loop, resp, per_sample=False):
    """Feed the exported unit the loop's samples; its torques and states against the loop's.

    With ``per_sample``, each step starts from the loop's state of its
    sample: the controller and the filter wired without the plant are not
    stable by themselves (an observer-based controller need not be), so a
    replay that follows on amplifies the rounding differences of another
    implementation over a long run; one step per sample does not.
    """
    unit = export.unit
    names = [b.name for b in unit.blocks]
    ctrl = unit.blocks[0]
    ctrl_in = _block_inputs(loop, resp, ctrl.name)
    labels = list(ctrl.input_labels)
    R = ctrl_in[:, [labels.index(s.label) for s in unit.r]]
    sources = {s.label: (ctrl_in, labels) for s in unit.y if s.label in labels}
    if len(unit.blocks) > 1:
        est = unit.blocks[1]
        est_in = _block_inputs(loop, resp, est.name)
        for s in unit.y:
            if s.label in est.input_labels:
                sources[s.label] = (est_in, list(est.input_labels))
    Y = np.column_stack([sources[s.label][0][:, sources[s.label][1].index(s.label)]
                         for s in unit.y])
    library = export.load()
    assert library.init() == 0
    X_loop = _block_states(loop, resp, names)
    library.x = X_loop[0]
    U, X = replay(library, R, Y, X_loop if per_sample else None)
    u_loop = np.asarray(resp.outputs)[[list(loop.output_labels).index(f"u[{i}]")
                                       for i in range(len(unit.u))]].T
    return _relative(U, u_loop), _relative(X[:-1], X_loop[1:])


CASES = [
    (PAPER, "smc", ("new", "paper")),
    (PAPER, "smc_rbf", ("new", "paper")),
    (PAPER, "smc_rbf_ekf", ("new", "paper")),
    (PAPER, "smc_rbf_ekf", ("new", "exact")),
    (PAPER, "smc_rbf_ekf", ("conventional", "exact")),
    (PAPER, "smc_do", ("new", "paper")),
    (PAPER, "smc_rbf_ekf_delay_quantised", ("new", "paper")),
    (THREE, "smc", ("new", "paper")),
    (THREE, "smc_rbf", ("new", "paper")),
    (THREE, "smc_rbf_ekf", ("new", "paper")),
    (THREE, "smc_rbf_ekf", ("new", "exact")),
    (THREE, "smc_rbf_ekf", ("conventional", "exact")),
    (THREE, "smc_do", ("new", "paper")),
]


@pytest.mark.parametrize(("robot", "kind", "jacobian"), CASES,
                         ids=[f"{r.name}-{k}-{'-'.join(j)}" for r, k, j in CASES])
def test_processor_in_the_loop(tmp_path, robot, kind, jacobian):
    # The Section 7 scenario, 10 s at 0.1 ms with noise and the disturbance:
    # the exported step fed the loop's samples gives its torques to 1e-12
    # and its states to 1e-9, sample by sample (the C of the compiled
    # simulation is the interpreted blocks' twin, tests/test_c_sampled.py).
    controller, estimator = _blocks(robot, kind, jacobian)
    loop = _loop(robot, controller, estimator)
    resp = fjctl.simulate(loop, RUN[robot.name])
    export = export_c(controller, estimator=estimator, out=tmp_path, measure=False)
    torques, states = _replay_against_loop(export, loop, resp)
    assert torques < 1e-12
    assert states < 1e-9


def test_processor_in_the_loop_against_the_interpreted_blocks(tmp_path):
    # The same against the Python blocks stepped by python-control's calls.
    controller, estimator = _blocks(PAPER, "smc_rbf_ekf")
    loop = _loop(PAPER, controller, estimator)
    resp = fjctl.simulate(loop, 0.05, fused=False)
    assert resp.solver.get("backend") is None
    export = export_c(controller, estimator=estimator, out=tmp_path, measure=False)
    torques, states = _replay_against_loop(export, loop, resp, per_sample=True)
    assert torques < 1e-12
    # The filter's prediction integrates adaptively to rtol = 1e-8 (numpy
    # and C round differently, which may move a step) and the covariance
    # goes through expm (BLAS and loops): one step agrees to that tolerance.
    from fjctl.digital.ekf import DEFAULT_RTOL
    assert states < DEFAULT_RTOL


def test_exported_controller_in_a_python_control_loop(tmp_path):
    # The exported C as a python-control block in place of the controller
    # and the filter: the closed loop's trajectory equals the Python loop's.
    controller, estimator = _blocks(PAPER, "smc_rbf_ekf")
    loop = _loop(PAPER, controller, estimator)
    resp = fjctl.simulate(loop, 1.0)
    export = export_c(controller, estimator=estimator, out=tmp_path, measure=False)
    library = export.load()
    assert library.init() == 0
    block = exported_block(library, name="exported")
    X0 = _block_states(loop, resp, ["smc", "ekf"])[0]
    others = [s for s in loop.syslist if s.name not in ("smc", "ekf")]
    n = PAPER.n
    connections = [[f"exported.{s}[{i}]", f"reference.{s}[{i}]"]
                   for s in ("qd", "dqd", "ddqd") for i in range(n)]
    connections += [[f"exported.{m}[{i}]", f"plant.{s}[{i}]", f"noise.n_{s}[{i}]"]
                    for m, s in (("theta_m", "theta"), ("dtheta_m", "dtheta")) for i in range(n)]
    connections += [[f"plant.u[{i}]", f"exported.u[{i}]"] for i in range(n)]
    import control as ct
    pil = ct.interconnect([*others, block], connections=connections,
                          outlist=[f"plant.{s}[{i}]" for s in ("q", "theta") for i in range(n)],
                          dt=TS, check_unused=False)
    x0 = np.concatenate([_block_states(loop, resp, [s.name])[0] for s in others] + [X0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PerformanceWarning)  # the exported block is Python's
        out = fjctl.simulate(pil, 1.0, x0=x0)
    labels = list(loop.output_labels)
    python = np.asarray(resp.outputs)[[labels.index(f"{s}[{i}]") for s in ("q", "theta")
                                       for i in range(n)]]
    assert _relative(np.asarray(out.outputs).T, python.T) < 1e-9


def test_the_first_step_initializes_like_fjctl(tmp_path):
    # NAME_init sets the blocks' own x0; the first step sets the filter of
    # dh_s/dt at h_s(0) (and SMC+DO's observer at (M + J) dq(0)) as
    # fjctl.closedloop.closed_loop_x0 does.
    for kind in ("smc_rbf_ekf", "smc_do"):
        controller, estimator = _blocks(PAPER, kind)
        loop = _loop(PAPER, controller, estimator, noise=False)
        resp = fjctl.simulate(loop, 10 * TS)
        export = export_c(controller, estimator=estimator, out=tmp_path / kind, measure=False)
        library = export.load()
        assert library.init() == 0
        names = [b.name for b in export.unit.blocks]
        X_loop = _block_states(loop, resp, names)
        natural = library.x
        assert not np.allclose(natural, X_loop[0])  # the filter starts elsewhere in x0
        ctrl_in = _block_inputs(loop, resp, names[0])
        labels = list(controller.input_labels)
        R = ctrl_in[:, [labels.index(s.label) for s in export.unit.r]]
        Y = (_block_inputs(loop, resp, names[1])[:, :4] if estimator is not None
             else ctrl_in[:, [labels.index(s.label) for s in export.unit.y]])
        U, X = replay(library, R, Y)
        u_loop = np.asarray(resp.outputs)[[list(loop.output_labels).index(f"u[{i}]")
                                           for i in range(2)]].T
        assert _relative(U, u_loop) < 1e-12
        assert _relative(X[:-1], X_loop[1:]) < 1e-9


@pytest.fixture(scope="module")
def pure_c_export(tmp_path_factory):
    """The paper's SMC+RBF+EKF with the perturbed plant exported beside it."""
    controller, estimator = _blocks(PAPER, "smc_rbf_ekf")
    out = tmp_path_factory.mktemp("pure_c")
    plant = fjctl.plant(PAPER.perturbed(1.2, 1.2, 1.2), dt=TS,
                        disturbance=disturbance_pulse(PAPER.n))
    export = export_c(controller, estimator=estimator, out=out, plant=plant)
    return export, controller, estimator, plant


def _compile(export, compiler_command, flags, out_name="example"):
    d = export.directory
    files = [d / "example_main.c", d / f"{export.name}.c"]
    if export.plant is not None:
        files.append(d / f"{export.plant.name}.c")
    exe = d / out_name
    done = subprocess.run([*compiler_command, *flags, f"-I{d}", *map(str, files), "-o", str(exe),
                           "-lm"], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    return exe


def test_pure_c_loop_reproduces_simulate(pure_c_export):
    # example_main.c: plant + controller + EKF + reference in C alone, no
    # Python, against fjctl.simulate of the same loop, to 1e-9 over 10 s.
    export, controller, estimator, plant = pure_c_export
    compiler = find_compiler()
    exe = _compile(export, compiler.command, STRICT)
    done = subprocess.run([str(exe), str(HORIZON), "10"], capture_output=True, text=True,
                          check=True)
    lines = done.stdout.strip().splitlines()
    header = lines[0].split(",")
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    loop = fjctl.closed_loop(PAPER, controller, plant=plant, estimator=estimator,
                             reference=_reference(PAPER.n), dt=TS)
    resp = fjctl.simulate(loop, HORIZON)
    labels = list(loop.output_labels)
    python = np.asarray(resp.outputs)[[labels.index(h) for h in header[1:]]][:, ::10].T
    assert data[:, 1:].shape == python.shape
    assert np.allclose(data[:, 0], np.asarray(resp.time)[::10], rtol=0, atol=1e-12)
    assert _relative(data[:, 1:], python) < 1e-9


def _undefined_symbols(path):
    """The undefined symbols of an ELF64 object (``nm -u``, read here: no binutils needed)."""
    import struct

    data = path.read_bytes()
    assert data[:4] == b"\x7fELF" and data[4] == 2 and data[5] == 1  # ELF64, little-endian
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize)
                for i in range(shnum)]
    names = set()
    for sh in sections:
        if sh[1] != 2:  # SHT_SYMTAB
            continue
        strtab = sections[sh[6]]
        for offset in range(sh[4], sh[4] + sh[5], sh[9]):
            st_name, _, _, st_shndx = struct.unpack_from("<IBBH", data, offset)
            if st_shndx == 0 and st_name:
                start = strtab[4] + st_name
                names.add(data[start:data.index(b"\0", start)].decode())
    return names


def test_static_rules(pure_c_export, tmp_path):
    # Clean under -Wall -Wextra -Wpedantic -Werror (gcc here); the object
    # allocates nothing and needs nothing beyond libm.
    export = pure_c_export[0]
    compiler = find_compiler()
    for unit in (export, export.plant):
        obj = tmp_path / f"{unit.name}.o"
        subprocess.run([*compiler.command, *STRICT, "-c", str(export.directory / f"{unit.name}.c"),
                        "-o", str(obj)], check=True, capture_output=True)
        names = _undefined_symbols(obj)
        assert not names & {"malloc", "calloc", "realloc", "free", "memcpy", "memset"}
        libm = {"sin", "cos", "sincos", "tan", "atan", "atan2", "exp", "expm1", "log", "log2",
                "pow", "sqrt", "fabs", "floor", "ceil", "ldexp", "rint", "tanh", "nextafter"}
        assert names <= libm, names - libm
    source = (export.directory / f"{export.name}.c").read_text()
    includes = set(re.findall(r"#include\s*[<\"]([^>\"]+)[>\"]", source))
    assert includes <= {"math.h", "stddef.h", "stdint.h", f"{export.name}.h"}
    assert not re.search(r"\bstatic\s+(?!const\b)(?!void\b|int\b|double\b)\w+\s+\w+\s*=", source)
    header = (export.directory / f"{export.name}.h").read_text()
    for macro in ("NR", "NY", "NU"):
        assert f"#define {export.name.upper()}_{macro} " in header


def _zig():
    pytest.importorskip("ziglang")
    return [sys.executable, "-m", "ziglang", "cc"]


def test_clang_and_cortex_m4(pure_c_export, tmp_path):
    # clang (the ziglang wheel) with the same flags, and a compile-only
    # build for a bare Cortex-M4F: no OS, no C library beyond <math.h>'s
    # declarations (freestanding targets have no libc headers, so the test
    # supplies the C99 prototypes the export uses).
    export = pure_c_export[0]
    zig = _zig()
    source = export.directory / f"{export.name}.c"
    subprocess.run([*zig, *STRICT, "-c", str(source), "-o", str(tmp_path / "clang.o")],
                   check=True, capture_output=True)
    shim = tmp_path / "include"
    shim.mkdir()
    (shim / "math.h").write_text("""#ifndef SHIM_MATH_H
#define SHIM_MATH_H
#define NAN (__builtin_nanf(""))
#define INFINITY (__builtin_inff())
#define isfinite(x) __builtin_isfinite(x)
double sin(double); double cos(double); double tan(double); double atan(double);
double atan2(double, double); double exp(double); double expm1(double); double log(double);
double log2(double); double pow(double, double); double sqrt(double); double fabs(double);
double floor(double); double ceil(double); double ldexp(double, int); double rint(double);
double tanh(double); double nextafter(double, double);
float sinf(float); float cosf(float); float atanf(float); float expf(float);
float expm1f(float); float log2f(float); float powf(float, float); float sqrtf(float);
float fabsf(float); float floorf(float); float ceilf(float); float ldexpf(float, int);
float rintf(float); float tanhf(float); float nextafterf(float, float);
#endif
""")
    done = subprocess.run([*zig, "-target", "thumb-freestanding-eabihf", "-mcpu=cortex_m4",
                           *STRICT, "-ffreestanding", f"-isystem{shim}", "-c", str(source),
                           "-o", str(tmp_path / "m4.o")], capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr


def test_two_instances_run_side_by_side(pure_c_export):
    # No global mutable state: two states stepped alternately give the
    # trajectories of each alone.
    export = pure_c_export[0]
    a, b = export.load(), export.load()
    assert a.init() == 0 and b.init() == 0
    rng = np.random.default_rng(7)
    ref = fjctl.reference.reference_system(_reference(2))
    # 40 samples: fed samples that no plant answers, the controller and the
    # filter drift apart (the pair is not stable without the plant)
    R = np.array([ref.output(k * TS, [], []) for k in range(40)])
    # motor encoders near the reference, differently noisy for each instance
    Y1, Y2 = (R[:, :4] + rng.normal(scale=1e-4, size=(40, 4)) for _ in range(2))
    alone = [replay(a, R, Y1)[0]]
    a.init()
    both = [], []
    for k in range(40):
        both[0].append(a.step(R[k], Y1[k]))
        both[1].append(b.step(R[k], Y2[k]))
    b.init()
    assert np.all(np.isfinite(alone[0]))
    assert np.array_equal(np.array(both[0]), alone[0])
    assert np.array_equal(np.array(both[1]), replay(b, R, Y2)[0])


def test_init_rejects_bad_parameters(pure_c_export):
    export = pure_c_export[0]
    library = export.load()
    codes = {f.path: f.code for f in export.sources.fields}
    header = (export.directory / f"{export.name}.h").read_text()
    for path, value, in (("smc.c.eps_s", [-1.0, 1.0]), ("smc.Ts", [0.0]), ("ekf.Ts", [-1e-4]),
                         ("ekf.R", np.diag([1.0, 1.0, -1.0, 1.0]).ravel()),
                         ("ekf.substeps", [0.5])):
        fresh = export.load()
        fresh.set_param(path, value)
        code = fresh.init()
        assert code == codes[path], (path, code)
        macro = f"{export.name.upper()}_EPARAM_{path.replace('.', '_').upper()} ({code})"
        assert macro in header
    # a second block's period must equal the first's
    library.set_param("ekf.Ts", [2e-4])
    assert library.init() == codes["ekf.Ts"]


def test_exporter_refuses_what_it_cannot_export(tmp_path):
    controller, estimator = _blocks(PAPER, "smc_rbf_ekf")
    with pytest.raises(ExportError, match="name must be a C identifier"):
        export_c(controller, out=tmp_path, name="2bad")
    with pytest.raises(ExportError, match="controller .* is not"):
        export_c(estimator, out=tmp_path)
    with pytest.raises(ExportError, match="estimator .* is not"):
        export_c(controller, estimator=controller, out=tmp_path)
    with pytest.raises(ExportError, match="differs from the sampling period"):
        export_c(controller, dt=2e-4, out=tmp_path)
    with pytest.raises(ExportError, match="dt must be a positive"):
        export_c(controller, dt=0.0, out=tmp_path)
    with pytest.raises(ExportError, match="substeps=N"):
        export_c(controller, estimator=estimator, out=tmp_path, precision="single")
    with pytest.raises(ExportError, match="precision must be"):
        export_c(controller, out=tmp_path, precision="half")
    with pytest.raises(ExportError, match="not offered for a plant"):
        export_plant(fjctl.plant(PAPER, dt=TS), out=tmp_path, precision="single")
    with pytest.raises(ExportError, match="must be an fjctl block"):
        export_c(fjctl.plant(PAPER, dt=TS).linearize(np.zeros(8), np.zeros(6)), out=tmp_path)


def test_a_continuous_controller_is_sampled_with_dt(tmp_path):
    export = export_c(smc_controller(PAPER), dt=TS, out=tmp_path, measure=False)
    assert export.unit.dt == TS
    with pytest.raises(ExportError, match="pass dt=Ts"):
        export_c(smc_controller(PAPER), out=tmp_path)


def test_single_precision_text():
    # float throughout: types, the f functions, f literals.
    text = to_single("double x = 1.5 * sin(y) + 2e-3 + fabs(z) + pow(a, 0.25);")
    assert text == "float x = 1.5f * sinf(y) + 2e-3f + fabsf(z) + powf(a, 0.25f);"


def test_command_line(tmp_path):
    params = tmp_path / "gains.toml"
    params.write_text("[ekf]\nsubsteps = 1\n[smc]\neps_s = [0.4, 0.4]\n")
    out = tmp_path / "cli"
    assert fjctl.cli.main(["export-c", "--controller", "smc_rbf_ekf", "--out", str(out),
                           "--name", "arm", "--precision", "single", "--params",
                           str(params), "--plant"]) == 0
    header = (out / "arm.h").read_text()
    assert "float x[ARM_NX]" in header
    source = (out / "arm.c").read_text()
    assert "p->ekf.substeps[0] = 1.0f;" in source and "p->smc.c.eps_s[0] = 0.4f;" in source
    assert fjctl.cli.main(["export-c", "--out", str(out), "--robot", "no_such_arm"]) == 2
    params.write_text("[smc]\nno_such_gain = 1.0\n")
    assert fjctl.cli.main(["export-c", "--out", str(out), "--params", str(params)]) == 2


def _tracking_rms(export, horizon=HORIZON):
    exe = _compile(export, find_compiler().command, STRICT, out_name=f"example_{export.precision}")
    done = subprocess.run([str(exe), str(horizon), "10"], capture_output=True, text=True,
                          check=True)
    lines = done.stdout.strip().splitlines()
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    t, q = data[:, 0], data[:, 1:3]
    ref = fjctl.reference.reference_system(_reference(2))
    qd = np.array([ref.output(tk, [], [])[:2] for tk in t])
    return float(np.sqrt(np.mean((q - qd) ** 2)))


def test_single_precision_tracks_like_double(tmp_path):
    # float throughout the controller and the filter (RK4 prediction, one
    # step per period), the plant in double: the closed loop's tracking RMS
    # over the 10 s scenario is within 1 % of the double-precision export's.
    controller, estimator = _blocks(PAPER, "smc_rbf_ekf")
    plant = fjctl.plant(PAPER.perturbed(1.2, 1.2, 1.2), dt=TS,
                        disturbance=disturbance_pulse(PAPER.n))
    rms = {}
    for precision in ("double", "single"):
        export = export_c(controller, estimator=estimator, out=tmp_path / precision,
                          precision=precision, plant=plant, params={"ekf.substeps": 1},
                          measure=False)
        if precision == "single":
            text = (export.directory / f"{export.name}.c").read_text()
            assert "double" not in re.sub(r"/\*.*?\*/", "", text, flags=re.DOTALL)
            subprocess.run([*find_compiler().command, *STRICT, "-Wdouble-promotion", "-c",
                            str(export.directory / f"{export.name}.c"), "-o",
                            str(tmp_path / "single.o")], check=True, capture_output=True)
        rms[precision] = _tracking_rms(export)
    assert abs(rms["single"] - rms["double"]) < 0.01 * rms["double"], rms


@pytest.mark.slow
def test_sanitizers_find_nothing_in_the_pure_c_loop(pure_c_export):
    # The exported controller, EKF and plant in example_main.c's loop, 10 s,
    # built with AddressSanitizer and UndefinedBehaviorSanitizer: no report,
    # and the same trajectory as the plain build.
    import os
    import shutil

    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc")
    export = pure_c_export[0]
    flags = ("-std=c99", "-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
             "-fno-sanitize-recover=all", "-Wall", "-Wextra", "-Wpedantic", "-Werror")
    try:
        exe = _compile(export, [gcc], flags, out_name="example_sanitized")
    except AssertionError as exc:
        if "sanitize" in str(exc) and "cannot find" in str(exc):
            pytest.skip(f"gcc has no sanitizer runtime: {str(exc)[:200]}")
        raise
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1")
    done = subprocess.run([str(exe), str(HORIZON), "100"], capture_output=True, text=True,
                          env=env, timeout=600, check=False)
    report = done.stderr
    assert done.returncode == 0, report
    assert "runtime error" not in report and "AddressSanitizer" not in report, report
    plain = _compile(export, find_compiler().command, STRICT, out_name="example_plain")
    reference = subprocess.run([str(plain), str(HORIZON), "100"], capture_output=True,
                               text=True, check=True)
    a = np.array([[float(v) for v in line.split(",")] for line in done.stdout.split()[1:]])
    b = np.array([[float(v) for v in line.split(",")] for line in reference.stdout.split()[1:]])
    assert _relative(a, b) < 1e-9
