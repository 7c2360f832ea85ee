"""``train --front FOLDER``: every variant of a study's variants.json, one run folder each, resumable."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
import torch

import fadnet_nas
from fadnet_nas import cli, train
from fadnet_nas.errors import SpecError
from fadnet_nas.training.front import load_front
from fadnet_nas.training.state import file_digest
from fadnet_nas.training.trainer import Trainer

SPEC = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)
A, B = SPEC.replace(name="st-a"), SPEC.replace(name="st-b", decoder_ratio=2)
CLI_ARGS = ["--steps", "1", "--height", "64", "--width", "128", "--batch-size", "1", "--val-samples", "1",
            "--data", "synthetic:2", "--device", "cpu", "--no-progress"]


def _entry(name: str, spec: str, weights: str | None, trial: int, epe: float, latency_ms: float, **extra: int) -> dict:
    return {"name": name, "spec": spec, "weights": weights, "trial": trial, "epe": epe, "latency_ms": latency_ms, **extra}


def _manifest() -> dict:
    """As the search's export writes it; best is st-b's network, so it is not trained twice."""
    return {"study": "st", "storage_hint": None,
            "best": _entry("st-best", "st-b.yaml", None, 3, 4.1, 47.8),
            "variants": [_entry("st-a", "st-a.yaml", "st-a.pth", 1, 4.2, 39.3, encoder_ratio=1, decoder_ratio=1),
                         _entry("st-b", "st-b.yaml", None, 3, 4.1, 47.8, encoder_ratio=1, decoder_ratio=2)]}


def _study(tmp_path: Path, manifest: dict | None = None) -> Path:
    folder = tmp_path / "studies"
    folder.mkdir()
    fadnet_nas.dump_spec(A, folder / "st-a.yaml")
    fadnet_nas.dump_spec(B, folder / "st-b.yaml")
    torch.manual_seed(5)
    fadnet_nas.save_checkpoint(folder / "st-a.pth", fadnet_nas.build_model(A))
    (folder / "variants.json").write_text(json.dumps(_manifest() if manifest is None else manifest))
    return folder


@pytest.fixture
def run_train(capsys):
    def run(*argv: str) -> tuple[int, str, str]:
        try:
            code = cli.run(train.main, list(argv))
        except SystemExit as exc:  # argparse's own usage errors
            code = exc.code
        captured = capsys.readouterr()
        return code, captured.out, captured.err
    return run


def test_front_trains_each_variant_into_its_folder_and_continues_where_it_stopped(tmp_path, run_train, monkeypatch):
    study = _study(tmp_path)
    # Ctrl-C during st-b's first step: st-a is finished, st-b stops with its checkpoint saved
    real_step, fired = Trainer._train_step, []

    def step(self: Trainer, *args: object) -> tuple[float, float]:
        if self.config.spec.name == "st-b" and not fired:
            fired.append(True)
            os.kill(os.getpid(), signal.SIGINT)
        return real_step(self, *args)

    monkeypatch.setattr(Trainer, "_train_step", step)
    root = tmp_path / "runs"
    command = ("--front", str(study), "--out", str(root), *CLI_ARGS, "--json")
    code, _, err = run_train(*command)
    assert code == 130 and fired
    assert f"interrupted: {root / 'st-b' / 'last.pth'} saved; run the same command again to continue" in err
    assert (root / "st-a" / "summary.json").is_file() and not (root / "st-b" / "final.pth").exists()
    stopped_at = torch.load(root / "st-b" / "last.pth", weights_only=True)["position"]
    assert stopped_at["global_step"] == 1
    monkeypatch.undo()

    code, out, err = run_train(*command)
    assert code == 0, err
    assert "[1/2] st-a: done, skipped" in err and "[2/2] st-b: resuming st-b" in err
    result = json.loads(out)
    assert [(v["name"], v["status"], v["run_dir"]) for v in result["variants"]] == [
        ("st-a", "done", str(root / "st-a")), ("st-b", "resume", str(root / "st-b"))]
    a, b = result["variants"]
    assert (a["latency_ms"], a["search_epe"], a["encoder_ratio"], a["decoder_ratio"]) == (39.3, 4.2, 1, 1)
    assert (b["latency_ms"], b["search_epe"], b["encoder_ratio"], b["decoder_ratio"]) == (47.8, 4.1, 1, 2)
    for v in (a, b):
        assert v["val_epe"] > 0 and v["constant_epe"] > 0 and v["ratio_to_constant"] == pytest.approx(
            v["val_epe"] / v["constant_epe"])
    table = err[err.index("name "):]
    assert table.split()[:9] == ["name", "E", "D", "latency", "ms", "search", "EPE", "val", "EPE"]
    row_a = table.splitlines()[1].split()
    assert row_a == ["st-a", "1", "1", "39.3", "4.200", f"{a['val_epe']:.3f}", f"{a['constant_epe']:.3f}",
                     f"{a['ratio_to_constant']:.2f}", str(root / "st-a")]

    # each variant started from its listed weights (st-a) or the seed's (st-b); the resumed one kept its first step
    assert json.loads((root / "st-a" / "summary.json").read_text())["init"] == {
        "path": str(study / "st-a.pth"), "sha256": file_digest(study / "st-a.pth")}
    summary_b = json.loads((root / "st-b" / "summary.json").read_text())
    assert summary_b["init"] is None and summary_b["global_steps"] == 4
    assert len((root / "st-b" / "metrics.csv").read_text().splitlines()) == 5  # header + one epoch per round, none twice

    finished = {name: (root / name / "final.pth").stat().st_mtime_ns for name in ("st-a", "st-b")}
    code, out, err = run_train(*command)
    assert code == 0 and [v["status"] for v in json.loads(out)["variants"]] == ["done", "done"]
    assert finished == {name: (root / name / "final.pth").stat().st_mtime_ns for name in ("st-a", "st-b")}


def test_the_best_spec_is_trained_too_unless_a_variant_is_its_network(tmp_path):
    study = _study(tmp_path)
    assert [v.name for v in load_front(study).variants] == ["st-a", "st-b"]
    manifest = _manifest()
    manifest["variants"].pop()
    (study / "variants.json").write_text(json.dumps(manifest))
    front = load_front(study)
    assert [(v.name, v.best, v.spec.content_hash) for v in front.variants] == [
        ("st-a", False, A.content_hash), ("st-best", True, B.content_hash)]
    assert front.variants[0].weights == study / "st-a.pth" and front.variants[1].weights is None


def _broken(manifest: dict, path: tuple, value: object) -> dict:
    node = manifest
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return manifest


_DELETE = object()


@pytest.mark.parametrize("path, value, message", [
    (("variants", 1, "spec"), "gone.yaml", "variants.json: variants[1].spec: {study}/gone.yaml: no such file"),
    (("variants", 0, "weights"), "gone.pth", "variants.json: variants[0].weights: {study}/gone.pth: no such file"),
    (("variants",), _DELETE, "variants.json: variants: missing"),
    (("variants", 1, "name"), 7, "variants.json: variants[1].name: expected a string, got 7"),
    (("variants", 1, "name"), "st-a", "variants.json: variants[1].name: 'st-a' would train into the run folder of "
                                      "variants[0].name"),
    (("variants", 1, "decoder_ratio"), 3, "variants.json: variants[1].decoder_ratio: 3, but {study}/st-b.yaml has "
                                          "decoder_ratio 2"),
    (("best", "latency_ms"), -1, "variants.json: best.latency_ms: must be > 0, got -1"),
])
def test_a_bad_manifest_is_one_line_naming_the_file_and_field(tmp_path, run_train, path, value, message):
    study = _study(tmp_path, _broken(_manifest(), path, value))
    code, _, err = run_train("--front", str(study), "--out", str(tmp_path / "runs"), *CLI_ARGS)
    assert code == 2 and err.count("\n") == 1, err
    assert err == f"error: {study}/" + message.format(study=study) + "\n"
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("key, value", [
    (("variants", 1, "spec"), "../../../../../../../../etc/hostname"),
    (("variants", 1, "spec"), "/etc/hostname"),
    (("variants", 0, "weights"), "../secret.pth"),
    (("best", "spec"), "link-out.yaml"),
])
def test_manifest_paths_outside_the_study_folder_are_refused_unread(tmp_path, run_train, key, value):
    secret = tmp_path / "secret.pth"
    secret.write_text("SECRET-CONTENT\n")
    study = _study(tmp_path, _broken(_manifest(), key, value))
    (study / "link-out.yaml").symlink_to(secret)
    code, out, err = run_train("--front", str(study), "--out", str(tmp_path / "runs"), *CLI_ARGS)
    field = ".".join(str(k) for k in key).replace(".1.", "[1].").replace(".0.", "[0].")
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"error: {study}/variants.json: {field}: {value!r} lies outside {study}"), err
    assert "SECRET" not in err + out and "localhost" not in err
    assert not (tmp_path / "runs").exists()


def test_a_missing_or_unreadable_manifest_is_one_line(tmp_path, run_train):
    code, _, err = run_train("--front", str(tmp_path), *CLI_ARGS)
    assert code == 2 and err == f"error: {tmp_path}: holds no variants.json (a study's export writes one beside the " \
                                "variants' spec files)\n"
    (tmp_path / "variants.json").write_text('{"study": "st",\n "variants": [}')
    with pytest.raises(SpecError, match=rf"^{tmp_path}/variants.json: not valid JSON \(line 2, column 15: "):
        load_front(tmp_path)


def test_weights_of_another_network_stop_the_front_before_anything_trains(tmp_path, run_train):
    study = _study(tmp_path)
    torch.manual_seed(0)
    fadnet_nas.save_checkpoint(study / "st-b.pth", fadnet_nas.build_model(A))  # st-a's network, listed for st-b
    manifest = _manifest()
    manifest["variants"][1]["weights"] = "st-b.pth"
    (study / "variants.json").write_text(json.dumps(manifest))
    code, _, err = run_train("--front", str(study), "--out", str(tmp_path / "runs"), *CLI_ARGS)
    assert code == 2 and err == (f"error: {study / 'st-b.pth'}: holds weights of spec 'st-a' ({A.content_hash}), "
                                 f"not of 'st-b' ({B.content_hash})\n")
    assert not (tmp_path / "runs" / "st-a").exists()


@pytest.mark.parametrize("extra, message", [
    (["--init", "w.pth"], "error: --init: not with --front; variants.json names the weights"),
    (["--spec", "fadnet-t"], "--spec: not allowed with argument --front"),
])
def test_front_excludes_spec_and_init(tmp_path, run_train, extra, message):
    study = _study(tmp_path)
    code, _, err = run_train("--front", str(study), *extra, *CLI_ARGS)
    assert code == 2 and message in err, err
