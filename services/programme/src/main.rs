use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Records the programme: follows the director's choice on pitchcam/programme and writes the
/// picture of the camera on air, as it delivers its frames, to one video file (H.264),
/// scaled to --size and labelled with its camera. Ends when every camera's stream has ended,
/// or on SIGINT/SIGTERM, the file finished either way.
#[derive(Debug, Parser)]
#[command(name = "pitchcam-programme", version)]
struct Cli {
    /// A pipeline configuration whose camera may be on air (once per camera). Each needs
    /// `source.extra_frame_readers = 1`: the recorder is one more reader of its frames.
    #[arg(long, required = true)]
    config: Vec<PathBuf>,
    /// The recording (.mp4 or .mkv).
    #[arg(long)]
    out: PathBuf,
    /// Its size, WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x720", value_parser = pitchcam_runtime::parse_size)]
    size: (u32, u32),
    /// Its frame rate (the cameras' own).
    #[arg(long, default_value_t = 25.0, allow_negative_numbers = true)]
    fps: f64,
    /// Write what was recorded here as JSON when it stops.
    #[arg(long)]
    stats: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let _log = pitchcam_runtime::service::init_tracing();
    let options = pitchcam_programme::RecordOptions {
        configs: cli.config,
        out: cli.out,
        width: cli.size.0,
        height: cli.size.1,
        fps: cli.fps,
    };
    match pitchcam_programme::run(&options) {
        Ok(recorded) => {
            if let Some(path) = &cli.stats
                && let Err(e) = pitchcam_programme::write_stats(path, &recorded)
            {
                pitchcam_runtime::service::print_error("pitchcam-programme", &e);
                return ExitCode::from(2);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            pitchcam_runtime::service::print_error("pitchcam-programme", &e);
            ExitCode::from(2)
        }
    }
}
