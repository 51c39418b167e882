"""
A DICOM series
==============

``vomkit.load`` reads a folder of DICOM slices: it sorts them along the slice normal,
rescales them to HU and places them in patient coordinates. ``downsample`` keeps every N-th
voxel, skipping slices before they are decoded.

The series is the 20-slice abdominal CT of ``../shared/data/ct-abdomen-dicom`` (JPEG 2000,
TotalSegmentator test data, Apache-2.0) when it is there. Otherwise the built-in phantom is
written as a DICOM series first (pydicom), and read back.
"""

import os
import tempfile
from pathlib import Path

import numpy as np

import vomkit

data = Path(os.environ.get("VOMKIT_DATA", "../../shared/data"))
series = data / "ct-abdomen-dicom" / "series"
if not series.is_dir():
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    phantom = vomkit.sample(96)
    series = Path(tempfile.mkdtemp()) / "series"
    series.mkdir()
    uid = generate_uid()
    for z in range(phantom.data.shape[0]):  # the phantom is indexed (z, y, x), 1 mm voxels
        ds = Dataset()
        ds.file_meta = FileMetaDataset()
        ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds.SOPClassUID, ds.SOPInstanceUID = "1.2.840.10008.5.1.4.1.1.2", generate_uid()
        ds.SeriesInstanceUID, ds.Modality, ds.InstanceNumber = uid, "CT", z + 1
        ds.ImagePositionPatient, ds.ImageOrientationPatient = [0, 0, z], [1, 0, 0, 0, 1, 0]
        ds.PixelSpacing, ds.SliceThickness = [1, 1], 1
        ds.RescaleIntercept, ds.RescaleSlope = -1024, 1
        pixels = (np.asarray(phantom.data[z]) + 1024).clip(0, 4095).astype(np.uint16)
        ds.Rows, ds.Columns = pixels.shape
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 12, 11, 0
        ds.PixelData = pixels.tobytes()
        ds.save_as(series / f"slice{z:03d}.dcm", enforce_file_format=True)

volume = vomkit.load(series, downsample=2)
print(volume.data.shape, volume.spacing)

# %%
# Rendered with the ``ct-skin-bone`` preset, seen from above the patient's head.
camera = vomkit.Camera(elevation=80, zoom=1.3)
scene = vomkit.Scene(transfer_function="ct-skin-bone", size=(256, 256), camera=camera)
frame = vomkit.render(volume, scene)
