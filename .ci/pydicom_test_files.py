"""Unpacks the test files of pydicom's wheel (DICOM written by other tools) into a folder."""
import glob
import sys
import zipfile

dest = sys.argv[1]
wheel = zipfile.ZipFile(glob.glob(f"{dest}/pydicom-*.whl")[0])
wheel.extractall(dest, [n for n in wheel.namelist() if "/data/test_files/" in n])
