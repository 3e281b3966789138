//! The seam between drivers and rules.
//!
//! A *driver* decides which cells are visited and in what order (bricks of the sparse
//! sampler, an octree, a continuation front), fills their node values, numbers the vertices,
//! joins them across the seams between bricks, runs the threads and checks the memory. A
//! *rule* says what one cell emits: it reads the cell's corner values (and, when it declares
//! a [`Rule::REACH`], its upper neighbours'), asks the driver for vertices by kind and anchor
//! node, and emits triangles over them.
//!
//! Vertices are named by where they lie, so that two cells asking for the same vertex get one:
//! a vertex *kind* is anchored at a grid node (the lower corner of its edge, face diagonal or
//! cell), and the driver keys it as `node * Rule::KINDS + kind`. A kind that lies on a segment
//! between two nodes (an axis edge, a face or body diagonal) says so with [`Rule::segment`], so
//! that the driver can tell a crossing on the grid's boundary and interpolate grid normals; a
//! kind that lies anywhere in a cell (the dual methods' one vertex per cell) does not.
//!
//! Adding a method means writing its rule: [`Marching`] (Marching Cubes 33 and classic), the
//! tetrahedra of `tetra.rs` and the dual rules of `dual.rs` all run on the same brick driver
//! (`bricks.rs`), which owns every seam.

use super::cell::{self, CellPolygons, CellRule};
use crate::grid::{CORNERS, EDGE_AXIS, EDGES, Grid3};
use crate::sample::BrickSource;
use glam::Vec3;

/// One cell, as a driver hands it to a rule.
pub(crate) struct Cell<'a> {
    /// Corner values relative to the level, corner `c` at offset [`CORNERS`]`[c]`: negative
    /// inside, zero outside.
    pub v: [f32; 8],
    /// Bit `c` set when corner `c` is inside.
    pub config: u8,
    /// The grid index of the cell's lower node.
    pub at: [usize; 3],
    /// The grid.
    pub grid: &'a Grid3,
    /// The source, for gradients.
    pub src: &'a dyn BrickSource,
    /// The filled nodes around the cell: `nodes[base + x + n (y + n z)]` is the node at offset
    /// `(x, y, z)` from the cell's lower node, for offsets up to `1 + REACH`.
    pub(crate) nodes: &'a [f32],
    pub(crate) base: usize,
    pub(crate) n: usize,
}

impl Cell<'_> {
    /// The value of the node at offset `o` from the cell's lower node (each coordinate at
    /// most `1 + REACH`; nodes past the grid's end hold those of its last node plane).
    #[inline]
    pub fn node(&self, o: [usize; 3]) -> f32 {
        self.nodes[self.base + o[0] + self.n * (o[1] + self.n * o[2])]
    }

    /// Whether the cell at offset `o` (each coordinate 0 or 1) from this one is in the grid.
    #[inline]
    pub fn has_cell(&self, o: [usize; 3]) -> bool {
        let cells = self.grid.cells();
        (0..3).all(|a| self.at[a] + o[a] < cells[a] as usize)
    }

    /// The values of the cell at offset `o` (each coordinate 0 or 1) from this one (needs
    /// [`Rule::REACH`] 1 for a non-zero offset).
    #[inline]
    pub fn corners_at(&self, o: [usize; 3]) -> [f32; 8] {
        std::array::from_fn(|c| {
            let k = CORNERS[c];
            self.node([
                o[0] + k[0] as usize,
                o[1] + k[1] as usize,
                o[2] + k[2] as usize,
            ])
        })
    }
}

/// Where a rule's cell output goes: the driver's numbering.
pub(crate) trait Emit {
    /// The vertex of kind `kind` anchored at the node at offset `anchor` from the cell's
    /// lower node: made once, by the first cell that asks, with `make`'s position (relative to
    /// the cell's lower node, in cells) and its parameter along the kind's segment.
    fn vertex(
        &mut self,
        kind: usize,
        anchor: [usize; 3],
        make: impl FnOnce() -> (f32, Vec3),
    ) -> u32;
    /// A vertex that belongs to this cell alone, at `p` relative to the cell's lower node.
    fn added(&mut self, p: Vec3) -> u32;
    /// The world position of vertex `id`, made for this brick's cells so far.
    fn position(&self, id: u32) -> Vec3;
    /// A triangle, counter-clockwise seen from outside.
    fn tri(&mut self, t: [u32; 3]);
    /// Counts a crossed grid edge that lies on the grid's outer faces (a rule whose vertex
    /// kinds are not on segments says so itself; the driver counts the others).
    fn boundary_crossing(&mut self);
}

