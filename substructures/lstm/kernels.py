"""The LSTM substructure's per-step kernels, compiled (:mod:`substructures.compiled`).

One module, because a cached kernel holds the kernels it calls and numba checks only its own
file for changes:

- :func:`feature_step`: the network's raw features of one step
  (:class:`~substructures.lstm.feature_step.FeatureStepper`);
- :func:`linear_path_step`: the linear path's filter bank and template, one step
  (:class:`~substructures.lstm.linear_path.LinearPathStepper`);
- :func:`predictor_step`: features, every LSTM layer (:func:`lstm_layer`), the head and the
  linear path of one step (:class:`~substructures.lstm.predictor.StatefulPredictor`);
  :func:`predictor_run` calls it over a sequence.

Every kernel works in place on arrays its class makes once (float64 and int64, C-contiguous)
and cannot allocate (compiled without numba's runtime). The arithmetic is written out in
loops in the math's order: a matrix–vector product (:func:`mat_t_vec`) adds the products of
each output in the order of the inputs, the outputs independent sums, so the compiler
vectorises across outputs without reordering any sum.
"""

from __future__ import annotations

import math

import numpy as np

from substructures.compiled import njit

__all__ = [
    "F_K",
    "F_R_PREV",
    "I_INCREMENT",
    "I_POS",
    "I_STARTED",
    "I_STEP_SLOT",
    "feature_step",
    "linear_path_step",
    "lstm_layer",
    "mat_t_vec",
    "predictor_run",
    "predictor_step",
]

# slots of the feature stepper's integer state
I_INCREMENT = 0
"""1: the irregularity enters as Δr, 0: as r (constant)."""
I_STEP_SLOT = 1
"""Index of the step-index feature, −1 without one (constant)."""
I_STARTED = 2
"""0 before the first step of a test."""
I_POS = 3
"""The delay ring's slot of this step."""
# slots of its float state
F_R_PREV = 0
"""r(k−1) (m)."""
F_K = 1
"""The step index k, a float as the network sees it."""


@njit
def feature_step(
    f_ss: float,
    irregularity: float,
    delays: np.ndarray,
    ring: np.ndarray,
    istate: np.ndarray,
    fstate: np.ndarray,
    out: np.ndarray,
) -> None:
    """Write the raw features of the step with inputs F_ss(k−1) (N) and r(k) (m) into ``out``.

    ``delays`` (int64) are the rail delays (steps), ``ring`` the last ``max(delays) + 1``
    values of the irregularity feature (one slot without delays), ``istate`` and ``fstate``
    the state slots ``I_*`` and ``F_*``.
    """
    out[0] = f_ss
    started = istate[I_STARTED] != 0
    if istate[I_INCREMENT] != 0:
        r_feat = irregularity - fstate[F_R_PREV] if started else 0.0
    else:
        r_feat = irregularity
        if not started:  # the rail before the start is taken at the level r(0)
            ring[:] = irregularity
    fstate[F_R_PREV] = irregularity
    istate[I_STARTED] = 1
    out[1] = r_feat
    n_delays = delays.shape[0]
    if n_delays > 0:
        m = ring.shape[0]
        pos = istate[I_POS]
        ring[pos] = r_feat
        for i in range(n_delays):
            out[2 + i] = ring[(pos - delays[i] + m) % m]
        istate[I_POS] = (pos + 1) % m
    slot = istate[I_STEP_SLOT]
    if slot >= 0:
        out[slot] = fstate[F_K]
        fstate[F_K] += 1.0


@njit
def mat_t_vec(w: np.ndarray, n: int, x: np.ndarray, x_off: int, out: np.ndarray) -> None:
    """``out[i] = Σ_j w[j, i]·x[x_off + j]`` over j < n, each sum in the order of j.

    ``w`` is a transposed matrix (rows: inputs, columns: outputs). Four rows are taken per pass
    over ``out``, each row's product still added in turn, so the sums are those of the plain
    loop, with a quarter of its loads and stores of ``out``.
    """
    m = out.shape[0]
    for i in range(m):
        out[i] = 0.0
    j = 0
    while j + 4 <= n:
        v0 = x[x_off + j]
        v1 = x[x_off + j + 1]
        v2 = x[x_off + j + 2]
        v3 = x[x_off + j + 3]
        w0 = w[j]
        w1 = w[j + 1]
        w2 = w[j + 2]
        w3 = w[j + 3]
        for i in range(m):
            t = out[i]
            t += w0[i] * v0
            t += w1[i] * v1
            t += w2[i] * v2
            t += w3[i] * v3
            out[i] = t
        j += 4
    while j < n:
        v = x[x_off + j]
        wj = w[j]
        for i in range(m):
            out[i] += wj[i] * v
        j += 1


