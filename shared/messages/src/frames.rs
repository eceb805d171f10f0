//! Frames: the header that describes one, its validation, the topic frames travel on, and
//! the two views of a frame in shared memory: the grabber's, which writes it in place, and a
//! worker's, which reads it in place. Everything that touches frame bytes goes through here.

use iceoryx2::node::Node;
use iceoryx2::prelude::{AllocationStrategy, ZeroCopySend, ipc};
use iceoryx2::sample::Sample;

use crate::topic::{TopicSettings, open_event, service_name};
use crate::{CameraId, FrameStamp, Topic, TopicError, TopicPublisher, TopicSubscriber, flags};

/// Pixel layouts a frame may have: BGR, which every reader takes, or a capture card's own
/// (8-bit 4:2:0 NV12, 8-bit 4:2:2 UYVY), published as they arrive.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// 8-bit blue, green, red, interleaved (OpenCV's `CV_8UC3`).
    Bgr8 = 1,
    /// A plane of 8-bit luma (`height` rows), then one of interleaved U and V at half width
    /// and half height (`height / 2` rows of `width` bytes): OpenCV's `CV_8UC1` of
    /// `height * 3 / 2` rows. Width and height even.
    Nv12 = 2,
    /// 8-bit 4:2:2, interleaved `U Y0 V Y1` for each two pixels (OpenCV's `CV_8UC2`). Width
    /// even.
    Uyvy = 3,
}

impl PixelFormat {
    pub const ALL: [PixelFormat; 3] = [PixelFormat::Bgr8, PixelFormat::Nv12, PixelFormat::Uyvy];

    /// Bytes of one row of `width` pixels (of the luma plane, for NV12).
    pub const fn row_bytes(self, width: usize) -> usize {
        match self {
            PixelFormat::Bgr8 => width * 3,
            PixelFormat::Nv12 => width,
            PixelFormat::Uyvy => width * 2,
        }
    }

    /// Rows of `row_bytes` a frame of `height` takes (with its chroma plane, for NV12).
    pub const fn rows(self, height: usize) -> usize {
        match self {
            PixelFormat::Nv12 => height * 3 / 2,
            PixelFormat::Bgr8 | PixelFormat::Uyvy => height,
        }
    }

    /// The picture's height from the rows of its `Mat` (for NV12, two thirds of them).
    pub const fn height_of_rows(self, rows: i32) -> i32 {
        match self {
            PixelFormat::Nv12 => rows * 2 / 3,
            PixelFormat::Bgr8 | PixelFormat::Uyvy => rows,
        }
    }

    /// Bytes of a whole frame, rows packed.
    pub const fn frame_bytes(self, width: usize, height: usize) -> usize {
        self.row_bytes(width) * self.rows(height)
    }

    /// Whether a frame of this size can be laid out: chroma shared by two columns (and, for
    /// NV12, two rows) needs them even.
    pub const fn fits(self, width: u32, height: u32) -> bool {
        match self {
            PixelFormat::Bgr8 => true,
            PixelFormat::Nv12 => width.is_multiple_of(2) && height.is_multiple_of(2),
            PixelFormat::Uyvy => width.is_multiple_of(2),
        }
    }

    /// The name configurations and reports use.
    pub const fn name(self) -> &'static str {
        match self {
            PixelFormat::Bgr8 => "bgr",
            PixelFormat::Nv12 => "nv12",
            PixelFormat::Uyvy => "uyvy",
        }
    }

    /// The format [`Self::name`] names (`bgr`, `nv12`, `uyvy`), for command lines.
    pub fn from_name(text: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|f| f.name() == text)
            .ok_or_else(|| format!("unknown pixel format {text:?}: expected bgr, nv12 or uyvy"))
    }

    /// Decodes the wire value.
    pub const fn from_wire(value: u32) -> Option<Self> {
        match value {
            1 => Some(PixelFormat::Bgr8),
            2 => Some(PixelFormat::Nv12),
            3 => Some(PixelFormat::Uyvy),
            _ => None,
        }
    }
}

/// OpenCV's `ITUR_BT_601_*` coefficients (`color_yuv.simd.hpp`), in 1/2^`BT601_SHIFT`: the
/// fixed point its `YUV2BGR_NV12` and `YUV2BGR_UYVY` use.
pub mod bt601 {
    pub const SHIFT: u32 = 20;
    pub const CY: i32 = 1_220_542;
    pub const CUB: i32 = 2_116_026;
    pub const CUG: i32 = -409_993;
    pub const CVG: i32 = -852_492;
    pub const CVR: i32 = 1_673_527;

    /// One pixel's 8-bit Y, U, V as BGR, exactly as OpenCV converts it.
    #[inline]
    pub fn to_bgr(y: u8, u: u8, v: u8) -> [u8; 3] {
        let y = (i32::from(y) - 16).max(0) * CY + (1 << (SHIFT - 1));
        let (u, v) = (i32::from(u) - 128, i32::from(v) - 128);
        let channel = |c: i32| ((y + c) >> SHIFT).clamp(0, 255) as u8;
        [
            channel(CUB * u),
            channel(CVG * v + CUG * u),
            channel(CVR * v),
        ]
    }
}

