//! How the scene looks: the grass, the kits, skin, sky and the lighting.

use opencv::core::Scalar;

use crate::football::{Person, Side};
use crate::pitch::PitchLook;
use pitchcam_runtime::config::{ConfigError, LookConfig};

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
    /// Overall lighting, a multiplier of every pixel (1: as the colours say).
    pub light: f64,
    /// Change of the lighting from the start of the clip to `drift_secs` into it, relative:
    /// -0.3 ends 30 % darker. The lighting holds after `drift_secs`.
    pub light_drift: f64,
    pub drift_secs: f64,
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
            light: 1.0,
            light_drift: 0.0,
            drift_secs: 0.0,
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

impl SceneLook {
    /// The lighting multiplier `t_secs` into the clip.
    pub fn light_at(&self, t_secs: f64) -> f64 {
        let progress = if self.drift_secs > 0.0 {
            (t_secs / self.drift_secs).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.light * (1.0 + self.light_drift * progress)
    }

    /// A shadow on the grass: the grass colour, darker.
    pub fn shadow(&self) -> Scalar {
        let [b, g, r] = self.pitch.grass_bgr.map(|c| c as f64 * 0.5);
        Scalar::new(b, g, r, 0.0)
    }

    /// The ground beyond the pitch (a running track's dull grey-green): the grass colour
    /// washed towards grey, so that it is not grass.
    pub fn surround(&self) -> Scalar {
        let [b, g, r] = self.pitch.grass_bgr.map(f64::from);
        let grey = 0.4 * (b + g + r) / 3.0 + 40.0;
        Scalar::new(0.3 * b + grey, 0.3 * g + grey, 0.3 * r + grey, 0.0)
    }
}

impl SceneLook {
    /// The scene look of an operator's description, the drift spread over `clip_secs`
    /// (0: no drift). The description is range-checked first.
    pub fn from_config(config: &LookConfig, clip_secs: f64) -> Result<Self, ConfigError> {
        config.validate()?;
        let mut look = SceneLook::default();
        look.pitch.grass_bgr = hsv_to_bgr(
            config.grass_hue_deg,
            config.grass_saturation,
            config.grass_value,
        );
        look.pitch.stripe_contrast = config.stripes;
        look.light = config.light;
        look.light_drift = config.light_drift;
        look.drift_secs = if clip_secs.is_finite() {
            clip_secs.max(0.0)
        } else {
            0.0
        };
        Ok(look)
    }
}

/// Hue (degrees), saturation and value (0..1) of a BGR colour.
pub fn bgr_to_hsv([b, g, r]: [u8; 3]) -> (f64, f64, f64) {
    let (b, g, r) = (b as f64 / 255.0, g as f64 / 255.0, r as f64 / 255.0);
    let max = b.max(g).max(r);
    let min = b.min(g).min(r);
    let delta = max - min;
    let hue = if delta <= 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / delta + 2.0)
    } else {
        60.0 * ((r - g) / delta + 4.0)
    };
    let saturation = if max <= 0.0 { 0.0 } else { delta / max };
    (hue, saturation, max)
}

/// The BGR colour of a hue (degrees), saturation and value (0..1).
pub fn hsv_to_bgr(hue_deg: f64, saturation: f64, value: f64) -> [u8; 3] {
    let c = value * saturation;
    let h = hue_deg.rem_euclid(360.0) / 60.0;
    let x = c * (1.0 - (h.rem_euclid(2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = value - c;
    [b, g, r].map(|v| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_grass_is_at_the_documented_hue_saturation_and_value() {
        let (h, s, v) = bgr_to_hsv([40, 130, 50]);
        assert!(
            (h - 113.33).abs() < 0.01 && (s - 0.6923).abs() < 0.0001 && (v - 0.5098).abs() < 0.0001
        );
        let d = LookConfig::default();
        assert_eq!(
            hsv_to_bgr(d.grass_hue_deg, d.grass_saturation, d.grass_value),
            [40, 130, 50]
        );
        assert_eq!(
            SceneLook::from_config(&d, 0.0).unwrap(),
            SceneLook::default()
        );
    }

    #[test]
    fn light_drifts_linearly_then_holds() {
        let config = LookConfig {
            light: 0.8,
            light_drift: -0.3,
            ..LookConfig::default()
        };
        let look = SceneLook::from_config(&config, 10.0).unwrap();
        assert!((look.light_at(0.0) - 0.8).abs() < 1e-12);
        assert!((look.light_at(5.0) - 0.8 * 0.85).abs() < 1e-12);
        assert!((look.light_at(20.0) - 0.8 * 0.7).abs() < 1e-12);
    }

    #[test]
    fn a_bad_look_is_refused_before_rendering() {
        let config = LookConfig {
            light: f64::NAN,
            ..LookConfig::default()
        };
        let err = SceneLook::from_config(&config, 1.0)
            .unwrap_err()
            .to_string();
        assert!(err.contains("light"), "{err}");
    }
}
