//! Colour models as hue-saturation histograms, back-projected onto the frame: the pitch
//! model, learnt from the lower image at start and recursively updated from the pitch region
//! without players (so it follows lighting drift and a cut to another camera), and a fixed
//! skin-colour prior.

use opencv::core::{self, Mat, MatTrait, MatTraitConstManual, MatTraitManual, Scalar};

use crate::hist;
use crate::hs::{HsBins, Likelihoods};

/// Histogram bins: hue (OpenCV's 0..180) and saturation (0..256).
const HUE_BINS: i32 = crate::hs::HUE_BINS as i32;
const SAT_BINS: i32 = crate::hs::SAT_BINS as i32;

/// A hue-saturation histogram, kept normalised to a peak of 255 so that back-projection
/// gives a likelihood in grey levels.
#[derive(Debug)]
pub struct ColourModel {
    hist: Mat,
    /// The masked pixels' histogram.
    counts: Mat,
    /// Its dominant mode, peak 1 (by way of `kept` and the blur's passes, `rows_pass` and
    /// `blurred`), and the model blended with it (`blend`, `scaled`).
    fresh: Vec<f32>,
    kept: Vec<f32>,
    rows_pass: Vec<f32>,
    blurred: Vec<f32>,
    blend: Vec<f32>,
    scaled: Vec<f32>,
    learnt: bool,
    /// The mode's bins and the flood fill's stack, reused.
    keep: Vec<bool>,
    stack: Vec<(usize, usize)>,
}

impl ColourModel {
    pub fn new() -> Self {
        Self {
            hist: Mat::default(),
            counts: Mat::default(),
            fresh: Vec::new(),
            kept: Vec::new(),
            rows_pass: Vec::new(),
            blurred: Vec::new(),
            blend: Vec::new(),
            scaled: Vec::new(),
            learnt: false,
            keep: Vec::with_capacity((HUE_BINS * SAT_BINS) as usize),
            stack: Vec::with_capacity(8 * (HUE_BINS * SAT_BINS) as usize),
        }
    }

    /// A skin-colour prior: hue 0-25 degrees, saturation 0.2-0.68, a Gaussian bump (typical
    /// skin tones under daylight), independent of the clip.
    pub fn skin_prior() -> opencv::Result<Self> {
        let mut model = Self::new();
        let mut hist =
            Mat::new_rows_cols_with_default(HUE_BINS, SAT_BINS, core::CV_32FC1, Scalar::all(0.0))?;
        for h in 0..HUE_BINS {
            // Bin centre in degrees (OpenCV hue is degrees / 2).
            let hue_deg = (h as f32 + 0.5) * 360.0 / HUE_BINS as f32;
            for s in 0..SAT_BINS {
                let sat = (s as f32 + 0.5) / SAT_BINS as f32;
                let dh = (hue_deg - 14.0) / 9.0;
                let ds = (sat - 0.42) / 0.13;
                *hist.at_2d_mut::<f32>(h, s)? = 255.0 * (-(dh * dh + ds * ds) / 2.0).exp();
            }
        }
        model.hist = hist;
        model.learnt = true;
        Ok(model)
    }

    pub fn is_learnt(&self) -> bool {
        self.learnt
    }

    /// Forgets what was learnt.
    pub fn forget(&mut self) {
        self.learnt = false;
    }

    /// The fraction of the histogram's bins above a tenth of its peak: small for one colour
    /// (grass, even striped and noisy), large for a picture of many (a crowd).
    pub fn spread(&self) -> opencv::Result<f64> {
        let above = self
            .hist
            .data_typed::<f32>()?
            .iter()
            .filter(|&&v| v > 25.5)
            .count();
        Ok(above as f64 / (HUE_BINS * SAT_BINS) as f64)
    }

    /// The model's mean saturation, 0..1 (weighted by the histogram).
    pub fn mean_saturation(&self) -> opencv::Result<f64> {
        let (mut sum, mut weight) = (0.0f64, 0.0f64);
        for row in self
            .hist
            .data_typed::<f32>()?
            .chunks_exact(SAT_BINS as usize)
        {
            for (s, &w) in row.iter().enumerate() {
                let w = w as f64;
                sum += w * (s as f64 + 0.5) / SAT_BINS as f64;
                weight += w;
            }
        }
        Ok(if weight > 0.0 { sum / weight } else { 0.0 })
    }

