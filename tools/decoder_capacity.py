"""How well can the shape branch's encoder and decoder fit the shapes, given the points an oracle gives?

    python tools/decoder_capacity.py --data DIR [--runs partial:128,partial:256,jittered:128,complete:128]
        [--steps 1000] [--batch 16] [--max-scenes 480] [--out runs/decoder_capacity.md]
        [--save ORACLE.pt [--force]]

RfD-Net's shape branch sees each object through its detection: the cluster points in the proposal's
box frame (group & align), the denoiser's foreground mask and the detector's proposal feature. This
benchmark leaves the detector out. It trains a fresh ResNet-PointNet encoder (`SkipPropagationEncoder`,
no proposal feature) and occupancy decoder (`OccupancyDecoder`, z = 0, no latent encoder) on the
training split's ground-truth objects, fed one of
- partial: the scan points of each object, by its instance labels, in its ground-truth box frame
  (what skip propagation would read with a perfect box and a perfect denoiser);
- jittered: the same points in the frame of a perturbed box (centre moved by N(0, 0.06) of the size
  per axis, sizes scaled by exp N(0, 0.1), heading turned by N(0, 5 degrees)), while the queries
  stay in the ground-truth frame: what the network faces when a detected box frames the points;
- complete: points on its whole surface (the stored surface samples);
and reports the occupancy IoU at logit 0 on the validation split's objects, on the training
queries' distribution (half inside, half outside), as training goes. Same optimiser (Adam), rate and
queries per object for every run (`--runs`, inputs:decoder width); only the decoder width and the
inputs change. `--save` keeps the trained encoder and decoder of a single run, which
tools/oracle_shape_init.py puts into a network.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn.functional as F

from rfdnet.data.dataset import occupancy_targets, sample_indices
from rfdnet.data.scene import load_scene, load_shape, read_split, scene_path
from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.fileio import atomic_path, check_output_file, write_text
from rfdnet.geometry.boxes import iou_3d
from rfdnet.geometry.transforms import rotz, scene_to_canonical
from rfdnet.model.shape import OccupancyDecoder, SkipPropagationEncoder

MIN_POINTS = 16  # objects seen by fewer scan points are left out, as a detector would miss them
INPUTS = ("partial", "jittered", "complete")
LATENT_DIM = 32  # the paper's; z stays 0 here, so only the decoder's shape of fc_z depends on it


def jitter_box(box: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A perturbed copy of box (7,): see the module docstring for the noise."""
    out = box.astype(np.float64).copy()
    out[:3] += rotz(box[6]) @ (rng.normal(0.0, 0.06, 3) * box[3:6])  # drawn in the box's own axes
    out[3:6] *= np.exp(rng.normal(0.0, 0.1, 3))
    out[6] += np.radians(rng.normal(0.0, 5.0))
    return out


def load_objects(root: str, split: str, max_scenes: int, inputs: str, num_points: int, num_queries: int,
                 rng: np.random.Generator) -> dict[str, torch.Tensor]:
    """Every object of the split's first max_scenes rooms with at least MIN_POINTS scan points.

    -> {"points" (O, num_points, 3) encoder input in the canonical frame, "queries" (O, Q, 3) and
    "labels" (O, Q) all stored occupancy samples, "balanced" (O, num_queries, 3) with
    "balanced_labels" (O, num_queries): one fixed draw of half inside, half outside; "box_iou" (O,)
    the 3D IoU of the box that frames the points with the ground-truth one}.
    """
    points, queries, labels, balanced, balanced_labels, box_iou = [], [], [], [], [], []
    for scene_id in read_split(root, split)[:max_scenes]:
        scene = load_scene(scene_path(root, scene_id))
        for k, shape_id in enumerate(scene.shape_ids):
            scan = scene.points[scene.instance_ids == k]
            if len(scan) < MIN_POINTS:
                continue
            samples = load_shape(root, shape_id)
            frame = jitter_box(scene.boxes[k], rng) if inputs == "jittered" else scene.boxes[k]
            box_iou.append(float(iou_3d(frame[None], scene.boxes[k][None].astype(np.float64))[0, 0]))
            source = samples.surface if inputs == "complete" else scene_to_canonical(scan, frame)
            points.append(source[sample_indices(len(source), num_points, rng)].astype(np.float32))
            queries.append(samples.points.astype(np.float32))
            labels.append(samples.occupancies)
            q, o = occupancy_targets(samples, num_queries, rng)
            balanced.append(q)
            balanced_labels.append(o)
    if not points:
        raise InputError(f"{root}: no object of split {split!r} has {MIN_POINTS} scan points")
    return {"points": torch.from_numpy(np.stack(points)), "queries": torch.from_numpy(np.stack(queries)),
            "labels": torch.from_numpy(np.stack(labels)), "balanced": torch.from_numpy(np.stack(balanced)),
            "balanced_labels": torch.from_numpy(np.stack(balanced_labels)), "box_iou": torch.tensor(box_iou)}


