//! The `blobby` command line: raw arguments become validated settings in one step, then the
//! library does the work. Exit status: 0 success, 1 the work failed, 2 bad arguments or input.

/// Writes a line to standard error. A standard error that cannot be written
/// (`2>/dev/full`, a closed pipe) loses the line, never the work.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

mod compare;
mod flat;
mod info;
mod mesh;
mod output;
mod render;
mod signals;

use anyhow::{Context, Result, anyhow};
use blobby::extract::ExtractError;
use clap::{Parser, Subcommand, ValueEnum};
use std::ffi::OsString;
use std::path::PathBuf;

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
    /// The memory budget, checked before every large allocation (voxels, decompressed data,
    /// meshes, scene files): bytes or K, M, G, T (binary: 4G is 4 GiB). Default: 3/4 of the
    /// memory available to this process.
    #[arg(long, global = true, value_parser = parse_max_memory)]
    pub max_memory: Option<u64>,
    /// Let a header name data files outside its own folder (an absolute path, `..`, a link
    /// that leads out): a detached NRRD's `data file`. Without it such a name is refused.
    #[arg(long, global = true)]
    pub allow_outside_data: bool,
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Mesh a scene file (TOML; `-` reads it from standard input) or a scalar volume
    /// (`--volume FILE.nrrd --iso V`).
    Mesh(Box<MeshArgs>),
    /// Report on a mesh (validation: watertight, manifold, genus, area, volume...) or a volume.
    Info(InfoArgs),
    /// Mesh one scene or volume with every method and compare them: time, vertices,
    /// triangles, triangle quality, distance to a fine MC33 reference, validation.
    Compare(CompareArgs),
    /// Render a scene to a PNG image by casting rays against its field (no mesh), a mesh
    /// (.ply, .stl, .obj, .glb) by rasterizing it, or a scan (--volume) by volume rendering:
    /// shaded, with shadows and antialiasing.
    Render(RenderArgs),
    /// Contour a 2D scene (circles, capsules, boxes) by marching squares: an SVG of filled
    /// regions and lines, or a PNG of the field shaded with its contour drawn.
    Contour(ContourArgs),
    /// Circles bouncing in a box, their field shaded per pixel and its contour drawn: an
    /// animated PNG or numbered PNG frames, and the frame rate.
    Animate(AnimateArgs),
}

/// `blobby contour`.
#[derive(clap::Args, Debug)]
pub struct ContourArgs {
    /// A 2D scene file (TOML; see docs/scene-format.md, "2D scenes").
    pub scene: PathBuf,
    /// The picture to write: .svg or .png.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Cells along the view's longer side (pixels of a PNG; default: the scene's, else 512).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=16384))]
    pub resolution: Option<u32>,
}

