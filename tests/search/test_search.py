"""The search CLI end to end on tiny spaces: study, cache, constraints, export, dashboard, workers."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
import uuid
from pathlib import Path
from wsgiref.simple_server import WSGIRequestHandler, make_server

import optuna
import pytest

import fadnet_nas
import fadnet_nas.cli
from fadnet_nas.cost.profiles import device_profile
from fadnet_nas.export.__main__ import main as export_main
from fadnet_nas.search.__main__ import main as search_main
from fadnet_nas.spec.space import SPACES

from ..helpers import ROOT, postgres_url_or_skip

# E=2,D=1 ~43.5 ms, E=1,D=1 ~39.3 ms, E=2,D=2 ~47.7 ms predicted on agx at 576x960
BUDGET_MS = 46


def _space(tmp_path: Path, encoder=(1, 2), decoder=(1, 2)) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(f"name: tiny\nbase: {SPACES.folder() / 'fadnet++.yaml'}\nparams:\n"
                    f"  encoder_ratio: {{choices: {list(encoder)}}}\n  decoder_ratio: {{choices: {list(decoder)}}}\n")
    return path


def _search(tmp_path: Path, *extra: str, budget=BUDGET_MS, space: Path | None = None) -> tuple[int, str]:
    args = ["--quick", "--budget-ms", str(budget), "--device", "agx", "--space", str(space or _space(tmp_path)),
            "--storage", f"sqlite:///{tmp_path / 'fadnet.db'}", "--out", str(tmp_path / "studies"), "--no-progress",
            "--study-name", "s", *extra]
    return fadnet_nas.cli.run(search_main, args), ""


def _study(tmp_path: Path) -> optuna.Study:
    return optuna.load_study(study_name="s", storage=f"sqlite:///{tmp_path / 'fadnet.db'}")


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("quick")
    code, _ = _search(tmp_path, "--sampler", "grid", "--trials", "4")
    return tmp_path, code


def test_quick_search_writes_study_best_variants_and_plot(quick_study):
    tmp_path, code = quick_study
    assert code == 0
    out = tmp_path / "studies" / "s"  # the study's own folder
    best = fadnet_nas.load_spec(out / "best.yaml")
    assert "trial #" in (out / "best.yaml").read_text().splitlines()[0]
    assert (out / "pareto.png").stat().st_size > 1000
    assert (out.parent / "best.yaml").read_bytes() == (out / "best.yaml").read_bytes()  # the latest study's, beside it
    variants = sorted(out.glob("agx-46ms-*.yaml"))
    assert variants and all(fadnet_nas.load_spec(v) for v in variants)
    study = _study(tmp_path)
    assert study.metric_names == ["EPE", "latency_ms"]
    for trial in study.trials:
        for key in ("latency_ms", "latency_source", "device", "resolution", "gflops", "params_m", "content_hash", "spec"):
            assert key in trial.user_attrs, key
    # the best spec's predicted AGX latency is within the budget
    assert device_profile("agx").predict_ms(best, 576, 960) <= BUDGET_MS
    # an over-budget trained trial is infeasible for Optuna and carries the dashboard's attribute
    over = [t for t in study.trials if t.user_attrs["latency_ms"] > BUDGET_MS]
    assert over and all(t.system_attrs["constraints"][0] > 0 for t in over)
    assert all(t.user_attrs["latency_ms"] <= BUDGET_MS for t in study.best_trials)


def test_quick_run_on_the_default_space_starts_with_the_published_ladder(tmp_path):
    args = ["--quick", "--budget-ms", "66", "--device", "agx", "--storage", f"sqlite:///{tmp_path / 'fadnet.db'}",
            "--out", str(tmp_path / "studies"), "--no-progress", "--study-name", "s", "--accuracy", "proxy"]
    assert fadnet_nas.cli.run(search_main, args) == 0
    trials = _study(tmp_path).trials
    # the default space's base has the normalised correlation: its ladder is the published widths' twins
    assert [t.user_attrs.get("published") for t in trials] == ["fadnet-t-ncc", "fadnet-s-ncc", "fadnet-m-ncc", "fadnet++-ncc"]
    assert [(t.params["encoder_ratio"], t.params["decoder_ratio"]) for t in trials] == [(2, 1), (4, 4), (8, 8), (16, 16)]
    best = fadnet_nas.load_spec(tmp_path / "studies" / "best.yaml")
    assert (best.encoder_ratio, best.decoder_ratio) == (2, 1)  # the only published variant within 66 ms on agx
    # resuming the study does not queue them again
    assert fadnet_nas.cli.run(search_main, [*args, "--trials", "5"]) == 0
    assert sum("published" in t.user_attrs for t in _study(tmp_path).trials) == 4


def test_reexport_with_tiers(quick_study, tmp_path):
    study_dir, _ = quick_study
    code = fadnet_nas.cli.run(export_main, ["--storage", f"sqlite:///{study_dir / 'fadnet.db'}", "--study-name", "s",
                                            "--out", str(tmp_path), "--tiers", "40,45", "--names", "tier"])
    assert code == 0
    assert fadnet_nas.load_spec(tmp_path / "s" / "tier-40ms.yaml").encoder_ratio == 1
    assert (tmp_path / "best.yaml").is_file()


def test_same_spec_is_trained_once(tmp_path):
    space = _space(tmp_path, encoder=(1,), decoder=(1,))
    code, _ = _search(tmp_path, "--trials", "3", "--sampler", "random", space=space)
    assert code == 0
    trials = _study(tmp_path).trials
    assert len(trials) == 3
    assert sum(bool(t.user_attrs.get("trained")) for t in trials) == 1
    assert [t.user_attrs["status"] for t in trials[1:]] == ["cached", "cached"]
    assert len({tuple(t.values) for t in trials}) == 1


def test_impossible_budget_reports_fastest_and_writes_no_best(tmp_path, capsys):
    code, _ = _search(tmp_path, "--trials", "4", "--sampler", "grid", budget=5)
    assert code == 1
    err = capsys.readouterr().err  # an error: one line on stderr
    line = next(line for line in err.splitlines() if line.startswith("error: "))
    assert "no candidate meets the 5.0 ms budget" in line and "39.3 ms" in line and "no best.yaml written" in line
    assert not (tmp_path / "studies" / "best.yaml").exists()
    assert all(t.state == optuna.trial.TrialState.PRUNED for t in _study(tmp_path).trials)


def _cpu_search(tmp_path: Path, budget: float, space: Path) -> int:
    args = ["--quick", "--budget-ms", str(budget), "--device", "cpu", "--height", "64", "--width", "128",
            "--space", str(space), "--storage", f"sqlite:///{tmp_path / 'fadnet.db'}", "--out", str(tmp_path / "out"),
            "--no-progress", "--study-name", "s", "--sampler", "grid", "--trials", "2"]
    return fadnet_nas.cli.run(search_main, args)


def test_measured_device_prunes_on_the_flop_bound_without_measuring(tmp_path, capsys):
    code = _cpu_search(tmp_path, 0.001, _space(tmp_path, encoder=(1, 2), decoder=(1,)))
    assert code == 1
    trials = _study(tmp_path).trials
    assert all(t.state == optuna.trial.TrialState.PRUNED for t in trials)
    assert all(t.user_attrs["latency_source"] == "flop-bound" and "latency_p10_ms" not in t.user_attrs for t in trials)
    assert all(t.user_attrs["latency_ms"] == t.user_attrs["latency_bound_ms"] > 0.001 for t in trials)
    assert all(t.system_attrs["constraints"][0] > 0 for t in trials)
    assert "needs at least" in capsys.readouterr().out


def test_measured_latency_is_never_below_the_flop_bound(tmp_path):
    code = _cpu_search(tmp_path, 1e5, _space(tmp_path, encoder=(1, 3), decoder=(2,)))
    assert code == 0
    trials = _study(tmp_path).trials
    assert len(trials) == 2
    for t in trials:
        assert t.user_attrs["latency_source"] == "measured" and t.user_attrs["trained"]
        assert t.user_attrs["latency_ms"] >= t.user_attrs["latency_bound_ms"] > 0


def test_proxy_check_counts_candidates_that_beat_a_constant_guess():
    from fadnet_nas.search.export import proxy_check

    study = optuna.create_study(directions=["minimize", "minimize"])
    assert proxy_check(study) is None  # a study without the baseline says nothing
    study.set_user_attr("proxy_constant_epe", 5.0)
    for epe in (4.0, 6.0, 7.0):
        study.add_trial(optuna.trial.create_trial(values=[epe, 40.0], user_attrs={"trained": True}))
    study.add_trial(optuna.trial.create_trial(values=[3.0, 40.0], user_attrs={"status": "cached"}))  # not trained
    line = proxy_check(study)
    assert "scores EPE 5.000; 1 of 3 trained candidates beat it" in line and "warning" in line
    study.add_trial(optuna.trial.create_trial(values=[4.5, 41.0], user_attrs={"trained": True}))
    assert "2 of 4" in proxy_check(study) and "warning" not in proxy_check(study)


def test_constant_guess_is_the_validation_median():
    from fadnet_nas.search.proxy import ProxyConfig, constant_epe

    config = ProxyConfig(val_samples=3)
    base = constant_epe(config)
    assert 0 < base < 64
    assert constant_epe(ProxyConfig(val_samples=3, crop=(128, 256))) > base  # disparities scale with width


def test_bad_proxy_data_is_one_line_exit_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "fadnet_nas.search", "--budget-ms", "66", "--proxy-data",
                           f"kitti2015:{tmp_path / 'missing'}", "--storage", f"sqlite:///{tmp_path / 'x.db'}"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--proxy-data" in lines[0] and "missing" in lines[0]
    assert not (tmp_path / "x.db").exists()


@pytest.mark.parametrize(("flag", "value", "message"), [("--supernet-grad-clip", "0", "--supernet-grad-clip: must be greater than 0"),
                                                      ("--supernet-score-samples", "0", "--supernet-score-samples: must be at least 1"),
                                                      ("--supernet-seed", "-1", "--supernet-seed: must be at least 0")])
def test_a_bad_supernet_setting_is_one_line_exit_2(tmp_path, flag, value, message):
    proc = subprocess.run([sys.executable, "-m", "fadnet_nas.search", "--budget-ms", "66", flag, value,
                           "--storage", f"sqlite:///{tmp_path / 'x.db'}"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "x.db").exists()


def test_a_missing_supernet_schedule_is_one_line_exit_2_and_starts_no_study(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "fadnet_nas.search", "--budget-ms", "66", "--quick", "--supernet-schedule",
                           str(tmp_path / "none.yaml"), "--storage", f"sqlite:///{tmp_path / 'x.db'}", "--out",
                           str(tmp_path / "studies")], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "none.yaml" in lines[0] and "schedule" in lines[0]
    assert not (tmp_path / "x.db").exists()


def test_the_search_trains_its_supernet_on_the_schedule_and_seed_it_is_given(tmp_path, capsys):
    from fadnet_nas.training import load_schedule

    schedule = load_schedule("synthetic-supernet").to_dict()
    for rnd in schedule["rounds"]:
        rnd["lr"] = 1e-3
    path = tmp_path / "slow.yaml"
    path.write_text(json.dumps(schedule))  # JSON is YAML
    args = ["--quick", "--device", "agx", "--budget-ms", str(BUDGET_MS), "--storage", f"sqlite:///{tmp_path / 'fadnet.db'}",
            "--out", str(tmp_path / "studies"), "--no-progress", "--space", str(_space(tmp_path)),
            "--supernet-schedule", str(path), "--supernet-seed", "3"]
    assert fadnet_nas.cli.run(search_main, args) == 0
    manifests = [json.loads(p.read_text()) for p in (tmp_path / "studies" / "supernets").glob("*/supernet.json")]
    assert len(manifests) == 1
    settings = manifests[0]["settings"]
    assert settings["seed"] == 3
    from fadnet_nas.supernet.store import native_bf16_cpu

    assert settings.get("amp") == (True if native_bf16_cpu() else None)  # --supernet-amp auto, resolved for this CPU
    assert {r["lr"] for r in settings["schedule_content"]["rounds"]} == {1e-3}
    assert "training supernet" in capsys.readouterr().out


def test_resume_requeues_a_trial_interrupted_by_ctrl_c(tmp_path):
    from fadnet_nas.search.study import requeue_interrupted

    study = optuna.create_study(directions=["minimize", "minimize"])
    dist = {"encoder_ratio": optuna.distributions.IntDistribution(1, 4),
            "decoder_ratio": optuna.distributions.IntDistribution(1, 4)}
    add = lambda state, e, d, **kw: study.add_trial(optuna.trial.create_trial(  # noqa: E731
        state=state, params={"encoder_ratio": e, "decoder_ratio": d}, distributions=dist, **kw))
    add(optuna.trial.TrialState.FAIL, 1, 2)  # Ctrl-C: nothing else ran (1, 2)
    add(optuna.trial.TrialState.FAIL, 3, 3)  # failed, but ran again later
    add(optuna.trial.TrialState.COMPLETE, 3, 3, values=[5.0, 50.0])
    assert requeue_interrupted(study) == [0]
    waiting = study.get_trials(states=(optuna.trial.TrialState.WAITING,))
    assert [w.system_attrs["fixed_params"] for w in waiting] == [{"encoder_ratio": 1, "decoder_ratio": 2}]
    assert requeue_interrupted(study) == []  # a second resume does not queue it twice


def test_bad_space_file_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nbase: fadnet++.yaml\nparams:\n  encoder_ratios: {low: 1, high: 4}\n")
    proc = subprocess.run([sys.executable, "-m", "fadnet_nas.search", "--budget-ms", "66", "--space", str(bad),
                           "--storage", f"sqlite:///{tmp_path / 'x.db'}"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "encoder_ratios" in lines[0]


class _Quiet(WSGIRequestHandler):
    def log_message(self, *args):
        pass


def test_dashboard_json_api_shows_names_and_infeasible_trials(quick_study):
    optuna_dashboard = pytest.importorskip("optuna_dashboard")
    tmp_path, _ = quick_study
    app = optuna_dashboard.wsgi(f"sqlite:///{tmp_path / 'fadnet.db'}")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = make_server("127.0.0.1", port, app, handler_class=_Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        def get(path: str):
            with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=30) as r:
                return json.loads(r.read())
        studies = get("/api/studies")["study_summaries"]
        study_id = next(s["study_id"] for s in studies if s["study_name"] == "s")
        detail = get(f"/api/studies/{study_id}")
    finally:
        server.shutdown()
        server.server_close()
    assert detail["objective_names"] == ["EPE", "latency_ms"]  # axis names
    trials = detail["trials"]
    over = [t for t in trials if any(a["key"] == "latency_ms" and float(a["value"]) > BUDGET_MS for a in t["user_attrs"])
            and t["state"] == "Complete"]
    assert over, "the quick study should hold a trained over-budget trial"
    assert all(t["constraints"] and t["constraints"][0] > 0 for t in over)
    feasible = [t for t in trials if t["state"] == "Complete" and t["constraints"][0] <= 0]
    assert feasible
    # which accuracy estimate scored each trial (the default: the supernet)
    sources = [{a["key"]: a["value"] for a in t["user_attrs"]}.get("accuracy_source") for t in trials if t["state"] == "Complete"]
    assert sources and set(sources) == {"supernet"}
    # the study shows the exported names (a re-export in another test may have renamed them)
    shown = {a["key"]: json.loads(a["value"]) for a in detail["user_attrs"] if a["key"].startswith("exported_")}
    assert shown["exported_variants"] and shown["exported_variants"] == _study(tmp_path).user_attrs["exported_variants"]


# ---- several workers on one PostgreSQL study --------------------------------------------------

POSTGRES_URL = os.environ.get("FADNET_TEST_POSTGRES", "postgresql+psycopg2://postgres@127.0.0.1:5432/test")


def _postgres_or_skip() -> None:
    postgres_url_or_skip(POSTGRES_URL)


def test_a_killed_worker_loses_nothing_and_no_spec_is_trained_twice(tmp_path):
    import optuna

    _postgres_or_skip()
    name = f"worker-kill-{uuid.uuid4().hex[:8]}"
    args = ["fadnet_nas.search", "--budget-ms", "150", "--device", "agx", "--quick", "--trials", "8",
            "--sampler", "random", "--storage", POSTGRES_URL, "--study-name", name, "--accuracy", "proxy",
            "--heartbeat-interval", "1", "--grace-period", "3", "--no-progress"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    workers = [subprocess.Popen([sys.executable, "-m", *args, "--seed", str(seed), "--out", str(tmp_path / f"w{seed}")],
                                cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
               for seed in (1, 2)]
    victim = workers[0]
    try:
        study = None
        deadline = time.time() + 240
        killed_trial = None
        while killed_trial is None and time.time() < deadline and victim.poll() is None:
            try:
                study = study or optuna.load_study(study_name=name, storage=POSTGRES_URL)
            except KeyError:  # not created yet
                time.sleep(0.2)
                continue
            for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
                if t.user_attrs.get("worker", "").endswith(f":{victim.pid}") and t.user_attrs.get("status") is None:
                    os.kill(victim.pid, signal.SIGKILL)
                    killed_trial = t.number
                    break
            time.sleep(0.05)
        if killed_trial is None:
            pytest.skip("the first worker finished its trials before one could be caught running")
        victim.wait(timeout=30)
        survivor_output, _ = workers[1].communicate(timeout=300)
        assert workers[1].returncode == 0, survivor_output[-3000:]

        trials = optuna.load_study(study_name=name, storage=POSTGRES_URL).get_trials(deepcopy=False)
        by_number = {t.number: t for t in trials}
        killed = by_number[killed_trial]
        assert killed.state == optuna.trial.TrialState.FAIL  # failed through its stale heartbeat
        finished = [t for t in trials if t.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)]
        assert len(finished) >= 8
        retried = [t for t in finished if t.params == killed.params and t.number > killed_trial]
        assert retried, f"the killed trial's parameters {killed.params} were not run again"
        trained: dict[str, int] = {}
        for t in trials:
            if t.user_attrs.get("trained"):
                trained[t.user_attrs["content_hash"]] = trained.get(t.user_attrs["content_hash"], 0) + 1
        assert trained and max(trained.values()) == 1, trained
    finally:
        for worker in workers:
            if worker.poll() is None:
                worker.kill()
        try:
            optuna.delete_study(study_name=name, storage=POSTGRES_URL)
        except KeyError:
            pass


def test_the_default_search_scores_by_a_supernet_it_trains_once_and_reuses_for_another_budget(tmp_path, capsys):
    args = ["--quick", "--device", "agx", "--storage", f"sqlite:///{tmp_path / 'fadnet.db'}", "--out", str(tmp_path / "studies"),
            "--no-progress", "--space", str(_space(tmp_path))]
    assert fadnet_nas.cli.run(search_main, [*args, "--budget-ms", str(BUDGET_MS)]) == 0
    out = capsys.readouterr().out
    assert "accuracy: training supernet" in out
    folders = sorted((tmp_path / "studies" / "supernets").glob("*/supernet.json"))
    assert len(folders) == 1
    supernet_hash = folders[0].parent.name
    study = optuna.load_study(study_name=f"tiny-agx-{BUDGET_MS}ms-576x960-sn{supernet_hash[:8]}-quick",
                              storage=f"sqlite:///{tmp_path / 'fadnet.db'}")
    scored = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert scored and all(t.user_attrs["accuracy_source"] == "supernet" and t.user_attrs["supernet_hash"] == supernet_hash
                          for t in scored)
    # the pairs that could meet the budget were all scored, fastest first; (2, 2) at 47.7 ms could not
    pairs = [(t.params["encoder_ratio"], t.params["decoder_ratio"]) for t in study.trials]
    assert pairs[0] == (1, 1) and sorted(pairs) == [(1, 1), (1, 2), (2, 1)]
    # exported variants carry the weights they inherit, and those reproduce the supernet's score
    manifest = json.loads((tmp_path / "studies" / "variants.json").read_text())
    entry = manifest["variants"][0]
    spec = fadnet_nas.load_spec(tmp_path / "studies" / entry["spec"])
    model = fadnet_nas.build_model(spec)
    fadnet_nas.load_checkpoint(model, tmp_path / "studies" / entry["weights"])
    # a tighter budget needs only narrower subnets: the same supernet is reused, nothing is trained; scored over
    # more validation pairs than its own, the trials say so in their cache key
    assert fadnet_nas.cli.run(search_main, [*args, "--budget-ms", "40", "--supernet-score-samples", "3"]) == 0
    out = capsys.readouterr().out
    assert f"reusing supernet {supernet_hash}" in out and "training supernet" not in out
    assert f"scored by the supernet {supernet_hash} on 3 validation pairs" in out
    tight = optuna.load_study(study_name=f"tiny-agx-40ms-576x960-sn{supernet_hash[:8]}-quick",
                              storage=f"sqlite:///{tmp_path / 'fadnet.db'}")
    assert {t.user_attrs["accuracy_key"] for t in tight.trials} == {f"supernet:{supernet_hash}:val3"}
    assert len(list((tmp_path / "studies" / "supernets").glob("*/supernet.json"))) == 1
    # a re-export slices the weights out of the study's supernet again
    code = fadnet_nas.cli.run(export_main, ["--storage", f"sqlite:///{tmp_path / 'fadnet.db'}", "--study-name",
                                            study.study_name, "--out", str(tmp_path / "again")])
    assert code == 0 and (tmp_path / "again" / "best.pth").is_file()


def test_search_measures_candidates_with_the_onnxruntime_backend(tmp_path):
    args = ["--quick", "--budget-ms", "1e5", "--device", "cpu", "--backend", "onnxruntime", "--height", "64", "--width", "128",
            "--space", str(_space(tmp_path, encoder=(1, 2), decoder=(1,))), "--storage", f"sqlite:///{tmp_path / 'fadnet.db'}",
            "--out", str(tmp_path / "out"), "--no-progress", "--study-name", "s", "--sampler", "grid", "--trials", "2",
            "--accuracy", "proxy"]
    assert fadnet_nas.cli.run(search_main, args) == 0
    trials = _study(tmp_path).trials
    assert len(trials) == 2
    for t in trials:
        assert t.user_attrs["backend"] == "onnxruntime" and t.user_attrs["precision"] == "fp32"
        assert t.user_attrs["latency_source"] == "measured" and t.user_attrs["latency_ms"] > 0


def test_a_space_may_search_precision(tmp_path):
    space = _space(tmp_path, encoder=(1,), decoder=(1, 2))
    space.write_text(space.read_text() + "  precision: {choices: [fp32, bf16]}\n")
    args = ["--quick", "--budget-ms", "1e5", "--device", "cpu", "--height", "64", "--width", "128", "--space", str(space),
            "--storage", f"sqlite:///{tmp_path / 'fadnet.db'}", "--out", str(tmp_path / "out"), "--no-progress",
            "--study-name", "s", "--trials", "4"]
    assert fadnet_nas.cli.run(search_main, args) == 0
    trials = [t for t in _study(tmp_path).trials if t.state == optuna.trial.TrialState.COMPLETE]
    runs = {(t.params["decoder_ratio"], t.params["precision"]) for t in trials}
    assert runs == {(1, "fp32"), (1, "bf16"), (2, "fp32"), (2, "bf16")}  # every pair in each precision, scored
    assert all(t.user_attrs["precision"] == t.params["precision"] and t.user_attrs["accuracy_source"] == "supernet"
               for t in trials)
    # bf16 runs the same weights at another precision: a different (not identical) score of the same subnet
    epe = {(t.params["decoder_ratio"], t.params["precision"]): t.values[0] for t in trials}
    assert epe[(1, "fp32")] != epe[(1, "bf16")]
    manifest = json.loads((tmp_path / "out" / "variants.json").read_text())
    assert all(v["precision"] in ("fp32", "bf16") and v["backend"] == "eager" for v in manifest["variants"])


def test_a_precision_space_refuses_a_profile_of_another_precision(tmp_path, capsys):
    space = _space(tmp_path)
    space.write_text(space.read_text() + "  precision: {choices: [fp32, bf16]}\n")
    code, _ = _search(tmp_path, space=space)
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and "eager/bf16" in err[0]