/// The user header of a frame sample; the payload is the pixel bytes.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("pitchcam::FrameHeader/v3")]
pub struct FrameHeader {
    pub stamp: FrameStamp,
    pub width: u32,
    pub height: u32,
    /// Bytes from the start of one row to the next.
    pub stride_bytes: u32,
    /// A [`PixelFormat`] wire value.
    pub pixel_format: u32,
    /// Frames per second the source is paced at, in millihertz (0: not paced).
    pub fps_millihertz: u32,
    /// [`flags`] bits.
    pub flags: u32,
    pub camera: CameraId,
    /// When the frame was sent (CLOCK_MONOTONIC ns): capture to here is the grabber's work.
    pub published_ns: u64,
    /// How long the source took to make the frame (decode, or the simulator's render), us.
    pub produce_us: u32,
    /// How long a live frame waited between its capture (its presentation time, on the
    /// source's own clock) and the grabber's read, us; 0 for a source the grabber paces.
    /// Version 3 adds it.
    pub queue_us: u32,
}

/// Why a received frame cannot be used as the image its header describes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameLayoutError {
    /// The pixel format value is not one this build knows.
    #[error("frame {sequence}: unknown pixel format {value}")]
    UnknownPixelFormat { sequence: u64, value: u32 },
    /// The stride is shorter than a row.
    #[error("frame {sequence}: stride {stride_bytes} B is shorter than a row of {row_bytes} B")]
    StrideTooShort {
        sequence: u64,
        stride_bytes: u32,
        row_bytes: usize,
    },
    /// The payload does not hold `height` rows of `stride_bytes`.
    #[error(
        "frame {sequence}: {width}x{height} with stride {stride_bytes} needs {expected} B, payload has {actual} B"
    )]
    WrongPayloadSize {
        sequence: u64,
        width: u32,
        height: u32,
        stride_bytes: u32,
        expected: usize,
        actual: usize,
    },
    /// A size the pixel format cannot lay out (odd where chroma is shared).
    #[error(
        "frame {sequence}: {format} cannot be {width}x{height} (chroma shared by two pixels needs even sides)"
    )]
    OddSize {
        sequence: u64,
        format: &'static str,
        width: u32,
        height: u32,
    },
    /// A zero width or height.
    #[error("frame {sequence}: empty frame {width}x{height}")]
    Empty {
        sequence: u64,
        width: u32,
        height: u32,
    },
}

impl FrameHeader {
    /// Whether this sample marks the end of the stream.
    pub fn is_end_of_stream(&self) -> bool {
        self.flags & flags::END_OF_STREAM != 0
    }

    /// Checks that a payload of `payload_len` bytes holds the image this header describes.
    pub fn validate(&self, payload_len: usize) -> Result<PixelFormat, FrameLayoutError> {
        let sequence = self.stamp.sequence;
        let format = PixelFormat::from_wire(self.pixel_format).ok_or(
            FrameLayoutError::UnknownPixelFormat {
                sequence,
                value: self.pixel_format,
            },
        )?;
        if self.width == 0 || self.height == 0 {
            return Err(FrameLayoutError::Empty {
                sequence,
                width: self.width,
                height: self.height,
            });
        }
        if !format.fits(self.width, self.height) {
            return Err(FrameLayoutError::OddSize {
                sequence,
                format: format.name(),
                width: self.width,
                height: self.height,
            });
        }
        let row_bytes = format.row_bytes(self.width as usize);
        if (self.stride_bytes as usize) < row_bytes {
            return Err(FrameLayoutError::StrideTooShort {
                sequence,
                stride_bytes: self.stride_bytes,
                row_bytes,
            });
        }
        let expected = self.stride_bytes as usize * format.rows(self.height as usize);
        if payload_len != expected {
            return Err(FrameLayoutError::WrongPayloadSize {
                sequence,
                width: self.width,
                height: self.height,
                stride_bytes: self.stride_bytes,
                expected,
                actual: payload_len,
            });
        }
        Ok(format)
    }
}

/// Service name of a camera's frames.
pub fn frames_service_name(camera: &CameraId) -> String {
    format!("pitchcam/{camera}/frames")
}

/// Frames are large: a subscriber holds one, the newest, and a slow subscriber loses the
/// older ones instead of making the grabber wait. Two publishers let a restarted grabber
/// come up while the dead one is being cleaned away. The publisher's memory is fixed up
/// front for every subscriber the service allows (two frames each, and one loaned), so the
/// service allows the readers the pipeline has ([`set_frame_readers`]), not more.
fn frame_settings() -> TopicSettings {
    TopicSettings {
        max_publishers: 2,
        max_subscribers: frame_readers(),
        subscriber_buffer: 1,
        subscriber_max_borrowed: 1,
    }
}

/// Frame readers a frames service allows when no configuration said (tests, benchmarks).
pub const DEFAULT_FRAME_READERS: usize = 6;

