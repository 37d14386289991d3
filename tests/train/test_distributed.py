import os
import socket

import torch
import torch.multiprocessing as mp

from rfdnet.train import train
from rfdnet.train.checkpoint import load_checkpoint
from rfdnet.train.metrics_log import read_records
from tests.conftest import train_config, write_train_root

WORLD_SIZE = 2


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, port: int, data_root: str, run_dir: str, out_dir: str) -> None:
    # What torchrun sets for each process.
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(WORLD_SIZE), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    torch.set_num_threads(1)
    result = train(train_config(epochs=2, batch_size=2, val_every=1), "detection", data_root, run_dir, device="cpu")
    parameters = {name: p.detach().clone() for name, p in result.model.named_parameters()}
    torch.save({"parameters": parameters, "step": result.global_step, "best_map": result.best_map},
               os.path.join(out_dir, f"rank{rank}.pt"))


def test_two_cpu_processes_train_to_identical_weights(tmp_path):
    # 4 train scenes, global batch 2 = 1 per rank: 2 steps per epoch on each rank.
    data_root = write_train_root(tmp_path / "data", num_train=4, num_val=3)
    run_dir, out_dir = tmp_path / "run", tmp_path / "out"
    out_dir.mkdir()
    mp.spawn(_worker, args=(_free_port(), str(data_root), str(run_dir), str(out_dir)), nprocs=WORLD_SIZE, join=True)

    ranks = [torch.load(out_dir / f"rank{r}.pt", weights_only=True) for r in range(WORLD_SIZE)]
    assert ranks[0]["parameters"].keys() == ranks[1]["parameters"].keys()
    for name, value in ranks[0]["parameters"].items():
        assert torch.equal(value, ranks[1]["parameters"][name]), name
    assert ranks[0]["step"] == ranks[1]["step"] == 4
    assert ranks[0]["best_map"] == ranks[1]["best_map"] is not None  # val mAP shared from rank 0

    # Rank 0 wrote the run; its checkpoint holds the weights every rank trained to.
    checkpoint = load_checkpoint(run_dir / "last.pt")
    assert checkpoint["epoch"] == 2 and checkpoint["global_step"] == 4
    for name, value in ranks[0]["parameters"].items():
        assert torch.equal(checkpoint["model"][name], value), name
    assert [r["epoch"] for r in read_records(run_dir / "metrics.jsonl")] == [1, 2]
    assert sorted(p.name for p in run_dir.iterdir()) == [
        "best.pt", "config.yaml", "curves.png", "last.pt", "metrics.jsonl",
    ]
