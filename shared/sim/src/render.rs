//! Renders what a camera sees: the pitch texture warped by the camera's ground-plane
//! homography, straight into the destination image (a frame's shared-memory sample).

use nalgebra::Matrix3;
use opencv::core::{BORDER_TRANSPARENT, Mat, MatTrait, MatTraitConst, Rect, Scalar, Size};
use opencv::imgproc;

use crate::camera::PtzCamera;
use crate::pitch::{PitchError, PitchLook, PitchTexture};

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

/// Draws frames of the stadium.
#[derive(Debug)]
pub struct Renderer {
    texture: PitchTexture,
    /// Colour of everything that is not pitch (stands, surround), BGR.
    stands: Scalar,
}

impl Renderer {
    pub fn new(look: &PitchLook, seed: u64) -> Result<Self, RenderError> {
        // 20 px/m keeps a 12 cm line at least two texels wide.
        let texture = PitchTexture::new(look, 20.0, 6.0, seed)?;
        Ok(Self {
            texture,
            stands: Scalar::new(70.0, 62.0, 58.0, 0.0),
        })
    }

    pub fn texture(&self) -> &PitchTexture {
        &self.texture
    }

    /// Renders the view of `camera` into `dst`, which must be `CV_8UC3` of the camera's size.
    pub fn render(&self, camera: &PtzCamera, dst: &mut Mat) -> Result<(), RenderError> {
        let (w, h) = (camera.width as i32, camera.height as i32);
        if dst.cols() != w || dst.rows() != h {
            return Err(RenderError::SizeMismatch {
                width: camera.width,
                height: camera.height,
                got_width: dst.cols(),
                got_height: dst.rows(),
            });
        }
        dst.set_to_def(&self.stands)?;
        // Rays at or above the horizon never meet the ground; the homography would fold them
        // back onto the pitch, so only rows below the horizon are warped.
        let first_row = (camera.horizon_row().floor() as i32 + 1).clamp(0, h);
        if first_row >= h {
            return Ok(());
        }
        let image_from_texture = camera.image_from_pitch() * self.texture.pitch_from_texture();
        let Some(texture_from_image) = image_from_texture.try_inverse() else {
            let p = camera.ptz;
            return Err(RenderError::Singular {
                pan_deg: p.pan_deg,
                tilt_deg: p.tilt_deg,
                fov_deg: p.fov_deg,
            });
        };
        let roi_offset = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, first_row as f64, 0.0, 0.0, 1.0);
        let m = texture_from_image * roi_offset;
        let rows: Vec<[f64; 3]> = (0..3).map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]).collect();
        let m = Mat::from_slice_2d(&rows)?;
        let mut roi = dst.roi_mut(Rect::new(0, first_row, w, h - first_row))?;
        imgproc::warp_perspective(
            &self.texture.image,
            &mut roi,
            &m,
            Size::new(w, h - first_row),
            imgproc::INTER_LINEAR | imgproc::WARP_INVERSE_MAP,
            BORDER_TRANSPARENT,
            Scalar::all(0.0),
        )?;
        Ok(())
    }
}
