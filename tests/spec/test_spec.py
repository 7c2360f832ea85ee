"""The declarative spec: variants, round trips, hashing and validation errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

import fadnet_nas
from fadnet_nas import SpecError, load_spec
from fadnet_nas.spec import dump_spec, dumps_spec
from fadnet_nas.spec.published import PUBLISHED

from ..helpers import ROOT, reference_file, run_cli


def test_bundled_variants_are_named():
    # ratios and parameter counts of each published variant: tests/spec/test_published.py
    assert set(PUBLISHED) <= set(fadnet_nas.list_variants())
    assert not hasattr(fadnet_nas, "variant_names")  # one public name per function: list_variants
    assert "ratio-pairs" not in fadnet_nas.list_variants() and fadnet_nas.list_spaces() == ["ratio-pairs-ncc", "ratio-pairs"]
    # each published variant has a twin with the normalised correlation: the same network otherwise
    for name in PUBLISHED:
        twin = fadnet_nas.variant(f"{name}-ncc")
        assert twin.correlation.normalize == "channels"
        assert twin.replace(name=name, correlation={"normalize": "none"}) == fadnet_nas.variant(name)


def _reference_shapes() -> dict[str, dict[str, tuple[int, ...]]]:
    shapes: dict[str, dict[str, tuple[int, ...]]] = {}
    for line in reference_file("official_state_dict_shapes.tsv").read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        variant, name, shape, _ = line.split("\t")
        shapes.setdefault(variant, {})[name] = tuple(int(x) for x in shape.strip("()").split(",") if x.strip())
    return shapes


def test_state_dict_layout_matches_released_checkpoints():
    shapes = _reference_shapes()
    for name in PUBLISHED:
        model = fadnet_nas.build_model(fadnet_nas.variant(name))
        ours = {k: tuple(v.shape) for k, v in model.state_dict().items()}
        assert ours == shapes[name], name


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_round_trip_load_dump_load(tmp_path, name):
    spec = fadnet_nas.variant(name)
    fadnet_nas.dump_spec(spec, tmp_path / "s.yaml")
    again = load_spec(tmp_path / "s.yaml")
    assert again == spec and again.content_hash == spec.content_hash


def test_round_trip_of_a_custom_spec_with_derived_fields(tmp_path):
    spec = fadnet_nas.Spec(name="custom", encoder_ratio=3, decoder_ratio=2, max_disp=256, block="plain",
                           correlation=fadnet_nas.CorrelationSpec(stride=16))
    fadnet_nas.dump_spec(spec, tmp_path / "c.yaml")
    again = load_spec(tmp_path / "c.yaml")
    assert again == spec
    assert again.correlation_range == 256 // 16 + 16
    assert "correlation: 32 displacements at 1/16" in dumps_spec(again)


def test_content_hash_identifies_the_network_not_the_name():
    spec = fadnet_nas.variant("fadnet-s")
    implicit = fadnet_nas.spec_from_dict({"name": "other", "encoder_ratio": 4, "decoder_ratio": 4})
    assert implicit.content_hash == spec.content_hash  # range 40 / provisioned 66 are the defaults
    assert spec.replace(encoder_ratio=3).content_hash != spec.content_hash
    assert spec.replace(block="plain").content_hash != spec.content_hash
    # searches use the hash as a cache key across runs: it must not drift between releases
    assert fadnet_nas.variant("fadnet-t").content_hash == "34afa66492240b3b"
    # the correlation's normalisation is part of the network; "none" is the released correlation spelt out
    normalised = spec.replace(correlation={"normalize": "channels"})
    assert normalised.content_hash != spec.content_hash
    assert spec.replace(correlation={"normalize": "none"}).content_hash == spec.content_hash
    assert spec.replace(correlation={"normalize": "none"}) == spec


def test_a_normalised_correlation_round_trips(tmp_path):
    spec = fadnet_nas.variant("fadnet-t").replace(name="t-ncc", correlation={"normalize": "channels"})
    dump_spec(spec, tmp_path / "t.yaml")
    assert "normalize: channels" in (tmp_path / "t.yaml").read_text()
    assert load_spec(tmp_path / "t.yaml") == spec
    assert "normalize" not in yaml.safe_dump(fadnet_nas.variant("fadnet-t").to_dict())


def test_replace_validates():
    spec = fadnet_nas.variant("fadnet-s")
    assert spec.replace(encoder_ratio=3, decoder_ratio=2).encoder_ratio == 3
    with pytest.raises(SpecError, match="encoder_ratio"):
        spec.replace(encoder_ratio=0)
    with pytest.raises(SpecError, match="unknown spec key"):
        spec.replace(ratio=3)


def _write(tmp_path: Path, data) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


BAD_SPECS = [
    ({"name": "x", "encoder_ratios": 4}, "encoder_ratios: unknown key (did you mean 'encoder_ratio'?)"),
    ({"name": "x", "correlation": {"strides": 8}}, "correlation.strides: unknown key"),
    ({"name": "x", "encoder_ratio": "four"}, "encoder_ratio: expected an integer"),
    ({"name": "x", "encoder_ratio": True}, "encoder_ratio: expected an integer"),
    ({"name": "x", "decoder_ratio": 0}, "decoder_ratio: must be >= 1"),
    ({"name": "x", "encoder_channels": [2, 4, 8, 16, 32]}, "encoder_channels: expected 6 values"),
    ({"name": "x", "encoder_channels": [2, 4, 8, -16, 32, 64]}, "encoder_channels[3]: must be >= 1"),
    ({"name": "x", "decoder_channels": [32, 16, 8.5, 4, 2, 2]}, "decoder_channels[2]: expected an integer"),
    ({"name": "x", "encoder_channels": 2}, "encoder_channels: expected a list"),
    ({"name": "x", "correlation": {"stride": 32}}, "correlation.stride: the encoder offers correlation at 1/4, 1/8 or 1/16"),
    ({"name": "x", "correlation": {"stride": 3}}, "correlation.stride"),
    ({"name": "x", "correlation": {"range": 70}}, "correlation.range: 70 displacements do not fit the 64 feature columns"),
    ({"name": "x", "correlation": {"range": 50, "provisioned_range": 45}}, "exceeds correlation.provisioned_range 45"),
    ({"name": "x", "correlation": {"normalize": "layer"}}, "correlation.normalize: expected one of ['none', 'channels'], got 'layer'"),
    ({"name": "x", "correlation": {"normalize": True}}, "correlation.normalize: expected one of"),
    ({"name": "x", "block": "dense"}, "block: expected one of"),
    ({"name": "x", "min_input_width": 500}, "min_input_width: must be a multiple of 64"),
    ({"name": 5}, "name: expected a string"),
    # values that size memory are bounded: a typo is a one-line error, not an exhausted machine
    ({"name": "x", "encoder_ratio": 100000}, "encoder_ratio: must be <= 64, got 100000"),
    ({"name": "x", "decoder_ratio": 65}, "decoder_ratio: must be <= 64, got 65"),
    ({"name": "x", "input_channels": 100000}, "input_channels: must be <= 64, got 100000"),
    ({"name": "x", "encoder_channels": [2, 4, 8, 16, 32, 100000]}, "encoder_channels[5]: must be <= 1024"),
    ({"name": "x", "max_disp": 10**9}, "max_disp: must be <= 1024"),
    ({"name": "x", "correlation": {"strid": 8}}, "correlation.strid: unknown key (did you mean 'stride'?)"),
    ([1, 2], "expected a mapping of spec keys"),
    ("name: [unclosed\n", "invalid YAML at line"),
]


@pytest.mark.parametrize("data,message", BAD_SPECS)
def test_bad_specs_are_rejected_naming_file_and_key(tmp_path, data, message):
    path = _write(tmp_path, data)
    with pytest.raises(SpecError) as info:
        load_spec(path)
    text = str(info.value)
    assert text.startswith(str(path)) and message in text and "\n" not in text


def test_ratios_outside_the_specs_space_are_rejected(tmp_path):
    (tmp_path / "small.yaml").write_text(
        "name: small\nbase: b.yaml\nparams:\n  encoder_ratio: {low: 1, high: 4}\n  decoder_ratio: {choices: [1, 2]}\n"
    )
    ok = _write(tmp_path, {"name": "x", "encoder_ratio": 4, "decoder_ratio": 2, "space": "small.yaml"})
    assert load_spec(ok).decoder_ratio == 2
    bad = _write(tmp_path, {"name": "x", "encoder_ratio": 4, "decoder_ratio": 3, "space": "small.yaml"})
    with pytest.raises(SpecError, match=r"decoder_ratio: 3 is outside space 'small' \(one of \[1, 2\]\)"):
        load_spec(bad)
    bundled = _write(tmp_path, {"name": "x", "encoder_ratio": 17, "space": "ratio-pairs.yaml"})
    with pytest.raises(SpecError, match="encoder_ratio: 17 is outside space 'ratio-pairs'"):
        load_spec(bundled)


def test_missing_spec_file():
    with pytest.raises(SpecError, match="no such spec file"):
        load_spec(ROOT / "nope.yaml")
    with pytest.raises(SpecError, match="unknown variant 'fadnet-xl'"):
        fadnet_nas.variant("fadnet-xl")


def test_cli_reports_a_malformed_spec_in_one_line(tmp_path):
    path = _write(tmp_path, {"name": "x", "encoder_ratio": 4, "colour": "red"})
    result = run_cli("fadnet_nas.info", "--spec", str(path))
    assert result.returncode == 2
    assert result.stderr.strip() == f"error: {path}: colour: unknown key"
    assert "Traceback" not in result.stderr and result.stdout == ""
