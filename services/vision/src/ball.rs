//! The ball in the frame: a small, bright, round blob, on the grass or in the air.
//!
//! The darkest of a pixel's three channels is high only where it is white (the grass is
//! green, the kits coloured). Bright regions are grouped (connected components) and each is
//! judged by its size (a ball is 2 to [`MAX_DIAMETER_PX`] pixels across, or, when the frame is
//! registered, within a factor of what a 22 cm ball measures at that point of the pitch), its
//! shape (about as wide as tall, and filling its box as a disk does) and how much brighter it
//! is than the grass round it. A line marking is long, a player's white kit is attached to
//! his coloured shirt and legs; neither passes. Of those that pass, the one nearest the ball's
//! previous position wins, else the roundest.
//!
//! Below the ball its shadow is looked for: a small dark patch on the grass, about as wide
//! as the ball, the first one straight below it. The shadow is where the ball is over the
//! pitch; with the ball's own image it gives the ball's height (the tracker works it out).
//! A ball on the ground sits on its shadow.

use nalgebra::{Matrix3, Vector3};
use opencv::core::{
    CV_32S, Mat, MatExprTraitConst, MatTrait, MatTraitConst, MatTraitConstManual, Rect, Vector,
};
use opencv::imgproc;

/// A ball's diameter, metres (FIFA size 5: 68-70 cm round).
pub const BALL_DIAMETER_M: f64 = 0.22;
/// The widest a ball is searched for, pixels.
pub const MAX_DIAMETER_PX: i32 = 24;
/// A pixel is white when its darkest channel is above this.
const WHITE_LEVEL: f64 = 200.0;
/// A blob's box must be filled at least this much (a disk fills 0.785 of its box) and be at
/// most this elongated.
const MIN_FILL: f64 = 0.5;
const MAX_ASPECT: f64 = 1.6;
/// With a registration: the blob's diameter within this factor of the expected one.
const SIZE_TOLERANCE: f64 = 1.8;
/// Where the registration says a ball would be narrower than this (pixels), none is
/// claimed.
const MIN_EXPECTED_PX: f64 = 2.0;
/// How far from its previous position (pixels per frame, at the full frame size) the ball is
/// preferred over a rounder blob.
const NEAR_PREVIOUS_PX: f64 = 40.0;
/// A ball found at the same place (within [`STILL_M`] metres) for this many frames in a row
/// is a fixture of the stadium; none is found within [`FIXTURE_REACH_M`] of it again. At most
/// [`MAX_FIXTURES`] are kept, the oldest forgotten first.
const FIXTURE_FRAMES: u32 = 50;
const STILL_M: f64 = 0.3;
const FIXTURE_REACH_M: f64 = 0.8;
const MAX_FIXTURES: usize = 16;
/// A blob this near (full-resolution pixels, or its diameter if larger) to where a junction
/// of the markings or a spot appears is that marking.
const ON_JUNCTION_PX: f64 = 3.0;
/// A pixel is in shadow when its brightness is below this share of the grass round it (a
/// shadow halves the light).
const SHADOW_LEVEL: f64 = 0.7;
/// How far below the ball its shadow is looked for: this many ball radii, at most
/// [`SHADOW_REACH_PX`] pixels.
const SHADOW_REACH_RADII: f64 = 80.0;
const SHADOW_REACH_PX: f64 = 240.0;

/// The ball found in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallDetection {
    /// Its centre and radius, full-resolution pixels.
    pub x_px: f64,
    pub y_px: f64,
    pub radius_px: f64,
    /// Where it is on the pitch, metres, taking it to be on the ground (needs the frame's
    /// registration).
    pub ground_m: Option<[f64; 2]>,
    /// Its shadow's centre, full-resolution pixels, when one was found below it.
    pub shadow_px: Option<[f64; 2]>,
}

/// Finds the ball frame by frame.
#[derive(Debug, Default)]
pub struct BallFinder {
    /// The darker of blue and green, then of all three channels, per pixel.
    darker: Mat,
    darkest: Mat,
    white: Mat,
    /// Near the previous position, the white opened (a fallback for a ball touching a kit).
    opened: Mat,
    /// The opening's 3 px disk, made once.
    disk: Mat,
    /// Where the ball found has stood still (metres), and for how many frames; the still
    /// white things of the stadium found so far.
    still: Option<([f64; 2], u32)>,
    fixtures: Vec<[f64; 2]>,
    /// The pitch's junctions and spots, metres, and where they appear in this frame.
    junctions_m: Vec<[f64; 2]>,
    junctions_px: Vec<[f64; 2]>,
    labels: Mat,
    stats: Mat,
    centroids: Mat,
    channels: Vector<Mat>,
    previous: Option<(f64, f64)>,
}

