//! The ground plane seen by the camera: a homography from pitch metres to image pixels, and
//! back.

/// Image pixels (homogeneous) from pitch metres, and its inverse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homography {
    image_from_pitch: [[f64; 3]; 3],
    pitch_from_image: [[f64; 3]; 3],
}

fn apply(m: &[[f64; 3]; 3], [x, y]: [f64; 2]) -> Option<[f64; 2]> {
    let w = m[2][0] * x + m[2][1] * y + m[2][2];
    if !(w.is_finite() && w > 1e-9) {
        return None;
    }
    Some([
        (m[0][0] * x + m[0][1] * y + m[0][2]) / w,
        (m[1][0] * x + m[1][1] * y + m[1][2]) / w,
    ])
}

impl Homography {
    /// `None` when the matrix is not finite or cannot be inverted (the camera looks along
    /// the ground or above it). The matrix is taken up to scale; it is normalised so that a
    /// point in front of the camera has a positive homogeneous coordinate.
    pub fn new(image_from_pitch: [[f64; 3]; 3]) -> Option<Self> {
        let m = image_from_pitch;
        if m.iter().flatten().any(|v| !v.is_finite()) {
            return None;
        }
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        let norm: f64 = m.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
        if det.abs() <= 1e-12 * norm.powi(3) || !det.is_finite() {
            return None;
        }
        let inv = [
            [
                (m[1][1] * m[2][2] - m[1][2] * m[2][1]) / det,
                (m[0][2] * m[2][1] - m[0][1] * m[2][2]) / det,
                (m[0][1] * m[1][2] - m[0][2] * m[1][1]) / det,
            ],
            [
                (m[1][2] * m[2][0] - m[1][0] * m[2][2]) / det,
                (m[0][0] * m[2][2] - m[0][2] * m[2][0]) / det,
                (m[0][2] * m[1][0] - m[0][0] * m[1][2]) / det,
            ],
            [
                (m[1][0] * m[2][1] - m[1][1] * m[2][0]) / det,
                (m[0][1] * m[2][0] - m[0][0] * m[2][1]) / det,
                (m[0][0] * m[1][1] - m[0][1] * m[1][0]) / det,
            ],
        ];
        // The sign: the centre spot is in front of a broadcast camera; make its homogeneous
        // coordinate positive (the matrix is known up to scale, sign included). The inverse
        // of the matrix so signed maps the image of any point in front back with a positive
        // coordinate too.
        let sign = if m[2][2] < 0.0 { -1.0 } else { 1.0 };
        let scale = |a: [[f64; 3]; 3], s: f64| a.map(|r| r.map(|v| v * s));
        Some(Self {
            image_from_pitch: scale(m, sign),
            pitch_from_image: scale(inv, sign),
        })
    }

    /// Where a point of the pitch appears; `None` behind the camera.
    pub fn to_image(&self, [x, y]: [f32; 2]) -> Option<[f32; 2]> {
        apply(&self.image_from_pitch, [f64::from(x), f64::from(y)]).map(|p| p.map(|v| v as f32))
    }

    /// Where on the pitch an image point's ray meets the ground; `None` above the horizon.
    pub fn to_pitch(&self, [u, v]: [f32; 2]) -> Option<[f32; 2]> {
        apply(&self.pitch_from_image, [f64::from(u), f64::from(v)]).map(|p| p.map(|v| v as f32))
    }

    /// Pixels per metre of ground across the image at a pitch point (how large a player
    /// standing there looks, up to his shape).
    pub fn pixels_per_metre(&self, p: [f32; 2]) -> Option<f32> {
        let a = self.to_image(p)?;
        let b = self.to_image([p[0] + 0.5, p[1]])?;
        let c = self.to_image([p[0], p[1] + 0.5])?;
        let d = |q: [f32; 2]| ((q[0] - a[0]).powi(2) + (q[1] - a[1]).powi(2)).sqrt();
        Some(2.0 * d(b).max(d(c)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera 30 m from the touchline, 12 m up, looking at the centre spot.
    fn camera() -> Homography {
        Homography::new([
            [800.0, 20.0, 480.0 * 40.0],
            [5.0, -300.0, 270.0 * 40.0],
            [0.0, 0.25, 40.0],
        ])
        .unwrap()
    }

    #[test]
    fn points_go_to_the_image_and_back() {
        let h = camera();
        for p in [[0.0, 0.0], [20.0, -10.0], [-35.0, 25.0]] {
            let q = h.to_image(p).unwrap();
            let back = h.to_pitch(q).unwrap();
            assert!(
                (back[0] - p[0]).abs() < 1e-3 && (back[1] - p[1]).abs() < 1e-3,
                "{p:?} {back:?}"
            );
        }
        assert_eq!(h.to_image([0.0, 0.0]), Some([480.0, 270.0]));
        // The same matrix negated is the same camera.
        let m = [
            [-800.0, -20.0, -480.0 * 40.0],
            [-5.0, 300.0, -270.0 * 40.0],
            [0.0, -0.25, -40.0],
        ];
        assert_eq!(
            Homography::new(m).unwrap().to_image([0.0, 0.0]),
            Some([480.0, 270.0])
        );
    }

    #[test]
    fn a_singular_or_broken_matrix_is_refused() {
        assert!(Homography::new([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]).is_none());
        assert!(
            Homography::new([[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).is_none()
        );
    }

    #[test]
    fn players_far_away_look_smaller() {
        let h = camera();
        // Farther from the camera (larger y, the far touchline) is smaller.
        let near = h.pixels_per_metre([0.0, -20.0]).unwrap();
        let far = h.pixels_per_metre([0.0, 20.0]).unwrap();
        assert!(far < near, "{far} {near}");
    }
}
