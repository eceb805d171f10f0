//! The hue-saturation work on the working-size HSV image, in plain passes over its bytes: the
//! pitch and skin masks, the frame's coarse histogram, the grass's mean colour and the
//! line-marking mask in one or two passes where OpenCV took one call (and one pass) each,
//! with the same results to the bit. Each function says which OpenCV calls it stands for;
//! the tests hold them to those calls.
//!
//! Bins are OpenCV's uniform ones: value `j` of a channel over `[0, high)` with `n` bins falls
//! in bin `floor(j * n / high)` (`calcHist`'s lookup table), values at or above `high` in none.
//! A likelihood is a histogram bin rounded to the nearest level, halves to even, and clamped
//! (`saturate_cast<uchar>`, as `calcBackProject` writes it).

use opencv::core::{self, Mat, MatTraitConst, MatTraitConstManual, MatTraitManual, Scalar};

/// Histogram bins of the colour models: hue (OpenCV's 0..180) and saturation (0..256).
pub const HUE_BINS: usize = 30;
pub const SAT_BINS: usize = 32;
/// The frame's coarse histogram, for cuts.
pub const COARSE_HUE_BINS: usize = 16;
pub const COARSE_SAT_BINS: usize = 8;
/// OpenCV's hue range (degrees / 2) and saturation range.
pub const HUE_RANGE: f64 = 180.0;
pub const SAT_RANGE: f64 = 256.0;

/// The bin of each 8-bit value of one channel, as `calcHist`'s lookup table has it:
/// `bins` uniform bins over `[0, high)`, `None` at or above `high`.
fn uniform_bins(bins: usize, high: f64) -> [Option<u16>; 256] {
    let a = bins as f64 / high;
    let mut table = [None; 256];
    for (j, slot) in table.iter_mut().enumerate() {
        if (j as f64) < high {
            *slot = Some(((j as f64 * a).floor() as i64).clamp(0, bins as i64 - 1) as u16);
        }
    }
    table
}

/// A pixel's bin in a hue x saturation histogram (row per hue bin) as one index, without a
/// branch: `hue[h] + sat[s]`, below [`Self::BINS`] for a pixel in a bin, at or above it (up to
/// twice it) for one in none, so that a table of `2 * BINS + 1` entries takes every pixel.
#[derive(Debug, Clone)]
struct BinIndex<const HUE: usize, const SAT: usize> {
    hue: [u16; 256],
    sat: [u16; 256],
}

impl<const HUE: usize, const SAT: usize> BinIndex<HUE, SAT> {
    const BINS: usize = HUE * SAT;
    /// Entries a table indexed by [`Self::of`] needs.
    const SLOTS: usize = 2 * Self::BINS + 1;

    fn new() -> Self {
        let none = Self::BINS as u16;
        let (hue_bins, sat_bins) = (uniform_bins(HUE, HUE_RANGE), uniform_bins(SAT, SAT_RANGE));
        Self {
            hue: hue_bins.map(|b| b.map_or(none, |b| b * SAT as u16)),
            sat: sat_bins.map(|b| b.unwrap_or(none)),
        }
    }

    #[inline(always)]
    fn of(&self, h: u8, s: u8) -> usize {
        usize::from(self.hue[h as usize] + self.sat[s as usize])
    }

    /// Every saturation value of a group (`s >> SAT_SHIFT`) in the same bin.
    fn sat_is_grouped(&self) -> bool {
        (0..256).all(|s| self.sat[s] == self.sat[s & !((1 << SAT_SHIFT) - 1)])
    }
}

type FineIndex = BinIndex<HUE_BINS, SAT_BINS>;
type CoarseIndex = BinIndex<COARSE_HUE_BINS, COARSE_SAT_BINS>;
const FINE_SLOTS: usize = FineIndex::SLOTS;

/// A hue-saturation table of likelihoods, one level per bin, from a histogram's bins.
#[derive(Debug, Clone)]
pub struct Likelihoods(pub [u8; HUE_BINS * SAT_BINS]);

impl Likelihoods {
    /// Nothing likely: a model not learnt yet.
    pub const NONE: Self = Self([0; HUE_BINS * SAT_BINS]);

    /// From a `HUE_BINS` x `SAT_BINS` `CV_32F` histogram (row per hue bin).
    pub fn of_histogram(hist: &Mat) -> opencv::Result<Self> {
        let mut table = [0u8; HUE_BINS * SAT_BINS];
        if hist.rows() as usize != HUE_BINS
            || hist.cols() as usize != SAT_BINS
            || hist.typ() != core::CV_32FC1
            || !hist.is_continuous()
        {
            return Err(opencv::Error::new(
                core::StsBadArg,
                format!(
                    "a colour model's histogram must be {HUE_BINS}x{SAT_BINS} floats, got {}x{} of type {}",
                    hist.rows(),
                    hist.cols(),
                    hist.typ()
                ),
            ));
        }
        for (slot, &v) in table.iter_mut().zip(hist.data_typed::<f32>()?) {
            // `as` takes NaN to 0, as OpenCV's rounding and saturation do.
            *slot = v.round_ties_even().clamp(0.0, 255.0) as u8;
        }
        Ok(Self(table))
    }
}

