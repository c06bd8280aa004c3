//! A sweep's figures, SVG, PNG and PDF: over one varied field the bounds with
//! their spread over seeds; over two, a heat map of each layer's bound with
//! the boundary where that layer's theorem condition stops holding drawn on
//! it and the claimed bound marked; over seeds, box plots per point.

use std::collections::HashMap;
use std::path::PathBuf;

use plotters::coord::Shift;
use plotters::prelude::*;
use twinlayer_core::sweep::Axis;

use crate::ReportError;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::chart::{self, Frame, Side};
use crate::figures::{COLORS, Chart2d, FORMATS, FRAME};
use crate::folder::Folder;
use crate::legend::{self, Entry, Swatch};
use crate::page::{LegendAt, Map, Obstacles, Page, Rect, Style};
use crate::render::{DrawError, Paint, save_all};
use crate::sweep::{Done, PointStats, per_point};
use crate::symbols::symbol;
use twinlayer_core::breakdown::Layer as CoreLayer;

/// One layer's numbers: its name, which layer its conditions are of, its
/// colour, and the claimed bound.
#[derive(Clone, Copy)]
struct Layer {
    name: &'static str,
    layer: twinlayer_core::breakdown::Layer,
    color: RGBColor,
    claimed: Option<f64>,
}

impl Layer {
    fn stats(self, p: &PointStats) -> Option<twinlayer_core::sweep::Stats> {
        if self.name == "TL" { p.tl } else { p.cpl }
    }

    fn values(self, p: &PointStats) -> &[f64] {
        if self.name == "TL" { &p.tl_values } else { &p.cpl_values }
    }
}

/// The sweep's points by grid index, worked out once (a figure looks them
/// up per cell and per format).
struct Index<'a> {
    stats: HashMap<usize, &'a PointStats>,
    /// Per point and layer: whether its conditions (but those failing at
    /// every point) hold at every seed.
    holds: HashMap<(usize, CoreLayer), bool>,
    /// Per layer, the short names of its conditions that hold at some
    /// points and fail at others (they make the heat maps' lines).
    varying: HashMap<CoreLayer, Vec<&'static str>>,
    /// Per layer, its conditions that fail at every point, as `check` names them.
    everywhere: HashMap<CoreLayer, Vec<String>>,
}

impl<'a> Index<'a> {
    fn new(points: &'a [PointStats], done: &[Done]) -> Self {
        let failing = crate::sweep::failing_everywhere(done);
        let mut holds: HashMap<(usize, CoreLayer), bool> = HashMap::new();
        let mut seen: HashMap<(&'static str, CoreLayer), (bool, bool)> = HashMap::new();
        for d in done {
            for layer in [CoreLayer::Tl, CoreLayer::Cpl] {
                *holds.entry((d.point, layer)).or_insert(true) &= crate::sweep::holds_except(d, Some(layer), &failing);
            }
            for c in &d.outcome.conditions {
                let e = seen.entry((c.id, c.layer)).or_insert((false, false));
                e.0 |= c.holds == Some(true);
                e.1 |= c.holds == Some(false);
            }
        }
        let mut ids: Vec<_> = seen.into_iter().collect();
        ids.sort_by_key(|(k, _)| k.0);
        let mut varying: HashMap<CoreLayer, Vec<&'static str>> = HashMap::new();
        for ((id, layer), (held, failed)) in ids {
            if held && failed {
                varying.entry(layer).or_default().push(id);
            }
        }
        let mut everywhere: HashMap<CoreLayer, Vec<String>> = HashMap::new();
        for (source, condition) in &failing {
            let layer = done
                .iter()
                .flat_map(|d| d.outcome.conditions.iter())
                .find(|c| c.source == *source)
                .map_or(CoreLayer::Cpl, |c| c.layer);
            everywhere.entry(layer).or_default().push(format!("{source} ({condition})"));
        }
        Self { stats: points.iter().map(|p| (p.point, p)).collect(), holds, varying, everywhere }
    }

    /// Whether `layer`'s conditions (but those failing everywhere) hold at
    /// every seed of `point` (None: not run).
    fn holds(&self, point: usize, layer: Layer) -> Option<bool> {
        self.holds.get(&(point, layer.layer)).copied()
    }

    /// Why a cell of `layer` has no bound.
    fn missing(&self, point: usize) -> &'static str {
        match self.stats.get(&point) {
            None => "not run",
            Some(p) if p.breakdowns > 0 => "broke down",
            Some(_) => "no bound",
        }
    }
}

/// The figures' sizes in inches: the line over one field, a heat map, a
/// box-plot panel (one per layer).
const SIZE_IN: (f64, f64) = (7.0, 3.8);
const HEAT_IN: (f64, f64) = (7.0, 5.0);
const BOX_PANEL_IN: f64 = 2.6;

/// What draws one figure on a canvas.
type Painter<'a> = Box<dyn Fn(&mut dyn Canvas, &Page) -> Result<(), DrawError> + 'a>;

