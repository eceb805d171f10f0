//! A capture card's frames without the card (`raw:PATH`): raw frames loaded into memory once,
//! converted to the published BGR once (or, with `source.pixel_format = "source"`, kept in
//! the card's own NV12 or UYVY: a y4m's planar 4:2:0 is laid out as NV12 once, at load), and
//! delivered at the frame rate by the grabber's
//! clock (the card's), each stamped at its delivery as a card's DMA completion would be. A
//! pipeline is then measured without rendering or decoding on its cores: a frame costs the
//! grabber one copy into its shared-memory sample.
//!
//! Formats, by the file's extension:
//! - `.y4m`: YUV4MPEG2 with 4:2:0 or mono planes (its header gives the size and rate);
//!   interlaced (`It`, `Ib`) frames are split into their fields, each line-doubled ("bob")
//!   to a full frame at the field rate, top or bottom first as the header says: 1080i50
//!   becomes 50 progressive frames a second, each with half the vertical detail and its
//!   field's own time;
//! - `.uyvy` (8-bit 4:2:2, U Y0 V Y1), `.nv12` (a Y plane, then interleaved U and V at half
//!   size), `.bgr` (8-bit BGR): headerless, `source.width`, `source.height` and `source.fps`
//!   give their size and rate.
//!
//! The frames loop for as long as the run goes (`source.frames` limits it), as a card's input
//! never ends.

use std::ffi::c_void;
use std::path::{Path, PathBuf};

use opencv::core::{
    CV_8UC1, CV_8UC2, CV_8UC3, Mat, MatTraitConst, MatTraitConstManual, MatTraitManual,
};
use opencv::imgproc;
use pitchcam_messages::PixelFormat;
use pitchcam_runtime::config::FramePixels;

/// Why raw frames cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RawError {
    #[error("raw frames {path}: cannot read it: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("raw frames {path}: unknown format {extension:?}: expected .y4m, .uyvy, .nv12 or .bgr")]
    UnknownFormat { path: PathBuf, extension: String },
    #[error("raw frames {path}: {what} needs source.width, source.height and source.fps")]
    NoSize { path: PathBuf, what: &'static str },
    #[error(
        "raw frames {path}: {bytes} bytes is not a whole number of {width}x{height} {what} frames ({frame_bytes} bytes each)"
    )]
    NotWhole {
        path: PathBuf,
        bytes: usize,
        width: u32,
        height: u32,
        what: &'static str,
        frame_bytes: usize,
    },
    #[error("raw frames {path}: no frame in it")]
    Empty { path: PathBuf },
    #[error("raw frames {path}: not YUV4MPEG2: {reason}")]
    Y4m { path: PathBuf, reason: String },
    #[error(
        "raw frames {path}: the file is {width}x{height}, the configuration says {config_width}x{config_height}"
    )]
    SizeDiffers {
        path: PathBuf,
        width: u32,
        height: u32,
        config_width: u32,
        config_height: u32,
    },
    #[error(
        "raw frames {path}: interlaced frames are published as BGR only (their fields are line-doubled to full frames): set source.pixel_format = \"bgr\""
    )]
    InterlacedOwnFormat { path: PathBuf },
    #[error("raw frames {path}: OpenCV error converting them: {source}")]
    OpenCv {
        path: PathBuf,
        source: opencv::Error,
    },
}

/// The layout of a file's frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    /// Y, then U and V at half width and half height, planar (y4m's 4:2:0).
    I420,
    /// Y only.
    Mono,
    Uyvy,
    Nv12,
    Bgr,
}

impl Layout {
    fn name(self) -> &'static str {
        match self {
            Self::I420 => "4:2:0",
            Self::Mono => "mono",
            Self::Uyvy => "UYVY",
            Self::Nv12 => "NV12",
            Self::Bgr => "BGR",
        }
    }

    fn frame_bytes(self, w: usize, h: usize) -> usize {
        match self {
            Self::I420 | Self::Nv12 => w * h * 3 / 2,
            Self::Mono => w * h,
            Self::Uyvy => w * h * 2,
            Self::Bgr => w * h * 3,
        }
    }
}

/// Which field of an interlaced frame comes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldOrder {
    TopFirst,
    BottomFirst,
}

/// Frames in memory, in the format they are published in, ready to be delivered.
pub struct RawFrames {
    pub uri: String,
    /// Every frame's bytes, one after another, in `format`.
    frames: Vec<u8>,
    pub format: PixelFormat,
    pub count: u64,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// The file was interlaced: its frames were split into fields.
    pub fields: Option<FieldOrder>,
}

