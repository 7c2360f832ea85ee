"""The weight-sharing supernet: one FADNet++ whose channel slices are every (E, D) of a space.

- :mod:`.slicing`: :class:`Supernet`, slices of shared weights and ``extract(E, D)``;
- :mod:`.training`: sandwich-rule training with the four-round schedule;
- :mod:`.scorer`: BN recalibration and validation EPE of a subnet, the search's accuracy estimate;
- :mod:`.store`: where trained supernets live (``studies/supernets/<hash>/``) and how they are found.

The command is ``python -m fadnet_nas.supernet``.
"""

from .slicing import Supernet, concatenated_inputs, slice_tensor

__all__ = ["Supernet", "concatenated_inputs", "slice_tensor"]
