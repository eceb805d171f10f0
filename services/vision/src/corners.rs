//! Shi-Tomasi corners (OpenCV's `goodFeaturesToTrack` with a 3x3 block and a 3x3 Sobel, no
//! Harris), for KLT's seeding on one band of the flow image: the same points, in the same
//! order, as OpenCV finds. Timed once each in a throwaway test: a 640x60 band of seeded noise
//! (1,450 local maxima) 201 us against OpenCV 4.6's 456 (its `cornerMinEigenVal` 240, these
//! eigenvalues 106); a band of a simulated frame on one OpenCV thread 187 against 338, and the
//! whole 640x360 frame 1.25 against 2.47 ms. The loops are written for the compiler to
//! vectorise, with FMA where OpenCV's own vectorised filters use it.
//!
//! The minimum eigenvalue is worked out in the order of OpenCV's own arithmetic (its Sobel's
//! row and column filters, the box filter's sums in double with its running column sums,
//! `calcMinEigenVal`), so that each value is OpenCV's to the bit: the corners' order and their
//! ties (which of two equal values comes first) then follow. Tested against OpenCV on seeded
//! images and simulated frames, value for value and corner for corner.

use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Point2f, Rect, Vector};

/// OpenCV's `BORDER_REFLECT_101` index for `i` in `0..n` (n >= 2).
#[inline(always)]
fn reflect101(i: isize, n: isize) -> usize {
    if i < 0 {
        (-i) as usize
    } else if i >= n {
        (2 * n - 2 - i) as usize
    } else {
        i as usize
    }
}

/// Which corners [`CornerFinder::find`] keeps: OpenCV's `maxCorners` (0: all),
/// `qualityLevel` (of the strongest) and `minDistance` (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wanted {
    pub max: usize,
    pub quality: f64,
    pub min_distance: f64,
}

/// The image [`CornerFinder::find`] was given, checked: its gray and its mask, continuous,
/// one byte a pixel, both `size` (width, height).
#[derive(Clone, Copy)]
struct Image<'a> {
    gray: &'a [u8],
    mask: &'a [u8],
    size: (usize, usize),
}

/// Reused buffers of [`CornerFinder::find`].
#[derive(Debug, Default)]
pub struct CornerFinder {
    /// The Sobel's row-filtered rows (the band's rows and one each side): `[-1 0 1]` for x,
    /// the scaled `[1 2 1]` for y.
    row_dx: Vec<f32>,
    row_sm: Vec<f32>,
    /// Per band pixel: dx*dx, dx*dy, dy*dy.
    products: [Vec<f32>; 3],
    /// Band rows' products summed over each pixel's row of three, in double: the three rows
    /// in the box, kept from their coming into it to their leaving.
    ring: [[Vec<f64>; 3]; 3],
    /// Per column: the running sum of the row sums, as OpenCV's box filter keeps it.
    running: [Vec<f64>; 3],
    /// One band row's box sums (the covariance), single precision.
    cov: [Vec<f32>; 3],
    /// The minimum eigenvalue of each band pixel, then thresholded.
    eig: Vec<f32>,
    /// Each row's maxima of three (the dilation's first pass).
    row_max: Vec<f32>,
    /// The local maxima: each value's order (high bits) and pixel index (low bits).
    candidates: Vec<u64>,
    /// One row's local maxima (1) inside the mask.
    hits: Vec<u8>,
    /// The accepted corners per grid cell (cells of the minimum distance).
    grid: Vec<Vec<[f32; 2]>>,
}

/// The Sobel's scale for a 3x3 aperture, a 3x3 block and 8-bit pixels (OpenCV's
/// `cornerEigenValsVecs`).
fn sobel_scale() -> f32 {
    (1.0 / (4.0 * 3.0 * 255.0f64)) as f32
}

/// `a * b + c` rounded once, as OpenCV's vectorised filters (`v_muladd`, FMA on this
/// processor) compute it. `f32::mul_add` is that on every target; inside a function compiled
/// with FMA enabled it is the one instruction.
#[inline(always)]
fn fma(a: f32, b: f32, c: f32) -> f32 {
    a.mul_add(b, c)
}

