//! Camera motion from KLT optical flow on corners of the pitch (never on players, which move
//! on their own), re-seeded continuously as points leave: the paper's mean flow vector, and a
//! similarity transform (translation, rotation, and scale for zoom) fitted with RANSAC.
//!
//! Seeding runs on one horizontal band of the image per frame, in turn, so that corner
//! detection (the costliest step at full size) is spread over frames. The previous frame's
//! pyramid is kept, so each frame's pyramid is built once; the points are tracked by
//! [`LucasKanade`], OpenCV's pyramidal KLT to the bit.

use opencv::core::{
    self, Mat, MatTraitConst, MatTraitConstManual, MatTraitManual, Point, Point2f, Rect, Scalar,
    Vector,
};
use opencv::imgproc;

use crate::corners::{CornerFinder, Wanted};
use crate::lk::{Criteria, LucasKanade, Pyramid};

/// Similarity `x' = s R(theta) (x - c) + c + t` about the image centre `c`, in the pixels it
/// was fitted in.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Similarity {
    pub scale: f32,
    pub rotation_rad: f32,
    /// Where the image centre moved: the camera's pan and tilt seen in the image.
    pub centre_dx: f32,
    pub centre_dy: f32,
    pub inliers: u32,
}

/// One frame's motion estimate, in the working resolution's pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    pub mean_dx: f32,
    pub mean_dy: f32,
    pub points: u32,
    pub similarity: Option<Similarity>,
    /// Fraction of the tracked points that fit the similarity: low across a cut.
    pub inlier_ratio: f32,
}

/// Settings of the tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionSettings {
    pub max_points: u32,
    pub min_points: u32,
    /// Horizontal bands the image is split into for seeding (one band per frame).
    pub seed_bands: u32,
    /// RANSAC inlier distance, working pixels.
    pub inlier_px: f32,
}

#[derive(Debug)]
pub struct MotionTracker {
    settings: MotionSettings,
    prev_pyramid: Pyramid,
    pyramid: Pyramid,
    lk: LucasKanade,
    points: Vector<Point2f>,
    next_points: Vector<Point2f>,
    kept: Vector<Point2f>,
    new_points: Vector<Point2f>,
    status: Vec<u8>,
    seed_mask: Mat,
    corners: CornerFinder,
    /// OpenCV's filled disc of [`SEED_GAP_PX`], row by row, stamped around each tracked
    /// point into the seed mask (learnt from `imgproc::circle` at the first seeding).
    disc: Vec<(i32, i32, i32)>,
    band: u32,
    /// Matched pairs of this frame (previous, next), working pixels.
    pairs: Vec<([f32; 2], [f32; 2])>,
    inlier_flags: Vec<bool>,
    best_flags: Vec<bool>,
    /// The last frame's motion: where tracked points are first looked for.
    guess: [f32; 2],
    rng: u64,
}

/// An 11 px window ([`crate::lk::WINDOW`]) over 4 pyramid levels follows some 40 working
/// pixels a frame; the previous frame's motion is each point's first guess, so a steady pan
/// costs no range.
const LEVELS: i32 = 3;
/// At most 20 iterations a level, or until a step is 0.01 px or less.
const CRITERIA: Criteria = Criteria {
    max_count: 20,
    epsilon: 0.01,
};
/// Windows flatter than this (the smaller eigenvalue of the gradient matrix, per pixel) lose
/// their point.
const MIN_EIGEN: f32 = 1e-4;

impl MotionTracker {
    pub fn new(settings: MotionSettings) -> Self {
        // The point lists never hold more than `max_points`: made that large at once, none
        // grows on the frame path when a frame first needs them all (after a cut, say).
        let most = settings.max_points as usize;
        Self {
            settings,
            prev_pyramid: Pyramid::default(),
            pyramid: Pyramid::default(),
            lk: LucasKanade::default(),
            points: Vector::with_capacity(most),
            next_points: Vector::with_capacity(most),
            kept: Vector::with_capacity(most),
            new_points: Vector::with_capacity(most),
            status: Vec::with_capacity(most),
            seed_mask: Mat::default(),
            corners: CornerFinder::default(),
            disc: Vec::new(),
            band: 0,
            pairs: Vec::with_capacity(most),
            inlier_flags: Vec::with_capacity(most),
            best_flags: Vec::with_capacity(most),
            guess: [0.0, 0.0],
            rng: 0x9e37_79b9_7f4a_7c15,
        }
    }

