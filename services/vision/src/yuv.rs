//! The working size's pixels of a frame in a capture card's format (NV12, UYVY), picked by
//! nearest neighbour as OpenCV's `INTER_NEAREST` picks them and made BGR one by one with
//! OpenCV's own BT.601 fixed-point conversion: the same small image the BGR path gets from
//! the frame converted whole and then decimated, without converting the whole frame. Each
//! picked pixel keeps its own chroma sample (picking from a decimated 4:2:0 image instead
//! would share one chroma sample between four working pixels, which lost a close-up's skin
//! on the dull yellow look).

use opencv::core::{self, Mat, MatTraitConst, MatTraitConstManual, MatTraitManual, Scalar, Size};
use pitchcam_messages::PixelFormat;

use crate::hsv;

use pitchcam_messages::bt601::{CUB, CUG, CVG, CVR, CY, SHIFT};

/// OpenCV's `YUV2BGR_NV12` / `YUV2BGR_UYVY` of one pixel, as tables of each term: luma
/// `max(0, y - 16) CY` with the rounding half, and each chroma's share of each channel.
#[derive(Debug)]
struct Tables {
    y: [i32; 256],
    ub: [i32; 256],
    ug: [i32; 256],
    vg: [i32; 256],
    vr: [i32; 256],
}

impl Tables {
    fn new() -> Self {
        let mut t = Self {
            y: [0; 256],
            ub: [0; 256],
            ug: [0; 256],
            vg: [0; 256],
            vr: [0; 256],
        };
        for i in 0..256 {
            let c = i as i32 - 128;
            t.y[i] = (i as i32 - 16).max(0) * CY + (1 << (SHIFT - 1));
            t.ub[i] = CUB * c;
            t.ug[i] = CUG * c;
            t.vg[i] = CVG * c;
            t.vr[i] = CVR * c;
        }
        t
    }

    #[inline(always)]
    fn bgr(&self, y: u8, u: u8, v: u8) -> [u8; 3] {
        let y = self.y[y as usize];
        let channel = |c: i32| ((y + c) >> SHIFT).clamp(0, 255) as u8;
        [
            channel(self.ub[u as usize]),
            channel(self.vg[v as usize] + self.ug[u as usize]),
            channel(self.vr[v as usize]),
        ]
    }
}

impl Default for Tables {
    fn default() -> Self {
        Self::new()
    }
}

/// The whole factor (2 or 3) by which `full` is `work` wide, 0 for any other: a whole factor
/// (1920 to 640: every third column) is read in pairs of working pixels at fixed offsets,
/// without a column table; the last column of an odd working width, and other factors, by the
/// table.
fn paired_step(full: Size, work: Size) -> usize {
    let (w, work) = (full.width as usize, work.width as usize);
    match w.checked_div(work) {
        Some(f @ (2 | 3)) if f * work == w => f,
        _ => 0,
    }
}

/// The source index `INTER_NEAREST` takes for each of `dst` indices from `src`.
fn nearest(src: i32, dst: i32, out: &mut Vec<usize>) {
    let scale = f64::from(src) / f64::from(dst);
    out.clear();
    out.extend((0..dst).map(|d| ((f64::from(d) * scale).floor() as i32).min(src - 1) as usize));
}

/// The picked columns and rows, kept between frames.
#[derive(Debug, Default)]
pub struct YuvPicker {
    columns: Vec<usize>,
    rows: Vec<usize>,
    tables: Box<Tables>,
}

impl YuvPicker {
    /// [`Self::pick`] made HSV into `out`, as `cvtColor(COLOR_BGR2HSV)` makes the picked BGR:
    /// on the way out of the vector code where the frame is three times the working width
    /// ([`paired_step`]) and the processor has AVX2, else picked into `bgr` and converted.
    pub fn pick_hsv(
        &mut self,
        frame: &Mat,
        format: PixelFormat,
        full: Size,
        work: Size,
        bgr: &mut Mat,
        out: &mut Mat,
    ) -> opencv::Result<()> {
        #[cfg(target_arch = "x86_64")]
        if paired_step(full, work) == 3 && std::arch::is_x86_feature_detected!("avx2") {
            return self.pick(frame, format, full, work, out, true);
        }
        self.pick(frame, format, full, work, bgr, false)?;
        hsv::bgr_to_hsv(bgr, out)
    }

