//! `blobby render`: a scene to a PNG image, by rays cast against its field.

use crate::{RenderArgs, bad};
use anyhow::{Context, Result, anyhow};
use blobby::Vec3;
use blobby::render::{Camera, RenderError, RenderOptions, render};
use std::time::Instant;

pub fn render_command(a: &RenderArgs, quiet: bool) -> Result<()> {
    let is_png = a
        .output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        return Err(bad(anyhow!(
            "'{}': blobby render writes PNG images; name the output with .png",
            a.output.display()
        )));
    }
    crate::output::check_target(&a.output, &[a.scene.as_path()])?;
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
    let t = Instant::now();
    let image = render(field.as_ref(), &opts).map_err(|e| match e {
        RenderError::Io(_) => anyhow::Error::new(e),
        e => bad(e),
    })?;
    let seconds = t.elapsed().as_secs_f64();
    blobby::io::write_atomic(&a.output, |w| {
        image
            .write_png(w)
            .map_err(|e| blobby::io::MeshIoError::Io(std::io::Error::other(e.to_string())))
    })
    .with_context(|| format!("writing {}", a.output.display()))?;
    if !quiet {
        let hit = image.coverage.iter().filter(|&&c| c > 0.0).count();
        say!(
            "{}: {} x {} pixels, {} samples each, in {seconds:.2} s ({hit} pixels on the surface)",
            a.output.display(),
            image.width,
            image.height,
            opts.samples * opts.samples
        );
    }
    Ok(())
}
