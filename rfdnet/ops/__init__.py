"""PointNet++ point ops and the decoder's fused layers: a fast CPU path beside a plain-torch
reference for each (any device)."""

from rfdnet.ops.ball_query import ball_query, ball_query_reference
from rfdnet.ops.grouping import gather_points, gather_points_reference, group_points, group_points_reference
from rfdnet.ops.interpolate import (
    interpolation_weights,
    three_interpolate,
    three_interpolate_reference,
    three_nn,
    three_nn_reference,
)
from rfdnet.ops.linear import (
    linear,
    linear_reference,
    linear_relu,
    linear_relu_reference,
    scale_shift_relu,
    scale_shift_relu_reference,
)
from rfdnet.ops.sampling import furthest_point_sample, furthest_point_sample_reference

__all__ = [
    "ball_query",
    "ball_query_reference",
    "furthest_point_sample",
    "furthest_point_sample_reference",
    "gather_points",
    "gather_points_reference",
    "group_points",
    "group_points_reference",
    "interpolation_weights",
    "linear",
    "linear_reference",
    "linear_relu",
    "linear_relu_reference",
    "scale_shift_relu",
    "scale_shift_relu_reference",
    "three_interpolate",
    "three_interpolate_reference",
    "three_nn",
    "three_nn_reference",
]
