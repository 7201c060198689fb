"""C emitters of fjctl's block types: each block's law as a C function.

Every emitter takes a :class:`fjctl.blocks.KernelBlock` and returns a
:class:`CBlock`: C source that defines, with the placeholder prefix
``SELF_`` (replaced by the diagram emitter with a name unique to the source),

* ``SELF_eval(t, x, u, P, dx, y)``: the block's state derivative ``dx`` and
  outputs ``y`` in one pass, from its states ``x``, inputs ``u`` and
  parameters ``P`` (a ``const SELF_params *``);
* for a block whose outputs do not depend on its inputs (``feedthrough``
  false, the plant), also ``SELF_output(t, x, P, y)``, so that a diagram can
  read its outputs before its inputs exist.

``SELF_params`` is generated from the block's declared parameters
(:func:`params_struct`): one named ``double`` array per parameter, so the C
laws read ``P->eps_s[i]``, never a position.  Sizes (joints, RBF nodes) are
compile-time constants of the source.

Each emitter is the C twin of a block type's numpy kernels: the same
operations in the same order.  :func:`fjctl.ccore.diagram.compile_diagram`
checks every compiled diagram against the interpreted evaluation, and the
twin tests do so on every diagram fjctl builds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from math import prod
from pathlib import Path
from typing import Any

import numpy as np

from ..blocks import KernelBlock
from .models import ModelSource, model_c_source

__all__ = ["CBlock", "NotCompilable", "block_of", "emit_block", "emitter_for", "params_struct"]

_RUNTIME = Path(__file__).parent / "runtime"


class NotCompilable(TypeError):
    """A block has no C emitter (the diagram runs interpreted or calls it back)."""


@dataclass(frozen=True)
class CBlock:
    """The C of one block.

    Attributes
    ----------
    source : str
        Definitions of ``SELF_eval`` (and ``SELF_output``), with the prefix
        placeholder ``SELF_``; the params struct is not part of it.
    models : tuple of ModelSource
        Robot models whose functions it calls.
    runtime : tuple of str
        Names of runtime C files it needs (``"laws"``).
    """

    source: str
    models: tuple[ModelSource, ...] = ()
    runtime: tuple[str, ...] = ()


def runtime_source(name: str) -> str:
    """The text of the runtime C file ``fjctl/ccore/runtime/<name>.c``.

    Parameters
    ----------
    name : str
        File name without the ``.c``.

    Returns
    -------
    str
    """
    return (_RUNTIME / f"{name}.c").read_text()


def field_size(value: np.ndarray) -> int:
    """Entries a parameter takes in its struct: its size, at least 1 (C has no empty arrays).

    Parameters
    ----------
    value : ndarray

    Returns
    -------
    int
    """
    return max(int(prod(value.shape)), 1)


def params_struct(block: KernelBlock, prefix: str = "SELF_") -> str:
    """The ``typedef struct {...} <prefix>params;`` of a block's declared parameters.

    Parameters
    ----------
    block : KernelBlock
    prefix : str

    Returns
    -------
    str
        One ``double`` array field per parameter, in declaration order, named
        by its key; matrices flattened row-major; an empty parameter takes
        one unused entry.  A discrete controller's struct holds the sampled
        continuous block's parameters as its first member ``c`` (a struct of
        type ``<prefix>c_params``, defined first).
    """
    wrapped = block.info.get("continuous") if block.kernel_key and \
        block.kernel_key[0] == "digital_controller" else None
    leading = ""
    params = list(block.params.items())
    fields = []
    if wrapped is not None:
        # A discrete controller's parameters begin with those of the
        # continuous block it samples, in order: they are a member ``c`` of
        # that block's own struct type, which its law reads (``&P->c``).
        inner = wrapped.block
        leading = params_struct(inner, f"{prefix}c_")
        fields.append(f"    {prefix}c_params c;")
        params = params[len(inner.params):]
    fields += [f"    double {key}[{field_size(value)}];" for key, value in params]
    if not fields:
        fields = ["    double unused_[1];"]
    return leading + "typedef struct {\n" + "\n".join(fields) + f"\n}} {prefix}params;\n"


_EMITTERS: dict[str, Callable[[KernelBlock], CBlock]] = {}


def _emitter(*block_types: str) -> Callable[[Callable[[KernelBlock], CBlock]],
                                             Callable[[KernelBlock], CBlock]]:
    def register(fn: Callable[[KernelBlock], CBlock]) -> Callable[[KernelBlock], CBlock]:
        for block_type in block_types:
            _EMITTERS[block_type] = fn
        return fn

    return register


def block_of(sys: Any) -> KernelBlock:
    """The :class:`KernelBlock` a subsystem compiles as.

    An fjctl block's own; for a python-control linear system (``ss``, or a
    ``tf``, realised as :func:`control.interconnect` realises it) the
    kernel block of its matrices (:func:`fjctl.foreign.linear_block`).

    Parameters
    ----------
    sys : control.InputOutputSystem
        A subsystem of a diagram.

    Returns
    -------
    KernelBlock

    Raises
    ------
    NotCompilable
        For any other system (a user's ``nlsys``).
    """
    import control as ct

    from ..blocks import kernel_block_of

    if isinstance(sys, (ct.StateSpace, ct.TransferFunction)):
        from ..foreign import linear_block

        return linear_block(sys)
    try:
        return kernel_block_of(sys)
    except TypeError as exc:
        raise NotCompilable(f"subsystem {getattr(sys, 'name', sys)!r} is not an fjctl block "
                            "or a linear python-control system") from exc


def emitter_for(block: KernelBlock) -> Callable[[KernelBlock], CBlock] | None:
    """The emitter of ``block``'s type (its ``kernel_key[0]``).

    The table holds the discrete-time emitters once
    :mod:`fjctl.ccore.emitters_digital` is imported: call it through
    :mod:`fjctl.ccore.registry`, which imports both.

    Parameters
    ----------
    block : KernelBlock

    Returns
    -------
    callable or None
        ``emit(block) -> CBlock``; None when the type has no C.
    """
    key = block.kernel_key
    if not key or not isinstance(key[0], str):
        return None
    return _EMITTERS.get(key[0])


def emit_block(block: KernelBlock) -> CBlock:
    """The C of ``block``.

    Parameters
    ----------
    block : KernelBlock

    Returns
    -------
    CBlock

    Raises
    ------
    NotCompilable
        If its type has no emitter.
    """
    emit = emitter_for(block)
    if emit is None:
        raise NotCompilable(f"block {block.name!r} has no C emitter "
                            f"(kernel key {block.kernel_key!r})")
    return emit(block)


def _robot_model(block: KernelBlock) -> ModelSource:
    robot = block.info.get("robot")
    if robot is None:
        raise NotCompilable(f"block {block.name!r} records no robot in its info")
    return model_c_source(robot)


def _copy(target: str, source: str, count: int, offset: int = 0) -> str:
    return (f"    for (int i = 0; i < {count}; ++i) {target}[i] = {source}[{offset} + i];\n"
            if count else "")


# -- signals ---------------------------------------------------------------------------


@_emitter("reference")
def _reference(block: KernelBlock) -> CBlock:
    n = block.params["offsets"].shape[0]
    harmonics = block.params["amplitudes"].shape[1]
    degree = block.params["poly"].shape[1]
    source = f"""
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    (void)x; (void)u; (void)dx;
    for (int i = 0; i < {n}; ++i) {{
        double q = P->offsets[i], dq = 0.0, ddq = 0.0;
        double p0 = 0.0, p1 = 0.0, p2 = 0.0;
        for (int k = 0; k < {harmonics}; ++k) {{
            double w = P->omegas[i * {harmonics} + k];
            double arg = w * t + P->phases[i * {harmonics} + k];
            double a = P->amplitudes[i * {harmonics} + k];
            double a_sin = a * sin(arg);
            q += a_sin;
            dq += a * w * cos(arg);
            ddq -= w * w * a_sin;
        }}
        /* Horner's scheme carrying the first two derivatives along. */
        for (int k = {degree} - 1; k >= 0; --k) {{
            p2 = p2 * t + 2.0 * p1;
            p1 = p1 * t + p0;
            p0 = p0 * t + P->poly[i * {degree} + k];
        }}
        y[i] = q + p0;
        y[{n} + i] = dq + p1;
        y[{2 * n} + i] = ddq + p2;
    }}
}}
"""
    return CBlock(source)


@_emitter("disturbance_pulse")
def _disturbance_pulse(block: KernelBlock) -> CBlock:
    n = block.params["link"].shape[0]
    source = f"""
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    int on = P->window[0] <= t && t < P->window[1];
    (void)x; (void)u; (void)dx;
    for (int i = 0; i < {n}; ++i) {{
        y[i] = on ? P->link[i] : 0.0;
        y[{n} + i] = on ? P->motor[i] : 0.0;
    }}
}}
"""
    return CBlock(source)


@_emitter("measurement_noise")
def _measurement_noise(block: KernelBlock) -> CBlock:
    count, width = block.params["samples"].shape
    source = f"""
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    double pos = t * P->rate[0];
    (void)x; (void)u; (void)dx;
    if (pos <= 0.0) {{
        for (int c = 0; c < {width}; ++c) y[c] = P->samples[c];
    }} else if (pos >= {count - 1}.0) {{
        for (int c = 0; c < {width}; ++c) y[c] = P->samples[{(count - 1) * width} + c];
    }} else {{
        int i = (int)pos;
        double frac = pos - i;
        for (int c = 0; c < {width}; ++c)
            y[c] = (1.0 - frac) * P->samples[i * {width} + c]
                   + frac * P->samples[(i + 1) * {width} + c];
    }}
}}
"""
    return CBlock(source)


# -- plant -----------------------------------------------------------------------------


@_emitter("plant")
def _plant(block: KernelBlock) -> CBlock:
    model = _robot_model(block)
    n, f = model.n, model.prefix
    source = f"""
