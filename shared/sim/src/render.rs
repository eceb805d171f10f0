//! Renders what a camera sees, straight into the destination image (in the pipeline, a
//! frame's shared-memory sample): sky, stands with a crowd, the pitch warped by the camera's
//! ground-plane homography, advertising boards, goals, then the players, officials and ball
//! as upright figures in depth order. It returns where each person and the ball landed.

use nalgebra::Matrix3;
use opencv::core::{self, BORDER_TRANSPARENT, Mat, MatTrait, MatTraitConst, Rect, Scalar, Size};
use opencv::imgproc;

use crate::camera::PtzCamera;
use crate::football::MatchState;
use crate::pitch::{PitchError, PitchTexture};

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

mod figures;
mod look;
mod post;
mod stadium;

use figures::draw_people;
pub use figures::{BALL_RADIUS_M, PERSON_HEIGHT_M};
pub use look::{Kit, SceneLook, bgr_to_hsv, hsv_to_bgr};
use stadium::{TexturedPlane, crowd_texture, draw_boards, draw_goals, stands, warp_plane};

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

impl Renderer {
    pub fn new(look: &SceneLook, seed: u64) -> Result<Self, RenderError> {
        // 20 px/m keeps a 12 cm line at least two texels wide.
        let texture = PitchTexture::new(&look.pitch, 20.0, 6.0, seed)?;
        let stands = stands();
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
                .set_to_def(&self.look.surround())?;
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
        self.add_noise(dst)?;
        Ok(rendered)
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