/// Draws what suits the sweep's shape into `dir`; returns the files.
pub fn draw(
    dir: &Folder,
    axes: &[Axis],
    done: &[Done],
    claimed: (Option<f64>, Option<f64>),
    style: &Style,
) -> Result<Vec<PathBuf>, ReportError> {
    let points = per_point(done);
    if points.is_empty() {
        return Ok(Vec::new());
    }
    let ix = &Index::new(&points, done);
    let layers: Vec<Layer> = [
        Layer { name: "TL", layer: twinlayer_core::breakdown::Layer::Tl, color: COLORS[0], claimed: claimed.0 },
        Layer { name: "CPL", layer: twinlayer_core::breakdown::Layer::Cpl, color: COLORS[1], claimed: claimed.1 },
    ]
    .into_iter()
    .filter(|l| points.iter().any(|p| l.stats(p).is_some()))
    .collect();
    let seeds = points.iter().map(|p| p.runs).max().unwrap_or(1);
    let mut figures: Vec<(String, (f64, f64), Painter<'_>)> = Vec::new();
    match axes {
        [axis] => figures.push((
            "sweep-bounds".into(),
            SIZE_IN,
            Box::new(|c: &mut dyn Canvas, page: &Page| c.line(page, axis, &points, &layers, ix)),
        )),
        [ax, ay] => {
            for &layer in &layers {
                figures.push((
                    format!("sweep-heat-{}", layer.name.to_lowercase()),
                    HEAT_IN,
                    Box::new(move |c: &mut dyn Canvas, page: &Page| c.heat(page, ax, ay, layer, ix)),
                ));
            }
        }
        _ => {}
    }
    if seeds > 1 && !layers.is_empty() {
        figures.push((
            "sweep-box".into(),
            (SIZE_IN.0, BOX_PANEL_IN * layers.len() as f64),
            Box::new(|c: &mut dyn Canvas, page: &Page| c.boxes(page, axes, &points, &layers)),
        ));
    }
    let mut written = Vec::new();
    for (stem, size, draw) in &figures {
        written.extend(save_all(dir, stem, style.inches(*size), &FORMATS, style, &Painted(draw))?);
    }
    Ok(written)
}

/// A painter, as a figure of any backend.
struct Painted<'p, 'a>(&'p Painter<'a>);

impl Paint for Painted<'_, '_> {
    fn paint<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>, page: &Page) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static,
    {
        (self.0)(&mut On(root), page)
    }
}

