//! Players: regions inside the pitch region that are not pitch colour, kept when their size
//! fits a player at the current scale, and split by erosion where players touch. Line
//! markings, the ball and noise are rejected by shape and size.
//!
//! The scale comes from the image: on a flat pitch seen from a fixed head, a player's height
//! in the image grows linearly with how far below the horizon his feet stand. A line through
//! (foot row, height) of the confident blobs, smoothed over frames, says how tall a player at
//! any row should be.

use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Rect};

use crate::masks;
use crate::regions::Regions;

/// A player region, in working pixels: `[x0, y0, x1, y1]`, feet at the bottom centre.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Blob {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
}

impl Blob {
    pub fn height(&self) -> f32 {
        self.y1 - self.y0
    }
    pub fn width(&self) -> f32 {
        self.x1 - self.x0
    }
}

/// Expected player height at a foot row: `height = slope * row + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    pub slope: f32,
    pub offset: f32,
}

impl Scale {
    pub fn height_at(&self, row: f32) -> f32 {
        self.slope * row + self.offset
    }
}

#[derive(Debug)]
pub struct PlayerFinder {
    candidates: Mat,
    /// The candidates opened, and the opening's passes between.
    opened: Vec<u8>,
    open_scratch: Vec<u8>,
    /// The candidates' outer regions.
    regions: Regions,
    /// The pieces of a region taken apart.
    parts: Regions,
    /// A region taken apart: its pixels off the line marking, row by row inside its box,
    /// then eroded, and the erosion's rows.
    part: Vec<u8>,
    eroded: Vec<u8>,
    row_min: Vec<u8>,
    /// The region's own pixels inside its bounding box, row by row (255 or 0).
    blob: Vec<u8>,
    pieces: Vec<Blob>,
    best: Vec<Blob>,
    fit_rows: Vec<(f32, f32)>,
    columns: Vec<f32>,
    slopes: Vec<f32>,
    accepted: Vec<Blob>,
    pub scale: Option<Scale>,
    /// Minimum player height in working pixels, whatever the scale.
    min_height_px: f32,
}

/// A region this much wider than a player of its height is several players side by side.
const SINGLE_MAX_ASPECT: f32 = 0.75;
/// A standing player's width over his height, arms in.
const SINGLE_WIDTH: f32 = 0.42;
/// A standing player's box is some 2.4 times as tall as wide; a region far taller than that
/// is a player with a line through him, or several in a file.
const SINGLE_MAX_TALLNESS: f32 = 4.5;

impl PlayerFinder {
    pub fn new(min_height_px: f32) -> opencv::Result<Self> {
        Ok(Self {
            candidates: Mat::default(),
            opened: Vec::new(),
            open_scratch: Vec::new(),
            regions: Regions::default(),
            parts: Regions::default(),
            part: Vec::new(),
            eroded: Vec::new(),
            row_min: Vec::new(),
            blob: Vec::new(),
            pieces: Vec::new(),
            best: Vec::new(),
            fit_rows: Vec::new(),
            columns: Vec::new(),
            slopes: Vec::new(),
            accepted: Vec::new(),
            scale: None,
            min_height_px,
        })
    }

    /// The last frame's candidates: pitch region pixels that are not pitch colour.
    pub fn candidates(&self) -> &Mat {
        &self.candidates
    }

    /// Forgets the scale (a cut to another camera).
    pub fn reset(&mut self) {
        self.scale = None;
    }

