//! `blobby contour` and `blobby animate`: 2D metaballs by marching squares.

use crate::render::{frame_path, save};
use crate::{AnimateArgs, ContourArgs, bad};
use anyhow::{Result, anyhow};
use blobby::extract::{Contours, marching_squares};
use blobby::flat::{Grid2, Picture, Scene2, Style, bounce, svg};
use blobby::glam::Vec2;
use blobby::render::{Animation, RenderError};
use std::path::Path;
use std::time::Instant;

/// Most pixels of a 2D picture (64 megapixels).
const MAX_PIXELS: u64 = 1 << 26;

fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
}

fn write_png(w: &mut dyn std::io::Write, p: &Picture) -> Result<(), RenderError> {
    let mut a = Animation::still(w, p.width as u32, p.height as u32)?;
    a.push(&p.rgb)?;
    a.finish()
}

/// The field of `values` (a `width × height` picture's) contoured, closed at the border:
/// a ring of outside values around the grid makes every contour a loop.
fn closed_contours(values: &[f32], width: usize, height: usize, outside: f32) -> Contours {
    let (pw, ph) = (width + 2, height + 2);
    let mut padded = vec![outside; pw * ph];
    for j in 0..height {
        padded[(j + 1) * pw + 1..][..width].copy_from_slice(&values[j * width..][..width]);
    }
    let mut c = marching_squares(&padded, pw, ph, [-1.0, -1.0], [1.0, 1.0]);
    // Points on the ring lie half a pixel out at most: keep them on the picture's edge.
    for p in &mut c.points {
        p[0] = p[0].clamp(-0.5, width as f32 - 0.5);
        p[1] = p[1].clamp(-0.5, height as f32 - 0.5);
    }
    c
}

fn picture_size(min: Vec2, max: Vec2, cells: u32) -> Result<(usize, usize)> {
    let size = max - min;
    let long = size.max_element();
    let w = ((size.x / long) * cells as f32).round().max(1.0) as u64;
    let h = ((size.y / long) * cells as f32).round().max(1.0) as u64;
    if w * h > MAX_PIXELS {
        return Err(bad(anyhow!(
            "a picture of {w} x {h} pixels is over 64 megapixels"
        )));
    }
    blobby::limits::check_elements(w * h, 4 + 3 + 4 + 8, || {
        format!("a picture of {w} x {h} pixels")
    })?;
    Ok((w as usize, h as usize))
}

pub fn contour_command(a: &ContourArgs, quiet: bool) -> Result<()> {
    let kind = extension(&a.output);
    if !matches!(kind.as_deref(), Some("svg") | Some("png")) {
        return Err(bad(anyhow!(
            "'{}': blobby contour writes .svg or .png",
            a.output.display()
        )));
    }
    crate::output::check_folder(&a.output)?;
    crate::output::check_target(&a.output, &[&a.scene])?;
    let scene: Scene2 = blobby::scene::load_2d(&a.scene).map_err(bad)?;
    let (min, max) = scene.view.unwrap_or_else(|| scene.bounds());
    let cells = a.resolution.or(scene.resolution).unwrap_or(512);
    let (w, h) = picture_size(min, max, cells)?;
    let t = Instant::now();
    let grid = Grid2::pixels(min, max, w, h);
    let mut values = vec![0.0f32; w * h];
    scene.values_on_grid(&grid, &mut values);
    let outside = scene
        .groups
        .iter()
        .map(|g| g.threshold)
        .fold(f32::MIN_POSITIVE, f32::max);
    let contours = closed_contours(&values, w, h, outside);
    let style = Style::default();
    if kind.as_deref() == Some("svg") {
        let text = svg(&contours, w, h, &style);
        save(&a.output, |out| {
            out.write_all(text.as_bytes()).map_err(RenderError::Io)
        })?;
    } else {
        let threshold = scene.groups[0].threshold;
        let mut p = Picture::new(w, h, threshold, &style);
        p.shade(&values);
        p.draw_contours(&contours);
        save(&a.output, |out| write_png(out, &p))?;
    }
    if !quiet {
        // Pixel units to the scene's: areas scale by the pixel's area.
        let px = (max - min) / Vec2::new(w as f32, h as f32);
        say!(
            "{}: {} x {} cells, {} contours ({} closed), inside area {:.4}, length {:.4}, in {:.3} s",
            a.output.display(),
            w,
            h,
            contours.lines.len(),
            contours.closed.iter().filter(|&&c| c).count(),
            contours.signed_area().abs() * (px.x * px.y) as f64,
            contours.length() * px.x as f64,
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

pub fn animate_command(a: &AnimateArgs, quiet: bool) -> Result<()> {
    let kind = a.output.as_deref().map(extension);
    if let Some(k) = &kind {
        if !matches!(k.as_deref(), Some("apng") | Some("png")) {
            return Err(bad(anyhow!(
                "'{}': blobby animate writes .apng (one animated PNG) or .png (numbered frames)",
                a.output.as_deref().unwrap().display()
            )));
        }
    }
    if let Some(out) = &a.output {
        crate::output::check_folder(out)?;
        crate::output::check_target(out, &[])?;
    }
    let (w, h) = (a.size.0 as usize, a.size.1 as usize);
    if w == 0 || h == 0 || w as u64 * h as u64 > MAX_PIXELS {
        return Err(bad(anyhow!(
            "a picture of {w} x {h} pixels: each side at least 1, at most 64 megapixels"
        )));
    }
    blobby::limits::check_elements((w * h) as u64, 4 + 3 + 8, || {
        format!("frames of {w} x {h} pixels")
    })?;
    // The box in pixels: one unit a pixel, y up.
    let (min, max) = (Vec2::ZERO, Vec2::new(w as f32, h as f32));
    let mut sim = bounce(a.circles as usize, min, max, a.seed);
    let grid = Grid2::pixels(min, max, w, h);
    let style = Style::default();
    let mut values = vec![0.0f32; w * h];
    let mut picture = Picture::new(w, h, 0.5, &style);
    let mut busy = 0.0f64;
    let mut step = |k: u32, picture: &mut Picture| {
        if k > 0 {
            sim.step(1.0 / a.fps as f32);
        }
        let t = Instant::now();
        let group = sim.group();
        group.values_on_grid(&grid, &mut values);
        let contours = marching_squares(&values, w, h, [0.0, 0.0], [1.0, 1.0]);
        picture.shade(&values);
        picture.draw_contours(&contours);
        busy += t.elapsed().as_secs_f64();
    };
    match (&a.output, kind.flatten().as_deref()) {
        (Some(out), Some("apng")) => {
            save(out, |file| {
                let mut anim = Animation::new(file, w as u32, h as u32, a.frames, a.fps)?;
                for k in 0..a.frames {
                    step(k, &mut picture);
                    anim.push(&picture.rgb)?;
                }
                anim.finish()
            })?;
        }
        (Some(out), _) => {
            for k in 0..a.frames {
                step(k, &mut picture);
                save(&frame_path(out, k, a.frames), |file| {
                    write_png(file, &picture)
                })?;
            }
        }
        (None, _) => {
            for k in 0..a.frames {
                step(k, &mut picture);
            }
        }
    }
    if !quiet {
        say!(
            "{} frames of {} circles at {w} x {h}: {:.1} frames a second (field, contours and shading; {:.3} ms a frame)",
            a.frames,
            a.circles,
            a.frames as f64 / busy.max(1e-9),
            busy * 1e3 / a.frames as f64
        );
    }
    Ok(())
}