static FRAME_READERS: std::sync::atomic::AtomicUsize =
    std::sync::atomic::AtomicUsize::new(DEFAULT_FRAME_READERS);

/// Sets how many subscribers a frames service allows (1 to 16). Every process of a pipeline
/// sets the same value, from its configuration, before it opens a frames topic.
pub fn set_frame_readers(readers: usize) {
    FRAME_READERS.store(readers.clamp(1, 16), std::sync::atomic::Ordering::Relaxed);
}

/// How many subscribers a frames service allows.
pub fn frame_readers() -> usize {
    FRAME_READERS.load(std::sync::atomic::Ordering::Relaxed)
}

/// Frames the publisher of a frames service holds in shared memory: two for each reader
/// (the one it holds and the next, waiting) and the one being written.
pub fn frames_in_shared_memory() -> usize {
    frame_readers() * 2 + 1
}

/// Opens (or creates) the topic a camera's frames travel on.
pub fn frames_topic(
    node: &Node<ipc::Service>,
    camera: &CameraId,
) -> Result<Topic<[u8], FrameHeader>, TopicError> {
    let name = frames_service_name(camera);
    let s = frame_settings();
    let pubsub = node
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeader>()
        .max_publishers(s.max_publishers)
        .max_subscribers(s.max_subscribers)
        .subscriber_max_buffer_size(s.subscriber_buffer)
        .subscriber_max_borrowed_samples(s.subscriber_max_borrowed)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|source| TopicError::PublishSubscribe {
            name: name.clone(),
            source,
        })?;
    let event = open_event(node, &name)?;
    Ok(Topic {
        name,
        pubsub,
        event,
    })
}

impl Topic<[u8], FrameHeader> {
    /// A frame publisher whose loans hold up to `max_frame_bytes`. Its memory is fixed up
    /// front: a larger loan fails instead of reallocating the segment under its readers.
    pub fn publisher(
        &self,
        max_frame_bytes: usize,
    ) -> Result<TopicPublisher<[u8], FrameHeader>, TopicError> {
        let publisher = self
            .pubsub
            .publisher_builder()
            .initial_max_slice_len(max_frame_bytes)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|source| TopicError::Publisher {
                name: self.name.clone(),
                source,
            })?;
        Ok(TopicPublisher {
            name: self.name.clone(),
            publisher,
            notifier: self.notifier()?,
            #[cfg(feature = "opencv")]
            headers: Default::default(),
        })
    }
}

impl TopicPublisher<[u8], FrameHeader> {
    /// Sends an empty sample flagged end of stream: no frame follows, subscribers finish and
    /// pass the flag on.
    pub fn send_end_of_stream(
        &self,
        stamp: crate::FrameStamp,
        camera: CameraId,
    ) -> Result<(), TopicError> {
        let sample = self
            .publisher
            .loan_slice_uninit(0)
            .map_err(|source| TopicError::Loan {
                name: self.name.clone(),
                bytes: 0,
                source,
            })?;
        // SAFETY: an empty slice has nothing to initialise.
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = FrameHeader {
            stamp,
            pixel_format: crate::PixelFormat::Bgr8 as u32,
            flags: crate::flags::END_OF_STREAM,
            camera,
            ..FrameHeader::default()
        };
        self.send(sample)?;
        Ok(())
    }
}

impl TopicSubscriber<[u8], FrameHeader> {
    /// The newest frame waiting, if any: a worker always works on the newest frame (the
    /// sequence numbers tell how many it skipped). A frame subscriber buffers one sample, the
    /// newest, and may borrow one: one `receive` is all it takes, and a second one while the
    /// first sample is held would fail with `ExceedsMaxBorrows` whenever a frame arrived in
    /// between. A frame that arrives while this one is processed wakes the worker again.
    pub fn receive_newest(
        &self,
    ) -> Result<Option<Sample<ipc::Service, [u8], FrameHeader>>, TopicError> {
        self.subscriber
            .receive()
            .map_err(|source| TopicError::Receive {
                name: self.name.clone(),
                source,
            })
    }
}

#[cfg(feature = "opencv")]
pub(crate) use bgr::SlotHeaders;
/// Frames written and read in place through OpenCV: the one way a frame gets into shared
/// memory, and the one way a worker looks at it.
#[cfg(feature = "opencv")]
pub use bgr::{FrameView, WrittenFrame, from_bgr, mat_type, to_bgr};

#[cfg(feature = "opencv")]
mod bgr {
    use std::ffi::c_void;

    use opencv::core::{
        CV_8UC1, CV_8UC2, CV_8UC3, Mat, MatTraitConst, MatTraitConstManual, MatTraitManual,
    };
    use opencv::imgproc;

    use std::cell::RefMut;

    use iceoryx2::prelude::ipc;
    use iceoryx2::sample::Sample;
    use iceoryx2::sample_mut::SampleMut;

    use super::{FrameLayoutError, TopicError, TopicPublisher, TopicSubscriber};
    use crate::{FrameHeader, PixelFormat};

