"""TorchRL's own prioritized-replay tests run against perdpp's TorchRL samplers, from a TorchRL checkout.

    python tests/external/torchrl_own_tests.py --source PATH [--samplers PERSampler,...] [--out DIR]

TorchRL's releases on PyPI are wheels without tests, so ``--source`` (or
``PERDPP_TORCHRL_SRC``) names a checkout of https://github.com/pytorch/rl; nothing of
TorchRL's is kept in this repository. Its ``test/rb`` folder and ``test/conftest.py``
are copied under ``--out`` (default ``results/external/torchrl``) and run with a pytest
plugin written there that replaces TorchRL's ``PrioritizedSampler``, in every torchrl
module that holds the name, by one of our samplers:

- the plugin's class takes TorchRL's constructor (``max_capacity, alpha, beta, eps,
  dtype, reduction, max_priority_within_buffer, device``) and passes it to ours as
  keywords, so TorchRL's ``PrioritizedReplayBuffer`` and ``TensorDictPrioritizedReplayBuffer``
  build ours too;
- TorchRL's private names that its tests read (``_eps``, ``_sum_tree[i]``,
  ``_min_tree[i]``, ``_max_priority``, ``_alpha``, ``_beta``) are read-only views of our
  sampler's state (tree entries in the float32 of TorchRL's trees), so those tests check
  our values;
- the samplers that score candidates (PER-DPP, PER-LaBER) get a TD function that
  returns the stored priority key (``td_error``, else ``pk``), else 1; PER-DPP's features
  are every numeric key the stored tensordicts hold (TorchRL's tests name their own).

The tests run are ``test/rb/test_prioritized.py`` whole and the tests of
``test_samplers.py``, ``test_rb_core.py``, ``test_writers.py``, ``test_ensemble.py`` and
``test_storages.py`` whose ids name prioritized replay. Each selection also runs with
TorchRL's own classes (the baseline). A failure is then sorted: one that fails with
TorchRL's own classes too, for a reason other than its C++ trees not loading, is listed
apart; a refusal our samplers make on purpose, found by its message (each with its
reason in ``BY_DESIGN``), is *by design*; a test that checks a rule the sampler does not
follow on purpose (``BY_RULE``: rank PER's ranks, the candidate refresh of PER-DPP and
PER-LaBER, TorchRL's internal state) is *by design* for that sampler; anything else is a
*failure*. The script prints one line per sampler and exits 1 when any failure is
neither.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from own_suite import outcomes, split_and_print  # noqa: E402

SAMPLERS = ("PERSampler", "PERRankSampler", "PERDPPSampler", "PERLaBERSampler")

#: Substrings of a failure's message that mark a refusal our samplers make on purpose, with the reason.
BY_DESIGN = (
    (
        "outside the filled part of the buffer",
        "a priority set before its data is written is refused: our samplers draw from the written slots only "
        "(docs/guide/integrations.md)",
    ),
    (
        "max_priority_within_buffer=True is not supported",
        "new data gets the running maximum priority (Schaul et al.); the maximum over the items held would need "
        "a max tree",
    ),
    (
        "the storage holds more items than the sampler",
        "a storage larger than the sampler is refused; TorchRL's power-of-two trees take some such slots silently",
    ),
    (
        "these samplers support 1-D storages only",
        "our samplers support 1-D storages only, and say so at the first write (docs/guide/integrations.md)",
    ),
    (
        "the DPP features are named keys of stored tensordicts",
        "PER-DPP's DPP needs numeric features: named keys of tensordicts, or the items of a tensor storage",
    ),
    (
        "this sampler keeps ranks, not a sum tree",
        "rank-based PER keeps its slots sorted by |TD|; it has no sum tree of (p + eps) ** alpha to read",
    ),
    (
        "beta must be <= 1.0",
        "beta is the IS exponent of Schaul et al., in [0, 1]; TorchRL takes larger values, ours refuse them",
    ),
    (
        "super(type, obj): obj must be an instance or subtype of type",
        "TorchRL's PrioritizedSliceSampler calls PrioritizedSampler by name, which breaks once the name is swapped; "
        "our samplers have no slice (trajectory) form",
    ),
)

#: (sampler or "*", substring of a test id, reason): tests of a rule the sampler does not follow on purpose.
BY_RULE = (
    (
        "*",
        "test_prb_update_max_priority[",
        "reads _max_priority[1], the slot the maximum came from, which TorchRL keeps for "
        "max_priority_within_buffer; ours keep the maximum's value only",
    ),
    (
        "*",
        "test_prioritized_sampler_load_state_dict_decouples_from_source",
        "reads TorchRL's state_dict keys (_sum_tree, _min_tree); ours is {'rule', 'index'}, and that a loaded "
        "state does not alias its source is tested in our suite",
    ),
    (
        "PERRankSampler",
        "test_prb[",
        "rank-based PER: a priority sets a rank, so one huge |TD| does not take the whole batch",
    ),
    *[
        (name, test, f"{label} refreshes its candidates' priorities from the TD function at every draw, so {why}")
        for name, label in (("PERDPPSampler", "PER-DPP"), ("PERLaBERSampler", "PER-LaBER"))
        for test, why in (
            ("test_prb_new_sampler_with_loaded_storage", "after a draw they are no longer the default"),
            ("test_prioritized_anchor_distribution_unchanged", "the priorities set do not stay as set"),
            ("test_prb_rng", "a second draw from the same generator state sees other priorities"),
        )
    ],
)

#: A baseline failure with this message says only that TorchRL's C++ trees do not load with this torch.
NO_EXTENSION = "SegmentTree"

_NAMED = "prioritized or Prioritized or prb or PRB"
SELECTIONS = (
    ("rb/test_prioritized.py", None),
    *((f"rb/{name}.py", _NAMED) for name in ("test_samplers", "test_rb_core", "test_writers", "test_ensemble")),
    ("rb/test_storages.py", _NAMED),
)

PLUGIN = '''# Written by perdpp's tests/external/torchrl_own_tests.py: ours in place of TorchRL's PrioritizedSampler.
import os
import sys

import torch
from tensordict import is_tensor_collection

import perdpp.integrations.torchrl as ours

NAME = os.environ.get("PERDPP_TORCHRL_SAMPLER", "torchrl")  # "torchrl": TorchRL's own classes (the baseline)


class _Leaves:
    """``tree[i]``: the stored priority ``(p + eps) ** alpha`` of slot i (0 where nothing was written), read in
    the float32 of TorchRL's trees."""

    def __init__(self, sampler):
        self._sampler = sampler

    def __getitem__(self, i):
        index = self._sampler.index
        if hasattr(index, "tree"):
            return float(torch.tensor(float(index.tree.leaves(0)[int(i)]), dtype=torch.float32))
        raise AttributeError("this sampler keeps ranks, not a sum tree")