    /// Forgets every point and the previous frame: no motion is measured across a cut.
    pub fn reset(&mut self) {
        self.points.clear();
        self.prev_pyramid.clear();
        self.guess = [0.0, 0.0];
    }

    /// Tracks the points from the previous frame into `gray`, keeps those still on the pitch
    /// and off the players (`track_mask` nonzero), estimates the motion, and seeds new points
    /// where `track_mask` allows. `None` when there was no previous frame to compare with.
    pub fn step(&mut self, gray: &Mat, track_mask: &Mat) -> opencv::Result<Option<Motion>> {
        self.pyramid.build(gray, LEVELS)?;
        let comparable = self.prev_pyramid.size() == self.pyramid.size();
        let mut motion = None;
        if comparable && !self.points.is_empty() {
            motion = Some(self.track(gray, track_mask)?);
        } else {
            self.points.clear();
        }
        self.seed(gray, track_mask)?;
        std::mem::swap(&mut self.prev_pyramid, &mut self.pyramid);
        Ok(motion)
    }

    fn track(&mut self, gray: &Mat, track_mask: &Mat) -> opencv::Result<Motion> {
        self.next_points.clear();
        for p in &self.points {
            self.next_points
                .push(Point2f::new(p.x + self.guess[0], p.y + self.guess[1]));
        }
        self.lk.track(
            &self.prev_pyramid,
            &self.pyramid,
            self.points.as_slice(),
            self.next_points.as_mut_slice(),
            &mut self.status,
            LEVELS,
            CRITERIA,
            MIN_EIGEN,
        )?;
        let (cols, rows) = (gray.cols() as f32, gray.rows() as f32);
        if track_mask.size()? != gray.size()? || track_mask.typ() != core::CV_8UC1 {
            return Err(opencv::Error::new(
                core::StsUnmatchedSizes,
                format!(
                    "the track mask ({:?}, type {}) is not a one-byte image of the flow image's size ({:?})",
                    track_mask.size()?,
                    track_mask.typ(),
                    gray.size()?
                ),
            ));
        }
        let (mask_cols, mask) = (track_mask.cols(), track_mask.data_bytes()?);
        self.pairs.clear();
        self.kept.clear();
        for i in 0..self.points.len() {
            if self.status[i] == 0 {
                continue;
            }
            let (p, q) = (self.points.get(i)?, self.next_points.get(i)?);
            if !(q.x >= 0.0 && q.y >= 0.0 && q.x < cols - 1.0 && q.y < rows - 1.0) {
                continue;
            }
            self.pairs.push(([p.x, p.y], [q.x, q.y]));
            // A point that moved onto a player or off the pitch is not tracked further (it
            // still counts this once: it was on the pitch in the previous frame).
            if mask[(q.y as i32 * mask_cols + q.x as i32) as usize] != 0 {
                self.kept.push(q);
            }
        }
        std::mem::swap(&mut self.points, &mut self.kept);
        let centre = [cols / 2.0, rows / 2.0];
        let similarity = self.fit_similarity(centre);
        // The mean flow of the points that agree with the camera's motion (all points when no
        // similarity could be fitted), the paper's overall metric of the camera's movement.
        let (mut sx, mut sy, mut n) = (0.0f64, 0.0f64, 0u32);
        for (i, (p, q)) in self.pairs.iter().enumerate() {
            if similarity.is_none() || self.best_flags.get(i).copied().unwrap_or(false) {
                sx += (q[0] - p[0]) as f64;
                sy += (q[1] - p[1]) as f64;
                n += 1;
            }
        }
        let inlier_ratio = match similarity {
            Some(s) if !self.pairs.is_empty() => s.inliers as f32 / self.pairs.len() as f32,
            _ => 0.0,
        };
        self.guess = match similarity {
            Some(s) => [s.centre_dx, s.centre_dy],
            None => [0.0, 0.0],
        };
        Ok(Motion {
            mean_dx: if n > 0 { (sx / n as f64) as f32 } else { 0.0 },
            mean_dy: if n > 0 { (sy / n as f64) as f32 } else { 0.0 },
            points: n,
            similarity,
            inlier_ratio,
        })
    }