    /// Finds the players in `region` (the pitch region) where `pitch` (pitch colour) is not
    /// set, into `out` (cleared first).
    ///
    /// `white` marks pixels of line-marking colour (unsaturated and brighter than the grass):
    /// a region mostly of it is a line, not a player (players' white shorts are a small part
    /// of them).
    pub fn find(
        &mut self,
        region: &Mat,
        pitch: &Mat,
        white: &Mat,
        out: &mut Vec<Blob>,
    ) -> opencv::Result<()> {
        out.clear();
        masks::and_not(region, pitch, &mut self.candidates)?;
        // An opening removes line markings a pixel or two wide and speckle.
        let cols = self.candidates.cols() as usize;
        masks::open3x3(
            self.candidates.data_bytes()?,
            cols,
            &mut self.open_scratch,
            &mut self.opened,
        );
        self.regions.find(&self.opened, cols);
        self.accepted.clear();
        for i in 0..self.regions.len() {
            let rect = self.regions.bounds(i);
            let (w, h) = (rect.width as f32, rect.height as f32);
            if h < self.min_height_px {
                continue;
            }
            // This region's own pixels: its bounding box may hold a neighbour's too.
            let (filled, white_px) = own_pixels(
                &self.regions,
                i,
                white.data_bytes()?,
                cols,
                rect,
                &mut self.blob,
            );
            let filled = filled as f32;
            let line_like = white_px as f32 > 0.6 * filled;
            let too_tall = self
                .scale
                .is_some_and(|s| h > 1.6 * s.height_at(rect.y as f32 + h).max(self.min_height_px));
            // A person at the far edge of the pitch region (an assistant referee on the
            // touchline) stands against the boards: only his legs are inside the region. A
            // short region touching the edge above it is grown to a player's height.
            let cx = rect.x + rect.width / 2;
            let at_edge = rect.y < 2
                || region.data_bytes()?[((rect.y - 2) * region.cols() + cx) as usize] == 0;
            if at_edge && let Some(s) = self.scale {
                let expected = s.height_at(rect.y as f32 + h).max(self.min_height_px);
                if (0.2 * expected..0.6 * expected).contains(&h)
                    && w <= 0.6 * expected
                    && filled >= 0.25 * w * h
                {
                    let mut b = to_blob(rect);
                    b.y0 = b.y1 - expected;
                    self.accepted.push(b);
                    continue;
                }
            }
            if filled >= 0.25 * w * h
                && !line_like
                && !too_tall
                && w / h <= SINGLE_MAX_ASPECT
                && h / w <= SINGLE_MAX_TALLNESS
            {
                self.accepted.push(to_blob(rect));
            } else {
                self.resolve(rect, white)?;
            }
        }
        out.extend_from_slice(&self.accepted);
        self.apply_scale(out);
        Ok(())
    }

    /// Takes apart a region that is not one player: line-marking pixels out, then eroded
    /// until it falls apart; pieces stacked one above the other (a player cut in two by his
    /// white shorts) are joined again, and each piece of a player's shape is grown back by
    /// the erosion.
    fn resolve(&mut self, rect: Rect, white: &Mat) -> opencv::Result<()> {
        self.part_from_blob(white, rect)?;
        let min_part = self.min_height_px * 0.6;
        let mut best_count = 0;
        self.best.clear();
        self.pieces.clear();
        for iterations in 0..=3 {
            let w = rect.width as usize;
            erode(
                &self.part,
                w,
                iterations,
                &mut self.row_min,
                &mut self.eroded,
            );
            self.parts.find(&self.eroded, w);
            if self.parts.len() == 0 {
                break;
            }
            let grow = iterations as f32;
            self.pieces.clear();
            for p in 0..self.parts.len() {
                let r = self.parts.bounds(p);
                self.pieces.push(Blob {
                    x0: (rect.x as f32 + r.x as f32 - grow).max(rect.x as f32),
                    y0: (rect.y as f32 + r.y as f32 - grow).max(rect.y as f32),
                    x1: (rect.x as f32 + (r.x + r.width) as f32 + grow)
                        .min((rect.x + rect.width) as f32),
                    y1: (rect.y as f32 + (r.y + r.height) as f32 + grow)
                        .min((rect.y + rect.height) as f32),
                });
            }
            let (scale, min_height) = (self.scale, self.min_height_px);
            join_stacked(&mut self.pieces, |row| {
                scale.map(|s| s.height_at(row).max(min_height))
            });
            if iterations > 0 {
                self.recover_extents(rect)?;
            }
            // Fragments well under a player's height (an arm, a bit of line) are dropped; a
            // large piece that does not fit means the region is not taken apart yet.
            let expected =
                |b: &Blob| scale.map_or(min_height, |s| s.height_at(b.y1).max(min_height));
            self.pieces.retain(|b| {
                b.height() >= min_part.max(min_height) && b.height() >= 0.5 * expected(b)
            });
            let fitting = self.keep_if_best(&mut best_count);
            if fitting == self.pieces.len() {
                break;
            }
        }
        // Players shoulder to shoulder (arms over each other) do not erode apart: their
        // bodies still leave a valley in the count of pixels per column.
        if best_count == 0 && self.scale.is_some() {
            self.split_columns(rect)?;
            self.keep_if_best(&mut best_count);
        }
        // Without a scale, only a region that came apart cleanly counts.
        if best_count > 0 && (self.scale.is_some() || self.pieces.len() == best_count) {
            self.accepted.extend_from_slice(&self.best);
        }
        Ok(())
    }

