"""VOC07 11-point AP of one class against a plain transcription of the reference's evaluation
(VoteNet's eval_det_cls and voc_ap with use_07_metric, which RfD-Net's code calls), to 1e-9. Ties in
score are broken by numpy's default argsort on both sides, as the reference breaks them."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rfdnet.eval.ap import average_precision, match_detections


def reference_voc07_ap(scores: list[np.ndarray], overlaps: list[np.ndarray], threshold: float) -> float:
    """The reference's loop: detections of every image in image order, sorted by np.argsort of the
    negated confidences; each takes its image's best GT, a true positive when over the threshold
    and not yet taken; then precision, recall and the mean of the best precision at the 11 levels."""
    image_of = [s for s, per_image in enumerate(scores) for _ in per_image]
    row_of = [i for per_image in scores for i in range(len(per_image))]
    confidence = np.array([c for per_image in scores for c in per_image], dtype=np.float64)
    npos = sum(o.shape[1] for o in overlaps)
    taken = [np.zeros(o.shape[1], dtype=bool) for o in overlaps]
    tp, fp = np.zeros(len(confidence)), np.zeros(len(confidence))
    for d, k in enumerate(np.argsort(-confidence)):
        row = overlaps[image_of[k]][row_of[k]]
        best = -np.inf
        if row.size:
            best, j = row.max(), int(row.argmax())
        if best > threshold and not taken[image_of[k]][j]:
            tp[d] = 1.0
            taken[image_of[k]][j] = True
        else:
            fp[d] = 1.0
    tp, fp = np.cumsum(tp), np.cumsum(fp)
    recall = tp / float(npos)
    precision = tp / np.maximum(tp + fp, np.finfo(np.float64).eps)
    ap = 0.0
    for level in np.arange(0.0, 1.1, 0.1):
        ap += (0.0 if np.sum(recall >= level) == 0 else np.max(precision[recall >= level])) / 11.0
    return ap


@st.composite
def ranked_detections(draw):
    """Images with detections (scores from few values: many ties) and GT objects (at least one)."""
    num_images = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    num_gt = [int(n) for n in rng.integers(0, 6, num_images)]
    if sum(num_gt) == 0:
        num_gt[0] = 1
    scores = [rng.integers(0, draw(st.integers(1, 6)), int(rng.integers(0, 25))) / 5.0 for _ in range(num_images)]
    # Overlaps in quarters half the time: some sit exactly at a threshold, and rows tie for their best GT.
    quarters = draw(st.booleans())
    overlaps = [rng.integers(0, 5, (len(s), g)) / 4 if quarters else rng.random((len(s), g))
                for s, g in zip(scores, num_gt)]
    return scores, overlaps, draw(st.sampled_from([0.25, 0.5]))


@settings(max_examples=300, deadline=None)
@given(ranked_detections())
def test_voc07_ap_is_the_reference_s_on_any_input(case):
    scores, overlaps, threshold = case
    ranked, tp = match_detections(scores, overlaps, threshold)
    ours = average_precision(ranked, tp, sum(o.shape[1] for o in overlaps), "voc07")
    assert abs(ours - reference_voc07_ap(scores, overlaps, threshold)) <= 1e-9


def test_a_recall_of_exactly_three_tenths_misses_the_third_level():
    # 3 true positives of 10 objects: recall 0.3 < np.arange(0, 1.1, 0.1)[3] = 0.30000000000000004,
    # so only the levels 0, 0.1 and 0.2 see precision 1.
    assert average_precision(np.array([0.9, 0.8, 0.7]), np.array([True, True, True]), 10, "voc07") == 3 / 11
