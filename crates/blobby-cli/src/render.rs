//! `blobby render`: a scene to a PNG image, by rays cast against its field.

use crate::{RenderArgs, bad};
use anyhow::{Context, Result, anyhow};
use blobby::Vec3;
use blobby::render::{Camera, RenderError, RenderOptions, render};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Checks an image's path before any work: a .png in a folder that exists, not the scene.
fn check_png(path: &Path, scene: &Path) -> Result<()> {
    let is_png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        return Err(bad(anyhow!(
            "'{}': blobby render writes PNG images; name the output with .png",
            path.display()
        )));
    }
    crate::output::check_folder(path)?;
    crate::output::check_target(path, &[scene])
}

/// `path`, or for frame `k` of a turntable `STEM_kkkk.png` beside it.
fn frame_path(path: &Path, k: u32, frames: u32) -> PathBuf {
    if frames == 1 {
        return path.to_owned();
    }
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!("{stem}_{k:04}.png"))
}

/// Writes one PNG atomically.
fn save(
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

pub fn render_command(a: &RenderArgs, quiet: bool) -> Result<()> {
    for p in [Some(&a.output), a.depth.as_ref(), a.normals.as_ref()]
        .into_iter()
        .flatten()
    {
        check_png(p, &a.scene)?;
    }
    let scene = blobby::scene::load(&a.scene).map_err(bad)?;
    let field = scene.build().map_err(bad)?;
    let camera = match (a.eye, a.target) {
        (Some(eye), Some(target)) => Some(Camera {
            eye: Vec3::from(eye),
            target: Vec3::from(target),
            up: Vec3::from(a.up),
            fov_y: a.fov,
        }),
        _ => None,
    };
    let opts = RenderOptions {
        width: a.size.0,
        height: a.size.1,
        samples: a.samples,
        camera,
        shadows: !a.no_shadows,
        ..Default::default()
    };
    let failed = |e: RenderError| match e {
        RenderError::Io(_) => anyhow::Error::new(e),
        e => bad(e),
    };
    let camera = blobby::render::camera_for(field.as_ref(), &opts).map_err(failed)?;
    for k in 0..a.frames {
        let target = frame_path(&a.output, k, a.frames);
        let camera = if k == 0 {
            camera
        } else {
            camera.orbit(std::f32::consts::TAU * k as f32 / a.frames as f32)
        };
        let opts = RenderOptions {
            camera: Some(camera),
            ..opts.clone()
        };
        let (pb, cb) =
            crate::mesh::progress_in(quiet, format!("rendering {}", target.display()), "rows");
        let opts = RenderOptions {
            progress: cb,
            ..opts
        };
        let t = Instant::now();
        let image = render(field.as_ref(), &opts);
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        let image = image.map_err(failed)?;
        let seconds = t.elapsed().as_secs_f64();
        save(&target, |w| image.write_png(w))?;
        if let Some(p) = &a.depth {
            save(&frame_path(p, k, a.frames), |w| image.write_depth_png(w))?;
        }
        if let Some(p) = &a.normals {
            save(&frame_path(p, k, a.frames), |w| image.write_normals_png(w))?;
        }
        if !quiet {
            let hit = image.coverage.iter().filter(|&&c| c > 0.0).count();
            say!(
                "{}: {} x {} pixels, {} samples each, in {seconds:.2} s ({hit} pixels on the surface)",
                target.display(),
                image.width,
                image.height,
                opts.samples * opts.samples
            );
        }
    }
    Ok(())
}
