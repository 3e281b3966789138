//! Where meshes go: the output is checked before any work (its folder exists, is a folder and
//! is writable; it is not one of the inputs), written atomically, or streamed to standard
//! output for `-o -`.

use crate::bad;
use anyhow::{Context, Result, anyhow};
use blobby::io::{MeshFormat, TemporaryFile};
use blobby::mesh::Mesh;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The output of `blobby mesh`, checked.
#[derive(Debug)]
pub struct Output {
    /// `None`: standard output.
    pub path: Option<PathBuf>,
    /// The mesh format.
    pub format: MeshFormat,
}

/// Checks `-o` before any work: the format (`--format`, or the extension), the folder, and
/// that the file is not one of `inputs`.
pub fn plan(output: &Path, format: Option<MeshFormat>, inputs: &[&Path]) -> Result<Output> {
    if output.as_os_str() == "-" {
        let format = format.ok_or_else(|| {
            bad(anyhow!(
                "-o - writes the mesh to standard output: give its format with --format ply|stl|obj|glb"
            ))
        })?;
        return Ok(Output { path: None, format });
    }
    let by_extension = MeshFormat::from_path(output);
    let format = match (format, by_extension) {
        (Some(f), Ok(e)) if f != e => {
            return Err(bad(anyhow!(
                "--format {} contradicts the extension of '{}' ({})",
                f.extension(),
                output.display(),
                e.name()
            )));
        }
        (Some(f), _) => f,
        (None, Ok(e)) => e,
        (None, Err(e)) => {
            return Err(bad(anyhow::Error::new(e).context(
                "name the format with --format ply|stl|obj|glb, or use one of these extensions",
            )));
        }
    };
    check_folder(output)?;
    check_target(output, inputs)?;
    Ok(Output {
        path: Some(output.to_owned()),
        format,
    })
}

/// The folder a file is written in.
fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// The output's folder exists, is a folder, and a file can be made in it.
pub fn check_folder(output: &Path) -> Result<()> {
    let dir = folder_of(output);
    let meta = match std::fs::metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(bad(anyhow!(
                "the output folder '{}' does not exist (create it first)",
                dir.display()
            )));
        }
        Err(e) => {
            return Err(bad(anyhow::Error::new(e).context(format!(
                "cannot use the output folder '{}'",
                dir.display()
            ))));
        }
    };
    if !meta.is_dir() {
        return Err(bad(anyhow!(
            "the output folder '{}' is not a folder",
            dir.display()
        )));
    }
    // The one sure test of writability (permissions, read-only mounts, ACLs) is to make a
    // file: an empty one, removed at once.
    let probe = dir.join(format!(".blobby-probe-{}", std::process::id()));
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
    {
        Ok(f) => {
            drop(f);
            let _ = std::fs::remove_file(&probe);
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => {
            return Err(bad(anyhow::Error::new(e).context(format!(
                "cannot write in the output folder '{}'",
                dir.display()
            ))));
        }
    }
    Ok(())
}

/// `target` may be written: it is not a folder, and not an input (the same path, the same
/// file under another name, or a file inside an input folder such as a DICOM slice).
pub fn check_target(target: &Path, inputs: &[&Path]) -> Result<()> {
    let name_len = target.file_name().map_or(0, |n| n.len());
    if name_len > 255 {
        return Err(bad(anyhow!(
            "the output's file name is {name_len} bytes long, more than the 255 that file \
             systems allow: {}",
            blobby::limits::escape(&target.to_string_lossy())
        )));
    }
    let Ok(meta) = std::fs::metadata(target) else {
        return Ok(()); // a new file cannot be an input
    };
    if meta.is_dir() {
        return Err(bad(anyhow!(
            "the output '{}' is a folder; name a file",
            target.display()
        )));
    }
    for input in inputs {
        let Ok(im) = std::fs::metadata(input) else {
            continue;
        };
        if im.is_dir() {
            if let (Ok(t), Ok(d)) = (target.canonicalize(), input.canonicalize()) {
                if t.starts_with(&d) {
                    return Err(bad(anyhow!(
                        "the output '{}' is a file of the input folder '{}'; writing it would overwrite the input",
                        target.display(),
                        input.display()
                    )));
                }
            }
        } else if same_file(target, &meta, input, &im) {
            return Err(bad(anyhow!(
                "the output '{}' is the input '{}'; writing it would overwrite the input",
                target.display(),
                input.display()
            )));
        }
    }
    Ok(())
}

/// Whether two paths are one file: the same device and inode (hard links too).
#[cfg(unix)]
fn same_file(_: &Path, a: &std::fs::Metadata, _: &Path, b: &std::fs::Metadata) -> bool {
    use std::os::unix::fs::MetadataExt;
    a.dev() == b.dev() && a.ino() == b.ino()
}

