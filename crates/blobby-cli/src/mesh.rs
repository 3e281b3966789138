//! `blobby mesh`: a scene or a volume to meshes, post-processed, converted to the output's
//! conventions and written.

use crate::output::{self, Output};
use crate::{
    FormatArg, FrameArg, InsideArg, MeshArgs, MethodArg, NormalsArg, SamplingArg, UnitsArg, UpArg,
    bad, extract_error,
};
use anyhow::{Result, anyhow};
use blobby::extract::{
    ExtractOptions, ExtractStats, FieldSampling, Inside, Method, NormalMode, VolumeOptions,
    extract, extract_volume_stats,
};
use blobby::field::Field;
use blobby::grid::{Grid3, Resolution};
use blobby::io::gltf::{GlbOptions, UpAxis};
use blobby::io::{MeshFormat, VolumeFormat, VolumeReadOptions};
use blobby::mesh::Mesh;
use blobby::mesh::process::SizeMeasure;
use blobby::sample::FieldSource;
use blobby::volume::{Frame, Volume};
use std::io::{IsTerminal, Read};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

type Timings = serde_json::Map<String, serde_json::Value>;

/// One `--iso` level: a value or `auto` (Otsu), and the surface's name.
#[derive(Clone, Debug, PartialEq)]
struct Level {
    value: Option<f64>,
    name: String,
}

/// The readable name of a level: `iso_300`, `iso_m500`, `iso_0.5`.
fn level_name(v: f64) -> String {
    format!("iso_{v}").replace('-', "m")
}

/// Parses the `--iso` items: `300`, `-500`, `auto`, `skin=-500`, `bone=auto`.
fn parse_levels(items: &[String]) -> Result<Vec<Level>> {
    let mut out: Vec<Level> = Vec::new();
    for item in items {
        let item = item.trim();
        let (name, value) = match item.split_once('=') {
            Some((n, v)) => (Some(n.trim()), v.trim()),
            None => (None, item),
        };
        let value = if value.eq_ignore_ascii_case("auto") {
            None
        } else {
            let v: f64 = value.parse().map_err(|_| {
                bad(anyhow!(
                    "--iso takes numbers, `auto` or NAME=LEVEL, found '{item}'"
                ))
            })?;
            if !v.is_finite() {
                return Err(bad(anyhow!("--iso must be a finite number, found {item}")));
            }
            Some(v)
        };
        let name = match name {
            Some(n) => {
                let ok = !n.is_empty()
                    && !n.starts_with('.')
                    && n.chars()
                        .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
                if !ok {
                    return Err(bad(anyhow!(
                        "--iso {item}: a surface's name is letters, digits, '_', '-' and '.' (it goes into file names)"
                    )));
                }
                n.to_owned()
            }
            None => match value {
                Some(v) => level_name(v),
                None => "auto".to_owned(),
            },
        };
        if let Some(v) = value {
            if out.iter().any(|l| l.value == Some(v)) {
                return Err(bad(anyhow!("the same --iso level is given twice ({v})")));
            }
        }
        if out.iter().any(|l| l.name == name) {
            return Err(bad(anyhow!("two --iso surfaces are named '{name}'")));
        }
        out.push(Level { value, name });
    }
    Ok(out)
}

/// Parses `--min-component`: `N` (triangles), `triangles=N`, `area=A`, `volume=V`.
fn parse_min_component(s: &str) -> Result<(SizeMeasure, f64)> {
    let (by, v) = match s.split_once('=') {
        Some((k, v)) => {
            let by = match k.trim() {
                "triangles" => SizeMeasure::Triangles,
                "area" => SizeMeasure::Area,
                "volume" => SizeMeasure::Volume,
                other => {
                    return Err(bad(anyhow!(
                        "--min-component {s}: measure '{other}' is not one of triangles, area, volume"
                    )));
                }
            };
            (by, v.trim())
        }
        None => (SizeMeasure::Triangles, s.trim()),
    };
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok((by, x)),
        _ => Err(bad(anyhow!(
            "--min-component takes N (triangles), area=A or volume=V with a non-negative number, found '{s}'"
        ))),
    }
}

/// What turns the extracted meshes into the output's conventions.
struct Conventions {
    /// Multiply positions by this.
    scale: f64,
    /// The file's up axis.
    up: UpAxis,
}

