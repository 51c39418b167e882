"""Writing a Volume (or its label map) with its geometry: NIfTI through nibabel, NRRD through
pynrrd. Used by ``vomkit convert`` so that a loaded scan can be checked in other tools.

Both writers take a ``(z, y, x)`` array and the Volume's RAS+ affine. NIfTI stores that affine
as both sform and qform (code 1, scanner). NRRD stores ``space: left-posterior-superior``
with the directions and origin converted to LPS, as 3D Slicer and ITK write it; a label map
written to ``.seg.nrrd`` also gets Slicer's ``Segment{i}_...`` fields from ``structures``.
Writes are atomic (:func:`vomkit.outputs.write_atomic`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..outputs import write_atomic
from ..volume import Structure

NIFTI_SUFFIXES = (".nii", ".nii.gz")
NRRD_SUFFIXES = (".nrrd",)
OME_ZARR_SUFFIXES = (".ome.zarr", ".zarr")
_RAS_TO_LPS = np.array([-1.0, -1.0, 1.0])


def output_format(path: Path) -> str:
    """``"nifti"``, ``"nrrd"`` or ``"ome-zarr"`` from the file name; anything else is a
    ParameterError. (:func:`vomkit.io.omezarr.write_ome_zarr` writes OME-Zarr.)"""
    name = path.name.lower()
    if name.endswith(NIFTI_SUFFIXES):
        return "nifti"
    if name.endswith(NRRD_SUFFIXES):
        return "nrrd"
    if name.endswith(OME_ZARR_SUFFIXES):
        return "ome-zarr"
    raise ParameterError(f"output {str(path)!r} must end in .nii, .nii.gz, .nrrd or .ome.zarr")


def write_volume(
    path: Path,
    data_zyx: np.ndarray,
    affine: np.ndarray,
    structures: tuple[Structure, ...] = (),
) -> None:
    """Write ``data_zyx`` with its RAS+ ``affine`` to ``path`` (.nii, .nii.gz or .nrrd)."""
    path = Path(path)
    kind = output_format(path)
    if kind == "ome-zarr":
        raise ParameterError(f"{path}: OME-Zarr is written by vomkit.io.omezarr.write_ome_zarr")
    data_xyz = np.asarray(data_zyx).T
    if kind == "nifti":
        write_atomic(path, lambda tmp: _write_nifti(tmp, path, data_xyz, affine))
    else:
        header = nrrd_header(affine)
        if path.name.lower().endswith(".seg.nrrd"):
            header.update(segment_fields(structures))
        write_atomic(path, lambda tmp: _write_nrrd(tmp, data_xyz, header))


def nrrd_header(affine: np.ndarray) -> dict:
    """The NRRD geometry fields (LPS) for a RAS+ voxel-to-world ``affine``."""
    directions = _RAS_TO_LPS[:, None] * affine[:3, :3]
    origin = _RAS_TO_LPS * affine[:3, 3]
    return {
        "space": "left-posterior-superior",
        "space directions": directions.T + 0.0,  # row a = world step along index axis a
        "space origin": origin + 0.0,
        "kinds": ["domain", "domain", "domain"],
        "encoding": "gzip",
    }


def segment_fields(structures: tuple[Structure, ...]) -> dict[str, str]:
    """3D Slicer's ``Segment{i}_...`` header fields for a single-layer label map."""
    fields: dict[str, str] = {}
    for i, s in enumerate(structures):
        fields[f"Segment{i}_ID"] = f"Segment_{s.id}"
        fields[f"Segment{i}_Name"] = s.name
        fields[f"Segment{i}_LabelValue"] = str(s.id)
        fields[f"Segment{i}_Layer"] = "0"
        if s.color is not None:
            fields[f"Segment{i}_Color"] = " ".join(f"{c:.6g}" for c in s.color)
    return fields


def _write_nifti(tmp: Path, final: Path, data_xyz: np.ndarray, affine: np.ndarray) -> None:
    import nibabel as nib

    image = nib.Nifti1Image(np.ascontiguousarray(data_xyz), affine)
    image.set_sform(affine, code=1)
    image.set_qform(affine, code=1)
    image.header.set_xyzt_units("mm")
    # nibabel picks the encoding from the suffix: the temporary name ends in ".part.gz"
    # for a ".nii.gz" target, so write through an explicit gzip stream instead.
    if final.name.lower().endswith(".gz"):
        import gzip

        with gzip.open(tmp, "wb") as fh:
            fh.write(image.to_bytes())
    else:
        tmp.write_bytes(image.to_bytes())


def _write_nrrd(tmp: Path, data_xyz: np.ndarray, header: dict) -> None:
    import nrrd

    custom = {k: "string" for k in header if k.startswith("Segment")}
    nrrd.write(str(tmp), np.asarray(data_xyz), header, index_order="F", custom_field_map=custom)
