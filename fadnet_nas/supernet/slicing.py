"""One set of FADNet++ weights that runs any (E, D) within it: the weight-sharing supernet.

The supernet is a plain :class:`~fadnet_nas.model.FADNet` at the widest ratios it covers
(``E_max``, ``D_max``), so its ``state_dict`` is a normal checkpoint of that spec. Subnet (E, D) is
the same module tree at smaller widths, run with tensors sliced out of the supernet's:

- every weight takes its first ``C_out`` outputs and first ``C_in`` inputs (each half by its own
  ratio); BN takes the first ``C`` channels of its affine parameters and running statistics;
- a layer that reads a concatenation is sliced part by part, at the offsets the widest layout gives
  each part: ``conv3_1`` of RB-NetC reads ``[redir | correlation]``, every ``iconv`` reads
  ``[upconv | upflow | skip]`` (``../shared/design/fadnet_pp_architecture.md``, "Slicing").

With ``input_scaling = p > 0`` every input part of a subnet's weight slice is multiplied by
``(widest part width / active part width) ** p``, so a layer sums its narrower input at the scale
of its widest one. FADNet++'s decoder has no BN, and its concatenations mix parts of different
widths (``[redir | correlation]``, ``[upconv | upflow | skip]``): without it, every width needs its
own scale of the same shared weights. ``p = 1`` is a mean over the input channels, as the
correlation already is; the widest path is never scaled, so the supernet stays a plain model.
Measured on the fidelity benchmark, both ``p = 1`` and ``p = 0.5`` trained worse than plain slices
(README, "Supernet fidelity"): the default is 0.

The active path runs through :func:`torch.func.functional_call` on a shape-only (meta-device) copy
of the subnet, so gradients flow into the shared weights, and :meth:`Supernet.extract` returns the
same subnet as an ordinary ``build_model(spec)`` model holding copies of those slices: its outputs
equal the active path's (tested) because both are the same module code on the same tensors. The
correlation's mean over feature channels then divides by the active width, as it must.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
from torch import Tensor, nn
from torch.func import functional_call

from ..errors import SpecError
from ..model import build_model
from ..model.blocks import ProvisionedConv, StrideOneTransposedConv
from ..model.fadnet import FADNet
from ..spec import Spec

Pair = tuple[int, int]


_CONCATENATED: dict[str, dict[str, tuple[int, tuple[int, ...]]]] = {}


def concatenated_inputs(spec: Spec) -> dict[str, tuple[int, tuple[int, ...]]]:
    """``{parameter name: (input dim, widths of the concatenated parts)}`` of the layers that read a concat."""
    if spec.content_hash not in _CONCATENATED:  # builds a model (shapes only): once per network
        _CONCATENATED[spec.content_hash] = _concatenated_inputs(spec)
    return dict(_CONCATENATED[spec.content_hash])


def _concatenated_inputs(spec: Spec) -> dict[str, tuple[int, tuple[int, ...]]]:
    parts: dict[str, tuple[int, tuple[int, ...]]] = {}
    with torch.device("meta"):
        model = build_model(spec)
    post = model.cunet.post_correlation
    for name, module in getattr(model.cunet, post).named_modules():
        if isinstance(module, ProvisionedConv):
            # cat(redir, correlation) into a weight provisioned for the largest correlation range
            parts[f"cunet.{post}.{name}.conv.weight"] = (1, (spec.redir_width, spec.provisioned_range))
    for net in ("cunet", "dispnetres"):
        for level in range(6):
            skip = spec.encoder_width(level) if level > 0 else spec.input_channels
            # a transposed conv's weight is (in, out, k, k): inputs are dim 0
            parts[f"{net}.iconv{level}.weight"] = (0, (spec.decoder_width(level), 1, skip))
    return parts


def _segments(super_widths: Sequence[int], sub_widths: Sequence[int]) -> list[tuple[int, int]]:
    """(start, length) in the widest layout of each part of the subnet's concatenation."""
    starts, offset = [], 0
    for width in super_widths:
        starts.append(offset)
        offset += width
    return list(zip(starts, sub_widths))