/// A drawing area of either backend, as the figures need it.
trait Canvas {
    fn line(
        &mut self,
        page: &Page,
        axis: &Axis,
        points: &[PointStats],
        layers: &[Layer],
        ix: &Index<'_>,
    ) -> Result<(), DrawError>;
    fn heat(&mut self, page: &Page, ax: &Axis, ay: &Axis, layer: Layer, ix: &Index<'_>) -> Result<(), DrawError>;
    fn boxes(&mut self, page: &Page, axes: &[Axis], points: &[PointStats], layers: &[Layer]) -> Result<(), DrawError>;
}

struct On<DB: DrawingBackend>(DrawingArea<DB, Shift>);

/// The axis's values as numbers, if they all are.
fn numeric(axis: &Axis) -> Option<Vec<f64>> {
    axis.values.iter().map(|v| v.parse::<f64>().ok().filter(|x| x.is_finite())).collect()
}

/// A colour from a perceptual ramp (dark blue → green → yellow), t in [0, 1].
fn ramp(t: f64) -> RGBColor {
    const STOPS: [(f64, (f64, f64, f64)); 5] = [
        (0.0, (68.0, 1.0, 84.0)),
        (0.25, (59.0, 82.0, 139.0)),
        (0.5, (33.0, 145.0, 140.0)),
        (0.75, (94.0, 201.0, 98.0)),
        (1.0, (253.0, 231.0, 37.0)),
    ];
    let t = t.clamp(0.0, 1.0);
    let i = STOPS.iter().position(|s| s.0 >= t).unwrap_or(4).max(1);
    let ((t0, a), (t1, b)) = (STOPS[i - 1], STOPS[i]);
    let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

impl<DB: DrawingBackend> Canvas for On<DB>
where
    DB::ErrorType: 'static,
{
    fn line(
        &mut self,
        page: &Page,
        axis: &Axis,
        points: &[PointStats],
        layers: &[Layer],
        ix: &Index<'_>,
    ) -> Result<(), DrawError> {
        let root = &self.0;
        root.fill(&WHITE)?;
        let xs: Vec<f64> = numeric(axis).unwrap_or_else(|| (0..axis.values.len()).map(|i| i as f64).collect());
        let (x0, x1) =
            (xs.iter().copied().fold(f64::INFINITY, f64::min), xs.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        let pad = ((x1 - x0) * 0.05).max(0.5 * f64::from(u8::from(x1 == x0)));
        let top = axis_top(
            points.iter().flat_map(|p| layers.iter().filter_map(|l| l.stats(p).map(|s| s.max))),
            layers.iter().filter_map(|l| l.claimed),
        );
        let title = format!("Bounds after the transient over {}", symbol(&axis.path));
        let entries = line_entries(layers, points, ix);
        // Each point at its own value (a sweep cut short has points missing).
        let series: Vec<(f64, &PointStats)> = points.iter().filter_map(|p| Some((*xs.get(p.point)?, p))).collect();
        let whole = Rect::at(0, 0, page.size.0 as i32, page.size.1 as i32);
        let mut frame =
            Frame { title: Some(&title), y_labels: crate::figures::y_tick_labels((0.0, top)), ..Frame::default() };
        let x_range = (x0 - pad, x1 + pad);
        let mut laid = chart::lay(page, whole, &frame)?;
        let mut inside = None;
        if matches!(page.style.legend, LegendAt::Auto | LegendAt::Inside) && !entries.is_empty() {
            let map = Map { plot: laid.plot, x: x_range, y: (0.0, top) };
            let o = line_obstacles(page, &map, layers, &series);
            let shape = legend::column(page, &entries);
            inside = legend::inside(page, &shape, &laid.plot, &o, page.style.legend == LegendAt::Inside)
                .map(|at| (shape, at));
        }
        let below = if inside.is_none() { legend::below(page, &entries, whole.w() - 2 * page.pt(4.0)) } else { None };
        if let Some(shape) = &below {
            frame.below = shape.h + page.pt(4.0);
            laid = chart::lay(page, whole, &frame)?;
        }
        laid.title(root, page, &title)?;
        let area = laid.area(root);
        let mut chart = ChartBuilder::on(&area)
            .x_label_area_size(laid.x_axis_h)
            .y_label_area_size(laid.y_axis_w)
            .build_cartesian_2d(x_range.0..x_range.1, 0.0..top)?;
        let map = Map { plot: laid.plot, x: x_range, y: (0.0, top) };
        mesh(&mut chart, root, page, &map)?;
        laid.descriptions(root, page, &symbol(&axis.path), "max |error|")?;
        let at: Vec<(f64, String)> =
            xs.iter().zip(&axis.values).map(|(x, v)| (map.at((*x, 0.0)).0, v.clone())).collect();
        chart::ticks(root, page, &laid.plot, Side::Bottom, &at)?;
        for &l in layers {
            layer_line(&mut chart, page, l, &series, ix, x_range)?;
        }
        frame_plot(root, page, &laid.plot)?;
        if let Some((shape, at)) = inside {
            legend::draw(root, page, &entries, &shape, &at)?;
        } else if let Some(shape) = below {
            let at = Rect::at(page.pt(4.0), laid.plot.y1 + laid.x_axis_h + page.pt(4.0), shape.w, shape.h);
            legend::draw(root, page, &entries, &shape, &at)?;
        }
        Ok(root.present()?)
    }

    fn heat(&mut self, page: &Page, ax: &Axis, ay: &Axis, layer: Layer, ix: &Index<'_>) -> Result<(), DrawError> {
        let root = &self.0;
        root.fill(&WHITE)?;
        let (nx, ny) = (ax.values.len(), ay.values.len());
        let all: Vec<f64> = ix.stats.values().filter_map(|p| layer.stats(p).map(|s| s.mean)).collect();
        let scale = Scale::robust(&all, layer.claimed);
        let fails = (0..nx)
            .flat_map(|i| (0..ny).map(move |j| (i, j)))
            .filter(|&(i, j)| ix.holds(i * ny + j, layer) == Some(false))
            .count();
        let note = heat_note(layer, ix, fails, nx * ny, &all, scale);
        let whole = Rect::at(0, 0, page.size.0 as i32, page.size.1 as i32);
        let note_lines = wrap(page, &note, SMALL, whole.w() - 2 * page.pt(4.0));
        let bar_w = page.pt(8.0) + page.pt(4.0) + colour_bar_labels_w(page, scale, layer);
        let title = format!("{} bound after the transient (mean over seeds)", layer.name);
        let frame = Frame {
            title: Some(&title),
            y_labels: ay.values.clone(),
            below: note_lines.len() as i32 * page.line_height(SMALL) + page.pt(2.0),
            right: bar_w,
            ..Frame::default()
        };
        let laid = chart::lay(page, whole, &frame)?;
        laid.title(root, page, &title)?;
        let area = laid.area(root);
        let mut chart = ChartBuilder::on(&area)
            .x_label_area_size(laid.x_axis_h)
            .y_label_area_size(laid.y_axis_w)
            .build_cartesian_2d(0.0..nx as f64, 0.0..ny as f64)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(0)
            .y_labels(0)
            .axis_style(FRAME.stroke_width(page.stroke(0.8)))
            .draw()?;
        laid.descriptions(root, page, &symbol(&ax.path), &symbol(&ay.path))?;
        let map = Map { plot: laid.plot, x: (0.0, nx as f64), y: (0.0, ny as f64) };
        let xt: Vec<(f64, String)> =
            ax.values.iter().enumerate().map(|(i, v)| (map.at((i as f64 + 0.5, 0.0)).0, v.clone())).collect();
        let yt: Vec<(f64, String)> =
            ay.values.iter().enumerate().map(|(j, v)| (map.at((0.0, j as f64 + 0.5)).1, v.clone())).collect();
        chart::ticks(root, page, &laid.plot, Side::Bottom, &xt)?;
        chart::ticks(root, page, &laid.plot, Side::Left, &yt)?;
        let cell = (laid.plot.w() / nx.max(1) as i32, laid.plot.h() / ny.max(1) as i32);
        heat_cells(&mut chart, page, cell, (nx, ny), layer, ix, scale)?;
        heat_boundary(&mut chart, page, (nx, ny), layer, ix)?;
        frame_plot(root, page, &laid.plot)?;
        let font = page.font(SMALL).color(&RGBColor(60, 60, 60)).pos(Pos::new(HPos::Left, VPos::Top));
        let note_y = laid.plot.y1 + laid.x_axis_h + page.pt(2.0);
        for (i, line) in note_lines.into_iter().enumerate() {
            root.draw(&Text::new(line, (page.pt(4.0), note_y + i as i32 * page.line_height(SMALL)), font.clone()))?;
        }
        // Half a line inside the plot's height: the end labels stay beside it.
        let half = page.line_height(SMALL) / 2;
        let bar = Rect {
            x0: laid.plot.x1 + page.pt(8.0),
            y0: laid.plot.y0 + half,
            x1: laid.plot.x1 + page.pt(16.0),
            y1: laid.plot.y1 - half,
        };
        colour_bar(root, page, &bar, layer, scale)?;
        Ok(root.present()?)
    }

    fn boxes(&mut self, page: &Page, axes: &[Axis], points: &[PointStats], layers: &[Layer]) -> Result<(), DrawError> {
        let root = &self.0;
        root.fill(&WHITE)?;
        let (w, h) = (page.size.0 as i32, page.size.1 as i32);
        let n = layers.len().max(1) as i32;
        for (i, &l) in layers.iter().enumerate() {
            let area = Rect { x0: 0, y0: h * i as i32 / n, x1: w, y1: h * (i as i32 + 1) / n };
            box_panel(root, page, area, axes, points, l, i + 1 == layers.len())?;
        }
        Ok(root.present()?)
    }
}

/// The top of a bounds axis: 10 % above the greatest of `bounds` and
/// `claimed`, each taken up to 1e300 (a claimed bound of 1.7e308 once made
/// it infinite, and plotters' ticks never ended); 1 when there is none.
fn axis_top(bounds: impl Iterator<Item = f64>, claimed: impl IntoIterator<Item = f64>) -> f64 {
    let top = bounds.chain(claimed).filter(|v| v.is_finite()).map(|v| v.min(1e300)).fold(0.0, f64::max) * 1.1;
    if top > 0.0 { top } else { 1.0 }
}

/// Text at `SMALL` times the font size: notes, cell values.
const SMALL: f64 = 0.85;

/// The mesh of a chart: a light grid, y ticks by plotters, no x labels (the
/// caller places its own at every value), the axes described.
fn mesh<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    map: &Map,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let grid = page.stroke(0.5);
    let y_ticks = crate::figures::y_tick_count(page, map.plot.h(), map.y);
    let y_fmt = |_: &f64| String::new();
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(0)
        .disable_x_mesh()
        .y_labels(y_ticks)
        .y_label_formatter(&y_fmt)
        .label_style(page.font(1.0))
        .set_all_tick_mark_size(page.pt(chart::TICK_PT))
        .max_light_lines(0)
        .bold_line_style(RGBColor(228, 228, 228).stroke_width(grid))
        .axis_style(FRAME.stroke_width(page.stroke(0.8)));
    mesh.draw()?;
    crate::figures::y_ticks(root, page, map, y_ticks)?;
    Ok(())
}

/// The frame around a plot.
fn frame_plot<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, page: &Page, plot: &Rect) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    Ok(crate::figures::frame(root, page, plot)?)
}

