//! Figures as data: a [`Chart`] of panels (lines with bands, grouped bars, stacked
//! horizontal bars, heat maps, scatter) rendered by one function to PNG and SVG with
//! plotters, with the DejaVu Sans font compiled in (no system font needed).
//!
//! Heat maps go into the SVG as one embedded PNG image per panel (one pixel per cell,
//! scaled to the plotting area without smoothing) rather than one `<rect>` per cell: the
//! similarity figure of a City bioslam run (12 panels of ≤ 100 × 100 cells) is then 286 KB
//! instead of 10.4 MB (measured), and prints the same.
use crate::error::{Error, Result};
use crate::output::write_atomic;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// How a line is stroked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dash {
    Solid,
    Dashed,
    Dotted,
}

/// The marker drawn along a line (and in its legend entry).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    None,
    Circle,
    Square,
    Triangle,
    Diamond,
    Cross,
}

/// Colour, stroke and marker of a line: what tells two lines of a panel apart without
/// relying on colour alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Look {
    pub color: RGBColor,
    pub dash: Dash,
    pub marker: Marker,
}

impl Look {
    /// A solid line without markers.
    pub fn plain(color: RGBColor) -> Look {
        Look { color, dash: Dash::Solid, marker: Marker::None }
    }

    /// The look of the i-th line of a fixed order: the colour-blind-safe Okabe–Ito colours
    /// in turn, then the same colours dashed, then dotted, each with its own marker; the
    /// first 24 looks are pairwise distinct in colour or stroke, and the marker differs
    /// between neighbours of the same colour.
    pub fn nth(i: usize) -> Look {
        const DASHES: [Dash; 3] = [Dash::Solid, Dash::Dashed, Dash::Dotted];
        const MARKERS: [Marker; 5] = [Marker::Circle, Marker::Square, Marker::Triangle, Marker::Diamond, Marker::Cross];
        Look {
            color: OKABE_ITO[i % OKABE_ITO.len()],
            dash: DASHES[(i / OKABE_ITO.len()) % DASHES.len()],
            marker: MARKERS[(i + i / OKABE_ITO.len()) % MARKERS.len()],
        }
    }
}

/// The Okabe–Ito palette (Okabe & Ito 2008, "Color Universal Design"), distinguishable
/// under the common colour-vision deficiencies; its yellow is darkened to a mustard that
/// reads on white.
pub const OKABE_ITO: [RGBColor; 8] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(230, 159, 0),   // orange
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(0, 0, 0),       // black
    RGBColor(181, 160, 0),   // mustard (Okabe–Ito yellow, darkened)
];

/// A line (mean over seeds) with an optional band (mean ± std) and markers.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub look: Look,
    pub points: Vec<(f64, f64)>,
    /// (x, low, high) of the band; empty for none.
    pub band: Vec<(f64, f64, f64)>,
}

/// One bar series of a grouped bar panel: per group, (mean, std).
#[derive(Debug, Clone)]
pub struct BarSeries {
    pub label: String,
    pub color: RGBColor,
    pub values: Vec<Option<(f64, Option<f64>)>>,
}

/// One labelled point with error bars (mean ± std over seeds) of a [`PanelKind::Points`] panel.
#[derive(Debug, Clone)]
pub struct Mark {
    pub label: String,
    pub look: Look,
    pub x: f64,
    pub x_err: f64,
    pub y: f64,
    pub y_err: f64,
}

/// A point cloud of one class (PCA panels).
#[derive(Debug, Clone)]
pub struct Cloud {
    pub label: String,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
}

#[derive(Debug, Clone)]
pub enum PanelKind {
    Lines {
        series: Vec<Series>,
        /// Vertical grey rules at x, each labelled (e.g. the domain that starts there).
        vlines: Vec<(f64, String)>,
        x_range: (f64, f64),
        y_range: (f64, f64),
    },
    Bars {
        groups: Vec<String>,
        bars: Vec<BarSeries>,
        y_range: (f64, f64),
    },
    /// Horizontal bars, one per row, stacked from parts: (part name, colour, value per row).
    StackedRows {
        rows: Vec<String>,
        parts: Vec<(String, RGBColor, Vec<f64>)>,
    },
    /// Row-major `rows × cols` values in [lo, hi], drawn with a white-to-blue scale and a
    /// colour bar; a non-finite value is an empty (white) cell. `annotate` writes each
    /// cell's value in it (small matrices); `names` (rows', columns') labels the cells
    /// instead of numbering the axes.
    Heatmap {
        rows: usize,
        cols: usize,
        values: Vec<f64>,
        range: (f64, f64),
        annotate: bool,
        names: Option<(Vec<String>, Vec<String>)>,
    },
    /// Labelled points with horizontal and vertical error bars (summary scatter plots).
    Points {
        marks: Vec<Mark>,
        x_range: (f64, f64),
        y_range: (f64, f64),
    },
    Scatter {
        clouds: Vec<Cloud>,
    },
    /// Points (x, y, value) coloured vermillion → grey → blue over `value_range`
    /// (confidence maps; see [`heat`]), on equal scales (a top-down map) or, with a
    /// `y_range`, x over the panel's data and y over that range (a route along one line:
    /// position against value, on the figure's common scale).
    ValueMap {
        points: Vec<(f64, f64, f64)>,
        value_range: (f64, f64),
        y_range: Option<(f64, f64)>,
    },
}

#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub kind: PanelKind,
}

#[derive(Debug, Clone)]
pub struct Chart {
    pub title: String,
    pub panels: Vec<Panel>,
    pub columns: usize,
    pub panel_size: (u32, u32),
    /// Shared legend drawn on the right (empty: none).
    pub legend: Vec<(String, Look)>,
}

const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The font is compiled in; registering a valid TTF cannot fail.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

const LEGEND_WIDTH: u32 = 260;
/// Font sizes (pixels): legible when a figure is scaled to a paper's column width.
const TITLE_PX: u32 = 22;
const CAPTION_PX: u32 = 18;
const LABEL_PX: u32 = 15;
const LEGEND_PX: u32 = 15;