def slice_tensor(full: Tensor, shape: Sequence[int], parts: dict[int, list[tuple[int, int]]] | None = None) -> Tensor:
    """``full`` cut down to ``shape``: the leading entries of every dim, or the given segments of a dim.

    A single segment gives a view (gradients and in-place BN statistics reach ``full``); several
    are concatenated.
    """
    out = full
    for dim, size in enumerate(shape):
        segments = (parts or {}).get(dim, [(0, size)])
        if sum(length for _, length in segments) != size or any(start + length > full.shape[dim] for start, length in segments):
            raise ValueError(f"cannot slice {tuple(full.shape)} to {tuple(shape)} along dim {dim} with {segments}")
        pieces = [out.narrow(dim, start, length) for start, length in segments]
        out = pieces[0] if len(pieces) == 1 else torch.cat(pieces, dim)
    return out


def _blocks(shape: Sequence[int], parts: dict[int, list[tuple[int, int]]] | None) -> list[tuple[tuple[slice, ...], tuple[slice, ...]]]:
    """(index into the full tensor, index into the slice) of every block :func:`slice_tensor` copies."""
    blocks: list[tuple[tuple[slice, ...], tuple[slice, ...]]] = [((), ())]
    for dim, size in enumerate(shape):
        pairs, offset = [], 0
        for start, length in (parts or {}).get(dim, [(0, size)]):
            pairs.append((slice(start, start + length), slice(offset, offset + length)))
            offset += length
        blocks = [(f + (fs,), o + (os,)) for f, o in blocks for fs, os in pairs]
    return blocks


class _Cut:
    """How one tensor of a subnet is taken from the supernet's, worked out once per pair: ``shape`` and concat
    ``parts`` as :func:`slice_tensor` takes them; ``index``, the same cut as one basic index (the leading entries of
    every dim) where no dim has several segments, else None; ``blocks``, as :func:`_blocks` gives them, for a cut
    without that index (None with it: its gradient is one block)."""

    __slots__ = ("shape", "parts", "index", "blocks")

    def __init__(self, full_shape: Sequence[int], shape: Sequence[int], parts: dict[int, list[tuple[int, int]]]) -> None:
        self.shape, self.parts = tuple(shape), parts
        slice_tensor(torch.empty(full_shape, device="meta"), self.shape, parts)  # refuses a cut that does not fit, now
        simple = all(len(parts.get(dim, ())) <= 1 and parts.get(dim, [(0, 0)])[0][0] == 0 for dim in range(len(shape)))
        self.index = tuple(slice(0, size) for size in shape) if simple else None
        self.blocks = None if simple else _blocks(self.shape, parts)

    def take(self, full: Tensor) -> Tensor:
        """``full`` cut (the same tensor :func:`slice_tensor` gives: a view, or a concatenation of segments)."""
        return full[self.index] if self.index is not None else slice_tensor(full, self.shape, self.parts)


class _SliceIntoGrad(torch.autograd.Function):
    """:func:`slice_tensor` of a parameter whose backward adds into the parameter's ``.grad`` in place.

    Autograd's own slice backward makes a full-shape gradient of zeros, copies the slice's gradient into it,
    and ``AccumulateGrad`` then adds that whole tensor to ``.grad``: for every slice of every subnet of a
    sandwich step, three passes over the full supernet's weights where one pass over the slice is needed.
    Here the full-shape ``.grad`` is made (zeros) once per step, by the first subnet that reaches it, and each
    slice adds only its own block. The gradients are the same, summed in the same order; what bypasses
    ``AccumulateGrad`` also bypasses its hooks, so DDP (whose all-reduce is hooked there) must not use it.
    """

    @staticmethod
    def forward(ctx, full: Tensor, cut: _Cut) -> Tensor:  # noqa: ANN001
        ctx.full, ctx.cut = full, cut
        return cut.take(full)

    @staticmethod
    def backward(ctx, grad: Tensor):  # noqa: ANN001, ANN205 - signature fixed by torch
        full, cut = ctx.full, ctx.cut
        if full.grad is None:
            full.grad = torch.zeros_like(full)
        _add_into(full.grad, grad, cut)
        return None, None