/// The saturation values that share every bin of both histograms: the fine histogram's
/// saturation bins are 8 values wide (32 over 0..256) and the coarse one's 32 (8 bins), so a
/// pixel's bins in either depend on its saturation only through `s >> SAT_SHIFT`.
const SAT_SHIFT: u32 = 3;
const SAT_GROUPS: usize = 256 >> SAT_SHIFT;

/// A byte for each hue value and group of saturation values, at `h << 5 | s >> 3`: one load
/// a pixel where two bin lookups and their sum were, from a table of 8 KB (the 64 KB of one
/// byte for each (hue, saturation) pair left the first-level cache).
#[derive(Clone)]
struct ByValue(Box<[u8; 256 * SAT_GROUPS]>);

impl ByValue {
    fn zeroed() -> Self {
        Self(Box::new([0; 256 * SAT_GROUPS]))
    }

    #[inline(always)]
    fn at(&self, h: u8, s: u8) -> u8 {
        self.0[usize::from(h) * SAT_GROUPS + usize::from(s >> SAT_SHIFT)]
    }

    /// Fills each hue value's row from `of(hue bin slot + saturation bin slot)` of `index`,
    /// a row made once for each hue bin and copied to its other hue values.
    fn fill<const H: usize, const S: usize>(
        &mut self,
        index: &BinIndex<H, S>,
        of: impl Fn(usize) -> u8,
    ) {
        debug_assert!(index.sat_is_grouped(), "a saturation bin splits a group");
        let mut previous = None;
        for h in 0..256usize {
            let base = index.hue[h];
            let start = h * SAT_GROUPS;
            match previous {
                Some((b, row)) if b == base => self.0.copy_within(row..row + SAT_GROUPS, start),
                _ => {
                    let row = &mut self.0[start..start + SAT_GROUPS];
                    for (group, slot) in row.iter_mut().enumerate() {
                        *slot = of(usize::from(base + index.sat[group << SAT_SHIFT]));
                    }
                }
            }
            previous = Some((base, start));
        }
    }
}

impl std::fmt::Debug for ByValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ByValue(..)")
    }
}

/// Copies of a histogram counted at once, pixel `k` into copy `k % COPIES`.
const COPIES: usize = 4;

/// The frame's coarse histogram has a slot more than its bins, for pixels in none.
const COARSE_NONE: usize = COARSE_HUE_BINS * COARSE_SAT_BINS;

/// The working image's colour bins, made once.
#[derive(Debug, Clone)]
pub struct HsBins {
    fine: FineIndex,
    /// Each value pair's coarse bin, [`COARSE_NONE`] for none.
    coarse: ByValue,
}

impl Default for HsBins {
    fn default() -> Self {
        let mut coarse = ByValue::zeroed();
        coarse.fill(&CoarseIndex::new(), |slot| slot.min(COARSE_NONE) as u8);
        Self {
            fine: FineIndex::new(),
            coarse,
        }
    }
}

/// A likelihood table extended over [`BinIndex`]'s slots: nothing likely outside a bin.
fn by_slot(model: &Likelihoods) -> [u8; FINE_SLOTS] {
    let mut table = [0u8; FINE_SLOTS];
    table[..model.0.len()].copy_from_slice(&model.0);
    table
}

/// What one pass over the frame counted besides its masks.
#[derive(Debug, Clone)]
pub struct ColourCounts {
    /// Pixels of pitch colour.
    pub pitch_pixels: u64,
    /// Sum of the pitch-colour pixels' hue, saturation and value.
    pub pitch_sum: [u64; 3],
    /// The frame's coarse hue-saturation histogram (row per hue bin).
    pub coarse: [u32; COARSE_HUE_BINS * COARSE_SAT_BINS],
}

impl Default for ColourCounts {
    fn default() -> Self {
        Self {
            pitch_pixels: 0,
            pitch_sum: [0; 3],
            coarse: [0; COARSE_HUE_BINS * COARSE_SAT_BINS],
        }
    }
}

impl ColourCounts {
    /// The pitch colour's mean hue, saturation and value, as `cv::mean` under the pitch mask
    /// gives it (zero for an empty mask).
    pub fn pitch_mean(&self) -> [f64; 3] {
        let scale = if self.pitch_pixels == 0 {
            0.0
        } else {
            1.0 / self.pitch_pixels as f64
        };
        self.pitch_sum.map(|s| s as f64 * scale)
    }

