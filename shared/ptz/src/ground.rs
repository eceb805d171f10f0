//! A PTZ camera's view on the pitch: where it aims, and its footprint (the view's outline on
//! the ground, clipped to the pitch).
//!
//! Pitch frame: metres, origin at the centre spot, x along the length, y across it away from
//! the camera's side (the camera stands at y < 0), z up. Pan is about the vertical, 0 looking
//! along +y, positive towards +x; tilt is negative looking down; the field of view is
//! horizontal, the image 16:9.

use nalgebra::{Matrix3, Vector3};

/// The pitch's length and width, metres.
pub const PITCH_M: [f64; 2] = [105.0, 68.0];
/// The image's height over its width.
pub const ASPECT: f64 = 9.0 / 16.0;

/// A camera's pose, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub pan_deg: f64,
    pub tilt_deg: f64,
    pub fov_deg: f64,
}

/// Where a camera stands, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount(pub [f64; 3]);

impl Mount {
    /// The pan and tilt that aim the optical axis at ground point `p`, and its range, metres.
    pub fn aim_at(&self, p: [f64; 2]) -> (f64, f64, f64) {
        let [cx, cy, cz] = self.0;
        let (dx, dy) = (p[0] - cx, p[1] - cy);
        let range = dx.hypot(dy);
        (
            dx.atan2(dy).to_degrees(),
            (-cz).atan2(range).to_degrees(),
            range,
        )
    }

    /// Where the optical axis meets the ground (`None` looking at or above the horizon).
    pub fn aim_point(&self, view: View) -> Option<[f64; 2]> {
        let d = direction(view.pan_deg, view.tilt_deg);
        (d.z < -1e-6).then(|| {
            let t = -self.0[2] / d.z;
            [self.0[0] + t * d.x, self.0[1] + t * d.y]
        })
    }

    /// The view that aims at `aim` and frames `width_m` across there.
    pub fn view_framing(&self, aim: [f64; 2], width_m: f64) -> View {
        let (pan, tilt, range) = self.aim_at(aim);
        let slant = range.hypot(self.0[2]);
        View {
            pan_deg: pan,
            tilt_deg: tilt,
            fov_deg: (2.0 * (width_m / 2.0 / slant).atan()).to_degrees(),
        }
    }

    /// How wide (metres) a view frames at its aim point.
    pub fn framed_width_m(&self, view: View) -> Option<f64> {
        let aim = self.aim_point(view)?;
        let slant = (aim[0] - self.0[0])
            .hypot(aim[1] - self.0[1])
            .hypot(self.0[2]);
        Some(2.0 * slant * (view.fov_deg.to_radians() / 2.0).tan())
    }

    /// The view's footprint: its outline on the ground, clipped to the pitch (a convex
    /// polygon, counter-clockwise; empty when the view shows none of the pitch). Rays at or
    /// above the horizon are cut at 500 m.
    pub fn footprint(&self, view: View) -> Vec<[f64; 2]> {
        let rotation = rotation(view.pan_deg, view.tilt_deg);
        let half_w = (view.fov_deg.to_radians() / 2.0).tan();
        let half_h = half_w * ASPECT;
        // The image's outline, sampled along its edges so that the part above the horizon
        // can be cut off where it crosses it.
        let mut outline = Vec::with_capacity(4 * STEPS);
        let corners = [
            (-half_w, -half_h),
            (half_w, -half_h),
            (half_w, half_h),
            (-half_w, half_h),
        ];
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            for i in 0..STEPS {
                let t = i as f64 / STEPS as f64;
                outline.push((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
            }
        }
        let [cx, cy, cz] = self.0;
        let ground: Vec<[f64; 2]> = outline
            .into_iter()
            .filter_map(|(u, v)| {
                // Camera axes: x right, y down, z forward.
                let d = rotation.transpose() * Vector3::new(u, v, 1.0);
                if d.z >= -1e-6 {
                    return None;
                }
                let t = (-cz / d.z).min(MAX_RANGE_M / d.xy().norm().max(1e-9));
                Some([cx + t * d.x, cy + t * d.y])
            })
            .collect();
        if ground.len() < 3 {
            return Vec::new();
        }
        let mut polygon = convex_hull(ground);
        let [hl, hw] = [PITCH_M[0] / 2.0, PITCH_M[1] / 2.0];
        for (axis, bound, keep_below) in [
            (0, hl, true),
            (0, -hl, false),
            (1, hw, true),
            (1, -hw, false),
        ] {
            polygon = clip(&polygon, axis, bound, keep_below);
        }
        polygon
    }
}

/// Samples per edge of the image's outline.
const STEPS: usize = 8;
/// A ray that does not meet the ground within this (metres) is cut there.
const MAX_RANGE_M: f64 = 500.0;

fn direction(pan_deg: f64, tilt_deg: f64) -> Vector3<f64> {
    let (pan, tilt) = (pan_deg.to_radians(), tilt_deg.to_radians());
    Vector3::new(pan.sin() * tilt.cos(), pan.cos() * tilt.cos(), tilt.sin())
}

/// Camera from world: rows are the camera's right, down and forward axes.
fn rotation(pan_deg: f64, tilt_deg: f64) -> Matrix3<f64> {
    let forward = direction(pan_deg, tilt_deg);
    let pan = pan_deg.to_radians();
    let right = Vector3::new(pan.cos(), -pan.sin(), 0.0);
    let down = -right.cross(&forward);
    Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()])
}

