//! The stadium around the pitch: crowd stands as textured planes, advertising boards and goals.

use nalgebra::{Matrix3, Point3, Vector3};
use opencv::core::{CV_8UC3, Mat, MatTraitManual, Point, Rect, Scalar, Vector};
use opencv::imgproc;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{RenderError, warp_into};
use crate::camera::PtzCamera;
use crate::pitch::{GOAL_HALF_WIDTH_M, LENGTH_M, WIDTH_M};

/// Boards stand this far outside the lines, and are this high.
const BOARD_OFFSET_M: f64 = 4.0;
const BOARD_HEIGHT_M: f64 = 0.9;
/// Stands start this far outside the lines and rise at this slope, this far.
const STAND_OFFSET_M: f64 = 7.0;
const STAND_SLOPE_DEG: f64 = 30.0;
const STAND_DEPTH_M: f64 = 32.0;
/// Crowd texture resolution, texels per metre.
const CROWD_PX_PER_M: f64 = 10.0;

/// A plane of the stadium, textured: world = origin + u * axis_u + v * axis_v, (u, v) in
/// texture pixels.
#[derive(Debug)]
pub(super) struct TexturedPlane {
    pub(super) origin: Point3<f64>,
    pub(super) axis_u: Vector3<f64>,
    pub(super) axis_v: Vector3<f64>,
    pub(super) cols: i32,
    pub(super) rows: i32,
}

/// The far stand and the two ends; the main camera stands in the near one.
pub(super) fn stands() -> Vec<TexturedPlane> {
    let (hl, hw) = (
        LENGTH_M / 2.0 + STAND_OFFSET_M,
        WIDTH_M / 2.0 + STAND_OFFSET_M,
    );
    let slope = STAND_SLOPE_DEG.to_radians();
    let texel = 1.0 / CROWD_PX_PER_M;
    let rise = |outward: Vector3<f64>| (outward * slope.cos() + Vector3::z() * slope.sin()) * texel;
    vec![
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
    ]
}

pub(super) fn crowd_texture(cols: i32, rows: i32, seed: u64) -> Result<Mat, RenderError> {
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

/// Depth of a world point along the camera's optical axis.
pub(super) fn depth(camera: &PtzCamera, p: &Point3<f64>) -> f64 {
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

pub(super) fn warp_plane(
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

pub(super) fn draw_boards(camera: &PtzCamera, dst: &mut Mat) -> Result<(), RenderError> {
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

pub(super) fn draw_goals(camera: &PtzCamera, dst: &mut Mat) -> Result<(), RenderError> {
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
