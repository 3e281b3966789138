//! Mesh processing (decimation, components, smoothing) on extracted surfaces, and the volume
//! filters.

use std::f64::consts::PI;

use blobby::extract::{ExtractOptions, extract_field};
use blobby::field::{BoxedField, Csg, CsgOp, Field, Sdf, Transformed};
use blobby::filter::{FilterError, crop, downsample, gaussian_smooth};
use blobby::grid::Resolution;
use blobby::mesh::decimate::decimate;
use blobby::mesh::process::{
    TAUBIN_LAMBDA, TAUBIN_MU, components, keep_largest_component, laplacian_smooth, taubin_smooth,
};
use blobby::mesh::{Mesh, MeshReport, validate};
use blobby::volume::{ScalarType, Volume, VolumeData};
use glam::{Quat, Vec3};

fn extract(field: &dyn Field, cells: u32) -> Mesh {
    extract_field(field, Resolution::Cells(cells), &ExtractOptions::default()).expect("extract")
}

fn ball(centre: Vec3, radius: f32) -> BoxedField {
    Box::new(Transformed::new(
        Box::new(Sdf::Sphere { radius }),
        centre,
        Quat::IDENTITY,
        Vec3::ONE,
    ))
}

fn two_balls(r1: f32, r2: f32) -> Csg {
    Csg::new(
        CsgOp::Union,
        vec![
            ball(Vec3::new(-1.5, 0.0, 0.0), r1),
            ball(Vec3::new(1.5, 0.2, 0.1), r2),
        ],
    )
}