    /// Where a frame's `Mat` header points and how it lays the bytes out.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    struct HeaderKey {
        data: usize,
        rows: i32,
        cols: i32,
        typ: i32,
        step: usize,
    }

    impl HeaderKey {
        /// A new header over the key's bytes.
        ///
        /// # Safety
        /// As [`SlotHeaders::slot`]: `self.data` points to `self.rows` rows of `self.step`
        /// bytes, valid for as long as the header is used.
        unsafe fn new_header(self) -> opencv::Result<Mat> {
            // SAFETY: the caller's promise above.
            unsafe {
                Mat::new_rows_cols_with_data_unsafe(
                    self.rows,
                    self.cols,
                    self.typ,
                    self.data as *mut c_void,
                    self.step,
                )
            }
        }

        fn of(image: &Mat) -> opencv::Result<Self> {
            Ok(Self {
                data: image.data() as usize,
                rows: image.rows(),
                cols: image.cols(),
                typ: image.typ(),
                step: image.step1(0)? * image.elem_size1(),
            })
        }
    }

    /// The `Mat` headers over one port's shared-memory frames, one per place a frame lay,
    /// made once and used again for every frame that lies there with the same layout. A
    /// header is a C++ allocation, and a port reuses a handful of sample slots, so the frame
    /// path would otherwise allocate one a frame.
    #[derive(Debug, Default)]
    pub(crate) struct SlotHeaders {
        kept: Vec<(HeaderKey, Mat)>,
    }

    impl SlotHeaders {
        /// Headers kept, oldest dropped first: more than a frame port's slots (two for each
        /// reader and one being written, [`super::frames_in_shared_memory`]) for any
        /// pipeline we run; with more, a header is made a frame, as without the cache.
        const KEPT: usize = 32;

        /// Where in `kept` the header over `key`'s bytes is, made the first time.
        ///
        /// # Safety
        /// `key.data` must point to `key.rows` rows of `key.step` bytes, valid (and, if the
        /// header is written through, writable) for as long as the header is used; a kept
        /// header is only handed out again for memory that lies at the same place.
        unsafe fn slot(&mut self, key: HeaderKey) -> opencv::Result<usize> {
            let at = match self.kept.iter().position(|(k, _)| *k == key) {
                Some(at) => at,
                None => {
                    // SAFETY: the caller's promise above.
                    let image = unsafe { key.new_header() }?;
                    if self.kept.len() == Self::KEPT {
                        self.kept.remove(0);
                    }
                    self.kept.push((key, image));
                    self.kept.len() - 1
                }
            };
            Ok(at)
        }
    }

    impl TopicPublisher<[u8], FrameHeader> {
        /// Loans a `width` x `height` BGR frame, lets `write` fill it through an OpenCV `Mat`
        /// over the shared memory itself (no copy), then sends it with the header `header`
        /// gives (stride and pixel format are set here). `header` is called after `write`, so
        /// a capture time can be taken once the frame exists. When `write` returns false
        /// nothing is sent and the loan is returned.
        pub fn publish_bgr<E: From<TopicError> + From<opencv::Error>>(
            &self,
            width: u32,
            height: u32,
            write: impl FnOnce(&mut Mat) -> Result<bool, E>,
            header: impl FnOnce() -> FrameHeader,
        ) -> Result<bool, E> {
            self.publish_frame(PixelFormat::Bgr8, width, height, write, header)
        }

        /// [`Self::publish_bgr`] for a frame of any [`PixelFormat`]: `write` gets the `Mat`
        /// [`FrameView::image`] will show (for NV12 one channel of `height * 3 / 2` rows, for
        /// UYVY two channels). A size the format cannot lay out is refused before the loan.
        pub fn publish_frame<E: From<TopicError> + From<opencv::Error>>(
            &self,
            format: PixelFormat,
            width: u32,
            height: u32,
            write: impl FnOnce(&mut Mat) -> Result<bool, E>,
            header: impl FnOnce() -> FrameHeader,
        ) -> Result<bool, E> {
            let Some(frame) = self.write_frame(format, width, height, write)? else {
                return Ok(false);
            };
            // The caller's header after the write: it takes the capture time, before the send.
            self.send_frame(frame, header())?;
            Ok(true)
        }

        /// The first half of [`Self::publish_frame`]: loans the frame's sample and lets `write`
        /// fill it, but does not send it. The frame is held (it counts as this publisher's one
        /// loan) until [`Self::send_frame`] sends it or it is dropped (the loan returned): a
        /// card's buffer, filled before the instant it is delivered at. `None` when `write`
        /// returns false.
        pub fn write_frame<E: From<TopicError> + From<opencv::Error>>(
            &self,
            format: PixelFormat,
            width: u32,
            height: u32,
            write: impl FnOnce(&mut Mat) -> Result<bool, E>,
        ) -> Result<Option<WrittenFrame>, E> {
            if !format.fits(width, height) {
                return Err(E::from(opencv::Error::new(
                    opencv::core::StsBadSize,
                    format!(
                        "{} cannot be {width}x{height}: its sides must be even",
                        format.name()
                    ),
                )));
            }
            let (row, rows) = (
                format.row_bytes(width as usize),
                format.rows(height as usize),
            );
            let bytes = row * rows;
            let mut sample =
                self.publisher
                    .loan_slice_uninit(bytes)
                    .map_err(|source| TopicError::Loan {
                        name: self.name.clone(),
                        bytes,
                        source,
                    })?;
            let written = {
                let key = HeaderKey {
                    data: sample.payload_mut().as_mut_ptr() as usize,
                    rows: rows as i32,
                    cols: width as i32,
                    typ: mat_type(format),
                    step: row,
                };
                let mut headers = self.headers.borrow_mut();
                // SAFETY: the Mat header borrows the loaned sample's `bytes` bytes for this block
                // only, and the sample is sent (assumed initialised) only if `write` says it wrote
                // the frame; OpenCV's renderers and decoders write every pixel of their output.
                let at = unsafe { headers.slot(key) }?;
                let written = write(&mut headers.kept[at].1)?;
                // A writer that gave the Mat a buffer of its own wrote the frame there, not
                // into the sample: the header is made again next time, and the frame refused.
                if HeaderKey::of(&headers.kept[at].1)? != key {
                    headers.kept.remove(at);
                    if !written {
                        return Ok(None);
                    }
                    return Err(E::from(opencv::Error::new(
                        opencv::core::StsAssert,
                        format!(
                            "the frame for {} was written outside its shared-memory sample \
                             (the writer replaced the {width}x{height} {} image)",
                            self.name,
                            format.name()
                        ),
                    )));
                }
                written
            };
            if !written {
                return Ok(None);
            }
            Ok(Some(WrittenFrame {
                // SAFETY: `write` returned true: every byte of the frame was written.
                sample: unsafe { sample.assume_init() },
                width,
                height,
                row,
                format,
            }))
        }

        /// Sends a frame [`Self::write_frame`] of this publisher wrote, with `header` (its size,
        /// stride, pixel format and publish time set here), and wakes the readers.
        pub fn send_frame(
            &self,
            frame: WrittenFrame,
            header: FrameHeader,
        ) -> Result<(), TopicError> {
            let WrittenFrame {
                mut sample,
                width,
                height,
                row,
                format,
            } = frame;
            *sample.user_header_mut() = FrameHeader {
                width,
                height,
                stride_bytes: row as u32,
                pixel_format: format as u32,
                published_ns: crate::clock::monotonic_ns(),
                ..header
            };
            self.send(sample)?;
            Ok(())
        }
    }

    /// A frame in its loaned shared-memory sample, written and not sent yet (see
    /// [`TopicPublisher::write_frame`]).
    #[derive(Debug)]
    pub struct WrittenFrame {
        sample: SampleMut<ipc::Service, [u8], FrameHeader>,
        width: u32,
        height: u32,
        row: usize,
        format: PixelFormat,
    }

    /// The OpenCV type of a frame's `Mat` in `format` (see [`PixelFormat`]).
    pub fn mat_type(format: PixelFormat) -> i32 {
        match format {
            PixelFormat::Bgr8 => CV_8UC3,
            PixelFormat::Nv12 => CV_8UC1,
            PixelFormat::Uyvy => CV_8UC2,
        }
    }

    /// `bgr` (8-bit, continuous, even sides) made a frame in `format` into `out`, laid out
    /// as a frame view shows it: NV12 from OpenCV's I420 (BT.601), its U and V planes
    /// interleaved; UYVY with that 4:2:0 chroma, each row's from its pair of rows (a card's
    /// 4:2:2 carries each row's own). For tests, benchmarks and tools that make a card's
    /// frames from rendered ones; not on any frame path.
    pub fn from_bgr(bgr: &Mat, format: PixelFormat, out: &mut Mat) -> opencv::Result<()> {
        let (w, h) = (bgr.cols() as usize, bgr.rows() as usize);
        if format == PixelFormat::Bgr8 {
            return bgr.copy_to(out);
        }
        let mut i420 = Mat::default();
        imgproc::cvt_color(bgr, &mut i420, imgproc::COLOR_BGR2YUV_I420, 0)?;
        let data = i420.data_bytes()?;
        let (luma, chroma) = data.split_at(w * h);
        let (u, v) = chroma.split_at(w * h / 4);
        *out = Mat::new_rows_cols_with_default(
            format.rows(h) as i32,
            w as i32,
            mat_type(format),
            opencv::core::Scalar::all(0.0),
        )?;
        let bytes = out.data_bytes_mut()?;
        match format {
            PixelFormat::Nv12 => {
                let (out_luma, out_uv) = bytes.split_at_mut(w * h);
                out_luma.copy_from_slice(luma);
                for ((pair, u), v) in out_uv.chunks_exact_mut(2).zip(u).zip(v) {
                    pair.copy_from_slice(&[*u, *v]);
                }
            }
            PixelFormat::Uyvy => {
                for (y, row) in bytes.chunks_exact_mut(2 * w).enumerate() {
                    for (k, quad) in row.chunks_exact_mut(4).enumerate() {
                        let c = (y / 2) * (w / 2) + k;
                        let l = y * w + 2 * k;
                        quad.copy_from_slice(&[u[c], luma[l], v[c], luma[l + 1]]);
                    }
                }
            }
            PixelFormat::Bgr8 => unreachable!("returned above"),
        }
        Ok(())
    }

    /// Converts a frame's `Mat` in `format` to BGR into `out` (a copy for BGR): for readers
    /// that draw on or encode the picture, off the command path.
    pub fn to_bgr(image: &Mat, format: PixelFormat, out: &mut Mat) -> opencv::Result<()> {
        match format {
            PixelFormat::Bgr8 => image.copy_to(out),
            PixelFormat::Nv12 => imgproc::cvt_color(image, out, imgproc::COLOR_YUV2BGR_NV12, 0),
            PixelFormat::Uyvy => imgproc::cvt_color(image, out, imgproc::COLOR_YUV2BGR_UYVY, 0),
        }
    }

    /// A received frame seen as an OpenCV `Mat` over the shared-memory sample itself (no
    /// copy), after its header was checked against its payload. It borrows the sample, so
    /// the `Mat` cannot outlive the memory it reads.
    #[derive(Debug)]
    pub struct FrameView<'a> {
        image: ViewImage<'a>,
        header: FrameHeader,
        format: PixelFormat,
        _sample: std::marker::PhantomData<&'a [u8]>,
    }

    /// A view's header: its own, or one its subscriber keeps for the sample's slot.
    #[derive(Debug)]
    enum ViewImage<'a> {
        Own(Mat),
        Kept(RefMut<'a, Mat>),
    }

    impl TopicSubscriber<[u8], FrameHeader> {
        /// [`FrameView::new`] with a header this subscriber made once for the sample's slot
        /// and keeps: no allocation a frame. A second view held at once gets its own.
        pub fn view<'a>(
            &'a self,
            sample: &'a Sample<ipc::Service, [u8], FrameHeader>,
        ) -> Result<Result<FrameView<'a>, FrameLayoutError>, opencv::Error> {
            let Ok(mut headers) = self.headers.try_borrow_mut() else {
                return FrameView::new(sample);
            };
            let (key, header, format) = match FrameView::layout(sample) {
                Ok(layout) => layout,
                Err(e) => return Ok(Err(e)),
            };
            // SAFETY: `layout` checked that the payload holds the key's rows; the Mat only
            // reads that memory, and the view borrows the sample for as long as it lives.
            let at = unsafe { headers.slot(key) }?;
            let image = RefMut::map(headers, |h| &mut h.kept[at].1);
            Ok(Ok(FrameView {
                image: ViewImage::Kept(image),
                header,
                format,
                _sample: std::marker::PhantomData,
            }))
        }
    }

    impl<'a> FrameView<'a> {
        /// Checks the sample's header (pixel format, size, stride, payload length) and wraps
        /// its bytes.
        pub fn new(
            sample: &'a Sample<ipc::Service, [u8], FrameHeader>,
        ) -> Result<Result<Self, FrameLayoutError>, opencv::Error> {
            let (key, header, format) = match Self::layout(sample) {
                Ok(layout) => layout,
                Err(e) => return Ok(Err(e)),
            };
            // SAFETY: `layout` checked that the payload holds the format's rows of
            // `stride_bytes`; the Mat only reads that memory, and the view borrows the sample
            // for as long as the Mat lives.
            let image = unsafe { key.new_header() }?;
            Ok(Ok(Self {
                image: ViewImage::Own(image),
                header,
                format,
                _sample: std::marker::PhantomData,
            }))
        }

        /// The sample's header checked against its payload, and where its image lies.
        fn layout(
            sample: &Sample<ipc::Service, [u8], FrameHeader>,
        ) -> Result<(HeaderKey, FrameHeader, PixelFormat), FrameLayoutError> {
            let header = *sample.user_header();
            let payload = sample.payload();
            let format = header.validate(payload.len())?;
            let key = HeaderKey {
                data: payload.as_ptr() as usize,
                rows: format.rows(header.height as usize) as i32,
                cols: header.width as i32,
                typ: mat_type(format),
                step: header.stride_bytes as usize,
            };
            Ok((key, header, format))
        }

        pub fn header(&self) -> &FrameHeader {
            &self.header
        }

        /// The frame as it lies, in its [`Self::format`] (see [`PixelFormat`]).
        pub fn image(&self) -> &Mat {
            match &self.image {
                ViewImage::Own(image) => image,
                ViewImage::Kept(image) => image,
            }
        }

        pub fn format(&self) -> PixelFormat {
            self.format
        }

        /// The picture as BGR into `out` (converted, or copied for BGR).
        pub fn to_bgr(&self, out: &mut Mat) -> opencv::Result<()> {
            to_bgr(self.image(), self.format, out)
        }
    }
}

