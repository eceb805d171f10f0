//! What a player looks like: colour histograms of the shirt and of the shorts, read from the
//! frame inside the player's box, with the grass left out. Two players of different teams who
//! cross keep their identities by their colours; two of the same team by their motion.
//!
//! The histogram has hue bins for coloured pixels and lightness bins for the others (white,
//! grey and black kits have no hue). It reads the frame where it lies (its bytes with a row
//! stride, as the shared-memory sample holds them: BGR, NV12 or UYVY).

use pitchcam_messages::{PixelFormat, bt601};

/// Hue bins of a colour histogram.
const HUE_BINS: usize = 12;
/// Lightness bins for pixels with too little saturation to have a hue.
const GREY_BINS: usize = 4;
/// Bins of one histogram.
pub const BINS: usize = HUE_BINS + GREY_BINS;

/// Saturation below which a pixel counts as grey (HSV saturation, 0..1).
const GREY_SATURATION: f32 = 0.25;
/// Pixels darker than this (HSV value, 0..1) count as black whatever their hue.
const DARK_VALUE: f32 = 0.12;

/// A normalised colour histogram (bins sum to 1, or all zero when no pixel counted).
pub type Histogram = [f32; BINS];

/// A player's colours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Appearance {
    pub shirt: Histogram,
    pub shorts: Histogram,
}

impl Appearance {
    /// How alike two appearances are, 0..1: the Bhattacharyya coefficient of the shirts and of
    /// the shorts, weighted 2:1 (the shirt is the larger, surer region). An empty histogram
    /// (a box too small to read) says nothing: 1.
    pub fn similarity(&self, other: &Appearance) -> f32 {
        let shirt = bhattacharyya(&self.shirt, &other.shirt);
        let shorts = bhattacharyya(&self.shorts, &other.shorts);
        (2.0 * shirt + shorts) / 3.0
    }

    /// Moves this appearance towards `other` by `rate` (0..1), keeping it normalised.
    pub fn blend(&mut self, other: &Appearance, rate: f32) {
        for (a, b) in [
            (&mut self.shirt, &other.shirt),
            (&mut self.shorts, &other.shorts),
        ] {
            if b.iter().sum::<f32>() <= 0.0 {
                continue;
            }
            if a.iter().sum::<f32>() <= 0.0 {
                *a = *b;
                continue;
            }
            for (x, y) in a.iter_mut().zip(b) {
                *x = (1.0 - rate) * *x + rate * y;
            }
        }
    }
}

/// The Bhattacharyya coefficient of two normalised histograms; 1 when either is empty.
pub fn bhattacharyya(a: &Histogram, b: &Histogram) -> f32 {
    if a.iter().sum::<f32>() <= 0.0 || b.iter().sum::<f32>() <= 0.0 {
        return 1.0;
    }
    a.iter()
        .zip(b)
        .map(|(x, y)| (x * y).sqrt())
        .sum::<f32>()
        .min(1.0)
}

/// A frame as it lies in memory, in its pixel format: each pixel read is made BGR where it
/// is read (only the players' boxes are), never the whole frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameImage<'a> {
    pub data: &'a [u8],
    pub width: usize,
    pub height: usize,
    pub stride_bytes: usize,
    pub format: PixelFormat,
}

/// What is grass: pixels of this hue range (degrees) and at least this saturation are left
/// out of a player's colours. The default is any green.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrassColour {
    pub hue_min_deg: f32,
    pub hue_max_deg: f32,
    pub min_saturation: f32,
}

impl Default for GrassColour {
    fn default() -> Self {
        Self {
            hue_min_deg: 65.0,
            hue_max_deg: 165.0,
            min_saturation: 0.2,
        }
    }
}

/// HSV of one BGR pixel: hue in degrees, saturation and value 0..1.
fn hsv(b: u8, g: u8, r: u8) -> (f32, f32, f32) {
    let (b, g, r) = (f32::from(b), f32::from(g), f32::from(r));
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let value = max / 255.0;
    let saturation = if max > 0.0 { delta / max } else { 0.0 };
    let hue = if delta <= 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / delta + 2.0)
    } else {
        60.0 * ((r - g) / delta + 4.0)
    };
    (hue, saturation, value)
}