impl Chart {
    /// Pixel size of the whole figure.
    pub fn size(&self) -> (u32, u32) {
        let cols = self.columns.clamp(1, self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(cols).max(1);
        let legend = if self.legend.is_empty() { 0 } else { LEGEND_WIDTH };
        let legend_h = 40 + 22 * self.legend.len() as u32;
        (cols as u32 * self.panel_size.0 + legend, (rows as u32 * self.panel_size.1 + 40).max(legend_h))
    }
}

fn perr<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// A heat map left to be embedded as an image: its plotting area in pixels of the
/// figure and its cells' colours (row-major RGB, `cols × rows` pixels).
#[derive(Debug, Clone)]
struct Raster {
    x: i32,
    y: i32,
    w: u32,
    h: u32,
    cols: u32,
    rows: u32,
    rgb: Vec<u8>,
}

/// Renders `chart` on any plotters backend (heat maps as one rectangle per cell).
pub fn render<DB: DrawingBackend>(chart: &Chart, root: DrawingArea<DB, Shift>) -> std::result::Result<(), String> {
    render_with(chart, root, None)
}

/// [`render`], with the heat maps' cells handed back in `rasters` instead of drawn when
/// it is given.
fn render_with<DB: DrawingBackend>(
    chart: &Chart,
    root: DrawingArea<DB, Shift>,
    mut rasters: Option<&mut Vec<Raster>>,
) -> std::result::Result<(), String> {
    register_font();
    root.fill(&WHITE).map_err(perr)?;
    let root = root.titled(&chart.title, (FONT, TITLE_PX).into_font().style(FontStyle::Bold)).map_err(perr)?;
    let (w, _) = root.dim_in_pixel();
    let (grid, legend) = if chart.legend.is_empty() {
        (root.clone(), None)
    } else {
        let (g, l) = root.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
        (g, Some(l))
    };
    let cols = chart.columns.clamp(1, chart.panels.len().max(1));
    let rows = chart.panels.len().div_ceil(cols).max(1);
    let areas = grid.split_evenly((rows, cols));
    for (panel, area) in chart.panels.iter().zip(areas) {
        draw_panel(panel, &area, rasters.as_deref_mut())?;
    }
    if let Some(l) = legend {
        for (i, (label, look)) in chart.legend.iter().enumerate() {
            let y = 20 + 22 * i as i32;
            let style = look.color.stroke_width(3);
            match look.dash {
                Dash::Solid => l.draw(&PathElement::new(vec![(6, y), (40, y)], style)).map_err(perr)?,
                Dash::Dashed => {
                    for k in 0..3 {
                        l.draw(&PathElement::new(vec![(6 + 13 * k, y), (14 + 13 * k, y)], style)).map_err(perr)?;
                    }
                }
                Dash::Dotted => {
                    for k in 0..6 {
                        l.draw(&PathElement::new(vec![(6 + 6 * k, y), (8 + 6 * k, y)], style)).map_err(perr)?;
                    }
                }
            }
            draw_marker(&l, (23, y), look)?;
            l.draw(&Text::new(label.clone(), (48, y - 8), (FONT, LEGEND_PX))).map_err(perr)?;
        }
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// An axis spanning at least this much gets whole-number labels (plotters then puts its
/// labels at steps of 1 or more).
const WHOLE_SPAN: f64 = 10.0;

fn whole(v: &f64) -> String {
    format!("{v:.0}")
}

/// A marker of `look` centred at pixel `at` of `area`.
fn draw_marker<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    at: (i32, i32),
    look: &Look,
) -> std::result::Result<(), String> {
    let (x, y) = at;
    let fill = look.color.filled();
    let r = 4;
    match look.marker {
        Marker::None => Ok(()),
        Marker::Circle => area.draw(&Circle::new(at, r, fill)).map_err(perr),
        Marker::Square => area.draw(&Rectangle::new([(x - r, y - r), (x + r, y + r)], fill)).map_err(perr),
        Marker::Triangle => {
            area.draw(&Polygon::new(vec![(x, y - r - 1), (x + r + 1, y + r), (x - r - 1, y + r)], fill)).map_err(perr)
        }
        Marker::Diamond => area
            .draw(&Polygon::new(vec![(x, y - r - 1), (x + r + 1, y), (x, y + r + 1), (x - r - 1, y)], fill))
            .map_err(perr),
        Marker::Cross => {
            let st = look.color.stroke_width(2);
            area.draw(&PathElement::new(vec![(x - r, y - r), (x + r, y + r)], st)).map_err(perr)?;
            area.draw(&PathElement::new(vec![(x - r, y + r), (x + r, y - r)], st)).map_err(perr)
        }
    }
}

/// Markers drawn along a line: at most this many, evenly spread over its points.
const MARKERS_PER_LINE: usize = 12;

fn draw_panel<DB: DrawingBackend>(
    p: &Panel,
    area: &DrawingArea<DB, Shift>,
    rasters: Option<&mut Vec<Raster>>,
) -> std::result::Result<(), String> {
    let caption = (FONT, caption_px(area, &p.title, CAPTION_PX, (10, 10)));
    let label_style = (FONT, LABEL_PX);
    match &p.kind {
        PanelKind::Lines { series, vlines, x_range, y_range } => {
            let mut ch = ChartBuilder::on(area)
                .caption(&p.title, caption)
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(52)
                .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
                .map_err(perr)?;
            // Whole numbers on the x axis when it counts epochs or k, and on the y axis
            // when its span is a count (traces, clusters: "500", not "500.0").
            let integral = x_range.1 - x_range.0 >= 4.0;
            let x_span = x_range.1 - x_range.0;
            let x_fmt = |x: &f64| if integral { whole(x) } else { tick_label(*x, x_span, 10) };
            let mut mesh = ch.configure_mesh();
            mesh.x_desc(&p.x_label)
                .y_desc(&p.y_label)
                .x_label_formatter(&x_fmt)
                .label_style(label_style)
                .light_line_style(RGBColor(238, 238, 238));
            if !integral {
                // At most ten ticks, the count `tick_label` is told.
                mesh.x_labels(10);
            }
            if y_range.1 - y_range.0 >= WHOLE_SPAN {
                mesh.y_label_formatter(&whole);
            }
            mesh.draw().map_err(perr)?;
            for (v, label) in vlines {
                // A thin solid grey rule: dashes and dots belong to the methods' strokes.
                ch.draw_series(LineSeries::new(
                    vec![(*v, y_range.0), (*v, y_range.1)],
                    RGBColor(150, 150, 150).stroke_width(1),
                ))
                .map_err(perr)?;
                if !label.is_empty() {
                    let font = (FONT, LABEL_PX).into_font().color(&RGBColor(70, 70, 70));
                    ch.draw_series(std::iter::once(
                        EmptyElement::at((*v, y_range.1)) + Text::new(label.clone(), (4, 2), font),
                    ))
                    .map_err(perr)?;
                }
            }
            for s in series.iter().filter(|s| !s.band.is_empty()) {
                let mut poly: Vec<(f64, f64)> = s.band.iter().map(|&(x, _, hi)| (x, hi)).collect();
                poly.extend(s.band.iter().rev().map(|&(x, lo, _)| (x, lo)));
                ch.draw_series(std::iter::once(Polygon::new(poly, s.look.color.mix(0.18).filled()))).map_err(perr)?;
            }
            for (li, s) in series.iter().enumerate() {
                let style = s.look.color.stroke_width(2);
                match s.look.dash {
                    Dash::Solid => ch.draw_series(LineSeries::new(s.points.clone(), style)).map_err(perr)?,
                    Dash::Dashed => {
                        ch.draw_series(DashedLineSeries::new(s.points.clone(), 8, 5, style)).map_err(perr)?
                    }
                    Dash::Dotted => {
                        ch.draw_series(DashedLineSeries::new(s.points.clone(), 2, 4, style)).map_err(perr)?
                    }
                };
                // Markers on a subsample, offset per line so that lines on top of each
                // other still show each one's markers.
                let n = s.points.len();
                if s.look.marker != Marker::None && n > 0 {
                    let step = n.div_ceil(MARKERS_PER_LINE).max(1);
                    let pa = ch.plotting_area();
                    let flat = pa.strip_coord_spec();
                    let (bx, by) = pa.get_base_pixel();
                    let offset = (li * step / series.len()) % step;
                    for pt in s.points.iter().skip(offset).step_by(step) {
                        let (px, py) = pa.map_coordinate(pt);
                        draw_marker(&flat, (px - bx, py - by), &s.look)?;
                    }
                }
            }
        }
        PanelKind::Bars { groups, bars, y_range } => {
            let n = groups.len().max(1);
            let mut ch = ChartBuilder::on(area)
                .caption(&p.title, caption)
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(52)
                .build_cartesian_2d(-0.5f64..n as f64 - 0.5, y_range.0..y_range.1)
                .map_err(perr)?;
            let names = groups.clone();
            ch.configure_mesh()
                .disable_x_mesh()
                .x_labels(n + 1)
                .x_label_formatter(&|v| category_label(&names, *v))
                .x_desc(&p.x_label)
                .y_desc(&p.y_label)
                .label_style(label_style)
                .light_line_style(RGBColor(238, 238, 238))
                .draw()
                .map_err(perr)?;
            let nb = bars.len().max(1) as f64;
            let width = 0.8 / nb;
            for (b, s) in bars.iter().enumerate() {
                for (g, v) in s.values.iter().enumerate() {
                    let Some((mean, std)) = v else { continue };
                    let x0 = g as f64 - 0.4 + b as f64 * width;
                    let x1 = x0 + width * 0.92;
                    ch.draw_series(std::iter::once(Rectangle::new(
                        [(x0, y_range.0.max(0.0)), (x1, *mean)],
                        s.color.filled(),
                    )))
                    .map_err(perr)?;
                    if let Some(sd) = std {
                        let xm = (x0 + x1) / 2.0;
                        ch.draw_series(std::iter::once(PathElement::new(
                            vec![(xm, mean - sd), (xm, mean + sd)],
                            BLACK.stroke_width(1),
                        )))
                        .map_err(perr)?;
                    }
                }
            }
        }
        PanelKind::StackedRows { rows, parts } => {
            let n = rows.len().max(1);
            let total: f64 = (0..rows.len())
                .map(|r| parts.iter().map(|(_, _, v)| v.get(r).copied().unwrap_or(0.0)).sum::<f64>())
                .fold(0.0, f64::max);
            let x_max = if total > 0.0 { total * 1.05 } else { 1.0 };
            let mut ch = ChartBuilder::on(area)
                .caption(&p.title, caption)
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(150)
                .build_cartesian_2d(0f64..x_max, -0.5f64..n as f64 - 0.5)
                .map_err(perr)?;
            let names = rows.clone();
            let row_fmt = |v: &f64| category_label(&names, *v);
            let mut mesh = ch.configure_mesh();
            mesh.disable_y_mesh()
                .y_labels(n + 1)
                .y_label_formatter(&row_fmt)
                .x_desc(&p.x_label)
                .y_desc(&p.y_label)
                .label_style(label_style)
                .light_line_style(RGBColor(238, 238, 238));
            if x_max >= WHOLE_SPAN {
                mesh.x_label_formatter(&whole);
            }
            mesh.draw().map_err(perr)?;
            for r in 0..rows.len() {
                let mut x = 0.0;
                for (_, color, v) in parts {
                    let w = v.get(r).copied().unwrap_or(0.0);
                    if w > 0.0 {
                        let y = r as f64;
                        ch.draw_series(std::iter::once(Rectangle::new(
                            [(x, y - 0.35), (x + w, y + 0.35)],
                            color.filled(),
                        )))
                        .map_err(perr)?;
                    }
                    x += w;
                }
            }
        }
        PanelKind::Heatmap { rows, cols, values, range, annotate, names } => {
            let y_area = if names.is_some() { 70 } else { 44 };
            let caption = (FONT, caption_px(area, &p.title, CAPTION_PX, (10, COLOUR_BAR_MARGIN)));
            let mut ch = ChartBuilder::on(area)
                .caption(&p.title, caption)
                .margin(10)
                .margin_right(COLOUR_BAR_MARGIN)
                .x_label_area_size(if names.is_some() { 44 } else { 36 })
                .y_label_area_size(y_area)
                .build_cartesian_2d(0f64..*cols as f64, *rows as f64..0f64)
                .map_err(perr)?;
            let mut mesh = ch.configure_mesh();
            mesh.disable_mesh().x_desc(&p.x_label).y_desc(&p.y_label).label_style(label_style);
            if names.is_some() {
                mesh.x_labels(0).y_labels(0);
            } else {
                // At most 6 labels across (10 ran together, "90100", on a narrow panel).
                mesh.x_labels(6).x_label_formatter(&|x| format!("{x:.0}")).y_label_formatter(&|y| format!("{y:.0}"));
            }
            mesh.draw().map_err(perr)?;
            if let Some((row_names, col_names)) = names {
                // Names at the cells' centres, in the label areas (pixels of `area`).
                let pa = ch.plotting_area();
                let (ax, ay) = area.get_base_pixel();
                let centre = plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Top,
                );
                let right = plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Right,
                    plotters::style::text_anchor::VPos::Center,
                );
                for (c, n) in col_names.iter().enumerate().take(*cols) {
                    let (px, py) = pa.map_coordinate(&(c as f64 + 0.5, *rows as f64));
                    let font = (FONT, 13).into_font().color(&BLACK).pos(centre);
                    area.draw(&Text::new(n.clone(), (px - ax, py - ay + 4), font)).map_err(perr)?;
                }
                for (r, n) in row_names.iter().enumerate().take(*rows) {
                    let (px, py) = pa.map_coordinate(&(0.0, r as f64 + 0.5));
                    let font = (FONT, 13).into_font().color(&BLACK).pos(right);
                    area.draw(&Text::new(n.clone(), (px - ax - 4, py - ay), font)).map_err(perr)?;
                }
            }
            let span = (range.1 - range.0).max(1e-12);
            let color = |r: usize, c: usize| {
                let v = values[r * cols + c];
                if v.is_finite() {
                    scale(((v - range.0) / span).clamp(0.0, 1.0))
                } else {
                    WHITE
                }
            };
            if *annotate {
                // Few cells: rectangles with the value written in each (never rasterized,
                // so that the text stays on top in the SVG).
                ch.draw_series((0..*rows).flat_map(|r| {
                    (0..*cols).map(move |c| {
                        Rectangle::new([(c as f64, r as f64), (c as f64 + 1.0, r as f64 + 1.0)], color(r, c).filled())
                    })
                }))
                .map_err(perr)?;
                // The values at the largest size (≤ the labels', ≥ 8 px) that fits a cell's
                // width; none when not even that fits (they would run together).
                let cell = ch.plotting_area().dim_in_pixel().0 / (*cols).max(1) as u32;
                let px = fitting_px(area, "0.00", (8, LABEL_PX), cell.saturating_sub(4));
                for (r, c) in (0..*rows).flat_map(|r| (0..*cols).map(move |c| (r, c))) {
                    let v = values[r * cols + c];
                    let Some(px) = px.filter(|_| v.is_finite()) else { continue };
                    let dark = (v - range.0) / span > 0.55;
                    let font = (FONT, px).into_font().color(if dark { &WHITE } else { &BLACK }).pos(
                        plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Center,
                            plotters::style::text_anchor::VPos::Center,
                        ),
                    );
                    ch.draw_series(std::iter::once(Text::new(
                        format!("{v:.2}"),
                        (c as f64 + 0.5, r as f64 + 0.5),
                        font,
                    )))
                    .map_err(perr)?;
                }
            } else if let Some(out) = rasters {
                let pa = ch.plotting_area();
                let ((x, y), (w, h)) = (pa.get_base_pixel(), pa.dim_in_pixel());
                let rgb = (0..rows * cols).flat_map(|i| {
                    let RGBColor(r, g, b) = color(i / cols, i % cols);
                    [r, g, b]
                });
                out.push(Raster { x, y, w, h, cols: *cols as u32, rows: *rows as u32, rgb: rgb.collect() });
            } else {
                ch.draw_series((0..*rows).flat_map(|r| {
                    (0..*cols).map(move |c| {
                        Rectangle::new([(c as f64, r as f64), (c as f64 + 1.0, r as f64 + 1.0)], color(r, c).filled())
                    })
                }))
                .map_err(perr)?;
            }
            colour_bar(area, *range)?;
        }
        PanelKind::Points { marks, x_range, y_range } => {
            let mut ch = point_chart(area, p, *x_range, *y_range, PointAxes::Summary)?;
            for m in marks {
                let st = m.look.color.mix(0.8).stroke_width(1);
                if m.x_err > 0.0 {
                    ch.draw_series(std::iter::once(PathElement::new(
                        vec![(m.x - m.x_err, m.y), (m.x + m.x_err, m.y)],
                        st,
                    )))
                    .map_err(perr)?;
                }
                if m.y_err > 0.0 {
                    ch.draw_series(std::iter::once(PathElement::new(
                        vec![(m.x, m.y - m.y_err), (m.x, m.y + m.y_err)],
                        st,
                    )))
                    .map_err(perr)?;
                }
            }
            let pa = ch.plotting_area();
            let flat = pa.strip_coord_spec();
            let (bx, by) = pa.get_base_pixel();
            let (w, h) = flat.dim_in_pixel();
            let at: Vec<(i32, i32)> = marks
                .iter()
                .map(|m| {
                    let (px, py) = pa.map_coordinate(&(m.x, m.y));
                    (px - bx, py - by)
                })
                .collect();
            let widths: Vec<i32> = marks.iter().map(|m| label_width(&m.label)).collect();
            let placed = place_labels(&at, &widths, LABEL_PX as i32 + 2, (w as i32, h as i32));
            for ((m, &p), &l) in marks.iter().zip(&at).zip(&placed) {
                let look = Look {
                    marker: if m.look.marker == Marker::None { Marker::Circle } else { m.look.marker },
                    ..m.look
                };
                draw_marker(&flat, p, &look)?;
                let font = (FONT, LABEL_PX).into_font().color(&m.look.color);
                flat.draw(&Text::new(m.label.clone(), l, font)).map_err(perr)?;
            }
        }
        PanelKind::Scatter { clouds } => {
            let (xr, yr) = bounds(clouds.iter().flat_map(|c| c.points.iter().copied()));
            let mut ch = point_chart(area, p, xr, yr, PointAxes::Map)?;
            for c in clouds {
                ch.draw_series(c.points.iter().map(|&pt| Circle::new(pt, 2, c.color.mix(0.7).filled())))
                    .map_err(perr)?;
            }
        }
        PanelKind::ValueMap { points, value_range, y_range } => {
            let (xr, yr) = bounds(points.iter().map(|&(x, y, _)| (x, y)));
            // Equal scales on both axes (a map): widen the shorter range.
            let (w, h) = (xr.1 - xr.0, yr.1 - yr.0);
            let (xr, yr) = if let Some(yr) = *y_range {
                (xr, yr)
            } else if w > h {
                let c = (yr.0 + yr.1) / 2.0;
                (xr, (c - w / 2.0, c + w / 2.0))
            } else {
                let c = (xr.0 + xr.1) / 2.0;
                ((c - h / 2.0, c + h / 2.0), yr)
            };
            let mut ch = point_chart(area, p, xr, yr, PointAxes::Map)?;
            // Colours span the figure's own range of values (in the legend), so that
            // differences show even when every value is high.
            let (lo, hi) = value_range;
            let span = (hi - lo).max(1e-9);
            ch.draw_series(points.iter().map(|&(x, y, v)| Circle::new((x, y), 3, heat((v - lo) / span).filled())))
                .map_err(perr)?;
        }
    }
    Ok(())
}