    /// `self.part`: the region's own pixels (`self.blob`, inside `rect`) without those of
    /// line-marking colour (`white`, the whole working image).
    fn part_from_blob(&mut self, white: &Mat, rect: Rect) -> opencv::Result<()> {
        self.part.clear();
        self.part
            .resize(rect.width as usize * rect.height as usize, 0);
        let (cols, w) = (white.cols() as usize, rect.width as usize);
        let white = white.data_bytes()?;
        for (r, (out, own)) in self
            .part
            .chunks_exact_mut(w)
            .zip(self.blob.chunks_exact(w))
            .enumerate()
        {
            let at = (rect.y as usize + r) * cols + rect.x as usize;
            for ((o, &b), &line) in out.iter_mut().zip(own).zip(&white[at..at + w]) {
                *o = b & !line;
            }
        }
        Ok(())
    }

    /// Counts the pieces that fit a player; when more than `best_count`, they become the best
    /// pieces so far. Returns the count.
    fn keep_if_best(&mut self, best_count: &mut usize) -> usize {
        let (scale, min_height) = (self.scale, self.min_height_px);
        let fitting = self
            .pieces
            .iter()
            .filter(|b| fits(b, scale, min_height, true))
            .count();
        if fitting > *best_count {
            *best_count = fitting;
            self.best.clear();
            self.best.extend(
                self.pieces
                    .iter()
                    .filter(|b| fits(b, scale, min_height, true)),
            );
        }
        fitting
    }

    /// Splits the region's pixels (`self.part`) at the deepest valley of its column counts,
    /// once, and again in each half: up to four players side by side. The pieces land in
    /// `self.pieces`, with their full extent.
    fn split_columns(&mut self, rect: Rect) -> opencv::Result<()> {
        self.pieces.clear();
        // Only where the pixels left are at least one and a half players wide.
        let inner = set_bounds(
            &self.part,
            rect.width as usize,
            Rect::new(0, 0, rect.width, rect.height),
        );
        let Some(scale) = self.scale else {
            return Ok(());
        };
        let expected = scale
            .height_at((rect.y + inner.y + inner.height) as f32)
            .max(self.min_height_px);
        if (inner.width as f32) < 1.5 * SINGLE_WIDTH * expected
            || inner.height as f32 > 1.6 * expected
        {
            return Ok(());
        }
        // The set pixels of each column, counted over the region's rows.
        self.columns.clear();
        self.columns.resize(rect.width as usize, 0.0);
        for row in self.part.chunks_exact(rect.width as usize) {
            for (count, &p) in self.columns.iter_mut().zip(row) {
                *count += f32::from(u8::from(p != 0));
            }
        }
        // The cuts, in place: two passes make five at most (the ends and three valleys).
        let mut cuts = [0usize; 5];
        cuts[1] = self.columns.len();
        let mut n = 2;
        for _ in 0..2 {
            let mut next = cuts;
            let mut m = n;
            for span in cuts[..n].windows(2) {
                if let Some(c) = valley(&self.columns[span[0]..span[1]]) {
                    next[m] = span[0] + c;
                    m += 1;
                }
            }
            next[..m].sort_unstable();
            // Equal cuts once, as `Vec::dedup` keeps them.
            n = 1;
            for k in 1..m {
                if next[k] != next[n - 1] {
                    next[n] = next[k];
                    n += 1;
                }
            }
            cuts = next;
        }
        self.pieces.clear();
        for span in cuts[..n].windows(2) {
            if span[1] > span[0] {
                self.pieces.push(Blob {
                    x0: (rect.x + span[0] as i32) as f32,
                    x1: (rect.x + span[1] as i32) as f32,
                    y0: rect.y as f32,
                    y1: (rect.y + rect.height) as f32,
                });
            }
        }
        self.recover_extents(rect)
    }

