//! The paper's figures, one function per kind, each drawn as PNG and SVG under the figures
//! folder with the DejaVu Sans font embedded in the binary (plotters' `ab_glyph` backend, so no
//! fontconfig or system font is needed):
//!
//! - [`speed_profiles`] (`fig:speedprofile`): speed against the static limit (and the shield's
//!   supervision curve where the steps carry `supervision_kmh`);
//! - [`reward_curves`] (`fig:uprewardcurve`): training returns, moving average of window 8, mean
//!   ± std band over seeds;
//! - [`learning_curves`]: training return, running time, net energy and protect times as means
//!   of blocks of episodes (50 at the paper's budget), mean ± std band over seeds (what a run
//!   that does not converge shows first);
//! - [`protect_counts`] (`fig:protectcountsbox`, `fig:protectcounts`): box plots and bars of the
//!   shield's interventions per episode, training and execution;
//! - [`time_distribution`] (`fig:time_distribution`): heatmap of get-action and state-transition
//!   times per section (needs per-step `get_action_s`, `transition_s`);
//! - [`robustness`] (`fig:robustnessv`): original vs disturbed speed / action / acceleration and
//!   their PCC against epsilon_r, delta_r;
//! - [`additional_learner`] (`fig:Adexp`): speed profiles per additional-learner structure.
//!
//! Each figure is a grid of panels ([`Panel`]); the drawing code is generic over the plotters
//! backend, so PNG and SVG come from the same function.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use polars::prelude::DataFrame;

use crate::load::{f64s, filter_eq, strs};
use crate::stats::{five_numbers, mean_std, moving_average, pcc, REWARD_WINDOW};
use crate::table::tmp_path;
use crate::tables::{label, sections};
use crate::{Outcome, ReportError, Results};

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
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

