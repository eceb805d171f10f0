//! Plots with `plotters`: the imitation's pan, tilt and field of view against time, for the
//! cameraman and each mode of the robot.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context, anyhow};
use plotters::prelude::*;

use crate::imitate::Pose;

/// Where the plot's font is read from (Debian's fonts-dejavu-core, which `scripts/setup`
/// installs).
pub const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

fn font() -> anyhow::Result<()> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let bytes = std::fs::read(FONT).map_err(|e| {
                format!("cannot read the plot font {FONT} ({e}): install fonts-dejavu-core")
            })?;
            plotters::style::register_font(
                "sans-serif",
                FontStyle::Normal,
                Box::leak(bytes.into_boxed_slice()),
            )
            .map_err(|_| format!("{FONT} is not a font plotters can use"))
        })
        .clone()
        .map_err(|e| anyhow!(e))
}

/// The series' legend, in every plot's style.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
}

/// Writes the finished plot to `path`.
fn write(
    root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    path: &Path,
) -> anyhow::Result<()> {
    root.present()
        .map_err(|e| anyhow!("plot {}: {e}", path.display()))
        .with_context(|| format!("cannot write {}", path.display()))
}

/// A panel: its label and the value it plots.
type Axis = (&'static str, fn(&Pose) -> f64);

/// Writes a PNG of pan, tilt and field of view against time: the cameraman (black, when
/// there is truth) and each mode's robot.
pub fn trajectories(
    path: &Path,
    truth: Option<&[Pose]>,
    modes: &BTreeMap<String, Vec<Pose>>,
    frames: usize,
    fps: f64,
) -> anyhow::Result<()> {
    font()?;
    let root = BitMapBackend::new(path, (1400, 1050)).into_drawing_area();
    let draw = |e: &dyn std::fmt::Display| anyhow!("plot {}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| draw(&e))?;
    let panels = root.split_evenly((3, 1));
    let colours = [
        RGBColor(214, 39, 40),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
    ];
    let axes: [Axis; 3] = [
        ("pan (deg)", |p| p.pan_deg),
        ("tilt (deg)", |p| p.tilt_deg),
        ("field of view (deg)", |p| p.fov_deg),
    ];
    let t_end = (frames.max(2) as f64 - 1.0) / fps;
    for (panel, (label, value)) in panels.iter().zip(axes) {
        let mut all = modes.values().flatten().map(value).collect::<Vec<_>>();
        if let Some(t) = truth {
            all.extend(t.iter().take(frames).map(value));
        }
        let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if lo.is_finite() && hi > lo {
            let pad = (hi - lo) * 0.05;
            (lo - pad, hi + pad)
        } else {
            (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0)
        };
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(|e| draw(&e))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(label)
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| draw(&e))?;
        if let Some(t) = truth {
            chart
                .draw_series(LineSeries::new(
                    t.iter()
                        .take(frames)
                        .map(|p| (p.frame as f64 / fps, value(p))),
                    BLACK.stroke_width(2),
                ))
                .map_err(|e| draw(&e))?
                .label("cameraman")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2))
                });
        }
        for ((name, poses), colour) in modes.iter().zip(colours) {
            chart
                .draw_series(LineSeries::new(
                    poses.iter().map(|p| (p.frame as f64 / fps, value(p))),
                    colour.stroke_width(1),
                ))
                .map_err(|e| draw(&e))?
                .label(format!("robot, {name}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        legend(&mut chart).map_err(|e| draw(&e))?;
    }
    write(&root, path)
}

/// One line of a framing plot: its label, colour, and (time, value) points per panel.
#[derive(Debug)]
pub struct Line {
    pub label: String,
    pub colour: RGBColor,
    /// Per panel (pan, field of view): the points, or none.
    pub panels: [Vec<(f64, f64)>; 2],
}

/// Writes a PNG of pan and field of view against time, one line per entry of `lines`.
pub fn framing(path: &Path, lines: &[Line]) -> anyhow::Result<()> {
    font()?;
    let root = BitMapBackend::new(path, (1600, 900)).into_drawing_area();
    let draw = |e: &dyn std::fmt::Display| anyhow!("plot {}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| draw(&e))?;
    let panels = root.split_evenly((2, 1));
    let labels = ["pan (deg)", "field of view (deg)"];
    let t_end = lines
        .iter()
        .flat_map(|l| l.panels.iter().flatten())
        .map(|p| p.0)
        .fold(1.0, f64::max);
    for (k, (panel, label)) in panels.iter().zip(labels).enumerate() {
        let values: Vec<f64> = lines
            .iter()
            .flat_map(|l| l.panels[k].iter().map(|p| p.1))
            .filter(|v| v.is_finite())
            .collect();
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if lo.is_finite() && hi > lo {
            let pad = (hi - lo) * 0.05;
            (lo - pad, hi + pad)
        } else {
            (-1.0, 1.0)
        };
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(|e| draw(&e))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(label)
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| draw(&e))?;
        for line in lines.iter().filter(|l| !l.panels[k].is_empty()) {
            let colour = line.colour;
            chart
                .draw_series(LineSeries::new(
                    line.panels[k].iter().copied().filter(|p| p.1.is_finite()),
                    colour.stroke_width(1),
                ))
                .map_err(|e| draw(&e))?
                .label(line.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        legend(&mut chart).map_err(|e| draw(&e))?;
    }
    write(&root, path)
}

/// One programme of a timeline: its label, colour, and the camera on air per frame.
#[derive(Debug)]
pub struct Programme<'a> {
    pub label: String,
    pub colour: RGBColor,
    pub on_air: &'a [usize],
}

/// Writes a PNG of the camera on air against time for each programme, over the first
/// `secs` seconds at `fps`: one row per camera, each programme a step line offset a little
/// within the row.
pub fn timeline(
    path: &Path,
    cameras: &[String],
    programmes: &[Programme<'_>],
    fps: f64,
    secs: f64,
) -> anyhow::Result<()> {
    font()?;
    let root = BitMapBackend::new(path, (1600, 500)).into_drawing_area();
    let draw = |e: &dyn std::fmt::Display| anyhow!("plot {}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| draw(&e))?;
    let rows = cameras.len() as f64;
    let names = cameras.to_vec();
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(110)
        .build_cartesian_2d(0.0..secs, -0.5..rows - 0.5)
        .map_err(|e| draw(&e))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_labels(cameras.len())
        .y_label_formatter(&move |y: &f64| {
            let i = y.round();
            if (y - i).abs() < 0.01 && i >= 0.0 {
                names.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| draw(&e))?;
    let frames = (secs * fps).round() as usize;
    let lanes = programmes.len().max(1) as f64;
    for (k, p) in programmes.iter().enumerate() {
        let offset = (k as f64 - (lanes - 1.0) / 2.0) * 0.12;
        let mut points = Vec::new();
        for (f, &camera) in p.on_air.iter().take(frames).enumerate() {
            let (t, y) = (f as f64 / fps, camera as f64 + offset);
            if let Some(&(_, last_y)) = points.last()
                && last_y != y
            {
                points.push((t, last_y));
            }
            points.push((t, y));
        }
        let colour = p.colour;
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(3)))
            .map_err(|e| draw(&e))?
            .label(p.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            });
    }
    legend(&mut chart).map_err(|e| draw(&e))?;
    write(&root, path)
}
