//! Renders what a camera sees, straight into the destination image (in the pipeline, a
//! frame's shared-memory sample): sky, stands with a crowd, the pitch warped by the camera's
//! ground-plane homography, advertising boards, goals, then the players, officials and ball
//! as upright figures in depth order. It returns where each person and the ball landed.

use nalgebra::{Matrix3, Point3, Vector3};
use opencv::core::{
    self, BORDER_TRANSPARENT, CV_8UC3, Mat, MatTrait, MatTraitConst, MatTraitManual, Point, Rect,
    Scalar, Size, Vector,
};
use opencv::imgproc;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::camera::PtzCamera;
use crate::football::{MatchState, Person, Side};
use crate::pitch::{GOAL_HALF_WIDTH_M, LENGTH_M, PitchError, PitchLook, PitchTexture, WIDTH_M};

/// Errors from rendering.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("OpenCV failed while rendering: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error(transparent)]
    Pitch(#[from] PitchError),
    #[error("destination is {got_width}x{got_height}, camera renders {width}x{height}")]
    SizeMismatch {
        width: u32,
        height: u32,
        got_width: i32,
        got_height: i32,
    },
    #[error("camera homography is singular (pan {pan_deg}, tilt {tilt_deg}, fov {fov_deg})")]
    Singular {
        pan_deg: f64,
        tilt_deg: f64,
        fov_deg: f64,
    },
}

/// Colour of the ground beyond the pitch texture, BGR.
const SURROUND: Scalar = Scalar::new(45.0, 95.0, 55.0, 0.0);
/// Height of a rendered person, metres.
pub const PERSON_HEIGHT_M: f64 = 1.8;
pub const BALL_RADIUS_M: f64 = 0.11;
/// Boards stand this far outside the lines, and are this high.
const BOARD_OFFSET_M: f64 = 4.0;
const BOARD_HEIGHT_M: f64 = 0.9;
/// Stands start this far outside the lines and rise at this slope, this far.
const STAND_OFFSET_M: f64 = 7.0;
const STAND_SLOPE_DEG: f64 = 30.0;
const STAND_DEPTH_M: f64 = 32.0;
/// Crowd texture resolution, texels per metre.
const CROWD_PX_PER_M: f64 = 10.0;

/// Kit colours, BGR.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kit {
    pub shirt: Scalar,
    pub shorts: Scalar,
    pub socks: Scalar,
}

/// How everything but the pitch looks.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneLook {
    pub pitch: PitchLook,
    pub home: Kit,
    pub away: Kit,
    pub home_keeper: Kit,
    pub away_keeper: Kit,
    pub officials: Kit,
    pub skin: Scalar,
    pub sky: Scalar,
    /// Standard deviation of per-pixel sensor noise, grey levels (0: none).
    pub noise_sigma: f64,
    /// Exposure time for motion blur along the camera's movement, seconds (0: none).
    pub exposure_secs: f64,
}

impl Default for SceneLook {
    fn default() -> Self {
        let kit = |shirt: [f64; 3], shorts: [f64; 3], socks: [f64; 3]| Kit {
            shirt: Scalar::new(shirt[0], shirt[1], shirt[2], 0.0),
            shorts: Scalar::new(shorts[0], shorts[1], shorts[2], 0.0),
            socks: Scalar::new(socks[0], socks[1], socks[2], 0.0),
        };
        Self {
            pitch: PitchLook::default(),
            home: kit(
                [30.0, 30.0, 200.0],
                [240.0, 240.0, 240.0],
                [30.0, 30.0, 200.0],
            ),
            away: kit([190.0, 90.0, 20.0], [40.0, 30.0, 20.0], [190.0, 90.0, 20.0]),
            home_keeper: kit(
                [20.0, 160.0, 240.0],
                [20.0, 20.0, 20.0],
                [20.0, 160.0, 240.0],
            ),
            away_keeper: kit(
                [160.0, 40.0, 150.0],
                [20.0, 20.0, 20.0],
                [160.0, 40.0, 150.0],
            ),
            officials: kit([20.0, 20.0, 20.0], [20.0, 20.0, 20.0], [20.0, 20.0, 20.0]),
            skin: Scalar::new(140.0, 175.0, 220.0, 0.0),
            sky: Scalar::new(215.0, 185.0, 150.0, 0.0),
            noise_sigma: 0.0,
            exposure_secs: 0.0,
        }
    }
}

