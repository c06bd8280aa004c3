//! Figures like the paper's for every run (DESIGN.md §6), drawn from the
//! record alone (`trajectory.csv` rows and `events.jsonl` events), as SVG and
//! PNG: the twin layer's trajectories with DoS shaded (the paper's Fig. 3)
//! and its tracking errors with the measured bound as a band (Fig. 4), the
//! same for the cyber-physical layer (Figs. 5, 6), and the estimates — Φ̂,
//! φ̂, and Δχ̂ against the true Δχ. Kills, respawns, joins and attack
//! changes are labelled vertical markers; the detectors' alarms are small
//! triangles on the trajectories' bottom edge, the twins' on the TL figure
//! and the agents' on the CPL figure.
//!
//! Text is drawn with a font embedded in the binary (DejaVu Sans, see
//! `assets/DejaVuSans-LICENSE`), so a fresh machine needs no system fonts.
//! With more than [`ALL_UP_TO`] followers a figure shows their envelope and a
//! few of them highlighted (the worst, every attacked one, the lowest ids).

use std::collections::BTreeMap;
use std::path::PathBuf;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use twinlayer_core::breakdown::Layer;
use twinlayer_core::metrics;
use twinlayer_core::record::{Event, EventKind, Row};
use twinlayer_core::topology::FollowerId;

use crate::ReportError;
use crate::folder::Folder;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The followers drawn one by one; with more, the envelope and a few.
pub const ALL_UP_TO: usize = 8;
const HIGHLIGHTED: usize = 4;
const SIZE: (u32, u32) = (1100, 600);
const ESTIMATES_SIZE: (u32, u32) = (1100, 900);

/// What to draw.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// First step shown.
    pub from: Option<u64>,
    /// Last step shown.
    pub to: Option<u64>,
    /// Only these followers (default: all, or the envelope and a few).
    pub followers: Option<Vec<FollowerId>>,
    /// Which files: `svg`, `png`, `pdf` (default: all three).
    pub formats: Vec<&'static str>,
    /// Width and height in inches (default 11 × 6; the estimates' figure
    /// 11 × 9), at 100 pixels per inch.
    pub size: Option<(f64, f64)>,
    /// The axis labels' font size in points (default 16); titles, ticks and
    /// legends scale with it.
    pub font_size: Option<f64>,
}

/// Pixels per inch of the figures (and points per inch of their PDFs: 72).
pub const PIXELS_PER_INCH: f64 = 100.0;

/// Every format: SVG and PNG drawn, PDF converted from the SVG (text kept
/// as text, the font embedded).
pub const FORMATS: [&str; 3] = ["svg", "png", "pdf"];

/// Why a figure could not be drawn in memory (so no file of it was written).
#[derive(Debug, thiserror::Error)]
pub enum DrawError {
    /// The drawing library failed on its backend (the SVG text or the pixels).
    #[error(transparent)]
    Plot(Box<dyn std::error::Error + Send + Sync>),
    /// The pixels drawn could not be encoded as PNG.
    #[error("cannot encode the PNG")]
    Png(#[source] png::EncodingError),
    /// The SVG drawn does not parse, so it cannot become a PDF.
    #[error("the SVG does not parse")]
    Svg(#[source] usvg::Error),
    /// The SVG could not be converted to PDF (its error is no
    /// `std::error::Error`, so it is said here rather than chained).
    #[error("cannot convert to PDF: {0}")]
    Pdf(svg2pdf::ConversionError),
}

impl<E: std::error::Error + Send + Sync + 'static> From<DrawingAreaErrorKind<E>> for DrawError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Self::Plot(Box::new(e))
    }
}

/// A figure that can be drawn on any plotters backend.
pub(crate) trait Paint {
    /// Draws the whole figure on `root`.
    fn paint<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static;
}

/// Writes `figure` as `name` (`ext`: `svg`, `png` or `pdf`) in `dir`, whole
/// or not at all: drawn in memory, then written by [`Folder::write`].
pub(crate) fn save(
    dir: &Folder,
    name: &str,
    size: (u32, u32),
    ext: &str,
    figure: &impl Paint,
) -> Result<PathBuf, ReportError> {
    let path = dir.path().join(name);
    let drawn = render(size, ext, figure).map_err(|source| ReportError::Figure { path: path.clone(), source })?;
    dir.write(name, &drawn)?;
    Ok(path)
}

/// `figure`'s bytes as `ext`.
fn render(size: (u32, u32), ext: &str, figure: &impl Paint) -> Result<Vec<u8>, DrawError> {
    let svg = || {
        let mut svg = String::new();
        figure.paint(SVGBackend::with_string(&mut svg, size).into_drawing_area()).map(|()| svg)
    };
    match ext {
        "svg" => svg().map(String::into_bytes),
        "pdf" => pdf(&svg()?),
        _ => {
            let mut rgb = vec![0; size.0 as usize * size.1 as usize * 3];
            figure.paint(BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area())?;
            let mut png = Vec::new();
            let mut encoder = png::Encoder::new(&mut png, size.0, size.1);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            encoder.set_compression(png::Compression::Fast);
            encoder.set_filter(png::FilterType::Sub);
            encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
            let mut writer = encoder.write_header().map_err(DrawError::Png)?;
            writer.write_image_data(&rgb).map_err(DrawError::Png)?;
            writer.finish().map_err(DrawError::Png)?;
            Ok(png)
        }
    }
}