impl std::fmt::Debug for RawFrames {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawFrames")
            .field("uri", &self.uri)
            .field("count", &self.count)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("fps", &self.fps)
            .field("fields", &self.fields)
            .finish_non_exhaustive()
    }
}

/// The size and rate the configuration gives, where it gives them.
#[derive(Debug, Clone, Copy, Default)]
pub struct Given {
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub fps: Option<f64>,
}

impl RawFrames {
    /// Loads the file, its frames made BGR or (`pixels` [`FramePixels::Source`]) kept in
    /// their own format.
    pub fn open(path: &Path, given: Given, pixels: FramePixels) -> Result<Self, RawError> {
        let bytes = std::fs::read(path).map_err(|source| RawError::Read {
            path: path.to_owned(),
            source,
        })?;
        let extension = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let headerless = |layout: Layout| -> Result<_, RawError> {
            let (Some(w), Some(h), Some(fps)) = (given.width, given.height, given.fps) else {
                return Err(RawError::NoSize {
                    path: path.to_owned(),
                    what: layout.name(),
                });
            };
            let frame_bytes = layout.frame_bytes(w as usize, h as usize);
            if bytes.len() % frame_bytes != 0 {
                return Err(RawError::NotWhole {
                    path: path.to_owned(),
                    bytes: bytes.len(),
                    width: w,
                    height: h,
                    what: layout.name(),
                    frame_bytes,
                });
            }
            let frames: Vec<&[u8]> = bytes.chunks_exact(frame_bytes).collect();
            Ok((layout, w, h, fps, None, frames))
        };
        let (layout, width, height, fps, fields, frames) = match extension.as_str() {
            "y4m" => y4m(path, &bytes)?,
            "uyvy" => headerless(Layout::Uyvy)?,
            "nv12" => headerless(Layout::Nv12)?,
            "bgr" => headerless(Layout::Bgr)?,
            _ => {
                return Err(RawError::UnknownFormat {
                    path: path.to_owned(),
                    extension,
                });
            }
        };
        if frames.is_empty() {
            return Err(RawError::Empty {
                path: path.to_owned(),
            });
        }
        if let (Some(cw), Some(ch)) = (given.width, given.height)
            && (cw, ch) != (width, height)
        {
            return Err(RawError::SizeDiffers {
                path: path.to_owned(),
                width,
                height,
                config_width: cw,
                config_height: ch,
            });
        }
        let cv = |source| RawError::OpenCv {
            path: path.to_owned(),
            source,
        };
        let format = match (pixels, layout) {
            (FramePixels::Bgr, _) | (FramePixels::Source, Layout::Bgr) => PixelFormat::Bgr8,
            (FramePixels::Source, _) if fields.is_some() => {
                return Err(RawError::InterlacedOwnFormat {
                    path: path.to_owned(),
                });
            }
            (FramePixels::Source, Layout::Uyvy) => PixelFormat::Uyvy,
            (FramePixels::Source, Layout::Nv12 | Layout::I420 | Layout::Mono) => PixelFormat::Nv12,
        };
        let frame_out = format.frame_bytes(width as usize, height as usize);
        let per_frame = if fields.is_some() { 2 } else { 1 };
        let mut out = vec![0u8; frame_out * frames.len() * per_frame];
        let mut converted = Mat::default();
        for (i, frame) in frames.iter().enumerate() {
            let at = i * per_frame * frame_out;
            if format != PixelFormat::Bgr8 {
                as_nv12_or_uyvy(
                    layout,
                    frame,
                    width as usize,
                    height as usize,
                    &mut out[at..at + frame_out],
                );
                continue;
            }
            to_bgr(layout, frame, width, height, &mut converted).map_err(cv)?;
            let data = converted.data_bytes().map_err(cv)?;
            match fields {
                None => out[at..at + frame_out].copy_from_slice(data),
                Some(order) => {
                    let (first, second) = match order {
                        FieldOrder::TopFirst => (0, 1),
                        FieldOrder::BottomFirst => (1, 0),
                    };
                    let (a, b) = out[at..at + 2 * frame_out].split_at_mut(frame_out);
                    bob(data, width as usize, height as usize, first, a);
                    bob(data, width as usize, height as usize, second, b);
                }
            }
        }
        let count = (frames.len() * per_frame) as u64;
        // The configured rate is the card's, when given; a y4m's header says its own.
        let fps = given.fps.unwrap_or(fps);
        tracing::info!(
            path = %path.display(),
            format = layout.name(),
            published = format.name(),
            width,
            height,
            fps,
            frames = count,
            interlaced = fields.is_some(),
            memory_mb = (out.len() as f64 / 1e6).round(),
            "raw frames loaded"
        );
        Ok(Self {
            uri: format!("raw:{}", path.display()),
            frames: out,
            format,
            count,
            width,
            height,
            fps,
            fields,
        })
    }

