//! The hand-written inverse model: image motion to head velocity, from the pinhole camera.
//!
//! A pan of a small angle moves the scene at the image centre by `f tan(angle)` pixels the
//! other way (f the focal length in pixels); a tilt up moves it down. Inverting that gives the
//! velocity; it is exact at the image centre and close elsewhere for the fields of view used.

use pitchcam_runtime::config::ControlConfig;

/// Flow (pixels per frame) to pan and tilt velocity (degrees per second) for a demonstrator
/// of known field of view.
#[derive(Debug, Clone, PartialEq)]
pub struct HandInverseModel {
    demonstrator_fov_deg: f64,
    max_pan_dps: f64,
    max_tilt_dps: f64,
}

impl HandInverseModel {
    pub fn new(config: &ControlConfig) -> Self {
        Self {
            demonstrator_fov_deg: config.demonstrator_fov_deg,
            max_pan_dps: config.max_pan_dps,
            max_tilt_dps: config.max_tilt_dps,
        }
    }

    fn focal_px(&self, image_width: u32) -> f64 {
        image_width as f64 / 2.0 / (self.demonstrator_fov_deg.to_radians() / 2.0).tan()
    }

    /// The forward model: what flow a velocity produces at the image centre.
    pub fn flow_for_velocity(
        &self,
        pan_dps: f64,
        tilt_dps: f64,
        image_width: u32,
        interval_secs: f64,
    ) -> (f64, f64) {
        let f = self.focal_px(image_width);
        let dx = -f * (pan_dps * interval_secs).to_radians().tan();
        let dy = f * (tilt_dps * interval_secs).to_radians().tan();
        (dx, dy)
    }

    /// The inverse model: the velocity that produces a flow, clamped to the speed limits.
    pub fn velocity_for_flow(
        &self,
        dx_px: f64,
        dy_px: f64,
        image_width: u32,
        interval_secs: f64,
    ) -> (f64, f64) {
        let f = self.focal_px(image_width);
        let pan_dps = (-dx_px / f).atan().to_degrees() / interval_secs;
        let tilt_dps = (dy_px / f).atan().to_degrees() / interval_secs;
        (
            pan_dps.clamp(-self.max_pan_dps, self.max_pan_dps),
            tilt_dps.clamp(-self.max_tilt_dps, self.max_tilt_dps),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> HandInverseModel {
        HandInverseModel::new(&ControlConfig {
            demonstrator_fov_deg: 30.0,
            max_pan_dps: 90.0,
            max_tilt_dps: 45.0,
            ..ControlConfig::default()
        })
    }

    #[test]
    fn inverse_undoes_forward() {
        let m = model();
        for (pan, tilt) in [(10.0, 0.0), (-25.0, 3.0), (0.0, -8.0), (60.0, 20.0)] {
            let (dx, dy) = m.flow_for_velocity(pan, tilt, 1280, 0.02);
            let (p, t) = m.velocity_for_flow(dx, dy, 1280, 0.02);
            assert!(
                (p - pan).abs() < 1e-9 && (t - tilt).abs() < 1e-9,
                "{pan},{tilt} -> {dx},{dy} -> {p},{t}"
            );
        }
    }

    #[test]
    fn scene_moving_left_means_the_camera_pans_right() {
        // At 30 degrees over 1280 px, f = 2388.6 px: 1 degree is 41.7 px.
        let (pan, tilt) = model().velocity_for_flow(-41.69, 0.0, 1280, 0.02);
        assert!((pan - 50.0).abs() < 0.1, "{pan}");
        assert_eq!(tilt, 0.0);
        let (_, tilt) = model().velocity_for_flow(0.0, 20.0, 1280, 0.02);
        assert!(tilt > 0.0, "scene moving down means tilting up");
    }

    #[test]
    fn velocities_are_clamped_to_the_limits() {
        let (pan, tilt) = model().velocity_for_flow(-5000.0, 5000.0, 1280, 0.02);
        assert_eq!((pan, tilt), (90.0, 45.0));
    }

    #[test]
    fn the_flow_scales_with_image_width() {
        let m = model();
        let (a, _) = m.velocity_for_flow(-10.0, 0.0, 640, 0.02);
        let (b, _) = m.velocity_for_flow(-20.0, 0.0, 1280, 0.02);
        assert!((a - b).abs() < 1e-9);
    }
}
