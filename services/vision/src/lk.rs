//! Pyramidal Lucas-Kanade: OpenCV 4.6's `calcOpticalFlowPyrLK` on pyramids that
//! `buildOpticalFlowPyramid` builds with their derivatives, point for point and bit for bit
//! (each point's window, its gradient matrix, each iteration's step, where it stops and
//! whether it is lost), for an 11 x 11 window.
//!
//! OpenCV adds the window's products in `float`: four SSE lanes for the first eight columns
//! of each row, one running sum for the last three, and at the end the running sum plus the
//! lanes; where a sum passes 2^24 its rounding depends on that order, so the same additions
//! are made here in the same order. The pyramid's Scharr derivatives are not built for the
//! whole of each level: they are worked out where a window reads them, as OpenCV's
//! `calcScharrDeriv` would (zero outside the image, as its border). OpenCV's error measure
//! (the mean difference over the window) is not worked out, as it is not when no error
//! array is asked for.

use opencv::core::{self, Mat, MatTraitConst, Point2f};

/// The window's side, pixels.
pub const WINDOW: i32 = 11;
const W: usize = WINDOW as usize;
/// OpenCV's bilinear weights are fixed point with 14 bits; the image window keeps five
/// fractional bits of its values, the derivatives none.
const W_BITS: u32 = 14;
const I_SHIFT: u32 = W_BITS - 5;
const FLT_SCALE: f32 = 1.0 / (1u32 << 20) as f32;
/// The columns of a row OpenCV adds in SSE lanes (the rest one at a time).
const LANES_END: usize = W / 8 * 8;

/// Where a point's iterations stop, as OpenCV's `TermCriteria::COUNT + EPS`: after
/// `max_count`, or once a step is `epsilon` long or less (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Criteria {
    pub max_count: u32,
    pub epsilon: f64,
}

/// One level of a pyramid: its image, with at least [`WINDOW`] pixels of border on every
/// side.
#[derive(Debug, Clone, Copy)]
struct Level {
    image: *const u8,
    image_step: isize,
    cols: i32,
    rows: i32,
}

/// A pyramid of one gray image, as `buildOpticalFlowPyramid` builds it for an 11 px window
/// (reflected borders), without its derivatives: each level OpenCV's `pyrDown` of the one
/// before, each in a buffer of its own with [`WINDOW`] pixels of border on every side
/// reflected from the level's own pixels (`BORDER_REFLECT_101`), byte for byte. Built in Rust:
/// OpenCV's allocated some ten times a frame.
#[derive(Debug, Default)]
pub struct Pyramid {
    /// Each level's buffer, border and all, kept from frame to frame.
    buffers: Vec<Vec<u8>>,
    levels: Vec<Level>,
    /// `pyrDown`'s rows between its passes.
    rows: PyrRows,
}

// The levels point into `buffers`, which the pyramid owns and changes only in `build`.
unsafe impl Send for Pyramid {}

impl Pyramid {
    /// Builds the pyramid of `gray` (one byte a pixel) with up to `max_level` halvings: as
    /// OpenCV, it stops before a level no larger than the window.
    pub fn build(&mut self, gray: &Mat, max_level: i32) -> opencv::Result<()> {
        self.levels.clear();
        if gray.typ() != core::CV_8UC1 {
            return Err(unexpected(format!(
                "an image of type {}, not one byte a pixel",
                gray.typ()
            )));
        }
        let (mut cols, mut rows) = (gray.cols(), gray.rows());
        if cols <= WINDOW || rows <= WINDOW {
            return Err(unexpected(format!(
                "an image of {cols}x{rows}, not larger than the {WINDOW} px window"
            )));
        }
        let b = WINDOW as usize;
        for level in 0..=max_level.max(0) as usize {
            let (w, h) = (cols as usize, rows as usize);
            let stride = w + 2 * b;
            if self.buffers.len() <= level {
                self.buffers.push(Vec::new());
            }
            let (done, rest) = self.buffers.split_at_mut(level);
            let buffer = &mut rest[0];
            buffer.resize(stride * (h + 2 * b), 0);
            if level == 0 {
                let step = gray.step1(0)?;
                // SAFETY: a one-byte `Mat` of `rows` rows `step` apart, each `cols` long.
                let src = unsafe { std::slice::from_raw_parts(gray.data(), step * (h - 1) + w) };
                for y in 0..h {
                    let at = (y + b) * stride + b;
                    buffer[at..at + w].copy_from_slice(&src[y * step..y * step + w]);
                }
            } else {
                let below = &self.levels[level - 1];
                let (pw, ph) = (below.cols as usize, below.rows as usize);
                let pstride = pw + 2 * b;
                let prev = &done[level - 1][b * pstride + b..];
                pyr_down(
                    prev,
                    pstride,
                    pw,
                    ph,
                    &mut buffer[b * stride + b..],
                    stride,
                    w,
                    h,
                    &mut self.rows,
                );
            }
            reflect_border(buffer, stride, w, h, b);
            self.levels.push(Level {
                // SAFETY: the level's first pixel, `b` rows and columns into its buffer.
                image: unsafe { buffer.as_ptr().add(b * stride + b) },
                image_step: stride as isize,
                cols,
                rows,
            });
            (cols, rows) = ((cols + 1) / 2, (rows + 1) / 2);
            if cols <= WINDOW || rows <= WINDOW {
                break;
            }
        }
        Ok(())
    }

    pub fn clear(&mut self) {
        self.levels.clear();
    }

    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// The size of level 0 (the image itself), if built.
    pub fn size(&self) -> Option<(i32, i32)> {
        self.levels.first().map(|l| (l.cols, l.rows))
    }
}

fn unexpected(message: String) -> opencv::Error {
    opencv::Error::new(core::StsInternal, message)
}

/// `BORDER_REFLECT_101`'s index for `i` in `0..n` and `n - 1` beyond at most (`n` > 1).
#[inline]
fn reflect101(i: isize, n: isize) -> usize {
    let i = if i < 0 { -i } else { i };
    (if i >= n { 2 * (n - 1) - i } else { i }) as usize
}

/// The `b` pixels about a `w` x `h` image at (`b`, `b`) of a buffer `stride` wide, reflected
/// from the image's own pixels, as `copyMakeBorder` with `BORDER_REFLECT_101 |
/// BORDER_ISOLATED` fills them (the image more than `b` pixels each way).
fn reflect_border(buffer: &mut [u8], stride: usize, w: usize, h: usize, b: usize) {
    for y in b..b + h {
        let row = &mut buffer[y * stride..(y + 1) * stride];
        for k in 1..=b {
            row[b - k] = row[b + k];
            row[b + w - 1 + k] = row[b + w - 1 - k];
        }
    }
    for k in 1..=b {
        buffer.copy_within((b + k) * stride..(b + k + 1) * stride, (b - k) * stride);
        let (from, to) = (b + h - 1 - k, b + h - 1 + k);
        buffer.copy_within(from * stride..(from + 1) * stride, to * stride);
    }
}

/// `pyr_down`'s rows between its passes, kept from frame to frame.
#[derive(Debug, Default)]
struct PyrRows {
    /// Five source rows filtered down the columns, full width.
    column: Vec<u16>,
    /// Its even and odd columns, from two and one before the first (reflected).
    even: Vec<u16>,
    odd: Vec<u16>,
}

