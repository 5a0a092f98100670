"""Greedy DPP MAP over the distinct columns of candidates with repeated features (diversity kernel).

Candidates whose feature columns are equal bit for bit (the same ``(s, a, r, s')`` in
different replay slots) have equal kernel rows when every quality is 1: greedy MAP
(:func:`samplers.greedy_map.greedy_map_t`) then gives them the same factor column ``c_j``
and the same gain ``d_j^2`` at every step until one of them is selected, since each
step's update of a column reads only that column. So one state per group of equal
columns (``samplers.pair_median.column_groups``) does the work of all its members:

- the step's choice is the largest gain, the lowest-index candidate on ties, so among the
  groups holding the largest gain it is the group whose lowest *unselected* member has
  the lowest index, and that member is the one selected;
- a group with members left keeps its state and is updated as before (its members'
  kernel value with the selected one is ``exp(0) = 1`` exactly, as it is per candidate);
  a group whose last member is selected drops out, as a selected candidate does;
- the quality fill (gain below ``eps``) takes the lowest-index unselected candidates, as
  the per-candidate fill does when every quality is 1.

Every element is computed by the same kernels (:func:`~samplers.greedy_map._kernel_row`,
:func:`~samplers.greedy_map._project`, :func:`~samplers.greedy_map._finish_step`), whose
value for a column does not depend on its position or on the column count, so the
selection equals ``greedy_map_t``'s bit for bit (tested against it) in O(m U F + m^2 U)
for U groups instead of O(m K F + m^2 K).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perdpp.samplers.greedy_map import _finish_step, _first_equal, _kernel_row, _max_value, _project


@njit(cache=True)
def greedy_map_grouped_t(xu, weight, group, m, bandwidth, eps, out):  # pragma: no cover - numba
    """:func:`samplers.greedy_map.greedy_map_t` with every quality 1 on columns ``xt`` [F, K], from their groups.

    ``xu`` [F, U]: one column per group (``samplers.pair_median.representatives``);
    ``weight`` [>= U] the groups' member counts and ``group`` [K] each column's group
    (``samplers.pair_median.column_groups``). ``1 <= m <= K``. Writes the selected
    candidates (column indices of ``xt``) to ``out[:m]`` in selection order; returns the
    number filled by quality, as ``greedy_map_t``.
    """
    f, u = xu.shape
    k = group.shape[0]
    # Members of each group in ascending order: group g's are members[start[g]:start[g] + weight[g]].
    start = np.empty(u, np.int64)
    fill = np.empty(u, np.int64)
    total = 0
    for g in range(u):
        start[g] = total
        fill[g] = total
        total += weight[g]
    members = np.empty(k, np.int64)
    for j in range(k):
        g = group[j]
        members[fill[g]] = j
        fill[g] += 1
    taken = np.zeros(u, np.int64)  # members of each group selected so far
    cis = np.empty((m, u), np.float64)
    d2 = np.ones(u, np.float64)
    row = np.empty(u, np.float64)
    a = np.empty(m, np.float64)
    xi = np.empty(f, np.float64)
    lanes = np.empty(8, np.float64)
    selected = np.zeros(k, np.bool_)
    neg_inv_two_h2 = -1.0 / (2.0 * bandwidth * bandwidth)
    filled = 0
    for i in range(m):
        top = _max_value(d2, lanes)
        best = _first_equal(d2, top)
        low = members[start[best] + taken[best]]
        if taken[best] > 0:
            # Groups are in the order of their first members, so a later group at the same gain can have a
            # lower next member only if this one's first member is gone: look at them all then.
            for g in range(best + 1, u):
                if d2[g] == top:
                    nxt = members[start[g] + taken[g]]
                    if nxt < low:
                        low = nxt
                        best = g
        if not (d2[best] >= eps and d2[best] > 0.0):
            filled = m - i
            j = 0
            for t in range(i, m):
                while selected[j]:
                    j += 1
                out[t] = j
                selected[j] = True
            break
        out[i] = low
        selected[low] = True
        taken[best] += 1
        if i == m - 1:
            break
        inv_di = 1.0 / np.sqrt(d2[best])
        for c in range(f):
            xi[c] = xu[c, best]
        _kernel_row(xu, xi, neg_inv_two_h2, row)
        for t in range(i):
            a[t] = cis[t, best]
        _project(cis, a, i, row)
        if taken[best] == weight[best]:
            d2[best] = -np.inf  # every member selected: out, as a selected candidate
        _finish_step(row, inv_di, cis[i], d2)
    return filled