/// The fonts a PDF may use: the embedded one, as every family.
fn fonts() -> std::sync::Arc<usvg::fontdb::Database> {
    static FONTS: std::sync::OnceLock<std::sync::Arc<usvg::fontdb::Database>> = std::sync::OnceLock::new();
    FONTS
        .get_or_init(|| {
            let mut db = usvg::fontdb::Database::new();
            db.load_font_data(FONT.to_vec());
            db.set_sans_serif_family("DejaVu Sans");
            db.set_serif_family("DejaVu Sans");
            db.set_monospace_family("DejaVu Sans");
            std::sync::Arc::new(db)
        })
        .clone()
}

/// `svg` as a one-page PDF, its text as outlines: laid out with the
/// embedded font and written back as paths, so the PDF looks the same in
/// every viewer and needs no font of its own.
fn pdf(svg: &str) -> Result<Vec<u8>, DrawError> {
    let options = usvg::Options { fontdb: fonts(), ..Default::default() };
    let tree = usvg::Tree::from_str(svg, &options).map_err(DrawError::Svg)?;
    let outlined = tree.to_string(&usvg::WriteOptions::default());
    let tree = usvg::Tree::from_str(&outlined, &usvg::Options::default()).map_err(DrawError::Svg)?;
    svg2pdf::to_pdf(&tree, svg2pdf::ConversionOptions::default(), svg2pdf::PageOptions::default())
        .map_err(DrawError::Pdf)
}

pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .unwrap_or_else(|_| panic!("the embedded font is a valid TrueType font"));
    });
}

pub(crate) const COLORS: [RGBColor; 10] = [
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

struct Line {
    label: String,
    color: RGBColor,
    width: u32,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

/// A label and, per step k, the least and the greatest value: (k, min, max).
type Envelope = (String, Vec<(f64, f64, f64)>);

struct Panel {
    title: String,
    y_label: String,
    lines: Vec<Line>,
    /// min and max over every follower at each step, with its label.
    envelope: Option<Envelope>,
    /// ± this bound, with its label.
    band: Option<(f64, String)>,
    /// The detectors' alarms raised at each step shown: (k, how many).
    alarms: Vec<(u64, usize)>,
}

/// The record, arranged for drawing.
struct Record<'a> {
    ks: Vec<u64>,
    y0: Vec<(f64, f64)>,
    by_id: BTreeMap<FollowerId, Vec<&'a Row>>,
    dos: Vec<(u64, u64)>,
    /// Steps [on, off) an attack on links acts (false data, replay, delay, loss).
    linked: Vec<(u64, u64)>,
    marks: Vec<(u64, String)>,
    /// The alarms raised (rising edges) at steps shown, with the layer whose detector raised each.
    alarms: Vec<(u64, Layer)>,
    twin_layer: bool,
    /// Font sizes relative to the default.
    font: f64,
    /// Followers with an actuation attack at some step shown.
    attacked: Vec<FollowerId>,
}

fn arrange<'a>(rows: &'a [Row], events: &[Event], opts: &Options) -> Record<'a> {
    let from = opts.from.unwrap_or(0);
    let to = opts.to.unwrap_or(u64::MAX);
    let shown: Vec<&Row> = rows.iter().filter(|r| r.k >= from && r.k <= to).collect();
    let mut ks: Vec<u64> = Vec::new();
    let mut y0 = Vec::new();
    let mut cut: BTreeMap<u64, bool> = BTreeMap::new();
    let mut by_id: BTreeMap<FollowerId, Vec<&Row>> = BTreeMap::new();
    for r in &shown {
        if ks.last() != Some(&r.k) {
            ks.push(r.k);
            y0.push((r.k as f64, r.y0));
        }
        // Shaded where a link into a follower shown was cut.
        if opts.followers.as_ref().is_none_or(|f| f.contains(&r.id)) {
            *cut.entry(r.k).or_insert(false) |= r.dos;
            by_id.entry(r.id).or_default().push(r);
        }
    }
    // DoS as [on, off) runs of steps where some link was cut.
    let mut dos = Vec::new();
    let mut on = None;
    for (&k, &c) in &cut {
        match (c, on) {
            (true, None) => on = Some(k),
            (false, Some(s)) => {
                dos.push((s, k));
                on = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(&last)) = (on, ks.last()) {
        dos.push((s, last + 1));
    }
    let linked = attack_spans(events, from, ks.last().map_or(from, |&l| l + 1));
    let marks = events
        .iter()
        .filter(|e| e.step >= from && e.step <= to)
        .filter_map(|e| {
            let what = match &e.kind {
                EventKind::Killed { member, .. } => format!("kill {member}"),
                EventKind::Respawned { member, .. } => format!("respawn {member}"),
                EventKind::Changed { change, .. } => short_change(change)?,
                // An attack on links, from the file or live: "fdi 0->1 on", "fdi 0->1 off".
                EventKind::AttackStart { attack } => format!("{} on", short_attack(attack)),
                EventKind::AttackStop { attack } => format!("{} off", short_attack(attack)),
                _ => return None,
            };
            Some((e.step, what))
        })
        .collect();
    let alarms = events
        .iter()
        .filter(|e| e.step >= from && e.step <= to)
        .filter_map(|e| match &e.kind {
            EventKind::Alarm { layer, .. } => Some((e.step, *layer)),
            _ => None,
        })
        .collect();
    let twin_layer = shown.first().is_some_and(|r| r.twin.is_some());
    let font = opts.font_size.map_or(1.0, |f| f / 16.0);
    let attacked = by_id.iter().filter(|(_, rows)| rows.iter().any(|r| r.chi != 0.0)).map(|(id, _)| *id).collect();
    Record { ks, y0, by_id, dos, linked, marks, alarms, twin_layer, font, attacked }
}

/// The alarms of `layer`'s detectors as markers: one per step with any,
/// with how many were raised there, in step order.
fn alarm_marks(alarms: &[(u64, Layer)], layer: Layer) -> Vec<(u64, usize)> {
    let mut at: BTreeMap<u64, usize> = BTreeMap::new();
    for &(k, l) in alarms {
        if l == layer {
            *at.entry(k).or_insert(0) += 1;
        }
    }
    at.into_iter().collect()
}

/// The steps [on, off) within [from, end) that an attack on links acts, from
/// its start and stop events (one not stopped acts to `end`).
fn attack_spans(events: &[Event], from: u64, end: u64) -> Vec<(u64, u64)> {
    let mut open: Vec<(&str, u64)> = Vec::new();
    let mut spans = Vec::new();
    for e in events {
        match &e.kind {
            EventKind::AttackStart { attack } => open.push((attack, e.step)),
            EventKind::AttackStop { attack } => {
                if let Some(i) = open.iter().position(|(a, _)| a == attack) {
                    spans.push((open.remove(i).1, e.step));
                }
            }
            _ => {}
        }
    }
    spans.extend(open.into_iter().map(|(_, on)| (on, end)));
    spans.into_iter().map(|(on, off)| (on.max(from), off.min(end))).filter(|(on, off)| on < off).collect()
}

/// Shades the steps of `spans` across the chart, with one legend entry.
fn shade<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    spans: &[(u64, u64)],
    (y0, y1, x1): (f64, f64, f64),
    color: RGBAColor,
    label: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for &(on, off) in spans {
        let r = Rectangle::new([(on as f64, y0), ((off as f64).min(x1), y1)], color.filled());
        chart.draw_series(std::iter::once(r))?;
    }
    if !spans.is_empty() {
        // The legend's entry on a series of no element: a rectangle of no
        // size would be written as width="0", which the PDF's SVG reader warns of.
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], color.filled()));
    }
    Ok(())
}

