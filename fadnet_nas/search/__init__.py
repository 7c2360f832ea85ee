"""Latency-constrained architecture search over a space of FADNet++ specs (Optuna).

The parts, by role:

- :mod:`.proxy`         — the accuracy proxy: a short four-round training run, then validation EPE;
- :mod:`.objective`     — one trial: sample (E, D), look the spec up in the cache, price it with the
  latency estimators of :mod:`fadnet_nas.cost.estimator`, train it;
- :mod:`.study`         — storage (heartbeats, retries), sampler, the optimisation loop;
- :mod:`.export`        — ``best.yaml``, the named Pareto variants, their weights, ``variants.json``;
- :mod:`.plot`          — the Pareto plot: budget, constant guess and the variants' names drawn in;
- :mod:`.optuna_compat` — what the search needs beyond Optuna's trial API, behind public calls;
- ``__main__``          — the command, ``python -m fadnet_nas.search``.

>>> # python -m fadnet_nas.search --budget-ms 66 --device agx
"""

from .export import ExportedSpec, ExportResult, export_study
from .objective import SearchObjective
from .proxy import ProxyConfig, proxy_epe
from .study import SearchSettings, make_sampler, make_storage, run_search

__all__ = [
    "ExportResult", "ExportedSpec", "ProxyConfig", "SearchObjective", "SearchSettings", "export_study", "make_sampler",
    "make_storage", "proxy_epe", "run_search",
]
