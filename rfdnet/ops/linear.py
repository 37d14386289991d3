"""The occupancy decoder's layers: x @ weight.T, relu(x @ weight.T + bias) and relu(x * scale + shift),
each one oneDNN kernel on CPUs where that pays, beside plain-torch references."""

from __future__ import annotations

import torch
from torch import Tensor

# oneDNN's linear with the bias and ReLU in the product's epilogue, the kernel torch's inductor
# compiles CPU linears to. On (8192, 128) x (128, 128), one thread: 2x faster than the reference in
# bfloat16, 1.1x in float32 (docs/results/ops.md).
_ONEDNN_LINEAR = getattr(torch.ops.mkldnn, "_linear_pointwise", None) if torch.backends.mkldnn.is_available() else None


def _onednn_linear(x: Tensor, weight: Tensor, bias: Tensor | None, post_op: str) -> Tensor | None:
    """oneDNN's x @ weight.T + bias, then `post_op` ("none" or "relu"); None where it cannot run: not
    on CPU, no oneDNN in this torch, or a dtype this CPU lacks (bfloat16 without its instructions)."""
    if _ONEDNN_LINEAR is None or x.device.type != "cpu":
        return None
    try:
        return _ONEDNN_LINEAR(x, weight, bias, post_op, [], "")
    except RuntimeError:
        return None


def linear_relu(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """relu(x @ weight.T + bias) without autograd. x: (T, C_in), weight: (C_out, C_in), bias: (C_out,)
    -> (T, C_out), in x's dtype.

    CPU: oneDNN's fused kernel (where this torch build or CPU lacks it, the reference); other
    devices: the reference.
    """
    out = _onednn_linear(x, weight, bias, "relu")
    return out if out is not None else linear_relu_reference(x, weight, bias)


def linear(x: Tensor, weight: Tensor) -> Tensor:
    """x @ weight.T without autograd. x: (T, C_in), weight: (C_out, C_in) -> (T, C_out), in x's dtype.

    CPU: oneDNN's kernel. torch's own CPU product goes through a BLAS that takes a slow path on
    some CPUs: on (8192, 128) x (128, 128) in float32, 2 threads of an AMD EPYC (AVX-512), 1.6 ms
    against oneDNN's 0.68 ms, the same numbers (measured when it came in). Other devices, or a
    torch without oneDNN: the reference.
    """
    out = _onednn_linear(x, weight, None, "none")
    return out if out is not None else linear_reference(x, weight)


def linear_reference(x: Tensor, weight: Tensor) -> Tensor:
    """Plain torch, any device; the oracle for `linear`."""
    return x @ weight.t()


def linear_relu_reference(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Plain torch, any device; the oracle for `linear_relu`."""
    return torch.addmm(bias, x, weight.t()).relu_()


def scale_shift_relu(x: Tensor, scale: Tensor, shift: Tensor, scale_matrix: Tensor | None = None) -> Tensor:
    """relu(x * scale + shift) per channel without autograd (an eval-mode batch norm and its ReLU).
    x: (T, C), scale and shift: (C,) -> (T, C), in x's dtype. scale_matrix: diag(scale) in x's
    dtype, for a caller that applies one scale many times (building it costs a fifth of the product).

    bfloat16 on CPU: the fused linear above with diag(scale) as its weight. torch's element-wise
    kernels convert bfloat16 to float32 and back in each of the two passes, so one oneDNN product
    with a (C, C) diagonal is faster: on (8192, 128), one thread, 1.7x (docs/results/ops.md).
    Other dtypes and devices: the reference.
    """
    if x.dtype == torch.bfloat16:
        out = _onednn_linear(x, torch.diag(scale) if scale_matrix is None else scale_matrix, shift, "relu")
        if out is not None:
            return out
    return scale_shift_relu_reference(x, scale, shift)


def scale_shift_relu_reference(x: Tensor, scale: Tensor, shift: Tensor) -> Tensor:
    """Plain torch, any device; the oracle for `scale_shift_relu`."""
    return torch.addcmul(shift, x, scale).relu_()