impl<'a> FrameImage<'a> {
    /// The pixel at column `x`, row `y`, as BGR; `None` outside the data.
    fn pixel(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        let row = y * self.stride_bytes;
        match self.format {
            PixelFormat::Bgr8 => {
                let p = self.data.get(row + 3 * x..row + 3 * x + 3)?;
                Some([p[0], p[1], p[2]])
            }
            PixelFormat::Nv12 => {
                let luma = *self.data.get(row + x)?;
                let at = (self.height + y / 2) * self.stride_bytes + (x & !1);
                let uv = self.data.get(at..at + 2)?;
                Some(bt601::to_bgr(luma, uv[0], uv[1]))
            }
            PixelFormat::Uyvy => {
                let at = row + (x / 2) * 4;
                let q = self.data.get(at..at + 4)?;
                Some(bt601::to_bgr(q[1 + 2 * (x & 1)], q[0], q[2]))
            }
        }
    }

    /// The colours inside a player's box: the shirt from 15 % to 45 % of its height, the
    /// shorts from 47 % to 62 %, both over the middle half of its width (the arms and the
    /// grass at the sides left out). `None` for a box not inside the image or under 4 pixels
    /// high.
    pub fn appearance(&self, bbox: [f32; 4], grass: &GrassColour) -> Option<Appearance> {
        let [x0, y0, x1, y1] = bbox;
        let (w, h) = (x1 - x0, y1 - y0);
        if !(w.is_finite() && h.is_finite()) || h < 4.0 || w < 1.0 {
            return None;
        }
        let columns = (x0 + 0.25 * w, x0 + 0.75 * w);
        let shirt = self.histogram(columns, (y0 + 0.15 * h, y0 + 0.45 * h), grass);
        let shorts = self.histogram(columns, (y0 + 0.47 * h, y0 + 0.62 * h), grass);
        Some(Appearance { shirt, shorts })
    }

    /// Tightens a player's box to the pixels in it that are not grass: vision's regions come
    /// from a decimated mask and take in the player's shadow (darker grass), so they run
    /// wide and low. A row counts when it holds two such pixels (one in a box under 10
    /// pixels wide), a column when a sixth of the rows do, so that a pitch line across the
    /// box does not hold it open. The box only shrinks, and is returned as it was when
    /// too little of it is a player to tell.
    pub fn refine(&self, bbox: [f32; 4], grass: &GrassColour) -> [f32; 4] {
        let [bx0, by0, bx1, by1] = bbox;
        if !(bx0.is_finite() && by0.is_finite() && bx1.is_finite() && by1.is_finite()) {
            return bbox;
        }
        let clip = |v: f32, n: usize| (v.max(0.0) as usize).min(n);
        let (x0, x1) = (clip(bx0.floor(), self.width), clip(bx1.ceil(), self.width));
        let (y0, y1) = (
            clip(by0.floor(), self.height),
            clip(by1.ceil(), self.height),
        );
        let (w, h) = (x1.saturating_sub(x0), y1.saturating_sub(y0));
        if w < 2 || h < 4 || w > 256 || h > 512 {
            return bbox;
        }
        let mut columns = [0u16; 256];
        let mut rows = [0u16; 512];
        for y in y0..y1 {
            for x in x0..x1 {
                let Some(p) = self.pixel(x, y) else {
                    continue;
                };
                let (hue, saturation, _) = hsv(p[0], p[1], p[2]);
                if saturation >= grass.min_saturation
                    && (grass.hue_min_deg..grass.hue_max_deg).contains(&hue)
                {
                    continue;
                }
                columns[x - x0] += 1;
                rows[y - y0] += 1;
            }
        }
        let row_min = if w < 10 { 1 } else { 2 };
        let Some(top) = rows[..h].iter().position(|&c| c >= row_min) else {
            return bbox;
        };
        let bottom = rows[..h].iter().rposition(|&c| c >= row_min).unwrap_or(top);
        let tall = (bottom + 1 - top) as f32;
        let column_min = ((tall / 6.0).ceil() as u16).max(1);
        let Some(left) = columns[..w].iter().position(|&c| c >= column_min) else {
            return bbox;
        };
        let right = columns[..w]
            .iter()
            .rposition(|&c| c >= column_min)
            .unwrap_or(left);
        // Too little left to be a player: keep vision's box.
        if tall < 0.4 * h as f32 {
            return bbox;
        }
        [
            bx0.max((x0 + left) as f32),
            by0.max((y0 + top) as f32),
            bx1.min((x0 + right + 1) as f32),
            by1.min((y0 + bottom + 1) as f32),
        ]
    }

