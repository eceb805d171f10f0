//! Live counters: each process of a supervised pipeline keeps its counters in an iceoryx2
//! blackboard that the supervisor created for that one process incarnation, updated after
//! every frame. The supervisor reads them whenever it wants (at a crash, at the end), so a
//! process killed with `kill -9` still leaves exact counts behind; a restarted process reads
//! its predecessor's board to carry on where it stopped (the grabber's next frame, the
//! simulated head's pose).

use iceoryx2::node::Node;
use iceoryx2::port::reader::Reader;
use iceoryx2::port::writer::Writer;
use iceoryx2::prelude::{ZeroCopySend, ipc};
use iceoryx2::service::port_factory::blackboard::PortFactory;

use crate::topic::service_name;

/// The one key of a live board.
const KEY: u64 = 0;

/// No sequence yet (in `first_sequence` and `last_sequence`).
pub const NO_SEQUENCE: u64 = u64::MAX;

/// One process incarnation's counters, as it keeps them in shared memory.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pitchcam::LiveCounters/v5")]
pub struct LiveCounters {
    /// Messages received, published, skipped for a newer one, refused as malformed.
    pub received: u64,
    pub published: u64,
    pub skipped: u64,
    pub rejected: u64,
    /// Commands that came later than the budget after capture (camera).
    pub over_budget: u64,
    /// The first and last input sequence processed ([`NO_SEQUENCE`] before the first).
    pub first_sequence: u64,
    pub last_sequence: u64,
    /// The capture time of the last input processed.
    pub last_capture_ns: u64,
    /// When the process published (or, for the camera, applied) its first and last output,
    /// in CLOCK_MONOTONIC ns (0: none yet), and the longest time between two outputs.
    pub first_output_ns: u64,
    pub last_output_ns: u64,
    pub longest_gap_ns: u64,
    /// The simulated head's pose after the last command (camera; valid when `has_pose` is 1).
    pub pan_deg: f64,
    pub tilt_deg: f64,
    pub fov_deg: f64,
    pub has_pose: u32,
    /// Times the source (a live stream) was opened again after a stall (grabber).
    pub reopens: u32,
    /// 1 once the process saw the end of the stream: its exit is then the pipeline's end,
    /// not a failure.
    pub ended: u32,
    /// Grabber: frames a live source delivered that were dropped to catch up with it.
    pub dropped_at_source: u64,
    /// Grabber: frames a live stream's presentation times skip (lost before the grabber).
    pub missing_in_stream: u64,
    /// Grabber: how long the last frame waited in the source's queue, and the longest wait.
    pub source_queue_ns: u64,
    pub source_queue_max_ns: u64,
    /// Consumers: messages that never arrived because the subscriber's buffer overflowed
    /// (sequence gaps while the publisher went on), apart from those lost in a crash.
    pub overflowed: u64,
    /// Consumers: messages of a sequence already seen, dropped (a restarted publisher).
    pub duplicates: u64,
    /// Camera: commands refused at the boundary (a value not finite), and commands cut
    /// short by a limit (a soft range limit, or the slew of a speed change).
    pub refused: u64,
    pub limited: u64,
    /// Camera, VISCA: the link's retries, messages given up (timeouts), error replies, and
    /// when the camera last answered (CLOCK_MONOTONIC ns; 0: no VISCA link).
    pub link_retries: u64,
    pub link_timeouts: u64,
    pub link_error_replies: u64,
    pub link_last_reply_ns: u64,
    /// Camera, a robot filming a simulated match on its own: its poses judged against the
    /// cameraman's (frames judged, those at the good IoU or better, the sum of their
    /// footprint IoUs and of their pan errors' sizes, the last IoU; NaN before the first).
    pub framing_frames: u64,
    pub framing_good: u64,
    pub framing_iou_sum: f64,
    pub framing_abs_pan_error_sum_deg: f64,
    pub framing_last_iou: f64,
    /// Which inputs were skipped for a newer one: the first and last sequence of each run,
    /// the first `skipped_runs_kept` entries valid (at most [`MAX_SKIPPED_RUNS`]; `skipped`
    /// counts them all).
    pub skipped_runs: [[u64; 2]; MAX_SKIPPED_RUNS],
    pub skipped_runs_kept: u32,
}

/// Runs of skipped inputs a process keeps, first and last sequence each; later runs are
/// counted only.
pub const MAX_SKIPPED_RUNS: usize = 32;

impl Default for LiveCounters {
    fn default() -> Self {
        Self {
            received: 0,
            published: 0,
            skipped: 0,
            rejected: 0,
            over_budget: 0,
            first_sequence: NO_SEQUENCE,
            last_sequence: NO_SEQUENCE,
            last_capture_ns: 0,
            first_output_ns: 0,
            last_output_ns: 0,
            longest_gap_ns: 0,
            pan_deg: 0.0,
            tilt_deg: 0.0,
            fov_deg: 0.0,
            has_pose: 0,
            reopens: 0,
            ended: 0,
            dropped_at_source: 0,
            missing_in_stream: 0,
            source_queue_ns: 0,
            source_queue_max_ns: 0,
            overflowed: 0,
            duplicates: 0,
            refused: 0,
            limited: 0,
            link_retries: 0,
            link_timeouts: 0,
            link_error_replies: 0,
            link_last_reply_ns: 0,
            framing_frames: 0,
            framing_good: 0,
            framing_iou_sum: 0.0,
            framing_abs_pan_error_sum_deg: 0.0,
            framing_last_iou: f64::NAN,
            skipped_runs: [[0; 2]; MAX_SKIPPED_RUNS],
            skipped_runs_kept: 0,
        }
    }
}

