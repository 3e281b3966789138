//! Mesh file formats, their error type, extension dispatch and atomic file writing.

use std::fmt;
use std::fs::{self, File};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::mesh::Mesh;

/// A mesh file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum MeshFormat {
    /// Stanford polygon format (`.ply`); written as binary little-endian.
    Ply,
    /// Stereolithography (`.stl`); written as binary.
    Stl,
    /// Wavefront OBJ (`.obj`).
    Obj,
    /// Binary glTF 2.0 (`.glb`).
    Glb,
}

impl MeshFormat {
    /// Every supported format.
    pub const ALL: [MeshFormat; 4] = [
        MeshFormat::Ply,
        MeshFormat::Stl,
        MeshFormat::Obj,
        MeshFormat::Glb,
    ];

    /// The usual file extension, lower case, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            MeshFormat::Ply => "ply",
            MeshFormat::Stl => "stl",
            MeshFormat::Obj => "obj",
            MeshFormat::Glb => "glb",
        }
    }

    /// Short name used in messages ("PLY", "STL", "OBJ", "glTF").
    pub fn name(self) -> &'static str {
        match self {
            MeshFormat::Ply => "PLY",
            MeshFormat::Stl => "STL",
            MeshFormat::Obj => "OBJ",
            MeshFormat::Glb => "glTF",
        }
    }

    /// The format for an extension (without the dot, any case), if supported.
    pub fn from_extension(ext: &str) -> Option<MeshFormat> {
        MeshFormat::ALL
            .into_iter()
            .find(|f| ext.eq_ignore_ascii_case(f.extension()))
    }

    /// The format named by a path's extension (case-insensitive).
    pub fn from_path(path: &Path) -> Result<MeshFormat, MeshIoError> {
        path.extension()
            .and_then(|e| e.to_str())
            .and_then(MeshFormat::from_extension)
            .ok_or_else(|| MeshIoError::UnknownExtension {
                path: path.to_path_buf(),
            })
    }

    /// Writes `mesh` to a stream in this format.
    pub fn write<W: Write>(self, w: W, mesh: &Mesh) -> Result<(), MeshIoError> {
        match self {
            MeshFormat::Ply => super::ply::write_ply(w, mesh),
            MeshFormat::Stl => super::stl::write_stl(w, mesh),
            MeshFormat::Obj => super::obj::write_obj(w, mesh),
            MeshFormat::Glb => super::gltf::write_glb(w, mesh),
        }
    }

    /// Reads a mesh in this format from a stream.
    pub fn read<R: Read>(self, r: R) -> Result<Mesh, MeshIoError> {
        match self {
            MeshFormat::Ply => super::ply::read_ply(r),
            MeshFormat::Stl => super::stl::read_stl(r),
            MeshFormat::Obj => super::obj::read_obj(r),
            MeshFormat::Glb => super::gltf::read_glb(r),
        }
    }
}

impl fmt::Display for MeshFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Errors reading or writing mesh files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshIoError {
    /// An error while reading or writing the file at `path`; the cause is `source`.
    #[error("mesh file '{}'", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: Box<MeshIoError>,
    },
    /// The file extension names no supported format.
    #[error(
        "cannot tell the mesh format of '{}' from its extension (supported: .ply, .stl, .obj, .glb)",
        path.display()
    )]
    UnknownExtension {
        /// The offending path.
        path: PathBuf,
    },
    /// The data is not valid in the format.
    #[error("{format}: {message}")]
    Parse {
        /// The format being read.
        format: MeshFormat,
        /// What is wrong, and where.
        message: String,
    },
    /// The mesh cannot be written in the format (inconsistent or too large).
    #[error("{format}: cannot write mesh: {message}")]
    Unrepresentable {
        /// The format being written.
        format: MeshFormat,
        /// Why.
        message: String,
    },
    /// An operating-system I/O error.
    #[error("I/O error")]
    Io(#[from] std::io::Error),
}

impl MeshIoError {
    pub(crate) fn parse(format: MeshFormat, message: impl Into<String>) -> Self {
        MeshIoError::Parse {
            format,
            message: message.into(),
        }
    }

