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

use nalgebra::{Matrix3, Vector3};
use opencv::core::{CV_32S, Mat, MatTraitConst, Rect, Vector};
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
}

/// Finds the ball frame by frame.
#[derive(Debug, Default)]
pub struct BallFinder {
    /// The darker of blue and green, then of all three channels, per pixel.
    darker: Mat,
    darkest: Mat,
    white: Mat,
    labels: Mat,
    stats: Mat,
    centroids: Mat,
    channels: Vector<Mat>,
    previous: Option<(f64, f64)>,
}

impl BallFinder {
    pub fn new() -> Self {
        Self::default()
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
        let n = imgproc::connected_components_with_stats(
            &self.white,
            &mut self.labels,
            &mut self.stats,
            &mut self.centroids,
            8,
            CV_32S,
        )?;
        let pitch_from_image = image_from_pitch.and_then(|h| h.try_inverse());
        let mut best: Option<(f64, BallDetection)> = None;
        for label in 1..n {
            let stat = |k: i32| self.stats.at_2d::<i32>(label, k).copied();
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
            let cx = *self.centroids.at_2d::<f64>(label, 0)?;
            let cy = *self.centroids.at_2d::<f64>(label, 1)?;
            let diameter = (wf + hf) / 2.0;
            let ground = pitch_from_image.and_then(|inv| {
                // The ball's foot: its lowest point, taken to touch the ground.
                let v = inv * Vector3::new(cx, cy + diameter / 2.0, 1.0);
                (v.z.abs() > 1e-12).then(|| [v.x / v.z, v.y / v.z])
            });
            if let (Some(h), Some(g)) = (image_from_pitch, ground) {
                let expected = expected_diameter_px(h, g);
                // Where a ball would be under two pixels across it cannot be told from a
                // speck of a kit or a marking: nothing is claimed there.
                if expected < MIN_EXPECTED_PX {
                    continue;
                }
                if !(expected / SIZE_TOLERANCE..=expected * SIZE_TOLERANCE + 1.5)
                    .contains(&diameter)
                {
                    continue;
                }
            }
            if !self.stands_apart(Rect::new(x, y, w, h))? {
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
            };
            if best.is_none_or(|(s, _)| score > s) {
                best = Some((score, found));
            }
        }
        let found = best.map(|(_, b)| b);
        if let Some(b) = found {
            self.previous = Some((b.x_px, b.y_px));
        }
        Ok(found)
    }

    /// Whether the ring of pixels round a box is mostly not white: a ball stands apart; a
    /// blob that is part of a kit or a marking has white or bright neighbours.
    fn stands_apart(&self, b: Rect) -> opencv::Result<bool> {
        let (cols, rows) = (self.white.cols(), self.white.rows());
        let (mut ring, mut white) = (0, 0);
        let pad = 2;
        for yy in (b.y - pad)..(b.y + b.height + pad) {
            for xx in (b.x - pad)..(b.x + b.width + pad) {
                let inside = xx >= b.x && xx < b.x + b.width && yy >= b.y && yy < b.y + b.height;
                if inside || xx < 0 || yy < 0 || xx >= cols || yy >= rows {
                    continue;
                }
                ring += 1;
                if *self.white.at_2d::<u8>(yy, xx)? > 0 {
                    white += 1;
                }
            }
        }
        Ok(ring > 0 && white * 10 <= ring)
    }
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
