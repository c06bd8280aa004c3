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
use crate::figures::{COLORS, Chart2d, DrawError, FORMATS, Paint, register_font, save};
use crate::folder::Folder;
use crate::sweep::{Done, PointStats, per_point};

/// One layer's numbers: its name, the theorem its conditions come from,
/// the bound at a point, and the claimed bound.
#[derive(Clone, Copy)]
struct Layer {
    name: &'static str,
    theorem: &'static str,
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
    /// Per point and theorem: whether its conditions hold at every seed.
    holds: HashMap<(usize, &'static str), bool>,
}

impl<'a> Index<'a> {
    fn new(points: &'a [PointStats], done: &[Done]) -> Self {
        let mut holds: HashMap<(usize, &'static str), bool> = HashMap::new();
        for d in done {
            for theorem in THEOREMS {
                let ok = d
                    .outcome
                    .conditions
                    .iter()
                    .filter(|c| c.source.starts_with(theorem))
                    .all(|c| c.holds != Some(false));
                *holds.entry((d.point, theorem)).or_insert(true) &= ok;
            }
        }
        Self { stats: points.iter().map(|p| (p.point, p)).collect(), holds }
    }

    /// Whether the layer's theorem conditions hold at every seed of `point` (None: not run).
    fn holds(&self, point: usize, theorem: &'static str) -> Option<bool> {
        self.holds.get(&(point, theorem)).copied()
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

/// The theorems whose conditions the layers' figures draw.
const THEOREMS: [&str; 2] = ["Theorem 1", "Theorem 2"];

/// What draws one figure on a canvas.
type Painter<'a> = Box<dyn Fn(&mut dyn Canvas) -> Result<(), DrawError> + 'a>;

/// Draws what suits the sweep's shape into `dir`; returns the files.
pub fn draw(
    dir: &Folder,
    axes: &[Axis],
    done: &[Done],
    claimed: (Option<f64>, Option<f64>),
) -> Result<Vec<PathBuf>, ReportError> {
    register_font();
    let points = per_point(done);
    if points.is_empty() {
        return Ok(Vec::new());
    }
    let ix = &Index::new(&points, done);
    let layers: Vec<Layer> = [
        Layer { name: "TL", theorem: "Theorem 1", color: COLORS[0], claimed: claimed.0 },
        Layer { name: "CPL", theorem: "Theorem 2", color: COLORS[1], claimed: claimed.1 },
    ]
    .into_iter()
    .filter(|l| points.iter().any(|p| l.stats(p).is_some()))
    .collect();
    let seeds = points.iter().map(|p| p.runs).max().unwrap_or(1);
    let mut figures: Vec<(String, (u32, u32), Painter<'_>)> = Vec::new();
    match axes {
        [axis] => figures.push((
            "sweep-bounds".into(),
            (1100, 600),
            Box::new(|c: &mut dyn Canvas| c.line(axis, &points, &layers, ix)),
        )),
        [ax, ay] => {
            for &layer in &layers {
                figures.push((
                    format!("sweep-heat-{}", layer.name.to_lowercase()),
                    (1100, 800),
                    Box::new(move |c: &mut dyn Canvas| c.heat(ax, ay, layer, ix)),
                ));
            }
        }
        _ => {}
    }
    if seeds > 1 && !layers.is_empty() {
        figures.push((
            "sweep-box".into(),
            (1100, 400 * layers.len() as u32),
            Box::new(|c: &mut dyn Canvas| c.boxes(axes, &points, &layers)),
        ));
    }
    let mut written = Vec::new();
    for (stem, size, draw) in &figures {
        for ext in FORMATS {
            written.push(save(dir, &format!("{stem}.{ext}"), *size, ext, &Painted(draw))?);
        }
    }
    Ok(written)
}

/// A painter, as a figure of any backend.
struct Painted<'p, 'a>(&'p Painter<'a>);

impl Paint for Painted<'_, '_> {
    fn paint<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static,
    {
        (self.0)(&mut On(root))
    }
}

/// A drawing area of either backend, as the figures need it.
trait Canvas {
    fn line(&mut self, axis: &Axis, points: &[PointStats], layers: &[Layer], ix: &Index<'_>) -> Result<(), DrawError>;
    fn heat(&mut self, ax: &Axis, ay: &Axis, layer: Layer, ix: &Index<'_>) -> Result<(), DrawError>;
    fn boxes(&mut self, axes: &[Axis], points: &[PointStats], layers: &[Layer]) -> Result<(), DrawError>;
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
    fn line(&mut self, axis: &Axis, points: &[PointStats], layers: &[Layer], ix: &Index<'_>) -> Result<(), DrawError> {
        let root = &self.0;
        root.fill(&WHITE)?;
        let xs: Vec<f64> = numeric(axis).unwrap_or_else(|| (0..axis.values.len()).map(|i| i as f64).collect());
        let categorical = numeric(axis).is_none();
        let (x0, x1) =
            (xs.iter().copied().fold(f64::INFINITY, f64::min), xs.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        let pad = ((x1 - x0) * 0.05).max(0.5 * f64::from(u8::from(x1 == x0)));
        let top = points
            .iter()
            .flat_map(|p| layers.iter().filter_map(|l| l.stats(p).map(|s| s.max)))
            .chain(layers.iter().filter_map(|l| l.claimed))
            .fold(0.0, f64::max)
            * 1.1;
        let top = if top > 0.0 { top } else { 1.0 };
        let mut chart = ChartBuilder::on(root)
            .caption(format!("Bounds after the transient over {}", axis.path), ("sans-serif", 24))
            .margin(14)
            .x_label_area_size(48)
            .y_label_area_size(70)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), 0.0..top)?;
        let labels = axis.values.clone();
        chart
            .configure_mesh()
            .x_desc(axis.path.as_str())
            .y_desc("max |error|, k ≥ transient")
            .x_labels(xs.len().min(12))
            .x_label_formatter(&|x| {
                if categorical {
                    labels.get(x.round() as usize).cloned().unwrap_or_default()
                } else {
                    crate::figures::tick(*x, x1 - x0)
                }
            })
            .y_label_formatter(&|y| crate::figures::tick(*y, top))
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for &l in layers {
            let series: Vec<(f64, &PointStats)> = xs.iter().copied().zip(points).collect();
            layer_line(&mut chart, l, &series, ix, (x0 - pad, x1 + pad))?;
        }
        crate::figures::legend(&mut chart)?;
        let note = format!(
            "hollow: a {} condition fails there",
            layers.iter().map(|l| l.theorem).collect::<Vec<_>>().join(" / ")
        );
        root.draw(&Text::new(note, (80, 585), ("sans-serif", 14).into_font().color(&RGBColor(90, 90, 90))))?;
        Ok(root.present()?)
    }

    fn heat(&mut self, ax: &Axis, ay: &Axis, layer: Layer, ix: &Index<'_>) -> Result<(), DrawError> {
        let root = &self.0;
        root.fill(&WHITE)?;
        let (nx, ny) = (ax.values.len(), ay.values.len());
        let (main, bar) = root.split_horizontally(root.dim_in_pixel().0 - 150);
        let all: Vec<f64> = ix.stats.values().filter_map(|p| layer.stats(p).map(|s| s.mean)).collect();
        let lo = all.iter().copied().chain(layer.claimed).fold(f64::INFINITY, f64::min);
        let hi = all.iter().copied().chain(layer.claimed).fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if hi > lo { (lo, hi) } else { (lo - 0.5, lo + 0.5) };
        // Bounds that span more than a decade (a point near breaking down)
        // are coloured by their logarithm, so the rest keep their contrast.
        let scale = Scale { lo, hi, log: lo > 0.0 && hi / lo > 10.0 };
        let mut chart = ChartBuilder::on(&main)
            .caption(format!("{} bound after the transient (mean over seeds)", layer.name), ("sans-serif", 24))
            .margin(14)
            .x_label_area_size(52)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..nx as f64, 0.0..ny as f64)?;
        let (xl, yl) = (ax.values.clone(), ay.values.clone());
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(ax.path.as_str())
            .y_desc(ay.path.as_str())
            .x_labels(nx * 2 + 1)
            .y_labels(ny * 2 + 1)
            .x_label_formatter(&|x| cell_label(&xl, *x))
            .y_label_formatter(&|y| cell_label(&yl, *y))
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 18))
            .draw()?;
        heat_cells(&mut chart, (nx, ny), layer, ix, scale)?;
        heat_boundary(&mut chart, (nx, ny), layer, ix)?;
        let fails = (0..nx)
            .flat_map(|i| (0..ny).map(move |j| (i, j)))
            .filter(|&(i, j)| ix.holds(i * ny + j, layer.theorem) == Some(false))
            .count();
        let note = format!(
            "black line: where {}'s conditions stop holding ({fails} of {} cells fail){}",
            layer.theorem,
            nx * ny,
            layer.claimed.map_or(String::new(), |c| format!("; red outline: at or below the claimed {c}"))
        );
        main.draw(&Text::new(
            note,
            (90, main.dim_in_pixel().1 as i32 - 14),
            ("sans-serif", 14).into_font().color(&RGBColor(60, 60, 60)),
        ))?;
        colour_bar(&bar, layer, scale)?;
        Ok(root.present()?)
    }

    fn boxes(&mut self, axes: &[Axis], points: &[PointStats], layers: &[Layer]) -> Result<(), DrawError> {
        let root = &self.0;
        root.fill(&WHITE)?;
        let areas = root.split_evenly((layers.len(), 1));
        for (area, &l) in areas.iter().zip(layers) {
            box_panel(area, axes, points, l)?;
        }
        Ok(root.present()?)
    }
}

/// One layer's line over the axis: its spread over seeds (shaded), its mean
/// (dots filled where its theorem's conditions hold, hollow where not), and
/// its claimed bound (dashed, across `x_range`).
fn layer_line<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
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
        let fill = l.color.mix(0.2);
        chart
            .draw_series(std::iter::once(Polygon::new(outline, fill.filled())))?
            .label(format!("{} min–max over seeds", l.name))
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], fill.filled()));
    }
    let means: Vec<(f64, f64)> = series.iter().filter_map(|(x, p)| l.stats(p).map(|s| (*x, s.mean))).collect();
    let color = l.color;
    chart
        .draw_series(LineSeries::new(means.clone(), color.stroke_width(2)))?
        .label(format!("{} bound (mean over seeds)", l.name))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    // Filled where the layer's theorem conditions hold, hollow where not.
    for (x, p) in series {
        if let Some(s) = l.stats(p) {
            let ok = ix.holds(p.point, l.theorem) != Some(false);
            let style = if ok { color.filled() } else { color.stroke_width(2) };
            chart.draw_series(std::iter::once(Circle::new((*x, s.mean), 5, style)))?;
        }
    }
    if let Some(b) = l.claimed {
        let dash = DashedLineSeries::new(vec![(x_range.0, b), (x_range.1, b)], 10, 6, color.stroke_width(1));
        chart
            .draw_series(dash)?
            .label(format!("{} bound claimed: {b}", l.name))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(1)));
    }
    Ok(())
}

