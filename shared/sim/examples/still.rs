//! Renders one still of the simulated feed and times the renderer: `cargo run --release
//! --example still -- OUT.png [T_SECS]`.
use opencv::core::{CV_8UC3, Mat, Scalar, Vector};
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).cloned().unwrap_or_else(|| "still.png".into());
    let t: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    opencv::core::set_num_threads(1)?;
    let mut feed = pitchcam_sim::SimFeed::new(1280, 720, 50.0, 1)?;
    let mut img = Mat::new_rows_cols_with_default(720, 1280, CV_8UC3, Scalar::all(0.0))?;
    let start = std::time::Instant::now();
    let n = 100;
    for i in 0..n {
        feed.render((t * 50.0) as u64 + i, &mut img)?;
    }
    println!(
        "{:.2} ms per frame",
        start.elapsed().as_secs_f64() * 1000.0 / n as f64
    );
    feed.render((t * 50.0) as u64, &mut img)?;
    opencv::imgcodecs::imwrite(&out, &img, &Vector::new())?;
    Ok(())
}
