"""The results revision: which version of the results a run belongs to.

A cell of the results store is identified by its config hash, its seed and the
results revision of the code that ran it (:func:`perdpp.bench.store.cell_key`).
Bump :data:`RESULTS_REVISION` in the same commit as any change that moves
training results for an unchanged configuration (a fixed step mechanism, a
changed default that the config hash cannot see) and add its line to
:data:`CHANGELOG`: ``perdpp bench`` then runs every cell again, the store keeps
the older revision's runs readable, and a page built while the rerun is under
way says that it mixes revisions.

A change that only adds a configuration key does not need a bump: a key at its
default is left out of the config hash, so the configurations that existed keep
their hashes and their cells.
"""

from __future__ import annotations

#: The results revision of this code.
RESULTS_REVISION = 4

#: The first revision whose results are the same on every x86-64 CPU (the project's own fixed-order arithmetic).
PORTABLE_FROM = 3

#: Why each revision exists, one line each (the results of revision N differ from
#: revision N-1's for the reason given).
CHANGELOG: dict[int, str] = {
    1: "the baseline; a stored cell or run without a recorded revision belongs to it",
    2: "learning starts at a step fixed by the configuration (learning_starts, or the step by which every "
    "buffer surely holds a batch), no longer when the slowest seed of the lockstep group fills its buffer: "
    "elastic and pded seeds are the same alone or in any group; results move only where learning_starts "
    "is below that bound (never at the defaults); dqn and nstep results do not move",
    3: "every number of a training from the project's own fixed-order kernels (networks, Adam, exp/log/pow, "
    "discount powers, a stable HDBSCAN edge order, no fused multiply-adds): the same results on every x86-64 "
    "CPU, other results than revision 2's, which depended on the CPU's vector unit and BLAS branch",
    4: "per_dpp breaks its greedy-MAP ties in a random order of the candidates (drawn from the seed's "
    "generator) instead of by slot, and its default importance weights correct the DPP's selection by each "
    "transition's estimated inclusion rate (sampler.weights=inclusion; the paper's stage-one weights are "
    "sampler.weights=paper, which pded sets); the results of every other sampler do not move",
}
