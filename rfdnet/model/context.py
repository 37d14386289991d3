"""Relational modules of the paper's other detector backbones (Table 4), on VoteNet's features.

- NonLocal: self-attention over a set of features, a residual block; MLCVNet (Xie et al. CVPR 2020)
  applies one to the seeds (patch-to-patch context, before voting) and two to the vote clusters
  (object-to-object context). MLCVNet's blocks are compact generalized non-local ones (CGNL, in
  four groups); this is the plain dot-product form.
- GlobalSceneContext: MLCVNet's global scene context: the max-pooled seeds and clusters, with each
  cluster's own feature, gate that cluster's feature (a sigmoid in (0, 1) per channel; MLCVNet's
  is sigmoid(log|x|)). The shape branch reads the cluster features after the context (the box
  head's input); the reference code hands it the ones before.
- EdgeConv: DGCNN's edge convolution (Wang et al. 2019) over a k-nearest-neighbour graph: the first
  layer's graph joins votes near in space, the later ones votes near in feature space (the graph
  is rebuilt from each layer's output: "dynamic"); its sum is added to the vote features. The
  paper's text joins votes; the reference code runs its DGCNN on the clusters after aggregation.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class NonLocal(nn.Module):
    """features (B, C, T) -> (B, C, T): x + BN(W softmax(q^T k / sqrt(d)) v), d = C / 2."""

    def __init__(self, channels: int):
        super().__init__()
        inner = max(1, channels // 2)
        self.query, self.key, self.value = (nn.Conv1d(channels, inner, 1, bias=False) for _ in range(3))
        self.out = nn.Sequential(nn.Conv1d(inner, channels, 1, bias=False), nn.BatchNorm1d(channels))
        nn.init.zeros_(self.out[1].weight)  # starts as the identity: the detector it joins is unchanged

    def forward(self, x: Tensor) -> Tensor:
        q, k, v = self.query(x), self.key(x), self.value(x)
        attention = torch.softmax(q.transpose(1, 2) @ k / q.shape[1] ** 0.5, dim=-1)  # (B, T, T)
        return x + self.out(v @ attention.transpose(1, 2))


class GlobalSceneContext(nn.Module):
    """seed_features (B, C_s, S), cluster_features (B, C, K) -> (B, C, K) gated cluster features."""

    def __init__(self, seed_channels: int, channels: int):
        super().__init__()
        self.gate = nn.Conv1d(seed_channels + 2 * channels, channels, 1)

    def forward(self, seed_features: Tensor, cluster_features: Tensor) -> Tensor:
        k = cluster_features.shape[2]
        scene = torch.cat([seed_features.amax(dim=2), cluster_features.amax(dim=2)], dim=1)
        joined = torch.cat([scene.unsqueeze(2).expand(-1, -1, k), cluster_features], dim=1)
        return cluster_features * torch.sigmoid(self.gate(joined))


def knn_graph(x: Tensor, k: int) -> Tensor:
    """Indices of each point's k nearest points (itself included). x: (B, C, T) -> (B, T, k)."""
    distance = torch.cdist(x.transpose(1, 2), x.transpose(1, 2))
    return distance.topk(min(k, x.shape[2]), dim=-1, largest=False).indices


def edge_features(x: Tensor, neighbours: Tensor) -> Tensor:
    """[x_j - x_i, x_i] of every edge. x: (B, C, T), neighbours: (B, T, k) -> (B, 2C, T, k)."""
    b, c, t = x.shape
    k = neighbours.shape[2]
    points = x.transpose(1, 2).reshape(b * t, c)
    flat = (neighbours + torch.arange(b, device=x.device).view(b, 1, 1) * t).reshape(-1)
    gathered = points[flat].view(b, t, k, c)
    centre = points.view(b, t, 1, c).expand(b, t, k, c)
    return torch.cat([gathered - centre, centre], dim=-1).permute(0, 3, 1, 2)


class EdgeConv(nn.Module):
    """Three edge-convolution layers over the votes -> a residual for their features.

    xyz: (B, T, 3) votes, features: (B, C, T) -> (B, C, T). The first graph is over xyz, the next
    two over the previous layer's output; the three outputs, concatenated, map back to C channels.
    """

    def __init__(self, channels: int, hidden: int = 128, k: int = 20):
        super().__init__()
        self.k = k

        def layer(cin: int) -> nn.Sequential:
            return nn.Sequential(nn.Conv2d(2 * cin, hidden, 1, bias=False), nn.BatchNorm2d(hidden),
                                 nn.LeakyReLU(0.2))

        self.layers = nn.ModuleList([layer(3 + channels), layer(hidden), layer(hidden)])
        self.out = nn.Sequential(nn.Conv1d(3 * hidden, channels, 1, bias=False), nn.BatchNorm1d(channels))
        nn.init.zeros_(self.out[1].weight)  # starts as the identity, as NonLocal

    def forward(self, xyz: Tensor, features: Tensor) -> Tensor:
        x = torch.cat([xyz.transpose(1, 2), features], dim=1)
        graph = knn_graph(xyz.transpose(1, 2), self.k)
        outputs = []
        for i, layer in enumerate(self.layers):
            if i > 0:  # the dynamic graph: neighbours in the previous layer's feature space
                graph = knn_graph(x, self.k)
            x = layer(edge_features(x, graph)).amax(dim=-1)  # (B, hidden, T)
            outputs.append(x)
        return features + self.out(torch.cat(outputs, dim=1))