/// `fdi on 0->1: v + 0.3` as `fdi 0->1`.
fn short_attack(attack: &str) -> String {
    attack.split(':').next().unwrap_or(attack).replacen(" on ", " ", 1)
}

/// A live change's mark; none for an attack on links or readings, whose start and end
/// are marked by their own events.
fn short_change(c: &twinlayer_core::live::Change) -> Option<String> {
    use twinlayer_core::live::Change;
    Some(match c {
        Change::Attack { .. } | Change::AttackStop { .. } | Change::Reading { .. } | Change::ReadingStop { .. } => {
            return None;
        }
        Change::DosStart { links: None, .. } => "DoS start".into(),
        Change::DosStart { links: Some(_), .. } => "link DoS start".into(),
        Change::DosStop => "DoS stop".into(),
        Change::AaSet { follower, .. } => format!("χ{follower} set"),
        Change::AaClear { follower } => format!("χ{follower} cleared"),
        Change::AddFollower(n) => format!("{} joins", n.id),
        Change::DropFollower { follower } => format!("{follower} leaves"),
    })
}

/// Which followers get a line of their own: all up to [`ALL_UP_TO`], else
/// the worst by `score`, every attacked follower (up to [`ALL_UP_TO`] lines
/// in all), and the lowest ids up to [`HIGHLIGHTED`].
fn highlighted(rec: &Record<'_>, score: impl Fn(&Row) -> f64) -> Vec<FollowerId> {
    let ids: Vec<FollowerId> = rec.by_id.keys().copied().collect();
    if ids.len() <= ALL_UP_TO {
        return ids;
    }
    let worst = rec
        .by_id
        .iter()
        .map(|(id, rows)| (*id, rows.iter().map(|r| score(r).abs()).fold(0.0, f64::max)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|w| w.0);
    let mut out: Vec<FollowerId> = worst.into_iter().collect();
    for &id in &rec.attacked {
        if out.len() >= ALL_UP_TO {
            break;
        }
        if !out.contains(&id) {
            out.push(id);
        }
    }
    for id in ids {
        if out.len() >= HIGHLIGHTED {
            break;
        }
        if !out.contains(&id) {
            out.push(id);
        }
    }
    out.sort_unstable();
    out
}

/// Event markers close together (each within 3 % of the axis of the one
/// before) as one label: its first event's text and how many more, at the
/// group's first step.
fn grouped(marks: &[(u64, String)], x0: f64, x1: f64) -> Vec<(f64, String)> {
    let near = (x1 - x0) * 0.03;
    let mut sorted: Vec<&(u64, String)> = marks.iter().collect();
    sorted.sort_by_key(|m| m.0);
    // (first x, last x, text, how many more)
    let mut groups: Vec<(f64, f64, String, usize)> = Vec::new();
    for (k, what) in sorted {
        let x = *k as f64;
        match groups.last_mut() {
            Some(g) if x - g.1 <= near => {
                g.1 = x;
                g.3 += 1;
            }
            _ => groups.push((x, x, what.clone(), 0)),
        }
    }
    groups
        .into_iter()
        .map(|(x, _, what, more)| (x, if more == 0 { what } else { format!("{what} (+{more})") }))
        .collect()
}

/// Where the legend covers the fewest points of the panel's lines: the
/// corner (30 % of the width, 35 % of the height) with the least data.
fn legend_corner(p: &Panel, x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
    let (w, h) = ((x.1 - x.0) * 0.3, (y.1 - y.0) * 0.35);
    let corners = [
        (SeriesLabelPosition::UpperRight, x.1 - w, y.1 - h),
        (SeriesLabelPosition::UpperLeft, x.0, y.1 - h),
        (SeriesLabelPosition::LowerRight, x.1 - w, y.0),
        (SeriesLabelPosition::LowerLeft, x.0, y.0),
    ];
    let inside = |cx: f64, cy: f64| {
        p.lines
            .iter()
            .flat_map(|l| l.points.iter())
            .filter(|(px, py)| *px >= cx && *px <= cx + w && *py >= cy && *py <= cy + h)
            .count()
    };
    let mut best = (SeriesLabelPosition::UpperRight, usize::MAX);
    for (pos, cx, cy) in corners {
        let n = inside(cx, cy);
        if n < best.1 {
            best = (pos, n);
        }
    }
    best.0
}

/// One panel of `value` per follower.
fn panel(
    rec: &Record<'_>,
    title: &str,
    y_label: &str,
    value: &dyn Fn(&Row) -> Option<f64>,
    with_leader: bool,
    band: Option<(f64, String)>,
) -> Panel {
    let score = |r: &Row| value(r).unwrap_or(0.0);
    let shown = highlighted(rec, score);
    let mut lines = Vec::new();
    if with_leader {
        lines.push(Line { label: "leader y₀".into(), color: BLACK, width: 3, dashed: false, points: rec.y0.clone() });
    }
    for id in &shown {
        // A follower's colour follows its id, so it is the same in every panel.
        let n = (*id as usize).saturating_sub(1);
        let points = rec.by_id[id].iter().filter_map(|r| value(r).map(|v| (r.k as f64, v))).collect();
        lines.push(Line {
            label: format!("follower {id}"),
            color: COLORS[n % COLORS.len()],
            width: 2,
            dashed: false,
            points,
        });
    }
    let envelope = (rec.by_id.len() > shown.len()).then(|| {
        let mut per_k: BTreeMap<u64, (f64, f64)> = BTreeMap::new();
        for rows in rec.by_id.values() {
            for r in rows {
                if let Some(v) = value(r) {
                    let e = per_k.entry(r.k).or_insert((v, v));
                    e.0 = e.0.min(v);
                    e.1 = e.1.max(v);
                }
            }
        }
        let ids: Vec<&FollowerId> = rec.by_id.keys().collect();
        let contiguous = (*ids[ids.len() - 1] - *ids[0]) as usize + 1 == ids.len();
        let label = if contiguous {
            format!("followers {}–{} (envelope)", ids[0], ids[ids.len() - 1])
        } else {
            format!("{} followers (envelope)", ids.len())
        };
        (label, per_k.into_iter().map(|(k, (lo, hi))| (k as f64, lo, hi)).collect())
    });
    Panel { title: title.into(), y_label: y_label.into(), lines, envelope, band, alarms: Vec::new() }
}

fn y_range(p: &Panel) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut take = |v: f64| {
        if v.is_finite() {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    };
    for l in &p.lines {
        l.points.iter().for_each(|&(_, y)| take(y));
    }
    if let Some((_, env)) = &p.envelope {
        env.iter().for_each(|&(_, a, b)| {
            take(a);
            take(b);
        });
    }
    if let Some((b, _)) = &p.band {
        take(*b);
        take(-*b);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    // Scaled before subtracting: hi − lo overflows for values near f64::MAX.
    let (lo, hi) = (lo.max(-1e300), hi.min(1e300));
    let pad = (0.06 * hi - 0.06 * lo).max(1e-6);
    (lo - pad, hi + pad)
}

/// A y tick label with as many decimals as the axis' span needs, and no "-0".
/// A tick label for `y` on an axis spanning `span`: as many decimals as the
/// span needs, the same for every tick.
pub(crate) fn tick(y: f64, span: f64) -> String {
    let digits = ((-span.max(1e-12).log10()).ceil() as i32 + 2).clamp(0, 8) as usize;
    let text = format!("{y:.digits$}");
    if text.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        text.trim_start_matches('-').to_owned()
    } else {
        text
    }
}

// Long on purpose: one panel's chart, axes, shading, series, band, markers
// and legend, in the order plotters draws them; split, the pieces would only
// pass the same chart builder along.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    rec: &Record<'_>,
    p: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (x0, x1) = match (rec.ks.first(), rec.ks.last()) {
        (Some(&a), Some(&b)) if b > a => (a as f64, b as f64),
        (Some(&a), _) => (a as f64, a as f64 + 1.0),
        _ => (0.0, 1.0),
    };
    let (y0, y1) = y_range(p);
    // Values far beyond the axis (which stops at ±1e300) are drawn one span
    // past it: off the chart all the same, at pixels that fit plotters' i32.
    let span = y1 - y0;
    let near = |y: f64| y.clamp(y0 - span, y1 + span);
    // Whole steps: at most one tick per step on a short window.
    let x_ticks = ((x1 - x0) as usize + 1).min(10);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 24.0 * rec.font))
        .margin(12)
        .margin_right(32)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_labels(x_ticks)
        .x_desc("step k")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| tick(*y, y1 - y0))
        .y_desc(p.y_label.as_str())
        .label_style(("sans-serif", 16.0 * rec.font))
        .axis_desc_style(("sans-serif", 18.0 * rec.font))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let grey = RGBColor(200, 200, 200).mix(0.45);
    shade(&mut chart, &rec.dos, (y0, y1, x1), grey, "nothing on some link (DoS, loss, delay)")?;
    shade(&mut chart, &rec.linked, (y0, y1, x1), RGBColor(255, 160, 60).mix(0.18), "attack on links")?;
    if let Some((label, env)) = &p.envelope {
        let mut outline: Vec<(f64, f64)> = env.iter().map(|&(k, lo, _)| (k, near(lo))).collect();
        outline.extend(env.iter().rev().map(|&(k, _, hi)| (k, near(hi))));
        let fill = RGBColor(70, 130, 180).mix(0.25);
        chart
            .draw_series(std::iter::once(Polygon::new(outline, fill.filled())))?
            .label(label.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], fill.filled()));
    }
    if let Some((b, label)) = &p.band {
        // Black, dashed: no follower's colour.
        let ink = BLACK;
        for y in [*b, -*b] {
            let line = DashedLineSeries::new(vec![(x0, near(y)), (x1, near(y))], 8, 5, ink.stroke_width(2));
            let s = chart.draw_series(line)?;
            if y > 0.0 {
                s.label(label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], ink.stroke_width(2)));
            }
        }
    }
    for l in &p.lines {
        let style = l.color.stroke_width(l.width);
        let color = l.color;
        let width = l.width;
        let points: Vec<(f64, f64)> = l.points.iter().map(|&(x, y)| (x, near(y))).collect();
        let s = if points.len() == 1 {
            // One step: a line of one point draws nothing.
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, style.filled())))?
        } else if l.dashed {
            chart.draw_series(DashedLineSeries::new(points, 6, 4, style))?
        } else {
            chart.draw_series(LineSeries::new(points, style))?
        };
        s.label(l.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(width)));
    }
    draw_alarms(&mut chart, &p.alarms, (x0, x1, y0, y1), rec.font)?;
    let purple = RGBColor(120, 0, 160);
    for (k, _) in &rec.marks {
        let x = *k as f64;
        chart.draw_series(DashedLineSeries::new(vec![(x, y0), (x, y1)], 4, 4, purple.stroke_width(1)))?;
    }
    // Labels of markers close together are one, with a count; neighbouring
    // labels alternate between two heights, so none overlaps another.
    for (i, (x, what)) in grouped(&rec.marks, x0, x1).into_iter().enumerate() {
        let y = y1 - (y1 - y0) * if i % 2 == 0 { 0.02 } else { 0.08 };
        let text = Text::new(what, (x, y), ("sans-serif", 14.0 * rec.font).into_font().color(&purple));
        chart.draw_series(std::iter::once(text))?;
    }
    legend_at(&mut chart, legend_corner(p, (x0, x1), (y0, y1)), rec.font)?;
    Ok(())
}