#[cfg(test)]
mod tests {
    use iceoryx2::prelude::SemanticString;

    use super::*;

    fn node(prefix: &str, name: &str) -> Node<ipc::Service> {
        let mut config = iceoryx2::config::Config::default();
        config.global.prefix = iceoryx2::prelude::FileName::new(prefix.as_bytes()).unwrap();
        iceoryx2::node::NodeBuilder::new()
            .name(&iceoryx2::prelude::NodeName::new(name).unwrap())
            .config(&config)
            .create::<ipc::Service>()
            .unwrap()
    }

    /// A frame that arrives while the reader holds the previous one must not make the next
    /// receive fail: frames allow one borrowed sample, and `receive_newest` used to call
    /// `receive` again while it held one (`ExceedsMaxBorrows`).
    #[test]
    fn the_newest_frame_is_received_while_the_publisher_keeps_sending() {
        let prefix = format!("pcm_frames_{}_", std::process::id());
        let camera: CameraId = "drain".parse().unwrap();
        let reader_node = node(&prefix, "reader");
        let subscriber = frames_topic(&reader_node, &camera)
            .unwrap()
            .subscriber()
            .unwrap();
        let frames = 3000u64;
        let writer_prefix = prefix.clone();
        let writer = std::thread::spawn(move || {
            let node = node(&writer_prefix, "writer");
            let topic = frames_topic(&node, &camera).unwrap();
            let publisher = topic.publisher(64).unwrap();
            for sequence in 0..frames {
                let sample = publisher.port().loan_slice_uninit(64).unwrap();
                let mut sample = sample.write_from_fn(|i| i as u8);
                *sample.user_header_mut() = FrameHeader {
                    stamp: FrameStamp {
                        sequence,
                        capture_ns: 1,
                    },
                    width: 4,
                    height: 4,
                    stride_bytes: 16,
                    pixel_format: PixelFormat::Bgr8 as u32,
                    ..FrameHeader::default()
                };
                publisher.send(sample).unwrap();
            }
        });
        let mut last = None;
        let mut received = 0u64;
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        while last != Some(frames - 1) && std::time::Instant::now() < deadline {
            match subscriber.receive_newest() {
                Ok(Some(sample)) => {
                    received += 1;
                    let sequence = sample.user_header().stamp.sequence;
                    assert!(
                        last.is_none_or(|l| sequence > l),
                        "{sequence} after {last:?}"
                    );
                    // Held while the publisher sends the next ones.
                    std::hint::black_box(sample.payload().iter().map(|&b| b as u64).sum::<u64>());
                    last = Some(sequence);
                }
                Ok(None) => std::thread::yield_now(),
                Err(e) => panic!("after {received} frames: {e}"),
            }
        }
        writer.join().unwrap();
        assert!(received > 0);
    }

