//! A 2D field as a picture: each pixel shaded by its value through a table of colours, the
//! contour drawn over it; and contours as SVG.

use crate::extract::Contours;
use crate::render::to_srgb8 as srgb8;
use glam::Vec3;
use std::fmt::Write as _;

/// The colours of a 2D picture (linear RGB).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Style {
    /// Inside, at the contour.
    pub rim: Vec3,
    /// Inside, deep (a value of three times minus the threshold and below).
    pub core: Vec3,
    /// Outside, at the contour.
    pub glow: Vec3,
    /// Outside, far (where the field is the threshold: no element reaches).
    pub background: Vec3,
    /// The contour line.
    pub line: Vec3,
}

impl Default for Style {
    fn default() -> Self {
        Style {
            rim: Vec3::new(0.90, 0.45, 0.10),
            core: Vec3::new(0.98, 0.85, 0.35),
            glow: Vec3::new(0.10, 0.16, 0.32),
            background: Vec3::new(0.012, 0.015, 0.03),
            line: Vec3::new(0.02, 0.01, 0.0),
        }
    }
}

/// Entries of the colour table.
const LUT: usize = 1024;

/// An 8-bit sRGB picture of a 2D field, one value a pixel.
#[derive(Clone, Debug)]
pub struct Picture {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `3 * width * height` bytes, rows from the top.
    pub rgb: Vec<u8>,
    table: Vec<[u8; 3]>,
    lo: f32,
    scale: f32,
    line: [u8; 3],
}

impl Picture {
    /// A black picture for a field whose outside runs up to `threshold` (a metaball group's).
    pub fn new(width: usize, height: usize, threshold: f32, style: &Style) -> Picture {
        let t = threshold.abs().max(f32::MIN_POSITIVE);
        let (lo, hi) = (-3.0 * t, t);
        let table = (0..LUT)
            .map(|k| {
                let v = lo + (hi - lo) * (k as f32 + 0.5) / LUT as f32;
                let c = if v < 0.0 {
                    let a = (-v / (3.0 * t)).clamp(0.0, 1.0);
                    style.rim + (style.core - style.rim) * a
                } else {
                    let a = (v / t).clamp(0.0, 1.0).powf(0.35);
                    style.glow + (style.background - style.glow) * a
                };
                srgb8(c)
            })
            .collect();
        Picture {
            width,
            height,
            rgb: vec![0; 3 * width * height],
            table,
            lo,
            scale: LUT as f32 / (hi - lo),
            line: srgb8(style.line),
        }
    }

    /// Shades every pixel by its value (`width * height` values, rows from the top).
    pub fn shade(&mut self, values: &[f32]) {
        use rayon::prelude::*;
        assert_eq!(values.len(), self.width * self.height, "one value a pixel");
        let (table, lo, scale) = (&self.table, self.lo, self.scale);
        self.rgb
            .par_chunks_mut(3 * self.width.max(1) * 16)
            .zip(values.par_chunks(self.width.max(1) * 16))
            .for_each(|(rgb, vs)| {
                let table: &[[u8; 3]; LUT] = table[..].try_into().expect("LUT entries");
                for (px, &v) in rgb.chunks_exact_mut(3).zip(vs) {
                    // NaN goes to entry 0 (`as` saturates).
                    let k = (((v - lo) * scale) as i32).clamp(0, LUT as i32 - 1) as usize;
                    let c = table[k];
                    px[0] = c[0];
                    px[1] = c[1];
                    px[2] = c[2];
                }
            });
    }

    /// Draws the contours, whose points are in pixels (the centre of pixel `(i, j)` at
    /// `(i, j)`, as [`crate::extract::marching_squares`] gives them over a picture's values
    /// with unit spacing), one pixel wide.
    pub fn draw_contours(&mut self, c: &Contours) {
        let (w, h) = (self.width as f32, self.height as f32);
        let mut plot = |x: f32, y: f32| {
            let (x, y) = (x.round(), y.round());
            if x >= 0.0 && y >= 0.0 && x < w && y < h {
                let k = 3 * (y as usize * self.width + x as usize);
                self.rgb[k..k + 3].copy_from_slice(&self.line);
            }
        };
        for (line, &closed) in c.lines.iter().zip(&c.closed) {
            let n = line.len();
            let segments = if closed { n } else { n.saturating_sub(1) };
            for k in 0..segments {
                let p = c.points[line[k] as usize];
                let q = c.points[line[(k + 1) % n] as usize];
                let steps = (q[0] - p[0]).abs().max((q[1] - p[1]).abs()).ceil().max(1.0);
                for s in 0..=steps as usize {
                    let t = s as f32 / steps;
                    plot(p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t);
                }
            }
        }
    }
}

/// The contours as an SVG document of `width × height` pixels (their points in pixels):
/// the closed loops filled (even-odd, so holes stay open) and every line stroked.
pub fn svg(c: &Contours, width: usize, height: usize, style: &Style) -> String {
    let hex = |v: Vec3| {
        let [r, g, b] = srgb8(v);
        format!("#{r:02x}{g:02x}{b:02x}")
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" \
         viewBox=\"0 0 {width} {height}\">"
    );
    let _ = writeln!(
        out,
        "<rect width=\"{width}\" height=\"{height}\" fill=\"{}\"/>",
        hex(style.background)
    );
    let path = |closed_only: bool| {
        let mut d = String::new();
        for (line, &closed) in c.lines.iter().zip(&c.closed) {
            if closed_only && !closed {
                continue;
            }
            for (k, &i) in line.iter().enumerate() {
                let p = c.points[i as usize];
                let _ = write!(
                    d,
                    "{}{:.2} {:.2}",
                    if k == 0 { "M" } else { " L" },
                    p[0] + 0.5,
                    p[1] + 0.5
                );
            }
            if closed {
                d.push_str(" Z ");
            } else {
                d.push(' ');
            }
        }
        d
    };
    let _ = writeln!(
        out,
        "<path fill=\"{}\" fill-rule=\"evenodd\" stroke=\"none\" d=\"{}\"/>",
        hex(style.rim),
        path(true).trim_end()
    );
    let _ = writeln!(
        out,
        "<path fill=\"none\" stroke=\"{}\" stroke-width=\"1\" stroke-linejoin=\"round\" d=\"{}\"/>",
        hex(style.glow * 0.5),
        path(false).trim_end()
    );
    out.push_str("</svg>\n");
    out
}
