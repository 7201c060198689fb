"""The paper's arm with a tip payload (fjctl.models.paper_two_link_payload).

The payload terms are checked against an independent description of the
point mass: its tip position written here from the link lengths read off the
paper's printed coefficients (not taken from fjctl), differentiated by
central finite differences.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

import fjctl
from fjctl.models import STANDARD_GRAVITY, paper_two_link, paper_two_link_payload

REPO_ROOT = Path(__file__).resolve().parents[1]
G = 9.80665  # standard gravity, m/s^2
#: Link 2's first moment m2 lc2 from G's sin(q1 + q2) coefficient, 11.074 = m2 lc2 g.
FIRST_MOMENT = 11.074 / G
#: From the coupling 1.01 = m2 l1 lc2.
L1 = 1.01 / FIRST_MOMENT
#: Link 2 a uniform rod: M22 = m2 l2^2 / 3 = 1.12 with lc2 = l2 / 2.
L2 = 3 * 1.12 / (2 * FIRST_MOMENT)
M_P = 1.7
H = 1e-6  # central-difference step (rad); truncation ~H^2, round-off ~1e-16 / H
FD_TOL = 1e-8

NOMINAL = paper_two_link()
LOADED = paper_two_link_payload(M_P)


def tip(q: np.ndarray) -> np.ndarray:
    """Tip of link 2, angles from the downward vertical."""
    return np.array(
        [
            L1 * np.sin(q[0]) + L2 * np.sin(q[0] + q[1]),
            -L1 * np.cos(q[0]) - L2 * np.cos(q[0] + q[1]),
        ]
    )


def central_jacobian(f, q: np.ndarray) -> np.ndarray:
    cols = []
    for i in range(q.size):
        step = np.zeros(q.size)
        step[i] = H
        cols.append((np.asarray(f(q + step)) - np.asarray(f(q - step))) / (2 * H))
    return np.stack(cols, axis=-1)


def random_configurations(seed: int, count: int = 12) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, (count, 2))


def test_lengths_are_read_off_with_the_project_gravity():
    assert STANDARD_GRAVITY == G
    from fjctl.symbolic import PAPER_GRAVITY, paper_link_lengths

    assert float(PAPER_GRAVITY) == STANDARD_GRAVITY

    l1, l2, first_moment = (float(v) for v in paper_link_lengths())
    assert_allclose([l1, l2, first_moment], [L1, L2, FIRST_MOMENT], rtol=1e-15)
    # the relations they come from, with the printed coefficients
    assert_allclose(first_moment * l1, 1.01, rtol=1e-15)
    assert_allclose(2 * first_moment * l2 / 3, 1.12, rtol=1e-15)


def test_zero_payload_is_the_paper_arm():
    robot = paper_two_link_payload(0.0)
    assert robot.module.PARAMETERS == ("m_p",)
    assert_allclose(robot.parameters, [0.0])
    rng = np.random.default_rng(16)
    for _ in range(20):
        x = np.concatenate([rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2),
                            rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)])
        u = rng.uniform(-20, 20, 2)
        q, dq = x[:2], x[2:4]
        for got, want in [
            (robot.M(q), NOMINAL.M(q)),
            (robot.C(q, dq), NOMINAL.C(q, dq)),
            (robot.G(q), NOMINAL.G(q)),
            (robot.dynamics(x, u), NOMINAL.dynamics(x, u)),
            (robot.dynamics(x, u, "new"), NOMINAL.dynamics(x, u, "new")),
        ]:
            scale = float(np.max(np.abs(want)))
            assert_allclose(got, want, rtol=1e-14, atol=1e-14 * scale)


def test_payload_inertia_is_the_point_mass_at_the_tip():
    for q in random_configurations(1):
        jt = central_jacobian(tip, q)
        expected = M_P * jt.T @ jt
        assert_allclose(LOADED.M(q) - NOMINAL.M(q), expected, rtol=0, atol=FD_TOL)
    # the payload moves M22 by m_p l2^2, independent of the configuration
    assert_allclose(LOADED.M([0.3, 1.1])[1, 1] - 1.12, M_P * L2**2, rtol=1e-14)


def test_payload_gravity_is_the_gradient_of_its_potential():
    def potential(q):
        return M_P * G * tip(q)[1]

    for q in random_configurations(2):
        grad = central_jacobian(potential, q)
        assert_allclose(LOADED.G(q) - NOMINAL.G(q), grad, rtol=0, atol=FD_TOL * 10)
        # the module's potential energy is consistent with G too
        assert_allclose(central_jacobian(LOADED.potential_energy, q), LOADED.G(q),
                        rtol=0, atol=FD_TOL * 100)


def test_mdot_minus_two_c_is_skew_symmetric_with_payload():
    rng = np.random.default_rng(3)
    for q in random_configurations(4):
        dq = rng.uniform(-3, 3, 2)
        # dM/dt = dM/dq . dq, as a central difference along dq
        mdot = (LOADED.M(q + H * dq) - LOADED.M(q - H * dq)) / (2 * H)
        N = mdot - 2 * LOADED.C(q, dq)
        assert_allclose(N + N.T, 0.0, atol=FD_TOL)
        # a point mass at the tip adds m_p l1 l2 to the printed coupling 1.01 = m2 l1 lc2,
        # and C is linear in it
        assert_allclose(LOADED.C(q, dq) - NOMINAL.C(q, dq),
                        M_P * L1 * L2 / 1.01 * NOMINAL.C(q, dq), rtol=1e-12, atol=1e-13)


def test_copies_and_pickles_keep_the_payload():
    for robot in (LOADED.perturbed(1.2, 1.2, 1.2), LOADED.with_joints(K=5e3),
                  pickle.loads(pickle.dumps(LOADED))):
        assert_allclose(robot.parameters, [M_P])
        assert robot.module is LOADED.module
    restored = pickle.loads(pickle.dumps(LOADED))
    q = np.array([0.4, -0.7])
    np.testing.assert_array_equal(restored.M(q), LOADED.M(q))
    # a fresh interpreter restores it from the generated built-in module
    code = textwrap.dedent(
        """
        import pickle, sys
        robot = pickle.loads(bytes.fromhex(sys.argv[1]))
        print(robot.module.__name__, robot.parameters[0], repr(float(robot.M([0.4, -0.7])[1, 1])))
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", code, pickle.dumps(LOADED).hex()],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=120,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
    )
    assert result.returncode == 0, result.stderr
    name, mass, m22 = result.stdout.split()
    assert name == "fjctl._generated.paper_two_link_payload"
    assert float(mass) == M_P
    assert float(m22) == LOADED.M(q)[1, 1]