    /// Delivers frame `sequence` (looping) into `dst`, the frame's sample in [`Self::format`]:
    /// one copy.
    pub fn produce(&self, sequence: u64, dst: &mut Mat) -> opencv::Result<()> {
        let n = self
            .format
            .frame_bytes(self.width as usize, self.height as usize);
        let at = (sequence % self.count) as usize * n;
        dst.data_bytes_mut()?
            .copy_from_slice(&self.frames[at..at + n]);
        Ok(())
    }
}

/// One field of `frame` (BGR, `w` x `h`), `parity` 0 for the top (even lines), 1 for the
/// bottom, each of its lines written twice into `out`.
fn bob(frame: &[u8], w: usize, h: usize, parity: usize, out: &mut [u8]) {
    let row = w * 3;
    for y in 0..h {
        // The field's line at or above y (the top line for the bottom field's first).
        let source = ((y & !1) + parity).min(h - 1);
        out[y * row..(y + 1) * row].copy_from_slice(&frame[source * row..(source + 1) * row]);
    }
}

/// Lays one frame of `layout` (not BGR) out in the format it is published in: UYVY as it is,
/// NV12 as it is, planar 4:2:0 with its U and V planes interleaved into NV12's, mono with
/// neutral chroma (128).
fn as_nv12_or_uyvy(layout: Layout, frame: &[u8], w: usize, h: usize, out: &mut [u8]) {
    match layout {
        Layout::Uyvy | Layout::Nv12 => out.copy_from_slice(frame),
        Layout::I420 => {
            let (luma, chroma) = frame.split_at(w * h);
            let (u, v) = chroma.split_at(w * h / 4);
            let (out_luma, out_uv) = out.split_at_mut(w * h);
            out_luma.copy_from_slice(luma);
            for ((pair, u), v) in out_uv.chunks_exact_mut(2).zip(u).zip(v) {
                pair[0] = *u;
                pair[1] = *v;
            }
        }
        Layout::Mono => {
            let (out_luma, out_uv) = out.split_at_mut(w * h);
            out_luma.copy_from_slice(&frame[..w * h]);
            out_uv.fill(128);
        }
        Layout::Bgr => unreachable!("BGR frames are published as BGR"),
    }
}

/// Converts one frame of `layout` to BGR into `out`.
fn to_bgr(layout: Layout, frame: &[u8], w: u32, h: u32, out: &mut Mat) -> opencv::Result<()> {
    let (w, h) = (w as i32, h as i32);
    let (rows, cols, typ, step, code) = match layout {
        Layout::I420 => (h * 3 / 2, w, CV_8UC1, w, Some(imgproc::COLOR_YUV2BGR_I420)),
        Layout::Nv12 => (h * 3 / 2, w, CV_8UC1, w, Some(imgproc::COLOR_YUV2BGR_NV12)),
        Layout::Mono => (h, w, CV_8UC1, w, Some(imgproc::COLOR_GRAY2BGR)),
        Layout::Uyvy => (h, w, CV_8UC2, 2 * w, Some(imgproc::COLOR_YUV2BGR_UYVY)),
        Layout::Bgr => (h, w, CV_8UC3, 3 * w, None),
    };
    // SAFETY: a header over `frame`'s bytes (exactly `rows` x `step`, checked by the callers'
    // frame size), which OpenCV only reads here; it does not outlive this call.
    let input = unsafe {
        Mat::new_rows_cols_with_data_unsafe(
            rows,
            cols,
            typ,
            frame.as_ptr().cast_mut().cast::<c_void>(),
            step as usize,
        )
    }?;
    match code {
        Some(code) => imgproc::cvt_color(&input, out, code, 0),
        None => input.copy_to(out),
    }
}

type Parsed<'a> = (Layout, u32, u32, f64, Option<FieldOrder>, Vec<&'a [u8]>);