    fn next_random(&mut self, below: usize) -> usize {
        // xorshift64*: a fixed seed, so the same frames give the same estimate.
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        (self.rng.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 33) as usize % below.max(1)
    }

    /// RANSAC over pairs of matches, then a least-squares refit on the inliers.
    fn fit_similarity(&mut self, c: [f32; 2]) -> Option<Similarity> {
        let n = self.pairs.len();
        if n < 4 {
            return None;
        }
        // The inlier distance grows with the motion: perspective spreads a fast pan's flow
        // over the image by a few per cent.
        let threshold = self.settings.inlier_px + 0.05 * self.guess[0].hypot(self.guess[1]);
        let threshold2 = threshold * threshold;
        let mut best = 0usize;
        self.best_flags.clear();
        self.best_flags.resize(n, false);
        for _ in 0..64 {
            let i = self.next_random(n);
            let j = self.next_random(n);
            if i == j {
                continue;
            }
            let Some(model) = solve_similarity(&[self.pairs[i], self.pairs[j]], c) else {
                continue;
            };
            self.inlier_flags.clear();
            let mut count = 0;
            for (p, q) in &self.pairs {
                let r = model.apply(*p, c);
                let inlier = (r[0] - q[0]).powi(2) + (r[1] - q[1]).powi(2) <= threshold2;
                count += inlier as usize;
                self.inlier_flags.push(inlier);
            }
            if count > best {
                best = count;
                std::mem::swap(&mut self.best_flags, &mut self.inlier_flags);
                if count == n {
                    break;
                }
            }
        }
        if best < 4 {
            return None;
        }
        // Refit on the inliers, twice: the second pass re-selects inliers under the refit.
        let mut model = None;
        for _ in 0..2 {
            let inliers = self
                .pairs
                .iter()
                .zip(&self.best_flags)
                .filter_map(|(pair, &ok)| ok.then_some(*pair));
            model = solve_similarity_iter(inliers, c);
            let m = model?;
            for (flag, (p, q)) in self.best_flags.iter_mut().zip(&self.pairs) {
                let r = m.apply(*p, c);
                *flag = (r[0] - q[0]).powi(2) + (r[1] - q[1]).powi(2) <= threshold2;
            }
        }
        let m = model?;
        let inliers = self.best_flags.iter().filter(|&&f| f).count() as u32;
        Some(Similarity {
            scale: (m.a * m.a + m.b * m.b).sqrt(),
            rotation_rad: m.b.atan2(m.a),
            centre_dx: m.tx,
            centre_dy: m.ty,
            inliers,
        })
    }

    /// Adds corners in this frame's seeding band, away from the points already tracked.
    fn seed(&mut self, gray: &Mat, track_mask: &Mat) -> opencv::Result<()> {
        let s = self.settings;
        let wanted = s.max_points as i32 - self.points.len() as i32;
        let bands = s.seed_bands.max(1) as i32;
        // With few points left (a start, a cut), seed the whole image at once.
        let whole = (self.points.len() as u32) < s.min_points / 2;
        if wanted <= 0 {
            return Ok(());
        }
        let (w, h) = (gray.cols(), gray.rows());
        let band_h = (h + bands - 1) / bands;
        let roi = if whole {
            Rect::new(0, 0, w, h)
        } else {
            let y0 = (self.band as i32 % bands) * band_h;
            Rect::new(0, y0, w, band_h.min(h - y0))
        };
        self.band = self.band.wrapping_add(1);
        if roi.height <= 0 {
            return Ok(());
        }
        crate::masks::copy(track_mask, &mut self.seed_mask)?;
        if self.disc.is_empty() {
            self.disc = disc_rows(SEED_GAP_PX)?;
        }
        // No new corner within the gap of a tracked one: the disc's pixels cleared, as
        // `imgproc::circle` would (filled, 8-connected), without a call per point.
        let (cols, rows) = (self.seed_mask.cols(), self.seed_mask.rows());
        let mask = self.seed_mask.data_bytes_mut()?;
        for p in &self.points {
            clear_disc(mask, cols, rows, &self.disc, p.x as i32, p.y as i32);
        }
        let per_band = if whole {
            wanted
        } else {
            (wanted / 2).max(8).min(wanted)
        };
        // OpenCV's `goodFeaturesToTrack(gray(roi), .., per_band, 0.01, 6, seed_mask(roi), 3)`,
        // point for point.
        self.corners.find(
            gray,
            roi,
            &self.seed_mask,
            Wanted {
                max: per_band as usize,
                quality: 0.01,
                min_distance: 6.0,
            },
            &mut self.new_points,
        )?;
        for p in &self.new_points {
            self.points
                .push(Point2f::new(p.x + roi.x as f32, p.y + roi.y as f32));
        }
        Ok(())
    }
}