static void SELF_output(double t, const double *x, const SELF_params *P, double *y) {{
    (void)t; (void)P;
    for (int i = 0; i < {4 * n}; ++i) y[i] = x[i];
}}

/* (1)-(3) with u = [torque, d_link, d_motor]: M ddq + C dq + G + Z = d_link,
 * J ddtheta - Z = u + d_motor, Z = K (q - theta). */
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    double Z[{n}], load[{n}], ddq[{n}];
    for (int i = 0; i < {n}; ++i) {{
        Z[i] = P->K[i] * (x[i] - x[{2 * n} + i]);
        load[i] = Z[i] - u[{n} + i];
    }}
    {f}link_acceleration(x, x + {n}, load, P->p, P->scale, ddq);
    for (int i = 0; i < {n}; ++i) {{
        dx[i] = x[{n} + i];
        dx[{n} + i] = ddq[i];
        dx[{2 * n} + i] = x[{3 * n} + i];
        dx[{3 * n} + i] = (u[i] + u[{2 * n} + i] + Z[i]) / P->J[i];
    }}
    SELF_output(t, x, P, y);
}}
"""
    return CBlock(source, (model,))


# -- sliding-mode controllers ----------------------------------------------------------


def _nodes(block: KernelBlock, key: str) -> int:
    value = block.params.get(key)
    return 0 if value is None else int(value.shape[1])


def _slow_part(block: KernelBlock, model: ModelSource, kind: int) -> str:
    """``SELF_slow``: the slow law (22)/(36) and its weight law (35) with leakage/bound."""
    n, f, m = model.n, model.prefix, _nodes(block, "T_s")
    rbf = m > 0
    adapt = ""
    if rbf and "sigma_s" in block.params:
        adapt += f"    fj_rbf_leakage({n}, {m}, dW, W, s, P->sigma_s, P->sigma_e_s);\n"
    if rbf and "W_max_s" in block.params:
        adapt += f"    fj_rbf_projection({n}, {m}, dW, W, P->W_max_s);\n"
    network = (
        f"    fj_rbf_activations({n}, {m}, e, de, P->T_s, P->U_s, phi);\n"
        f"    fj_rbf_output({n}, {m}, W, phi, dhat);\n" if rbf else ""
    )
    rate = f"    fj_rbf_weight_rate({n}, {m}, s, phi, P->gamma_s, dW);\n" if rbf else ""
    return f"""