    fn histogram(
        &self,
        (x0, x1): (f32, f32),
        (y0, y1): (f32, f32),
        grass: &GrassColour,
    ) -> Histogram {
        let mut bins = [0f32; BINS];
        let clip = |v: f32, n: usize| (v.max(0.0) as usize).min(n);
        let (x0, x1) = (clip(x0.floor(), self.width), clip(x1.ceil(), self.width));
        let (y0, y1) = (clip(y0.floor(), self.height), clip(y1.ceil(), self.height));
        let mut count = 0u32;
        for y in y0..y1 {
            for x in x0..x1 {
                let Some(p) = self.pixel(x, y) else {
                    continue;
                };
                let (hue, saturation, value) = hsv(p[0], p[1], p[2]);
                if saturation >= grass.min_saturation
                    && (grass.hue_min_deg..grass.hue_max_deg).contains(&hue)
                {
                    continue;
                }
                let bin = if value < DARK_VALUE {
                    HUE_BINS
                } else if saturation < GREY_SATURATION {
                    HUE_BINS
                        + 1
                        + ((value - DARK_VALUE) / (1.0 - DARK_VALUE) * 3.0).min(2.0) as usize
                } else {
                    // Bins centred on red, yellow, green...: red does not straddle 0 deg.
                    (((hue + 15.0) / 360.0 * HUE_BINS as f32) as usize) % HUE_BINS
                };
                bins[bin] += 1.0;
                count += 1;
            }
        }
        if count > 0 {
            for b in &mut bins {
                *b /= count as f32;
            }
        }
        bins
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 40x40 grass image with one player: `shirt` over `shorts`, BGR.
    fn image(shirt: [u8; 3], shorts: [u8; 3]) -> (Vec<u8>, [f32; 4]) {
        let (w, h) = (40, 40);
        let mut data = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let colour = if (10..30).contains(&x) && (4..11).contains(&y) {
                    shirt
                } else if (10..30).contains(&x) && (11..18).contains(&y) {
                    shorts
                } else {
                    [40, 140, 50]
                };
                data[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&colour);
            }
        }
        (data, [10.0, 2.0, 30.0, 22.0])
    }

    fn read(data: &[u8], bbox: [f32; 4]) -> Appearance {
        FrameImage {
            data,
            width: 40,
            height: 40,
            stride_bytes: 120,
            format: PixelFormat::Bgr8,
        }
        .appearance(bbox, &GrassColour::default())
        .unwrap()
    }

    /// BGR bytes (`w` x `h`) as NV12 or UYVY, BT.601 limited range, chroma averaged over the
    /// pixels that share it.
    fn as_yuv(bgr: &[u8], w: usize, h: usize, format: PixelFormat) -> Vec<u8> {
        let yuv = |x: usize, y: usize| {
            let p = &bgr[(y * w + x) * 3..(y * w + x) * 3 + 3];
            let (b, g, r) = (f32::from(p[0]), f32::from(p[1]), f32::from(p[2]));
            [
                16.0 + 0.257 * r + 0.504 * g + 0.098 * b,
                128.0 - 0.148 * r - 0.291 * g + 0.439 * b,
                128.0 + 0.439 * r - 0.368 * g - 0.071 * b,
            ]
        };
        let byte = |v: f32| (v + 0.5).clamp(0.0, 255.0) as u8;
        let mut out = Vec::new();
        match format {
            PixelFormat::Nv12 => {
                out.extend(
                    (0..h)
                        .flat_map(|y| (0..w).map(move |x| (x, y)))
                        .map(|(x, y)| byte(yuv(x, y)[0])),
                );
                for y in (0..h).step_by(2) {
                    for x in (0..w).step_by(2) {
                        let four = [yuv(x, y), yuv(x + 1, y), yuv(x, y + 1), yuv(x + 1, y + 1)];
                        let mean = |k: usize| four.iter().map(|p| p[k]).sum::<f32>() / 4.0;
                        out.extend([byte(mean(1)), byte(mean(2))]);
                    }
                }
            }
            PixelFormat::Uyvy => {
                for y in 0..h {
                    for x in (0..w).step_by(2) {
                        let (a, b) = (yuv(x, y), yuv(x + 1, y));
                        out.extend([
                            byte((a[1] + b[1]) / 2.0),
                            byte(a[0]),
                            byte((a[2] + b[2]) / 2.0),
                            byte(b[0]),
                        ]);
                    }
                }
            }
            PixelFormat::Bgr8 => out.extend_from_slice(bgr),
        }
        out
    }

    #[test]
    fn a_player_in_nv12_or_uyvy_reads_as_in_bgr() {
        let (bgr, bbox) = image([30, 30, 200], [240, 240, 240]);
        let from = |format: PixelFormat| {
            let data = as_yuv(&bgr, 40, 40, format);
            let image = FrameImage {
                data: &data,
                width: 40,
                height: 40,
                stride_bytes: format.row_bytes(40),
                format,
            };
            let grass = GrassColour::default();
            (
                image.appearance(bbox, &grass).unwrap(),
                image.refine(bbox, &grass),
            )
        };
        let (want, want_box) = from(PixelFormat::Bgr8);
        for format in [PixelFormat::Nv12, PixelFormat::Uyvy] {
            let (got, got_box) = from(format);
            assert!(
                got.similarity(&want) > 0.95,
                "{format:?}: {}",
                got.similarity(&want)
            );
            for (a, b) in got_box.iter().zip(want_box) {
                assert!(
                    (a - b).abs() <= 1.0,
                    "{format:?}: {got_box:?} against {want_box:?}"
                );
            }
        }
        // The conversion itself: grass green stays green, white stays white.
        let [b, g, r] = bt601::to_bgr(105, 112, 100);
        assert!(g > b && g > r, "{:?}", [b, g, r]);
        assert_eq!(bt601::to_bgr(235, 128, 128), [255, 255, 255]);
    }

    #[test]
    fn kits_of_two_teams_are_told_apart_and_one_kit_matches_itself() {
        let (red, bbox) = image([30, 30, 200], [240, 240, 240]);
        let (blue, _) = image([190, 90, 20], [40, 30, 20]);
        let (red_again, _) = image([40, 35, 190], [230, 235, 235]);
        let (r, b, r2) = (read(&red, bbox), read(&blue, bbox), read(&red_again, bbox));
        assert!(r.similarity(&r2) > 0.95, "{}", r.similarity(&r2));
        assert!(r.similarity(&b) < 0.3, "{}", r.similarity(&b));
        // The grass around the player is left out: the red shirt is all red.
        assert!(r.shirt[0] > 0.99, "{:?}", r.shirt);
        // White shorts land in the brightest grey bin.
        assert!(r.shorts[BINS - 1] > 0.99, "{:?}", r.shorts);
    }

    #[test]
    fn a_box_is_tightened_to_the_player_and_his_shadow_left_out() {
        let (mut data, _) = image([30, 30, 200], [240, 240, 240]);
        // His shadow: the grass at half brightness, right of his feet.
        for y in 18..20 {
            for x in 20..36 {
                data[(y * 40 + x) * 3..(y * 40 + x) * 3 + 3].copy_from_slice(&[20, 70, 25]);
            }
        }
        let img = FrameImage {
            data: &data,
            width: 40,
            height: 40,
            stride_bytes: 120,
            format: PixelFormat::Bgr8,
        };
        // Vision's box: wide and low, shadow and all.
        let refined = img.refine([7.0, 2.0, 37.0, 21.0], &GrassColour::default());
        assert_eq!(refined, [10.0, 4.0, 30.0, 18.0]);
        // Grass only: the box stays as it was.
        assert_eq!(
            img.refine([0.0, 25.0, 30.0, 39.0], &GrassColour::default()),
            [0.0, 25.0, 30.0, 39.0]
        );
    }

    #[test]
    fn boxes_outside_the_image_or_too_small_say_nothing() {
        let (red, _) = image([30, 30, 200], [240, 240, 240]);
        let img = FrameImage {
            data: &red,
            width: 40,
            height: 40,
            stride_bytes: 120,
            format: PixelFormat::Bgr8,
        };
        assert!(
            img.appearance([0.0, 0.0, 5.0, 3.0], &GrassColour::default())
                .is_none()
        );
        let outside = img
            .appearance([100.0, 100.0, 120.0, 140.0], &GrassColour::default())
            .unwrap();
        assert_eq!(outside.shirt, [0.0; BINS]);
        assert_eq!(
            outside.similarity(&read(&red, [10.0, 2.0, 30.0, 22.0])),
            1.0
        );
    }
}