/// OpenCV's `pyrDown` of a one-byte image (`pw` x `ph` at `src`, `src_stride` apart) into
/// `dst` (`w` x `h`, `dst_stride` apart): each pixel the 5x5 binomial (1 4 6 4 1 each way) of
/// the pixels about twice its position, `BORDER_REFLECT_101`, `(sum + 128) >> 8`. The sums are
/// whole numbers (at most 65,280: `u16`), so any order of adding them gives OpenCV's: here
/// down the columns first (full rows, a loop the compiler vectorises), then along the row's
/// even and odd columns split apart (contiguous again).
#[allow(clippy::too_many_arguments)]
fn pyr_down(
    src: &[u8],
    src_stride: usize,
    pw: usize,
    ph: usize,
    dst: &mut [u8],
    dst_stride: usize,
    w: usize,
    h: usize,
    rows: &mut PyrRows,
) {
    let PyrRows { column, even, odd } = rows;
    column.resize(pw, 0);
    even.resize(w + 2, 0);
    odd.resize(w + 1, 0);
    let row = |y: isize| {
        let at = reflect101(y, ph as isize) * src_stride;
        &src[at..at + pw]
    };
    for y in 0..h {
        let c = 2 * y as isize;
        let (r0, r1, r2, r3, r4) = (row(c - 2), row(c - 1), row(c), row(c + 1), row(c + 2));
        // One length for all: the loop below without a bounds test.
        let (r0, r1, r2, r3, r4) = (&r0[..pw], &r1[..pw], &r2[..pw], &r3[..pw], &r4[..pw]);
        for (x, c) in column[..pw].iter_mut().enumerate() {
            *c = u16::from(r0[x])
                + 4 * u16::from(r1[x])
                + 6 * u16::from(r2[x])
                + 4 * u16::from(r3[x])
                + u16::from(r4[x]);
        }
        // even[i] is column 2i - 2, odd[i] column 2i - 1: the pairs inside the row as they
        // lie, the few before and after it reflected.
        let pairs = pw / 2;
        for ((e, o), pair) in even[1..]
            .iter_mut()
            .zip(odd[1..].iter_mut())
            .zip(column.chunks_exact(2))
        {
            (*e, *o) = (pair[0], pair[1]);
        }
        (even[0], odd[0]) = (column[2], column[1]);
        for (i, e) in even.iter_mut().enumerate().skip(pairs + 1) {
            *e = column[reflect101(2 * i as isize - 2, pw as isize)];
        }
        for (i, o) in odd.iter_mut().enumerate().skip(pairs + 1) {
            *o = column[reflect101(2 * i as isize - 1, pw as isize)];
        }
        let line = &mut dst[y * dst_stride..y * dst_stride + w];
        let (e0, e1, e2) = (&even[..w], &even[1..w + 1], &even[2..w + 2]);
        let (o0, o1) = (&odd[..w], &odd[1..w + 1]);
        for x in 0..w {
            let sum = e0[x] + 4 * o0[x] + 6 * e1[x] + 4 * o1[x] + e2[x];
            line[x] = ((sum + 128) >> 8) as u8;
        }
    }
}

/// OpenCV's `cvRound` of a float: to nearest, ties to even (the processor's rounding, as
/// OpenCV's `_mm_cvtss_si32`).
#[inline(always)]
fn round(v: f32) -> i32 {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_cvtss_si32, _mm_set_ss};
        // SAFETY: SSE is baseline on x86_64.
        unsafe { _mm_cvtss_si32(_mm_set_ss(v)) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        v.round_ties_even() as i32
    }
}

/// OpenCV's `cvFloor` of a float (truncated, one less where that is above).
#[inline(always)]
fn floor(v: f32) -> i32 {
    let i = v as i32;
    i - ((i as f32) > v) as i32
}

/// Bilinear weights for the fractions `a` (x) and `b` (y), OpenCV's fixed point.
#[inline(always)]
fn weights(a: f32, b: f32) -> [i32; 4] {
    let one = (1u32 << W_BITS) as f32;
    let w00 = round((1.0 - a) * (1.0 - b) * one);
    let w01 = round(a * (1.0 - b) * one);
    let w10 = round((1.0 - a) * b * one);
    [w00, w01, w10, (1 << W_BITS) - w00 - w01 - w10]
}

#[inline(always)]
fn descale(v: i32, n: u32) -> i32 {
    (v + (1 << (n - 1))) >> n
}

/// A row of the window, padded to 16 columns (zero beyond [`W`] in the derivatives).
type Row = [i16; 16];

/// A point's window in the previous image: the Scharr derivatives at its pixels and one
/// more row and column, then its values (five fractional bits) and derivatives by row; the
/// derivatives also as the vector code multiplies them ([`LANE_ORDER`] for the first eight
/// columns, the last three spread one to a 32-bit lane).
#[derive(Debug, Clone)]
#[repr(C, align(16))]
struct Window {
    scharr_x: [Row; W + 1],
    scharr_y: [Row; W + 1],
    values: Halves,
    dx: [Row; W],
    dy: [Row; W],
    lane_dx: Halves,
    lane_dy: Halves,
}

/// Rows of sixteen shorts kept as two planes of eight columns, so that two rows' halves lie
/// together (for AVX2, two rows at a time).
#[derive(Debug, Clone, Default)]
#[repr(C, align(32))]
struct Halves {
    lo: [[i16; 8]; W],
    hi: [[i16; 8]; W],
}

impl Halves {
    #[inline(always)]
    fn get(&self, y: usize, x: usize) -> i16 {
        if x < 8 {
            self.lo[y][x]
        } else {
            self.hi[y][x - 8]
        }
    }

    #[inline(always)]
    fn set(&mut self, y: usize, x: usize, v: i16) {
        if x < 8 {
            self.lo[y][x] = v;
        } else {
            self.hi[y][x - 8] = v;
        }
    }
}

impl Default for Window {
    fn default() -> Self {
        let zero = [[0; 16]; W];
        Self {
            scharr_x: [[0; 16]; W + 1],
            scharr_y: [[0; 16]; W + 1],
            values: Halves::default(),
            dx: zero,
            dy: zero,
            lane_dx: Halves::default(),
            lane_dy: Halves::default(),
        }
    }
}

/// Columns 0..8 of a row reordered so that each pair of neighbours holds the two columns
/// one of OpenCV's mismatch lanes adds (`k` and `k + 4`).
#[cfg(target_arch = "x86_64")]
const LANE_ORDER: [usize; 8] = [0, 4, 1, 5, 2, 6, 3, 7];

/// OpenCV's `float` sums over a window, as its SSE code adds them: four lanes for the first
/// eight columns of each row, one running sum for the last three, and at the end the running
/// sum plus the lanes (0 + 2) + (1 + 3).
#[derive(Debug, Clone, Copy, Default)]
struct OpenCvSum {
    lanes: [f32; 4],
    tail: f32,
}

impl OpenCvSum {
    /// The gradient's lanes take columns `k` and then `k + 4` of a row, one at a time.
    #[inline(always)]
    fn add_row(&mut self, terms: &[i32; W]) {
        for (x, &t) in terms[..LANES_END].iter().enumerate() {
            self.lanes[x % 4] += t as f32;
        }
        for &t in &terms[LANES_END..] {
            self.tail += t as f32;
        }
    }

    /// The mismatch's lanes take columns `k` and `k + 4` of a row added in integers.
    #[inline(always)]
    fn add_row_pairs(&mut self, terms: &[i32; W]) {
        for x in (0..LANES_END).step_by(8) {
            for k in 0..4 {
                self.lanes[k] += (terms[x + k] + terms[x + k + 4]) as f32;
            }
        }
        for &t in &terms[LANES_END..] {
            self.tail += t as f32;
        }
    }

    /// (OpenCV's mismatch lanes reach the total through an interleave that adds zeros, which
    /// change nothing: no sum here is -0.)
    #[inline(always)]
    fn total(&self) -> f32 {
        let l = &self.lanes;
        self.tail + ((l[0] + l[2]) + (l[1] + l[3]))
    }
}

/// The tracker's buffers, kept from frame to frame.
#[derive(Debug)]
pub struct LucasKanade {
    scaled: Vec<[f32; 2]>,
    window: Box<Window>,
    /// SSE4.1 for the windows (else the same integers one at a time).
    vector: bool,
    /// AVX2 for the mismatch, two rows at a time (with `vector`).
    wide: bool,
}

impl Default for LucasKanade {
    fn default() -> Self {
        Self {
            scaled: Vec::new(),
            window: Box::default(),
            vector: vector_available(),
            wide: wide_available(),
        }
    }
}

fn wide_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        vector_available() && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

fn vector_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("sse4.1")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

