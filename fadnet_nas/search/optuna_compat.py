"""What the search needs from Optuna and optuna-dashboard beyond Optuna's trial API, in one place.

optuna-dashboard 0.21 draws a trial as infeasible from the system attribute ``constraints`` (a
list of floats), while Optuna 5 records ``Trial.set_constraint`` values under ``constraints:<key>``.
Writing the dashboard's attribute needs the storage and the trial's id; both are reached through
public storage methods (no ``_storage`` / ``_trial_id``). A test reads the attribute back through
optuna-dashboard's own serializer, so a change in either library fails it.

An export names the trials it exported (user attribute ``variant``) after they finished, and Optuna
refuses to change a finished trial (``check_trial_is_updatable``). :func:`set_finished_trial_user_attr`
writes the row Optuna itself would have written, through the storage's public ``engine``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import optuna
import sqlalchemy
from optuna.storages import BaseStorage, InMemoryStorage, RDBStorage
from optuna.trial import Trial

#: The system attribute optuna-dashboard 0.21 reads the constraints of a trial from.
DASHBOARD_CONSTRAINTS_ATTR = "constraints"


def set_dashboard_constraints(storage: BaseStorage, trial: Trial, values: Sequence[float]) -> None:
    """Record ``values`` (feasible when all <= 0) where optuna-dashboard reads a trial's constraints."""
    study_id = storage.get_study_id_from_name(trial.study.study_name)
    trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, trial.number)
    storage.set_trial_system_attr(trial_id, DASHBOARD_CONSTRAINTS_ATTR, [float(v) for v in values])


# Optuna's RDB schema (stable since Optuna 2, migrated by its alembic versions): one row per
# (trial_id, key) in ``trial_user_attributes``, the value as JSON text. Declared here rather than
# imported from ``optuna.storages._rdb.models``, a private module.
_TRIAL_USER_ATTRIBUTES = sqlalchemy.table(
    "trial_user_attributes", sqlalchemy.column("trial_id"), sqlalchemy.column("key"), sqlalchemy.column("value_json"))


def set_finished_trial_user_attr(storage: BaseStorage, study: optuna.Study, trial_number: int, key: str,
                                 value: Any) -> None:
    """Set (or with ``value=None`` remove) a user attribute of a trial that may have finished.

    ``storage`` is the one ``study`` was opened with: an :class:`~optuna.storages.RDBStorage`
    (SQLite, PostgreSQL, MySQL; the row goes to the database, where optuna-dashboard and every later
    ``load_study`` read it) or an :class:`~optuna.storages.InMemoryStorage`. ``study``'s own copy of
    the trial is updated too: Optuna caches finished trials and never reads them again, so without
    that, ``study.trials`` would keep the old attributes until the study is loaded again.

    >>> set_finished_trial_user_attr(storage, study, 3, "variant", "agx-66ms-t")  # doctest: +SKIP
    """
    study_id = storage.get_study_id_from_name(study.study_name)
    if isinstance(storage, RDBStorage):
        trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, trial_number)
        table = _TRIAL_USER_ATTRIBUTES
        with storage.engine.begin() as connection:  # one transaction: no reader sees the key missing
            connection.execute(table.delete().where(table.c.trial_id == trial_id, table.c.key == key))
            if value is not None:
                connection.execute(table.insert().values(trial_id=trial_id, key=key, value_json=json.dumps(value)))
    elif not isinstance(storage, InMemoryStorage):
        raise TypeError(f"cannot change a finished trial in a {type(storage).__name__}; "
                        "only RDBStorage and InMemoryStorage are supported")
    # deepcopy=False gives the study's cached trials themselves (for InMemoryStorage, the stored
    # trials): Optuna asks callers not to mutate them, and this is the one place that does, on purpose
    for frozen in study.get_trials(deepcopy=False):
        if frozen.number == trial_number:
            if value is None:
                frozen.user_attrs = {k: v for k, v in frozen.user_attrs.items() if k != key}
            else:
                frozen.set_user_attr(key, value)


def fail_stale_trials(study: optuna.Study) -> None:
    """Fail trials whose heartbeat is stale (a killed worker's); a no-op on storages without heartbeats."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
