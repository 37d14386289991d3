"""Detection losses of RfD-Net (paper §4 "Box Loss", Appendix A.4), VoteNet's terms.

L_box = L_v + L_c + L_s + L_theta + lambda_l L_l + lambda_obj L_obj, where L_s and L_theta are each
lambda_cls L_cls + L_reg. Each proposal is paired with the ground-truth box whose centre is nearest
to the proposal's position (its aggregated vote); the box terms are taken over proposals of
positive objectness (within 0.3 m of that centre).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from rfdnet.config import DetectorConfig
from rfdnet.model.box_refiner import refinement_loss
from rfdnet.model.shape import kl_standard_normal


def _masked_mean(values: Tensor, mask: Tensor) -> Tensor:
    """values, mask: same shape -> () mean of values where mask is 1 (0 when nothing is)."""
    return (values * mask).sum() / (mask.sum() + 1e-6)


def _smooth_l1(diff: Tensor) -> Tensor:
    """Elementwise smooth-L1 (Huber, delta 1) of a difference."""
    return F.smooth_l1_loss(diff, torch.zeros_like(diff), reduction="none", beta=1.0)


def vote_loss(outputs: dict[str, Tensor], batch: dict[str, Tensor]) -> Tensor:
    """L_v: L1 from each vote to its seed's object centre, over seeds on objects; 0 without votes
    (BoxNet)."""
    if "vote_xyz" not in outputs:
        return outputs["seed_xyz"].new_zeros(())
    inds = outputs["seed_inds"]
    offsets = batch["vote_label"].gather(1, inds.unsqueeze(-1).expand(-1, -1, 3))
    mask = batch["vote_label_mask"].gather(1, inds).float()
    target = outputs["seed_xyz"] + offsets
    return _masked_mean((outputs["vote_xyz"] - target).abs().sum(-1), mask)


def objectness_targets(aggregated_xyz: Tensor, centers: Tensor, box_mask: Tensor, config: DetectorConfig
                       ) -> tuple[Tensor, Tensor, Tensor]:
    """aggregated_xyz: (B, K, 3), centers: (B, G, 3), box_mask: (B, G)
    -> label (B, K) int64, mask (B, K) float (0 between the thresholds), nearest GT (B, K) int64."""
    dist = torch.cdist(aggregated_xyz, centers)
    dist = dist.masked_fill(box_mask[:, None, :] == 0, math.inf)
    nearest_dist, assignment = dist.min(-1)
    label = (nearest_dist < config.objectness_positive).long()
    mask = ((nearest_dist < config.objectness_positive) | (nearest_dist > config.objectness_negative)).float()
    return label, mask, assignment


def detection_loss(outputs: dict[str, Tensor], batch: dict[str, Tensor], config: DetectorConfig
                   ) -> tuple[Tensor, dict[str, float]]:
    """The box loss L_box of a batch -> (total, {term: value}) for logging."""
    box_mask = batch["box_label_mask"].float()
    gt_centers = batch["center_label"]
    nh = outputs["heading_scores"].shape[-1]

    l_vote = vote_loss(outputs, batch)

    label, obj_mask, assignment = objectness_targets(outputs["aggregated_xyz"], gt_centers, box_mask, config)
    weights = outputs["objectness_logits"].new_tensor(config.objectness_class_weights)
    ce = F.cross_entropy(outputs["objectness_logits"].transpose(1, 2), label, weight=weights, reduction="none")
    l_obj = _masked_mean(ce, obj_mask)
    positive = label.float()

    def assigned(name: str) -> Tensor:  # the label of each proposal's paired GT box
        target = batch[name]
        index = assignment.view(*assignment.shape, *([1] * (target.dim() - 2)))
        return target.gather(1, index.expand(-1, -1, *target.shape[2:]))

    # Centre, Chamfer-style: each positive proposal to its paired GT centre, and each GT to the
    # nearest predicted centre. (Pairing a centre with the GT nearest to the centre itself lets it
    # jump to another object and stay there.)
    center = outputs["center"]
    to_gt = _smooth_l1(center - assigned("center_label")).sum(-1)
    to_proposal = _smooth_l1(center[:, :, None, :] - gt_centers[:, None, :, :]).sum(-1).min(1).values
    l_center = _masked_mean(to_gt, positive) + _masked_mean(to_proposal, box_mask)

    heading_class = assigned("heading_class_label")
    heading_cls = F.cross_entropy(outputs["heading_scores"].transpose(1, 2), heading_class, reduction="none")
    heading_res = outputs["heading_residuals_normalized"].gather(-1, heading_class.unsqueeze(-1)).squeeze(-1)
    heading_reg = _smooth_l1(heading_res - assigned("heading_residual_label") / (math.pi / nh))

    size_class = assigned("size_class_label")
    size_cls = F.cross_entropy(outputs["size_scores"].transpose(1, 2), size_class, reduction="none")
    index = size_class[..., None, None].expand(-1, -1, 1, 3)
    size_res = outputs["size_residuals_normalized"].gather(2, index).squeeze(2)
    size_target = assigned("size_residual_label") / outputs["mean_sizes"][size_class]
    size_reg = _smooth_l1(size_res - size_target).mean(-1)

    sem_cls = F.cross_entropy(outputs["sem_cls_scores"].transpose(1, 2), assigned("sem_cls_label"), reduction="none")

    terms = {
        "vote": l_vote, "objectness": l_obj, "center": l_center,
        "heading_cls": _masked_mean(heading_cls, positive), "heading_reg": _masked_mean(heading_reg, positive),
        "size_cls": _masked_mean(size_cls, positive), "size_reg": _masked_mean(size_reg, positive),
        "sem_cls": _masked_mean(sem_cls, positive),
    }
    l_heading = config.lambda_cls * terms["heading_cls"] + terms["heading_reg"]
    l_size = config.lambda_cls * terms["size_cls"] + terms["size_reg"]
    total = (l_vote + l_center + l_size + l_heading + config.lambda_sem * terms["sem_cls"]
             + config.lambda_obj * l_obj)
    terms.update(total=total, positive_ratio=positive.mean())
    return total, {k: float(v.detach()) for k, v in terms.items()}


def shape_loss(outputs: dict[str, Tensor], lambda_seg: float, lambda_refine: float = 0.0
               ) -> tuple[Tensor, dict[str, float]]:
    """L_shape of paper Eq. 3 over the kept proposals of positive objectness.

    (1/N_d) sum_i [sum_j CE(o_ij) + KL(q(z_i) || N(0, I))] + lambda_seg L_seg, with L_seg the
    foreground cross-entropy of the cluster points; with box refinement (outputs["refinement"]),
    plus lambda_refine times its smooth-L1 loss (rfdnet.model.box_refiner). -> (L_shape, {term: value}).
    """
    positive = outputs["shape_positive"]
    occupancy = F.binary_cross_entropy_with_logits(
        outputs["occupancy_logits"], outputs["occupancy_labels"], reduction="none"
    ).sum(-1)
    kl = kl_standard_normal(outputs["latent_mean"], outputs["latent_log_std"])
    seg = F.cross_entropy(outputs["seg_logits"].flatten(0, 2), outputs["seg_labels"].flatten(), reduction="none")
    seg = seg.view_as(outputs["seg_labels"]).float().mean(-1)
    l_occ, l_kl, l_seg = _masked_mean(occupancy, positive), _masked_mean(kl, positive), _masked_mean(seg, positive)
    total = l_occ + l_kl + lambda_seg * l_seg
    with torch.no_grad():
        predicted = (outputs["occupancy_logits"] > 0).float()
        labels = outputs["occupancy_labels"]
        iou = (predicted * labels).sum(-1) / ((predicted + labels).clamp(max=1).sum(-1) + 1e-6)
    terms = {"occupancy": l_occ.item(), "kl": l_kl.item(), "seg": l_seg.item(),
             "occupancy_iou": _masked_mean(iou, positive).item()}
    if "refinement" in outputs:
        l_refine = refinement_term(outputs)
        total = total + lambda_refine * l_refine
        terms["refine"] = l_refine.item()
    terms["shape"] = total.item()
    return total, terms


def refinement_term(outputs: dict[str, Tensor]) -> Tensor:
    """The box refiner's smooth-L1 loss (rfdnet.model.box_refiner) over the kept proposals of
    positive objectness: the refine stage's loss, and a term of L_shape when the refiner trains
    with the shape branch."""
    refine = refinement_loss(outputs["refinement"], outputs["refinement_targets"], outputs["refinement_heading_valid"])
    return _masked_mean(refine, outputs["shape_positive"])