static void SELF_slow(const double *W, const double *qd, const double *dqd, const double *ddqd,
                      const double *q, const double *dq, const SELF_params *P, double *u,
                      double *s, double *comp, double *e, double *dW) {{
    double mj[{n * n}], bias[{n}], de[{n}], reaching[{n}], dhat[{n}] = {{0.0}};
    double phi[{max(n * m, 1)}];
    (void)W; (void)dW; (void)phi;
    {f}scaled_mass_matrix(q, P->p, P->scale, mj);
    for (int i = 0; i < {n}; ++i) mj[i * {n} + i] += P->J[i];
    {f}bias(q, dq, P->p, P->scale, bias);
    for (int i = 0; i < {n}; ++i) {{
        e[i] = qd[i] - q[i];
        de[i] = dqd[i] - dq[i];
        s[i] = P->A_s[i] * e[i] + de[i];
        /* (22): A_s (dq_d - dq) is A_s de. */
        reaching[i] = P->eps_s[i] * fj_saturate(s[i], {kind}, P->sat_factor_s[i])
                      + P->B_s[i] * s[i] + P->A_s[i] * de[i] + ddqd[i];
    }}
{network}    fj_matvec({n}, {n}, mj, dhat, comp);
    fj_matvec({n}, {n}, mj, reaching, u);
    for (int i = 0; i < {n}; ++i) u[i] += bias[i] + comp[i];
{rate}{adapt}}}
"""


def _fast_part(block: KernelBlock, model: ModelSource, kind: int) -> str:
    """``SELF_fast``: the fast law (27)/(37), the filtered dh_s/dt and the weight law (35)."""
    n, f, m = model.n, model.prefix, _nodes(block, "T_f")
    rbf, filtered = m > 0, "tau_f" in block.params
    adapt = ""
    if rbf and "sigma_f" in block.params:
        adapt += f"    fj_rbf_leakage({n}, {m}, dW, W, s, P->sigma_f, P->sigma_e_f);\n"
    if rbf and "W_max_f" in block.params:
        adapt += f"    fj_rbf_projection({n}, {m}, dW, W, P->W_max_f);\n"
    network = (
        f"    fj_rbf_activations({n}, {m}, eta, deta, P->T_f, P->U_f, phi);\n"
        f"    fj_rbf_output({n}, {m}, W, phi, dhat);\n" if rbf else ""
    )
    rate = f"    fj_rbf_weight_rate({n}, {m}, s, phi, P->gamma_f, dW);\n" if rbf else ""
    filt = (f"""    for (int i = 0; i < {n}; ++i) {{
        rate[i] = (hs[i] - w[i]) / P->tau_f[i];
        dw[i] = rate[i];
    }}
""" if filtered else "    (void)w; (void)dw;\n")
    return f"""
static void SELF_fast(const double *W, const double *w, const double *q, const double *dq,
                      const double *th, const double *dth, const double *u_s,
                      const SELF_params *P, double *u, double *s, double *eta, double *comp,
                      double *dW, double *dw, const double *hs_offset) {{
    double hs[{n}], Z[{n}], dZ[{n}], j_mu[{n}], rate[{n}] = {{0.0}}, deta[{n}];
    double dhat[{n}] = {{0.0}}, phi[{max(n * m, 1)}];
    (void)W; (void)dW; (void)phi;
    {f}slow_manifold(q, dq, u_s, P->p, P->J, P->scale, hs);
    /* the slow manifold moved by an estimated link torque (the feed-forward) */
    if (hs_offset)
        for (int i = 0; i < {n}; ++i) hs[i] += hs_offset[i];
    for (int i = 0; i < {n}; ++i) {{
        Z[i] = P->K[i] * (q[i] - th[i]);
        dZ[i] = P->K[i] * (dq[i] - dth[i]);
        j_mu[i] = P->J[i] / P->K[i];
    }}
{filt}    for (int i = 0; i < {n}; ++i) {{
        eta[i] = Z[i] - hs[i];
        deta[i] = dZ[i] - rate[i];
        s[i] = P->A_f[i] * eta[i] + deta[i];
    }}
{network}    for (int i = 0; i < {n}; ++i) {{
        comp[i] = j_mu[i] * dhat[i];
        u[i] = P->eps_prime[i] * fj_saturate(s[i], {kind}, P->sat_factor_f[i])
               + P->K_p[i] * eta[i] + P->K_d[i] * deta[i] + comp[i];
    }}
{rate}{adapt}}}
"""


def _kind(block: KernelBlock) -> int:
    """The saturation code (:func:`fjctl.saturation.saturation_code`) in the kernel key."""
    assert block.kernel_key is not None
    return int(block.kernel_key[2])


@_emitter("slow_smc")
def _slow_smc(block: KernelBlock) -> CBlock:
    model = _robot_model(block)
    n, m = model.n, _nodes(block, "T_s")
    source = _slow_part(block, model, _kind(block)) + f"""
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    (void)t;
    SELF_slow(x, u, u + {n}, u + {2 * n}, u + {3 * n}, u + {4 * n}, P, y, y + {n}, y + {2 * n},
              y + {3 * n}, dx);
    (void){n * m};
}}
"""
    return CBlock(source, (model,), ("laws",))


@_emitter("fast_smc")
def _fast_smc(block: KernelBlock) -> CBlock:
    model = _robot_model(block)
    n, m = model.n, _nodes(block, "T_f")
    source = _fast_part(block, model, _kind(block)) + f"""
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    (void)t;
    SELF_fast(x, x + {n * m}, u, u + {n}, u + {2 * n}, u + {3 * n}, u + {4 * n}, P, y, y + {n},
              y + {2 * n}, y + {3 * n}, dx, dx + {n * m}, 0);
}}
"""
    return CBlock(source, (model,), ("laws",))


@_emitter("smc")
def _smc(block: KernelBlock) -> CBlock:
    model = _robot_model(block)
    kind = _kind(block)
    n, ms, mf = model.n, _nodes(block, "T_s"), _nodes(block, "T_f")
    ns, nf = n * ms, n * mf
    laws = _slow_part(block, model, kind) + _fast_part(block, model, kind)
    if smc_feedforward(block):
        return CBlock(laws + f"""