impl BallFinder {
    pub fn new() -> Self {
        Self {
            junctions_m: crate::field::marking_junctions(),
            ..Self::default()
        }
    }

    /// Forgets where the ball was (after a cut).
    pub fn reset(&mut self) {
        self.previous = None;
    }

    /// Finds the ball in a BGR frame. `image_from_pitch`, when the frame is registered, sets
    /// the size a ball has at each point and places it on the pitch.
    pub fn find(
        &mut self,
        frame: &Mat,
        image_from_pitch: Option<&Matrix3<f64>>,
    ) -> opencv::Result<Option<BallDetection>> {
        opencv::core::split(frame, &mut self.channels)?;
        let (b, g, r) = (
            self.channels.get(0)?,
            self.channels.get(1)?,
            self.channels.get(2)?,
        );
        opencv::core::min(&b, &g, &mut self.darker)?;
        opencv::core::min(&self.darker, &r, &mut self.darkest)?;
        imgproc::threshold(
            &self.darkest,
            &mut self.white,
            WHITE_LEVEL,
            255.0,
            imgproc::THRESH_BINARY,
        )?;
        self.junctions_px.clear();
        if let Some(h) = image_from_pitch {
            let (cols, rows) = (f64::from(frame.cols()), f64::from(frame.rows()));
            self.junctions_px
                .extend(self.junctions_m.iter().filter_map(|p| {
                    let v = h * Vector3::new(p[0], p[1], 1.0);
                    let (x, y) = (v.x / v.z, v.y / v.z);
                    (v.z.abs() > 1e-12
                        && (-8.0..cols + 8.0).contains(&x)
                        && (-8.0..rows + 8.0).contains(&y))
                    .then_some([x, y])
                }));
        }
        let mut mask = std::mem::take(&mut self.white);
        let mut best = self.best_blob(&mask, image_from_pitch)?;
        self.white = mask;
        if best.is_none()
            && let Some((px, py)) = self.previous
        {
            // Near where it was, the ball may touch a player: his white socks or shorts then
            // join it in one blob. Opened with a disk 3 px across, their thin strips go and the
            // ball (at least as wide) stays.
            let reach = NEAR_PREVIOUS_PX as i32;
            let (cols, rows) = (self.white.cols(), self.white.rows());
            let (x0, y0) = ((px as i32 - reach).max(0), (py as i32 - reach).max(0));
            let (x1, y1) = ((px as i32 + reach).min(cols), (py as i32 + reach).min(rows));
            if x1 > x0 && y1 > y0 {
                let roi = Rect::new(x0, y0, x1 - x0, y1 - y0);
                mask = std::mem::take(&mut self.opened);
                if mask.size()? != self.white.size()? {
                    mask = Mat::zeros(rows, cols, opencv::core::CV_8UC1)?.to_mat()?;
                } else {
                    mask.set_to_def(&opencv::core::Scalar::all(0.0))?;
                }
                if self.disk.empty() {
                    self.disk = imgproc::get_structuring_element(
                        imgproc::MORPH_ELLIPSE,
                        opencv::core::Size::new(3, 3),
                        opencv::core::Point::new(-1, -1),
                    )?;
                }
                let mut opened_roi = mask.roi_mut(roi)?;
                imgproc::morphology_ex(
                    &self.white.roi(roi)?,
                    &mut opened_roi,
                    imgproc::MORPH_OPEN,
                    &self.disk,
                    opencv::core::Point::new(-1, -1),
                    1,
                    opencv::core::BORDER_CONSTANT,
                    imgproc::morphology_default_border_value()?,
                )?;
                drop(opened_roi);
                best = self
                    .best_blob(&mask, image_from_pitch)?
                    .filter(|(_, b)| (b.x_px - px).hypot(b.y_px - py) <= NEAR_PREVIOUS_PX);
                self.opened = mask;
            }
        }
        let mut found = best.map(|(_, b)| b);
        if let Some(b) = &mut found {
            self.previous = Some((b.x_px, b.y_px));
            b.shadow_px = shadow_below(frame, b.x_px, b.y_px, b.radius_px)?;
        }
        self.note_fixture(found.and_then(|b| b.ground_m));
        Ok(found)
    }

