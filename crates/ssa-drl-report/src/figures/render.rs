//! The renderer every figure shares: a small panel model ([`Panel`]: lines with bands, box plots
//! or bars per category, a heatmap) drawn in a grid by [`save`] to PNG and SVG. The drawing code
//! is generic over the plotters backend, so both files come from the same functions; the DejaVu
//! Sans font is embedded in the binary (plotters' `ab_glyph` backend, so no fontconfig or system
//! font is needed). It knows nothing of the results: the figure files build the panels.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::stats::{five_numbers, mean_std};
use crate::table::tmp_path;
use crate::ReportError;

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";
/// One panel's size in pixels (PNG) and user units (SVG).
const PANEL: (u32, u32) = (640, 460);

/// Distinguishable colours (Tableau 10).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The `i`-th colour of the palette (cycling).
pub(super) fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Registers the embedded font once per process.
fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT)
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans font is a valid TrueType font"));
    });
}

/// A line of a line panel.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
    pub width: u32,
}

/// A shaded area between two curves (e.g. mean ± std).
#[derive(Debug, Clone)]
pub struct Band {
    pub color: RGBColor,
    pub lower: Vec<(f64, f64)>,
    pub upper: Vec<(f64, f64)>,
}

/// Where a panel's legend goes (the corner its curves leave empty).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Corner {
    UpperRight,
    LowerRight,
    LowerLeft,
    LowerMiddle,
}

impl Corner {
    fn position(self) -> SeriesLabelPosition {
        match self {
            Corner::UpperRight => SeriesLabelPosition::UpperRight,
            Corner::LowerRight => SeriesLabelPosition::LowerRight,
            Corner::LowerLeft => SeriesLabelPosition::LowerLeft,
            Corner::LowerMiddle => SeriesLabelPosition::LowerMiddle,
        }
    }
}

/// What one panel of a figure shows.
#[derive(Debug, Clone)]
pub enum Panel {
    Lines {
        title: String,
        x_label: String,
        y_label: String,
        series: Vec<Series>,
        bands: Vec<Band>,
        legend: Corner,
    },
    /// Box plots (or bars of the means) per category and group.
    Groups {
        title: String,
        x_label: String,
        y_label: String,
        categories: Vec<String>,
        groups: Vec<(String, RGBColor)>,
        /// values[category][group]
        values: Vec<Vec<Vec<f64>>>,
        bars: bool,
    },
    /// Percentages per x category (columns) and y bin (rows).
    Heat {
        title: String,
        x_label: String,
        y_label: String,
        x_categories: Vec<String>,
        y_bins: Vec<String>,
        /// percent[x][y]
        percent: Vec<Vec<f64>>,
    },
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Renders `panels` in a grid of `cols` columns to `<dir>/<stem>.png` and `.svg`.
pub fn save(
    dir: &Path,
    stem: &str,
    panels: &[Panel],
    cols: usize,
) -> Result<Vec<PathBuf>, ReportError> {
    register_font();
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        file: dir.to_path_buf(),
        action: "creating the figures folder",
        source,
    })?;
    let cols = cols.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(cols);
    let size = (PANEL.0 * cols as u32, PANEL.1 * rows as u32);
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    let draw_err = |file: &Path| {
        let file = file.to_path_buf();
        move |e: Box<dyn std::error::Error>| ReportError::Draw {
            file,
            message: e.to_string(),
        }
    };
    // Drawn to temporary files, then renamed: a failed or killed report leaves no half figure.
    let (png_tmp, svg_tmp) = (tmp_path(&png), tmp_path(&svg));
    {
        let root = BitMapBackend::new(&png_tmp, size).into_drawing_area();
        draw_grid(&root, panels, rows, cols).map_err(draw_err(&png))?;
    }
    {
        let root = SVGBackend::new(&svg_tmp, size).into_drawing_area();
        draw_grid(&root, panels, rows, cols).map_err(draw_err(&svg))?;
    }
    for (tmp, path) in [(&png_tmp, &png), (&svg_tmp, &svg)] {
        std::fs::rename(tmp, path).map_err(|source| ReportError::Io {
            file: path.clone(),
            action: "renaming into place",
            source,
        })?;
    }
    Ok(vec![png, svg])
}

fn draw_grid<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[Panel],
    rows: usize,
    cols: usize,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows, cols));
    for (area, panel) in areas.iter().zip(panels) {
        match panel {
            Panel::Lines { .. } => draw_lines(area, panel)?,
            Panel::Groups { .. } => draw_groups(area, panel)?,
            Panel::Heat { .. } => draw_heat(area, panel)?,
        }
    }
    root.present()?;
    Ok(())
}