/// What a cell emits.
pub(crate) trait Rule: Sync {
    /// Vertex kinds per grid node.
    const KINDS: usize;
    /// Node layers the rule reads past a cell's upper faces (0: its 8 corners alone).
    const REACH: usize;
    /// Per-thread working memory.
    type Scratch: Send;

    /// A new scratch.
    fn scratch(&self) -> Self::Scratch;

    /// Emits cell `c` (a cell whose corners are not all on one side).
    fn cell(&self, c: &Cell<'_>, s: &mut Self::Scratch, out: &mut impl Emit);

    /// The nodes, as offsets from the anchor, between which vertices of `kind` lie (`None`:
    /// anywhere in a cell).
    fn segment(kind: usize) -> Option<[[u8; 3]; 2]>;

    /// Called by the brick driver before the cells of a brick that has crossed cells: a rule
    /// that works out per brick what its cells share (dual contouring's crossings, refined
    /// in bulk) does it here. Other drivers do not call it, so a rule must not depend on it.
    fn brick(&self, b: &BrickNodes<'_>, s: &mut Self::Scratch) {
        let _ = (b, s);
    }
}

/// A brick's filled nodes, as the brick driver hands them to [`Rule::brick`].
pub(crate) struct BrickNodes<'a> {
    /// The source.
    pub src: &'a dyn BrickSource,
    /// The grid.
    pub grid: &'a Grid3,
    /// The grid index of the first node.
    pub origin: [usize; 3],
    /// `n³` node values, x fastest (nodes past the grid's end hold those of its last plane).
    pub nodes: &'a [f32],
    /// Nodes per axis.
    pub n: usize,
}

/// The segment of axis edge `axis` from its anchor.
pub(crate) fn axis_segment(axis: usize) -> [[u8; 3]; 2] {
    let mut b = [0u8; 3];
    b[axis] = 1;
    [[0; 3], b]
}

/// Marching Cubes 33 and classic Marching Cubes (`cell.rs`) as a rule: vertices on the three
/// axis edges of each node, and the vertices MC33 adds inside some cells.
pub(crate) struct Marching(pub(crate) CellRule);

/// [`Marching`]'s working memory.
pub(crate) struct MarchingScratch {
    cell: CellPolygons,
    tris: Vec<[u8; 3]>,
    extra: Vec<Vec3>,
}

impl Rule for Marching {
    const KINDS: usize = 3;
    const REACH: usize = 0;
    type Scratch = MarchingScratch;

    fn scratch(&self) -> MarchingScratch {
        MarchingScratch {
            cell: CellPolygons::default(),
            tris: Vec::new(),
            extra: Vec::new(),
        }
    }

    #[inline]
    fn segment(kind: usize) -> Option<[[u8; 3]; 2]> {
        Some(axis_segment(kind))
    }

    #[inline]
    fn cell(&self, c: &Cell<'_>, s: &mut MarchingScratch, out: &mut impl Emit) {
        let v = c.v;
        // The triangulation: cached when the faces alone decide it, else derived.
        s.tris.clear();
        s.extra.clear();
        let (key, _) = s.cell.key(c.config, || v, self.0);
        let f = s.cell.flat_at(key);
        if f.len != 0 {
            s.tris.extend_from_slice(&f.tris[..f.len as usize]);
        } else if let Some(k) = s.cell.cached_at(key) {
            s.tris.extend_from_slice(&k.tris);
            s.extra
                .extend(k.extra.iter().map(|&mask| cell::centre(&v, mask)));
        } else {
            s.cell.build(&v, self.0);
            s.tris.extend_from_slice(&s.cell.tris);
            s.extra.extend_from_slice(&s.cell.extra);
        }
        if s.tris.is_empty() {
            return;
        }
        let mut extra_base = 0;
        for (i, &p) in s.extra.iter().enumerate() {
            let id = out.added(p);
            if i == 0 {
                extra_base = id;
            }
        }
        let mut used = 0u16;
        for t in &s.tris {
            for &r in t {
                if r < 12 {
                    used |= 1 << r;
                }
            }
        }
        let vd: [f64; 8] = v.map(|x| x as f64);
        let mut local = [0u32; 12];
        while used != 0 {
            let e = used.trailing_zeros() as usize;
            used &= used - 1;
            let o = CORNERS[EDGES[e][0]];
            let anchor = [o[0] as usize, o[1] as usize, o[2] as usize];
            local[e] = out.vertex(EDGE_AXIS[e], anchor, || cell::crossing(&vd, e));
        }
        for t in &s.tris {
            out.tri(t.map(|r| {
                if r < 12 {
                    local[r as usize]
                } else {
                    extra_base + (r as u32 - 12)
                }
            }));
        }
    }
}