/* The disturbance feed-forward: u_s = u_s(22) - d_hat, h_s (11) at u_s(22) moved by d_hat
 * (the slow manifold under the link torque d_hat); u = u_s + u_f (8).
 * y = [u, u_s, u_f, s_s, s_f, eta, rbf_s, rbf_f, e]. */
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    const double *q = u + {3 * n}, *dq = u + {4 * n}, *d_hat = u + {7 * n};
    double u_s0[{n}];
    (void)t;
    SELF_slow(x, u, u + {n}, u + {2 * n}, q, dq, P, u_s0, y + {3 * n}, y + {6 * n},
              y + {8 * n}, dx);
    SELF_fast(x + {ns}, x + {ns + nf}, q, dq, u + {5 * n}, u + {6 * n}, u_s0, P, y + {2 * n},
              y + {4 * n}, y + {5 * n}, y + {7 * n}, dx + {ns}, dx + {ns + nf}, d_hat);
    for (int i = 0; i < {n}; ++i) {{
        y[{n} + i] = u_s0[i] - d_hat[i];
        y[i] = y[{n} + i] + y[{2 * n} + i];
    }}
}}
""", (model,), ("laws",))
    source = laws + f"""
/* u = u_s + u_f (8); h_s (11) of the fast law at the full slow torque, RBF term included.
 * y = [u, u_s, u_f, s_s, s_f, eta, rbf_s, rbf_f, e]. */
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    const double *q = u + {3 * n}, *dq = u + {4 * n};
    (void)t;
    SELF_slow(x, u, u + {n}, u + {2 * n}, q, dq, P, y + {n}, y + {3 * n}, y + {6 * n},
              y + {8 * n}, dx);
    SELF_fast(x + {ns}, x + {ns + nf}, q, dq, u + {5 * n}, u + {6 * n}, y + {n}, P, y + {2 * n},
              y + {4 * n}, y + {5 * n}, y + {7 * n}, dx + {ns}, dx + {ns + nf}, 0);
    for (int i = 0; i < {n}; ++i) y[i] = y[{n} + i] + y[{2 * n} + i];
}}
"""
    return CBlock(source, (model,), ("laws",))


def smc_feedforward(block: KernelBlock) -> bool:
    """Whether an SMC block adds the estimated disturbance as a feed-forward (its key's tail).

    Parameters
    ----------
    block : KernelBlock
        An ``smc`` block (:func:`fjctl.smc.smc_controller`).

    Returns
    -------
    bool
    """
    key = block.kernel_key or ()
    return bool(key and key[-1] == "disturbance_feedforward")


# -- estimators ------------------------------------------------------------------------


def _ekf_model_functions(block: KernelBlock, prefix: str) -> tuple[str, str]:
    state = block.kernel_key[2] if block.kernel_key else "new"
    form = block.kernel_key[3] if block.kernel_key else "exact"
    if state == "conventional":
        return f"{prefix}dynamics_conventional", f"{prefix}jacobian_conventional"
    jac = "jacobian_new_exact" if form == "exact" else "jacobian_new_paper"
    return f"{prefix}dynamics_new", f"{prefix}{jac}"


def _ekf_outputs(n: int, state: str) -> str:
    if state == "conventional":
        return f"    for (int i = 0; i < {4 * n}; ++i) y[i] = x[i];\n"
    return (f"    for (int i = 0; i < {4 * n}; ++i) y[i] = x[i];\n"
            f"    /* (3): q = theta + Z/K, dq = dtheta + dZ/K */\n"
            f"    for (int i = 0; i < {n}; ++i) {{\n"
            f"        y[{4 * n} + i] = x[{2 * n} + i] + x[i] / P->K[i];\n"
            f"        y[{5 * n} + i] = x[{3 * n} + i] + x[{n} + i] / P->K[i];\n"
            f"    }}\n")


def ekf_options(block: KernelBlock) -> tuple[str, bool]:
    """``(sensors, disturbance)`` of an EKF block (its kernel key's tail, if any).

    Parameters
    ----------
    block : KernelBlock
        A continuous or discrete EKF.

    Returns
    -------
    tuple
        The measurement model and whether the state has the disturbance torques.
    """
    key = block.kernel_key or ()
    if len(key) > 4:
        return str(key[4]), bool(key[5])
    return "motor", False


def ekf_model_parts(block: KernelBlock, model: ModelSource) -> str:
    """C of an EKF's measurement matrix, model, Jacobian and outputs, for any option.

    Defines ``SELF_H(P, H)`` (:func:`fjctl.sensors.measurement_matrix`,
    from ``P->K``), ``SELF_dyn(x, u, P, out)`` and ``SELF_jac(x, u, P,
    F)`` (the robot model's (39)/(46) and (40)/exact/(47), or the model
    augmented with the disturbance state, :func:`fjctl.sensors.augmented_model`,
    composed from the same primitives) and ``SELF_estimate_outputs(xh, P,
    y)`` (:func:`fjctl.ekf.estimate_outputs`).

    Parameters
    ----------
    block : KernelBlock
        A continuous or discrete EKF.
    model : ModelSource
        Its robot model's C.

    Returns
    -------
    str
    """
    from ..sensors import measurement_size

    n, f = model.n, model.prefix
    sensors, disturbance = ekf_options(block)
    assert block.kernel_key is not None
    state, form = str(block.kernel_key[2]), str(block.kernel_key[3])
    new = state == "new"
    m, ny = (5 if disturbance else 4) * n, measurement_size(n, sensors)
    extra = ""
    if sensors == "motor+torque":
        extra = (f"        H[({2 * n} + i) * {m} + i] = -1.0;\n" if new else
                 f"        H[({2 * n} + i) * {m} + i] = -P->K[i];\n"
                 f"        H[({2 * n} + i) * {m} + {2 * n} + i] = P->K[i];\n")
    elif sensors == "motor+link":
        extra = (f"        H[({2 * n} + i) * {m} + i] = 1.0 / P->K[i];\n"
                 f"        H[({2 * n} + i) * {m} + {2 * n} + i] = 1.0;\n" if new else
                 f"        H[({2 * n} + i) * {m} + i] = 1.0;\n")
    parts = [f"""
/* H = dh/dx of the measurement model ({sensors}), exact: linear in x. */
static void SELF_H(const SELF_params *P, double *H) {{
    (void)P;
    for (int i = 0; i < {ny * m}; ++i) H[i] = 0.0;
    for (int i = 0; i < {n}; ++i) {{
        H[i * {m} + {2 * n} + i] = 1.0;
        H[({n} + i) * {m} + {3 * n} + i] = 1.0;
{extra}    }}
}}
"""]
    outputs = f"    for (int i = 0; i < {4 * n}; ++i) y[i] = xh[i];\n"
    nxt = 4 * n
    if new:
        outputs += (f"    for (int i = 0; i < {n}; ++i) {{\n"
                    f"        y[{4 * n} + i] = xh[{2 * n} + i] + xh[i] / P->K[i];\n"
                    f"        y[{5 * n} + i] = xh[{3 * n} + i] + xh[{n} + i] / P->K[i];\n"
                    f"    }}\n")
        nxt = 6 * n
    if disturbance:
        outputs += f"    for (int i = 0; i < {n}; ++i) y[{nxt} + i] = xh[{4 * n} + i];\n"
    parts.append(f"""
static void SELF_estimate_outputs(const double *xh, const SELF_params *P, double *y) {{
    (void)P;
{outputs}}}
""")
    if not disturbance:
        dynamics, jacobian = _ekf_model_functions(block, f)
        parts.append(f"""
static void SELF_dyn(const double *x, const double *u, const SELF_params *P, double *out) {{
    {dynamics}(x, u, P->p, P->K, P->J, P->scale, out);
}}

static void SELF_jac(const double *x, const double *u, const SELF_params *P, double *F) {{
    {jacobian}(x, u, P->p, P->K, P->J, P->scale, F);
}}
""")
        return "".join(parts)
    links = (f"""        Z[i] = x[i];
        q[i] = x[{2 * n} + i] + x[i] / K[i];
        dq[i] = x[{3 * n} + i] + x[{n} + i] / K[i];
""" if new else f"""        q[i] = x[i];
        dq[i] = x[{n} + i];
        Z[i] = K[i] * (x[i] - x[{2 * n} + i]);
""")
    first = f"x[{n} + i]" if new else "dq[i]"
    second = "P->K[i] * (ddq[i] - ddth)" if new else "ddq[i]"
    if new and form == "paper":
        body = f"""    {f}scaled_mass_matrix(q, P->p, P->scale, Mq);
    {f}inverse_owned(Mq, Minv);
    (void)load; (void)ddq; (void)a_q; (void)a_dq;
    for (int r = 0; r < {n}; ++r)
        for (int c = 0; c < {n}; ++c) {{
            F[({n} + r) * {m} + c] = -P->K[r] * Minv[r * {n} + c];
            F[({n} + r) * {m} + {4 * n} + c] = P->K[r] * Minv[r * {n} + c];
        }}
    for (int i = 0; i < {n}; ++i) {{
        F[({n} + i) * {m} + i] -= P->K[i] / P->J[i];
        F[({3 * n} + i) * {m} + i] = 1.0 / P->J[i];
    }}
"""
    else:
        common = f"""    for (int i = 0; i < {n}; ++i) load[i] = Z[i] - x[{4 * n} + i];
    {f}link_acceleration(q, dq, load, P->p, P->scale, ddq);
    {f}link_acceleration_partials(q, dq, ddq, P->p, P->scale, a_q, a_dq, Mq);
    {f}inverse_owned(Mq, Minv);
"""
        if new:
            body = common + f"""    for (int r = 0; r < {n}; ++r) {{
        for (int c = 0; c < {n}; ++c) {{
            double kr = P->K[r], aq = a_q[r * {n} + c], adq = a_dq[r * {n} + c];
            F[({n} + r) * {m} + c] = kr * (aq / P->K[c] - Minv[r * {n} + c]);
            F[({n} + r) * {m} + {n} + c] = kr * adq / P->K[c];
            F[({n} + r) * {m} + {2 * n} + c] = kr * aq;
            F[({n} + r) * {m} + {3 * n} + c] = kr * adq;
            F[({n} + r) * {m} + {4 * n} + c] = kr * Minv[r * {n} + c];
        }}
        F[({n} + r) * {m} + r] -= P->K[r] / P->J[r];
        F[({3 * n} + r) * {m} + r] = 1.0 / P->J[r];
    }}
"""
        else:
            body = common + f"""    for (int r = 0; r < {n}; ++r) {{
        for (int c = 0; c < {n}; ++c) {{
            double mk = Minv[r * {n} + c] * P->K[c];
            F[({n} + r) * {m} + c] = a_q[r * {n} + c] - mk;
            F[({n} + r) * {m} + {n} + c] = a_dq[r * {n} + c];
            F[({n} + r) * {m} + {2 * n} + c] = mk;
            F[({n} + r) * {m} + {4 * n} + c] = Minv[r * {n} + c];
        }}
        F[({3 * n} + r) * {m} + r] = P->K[r] / P->J[r];
        F[({3 * n} + r) * {m} + {2 * n} + r] = -P->K[r] / P->J[r];
    }}
"""
    parts.append(f"""
/* The link states of the estimate: q, dq and Z = K (q - theta) by (3). */
static void SELF_links(const double *x, const double *K, double *q, double *dq, double *Z) {{
    for (int i = 0; i < {n}; ++i) {{
{links}    }}
}}

/* The model augmented with the disturbance d (fjctl.sensors.augmented_model):
 * M ddq + C dq + G + Z = d, dd/dt = 0. */
static void SELF_dyn(const double *x, const double *u, const SELF_params *P, double *out) {{
    double q[{n}], dq[{n}], Z[{n}], load[{n}], ddq[{n}];
    SELF_links(x, P->K, q, dq, Z);
    for (int i = 0; i < {n}; ++i) load[i] = Z[i] - x[{4 * n} + i];
    {f}link_acceleration(q, dq, load, P->p, P->scale, ddq);
    for (int i = 0; i < {n}; ++i) {{
        double ddth = (u[i] + Z[i]) / P->J[i];
        out[i] = {first};
        out[{n} + i] = {second};
        out[{2 * n} + i] = x[{3 * n} + i];
        out[{3 * n} + i] = ddth;
        out[{4 * n} + i] = 0.0;
    }}
}}

/* Its Jacobian: the column M^-1 (K M^-1 for ddZ) of d, the partials of M, C, G
 * at the disturbed acceleration. */
static void SELF_jac(const double *x, const double *u, const SELF_params *P, double *F) {{
    double q[{n}], dq[{n}], Z[{n}], load[{n}], ddq[{n}];
    double a_q[{n * n}], a_dq[{n * n}], Mq[{n * n}], Minv[{n * n}];
    (void)u;
    SELF_links(x, P->K, q, dq, Z);
    for (int i = 0; i < {m * m}; ++i) F[i] = 0.0;
    for (int i = 0; i < {n}; ++i) {{
        F[i * {m} + {n} + i] = 1.0;
        F[({2 * n} + i) * {m} + {3 * n} + i] = 1.0;
    }}
{body}}}
""")
    return "".join(parts)


def _riccati_rate(m: int, ny: int, hp: str) -> str:
    """The covariance rate (43) of a continuous EKF, symmetrised, into ``dx[m:]``.

    ``G + G^T + sym(Q)`` with ``G = F P - L H P / 2`` (structural zeros of
    ``F`` skipped), from ``F``, ``Ps`` (``P``), ``Lt`` (``L^T``) and ``hp``,
    the C expression of ``(H P)[s, c]``; ``G`` is the caller's scratch.
    """
    return f"""    /* (43) symmetrised: G + G^T + sym(Q) with G = F P - L H P / 2; structural
     * zeros of F skipped. */
    for (int i = 0; i < {m * m}; ++i) G[i] = 0.0;
    for (int r = 0; r < {m}; ++r) {{
        for (int s = 0; s < {m}; ++s) {{
            double a = F[r * {m} + s];
            if (a != 0.0)
                for (int c = 0; c < {m}; ++c) G[r * {m} + c] += a * Ps[s * {m} + c];
        }}
        for (int s = 0; s < {ny}; ++s) {{
            double a = 0.5 * Lt[s * {m} + r];
            for (int c = 0; c < {m}; ++c) G[r * {m} + c] -= a * {hp};
        }}
    }}
    idx = {m};
    for (int r = 0; r < {m}; ++r)
        for (int c = r; c < {m}; ++c, ++idx)
            dx[idx] = G[r * {m} + c] + G[c * {m} + r]
                      + 0.5 * (P->Q[r * {m} + c] + P->Q[c * {m} + r]);
"""


def _ekf_general(block: KernelBlock) -> CBlock:
    """The continuous EKF with any measurement model or the disturbance state.

    The C twin of :func:`fjctl.ekf._general_kernels`: ``L^T = R^-1 H P``,
    ``dxhat = f + L (y - H xhat)``, ``dP = sym(F P + P F^T + Q - L H P)``.
    """
    from ..sensors import measurement_size

    model = _robot_model(block)
    n = model.n
    sensors, disturbance = ekf_options(block)
    m, ny = (5 if disturbance else 4) * n, measurement_size(n, sensors)
    riccati = _riccati_rate(m, ny, f"HP[s * {m} + c]")
    source = ekf_model_parts(block, model) + f"""
static void SELF_output(double t, const double *x, const SELF_params *P, double *y) {{
    (void)t;
    SELF_estimate_outputs(x, P, y);
}}

static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    double f[{m}], F[{m * m}], Ps[{m * m}], H[{ny * m}], HP[{ny * m}], lu[{ny * ny}];
    double Lt[{ny * m}], G[{m * m}], nu[{ny}];
    int piv[{ny}], idx = {m};
    const double *tau = u + {ny};
    SELF_dyn(x, tau, P, f);
    SELF_jac(x, tau, P, F);
    SELF_H(P, H);
    for (int r = 0; r < {m}; ++r)
        for (int c = r; c < {m}; ++c, ++idx) Ps[r * {m} + c] = Ps[c * {m} + r] = x[idx];
    /* H P, and (44): L^T = R^-1 H P. */
    for (int s = 0; s < {ny}; ++s)
        for (int c = 0; c < {m}; ++c) {{
            double acc = 0.0;
            for (int r = 0; r < {m}; ++r) acc += H[s * {m} + r] * Ps[r * {m} + c];
            HP[s * {m} + c] = acc;
        }}
    for (int i = 0; i < {ny * ny}; ++i) lu[i] = P->R[i];
    fj_pivoted_lu({ny}, lu, piv);
    fj_pivoted_lu_solve_rows({ny}, {m}, lu, piv, HP, 0, Lt);
    /* (42): dxhat = f + L (y - H xhat). */
    for (int s = 0; s < {ny}; ++s) {{
        double acc = 0.0;
        for (int r = 0; r < {m}; ++r) acc += H[s * {m} + r] * x[r];
        nu[s] = u[s] - acc;
    }}
    for (int r = 0; r < {m}; ++r) {{
        double acc = 0.0;
        for (int s = 0; s < {ny}; ++s) acc += Lt[s * {m} + r] * nu[s];
        dx[r] = f[r] + acc;
    }}
{riccati}    SELF_output(t, x, P, y);
}}
"""
    return CBlock(source, (model,), ("laws",))


@_emitter("joint_torque_sensor")
def _joint_torque_sensor(block: KernelBlock) -> CBlock:
    """``tau_J = K (theta - q)``, the true stiffness (:func:`fjctl.sensors.joint_torque_sensor`)."""
    n = block.params["stiffness"].shape[0]
    source = f"""
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    (void)t; (void)x; (void)dx;
    for (int i = 0; i < {n}; ++i) y[i] = P->stiffness[i] * (u[{n} + i] - u[i]);
}}
"""
    return CBlock(source)


@_emitter("ekf")
def _ekf(block: KernelBlock) -> CBlock:
    """The continuous EKF (42)-(44): estimate and upper triangle of P."""
    if ekf_options(block) != ("motor", False):
        return _ekf_general(block)
    model = _robot_model(block)
    n = model.n
    m, ny = 4 * n, 2 * n
    state = str(block.kernel_key[2]) if block.kernel_key else "new"
    dynamics, jacobian = _ekf_model_functions(block, model.prefix)
    riccati = _riccati_rate(m, ny, f"Ps[({2 * n} + s) * {m} + c]")
    source = f"""
