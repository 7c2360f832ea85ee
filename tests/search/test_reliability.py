"""The search under hostile input: it never hangs, never scores NaN, never writes outside --out."""

from __future__ import annotations

import math

import optuna
import pytest

import fadnet_nas.cli
import fadnet_nas.search.__main__ as search_command
from fadnet_nas.errors import TrainingError
from fadnet_nas.export.__main__ import main as export_main
from fadnet_nas.search import accuracy as accuracy_module
from fadnet_nas.spec.space import SPACES

from .test_search import _space

search_main = search_command.main


def _args(tmp_path, *extra, budget="1000"):
    return ["--quick", "--budget-ms", budget, "--device", "agx", "--space", str(_space(tmp_path)),
            "--storage", f"sqlite:///{tmp_path / 's.db'}", "-o", str(tmp_path / "out"), "--no-progress",
            "--study-name", "s", "--sampler", "grid", "--trials", "4", "--accuracy", "proxy", *extra]


def _one_error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line]
    assert lines and lines[-1].startswith("error: ") and "Traceback" not in err, err
    return lines[-1]


@pytest.mark.parametrize("failure", ["nan", "diverges"])
def test_a_search_whose_candidates_all_fail_stops_with_the_reason(tmp_path, monkeypatch, capsys, failure):
    def proxy(spec, config, precision="fp32"):
        if failure == "diverges":
            raise TrainingError("non-finite loss (nan) at round 1, epoch 1, step 1; stopped, nothing was saved")
        return math.nan

    monkeypatch.setattr(accuracy_module, "proxy_epe", proxy)
    assert fadnet_nas.cli.run(search_main, _args(tmp_path, "--max-failures", "2")) == 1
    line = _one_error_line(capsys.readouterr().err)
    cause = "the accuracy proxy's validation EPE is nan" if failure == "nan" else "the accuracy proxy could not score it: non-finite loss"
    assert f"every one of the 2 candidates scored failed for the same reason: {cause}" in line
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{tmp_path / 's.db'}")
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.FAIL] * 2
    assert not (tmp_path / "out" / "best.yaml").exists()


def test_a_constant_guess_that_is_not_finite_is_refused_before_a_study_exists(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(search_command, "constant_epe", lambda config, max_disp: math.nan)
    assert fadnet_nas.cli.run(search_main, _args(tmp_path)) == 2
    assert "a constant guess scores EPE nan" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "s.db").exists()


@pytest.mark.parametrize("budget, message", [("nan", "must be a finite number, got 'nan'"), ("inf", "must be a finite number"),
                                             ("-1", "must be greater than 0, got -1"), ("0", "must be greater than 0, got 0")])
def test_a_budget_that_is_not_a_positive_number_is_refused(tmp_path, capsys, budget, message):
    assert fadnet_nas.cli.run(search_main, _args(tmp_path, budget=budget)) == 2
    assert f"--budget-ms: {message}" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "s.db").exists()


@pytest.mark.parametrize("storage, message", [
    ("sqlite:///", "names no database file"),
    ("sqlite:///{tmp}/file/x.db", "cannot create the folder of {tmp}/file/x.db"),  # (under a file: not even root can)
    ("nonsense", "is not a database URL"),
])
def test_bad_storage_urls_are_one_line(tmp_path, capsys, storage, message):
    (tmp_path / "file").write_text("")
    args = _args(tmp_path)
    args[args.index("--storage") + 1] = storage.format(tmp=tmp_path)
    assert fadnet_nas.cli.run(search_main, args) == 2
    assert message.format(tmp=tmp_path) in _one_error_line(capsys.readouterr().err)


def test_an_out_that_is_a_file_fails_before_any_trial(tmp_path, capsys):
    (tmp_path / "out").write_text("a file")
    assert fadnet_nas.cli.run(search_main, _args(tmp_path)) == 2
    assert "exists and is not a folder" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "s.db").exists()


def test_names_never_climb_out_of_the_output_folder(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    assert fadnet_nas.cli.run(search_main, _args(work, "--names", "../../x", budget="46")) == 0
    for names in ("/abs/evil", "a/b/x", "..", "../.."):
        code = fadnet_nas.cli.run(export_main, ["--storage", f"sqlite:///{work / 's.db'}", "--study-name", "s",
                                                "-o", str(work / "out"), "--names", names])
        assert code in (0, 2)
    written = {p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file()}
    outside = {p for p in written if p.parts[:2] != ("work", "out") and p.name not in ("s.db", "s.db.lock", "tiny.yaml")}
    assert not outside, outside
    assert (work / "out" / "s" / "x-t.yaml").is_file() and (work / "out" / "s" / "abs-evil-t.yaml").is_file()


def test_exporting_an_unknown_study_creates_nothing(tmp_path, capsys):
    code = fadnet_nas.cli.run(export_main, ["--storage", f"sqlite:///{tmp_path / 'db' / 'none.db'}",
                                            "--study-name", "s", "-o", str(tmp_path / "out")])
    assert code == 2 and "no such study database" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "db").exists() and not (tmp_path / "out").exists()


