//! A video file decoded by FFmpeg driven from here, each picture converted (and scaled, when
//! the published size is not the video's) by swscale straight into the loaned sample: the
//! frame's one write. OpenCV's FFmpeg backend converts into a buffer of its own and copies
//! that into ours (`CvCapture_FFMPEG_proxy::retrieveFrame`), a copy the grabber cannot see;
//! this path has none. It decodes as that backend does (libavcodec with a thread per core)
//! and converts as it does (swscale, bicubic, to BGR), so the frames are the same. With
//! `source.pixel_format = "source"` a 4:2:0 file is published as NV12 instead, its planes
//! laid out by swscale into the sample with no colour conversion (a full-range file's
//! levels brought to the limited range NV12 is read in).

use std::ffi::c_int;

use ffmpeg::format::Pixel;
use ffmpeg::software::scaling;
use ffmpeg_next as ffmpeg;
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, MatTraitManual};
use pitchcam_messages::PixelFormat;
use pitchcam_runtime::config::{FramePixels, SourceConfig};

use crate::source::{SourceError, ended_early, file_frame};

/// A file, decoded straight into the frame.
pub struct DirectVideo {
    pub uri: String,
    input: ffmpeg::format::context::Input,
    stream: usize,
    decoder: ffmpeg::decoder::Video,
    /// Made for the first picture's size and format, once it is decoded.
    scaler: Option<scaling::Context>,
    /// The picture decoded last; `pending` when it is not delivered yet.
    picture: ffmpeg::frame::Video,
    pending: bool,
    /// The decoder has been told the file ended.
    draining: bool,
    native: (u32, u32),
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// BGR, or NV12 for a 4:2:0 file published as it lies.
    pub format: PixelFormat,
    loop_video: bool,
    /// The frame count the container declares, else its duration times the rate (as
    /// OpenCV's backend counts; 0 when neither is known).
    declared_frames: u64,
    /// Frames delivered so far (the file's position).
    position: u64,
    /// The stream's time base, seconds, and its first presentation time.
    time_base: f64,
    start_pts: i64,
}

impl std::fmt::Debug for DirectVideo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DirectVideo")
            .field("uri", &self.uri)
            .field("native", &self.native)
            .field("published", &(self.width, self.height))
            .field("fps", &self.fps)
            .field("position", &self.position)
            .finish_non_exhaustive()
    }
}

/// Read errors in a row, not a damaged packet, before the file is given up.
const MAX_READ_ERRORS: u32 = 16;
/// Damaged packets in a row before the file is given up (a truncated file's every sample
/// past its end is one, until the demuxer reaches the last).
const MAX_DAMAGED_IN_A_ROW: u32 = 100_000;

fn failed(uri: &str, what: &str, e: ffmpeg::Error) -> SourceError {
    SourceError::Decode {
        uri: uri.to_owned(),
        reason: format!("{what}: {e}"),
    }
}

/// `result`, or a damaged picture skipped (counted in `damaged`, up to
/// [`MAX_DAMAGED_IN_A_ROW`]).
fn skip_damaged(
    uri: &str,
    damaged: &mut u32,
    result: Result<(), ffmpeg::Error>,
    what: &str,
) -> Result<(), SourceError> {
    match result {
        Ok(()) => Ok(()),
        Err(ffmpeg::Error::InvalidData) if *damaged < MAX_DAMAGED_IN_A_ROW => {
            *damaged += 1;
            tracing::debug!(uri, "a damaged picture skipped");
            Ok(())
        }
        Err(e) => Err(failed(uri, what, e)),
    }
}

/// A file that cannot be opened: starting the grabber again would not help.
fn unopenable(uri: &str, what: &str, e: ffmpeg::Error) -> SourceError {
    SourceError::CannotOpenDirect {
        uri: uri.to_owned(),
        reason: format!("{what} ({e})"),
    }
}

