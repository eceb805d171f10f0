//! A gray image area-reduced by a whole factor: each pixel the mean of a `factor x factor`
//! block, as OpenCV's `INTER_AREA` makes it. OpenCV's halving has a vectorised path; its other
//! whole factors do not (a 1080p frame divided by three took 2.7 ms where halving took 1.7 ms
//! with the colour conversion). Here the rows are summed first (vectorised by the compiler),
//! then each block's columns.
//!
//! A BGR frame is made gray and reduced in the same pass ([`AreaMean::reduce_bgr`]), a row at
//! a time, so its gray is never written whole: OpenCV's `BGR2GRAY` to the bit, then the same
//! block means; the same pass picks each block's top-left pixel, the working image that
//! `INTER_NEAREST` decimation by the factor gives.

use opencv::core::{self, Mat, MatTraitConst, MatTraitConstManual, MatTraitManual, Scalar};

/// The largest factor reduced: a block's sum times `2^24 / factor^2` fits a `u32`.
pub const MAX_FACTOR: i32 = 32;

/// The row of column sums, reused between frames.
#[derive(Debug, Default)]
pub struct AreaMean {
    sums: Vec<u16>,
}

impl AreaMean {
    /// Reduces `gray` (8-bit, one channel, continuous) by `factor` into `out` (made anew only
    /// when its size differs). Rows and columns beyond a whole block are left out.
    pub fn reduce(
        &mut self,
        gray: &impl MatTraitConst,
        factor: i32,
        out: &mut Mat,
    ) -> opencv::Result<()> {
        self.reduce_channel(gray, 0, factor, out)
    }

    /// [`Self::reduce`] of one channel of an interleaved 8-bit image (one or two channels:
    /// UYVY's luma is channel 1 of its two), read where it lies.
    pub fn reduce_channel(
        &mut self,
        image: &impl MatTraitConst,
        channel: usize,
        factor: i32,
        out: &mut Mat,
    ) -> opencv::Result<()> {
        self.reduce_top(image, image.rows(), channel, factor, out)
    }

    /// [`Self::reduce_channel`] of the first `rows` rows of `image` alone (an NV12 frame's
    /// luma plane, above its chroma), without a view of them (a `Mat` header, allocated).
    pub fn reduce_top(
        &mut self,
        image: &impl MatTraitConst,
        rows: i32,
        channel: usize,
        factor: i32,
        out: &mut Mat,
    ) -> opencv::Result<()> {
        if !(0..=image.rows()).contains(&rows) {
            return Err(opencv::Error::new(
                core::StsBadArg,
                format!("the first {rows} rows of an image of {}", image.rows()),
            ));
        }
        let channels = image.channels() as usize;
        if image.depth() != core::CV_8U
            || !(1..=2).contains(&channels)
            || channel >= channels
            || !image.is_continuous()
            || !(1..=MAX_FACTOR).contains(&factor)
        {
            return Err(opencv::Error::new(
                core::StsBadArg,
                format!(
                    "area mean wants a continuous 8-bit image of one or two channels, a channel \
                     of it and a factor 1-{MAX_FACTOR}, got type {} (continuous: {}), channel \
                     {channel} and {factor}",
                    image.typ(),
                    image.is_continuous()
                ),
            ));
        }
        let f = factor as usize;
        let (w, h) = (image.cols() / factor, rows / factor);
        crate::hs::ensure(out, h, w, core::CV_8UC1)?;
        if w == 0 || h == 0 {
            return Ok(());
        }
        let data = image.data_bytes()?;
        let stride = image.cols() as usize * channels;
        self.sums.resize(w as usize * f * channels, 0);
        #[cfg(target_arch = "x86_64")]
        if (f, channels) == (3, 1) && std::arch::is_x86_feature_detected!("avx2") {
            let sums = &mut self.sums[..w as usize];
            // SAFETY: the processor has AVX2, checked just above.
            unsafe { avx2::reduce_by_three(data, stride, sums, out.data_bytes_mut()?) };
            return Ok(());
        }
        // `out` is made here, continuous: its rows one after another.
        let out_rows = out.data_bytes_mut()?.chunks_exact_mut(w as usize);
        for (y, out_row) in out_rows.enumerate() {
            sum_rows(&data[y * f * stride..], stride, f, &mut self.sums);
            let sums = &self.sums;
            match (f, channels) {
                (2, 1) => means_narrow::<2, 1>(sums, 0, out_row),
                (3, 1) => means_narrow::<3, 1>(sums, 0, out_row),
                (4, 1) => means_narrow::<4, 1>(sums, 0, out_row),
                (2, 2) => means_narrow::<2, 2>(sums, channel, out_row),
                (3, 2) => means_narrow::<3, 2>(sums, channel, out_row),
                (4, 2) => means_narrow::<4, 2>(sums, channel, out_row),
                _ => means_wide(sums, f, channels, channel, out_row),
            }
        }
        Ok(())
    }