    /// `frame` (the `Mat` a frame view shows for `format`, `full` its picture size) picked to
    /// `work` as BGR into `out` (made anew only when its size differs), or, with `as_hsv`
    /// (only for a factor of three where the processor has AVX2), made HSV.
    fn pick(
        &mut self,
        frame: &Mat,
        format: PixelFormat,
        full: Size,
        work: Size,
        out: &mut Mat,
        as_hsv: bool,
    ) -> opencv::Result<()> {
        if format == PixelFormat::Bgr8 || !frame.is_continuous() {
            return Err(opencv::Error::new(
                core::StsBadArg,
                format!(
                    "yuv picker wants a continuous NV12 or UYVY frame, got {}",
                    format.name()
                ),
            ));
        }
        if out.size()? != work || out.typ() != core::CV_8UC3 {
            *out = Mat::new_rows_cols_with_default(
                work.height,
                work.width,
                core::CV_8UC3,
                Scalar::all(0.0),
            )?;
        }
        nearest(full.width, work.width, &mut self.columns);
        nearest(full.height, work.height, &mut self.rows);
        let data = frame.data_bytes()?;
        let tables = &self.tables;
        let (w, h) = (full.width as usize, full.height as usize);
        let step = paired_step(full, work);
        debug_assert!(!as_hsv || step == 3, "made HSV only at a factor of three");
        let paired = if step == 0 {
            0
        } else {
            work.width as usize & !1
        };
        let out_rows = out
            .data_bytes_mut()?
            .chunks_exact_mut(work.width as usize * 3);
        for (out_row, &y) in out_rows.zip(&self.rows) {
            let (pairs, rest) = out_row.split_at_mut(paired * 3);
            let columns = &self.columns[paired..];
            match format {
                PixelFormat::Nv12 => {
                    let luma = &data[y * w..(y + 1) * w];
                    let chroma = &data[(h + y / 2) * w..(h + y / 2 + 1) * w];
                    match step {
                        2 => nv12_pairs::<2>(tables, luma, chroma, pairs),
                        3 => nv12_thirds(tables, luma, chroma, pairs, as_hsv),
                        _ => {}
                    }
                    for (px, &x) in rest.chunks_exact_mut(3).zip(columns) {
                        let c = x & !1;
                        px.copy_from_slice(&tables.bgr(luma[x], chroma[c], chroma[c + 1]));
                    }
                }
                PixelFormat::Uyvy => {
                    let row = &data[y * 2 * w..(y + 1) * 2 * w];
                    match step {
                        2 => uyvy_pairs::<2>(tables, row, pairs),
                        3 => uyvy_thirds(tables, row, pairs, as_hsv),
                        _ => {}
                    }
                    for (px, &x) in rest.chunks_exact_mut(3).zip(columns) {
                        let q = &row[(x / 2) * 4..(x / 2) * 4 + 4];
                        px.copy_from_slice(&tables.bgr(q[1 + 2 * (x & 1)], q[0], q[2]));
                    }
                }
                PixelFormat::Bgr8 => unreachable!("refused above"),
            }
            if as_hsv {
                hsv::in_place(rest);
            }
        }
        Ok(())
    }
}

/// Working pixels two at a time from an NV12 row of luma and its chroma row, every `STEP`th
/// column: the pair's first at the chunk's start, its second `STEP` columns on, each with the
/// chroma pair of its own even column.
fn nv12_pairs<const STEP: usize>(tables: &Tables, luma: &[u8], chroma: &[u8], out: &mut [u8]) {
    let second = STEP & !1;
    for ((l, c), o) in luma
        .chunks_exact(2 * STEP)
        .zip(chroma.chunks_exact(2 * STEP))
        .zip(out.chunks_exact_mut(6))
    {
        o[..3].copy_from_slice(&tables.bgr(l[0], c[0], c[1]));
        o[3..].copy_from_slice(&tables.bgr(l[STEP], c[second], c[second + 1]));
    }
}

