//! The outer regions of a binary image: what `imgproc::find_contours` with `RETR_EXTERNAL`
//! finds, with each region's own pixels, labelled here over runs of pixels into buffers that
//! are kept from frame to frame, so that a warm finder allocates nothing.
//!
//! Set pixels are 8-connected and unset ones 4-connected, as OpenCV's border following
//! takes them, and the image is bordered by unset pixels. A region with a hole holds what
//! lies in the hole: a region inside another's hole has no contour of its own among the
//! external ones, and its pixels are the outer region's (as filling the outer contour and
//! keeping the set pixels under it counts them). The regions come in OpenCV's order.

use opencv::core::Rect;

/// A run of pixels of one kind along a row: `x0..x1` of row `y`.
#[derive(Debug, Clone, Copy)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
    set: bool,
}

/// The labeller, with its buffers.
#[derive(Debug, Default)]
pub struct Regions {
    /// Every row's runs, set and unset alternating and covering the row, in raster order,
    /// after one stand-in run (index 0) for the unset pixels around the image.
    runs: Vec<Run>,
    /// Where each row's runs start in `runs` (one more entry at the end).
    row_start: Vec<u32>,
    /// Union-find parents over `runs`; a component's root is its first run in raster order
    /// (the lower index wins), and every unset run that reaches the border joins run 0.
    parent: Vec<u32>,
    /// For a set component's root: the unset component around it. For an unset
    /// component's root (a hole): the set component around it.
    around: Vec<u32>,
    /// For a set component's root: the outer region that holds it (itself when outer).
    outer: Vec<u32>,
    /// For an outer region's root: its index among the regions.
    slot: Vec<u32>,
    regions: Vec<Region>,
    /// The set runs of each region, region by region (a region's are
    /// `members[start..end]`), in raster order.
    members: Vec<u32>,
}

#[derive(Debug, Clone, Copy)]
struct Region {
    bounds: Rect,
    root: u32,
    /// `members[start..end]`.
    start: u32,
    end: u32,
}

/// The first pixel of `row` from `x` that is not `set` (set: not 0), or the row's end; eight
/// pixels at a time while none differs (unset: the word is 0; set: no byte of it is 0, by the
/// borrow of each byte less one, whose lowest flag is always a 0 byte's).
fn run_end(row: &[u8], mut x: usize, set: bool) -> usize {
    const ONES: u64 = 0x0101_0101_0101_0101;
    const HIGHS: u64 = 0x8080_8080_8080_8080;
    while let Some(eight) = row.get(x..).and_then(|r| r.first_chunk::<8>()) {
        let word = u64::from_le_bytes(*eight);
        let differ = if set {
            word.wrapping_sub(ONES) & !word & HIGHS
        } else {
            word
        };
        if differ != 0 {
            return x + (differ.trailing_zeros() / 8) as usize;
        }
        x += 8;
    }
    x + row[x.min(row.len())..]
        .iter()
        .position(|&p| (p != 0) != set)
        .unwrap_or(row.len().saturating_sub(x))
}

/// The stand-in run for the unset pixels around the image.
const OUTSIDE: u32 = 0;