    pub(crate) fn unrepresentable(format: MeshFormat, message: impl Into<String>) -> Self {
        MeshIoError::Unrepresentable {
            format,
            message: message.into(),
        }
    }

    fn in_file(self, path: &Path) -> Self {
        match self {
            e @ (MeshIoError::File { .. } | MeshIoError::UnknownExtension { .. }) => e,
            e => MeshIoError::File {
                path: path.to_path_buf(),
                source: Box::new(e),
            },
        }
    }
}

/// Writes `mesh` to `path` in the format given by its extension, atomically (see
/// [`write_atomic`]).
pub fn write_mesh(path: &Path, mesh: &Mesh) -> Result<(), MeshIoError> {
    let format = MeshFormat::from_path(path)?;
    write_atomic(path, |w| format.write(w, mesh))
}

/// Reads a mesh from `path` in the format given by its extension.
pub fn read_mesh(path: &Path) -> Result<Mesh, MeshIoError> {
    let format = MeshFormat::from_path(path)?;
    let read = || -> Result<Mesh, MeshIoError> {
        let file = crate::limits::open_regular(path)?;
        format.read(BufReader::new(file))
    };
    read().map_err(|e| e.in_file(path))
}

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// The temporary files of writes in progress, for [`remove_temporary_files`].
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn pending() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    PENDING.lock().unwrap_or_else(|e| e.into_inner())
}

/// A temporary file of a write in progress: removed when dropped (also on panic) unless
/// [`TemporaryFile::keep`] is called, and listed until then for [`remove_temporary_files`],
/// so that a program interrupted by a signal can remove it before it exits.
#[derive(Debug)]
pub struct TemporaryFile {
    path: Option<PathBuf>,
}

impl TemporaryFile {
    /// Creates the new file `path` (an error if it exists) and takes charge of it. It is
    /// created and listed in one step, under the lock [`remove_temporary_files_then`] holds,
    /// so that a signal handler never misses a file that exists.
    pub fn create(path: PathBuf) -> std::io::Result<(TemporaryFile, File)> {
        let mut list = pending();
        let file = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)?;
        list.push(path.clone());
        Ok((TemporaryFile { path: Some(path) }, file))
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        self.path.as_deref().unwrap_or(Path::new(""))
    }

    /// The file is no longer temporary (it was renamed onto its target): not removed.
    pub fn keep(mut self) {
        if let Some(p) = self.path.take() {
            unlist(&p);
        }
    }
}

fn unlist(p: &Path) {
    let mut list = pending();
    if let Some(i) = list.iter().rposition(|q| q == p) {
        list.swap_remove(i);
    }
}

impl Drop for TemporaryFile {
    fn drop(&mut self) {
        if let Some(p) = self.path.take() {
            let _ = fs::remove_file(&p);
            unlist(&p);
        }
    }
}

/// Removes the temporary files of every write in progress ([`write_atomic`], and any
/// [`TemporaryFile`]), and returns how many there were. The writes themselves are not
/// stopped: a program ending on a signal should use [`remove_temporary_files_then`].
pub fn remove_temporary_files() -> usize {
    remove_temporary_files_then(|n| n)
}

/// Removes the temporary files of every write in progress, then runs `f` with their count
/// while still holding the list's lock, so that no write can create a new one meanwhile. For
/// a signal handler thread: `remove_temporary_files_then(|_| std::process::exit(130))`.
pub fn remove_temporary_files_then<R>(f: impl FnOnce(usize) -> R) -> R {
    let mut list = pending();
    let n = list.len();
    for p in list.drain(..) {
        let _ = fs::remove_file(p);
    }
    f(n)
}

/// Longest file name most file systems take, in bytes.
const MAX_NAME_BYTES: usize = 255;