fn torus() -> Transformed {
    Transformed::new(
        Box::new(Sdf::Torus {
            major: 1.0,
            minor: 0.4,
        }),
        Vec3::ZERO,
        Quat::from_rotation_x(0.5),
        Vec3::ONE,
    )
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn assert_closed(r: &MeshReport, what: &str) {
    assert!(
        r.is_closed_manifold(),
        "{what}: not a closed manifold:\n{r}"
    );
    assert_eq!(r.degenerate_triangles, 0, "{what}");
    assert_eq!(r.unreferenced_vertices, 0, "{what}");
}

fn single_thread<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn decimate_sphere_keeps_shape_and_topology() {
    let s = extract(&Sdf::Sphere { radius: 1.0 }, 72);
    let r0 = validate(&s);
    assert_closed(&r0, "input");
    assert!(
        (40_000..70_000).contains(&s.triangle_count()),
        "{} triangles",
        s.triangle_count()
    );
    for target in [5000, 500] {
        let d = decimate(&s, target);
        let r = validate(&d);
        assert_closed(&r, &format!("sphere at {target}"));
        assert_eq!(r.genus(), Some(0));
        assert_eq!(r.component_count(), 1);
        let n = d.triangle_count();
        println!(
            "sphere {} -> {n}: area {:+.4}%, volume {:+.4}%",
            s.triangle_count(),
            100.0 * (r.area / r0.area - 1.0),
            100.0 * (r.volume / r0.volume - 1.0)
        );
        assert!(n <= target && n * 100 >= target * 97, "{n} for {target}");
        assert!(
            rel(r.area, r0.area) < 0.02,
            "{target}: area {} vs {}",
            r.area,
            r0.area
        );
        assert!(
            rel(r.volume, r0.volume) < 0.02,
            "{target}: volume {} vs {}",
            r.volume,
            r0.volume
        );
        assert_eq!(d.normals.len(), d.positions.len());
        // Normals still point outward.
        for (p, nrm) in d.positions.iter().zip(&d.normals) {
            let dp = p[0] * nrm[0] + p[1] * nrm[1] + p[2] * nrm[2];
            assert!(dp > 0.5, "normal {nrm:?} at {p:?}");
        }
    }
}

#[test]
fn decimate_is_deterministic() {
    let s = extract(&torus(), 40);
    let a = decimate(&s, 800);
    let b = single_thread(|| decimate(&s, 800));
    assert_eq!(a, b);
    assert_eq!(decimate(&s, 800), a);
}

#[test]
fn decimate_torus_keeps_genus_one() {
    let t = extract(&torus(), 64);
    let r0 = validate(&t);
    assert_eq!(r0.genus(), Some(1));
    for target in [2000, 300] {
        let d = decimate(&t, target);
        let r = validate(&d);
        assert_closed(&r, "torus");
        assert_eq!(r.genus(), Some(1), "at {target}");
        assert!(d.triangle_count() <= target);
        if target == 2000 {
            assert!(
                rel(r.volume, r0.volume) < 0.02,
                "{} vs {}",
                r.volume,
                r0.volume
            );
        }
    }
    // As far as it goes: still a torus.
    let d = decimate(&t, 0);
    let r = validate(&d);
    assert_closed(&r, "torus at 0");
    assert_eq!(r.genus(), Some(1));
    assert!(d.triangle_count() < 100, "{}", d.triangle_count());
}

#[test]
fn decimate_two_balls_keeps_two_components() {
    let m = extract(&two_balls(1.0, 0.8), 80);
    let r0 = validate(&m);
    assert_eq!(r0.component_count(), 2);
    let d = decimate(&m, 1000);
    let r = validate(&d);
    assert_closed(&r, "two balls");
    assert_eq!(r.component_count(), 2);
    assert_eq!(r.genus(), Some(0));
    assert!(rel(r.volume, r0.volume) < 0.03);
    let d = decimate(&m, 0);
    assert_eq!(d.triangle_count(), 8);
    assert_eq!(validate(&d).component_count(), 2);
}

#[test]
fn keep_largest_keeps_the_big_ball() {
    let m = extract(&two_balls(0.6, 1.0), 64);
    let comps = components(&m);
    assert_eq!(comps.len(), 2);
    assert_eq!(
        comps.iter().map(Vec::len).sum::<usize>(),
        m.triangle_count()
    );
    let k = keep_largest_component(&m);
    let r = validate(&k);
    assert_closed(&r, "largest");
    assert_eq!(r.component_count(), 1);
    let big = 4.0 / 3.0 * PI;
    assert!(rel(r.volume, big) < 0.01, "volume {}", r.volume);
    assert_eq!(k.normals.len(), k.positions.len());
    assert_eq!(
        k.triangle_count(),
        comps.iter().map(Vec::len).max().unwrap()
    );
    // Centre on the big ball (+x).
    let bb = r.bbox.unwrap();
    assert!(bb.min[0] > 0.0);
}

#[test]
fn taubin_preserves_volume_laplacian_shrinks() {
    let s = extract(&Sdf::Sphere { radius: 1.0 }, 48);
    let v0 = validate(&s).volume;
    let mut t = s.clone();
    taubin_smooth(&mut t, 20, TAUBIN_LAMBDA, TAUBIN_MU);
    let rt = validate(&t);
    assert_closed(&rt, "taubin");
    let mut l = s.clone();
    laplacian_smooth(&mut l, 20, TAUBIN_LAMBDA);
    let vl = validate(&l).volume;
    let dt = rel(rt.volume, v0);
    let dl = (v0 - vl) / v0;
    println!("volume change after 20 iterations: taubin {dt:.5}, laplacian -{dl:.5}");
    assert!(dt < 0.01, "taubin changed the volume by {dt}");
    assert!(
        dl > 0.01 && dl > 4.0 * dt,
        "laplacian shrink {dl}, taubin {dt}"
    );
    assert_eq!(t.triangles, s.triangles);
    assert_eq!(t.normals.len(), t.positions.len());
    assert_ne!(t.normals, s.normals);
    let mut t1 = s.clone();
    single_thread(|| taubin_smooth(&mut t1, 20, TAUBIN_LAMBDA, TAUBIN_MU));
    assert_eq!(t1, t);
}

// ---------------------------------------------------------------------------------------
// Filters.

fn f32_values(v: &Volume) -> &[f32] {
    match &v.data {
        VolumeData::F32(x) => x,
        other => panic!("expected f32 data, got {other:?}"),
    }
}

#[test]
fn gaussian_of_constant_is_constant() {
    for dims in [[9, 7, 5], [1, 6, 1], [20, 1, 3]] {
        let n = dims[0] * dims[1] * dims[2];
        let v = Volume::new(dims, vec![1234u16; n])
            .unwrap()
            .with_spacing([0.5, 1.0, 2.0])
            .with_origin([1.0, 2.0, 3.0]);
        let g = gaussian_smooth(&v, 1.7).unwrap();
        assert_eq!(g.dims, dims);
        assert_eq!(g.origin, v.origin);
        assert_eq!(g.axes, v.axes);
        assert_eq!(g.scalar_type(), ScalarType::F32);
        for &x in f32_values(&g) {
            assert!((x - 1234.0).abs() < 1234.0 * 1e-5, "{x}");
        }
    }
}

#[test]
fn gaussian_of_step_is_smooth_and_symmetric() {
    // A step along x at 15.5: 0 below, 1 above; the smoothed profile is monotone and
    // antisymmetric about the step.
    let dims = [32, 3, 2];
    let data: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
        .map(|i| if i % dims[0] >= 16 { 1.0 } else { 0.0 })
        .collect();
    let v = Volume::new(dims, data)
        .unwrap()
        .with_spacing([0.5, 1.0, 1.0]);
    let g = gaussian_smooth(&v, 1.0).unwrap(); // 2 voxels along x
    let row: Vec<f32> = (0..32).map(|i| g.get_f32(i, 1, 1)).collect();
    for w in row.windows(2) {
        assert!(w[1] >= w[0] - 1e-6, "{row:?}");
    }
    for i in 0..16 {
        assert!((row[i] + row[31 - i] - 1.0).abs() < 1e-6, "{i}: {row:?}");
    }
    assert!(row[15] > 0.3 && row[15] < 0.5, "{}", row[15]);
    assert!(
        row[0].abs() < 1e-6 && (row[31] - 1.0).abs() < 1e-6,
        "{row:?}"
    );
    // Constant along y and z.
    for j in 0..3 {
        for k in 0..2 {
            assert_eq!(g.get_f32(14, j, k), row[14]);
        }
    }
    // Deterministic whatever the thread count.
    let g1 = single_thread(|| gaussian_smooth(&v, 1.0).unwrap());
    assert_eq!(g1, g);
}

#[test]
fn gaussian_sigma_is_in_world_units() {
    // An impulse: the smoothed blob's variance along each axis is sigma^2 in world units,
    // whatever the spacing.
    let dims = [41, 41, 41];
    let mut data = vec![0.0f32; 41 * 41 * 41];
    data[20 + 41 * (20 + 41 * 20)] = 1.0;
    let sp = [0.5, 1.0, 0.8];
    let v = Volume::new(dims, data).unwrap().with_spacing(sp);
    let sigma = 2.4;
    let g = gaussian_smooth(&v, sigma).unwrap();
    let mut sum = 0.0;
    let mut var = [0.0f64; 3];
    for k in 0..41 {
        for j in 0..41 {
            for i in 0..41 {
                let w = f64::from(g.get_f32(i, j, k));
                sum += w;
                for (a, idx) in [i, j, k].into_iter().enumerate() {
                    let d = (idx as f64 - 20.0) * sp[a];
                    var[a] += w * d * d;
                }
            }
        }
    }
    assert!((sum - 1.0).abs() < 1e-4, "{sum}");
    for (a, v) in var.iter().enumerate() {
        let s = (v / sum).sqrt();
        assert!(rel(s, sigma) < 0.03, "axis {a}: sigma {s}");
    }
}

#[test]
fn gaussian_zero_sigma_copies_and_bad_arguments_fail() {
    let v = Volume::new([3, 2, 2], (0..12).map(|x| x as i8 - 5).collect::<Vec<_>>())
        .unwrap()
        .with_origin([1.0, 0.0, 0.0]);
    let g = gaussian_smooth(&v, 0.0).unwrap();
    assert_eq!(g.scalar_type(), ScalarType::F32);
    assert_eq!(g.origin, v.origin);
    for i in 0..12 {
        assert_eq!(g.data.get_f64(i).unwrap(), v.data.get_f64(i).unwrap());
    }
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            gaussian_smooth(&v, bad),
            Err(FilterError::InvalidSigma { .. })
        ));
    }
    let flat = v.clone().with_spacing([1.0, 0.0, 1.0]);
    let e = gaussian_smooth(&flat, 1.0).unwrap_err();
    assert!(matches!(e, FilterError::BadSpacing { axis: 1, .. }), "{e}");
    let tiny = v.clone().with_spacing([1e-9, 1.0, 1.0]);
    assert!(matches!(
        gaussian_smooth(&tiny, 1.0),
        Err(FilterError::KernelTooLarge { axis: 0, .. })
    ));
}

