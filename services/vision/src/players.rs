//! Players: regions inside the pitch region that are not pitch colour, kept when their size
//! fits a player at the current scale, and split by erosion where players touch. Line
//! markings, the ball and noise are rejected by shape and size.
//!
//! The scale comes from the image: on a flat pitch seen from a fixed head, a player's height
//! in the image grows linearly with how far below the horizon his feet stand. A line through
//! (foot row, height) of the confident blobs, smoothed over frames, says how tall a player at
//! any row should be.

use opencv::core::{self, Mat, MatTraitConst, Point, Rect, Scalar, Size};
use opencv::imgproc;

/// A player region, in working pixels: `[x0, y0, x1, y1]`, feet at the bottom centre.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Blob {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
}

impl Blob {
    pub fn height(&self) -> f32 {
        self.y1 - self.y0
    }
    pub fn width(&self) -> f32 {
        self.x1 - self.x0
    }
    pub fn foot(&self) -> [f32; 2] {
        [(self.x0 + self.x1) / 2.0, self.y1]
    }
}

/// Expected player height at a foot row: `height = slope * row + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    pub slope: f32,
    pub offset: f32,
}

impl Scale {
    pub fn height_at(&self, row: f32) -> f32 {
        self.slope * row + self.offset
    }
}

#[derive(Debug)]
pub struct PlayerFinder {
    candidates: Mat,
    opened: Mat,
    labels: Mat,
    stats: Mat,
    centroids: Mat,
    part: Mat,
    eroded: Mat,
    part_labels: Mat,
    part_stats: Mat,
    part_centroids: Mat,
    kernel: Mat,
    /// Blobs that passed the shape test, before the scale test.
    shaped: Vec<Blob>,
    pub scale: Option<Scale>,
    /// Minimum player height in working pixels, whatever the scale.
    min_height_px: f32,
}

/// A region this much wider than a player of its height is several players side by side.
const SINGLE_MAX_ASPECT: f32 = 0.75;

impl PlayerFinder {
    pub fn new(min_height_px: f32) -> opencv::Result<Self> {
        Ok(Self {
            candidates: Mat::default(),
            opened: Mat::default(),
            labels: Mat::default(),
            stats: Mat::default(),
            centroids: Mat::default(),
            part: Mat::default(),
            eroded: Mat::default(),
            part_labels: Mat::default(),
            part_stats: Mat::default(),
            part_centroids: Mat::default(),
            kernel: imgproc::get_structuring_element(
                imgproc::MORPH_RECT,
                Size::new(3, 3),
                Point::new(-1, -1),
            )?,
            shaped: Vec::new(),
            scale: None,
            min_height_px,
        })
    }

    /// Forgets the scale (a cut to another camera).
    pub fn reset(&mut self) {
        self.scale = None;
    }

    /// Finds the players in `region` (the pitch region) where `pitch` (pitch colour) is not
    /// set, into `out` (cleared first). Returns the candidate mask, for the caller to keep
    /// optical flow off players.
    pub fn find(&mut self, region: &Mat, pitch: &Mat, out: &mut Vec<Blob>) -> opencv::Result<&Mat> {
        out.clear();
        core::bitwise_not(pitch, &mut self.opened, &core::no_array())?;
        core::bitwise_and(
            region,
            &self.opened,
            &mut self.candidates,
            &core::no_array(),
        )?;
        // An opening removes line markings a pixel or two wide and speckle.
        imgproc::morphology_ex(
            &self.candidates,
            &mut self.opened,
            imgproc::MORPH_OPEN,
            &self.kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT,
            imgproc::morphology_default_border_value()?,
        )?;
        let n = imgproc::connected_components_with_stats(
            &self.opened,
            &mut self.labels,
            &mut self.stats,
            &mut self.centroids,
            8,
            core::CV_32S,
        )?;
        self.shaped.clear();
        for label in 1..n {
            let rect = stat_rect(&self.stats, label)?;
            let area = *self.stats.at_2d::<i32>(label, imgproc::CC_STAT_AREA)? as f32;
            let (w, h) = (rect.width as f32, rect.height as f32);
            if h < self.min_height_px || area < 0.25 * w * h {
                continue;
            }
            if w / h > SINGLE_MAX_ASPECT {
                self.split(label, rect, &mut |b| out.push(b))?;
            } else if h / w <= 8.0 {
                out.push(to_blob(rect));
            }
        }
        self.shaped.extend_from_slice(out);
        self.apply_scale(out);
        Ok(&self.opened)
    }

