//! Camera profiles: how a model's VISCA position units, speed codes and zoom positions map to
//! degrees. Position units and speed tables differ by model, so the driver and the endpoint
//! both convert through a profile. Two are built in (`pitchcam-sim` and
//! `ptzoptics-pt20x-ndi`); any other is a TOML file of the same fields.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::visca::{MAX_PAN_SPEED, MAX_TILT_SPEED, MAX_ZOOM_SPEED};

/// The built-in profiles, by name.
pub const BUILT_IN: [(&str, &str); 2] = [
    (
        "pitchcam-sim",
        include_str!("../profiles/pitchcam-sim.toml"),
    ),
    (
        "ptzoptics-pt20x-ndi",
        include_str!("../profiles/ptzoptics-pt20x-ndi.toml"),
    ),
];

/// Why a profile cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error(
        "camera profile {0:?} is neither a built-in profile ({names}) nor a readable file: {1}",
        names = BUILT_IN.map(|(n, _)| n).join(", ")
    )]
    Read(String, std::io::Error),
    #[error("camera profile {0}: {1}")]
    Parse(String, String),
    #[error("camera profile {profile}: {field}: {reason}")]
    Invalid {
        profile: String,
        field: &'static str,
        reason: String,
    },
}

/// A camera model's units and tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraProfile {
    pub name: String,
    /// Where the figures come from.
    pub source: String,
    /// Degrees per position unit; positive units are right (pan) and up (tilt).
    pub pan_deg_per_unit: f64,
    pub tilt_deg_per_unit: f64,
    /// The positions the camera reaches, in its units.
    pub pan_range_units: [i16; 2],
    pub tilt_range_units: [i16; 2],
    /// The speed of each VISCA speed code from 1 upwards, degrees per second.
    pub pan_speeds_dps: Vec<f64>,
    pub tilt_speeds_dps: Vec<f64>,
    /// Zoom position to horizontal field of view, `[position, degrees]`, from wide to tele.
    pub zoom_fov: Vec<[f64; 2]>,
    /// The speed of each variable zoom code, 0 to 7, in zoom position units per second.
    pub zoom_speeds_ups: Vec<f64>,
    /// The shortest time between two commands the camera takes.
    pub min_command_spacing_ms: f64,
    /// Whether the camera takes the tally command (`81 01 7E 01 0A 00 0p FF`); a camera
    /// not known to is never sent it.
    #[serde(default)]
    pub tally: bool,
}

impl CameraProfile {
    /// A built-in profile by name, or a profile file.
    pub fn load(name_or_path: &str) -> Result<Self, ProfileError> {
        let text = match BUILT_IN.iter().find(|(name, _)| *name == name_or_path) {
            Some((_, text)) => (*text).to_owned(),
            None => std::fs::read_to_string(Path::new(name_or_path))
                .map_err(|e| ProfileError::Read(name_or_path.to_owned(), e))?,
        };
        Self::parse(&text, name_or_path)
    }

    pub fn parse(text: &str, origin: &str) -> Result<Self, ProfileError> {
        let profile: Self = toml::from_str(text)
            .map_err(|e| ProfileError::Parse(origin.to_owned(), e.to_string()))?;
        profile.validate()?;
        Ok(profile)
    }