/// A YUV4MPEG2 file's layout, size, rate, field order and frames.
fn y4m<'a>(path: &Path, bytes: &'a [u8]) -> Result<Parsed<'a>, RawError> {
    let bad = |reason: String| RawError::Y4m {
        path: path.to_owned(),
        reason,
    };
    if !bytes.starts_with(b"YUV4MPEG2") {
        return Err(bad("it does not start with YUV4MPEG2".into()));
    }
    let end = bytes
        .iter()
        .position(|b| *b == b'\n')
        .ok_or_else(|| bad("no header line".into()))?;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| bad("a header that is not text".into()))?;
    let mut words = header.split(' ');
    words.next();
    let (mut w, mut h, mut fps, mut layout, mut fields) = (None, None, None, Layout::I420, None);
    for word in words.filter(|w| !w.is_empty()) {
        let (tag, value) = word.split_at(1);
        match tag {
            "W" => w = value.parse::<u32>().ok(),
            "H" => h = value.parse::<u32>().ok(),
            "F" => {
                fps = value
                    .split_once(':')
                    .and_then(|(n, d)| Some((n.parse::<f64>().ok()?, d.parse::<f64>().ok()?)))
                    .filter(|(n, d)| *n > 0.0 && *d > 0.0)
                    .map(|(n, d)| n / d);
            }
            "C" => {
                layout = match value {
                    "420jpeg" | "420paldv" | "420mpeg2" | "420" => Layout::I420,
                    "mono" => Layout::Mono,
                    other => {
                        return Err(bad(format!(
                            "colour space C{other}: only 4:2:0 and mono are read (convert with ffmpeg -pix_fmt yuv420p)"
                        )));
                    }
                };
            }
            "I" => {
                fields = match value {
                    "p" | "?" => None,
                    "t" => Some(FieldOrder::TopFirst),
                    "b" => Some(FieldOrder::BottomFirst),
                    other => {
                        return Err(bad(format!(
                            "interlacing I{other}: mixed field orders are not read"
                        )));
                    }
                };
            }
            _ => {}
        }
    }
    let (Some(w), Some(h)) = (w, h) else {
        return Err(bad("no W and H in the header".into()));
    };
    if w == 0 || h == 0 || w % 2 != 0 || h % 2 != 0 || w > 8192 || h > 8192 {
        return Err(bad(format!(
            "a frame size of {w}x{h} (even, 2..=8192, expected)"
        )));
    }
    let fps = fps.ok_or_else(|| bad("no frame rate F in the header".into()))?;
    let frame_bytes = layout.frame_bytes(w as usize, h as usize);
    let mut frames = Vec::new();
    let mut at = end + 1;
    while at < bytes.len() {
        let line_end = bytes[at..]
            .iter()
            .position(|b| *b == b'\n')
            .map(|p| at + p)
            .ok_or_else(|| bad(format!("frame {}: no FRAME line", frames.len())))?;
        if !bytes[at..line_end].starts_with(b"FRAME") {
            return Err(bad(format!("frame {}: no FRAME line", frames.len())));
        }
        let data = line_end + 1;
        if data + frame_bytes > bytes.len() {
            return Err(bad(format!(
                "frame {} is cut short ({} of {frame_bytes} bytes)",
                frames.len(),
                bytes.len() - data
            )));
        }
        frames.push(&bytes[data..data + frame_bytes]);
        at = data + frame_bytes;
    }
    // Two fields a frame: the rate delivered is the field rate.
    let fps = if fields.is_some() { 2.0 * fps } else { fps };
    Ok((layout, w, h, fps, fields, frames))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    fn tmp(test: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pitchcam-raw-{test}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn given(w: u32, h: u32, fps: f64) -> Given {
        Given {
            width: Some(w),
            height: Some(h),
            fps: Some(fps),
        }
    }

    /// A BGR frame delivered is the bytes of the file's frame, looping.
    #[test]
    fn bgr_frames_are_delivered_as_they_lie_and_loop() {
        let d = tmp("bgr");
        let (w, h) = (8u32, 4u32);
        let n = (w * h * 3) as usize;
        let bytes: Vec<u8> = (0..3 * n).map(|i| (i / n * 50 + i % 7) as u8).collect();
        let raw = RawFrames::open(
            &write(&d, "a.bgr", &bytes),
            given(w, h, 50.0),
            FramePixels::Bgr,
        )
        .unwrap();
        assert_eq!((raw.count, raw.fps), (3, 50.0));
        let mut dst = Mat::new_rows_cols_with_default(4, 8, CV_8UC3, 0.into()).unwrap();
        for sequence in [0u64, 2, 4] {
            raw.produce(sequence, &mut dst).unwrap();
            let k = (sequence % 3) as usize;
            assert_eq!(dst.data_bytes().unwrap(), &bytes[k * n..(k + 1) * n]);
        }
    }

    /// UYVY and NV12 of one grey-green colour come out as the same BGR, within rounding.
    #[test]
    fn uyvy_and_nv12_convert_to_the_same_colour() {
        let d = tmp("yuv");
        let (w, h) = (16u32, 8u32);
        let (y, u, v) = (120u8, 100u8, 90u8);
        let uyvy: Vec<u8> = (0..w * h / 2).flat_map(|_| [u, y, v, y]).collect();
        let mut nv12 = vec![y; (w * h) as usize];
        nv12.extend((0..w * h / 4).flat_map(|_| [u, v]));
        let a = RawFrames::open(
            &write(&d, "a.uyvy", &uyvy),
            given(w, h, 25.0),
            FramePixels::Bgr,
        )
        .unwrap();
        let b = RawFrames::open(
            &write(&d, "a.nv12", &nv12),
            given(w, h, 25.0),
            FramePixels::Bgr,
        )
        .unwrap();
        let mut da = Mat::new_rows_cols_with_default(8, 16, CV_8UC3, 0.into()).unwrap();
        let mut db = da.clone();
        a.produce(0, &mut da).unwrap();
        b.produce(0, &mut db).unwrap();
        let (pa, pb) = (da.data_bytes().unwrap(), db.data_bytes().unwrap());
        for (x, z) in pa.iter().zip(pb) {
            assert!(x.abs_diff(*z) <= 2, "{:?} against {:?}", &pa[..3], &pb[..3]);
        }
        // Green above blue and red: V and U below 128.
        assert!(pa[1] > pa[0] && pa[1] > pa[2], "{:?}", &pa[..3]);
    }

    /// Kept in their own format, NV12 and UYVY frames are delivered as they lie, a y4m's
    /// 4:2:0 as the same frame in NV12, a mono y4m with neutral chroma; interlaced ones are
    /// refused, naming the setting.
    #[test]
    fn own_format_frames_are_delivered_as_they_lie() {
        let d = tmp("own");
        let (w, h) = (8u32, 4u32);
        let luma: Vec<u8> = (0..w * h).map(|i| (i * 3) as u8).collect();
        let (u, v): (Vec<u8>, Vec<u8>) = (0..w * h / 4).map(|i| (i as u8, 200 - i as u8)).unzip();
        let mut nv12 = luma.clone();
        nv12.extend(u.iter().zip(&v).flat_map(|(a, b)| [*a, *b]));
        let uyvy: Vec<u8> = (0..w * h * 2).map(|i| (i * 7) as u8).collect();
        let mut i420 = luma.clone();
        i420.extend(&u);
        i420.extend(&v);
        let y4m_420 = {
            let mut out =
                format!("YUV4MPEG2 W{w} H{h} F25:1 Ip A1:1 C420jpeg\nFRAME\n").into_bytes();
            out.extend(&i420);
            out
        };
        let mut mono_nv12 = luma.clone();
        mono_nv12.extend(std::iter::repeat_n(128u8, (w * h / 2) as usize));
        for (name, bytes, format, want) in [
            ("a.nv12", &nv12, PixelFormat::Nv12, &nv12),
            ("a.uyvy", &uyvy, PixelFormat::Uyvy, &uyvy),
            ("c.y4m", &y4m_420, PixelFormat::Nv12, &nv12),
            (
                "m.y4m",
                &y4m_file(w, h, "p", std::slice::from_ref(&luma)),
                PixelFormat::Nv12,
                &mono_nv12,
            ),
        ] {
            let given = if name.ends_with("y4m") {
                Given::default()
            } else {
                given(w, h, 25.0)
            };
            let raw = RawFrames::open(&write(&d, name, bytes), given, FramePixels::Source).unwrap();
            assert_eq!(raw.format, format, "{name}");
            let rows = format.rows(h as usize) as i32;
            let typ = pitchcam_messages::mat_type(format);
            let mut dst = Mat::new_rows_cols_with_default(rows, w as i32, typ, 0.into()).unwrap();
            raw.produce(0, &mut dst).unwrap();
            assert_eq!(dst.data_bytes().unwrap(), &want[..], "{name}");
        }
        // BGR stays BGR.
        let bgr = vec![9u8; (w * h * 3) as usize];
        let raw = RawFrames::open(
            &write(&d, "a.bgr", &bgr),
            given(w, h, 25.0),
            FramePixels::Source,
        )
        .unwrap();
        assert_eq!(raw.format, PixelFormat::Bgr8);
        let interlaced = write(
            &d,
            "i.y4m",
            &y4m_file(w, h, "t", std::slice::from_ref(&luma)),
        );
        let err = RawFrames::open(&interlaced, Given::default(), FramePixels::Source)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("interlaced") && err.contains("source.pixel_format"),
            "{err}"
        );
    }

    fn y4m_file(w: u32, h: u32, interlace: &str, frames: &[Vec<u8>]) -> Vec<u8> {
        let mut out = format!("YUV4MPEG2 W{w} H{h} F25:1 I{interlace} A1:1 Cmono\n").into_bytes();
        for f in frames {
            out.extend_from_slice(b"FRAME\n");
            out.extend_from_slice(f);
        }
        out
    }

    /// An interlaced frame becomes its two fields, each line-doubled, at twice the rate, in
    /// the header's field order.
    #[test]
    fn interlaced_frames_become_their_fields_at_the_field_rate() {
        let d = tmp("fields");
        let (w, h) = (4u32, 6u32);
        // Even (top-field) lines 200, odd (bottom-field) lines 40.
        let frame: Vec<u8> = (0..h)
            .flat_map(|y| std::iter::repeat_n(if y % 2 == 0 { 200 } else { 40 }, w as usize))
            .collect();
        for (order, first, second) in [("t", 200u8, 40u8), ("b", 40, 200)] {
            let p = write(
                &d,
                &format!("i{order}.y4m"),
                &y4m_file(w, h, order, std::slice::from_ref(&frame)),
            );
            let raw = RawFrames::open(&p, Given::default(), FramePixels::Bgr).unwrap();
            assert_eq!((raw.count, raw.fps), (2, 50.0), "{order}");
            let mut dst = Mat::new_rows_cols_with_default(6, 4, CV_8UC3, 0.into()).unwrap();
            for (sequence, level) in [(0, first), (1, second)] {
                raw.produce(sequence, &mut dst).unwrap();
                assert!(
                    dst.data_bytes().unwrap().iter().all(|b| *b == level),
                    "I{order}, field {sequence}: {:?}",
                    dst.data_bytes().unwrap()
                );
            }
        }
        let progressive = write(&d, "p.y4m", &y4m_file(w, h, "p", &[frame.clone(), frame]));
        let raw = RawFrames::open(&progressive, Given::default(), FramePixels::Bgr).unwrap();
        assert_eq!((raw.count, raw.fps), (2, 25.0));
    }

    /// Bad files are named with what is wrong, and nothing is delivered from them.
    #[test]
    fn bad_raw_files_are_refused_naming_the_problem() {
        let d = tmp("bad");
        let f = vec![0u8; 4 * 6];
        for (name, bytes, want) in [
            ("a.mp4", vec![0u8; 10], "unknown format"),
            ("short.uyvy", vec![0u8; 100], "not a whole number"),
            ("empty.bgr", vec![], "no frame"),
            (
                "x.y4m",
                b"RIFF....".to_vec(),
                "does not start with YUV4MPEG2",
            ),
            (
                "c444.y4m",
                b"YUV4MPEG2 W4 H6 F25:1 C444\nFRAME\n".to_vec(),
                "only 4:2:0 and mono",
            ),
            (
                "cut.y4m",
                {
                    let mut v = y4m_file(4, 6, "p", std::slice::from_ref(&f));
                    v.truncate(v.len() - 3);
                    v
                },
                "cut short",
            ),
        ] {
            let p = write(&d, name, &bytes);
            let err = RawFrames::open(&p, given(16, 8, 25.0), FramePixels::Bgr)
                .unwrap_err()
                .to_string();
            assert!(err.contains(want) && err.contains(name), "{name}: {err}");
        }
        let p = write(&d, "nosize.nv12", &[0u8; 192]);
        let err = RawFrames::open(&p, Given::default(), FramePixels::Bgr)
            .unwrap_err()
            .to_string();
        assert!(err.contains("needs source.width"), "{err}");
        let p = write(&d, "other.y4m", &y4m_file(4, 6, "p", &[f]));
        let err = RawFrames::open(&p, given(16, 8, 25.0), FramePixels::Bgr)
            .unwrap_err()
            .to_string();
        assert!(err.contains("4x6") && err.contains("16x8"), "{err}");
    }
}
