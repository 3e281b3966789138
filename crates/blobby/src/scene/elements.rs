//! Element lists read from a file that a group names (`element_file`): a million balls from
//! a simulation or a point cloud, without a million TOML tables.
//!
//! Two formats, both of balls, one per row:
//! - **CSV** (`.csv`, `.txt`): a header row names the columns, then one row per ball. Columns
//!   `x`, `y`, `z`, `radius` are required; `stiffness` (default 2) and `negative` (0 or 1)
//!   are optional; others are refused. Commas separate values (spaces around them are
//!   allowed); empty lines and lines starting with `#` are skipped.
//! - **NumPy** (`.npy`): a 2-dimensional array of any numeric dtype, one row per ball, its
//!   columns `x, y, z, radius[, stiffness[, negative]]` (4 to 6).
//!
//! Values are checked as the scene's own are (finite, radius > 0, stiffness in (0, 10]), and
//! a bad one is named by its line (CSV) or row.

use super::{Element, ElementType};
use glam::{Quat, Vec3};
use std::path::Path;

const COLUMNS: [&str; 6] = ["x", "y", "z", "radius", "stiffness", "negative"];

/// Reads the balls of an element file (see the module documentation).
pub(crate) fn read(path: &Path) -> Result<Vec<Element>, String> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("npy") => read_npy(path),
        Some("csv" | "txt") => read_csv(path),
        _ => Err("an element file must be .csv (or .txt) or .npy".to_string()),
    }
}

fn read_npy(path: &Path) -> Result<Vec<Element>, String> {
    let (values, cols) = crate::io::npy::read_npy_table(path).map_err(|e| e.to_string())?;
    if !(4..=6).contains(&cols) {
        return Err(format!(
            "{}: {cols} columns; an element array has 4 to 6 (x, y, z, radius[, stiffness[, \
             negative]])",
            path.display()
        ));
    }
    let order: Vec<usize> = (0..cols).collect();
    values
        .chunks_exact(cols)
        .enumerate()
        .map(|(row, v)| ball(&order, v).map_err(|m| format!("{}: row {row}: {m}", path.display())))
        .collect()
}

fn read_csv(path: &Path) -> Result<Vec<Element>, String> {
    use std::io::Read;
    let mut file =
        crate::limits::open_regular(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let len = file.metadata().map_or(0, |m| m.len());
    // The text, and about one element for every 20 bytes of it.
    crate::limits::check_memory(len.saturating_mul(4), || {
        format!("element file {}", path.display())
    })
    .map_err(|e| e.to_string())?;
    let mut text = String::new();
    file.read_to_string(&mut text)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let at = |line: usize, m: String| format!("{} line {line}: {m}", path.display());
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((hline, header)) = lines.next() else {
        return Err(format!(
            "{}: the file is empty (expected a header row: x,y,z,radius)",
            path.display()
        ));
    };
    let mut order = Vec::new();
    for name in header.split(',').map(str::trim) {
        let name = name.to_ascii_lowercase();
        match COLUMNS.iter().position(|&c| c == name) {
            Some(c) if order.contains(&c) => {
                return Err(at(hline, format!("column '{name}' is given twice")));
            }
            Some(c) => order.push(c),
            None => {
                return Err(at(
                    hline,
                    format!(
                        "unknown column '{}' (the columns are x, y, z, radius, stiffness, negative)",
                        crate::limits::escape(&name)
                    ),
                ));
            }
        }
    }
    for need in 0..4 {
        if !order.contains(&need) {
            return Err(at(
                hline,
                format!("the header has no '{}' column", COLUMNS[need]),
            ));
        }
    }
    let mut out = Vec::with_capacity((text.len() / 20).min(1 << 26));
    let mut row = Vec::with_capacity(order.len());
    for (line, l) in lines {
        row.clear();
        for field in l.split(',').map(str::trim) {
            let v: f64 = field.parse().map_err(|_| {
                at(
                    line,
                    format!("'{}' is not a number", crate::limits::escape(field)),
                )
            })?;
            row.push(v);
        }
        if row.len() != order.len() {
            return Err(at(
                line,
                format!(
                    "{} values, but the header names {} columns",
                    row.len(),
                    order.len()
                ),
            ));
        }
        out.push(ball(&order, &row).map_err(|m| at(line, m))?);
    }
    Ok(out)
}

/// A ball from the values of one row, `order[i]` being the column of value `i`.
fn ball(order: &[usize], values: &[f64]) -> Result<Element, String> {
    let mut v = [0.0, 0.0, 0.0, 0.0, 2.0, 0.0];
    for (&c, &x) in order.iter().zip(values) {
        if !x.is_finite() || x.abs() > f32::MAX as f64 {
            return Err(format!(
                "{} must be a finite 32-bit number, found {x}",
                COLUMNS[c]
            ));
        }
        v[c] = x;
    }
    if v[3] <= 0.0 {
        return Err(format!("radius must be greater than 0, found {}", v[3]));
    }
    if !(v[4] > 0.0 && v[4] <= 10.0) {
        return Err(format!("stiffness must be in (0, 10], found {}", v[4]));
    }
    if v[5] != 0.0 && v[5] != 1.0 {
        return Err(format!("negative must be 0 or 1, found {}", v[5]));
    }
    Ok(Element {
        kind: ElementType::Ball,
        center: Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32),
        rotation: Quat::IDENTITY,
        radius: v[3] as f32,
        stiffness: v[4] as f32,
        size: None,
        negative: v[5] == 1.0,
    })
}
