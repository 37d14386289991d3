"""Training: stages, the trainer loop, checkpoints with exact resume, metrics, DDP."""

from rfdnet.train.trainer import Stage, TrainResult, train

__all__ = ["Stage", "TrainResult", "train"]
