"""Shape generator of RfD-Net (paper §3.3, Appendix A.3): skip propagation and the occupancy decoder.

Encoder side: a PointNet denoiser labels each aligned cluster point foreground / background; the
proposal feature is concatenated to every point; a PointNet with residual blocks pools the
foreground points into a D_s = 512 shape code. Decoder side: a latent encoder q(z | p, o, code)
(training only), and an occupancy decoder whose 5 residual blocks are modulated by conditional batch
norm on the shape code. Point-wise layers are `nn.Linear` on (B, T, C), which on CPU is several
times faster than the Conv1d layout at mesh-extraction sizes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rfdnet.ops.linear import linear, linear_relu, scale_shift_relu


QUERY_CHUNK = 4096


def masked_max(x: Tensor, mask: Tensor | None) -> Tensor:
    """Max over points of the unmasked points. x: (B, T, C), mask: (B, T) bool or None -> (B, C).

    A row whose mask is all False pools over all its points instead.
    """
    if mask is None:
        return x.amax(dim=1)
    mask = mask | ~mask.any(dim=1, keepdim=True)
    return x.masked_fill(~mask.unsqueeze(-1), float("-inf")).amax(dim=1)


class ResnetBlockFC(nn.Module):
    """x + fc1(relu(fc0(relu(x)))), with a linear shortcut when widths differ."""

    def __init__(self, size_in: int, size_out: int | None = None, size_h: int | None = None):
        super().__init__()
        size_out = size_out or size_in
        size_h = size_h or min(size_in, size_out)
        self.fc0, self.fc1 = nn.Linear(size_in, size_h), nn.Linear(size_h, size_out)
        self.shortcut = nn.Linear(size_in, size_out, bias=False) if size_in != size_out else nn.Identity()
        nn.init.zeros_(self.fc1.weight)

    def forward(self, x: Tensor) -> Tensor:
        return self.shortcut(x) + self.fc1(F.relu(self.fc0(F.relu(x))))


class Denoiser(nn.Module):
    """PointNet segmentation of cluster points into foreground (the object) and background.

    points: (B, M, 3) aligned -> logits (B, M, 2).
    """

    def __init__(self, hidden: int = 128):
        super().__init__()
        self.local = nn.Sequential(nn.Linear(3, 64), nn.ReLU(), nn.Linear(64, hidden), nn.ReLU())
        self.global_ = nn.Sequential(nn.Linear(hidden, 2 * hidden), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(hidden + 2 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, 64), nn.ReLU(), nn.Linear(64, 2))

    def forward(self, points: Tensor) -> Tensor:
        local = self.local(points)
        pooled = self.global_(local).amax(dim=1, keepdim=True).expand(-1, points.shape[1], -1)
        return self.head(torch.cat([local, pooled], dim=-1))


class SkipPropagationEncoder(nn.Module):
    """ResNet-PointNet over [aligned xyz, proposal feature] of the foreground points -> shape code.

    points: (B, M, 3), proposal_features: (B, D_p), foreground: (B, M) bool -> (B, D_s).
    """

    def __init__(self, proposal_dim: int = 128, code_dim: int = 512, hidden: int = 256, num_blocks: int = 5):
        super().__init__()
        self.fc_in = nn.Linear(3 + proposal_dim, 2 * hidden)
        self.blocks = nn.ModuleList(ResnetBlockFC(2 * hidden, hidden) for _ in range(num_blocks))
        self.fc_out = nn.Linear(hidden, code_dim)

    def forward(self, points: Tensor, proposal_features: Tensor, foreground: Tensor | None) -> Tensor:
        feats = proposal_features.unsqueeze(1).expand(-1, points.shape[1], -1)
        net = self.fc_in(torch.cat([points, feats], dim=-1))
        for i, block in enumerate(self.blocks):
            net = block(net)
            if i < len(self.blocks) - 1:  # every block but the last sees the pooled context
                pooled = masked_max(net, foreground).unsqueeze(1).expand_as(net)
                net = torch.cat([net, pooled], dim=-1)
        # No ReLU before the last layer: with one, the pooled features can all turn negative early in
        # training and every object then gets the same code (seen when overfitting one room).
        return self.fc_out(masked_max(net, foreground))


class LatentEncoder(nn.Module):
    """q(z | p, o, code): the mean and log-std of the latent code of one object (training only).

    points: (B, T, 3), occupancies: (B, T), code: (B, D_s) -> (mean (B, L), log_std (B, L)).
    """

    def __init__(self, code_dim: int = 512, latent_dim: int = 32, hidden: int = 128):
        super().__init__()
        self.fc_pos, self.fc_occ, self.fc_code = nn.Linear(3, hidden), nn.Linear(1, hidden), nn.Linear(code_dim, hidden)
        self.fc1, self.fc2, self.fc3 = nn.Linear(hidden, hidden), nn.Linear(2 * hidden, hidden), nn.Linear(2 * hidden, hidden)
        self.fc_mean, self.fc_log_std = nn.Linear(hidden, latent_dim), nn.Linear(hidden, latent_dim)

    def forward(self, points: Tensor, occupancies: Tensor, code: Tensor) -> tuple[Tensor, Tensor]:
        net = self.fc_pos(points) + self.fc_occ(occupancies.unsqueeze(-1).float()) + self.fc_code(code).unsqueeze(1)
        net = self.fc1(F.relu(net))
        net = torch.cat([net, net.amax(dim=1, keepdim=True).expand_as(net)], dim=-1)
        net = self.fc2(F.relu(net))
        net = torch.cat([net, net.amax(dim=1, keepdim=True).expand_as(net)], dim=-1)
        net = self.fc3(F.relu(net)).amax(dim=1)
        return self.fc_mean(net), self.fc_log_std(net)


class ConditionalBatchNorm(nn.Module):
    """BatchNorm without its own affine, scaled and shifted by linear maps of the shape code.

    In eval mode the normalisation is a fixed affine map, so `fold(code)` turns the whole layer into a
    per-object (scale, shift) pair that mesh extraction reuses for every query of that object.
    """

    def __init__(self, code_dim: int, features: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(features, affine=False)
        self.gamma, self.beta = nn.Linear(code_dim, features), nn.Linear(code_dim, features)
        # The code modulates from the first step (default weights), around the identity (scale 1,
        # shift 0): with zero weights the decoder learns to lean on z alone, which is 0 at test.
        nn.init.ones_(self.gamma.bias)
        nn.init.zeros_(self.beta.bias)

    def forward(self, x: Tensor, code: Tensor) -> Tensor:
        """x: (B, T, F), code: (B, D_s) -> (B, T, F); statistics over all B*T points."""
        normed = self.bn(x.reshape(-1, x.shape[-1])).reshape(x.shape)
        return normed * self.gamma(code).unsqueeze(1) + self.beta(code).unsqueeze(1)

    def fold(self, code: Tensor) -> tuple[Tensor, Tensor]:
        """Eval-mode (scale, shift), each (B, F): forward(x) == x * scale + shift."""
        inv_std = torch.rsqrt(self.bn.running_var + self.bn.eps)
        scale = self.gamma(code) * inv_std
        return scale, self.beta(code) - self.bn.running_mean * scale


class CBNBlock(nn.Module):
    """x + fc1(relu(cbn1(fc0(relu(cbn0(x)))))), Occupancy Networks' conditional residual block."""

    def __init__(self, code_dim: int, width: int):
        super().__init__()
        self.cbn0, self.cbn1 = ConditionalBatchNorm(code_dim, width), ConditionalBatchNorm(code_dim, width)
        self.fc0, self.fc1 = nn.Linear(width, width), nn.Linear(width, width)
        nn.init.zeros_(self.fc1.weight)

    def forward(self, x: Tensor, code: Tensor) -> Tensor:
        return x + self.fc1(F.relu(self.cbn1(self.fc0(F.relu(self.cbn0(x, code))), code)))