/// Pixels kept right of a heat map for its colour bar.
const COLOUR_BAR_MARGIN: u32 = 64;

/// The colour bar of a heat map: the scale from `range.0` (bottom) to `range.1` (top) in
/// the right margin of the panel's area, labelled at both ends and the middle (with about
/// two significant decimals of the span: the ends are the data's, not round ticks).
fn colour_bar<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, range: (f64, f64)) -> std::result::Result<(), String> {
    let (w, h) = area.dim_in_pixel();
    let (x0, x1) = (w as i32 - COLOUR_BAR_MARGIN as i32 + 6, w as i32 - COLOUR_BAR_MARGIN as i32 + 18);
    let (top, bottom) = (46, h as i32 - 46);
    if bottom - top < 20 {
        return Ok(());
    }
    let steps = 48;
    for k in 0..steps {
        let t = k as f64 / (steps - 1) as f64;
        let y_hi = bottom - ((bottom - top) as f64 * (k + 1) as f64 / steps as f64).round() as i32;
        let y_lo = bottom - ((bottom - top) as f64 * k as f64 / steps as f64).round() as i32;
        area.draw(&Rectangle::new([(x0, y_hi), (x1, y_lo)], scale(t).filled())).map_err(perr)?;
    }
    area.draw(&Rectangle::new([(x0, top), (x1, bottom)], RGBColor(120, 120, 120).stroke_width(1))).map_err(perr)?;
    let span = range.1 - range.0;
    for (t, y) in [(0.0, bottom), (0.5, (top + bottom) / 2), (1.0, top)] {
        let v = range.0 + t * span;
        area.draw(&Text::new(tick_label(v, span.abs().max(1e-9), 20), (x1 + 4, y - 7), (FONT, 13))).map_err(perr)?;
    }
    Ok(())
}