    pub fn validate(&self) -> Result<(), ProfileError> {
        let invalid = |field, reason: &str| ProfileError::Invalid {
            profile: self.name.clone(),
            field,
            reason: reason.to_owned(),
        };
        for (field, v) in [
            ("pan_deg_per_unit", self.pan_deg_per_unit),
            ("tilt_deg_per_unit", self.tilt_deg_per_unit),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 10.0) {
                return Err(invalid(
                    field,
                    &format!("{v} is not within (0, 10) degrees"),
                ));
            }
        }
        for (field, [lo, hi]) in [
            ("pan_range_units", self.pan_range_units),
            ("tilt_range_units", self.tilt_range_units),
        ] {
            if lo >= hi {
                return Err(invalid(field, "the low end must be below the high end"));
            }
        }
        let increasing = |v: &[f64]| {
            v.iter().all(|x| x.is_finite() && *x > 0.0) && v.windows(2).all(|w| w[0] < w[1])
        };
        for (field, table, max) in [
            ("pan_speeds_dps", &self.pan_speeds_dps, MAX_PAN_SPEED),
            ("tilt_speeds_dps", &self.tilt_speeds_dps, MAX_TILT_SPEED),
        ] {
            if table.is_empty() || table.len() > usize::from(max) || !increasing(table) {
                return Err(invalid(
                    field,
                    &format!(
                        "needs 1 to {max} finite, positive, increasing speeds (one per code from 1), got {table:?}"
                    ),
                ));
            }
        }
        if self.zoom_speeds_ups.len() != usize::from(MAX_ZOOM_SPEED) + 1
            || !increasing(&self.zoom_speeds_ups)
        {
            return Err(invalid(
                "zoom_speeds_ups",
                "needs 8 finite, positive, increasing speeds (codes 0 to 7)",
            ));
        }
        let z = &self.zoom_fov;
        let fine = z.len() >= 2
            && z.iter().all(|[p, f]| {
                p.is_finite()
                    && (0.0..=65535.0).contains(p)
                    && f.is_finite()
                    && *f > 0.0
                    && *f < 180.0
            })
            && z.windows(2).all(|w| w[0][0] < w[1][0] && w[0][1] > w[1][1]);
        if !fine {
            return Err(invalid(
                "zoom_fov",
                "needs 2 or more [position, degrees] points, positions 0..=65535 rising, fields of view in (0, 180) falling",
            ));
        }
        let s = self.min_command_spacing_ms;
        if !(s.is_finite() && (0.0..=1000.0).contains(&s)) {
            return Err(invalid("min_command_spacing_ms", "must be within 0..=1000"));
        }
        Ok(())
    }

    pub fn pan_deg(&self, units: i16) -> f64 {
        f64::from(units) * self.pan_deg_per_unit
    }

    pub fn tilt_deg(&self, units: i16) -> f64 {
        f64::from(units) * self.tilt_deg_per_unit
    }

    /// The nearest pan position, within the camera's range.
    pub fn pan_units(&self, deg: f64) -> i16 {
        to_units(deg / self.pan_deg_per_unit, self.pan_range_units)
    }

    pub fn tilt_units(&self, deg: f64) -> i16 {
        to_units(deg / self.tilt_deg_per_unit, self.tilt_range_units)
    }

    /// The zoom positions the camera reaches.
    pub fn zoom_range(&self) -> [u16; 2] {
        let first = self.zoom_fov[0][0];
        let last = self.zoom_fov[self.zoom_fov.len() - 1][0];
        [first as u16, last as u16]
    }

    /// The field of view at a zoom position (clamped to the table).
    pub fn fov_deg(&self, zoom: u16) -> f64 {
        let z = f64::from(zoom);
        let t = &self.zoom_fov;
        if z <= t[0][0] {
            return t[0][1];
        }
        for w in t.windows(2) {
            let ([z0, f0], [z1, f1]) = (w[0], w[1]);
            if z <= z1 {
                return f0 + (f1 - f0) * (z - z0) / (z1 - z0);
            }
        }
        t[t.len() - 1][1]
    }

    /// The zoom position of a field of view (clamped to the table).
    pub fn zoom_units(&self, fov_deg: f64) -> u16 {
        let t = &self.zoom_fov;
        if fov_deg.is_nan() || fov_deg >= t[0][1] {
            return t[0][0] as u16;
        }
        for w in t.windows(2) {
            let ([z0, f0], [z1, f1]) = (w[0], w[1]);
            if fov_deg >= f1 {
                return (z0 + (z1 - z0) * (fov_deg - f0) / (f1 - f0)).round() as u16;
            }
        }
        t[t.len() - 1][0] as u16
    }

    /// How fast the field of view changes per zoom unit at a zoom position (degrees per unit,
    /// negative: zooming in narrows it), from the table's segment there.
    pub fn fov_per_unit(&self, zoom: u16) -> f64 {
        let z = f64::from(zoom);
        let t = &self.zoom_fov;
        let w = t
            .windows(2)
            .find(|w| z < w[1][0])
            .unwrap_or(&t[t.len() - 2..]);
        (w[1][1] - w[0][1]) / (w[1][0] - w[0][0])
    }

    /// The speed code nearest to `dps` (its magnitude), and its speed; code 0 (stop) below
    /// half the slowest speed.
    pub fn pan_speed(&self, dps: f64) -> (u8, f64) {
        nearest_code(&self.pan_speeds_dps, dps.abs(), 1)
    }

    pub fn tilt_speed(&self, dps: f64) -> (u8, f64) {
        nearest_code(&self.tilt_speeds_dps, dps.abs(), 1)
    }

    /// The speed of a pan or tilt code (0 for 0; codes past the table run at its fastest).
    pub fn pan_dps(&self, code: u8) -> f64 {
        code_speed(&self.pan_speeds_dps, code)
    }

    pub fn tilt_dps(&self, code: u8) -> f64 {
        code_speed(&self.tilt_speeds_dps, code)
    }

    /// The variable zoom code nearest to `ups` zoom units per second, `None` (stop) below
    /// half the slowest.
    pub fn zoom_speed(&self, ups: f64) -> Option<(u8, f64)> {
        let (code, speed) = nearest_code(&self.zoom_speeds_ups, ups.abs(), 0);
        (speed > 0.0).then_some((code, speed))
    }

    pub fn zoom_ups(&self, code: u8) -> f64 {
        let i = usize::from(code).min(self.zoom_speeds_ups.len() - 1);
        self.zoom_speeds_ups[i]
    }
}