#[test]
fn downsample_dims_frame_and_type() {
    let dims = [7, 5, 4];
    let n = 140;
    let axes = [[0.5, 0.1, 0.0], [0.0, 1.0, 0.0], [0.2, 0.0, 2.0]];
    let v = Volume::new(dims, (0..n).map(|x| x as u16 * 3).collect::<Vec<_>>())
        .unwrap()
        .with_origin([10.0, -2.0, 5.0])
        .with_axes(axes);
    for step in [1, 2, 3, 10] {
        let d = downsample(&v, step).unwrap();
        assert_eq!(d.dims, dims.map(|x: usize| x.div_ceil(step)));
        assert_eq!(d.scalar_type(), ScalarType::U16);
        assert_eq!(d.origin, v.origin);
        for k in 0..d.dims[2] {
            for j in 0..d.dims[1] {
                for i in 0..d.dims[0] {
                    let (si, sj, sk) = (i * step, j * step, k * step);
                    assert_eq!(d.get(i, j, k), v.get(si, sj, sk));
                    let w = d.index_to_world([i as f64, j as f64, k as f64]);
                    let e = v.index_to_world([si as f64, sj as f64, sk as f64]);
                    for c in 0..3 {
                        assert!((w[c] - e[c]).abs() < 1e-12);
                    }
                }
            }
        }
    }
    assert!(matches!(downsample(&v, 0), Err(FilterError::ZeroStep)));
}