impl LucasKanade {
    /// Tracks `prev_points` of `prev` into `next`, from the first guesses in `next_points`
    /// (at full scale; OpenCV's `OPTFLOW_USE_INITIAL_FLOW`), over up to `max_level` levels.
    /// `status` is set per point: 0 where the point was lost at the finest level.
    #[allow(clippy::too_many_arguments)]
    pub fn track(
        &mut self,
        prev: &Pyramid,
        next: &Pyramid,
        prev_points: &[Point2f],
        next_points: &mut [Point2f],
        status: &mut Vec<u8>,
        max_level: i32,
        criteria: Criteria,
        min_eigen: f32,
    ) -> opencv::Result<()> {
        if prev_points.len() != next_points.len() {
            return Err(opencv::Error::new(
                core::StsUnmatchedSizes,
                format!(
                    "{} points to track but {} first guesses",
                    prev_points.len(),
                    next_points.len()
                ),
            ));
        }
        if prev.size() != next.size() || prev.is_empty() {
            return Err(opencv::Error::new(
                core::StsUnmatchedSizes,
                format!(
                    "pyramids of {:?} and {:?}: not the same size",
                    prev.size(),
                    next.size()
                ),
            ));
        }
        status.clear();
        status.resize(prev_points.len(), 1);
        let top = max_level
            .min(prev.levels.len() as i32 - 1)
            .min(next.levels.len() as i32 - 1)
            .max(0);
        let criteria = Criteria {
            max_count: criteria.max_count.min(100),
            epsilon: criteria.epsilon.clamp(0.0, 10.0).powi(2),
        };
        for level in (0..=top).rev() {
            let (i, j) = (prev.levels[level as usize], next.levels[level as usize]);
            self.track_level(
                &i,
                &j,
                level,
                top,
                prev_points,
                next_points,
                status,
                criteria,
                min_eigen,
            );
        }
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn track_level(
        &mut self,
        i: &Level,
        j: &Level,
        level: i32,
        top: i32,
        prev_points: &[Point2f],
        next_points: &mut [Point2f],
        status: &mut [u8],
        criteria: Criteria,
        min_eigen: f32,
    ) {
        let scale = (1.0 / (1u32 << level) as f64) as f32;
        self.scaled.clear();
        for (p, q) in prev_points.iter().zip(next_points.iter_mut()) {
            self.scaled.push([p.x * scale, p.y * scale]);
            *q = if level == top {
                Point2f::new(q.x * scale, q.y * scale)
            } else {
                Point2f::new(q.x * 2.0, q.y * 2.0)
            };
        }
        let half = (W as f32 - 1.0) * 0.5;
        let (vector, wide) = (self.vector, self.wide);
        for (k, &[px, py]) in self.scaled.iter().enumerate() {
            // The next point's windows are fetched while this one is worked out: the finest
            // level's image and derivatives are larger than the cache, and the windows lie
            // apart.
            if let Some(&[nx, ny]) = self.scaled.get(k + 1) {
                prefetch(i, floor(nx - half), floor(ny - half), true);
                let guess = next_points[k + 1];
                prefetch(j, floor(guess.x - half), floor(guess.y - half), false);
            }
            let (px, py) = (px - half, py - half);
            let (ix0, iy0) = (floor(px), floor(py));
            if ix0 < -WINDOW || ix0 >= i.cols || iy0 < -WINDOW || iy0 >= i.rows {
                if level == 0 {
                    status[k] = 0;
                }
                continue;
            }
            let win = &mut *self.window;
            let w = weights(px - ix0 as f32, py - iy0 as f32);
            // SAFETY: the window and its one extra row and column lie within the level's
            // border (checked when the pyramid was built; the corner is inside the bounds
            // above).
            let sums = unsafe {
                scharr(vector, i, ix0, iy0, win);
                extract(vector, i, ix0, iy0, w, win)
            };
            let Some(gradient) = Gradient::of(sums, min_eigen) else {
                if level == 0 {
                    status[k] = 0;
                }
                continue;
            };
            let mut at = [next_points[k].x - half, next_points[k].y - half];
            let mut prev_delta = [0f32; 2];
            for iteration in 0..criteria.max_count {
                let (jx0, jy0) = (floor(at[0]), floor(at[1]));
                if jx0 < -WINDOW || jx0 >= j.cols || jy0 < -WINDOW || jy0 >= j.rows {
                    if level == 0 {
                        status[k] = 0;
                    }
                    break;
                }
                let w = weights(at[0] - jx0 as f32, at[1] - jy0 as f32);
                // SAFETY: as for the window above, in the next image.
                let sums = unsafe { mismatch(vector, wide, j, jx0, jy0, w, win) };
                let delta = gradient.step(sums);
                at[0] += delta[0];
                at[1] += delta[1];
                next_points[k] = Point2f::new(at[0] + half, at[1] + half);
                let length2 = delta[0] as f64 * delta[0] as f64 + delta[1] as f64 * delta[1] as f64;
                if length2 <= criteria.epsilon {
                    break;
                }
                // A step back over the last one: the point oscillates, and stops midway.
                if iteration > 0
                    && ((delta[0] + prev_delta[0]).abs() as f64) < 0.01
                    && ((delta[1] + prev_delta[1]).abs() as f64) < 0.01
                {
                    next_points[k].x -= delta[0] * 0.5;
                    next_points[k].y -= delta[1] * 0.5;
                    break;
                }
                prev_delta = delta;
            }
        }
    }
}

/// Asks the processor to fetch the rows of the window at (`x0`, `y0`) of `level` into the
/// cache (with the row and column about it that its derivatives read when `around`); nothing
/// where the window is out of bounds.
#[inline(always)]
fn prefetch(level: &Level, x0: i32, y0: i32, around: bool) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        if x0 < -WINDOW || x0 >= level.cols || y0 < -WINDOW || y0 >= level.rows {
            return;
        }
        let (x0, y0, rows) = if around {
            ((x0 - 1).max(-WINDOW), (y0 - 1).max(-WINDOW), W as i32 + 3)
        } else {
            (x0, y0, W as i32 + 1)
        };
        let last = level.rows + WINDOW - 1;
        for y in y0..(y0 + rows).min(last + 1) {
            // SAFETY: a prefetch does not fault; the address lies within the level's
            // border all the same (the bounds above).
            unsafe {
                let image = level
                    .image
                    .offset(y as isize * level.image_step + x0 as isize);
                _mm_prefetch::<_MM_HINT_T0>(image.cast());
                _mm_prefetch::<_MM_HINT_T0>(image.add(W + 2).cast());
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (level, x0, y0, around);
}

/// The Scharr derivatives of `level` at (`u`, `v`), inside its image, as OpenCV's
/// `calcScharrDeriv` (its rows and columns reflected at the edges, as the image's border is).
///
/// # Safety
/// `u` in `0..level.cols`, `v` in `0..level.rows`, and a border about the image.
#[inline(always)]
unsafe fn scharr_at(level: &Level, u: i32, v: i32) -> (i16, i16) {
    // SAFETY: one pixel about (u, v) lies within the image or its border.
    let p = |du: i32, dv: i32| unsafe {
        *level
            .image
            .offset((v + dv) as isize * level.image_step + (u + du) as isize) as i32
    };
    let t0 = |du: i32| 3 * (p(du, -1) + p(du, 1)) + 10 * p(du, 0);
    let t1 = |du: i32| p(du, 1) - p(du, -1);
    (
        (t0(1) - t0(-1)) as i16,
        (3 * (t1(-1) + t1(1)) + 10 * t1(0)) as i16,
    )
}

/// The derivatives at the window at (`x0`, `y0`) and one more row and column, zero outside
/// the image.
///
/// # Safety
/// `x0` in `-WINDOW..level.cols` and `y0` in `-WINDOW..level.rows`, and the level's border.
unsafe fn scharr(vector: bool, level: &Level, x0: i32, y0: i32, win: &mut Window) {
    #[cfg(target_arch = "x86_64")]
    if vector && sse41::scharr_fits(level, x0, y0) {
        // SAFETY: SSE4.1 is there (`vector`); the window fits (checked).
        return unsafe { sse41::scharr(level, x0, y0, win) };
    }
    let _ = vector;
    for r in 0..=W {
        for c in 0..=W {
            let (u, v) = (x0 + c as i32, y0 + r as i32);
            let (gx, gy) = if u < 0 || u >= level.cols || v < 0 || v >= level.rows {
                (0, 0)
            } else {
                // SAFETY: (u, v) is inside the image.
                unsafe { scharr_at(level, u, v) }
            };
            win.scharr_x[r][c] = gx;
            win.scharr_y[r][c] = gy;
        }
    }
}

/// A window's gradient matrix (OpenCV's `A11`, `A12`, `A22`) and its inverse determinant.
struct Gradient {
    a11: f32,
    a12: f32,
    a22: f32,
    inv_det: f32,
}

impl Gradient {
    /// From the window's sums of `dx dx`, `dx dy`, `dy dy`; `None` where the window is too
    /// flat to track: its smaller eigenvalue (per pixel) below `min_eigen`, or its
    /// determinant below `f32::EPSILON`.
    fn of(sums: [f32; 3], min_eigen: f32) -> Option<Self> {
        let [a11, a12, a22] = sums.map(|s| s * FLT_SCALE);
        let det = a11 * a22 - a12 * a12;
        let min_eig =
            (a22 + a11 - ((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12).sqrt()) / (2 * W * W) as f32;
        if min_eig < min_eigen || det < f32::EPSILON {
            return None;
        }
        Some(Self {
            a11,
            a12,
            a22,
            inv_det: 1.0 / det,
        })
    }

    /// The step for the mismatch sums `b1`, `b2` (the differences times each derivative).
    #[inline]
    fn step(&self, [b1, b2]: [f32; 2]) -> [f32; 2] {
        let (b1, b2) = (b1 * FLT_SCALE, b2 * FLT_SCALE);
        [
            (self.a12 * b2 - self.a22 * b1) * self.inv_det,
            (self.a12 * b1 - self.a11 * b2) * self.inv_det,
        ]
    }
}

/// A window row's image values (five fractional bits): row `y` of `level` from column `x0`,
/// with the bilinear weights `w`.
///
/// # Safety
/// Rows `y` and `y + 1` and columns `x0 ..= x0 + W` lie within the level's border.
#[inline(always)]
unsafe fn image_row(level: &Level, x0: i32, y: i32, w: [i32; 4]) -> [i32; W] {
    let mut out = [0; W];
    // SAFETY: the caller's bounds.
    unsafe {
        let src = level
            .image
            .offset(y as isize * level.image_step + x0 as isize);
        let below = src.offset(level.image_step);
        for (x, v) in out.iter_mut().enumerate() {
            let sum = *src.add(x) as i32 * w[0]
                + *src.add(x + 1) as i32 * w[1]
                + *below.add(x) as i32 * w[2]
                + *below.add(x + 1) as i32 * w[3];
            *v = descale(sum, I_SHIFT);
        }
    }
    out
}

/// Reads the window at (`x0`, `y0`) of `level` with the bilinear weights `w`, and sums its
/// products (`dx dx`, `dx dy`, `dy dy`) as OpenCV does.
///
/// # Safety
/// `x0` in `-WINDOW..level.cols` and `y0` in `-WINDOW..level.rows`, and the level's buffers
/// extend [`WINDOW`] pixels beyond it on every side.
unsafe fn extract(
    vector: bool,
    level: &Level,
    x0: i32,
    y0: i32,
    w: [i32; 4],
    win: &mut Window,
) -> [f32; 3] {
    #[cfg(target_arch = "x86_64")]
    if vector {
        // SAFETY: SSE4.1 is there (`vector`); the bounds are the caller's.
        return unsafe { sse41::extract(level, x0, y0, w, win) };
    }
    let _ = vector;
    let mut sums = [OpenCvSum::default(); 3];
    let (mut xx, mut xy, mut yy) = ([0i32; W], [0i32; W], [0i32; W]);
    for y in 0..W {
        // SAFETY: the caller's bounds.
        let values = unsafe { image_row(level, x0, y0 + y as i32, w) };
        for (x, &v) in values.iter().enumerate() {
            win.values.set(y, x, v as i16);
            let bilinear = |d: &[Row; W + 1]| {
                d[y][x] as i32 * w[0]
                    + d[y][x + 1] as i32 * w[1]
                    + d[y + 1][x] as i32 * w[2]
                    + d[y + 1][x + 1] as i32 * w[3]
            };
            let (dx, dy) = (bilinear(&win.scharr_x), bilinear(&win.scharr_y));
            let (dx, dy) = (descale(dx, W_BITS), descale(dy, W_BITS));
            win.dx[y][x] = dx as i16;
            win.dy[y][x] = dy as i16;
            (xx[x], xy[x], yy[x]) = (dx * dx, dx * dy, dy * dy);
        }
        sums[0].add_row(&xx);
        sums[1].add_row(&xy);
        sums[2].add_row(&yy);
    }
    sums.map(|s| s.total())
}

/// The window's mismatch against the next image at (`x0`, `y0`) with the weights `w`: the
/// differences' sums times each derivative, as OpenCV adds them.
///
/// # Safety
/// As for [`extract`], in the next image.
unsafe fn mismatch(
    vector: bool,
    wide: bool,
    level: &Level,
    x0: i32,
    y0: i32,
    w: [i32; 4],
    win: &Window,
) -> [f32; 2] {
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: AVX2 is there (`wide`); the bounds are the caller's.
        return unsafe { avx2::mismatch(level, x0, y0, w, win) };
    }
    #[cfg(target_arch = "x86_64")]
    if vector {
        // SAFETY: SSE4.1 is there (`vector`); the bounds are the caller's.
        return unsafe { sse41::mismatch(level, x0, y0, w, win) };
    }
    let _ = (vector, wide);
    let mut sums = [OpenCvSum::default(); 2];
    let (mut tx, mut ty) = ([0i32; W], [0i32; W]);
    for y in 0..W {
        // SAFETY: the caller's bounds.
        let values = unsafe { image_row(level, x0, y0 + y as i32, w) };
        for (x, &v) in values.iter().enumerate() {
            let d = v - win.values.get(y, x) as i32;
            (tx[x], ty[x]) = (d * win.dx[y][x] as i32, d * win.dy[y][x] as i32);
        }
        sums[0].add_row_pairs(&tx);
        sums[1].add_row_pairs(&ty);
    }
    sums.map(|s| s.total())
}

#[cfg(target_arch = "x86_64")]
mod sse41 {
    //! The windows eight and four columns at a time: the same integers as the scalar code,
    //! and the same `float` additions in the same order.

    use super::{Halves, I_SHIFT, LANE_ORDER, Level, W, W_BITS, Window};
    use std::arch::x86_64::*;

    /// Columns 0..=11 of a row of bytes in a register's low twelve bytes (no read beyond).
    #[inline(always)]
    pub(super) unsafe fn load12(p: *const u8) -> __m128i {
        // SAFETY: the caller's row has twelve bytes at `p`.
        unsafe {
            let lo = _mm_loadl_epi64(p.cast());
            let hi = _mm_cvtsi32_si128(std::ptr::read_unaligned(p.add(8).cast::<i32>()));
            _mm_unpacklo_epi64(lo, hi)
        }
    }

    /// Weights for `_mm_madd_epi16` over (column, next column) pairs.
    #[inline(always)]
    fn pair(a: i32, b: i32) -> __m128i {
        // SAFETY: SSE2 is baseline on x86_64.
        unsafe { _mm_set1_epi32((b << 16) | (a & 0xffff)) }
    }

    /// The shuffle that puts eight shorts in [`LANE_ORDER`].
    #[inline(always)]
    pub(super) fn lane_order() -> __m128i {
        let mut bytes = [0i8; 16];
        for (i, &c) in LANE_ORDER.iter().enumerate() {
            bytes[2 * i] = 2 * c as i8;
            bytes[2 * i + 1] = 2 * c as i8 + 1;
        }
        // SAFETY: 16 bytes from an array of 16.
        unsafe { _mm_loadu_si128(bytes.as_ptr().cast()) }
    }

    /// Bilinear sums (not yet descaled) of twelve columns given each row's columns (`a`: 0..7,
    /// `a1`: 1..8, `t`: 8..11, `t1`: 9..12) for a row and the row below: columns 0-3, 4-7,
    /// 8-11 in 32 bits.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn bilinear(
        a: __m128i,
        a1: __m128i,
        t: __m128i,
        t1: __m128i,
        b: __m128i,
        b1: __m128i,
        u: __m128i,
        u1: __m128i,
        w0: __m128i,
        w1: __m128i,
    ) -> [__m128i; 3] {
        // SAFETY: SSE2 (the caller's target feature covers it).
        unsafe {
            [
                _mm_add_epi32(
                    _mm_madd_epi16(_mm_unpacklo_epi16(a, a1), w0),
                    _mm_madd_epi16(_mm_unpacklo_epi16(b, b1), w1),
                ),
                _mm_add_epi32(
                    _mm_madd_epi16(_mm_unpackhi_epi16(a, a1), w0),
                    _mm_madd_epi16(_mm_unpackhi_epi16(b, b1), w1),
                ),
                _mm_add_epi32(
                    _mm_madd_epi16(_mm_unpacklo_epi16(t, t1), w0),
                    _mm_madd_epi16(_mm_unpacklo_epi16(u, u1), w1),
                ),
            ]
        }
    }

    /// A row's image values (five fractional bits), columns 0..7 and 8..11.
    #[inline(always)]
    unsafe fn values(
        row: *const u8,
        below: *const u8,
        w0: __m128i,
        w1: __m128i,
    ) -> (__m128i, __m128i) {
        // SAFETY: the caller's rows have twelve bytes; SSE4.1 is the caller's.
        unsafe {
            let (r, s) = (load12(row), load12(below));
            let sums = bilinear(
                _mm_cvtepu8_epi16(r),
                _mm_cvtepu8_epi16(_mm_srli_si128(r, 1)),
                _mm_cvtepu8_epi16(_mm_srli_si128(r, 8)),
                _mm_cvtepu8_epi16(_mm_srli_si128(r, 9)),
                _mm_cvtepu8_epi16(s),
                _mm_cvtepu8_epi16(_mm_srli_si128(s, 1)),
                _mm_cvtepu8_epi16(_mm_srli_si128(s, 8)),
                _mm_cvtepu8_epi16(_mm_srli_si128(s, 9)),
                w0,
                w1,
            );
            let delta = _mm_set1_epi32(1 << (I_SHIFT - 1));
            let v = |x: __m128i| _mm_srai_epi32::<{ I_SHIFT as i32 }>(_mm_add_epi32(x, delta));
            (
                _mm_packs_epi32(v(sums[0]), v(sums[1])),
                _mm_packs_epi32(v(sums[2]), _mm_setzero_si128()),
            )
        }
    }

    /// Whether [`scharr`] reads within the level's border for the window at (`x0`, `y0`):
    /// one pixel about it.
    #[inline(always)]
    pub(super) fn scharr_fits(level: &Level, x0: i32, y0: i32) -> bool {
        x0 > -super::WINDOW
            && x0 <= level.cols - 2
            && y0 > -super::WINDOW
            && y0 <= level.rows - 2
            && level.cols < i16::MAX as i32
    }

    /// [`super::scharr`], a row of twelve at a time.
    ///
    /// # Safety
    /// SSE4.1, [`scharr_fits`], and [`super::scharr`]'s bounds.
    #[target_feature(enable = "sse4.1")]
    pub(super) unsafe fn scharr(level: &Level, x0: i32, y0: i32, win: &mut Window) {
        let step = level.image_step;
        // SAFETY: rows y0 - 1 ..= y0 + W + 1 and columns x0 - 1 ..= x0 + W + 1 lie within
        // the border (`scharr_fits`).
        unsafe {
            let base = level
                .image
                .offset((y0 - 1) as isize * step + (x0 - 1) as isize);
            // Columns x0 - 1 ..= x0 + 6 and x0 + 7 ..= x0 + 12 of a row, widened.
            let load = |k: usize| {
                let p = base.offset(k as isize * step);
                let a = _mm_loadl_epi64(p.cast());
                let b = _mm_loadl_epi64(p.add(6).cast());
                (
                    _mm_cvtepu8_epi16(a),
                    _mm_cvtepu8_epi16(_mm_srli_si128::<2>(b)),
                )
            };
            let (three, ten) = (_mm_set1_epi16(3), _mm_set1_epi16(10));
            let vertical = |a: __m128i, b: __m128i, c: __m128i| {
                _mm_add_epi16(
                    _mm_mullo_epi16(_mm_add_epi16(a, c), three),
                    _mm_mullo_epi16(b, ten),
                )
            };
            let mut keep_lo = _mm_set1_epi16(-1);
            let mut keep_hi = _mm_setr_epi16(-1, -1, -1, -1, 0, 0, 0, 0);
            if x0 < 0 || x0 + W as i32 >= level.cols {
                let u = _mm_set1_epi16(x0 as i16);
                let inside = |u: __m128i| {
                    _mm_and_si128(
                        _mm_cmpgt_epi16(u, _mm_set1_epi16(-1)),
                        _mm_cmpgt_epi16(_mm_set1_epi16(level.cols as i16), u),
                    )
                };
                keep_lo = inside(_mm_add_epi16(u, _mm_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7)));
                keep_hi = _mm_and_si128(
                    keep_hi,
                    inside(_mm_add_epi16(
                        u,
                        _mm_setr_epi16(8, 9, 10, 11, 12, 13, 14, 15),
                    )),
                );
            }
            // Each output column's left, own and right neighbours in a widened row.
            let own =
                |t: (__m128i, __m128i)| (_mm_alignr_epi8::<2>(t.1, t.0), _mm_srli_si128::<2>(t.1));
            let right =
                |t: (__m128i, __m128i)| (_mm_alignr_epi8::<4>(t.1, t.0), _mm_srli_si128::<4>(t.1));
            let (mut above, mut here) = (load(0), load(1));
            for r in 0..=W {
                let below = load(r + 2);
                let v = y0 + r as i32;
                let zero = _mm_setzero_si128();
                let (mut x, mut y) = ((zero, zero), (zero, zero));
                if v >= 0 && v < level.rows {
                    let t0 = (
                        vertical(above.0, here.0, below.0),
                        vertical(above.1, here.1, below.1),
                    );
                    let t1 = (
                        _mm_sub_epi16(below.0, above.0),
                        _mm_sub_epi16(below.1, above.1),
                    );
                    let r0 = right(t0);
                    x = (_mm_sub_epi16(r0.0, t0.0), _mm_sub_epi16(r0.1, t0.1));
                    let (o1, r1) = (own(t1), right(t1));
                    y = (vertical(t1.0, o1.0, r1.0), vertical(t1.1, o1.1, r1.1));
                    x = (_mm_and_si128(x.0, keep_lo), _mm_and_si128(x.1, keep_hi));
                    y = (_mm_and_si128(y.0, keep_lo), _mm_and_si128(y.1, keep_hi));
                }
                store(&mut win.scharr_x[r], x.0, x.1);
                store(&mut win.scharr_y[r], y.0, y.1);
                (above, here) = (here, below);
            }
        }
    }

