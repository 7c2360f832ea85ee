"""Workers that start together on one storage: the schema created once, each candidate scored once (issue 28)."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import uuid

import optuna
import pytest

from fadnet_nas.search.study import make_sampler
from fadnet_nas.spec import load_space

from ..helpers import ROOT, mysql_url_or_skip, postgres_url_or_skip
from .test_search import BUDGET_MS, _space

ROUNDS, WORKERS = 4, 3


def _open_together(urls: list[str], barrier, results) -> None:
    """One worker: for each URL, wait for the others, then open the storage at the same moment as they do."""
    from fadnet_nas.search.study import make_storage

    for url in urls:
        barrier.wait(timeout=120)
        try:
            make_storage(url)
            results.put("ok")
        except BaseException as exc:
            results.put(f"{type(exc).__name__}: {exc}")


def _all_open(urls: list[str]) -> list[str]:
    """What each of WORKERS processes got from opening each of ``urls`` together (``"ok"`` or the error)."""
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(WORKERS), context.Queue()
    workers = [context.Process(target=_open_together, args=(urls, barrier, results)) for _ in range(WORKERS)]
    for worker in workers:
        worker.start()
    outcomes = [results.get(timeout=300) for _ in range(WORKERS * len(urls))]
    for worker in workers:
        worker.join(timeout=60)
    return outcomes


def test_processes_opening_a_new_sqlite_file_together_all_open_it(tmp_path):
    # before the retry, about one round in two gave "(sqlite3.OperationalError) table ... already exists"
    outcomes = _all_open([f"sqlite:///{tmp_path / f'fresh{i}.db'}" for i in range(ROUNDS)])
    assert outcomes == ["ok"] * (WORKERS * ROUNDS), [o for o in outcomes if o != "ok"]


def _open_fresh(url: str, create: str, drop: str, url_of) -> list[str]:
    """:func:`_all_open` over ROUNDS new, empty namespaces of the server at ``url``: each made with ``create``
    (a statement with ``{}`` for its name), opened as ``url_of(name)``, then removed with ``drop``."""
    import sqlalchemy

    engine = sqlalchemy.create_engine(url, isolation_level="AUTOCOMMIT")
    names = [f"fadnet_fresh_{uuid.uuid4().hex[:8]}" for _ in range(ROUNDS)]
    with engine.connect() as connection:
        for name in names:
            connection.execute(sqlalchemy.text(create.format(name)))
    try:
        return _all_open([url_of(name) for name in names])
    finally:
        with engine.connect() as connection:
            for name in names:
                connection.execute(sqlalchemy.text(drop.format(name)))


def test_processes_opening_a_new_postgresql_schema_together_all_open_it():
    url = postgres_url_or_skip()
    separator = "&" if "?" in url else "?"
    # an empty schema first on the search path: the storage creates Optuna's tables there, as in a new database
    outcomes = _open_fresh(url, "CREATE SCHEMA {}", "DROP SCHEMA {} CASCADE",
                           lambda schema: f"{url}{separator}options=-csearch_path%3D{schema}")
    # before the retry, nearly every round gave "(psycopg2.errors.UniqueViolation) duplicate key value violates
    # unique constraint "pg_type_typname_nsp_index""
    assert outcomes == ["ok"] * (WORKERS * ROUNDS), [o for o in outcomes if o != "ok"]


@pytest.mark.parametrize("words", [
    "(pymysql.err.IntegrityError) (1062, \"Duplicate entry 'v3.2.0.a' for key 'PRIMARY'\")",  # CI's fresh MariaDB
    "(pymysql.err.OperationalError) (1050, \"Table 'studies' already exists\")",
    '(psycopg2.errors.UniqueViolation) duplicate key value violates unique constraint "pg_type_typname_nsp_index"',
    "(sqlite3.OperationalError) table studies already exists",
])
def test_each_database_s_words_for_a_schema_another_process_is_creating_count_as_that_race(words):
    import sqlalchemy

    from fadnet_nas.search.study import _schema_race

    assert _schema_race(sqlalchemy.exc.IntegrityError("INSERT INTO version_info ...", {}, Exception(words)))
    assert not _schema_race(sqlalchemy.exc.OperationalError("SELECT 1", {}, Exception("(2003, \"Can't connect\")")))


def test_processes_opening_a_new_mysql_database_together_all_open_it():
    url = mysql_url_or_skip()
    server = url.rsplit("/", 1)[0]
    outcomes = _open_fresh(url, "CREATE DATABASE {}", "DROP DATABASE {}", lambda database: f"{server}/{database}")
    # timing-dependent (it passed here before the fix too); before "duplicate entry" counted as the race, CI's fresh
    # MariaDB gave "(pymysql.err.IntegrityError) (1062, "Duplicate entry 'v3.2.0.a' for key 'PRIMARY'")" to one of two
    # processes opening it together
    assert outcomes == ["ok"] * (WORKERS * ROUNDS), [o for o in outcomes if o != "ok"]


def test_two_searches_started_together_on_a_fresh_sqlite_file_both_finish_and_score_each_candidate_once(tmp_path):
    storage = f"sqlite:///{tmp_path / 'fresh.db'}"
    args = [sys.executable, "-m", "fadnet_nas.search", "--quick", "--budget-ms", str(BUDGET_MS), "--device", "agx",
            "--space", str(_space(tmp_path)), "--storage", storage, "--out", str(tmp_path / "studies"), "--no-progress",
            "--study-name", "together", "--grace-period", "900"]  # (a loaded machine's slow heartbeat is not a death)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    logs = [tmp_path / f"worker{seed}.log" for seed in (1, 2)]
    workers = [subprocess.Popen([*args, "--seed", str(seed)], cwd=tmp_path, env=env, stdout=log.open("w"),
                                stderr=subprocess.STDOUT) for seed, log in zip((1, 2), logs)]
    try:
        for worker in workers:
            worker.wait(timeout=1800)  # seconds on an idle machine; minutes on one that others keep busy
    except subprocess.TimeoutExpired:
        pytest.fail("the workers did not finish:\n" + "\n----\n".join(log.read_text()[-3000:] for log in logs))
    finally:
        for worker in workers:
            if worker.poll() is None:
                worker.kill()
    assert [w.returncode for w in workers] == [0, 0], "\n----\n".join(log.read_text()[-3000:] for log in logs)
    trials = optuna.load_study(study_name="together", storage=storage).get_trials(deepcopy=False)
    scored = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    pairs = [(t.params["encoder_ratio"], t.params["decoder_ratio"]) for t in scored]
    # the three pairs that can meet the budget, each once, all scored ((2, 2) at 47.7 ms cannot)
    assert sorted(pairs) == [(1, 1), (1, 2), (2, 1)], pairs
    assert len({t.user_attrs["content_hash"] for t in scored}) == 3
    # a worker that asked for a trial just after the other took the last queued one got a sampled trial the study
    # no longer wanted: pruned before it chose a pair, never scored (once, on a loaded CI machine, it reused
    # (1, 1)'s score as a fourth COMPLETE trial)
    others = [t for t in trials if t.state != optuna.trial.TrialState.COMPLETE]
    assert all(t.state == optuna.trial.TrialState.PRUNED and t.user_attrs.get("status") == "surplus" and not t.params
               for t in others), [(t.state, t.user_attrs.get("status"), t.params) for t in others]
    # both exported into the study's folder; the copies beside it are one whole export
    folder = tmp_path / "studies" / "together"
    assert (folder / "best.yaml").read_bytes() == (tmp_path / "studies" / "best.yaml").read_bytes()
    assert (folder / "best.pth").read_bytes() == (tmp_path / "studies" / "best.pth").read_bytes()


@pytest.mark.parametrize("seeds", [(0, 1), (3, 7)])
def test_the_grid_is_visited_in_one_order_whatever_each_workers_seed(tmp_path, seeds):
    """GridSampler gives trial #k the k-th point of its shuffled grid: workers with orders of their own would score
    some points twice and others never."""
    space = load_space(_space(tmp_path, encoder=(1, 2, 3), decoder=(1, 2, 3)))
    study = optuna.create_study(directions=["minimize", "minimize"])
    drawn = []

    def objective(trial: optuna.Trial) -> tuple[float, float]:
        drawn.append((trial.suggest_int("encoder_ratio", 1, 3), trial.suggest_int("decoder_ratio", 1, 3)))
        return 1.0, 1.0

    for number in range(9):  # the workers take turns at the study's trials
        study.sampler = make_sampler("grid", seeds[number % 2], space)
        study.optimize(objective, n_trials=1)
    assert len(set(drawn)) == 9, drawn


def test_a_sampled_trial_the_study_no_longer_wants_is_pruned_unscored():
    """The race of two workers on the last queued trial, played out in one process: the loser's ask() gets a
    sampled trial while the study's trials are all taken; it is pruned before any pair is chosen or scored."""
    from fadnet_nas.search.study import _unless_surplus

    study = optuna.create_study(directions=["minimize", "minimize"])
    study.enqueue_trial({"x": 1})
    calls = []

    def objective(trial):
        calls.append(trial.number)
        return trial.suggest_int("x", 0, 3), 1.0

    wanted = _unless_surplus(study, objective, n_trials=1)
    queued = study.ask()  # the other worker's: the last queued trial, now RUNNING
    late = study.ask()  # this worker's: no queued trial left, so Optuna samples one
    with pytest.raises(optuna.TrialPruned):
        wanted(late)
    recorded = study.get_trials(deepcopy=False)[late.number]
    assert calls == [] and recorded.user_attrs["status"] == "surplus"
    assert not recorded.params
    assert wanted(queued) == (1, 1.0) and calls == [queued.number]  # a queued trial is always scored
    fresh = optuna.create_study(directions=["minimize", "minimize"])
    assert _unless_surplus(fresh, objective, n_trials=2)(fresh.ask()) is not None  # a wanted sampled trial is too