/// `text` in lines no wider than `width` units at `rel` times the font size,
/// broken between words.
fn wrap(page: &Page, text: &str, rel: f64, width: i32) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split(' ') {
        match lines.last_mut() {
            Some(line) if page.text_size(&format!("{line} {word}"), rel).0 <= width => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_owned()),
        }
    }
    lines
}

/// The legend of the line over one field: per layer its spread (where it
/// has one), its mean, its claimed bound; and what a hollow dot means
/// (where one is).
fn line_entries(layers: &[Layer], points: &[PointStats], ix: &Index<'_>) -> Vec<Entry> {
    let mut out = Vec::new();
    for l in layers {
        if points.iter().filter_map(|p| l.stats(p)).any(|s| s.max > s.min) {
            out.push(Entry {
                label: format!("{} min–max over seeds", l.name), swatch: Swatch::Fill(l.color.mix(0.2))
            });
        }
        out.push(Entry {
            label: format!("{} bound (mean over seeds)", l.name),
            swatch: Swatch::Line { color: l.color, width: 1.0, dashed: false },
        });
        if let Some(b) = l.claimed {
            out.push(Entry {
                label: format!("{} bound claimed: {b}", l.name),
                swatch: Swatch::Line { color: l.color, width: 0.7, dashed: true },
            });
        }
    }
    let fails = |l: &Layer| points.iter().any(|p| l.stats(p).is_some() && ix.holds(p.point, *l) == Some(false));
    let failing: Vec<&str> = layers.iter().filter(|l| fails(l)).map(|l| l.name).collect();
    if !failing.is_empty() {
        let label = format!("hollow: a {} condition fails", failing.join(" / "));
        out.push(Entry { label, swatch: Swatch::Ring(RGBColor(90, 90, 90)) });
    }
    out
}