/// How a heat map colours a bound: from `lo` to `hi`, by its logarithm
/// when `log`.
#[derive(Clone, Copy)]
struct Scale {
    lo: f64,
    hi: f64,
    log: bool,
}

impl Scale {
    /// Where `v` is on the colour ramp, 0 to 1.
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

/// The heat map's cells: each point's bound as a colour and a number
/// (outlined red at or below the claimed bound), or why it has none.
fn heat_cells<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    (nx, ny): (usize, usize),
    layer: Layer,
    ix: &Index<'_>,
    scale: Scale,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let bound = |i: usize, j: usize| ix.stats.get(&(i * ny + j)).and_then(|p| layer.stats(p));
    for i in 0..nx {
        for j in 0..ny {
            let (x, y) = (i as f64, j as f64);
            let cell = [(x, y), (x + 1.0, y + 1.0)];
            match bound(i, j) {
                Some(s) => {
                    let color = ramp(scale.t(s.mean));
                    chart.draw_series(std::iter::once(Rectangle::new(cell, color.filled())))?;
                    let ink = if scale.t(s.mean) > 0.6 { BLACK } else { WHITE };
                    let label = Text::new(
                        format!("{:.3}", s.mean),
                        (x + 0.5, y + 0.5),
                        ("sans-serif", 14).into_font().color(&ink).pos(plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Center,
                            plotters::style::text_anchor::VPos::Center,
                        )),
                    );
                    chart.draw_series(std::iter::once(label))?;
                    if layer.claimed.is_some_and(|c| s.mean <= c) {
                        let outline = Rectangle::new([(x + 0.04, y + 0.04), (x + 0.96, y + 0.96)], RED.stroke_width(3));
                        chart.draw_series(std::iter::once(outline))?;
                    }
                }
                None => {
                    let gray = RGBColor(200, 200, 200);
                    chart.draw_series(std::iter::once(Rectangle::new(cell, gray.filled())))?;
                    let why = ix.missing(i * ny + j);
                    let label = Text::new(why, (x + 0.1, y + 0.5), ("sans-serif", 13).into_font().color(&BLACK));
                    chart.draw_series(std::iter::once(label))?;
                }
            }
        }
    }
    Ok(())
}

