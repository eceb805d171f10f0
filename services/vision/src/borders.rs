//! The outer borders of a binary image's outer regions, followed as OpenCV's `findContours`
//! with `RETR_EXTERNAL` follows them (Suzuki and Abe's border following: a raster scan that
//! starts a border at each pixel where one begins and goes round it, marking it), with the
//! corners of each (`CHAIN_APPROX_SIMPLE`'s points: where the border goes on straight, the
//! pixel is left out), into buffers kept from frame to frame. Unlike a labelling of every run
//! of pixels it touches only the borders, as OpenCV does.
//!
//! Set pixels are 8-connected and unset ones 4-connected, and the image is bordered by unset
//! pixels. As in OpenCV's external mode, only the outer borders of regions that lie outside
//! every other are followed: a border begins where a set pixel follows an unset one while the
//! last border the row crossed was a region's right-hand side (or none).

use opencv::core::Point;

/// The follower, with its buffers.
#[derive(Debug, Default)]
pub struct Borders {
    /// The image with a border of unset pixels, a byte a pixel: 0 unset, 1 set and not on a
    /// border followed, [`ON_BORDER`] on one, negative where the pixel to its right is unset
    /// and was looked at (the border's right-hand side: the scan leaves the region there).
    marks: Vec<i8>,
    /// The outer regions' border corners, border after border.
    points: Vec<Point>,
    /// Each outer region's border, `points[start..end]`, in OpenCV's order.
    spans: Vec<(u32, u32)>,
}

/// The eight neighbours, clockwise on the screen from the east (y grows downwards).
const CLOCKWISE: [(i32, i32); 8] = [
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
];
const EAST: usize = 0;
const WEST: usize = 4;
/// The mark of a pixel on a border followed.
const ON_BORDER: i8 = 2;

/// The first place from `at` (before `end`) whose mark is not `value`, or `end`: eight marks
/// at a time while all eight are `value`.
#[inline(always)]
fn run_end(marks: &[i8], mut at: usize, end: usize, value: i8) -> usize {
    let eight = u64::from_ne_bytes([value as u8; 8]);
    while at + 8 <= end {
        let mut word = [0u8; 8];
        for (w, m) in word.iter_mut().zip(&marks[at..at + 8]) {
            *w = *m as u8;
        }
        // The lowest byte that differs is the first mark that is not `value`.
        let differ = u64::from_le_bytes(word) ^ eight;
        if differ != 0 {
            return at + (differ.trailing_zeros() / 8) as usize;
        }
        at += 8;
    }
    while at < end && marks[at] == value {
        at += 1;
    }
    at
}

impl Borders {
    /// Follows the borders of `image` (continuous, one byte a pixel, set when not 0, `cols`
    /// wide).
    pub fn find(&mut self, image: &[u8], cols: usize) {
        self.points.clear();
        self.spans.clear();
        if cols == 0 {
            return;
        }
        let rows = image.len() / cols;
        let width = cols + 2;
        self.marks.clear();
        self.marks.resize(width * (rows + 2), 0);
        for (y, row) in image.chunks_exact(cols).enumerate() {
            let at = (y + 1) * width + 1;
            for (m, &p) in self.marks[at..at + cols].iter_mut().zip(row) {
                *m = i8::from(p != 0);
            }
        }
        let offsets = CLOCKWISE.map(|(dx, dy)| dx as isize + dy as isize * width as isize);
        for y in 1..=rows {
            // The last border pixel the row crossed: inside a region after its left-hand
            // side (positive), outside after its right-hand side (negative) or none.
            let mut last = 0;
            let (mut at, end) = (y * width + 1, y * width + cols + 1);
            while at < end {
                let here = self.marks[at];
                // Runs of unset pixels and of set ones not on a border ask nothing.
                if here == 0 || here == 1 && self.marks[at - 1] != 0 {
                    at = run_end(&self.marks, at + 1, end, here);
                    continue;
                }
                // Where an outer border begins outside every region, as OpenCV's external
                // mode takes it: holes, and regions in them, are not followed.
                if here == 1 && last <= 0 {
                    let begin = self.points.len() as u32;
                    self.follow(at, WEST, &offsets, width);
                    self.spans.push((begin, self.points.len() as u32));
                }
                let here = self.marks[at];
                if here != 1 {
                    last = here;
                }
                at += 1;
            }
        }
        // OpenCV gives the outer regions last found first.
        self.spans.reverse();
    }

