//! A spatial index over the children of a union, so that a union of very many shapes costs
//! what the few near each region cost, for values, ranges and gradients alike.
//!
//! An octree over the children's bounds (widened by a quarter on each side, so that the
//! margin a grid adds around the bounds is inside it) keeps in every cell the children that
//! can be the minimum somewhere in the cell: a child whose range over the cell lies at or
//! above the smallest upper end of the children's ranges there is never below that child,
//! so dropping it changes no minimum (union is `min`, and `min` returns one of its operands
//! exactly: the values are the same to the bit). A cell is split while it keeps more than
//! [`LEAF`] children, up to [`MAX_DEPTH`] levels; the lists of a region are those of the
//! leaves it overlaps. Regions outside the root use every child.

use super::{Aabb, BoxedField};
use glam::Vec3;
use rayon::prelude::*;
use std::sync::OnceLock;

/// Unions with at least this many children get an index.
pub(crate) const MIN_CHILDREN: usize = 32;
/// A cell with at most this many children is not split.
const LEAF: usize = 16;
/// Levels below the root, at most.
const MAX_DEPTH: u32 = 7;

fn octant(b: &Aabb, o: usize) -> Aabb {
    let c = b.center();
    let pick = |bit: usize, a: usize| {
        if o >> bit & 1 == 0 {
            (b.min[a], c[a])
        } else {
            (c[a], b.max[a])
        }
    };
    let (x, y, z) = (pick(0, 0), pick(1, 1), pick(2, 2));
    Aabb::new(Vec3::new(x.0, y.0, z.0), Vec3::new(x.1, y.1, z.1))
}

/// `a >= b`, false when either is NaN (a NaN never lets a child go).
fn at_least(a: f32, b: f32) -> bool {
    a >= b
}

/// A box distance that is surely positive (NaN counts as touching).
fn apart(d: f32) -> bool {
    d > 0.0
}

/// The children and their bounds.
struct Kids<'a> {
    fields: &'a [BoxedField],
    bounds: &'a [Aabb],
}

/// The children of `list` that can be the minimum somewhere in `cell` (in order). `m`, the
/// smallest upper end of the ranges over the cell, comes from the children whose bounds
/// touch the cell (else from the nearest few); a child farther away is dropped unseen when
/// its [`Field::outside_lower_bound`](super::Field::outside_lower_bound) at that distance
/// is already at least `m`, else by its range.
fn survivors(kids: &Kids<'_>, list: &[u32], cell: &Aabb) -> Vec<u32> {
    let dist: Vec<f32> = list
        .iter()
        .map(|&i| cell.min_distance(&kids.bounds[i as usize]))
        .collect();
    let mut ranges: Vec<Option<super::Interval>> = vec![None; list.len()];
    let mut seed: Vec<usize> = (0..list.len()).filter(|&k| !apart(dist[k])).collect();
    if seed.is_empty() {
        let mut order: Vec<usize> = (0..list.len()).collect();
        let n = order.len().min(4);
        order.select_nth_unstable_by(n.saturating_sub(1), |&a, &b| dist[a].total_cmp(&dist[b]));
        seed = order[..n].to_vec();
    }
    let mut m = f32::INFINITY;
    for &k in &seed {
        let r = kids.fields[list[k] as usize].range(cell);
        m = m.min(r.hi);
        ranges[k] = Some(r);
    }
    for k in 0..list.len() {
        if ranges[k].is_none() {
            let f = &kids.fields[list[k] as usize];
            if !(m.is_finite() && at_least(f.outside_lower_bound(dist[k]), m)) {
                ranges[k] = Some(f.range(cell));
            }
        }
    }
    // The child that gives `m` stays, even if its range is one value.
    let arg = ranges
        .iter()
        .position(|r| r.is_some_and(|r| r.hi == m))
        .unwrap_or(0);
    list.iter()
        .zip(&ranges)
        .enumerate()
        // Unseen children are at least `m`; a NaN end keeps a child (the comparison fails).
        .filter(|&(k, (_, r))| k == arg || r.is_some_and(|r| !at_least(r.lo, m)))
        .map(|(_, (&i, _))| i)
        .collect()
}

