//! The working image made HSV as OpenCV's `cvtColor(COLOR_BGR2HSV)` makes an 8-bit one (hue
//! 0..180), to the byte: sixteen pixels at a time by AVX2 where the processor has it, OpenCV's
//! own call elsewhere.
//!
//! OpenCV's arithmetic, pixel by pixel: `v = max(b, g, r)`, `diff = v - min(b, g, r)`,
//! `s = (diff * sdiv[v] + 2^11) >> 12` and `h = (h6 * hdiv[diff] + 2^11) >> 12` (plus 180
//! where negative), `h6` being `g - b` where `v` is red, else `b - r + 2 diff` where it is
//! green, else `r - g + 4 diff`; its tables are `sdiv[i] = round(255 * 2^12 / i)` and
//! `hdiv[i] = round(180 * 2^12 / (6 i))`, 0 at 0. Here each table entry is a division of
//! floats rounded to the nearest integer, eight at a time (the tests hold every entry to
//! OpenCV's). OpenCV 4.6's call took 0.43-0.45 ms for the 640x360 working image of a 1080p
//! frame (a timing build of `bench vision`, 2026-12-24); the step that holds it (decimate
//! and convert) is 0.13-0.15 ms shorter with this one.

use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, MatTraitManual};
use opencv::imgproc;

use crate::hs::ensure;

/// `sdiv[i]` numerator: 255 << 12.
const S_NUMERATOR: f64 = (255u32 << 12) as f64;
/// `hdiv[i]` numerator over 6 (180 << 12 / 6): the same quotient as OpenCV's `(180 << 12) /
/// (6. * i)`, both correctly rounded divisions of the same real number.
const H_NUMERATOR: f64 = (180u32 << 12) as f64 / 6.0;
const SHIFT: u32 = 12;
const HUE_RANGE: i32 = 180;

/// `bgr` (8-bit, three channels) made HSV into `out`.
pub fn bgr_to_hsv(bgr: &Mat, out: &mut Mat) -> opencv::Result<()> {
    #[cfg(target_arch = "x86_64")]
    if bgr.typ() == opencv::core::CV_8UC3
        && bgr.is_continuous()
        && std::arch::is_x86_feature_detected!("avx2")
    {
        ensure(out, bgr.rows(), bgr.cols(), opencv::core::CV_8UC3)?;
        let (bytes, hsv) = (bgr.data_bytes()?, out.data_bytes_mut()?);
        let done = bytes.len() / 48 * 48;
        // SAFETY: the processor has AVX2, checked just above.
        unsafe { avx2::convert(&bytes[..done], &mut hsv[..done]) };
        let tables = tables();
        for (px, o) in bytes[done..]
            .chunks_exact(3)
            .zip(hsv[done..].chunks_exact_mut(3))
        {
            tables.pixel(px, o);
        }
        return Ok(());
    }
    imgproc::cvt_color(bgr, out, imgproc::COLOR_BGR2HSV, 0)
}

/// Each BGR pixel of `pixels` made HSV where it lies, by OpenCV's scalar code (the pixels a
/// vector path leaves).
pub fn in_place(pixels: &mut [u8]) {
    let tables = tables();
    for px in pixels.chunks_exact_mut(3) {
        let bgr = [px[0], px[1], px[2]];
        tables.pixel(&bgr, px);
    }
}

fn tables() -> &'static Tables {
    static TABLES: std::sync::OnceLock<Tables> = std::sync::OnceLock::new();
    TABLES.get_or_init(Tables::new)
}

/// OpenCV's two division tables and its scalar code, for the pixels after the last sixteen.
struct Tables {
    sdiv: [i32; 256],
    hdiv: [i32; 256],
}

impl Tables {
    fn new() -> Self {
        let entry = |numerator: f64, i: usize| {
            if i == 0 {
                0
            } else {
                // `saturate_cast<int>(double)`: nearest, halves to even.
                (numerator / i as f64).round_ties_even() as i32
            }
        };
        Self {
            sdiv: std::array::from_fn(|i| entry(S_NUMERATOR, i)),
            hdiv: std::array::from_fn(|i| entry(H_NUMERATOR, i)),
        }
    }

