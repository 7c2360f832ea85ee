"""What the FADNet++ paper publishes about each variant, one record per variant.

Everything the toolkit knows about the published ladder lives here: the ratios (which the
variant's spec file must have), the parameter count of the built model (equal to the released
checkpoint's), the MACs at 576x960 (fvcore's count, correlation included), the SceneFlow test EPE
(Table 6) and the runtimes per device (Tables 9 and 10). The built-in device profiles are fitted on
those runtimes (:mod:`fadnet_nas.cost.paper_profiles`); the README's table is :func:`markdown_table`
(a test keeps the two equal).

>>> PUBLISHED["fadnet-s"].runtimes_ms["agx"]
68.0
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

#: Devices of the paper's runtime tables, in the tables' order.
PUBLISHED_DEVICES = ("rtx2070", "p40", "t4", "v100", "tx2", "agx")
#: The resolution of the published runtimes and MACs.
PUBLISHED_HEIGHT, PUBLISHED_WIDTH = 576, 960
RUNTIME_SOURCE = "FADNet++ paper (Wang, Shi, Zheng, Zhao, Chu), Tables 9-10: seconds per 576x960 pair"
RUNTIME_DATE = "2021"


@dataclass(frozen=True)
class PublishedVariant:
    """One published variant: its spec's name and ratios and the paper's figures for it."""

    name: str
    encoder_ratio: int
    decoder_ratio: int
    parameters_m: float  # millions, of the built model
    gmacs: float  # at PUBLISHED_HEIGHT x PUBLISHED_WIDTH, fvcore multiply-accumulates
    sceneflow_epe: float  # paper Table 6
    runtimes_ms: Mapping[str, float]  # per device of PUBLISHED_DEVICES, ms per pair


def _runtimes(*seconds: float) -> dict[str, float]:
    return {device: round(s * 1e3, 6) for device, s in zip(PUBLISHED_DEVICES, seconds)}


PUBLISHED: Mapping[str, PublishedVariant] = {
    v.name: v for v in (
        PublishedVariant("fadnet-t", 2, 1, 1.65, 1.61, 1.83, _runtimes(0.013, 0.020, 0.015, 0.013, 0.111, 0.043)),
        PublishedVariant("fadnet-s", 4, 4, 7.82, 7.50, 1.19, _runtimes(0.017, 0.023, 0.023, 0.015, 0.192, 0.068)),
        PublishedVariant("fadnet-m", 8, 8, 31.15, 26.89, 0.91, _runtimes(0.025, 0.031, 0.037, 0.016, 0.335, 0.113)),
        PublishedVariant("fadnet++", 16, 16, 124.38, 101.38, 0.76, _runtimes(0.053, 0.060, 0.091, 0.032, 0.735, 0.258)),
    )
}

_DEVICE_HEADINGS = {"rtx2070": "RTX2070", "p40": "P40", "t4": "T4", "v100": "V100", "tx2": "TX2", "agx": "AGX"}


def markdown_table() -> str:
    """The published ladder as the README shows it."""
    heads = ["name", "E", "D", "parameters", "GMAC", "EPE", *(_DEVICE_HEADINGS[d] for d in PUBLISHED_DEVICES)]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for v in PUBLISHED.values():
        cells = [f"`{v.name}`", str(v.encoder_ratio), str(v.decoder_ratio), f"{v.parameters_m:.2f} M", f"{v.gmacs:.2f}",
                 f"{v.sceneflow_epe:.2f}", *(f"{v.runtimes_ms[d]:g}" for d in PUBLISHED_DEVICES)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