/// `blobby animate`.
#[derive(clap::Args, Debug)]
pub struct AnimateArgs {
    /// The animation to write: OUT.apng (one animated PNG) or OUT.png (numbered frames
    /// OUT_0000.png, ...); none times the frames only.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Circles (1 to 100000).
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub circles: u32,
    /// Picture size in pixels, WIDTHxHEIGHT.
    #[arg(long, default_value = "700x500", value_parser = parse_size2)]
    pub size: (u32, u32),
    /// Frames (1 to 100000).
    #[arg(long, default_value_t = 120, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub frames: u32,
    /// Frames a second: the simulation's step and the animated PNG's rate (1 to 1000).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub fps: u32,
    /// The seed of the circles' places and speeds.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// `blobby render`.
#[derive(clap::Args, Debug)]
pub struct RenderArgs {
    /// A scene file (TOML), ray-cast; or a mesh (.ply, .stl, .obj, .glb), rasterized.
    #[arg(required_unless_present = "volume", conflicts_with = "volume")]
    pub scene: Option<PathBuf>,
    /// A scan (NRRD, NIfTI, DICOM folder, VTK, NumPy...) by direct volume rendering, or its
    /// isosurface ray-cast with --iso; placed in the scan's world frame.
    #[arg(long)]
    pub volume: Option<PathBuf>,
    /// Ray-cast the scan's isosurface at this value (inside above it, as meshing takes it).
    #[arg(
        long,
        requires = "volume",
        allow_hyphen_values = true,
        conflicts_with = "mip"
    )]
    pub iso: Option<f32>,
    /// The transfer function of a volume rendering: ct-bone, ct-skin, mri, or a file of
    /// 'value r g b opacity' lines (default: ct-bone for a CT in Hounsfield units, else mri).
    #[arg(long, requires = "volume")]
    pub transfer: Option<String>,
    /// A maximum intensity projection of the scan instead.
    #[arg(long, requires = "volume", conflicts_with = "transfer")]
    pub mip: bool,
    /// The image to write: .png, or .apng for an animated PNG (with --frames).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Image size in pixels, WIDTHxHEIGHT.
    #[arg(long, default_value = "800x600", value_parser = parse_size2)]
    pub size: (u32, u32),
    /// Samples per pixel along each axis (N x N in all; 1 to 16).
    #[arg(long, default_value_t = 2)]
    pub samples: u32,
    /// The camera's position, X,Y,Z (default: the scene's [camera], else framing the scene
    /// from the front, right and above).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true, requires = "target")]
    pub eye: Option<[f32; 3]>,
    /// The point the camera looks at, X,Y,Z.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true, requires = "eye")]
    pub target: Option<[f32; 3]>,
    /// The camera's up direction, X,Y,Z (default: the scene's, else 0,0,1).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub up: Option<[f32; 3]>,
    /// The vertical field of view in degrees (default: the scene's, else 35).
    #[arg(long)]
    pub fov: Option<f32>,
    /// No shadows.
    #[arg(long)]
    pub no_shadows: bool,
    /// Ambient occlusion by this many rays a sample (0 to 256; ray-cast scenes and
    /// isosurfaces; 16 is a good start).
    #[arg(long, default_value_t = 0)]
    pub ao: u32,
    /// Draw the mesh's triangle edges over it (meshes only).
    #[arg(long)]
    pub wireframe: bool,
    /// A turntable of this many frames, the camera turned about the vertical through its
    /// target: OUT.png becomes OUT_0000.png, OUT_0001.png, ..., or OUT.apng one animated
    /// PNG (1 to 10000).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=10000))]
    pub frames: u32,
    /// Frames a second of an animated PNG (1 to 1000).
    #[arg(long, default_value_t = 25, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub fps: u32,
    /// Also write the depth as a 16-bit grey PNG (white nearest, black for no surface).
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Also write the normals as an RGB PNG (x, y, z from -1..1 to 0..255).
    #[arg(long)]
    pub normals: Option<PathBuf>,
}

fn parse_size2(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("'{s}' is not WIDTHxHEIGHT (800x600, say)"))?;
    let side = |t: &str| {
        t.trim().parse::<u32>().map_err(|_| {
            format!("'{s}' is not WIDTHxHEIGHT: '{t}' is not a whole number of pixels")
        })
    };
    Ok((side(w)?, side(h)?))
}

fn parse_vec3(s: &str) -> Result<[f32; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("'{s}' is not X,Y,Z (three numbers and two commas)"));
    }
    let mut v = [0.0f32; 3];
    for (o, t) in v.iter_mut().zip(&parts) {
        *o = t
            .trim()
            .parse::<f32>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("'{s}' is not X,Y,Z: '{t}' is not a finite number"))?;
    }
    Ok(v)
}

/// `blobby compare`.
#[derive(clap::Args, Debug)]
pub struct CompareArgs {
    /// Scene file (TOML).
    #[arg(required_unless_present = "volume", conflicts_with = "volume")]
    pub scene: Option<PathBuf>,
    /// A scalar volume instead of a scene (any format `mesh --volume` reads without layout
    /// flags).
    #[arg(long, requires = "iso")]
    pub volume: Option<PathBuf>,
    /// The iso level for --volume (inside above it).
    #[arg(long, allow_hyphen_values = true)]
    pub iso: Option<f64>,
    /// Close surfaces cut by the volume's boundary.
    #[arg(long)]
    pub close: bool,
    /// Cells along the longest axis of a scene's bounds (default: the scene's, else 64).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub resolution: Option<u32>,
    /// Cells of the MC33 reference a scene's meshes are measured against (default: 4 times
    /// --resolution, at most 768).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub reference_resolution: Option<u32>,
    /// The methods to compare, comma-separated (default: all).
    #[arg(long, value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    /// Extractions per method; the median time is reported.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub repeat: u32,
    /// Machine-readable output.
    #[arg(long)]
    pub json: bool,
}

