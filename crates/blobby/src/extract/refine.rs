//! Vertices refined on the field: each vertex that lies on a grid edge moves to the field's
//! own root on that edge, found by Illinois steps (regula falsi that halves the weight of an
//! end kept twice) from the linear interpolation the extraction placed it at. The mesh's
//! connectivity is unchanged (every vertex stays on its edge), so it stays closed and
//! manifold; what changes is how near its vertices are to the true surface, which for a field
//! whose value is far from linear over a cell (a small metaball, a sharp kernel) is most of
//! the error.

use crate::grid::Grid3;
use crate::mesh::Mesh;
use crate::sample::BrickSource;
use glam::Vec3;
use rayon::prelude::*;

/// Moves the vertices of `mesh` that lie on edges of `src`'s grid to the field's root on
/// their edge, in `steps` Illinois steps; with `gradient_normals`, their normals become the
/// field's gradient there. Vertices not on a grid edge (those MC33 adds inside cells, those of
/// blobs meshed on a finer grid) stay. Returns the vertices moved.
pub(super) fn refine(
    src: &dyn BrickSource,
    steps: u32,
    gradient_normals: bool,
    mesh: &mut Mesh,
) -> u64 {
    let grid = *src.grid();
    if steps == 0 || src.value(grid.origin).is_none() {
        return 0;
    }
    let normals = gradient_normals && mesh.normals.len() == mesh.positions.len();
    // Per vertex moved: its index, new position and new normal.
    type Moved = (usize, [f32; 3], Option<[f32; 3]>);
    let moved: Vec<Option<Moved>> = mesh
        .positions
        .par_iter()
        .enumerate()
        .map(|(i, &p)| {
            let q = on_edge(&grid, Vec3::from(p), steps, src)?;
            let n = normals
                .then(|| src.gradient(q))
                .flatten()
                .and_then(|g| g.try_normalize())
                .map(|g| g.to_array());
            Some((i, q.to_array(), n))
        })
        .collect();
    let mut count = 0;
    for (i, p, n) in moved.into_iter().flatten() {
        mesh.positions[i] = p;
        if let Some(n) = n {
            mesh.normals[i] = n;
        }
        count += 1;
    }
    count
}

/// The root on the grid edge that `p` lies on, when it lies on one whose ends have opposite
/// signs.
fn on_edge(grid: &Grid3, p: Vec3, steps: u32, src: &dyn BrickSource) -> Option<Vec3> {
    let q = (p - grid.origin) / grid.spacing;
    // Two coordinates on node planes, the third between them.
    let off = |a: usize| (q[a] - q[a].round()).abs();
    let axis = (0..3).max_by(|&a, &b| off(a).total_cmp(&off(b)))?;
    if off(axis) < 1e-6 || (0..3).any(|a| a != axis && off(a) > 1e-3) {
        return None;
    }
    let mut lo = [q[0].round(), q[1].round(), q[2].round()];
    lo[axis] = q[axis].floor();
    if lo[axis] < 0.0 || lo[axis] + 1.0 > (grid.dims[axis] - 1) as f32 {
        return None;
    }
    let mut hi = lo;
    hi[axis] += 1.0;
    let a = grid.position(lo[0], lo[1], lo[2]);
    let b = grid.position(hi[0], hi[1], hi[2]);
    let value = |t: f32| src.value(a.lerp(b, t));
    let (mut ta, mut fa) = (0.0f32, value(0.0)?);
    let (mut tb, mut fb) = (1.0f32, value(1.0)?);
    if (fa < 0.0) == (fb < 0.0) || !fa.is_finite() || !fb.is_finite() {
        return None;
    }
    // From the extraction's own point, kept as the first estimate.
    let mut t = (q[axis] - lo[axis]).clamp(0.0, 1.0);
    let mut side = 0i8;
    for _ in 0..steps {
        let ft = value(t)?;
        if ft == 0.0 {
            break;
        }
        if (ft < 0.0) == (fa < 0.0) {
            (ta, fa) = (t, ft);
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            (tb, fb) = (t, ft);
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
        let d = fb - fa;
        t = if d != 0.0 {
            ta - fa * (tb - ta) / d
        } else {
            0.5 * (ta + tb)
        };
        t = t.clamp(ta.min(tb), ta.max(tb));
    }
    Some(a.lerp(b, t))
}
