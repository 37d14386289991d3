"""RfD-Net: the detector, the spatial transformer and the shape generator as one network.

Training (paper §3-4): the detector proposes boxes; objectness dropout keeps the top N_d; group &
align moves their points into each box's frame (Eq. 1-2; in metres, or the unit box with
ShapeConfig.align_to_unit_box); skip propagation encodes them with the proposal features into shape
codes (or Table 7's variants, ShapeConfig.skip_propagation); the probabilistic decoder predicts occupancy of the
assigned ground-truth shape's queries (L_shape, Eq. 3). Optionally (not in the paper,
ShapeConfig.box_refinement) a box refiner regresses a residual of each box from its cluster's
points. Test time (3D NMS in place of the dropout, z = 0, mesh extraction, placement) is rfdnet.pipeline.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rfdnet.config import RfDNetConfig
from rfdnet.model.box_refiner import BoxRefiner, box_frame, refinement_targets
from rfdnet.model.detector import VoteNetDetector, decode_boxes
from rfdnet.model.losses import objectness_targets
from rfdnet.model.shape import Denoiser, LatentEncoder, OccupancyDecoder, SkipPropagationEncoder
from rfdnet.model.group_align import GroupAndAlign, cluster_points, objectness_dropout


def _take(x: Tensor, index: Tensor) -> Tensor:
    """Rows of x along dim 1. x: (B, K, ...), index: (B, N) -> (B, N, ...)."""
    return x.gather(1, index.view(*index.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:]))


class RfDNet(nn.Module):
    """points (B, N, 3 + F) -> proposals, and shapes for some of them (forward; test time: rfdnet.pipeline)."""

    def __init__(self, config: RfDNetConfig, mean_sizes: np.ndarray):
        super().__init__()
        self.config = config
        sc = config.shape
        self.detector = VoteNetDetector(config.detector, mean_sizes)
        self.group_align = GroupAndAlign(sc.group_radius, sc.group_points, sc.align_hidden, sc.align_max_delta,
                                         sc.align_to_unit_box)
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

    def encode(self, points: Tensor, boxes: Tensor, proposal_features: Tensor,
               clip_delta: bool = True) -> dict[str, Tensor]:
        """Group & align + skip propagation for chosen boxes.

        points: (B, N, 3) scene; boxes: (B, P, 7); proposal_features: (B, P, D_p); clip_delta:
        ΔR bounded as trained (ShapeConfig.align_max_delta), False: unbounded ->
        aligned (B, P, M, 3), cluster_index (B, P, M), seg_logits (B, P, M, 2), code (B, P, D_s).
        """
        b, p = boxes.shape[:2]
        aligned, cluster = self.group_align(points, boxes, clip_delta)
        flat = aligned.reshape(b * p, -1, 3)
        seg_logits = self.denoiser(flat)
        features = proposal_features.reshape(b * p, -1)
        mode = self.config.shape.skip_propagation  # Table 7's variants: what the code is made from
        foreground = seg_logits.argmax(-1) == 1 if self.config.shape.uses_denoiser else None
        if mode == "features":  # c1: the same input at every point, so the code is a function of the feature
            flat = torch.zeros_like(flat)
        elif mode == "points":  # c2: no skip propagation (the shape loss reaches the detector only through live boxes)
            features = torch.zeros_like(features)
        code = self.encoder(flat, features, foreground)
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
        boxes = _take(decode_boxes(out), keep)
        if sc.detach_boxes:  # ours: a fixed frame for the shape branch; (ΔR, Δc) learns the correction
            boxes = boxes.detach()
        features = _take(out["proposal_features"].transpose(1, 2), keep)
        enc = self.encode(points[..., :3], boxes, features)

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
            fixed = boxes.detach()  # the refiner's residuals are relative to the boxes as given
            target, heading_valid = refinement_targets(fixed, _take(targets["boxes"], assignment))
            out.update(refinement=self.refinement(points[..., :3], fixed, features, enc), refinement_targets=target,
                       refinement_heading_valid=heading_valid)
        return out

    def decoder_field(self, code: Tensor, decoder_dtype: torch.dtype = torch.float32, z: Tensor | None = None
                      ) -> Callable[[Tensor, Tensor], Tensor]:
        """code: (P, D_s), z: (P, L) latent codes or None for z = 0 (the paper's test time) ->
        fn(points (Q, 3) canonical, object (Q,)) -> (Q,) logits on the CPU."""
        folded = self.decoder.fold(code, z, dtype=decoder_dtype)

        def field(p: Tensor, o: Tensor) -> Tensor:
            return self.decoder.query(p.to(code.device), o.to(code.device), folded).cpu()

        return field