/// What the line's legend must not cover: the means, the spreads' edges,
/// the claimed bounds, the dots.
fn line_obstacles(page: &Page, map: &Map, layers: &[Layer], series: &[(f64, &PointStats)]) -> Obstacles {
    let mut o = Obstacles::default();
    for &l in layers {
        let stats: Vec<(f64, twinlayer_core::sweep::Stats)> =
            series.iter().filter_map(|(x, p)| l.stats(p).map(|s| (*x, s))).collect();
        o.line(map, stats.iter().map(|(x, s)| (*x, s.mean)));
        o.line(map, stats.iter().map(|(x, s)| (*x, s.min)));
        o.line(map, stats.iter().map(|(x, s)| (*x, s.max)));
        // The spread's inside too.
        for (x, s) in &stats {
            o.line(map, [(*x, s.min), (*x, s.max)]);
        }
        let r = page.pt(2.5);
        for (x, s) in &stats {
            let (px, py) = map.at((*x, s.mean));
            o.rects.push(Rect::at(px as i32 - r, py as i32 - r, 2 * r, 2 * r));
        }
        if let Some(b) = l.claimed {
            o.line(map, [(map.x.0, b), (map.x.1, b)]);
        }
    }
    o
}

/// One layer's line over the axis: its spread over seeds (shaded), its mean
/// (dots filled where its theorem's conditions hold, hollow where not), and
/// its claimed bound (dashed, across `x_range`).
fn layer_line<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    page: &Page,
    l: Layer,
    series: &[(f64, &PointStats)],
    ix: &Index<'_>,
    x_range: (f64, f64),
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let spread: Vec<(f64, f64, f64)> =
        series.iter().filter_map(|(x, p)| l.stats(p).map(|s| (*x, s.min, s.max))).collect();
    if spread.iter().any(|s| s.2 > s.1) {
        let mut outline: Vec<(f64, f64)> = spread.iter().map(|s| (s.0, s.1)).collect();
        outline.extend(spread.iter().rev().map(|s| (s.0, s.2)));
        chart.draw_series(std::iter::once(Polygon::new(outline, l.color.mix(0.2).filled())))?;
    }
    let means: Vec<(f64, f64)> = series.iter().filter_map(|(x, p)| l.stats(p).map(|s| (*x, s.mean))).collect();
    chart.draw_series(LineSeries::new(means, l.color.stroke_width(page.stroke(1.0))))?;
    // Filled where the layer's theorem conditions hold, hollow where not.
    for (x, p) in series {
        if let Some(s) = l.stats(p) {
            let ok = ix.holds(p.point, l) != Some(false);
            let style = if ok { l.color.filled() } else { l.color.stroke_width(page.stroke(1.0)) };
            chart.draw_series(std::iter::once(Circle::new((*x, s.mean), page.len(2.5), style)))?;
        }
    }
    if let Some(b) = l.claimed {
        let style = l.color.stroke_width(page.stroke(0.7));
        chart.draw_series(DashedLineSeries::new(
            vec![(x_range.0, b), (x_range.1, b)],
            page.len(4.0),
            page.len(2.5),
            style,
        ))?;
    }
    Ok(())
}

/// How a heat map colours a bound: from `lo` to `hi` (bounds beyond are
/// the ends' colours, and marked), by its logarithm when `log`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Scale {
    lo: f64,
    hi: f64,
    log: bool,
}

