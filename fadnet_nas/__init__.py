"""fadnet_nas: the FADNet++ stereo network as a declarative, searchable spec.

>>> import fadnet_nas
>>> spec = fadnet_nas.variant("fadnet-s").replace(encoder_ratio=3, decoder_ratio=2)
>>> model = fadnet_nas.build_model(spec)

The package by role (each subpackage is library code; the top-level modules are the commands,
``python -m fadnet_nas.<verb>``, listed in :data:`fadnet_nas.cli.VERBS`):

- :mod:`.spec`       — the spec, search spaces, bundled variants, the published facts;
- :mod:`.model`      — the spec-built network, checkpoints, input padding;
- :mod:`.data`       — stereo data sets, synthetic stereo, transforms;
- :mod:`.training`   — loss, four-round schedule, trainer;
- :mod:`.evaluation` — metrics, scoring, disparity pictures;
- :mod:`.cost`       — MACs, latency (measured, predicted, FLOP bound), device profiles;
- :mod:`.search`     — the Optuna search and its export;
- :mod:`.files`      — atomic writes, YAML reading, the schema checker, bundled files;
- :mod:`.errors`     — every error class, each with its exit status.
"""

from .errors import CheckpointError, DataError, FadnetError, SpecError
from .model import FADNet, InputPadder, build_model, run_padded
from .model.checkpoint import load_checkpoint, save_checkpoint
from .spec import (
                   CorrelationSpec,
                   Spec,
                   dump_spec,
                   dumps_spec,
                   list_spaces,
                   list_variants,
                   load_spec,
                   search_space,
                   spec_from_dict,
                   variant,
)

__all__ = [
    "CheckpointError", "CorrelationSpec", "DataError", "FADNet", "FadnetError", "InputPadder",
    "Spec", "SpecError", "build_model", "dump_spec", "dumps_spec", "list_spaces", "list_variants",
    "load_checkpoint", "load_spec", "run_padded", "save_checkpoint", "search_space", "spec_from_dict",
    "variant",
]
__version__ = "0.1.0"
