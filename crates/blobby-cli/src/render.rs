//! `blobby render`: a scene to a PNG image, by rays cast against its field.

use crate::{RenderArgs, bad};
use anyhow::{Context, Result, anyhow};
use blobby::Vec3;
use blobby::render::{
    Animation, Camera, Image, RenderError, RenderOptions, Scan, ScanField, TransferFunction,
    VolumeStyle, render,
};
use blobby::scene::CameraSettings;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What the picture is of.
enum Subject<'a> {
    /// A scene's field (or a scan's isosurface), ray-cast.
    Field(Box<dyn blobby::field::Field + 'a>),
    /// A mesh, rasterized.
    Mesh(blobby::mesh::Mesh),
    /// A scan, by volume rendering.
    Volume(&'a Scan, VolumeStyle),
}

impl Subject<'_> {
    fn render(&self, opts: &RenderOptions, wireframe: bool) -> Result<Image, RenderError> {
        match self {
            Subject::Field(f) => render(f.as_ref(), opts),
            Subject::Mesh(m) => blobby::render::render_mesh(m, opts, wireframe),
            Subject::Volume(scan, style) => blobby::render::render_volume(scan, style, opts),
        }
    }
}

/// The largest transfer function file read.
const MAX_TRANSFER_FILE: u64 = 1 << 20;

