//! The per-frame analysis: the pitch mask from an HSV range, and the camera's image motion
//! from KLT optical flow on points that lie on the pitch (never on players, which move on
//! their own). Points are re-seeded continuously as the view moves.
//!
//! Buffers are allocated on the first frame and reused: the per-frame path does not allocate
//! once their sizes are known.

use opencv::core::{
    self, BORDER_CONSTANT, Mat, MatTraitConst, Point, Point2f, Scalar, Size, TermCriteria, Vector,
};
use opencv::imgproc;
use opencv::video;
use pitchcam_runtime::config::VisionConfig;

/// What one frame yields.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameAnalysis {
    /// Fraction of the image that is pitch.
    pub pitch_fraction: f32,
    /// Robust mean motion of tracked pitch points since the previous frame, in
    /// full-resolution pixels.
    pub flow_dx_px: f32,
    pub flow_dy_px: f32,
    pub flow_points: u32,
    pub flow_valid: bool,
}

/// The vision stage's state between frames.
#[derive(Debug)]
pub struct Vision {
    config: VisionConfig,
    small: Mat,
    hsv: Mat,
    mask: Mat,
    seed_mask: Mat,
    gray: Mat,
    prev_gray: Mat,
    points: Vector<Point2f>,
    /// Points that survived tracking, swapped with `points` after each frame.
    kept: Vector<Point2f>,
    next_points: Vector<Point2f>,
    new_points: Vector<Point2f>,
    status: Vector<u8>,
    errors: Vector<f32>,
    erode_kernel: Mat,
    frames_since_seed: u32,
    dx: Vec<f32>,
    dy: Vec<f32>,
    scratch: Vec<f32>,
}

impl Vision {
    pub fn new(config: &VisionConfig) -> Self {
        Self {
            config: config.clone(),
            small: Mat::default(),
            hsv: Mat::default(),
            mask: Mat::default(),
            seed_mask: Mat::default(),
            gray: Mat::default(),
            prev_gray: Mat::default(),
            points: Vector::new(),
            kept: Vector::new(),
            next_points: Vector::new(),
            new_points: Vector::new(),
            status: Vector::new(),
            errors: Vector::new(),
            erode_kernel: imgproc::get_structuring_element(
                imgproc::MORPH_RECT,
                Size::new(7, 7),
                Point::new(-1, -1),
            )
            .unwrap_or_default(),
            frames_since_seed: u32::MAX,
            dx: Vec::new(),
            dy: Vec::new(),
            scratch: Vec::new(),
        }
    }

    /// Analyses one full-resolution BGR frame.
    pub fn process(&mut self, frame: &Mat) -> opencv::Result<FrameAnalysis> {
        let full = frame.size()?;
        let work_w = (self.config.work_width as i32).min(full.width);
        let work_h =
            ((full.height as f64 * work_w as f64 / full.width as f64).round() as i32).max(1);
        let scale = full.width as f32 / work_w as f32;
        if work_w == full.width {
            frame.copy_to(&mut self.small)?;
        } else {
            imgproc::resize(
                frame,
                &mut self.small,
                Size::new(work_w, work_h),
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )?;
        }
        imgproc::cvt_color(&self.small, &mut self.hsv, imgproc::COLOR_BGR2HSV, 0)?;
        let [hl, sl, vl] = self.config.pitch_hsv_low.map(f64::from);
        let [hh, sh, vh] = self.config.pitch_hsv_high.map(f64::from);
        core::in_range(
            &self.hsv,
            &Scalar::new(hl, sl, vl, 0.0),
            &Scalar::new(hh, sh, vh, 0.0),
            &mut self.mask,
        )?;
        let pitch_fraction = core::count_non_zero(&self.mask)? as f32 / (work_w * work_h) as f32;
        imgproc::cvt_color(&self.small, &mut self.gray, imgproc::COLOR_BGR2GRAY, 0)?;

        let mut analysis = FrameAnalysis {
            pitch_fraction,
            ..FrameAnalysis::default()
        };
        let same_size = self.prev_gray.size()? == self.gray.size()?;
        if same_size && !self.points.is_empty() {
            self.track(scale, &mut analysis)?;
        } else {
            self.points.clear();
        }
        self.frames_since_seed = self.frames_since_seed.saturating_add(1);
        if (self.points.len() as u32) < self.config.min_points
            || self.frames_since_seed >= self.config.reseed_interval_frames
        {
            self.reseed()?;
        }
        core::swap(&mut self.prev_gray, &mut self.gray)?;
        Ok(analysis)
    }