impl SceneLook {
    pub fn kit(&self, person: &Person) -> Kit {
        match (person.side, person.goalkeeper) {
            (Side::Home, false) => self.home,
            (Side::Home, true) => self.home_keeper,
            (Side::Away, false) => self.away,
            (Side::Away, true) => self.away_keeper,
            (Side::Official, _) => self.officials,
        }
    }
}

/// Where an object landed in the image: its box `[x0, y0, x1, y1]` in pixels (clipped to the
/// image), or `None` when it is out of view or behind the camera.
pub type ImageBox = Option<[f64; 4]>;

/// What a render produced besides pixels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RenderedScene {
    /// One box per person, in `MatchState::people` order.
    pub people: Vec<ImageBox>,
    pub ball: ImageBox,
}

/// A plane of the stadium, textured: world = origin + u * axis_u + v * axis_v, (u, v) in
/// texture pixels.
#[derive(Debug)]
struct TexturedPlane {
    origin: Point3<f64>,
    axis_u: Vector3<f64>,
    axis_v: Vector3<f64>,
    cols: i32,
    rows: i32,
}

/// Draws frames of the stadium.
#[derive(Debug)]
pub struct Renderer {
    look: SceneLook,
    texture: PitchTexture,
    crowd: Mat,
    stands: Vec<TexturedPlane>,
    noise: Mat,
    /// Reused for noise and blur, which OpenCV cannot apply in place.
    scratch: Mat,
}

fn crowd_texture(cols: i32, rows: i32, seed: u64) -> Result<Mat, RenderError> {
    let mut crowd =
        Mat::new_rows_cols_with_default(rows, cols, CV_8UC3, Scalar::new(60.0, 55.0, 55.0, 0.0))?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xc0ffee);
    let data = crowd.data_bytes_mut()?;
    // Seat rows every 0.8 m; each spectator a few texels of shirt colour with a face above.
    let row_px = (0.8 * CROWD_PX_PER_M) as usize;
    for row in 0..rows as usize / row_px {
        for seat in 0..cols as usize / 5 {
            if rng.gen_bool(0.15) {
                continue;
            }
            // Shirt colours, half washed towards grey as a crowd is in the distance.
            let mut shirt = || (rng.gen_range(0..=255u16) / 2 + 50) as u8;
            let shirt: [u8; 3] = [shirt(), shirt(), shirt()];
            let x0 = seat * 5 + rng.gen_range(0..2);
            let y0 = row * row_px + 2;
            for y in y0..(y0 + 5).min(rows as usize) {
                for x in x0..(x0 + 3).min(cols as usize) {
                    let i = (y * cols as usize + x) * 3;
                    let colour = if y < y0 + 2 { [120, 150, 200] } else { shirt };
                    data[i..i + 3].copy_from_slice(&colour);
                }
            }
        }
    }
    Ok(crowd)
}

