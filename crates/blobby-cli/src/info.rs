//! `blobby info`: a mesh's validation report, or a volume's header, frame and histogram.

use crate::mesh::volume_read_options;
use crate::{InfoArgs, bad};
use anyhow::{Context, Result};
use std::io::Write;

pub fn info_command(a: &InfoArgs) -> Result<()> {
    // The report is made whole, then written: a standard output that cannot be written
    // (`>/dev/full`) is then one error that says so.
    let mut text = Vec::new();
    report(a, &mut text)?;
    let mut stdout = std::io::stdout().lock();
    stdout
        .write_all(&text)
        .and_then(|()| stdout.flush())
        .context("writing to standard output")
}

fn report(a: &InfoArgs, out: &mut dyn Write) -> Result<()> {
    let is_mesh = blobby::io::MeshFormat::from_path(&a.file).is_ok() && !a.file.is_dir();
    if !is_mesh {
        return volume_info(a, out);
    }
    let mesh = blobby::io::read_mesh(&a.file).map_err(bad)?;
    let report = blobby::mesh::validate(&mesh);
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        write!(out, "{report}")?;
    }
    Ok(())
}

fn volume_info(a: &InfoArgs, out: &mut dyn Write) -> Result<()> {
    let dicom = blobby::io::volume_format::detect(&a.file)
        .is_ok_and(|f| f == blobby::io::VolumeFormat::Dicom);
    if dicom && a.series.is_none() {
        // A DICOM directory with several series: list them rather than pick one.
        let series = blobby::io::dicom::list_series(&a.file).map_err(bad)?;
        if series.len() > 1 {
            if a.json {
                let v: Vec<serde_json::Value> = series
                    .iter()
                    .map(|s| {
                        serde_json::json!({"series_number": s.series_number, "uid": s.uid, "description": s.description,
                            "modality": s.modality, "slices": s.slices, "rows": s.rows, "columns": s.columns})
                    })
                    .collect();
                writeln!(
                    out,
                    "{}",
                    serde_json::to_string_pretty(&serde_json::json!({"series": v}))?
                )?;
            } else {
                writeln!(
                    out,
                    "{}: {} DICOM series (choose one with --series and its Series Number or UID):",
                    a.file.display(),
                    series.len()
                )?;
                for s in &series {
                    writeln!(out, "  - {s}")?;
                }
            }
            return Ok(());
        }
    }
    let ro = volume_read_options(&a.series, None)?;
    let file = blobby::io::read_volume(&a.file, &ro).map_err(bad)?;
    for w in &file.warnings {
        say!("warning: {}", blobby::limits::escape_cut(w, 2000));
    }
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
            "frame": file.frame.map(|f| f.name()),
            "series_uid": file.series_uid,
            "series_number": file.series_number,
            "extent": size,
            "min": h.min,
            "max": h.max,
            "non_finite": h.non_finite,
            "percentiles": pct.iter().map(|(q, v)| serde_json::json!({"q": q, "value": v})).collect::<Vec<_>>(),
            "otsu": otsu,
            "otsu_two_levels": otsu2,
        });
        writeln!(out, "{}", serde_json::to_string_pretty(&v)?)?;
        return Ok(());
    }
    writeln!(out, "{}: {}", a.file.display(), file.format.name())?;
    if let Some(d) = &file.description {
        writeln!(out, "series: {d:?}")?;
    }
    if let Some(uid) = &file.series_uid {
        match file.series_number {
            Some(n) => writeln!(out, "series number: {n}, series instance UID: {uid}")?,
            None => writeln!(out, "series number: none, series instance UID: {uid}")?,
        }
    }
    writeln!(
        out,
        "dims: {} x {} x {} {} (rescale slope {}, intercept {})",
        vol.dims[0],
        vol.dims[1],
        vol.dims[2],
        vol.scalar_type_name(),
        vol.rescale[0],
        vol.rescale[1]
    )?;
    writeln!(out, "spacing: {:?}, extent: {:?}", sp, size)?;
    writeln!(out, "origin: {:?}", vol.origin)?;
    match file.frame {
        Some(f) => writeln!(
            out,
            "frame: {f} (world coordinates as the file states them; --frame converts)"
        )?,
        None => writeln!(out, "frame: not stated by the file")?,
    }
    writeln!(out, "axes: {:?}", vol.axes)?;
    writeln!(
        out,
        "values: {} .. {}{}",
        h.min,
        h.max,
        if h.non_finite > 0 {
            format!(" ({} non-finite)", h.non_finite)
        } else {
            String::new()
        }
    )?;
    let p: Vec<String> = pct
        .iter()
        .map(|(q, v)| format!("{}%: {v:.1}", q * 100.0))
        .collect();
    writeln!(out, "percentiles: {}", p.join(", "))?;
    // A coarse text histogram.
    let bins = 16;
    let coarse = blobby::stats::Histogram::of(vol, bins);
    let peak = coarse.counts.iter().copied().max().unwrap_or(1).max(1);
    for (b, &c) in coarse.counts.iter().enumerate() {
        let bar = "#".repeat(((c as f64 / peak as f64).sqrt() * 40.0).round() as usize);
        writeln!(out, "  {:>10.1} {:>12} {bar}", coarse.bin_center(b), c)?;
    }
    match otsu {
        Some(t) => writeln!(out, "suggested iso level (Otsu): {t:.1}"),
        None => writeln!(out, "suggested iso level: none (constant volume)"),
    }?;
    if let Some(t) = otsu2 {
        writeln!(
            out,
            "suggested iso levels, two surfaces (multi-Otsu): {:.1} and {:.1}",
            t[0], t[1]
        )?;
    }
    Ok(())
}
