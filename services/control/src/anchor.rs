//! The absolute reference of anchored imitation: the robot's view registered to the
//! demonstrator's frame of the same capture time.
//!
//! The two cameras stand at the same place and film the same players at the same instant, so
//! their images differ by the robot's pointing error: a shift (pan, tilt) and a scale (zoom),
//! `demo = c + s (robot - c) + t` about the image centre `c`. Vision's player boxes in both
//! frames are the correspondences: every pairing of a robot box with a demonstrator box of
//! similar height proposes `(s, t)`, the proposal most boxes agree with wins, and a least
//! squares fit over the boxes that agree (their head and foot points) refines it.

use pitchcam_messages::{Features, PlayerBox};

/// A registration of the robot's view to the demonstrator's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// Image scale from robot to demonstrator (above 1: the demonstrator is zoomed in more).
    pub scale: f64,
    /// Where the robot's image centre lies in the demonstrator's image, relative to its
    /// centre, full-resolution pixels.
    pub dx_px: f64,
    pub dy_px: f64,
    /// Boxes that agreed.
    pub matched: usize,
}

/// The pointing error the registration means: the demonstrator's pose minus the robot's.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseError {
    pub pan_deg: f64,
    pub tilt_deg: f64,
    pub fov_deg: f64,
}

impl Registration {
    /// The pose error, given the robot's field of view and tilt when it took its frame.
    pub fn pose_error(
        &self,
        image_width: u32,
        robot_fov_deg: f64,
        robot_tilt_deg: f64,
    ) -> PoseError {
        let half = (robot_fov_deg.to_radians() / 2.0).tan();
        let demo_half = half / self.scale;
        let demo_focal_px = image_width as f64 / 2.0 / demo_half;
        // A pan about the vertical axis moves the image by cos(tilt) of the angle.
        let cos_tilt = robot_tilt_deg.to_radians().cos().max(0.2);
        PoseError {
            pan_deg: (-self.dx_px / demo_focal_px).atan().to_degrees() / cos_tilt,
            tilt_deg: (self.dy_px / demo_focal_px).atan().to_degrees(),
            fov_deg: 2.0 * demo_half.atan().to_degrees() - robot_fov_deg,
        }
    }
}

/// A box whole in the image: one cut by the image edge has neither its height nor its feet.
fn whole(b: &PlayerBox, width: f64, height: f64) -> bool {
    b.x0 > 2.0
        && b.y0 > 2.0
        && (b.x1 as f64) < width - 2.0
        && (b.y1 as f64) < height - 2.0
        && b.y1 - b.y0 > 4.0
}

struct Person {
    x: f64,
    top: f64,
    bottom: f64,
}

impl Person {
    fn height(&self) -> f64 {
        self.bottom - self.top
    }
}

fn people(f: &Features) -> Vec<Person> {
    let (w, h) = (f.image_width as f64, f.image_height as f64);
    f.players()
        .iter()
        .filter(|b| whole(b, w, h))
        .map(|b| Person {
            x: (b.x0 as f64 + b.x1 as f64) / 2.0 - w / 2.0,
            top: b.y0 as f64 - h / 2.0,
            bottom: b.y1 as f64 - h / 2.0,
        })
        .collect()
}

/// Fewest boxes that must agree for a registration to count.
pub const MIN_MATCHED: usize = 3;