    /// Follows how long the ball found has stood still on the pitch: one that has not moved
    /// for [`FIXTURE_FRAMES`] frames is a fixture of the stadium (a goal's frame, a flag, a
    /// painted dot), found from now on never again. (A fixed camera's ray to a fixed thing
    /// meets the ground at one point however the head turns.)
    fn note_fixture(&mut self, ground: Option<[f64; 2]>) {
        let Some(g) = ground else {
            self.still = None;
            return;
        };
        self.still = match self.still {
            Some((at, n)) if (at[0] - g[0]).hypot(at[1] - g[1]) <= STILL_M => Some((at, n + 1)),
            _ => Some((g, 1)),
        };
        if let Some((at, n)) = self.still
            && n >= FIXTURE_FRAMES
        {
            tracing::debug!(
                x = at[0],
                y = at[1],
                "a still white blob is a fixture, not the ball"
            );
            if self.fixtures.len() >= MAX_FIXTURES {
                self.fixtures.remove(0);
            }
            self.fixtures.push(at);
            self.still = None;
            self.previous = None;
        }
    }

    /// The likeliest ball among the blobs of a white `mask`, and its score.
    fn best_blob(
        &mut self,
        mask: &Mat,
        image_from_pitch: Option<&Matrix3<f64>>,
    ) -> opencv::Result<Option<(f64, BallDetection)>> {
        let (frame_cols, frame_rows) = (mask.cols(), mask.rows());
        let n = imgproc::connected_components_with_stats(
            mask,
            &mut self.labels,
            &mut self.stats,
            &mut self.centroids,
            8,
            CV_32S,
        )?;
        let pitch_from_image = image_from_pitch.and_then(|h| h.try_inverse());
        let mut best: Option<(f64, BallDetection)> = None;
        let (stats, centroids) = (
            self.stats.data_typed::<i32>()?,
            self.centroids.data_typed::<f64>()?,
        );
        let stat_cols = self.stats.cols();
        for label in 1..n {
            let stat =
                |k: i32| -> opencv::Result<i32> { Ok(stats[(label * stat_cols + k) as usize]) };
            let (x, y, w, h, area) = (
                stat(imgproc::CC_STAT_LEFT)?,
                stat(imgproc::CC_STAT_TOP)?,
                stat(imgproc::CC_STAT_WIDTH)?,
                stat(imgproc::CC_STAT_HEIGHT)?,
                stat(imgproc::CC_STAT_AREA)?,
            );
            if w < 2 || h < 2 || w > MAX_DIAMETER_PX || h > MAX_DIAMETER_PX {
                continue;
            }
            let (wf, hf) = (f64::from(w), f64::from(h));
            let fill = f64::from(area) / (wf * hf);
            let aspect = wf.max(hf) / wf.min(hf);
            if fill < MIN_FILL || aspect > MAX_ASPECT {
                continue;
            }
            let (cx, cy) = (
                centroids[2 * label as usize],
                centroids[2 * label as usize + 1],
            );
            let diameter = (wf + hf) / 2.0;
            let ground = pitch_from_image.and_then(|inv| {
                // The ball's foot: its lowest point, taken to touch the ground. Its ray meets
                // the ground in front of the camera when its homogeneous coordinate has the
                // sign of the bottom of the image's (the matrix is known up to its sign).
                let v = inv * Vector3::new(cx, cy + diameter / 2.0, 1.0);
                let bottom =
                    inv * Vector3::new(f64::from(frame_cols) / 2.0, f64::from(frame_rows), 1.0);
                (v.z * bottom.z > 0.0 && v.z.abs() > 1e-12).then(|| [v.x / v.z, v.y / v.z])
            });
            let near_previous = self.previous.is_some_and(|(px, py)| {
                ((cx - px).powi(2) + (cy - py).powi(2)).sqrt() <= NEAR_PREVIOUS_PX
            });
            if let Some(h) = image_from_pitch {
                // A ball in the air is nearer the camera than the ground its ray meets, so no
                // smaller than a ball there. One larger than a ball on the ground there, or
                // one whose ray meets the ground far away (a ball high in the air, seen
                // against the stands) or not at all, is taken only as the ball seen last
                // frame flying on: anywhere else it cannot be told from a speck of a kit,
                // a marking or the crowd.
                let plausible = match ground {
                    Some(g) => {
                        let expected = expected_diameter_px(h, g);
                        if diameter < expected / SIZE_TOLERANCE {
                            false
                        } else if expected < MIN_EXPECTED_PX
                            || diameter > expected * SIZE_TOLERANCE + 1.5
                        {
                            near_previous
                        } else {
                            true
                        }
                    }
                    None => near_previous,
                };
                if !plausible {
                    continue;
                }
            }
            if ground.is_some_and(|g| {
                self.fixtures
                    .iter()
                    .any(|f| (g[0] - f[0]).hypot(g[1] - f[1]) <= FIXTURE_REACH_M)
            }) {
                continue;
            }
            // On a junction of the markings or a spot: a white dot a ball's size that never
            // moves. A ball resting there is left to the tracker, which holds it.
            if self
                .junctions_px
                .iter()
                .any(|j| (cx - j[0]).hypot(cy - j[1]) <= ON_JUNCTION_PX.max(diameter))
            {
                continue;
            }
            if !stands_apart(mask, Rect::new(x, y, w, h))? {
                continue;
            }
            // Round and full scores near 1; near the previous position scores more.
            let mut score = fill / std::f64::consts::FRAC_PI_4 - (aspect - 1.0);
            if let Some((px, py)) = self.previous {
                let d = ((cx - px).powi(2) + (cy - py).powi(2)).sqrt();
                score += (1.0 - d / NEAR_PREVIOUS_PX).max(0.0) * 2.0;
            }
            let found = BallDetection {
                x_px: cx,
                y_px: cy,
                radius_px: diameter / 2.0,
                ground_m: ground,
                shadow_px: None,
            };
            if best.is_none_or(|(s, _)| score > s) {
                best = Some((score, found));
            }
        }
        Ok(best)
    }
}

