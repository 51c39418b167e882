"""The three buffers a ray-casting pass writes (docs/method.md, step 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class RayBuffers:
    """Per-pixel output of the ray caster, row 0 at the top of the image.

    Attributes:
        color: (H, W, 4) float32, the composited RGB (premultiplied by alpha, i.e. not yet
            over any background) and the accumulated alpha, before any VOM effect.
        depth: (H, W) float32 normalized view depth z in [0, 1]: 0 at the near side of the
            volume's bounding box, 1 at its far side, linear along the view direction, taken
            at the first sample where accumulated opacity reaches the opacity threshold.
            Background (the ray never reaches the threshold) holds exactly 1.0.
        ids: (H, W) int32 label id at that same sample (nearest voxel); 0 for background or
            unlabeled.
        normal: (H, W, 3) float32 unit world-space normal at the depth sample, or None when
            not asked for (``raycast(..., normals=True)``): the sum of the world gradients of
            the visible samples up to and including the depth sample, each turned to face
            the viewer and weighted by its compositing weight ``(1 - A) * alpha``,
            normalized; ``-view direction`` where that sum vanishes; zeros on background.
            Occlusion operators in object space (``vom-volume``) read it.
    """

    color: np.ndarray
    depth: np.ndarray
    ids: np.ndarray
    normal: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape  # type: ignore[return-value]

    @property
    def foreground(self) -> np.ndarray:
        """Pixels whose ray reached the opacity threshold."""
        return self.depth < 1.0