/// The axes a point panel draws.
#[derive(Clone, Copy, PartialEq, Eq)]
enum PointAxes {
    /// Scatter and map panels: small labels, about five ticks, no grid.
    Map,
    /// A summary of labelled points (e.g. ACC against forgetting): the line panels' text
    /// sizes and light grid, and room on the right for the last point's label.
    Summary,
}

/// Axes of a point panel over `xr` × `yr`, styled as `style` says.
fn point_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    p: &Panel,
    xr: (f64, f64),
    yr: (f64, f64),
    style: PointAxes,
) -> std::result::Result<
    ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>,
    String,
> {
    let summary = style == PointAxes::Summary;
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(
            &p.title,
            (
                FONT,
                caption_px(area, &p.title, if summary { CAPTION_PX } else { 15 }, (10, if summary { 20 } else { 10 })),
            ),
        )
        .margin(10)
        .x_label_area_size(if summary { 40 } else { 36 })
        .y_label_area_size(52);
    if summary {
        builder.margin_right(20);
    }
    let mut ch = builder.build_cartesian_2d(xr.0..xr.1, yr.0..yr.1).map_err(perr)?;
    // Summary panels keep plotters' ten labels per axis (a light grid between), maps five.
    let ticks = if summary { 10 } else { 5 };
    let (x_fmt, y_fmt) = (|x: &f64| tick_label(*x, xr.1 - xr.0, ticks), |y: &f64| tick_label(*y, yr.1 - yr.0, ticks));
    let mut mesh = ch.configure_mesh();
    mesh.x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style((FONT, if summary { LABEL_PX } else { 12 }))
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_labels(ticks)
        .y_labels(ticks);
    if summary {
        mesh.light_line_style(RGBColor(238, 238, 238));
    } else {
        mesh.light_line_style(TRANSPARENT);
    }
    mesh.draw().map_err(perr)?;
    Ok(ch)
}