/// How near a tracked point no new corner is seeded, working pixels.
const SEED_GAP_PX: i32 = 6;

/// The rows of OpenCV's filled disc of `radius` (`imgproc::circle`, thickness -1, LINE_8):
/// each `(dy, dx0, dx1)`, the pixels `dx0..=dx1` of row `dy` about the centre. Drawn once
/// into a small image and read back, so the disc is OpenCV's own to the pixel; a row that is
/// not one run is refused.
fn disc_rows(radius: i32) -> opencv::Result<Vec<(i32, i32, i32)>> {
    let side = 2 * radius + 3;
    let centre = radius + 1;
    let mut image = Mat::new_rows_cols_with_default(side, side, core::CV_8UC1, Scalar::all(0.0))?;
    imgproc::circle(
        &mut image,
        Point::new(centre, centre),
        radius,
        Scalar::all(255.0),
        -1,
        imgproc::LINE_8,
        0,
    )?;
    let bytes = image.data_bytes()?;
    let mut out = Vec::new();
    for (y, row) in bytes.chunks_exact(side as usize).enumerate() {
        let set: Vec<i32> = (0..side).filter(|&x| row[x as usize] != 0).collect();
        let (Some(&x0), Some(&x1)) = (set.first(), set.last()) else {
            continue;
        };
        if set.len() as i32 != x1 - x0 + 1 {
            return Err(opencv::Error::new(
                core::StsInternal,
                format!("OpenCV's disc of radius {radius} has a row that is not one run"),
            ));
        }
        out.push((y as i32 - centre, x0 - centre, x1 - centre));
    }
    Ok(out)
}

/// Clears `disc`'s pixels about (`cx`, `cy`) in a continuous one-byte image of `cols` x
/// `rows`, clipped to it as OpenCV clips a drawing.
fn clear_disc(mask: &mut [u8], cols: i32, rows: i32, disc: &[(i32, i32, i32)], cx: i32, cy: i32) {
    for &(dy, dx0, dx1) in disc {
        let y = cy + dy;
        let (x0, x1) = ((cx + dx0).max(0), (cx + dx1).min(cols - 1));
        if y < 0 || y >= rows || x0 > x1 {
            continue;
        }
        let row = (y * cols) as usize;
        mask[row + x0 as usize..=row + x1 as usize].fill(0);
    }
}

/// `x' = [a -b; b a](x - c) + c + t`.
#[derive(Debug, Clone, Copy)]
struct SimilarityModel {
    a: f32,
    b: f32,
    tx: f32,
    ty: f32,
}

impl SimilarityModel {
    fn apply(&self, p: [f32; 2], c: [f32; 2]) -> [f32; 2] {
        let (x, y) = (p[0] - c[0], p[1] - c[1]);
        [
            self.a * x - self.b * y + c[0] + self.tx,
            self.b * x + self.a * y + c[1] + self.ty,
        ]
    }
}

fn solve_similarity(pairs: &[([f32; 2], [f32; 2])], c: [f32; 2]) -> Option<SimilarityModel> {
    solve_similarity_iter(pairs.iter().copied(), c)
}