/// [`nv12_pairs`] for every third column (1920 to 640): sixteen working pixels at a time by
/// SSE4.1 where the processor has it (the same fixed-point arithmetic on four pixels a lane
/// group: the picked bytes shuffled out of 48, the sums in 32 bits, the clamp by saturating
/// packs), the rest by the tables. With `as_hsv` (where the processor has AVX2) made HSV.
fn nv12_thirds(tables: &Tables, luma: &[u8], chroma: &[u8], out: &mut [u8], as_hsv: bool) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("sse4.1") {
        let pixels = out.len() / 3;
        let done = pixels / 16 * 16;
        let (l, c, o) = (&luma[..done * 3], &chroma[..done * 3], &mut out[..done * 3]);
        if as_hsv && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2, checked just above.
            unsafe { avx2::nv12_thirds_hsv(l, c, o) };
        } else {
            // SAFETY: the processor has SSE4.1, checked above.
            unsafe { sse41::nv12_thirds(l, c, o) };
        }
        let rest = &mut out[done * 3..];
        nv12_pairs::<3>(tables, &luma[done * 3..], &chroma[done * 3..], rest);
        if as_hsv {
            hsv::in_place(rest);
        }
        return;
    }
    nv12_pairs::<3>(tables, luma, chroma, out);
    if as_hsv {
        hsv::in_place(out);
    }
}

#[cfg(target_arch = "x86_64")]
mod sse41 {
    use std::arch::x86_64::*;

    use pitchcam_messages::bt601::{CUB, CUG, CVG, CVR, CY, SHIFT};

    use crate::shuffle::{interleaved, load, pick};

    /// The shuffles that pick every third byte of 48 (three registers) into 16: luma at
    /// columns `3k` (`chroma` false), or (true) the chroma pair's first byte of that column,
    /// `3k & !1`, plus `offset` (U 0, V 1).
    const fn picks(chroma: bool, offset: usize) -> [[i8; 16]; 3] {
        let mut out = [[-1i8; 16]; 3];
        let mut k = 0;
        while k < 16 {
            let at = if chroma { (3 * k) & !1 } else { 3 * k } + offset;
            out[at / 16][k] = (at % 16) as i8;
            k += 1;
        }
        out
    }
    /// The shuffles that pick every third pixel's Y, U or V (`channel` 0, 1, 2) of a UYVY
    /// row's 96 bytes (six registers) into 16: pixel `x = 3k` has its Y at `2x + 1`, its
    /// pair's U at `4 (x / 2)` and V two after.
    const fn uyvy_picks(channel: usize) -> [[i8; 16]; 6] {
        let mut out = [[-1i8; 16]; 6];
        let mut k = 0;
        while k < 16 {
            let x = 3 * k;
            let at = match channel {
                0 => 2 * x + 1,
                1 => 4 * (x / 2),
                _ => 4 * (x / 2) + 2,
            };
            out[at / 16][k] = (at % 16) as i8;
            k += 1;
        }
        out
    }
    pub(super) const UYVY_Y: [[i8; 16]; 6] = uyvy_picks(0);
    pub(super) const UYVY_U: [[i8; 16]; 6] = uyvy_picks(1);
    pub(super) const UYVY_V: [[i8; 16]; 6] = uyvy_picks(2);

    pub(super) const LUMA: [[i8; 16]; 3] = picks(false, 0);
    pub(super) const U: [[i8; 16]; 3] = picks(true, 0);
    pub(super) const V: [[i8; 16]; 3] = picks(true, 1);

