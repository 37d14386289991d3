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
nothing in the third.
"""

from __future__ import annotations

import time

import torch

from rfdnet.data.dataset import SceneDataset, collate
from rfdnet.fileio import write_text
from rfdnet.model.detector import decode_boxes
from rfdnet.model.losses import objectness_targets
from rfdnet.model.rfdnet import RfDNet, take_rows
from rfdnet.model.transformer import objectness_dropout
from rfdnet.weights import load_weights
from split_args import split_parser

BATCH = 4  # rooms per batch; a swapped input comes from another room of the same batch
COLUMNS = ("own points and feature", "another room's points", "another room's feature")


@torch.no_grad()
def measure(network: RfDNet, data: str, split: str, max_scenes: int, num_proposals: int
            ) -> tuple[list[float], int]:
    """-> (occupancy IoU per COLUMNS entry over the positive kept proposals, their number)."""
    config = network.config
    dataset = SceneDataset(data, split, config.data.num_points, augment=False,
                           mean_sizes=network.detector.mean_sizes.cpu().numpy(), num_queries=config.shape.num_queries)
    count = min(max_scenes, len(dataset))
    if count < 2:
        raise SystemExit(f"{data}: split {split!r} needs at least 2 rooms")
    inter, union, objects = [0] * len(COLUMNS), [0] * len(COLUMNS), 0
    for start in range(0, count, BATCH):
        batch = collate([dataset[i] for i in range(start, min(start + BATCH, count))])
        if len(batch["points"]) < 2:
            break  # a last batch of one room has no other room to swap with
        points = batch["points"][..., :3]
        out = network.detector(batch["points"])
        keep = objectness_dropout(torch.softmax(out["objectness_logits"], -1)[..., 1], num_proposals)
        boxes, features = take_rows(decode_boxes(out), keep), take_rows(out["proposal_features"].transpose(1, 2), keep)
        label, _, assignment = objectness_targets(take_rows(out["aggregated_xyz"], keep), batch["center_label"],
                                                  batch["box_label_mask"].float(), config.detector)
        b, p = keep.shape
        aligned = network.group_align(points, boxes)[0].reshape(b * p, -1, 3)
        features = features.reshape(b * p, -1)
        other = torch.roll(torch.arange(b * p), p)  # the same slot in the previous room
        queries = take_rows(batch["occupancy_points"], assignment).reshape(b * p, -1, 3)
        inside = (take_rows(batch["occupancies"], assignment) > 0.5).reshape(b * p, -1)
        positive = label.reshape(-1).bool()
        objects += int(positive.sum())
        for k, (pts, feats) in enumerate(((aligned, features), (aligned[other], features),
                                          (aligned, features[other]))):
            foreground = network.denoiser(pts).argmax(-1) == 1
            code = network.encoder(pts, feats, foreground)
            predicted = network.decoder(queries, code.new_zeros(b * p, config.shape.latent_dim), code) > 0
            inter[k] += int((predicted & inside)[positive].sum())
            union[k] += int((predicted | inside)[positive].sum())
    return [i / max(u, 1) for i, u in zip(inter, union)], objects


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
             "room's feature.", "",
             "| weights | proposals | " + " | ".join(COLUMNS) + " |", "|---|---:|" + "---:|" * len(COLUMNS)]
    for weights in args.weights:
        start = time.perf_counter()
        torch.manual_seed(0)
        ious, objects = measure(load_weights(weights), args.data, args.split, args.max_scenes, args.num_proposals)
        lines.append(f"| `{weights}` | {objects} | " + " | ".join(f"{v:.3f}" for v in ious) + " |")
        print(lines[-1], f"({time.perf_counter() - start:.0f} s)", flush=True)
    write_text(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
