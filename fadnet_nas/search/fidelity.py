"""How faithfully the accuracy proxy ranks candidates: Kendall's tau between two EPE lists.

The search only needs the proxy to *order* specs the way a longer training would, so the
figure of merit is a rank correlation, not an error: ``benchmarks/bench_proxy_fidelity.py``
trains the same specs with the proxy and with a run several times longer and reports
:func:`kendall_tau` between the two EPE lists.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def kendall_tau(a: Sequence[float], b: Sequence[float]) -> float:
    """Kendall's tau-b of two equally long sequences (ties in either count as neither order).

    >>> kendall_tau([1, 2, 3, 4], [10, 20, 30, 40])
    1.0
    >>> kendall_tau([1, 2, 3], [3, 2, 1])
    -1.0
    """
    if len(a) != len(b):
        raise ValueError(f"kendall_tau: sequences differ in length ({len(a)} vs {len(b)})")
    concordant = discordant = ties_a = ties_b = 0
    for i in range(len(a)):
        for j in range(i + 1, len(a)):
            da, db = a[i] - a[j], b[i] - b[j]
            if da == 0 and db == 0:
                continue
            if da == 0:
                ties_a += 1
            elif db == 0:
                ties_b += 1
            elif (da > 0) == (db > 0):
                concordant += 1
            else:
                discordant += 1
    denominator = math.sqrt((concordant + discordant + ties_a) * (concordant + discordant + ties_b))
    if denominator == 0:
        raise ValueError("kendall_tau: needs at least two distinct values in each sequence")
    return (concordant - discordant) / denominator