impl Renderer {
    pub fn new(look: &SceneLook, seed: u64) -> Result<Self, RenderError> {
        // 20 px/m keeps a 12 cm line at least two texels wide.
        let texture = PitchTexture::new(&look.pitch, 20.0, 6.0, seed)?;
        let (hl, hw) = (
            LENGTH_M / 2.0 + STAND_OFFSET_M,
            WIDTH_M / 2.0 + STAND_OFFSET_M,
        );
        let slope = STAND_SLOPE_DEG.to_radians();
        let texel = 1.0 / CROWD_PX_PER_M;
        let rise =
            |outward: Vector3<f64>| (outward * slope.cos() + Vector3::z() * slope.sin()) * texel;
        // The far stand and the two ends; the main camera stands in the near one.
        let stands = vec![
            TexturedPlane {
                origin: Point3::new(-hl, hw, 0.0),
                axis_u: Vector3::x() * texel,
                axis_v: rise(Vector3::y()),
                cols: (2.0 * hl * CROWD_PX_PER_M) as i32,
                rows: (STAND_DEPTH_M * CROWD_PX_PER_M) as i32,
            },
            TexturedPlane {
                origin: Point3::new(-hl, -hw, 0.0),
                axis_u: Vector3::y() * texel,
                axis_v: rise(-Vector3::x()),
                cols: (2.0 * hw * CROWD_PX_PER_M) as i32,
                rows: (STAND_DEPTH_M * CROWD_PX_PER_M) as i32,
            },
            TexturedPlane {
                origin: Point3::new(hl, -hw, 0.0),
                axis_u: Vector3::y() * texel,
                axis_v: rise(Vector3::x()),
                cols: (2.0 * hw * CROWD_PX_PER_M) as i32,
                rows: (STAND_DEPTH_M * CROWD_PX_PER_M) as i32,
            },
        ];
        let max_cols = stands.iter().map(|s| s.cols).max().unwrap_or(1);
        let max_rows = stands.iter().map(|s| s.rows).max().unwrap_or(1);
        Ok(Self {
            look: look.clone(),
            texture,
            crowd: crowd_texture(max_cols, max_rows, seed)?,
            stands,
            noise: Mat::default(),
            scratch: Mat::default(),
        })
    }

    pub fn texture(&self) -> &PitchTexture {
        &self.texture
    }

    pub fn look(&self) -> &SceneLook {
        &self.look
    }

    /// Renders the view of `camera` into `dst` (`CV_8UC3` of the camera's size), with the
    /// match in `scene` when given.
    pub fn render(
        &mut self,
        camera: &PtzCamera,
        scene: Option<&MatchState>,
        dst: &mut Mat,
    ) -> Result<RenderedScene, RenderError> {
        let (w, h) = (camera.width as i32, camera.height as i32);
        if dst.cols() != w || dst.rows() != h {
            return Err(RenderError::SizeMismatch {
                width: camera.width,
                height: camera.height,
                got_width: dst.cols(),
                got_height: dst.rows(),
            });
        }
        // Sky above the horizon; below it, ground beyond the pitch texture is the surround.
        // (Warping the pitch with the surround as a constant border instead was slower: a
        // transparent border skips writing outside the texture.)
        let horizon = (camera.horizon_row().floor() as i32 + 1).clamp(0, h);
        if horizon > 0 {
            dst.roi_mut(Rect::new(0, 0, w, horizon))?
                .set_to_def(&self.look.sky)?;
        }
        if horizon < h {
            dst.roi_mut(Rect::new(0, horizon, w, h - horizon))?
                .set_to_def(&SURROUND)?;
        }
        // The crowd is magnified in close-ups: smooth it there; nearest is enough (and cheaper)
        // in wide shots.
        let crowd_interpolation = if camera.ptz.fov_deg < 15.0 {
            imgproc::INTER_LINEAR
        } else {
            imgproc::INTER_NEAREST
        };
        for stand in &self.stands {
            warp_plane(camera, stand, &self.crowd, dst, crowd_interpolation)?;
        }
        self.render_pitch(camera, dst)?;
        draw_boards(camera, dst)?;
        draw_goals(camera, dst)?;
        let rendered = match scene {
            Some(scene) => draw_people(camera, scene, &self.look, dst)?,
            None => RenderedScene::default(),
        };
        if self.look.noise_sigma > 0.0 {
            if self.noise.size()? != dst.size()? {
                self.noise =
                    Mat::new_rows_cols_with_default(h, w, core::CV_16SC3, Scalar::all(0.0))?;
            }
            core::randn(
                &mut self.noise,
                &Scalar::all(0.0),
                &Scalar::all(self.look.noise_sigma),
            )?;
            core::add(
                &*dst,
                &self.noise,
                &mut self.scratch,
                &core::no_array(),
                CV_8UC3,
            )?;
            self.scratch.copy_to(dst)?;
        }
        Ok(rendered)
    }

