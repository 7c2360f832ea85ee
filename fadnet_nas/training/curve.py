"""The learning-curve picture of a run folder: train and validation EPE per step, the constant guess.

``learning_curve.png`` shows whether a model has learnt to *match*: validation EPE falling
well below the best constant guess (a dashed line), rather than settling on it. Round
boundaries are dotted lines; the epoch-end validation (more pairs) is drawn as squares.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..evaluation import ConstantGuess
from ..files import atomic_save


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def plot_learning_curve(path: str | Path, curve: Sequence[dict[str, Any]], history: Sequence[dict[str, Any]],
                        constant: ConstantGuess | None, title: str = "", rounds: int | None = None) -> None:
    """Draw ``curve`` (per-step points) and ``history`` (per-epoch rows) into a PNG at ``path``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(8, 4.5), dpi=100)
    try:
        train = [(p["global_step"], p["train_epe"]) for p in curve if _finite(p["train_epe"])]
        val = [(p["global_step"], p["val_epe"]) for p in curve if _finite(p["val_epe"])]
        epochs = [(r["global_step"], r["val_epe"]) for r in history if _finite(r.get("val_epe"))]
        if train:
            axes.plot(*zip(*train), color="tab:blue", alpha=0.6, label="train EPE (mean since last point)")
        if val:
            axes.plot(*zip(*val), color="tab:orange", marker=".", label="validation EPE")
        if epochs:
            axes.plot(*zip(*epochs), color="tab:red", marker="s", linestyle="none", label="validation EPE, end of epoch")
        if constant is not None:
            axes.axhline(constant.epe, color="black", linestyle="--",
                         label=f"best constant guess ({constant.value:.1f} px): EPE {constant.epe:.2f}")
        # a point is recorded after its step, so a round ends at its last point's step and the next begins there
        ends: dict[int, int] = {}
        for point in (*curve, *history):
            ends[int(point["round"])] = max(ends.get(int(point["round"]), 0), int(point["global_step"]))
        starts = {number + 1: step for number, step in ends.items() if number + 1 in ends}
        for number, step in sorted(starts.items()):
            axes.axvline(step, color="grey", linestyle=":", linewidth=1)
            axes.text(step, 1.0, f" round {number}", transform=axes.get_xaxis_transform(), va="top", fontsize=8,
                      color="grey")
        axes.set_xlabel("optimizer step")
        axes.set_ylabel("EPE (px)")
        axes.set_ylim(bottom=0)
        heading = title + (f" ({len(ends)} of {rounds} rounds)" if rounds and len(ends) < rounds else "")
        axes.set_title(heading)
        axes.grid(alpha=0.3)
        if axes.get_legend_handles_labels()[0]:
            axes.legend(fontsize=8, loc="upper right")
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png", bbox_inches="tight")
    finally:
        plt.close(figure)
    atomic_save(Path(path), lambda f: f.write(buffer.getvalue()))