class OccupancyDecoder(nn.Module):
    """p(o | p, z, code): occupancy logits of query points conditioned on a shape code.

    The points and z are mapped to `width` and summed (paper §3.3), then 5 CBN blocks and a final
    CBN -> ReLU -> linear give one logit per point.
    """

    def __init__(self, code_dim: int = 512, latent_dim: int = 32, width: int = 256, num_blocks: int = 5):
        super().__init__()
        self.latent_dim = latent_dim
        self.fc_p, self.fc_z = nn.Linear(3, width), nn.Linear(latent_dim, width)
        self.blocks = nn.ModuleList(CBNBlock(code_dim, width) for _ in range(num_blocks))
        self.cbn_out = ConditionalBatchNorm(code_dim, width)
        self.fc_out = nn.Linear(width, 1)

    def forward(self, points: Tensor, z: Tensor, code: Tensor) -> Tensor:
        """points: (B, T, 3), z: (B, L), code: (B, D_s) -> logits (B, T)."""
        net = self.fc_p(points) + self.fc_z(z).unsqueeze(1)
        for block in self.blocks:
            net = block(net, code)
        return self.fc_out(F.relu(self.cbn_out(net, code))).squeeze(-1)

    @torch.no_grad()
    def fold(self, code: Tensor, z: Tensor | None = None, dtype: torch.dtype = torch.float32) -> dict[str, Tensor]:
        """Per-object constants of the eval-mode decoder, for `query`.

        In eval mode every CBN is a per-object affine map, so for each object: the second CBN of a
        block merges into the block's first linear layer (its weight scaled column-wise), and the
        biases that the residual stream accumulates (fc_p, z's contribution, each fc1) move into
        the shifts of the CBNs that read the stream. The stream then carries no bias, and a block
        costs two matrix products and one scale-shift-ReLU.

        code: (B, D_s), z: (B, L) or None for z = 0 (the test-time choice) -> dict of (B, ·)
        tensors: s{i}, t{i} (B, F) the first CBN of block i and d{i} (B, F, F) diag(s{i}); w{i}
        (B, F, F), b{i} (B, F) its folded first linear layer (x @ w.T + b, w laid out as
        nn.Linear's); u{i} (B, F, F) its second linear layer's weight, one (F, F) view shared by all
        objects (x @ u.T); s_out, t_out, d_out the last CBN; w_out (B, F) the output layer's weight. dtype:
        what the blocks and the output layer's product compute in (bfloat16: see
        `rfdnet.model.precision`); the folding itself runs in float32.
        """
        if z is None:
            z = code.new_zeros(code.shape[0], self.latent_dim)
        stream_bias = self.fc_p.bias + self.fc_z(z)
        folded = {}
        for i, block in enumerate(self.blocks):
            s0, t0 = block.cbn0.fold(code)
            s1, t1 = block.cbn1.fold(code)
            folded[f"s{i}"], folded[f"t{i}"], folded[f"d{i}"] = s0, t0 + s0 * stream_bias, torch.diag_embed(s0)
            folded[f"w{i}"] = block.fc0.weight.unsqueeze(0) * s1.unsqueeze(2)
            folded[f"b{i}"] = block.fc0.bias * s1 + t1
            folded[f"u{i}"] = block.fc1.weight.to(dtype).expand(code.shape[0], -1, -1)
            stream_bias = stream_bias + block.fc1.bias
        s_out, t_out = self.cbn_out.fold(code)
        folded["s_out"], folded["t_out"] = s_out, t_out + s_out * stream_bias
        folded["d_out"] = torch.diag_embed(s_out)
        folded["w_out"] = self.fc_out.weight[0].expand(code.shape[0], -1)
        return {name: value.to(dtype) for name, value in folded.items()}

    @torch.no_grad()
    def query(self, points: Tensor, objects: Tensor, folded: dict[str, Tensor]) -> Tensor:
        """Eval-mode logits of a flat batch of queries from many objects (mesh extraction).

        points: (Q, 3) canonical, objects: (Q,) int64 row into `folded` -> (Q,); equals forward()
        in eval mode. Runs of equal `objects` share one object's constants.
        """
        out = points.new_empty(len(points))
        ids, counts = torch.unique_consecutive(objects, return_counts=True)
        start = 0
        for obj, count in zip(ids.tolist(), counts.tolist()):
            const = {name: value[obj] for name, value in folded.items()}
            # Chunks of a few thousand points keep the (T, width) activations in cache: measured
            # about 3x faster on CPU than one big batch.
            for lo in range(start, start + count, QUERY_CHUNK):
                hi = min(lo + QUERY_CHUNK, start + count)
                out[lo:hi] = self._query_one(points[lo:hi], const)
            start += count
        return out

    def _query_one(self, points: Tensor, c: dict[str, Tensor]) -> Tensor:
        """The folded decoder for the queries of one object. points: (T, 3) -> (T,) float32.

        The first layer stays in float32: bfloat16 would round the coordinates to a fraction of a
        128^3 cell. The output layer's product accumulates in float32 inside the kernel whatever
        the dtype, so bfloat16 rounds only the logit, by at most 2^-9 of it: under 0.003 at the
        iso-levels of thresholds 0.2 to 0.8 (|logit| < 1.4), where the mesh is.
        """
        # The residual stream, its biases folded into the shifts.
        net = (points @ self.fc_p.weight.t()).to(c["w0"].dtype)
        for i in range(len(self.blocks)):
            h = scale_shift_relu(net, c[f"s{i}"], c[f"t{i}"], c[f"d{i}"])
            h = linear_relu(h, c[f"w{i}"], c[f"b{i}"])
            if net.dtype == torch.float32:  # oneDNN's product: 1.7x torch's where its BLAS is slow
                net.add_(linear(h, c[f"u{i}"]))
            else:  # bfloat16: one rounding of the sum, as addmm_ gives
                net.addmm_(h, c[f"u{i}"].t())
        net = scale_shift_relu(net, c["s_out"], c["t_out"], c["d_out"])
        return torch.mv(net, c["w_out"]).float() + self.fc_out.bias


def kl_per_dimension(mean: Tensor, log_std: Tensor) -> Tensor:
    """KL(N(mean, exp(log_std)^2) || N(0, 1)) of each latent dimension. (..., L), (..., L) -> (..., L)."""
    return 0.5 * (mean.pow(2) + torch.exp(2 * log_std) - 1 - 2 * log_std)


def kl_standard_normal(mean: Tensor, log_std: Tensor) -> Tensor:
    """KL(N(mean, exp(log_std)^2) || N(0, I)) per row. (B, L), (B, L) -> (B,)."""
    return kl_per_dimension(mean, log_std).sum(dim=-1)
