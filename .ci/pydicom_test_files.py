"""Unpacks DICOM test files written by other tools from pydicom's wheels into a folder: the
test files of pydicom itself, and a few of the pydicom-data package (JPEG lossless, and one
multi-frame MR in several transfer syntaxes)."""
import glob
import sys
import zipfile

dest = sys.argv[1]
DATA = {
    "JPEG-LL.dcm",
    "JPGLosslessP14SV1_1s_1f_8b.dcm",
    "emri_small.dcm",
    "emri_small_RLE.dcm",
    "emri_small_big_endian.dcm",
    "emri_small_jpeg_2k_lossless.dcm",
    "emri_small_jpeg_ls_lossless.dcm",
}
for path in glob.glob(f"{dest}/*.whl"):
    wheel = zipfile.ZipFile(path)
    names = [
        n
        for n in wheel.namelist()
        if "/data/test_files/" in n or n.split("/")[-1] in DATA and "data_store/data/" in n
    ]
    wheel.extractall(dest, names)
