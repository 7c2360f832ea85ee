"""The one place the search reaches past Optuna's trial API: fails if Optuna or the dashboard change."""

from __future__ import annotations

import uuid

import optuna
import pytest
from optuna_dashboard._serializer import serialize_frozen_trial  # the dashboard's own reader, on purpose

from fadnet_nas.search.optuna_compat import set_dashboard_constraints, set_finished_trial_user_attr

from ..helpers import postgres_url_or_skip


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


def _postgres_url_or_skip() -> str:
    return postgres_url_or_skip()


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_a_finished_trials_user_attr_changes_where_optuna_and_the_dashboard_read_it(tmp_path, backend):
    url = f"sqlite:///{tmp_path / 'u.db'}" if backend == "sqlite" else _postgres_url_or_skip()
    storage = optuna.storages.RDBStorage(url)
    name = f"u-{uuid.uuid4().hex[:8]}"
    study = optuna.create_study(storage=storage, study_name=name, directions=["minimize", "minimize"])
    try:
        for i in range(2):
            study.add_trial(optuna.trial.create_trial(values=[1.0 + i, 2.0], user_attrs={"keep": i}))
        assert study.trials[1].user_attrs == {"keep": 1}  # Optuna now caches the finished trials
        with pytest.raises(optuna.exceptions.UpdateFinishedTrialError):  # the public API refuses, which is why the wrapper exists
            study_id = storage.get_study_id_from_name(name)
            storage.set_trial_user_attr(storage.get_trial_id_from_study_id_trial_number(study_id, 1), "x", 1)

        set_finished_trial_user_attr(storage, study, 1, "variant", "agx-66ms-t")
        set_finished_trial_user_attr(storage, study, 1, "variant", "agx-66ms-s")  # a second write replaces the first
        set_finished_trial_user_attr(storage, study, 0, "variant", {"any": ["json", 1]})
        assert study.trials[1].user_attrs == {"keep": 1, "variant": "agx-66ms-s"}  # the same study object
        again = optuna.load_study(study_name=name, storage=url)  # a fresh reader: what the database holds
        assert [t.user_attrs for t in again.trials] == [{"keep": 0, "variant": {"any": ["json", 1]}},
                                                        {"keep": 1, "variant": "agx-66ms-s"}]
        serialized = serialize_frozen_trial(again._study_id, again.trials[1], {})
        assert {"key": "variant", "value": "agx-66ms-s"} in serialized["user_attrs"]

        set_finished_trial_user_attr(storage, study, 1, "variant", None)  # None removes the attribute
        assert study.trials[1].user_attrs == {"keep": 1}
        assert optuna.load_study(study_name=name, storage=url).trials[1].user_attrs == {"keep": 1}
    finally:
        optuna.delete_study(study_name=name, storage=storage)


def test_a_finished_trials_user_attr_changes_in_memory():
    storage = optuna.storages.InMemoryStorage()
    study = optuna.create_study(storage=storage, directions=["minimize", "minimize"])
    study.add_trial(optuna.trial.create_trial(values=[1.0, 2.0]))
    set_finished_trial_user_attr(storage, study, 0, "variant", "x-t")
    assert study.trials[0].user_attrs == {"variant": "x-t"}
    set_finished_trial_user_attr(storage, study, 0, "variant", None)
    assert study.trials[0].user_attrs == {}


def test_other_storages_are_refused(tmp_path):
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(tmp_path / "j.log")))
    study = optuna.create_study(storage=storage, directions=["minimize", "minimize"])
    study.add_trial(optuna.trial.create_trial(values=[1.0, 2.0]))
    with pytest.raises(TypeError, match="JournalStorage"):
        set_finished_trial_user_attr(storage, study, 0, "variant", "x-t")