impl Conventions {
    fn of(a: &MeshArgs, format: MeshFormat, volume: bool) -> Result<Conventions> {
        let scale = match (a.units, a.scale) {
            (Some(u), _) => {
                // Scans are in millimetres; scenes are taken as metres (as Blender's).
                let source_mm = volume;
                match (u, source_mm) {
                    (UnitsArg::M, true) => 1e-3,
                    (UnitsArg::Mm, false) => 1e3,
                    _ => 1.0,
                }
            }
            (None, Some(s)) if s.is_finite() && s > 0.0 => s,
            (None, Some(s)) => {
                return Err(bad(anyhow!("--scale must be a positive number, found {s}")));
            }
            (None, None) => 1.0,
        };
        let up = match a.up {
            Some(UpArg::Y) => UpAxis::Y,
            Some(UpArg::Z) => UpAxis::Z,
            None if format == MeshFormat::Glb => UpAxis::Y,
            None => UpAxis::Z,
        };
        Ok(Conventions { scale, up })
    }

    /// Applies the scale, and the up axis for formats that do not record it (glTF's writer
    /// rotates and marks the file itself).
    fn apply(&self, mesh: &mut Mesh, format: MeshFormat) {
        let s = self.scale;
        if s != 1.0 {
            for p in &mut mesh.positions {
                *p = p.map(|x| (f64::from(x) * s) as f32);
            }
        }
        if self.up == UpAxis::Y && format != MeshFormat::Glb {
            for p in mesh.positions.iter_mut().chain(mesh.normals.iter_mut()) {
                *p = [p[0], p[2], -p[1]];
            }
        }
    }
}

/// The furthest position reported so far: threads report progress out of order, and a bar
/// moved only by what passes this never runs backwards.
#[derive(Default)]
struct Forward(AtomicU64);

impl Forward {
    /// Whether `done` is further than anything reported before (and records it).
    fn advance(&self, done: u64) -> bool {
        self.0.fetch_max(done, Ordering::Relaxed) < done
    }
}

/// The label of a level's bar: its stage, its name and, with several, which of them.
fn level_label(name: &str, i: usize, n: usize) -> String {
    if n > 1 {
        format!("meshing {name} ({}/{n})", i + 1)
    } else {
        format!("meshing {name}")
    }
}

/// A progress bar for one stage, labelled, and the callback that moves it (only forwards:
/// threads report out of order).
fn progress(
    quiet: bool,
    label: String,
) -> (
    Option<indicatif::ProgressBar>,
    Option<blobby::extract::Progress>,
) {
    progress_in(quiet, label, "bricks")
}

/// A progress bar on standard error (none when quiet or not a terminal) counting `unit`s,
/// and the callback that moves it.
pub(crate) fn progress_in(
    quiet: bool,
    label: String,
    unit: &str,
) -> (
    Option<indicatif::ProgressBar>,
    Option<blobby::extract::Progress>,
) {
    if quiet || !std::io::stderr().is_terminal() {
        return (None, None);
    }
    let pb = indicatif::ProgressBar::new(0);
    pb.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{spinner}} {{msg}} [{{bar:40}}] {{pos}}/{{len}} {unit}"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb.set_message(label);
    let bar = pb.clone();
    let high = Forward::default();
    let cb: blobby::extract::Progress = Arc::new(move |done, total| {
        bar.set_length(total);
        if high.advance(done) {
            bar.set_position(done);
        }
    });
    (Some(pb), Some(cb))
}

