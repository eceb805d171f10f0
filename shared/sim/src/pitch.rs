//! The pitch as a top-down texture: grass with mowing stripes and fine noise (which gives
//! optical flow something to hold on to), and every FIFA line marking.

use opencv::core::{CV_8UC3, Mat, MatTraitConst, MatTraitManual, Point, Scalar, Size};
use opencv::imgproc;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The pitch's size and markings, metres: the one pitch every process knows.
pub use pitchcam_messages::pitch::{
    CENTRE_CIRCLE_RADIUS_M, CORNER_ARC_RADIUS_M, GOAL_AREA_DEPTH_M, GOAL_AREA_HALF_WIDTH_M,
    GOAL_HALF_WIDTH_M, LENGTH_M, PENALTY_AREA_DEPTH_M, PENALTY_AREA_HALF_WIDTH_M,
    PENALTY_SPOT_DISTANCE_M, WIDTH_M,
};
/// Line width, metres (FIFA: at most 12 cm).
pub const LINE_WIDTH_M: f64 = 0.12;

/// How the grass looks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchLook {
    /// Base grass colour, BGR.
    pub grass_bgr: [u8; 3],
    /// Relative brightness difference between neighbouring mowing stripes.
    pub stripe_contrast: f64,
    /// Number of mowing stripes along the length.
    pub stripes: u32,
    /// Amplitude of the per-texel grass noise, in grey levels.
    pub noise_amplitude: u8,
}

impl Default for PitchLook {
    fn default() -> Self {
        Self {
            grass_bgr: [40, 130, 50],
            stripe_contrast: 0.12,
            stripes: 20,
            noise_amplitude: 22,
        }
    }
}

/// A top-down texture of the pitch and a margin of grass around it.
#[derive(Debug)]
pub struct PitchTexture {
    pub image: Mat,
    pub px_per_m: f64,
    pub margin_m: f64,
    /// The texture at half and quarter resolution (area-filtered), for distant rows: sampling
    /// the full texture there skips texels and breaks thin lines into dashes.
    pub coarser: Vec<Mat>,
}

/// Errors from building the pitch.
#[derive(Debug, thiserror::Error)]
pub enum PitchError {
    #[error("OpenCV failed while drawing the pitch: {0}")]
    OpenCv(#[from] opencv::Error),
}

impl PitchTexture {
    /// Builds the texture; the noise comes from `seed`.
    pub fn new(
        look: &PitchLook,
        px_per_m: f64,
        margin_m: f64,
        seed: u64,
    ) -> Result<Self, PitchError> {
        let cols = ((LENGTH_M + 2.0 * margin_m) * px_per_m).round() as i32;
        let rows = ((WIDTH_M + 2.0 * margin_m) * px_per_m).round() as i32;
        let mut image = Mat::new_rows_cols_with_default(rows, cols, CV_8UC3, Scalar::all(0.0))?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let stripe_m = LENGTH_M / look.stripes.max(1) as f64;
        let data = image.data_bytes_mut()?;
        let row_bytes = cols as usize * 3;
        for (v, row) in data.chunks_exact_mut(row_bytes).enumerate() {
            let _ = v;
            for (u, px) in row.chunks_exact_mut(3).enumerate() {
                let x_m = u as f64 / px_per_m - margin_m;
                let stripe = ((x_m / stripe_m).floor() as i64).rem_euclid(2);
                let gain = if stripe == 0 {
                    1.0 + look.stripe_contrast / 2.0
                } else {
                    1.0 - look.stripe_contrast / 2.0
                };
                let noise = if look.noise_amplitude > 0 {
                    rng.gen_range(-(look.noise_amplitude as i32)..=look.noise_amplitude as i32)
                } else {
                    0
                };
                for (c, out) in px.iter_mut().enumerate() {
                    *out = (look.grass_bgr[c] as f64 * gain + noise as f64).clamp(0.0, 255.0) as u8;
                }
            }
        }
        let mut texture = Self {
            image,
            px_per_m,
            margin_m,
            coarser: Vec::new(),
        };
        texture.draw_markings()?;
        for _ in 0..2 {
            let finer = texture.coarser.last().unwrap_or(&texture.image);
            let size = opencv::core::Size::new(finer.cols() / 2, finer.rows() / 2);
            let mut half = Mat::default();
            opencv::imgproc::resize(
                finer,
                &mut half,
                size,
                0.0,
                0.0,
                opencv::imgproc::INTER_AREA,
            )?;
            texture.coarser.push(half);
        }
        Ok(texture)
    }

    /// Texture pixel of a pitch point, in 1/16 px fixed point for OpenCV's sub-pixel drawing.
    fn fixed(&self, x_m: f64, y_m: f64) -> Point {
        let u = (x_m + LENGTH_M / 2.0 + self.margin_m) * self.px_per_m;
        let v = (y_m + WIDTH_M / 2.0 + self.margin_m) * self.px_per_m;
        Point::new((u * 16.0).round() as i32, (v * 16.0).round() as i32)
    }

    fn fixed_len(&self, m: f64) -> i32 {
        (m * self.px_per_m * 16.0).round() as i32
    }