    fn pixel(&self, bgr: &[u8], out: &mut [u8]) {
        let (b, g, r) = (i32::from(bgr[0]), i32::from(bgr[1]), i32::from(bgr[2]));
        let v = b.max(g).max(r);
        let diff = v - b.min(g).min(r);
        let half = 1 << (SHIFT - 1);
        let s = (diff * self.sdiv[v as usize] + half) >> SHIFT;
        let h6 = if v == r {
            g - b
        } else if v == g {
            b - r + 2 * diff
        } else {
            r - g + 4 * diff
        };
        let mut h = (h6 * self.hdiv[diff as usize] + half) >> SHIFT;
        if h < 0 {
            h += HUE_RANGE;
        }
        out[0] = h.clamp(0, 255) as u8;
        out[1] = s as u8;
        out[2] = v as u8;
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use std::arch::x86_64::*;

    use super::{H_NUMERATOR, HUE_RANGE, S_NUMERATOR, SHIFT};
    use crate::shuffle::{channels, interleaved};

    /// Every pixel of `bgr` made HSV into `out`, sixteen at a time; both a whole number of
    /// 48 bytes.
    #[target_feature(enable = "avx2")]
    pub(super) fn convert(bgr: &[u8], out: &mut [u8]) {
        for (px, o) in bgr.chunks_exact(48).zip(out.chunks_exact_mut(48)) {
            interleaved(sixteen(channels(px)), o);
        }
    }

    /// Sixteen pixels' B, G and R (a byte each) made H, S and V.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn sixteen([b, g, r]: [__m128i; 3]) -> [__m128i; 3] {
        let v = _mm_max_epu8(b, _mm_max_epu8(g, r));
        let low = eight(b, g, r);
        let high = eight(
            _mm_srli_si128::<8>(b),
            _mm_srli_si128::<8>(g),
            _mm_srli_si128::<8>(r),
        );
        [bytes(low[0], high[0]), bytes(low[1], high[1]), v]
    }