/// Registers `robot` (the robot's view) to `demo` (the demonstrator's frame of the same
/// capture time). `prior` is where the views were last found, `(scale, dx, dy)`; the prior
/// and no error at all are tried before every pairing of boxes is. `None` when too few boxes
/// agree (few players in view, a close-up).
pub fn register(
    demo: &Features,
    robot: &Features,
    prior: Option<(f64, f64, f64)>,
) -> Option<Registration> {
    if demo.image_width == 0 || demo.image_width != robot.image_width {
        return None;
    }
    let d = people(demo);
    let r = people(robot);
    if d.len() < MIN_MATCHED || r.len() < MIN_MATCHED {
        return None;
    }
    // Which demo box each robot box lands on under (s, t), within a gate of its height.
    let matches = |s: f64, tx: f64, ty: f64| -> Vec<(usize, usize)> {
        let mut pairs = Vec::new();
        for (i, p) in r.iter().enumerate() {
            let (x, y, h) = (s * p.x + tx, s * p.bottom + ty, s * p.height());
            let gate = (0.35 * h).max(4.0);
            let best = d
                .iter()
                .enumerate()
                .map(|(j, q)| (j, (q.x - x).hypot(q.bottom - y), q.height()))
                .filter(|(_, dist, qh)| *dist < gate && (qh / h - 1.0).abs() < 0.35)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((j, _, _)) = best {
                pairs.push((i, j));
            }
        }
        pairs
    };
    // The least-squares fit of demo = s robot + t over the heads and feet of the pairs that
    // (s, t) makes, three times; `None` when too few pair up.
    let refine = |mut s: f64, mut tx: f64, mut ty: f64| -> Option<(usize, f64, f64, f64)> {
        let mut matched = 0;
        for _ in 0..3 {
            let pairs = matches(s, tx, ty);
            if pairs.len() < MIN_MATCHED {
                return None;
            }
            matched = pairs.len();
            let mut points = Vec::with_capacity(pairs.len() * 2);
            for (i, j) in &pairs {
                let (p, q) = (&r[*i], &d[*j]);
                points.push((p.x, p.top, q.x, q.top));
                points.push((p.x, p.bottom, q.x, q.bottom));
            }
            let n = points.len() as f64;
            let (mrx, mry, mdx, mdy) = points.iter().fold((0.0, 0.0, 0.0, 0.0), |a, p| {
                (a.0 + p.0 / n, a.1 + p.1 / n, a.2 + p.2 / n, a.3 + p.3 / n)
            });
            let (num, den) = points.iter().fold((0.0, 0.0), |a, p| {
                let (rx, ry) = (p.0 - mrx, p.1 - mry);
                (
                    a.0 + rx * (p.2 - mdx) + ry * (p.3 - mdy),
                    a.1 + rx * rx + ry * ry,
                )
            });
            if den <= 0.0 {
                return None;
            }
            s = num / den;
            if !(0.5..=2.0).contains(&s) {
                return None;
            }
            tx = mdx - s * mrx;
            ty = mdy - s * mry;
        }
        Some((matched, s, tx, ty))
    };
    // Most of the boxes seen in both must agree; otherwise it is a coincidence of a few.
    let enough = |matched: usize| matched >= MIN_MATCHED && matched * 2 >= r.len().min(d.len());
    // The prior first (where the last registration put the views, or none): when the robot
    // follows, it explains the frame, and the search over every pairing is not needed.
    for (s, tx, ty) in prior.into_iter().chain([(1.0, 0.0, 0.0)]) {
        if let Some((matched, s, tx, ty)) = refine(s, tx, ty)
            && enough(matched)
        {
            return Some(Registration {
                scale: s,
                dx_px: tx,
                dy_px: ty,
                matched,
            });
        }
    }
    let mut best: Option<(usize, f64, f64, f64)> = None;
    for p in &r {
        for q in &d {
            let s = q.height() / p.height();
            if !(0.5..=2.0).contains(&s) {
                continue;
            }
            let (tx, ty) = (q.x - s * p.x, q.bottom - s * p.bottom);
            let n = matches(s, tx, ty).len();
            if best.is_none_or(|b| n > b.0) {
                best = Some((n, s, tx, ty));
            }
        }
    }
    let (_, s, tx, ty) = best?;
    let (matched, s, tx, ty) = refine(s, tx, ty)?;
    if !enough(matched) {
        return None;
    }
    Some(Registration {
        scale: s,
        dx_px: tx,
        dy_px: ty,
        matched,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use pitchcam_messages::MAX_PLAYERS;

    fn features(boxes: &[PlayerBox]) -> Features {
        let mut f = Features {
            image_width: 1280,
            image_height: 720,
            player_count: boxes.len() as u32,
            ..Features::default()
        };
        f.players[..boxes.len()].copy_from_slice(boxes);
        f
    }

    fn scene() -> Vec<PlayerBox> {
        (0..12)
            .map(|i| {
                let x = 150.0 + 85.0 * i as f32;
                let y = 260.0 + 23.0 * ((i * 7) % 11) as f32;
                let h = 40.0 + y / 20.0;
                PlayerBox {
                    x0: x,
                    y0: y,
                    x1: x + h * 0.4,
                    y1: y + h,
                }
            })
            .collect()
    }

    /// The same boxes as the other camera sees them: scaled by `s` about the centre, shifted.
    fn moved(boxes: &[PlayerBox], s: f32, tx: f32, ty: f32) -> Vec<PlayerBox> {
        let (cx, cy) = (640.0, 360.0);
        boxes
            .iter()
            .map(|b| PlayerBox {
                x0: cx + s * (b.x0 - cx) + tx,
                y0: cy + s * (b.y0 - cy) + ty,
                x1: cx + s * (b.x1 - cx) + tx,
                y1: cy + s * (b.y1 - cy) + ty,
            })
            .collect()
    }

    #[test]
    fn it_recovers_a_shift_and_a_zoom_with_outliers_and_misses() {
        let robot = scene();
        let mut demo = moved(&robot, 1.08, -31.0, 12.5);
        demo.remove(3);
        demo.push(PlayerBox {
            x0: 600.0,
            y0: 300.0,
            x1: 640.0,
            y1: 400.0,
        });
        let reg = register(&features(&demo), &features(&robot), None).unwrap();
        assert!((reg.scale - 1.08).abs() < 1e-3, "{reg:?}");
        assert!(
            (reg.dx_px + 31.0).abs() < 0.1 && (reg.dy_px - 12.5).abs() < 0.1,
            "{reg:?}"
        );
        assert_eq!(reg.matched, 11);
        assert!(robot.len() <= MAX_PLAYERS);
        // From the prior, or from nothing, the answer is the same.
        let again = register(
            &features(&demo),
            &features(&robot),
            Some((reg.scale, reg.dx_px, reg.dy_px)),
        )
        .unwrap();
        assert!((again.scale - reg.scale).abs() < 1e-9 && (again.dx_px - reg.dx_px).abs() < 1e-6);
        // A prior far off still finds it, by the search.
        let far = register(
            &features(&demo),
            &features(&robot),
            Some((1.0, 300.0, -80.0)),
        )
        .unwrap();
        assert!((far.dx_px - reg.dx_px).abs() < 1e-6, "{far:?}");
    }

    #[test]
    fn the_pose_error_has_the_right_signs_and_size() {
        // The demonstrator panned right of the robot: the scene sits further left in his image.
        let reg = Registration {
            scale: 1.0,
            dx_px: -41.69,
            dy_px: 0.0,
            matched: 5,
        };
        let e = reg.pose_error(1280, 30.0, 0.0);
        // f = 2388.6 px at 30 degrees over 1280 px: 41.69 px is 1 degree.
        assert!((e.pan_deg - 1.0).abs() < 0.01, "{e:?}");
        assert!(e.tilt_deg.abs() < 1e-9 && e.fov_deg.abs() < 1e-9);
        let zoomed = Registration {
            scale: 1.1,
            dx_px: 0.0,
            dy_px: 20.0,
            matched: 5,
        };
        let e = zoomed.pose_error(1280, 30.0, -12.0);
        assert!(e.fov_deg < -2.0 && e.fov_deg > -3.5, "zoomed in: {e:?}");
        assert!(
            e.tilt_deg > 0.0,
            "scene lower in his image: he tilts up: {e:?}"
        );
    }

    #[test]
    fn too_few_boxes_or_disagreeing_boxes_give_nothing() {
        let robot = scene();
        assert!(register(&features(&robot[..2]), &features(&robot[..2]), None).is_none());
        let scrambled: Vec<PlayerBox> = robot
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let dx = ((i * 37) % 13) as f32 * 40.0 - 240.0;
                PlayerBox {
                    x0: b.x0 + dx,
                    x1: b.x1 + dx,
                    y0: b.y0 + (i % 5) as f32 * 60.0,
                    y1: b.y1 + (i % 5) as f32 * 60.0,
                }
            })
            .collect();
        assert!(register(&features(&scrambled), &features(&robot), None).is_none());
    }
}
