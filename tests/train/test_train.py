import dataclasses
import json
import random
import shutil

import numpy as np
import pytest
import torch
import yaml
from torch import nn

from rfdnet.classes import REFERENCE_MEAN_SIZES
from rfdnet.cli import main
from rfdnet.config import config_to_dict, load_config
from rfdnet.errors import InputError
from rfdnet.train import Stage, train
from rfdnet.train.checkpoint import (
    capture_rng_state, load_checkpoint, restore_rng_state, restore_training_state, save_checkpoint,
)
from rfdnet.train.metrics_log import append_record, plot_curves, read_records, truncate_records
from tests.conftest import train_config, write_train_root

pytestmark = pytest.mark.usefixtures("one_thread")

@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return write_train_root(tmp_path_factory.mktemp("data"))


def _assert_same_tensors(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def _train_records(run_dir):
    return [{k: r[k] for k in ("epoch", "step", "lr", "train")} for r in read_records(run_dir / "metrics.jsonl")]


def test_resume_continues_bitwise_exactly(data_root, tmp_path):
    # 4 epochs x 2 steps straight, against 2 epochs + resume + 2 epochs. The lr halves after epoch 3
    # and augmentation is on, so the schedule, the data order and every RNG cross the resume; the
    # first half also validates more often, which must not touch the training's random streams.
    straight = train(train_config(epochs=4, lr_step_epochs=3), "detection", data_root, tmp_path / "straight",
                     device="cpu")
    split = tmp_path / "split"
    first = train(train_config(epochs=2, val_every=1, lr_step_epochs=3), "detection", data_root, split, device="cpu")
    assert first.global_step == 4
    # A crash after logging epoch 3 but before its checkpoint: the resumed run redoes and relogs it.
    append_record(split / "metrics.jsonl", {"epoch": 3, "step": 6, "lr": 1.0, "seconds": 0.0, "train": {}})
    resumed = train(train_config(epochs=4, lr_step_epochs=3), "detection", data_root, split, resume=True, device="cpu")
    assert straight.global_step == resumed.global_step == 8 and resumed.epoch == 4

    _assert_same_tensors(straight.model.state_dict(), resumed.model.state_dict())
    a, b = (load_checkpoint(run / "last.pt") for run in (tmp_path / "straight", split))
    for state_a, state_b in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values(), strict=True):
        _assert_same_tensors(state_a, state_b)
    assert a["scheduler"] == b["scheduler"]
    assert _train_records(tmp_path / "straight") == _train_records(split)

    halfway = dict(first.model.named_parameters())
    assert any(not torch.equal(p, halfway[name]) for name, p in resumed.model.named_parameters())


@pytest.fixture(scope="module")
def finished_run(data_root, tmp_path_factory):
    """A run of 3 epochs, validated after epochs 2 and 3; tests that change it work on a copy."""
    run = tmp_path_factory.mktemp("finished") / "run"
    return run, train(train_config(epochs=3, val_every=2), "detection", data_root, run, device="cpu")


def test_run_directory_files(finished_run):
    run, result = finished_run
    records = read_records(run / "metrics.jsonl")
    assert [r["epoch"] for r in records] == [1, 2, 3]
    assert [r["step"] for r in records] == [2, 4, 6]
    assert [r["lr"] for r in records] == pytest.approx([1e-3, 5e-4, 2.5e-4])
    assert ["val" in r for r in records] == [False, True, True]  # every 2 epochs, and the last
    for r in records:
        assert {"total", "vote", "objectness", "center"} <= set(r["train"]) and r["seconds"] > 0
    for mode in ("voc07", "area"):
        assert 0.0 <= records[-1]["val"][mode]["mAP@0.5"] <= records[-1]["val"][mode]["mAP@0.25"] <= 1.0
    best_epoch = 2 if records[1]["val"]["voc07"]["mAP@0.5"] >= records[2]["val"]["voc07"]["mAP@0.5"] else 3
    assert result.best_map == max(r["val"]["voc07"]["mAP@0.5"] for r in records[1:])

    last, best = load_checkpoint(run / "last.pt"), load_checkpoint(run / "best.pt")
    assert last["epoch"] == 3 and best["epoch"] == best_epoch and last["global_step"] == 6
    assert last["stage"] == "detection" and last["config"] == config_to_dict(train_config(epochs=3, val_every=2))
    np.testing.assert_array_equal(last["mean_sizes"].numpy(), result.model.mean_sizes.numpy())
    assert load_config(run / "config.yaml") == train_config(epochs=3, val_every=2)
    assert (run / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(run.glob(".*tmp*")), "temporary files left behind"


def test_refuses_to_overwrite_and_force_starts_over(data_root, finished_run, tmp_path):
    run = shutil.copytree(finished_run[0], tmp_path / "run")
    with pytest.raises(InputError, match="--resume .* --force"):
        train(train_config(epochs=1), "detection", data_root, run, device="cpu")
    result = train(train_config(epochs=1, seed=1), "detection", data_root, run, force=True, device="cpu")
    assert result.global_step == 2 and len(read_records(run / "metrics.jsonl")) == 1
    assert load_checkpoint(run / "last.pt")["config"]["train"]["seed"] == 1


def test_bad_inputs_are_input_errors(data_root, tmp_path, monkeypatch):
    with pytest.raises(InputError, match="no such data directory"):
        train(train_config(), "detection", tmp_path / "missing", tmp_path / "run")
    with pytest.raises(InputError, match="not a dataset root"):
        train(train_config(), "detection", tmp_path, tmp_path / "run")
    with pytest.raises(InputError, match="no last.pt to resume"):
        train(train_config(), "detection", data_root, tmp_path / "run", resume=True)
    for stage in ("completion", "joint"):
        with pytest.raises(InputError, match=f"stage {stage} starts from trained weights: pass --init"):
            train(train_config(), stage, data_root, tmp_path / "run")
        with pytest.raises(InputError, match="no such checkpoint"):
            train(train_config(), stage, data_root, tmp_path / "run", init=tmp_path / "none.pt")
    det = tmp_path / "det.pt"
    det.write_bytes(b"")
    with pytest.raises(InputError, match="pass --init too"):
        train(train_config(), "detection", data_root, tmp_path / "run", init_detector=det)
    with pytest.raises(InputError, match="set shape.box_refinement: true"):
        train(train_config(), "refine", data_root, tmp_path / "run", init=det)
    refining = dataclasses.replace(train_config(), shape=dataclasses.replace(train_config().shape, box_refinement=True))
    with pytest.raises(InputError, match="the refine stage trains the box refiner"):
        train(refining, "refine", data_root, tmp_path / "run", init=det, init_detector=det)
    with pytest.raises(InputError, match="unknown stage"):
        Stage.parse("pretrain")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA is not available"):
            train(train_config(), "detection", data_root, tmp_path / "run", device="cuda")
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "0")
    with pytest.raises(InputError, match="batch_size 3 does not split over 2 processes"):
        train(train_config(batch_size=3), "detection", data_root, tmp_path / "run", device="cpu")