    /// One derivative's row (x or y), columns 0..7 and 8..11, from both rows' planes.
    #[inline(always)]
    unsafe fn derivative(
        a: __m128i,
        t: __m128i,
        b: __m128i,
        u: __m128i,
        w0: __m128i,
        w1: __m128i,
    ) -> (__m128i, __m128i) {
        // SAFETY: SSSE3/SSE2 (the caller's target feature covers them).
        unsafe {
            let sums = bilinear(
                a,
                _mm_alignr_epi8(t, a, 2),
                t,
                _mm_srli_si128(t, 2),
                b,
                _mm_alignr_epi8(u, b, 2),
                u,
                _mm_srli_si128(u, 2),
                w0,
                w1,
            );
            let delta = _mm_set1_epi32(1 << (W_BITS - 1));
            let v = |x: __m128i| _mm_srai_epi32::<{ W_BITS as i32 }>(_mm_add_epi32(x, delta));
            // Column 11 is outside the window: zero, so that it adds nothing to any sum.
            let keep = _mm_setr_epi16(-1, -1, -1, 0, 0, 0, 0, 0);
            (
                _mm_packs_epi32(v(sums[0]), v(sums[1])),
                _mm_and_si128(_mm_packs_epi32(v(sums[2]), _mm_setzero_si128()), keep),
            )
        }
    }