static void SELF_output(double t, const double *x, const SELF_params *P, double *y) {{
    (void)t; (void)P;
{_ekf_outputs(n, state)}}}

static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    double f[{m}], F[{m * m}], Ps[{m * m}], lu[{ny * ny}], Lt[{ny * m}], G[{m * m}];
    int piv[{ny}], idx = {m};
    const double *tau = u + {2 * n};
    {dynamics}(x, tau, P->p, P->K, P->J, P->scale, f);
    {jacobian}(x, tau, P->p, P->K, P->J, P->scale, F);
    for (int r = 0; r < {m}; ++r)
        for (int c = r; c < {m}; ++c, ++idx) Ps[r * {m} + c] = Ps[c * {m} + r] = x[idx];
    /* (44): L^T = R^-1 H P, H P the rows of P from 2n on (H of (41)). */
    for (int i = 0; i < {ny * ny}; ++i) lu[i] = P->R[i];
    fj_pivoted_lu({ny}, lu, piv);
    fj_pivoted_lu_solve_rows({ny}, {m}, lu, piv, Ps, {2 * n}, Lt);
    /* (42): dxhat = f + L (y - H xhat). */
    for (int r = 0; r < {m}; ++r) {{
        double acc = f[r];
        for (int s = 0; s < {ny}; ++s) acc += Lt[s * {m} + r] * (u[s] - x[{2 * n} + s]);
        dx[r] = acc;
    }}
{riccati}    SELF_output(t, x, P, y);
}}
"""
    return CBlock(source, (model,), ("laws",))


# -- baselines (fjctl.baselines) -------------------------------------------------------


@_emitter("smc_do")
def _smc_do(block: KernelBlock) -> CBlock:
    """SMC with the generalised-momentum disturbance observer (the SMC + DO baseline)."""
    model = _robot_model(block)
    n, f, kind = model.n, model.prefix, _kind(block)
    source = _slow_part(block, model, kind) + _fast_part(block, model, kind) + f"""
