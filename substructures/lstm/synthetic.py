"""A small synthetic dataset in the layout of the real one: a linear 2-DOF quarter car.

Body (mass m_b) on the secondary spring k_s and the front damper, bogie (m_t) on the primary
spring k_p and damper c_p, the rail profile r under the bogie:

    m_b z̈_b = −k_s (z_b − z_t) − F_ss
    m_t z̈_t = +k_s (z_b − z_t) + F_ss − k_p (z_t − r) − c_p ż_t

discretised exactly (zero-order hold) at dt. Step semantics are the dataset's (DESIGN.md):
step k holds F_ss(k−1) and r(k) over [t_{k−1}, t_k] and returns y(k) = [u_ss, a_body,
v_body, v_bogie] at t_k. The damper force is closed-loop, per condition a viscous grade plus a
Coulomb-like tanh term and a small random force, so the inputs look like the real ones:
F_ss(k) = c·u̇(k) + f_c·tanh(u̇(k)/v_0) + noise. It lets the LSTM code be tested (and
demonstrated) without the train-bridge model; its accuracy says nothing about that model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

__all__ = ["SyntheticDataset", "quarter_car_dataset"]


@dataclass(frozen=True)
class SyntheticDataset:
    """Arrays and descriptions in the argument order of ``daemon.store.dataset.write_dataset``."""

    inputs: np.ndarray
    outputs: np.ndarray
    time: np.ndarray
    conditions: list[dict[str, Any]]
    split: dict[str, list[int]]


def quarter_car_dataset(
    n_conditions: int = 10,
    n_steps: int = 1000,
    *,
    dt: float = 0.002,
    seed: int = 0,
    split: tuple[float, float, float] = (0.6, 0.2, 0.2),
    body_mass: float = 10_000.0,
    bogie_mass: float = 1_500.0,
    secondary_stiffness: float = 250e3,
    primary_stiffness: float = 2.4e6,
    primary_damping: float = 2.6e4,
    coulomb_force: float = 300.0,
) -> SyntheticDataset:
    """Simulate ``n_conditions`` seeded conditions of the quarter car.

    Parameters
    ----------
    n_conditions, n_steps : int
        Samples and steps per sample.
    dt : float
        Step (s).
    seed : int
        Seeds the profiles, the damping grades, the force noise and the split.
    split : tuple of float
        Train / validation / test fractions (each split gets at least one sample when
        ``n_conditions >= 3``).
    body_mass, bogie_mass : float
        m_b, m_t (kg).
    secondary_stiffness, primary_stiffness : float
        k_s, k_p (N/m).
    primary_damping : float
        c_p (N·s/m).
    coulomb_force : float
        f_c of the damper's tanh term (N).
    """
    if n_conditions < 1 or n_steps < 2:
        raise ValueError("need at least one condition and two steps")
    rng = np.random.default_rng(seed)
    mb, mt, ks, kp, cp = (
        body_mass,
        bogie_mass,
        secondary_stiffness,
        primary_stiffness,
        primary_damping,
    )
    # state s = [z_b, z_t, v_b, v_t]; inputs w = [F_ss, r]
    a = np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 0, 1],
            [-ks / mb, ks / mb, 0, 0],
            [ks / mt, -(ks + kp) / mt, 0, -cp / mt],
        ]
    )
    b = np.array([[0, 0], [0, 0], [-1 / mb, 0], [1 / mt, kp / mt]])
    m = np.zeros((6, 6))
    m[:4, :4] = a * dt
    m[:4, 4:] = b * dt
    e = scipy.linalg.expm(m)
    ad, bd = e[:4, :4], e[:4, 4:]
    t = np.arange(n_steps) * dt
    inputs = np.empty((n_conditions, n_steps, 2))
    outputs = np.empty((n_conditions, n_steps, 4))
    conditions: list[dict[str, Any]] = []
    freqs = np.linspace(0.3, 25.0, 60)
    for i in range(n_conditions):
        c = float(rng.uniform(5e3, 60e3))
        phases = rng.uniform(0, 2 * np.pi, freqs.size)
        amps = 1.5e-3 * (freqs / freqs[0]) ** -1.2
        r = (amps[None, :] * np.cos(2 * np.pi * freqs[None, :] * t[:, None] + phases)).sum(axis=1)
        r *= 0.5 * (1 - np.cos(np.pi * np.clip(t / 0.4, 0, 1)))  # taper the start
        noise = rng.normal(0.0, 150.0, n_steps)
        s = np.zeros(4)
        f_prev = 0.0
        for k in range(n_steps):
            w = np.array([f_prev, r[k]])
            s = ad @ s + bd @ w
            z_b, z_t, v_b, v_t = s
            acc_b = (-ks * (z_b - z_t) - f_prev) / mb
            inputs[i, k] = w
            outputs[i, k] = (z_b - z_t, acc_b, v_b, v_t)
            du = v_b - v_t
            f_prev = c * du + coulomb_force * np.tanh(du / 0.01) + noise[k]
        conditions.append({"damping": c, "seed": seed, "kind": "quarter_car"})
    perm = rng.permutation(n_conditions)
    n_tr = round(split[0] * n_conditions)
    n_va = round(split[1] * n_conditions)
    if n_conditions >= 3:
        n_tr = min(max(n_tr, 1), n_conditions - 2)
        n_va = min(max(n_va, 1), n_conditions - n_tr - 1)
    parts = {
        "train": sorted(perm[:n_tr].tolist()),
        "validation": sorted(perm[n_tr : n_tr + n_va].tolist()),
        "test": sorted(perm[n_tr + n_va :].tolist()),
    }
    return SyntheticDataset(inputs, outputs, t, conditions, parts)
