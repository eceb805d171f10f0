//! No allocation per frame on the frame path: the grabber's raw delivery into a loaned
//! sample and its send, vision's receive and analysis into a features message, and
//! control's command, each counted over 500 frames after 25 of warm-up.
//!
//! The count is of every heap allocation the measuring thread makes, Rust's and C++'s alike
//! (OpenCV's `Mat` headers, `std::vector`s): this binary defines `malloc` and its siblings,
//! which the dynamic linker then binds for every library in the process, and forwards them
//! to glibc's own (`__libc_malloc`...). Only the measuring thread is counted: iceoryx2's and
//! the registration's threads allocate as they please. No test harness (`harness = false`):
//! its threads would be counted with ours.

use std::ffi::{c_int, c_void};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use opencv::core::{CV_8UC3, Mat, MatTraitConst, MatTraitConstManual, Scalar};
use pitchcam_control::{Controller, Inverse};
use pitchcam_grabber::raw::{Given, RawFrames};
use pitchcam_messages::{CameraId, Features, FrameHeader, FrameStamp, frames_topic};
use pitchcam_runtime::config::{CameraHeadConfig, ControlConfig, VisionConfig};
use pitchcam_runtime::monotonic_ns;
use pitchcam_sim::{SimConfig, SimFeed};
use pitchcam_vision::{FeaturesTiming, Vision, features_message};

unsafe extern "C" {
    fn __libc_malloc(size: usize) -> *mut c_void;
    fn __libc_calloc(n: usize, size: usize) -> *mut c_void;
    fn __libc_realloc(p: *mut c_void, size: usize) -> *mut c_void;
    fn __libc_memalign(align: usize, size: usize) -> *mut c_void;
    fn __libc_free(p: *mut c_void);
}

/// The measuring thread (`pthread_self`), 0 when nothing is measured.
static MEASURED: AtomicUsize = AtomicUsize::new(0);
static COUNT: AtomicU64 = AtomicU64::new(0);

fn note() {
    let watched = MEASURED.load(Ordering::Relaxed);
    // SAFETY: pthread_self only reads the thread pointer; it never allocates.
    if watched != 0 && watched == unsafe { libc_pthread_self() } {
        COUNT.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe extern "C" {
    #[link_name = "pthread_self"]
    fn libc_pthread_self() -> usize;
}

/// # Safety
/// glibc's `malloc`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn malloc(size: usize) -> *mut c_void {
    note();
    // SAFETY: forwarded as it came.
    unsafe { __libc_malloc(size) }
}

/// # Safety
/// glibc's `calloc`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn calloc(n: usize, size: usize) -> *mut c_void {
    note();
    // SAFETY: forwarded as it came.
    unsafe { __libc_calloc(n, size) }
}

/// # Safety
/// glibc's `realloc`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn realloc(p: *mut c_void, size: usize) -> *mut c_void {
    note();
    // SAFETY: forwarded as it came.
    unsafe { __libc_realloc(p, size) }
}

/// # Safety
/// glibc's `free`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn free(p: *mut c_void) {
    // SAFETY: forwarded as it came.
    unsafe { __libc_free(p) }
}

/// # Safety
/// glibc's `memalign`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn memalign(align: usize, size: usize) -> *mut c_void {
    note();
    // SAFETY: forwarded as it came.
    unsafe { __libc_memalign(align, size) }
}

/// # Safety
/// glibc's `aligned_alloc`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn aligned_alloc(align: usize, size: usize) -> *mut c_void {
    note();
    // SAFETY: forwarded as it came.
    unsafe { __libc_memalign(align, size) }
}

/// # Safety
/// glibc's `posix_memalign`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn posix_memalign(out: *mut *mut c_void, align: usize, size: usize) -> c_int {
    note();
    // SAFETY: forwarded as it came; `out` is the caller's.
    let p = unsafe { __libc_memalign(align, size) };
    if p.is_null() {
        return 12; // ENOMEM
    }
    // SAFETY: the caller passes where to write the pointer.
    unsafe { *out = p };
    0
}