/// The volume rendering `a` asks for.
fn volume_style(a: &RenderArgs, scan: &Scan) -> Result<VolumeStyle> {
    if a.mip {
        return Ok(VolumeStyle::MaximumIntensity {
            window: scan.value_range,
        });
    }
    let name = a.transfer.clone().unwrap_or_else(|| {
        if scan.value_range.0 < -500.0 {
            "ct-bone"
        } else {
            "mri"
        }
        .to_string()
    });
    if let Some(tf) = TransferFunction::preset(&name, scan.value_range) {
        return Ok(VolumeStyle::Direct(tf));
    }
    let path = Path::new(&name);
    let len = std::fs::metadata(path)
        .map_err(|e| {
            bad(anyhow!(
                "--transfer {name}: not a preset (ct-bone, ct-skin, mri), nor a file: {e}"
            ))
        })?
        .len();
    if len > MAX_TRANSFER_FILE {
        return Err(bad(anyhow!(
            "{name}: a transfer function file of {len} bytes is over 1 MiB"
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| bad(anyhow!("{name}: {e}")))?;
    TransferFunction::parse(&text, &name)
        .map(VolumeStyle::Direct)
        .map_err(bad)
}

/// Whether `path` names an animated PNG.
fn is_apng(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("apng"))
}

/// Checks an image's path before any work: a .png (or, where `animated` may be, an .apng) in
/// a folder that exists, not the input.
fn check_png(path: &Path, input: &Path, animated: bool) -> Result<()> {
    let is_png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let allowed = is_png || (animated && is_apng(path));
    if !allowed {
        return Err(bad(anyhow!(
            "'{}': blobby render writes PNG images; name the output with .png{}",
            path.display(),
            if animated {
                " (or .apng for one animated PNG)"
            } else {
                ""
            }
        )));
    }
    crate::output::check_folder(path)?;
    crate::output::check_target(path, &[input])
}

/// `path`, or for frame `k` of a turntable `STEM_kkkk.png` beside it.
pub(crate) fn frame_path(path: &Path, k: u32, frames: u32) -> PathBuf {
    if frames == 1 {
        return path.to_owned();
    }
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!("{stem}_{k:04}.png"))
}

/// Writes one file atomically.
pub(crate) fn save(
    path: &Path,
    f: impl FnOnce(&mut dyn std::io::Write) -> Result<(), RenderError>,
) -> Result<()> {
    blobby::io::write_atomic(path, |w| {
        f(w).map_err(|e| blobby::io::MeshIoError::Io(std::io::Error::other(e.to_string())))
    })
    .map_err(|e| match e {
        // The image's name is in the context: not a "mesh file".
        blobby::io::MeshIoError::File { source, .. } => anyhow::Error::new(*source),
        e => anyhow::Error::new(e),
    })
    .with_context(|| format!("writing {}", path.display()))
}

/// The camera the arguments give: `--eye` and `--target`, else the scene's `[camera]`, with
/// `--up` and `--fov` over either; none frames the subject.
fn camera_of(a: &RenderArgs, scene: Option<&blobby::scene::Scene>) -> Option<Camera> {
    let given = match (a.eye, a.target) {
        (Some(eye), Some(target)) => Some(Camera {
            eye: Vec3::from(eye),
            target: Vec3::from(target),
            up: CameraSettings::UP,
            fov_y: CameraSettings::FOV,
        }),
        _ => scene.and_then(|s| s.camera.as_ref()).map(|c| c.camera()),
    };
    given.map(|c| Camera {
        up: a.up.map_or(c.up, Vec3::from),
        fov_y: a.fov.unwrap_or(c.fov_y),
        ..c
    })
}

pub fn render_command(a: &RenderArgs, quiet: bool) -> Result<()> {
    let input = a.scene.as_ref().or(a.volume.as_ref()).ok_or_else(|| {
        bad(anyhow!(
            "give a scene or a mesh to render, or --volume SCAN"
        ))
    })?;
    check_png(&a.output, input, true)?;
    for p in [a.depth.as_ref(), a.normals.as_ref()].into_iter().flatten() {
        check_png(p, input, false)?;
    }
    let is_mesh = a.scene.as_ref().is_some_and(|s| {
        s.extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| blobby::io::MeshFormat::from_extension(e).is_some())
    });
    if a.wireframe && !is_mesh {
        return Err(bad(anyhow!(
            "--wireframe draws a mesh's triangles: '{}' is not a mesh (mesh it first, or \
             render a .ply, .stl, .obj or .glb)",
            input.display()
        )));
    }
    let scan = match &a.volume {
        Some(path) => {
            let file = blobby::io::read_volume(path, &Default::default()).map_err(bad)?;
            Some(Scan::new(&file.volume).map_err(|e| bad(anyhow!("{}: {e}", path.display())))?)
        }
        None => None,
    };
    let (subject, scene) = match (&scan, &a.scene) {
        (Some(scan), _) => match a.iso {
            Some(level) => (Subject::Field(Box::new(ScanField::new(scan, level))), None),
            None => (Subject::Volume(scan, volume_style(a, scan)?), None),
        },
        (None, Some(path)) if is_mesh => {
            let mesh = blobby::io::read_mesh(path).map_err(bad)?;
            (Subject::Mesh(mesh), None)
        }
        (None, Some(path)) => {
            let scene = blobby::scene::load(path).map_err(bad)?;
            let field: Box<dyn blobby::field::Field> = scene.build().map_err(bad)?;
            (Subject::Field(field), Some(scene))
        }
        (None, None) => unreachable!("an input was found above"),
    };
    let opts = RenderOptions {
        width: a.size.0,
        height: a.size.1,
        samples: a.samples,
        camera: camera_of(a, scene.as_ref()),
        shadows: !a.no_shadows,
        ambient_occlusion: a.ao,
        ..Default::default()
    };
    if a.ao > 0 && !matches!(subject, Subject::Field(_)) {
        return Err(bad(anyhow!(
            "--ao darkens what rays cast against a field see: give a scene, or --volume with --iso"
        )));
    }
    let failed = |e: RenderError| match e {
        RenderError::Io(_) => anyhow::Error::new(e),
        e => bad(e),
    };
    let camera = match &subject {
        Subject::Field(f) => blobby::render::camera_for(f.as_ref(), &opts).map_err(failed)?,
        Subject::Mesh(m) => opts
            .camera
            .unwrap_or_else(|| Camera::for_mesh(m, opts.width as f32 / opts.height.max(1) as f32)),
        Subject::Volume(scan, _) => opts.camera.unwrap_or_else(|| {
            Camera::framing(
                &scan.bounds(),
                opts.width as f32 / opts.height.max(1) as f32,
            )
        }),
    };
    let frame = |k: u32, target: &Path| -> Result<Image> {
        let camera = if k == 0 {
            camera
        } else {
            camera.orbit(std::f32::consts::TAU * k as f32 / a.frames as f32)
        };
        let (pb, cb) =
            crate::mesh::progress_in(quiet, format!("rendering {}", target.display()), "rows");
        let opts = RenderOptions {
            camera: Some(camera),
            progress: cb,
            ..opts.clone()
        };
        let t = Instant::now();
        let image = subject.render(&opts, a.wireframe);
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        let image = image.map_err(failed)?;
        if !quiet {
            let hit = image.coverage.iter().filter(|&&c| c > 0.0).count();
            say!(
                "{}: {} x {} pixels, {} samples each, in {:.2} s ({hit} pixels on the surface)",
                target.display(),
                image.width,
                image.height,
                opts.samples * opts.samples,
                t.elapsed().as_secs_f64()
            );
        }
        Ok(image)
    };
    let extras = |image: &Image, k: u32| -> Result<()> {
        if let Some(p) = &a.depth {
            save(&frame_path(p, k, a.frames), |w| image.write_depth_png(w))?;
        }
        if let Some(p) = &a.normals {
            save(&frame_path(p, k, a.frames), |w| image.write_normals_png(w))?;
        }
        Ok(())
    };
    if is_apng(&a.output) {
        // One file, its frames rendered as it is written; nothing is left if one fails.
        let mut err = None;
        let written = save(&a.output, |w| {
            let mut anim = Animation::new(w, opts.width, opts.height, a.frames, a.fps)?;
            for k in 0..a.frames {
                let image = frame(k, &a.output)
                    .and_then(|image| extras(&image, k).map(|()| image))
                    .map_err(|e| {
                        err = Some(e);
                        RenderError::Input("a frame failed".into())
                    })?;
                anim.push(&image.rgb)?;
            }
            anim.finish()
        });
        return match err {
            Some(e) => Err(e),
            None => written,
        };
    }
    for k in 0..a.frames {
        let target = frame_path(&a.output, k, a.frames);
        let image = frame(k, &target)?;
        save(&target, |w| image.write_png(w))?;
        extras(&image, k)?;
    }
    Ok(())
}
