"""RfD-Net: the detector, the spatial transformer and the shape generator as one network.

Training (paper §3-4): the detector proposes boxes; objectness dropout keeps the top N_d; group &
align moves their points into each box's unit frame; skip propagation encodes them with the
proposal features into shape codes; the probabilistic decoder predicts occupancy of the assigned
ground-truth shape's queries. Test: 3D NMS replaces the dropout, z = 0, and MISE + marching cubes
turn each code into a mesh, placed in the scene by its predicted box. Optionally (not in the paper,
ShapeConfig.box_refinement) a box refiner corrects each box from its cluster's points first, and
(ShapeConfig.mesh_fit_iterations) each mesh is fitted to those points afterwards, moving its box,
and (ShapeConfig.mesh_score_distance) each score weighed by how near the mesh lies to them.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
import trimesh
from torch import Tensor, nn

from rfdnet.config import RfDNetConfig
from rfdnet.geometry.floor import floor_height, snap_to_floor
from rfdnet.geometry.transforms import canonical_to_scene
from rfdnet.mesh.agreement import agreement, mean_point_distance
from rfdnet.mesh.fit import fit_box
from rfdnet.mesh.mise import extract_meshes
from rfdnet.model.box_refiner import BoxRefiner, apply_refinement, box_frame, refinement_targets
from rfdnet.model.detector import VoteNetDetector, decode_boxes, postprocess
from rfdnet.model.losses import objectness_targets
from rfdnet.model.shape import Denoiser, LatentEncoder, OccupancyDecoder, SkipPropagationEncoder
from rfdnet.model.transformer import GroupAndAlign, cluster_points, objectness_dropout


def _take(x: Tensor, index: Tensor) -> Tensor:
    """Rows of x along dim 1. x: (B, K, ...), index: (B, N) -> (B, N, ...)."""
    return x.gather(1, index.view(*index.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:]))


class RfDNet(nn.Module):
    """points (B, N, 3 + F) -> proposals, and shapes for some of them (see forward / reconstruct)."""

    def __init__(self, config: RfDNetConfig, mean_sizes: np.ndarray):
        super().__init__()
        self.config = config
        sc = config.shape
        self.detector = VoteNetDetector(config.detector, mean_sizes)
        self.group_align = GroupAndAlign(sc.group_radius, sc.group_points, sc.align_hidden, sc.align_max_delta)
        self.denoiser = Denoiser(sc.denoiser_hidden)
        self.encoder = SkipPropagationEncoder(config.detector.aggregation_mlp[-1], sc.code_dim, sc.encoder_hidden)
        self.latent_encoder = LatentEncoder(sc.code_dim, sc.latent_dim, sc.latent_hidden)
        self.decoder = OccupancyDecoder(sc.code_dim, sc.latent_dim, sc.decoder_width, sc.decoder_blocks)
        self.box_refiner = (BoxRefiner(config.detector.aggregation_mlp[-1], sc.refiner_hidden) if sc.box_refinement
                            else None)
        self.freeze_detector = False
        self.refiner_only = False

    def set_freeze_detector(self, frozen: bool) -> None:
        """The completion stage: detector weights fixed and its batch norms in eval mode."""
        self.freeze_detector = frozen
        self.detector.requires_grad_(not frozen)
        self.train(self.training)

    def set_train_refiner_only(self) -> None:
        """The refine stage: every weight but the box refiner's fixed, batch norms in eval mode."""
        if self.box_refiner is None:
            raise ValueError("the model has no box refiner (shape.box_refinement is off)")
        self.refiner_only = True
        self.set_freeze_detector(True)
        for module in self._shape_modules():
            module.requires_grad_(module is self.box_refiner)

    def _shape_modules(self) -> list[nn.Module]:
        modules = [self.group_align, self.denoiser, self.encoder, self.latent_encoder, self.decoder, self.box_refiner]
        return [m for m in modules if m is not None]

    def train(self, mode: bool = True) -> "RfDNet":
        super().train(mode)
        if self.freeze_detector:
            self.detector.eval()
        if self.refiner_only:
            for module in self._shape_modules():
                module.train(mode and module is self.box_refiner)
        return self

    def shape_parameters(self) -> list[nn.Parameter]:
        return [p for m in self._shape_modules() for p in m.parameters()]

    def _dropped_features(self, features: Tensor) -> Tensor:
        """The proposal features the encoder sees in training: zeroed for a ShapeConfig.feature_dropout
        share of the proposals. features: (B, P, D_p) -> (B, P, D_p)."""
        rate = self.config.shape.feature_dropout
        if not self.training or rate == 0.0:
            return features
        return features * (torch.rand(features.shape[:2], device=features.device) >= rate).unsqueeze(-1)

    def encode(self, points: Tensor, boxes: Tensor, proposal_features: Tensor) -> dict[str, Tensor]:
        """Group & align + skip propagation for chosen boxes.

        points: (B, N, 3) scene; boxes: (B, P, 7); proposal_features: (B, P, D_p) ->
        aligned (B, P, M, 3), cluster_index (B, P, M), seg_logits (B, P, M, 2), code (B, P, D_s).
        """
        b, p = boxes.shape[:2]
        aligned, cluster = self.group_align(points, boxes)
        flat = aligned.reshape(b * p, -1, 3)
        seg_logits = self.denoiser(flat)
        foreground = seg_logits.argmax(-1) == 1
        code = self.encoder(flat, proposal_features.reshape(b * p, -1), foreground)
        return {
            "aligned": aligned,
            "cluster_index": cluster,
            "seg_logits": seg_logits.reshape(b, p, -1, 2),
            "code": code.reshape(b, p, -1),
        }

    def refinement(self, points: Tensor, boxes: Tensor, proposal_features: Tensor, encoded: dict[str, Tensor]
                   ) -> Tensor:
        """The box refiner's residuals for encoded boxes. points: (B, N, 3) scene; boxes: (B, P, 7);
        proposal_features: (B, P, D_p); encoded: encode()'s -> (B, P, 7)."""
        b, p = boxes.shape[:2]
        local = box_frame(cluster_points(points, encoded["cluster_index"]), boxes)
        # The denoiser's belief as an input, not a second target for it.
        foreground = F.softmax(encoded["seg_logits"].detach(), dim=-1)[..., 1]
        return self.box_refiner(local.flatten(0, 1), foreground.flatten(0, 1),
                                proposal_features.flatten(0, 1)).reshape(b, p, 7)

    def forward(self, points: Tensor, targets: dict[str, Tensor] | None = None, occupancy: bool = True
                ) -> dict[str, Tensor]:
        """Detector outputs; with `targets` (a training batch) also the shape branch on the top N_d.
        occupancy=False leaves out the latent encoder and the decoder (the refine stage), and with
        them the occupancy keys and targets.

        targets needs center_label (B, G, 3), box_label_mask (B, G), occupancy_points (B, G, Q, 3),
        occupancies (B, G, Q) and instance_ids (B, N); with box refinement also boxes (B, G, 7).
        Adds, with P = N_d: shape_assignment (B, P) (ground-truth object of each kept proposal),
        shape_positive (B, P), seg_logits (B, P, M, 2),
        seg_labels (B, P, M), occupancy_logits / occupancy_labels (B, P, Q), latent_mean /
        latent_log_std (B, P, L); with box refinement refinement (B, P, 7), refinement_targets
        (B, P, 7) and refinement_heading_valid (B, P).
        """
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze_detector):
            out = self.detector(points)
        if targets is None:
            return out
        sc = self.config.shape
        objectness = F.softmax(out["objectness_logits"], dim=-1)[..., 1]
        keep = objectness_dropout(objectness.detach(), sc.num_proposals)
        # Box parameters reach the shape branch as a fixed frame; (ΔR, Δc) learns the correction.
        boxes = _take(decode_boxes(out), keep).detach()
        features = _take(out["proposal_features"].transpose(1, 2), keep)
        # The refiner below reads the proposal features whole; only the encoder sees them dropped.
        enc = self.encode(points[..., :3], boxes, self._dropped_features(features))

        label, _, assignment = objectness_targets(_take(out["aggregated_xyz"], keep), targets["center_label"],
                                                  targets["box_label_mask"].float(), self.config.detector)
        b, p = keep.shape
        instance = targets["instance_ids"].gather(1, enc["cluster_index"].reshape(b, -1)).reshape(b, p, -1)
        out.update(
            shape_assignment=assignment,
            shape_positive=label.float(),
            seg_logits=enc["seg_logits"],
            seg_labels=(instance == assignment.unsqueeze(-1)).long(),
        )
        if occupancy:
            queries = _take(targets["occupancy_points"], assignment)
            occupancies = _take(targets["occupancies"], assignment)
            flat_q, flat_o = queries.reshape(b * p, -1, 3), occupancies.reshape(b * p, -1)
            code = enc["code"].reshape(b * p, -1)
            mean, log_std = self.latent_encoder(flat_q, flat_o, code)
            # Sampled in training (the reparameterisation trick); z = 0 in eval, as at test time.
            z = mean + torch.exp(log_std) * torch.randn_like(mean) if self.training else torch.zeros_like(mean)
            out.update(
                occupancy_logits=self.decoder(flat_q, z, code).reshape(b, p, -1),
                occupancy_labels=occupancies,
                latent_mean=mean.reshape(b, p, -1),
                latent_log_std=log_std.reshape(b, p, -1),
            )
        if self.box_refiner is not None:
            target, heading_valid = refinement_targets(boxes, _take(targets["boxes"], assignment))
            out.update(refinement=self.refinement(points[..., :3], boxes, features, enc), refinement_targets=target,
                       refinement_heading_valid=heading_valid)
        return out

    @torch.no_grad()
    def reconstruct(self, points: Tensor, per_class: bool = False, score_threshold: float = 0.0,
                    upsampling_steps: int | None = None, detector_outputs: dict[str, Tensor] | None = None,
                    decoder_dtype: torch.dtype = torch.float32) -> list[dict]:
        """Test-time RfD-Net: 3D NMS, shape codes with z = 0, MISE meshes placed by the boxes.

        points: (B, N, 3 + F). Per scene: {"boxes" (M, 7), "classes" (M,), "scores" (M,),
        "detection_scores" (M,), "proposals" (M,), "meshes": [trimesh.Trimesh in the scene frame]
        (M,), "mesh_distances" (M,) metres}; rows that share a proposal (per_class) share its mesh.
        A mesh distance is the mean distance from the cluster points the denoiser calls the object's
        to its placed mesh (rfdnet.mesh.agreement.mean_point_distance). upsampling_steps: MISE
        refinements of the 32^3 grid (default from the config: 2 -> 128^3). detector_outputs: the
        detector's outputs on `points` when the caller already has them. decoder_dtype: what the
        decoder's blocks compute in (`rfdnet.model.precision`). A mesh is the iso-surface at the
        threshold of its proposal's most likely class (ShapeConfig.class_thresholds). With box
        refinement, "boxes" are the refined boxes, which place the meshes; with
        ShapeConfig.mesh_fit_iterations > 0, the boxes fit_boxes moved them to, with their meshes;
        with ShapeConfig.floor_snap_distance > 0, those that end near the scan's floor end on it
        (rfdnet.geometry.floor). "detection_scores" are postprocess's, to which score_threshold
        applies; "scores" are the same, or with ShapeConfig.mesh_score_distance > 0 each times
        exp(-mesh distance / mesh_score_distance) (rfdnet.mesh.agreement), the rows sorted again by
        them.
        """
        sc = self.config.shape
        steps = sc.mesh_upsampling_steps if upsampling_steps is None else upsampling_steps
        out = self.detector(points) if detector_outputs is None else detector_outputs
        detections = postprocess(out, nms_iou=self.config.detector.nms_iou, per_class=per_class,
                                 score_threshold=score_threshold)
        all_boxes = decode_boxes(out)
        for b, det in enumerate(detections):
            unique, inverse = np.unique(det["proposals"], return_inverse=True)
            det["detection_scores"] = det["scores"].copy()
            det["meshes"], det["mesh_distances"] = [], np.zeros(0, dtype=np.float32)
            if len(unique) == 0:
                continue
            chosen, encoded = self.encode_proposals(points[b:b + 1], all_boxes[b:b + 1],
                                                    out["proposal_features"][b:b + 1], unique)
            boxes, field = chosen[0].cpu().numpy(), self.decoder_field(encoded["code"][0], decoder_dtype)
            # Each object's iso-level moved to logit 0, so that one MISE pass at p = 0.5 serves them all.
            levels = self.mesh_levels(out["sem_cls_scores"][b], unique)
            meshes, _ = extract_meshes(lambda p, o: field(p, o) - levels[o], len(unique), sc.mesh_resolution0, steps)
            clouds = object_points(points[b:b + 1], encoded)  # what the fit and the distances measure against
            if sc.mesh_fit_iterations > 0:
                boxes = self.fit_boxes(clouds, meshes, boxes)
            if sc.floor_snap_distance > 0:
                boxes = snap_to_floor(boxes, floor_height(points[b, :, :3].cpu().numpy()), sc.floor_snap_distance)
            placed = [place_mesh(m, box) for m, box in zip(meshes, boxes)]
            distances = np.array([mean_point_distance(m.vertices, c) for m, c in zip(placed, clouds)], dtype=np.float32)
            det["meshes"] = [placed[i] for i in inverse]
            det["boxes"] = boxes[inverse].astype(np.float32)
            det["mesh_distances"] = distances[inverse]
            if sc.mesh_score_distance > 0:
                weights = agreement(det["mesh_distances"], sc.mesh_score_distance)
                det["scores"] = (det["scores"] * weights).astype(np.float32)
                order = np.argsort(-det["scores"], kind="stable")
                detections[b] = {key: [value[i] for i in order] if key == "meshes" else value[order]
                                 for key, value in det.items()}
        return detections

    @torch.no_grad()
    def refine_detections(self, points: Tensor, outputs: dict[str, Tensor], detections: list[dict]) -> list[dict]:
        """postprocess's detections with their boxes refined (in place; unchanged without a refiner).

        points: (B, N, 3 + F); outputs: the detector's on them; detections: postprocess(outputs).
        """
        if self.box_refiner is None:
            return detections
        all_boxes = decode_boxes(outputs)
        for b, det in enumerate(detections):
            unique, inverse = np.unique(det["proposals"], return_inverse=True)
            if len(unique) == 0:
                continue
            boxes, _ = self.encode_proposals(points[b:b + 1], all_boxes[b:b + 1],
                                             outputs["proposal_features"][b:b + 1], unique)
            det["boxes"] = boxes[0].cpu().numpy()[inverse].astype(np.float32)
        return detections

    def encode_proposals(self, points: Tensor, boxes: Tensor, proposal_features: Tensor, proposals: np.ndarray
                         ) -> tuple[Tensor, dict[str, Tensor]]:
        """Some proposals of one scene through group & align and skip propagation (test time).

        points: (1, N, 3 + F); boxes: (1, K, 7) decoded; proposal_features: (1, D_p, K); proposals:
        (P,) indices into K -> (their boxes (1, P, 7), refined with box refinement; encode()'s dict).
        """
        index = torch.as_tensor(proposals, device=points.device)[None]
        chosen = _take(boxes, index)
        features = _take(proposal_features.transpose(1, 2), index)
        encoded = self.encode(points[..., :3], chosen, features)
        if self.box_refiner is not None:
            chosen = apply_refinement(chosen, self.refinement(points[..., :3], chosen, features, encoded))
        return chosen, encoded

    def mesh_levels(self, sem_cls_scores: Tensor, proposals: np.ndarray) -> Tensor:
        """The iso-level of each proposal's mesh as a logit: the threshold of its most likely class.

        sem_cls_scores: (K, NC) of one scene; proposals: (P,) indices into K -> (P,) float32, CPU.
        """
        top_class = sem_cls_scores[torch.as_tensor(proposals, device=sem_cls_scores.device)].argmax(-1).cpu()
        thresholds = torch.tensor(self.config.shape.class_thresholds(), dtype=torch.float32)[top_class]
        return torch.log(thresholds / (1 - thresholds))

    @torch.no_grad()
    def occupancy_fields(self, points: Tensor, boxes: Tensor, proposal_features: Tensor, proposals: np.ndarray,
                         decoder_dtype: torch.dtype = torch.float32
                         ) -> tuple[np.ndarray, Callable[[Tensor, Tensor], Tensor]]:
        """The test-time (z = 0) occupancy fields of some proposals of one scene.

        points: (1, N, 3 + F); boxes: (1, K, 7) decoded; proposal_features: (1, D_p, K); proposals:
        (P,) indices into K. -> (their boxes (P, 7) numpy, refined with box refinement, fn(points
        (Q, 3) canonical, object (Q,)) -> (Q,) logits on the CPU), fn as MISE takes it.
        """
        chosen, encoded = self.encode_proposals(points, boxes, proposal_features, proposals)
        return chosen[0].cpu().numpy(), self.decoder_field(encoded["code"][0], decoder_dtype)

    def decoder_field(self, code: Tensor, decoder_dtype: torch.dtype = torch.float32
                      ) -> Callable[[Tensor, Tensor], Tensor]:
        """code: (P, D_s) -> fn(points (Q, 3) canonical, object (Q,)) -> (Q,) logits on the CPU, z = 0."""
        folded = self.decoder.fold(code, dtype=decoder_dtype)

        def field(p: Tensor, o: Tensor) -> Tensor:
            return self.decoder.query(p.to(code.device), o.to(code.device), folded).cpu()

        return field

    def fit_boxes(self, clouds: list[np.ndarray], meshes: list[trimesh.Trimesh], boxes: np.ndarray) -> np.ndarray:
        """Each box moved so that its canonical mesh meets the cluster points the denoiser calls the
        object's (rfdnet.mesh.fit.fit_box). clouds: object_points' P arrays of one scene; meshes: their
        P canonical meshes; boxes: (P, 7) -> (P, 7)."""
        iterations = self.config.shape.mesh_fit_iterations
        return np.stack([box if mesh.is_empty else fit_box(mesh.vertices, box, cloud, iterations)
                         for mesh, box, cloud in zip(meshes, boxes, clouds)])


def object_points(points: Tensor, encoded: dict[str, Tensor]) -> list[np.ndarray]:
    """Each proposal's cluster points that the denoiser calls foreground, in the scene frame.

    points: (1, N, 3 + F) of one scene; encoded: encode()'s for its P proposals -> P arrays (M_i, 3).
    """
    cluster = cluster_points(points[..., :3], encoded["cluster_index"])[0].cpu().numpy()
    foreground = (encoded["seg_logits"][0].argmax(-1) == 1).cpu().numpy()
    return [cloud[mask] for cloud, mask in zip(cluster, foreground)]


def place_mesh(mesh: trimesh.Trimesh, box: np.ndarray) -> trimesh.Trimesh:
    """A canonical-frame mesh in the scene: scale -> rotate(heading) -> translate(centre)."""
    if mesh.is_empty:
        return mesh
    return trimesh.Trimesh(canonical_to_scene(mesh.vertices, box), mesh.faces, process=False)
