"""C emitters of fjctl's discrete-time (sampled-data) blocks (:mod:`fjctl.digital`).

A discrete block's ``SELF_eval(t, x, u, P, dx, y)`` writes, in ``dx``, its
state at the *next* sample (python-control's convention for a discrete
system, ``updfcn``), and in ``y`` its outputs at the sample, as the
continuous emitters of :mod:`fjctl.ccore.emitters` do for a derivative.
The emitters are registered in the same table (by ``kernel_key[0]``):

``plant_zoh``
    The plant (1)-(3) sampled with a zero-order hold
    (:func:`fjctl.digital.plant.sampled_plant`): one period of the
    continuous plant's law, integrated by the Dormand-Prince solver of
    ``runtime/zoh.c`` (the C twin of
    :func:`fjctl.digital.zoh.period_solver`, the same steps), with the
    disturbance evaluated inside the period and its window edges as
    breakpoints, and the intersample states.
``digital_controller``
    A continuous controller sampled (:func:`fjctl.digital.controllers.discrete_controller`):
    the wrapped block's own C law (its emitter, under another prefix) at
    the measured (optionally quantised) inputs, the state advanced by
    each group's declared discretisation, and the optional shift register
    of a computational delay.
``discrete_ekf``
    One cycle of the discrete EKF (:mod:`fjctl.digital.ekf`): the
    Joseph-form update with the sample, the state predicted over the
    period by the same Dormand-Prince solver (or ``substeps`` RK4 steps)
    and the covariance through ``Phi = expm(F Ts)`` (``runtime/expm.c``,
    the loop form of :func:`fjctl.digital.expm.expm`).

The discrete signals (the disturbance pulse and the measurement noise with
``dt > 0``) keep the kernels, and so the emitters, of the continuous ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from ..blocks import KernelBlock
from .emitters import (
    _EMITTERS,
    CBlock,
    NotCompilable,
    _emitter,
    _robot_model,
    emit_block,
    field_size,
)

__all__: list[str] = []


@dataclass
class _Signal:
    """The parts of a signal block its emitter reads (a sampled plant's disturbance)."""

    name: str
    params: dict[str, np.ndarray]
    kernel_key: tuple[Any, ...]
    info: dict[str, Any] = field(default_factory=dict)


def _struct(fields: list[tuple[str, np.ndarray]], prefix: str) -> str:
    lines = [f"    double {key}[{field_size(value)}];" for key, value in fields]
    return "typedef struct {\n" + "\n".join(lines or ["    double unused_[1];"]) + \
        f"\n}} {prefix}params;\n"


def _copy_fields(target: str, fields: list[tuple[str, str, int]]) -> str:
    # Loops, not memcpy: the generated C needs nothing beyond <math.h>
    # (fjctl.export writes it for targets without a C library).
    return "".join(f"    for (int i = 0; i < {size}; ++i) {target}.{dst}[i] = P->{src}[i];\n"
                   for dst, src, size in fields)


def _renamed(c: CBlock, prefix: str) -> str:
    return c.source.replace("SELF_", prefix)


# -- the ZOH-sampled plant -------------------------------------------------------------


@_emitter("plant_zoh")
def _plant_zoh(block: KernelBlock) -> CBlock:
    """``x_{k+1}``: (1)-(3) over ``[t_k, t_k + Ts]`` with ``u_k`` held (module notes of
    :mod:`fjctl.digital.plant`), the disturbance added inside the period."""
    from .emitters import _plant

    model = _robot_model(block)
    n = model.n
    nx = 4 * n
    assert block.kernel_key is not None
    _, _, m, max_steps, n_dist, breaks, dist_key = block.kernel_key
    params = list(block.params.items())
    robot_fields = params[:4]  # p, K, J, scale: the continuous plant's parameters
    continuous = _plant(block)
    parts = [_struct(robot_fields, "SELF_c_"), _renamed(continuous, "SELF_c_")]
    dist_fields = params[7:7 + n_dist]
    forcing = ""
    ctx_dist = ""
    copy = _copy_fields("c.Pc", [(k, k, field_size(v)) for k, v in robot_fields])
    runtime: tuple[str, ...] = ("zoh",)
    break_lines = ""
    n_breaks = 0
    if dist_key is not None:
        if not isinstance(dist_key, tuple) or not dist_key or dist_key[0] not in _EMITTERS:
            raise NotCompilable(f"block {block.name!r}: its disturbance has no C emitter "
                                f"(kernel key {dist_key!r})")
        signal = _Signal(f"{block.name}.disturbance",
                         {k[len("disturbance_"):]: v for k, v in dist_fields}, dist_key)
        emitted = _EMITTERS[dist_key[0]](cast(KernelBlock, signal))
        runtime += tuple(r for r in emitted.runtime if r not in runtime)
        keys = list(signal.params)
        parts += [_struct(list(signal.params.items()), "SELF_d_"),
                  _renamed(emitted, "SELF_d_")]
        ctx_dist = "    SELF_d_params Pd;\n"
        copy += _copy_fields("c.Pd", [(k, f"disturbance_{k}", field_size(v))
                                      for k, v in signal.params.items()])
        forcing = f"""    double d[{2 * n}], none[1] = {{0.0}};
    SELF_d_eval(t, none, none, &c->Pd, none, d);
    /* The disturbance adds to u[n:3n] = [d_link, d_motor]. */
    for (int i = 0; i < {2 * n}; ++i) c->ue[{n} + i] = c->u[{n} + i] + d[i];
"""
        for b in breaks:
            key = keys[b]
            size = field_size(signal.params[key])
            break_lines += "".join(f"    breaks[{n_breaks + i}] = P->disturbance_{key}[{i}];\n"
                                   for i in range(size))
            n_breaks += size
    rhs_input = "c->ue" if forcing else "c->u"
    parts.append(f"""
typedef struct {{
    SELF_c_params Pc;
{ctx_dist}    const double *u;
    double ue[{3 * n}];
    double y[{nx}];
}} SELF_ctx;

/* The continuous plant's right-hand side with u held (and the disturbance at t). */
static void SELF_rhs(void *vctx, double t, const double *x, double *dx) {{
    SELF_ctx *c = (SELF_ctx *)vctx;
{forcing}    SELF_c_eval(t, x, {rhs_input}, &c->Pc, dx, c->y);
}}

static void SELF_output(double t, const double *x, const SELF_params *P, double *y) {{
    (void)t; (void)P;
    for (int i = 0; i < {nx * m}; ++i) y[i] = x[i];
}}

/* x_(k+1) = x_k + int f(x(s), u_k + w(s)) ds over the period; the state at
 * j Ts / m, j = 1..m-1, kept as the intersample states (all NaN on failure). */
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    SELF_ctx c;
    double X[{nx * m}], work[{12 * nx}], breaks[{max(n_breaks, 1)}] = {{0.0}},
           cuts[{max(n_breaks, 1)}];
    long steps;
{copy}    c.u = u;
    for (int i = 0; i < {3 * n}; ++i) c.ue[i] = u[i];
{break_lines}    (void)fj_zoh_period({nx}, SELF_rhs, &c, t, x, P->Ts[0], P->rtol[0], P->atol[0],
                        {m}, {int(max_steps)}L, breaks, {n_breaks}, cuts, work, X, &steps);
    for (int i = 0; i < {nx}; ++i) dx[i] = X[{(m - 1) * nx} + i];
    for (int j = 0; j < {m - 1}; ++j)
        for (int i = 0; i < {nx}; ++i) dx[{nx} * (j + 1) + i] = X[j * {nx} + i];
    SELF_output(t, x, P, y);
}}
""")
    return CBlock("\n".join(parts), (model,), runtime)


# -- discrete controllers --------------------------------------------------------------


def _groups(block: KernelBlock, cont: KernelBlock) -> list[tuple[int, int, Any]]:
    """``(start, size, rule)`` of each state group of the wrapped controller."""
    from ..digital.controllers import STATE_DISCRETISATIONS, _group_dims

    contract = cont.info["contract"]
    robot = block.info["robot"]
    dims = {"n": robot.n, "np": len(robot.parameters), **_group_dims(contract, cont)}
    out, start = [], 0
    for group in contract.states:
        size = len(group.labels(dims))
        out.append((start, size, STATE_DISCRETISATIONS[group.base]))
        start += size
    if start != len(cont.states):
        raise NotCompilable(f"block {block.name!r}: its state groups do not cover its states")
    return out


@_emitter("digital_controller")
def _digital_controller(block: KernelBlock) -> CBlock:
    """The continuous law at the sample, the states advanced per group, the delay register.

    The discretisations are those of :data:`fjctl.digital.controllers.STATE_DISCRETISATIONS`:
    forward Euler for the weight laws (35), the exact ZOH lag
    ``x + Ts phi(lambda Ts) dx/dt`` for the ``dh_s/dt`` filter and the
    momentum observer.
    """
    cont: KernelBlock = block.info["continuous"].block
    wrapped = emit_block(cont)
    assert block.kernel_key is not None
    _, _, quantised, delay, _signature = block.kernel_key
    n = block.info["robot"].n
    nc, nu, ny = len(cont.states), len(cont.inputs), len(cont.outputs)
    c_fields = list(cont.params)
    if list(block.params)[:len(c_fields)] != c_fields:
        raise NotCompilable(f"block {block.name!r}: the continuous parameters do not lead")
    quantise = ""
    if quantised:
        for base in ("q", "theta"):
            s = list(cont.inputs).index(f"{base}[0]")
            quantise += (f"    for (int i = 0; i < {n}; ++i)\n"
                         f"        uq[{s} + i] = rint(u[{s} + i] / P->resolution[i]) "
                         f"* P->resolution[i];\n")
    advance = f"    for (int i = 0; i < {nc}; ++i) xn[i] = x[i] + ts * dx[i];\n" if nc else ""
    for start, size, rule in _groups(block, cont):
        if rule.kind != "exact_linear":
            continue
        rate = f"1.0 / P->c.{rule.decay}[r]" if rule.time_constant else f"P->c.{rule.decay}[r]"
        advance += f"""    for (int r = 0; r < {size}; ++r) {{
        double rate = {rate}, z = rate * ts;
        /* phi(z) = (1 - e^-z) / z, by expm1 */
        xn[{start} + r] = x[{start} + r] + ts * (-expm1(-z) / z) * dx[{start} + r];
    }}
"""
    law = f"""
/* The continuous law at the sampled (measured) inputs; xn the controller's
 * states at the next sample. */
static void SELF_law(double t, const double *x, const double *u, const SELF_params *P,
                     double *xn, double *y) {{
    double uq[{max(nu, 1)}], dx[{max(nc, 1)}], ts = P->Ts[0];
    for (int i = 0; i < {nu}; ++i) uq[i] = u[i];
{quantise}    SELF_c_eval(t, x, uq, &P->c, dx, y);
    (void)xn; (void)ts;
{advance}}}
"""
    initialize = _initialize_source(block, cont, nu, nc, ny, delay, quantise)
    if delay:
        oldest = nc + (delay - 1) * ny
        tail = f"""
static void SELF_output(double t, const double *x, const SELF_params *P, double *y) {{
    (void)t; (void)P;
    for (int i = 0; i < {ny}; ++i) y[i] = x[{oldest} + i];
}}

/* The register [y_(k-1), ..., y_(k-d)] shifted: this sample's outputs enter it,
 * the oldest leaves it as the output. */
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    SELF_law(t, x, u, P, dx, dx + {nc});
    for (int i = 0; i < {(delay - 1) * ny}; ++i) dx[{nc + ny} + i] = x[{nc} + i];
    SELF_output(t, x, P, y);
}}
"""
    else:
        tail = """
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {
    SELF_law(t, x, u, P, dx, y);
}
"""
    # SELF_c_params, the sampled block's struct, comes with SELF_params (params_struct).
    source = "\n".join([_renamed(wrapped, "SELF_c_"), law, tail, initialize])
    return CBlock(source, wrapped.models, wrapped.runtime)


def _initialize_source(block: KernelBlock, cont: KernelBlock, nu: int, nc: int, ny: int,
                       delay: int, quantise: str) -> str:
    """``SELF_initialize``: the controller's input-dependent initial states, in place.

    The C twin of :func:`fjctl.digital.controllers.initial_state` for an
    exported controller (simulations start from the state Python
    computes): SMC+DO's momentum observer at ``sigma(0) = (M + J) dq(0)``,
    found as ``d_hat / K_o`` of the law evaluated at ``sigma = 0``, then the
    ``dh_s/dt`` filter at ``w(0) = h_s(0)``, found as ``tau`` times its rate
    at ``w = 0``, then (with a delay) the held outputs at those states.
    Empty for a controller whose initial state does not depend on its inputs.
    """
    groups = {rule_base: (start, size) for (start, size, _), rule_base in
              zip(_groups(block, cont), [g.base for g in cont.info["contract"].states],
                  strict=True)}
    steps = []
    if "sigma" in groups and "d_hat[0]" in cont.outputs:
        start, size = groups["sigma"]
        d_hat = list(cont.outputs).index("d_hat[0]")
        steps.append(f"""    for (int i = 0; i < {size}; ++i) x[{start} + i] = 0.0;
    SELF_c_eval(t, x, uq, &P->c, dx, y);
    /* d_hat = K_o ((M + J) dq - sigma) at sigma = 0 */
    for (int i = 0; i < {size}; ++i) x[{start} + i] = y[{d_hat} + i] / P->c.K_o[i];
""")
    if "hs_filt" in groups and "tau_f" in cont.params:
        start, size = groups["hs_filt"]
        steps.append(f"""    for (int i = 0; i < {size}; ++i) x[{start} + i] = 0.0;
    SELF_c_eval(t, x, uq, &P->c, dx, y);
    /* the filter's rate (h_s - w) / tau_f at w = 0 */
    for (int i = 0; i < {size}; ++i) x[{start} + i] = P->c.tau_f[i] * dx[{start} + i];
""")
    if not steps and not delay:
        return ""
    held = ""
    if delay:
        held = f"""    SELF_c_eval(t, x, uq, &P->c, dx, y);
    for (int j = 0; j < {delay}; ++j)
        for (int i = 0; i < {ny}; ++i) x[{nc} + j * {ny} + i] = y[i];
"""
    return f"""
/* The initial states that depend on the first samples u (see the emitter). */
static void SELF_initialize(double t, double *x, const double *u, const SELF_params *P) {{
    double uq[{max(nu, 1)}], dx[{max(nc, 1)}], y[{max(ny, 1)}];
    for (int i = 0; i < {nu}; ++i) uq[i] = u[i];
{quantise}{"".join(steps)}{held}}}
"""


# -- the discrete EKF ------------------------------------------------------------------


def _covariance_prediction(m: int) -> str:
    """``P^- = Phi P^+ Phi^T + Q_d`` of a discrete EKF, upper triangle into ``dx[idx:]``.

    ``Phi = expm(F Ts)`` from the Jacobian ``F`` of the period's end state
    (``F`` scaled in place), ``APA`` the updated covariance ``P^+``, ``W``
    and ``work`` the caller's scratch; entries ``[r, c]`` and ``[c, r]``
    averaged, so ``P^-`` is exactly symmetric.  Zeros of ``Phi`` are
    skipped (the same sums for finite entries).
    """
    return f"""    for (int i = 0; i < {m * m}; ++i) F[i] *= Ts;
    fj_expm({m}, F, Phi, work);
    for (int i = 0; i < {m * m}; ++i) W[i] = 0.0;
    for (int r = 0; r < {m}; ++r)
        for (int s = 0; s < {m}; ++s) {{
            double a = Phi[r * {m} + s];
            if (a != 0.0)
                for (int c = 0; c < {m}; ++c) W[r * {m} + c] += a * APA[s * {m} + c];
        }}
    for (int r = 0; r < {m}; ++r)
        for (int c = r; c < {m}; ++c, ++idx) {{
            /* (Phi P+ Phi^T)[r, c] and [c, r] averaged: exactly symmetric. */
            double acc1 = 0.0, acc2 = 0.0;
            for (int s = 0; s < {m}; ++s) {{
                acc1 += W[r * {m} + s] * Phi[c * {m} + s];
                acc2 += W[c * {m} + s] * Phi[r * {m} + s];
            }}
            dx[idx] = 0.5 * (acc1 + acc2) + 0.5 * (P->Q[r * {m} + c] + P->Q[c * {m} + r]);
        }}
"""


def _predict_source(m: int) -> str:
    """``SELF_predict``: a discrete EKF's state over one period (adaptive or RK4 substeps).

    The same model integration for every measurement model: ``SELF_model``
    and ``SELF_model_ctx`` are the filter's (39)/(46), with the held torque.
    """
    steps = int(_ekf_max_steps())
    return f"""/* The state over one period: adaptive (substeps = 0) or substeps RK4 steps. */
static void SELF_predict(double t, const double *xp, const double *tau, const SELF_params *P,
                         double *xn) {{
    SELF_model_ctx c;
    int nsub = (int)P->substeps[0];
    double Ts = P->Ts[0];
    c.P = P;
    c.tau = tau;
    if (nsub == 0) {{
        double work[{12 * m}], cuts[1] = {{0.0}};
        long steps;
        (void)fj_zoh_period({m}, SELF_model, &c, t, xp, Ts, P->rtol[0], P->atol[0], 1,
                            {steps}L, cuts, 0, cuts, work, xn, &steps);
    }} else {{
        double h = Ts / nsub, tmp[{m}], k1[{m}], k2[{m}], k3[{m}], k4[{m}];
        for (int i = 0; i < {m}; ++i) xn[i] = xp[i];
        for (int step = 0; step < nsub; ++step) {{
            SELF_model(&c, t, xn, k1);
            for (int i = 0; i < {m}; ++i) tmp[i] = xn[i] + 0.5 * h * k1[i];
            SELF_model(&c, t, tmp, k2);
            for (int i = 0; i < {m}; ++i) tmp[i] = xn[i] + 0.5 * h * k2[i];
            SELF_model(&c, t, tmp, k3);
            for (int i = 0; i < {m}; ++i) tmp[i] = xn[i] + h * k3[i];
            SELF_model(&c, t, tmp, k4);
            for (int i = 0; i < {m}; ++i)
                xn[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }}
    }}
}}

"""


@_emitter("discrete_ekf")
def _discrete_ekf(block: KernelBlock) -> CBlock:
    """One filter cycle (:mod:`fjctl.digital.ekf`): update with ``y_k``, predict to ``k + 1``.

    The loop form of :func:`fjctl.digital.ekf.discrete_ekf_kernels`: the
    gain ``L^T = S^-1 H P^-`` with ``S = H P^- H^T + R_d`` (the update of
    (42)-(44) per sample), the Joseph-form posterior, the model (39) or
    (46) over the period with the torque held (Dormand-Prince to
    ``rtol``/``atol``, or ``substeps`` RK4 steps) and ``P^-_{k+1} = Phi
    P^+ Phi^T + Q_d``, ``Phi = expm(F Ts)`` with ``F`` the Jacobian (40),
    the exact new-state one or (47).
    """
    from .emitters import _ekf_model_functions, ekf_options

    if ekf_options(block) != ("motor", False):
        return _discrete_ekf_general(block)
    model = _robot_model(block)
    n = model.n
    m, ny = 4 * n, 2 * n
    off = m - ny
    assert block.kernel_key is not None
    state = str(block.kernel_key[2])
    dynamics, jacobian = _ekf_model_functions(block, model.prefix)
    q_outputs = "" if state == "conventional" else f"""    for (int i = 0; i < {n}; ++i) {{
        /* (3): q = theta + Z/K, dq = dtheta + dZ/K */
        y[{m} + i] = xp[{2 * n} + i] + xp[i] / P->K[i];
        y[{m + n} + i] = xp[{3 * n} + i] + xp[{n} + i] / P->K[i];
    }}
"""
    source = f"""
typedef struct {{ const SELF_params *P; const double *tau; }} SELF_model_ctx;

/* The filter's model (39) or (46) with the torque held. */
static void SELF_model(void *vctx, double t, const double *x, double *dx) {{
    const SELF_model_ctx *c = (const SELF_model_ctx *)vctx;
    (void)t;
    {dynamics}(x, c->tau, c->P->p, c->P->K, c->P->J, c->P->scale, dx);
}}

/* P^- from its triangle and L^T = S^-1 H P^-, S = H P^- H^T + R_d; then the
 * posterior estimate x^+ = x^- + L (y - H x^-). */
static void SELF_posterior(const double *x, const double *u, const SELF_params *P, double *Ps,
                           double *Lt, double *xp) {{
    double S[{ny * ny}];
    int piv[{ny}], idx = {m};
    for (int r = 0; r < {m}; ++r)
        for (int c = r; c < {m}; ++c, ++idx) Ps[r * {m} + c] = Ps[c * {m} + r] = x[idx];
    for (int r = 0; r < {ny}; ++r)
        for (int c = 0; c < {ny}; ++c)
            S[r * {ny} + c] = Ps[({off} + r) * {m} + {off} + c] + P->R[r * {ny} + c];
    fj_pivoted_lu({ny}, S, piv);
    fj_pivoted_lu_solve_rows({ny}, {m}, S, piv, Ps, {off}, Lt);
    for (int r = 0; r < {m}; ++r) {{
        double acc = x[r];
        for (int s = 0; s < {ny}; ++s) acc += Lt[s * {m} + r] * (u[s] - x[{off} + s]);
        xp[r] = acc;
    }}
}}

static void SELF_outputs(const double *xp, const SELF_params *P, double *y) {{
    (void)P;
    for (int i = 0; i < {m}; ++i) y[i] = xp[i];
{q_outputs}}}

/* The outputs (the posterior) from the states and the measurement alone. */
static void SELF_direct_output(double t, const double *x, const double *u,
                               const SELF_params *P, double *y) {{
    double Ps[{m * m}], Lt[{ny * m}], xp[{m}];
    (void)t;
    SELF_posterior(x, u, P, Ps, Lt, xp);
    SELF_outputs(xp, P, y);
}}

{_predict_source(m)}
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    double Ps[{m * m}], Lt[{ny * m}], xp[{m}], AP[{m * m}], APA[{m * m}], LR[{m * ny}];
    double F[{m * m}], Phi[{m * m}], W[{m * m}], work[{12 * m * m + 2 * m}];
    const double *tau = u + {ny};
    double Ts = P->Ts[0];
    int idx = {m};
    SELF_posterior(x, u, P, Ps, Lt, xp);
    SELF_outputs(xp, P, y);
    /* Joseph form P+ = A P A^T + L R L^T, A = I - L H: A P = P - L (H P),
     * (A P) A^T = A P - (A P H^T) L^T. */
    for (int i = 0; i < {m * m}; ++i) AP[i] = Ps[i];
    for (int r = 0; r < {m}; ++r)
        for (int s = 0; s < {ny}; ++s) {{
            double a = Lt[s * {m} + r];
            if (a != 0.0)
                for (int c = 0; c < {m}; ++c) AP[r * {m} + c] -= a * Ps[({off} + s) * {m} + c];
        }}
    for (int i = 0; i < {m * m}; ++i) APA[i] = AP[i];
    for (int r = 0; r < {m}; ++r)
        for (int s = 0; s < {ny}; ++s) {{
            double a = AP[r * {m} + {off} + s];
            for (int c = 0; c < {m}; ++c) APA[r * {m} + c] -= a * Lt[s * {m} + c];
        }}
    for (int i = 0; i < {m * ny}; ++i) LR[i] = 0.0;
    for (int r = 0; r < {m}; ++r)
        for (int s = 0; s < {ny}; ++s) {{
            double a = Lt[s * {m} + r];
            for (int c = 0; c < {ny}; ++c) LR[r * {ny} + c] += a * P->R[s * {ny} + c];
        }}
    for (int r = 0; r < {m}; ++r)
        for (int s = 0; s < {ny}; ++s) {{
            double a = LR[r * {ny} + s];
            for (int c = 0; c < {m}; ++c) APA[r * {m} + c] += a * Lt[s * {m} + c];
        }}
    /* Prediction: the state over the period, the covariance through Phi. */
    SELF_predict(t, xp, tau, P, dx);
    {jacobian}(xp, tau, P->p, P->K, P->J, P->scale, F);
{_covariance_prediction(m)}}}
"""
    return CBlock(source, (model,), ("laws", "zoh", "expm"))


def _ekf_max_steps() -> int:
    """The step cap of the EKF's state prediction (``period_integrator``'s default)."""
    from ..digital.zoh import DEFAULT_MAX_STEPS

    return DEFAULT_MAX_STEPS


def _discrete_ekf_general(block: KernelBlock) -> CBlock:
    """One filter cycle with any measurement model or the disturbance state.

    The C twin of :func:`fjctl.digital.ekf._general_kernels`: ``S = H P^-
    H^T + R_d``, ``L^T = S^-1 H P^-``, the Joseph form with ``A = I - L H``,
    the model (or the model augmented with the disturbance state) over the
    period and ``P^-_{k+1} = Phi P^+ Phi^T + Q_d``.
    """
    from ..sensors import measurement_size
    from .emitters import ekf_model_parts, ekf_options

    model = _robot_model(block)
    n = model.n
    sensors, disturbance = ekf_options(block)
    m, ny = (5 if disturbance else 4) * n, measurement_size(n, sensors)
    source = ekf_model_parts(block, model) + f"""
typedef struct {{ const SELF_params *P; const double *tau; }} SELF_model_ctx;

static void SELF_model(void *vctx, double t, const double *x, double *dx) {{
    const SELF_model_ctx *c = (const SELF_model_ctx *)vctx;
    (void)t;
    SELF_dyn(x, c->tau, c->P, dx);
}}

/* P^-, H, L^T = S^-1 H P^- with S = H P^- H^T + R_d, and x^+ = x^- + L (y - H x^-). */
static void SELF_posterior(const double *x, const double *u, const SELF_params *P, double *Ps,
                           double *H, double *Lt, double *xp) {{
    double HP[{ny * m}], S[{ny * ny}], nu[{ny}];
    int piv[{ny}], idx = {m};
    for (int r = 0; r < {m}; ++r)
        for (int c = r; c < {m}; ++c, ++idx) Ps[r * {m} + c] = Ps[c * {m} + r] = x[idx];
    SELF_H(P, H);
    for (int s = 0; s < {ny}; ++s)
        for (int c = 0; c < {m}; ++c) {{
            double acc = 0.0;
            for (int r = 0; r < {m}; ++r) acc += H[s * {m} + r] * Ps[r * {m} + c];
            HP[s * {m} + c] = acc;
        }}
    for (int r = 0; r < {ny}; ++r)
        for (int c = 0; c < {ny}; ++c) {{
            double acc = 0.0;
            for (int s = 0; s < {m}; ++s) acc += HP[r * {m} + s] * H[c * {m} + s];
            S[r * {ny} + c] = acc + P->R[r * {ny} + c];
        }}
    fj_pivoted_lu({ny}, S, piv);
    fj_pivoted_lu_solve_rows({ny}, {m}, S, piv, HP, 0, Lt);
    for (int s = 0; s < {ny}; ++s) {{
        double acc = 0.0;
        for (int r = 0; r < {m}; ++r) acc += H[s * {m} + r] * x[r];
        nu[s] = u[s] - acc;
    }}
    for (int r = 0; r < {m}; ++r) {{
        double acc = 0.0;
        for (int s = 0; s < {ny}; ++s) acc += Lt[s * {m} + r] * nu[s];
        xp[r] = x[r] + acc;
    }}
}}

static void SELF_direct_output(double t, const double *x, const double *u,
                               const SELF_params *P, double *y) {{
    double Ps[{m * m}], H[{ny * m}], Lt[{ny * m}], xp[{m}];
    (void)t;
    SELF_posterior(x, u, P, Ps, H, Lt, xp);
    SELF_estimate_outputs(xp, P, y);
}}

{_predict_source(m)}
static void SELF_eval(double t, const double *x, const double *u, const SELF_params *P,
                      double *dx, double *y) {{
    double Ps[{m * m}], H[{ny * m}], Lt[{ny * m}], xp[{m}], A[{m * m}], AP[{m * m}];
    double APA[{m * m}], LR[{m * ny}], F[{m * m}], Phi[{m * m}], W[{m * m}];
    double work[{12 * m * m + 2 * m}];
    const double *tau = u + {ny};
    double Ts = P->Ts[0];
    int idx = {m};
    SELF_posterior(x, u, P, Ps, H, Lt, xp);
    SELF_estimate_outputs(xp, P, y);
    /* Joseph form P+ = A P A^T + L R L^T, A = I - L H. */
    for (int r = 0; r < {m}; ++r)
        for (int c = 0; c < {m}; ++c) {{
            double acc = 0.0;
            for (int s = 0; s < {ny}; ++s) acc += Lt[s * {m} + r] * H[s * {m} + c];
            A[r * {m} + c] = (r == c ? 1.0 : 0.0) - acc;
        }}
    for (int r = 0; r < {m}; ++r)
        for (int c = 0; c < {m}; ++c) {{
            double acc = 0.0;
            for (int s = 0; s < {m}; ++s) acc += A[r * {m} + s] * Ps[s * {m} + c];
            AP[r * {m} + c] = acc;
        }}
    for (int r = 0; r < {m}; ++r)
        for (int c = 0; c < {m}; ++c) {{
            double acc = 0.0;
            for (int s = 0; s < {m}; ++s) acc += AP[r * {m} + s] * A[c * {m} + s];
            APA[r * {m} + c] = acc;
        }}
    for (int r = 0; r < {m}; ++r)
        for (int c = 0; c < {ny}; ++c) {{
            double acc = 0.0;
            for (int s = 0; s < {ny}; ++s) acc += Lt[s * {m} + r] * P->R[s * {ny} + c];
            LR[r * {ny} + c] = acc;
        }}
    for (int r = 0; r < {m}; ++r)
        for (int c = 0; c < {m}; ++c) {{
            double acc = 0.0;
            for (int s = 0; s < {ny}; ++s) acc += LR[r * {ny} + s] * Lt[s * {m} + c];
            APA[r * {m} + c] += acc;
        }}
    SELF_predict(t, xp, tau, P, dx);
    SELF_jac(xp, tau, P, F);
{_covariance_prediction(m)}}}
"""
    return CBlock(source, (model,), ("laws", "zoh", "expm"))