    /// Splits a wide region by eroding it until it falls apart into parts of a player's
    /// shape, each grown back by the erosion; a region that does not fall apart is kept whole
    /// when it could be one player with arms out, and dropped otherwise (a line fragment).
    fn split(&mut self, label: i32, rect: Rect, push: &mut dyn FnMut(Blob)) -> opencv::Result<()> {
        let labels_roi = Mat::roi(&self.labels, rect)?;
        core::compare(
            &labels_roi,
            &Scalar::all(label as f64),
            &mut self.part,
            core::CMP_EQ,
        )?;
        for iterations in 1..=4 {
            imgproc::erode(
                &self.part,
                &mut self.eroded,
                &self.kernel,
                Point::new(-1, -1),
                iterations,
                core::BORDER_CONSTANT,
                imgproc::morphology_default_border_value()?,
            )?;
            let parts = imgproc::connected_components_with_stats(
                &self.eroded,
                &mut self.part_labels,
                &mut self.part_stats,
                &mut self.part_centroids,
                8,
                core::CV_32S,
            )?;
            let mut big = 0;
            for p in 1..parts {
                let r = stat_rect(&self.part_stats, p)?;
                if r.height as f32 >= self.min_height_px * 0.6 {
                    big += 1;
                }
            }
            if big >= 2 {
                let grow = iterations as f32;
                for p in 1..parts {
                    let r = stat_rect(&self.part_stats, p)?;
                    if (r.height as f32) < self.min_height_px * 0.6 {
                        continue;
                    }
                    let b = Blob {
                        x0: (rect.x as f32 + r.x as f32 - grow).max(rect.x as f32),
                        y0: (rect.y as f32 + r.y as f32 - grow).max(rect.y as f32),
                        x1: (rect.x as f32 + (r.x + r.width) as f32 + grow)
                            .min((rect.x + rect.width) as f32),
                        y1: (rect.y as f32 + (r.y + r.height) as f32 + grow)
                            .min((rect.y + rect.height) as f32),
                    };
                    push(b);
                }
                return Ok(());
            }
            if parts <= 1 {
                break;
            }
        }
        if (rect.width as f32) <= 1.6 * rect.height as f32 {
            push(to_blob(rect));
        }
        Ok(())
    }

    /// Keeps blobs whose height fits a player at their row, and refits the scale from them.
    fn apply_scale(&mut self, out: &mut Vec<Blob>) {
        if let Some(scale) = self.scale {
            out.retain(|b| {
                let expected = scale.height_at(b.y1).max(self.min_height_px);
                (0.5 * expected..=1.8 * expected).contains(&b.height())
            });
        }
        // Refit on the blobs that look most like single players.
        let singles = out.iter().filter(|b| {
            b.width() / b.height() <= SINGLE_MAX_ASPECT && b.width() / b.height() >= 0.2
        });
        let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for b in singles {
            let (x, y) = (b.y1 as f64, b.height() as f64);
            n += 1.0;
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
        }
        if n < 3.0 {
            return;
        }
        let var = sxx - sx * sx / n;
        let fitted = if var > 1.0 * n {
            let slope = (sxy - sx * sy / n) / var;
            Scale {
                slope: slope as f32,
                offset: ((sy - slope * sx) / n) as f32,
            }
        } else {
            // All at one row: a constant height.
            Scale {
                slope: 0.0,
                offset: (sy / n) as f32,
            }
        };
        // A negative slope (taller far away) is not a flat pitch: keep a constant height.
        let fitted = if fitted.slope < 0.0 {
            Scale {
                slope: 0.0,
                offset: (sy / n) as f32,
            }
        } else {
            fitted
        };
        self.scale = Some(match self.scale {
            None => fitted,
            Some(old) => Scale {
                slope: 0.8 * old.slope + 0.2 * fitted.slope,
                offset: 0.8 * old.offset + 0.2 * fitted.offset,
            },
        });
    }
}

fn stat_rect(stats: &Mat, label: i32) -> opencv::Result<Rect> {
    Ok(Rect::new(
        *stats.at_2d::<i32>(label, imgproc::CC_STAT_LEFT)?,
        *stats.at_2d::<i32>(label, imgproc::CC_STAT_TOP)?,
        *stats.at_2d::<i32>(label, imgproc::CC_STAT_WIDTH)?,
        *stats.at_2d::<i32>(label, imgproc::CC_STAT_HEIGHT)?,
    ))
}

fn to_blob(r: Rect) -> Blob {
    Blob {
        x0: r.x as f32,
        y0: r.y as f32,
        x1: (r.x + r.width) as f32,
        y1: (r.y + r.height) as f32,
    }
}