    /// The table entry `round(numerator / i)` of each lane's `i`, 0 for 0 (where OpenCV's
    /// table holds 0 and every product with it is 0: here the division by 0 gives the
    /// integer indefinite, and its products are 0 too, the other factor being 0).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) fn entries(numerator: f32, i: __m256i) -> __m256i {
        // Rounded to the nearest, halves to even: the processor's default rounding.
        _mm256_cvtps_epi32(_mm256_div_ps(
            _mm256_set1_ps(numerator),
            _mm256_cvtepi32_ps(i),
        ))
    }

    /// Eight pixels' hue and saturation (in 32 bits) from their B, G and R (the low eight
    /// bytes of each).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn eight(b: __m128i, g: __m128i, r: __m128i) -> [__m256i; 2] {
        hue_saturation(
            _mm256_cvtepu8_epi32(b),
            _mm256_cvtepu8_epi32(g),
            _mm256_cvtepu8_epi32(r),
        )
    }

    /// Eight pixels' hue and saturation from their B, G and R, all in 32-bit lanes (each
    /// 0..=255).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn hue_saturation(b: __m256i, g: __m256i, r: __m256i) -> [__m256i; 2] {
        let v = _mm256_max_epi32(b, _mm256_max_epi32(g, r));
        let diff = _mm256_sub_epi32(v, _mm256_min_epi32(b, _mm256_min_epi32(g, r)));
        let half = _mm256_set1_epi32(1 << (SHIFT - 1));
        let descale = |x: __m256i, table: __m256i| {
            _mm256_srai_epi32::<{ SHIFT as i32 }>(_mm256_add_epi32(
                _mm256_mullo_epi32(x, table),
                half,
            ))
        };
        let s = descale(diff, entries(S_NUMERATOR as f32, v));
        let red = _mm256_cmpeq_epi32(v, r);
        let green = _mm256_cmpeq_epi32(v, g);
        let h6 = _mm256_blendv_epi8(
            _mm256_blendv_epi8(
                _mm256_add_epi32(_mm256_sub_epi32(r, g), _mm256_slli_epi32::<2>(diff)),
                _mm256_add_epi32(_mm256_sub_epi32(b, r), _mm256_slli_epi32::<1>(diff)),
                green,
            ),
            _mm256_sub_epi32(g, b),
            red,
        );
        let h = descale(h6, entries(H_NUMERATOR as f32, diff));
        let negative = _mm256_cmpgt_epi32(_mm256_setzero_si256(), h);
        let h = _mm256_add_epi32(h, _mm256_and_si256(negative, _mm256_set1_epi32(HUE_RANGE)));
        [h, s]
    }

    /// Sixteen 32-bit lanes (`low` the first eight) saturated to bytes, in order.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn bytes(low: __m256i, high: __m256i) -> __m128i {
        // The packs work within each 128-bit half: put the quarters back in order.
        let words = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi32(low, high));
        _mm_packus_epi16(
            _mm256_castsi256_si128(words),
            _mm256_extracti128_si256::<1>(words),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{self, Scalar};

    /// Every one of the 2^24 colours, 4096 x 4096.
    fn every_colour() -> Mat {
        let mut m =
            Mat::new_rows_cols_with_default(4096, 4096, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        for (i, px) in m.data_bytes_mut().unwrap().chunks_exact_mut(3).enumerate() {
            px.copy_from_slice(&[(i >> 16) as u8, (i >> 8) as u8, i as u8]);
        }
        m
    }

    fn opencv(bgr: &Mat) -> Mat {
        let mut out = Mat::default();
        imgproc::cvt_color(bgr, &mut out, imgproc::COLOR_BGR2HSV, 0).unwrap();
        out
    }

    #[test]
    fn every_colour_as_opencv_makes_it() {
        let bgr = every_colour();
        let mut ours = Mat::default();
        bgr_to_hsv(&bgr, &mut ours).unwrap();
        let want = opencv(&bgr);
        let (ours, want) = (ours.data_bytes().unwrap(), want.data_bytes().unwrap());
        for (i, (a, b)) in ours.chunks_exact(3).zip(want.chunks_exact(3)).enumerate() {
            assert_eq!(
                a,
                b,
                "colour {:?}",
                &bgr.data_bytes().unwrap()[3 * i..3 * i + 3]
            );
        }
    }

    /// The scalar code alone (the pixels after the last sixteen) for every colour.
    #[test]
    fn scalar_code_is_opencvs_for_every_colour() {
        let bgr = every_colour();
        let want = opencv(&bgr);
        let tables = Tables::new();
        let mut out = [0u8; 3];
        for (px, w) in bgr
            .data_bytes()
            .unwrap()
            .chunks_exact(3)
            .zip(want.data_bytes().unwrap().chunks_exact(3))
        {
            tables.pixel(px, &mut out);
            assert_eq!(&out, w, "colour {px:?}");
        }
    }

    /// Rows of every width up to 40 pixels (the last sixteen's remainder on every row but
    /// the image's last is converted by the vector code across the rows' ends).
    #[test]
    fn any_width_as_opencv_makes_it() {
        for cols in 1..=40 {
            let mut bgr =
                Mat::new_rows_cols_with_default(7, cols, core::CV_8UC3, Scalar::all(0.0)).unwrap();
            let mut state = 0x9e37_79b9u32 ^ cols as u32;
            for b in bgr.data_bytes_mut().unwrap() {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                *b = (state >> 24) as u8;
            }
            let mut ours = Mat::default();
            bgr_to_hsv(&bgr, &mut ours).unwrap();
            assert_eq!(
                ours.data_bytes().unwrap(),
                opencv(&bgr).data_bytes().unwrap(),
                "width {cols}"
            );
        }
    }

    /// Each lane's table entry is OpenCV's, for every index.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_entries_are_the_tables() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let tables = Tables::new();
        for start in (0..256).step_by(8) {
            let lanes: [i32; 8] = std::array::from_fn(|k| (start + k) as i32);
            for (numerator, table) in [(S_NUMERATOR, &tables.sdiv), (H_NUMERATOR, &tables.hdiv)] {
                // SAFETY: the processor has AVX2, checked above; the lanes are read and
                // written as eight i32s.
                let got: [i32; 8] = unsafe {
                    let i = std::arch::x86_64::_mm256_loadu_si256(lanes.as_ptr().cast());
                    std::mem::transmute(avx2::entries(numerator as f32, i))
                };
                for (k, &entry) in got.iter().enumerate() {
                    let i = start + k;
                    // Index 0: only ever multiplied by 0.
                    if i > 0 {
                        assert_eq!(entry, table[i], "entry {i} of {numerator}");
                    }
                }
            }
        }
    }
}
