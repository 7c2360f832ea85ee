"""The study: storage with heartbeats, the sampler, and the loop that fills the study.

``--trials N`` is the size of the study, not of one worker's share: every worker stops once the
study holds N finished (COMPLETE or PRUNED) trials, so several workers on one storage fill it
together, and rerunning an interrupted command resumes it. A worker also *drains* before it
exits: while other workers' trials are RUNNING it waits, failing stale ones (a killed worker's
trial becomes FAIL once its heartbeat is older than the grace period) and running the WAITING
retries that :class:`optuna.storages.RetryHeartbeatStaleTrialCallback` enqueues for them, so
a killed worker loses nothing. A trial that another worker is running counts toward N too, so two
workers together run N candidates, not N each.

Workers may start at the same moment on a new storage: :func:`make_storage` retries when another
process creates the schema at the same time (SQLite and PostgreSQL), and :func:`storage_lock` lets
one worker at a time queue trials, so the study holds each queued candidate once.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import logging
import random
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.study import MaxTrialsCallback
from optuna.trial import FrozenTrial, TrialState

from ..errors import CandidateFailed, FadnetError, SearchError, SpecError, UsageError
from ..spec import SearchSpace, Spec, list_variants, variant
from .objective import SearchObjective
from .optuna_compat import fail_stale_trials

DEFAULT_STORAGE = "sqlite:///studies/fadnet.db"
SAMPLERS = ("tpe", "random", "grid", "nsga2")
METRIC_NAMES = ["EPE", "latency_ms"]
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)
#: what counts toward ``--trials``: finished trials and those that some worker is running
TAKEN = (*FINISHED, TrialState.RUNNING)
#: tries at opening a storage whose schema another process may be creating at the same moment
SCHEMA_ATTEMPTS = 6
#: the words of the errors such a race gives: SQLite's, PostgreSQL's (psycopg2), MySQL's (PyMySQL: 1050 "Table ...
#: already exists", 1062 "Duplicate entry 'v3.2.0.a'" for Optuna's version row) and SQLAlchemy's
_SCHEMA_RACE = ("already exists", "duplicate key", "duplicate entry", "unique constraint", "database is locked")


@dataclass(frozen=True)
class SearchSettings:
    """What makes a study's results comparable: stored on the study, checked on resume."""

    budget_ms: float
    device: str
    resolution: str
    space: str
    proxy: dict[str, Any]
    prune_factor: float

    def to_attrs(self) -> dict[str, Any]:
        return asdict(self)


def make_storage(url: str, heartbeat_interval: int = 10, grace_period: int = 30, max_retry: int = 3,
                 create: bool = True) -> RDBStorage:
    """An RDB storage (SQLite, PostgreSQL, MySQL URL) with heartbeats and stale-trial retries.

    With ``create=False`` a SQLite file that does not exist yet is an error, not a new database.
    """
    if "://" not in url:
        raise UsageError(f"storage URL: {url!r} is not a database URL (e.g. sqlite:///studies/fadnet.db, "
                         "postgresql+psycopg2://user@host/db)", field="storage URL")
    if url.startswith("sqlite:///"):
        path = url[len("sqlite:///"):]
        if not path:
            raise UsageError(f"storage URL: {url!r} names no database file (e.g. sqlite:///studies/fadnet.db)", field="storage URL")
        if path != ":memory:":
            if not create and not Path(path).is_file():
                raise UsageError(f"storage URL: {path}: no such study database", field="storage URL")
            try:
                Path(path).parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise UsageError(f"storage URL: cannot create the folder of {path} ({exc.strerror or exc})",
                                 field="storage URL") from None
    for attempt in range(1, SCHEMA_ATTEMPTS + 1):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            try:
                return RDBStorage(url, heartbeat_interval=heartbeat_interval, grace_period=grace_period,
                                  heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=max_retry))
            except ImportError as exc:
                raise UsageError(f"storage URL: {url}: the database driver is missing ({exc}); "
                                  "for PostgreSQL: pip install -e .[distributed]", field="storage URL") from None
            except Exception as exc:  # sqlalchemy's connection errors are many classes
                if attempt < SCHEMA_ATTEMPTS and _schema_race(exc):
                    # another worker is creating the tables (or the version row) right now: once it has, they exist
                    time.sleep(random.uniform(0.05, 0.2) * attempt)
                    continue
                raise UsageError(f"storage URL: cannot open {url}: {str(exc).splitlines()[0]}", field="storage URL") from None
    raise AssertionError("unreachable")  # the last attempt returns or raises