/// Whether the ring of pixels round a box is mostly not white in `mask`: a ball stands apart;
/// a blob that is part of a kit or a marking has white or bright neighbours.
fn stands_apart(mask: &Mat, b: Rect) -> opencv::Result<bool> {
    {
        let (cols, rows) = (mask.cols(), mask.rows());
        let bytes = mask.data_bytes()?;
        let (mut ring, mut white) = (0, 0);
        let pad = 2;
        for yy in (b.y - pad)..(b.y + b.height + pad) {
            for xx in (b.x - pad)..(b.x + b.width + pad) {
                let inside = xx >= b.x && xx < b.x + b.width && yy >= b.y && yy < b.y + b.height;
                if inside || xx < 0 || yy < 0 || xx >= cols || yy >= rows {
                    continue;
                }
                ring += 1;
                if bytes[(yy * cols + xx) as usize] > 0 {
                    white += 1;
                }
            }
        }
        Ok(ring > 0 && white * 10 <= ring)
    }
}

/// The ball's shadow below a ball at `(cx, cy)` of radius `r` pixels: the first patch of
/// shadowed rows straight below it, as wide as a ball's shadow (an ellipse 2.4 radii across)
/// and no taller than one, with unshadowed grass above and below it.
fn shadow_below(frame: &Mat, cx: f64, cy: f64, r: f64) -> opencv::Result<Option<[f64; 2]>> {
    let (cols, rows) = (frame.cols(), frame.rows());
    let half = (1.5 * r + 1.0).ceil() as i32;
    let (x0, x1) = (
        (cx.round() as i32 - half).max(0),
        (cx.round() as i32 + half).min(cols - 1),
    );
    let y0 = (cy + 0.5 * r).round() as i32;
    let y1 = ((cy + (SHADOW_REACH_RADII * r).min(SHADOW_REACH_PX)).round() as i32).min(rows - 1);
    if x1 <= x0 || y1 <= y0 || y0 < 0 {
        return Ok(None);
    }
    let brightness = |x: i32, y: i32| -> opencv::Result<f64> {
        let p = frame.at_2d::<opencv::core::Vec3b>(y, x)?;
        Ok(f64::from(p[0]) + f64::from(p[1]) + f64::from(p[2]))
    };
    // The grass round the search: the median brightness of the window's outer columns.
    let mut sample = Vec::with_capacity(2 * (y1 - y0 + 1) as usize);
    for y in (y0..=y1).step_by(2) {
        for x in [x0, x1] {
            sample.push(brightness(x, y)?);
        }
    }
    sample.sort_by(f64::total_cmp);
    let grass = sample[sample.len() / 2];
    if grass <= 0.0 {
        return Ok(None);
    }
    let need = (1.2 * r).max(2.0);
    let tallest = (1.2 * r + 3.0).ceil() as i32;
    let (mut run_start, mut sum_x, mut sum_y, mut count) = (None, 0.0, 0.0, 0.0);
    for y in y0..=y1 {
        let (mut dark, mut row_x) = (0.0, 0.0);
        for x in x0..=x1 {
            if brightness(x, y)? < SHADOW_LEVEL * grass {
                dark += 1.0;
                row_x += f64::from(x);
            }
        }
        let shadowed = dark >= need;
        match (run_start, shadowed) {
            (None, true) => {
                run_start = Some(y);
                (sum_x, sum_y, count) = (row_x, f64::from(y) * dark, dark);
            }
            (Some(start), true) => {
                if y - start >= tallest {
                    // Taller than a ball's shadow: a player's legs, a dark kit.
                    return Ok(None);
                }
                sum_x += row_x;
                sum_y += f64::from(y) * dark;
                count += dark;
            }
            (Some(_), false) => {
                let (sx, sy) = (sum_x / count, sum_y / count);
                return Ok(((sx - cx).abs() <= r + 1.0).then_some([sx + 0.5, sy + 0.5]));
            }
            (None, false) => {}
        }
    }
    Ok(None)
}

