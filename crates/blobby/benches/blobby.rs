//! Benchmarks: the 1,000-ball scene at 128 to 1024 cells per axis (sampling and extraction
//! together), brick by brick (the cost should follow the surface, not the grid) and, where
//! the default picks it, through a dense array and the row passes; and Marching Cubes 33 on a
//! dense 256³ volume with one thread and two. Triangle counts and evaluated nodes are printed
//! once per case.

use blobby::extract::{ExtractOptions, FieldSampling, NormalMode, extract, extract_field_stats};
use blobby::grid::{Grid3, Resolution};
use blobby::sample::DenseSource;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::Vec3;
use std::time::Duration;

/// The 1,000-ball example scene (1,050 balls along a trefoil knot).
fn thousand_balls() -> Box<dyn blobby::field::Field> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/thousand-balls.toml");
    blobby::scene::load(&path)
        .expect("scene")
        .build()
        .expect("field")
}

fn blobs_volume(n: usize) -> Vec<f32> {
    let centres: Vec<(Vec3, f32)> = (0..64)
        .map(|i| {
            let f = i as f32;
            (
                Vec3::new((f * 0.37).sin(), (f * 0.71).cos(), (f * 1.13).sin()) * 0.6,
                0.15 + 0.2 * ((f * 2.1).sin() * 0.5 + 0.5),
            )
        })
        .collect();
    let mut v = vec![0f32; n * n * n];
    let h = 2.0 / (n - 1) as f32;
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = Vec3::new(i as f32, j as f32, k as f32) * h - Vec3::ONE;
                let mut f = 0.0;
                for &(c, r) in &centres {
                    let t2 = p.distance_squared(c) / (r * r);
                    if t2 < 1.0 {
                        let q = 1.0 - t2;
                        f += q * q * q;
                    }
                }
                v[i + n * (j + n * k)] = 0.5 - f;
            }
        }
    }
    v
}

fn metaballs(c: &mut Criterion) {
    let field = thousand_balls();
    let mut group = c.benchmark_group("thousand_balls");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(8))
        .warm_up_time(Duration::from_secs(1));
    for n in [128u32, 256, 512, 1024] {
        // Brick by brick at every size (the cost follows the surface); and the default
        // sampling where it picks a dense array and the row passes.
        for sampling in [FieldSampling::Bricks, FieldSampling::Auto] {
            let opts = ExtractOptions {
                normals: NormalMode::None,
                field_sampling: sampling,
                ..Default::default()
            };
            let (m, st) = extract_field_stats(&*field, Resolution::Cells(n), &opts).unwrap();
            if sampling == FieldSampling::Auto && !st.row_passes {
                continue;
            }
            let path = if st.row_passes { "dense" } else { "bricks" };
            eprintln!(
                "thousand_balls/{n}/{path}: {} triangles, {} of {} cells crossed, {} nodes evaluated ({:.2}% of the grid)",
                m.triangles.len(),
                st.surface_cells,
                st.cells,
                st.evaluated,
                100.0 * st.evaluated as f64 / st.cells as f64
            );
            group.bench_function(format!("{n}/{path}/{}tris", m.triangles.len()), |b| {
                b.iter(|| extract_field_stats(&*field, Resolution::Cells(n), &opts).unwrap())
            });
        }
    }
    group.finish();
}

fn dense(c: &mut Criterion) {
    let n = 256;
    let v = blobs_volume(n);
    let grid = Grid3 {
        origin: Vec3::ZERO,
        spacing: Vec3::ONE,
        dims: [n as u32; 3],
    };
    let opts = ExtractOptions {
        normals: NormalMode::None,
        ..Default::default()
    };
    let src = DenseSource::new(grid, &v).unwrap();
    let tris = extract(&src, &opts).unwrap().0.triangles.len();
    let mut group = c.benchmark_group("mc33_dense_256");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(8))
        .warm_up_time(Duration::from_secs(1));
    group.throughput(Throughput::Elements((n * n * n) as u64));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        group.bench_function(format!("{threads}thread/{tris}tris"), |b| {
            b.iter(|| pool.install(|| extract(&src, &opts).unwrap()))
        });
    }
    group.finish();
}

/// The 2D animation of issue 23: 40 circles bouncing at 700 x 500, one value a pixel: the
/// field, its contours, the shading, and a whole frame (the three), at one and two threads.
fn bouncing(c: &mut Criterion) {
    use blobby::extract::marching_squares;
    use blobby::flat::{Grid2, Picture, Style, bounce};
    use blobby::glam::Vec2;
    let (w, h) = (700usize, 500usize);
    let (min, max) = (Vec2::ZERO, Vec2::new(w as f32, h as f32));
    let mut sim = bounce(40, min, max, 1);
    for _ in 0..30 {
        sim.step(1.0 / 30.0);
    }
    let g = sim.group();
    let grid = Grid2::pixels(min, max, w, h);
    let mut values = vec![0.0f32; w * h];
    let mut picture = Picture::new(w, h, 0.5, &Style::default());
    let mut group = c.benchmark_group("bouncing_40_700x500");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_secs(1));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        group.bench_function(format!("{threads}thread/field"), |b| {
            b.iter(|| pool.install(|| g.values_on_grid(&grid, &mut values)))
        });
        group.bench_function(format!("{threads}thread/contours"), |b| {
            b.iter(|| marching_squares(&values, w, h, [0.0, 0.0], [1.0, 1.0]))
        });
        group.bench_function(format!("{threads}thread/shade"), |b| {
            b.iter(|| pool.install(|| picture.shade(&values)))
        });
        group.bench_function(format!("{threads}thread/frame"), |b| {
            b.iter(|| {
                pool.install(|| {
                    g.values_on_grid(&grid, &mut values);
                    let c = marching_squares(&values, w, h, [0.0, 0.0], [1.0, 1.0]);
                    picture.shade(&values);
                    picture.draw_contours(&c);
                })
            })
        });
    }
    group.finish();
}

criterion_group!(benches, metaballs, dense, bouncing);
criterion_main!(benches);
