"""The spec-built FADNet++ against an independent functional forward pass.

``functional_reference.reference_forward`` is first checked against outputs of the released
code (``shared/reference/fadnet_t_vector.pt``, E=2 D=1 only); it then stands in for the
released code at any encoder/decoder ratio and input size, in eval and in train mode.
"""

from __future__ import annotations

import pytest
import torch

import fadnet_nas
from fadnet_nas.model.correlation import correlation

from ..helpers import REFERENCE
from .functional_reference import build_corr, reference_forward

VECTOR = REFERENCE / "fadnet_t_vector.pt"
REL_TOL = 1e-4  # max abs diff <= REL_TOL * max abs of the reference output


def assert_close(ours: torch.Tensor, ref: torch.Tensor, what: str) -> None:
    assert ours.shape == ref.shape, f"{what}: shape {tuple(ours.shape)} != {tuple(ref.shape)}"
    assert torch.isfinite(ours).all(), f"{what}: non-finite values"
    scale = ref.abs().max().item()
    diff = (ours - ref).abs().max().item()
    assert diff <= REL_TOL * scale, f"{what}: max abs diff {diff:.3e} > {REL_TOL} x {scale:.3e}"


def assert_all_close(ours, ref, what: str) -> None:
    assert len(ours) == len(ref) == 7, f"{what}: expected 7 scales, got {len(ours)} and {len(ref)}"
    for s, (a, b) in enumerate(zip(ours, ref)):
        assert_close(a, b, f"{what}[scale 1/{2 ** s}]")


# --- the oracle against the released code ----------------------------------------------------
@pytest.fixture(scope="module")
def vector() -> dict:
    if not VECTOR.is_file():
        pytest.skip(f"released-code reference vector not found at {VECTOR} "
                    "(the shared/reference folder beside the project is absent)")
    return torch.load(VECTOR, weights_only=False)


def test_oracle_reproduces_released_code_eval(vector: dict) -> None:
    x = vector["eval_input"]
    with torch.no_grad():
        cunet, final = reference_forward(vector["state_dict"], x[:, :3], x[:, 3:], training=False,
                                         max_disp=vector["max_disp"])
    assert_close(cunet[0], vector["eval_output_cunet"], "oracle eval rbnetc")
    assert_close(final[0], vector["eval_output_final"], "oracle eval final")


def test_oracle_reproduces_released_code_train(vector: dict) -> None:
    x = vector["train_input"]
    state = {k: v.clone() for k, v in vector["state_dict"].items()}
    with torch.no_grad():
        cunet, final = reference_forward(state, x[:, :3], x[:, 3:], training=True,
                                         max_disp=vector["max_disp"])
    assert_all_close(cunet, vector["train_outputs_cunet"], "oracle train rbnetc")
    assert_all_close(final, vector["train_outputs_final"], "oracle train final")
    for k, v in vector["state_dict"].items():  # the oracle must not touch its weights
        assert torch.equal(state[k], v), f"oracle changed {k}"


def test_model_reproduces_released_vector(vector: dict) -> None:
    spec = fadnet_nas.variant("fadnet-t")
    assert (spec.encoder_ratio, spec.decoder_ratio) == (vector["encoder_ratio"], vector["decoder_ratio"])
    model = fadnet_nas.build_model(spec)
    model.load_state_dict({k.removeprefix("module."): v for k, v in vector["state_dict"].items()})
    x = vector["eval_input"]
    model.eval()
    with torch.no_grad():
        cunet, final = model(x[:, :3], x[:, 3:], return_initial=True)
    assert_close(cunet, vector["eval_output_cunet"], "model eval rbnetc")
    assert_close(final, vector["eval_output_final"], "model eval final")