/// `blobby mesh`.
#[derive(clap::Args, Debug)]
pub struct MeshArgs {
    /// Scene file (TOML); see docs/scene-format.md. `-` reads the scene from standard input.
    #[arg(required_unless_present = "volume", conflicts_with = "volume")]
    pub scene: Option<PathBuf>,
    /// A scalar volume to mesh instead of a scene: .nrrd/.nhdr, .nii/.nii.gz/.hdr, .npy, .raw
    /// (with --dims and --dtype), .vtk, .vti, or a directory of DICOM slices.
    #[arg(long, requires = "iso")]
    pub volume: Option<PathBuf>,
    /// Iso levels for --volume, one surface each in one pass (skin and bone): numbers, `auto`
    /// (the Otsu level of the volume's histogram), or NAME=LEVEL to name the surface
    /// (`--iso skin=-500,bone=300`); comma-separated or repeated.
    #[arg(long, allow_hyphen_values = true, action = clap::ArgAction::Append, value_delimiter = ',')]
    pub iso: Vec<String>,
    /// Which side of the iso level is inside (volumes; default: above).
    #[arg(long, value_enum)]
    pub inside: Option<InsideArg>,
    /// Output mesh; the format follows the extension (.ply, .stl, .obj, .glb) or --format; `-`
    /// writes to standard output (with --format). With several iso levels, .glb holds one
    /// named mesh per level; other formats get one file per level, STEM.NAME.EXT, where NAME is
    /// the level's name or iso_LEVEL with `m` for a minus sign (head.iso_m500.ply).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The output's format, where the extension does not say it (standard output).
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// The output's up axis. blobby's world is z-up (as Blender's scenes and scans are); glTF
    /// is y-up by its specification, so .glb output is rotated to y-up by default, (x, y, z)
    /// -> (x, z, -y), and read back the same way. Other formats keep z-up unless --up y.
    #[arg(long, value_enum)]
    pub up: Option<UpArg>,
    /// The output's length unit: scans are in millimetres, scenes in metres (as Blender's);
    /// `--units m` turns a scan into the metres that glTF means.
    #[arg(long, value_enum, conflicts_with = "scale")]
    pub units: Option<UnitsArg>,
    /// Multiply every output coordinate by this factor.
    #[arg(long, allow_hyphen_values = true)]
    pub scale: Option<f64>,
    /// Volumes: the anatomical frame of the output, LPS (DICOM's) or RAS (NIfTI's); a file's
    /// own frame is converted. Without it the mesh is in the file's frame (`blobby info` says
    /// which).
    #[arg(long, value_enum)]
    pub frame: Option<FrameArg>,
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
    /// Do not look for blobs that fall between the grid's nodes (scenes; every method but
    /// surface nets and dual contouring looks for them from the elements and meshes them on
    /// a finer grid).
    #[arg(long)]
    pub no_blobs: bool,
    /// Move each vertex to the field's own root on its grid edge in this many steps of a
    /// bracketed root finder, instead of interpolating the node values linearly (scenes;
    /// Marching Cubes and continuation). 0 to 16; 3 is plenty.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=16))]
    pub refine: u32,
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
    /// Keep only the largest body of the mesh: the shell enclosing the most volume, with the
    /// cavities inside it (a skull keeps its inner wall).
    #[arg(long)]
    pub keep_largest: bool,
    /// Drop pieces of the mesh smaller than SIZE: N triangles, or area=A or volume=V in world
    /// units (`--min-component 100`, `--min-component area=25`).
    #[arg(long)]
    pub min_component: Option<String>,
    /// Taubin smoothing of the mesh (volume preserving), this many iterations.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=10000))]
    pub mesh_smooth: Option<u32>,
    /// Decimate to about this many triangles, keeping the mesh closed and manifold.
    #[arg(long, value_parser = clap::value_parser!(u64).range(4..))]
    pub decimate: Option<u64>,
    /// Raw volumes: dimensions X,Y,Z, X varying fastest in the file (Fortran order: NumPy's
    /// shape (X, Y, Z) saved with order='F'). Vertex coordinate i runs along dimension i.
    /// Giving them reads the file as raw samples, whatever its extension.
    #[arg(long, value_delimiter = ',')]
    pub dims: Option<Vec<usize>>,
    /// Raw volumes: scalar type (u8 i8 u16 i16 u32 i32 f32 f64).
    #[arg(long)]
    pub dtype: Option<String>,
    /// Raw volumes: byte order (default little).
    #[arg(long, value_enum)]
    pub endian: Option<EndianArg>,
    /// Voxel spacing along each array axis, in the order of --dims or of a .npy's shape
    /// (as `spacing` of skimage.measure.marching_cubes): the layout of a raw volume, or a frame
    /// for a .npy (replaces the file's own spacing and directions otherwise).
    #[arg(long, value_delimiter = ',')]
    pub spacing: Option<Vec<f64>>,
    /// World position X,Y,Z of the first voxel (raw and .npy volumes, or to replace the file's).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub origin: Option<Vec<f64>>,
    /// Raw volumes: bytes to skip before the data.
    #[arg(long)]
    pub header_bytes: Option<u64>,
    /// DICOM folders with several series: the series' Series Number or Series Instance UID
    /// (as `blobby info` lists them).
    #[arg(long)]
    pub series: Option<String>,
    /// Print the seconds of each stage as one JSON object on stderr: read, filter, extract (wall,
    /// with its parts: sample_cpu and polygonize_cpu brick by brick, count_cpu and write_cpu in
    /// row passes, summed over threads; merge and normals), postprocess, write, total.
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

/// `--format`.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum FormatArg {
    /// Binary PLY.
    Ply,
    /// Binary STL.
    Stl,
    /// Wavefront OBJ.
    Obj,
    /// Binary glTF.
    Glb,
}

