"""The Pareto plot of a study as people read it: Optuna's plot, the budget, the constant guess, the names.

:func:`pareto_axes` draws Optuna's matplotlib Pareto plot (EPE against ``latency_ms``, infeasible
trials marked) and adds what the numbers mean: the latency budget (study setting ``budget_ms``)
and the EPE of a constant guess (study attribute ``accuracy_floor_epe``, else
``proxy_constant_epe``) as labelled lines, and each exported variant's name beside its point. A
line whose number the study does not hold is left out. :func:`plot_front` writes it as PNG.
"""

from __future__ import annotations

import io
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import optuna
from optuna.trial import FrozenTrial

from ..files import atomic_save

if TYPE_CHECKING:
    from matplotlib.axes import Axes

#: Study attributes holding the EPE of a constant guess, first found wins.
FLOOR_ATTRS = ("accuracy_floor_epe", "proxy_constant_epe")


def _number(value: object) -> float | None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def constant_guess_epe(study: optuna.Study) -> float | None:
    """The EPE a constant guess scores on the accuracy proxy's data, if the study recorded it."""
    attrs = study.user_attrs
    return next((_number(attrs[key]) for key in FLOOR_ATTRS if key in attrs), None)


def pareto_axes(study: optuna.Study, variants: Sequence[tuple[str, FrozenTrial]] = ()) -> Axes:
    """Optuna's Pareto plot with the budget, the constant guess and ``variants`` (name, trial) labelled.

    The caller owns the figure (``matplotlib.pyplot.close(ax.figure)`` when done).

    >>> ax = pareto_axes(study, [("agx-66ms-t", trial)])  # doctest: +SKIP
    >>> [t.get_text() for t in ax.texts]  # doctest: +SKIP
    ['agx-66ms-t']
    """
    import matplotlib
    matplotlib.use("Agg")

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ax = optuna.visualization.matplotlib.plot_pareto_front(
            study, target_names=["EPE", "latency_ms"],
            constraints_func=lambda t: [max(t.constraints.values())] if t.constraints else [0.0])
    latency_on_x = ax.get_xlabel() == "latency_ms"  # Optuna puts the first target (EPE) on x today
    settings = study.user_attrs.get("settings", {})
    budget = _number(settings.get("budget_ms"))
    if budget is not None:
        line = ax.axvline if latency_on_x else ax.axhline
        line(budget, color="tab:red", linestyle="--", linewidth=1, label=f"budget {budget:g} ms")
    floor = constant_guess_epe(study)
    if floor is not None:
        line = ax.axhline if latency_on_x else ax.axvline
        line(floor, color="dimgray", linestyle="-.", linewidth=1, label="constant guess")
    names: dict[int, list[str]] = {}  # one label per point, even when tiers export a trial twice
    points: dict[int, tuple[float, float]] = {}
    for name, trial in variants:
        names.setdefault(trial.number, []).append(name)
        epe, latency = trial.values
        points[trial.number] = (latency, epe) if latency_on_x else (epe, latency)
    for number, point in points.items():
        ax.annotate(", ".join(names[number]), point, xytext=(5, 5), textcoords="offset points", fontsize=8)
    ax.legend(loc="best", fontsize=8)
    shown = f"{budget:g}" if budget is not None else "?"
    ax.set_title(f"{study.study_name}: budget {shown} ms on {settings.get('device', '?')}")
    return ax


def plot_front(study: optuna.Study, path: str | Path, variants: Sequence[tuple[str, FrozenTrial]] = ()) -> None:
    """Write :func:`pareto_axes` as a PNG at ``path`` (atomically)."""
    ax = pareto_axes(study, variants)
    import matplotlib.pyplot as plt  # after pareto_axes chose the Agg backend

    buffer = io.BytesIO()
    try:
        ax.figure.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    finally:
        plt.close(ax.figure)
    atomic_save(path, lambda f: f.write(buffer.getvalue()))