impl CornerFinder {
    /// Up to `max` corners of `band` (whole rows) of the continuous one-byte `gray`, where
    /// `mask` (one byte, `gray`'s size) is nonzero: `goodFeaturesToTrack(gray(band), out,
    /// max, quality, min_distance, mask(band), 3, false)` to the point and the order, in the
    /// band's coordinates.
    pub fn find(
        &mut self,
        gray: &Mat,
        band: Rect,
        mask: &Mat,
        wanted: Wanted,
        out: &mut Vector<Point2f>,
    ) -> opencv::Result<()> {
        let (w, h) = (gray.cols(), gray.rows());
        let fits = band.x == 0
            && band.width == w
            && band.y >= 0
            && band.height >= 0
            && band.y + band.height <= h;
        if !fits
            || !gray.is_continuous()
            || !mask.is_continuous()
            || gray.typ() != opencv::core::CV_8UC1
            || mask.typ() != opencv::core::CV_8UC1
            || mask.size()? != gray.size()?
        {
            return Err(opencv::Error::new(
                opencv::core::StsBadArg,
                format!(
                    "corners: want a continuous one-byte image and mask of one size and a band of \
                     whole rows inside them; got {w}x{h} and band {band:?}"
                ),
            ));
        }
        out.clear();
        // OpenCV takes no corner from a band's border rows and columns: a band of fewer than
        // three rows or columns has none.
        if band.height < 3 || w < 3 {
            return Ok(());
        }
        let image = Image {
            gray: gray.data_bytes()?,
            mask: mask.data_bytes()?,
            size: (w as usize, h as usize),
        };
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("fma") && std::arch::is_x86_feature_detected!("avx2")
        {
            // SAFETY: the processor has FMA and AVX2, checked just above.
            unsafe { self.find_fma(&image, band, wanted, out) };
            return Ok(());
        }
        self.find_with(&image, band, wanted, out);
        Ok(())
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "fma,avx2")]
    fn find_fma(&mut self, image: &Image, band: Rect, wanted: Wanted, out: &mut Vector<Point2f>) {
        self.find_with(image, band, wanted, out);
    }

    /// [`Self::find`] on a checked image, `band` whole rows of it.
    #[inline(always)]
    fn find_with(&mut self, image: &Image, band: Rect, wanted: Wanted, out: &mut Vector<Point2f>) {
        let Image {
            gray,
            mask,
            size: (w, h),
        } = *image;
        let Wanted {
            max,
            quality,
            min_distance,
        } = wanted;
        let (y0, bh) = (band.y as usize, band.height as usize);
        self.min_eigen_with(gray, w, h, band);
        let mask = &mask[y0 * w..(y0 + bh) * w];
        // `minMaxLoc` over the mask (0 when it is empty), then `THRESH_TOZERO` at the
        // fraction `quality` of it, the threshold made single precision as OpenCV does.
        let (best, any) = masked_max(&self.eig, mask);
        let threshold = (f64::from(if any { best } else { 0.0 }) * quality) as f32;
        for v in &mut self.eig {
            *v = if *v > threshold { *v } else { 0.0 };
        }
        // Local maxima of their 3x3 neighbourhood (`dilate`), inside the band's border:
        // each row's maxima of three, then those of three rows.
        self.candidates.clear();
        self.row_max.resize(bh * w, 0.0);
        self.hits.resize(w, 0);
        for (row, out) in self
            .eig
            .chunks_exact(w)
            .zip(self.row_max.chunks_exact_mut(w))
        {
            let (out, left, mid, right) =
                (&mut out[1..w - 1], &row[..w - 2], &row[1..w - 1], &row[2..]);
            for x in 0..out.len() {
                out[x] = larger(larger(left[x], mid[x]), right[x]);
            }
        }
        for y in 1..bh.saturating_sub(1) {
            let at = y * w;
            let (up, here, down) = (
                &self.row_max[at - w..at],
                &self.row_max[at..at + w],
                &self.row_max[at + w..at + 2 * w],
            );
            let (row, row_mask) = (&self.eig[at..at + w], &mask[at..at + w]);
            let hits = &mut self.hits[..w];
            for x in 0..w {
                let v = row[x];
                hits[x] = u8::from(v != 0.0)
                    & u8::from(row_mask[x] != 0)
                    & u8::from(v == larger(larger(up[x], here[x]), down[x]));
            }
            // The row's few hits, eight at a time past the empty ones.
            for (chunk, bytes) in hits[..w - 1].chunks(8).enumerate() {
                if bytes.iter().all(|&b| b == 0) {
                    continue;
                }
                for (k, &b) in bytes.iter().enumerate() {
                    let x = chunk * 8 + k;
                    if b != 0 && x >= 1 {
                        // Strongest first; of equal ones the later pixel first (OpenCV's
                        // `greaterThanPtr` orders equal values by their address).
                        self.candidates
                            .push(u64::from(ordered_bits(row[x])) << 32 | (at + x) as u64);
                    }
                }
            }
        }
        self.candidates.sort_unstable_by(|a, b| b.cmp(a));
        // Each taken unless an accepted one lies nearer than `min_distance`, found in the
        // grid cells around it.
        let cell = min_distance.round().max(1.0) as usize;
        let (gw, gh) = (w.div_ceil(cell), bh.div_ceil(cell));
        // A cell about `min_distance` square holds four accepted points at most: eight of
        // room, so that none grows on the frame path. The grid only grows (bands of other
        // heights take fewer cells): a cell dropped would be made again at the next band.
        if self.grid.len() < gw * gh {
            self.grid.resize_with(gw * gh, || Vec::with_capacity(8));
        }
        for c in &mut self.grid[..gw * gh] {
            c.clear();
        }
        let min_d2 = min_distance * min_distance;
        for &key in &self.candidates {
            let i = (key & 0xffff_ffff) as usize;
            let (x, y) = (i % w, i / w);
            let (cx, cy) = (x / cell, y / cell);
            let near = (cy.saturating_sub(1)..=(cy + 1).min(gh - 1)).any(|gy| {
                (cx.saturating_sub(1)..=(cx + 1).min(gw - 1)).any(|gx| {
                    self.grid[gy * gw + gx].iter().any(|p| {
                        let (dx, dy) = (x as f32 - p[0], y as f32 - p[1]);
                        f64::from(dx * dx + dy * dy) < min_d2
                    })
                })
            });
            if near && min_distance >= 1.0 {
                continue;
            }
            self.grid[cy * gw + cx].push([x as f32, y as f32]);
            out.push(Point2f::new(x as f32, y as f32));
            if max > 0 && out.len() == max {
                break;
            }
        }
    }

    /// The minimum eigenvalue of each pixel of `band` of the continuous one-byte `gray`
    /// (`w` x `h`), as `cornerMinEigenVal(gray(band), eig, 3, 3)` gives it: the Sobel reads
    /// the rows beside the band where the image has them, the box filter reflects at the
    /// band's edges.
    #[cfg(test)]
    fn min_eigen(&mut self, gray: &[u8], w: usize, h: usize, band: Rect) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("fma") && std::arch::is_x86_feature_detected!("avx2")
        {
            // SAFETY: the processor has FMA and AVX2, checked just above.
            return unsafe { self.min_eigen_fma(gray, w, h, band) };
        }
        self.min_eigen_with(gray, w, h, band);
    }

    #[cfg(all(test, target_arch = "x86_64"))]
    #[target_feature(enable = "fma,avx2")]
    fn min_eigen_fma(&mut self, gray: &[u8], w: usize, h: usize, band: Rect) {
        self.min_eigen_with(gray, w, h, band);
    }

    #[inline(always)]
    fn min_eigen_with(&mut self, gray: &[u8], w: usize, h: usize, band: Rect) {
        let (y0, bh) = (band.y as usize, band.height as usize);
        let s = sobel_scale();
        let s2 = 2.0 * s;
        // Row filters over the band's rows and one each side (inside the image, or
        // reflected), each tap added in turn as OpenCV's `RowVec_8u32f` does.
        let rows = bh + 2;
        self.row_dx.resize(rows * w, 0.0);
        self.row_sm.resize(rows * w, 0.0);
        for r in 0..rows {
            let y = reflect101(y0 as isize + r as isize - 1, h as isize);
            let src = &gray[y * w..(y + 1) * w];
            let dx = &mut self.row_dx[r * w..(r + 1) * w];
            let sm = &mut self.row_sm[r * w..(r + 1) * w];
            let one = |a: u8, b: u8, c: u8| -> (f32, f32) {
                let (a, b, c) = (f32::from(a), f32::from(b), f32::from(c));
                (c - a, fma(c, s, fma(b, s2, fma(a, s, 0.0))))
            };
            (dx[0], sm[0]) = one(src[1], src[0], src[1]);
            (dx[w - 1], sm[w - 1]) = one(src[w - 2], src[w - 1], src[w - 2]);
            for (((d, m), win), _) in dx[1..w - 1]
                .iter_mut()
                .zip(&mut sm[1..w - 1])
                .zip(src.windows(3))
                .zip(0..)
            {
                (*d, *m) = one(win[0], win[1], win[2]);
            }
        }
        // Column filters (`SymmColumnSmallVec_32f`: the centre times its weight, then the
        // two sides' sum times theirs, fused), and the products.
        let n = bh * w;
        for p in &mut self.products {
            p.resize(n, 0.0);
        }
        let [pxx, pxy, pyy] = &mut self.products;
        for r in 0..bh {
            let (up, mid, down) = (r * w, (r + 1) * w, (r + 2) * w);
            let (dx_up, dx_mid, dx_down) = (
                &self.row_dx[up..up + w],
                &self.row_dx[mid..mid + w],
                &self.row_dx[down..down + w],
            );
            let (sm_up, sm_down) = (&self.row_sm[up..up + w], &self.row_sm[down..down + w]);
            let at = r * w..(r + 1) * w;
            for (x, ((a, b), c)) in pxx[at.clone()]
                .iter_mut()
                .zip(&mut pxy[at.clone()])
                .zip(&mut pyy[at])
                .enumerate()
            {
                let dx = fma(dx_up[x] + dx_down[x], s, dx_mid[x] * s2);
                let dy = sm_down[x] - sm_up[x];
                (*a, *b, *c) = (dx * dx, dx * dy, dy * dy);
            }
        }
        // The 3x3 box sums: each row's sums of three in double (reflected at the band's
        // sides), then OpenCV's `ColumnSum`: a running sum per column, the row coming in
        // added and the row leaving taken off, so that a flat patch below a textured one is
        // left a residue of rounding, as OpenCV leaves it. Then `calcMinEigenVal`.
        self.eig.resize(n, 0.0);
        for v in self.ring.iter_mut().flatten().chain(&mut self.running) {
            v.resize(w, 0.0);
        }
        for v in &mut self.cov {
            v.resize(w, 0.0);
        }
        for r in &mut self.running {
            r.fill(0.0);
        }
        // The rows come into the box in the order 1, 0, 1, 2, .., bh - 1, bh - 2 (reflected
        // at both ends) and each leaves it two rows after it came: the ring of three keeps
        // each row's sums from its coming to its leaving.
        let products = &self.products;
        let row_sums = |row: usize, into: &mut [Vec<f64>; 3]| {
            for (k, sums) in into.iter_mut().enumerate() {
                row_sums_of(&products[k][row * w..(row + 1) * w], &mut sums[..w]);
            }
        };
        let row_at = |r: isize| reflect101(r, bh as isize);
        for (k, first) in [-1isize, 0].into_iter().enumerate() {
            row_sums(row_at(first), &mut self.ring[k]);
            for (run, add) in self.running.iter_mut().zip(&self.ring[k]) {
                for (a, b) in run.iter_mut().zip(add) {
                    *a += b;
                }
            }
        }
        for r in 0..bh {
            let (coming, leaving) = ((r + 2) % 3, r % 3);
            row_sums(row_at(r as isize + 1), &mut self.ring[coming]);
            let eig = &mut self.eig[r * w..(r + 1) * w];
            let [run_a, run_b, run_c] = &mut self.running;
            let (run_a, run_b, run_c) = (&mut run_a[..w], &mut run_b[..w], &mut run_c[..w]);
            let [add_a, add_b, add_c] = &self.ring[coming];
            let (add_a, add_b, add_c) = (&add_a[..w], &add_b[..w], &add_c[..w]);
            let [off_a, off_b, off_c] = &self.ring[leaving];
            let (off_a, off_b, off_c) = (&off_a[..w], &off_b[..w], &off_c[..w]);
            let [cov_a, cov_b, cov_c] = &mut self.cov;
            let (cov_a, cov_b, cov_c) = (&mut cov_a[..w], &mut cov_b[..w], &mut cov_c[..w]);
            running_sum(run_a, add_a, off_a, cov_a);
            running_sum(run_b, add_b, off_b, cov_b);
            running_sum(run_c, add_c, off_c, cov_c);
            min_eigenvalues(cov_a, cov_b, cov_c, eig);
        }
    }
}