    /// Erosion that parts two players also eats their thin legs: each piece takes back the
    /// region's full extent in its own columns, between the pieces above and below it.
    fn recover_extents(&mut self, rect: Rect) -> opencv::Result<()> {
        for i in 0..self.pieces.len() {
            let p = self.pieces[i];
            let (mut top, mut bottom) = (rect.y as f32, (rect.y + rect.height) as f32);
            for (j, q) in self.pieces.iter().enumerate() {
                let overlap = p.x1.min(q.x1) - p.x0.max(q.x0);
                if j == i || overlap <= 0.0 {
                    continue;
                }
                if q.y0 >= p.y1 {
                    bottom = bottom.min(q.y0);
                } else if q.y1 <= p.y0 {
                    top = top.max(q.y1);
                }
            }
            let roi = Rect::new(
                p.x0 as i32 - rect.x,
                top as i32 - rect.y,
                (p.x1 - p.x0) as i32,
                (bottom - top) as i32,
            );
            if roi.width <= 0 || roi.height <= 0 {
                continue;
            }
            // The bounding box of a binary image's set pixels.
            let found = set_bounds(&self.part, rect.width as usize, roi);
            if found.width > 0 && found.height > 0 {
                self.pieces[i] = Blob {
                    x0: p.x0,
                    x1: p.x1,
                    y0: (top as i32 + found.y) as f32,
                    y1: (top as i32 + found.y + found.height) as f32,
                };
            }
        }
        Ok(())
    }

    /// Keeps blobs whose height fits a player at their row, and refits the scale from them.
    fn apply_scale(&mut self, out: &mut Vec<Blob>) {
        if let Some(scale) = self.scale {
            out.retain(|b| {
                let expected = scale.height_at(b.y1).max(self.min_height_px);
                (0.5 * expected..=1.8 * expected).contains(&b.height())
            });
        }
        // Refit on the blobs that look most like single players, robustly (Theil-Sen: the
        // median of the pairwise slopes), so that a line or two players taken for one do not
        // pull the line away.
        self.fit_rows.clear();
        self.fit_rows.extend(
            out.iter()
                .filter(|b| {
                    b.width() / b.height() <= SINGLE_MAX_ASPECT && b.width() / b.height() >= 0.2
                })
                .map(|b| (b.y1, b.height())),
        );
        if self.fit_rows.len() < 3 {
            return;
        }
        self.slopes.clear();
        for (i, &(xi, yi)) in self.fit_rows.iter().enumerate() {
            for &(xj, yj) in &self.fit_rows[i + 1..] {
                if (xj - xi).abs() >= 2.0 {
                    self.slopes.push((yj - yi) / (xj - xi));
                }
            }
        }
        // A negative slope (taller far away) is not a flat pitch: a constant height then.
        let slope = median(&mut self.slopes).unwrap_or(0.0).max(0.0);
        self.slopes.clear();
        self.slopes
            .extend(self.fit_rows.iter().map(|&(x, y)| y - slope * x));
        let Some(offset) = median(&mut self.slopes) else {
            return;
        };
        let fitted = Scale { slope, offset };
        self.scale = Some(match self.scale {
            None => fitted,
            Some(old) => Scale {
                slope: 0.8 * old.slope + 0.2 * fitted.slope,
                offset: 0.8 * old.offset + 0.2 * fitted.offset,
            },
        });
    }
}