pub fn mesh_command(a: &MeshArgs, quiet: bool) -> Result<()> {
    let t0 = Instant::now();
    let stdin_scene = a.scene.as_deref().is_some_and(|p| p.as_os_str() == "-");
    let inputs: Vec<&Path> = a
        .volume
        .as_deref()
        .into_iter()
        .chain(a.scene.as_deref().filter(|_| !stdin_scene))
        .collect();
    // The output and every flag are checked before any work.
    let out = output::plan(&a.output, a.format.map(FormatArg::format), &inputs)?;
    let conventions = Conventions::of(a, out.format, a.volume.is_some())?;
    let min_component = a
        .min_component
        .as_deref()
        .map(parse_min_component)
        .transpose()?;
    let res = match (a.resolution, a.cell_size) {
        (Some(n), _) => Some(Resolution::Cells(n)),
        (None, Some(h)) => {
            if !(h.is_finite() && h > 0.0) {
                return Err(bad(anyhow!(
                    "--cell-size must be a positive number, found {h}"
                )));
            }
            Some(Resolution::CellSize(h))
        }
        _ => None,
    };
    let opts = ExtractOptions {
        method: match a.method {
            MethodArg::Mc33 => Method::Mc33,
            MethodArg::Mc => Method::Classic,
            MethodArg::Mt6 => Method::Mt6,
            MethodArg::Mt5 => Method::Mt5,
            MethodArg::Rmt => Method::Rmt,
            MethodArg::SurfaceNets => Method::SurfaceNets,
            MethodArg::Dc => Method::Dc,
            MethodArg::Continuation => Method::Continuation,
            MethodArg::Octree => Method::Octree,
        },
        normals: match a.normals {
            NormalsArg::Gradient => NormalMode::Gradient,
            NormalsArg::Grid => NormalMode::Grid,
            NormalsArg::Faces => NormalMode::Faces,
            NormalsArg::None => NormalMode::None,
        },
        field_sampling: match a.sampling {
            SamplingArg::Auto => FieldSampling::Auto,
            SamplingArg::Bricks => FieldSampling::Bricks,
            SamplingArg::Dense => FieldSampling::Dense,
        },
        find_blobs: !a.no_blobs,
        refine_steps: a.refine,
        ..Default::default()
    };
    let mut timings = Timings::new();
    let (mut meshes, targets) = if let Some(vol) = &a.volume {
        if a.sampling != SamplingArg::Auto {
            return Err(bad(anyhow!(
                "--sampling applies to scenes only (a volume is already one dense array)"
            )));
        }
        if a.refine > 0 || a.no_blobs {
            return Err(bad(anyhow!(
                "--refine and --no-blobs apply to scenes only (a volume's values between its samples are not known)"
            )));
        }
        let levels = parse_levels(&a.iso)?;
        let names: Vec<&str> = levels.iter().map(|l| l.name.as_str()).collect();
        let targets = output::targets(&out, &names)?;
        for t in targets.iter().filter(|t| t.as_os_str() != "-") {
            output::check_target(t, &inputs)?;
        }
        let meshes = mesh_volume(vol, a, &levels, &opts, quiet, &mut timings)?;
        (meshes, targets)
    } else {
        let volume_only = a.close
            || !a.iso.is_empty()
            || a.inside.is_some()
            || a.endian.is_some()
            || a.header_bytes.is_some()
            || a.spacing.is_some()
            || a.origin.is_some()
            || a.smooth.is_some()
            || a.step.is_some()
            || a.roi.is_some()
            || a.dims.is_some()
            || a.dtype.is_some()
            || a.series.is_some()
            || a.frame.is_some();
        if volume_only {
            return Err(bad(anyhow!(
                "--iso, --inside, --close, --smooth, --step, --roi, --dims, --dtype, --endian, --header-bytes, --spacing, --origin, --series and --frame apply to --volume only"
            )));
        }
        let path = a
            .scene
            .as_deref()
            .ok_or_else(|| bad(anyhow!("no scene given")))?;
        let targets = output::targets(&out, &["surface"])?;
        let scene = if stdin_scene {
            // No more text than the memory budget lets the parser take.
            let most = blobby::limits::memory_budget() / blobby::scene::TOML_MEMORY_FACTOR;
            let mut text = String::new();
            std::io::stdin()
                .take(most + 1)
                .read_to_string(&mut text)
                .map_err(|e| {
                    bad(anyhow::Error::new(e).context("reading the scene from standard input"))
                })?;
            blobby::scene::parse(&text, "<stdin>").map_err(bad)?
        } else {
            blobby::scene::load(path).map_err(bad)?
        };
        let field = scene.build().map_err(bad)?;
        timings.insert("read".into(), t0.elapsed().as_secs_f64().into());
        let res = res.or(scene.resolution()).unwrap_or(Resolution::Cells(128));
        let t = Instant::now();
        let grid = Grid3::fit(&field.bounds(), res, 1).map_err(bad)?;
        let src = FieldSource::new(&*field, grid);
        let (pb, cb) = progress(quiet, "meshing the scene".into());
        let o = ExtractOptions {
            progress: cb,
            ..opts.clone()
        };
        let (mesh, stats) = extract(&src, &o).map_err(extract_error)?;
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        add_stage_times(&mut timings, &stats);
        if stats.boundary_crossings > 0 && !quiet {
            say!(
                "warning: the surface reaches the edge of the sampled bounds; the mesh is open there (set larger [mesh] bounds)"
            );
        }
        if mesh.triangles.is_empty() && !quiet {
            say!("warning: {}", empty_scene_message(&*field, &grid));
        }
        let b = stats.blobs;
        if b.added > 0 && !quiet {
            say!(
                "{} blob{} between the grid's nodes meshed on a finer grid",
                b.added,
                if b.added == 1 { "" } else { "s" }
            );
        }
        if b.over_budget && !quiet {
            say!(
                "warning: more than {} blobs fall between the grid's nodes (the cells are larger than many elements), none meshed: the grid is too coarse for them; use a finer --resolution or --cell-size",
                b.candidates - 1
            );
        } else if b.skipped + b.too_small > 0 && !quiet {
            say!(
                "warning: {} blob{} between the grid's nodes not meshed ({} next to another surface, {} smaller than a cell): the grid is too coarse for them; use a finer --resolution or --cell-size",
                b.skipped + b.too_small,
                if b.skipped + b.too_small == 1 {
                    ""
                } else {
                    "s"
                },
                b.skipped,
                b.too_small
            );
        }
        timings.insert("extract".into(), t.elapsed().as_secs_f64().into());
        (vec![("surface".to_owned(), mesh)], targets)
    };
    let t = Instant::now();
    for (_, mesh) in &mut meshes {
        postprocess(mesh, a, min_component)?;
    }
    if a.keep_largest || min_component.is_some() || a.mesh_smooth.is_some() || a.decimate.is_some()
    {
        timings.insert("postprocess".into(), t.elapsed().as_secs_f64().into());
    }
    for (_, mesh) in &mut meshes {
        conventions.apply(mesh, out.format);
    }
    let t = Instant::now();
    output::write(&out, &targets, &meshes, &GlbOptions::up(conventions.up))?;
    timings.insert("write".into(), t.elapsed().as_secs_f64().into());
    timings.insert("total".into(), t0.elapsed().as_secs_f64().into());
    if let Some(peak) = peak_memory() {
        timings.insert("peak_memory_bytes".into(), peak.into());
    }
    if a.timings {
        say!("{}", serde_json::Value::Object(timings));
    }
    if !quiet {
        report(&out, &targets, &meshes);
    }
    Ok(())
}