/// The alarms' markers: a small triangle at each step with alarms on the
/// chart's bottom edge, below most of the data; alarms close together
/// share one count label, "(+2)" for two more than the first, as the
/// event markers' labels do.
fn draw_alarms<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    alarms: &[(u64, usize)],
    (x0, x1, y0, y1): (f64, f64, f64, f64),
    font: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    if alarms.is_empty() {
        return Ok(());
    }
    let red = RGBColor(170, 0, 20);
    let y = y0 + (y1 - y0) * 0.025;
    chart
        .draw_series(alarms.iter().map(|&(k, _)| TriangleMarker::new((k as f64, y), 5, red.filled())))?
        .label("alarm (χ²/CUSUM)")
        .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 5, red.filled()));
    // One label per group of nearby alarms, when the group is more than one.
    let each: Vec<(u64, String)> =
        alarms.iter().flat_map(|&(k, n)| std::iter::repeat_n((k, String::new()), n)).collect();
    let style = ("sans-serif", 12.0 * font).into_font().color(&red);
    let labels = grouped(&each, x0, x1).into_iter().filter(|(_, more)| !more.is_empty());
    chart.draw_series(
        labels.map(|(x, more)| Text::new(more.trim_start().to_owned(), (x, y0 + (y1 - y0) * 0.06), style.clone())),
    )?;
    Ok(())
}