/// `image` (one byte a pixel, `cols` wide) eroded `iterations` times by a 3x3 square, into
/// `out`: each pixel the least of the square `2 * iterations + 1` wide about it, clipped at
/// the image's edges, as `imgproc::erode` with a 3x3 `MORPH_RECT` kernel and the default
/// border gives it (OpenCV widens a rectangular kernel rather than repeating it; beyond the
/// edge counts as set). `row_min` holds the pass along the rows.
fn erode(image: &[u8], cols: usize, iterations: i32, row_min: &mut Vec<u8>, out: &mut Vec<u8>) {
    let r = iterations.max(0) as usize;
    let rows = image.len() / cols.max(1);
    out.clear();
    if r == 0 || cols == 0 {
        out.extend_from_slice(image);
        return;
    }
    out.resize(image.len(), 0);
    row_min.clear();
    row_min.resize(image.len(), 0);
    // Along the rows: the least of `2r + 1` clipped at the ends is the least of three,
    // clipped, taken `r` times (each pass one the compiler vectorises; `out`, filled below,
    // is the scratch row).
    for (y, src) in image.chunks_exact(cols).enumerate() {
        let at = y * cols..(y + 1) * cols;
        let (mut from, mut to) = (&mut row_min[at.clone()], &mut out[at]);
        from.copy_from_slice(src);
        for _ in 0..r {
            least_of_three(from, to);
            std::mem::swap(&mut from, &mut to);
        }
        if r % 2 == 1 {
            // The last pass landed in the scratch row.
            to.copy_from_slice(from);
        }
    }
    for y in 0..rows {
        let (top, bottom) = (y.saturating_sub(r), (y + r + 1).min(rows));
        let dst = &mut out[y * cols..(y + 1) * cols];
        dst.copy_from_slice(&row_min[top * cols..(top + 1) * cols]);
        for row in row_min[(top + 1) * cols..bottom * cols].chunks_exact(cols) {
            for (d, &p) in dst.iter_mut().zip(row) {
                *d = (*d).min(p);
            }
        }
    }
}

/// Each pixel of `src` the least of itself and its two neighbours (one at the ends), into
/// `out` (as long).
fn least_of_three(src: &[u8], out: &mut [u8]) {
    let n = src.len();
    if n < 2 {
        out.copy_from_slice(src);
        return;
    }
    out[0] = src[0].min(src[1]);
    out[n - 1] = src[n - 2].min(src[n - 1]);
    let (inner, left, mid, right) = (&mut out[1..n - 1], &src[..n - 2], &src[1..n - 1], &src[2..]);
    for x in 0..inner.len() {
        inner[x] = left[x].min(mid[x]).min(right[x]);
    }
}

/// The bounding box, relative to `roi`, of the set pixels inside `roi` of a continuous
/// one-byte image `cols` wide, as `imgproc::bounding_rect` gives it for that part of the
/// image (an empty box at the origin for none).
fn set_bounds(image: &[u8], cols: usize, roi: Rect) -> Rect {
    let (mut x0, mut y0, mut x1, mut y1) = (i32::MAX, i32::MAX, -1, -1);
    for y in 0..roi.height {
        let at = (roi.y + y) as usize * cols + roi.x as usize;
        let row = &image[at..at + roi.width as usize];
        let (Some(first), Some(last)) = (
            row.iter().position(|&p| p != 0),
            row.iter().rposition(|&p| p != 0),
        ) else {
            continue;
        };
        (x0, x1) = (x0.min(first as i32), x1.max(last as i32));
        (y0, y1) = (y0.min(y), y1.max(y));
    }
    if y1 < 0 {
        return Rect::default();
    }
    Rect::new(x0, y0, x1 - x0 + 1, y1 - y0 + 1)
}

/// Writes region `i`'s own pixels (of `regions`, found in an image `cols` wide) to `blob`,
/// row by row inside its bounding box `rect` (255 or 0), and counts them and those of them
/// marked in `white` (the whole image, continuous, one byte a pixel).
fn own_pixels(
    regions: &Regions,
    i: usize,
    white: &[u8],
    cols: usize,
    rect: Rect,
    blob: &mut Vec<u8>,
) -> (u32, u32) {
    let w = rect.width as usize;
    blob.clear();
    blob.resize(w * rect.height as usize, 0);
    let (mut filled, mut white_px) = (0, 0);
    for (y, x0, x1) in regions.runs(i) {
        let at = (y - rect.y) as usize * w;
        let (from, to) = ((x0 - rect.x) as usize, (x1 - rect.x) as usize);
        blob[at + from..at + to].fill(255);
        let row = y as usize * cols;
        filled += (x1 - x0) as u32;
        white_px += white[row + x0 as usize..row + x1 as usize]
            .iter()
            .filter(|&&p| p != 0)
            .count() as u32;
    }
    (filled, white_px)
}

