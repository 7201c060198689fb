"""The kernel contract: declared parameters and states, and the kernels that read them."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import fjctl
from fjctl.baselines import smc_do_contract, smc_do_controller, spc_ffc_controller
from fjctl.contract import MODEL, Contract, Param, States, combine
from fjctl.ekf import ekf
from fjctl.plant import plant
from fjctl.reference import paper_trajectory_74, reference_system
from fjctl.saturation import get_saturation
from fjctl.signals import disturbance_pulse, measurement_noise
from fjctl.smc import fast_smc, slow_smc, smc_contract, smc_controller

ROBOT = fjctl.models.paper_two_link()
N = ROBOT.n


# -- the declaration ------------------------------------------------------------------


def test_positions_follow_the_declaration():
    c = Contract("demo", [Param("a", "first"), Param("b", "second", shape=(2, "m")),
                          Param("c", "third", check="nonnegative")])
    assert c.keys == ("a", "b", "c")
    assert [c.index(k) for k in c.keys] == [0, 1, 2]
    assert c.find("absent") == -1
    assert "b" in c and "absent" not in c
    with pytest.raises(KeyError, match="no parameter 'absent'.*a, b, c"):
        c.index("absent")


@pytest.mark.parametrize(("make", "match"), [
    (lambda: Contract("d", [Param("a", "x"), Param("a", "y")]), "duplicate parameter keys"),
    (lambda: Param("a", "x", check="even"), "check must be one of"),
    (lambda: Param("a", "x", shape=()), "non-empty tuple"),
    (lambda: Param("a", "x", shape=(2, 3), check="spd"), "must be square"),
    (lambda: Param("a b", "x"), "identifier"),
    (lambda: Contract("d", ["a"]), "Param entries"),
    (lambda: Contract("d", [Param("g", "x"), *MODEL]), "model parameters .* must come first"),
    (lambda: States("w", "x", ("n", "m", "k")), r"\(rows,\) or \(rows, cols\)"),
    (lambda: States("P", "x", ("n", "m"), upper=True), "needs a square shape"),
])
def test_bad_declarations_are_refused(make, match):
    with pytest.raises((ValueError, TypeError), match=match):
        make()


def test_values_convert_broadcast_and_check():
    c = Contract("demo", [
        Param("gain", "a gain", argument="my_gain"),
        Param("rate", "a rate", check="nonnegative", default=0.0),
        Param("cov", "a covariance", shape=("n", "n"), check="spd"),
    ])
    v = c.values({"n": 2}, gain=3.0, cov=np.eye(2))
    assert list(v) == ["gain", "rate", "cov"]
    np.testing.assert_array_equal(v["gain"], [3.0, 3.0])
    np.testing.assert_array_equal(v["rate"], [0.0, 0.0])  # the declared default
    with pytest.raises(ValueError, match="my_gain must be positive"):
        c.values({"n": 2}, gain=[1.0, 0.0], cov=np.eye(2))
    with pytest.raises(ValueError, match="my_gain must be a scalar or have length 2"):
        c.values({"n": 2}, gain=[1.0, 2.0, 3.0], cov=np.eye(2))
    with pytest.raises(TypeError, match="my_gain"):
        c.values({"n": 2}, gain="fast", cov=np.eye(2))
    with pytest.raises(ValueError, match="rate must be non-negative"):
        c.values({"n": 2}, gain=1.0, rate=-1.0, cov=np.eye(2))
    with pytest.raises(ValueError, match="cov must be positive definite"):
        c.values({"n": 2}, gain=1.0, cov=-np.eye(2))
    with pytest.raises(ValueError, match="cov must be symmetric"):
        c.values({"n": 2}, gain=1.0, cov=[[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(ValueError, match="no value for parameter 'cov'"):
        c.values({"n": 2}, gain=1.0)
    with pytest.raises(ValueError, match=r"undeclared parameters \['gian'\]"):
        c.values({"n": 2}, gian=1.0, gain=1.0, cov=np.eye(2))
    with pytest.raises(ValueError, match="dimension 'n' not given"):
        c.values({}, gain=1.0, cov=np.eye(2))


def test_validators_name_the_prefixed_key():
    c = Contract("demo", [Param("g", "x"), Param("s", "y", check="nonnegative"),
                          Param("f", "z", check="finite")])
    checks = c.validators("blk")
    assert set(checks) == {"g", "s"}  # finiteness alone is pack's own check
    with pytest.raises(ValueError, match="'blk.g' must be positive"):
        checks["g"](np.array([1.0, -1.0]))
    with pytest.raises(ValueError, match="'blk.s' must be non-negative"):
        checks["s"](np.array([-1e-9]))
    checks["s"](np.array([0.0]))  # zero is allowed


def test_state_labels():
    c = Contract("demo", [], [States("w", "a", ("n", "m")), States("h", "b"),
                              States("P", "c", ("k", "k"), upper=True)])
    assert c.state_labels({"n": 2, "m": 1, "k": 2}) == [
        "w[0,0]", "w[1,0]", "h[0]", "h[1]", "P[0,0]", "P[0,1]", "P[1,1]"]


def test_describe_lists_every_parameter_in_theta_order():
    c = smc_contract("smc", rbf=True, filtered=True)
    lines = c.describe().splitlines()
    for i, key in enumerate(c.keys):
        assert lines[1 + i].split()[:2] == [f"[{i}]", key]


# -- the blocks' declarations ------------------------------------------------------------

BLOCKS = {
    "plant": lambda: plant(ROBOT),
    "reference": lambda: reference_system(paper_trajectory_74()),
    "slow_smc": lambda: slow_smc(ROBOT, A_s=1.0, B_s=1.0, eps_s=1.0),
    "fast_smc": lambda: fast_smc(ROBOT, A_f=1.0, B_f=1.0, eps_prime=1.0, K_p=1.0, K_d=1.0),
    "smc": lambda: smc_controller(ROBOT),
    "ekf": lambda: ekf(ROBOT),
    "smc_do": lambda: smc_do_controller(ROBOT),
    "spc_ffc": lambda: spc_ffc_controller(ROBOT),
    "disturbance": lambda: disturbance_pulse(2),
    "noise": lambda: measurement_noise(2, duration=0.1),
}


@pytest.mark.parametrize("kind", list(BLOCKS))
def test_every_block_carries_its_contract(kind):
    sys_ = BLOCKS[kind]()
    contract = sys_.block.info["contract"]
    assert isinstance(contract, Contract)
    assert tuple(sys_.block.params) == contract.keys
    assert list(sys_.params) == [f"{sys_.name}.{k}" for k in contract.keys]
    if contract.states:
        assert sys_.state_labels == sys_.block.states
    if "p" in contract:  # robot-based: the model first, kernels' trailing arguments
        assert contract.keys[:4] == tuple(p.key for p in MODEL)


@pytest.mark.parametrize(("block_type", "rbf", "filtered", "bs", "bf"), [
    ("slow_smc", False, False, False, False), ("slow_smc", True, False, True, False),
    ("fast_smc", False, True, False, False), ("fast_smc", True, False, False, True),
    ("smc", False, False, False, False), ("smc", True, True, True, True),
])
def test_optional_groups_come_after_the_fixed_ones(block_type, rbf, filtered, bs, bf):
    full = smc_contract(block_type, rbf=True, filtered=True, bounded_s=True, bounded_f=True)
    some = smc_contract(block_type, rbf=rbf, filtered=filtered, bounded_s=bs, bounded_f=bf)
    fixed = [p.key for p in some.params if p.key in ("p", "K", "J", "scale")
             or p.key.startswith(("A_", "B_s", "eps", "K_", "sat_"))]
    assert [some.index(k) for k in fixed] == [full.index(k) for k in fixed]
    assert ("tau_f" in some) == (filtered and block_type != "slow_smc")
    assert ("T_s" in some) == (rbf and block_type != "fast_smc")
    assert ("W_max_f" in some) == (rbf and bf and block_type != "slow_smc")


def test_combine_skips_absent_groups():
    c = combine("x", MODEL, None, (Param("g", "gain"),), states=(None, States("w", "w")))
    assert c.keys == ("p", "K", "J", "scale", "g")
    assert [s.base for s in c.states] == ["w"]
    assert smc_do_contract(False).keys[-1] == "K_o"
    assert smc_do_contract(True).keys[-1] == "tau_f"


# -- kernels read the declared positions --------------------------------------------------


def test_smc_kernel_reads_every_gain_at_its_declared_position():
    """The composite plain SMC against (22) and (27) written out with the robot's methods.

    Every gain gets a distinct per-joint value through ``params``, so a kernel
    reading a neighbouring position of ``theta`` gives a different torque.
    """
    ctrl = smc_controller(ROBOT, rbf=False, deta="dZ", saturation="tanh")
    contract = ctrl.block.info["contract"]
    rng = np.random.default_rng(11)
    gains = {k: rng.uniform(0.5, 3.0, N) for k in contract.keys
             if k not in ("p", "K", "J", "scale")}
    theta = ctrl.block.pack({f"smc.{k}": v for k, v in gains.items()})
    qd, dqd, ddqd, q, dq, th, dth = (rng.normal(scale=0.3, size=N) for _ in range(7))
    u = np.concatenate([qd, dqd, ddqd, q, dq, th, dth])
    y = ctrl.block.output(0.0, np.zeros(0), u, theta)
    sat = get_saturation("tanh")
    # (18), (19), (22)
    e, de = qd - q, dqd - dq
    s_s = gains["A_s"] * e + de
    reach = (gains["eps_s"] * np.array([sat(v, f) for v, f in zip(s_s, gains["sat_factor_s"],
                                                                   strict=True)])
             + gains["B_s"] * s_s + gains["A_s"] * de + ddqd)
    u_s = (ROBOT.M(q) + np.diag(ROBOT.J)) @ reach + ROBOT.C(q, dq) @ dq + ROBOT.G(q)
    # (3), (11), (13), (23), (27) in the "dZ" mode: deta = dZ
    eta = ROBOT.K * (q - th) - ROBOT.slow_manifold(q, dq, u_s)
    deta = ROBOT.K * (dq - dth)
    s_f = gains["A_f"] * eta + deta
    u_f = (gains["eps_prime"] * np.array([sat(v, f) for v, f in zip(s_f, gains["sat_factor_f"],
                                                                      strict=True)])
           + gains["K_p"] * eta + gains["K_d"] * deta)
    out = {base: y[i * N:(i + 1) * N] for i, base in enumerate(
        ("u", "u_s", "u_f", "s_s", "s_f", "eta", "rbf_s", "rbf_f", "e"))}
    np.testing.assert_allclose(out["u_s"], u_s, rtol=1e-12)
    np.testing.assert_allclose(out["s_f"], s_f, rtol=1e-12)
    np.testing.assert_allclose(out["u_f"], u_f, rtol=1e-11, atol=1e-9 * np.abs(u_f).max())
    np.testing.assert_allclose(out["u"], u_s + u_f, rtol=1e-11)


def test_smc_do_kernel_reads_the_observer_gain_at_its_declared_position():
    # d_hat = K_o ((M + J) dq - sigma): linear in K_o, zero at sigma = (M + J) dq.
    ctrl = smc_do_controller(ROBOT, deta="dZ")
    rng = np.random.default_rng(5)
    q, dq = rng.normal(size=N), rng.normal(size=N)
    u = np.concatenate([np.zeros(3 * N), q, dq, np.zeros(2 * N)])
    sigma = rng.normal(size=N)
    k_o = np.array([7.0, 30.0])
    theta = ctrl.block.pack({"smc_do.K_o": k_o})
    y = ctrl.block.output(0.0, sigma, u, theta)
    expected = k_o * ((ROBOT.M(q) + np.diag(ROBOT.J)) @ dq - sigma)
    np.testing.assert_allclose(y[6 * N:7 * N], expected, rtol=1e-12)


# -- no private imports across modules -----------------------------------------------------

OWN_FILES = ["smc.py", "baselines.py", "plant.py", "ekf.py", "rbf.py", "reference.py",
             "signals.py", "saturation.py", "robot.py", "laws.py", "contract.py"]


def _private_imports(path: Path) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            found += [f"{path.name}:{node.lineno}: {a.name}" for a in node.names
                      if a.name.startswith("_") and not a.name.startswith("__")]
    return found


def test_private_import_scan_finds_multiline_imports(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("from .smc import (\n    public,\n    _hidden,\n)\nfrom . import _mod\n")
    assert _private_imports(probe) == ["probe.py:1: _hidden", "probe.py:5: _mod"]


def test_block_modules_import_no_private_names():
    package = Path(fjctl.__file__).parent
    found = [hit for name in OWN_FILES for hit in _private_imports(package / name)]
    assert found == []
