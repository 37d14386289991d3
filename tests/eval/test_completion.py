import numpy as np
import pytest
import trimesh

from rfdnet.eval.completion import mesh_iou


def test_mesh_iou_of_cubes_offset_by_half_a_side_is_one_third():
    a = trimesh.creation.box((1.0, 1.0, 1.0))
    b = trimesh.creation.box((1.0, 1.0, 1.0))
    b.apply_translation([0.5, 0.0, 0.0])
    # A voxel of 4.7 cm shifts each face by at most one voxel: IoU within a few percent of 1/3.
    assert mesh_iou(a, b) == pytest.approx(1 / 3, abs=0.03)
    assert mesh_iou(a, b) == pytest.approx(mesh_iou(b, a), abs=1e-9)
    assert mesh_iou(a, a) == pytest.approx(1.0)
    far = trimesh.creation.box((1.0, 1.0, 1.0))
    far.apply_translation([3.0, 0.0, 0.0])
    assert mesh_iou(a, far) == 0.0


def test_mesh_iou_counts_the_cells_inside_and_the_cells_the_surface_crosses():
    from rfdnet.eval.voxelize import solid_occupancy

    size = 0.047
    a = trimesh.creation.cylinder(radius=0.4, height=0.7)
    a.apply_transform(trimesh.transformations.rotation_matrix(0.4, [1, 1, 0]))
    a.apply_translation([1.03, -0.51, 0.62])
    b = trimesh.creation.icosphere(subdivisions=3, radius=0.45)
    b.apply_translation([1.31, -0.32, 0.55])

    def cells(mesh):  # brute force: every lattice cell with its centre inside or a surface sample in it
        lo, hi = np.floor(mesh.bounds[0] / size), np.ceil(mesh.bounds[1] / size)
        grid = np.stack(np.meshgrid(*[np.arange(l, h) for l, h in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
        inside = grid[solid_occupancy(mesh, (grid + 0.5) * size)]
        surface = np.floor(trimesh.sample.sample_surface(mesh, 400_000, seed=0)[0] / size)
        return {tuple(c) for c in np.concatenate([inside, surface]).astype(int)}

    ca, cb = cells(a), cells(b)
    expected = len(ca & cb) / len(ca | cb)
    assert 0.1 < expected < 0.9
    assert mesh_iou(a, b) == pytest.approx(expected, abs=0.01)


def test_mesh_iou_keeps_parts_thinner_than_a_voxel():
    plate = trimesh.creation.box((1.0, 0.6, 0.02))  # a table top, 2 cm thick
    plate.apply_translation([0.3, 0.2, 0.75])
    shifted = plate.copy()
    shifted.apply_translation([0.25, 0.0, 0.0])
    assert mesh_iou(plate, plate) == pytest.approx(1.0)
    assert 0.5 < mesh_iou(plate, shifted) < 0.8  # three quarters overlap, within a voxel's error


def test_completion_map_matches_by_mesh_iou():
    from rfdnet.eval.completion import evaluate_completion

    def cube(x, size=1.0):
        mesh = trimesh.creation.box((size, size, size))
        mesh.apply_translation([x, 0, 0])
        return mesh

    gts = [{"meshes": [cube(0.0), cube(3.0)], "classes": [1, 1]}]
    # A good mesh (IoU 1), one at IoU 1/3 (counts at 0.25 only), and a false positive far away.
    preds = [{"meshes": [cube(0.0), cube(3.5), cube(9.0)], "classes": [1, 1, 1], "scores": [0.9, 0.8, 0.7]}]
    result = evaluate_completion(preds, gts)
    assert result[0.25]["AR"]["chair"] == 1.0
    assert result[0.5]["AR"]["chair"] == 0.5
    assert result[0.25]["mAP"] == 1.0  # both GTs found before the false positive
    assert result[0.5]["mAP"] == pytest.approx(6 / 11)  # VOC07: precision 1 up to recall 0.5


def test_scene_voxel_size_is_the_scan_height_over_46():
    from rfdnet.eval.completion import scene_voxel_size

    points = np.array([[0.0, 0.0, 0.1], [3.0, 1.0, 2.4], [1.0, 5.0, 1.0]])
    assert scene_voxel_size(points) == pytest.approx(2.3 / 46)