    /// The number of outer regions found.
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// Outer region `i`'s border corners, in order round it.
    pub fn border(&self, i: usize) -> &[Point] {
        let (start, end) = self.spans[i];
        &self.points[start as usize..end as usize]
    }

    /// Goes round the border that starts at `start`, from the unset neighbour `from`, marking
    /// it and keeping its corners.
    fn follow(&mut self, start: usize, from: usize, offsets: &[isize; 8], width: usize) {
        let step = |at: usize, d: usize| (at as isize + offsets[d]) as usize;
        let point = |at: usize| Point::new((at % width) as i32 - 1, (at / width) as i32 - 1);
        let marks = &mut self.marks;
        // Clockwise round the first pixel from the unset neighbour, to the next set one.
        let Some(d1) = (0..8)
            .map(|k| (from + k) % 8)
            .find(|&d| marks[step(start, d)] != 0)
        else {
            marks[start] = -ON_BORDER;
            self.points.push(point(start));
            return;
        };
        let first_step = step(start, d1);
        let (mut here, mut back) = (start, d1);
        // The way the border went out of the pixel before (none yet). The first pixel, its
        // region's first in raster order, is always a corner: nothing above it is set.
        let mut turn = None;
        loop {
            // Counter-clockwise round `here` from the pixel after the one come from.
            let mut east_unset = false;
            let mut d = back;
            for k in 1..=8 {
                d = (back + 8 - k) % 8;
                if marks[step(here, d)] != 0 {
                    break;
                }
                east_unset |= d == EAST;
            }
            if east_unset {
                marks[here] = -ON_BORDER;
            } else if marks[here] == 1 {
                marks[here] = ON_BORDER;
            }
            // A pixel where the border goes on straight is left out.
            if turn != Some(d) {
                self.points.push(point(here));
            }
            turn = Some(d);
            let next = step(here, d);
            if next == start && here == first_step {
                break;
            }
            (here, back) = (next, (d + 4) % 8);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::regions::tests::mask;
    use opencv::core::{MatTraitConstManual, Vector};
    use opencv::imgproc;
    use opencv::prelude::*;

    /// Whether `a` is `b` gone round from another start, either way.
    fn same_cycle(a: &[Point], b: &[Point]) -> bool {
        let n = a.len();
        if n != b.len() {
            return false;
        }
        let reversed: Vec<Point> = b.iter().rev().copied().collect();
        [b, &reversed[..]]
            .iter()
            .any(|b| (0..n).any(|k| (0..n).all(|j| a[j] == b[(j + k) % n])))
    }

    #[test]
    fn the_outer_borders_are_opencvs_simple_external_contours() {
        let mut borders = Borders::default();
        let mut checked = 0;
        for seed in 0..440 {
            let density = [0, 1, 3, 40, 100, 128, 160, 200, 250][seed as usize % 9];
            let block = [1, 2, 3, 1][seed as usize % 4];
            // Small images of every shape, then rows as wide as the working image's (the scan
            // eight marks at a time, runs across its words).
            let (rows, cols) = if seed < 400 {
                (1 + seed as i32 % 29, 1 + (seed as i32 * 7) % 37)
            } else {
                (1 + seed as i32 % 7, 600 + (seed as i32 * 13) % 41)
            };
            let image = mask(rows, cols, density, block, seed);
            borders.find(image.data_bytes().unwrap(), cols as usize);
            let mut contours = Vector::<Vector<Point>>::new();
            imgproc::find_contours(
                &image,
                &mut contours,
                imgproc::RETR_EXTERNAL,
                imgproc::CHAIN_APPROX_SIMPLE,
                Point::new(0, 0),
            )
            .unwrap();
            assert_eq!(borders.len(), contours.len(), "seed {seed}: the count");
            for i in 0..borders.len() {
                let want = contours.get(i).unwrap().to_vec();
                assert!(
                    same_cycle(borders.border(i), &want),
                    "seed {seed}, region {i}: {:?} against OpenCV's {want:?}",
                    borders.border(i)
                );
                checked += 1;
            }
        }
        assert!(checked > 1000, "{checked} borders");
        borders.find(&[], 5);
        assert_eq!(borders.len(), 0);
        borders.find(&[], 0);
        assert_eq!(borders.len(), 0);
    }
}