    /// The coarse histogram as a `CV_32F` matrix, for `compareHist`.
    pub fn coarse_into(&self, out: &mut Mat) -> opencv::Result<()> {
        ensure(
            out,
            COARSE_HUE_BINS as i32,
            COARSE_SAT_BINS as i32,
            core::CV_32FC1,
        )?;
        for (slot, &n) in out.data_typed_mut::<f32>()?.iter_mut().zip(&self.coarse) {
            *slot = n as f32;
        }
        Ok(())
    }
}

/// `out` as a continuous `rows` x `cols` matrix of `typ`, made anew only when it is not one.
pub fn ensure(out: &mut Mat, rows: i32, cols: i32, typ: i32) -> opencv::Result<()> {
    if out.rows() != rows || out.cols() != cols || out.typ() != typ || !out.is_continuous() {
        *out = Mat::new_rows_cols_with_default(rows, cols, typ, Scalar::all(0.0))?;
    }
    Ok(())
}

/// An 8-bit threshold as `cv::threshold(THRESH_BINARY)` applies it: above its floor.
fn level(threshold: f64) -> u8 {
    threshold.floor().clamp(0.0, 255.0) as u8
}

/// The HSV image's bytes, checked.
fn hsv_bytes(hsv: &Mat) -> opencv::Result<&[u8]> {
    if hsv.typ() != core::CV_8UC3 || !hsv.is_continuous() {
        return Err(opencv::Error::new(
            core::StsBadArg,
            format!(
                "the HSV image must be continuous 8-bit, 3 channels, got type {}",
                hsv.typ()
            ),
        ));
    }
    hsv.data_bytes()
}

/// Each (hue, saturation) value pair's verdict for the colour pass: bit 0 pitch colour, bit 1
/// skin colour (each model's likelihood above its threshold, as `cv::threshold(THRESH_BINARY)`
/// applies it: above its floor). Refilled each frame, never made anew.
#[derive(Debug, Clone)]
pub struct Verdicts {
    by_value: ByValue,
    /// For the vector pass: each entry's verdict with its coarse bin above it (`verdict |
    /// coarse << 2`), one gather for both, and a slot past the end (a gather reads four
    /// bytes at the last entry's two).
    with_coarse: Box<[u16; 256 * SAT_GROUPS + 1]>,
}

impl Default for Verdicts {
    fn default() -> Self {
        Self {
            by_value: ByValue::zeroed(),
            with_coarse: Box::new([0; 256 * SAT_GROUPS + 1]),
        }
    }
}

impl Verdicts {
    pub fn fill(
        &mut self,
        bins: &HsBins,
        pitch: &Likelihoods,
        pitch_above: f64,
        skin: &Likelihoods,
        skin_above: f64,
    ) {
        let (pitch_level, skin_level) = (level(pitch_above), level(skin_above));
        let mut by_bin = [0u8; FINE_SLOTS];
        for (bin, v) in by_bin.iter_mut().enumerate().take(HUE_BINS * SAT_BINS) {
            *v = u8::from(pitch.0[bin] > pitch_level) | (u8::from(skin.0[bin] > skin_level) << 1);
        }
        self.by_value.fill(&bins.fine, |slot| by_bin[slot]);
        for ((both, &verdict), &coarse) in self
            .with_coarse
            .iter_mut()
            .zip(self.by_value.0.iter())
            .zip(bins.coarse.0.iter())
        {
            *both = u16::from(verdict) | u16::from(coarse) << 2;
        }
    }
}

