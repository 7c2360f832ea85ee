"""What the search needs from Optuna and optuna-dashboard beyond Optuna's trial API, in one place.

optuna-dashboard 0.21 draws a trial as infeasible from the system attribute ``constraints`` (a
list of floats), while Optuna 5 records ``Trial.set_constraint`` values under ``constraints:<key>``.
Writing the dashboard's attribute needs the storage and the trial's id; both are reached through
public storage methods (no ``_storage`` / ``_trial_id``), while the trial runs. A test reads the
attribute back through optuna-dashboard's own serializer, so a change in either library fails it.

Nothing here changes a finished trial (Optuna forbids it: ``UpdateFinishedTrialError``); what an
export records after the trials finished goes to the study's user attributes (:mod:`.export`).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import optuna
from optuna.storages import BaseStorage
from optuna.trial import Trial

#: The system attribute optuna-dashboard 0.21 reads the constraints of a trial from.
DASHBOARD_CONSTRAINTS_ATTR = "constraints"


def set_dashboard_constraints(storage: BaseStorage, trial: Trial, values: Sequence[float]) -> None:
    """Record ``values`` (feasible when all <= 0) where optuna-dashboard reads a trial's constraints."""
    study_id = storage.get_study_id_from_name(trial.study.study_name)
    trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, trial.number)
    storage.set_trial_system_attr(trial_id, DASHBOARD_CONSTRAINTS_ATTR, [float(v) for v in values])


def fail_stale_trials(study: optuna.Study) -> None:
    """Fail trials whose heartbeat is stale (a killed worker's); a no-op on storages without heartbeats."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
