"""rfdnet: point scene understanding by semantic instance reconstruction (RfD-Net, CVPR 2021)."""

from rfdnet.classes import CLASS_NAMES, NUM_CLASSES

__version__ = "0.1.0"
__all__ = ["CLASS_NAMES", "NUM_CLASSES", "__version__"]