    /// Four pixels' B, G and R in 32 bits from their Y, U and V (the low four bytes of each).
    #[inline]
    #[target_feature(enable = "sse4.1")]
    fn four(y: __m128i, u: __m128i, v: __m128i) -> [__m128i; 3] {
        let y = _mm_cvtepu8_epi32(y);
        let u = _mm_sub_epi32(_mm_cvtepu8_epi32(u), _mm_set1_epi32(128));
        let v = _mm_sub_epi32(_mm_cvtepu8_epi32(v), _mm_set1_epi32(128));
        let y = _mm_add_epi32(
            _mm_mullo_epi32(
                _mm_max_epi32(_mm_sub_epi32(y, _mm_set1_epi32(16)), _mm_setzero_si128()),
                _mm_set1_epi32(CY),
            ),
            _mm_set1_epi32(1 << (SHIFT - 1)),
        );
        let mul = |a: __m128i, c: i32| _mm_mullo_epi32(a, _mm_set1_epi32(c));
        let shift = |a: __m128i| _mm_srai_epi32::<{ SHIFT as i32 }>(a);
        [
            shift(_mm_add_epi32(y, mul(u, CUB))),
            shift(_mm_add_epi32(y, _mm_add_epi32(mul(v, CVG), mul(u, CUG)))),
            shift(_mm_add_epi32(y, mul(v, CVR))),
        ]
    }

    /// Every third luma byte of `luma` and its chroma pair from `chroma` (the row's
    /// interleaved U and V) made BGR into `out`, 16 working pixels (48 bytes of each row) at a
    /// time; all three a whole number of 48 bytes.
    #[target_feature(enable = "sse4.1")]
    pub(super) fn nv12_thirds(luma: &[u8], chroma: &[u8], out: &mut [u8]) {
        for ((l, c), o) in luma
            .chunks_exact(48)
            .zip(chroma.chunks_exact(48))
            .zip(out.chunks_exact_mut(48))
        {
            interleaved(nv12_sixteen(l, c), o);
        }
    }

    /// The B, G and R of sixteen working pixels: every third luma byte of 48 and its chroma
    /// pair.
    #[inline]
    #[target_feature(enable = "sse4.1")]
    fn nv12_sixteen(l: &[u8], c: &[u8]) -> [__m128i; 3] {
        let l = [load(&l[..16]), load(&l[16..32]), load(&l[32..])];
        let c = [load(&c[..16]), load(&c[16..32]), load(&c[32..])];
        sixteen(pick(l, &LUMA), pick(c, &U), pick(c, &V))
    }

    /// Every third pixel of a UYVY row (`U Y0 V Y1` for each two columns) made BGR into
    /// `out`, 16 working pixels (96 bytes of the row) at a time; `row` a whole number of 96
    /// bytes, `out` of 48.
    #[target_feature(enable = "sse4.1")]
    pub(super) fn uyvy_thirds(row: &[u8], out: &mut [u8]) {
        for (q, o) in row.chunks_exact(96).zip(out.chunks_exact_mut(48)) {
            interleaved(uyvy_sixteen(q), o);
        }
    }

    /// The B, G and R of sixteen working pixels: every third pixel of 96 bytes of a UYVY row.
    #[inline]
    #[target_feature(enable = "sse4.1")]
    fn uyvy_sixteen(q: &[u8]) -> [__m128i; 3] {
        let regs: [__m128i; 6] = std::array::from_fn(|i| load(&q[16 * i..]));
        sixteen(
            pick(regs, &UYVY_Y),
            pick(regs, &UYVY_U),
            pick(regs, &UYVY_V),
        )
    }