fn to_units(value: f64, [lo, hi]: [i16; 2]) -> i16 {
    if value.is_nan() {
        return 0i16.clamp(lo, hi);
    }
    value.round().clamp(f64::from(lo), f64::from(hi)) as i16
}

/// `(code, speed)` of the table entry nearest to `speed`, codes numbered from `first`; `(0,
/// 0.0)` below half the slowest.
fn nearest_code(table: &[f64], speed: f64, first: u8) -> (u8, f64) {
    if speed.is_nan() || speed < table[0] / 2.0 {
        return (0, 0.0);
    }
    let (i, s) = table
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1 - speed).abs().total_cmp(&(b.1 - speed).abs()))
        .map_or((0, table[0]), |(i, s)| (i, *s));
    (first + i as u8, s)
}

fn code_speed(table: &[f64], code: u8) -> f64 {
    match code {
        0 => 0.0,
        c => table[usize::from(c - 1).min(table.len() - 1)],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_profiles_load() {
        for (name, _) in BUILT_IN {
            let p = CameraProfile::load(name).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(p.name, name);
        }
    }

    #[test]
    fn positions_convert_both_ways_within_the_range() {
        let p = CameraProfile::load("ptzoptics-pt20x-ndi").expect("built in");
        // 14.4 units per degree: 90 degrees right is 1296 units.
        assert_eq!(p.pan_units(90.0), 1296);
        assert!((p.pan_deg(1296) - 90.0).abs() < 0.01);
        assert_eq!(p.pan_units(-170.0), -2448);
        // Past the end: the end.
        assert_eq!(p.pan_units(400.0), 2448);
        assert_eq!(p.tilt_units(-60.0), -432);
        assert_eq!(p.pan_units(f64::NAN), 0);
        // The zoom curve: the data sheet's ends, and each way through the table.
        assert_eq!(p.fov_deg(0), 60.7);
        assert_eq!(p.fov_deg(0x4000), 3.36);
        for z in [0u16, 1000, 5000, 9999, 16384] {
            let back = p.zoom_units(p.fov_deg(z));
            assert!(back.abs_diff(z) <= 1, "{z} -> {back}");
        }
        assert!(p.fov_per_unit(100) < 0.0);
    }

    #[test]
    fn speeds_map_to_the_nearest_code() {
        let p = CameraProfile::load("pitchcam-sim").expect("built in");
        // 2.5 deg/s a code.
        assert_eq!(p.pan_speed(10.0), (4, 10.0));
        assert_eq!(p.pan_speed(-11.0), (4, 10.0));
        assert_eq!(p.pan_speed(1.0), (0, 0.0));
        assert_eq!(p.pan_speed(1.3), (1, 2.5));
        assert_eq!(p.pan_speed(500.0), (24, 60.0));
        assert_eq!(p.tilt_speed(4.4), (3, 4.5));
        assert_eq!(p.zoom_speed(100.0), None);
        assert_eq!(p.zoom_speed(3000.0), Some((2, 3072.0)));
        assert_eq!(p.pan_dps(4), 10.0);
        assert_eq!(p.pan_dps(0), 0.0);
    }

    #[test]
    fn a_bad_profile_is_refused_with_the_field_named() {
        let good = include_str!("../profiles/pitchcam-sim.toml");
        for (from, to, field) in [
            (
                "pan_deg_per_unit = 0.0625",
                "pan_deg_per_unit = 0",
                "pan_deg_per_unit",
            ),
            (
                "tilt_deg_per_unit = 0.0625",
                "tilt_deg_per_unit = nan",
                "tilt_deg_per_unit",
            ),
            (
                "pan_range_units = [-2720, 2720]",
                "pan_range_units = [2720, -2720]",
                "pan_range_units",
            ),
            (
                "pan_speeds_dps = [2.5, 5,",
                "pan_speeds_dps = [5, 2.5,",
                "pan_speeds_dps",
            ),
            ("[16384, 3.0]", "[16384, 70.0]", "zoom_fov"),
            (
                "min_command_spacing_ms = 0",
                "min_command_spacing_ms = -1",
                "min_command_spacing_ms",
            ),
            (
                "min_command_spacing_ms = 0",
                "min_command_spacing_ms = inf",
                "min_command_spacing_ms",
            ),
        ] {
            assert!(good.contains(from), "{from}");
            let text = good.replace(from, to);
            let e = CameraProfile::parse(&text, "test")
                .expect_err(to)
                .to_string();
            assert!(e.contains(field), "{to}: {e}");
        }
        let e = CameraProfile::load("/nonexistent/profile.toml").expect_err("missing");
        assert!(e.to_string().contains("pitchcam-sim"), "{e}");
    }
}