# --- the model against the oracle, any E, D and size --------------------------------------------
def randomise(model: torch.nn.Module, seed: int) -> None:
    """Random weights, BatchNorm affine parameters and running statistics, with disparity
    layers scaled so that RB-NetC's disparity is a few pixels (the warp is then non-trivial)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in model.state_dict().items():
            if not t.is_floating_point():
                continue
            if name.endswith("running_mean"):
                t.copy_(0.2 * torch.randn(t.shape, generator=gen))
            elif name.endswith("running_var"):
                t.copy_(0.5 + torch.rand(t.shape, generator=gen))
            elif t.dim() == 1 and (".bn" in name or ".shortcut.1." in name):  # BN affine
                if name.endswith("weight"):
                    t.copy_(0.5 + torch.rand(t.shape, generator=gen))
                else:
                    t.copy_(0.1 * torch.randn(t.shape, generator=gen))
            elif t.dim() == 1:  # conv biases
                t.copy_(0.05 * torch.randn(t.shape, generator=gen))
            else:
                # conv weights are (out, in, k, k); transposed ones (in, out, k, k)
                transposed = any(p in name for p in ("iconv", "upconv", "upflow"))
                fan_in = (t.shape[0] if transposed else t.shape[1]) * t.shape[2] * t.shape[3]
                t.copy_(torch.randn(t.shape, generator=gen) * (1.5 / fan_in) ** 0.5)
        # pred layers and upflows carry disparity magnitudes: a positive, pixel-sized d0
        for name, t in model.state_dict().items():
            if ".pred_flow" in name:
                t.mul_(4.0)
            elif "upflow" in name:
                t.abs_().mul_(1.0 / t.sum())
                t.mul_(4.0)  # a 4x4 s2 transposed conv spreads each input over 4 outputs


def _inputs(batch: int, height: int, width: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    left = torch.randn(batch, 3, height, width, generator=gen)
    # right = left shifted by a few pixels plus noise, so the correlation has structure
    right = torch.roll(left, shifts=-3, dims=3) + 0.3 * torch.randn(batch, 3, height, width, generator=gen)
    return left, right


CASES = [
    # (E, D, height, width); width // 8 vs the 40 displacements noted per case
    (1, 1, 64, 128),    # 16 columns < 40: repeated zero-displacement maps
    (3, 2, 128, 192),   # 24 columns < 40
    (2, 5, 192, 64),    # 8 columns, tall and narrow
    (4, 4, 64, 128),
    (1, 2, 64, 384),    # 48 columns > 40: every displacement is a real shift
    (2, 1, 128, 256),   # the FADNet-T ratios at the vector's size, with other weights
]
# The grid runs in float64 so that any difference is the network's, not rounding's: in float32
# a coarse final map can be a near-cancelling sum (residual + RB-NetC's disparity) whose
# rounding error exceeds 1e-4 of its small maximum. One float32 case keeps the everyday dtype
# covered (the released vector is float32 too).
GRID = [(*c, torch.float64) for c in CASES] + [(2, 1, 128, 256, torch.float32)]


@pytest.mark.parametrize("E,D,height,width,dtype", GRID,
                         ids=[f"E{c[0]}D{c[1]}-{c[2]}x{c[3]}-{str(c[4])[6:]}" for c in GRID])
def test_model_matches_functional_reference(E: int, D: int, height: int, width: int,
                                            dtype: torch.dtype) -> None:
    torch.manual_seed(1000 * E + D)
    spec = fadnet_nas.variant("fadnet-t").replace(encoder_ratio=E, decoder_ratio=D)
    model = fadnet_nas.build_model(spec)
    randomise(model, seed=E * 100 + D * 10 + height // 64)
    model.to(dtype)
    state = {k: v.clone() for k, v in model.state_dict().items()}

    # eval: running statistics; both the plain and the return_initial outputs
    left, right = (t.to(dtype) for t in _inputs(1, height, width, seed=height + width))
    model.eval()
    with torch.no_grad():
        ref_c, ref_f = reference_forward(state, left, right, training=False, max_disp=spec.max_disp)
        final = model(left, right)
        initial, final2 = model(left, right, return_initial=True)
    # guard against a vacuous comparison: RB-NetC's d0 must reach pixel size somewhere, so
    # the warp moves pixels, and the final map must not be all zero
    assert ref_c[0].max() > 0.5 and (ref_c[0] > 0).double().mean() > 0.02, "random weights too weak"
    assert ref_f[0].abs().max() > 0, "final output is all zero: comparison would be vacuous"
    assert_close(final, ref_f[0], "eval final")
    assert_close(final2, ref_f[0], "eval final (return_initial)")
    assert_close(initial, ref_c[0], "eval rbnetc (return_initial)")

    # train: batch statistics over a batch of two, all fourteen maps
    left, right = (t.to(dtype) for t in _inputs(2, height, width, seed=height * width))
    model.train()
    with torch.no_grad():
        ref_c, ref_f = reference_forward(state, left, right, training=True, max_disp=spec.max_disp)
        out_c, out_f = model(left, right)
    assert_all_close(out_c, ref_c, "train rbnetc")
    assert_all_close(out_f, ref_f, "train final")


# --- gradients ------------------------------------------------------------------------------
def test_gradients_reach_the_extractor_and_the_provisioned_conv() -> None:
    torch.manual_seed(0)
    spec = fadnet_nas.variant("fadnet-t").replace(encoder_ratio=1, decoder_ratio=1)
    model = fadnet_nas.build_model(spec)
    randomise(model, seed=7)
    model.train()
    left, right = _inputs(2, 64, 128, seed=3)
    out_c, out_f = model(left, right)
    (sum(o.sum() for o in out_c) + sum(o.sum() for o in out_f)).backward()
    params = dict(model.named_parameters())
    for name in ("extract_network.conv1.0.weight", "cunet.conv3_1.conv1.conv.weight"):
        grad = params[name].grad
        assert grad is not None, f"{name}: no gradient"
        assert torch.isfinite(grad).all(), f"{name}: non-finite gradient"
        assert grad.abs().sum() > 0, f"{name}: zero gradient"
    # only the first Dc + bE provisioned input channels are used, so only they learn
    used = spec.correlation_range + spec.redir_width
    grad = params["cunet.conv3_1.conv1.conv.weight"].grad
    assert grad[:, :used].abs().sum() > 0
    assert grad[:, used:].abs().sum() == 0


@pytest.mark.parametrize("displacements", [3, 5, 9], ids=["n<W", "n=W", "n>W"])
def test_correlation_op_gradients(displacements: int) -> None:
    gen = torch.Generator().manual_seed(displacements)
    left = torch.randn(2, 3, 2, 5, generator=gen, dtype=torch.float64, requires_grad=True)
    right = torch.randn(2, 3, 2, 5, generator=gen, dtype=torch.float64, requires_grad=True)

    def op(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return torch.ops.fadnet_nas.correlation(a, b, displacements)

    assert torch.autograd.gradcheck(op, (left, right), eps=1e-6, atol=1e-8)
    assert torch.autograd.gradcheck(lambda a, b: correlation(a, b, displacements), (left, right))

    # forward and backward equal autograd through the released loop
    upstream = torch.randn(2, displacements, 2, 5, generator=gen, dtype=torch.float64)
    ours = op(left, right)
    ref = build_corr(left, right, displacements)
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-12)
    g_ours = torch.autograd.grad(ours, (left, right), upstream)
    g_ref = torch.autograd.grad(ref, (left, right), upstream)
    for a, b in zip(g_ours, g_ref):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-12)