/// The name of a temporary file beside `name`: `.{name}.{tag}`, with `name` cut (at a
/// character boundary) so that the whole stays within 255 bytes: a legal name of 250 bytes
/// still gets a temporary file.
pub fn temporary_name(name: &std::ffi::OsStr, tag: &str) -> std::ffi::OsString {
    let name = name.to_string_lossy();
    let room = MAX_NAME_BYTES.saturating_sub(2 + tag.len());
    let mut end = name.len().min(room);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    format!(".{}.{tag}", &name[..end]).into()
}

/// Writes a file atomically: `f` writes into a buffered temporary file
/// `.{name}.tmp-{pid}-{n}` in the same directory, which is flushed, synced and renamed
/// onto `path`. On any error (or panic) the temporary file is removed, so `path` either
/// keeps its old contents or gets the complete new ones. Errors are wrapped in
/// [`MeshIoError::File`] naming `path`.
pub fn write_atomic(
    path: &Path,
    f: impl FnOnce(&mut dyn Write) -> Result<(), MeshIoError>,
) -> Result<(), MeshIoError> {
    let inner = || -> Result<(), MeshIoError> {
        let name = path.file_name().ok_or_else(|| {
            MeshIoError::Io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "the path does not name a file",
            ))
        })?;
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        // A stale temporary of a crashed process with the same id may exist: try another.
        let mut attempt = 0;
        let (tmp, file) = loop {
            let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
            let tag = format!("tmp-{}-{n}", std::process::id());
            let tmp = dir.join(temporary_name(name, &tag));
            match TemporaryFile::create(tmp.clone()) {
                Ok((guard, file)) => break (tmp, (guard, file)),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && attempt < 100 => {
                    attempt += 1;
                }
                Err(e) => return Err(e.into()),
            }
        };
        let (guard, file) = file;
        let mut w = BufWriter::with_capacity(1 << 20, file);
        f(&mut w)?;
        let file = w
            .into_inner()
            .map_err(|e| MeshIoError::Io(e.into_error()))?;
        file.sync_all()?;
        drop(file);
        fs::rename(&tmp, path)?;
        guard.keep();
        // Best effort: make the rename itself durable.
        #[cfg(unix)]
        if let Ok(d) = File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    };
    inner().map_err(|e| e.in_file(path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::cube;

    #[test]
    fn extension_dispatch() {
        assert_eq!(
            MeshFormat::from_path(Path::new("a/b.PLY")).unwrap(),
            MeshFormat::Ply
        );
        assert_eq!(
            MeshFormat::from_path(Path::new("x.Stl")).unwrap(),
            MeshFormat::Stl
        );
        assert_eq!(
            MeshFormat::from_path(Path::new("x.obj")).unwrap(),
            MeshFormat::Obj
        );
        assert_eq!(
            MeshFormat::from_path(Path::new("x.glb")).unwrap(),
            MeshFormat::Glb
        );
        for bad in ["x.gltf", "x", "x.ply.gz", ".ply"] {
            let e = MeshFormat::from_path(Path::new(bad))
                .unwrap_err()
                .to_string();
            assert!(e.contains(".ply, .stl, .obj, .glb"), "{bad}: {e}");
        }
        for f in MeshFormat::ALL {
            assert_eq!(MeshFormat::from_extension(f.extension()), Some(f));
        }
    }

    #[test]
    fn stream_dispatch_roundtrip() {
        let m = cube();
        for f in MeshFormat::ALL {
            let mut buf = Vec::new();
            f.write(&mut buf, &m).unwrap();
            assert_eq!(f.read(&buf[..]).unwrap().triangles.len(), 12, "{f}");
        }
    }

    #[test]
    fn atomic_write_cleans_up() {
        let dir = std::env::temp_dir().join(format!("blobby-unit-atomic-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let target = dir.join("out.ply");
        let e = write_atomic(&target, |w| {
            w.write_all(b"partial")?;
            Err(MeshIoError::parse(MeshFormat::Ply, "boom"))
        })
        .unwrap_err();
        assert!(matches!(&e, MeshIoError::File { path, .. } if path == &target));
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 0);
        write_atomic(&target, |w| Ok(w.write_all(b"done")?)).unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"done");
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 1);
        fs::remove_dir_all(&dir).unwrap();
    }
}
