"""What a spec costs: MACs, per-layer costs, measured and predicted latency, device profiles.

- :mod:`.macs`           — fvcore's MAC count of a model (the search's cheap proxy), with a fallback;
- :mod:`.layers`         — every operator of a forward with its MACs and bytes (what profiles price);
- :mod:`.timing`         — measuring latency on a local device (the protocol), and its GEMM peak;
- :mod:`.profiles`       — device profiles: the latency-model protocol, the per-layer roofline, fitting, files,
  built-ins;
- :mod:`.kernel_model`   — the kernel-level latency model (timed operators, one fit per kernel type);
- :mod:`.calibration`    — building a profile by timing specs on the device itself;
- :mod:`.paper_profiles` — the built-in profiles, fitted on the paper's runtimes;
- :mod:`.estimator`      — a device name resolved in one place, and the latency estimators
  (measured / predicted / FLOP bound) behind one interface.
"""

from .estimator import (
                        FlopBound,
                        LatencyEstimator,
                        LatencyResult,
                        MeasuredLatency,
                        PredictedLatency,
                        Target,
                        latency_estimator,
                        resolve_device,
)
from .layers import SpecCosts, spec_costs
from .macs import ComputeReport, count_macs
from .profiles import DeviceProfile, device_profile, list_profiles, load_profile
from .timing import LatencyReport, measure_latency

__all__ = [
    "ComputeReport", "DeviceProfile", "FlopBound", "LatencyEstimator", "LatencyReport", "LatencyResult",
    "MeasuredLatency", "PredictedLatency", "SpecCosts", "Target", "count_macs", "device_profile",
    "latency_estimator", "list_profiles", "load_profile", "measure_latency", "resolve_device", "spec_costs",
]
