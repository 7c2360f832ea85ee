"""The built-in device profiles: fitted on the FADNet++ paper's runtimes.

The paper (Tables 9 and 10) gives seconds per 576x960 stereo pair for FADNet++, -M, -S and
-T on six devices (:data:`fadnet_nas.spec.published.PUBLISHED`). Those 4 x 6 numbers are all the
measurements there are of those devices, so each built-in profile is fitted on its device's
four points. The model has three parameters (effective MAC rate P, bandwidth B, per-layer
overhead c0); with four points, and three when one is left out, the balance ``P / B`` is poorly
determined, so it gets a log-normal prior centred on the datasheet value (peak fp32
multiply-accumulates per second over peak memory bandwidth) with sigma ln 4 (a factor of 4
either way is one sigma), against the 5 % relative error expected of a published point
(``RESIDUAL_SIGMA``).

Why a prior and not the datasheet value itself: effective bandwidth falls further below its
peak than compute does on the Jetsons (shared LPDDR4), so a fixed datasheet balance fits
their points poorly; the leave-one-out errors each profile records say how well the prior
does. The prior's width was chosen by looking at those same errors, which makes them
slightly optimistic.

Rewrite the shipped files (``fadnet_nas/cost/device_profiles/*.yaml``) with::

    python -m fadnet_nas.profile --fit-published
"""

from __future__ import annotations

import math
from pathlib import Path

from ..spec import variant
from ..spec.published import PUBLISHED, PUBLISHED_DEVICES, PUBLISHED_HEIGHT, PUBLISHED_WIDTH, RUNTIME_DATE, RUNTIME_SOURCE
from .profiles import PROFILES, DeviceProfile, LatencyPoint, calibrate

BALANCE_PRIOR_SIGMA = math.log(4.0)

_SERVER = "CUDA 10.2, PyTorch 1.4, cuDNN 7.6 (as the paper reports)"
_JETSON = "JetPack 4.4 (as the paper reports)"

#: What each device is, and the datasheet peaks that fix its balance (fp32 FMA rate = cores x
#: boost clock; bandwidth from NVIDIA's published specifications). The paper does not say
#: which V100 form factor it used; the SXM2 figures are taken.
DEVICES = {
    "rtx2070": dict(description=f"NVIDIA GeForce RTX 2070 (Turing, 2304 CUDA cores, 8 GB GDDR6); {_SERVER}",
                    peak_fp32_tflops=7.46, bandwidth_gb_s=448.0),
    "p40": dict(description=f"NVIDIA Tesla P40 (Pascal, 3840 CUDA cores, 24 GB GDDR5); {_SERVER}",
                peak_fp32_tflops=11.76, bandwidth_gb_s=346.0),
    "t4": dict(description=f"NVIDIA Tesla T4 (Turing, 2560 CUDA cores, 16 GB GDDR6, 70 W); {_SERVER}",
               peak_fp32_tflops=8.14, bandwidth_gb_s=320.0),
    "v100": dict(description=f"NVIDIA Tesla V100 (Volta, 5120 CUDA cores, 16/32 GB HBM2); {_SERVER}",
                 peak_fp32_tflops=15.7, bandwidth_gb_s=900.0),
    "tx2": dict(description=f"NVIDIA Jetson TX2 (256-core Pascal GPU, 8 GB LPDDR4 shared); {_JETSON}",
                peak_fp32_tflops=0.665, bandwidth_gb_s=59.7),
    "agx": dict(description=f"NVIDIA Jetson AGX Xavier (512-core Volta GPU, 32 GB LPDDR4x shared); {_JETSON}",
                peak_fp32_tflops=1.41, bandwidth_gb_s=136.5),
}


def datasheet_balance(device: str) -> float:
    """Peak fp32 MACs per byte of memory bandwidth (1 MAC = 2 FLOPs)."""
    info = DEVICES[device]
    return info["peak_fp32_tflops"] * 1e12 / 2 / (info["bandwidth_gb_s"] * 1e9)


def published_points(device: str) -> list[LatencyPoint]:
    """The paper's four runtimes on ``device`` as calibration points (largest variant first)."""
    short = DEVICES[device]["description"].split(";")[0]
    ladder = sorted(PUBLISHED.values(), key=lambda v: -v.parameters_m)
    return [LatencyPoint(variant(v.name), PUBLISHED_HEIGHT, PUBLISHED_WIDTH, v.runtimes_ms[device], RUNTIME_SOURCE,
                         RUNTIME_DATE, short) for v in ladder]


def published_profile(device: str, created_by: str = "") -> DeviceProfile:
    """Fit the built-in profile of ``device`` (one of ``PUBLISHED_DEVICES``) from the paper's numbers;
    ``created_by`` is the command recorded as its writer."""
    info = DEVICES[device]
    prior = (datasheet_balance(device), BALANCE_PRIOR_SIGMA)
    source = (f"fitted, log-normal prior (sigma ln 4) around the datasheet balance {info['peak_fp32_tflops']} "
              f"TFLOPS fp32 / {info['bandwidth_gb_s']} GB/s = {prior[0]:.3f} MAC/byte")
    datasheet = {"peak_fp32_tflops": info["peak_fp32_tflops"], "bandwidth_gb_s": info["bandwidth_gb_s"],
                 "balance_macs_per_byte": round(prior[0], 4)}
    profile = calibrate(device, info["description"], published_points(device), balance_prior=prior,
                        balance_source=source, created_by=created_by,
                        datasheet=datasheet)
    peak_macs = info["peak_fp32_tflops"] * 1e12 / 2
    datasheet["fitted_fraction_of_peak_macs"] = round(profile.roofline.macs_per_s / peak_macs, 4)
    datasheet["fitted_fraction_of_peak_bandwidth"] = round(profile.roofline.bytes_per_s / (info["bandwidth_gb_s"] * 1e9), 4)
    return profile


def write_published_profiles(folder: Path | None = None, created_by: str = "") -> list[DeviceProfile]:
    """Fit and write every built-in profile (into the package's own folder by default, ``created_by`` recorded as
    its writer); returns them."""
    folder = PROFILES.folder() if folder is None else folder
    profiles = []
    for device in PUBLISHED_DEVICES:
        profile = published_profile(device, created_by)
        profile.dump(Path(folder) / f"{device}.yaml")
        profiles.append(profile)
    return profiles
