"""A supernet folder is checked when it is opened: its manifest's fields (pairs, crop, base ...) and, before any
trial is scored, that its weights are finite; each failure is one line naming the file and the field (issue 28)."""

from __future__ import annotations

import json

import pytest
import torch

import fadnet_nas
from fadnet_nas import cli
from fadnet_nas.errors import CheckpointError
from fadnet_nas.search.__main__ import main as search_main
from fadnet_nas.spec.space import SPACES
from fadnet_nas.supernet import Supernet
from fadnet_nas.supernet.store import MANIFEST, SupernetSettings, open_trained

BASE = fadnet_nas.variant("fadnet-t")
PAIRS = ((1, 1), (2, 1), (1, 2))


def plant(root, change=None, nan: bool = False):
    """A finished supernet's folder as training leaves it, with untrained weights (nothing is trained here)."""
    settings = SupernetSettings(BASE, PAIRS, steps=4, crop=(64, 128), train_samples=4, val_samples=2,
                                calibration_batches=1, batch_size=2)
    folder = root / settings.content_hash
    folder.mkdir(parents=True)
    torch.manual_seed(0)
    net = Supernet(BASE, PAIRS)
    if nan:
        with torch.no_grad():
            dict(net.named_parameters())["extract_network.conv3.conv1.weight"].view(-1)[3] = float("nan")
    fadnet_nas.save_checkpoint(folder / "final.pth", net)
    manifest = {"format": "fadnet_nas.supernet/1", "settings": settings.to_dict()}
    if change is not None:
        change(manifest["settings"])
    (folder / MANIFEST).write_text(json.dumps(manifest))
    return folder


def test_a_planted_folder_opens_and_loads(tmp_path):
    supernet = open_trained(plant(tmp_path))
    assert supernet.settings.pairs == tuple(sorted(PAIRS)) and supernet.settings.widest == (2, 2)
    assert isinstance(supernet.load(), Supernet)


@pytest.mark.parametrize("change, field, problem", [
    (lambda s: s.update(pairs=[]), "settings.pairs", "covers no (encoder_ratio, decoder_ratio) pair"),
    (lambda s: s.update(pairs=[[1]]), "settings.pairs[0]", "expected 2 values"),
    (lambda s: s.update(pairs=[[0, 1]]), "settings.pairs[0][0]", "must be >= 1, got 0"),
    (lambda s: s.update(pairs="1,1"), "settings.pairs", "expected a list of [encoder_ratio, decoder_ratio] pairs"),
    (lambda s: s.update(crop=[0, 128]), "settings.crop[0]", "must be >= 1, got 0"),
    (lambda s: s.update(crop=[60, 128]), "settings.crop", "must be multiples of 64"),
    (lambda s: s["base"].update(encoder_ratio=0), "settings.base: encoder_ratio", "must be >= 1"),
    (lambda s: s.update(batch_size=0), "settings.batch_size", "must be >= 1"),
    (lambda s: s.update(input_scaling=float("nan")), "settings.input_scaling", "expected a finite number"),
    (lambda s: s["sandwich"].update(distill=-1), "settings.sandwich", "distill >= 0"),
    (lambda s: s.pop("pairs"), "settings.pairs", "missing"),
])
def test_a_broken_manifest_is_one_line_naming_the_file_and_field(tmp_path, change, field, problem):
    folder = plant(tmp_path, change)
    with pytest.raises(CheckpointError) as error:
        open_trained(folder)
    message = str(error.value)
    assert message.startswith(f"{folder / MANIFEST}: {field}") and problem in message and "\n" not in message, message


def test_weights_that_are_not_finite_are_refused_when_loaded(tmp_path):
    folder = plant(tmp_path, nan=True)
    supernet = open_trained(folder)
    with pytest.raises(CheckpointError, match=r"final.pth: state_dict.extract_network.conv3.conv1.weight: holds NaN or infinite"):
        supernet.load()


@pytest.fixture
def tiny_space(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(f"name: tiny\nbase: {SPACES.folder() / 'fadnet-t.yaml'}\nparams:\n"
                    "  encoder_ratio: {choices: [1, 2, 3, 4]}\n  decoder_ratio: {choices: [1, 2, 3, 4]}\n")
    return path


def search_args(tmp_path, space, folder, *extra):
    return ["--budget-ms", "1e5", "--device", "agx", "--space", str(space), "--storage", f"sqlite:///{tmp_path / 's.db'}",
            "-o", str(tmp_path / "out"), "--no-progress", "--study-name", "s", "--accuracy", f"supernet:{folder}",
            "--supernet-max-ratios", "2,2", "--supernet-score-samples", "2", *extra]


@pytest.mark.parametrize("broken", ["nan weights", "no pairs"])
def test_the_search_refuses_a_broken_supernet_before_any_trial(tmp_path, tiny_space, capsys, broken):
    folder = plant(tmp_path / "supernets", (lambda s: s.update(pairs=[])) if broken == "no pairs" else None,
                   nan=broken == "nan weights")
    status = cli.run(search_main, search_args(tmp_path, tiny_space, folder))
    out, err = capsys.readouterr()
    assert status == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert ("state_dict.extract_network.conv3.conv1.weight: holds NaN" if broken == "nan weights" else "settings.pairs: covers no") in err
    assert not (tmp_path / "s.db").exists()  # no study, no trial
