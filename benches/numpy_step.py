#!/usr/bin/env python3
"""Vectorised NumPy restatement of `Simulator::step` (explicit Euler-Maruyama, per-component
clamps, box boundary, exact herder->target sum), stepping E independent episodes of (n, m) at once.

The reference point for the Rust benchmark: same equations, same paper parameters, noise from
NumPy's default generator (PCG64, not ChaCha8, so trajectories are not comparable bit for bit;
only the cost is). Single-threaded BLAS is irrelevant here (no matrix products).

    python3 -m venv /tmp/np-venv && /tmp/np-venv/bin/pip install numpy
    /tmp/np-venv/bin/python benches/numpy_step.py --episodes 256 --n 2 --m 5
"""
import argparse
import time

import numpy as np

DT, L, VMAX_T, VMAX_H = 0.05, 100.0, 1.0, 5.0
SIGMA, ZETA, BETA, C, LAM = 1.0, 1.0, 5.0, 20.0, 2.5


def disc(rng, shape, radius):
    """Radius-uniform disc (the paper's validation law)."""
    r = radius * rng.random(shape)
    a = 2 * np.pi * rng.random(shape)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def step(H, T, V, U, rng):
    d = T[:, :, None, :] - H[:, None, :, :]  # (E, m, n, 2)
    r = np.sqrt((d * d).sum(-1))  # (E, m, n)
    w = 0.5 * (1.0 - np.tanh(BETA * (r - LAM) / LAM))
    with np.errstate(divide="ignore", invalid="ignore"):
        coef = np.where(r > 0.0, w / r, 0.0)  # herder on target: zero force
    f = (d * coef[..., None]).sum(2)  # (E, m, 2)
    noise = rng.standard_normal(V.shape)
    V_new = V + (C * f - ZETA * V) * DT + SIGMA * np.sqrt(DT) * noise
    np.clip(V_new, -VMAX_T, VMAX_T, out=V_new)
    T = np.clip(T + V * DT, -L, L)
    H = np.clip(H + np.clip(U, -VMAX_H, VMAX_H) * DT, -L, L)
    return H, T, V_new


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=256)
    ap.add_argument("--n", type=int, default=2)
    ap.add_argument("--m", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    E, n, m = a.episodes, a.n, a.m
    H = disc(rng, (E, n), L / 2)
    T = disc(rng, (E, m), L / 2)
    V = np.zeros_like(T)
    U = np.zeros_like(H)
    H, T, V = step(H, T, V, U, rng)  # warm-up
    best = float("inf")
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        for _ in range(a.steps):
            H, T, V = step(H, T, V, U, rng)
        best = min(best, time.perf_counter() - t0)
    ts = E * m * a.steps / best
    print(f"numpy {np.__version__}: {E} episodes x ({n}, {m}), {a.steps} steps, best of {a.repeats}: "
          f"{best:.3f} s -> {E * a.steps / best:.3e} episode-steps/s, {ts:.3e} target-steps/s")


if __name__ == "__main__":
    main()