/// One line per mesh on stderr: where it went, its name and size.
fn report(out: &Output, targets: &[std::path::PathBuf], meshes: &[(String, Mesh)]) {
    for (i, (name, mesh)) in meshes.iter().enumerate() {
        let path = &targets[i.min(targets.len() - 1)];
        let place = match out.path {
            None => "standard output".to_owned(),
            Some(_) => path.display().to_string(),
        };
        say!(
            "{place}: {name}: {} vertices, {} triangles",
            mesh.positions.len(),
            mesh.triangles.len()
        );
    }
}

/// Why a scene gave no surface, and what to do: a finer grid finds it (the elements are
/// smaller than the cells), or nothing in the field is inside.
fn empty_scene_message(field: &dyn Field, grid: &Grid3) -> String {
    let cells = grid.cells().into_iter().max().unwrap_or(1);
    let mut n = cells.saturating_mul(2);
    while n <= 1024 {
        let Ok(g) = Grid3::fit(&field.bounds(), Resolution::Cells(n), 1) else {
            break;
        };
        let src = FieldSource::new(field, g);
        let o = ExtractOptions {
            normals: NormalMode::None,
            ..Default::default()
        };
        if extract(&src, &o).is_ok_and(|(m, _)| !m.triangles.is_empty()) {
            return format!(
                "the surface is empty at {cells} cells along the longest axis: the grid is too coarse for the smallest element; try --resolution {n} or finer"
            );
        }
        n = n.saturating_mul(2);
    }
    "the surface is empty: no point of the field is inside, even on a grid of 1024 cells (check the threshold and the elements' radii and strengths)".to_owned()
}