#[test]
fn crop_frame_values_and_errors() {
    let dims = [6, 5, 4];
    let v = Volume::new(dims, (0..120).map(|x| x as f64 * 0.5).collect::<Vec<_>>())
        .unwrap()
        .with_spacing([0.5, 2.0, 3.0])
        .with_origin([1.0, 2.0, 3.0]);
    let (min, max) = ([1, 2, 0], [4, 5, 3]);
    let c = crop(&v, min, max).unwrap();
    assert_eq!(c.dims, [3, 3, 3]);
    assert_eq!(c.scalar_type(), ScalarType::F64);
    assert_eq!(c.axes, v.axes);
    assert_eq!(c.origin, [1.5, 6.0, 3.0]);
    for k in 0..3 {
        for j in 0..3 {
            for i in 0..3 {
                assert_eq!(c.get(i, j, k), v.get(i + 1, j + 2, k));
                assert_eq!(
                    c.index_to_world([i as f64, j as f64, k as f64]),
                    v.index_to_world([(i + 1) as f64, (j + 2) as f64, k as f64])
                );
            }
        }
    }
    let whole = crop(&v, [0; 3], dims).unwrap();
    assert_eq!(whole, v);

    let e = crop(&v, [0, 0, 0], [7, 5, 4]).unwrap_err();
    assert!(matches!(e, FilterError::CropOutOfRange { .. }));
    let msg = e.to_string();
    assert!(
        msg.contains("[0, 0, 0]..[7, 5, 4]") && msg.contains("6x5x4"),
        "{msg}"
    );
    let e = crop(&v, [2, 0, 0], [2, 5, 4]).unwrap_err();
    assert!(matches!(e, FilterError::EmptyCrop { .. }));
    assert!(e.to_string().contains("6x5x4"));
    assert!(crop(&v, [3, 0, 0], [1, 5, 4]).is_err());
}

#[test]
fn filters_and_rescale() {
    // Stored u8 values with a rescale: downsample and crop keep both, the Gaussian reads
    // rescaled values and returns them with the identity rescale.
    let v = Volume::new([4, 4, 2], (0..32).map(|x| x as u8).collect::<Vec<_>>())
        .unwrap()
        .with_rescale(2.0, -10.0);
    let d = downsample(&v, 2).unwrap();
    assert_eq!(d.rescale, [2.0, -10.0]);
    assert_eq!(d.scalar_type(), ScalarType::U8);
    assert_eq!(d.get(1, 1, 0), v.get(2, 2, 0));
    let c = crop(&v, [1, 1, 1], [3, 4, 2]).unwrap();
    assert_eq!(c.rescale, [2.0, -10.0]);
    assert_eq!(c.get(0, 0, 0), v.get(1, 1, 1));
    assert_eq!(c.get(0, 0, 0), 21.0 * 2.0 - 10.0);
    let g = gaussian_smooth(&v, 0.0).unwrap();
    assert!(!g.is_rescaled());
    for k in 0..2 {
        for j in 0..4 {
            for i in 0..4 {
                assert_eq!(g.get(i, j, k), v.get(i, j, k));
            }
        }
    }
}

/// Timing: `cargo test --release --test processing -- --ignored --nocapture`.
#[test]
#[ignore]
fn speed() {
    use std::time::Instant;
    let s = extract(&Sdf::Sphere { radius: 1.0 }, 326);
    let n = s.triangle_count();
    // Best of three (the machine may be shared).
    let mut best = f64::INFINITY;
    let mut d = Mesh::new();
    for _ in 0..3 {
        let t = Instant::now();
        d = single_thread(|| decimate(&s, 100_000));
        best = best.min(t.elapsed().as_secs_f64());
    }
    println!(
        "decimate {n} -> {} triangles: {best:.2} s (one thread, best of 3)",
        d.triangle_count()
    );
    let t = Instant::now();
    let d2 = decimate(&s, 100_000);
    println!(
        "  with the default pool: {:.2} s",
        t.elapsed().as_secs_f64()
    );
    assert_eq!(d, d2);
    assert!(validate(&d).is_closed_manifold());

    let mut m = s.clone();
    let t = Instant::now();
    taubin_smooth(&mut m, 10, TAUBIN_LAMBDA, TAUBIN_MU);
    println!(
        "taubin x10 on {n} triangles: {:.2} s",
        t.elapsed().as_secs_f64()
    );

    let dims = [256, 256, 256];
    let data: Vec<u16> = (0..256 * 256 * 256).map(|i| (i % 4096) as u16).collect();
    let v = Volume::new(dims, data).unwrap();
    for sigma in [1.0, 3.0] {
        let t = Instant::now();
        let g = gaussian_smooth(&v, sigma).unwrap();
        println!(
            "gaussian sigma {sigma} on 256^3 u16: {:.2} s",
            t.elapsed().as_secs_f64()
        );
        assert_eq!(g.dims, dims);
    }
}