    /// The headers kept per sample slot, through a real publisher and subscriber: each frame
    /// is read back as written whichever slot it lay in, its `Mat` over the sample itself; a
    /// frame of another size in a slot gets a header of its size; a second view held at
    /// once gets its own; and a writer that replaces the `Mat` is refused by name, its
    /// header made again for the next frame.
    /// A frame writer's error in these tests.
    #[cfg(feature = "opencv")]
    #[derive(Debug)]
    enum Failed {
        Topic(#[allow(dead_code)] TopicError),
        OpenCv(opencv::Error),
    }
    #[cfg(feature = "opencv")]
    impl From<TopicError> for Failed {
        fn from(e: TopicError) -> Self {
            Self::Topic(e)
        }
    }
    #[cfg(feature = "opencv")]
    impl From<opencv::Error> for Failed {
        fn from(e: opencv::Error) -> Self {
            Self::OpenCv(e)
        }
    }

    /// A frame written ahead ([`TopicPublisher::write_frame`]) reaches no reader until it is
    /// sent, then with its own bytes and the header given at the send; it is the publisher's
    /// one loan (a second is refused, naming the topic, until it is sent or dropped), and
    /// one can be written while a reader holds a frame and another waits for it.
    #[cfg(feature = "opencv")]
    #[test]
    fn a_frame_written_ahead_is_sent_later_with_its_own_bytes() {
        use opencv::core::{MatTrait, MatTraitConstManual, Scalar};

        let prefix = format!("pcm_ahead_{}_", std::process::id());
        let camera: CameraId = "ahead".parse().unwrap();
        let node = node(&prefix, "both");
        let topic = frames_topic(&node, &camera).unwrap();
        let subscriber = topic.subscriber().unwrap();
        let publisher = topic.publisher(8 * 6 * 3).unwrap();
        let write = |value: u8| {
            publisher.write_frame::<Failed>(PixelFormat::Bgr8, 8, 6, |image| {
                image.set_to(&Scalar::all(f64::from(value)), &opencv::core::no_array())?;
                Ok(true)
            })
        };
        let header = |sequence: u64| FrameHeader {
            stamp: FrameStamp {
                sequence,
                capture_ns: 1_000 + sequence,
            },
            produce_us: 17,
            ..FrameHeader::default()
        };
        let frame = write(7).unwrap().unwrap();
        assert!(subscriber.receive_newest().unwrap().is_none());
        match write(8) {
            Err(Failed::Topic(TopicError::Loan { name, .. })) => {
                assert!(name.contains("ahead"), "{name}")
            }
            other => panic!("a second loan while one is held: {other:?}"),
        }
        let before = crate::clock::monotonic_ns();
        publisher.send_frame(frame, header(3)).unwrap();
        let held = subscriber.receive_newest().unwrap().unwrap();
        let got = *held.user_header();
        assert_eq!(
            (got.stamp, got.produce_us, got.width, got.height),
            (header(3).stamp, 17, 8, 6)
        );
        assert_eq!(got.pixel_format, PixelFormat::Bgr8 as u32);
        assert!(got.published_ns >= before);
        {
            let view = subscriber.view(&held).unwrap().unwrap();
            assert!(view.image().data_bytes().unwrap().iter().all(|&b| b == 7));
        }
        // The reader holds frame 3; frame 4 waits for it; frame 5 is written ahead.
        let waiting = write(4).unwrap().unwrap();
        publisher.send_frame(waiting, header(4)).unwrap();
        let ahead = write(5).unwrap().unwrap();
        // Dropped unsent: the loan goes back, and nothing reaches the reader.
        drop(ahead);
        let again = write(6).unwrap().unwrap();
        drop(held);
        let next = subscriber.receive_newest().unwrap().unwrap();
        assert_eq!(next.user_header().stamp.sequence, 4);
        drop(next);
        publisher.send_frame(again, header(6)).unwrap();
        let last = subscriber.receive_newest().unwrap().unwrap();
        assert_eq!(last.user_header().stamp.sequence, 6);
        assert!(subscriber.receive_newest().unwrap().is_none());
    }