/// Least-squares similarity (Umeyama without reflection) in coordinates about `c`. (Weighting
/// the pairs towards the centre, where perspective makes a similarity exact, was tried: it
/// removed the perspective bias but added more noise than it took away, 0.144 px median
/// centre error against 0.115 unweighted at 1280x720.)
fn solve_similarity_iter(
    pairs: impl Iterator<Item = ([f32; 2], [f32; 2])> + Clone,
    c: [f32; 2],
) -> Option<SimilarityModel> {
    let (mut n, mut mp, mut mq) = (0.0f64, [0.0f64; 2], [0.0f64; 2]);
    for (p, q) in pairs.clone() {
        n += 1.0;
        for k in 0..2 {
            mp[k] += (p[k] - c[k]) as f64;
            mq[k] += (q[k] - c[k]) as f64;
        }
    }
    if n < 2.0 {
        return None;
    }
    mp = mp.map(|v| v / n);
    mq = mq.map(|v| v / n);
    let (mut sxx, mut sab, mut sba) = (0.0f64, 0.0f64, 0.0f64);
    for (p, q) in pairs {
        let (px, py) = ((p[0] - c[0]) as f64 - mp[0], (p[1] - c[1]) as f64 - mp[1]);
        let (qx, qy) = ((q[0] - c[0]) as f64 - mq[0], (q[1] - c[1]) as f64 - mq[1]);
        sxx += px * px + py * py;
        sab += px * qx + py * qy;
        sba += px * qy - py * qx;
    }
    if sxx <= 1e-9 {
        return None;
    }
    let (a, b) = (sab / sxx, sba / sxx);
    // t = mean(q) - [a -b; b a] mean(p)
    let tx = mq[0] - (a * mp[0] - b * mp[1]);
    let ty = mq[1] - (b * mp[0] + a * mp[1]);
    Some(SimilarityModel {
        a: a as f32,
        b: b as f32,
        tx: tx as f32,
        ty: ty as f32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_disc_clears_what_opencvs_circle_clears_wherever_its_centre_lies() {
        let disc = disc_rows(SEED_GAP_PX).unwrap();
        assert_eq!(disc.len(), 2 * SEED_GAP_PX as usize + 1, "{disc:?}");
        let (cols, rows) = (23, 17);
        // Centres inside, on and beyond every edge, as tracked points near a border give.
        for cy in -8..rows + 8 {
            for cx in -8..cols + 8 {
                let mut want =
                    Mat::new_rows_cols_with_default(rows, cols, core::CV_8UC1, Scalar::all(255.0))
                        .unwrap();
                let mut got = want.clone();
                imgproc::circle(
                    &mut want,
                    Point::new(cx, cy),
                    SEED_GAP_PX,
                    Scalar::all(0.0),
                    -1,
                    imgproc::LINE_8,
                    0,
                )
                .unwrap();
                clear_disc(got.data_bytes_mut().unwrap(), cols, rows, &disc, cx, cy);
                assert_eq!(
                    got.data_bytes().unwrap(),
                    want.data_bytes().unwrap(),
                    "centre ({cx}, {cy})"
                );
            }
        }
    }

    #[test]
    fn similarity_is_recovered_exactly_from_clean_pairs() {
        let c = [320.0, 180.0];
        let truth = SimilarityModel {
            a: 1.02 * 0.01f32.cos(),
            b: 1.02 * 0.01f32.sin(),
            tx: 3.5,
            ty: -1.25,
        };
        let pairs: Vec<_> = (0..20)
            .map(|i| {
                let p = [50.0 + 27.0 * i as f32, 40.0 + 13.0 * (i % 7) as f32];
                (p, truth.apply(p, c))
            })
            .collect();
        let m = solve_similarity(&pairs, c).unwrap();
        for (got, want) in [
            (m.a, truth.a),
            (m.b, truth.b),
            (m.tx, truth.tx),
            (m.ty, truth.ty),
        ] {
            assert!((got - want).abs() < 1e-4, "{m:?} vs {truth:?}");
        }
    }
}