/// Adds the extraction's stage times to the `--timings` object (summed over levels), those
/// of the path it took: `sample_cpu` (the field sampled), `polygonize_cpu` (the bricks'
/// cells), `count_cpu` and `write_cpu` (the row passes' two passes), CPU seconds summed over
/// threads; `merge` (the bricks' pieces joined) and `normals`, wall seconds.
fn add_stage_times(t: &mut Timings, s: &ExtractStats) {
    let bricks = !s.row_passes;
    let sampled = bricks || s.sample_seconds > 0.0;
    for (k, v, shown) in [
        ("sample_cpu", s.sample_seconds, sampled),
        ("polygonize_cpu", s.polygonize_seconds, bricks),
        ("count_cpu", s.count_seconds, s.row_passes),
        ("write_cpu", s.write_seconds, s.row_passes),
        ("merge", s.merge_seconds, bricks),
        ("normals", s.normals_seconds, true),
    ] {
        if !shown {
            continue;
        }
        let old = t.get(k).and_then(|x| x.as_f64()).unwrap_or(0.0);
        t.insert(k.into(), (old + v).into());
    }
    // What the field cost: its evaluations at grid nodes (a count, not a time).
    let old = t.get("evaluated").and_then(|x| x.as_u64()).unwrap_or(0);
    t.insert("evaluated".into(), (old + s.evaluated).into());
}

/// Largest body, small pieces, Taubin smoothing, decimation, in that order.
fn postprocess(mesh: &mut Mesh, a: &MeshArgs, min: Option<(SizeMeasure, f64)>) -> Result<()> {
    if a.keep_largest {
        *mesh = blobby::mesh::process::keep_largest_body(mesh);
    }
    if let Some((by, size)) = min {
        *mesh = blobby::mesh::process::drop_small_components(mesh, by, size);
    }
    if let Some(n) = a.mesh_smooth {
        blobby::mesh::process::taubin_smooth(mesh, n, 0.5, -0.53);
    }
    if let Some(target) = a.decimate {
        *mesh = blobby::mesh::decimate::decimate(mesh, target as usize);
    }
    Ok(())
}

pub fn volume_read_options(
    a_series: &Option<String>,
    a: Option<&MeshArgs>,
) -> Result<VolumeReadOptions> {
    let mut o = VolumeReadOptions::default();
    if let Some(s) = a_series {
        o.dicom = o.dicom.with_series(s.clone());
    }
    if let Some(a) = a {
        if let Some(d) = &a.dims {
            let dims = [d[0], d[1], d[2]];
            let mut raw = blobby::io::raw::RawOptions::new(dims);
            if let Some(t) = &a.dtype {
                raw = raw.dtype_name(t).map_err(bad)?;
            }
            raw = raw.endian(match a.endian {
                Some(crate::EndianArg::Big) => blobby::volume::Endian::Big,
                _ => blobby::volume::Endian::Little,
            });
            if let Some(sp) = &a.spacing {
                raw = raw.spacing(checked_spacing(sp)?);
            }
            if let Some(or) = &a.origin {
                raw = raw.origin(checked_origin(or)?);
            }
            o.raw = Some(raw.header_bytes(a.header_bytes.unwrap_or(0)));
        } else if a.dtype.is_some() || a.endian.is_some() || a.header_bytes.is_some() {
            return Err(bad(anyhow!(
                "--dtype, --endian and --header-bytes describe a raw volume: give --dims too"
            )));
        }
    }
    Ok(o)
}

fn checked_spacing(sp: &[f64]) -> Result<[f64; 3]> {
    if sp.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(bad(anyhow!(
            "--spacing must be positive numbers, found {sp:?}"
        )));
    }
    Ok([sp[0], sp[1], sp[2]])
}

fn checked_origin(o: &[f64]) -> Result<[f64; 3]> {
    if o.iter().any(|v| !v.is_finite()) {
        return Err(bad(anyhow!("--origin must be finite numbers, found {o:?}")));
    }
    Ok([o[0], o[1], o[2]])
}

