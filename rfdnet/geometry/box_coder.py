"""VoteNet's box parameterisation: heading as bin + residual, size as class cluster + residual.

Heading bins are centred at k * 2pi / NH (k = 0..NH-1), so a residual lies in [-pi/NH, pi/NH).
There is one size cluster per class, the class's mean size; the residual is size - mean size.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def encode_heading(heading: Tensor, num_bins: int) -> tuple[Tensor, Tensor]:
    """heading: (...,) radians -> bin (...,) int64 and residual (...,) radians from the bin centre."""
    bin_size = 2 * math.pi / num_bins
    shifted = torch.remainder(heading + bin_size / 2, 2 * math.pi)
    bins = torch.div(shifted, bin_size, rounding_mode="floor").clamp(max=num_bins - 1)
    residual = shifted - bins * bin_size - bin_size / 2
    return bins.long(), residual


def decode_heading(bins: Tensor, residual: Tensor, num_bins: int) -> Tensor:
    """Inverse of encode_heading: bins (...,) int, residual (...,) radians -> (...,) in [-pi, pi)."""
    angle = bins.to(residual.dtype) * (2 * math.pi / num_bins) + residual
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def encode_size(sizes: Tensor, classes: Tensor, mean_sizes: Tensor) -> Tensor:
    """sizes: (..., 3), classes: (...,) int, mean_sizes: (NS, 3) -> residuals (..., 3) metres."""
    return sizes - mean_sizes[classes]


def decode_size(classes: Tensor, residuals: Tensor, mean_sizes: Tensor) -> Tensor:
    """Inverse of encode_size: classes (...,), residuals (..., 3) -> sizes (..., 3)."""
    return mean_sizes[classes] + residuals
