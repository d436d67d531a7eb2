//! The SVG plot (plotters): one run's latency p99 per second against its tick p99, a
//! sweep's p99 curves by scene size against the 60 Hz budget, or a soak's panels (RSS, fds,
//! threads, database over minutes, each with its fitted line).

use std::ops::Range;
use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::BoxError;
use crate::report::RunSummary;

/// A chart of f64 on both axes drawn into the SVG.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A sweep's series: legend, colour, the value of a run.
type Series<'a> = (&'a str, RGBColor, fn(&RunSummary) -> f64);

/// Writes the plot of these runs: over time for one run, by scene size for a sweep.
pub fn plot(path: &Path, runs: &[RunSummary]) -> Result<(), BoxError> {
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    if let [r] = runs {
        plot_run(&root, r)?;
    } else {
        plot_sweep(&root, runs)?;
    }
    root.present()?;
    Ok(())
}

/// One panel of a soak's plot: a series over minutes and its fitted line.
pub struct Panel {
    /// The panel's caption.
    pub title: String,
    /// The y axis' unit.
    pub unit: String,
    /// `(minute, value)` of every sample.
    pub points: Vec<(f64, f64)>,
    /// The least-squares line over the slope window: its two ends.
    pub fit: Option<((f64, f64), (f64, f64))>,
}

/// Writes the soak's panels two by two under one caption.
pub fn plot_panels(path: &Path, caption: &str, panels: &[Panel]) -> Result<(), BoxError> {
    let root = SVGBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(caption, ("sans-serif", 20))?;
    for (area, p) in root.split_evenly((2, 2)).iter().zip(panels) {
        draw_panel(area, p)?;
    }
    root.present()?;
    Ok(())
}

/// One panel: the samples as a line from 0, the fit in red over its window.
fn draw_panel(area: &DrawingArea<SVGBackend<'_>, Shift>, p: &Panel) -> Result<(), BoxError> {
    let xmax = p.points.iter().map(|q| q.0).fold(1.0 / 60.0, f64::max);
    let top = axis_top(p.points.iter().map(|q| q.1));
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 14))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..xmax, 0f64..top)?;
    chart
        .configure_mesh()
        .x_desc("minute")
        .y_desc(p.unit.as_str())
        .draw()?;
    chart.draw_series(LineSeries::new(p.points.iter().copied(), &BLUE))?;
    if let Some((a, b)) = p.fit {
        chart.draw_series(LineSeries::new([a, b], RED.stroke_width(2)))?;
    }
    Ok(())
}

/// One run: latency p99 of each second, and the tick p99 as a level line.
fn plot_run(root: &DrawingArea<SVGBackend<'_>, Shift>, r: &RunSummary) -> Result<(), BoxError> {
    let ys = &r.latency_p99_per_second_ms;
    let top = run_axis_top(r);
    let xmax = ys.len().max(1) as f64;
    let caption = format!(
        "rigstream-loadgen: {} characters, {} {} subscribers — latency p99 per second",
        r.characters, r.subscribers, r.transport
    );
    let mut chart = chart(root, &caption, 0f64..xmax, top, "second")?;
    chart
        .draw_series(LineSeries::new(
            ys.iter().enumerate().map(|(i, y)| (i as f64, *y)),
            &BLUE,
        ))?
        .label("latency p99")
        .legend(legend_line(BLUE));
    chart
        .draw_series(LineSeries::new(
            [(0.0, r.tick_p99_ms), (xmax, r.tick_p99_ms)],
            &RED,
        ))?
        .label("tick p99")
        .legend(legend_line(RED));
    chart.configure_series_labels().border_style(BLACK).draw()?;
    Ok(())
}

/// A sweep: tick, idle tick and latency p99 by characters (lines through points), and the
/// 16.7 ms budget of a 60 Hz tick.
fn plot_sweep(
    root: &DrawingArea<SVGBackend<'_>, Shift>,
    runs: &[RunSummary],
) -> Result<(), BoxError> {
    let xmax = runs.iter().map(|r| r.characters).max().unwrap_or(1) as f64 * 1.05;
    let top = sweep_axis_top(runs);
    let caption = format!(
        "rigstream-loadgen: {} {} subscribers, p99 by scene size",
        runs[0].subscribers, runs[0].transport
    );
    let mut chart = chart(root, &caption, 0f64..xmax, top, "characters")?;
    let series: [Series; 3] = [
        ("tick p99", RED, |r| r.tick_p99_ms),
        ("idle tick p99", GREEN, |r| r.idle_tick_p99_ms),
        ("latency p99", BLUE, |r| r.latency_p99_ms),
    ];
    for (name, color, f) in series {
        chart
            .draw_series(LineSeries::new(
                runs.iter().map(|r| (r.characters as f64, f(r))),
                color,
            ))?
            .label(name)
            .legend(legend_line(color));
        chart.draw_series(
            runs.iter()
                .map(|r| Circle::new((r.characters as f64, f(r)), 3, color.filled())),
        )?;
    }
    let budget = BLACK.mix(0.4);
    chart
        .draw_series(LineSeries::new(
            [(0.0, BUDGET_MS), (xmax, BUDGET_MS)],
            budget,
        ))?
        .label("16.7 ms (60 Hz)")
        .legend(legend_line(budget));
    chart.configure_series_labels().border_style(BLACK).draw()?;
    Ok(())
}