    /// Whether [`Self::reduce_bgr`] runs AVX2 code here. Without it the one pass is slower
    /// than OpenCV's three (resize, gray, area mean): 2.1 ms against 1.25 ms for a 1080p
    /// frame in a throwaway timing loop of 2026-12-23.
    pub fn reduce_bgr_is_vectorised() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx2")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }

    /// A BGR frame (8-bit, continuous) made gray as OpenCV's `COLOR_BGR2GRAY` makes it and
    /// area-reduced by `factor` (2-4) into `gray`, as [`Self::reduce`] reduces that gray;
    /// and each block's top-left pixel into `picked` (BGR), the frame decimated by `factor`
    /// as `resize` with `INTER_NEAREST` decimates it. One pass over the frame; `gray` and
    /// `picked` are made anew only when their size differs. Rows and columns beyond a whole
    /// block are left out.
    pub fn reduce_bgr(
        &mut self,
        frame: &impl MatTraitConst,
        factor: i32,
        gray: &mut Mat,
        picked: &mut Mat,
    ) -> opencv::Result<()> {
        if frame.typ() != core::CV_8UC3 || !frame.is_continuous() || !(2..=4).contains(&factor) {
            return Err(opencv::Error::new(
                core::StsBadArg,
                format!(
                    "the gray area mean of a BGR frame wants a continuous 8-bit image of three \
                     channels and a factor 2-4, got type {} (continuous: {}) and {factor}",
                    frame.typ(),
                    frame.is_continuous()
                ),
            ));
        }
        let f = factor as usize;
        let (w, h) = (frame.cols() / factor, frame.rows() / factor);
        for (out, typ) in [(&mut *gray, core::CV_8UC1), (&mut *picked, core::CV_8UC3)] {
            if out.rows() != h || out.cols() != w || out.typ() != typ {
                *out = Mat::new_rows_cols_with_default(h, w, typ, Scalar::all(0.0))?;
            }
        }
        if w == 0 || h == 0 {
            return Ok(());
        }
        let rows = GrayRows {
            frame: frame.data_bytes()?,
            stride: frame.cols() as usize * 3,
            width: w as usize,
        };
        self.sums.resize(w as usize * f, 0);
        let (gray, picked) = (gray.data_bytes_mut()?, picked.data_bytes_mut()?);
        match f {
            2 => rows.reduce::<2>(&mut self.sums, gray, picked),
            3 => rows.reduce::<3>(&mut self.sums, gray, picked),
            _ => rows.reduce::<4>(&mut self.sums, gray, picked),
        }
        Ok(())
    }
}

/// OpenCV's `COLOR_BGR2GRAY` for 8-bit pixels: BT.601's weights of blue, green and red in
/// 15-bit fixed point, rounded (`0.114, 0.587, 0.299` times `2^15`).
const GRAY_WEIGHTS: [u32; 3] = [3735, 19235, 9798];
const GRAY_SHIFT: u32 = 15;

/// One BGR pixel's gray level, as OpenCV's `COLOR_BGR2GRAY` gives it.
#[inline(always)]
fn gray_of(p: &[u8]) -> u16 {
    weighted(p, GRAY_WEIGHTS, GRAY_SHIFT)
}

