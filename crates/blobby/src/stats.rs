//! Value statistics of volumes: histograms, percentiles and suggested iso levels by Otsu's
//! method (Otsu 1979, "A threshold selection method from gray-level histograms"), single and
//! multi-level.

use crate::volume::Volume;
use serde::Serialize;

/// A histogram of a volume's finite values over `[min, max]` in equal bins.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Histogram {
    /// Smallest finite value.
    pub min: f64,
    /// Largest finite value.
    pub max: f64,
    /// Counts per bin.
    pub counts: Vec<u64>,
    /// Non-finite values skipped.
    pub non_finite: u64,
}

impl Histogram {
    /// The histogram of `vol` with `bins` bins (at least 1).
    pub fn of(vol: &Volume, bins: usize) -> Histogram {
        let bins = bins.max(1);
        let [nx, ny, nz] = vol.dims;
        let mut row = vec![0f32; nx];
        // The range of the finite values (infinities would swallow every bin).
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..nz {
            for j in 0..ny {
                if vol.copy_brick_f32([0, j, k], [nx, 1, 1], &mut row).is_err() {
                    continue;
                }
                for &v in row.iter().filter(|v| v.is_finite()) {
                    min = min.min(v as f64);
                    max = max.max(v as f64);
                }
            }
        }
        if min > max {
            (min, max) = (f64::NAN, f64::NAN);
        }
        let mut counts = vec![0u64; bins];
        let mut non_finite = 0;
        let width = (max - min) / bins as f64;
        for k in 0..nz {
            for j in 0..ny {
                if vol.copy_brick_f32([0, j, k], [nx, 1, 1], &mut row).is_err() {
                    continue;
                }
                for &v in &row {
                    let v = v as f64;
                    if !v.is_finite() {
                        non_finite += 1;
                        continue;
                    }
                    let b = if width > 0.0 {
                        ((v - min) / width) as usize
                    } else {
                        0
                    };
                    counts[b.min(bins - 1)] += 1;
                }
            }
        }
        Histogram {
            min,
            max,
            counts,
            non_finite,
        }
    }

    /// Total count of finite values.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The value at the centre of bin `b`.
    pub fn bin_center(&self, b: usize) -> f64 {
        let w = (self.max - self.min) / self.counts.len() as f64;
        self.min + (b as f64 + 0.5) * w
    }

    /// The value below which a fraction `q` (0..1) of the samples lie (bin resolution).
    pub fn percentile(&self, q: f64) -> f64 {
        let total = self.total();
        if total == 0 {
            return f64::NAN;
        }
        let target = (q.clamp(0.0, 1.0) * total as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            acc += c;
            if acc >= target {
                return self.bin_center(b);
            }
        }
        self.max
    }

    /// Otsu's threshold: the value that maximises the between-class variance of the two
    /// classes below and above it. `None` for a constant volume.
    pub fn otsu(&self) -> Option<f64> {
        self.multi_otsu(1).map(|t| t[0])
    }

    /// Multi-level Otsu: the `levels` thresholds (1 to 3) that maximise the between-class
    /// variance of the `levels + 1` classes, by exhaustive search over bin boundaries
    /// (use a coarse histogram, 64 to 256 bins, for 2 or 3 levels).
    pub fn multi_otsu(&self, levels: usize) -> Option<Vec<f64>> {
        let n = self.counts.len();
        if self.total() == 0
            || self.max.partial_cmp(&self.min) != Some(std::cmp::Ordering::Greater)
            || levels == 0
            || levels > 3
            || n <= levels
        {
            return None;
        }
        // Prefix sums of counts and of count * bin centre.
        let mut p = vec![0f64; n + 1];
        let mut s = vec![0f64; n + 1];
        for b in 0..n {
            p[b + 1] = p[b] + self.counts[b] as f64;
            s[b + 1] = s[b] + self.counts[b] as f64 * self.bin_center(b);
        }
        // Between-class variance up to a constant: sum over classes of S^2 / P.
        let class = |a: usize, b: usize| {
            let w = p[b] - p[a];
            if w > 0.0 {
                (s[b] - s[a]).powi(2) / w
            } else {
                0.0
            }
        };
        let mut best = (f64::NEG_INFINITY, vec![0usize; levels]);
        let mut cuts = vec![0usize; levels];
        fn search(
            level: usize,
            start: usize,
            n: usize,
            cuts: &mut Vec<usize>,
            class: &dyn Fn(usize, usize) -> f64,
            best: &mut (f64, Vec<usize>),
        ) {
            let levels = cuts.len();
            if level == levels {
                let mut v = 0.0;
                let mut prev = 0;
                for &c in cuts.iter() {
                    v += class(prev, c);
                    prev = c;
                }
                v += class(prev, n);
                if v > best.0 {
                    *best = (v, cuts.clone());
                }
                return;
            }
            for c in start..=n - (levels - level) {
                cuts[level] = c;
                search(level + 1, c + 1, n, cuts, class, best);
            }
        }
        search(0, 1, n, &mut cuts, &class, &mut best);
        let w = (self.max - self.min) / n as f64;
        Some(best.1.iter().map(|&c| self.min + c as f64 * w).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_splits_two_populations() {
        // Half the voxels at 0, half at 100 (plus a little spread).
        let mut v = Vec::new();
        for i in 0..4096u32 {
            v.push(if i % 2 == 0 {
                (i % 7) as f32
            } else {
                100.0 + (i % 5) as f32
            });
        }
        let vol = Volume::new([16, 16, 16], v).unwrap();
        let h = Histogram::of(&vol, 256);
        let t = h.otsu().unwrap();
        assert!(t > 6.0 && t < 100.0, "{t}");
        assert_eq!(h.total(), 4096);
        assert!(h.percentile(0.25) < 7.0 && h.percentile(0.75) > 99.0);
    }

    #[test]
    fn multi_otsu_finds_three_classes() {
        let mut v = Vec::new();
        for i in 0..3000u32 {
            v.push(match i % 3 {
                0 => -1000.0,
                1 => 40.0 + (i % 11) as f32,
                _ => 700.0 + (i % 13) as f32,
            });
        }
        let vol = Volume::new([10, 10, 30], v).unwrap();
        let t = Histogram::of(&vol, 128).multi_otsu(2).unwrap();
        assert!(t[0] > -1000.0 && t[0] < 40.0, "{t:?}");
        assert!(t[1] > 52.0 && t[1] < 700.0, "{t:?}");
        let c = Volume::new([2, 2, 2], vec![5.0f32; 8]).unwrap();
        assert_eq!(Histogram::of(&c, 16).otsu(), None);
    }
}
