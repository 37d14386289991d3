import numpy as np
import pytest
import trimesh

from rfdnet.data.shape_sampling import surface_points
from rfdnet.eval.reconstruction import chamfer_and_fscore, occupancy_iou, reconstruction_metrics, voxel_iou


def test_identical_shapes_score_perfectly():
    mesh = trimesh.creation.box((1.0, 1.0, 1.0))
    rng = np.random.default_rng(0)
    metrics = reconstruction_metrics(mesh, mesh, np.array([0.5, 1.0, 0.8]), surface_points(mesh, 5000, rng), rng)
    assert metrics["iou_16"] == metrics["iou_32"] == metrics["iou_64"] == 1.0
    assert metrics["chamfer_l1"] < 0.01
    assert metrics["fscore@0.02"] > 0.95


def test_voxel_iou_of_half_box():
    full = trimesh.creation.box((1.0, 1.0, 1.0))
    half = trimesh.creation.box((0.5, 1.0, 1.0))
    half.apply_translation([-0.25, 0, 0])
    for r in (16, 32, 64):
        assert voxel_iou(half, full, r) == pytest.approx(0.5, abs=1e-9)
    assert voxel_iou(trimesh.Trimesh(), full, 32) == 0.0


def test_occupancy_iou_counts():
    assert occupancy_iou([1, 1, 0, 0], [1, 0, 1, 0]) == pytest.approx(1 / 3)


def test_chamfer_of_shifted_points_is_the_shift_over_the_diagonal():
    gt = np.random.default_rng(1).uniform(-0.5, 0.5, size=(2000, 3)) * [1, 1, 0]  # a plane z = 0
    pred = gt + [0, 0, 0.1]
    size = np.array([2.0, 2.0, 1.0])
    chamfer, fscores = chamfer_and_fscore(pred, gt, size)
    assert chamfer == pytest.approx(0.1 * 1.0 / 3.0, rel=1e-6)  # 0.1 canonical = 0.1 m over diag 3 m
    assert fscores[0.02] == 0.0


def test_voxelising_many_live_meshes_keeps_no_embree_scene_alive():
    """Embree crashes the process once about a thousand of its scenes are alive (trimesh #2410);
    an evaluation holds that many meshes, so each query's scene must go with the query."""
    from rfdnet.eval.voxelize import solid_occupancy

    base = trimesh.creation.icosphere(subdivisions=1)
    points = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.7, 0.7, 0.7]])  # the last: in the bounds, outside
    meshes = []
    for i in range(1500):
        meshes.append(trimesh.Trimesh(base.vertices * (1 + i * 1e-4), base.faces, process=False))
        assert solid_occupancy(meshes[-1], points).tolist() == [True, True, False]