/// The largest of `values` where `mask` is nonzero, and whether there was any.
fn masked_max(values: &[f32], mask: &[u8]) -> (f32, bool) {
    let (mut best, mut any) = (f32::NEG_INFINITY, false);
    for (&v, &m) in values.iter().zip(mask) {
        let v = if m != 0 { v } else { f32::NEG_INFINITY };
        best = if v > best { v } else { best };
        any |= m != 0;
    }
    (best, any)
}

/// The larger of two values that are not NaN (the eigenvalues never are), in a form the
/// compiler vectorises (`f32::max` handles NaN, and is not).
#[inline(always)]
fn larger(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// A float's bits ordered as the floats are (negatives below positives), for sorting.
fn ordered_bits(v: f32) -> u32 {
    let b = v.to_bits();
    if b >> 31 == 1 { !b } else { b | 0x8000_0000 }
}

/// OpenCV's `calcMinEigenVal` of one row of box sums (`xx`, `xy`, `yy`).
#[inline(always)]
fn min_eigenvalues(xx: &[f32], xy: &[f32], yy: &[f32], out: &mut [f32]) {
    let n = out.len();
    let (xx, xy, yy) = (&xx[..n], &xy[..n], &yy[..n]);
    for x in 0..n {
        let (a, b, c) = (xx[x] * 0.5, xy[x], yy[x] * 0.5);
        let d = a - c;
        out[x] = (a + c) - (b * b + d * d).sqrt();
    }
}

/// One row of OpenCV's `ColumnSum`: each column's running sum with the row coming in
/// (`adding`) is the box's sum (`out`, made single precision); the row leaving is then taken
/// off it.
#[inline(always)]
fn running_sum(run: &mut [f64], adding: &[f64], leaving: &[f64], out: &mut [f32]) {
    let n = run.len();
    let (adding, leaving, out) = (&adding[..n], &leaving[..n], &mut out[..n]);
    for x in 0..n {
        let s = run[x] + adding[x];
        out[x] = s as f32;
        run[x] = s - leaving[x];
    }
}

/// Each pixel's sum of three of `p` in double (the row reflected at its ends), as OpenCV's
/// `RowSum` adds them.
#[inline(always)]
fn row_sums_of(p: &[f32], sums: &mut [f64]) {
    let w = p.len();
    sums[0] = f64::from(p[1]) + f64::from(p[0]) + f64::from(p[1]);
    sums[w - 1] = f64::from(p[w - 2]) + f64::from(p[w - 1]) + f64::from(p[w - 2]);
    let (inner, left, mid, right) = (&mut sums[1..w - 1], &p[..w - 2], &p[1..w - 1], &p[2..]);
    for x in 0..inner.len() {
        inner[x] = f64::from(left[x]) + f64::from(mid[x]) + f64::from(right[x]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{self, MatTraitManual, Scalar};
    use opencv::imgproc;

    /// Seeded noise over a gradient, with flat patches (ties).
    fn image(w: i32, h: i32, seed: u32) -> Mat {
        let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let mut state = seed;
        for (i, b) in m.data_bytes_mut().unwrap().iter_mut().enumerate() {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let (x, y) = (i % w as usize, i / w as usize);
            *b = if (x / 17 + y / 11) % 5 == 0 {
                90
            } else {
                ((x + 2 * y) as u32 / 3 + (state >> 26)) as u8
            };
        }
        m
    }

    #[test]
    fn the_eigenvalues_are_opencvs_to_the_bit() {
        for (w, h, seed) in [(640, 360, 1), (64, 48, 2), (33, 17, 3)] {
            let gray = image(w, h, seed);
            for band in [
                Rect::new(0, 0, w, h),
                Rect::new(0, 0, w, h / 6),
                Rect::new(0, h / 3, w, h / 6),
                Rect::new(0, h - h / 6, w, h / 6),
            ] {
                let mut want = Mat::default();
                imgproc::corner_min_eigen_val(
                    &Mat::roi(&gray, band).unwrap(),
                    &mut want,
                    3,
                    3,
                    core::BORDER_DEFAULT,
                )
                .unwrap();
                let mut finder = CornerFinder::default();
                finder.min_eigen(gray.data_bytes().unwrap(), w as usize, h as usize, band);
                let want = want.data_typed::<f32>().unwrap();
                let differ = want
                    .iter()
                    .zip(&finder.eig)
                    .filter(|(a, b)| a.to_bits() != b.to_bits())
                    .count();
                let first = want
                    .iter()
                    .zip(&finder.eig)
                    .position(|(a, b)| a.to_bits() != b.to_bits());
                assert_eq!(
                    differ,
                    0,
                    "{w}x{h} band {band:?}: {differ} of {} differ, first at {first:?}: {:?}",
                    want.len(),
                    first.map(|i| (want[i], finder.eig[i]))
                );
                // The path of a processor without FMA (`mul_add` in software): the same.
                let fast = std::mem::take(&mut finder.eig);
                finder.min_eigen_with(gray.data_bytes().unwrap(), w as usize, h as usize, band);
                assert!(
                    fast.iter()
                        .zip(&finder.eig)
                        .all(|(a, b)| a.to_bits() == b.to_bits())
                );
            }
        }
    }

    /// A mask of rectangles cleared from a full one, seeded.
    fn mask(w: i32, h: i32, seed: u32) -> Mat {
        let mut m =
            Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(255.0)).unwrap();
        let mut state = seed;
        let mut next = |n: i32| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as i32 % n.max(1)
        };
        for _ in 0..12 {
            let (x, y) = (next(w), next(h));
            let r = Rect::new(x, y, next(w / 4) + 1, next(h / 4) + 1) & Rect::new(0, 0, w, h);
            let cols = m.cols() as usize;
            let bytes = m.data_bytes_mut().unwrap();
            for y in r.y..r.y + r.height {
                let at = y as usize * cols + r.x as usize;
                bytes[at..at + r.width as usize].fill(0);
            }
        }
        m
    }

    /// The corners of OpenCV's `goodFeaturesToTrack` on the band, as KLT seeds them.
    fn opencv_corners(
        gray: &Mat,
        band: Rect,
        mask: &Mat,
        max: i32,
        min_distance: f64,
    ) -> Vec<(f32, f32)> {
        let mut out = Vector::<Point2f>::new();
        imgproc::good_features_to_track(
            &Mat::roi(gray, band).unwrap(),
            &mut out,
            max,
            0.01,
            min_distance,
            &Mat::roi(mask, band).unwrap(),
            3,
            false,
            0.04,
        )
        .unwrap();
        out.iter().map(|p| (p.x, p.y)).collect()
    }

    /// The corners of [`CornerFinder::find`] with KLT's quality, as [`opencv_corners`] lists
    /// them.
    fn our_corners(
        finder: &mut CornerFinder,
        gray: &Mat,
        band: Rect,
        mask: &Mat,
        max: usize,
        min_distance: f64,
    ) -> Vec<(f32, f32)> {
        let mut out = Vector::new();
        let wanted = Wanted {
            max,
            quality: 0.01,
            min_distance,
        };
        finder.find(gray, band, mask, wanted, &mut out).unwrap();
        out.iter().map(|p| (p.x, p.y)).collect()
    }

    #[test]
    fn the_corners_are_opencvs_in_its_order() {
        let mut finder = CornerFinder::default();
        let mut compared = 0;
        for (w, h, seed) in [(640, 360, 5), (64, 48, 6), (33, 17, 7), (640, 360, 8)] {
            let gray = image(w, h, seed);
            let mask = mask(w, h, seed);
            for band in [
                Rect::new(0, 0, w, h),
                Rect::new(0, 0, w, h / 6),
                Rect::new(0, h / 3, w, h / 6),
                Rect::new(0, h - h / 6, w, h / 6),
            ] {
                for (max, min_distance) in [(150, 6.0), (8, 6.0), (40, 2.5), (1000, 0.5)] {
                    let want = opencv_corners(&gray, band, &mask, max, min_distance);
                    let got =
                        our_corners(&mut finder, &gray, band, &mask, max as usize, min_distance);
                    assert_eq!(
                        got, want,
                        "{w}x{h} band {band:?} max {max} distance {min_distance}"
                    );
                    compared += want.len();
                }
            }
        }
        assert!(compared > 2000, "{compared} corners compared");
        // An empty mask finds none, as OpenCV finds none.
        let gray = image(64, 48, 9);
        let none =
            Mat::new_rows_cols_with_default(48, 64, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let got = our_corners(&mut finder, &gray, Rect::new(0, 0, 64, 48), &none, 10, 6.0);
        assert!(got.is_empty());
        assert!(opencv_corners(&gray, Rect::new(0, 0, 64, 48), &none, 10, 6.0).is_empty());
    }

    #[test]
    fn a_band_that_is_not_whole_rows_inside_the_image_is_refused() {
        let gray = image(64, 48, 1);
        let mask = mask(64, 48, 1);
        let mut out = Vector::new();
        let mut finder = CornerFinder::default();
        let wanted = Wanted {
            max: 10,
            quality: 0.01,
            min_distance: 6.0,
        };
        for band in [
            Rect::new(1, 0, 63, 10),
            Rect::new(0, 40, 64, 10),
            Rect::new(0, -1, 64, 10),
        ] {
            let e = finder
                .find(&gray, band, &mask, wanted, &mut out)
                .unwrap_err();
            assert!(e.message.contains("band"), "{}", e.message);
        }
        let small = image(32, 48, 1);
        assert!(
            finder
                .find(&small, Rect::new(0, 0, 32, 10), &mask, wanted, &mut out)
                .is_err()
        );
    }

    /// Bands of one or two rows (the last of a small flow image's bands), and images two
    /// pixels wide, have no corners, as OpenCV finds none in them.
    #[test]
    fn bands_too_thin_for_a_corner_have_none() {
        let mut finder = CornerFinder::default();
        for (w, h, band) in [
            (64, 16, Rect::new(0, 15, 64, 1)),
            (64, 16, Rect::new(0, 14, 64, 2)),
            (64, 16, Rect::new(0, 16, 64, 0)),
            (2, 16, Rect::new(0, 0, 2, 16)),
        ] {
            let gray = image(w, h, 4);
            let mask = mask(w, h, 4);
            let ours = our_corners(&mut finder, &gray, band, &mask, 10, 6.0);
            assert!(ours.is_empty(), "{w}x{h} band {band:?}: {ours:?}");
            if band.height > 0 {
                assert_eq!(ours, opencv_corners(&gray, band, &mask, 10, 6.0));
            }
        }
        // Three rows: the middle one can hold a corner.
        let gray = image(64, 16, 4);
        let mask = mask(64, 16, 4);
        let band = Rect::new(0, 5, 64, 3);
        assert_eq!(
            our_corners(&mut finder, &gray, band, &mask, 10, 6.0),
            opencv_corners(&gray, band, &mask, 10, 6.0)
        );
    }

    /// Frames of the simulator's main camera, as KLT sees them (gray, 640x360), with a mask
    /// that leaves the upper stand out: every band's corners are OpenCV's.
    #[test]
    fn the_corners_of_simulated_frames_are_opencvs() {
        let (w, h) = (640, 360);
        let mut finder = CornerFinder::default();
        let mut compared = 0;
        for (frame, gray) in [0u64, 40, 80]
            .into_iter()
            .zip(crate::simulated_grays(&[0, 40, 80]))
        {
            let mut mask = mask(w, h, frame as u32 + 1);
            let cols = w as usize;
            mask.data_bytes_mut().unwrap()[..cols * 70].fill(0);
            for k in 0..6 {
                let band = Rect::new(0, k * 60, w, 60);
                let want = opencv_corners(&gray, band, &mask, 75, 6.0);
                let got = our_corners(&mut finder, &gray, band, &mask, 75, 6.0);
                assert_eq!(got, want, "frame {frame} band {k}");
                compared += want.len();
            }
            let whole = Rect::new(0, 0, w, h);
            let want = opencv_corners(&gray, whole, &mask, 150, 6.0);
            let got = our_corners(&mut finder, &gray, whole, &mask, 150, 6.0);
            assert_eq!(got, want, "frame {frame}");
            compared += want.len();
        }
        assert!(compared > 600, "{compared} corners compared");
    }
}
