"""Exporting a study built here: the plot's labels."""

from __future__ import annotations

import matplotlib
import matplotlib.pyplot as plt
import optuna

import fadnet_nas
from fadnet_nas.search import export_study
from fadnet_nas.search import plot as plot_module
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
    assert result.plot == tmp_path / "pareto.png" and result.plot.stat().st_size > 1000