    /// Smears `dst` along the image motion a camera turning at `pan_dps` and `tilt_dps` makes
    /// during the exposure time (nothing when it is 0 or the smear is under two pixels).
    pub fn blur_motion(
        &mut self,
        camera: &PtzCamera,
        pan_dps: f64,
        tilt_dps: f64,
        dst: &mut Mat,
    ) -> Result<(), RenderError> {
        let smear = |dps: f64| {
            (camera.focal_px() * (dps * self.look.exposure_secs).to_radians().tan())
                .abs()
                .round() as i32
        };
        for ksize in [Size::new(smear(pan_dps), 1), Size::new(1, smear(tilt_dps))] {
            if ksize.width.max(ksize.height) >= 2 {
                imgproc::blur(
                    &*dst,
                    &mut self.scratch,
                    ksize,
                    Point::new(-1, -1),
                    core::BORDER_REFLECT,
                )?;
                self.scratch.copy_to(dst)?;
            }
        }
        Ok(())
    }

    fn render_pitch(&self, camera: &PtzCamera, dst: &mut Mat) -> Result<(), RenderError> {
        let (w, h) = (camera.width as i32, camera.height as i32);
        // Rays at or above the horizon never meet the ground; the homography would fold them
        // back onto the pitch, so only rows below the horizon are warped.
        let first_row = (camera.horizon_row().floor() as i32 + 1).clamp(0, h);
        if first_row >= h {
            return Ok(());
        }
        // Rows far away cover more ground per pixel: they sample a coarser (pre-filtered)
        // level of the texture. Rows are grouped into bands of one level each.
        let texel_m = 1.0 / self.texture.px_per_m;
        let cx = camera.width as f64 / 2.0;
        let level_at = |row: i32| {
            let ground =
                |x: f64, y: f64| camera.back_project_to_ground(&nalgebra::Point2::new(x, y));
            let y = row as f64 + 0.5;
            let footprint = match (ground(cx, y), ground(cx, y + 1.0), ground(cx + 1.0, y)) {
                (Some(a), Some(b), Some(c)) => (a - b).norm().max((a - c).norm()),
                _ => f64::MAX,
            };
            ((footprint / texel_m).log2().floor().max(0.0) as usize).min(self.texture.levels() - 1)
        };
        let image_from_pitch = camera.image_from_pitch();
        let mut band_start = first_row;
        while band_start < h {
            let level = level_at(band_start);
            let mut band_end = band_start + 1;
            while band_end < h && level_at(band_end) == level {
                band_end += 1;
            }
            let image_from_texture = image_from_pitch * self.texture.pitch_from_level(level);
            let Some(texture_from_image) = image_from_texture.try_inverse() else {
                let p = camera.ptz;
                return Err(RenderError::Singular {
                    pan_deg: p.pan_deg,
                    tilt_deg: p.tilt_deg,
                    fov_deg: p.fov_deg,
                });
            };
            let roi = Rect::new(0, band_start, w, band_end - band_start);
            warp_into(
                self.texture.level(level),
                &texture_from_image,
                roi,
                dst,
                imgproc::INTER_LINEAR,
                None,
            )?;
            band_start = band_end;
        }
        Ok(())
    }
}

