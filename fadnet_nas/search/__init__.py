"""Latency-constrained architecture search over a space of FADNet++ specs (Optuna).

The parts, by role:

- :mod:`.latency`   — the one place that turns ``--device`` into a latency (measured or predicted);
- :mod:`.proxy`     — the accuracy proxy: a short four-round training run, then validation EPE;
- :mod:`.objective` — one trial: sample (E, D), look the spec up in the cache, price it, train it;
- :mod:`.study`     — storage (heartbeats, retries), sampler, the optimisation loop;
- :mod:`.export`    — ``best.yaml``, the named Pareto variants and the Pareto plot;
- :mod:`.cli`       — ``python -m fadnet_nas.search``.

>>> # python -m fadnet_nas.search --budget-ms 66 --device agx
"""

from .export import ExportResult, export_study
from .latency import LatencyResult, latency_for
from .objective import SearchObjective
from .proxy import ProxyConfig, proxy_epe
from .study import SearchSettings, make_sampler, make_storage, run_search

__all__ = [
    "ExportResult", "LatencyResult", "ProxyConfig", "SearchObjective", "SearchSettings", "export_study",
    "latency_for", "make_sampler", "make_storage", "proxy_epe", "run_search",
]