/// A cell: the children that can be the minimum in it, and its eight octants, made when a
/// query first needs them (a grid's regions and points visit only the cells near the
/// surface).
struct Node {
    list: Vec<u32>,
    depth: u32,
    split: OnceLock<Box<[Node; 8]>>,
}

impl Node {
    fn new(list: Vec<u32>, depth: u32) -> Node {
        Node {
            list,
            depth,
            split: OnceLock::new(),
        }
    }

    fn is_leaf(&self) -> bool {
        self.list.len() <= LEAF || self.depth == MAX_DEPTH
    }

    fn octants(&self, kids: &Kids<'_>, cell: &Aabb) -> &[Node; 8] {
        // Made outside the lock: a rayon worker waiting in a `get_or_init` could take on
        // work that reaches the same cell and wait on itself. Two threads may make the same
        // octants; they are the same (deterministic), and one is kept.
        if let Some(s) = self.split.get() {
            return s;
        }
        let nodes: Vec<Node> = (0..8)
            .into_par_iter()
            .map(|o| {
                Node::new(
                    survivors(kids, &self.list, &octant(cell, o)),
                    self.depth + 1,
                )
            })
            .collect();
        let _ = self.split.set(Box::new(
            nodes.try_into().unwrap_or_else(|_| unreachable!()),
        ));
        self.split.get().expect("set above")
    }
}

/// The index: the root cell, and the children's bounds.
pub(crate) struct UnionIndex {
    root_cell: Aabb,
    bounds: Vec<Aabb>,
    root: OnceLock<Node>,
}

impl UnionIndex {
    /// The index of `children` (at least [`MIN_CHILDREN`]), or `None` when their bounds are
    /// not finite. Nothing is computed until the first query.
    pub(crate) fn new(children: &[BoxedField]) -> Option<UnionIndex> {
        let bounds: Vec<Aabb> = children.iter().map(|c| c.bounds()).collect();
        let all = bounds.iter().fold(Aabb::EMPTY, |b, c| b.union(c));
        if all.is_empty() || !all.is_finite() {
            return None;
        }
        let pad = all.size().max_element() * 0.25 + 1e-3;
        if !all.expand(pad).is_finite() {
            return None;
        }
        Some(UnionIndex {
            root_cell: all.expand(pad),
            bounds,
            root: OnceLock::new(),
        })
    }

    /// Calls `f` with the children that decide the union over `region`, in order, and
    /// returns `Some`; `None` (without calling `f`) when the region is not within the root
    /// cell: the caller then uses every child. Cells are refined down to about the size of
    /// the region (points: to the leaves).
    pub(crate) fn with_region<R>(
        &self,
        children: &[BoxedField],
        region: &Aabb,
        f: impl FnOnce(&[u32]) -> R,
    ) -> Option<R> {
        let rc = &self.root_cell;
        let inside = (0..3).all(|a| region.min[a] >= rc.min[a] && region.max[a] <= rc.max[a]);
        if !inside || region.is_empty() {
            return None;
        }
        let kids = Kids {
            fields: children,
            bounds: &self.bounds,
        };
        let root = match self.root.get() {
            Some(r) => r,
            None => {
                // Outside the lock, as in `Node::octants`.
                let all: Vec<u32> = (0..children.len() as u32).collect();
                let _ = self.root.set(Node::new(survivors(&kids, &all, rc), 0));
                self.root.get().expect("set above")
            }
        };
        // Down one path while the region lies in one octant (a point: to a leaf).
        let (mut node, mut cell) = (root, *rc);
        let size = region.size().max_element();
        loop {
            if node.is_leaf() || cell.size().min_element() <= 0.5 * size {
                return Some(f(&node.list));
            }
            let (mut hits, mut last) = (0, 0);
            for o in 0..8 {
                if octant(&cell, o).overlaps(region) {
                    hits += 1;
                    last = o;
                }
            }
            if hits != 1 {
                break;
            }
            node = &node.octants(&kids, &cell)[last];
            cell = octant(&cell, last);
        }
        let mut out = Vec::new();
        collect(&kids, node, &cell, region, size, &mut out);
        if out.is_empty() {
            return None; // no cell met the region (rounding): every child
        }
        out.sort_unstable();
        out.dedup();
        Some(f(&out))
    }
}

