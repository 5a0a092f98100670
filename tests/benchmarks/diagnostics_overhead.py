"""Overhead of the sampler diagnostics on a training run: interleaved runs with them on and off, one process.

usage: .venv/bin/python tests/benchmarks/diagnostics_overhead.py AGENT SEEDS EPOCHS [PAIRS]

Off = ``SamplerDiagnostics.observe`` replaced by a no-op. Times are process CPU seconds (the
machine may be shared; CPU time is what the diagnostics add), plus the CPU time spent inside
``observe``/``close_epoch`` in the on runs, as a share of their total. Not collected by pytest.
"""

import sys
import time

from perdpp.agents import sampler_diagnostics as sd
from perdpp.agents.config import build
from perdpp.agents.loop import train
from perdpp.agents.seeds import parse_seeds

agent, seeds, epochs = sys.argv[1], parse_seeds(sys.argv[2]), int(sys.argv[3])
pairs = int(sys.argv[4]) if len(sys.argv) > 4 else 2
cfg = build(agent, overrides={"train.epochs": epochs})
observe, close = sd.SamplerDiagnostics.observe, sd.SamplerDiagnostics.close_epoch
inside = [0.0]


def timed(f):
    def g(*a, **k):
        t = time.process_time()
        try:
            return f(*a, **k)
        finally:
            inside[0] += time.process_time() - t

    return g


walls = {"on": [], "off": []}
train(cfg, seeds[:1], threads=1)  # warm-up: numba caches, torch
for p in range(pairs):
    for mode in ("off", "on") if p % 2 == 0 else ("on", "off"):
        if mode == "on":
            sd.SamplerDiagnostics.observe, sd.SamplerDiagnostics.close_epoch = timed(observe), timed(close)
        else:
            sd.SamplerDiagnostics.observe, sd.SamplerDiagnostics.close_epoch = (lambda self, batch: None), close
        t = time.process_time()
        train(cfg, seeds, threads=1)
        walls[mode].append(time.process_time() - t)
on, off = sum(walls["on"]), sum(walls["off"])
print(
    f"{agent} seeds={sys.argv[2]} epochs={epochs} pairs={pairs}: off {[round(w, 1) for w in walls['off']]} s CPU, "
    f"on {[round(w, 1) for w in walls['on']]} s CPU, ratio on/off {on / off:.3f}; "
    f"inside the diagnostics {inside[0]:.2f} s = {100 * inside[0] / on:.1f}% of the on runs"
)
