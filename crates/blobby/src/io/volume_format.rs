//! One entry point for every volume format: [`read_volume`] picks the reader from the path
//! (a directory is a DICOM series; otherwise the extension) and, when the extension says
//! nothing, from the file's first bytes.

use super::dicom::{DicomError, DicomOptions, read_dicom_series};
use super::nifti::{NiftiError, read_nifti};
use super::npy::{NpyError, read_npy};
use super::nrrd::{NrrdError, read_nrrd};
use super::raw::{RawError, RawOptions, read_raw};
use super::vtk::{VtkError, read_vti, read_vtk_legacy};
use crate::volume::{Frame, Volume};
use std::io::Read;
use std::path::{Path, PathBuf};

/// The volume formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum VolumeFormat {
    /// NRRD, attached (`.nrrd`) or detached (`.nhdr`) header.
    Nrrd,
    /// NIfTI-1 or NIfTI-2 (`.nii`, `.nii.gz`, `.hdr`/`.img`).
    Nifti,
    /// A directory of DICOM slices.
    Dicom,
    /// NumPy `.npy`.
    Npy,
    /// Headerless samples (`.raw`), laid out by [`RawOptions`].
    Raw,
    /// VTK legacy structured points (`.vtk`).
    VtkLegacy,
    /// VTK XML image data (`.vti`).
    Vti,
}

impl VolumeFormat {
    /// A short name.
    pub fn name(self) -> &'static str {
        match self {
            VolumeFormat::Nrrd => "NRRD",
            VolumeFormat::Nifti => "NIfTI",
            VolumeFormat::Dicom => "DICOM series",
            VolumeFormat::Npy => "NumPy .npy",
            VolumeFormat::Raw => "raw",
            VolumeFormat::VtkLegacy => "VTK legacy",
            VolumeFormat::Vti => "VTK image data (.vti)",
        }
    }
}

/// Settings for formats that need them.
#[derive(Clone, Debug, Default)]
pub struct VolumeReadOptions {
    /// Layout of a raw file (required for raw files).
    pub raw: Option<RawOptions>,
    /// Series selection and tolerances for DICOM directories.
    pub dicom: DicomOptions,
}

/// A volume read from a file, with what the file said about it.
#[derive(Clone, Debug)]
pub struct VolumeFile {
    /// The samples and their frame.
    pub volume: Volume,
    /// The format it was read as.
    pub format: VolumeFormat,
    /// A description (DICOM series description), when the format has one.
    pub description: Option<String>,
    /// The anatomical frame of the world coordinates, when the file states one: DICOM is
    /// LPS; NIfTI with an sform or qform is RAS; NRRD is what its `space` says. Other
    /// formats (and NIfTI without either transform) say nothing.
    pub frame: Option<Frame>,
    /// DICOM: the Series Instance UID of the series read.
    pub series_uid: Option<String>,
    /// DICOM: its Series Number, when the files give one.
    pub series_number: Option<i64>,
    /// What was read around (a file of a DICOM folder that cannot be read), for the user.
    pub warnings: Vec<String>,
}

