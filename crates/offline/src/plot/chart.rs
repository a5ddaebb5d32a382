//! A small figure model (a title and rows of panels with lines, shapes and markers) and its
//! rendering with plotters, once per backend: PNG through the bitmap backend, SVG through the
//! SVG backend. Keeping the figures as data lets tests look at what a figure holds (a bound
//! curve, an obstacle) without reading pixels, and keeps the plotters calls in one place.
//!
//! Everything is clipped to the panel's ranges here (lines by Liang–Barsky, polygons by
//! Sutherland–Hodgman), so a circle that reaches past the axes ends at the frame. Long series
//! are thinned to a few thousand points per line keeping each bucket's extremes, so spikes
//! stay visible and SVG files stay small.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, bail};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// Line colours (matplotlib's tab10): distinguishable, and printable in grey.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
/// Bounds and limits: a red that no trace uses ([`TRACES`] has no red).
pub const BOUND: RGBColor = RGBColor(200, 30, 30);
pub const GREY: RGBColor = RGBColor(110, 110, 110);
pub const DARK: RGBColor = RGBColor(30, 30, 30);
/// Hold spans, filled translucent under the lines.
pub const HOLD: RGBColor = RGBColor(90, 130, 200);
/// How opaque a hold span is.
pub const HOLD_OPACITY: f64 = 0.35;

/// Colours of the traces in a panel that also shows bounds or limits: [`PALETTE`] without
/// its red (the bounds' colour), its brown (too near that red) and its grey (the own-branch
/// bound, ρ). Seven: one per joint of a 7-joint arm.
pub const TRACES: [RGBColor; 7] = [
    PALETTE[0], PALETTE[2], PALETTE[3], PALETTE[4], PALETTE[6], PALETTE[8], PALETTE[9],
];

/// Most points a line keeps (pairs of per-bucket extremes).
const MAX_POINTS: usize = 4000;

/// One polyline.
#[derive(Debug, Clone)]
pub struct Line {
    /// Legend text; `None` keeps it out of the legend.
    pub label: Option<String>,
    pub color: RGBColor,
    pub width: u32,
    pub dashed: bool,
    pub points: Vec<(f64, f64)>,
}

impl Line {
    pub fn new(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Line {
        Line {
            label: Some(label.into()),
            color,
            width: 2,
            dashed: false,
            points,
        }
    }

    pub fn unlabelled(mut self) -> Line {
        self.label = None;
        self
    }

    pub fn dashed(mut self) -> Line {
        self.dashed = true;
        self
    }

    pub fn width(mut self, width: u32) -> Line {
        self.width = width;
        self
    }
}

/// Marker shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerKind {
    Circle,
    Cross,
    Triangle,
}

/// Everything else a panel can hold.
#[derive(Debug, Clone)]
pub enum Shape {
    /// A closed polygon in data coordinates, filled with `fill` at `opacity`, outlined.
    Polygon {
        label: Option<String>,
        points: Vec<(f64, f64)>,
        color: RGBColor,
        opacity: f64,
    },
    /// An axis-aligned rectangle (histogram bars, flag spans).
    Rect {
        from: (f64, f64),
        to: (f64, f64),
        color: RGBColor,
    },
    Marker {
        label: Option<String>,
        kind: MarkerKind,
        at: (f64, f64),
        color: RGBColor,
        size: u32,
    },
    /// A span of x over the whole height (a hold), filled at `opacity` under everything else.
    Band {
        label: Option<String>,
        from: f64,
        to: f64,
        color: RGBColor,
        opacity: f64,
    },
}

/// One set of axes.
#[derive(Debug, Clone)]
pub struct Panel {
    pub caption: String,
    pub x_desc: String,
    pub y_desc: String,
    pub x_range: (f64, f64),
    pub y_range: (f64, f64),
    /// Widen one range so that a metre is as long on both axes (paths).
    pub equal_aspect: bool,
    /// Names for integer y positions 0, 1, … (a timeline of flags).
    pub y_categories: Option<Vec<String>>,
    /// Tick labels of x when the data is not plain (e.g. log10 of a duration).
    pub x_format: Option<fn(f64) -> String>,
    /// Tick labels of y when the data is not plain (e.g. log10 of a length).
    pub y_format: Option<fn(f64) -> String>,
    /// Pixels left of the axes for the y tick labels and description.
    pub y_label_area: u32,
    pub shapes: Vec<Shape>,
    pub lines: Vec<Line>,
    pub legend: Option<SeriesLabelPosition>,
}

