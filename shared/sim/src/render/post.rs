//! What happens to a rendered frame on its way out of the lens and sensor: the lighting (with
//! its drift over a clip), sensor noise, and motion blur along the camera's movement.

use opencv::core::{self, CV_8UC3, Mat, MatTraitConst, Point, Scalar, Size};
use opencv::imgproc;

use super::{RenderError, Renderer};
use crate::camera::PtzCamera;

impl Renderer {
    /// Scales every pixel by the lighting at `t_secs` into the clip (nothing at gain 1).
    pub fn apply_light(&mut self, t_secs: f64, dst: &mut Mat) -> Result<(), RenderError> {
        let gain = self.look.light_at(t_secs);
        if (gain - 1.0).abs() > 1e-9 {
            dst.convert_to(&mut self.scratch, CV_8UC3, gain, 0.0)?;
            self.scratch.copy_to(dst)?;
        }
        Ok(())
    }

    /// Adds Gaussian sensor noise (nothing when `noise_sigma` is 0).
    pub(super) fn add_noise(&mut self, dst: &mut Mat) -> Result<(), RenderError> {
        if self.look.noise_sigma <= 0.0 {
            return Ok(());
        }
        if self.noise.size()? != dst.size()? {
            self.noise = Mat::new_rows_cols_with_default(
                dst.rows(),
                dst.cols(),
                core::CV_16SC3,
                Scalar::all(0.0),
            )?;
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
        Ok(())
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
}
