"""What the shape code is made of: the proposal's points, or the detector's proposal feature?

    python benchmarks/shape_code_sources.py --weights W [--weights W2 ...] --data DIR [--split val]
        [--max-scenes 40] [--num-proposals 10] [--out docs/results/shape_code_sources.md]

The skip-propagation encoder reads each proposal's aligned cluster points and, concatenated to
every point, the detector's proposal feature (paper §3.3). On the kept proposals of each room (the
training path: the top --num-proposals by objectness, the same for every weights file, their assigned ground-truth shapes' stored occupancy
queries, eval mode, z = 0), the occupancy IoU of the decoder's predictions when the encoder is fed:
- both its own: what the network does;
- another room's points (the same slot of the previous batch row), its own feature;
- its own points, another room's feature.
A code that ignores its points loses nothing in the second column; one that ignores the feature,
nothing in the third. The last column: the mean Frobenius norm of group & align's learned ΔR over
the kept proposals, beside R^-1's sqrt(3) = 1.73; a ΔR far above that leaves the points in a frame
that no longer follows the box's heading.
"""

from __future__ import annotations

import dataclasses
import time

import torch

from rfdnet.data.dataset import SceneDataset, collate
from rfdnet.errors import InputError, run_script
from rfdnet.fileio import write_text
from rfdnet.model.rfdnet import RfDNet
from rfdnet.weights import load_weights
from split_args import split_parser

BATCH = 4  # rooms per batch; a swapped input comes from another room of the same batch
COLUMNS = ("own points and feature", "another room's points", "another room's feature")


@torch.no_grad()
def measure(network: RfDNet, data: str, split: str, max_scenes: int, num_proposals: int
            ) -> tuple[list[float], int, float]:
    """-> (occupancy IoU per COLUMNS entry over the positive kept proposals, their number, the mean
    Frobenius norm of ΔR over all kept proposals).

    Each column runs the network's own training-path forward in eval mode, with a hook on the
    encoder that swaps the points (and their foreground mask) or the features between rooms; the
    first also records group & align's ΔR.
    """
    network.config.shape = dataclasses.replace(network.config.shape, num_proposals=num_proposals)
    config = network.config
    dataset = SceneDataset(data, split, config.data.num_points, augment=False,
                           mean_sizes=network.detector.mean_sizes.cpu().numpy(), num_queries=config.shape.num_queries)
    count = min(max_scenes, len(dataset))
    if count < 2:
        raise InputError(f"{data}: split {split!r} needs at least 2 rooms")

    def previous_room(n: int) -> torch.Tensor:
        """Of the n = rooms x num_proposals kept proposals, the same slot in the previous room."""
        return torch.roll(torch.arange(n), num_proposals)

    def other_points(module, args):
        points, features, foreground = args
        other = previous_room(len(points))
        return points[other], features, foreground[other]

    def other_features(module, args):
        points, features, foreground = args
        return points, features[previous_room(len(points))], foreground

    delta_norms, correction = [], network.group_align.correction

    def keep_delta_norm(local: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        delta_rot, delta_center = correction(local)
        delta_norms.append(delta_rot.flatten(-2).norm(dim=-1).flatten())
        return delta_rot, delta_center

    inter, union, objects = [0] * len(COLUMNS), [0] * len(COLUMNS), 0
    for start in range(0, count, BATCH):
        batch = collate([dataset[i] for i in range(start, min(start + BATCH, count))])
        if len(batch["points"]) < 2:
            break  # a last batch of one room has no other room to swap with
        for k, hook in enumerate((None, other_points, other_features)):
            handle = network.encoder.register_forward_pre_hook(hook) if hook else None
            network.group_align.correction = correction if hook else keep_delta_norm
            out = network(batch["points"], batch)
            if handle:
                handle.remove()
            positive = out["shape_positive"].bool()
            predicted, inside = out["occupancy_logits"] > 0, out["occupancy_labels"] > 0.5
            inter[k] += int((predicted & inside)[positive].sum())
            union[k] += int((predicted | inside)[positive].sum())
        objects += int(positive.sum())
    del network.group_align.correction  # the class's method again
    return [i / max(u, 1) for i, u in zip(inter, union)], objects, torch.cat(delta_norms).mean().item()


def main() -> None:
    parser = split_parser(__doc__.splitlines()[0], max_scenes=40, out="docs/results/shape_code_sources.md")
    parser.add_argument("--num-proposals", type=int, default=10)
    args = parser.parse_args()
    command = "python benchmarks/shape_code_sources.py " + " ".join(
        [f"--weights {w}" for w in args.weights] + [f"--data {args.data} --split {args.split} "
                                                     f"--max-scenes {args.max_scenes} --num-proposals {args.num_proposals}"])
    lines = ["# What the shape code is made of", "", f"`{command}`", "",
             f"The first {args.max_scenes} rooms of the {args.split} split, in batches of {BATCH}; the top "
             f"{args.num_proposals} proposals of each room by objectness, the positive ones (near a ground-truth centre) scored. "
             "Occupancy IoU of the decoder (eval mode, z = 0) on each assigned ground-truth shape's stored "
             "queries, with the encoder fed its own points and feature, another room's points, or another "
             "room's feature. Last: the mean Frobenius norm of the learned ΔR (R^-1's: 1.73).", "",
             "| weights | proposals | " + " | ".join(COLUMNS) + " | ‖ΔR‖ |", "|---|---:|" + "---:|" * (len(COLUMNS) + 1)]
    for weights in args.weights:
        start = time.perf_counter()
        torch.manual_seed(0)
        ious, objects, delta = measure(load_weights(weights), args.data, args.split, args.max_scenes,
                                       args.num_proposals)
        lines.append(f"| `{weights}` | {objects} | " + " | ".join(f"{v:.3f}" for v in ious) + f" | {delta:.2f} |")
        print(lines[-1], f"({time.perf_counter() - start:.0f} s)", flush=True)
    write_text(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
