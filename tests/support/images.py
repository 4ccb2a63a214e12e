"""Reading figures back: how many pixels of a PNG have a given colour."""

from __future__ import annotations

import matplotlib.colors
import matplotlib.image
import numpy as np

__all__ = ["pixels", "tinted"]


def pixels(png, color, tol: float = 0.02) -> int:
    """Pixels of the image file ``png`` within ``tol`` (per RGB channel, 0..1) of the
    matplotlib colour ``color`` (e.g. ``"tab:red"``)."""
    image = matplotlib.image.imread(png)
    rgb = np.array(matplotlib.colors.to_rgb(color))
    return int(np.sum(np.all(np.abs(image[..., :3] - rgb) <= tol, axis=-1)))


def tinted(png, channel: str, by: float = 0.2) -> int:
    """Pixels of the image file ``png`` whose ``channel`` (``"r"``, ``"g"`` or ``"b"``)
    exceeds both others by more than ``by`` (0..1): a line of that hue, antialiased or
    drawn over itself, counts whatever its exact shade."""
    image = matplotlib.image.imread(png)[..., :3]
    k = "rgb".index(channel)
    others = np.delete(image, k, axis=-1)
    return int(np.sum(image[..., k] - others.max(axis=-1) > by))
