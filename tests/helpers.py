"""Test helpers: where the reference data lives and how to run a CLI as a user would."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference"


def reference_file(name: str) -> Path:
    path = REFERENCE / name
    if not path.is_file():
        pytest.skip(f"reference data {path} is absent (it lives in ../shared/reference beside the project)")
    return path


def benchmark_module(name: str) -> ModuleType:
    """A module of ``benchmarks/`` (not a package: the scripts import their siblings by name), loaded by path."""
    spec = importlib.util.spec_from_file_location(f"benchmarks.{name}", ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # (dataclasses look their module up there)
    spec.loader.exec_module(module)
    return module


def run_cli(*args: str, cwd: Path = ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``python -m <args>`` the way a user would, from the project root."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def postgres_url_or_skip(url: str | None = None) -> str:
    """The test PostgreSQL URL (``FADNET_TEST_POSTGRES`` or the project's local server); skip, or fail under CI,
    when nothing answers there."""
    url = url or os.environ.get("FADNET_TEST_POSTGRES", "postgresql+psycopg2://postgres@127.0.0.1:5432/test")
    return _database_url_or_skip(url, "PostgreSQL", "FADNET_TEST_POSTGRES")


def mysql_url_or_skip() -> str:
    """The test MySQL/MariaDB URL (``FADNET_TEST_MYSQL`` or the project machines' local MariaDB); skip, or fail
    under CI, when nothing answers there."""
    url = os.environ.get("FADNET_TEST_MYSQL", "mysql+pymysql://root@127.0.0.1:3306/test")
    return _database_url_or_skip(url, "MySQL", "FADNET_TEST_MYSQL")


def _database_url_or_skip(url: str, what: str, variable: str) -> str:
    import sqlalchemy

    try:
        with sqlalchemy.create_engine(url).connect():
            pass
    except Exception as exc:  # no server, no driver, refused: all mean "cannot run this here"
        reason = f"no {what} answers at {url} ({type(exc).__name__}); set {variable}"
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason)
    return url


def stop_after_updates(trainer, updates: int) -> None:
    """Make ``trainer`` ask to stop (as Ctrl-C does) right after its ``updates``-th optimizer update."""
    step = trainer.optimizer.step

    def stepped(*args, **kwargs):
        result = step(*args, **kwargs)
        if trainer.position.global_step == updates - 1:
            trainer.request_stop()
        return result

    trainer.optimizer.step = stepped