/// Counts the measuring thread's allocations while `f` runs.
fn counted<T>(f: impl FnOnce() -> T) -> (T, u64) {
    // SAFETY: see `note`.
    MEASURED.store(unsafe { libc_pthread_self() }, Ordering::SeqCst);
    let before = COUNT.load(Ordering::SeqCst);
    let out = f();
    let after = COUNT.load(Ordering::SeqCst);
    MEASURED.store(0, Ordering::SeqCst);
    (out, after - before)
}

const WIDTH: u32 = 1920;
const HEIGHT: u32 = 1080;
const WARMUP: u64 = 25;
const FRAMES: u64 = 500;
/// Frames in the raw file the grabber loops over.
const RAW_FRAMES: u64 = 8;

/// Allocations per stage over the measured frames.
#[derive(Debug, Default)]
struct Counts {
    grabber: u64,
    vision_receive: u64,
    vision: u64,
    /// Vision's analysis of the same frames given as NV12 (a card's own format).
    vision_nv12: u64,
    control: u64,
}

fn main() -> anyhow::Result<()> {
    // The counter must see an allocation of Rust's and of OpenCV's, or the interposition
    // did not take and every zero below would mean nothing.
    let (v, n) = counted(|| std::hint::black_box(vec![1u8; 64]));
    drop(v);
    anyhow::ensure!(n >= 1, "a Rust allocation was not counted ({n})");
    let (m, n) = counted(|| Mat::new_rows_cols_with_default(4, 4, CV_8UC3, Scalar::all(0.0)));
    drop(m);
    anyhow::ensure!(n >= 1, "an OpenCV allocation was not counted ({n})");

    opencv::core::set_num_threads(1)?;
    let dir = tempfile::tempdir()?;
    let mut feed = SimFeed::new(&SimConfig::new(WIDTH, HEIGHT, 50.0, 1))?;
    let mut rendered =
        Mat::new_rows_cols_with_default(HEIGHT as i32, WIDTH as i32, CV_8UC3, Scalar::all(0.0))?;
    // The grabber's source: a raw BGR file, as a capture card would deliver it.
    let raw_path = dir.path().join("feed.bgr");
    let mut raw = Vec::new();
    let mut card = SimFeed::new(&SimConfig::new(WIDTH, HEIGHT, 50.0, 2))?;
    for i in 0..RAW_FRAMES {
        card.render(i, &mut rendered)?;
        raw.extend_from_slice(rendered.data_bytes()?);
    }
    std::fs::write(&raw_path, &raw)?;
    drop(raw);
    let frames = RawFrames::open(
        &raw_path,
        Given {
            width: Some(WIDTH),
            height: Some(HEIGHT),
            fps: Some(50.0),
        },
        pitchcam_runtime::config::FramePixels::Bgr,
    )?;

    let prefix = format!("pct_{}_alloc_", std::process::id());
    // Declared before the node, so dropped after it: nothing of the prefix is left.
    let _leftovers = pitchcam_runtime::ipc::LeftoversRemoved::on_drop(&prefix);
    let node = pitchcam_runtime::ipc::node_with_prefix("allocations", &prefix)?;
    let camera = CameraId::new("alloc")?;
    let topic = frames_topic(&node, &camera)?;
    let publisher = topic.publisher(WIDTH as usize * HEIGHT as usize * 3)?;
    let subscriber = topic.subscriber()?;

    let mut vision = Vision::new(&VisionConfig::default())?;
    // As the worker does: the registration's full search runs on its own thread.
    vision.search_in_background()?;
    let mut vision_nv12 = Vision::new(&VisionConfig::default())?;
    let mut nv12 = Mat::default();
    let control_config = ControlConfig::default();
    let mut controller = Controller::new(
        Inverse::from_config(&control_config)?,
        &control_config,
        CameraHeadConfig::default().start_fov_deg,
    );

    let mut counts = Counts::default();
    let mut commands = 0u64;
    for sequence in 0..WARMUP + FRAMES {
        let measured = sequence >= WARMUP;
        let (sent, grabber) = counted(|| {
            publisher.publish_bgr::<anyhow::Error>(
                WIDTH,
                HEIGHT,
                |image| {
                    frames.produce(sequence, image)?;
                    Ok(true)
                },
                || FrameHeader {
                    stamp: FrameStamp {
                        sequence,
                        capture_ns: monotonic_ns(),
                    },
                    fps_millihertz: 50_000,
                    camera,
                    ..FrameHeader::default()
                },
            )
        });
        anyhow::ensure!(sent?, "frame {sequence} was not sent");
        // Vision's input: the simulated match moving on (rendered outside the count).
        feed.render(sequence, &mut rendered)?;
        let (received, vision_receive) = counted(|| -> anyhow::Result<FrameHeader> {
            let sample = subscriber
                .receive_newest()?
                .ok_or_else(|| anyhow::anyhow!("frame {sequence} did not arrive"))?;
            let view = subscriber.view(&sample)??;
            anyhow::ensure!(
                view.image().cols() == WIDTH as i32,
                "a frame of another size"
            );
            Ok(*view.header())
        });
        let header = received?;
        let (features, vision_count) = counted(|| -> anyhow::Result<Features> {
            let analysis = vision.analyse(&rendered, pitchcam_messages::PixelFormat::Bgr8)?;
            Ok(features_message(
                &header,
                analysis,
                FeaturesTiming {
                    received_ns: monotonic_ns(),
                    skipped_total: 0,
                    span_frames: 1,
                },
            ))
        });
        let features = features?;
        pitchcam_messages::from_bgr(&rendered, pitchcam_messages::PixelFormat::Nv12, &mut nv12)?;
        let (analysed, vision_nv12_count) = counted(|| {
            vision_nv12
                .analyse(&nv12, pitchcam_messages::PixelFormat::Nv12)
                .map(|_| ())
        });
        analysed?;
        let (command, control) = counted(|| controller.command(&features));
        if command.stamp.sequence == sequence {
            commands += 1;
        }
        if measured {
            counts.grabber += grabber;
            counts.vision_receive += vision_receive;
            counts.vision += vision_count;
            counts.vision_nv12 += vision_nv12_count;
            counts.control += control;
        }
    }
    let per_frame = |n: u64| n as f64 / FRAMES as f64;
    println!(
        "allocations per frame over {FRAMES} frames of {WIDTH}x{HEIGHT} after {WARMUP} of warm-up: grabber {:.2}, vision receive {:.2}, vision {:.2} (from NV12 {:.2}), control {:.2} ({commands} commands)",
        per_frame(counts.grabber),
        per_frame(counts.vision_receive),
        per_frame(counts.vision),
        per_frame(counts.vision_nv12),
        per_frame(counts.control),
    );
    anyhow::ensure!(
        commands == WARMUP + FRAMES,
        "{commands} commands for {} frames",
        WARMUP + FRAMES
    );
    // Control's command from a features message: nothing.
    anyhow::ensure!(
        counts.control == 0,
        "control allocated {} times",
        counts.control
    );
    // The grabber's frame: iceoryx2 0.10's slice loan allocates once inside iceoryx2;
    // nothing else (the OpenCV `Mat` header over each sample slot is made once and kept by
    // the publisher). The receive: nothing (the subscriber keeps its headers likewise).
    anyhow::ensure!(
        counts.grabber <= FRAMES,
        "the grabber allocated {} times, more than iceoryx2's loan",
        counts.grabber
    );
    anyhow::ensure!(
        counts.vision_receive == 0,
        "vision's receive allocated {} times",
        counts.vision_receive
    );
    // Vision: no call allocates on every frame any more. What is left is its buffers
    // growing to the largest scene so far (a `Vec` doubling when a frame has more border
    // points, regions or players than any before: 0.03 a frame over these 500, fewer the
    // longer the run). 0.1 a frame at most: one allocation every tenth frame on top of that
    // growth fails, and so does any on every frame (11 a frame before the pitch region's
    // hull, fill, outline and shot test were worked out in Rust, 103 and 104 before the
    // masks, the colour model's arithmetic, the cut test's distance and KLT's pyramid; 830
    // and 786 before the player finder labelled and eroded its regions in Rust).
    for (format, count) in [("BGR", counts.vision), ("NV12", counts.vision_nv12)] {
        anyhow::ensure!(
            per_frame(count) <= 0.1,
            "vision allocated {:.2} times a frame from {format}, more than 0.1",
            per_frame(count)
        );
    }
    Ok(())
}