impl HsBins {
    /// The pitch and skin masks of `hsv` and the frame's counts, in one pass. Stands for, per
    /// model, `calcBackProject` then `threshold(THRESH_BINARY, 255)`; for `countNonZero` and
    /// `mean` of the pitch mask; and for the frame's coarse `calcHist`.
    pub fn pitch_and_skin(
        &self,
        hsv: &Mat,
        verdicts: &Verdicts,
        pitch_mask: &mut Mat,
        skin_mask: &mut Mat,
    ) -> opencv::Result<ColourCounts> {
        let (rows, cols) = (hsv.rows(), hsv.cols());
        ensure(pitch_mask, rows, cols, core::CV_8UC1)?;
        ensure(skin_mask, rows, cols, core::CV_8UC1)?;
        let mut coarse = [0u32; COARSE_NONE + 1];
        let (hsv, pitch_mask, skin_mask) = (
            hsv_bytes(hsv)?,
            pitch_mask.data_bytes_mut()?,
            skin_mask.data_bytes_mut()?,
        );
        let mut done = 0;
        let mut sums = [0u64; 4];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            done = pitch_mask.len() / 16 * 16;
            // SAFETY: the processor has AVX2, checked just above.
            sums = unsafe {
                colour_pass_avx2(
                    &hsv[..done * 3],
                    verdicts,
                    &mut pitch_mask[..done],
                    &mut skin_mask[..done],
                    &mut coarse,
                )
            };
        }
        // Sums kept in registers (an array of them was kept in memory, a chain of stores).
        let [mut pitch_pixels, mut sum_h, mut sum_s, mut sum_v] = sums;
        let pixels = hsv[done * 3..].chunks_exact(3);
        let masks = pitch_mask[done..]
            .iter_mut()
            .zip(skin_mask[done..].iter_mut());
        for (px, (pitch_out, skin_out)) in pixels.zip(masks) {
            let (h, s, v) = (px[0], px[1], px[2]);
            let verdict = verdicts.by_value.at(h, s);
            let pitch = 0u8.wrapping_sub(verdict & 1);
            *pitch_out = pitch;
            *skin_out = 0u8.wrapping_sub(verdict >> 1);
            pitch_pixels += u64::from(verdict & 1);
            sum_h += u64::from(h & pitch);
            sum_s += u64::from(s & pitch);
            sum_v += u64::from(v & pitch);
            coarse[usize::from(self.coarse.at(h, s))] += 1;
        }
        let mut counts = ColourCounts {
            pitch_pixels,
            pitch_sum: [sum_h, sum_s, sum_v],
            ..ColourCounts::default()
        };
        for (slot, n) in counts.coarse.iter_mut().zip(coarse) {
            *slot = n;
        }
        Ok(counts)
    }

    /// One model's likelihood of each pixel, 0..255: `calcBackProject` of its histogram.
    pub fn back_project(
        &self,
        hsv: &Mat,
        model: &Likelihoods,
        out: &mut Mat,
    ) -> opencv::Result<()> {
        ensure(out, hsv.rows(), hsv.cols(), core::CV_8UC1)?;
        let table = by_slot(model);
        for (px, o) in hsv_bytes(hsv)?
            .chunks_exact(3)
            .zip(out.data_bytes_mut()?.iter_mut())
        {
            *o = table[self.fine.of(px[0], px[1])];
        }
        Ok(())
    }

    /// The `HUE_BINS` x `SAT_BINS` histogram of the pixels of `hsv` where `mask` is set, into
    /// `out` (`CV_32F`): `calcHist` with a mask.
    pub fn histogram(&self, hsv: &Mat, mask: &Mat, out: &mut Mat) -> opencv::Result<()> {
        if mask.typ() != core::CV_8UC1
            || !mask.is_continuous()
            || mask.rows() != hsv.rows()
            || mask.cols() != hsv.cols()
        {
            return Err(opencv::Error::new(
                core::StsBadArg,
                "a histogram's mask must be a continuous 8-bit image of the HSV image's size",
            ));
        }
        // Counted by each pixel's hue and saturation group (`h << 5 | s >> SAT_SHIFT`, no
        // table read a pixel), the groups then added into their bins: every saturation of a
        // group falls in one bin.
        let mut by_group = [0u32; 256 * SAT_GROUPS];
        let group = |p: &[u8]| (usize::from(p[0]) * SAT_GROUPS) | usize::from(p[1] >> SAT_SHIFT);
        let (pixels, mask) = (hsv_bytes(hsv)?, mask.data_bytes()?);
        // Eight mask bytes at a time: none set (off the pitch, under the players) skipped
        // whole, all set counted without a test.
        let words = pixels.chunks_exact(24).zip(mask.chunks_exact(8));
        for (px, m) in words {
            match u64::from_ne_bytes([m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7]]) {
                0 => {}
                u64::MAX => {
                    for p in px.chunks_exact(3) {
                        by_group[group(p)] += 1;
                    }
                }
                _ => {
                    for (p, &m) in px.chunks_exact(3).zip(m) {
                        if m != 0 {
                            by_group[group(p)] += 1;
                        }
                    }
                }
            }
        }
        let done = mask.len() / 8 * 8;
        for (p, &m) in pixels[done * 3..].chunks_exact(3).zip(&mask[done..]) {
            if m != 0 {
                by_group[group(p)] += 1;
            }
        }
        let mut counts = [0u32; FINE_SLOTS];
        for (i, &n) in by_group.iter().enumerate() {
            let (h, s) = (
                (i / SAT_GROUPS) as u8,
                ((i % SAT_GROUPS) << SAT_SHIFT) as u8,
            );
            counts[self.fine.of(h, s)] += n;
        }
        ensure(out, HUE_BINS as i32, SAT_BINS as i32, core::CV_32FC1)?;
        for (slot, n) in out.data_typed_mut::<f32>()?.iter_mut().zip(counts) {
            *slot = n as f32;
        }
        Ok(())
    }
}

