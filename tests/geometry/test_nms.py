import numpy as np
import pytest

from rfdnet.geometry.boxes import iou_3d
from rfdnet.geometry.nms import nms_3d, per_class_proposals


def cube(x, y=0.0, heading=0.0):
    return [x, y, 0.5, 1.0, 1.0, 1.0, heading]


def test_suppresses_overlapping_and_orders_by_score():
    boxes = np.array([cube(0.0), cube(0.5), cube(5.0), cube(-0.25)])
    scores = np.array([0.5, 0.4, 0.9, 0.8])
    # order 2 (0.9), 3 (0.8), 0 (0.5), 1 (0.4); IoU(3, 0) = 0.75/1.25 = 0.6 -> 0 suppressed;
    # IoU(3, 1) = 0.25/1.75 < 0.25 -> 1 survives (its IoU 1/3 with 0 no longer counts).
    assert nms_3d(boxes, scores).tolist() == [2, 3, 1]


def test_threshold_is_strict():
    boxes = np.array([cube(0.0), cube(0.6)])  # IoU = 0.4 / 1.6 = 0.25 exactly
    assert iou_3d(boxes[:1], boxes[1:])[0, 0] == pytest.approx(0.25)
    assert nms_3d(boxes, np.array([0.9, 0.8]), iou_threshold=0.25 + 1e-9).tolist() == [0, 1]
    assert nms_3d(boxes, np.array([0.9, 0.8]), iou_threshold=0.2).tolist() == [0]


def test_class_aware_keeps_other_classes():
    boxes = np.array([cube(0.0), cube(0.1), cube(0.2), cube(0.0, heading=0.1)])
    scores = np.array([0.9, 0.95, 0.7, 0.6])
    classes = np.array([1, 2, 1, 2])
    # class 1: 0 suppresses 2; class 2: 1 suppresses 3; merged by score
    assert nms_3d(boxes, scores, classes=classes).tolist() == [1, 0]
    assert nms_3d(boxes, scores).tolist() == [1]


def test_ties_keep_index_order_and_empty_input():
    boxes = np.array([cube(0.0), cube(3.0), cube(6.0)])
    assert nms_3d(boxes, np.array([0.5, 0.5, 0.5])).tolist() == [0, 1, 2]
    assert nms_3d(boxes, np.array([0.5, 0.5, 0.5]), classes=np.array([2, 1, 0])).tolist() == [0, 1, 2]
    assert nms_3d(np.zeros((0, 7)), np.zeros(0), classes=np.zeros(0, int)).tolist() == []


def test_per_class_proposals():
    boxes = np.array([cube(0.0), cube(0.1), cube(4.0), cube(8.0)])
    objectness = np.array([0.9, 0.8, 0.6, 0.01])
    class_probs = np.array([[0.7, 0.3], [0.2, 0.8], [0.9, 0.1], [1.0, 0.0]])
    out_boxes, classes, scores = per_class_proposals(boxes, objectness, class_probs, iou_threshold=0.25)
    # proposal 3 is under the objectness floor; 0 and 1 overlap but have different best classes,
    # so NMS keeps both; each survivor appears once per class with objectness * probability.
    expected = sorted(
        [(0.63, 0, 0), (0.27, 1, 0), (0.16, 0, 1), (0.64, 1, 1), (0.54, 0, 2), (0.06, 1, 2)], reverse=True
    )
    np.testing.assert_allclose(scores, [e[0] for e in expected])
    assert classes.tolist() == [e[1] for e in expected]
    np.testing.assert_allclose(out_boxes, boxes[[e[2] for e in expected]])


def test_per_class_proposals_suppresses_same_best_class():
    boxes = np.array([cube(0.0), cube(0.1)])
    _, classes, scores = per_class_proposals(boxes, np.array([0.5, 0.9]), np.array([[0.6, 0.4], [0.9, 0.1]]))
    np.testing.assert_allclose(scores, [0.81, 0.09])
    assert classes.tolist() == [0, 1]


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        nms_3d(np.zeros((3, 7)), np.zeros(2))
    with pytest.raises(ValueError):
        nms_3d(np.zeros((3, 6)), np.zeros(3))
    with pytest.raises(ValueError):
        per_class_proposals(np.zeros((3, 7)), np.ones(3), np.ones((2, 8)))