/* d_hat = K_o ((M + J) dq - sigma), u_s = u_s(22) - d_hat, dsigma = u + C^T dq - G + d_hat;
 * y = [u, u_s, u_f, s_s, s_f, eta, d_hat, e]. */
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    const double *q = u + {3 * n}, *dq = u + {4 * n};
    double mj[{n * n}], momentum[{n}], d_hat[{n}], u_s0[{n}], comp[{n}], none[1] = {{0.0}};
    double C[{n * n}], c_t[{n * n}], ctdq[{n}], G[{n}];
    (void)t;
    {f}scaled_mass_matrix(q, P->p, P->scale, mj);
    for (int i = 0; i < {n}; ++i) mj[i * {n} + i] += P->J[i];
    fj_matvec({n}, {n}, mj, dq, momentum);
    for (int i = 0; i < {n}; ++i) d_hat[i] = P->K_o[i] * (momentum[i] - x[i]);
    SELF_slow(none, u, u + {n}, u + {2 * n}, q, dq, P, u_s0, y + {3 * n}, comp, y + {7 * n},
              none);
    for (int i = 0; i < {n}; ++i) y[{n} + i] = u_s0[i] - d_hat[i];
    SELF_fast(none, x + {n}, q, dq, u + {5 * n}, u + {6 * n}, y + {n}, P, y + {2 * n},
              y + {4 * n}, y + {5 * n}, comp, none, dx + {n}, 0);
    {f}coriolis_matrix(q, dq, P->p, C);
    {f}gravity(q, P->p, G);
    for (int r = 0; r < {n}; ++r)
        for (int c = 0; c < {n}; ++c) c_t[r * {n} + c] = P->scale[1] * C[c * {n} + r];
    fj_matvec({n}, {n}, c_t, dq, ctdq);
    for (int i = 0; i < {n}; ++i) {{
        y[i] = y[{n} + i] + y[{2 * n} + i];
        y[{6 * n} + i] = d_hat[i];
        dx[i] = y[i] + ctdq[i] - P->scale[2] * G[i] + d_hat[i];
    }}
}}
"""
    return CBlock(source, (model,), ("laws",))


@_emitter("spc_ffc")
def _spc_ffc(block: KernelBlock) -> CBlock:
    """Rigid-model feedforward plus PD, and fast damping (the SPC + FFC baseline)."""
    model = _robot_model(block)
    n, f = model.n, model.prefix
    source = f"""