/// An `inRange` bound of doubles as OpenCV applies it to 8-bit pixels: each rounded (halves to
/// even), an empty range where low exceeds high or the range misses 0..255 altogether.
fn range_bounds(low: [f64; 3], high: [f64; 3]) -> ([i32; 3], [i32; 3]) {
    let (mut lo, mut hi) = ([0i32; 3], [0i32; 3]);
    for k in 0..3 {
        let (l, h) = (round_to_int(low[k]), round_to_int(high[k]));
        (lo[k], hi[k]) = if l > h || l > 255 || h < 0 {
            (1, 0)
        } else {
            (l.clamp(0, 255), h.clamp(0, 255))
        };
    }
    (lo, hi)
}

/// `saturate_cast<int>(double)`: nearest, halves to even.
fn round_to_int(v: f64) -> i32 {
    if v.is_nan() {
        0
    } else {
        v.round_ties_even().clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }
}

/// Line-marking colour relative to the grass's mean colour `grass` (HSV): of the grass's hue
/// within `hue_spread`, or grey (saturation at most `max_saturation`) and at least `brighter`
/// above the grass's value (capped at 250). Stands for the two `inRange` calls and their
/// `bitwise_or`.
pub fn line_colour_mask(
    hsv: &Mat,
    grass: [f64; 3],
    hue_spread: f64,
    max_saturation: f64,
    brighter: f64,
    out: &mut Mat,
) -> opencv::Result<()> {
    let ranges = line_ranges(grass, hue_spread, max_saturation, brighter);
    ensure(out, hsv.rows(), hsv.cols(), core::CV_8UC1)?;
    let (hsv, out) = (hsv_bytes(hsv)?, out.data_bytes_mut()?);
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the processor has AVX2, checked just above.
        unsafe { in_either_avx2(hsv, &ranges, out) };
        return Ok(());
    }
    in_either(hsv, &ranges, out);
    Ok(())
}

/// [`line_colour_mask`]'s two ranges: the grass's hue, and the bright grey.
fn line_ranges(
    grass: [f64; 3],
    hue_spread: f64,
    max_saturation: f64,
    brighter: f64,
) -> [ByteRanges; 2] {
    let (hue, value) = (grass[0], grass[2]);
    let (hue_lo, hue_hi) = range_bounds(
        [(hue - hue_spread).max(0.0), 0.0, 0.0],
        [(hue + hue_spread).min(HUE_RANGE), 255.0, 255.0],
    );
    let (grey_lo, grey_hi) = range_bounds(
        [0.0, 0.0, (value + brighter).min(250.0)],
        [HUE_RANGE, max_saturation, 255.0],
    );
    [
        ByteRanges::new(hue_lo, hue_hi),
        ByteRanges::new(grey_lo, grey_hi),
    ]
}

/// A pixel's three channels each within a range of bytes: `value - low <= span` (wrapping),
/// and nothing within when a channel's range is empty.
#[derive(Debug, Clone, Copy)]
struct ByteRanges {
    low: [u8; 3],
    span: [u8; 3],
    /// 1, or 0 for an empty range.
    any: u8,
}

impl ByteRanges {
    /// From [`range_bounds`]: each bound 0..=255, or `(1, 0)` for an empty range.
    fn new(lo: [i32; 3], hi: [i32; 3]) -> Self {
        let any = (0..3).all(|k| lo[k] <= hi[k]);
        let byte = |v: i32| v.clamp(0, 255) as u8;
        Self {
            low: lo.map(byte),
            span: std::array::from_fn(|k| byte(hi[k]).wrapping_sub(byte(lo[k]))),
            any: u8::from(any),
        }
    }

    #[inline(always)]
    fn holds(&self, px: &[u8]) -> u8 {
        let within = |k: usize| u8::from(px[k].wrapping_sub(self.low[k]) <= self.span[k]);
        within(0) & within(1) & within(2) & self.any
    }
}