    /// Sixteen pixels' Y, U and V (a byte each) made B, G and R: four groups of four, each
    /// channel packed back to bytes with the saturation that is OpenCV's clamp to 0..=255.
    #[inline]
    #[target_feature(enable = "sse4.1")]
    fn sixteen(y: __m128i, u: __m128i, v: __m128i) -> [__m128i; 3] {
        let mut channels = [[_mm_setzero_si128(); 4]; 3];
        for (g, group) in (0..4).map(|g| (g, g * 4)) {
            let at = |r: __m128i| match group {
                0 => r,
                4 => _mm_srli_si128::<4>(r),
                8 => _mm_srli_si128::<8>(r),
                _ => _mm_srli_si128::<12>(r),
            };
            let [b, gr, r] = four(at(y), at(u), at(v));
            channels[0][g] = b;
            channels[1][g] = gr;
            channels[2][g] = r;
        }
        channels.map(|c| _mm_packus_epi16(_mm_packs_epi32(c[0], c[1]), _mm_packs_epi32(c[2], c[3])))
    }
}

/// The picked pixels made HSV without their BGR bytes: eight pixels to a register, the
/// BT.601 sums in 32 bits as [`sse41`] takes them, clamped to 0..=255 (its saturating packs'
/// clamp) and made hue and saturation in the same lanes.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use pitchcam_messages::bt601::{CUB, CUG, CVG, CVR, CY, SHIFT};

    use super::sse41::{LUMA, U, UYVY_U, UYVY_V, UYVY_Y, V};
    use crate::hsv::avx2::{bytes, hue_saturation};
    use crate::shuffle::{interleaved, load, pick};

    /// [`super::sse41::nv12_thirds`] made HSV (as `cvtColor(COLOR_BGR2HSV)` makes the BGR).
    #[target_feature(enable = "avx2")]
    pub(super) fn nv12_thirds_hsv(luma: &[u8], chroma: &[u8], out: &mut [u8]) {
        for ((l, c), o) in luma
            .chunks_exact(48)
            .zip(chroma.chunks_exact(48))
            .zip(out.chunks_exact_mut(48))
        {
            let l = [load(&l[..16]), load(&l[16..32]), load(&l[32..])];
            let c = [load(&c[..16]), load(&c[16..32]), load(&c[32..])];
            interleaved(sixteen(pick(l, &LUMA), pick(c, &U), pick(c, &V)), o);
        }
    }

    /// [`super::sse41::uyvy_thirds`] made HSV.
    #[target_feature(enable = "avx2")]
    pub(super) fn uyvy_thirds_hsv(row: &[u8], out: &mut [u8]) {
        for (q, o) in row.chunks_exact(96).zip(out.chunks_exact_mut(48)) {
            let regs: [__m128i; 6] = std::array::from_fn(|i| load(&q[16 * i..]));
            let (y, u, v) = (
                pick(regs, &UYVY_Y),
                pick(regs, &UYVY_U),
                pick(regs, &UYVY_V),
            );
            interleaved(sixteen(y, u, v), o);
        }
    }

    /// Sixteen pixels' Y, U and V (a byte each) made H, S and V.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn sixteen(y: __m128i, u: __m128i, v: __m128i) -> [__m128i; 3] {
        let high = |x: __m128i| _mm_srli_si128::<8>(x);
        let [b0, g0, r0] = eight(y, u, v);
        let [b1, g1, r1] = eight(high(y), high(u), high(v));
        let [h0, s0] = hue_saturation(b0, g0, r0);
        let [h1, s1] = hue_saturation(b1, g1, r1);
        let value = |b, g, r| _mm256_max_epi32(b, _mm256_max_epi32(g, r));
        [
            bytes(h0, h1),
            bytes(s0, s1),
            bytes(value(b0, g0, r0), value(b1, g1, r1)),
        ]
    }

    /// Eight pixels' B, G and R in 32 bits, each 0..=255, from their Y, U and V (the low
    /// eight bytes of each).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn eight(y: __m128i, u: __m128i, v: __m128i) -> [__m256i; 3] {
        let zero = _mm256_setzero_si256();
        let y = _mm256_cvtepu8_epi32(y);
        let u = _mm256_sub_epi32(_mm256_cvtepu8_epi32(u), _mm256_set1_epi32(128));
        let v = _mm256_sub_epi32(_mm256_cvtepu8_epi32(v), _mm256_set1_epi32(128));
        let y = _mm256_add_epi32(
            _mm256_mullo_epi32(
                _mm256_max_epi32(_mm256_sub_epi32(y, _mm256_set1_epi32(16)), zero),
                _mm256_set1_epi32(CY),
            ),
            _mm256_set1_epi32(1 << (SHIFT - 1)),
        );
        let mul = |a: __m256i, c: i32| _mm256_mullo_epi32(a, _mm256_set1_epi32(c));
        let channel = |sum: __m256i| {
            let shifted = _mm256_srai_epi32::<{ SHIFT as i32 }>(sum);
            _mm256_min_epi32(_mm256_max_epi32(shifted, zero), _mm256_set1_epi32(255))
        };
        [
            channel(_mm256_add_epi32(y, mul(u, CUB))),
            channel(_mm256_add_epi32(
                y,
                _mm256_add_epi32(mul(v, CVG), mul(u, CUG)),
            )),
            channel(_mm256_add_epi32(y, mul(v, CVR))),
        ]
    }
}

