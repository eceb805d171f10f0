//! Players tracked with a particle filter each (section 2.2 of the paper).
//!
//! A track's particles are hypotheses of its foot point and velocity in image pixels. Each
//! frame the camera's own motion (from vision) moves them first; then they move on at
//! constant velocity with noise; then each track takes the detection its particles explain
//! best, weighs its particles by how well each explains it (position, and the box's size),
//! and resamples. Merged blobs (two players in one region) may serve two tracks at once: a
//! track whose particles fall inside an already taken box keeps them, spread, without
//! resampling, so both identities survive the occlusion and come apart with their own
//! velocities when the players separate. A track is born tentative from a detection no track
//! took, confirmed after a few hits, and ends after a run of misses.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A player region, image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
}

impl Detection {
    /// The foot point: the middle of the box's bottom edge.
    fn foot(&self) -> [f32; 2] {
        [(self.x0 + self.x1) / 2.0, self.y1]
    }

    fn size(&self) -> [f32; 2] {
        [self.x1 - self.x0, self.y1 - self.y0]
    }
}

/// The camera's motion between two frames, as vision gives it: a similarity about the image
/// centre, `x' = scale R (x - c) + c + d`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMotion {
    pub scale: f32,
    pub rotation_rad: f32,
    pub centre: [f32; 2],
    pub shift: [f32; 2],
}

impl CameraMotion {
    pub const NONE: Self = Self {
        scale: 1.0,
        rotation_rad: 0.0,
        centre: [0.0, 0.0],
        shift: [0.0, 0.0],
    };

    fn apply(&self, [x, y]: [f32; 2]) -> [f32; 2] {
        let (s, c) = self.rotation_rad.sin_cos();
        let (dx, dy) = (x - self.centre[0], y - self.centre[1]);
        [
            self.scale * (c * dx - s * dy) + self.centre[0] + self.shift[0],
            self.scale * (s * dx + c * dy) + self.centre[1] + self.shift[1],
        ]
    }

    /// A velocity (a difference of points) under the motion: rotated and scaled.
    fn apply_vector(&self, [x, y]: [f32; 2]) -> [f32; 2] {
        let (s, c) = self.rotation_rad.sin_cos();
        [self.scale * (c * x - s * y), self.scale * (s * x + c * y)]
    }
}

/// How the filter works.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    pub particles: usize,
    /// Position noise per frame, pixels, and velocity noise, pixels per frame.
    pub position_noise_px: f32,
    pub velocity_noise_px: f32,
    /// How far a detection's foot point may be from a particle for it to count, as the
    /// standard deviation of the position likelihood, in box heights.
    pub position_sigma_heights: f32,
    /// Detections a tentative track needs in a row to be confirmed.
    pub confirm_hits: u32,
    /// Frames without a detection after which a track ends.
    pub max_misses: u32,
    pub seed: u64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            particles: 200,
            position_noise_px: 1.5,
            velocity_noise_px: 0.4,
            position_sigma_heights: 0.25,
            confirm_hits: 3,
            max_misses: 12,
            seed: 1,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Particle {
    position: [f32; 2],
    velocity: [f32; 2],
}

/// One player's track.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub id: u32,
    particles: Vec<Particle>,
    /// The box's size, smoothed over its detections.
    size: [f32; 2],
    hits: u32,
    pub misses: u32,
    pub confirmed: bool,
}

impl Track {
    /// The mean of the particles: foot point and velocity (pixels per frame).
    pub fn estimate(&self) -> ([f32; 2], [f32; 2]) {
        let n = self.particles.len().max(1) as f32;
        let mut p = [0.0; 2];
        let mut v = [0.0; 2];
        for q in &self.particles {
            for i in 0..2 {
                p[i] += q.position[i] / n;
                v[i] += q.velocity[i] / n;
            }
        }
        (p, v)
    }

    /// The image box around the estimated foot point.
    pub fn bounds(&self) -> Detection {
        let ([x, y], _) = self.estimate();
        let [w, h] = self.size;
        Detection {
            x0: x - w / 2.0,
            y0: y - h,
            x1: x + w / 2.0,
            y1: y,
        }
    }