/// Errors reading a volume.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VolumeIoError {
    /// NRRD.
    #[error(transparent)]
    Nrrd(#[from] NrrdError),
    /// NIfTI.
    #[error(transparent)]
    Nifti(#[from] NiftiError),
    /// DICOM.
    #[error(transparent)]
    Dicom(#[from] DicomError),
    /// NumPy.
    #[error(transparent)]
    Npy(#[from] NpyError),
    /// Raw.
    #[error(transparent)]
    Raw(#[from] RawError),
    /// VTK.
    #[error(transparent)]
    Vtk(#[from] VtkError),
    /// The format could not be told.
    #[error("{}: unknown volume format (expected .nrrd, .nhdr, .nii, .nii.gz, .hdr, .npy, .raw, .vtk, .vti or a DICOM directory)", path.display())]
    Unknown {
        /// The path.
        path: PathBuf,
    },
    /// A raw file without its layout.
    #[error("{}: a raw file needs its layout (dimensions and scalar type)", path.display())]
    RawLayout {
        /// The path.
        path: PathBuf,
    },
    /// The file cannot be opened.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

/// Tells the format of `path` from what it is (directory), its extension, or its first bytes.
pub fn detect(path: &Path) -> Result<VolumeFormat, VolumeIoError> {
    if path.is_dir() {
        return Ok(VolumeFormat::Dicom);
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if name == "dicomdir" || name.ends_with(".dcm") || name.ends_with(".dicom") {
        return Ok(VolumeFormat::Dicom);
    }
    let by_ext = [
        (".nrrd", VolumeFormat::Nrrd),
        (".nhdr", VolumeFormat::Nrrd),
        (".nii", VolumeFormat::Nifti),
        (".nii.gz", VolumeFormat::Nifti),
        (".hdr", VolumeFormat::Nifti),
        (".hdr.gz", VolumeFormat::Nifti),
        (".img", VolumeFormat::Nifti),
        (".img.gz", VolumeFormat::Nifti),
        (".npy", VolumeFormat::Npy),
        (".raw", VolumeFormat::Raw),
        (".vtk", VolumeFormat::VtkLegacy),
        (".vti", VolumeFormat::Vti),
    ];
    if let Some(&(_, f)) = by_ext.iter().find(|(e, _)| name.ends_with(e)) {
        return Ok(f);
    }
    // Sniff the first bytes.
    let mut head = [0u8; 348];
    let n = crate::limits::open_regular(path)
        .and_then(|mut f| {
            let mut n = 0;
            while n < head.len() {
                match f.read(&mut head[n..])? {
                    0 => break,
                    k => n += k,
                }
            }
            Ok(n)
        })
        .map_err(|source| VolumeIoError::Io {
            path: path.to_owned(),
            source,
        })?;
    let h = &head[..n];
    let f = if n >= 132 && &h[128..132] == b"DICM" {
        VolumeFormat::Dicom
    } else if h.starts_with(b"NRRD") {
        VolumeFormat::Nrrd
    } else if h.starts_with(b"\x93NUMPY") {
        VolumeFormat::Npy
    } else if h.starts_with(b"# vtk DataFile") {
        VolumeFormat::VtkLegacy
    } else if h.windows(8).any(|w| w == b"<VTKFile") {
        VolumeFormat::Vti
    } else if n >= 348
        && (h[344..348] == *b"n+1\0"
            || h[4..8] == *b"n+2\0"
            || i32::from_le_bytes([h[0], h[1], h[2], h[3]]) == 348
            || i32::from_be_bytes([h[0], h[1], h[2], h[3]]) == 348)
    {
        VolumeFormat::Nifti
    } else {
        return Err(VolumeIoError::Unknown {
            path: path.to_owned(),
        });
    };
    Ok(f)
}

/// Reads the volume at `path` (a file, or a directory of DICOM slices).
pub fn read_volume(path: &Path, opts: &VolumeReadOptions) -> Result<VolumeFile, VolumeIoError> {
    let format = detect(path)?;
    let mut description = None;
    let mut frame = None;
    let (mut series_uid, mut series_number) = (None, None);
    let mut warnings = Vec::new();
    let volume = match format {
        VolumeFormat::Nrrd => {
            let v = read_nrrd(path)?;
            frame = super::nrrd::read_header(path)?
                .space
                .as_deref()
                .and_then(Frame::from_nrrd_space);
            v
        }
        VolumeFormat::Nifti => {
            let v = read_nifti(path)?;
            let h = super::nifti::read_nifti_header(path)?;
            if h.frame().0 != super::nifti::FrameSource::Pixdim {
                frame = Some(Frame::Ras);
            }
            v
        }
        VolumeFormat::Npy => read_npy(path)?,
        VolumeFormat::VtkLegacy => read_vtk_legacy(path)?,
        VolumeFormat::Vti => read_vti(path)?,
        VolumeFormat::Raw => {
            let raw = opts.raw.as_ref().ok_or_else(|| VolumeIoError::RawLayout {
                path: path.to_owned(),
            })?;
            read_raw(path, raw)?
        }
        VolumeFormat::Dicom => {
            let s = read_dicom_series(path, &opts.dicom)?;
            description = Some(s.description.clone());
            frame = Some(Frame::Lps);
            series_uid = Some(s.series_uid.clone());
            series_number = s.series_number;
            warnings.extend(
                s.unreadable_files
                    .iter()
                    .map(|e| format!("skipped a file that cannot be read: {e}")),
            );
            s.volume
        }
    };
    Ok(VolumeFile {
        volume,
        format,
        description,
        frame,
        series_uid,
        series_number,
        warnings,
    })
}
