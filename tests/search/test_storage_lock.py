"""The cross-process lock searches queue their trials under (``fadnet_nas.search.study.storage_lock``), on each
database that has one: SQLite (a file lock beside the database), PostgreSQL (an advisory lock) and MySQL/MariaDB
(``GET_LOCK``), each against a real server as the project's machines run them."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import pytest

from tests.helpers import ROOT, mysql_url_or_skip, postgres_url_or_skip

#: a process that takes the lock, says when it holds it and when it lets go, and holds it a while
_HOLDER = textwrap.dedent("""
    import sys, time
    from fadnet_nas.search.study import make_storage, storage_lock
    storage = make_storage(sys.argv[1])  # (it retries the schema race of processes opening a new database together)
    with open(sys.argv[2], "a") as log:
        print("ready", flush=True)
        with storage_lock(storage, sys.argv[3]):
            log.write(f"enter {time.monotonic()}\\n"); log.flush()
            time.sleep(float(sys.argv[4]))
            log.write(f"leave {time.monotonic()}\\n"); log.flush()
""")


def _url(kind: str, tmp_path) -> str:
    if kind == "sqlite":
        return f"sqlite:///{tmp_path / 'study.db'}"
    return postgres_url_or_skip() if kind == "postgresql" else mysql_url_or_skip()


@pytest.mark.parametrize("kind", ["sqlite", "postgresql", "mysql"])
def test_processes_holding_the_storage_lock_take_turns(tmp_path, kind):
    url = _url(kind, tmp_path)
    name = f"queue:lock-test-{time.time_ns()}"  # a name of this run's own on a shared server
    log = tmp_path / "log.txt"
    holders = [subprocess.Popen([sys.executable, "-c", _HOLDER, url, str(log), name, "1.0"], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(3)]
    for holder in holders:
        _, err = holder.communicate(timeout=120)
        assert holder.returncode == 0, err
    events = [line.split() for line in log.read_text().splitlines()]
    assert [e[0] for e in events] == ["enter", "leave"] * 3  # never two holders at once
    times = [float(e[1]) for e in events]
    assert times == sorted(times)


@pytest.mark.parametrize("kind", ["postgresql", "mysql"])
def test_locks_of_two_names_do_not_wait_for_each_other(tmp_path, kind):
    url = _url(kind, tmp_path)
    log = tmp_path / "log.txt"
    stamp = time.time_ns()
    holders = [subprocess.Popen([sys.executable, "-c", _HOLDER, url, str(log), f"queue:{stamp}-{i}", "3.0"], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    for holder in holders:
        _, err = holder.communicate(timeout=120)
        assert holder.returncode == 0, err
    assert [line.split()[0] for line in log.read_text().splitlines()][:2] == ["enter", "enter"]