/// Warps `src` into the `roi` of `dst` by the inverse map `src_from_image` (full-image pixels).
fn warp_into(
    src: &impl core::ToInputArray,
    src_from_image: &Matrix3<f64>,
    roi: Rect,
    dst: &mut Mat,
    interpolation: i32,
    border: Option<Scalar>,
) -> Result<(), RenderError> {
    let offset = Matrix3::new(
        1.0,
        0.0,
        roi.x as f64,
        0.0,
        1.0,
        roi.y as f64,
        0.0,
        0.0,
        1.0,
    );
    let m = src_from_image * offset;
    let rows = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ];
    let m = Mat::from_slice_2d(&rows)?;
    let mut target = dst.roi_mut(roi)?;
    imgproc::warp_perspective(
        src,
        &mut target,
        &m,
        Size::new(roi.width, roi.height),
        interpolation | imgproc::WARP_INVERSE_MAP,
        border.map_or(BORDER_TRANSPARENT, |_| core::BORDER_CONSTANT),
        border.unwrap_or_default(),
    )?;
    Ok(())
}

/// Depth of a world point along the camera's optical axis.
fn depth(camera: &PtzCamera, p: &Point3<f64>) -> f64 {
    (camera.camera_from_world() * (p - camera.position_m)).z
}

/// Bounding rectangle of projected points, clipped to the image; `None` if any point is behind
/// the camera or the rectangle is empty.
fn projected_rect(camera: &PtzCamera, corners: &[Point3<f64>]) -> Option<Rect> {
    let mut lo = [f64::MAX; 2];
    let mut hi = [f64::MIN; 2];
    for c in corners {
        if depth(camera, c) < 0.5 {
            return None;
        }
        let p = camera.project(c)?;
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
    }
    let x0 = lo[0].floor().max(0.0) as i32;
    let y0 = lo[1].floor().max(0.0) as i32;
    let x1 = (hi[0].ceil() as i32).min(camera.width as i32);
    let y1 = (hi[1].ceil() as i32).min(camera.height as i32);
    (x1 > x0 && y1 > y0).then(|| Rect::new(x0, y0, x1 - x0, y1 - y0))
}

fn warp_plane(
    camera: &PtzCamera,
    plane: &TexturedPlane,
    texture: &Mat,
    dst: &mut Mat,
    interpolation: i32,
) -> Result<(), RenderError> {
    let (c, r) = (plane.cols as f64, plane.rows as f64);
    let corners: Vec<Point3<f64>> = [(0.0, 0.0), (c, 0.0), (c, r), (0.0, r)]
        .iter()
        .map(|&(u, v)| plane.origin + plane.axis_u * u + plane.axis_v * v)
        .collect();
    let Some(roi) = projected_rect(camera, &corners) else {
        return Ok(());
    };
    let rot = camera.camera_from_world();
    let columns = [
        rot * plane.axis_u,
        rot * plane.axis_v,
        rot * (plane.origin - camera.position_m),
    ];
    let image_from_plane = camera.image_from_camera() * Matrix3::from_columns(&columns);
    let Some(plane_from_image) = image_from_plane.try_inverse() else {
        return Ok(());
    };
    let texture = Mat::roi(texture, Rect::new(0, 0, plane.cols, plane.rows))?;
    warp_into(&texture, &plane_from_image, roi, dst, interpolation, None)
}

/// Projects points to integer pixels (1/16 px fixed point), or `None` if any is behind.
fn fixed_points(camera: &PtzCamera, points: &[Point3<f64>]) -> Option<Vector<Point>> {
    let mut out = Vector::with_capacity(points.len());
    for p in points {
        if depth(camera, p) < 0.5 {
            return None;
        }
        let q = camera.project(p)?;
        if q.x.abs() > 1e6 || q.y.abs() > 1e6 {
            return None;
        }
        out.push(Point::new(
            (q.x * 16.0).round() as i32,
            (q.y * 16.0).round() as i32,
        ));
    }
    Some(out)
}