/// A triple of bytes' sum by `weights`, rounded to `shift` bits fewer (the first three bytes
/// of `p`; the weighted sum plus the rounding half fits 32 bits).
#[inline(always)]
fn weighted(p: &[u8], [a, b, c]: [u32; 3], shift: u32) -> u16 {
    let half = (1 << shift) >> 1;
    ((u32::from(p[0]) * a + u32::from(p[1]) * b + u32::from(p[2]) * c + half) >> shift) as u16
}

/// A continuous BGR frame's rows (`stride` bytes each) and the reduced image's width.
struct GrayRows<'a> {
    frame: &'a [u8],
    stride: usize,
    width: usize,
}

impl GrayRows<'_> {
    /// The block means of the gray into `gray` and the blocks' top-left pixels into
    /// `picked`; each row's gray by AVX2 instructions where the processor has them (the same
    /// arithmetic, sixteen pixels at a time).
    fn reduce<const F: usize>(&self, sums: &mut [u16], gray: &mut [u8], picked: &mut [u8]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2, checked just above.
            return unsafe { self.reduce_avx2::<F>(sums, gray, picked) };
        }
        self.reduce_with::<F>(sums, gray, picked, add_gray)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn reduce_avx2<const F: usize>(&self, sums: &mut [u16], gray: &mut [u8], picked: &mut [u8]) {
        // The closure runs with this function's AVX2.
        self.reduce_with::<F>(sums, gray, picked, |row, sums| avx2::add_gray(row, sums))
    }

    /// Each output row: its `F` frame rows' gray added up by `add_row`, the blocks' means,
    /// and the first row's blocks' top-left pixels.
    #[inline(always)]
    fn reduce_with<const F: usize>(
        &self,
        sums: &mut [u16],
        gray: &mut [u8],
        picked: &mut [u8],
        add_row: impl Fn(&[u8], &mut [u16]),
    ) {
        let w = self.width;
        let used = w * F * 3;
        for (y, (gray_row, picked_row)) in gray
            .chunks_exact_mut(w)
            .zip(picked.chunks_exact_mut(w * 3))
            .enumerate()
        {
            sums.fill(0);
            for k in 0..F {
                let row = &self.frame[(y * F + k) * self.stride..][..used];
                add_row(row, sums);
                if k == 0 {
                    for (d, block) in picked_row.chunks_exact_mut(3).zip(row.chunks_exact(3 * F)) {
                        d.copy_from_slice(&block[..3]);
                    }
                }
            }
            means_narrow::<F, 1>(sums, 0, gray_row);
        }
    }
}

