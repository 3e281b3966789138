//! The `blobby` command line: raw arguments become validated settings in one step, then the
//! library does the work. Exit status: 0 success, 1 the work failed, 2 bad arguments or input.

use anyhow::{Context, Result, anyhow};
use blobby::extract::{
    ExtractError, ExtractOptions, ExtractStats, FieldSampling, Inside, Method, NormalMode,
    VolumeOptions, extract, extract_volume_stats,
};
use blobby::grid::{Grid3, Resolution};
use blobby::io::VolumeReadOptions;
use blobby::io::raw::RawOptions;
use blobby::mesh::Mesh;
use blobby::sample::FieldSource;
use clap::{Parser, Subcommand, ValueEnum};
use std::ffi::OsString;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Implicit surfaces to meshes: metaballs, SDF/CSG scenes and scalar volumes, polygonised
/// with a topologically correct Marching Cubes 33.
#[derive(Parser, Debug)]
#[command(name = "blobby", version, about, propagate_version = true)]
pub struct Cli {
    /// Worker threads (default: all cores).
    #[arg(long, global = true, value_parser = clap::value_parser!(u16).range(1..=1024))]
    pub threads: Option<u16>,
    /// Print nothing but errors.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Mesh a scene file (TOML) or a scalar volume (`--volume FILE.nrrd --iso V`).
    Mesh(Box<MeshArgs>),
    /// Report on a mesh (validation: watertight, manifold, genus, area, volume...) or a volume.
    Info(InfoArgs),
}

/// `blobby mesh`.
#[derive(clap::Args, Debug)]
pub struct MeshArgs {
    /// Scene file (TOML); see docs/scene-format.md.
    #[arg(required_unless_present = "volume", conflicts_with = "volume")]
    pub scene: Option<PathBuf>,
    /// A scalar volume to mesh instead of a scene: .nrrd/.nhdr, .nii/.nii.gz/.hdr, .npy, .raw
    /// (with --dims and --dtype), .vtk, .vti, or a directory of DICOM slices.
    #[arg(long, requires = "iso")]
    pub volume: Option<PathBuf>,
    /// Iso level for --volume; repeat it for several surfaces in one pass (skin and bone).
    #[arg(long, allow_hyphen_values = true, action = clap::ArgAction::Append)]
    pub iso: Vec<f64>,
    /// Which side of the iso level is inside (volumes; default: above).
    #[arg(long, value_enum)]
    pub inside: Option<InsideArg>,
    /// Output mesh; the format follows the extension (.ply, .stl, .obj, .glb). With several
    /// iso levels, .glb holds one named mesh per level; other formats get one file per level,
    /// named STEM.iso-LEVEL.EXT.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Cells along the longest axis of the bounds (scenes).
    #[arg(long, conflicts_with = "cell_size", value_parser = clap::value_parser!(u32).range(1..=65536))]
    pub resolution: Option<u32>,
    /// Cell size in world units (scenes).
    #[arg(long, allow_hyphen_values = true)]
    pub cell_size: Option<f32>,
    /// Polygonisation method.
    #[arg(long, value_enum, default_value_t = MethodArg::Mc33)]
    pub method: MethodArg,
    /// Vertex normals.
    #[arg(long, value_enum, default_value_t = NormalsArg::Gradient)]
    pub normals: NormalsArg,
    /// How a scene's field is sampled (scenes).
    #[arg(long, value_enum, default_value_t = SamplingArg::Auto)]
    pub sampling: SamplingArg,
    /// Close surfaces cut by the volume's boundary (volumes).
    #[arg(long)]
    pub close: bool,
    /// Gaussian smoothing of the volume before extraction, sigma in world units (mm).
    #[arg(long, allow_hyphen_values = true)]
    pub smooth: Option<f64>,
    /// Keep every N-th sample along each axis (downsampling) before extraction.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub step: Option<u32>,
    /// Crop the volume to voxel indices X0,Y0,Z0,X1,Y1,Z1 (X1 etc. exclusive).
    #[arg(long, value_delimiter = ',')]
    pub roi: Option<Vec<usize>>,
    /// Keep only the largest connected component of the mesh.
    #[arg(long)]
    pub keep_largest: bool,
    /// Taubin smoothing of the mesh (volume preserving), this many iterations.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=10000))]
    pub mesh_smooth: Option<u32>,
    /// Decimate to about this many triangles, keeping the mesh closed and manifold.
    #[arg(long, value_parser = clap::value_parser!(u64).range(4..))]
    pub decimate: Option<u64>,
    /// Raw volumes: dimensions X,Y,Z. Giving them reads the file as raw samples, whatever
    /// its extension.
    #[arg(long, value_delimiter = ',')]
    pub dims: Option<Vec<usize>>,
    /// Raw volumes: scalar type (u8 i8 u16 i16 u32 i32 f32 f64).
    #[arg(long)]
    pub dtype: Option<String>,
    /// Raw volumes: byte order (default little).
    #[arg(long, value_enum)]
    pub endian: Option<EndianArg>,
    /// Voxel spacing X,Y,Z: the layout of a raw volume, or a frame for a .npy (replaces the
    /// file's own spacing and directions otherwise).
    #[arg(long, value_delimiter = ',')]
    pub spacing: Option<Vec<f64>>,
    /// World position X,Y,Z of the first voxel (raw and .npy volumes, or to replace the file's).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub origin: Option<Vec<f64>>,
    /// Raw volumes: bytes to skip before the data.
    #[arg(long)]
    pub header_bytes: Option<u64>,
    /// DICOM directories with several series: the Series Instance UID or 1-based index.
    #[arg(long)]
    pub series: Option<String>,
    /// Print the seconds of each stage as one JSON object on stderr: read, filter, extract (wall,
    /// with its parts sample_cpu and polygonize_cpu summed over threads, merge and normals),
    /// postprocess, write, total.
    #[arg(long)]
    pub timings: bool,
}