/* u_s = (M + J)(q_d) ddq_d + C(q_d, dq_d) dq_d + G(q_d) + K_P e + K_D de, u_f = K_v (dq - dth);
 * y = [u, u_s, u_f, e]. */
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    const double *qd = u, *dqd = u + {n}, *ddqd = u + {2 * n};
    const double *q = u + {3 * n}, *dq = u + {4 * n}, *dth = u + {6 * n};
    double mj[{n * n}], ff[{n}], bias[{n}];
    (void)t; (void)x; (void)dx;
    {f}scaled_mass_matrix(qd, P->p, P->scale, mj);
    for (int i = 0; i < {n}; ++i) mj[i * {n} + i] += P->J[i];
    fj_matvec({n}, {n}, mj, ddqd, ff);
    {f}bias(qd, dqd, P->p, P->scale, bias);
    for (int i = 0; i < {n}; ++i) {{
        double e = qd[i] - q[i], de = dqd[i] - dq[i];
        y[{n} + i] = ff[i] + bias[i] + P->K_P[i] * e + P->K_D[i] * de;
        y[{2 * n} + i] = P->K_v[i] * (dq[i] - dth[i]);
        y[i] = y[{n} + i] + y[{2 * n} + i];
        y[{3 * n} + i] = e;
    }}
}}
"""
    return CBlock(source, (model,), ("laws",))


# -- python-control's linear systems (fjctl.foreign.linear_block) ----------------------


@_emitter("linear")
def _linear(block: KernelBlock) -> CBlock:
    """``dx/dt = A x + B u``, ``y = C x + D u`` (fjctl.foreign's affine kernels)."""
    nx, nu, ny = len(block.states), len(block.inputs), len(block.outputs)
    source = f"""
static void SELF_affine(int rows, int na, const double *Pm, const double *a, int nb,
                        const double *Qm, const double *b, double *out) {{
    for (int r = 0; r < rows; ++r) {{
        double acc = 0.0;
        for (int c = 0; c < na; ++c) acc += Pm[r * na + c] * a[c];
        for (int c = 0; c < nb; ++c) acc += Qm[r * nb + c] * b[c];
        out[r] = acc;
    }}
}}

static void SELF_output(double t, const double *x, const SELF_params *P, double *y) {{
    (void)t;
    SELF_affine({ny}, {nx}, P->C, x, 0, P->D, x, y);
}}

static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    (void)t;
    SELF_affine({nx}, {nx}, P->A, x, {nu}, P->B, u, dx);
    SELF_affine({ny}, {nx}, P->C, x, {nu}, P->D, u, y);
}}
"""
    if block.feedthrough:
        # y depends on u: no output from the states alone.
        start = source.index("static void SELF_output")
        source = source[:start] + source[source.index("static void SELF_eval"):]
    return CBlock(source)


@_emitter("python")
def _python(block: KernelBlock) -> CBlock:
    """A block without C (:mod:`fjctl.ccore.python_blocks`): a call back into Python."""
    index = int(block.info["index"])
    source = f"""
typedef void (*SELF_callback)(int, double, const double *, const double *, double *,
                              double *);
/* the callback's address is stored in the bits of one double */
typedef char SELF_fits[sizeof(SELF_callback) <= sizeof(double) ? 1 : -1];

static SELF_callback SELF_call(const SELF_params *P) {{
    SELF_callback call;
    memcpy(&call, P->handle, sizeof call);
    return call;
}}

static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    SELF_call(P)({index}, t, x, u, {"dx" if block.states else "NULL"}, y);
}}
"""
    if not block.feedthrough:
        # its outputs from its states alone (python-control passes some u)
        source += f"""
static void SELF_output(double t, const double *x, const SELF_params *P, double *y) {{
    SELF_call(P)({index}, t, x, NULL, NULL, y);
}}
"""
    elif block.direct_inputs is not None and block.states:
        # its outputs from its direct inputs, the others not yet known
        source += f"""
static void SELF_direct_output(double t, const double *x, const double *u,
                               const SELF_params *P, double *y) {{
    SELF_call(P)({index}, t, x, u, NULL, y);
}}
"""
    return CBlock(source)