fn collect(
    kids: &Kids<'_>,
    node: &Node,
    cell: &Aabb,
    region: &Aabb,
    size: f32,
    out: &mut Vec<u32>,
) {
    if node.is_leaf() || cell.size().min_element() <= 0.5 * size {
        out.extend_from_slice(&node.list);
        return;
    }
    for (o, k) in node.octants(kids, cell).iter().enumerate() {
        let c = octant(cell, o);
        if c.overlaps(region) {
            collect(kids, k, &c, region, size, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::extract::{ExtractOptions, extract};
    use crate::field::{Aabb, BoxedField, Csg, CsgOp, Field, Transformed, meta};
    use crate::grid::{Grid3, Resolution};
    use crate::sample::FieldSource;
    use glam::{Quat, Vec3};
    use meta::{MetaElement, MetaGroup};

    /// A small deterministic generator (no dependency).
    fn rng(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 40) as f32 / (1u64 << 24) as f32
    }

    fn spheres(n: usize, seed: u64) -> Vec<BoxedField> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                let c = Vec3::new(rng(&mut s), rng(&mut s), rng(&mut s)) * 20.0 - 10.0;
                let r = 0.4 + rng(&mut s);
                let scale = Vec3::new(1.0, 1.0 + rng(&mut s), 1.0);
                let f: BoxedField = Box::new(Transformed::new(
                    Box::new(crate::field::Sdf::Sphere { radius: r }),
                    c,
                    Quat::from_rotation_z(rng(&mut s) * 3.0),
                    scale,
                ));
                f
            })
            .collect()
    }

    fn groups(n: usize, seed: u64) -> Vec<BoxedField> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                let c = Vec3::new(rng(&mut s), rng(&mut s), rng(&mut s)) * 20.0 - 10.0;
                let mut g = MetaGroup::new(meta::Kernel::Blender, 0.6);
                g.push(MetaElement::ball(c, 1.0 + rng(&mut s)));
                g.push(MetaElement::ball(c + Vec3::X * 0.8, 0.8));
                let g: BoxedField = Box::new(g.build());
                g
            })
            .collect()
    }

    /// Spheres, and a smooth union of three metaball groups (threshold 0.5, k = 1: far from
    /// its elements it is 0.5, 0.25, then 0.109 down the fold), whose outside bound must
    /// allow for every step of the fold.
    fn mixed(n: usize, seed: u64) -> Vec<BoxedField> {
        // Small spheres just outside the smooth union's bounds ([-2.5, 5.5] x [-2.5, 2.5]^2).
        let mut s = seed;
        let mut v: Vec<BoxedField> = (0..n - 1)
            .map(|_| {
                let c = Vec3::new(
                    rng(&mut s) * 8.0 - 2.5,
                    2.9 + rng(&mut s) * 0.3,
                    rng(&mut s) * 5.0 - 2.5,
                );
                let f: BoxedField = Box::new(Transformed::new(
                    Box::new(crate::field::Sdf::Sphere { radius: 0.3 }),
                    c,
                    Quat::IDENTITY,
                    Vec3::ONE,
                ));
                f
            })
            .collect();
        let blobs: Vec<BoxedField> = (0..3)
            .map(|i| {
                let mut g = MetaGroup::new(meta::Kernel::Blender, 0.5);
                g.push(MetaElement::ball(Vec3::new(i as f32 * 1.5, 0.0, 0.0), 1.5));
                let g: BoxedField = Box::new(g.build());
                g
            })
            .collect();
        v.push(Box::new(Csg::new(CsgOp::SmoothUnion(1.0), blobs)));
        v
    }

    /// `outside_lower_bound` is a lower bound of the value at points outside the bounds, for
    /// every kind of field (to within rounding), the smooth union's included.
    #[test]
    fn outside_bounds_hold() {
        let mut fields: Vec<(&str, BoxedField)> = Vec::new();
        let mut blobs = mixed(3, 1);
        let smooth = blobs.pop().unwrap();
        fields.push(("smooth union of groups", smooth));
        fields.push(("sphere", spheres(1, 3).pop().unwrap()));
        fields.push(("group", groups(1, 4).pop().unwrap()));
        fields.push(("union", Box::new(Csg::new(CsgOp::Union, spheres(40, 5)))));
        fields.push((
            "intersection",
            Box::new(Csg::new(CsgOp::Intersection, spheres(2, 6))),
        ));
        fields.push((
            "smooth intersection of groups",
            Box::new(Csg::new(
                CsgOp::SmoothIntersection(1.0),
                mixed(3, 1)
                    .into_iter()
                    .skip(2)
                    .chain(groups(2, 8))
                    .collect(),
            )),
        ));
        fields.push((
            "difference",
            Box::new(Csg::new(CsgOp::Difference, spheres(3, 7))),
        ));
        let mut s = 5;
        for (name, f) in &fields {
            let b = f.bounds();
            for _ in 0..3000 {
                let p = b.center()
                    + (Vec3::new(rng(&mut s), rng(&mut s), rng(&mut s)) - 0.5) * (b.size() + 12.0);
                let d = b.min_distance(&Aabb::new(p, p));
                if d > 0.0 {
                    let (v, lo) = (f.value(p), f.outside_lower_bound(d));
                    assert!(
                        v >= lo - 1e-5 * (1.0 + lo.abs()),
                        "{name}: value {v} < bound {lo} at {p}, {d} out"
                    );
                }
            }
        }
    }

    /// The indexed union gives the same values and gradients at any point, and the same mesh
    /// to the byte, as the fold over every child.
    #[test]
    fn the_index_changes_no_value_and_no_mesh() {
        for (name, make) in [
            ("mixed", mixed as fn(usize, u64) -> Vec<BoxedField>),
            ("spheres", spheres),
            ("groups", groups),
        ] {
            let fast = Csg::new(CsgOp::Union, make(400, 7));
            let slow = Csg::unindexed(CsgOp::Union, make(400, 7));
            assert!(fast.index.is_some(), "{name}");
            let mut s = 99;
            for i in 0..4000 {
                let p = if i % 2 == 0 {
                    Vec3::new(rng(&mut s), rng(&mut s), rng(&mut s)) * 26.0 - 13.0
                } else {
                    // Near the shell of small spheres of `mixed`.
                    Vec3::new(
                        rng(&mut s) * 9.0 - 3.0,
                        2.5 + rng(&mut s) * 1.2,
                        rng(&mut s) * 6.0 - 3.0,
                    )
                };
                assert_eq!(
                    fast.value(p).to_bits(),
                    slow.value(p).to_bits(),
                    "{name} {p}"
                );
                assert_eq!(fast.gradient(p), slow.gradient(p), "{name} {p}");
            }
            let grid = Grid3::fit(&fast.bounds(), Resolution::Cells(48), 1).unwrap();
            let opts = ExtractOptions::default();
            let (a, _) = extract(&FieldSource::new(&fast, grid), &opts).unwrap();
            let (b, _) = extract(&FieldSource::new(&slow, grid), &opts).unwrap();
            assert!(a.triangles.len() > 1000, "{name}");
            assert_eq!(a.positions, b.positions, "{name}");
            assert_eq!(a.normals, b.normals, "{name}");
            assert_eq!(a.triangles, b.triangles, "{name}");
        }
    }
}
