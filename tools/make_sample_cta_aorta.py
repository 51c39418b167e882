"""Build vomkit's built-in sample ``cta-aorta`` from TotalSegmentator's CTA test data.

    python tools/make_sample_cta_aorta.py ../shared/data/cta-aorta

The CT is copied byte for byte; its non-empty vessel and bone masks become one 3D Slicer
label map (``labels.seg.nrrd``: one id, name and color per structure) on the CT's grid. The
lumen masks are parts of the aorta and are left out, so that ``aorta`` is the whole vessel.
Source: TotalSegmentator (Wasserthal et al., 2023), test fixtures, Apache-2.0.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from vomkit import io
from vomkit.io.writers import write_volume
from vomkit.volume import Structure

#: (file stem, color): the structures of the sample, in id order (1, 2, ...).
STRUCTURES = (
    ("aorta", (0.85, 0.1, 0.1)),
    ("brachiocephalic_trunk", (0.95, 0.55, 0.1)),
    ("common_carotid_artery_left", (0.95, 0.8, 0.2)),
    ("subclavian_artery_left", (0.6, 0.3, 0.8)),
    ("celiac_trunk", (0.2, 0.6, 0.9)),
    ("superior_mesenteric_artery", (0.1, 0.7, 0.5)),
    ("vertebrae_T12", (0.9, 0.9, 0.8)),
)
OUT = Path(__file__).resolve().parents[1] / "src" / "vomkit" / "data" / "cta-aorta"


def main(source: Path) -> None:
    ct = io.load(source / "ct.nii.gz")
    labels = np.zeros(ct.shape, dtype=np.uint8)
    structures = []
    for sid, (stem, color) in enumerate(STRUCTURES, start=1):
        mask = io.load_labels(source / "labels" / f"{stem}.nii.gz", ct).labels > 0
        if not mask.any():
            raise SystemExit(f"{stem}: empty mask")
        labels[mask & (labels == 0)] = sid  # earlier structures win where masks overlap
        structures.append(Structure(id=sid, name=stem, color=color))
    OUT.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source / "ct.nii.gz", OUT / "ct.nii.gz")
    write_volume(OUT / "labels.seg.nrrd", labels, ct.affine, tuple(structures))
    print(f"wrote {OUT}: ct.nii.gz, labels.seg.nrrd ({len(structures)} structures)")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "../shared/data/cta-aorta"))
