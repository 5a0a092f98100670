"""The parts of a PDED update that fix its results, timed alone: the floor under `perdpp microbench train`'s pded row.

usage: .venv/bin/python tests/benchmarks/pded_floor.py

Prints, on one torch thread and warmed numba kernels (best of 5 repeats, run on a quiet machine):
- the batched forward pass that gives the K candidates' TD errors: online and target nets of S = 10
  seeds on [2S, K = 128, obs_dim] (Map 1's observation) through the MLP 64-64, with its GFLOPS;
- per seed and update: the exact median pairwise distance over the K(K-1)/2 pairs (the default
  bandwidth), split into the pair distances and the selection, and greedy MAP of B = 32 of K.
Any other GEMM or summation order rounds differently, so none of these can change without changing
results. Not collected by pytest.
"""

import importlib
import time

import numpy as np
import torch

from perdpp import envs
from perdpp.agents import qnet
from perdpp.agents.collect import N_ACTIONS

SEEDS, K, B, HIDDEN, REPEATS = 10, 128, 32, (64, 64), 5
greedy = importlib.import_module("perdpp.samplers.greedy_map")  # the module, not its greedy_map function


def best_us(fn, calls: int) -> float:
    """Best mean time per call in µs over REPEATS blocks of ``calls`` calls (after one warm call)."""
    fn()
    best = float("inf")
    for _ in range(REPEATS):
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t) / calls)
    return best * 1e6


def main() -> None:
    torch.set_num_threads(1)
    obs_dim = envs.MazeEnv(map="map1").observation_space.shape[0]
    shapes = qnet.param_shapes(obs_dim, HIDDEN, N_ACTIONS)
    params = qnet.views(qnet.init_flat(list(range(2 * SEEDS)), obs_dim, HIDDEN, N_ACTIONS), shapes)
    x = torch.randn(2 * SEEDS, K, obs_dim)
    fwd = best_us(lambda: qnet.forward(params, x), 500)
    flops = 2 * 2 * SEEDS * K * sum(r * c for r, c in shapes[0::2])
    print(
        f"candidate forward [2S={2 * SEEDS}, K={K}, {obs_dim}]: {fwd:.0f} us per update "
        f"({flops / fwd / 1e3:.1f} GFLOPS)"
    )

    features = 2 * obs_dim + 1 + N_ACTIONS  # samplers.features: obs, next obs, reward, one-hot of the 8 actions
    xt = np.ascontiguousarray(np.random.default_rng(0).normal(size=(features, K)))
    n = K * (K - 1) // 2
    sq, buf = np.empty(n), np.empty(n, np.int64)
    hist = np.empty(greedy.RADIX_HIST_SIZE, np.int64)
    out, quality = np.empty(B, np.int64), np.ones(K)
    h = greedy.median_pairwise_distance_into(xt, sq, buf, hist)
    median = best_us(lambda: greedy.median_pairwise_distance_into(xt, sq, buf, hist), 2000)
    pairs = best_us(lambda: greedy._all_pair_sq_dists(xt, sq), 2000)
    mapped = best_us(lambda: greedy.greedy_map_t(xt, quality, B, h, 1e-10, out), 2000)
    print(
        f"per seed, F={features}: median bandwidth {median:.1f} us (pair distances {pairs:.1f} us, "
        f"selection {median - pairs:.1f} us), greedy MAP {B} of {K} {mapped:.1f} us"
    )
    print(
        f"per update of S={SEEDS}: forward + {SEEDS} x (median + MAP) = "
        f"{(fwd + SEEDS * (median + mapped)) / 1e3:.2f} ms"
    )


if __name__ == "__main__":
    main()