    /// Histogram of `hsv` where `mask` is set, reduced to its dominant mode: the bins connected
    /// to the peak that hold at least `floor` of it. What is not connected to the peak (line
    /// markings, players, boards) is dropped. Leaves the result in `self.fresh`, peak 1.
    fn dominant_mode(
        &mut self,
        bins: &HsBins,
        hsv: &Mat,
        mask: &Mat,
        floor: f32,
    ) -> opencv::Result<bool> {
        bins.histogram(hsv, mask, &mut self.counts)?;
        let counts = self.counts.data_typed::<f32>()?;
        let Some((peak, at)) = hist::peak(counts).filter(|&(peak, _)| peak > 0.0) else {
            return Ok(false);
        };
        // Flood fill from the peak over bins above the floor.
        let (rows, cols) = (HUE_BINS as usize, SAT_BINS as usize);
        let keep = &mut self.keep;
        keep.clear();
        keep.resize(rows * cols, false);
        let stack = &mut self.stack;
        stack.clear();
        stack.push((at / cols, at % cols));
        let limit = peak * floor;
        while let Some((r, c)) = stack.pop() {
            if keep[r * cols + c] || counts[r * cols + c] < limit {
                continue;
            }
            keep[r * cols + c] = true;
            for (dr, dc) in [
                (-1i32, 0i32),
                (1, 0),
                (0, -1),
                (0, 1),
                (-1, -1),
                (1, 1),
                (-1, 1),
                (1, -1),
            ] {
                // Hue wraps around; saturation does not.
                let rr = (r as i32 + dr).rem_euclid(rows as i32) as usize;
                let cc = c as i32 + dc;
                if (0..cols as i32).contains(&cc) {
                    stack.push((rr, cc as usize));
                }
            }
        }
        let inv = 1.0 / peak;
        self.kept.clear();
        self.kept.extend(
            counts
                .iter()
                .zip(keep.iter())
                .map(|(&v, &kept)| if kept { v * inv } else { 0.0 }),
        );
        // A little blur lets the model accept neighbouring shades the sample did not show.
        hist::blur3(
            &self.kept,
            cols,
            0.6,
            &mut self.rows_pass,
            &mut self.blurred,
        );
        hist::scale_to_peak(&self.blurred, 1.0, &mut self.fresh);
        Ok(true)
    }

    /// The model made `values` (`HUE_BINS` x `SAT_BINS`, row-major) times `scale`, as
    /// `Mat::convert_to` to a float image scales them.
    fn set_hist(hist: &mut Mat, values: &[f32], scale: f32) -> opencv::Result<()> {
        crate::hs::ensure(hist, HUE_BINS, SAT_BINS, core::CV_32FC1)?;
        for (h, &v) in hist.data_typed_mut::<f32>()?.iter_mut().zip(values) {
            *h = v * scale;
        }
        Ok(())
    }

    /// Learns the model from scratch from the masked pixels.
    pub fn learn(&mut self, bins: &HsBins, hsv: &Mat, mask: &Mat) -> opencv::Result<bool> {
        if !self.dominant_mode(bins, hsv, mask, 0.03)? {
            return Ok(false);
        }
        Self::set_hist(&mut self.hist, &self.fresh, 255.0)?;
        self.learnt = true;
        Ok(true)
    }

    /// Blends in the masked pixels' histogram with weight `rate` (0..1).
    pub fn update(
        &mut self,
        bins: &HsBins,
        hsv: &Mat,
        mask: &Mat,
        rate: f64,
    ) -> opencv::Result<()> {
        if !self.learnt {
            self.learn(bins, hsv, mask)?;
            return Ok(());
        }
        if !self.dominant_mode(bins, hsv, mask, 0.03)? {
            return Ok(());
        }
        hist::add_weighted(
            self.hist.data_typed::<f32>()?,
            1.0 - rate,
            &self.fresh,
            255.0 * rate,
            &mut self.blend,
        );
        hist::scale_to_peak(&self.blend, 255.0, &mut self.scaled);
        Self::set_hist(&mut self.hist, &self.scaled, 1.0)
    }

    /// The model's likelihood of each hue-saturation bin, 0..255.
    pub fn likelihoods(&self) -> opencv::Result<Likelihoods> {
        Likelihoods::of_histogram(&self.hist)
    }

    /// Back-projects the model: each pixel's likelihood, 0..255.
    pub fn back_project(&self, bins: &HsBins, hsv: &Mat, out: &mut Mat) -> opencv::Result<()> {
        bins.back_project(hsv, &self.likelihoods()?, out)
    }
}

impl Default for ColourModel {
    fn default() -> Self {
        Self::new()
    }
}