impl Panel {
    pub fn new(caption: impl Into<String>, x_desc: &str, y_desc: &str) -> Panel {
        Panel {
            caption: caption.into(),
            x_desc: x_desc.to_string(),
            y_desc: y_desc.to_string(),
            x_range: (0.0, 1.0),
            y_range: (0.0, 1.0),
            equal_aspect: false,
            y_categories: None,
            x_format: None,
            y_format: None,
            y_label_area: Y_LABEL_AREA,
            shapes: Vec::new(),
            lines: Vec::new(),
            legend: Some(SeriesLabelPosition::UpperRight),
        }
    }

    /// Ranges around every line and shape, with a margin (fraction of the span).
    pub fn fit(&mut self, margin: f64) {
        let mut xs = Extent::default();
        let mut ys = Extent::default();
        for l in &self.lines {
            for &(x, y) in &l.points {
                xs.add(x);
                ys.add(y);
            }
        }
        for s in &self.shapes {
            match s {
                Shape::Polygon { points, .. } => points.iter().for_each(|&(x, y)| {
                    xs.add(x);
                    ys.add(y);
                }),
                Shape::Rect { from, to, .. } => {
                    xs.add(from.0);
                    xs.add(to.0);
                    ys.add(from.1);
                    ys.add(to.1);
                }
                Shape::Marker { at, .. } => {
                    xs.add(at.0);
                    ys.add(at.1);
                }
                Shape::Band { from, to, .. } => {
                    xs.add(*from);
                    xs.add(*to);
                }
            }
        }
        self.x_range = xs.range(margin);
        self.y_range = ys.range(margin);
    }
}

/// A figure: a title over rows of panels (each row split evenly among its panels).
#[derive(Debug, Clone)]
pub struct Figure {
    /// File stem: `<name>.png`, `<name>.svg`.
    pub name: String,
    pub title: String,
    pub size: (u32, u32),
    pub rows: Vec<Vec<Panel>>,
    /// Lines of small text under the panels (what a line means, how to read a panel).
    pub notes: Vec<String>,
}

/// The smallest panel that still has room for its axes and some data (pixels).
pub const MIN_PANEL: (u32, u32) = (220, 150);
const TITLE_AREA: u32 = 40;
const NOTE_LINE: u32 = 18;

impl Figure {
    /// The smallest size at which every panel gets [`MIN_PANEL`].
    pub fn min_size(&self) -> (u32, u32) {
        let cols = self.rows.iter().map(Vec::len).max().unwrap_or(1).max(1) as u32;
        let rows = self.rows.len().max(1) as u32;
        (
            cols * MIN_PANEL.0,
            rows * MIN_PANEL.1 + TITLE_AREA + self.notes_height(),
        )
    }

    fn notes_height(&self) -> u32 {
        if self.notes.is_empty() {
            0
        } else {
            self.notes.len() as u32 * NOTE_LINE + 10
        }
    }
}

/// The smallest and largest finite values seen.
#[derive(Debug, Clone, Copy)]
pub struct Extent {
    pub lo: f64,
    pub hi: f64,
}

