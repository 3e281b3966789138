//! Helpers shared by the mesh readers and writers.

use std::io::{Read, Write};

use super::mesh_format::{MeshFormat, MeshIoError};
use crate::mesh::Mesh;

/// Writes are gathered into chunks of this size before reaching the underlying writer.
const CHUNK: usize = 1 << 16;

/// Items (vertices, triangles) whose records [`Chunked::records`] makes in one task.
#[cfg(not(test))]
const RECORD_BLOCK: usize = 1 << 11;
/// Small in tests, so that small meshes make many blocks and batches.
#[cfg(test)]
const RECORD_BLOCK: usize = 7;

/// A small write-combining buffer: callers append to `buf` and call [`Chunked::maybe_flush`].
pub(crate) struct Chunked<W: Write> {
    w: W,
    pub(crate) buf: Vec<u8>,
}

impl<W: Write> Chunked<W> {
    pub(crate) fn new(w: W) -> Self {
        Self {
            w,
            buf: Vec::with_capacity(CHUNK + 256),
        }
    }

    /// Passes the buffer on once it is large enough.
    pub(crate) fn maybe_flush(&mut self) -> Result<(), MeshIoError> {
        if self.buf.len() >= CHUNK {
            self.w.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    /// Writes the records of items `0..n` (text lines or binary records of vertices or
    /// triangles) in order, each item's bytes made by `record`.
    /// The bytes of blocks of [`RECORD_BLOCK`] items are made in parallel on the current rayon
    /// pool, a few blocks per thread at a time, into buffers kept from one batch of blocks to
    /// the next (small, so that they stay in cache and are not faulted in again); the bytes do
    /// not depend on the number of threads.
    pub(crate) fn records(
        &mut self,
        n: usize,
        record: impl Fn(&mut Vec<u8>, usize) + Sync,
    ) -> Result<(), MeshIoError> {
        use rayon::prelude::*;
        let blocks = n
            .div_ceil(RECORD_BLOCK)
            .min(4 * rayon::current_num_threads());
        let mut texts = vec![Vec::new(); blocks];
        for start in (0..n).step_by(blocks.max(1) * RECORD_BLOCK) {
            texts.par_iter_mut().enumerate().for_each(|(b, text)| {
                text.clear();
                let first = (start + b * RECORD_BLOCK).min(n);
                for i in first..(first + RECORD_BLOCK).min(n) {
                    record(text, i);
                }
            });
            self.w.write_all(&self.buf)?;
            self.buf.clear();
            for text in &texts {
                self.w.write_all(text)?;
            }
        }
        Ok(())
    }

    /// Writes out everything and flushes the underlying writer.
    pub(crate) fn finish(mut self) -> Result<(), MeshIoError> {
        self.w.write_all(&self.buf)?;
        self.buf.clear();
        self.w.flush()?;
        Ok(())
    }
}

/// Appends `x` in the shortest form that reads back to the same `f32` (exponent form for
/// very large and very small magnitudes; `inf`, `-inf` and `NaN` as such).
#[inline]
pub(crate) fn put_f32(buf: &mut Vec<u8>, x: f32) {
    buf.extend_from_slice(zmij::Buffer::new().format(x).as_bytes());
}

/// Appends `n` in decimal.
#[inline]
pub(crate) fn put_u64(buf: &mut Vec<u8>, n: u64) {
    buf.extend_from_slice(itoa::Buffer::new().format(n).as_bytes());
}

/// Appends `head`, then each of `xs` after a space (see [`put_f32`]), then a new line.
#[inline]
pub(crate) fn put_line(buf: &mut Vec<u8>, head: &[u8], xs: &[f32]) {
    buf.extend_from_slice(head);
    for &x in xs {
        buf.push(b' ');
        put_f32(buf, x);
    }
    buf.push(b'\n');
}

/// Puts values that test a text writer (the extremes, a subnormal, exponent forms, integers)
/// into the first rows of `rows`.
#[cfg(test)]
pub(crate) fn put_odd_values(rows: &mut [[f32; 3]]) {
    let odd = [
        f32::MAX,
        f32::MIN_POSITIVE,
        1e-45,
        -123456790.0,
        1e10,
        3.0,
        -0.5,
        7e-5,
    ];
    for (i, &x) in odd.iter().enumerate() {
        rows[i / 3][i % 3] = x;
    }
}

/// Whether the mesh carries one normal per position (and at least one position).
pub(crate) fn has_normals(mesh: &Mesh) -> bool {
    !mesh.normals.is_empty() && mesh.normals.len() == mesh.positions.len()
}

/// Checks what every writer needs: normals empty or one per position, indices in range.
pub(crate) fn check_mesh(format: MeshFormat, mesh: &Mesh) -> Result<(), MeshIoError> {
    if !mesh.normals.is_empty() && mesh.normals.len() != mesh.positions.len() {
        return Err(MeshIoError::unrepresentable(
            format,
            format!(
                "{} normals for {} positions (need none or one per position)",
                mesh.normals.len(),
                mesh.positions.len()
            ),
        ));
    }
    let n = mesh.positions.len();
    if let Some((ti, t)) = mesh
        .triangles
        .iter()
        .enumerate()
        .find(|(_, t)| t.iter().any(|&i| i as usize >= n))
    {
        return Err(MeshIoError::unrepresentable(
            format,
            format!("triangle {ti} {t:?} references a vertex beyond the {n} positions"),
        ));
    }
    Ok(())
}

/// Reads the whole stream; binary readers then check every size against the real length.
pub(crate) fn read_all<R: Read>(mut r: R) -> Result<Vec<u8>, MeshIoError> {
    let mut data = Vec::new();
    r.read_to_end(&mut data)?;
    Ok(data)
}

/// Welds positions with identical bit patterns (`-0.0` folded onto `0.0`), in order of
/// first appearance, turning a triangle soup into an indexed mesh.
pub(crate) struct Welder {
    map: std::collections::HashMap<[u32; 3], u32>,
    pub(crate) positions: Vec<[f32; 3]>,
}

impl Welder {
    pub(crate) fn with_capacity(n: usize) -> Self {
        Self {
            map: std::collections::HashMap::with_capacity(n),
            positions: Vec::with_capacity(n),
        }
    }

    /// Index of `p`, adding it if new; `None` once `u32` indices run out.
    pub(crate) fn index(&mut self, p: [f32; 3]) -> Option<u32> {
        let key = p.map(|x| if x == 0.0 { 0 } else { x.to_bits() });
        if let Some(&i) = self.map.get(&key) {
            return Some(i);
        }
        let i = u32::try_from(self.positions.len()).ok()?;
        self.map.insert(key, i);
        self.positions.push(p);
        Some(i)
    }
}

/// Splits `data` into lines (without the terminator, `\r` stripped), numbered from 1.
pub(crate) fn lines(data: &[u8]) -> impl Iterator<Item = (usize, &[u8])> {
    data.split(|&b| b == b'\n').enumerate().map(|(i, l)| {
        let l = l.strip_suffix(b"\r").unwrap_or(l);
        (i + 1, l)
    })
}

/// Whitespace-separated tokens of a line.
pub(crate) fn tokens(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace())
        .filter(|t| !t.is_empty())
}

/// A token for an error message: lossy text, shortened.
pub(crate) fn show(token: &[u8]) -> String {
    crate::limits::escape_cut(&String::from_utf8_lossy(token), 40)
}

/// Parses a token as `f32`.
pub(crate) fn parse_f32(token: &[u8]) -> Option<f32> {
    std::str::from_utf8(token).ok()?.parse().ok()
}

/// Parses a token as `i64`.
pub(crate) fn parse_i64(token: &[u8]) -> Option<i64> {
    std::str::from_utf8(token).ok()?.parse().ok()
}

/// Little-endian `u32` at `pos` (the caller has checked the length).
pub(crate) fn le_u32(data: &[u8], pos: usize) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&data[pos..pos + 4]);
    u32::from_le_bytes(b)
}