impl Regions {
    /// Labels `image`, continuous, one byte a pixel (set when not 0), `cols` wide.
    pub fn find(&mut self, image: &[u8], cols: usize) {
        self.runs.clear();
        self.row_start.clear();
        self.regions.clear();
        self.members.clear();
        self.runs.push(Run {
            y: 0,
            x0: 0,
            x1: 0,
            set: false,
        });
        if cols == 0 {
            self.row_start.push(1);
            return;
        }
        let rows = image.len() / cols;
        for (y, row) in image.chunks_exact(cols).enumerate() {
            self.row_start.push(self.runs.len() as u32);
            let mut x0 = 0;
            while x0 < cols {
                let set = row[x0] != 0;
                let x1 = run_end(row, x0 + 1, set);
                self.runs.push(Run {
                    y: y as u32,
                    x0: x0 as u32,
                    x1: x1 as u32,
                    set,
                });
                x0 = x1;
            }
        }
        self.row_start.push(self.runs.len() as u32);
        let n = self.runs.len();
        self.parent.clear();
        self.parent.extend(0..n as u32);
        // Unset runs at the border are outside; runs touching the run above join it.
        for y in 0..rows {
            let (start, end) = (self.row_start[y] as usize, self.row_start[y + 1] as usize);
            for i in start..end {
                let r = self.runs[i];
                if !r.set && (y == 0 || y + 1 == rows || r.x0 == 0 || r.x1 as usize == cols) {
                    self.union(i as u32, OUTSIDE);
                }
            }
            if y == 0 {
                continue;
            }
            let (above, mut j) = (start, self.row_start[y - 1] as usize);
            for i in start..end {
                let r = self.runs[i];
                // Set runs touch diagonally too; unset ones only side by side.
                let reach = u32::from(r.set);
                while j < above && self.runs[j].x1 + reach <= r.x0 {
                    j += 1;
                }
                let mut k = j;
                while k < above && self.runs[k].x0 < r.x1 + reach {
                    if self.runs[k].set == r.set {
                        self.union(i as u32, k as u32);
                    }
                    k += 1;
                }
            }
        }
        for i in 0..n {
            let root = self.find_root(i as u32);
            self.parent[i] = root;
        }
        // What is around each component: the unset run left of a set component's first
        // pixel (the image's edge is outside), and the set run above a hole's first pixel.
        self.around.clear();
        self.around.resize(n, OUTSIDE);
        self.outer.clear();
        self.outer.resize(n, OUTSIDE);
        for i in 1..n {
            if self.parent[i] != i as u32 {
                continue;
            }
            let r = self.runs[i];
            if r.set {
                self.around[i] = if r.x0 == 0 {
                    OUTSIDE
                } else {
                    self.parent[i - 1]
                };
                // A hole's encloser comes before it, and the hole before what it holds.
                let hole = self.around[i];
                self.outer[i] = if hole == OUTSIDE {
                    i as u32
                } else {
                    self.outer[self.around[hole as usize] as usize]
                };
            } else {
                let above = self.run_at(r.y as usize - 1, r.x0);
                self.around[i] = self.parent[above as usize];
            }
        }
        // The outer regions, in OpenCV's order, and their runs.
        self.slot.clear();
        self.slot.resize(n, u32::MAX);
        for i in (1..n).rev() {
            if self.runs[i].set && self.outer[i] == i as u32 {
                self.slot[i] = self.regions.len() as u32;
                self.regions.push(Region {
                    bounds: Rect::default(),
                    root: i as u32,
                    start: 0,
                    end: 0,
                });
            }
        }
        for i in 1..n {
            if self.runs[i].set {
                let region = self.slot[self.outer[self.parent[i] as usize] as usize];
                self.regions[region as usize].end += 1;
            }
        }
        let mut at = 0;
        for region in &mut self.regions {
            let count = region.end;
            (region.start, region.end) = (at, at);
            at += count;
        }
        self.members.resize(at as usize, 0);
        for i in 1..n {
            let r = self.runs[i];
            if !r.set {
                continue;
            }
            let region =
                &mut self.regions[self.slot[self.outer[self.parent[i] as usize] as usize] as usize];
            self.members[region.end as usize] = i as u32;
            region.end += 1;
            let b = &mut region.bounds;
            let (x0, y0, x1) = (r.x0 as i32, r.y as i32, r.x1 as i32);
            if b.width == 0 {
                *b = Rect::new(x0, y0, x1 - x0, 1);
            } else {
                let (left, right) = (b.x.min(x0), (b.x + b.width).max(x1));
                *b = Rect::new(left, b.y, right - left, y0 - b.y + 1);
            }
        }
    }

    /// The number of outer regions found.
    pub fn len(&self) -> usize {
        self.regions.len()
    }