fn draw_boards(camera: &PtzCamera, dst: &mut Mat) -> Result<(), RenderError> {
    let (hl, hw) = (
        LENGTH_M / 2.0 + BOARD_OFFSET_M,
        WIDTH_M / 2.0 + BOARD_OFFSET_M,
    );
    let colours = [
        Scalar::new(30.0, 30.0, 220.0, 0.0),
        Scalar::new(240.0, 240.0, 240.0, 0.0),
        Scalar::new(200.0, 120.0, 20.0, 0.0),
        Scalar::new(20.0, 200.0, 240.0, 0.0),
    ];
    // Far side and both ends, in 8 m panels.
    let runs = [
        ([-hl, hw], [hl, hw]),
        ([-hl, -hw + 10.0], [-hl, hw]),
        ([hl, -hw + 10.0], [hl, hw]),
    ];
    let mut panel = 0;
    for (a, b) in runs {
        let length = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (length / 8.0).ceil() as usize;
        for i in 0..n {
            let f0 = i as f64 / n as f64;
            let f1 = (i + 1) as f64 / n as f64;
            let p =
                |f: f64, z: f64| Point3::new(a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, z);
            let quad = [
                p(f0, 0.0),
                p(f1, 0.0),
                p(f1, BOARD_HEIGHT_M),
                p(f0, BOARD_HEIGHT_M),
            ];
            if let Some(points) = fixed_points(camera, &quad) {
                imgproc::fill_convex_poly(
                    dst,
                    &points,
                    colours[panel % colours.len()],
                    imgproc::LINE_AA,
                    4,
                )?;
            }
            panel += 1;
        }
    }
    Ok(())
}

fn draw_goals(camera: &PtzCamera, dst: &mut Mat) -> Result<(), RenderError> {
    let white = Scalar::new(245.0, 245.0, 245.0, 0.0);
    for x in [-LENGTH_M / 2.0, LENGTH_M / 2.0] {
        let posts = [
            (
                Point3::new(x, -GOAL_HALF_WIDTH_M, 0.0),
                Point3::new(x, -GOAL_HALF_WIDTH_M, 2.44),
            ),
            (
                Point3::new(x, GOAL_HALF_WIDTH_M, 0.0),
                Point3::new(x, GOAL_HALF_WIDTH_M, 2.44),
            ),
            (
                Point3::new(x, -GOAL_HALF_WIDTH_M, 2.44),
                Point3::new(x, GOAL_HALF_WIDTH_M, 2.44),
            ),
        ];
        for (a, b) in posts {
            let Some(points) = fixed_points(camera, &[a, b]) else {
                continue;
            };
            let thickness = (camera.focal_px() * 0.12 / depth(camera, &a))
                .round()
                .max(1.0) as i32;
            imgproc::line(
                dst,
                points.get(0)?,
                points.get(1)?,
                white,
                thickness,
                imgproc::LINE_AA,
                4,
            )?;
        }
    }
    Ok(())
}