/// The convex hull of `points`, counter-clockwise (Andrew's monotone chain).
fn convex_hull(mut points: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    points.dedup();
    if points.len() < 3 {
        return points;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(points.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(points.iter())
        } else {
            Box::new(points.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Sutherland-Hodgman: the part of `polygon` on one side of the line `p[axis] = bound`.
fn clip(polygon: &[[f64; 2]], axis: usize, bound: f64, keep_below: bool) -> Vec<[f64; 2]> {
    let inside = |p: &[f64; 2]| {
        if keep_below {
            p[axis] <= bound
        } else {
            p[axis] >= bound
        }
    };
    let mut out = Vec::with_capacity(polygon.len() + 2);
    for i in 0..polygon.len() {
        let (a, b) = (polygon[i], polygon[(i + 1) % polygon.len()]);
        let (ia, ib) = (inside(&a), inside(&b));
        if ia {
            out.push(a);
        }
        if ia != ib {
            let t = (bound - a[axis]) / (b[axis] - a[axis]);
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

/// A polygon's area, square metres.
pub fn area(polygon: &[[f64; 2]]) -> f64 {
    let n = polygon.len();
    (0..n)
        .map(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        .abs()
        / 2.0
}

/// Whether `p` is inside the convex, counter-clockwise `polygon`.
pub fn contains(polygon: &[[f64; 2]], p: [f64; 2]) -> bool {
    let n = polygon.len();
    n >= 3
        && (0..n).all(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % n]);
            (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0.0
        })
}

/// The intersection over union of two convex, counter-clockwise polygons.
pub fn iou(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    if a.len() < 3 || b.len() < 3 {
        return 0.0;
    }
    // Clip a by each edge of b.
    let mut inter = a.to_vec();
    for i in 0..b.len() {
        if inter.is_empty() {
            break;
        }
        let (p, q) = (b[i], b[(i + 1) % b.len()]);
        let side = |x: &[f64; 2]| (q[0] - p[0]) * (x[1] - p[1]) - (q[1] - p[1]) * (x[0] - p[0]);
        let mut out = Vec::with_capacity(inter.len() + 2);
        for j in 0..inter.len() {
            let (s, e) = (inter[j], inter[(j + 1) % inter.len()]);
            let (ds, de) = (side(&s), side(&e));
            if ds >= 0.0 {
                out.push(s);
            }
            if (ds >= 0.0) != (de >= 0.0) {
                let t = ds / (ds - de);
                out.push([s[0] + t * (e[0] - s[0]), s[1] + t * (e[1] - s[1])]);
            }
        }
        inter = out;
    }
    let i = if inter.len() >= 3 { area(&inter) } else { 0.0 };
    let u = area(a) + area(b) - i;
    if u > 0.0 { i / u } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The real main camera: 67 m behind the near touchline, 16 m up, on the halfway line.
    const REAL: Mount = Mount([0.0, -34.0 - 67.0, 16.0]);

    #[test]
    fn aiming_at_a_point_puts_the_axis_on_it_and_frames_the_width_asked() {
        let view = REAL.view_framing([20.0, 5.0], 30.0);
        let aim = REAL.aim_point(view).unwrap();
        assert!(
            (aim[0] - 20.0).abs() < 1e-9 && (aim[1] - 5.0).abs() < 1e-9,
            "{aim:?}"
        );
        assert!((REAL.framed_width_m(view).unwrap() - 30.0).abs() < 1e-9);
        // Looking down about 8 deg from there, as the real camera does.
        assert!((view.tilt_deg + 8.0).abs() < 0.5, "{view:?}");
    }

    #[test]
    fn the_real_cameras_median_footprint_is_about_a_quarter_of_the_pitch() {
        // At the real median field of view (15.5 deg) and tilt (8 deg down), aimed at the
        // centre: the real footprint's median is 1,825 m^2 (26 %), reaching the far touchline.
        let view = View {
            pan_deg: 0.0,
            tilt_deg: -8.0,
            fov_deg: 15.5,
        };
        let f = REAL.footprint(view);
        let a = area(&f);
        assert!((1_400.0..2_400.0).contains(&a), "{a} {f:?}");
        assert!(f.iter().any(|p| (p[1] - 34.0).abs() < 1e-6), "{f:?}");
        assert!(contains(&f, [0.0, 10.0]));
        assert!(!contains(&f, [30.0, 10.0]));
        assert!((iou(&f, &f) - 1.0).abs() < 1e-9);
        let moved = REAL.footprint(View {
            pan_deg: 3.0,
            ..view
        });
        let i = iou(&f, &moved);
        assert!(i > 0.3 && i < 0.9, "{i}");
    }
}