/// The tick budget at 60 Hz, drawn on the sweep's plot.
const BUDGET_MS: f64 = 16.7;

/// The top of one run's ms axis: every second's latency p99 and the tick p99 line fit.
fn run_axis_top(r: &RunSummary) -> f64 {
    axis_top(
        r.latency_p99_per_second_ms
            .iter()
            .copied()
            .chain([r.tick_p99_ms]),
    )
}

/// The top of a sweep's ms axis: every point of the three curves and the budget line fit.
fn sweep_axis_top(runs: &[RunSummary]) -> f64 {
    axis_top(
        runs.iter()
            .flat_map(|r| [r.tick_p99_ms, r.latency_p99_ms, r.idle_tick_p99_ms])
            .chain([BUDGET_MS]),
    )
}

/// The top of a ms axis that shows every value drawn on it: the largest finite value with a
/// fifth above it for headroom (and the legend), at least 1.2 ms.
fn axis_top(values: impl IntoIterator<Item = f64>) -> f64 {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(1.0f64, f64::max)
        * 1.2
}

/// The chart both plots draw on: caption, margins, axes from 0 to `top` ms, the mesh.
fn chart<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    caption: &str,
    x: Range<f64>,
    top: f64,
    x_desc: &str,
) -> Result<Chart<'a, 'b>, BoxError> {
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x, 0f64..top)?;
    chart.configure_mesh().x_desc(x_desc).y_desc("ms").draw()?;
    Ok(chart)
}

/// A legend entry: a 20-pixel line in the series' style.
fn legend_line<S: Into<ShapeStyle> + Copy>(
    style: S,
) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::summary;

    #[test]
    fn a_runs_axis_holds_a_tick_line_above_every_latency() {
        let mut r = summary();
        r.latency_p99_per_second_ms = vec![20.0, 24.0, 23.5];
        r.tick_p99_ms = 98.2;
        assert!(run_axis_top(&r) >= 98.2 * 1.1, "{}", run_axis_top(&r));
        r.tick_p99_ms = 3.0;
        assert!(run_axis_top(&r) >= 24.0 * 1.1);
    }

    #[test]
    fn a_sweeps_axis_holds_every_curve_and_the_budget_line() {
        let mut small = summary();
        (
            small.tick_p99_ms,
            small.latency_p99_ms,
            small.idle_tick_p99_ms,
        ) = (1.0, 2.0, 0.5);
        assert!(sweep_axis_top(&[small.clone()]) >= BUDGET_MS * 1.1);
        let mut large = small.clone();
        large.idle_tick_p99_ms = 240.0;
        assert!(sweep_axis_top(&[small, large]) >= 240.0 * 1.1);
    }

    #[test]
    fn an_axis_ignores_values_it_cannot_draw() {
        assert_eq!(axis_top([f64::NAN, f64::INFINITY, 2.0]), 2.4);
        assert_eq!(axis_top([]), 1.2);
    }

    #[test]
    fn a_soaks_panels_are_one_svg_with_their_titles() {
        let path =
            std::env::temp_dir().join(format!("rigstream-loadgen-soak-{}.svg", std::process::id()));
        let panel = |title: &str| Panel {
            title: title.into(),
            unit: "MB".into(),
            points: vec![(0.0, 10.0), (1.0, 12.0), (2.0, 12.5)],
            fit: Some(((1.0, 12.0), (2.0, 12.5))),
        };
        plot_panels(&path, "soak", &[panel("RSS"), panel("open fds")]).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert!(svg.starts_with("<svg") && svg.contains("RSS") && svg.contains("open fds"));
    }

    #[test]
    fn the_plot_of_one_run_is_an_svg_with_its_series() {
        let path =
            std::env::temp_dir().join(format!("rigstream-loadgen-plot-{}.svg", std::process::id()));
        plot(&path, &[summary()]).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert!(svg.starts_with("<svg") && svg.contains("tick p99") && svg.contains("latency p99"));
    }
}