/// Whether a piece has a single player's shape, and his height at its row when the scale is
/// known (`unknown_ok`: whether an unknown scale lets it pass).
fn fits(b: &Blob, scale: Option<Scale>, min_height: f32, unknown_ok: bool) -> bool {
    let aspect_ok = b.width() / b.height() <= SINGLE_MAX_ASPECT
        && b.height() / b.width() <= SINGLE_MAX_TALLNESS;
    let size_ok = match scale {
        Some(s) => {
            let e = s.height_at(b.y1).max(min_height);
            (0.5 * e..=1.6 * e).contains(&b.height())
        }
        None => unknown_ok,
    };
    aspect_ok && size_ok
}

/// Joins pieces that stand one above the other with a small gap: the two halves of a player
/// his shorts (line-coloured, so taken out) cut apart. Two players, one's head at the
/// other's feet, are not joined: the join may not be taller than a player at its row
/// (`expected`).
fn join_stacked(pieces: &mut Vec<Blob>, expected: impl Fn(f32) -> Option<f32>) {
    let mut i = 0;
    while i < pieces.len() {
        let mut joined = false;
        for j in 0..pieces.len() {
            if i == j {
                continue;
            }
            let (a, b) = (pieces[i], pieces[j]);
            let overlap = a.x1.min(b.x1) - a.x0.max(b.x0);
            let narrower = a.width().min(b.width());
            let gap = a.y0.max(b.y0) - a.y1.min(b.y1);
            let taller = a.height().max(b.height());
            let joined_height = a.y1.max(b.y1) - a.y0.min(b.y0);
            let short_enough = expected(a.y1.max(b.y1)).is_none_or(|e| joined_height <= 1.3 * e);
            if overlap > 0.5 * narrower && gap < 0.35 * taller && short_enough {
                pieces[i] = Blob {
                    x0: a.x0.min(b.x0),
                    y0: a.y0.min(b.y0),
                    x1: a.x1.max(b.x1),
                    y1: a.y1.max(b.y1),
                };
                pieces.swap_remove(j);
                joined = true;
                break;
            }
        }
        if joined {
            i = 0;
        } else {
            i += 1;
        }
    }
}

/// The column of the deepest valley in the middle half of `counts` when it is well below the
/// peaks on either side (under 60 % of the lower one): where two bodies meet.
fn valley(counts: &[f32]) -> Option<usize> {
    let n = counts.len();
    if n < 6 {
        return None;
    }
    let (lo, hi) = (n / 4, n - n / 4);
    let (at, depth) = (lo..hi)
        .map(|i| (i, counts[i]))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    let left = counts[..at].iter().copied().fold(0.0, f32::max);
    let right = counts[at + 1..].iter().copied().fold(0.0, f32::max);
    (depth < 0.6 * left.min(right)).then_some(at)
}

fn median(values: &mut [f32]) -> Option<f32> {
    if values.is_empty() {
        return None;
    }
    let mid = values.len() / 2;
    Some(*values.select_nth_unstable_by(mid, f32::total_cmp).1)
}