/// The width in pixels of a point label at [`LABEL_PX`] (an estimate: 0.6 em a character).
fn label_width(text: &str) -> i32 {
    (text.chars().count() as f64 * LABEL_PX as f64 * 0.6).ceil() as i32
}

/// The font size of a panel's caption on `area`: `px`, or the largest smaller size (not
/// below 10) at which the title, as the backend measures it, fits. plotters centres a
/// caption over the area inside its `margins` (left, right), so the title must fit twice
/// the distance from that centre to the nearer edge of the area (wider, it is cut).
fn caption_px<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str, px: u32, margins: (u32, u32)) -> u32 {
    let w = area.dim_in_pixel().0;
    let centre = margins.0 + w.saturating_sub(margins.0 + margins.1) / 2;
    let room = (2 * centre.min(w.saturating_sub(centre))).saturating_sub(8);
    fitting_px(area, title, (10, px), room).unwrap_or(10)
}

/// The largest font size in `sizes` (smallest, largest) at which `text`, as the backend
/// of `area` measures it, is at most `room` pixels wide; `None` when not even the
/// smallest fits.
fn fitting_px<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    sizes: (u32, u32),
    room: u32,
) -> Option<u32> {
    (sizes.0..=sizes.1.max(sizes.0)).rev().find(|&size| {
        area.estimate_text_size(text, &(FONT, size).into_text_style(area)).is_ok_and(|(tw, _)| tw <= room)
    })
}

