"""The occupancy decoder's fused linear layer: relu(x @ weight.T + bias) in one pass over x."""

from __future__ import annotations

import torch
from torch import Tensor

# oneDNN's linear with the bias and ReLU in the product's epilogue, the kernel torch's inductor
# compiles CPU linears to. On (8192, 128) x (128, 128), one thread: 2x faster than the reference in
# bfloat16, 1.1x in float32 (docs/results/ops.md).
_ONEDNN_LINEAR = getattr(torch.ops.mkldnn, "_linear_pointwise", None) if torch.backends.mkldnn.is_available() else None


def linear_relu(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """relu(x @ weight.T + bias) without autograd. x: (T, C_in), weight: (C_out, C_in), bias: (C_out,)
    -> (T, C_out), in x's dtype.

    CPU: oneDNN's fused kernel (where this torch build or CPU lacks it, the reference); other
    devices: the reference.
    """
    if _ONEDNN_LINEAR is not None and x.device.type == "cpu":
        try:
            return _ONEDNN_LINEAR(x, weight, bias, "relu", [], "")
        except RuntimeError:  # e.g. bfloat16 on a CPU without bfloat16 instructions
            pass
    return linear_relu_reference(x, weight, bias)


def linear_relu_reference(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Plain torch, any device; the oracle for `linear_relu`."""
    return torch.addmm(bias, x, weight.t()).relu_()