/// The boundary: edges between cells where the layer's conditions hold on
/// one side and not on the other.
fn heat_boundary<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    (nx, ny): (usize, usize),
    layer: Layer,
    ix: &Index<'_>,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let ok = |i: usize, j: usize| ix.holds(i * ny + j, layer.theorem);
    // Only between cells that both ran.
    let differ = |a: Option<bool>, b: Option<bool>| matches!((a, b), (Some(a), Some(b)) if a != b);
    let edge = BLACK.stroke_width(4);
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

/// The colour bar in t (0 to 1), labelled with the bound at each tick, with
/// the claimed bound on it.
fn colour_bar<DB: DrawingBackend>(bar: &DrawingArea<DB, Shift>, layer: Layer, scale: Scale) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let Scale { lo, hi, log } = scale;
    let mut chart = ChartBuilder::on(bar)
        .caption(if log { "log scale" } else { "" }, ("sans-serif", 13))
        .margin_top(30)
        .margin_bottom(66)
        .margin_right(70)
        .y_label_area_size(0)
        .right_y_label_area_size(60)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_formatter(&|t| {
            let v = scale.value_at(*t);
            crate::figures::tick(v, if log { v } else { hi - lo })
        })
        .label_style(("sans-serif", 14))
        .draw()?;
    let steps = 60;
    for k in 0..steps {
        let (a, b) = (k as f64 / steps as f64, (k + 1) as f64 / steps as f64);
        chart.draw_series(std::iter::once(Rectangle::new([(0.0, a), (1.0, b)], ramp(a).filled())))?;
    }
    if let Some(c) = layer.claimed {
        let at = scale.t(c);
        chart.draw_series(std::iter::once(PathElement::new(vec![(0.0, at), (1.0, at)], RED.stroke_width(3))))?;
        let label = Text::new(format!("claimed {c}"), (0.05, at), ("sans-serif", 13).into_font().color(&WHITE));
        chart.draw_series(std::iter::once(label))?;
    }
    Ok(())
}