/// `--inside`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum InsideArg {
    /// Samples above the level are inside (bone in CT).
    Above,
    /// Samples below the level are inside.
    Below,
}

/// `--endian`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum EndianArg {
    /// Little endian.
    Little,
    /// Big endian.
    Big,
}

/// `blobby info`.
#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// A mesh (.ply, .stl, .obj, .glb) or a volume (any format `mesh --volume` reads).
    pub file: PathBuf,
    /// DICOM directories with several series: the Series Instance UID or 1-based index.
    #[arg(long)]
    pub series: Option<String>,
    /// Machine-readable output.
    #[arg(long)]
    pub json: bool,
}

/// `--method`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum MethodArg {
    /// Marching Cubes 33 (topologically correct).
    Mc33,
    /// Classic Marching Cubes.
    Mc,
}

/// `--normals`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum NormalsArg {
    /// Analytic gradient of the field (grid differences for volumes).
    Gradient,
    /// Central differences on the sampled grid.
    Grid,
    /// Area-weighted face normals.
    Faces,
    /// No normals.
    None,
}

/// `--sampling`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SamplingArg {
    /// A dense array when the grid is small and the surface fills enough of it, else bricks.
    Auto,
    /// Brick by brick, only where the surface may be: memory follows the surface.
    Bricks,
    /// One dense array of the whole grid (4 bytes a node).
    Dense,
}

/// An error in what the user gave (exit status 2), as opposed to a failure of the work (1).
#[derive(Debug)]
struct BadInput;
impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("bad input")
    }
}
impl std::error::Error for BadInput {}

fn bad(e: impl Into<anyhow::Error>) -> anyhow::Error {
    e.into().context(BadInput)
}

/// Parses `args` and runs; returns the exit status.
pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    // A panic is a bug, but it still gets a message and the "work failed" status.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&cli)))
        .unwrap_or_else(|_| {
            Err(anyhow!(
                "internal error (a bug in blobby; please report it)"
            ))
        });
    match result {
        Ok(()) => 0,
        Err(e) => {
            let marker = BadInput.to_string();
            let input = e.downcast_ref::<BadInput>().is_some()
                || e.chain().any(|c| c.to_string() == marker);
            let mut msg = String::from("error");
            for c in e.chain().filter(|c| c.to_string() != marker) {
                msg.push_str(": ");
                msg.push_str(&c.to_string());
            }
            eprintln!("{msg}");
            if input { 2 } else { 1 }
        }
    }
}