/// Whether two paths are one file: without inode numbers, the same canonical path.
#[cfg(not(unix))]
fn same_file(a: &Path, _: &std::fs::Metadata, b: &Path, _: &std::fs::Metadata) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}

/// Colours of the glTF meshes of successive iso levels (skin, bone, ...).
const COLORS: [[f32; 4]; 4] = [
    [0.93, 0.75, 0.65, 1.0],
    [0.95, 0.93, 0.85, 1.0],
    [0.55, 0.65, 0.85, 1.0],
    [0.75, 0.45, 0.45, 1.0],
];

/// Where each of several meshes goes: one glTF file (or stream) holds them all; other
/// formats get one file per mesh, `STEM.NAME.EXT`.
pub fn targets(out: &Output, names: &[&str]) -> Result<Vec<PathBuf>> {
    let Some(path) = &out.path else {
        if names.len() > 1 && out.format != MeshFormat::Glb {
            return Err(bad(anyhow!(
                "{} surfaces cannot share standard output as {}: use --format glb (one named mesh each) or files",
                names.len(),
                out.format.name()
            )));
        }
        return Ok(vec![PathBuf::from("-")]);
    };
    if names.len() == 1 || out.format == MeshFormat::Glb {
        return Ok(vec![path.clone()]);
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|s| format!(".{}", s.to_string_lossy()))
        .unwrap_or_default();
    Ok(names
        .iter()
        .map(|n| path.with_file_name(format!("{stem}.{n}{ext}")))
        .collect())
}

/// Writes the meshes to `targets` (from [`targets`]). Nothing is left behind if any write
/// fails: every file is written beside its target first, then all are renamed.
pub fn write(
    out: &Output,
    targets: &[PathBuf],
    meshes: &[(String, Mesh)],
    glb: &blobby::io::gltf::GlbOptions,
) -> Result<()> {
    let several = meshes.len() > 1;
    let write_to =
        |w: &mut dyn Write, part: &[(String, Mesh)]| -> Result<(), blobby::io::MeshIoError> {
            if out.format == MeshFormat::Glb {
                let parts: Vec<(&str, &Mesh, [f32; 4])> = part
                    .iter()
                    .enumerate()
                    .map(|(i, (n, m))| (n.as_str(), m, COLORS[i % COLORS.len()]))
                    .collect();
                blobby::io::gltf::write_glb_parts(w, &parts, glb)
            } else {
                out.format.write(w, &part[0].1)
            }
        };
    let what = if several { "the meshes" } else { "the mesh" };
    let Some(path) = &out.path else {
        let stdout = std::io::stdout();
        let mut w = std::io::BufWriter::with_capacity(1 << 20, stdout.lock());
        write_to(&mut w, meshes)
            .map_err(anyhow::Error::new)
            .and_then(|()| w.flush().map_err(anyhow::Error::new))
            .with_context(|| format!("writing {what} to standard output"))?;
        return Ok(());
    };
    if targets.len() == 1 {
        blobby::io::write_atomic(path, |w| write_to(w, meshes))
            .with_context(|| format!("writing {what}"))?;
        return Ok(());
    }
    let pid = std::process::id();
    let mut staged: Vec<(TemporaryFile, &PathBuf)> = Vec::new();
    for (i, (mesh, target)) in meshes.iter().zip(targets).enumerate() {
        let name = target.file_name().unwrap_or_default();
        let tag = format!("part-{pid}-{i}");
        let part = target.with_file_name(blobby::io::temporary_name(name, &tag));
        let write_part = || -> Result<TemporaryFile> {
            let (guard, file) = TemporaryFile::create(part.clone())?;
            let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
            write_to(&mut w, std::slice::from_ref(mesh))?;
            let file = w.into_inner().map_err(|e| e.into_error())?;
            file.sync_all()?;
            Ok(guard)
        };
        let guard = write_part()
            .map_err(|e| anyhow!("{}", strip_temp(e.as_ref(), &part, target)))
            .with_context(|| format!("writing {}", target.display()))?;
        staged.push((guard, target));
    }
    for (tmp, target) in staged {
        std::fs::rename(tmp.path(), target)
            .with_context(|| format!("writing {}", target.display()))?;
        tmp.keep();
    }
    Ok(())
}

/// An error's message with the staging file's name replaced by the target's.
fn strip_temp(e: &dyn std::error::Error, tmp: &Path, target: &Path) -> String {
    let mut msg = e.to_string();
    let mut src = e.source();
    while let Some(s) = src {
        msg.push_str(": ");
        msg.push_str(&s.to_string());
        src = s.source();
    }
    msg.replace(&*tmp.to_string_lossy(), &target.to_string_lossy())
}
