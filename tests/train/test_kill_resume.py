"""Work killed with SIGKILL and started again ends where an uninterrupted run ends, file for file.

Each run is a real `rfdnet` process. A small driver stalls it at a chosen point (after an optimizer
step, or halfway through writing a checkpoint) and touches a marker file; the test then kills it
with SIGKILL, as the kernel's OOM killer or a lost machine would, and starts the command again.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from rfdnet.config import save_config
from rfdnet.train.checkpoint import load_checkpoint
from rfdnet.train.metrics_log import read_records
from tests.conftest import train_config, write_train_root

# Runs `rfdnet` with one thread (the same arithmetic in every process); STALL_STEP=n stalls after
# the n-th optimizer step, STALL_SAVE=n halfway through writing the n-th checkpoint, STALL_COPY=n
# before the n-th copy of a checkpoint to best.pt (counted from the process's start).
DRIVER = r"""
import io, os, sys, time
from pathlib import Path
import torch
torch.set_num_threads(1)
import rfdnet.train.trainer as trainer
from rfdnet.cli import main

def stall():
    Path(os.environ["STALL_MARKER"]).touch()
    time.sleep(600)

steps, saves, copies = [0], [0], [0]
real_step, real_save, real_copy = trainer.train_step, torch.save, trainer.shutil.copyfile

def train_step(*args, **kwargs):
    terms = real_step(*args, **kwargs)
    steps[0] += 1
    if steps[0] == int(os.environ.get("STALL_STEP", 0)):
        stall()
    return terms

def save(obj, f, *args, **kwargs):
    saves[0] += 1
    if saves[0] == int(os.environ.get("STALL_SAVE", 0)):
        buffer = io.BytesIO()
        real_save(obj, buffer)
        Path(f).write_bytes(buffer.getvalue()[: len(buffer.getvalue()) // 2])
        stall()
    return real_save(obj, f, *args, **kwargs)

def copyfile(*args, **kwargs):
    copies[0] += 1
    if copies[0] == int(os.environ.get("STALL_COPY", 0)):
        stall()
    return real_copy(*args, **kwargs)

trainer.train_step, torch.save, trainer.shutil.copyfile = train_step, save, copyfile
sys.exit(main(sys.argv[1:]))
"""


def run(args: list[str], tmp_path: Path, **stall: int) -> int | None:
    """`rfdnet ARGS` in a fresh process; with a stall point, SIGKILLed there -> its exit code (None: killed)."""
    marker = tmp_path / "stalled"
    marker.unlink(missing_ok=True)
    env = os.environ | {"STALL_MARKER": str(marker)} | {k.upper(): str(v) for k, v in stall.items()}
    process = subprocess.Popen([sys.executable, "-c", DRIVER, *args], env=env, cwd=Path(__file__).resolve().parents[2],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while stall and not marker.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    if stall and marker.exists():
        process.send_signal(signal.SIGKILL)
        process.wait()
        return None
    _, err = process.communicate(timeout=300)
    assert process.returncode == 0, err.decode()
    return process.returncode


def _tensors_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _same_run(a: Path, b: Path) -> None:
    """Two run folders hold the same files, the same weights, optimizer moments and records."""
    assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())
    for name in ("last.pt", "best.pt"):
        ca, cb = load_checkpoint(a / name), load_checkpoint(b / name)
        assert _tensors_equal(ca["model"], cb["model"]), name
        for sa, sb in zip(ca["optimizer"]["state"].values(), cb["optimizer"]["state"].values(), strict=True):
            assert _tensors_equal(sa, sb), name
        assert (ca["epoch"], ca["global_step"], ca["best_map"]) == (cb["epoch"], cb["global_step"], cb["best_map"])
    strip = [{k: r[k] for k in r if k != "seconds"} for r in read_records(a / "metrics.jsonl")]
    assert strip == [{k: r[k] for k in r if k != "seconds"} for r in read_records(b / "metrics.jsonl")]


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("kill")
    data = write_train_root(root / "data")
    save_config(root / "tiny.yaml", train_config(epochs=4, val_every=1, lr_step_epochs=3))
    return root, data


def _train_args(root: Path, data: Path, out: Path, resume: bool = False) -> list[str]:
    return ["train", "--config", str(root / "tiny.yaml"), "--stage", "detection", "--data", str(data),
            "--out", str(out), "--device", "cpu"] + (["--resume"] if resume else [])


def test_a_training_run_killed_again_and_again_ends_with_the_same_weights(setup, tmp_path):
    """4 epochs of 2 steps, validated every epoch. Killed before its first checkpoint, before
    copying the first to best.pt, halfway through writing epoch 2's, and in the middle of epoch 2;
    each time started again as a user would: --resume where a checkpoint survived, else from scratch."""
    root, data = setup
    run(_train_args(root, data, root / "straight"), tmp_path)
    killed = tmp_path / "killed"
    for stall in ({"stall_step": 1}, {"stall_copy": 1}, {"stall_save": 2}, {"stall_step": 2}):
        assert run(_train_args(root, data, killed, resume=(killed / "last.pt").exists()), tmp_path, **stall) is None
    assert load_checkpoint(killed / "last.pt")["epoch"] == 1
    run(_train_args(root, data, killed, resume=True), tmp_path)
    _same_run(root / "straight", killed)


def test_a_killed_synth_run_writes_the_same_bytes_when_run_again(tmp_path):
    args = ["synth", "--scenes", "3", "--seed", "11", "--points", "4000"]
    run(args + ["--out", str(tmp_path / "straight")], tmp_path)
    process = subprocess.Popen([sys.executable, "-m", "rfdnet.cli", *args, "--out", str(tmp_path / "killed")],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    scenes = tmp_path / "killed" / "scenes"
    deadline = time.monotonic() + 120
    while not (scenes.is_dir() and any(scenes.glob("*.npz"))) and time.monotonic() < deadline:
        time.sleep(0.01)
    process.send_signal(signal.SIGKILL)
    process.wait()
    run(args + ["--out", str(tmp_path / "killed")], tmp_path)
    files = sorted(p.relative_to(tmp_path / "straight") for p in (tmp_path / "straight").rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "killed") for p in (tmp_path / "killed").rglob("*") if p.is_file())
    for name in files:
        assert (tmp_path / "straight" / name).read_bytes() == (tmp_path / "killed" / name).read_bytes(), name