/// Whether an extraction error is the user's (too fine a resolution, a bad grid) rather than
/// a failure of the work.
fn extract_error(e: ExtractError) -> anyhow::Error {
    let input = !matches!(e, ExtractError::Cancelled);
    let e = anyhow::Error::new(e);
    if input { bad(e) } else { e }
}

/// Runs a parsed command line.
pub fn run(cli: &Cli) -> Result<()> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = cli.threads {
        pool = pool.num_threads(n as usize);
    }
    let pool = pool.build().context("starting worker threads")?;
    pool.install(|| match &cli.command {
        Command::Mesh(a) => mesh_command(a, cli.quiet),
        Command::Info(a) => info_command(a),
    })
}

fn progress_bar(quiet: bool) -> Option<indicatif::ProgressBar> {
    if quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let pb = indicatif::ProgressBar::new(0);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} [{bar:40}] {pos}/{len} bricks")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb.set_message("meshing");
    Some(pb)
}

fn mesh_command(a: &MeshArgs, quiet: bool) -> Result<()> {
    let t0 = Instant::now();
    blobby::io::MeshFormat::from_path(&a.output).map_err(bad)?;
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
    let pb = progress_bar(quiet);
    let mut opts = ExtractOptions {
        method: match a.method {
            MethodArg::Mc33 => Method::Mc33,
            MethodArg::Mc => Method::Classic,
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
        ..Default::default()
    };
    if let Some(pb) = &pb {
        let pb = pb.clone();
        opts.progress = Some(Arc::new(move |done, total| {
            pb.set_length(total);
            pb.set_position(done);
        }));
    }
    let mut timings = serde_json::Map::new();
    let mut meshes: Vec<(String, Mesh)> = if let Some(vol) = &a.volume {
        if a.sampling != SamplingArg::Auto {
            return Err(bad(anyhow!(
                "--sampling applies to scenes only (a volume is already one dense array)"
            )));
        }
        mesh_volume(vol, a, &opts, &mut timings)?
    } else {
        let path = a
            .scene
            .as_deref()
            .ok_or_else(|| bad(anyhow!("no scene given")))?;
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
            || a.series.is_some();
        if volume_only {
            return Err(bad(anyhow!(
                "--iso, --inside, --close, --smooth, --step, --roi, --dims, --dtype, --endian, --header-bytes, --spacing, --origin and --series apply to --volume only"
            )));
        }
        let scene = blobby::scene::load(path).map_err(bad)?;
        let field = scene.build().map_err(bad)?;
        timings.insert("read".into(), t0.elapsed().as_secs_f64().into());
        let res = res.or(scene.resolution()).unwrap_or(Resolution::Cells(128));
        let t = Instant::now();
        let grid = Grid3::fit(&field.bounds(), res, 1).map_err(bad)?;
        let src = FieldSource::new(&*field, grid);
        let (mesh, stats) = extract(&src, &opts).map_err(extract_error)?;
        add_stage_times(&mut timings, &stats);
        if stats.boundary_crossings > 0 && !quiet {
            eprintln!(
                "warning: the surface reaches the edge of the sampled bounds; the mesh is open there (set larger [mesh] bounds)"
            );
        }
        timings.insert("extract".into(), t.elapsed().as_secs_f64().into());
        vec![("surface".to_owned(), mesh)]
    };
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    let t = Instant::now();
    for (_, mesh) in &mut meshes {
        postprocess(mesh, a)?;
    }
    if a.keep_largest || a.mesh_smooth.is_some() || a.decimate.is_some() {
        timings.insert("postprocess".into(), t.elapsed().as_secs_f64().into());
    }
    for (name, mesh) in &meshes {
        if mesh.triangles.is_empty() && !quiet {
            eprintln!("warning: {name}: the surface is empty (nothing is inside at this level)");
        }
    }
    let t = Instant::now();
    let written = write_outputs(&a.output, &meshes)?;
    timings.insert("write".into(), t.elapsed().as_secs_f64().into());
    timings.insert("total".into(), t0.elapsed().as_secs_f64().into());
    if let Some(peak) = peak_memory() {
        timings.insert("peak_memory_bytes".into(), peak.into());
    }
    if a.timings {
        eprintln!("{}", serde_json::Value::Object(timings));
    }
    if !quiet {
        for (i, (name, mesh)) in meshes.iter().enumerate() {
            let path = &written[i.min(written.len() - 1)];
            eprintln!(
                "{}: {name}: {} vertices, {} triangles",
                path.display(),
                mesh.positions.len(),
                mesh.triangles.len()
            );
        }
    }
    Ok(())
}

/// Adds the extraction's stage times to the `--timings` object (summed over levels): `sample`
/// and `polygonize` are CPU seconds summed over threads, `merge` and `normals` wall seconds.
fn add_stage_times(t: &mut serde_json::Map<String, serde_json::Value>, s: &ExtractStats) {
    for (k, v) in [
        ("sample_cpu", s.sample_seconds),
        ("polygonize_cpu", s.polygonize_seconds),
        ("merge", s.merge_seconds),
        ("normals", s.normals_seconds),
    ] {
        let old = t.get(k).and_then(|x| x.as_f64()).unwrap_or(0.0);
        t.insert(k.into(), (old + v).into());
    }
}

/// Largest component, Taubin smoothing, decimation, in that order.
fn postprocess(mesh: &mut Mesh, a: &MeshArgs) -> Result<()> {
    if a.keep_largest {
        *mesh = blobby::mesh::process::keep_largest_component(mesh);
    }
    if let Some(n) = a.mesh_smooth {
        blobby::mesh::process::taubin_smooth(mesh, n, 0.5, -0.53);
    }
    if let Some(target) = a.decimate {
        *mesh = blobby::mesh::decimate::decimate(mesh, target as usize);
    }
    Ok(())
}

/// Colours of the glTF meshes of successive iso levels (skin, bone, ...).
const COLORS: [[f32; 4]; 4] = [
    [0.93, 0.75, 0.65, 1.0],
    [0.95, 0.93, 0.85, 1.0],
    [0.55, 0.65, 0.85, 1.0],
    [0.75, 0.45, 0.45, 1.0],
];

/// Writes the meshes: one glTF file with a named mesh each, or one file per mesh. Nothing
/// is left behind if any write fails.
fn write_outputs(out: &Path, meshes: &[(String, Mesh)]) -> Result<Vec<PathBuf>> {
    let format = blobby::io::MeshFormat::from_path(out).map_err(bad)?;
    if meshes.len() == 1 {
        blobby::io::write_mesh(out, &meshes[0].1).context("writing the mesh")?;
        return Ok(vec![out.to_owned()]);
    }
    if format == blobby::io::MeshFormat::Glb {
        let parts: Vec<(&str, &Mesh, [f32; 4])> = meshes
            .iter()
            .enumerate()
            .map(|(i, (n, m))| (n.as_str(), m, COLORS[i % COLORS.len()]))
            .collect();
        blobby::io::write_atomic(out, |w| blobby::io::write_glb_multi(w, &parts))
            .context("writing the meshes")?;
        return Ok(vec![out.to_owned()]);
    }
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = out
        .extension()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    // Every file is written beside its target first, then all are renamed: a failure leaves
    // no new file and the old ones untouched.
    let pid = std::process::id();
    let mut staged: Vec<(PathBuf, PathBuf)> = Vec::new();
    let cleanup = |staged: &[(PathBuf, PathBuf)]| {
        for (tmp, _) in staged {
            let _ = std::fs::remove_file(tmp);
        }
    };
    for (name, mesh) in meshes {
        let target = out.with_file_name(format!("{stem}.{name}.{ext}"));
        let tmp = out.with_file_name(format!(".{stem}.{name}.part-{pid}.{ext}"));
        if let Err(e) = blobby::io::write_mesh(&tmp, mesh) {
            cleanup(&staged);
            return Err(anyhow::Error::new(e).context("writing the meshes"));
        }
        staged.push((tmp, target));
    }
    for (i, (tmp, target)) in staged.iter().enumerate() {
        if let Err(e) = std::fs::rename(tmp, target) {
            cleanup(&staged[i..]);
            return Err(anyhow::Error::new(e).context(format!("writing {}", target.display())));
        }
    }
    Ok(staged.into_iter().map(|(_, t)| t).collect())
}

fn volume_read_options(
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
            let mut raw = RawOptions::new(dims);
            if let Some(t) = &a.dtype {
                raw = raw.dtype_name(t).map_err(bad)?;
            }
            raw = raw.endian(match a.endian {
                Some(EndianArg::Big) => blobby::volume::Endian::Big,
                _ => blobby::volume::Endian::Little,
            });
            if let Some(sp) = &a.spacing {
                if sp.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                    return Err(bad(anyhow!(
                        "--spacing must be positive numbers, found {sp:?}"
                    )));
                }
                raw = raw.spacing([sp[0], sp[1], sp[2]]);
            }
            if let Some(or) = &a.origin {
                if or.iter().any(|v| !v.is_finite()) {
                    return Err(bad(anyhow!(
                        "--origin must be finite numbers, found {or:?}"
                    )));
                }
                raw = raw.origin([or[0], or[1], or[2]]);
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

fn mesh_volume(
    path: &Path,
    a: &MeshArgs,
    opts: &ExtractOptions,
    timings: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<Vec<(String, Mesh)>> {
    if a.resolution.is_some() || a.cell_size.is_some() {
        return Err(bad(anyhow!(
            "--resolution and --cell-size apply to scenes; a volume is meshed at its own sampling (see --step)"
        )));
    }
    if let Some(i) = a.iso.iter().find(|v| !v.is_finite()) {
        return Err(bad(anyhow!("--iso must be a finite number, found {i}")));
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
    if a.series.is_some() && !path.is_dir() {
        return Err(bad(anyhow!(
            "--series selects a series in a DICOM directory; {} is not a directory",
            path.display()
        )));
    }
    let mut levels = a.iso.clone();
    levels.sort_by(f64::total_cmp);
    if levels.windows(2).any(|w| w[0] == w[1]) {
        return Err(bad(anyhow!("the same --iso level is given twice")));
    }
    let t = Instant::now();
    let ro = volume_read_options(&a.series, Some(a))?;
    let file = match &ro.raw {
        // --dims: raw samples, whatever the extension says.
        Some(raw) => blobby::io::raw::read_raw(path, raw)
            .map(|volume| blobby::io::VolumeFile {
                volume,
                format: blobby::io::VolumeFormat::Raw,
                description: None,
            })
            .map_err(bad)?,
        None => blobby::io::read_volume(path, &ro).map_err(bad)?,
    };
    let mut vol = file.volume;
    if a.dims.is_none() {
        // --spacing and --origin give a frame to formats without one (.npy), or replace it.
        if let Some(sp) = &a.spacing {
            if sp.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(bad(anyhow!(
                    "--spacing must be positive numbers, found {sp:?}"
                )));
            }
            vol = vol.with_spacing([sp[0], sp[1], sp[2]]);
        }
        if let Some(o) = &a.origin {
            if o.iter().any(|v| !v.is_finite()) {
                return Err(bad(anyhow!("--origin must be finite numbers, found {o:?}")));
            }
            vol = vol.with_origin([o[0], o[1], o[2]]);
        }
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
    for &iso in &a.iso {
        let (mesh, stats) =
            extract_volume_stats(&vol, iso, &vo).map_err(|e| extract_error(e).context(ctx()))?;
        add_stage_times(timings, &stats);
        if stats.boundary_crossings > 0 && !a.close {
            eprintln!(
                "warning: iso {iso}: the surface is cut by the volume's boundary and left open there (--close closes it)"
            );
        }
        out.push((format!("iso-{iso}"), mesh));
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

fn info_command(a: &InfoArgs) -> Result<()> {
    let is_mesh = blobby::io::MeshFormat::from_path(&a.file).is_ok() && !a.file.is_dir();
    if !is_mesh {
        return volume_info(a);
    }
    let mesh = blobby::io::read_mesh(&a.file).map_err(bad)?;
    let report = blobby::mesh::validate(&mesh);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{report}");
    }
    Ok(())
}

fn volume_info(a: &InfoArgs) -> Result<()> {
    if a.file.is_dir() && a.series.is_none() {
        // A DICOM directory with several series: list them rather than pick one.
        let series = blobby::io::dicom::list_series(&a.file).map_err(bad)?;
        if series.len() > 1 {
            if a.json {
                let v: Vec<serde_json::Value> = series
                    .iter()
                    .enumerate()
                    .map(|(i, s)| {
                        serde_json::json!({"index": i + 1, "uid": s.uid, "description": s.description,
                            "modality": s.modality, "slices": s.slices, "rows": s.rows, "columns": s.columns})
                    })
                    .collect();
                println!(
                    "{}",
                    serde_json::to_string_pretty(&serde_json::json!({"series": v}))?
                );
            } else {
                println!(
                    "{}: {} DICOM series (choose one with --series N or UID):",
                    a.file.display(),
                    series.len()
                );
                for (i, s) in series.iter().enumerate() {
                    println!("  {}: {s}", i + 1);
                }
            }
            return Ok(());
        }
    }
    let ro = volume_read_options(&a.series, None)?;
    let file = blobby::io::read_volume(&a.file, &ro).map_err(bad)?;
    let vol = &file.volume;
    let h = blobby::stats::Histogram::of(vol, 256);
    let otsu = h.otsu();
    let otsu2 = blobby::stats::Histogram::of(vol, 128).multi_otsu(2);
    let pct: Vec<(f64, f64)> = [0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99]
        .iter()
        .map(|&q| (q, h.percentile(q)))
        .collect();
    let sp = vol.spacing();
    let size: Vec<f64> = (0..3)
        .map(|i| sp[i] * (vol.dims[i].max(1) - 1) as f64)
        .collect();
    if a.json {
        let v = serde_json::json!({
            "format": file.format.name(),
            "description": file.description,
            "dims": vol.dims,
            "scalar_type": vol.scalar_type_name(),
            "spacing": sp,
            "origin": vol.origin,
            "axes": vol.axes,
            "rescale": vol.rescale,
            "extent": size,
            "min": h.min,
            "max": h.max,
            "non_finite": h.non_finite,
            "percentiles": pct.iter().map(|(q, v)| serde_json::json!({"q": q, "value": v})).collect::<Vec<_>>(),
            "otsu": otsu,
            "otsu_two_levels": otsu2,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("{}: {}", a.file.display(), file.format.name());
    if let Some(d) = &file.description {
        println!("series: {d}");
    }
    println!(
        "dims: {} x {} x {} {} (rescale slope {}, intercept {})",
        vol.dims[0],
        vol.dims[1],
        vol.dims[2],
        vol.scalar_type_name(),
        vol.rescale[0],
        vol.rescale[1]
    );
    println!("spacing: {:?}, extent: {:?}", sp, size);
    println!("origin: {:?}", vol.origin);
    println!("axes: {:?}", vol.axes);
    println!(
        "values: {} .. {}{}",
        h.min,
        h.max,
        if h.non_finite > 0 {
            format!(" ({} non-finite)", h.non_finite)
        } else {
            String::new()
        }
    );
    let p: Vec<String> = pct
        .iter()
        .map(|(q, v)| format!("{}%: {v:.1}", q * 100.0))
        .collect();
    println!("percentiles: {}", p.join(", "));
    // A coarse text histogram.
    let bins = 16;
    let coarse = blobby::stats::Histogram::of(vol, bins);
    let peak = coarse.counts.iter().copied().max().unwrap_or(1).max(1);
    for (b, &c) in coarse.counts.iter().enumerate() {
        let bar = "#".repeat(((c as f64 / peak as f64).sqrt() * 40.0).round() as usize);
        println!("  {:>10.1} {:>12} {bar}", coarse.bin_center(b), c);
    }
    match otsu {
        Some(t) => println!("suggested iso level (Otsu): {t:.1}"),
        None => println!("suggested iso level: none (constant volume)"),
    }
    if let Some(t) = otsu2 {
        println!(
            "suggested iso levels, two surfaces (multi-Otsu): {:.1} and {:.1}",
            t[0], t[1]
        );
    }
    Ok(())
}