def test_resume_refuses_a_different_config(data_root, finished_run, tmp_path):
    run = shutil.copytree(finished_run[0], tmp_path / "run")
    with pytest.raises(InputError, match=r"different config \(data.num_points, train.lr_pretrain\)"):
        config = train_config(epochs=4, val_every=2, lr_pretrain=0.01)
        config.data.num_points = 2048
        train(config, "detection", data_root, run, resume=True, device="cpu")
    # Nothing to do when the run already has its epochs; it returns where it stopped.
    done = train(train_config(epochs=3, val_every=2), "detection", data_root, run, resume=True, device="cpu")
    assert done.epoch == 3 and done.global_step == 6
    assert done.best_map == finished_run[1].best_map


def test_cli_train(data_root, tmp_path, capsys):
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(config_to_dict(train_config(epochs=1, val_every=1))))
    run = tmp_path / "run"
    args = ["train", "--config", str(config), "--stage", "detection", "--data", str(data_root), "--out", str(run),
            "--device", "cpu"]
    assert main(args) == 0
    assert "trained 1 epochs (2 steps)" in capsys.readouterr().out
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rfdnet train: error:") and "--force" in err and "\n" not in err
    assert main(args + ["--resume"]) == 0
    assert main(args[:2] + [str(tmp_path / "none.yaml")] + args[3:]) == 2
    assert "no such config file" in capsys.readouterr().err
    assert main(args[:4] + ["completion"] + args[5:]) == 2
    assert "pass --init" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(args + ["--resume", "--force"])
    assert exit_info.value.code == 2


class _StandIn(nn.Module):
    def __init__(self):
        super().__init__()
        self.layer = nn.Linear(4, 3)
        self.norm = nn.BatchNorm1d(3)

    def forward(self, x):
        return self.norm(self.layer(x))


def _stand_in_step(model, optimizer, scheduler):
    x = torch.randn(8, 4)
    loss = model(x).square().mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    scheduler.step()


def test_checkpoint_round_trip_with_a_stand_in_module(tmp_path):
    torch.manual_seed(0)
    model = _StandIn()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=2, gamma=0.5)
    generator = torch.Generator().manual_seed(7)
    for _ in range(3):
        _stand_in_step(model, optimizer, scheduler)
    save_checkpoint(tmp_path / "c.pt", model=model, optimizer=optimizer, scheduler=scheduler, epoch=3, global_step=3,
                    best_map=None, stage="detection", config={"train": {"seed": 0}}, mean_sizes=REFERENCE_MEAN_SIZES,
                    loader_generator=generator)
    _stand_in_step(model, optimizer, scheduler)
    expected = (model.state_dict(), random.random(), np.random.rand(), torch.rand(2), torch.rand(2, generator=generator))

    other = _StandIn()
    other_optimizer = torch.optim.Adam(other.parameters(), lr=1e-2)
    other_scheduler = torch.optim.lr_scheduler.StepLR(other_optimizer, step_size=2, gamma=0.5)
    other_generator = torch.Generator().manual_seed(99)
    random.seed(5)
    np.random.seed(5)
    torch.manual_seed(5)
    checkpoint = load_checkpoint(tmp_path / "c.pt")  # weights_only=True inside
    assert checkpoint["epoch"] == 3 and checkpoint["best_map"] is None
    restore_training_state(checkpoint, model=other, optimizer=other_optimizer, scheduler=other_scheduler,
                           loader_generator=other_generator)
    assert other_scheduler.last_epoch == 3 and other_optimizer.param_groups[0]["lr"] == pytest.approx(5e-3)
    _stand_in_step(other, other_optimizer, other_scheduler)
    _assert_same_tensors(other.state_dict(), expected[0])
    assert (random.random(), np.random.rand()) == expected[1:3]
    assert torch.equal(torch.rand(2), expected[3]) and torch.equal(torch.rand(2, generator=other_generator), expected[4])