    /// `sum + p[0] + p[1] + p[2]`, one after the other (OpenCV's running sum of a row's last
    /// three columns).
    #[inline(always)]
    pub(super) unsafe fn add3(sum: __m128, p: __m128) -> __m128 {
        // SAFETY: SSE (the caller's target feature covers it).
        unsafe {
            let s = _mm_add_ss(sum, p);
            let s = _mm_add_ss(s, _mm_shuffle_ps::<0b01>(p, p));
            _mm_add_ss(s, _mm_shuffle_ps::<0b10>(p, p))
        }
    }

    /// The lanes' (0 + 2) + (1 + 3) added to the running sum, as OpenCV's `v_reduce_sum`.
    #[inline(always)]
    pub(super) unsafe fn total(lanes: __m128, tail: __m128) -> f32 {
        // SAFETY: SSE2 (the caller's target feature covers it).
        unsafe {
            let v = _mm_add_ps(
                lanes,
                _mm_castsi128_ps(_mm_srli_si128(_mm_castps_si128(lanes), 8)),
            );
            let v = _mm_add_ps(v, _mm_castsi128_ps(_mm_srli_si128(_mm_castps_si128(v), 4)));
            _mm_cvtss_f32(_mm_add_ss(tail, v))
        }
    }

    #[inline(always)]
    unsafe fn store(row: &mut [i16; 16], lo: __m128i, hi: __m128i) {
        // SAFETY: 32 bytes into a row of 16 shorts.
        unsafe {
            _mm_storeu_si128(row.as_mut_ptr().cast(), lo);
            _mm_storeu_si128(row.as_mut_ptr().add(8).cast(), hi);
        }
    }