impl Default for Extent {
    fn default() -> Self {
        Extent {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }
}

impl Extent {
    pub fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    /// `[lo, hi]` widened by `margin` of the span; a point or nothing gets a unit span.
    pub fn range(&self, margin: f64) -> (f64, f64) {
        if self.lo > self.hi {
            return (0.0, 1.0);
        }
        let span = self.hi - self.lo;
        if span <= f64::EPSILON * self.hi.abs().max(1.0) {
            let pad = (self.hi.abs() * 0.1)
                .max(1e-9)
                .max(if self.hi == 0.0 { 1.0 } else { 0.0 });
            return (self.lo - pad, self.hi + pad);
        }
        (self.lo - margin * span, self.hi + margin * span)
    }
}

/// At most about `max` points: the first, the last, and per bucket its lowest and highest
/// point in x order.
pub fn thin(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max || max < 4 {
        return points.to_vec();
    }
    let buckets = max / 2;
    let per = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    for chunk in points.chunks(per) {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[lo].1 {
                lo = i;
            }
            if p.1 > chunk[hi].1 {
                hi = i;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    if let (Some(first), Some(last)) = (points.first(), points.last()) {
        if out.first() != Some(first) {
            out.insert(0, *first);
        }
        if out.last() != Some(last) {
            out.push(*last);
        }
    }
    out
}

/// Pieces of a polyline inside the rectangle (Liang–Barsky per segment).
pub fn clip_polyline(points: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let mut pieces: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    let inside = |p: (f64, f64)| p.0 >= x.0 && p.0 <= x.1 && p.1 >= y.0 && p.1 <= y.1;
    if points.len() == 1 && inside(points[0]) {
        return vec![points.to_vec()];
    }
    for w in points.windows(2) {
        let (p, q) = (w[0], w[1]);
        if !(p.0.is_finite() && p.1.is_finite() && q.0.is_finite() && q.1.is_finite()) {
            if current.len() > 1 {
                pieces.push(std::mem::take(&mut current));
            }
            current.clear();
            continue;
        }
        let (dx, dy) = (q.0 - p.0, q.1 - p.1);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let mut visible = true;
        for (pk, qk) in [
            (-dx, p.0 - x.0),
            (dx, x.1 - p.0),
            (-dy, p.1 - y.0),
            (dy, y.1 - p.1),
        ] {
            if pk == 0.0 {
                if qk < 0.0 {
                    visible = false;
                    break;
                }
            } else {
                let r = qk / pk;
                if pk < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        if !visible || t0 > t1 {
            if current.len() > 1 {
                pieces.push(std::mem::take(&mut current));
            }
            current.clear();
            continue;
        }
        let a = (p.0 + t0 * dx, p.1 + t0 * dy);
        let b = (p.0 + t1 * dx, p.1 + t1 * dy);
        if current.last() != Some(&a) {
            if current.len() > 1 {
                pieces.push(std::mem::take(&mut current));
            }
            current.clear();
            current.push(a);
        }
        current.push(b);
        if t1 < 1.0 {
            pieces.push(std::mem::take(&mut current));
        }
    }
    if current.len() > 1 {
        pieces.push(current);
    }
    pieces
}

/// The part of a polygon inside the rectangle (Sutherland–Hodgman).
pub fn clip_polygon(points: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> Vec<(f64, f64)> {
    type Edge = (
        fn((f64, f64), f64) -> bool,
        fn((f64, f64), (f64, f64), f64) -> (f64, f64),
    );
    fn cut_x(p: (f64, f64), q: (f64, f64), v: f64) -> (f64, f64) {
        (v, p.1 + (q.1 - p.1) * (v - p.0) / (q.0 - p.0))
    }
    fn cut_y(p: (f64, f64), q: (f64, f64), v: f64) -> (f64, f64) {
        (p.0 + (q.0 - p.0) * (v - p.1) / (q.1 - p.1), v)
    }
    let edges: [(Edge, f64); 4] = [
        ((|p, v| p.0 >= v, cut_x), x.0),
        ((|p, v| p.0 <= v, cut_x), x.1),
        ((|p, v| p.1 >= v, cut_y), y.0),
        ((|p, v| p.1 <= v, cut_y), y.1),
    ];
    let mut poly = points.to_vec();
    for ((inside, cut), v) in edges {
        if poly.is_empty() {
            break;
        }
        let mut out = Vec::with_capacity(poly.len() + 4);
        for i in 0..poly.len() {
            let cur = poly[i];
            let prev = poly[(i + poly.len() - 1) % poly.len()];
            match (inside(prev, v), inside(cur, v)) {
                (true, true) => out.push(cur),
                (true, false) => out.push(cut(prev, cur, v)),
                (false, true) => {
                    out.push(cut(prev, cur, v));
                    out.push(cur);
                }
                (false, false) => {}
            }
        }
        poly = out;
    }
    poly
}

/// Points of a circle in data coordinates.
pub fn circle(centre: (f64, f64), radius: f64, n: usize) -> Vec<(f64, f64)> {
    (0..=n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            (centre.0 + radius * a.cos(), centre.1 + radius * a.sin())
        })
        .collect()
}

/// Registers a TrueType font as plotters' "sans-serif" (ab_glyph draws the PNG text; the SVG
/// names the family and lets the viewer render it). DejaVu Sans from fonts-dejavu-core, else
/// whatever fontconfig's `fc-match sans-serif` names.
pub fn ensure_fonts() -> anyhow::Result<()> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let candidates = |style: &str| -> Vec<String> {
            let mut c = vec![format!("/usr/share/fonts/truetype/dejavu/DejaVuSans{style}.ttf")];
            let pattern = if style.is_empty() {
                "sans-serif".to_string()
            } else {
                "sans-serif:bold".to_string()
            };
            if let Ok(out) = std::process::Command::new("fc-match")
                .args(["-f", "%{file}", &pattern])
                .output()
                && out.status.success()
            {
                c.push(String::from_utf8_lossy(&out.stdout).trim().to_string());
            }
            c
        };
        let load = |style: &str| -> Option<&'static [u8]> {
            candidates(style)
                .iter()
                .filter(|p| p.ends_with(".ttf") || p.ends_with(".otf"))
                .find_map(|p| std::fs::read(p).ok())
                .map(|bytes| &*Box::leak(bytes.into_boxed_slice()))
        };
        let regular = load("").ok_or_else(|| {
            "no TrueType font found for the plots' text: install Debian packages fontconfig and fonts-dejavu-core".to_string()
        })?;
        plotters::style::register_font("sans-serif", FontStyle::Normal, regular)
            .map_err(|_| "the sans-serif font file is not a usable TrueType font".to_string())?;
        if let Some(bold) = load("-Bold") {
            let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, bold);
        }
        Ok(())
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Label areas of a panel (pixels), shared by the layout and the aspect computation.
const X_LABEL_AREA: u32 = 48;
const Y_LABEL_AREA: u32 = 78;
const CAPTION_AREA: u32 = 26;
const MARGIN: u32 = 12;

fn equalize(panel: &Panel, (w, h): (u32, u32)) -> ((f64, f64), (f64, f64)) {
    let (mut x, mut y) = (panel.x_range, panel.y_range);
    if !panel.equal_aspect {
        return (x, y);
    }
    let pw = w.saturating_sub(panel.y_label_area + 2 * MARGIN).max(1) as f64;
    let ph = h
        .saturating_sub(X_LABEL_AREA + CAPTION_AREA + 2 * MARGIN)
        .max(1) as f64;
    let (sx, sy) = ((x.1 - x.0) / pw, (y.1 - y.0) / ph);
    if sx > sy {
        let mid = 0.5 * (y.0 + y.1);
        let half = 0.5 * sx * ph;
        y = (mid - half, mid + half);
    } else {
        let mid = 0.5 * (x.0 + x.1);
        let half = 0.5 * sy * pw;
        x = (mid - half, mid + half);
    }
    (x, y)
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel) -> DrawResult<DB> {
    let (x, y) = equalize(panel, area.dim_in_pixel());
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.caption, ("sans-serif", 17))
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(panel.y_label_area)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    {
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(&panel.x_desc)
            .y_desc(&panel.y_desc)
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(215, 215, 215));
        let categories = panel.y_categories.clone();
        // A tick a billionth of the span from zero is zero (float noise of the tick grid).
        let y_span = y.1 - y.0;
        let formatter = move |v: &f64| -> String {
            match &categories {
                Some(names) => {
                    let k = v.round();
                    if (v - k).abs() < 1e-6 && k >= 0.0 {
                        names.get(k as usize).cloned().unwrap_or_default()
                    } else {
                        String::new()
                    }
                }
                None => format_tick(if v.abs() < 1e-9 * y_span { 0.0 } else { *v }),
            }
        };
        let x_span = x.1 - x.0;
        let x_format = panel.x_format;
        let x_formatter = move |v: &f64| match x_format {
            Some(f) => f(*v),
            None => format_tick(if v.abs() < 1e-9 * x_span { 0.0 } else { *v }),
        };
        let y_format = panel.y_format;
        let formatter = move |v: &f64| -> String {
            match y_format {
                Some(f) => f(*v),
                None => formatter(v),
            }
        };
        if let Some(names) = &panel.y_categories {
            mesh.y_labels(names.len() * 2 + 1);
        }
        mesh.max_light_lines(4);
        mesh.y_label_formatter(&formatter);
        mesh.x_label_formatter(&x_formatter);
        mesh.draw()?;
    }

    // Bands first: everything else is drawn over them.
    for s in &panel.shapes {
        if let Shape::Band {
            label,
            from,
            to,
            color,
            opacity,
        } = s
        {
            let (a, b) = (from.clamp(x.0, x.1), to.clamp(x.0, x.1));
            if a >= b {
                continue;
            }
            let fill = color.mix(*opacity).filled();
            let series =
                chart.draw_series(std::iter::once(Rectangle::new([(a, y.0), (b, y.1)], fill)))?;
            if let Some(label) = label {
                let (c, o) = (*color, *opacity);
                series.label(label).legend(move |(lx, ly)| {
                    Rectangle::new([(lx, ly - 5), (lx + 18, ly + 5)], c.mix(o).filled())
                });
            }
        }
    }
    for s in &panel.shapes {
        match s {
            Shape::Band { .. } => {}
            Shape::Polygon {
                label,
                points,
                color,
                opacity,
            } => {
                let clipped = clip_polygon(points, x, y);
                if clipped.len() < 3 {
                    continue;
                }
                let fill = color.mix(*opacity).filled();
                let series =
                    chart.draw_series(std::iter::once(Polygon::new(clipped.clone(), fill)))?;
                if let Some(label) = label {
                    let c = *color;
                    series.label(label).legend(move |(lx, ly)| {
                        Rectangle::new([(lx, ly - 5), (lx + 18, ly + 5)], c.mix(0.5).filled())
                    });
                }
                for piece in clip_polyline(points, x, y) {
                    chart.draw_series(std::iter::once(PathElement::new(
                        piece,
                        color.stroke_width(2),
                    )))?;
                }
            }
            Shape::Rect { from, to, color } => {
                let a = (from.0.clamp(x.0, x.1), from.1.clamp(y.0, y.1));
                let b = (to.0.clamp(x.0, x.1), to.1.clamp(y.0, y.1));
                if a.0 < b.0 && a.1 < b.1 {
                    chart.draw_series(std::iter::once(Rectangle::new([a, b], color.filled())))?;
                }
            }
            Shape::Marker {
                label,
                kind,
                at,
                color,
                size,
            } => {
                if at.0 < x.0 || at.0 > x.1 || at.1 < y.0 || at.1 > y.1 {
                    continue;
                }
                let (c, sz) = (*color, *size as i32);
                let style = ShapeStyle::from(c).stroke_width(2);
                let series = match kind {
                    MarkerKind::Circle => {
                        chart.draw_series(std::iter::once(Circle::new(*at, sz, c.filled())))?
                    }
                    MarkerKind::Cross => {
                        chart.draw_series(std::iter::once(Cross::new(*at, sz, style)))?
                    }
                    MarkerKind::Triangle => chart
                        .draw_series(std::iter::once(TriangleMarker::new(*at, sz, c.filled())))?,
                };
                if let Some(label) = label {
                    let k = *kind;
                    series
                        .label(label)
                        .legend(move |p| -> DynElement<'static, DB, (i32, i32)> {
                            let p = (p.0 + 9, p.1);
                            match k {
                                MarkerKind::Circle => Circle::new(p, 5, c.filled()).into_dyn(),
                                MarkerKind::Cross => {
                                    Cross::new(p, 5, ShapeStyle::from(c).stroke_width(2)).into_dyn()
                                }
                                MarkerKind::Triangle => {
                                    TriangleMarker::new(p, 6, c.filled()).into_dyn()
                                }
                            }
                        });
                }
            }
        }
    }

