"""Test-time RfD-Net: the detector's proposals to placed meshes, one step per function.

reconstruct runs, for each scene of a batch:
  3D NMS (detect) -> [box refiner] -> shape codes, z = 0 (shape_codes) -> MISE (or tracked MISE) + marching cubes at
  each class's iso-level -> [mesh fit] -> [floor snap] -> placement by the boxes -> mean distance
  of the object's points to its mesh -> [re-scoring by that agreement, rows sorted again] ->
  [mesh simplification to a bounded error] -> [shape hypotheses from z ~ N(0, I) and the shape
  uncertainty they give].
The steps in brackets are not in the paper; each is a field of InferenceConfig (stored in the
weights), and its off value gives the paper's method. The API, `rfdnet infer`, `rfdnet evaluate`,
`rfdnet demo` and validation during training all run these functions.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import torch.nn.functional as F
import trimesh
from torch import Tensor

from rfdnet.config import InferenceConfig
from rfdnet.detections import Detections
from rfdnet.errors import InputError
from rfdnet.geometry.boxes import points_in_box
from rfdnet.geometry.floor import floor_height, snap_to_floor
from rfdnet.geometry.nms import nms_3d, per_class_proposals_with_sources
from rfdnet.geometry.transforms import QUERY_BOUND, place_mesh
from rfdnet.mesh.agreement import agreement, mean_point_distance
from rfdnet.mesh.fit import fit_box
from rfdnet.mesh.hypotheses import hypothesis_grids
from rfdnet.mesh.mise import extract_meshes, grid_to_mesh
from rfdnet.mesh.simplify import simplify
from rfdnet.model.box_refiner import apply_refinement
from rfdnet.model.detector import decode_boxes
from rfdnet.model.group_align import cluster_points
from rfdnet.model.rfdnet import RfDNet
from rfdnet.timing import NO_TIMER, StageTimer


def at_resolution(inference: InferenceConfig, resolution: int | None) -> InferenceConfig:
    """`inference` with the refinements of its first mesh grid that reach `resolution`^3 (None: as it
    is). The grid may be refined 0, 1 or 2 times; any other resolution is an InputError."""
    if resolution is None:
        return inference
    allowed = {inference.mesh_resolution0 * 2**k: k for k in range(3)}
    if resolution not in allowed:
        raise InputError(f"resolution must be one of {', '.join(map(str, allowed))}, got {resolution}")
    return dataclasses.replace(inference, mesh_upsampling_steps=allowed[resolution])


# How much of the test-time pipeline runs: "weights", every step the weights file turns on; "paper",
# the paper's method (§4 "Implementation"): the detector's boxes meshed at iso-level 0.5 where they are.
METHODS = ("weights", "paper")


def check_method(method: str) -> str:
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    return method


def with_method(inference: InferenceConfig, method: str) -> InferenceConfig:
    """`inference` as `method` runs it: "weights" as it is; "paper" with every step the paper does
    not have turned off (box refiner, the ΔR bound, per-class and non-0.5 iso-levels, tracked mesh
    extraction in place of MISE, mesh fit, floor snap, score weighting by mesh agreement, the
    reference's empty-box removal). Output options
    (grid, detail per metre, simplification, shape samples) are kept. A network trained with a ΔR
    bound then runs without it, as Eq. 1 is written, which is not how it was trained."""
    if check_method(method) == "weights":
        return inference
    return dataclasses.replace(inference, refine_boxes=False, clip_align_delta=False, mesh_threshold=0.5,
                               mesh_class_thresholds=(), mesh_extraction="mise", mesh_fit_iterations=0,
                               floor_snap_distance=0.0, mesh_score_distance=0.0, min_box_points=0)


@torch.no_grad()
def detect(outputs: dict[str, Tensor], nms_iou: float = 0.25, per_class: bool = True,
           score_threshold: float = 0.0, points: Tensor | None = None, min_box_points: int = 0
           ) -> list[Detections]:
    """The detector's proposals after 3D NMS, per scene, without meshes; rows whose score is above
    `score_threshold`. detection_scores equal scores here. With min_box_points > 0, proposals
    whose boxes hold fewer of `points` (B, N, 3 + F) than that are dropped first (the reference
    code's remove_empty_box).

    per_class: VoteNet's evaluation setting (rfdnet.geometry.nms.per_class_proposals): every
    surviving proposal is a candidate of every class, scored objectness x class probability;
    otherwise one class per proposal (the argmax), scored objectness x its probability, NMS across
    classes, rows by descending score (what a user wants: one object, one class).
    """
    boxes = decode_boxes(outputs).cpu().numpy()
    objectness = F.softmax(outputs["objectness_logits"], dim=-1)[..., 1].cpu().numpy()
    class_probs = F.softmax(outputs["sem_cls_scores"], dim=-1).cpu().numpy()
    if min_box_points > 0:
        if points is None:
            raise ValueError("min_box_points needs the points")
        xyz = points[..., :3].cpu().numpy()
        for b in range(len(boxes)):
            counts = np.array([points_in_box(xyz[b], box).sum() for box in boxes[b]])
            objectness[b][counts < min_box_points] = 0.0  # scores 0: never above a threshold >= 0
    results = []
    for b in range(len(boxes)):
        if per_class:
            kept_boxes, classes, scores, sources = per_class_proposals_with_sources(
                boxes[b], objectness[b], class_probs[b], nms_iou
            )
        else:
            sources = nms_3d(boxes[b], objectness[b], nms_iou)
            classes = class_probs[b][sources].argmax(-1)
            scores = objectness[b][sources] * class_probs[b][sources, classes]
            order = np.argsort(-scores, kind="stable")
            sources, classes, scores = sources[order], classes[order], scores[order]
            kept_boxes = boxes[b][sources]
        chosen = np.asarray(scores) > score_threshold
        scores = np.asarray(scores, dtype=np.float32)[chosen]
        results.append(Detections(
            boxes=np.asarray(kept_boxes, dtype=np.float32)[chosen],
            classes=np.asarray(classes, dtype=np.int64)[chosen],
            scores=scores,
            detection_scores=scores.copy(),
            proposals=np.asarray(sources, dtype=np.int64)[chosen],
        ))
    return results


# Seed of the latent samples: a scan gets the same hypotheses every time.
HYPOTHESIS_SEED = 0
# Hypotheses decoded at a time: each holds the decoder's folded per-object constants (about 3 MB at
# the paper's width), so a room of 30 objects at K = 16 would otherwise hold 1.4 GB at once.
HYPOTHESIS_CHUNK = 64


@torch.no_grad()
def shape_hypotheses(network: RfDNet, code: Tensor, levels: Tensor, num_samples: int,
                     decoder_dtype: torch.dtype = torch.float32, spread: float = 1.0
                     ) -> tuple[np.ndarray, list[list[trimesh.Trimesh]]]:
    """K shapes per object decoded from latent codes z ~ N(0, spread^2 I), and the objects' shape
    uncertainty (rfdnet.mesh.hypotheses: 1 - mean pairwise IoU on a 16^3 grid).

    code: (P, D_s) shape codes; levels: (P,) iso-level logits -> (uncertainty (P,) float32, per object
    K canonical meshes, marching cubes at 16^3, drawn translucent over the mesh). spread: 1 is the
    prior the KL term trained towards. The samples are drawn from HYPOTHESIS_SEED.
    """
    p, k = code.shape[0], num_samples
    generator = torch.Generator().manual_seed(HYPOTHESIS_SEED)
    z = spread * torch.randn(p * k, network.decoder.latent_dim, generator=generator).to(code)
    per_chunk = max(1, HYPOTHESIS_CHUNK // k)  # objects a chunk
    uncertainty, meshes = [], []
    for start in range(0, p, per_chunk):
        rows = slice(start, min(start + per_chunk, p))
        n = rows.stop - rows.start
        field = network.decoder_field(code[rows].repeat_interleave(k, dim=0), decoder_dtype,
                                      z=z[rows.start * k:rows.stop * k])
        sample_levels = levels[rows].repeat_interleave(k)
        grids, spread_of = hypothesis_grids(lambda q, o: field(q, o) - sample_levels[o], n, k)
        uncertainty.append(spread_of)
        meshes += [[grid_to_mesh(grid) for grid in samples] for samples in grids.numpy()]
        field = grids = None  # this chunk's decoder constants go before the next chunk's are made
    return torch.cat(uncertainty).numpy().astype(np.float32), meshes


def shape_codes(network: RfDNet, points: Tensor, outputs: dict[str, Tensor], scene: int, proposals: np.ndarray,
                refine_boxes: bool = True, clip_delta: bool = True) -> tuple[np.ndarray, dict[str, Tensor]]:
    """Some proposals of one scene through group & align and skip propagation (paper Eq. 1-2, §3.3).

    points: (B, N, 3 + F); outputs: the detector's on them; scene: which of the B; proposals: (P,)
    indices into its K proposals -> (their boxes (P, 7) float32, corrected by the box refiner when
    refine_boxes and the network has one; RfDNet.encode's dict for the boxes before correction).
    clip_delta: ΔR bounded as the network was trained (RfDNet.encode).
    """
    index = torch.as_tensor(proposals, device=points.device)
    xyz = points[scene:scene + 1, :, :3]
    boxes = decode_boxes(outputs)[scene:scene + 1, index]
    features = outputs["proposal_features"][scene:scene + 1].transpose(1, 2)[:, index]
    encoded = network.encode(xyz, boxes, features, clip_delta)
    if refine_boxes and network.box_refiner is not None:
        boxes = apply_refinement(boxes, network.refinement(xyz, boxes, features, encoded))
    return boxes[0].cpu().numpy(), encoded


@torch.no_grad()
def refine_boxes(network: RfDNet, points: Tensor, outputs: dict[str, Tensor], detections: list[Detections],
                 clip_delta: bool = True) -> list[Detections]:
    """detect()'s detections with the box refiner's boxes (as they are without a refiner).

    points: (B, N, 3 + F); outputs: the detector's on them; detections: detect(outputs);
    clip_delta: as shape_codes'.
    """
    if network.box_refiner is None:
        return detections
    refined = []
    for b, det in enumerate(detections):
        unique, inverse = np.unique(det.proposals, return_inverse=True)
        if len(unique):
            boxes, _ = shape_codes(network, points, outputs, b, unique, clip_delta=clip_delta)
            det = det.with_boxes(boxes[inverse])
        refined.append(det)
    return refined


def upsampling_steps(boxes: np.ndarray, inference: InferenceConfig) -> np.ndarray:
    """Each object's refinements of the first mesh grid: the config's, or with mesh_voxel_size the
    fewest whose cells along the box's longest side are at most that size (never more than the config's).

    boxes: (P, 7) -> (P,) int64 in 0..mesh_upsampling_steps.
    """
    steps = np.full(len(boxes), inference.mesh_upsampling_steps, dtype=np.int64)
    if inference.mesh_voxel_size > 0:
        cells = 2 * QUERY_BOUND * np.asarray(boxes)[:, 3:6].max(axis=1) / inference.mesh_voxel_size
        needed = np.ceil(np.log2(np.maximum(cells / inference.mesh_resolution0, 1.0))).astype(np.int64)
        steps = np.minimum(steps, needed)
    return steps


def mesh_levels(sem_cls_scores: Tensor, proposals: np.ndarray, inference: InferenceConfig) -> Tensor:
    """The iso-level of each proposal's mesh as a logit: the threshold of its most likely class.

    sem_cls_scores: (K, NC) of one scene; proposals: (P,) indices into K -> (P,) float32, CPU.
    """
    top_class = sem_cls_scores[torch.as_tensor(proposals, device=sem_cls_scores.device)].argmax(-1).cpu()
    thresholds = torch.tensor(inference.class_thresholds(), dtype=torch.float32)[top_class]
    return torch.log(thresholds / (1 - thresholds))


def object_points(points: Tensor, encoded: dict[str, Tensor]) -> list[np.ndarray]:
    """Each proposal's cluster points that the denoiser calls foreground, in the scene frame.

    points: (1, N, 3 + F) of one scene; encoded: RfDNet.encode's for its P proposals -> P arrays (M_i, 3).
    """
    cluster = cluster_points(points[..., :3], encoded["cluster_index"])[0].cpu().numpy()
    foreground = (encoded["seg_logits"][0].argmax(-1) == 1).cpu().numpy()
    return [cloud[mask] for cloud, mask in zip(cluster, foreground)]


def simplified(mesh: trimesh.Trimesh, max_error: float) -> trimesh.Trimesh:
    """`mesh` with fewer faces, within `max_error` metres of it (rfdnet.mesh.simplify); empty as it is."""
    if mesh.is_empty:
        return mesh
    return trimesh.Trimesh(*simplify(mesh.vertices, mesh.faces, max_error), process=False)


def fit_boxes(clouds: list[np.ndarray], meshes: list[trimesh.Trimesh], boxes: np.ndarray, iterations: int
              ) -> np.ndarray:
    """Each box moved so that its canonical mesh meets its object's points (rfdnet.mesh.fit.fit_box).

    clouds: object_points' P arrays of one scene; meshes: their P canonical meshes; boxes: (P, 7) -> (P, 7).
    """
    return np.stack([box if mesh.is_empty else fit_box(mesh.vertices, box, cloud, iterations)
                     for mesh, box, cloud in zip(meshes, boxes, clouds)])


@torch.no_grad()
def reconstruct(network: RfDNet, points: Tensor, inference: InferenceConfig, per_class: bool = False,
                score_threshold: float = 0.0, outputs: dict[str, Tensor] | None = None,
                decoder_dtype: torch.dtype = torch.float32, timer: StageTimer = NO_TIMER) -> list[Detections]:
    """Test-time RfD-Net on a batch of scans -> per scene its Detections with meshes.

    points: (B, N, 3 + F); inference: the steps to run (the module docstring); per_class,
    score_threshold: as detect's, the threshold on detection scores; outputs: the detector's outputs
    on `points` when the caller has them; decoder_dtype: what the decoder's blocks compute in
    (rfdnet.model.precision). Rows that share a proposal (per_class) share its mesh and box.
    timer: gets the seconds of each stage (`rfdnet bench`).
    """
    if outputs is None:
        with timer.stage("detector"):
            outputs = network.detector(points)
    with timer.stage("proposals and NMS"):
        detections = detect(outputs, network.config.detector.nms_iou, per_class, score_threshold, points,
                            inference.min_box_points)
    return [reconstruct_scene(network, points, outputs, b, det, inference, decoder_dtype, timer)
            for b, det in enumerate(detections)]


def reconstruct_scene(network: RfDNet, points: Tensor, outputs: dict[str, Tensor], b: int, det: Detections,
                      inference: InferenceConfig, decoder_dtype: torch.dtype = torch.float32,
                      timer: StageTimer = NO_TIMER) -> Detections:
    """reconstruct's steps after NMS for scene `b` of the batch: `det` (its rows after detect) with
    meshes, placed boxes and, where the inference config says, new scores."""
    unique, inverse = np.unique(det.proposals, return_inverse=True)
    if len(unique) == 0:
        return dataclasses.replace(det, meshes=[], mesh_distances=np.zeros(0, dtype=np.float32))
    with timer.stage("shape codes"):
        boxes, encoded = shape_codes(network, points, outputs, b, unique, inference.refine_boxes,
                                     inference.clip_align_delta)
        field = network.decoder_field(encoded["code"][0], decoder_dtype)
        # Each object's iso-level moved to logit 0, so that one extraction at p = 0.5 serves them all.
        levels = mesh_levels(outputs["sem_cls_scores"][b], unique, inference)
    steps = upsampling_steps(boxes, inference)
    meshes: list[trimesh.Trimesh] = [None] * len(unique)  # type: ignore[list-item]
    for k in np.unique(steps):  # one extraction per grid size; one for all without a voxel size
        group = np.flatnonzero(steps == k)
        rows = torch.as_tensor(group)
        group_meshes, _ = extract_meshes(lambda p, o, rows=rows: field(p, rows[o]) - levels[rows[o]], len(group),
                                         inference.mesh_resolution0, int(k), timer=timer,
                                         method=inference.mesh_extraction)
        for i, mesh in zip(group, group_meshes):
            meshes[i] = mesh
    with timer.stage("mesh fit"):
        clouds = object_points(points[b:b + 1], encoded)  # what the fit and the distances measure against
        if inference.mesh_fit_iterations > 0:
            boxes = fit_boxes(clouds, meshes, boxes, inference.mesh_fit_iterations)
    with timer.stage("placement and scores"):
        if inference.floor_snap_distance > 0:
            boxes = snap_to_floor(boxes, floor_height(points[b, :, :3].cpu().numpy()), inference.floor_snap_distance)
        placed = [place_mesh(m, box) for m, box in zip(meshes, boxes)]
        distances = np.array([mean_point_distance(m.vertices, c) for m, c in zip(placed, clouds)], dtype=np.float32)
    with timer.stage("mesh simplification"):  # after the distances: the scores are those of the full meshes
        if inference.mesh_max_error > 0:
            placed = [simplified(m, inference.mesh_max_error) for m in placed]
    uncertainty, hypotheses = None, None
    if inference.shape_samples > 0:
        with timer.stage("shape hypotheses"):
            uncertainty, canonical = shape_hypotheses(network, encoded["code"][0], levels, inference.shape_samples,
                                                      decoder_dtype)
            hypotheses = [[place_mesh(m, box) for m in meshes] for meshes, box in zip(canonical, boxes)]
    with timer.stage("placement and scores"):
        det = dataclasses.replace(det, boxes=boxes[inverse].astype(np.float32), meshes=[placed[i] for i in inverse],
                                  mesh_distances=distances[inverse],
                                  shape_uncertainty=None if uncertainty is None else uncertainty[inverse],
                                  hypotheses=None if hypotheses is None else [hypotheses[i] for i in inverse])
        if inference.mesh_score_distance > 0:
            weights = agreement(det.mesh_distances, inference.mesh_score_distance)
            det = dataclasses.replace(det, scores=(det.scores * weights).astype(np.float32)).sorted_by_score()
    return det