/// `--spacing` for a .npy: the step along each array axis, whichever storage axis holds it
/// (a C-order array's last axis is stored first).
fn with_array_spacing(vol: Volume, sp: [f64; 3]) -> Volume {
    let axes = vol.axes.map(|d| {
        let c = (0..3)
            .max_by(|&i, &j| d[i].abs().total_cmp(&d[j].abs()))
            .unwrap_or(0);
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        d.map(|x| x / len * sp[c])
    });
    vol.with_axes(axes)
}

fn mesh_volume(
    path: &Path,
    a: &MeshArgs,
    levels: &[Level],
    opts: &ExtractOptions,
    quiet: bool,
    timings: &mut Timings,
) -> Result<Vec<(String, Mesh)>> {
    if a.resolution.is_some() || a.cell_size.is_some() {
        return Err(bad(anyhow!(
            "--resolution and --cell-size apply to scenes; a volume is meshed at its own sampling (see --step)"
        )));
    }
    for (flag, v, n) in [
        ("--roi", a.roi.as_ref().map(|v| v.len()), 6),
        ("--dims", a.dims.as_ref().map(|v| v.len()), 3),
        ("--spacing", a.spacing.as_ref().map(|v| v.len()), 3),
        ("--origin", a.origin.as_ref().map(|v| v.len()), 3),
    ] {
        if let Some(len) = v {
            if len != n {
                return Err(bad(anyhow!(
                    "{flag} takes {n} comma-separated numbers, found {len}"
                )));
            }
        }
    }
    let dicom = blobby::io::volume_format::detect(path).is_ok_and(|f| f == VolumeFormat::Dicom);
    if a.series.is_some() && !dicom {
        return Err(bad(anyhow!(
            "--series selects a series of DICOM files; {} is not a DICOM folder, DICOMDIR or file",
            path.display()
        )));
    }
    let t = Instant::now();
    let ro = volume_read_options(&a.series, Some(a))?;
    let file = match &ro.raw {
        // --dims: raw samples, whatever the extension says.
        Some(raw) => blobby::io::raw::read_raw(path, raw)
            .map(|volume| blobby::io::VolumeFile {
                volume,
                format: VolumeFormat::Raw,
                description: None,
                frame: None,
                series_uid: None,
                series_number: None,
                warnings: Vec::new(),
            })
            .map_err(bad)?,
        None => blobby::io::read_volume(path, &ro).map_err(bad)?,
    };
    if !quiet {
        for w in &file.warnings {
            say!("warning: {}", blobby::limits::escape_cut(w, 2000));
        }
    }
    let mut vol = file.volume;
    if a.dims.is_none() {
        // --spacing and --origin give a frame to formats without one (.npy), or replace it.
        if let Some(sp) = &a.spacing {
            let sp = checked_spacing(sp)?;
            vol = if file.format == VolumeFormat::Npy {
                with_array_spacing(vol, sp)
            } else {
                vol.with_spacing(sp)
            };
        }
        if let Some(o) = &a.origin {
            vol = vol.with_origin(checked_origin(o)?);
        }
    }
    if let Some(f) = a.frame {
        let to = match f {
            FrameArg::Lps => Frame::Lps,
            FrameArg::Ras => Frame::Ras,
        };
        let from = file.frame.ok_or_else(|| {
            bad(anyhow!(
                "--frame: {} states no anatomical frame ({} files say nothing of LPS or RAS)",
                path.display(),
                file.format.name()
            ))
        })?;
        vol = vol.in_frame(from, to);
    }
    timings.insert("read".into(), t.elapsed().as_secs_f64().into());
    let t = Instant::now();
    let ctx = || path.display().to_string();
    if let Some(r) = &a.roi {
        vol = blobby::filter::crop(&vol, [r[0], r[1], r[2]], [r[3], r[4], r[5]])
            .map_err(|e| bad(anyhow::Error::new(e).context(ctx())))?;
    }
    if let Some(sigma) = a.smooth {
        if !(sigma.is_finite() && sigma >= 0.0) {
            return Err(bad(anyhow!(
                "--smooth must be a non-negative number, found {sigma}"
            )));
        }
        vol = blobby::filter::gaussian_smooth(&vol, sigma)
            .map_err(|e| bad(anyhow::Error::new(e).context(ctx())))?;
    }
    if let Some(step) = a.step {
        vol = blobby::filter::downsample(&vol, step as usize)
            .map_err(|e| bad(anyhow::Error::new(e).context(ctx())))?;
    }
    if a.roi.is_some() || a.step.is_some() || a.smooth.is_some() {
        timings.insert("filter".into(), t.elapsed().as_secs_f64().into());
    }
    let t = Instant::now();
    let vo = VolumeOptions {
        extract: opts.clone(),
        close: a.close,
        inside: match a.inside {
            Some(InsideArg::Below) => Inside::Below,
            _ => Inside::Above,
        },
    };
    let mut out = Vec::new();
    for (i, level) in levels.iter().enumerate() {
        let iso = match level.value {
            Some(v) => v,
            None => {
                let v = blobby::stats::Histogram::of(&vol, 256)
                    .otsu()
                    .ok_or_else(|| {
                        bad(anyhow!(
                            "--iso auto: {} is constant, so it has no Otsu level",
                            path.display()
                        ))
                    })?;
                if !quiet {
                    say!("{}: iso level (Otsu) {v}", level.name);
                }
                v
            }
        };
        let (pb, cb) = progress(quiet, level_label(&level.name, i, levels.len()));
        let vo = VolumeOptions {
            extract: ExtractOptions {
                progress: cb,
                ..vo.extract.clone()
            },
            ..vo.clone()
        };
        let (mesh, stats) =
            extract_volume_stats(&vol, iso, &vo).map_err(|e| extract_error(e).context(ctx()))?;
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        add_stage_times(timings, &stats);
        if !quiet {
            if stats.boundary_crossings > 0 && !a.close {
                say!(
                    "warning: {} (level {iso}): the surface is cut by the volume's boundary and left open there (--close closes it)",
                    level.name
                );
            }
            if mesh.triangles.is_empty() {
                let h = blobby::stats::Histogram::of(&vol, 1);
                say!(
                    "warning: {} (level {iso}): the surface is empty: nothing is {} this level (the values run from {} to {}; `blobby info {}` suggests levels)",
                    level.name,
                    if matches!(a.inside, Some(InsideArg::Below)) {
                        "below"
                    } else {
                        "above"
                    },
                    h.min,
                    h.max,
                    path.display()
                );
            }
        }
        out.push((level.name.clone(), mesh));
    }
    timings.insert("extract".into(), t.elapsed().as_secs_f64().into());
    Ok(out)
}

