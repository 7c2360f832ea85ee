"""fadnet_nas: the FADNet++ stereo network as a declarative, searchable spec.

>>> import fadnet_nas
>>> spec = fadnet_nas.variant("fadnet-s").replace(encoder_ratio=3, decoder_ratio=2)
>>> model = fadnet_nas.build_model(spec)
"""

from .checkpoint import load_checkpoint, save_checkpoint
from .errors import CheckpointError, DataError, FadnetError, SpecError
from .model import FADNet, InputPadder, build_model
from .model.padding import run_padded
from .spec import CorrelationSpec, Spec, dump_spec, dumps_spec, load_spec, spec_from_dict
from .variants import variant, variant_names

__all__ = [
    "CheckpointError", "CorrelationSpec", "DataError", "FADNet", "FadnetError", "InputPadder",
    "Spec", "SpecError", "build_model", "dump_spec", "dumps_spec", "load_checkpoint",
    "load_spec", "run_padded", "save_checkpoint", "spec_from_dict", "variant", "variant_names",
]
__version__ = "0.1.0"