    /// Region `i`'s bounding box, as `imgproc::bounding_rect` gives it for its contour.
    pub fn bounds(&self, i: usize) -> Rect {
        self.regions[i].bounds
    }

    /// Region `i`'s own pixels (with those of regions in its holes), as runs: row, first
    /// column and one past the last.
    pub fn runs(&self, i: usize) -> impl Iterator<Item = (i32, i32, i32)> + '_ {
        let region = self.regions[i];
        debug_assert!(self.runs[region.root as usize].set);
        self.members[region.start as usize..region.end as usize]
            .iter()
            .map(|&m| {
                let r = self.runs[m as usize];
                (r.y as i32, r.x0 as i32, r.x1 as i32)
            })
    }

    /// The run of row `y` holding column `x`.
    fn run_at(&self, y: usize, x: u32) -> u32 {
        let row = &self.runs[self.row_start[y] as usize..self.row_start[y + 1] as usize];
        let k = row.partition_point(|r| r.x1 <= x);
        self.row_start[y] + k as u32
    }

    fn find_root(&mut self, mut i: u32) -> u32 {
        while self.parent[i as usize] != i {
            let up = self.parent[self.parent[i as usize] as usize];
            self.parent[i as usize] = up;
            i = up;
        }
        i
    }

    fn union(&mut self, a: u32, b: u32) {
        let (a, b) = (self.find_root(a), self.find_root(b));
        if a != b {
            let (low, high) = (a.min(b), a.max(b));
            self.parent[high as usize] = low;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use opencv::core::{self, Mat, Point, Scalar, Vector};
    use opencv::imgproc;
    use opencv::prelude::*;

    /// A seeded binary image (0 or 255): blocks of `block` pixels set where a draw falls
    /// under `density` of 256, and rings, each with a dot inside
    /// (or a ring inside a ring).
    pub(crate) fn mask(rows: i32, cols: i32, density: u8, block: i32, seed: u32) -> Mat {
        let mut m =
            Mat::new_rows_cols_with_default(rows, cols, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let mut state = seed;
        for y in (0..rows).step_by(block as usize) {
            for x in (0..cols).step_by(block as usize) {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                if ((state >> 24) as u8) < density {
                    let r = Rect::new(x, y, block.min(cols - x), block.min(rows - y));
                    Mat::roi_mut(&mut m, r)
                        .unwrap()
                        .set_to(&Scalar::all(255.0), &core::no_array())
                        .unwrap();
                }
            }
        }
        for k in 0..(seed as i32 % 4) {
            let (x, y) = (
                (seed as i32 * 7 + k * 5) % cols,
                (seed as i32 * 3 + k * 4) % rows,
            );
            let r = Rect::new(x, y, 5 + k % 3, 5 + k % 2);
            imgproc::rectangle(&mut m, r, Scalar::all(255.0), 1, imgproc::LINE_8, 0).unwrap();
            let dot = Rect::new(x + 2, y + 2, 1 + k % 2, 1);
            let value = Scalar::all(255.0 * f64::from(k != 2));
            imgproc::rectangle(&mut m, dot, value, -1, imgproc::LINE_8, 0).unwrap();
        }
        m
    }

    /// Each region's box and pixels as OpenCV gives them: its external contour's bounding
    /// box, and the set pixels under the contour filled (an image of `image`'s size).
    pub(crate) fn opencv_regions(image: &Mat) -> Vec<(Rect, Mat)> {
        let mut contours = Vector::<Vector<Point>>::new();
        imgproc::find_contours(
            image,
            &mut contours,
            imgproc::RETR_EXTERNAL,
            imgproc::CHAIN_APPROX_SIMPLE,
            Point::new(0, 0),
        )
        .unwrap();
        (0..contours.len())
            .map(|i| {
                let rect = imgproc::bounding_rect(&contours.get(i).unwrap()).unwrap();
                let mut filled = Mat::zeros_size(image.size().unwrap(), core::CV_8UC1)
                    .unwrap()
                    .to_mat()
                    .unwrap();
                imgproc::draw_contours(
                    &mut filled,
                    &contours,
                    i as i32,
                    Scalar::all(255.0),
                    imgproc::FILLED,
                    imgproc::LINE_8,
                    &core::no_array(),
                    0,
                    Point::new(0, 0),
                )
                .unwrap();
                let mut own = Mat::default();
                core::bitwise_and(image, &filled, &mut own, &core::no_array()).unwrap();
                (rect, own)
            })
            .collect()
    }

    fn ours(regions: &Regions, rows: i32, cols: i32) -> Vec<(Rect, Vec<u8>)> {
        (0..regions.len())
            .map(|i| {
                let mut own = vec![0u8; (rows * cols) as usize];
                for (y, x0, x1) in regions.runs(i) {
                    own[(y * cols + x0) as usize..(y * cols + x1) as usize].fill(255);
                }
                (regions.bounds(i), own)
            })
            .collect()
    }

    #[test]
    fn the_regions_and_their_pixels_are_opencvs_external_contours_filled() {
        let mut regions = Regions::default();
        let mut nested = 0;
        for seed in 0..300 {
            // Sparse to dense, fine and blocky (blocks make rings round holes, and regions
            // inside them), down to images with one set pixel or none.
            let density = [0, 1, 3, 40, 100, 128, 160, 250][seed as usize % 8];
            let block = [1, 2, 3][seed as usize % 3];
            let (rows, cols) = (7 + seed as i32 % 23, 5 + seed as i32 % 31);
            let image = mask(rows, cols, density, block, seed);
            regions.find(image.data_bytes().unwrap(), cols as usize);
            let want = opencv_regions(&image);
            let got = ours(&regions, rows, cols);
            assert_eq!(got.len(), want.len(), "seed {seed}: the count of regions");
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(g.0, w.0, "seed {seed}, region {k}: bounds");
                assert!(
                    g.1 == w.1.data_bytes().unwrap(),
                    "seed {seed}, region {k}: pixels"
                );
            }
            // Regions in holes: set pixels that are no region's own outer component.
            let total: i32 = want
                .iter()
                .map(|(_, own)| core::count_non_zero(own).unwrap())
                .sum();
            assert_eq!(total, core::count_non_zero(&image).unwrap(), "seed {seed}");
            let mut components = Mat::default();
            let labels =
                imgproc::connected_components(&image, &mut components, 8, core::CV_32S).unwrap();
            nested += (labels - 1) as usize - want.len();
        }
        // The comparison saw regions inside others' holes.
        assert!(nested > 20, "only {nested} regions in holes");
    }

    #[test]
    fn a_ring_holds_what_lies_in_its_hole() {
        let cols = 9;
        #[rustfmt::skip]
        let image: Vec<u8> = [
            0, 0, 0, 0, 0, 0, 0, 0, 0,
            0, 1, 1, 1, 1, 1, 1, 1, 0,
            0, 1, 0, 0, 0, 0, 0, 1, 0,
            0, 1, 0, 0, 1, 0, 0, 1, 0,
            0, 1, 0, 0, 0, 0, 0, 1, 0,
            0, 1, 1, 1, 1, 1, 1, 1, 0,
            0, 0, 0, 0, 0, 0, 0, 0, 1,
        ]
        .iter()
        .map(|&p| p * 255)
        .collect();
        let mut regions = Regions::default();
        regions.find(&image, cols);
        // The ring (with its dot) and the corner pixel, which touches it diagonally.
        assert_eq!(regions.len(), 1);
        assert_eq!(regions.bounds(0), Rect::new(1, 1, 8, 6));
        let pixels: i32 = regions.runs(0).map(|(_, x0, x1)| x1 - x0).sum();
        assert_eq!(pixels, 7 + 7 + 2 * 3 + 1 + 1);
        regions.find(&[], cols);
        assert_eq!(regions.len(), 0);
        regions.find(&[], 0);
        assert_eq!(regions.len(), 0);
    }
}