/// The process's peak resident memory so far (Linux: `VmHWM` of `/proc/self/status`).
fn peak_memory() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse_with_names_auto_and_readable_defaults() {
        let items: Vec<String> = ["-500", "3e2", "bone2=1200", "auto", "0.5"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let l = parse_levels(&items).unwrap();
        let names: Vec<&str> = l.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, ["iso_m500", "iso_300", "bone2", "auto", "iso_0.5"]);
        assert_eq!(l[2].value, Some(1200.0));
        assert_eq!(l[3].value, None);
        for bad_items in [
            &["300", "3e2"][..],
            &["a=1", "a=2"],
            &["x/y=1"],
            &["nan"],
            &["abc"],
        ] {
            let v: Vec<String> = bad_items.iter().map(|s| s.to_string()).collect();
            assert!(parse_levels(&v).is_err(), "{bad_items:?}");
        }
    }

    #[test]
    fn progress_never_runs_backwards_and_names_its_level() {
        let f = Forward::default();
        assert!(f.advance(5));
        assert!(!f.advance(3), "a late report of less work is not shown");
        assert!(!f.advance(5));
        assert!(f.advance(9));
        assert_eq!(level_label("skin", 0, 2), "meshing skin (1/2)");
        assert_eq!(level_label("iso_300", 0, 1), "meshing iso_300");
    }

    #[test]
    fn min_component_sizes() {
        assert_eq!(
            parse_min_component("100").unwrap(),
            (SizeMeasure::Triangles, 100.0)
        );
        assert_eq!(
            parse_min_component("area=2.5").unwrap(),
            (SizeMeasure::Area, 2.5)
        );
        assert_eq!(
            parse_min_component("volume=7").unwrap(),
            (SizeMeasure::Volume, 7.0)
        );
        for s in ["-1", "mass=3", "area=", "volume=inf"] {
            assert!(parse_min_component(s).is_err(), "{s}");
        }
    }
}