impl Scale {
    /// A scale over `values` that one near-divergent cell does not flatten
    /// (finding: a cell at 22 808 gave every cell in 0.46–1.5 one colour):
    /// from the least to the greatest value within three interquartile
    /// ranges of the quartiles, the claimed bound included; by the
    /// logarithm only if that still spans more than a decade.
    fn robust(values: &[f64], claimed: Option<f64>) -> Self {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            let c = claimed.unwrap_or(0.5);
            return Self { lo: c - 0.5, hi: c + 0.5, log: false };
        }
        let q = |f: f64| {
            let pos = f * (v.len() - 1) as f64;
            let (a, b) = (pos.floor() as usize, pos.ceil() as usize);
            v[a] + (v[b] - v[a]) * (pos - a as f64)
        };
        let (q1, q3) = (q(0.25), q(0.75));
        let reach = 3.0 * (q3 - q1);
        let inside = v.iter().copied().filter(|x| *x >= q1 - reach && *x <= q3 + reach);
        let lo = inside.clone().chain(claimed).fold(f64::INFINITY, f64::min);
        let hi = inside.chain(claimed).fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if hi > lo { (lo, hi) } else { (lo - 0.5, lo + 0.5) };
        Self { lo, hi, log: lo > 0.0 && hi / lo > 10.0 }
    }

    /// Where `v` is on the colour ramp, 0 to 1 (beyond it: outside the scale).
    fn t(self, v: f64) -> f64 {
        let Self { lo, hi, log } = self;
        if log { (v / lo).ln() / (hi / lo).ln() } else { (v - lo) / (hi - lo) }
    }

    /// The bound at `t` on the ramp.
    fn value_at(self, t: f64) -> f64 {
        let Self { lo, hi, log } = self;
        if log { lo * (hi / lo).powf(t) } else { lo + (hi - lo) * t }
    }
}

/// What a heat map's note says: which conditions make the line and which
/// side fails, which fail everywhere, how many cells are beyond the colour
/// scale, what the red outline means.
fn heat_note(layer: Layer, ix: &Index<'_>, fails: usize, cells: usize, all: &[f64], scale: Scale) -> String {
    let varying = ix.varying.get(&layer.layer).cloned().unwrap_or_default();
    let mut parts = Vec::new();
    if varying.is_empty() {
        parts.push(format!("{} conditions the same in every cell ({fails} of {cells} fail)", layer.name));
    } else {
        let names: Vec<&str> = varying.iter().map(|id| condition_name(id)).collect();
        parts.push(format!(
            "black line: where {} stops holding, the side that fails hatched ({fails} of {cells} cells)",
            names.join(", ")
        ));
    }
    if let Some(e) = ix.everywhere.get(&layer.layer) {
        parts.push(format!("failing everywhere, left out: {}", e.join("; ")));
    }
    let above = all.iter().filter(|v| scale.t(**v) > 1.0 + 1e-9).count();
    let below = all.iter().filter(|v| scale.t(**v) < -1e-9).count();
    if above + below > 0 {
        parts.push(format!("beyond the colour scale (▲ above, ▼ below): {}", above + below));
    }
    if ix.stats.values().any(|p| p.breakdowns > 0 && layer.stats(p).is_some()) {
        parts.push("*: some seeds broke down, the mean is of the others".into());
    }
    if let Some(c) = layer.claimed {
        parts.push(format!("red outline: at or below the claimed {c}"));
    }
    parts.join("; ")
}

/// A condition's name as `check` prints it, from its short name.
fn condition_name(id: &str) -> &'static str {
    match id {
        "t1a" => "Theorem 1 (a)",
        "t1b" => "Theorem 1 (b)",
        "eq16" => "eq. (16)",
        "t2c" => "Theorem 2 (c)",
        "r6" => "R6 (η_c < 1)",
        "compensator" => "the compensator's gain bound",
        _ => "a condition",
    }
}

/// What a cell without a bound says when its reason does not fit it.
const MISSING_MARK: &str = "×";

/// A bound as a cell says it: three decimals, or in powers of ten when large.
fn cell_number(v: f64) -> String {
    if v.abs() >= 1000.0 { format!("{v:.1e}") } else { format!("{v:.3}") }
}

/// The heat map's cells: each point's bound as a colour and a number
/// (outlined red at or below the claimed bound), or why it has none; a
/// number only where it fits its cell of `cell` units.
fn heat_cells<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    page: &Page,
    cell: (i32, i32),
    (nx, ny): (usize, usize),
    layer: Layer,
    ix: &Index<'_>,
    scale: Scale,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let bound = |i: usize, j: usize| ix.stats.get(&(i * ny + j)).and_then(|p| layer.stats(p));
    let centred = Pos::new(HPos::Center, VPos::Center);
    let fits = |t: &str| {
        let (w, h) = page.text_size(t, SMALL);
        w + page.pt(2.0) <= cell.0 && h <= cell.1
    };
    let hatch = BLACK.mix(0.4).stroke_width(page.stroke(0.6));
    for i in 0..nx {
        for j in 0..ny {
            let (x, y) = (i as f64, j as f64);
            let rect = [(x, y), (x + 1.0, y + 1.0)];
            let (fill, text, ink) = match bound(i, j) {
                Some(s) => {
                    let t = scale.t(s.mean);
                    // Beyond the scale: the end's colour, marked which way.
                    let mark = if t > 1.0 + 1e-9 {
                        "▲"
                    } else if t < -1e-9 {
                        "▼"
                    } else {
                        ""
                    };
                    // "*": the mean of the seeds that did not break down.
                    let some_broke = ix.stats.get(&(i * ny + j)).is_some_and(|p| p.breakdowns > 0);
                    let star = if some_broke { "*" } else { "" };
                    (ramp(t), format!("{mark}{}{star}", cell_number(s.mean)), if t > 0.6 { BLACK } else { WHITE })
                }
                None => {
                    let why = ix.missing(i * ny + j);
                    let text = if fits(why) { why.to_owned() } else { MISSING_MARK.to_owned() };
                    (RGBColor(200, 200, 200), text, BLACK)
                }
            };
            chart.draw_series(std::iter::once(Rectangle::new(rect, fill.filled())))?;
            // The side where the layer's conditions fail, hatched.
            if ix.holds(i * ny + j, layer) == Some(false) {
                let lines = (1..8).map(|k| {
                    let s = f64::from(k) / 4.0;
                    let (a, b) = ((s - 1.0).max(0.0), s.min(1.0));
                    PathElement::new(vec![(x + a, y + b), (x + b, y + a)], hatch)
                });
                chart.draw_series(lines)?;
            }
            if fits(&text) {
                let label = Text::new(text, (x + 0.5, y + 0.5), page.font(SMALL).color(&ink).pos(centred));
                chart.draw_series(std::iter::once(label))?;
            }
            let whole = ix.stats.get(&(i * ny + j)).is_some_and(|p| p.breakdowns == 0);
            if whole && bound(i, j).is_some_and(|s| layer.claimed.is_some_and(|c| s.mean <= c)) {
                let outline =
                    Rectangle::new([(x + 0.04, y + 0.04), (x + 0.96, y + 0.96)], RED.stroke_width(page.stroke(1.5)));
                chart.draw_series(std::iter::once(outline))?;
            }
        }
    }
    Ok(())
}