/// A chart of f64 against f64.
pub(crate) type Chart2d<'a, DB> =
    ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

/// The legend of a chart, as every figure draws it: upper right, on white.
pub(crate) fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart2d<'a, DB>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    legend_at(chart, SeriesLabelPosition::UpperRight, 1.0)
}

/// The legend at `at`, its font scaled by `font`.
fn legend_at<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart2d<'a, DB>,
    at: SeriesLabelPosition,
    font: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .label_font(("sans-serif", 15.0 * font))
        .position(at)
        .draw()
}

/// A run figure: panels one above the other.
struct RunFigure<'r, 'a> {
    rec: &'r Record<'a>,
    panels: &'r [Panel],
}

impl Paint for RunFigure<'_, '_> {
    fn paint<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let areas = root.split_evenly((self.panels.len(), 1));
        for (area, p) in areas.iter().zip(self.panels) {
            draw_panel(area, self.rec, p)?;
        }
        Ok(root.present()?)
    }
}

/// The figure files of a run folder, by stem.
pub const FIGURES: [&str; 5] = ["fig-tl", "fig-tl-error", "fig-cpl", "fig-cpl-error", "fig-estimates"];

/// Draws every figure of the record into `dir` (SVG, PNG and PDF each, or
/// the formats asked for), each file whole or not at all; returns the files
/// written. The first that cannot be drawn or written ends it.
pub fn draw(
    dir: &Folder,
    rows: &[Row],
    events: &[Event],
    transient: u64,
    opts: &Options,
) -> Result<Vec<PathBuf>, ReportError> {
    register_font();
    let rec = arrange(rows, events, opts);
    if rec.ks.is_empty() {
        return Ok(Vec::new());
    }
    // The band: the bound measured after the transient, over the whole record.
    let m = metrics::compute(rows, transient);
    let band = |b: Option<f64>| b.map(|b| (b, format!("measured bound ±{b:.3} (k ≥ {transient})")));
    let tl_band = band(m.tl.as_ref().and_then(|l| l.max_abs_after));
    let cpl_band = band(m.cpl.max_abs_after);
    let mut figures: Vec<(&str, (u32, u32), Vec<Panel>)> = Vec::new();
    if rec.twin_layer {
        let yt: &dyn Fn(&Row) -> Option<f64> = &|r| r.twin.map(|t| t.yt);
        let et: &dyn Fn(&Row) -> Option<f64> = &|r| r.et();
        let mut tl = panel(&rec, "Twin layer: leader and twins ỹᵢ", "output", yt, true, None);
        tl.alarms = alarm_marks(&rec.alarms, Layer::Tl);
        figures.push(("fig-tl", SIZE, vec![tl]));
        figures.push((
            "fig-tl-error",
            SIZE,
            vec![panel(&rec, "Twin layer: tracking errors ẽᵢ = y₀ − ỹᵢ", "error", et, false, tl_band)],
        ));
    }
    let y: &dyn Fn(&Row) -> Option<f64> = &|r| Some(r.y);
    let e: &dyn Fn(&Row) -> Option<f64> = &|r| Some(r.e());
    let mut cpl = panel(&rec, "Cyber-physical layer: leader and followers yᵢ", "output", y, true, None);
    cpl.alarms = alarm_marks(&rec.alarms, Layer::Cpl);
    figures.push(("fig-cpl", SIZE, vec![cpl]));
    figures.push((
        "fig-cpl-error",
        SIZE,
        vec![panel(&rec, "Cyber-physical layer: tracking errors eᵢ = y₀ − yᵢ", "error", e, false, cpl_band)],
    ));
    let mut est = Vec::new();
    if rec.twin_layer {
        let phit: &dyn Fn(&Row) -> Option<f64> = &|r| r.twin.map(|t| t.phit);
        est.push(panel(&rec, "PPD estimates of the twins, Φᵢ (estimated)", "Φ estimate", phit, false, None));
    }
    let phi: &dyn Fn(&Row) -> Option<f64> = &|r| Some(r.phi);
    est.push(panel(&rec, "PPD estimates of the plants, φᵢ (estimated)", "φ estimate", phi, false, None));
    est.push(attack_panel(&rec, rows));
    figures.push(("fig-estimates", ESTIMATES_SIZE, est));

    let mut written = Vec::new();
    for (stem, size, panels) in &figures {
        let size = &match opts.size {
            Some((w, h)) => ((w * PIXELS_PER_INCH).round() as u32, (h * PIXELS_PER_INCH).round() as u32),
            None => *size,
        };
        let formats: &[&str] = if opts.formats.is_empty() { &FORMATS } else { &opts.formats };
        for ext in formats {
            written.push(save(dir, &format!("{stem}.{ext}"), *size, ext, &RunFigure { rec: &rec, panels })?);
        }
    }
    Ok(written)
}