/// Each BGR pixel's gray of `row` added to its sum.
fn add_gray(row: &[u8], sums: &mut [u16]) {
    for (s, p) in sums.iter_mut().zip(row.chunks_exact(3)) {
        *s += gray_of(p);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{GRAY_SHIFT, GRAY_WEIGHTS, rounded_mean, weighted};

    /// [`super::add_gray`] sixteen pixels at a time.
    #[target_feature(enable = "avx2")]
    pub(super) fn add_gray(row: &[u8], sums: &mut [u16]) {
        add_weighted::<{ GRAY_SHIFT as i32 }>(row, sums, GRAY_WEIGHTS);
    }

    /// [`super::AreaMean::reduce`] by three of a continuous gray image (`stride` bytes a row)
    /// into `out`, `sums` as wide as `out`'s rows: each row's triples of bytes summed sixteen
    /// at a time, three rows into each block's sum, then each block's rounded mean.
    #[target_feature(enable = "avx2")]
    pub(super) fn reduce_by_three(data: &[u8], stride: usize, sums: &mut [u16], out: &mut [u8]) {
        let width = sums.len();
        for (y, out_row) in out.chunks_exact_mut(width).enumerate() {
            sums.fill(0);
            for k in 0..3 {
                add_triples(&data[(y * 3 + k) * stride..][..width * 3], sums);
            }
            for (o, s) in out_row.iter_mut().zip(sums.iter()) {
                *o = rounded_mean::<3>(*s);
            }
        }
    }

    /// Each triple of bytes' sum added to its sum, sixteen at a time.
    #[target_feature(enable = "avx2")]
    pub(super) fn add_triples(row: &[u8], sums: &mut [u16]) {
        add_weighted::<0>(row, sums, [1, 1, 1]);
    }

    /// Each triple of bytes' [`weighted`] sum (`SHIFT` and `weights` as there) added to its
    /// sum, sixteen triples at a time ([`Triples`]); the triples left over take the plain
    /// path.
    #[target_feature(enable = "avx2")]
    fn add_weighted<const SHIFT: i32>(row: &[u8], sums: &mut [u16], weights: [u32; 3]) {
        let triples = Triples::<SHIFT>::new(weights);
        let steps = Triples::<SHIFT>::steps(row, sums.len());
        for i in 0..steps {
            let out = &mut sums[i * 16..i * 16 + 16];
            let sixteen = triples.sixteen(&row[i * 48..]);
            // SAFETY: reads and writes the 16 u16 (32 bytes) of `out`, unaligned allowed.
            unsafe {
                let before = _mm256_loadu_si256(out.as_ptr().cast());
                _mm256_storeu_si256(out.as_mut_ptr().cast(), _mm256_add_epi16(before, sixteen));
            }
        }
        let left = (row.len() / 3).min(sums.len());
        for (s, p) in sums[steps * 16..left]
            .iter_mut()
            .zip(row[steps * 48..].chunks_exact(3))
        {
            *s += weighted(p, weights, SHIFT as u32);
        }
    }

    /// Sixteen triples of bytes' weighted sums at once: each group of four triples (12
    /// bytes) loaded into a 128-bit half, its first and second bytes laid out as 16-bit
    /// pairs and its third beside a 1, so that two multiply-adds by (first, second) and
    /// (third, rounding half) weights give each triple's 32-bit sum; shifted by `SHIFT` and
    /// packed to sixteen 16-bit lanes in order.
    struct Triples<const SHIFT: i32> {
        first_second: __m256i,
        third_half: __m256i,
        one_beside_third: __m256i,
        to_first_second: __m256i,
        to_third: __m256i,
    }

    impl<const SHIFT: i32> Triples<SHIFT> {
        #[target_feature(enable = "avx2")]
        fn new(weights: [u32; 3]) -> Self {
            const { assert!(SHIFT >= 0 && SHIFT <= 15) };
            let [a, b, c] = weights.map(|w| w as i32);
            let half = if SHIFT > 0 { 1 << (SHIFT - 1) } else { 0 };
            const Z: i8 = -128;
            let first_second = _mm_setr_epi8(0, Z, 1, Z, 3, Z, 4, Z, 6, Z, 7, Z, 9, Z, 10, Z);
            let third = _mm_setr_epi8(2, Z, Z, Z, 5, Z, Z, Z, 8, Z, Z, Z, 11, Z, Z, Z);
            Self {
                first_second: _mm256_set1_epi32(a | (b << 16)),
                third_half: _mm256_set1_epi32(c | (half << 16)),
                one_beside_third: _mm256_set1_epi32(1 << 16),
                to_first_second: _mm256_set_m128i(first_second, first_second),
                to_third: _mm256_set_m128i(third, third),
            }
        }

        /// How many sixteens of `row` fit `lanes` outputs: each reads 16 bytes at byte 36
        /// of its 48, 4 past its triples.
        fn steps(row: &[u8], lanes: usize) -> usize {
            (row.len().saturating_sub(4) / 48).min(lanes.min(row.len() / 3) / 16)
        }

        /// The sixteen triples at the start of `bytes` (at least 52 bytes).
        #[target_feature(enable = "avx2")]
        fn sixteen(&self, bytes: &[u8]) -> __m256i {
            let load = |at: usize| -> __m128i {
                let bytes = &bytes[at..at + 16];
                // SAFETY: reads the 16 bytes of `bytes`, unaligned loads allowed.
                unsafe { _mm_loadu_si128(bytes.as_ptr().cast()) }
            };
            let eight = |lo: __m128i, hi: __m128i| -> __m256i {
                let v = _mm256_set_m128i(hi, lo);
                let ab = _mm256_shuffle_epi8(v, self.to_first_second);
                let c1 =
                    _mm256_or_si256(_mm256_shuffle_epi8(v, self.to_third), self.one_beside_third);
                let sum = _mm256_add_epi32(
                    _mm256_madd_epi16(ab, self.first_second),
                    _mm256_madd_epi16(c1, self.third_half),
                );
                _mm256_srli_epi32::<SHIFT>(sum)
            };
            let first = eight(load(0), load(12));
            let second = eight(load(24), load(36));
            // Packed within each half: triples 0-3, 8-11 | 4-7, 12-15; put back in order.
            _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packus_epi32(first, second))
        }
    }
}

