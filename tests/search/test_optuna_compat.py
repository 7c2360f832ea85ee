"""The one place the search reaches past Optuna's trial API: fails if Optuna or the dashboard change."""

from __future__ import annotations

import optuna
from optuna_dashboard._serializer import serialize_frozen_trial  # the dashboard's own reader, on purpose

from fadnet_nas.search.optuna_compat import set_dashboard_constraints


def test_dashboard_reads_the_constraints_we_write(tmp_path):
    storage = optuna.storages.RDBStorage(f"sqlite:///{tmp_path / 'c.db'}")
    study = optuna.create_study(storage=storage, study_name="c", directions=["minimize", "minimize"])

    def objective(trial: optuna.Trial) -> tuple[float, float]:
        trial.suggest_int("e", 1, 2)
        set_dashboard_constraints(storage, trial, [3.5])
        return 1.0, 2.0

    study.optimize(objective, n_trials=2)
    for frozen in study.get_trials():
        assert frozen.system_attrs["constraints"] == [3.5]
        serialized = serialize_frozen_trial(study._study_id, frozen, {})
        assert serialized["constraints"] == [3.5]