/// Range of values with 5 % headroom; a flat range is widened so the axis is not degenerate.
fn padded(values: impl Iterator<Item = f64>, zero: bool) -> (f64, f64) {
    let (mut lo, mut hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if zero {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
    }
    if hi - lo < 1e-9 {
        let d = if hi.abs() > 1e-9 { hi.abs() * 0.1 } else { 1.0 };
        return (lo - d, hi + d);
    }
    let pad = (hi - lo) * 0.05;
    (if zero && lo >= 0.0 { lo } else { lo - pad }, hi + pad)
}

fn draw_lines<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let Panel::Lines {
        title,
        x_label,
        y_label,
        series,
        bands,
        legend,
    } = panel
    else {
        return Ok(());
    };
    let all_points = || {
        series
            .iter()
            .flat_map(|s| s.points.iter())
            .chain(bands.iter().flat_map(|b| b.lower.iter().chain(&b.upper)))
    };
    let (x0, x1) = padded(all_points().map(|p| p.0), false);
    let (y0, y1) = padded(all_points().map(|p| p.1), false);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for b in bands {
        let mut polygon = b.upper.clone();
        polygon.extend(b.lower.iter().rev());
        chart.draw_series(std::iter::once(Polygon::new(polygon, b.color.mix(0.18))))?;
    }
    for s in series {
        let style = ShapeStyle::from(s.color).stroke_width(s.width);
        let drawn = if s.dashed {
            chart.draw_series(DashedLineSeries::new(s.points.clone(), 8, 5, style))?
        } else {
            chart.draw_series(LineSeries::new(s.points.clone(), style))?
        };
        if !s.label.is_empty() {
            let c = s.color;
            drawn.label(s.label.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
            });
        }
    }
    if series.iter().any(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .label_font((FAMILY, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .position(legend.position())
            .draw()?;
    }
    Ok(())
}

/// A tick label in the shortest exact spelling (80, 0.25, 0.9995), never "-0".
fn tick(v: &f64) -> String {
    let rounded = (v * 1e6).round() / 1e6;
    format!("{}", if rounded == 0.0 { 0.0 } else { rounded })
}

/// Category axis: category i is centred on x = i; labels only at those integers.
fn category_formatter(categories: &[String]) -> impl Fn(&f64) -> String + '_ {
    move |x: &f64| {
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < categories.len() {
            categories[i as usize].clone()
        } else {
            String::new()
        }
    }
}

fn draw_groups<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let Panel::Groups {
        title,
        x_label,
        y_label,
        categories,
        groups,
        values,
        bars,
    } = panel
    else {
        return Ok(());
    };
    let summary = |v: &[f64]| -> Option<[f64; 5]> {
        if *bars {
            mean_std(v).map(|(m, _)| [0.0, 0.0, m, m, m])
        } else {
            five_numbers(v)
        }
    };
    let tops = values
        .iter()
        .flatten()
        .filter_map(|v| summary(v))
        .map(|s| s[4]);
    let (_, y1) = padded(tops.chain([0.0]), true);
    let n = categories.len() as f64;
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(-0.5..n - 0.5, 0.0..y1 * 1.15)?;
    let fmt = category_formatter(categories);
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(categories.len())
        .x_label_formatter(&fmt)
        .y_label_formatter(&tick)
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let width = 0.8 / groups.len().max(1) as f64;
    for (g, (name, c)) in groups.iter().enumerate() {
        let c = *c;
        let mut shapes: Vec<PathElement<(f64, f64)>> = Vec::new();
        let mut boxes: Vec<Rectangle<(f64, f64)>> = Vec::new();
        for (i, per_group) in values.iter().enumerate() {
            let Some([min, q1, med, q3, max]) = per_group.get(g).and_then(|v| summary(v)) else {
                continue;
            };
            let left = i as f64 - 0.4 + g as f64 * width + width * 0.1;
            let right = left + width * 0.8;
            let mid = (left + right) / 2.0;
            if *bars {
                boxes.push(Rectangle::new(
                    [(left, 0.0), (right, med)],
                    c.mix(0.75).filled(),
                ));
            } else {
                boxes.push(Rectangle::new(
                    [(left, q1), (right, q3)],
                    c.mix(0.3).filled(),
                ));
                boxes.push(Rectangle::new([(left, q1), (right, q3)], c.stroke_width(2)));
                shapes.push(PathElement::new(
                    vec![(left, med), (right, med)],
                    c.stroke_width(3),
                ));
                shapes.push(PathElement::new(
                    vec![(mid, min), (mid, q1)],
                    c.stroke_width(1),
                ));
                shapes.push(PathElement::new(
                    vec![(mid, q3), (mid, max)],
                    c.stroke_width(1),
                ));
                let cap = width * 0.2;
                for y in [min, max] {
                    shapes.push(PathElement::new(
                        vec![(mid - cap, y), (mid + cap, y)],
                        c.stroke_width(1),
                    ));
                }
            }
        }
        chart.draw_series(boxes)?;
        chart
            .draw_series(shapes)?
            .label(name.as_str())
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 16, y + 6)], c.mix(0.75).filled())
            });
    }
    chart
        .configure_series_labels()
        .label_font((FAMILY, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}

/// White to dark blue as the percentage grows.
fn heat_color(percent: f64) -> RGBColor {
    let t = (percent / 100.0).clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t) as u8;
    RGBColor(lerp(247.0, 8.0), lerp(251.0, 48.0), lerp(255.0, 107.0))
}

fn draw_heat<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let Panel::Heat {
        title,
        x_label,
        y_label,
        x_categories,
        y_bins,
        percent,
    } = panel
    else {
        return Ok(());
    };
    let (nx, ny) = (x_categories.len() as f64, y_bins.len() as f64);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(104)
        .build_cartesian_2d(-0.5..nx - 0.5, -0.5..ny - 0.5)?;
    let fx = category_formatter(x_categories);
    let fy = category_formatter(y_bins);
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(x_categories.len())
        .y_labels(y_bins.len())
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 16))
        .draw()?;
    for (i, column) in percent.iter().enumerate() {
        for (j, &p) in column.iter().enumerate() {
            let (x, y) = (i as f64, j as f64);
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)],
                heat_color(p).filled(),
            )))?;
            let ink = if p > 50.0 { WHITE } else { BLACK };
            let style = TextStyle::from((FAMILY, 13).into_font()).color(&ink).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Center,
                ),
            );
            chart.draw_series(std::iter::once(Text::new(
                format!("{p:.0}%"),
                (x, y),
                style,
            )))?;
        }
    }
    Ok(())
}
