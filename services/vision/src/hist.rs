//! The colour model's float arithmetic on its hue-saturation histograms, each as the OpenCV
//! call it replaces gives it, to the bit: the peak (`min_max_loc`), the blur (`gaussian_blur`,
//! 3x3, constant border), the scaling to a peak (`normalize` with `NORM_INF`) and the blend
//! (`add_weighted`, in `f64`). Each OpenCV call allocated on every frame (its filter engine, the
//! binding's boxed arguments): some twenty-five a frame.
//!
//! OpenCV runs its filters and its arithmetic in code built for AVX2 with FMA where the
//! processor has both, and its multiply-adds are then fused; elsewhere they are a multiply and
//! an add. Each function here does as OpenCV does on the processor it runs on.

use std::sync::OnceLock;

/// Whether OpenCV's dispatched code fuses its multiply-adds on this processor.
fn fused() -> bool {
    static FUSED: OnceLock<bool> = OnceLock::new();
    *FUSED.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    })
}

/// `a * b + c`, fused or not as OpenCV's vector code makes it here.
#[inline]
fn mul_add(a: f32, b: f32, c: f32, fused: bool) -> f32 {
    if fused { a.mul_add(b, c) } else { a * b + c }
}

/// The greatest value and where it first lies (row-major), as `core::min_max_loc` gives the
/// maximum of a one-channel float image: `None` for no values. A NaN is never the greatest.
pub fn peak(values: &[f32]) -> Option<(f32, usize)> {
    let mut best: Option<(f32, usize)> = None;
    for (i, &v) in values.iter().enumerate() {
        if best.is_none_or(|(b, _)| v > b) && !v.is_nan() {
            best = Some((v, i));
        }
    }
    best
}

/// The 3x3 Gaussian kernel of `sigma` as OpenCV makes it for a float image: the centre and
/// the side weight, worked out in `f64` and rounded to `f32`.
fn gaussian3(sigma: f64) -> (f32, f32) {
    let side = (-1.0 / (2.0 * sigma * sigma)).exp();
    let sum = 1.0 + 2.0 * side;
    ((1.0 / sum) as f32, (side / sum) as f32)
}

/// `src` (`rows` x `cols`, row-major) blurred by a 3x3 Gaussian of `sigma` into `out`, the
/// border constant zero, as `imgproc::gaussian_blur` with `BORDER_CONSTANT` blurs a float
/// image: along the rows (`centre * k0 + (left + right) * k1`), then down the columns
/// (`(above + below) * k1 + centre * k0`), in that order of arithmetic. `rows_pass` holds the
/// pass along the rows.
pub fn blur3(src: &[f32], cols: usize, sigma: f64, rows_pass: &mut Vec<f32>, out: &mut Vec<f32>) {
    let (k0, k1) = gaussian3(sigma);
    let fused = fused();
    rows_pass.clear();
    rows_pass.resize(src.len(), 0.0);
    out.clear();
    out.resize(src.len(), 0.0);
    if cols == 0 {
        return;
    }
    for (row, dst) in src.chunks_exact(cols).zip(rows_pass.chunks_exact_mut(cols)) {
        for x in 0..cols {
            let left = if x > 0 { row[x - 1] } else { 0.0 };
            let right = if x + 1 < cols { row[x + 1] } else { 0.0 };
            dst[x] = mul_add(row[x], k0, (left + right) * k1, fused);
        }
    }
    let rows = src.len() / cols;
    for y in 0..rows {
        let row = |r: usize| &rows_pass[r * cols..(r + 1) * cols];
        let here = row(y);
        let above = (y > 0).then(|| row(y - 1));
        let below = (y + 1 < rows).then(|| row(y + 1));
        let dst = &mut out[y * cols..(y + 1) * cols];
        for x in 0..cols {
            let outer = above.map_or(0.0, |r| r[x]) + below.map_or(0.0, |r| r[x]);
            dst[x] = mul_add(outer, k1, mul_add(here[x], k0, 0.0, fused), fused);
        }
    }
}