/// Each column's sum down the `f` rows starting at `rows` (`stride` apart).
fn sum_rows(rows: &[u8], stride: usize, f: usize, sums: &mut [u16]) {
    let used = sums.len();
    for (s, b) in sums.iter_mut().zip(&rows[..used]) {
        *s = u16::from(*b);
    }
    for k in 1..f {
        for (s, b) in sums.iter_mut().zip(&rows[k * stride..k * stride + used]) {
            *s += u16::from(*b);
        }
    }
}

/// Each block of `F` pixels' column sums (`C` interleaved channels a pixel, `channel` the one
/// read) to its rounded mean by a 16-bit multiply (the high half of `n x ceil(2^16 / F^2)`,
/// `n` the sum plus a half): exact for `F` 2, 3 and 4, where that multiplier's excess times
/// the largest `n` stays under 2^16; unrolled by the compiler.
fn means_narrow<const F: usize, const C: usize>(sums: &[u16], channel: usize, out: &mut [u8]) {
    const { assert!(F >= 2 && F <= 4 && C >= 1) };
    for (o, block) in out.iter_mut().zip(sums.chunks_exact(F * C)) {
        *o = rounded_mean::<F>((0..F).map(|k| block[k * C + channel]).sum());
    }
}

/// A `F x F` block's rounded mean from its sum, by [`means_narrow`]'s multiply.
#[inline(always)]
fn rounded_mean<const F: usize>(sum: u16) -> u8 {
    let m = 65536u32.div_ceil((F * F) as u32);
    (((u32::from(sum) + (F * F / 2) as u32) * m) >> 16) as u8
}