def _add_into(full_grad: Tensor, grad: Tensor, cut: _Cut) -> None:
    """Add a slice's gradient ``grad`` into the full tensor's gradient, where ``cut`` took the slice."""
    if cut.index is not None:  # one block: the slice's whole gradient into its view of .grad
        full_grad[cut.index].add_(grad)
    else:
        for into, out in cut.blocks:
            full_grad[into].add_(grad[out])


class Supernet(FADNet):
    """FADNet++ at the widest (E, D) of ``pairs``; ``forward(..., ratios=(E, D))`` runs a subnet.

    ``base`` fixes everything but the ratios (channels, correlation, max disparity, block).

    >>> import fadnet_nas
    >>> net = Supernet(fadnet_nas.variant("fadnet-s"), [(1, 1), (2, 1), (4, 4)])
    >>> net.spec.encoder_ratio, net.spec.decoder_ratio, net.smallest, net.largest
    (4, 4, (1, 1), (4, 4))
    """

    def __init__(self, base: Spec, pairs: Iterable[Pair], input_scaling: float = 0.0) -> None:
        pairs = sorted({(int(e), int(d)) for e, d in pairs})
        if not pairs:
            raise SpecError("a supernet needs at least one (encoder_ratio, decoder_ratio) pair to cover")
        if not input_scaling >= 0:
            raise SpecError(f"a supernet's input_scaling must be >= 0, not {input_scaling}")
        self.base = base
        self.pairs: list[Pair] = pairs
        self.input_scaling = float(input_scaling)
        widest = (max(e for e, _ in pairs), max(d for _, d in pairs))
        super().__init__(base.replace(name=f"{base.name}-supernet-e{widest[0]}d{widest[1]}", encoder_ratio=widest[0],
                                      decoder_ratio=widest[1]))
        self._templates: dict[Pair, FADNet] = {}
        self._plans: dict[Pair, dict[str, _Cut]] = {}
        self._scales: dict[Pair, dict[str, Tensor]] = {}
        #: a subnet's weight slices add their gradients into the supernet's ``.grad`` directly (see
        #: :class:`_SliceIntoGrad`; the same gradients, a tenth of a sandwich step sooner); off where something
        #: hooks the parameters' gradient accumulation, as DDP does (the trainer turns it on without DDP)
        self.direct_slice_gradients = False

    @property
    def largest(self) -> Pair:
        return self.spec.encoder_ratio, self.spec.decoder_ratio

    @property
    def smallest(self) -> Pair:
        return min(e for e, _ in self.pairs), min(d for _, d in self.pairs)

    @property
    def maximal(self) -> list[Pair]:
        """The covered pairs that no other covered pair contains (none has E' >= E and D' >= D).

        >>> import fadnet_nas
        >>> Supernet(fadnet_nas.variant("fadnet-s"), [(1, 1), (2, 1), (1, 3), (2, 2)]).maximal
        [(1, 3), (2, 2)]
        """
        return [p for p in self.pairs if not any(q != p and q[0] >= p[0] and q[1] >= p[1] for q in self.pairs)]

    def covers(self, encoder_ratio: int, decoder_ratio: int) -> bool:
        """Whether (E, D) is a slice of this supernet (within its widths and on the same base)."""
        return 1 <= encoder_ratio <= self.largest[0] and 1 <= decoder_ratio <= self.largest[1]

    def subnet_spec(self, encoder_ratio: int, decoder_ratio: int, name: str | None = None) -> Spec:
        if not self.covers(encoder_ratio, decoder_ratio):
            raise SpecError(f"(E={encoder_ratio}, D={decoder_ratio}) is outside the supernet's widths "
                            f"(E <= {self.largest[0]}, D <= {self.largest[1]})")
        return self.base.replace(name=name or f"{self.base.name}-e{encoder_ratio}d{decoder_ratio}",
                                 encoder_ratio=encoder_ratio, decoder_ratio=decoder_ratio)

    def _plan(self, pair: Pair) -> dict[str, _Cut]:
        """How every tensor of subnet ``pair`` is cut from the supernet's (worked out once per pair)."""
        if pair not in self._plans:
            sub = self.subnet_spec(*pair)
            with torch.device("meta"):
                template = build_model(sub)
            for module in template.modules():
                if isinstance(module, StrideOneTransposedConv):
                    module.cache_weights = False  # its weight is a fresh slice every call
            wide, narrow = concatenated_inputs(self.spec), concatenated_inputs(sub)
            full = dict(self.named_parameters())
            own = {**full, **dict(self.named_buffers())}
            plan, scales = {}, {}
            for name, tensor in (*template.named_parameters(), *template.named_buffers()):
                parts = {}
                if name in narrow:
                    dim, widths = narrow[name]
                    parts[dim] = _segments(wide[name][1], widths)
                plan[name] = _Cut(own[name].shape, tensor.shape, parts)
                scale = self._input_scale(template, name, tensor, full.get(name), narrow, wide)
                if scale is not None:
                    scales[name] = scale
            self._templates[pair], self._plans[pair], self._scales[pair] = template, plan, scales
        return self._plans[pair]

    def _input_scale(self, template: FADNet, name: str, tensor: Tensor, full: Tensor | None,
                     narrow: dict[str, tuple[int, tuple[int, ...]]], wide: dict[str, tuple[int, tuple[int, ...]]]) -> Tensor | None:
        """The factor of weight ``name``'s slice, broadcast along its input dim (None: 1 everywhere)."""
        if self.input_scaling == 0 or full is None or not name.endswith(".weight"):
            return None
        module = template.get_submodule(name.rsplit(".", 1)[0])
        if isinstance(module, nn.ConvTranspose2d):
            dim = 0  # (in, out, k, k)
        elif isinstance(module, nn.Conv2d):
            dim = 1
        else:
            return None  # BN: per channel, no inputs
        if name in narrow:
            parts = list(zip(wide[name][1], narrow[name][1]))
        else:
            parts = [(full.shape[dim], tensor.shape[dim])]
        factors = torch.cat([torch.full((sub,), (whole / sub) ** self.input_scaling) for whole, sub in parts if sub])
        if bool((factors == 1).all()):
            return None
        shape = [1] * tensor.dim()
        shape[dim] = -1
        return factors.view(shape)

    def sliced_state(self, encoder_ratio: int, decoder_ratio: int, leaves: dict[str, Tensor] | None = None) -> dict[str, Tensor]:
        """Subnet (E, D)'s parameters and buffers as slices of this supernet's (autograd-connected), or with
        ``leaves`` (:meth:`subnet_leaves`), its parameters from those."""
        plan = self._plan((encoder_ratio, decoder_ratio))
        scales = self._scales[(encoder_ratio, decoder_ratio)]
        direct = self.direct_slice_gradients and torch.is_grad_enabled()
        if leaves is not None:
            state = dict(leaves)
        else:
            state = {name: _SliceIntoGrad.apply(p, plan[name]) if direct and p.requires_grad else plan[name].take(p)
                     for name, p in self.named_parameters()}
        for name, scale in scales.items():
            state[name] = state[name] * scale.to(state[name].device, state[name].dtype)
        # buffers are copies: a subnet's train-mode forward must not move the BN statistics of the
        # largest (the supernet's own, which its validation uses); each subnet recalibrates its own
        state.update({name: plan[name].take(b).clone() for name, b in self.named_buffers()})
        return state

    def subnet_leaves(self, encoder_ratio: int, decoder_ratio: int) -> dict[str, Tensor]:
        """Subnet (E, D)'s parameter slices as leaves of their own: detached from the supernet's parameters (views
        of them where a cut is dense, else copies), each requiring grad as its parameter does.

        A forward with ``leaves=`` these and its backward write only these tensors' ``.grad``, never the
        supernet's, so several subnets can run forward and backward at once (in threads); afterwards
        :meth:`add_leaf_gradients` adds each subnet's gradients into the supernet's ``.grad``, in a fixed order.
        Each leaf is dense in its parameter's layout (a copy where the cut is strided or concatenated): a convolution
        would otherwise copy a strided weight into that layout in its forward and again in its backward, and
        autograd its gradient once more into the leaf's strides; the values, and so every result, are the same.
        """
        plan = self._plan((encoder_ratio, decoder_ratio))
        leaves = {}
        for name, p in self.named_parameters():
            layout = torch.channels_last if p.dim() == 4 and p.is_contiguous(memory_format=torch.channels_last) \
                and not p.is_contiguous() else torch.contiguous_format
            leaves[name] = plan[name].take(p).detach().contiguous(memory_format=layout).requires_grad_(p.requires_grad)
        return leaves

    def add_leaf_gradients(self, encoder_ratio: int, decoder_ratio: int, leaves: dict[str, Tensor]) -> None:
        """Add the ``.grad`` of subnet (E, D)'s :meth:`subnet_leaves` into the supernet's ``.grad`` (made, zeros, where
        there is none), each block where :meth:`sliced_state` cut it: what the backward through the connected
        slices adds, in the same order."""
        plan = self._plan((encoder_ratio, decoder_ratio))
        for name, full in self.named_parameters():
            grad = leaves[name].grad
            if grad is None:
                continue
            if full.grad is None:
                full.grad = torch.zeros_like(full)
            _add_into(full.grad, grad, plan[name])

    def forward(self, left: Tensor, right: Tensor, return_initial: bool = False,  # noqa: ANN201 - as FADNet
                ratios: Pair | None = None, return_correlation: bool = False, leaves: dict[str, Tensor] | None = None):
        """FADNet's forward at the full width, or of subnet ``ratios`` (with ``leaves``: from those, see
        :meth:`subnet_leaves`)."""
        if (ratios is None or tuple(ratios) == self.largest) and leaves is None:
            return super().forward(left, right, return_initial, return_correlation)
        ratios = self.largest if ratios is None else ratios
        state = self.sliced_state(*ratios, leaves=leaves)
        template = self._templates[tuple(ratios)]
        # the subnet runs in the supernet's layout (its weights are slices of the supernet's): channels_last
        # where the trainer chooses it, as for any network (oneDNN's NHWC convolutions; 1.14-1.22x a sandwich step)
        template.inference_memory_format = template.training_memory_format = self.memory_format
        template.train(self.training)
        return functional_call(template, state, (left, right),
                               {"return_initial": return_initial, "return_correlation": return_correlation}, strict=True)

    def extract(self, encoder_ratio: int, decoder_ratio: int, name: str | None = None) -> FADNet:
        """Subnet (E, D) as a standalone ``build_model(spec)`` model holding copies of its slices.

        The model is in the supernet's mode; its BN running statistics are the supernet's slices
        (recalibrate them before scoring: see :func:`fadnet_nas.supernet.scorer.recalibrate_bn`).
        """
        spec = self.subnet_spec(encoder_ratio, decoder_ratio, name)
        with torch.no_grad():
            state = {k: v.detach().clone() for k, v in self.sliced_state(encoder_ratio, decoder_ratio).items()}
        device = next(self.parameters()).device
        model = build_model(spec).to(device)
        model.load_state_dict(state, strict=True)
        return model.train(self.training)