/// Top-left corners of the labels of points `at` (pixels in a `size` area), each label
/// `widths[i]` × `height`: in order, each label takes the first of eight places around
/// its point (right above, as it used to be, then right below, left above, left below,
/// then the same farther out) whose box stays inside the area and overlaps neither a
/// label placed before nor any point's marker; if none does, the first place. Fixed
/// order, so the same figure is drawn the same way every time.
fn place_labels(at: &[(i32, i32)], widths: &[i32], height: i32, size: (i32, i32)) -> Vec<(i32, i32)> {
    const MARK: i32 = 6;
    let overlaps = |a: (i32, i32, i32, i32), b: (i32, i32, i32, i32)| a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3;
    let marks: Vec<(i32, i32, i32, i32)> = at.iter().map(|&(x, y)| (x - MARK, y - MARK, x + MARK, y + MARK)).collect();
    let mut boxes: Vec<(i32, i32, i32, i32)> = Vec::with_capacity(at.len());
    for (i, (&(x, y), &w)) in at.iter().zip(widths).enumerate() {
        let candidates = [
            (x + 7, y - height - 4),
            (x + 7, y + 4),
            (x - 7 - w, y - height - 4),
            (x - 7 - w, y + 4),
            (x + 7, y - 2 * height - 6),
            (x + 7, y + height + 6),
            (x - 7 - w, y - 2 * height - 6),
            (x - 7 - w, y + height + 6),
        ];
        let fits = |&(lx, ly): &(i32, i32)| {
            let b = (lx, ly, lx + w, ly + height);
            b.0 >= 0
                && b.1 >= 0
                && b.2 <= size.0
                && b.3 <= size.1
                && !boxes.iter().any(|&o| overlaps(b, o))
                && !marks.iter().enumerate().any(|(j, &m)| j != i && overlaps(b, m))
        };
        let (lx, ly) = candidates.iter().copied().find(|c| fits(c)).unwrap_or(candidates[0]);
        boxes.push((lx, ly, lx + w, ly + height));
    }
    boxes.iter().map(|b| (b.0, b.1)).collect()
}

/// A tick label on an axis spanning `span` with at most `ticks` ticks (the mesh's label
/// count: its steps are never finer than span / ticks): as many decimals as tell
/// neighbouring ticks apart (none from a step of 1 up), and no "-0".
pub(crate) fn tick_label(v: f64, span: f64, ticks: usize) -> String {
    let step = (span.abs() / ticks.max(1) as f64).max(1e-12);
    let decimals = if step >= 1.0 { 0 } else { (-step.log10() - 1e-9).ceil() as usize };
    let s = format!("{v:.decimals$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// The name of category i at coordinate i (whole numbers only; empty elsewhere).
fn category_label(names: &[String], v: f64) -> String {
    let i = v.round();
    if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
        names[i as usize].clone()
    } else {
        String::new()
    }
}

/// Bounds of a point set with a 5 % margin (a unit box when empty or flat).
pub(super) fn bounds(points: impl Iterator<Item = (f64, f64)>) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in points.filter(|(x, y)| x.is_finite() && y.is_finite()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let pad = |a: f64, b: f64| {
        if !a.is_finite() {
            (0.0, 1.0)
        } else if b - a < 1e-9 {
            (a - 0.5, b + 0.5)
        } else {
            (a - 0.05 * (b - a), b + 0.05 * (b - a))
        }
    };
    (pad(x0, x1), pad(y0, y1))
}

/// White → dark blue, for similarity matrices.
fn scale(t: f64) -> RGBColor {
    let lerp = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(lerp(255.0, 8.0), lerp(255.0, 48.0), lerp(255.0, 107.0))
}

/// Okabe–Ito vermillion (0) → light grey (0.5) → Okabe–Ito blue (1), for confidence
/// maps: a diverging scale that the common colour-vision deficiencies keep apart (it
/// replaces a red → green one).
pub fn heat(v: f64) -> RGBColor {
    let v = v.clamp(0.0, 1.0);
    let (lo, mid, hi) = ((213.0, 94.0, 0.0), (221.0, 221.0, 221.0), (0.0, 114.0, 178.0));
    let (a, b, t) = if v < 0.5 { (lo, mid, v * 2.0) } else { (mid, hi, (v - 0.5) * 2.0) };
    let l = |x: f64, y: f64| (x + (y - x) * t).round() as u8;
    RGBColor(l(a.0, b.0), l(a.1, b.1), l(a.2, b.2))
}

/// PNG bytes of a `w × h` RGB buffer, at the encoder's best compression (figures are
/// mostly flat colour: the smoke report's figures 12 MB → 6.3 MB, recall_at_k.png 502 →
/// 184 KB, against its fast default).
fn png_bytes(w: u32, h: u32, rgb: Vec<u8>, name: &str) -> Result<Vec<u8>> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    if rgb.len() != (w as usize) * (h as usize) * 3 {
        return Err(Error::Invalid(format!("figure {name}: buffer size mismatch")));
    }
    let mut png = Vec::new();
    PngEncoder::new_with_quality(&mut png, CompressionType::Best, FilterType::Adaptive)
        .write_image(&rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::Invalid(format!("figure {name}: PNG encoding failed: {e}")))?;
    Ok(png)
}