    #[inline(always)]
    unsafe fn store_halves(h: &mut Halves, y: usize, lo: __m128i, hi: __m128i) {
        // SAFETY: 16 bytes into each half-row of eight shorts.
        unsafe {
            _mm_storeu_si128(h.lo[y].as_mut_ptr().cast(), lo);
            _mm_storeu_si128(h.hi[y].as_mut_ptr().cast(), hi);
        }
    }

    #[inline(always)]
    pub(super) unsafe fn load_halves(h: &Halves, y: usize) -> (__m128i, __m128i) {
        // SAFETY: 16 bytes from each half-row of eight shorts.
        unsafe {
            (
                _mm_loadu_si128(h.lo[y].as_ptr().cast()),
                _mm_loadu_si128(h.hi[y].as_ptr().cast()),
            )
        }
    }

    #[inline(always)]
    unsafe fn load(row: &[i16; 16]) -> (__m128i, __m128i) {
        // SAFETY: 32 bytes from a row of 16 shorts.
        unsafe {
            (
                _mm_loadu_si128(row.as_ptr().cast()),
                _mm_loadu_si128(row.as_ptr().add(8).cast()),
            )
        }
    }

    /// [`super::extract`], eight and four columns at a time.
    ///
    /// # Safety
    /// SSE4.1, and [`super::extract`]'s bounds.
    #[target_feature(enable = "sse4.1")]
    pub(super) unsafe fn extract(
        level: &Level,
        x0: i32,
        y0: i32,
        w: [i32; 4],
        win: &mut Window,
    ) -> [f32; 3] {
        let (w0, w1) = (pair(w[0], w[1]), pair(w[2], w[3]));
        let order = lane_order();
        let zero = _mm_setzero_ps();
        let (mut l11, mut l12, mut l22) = (zero, zero, zero);
        let (mut t11, mut t12, mut t22) = (zero, zero, zero);
        // SAFETY: rows y0 .. y0 + W + 1, columns x0 .. x0 + W + 1 are within the border.
        unsafe {
            let mut src = level
                .image
                .offset(y0 as isize * level.image_step + x0 as isize);
            let planar = |r: usize| {
                let (x, y) = (load(&win.scharr_x[r]), load(&win.scharr_y[r]));
                [x.0, x.1, y.0, y.1]
            };
            let mut here = planar(0);
            for y in 0..W {
                let (v0, v1) = values(src, src.offset(level.image_step), w0, w1);
                store_halves(&mut win.values, y, v0, v1);
                let below = planar(y + 1);
                let (x0_7, x8_11) = derivative(here[0], here[1], below[0], below[1], w0, w1);
                let (y0_7, y8_11) = derivative(here[2], here[3], below[2], below[3], w0, w1);
                store(&mut win.dx[y], x0_7, x8_11);
                store(&mut win.dy[y], y0_7, y8_11);
                // For the mismatch: the first eight in lane order, the last three one to a
                // 32-bit lane.
                let z = _mm_setzero_si128();
                store_halves(
                    &mut win.lane_dx,
                    y,
                    _mm_shuffle_epi8(x0_7, order),
                    _mm_unpacklo_epi16(x8_11, z),
                );
                store_halves(
                    &mut win.lane_dy,
                    y,
                    _mm_shuffle_epi8(y0_7, order),
                    _mm_unpacklo_epi16(y8_11, z),
                );
                // OpenCV's lanes: columns 0..3, then 4..7, multiplied in float.
                let f = |v: __m128i| _mm_cvtepi32_ps(_mm_cvtepi16_epi32(v));
                let (fx0, fx1, fx2) = (f(x0_7), f(_mm_srli_si128(x0_7, 8)), f(x8_11));
                let (fy0, fy1, fy2) = (f(y0_7), f(_mm_srli_si128(y0_7, 8)), f(y8_11));
                l22 = _mm_add_ps(_mm_mul_ps(fy0, fy0), l22);
                l12 = _mm_add_ps(_mm_mul_ps(fx0, fy0), l12);
                l11 = _mm_add_ps(_mm_mul_ps(fx0, fx0), l11);
                l22 = _mm_add_ps(_mm_mul_ps(fy1, fy1), l22);
                l12 = _mm_add_ps(_mm_mul_ps(fx1, fy1), l12);
                l11 = _mm_add_ps(_mm_mul_ps(fx1, fx1), l11);
                t11 = add3(t11, _mm_mul_ps(fx2, fx2));
                t12 = add3(t12, _mm_mul_ps(fx2, fy2));
                t22 = add3(t22, _mm_mul_ps(fy2, fy2));
                here = below;
                src = src.offset(level.image_step);
            }
            [total(l11, t11), total(l12, t12), total(l22, t22)]
        }
    }

    /// [`super::mismatch`], eight and four columns at a time.
    ///
    /// # Safety
    /// SSE4.1, and [`super::mismatch`]'s bounds.
    #[target_feature(enable = "sse4.1")]
    pub(super) unsafe fn mismatch(
        level: &Level,
        x0: i32,
        y0: i32,
        w: [i32; 4],
        win: &Window,
    ) -> [f32; 2] {
        let zero = _mm_setzero_ps();
        let mut sums = [zero; 4];
        // SAFETY: the caller's bounds; SSE2 for the totals.
        unsafe {
            mismatch_rows(level, x0, y0, w, win, 0..W, &mut sums);
            [total(sums[0], sums[2]), total(sums[1], sums[3])]
        }
    }

