"""``perdpp microbench samplers``: PER and greedy-MAP speed against peers, and every rule's own cost.

Writes a markdown page (``leaderboards/samplers.md`` when refreshed with
``perdpp microbench samplers --out leaderboards``) with the machine, package
versions, git commit and dirty flag, medians, and ratios measured side by
side in one process:

* PER, capacity 1e5 and 1e6, obs dim 10, alpha 0.6, beta 0.4: add one
  transition, sample(32), sample(256), update(256), and sample(256) +
  update(256) as one unit (data gather included for every library), against
  cpprb and tianshou when they are importable (``pip install '.[peers]'``);
  an absent peer is skipped.
* every registered rule (``samplers.available()``: uniform, per, dpp,
  per_dpp, laber, per_laber and any other registered), capacity 1e5, obs dim
  10, the rule's default parameters: ``sample(B)`` with a fixed synthetic
  ``td_fn`` (``|reward| + 0.01``, for the rules that score candidates) then
  ``update_priorities`` of the B drawn, as one unit, at B in {32, 256}.
* ``samplers.greedy_map`` from features (D = 12) at K in {256, 1024, 4096},
  m in {32, 64, 128}, against :func:`reference_greedy_map`, the authors'
  method written with numpy as fast as numpy allows.
* numba compile time on a cold cache (a subprocess with a fresh
  ``NUMBA_CACHE_DIR``), reported apart from the run times, which are all
  taken with warm kernels.

Timing: every call is timed on its own with ``perf_counter_ns`` after a
warm-up; libraries are interleaved in rounds so that load from other
processes on a shared machine hits them alike; medians are reported. Only
ratios from one run are meaningful.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from perdpp import samplers
from perdpp.samplers.greedy_map import greedy_map_t

OBS_DIM = 10
ALPHA = 0.6
BETA = 0.4
GREEDY_D = 12
REPO = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------------------
# PER adapters: one small class per library, same four operations.


def _data(n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.normal(size=(n, OBS_DIM)).astype(np.float32),
        "next_obs": rng.normal(size=(n, OBS_DIM)).astype(np.float32),
        "act": rng.integers(0, 8, n).astype(np.int64),
        "rew": rng.normal(size=n).astype(np.float32),
        "done": rng.random(n) < 0.01,
        "prio": np.abs(rng.normal(size=n)) + 0.01,
    }


class OursPER:
    """``samplers.make("per", ...)``."""

    label = "perdpp (ours)"

    def __init__(self, capacity: int, data: dict[str, np.ndarray]) -> None:
        self.buf = samplers.make("per", capacity, (OBS_DIM,), seed=0, alpha=ALPHA, beta0=BETA)
        chunk = 100_000
        for i in range(0, capacity, chunk):
            s = slice(i, i + chunk)
            self.buf.add(data["obs"][s], data["act"][s], data["rew"][s], data["next_obs"][s], data["done"][s])
        self.buf.update_priorities(np.arange(capacity), data["prio"])
        self.one = (data["obs"][0], int(data["act"][0]), float(data["rew"][0]), data["next_obs"][0], False)

    def add_one(self) -> None:
        self.buf.add(*self.one)

    def sample(self, b: int) -> Any:
        return self.buf.sample(b)

    def update(self, handle: Any, td: np.ndarray) -> None:
        self.buf.update_priorities(handle, td)


class TianshouPER:
    """``tianshou.data.PrioritizedReplayBuffer`` (numba sum tree, float64)."""

    label = "tianshou"

    def __init__(self, capacity: int, data: dict[str, np.ndarray]) -> None:
        from tianshou.data import Batch, PrioritizedReplayBuffer

        self._Batch = Batch
        self.buf = PrioritizedReplayBuffer(capacity, alpha=ALPHA, beta=BETA)
        self.one = Batch(
            obs=data["obs"][0],
            act=int(data["act"][0]),
            rew=float(data["rew"][0]),
            terminated=False,
            truncated=False,
            obs_next=data["next_obs"][0],
            info={},
        )
        self.buf.add(self.one)
        # Filling 1e6 transitions through add() takes ~30 s; writing the
        # preallocated arrays and the tree directly gives the same state.
        meta = self.buf._meta
        meta.obs[:] = data["obs"][:capacity]
        meta.obs_next[:] = data["next_obs"][:capacity]
        meta.act[:] = data["act"][:capacity]
        meta.rew[:] = data["rew"][:capacity]
        meta.terminated[:] = data["done"][:capacity]
        meta.done[:] = data["done"][:capacity]
        self.buf._size = capacity
        self.buf._insertion_idx = 0
        self.buf.last_index[0] = capacity - 1
        self.buf.update_weight(np.arange(capacity), data["prio"][:capacity])

    def add_one(self) -> None:
        self.buf.add(self.one)

    def sample(self, b: int) -> Any:
        return self.buf.sample(b)

    def update(self, handle: Any, td: np.ndarray) -> None:
        self.buf.update_weight(handle[1], td)


class CpprbPER:
    """``cpprb.PrioritizedReplayBuffer`` (C++ segment tree, float32)."""

    label = "cpprb"

    def __init__(self, capacity: int, data: dict[str, np.ndarray]) -> None:
        import cpprb

        env = {
            "obs": {"shape": OBS_DIM},
            "act": {"dtype": np.int64},
            "rew": {},
            "next_obs": {"shape": OBS_DIM},
            "done": {},
        }
        self.buf = cpprb.PrioritizedReplayBuffer(capacity, env, alpha=ALPHA)
        chunk = 100_000
        for i in range(0, capacity, chunk):
            s = slice(i, i + chunk)
            self.buf.add(
                obs=data["obs"][s],
                act=data["act"][s],
                rew=data["rew"][s],
                next_obs=data["next_obs"][s],
                done=data["done"][s],
            )
        self.buf.update_priorities(np.arange(capacity), data["prio"][:capacity])
        self.one = {
            "obs": data["obs"][0],
            "act": int(data["act"][0]),
            "rew": float(data["rew"][0]),
            "next_obs": data["next_obs"][0],
            "done": 0.0,
        }

    def add_one(self) -> None:
        self.buf.add(**self.one)

    def sample(self, b: int) -> Any:
        return self.buf.sample(b, beta=BETA)

    def update(self, handle: Any, td: np.ndarray) -> None:
        self.buf.update_priorities(handle["indexes"], td)


PEERS: dict[str, tuple[str, type]] = {
    "ours": ("perdpp.samplers", OursPER),
    "tianshou": ("tianshou", TianshouPER),
    "cpprb": ("cpprb", CpprbPER),
}

PER_OPS = ("add", "sample32", "sample256", "update256", "sample256+update256")


def available_per_libs() -> list[str]:
    """Keys of PEERS whose package imports (``ours`` always)."""
    libs = []
    for key, (module, _) in PEERS.items():
        try:
            if key == "tianshou":
                __import__("tianshou.data")
            else:
                __import__(module)
        except Exception:  # an absent or broken peer is skipped, not an error
            continue
        libs.append(key)
    return libs


def per_op(adapter: Any, op: str, td: np.ndarray) -> Callable[[], None]:
    """A zero-argument callable doing one ``op`` on ``adapter``."""
    if op == "add":
        return adapter.add_one
    if op == "sample32":
        return lambda: adapter.sample(32)
    if op == "sample256":
        return lambda: adapter.sample(256)
    if op == "update256":
        handle = adapter.sample(256)
        return lambda: adapter.update(handle, td)
    if op == "sample256+update256":

        def both() -> None:
            adapter.update(adapter.sample(256), td)

        return both
    raise ValueError(f"unknown op {op!r}")


def _time_calls(fn: Callable[[], None], n: int) -> list[int]:
    out = []
    clock = time.perf_counter_ns
    for _ in range(n):
        t0 = clock()
        fn()
        out.append(clock() - t0)
    return out


def bench_per(capacities: tuple[int, ...], rounds: int, calls: int) -> dict[tuple[int, str, str], float]:
    """Median microseconds per ``(capacity, lib, op)``."""
    libs = available_per_libs()
    results: dict[tuple[int, str, str], float] = {}
    td = np.abs(np.random.default_rng(1).normal(size=256)) + 0.01
    for cap in capacities:
        data = _data(cap, seed=cap)
        adapters = {lib: PEERS[lib][1](cap, data) for lib in libs}
        samples: dict[tuple[str, str], list[int]] = {(lib, op): [] for lib in libs for op in PER_OPS}
        for lib in libs:  # warm-up (numba dispatch, caches)
            for op in PER_OPS:
                _time_calls(per_op(adapters[lib], op, td), 20)
        for _ in range(rounds):
            for op in PER_OPS:
                for lib in libs:
                    samples[(lib, op)].extend(_time_calls(per_op(adapters[lib], op, td), calls))
        for (lib, op), ns in samples.items():
            results[(cap, lib, op)] = float(np.median(ns)) / 1e3
        del adapters
    return results


# --------------------------------------------------------------------------------------
# Every registered rule: sample(B) with a synthetic td_fn, then update_priorities(B).

RULE_CAPACITY = 100_000
RULE_BATCHES = (32, 256)


_RULE_ORDER = ("uniform", "per", "dpp", "per_dpp", "laber", "per_laber")


def rule_names() -> list[str]:
    """Every registered sampling rule (``samplers.available()``): the built-in ones in the guide's order, then
    the others by name."""
    names = samplers.available()
    return [n for n in _RULE_ORDER if n in names] + sorted(n for n in names if n not in _RULE_ORDER)


def synthetic_td(cand: samplers.Batch) -> np.ndarray:
    """The fixed |TD| the rule table scores candidates with: ``|reward| + 0.01`` (float64, the candidates' shape)."""
    return np.abs(cand.rewards.astype(np.float64)) + 0.01


class RuleBench:
    """``samplers.make(name, capacity, ...)`` with its default parameters, full, priorities set."""

    def __init__(self, name: str, capacity: int, data: dict[str, np.ndarray]) -> None:
        self.name = name
        self.buf = samplers.make(name, capacity, (OBS_DIM,), seed=0, num_actions=8)
        chunk = 100_000
        for i in range(0, capacity, chunk):
            s = slice(i, i + chunk)
            self.buf.add(data["obs"][s], data["act"][s], data["rew"][s], data["next_obs"][s], data["done"][s])
        self.buf.update_priorities(np.arange(capacity), data["prio"][:capacity])

    def op(self, batch_size: int, td: np.ndarray) -> Callable[[], None]:
        """One ``sample(batch_size, td_fn=synthetic_td)`` + ``update_priorities`` of what it drew, as a callable."""
        buf = self.buf
        td = np.ascontiguousarray(td[:batch_size])

        def both() -> None:
            buf.update_priorities(buf.sample(batch_size, td_fn=synthetic_td), td)

        return both


def bench_rules(
    capacity: int, rounds: int, calls: int, batches: tuple[int, ...] = RULE_BATCHES, names: list[str] | None = None
) -> dict[tuple[str, int], float]:
    """Median microseconds of sample(B) + update(B) per ``(rule, B)``; rules interleaved in rounds, warm kernels."""
    names = rule_names() if names is None else names
    data = _data(capacity, seed=capacity)
    td = np.abs(np.random.default_rng(1).normal(size=max(batches))) + 0.01
    benches = {name: RuleBench(name, capacity, data) for name in names}
    samples: dict[tuple[str, int], list[int]] = {(name, b): [] for name in names for b in batches}
    for name in names:  # warm-up (numba dispatch, caches)
        for b in batches:
            _time_calls(benches[name].op(b, td), 20)
    for _ in range(rounds):
        for b in batches:
            for name in names:
                samples[(name, b)].extend(_time_calls(benches[name].op(b, td), calls))
    return {key: float(np.median(ns)) / 1e3 for key, ns in samples.items()}


# --------------------------------------------------------------------------------------
# Greedy MAP: the authors' method in numpy, as the reference.


def reference_greedy_map(x: np.ndarray, m: int, bandwidth: float, eps: float = 1e-10) -> np.ndarray:
    """Chen et al. (2018) fast greedy MAP as their reference does it, vectorised with numpy.

    Builds the full K x K Gaussian kernel by the Gram trick
    ``|x|^2 + |y|^2 - 2 x.y`` and one vectorised ``exp``, then runs the
    incremental Cholesky update with vector operations. Stops early (fewer
    than ``m``) when the best gain drops below ``eps``, like the original.
    """
    sq = np.einsum("ij,ij->i", x, x)
    kernel = x @ x.T
    kernel *= -2.0
    kernel += sq[:, None]
    kernel += sq[None, :]
    np.maximum(kernel, 0.0, out=kernel)
    kernel *= -1.0 / (2.0 * bandwidth * bandwidth)
    np.exp(kernel, out=kernel)
    k = x.shape[0]
    cis = np.zeros((m, k))
    d2 = np.ones(k)  # the diagonal, exactly (q = 1)
    selected = [int(np.argmax(d2))]
    while len(selected) < m:
        i = len(selected) - 1
        j = selected[-1]
        eis = (kernel[j] - cis[:i, j] @ cis[:i]) / np.sqrt(d2[j])
        cis[i] = eis
        d2 -= eis * eis
        d2[j] = -np.inf
        nxt = int(np.argmax(d2))
        if d2[nxt] < eps:
            break
        selected.append(nxt)
    return np.asarray(selected, dtype=np.int64)


def _median_us(fn: Callable[[], Any], n: int) -> float:
    fn()
    return float(np.median(_time_calls(fn, n))) / 1e3


def _single_thread(fn: Callable[[], float]) -> float:
    """``fn()`` with BLAS limited to one thread (when threadpoolctl is importable).

    On a small shared machine OpenBLAS threads can make the reference's
    ``x @ x.T`` several times slower; the reference gets the faster of the two.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return fn()
    with threadpool_limits(limits=1):
        return fn()


def bench_greedy(cases: tuple[tuple[int, int], ...], calls: int) -> list[dict[str, Any]]:
    """Rows ``{K, m, reference_us, ours_us, kernel_us, ratio, agree}``; D = 12.

    The reference time is the faster of default BLAS threading and one thread.
    """
    rows = []
    rng = np.random.default_rng(2018)
    for k, m in cases:
        x = rng.normal(size=(k, GREEDY_D))
        h = samplers.median_bandwidth(x)  # same explicit bandwidth for both
        xt = np.ascontiguousarray(x.T)
        q = np.ones(k)
        out = np.empty(m, dtype=np.int64)
        ref_n = max(3, calls // (1 if k < 4096 else 8))
        ref_us = ours_us = kern_us = 0.0
        ref_t, ours_t, kern_t = [], [], []
        for _ in range(5):  # interleave to share the machine's load alike
            ref_t.append(
                min(
                    _median_us(lambda: reference_greedy_map(x, m, h), ref_n),
                    _single_thread(lambda: _median_us(lambda: reference_greedy_map(x, m, h), ref_n)),
                )
            )
            ours_t.append(_median_us(lambda: samplers.greedy_map(x, m, bandwidth=h), calls))
            kern_t.append(_median_us(lambda: greedy_map_t(xt, q, m, h, 1e-10, out), calls))
        ref_us, ours_us, kern_us = float(np.median(ref_t)), float(np.median(ours_t)), float(np.median(kern_t))
        ours = samplers.greedy_map(x, m, bandwidth=h)
        ref = reference_greedy_map(x, m, h)
        agree = next((i for i in range(min(len(ours), len(ref))) if ours[i] != ref[i]), min(len(ours), len(ref)))
        rows.append(
            {
                "K": k,
                "m": m,
                "reference_us": ref_us,
                "ours_us": ours_us,
                "kernel_us": kern_us,
                "ratio": ours_us / ref_us,
                "agree": agree,
                "ref_len": len(ref),
            }
        )
    return rows


def greedy_profile(k: int = 1024, m: int = 64, calls: int = 200) -> dict[str, float]:
    """Where greedy_map's time goes at (K, m): microseconds per call for each stage of ``greedy_map_t`` run m times.

    Each stage runs its m calls inside one numba loop, as in the kernel, so
    the figures carry no Python call overhead and add up to about the whole.
    """
    from numba import njit

    from perdpp.samplers.greedy_map import _argmax_first, _finish_step, _kernel_row, _project

    @njit
    def kernel_rows(xt, xi, row, m):
        for i in range(m):
            for c in range(xt.shape[0]):
                xi[c] = xt[c, i]
            _kernel_row(xt, xi, -0.1, row)

    @njit
    def project(cis, a, row, m):
        for i in range(m):
            _project(cis, a, i, row)

    @njit
    def finish(row, ci, d2, lanes, m):
        d2[:] = 1.0
        for _ in range(m):
            _finish_step(row, 0.5, ci, d2)
            _argmax_first(d2, lanes)

    rng = np.random.default_rng(0)
    x = rng.normal(size=(k, GREEDY_D))
    xt = np.ascontiguousarray(x.T)
    xi = np.empty(GREEDY_D)
    row = np.empty(k)
    ci = np.empty(k)
    d2 = np.ones(k)
    lanes = np.empty(8)
    cis = rng.normal(size=(m, k)) * 0.01
    a = cis[:, 5].copy()
    return {
        "kernel rows: distances + exp (m x K x D)": _median_us(lambda: kernel_rows(xt, xi, row, m), calls // 4),
        "projection row -= C[:i, best] @ C[:i] (m^2 K / 2)": _median_us(lambda: project(cis, a, row, m), calls // 4),
        "finish + argmax (m x K)": _median_us(lambda: finish(row, ci, d2, lanes, m), calls // 4),
    }


# --------------------------------------------------------------------------------------
# Compile time on a cold cache.

_COMPILE_SCRIPT = textwrap.dedent(
    """
    import json, time
    t0 = time.perf_counter()
    import numpy as np
    from perdpp import samplers
    t1 = time.perf_counter()
    rng = np.random.default_rng(0)
    times = {"import samplers": t1 - t0}
    def fill(buf, n=300):
        buf.add(rng.normal(size=(n, 10)), rng.integers(0, 8, n), rng.normal(size=n),
                rng.normal(size=(n, 10)), np.zeros(n, bool))
    td = lambda c: np.abs(c.rewards).astype(np.float64) + 0.1
    for name in samplers.available():
        t = time.perf_counter()
        buf = samplers.make(name, 1000, (10,), seed=0)
        fill(buf)
        buf.add(np.zeros(10), 0, 0.0, np.zeros(10), False)
        b = buf.sample(32, td_fn=td)
        buf.update_priorities(b, np.abs(b.rewards) + 0.1)
        times["first use: " + name] = time.perf_counter() - t
    t = time.perf_counter()
    g = samplers.make_group("per_dpp", 2, 100, (10,), seeds=[0, 1])
    g.add(np.array([0, 1] * 50), rng.normal(size=(100, 10)), np.zeros(100, int), np.zeros(100),
          rng.normal(size=(100, 10)), np.zeros(100, bool))
    gb = g.sample(8, td_fn=td)
    g.update_priorities(gb, np.ones((2, 8)))
    times["first use: make_group per_dpp"] = time.perf_counter() - t
    t = time.perf_counter()
    samplers.greedy_map(rng.normal(size=(64, 12)), 8)
    times["first use: greedy_map"] = time.perf_counter() - t
    print(json.dumps(times))
    """
)


def compile_times() -> dict[str, dict[str, float]]:
    """Seconds per stage in a fresh process: ``cold`` (empty numba cache) and ``warm`` (cache filled)."""
    out: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="perdpp-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            proc = subprocess.run(
                [sys.executable, "-c", _COMPILE_SCRIPT], env=env, capture_output=True, text=True, check=True, cwd=REPO
            )
            out[label] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


# --------------------------------------------------------------------------------------
# Metadata and the page.


def machine_info() -> dict[str, str]:
    from perdpp.bench.executors.provenance import git, version_of
    from perdpp.bench.executors.provenance import machine_info as host_info

    cpu = host_info()["cpu"]
    commit = git("rev-parse", "HEAD") or "unknown"
    dirty_all = bool(git("status", "--porcelain"))
    dirty_mine = bool(git("status", "--porcelain", "--", "samplers", "bench/microbench/samplers.py"))
    return {
        "date (UTC)": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M"),
        "machine": f"{platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} logical CPUs",
        "python": platform.python_version(),
        "versions": ", ".join(f"{d} {version_of(d)}" for d in ("numpy", "numba", "cpprb", "tianshou")),
        "commit": f"{commit[:12]} (working tree dirty: {'yes' if dirty_all else 'no'}; "
        f"samplers/ dirty: {'yes' if dirty_mine else 'no'})",
        "load average at start": " ".join(f"{x:.2f}" for x in os.getloadavg()),
    }


def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    return f"{x:.1f}" if x < 1000 else f"{x:,.0f}"


def render(
    info: dict[str, str],
    per: dict[tuple[int, str, str], float],
    greedy: list[dict[str, Any]],
    profile: dict[str, float],
    compile_s: dict[str, dict[str, float]],
    quick: bool,
    command: str,
    rules: dict[tuple[str, int], float] | None = None,
    rule_capacity: int = RULE_CAPACITY,
) -> str:
    """The markdown page (``rules``: :func:`bench_rules` output at ``rule_capacity``)."""
    libs = [lib for lib in PEERS if any(key[1] == lib for key in per)]
    caps = sorted({key[0] for key in per})
    lines = ["# Samplers microbenchmark", ""]
    lines.append(
        f"Generated by `{command}` (`bench/microbench/samplers.py`)."
        + (" **Quick run: fewer sizes and repetitions, not for reporting.**" if quick else "")
    )
    lines += ["", "## Machine", ""]
    lines += [f"- {k}: {v}" for k, v in info.items()]
    lines += [
        "",
        "Medians of per-call wall time in microseconds, libraries interleaved in rounds in one "
        "process; numba kernels warmed before timing. The machine is shared: compare ratios "
        "from one run, not absolute numbers across runs.",
        "",
    ]
    lines += [
        "## Prioritized replay",
        "",
        f"Proportional PER, obs dim {OBS_DIM} (float32), alpha {ALPHA}, beta {BETA}; buffers full; "
        "`sample` returns the gathered data (obs, action, reward, next obs, done, weights, indices) "
        "in every library; `update` sets 256 priorities.",
        "",
    ]
    header = "| capacity | operation | " + " | ".join(PEERS[l][1].label for l in libs)
    peers = [l for l in libs if l != "ours"]
    header += "".join(f" | ours / {p}" for p in peers) + " |"
    lines += [header, "|" + "---|" * (2 + len(libs) + len(peers))]
    for cap in caps:
        for op in PER_OPS:
            vals = [per.get((cap, l, op)) for l in libs]
            row = f"| {cap:,} | {op} | " + " | ".join(_fmt(v) for v in vals)
            for p in peers:
                row += f" | {per[(cap, 'ours', op)] / per[(cap, p, op)]:.2f}x"
            lines.append(row + " |")
    big = max(caps)
    lines += [
        "",
        f"Target: sample(256) + update(256) at capacity {big:,}, data gather included, "
        "in at most 0.40x tianshou's time and 0.25x cpprb's.",
    ]
    for p, target in (("tianshou", 0.40), ("cpprb", 0.25)):
        if (big, p, "sample256+update256") in per:
            r = per[(big, "ours", "sample256+update256")] / per[(big, p, "sample256+update256")]
            lines.append(f"- vs {p}: **{r:.2f}x** ({'met' if r <= target else 'not met'}; target {target:.2f}x)")
        else:
            lines.append(f"- vs {p}: not installed, skipped")
    if rules:
        lines += render_rules(rules, rule_capacity)
    lines += [
        "",
        "## Greedy MAP (DPP)",
        "",
        f"`samplers.greedy_map(features, m, bandwidth=h)` on K x {GREEDY_D} standard-normal features "
        "vs `reference_greedy_map` (the authors' method in numpy: full kernel by the Gram trick and one "
        "vectorised exp, then the vectorised incremental Cholesky update; the faster of default and "
        "single-threaded BLAS). Both get the same explicit "
        "bandwidth (median pairwise distance), so neither pays for the heuristic. `kernel` is the numba "
        "kernel alone (no argument checks); `same picks` counts leading selections identical to the "
        "reference (the reference's Gram-trick kernel differs by round-off, so late near-ties may split).",
        "",
        "| K | m | numpy reference | ours (API) | ours (kernel) | ours / reference | same picks |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in greedy:
        lines.append(
            f"| {r['K']} | {r['m']} | {_fmt(r['reference_us'])} | {_fmt(r['ours_us'])} | "
            f"{_fmt(r['kernel_us'])} | {r['ratio']:.3f}x | {r['agree']}/{r['ref_len']} |"
        )
    tgt = [r for r in greedy if r["K"] == 1024 and r["m"] == 64]
    if tgt:
        r = tgt[0]["ratio"]
        lines += [
            "",
            f"Target: at most 0.05x of the reference at K = 1024, m = 64: **{r:.3f}x** "
            f"({'met' if r <= 0.05 else 'not met'}).",
        ]
    if profile:
        lines += ["", "Where the time goes at K = 1024, m = 64 (each stage run m times, microseconds):", ""]
        lines += [f"- {k}: {_fmt(v)}" for k, v in profile.items()]
    lines += [
        "",
        "## numba compile time",
        "",
        "A fresh process with an empty `NUMBA_CACHE_DIR` (cold: compile + run), then again with the "
        "cache it filled (warm: load + run). Seconds; the difference is the compile cost a first run pays.",
        "",
        "| stage | cold | warm |",
        "|---|---|---|",
    ]
    for stage in compile_s.get("cold", {}):
        lines.append(f"| {stage} | {compile_s['cold'][stage]:.2f} | {compile_s['warm'].get(stage, float('nan')):.2f} |")
    if compile_s:
        cold, warm = sum(compile_s["cold"].values()), sum(compile_s["warm"].values())
        lines.append(f"| **total** | **{cold:.2f}** | **{warm:.2f}** |")
    lines.append("")
    return "\n".join(lines)


def render_rules(rules: dict[tuple[str, int], float], capacity: int) -> list[str]:
    """The page's section on every rule: one row per rule, one column per batch size, and the ratio to per."""
    names = list(dict.fromkeys(name for name, _ in rules))
    batches = sorted({b for _, b in rules})
    header = [f"sample({b}) + update({b})" for b in batches] + [f"/ per (B = {b})" for b in batches]
    lines = [
        "",
        "## Every rule: sample + update",
        "",
        f"`samplers.make(rule, {capacity:,}, ({OBS_DIM},))` with the rule's default parameters, full; one unit is "
        "`sample(B, td_fn)` (data gather included) then `update_priorities` of the B drawn. `td_fn` is a fixed "
        "synthetic `|reward| + 0.01`, so a rule that scores its candidates (per_dpp, laber, per_laber) pays for "
        "their gather but not for a learner's forward pass over them. A rule without priorities validates the "
        "update and ignores it.",
        "",
        "| rule | " + " | ".join(header) + " |",
        "|" + "---|" * (1 + 2 * len(batches)),
    ]
    for name in names:
        row = f"| {name} | " + " | ".join(_fmt(rules.get((name, b))) for b in batches)
        for b in batches:
            per = rules.get(("per", b))
            row += f" | {rules[(name, b)] / per:.2f}x" if per and (name, b) in rules else " | -"
        lines.append(row + " |")
    return lines


def run(out: Path, quick: bool = False) -> str:
    """Measure, write the page to ``out`` (a file, or ``out/samplers.md`` for a folder), return it."""
    out = Path(out)
    if out.is_dir() or not out.suffix:
        out = out / "samplers.md"
    info = machine_info()
    if quick:
        per = bench_per((100_000,), rounds=2, calls=50)
        rules = bench_rules(RULE_CAPACITY, rounds=2, calls=10)
        greedy = bench_greedy(((256, 32), (1024, 64)), calls=20)
        profile: dict[str, float] = {}
    else:
        per = bench_per((100_000, 1_000_000), rounds=5, calls=200)
        rules = bench_rules(RULE_CAPACITY, rounds=5, calls=100)
        cases = tuple((k, m) for k in (256, 1024, 4096) for m in (32, 64, 128))
        greedy = bench_greedy(cases, calls=40)
        profile = greedy_profile()
    info["load average at end"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    compile_s = compile_times()
    command = "perdpp microbench samplers" + (" --quick" if quick else "")
    page = render(info, per, greedy, profile, compile_s, quick, command, rules=rules)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page)
    return page


if __name__ == "__main__":  # pragma: no cover
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else REPO / "leaderboards" / "samplers.md"
    print(run(target, quick="--quick" in sys.argv))