/// The diameter, pixels, of a ball on the ground at pitch point `g` in a frame whose
/// homography is `h`: the image of a 22 cm step across the pitch there (a lower bound for a
/// ball in the air, which is nearer the camera).
fn expected_diameter_px(h: &Matrix3<f64>, g: [f64; 2]) -> f64 {
    let project = |x: f64, y: f64| {
        let v = h * Vector3::new(x, y, 1.0);
        (v.x / v.z, v.y / v.z)
    };
    let r = BALL_DIAMETER_M / 2.0;
    let (ax, ay) = project(g[0] - r, g[1]);
    let (bx, by) = project(g[0] + r, g[1]);
    ((bx - ax).powi(2) + (by - ay).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use opencv::core::{CV_8UC3, Point, Scalar};

    use super::*;

    /// A grass frame with white disks of radius 3 px at `at`.
    fn frame(at: &[(i32, i32)]) -> Mat {
        let mut m =
            Mat::new_rows_cols_with_default(270, 480, CV_8UC3, Scalar::new(40.0, 130.0, 50.0, 0.0))
                .unwrap();
        for &(x, y) in at {
            imgproc::circle(
                &mut m,
                Point::new(x, y),
                3,
                Scalar::all(250.0),
                -1,
                imgproc::LINE_8,
                0,
            )
            .unwrap();
        }
        m
    }

    #[test]
    fn a_white_dot_that_never_moves_is_a_fixture_and_a_moving_ball_is_still_found() {
        // 20 px a metre, the centre spot at the image's centre: a 22 cm ball is 4.4 px.
        let h = Matrix3::new(20.0, 0.0, 240.0, 0.0, 20.0, 135.0, 0.0, 0.0, 1.0);
        let mut finder = BallFinder::new();
        // A still white thing off the spots (a flag, the top of a post).
        let still = (400, 60);
        for i in 0..FIXTURE_FRAMES {
            let found = finder.find(&frame(&[still]), Some(&h)).unwrap();
            assert!(
                found.is_some(),
                "frame {i}: the still dot looks like a ball"
            );
        }
        assert!(finder.find(&frame(&[still]), Some(&h)).unwrap().is_none());
        // The ball rolls on beside it: found, frame after frame.
        for i in 0..10 {
            let ball = (100 + 6 * i, 200);
            let found = finder
                .find(&frame(&[still, ball]), Some(&h))
                .unwrap()
                .unwrap();
            assert!((found.x_px - f64::from(ball.0)).abs() < 1.0, "{found:?}");
        }
        // A dot on the centre spot is the spot.
        let mut fresh = BallFinder::new();
        assert!(
            fresh
                .find(&frame(&[(240, 135)]), Some(&h))
                .unwrap()
                .is_none()
        );
    }
}