/// Each block of `f` pixels' column sums to its rounded mean, for any factor: a multiply by
/// `2^24 / f^2` and a shift (a block's sum, at most `255 f^2`, times it fits a `u32`; at most
/// `255 f^4 / 2^25` off, 0.008 of a level for `f` = 32).
fn means_wide(sums: &[u16], f: usize, channels: usize, channel: usize, out: &mut [u8]) {
    let m = ((1u64 << 24) as f64 / (f * f) as f64).round() as u32;
    for (o, block) in out.iter_mut().zip(sums.chunks_exact(f * channels)) {
        let sum: u32 = (0..f)
            .map(|k| u32::from(block[k * channels + channel]))
            .sum();
        *o = ((sum * m + (1 << 23)) >> 24) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::MatTrait;
    use opencv::imgproc;

    /// A gray image of seeded noise over a gradient, so that blocks differ.
    fn image(w: i32, h: i32) -> Mat {
        let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let mut state = 12345u32;
        for y in 0..h {
            for (x, px) in m.at_row_mut::<u8>(y).unwrap().iter_mut().enumerate() {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                *px = ((x as u32 * 2 + y as u32 + (state >> 26)) % 256) as u8;
            }
        }
        m
    }

    #[test]
    fn each_pixel_is_within_one_level_of_opencv_inter_area() {
        // Sides every factor divides (OpenCV's area otherwise spreads the remainder).
        let g = image(240, 120);
        for factor in [1, 2, 3, 4, 5, 6, 8] {
            let size = core::Size::new(240 / factor, 120 / factor);
            let mut want = Mat::default();
            imgproc::resize(&g, &mut want, size, 0.0, 0.0, imgproc::INTER_AREA).unwrap();
            let mut got = Mat::default();
            AreaMean::default().reduce(&g, factor, &mut got).unwrap();
            assert_eq!(got.size().unwrap(), size);
            let (a, b) = (got.data_bytes().unwrap(), want.data_bytes().unwrap());
            let worst = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).max().unwrap();
            assert!(worst <= 1, "factor {factor}: {worst} levels apart");
        }
    }

    #[test]
    fn the_narrow_means_are_exact_for_every_block_sum() {
        fn check<const F: usize>() {
            let area = (F * F) as u32;
            for total in 0..=255 * area {
                // A block whose first sum holds it all.
                let mut sums = vec![0u16; F];
                sums[0] = total as u16;
                let mut out = [0u8];
                means_narrow::<F, 1>(&sums, 0, &mut out);
                assert_eq!(
                    u32::from(out[0]),
                    (total + area / 2) / area,
                    "F {F}, sum {total}"
                );
            }
        }
        check::<2>();
        check::<3>();
        check::<4>();
    }

    #[test]
    fn a_block_is_its_mean_and_the_rows_and_columns_past_whole_blocks_are_left_out() {
        // 7x5 by 3: a 2x1 result from the top-left 6x3 pixels; the rest is 255.
        let mut g =
            Mat::new_rows_cols_with_default(5, 7, core::CV_8UC1, Scalar::all(255.0)).unwrap();
        for y in 0..3 {
            for x in 0..6 {
                *g.at_2d_mut::<u8>(y, x).unwrap() =
                    if x < 3 { (10 * (y * 3 + x)) as u8 } else { 7 };
            }
        }
        let mut got = Mat::default();
        AreaMean::default().reduce(&g, 3, &mut got).unwrap();
        // The first block holds 0, 10, ..., 80: mean 40.
        assert_eq!(got.data_bytes().unwrap(), &[40, 7]);
    }

    #[test]
    fn one_channel_of_two_is_reduced_as_that_channel_alone() {
        // UYVY-like: channel 1 the image, channel 0 noise that must not leak in.
        let g = image(240, 120);
        let mut pairs =
            Mat::new_rows_cols_with_default(120, 240, core::CV_8UC2, Scalar::all(0.0)).unwrap();
        for (k, b) in pairs.data_bytes_mut().unwrap().iter_mut().enumerate() {
            *b = if k % 2 == 1 {
                g.data_bytes().unwrap()[k / 2]
            } else {
                (k * 37 % 251) as u8
            };
        }
        for factor in [1, 2, 3, 4, 5] {
            let (mut want, mut got) = (Mat::default(), Mat::default());
            AreaMean::default().reduce(&g, factor, &mut want).unwrap();
            AreaMean::default()
                .reduce_channel(&pairs, 1, factor, &mut got)
                .unwrap();
            assert_eq!(
                got.data_bytes().unwrap(),
                want.data_bytes().unwrap(),
                "factor {factor}"
            );
        }
        assert!(
            AreaMean::default()
                .reduce_channel(&pairs, 2, 2, &mut Mat::default())
                .is_err()
        );
    }

    #[test]
    fn the_top_rows_are_reduced_as_their_view_alone() {
        // NV12-like: the luma's 120 rows above 60 of chroma noise that must not leak in.
        let frame = image(240, 180);
        let luma = Mat::roi(&frame, core::Rect::new(0, 0, 240, 120)).unwrap();
        for factor in [1, 2, 3, 4, 5] {
            let (mut want, mut got) = (Mat::default(), Mat::default());
            AreaMean::default()
                .reduce(&luma.try_clone().unwrap(), factor, &mut want)
                .unwrap();
            AreaMean::default()
                .reduce_top(&frame, 120, 0, factor, &mut got)
                .unwrap();
            assert_eq!(got.rows(), 120 / factor, "factor {factor}");
            assert_eq!(
                got.data_bytes().unwrap(),
                want.data_bytes().unwrap(),
                "factor {factor}"
            );
        }
        for rows in [-1, 181, i32::MAX] {
            let err = AreaMean::default()
                .reduce_top(&frame, rows, 0, 3, &mut Mat::default())
                .unwrap_err();
            assert!(err.message.contains("rows"), "{}", err.message);
        }
    }

    /// A BGR image of seeded noise over gradients, each channel its own.
    fn colour_image(w: i32, h: i32) -> Mat {
        let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        let mut state = 54321u32;
        for (k, b) in m.data_bytes_mut().unwrap().iter_mut().enumerate() {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let (x, y) = ((k / 3) as u32 % w as u32, (k / 3) as u32 / w as u32);
            *b = ((x * (k as u32 % 3 + 1) + 2 * y + (state >> 25)) % 256) as u8;
        }
        m
    }

    #[test]
    fn every_colour_is_made_gray_as_opencv_makes_it() {
        let mut colours =
            Mat::new_rows_cols_with_default(1, 4096, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        let mut want = Mat::default();
        for first in (0..1u32 << 24).step_by(4096) {
            for (i, p) in colours
                .data_bytes_mut()
                .unwrap()
                .chunks_exact_mut(3)
                .enumerate()
            {
                p.copy_from_slice(&(first + i as u32).to_le_bytes()[..3]);
            }
            imgproc::cvt_color(&colours, &mut want, imgproc::COLOR_BGR2GRAY, 0).unwrap();
            let got = colours.data_bytes().unwrap().chunks_exact(3).map(gray_of);
            for (i, (g, w)) in got.zip(want.data_bytes().unwrap()).enumerate() {
                assert_eq!(g, u16::from(*w), "colour {:06x}", first + i as u32);
            }
            // The AVX2 code too, on rows of every length from 0 to 64 pixels and the whole.
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                let bytes = colours.data_bytes().unwrap();
                for pixels in (0..=64).chain([4096]) {
                    let mut sums = vec![7u16; pixels];
                    // SAFETY: the processor has AVX2, checked just above.
                    unsafe { avx2::add_gray(&bytes[..pixels * 3], &mut sums) };
                    for (i, (g, w)) in sums.iter().zip(want.data_bytes().unwrap()).enumerate() {
                        assert_eq!(
                            *g,
                            u16::from(*w) + 7,
                            "colour {:06x} of {pixels}",
                            first + i as u32
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn by_three_each_pixel_is_its_blocks_rounded_mean_at_every_width() {
        for (w, h) in (1..=70).map(|w| (w, 7)).chain([(1920, 9), (641, 6)]) {
            let g = image(w, h);
            let mut got = Mat::default();
            AreaMean::default().reduce(&g, 3, &mut got).unwrap();
            let (bytes, cols) = (g.data_bytes().unwrap(), w as usize);
            assert_eq!((got.cols(), got.rows()), (w / 3, h / 3));
            for (i, mean) in got.data_bytes().unwrap().iter().enumerate() {
                let (x, y) = (i % (cols / 3), i / (cols / 3));
                let sum: u32 = (0..9)
                    .map(|k| u32::from(bytes[(3 * y + k / 3) * cols + 3 * x + k % 3]))
                    .sum();
                assert_eq!(u32::from(*mean), (sum + 4) / 9, "{w}x{h}, block {x}, {y}");
            }
        }
    }

    #[test]
    fn a_bgr_frame_is_reduced_as_its_opencv_gray_and_picked_as_inter_nearest_picks() {
        for (w, h) in [(240, 120), (96, 48), (12, 12)] {
            let frame = colour_image(w, h);
            let mut gray_full = Mat::default();
            imgproc::cvt_color(&frame, &mut gray_full, imgproc::COLOR_BGR2GRAY, 0).unwrap();
            for factor in [2, 3, 4] {
                let size = core::Size::new(w / factor, h / factor);
                let mut want_gray = Mat::default();
                if factor == 2 {
                    // OpenCV's own halving, which the BGR path used for factor 2.
                    imgproc::resize(
                        &gray_full,
                        &mut want_gray,
                        size,
                        0.0,
                        0.0,
                        imgproc::INTER_AREA,
                    )
                    .unwrap();
                } else {
                    AreaMean::default()
                        .reduce(&gray_full, factor, &mut want_gray)
                        .unwrap();
                }
                let mut want_picked = Mat::default();
                imgproc::resize(
                    &frame,
                    &mut want_picked,
                    size,
                    0.0,
                    0.0,
                    imgproc::INTER_NEAREST,
                )
                .unwrap();
                let (mut gray, mut picked) = (Mat::default(), Mat::default());
                AreaMean::default()
                    .reduce_bgr(&frame, factor, &mut gray, &mut picked)
                    .unwrap();
                assert_eq!(gray.size().unwrap(), size);
                assert_eq!(
                    gray.data_bytes().unwrap(),
                    want_gray.data_bytes().unwrap(),
                    "{w}x{h} by {factor}"
                );
                assert_eq!(
                    picked.data_bytes().unwrap(),
                    want_picked.data_bytes().unwrap(),
                    "{w}x{h} by {factor}"
                );
            }
        }
    }

    #[test]
    fn a_bgr_frame_past_whole_blocks_is_left_out_and_each_code_path_agrees() {
        // 110x11 by 3: 36x3 blocks from the top-left 108x9 pixels; the rest is white.
        let mut frame = colour_image(110, 11);
        for y in 0..11 {
            for x in 0..110 {
                if x >= 108 || y >= 9 {
                    *frame.at_2d_mut::<core::Vec3b>(y, x).unwrap() = core::Vec3b::all(255);
                }
            }
        }
        let inner = Mat::roi(&frame, core::Rect::new(0, 0, 108, 9))
            .unwrap()
            .try_clone()
            .unwrap();
        let (mut want_gray, mut want_picked) = (Mat::default(), Mat::default());
        AreaMean::default()
            .reduce_bgr(&inner, 3, &mut want_gray, &mut want_picked)
            .unwrap();
        let (mut gray, mut picked) = (Mat::default(), Mat::default());
        let mut mean = AreaMean::default();
        mean.reduce_bgr(&frame, 3, &mut gray, &mut picked).unwrap();
        assert_eq!((gray.cols(), gray.rows()), (36, 3));
        assert_eq!(gray.data_bytes().unwrap(), want_gray.data_bytes().unwrap());
        assert_eq!(
            picked.data_bytes().unwrap(),
            want_picked.data_bytes().unwrap()
        );
        // The code without AVX2 gives the same bytes as the code the processor ran.
        let rows = GrayRows {
            frame: frame.data_bytes().unwrap(),
            stride: 110 * 3,
            width: 36,
        };
        let (mut plain_gray, mut plain_picked) = (vec![0u8; 36 * 3], vec![0u8; 36 * 3 * 3]);
        rows.reduce_with::<3>(&mut mean.sums, &mut plain_gray, &mut plain_picked, add_gray);
        assert_eq!(plain_gray, gray.data_bytes().unwrap());
        assert_eq!(plain_picked, picked.data_bytes().unwrap());
    }

    #[test]
    fn a_bgr_reduction_refuses_other_formats_views_and_factors() {
        let (mut gray, mut picked) = (Mat::default(), Mat::default());
        let frame = colour_image(24, 24);
        for factor in [0, -1, 1, 5, i32::MAX] {
            let e = AreaMean::default().reduce_bgr(&frame, factor, &mut gray, &mut picked);
            assert!(e.is_err(), "factor {factor}");
        }
        let view = Mat::roi(&frame, core::Rect::new(0, 0, 12, 12)).unwrap();
        assert!(
            AreaMean::default()
                .reduce_bgr(&view, 2, &mut gray, &mut picked)
                .is_err()
        );
        let err = AreaMean::default()
            .reduce_bgr(&image(24, 24), 2, &mut gray, &mut picked)
            .unwrap_err();
        assert!(err.message.contains("three channels"), "{}", err.message);
    }

    #[test]
    fn other_formats_views_and_factors_are_refused() {
        let colour =
            Mat::new_rows_cols_with_default(8, 8, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        assert!(
            AreaMean::default()
                .reduce(&colour, 2, &mut Mat::default())
                .is_err()
        );
        let g = image(16, 16);
        let view = Mat::roi(&g, core::Rect::new(0, 0, 8, 8)).unwrap();
        assert!(
            AreaMean::default()
                .reduce(&view, 2, &mut Mat::default())
                .is_err()
        );
        for factor in [0, -1, MAX_FACTOR + 1, i32::MAX] {
            assert!(
                AreaMean::default()
                    .reduce(&g, factor, &mut Mat::default())
                    .is_err()
            );
        }
        // A factor larger than the image leaves nothing: an empty result, not a panic.
        let mut out = Mat::default();
        AreaMean::default().reduce(&g, 32, &mut out).unwrap();
        assert_eq!((out.rows(), out.cols()), (0, 0));
    }
}
