"""demos layer: demonstrations (a validated container, npz I/O) and the LASA loader."""

from dsrl_drake.demos.demonstrations import LASA_SHAPES, Demonstrations, load_lasa

__all__ = ["LASA_SHAPES", "Demonstrations", "load_lasa"]