def _schema_race(exc: Exception) -> bool:
    """Whether ``exc`` is what creating the schema gives when another process creates it at the same moment."""
    # a database's error as the storage's engine (SQLAlchemy) wraps it, told by its class's module, so that the
    # package imports no SQLAlchemy of its own (the storage is Optuna's; tests/test_layout.py)
    from_database = type(exc).__module__.startswith("sqlalchemy") and hasattr(exc, "orig")
    return from_database and any(words in str(exc).lower() for words in _SCHEMA_RACE)


@contextlib.contextmanager
def storage_lock(storage: RDBStorage, name: str) -> Iterator[None]:
    """An exclusive lock named ``name`` that every process using ``storage`` sees, held for the ``with`` block.

    What workers do together that Optuna does not make atomic (queueing trials: :meth:`optuna.Study.enqueue_trial`
    checks for duplicates, then adds, in two steps) is done under it. SQLite: an ``fcntl`` lock on
    ``<database>.lock`` beside the file (not on the database itself, whose POSIX locks SQLite holds);
    PostgreSQL: a session advisory lock; MySQL: ``GET_LOCK``. An in-memory SQLite database is one process's,
    and needs none; other databases get none.

    >>> with storage_lock(storage, "queue:my-study"):  # doctest: +SKIP
    ...     study.enqueue_trial({"encoder_ratio": 2, "decoder_ratio": 1}, skip_if_exists=True)
    """
    dialect = storage.engine.dialect.name
    if dialect == "sqlite":
        database = storage.engine.url.database
        if not database or database == ":memory:":
            yield
            return
        with open(f"{database}.lock", "a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            yield  # (closing the file releases the lock)
        return
    key = int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big", signed=True)
    # the drivers of both (psycopg2, PyMySQL) take %s parameters, handed on as they are by exec_driver_sql
    if dialect == "postgresql":
        take, give = "SELECT pg_advisory_lock(%s)", "SELECT pg_advisory_unlock(%s)"
    elif dialect in ("mysql", "mariadb"):
        # waits of a minute, repeated: MariaDB answers NULL (no lock) to MySQL's negative "wait for ever"
        take, give, key = "SELECT GET_LOCK(%s, 60)", "SELECT RELEASE_LOCK(%s)", f"fadnet-{key}"  # type: ignore[assignment]
    else:  # a database without named locks: one worker at a time is the user's to ensure
        yield
        return
    with storage.engine.connect() as connection:
        while True:
            taken = connection.exec_driver_sql(take, (key,)).scalar()
            if dialect == "postgresql" or taken == 1:  # (pg_advisory_lock returns once it holds the lock)
                break
            if taken is None:
                raise SearchError(f"the database refused the lock {name!r} (GET_LOCK answered NULL)",
                                  field="storage URL")
        try:
            yield
        finally:
            connection.exec_driver_sql(give, (key,))
            connection.commit()


def make_sampler(name: str, seed: int | None, space: SearchSpace) -> optuna.samplers.BaseSampler:
    """The sampler named ``name``; the default ``tpe`` is multivariate TPE with a constant liar.

    Why TPE for the default: the space is small (two integers, 256 points) and a trial costs a
    training run, so the search gets tens of trials, not hundreds. NSGA-II needs several
    generations of a population to beat random sampling; multivariate TPE models E and D
    jointly from the first ten trials on, handles multi-objective studies (MOTPE) and reads the
    latency constraint (c-TPE: infeasible trials go to the "bad" density), and the constant
    liar keeps parallel workers from sampling the same spec at once.
    """
    if name == "tpe":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.TPESampler(multivariate=True, constant_liar=True, seed=seed,
                                              n_startup_trials=6)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if name == "grid":
        grid: dict[str, list] = {key: list(domain.values()) for key, domain in space.params.items()}
        if space.precisions:
            grid["precision"] = list(space.precisions)
        # one order for every worker, whatever its --seed: GridSampler gives trial #k the k-th point of its
        # shuffled grid, so workers with orders of their own would score some points twice and skip others
        return optuna.samplers.GridSampler(grid, seed=0)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=8)
    raise UsageError(f"sampler: {name!r} is not one of {', '.join(SAMPLERS)}", field="sampler")


def open_study(storage: RDBStorage, name: str, sampler: optuna.samplers.BaseSampler,
               settings: SearchSettings) -> tuple[optuna.Study, bool]:
    """Create the study or resume it: ``(study, whether this call created it)``.

    Creation is atomic in the storage (study names are unique), so of several workers started
    together on a new study exactly one is told it created it: that one queues the published
    variants. A study run with other settings is refused.
    """
    try:
        study = optuna.create_study(storage=storage, study_name=name, sampler=sampler,
                                    directions=["minimize", "minimize"])
        created = True
    except optuna.exceptions.DuplicatedStudyError:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
        created = False
    stored = study.user_attrs.get("settings")
    wanted = settings.to_attrs()
    if stored is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names(METRIC_NAMES)
        study.set_user_attr("settings", wanted)
    elif stored != wanted:
        diff = sorted(k for k in wanted if stored.get(k) != wanted[k])
        raise UsageError(f"study name: study {name!r} was run with other settings ({', '.join(diff)}: "
                          f"{', '.join(f'{stored.get(k)!r}' for k in diff)}); resume it with those or pick a new name",
                          field="study name")
    return study, created