def test_ctrl_c_during_a_search_is_one_line_without_optunas_traceback(tmp_path, monkeypatch, capfd):
    def interrupted(spec, config, precision="fp32"):
        raise KeyboardInterrupt

    monkeypatch.setattr(accuracy_module, "proxy_epe", interrupted)
    assert fadnet_nas.cli.run(search_main, _args(tmp_path)) == 130
    err = capfd.readouterr().err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "interrupted"


def test_of_workers_opening_a_new_study_together_exactly_one_creates_it(tmp_path):
    import threading

    from fadnet_nas.search.study import SearchSettings, make_sampler, make_storage, open_study
    from fadnet_nas.spec import load_space

    space = load_space(_space(tmp_path))
    settings = SearchSettings(46.0, "profile:agx", "576x960", "tiny", {}, 1.2)
    for attempt in range(3):
        storage = make_storage(f"sqlite:///{tmp_path / f'race{attempt}.db'}")
        barrier, created = threading.Barrier(3), []

        def worker(storage=storage, barrier=barrier, created=created):
            barrier.wait()
            created.append(open_study(storage, "s", make_sampler("tpe", 0, space), settings)[1])

        threads = [threading.Thread(target=worker) for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(created) == [False, False, True]  # so the published ladder is queued once


def test_when_every_candidate_fails_for_one_reason_the_search_says_it_in_one_line_each(tmp_path, monkeypatch, capfd):
    """Not "no candidate meets the budget", and not Optuna's traceback for each failed trial."""
    monkeypatch.setattr(accuracy_module, "proxy_epe", lambda spec, config, precision="fp32": math.nan)
    assert fadnet_nas.cli.run(search_main, _args(tmp_path, "--max-failures", "0")) == 1
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err and "no candidate meets" not in out + err
    assert err.strip().splitlines()[-1] == ("error: every one of the 3 candidates scored failed for the same reason: the "
                                            "accuracy proxy's validation EPE is nan")  # (3: even with --max-failures 0)
    for number in range(3):  # one line per failed trial
        assert sum(line.startswith(f"trial {number} ") for line in (out + err).splitlines()) == 1
    trials = optuna.load_study(study_name="s", storage=f"sqlite:///{tmp_path / 's.db'}").trials
    assert [t.user_attrs["fail_cause"] for t in trials] == ["the accuracy proxy's validation EPE is nan"] * 3


def test_with_a_supernet_trials_are_drawn_within_its_widths(tmp_path, monkeypatch):
    from fadnet_nas.model import build_model
    from fadnet_nas.search.accuracy import SupernetAccuracy

    from ..supernet.test_store_checks import plant

    space = tmp_path / "wide.yaml"
    space.write_text(f"name: wide\nbase: {SPACES.folder() / 'fadnet-t.yaml'}\nparams:\n"
                     "  encoder_ratio: {choices: [1, 2, 3, 4]}\n  decoder_ratio: {choices: [1, 2, 3, 4]}\n")
    folder = plant(tmp_path / "supernets")  # pairs (1, 1), (2, 1), (1, 2): widths up to E=2, D=2
    scored = []

    def score(self, spec, precision="fp32"):
        assert self.covers(spec), (spec.encoder_ratio, spec.decoder_ratio)
        scored.append((spec.encoder_ratio, spec.decoder_ratio))
        return 5.0 - spec.encoder_ratio - spec.decoder_ratio / 10

    monkeypatch.setattr(SupernetAccuracy, "score", score)
    monkeypatch.setattr(SupernetAccuracy, "constant_epe", lambda self: 10.0)
    monkeypatch.setattr(SupernetAccuracy, "weights", lambda self, spec: build_model(spec).state_dict())
    storage = f"sqlite:///{tmp_path / 's.db'}"
    args = ["--budget-ms", "1e5", "--device", "agx", "--space", str(space), "--storage", storage, "-o", str(tmp_path / "out"),
            "--no-progress", "--study-name", "s", "--accuracy", f"supernet:{folder}", "--supernet-max-ratios", "2,2",
            "--sampler", "random", "--trials", "12", "--seed", "3"]
    assert fadnet_nas.cli.run(search_main, args) == 0
    trials = optuna.load_study(study_name="s", storage=storage).trials
    drawn = {(t.params["encoder_ratio"], t.params["decoder_ratio"]) for t in trials}
    # (a random draw over the whole space would have left E, D <= 2 at its 4th trial or so)
    assert drawn <= {(1, 1), (1, 2), (2, 1), (2, 2)} and len(trials) == 12
    assert set(scored) == drawn  # every budget is met: none is pruned, each pair is scored once, then cached