@pytest.mark.parametrize("bad", [-0.1, -1e-12, float("nan"), float("inf")])
def test_bad_payload_is_rejected(bad):
    with pytest.raises(ValueError, match="payload"):
        paper_two_link_payload(bad)


def test_non_numeric_payload_is_rejected():
    with pytest.raises(TypeError, match="payload"):
        paper_two_link_payload("1 kg")


# -- closed loop ------------------------------------------------------------------


def _late_rms(resp, t0: float) -> np.ndarray:
    labels = list(resp.output_labels)
    late = resp.time >= t0
    err = np.vstack([resp.outputs[labels.index(f"q[{i}]")] - resp.outputs[labels.index(f"qd[{i}]")]
                     for i in range(2)])[:, late]
    assert np.all(np.isfinite(err))
    return np.sqrt(np.mean(err**2, axis=1))


@pytest.fixture(scope="module")
def payload_runs():
    """SMC + RBF designed on the nominal arm, driving the arm with 0 and 1 kg at the tip.

    Both plants use the same generated module (the payload is a parameter),
    so the second loop reuses the compiled code of the first.
    """
    out = {}
    for mass in (1.0, 0.0):
        loop = fjctl.closed_loop(NOMINAL, plant=paper_two_link_payload(mass))
        out[mass] = fjctl.simulate(loop, 1.0)
    return out


def test_unmodelled_payload_degrades_tracking(payload_runs):
    # after the start-up transient (0.3 s)
    free, loaded = _late_rms(payload_runs[0.0], 0.3), _late_rms(payload_runs[1.0], 0.3)
    # without payload the nominal design tracks (74) to within a few mrad;
    # its amplitude is 0.064 rad
    assert np.all(free < 3e-3)
    # 1 kg at the tip triples M22 (+m_p l2^2 = 2.2 kg m^2 on 1.12): the robust
    # term absorbs part of it, but the error grows, most on the second joint
    # (measured there: about ten times larger; asserted: three times)
    assert np.linalg.norm(loaded) > 2.0 * np.linalg.norm(free)
    assert loaded[1] > 3.0 * free[1]
    # and it stays bounded: the loop with the unmodelled load is still stable
    assert np.all(loaded < 0.064 / 3)
