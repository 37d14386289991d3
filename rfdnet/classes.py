"""The 8 object classes of RfD-Net (ScanNet / Scan2CAD benchmark), in their fixed order (contract)."""

from __future__ import annotations

import numpy as np

CLASS_NAMES: tuple[str, ...] = (
    "table", "chair", "bookshelf", "sofa", "trash_bin", "cabinet", "display", "bathtub",
)
NUM_CLASSES = len(CLASS_NAMES)
CLASS_IDS: dict[str, int] = {name: i for i, name in enumerate(CLASS_NAMES)}
BACKGROUND_ID = -1  # background, walls, floor and objects of other kinds

# Mean box sizes (forward x left x up, metres) of the reference data; procedural furniture is drawn
# around these, and a detector uses the means of its own training split instead.
REFERENCE_MEAN_SIZES = np.array(
    [
        [0.73, 1.25, 0.66],  # table
        [0.58, 0.55, 0.85],  # chair
        [0.34, 1.07, 1.34],  # bookshelf
        [0.89, 1.69, 0.77],  # sofa
        [0.28, 0.37, 0.46],  # trash_bin
        [0.57, 0.96, 1.00],  # cabinet
        [0.16, 0.61, 0.48],  # display
        [0.52, 0.85, 0.44],  # bathtub
    ],
    dtype=np.float32,
)

# RGB in [0, 1], one per class, for renders and the viewer.
CLASS_COLORS = np.array(
    [
        [0.89, 0.47, 0.16],  # table: orange
        [0.20, 0.47, 0.80],  # chair: blue
        [0.55, 0.34, 0.20],  # bookshelf: brown
        [0.80, 0.20, 0.33],  # sofa: red
        [0.45, 0.45, 0.45],  # trash_bin: grey
        [0.33, 0.66, 0.30],  # cabinet: green
        [0.60, 0.30, 0.75],  # display: purple
        [0.15, 0.70, 0.75],  # bathtub: teal
    ],
    dtype=np.float32,
)


def class_id(name: str) -> int:
    """Id of a class name; raises KeyError for names outside the 8 classes."""
    return CLASS_IDS[name]
