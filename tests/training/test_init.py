"""``train --init``: a run starts from given weights, refuses another network's, and resumes without them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml

import fadnet_nas
from fadnet_nas import cli, train
from fadnet_nas.data import SyntheticConfig, build_dataset
from fadnet_nas.errors import CheckpointError, TrainingError
from fadnet_nas.training.schedule import load_schedule
from fadnet_nas.training.state import file_digest
from fadnet_nas.training.trainer import TrainConfig, Trainer

from ..helpers import stop_after_updates

SPEC = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)
CLI_ARGS = ["--steps", "1", "--height", "64", "--width", "128", "--batch-size", "1", "--val-samples", "1",
            "--data", "synthetic:2", "--device", "cpu", "--no-progress"]


def _weights_file(path: Path, spec=SPEC, seed: int = 123, layout: str = "ours") -> Path:
    """Weights unlike the seed-0 initialisation a run would start from, in one of the layouts --init reads."""
    torch.manual_seed(seed)
    model = fadnet_nas.build_model(spec)
    if layout == "ours":
        fadnet_nas.save_checkpoint(path, model, epoch=3)
    else:  # a released FADNet++ checkpoint: DataParallel's prefix, no spec
        torch.save({"epoch": 12, "state_dict": {f"module.{k}": v for k, v in model.state_dict().items()}}, path)
    return path


def _state(path: Path) -> dict[str, torch.Tensor]:
    state = torch.load(path, weights_only=True)["state_dict"]
    return {k.removeprefix("module."): v for k, v in state.items()}


def _trainer(out: Path | None, init: Path | None = None, steps: int = 1) -> Trainer:
    config = TrainConfig(spec=SPEC, schedule=load_schedule("synthetic").with_length(steps=steps), out_dir=out,
                         batch_size=1, crop_size=(64, 128), val_samples=None, progress=False, report=False, init=init)
    return Trainer(config, build_dataset("synthetic:4", "train", synthetic=SyntheticConfig(64, 128)), None)


@pytest.fixture
def run_train(capsys):
    def run(*argv: str) -> tuple[int, str, str]:
        code = cli.run(train.main, list(argv))
        captured = capsys.readouterr()
        return code, captured.out, captured.err
    return run


@pytest.mark.parametrize("layout", ["ours", "released"])
def test_the_model_starts_from_the_init_weights_not_the_seeds(tmp_path, layout):
    path = _weights_file(tmp_path / "w.pth", layout=layout)
    expected = _state(path)
    seeded = _trainer(None).network.state_dict()
    started = _trainer(None, init=path)
    got = started.network.state_dict()
    assert all(torch.equal(got[k], expected[k]) for k in expected)
    assert not all(torch.equal(got[k], seeded[k]) for k in expected)  # the check above can tell the two apart
    assert started.init == {"path": str(path), "sha256": file_digest(path)}


def test_cli_trains_from_the_init_weights_and_records_them(tmp_path, run_train):
    init = _weights_file(tmp_path / "w.pth")
    spec = tmp_path / "tiny.yaml"
    fadnet_nas.dump_spec(SPEC, spec)
    # a learning rate too small to move a weight: the trained parameters are the ones the run started from
    schedule = tmp_path / "still.yaml"
    schedule.write_text(yaml.safe_dump({"rounds": [{"weights": [1, 0, 0, 0, 0, 0, 0], "steps": 2, "lr": 1e-30}]}))
    run = tmp_path / "run"
    code, out, err = run_train("--spec", str(spec), "--init", str(init), "--schedule", str(schedule), "--out", str(run),
                               *CLI_ARGS, "--json")
    assert code == 0, err
    assert f"started from the weights in {init}" in err
    expected, trained = _state(init), _state(run / "final.pth")
    parameters = [name for name, _ in fadnet_nas.build_model(SPEC).named_parameters()]
    for name in parameters:
        assert torch.allclose(trained[name], expected[name], rtol=0, atol=1e-20), name
    record = {"path": str(init), "sha256": file_digest(init)}
    assert json.loads((run / "summary.json").read_text())["init"] == record
    assert json.loads(out)["init"] == record  # with --json, stdout holds the result alone (epoch lines go to stderr)
    assert torch.load(run / "last.pth", weights_only=True)["init"] == record

    init.unlink()  # --resume needs only last.pth, and keeps the record
    code, _, err = run_train("--spec", str(spec), "--schedule", str(schedule), "--out", str(run), "--resume", *CLI_ARGS)
    assert code == 0, err
    assert json.loads((run / "summary.json").read_text())["init"] == record

    for name in ("final.pth", "last.pth"):  # a run's own files start another run
        trained = _state(run / name)
        started = _trainer(None, init=run / name).network.state_dict()
        assert all(torch.equal(started[k], trained[k]) for k in trained), name


def test_weights_of_another_network_are_refused_in_one_line(tmp_path, run_train):
    other = SPEC.replace(name="wider", decoder_ratio=2)
    init = _weights_file(tmp_path / "other.pth", spec=other)
    spec = tmp_path / "tiny.yaml"
    fadnet_nas.dump_spec(SPEC, spec)
    code, _, err = run_train("--spec", str(spec), "--init", str(init), "--out", str(tmp_path / "run"), *CLI_ARGS)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err == (f"error: {init}: holds weights of spec 'wider' ({other.content_hash}), not of 'tiny' "
                   f"({SPEC.content_hash})\n")
    assert not (tmp_path / "run" / "last.pth").exists()


def test_a_released_checkpoint_that_does_not_fit_names_the_tensors(tmp_path):
    init = _weights_file(tmp_path / "released.pth", spec=SPEC.replace(encoder_ratio=2), layout="released")
    with pytest.raises(CheckpointError, match=rf"^{init}: does not fit spec 'tiny': .*mis-shaped"):
        _trainer(None, init=init)


@pytest.mark.parametrize("extra, message", [
    (["--resume"], "error: --init: not with --resume; the run's last.pth already holds its weights"),
    ([], "error: --init {tmp}/absent.pth: no such file"),
])
def test_init_with_resume_or_without_a_file_is_refused(tmp_path, run_train, extra, message):
    code, _, err = run_train("--spec", "fadnet-t", "--init", str(tmp_path / "absent.pth"), "--out", str(tmp_path / "run"),
                             *extra, *CLI_ARGS)
    assert code == 2 and err.count("\n") == 1 and err.startswith(message.format(tmp=tmp_path)), err


def test_a_run_started_from_init_resumes_exactly(tmp_path):
    init = _weights_file(tmp_path / "w.pth")
    reference = _trainer(tmp_path / "reference", init=init)
    reference.run()
    expected = {k: v.clone() for k, v in reference.network.state_dict().items()}

    interrupted = _trainer(tmp_path / "run", init=init)
    stop_after_updates(interrupted, 2)
    with pytest.raises(KeyboardInterrupt):
        interrupted.run()
    assert torch.load(tmp_path / "run" / "last.pth", weights_only=True)["position"]["global_step"] == 2
    resumed = _trainer(tmp_path / "run")  # as train --resume: no init given, the checkpoint records it
    resumed.resume()
    assert resumed.init == reference.init
    resumed.run()
    got = resumed.network.state_dict()
    for name, tensor in expected.items():
        assert torch.equal(tensor, got[name]), name
    assert resumed.finish()["init"] == reference.init

    other = _weights_file(tmp_path / "other.pth", seed=7)  # a resume that names another init file is refused
    with pytest.raises(TrainingError, match=rf"the run started from {init} \(sha256 {file_digest(init)}\), not from {other}"):
        _trainer(tmp_path / "run", init=other).resume()