@njit
def linear_path_step(
    x: np.ndarray,
    poles: np.ndarray,
    weight: np.ndarray,
    template: np.ndarray,
    phi: np.ndarray,
    row: np.ndarray,
    y: np.ndarray,
) -> None:
    """y_lin(k) into ``y`` for the raw features ``x`` (n_in,) of step k.

    ``poles`` (P, 2) are [Re p, Im p], ``weight`` (n_in·(1 + 2P), n_out) and ``template``
    (T, n_out) the fitted path's; ``phi`` holds the regressors ``[x, Re s, Im s]`` (the
    states s (P, n_in) row-major), updated here as s ← p·s + x; ``row[0]`` is the template
    row of this step, advanced here and held at the last one.
    """
    n_in = x.shape[0]
    n_p = poles.shape[0]
    re0 = n_in
    im0 = n_in + n_p * n_in
    for j in range(n_p):
        pr = poles[j, 0]
        pi = poles[j, 1]
        for i in range(n_in):
            a = phi[re0 + j * n_in + i]
            b = phi[im0 + j * n_in + i]
            phi[re0 + j * n_in + i] = (pr * a - pi * b) + x[i]  # x is real: the real part only
            phi[im0 + j * n_in + i] = pr * b + pi * a
    for i in range(n_in):
        phi[i] = x[i]
    mat_t_vec(weight, phi.shape[0], phi, 0, y)
    k = row[0]
    for o in range(y.shape[0]):
        y[o] += template[k, o]
    if k + 1 < template.shape[0]:
        row[0] = k + 1


@njit
def lstm_layer(
    w: np.ndarray,
    b: np.ndarray,
    z: np.ndarray,
    off: int,
    n_in: int,
    c: np.ndarray,
    gates: np.ndarray,
) -> None:
    """One LSTM layer's step in place: input ``z[off : off + n_in]``, h at the next H of ``z``.

    ``w`` (≥ n_in + H, 4H) holds the gate weights transposed, rows [x, h], columns in the gate
    order (i, f, o, g); ``b`` (4H,) the summed biases. With a = W·[x, h] + b:
    i, f, o = σ(a) = 1/(1 + exp(−a)), g = tanh(a), c ← f·c + i·g, h = o·tanh(c).
    """
    n_h = c.shape[0]
    mat_t_vec(w, n_in + n_h, z, off, gates)
    for i in range(3 * n_h):
        gates[i] = 1.0 / (1.0 + math.exp(-(gates[i] + b[i])))
    for i in range(3 * n_h, 4 * n_h):
        gates[i] = math.tanh(gates[i] + b[i])
    h_off = off + n_in
    for i in range(n_h):
        ci = gates[n_h + i] * c[i] + gates[i] * gates[3 * n_h + i]
        c[i] = ci
        z[h_off + i] = gates[2 * n_h + i] * math.tanh(ci)


@njit
def predictor_step(
    u: np.ndarray,
    delays: np.ndarray,
    ring: np.ndarray,
    istate: np.ndarray,
    fstate: np.ndarray,
    weight: np.ndarray,
    bias: np.ndarray,
    z: np.ndarray,
    c: np.ndarray,
    gates: np.ndarray,
    head: np.ndarray,
    poles: np.ndarray,
    lin_weight: np.ndarray,
    template: np.ndarray,
    phi: np.ndarray,
    row: np.ndarray,
    y_lin: np.ndarray,
    y: np.ndarray,
) -> None:
    """One step of the stateful predictor: ``u`` = [F_ss(k−1) (N), r(k) (m)] → ``y`` = y(k), SI.

    ``weight`` (L, R, 4H) and ``bias`` (L, 4H) are the layers' (:func:`lstm_layer`; the rows
    of R past a layer's n_in + H are not read), with the input normalisation folded into
    layer 0, so ``z`` = [x, h_0, …, h_{L−1}] starts with the raw features and ``c`` (L, H)
    holds the cells. ``head`` (H + 1, n_out) is the de-normalised head transposed with its bias
    as the last row. Without a linear path ``poles`` has no rows; with one, y += y_lin
    (:func:`linear_path_step` on the first ``n_in`` raw features, into ``y_lin``). The other
    arrays are :func:`feature_step`'s.
    """
    n_layers, n_h = c.shape
    n_x = z.shape[0] - n_layers * n_h
    feature_step(u[0], u[1], delays, ring, istate, fstate, z[:n_x])
    off = 0
    for layer in range(n_layers):
        n_in = n_x if layer == 0 else n_h
        lstm_layer(weight[layer], bias[layer], z, off, n_in, c[layer], gates)
        off += n_in
    mat_t_vec(head, n_h, z, off, y)
    n_out = y.shape[0]
    for o in range(n_out):
        y[o] += head[n_h, o]
    if poles.shape[0] > 0:
        n_lin = lin_weight.shape[0] // (1 + 2 * poles.shape[0])
        linear_path_step(z[:n_lin], poles, lin_weight, template, phi, row, y_lin)
        for o in range(n_out):
            y[o] += y_lin[o]


@njit
def predictor_run(
    inputs: np.ndarray,
    out: np.ndarray,
    delays: np.ndarray,
    ring: np.ndarray,
    istate: np.ndarray,
    fstate: np.ndarray,
    weight: np.ndarray,
    bias: np.ndarray,
    z: np.ndarray,
    c: np.ndarray,
    gates: np.ndarray,
    head: np.ndarray,
    poles: np.ndarray,
    lin_weight: np.ndarray,
    template: np.ndarray,
    phi: np.ndarray,
    row: np.ndarray,
    y_lin: np.ndarray,
    y: np.ndarray,
) -> None:
    """:func:`predictor_step` over ``inputs`` (n_steps, 2) [F_ss(k−1), r(k)], rows of ``out``."""
    for k in range(inputs.shape[0]):
        predictor_step(
            inputs[k], delays, ring, istate, fstate, weight, bias, z, c,
            gates, head, poles, lin_weight, template, phi, row, y_lin, y,
        )  # fmt: skip
        for o in range(y.shape[0]):
            out[k, o] = y[o]