    /// The mismatch of window `rows`, into OpenCV's lanes and running sums (b1's lanes, b2's
    /// lanes, b1's running sum, b2's).
    ///
    /// # Safety
    /// SSE4.1, and [`super::mismatch`]'s bounds.
    #[target_feature(enable = "sse4.1")]
    pub(super) unsafe fn mismatch_rows(
        level: &Level,
        x0: i32,
        y0: i32,
        w: [i32; 4],
        win: &Window,
        rows: std::ops::Range<usize>,
        sums: &mut [__m128; 4],
    ) {
        let (w0, w1) = (pair(w[0], w[1]), pair(w[2], w[3]));
        let order = lane_order();
        let [mut l1, mut l2, mut t1, mut t2] = *sums;
        // SAFETY: rows y0 .. y0 + W + 1, columns x0 .. x0 + W + 1 are within the border.
        unsafe {
            let mut src = level
                .image
                .offset((y0 as isize + rows.start as isize) * level.image_step + x0 as isize);
            for y in rows {
                let (v0, v1) = values(src, src.offset(level.image_step), w0, w1);
                let (i0, i1) = load_halves(&win.values, y);
                let d0 = _mm_shuffle_epi8(_mm_sub_epi16(v0, i0), order);
                let d1 = _mm_sub_epi16(v1, i1);
                let d1 = _mm_unpacklo_epi16(d1, d1);
                let (x0_7, x8_11) = load_halves(&win.lane_dx, y);
                let (y0_7, y8_11) = load_halves(&win.lane_dy, y);
                // Each lane: columns k and k + 4 in integers, then in float.
                l1 = _mm_add_ps(l1, _mm_cvtepi32_ps(_mm_madd_epi16(d0, x0_7)));
                l2 = _mm_add_ps(l2, _mm_cvtepi32_ps(_mm_madd_epi16(d0, y0_7)));
                t1 = add3(t1, _mm_cvtepi32_ps(_mm_madd_epi16(d1, x8_11)));
                t2 = add3(t2, _mm_cvtepi32_ps(_mm_madd_epi16(d1, y8_11)));
                src = src.offset(level.image_step);
            }
        }
        *sums = [l1, l2, t1, t2];
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! The mismatch two rows at a time: each 128-bit half of a register one row, as the SSE4.1
    //! code; the rows' sums then added one row after the other, in OpenCV's order.

    use super::sse41::{add3, lane_order, load12, mismatch_rows, total};
    use super::{I_SHIFT, Level, W, Window};
    use std::arch::x86_64::*;

    /// [`super::mismatch`], rows 0..10 two at a time, row 10 by the SSE4.1 code.
    ///
    /// # Safety
    /// AVX2, and [`super::mismatch`]'s bounds.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn mismatch(
        level: &Level,
        x0: i32,
        y0: i32,
        w: [i32; 4],
        win: &Window,
    ) -> [f32; 2] {
        let w0 = _mm256_set1_epi32((w[1] << 16) | (w[0] & 0xffff));
        let w1 = _mm256_set1_epi32((w[3] << 16) | (w[2] & 0xffff));
        let order = {
            let o = lane_order();
            _mm256_set_m128i(o, o)
        };
        let delta = _mm256_set1_epi32(1 << (I_SHIFT - 1));
        let z = _mm256_setzero_si256();
        let zero = _mm_setzero_ps();
        let (mut l1, mut l2, mut t1, mut t2) = (zero, zero, zero, zero);
        let step = level.image_step;
        // SAFETY: rows y0 .. y0 + W + 1, columns x0 .. x0 + W + 1 are within the border.
        unsafe {
            let src = level.image.offset(y0 as isize * step + x0 as isize);
            let mut upper = load12(src);
            for y in (0..W - 1).step_by(2) {
                let (middle, lower) = (
                    load12(src.offset((y as isize + 1) * step)),
                    load12(src.offset((y as isize + 2) * step)),
                );
                // Each half a window row: its image row and the one below.
                let top = _mm256_set_m128i(middle, upper);
                let bottom = _mm256_set_m128i(lower, middle);
                let widen = |r: __m256i| {
                    let r1 = _mm256_srli_si256::<1>(r);
                    (
                        _mm256_unpacklo_epi8(r, z),
                        _mm256_unpacklo_epi8(r1, z),
                        _mm256_unpackhi_epi8(r, z),
                        _mm256_unpackhi_epi8(r1, z),
                    )
                };
                let (a, a1, t, t_1) = widen(top);
                let (b, b1, u, u1) = widen(bottom);
                let sum = |p: __m256i, q: __m256i| {
                    _mm256_srai_epi32::<{ I_SHIFT as i32 }>(_mm256_add_epi32(
                        _mm256_add_epi32(_mm256_madd_epi16(p, w0), _mm256_madd_epi16(q, w1)),
                        delta,
                    ))
                };
                let c0 = sum(_mm256_unpacklo_epi16(a, a1), _mm256_unpacklo_epi16(b, b1));
                let c4 = sum(_mm256_unpackhi_epi16(a, a1), _mm256_unpackhi_epi16(b, b1));
                let c8 = sum(_mm256_unpacklo_epi16(t, t_1), _mm256_unpacklo_epi16(u, u1));
                let v0 = _mm256_packs_epi32(c0, c4);
                let v1 = _mm256_packs_epi32(c8, z);
                let load2 = |h: &[[i16; 8]; W]| _mm256_loadu_si256(h[y].as_ptr().cast());
                let d0 = _mm256_shuffle_epi8(_mm256_sub_epi16(v0, load2(&win.values.lo)), order);
                let d1 = _mm256_sub_epi16(v1, load2(&win.values.hi));
                let d1 = _mm256_unpacklo_epi16(d1, d1);
                let p1 = _mm256_cvtepi32_ps(_mm256_madd_epi16(d0, load2(&win.lane_dx.lo)));
                let p2 = _mm256_cvtepi32_ps(_mm256_madd_epi16(d0, load2(&win.lane_dy.lo)));
                let q1 = _mm256_cvtepi32_ps(_mm256_madd_epi16(d1, load2(&win.lane_dx.hi)));
                let q2 = _mm256_cvtepi32_ps(_mm256_madd_epi16(d1, load2(&win.lane_dy.hi)));
                // Row y, then row y + 1.
                l1 = _mm_add_ps(
                    _mm_add_ps(l1, _mm256_castps256_ps128(p1)),
                    _mm256_extractf128_ps::<1>(p1),
                );
                l2 = _mm_add_ps(
                    _mm_add_ps(l2, _mm256_castps256_ps128(p2)),
                    _mm256_extractf128_ps::<1>(p2),
                );
                t1 = add3(
                    add3(t1, _mm256_castps256_ps128(q1)),
                    _mm256_extractf128_ps::<1>(q1),
                );
                t2 = add3(
                    add3(t2, _mm256_castps256_ps128(q2)),
                    _mm256_extractf128_ps::<1>(q2),
                );
                upper = lower;
            }
            let mut sums = [l1, l2, t1, t2];
            mismatch_rows(level, x0, y0, w, win, W - 1..W, &mut sums);
            [total(sums[0], sums[2]), total(sums[1], sums[3])]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{MatTraitManual, Point, Scalar, Size, TermCriteria, Vector};
    use opencv::imgproc;
    use opencv::video;

    /// Seeded texture: smooth noise with hard-edged blocks (derivative sums far past 2^24).
    fn texture(w: i32, h: i32, seed: u32, dx: f32, dy: f32, contrast: u8) -> Mat {
        let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let cols = w as usize;
        let noise = |x: i32, y: i32| -> u32 {
            let mut s =
                (x as u32).wrapping_mul(73_856_093) ^ (y as u32).wrapping_mul(19_349_663) ^ seed;
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            s >> 28
        };
        for (i, b) in m.data_bytes_mut().unwrap().iter_mut().enumerate() {
            let (x, y) = ((i % cols) as f32 - dx, (i / cols) as f32 - dy);
            let (xi, yi) = (x.floor() as i32, y.floor() as i32);
            let block = ((xi.div_euclid(9) + yi.div_euclid(7)) % 3 == 0) as u32;
            let smooth = (60.0 + 40.0 * (x * 0.11).sin() * (y * 0.07).cos()) as u32;
            *b = (smooth + noise(xi, yi) + block * contrast as u32).min(255) as u8;
        }
        m
    }

    fn pyramid(gray: &Mat) -> Pyramid {
        let mut p = Pyramid::default();
        p.build(gray, 3).unwrap();
        p
    }

    #[test]
    fn the_pyramid_is_opencvs_byte_for_byte_borders_and_all() {
        // The flow's sizes at 1080p and 720p, odd sizes, and sizes where the levels stop
        // early; one pyramid built again at another size, as after a cut.
        let mut ours = Pyramid::default();
        let sizes = [
            (640, 360),
            (427, 240),
            (641, 359),
            (97, 53),
            (25, 24),
            (23, 100),
            (12, 12),
        ];
        for (seed, &(w, h)) in sizes.iter().enumerate() {
            let gray = texture(w, h, seed as u32, 0.3, 0.0, 200);
            ours.build(&gray, 3).unwrap();
            let theirs = opencv_pyramid(&gray, false);
            assert_eq!(ours.levels.len(), theirs.len(), "{w}x{h}");
            for (k, level) in ours.levels.iter().enumerate() {
                let want = theirs.get(k).unwrap();
                let (mut whole, mut offset) = (Size::default(), Point::default());
                want.locate_roi(&mut whole, &mut offset).unwrap();
                assert_eq!((offset.x, offset.y), (WINDOW, WINDOW));
                assert_eq!((level.cols, level.rows), (want.cols(), want.rows()));
                let step = want.step1(0).unwrap() as isize;
                for y in -WINDOW..level.rows + WINDOW {
                    for x in -WINDOW..level.cols + WINDOW {
                        let at = y as isize * step + x as isize;
                        let ours_at = y as isize * level.image_step + x as isize;
                        // SAFETY: inside each buffer, border and all.
                        let (a, b) =
                            unsafe { (*level.image.offset(ours_at), *want.data().offset(at)) };
                        assert_eq!(a, b, "{w}x{h}, level {k}, at ({x}, {y})");
                    }
                }
            }
        }
        let err = ours
            .build(&texture(11, 40, 1, 0.3, 0.0, 200), 3)
            .unwrap_err();
        assert!(err.message.contains("window"), "{}", err.message);
    }

    /// Points over the whole image and beyond its edges, each with a first guess.
    fn points(
        w: i32,
        h: i32,
        seed: u64,
        count: usize,
        guess: [f32; 2],
        spread: f32,
    ) -> (Vec<Point2f>, Vec<Point2f>) {
        let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        let mut next = move || {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            (s.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut prev = Vec::new();
        let mut first = Vec::new();
        for _ in 0..count {
            let p = Point2f::new(
                next() * (w + 30) as f32 - 15.0,
                next() * (h + 30) as f32 - 15.0,
            );
            prev.push(p);
            first.push(Point2f::new(
                p.x + guess[0] + (next() - 0.5) * spread,
                p.y + guess[1] + (next() - 0.5) * spread,
            ));
        }
        (prev, first)
    }

    /// OpenCV's own pyramid of `gray`, as ours is built.
    fn opencv_pyramid(gray: &Mat, with_derivatives: bool) -> Vector<Mat> {
        let mut levels = Vector::<Mat>::new();
        video::build_optical_flow_pyramid(
            gray,
            &mut levels,
            Size::new(WINDOW, WINDOW),
            3,
            with_derivatives,
            core::BORDER_REFLECT_101,
            core::BORDER_CONSTANT,
            with_derivatives,
        )
        .unwrap();
        levels
    }

    fn opencv_track(
        prev: &Mat,
        next: &Mat,
        points: &[Point2f],
        first: &[Point2f],
    ) -> (Vec<Point2f>, Vec<u8>) {
        let prev_points = Vector::<Point2f>::from_slice(points);
        let mut next_points = Vector::<Point2f>::from_slice(first);
        let mut status = Vector::<u8>::new();
        video::calc_optical_flow_pyr_lk(
            &opencv_pyramid(prev, false),
            &opencv_pyramid(next, false),
            &prev_points,
            &mut next_points,
            &mut status,
            &mut core::no_array(),
            Size::new(WINDOW, WINDOW),
            3,
            TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 20, 0.01).unwrap(),
            video::OPTFLOW_USE_INITIAL_FLOW,
            1e-4,
        )
        .unwrap();
        (next_points.as_slice().to_vec(), status.as_slice().to_vec())
    }

    fn our_track(
        lk: &mut LucasKanade,
        prev: &Pyramid,
        next: &Pyramid,
        points: &[Point2f],
        first: &[Point2f],
    ) -> (Vec<Point2f>, Vec<u8>) {
        let mut next_points = first.to_vec();
        let mut status = Vec::new();
        let criteria = Criteria {
            max_count: 20,
            epsilon: 0.01,
        };
        lk.track(
            prev,
            next,
            points,
            &mut next_points,
            &mut status,
            3,
            criteria,
            1e-4,
        )
        .unwrap();
        (next_points, status)
    }

    /// Compares bit for bit; returns (points compared, points OpenCV kept).
    fn compare(
        lk: &mut LucasKanade,
        a: &Mat,
        b: &Mat,
        points: &[Point2f],
        first: &[Point2f],
        what: &str,
    ) -> (usize, usize) {
        let (prev, next) = (pyramid(a), pyramid(b));
        let (want, want_status) = opencv_track(a, b, points, first);
        for (vector, wide) in [
            (false, false),
            (vector_available(), false),
            (vector_available(), wide_available()),
        ] {
            (lk.vector, lk.wide) = (vector, wide);
            let (got, got_status) = our_track(lk, &prev, &next, points, first);
            same(
                &got,
                &got_status,
                &want,
                &want_status,
                points,
                first,
                &format!("{what} (vector {vector}, wide {wide})"),
            );
        }
        (
            points.len(),
            want_status.iter().filter(|&&s| s != 0).count(),
        )
    }

    fn same(
        got: &[Point2f],
        got_status: &[u8],
        want: &[Point2f],
        want_status: &[u8],
        points: &[Point2f],
        first: &[Point2f],
        what: &str,
    ) {
        for k in 0..points.len() {
            assert_eq!(
                (got[k].x.to_bits(), got[k].y.to_bits(), got_status[k]),
                (want[k].x.to_bits(), want[k].y.to_bits(), want_status[k]),
                "{what}: point {k} at {:?} from {:?}: ours {:?} {}, OpenCV's {:?} {}",
                points[k],
                first[k],
                got[k],
                got_status[k],
                want[k],
                want_status[k]
            );
        }
    }

    #[test]
    fn the_tracks_are_opencvs_to_the_bit() {
        let mut lk = LucasKanade::default();
        let (mut compared, mut kept) = (0, 0);
        // The first guesses within `spread` px of the shift; far guesses on hard edges
        // give mismatch products past 2^24.
        for (w, h, seed, shift, contrast, spread) in [
            (640, 360, 1, [2.3f32, -1.6f32], 0u8, 3.0f32),
            (640, 360, 2, [7.8, 3.1], 120, 3.0),
            (320, 180, 3, [-0.4, 0.2], 200, 3.0),
            (97, 61, 4, [1.0, 1.0], 90, 3.0),
            (640, 360, 5, [25.0, -9.0], 160, 3.0),
            (640, 360, 6, [3.0, 2.0], 255, 14.0),
            (320, 180, 7, [-6.0, 1.5], 220, 10.0),
        ] {
            let a = texture(w, h, seed, 0.0, 0.0, contrast);
            let b = texture(w, h, seed, shift[0], shift[1], contrast);
            let (points, first) = points(w, h, seed as u64, 600, shift, spread);
            let (c, k) = compare(
                &mut lk,
                &a,
                &b,
                &points,
                &first,
                &format!("{w}x{h} seed {seed}"),
            );
            compared += c;
            kept += k;
        }
        assert!(kept > 1500 && kept < compared, "{kept} of {compared} kept");
    }

    /// The derivatives a window reads are OpenCV's pyramid's (zero on its border), at every
    /// level, for windows inside, across the edges and out to the border's end.
    #[test]
    fn the_window_derivatives_are_opencvs() {
        let mut lk = LucasKanade::default();
        for (w, h, seed) in [(97, 61, 1), (640, 360, 2), (40, 23, 3)] {
            let gray = texture(w, h, seed, 0.3, 0.0, 200);
            let ours = pyramid(&gray);
            let mut theirs = Vector::<Mat>::new();
            video::build_optical_flow_pyramid(
                &gray,
                &mut theirs,
                Size::new(WINDOW, WINDOW),
                3,
                true,
                core::BORDER_REFLECT_101,
                core::BORDER_CONSTANT,
                true,
            )
            .unwrap();
            assert_eq!(theirs.len(), 2 * ours.levels.len());
            let mut compared = 0;
            for (k, level) in ours.levels.iter().enumerate() {
                let deriv = theirs.get(2 * k + 1).unwrap();
                let (base, step) = (deriv.data().cast::<i16>(), deriv.step1(0).unwrap() as isize);
                let mut corners: Vec<(i32, i32)> = Vec::new();
                for x0 in (-WINDOW..level.cols).step_by(3) {
                    for y0 in [
                        -WINDOW,
                        -10,
                        -1,
                        0,
                        1,
                        level.rows / 2,
                        level.rows - 12,
                        level.rows - 2,
                        level.rows - 1,
                    ] {
                        corners.push((x0, y0));
                    }
                }
                for y0 in -WINDOW..level.rows {
                    corners.push((-WINDOW, y0));
                    corners.push((level.cols - 1, y0));
                }
                for vector in [false, vector_available()] {
                    lk.vector = vector;
                    for &(x0, y0) in &corners {
                        if y0 < -WINDOW || y0 >= level.rows {
                            continue;
                        }
                        let win = &mut *lk.window;
                        // SAFETY: the corner is within the bounds `scharr` asks.
                        unsafe { scharr(vector, level, x0, y0, win) };
                        for r in 0..=W {
                            for c in 0..=W {
                                let (u, v) = (x0 + c as i32, y0 + r as i32);
                                // SAFETY: within OpenCV's border of the derivatives.
                                let want = unsafe {
                                    let at = base.offset(v as isize * step + 2 * u as isize);
                                    (*at, *at.add(1))
                                };
                                let got = (win.scharr_x[r][c], win.scharr_y[r][c]);
                                assert_eq!(
                                    got, want,
                                    "{w}x{h} level {k} window at ({x0}, {y0}), pixel ({u}, {v}), vector {vector}"
                                );
                                compared += 1;
                            }
                            assert!(win.scharr_x[r][W + 1..].iter().all(|&d| d == 0));
                        }
                    }
                }
            }
            assert!(compared > 100_000, "{compared} derivatives compared");
        }
    }

    /// Frames of the simulator's main camera as KLT sees them (gray, 640x360), the points
    /// its own corners, the guess the last frame's motion.
    #[test]
    fn the_tracks_of_simulated_frames_are_opencvs() {
        let mut lk = LucasKanade::default();
        let grays = crate::simulated_grays(&[0, 1, 40, 41, 42, 90, 91]);
        let mut kept = 0;
        for pair in [(0, 1), (2, 3), (3, 4), (5, 6), (1, 2)] {
            let a = &grays[pair.0];
            let mut corners = Vector::<Point2f>::new();
            imgproc::good_features_to_track(
                a,
                &mut corners,
                300,
                0.01,
                6.0,
                &core::no_array(),
                3,
                false,
                0.04,
            )
            .unwrap();
            let points = corners.as_slice().to_vec();
            let first = points.clone();
            let (_, k) = compare(
                &mut lk,
                a,
                &grays[pair.1],
                &points,
                &first,
                &format!("frames {pair:?}"),
            );
            kept += k;
        }
        assert!(kept > 400, "{kept} kept");
    }
}
