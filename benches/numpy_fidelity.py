#!/usr/bin/env python3
"""Independent NumPy restatement of the fidelity check of issue 4: a driving network (PyTorch-layout
safetensors, 6-128-64-25, e.g. the authors' llc_dqn.safetensors) herding one target, n = m = 1,
written from the paper's equations and the reference README's conventions alone (no code shared
with the Rust crates): explicit Euler-Maruyama, force from H(k), T(k+1) = T(k) + V(k)dt, V clamped
per component to [-1, 1], herder command u = (bins[a // 5], bins[a % 5]), no box, all agents at
radius r ~ U(0, 50) with a uniform angle, V(0) = 0, success = within rho_G = 5 for N_t = 200
consecutive steps (tau* per eq. settling_time_def: a final streak that reaches N_h also counts).
All episodes are stepped at once; noise from NumPy's PCG64, so episodes are not the Rust ones.

    python3 -m venv /tmp/np-venv && /tmp/np-venv/bin/pip install numpy
    /tmp/np-venv/bin/python benches/numpy_fidelity.py ../shared/reference/authors-policies/llc_dqn.safetensors --seed 0
"""
import argparse
import json
import struct
import time

import numpy as np

DT, VMAX_T, VMAX_H, SIGMA, ZETA, BETA, C, LAM, RHO_G = 0.05, 1.0, 5.0, 1.0, 1.0, 5.0, 20.0, 2.5, 5.0


def load_safetensors(path):
    """The safetensors format: u64 header length, JSON header, raw little-endian tensors."""
    raw = open(path, "rb").read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    body = raw[8 + n:]
    out = {}
    for name, t in header.items():
        if name == "__metadata__":
            continue
        assert t["dtype"] == "F32", t
        a, b = t["data_offsets"]
        out[name] = np.frombuffer(body[a:b], dtype="<f4").reshape(t["shape"])
    return out


def layers(w):
    """(weight, bias) pairs in natural order of their prefixes (net.0, net.2, net.4)."""
    prefixes = sorted({k.rsplit(".", 1)[0] for k in w}, key=lambda p: [int(s) if s.isdigit() else s for s in p.split(".")])
    return [(w[p + ".weight"], w[p + ".bias"]) for p in prefixes]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("llc")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--horizon", type=int, default=2000)
    ap.add_argument("--settle", type=int, default=200)
    a = ap.parse_args()
    net = layers(load_safetensors(a.llc))
    bins = np.linspace(-VMAX_H, VMAX_H, 5)

    def greedy(x):
        x = x.astype(np.float32)
        for i, (W, b) in enumerate(net):
            x = x @ W.T + b
            if i + 1 < len(net):
                x = np.maximum(x, 0.0)
        return x.argmax(1)

    rng = np.random.default_rng(a.seed)
    E = a.episodes

    def disc():
        r = 50.0 * rng.random(E)
        t = 2 * np.pi * rng.random(E)
        return np.stack([r * np.cos(t), r * np.sin(t)], -1)

    t0 = time.perf_counter()
    H, T = disc(), disc()
    V = np.zeros((E, 2))
    start = np.where(np.linalg.norm(T, axis=1) <= RHO_G, 0, -1)  # first step of the current streak
    tau = np.full(E, -1)
    done = np.zeros(E, bool)
    for k in range(1, a.horizon + 1):
        act = greedy(np.concatenate([T, V, H], 1))
        U = np.stack([bins[act // 5], bins[act % 5]], 1)
        d = T - H
        r = np.linalg.norm(d, axis=1, keepdims=True)
        f = 0.5 * (1 - np.tanh(BETA * (r - LAM) / LAM)) * d / np.where(r > 0, r, 1.0)
        V_new = V + (C * f - ZETA * V) * DT + SIGMA * np.sqrt(DT) * rng.standard_normal((E, 2))
        T, V, H = T + V * DT, np.clip(V_new, -VMAX_T, VMAX_T), H + U * DT
        inside = np.linalg.norm(T, axis=1) <= RHO_G
        start = np.where(inside, np.where(start < 0, k, start), -1)
        settled = ~done & (start >= 0) & (k - start >= a.settle)
        tau = np.where(settled, start, tau)
        done |= settled  # finished episodes keep stepping; their result is frozen
    tau = np.where(~done & (start >= 0), start, tau)  # a final streak reaching N_h counts
    ok = tau >= 0
    print(json.dumps({
        "episodes": E, "seed": a.seed, "success_rate": float(ok.mean()),
        "settling_time_mean": float(tau[ok].mean()), "settling_time_std": float(tau[ok].std()),
        "failures": int((~ok).sum()), "numpy": np.__version__, "wall_s": round(time.perf_counter() - t0, 2),
    }))


if __name__ == "__main__":
    main()