    #[cfg(feature = "opencv")]
    #[test]
    fn kept_headers_show_each_frame_where_it_lies() {
        use opencv::core::{CV_8UC3, Mat, MatTrait, MatTraitConst, MatTraitConstManual, Scalar};

        let prefix = format!("pcm_headers_{}_", std::process::id());
        let camera: CameraId = "headers".parse().unwrap();
        let node = node(&prefix, "both");
        let topic = frames_topic(&node, &camera).unwrap();
        let subscriber = topic.subscriber().unwrap();
        let publisher = topic.publisher(8 * 6 * 3).unwrap();
        let publish = |sequence: u64, width: u32, height: u32| {
            publisher
                .publish_bgr::<Failed>(
                    width,
                    height,
                    |image| {
                        image.set_to(&Scalar::all(sequence as f64), &opencv::core::no_array())?;
                        Ok(true)
                    },
                    || FrameHeader {
                        stamp: FrameStamp {
                            sequence,
                            capture_ns: 1,
                        },
                        ..FrameHeader::default()
                    },
                )
                .unwrap()
        };
        let mut places = std::collections::BTreeSet::new();
        let mut held = None;
        for sequence in 0..40u64 {
            // Every fifth frame smaller: the same slots with another layout.
            let (width, height) = if sequence % 5 == 4 { (4, 2) } else { (8, 6) };
            // Every other frame is written while the reader still holds the one before, so
            // it lies in another slot.
            if sequence % 2 == 0 {
                drop(held.take());
            }
            assert!(publish(sequence, width, height));
            // Let go before the receive: a frame reader borrows one sample at a time.
            drop(held.take());
            let sample = subscriber.receive_newest().unwrap().unwrap();
            {
                let view = subscriber.view(&sample).unwrap().unwrap();
                let image = view.image();
                assert_eq!((image.cols(), image.rows()), (width as i32, height as i32));
                assert_eq!(image.data(), sample.payload().as_ptr(), "frame {sequence}");
                assert!(
                    image
                        .data_bytes()
                        .unwrap()
                        .iter()
                        .all(|&b| b == sequence as u8),
                    "frame {sequence} read back wrong"
                );
                places.insert(image.data() as usize);
                // A second view while the first is held: a header of its own, the same
                // pixels.
                let second = subscriber.view(&sample).unwrap().unwrap();
                assert_eq!(second.image().data(), image.data());
            }
            held = Some(sample);
        }
        drop(held);
        assert!(places.len() > 1, "every frame lay in one slot: {places:?}");
        // A writer that gives the frame a buffer of its own.
        let refused = publisher.publish_bgr::<Failed>(
            8,
            6,
            |image| {
                *image = Mat::new_rows_cols_with_default(6, 8, CV_8UC3, Scalar::all(7.0))?;
                Ok(true)
            },
            FrameHeader::default,
        );
        let Err(Failed::OpenCv(e)) = refused else {
            panic!("a replaced Mat was not refused: {refused:?}");
        };
        let message = e.to_string();
        assert!(
            message.contains("written outside its shared-memory sample"),
            "{message}"
        );
        // The slot's header is made again: the next frames are written into their samples.
        for sequence in 100..110u64 {
            assert!(publish(sequence, 8, 6));
            let sample = subscriber.receive_newest().unwrap().unwrap();
            let view = subscriber.view(&sample).unwrap().unwrap();
            assert!(
                view.image()
                    .data_bytes()
                    .unwrap()
                    .iter()
                    .all(|&b| b == sequence as u8),
                "frame {sequence} after the refusal"
            );
        }
    }
}