def enqueue_published(study: optuna.Study, space: SearchSpace, base: Spec) -> list[str]:
    """Queue the bundled variants (FADNet-T/S/M/++) that lie inside ``space`` as the first trials.

    They anchor the front where a user expects to compare (the published ladder) and give
    even a four-trial ``--quick`` run real points, instead of four random draws that may all
    be over budget. A variant qualifies when the space's base with the variant's values of the
    searched fields *is* that variant (same content hash). Already queued or run parameters
    are skipped, so several workers may call this. Returns the queued names.
    """
    queued = []
    for published in sorted((variant(n) for n in list_variants()), key=lambda v: (v.encoder_ratio, v.decoder_ratio)):
        name = published.name
        params = {key: getattr(published, key, None) for key in space.params}
        if any(value not in space.params[key] for key, value in params.items()):
            continue
        try:
            same = base.replace(**params).content_hash == published.content_hash
        except SpecError:
            continue
        if same:
            study.enqueue_trial(params, user_attrs={"published": name}, skip_if_exists=True)
            queued.append(name)
    return queued


def requeue_interrupted(study: optuna.Study) -> list[int]:
    """Queue again the parameters of FAIL trials that nothing else has run or is running.

    A search stopped with Ctrl-C leaves its running trial FAIL; without this, resuming would
    continue sampling and that candidate would only come back if the sampler drew it again.
    (A killed worker's trial is re-queued by the heartbeat callback and is skipped here.)
    Returns the numbers of the trials whose parameters were queued.
    """
    trials = study.get_trials(deepcopy=False)
    live = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.WAITING, TrialState.RUNNING)
    covered = [t.system_attrs.get("fixed_params", t.params) for t in trials if t.state in live]
    queued = []
    for trial in trials:
        if trial.state == TrialState.FAIL and trial.params and trial.params not in covered:
            study.enqueue_trial(trial.params, user_attrs={"retry_of": trial.number})
            covered.append(trial.params)
            queued.append(trial.number)
    return queued


def _count(study: optuna.Study, states: tuple[TrialState, ...]) -> int:
    return len(study.get_trials(deepcopy=False, states=states))


#: failures in a row, all for one cause, with nothing of this worker finished, that stop a search whatever
#: ``max_failures`` says: the cause is then not the candidates (a broken supernet, unusable data, a bad profile)
SAME_CAUSE_STOP = 3


class _ConsecutiveFailures:
    """Stops the study once ``limit`` of this worker's trials in a row have failed (0: no limit), once
    :data:`SAME_CAUSE_STOP` have failed for one cause before any finished, or once ``total`` have failed before
    any finished (a search that can finish nothing never ends otherwise); remembers why they failed."""

    def __init__(self, limit: int, total: int | None = None) -> None:
        self.limit, self.total, self.count, self.last_reason = limit, total, 0, ""
        self.streak_causes: list[str] = []  # of the failures in a row
        self.causes: list[str] = []  # of every failure of this worker
        self.finished = 0  # this worker's COMPLETE or PRUNED trials

    @property
    def nothing_finished(self) -> bool:
        return self.finished == 0 and bool(self.causes)

    @property
    def same_cause(self) -> bool:
        return self.nothing_finished and len(self.causes) >= SAME_CAUSE_STOP and len(set(self.causes)) == 1

    @property
    def tripped(self) -> bool:
        return ((self.limit > 0 and self.count >= self.limit) or self.same_cause
                or (self.total is not None and self.nothing_finished and len(self.causes) >= self.total))

    def __call__(self, study: optuna.Study, trial: FrozenTrial) -> None:
        if trial.state != TrialState.FAIL:
            self.count = 0
            self.streak_causes = []
            self.finished += trial.state in FINISHED
            return
        self.count += 1
        self.last_reason = str(trial.user_attrs.get("fail_reason") or trial.system_attrs.get("fail_reason", "unknown"))
        cause = str(trial.user_attrs.get("fail_cause") or self.last_reason)
        self.streak_causes.append(cause)
        self.causes.append(cause)
        if self.tripped:
            study.stop()

    def error(self) -> SearchError:
        """Why the search stops: the one cause when every failure had it, else the last reason."""
        if self.nothing_finished:
            if len(set(self.causes)) == 1:
                return SearchError(f"every one of the {len(self.causes)} candidates scored failed for the same reason: "
                                   f"{self.causes[0]}")
            return SearchError(f"every one of the {len(self.causes)} candidates scored failed ({len(set(self.causes))} "
                               f"different reasons); the last: {self.last_reason}")
        if len(set(self.streak_causes)) == 1:
            return SearchError(f"stopped after {self.count} candidates in a row failed for the same reason: "
                               f"{self.streak_causes[0]}")
        return SearchError(f"stopped after {self.count} candidates in a row could not be scored; the last: {self.last_reason}")