def _td_fn(td):
    if not is_tensor_collection(td):  # a ListStorage of plain items
        return torch.ones(len(td))
    for key in ("td_error", "pk"):
        if key in td.keys():
            return td.get(key).reshape(td.shape[0], -1).amax(-1).abs()
    return torch.ones(td.shape[0])


def _swap():
    import torchrl.data.replay_buffers.samplers.prioritized as theirs

    base = getattr(ours, NAME)

    class PrioritizedSampler(base):
        def __init__(
            self,
            max_capacity,
            alpha,
            beta,
            eps=1e-8,
            dtype=torch.float,
            reduction="max",
            max_priority_within_buffer=False,
            device=None,
        ):
            kw = {} if NAME == "PERRankSampler" else {"eps": eps}
            super().__init__(
                max_capacity,
                alpha=alpha,
                beta=beta,
                reduction=reduction,
                device=device,
                max_priority_within_buffer=max_priority_within_buffer,
                **kw,
            )
            if hasattr(self, "set_td_fn"):
                self.set_td_fn(_td_fn)

        def sample(self, storage, batch_size):
            # PER-DPP's features: every numeric key the stored tensordicts hold (TorchRL's tests name their own).
            if hasattr(self, "feature_keys") and len(storage):
                first = storage.get(torch.zeros(1, dtype=torch.long))
                if isinstance(first, list) and first and all(is_tensor_collection(x) for x in first):
                    first = torch.stack(first)
                if is_tensor_collection(first):
                    keys = first.keys(include_nested=True, leaves_only=True)
                    keys = [k for k in keys if k != "index" and first.get(k).dtype != torch.bool]
                    self.feature_keys = tuple(keys) or self.feature_keys
            return super().sample(storage, batch_size)

        _eps = property(lambda self: getattr(self.params, "eps", 0.0))
        _alpha = property(lambda self: self.alpha)
        _beta = property(lambda self: self.beta)
        _sum_tree = property(lambda self: _Leaves(self))
        _min_tree = property(lambda self: _Leaves(self))
        _max_priority = property(lambda self: (self.default_priority, None))

    original = theirs.PrioritizedSampler
    for name, module in list(sys.modules.items()):
        if name.startswith("torchrl") and getattr(module, "PrioritizedSampler", None) is original:
            module.PrioritizedSampler = PrioritizedSampler