/// Δχ̂ᵢ (solid) against the true Δχᵢ(k) = χᵢ(k) − χᵢ(k−1) (dashed, same colour).
fn attack_panel(rec: &Record<'_>, all: &[Row]) -> Panel {
    let dchi = |r: &Row| Some(r.dchi_hat);
    let mut p = panel(rec, "Attack increments: estimated Δχᵢ (solid) and true Δχᵢ (dashed)", "Δχ", &dchi, false, None);
    // The true increment needs the row of k − 1, even before the window shown.
    let mut prev: BTreeMap<(FollowerId, u64), f64> = BTreeMap::new();
    for r in all {
        prev.insert((r.id, r.k), r.chi);
    }
    let mut truth = Vec::new();
    for line in &p.lines {
        let Some(id) = line.label.strip_prefix("follower ").and_then(|s| s.parse::<FollowerId>().ok()) else {
            continue;
        };
        let points = rec.by_id[&id]
            .iter()
            .filter_map(|r| Some((r.k as f64, r.chi - *prev.get(&(id, r.k.checked_sub(1)?))?)))
            .collect();
        truth.push(Line { label: format!("true Δχ{id}"), color: line.color, width: 1, dashed: true, points });
    }
    p.lines.extend(truth);
    p
}

#[cfg(test)]
mod tests {
    use twinlayer_core::record::{Event, EventKind};