fn to_blob(r: Rect) -> Blob {
    Blob {
        x0: r.x as f32,
        y0: r.y as f32,
        x1: (r.x + r.width) as f32,
        y1: (r.y + r.height) as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{self, MatTraitManual, Point, Scalar, Size};
    use opencv::imgproc;

    use crate::regions::tests::opencv_regions;

    /// A seeded binary image (0 or 255), set where a draw falls under `density` of 256.
    fn mask(rows: i32, cols: i32, density: u8, seed: u32) -> Mat {
        let mut m =
            Mat::new_rows_cols_with_default(rows, cols, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let mut state = seed;
        for b in m.data_bytes_mut().unwrap() {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            *b = if ((state >> 24) as u8) < density {
                255
            } else {
                0
            };
        }
        m
    }

    #[test]
    fn the_erosion_is_opencvs() {
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_RECT,
            Size::new(3, 3),
            Point::new(-1, -1),
        )
        .unwrap();
        let (mut row_min, mut ours) = (Vec::new(), Vec::new());
        for seed in 0..60 {
            // Down to one row or column, and images narrower than the square.
            let (rows, cols) = (1 + seed as i32 % 13, 1 + (seed as i32 * 7) % 17);
            let density = [128, 200, 240, 255][seed as usize % 4];
            let image = mask(rows, cols, density, seed);
            for iterations in 0..=3 {
                let mut want = Mat::default();
                imgproc::erode(
                    &image,
                    &mut want,
                    &kernel,
                    Point::new(-1, -1),
                    iterations,
                    core::BORDER_CONSTANT,
                    imgproc::morphology_default_border_value().unwrap(),
                )
                .unwrap();
                erode(
                    image.data_bytes().unwrap(),
                    cols as usize,
                    iterations,
                    &mut row_min,
                    &mut ours,
                );
                assert_eq!(
                    ours,
                    want.data_bytes().unwrap(),
                    "seed {seed}, {rows}x{cols}, {iterations} iterations"
                );
            }
        }
    }

    #[test]
    fn the_bounds_of_points_and_of_set_pixels_are_opencvs() {
        for seed in 0..40 {
            // Sparse to dense, down to images with one set pixel or none.
            let density = [0, 1, 3, 40, 128, 250][seed as usize % 6];
            let image = mask(19, 27, density, seed);
            for roi in [
                Rect::new(0, 0, 27, 19),
                Rect::new(3, 5, 11, 7),
                Rect::new(26, 18, 1, 1),
            ] {
                let want = imgproc::bounding_rect(&Mat::roi(&image, roi).unwrap()).unwrap();
                let got = set_bounds(image.data_bytes().unwrap(), 27, roi);
                assert_eq!(got, want, "seed {seed}, {roi:?}");
            }
        }
    }

    #[test]
    fn a_regions_own_pixels_are_counted_as_opencvs_masks_count_them() {
        let (rows, cols) = (31, 37);
        let mut regions = Regions::default();
        for seed in 0..20 {
            let opened = mask(rows, cols, 160, seed);
            let white = mask(rows, cols, 70, seed + 100);
            regions.find(opened.data_bytes().unwrap(), cols as usize);
            assert!(regions.len() > 0, "seed {seed}");
            // The region's pixels as OpenCV gave them: its external contour filled, and
            // the set pixels under it.
            let i = seed as usize % regions.len();
            let (rect, filled_contour) = &opencv_regions(&opened)[i];
            let rect = *rect;
            assert_eq!(regions.bounds(i), rect, "seed {seed}");
            let mut own = Vec::new();
            let (filled, white_px) = own_pixels(
                &regions,
                i,
                white.data_bytes().unwrap(),
                cols as usize,
                rect,
                &mut own,
            );
            let (mut and_white, mut part) = (Mat::default(), Mat::default());
            let blob = Mat::roi(filled_contour, rect).unwrap().try_clone().unwrap();
            core::bitwise_and(
                &blob,
                &Mat::roi(&white, rect).unwrap(),
                &mut and_white,
                &core::no_array(),
            )
            .unwrap();
            assert_eq!(own, blob.data_bytes().unwrap(), "seed {seed}");
            assert_eq!(filled as i32, core::count_non_zero(&blob).unwrap());
            assert_eq!(white_px as i32, core::count_non_zero(&and_white).unwrap());
            // The finder's part (its pixels off the line marking) from those pixels.
            let mut not_white = Mat::default();
            core::bitwise_not(
                &Mat::roi(&white, rect).unwrap(),
                &mut not_white,
                &core::no_array(),
            )
            .unwrap();
            core::bitwise_and(&blob, &not_white, &mut part, &core::no_array()).unwrap();
            let mut finder = PlayerFinder::new(5.0).unwrap();
            finder.blob = blob.data_bytes().unwrap().to_vec();
            finder.part_from_blob(&white, rect).unwrap();
            assert_eq!(finder.part, part.data_bytes().unwrap(), "seed {seed}");
        }
    }
}
