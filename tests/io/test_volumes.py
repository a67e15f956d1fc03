"""Every volume format, written by its own library (tifffile, pydicom, pynrrd, nibabel, numpy),
reads back as the same (Z, Y, X) array with its voxel spacing and origin."""

import json

import numpy as np
import pytest

from animrecon.errors import AnimreconError
from animrecon.io.volumes import read_volume

SPACING = np.array([0.2, 0.25, 0.5])  # x, y, z
ORIGIN = np.array([1.0, -2.0, 3.0])


@pytest.fixture(scope="module")
def golden():
    rng = np.random.default_rng(0)
    return rng.integers(0, 4000, (4, 5, 6)).astype(np.uint16)  # (Z, Y, X)


def test_tiff_stack_file_and_folder(golden, tmp_path):
    import tifffile

    tifffile.imwrite(tmp_path / "scan.tif", golden, imagej=True, resolution=(1 / SPACING[0], 1 / SPACING[1]),
                     metadata={"spacing": SPACING[2], "unit": "mm", "axes": "ZYX"})
    v = read_volume(tmp_path / "scan.tif")
    np.testing.assert_array_equal(v.data, golden)
    np.testing.assert_allclose(v.spacing, SPACING, rtol=1e-6)
    folder = tmp_path / "slices"
    folder.mkdir()
    for z in range(len(golden)):  # natural order: slice_2 before slice_10
        tifffile.imwrite(folder / f"slice_{z * 5}.tif", golden[z], imagej=True,
                         resolution=(1 / SPACING[0], 1 / SPACING[1]), metadata={"spacing": SPACING[2]})
    v = read_volume(folder)
    np.testing.assert_array_equal(v.data, golden)
    (tmp_path / "plain.tif").write_bytes(b"")  # no spacing recorded anywhere: a clear error
    tifffile.imwrite(tmp_path / "plain.tif", golden, photometric="minisblack")
    with pytest.raises(AnimreconError, match="voxel size; set build_template.voxel_size"):
        read_volume(tmp_path / "plain.tif")
    assert read_volume(tmp_path / "plain.tif", voxel_size=0.3).spacing.tolist() == [0.3, 0.3, 0.3]


def test_dicom_folder(golden, tmp_path):
    import pydicom
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    for z in [2, 0, 3, 1]:  # written out of order: sorted by position
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = pydicom.uid.CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = pydicom.Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID
        ds.Rows, ds.Columns = golden.shape[1:]
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.PixelSpacing = [float(SPACING[1]), float(SPACING[0])]  # row, column
        ds.ImagePositionPatient = [float(ORIGIN[0]), float(ORIGIN[1]), float(ORIGIN[2] + z * SPACING[2])]
        ds.RescaleSlope, ds.RescaleIntercept = 2, -10
        ds.PixelData = golden[z].tobytes()
        ds.save_as(tmp_path / f"IM{z:03d}.dcm", enforce_file_format=True)
    v = read_volume(tmp_path)
    np.testing.assert_allclose(v.data, golden * 2.0 - 10)
    np.testing.assert_allclose(v.spacing, SPACING)
    np.testing.assert_allclose(v.origin, ORIGIN)


def test_nrrd(golden, tmp_path):
    import nrrd

    header = {"space": "left-posterior-superior", "space directions": np.diag(SPACING[::-1]).tolist(),
              "space origin": ORIGIN.tolist()}
    nrrd.write(str(tmp_path / "scan.nrrd"), golden, header, index_order="C")
    v = read_volume(tmp_path / "scan.nrrd")
    np.testing.assert_array_equal(v.data, golden)
    np.testing.assert_allclose(sorted(v.spacing), sorted(SPACING))
    np.testing.assert_allclose(v.origin, ORIGIN)


def test_nifti(golden, tmp_path):
    import nibabel

    affine = np.diag([*SPACING, 1.0])
    affine[:3, 3] = ORIGIN
    nibabel.save(nibabel.Nifti1Image(golden.transpose(2, 1, 0), affine), tmp_path / "scan.nii.gz")
    v = read_volume(tmp_path / "scan.nii.gz")
    np.testing.assert_array_equal(v.data, golden)
    np.testing.assert_allclose(v.spacing, SPACING)
    np.testing.assert_allclose(v.origin, ORIGIN)


def test_npy_with_its_json(golden, tmp_path):
    np.save(tmp_path / "scan.npy", golden)
    (tmp_path / "scan.json").write_text(json.dumps({"voxel_size": 0.1, "origin_xyz": ORIGIN.tolist()}))
    v = read_volume(tmp_path / "scan.npy")
    np.testing.assert_array_equal(v.data, golden)
    assert v.spacing.tolist() == [0.1, 0.1, 0.1] and v.origin.tolist() == ORIGIN.tolist()


def test_bad_volumes(golden, tmp_path):
    np.save(tmp_path / "flat.npy", golden[0])
    with pytest.raises(AnimreconError, match="flat.npy: expected a 3-D volume"):
        read_volume(tmp_path / "flat.npy", voxel_size=1)
    (tmp_path / "bad.nii").write_bytes(b"not nifti")
    with pytest.raises(AnimreconError, match="bad.nii: not a readable NIfTI"):
        read_volume(tmp_path / "bad.nii")
    (tmp_path / "x.raw").write_bytes(b"?")
    with pytest.raises(AnimreconError, match="not a known volume format"):
        read_volume(tmp_path / "x.raw")