/// The SVG of `chart`, heat maps embedded as PNG images (see the module documentation).
pub fn svg(chart: &Chart, name: &str) -> Result<String> {
    use base64::Engine;
    let (w, h) = chart.size();
    let mut svg = String::new();
    let mut rasters = Vec::new();
    render_with(chart, SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area(), Some(&mut rasters))
        .map_err(|e| Error::Invalid(format!("figure {name}: {e}")))?;
    let mut images = String::new();
    for r in rasters {
        let png = png_bytes(r.cols, r.rows, r.rgb, name)?;
        images.push_str(&format!(
            "<image x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" preserveAspectRatio=\"none\" \
             image-rendering=\"pixelated\" style=\"image-rendering:pixelated\" href=\"data:image/png;base64,{}\"/>\n",
            r.x,
            r.y,
            r.w,
            r.h,
            base64::engine::general_purpose::STANDARD.encode(png)
        ));
    }
    let end = svg.rfind("</svg>").ok_or_else(|| Error::Invalid(format!("figure {name}: SVG without </svg>")))?;
    svg.insert_str(end, &images);
    Ok(svg)
}

/// Writes `<dir>/<name>.png` and `<dir>/<name>.svg` (atomically); returns both paths.
pub fn save(chart: &Chart, dir: &Path, name: &str) -> Result<Vec<PathBuf>> {
    let (w, h) = chart.size();
    let svg = svg(chart, name)?;
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    render(chart, BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area())
        .map_err(|e| Error::Invalid(format!("figure {name}: {e}")))?;
    let png = png_bytes(w, h, rgb, name)?;
    let (p_png, p_svg) = (dir.join(format!("{name}.png")), dir.join(format!("{name}.svg")));
    write_atomic(&p_png, &png)?;
    write_atomic(&p_svg, svg.as_bytes())?;
    Ok(vec![p_png, p_svg])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Labels of points at one spot, or crowded together, are placed without overlapping
    /// each other or another point's marker, inside the area; a lone point keeps the
    /// place right above it.
    #[test]
    fn point_labels_do_not_overlap() {
        let at = [(100, 100), (100, 100), (104, 102), (300, 200)];
        let widths = [40, 60, 50, 30];
        let h = 17;
        let placed = place_labels(&at, &widths, h, (400, 300));
        let boxes: Vec<(i32, i32, i32, i32)> =
            placed.iter().zip(&widths).map(|(&(x, y), &w)| (x, y, x + w, y + h)).collect();
        for (a, ba) in boxes.iter().enumerate() {
            assert!(ba.0 >= 0 && ba.1 >= 0 && ba.2 <= 400 && ba.3 <= 300, "label {a} inside: {ba:?}");
            for (b, bb) in boxes.iter().enumerate().filter(|(b, _)| *b != a) {
                let apart = ba.2 <= bb.0 || bb.2 <= ba.0 || ba.3 <= bb.1 || bb.3 <= ba.1;
                assert!(apart, "labels {a} and {b} overlap: {ba:?} {bb:?}");
            }
        }
        assert_eq!(placed[3], (307, 200 - h - 4), "a lone point's label sits right above it");
        // At the right edge the label goes left of its point.
        let edge = place_labels(&[(395, 100)], &[40], h, (400, 300));
        assert_eq!(edge[0], (395 - 7 - 40, 100 - h - 4));
    }

    #[test]
    fn tick_labels_tell_neighbouring_ticks_apart_and_never_read_minus_zero() {
        // Metres on a map: whole numbers.
        assert_eq!(tick_label(250.0, 300.0, 5), "250");
        assert_eq!(tick_label(5.0, 5.0, 5), "5");
        // PCA coordinates spanning 0.5 in 5 ticks: steps of 0.1, one decimal.
        assert_eq!(tick_label(0.2, 0.5, 5), "0.2");
        // Spanning 0.02: steps of 0.004, three decimals.
        assert_eq!(tick_label(-0.004, 0.02, 5), "-0.004");
        // A tiny negative rounded away reads 0.
        assert_eq!(tick_label(-0.0001, 0.5, 5), "0.0");
        assert_eq!(tick_label(-0.3, 300.0, 5), "0");
        // ACC spanning 0.45 in up to 10 ticks: steps of 0.05, two decimals (one decimal
        // read "0.1, 0.1, 0.2, 0.2").
        assert_eq!(tick_label(0.15, 0.45, 10), "0.15");
    }

    /// A caption keeps its size when it fits its panel, and shrinks to fit when it does
    /// not (the memory figure's heat-map titles were cut at both ends).
    #[test]
    fn captions_shrink_to_fit_their_panel() {
        register_font();
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (520, 300)).into_drawing_area();
            let long = "dynamic-memory share per trajectory (darkest ≥ 0.66, max 1.00)";
            let width = |px: u32| root.estimate_text_size(long, &(FONT, px).into_text_style(&root)).unwrap().0;
            assert_eq!(caption_px(&root, "short", 18, (10, 10)), 18);
            // Centred over 10..456 (a heat map's colour-bar margin on the right): the title
            // may be 2 × 233 − 8 = 458 pixels wide, not the area's 520.
            let px = caption_px(&root, long, 18, (10, 64));
            assert!(width(18) > 458, "the case: {}", width(18));
            assert!(width(px) <= 458 && width(px + 1) > 458, "the largest size that fits: {px}");
            assert!(caption_px(&root, long, 18, (10, 10)) > px, "equal margins leave more room");
            let narrow = root.shrink((0, 0), (60, 300));
            assert_eq!(caption_px(&narrow, long, 18, (10, 10)), 10, "never below 10");
        }
    }

    /// Over spans and label counts, the ticks a mesh draws (a step of 1, 2 or 5 × 10^k, the
    /// finest not finer than span / ticks) have pairwise distinct labels.
    #[test]
    fn tick_labels_of_every_nice_step_are_distinct() {
        for ticks in [5, 10] {
            for k in 0..400 {
                let span = 10f64.powf(-3.0 + 6.0 * k as f64 / 400.0);
                let min = span / ticks as f64;
                let mag = 10f64.powf(min.log10().floor());
                let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= min * (1.0 - 1e-12)).unwrap();
                let start = (-span / 2.0 / step).ceil() * step;
                let labels: Vec<String> = (0..=ticks + 1)
                    .map(|i| start + i as f64 * step)
                    .filter(|v| *v <= span / 2.0 + 1e-12)
                    .map(|v| tick_label(v, span, ticks))
                    .collect();
                let distinct: std::collections::BTreeSet<&String> = labels.iter().collect();
                assert_eq!(distinct.len(), labels.len(), "span {span}, {ticks} ticks: {labels:?}");
            }
        }
    }

    fn heatmap(rows: usize, cols: usize) -> (Chart, Vec<f64>) {
        let values: Vec<f64> = (0..rows * cols).map(|i| ((i * 37) % 101) as f64 / 100.0).collect();
        let panel = Panel {
            title: "m".into(),
            x_label: "query".into(),
            y_label: "reference".into(),
            kind: PanelKind::Heatmap {
                rows,
                cols,
                values: values.clone(),
                range: (0.0, 1.0),
                annotate: false,
                names: None,
            },
        };
        let chart = Chart {
            title: "t".into(),
            panels: vec![panel.clone(), panel],
            columns: 2,
            panel_size: (300, 280),
            legend: vec![],
        };
        (chart, values)
    }

    /// The SVG holds one image per heat map, decoding to `cols × rows` pixels of the cells'
    /// colours, placed on the plotting area; no per-cell rectangles.
    #[test]
    fn svg_heatmaps_are_embedded_images_of_the_cells() {
        use base64::Engine;
        let (rows, cols) = (30, 50);
        let (chart, values) = heatmap(rows, cols);
        let text = svg(&chart, "t").unwrap();
        let doc = roxmltree::Document::parse(&text).unwrap();
        let images: Vec<_> = doc.descendants().filter(|n| n.has_tag_name("image")).collect();
        assert_eq!(images.len(), 2);
        let rects = doc.descendants().filter(|n| n.has_tag_name("rect")).count();
        // 1 500 cells a panel: far fewer rectangles than that (the frame, the colour bar's
        // 48 steps and its outline a panel).
        assert!(rects < 2 * 50 + 50, "{rects} rects: cells drawn as vectors");
        let (fw, fh) = chart.size();
        for (k, im) in images.iter().enumerate() {
            let num = |a: &str| im.attribute(a).unwrap().parse::<f64>().unwrap();
            let (x, y, w, h) = (num("x"), num("y"), num("width"), num("height"));
            assert!(x >= k as f64 * 300.0 && x + w <= (k as f64 + 1.0) * 300.0 && w > 150.0, "panel {k}: x {x} w {w}");
            assert!(y > 0.0 && y + h <= fh as f64 && h > 120.0 && x + w <= fw as f64);
            let href = im.attribute("href").unwrap();
            let b64 = href.strip_prefix("data:image/png;base64,").unwrap();
            let png = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
            let img = image::load_from_memory(&png).unwrap().to_rgb8();
            assert_eq!(img.dimensions(), (cols as u32, rows as u32));
            for (r, c) in [(0, 0), (7, 31), (rows - 1, cols - 1)] {
                let RGBColor(er, eg, eb) = scale(values[r * cols + c]);
                assert_eq!(img.get_pixel(c as u32, r as u32).0, [er, eg, eb], "cell ({r}, {c})");
            }
        }
    }

    /// Annotated heat maps write each value at the largest size that fits its cell (the
    /// trajectory R matrix's 8 × 8 values ran together at the labels' size), and none
    /// where not even 8 pixels fit.
    #[test]
    fn heatmap_values_are_written_only_where_they_fit() {
        // (values written, their largest font size) of an annotated rows × cols map.
        let written = |rows: usize, cols: usize| {
            let (mut chart, values) = heatmap(rows, cols);
            for p in &mut chart.panels {
                if let PanelKind::Heatmap { annotate, .. } = &mut p.kind {
                    *annotate = true;
                }
            }
            let text = svg(&chart, "t").unwrap();
            let doc = roxmltree::Document::parse(&text).unwrap();
            let cells: Vec<(String, f64)> = doc
                .descendants()
                .filter(|n| n.has_tag_name("text"))
                .filter_map(|n| Some((n.text()?.trim().to_string(), n.attribute("font-size")?.parse().ok()?)))
                .filter(|(t, _)| values.iter().any(|v| format!("{v:.2}") == *t))
                .collect();
            (cells.len(), cells.iter().map(|c| c.1).fold(0.0, f64::max))
        };
        // (The colour bars' three labels a panel may match a value too: at most 6 more.)
        // 3 × 3 in a 300-pixel panel: every value of both panels, at the labels' size.
        let (n3, px3) = written(3, 3);
        assert!((18..=24).contains(&n3), "{n3}");
        // 8 × 8: every value, smaller.
        let (n8, px8) = written(8, 8);
        assert!((128..=134).contains(&n8), "{n8}");
        assert!(px8 < px3, "{px8} vs {px3}");
        // 30 × 30: cells of ≈ 6 pixels, no value (of 1 800).
        assert!(written(30, 30).0 <= 6);
    }

    /// The PNG still draws the cells: the centre of a cell of the first panel has its colour.
    #[test]
    fn png_heatmaps_draw_the_cells() {
        let (rows, cols) = (4, 5);
        let (chart, values) = heatmap(rows, cols);
        let dir = tempfile::tempdir().unwrap();
        save(&chart, dir.path(), "h").unwrap();
        let img = image::open(dir.path().join("h.png")).unwrap().to_rgb8();
        let text = svg(&chart, "t").unwrap();
        let doc = roxmltree::Document::parse(&text).unwrap();
        let im = doc.descendants().find(|n| n.has_tag_name("image")).unwrap();
        let num = |a: &str| im.attribute(a).unwrap().parse::<f64>().unwrap();
        let (x, y, w, h) = (num("x"), num("y"), num("width"), num("height"));
        for (r, c) in [(0usize, 0usize), (2, 3), (3, 4)] {
            let px = x + (c as f64 + 0.5) * w / cols as f64;
            let py = y + (r as f64 + 0.5) * h / rows as f64;
            let RGBColor(er, eg, eb) = scale(values[r * cols + c]);
            assert_eq!(img.get_pixel(px as u32, py as u32).0, [er, eg, eb], "cell ({r}, {c})");
        }
    }
}
