"""VoteNet (Qi et al. 2019) as RfD-Net's 3D detector (paper §3.1, Appendix A.1), and the other
proposal networks of its Table 4.

Seeds from the PointNet++ backbone vote for object centres; votes are clustered by FPS + ball
query into N_p proposals with D_p-dim features F_p, from which MLP[128, 128, D_b] regresses the box
parameters (D_b = 2 objectness + 3 centre + 2 NH heading + 4 NS size + NC classes = 69).
DetectorConfig.backbone changes one step (rfdnet.model.context): "boxnet" clusters the seeds
themselves (no voting, no vote loss); "mlcvnet" adds self-attention over the seeds before voting and
over the clusters after, and a global scene context gate; "votenet_dgcnn" adds edge convolution over
a dynamic graph of the votes before they are clustered.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rfdnet.classes import NUM_CLASSES
from rfdnet.config import DetectorConfig
from rfdnet.geometry.box_coder import decode_heading, decode_size
from rfdnet.model.backbone import PointNet2Backbone, SetAbstraction, shared_mlp
from rfdnet.model.context import EdgeConv, GlobalSceneContext, NonLocal

MIN_BOX_SIZE = 0.01  # metres, the smallest box length decode_boxes returns


class VotingModule(nn.Module):
    """One vote per seed: an xyz offset towards the object centre and a feature residual."""

    def __init__(self, channels: int, mlp: tuple[int, ...]):
        super().__init__()
        self.mlp = shared_mlp(channels, mlp, dim=1)
        self.out = nn.Conv1d(mlp[-1] if mlp else channels, 3 + channels, 1)

    def forward(self, seed_xyz: Tensor, seed_features: Tensor) -> tuple[Tensor, Tensor]:
        """seed_xyz: (B, S, 3), seed_features: (B, C, S) -> vote_xyz (B, S, 3), vote_features (B, C, S)."""
        out = self.out(self.mlp(seed_features))
        vote_xyz = seed_xyz + out[:, :3].transpose(1, 2)
        # Unit-length vote features, as VoteNet: the aggregation MLP then sees comparable scales.
        vote_features = F.normalize(seed_features + out[:, 3:], dim=1)
        return vote_xyz, vote_features


class ProposalHead(nn.Module):
    """MLP[128, 128, D_b] over proposal features, split into the box parameters."""

    def __init__(self, channels: int, hidden: tuple[int, ...], num_heading_bins: int, num_size_clusters: int,
                 num_classes: int):
        super().__init__()
        self.nh, self.ns, self.nc = num_heading_bins, num_size_clusters, num_classes
        self.mlp = shared_mlp(channels, hidden, dim=1)
        self.out = nn.Conv1d(hidden[-1] if hidden else channels, self.output_dim, 1)

    @property
    def output_dim(self) -> int:
        return 2 + 3 + 2 * self.nh + 4 * self.ns + self.nc

    def forward(self, features: Tensor) -> dict[str, Tensor]:
        """features: (B, D_p, K) -> raw parameters, each (B, K, ...)."""
        out = self.out(self.mlp(features)).transpose(1, 2)
        b, k, _ = out.shape
        sizes = [2, 3, self.nh, self.nh, self.ns, 3 * self.ns, self.nc]
        obj, offset, h_scores, h_res, s_scores, s_res, sem = torch.split(out, sizes, dim=-1)
        return {
            "objectness_logits": obj,
            "center_offset": offset,
            "heading_scores": h_scores,
            "heading_residuals_normalized": h_res,
            "size_scores": s_scores,
            "size_residuals_normalized": s_res.reshape(b, k, self.ns, 3),
            "sem_cls_scores": sem,
        }


class VoteNetDetector(nn.Module):
    """points (B, N, 3 + F) -> N_p box proposals with their D_p-dim features."""

    def __init__(self, config: DetectorConfig, mean_sizes: np.ndarray):
        super().__init__()
        mean_sizes = np.asarray(mean_sizes, dtype=np.float32)
        if mean_sizes.shape != (NUM_CLASSES, 3):
            raise ValueError(f"mean_sizes must be ({NUM_CLASSES}, 3), got {mean_sizes.shape}")
        self.config = config
        self.register_buffer("mean_sizes", torch.from_numpy(mean_sizes.copy()))
        self.backbone = PointNet2Backbone(config)
        seed_dim = self.backbone.out_channels
        kind = config.backbone
        self.voting = None if kind == "boxnet" else VotingModule(seed_dim, config.vote_mlp)
        self.seed_context = NonLocal(seed_dim) if kind == "mlcvnet" else None
        self.vote_graph = EdgeConv(seed_dim) if kind == "votenet_dgcnn" else None
        self.aggregation = SetAbstraction(
            seed_dim, config.num_proposals, config.aggregation_radius, config.aggregation_samples,
            config.aggregation_mlp, config.fps == "exact",
        )
        proposal_dim = self.aggregation.out_channels
        if kind == "mlcvnet":
            self.cluster_context = nn.Sequential(NonLocal(proposal_dim), NonLocal(proposal_dim))
            self.scene_context = GlobalSceneContext(seed_dim, proposal_dim)
        else:
            self.cluster_context = self.scene_context = None
        self.head = ProposalHead(
            proposal_dim, config.proposal_mlp, config.num_heading_bins, NUM_CLASSES, NUM_CLASSES
        )

    def forward(self, points: Tensor) -> dict[str, Tensor]:
        """points: (B, N, 3 + F) with F = config.num_input_features. Returns, with K proposals:
        seed_xyz (B, S, 3), seed_inds (B, S), vote_xyz (B, S, 3) (not for BoxNet), aggregated_xyz (B, K, 3),
        objectness_logits (B, K, 2), center (B, K, 3), heading_scores / heading_residuals (B, K, NH)
        (radians), size_scores (B, K, NS), size_residuals (B, K, NS, 3) (metres),
        sem_cls_scores (B, K, NC), proposal_features (B, D_p, K), and the normalised residuals
        the losses use."""
        expected = 3 + self.config.num_input_features
        if points.shape[-1] != expected:
            raise ValueError(f"points must have {expected} channels (xyz + height), got {points.shape[-1]}")
        out = self.backbone(points)
        seed_xyz, seed_features = out["seed_xyz"], out["seed_features"]
        if self.seed_context is not None:  # MLCVNet's patch-to-patch context
            seed_features = self.seed_context(seed_features)
        if self.voting is None:  # BoxNet: proposals from the seeds themselves
            aggregated_xyz, proposal_features, _ = self.aggregation(seed_xyz, seed_features)
        else:
            vote_xyz, vote_features = self.voting(seed_xyz, seed_features)
            if self.vote_graph is not None:
                vote_features = self.vote_graph(vote_xyz, vote_features)
            aggregated_xyz, proposal_features, _ = self.aggregation(vote_xyz, vote_features)
            out["vote_xyz"] = vote_xyz
        if self.cluster_context is not None:  # MLCVNet's object-to-object and global scene context
            proposal_features = self.scene_context(seed_features, self.cluster_context(proposal_features))
        out.update(aggregated_xyz=aggregated_xyz, proposal_features=proposal_features)
        out.update(self.head(proposal_features))
        nh = self.config.num_heading_bins
        out["center"] = aggregated_xyz + out.pop("center_offset")
        out["heading_residuals"] = out["heading_residuals_normalized"] * (math.pi / nh)
        out["size_residuals"] = out["size_residuals_normalized"] * self.mean_sizes
        out["mean_sizes"] = self.mean_sizes
        return out


def decode_boxes(outputs: dict[str, Tensor]) -> Tensor:
    """The most likely box of each proposal, DESIGN.md layout -> (B, K, 7), heading in [-pi, pi),
    lengths at least MIN_BOX_SIZE."""
    heading_bins = outputs["heading_scores"].argmax(-1)
    residual = outputs["heading_residuals"].gather(-1, heading_bins.unsqueeze(-1)).squeeze(-1)
    heading = decode_heading(heading_bins, residual, outputs["heading_scores"].shape[-1])
    size_classes = outputs["size_scores"].argmax(-1)
    index = size_classes[..., None, None].expand(-1, -1, 1, 3)
    size_residual = outputs["size_residuals"].gather(2, index).squeeze(2)
    # A residual can outgrow its mean size early in training; keep boxes real (1 cm at least).
    sizes = decode_size(size_classes, size_residual, outputs["mean_sizes"]).clamp(min=MIN_BOX_SIZE)
    return torch.cat([outputs["center"], sizes, heading.unsqueeze(-1)], dim=-1)
