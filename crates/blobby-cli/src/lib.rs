//! The `blobby` command line: raw arguments become validated settings in one step, then the
//! library does the work. Exit status: 0 success, 1 the work failed, 2 bad arguments or input.

use anyhow::{Context, Result, anyhow, bail};
use blobby::extract::{
    ExtractError, ExtractOptions, Method, NormalMode, VolumeOptions, extract, extract_volume,
};
use blobby::grid::{Grid3, Resolution};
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
    Mesh(MeshArgs),
    /// Report on a mesh (validation: watertight, manifold, genus, area, volume...) or a volume.
    Info(InfoArgs),
}

/// `blobby mesh`.
#[derive(clap::Args, Debug)]
pub struct MeshArgs {
    /// Scene file (TOML); see docs/scene-format.md.
    #[arg(required_unless_present = "volume", conflicts_with = "volume")]
    pub scene: Option<PathBuf>,
    /// A scalar volume to mesh instead of a scene (NRRD: .nrrd or .nhdr).
    #[arg(long, requires = "iso")]
    pub volume: Option<PathBuf>,
    /// Iso level for --volume; voxels above it are inside.
    #[arg(long, allow_hyphen_values = true)]
    pub iso: Option<f64>,
    /// Output mesh; the format follows the extension (.ply, .stl, .obj, .glb).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Cells along the longest axis of the bounds.
    #[arg(long, conflicts_with = "cell_size", value_parser = clap::value_parser!(u32).range(1..=65536))]
    pub resolution: Option<u32>,
    /// Cell size in world units.
    #[arg(long, allow_hyphen_values = true)]
    pub cell_size: Option<f32>,
    /// Polygonisation method.
    #[arg(long, value_enum, default_value_t = MethodArg::Mc33)]
    pub method: MethodArg,
    /// Vertex normals.
    #[arg(long, value_enum, default_value_t = NormalsArg::Gradient)]
    pub normals: NormalsArg,
    /// Close surfaces cut by the volume's boundary (volumes only).
    #[arg(long)]
    pub close: bool,
    /// Print the seconds of each stage as one JSON object on stderr.
    #[arg(long)]
    pub timings: bool,
}

/// `blobby info`.
#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// A mesh (.ply, .stl, .obj, .glb) or a volume (.nrrd, .nhdr).
    pub file: PathBuf,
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
    let format = blobby::io::MeshFormat::from_path(&a.output).map_err(bad)?;
    let _ = format;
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
    let mesh = if let Some(vol) = &a.volume {
        let iso = a.iso.ok_or_else(|| bad(anyhow!("--volume needs --iso")))?;
        if !iso.is_finite() {
            return Err(bad(anyhow!("--iso must be a finite number, found {iso}")));
        }
        mesh_volume(vol, iso, a, &opts, &mut timings)?
    } else {
        let path = a
            .scene
            .as_deref()
            .ok_or_else(|| bad(anyhow!("no scene given")))?;
        if a.close || a.iso.is_some() {
            return Err(bad(anyhow!("--close and --iso apply to --volume only")));
        }
        let scene = blobby::scene::load(path).map_err(bad)?;
        let field = scene.build().map_err(bad)?;
        timings.insert("read".into(), t0.elapsed().as_secs_f64().into());
        let res = res.or(scene.resolution()).unwrap_or(Resolution::Cells(128));
        let t = Instant::now();
        let grid = Grid3::fit(&field.bounds(), res, 1).map_err(bad)?;
        let src = FieldSource::new(&*field, grid);
        let (mesh, stats) = extract(&src, &opts).map_err(extract_error)?;
        if stats.boundary_crossings > 0 && !quiet {
            eprintln!(
                "warning: the surface reaches the edge of the sampled bounds; the mesh is open there (set larger [mesh] bounds)"
            );
        }
        timings.insert("extract".into(), t.elapsed().as_secs_f64().into());
        mesh
    };
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    if mesh.triangles.is_empty() && !quiet {
        eprintln!("warning: the surface is empty (nothing is inside at this level)");
    }
    let t = Instant::now();
    blobby::io::write_mesh(&a.output, &mesh).context("writing the mesh")?;
    timings.insert("write".into(), t.elapsed().as_secs_f64().into());
    timings.insert("total".into(), t0.elapsed().as_secs_f64().into());
    if a.timings {
        eprintln!("{}", serde_json::Value::Object(timings));
    }
    if !quiet {
        eprintln!(
            "{}: {} vertices, {} triangles",
            a.output.display(),
            mesh.positions.len(),
            mesh.triangles.len()
        );
    }
    Ok(())
}

fn mesh_volume(
    path: &Path,
    iso: f64,
    a: &MeshArgs,
    opts: &ExtractOptions,
    timings: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<Mesh> {
    if a.resolution.is_some() || a.cell_size.is_some() {
        return Err(bad(anyhow!(
            "--resolution and --cell-size apply to scenes; a volume is meshed at its own sampling"
        )));
    }
    let t = Instant::now();
    let vol = read_volume(path)?;
    timings.insert("read".into(), t.elapsed().as_secs_f64().into());
    let t = Instant::now();
    let vo = VolumeOptions {
        extract: opts.clone(),
        close: a.close,
        ..Default::default()
    };
    let mesh = extract_volume(&vol, iso, &vo).map_err(|e| {
        let input = !matches!(
            e,
            ExtractError::Cancelled | ExtractError::TooManyVertices(_)
        );
        let e = anyhow::Error::new(e).context(path.display().to_string());
        if input { bad(e) } else { e }
    })?;
    timings.insert("extract".into(), t.elapsed().as_secs_f64().into());
    Ok(mesh)
}

fn read_volume(path: &Path) -> Result<blobby::volume::Volume> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "nrrd" | "nhdr" => blobby::io::nrrd::read_nrrd(path).map_err(bad),
        _ => bail!(BadInput),
    }
    .map_err(|e| {
        if e.is::<BadInput>() && e.chain().count() == 1 {
            bad(anyhow!(
                "{}: unknown volume format (expected .nrrd or .nhdr)",
                path.display()
            ))
        } else {
            e
        }
    })
}

fn info_command(a: &InfoArgs) -> Result<()> {
    let ext = a
        .file
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    if ext == "nrrd" || ext == "nhdr" {
        let vol = read_volume(&a.file)?;
        let (lo, hi) = vol.value_range();
        let sp = vol.spacing();
        if a.json {
            let v = serde_json::json!({
                "dims": vol.dims, "scalar_type": vol.scalar_type_name(),
                "spacing": sp, "origin": vol.origin, "axes": vol.axes, "min": lo, "max": hi,
            });
            println!("{v}");
        } else {
            println!("volume: {:?} {}", vol.dims, vol.scalar_type_name());
            println!("spacing: {sp:?}, origin: {:?}", vol.origin);
            println!("values: {lo} .. {hi}");
        }
        return Ok(());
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
