//! pitchcam benchmarks. Each writes JSON and measures its baseline in the same run, so that
//! ratios, not absolute figures from a shared machine, carry the result.

pub mod bridge;
pub mod cameras;
pub mod decode;
pub mod director;
pub mod framing;
pub mod models;
pub mod render;
pub mod tracking;
pub mod transport;
pub mod vision;

/// Writes a benchmark's results to `path` (when given), then prints them: the file comes
/// first, and a closed stdout is not fatal (the results are in the file).
pub fn write_then_print(path: Option<&std::path::Path>, text: &str) -> anyhow::Result<()> {
    use anyhow::Context as _;
    use std::io::Write as _;
    if let Some(path) = path {
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let _ = writeln!(std::io::stdout(), "{text}");
    Ok(())
}