    fn track(&mut self, scale: f32, analysis: &mut FrameAnalysis) -> opencv::Result<()> {
        video::calc_optical_flow_pyr_lk(
            &self.prev_gray,
            &self.gray,
            &self.points,
            &mut self.next_points,
            &mut self.status,
            &mut self.errors,
            Size::new(21, 21),
            3,
            TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 30, 0.01)?,
            0,
            1e-4,
        )?;
        let (cols, rows) = (self.gray.cols() as f32, self.gray.rows() as f32);
        self.dx.clear();
        self.dy.clear();
        self.kept.clear();
        for i in 0..self.points.len() {
            if self.status.get(i)? == 0 {
                continue;
            }
            let (p, q) = (self.points.get(i)?, self.next_points.get(i)?);
            if !(q.x >= 0.0 && q.y >= 0.0 && q.x < cols - 1.0 && q.y < rows - 1.0) {
                continue;
            }
            // A point that moved off the pitch is on a player or beyond the touchline now.
            if *self.mask.at_2d::<u8>(q.y as i32, q.x as i32)? == 0 {
                continue;
            }
            self.dx.push(q.x - p.x);
            self.dy.push(q.y - p.y);
            self.kept.push(q);
        }
        std::mem::swap(&mut self.points, &mut self.kept);
        if let Some((dx, dy, n)) = robust_mean(&self.dx, &self.dy, &mut self.scratch) {
            analysis.flow_dx_px = dx * scale;
            analysis.flow_dy_px = dy * scale;
            analysis.flow_points = n;
            analysis.flow_valid = n >= self.config.min_flow_points;
        }
        Ok(())
    }

    /// Adds new corners on the pitch, away from the points already tracked.
    fn reseed(&mut self) -> opencv::Result<()> {
        self.frames_since_seed = 0;
        let wanted = self.config.max_points as i32 - self.points.len() as i32;
        if wanted <= 0 {
            return Ok(());
        }
        // Eroding keeps seeds off the edges of players and of the pitch.
        imgproc::erode(
            &self.mask,
            &mut self.seed_mask,
            &self.erode_kernel,
            Point::new(-1, -1),
            1,
            BORDER_CONSTANT,
            imgproc::morphology_default_border_value()?,
        )?;
        for p in &self.points {
            imgproc::circle(
                &mut self.seed_mask,
                Point::new(p.x as i32, p.y as i32),
                8,
                Scalar::all(0.0),
                -1,
                imgproc::LINE_8,
                0,
            )?;
        }
        imgproc::good_features_to_track(
            &self.gray,
            &mut self.new_points,
            wanted,
            0.01,
            8.0,
            &self.seed_mask,
            3,
            false,
            0.04,
        )?;
        for p in &self.new_points {
            self.points.push(p);
        }
        Ok(())
    }
}