/// Little-endian `f32` at `pos` (the caller has checked the length).
pub(crate) fn le_f32(data: &[u8], pos: usize) -> f32 {
    f32::from_bits(le_u32(data, pos))
}

/// Appends three little-endian `f32`s.
pub(crate) fn push_vec3(buf: &mut Vec<u8>, v: [f32; 3]) {
    for x in v {
        buf.extend_from_slice(&x.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use crate::io::{write_obj, write_ply, write_ply_ascii, write_stl, write_stl_ascii};
    use crate::mesh::face_normals_into;
    use crate::mesh::test_shapes::sphere;

    /// The text formats' bytes and the binary ones' do not depend on the number of threads that
    /// make them (blocks
    /// of 7 items in tests, so batches of 28 or 84 items: many of each, the last one short).
    #[test]
    fn records_are_the_same_on_any_number_of_threads() {
        let mut s = sphere(3, 1.0);
        face_normals_into(&mut s);
        let texts = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads);
            pool.build().unwrap().install(|| {
                let mut out = [(); 5].map(|_| Vec::new());
                write_obj(&mut out[0], &s).unwrap();
                write_ply_ascii(&mut out[1], &s).unwrap();
                write_stl_ascii(&mut out[2], &s).unwrap();
                write_stl(&mut out[3], &s).unwrap();
                write_ply(&mut out[4], &s).unwrap();
                out
            })
        };
        let one = texts(1);
        assert!(one.iter().all(|t| t.len() > 10_000));
        assert_eq!(one, texts(3));
        // Every vertex line and every triangle line once, in order.
        let obj = String::from_utf8(one[0].clone()).unwrap();
        let v: Vec<&str> = obj.lines().filter(|l| l.starts_with("v ")).collect();
        assert_eq!(v.len(), s.positions.len());
        assert_eq!(
            v[1],
            format!(
                "v {} {} {}",
                zmij_str(s.positions[1][0]),
                zmij_str(s.positions[1][1]),
                zmij_str(s.positions[1][2])
            )
        );
        let f: Vec<&str> = obj.lines().filter(|l| l.starts_with("f ")).collect();
        assert_eq!(f.len(), s.triangles.len());
        let t = s.triangles.last().unwrap().map(|i| i + 1);
        assert_eq!(
            *f.last().unwrap(),
            format!("f {0}//{0} {1}//{1} {2}//{2}", t[0], t[1], t[2])
        );
    }

    fn zmij_str(x: f32) -> String {
        zmij::Buffer::new().format(x).to_string()
    }
}