/// The boundary: edges between cells where the layer's conditions hold on
/// one side and not on the other.
fn heat_boundary<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    page: &Page,
    (nx, ny): (usize, usize),
    layer: Layer,
    ix: &Index<'_>,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let ok = |i: usize, j: usize| ix.holds(i * ny + j, layer);
    // Only between cells that both ran.
    let differ = |a: Option<bool>, b: Option<bool>| matches!((a, b), (Some(a), Some(b)) if a != b);
    let edge = BLACK.stroke_width(page.stroke(2.0));
    for i in 0..nx {
        for j in 0..ny {
            if i + 1 < nx && differ(ok(i, j), ok(i + 1, j)) {
                let x = (i + 1) as f64;
                chart.draw_series(std::iter::once(PathElement::new(vec![(x, j as f64), (x, (j + 1) as f64)], edge)))?;
            }
            if j + 1 < ny && differ(ok(i, j), ok(i, j + 1)) {
                let y = (j + 1) as f64;
                chart.draw_series(std::iter::once(PathElement::new(vec![(i as f64, y), ((i + 1) as f64, y)], edge)))?;
            }
        }
    }
    Ok(())
}

/// The colour bar's tick values, and the claimed bound's label.
fn colour_bar_ticks(scale: Scale, layer: Layer) -> Vec<(f64, String)> {
    let Scale { lo, hi, log } = scale;
    let mut out: Vec<(f64, String)> = (0..=5)
        .map(|i| {
            let t = f64::from(i) / 5.0;
            let v = scale.value_at(t);
            // A digit finer than the ticks' distance: the scale tells cells apart.
            let step = if log { v / 10.0 } else { (hi - lo) / 50.0 };
            (t, crate::figures::tick(v, step.max(v.abs() * 1e-3)))
        })
        .collect();
    if let Some(c) = layer.claimed {
        out.push((scale.t(c), format!("claimed {c}")));
    }
    out
}

/// The colour bar's labels' width in units.
fn colour_bar_labels_w(page: &Page, scale: Scale, layer: Layer) -> i32 {
    let widest = colour_bar_ticks(scale, layer).iter().map(|(_, t)| page.text_size(t, SMALL).0).max().unwrap_or(0);
    widest + page.pt(2.0 * chart::TICK_PT + 2.0)
}

/// The colour bar in `bar`: the ramp bottom (least) to top, labelled with
/// the bound at each tick on its right, the claimed bound marked across it.
fn colour_bar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    bar: &Rect,
    layer: Layer,
    scale: Scale,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let steps = 60;
    let at = |t: f64| bar.y1 - (t * f64::from(bar.h())).round() as i32;
    for k in 0..steps {
        let (a, b) = (k as f64 / steps as f64, (k + 1) as f64 / steps as f64);
        root.draw(&Rectangle::new([(bar.x0, at(b)), (bar.x1, at(a))], ramp(a).filled()))?;
    }
    root.draw(&Rectangle::new(bar.corners(), FRAME.stroke_width(page.stroke(0.5))))?;
    let font = page.font(SMALL).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center));
    let tick = page.pt(chart::TICK_PT);
    let mut taken: Vec<Rect> = Vec::new();
    // The claimed bound first: its label wins a place over a tick's.
    let mut ticks = colour_bar_ticks(scale, layer);
    ticks.rotate_right(usize::from(layer.claimed.is_some()));
    for (i, (t, label)) in ticks.iter().enumerate() {
        let y = at(t.clamp(0.0, 1.0));
        let claimed = layer.claimed.is_some() && i == 0;
        let ink = if claimed { RED.stroke_width(page.stroke(1.5)) } else { FRAME.stroke_width(page.stroke(0.8)) };
        let (x0, x1) = if claimed { (bar.x0, bar.x1 + tick) } else { (bar.x1, bar.x1 + tick) };
        root.draw(&PathElement::new(vec![(x0, y), (x1, y)], ink))?;
        let (w, h) = page.text_size(label, SMALL);
        let r = Rect::at(bar.x1 + 2 * tick, y - h / 2, w, h);
        if taken.iter().any(|o| o.overlaps(&r)) {
            continue;
        }
        taken.push(r);
        root.draw(&Text::new(label.clone(), (r.x0, y), font.clone()))?;
    }
    if scale.log {
        let font = page.font(SMALL).color(&BLACK).pos(Pos::new(HPos::Left, VPos::Bottom));
        root.draw(&Text::new("log scale", (bar.x0, bar.y0 - page.pt(2.0)), font))?;
    }
    Ok(())
}