/// The colour pass sixteen pixels at a time: each pixel's verdict and coarse bin gathered
/// from [`Verdicts`]' combined table, the masks made and the sums taken in vector registers,
/// the coarse bins counted one by one. Returns the pitch pixels and the pitch pixels' sums
/// of hue, saturation and value. `hsv` is a whole number of 48 bytes, the masks of 16.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn colour_pass_avx2(
    hsv: &[u8],
    verdicts: &Verdicts,
    pitch_mask: &mut [u8],
    skin_mask: &mut [u8],
    coarse: &mut [u32; COARSE_NONE + 1],
) -> [u64; 4] {
    use crate::shuffle::{channels, store};
    use std::arch::x86_64::*;

    let table = verdicts.with_coarse.as_ptr().cast::<i32>();
    let (mut pitch_pixels, mut sums) = (0u64, [_mm_setzero_si128(); 3]);
    let mut bins = [0u8; 16];
    // Neighbouring pixels fall in one bin (the grass's): each counted in its own copy of
    // the histogram, added at the end, so that the increments do not wait on one another
    // (0.19-0.21 ms less than with one copy in each of three interleaved pairs of timings of
    // the pass over a 640x360 image: 0.43-0.68 ms against 0.62-0.89; 2026-12-24).
    let mut counts = [[0u32; COARSE_NONE + 1]; COPIES];
    let pixels = hsv.chunks_exact(48);
    let masks = pitch_mask
        .chunks_exact_mut(16)
        .zip(skin_mask.chunks_exact_mut(16));
    for (px, (pitch_out, skin_out)) in pixels.zip(masks) {
        let [h, s, v] = channels(px);
        // h << 5 | s >> 3, below 8192.
        let index = _mm256_or_si256(
            _mm256_slli_epi16::<5>(_mm256_cvtepu8_epi16(h)),
            _mm256_srli_epi16::<{ SAT_SHIFT as i32 }>(_mm256_cvtepu8_epi16(s)),
        );
        let gather = |half: __m128i| {
            // SAFETY: each index is below 8192, and the table holds 8193 entries of two
            // bytes: the four bytes read at an entry's two lie inside it.
            let both = unsafe { _mm256_i32gather_epi32::<2>(table, _mm256_cvtepu16_epi32(half)) };
            _mm256_and_si256(both, _mm256_set1_epi32(0xffff))
        };
        let low = gather(_mm256_castsi256_si128(index));
        let high = gather(_mm256_extracti128_si256::<1>(index));
        // Sixteen entries back in order (the pack works within each 128-bit half).
        let entries = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packus_epi32(low, high));
        let to_bytes = |x: __m256i| {
            _mm_packus_epi16(_mm256_castsi256_si128(x), _mm256_extracti128_si256::<1>(x))
        };
        let verdict = to_bytes(_mm256_and_si256(entries, _mm256_set1_epi16(3)));
        let one = _mm_set1_epi8(1);
        let pitch = _mm_cmpeq_epi8(_mm_and_si128(verdict, one), one);
        let skin = _mm_cmpeq_epi8(_mm_and_si128(verdict, _mm_set1_epi8(2)), _mm_set1_epi8(2));
        store(pitch, pitch_out);
        store(skin, skin_out);
        pitch_pixels += u64::from((_mm_movemask_epi8(pitch) as u32).count_ones());
        for (sum, channel) in sums.iter_mut().zip([h, s, v]) {
            let kept = _mm_and_si128(channel, pitch);
            *sum = _mm_add_epi64(*sum, _mm_sad_epu8(kept, _mm_setzero_si128()));
        }
        store(to_bytes(_mm256_srli_epi16::<2>(entries)), &mut bins);
        for (k, &bin) in bins.iter().enumerate() {
            counts[k % COPIES][usize::from(bin)] += 1;
        }
    }
    for copy in &counts {
        for (slot, n) in coarse.iter_mut().zip(copy) {
            *slot += n;
        }
    }
    let total = |sum: __m128i| {
        let mut lanes = [0u64; 2];
        // SAFETY: an unaligned store of 16 bytes into a 16-byte array.
        unsafe { _mm_storeu_si128(lanes.as_mut_ptr().cast(), sum) };
        lanes[0] + lanes[1]
    };
    [pitch_pixels, total(sums[0]), total(sums[1]), total(sums[2])]
}

/// Each pixel of `hsv` 255 in `out` when within either range, else 0.
#[inline(always)]
fn in_either(hsv: &[u8], ranges: &[ByteRanges; 2], out: &mut [u8]) {
    for (px, o) in hsv.chunks_exact(3).zip(out.iter_mut()) {
        *o = 0u8.wrapping_sub(ranges[0].holds(px) | ranges[1].holds(px));
    }
}