/// Draws people far to near, then the ball; returns their image boxes.
fn draw_people(
    camera: &PtzCamera,
    scene: &MatchState,
    look: &SceneLook,
    dst: &mut Mat,
) -> Result<RenderedScene, RenderError> {
    let (w, h) = (camera.width as f64, camera.height as f64);
    let clip = |b: [f64; 4]| -> ImageBox {
        let c = [b[0].max(0.0), b[1].max(0.0), b[2].min(w), b[3].min(h)];
        (c[2] > c[0] && c[3] > c[1]).then_some(c)
    };
    let mut order: Vec<(f64, usize)> = scene
        .people
        .iter()
        .enumerate()
        .map(|(i, p)| {
            (
                depth(camera, &Point3::new(p.position_m[0], p.position_m[1], 0.0)),
                i,
            )
        })
        .collect();
    order.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut rendered = RenderedScene {
        people: vec![None; scene.people.len()],
        ball: None,
    };
    for (d, i) in order {
        if d < 1.0 {
            continue;
        }
        let person = &scene.people[i];
        let [x, y] = person.position_m;
        let (Some(foot), Some(top)) = (
            camera.project(&Point3::new(x, y, 0.0)),
            camera.project(&Point3::new(x, y, PERSON_HEIGHT_M)),
        ) else {
            continue;
        };
        let height_px = foot.y - top.y;
        let half_width = 0.21 * height_px;
        let bbox = clip([foot.x - half_width, top.y, foot.x + half_width, foot.y]);
        if bbox.is_none() {
            continue;
        }
        rendered.people[i] = bbox;
        draw_figure(dst, foot.x, foot.y, height_px, look.kit(person), look.skin)?;
    }
    let [bx, by, bz] = scene.ball_m;
    let centre = Point3::new(bx, by, bz.max(BALL_RADIUS_M));
    let d = depth(camera, &centre);
    if d > 1.0
        && let (Some(c), Some(shadow)) = (
            camera.project(&centre),
            camera.project(&Point3::new(bx, by, 0.0)),
        )
    {
        let r = (camera.focal_px() * BALL_RADIUS_M / d).max(1.0);
        let fx = |v: f64| (v * 16.0).round() as i32;
        let shadow_axes = Size::new(fx(r * 1.2), fx(r * 0.4));
        imgproc::ellipse(
            dst,
            Point::new(fx(shadow.x), fx(shadow.y)),
            shadow_axes,
            0.0,
            0.0,
            360.0,
            Scalar::new(25.0, 70.0, 30.0, 0.0),
            -1,
            imgproc::LINE_AA,
            4,
        )?;
        imgproc::circle(
            dst,
            Point::new(fx(c.x), fx(c.y)),
            fx(r),
            Scalar::new(250.0, 250.0, 250.0, 0.0),
            -1,
            imgproc::LINE_AA,
            4,
        )?;
        rendered.ball = clip([c.x - r, c.y - r, c.x + r, c.y + r]);
    }
    Ok(rendered)
}

/// An upright figure standing at (fx, fy) in the image, `height` pixels tall: shadow, legs
/// and socks, shorts, shirt, arms and head.
fn draw_figure(
    dst: &mut Mat,
    fx: f64,
    fy: f64,
    height: f64,
    kit: Kit,
    skin: Scalar,
) -> Result<(), RenderError> {
    let s = |v: f64| (v * 16.0).round() as i32;
    let rect = |dst: &mut Mat, x0: f64, y0: f64, x1: f64, y1: f64, colour: Scalar| {
        imgproc::rectangle_points(
            dst,
            Point::new(s(x0), s(y0)),
            Point::new(s(x1), s(y1)),
            colour,
            -1,
            imgproc::LINE_AA,
            4,
        )
    };
    let at = |f: f64| fy - f * height;
    let shadow = Scalar::new(25.0, 70.0, 30.0, 0.0);
    imgproc::ellipse(
        dst,
        Point::new(s(fx + 0.12 * height), s(fy)),
        Size::new(s(0.22 * height), s(0.04 * height)),
        0.0,
        0.0,
        360.0,
        shadow,
        -1,
        imgproc::LINE_AA,
        4,
    )?;
    let leg = 0.07 * height;
    for side in [-1.0, 1.0] {
        let lx = fx + side * 0.06 * height;
        rect(
            dst,
            lx - leg / 2.0,
            at(0.22),
            lx + leg / 2.0,
            at(0.0),
            kit.socks,
        )?;
        rect(
            dst,
            lx - leg / 2.0,
            at(0.46),
            lx + leg / 2.0,
            at(0.22),
            skin,
        )?;
    }
    rect(
        dst,
        fx - 0.13 * height,
        at(0.58),
        fx + 0.13 * height,
        at(0.45),
        kit.shorts,
    )?;
    rect(
        dst,
        fx - 0.14 * height,
        at(0.84),
        fx + 0.14 * height,
        at(0.57),
        kit.shirt,
    )?;
    for side in [-1.0, 1.0] {
        let ax = fx + side * 0.175 * height;
        rect(
            dst,
            ax - 0.035 * height,
            at(0.82),
            ax + 0.035 * height,
            at(0.52),
            skin,
        )?;
    }
    imgproc::circle(
        dst,
        Point::new(s(fx), s(at(0.92))),
        s(0.075 * height),
        skin,
        -1,
        imgproc::LINE_AA,
        4,
    )?;
    Ok(())
}