    /// Guards the shading of attacks on links: each start paired with its
    /// stop, one never stopped shaded to the end, all clipped to the steps shown.
    #[test]
    fn attack_spans_pair_starts_with_stops() {
        let ev = |step, start: bool, attack: &str| Event {
            step,
            kind: if start {
                EventKind::AttackStart { attack: attack.into() }
            } else {
                EventKind::AttackStop { attack: attack.into() }
            },
        };
        let events = [ev(10, true, "a"), ev(20, true, "b"), ev(30, false, "a"), ev(50, true, "a")];
        assert_eq!(super::attack_spans(&events, 0, 100), [(10, 30), (20, 100), (50, 100)]);
        assert_eq!(super::attack_spans(&events, 25, 60), [(25, 30), (25, 60), (50, 60)]);
    }

    use super::*;

    fn paper_record() -> (Vec<Row>, Vec<Event>) {
        let e = twinlayer_core::scenario::embedded("paper").unwrap();
        let s = twinlayer_core::scenario::load(e.name, e.text, &Default::default()).unwrap();
        let out = twinlayer_core::sim::simulate(&s);
        (out.rows, out.events)
    }

    /// Guards the figures of the paper's run: every file is written and not
    /// empty, and each SVG carries its title, axis labels and series labels.
    #[test]
    fn every_figure_with_its_labels() {
        let (rows, mut events) = paper_record();
        events.push(Event { step: 500, kind: EventKind::Killed { member: "agent-2".into(), by: "ctl".into() } });
        let dir = tempfile::tempdir().unwrap();
        let files = draw(&Folder::open(dir.path()).unwrap(), &rows, &events, 200, &Options::default()).unwrap();
        assert_eq!(files.len(), 15, "five figures, as SVG, PNG and PDF");
        for f in &files {
            assert!(std::fs::metadata(f).unwrap().len() > 2000, "{} is nearly empty", f.display());
        }
        let svg = |stem: &str| std::fs::read_to_string(dir.path().join(format!("{stem}.svg"))).unwrap();
        let tl = svg("fig-tl");
        for text in [
            "Twin layer: leader and twins",
            "leader y₀",
            "follower 1",
            "follower 4",
            "nothing on some link (DoS, loss, delay)",
            "step k",
            "kill agent-2",
        ] {
            assert!(tl.contains(text), "fig-tl.svg lacks {text:?}");
        }
        assert!(svg("fig-tl-error").contains("measured bound ±0.493 (k ≥ 200)"));
        assert!(svg("fig-cpl-error").contains("measured bound ±0.586 (k ≥ 200)"));
        let est = svg("fig-estimates");
        for text in ["Φ estimate", "φ estimate", "true Δχ2"] {
            assert!(est.contains(text), "fig-estimates.svg lacks {text:?}");
        }
        let png = std::fs::read(dir.path().join("fig-cpl.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }

    /// Guards the alarms' markers: each alarm (a rising edge; clearings are
    /// not marked) is a marker at its step on its layer's trajectories, several
    /// at one step are one marker counted, the window shown clips them, and
    /// the figures with alarms carry the legend entry and the count label.
    #[test]
    fn alarms_are_marked_at_their_steps() {
        let (rows, mut events) = paper_record();
        let alarm = |step, layer, follower| Event {
            step,
            kind: EventKind::Alarm {
                statistic: twinlayer_core::detect::Statistic::Chi2,
                layer,
                follower,
                link: None,
                value: 30.0,
                threshold: 25.0,
            },
        };
        let cleared = Event {
            step: 310,
            kind: EventKind::AlarmCleared {
                statistic: twinlayer_core::detect::Statistic::Chi2,
                layer: Layer::Tl,
                follower: 1,
                link: None,
            },
        };
        events.extend([alarm(300, Layer::Tl, 1), alarm(300, Layer::Tl, 2), alarm(300, Layer::Tl, 3), cleared]);
        events.extend([alarm(700, Layer::Tl, 1), alarm(500, Layer::Cpl, 4)]);
        let rec = arrange(&rows, &events, &Options::default());
        assert_eq!(alarm_marks(&rec.alarms, Layer::Tl), [(300, 3), (700, 1)]);
        assert_eq!(alarm_marks(&rec.alarms, Layer::Cpl), [(500, 1)]);
        let late = arrange(&rows, &events, &Options { from: Some(400), ..Options::default() });
        assert_eq!(alarm_marks(&late.alarms, Layer::Tl), [(700, 1)]);
        let dir = tempfile::tempdir().unwrap();
        let opts = Options { formats: vec!["svg"], ..Options::default() };
        draw(&Folder::open(dir.path()).unwrap(), &rows, &events, 200, &opts).unwrap();
        let svg = |stem: &str| std::fs::read_to_string(dir.path().join(format!("{stem}.svg"))).unwrap();
        let (tl, cpl) = (svg("fig-tl"), svg("fig-cpl"));
        assert!(tl.contains("alarm (χ²/CUSUM)") && tl.contains("\n(+2)\n"), "fig-tl.svg: the legend, the count");
        assert!(cpl.contains("alarm (χ²/CUSUM)") && !cpl.contains("\n(+"), "fig-cpl.svg: one alarm, no count");
        assert!(!svg("fig-tl-error").contains("alarm (χ²/CUSUM)"), "alarms only on the trajectories");
        let (plain, _) = paper_record();
        let (_, quiet) = paper_record();
        draw(&Folder::open(dir.path()).unwrap(), &plain, &quiet, 200, &opts).unwrap();
        assert!(!svg("fig-tl").contains("alarm (χ²/CUSUM)"), "no alarm, no legend entry");
    }

    /// Guards what a crowded figure highlights (finding: in a ring of 10
    /// with follower 5 attacked, the Δχ panel left follower 5 out): every
    /// attacked follower gets its line; markers close together share a
    /// label with a count; sizes and fonts follow the options.
    #[test]
    fn attacked_followers_are_highlighted() {
        let e = twinlayer_core::scenario::embedded("ring64").unwrap();
        let set = |k: &str, v: &str| (k.to_owned(), v.to_owned());
        let o = twinlayer_core::scenario::Overrides {
            steps: Some(60),
            set: vec![
                set("topology.n", "10"),
                set("topology.pinned", "[1]"),
                set("follower", "[]"),
                set("attack.actuation", "[{ follower = 5, signal = \"0.01*k\" }]"),
            ],
            ..Default::default()
        };
        let s = twinlayer_core::scenario::load(e.name, e.text, &o).unwrap();
        let out = twinlayer_core::sim::simulate(&s);
        let dir = tempfile::tempdir().unwrap();
        let mut events = out.events.clone();
        for k in [30, 31, 32] {
            events.push(Event { step: k, kind: EventKind::Killed { member: format!("agent-{k}"), by: "ctl".into() } });
        }
        let opts = Options { size: Some((3.5, 2.4)), font_size: Some(9.0), formats: vec!["svg"], ..Options::default() };
        draw(&Folder::open(dir.path()).unwrap(), &out.rows, &events, 20, &opts).unwrap();
        let est = std::fs::read_to_string(dir.path().join("fig-estimates.svg")).unwrap();
        assert!(est.contains("follower 5"), "the attacked follower is not drawn");
        let cpl = std::fs::read_to_string(dir.path().join("fig-cpl.svg")).unwrap();
        assert!(cpl.contains("kill agent-30 (+2)") && !cpl.contains("kill agent-31"), "markers not grouped");
        assert!(cpl.contains("width=\"350\"") && cpl.contains("height=\"240\""), "the size in inches");
    }

    /// Guards legibility with many followers: 64 followers are drawn as an
    /// envelope with a few highlighted, not 64 legend entries.
    #[test]
    fn many_followers_become_an_envelope() {
        let e = twinlayer_core::scenario::embedded("ring64").unwrap();
        let o = twinlayer_core::scenario::Overrides { steps: Some(120), ..Default::default() };
        let s = twinlayer_core::scenario::load(e.name, e.text, &o).unwrap();
        let out = twinlayer_core::sim::simulate(&s);
        let dir = tempfile::tempdir().unwrap();
        draw(&Folder::open(dir.path()).unwrap(), &out.rows, &out.events, 200, &Options::default()).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("fig-cpl.svg")).unwrap();
        assert!(svg.contains("followers 1–64 (envelope)"), "no envelope");
        assert_eq!(svg.matches("\nfollower ").count(), HIGHLIGHTED, "highlighted followers");
    }
}