/// Mean of the displacements within three median absolute deviations of the median (at least
/// half a pixel): the camera's motion, without points that slid along a line or onto a player.
/// `scratch` is reused between frames, so that this allocates nothing once it has grown.
fn robust_mean(dx: &[f32], dy: &[f32], scratch: &mut Vec<f32>) -> Option<(f32, f32, u32)> {
    if dx.is_empty() {
        return None;
    }
    let mut median_of = |values: &mut dyn Iterator<Item = f32>| {
        scratch.clear();
        scratch.extend(values);
        let mid = scratch.len() / 2;
        *scratch.select_nth_unstable_by(mid, f32::total_cmp).1
    };
    let mx = median_of(&mut dx.iter().copied());
    let my = median_of(&mut dy.iter().copied());
    let deviation = |x: f32, y: f32| ((x - mx).powi(2) + (y - my).powi(2)).sqrt();
    let limit = (3.0 * median_of(&mut dx.iter().zip(dy).map(|(&x, &y)| deviation(x, y)))).max(0.5);
    let (mut sx, mut sy, mut n) = (0.0f64, 0.0f64, 0u32);
    for (&x, &y) in dx.iter().zip(dy) {
        if deviation(x, y) <= limit {
            sx += x as f64;
            sy += y as f64;
            n += 1;
        }
    }
    (n > 0).then(|| ((sx / n as f64) as f32, (sy / n as f64) as f32, n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::CV_8UC3;
    use pitchcam_sim::{PtzCamera, PtzState, Renderer};

    fn render(camera: &PtzCamera, renderer: &mut Renderer) -> Mat {
        let mut img = Mat::new_rows_cols_with_default(
            camera.height as i32,
            camera.width as i32,
            CV_8UC3,
            Scalar::all(0.0),
        )
        .unwrap();
        renderer.render(camera, None, &mut img).unwrap();
        img
    }

    #[test]
    fn robust_mean_ignores_outliers() {
        let dx = [1.0, 1.1, 0.9, 1.0, 25.0];
        let dy = [0.0, 0.1, -0.1, 0.0, -30.0];
        let (x, y, n) = robust_mean(&dx, &dy, &mut Vec::new()).unwrap();
        assert_eq!(n, 4);
        assert!((x - 1.0).abs() < 0.01 && y.abs() < 0.01);
    }

    /// Against the simulator's ground truth: a known pan step moves the image centre by a known
    /// number of pixels, and the flow estimate must find it.
    #[test]
    fn flow_of_a_known_pan_matches_the_camera_model() {
        let mut renderer = Renderer::new(&pitchcam_sim::SceneLook::default(), 3).unwrap();
        let mut camera = PtzCamera::main_broadcast(1280, 720);
        camera.ptz = PtzState {
            pan_deg: -10.0,
            tilt_deg: -12.0,
            fov_deg: 30.0,
        };
        let mut vision = Vision::new(&VisionConfig::default());
        let step_deg = 0.3;
        let mut measured = Vec::new();
        for _ in 0..12 {
            let img = render(&camera, &mut renderer);
            let a = vision.process(&img).unwrap();
            if a.flow_valid {
                measured.push(a);
            }
            camera.ptz.pan_deg += step_deg;
        }
        assert!(
            measured.len() >= 10,
            "flow valid on {} frames",
            measured.len()
        );
        let expected_dx = -(camera.focal_px() * step_deg.to_radians().tan()) as f32;
        for a in &measured {
            assert!(a.pitch_fraction > 0.6, "{a:?}");
            assert!(
                (a.flow_dx_px - expected_dx).abs() < 0.15 * expected_dx.abs(),
                "expected {expected_dx}, got {a:?}"
            );
            assert!(a.flow_dy_px.abs() < 2.0, "{a:?}");
        }
    }

    #[test]
    fn a_still_camera_has_no_flow_and_a_grey_frame_has_no_pitch() {
        let mut renderer = Renderer::new(&pitchcam_sim::SceneLook::default(), 3).unwrap();
        let camera = PtzCamera::main_broadcast(640, 360);
        let img = render(&camera, &mut renderer);
        let mut vision = Vision::new(&VisionConfig::default());
        vision.process(&img).unwrap();
        let a = vision.process(&img).unwrap();
        assert!(
            a.flow_valid && a.flow_dx_px.abs() < 0.05 && a.flow_dy_px.abs() < 0.05,
            "{a:?}"
        );
        let grey = Mat::new_rows_cols_with_default(360, 640, CV_8UC3, Scalar::all(128.0)).unwrap();
        let g = vision.process(&grey).unwrap();
        assert!(g.pitch_fraction < 0.01 && !g.flow_valid, "{g:?}");
    }
}