impl FormatArg {
    fn format(self) -> blobby::io::MeshFormat {
        use blobby::io::MeshFormat;
        match self {
            FormatArg::Ply => MeshFormat::Ply,
            FormatArg::Stl => MeshFormat::Stl,
            FormatArg::Obj => MeshFormat::Obj,
            FormatArg::Glb => MeshFormat::Glb,
        }
    }
}

/// `--up`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum UpArg {
    /// +Y up (glTF's convention).
    Y,
    /// +Z up (blobby's, Blender's and the scans' convention).
    Z,
}

/// `--units`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum UnitsArg {
    /// Millimetres.
    Mm,
    /// Metres.
    M,
}

/// `--frame`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FrameArg {
    /// +x left, +y posterior, +z superior (DICOM).
    Lps,
    /// +x right, +y anterior, +z superior (NIfTI).
    Ras,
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
    /// DICOM folders with several series: the series' Series Number or Series Instance UID
    /// (as `blobby info` lists them).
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
    /// Marching tetrahedra, six per cube (closed, manifold).
    Mt6,
    /// Marching tetrahedra, five per cube (closed, manifold, fewer triangles).
    Mt5,
    /// Regularised marching tetrahedra: mt5 with each grid node's nearby vertices merged
    /// (closed, manifold, far fewer triangles).
    Rmt,
    /// Surface nets: one vertex per cell surface component, quads around crossed edges.
    SurfaceNets,
    /// Dual contouring: surface nets' vertices on the crossings' tangent planes (sharp edges).
    Dc,
    /// Continuation: MC33's cells, grown over the surface from the elements (evaluates the
    /// field near the surface only).
    Continuation,
    /// Adaptive octree: fine cells where the surface curves, up to 8 grid cells where it is
    /// flat, no cracks (closed, manifold; fewer triangles).
    Octree,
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

/// Whether an error comes from writing to a closed pipe (`blobby info ... | head -1`): the
/// reader has all it wanted, which is no failure.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// The message for an error: its causes joined by `: `, without the exit-status marker and
/// without a cause whose text the message already holds (a reason is said once).
fn error_message(e: &anyhow::Error) -> String {
    let marker = BadInput.to_string();
    let mut msg = String::from("error");
    for c in e.chain() {
        // Text from input files may hold control characters (a terminal's escapes): shown
        // escaped, and a cause of unbounded length is cut.
        let text = blobby::limits::escape_cut(&c.to_string(), 2000);
        if text == marker || text.is_empty() || msg.contains(&text) {
            continue;
        }
        msg.push_str(": ");
        msg.push_str(&text);
    }
    msg
}

/// Parses `args` and runs; returns the exit status. Installs the signal handlers that
/// remove temporary files on SIGINT and SIGTERM (the binary's entry point).
pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    signals::install();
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
        Err(e) if is_broken_pipe(&e) => 0,
        Err(e) => {
            let marker = BadInput.to_string();
            let input = e.downcast_ref::<BadInput>().is_some()
                || e.chain().any(|c| c.to_string() == marker);
            say!("{}", error_message(&e));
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

fn parse_max_memory(s: &str) -> Result<u64, String> {
    blobby::limits::parse_size(s)
}

/// Runs a parsed command line.
pub fn run(cli: &Cli) -> Result<()> {
    blobby::limits::set_memory_budget(cli.max_memory);
    blobby::limits::set_allow_outside_data(cli.allow_outside_data);
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = cli.threads {
        pool = pool.num_threads(n as usize);
    }
    let pool = pool.build().context("starting worker threads")?;
    pool.install(|| match &cli.command {
        Command::Mesh(a) => mesh::mesh_command(a, cli.quiet),
        Command::Info(a) => info::info_command(a),
        Command::Compare(a) => compare::compare_command(a),
        Command::Render(a) => render::render_command(a, cli.quiet),
        Command::Contour(a) => flat::contour_command(a, cli.quiet),
        Command::Animate(a) => flat::animate_command(a, cli.quiet),
    })
}