def test_rng_state_survives_weights_only_load(tmp_path):
    generator = torch.Generator().manual_seed(3)
    np.random.normal()  # leaves a cached gaussian in numpy's legacy state
    state = capture_rng_state(generator)
    with open(tmp_path / "rng.pt", "wb") as f:
        torch.save(state, f)
    draws = (random.getrandbits(64), np.random.normal(), torch.randint(0, 1 << 30, (3,)))
    restore_rng_state(torch.load(tmp_path / "rng.pt", weights_only=True), generator)
    assert (random.getrandbits(64), np.random.normal()) == draws[:2]
    assert torch.equal(torch.randint(0, 1 << 30, (3,)), draws[2])


def test_unreadable_checkpoint_is_an_input_error(tmp_path):
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "bad.pt")
    with pytest.raises(InputError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def test_metrics_log_truncates_and_plots(tmp_path):
    path = tmp_path / "metrics.jsonl"
    val = {mode: {"mAP@0.25": 0.5, "mAP@0.5": 0.25} for mode in ("voc07", "area")}
    for epoch in range(1, 5):
        append_record(path, {"epoch": epoch, "step": 2 * epoch, "lr": 1e-3, "seconds": 1.0,
                             "train": {"total": 1.0 / epoch, "vote": 0.5}} | ({"val": val} if epoch % 2 == 0 else {}))
    truncate_records(path, 3)
    records = read_records(path)
    assert [r["epoch"] for r in records] == [1, 2, 3] and records[1]["val"] == val
    assert all(json.loads(line) for line in path.read_text().splitlines())
    plot_curves(records, tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 10_000


def test_init_detector_replaces_only_the_detector_weights():
    from rfdnet.train.trainer import _replace_detector

    shape_run = {"model": {"detector.w": torch.zeros(2), "decoder.w": torch.ones(3)}, "mean_sizes": torch.zeros(8, 3)}
    detection_run = {"model": {"w": torch.full((2,), 5.0)}, "mean_sizes": torch.ones(8, 3)}
    merged = _replace_detector(shape_run, detection_run, "det.pt")
    assert set(merged["model"]) == {"detector.w", "decoder.w"}
    assert torch.equal(merged["model"]["detector.w"], torch.full((2,), 5.0))
    assert torch.equal(merged["model"]["decoder.w"], torch.ones(3))
    assert torch.equal(merged["mean_sizes"], torch.ones(8, 3))  # the size clusters travel with the detector
    # A whole RfD-Net as the detector source gives its detector part.
    other_shape_run = {"model": {"detector.w": torch.full((2,), 7.0), "decoder.w": torch.zeros(3)},
                       "mean_sizes": torch.ones(8, 3)}
    assert torch.equal(_replace_detector(shape_run, other_shape_run, "x")["model"]["detector.w"], torch.full((2,), 7.0))
    with pytest.raises(InputError, match="needs an --init with a shape branch"):
        _replace_detector(detection_run, detection_run, "det.pt")
    with pytest.raises(InputError, match="holds no detector weights"):
        _replace_detector(shape_run, {"model": {"decoder.w": torch.ones(3)}, "mean_sizes": None}, "shape.pt")


def test_a_shape_stage_starts_alike_from_a_detection_run_or_its_weights_file(tmp_path):
    """export-weights of a detection run holds an untrained shape branch: a shape stage started from
    that file trains its own, as from the run's last.pt, even where its shape branch is built
    otherwise (skip propagation c1 has no point encoder to load)."""
    from rfdnet.train.checkpoint import export_checkpoint
    from tests.conftest import tiny_shape, write_rooms

    data_root = tmp_path / "rooms"
    write_rooms(data_root, ["room", "room2"], ["train", "val"])
    base = train_config(epochs=1, val_every=1)
    detection = train(base, "detection", data_root, tmp_path / "det", device="cpu")
    export_checkpoint(detection.run_dir / "last.pt", tmp_path / "det.safetensors")
    shape = dataclasses.replace(base, shape=tiny_shape(skip_propagation="features"))
    results = [train(shape, "joint", data_root, tmp_path / name, device="cpu", init=init)
               for name, init in (("from-pt", detection.run_dir / "last.pt"), ("from-file", tmp_path / "det.safetensors"))]
    _assert_same_tensors(*(dict(r.model.state_dict()) for r in results))