fn color(i: usize) -> RGBColor {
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

/// Draws every figure the results allow, skipping absent kinds with a note.
pub fn draw_all(data: &Results, dir: &Path) -> Result<Vec<(&'static str, Outcome)>, ReportError> {
    let figures: [(&'static str, FigureFn); 8] = [
        ("speedprofile", speed_profiles),
        ("rewardcurve", reward_curves),
        ("learningcurves", learning_curves),
        ("protectcountsbox", protect_counts_box),
        ("protectcounts", protect_counts),
        ("time_distribution", time_distribution),
        ("robustness", robustness),
        ("adexp", additional_learner),
    ];
    figures
        .into_iter()
        .map(|(name, build)| {
            let outcome = match build(data)? {
                Ok((panels, cols)) => Outcome::Written(save(dir, name, &panels, cols)?),
                Err(why) => Outcome::Skipped(why),
            };
            Ok((name, outcome))
        })
        .collect()
}

/// A figure: its panels and the number of panel columns, or why the results cannot give it.
pub type Figure = Result<(Vec<Panel>, usize), String>;
type FigureFn = fn(&Results) -> Result<Figure, ReportError>;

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

// ---------------------------------------------------------------------------------------------
// Figure builders: from the results to panels.

/// "Section 3 up" for `up-3`.
fn section_title(id: &str) -> String {
    match id.split_once('-') {
        Some((dir, n)) => format!("Section {n} {dir}"),
        None => id.to_string(),
    }
}

/// Distinct values of a column (as strings), sorted.
fn distinct(df: &DataFrame, name: &str) -> Vec<String> {
    let set: BTreeSet<String> = strs(df, name).unwrap_or_default().into_iter().collect();
    set.into_iter().collect()
}

/// (label, algo, variant) of every algorithm variant in `df`, by label.
fn labelled_variants(df: &DataFrame) -> Vec<(String, String, String)> {
    let a = strs(df, "algo").unwrap_or_default();
    let v = strs(df, "variant").unwrap_or_default();
    let set: BTreeSet<(String, String, String)> = a
        .into_iter()
        .zip(v)
        .map(|(a, v)| (label(&a, &v), a, v))
        .collect();
    set.into_iter().collect()
}

/// Execution steps of one episode, ordered by step: (x, speed km/h, action, accel, limit, sup).
struct Trace {
    x_m: Vec<f64>,
    v_kmh: Vec<f64>,
    action: Vec<f64>,
    accel: Vec<f64>,
    limit: Vec<(f64, f64, f64)>,
    supervision: Option<Vec<f64>>,
}

/// The first execution episode of the lowest seed among `df`'s rows.
fn first_trace(df: &DataFrame) -> Result<Option<Trace>, ReportError> {
    let Some(seed) = f64s(df, "seed")
        .unwrap_or_default()
        .into_iter()
        .filter(|s| s.is_finite())
        .reduce(f64::min)
    else {
        return Ok(None);
    };
    let seed = format!("{seed:.0}");
    let ep = filter_eq(df, &[("seed", &seed), ("phase", "execution")])?;
    let first = f64s(&ep, "episode")
        .unwrap_or_default()
        .into_iter()
        .reduce(f64::min);
    let Some(first) = first else {
        return Ok(None);
    };
    let ep = filter_eq(&ep, &[("episode", &format!("{first:.0}"))])?;
    trace(&ep)
}

fn trace(df: &DataFrame) -> Result<Option<Trace>, ReportError> {
    let col = |n: &str| f64s(df, n).unwrap_or_default();
    let step = col("step");
    let mut order: Vec<usize> = (0..df.height()).collect();
    order.sort_by(|&a, &b| step[a].total_cmp(&step[b]));
    if order.is_empty() {
        return Ok(None);
    }
    let pick = |v: &[f64]| -> Vec<f64> {
        order
            .iter()
            .map(|&i| v.get(i).copied().unwrap_or(f64::NAN))
            .collect()
    };
    let (xs, xe, vs, ve) = (
        col("x_start_m"),
        col("x_end_m"),
        col("v_start_mps"),
        col("v_end_kmh"),
    );
    let (xs, xe, vs, ve) = (pick(&xs), pick(&xe), pick(&vs), pick(&ve));
    let mut x_m = vec![xs[0]];
    x_m.extend(&xe);
    let mut v_kmh = vec![vs[0] * 3.6];
    v_kmh.extend(&ve);
    let limit_kmh = pick(&col("limit_kmh"));
    let limit = xs
        .iter()
        .zip(&xe)
        .zip(&limit_kmh)
        .map(|((a, b), l)| (*a, *b, *l))
        .collect();
    let supervision = f64s(df, "supervision_kmh")
        .map(|s| pick(&s))
        .filter(|s| s.iter().any(|v| v.is_finite()));
    Ok(Some(Trace {
        x_m,
        v_kmh,
        action: pick(&col("action")),
        accel: pick(&col("accel_mps2")),
        limit,
        supervision,
        // x of action/accel: the step's start position (xs)
    })
    .map(|mut t| {
        t.limit.retain(|(_, _, l)| *l > 0.0);
        t
    }))
}

/// Static limit as a step line over [start, end] of every step.
fn limit_series(t: &Trace) -> Series {
    let points = t
        .limit
        .iter()
        .flat_map(|&(a, b, l)| [(a, l), (b, l)])
        .collect();
    Series {
        label: "static limit".into(),
        color: RGBColor(0, 0, 0),
        points,
        dashed: false,
        width: 2,
    }
}

fn speed_series(label: String, color: RGBColor, t: &Trace) -> Series {
    Series {
        label,
        color,
        points: t.x_m.iter().copied().zip(t.v_kmh.iter().copied()).collect(),
        dashed: false,
        width: 2,
    }
}

/// The figure, or `why` when no panel could be drawn.
fn grid(panels: Vec<Panel>, cols: usize, why: &str) -> Figure {
    if panels.is_empty() {
        Err(why.to_string())
    } else {
        Ok((panels, cols))
    }
}

/// Execution steps of one experiment, or why there are none.
fn execution_steps(
    data: &Results,
    experiment: &str,
) -> Result<Result<DataFrame, String>, ReportError> {
    let Some(steps) = &data.steps else {
        return Ok(Err("no steps table".into()));
    };
    let df = filter_eq(steps, &[("experiment", experiment), ("phase", "execution")])?;
    Ok(if df.height() == 0 {
        Err(format!("no execution steps of the {experiment} experiment"))
    } else {
        Ok(df)
    })
}

/// `fig:speedprofile`: per section of the basic experiment, the first execution episode of
/// every algorithm variant against the static limit (and the supervision curve when recorded).
pub fn speed_profiles(data: &Results) -> Result<Figure, ReportError> {
    let basic = match execution_steps(data, "basic")? {
        Ok(df) => df,
        Err(why) => return Ok(Err(why)),
    };
    let variants = labelled_variants(&basic);
    let mut panels = Vec::new();
    for section in sections(&basic) {
        let mut series = Vec::new();
        let mut limit = None;
        let mut supervision = None;
        for (i, (lab, algo, variant)) in variants.iter().enumerate() {
            let cell = filter_eq(
                &basic,
                &[("section", &section), ("algo", algo), ("variant", variant)],
            )?;
            let Some(t) = first_trace(&cell)? else {
                continue;
            };
            if limit.is_none() {
                limit = Some(limit_series(&t));
            }
            if let (None, Some(sup)) = (&supervision, &t.supervision) {
                supervision = Some(Series {
                    label: "supervision curve".into(),
                    color: RGBColor(90, 90, 90),
                    points: t.x_m[1..]
                        .iter()
                        .copied()
                        .zip(sup.iter().copied())
                        .collect(),
                    dashed: true,
                    width: 2,
                });
            }
            series.push(speed_series(lab.clone(), color(i), &t));
        }
        series.extend(supervision);
        series.extend(limit);
        panels.push(Panel::Lines {
            title: format!("{}: speed profile", section_title(&section)),
            x_label: "Position (m)".into(),
            y_label: "Speed (km/h)".into(),
            series,
            bands: Vec::new(),
            legend: Corner::LowerMiddle,
        });
    }
    Ok(Ok((panels, 2)))
}

/// The basic experiment's training episodes, or why there are none.
fn basic_training(data: &Results) -> Result<Result<DataFrame, String>, ReportError> {
    let Some(episodes) = &data.episodes else {
        return Ok(Err("no episodes table".into()));
    };
    let training = filter_eq(episodes, &[("experiment", "basic"), ("phase", "training")])?;
    Ok(if training.height() == 0 {
        Err("no training episodes in the basic experiment (fixed policies only)".into())
    } else {
        Ok(training)
    })
}

/// `fig:uprewardcurve`: training returns per section, moving average (window 8) per seed, then
/// mean ± std over seeds, one curve and band per algorithm variant (SSA vs Shield vs DRL).
pub fn reward_curves(data: &Results) -> Result<Figure, ReportError> {
    let training = match basic_training(data)? {
        Ok(t) => t,
        Err(why) => return Ok(Err(why)),
    };
    let variants = labelled_variants(&training);
    let mut panels = Vec::new();
    for section in sections(&training) {
        let mut series = Vec::new();
        let mut bands = Vec::new();
        for (i, (lab, algo, variant)) in variants.iter().enumerate() {
            let cell = filter_eq(
                &training,
                &[("section", &section), ("algo", algo), ("variant", variant)],
            )?;
            let curves = smoothed_returns_per_seed(&cell);
            if curves.is_empty() {
                continue;
            }
            let (mean, lower, upper) = mean_band(&curves);
            series.push(Series {
                label: lab.clone(),
                color: color(i),
                points: mean,
                dashed: false,
                width: 2,
            });
            bands.push(Band {
                color: color(i),
                lower,
                upper,
            });
        }
        panels.push(Panel::Lines {
            title: format!("{}: reward curve", section_title(&section)),
            x_label: "Training episode".into(),
            y_label: format!("Return (moving average, window {REWARD_WINDOW})"),
            series,
            bands,
            legend: Corner::LowerRight,
        });
    }
    Ok(Ok((panels, 4)))
}

/// Per seed: returns ordered by episode, smoothed with the paper's window.
pub fn smoothed_returns_per_seed(df: &DataFrame) -> Vec<Vec<f64>> {
    per_seed(df, "return")
        .iter()
        .map(|r| moving_average(r, REWARD_WINDOW))
        .collect()
}

/// Per seed (in seed order): `column`'s values ordered by episode.
fn per_seed(df: &DataFrame, column: &str) -> Vec<Vec<f64>> {
    let seeds = f64s(df, "seed").unwrap_or_default();
    let eps = f64s(df, "episode").unwrap_or_default();
    let values = f64s(df, column).unwrap_or_default();
    let mut by_seed: BTreeMap<i64, Vec<(f64, f64)>> = BTreeMap::new();
    for ((seed, episode), value) in seeds.iter().zip(&eps).zip(&values) {
        by_seed
            .entry(*seed as i64)
            .or_default()
            .push((*episode, *value));
    }
    by_seed
        .into_values()
        .map(|mut v| {
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            v.into_iter().map(|(_, value)| value).collect()
        })
        .collect()
}

/// Episodes per point of [`learning_curves`]: a tenth of the longest training, at most 50 (the
/// paper's budget of 500 episodes gives blocks of 50).
pub fn learning_block(training_episodes: usize) -> usize {
    training_episodes.div_ceil(10).clamp(1, 50)
}

/// The quantities of [`learning_curves`]: column of `episodes.parquet` and axis label.
const LEARNING_QUANTITIES: [(&str, &str); 4] = [
    ("return", "Return"),
    ("running_time_s", "Running time (s)"),
    ("energy_net_kwh", "Net energy (kWh)"),
    ("interventions", "Protect times"),
];

/// Training curves per section (a row of panels each): return, running time, net energy and
/// protect times, each the mean of a block of [`learning_block`] episodes per seed, then mean ±
/// std over seeds, plotted at the block's middle episode; one curve per algorithm variant.
pub fn learning_curves(data: &Results) -> Result<Figure, ReportError> {
    let training = match basic_training(data)? {
        Ok(t) => t,
        Err(why) => return Ok(Err(why)),
    };
    let variants = labelled_variants(&training);
    let longest = f64s(&training, "episode")
        .unwrap_or_default()
        .into_iter()
        .fold(0.0, f64::max);
    let block = learning_block(longest as usize + 1);
    let mut panels = Vec::new();
    for section in sections(&training) {
        let cells = variants
            .iter()
            .map(|(_, algo, variant)| {
                filter_eq(
                    &training,
                    &[("section", &section), ("algo", algo), ("variant", variant)],
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        for (column, axis) in LEARNING_QUANTITIES {
            let mut series = Vec::new();
            let mut bands = Vec::new();
            for (i, ((lab, _, _), cell)) in variants.iter().zip(&cells).enumerate() {
                let curves: Vec<Vec<f64>> = per_seed(cell, column)
                    .iter()
                    .map(|v| block_means(v, block))
                    .collect();
                if curves.iter().all(Vec::is_empty) {
                    continue;
                }
                let at_block_middle = |points: Points| -> Points {
                    points
                        .into_iter()
                        .map(|(k, y)| ((k + 0.5) * block as f64, y))
                        .collect()
                };
                let (mean, lower, upper) = mean_band(&curves);
                series.push(Series {
                    label: lab.clone(),
                    color: color(i),
                    points: at_block_middle(mean),
                    dashed: false,
                    width: 2,
                });
                bands.push(Band {
                    color: color(i),
                    lower: at_block_middle(lower),
                    upper: at_block_middle(upper),
                });
            }
            panels.push(Panel::Lines {
                title: format!("{}: {axis}", section_title(&section)),
                x_label: format!("Training episode (means of {block})"),
                y_label: axis.into(),
                series,
                bands,
                legend: Corner::UpperRight,
            });
        }
    }
    Ok(Ok((panels, LEARNING_QUANTITIES.len())))
}

/// Means of consecutive blocks of `block` values (the last block may be shorter).
fn block_means(values: &[f64], block: usize) -> Vec<f64> {
    values
        .chunks(block)
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect()
}

/// (x, y) points of a curve.
pub type Points = Vec<(f64, f64)>;

/// One of a trace's curves against position.
type Quantity = fn(&Trace) -> Points;

/// Mean curve and mean ± std band over curves (per index, over the curves that reach it).
pub fn mean_band(curves: &[Vec<f64>]) -> (Points, Points, Points) {
    let len = curves.iter().map(Vec::len).max().unwrap_or(0);
    let (mut mean, mut lower, mut upper) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..len {
        let at: Vec<f64> = curves.iter().filter_map(|c| c.get(k).copied()).collect();
        if let Some((m, s)) = mean_std(&at) {
            let x = k as f64;
            mean.push((x, m));
            lower.push((x, m - s));
            upper.push((x, m + s));
        }
    }
    (mean, lower, upper)
}

/// Protect times (interventions per episode) of the shield and ssa variants, per algorithm,
/// direction and phase: the panels of `fig:protectcountsbox` (box plots) or `fig:protectcounts`
/// (bars of the means).
fn protect_panels(data: &Results, bars: bool) -> Result<Figure, ReportError> {
    let Some(episodes) = &data.episodes else {
        return Ok(Err("no episodes table".into()));
    };
    let basic = filter_eq(episodes, &[("experiment", "basic")])?;
    let variants: Vec<_> = labelled_variants(&basic)
        .into_iter()
        .filter(|(_, _, v)| v == "ssa" || v == "shield")
        .collect();
    if variants.is_empty() {
        return Ok(Err(
            "no shield or ssa variant in the basic experiment".into()
        ));
    }
    let algos: BTreeSet<String> = variants.iter().map(|(_, a, _)| a.clone()).collect();
    let mut panels = Vec::new();
    for algo in &algos {
        let groups: Vec<(String, String)> = variants
            .iter()
            .filter(|(_, a, _)| a == algo)
            .map(|(l, _, v)| (l.clone(), v.clone()))
            .collect();
        for (phase, process) in [("training", "training"), ("execution", "execution")] {
            for dir in ["up", "down"] {
                let rows = filter_eq(&basic, &[("algo", algo), ("phase", phase)])?;
                let sections: Vec<String> = sections(&rows)
                    .into_iter()
                    .filter(|s| s.starts_with(&format!("{dir}-")))
                    .collect();
                if sections.is_empty() {
                    continue;
                }
                let mut values = Vec::new();
                for s in &sections {
                    let mut per_group = Vec::new();
                    for (_, v) in &groups {
                        let cell = filter_eq(&rows, &[("section", s), ("variant", v)])?;
                        per_group.push(f64s(&cell, "interventions").unwrap_or_default());
                    }
                    values.push(per_group);
                }
                panels.push(Panel::Groups {
                    title: format!("{}: {dir} direction ({process})", algo.to_uppercase()),
                    x_label: "Section".into(),
                    y_label: if bars {
                        "Mean protect times per episode".into()
                    } else {
                        "Protect times per episode".into()
                    },
                    categories: sections
                        .iter()
                        .map(|s| s.split_once('-').map_or(s.clone(), |(_, n)| n.to_string()))
                        .collect(),
                    groups: groups
                        .iter()
                        .enumerate()
                        .map(|(i, (l, _))| (l.clone(), color(i)))
                        .collect(),
                    values,
                    bars,
                });
            }
        }
    }
    Ok(grid(panels, 4, "no episodes of the shield or ssa variants"))
}

/// `fig:protectcountsbox`: distributions of protect times per section (box: quartiles, line:
/// median, whiskers: min and max).
pub fn protect_counts_box(data: &Results) -> Result<Figure, ReportError> {
    protect_panels(data, false)
}

/// `fig:protectcounts`: mean protect times per section, SSA-DRL vs Shield-DRL.
pub fn protect_counts(data: &Results) -> Result<Figure, ReportError> {
    protect_panels(data, true)
}

/// Time bins of `fig:time_distribution` (s): log-spaced up to the 200 ms control cycle.
pub const TIME_BINS_S: [f64; 7] = [1e-6, 1e-5, 1e-4, 1e-3, 5e-3, 2e-2, 2e-1];
pub const TIME_BIN_LABELS: [&str; 8] = [
    "< 1 µs",
    "1-10 µs",
    "10-100 µs",
    "0.1-1 ms",
    "1-5 ms",
    "5-20 ms",
    "20-200 ms",
    "≥ 200 ms",
];

/// Percentage of `times` in each bin of [`TIME_BINS_S`].
pub fn time_histogram(times: &[f64]) -> Vec<f64> {
    let mut counts = vec![0usize; TIME_BIN_LABELS.len()];
    let finite: Vec<f64> = times.iter().copied().filter(|t| t.is_finite()).collect();
    for t in &finite {
        counts[TIME_BINS_S.iter().filter(|&&b| *t >= b).count()] += 1;
    }
    let n = finite.len().max(1) as f64;
    counts.into_iter().map(|c| c as f64 * 100.0 / n).collect()
}

/// `fig:time_distribution`: per algorithm variant, the distribution of get-action and
/// state-transition times per section (execution steps), as a heatmap of percentages.
pub fn time_distribution(data: &Results) -> Result<Figure, ReportError> {
    let exec = match execution_steps(data, "basic")? {
        Ok(df) => df,
        Err(why) => return Ok(Err(why)),
    };
    let cols = ["get_action_s", "transition_s"];
    if cols.iter().any(|c| !exec.schema().contains(c)) {
        return Ok(Err(
            "the steps have no per-step get_action_s / transition_s columns".into(),
        ));
    }
    let mut panels = Vec::new();
    for (lab, algo, variant) in labelled_variants(&exec) {
        let rows = filter_eq(&exec, &[("algo", &algo), ("variant", &variant)])?;
        let sections = sections(&rows);
        for (column, what) in cols.iter().zip(["get action", "state transition"]) {
            let mut percent = Vec::new();
            for s in &sections {
                let cell = filter_eq(&rows, &[("section", s)])?;
                percent.push(time_histogram(&f64s(&cell, column).unwrap_or_default()));
            }
            if percent.iter().flatten().all(|p| *p == 0.0) {
                continue;
            }
            panels.push(Panel::Heat {
                title: format!("{lab}: {what} time (% of steps)"),
                x_label: "Section".into(),
                y_label: "Calculation time".into(),
                x_categories: sections.clone(),
                y_bins: TIME_BIN_LABELS.iter().map(|s| s.to_string()).collect(),
                percent,
            });
        }
    }
    Ok(grid(
        panels,
        2,
        "no recorded calculation times in the basic experiment's steps",
    ))
}

/// `fig:robustnessv`: for each section and algorithm variant of the robustness experiment, the
/// original (epsilon_r = 0) and disturbed speed, action and acceleration curves, and the PCC of
/// each disturbed sequence against the original as a function of epsilon_r, one line per delta_r.
pub fn robustness(data: &Results) -> Result<Figure, ReportError> {
    let rob = match execution_steps(data, "robustness")? {
        Ok(df) => df,
        Err(why) => return Ok(Err(why)),
    };
    if !rob.schema().contains("epsilon_r") || !rob.schema().contains("delta_r") {
        return Ok(Err(
            "the robustness steps have no epsilon_r / delta_r (partition or column)".into(),
        ));
    }
    let mut panels = Vec::new();
    for section in sections(&rob) {
        for (lab, algo, variant) in labelled_variants(&rob) {
            let rows = filter_eq(
                &rob,
                &[
                    ("section", &section),
                    ("algo", &algo),
                    ("variant", &variant),
                ],
            )?;
            // The undisturbed run: epsilon_r = 0 (however the value is spelled).
            let Some(zero) = distinct(&rows, "epsilon_r")
                .into_iter()
                .find(|e| e.parse::<f64>() == Ok(0.0))
            else {
                continue;
            };
            let Some(original) = first_trace(&filter_eq(&rows, &[("epsilon_r", &zero)])?)? else {
                continue;
            };
            let mut disturbed = Vec::new();
            for eps in distinct(&rows, "epsilon_r") {
                for delta in distinct(&rows, "delta_r") {
                    let (e, d) = (
                        eps.parse::<f64>().unwrap_or(f64::NAN),
                        delta.parse::<f64>().unwrap_or(f64::NAN),
                    );
                    if e == 0.0 {
                        continue;
                    }
                    let cell = filter_eq(&rows, &[("epsilon_r", &eps), ("delta_r", &delta)])?;
                    if let Some(t) = first_trace(&cell)? {
                        disturbed.push((e, d, t));
                    }
                }
            }
            let title = format!("{} {lab}", section_title(&section));
            let quantities: [(&str, &str, Quantity); 3] = [
                ("speed", "Speed (km/h)", |t| {
                    t.x_m.iter().copied().zip(t.v_kmh.iter().copied()).collect()
                }),
                ("action", "Action (-1 brake … 1 traction)", |t| {
                    t.x_m
                        .iter()
                        .copied()
                        .zip(t.action.iter().copied())
                        .collect()
                }),
                ("acceleration", "Acceleration (m/s²)", |t| {
                    t.x_m.iter().copied().zip(t.accel.iter().copied()).collect()
                }),
            ];
            for (what, y_label, points) in quantities {
                let mut series = vec![Series {
                    label: "original".into(),
                    color: RGBColor(214, 39, 40),
                    points: points(&original),
                    dashed: false,
                    width: 3,
                }];
                for (k, (_, _, t)) in disturbed.iter().enumerate() {
                    series.push(Series {
                        label: if k == 0 {
                            "disturbed".into()
                        } else {
                            String::new()
                        },
                        color: RGBColor(31, 119, 180),
                        points: points(t),
                        dashed: true,
                        width: 1,
                    });
                }
                panels.push(Panel::Lines {
                    title: format!("{title}: {what}"),
                    x_label: "Position (m)".into(),
                    y_label: y_label.into(),
                    series,
                    bands: Vec::new(),
                    legend: if what == "speed" {
                        Corner::LowerMiddle
                    } else {
                        Corner::LowerLeft
                    },
                });
                let base: Vec<f64> = points(&original).into_iter().map(|p| p.1).collect();
                let mut by_delta: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
                for (e, d, t) in &disturbed {
                    let seq: Vec<f64> = points(t).into_iter().map(|p| p.1).collect();
                    if let Some(r) = pcc(&base, &seq) {
                        by_delta
                            .entry(format!("δr = {d:.1}"))
                            .or_default()
                            .push((*e, r));
                    }
                }
                let series = by_delta
                    .into_iter()
                    .enumerate()
                    .map(|(i, (l, mut pts))| {
                        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                        Series {
                            label: l,
                            color: color(i),
                            points: pts,
                            dashed: false,
                            width: 2,
                        }
                    })
                    .collect();
                panels.push(Panel::Lines {
                    title: format!("{title}: PCC of {what}"),
                    x_label: "εr (disturbance probability)".into(),
                    y_label: "PCC with the original".into(),
                    series,
                    bands: Vec::new(),
                    legend: Corner::LowerLeft,
                });
            }
        }
    }
    Ok(grid(
        panels,
        2,
        "no robustness cell has an original run (epsilon_r = 0)",
    ))
}

/// `fig:Adexp`: speed profiles of the ablation experiment, one line per additional-learner
/// structure (`learner` partition or column; the algorithm variant where it is absent).
pub fn additional_learner(data: &Results) -> Result<Figure, ReportError> {
    let abl = match execution_steps(data, "ablation")? {
        Ok(df) => df,
        Err(why) => return Ok(Err(why)),
    };
    let has_learner = abl.schema().contains("learner");
    let mut panels = Vec::new();
    for section in sections(&abl) {
        for (lab, algo, variant) in labelled_variants(&abl) {
            let rows = filter_eq(
                &abl,
                &[
                    ("section", &section),
                    ("algo", &algo),
                    ("variant", &variant),
                ],
            )?;
            let learners = if has_learner {
                distinct(&rows, "learner")
            } else {
                vec![String::new()]
            };
            let mut series = Vec::new();
            let mut limit = None;
            for (i, learner) in learners.iter().enumerate() {
                let cell = if has_learner {
                    filter_eq(&rows, &[("learner", learner)])?
                } else {
                    rows.clone()
                };
                let Some(t) = first_trace(&cell)? else {
                    continue;
                };
                limit.get_or_insert_with(|| limit_series(&t));
                let name = if has_learner {
                    learner.clone()
                } else {
                    lab.clone()
                };
                series.push(speed_series(name, color(i), &t));
            }
            if series.is_empty() {
                continue;
            }
            series.extend(limit);
            panels.push(Panel::Lines {
                title: format!("{} {lab}: additional learners", section_title(&section)),
                x_label: "Position (m)".into(),
                y_label: "Speed (km/h)".into(),
                series,
                bands: Vec::new(),
                legend: Corner::LowerMiddle,
            });
        }
    }
    Ok(Ok((panels, 2)))
}