    fn draw_markings(&mut self) -> Result<(), PitchError> {
        const SHIFT: i32 = 4;
        let white = Scalar::new(235.0, 240.0, 240.0, 0.0);
        let thickness = (LINE_WIDTH_M * self.px_per_m).round().max(1.0) as i32;
        let (hl, hw) = (LENGTH_M / 2.0, WIDTH_M / 2.0);
        let mut segments: Vec<((f64, f64), (f64, f64))> = vec![
            ((-hl, -hw), (hl, -hw)),
            ((-hl, hw), (hl, hw)),
            ((-hl, -hw), (-hl, hw)),
            ((hl, -hw), (hl, hw)),
            ((0.0, -hw), (0.0, hw)),
        ];
        for side in [-1.0, 1.0] {
            let goal_x = side * hl;
            for (depth, half) in [
                (PENALTY_AREA_DEPTH_M, PENALTY_AREA_HALF_WIDTH_M),
                (GOAL_AREA_DEPTH_M, GOAL_AREA_HALF_WIDTH_M),
            ] {
                let inner = goal_x - side * depth;
                segments.push(((goal_x, -half), (inner, -half)));
                segments.push(((goal_x, half), (inner, half)));
                segments.push(((inner, -half), (inner, half)));
            }
        }
        let pts: Vec<_> = segments
            .iter()
            .map(|&((ax, ay), (bx, by))| (self.fixed(ax, ay), self.fixed(bx, by)))
            .collect();
        for (a, b) in pts {
            imgproc::line(
                &mut self.image,
                a,
                b,
                white,
                thickness,
                imgproc::LINE_AA,
                SHIFT,
            )?;
        }
        let radius = self.fixed_len(CENTRE_CIRCLE_RADIUS_M);
        let centre = self.fixed(0.0, 0.0);
        imgproc::circle(
            &mut self.image,
            centre,
            radius,
            white,
            thickness,
            imgproc::LINE_AA,
            SHIFT,
        )?;
        let spot = self.fixed_len(0.11);
        let fill_spot = |image: &mut Mat, at: Point| {
            imgproc::circle(image, at, spot, white, -1, imgproc::LINE_AA, SHIFT)
        };
        fill_spot(&mut self.image, centre)?;
        for side in [-1.0f64, 1.0] {
            let spot_x = side * (hl - PENALTY_SPOT_DISTANCE_M);
            let spot_centre = self.fixed(spot_x, 0.0);
            fill_spot(&mut self.image, spot_centre)?;
            // The arc is the part of the 9.15 m circle round the spot outside the penalty area.
            let inside = PENALTY_AREA_DEPTH_M - PENALTY_SPOT_DISTANCE_M;
            let half_angle = (inside / CENTRE_CIRCLE_RADIUS_M).acos().to_degrees();
            let (start, end) = if side > 0.0 {
                (180.0 - half_angle, 180.0 + half_angle)
            } else {
                (-half_angle, half_angle)
            };
            let axes = Size::new(radius, radius);
            imgproc::ellipse(
                &mut self.image,
                spot_centre,
                axes,
                0.0,
                start,
                end,
                white,
                thickness,
                imgproc::LINE_AA,
                SHIFT,
            )?;
        }
        let corner = self.fixed_len(CORNER_ARC_RADIUS_M);
        for (cx, cy, start) in [
            (-hl, -hw, 0.0),
            (hl, -hw, 90.0),
            (hl, hw, 180.0),
            (-hl, hw, 270.0),
        ] {
            let c = self.fixed(cx, cy);
            let axes = Size::new(corner, corner);
            imgproc::ellipse(
                &mut self.image,
                c,
                axes,
                0.0,
                start,
                start + 90.0,
                white,
                thickness,
                imgproc::LINE_AA,
                SHIFT,
            )?;
        }
        Ok(())
    }

    /// The affine map from texture pixels to pitch metres, as a 3x3 matrix.
    pub fn pitch_from_texture(&self) -> nalgebra::Matrix3<f64> {
        self.pitch_from_level(0)
    }

    /// Texture of mip level `level` (0: full resolution), if there is one.
    pub fn level(&self, level: usize) -> &Mat {
        if level == 0 {
            &self.image
        } else {
            &self.coarser[(level - 1).min(self.coarser.len() - 1)]
        }
    }

    pub fn levels(&self) -> usize {
        1 + self.coarser.len()
    }

    /// The map from level `level`'s texture pixels to pitch metres.
    pub fn pitch_from_level(&self, level: usize) -> nalgebra::Matrix3<f64> {
        let factor = (1u32 << level.min(self.coarser.len())) as f64;
        let s = factor / self.px_per_m;
        // An area-halved texel k covers fine texels 2k and 2k + 1: its centre is at 2k + 0.5.
        let centre_shift_m = (factor - 1.0) / 2.0 / self.px_per_m;
        nalgebra::Matrix3::new(
            s,
            0.0,
            centre_shift_m - (LENGTH_M / 2.0 + self.margin_m),
            0.0,
            s,
            centre_shift_m - (WIDTH_M / 2.0 + self.margin_m),
            0.0,
            0.0,
            1.0,
        )
    }
}