/// `src` scaled so that its greatest magnitude is `alpha` into `out`, as `core::normalize`
/// with `NORM_INF` does it: the factor `alpha / max |v|` worked out in `f64` (zero when the
/// greatest is not above `f64::EPSILON`) and rounded to `f32`, each value multiplied by it.
pub fn scale_to_peak(src: &[f32], alpha: f64, out: &mut Vec<f32>) {
    let norm = src.iter().fold(0.0f32, |m, &v| m.max(v.abs()));
    let norm = f64::from(norm);
    let factor = if norm > f64::EPSILON {
        alpha / norm
    } else {
        0.0
    } as f32;
    out.clear();
    out.extend(src.iter().map(|&v| v * factor));
}

/// `a * alpha + b * beta` into `out`, as `core::add_weighted` with a zero `gamma` and a float
/// result works it out: in `f64`, rounded to `f32` at the end.
pub fn add_weighted(a: &[f32], alpha: f64, b: &[f32], beta: f64, out: &mut Vec<f32>) {
    out.clear();
    out.extend(
        a.iter()
            .zip(b)
            .map(|(&a, &b)| (f64::from(a) * alpha + f64::from(b) * beta) as f32),
    );
}

/// The Bhattacharyya distance between two histograms of one size, as
/// `imgproc::compare_hist` with `HISTCMP_BHATTACHARYYA` works it out: in `f64`, the sums of
/// each four bins added in two lanes (bins 0 and 2 of the four in one, 1 and 3 in the other;
/// OpenCV's 128-bit vector code), the lanes added, then the bins left over one by one; `0`
/// the same, `1` disjoint.
pub fn bhattacharyya(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().min(b.len());
    let (mut sa, mut sb, mut sr) = ([0.0f64; 2], [0.0f64; 2], [0.0f64; 2]);
    let quads = n / 4 * 4;
    for j in (0..quads).step_by(4) {
        for half in [0, 2] {
            for lane in 0..2 {
                let (x, y) = (f64::from(a[j + half + lane]), f64::from(b[j + half + lane]));
                sa[lane] += x;
                sb[lane] += y;
                sr[lane] += (x * y).sqrt();
            }
        }
    }
    let (mut s1, mut s2, mut result) = (sa[0] + sa[1], sb[0] + sb[1], sr[0] + sr[1]);
    for j in quads..n {
        let (x, y) = (f64::from(a[j]), f64::from(b[j]));
        result += (x * y).sqrt();
        s1 += x;
        s2 += y;
    }
    s1 *= s2;
    let s1 = if s1.abs() > f64::from(f32::EPSILON) {
        1.0 / s1.sqrt()
    } else {
        1.0
    };
    (1.0 - result * s1).max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{self, Mat, MatTraitConstManual, MatTraitManual, Point};
    use opencv::imgproc;
    use rand::{Rng, SeedableRng};

    use crate::hs::{HUE_BINS, SAT_BINS};

    /// A seeded histogram of the colour model's size, as its bins look: mostly empty, a peak
    /// (ties some seeds), counts scaled to 0..1.
    fn histogram(seed: u64) -> Mat {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut m = Mat::new_rows_cols_with_default(
            HUE_BINS as i32,
            SAT_BINS as i32,
            core::CV_32FC1,
            core::Scalar::all(0.0),
        )
        .unwrap();
        let fill = rng.gen_range(0.02..1.0);
        let counts = seed.is_multiple_of(2);
        for v in m.data_typed_mut::<f32>().unwrap() {
            if rng.gen_bool(fill) {
                *v = if counts {
                    rng.gen_range(0..40) as f32
                } else {
                    rng.r#gen::<f32>() / 7.0
                };
            }
        }
        m
    }

    fn values(m: &Mat) -> Vec<f32> {
        m.data_typed::<f32>().unwrap().to_vec()
    }

    #[test]
    fn the_peak_is_min_max_locs_first_maximum() {
        for seed in 0..200 {
            let h = histogram(seed);
            let (mut max, mut at) = (0.0, Point::default());
            core::min_max_loc(
                &h,
                None,
                Some(&mut max),
                None,
                Some(&mut at),
                &core::no_array(),
            )
            .unwrap();
            let (peak, i) = peak(&values(&h)).unwrap();
            assert_eq!(f64::from(peak), max, "seed {seed}");
            assert_eq!(i, at.y as usize * SAT_BINS + at.x as usize, "seed {seed}");
        }
        assert_eq!(peak(&[1.0, 3.0, 3.0, f32::NAN]), Some((3.0, 1)));
        assert_eq!(peak(&[]), None);
    }

    #[test]
    fn the_blur_is_opencvs_to_the_bit() {
        let (mut rows_pass, mut out) = (Vec::new(), Vec::new());
        for seed in 0..200 {
            let h = histogram(seed);
            for sigma in [0.6, 1.1] {
                let mut want = Mat::default();
                imgproc::gaussian_blur(
                    &h,
                    &mut want,
                    core::Size::new(3, 3),
                    sigma,
                    0.0,
                    core::BORDER_CONSTANT,
                )
                .unwrap();
                blur3(&values(&h), SAT_BINS, sigma, &mut rows_pass, &mut out);
                let want = values(&want);
                let differ = out
                    .iter()
                    .zip(&want)
                    .filter(|(a, b)| a.to_bits() != b.to_bits())
                    .count();
                assert_eq!(
                    differ, 0,
                    "seed {seed}, sigma {sigma}: {differ} bins differ"
                );
            }
        }
    }

    #[test]
    fn scaling_to_a_peak_and_blending_are_opencvs_to_the_bit() {
        let mut out = Vec::new();
        for seed in 0..200 {
            let (a, b) = (histogram(seed), histogram(seed + 1000));
            let mut want = Mat::default();
            core::normalize(
                &a,
                &mut want,
                255.0,
                0.0,
                core::NORM_INF,
                -1,
                &core::no_array(),
            )
            .unwrap();
            scale_to_peak(&values(&a), 255.0, &mut out);
            assert_eq!(bits(&out), bits(&values(&want)), "normalize, seed {seed}");
            let rate = [0.02, 0.05, 0.3][seed as usize % 3];
            core::add_weighted(
                &a,
                1.0 - rate,
                &b,
                255.0 * rate,
                0.0,
                &mut want,
                core::CV_32F,
            )
            .unwrap();
            add_weighted(&values(&a), 1.0 - rate, &values(&b), 255.0 * rate, &mut out);
            assert_eq!(
                bits(&out),
                bits(&values(&want)),
                "add_weighted, seed {seed}"
            );
        }
        // Nothing to scale: zeros, as OpenCV gives.
        scale_to_peak(&[0.0; 4], 1.0, &mut out);
        assert_eq!(out, [0.0; 4]);
    }

    #[test]
    fn the_bhattacharyya_distance_is_compare_hists_to_the_bit() {
        let mut compared = 0;
        for seed in 0..300 {
            // The cut test's coarse histograms, and sizes with bins left over past the fours.
            let (rows, cols) = [(16, 8), (6, 5), (3, 7)][seed as usize % 3];
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut pair = [Mat::default(), Mat::default()];
            for m in &mut pair {
                *m = Mat::new_rows_cols_with_default(
                    rows,
                    cols,
                    core::CV_32FC1,
                    core::Scalar::all(0.0),
                )
                .unwrap();
                for v in m.data_typed_mut::<f32>().unwrap() {
                    if rng.gen_bool(0.7) {
                        *v = rng.gen_range(0..5000) as f32;
                    }
                }
            }
            let want =
                imgproc::compare_hist(&pair[0], &pair[1], imgproc::HISTCMP_BHATTACHARYYA).unwrap();
            let got = bhattacharyya(&values(&pair[0]), &values(&pair[1]));
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "seed {seed}: {got} against {want}"
            );
            compared += 1;
        }
        assert_eq!(compared, 300);
        assert_eq!(
            bhattacharyya(&[1.0, 2.0, 3.0, 4.0, 5.0], &[1.0, 2.0, 3.0, 4.0, 5.0]),
            0.0
        );
        assert_eq!(bhattacharyya(&[1.0, 0.0], &[0.0, 1.0]), 1.0);
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }
}