impl LiveCounters {
    /// The first and last sequence processed, if any.
    pub fn sequences(&self) -> Option<(u64, u64)> {
        (self.last_sequence != NO_SEQUENCE).then_some((self.first_sequence, self.last_sequence))
    }

    /// The runs of skipped inputs kept.
    pub fn skipped_runs(&self) -> &[[u64; 2]] {
        let kept = (self.skipped_runs_kept as usize).min(MAX_SKIPPED_RUNS);
        &self.skipped_runs[..kept]
    }
}

/// Why a live board could not be created, opened or used.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("{name:?} is not a valid service name")]
    InvalidName { name: String },
    #[error("cannot create live board {name}: {detail}")]
    Create { name: String, detail: String },
    #[error("cannot open live board {name}: {detail}")]
    Open { name: String, detail: String },
}

/// Service name of the live board of one process incarnation.
pub fn live_service_name(camera: &crate::CameraId, slot: usize, generation: u32) -> String {
    format!("pitchcam/{camera}/live/{slot}/{generation}")
}

fn name_of(name: &str) -> Result<iceoryx2::prelude::ServiceName, LiveError> {
    service_name(name).map_err(|_| LiveError::InvalidName {
        name: name.to_owned(),
    })
}

/// The supervisor's side: it creates the board before it starts the process, so the board
/// outlives the process, and reads it.
#[derive(Debug)]
pub struct LiveBoard {
    name: String,
    _service: PortFactory<ipc::Service, u64>,
    reader: Reader<ipc::Service, u64>,
}

impl LiveBoard {
    pub fn create(node: &Node<ipc::Service>, name: &str) -> Result<Self, LiveError> {
        let create = |detail: String| LiveError::Create {
            name: name.to_owned(),
            detail,
        };
        let service = node
            .service_builder(&name_of(name)?)
            .blackboard_creator::<u64>()
            .max_readers(4)
            .max_nodes(4)
            .add::<LiveCounters>(KEY, LiveCounters::default())
            .create()
            .map_err(|e| create(format!("{e:?}")))?;
        let reader = service
            .reader_builder()
            .create()
            .map_err(|e| create(format!("{e:?}")))?;
        Ok(Self {
            name: name.to_owned(),
            _service: service,
            reader,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The counters as the process last wrote them.
    pub fn read(&self) -> LiveCounters {
        // The entry was added at creation, with this type, so it is there.
        match self.reader.entry::<LiveCounters>(&KEY) {
            Ok(entry) => *entry.get(),
            Err(_) => LiveCounters::default(),
        }
    }
}

/// A process's side: it writes its counters after every frame.
pub struct LiveWriter {
    // The entry handle keeps its writer port alive.
    entry: iceoryx2::port::writer::EntryHandleMut<ipc::Service, u64, LiveCounters>,
    _writer: Writer<ipc::Service, u64>,
    _service: PortFactory<ipc::Service, u64>,
}

impl core::fmt::Debug for LiveWriter {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LiveWriter").finish_non_exhaustive()
    }
}

fn open(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<PortFactory<ipc::Service, u64>, LiveError> {
    node.service_builder(&name_of(name)?)
        .blackboard_opener::<u64>()
        .open()
        .map_err(|e| LiveError::Open {
            name: name.to_owned(),
            detail: format!("{e:?}"),
        })
}

impl LiveWriter {
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, LiveError> {
        let failed = |detail: String| LiveError::Open {
            name: name.to_owned(),
            detail,
        };
        let service = open(node, name)?;
        let writer = service
            .writer_builder()
            .create()
            .map_err(|e| failed(format!("{e:?}")))?;
        let entry = writer
            .entry::<LiveCounters>(&KEY)
            .map_err(|e| failed(format!("{e:?}")))?;
        Ok(Self {
            entry,
            _writer: writer,
            _service: service,
        })
    }

    pub fn write(&self, counters: LiveCounters) {
        self.entry.update_with_copy(counters);
    }
}

/// Reads another incarnation's board once (a restarted process reads its predecessor's).
pub fn read_board(node: &Node<ipc::Service>, name: &str) -> Result<LiveCounters, LiveError> {
    let service = open(node, name)?;
    let reader = service
        .reader_builder()
        .create()
        .map_err(|e| LiveError::Open {
            name: name.to_owned(),
            detail: format!("{e:?}"),
        })?;
    let entry = reader
        .entry::<LiveCounters>(&KEY)
        .map_err(|e| LiveError::Open {
            name: name.to_owned(),
            detail: format!("{e:?}"),
        })?;
    Ok(*entry.get())
}