if NAME != "torchrl":
    import torchrl.data  # noqa: F401  (loads every module that imports the name)

    _swap()
'''


def copy_tests(source: Path, out: Path) -> Path:
    """TorchRL's ``test/rb`` and ``test/conftest.py`` from ``source`` under ``out``, with the plugin; returns out."""
    rb = source / "test" / "rb"
    if not (rb / "test_prioritized.py").is_file():
        raise ValueError(
            f"torchrl_own_tests: {source} has no test/rb/test_prioritized.py; give --source a checkout of "
            "https://github.com/pytorch/rl (TorchRL's PyPI wheels hold no tests)"
        )
    dest = out / "test"
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(rb, dest / "rb")
    if (source / "test" / "conftest.py").is_file():
        shutil.copy2(source / "test" / "conftest.py", dest / "conftest.py")
    (out / "perdpp_torchrl_swap.py").write_text(PLUGIN)
    return out


def _outcomes(report: Path, sampler: str) -> dict[str, list]:
    """The report's outcomes, a failure by design when ``BY_DESIGN`` or ``BY_RULE`` (for ``sampler``) names it."""

    def reason(name: str, text: str) -> str | None:
        why = next((r for needle, r in BY_DESIGN if needle in text), None)
        return why or next((r for s, needle, r in BY_RULE if s in (sampler, "*") and needle in name), None)

    return outcomes(report, reason)


def run_selection(out: Path, path: str, select: str | None, sampler: str) -> dict[str, list]:
    """One selection of TorchRL's tests with ``sampler`` swapped in ("torchrl": none); the outcomes."""
    report = out / f"report-{Path(path).stem}-{sampler}.xml"
    env = {**os.environ, "PERDPP_TORCHRL_SAMPLER": sampler}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(out), env.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "perdpp_torchrl_swap"]
    cmd += ["--junitxml", str(report), str(out / "test" / path)]
    if select:
        cmd += ["-k", select]
    subprocess.run(cmd, cwd=out / "test", env=env, capture_output=True, check=False)
    return _outcomes(report, sampler)


def _merge(parts: list[dict[str, list]]) -> dict[str, list]:
    merged: dict[str, list] = {}
    for part in parts:
        for key, items in part.items():
            merged.setdefault(key, []).extend(items)
    return merged


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--source", default=os.environ.get("PERDPP_TORCHRL_SRC"), help="a checkout of pytorch/rl")
    p.add_argument("--samplers", default=",".join(SAMPLERS), help=f"comma-separated, from {', '.join(SAMPLERS)}")
    p.add_argument("--out", default="results/external/torchrl", help="where TorchRL's tests and the reports go")
    args = p.parse_args(argv)
    if not args.source:
        print(
            "torchrl_own_tests: give --source PATH (or PERDPP_TORCHRL_SRC), a checkout of "
            "https://github.com/pytorch/rl; TorchRL's PyPI wheels hold no tests",
            file=sys.stderr,
        )
        return 2
    chosen = [s for s in args.samplers.split(",") if s]
    unknown = sorted(set(chosen) - set(SAMPLERS))
    if unknown:
        print(f"torchrl_own_tests: unknown sampler {unknown[0]!r}; valid: {', '.join(SAMPLERS)}", file=sys.stderr)
        return 2
    try:
        out = copy_tests(Path(args.source).resolve(), Path(args.out).resolve())
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    summary, clean = {}, True
    base = _merge([run_selection(out, path, select, "torchrl") for path, select in SELECTIONS])
    summary["torchrl"] = base
    no_extension = [f for f in base["failed"] if NO_EXTENSION in f["message"]]
    failing_anyway = {f["test"] for f in base["failed"] if f not in no_extension}
    print(
        f"{'(TorchRL own classes)':21s} passed {len(base['passed']):3d}  skipped {len(base['skipped']):2d}  "
        f"failed {len(base['failed']):2d} (of them {len(no_extension)} because its C++ trees do not load)"
    )
    for sampler in chosen:
        got = _merge([run_selection(out, path, select, sampler) for path, select in SELECTIONS])
        summary[sampler] = got
        clean &= split_and_print(f"{sampler:21s}", got, failing_anyway, "TorchRL")
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"torchrl {version('torchrl')}; tests from {args.source}; reports and summary.json in {out}")
    return 0 if clean else 1


if __name__ == "__main__":
    raise SystemExit(main())