/// One layer's box plots on `area`: per point, the quartiles of its bound
/// over seeds and the whiskers to their least and greatest, the claimed
/// bound dashed across.
fn box_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    axes: &[Axis],
    points: &[PointStats],
    l: Layer,
) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let n = points.len();
    let top = points.iter().filter_map(|p| l.stats(p).map(|s| s.max)).chain(l.claimed).fold(0.0, f64::max) * 1.1;
    let top = if top > 0.0 { top } else { 1.0 };
    let mut chart = ChartBuilder::on(area)
        .caption(format!("{} bound over seeds, per point", l.name), ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(if axes.len() == 1 { 44 } else { 60 })
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..top)?;
    let names: Vec<String> = points.iter().map(|p| p.values.join(", ")).collect();
    chart
        .configure_mesh()
        .x_labels(n.min(24))
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 { names.get(i as usize).cloned().unwrap_or_default() } else { String::new() }
        })
        .x_desc(axes.iter().map(|a| a.path.as_str()).collect::<Vec<_>>().join(", "))
        .y_label_formatter(&|y| crate::figures::tick(*y, top))
        .label_style(("sans-serif", 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for (i, p) in points.iter().enumerate() {
        let mut v = l.values(p).to_vec();
        if v.is_empty() {
            continue;
        }
        v.sort_by(f64::total_cmp);
        one_box(&mut chart, i as f64, &v, l.color)?;
    }
    if let Some(c) = l.claimed {
        chart.draw_series(DashedLineSeries::new(vec![(-0.5, c), (n as f64 - 0.5, c)], 10, 6, RED.stroke_width(1)))?;
    }
    Ok(())
}

/// The box of `v` (sorted, not empty) at `x`: from the first to the third
/// quartile, the median across, whiskers to the ends.
fn one_box<DB: DrawingBackend>(chart: &mut Chart2d<'_, DB>, x: f64, v: &[f64], color: RGBColor) -> Result<(), DrawError>
where
    DB::ErrorType: 'static,
{
    let q = |f: f64| {
        let pos = f * (v.len() - 1) as f64;
        let (a, b) = (pos.floor() as usize, pos.ceil() as usize);
        v[a] + (v[b] - v[a]) * (pos - a as f64)
    };
    let w = 0.3;
    let style = color.stroke_width(2);
    chart
        .draw_series(std::iter::once(Rectangle::new([(x - w, q(0.25)), (x + w, q(0.75))], color.mix(0.25).filled())))?;
    chart.draw_series(std::iter::once(Rectangle::new([(x - w, q(0.25)), (x + w, q(0.75))], style)))?;
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(x - w, q(0.5)), (x + w, q(0.5))],
        BLACK.stroke_width(2),
    )))?;
    chart.draw_series(std::iter::once(PathElement::new(vec![(x, v[0]), (x, q(0.25))], style)))?;
    chart.draw_series(std::iter::once(PathElement::new(vec![(x, q(0.75)), (x, v[v.len() - 1])], style)))?;
    Ok(())
}

/// The label of the cell whose centre is at `x`, else none (ticks fall on edges too).
fn cell_label(values: &[String], x: f64) -> String {
    let i = (x - 0.5).round();
    if (x - 0.5 - i).abs() < 1e-6 && i >= 0.0 {
        values.get(i as usize).cloned().unwrap_or_default()
    } else {
        String::new()
    }
}