    for line in &panel.lines {
        let style = ShapeStyle::from(line.color).stroke_width(line.width);
        let points = thin(&line.points, MAX_POINTS);
        let mut first = true;
        for piece in clip_polyline(&points, x, y) {
            let series = if line.dashed {
                chart.draw_series(DashedLineSeries::new(piece, 8, 5, style))?
            } else {
                chart.draw_series(LineSeries::new(piece, style))?
            };
            if first && let Some(label) = &line.label {
                let c = line.color;
                let w = line.width;
                series.label(label).legend(move |(lx, ly)| {
                    PathElement::new(vec![(lx, ly), (lx + 18, ly)], c.stroke_width(w))
                });
            }
            first = false;
        }
    }

    if let Some(position) = panel.legend.clone() {
        let has_labels = panel
            .lines
            .iter()
            .any(|l| l.label.is_some() && !l.points.is_empty())
            || panel.shapes.iter().any(|s| {
                matches!(
                    s,
                    Shape::Polygon { label: Some(_), .. }
                        | Shape::Marker { label: Some(_), .. }
                        | Shape::Band { label: Some(_), .. }
                )
            });
        if has_labels {
            chart
                .configure_series_labels()
                .position(position)
                .label_font(("sans-serif", 13))
                .background_style(WHITE.mix(0.85))
                .border_style(GREY)
                .draw()?;
        }
    }
    Ok(())
}