class _QuietFailures(logging.Filter):
    """Drops Optuna's "trial failed" record and its traceback for a Ctrl-C or a toolkit error: the objective has
    said why in one line (a :class:`CandidateFailed`), or the command will (any other error)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not (record.exc_info and isinstance(record.exc_info[1], (KeyboardInterrupt, FadnetError)))


def run_search(study: optuna.Study, objective: SearchObjective, n_trials: int, timeout_s: float | None,
               progress: bool = True, max_failures: int = 5) -> None:
    """Fill ``study`` up to ``n_trials`` finished trials, then drain (see the module docstring).

    A candidate that cannot be scored (:class:`~fadnet_nas.errors.CandidateFailed`) is a FAIL trial
    (one line, Optuna's traceback is not printed) and the search goes on; ``max_failures`` of them in a
    row (0: no limit) stop it with a :class:`~fadnet_nas.errors.SearchError` that gives the cause. So do,
    whatever ``max_failures`` says, :data:`SAME_CAUSE_STOP` failures for one cause before anything
    finished, ``n_trials`` failures before anything finished, and a search that ends with every
    candidate it scored failed: that cause is what to fix, not the budget.
    """
    quiet = _QuietFailures()
    logging.getLogger("optuna").addFilter(quiet)
    failures = _ConsecutiveFailures(max_failures, n_trials)
    try:
        _fill(study, objective, n_trials, timeout_s, progress, failures)
    finally:
        logging.getLogger("optuna").removeFilter(quiet)
    if failures.nothing_finished and not _count(study, (TrialState.COMPLETE,)):  # (e.g. --timeout ended it)
        raise failures.error()


def _unless_surplus(study: optuna.Study, objective: SearchObjective, n_trials: int) -> Callable[[optuna.Trial], Any]:
    """``objective``, except for a trial the study no longer wants: one Optuna sampled (it took no queued pair)
    while the other trials already fill the study's ``n_trials``. That happens when another worker took the
    last queued trial between this worker's count and its ``ask``; such a trial is pruned unscored, with
    ``status: surplus``, so no candidate is scored twice and no score is copied into a second trial."""

    def bounded(trial: optuna.Trial) -> Any:
        trials = study.get_trials(deepcopy=False)
        queued = any("fixed_params" in t.system_attrs for t in trials if t.number == trial.number)
        taken = sum(t.state in TAKEN for t in trials) - 1  # (TAKEN counts this RUNNING trial)
        if not queued and taken >= n_trials:
            trial.set_user_attr("status", "surplus")
            raise optuna.TrialPruned("surplus: the study already holds its trials (another worker took the last "
                                     "queued one)")
        return objective(trial)

    return bounded


def _fill(study: optuna.Study, objective: SearchObjective, n_trials: int, timeout_s: float | None, progress: bool,
          failures: _ConsecutiveFailures) -> None:
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    wanted = _unless_surplus(study, objective, n_trials)

    def remaining() -> float | None:
        return None if deadline is None else max(0.0, deadline - time.monotonic())

    stop_at = MaxTrialsCallback(n_trials, states=TAKEN)  # (after this worker's trial: others' running ones count)
    interval = objective.poll_s
    first = True
    while True:
        left = n_trials - _count(study, TAKEN)  # (this worker runs none here: the RUNNING are other workers')
        waiting = _count(study, (TrialState.WAITING,))
        if left > 0 or waiting:
            if remaining() == 0.0:
                return
            study.optimize(wanted, n_trials=max(left, waiting), timeout=remaining(),
                           callbacks=[stop_at, failures] if left > 0 else [failures], catch=(CandidateFailed,),
                           show_progress_bar=progress and first, gc_after_trial=True)
            first = False
            if failures.tripped:
                raise failures.error()
            if left <= 0:
                continue
        # drain: trials of other (possibly dead) workers
        if not study.get_trials(deepcopy=False, states=(TrialState.RUNNING, TrialState.WAITING)):
            if _count(study, FINISHED) >= n_trials:
                return
            continue
        if remaining() == 0.0:
            return
        time.sleep(interval)
        fail_stale_trials(study)