/// One layer's box plots in `area`: per point, the quartiles of its bound
/// over seeds and the whiskers to their least and greatest, the claimed
/// bound dashed across.
fn box_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    area: Rect,
    axes: &[Axis],
    points: &[PointStats],
    l: Layer,
    last: bool,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let n = points.len();
    let top = axis_top(points.iter().filter_map(|p| l.stats(p).map(|s| s.max)), l.claimed);
    let title = format!("{} bound over seeds, per point", l.name);
    let y_labels = crate::figures::y_tick_labels((0.0, top));
    let frame = Frame { title: Some(&title), y_labels, no_x_desc: !last, ..Frame::default() };
    let laid = chart::lay(page, area, &frame)?;
    laid.title(root, page, &title)?;
    let drawn = laid.area(root);
    let x_range = (-0.5, n as f64 - 0.5);
    let mut chart = ChartBuilder::on(&drawn)
        .x_label_area_size(laid.x_axis_h)
        .y_label_area_size(laid.y_axis_w)
        .build_cartesian_2d(x_range.0..x_range.1, 0.0..top)?;
    let x_desc = if last { axes.iter().map(|a| symbol(&a.path)).collect::<Vec<_>>().join(", ") } else { String::new() };
    let map = Map { plot: laid.plot, x: x_range, y: (0.0, top) };
    mesh(&mut chart, root, page, &map)?;
    laid.descriptions(root, page, &x_desc, "max |error|")?;
    let at: Vec<(f64, String)> =
        points.iter().enumerate().map(|(i, p)| (map.at((i as f64, 0.0)).0, p.values.join(", "))).collect();
    chart::ticks(root, page, &laid.plot, Side::Bottom, &at)?;
    for (i, p) in points.iter().enumerate() {
        let mut v = l.values(p).to_vec();
        if v.is_empty() {
            continue;
        }
        v.sort_by(f64::total_cmp);
        one_box(&mut chart, page, i as f64, &v, l.color)?;
    }
    if let Some(c) = l.claimed {
        let style = RED.stroke_width(page.stroke(0.7));
        chart.draw_series(DashedLineSeries::new(
            vec![(x_range.0, c), (x_range.1, c)],
            page.len(4.0),
            page.len(2.5),
            style,
        ))?;
    }
    frame_plot(root, page, &laid.plot)?;
    Ok(())
}

/// The box of `v` (sorted, not empty) at `x`: from the first to the third
/// quartile, the median across, whiskers to the ends with caps.
fn one_box<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    page: &Page,
    x: f64,
    v: &[f64],
    color: RGBColor,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let q = |f: f64| {
        let pos = f * (v.len() - 1) as f64;
        let (a, b) = (pos.floor() as usize, pos.ceil() as usize);
        v[a] + (v[b] - v[a]) * (pos - a as f64)
    };
    let (w, cap) = (0.3, 0.15);
    let style = color.stroke_width(page.stroke(1.0));
    let (lo, hi) = (v[0], v[v.len() - 1]);
    chart
        .draw_series(std::iter::once(Rectangle::new([(x - w, q(0.25)), (x + w, q(0.75))], color.mix(0.25).filled())))?;
    chart.draw_series(std::iter::once(Rectangle::new([(x - w, q(0.25)), (x + w, q(0.75))], style)))?;
    let segments = [
        [(x - w, q(0.5)), (x + w, q(0.5))],
        [(x, lo), (x, q(0.25))],
        [(x, q(0.75)), (x, hi)],
        [(x - cap, lo), (x + cap, lo)],
        [(x - cap, hi), (x + cap, hi)],
    ];
    for (i, s) in segments.into_iter().enumerate() {
        let ink = if i == 0 { BLACK.stroke_width(page.stroke(1.0)) } else { style };
        chart.draw_series(std::iter::once(PathElement::new(s.to_vec(), ink)))?;
    }
    Ok(())
}