/// [`in_either`] in the compiler's AVX2 code (the same comparisons).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn in_either_avx2(hsv: &[u8], ranges: &[ByteRanges; 2], out: &mut [u8]) {
    in_either(hsv, ranges, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Vector, no_array};
    use opencv::imgproc;

    /// A seeded HSV-like image: hue 0..180 (and a few out of range), any saturation and value.
    fn image(rows: i32, cols: i32, seed: u32) -> Mat {
        let mut m =
            Mat::new_rows_cols_with_default(rows, cols, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        let mut state = seed;
        for (i, b) in m.data_bytes_mut().unwrap().iter_mut().enumerate() {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let r = (state >> 24) as u8;
            *b = if i % 3 == 0 && r < 250 { r % 180 } else { r };
        }
        m
    }

    /// The tables by hue and saturation group give every (hue, saturation) pair its own bin's
    /// entry: both histograms' saturation bins are whole groups.
    #[test]
    fn tables_by_group_hold_every_value_pair() {
        let (fine, coarse) = (FineIndex::new(), CoarseIndex::new());
        assert!(fine.sat_is_grouped() && coarse.sat_is_grouped());
        let mut by_fine = ByValue::zeroed();
        // Each fine slot by its number mod 251 (the slots of a row of hue bins all differ).
        by_fine.fill(&fine, |slot| (slot % 251) as u8);
        let bins = HsBins::default();
        for h in 0..=255u8 {
            for s in 0..=255u8 {
                assert_eq!(by_fine.at(h, s), (fine.of(h, s) % 251) as u8, "h {h} s {s}");
                assert_eq!(
                    usize::from(bins.coarse.at(h, s)),
                    coarse.of(h, s).min(COARSE_NONE),
                    "h {h} s {s}"
                );
            }
        }
        // A saturation table that splits a group is seen.
        let mut split = FineIndex::new();
        split.sat[9] = split.sat[8] + 1;
        assert!(!split.sat_is_grouped());
    }

    /// A histogram with fractional, tied-half, negative and saturating bins.
    fn histogram() -> Mat {
        let mut h = Mat::new_rows_cols_with_default(
            HUE_BINS as i32,
            SAT_BINS as i32,
            core::CV_32FC1,
            Scalar::all(0.0),
        )
        .unwrap();
        for (i, v) in h.data_typed_mut::<f32>().unwrap().iter_mut().enumerate() {
            *v = match i % 7 {
                0 => 40.5,
                1 => 41.5,
                2 => 300.0,
                3 => -3.0,
                _ => (i as f32 * 37.3) % 260.0,
            };
        }
        h
    }

    fn opencv_back_project(hsv: &Mat, hist: &Mat) -> Mat {
        let images = Vector::<Mat>::from_iter([hsv.clone()]);
        let mut out = Mat::default();
        imgproc::calc_back_project(
            &images,
            &Vector::from_slice(&[0, 1]),
            hist,
            &mut out,
            &Vector::from_slice(&[0.0f32, 180.0, 0.0, 256.0]),
            1.0,
        )
        .unwrap();
        out
    }

    fn opencv_histogram(hsv: &Mat, mask: &impl core::ToInputArray, bins: [i32; 2]) -> Mat {
        let images = Vector::<Mat>::from_iter([hsv.clone()]);
        let mut out = Mat::default();
        imgproc::calc_hist(
            &images,
            &Vector::from_slice(&[0, 1]),
            mask,
            &mut out,
            &Vector::from_slice(&bins),
            &Vector::from_slice(&[0.0f32, 180.0, 0.0, 256.0]),
            false,
        )
        .unwrap();
        out
    }

    fn threshold(m: &Mat, above: f64) -> Mat {
        let mut out = Mat::default();
        imgproc::threshold(m, &mut out, above, 255.0, imgproc::THRESH_BINARY).unwrap();
        out
    }

    fn same_bytes(a: &Mat, b: &Mat, what: &str) {
        assert_eq!(a.size().unwrap(), b.size().unwrap(), "{what}: size");
        assert_eq!(a.typ(), b.typ(), "{what}: type");
        let differ = a
            .data_bytes()
            .unwrap()
            .iter()
            .zip(b.data_bytes().unwrap())
            .filter(|(x, y)| x != y)
            .count();
        assert_eq!(differ, 0, "{what}: {differ} bytes differ from OpenCV's");
    }

    #[test]
    fn one_pass_gives_what_opencv_gives_call_by_call() {
        let bins = HsBins::default();
        let hist = histogram();
        let model = Likelihoods::of_histogram(&hist).unwrap();
        let mut skin_hist = Mat::default();
        core::flip(&hist, &mut skin_hist, 0).unwrap();
        let skin = Likelihoods::of_histogram(&skin_hist).unwrap();
        for (rows, cols, seed) in [(360, 640, 1), (37, 53, 2), (1, 1, 3)] {
            let hsv = image(rows, cols, seed);
            let (mut pitch_mask, mut skin_mask) = (Mat::default(), Mat::default());
            let mut verdicts = Verdicts::default();
            verdicts.fill(&bins, &model, 40.0, &skin, 120.5);
            let counts = bins
                .pitch_and_skin(&hsv, &verdicts, &mut pitch_mask, &mut skin_mask)
                .unwrap();
            let want_pitch = threshold(&opencv_back_project(&hsv, &hist), 40.0);
            same_bytes(&pitch_mask, &want_pitch, "pitch mask");
            same_bytes(
                &skin_mask,
                &threshold(&opencv_back_project(&hsv, &skin_hist), 120.5),
                "skin mask",
            );
            assert_eq!(
                counts.pitch_pixels,
                core::count_non_zero(&want_pitch).unwrap() as u64
            );
            let mean = core::mean(&hsv, &want_pitch).unwrap();
            let got = counts.pitch_mean();
            for k in 0..3 {
                assert_eq!(got[k].to_bits(), mean[k].to_bits(), "mean channel {k}");
            }
            let mut coarse = Mat::default();
            counts.coarse_into(&mut coarse).unwrap();
            same_bytes(
                &coarse,
                &opencv_histogram(&hsv, &no_array(), [16, 8]),
                "coarse histogram",
            );
            let mut projected = Mat::default();
            bins.back_project(&hsv, &model, &mut projected).unwrap();
            same_bytes(
                &projected,
                &opencv_back_project(&hsv, &hist),
                "back-projection",
            );
            let mut masked = Mat::default();
            bins.histogram(&hsv, &want_pitch, &mut masked).unwrap();
            same_bytes(
                &masked,
                &opencv_histogram(&hsv, &want_pitch, [30, 32]),
                "masked histogram",
            );
            // A mask of runs as the track mask's (words all set, all clear, and mixed; set
            // bytes other than 255).
            let mut runs =
                Mat::new_rows_cols_with_default(rows, cols, core::CV_8UC1, Scalar::all(0.0))
                    .unwrap();
            for (i, m) in runs.data_bytes_mut().unwrap().iter_mut().enumerate() {
                let (y, x) = (i / cols as usize, i % cols as usize);
                *m = match (x * 7 / cols as usize, y % 5) {
                    (0, _) | (6, _) => 0,
                    (3, 0) => (x % 3) as u8,
                    (2, _) => 1,
                    _ => 255,
                };
            }
            bins.histogram(&hsv, &runs, &mut masked).unwrap();
            same_bytes(
                &masked,
                &opencv_histogram(&hsv, &runs, [30, 32]),
                "histogram under runs",
            );
        }
    }

    #[test]
    fn line_colour_mask_is_opencvs_two_ranges() {
        let hsv = image(90, 160, 7);
        // Fractional, tied-half and out-of-range means.
        for grass in [
            [40.3, 120.0, 90.0],
            [35.5, 10.0, 230.5],
            [4.5, 0.0, 0.0],
            [178.0, 255.0, 255.0],
            [0.0, 0.0, 0.0],
            // A hue past the range: its hue range is empty (190..180).
            [200.0, 50.0, 240.0],
        ] {
            let mut got = Mat::default();
            line_colour_mask(&hsv, grass, 10.0, 40.0, 20.0, &mut got).unwrap();
            // The plain code gives the bytes the processor's code gave.
            let mut plain = got.clone();
            let ranges = line_ranges(grass, 10.0, 40.0, 20.0);
            in_either(
                hsv.data_bytes().unwrap(),
                &ranges,
                plain.data_bytes_mut().unwrap(),
            );
            same_bytes(&plain, &got, &format!("plain line mask for {grass:?}"));
            let (hue, value) = (grass[0], grass[2]);
            let (mut a, mut b, mut want) = (Mat::default(), Mat::default(), Mat::default());
            core::in_range(
                &hsv,
                &Scalar::new((hue - 10.0).max(0.0), 0.0, 0.0, 0.0),
                &Scalar::new((hue + 10.0).min(180.0), 255.0, 255.0, 0.0),
                &mut a,
            )
            .unwrap();
            core::in_range(
                &hsv,
                &Scalar::new(0.0, 0.0, (value + 20.0).min(250.0), 0.0),
                &Scalar::new(180.0, 40.0, 255.0, 0.0),
                &mut b,
            )
            .unwrap();
            core::bitwise_or(&a, &b, &mut want, &no_array()).unwrap();
            same_bytes(&got, &want, &format!("line mask for {grass:?}"));
        }
    }

    #[test]
    fn bad_images_are_refused() {
        let bins = HsBins::default();
        let model = Likelihoods([0; HUE_BINS * SAT_BINS]);
        let gray = Mat::new_rows_cols_with_default(4, 4, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let mut out = Mat::default();
        assert!(bins.back_project(&gray, &model, &mut out).is_err());
        let hsv = image(4, 4, 1);
        let small = Mat::new_rows_cols_with_default(2, 2, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        assert!(bins.histogram(&hsv, &small, &mut out).is_err());
        let wrong =
            Mat::new_rows_cols_with_default(3, 3, core::CV_32FC1, Scalar::all(0.0)).unwrap();
        assert!(Likelihoods::of_histogram(&wrong).is_err());
    }
}