impl DirectVideo {
    /// Opens `path` and decodes its first picture (a corrupt file fails here, named).
    pub fn open(path: &str, config: &SourceConfig) -> Result<Self, SourceError> {
        let uri = path.to_owned();
        ffmpeg::init().map_err(|e| unopenable(&uri, "FFmpeg would not start", e))?;
        // FFmpeg's own log would go to stderr past tracing: its failures come back as errors,
        // each named with the file.
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Quiet);
        let input = ffmpeg::format::input(&path)
            .map_err(|e| unopenable(&uri, "not a video, or a container it lacks", e))?;
        let video = input
            .streams()
            .best(ffmpeg::media::Type::Video)
            .ok_or_else(|| SourceError::NoFrame { uri: uri.clone() })?;
        let stream = video.index();
        let time_base = f64::from(video.time_base());
        let start_pts = match video.start_time() {
            t if t == ffmpeg::ffi::AV_NOPTS_VALUE => 0,
            t => t,
        };
        // The average rate, else the stream's base rate (as OpenCV's backend reports it).
        let usable = |r: f64| (r.is_finite() && r > 0.0 && r <= 1000.0).then_some(r);
        let stream_rate =
            usable(f64::from(video.avg_frame_rate())).or_else(|| usable(f64::from(video.rate())));
        let fps = config.fps.or(stream_rate).unwrap_or(25.0);
        let declared_frames = match video.frames() {
            n if n > 0 => n as u64,
            _ if video.duration() > 0 && time_base > 0.0 => {
                (video.duration() as f64 * time_base * fps).round() as u64
            }
            _ => 0,
        };
        let mut context = ffmpeg::codec::context::Context::from_parameters(video.parameters())
            .map_err(|e| unopenable(&uri, "no decoder for its codec", e))?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        context.set_threading(ffmpeg::threading::Config {
            kind: ffmpeg::threading::Type::Frame,
            count: threads,
            ..Default::default()
        });
        let decoder = context
            .decoder()
            .video()
            .map_err(|e| unopenable(&uri, "its decoder would not open", e))?;
        let mut this = Self {
            uri,
            input,
            stream,
            decoder,
            scaler: None,
            picture: ffmpeg::frame::Video::empty(),
            pending: false,
            draining: false,
            native: (0, 0),
            width: 0,
            height: 0,
            fps,
            format: PixelFormat::Bgr8,
            loop_video: config.loop_video,
            declared_frames,
            position: 0,
            time_base,
            start_pts,
        };
        if !this.decode_next()? {
            return Err(SourceError::NoFrame { uri: this.uri });
        }
        this.pending = true;
        let native = (this.picture.width(), this.picture.height());
        if native.0 == 0 || native.1 == 0 {
            return Err(SourceError::NoSize {
                uri: this.uri,
                width: native.0 as f64,
                height: native.1 as f64,
            });
        }
        this.native = native;
        (this.width, this.height) = match (config.width, config.height) {
            (Some(w), Some(h)) => (w, h),
            _ => native,
        };
        // Bicubic as OpenCV's backend asks (at the same size swscale converts by its
        // unscaled path whatever the flags: the same bytes, by test); area averaging with the
        // chroma interpolated at full width when the size changes, nearest to OpenCV's path,
        // which converts and then scales with INTER_AREA (0.7 levels apart on average on a
        // test pattern; without the full-width chroma 3.2, bicubic 4.0).
        let (format, out) = match config.pixel_format {
            FramePixels::Bgr => (PixelFormat::Bgr8, Pixel::BGR24),
            FramePixels::Source => {
                let decoded = this.picture.format();
                if !matches!(decoded, Pixel::YUV420P | Pixel::YUVJ420P | Pixel::NV12) {
                    return Err(SourceError::CannotOpenDirect {
                        uri: this.uri,
                        reason: format!(
                            "its pictures are {decoded:?}, not 4:2:0, so they cannot be published as NV12 (source.pixel_format = \"source\"): use \"bgr\""
                        ),
                    });
                }
                if !PixelFormat::Nv12.fits(this.width, this.height) {
                    return Err(SourceError::CannotOpenDirect {
                        uri: this.uri,
                        reason: format!(
                            "NV12 needs even sides, and the frames would be {}x{}",
                            this.width, this.height
                        ),
                    });
                }
                (PixelFormat::Nv12, Pixel::NV12)
            }
        };
        this.format = format;
        let flags = if (this.width, this.height) == native {
            scaling::Flags::BICUBIC
        } else {
            scaling::Flags::AREA | scaling::Flags::FULL_CHR_H_INT
        };
        this.scaler = Some(
            scaling::Context::get(
                this.picture.format(),
                native.0,
                native.1,
                out,
                this.width,
                this.height,
                flags,
            )
            .map_err(|e| unopenable(&this.uri, "swscale cannot convert its pictures", e))?,
        );
        Ok(this)
    }

    /// Decodes the next picture into `picture`; false at the file's end.
    fn decode_next(&mut self) -> Result<bool, SourceError> {
        // A damaged picture is skipped, as players do. The decoder's frame threads report
        // it late, from whichever call comes next: receiving, sending the next packet, or
        // the end (the packet is taken all the same).
        let mut damaged = 0u32;
        loop {
            match self.decoder.receive_frame(&mut self.picture) {
                Ok(()) => return Ok(true),
                Err(ffmpeg::Error::Eof) => return Ok(false),
                Err(ffmpeg::Error::Other { errno }) if errno == ffmpeg::util::error::EAGAIN => {}
                Err(e) => {
                    skip_damaged(&self.uri, &mut damaged, Err(e), "decoding")?;
                    continue;
                }
            }
            if self.draining {
                return Ok(false);
            }
            match self.next_packet()? {
                Some(packet) => skip_damaged(
                    &self.uri,
                    &mut damaged,
                    self.decoder.send_packet(&packet),
                    "decoding",
                )?,
                None => {
                    let sent = self.decoder.send_eof();
                    skip_damaged(&self.uri, &mut damaged, sent, "draining the decoder")?;
                    self.draining = true;
                }
            }
        }
    }

    /// The next packet of the video stream; `None` at the file's end. A damaged packet is
    /// skipped, as players do (the demuxer moves on to the next); any other read error (an
    /// I/O error, which the demuxer retries at the same place) fails after
    /// [`MAX_READ_ERRORS`] in a row instead of reading for ever, as ffmpeg-next's packet
    /// iterator would.
    fn next_packet(&mut self) -> Result<Option<ffmpeg::Packet>, SourceError> {
        let (mut damaged, mut failing) = (0u32, 0u32);
        loop {
            let mut packet = ffmpeg::Packet::empty();
            match packet.read(&mut self.input) {
                Ok(()) if packet.stream() == self.stream => return Ok(Some(packet)),
                Ok(()) => {}
                Err(ffmpeg::Error::Eof) => return Ok(None),
                Err(ffmpeg::Error::InvalidData) if damaged < MAX_DAMAGED_IN_A_ROW => {
                    damaged += 1;
                    tracing::debug!(uri = self.uri, "a damaged packet skipped");
                }
                Err(e) if e != ffmpeg::Error::InvalidData && failing < MAX_READ_ERRORS => {
                    failing += 1;
                    tracing::debug!(uri = self.uri, error = %e, "reading failed: trying again");
                }
                Err(e) => return Err(failed(&self.uri, "reading", e)),
            }
        }
    }

    /// The frame index of the picture decoded last, from its presentation time.
    fn picture_index(&self) -> Option<u64> {
        let pts = self.picture.timestamp().or(self.picture.pts())?;
        let secs = (pts - self.start_pts) as f64 * self.time_base;
        Some((secs * self.fps).round().max(0.0) as u64)
    }

    /// Goes back to the nearest key frame at or before frame `target` and decodes up to it.
    fn rewind_to(&mut self, target: u64) -> Result<(), SourceError> {
        // In AV_TIME_BASE units from the file's clock, which starts at the stream's start.
        let secs = self.start_pts as f64 * self.time_base + target as f64 / self.fps;
        let ts = (secs * f64::from(ffmpeg::ffi::AV_TIME_BASE)).round() as i64;
        self.input
            .seek(ts, ..ts)
            .map_err(|e| failed(&self.uri, &format!("seeking to frame {target}"), e))?;
        self.decoder.flush();
        self.draining = false;
        self.pending = false;
        loop {
            if !self.decode_next()? {
                return Err(SourceError::Truncated {
                    uri: self.uri.clone(),
                    frame: target,
                    declared: self.declared_frames,
                });
            }
            if self.picture_index().is_none_or(|i| i >= target) {
                break;
            }
        }
        self.pending = true;
        self.position = target;
        Ok(())
    }

    /// Makes `frame` the next one delivered (a restarted grabber carrying on).
    pub fn seek(&mut self, frame: u64) -> Result<(), SourceError> {
        if frame == 0 {
            return Ok(());
        }
        let target = file_frame(&self.uri, frame, self.loop_video, self.declared_frames)?;
        self.rewind_to(target)
    }

    /// Writes the next frame into `dst` (the frame's sample, of the published size, BGR);
    /// false when the file ended (and does not loop).
    pub fn produce(&mut self, sequence: u64, dst: &mut Mat) -> Result<bool, SourceError> {
        if !std::mem::take(&mut self.pending) && !self.decode_next()? {
            ended_early(&self.uri, self.position, self.declared_frames)?;
            if !self.loop_video {
                return Ok(false);
            }
            tracing::debug!(uri = self.uri, "looping to the start");
            self.rewind_to(0)?;
            self.pending = false;
        }
        self.convert_into(sequence, dst)?;
        self.position += 1;
        Ok(true)
    }

    /// swscale from the decoded picture into `dst`'s memory.
    fn convert_into(&mut self, sequence: u64, dst: &mut Mat) -> Result<(), SourceError> {
        let (w, h) = (self.picture.width(), self.picture.height());
        let Some(scaler) = self.scaler.as_mut() else {
            unreachable!("open makes the scaler before it returns");
        };
        if self.picture.format() != scaler.input().format {
            return Err(SourceError::Decode {
                uri: self.uri.clone(),
                reason: format!(
                    "frame {sequence} is in {:?}, the file started in {:?}",
                    self.picture.format(),
                    scaler.input().format
                ),
            });
        }
        if (w, h) != self.native {
            return Err(SourceError::SizeChanged {
                uri: self.uri.clone(),
                sequence,
                width: self.native.0 as i32,
                height: self.native.1 as i32,
                got_width: w as i32,
                got_height: h as i32,
            });
        }
        let (w_out, h_out) = (self.width as usize, self.height as usize);
        let step = self.format.row_bytes(w_out);
        let fits = dst.typ() == pitchcam_messages::mat_type(self.format)
            && dst.cols() as usize == w_out
            && dst.rows() as usize == self.format.rows(h_out)
            && dst.is_continuous()
            && dst
                .data_bytes()
                .is_ok_and(|b| b.len() == self.format.frame_bytes(w_out, h_out));
        if !fits {
            return Err(SourceError::SizeChanged {
                uri: self.uri.clone(),
                sequence,
                width: self.width as i32,
                height: self.height as i32,
                got_width: dst.cols(),
                got_height: dst.rows(),
            });
        }
        let out = dst
            .data_bytes_mut()
            .map_err(|source| SourceError::OpenCv {
                uri: self.uri.clone(),
                source,
            })?
            .as_mut_ptr();
        // BGR: one plane. NV12: the luma's rows, then the interleaved chroma's, each row the
        // width's bytes.
        let (chroma, chroma_step) = match self.format {
            PixelFormat::Nv12 => (out.wrapping_add(w_out * h_out), step as c_int),
            _ => (std::ptr::null_mut(), 0),
        };
        let planes: [*mut u8; 4] = [out, chroma, std::ptr::null_mut(), std::ptr::null_mut()];
        let strides: [c_int; 4] = [step as c_int, chroma_step, 0, 0];
        // SAFETY: the scaler was made for pictures of this size and format (both checked
        // above), reading the picture's own planes and strides; it writes `height` rows of
        // `step` bytes from `out` and, for NV12, `height / 2` rows of chroma from `chroma`,
        // `step * height` bytes on: all inside `dst`'s continuous `frame_bytes` (checked).
        let rows = unsafe {
            let picture = self.picture.as_ptr();
            ffmpeg::ffi::sws_scale(
                scaler.as_mut_ptr(),
                (*picture).data.as_ptr() as *const *const u8,
                (*picture).linesize.as_ptr(),
                0,
                h as c_int,
                planes.as_ptr(),
                strides.as_ptr(),
            )
        };
        if rows != self.height as c_int {
            return Err(SourceError::Decode {
                uri: self.uri.clone(),
                reason: format!(
                    "swscale wrote {rows} rows of frame {sequence}, not {}",
                    self.height
                ),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use opencv::core::{CV_8UC3, Scalar, Size};
    use opencv::imgproc;
    use opencv::prelude::{VideoCaptureTrait, VideoCaptureTraitConst};
    use opencv::videoio::{self, VideoCapture};
    use pitchcam_runtime::config::{Decoder, PipelineConfig};

    use super::*;

    const FRAMES: u64 = 50;

    /// An H.264 clip of 50 frames at 320x180, 25 fps, a key frame every 12.
    fn clip(dir: &Path) -> PathBuf {
        clip_of(dir, "yuv420p")
    }

    /// [`clip`] with its pictures in `pix_fmt`.
    fn clip_of(dir: &Path, pix_fmt: &str) -> PathBuf {
        let path = dir.join(format!("clip-{pix_fmt}.mp4"));
        ffmpeg(
            std::process::Command::new("ffmpeg")
                .args(["-loglevel", "error", "-f", "lavfi", "-i"])
                .arg("testsrc2=size=320x180:rate=25")
                .args([
                    "-frames:v",
                    &FRAMES.to_string(),
                    "-c:v",
                    "libx264",
                    "-g",
                    "12",
                ])
                .args(["-pix_fmt", pix_fmt, "-y"])
                .arg(&path),
        );
        path
    }

    /// Runs ffmpeg and returns what it wrote to stdout; its failure fails the test.
    fn ffmpeg(command: &mut std::process::Command) -> Vec<u8> {
        let out = command.output().expect("ffmpeg");
        assert!(
            out.status.success(),
            "ffmpeg: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        out.stdout
    }

    fn config(path: &Path, extra: &str) -> SourceConfig {
        let text = format!(
            "camera = \"direct\"\n[source]\nuri = \"file:{}\"\ndecoder = \"direct\"\n{extra}",
            path.display()
        );
        PipelineConfig::parse(&text, Path::new("test.toml"))
            .unwrap()
            .source
    }

    fn frame(w: u32, h: u32) -> Mat {
        Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0)).unwrap()
    }

    /// A 320x180 NV12 sample.
    fn nv12_frame() -> Mat {
        Mat::new_rows_cols_with_default(
            PixelFormat::Nv12.rows(180) as i32,
            320,
            pitchcam_messages::mat_type(PixelFormat::Nv12),
            Scalar::all(0.0),
        )
        .unwrap()
    }

    fn direct_frames(video: &mut DirectVideo, n: u64) -> Vec<Vec<u8>> {
        (0..n)
            .map(|i| {
                let mut f = frame(video.width, video.height);
                assert!(video.produce(i, &mut f).unwrap(), "frame {i}");
                f.data_bytes().unwrap().to_vec()
            })
            .collect()
    }

    fn opencv_frames(path: &Path, size: Option<(i32, i32)>) -> Vec<Vec<u8>> {
        let mut capture =
            VideoCapture::from_file(path.to_str().unwrap(), videoio::CAP_FFMPEG).unwrap();
        assert!(capture.is_opened().unwrap());
        let mut out = Vec::new();
        let mut picture = Mat::default();
        while capture.read(&mut picture).unwrap() {
            let bytes = match size {
                Some((w, h)) => {
                    let mut scaled = Mat::default();
                    imgproc::resize(
                        &picture,
                        &mut scaled,
                        Size::new(w, h),
                        0.0,
                        0.0,
                        imgproc::INTER_AREA,
                    )
                    .unwrap();
                    scaled.data_bytes().unwrap().to_vec()
                }
                None => picture.data_bytes().unwrap().to_vec(),
            };
            out.push(bytes);
        }
        out
    }

    fn differing(a: &[u8], b: &[u8]) -> usize {
        a.iter().zip(b).filter(|(x, y)| x != y).count()
    }

    #[test]
    fn the_frames_are_opencvs_to_the_byte() {
        let dir = tempfile::tempdir().unwrap();
        let path = clip(dir.path());
        let mut video = DirectVideo::open(&path.to_string_lossy(), &config(&path, "")).unwrap();
        assert_eq!((video.width, video.height, video.fps), (320, 180, 25.0));
        assert_eq!(video.declared_frames, FRAMES);
        let ours = direct_frames(&mut video, FRAMES);
        let mut past = frame(320, 180);
        assert!(
            !video.produce(FRAMES, &mut past).unwrap(),
            "the clip ends after its frames"
        );
        let theirs = opencv_frames(&path, None);
        assert_eq!(theirs.len() as u64, FRAMES);
        for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
            assert_eq!(differing(a, b), 0, "frame {i} differs from OpenCV's");
        }
        // Frames of a moving picture differ from one another: a decoder stuck on one fails.
        assert!(differing(&ours[0], &ours[1]) > 0);
    }

    #[test]
    fn a_seek_lands_on_the_frame_asked_for() {
        let dir = tempfile::tempdir().unwrap();
        let path = clip(dir.path());
        let source = config(&path, "");
        let mut video = DirectVideo::open(&path.to_string_lossy(), &source).unwrap();
        let all = direct_frames(&mut video, FRAMES);
        // Key frames at 0, 12, 24, 36, 48; the rest need the frames before them decoded.
        for target in [1u64, 11, 12, 13, 30, 47, 49] {
            let mut video = DirectVideo::open(&path.to_string_lossy(), &source).unwrap();
            video.seek(target).unwrap();
            let mut f = frame(320, 180);
            assert!(video.produce(target, &mut f).unwrap());
            assert_eq!(
                differing(f.data_bytes().unwrap(), &all[target as usize]),
                0,
                "seek to {target}"
            );
            assert!(video.produce(target + 1, &mut f).unwrap() || target + 1 == FRAMES);
        }
        let mut video = DirectVideo::open(&path.to_string_lossy(), &source).unwrap();
        let err = video.seek(FRAMES).unwrap_err().to_string();
        assert!(err.contains("truncated") && err.contains("50"), "{err}");
    }

    #[test]
    fn a_looping_file_starts_again_at_its_first_frame() {
        let dir = tempfile::tempdir().unwrap();
        let path = clip(dir.path());
        let mut video =
            DirectVideo::open(&path.to_string_lossy(), &config(&path, "loop = true\n")).unwrap();
        let twice = direct_frames(&mut video, 2 * FRAMES + 1);
        for i in 0..=FRAMES as usize {
            assert_eq!(
                differing(&twice[i], &twice[i + FRAMES as usize]),
                0,
                "frame {i} again"
            );
        }
        // A restarted grabber of a looping file carries on inside the loop.
        let mut video =
            DirectVideo::open(&path.to_string_lossy(), &config(&path, "loop = true\n")).unwrap();
        video.seek(FRAMES + 3).unwrap();
        let mut f = frame(320, 180);
        assert!(video.produce(FRAMES + 3, &mut f).unwrap());
        assert_eq!(differing(f.data_bytes().unwrap(), &twice[3]), 0);
    }

    #[test]
    fn a_scaled_frame_is_near_opencvs_area_scaling() {
        let dir = tempfile::tempdir().unwrap();
        let path = clip(dir.path());
        let mut video = DirectVideo::open(
            &path.to_string_lossy(),
            &config(&path, "width = 160\nheight = 90\n"),
        )
        .unwrap();
        assert_eq!((video.width, video.height), (160, 90));
        let ours = direct_frames(&mut video, FRAMES);
        let theirs = opencv_frames(&path, Some((160, 90)));
        for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
            let mean = a
                .iter()
                .zip(b)
                .map(|(x, y)| (*x as f64 - *y as f64).abs())
                .sum::<f64>()
                / a.len() as f64;
            assert!(
                mean < 1.0,
                "frame {i}: {mean:.2} levels from OpenCV's INTER_AREA on average"
            );
        }
    }

    #[test]
    fn a_frame_of_another_size_or_a_file_that_is_not_video_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = clip(dir.path());
        let mut video = DirectVideo::open(&path.to_string_lossy(), &config(&path, "")).unwrap();
        let mut small = frame(160, 90);
        let err = video.produce(0, &mut small).unwrap_err().to_string();
        assert!(err.contains("320x180") && err.contains("160x90"), "{err}");
        let junk = dir.path().join("junk.mp4");
        std::fs::write(&junk, b"not a video at all, only bytes").unwrap();
        let err = DirectVideo::open(&junk.to_string_lossy(), &config(&junk, ""))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("junk.mp4") && err.contains("FFmpeg refused it"),
            "{err}"
        );
        let refused = DirectVideo::open(&junk.to_string_lossy(), &config(&junk, "")).unwrap_err();
        assert!(
            refused.is_permanent(),
            "a file that is not video is not opened again"
        );
        assert_eq!(config(&path, "").decoder, Decoder::Direct);
    }

    /// The clip's pictures as ffmpeg itself lays them out in NV12.
    fn ffmpeg_nv12(path: &Path) -> Vec<u8> {
        ffmpeg(
            std::process::Command::new("ffmpeg")
                .args(["-loglevel", "error", "-i"])
                .arg(path)
                .args(["-f", "rawvideo", "-pix_fmt", "nv12", "-"]),
        )
    }

    #[test]
    fn a_4_2_0_file_is_published_as_nv12_as_ffmpeg_lays_it_out() {
        let dir = tempfile::tempdir().unwrap();
        let path = clip(dir.path());
        let source = config(&path, "pixel_format = \"source\"\n");
        let mut video = DirectVideo::open(&path.to_string_lossy(), &source).unwrap();
        assert_eq!(video.format, PixelFormat::Nv12);
        let theirs = ffmpeg_nv12(&path);
        let n = PixelFormat::Nv12.frame_bytes(320, 180);
        assert_eq!(theirs.len(), n * FRAMES as usize);
        for i in 0..FRAMES {
            let mut f = nv12_frame();
            assert!(video.produce(i, &mut f).unwrap());
            let want = &theirs[i as usize * n..(i as usize + 1) * n];
            assert_eq!(differing(f.data_bytes().unwrap(), want), 0, "frame {i}");
        }
        // A BGR sample is not an NV12 frame: refused, not written.
        let mut video = DirectVideo::open(&path.to_string_lossy(), &source).unwrap();
        let mut bgr = frame(320, 180);
        let err = video.produce(0, &mut bgr).unwrap_err().to_string();
        assert!(err.contains("320x180"), "{err}");
    }

    #[test]
    fn a_file_not_4_2_0_is_not_published_as_nv12() {
        let dir = tempfile::tempdir().unwrap();
        let path = clip_of(dir.path(), "yuv444p");
        let source = config(&path, "pixel_format = \"source\"\n");
        let err = DirectVideo::open(&path.to_string_lossy(), &source)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("not 4:2:0") && err.contains("pixel_format"),
            "{err}"
        );
        // As BGR it is read.
        assert!(DirectVideo::open(&path.to_string_lossy(), &config(&path, "")).is_ok());
    }

    /// A full-range file (`yuvj420p`, as cameras writing JPEG's range make) is published as
    /// NV12 in the limited range vision reads NV12 in: swscale converts the range, so white
    /// is 235 and black 16, as ffmpeg's own NV12 has them; as BGR, white is 255.
    #[test]
    fn a_full_range_file_is_published_as_nv12_in_limited_range() {
        let dir = tempfile::tempdir().unwrap();
        for (colour, luma, bgr) in [("white", 235, 255), ("black", 16, 0)] {
            let path = dir.path().join(format!("{colour}.mp4"));
            ffmpeg(
                std::process::Command::new("ffmpeg")
                    .args(["-loglevel", "error", "-f", "lavfi", "-i"])
                    .arg(format!("color={colour}:size=320x180:rate=25"))
                    .args(["-frames:v", "5", "-c:v", "libx264", "-pix_fmt", "yuvj420p"])
                    .arg("-y")
                    .arg(&path),
            );
            let uri = path.to_string_lossy();
            let mut video =
                DirectVideo::open(&uri, &config(&path, "pixel_format = \"source\"\n")).unwrap();
            assert_eq!(video.picture.format(), Pixel::YUVJ420P);
            let mut nv12 = nv12_frame();
            assert!(video.produce(0, &mut nv12).unwrap());
            let ours = nv12.data_bytes().unwrap();
            let theirs = ffmpeg_nv12(&path);
            assert_eq!(theirs[0], luma, "{colour}: ffmpeg's own NV12");
            assert_eq!(differing(ours, &theirs[..ours.len()]), 0, "{colour}");
            let mut video = DirectVideo::open(&uri, &config(&path, "")).unwrap();
            let mut f = frame(320, 180);
            assert!(video.produce(0, &mut f).unwrap());
            assert!(
                f.data_bytes().unwrap().iter().all(|&b| b == bgr),
                "{colour} as BGR"
            );
        }
    }

    /// A read that fails mid-file and goes on failing (a disk or network mount giving
    /// errors; here the file served over TCP and the connection reset half-way) fails the
    /// source, named, instead of being tried for ever: ffmpeg-next's packet iterator, used
    /// before, skipped every error but the end and hung here, spinning.
    #[test]
    fn a_read_that_keeps_failing_fails_named_instead_of_for_ever() {
        use std::io::Write;
        let dir = tempfile::tempdir().unwrap();
        let ts = dir.path().join("clip.ts");
        ffmpeg(
            std::process::Command::new("ffmpeg")
                .args(["-loglevel", "error", "-f", "lavfi", "-i"])
                .arg("testsrc2=size=320x180:rate=25")
                .args(["-frames:v", "200", "-c:v", "libx264", "-g", "12"])
                .args(["-f", "mpegts", "-y"])
                .arg(&ts),
        );
        let bytes = std::fs::read(&ts).unwrap();
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let uri = format!("tcp://{}", listener.local_addr().unwrap());
        std::thread::spawn(move || {
            let (mut peer, _) = listener.accept().unwrap();
            peer.write_all(&bytes[..bytes.len() / 2]).unwrap();
            // Time for the reader to take what was sent (a reset drops what it has not).
            std::thread::sleep(std::time::Duration::from_secs(1));
            // Closed with a reset, not a clean end: the reader gets ECONNRESET.
            socket2::SockRef::from(&peer)
                .set_linger(Some(std::time::Duration::ZERO))
                .unwrap();
        });
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        std::thread::spawn(move || {
            let mut video = DirectVideo::open(&uri, &config(Path::new("clip.ts"), "")).unwrap();
            let mut frames = 0;
            let mut f = frame(320, 180);
            let end = loop {
                match video.produce(frames, &mut f) {
                    Ok(true) => frames += 1,
                    Ok(false) => break "the end".to_owned(),
                    Err(e) => break e.to_string(),
                }
            };
            let _ = tx.send((frames, end));
        });
        let (frames, end) = rx
            .recv_timeout(std::time::Duration::from_secs(20))
            .expect("the reader neither ended nor failed in 20 s");
        assert!((1..200).contains(&frames), "{frames} frames, then {end}");
        assert!(
            end.contains("reading") && end.contains("reset"),
            "{frames} frames, then {end}"
        );
    }
}
