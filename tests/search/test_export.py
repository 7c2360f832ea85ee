"""Exporting a study built here: the plot's labels, the trials' names, the weights, the manifest."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import optuna
import pytest
import torch

import fadnet_nas
from fadnet_nas.errors import NoFeasibleCandidate
from fadnet_nas.search import export_study
from fadnet_nas.search import plot as plot_module
from fadnet_nas.search.export import ExportedSpec, name_trials
from fadnet_nas.search.objective import CONSTRAINT_KEY
from fadnet_nas.search.plot import pareto_axes

matplotlib.use("Agg")

BUDGET_MS = 46.0
# (E, D, EPE, latency ms): a front of three feasible points, one dominated, one over the budget
POINTS = [(1, 1, 5.0, 39.3), (2, 1, 4.0, 43.5), (3, 3, 6.0, 44.0), (1, 2, 3.5, 45.0), (2, 2, 3.0, 47.7)]


def _study(storage: optuna.storages.BaseStorage | str | None = None, **study_attrs) -> optuna.Study:
    study = optuna.create_study(storage=storage, study_name="s", directions=["minimize", "minimize"])
    study.set_user_attr("settings", {"budget_ms": BUDGET_MS, "device": "agx", "proxy": {"steps": 1}})
    for key, value in study_attrs.items():
        study.set_user_attr(key, value)
    base = fadnet_nas.variant("fadnet-t")
    for e, d, epe, latency in POINTS:
        spec = base.replace(name=f"cand-{e}-{d}", encoder_ratio=e, decoder_ratio=d)
        study.add_trial(optuna.trial.create_trial(
            values=[epe, latency], constraints={CONSTRAINT_KEY: latency - BUDGET_MS},
            user_attrs={"spec": spec.to_dict(), "content_hash": f"h{e}{d}", "latency_ms": latency,
                        "latency_source": "predicted", "device": "agx", "resolution": "576x960",
                        "gmacs": 1.0, "params_m": 0.5}))
    return study


def _legend(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


# ---- pareto.png ---------------------------------------------------------------------------------

def test_plot_draws_the_budget_the_constant_guess_and_the_variant_names():
    study = _study(accuracy_floor_epe=4.5, proxy_constant_epe=9.0)
    trials = study.trials
    ax = pareto_axes(study, [("agx-46ms-t", trials[0]), ("agx-46ms-++", trials[3]), ("agx-46ms-45ms", trials[3])])
    try:
        assert sorted(t.get_text() for t in ax.texts) == ["agx-46ms-++, agx-46ms-45ms", "agx-46ms-t"]
        labels = _legend(ax)
        assert "budget 46 ms" in labels and "constant guess" in labels
        assert any("Infeasible" in label for label in labels)  # Optuna's own marking stays
        lines = {line.get_label(): line for line in ax.get_lines()}
        assert ax.get_xlabel() == "EPE" and ax.get_ylabel() == "latency_ms"  # so the budget is horizontal
        assert list(lines["budget 46 ms"].get_ydata()) == [BUDGET_MS] * 2
        assert list(lines["constant guess"].get_xdata()) == [4.5] * 2  # accuracy_floor_epe wins
        label = next(t for t in ax.texts if t.get_text() == "agx-46ms-t")
        assert tuple(label.xy) == (5.0, 39.3)  # beside its point: (EPE, latency)
    finally:
        plt.close(ax.figure)


def test_plot_leaves_out_the_lines_the_study_has_no_number_for():
    study = _study(proxy_constant_epe=9.0)
    ax = pareto_axes(study)
    try:
        assert [line.get_xdata()[0] for line in ax.get_lines() if line.get_label() == "constant guess"] == [9.0]
    finally:
        plt.close(ax.figure)
    study = _study()
    study.set_user_attr("settings", {})
    ax = pareto_axes(study)
    try:
        labels = _legend(ax)
        assert not any("budget" in label or "constant" in label for label in labels) and not ax.texts
    finally:
        plt.close(ax.figure)


def test_export_plots_the_exported_names(tmp_path, monkeypatch):
    drawn = []

    def spy(study, variants=()):
        ax = pareto_axes(study, variants)
        drawn.append(sorted(t.get_text() for t in ax.texts))
        return ax

    monkeypatch.setattr(plot_module, "pareto_axes", spy)
    result = export_study(_study(proxy_constant_epe=9.0), tmp_path, "agx-46ms")
    assert drawn == [["agx-46ms-++", "agx-46ms-m", "agx-46ms-t"]]
    assert result.plot == tmp_path / "s" / "pareto.png" and result.plot.stat().st_size > 1000


# ---- the names in the study --------------------------------------------------------------------------

def test_the_study_records_the_exported_names_and_a_reexport_replaces_them(tmp_path):
    url = f"sqlite:///{tmp_path / 's.db'}"
    _study(optuna.storages.RDBStorage(url))
    study = optuna.load_study(study_name="s", storage=url)  # as the commands open it: Optuna caches the trials
    before = [dict(t.user_attrs) for t in study.trials]
    export_study(study, tmp_path / "out", "agx-46ms", plot=False)
    for reader in (study, optuna.load_study(study_name="s", storage=url)):
        assert reader.user_attrs["exported_variants"] == {"agx-46ms-t": 0, "agx-46ms-m": 1, "agx-46ms-++": 3}
        assert reader.user_attrs["exported_variant_files"]["agx-46ms-t"] == str((tmp_path / "out" / "s" / "agx-46ms-t.yaml").resolve())
        assert [t.user_attrs for t in reader.trials] == before  # finished trials are never changed

    # tier 40 picks trial 0, tier 46 trial 3: trial 1 is no longer exported
    export_study(study, tmp_path / "out", "x", tiers=[40, 46], plot=False)
    for reader in (study, optuna.load_study(study_name="s", storage=url)):
        assert reader.user_attrs["exported_variants"] == {"x-40ms": 0, "x-46ms": 3}
        assert set(reader.user_attrs["exported_variant_files"]) == {"x-40ms", "x-46ms"}


def test_a_trial_exported_twice_is_named_twice(tmp_path):
    study = _study()
    result = export_study(study, tmp_path, "x", tiers=[45, 46], plot=False)
    assert [(v.name, v.trial.number) for v in result.variants] == [("x-45ms", 3), ("x-46ms", 3)]
    assert study.user_attrs["exported_variants"] == {"x-45ms": 3, "x-46ms": 3}


def test_the_names_are_written_on_any_storage_optuna_has(tmp_path):
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(tmp_path / "j.log")))
    study = _study(storage)
    export_study(study, tmp_path, "x", plot=False)
    assert study.user_attrs["exported_variants"] == {"x-t": 0, "x-m": 1, "x-++": 3}
    assert not any("variant" in t.user_attrs for t in study.trials)


def test_name_trials_with_no_variants_clears_every_name():
    study = _study()
    name_trials(study, [ExportedSpec("x-t", Path("x-t.yaml"), study.trials[0])])
    assert study.user_attrs["exported_variants"] == {"x-t": 0}
    name_trials(study, [])
    assert study.user_attrs["exported_variants"] == {} and study.user_attrs["exported_variant_files"] == {}



# ---- weights beside the specs ---------------------------------------------------------------------

def test_weights_are_written_beside_each_spec_and_load_into_its_model(tmp_path):
    asked = []

    def weights(spec: fadnet_nas.Spec) -> dict[str, torch.Tensor]:
        asked.append(spec.name)
        torch.manual_seed(len(asked))
        return fadnet_nas.build_model(spec).state_dict()

    result = export_study(_study(), tmp_path, "agx-46ms", plot=False, weights=weights, weights_source="supernet abc123")
    assert asked == ["agx-46ms-best", "agx-46ms-t", "agx-46ms-m", "agx-46ms-++"]
    folder = tmp_path / "s"
    assert result.best.weights == folder / "best.pth"
    assert [v.weights.name for v in result.variants] == ["agx-46ms-t.pth", "agx-46ms-m.pth", "agx-46ms-++.pth"]
    for entry in [result.best, *result.variants]:
        spec = fadnet_nas.load_spec(entry.path)
        payload = torch.load(entry.weights, weights_only=True)
        assert set(payload) == {"state_dict", "spec", "source"}
        assert payload["source"] == "supernet abc123" and payload["spec"] == spec.to_dict()
        fadnet_nas.load_checkpoint(fadnet_nas.build_model(spec), entry.weights)  # raises on any mismatch
    text = "\n".join(result.lines())
    assert f"wrote {folder / 'best.pth'}" in text and f"wrote {folder / 'agx-46ms-t.pth'}" in text
    data = result.to_dict()
    assert data["best_weights"] == str(folder / "best.pth")
    assert [v["weights"] for v in data["variants"]] == [str(v.weights) for v in result.variants]


def test_no_weights_means_no_pth_files(tmp_path):
    result = export_study(_study(), tmp_path, "x", plot=False)
    assert not list(tmp_path.rglob("*.pth")) and result.best.weights is None
    assert result.to_dict()["best_weights"] is None and all(v["weights"] is None for v in result.to_dict()["variants"])


# ---- variants.json ----------------------------------------------------------------------------------

def test_the_manifest_lists_best_and_variants_relative_to_its_folder(tmp_path):
    out = tmp_path / "exports"
    result = export_study(_study(), out, "agx-46ms", weights=lambda spec: {"w": torch.zeros(1)}, weights_source="t")
    assert result.manifest == out / "s" / "variants.json"
    manifest = json.loads(result.manifest.read_text())
    assert manifest == {
        "study": "s", "storage_hint": None,
        "best": {"name": "agx-46ms-best", "spec": "best.yaml", "weights": "best.pth", "trial": 3, "epe": 3.5,
                 "latency_ms": 45.0, "backend": "eager", "precision": "fp32"},
        "variants": [
            {"name": f"agx-46ms-{s}", "spec": f"agx-46ms-{s}.yaml", "weights": f"agx-46ms-{s}.pth", "trial": n,
             "epe": epe, "latency_ms": ms, "backend": "eager", "precision": "fp32", "encoder_ratio": e, "decoder_ratio": d}
            for s, n, epe, ms, e, d in [("t", 0, 5.0, 39.3, 1, 1), ("m", 1, 4.0, 43.5, 2, 1), ("++", 3, 3.5, 45.0, 1, 2)]],
    }
    for entry in [manifest["best"], *manifest["variants"]]:  # every file it names is there, beside it
        assert (out / "s" / entry["spec"]).is_file() and (out / "s" / entry["weights"]).is_file()
    assert f"wrote {result.manifest}" in result.lines() and result.to_dict()["manifest"] == str(result.manifest)


def test_the_manifest_says_null_without_weights(tmp_path):
    export_study(_study(), tmp_path, "x", plot=False)
    manifest = json.loads((tmp_path / "s" / "variants.json").read_text())
    assert manifest["best"]["weights"] is None and all(v["weights"] is None for v in manifest["variants"])


def test_nothing_feasible_writes_no_manifest(tmp_path):
    study = optuna.create_study(directions=["minimize", "minimize"])
    with pytest.raises(NoFeasibleCandidate):
        export_study(study, tmp_path, "x")
    assert not list(tmp_path.rglob("variants.json")) and not list(tmp_path.iterdir())


# ---- studies sharing one out folder ---------------------------------------------------------------

def _named(name: str, budget_ms: float) -> optuna.Study:
    study = _study()
    study.study_name = name  # (an in-memory study's name; a stored one has it from create_study)
    study.set_user_attr("settings", {"budget_ms": budget_ms, "device": "agx", "proxy": {"steps": 1}})
    return study


def test_two_studies_in_one_out_folder_keep_their_own_files_and_the_latest_is_copied_beside_them(tmp_path):
    from fadnet_nas.training.front import load_front

    first = export_study(_named("tiny-agx-46ms", 46), tmp_path, "agx-46ms", weights=lambda spec: {"w": torch.zeros(1)})
    kept = {path: path.read_bytes() for path in (tmp_path / "tiny-agx-46ms").iterdir()}
    second = export_study(_named("tiny-agx-44ms", 44), tmp_path, "agx-44ms", tiers=[40],
                          weights=lambda spec: {"w": torch.ones(1)})
    assert first.folder == tmp_path / "tiny-agx-46ms" and second.folder == tmp_path / "tiny-agx-44ms"
    assert {path: path.read_bytes() for path in first.folder.iterdir()} == kept  # untouched by the second export
    assert {"best.yaml", "best.pth", "variants.json", "pareto.png"} <= {p.name for p in second.folder.iterdir()}
    # beside the folders: the latest export's best.yaml, best.pth and variants.json, nothing else of theirs
    assert second.latest == [tmp_path / "best.yaml", tmp_path / "best.pth", tmp_path / "variants.json"]
    assert (tmp_path / "best.yaml").read_bytes() == (second.folder / "best.yaml").read_bytes()
    assert torch.load(tmp_path / "best.pth", weights_only=True)["state_dict"]["w"].item() == 1.0
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == [
        "best.pth", "best.yaml", "tiny-agx-44ms", "tiny-agx-46ms", "variants.json"]
    manifest = json.loads((tmp_path / "variants.json").read_text())
    assert manifest["study"] == "tiny-agx-44ms" and manifest["folder"] == "tiny-agx-44ms"
    assert manifest["best"]["spec"] == "tiny-agx-44ms/best.yaml" and manifest["variants"][0]["spec"] == "tiny-agx-44ms/agx-44ms-40ms.yaml"
    # train --front <out> trains the latest study's front, train --front <out>/<study> the one chosen
    latest, chosen = load_front(tmp_path), load_front(first.folder)
    assert latest.study == "tiny-agx-44ms" and all(v.spec_path.parent == second.folder for v in latest.variants)
    assert chosen.study == "tiny-agx-46ms" and [v.name for v in chosen.variants] == ["agx-46ms-t", "agx-46ms-m", "agx-46ms-++"]
    assert f"wrote {tmp_path / 'best.yaml'}, {tmp_path / 'best.pth'}, {tmp_path / 'variants.json'}" in "\n".join(second.lines())


def test_an_export_without_weights_removes_the_latest_best_pth_of_another_study(tmp_path):
    export_study(_named("a", 46), tmp_path, "a", plot=False, weights=lambda spec: {"w": torch.zeros(1)})
    assert (tmp_path / "best.pth").is_file()
    result = export_study(_named("b", 46), tmp_path, "b", plot=False)
    assert not (tmp_path / "best.pth").exists() and (tmp_path / "a" / "best.pth").is_file()
    assert result.latest == [tmp_path / "best.yaml", tmp_path / "variants.json"]


def test_a_study_folder_that_cannot_be_is_one_line(tmp_path):
    from fadnet_nas.errors import UsageError
    from fadnet_nas.search.export import study_folder

    assert study_folder(tmp_path, "tiny agx/46ms") == tmp_path / "tiny-agx-46ms"
    assert study_folder(tmp_path, "../../evil") == tmp_path / "evil"  # a name never climbs out of the out folder
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "linked").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(UsageError, match="would be written outside"):  # nor does a link standing at its name
        study_folder(tmp_path / "out", "linked")
    with pytest.raises(UsageError, match="where the search keeps its supernets"):
        study_folder(tmp_path, "supernets")
    (tmp_path / "taken").write_text("")
    with pytest.raises(UsageError, match=r"^study name: 'taken': the study's export folder .* exists and is not a folder$"):
        export_study(_named("taken", 46), tmp_path, "x", plot=False)


def test_two_study_names_that_make_one_folder_name_never_share_it(tmp_path):
    from fadnet_nas.errors import UsageError

    first = export_study(_named("tiny agx", 46), tmp_path, "a", plot=False)
    again = export_study(_named("tiny agx", 44), tmp_path, "a", plot=False)  # the same study exports into its folder again
    assert again.folder == first.folder == tmp_path / "tiny-agx"
    kept = {path: path.read_bytes() for path in first.folder.iterdir()}
    with pytest.raises(UsageError, match=r"^study name: 'tiny-agx': its export folder .*tiny-agx holds the export of "
                                         r"study 'tiny agx'; pick a name"):
        export_study(_named("tiny-agx", 46), tmp_path, "b", plot=False)
    assert {path: path.read_bytes() for path in first.folder.iterdir()} == kept