/// Tick labels: short, without float noise (0.30000000000000004 → 0.3).
pub fn format_tick(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let text = format!("{v:.6}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" {
        "0".into()
    } else {
        text.to_string()
    }
}

fn draw_figure<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, fig: &Figure) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let body = root.titled(&fig.title, ("sans-serif", 22))?;
    let notes = fig.notes_height();
    let (body, foot) = body.split_vertically(body.dim_in_pixel().1.saturating_sub(notes));
    for (k, note) in fig.notes.iter().enumerate() {
        foot.draw_text(
            note,
            &("sans-serif", 14).into_text_style(&foot),
            (MARGIN as i32 + 6, 4 + k as i32 * NOTE_LINE as i32),
        )?;
    }
    let rows = body.split_evenly((fig.rows.len().max(1), 1));
    for (row, area) in fig.rows.iter().zip(rows) {
        let cells = area.split_evenly((1, row.len().max(1)));
        for (panel, cell) in row.iter().zip(cells) {
            draw_panel(&cell, panel)?;
        }
    }
    root.present()?;
    Ok(())
}

/// Writes `<dir>/<name>.png` and `<dir>/<name>.svg`; returns both paths.
pub fn render(fig: &Figure, dir: &Path) -> anyhow::Result<[std::path::PathBuf; 2]> {
    ensure_fonts()?;
    if fig.rows.iter().all(Vec::is_empty) {
        bail!("figure `{}` has no panel", fig.name);
    }
    let png = dir.join(format!("{}.png", fig.name));
    let svg = dir.join(format!("{}.svg", fig.name));
    draw_figure(BitMapBackend::new(&png, fig.size).into_drawing_area(), fig)
        .map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
    draw_figure(SVGBackend::new(&svg, fig.size).into_drawing_area(), fig)
        .map_err(|e| anyhow!("drawing {}: {e}", svg.display()))?;
    Ok([png, svg])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_the_ends_and_the_extremes() {
        let mut pts: Vec<(f64, f64)> = (0..100_000).map(|i| (i as f64, 0.0)).collect();
        pts[54_321].1 = 7.0;
        pts[70_000].1 = -3.0;
        let t = thin(&pts, 1000);
        assert!(t.len() <= 1002, "{}", t.len());
        assert_eq!(t.first(), pts.first());
        assert_eq!(t.last(), pts.last());
        assert!(t.contains(&(54_321.0, 7.0)) && t.contains(&(70_000.0, -3.0)));
        assert!(t.windows(2).all(|w| w[0].0 < w[1].0), "x order kept");
    }

    #[test]
    fn lines_are_cut_at_the_frame() {
        let pieces = clip_polyline(
            &[(-1.0, 0.5), (2.0, 0.5), (2.0, 2.0), (0.5, 0.8)],
            (0.0, 1.0),
            (0.0, 1.0),
        );
        assert_eq!(pieces.len(), 2, "{pieces:?}");
        assert_eq!(pieces[0], vec![(0.0, 0.5), (1.0, 0.5)]);
        let last = pieces[1].last().unwrap();
        assert_eq!(*last, (0.5, 0.8));
        assert!(
            pieces
                .iter()
                .flatten()
                .all(|p| (0.0..=1.0).contains(&p.0) && (0.0..=1.0).contains(&p.1))
        );
    }

    #[test]
    fn polygons_are_cut_at_the_frame() {
        let c = circle((1.0, 0.0), 0.5, 64);
        let clipped = clip_polygon(&c, (0.0, 1.0), (-1.0, 1.0));
        assert!(clipped.iter().all(|p| p.0 <= 1.0 + 1e-12));
        assert!(
            clipped.iter().any(|p| (p.0 - 0.5).abs() < 1e-9),
            "the left half stays"
        );
        assert!(clip_polygon(&c, (5.0, 6.0), (5.0, 6.0)).is_empty());
    }

    #[test]
    fn ticks_read_well() {
        assert_eq!(format_tick(0.30000000000000004), "0.3");
        assert_eq!(format_tick(-2.0), "-2");
        assert_eq!(format_tick(2.5e-5), "2.5e-5");
        assert_eq!(format_tick(-0.0000001), "-1.0e-7");
    }

    #[test]
    fn equal_aspect_widens_the_short_axis() {
        let mut p = Panel::new("", "", "");
        p.x_range = (0.0, 1.0);
        p.y_range = (0.0, 1.0);
        p.equal_aspect = true;
        let (x, y) = equalize(
            &p,
            (
                1000 + p.y_label_area + 2 * MARGIN,
                500 + X_LABEL_AREA + CAPTION_AREA + 2 * MARGIN,
            ),
        );
        assert_eq!(y, (0.0, 1.0));
        assert!((x.1 - x.0 - 2.0).abs() < 1e-9, "{x:?}");
    }
}
