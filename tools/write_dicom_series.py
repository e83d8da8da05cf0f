#!/usr/bin/env python3
"""Writes synthetic CT series with pydicom (an independent DICOM writer) for camreg's reader test.

usage: write_dicom_series.py OUTDIR

OUTDIR/a/      explicit VR little endian, unsigned 16-bit, intercept -1024, oblique orientation,
               file names shuffled against slice order, plus a non-DICOM notes.txt
OUTDIR/b/      implicit VR little endian, signed 16-bit, slope 0.5, axial
OUTDIR/mixed/  the slices of a and b together (two series in one folder)
OUTDIR/gap/    series a with one slice missing
OUTDIR/expect.json  dims, index->LPS affine (4x4, row-major) and voxel samples (i, j, k, HU) per series
"""
import json
import os
import shutil
import sys

import numpy as np
import pydicom
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, ImplicitVRLittleEndian, generate_uid


def rotation(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.radians(deg)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


def write_series(folder, *, cols, rows, slices, row_dir, col_dir, pixel_spacing, slice_step,
                 middle, hu_of, slope, intercept, signed, ts, seed):
    """The grid is placed so that its middle voxel lies near `middle` (LPS)."""
    os.makedirs(folder, exist_ok=True)
    row_dir, col_dir = np.asarray(row_dir, float), np.asarray(col_dir, float)
    normal = np.cross(row_dir, col_dir)
    origin = (np.asarray(middle, float) - row_dir * pixel_spacing[1] * (cols // 2)
              - col_dir * pixel_spacing[0] * (rows // 2) - normal * slice_step * (slices // 2) + 0.3)
    series_uid, study_uid = generate_uid(), generate_uid()
    rng = np.random.default_rng(seed)
    names = rng.permutation(slices)
    m = np.column_stack([row_dir * pixel_spacing[1], col_dir * pixel_spacing[0], normal * slice_step])
    samples = []
    for k in range(slices):
        pos = np.asarray(origin, float) + normal * slice_step * k
        jj, ii = np.mgrid[0:rows, 0:cols]
        lps = pos[None, None, :] + ii[..., None] * row_dir * pixel_spacing[1] + jj[..., None] * col_dir * pixel_spacing[0]
        hu = hu_of(lps)
        stored = np.round((hu - intercept) / slope)
        stored = stored.astype(np.int16 if signed else np.uint16)
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ts
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID = CTImageStorage
        ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
        ds.StudyInstanceUID, ds.SeriesInstanceUID = study_uid, series_uid
        ds.Modality = "CT"
        ds.InstanceNumber = int(names[k]) + 1  # deliberately not the slice order
        ds.Rows, ds.Columns = rows, cols
        ds.PixelSpacing = [f"{pixel_spacing[0]:.6g}", f"{pixel_spacing[1]:.6g}"]
        ds.ImageOrientationPatient = [f"{v:.8f}" for v in list(row_dir) + list(col_dir)]
        ds.ImagePositionPatient = [f"{v:.6f}" for v in pos]
        ds.SliceThickness = f"{slice_step:.6g}"
        ds.SamplesPerPixel = 1
        ds.PhotometricInterpretation = "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit = 16, 16, 15
        ds.PixelRepresentation = 1 if signed else 0
        ds.RescaleSlope, ds.RescaleIntercept = f"{slope:g}", f"{intercept:g}"
        ds.PixelData = stored.tobytes()
        ds.is_little_endian = True
        ds.is_implicit_VR = ts == ImplicitVRLittleEndian
        pydicom.dcmwrite(os.path.join(folder, f"slice_{names[k]:03d}.dcm"), ds, enforce_file_format=True)
        for (i, j) in [(0, 0), (cols // 2, rows // 2), (cols - 1, 3), (5, rows - 1)]:
            samples.append([i, j, k, float(stored[j, i]) * slope + intercept])
    affine = np.eye(4)
    affine[:3, :3] = m
    affine[:3, 3] = origin
    return {"dims": [cols, rows, slices], "affine": affine.tolist(), "samples": samples}



def main():
    out = sys.argv[1]
    centre = np.array([-10.0, 52.0, 108.0])

    def ball(lps):
        d = np.linalg.norm(lps - centre, axis=-1)
        return np.where(d < 9.0, 40.0, -1000.0)

    r = rotation([0.3, -0.5, 0.8], 20.0)
    expect = {"centre_lps": centre.tolist()}
    expect["a"] = write_series(os.path.join(out, "a"), cols=40, rows=32, slices=24,
                               row_dir=r[:, 0], col_dir=r[:, 1], pixel_spacing=(0.8, 0.6),
                               slice_step=1.25, middle=centre, hu_of=ball, slope=1.0,
                               intercept=-1024.0, signed=False, ts=ExplicitVRLittleEndian, seed=1)
    with open(os.path.join(out, "a", "notes.txt"), "w") as f:
        f.write("not a DICOM file\n")
    expect["b"] = write_series(os.path.join(out, "b"), cols=24, rows=20, slices=10,
                               row_dir=(1, 0, 0), col_dir=(0, 1, 0), pixel_spacing=(1.0, 1.0),
                               slice_step=2.0, middle=centre, hu_of=ball, slope=0.5,
                               intercept=0.0, signed=True, ts=ImplicitVRLittleEndian, seed=2)
    for name, src in [("mixed", ["a", "b"]), ("gap", ["a"])]:
        os.makedirs(os.path.join(out, name), exist_ok=True)
        for s in src:
            for f in sorted(os.listdir(os.path.join(out, s))):
                if f.endswith(".dcm"):
                    shutil.copy(os.path.join(out, s, f), os.path.join(out, name, f"{s}_{f}"))
    gap = sorted(os.listdir(os.path.join(out, "gap")))
    # remove the file holding the 12th slice position (names are shuffled: find it by position)
    by_pos = sorted(gap, key=lambda f: float(pydicom.dcmread(os.path.join(out, "gap", f)).ImagePositionPatient[2]))
    os.remove(os.path.join(out, "gap", by_pos[12]))
    with open(os.path.join(out, "expect.json"), "w") as f:
        json.dump(expect, f)


if __name__ == "__main__":
    main()