    /// The particles' spread about their mean, pixels (root mean square distance): small
    /// when the track is sure.
    pub fn spread_px(&self) -> f32 {
        let (m, _) = self.estimate();
        let n = self.particles.len().max(1) as f32;
        let sum: f32 = self
            .particles
            .iter()
            .map(|q| (q.position[0] - m[0]).powi(2) + (q.position[1] - m[1]).powi(2))
            .sum();
        (sum / n).sqrt()
    }
}

/// The tracks of one camera.
#[derive(Debug)]
pub struct Tracker {
    config: TrackerConfig,
    rng: ChaCha8Rng,
    tracks: Vec<Track>,
    next_id: u32,
    /// Scratch space for the weights, kept between frames.
    weights: Vec<f32>,
}

/// The standard normal by Box-Muller (rand's distributions crate is not a dependency).
fn normal(rng: &mut ChaCha8Rng) -> f32 {
    let u: f32 = rng.gen_range(f32::EPSILON..1.0);
    let v: f32 = rng.r#gen();
    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
}

impl Tracker {
    pub fn new(config: TrackerConfig) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            config,
            tracks: Vec::new(),
            next_id: 1,
            weights: Vec::new(),
        }
    }

    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// One frame: the camera's motion since the previous frame, and the frame's detections.
    pub fn step(&mut self, motion: &CameraMotion, detections: &[Detection]) {
        self.predict(motion);
        // Tracks in order of confidence (confirmed, then most hits) choose first.
        let mut order: Vec<usize> = (0..self.tracks.len()).collect();
        order.sort_by_key(|&i| {
            let t = &self.tracks[i];
            (
                std::cmp::Reverse(t.confirmed),
                std::cmp::Reverse(t.hits),
                t.id,
            )
        });
        let mut taken = vec![false; detections.len()];
        for &i in &order {
            let best = detections
                .iter()
                .enumerate()
                .filter_map(|(j, d)| {
                    let score = self.likelihood(i, d);
                    (score > 1e-3).then_some((j, score))
                })
                .max_by(|a, b| {
                    // A free detection before a taken one at the same score.
                    (a.1, !taken[a.0])
                        .partial_cmp(&(b.1, !taken[b.0]))
                        .unwrap_or(std::cmp::Ordering::Equal)
                });
            match best {
                Some((j, _)) if !taken[j] => {
                    taken[j] = true;
                    self.update(i, &detections[j]);
                }
                // The best box is another track's: two players in one region. The track
                // keeps its hypotheses as they are, spread, and is not counted missing.
                Some(_) => self.tracks[i].hits += 1,
                None => self.tracks[i].misses += 1,
            }
        }
        let max_misses = self.config.max_misses;
        self.tracks
            .retain(|t| t.misses <= if t.confirmed { max_misses } else { 1 });
        for (d, taken) in detections.iter().zip(&taken) {
            if !taken {
                self.birth(d);
            }
        }
    }

    fn predict(&mut self, motion: &CameraMotion) {
        let c = self.config;
        for t in &mut self.tracks {
            t.size = [t.size[0] * motion.scale, t.size[1] * motion.scale];
            for q in &mut t.particles {
                let p = motion.apply(q.position);
                let v = motion.apply_vector(q.velocity);
                let dv = [
                    normal(&mut self.rng) * c.velocity_noise_px,
                    normal(&mut self.rng) * c.velocity_noise_px,
                ];
                q.velocity = [v[0] + dv[0], v[1] + dv[1]];
                q.position = [
                    p[0] + q.velocity[0] + normal(&mut self.rng) * c.position_noise_px,
                    p[1] + q.velocity[1] + normal(&mut self.rng) * c.position_noise_px,
                ];
            }
        }
    }

    /// How well one particle explains a detection: its foot point near the particle, and the
    /// box the size the track has had.
    fn particle_weight(&self, track: &Track, q: &Particle, d: &Detection) -> f32 {
        let sigma = (track.size[1] * self.config.position_sigma_heights).max(2.0);
        let f = d.foot();
        let d2 = (f[0] - q.position[0]).powi(2) + (f[1] - q.position[1]).powi(2);
        (-d2 / (2.0 * sigma * sigma)).exp()
    }

    fn size_weight(track: &Track, d: &Detection) -> f32 {
        let [w, h] = d.size();
        let r = (h / track.size[1].max(1.0)).ln().abs() + (w / track.size[0].max(1.0)).ln().abs();
        (-r * r / (2.0 * 0.3f32.powi(2))).exp()
    }

    /// The mean particle weight of a track for a detection.
    fn likelihood(&self, i: usize, d: &Detection) -> f32 {
        let t = &self.tracks[i];
        let n = t.particles.len().max(1) as f32;
        let position: f32 = t
            .particles
            .iter()
            .map(|q| self.particle_weight(t, q, d))
            .sum::<f32>()
            / n;
        position * Self::size_weight(t, d).max(0.1)
    }

    /// Weighs the particles by the detection and resamples them (systematic resampling).
    fn update(&mut self, i: usize, d: &Detection) {
        let mut weights = std::mem::take(&mut self.weights);
        weights.clear();
        let t = &self.tracks[i];
        weights.extend(t.particles.iter().map(|q| self.particle_weight(t, q, d)));
        let total: f32 = weights.iter().sum();
        let n = weights.len();
        if total > 0.0 && n > 0 {
            let step = total / n as f32;
            let mut u = self.rng.gen_range(0.0..step);
            let mut cumulative = 0.0;
            let mut k = 0;
            let old = self.tracks[i].particles.clone();
            let t = &mut self.tracks[i];
            for slot in t.particles.iter_mut() {
                while k + 1 < n && cumulative + weights[k] < u {
                    cumulative += weights[k];
                    k += 1;
                }
                *slot = old[k];
                u += step;
            }
        }
        self.weights = weights;
        let t = &mut self.tracks[i];
        let [w, h] = d.size();
        t.size = [0.7 * t.size[0] + 0.3 * w, 0.7 * t.size[1] + 0.3 * h];
        t.hits += 1;
        t.misses = 0;
        if t.hits >= self.config.confirm_hits {
            t.confirmed = true;
        }
    }

    fn birth(&mut self, d: &Detection) {
        let c = self.config;
        let foot = d.foot();
        let spread = (d.size()[1] * 0.1).max(1.0);
        let particles = (0..c.particles)
            .map(|_| Particle {
                position: [
                    foot[0] + normal(&mut self.rng) * spread,
                    foot[1] + normal(&mut self.rng) * spread,
                ],
                // A new player's velocity is not known: a few pixels a frame either way.
                velocity: [normal(&mut self.rng) * 2.0, normal(&mut self.rng) * 1.0],
            })
            .collect();
        self.tracks.push(Track {
            id: self.next_id,
            particles,
            size: d.size(),
            hits: 1,
            misses: 0,
            confirmed: c.confirm_hits <= 1,
        });
        self.next_id += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn player(x: f32, y: f32) -> Detection {
        Detection {
            x0: x - 6.0,
            y0: y - 30.0,
            x1: x + 6.0,
            y1: y,
        }
    }

    /// The confirmed track nearest to a point.
    fn nearest(t: &Tracker, x: f32, y: f32) -> u32 {
        t.tracks()
            .iter()
            .filter(|t| t.confirmed)
            .min_by(|a, b| {
                let d = |t: &Track| {
                    let ([px, py], _) = t.estimate();
                    (px - x).powi(2) + (py - y).powi(2)
                };
                d(a).total_cmp(&d(b))
            })
            .map_or(0, |t| t.id)
    }

    #[test]
    fn two_players_crossing_keep_their_identities() {
        let mut t = Tracker::new(TrackerConfig::default());
        // A runs right, B left, on nearly the same line; for 6 frames around the crossing
        // they are one merged blob.
        let (mut a_id, mut b_id) = (0, 0);
        for f in 0..60 {
            let ax = 100.0 + 4.0 * f as f32;
            let bx = 340.0 - 4.0 * f as f32;
            let detections = if (ax - bx).abs() < 24.0 {
                vec![Detection {
                    x0: ax.min(bx) - 6.0,
                    y0: 170.0,
                    x1: ax.max(bx) + 6.0,
                    y1: 202.0,
                }]
            } else {
                vec![player(ax, 200.0), player(bx, 202.0)]
            };
            t.step(&CameraMotion::NONE, &detections);
            if f == 10 {
                a_id = nearest(&t, ax, 200.0);
                b_id = nearest(&t, bx, 202.0);
                assert!(a_id != 0 && b_id != 0 && a_id != b_id);
            }
            if f == 59 {
                assert_eq!(nearest(&t, ax, 200.0), a_id, "A's identity");
                assert_eq!(nearest(&t, bx, 202.0), b_id, "B's identity");
            }
        }
        assert_eq!(t.tracks().iter().filter(|t| t.confirmed).count(), 2);
    }

    #[test]
    fn a_track_survives_a_few_frames_without_detections() {
        let mut t = Tracker::new(TrackerConfig::default());
        let mut id = 0;
        for f in 0..40 {
            let x = 50.0 + 3.0 * f as f32;
            // Frames 20 to 25: not detected.
            let d = if (20..26).contains(&f) {
                vec![]
            } else {
                vec![player(x, 150.0)]
            };
            t.step(&CameraMotion::NONE, &d);
            if f == 15 {
                id = nearest(&t, x, 150.0);
            }
        }
        assert_eq!(t.tracks().len(), 1);
        assert_eq!(t.tracks()[0].id, id);
        let ([x, _], [vx, _]) = t.tracks()[0].estimate();
        assert!((x - (50.0 + 3.0 * 39.0)).abs() < 4.0, "{x}");
        assert!((vx - 3.0).abs() < 0.8, "{vx}");
    }

    #[test]
    fn a_player_leaving_and_reentering_the_view_ends_and_gets_a_new_track() {
        let mut t = Tracker::new(TrackerConfig::default());
        let mut first = 0;
        for f in 0..80 {
            // Out of view from frame 20 to 49: longer than max_misses.
            let d = if (20..50).contains(&f) {
                vec![]
            } else {
                vec![player(200.0, 150.0)]
            };
            t.step(&CameraMotion::NONE, &d);
            if f == 10 {
                first = nearest(&t, 200.0, 150.0);
            }
            if f == 45 {
                assert!(t.tracks().is_empty(), "the track ended while out of view");
            }
        }
        let again = nearest(&t, 200.0, 150.0);
        assert!(again != 0 && again != first, "{first} {again}");
        assert_eq!(t.tracks().len(), 1);
    }

    #[test]
    fn the_cameras_motion_is_compensated_before_prediction() {
        // The player stands still on the pitch while the camera pans: in the image he moves
        // 8 px a frame left, and vision says so.
        let mut t = Tracker::new(TrackerConfig::default());
        let pan = CameraMotion {
            shift: [-8.0, 0.0],
            ..CameraMotion::NONE
        };
        for f in 0..30 {
            t.step(&pan, &[player(400.0 - 8.0 * f as f32, 150.0)]);
        }
        let (_, [vx, _]) = t.tracks()[0].estimate();
        // His own velocity is the pitch's: nothing.
        assert!(vx.abs() < 0.8, "{vx}");
    }

    #[test]
    fn seeded_runs_are_identical() {
        let run = || {
            let mut t = Tracker::new(TrackerConfig::default());
            for f in 0..30 {
                t.step(
                    &CameraMotion::NONE,
                    &[
                        player(10.0 * f as f32, 100.0),
                        player(300.0, 20.0 + f as f32),
                    ],
                );
            }
            t.tracks()
                .iter()
                .map(|t| (t.id, t.estimate()))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
    }
}