def balanced_batch(objects: dict[str, torch.Tensor], index: torch.Tensor, num_queries: int,
                   generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Fresh training queries, half inside and half outside, for objects `index` (B,) -> (B, T, 3), (B, T)."""
    labels = objects["labels"][index]
    half = num_queries // 2
    # Random keys: inside samples first in one draw, outside in the other (a degenerate shape keeps
    # whatever it has, as occupancy_targets does).
    keys = torch.rand(labels.shape, generator=generator)
    inside = torch.topk(keys + labels.float(), half, dim=1).indices
    outside = torch.topk(keys + (~labels).float(), num_queries - half, dim=1).indices
    pick = torch.cat([inside, outside], dim=1)
    return objects["queries"][index].gather(1, pick.unsqueeze(-1).expand(-1, -1, 3)), labels.gather(1, pick).float()


@torch.no_grad()
def pooled_occupancy_iou(encoder: SkipPropagationEncoder, decoder: OccupancyDecoder,
                         objects: dict[str, torch.Tensor], batch: int) -> float:
    """Occupancy IoU at logit 0, intersections and unions summed over the objects (not a mean of
    per-object IoUs), over the objects' fixed balanced queries, eval mode, z = 0."""
    encoder.eval(), decoder.eval()
    inter = union = 0
    for lo in range(0, len(objects["points"]), batch):
        pts = objects["points"][lo:lo + batch]
        code = encoder(pts, pts.new_zeros(len(pts), 0), None)
        z = code.new_zeros(len(pts), decoder.latent_dim)
        predicted = decoder(objects["balanced"][lo:lo + batch], z, code) > 0
        inside = objects["balanced_labels"][lo:lo + batch] > 0.5
        inter += int((predicted & inside).sum())
        union += int((predicted | inside).sum())
    encoder.train(), decoder.train()
    return inter / max(union, 1)


def train_one(train: dict[str, torch.Tensor], val: dict[str, torch.Tensor], width: int, args: argparse.Namespace
              ) -> tuple[list[tuple[int, float]], float, float, dict[str, dict[str, torch.Tensor]]]:
    """-> ([(step, val IoU)], training-set IoU at the end, seconds, {"encoder", "decoder": state dicts})."""
    torch.manual_seed(args.seed)
    encoder = SkipPropagationEncoder(0, args.code_dim, args.encoder_hidden)
    decoder = OccupancyDecoder(args.code_dim, LATENT_DIM, width)
    optimizer = torch.optim.Adam([*encoder.parameters(), *decoder.parameters()], lr=args.lr)
    # Halved every --lr-step steps, as the paper halves its rate every 80 epochs; 0 keeps it constant.
    schedule = torch.optim.lr_scheduler.StepLR(optimizer, args.lr_step or args.steps + 1, gamma=0.5)
    generator = torch.Generator().manual_seed(args.seed)
    curve, start = [], time.perf_counter()
    for step in range(1, args.steps + 1):
        index = torch.randint(len(train["points"]), (args.batch,), generator=generator)
        queries, labels = balanced_batch(train, index, args.num_queries, generator)
        pts = train["points"][index]
        code = encoder(pts, pts.new_zeros(len(pts), 0), None)
        logits = decoder(queries, code.new_zeros(len(pts), decoder.latent_dim), code)
        loss = F.binary_cross_entropy_with_logits(logits, labels)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        if step % args.eval_every == 0 or step == args.steps:
            curve.append((step, pooled_occupancy_iou(encoder, decoder, val, args.batch)))
            print(f"  width {width} step {step}: loss {loss.item():.4f}, val IoU {curve[-1][1]:.3f}", flush=True)
    seen = {name: value[: len(val["points"])] for name, value in train.items()}
    return (curve, pooled_occupancy_iou(encoder, decoder, seen, args.batch), time.perf_counter() - start,
            {"encoder": encoder.state_dict(), "decoder": decoder.state_dict()})


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--runs", default="partial:128,partial:256,jittered:128,complete:128",
                        help="inputs:decoder width pairs, comma-separated; inputs: " + ", ".join(INPUTS))
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--eval-every", type=int, default=250)
    parser.add_argument("--batch", type=int, default=16, help="objects per step")
    parser.add_argument("--num-queries", type=int, default=512)
    parser.add_argument("--num-points", type=int, default=512, help="encoder input points per object")
    parser.add_argument("--code-dim", type=int, default=256)
    parser.add_argument("--encoder-hidden", type=int, default=128)
    parser.add_argument("--lr", type=float, default=5e-4)
    parser.add_argument("--lr-step", type=int, default=0, help="halve the rate every this many steps (0: never)")
    parser.add_argument("--max-scenes", type=int, default=480, help="training rooms (validation: a quarter)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/decoder_capacity.md")
    parser.add_argument("--save", help="write the trained encoder and decoder here (torch.save; one run only), "
                                       "e.g. for tools/oracle_shape_init.py")
    parser.add_argument("--force", action="store_true", help="overwrite --save")
    args = parser.parse_args()
    try:
        runs = [(source, int(width)) for source, width in (run.split(":") for run in args.runs.split(","))]
    except ValueError:
        raise InputError(f"--runs: expected inputs:width pairs such as partial:128, got {args.runs!r}") from None
    if any(source not in INPUTS for source, _ in runs):
        raise InputError(f"--runs: inputs must be one of {', '.join(INPUTS)}, got {args.runs!r}")
    if args.save is not None:
        if len(runs) != 1:
            raise InputError(f"--save keeps one run's weights: got {len(runs)} runs")
        check_output_file(args.save, args.force)

    command = "python tools/decoder_capacity.py " + " ".join(
        f"--{name.replace('_', '-')} {value}" for name, value in vars(args).items() if name not in ("out", "save", "force"))
    header = ["# Encoder and decoder on oracle inputs", "", f"`{command}`", "",
              f"Encoder hidden {args.encoder_hidden}, code {args.code_dim}, {args.num_points} input points per object, "
              f"{args.batch} objects x {args.num_queries} queries per step, Adam at {args.lr}"
              + (f", halved every {args.lr_step} steps" if args.lr_step else "") + ". Validation occupancy "
              "IoU (logit 0, one fixed balanced draw of queries per object) by training step; the last column: "
              "the same on as many training objects.", ""]
    # One input set in memory at a time (about 1 GB of stored queries for 480 rooms).
    rows, loaded = [], {}
    for source, width in runs:
        if source not in loaded:
            rng = np.random.default_rng(args.seed)
            loaded = {source: (load_objects(args.data, "train", args.max_scenes, source, args.num_points,
                                            args.num_queries, rng),
                               load_objects(args.data, "val", max(args.max_scenes // 4, 1), source, args.num_points,
                                            args.num_queries, rng))}
        train, val = loaded[source]
        print(f"{source}: {len(train['points'])} training objects, {len(val['points'])} validation objects", flush=True)
        curve, seen_iou, seconds, state = train_one(train, val, width, args)
        if args.save is not None:
            with atomic_path(args.save) as tmp:
                torch.save({**state, "inputs": source, "width": width, "code_dim": args.code_dim,
                            "encoder_hidden": args.encoder_hidden}, tmp)
        rows.append(f"| {source} | {val['box_iou'].mean():.2f} | {width} | {len(train['points'])} / {len(val['points'])} | "
                    + " | ".join(f"{v:.3f}" for _, v in curve) + f" | {seen_iou:.3f} | {seconds:.0f} |")
        # The table so far, so that a long run stopped early keeps what it measured.
        steps = [s for s, _ in curve]
        table = ["| inputs | box IoU of the frame | decoder width | objects (train / val) | "
                 + " | ".join(f"step {s}" for s in steps) + " | train IoU at the end | seconds |",
                 "|---|---:|---:|---:|" + "---:|" * len(steps) + "---:|---:|"]
        write_text(args.out, "\n".join(header + table + rows) + "\n")
        print(rows[-1], flush=True)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