/// [`uyvy_pairs`] for every third column (1920 to 640): sixteen working pixels at a time by
/// SSE4.1 where the processor has it, as [`nv12_thirds`]; the rest by the tables. With
/// `as_hsv` (where the processor has AVX2) made HSV.
fn uyvy_thirds(tables: &Tables, row: &[u8], out: &mut [u8], as_hsv: bool) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("sse4.1") {
        let done = out.len() / 3 / 16 * 16;
        let (r, o) = (&row[..done * 6], &mut out[..done * 3]);
        if as_hsv && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2, checked just above.
            unsafe { avx2::uyvy_thirds_hsv(r, o) };
        } else {
            // SAFETY: the processor has SSE4.1, checked above.
            unsafe { sse41::uyvy_thirds(r, o) };
        }
        let rest = &mut out[done * 3..];
        uyvy_pairs::<3>(tables, &row[done * 6..], rest);
        if as_hsv {
            hsv::in_place(rest);
        }
        return;
    }
    uyvy_pairs::<3>(tables, row, out);
    if as_hsv {
        hsv::in_place(out);
    }
}

/// Working pixels two at a time from a UYVY row (`U Y0 V Y1` for each two columns), every
/// `STEP`th column.
fn uyvy_pairs<const STEP: usize>(tables: &Tables, row: &[u8], out: &mut [u8]) {
    let quad = STEP / 2 * 4;
    let luma = quad + 1 + 2 * (STEP & 1);
    for (q, o) in row.chunks_exact(4 * STEP).zip(out.chunks_exact_mut(6)) {
        o[..3].copy_from_slice(&tables.bgr(q[1], q[0], q[2]));
        o[3..].copy_from_slice(&tables.bgr(q[luma], q[quad], q[quad + 2]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::imgproc;

    /// A frame of seeded noise over gradients, as BGR.
    fn frame(w: i32, h: i32) -> Mat {
        let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        let mut state = 99u32;
        for (i, b) in m.data_bytes_mut().unwrap().iter_mut().enumerate() {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            *b = ((i / 3 % w as usize) as u32 + (i % 3) as u32 * 60 + (state >> 27)) as u8;
        }
        m
    }

    /// The picked image is exactly OpenCV's whole-frame conversion, then nearest decimation;
    /// picked as HSV, the bytes OpenCV's `cvtColor(COLOR_BGR2HSV)` makes of it (at a factor of
    /// three made HSV in the vector code, the last sixteen's remainder by the scalar code; at
    /// others converted after).
    #[test]
    fn picking_equals_converting_whole_then_decimating() {
        for (w, h, ww, wh) in [
            (96, 54, 32, 18),
            (1920, 1080, 640, 360),
            (1280, 720, 640, 360),
            (100, 60, 64, 38),
            // Whole factors read in pairs, with an odd working width's last column.
            (1926, 1080, 642, 360),
            (1282, 720, 641, 360),
            (66, 36, 33, 18),
        ] {
            let bgr = frame(w, h);
            for format in [PixelFormat::Nv12, PixelFormat::Uyvy] {
                let mut yuv = Mat::default();
                pitchcam_messages::from_bgr(&bgr, format, &mut yuv).unwrap();
                let mut whole = Mat::default();
                pitchcam_messages::to_bgr(&yuv, format, &mut whole).unwrap();
                let mut want = Mat::default();
                let (full, work) = (Size::new(w, h), Size::new(ww, wh));
                imgproc::resize(&whole, &mut want, work, 0.0, 0.0, imgproc::INTER_NEAREST).unwrap();
                let mut got = Mat::default();
                YuvPicker::default()
                    .pick(&yuv, format, full, work, &mut got, false)
                    .unwrap();
                let (a, b) = (got.data_bytes().unwrap(), want.data_bytes().unwrap());
                let worst = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).max().unwrap();
                assert_eq!(
                    worst, 0,
                    "{format:?} {w}x{h} -> {ww}x{wh}: {worst} levels apart"
                );
                let mut want_hsv = Mat::default();
                imgproc::cvt_color(&want, &mut want_hsv, imgproc::COLOR_BGR2HSV, 0).unwrap();
                let (mut scratch, mut hsv) = (Mat::default(), Mat::default());
                YuvPicker::default()
                    .pick_hsv(&yuv, format, full, work, &mut scratch, &mut hsv)
                    .unwrap();
                assert_eq!(
                    hsv.data_bytes().unwrap(),
                    want_hsv.data_bytes().unwrap(),
                    "{format:?} {w}x{h} -> {ww}x{wh} as HSV"
                );
            }
        }
    }

    /// Every third column's pixels by the vector code and by the tables, NV12 and UYVY, as BGR
    /// and as HSV: the same bytes, for rows of seeded noise (colours past 0..=255 among them,
    /// which the vector code clamps as OpenCV does; the processor's path is the one the test
    /// above holds to OpenCV).
    #[test]
    fn thirds_by_vector_code_are_the_tables() {
        let n = 48 * 40;
        let mut state = 7u32;
        let mut row = || -> Vec<u8> {
            (0..n)
                .map(|_| {
                    state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (state >> 24) as u8
                })
                .collect()
        };
        let tables = Tables::default();
        for _ in 0..8 {
            let (luma, chroma) = (row(), row());
            let mut plain = vec![0u8; n];
            nv12_pairs::<3>(&tables, &luma, &chroma, &mut plain);
            let mut fast = vec![0u8; n];
            nv12_thirds(&tables, &luma, &chroma, &mut fast, false);
            assert_eq!(plain, fast);
            hsv::in_place(&mut plain);
            nv12_thirds(&tables, &luma, &chroma, &mut fast, true);
            assert_eq!(plain, fast, "NV12 made HSV");
            // A UYVY row of twice the bytes for as many pixels.
            let uyvy = [luma, chroma].concat();
            let mut plain = vec![0u8; n];
            uyvy_pairs::<3>(&tables, &uyvy, &mut plain);
            let mut fast = vec![0u8; n];
            uyvy_thirds(&tables, &uyvy, &mut fast, false);
            assert_eq!(plain, fast);
            hsv::in_place(&mut plain);
            uyvy_thirds(&tables, &uyvy, &mut fast, true);
            assert_eq!(plain, fast, "UYVY made HSV");
        }
    }

    #[test]
    fn bgr_and_views_are_refused() {
        let bgr = frame(16, 16);
        let mut out = Mat::default();
        let size = Size::new(16, 16);
        assert!(
            YuvPicker::default()
                .pick(&bgr, PixelFormat::Bgr8, size, size, &mut out, false)
                .is_err()
        );
        let mut scratch = Mat::default();
        assert!(
            YuvPicker::default()
                .pick_hsv(&bgr, PixelFormat::Bgr8, size, size, &mut scratch, &mut out)
                .is_err()
        );
    }
}
