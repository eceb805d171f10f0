//! The `pitchcam` command line: `run` starts and supervises a pipeline and reports its
//! latency; `bench` measures the transport.

pub mod director;
pub mod framing;
pub mod imitate;
pub mod learn;
pub mod metrics;
pub mod plot;
pub mod priority;
pub mod report;
pub mod several;
pub mod sim;
pub mod status_line;
pub mod supervise;
pub mod supervise_director;
pub mod tracking_eval;
pub mod vision_eval;

pub use report::Report;
pub use supervise::{RunOptions, Supervisor};

pub use pitchcam_runtime::parse_size;

/// Root mean square of `values` (0 for none).
pub(crate) fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

/// `v` rounded to `digits` decimals, for reports.
pub(crate) fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

/// Where the service binaries are: `--bin-dir`, or beside this executable.
pub fn bin_dir(given: Option<std::path::PathBuf>) -> anyhow::Result<std::path::PathBuf> {
    use anyhow::Context as _;
    match given {
        Some(d) => Ok(d),
        None => std::env::current_exe()
            .context("cannot find this executable")?
            .parent()
            .map(std::path::PathBuf::from)
            .context("executable has no directory"),
    }
}

/// A progress bar on a terminal (hidden when stderr is not one, as in CI and scripts).
pub fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::new(len)
    } else {
        indicatif::ProgressBar::hidden()
    };
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{prefix} [{bar:40}] {pos}/{len} frames ({per_sec}, {eta} left)",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(what.to_owned());
    bar
}

/// Writes `text` to standard output, ignoring a stdout that is closed or broken (`pitchcam
/// run | head`): what matters was written to files before, and printing is never a reason
/// to fail or panic.
pub fn print_quietly(text: &str) {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|()| out.flush());
}
