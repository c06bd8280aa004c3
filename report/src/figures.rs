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
//! Sizes are physical ([`crate::page`]): a figure is its inches on the
//! page, its text and lines in points. With more than [`ALL_UP_TO`]
//! followers a figure shows their envelope and a few of them highlighted
//! (the worst, every attacked one, the lowest ids). The legend goes where it
//! covers no data ([`crate::legend`]); event labels stand in a strip above
//! the axes, their markers thin lines behind the data.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use plotters::coord::Shift;
use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use twinlayer_core::breakdown::Layer;
use twinlayer_core::metrics;
use twinlayer_core::record::{Event, EventKind, Row};
use twinlayer_core::topology::FollowerId;

use crate::ReportError;
use crate::folder::Folder;
use crate::legend::{self, Entry, Swatch};
use crate::page::{LegendAt, Map, Obstacles, Page, Rect, Style};
pub use crate::render::{DrawError, FORMATS};
use crate::render::{Paint, save_all};

/// The followers drawn one by one; with more, the envelope and a few.
pub const ALL_UP_TO: usize = 8;
const HIGHLIGHTED: usize = 4;
/// Up to this many followers drawn, the legend names each; with more, one
/// entry shows their colours (and each attacked one has its own).
const NAMED_UP_TO: usize = 4;
/// A run figure's size in inches: a page's width.
pub const SIZE_IN: (f64, f64) = (7.0, 3.8);
/// The estimates' figure (three panels).
pub const ESTIMATES_IN: (f64, f64) = (7.0, 5.6);

/// What to draw.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// First step shown.
    pub from: Option<u64>,
    /// Last step shown.
    pub to: Option<u64>,
    /// Only these followers (default: all, or the envelope and a few).
    pub followers: Option<Vec<FollowerId>>,
    /// Which files: `svg`, `png`, `pdf`, and `csv` for the data behind
    /// them (default: all four).
    pub formats: Vec<&'static str>,
    /// Size, resolution, type, lines, legend.
    pub style: Style,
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

/// The leader's line: near black, so no axis or frame is taken for it.
const LEADER: RGBColor = RGBColor(20, 20, 20);
/// The frame around each plot: a colour no data uses, so a test finds it.
pub const FRAME: RGBColor = RGBColor(64, 64, 64);
/// Event markers and their labels.
const MARK: RGBColor = RGBColor(120, 0, 160);
/// The detectors' alarms.
const ALARM: RGBColor = RGBColor(170, 0, 20);

/// Whose line it is, for the legend.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Whose {
    Leader,
    /// A follower's estimate or value.
    Follower(FollowerId),
    /// A follower's true attack increment (dashed).
    Truth(FollowerId),
    /// A line named in the legend as it is (a run compared).
    Named(String),
}

pub(crate) struct Line {
    pub(crate) whose: Whose,
    pub(crate) color: RGBColor,
    /// Times the line width.
    pub(crate) width: f64,
    pub(crate) dashed: bool,
    pub(crate) points: Vec<(f64, f64)>,
}

/// A label and, per step k, the least and the greatest value: (k, min, max).
type Envelope = (String, Vec<(f64, f64, f64)>);

pub(crate) struct Panel {
    /// The quantity's name in the figure's data (`y`, `et`, `phi`, …).
    pub(crate) key: &'static str,
    pub(crate) title: String,
    pub(crate) y_label: String,
    pub(crate) lines: Vec<Line>,
    /// min and max over every follower at each step, with its label.
    pub(crate) envelope: Option<Envelope>,
    /// ± this bound, with its label.
    pub(crate) band: Option<(f64, String)>,
    /// The detectors' alarms raised at each step shown: (k, how many).
    pub(crate) alarms: Vec<(u64, usize)>,
}

/// The record, arranged for drawing.
#[derive(Default)]
pub(crate) struct Record<'a> {
    ks: Vec<u64>,
    y0: Vec<(f64, f64)>,
    by_id: BTreeMap<FollowerId, Vec<&'a Row>>,
    dos: Vec<(u64, u64)>,
    /// Steps [on, off) an attack on links acts (false data, replay, delay, loss).
    linked: Vec<(u64, u64)>,
    marks: Vec<(u64, String)>,
    /// Every marker's event in full (merged labels and unlabelled stops
    /// too), for `fig-events.csv`.
    events_table: Vec<(u64, String)>,
    /// The alarms raised (rising edges) at steps shown, with the layer whose detector raised each.
    alarms: Vec<(u64, Layer)>,
    twin_layer: bool,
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
    // (step, label, what the events table says)
    let marked: Vec<(u64, String, String)> = events
        .iter()
        .filter(|e| e.step >= from && e.step <= to)
        .filter_map(|e| {
            let (what, said) = match &e.kind {
                EventKind::Killed { member, .. } => (format!("kill {member}"), None),
                EventKind::Respawned { member, .. } => (format!("respawn {member}"), None),
                EventKind::Changed { change, .. } => (short_change(change)?, None),
                // An attack on links, from the file or live: "fdi 0->1" where it
                // starts; where it stops a marker without a label (its shading ends there).
                EventKind::AttackStart { attack } => (short_attack(attack), None),
                EventKind::AttackStop { attack } => (String::new(), Some(format!("{} stops", short_attack(attack)))),
                _ => return None,
            };
            let said = said.unwrap_or_else(|| what.clone());
            Some((e.step, what, said))
        })
        .collect();
    let marks = marked.iter().map(|(k, what, _)| (*k, what.clone())).collect();
    let events_table = marked.into_iter().map(|(k, _, said)| (k, said)).collect();
    let alarms = events
        .iter()
        .filter(|e| e.step >= from && e.step <= to)
        .filter_map(|e| match &e.kind {
            EventKind::Alarm { layer, .. } => Some((e.step, *layer)),
            _ => None,
        })
        .collect();
    let twin_layer = shown.first().is_some_and(|r| r.twin.is_some());
    let attacked = by_id.iter().filter(|(_, rows)| rows.iter().any(|r| r.chi != 0.0)).map(|(id, _)| *id).collect();
    Record { ks, y0, by_id, dos, linked, marks, events_table, alarms, twin_layer, attacked }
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
        lines.push(Line { whose: Whose::Leader, color: LEADER, width: 1.5, dashed: false, points: rec.y0.clone() });
    }
    for id in &shown {
        // A follower's colour follows its id, so it is the same in every panel.
        let n = (*id as usize).saturating_sub(1);
        let points = rec.by_id[id].iter().filter_map(|r| value(r).map(|v| (r.k as f64, v))).collect();
        // An attacked follower's line stands out.
        let width = if rec.singled_out(*id) { 1.6 } else { 1.0 };
        lines.push(Line { whose: Whose::Follower(*id), color: COLORS[n % COLORS.len()], width, dashed: false, points });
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
    Panel { key: "value", title: title.into(), y_label: y_label.into(), lines, envelope, band, alarms: Vec::new() }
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
    let (lo, hi) = (lo.clamp(-1e300, 1e300), hi.clamp(-1e300, 1e300));
    // A constant series gets a span of its own size (an absolute pad
    // vanishes beside 1e10).
    let pad = (0.06 * hi - 0.06 * lo).max(1e-6 * hi.abs().max(lo.abs()).max(1.0));
    (lo - pad, hi + pad)
}

/// A tick label for `y` on an axis whose ticks are `step` apart: as many
/// decimals as the step's first digit needs (0.2 → one, 0.05 → two), the
/// same for every tick, and no "-0".
pub(crate) fn tick(y: f64, step: f64) -> String {
    let step = step.abs().max(1e-300);
    let big = y.abs().max(step);
    // Far from 1 (a value near breaking down), in powers of ten: 1.5e308.
    if !(1e-4..1e6).contains(&big) {
        if y == 0.0 {
            return "0".into();
        }
        let digits = ((big / step).log10().ceil() as i32).clamp(0, 6) as usize;
        return format!("{y:.digits$e}");
    }
    let digits = ((-step.log10()).ceil() as i32).clamp(0, 8) as usize;
    let text = format!("{y:.digits$}");
    if text.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        text.trim_start_matches('-').to_owned()
    } else {
        text
    }
}

/// A chart of f64 against f64.
pub(crate) type Chart2d<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Text sizes relative to the font size: titles, event and alarm labels.
const TITLE: f64 = 1.1;
const SMALL: f64 = 0.85;
/// Rows of event labels above the axes; labels that fit in none are merged
/// into the one before ("kill agent-2 (+1)").
const LABEL_ROWS: usize = 3;
/// The least height a plot may have, in font sizes: below it a figure is
/// refused (after dropping its panels' titles).
const MIN_PLOT_H: f64 = 2.0;
/// The least width of a plot, in font sizes.
const MIN_PLOT_W: f64 = 8.0;

/// Shading colours: where nothing was received on some link, where an
/// attack on links acts; the envelope of many followers.
fn dos_shade() -> RGBAColor {
    RGBColor(200, 200, 200).mix(0.45)
}
fn link_shade() -> RGBAColor {
    RGBColor(255, 160, 60).mix(0.18)
}
fn envelope_fill() -> RGBAColor {
    RGBColor(70, 130, 180).mix(0.25)
}

/// "followers 1–6", "followers 1, 3", "12 followers".
fn followers_label(ids: &[FollowerId]) -> String {
    match ids {
        [] => String::new(),
        [one] => format!("follower {one}"),
        [first, .., last] if (*last - *first) as usize + 1 == ids.len() => format!("followers {first}–{last}"),
        _ if ids.len() <= 4 => {
            format!("followers {}", ids.iter().map(ToString::to_string).collect::<Vec<_>>().join(", "))
        }
        _ => format!("{} followers", ids.len()),
    }
}

/// The legend of a run figure: the leader; the followers drawn, each by
/// name up to [`NAMED_UP_TO`], else (or `compact`) one entry of their
/// colours — and then each attacked one by name, but for `compact`: its
/// line is wider —; the true increments; envelope, band, shading, alarms.
fn entries(rec: &Record<'_>, panels: &[Panel], compact: bool) -> Vec<Entry> {
    let lines = || panels.iter().flat_map(|p| p.lines.iter());
    let line = |label: String, color: RGBColor, width: f64, dashed: bool| Entry {
        label,
        swatch: Swatch::Line { color, width, dashed },
    };
    let mut out = Vec::new();
    if lines().any(|l| l.whose == Whose::Leader) {
        out.push(line("leader y₀".into(), LEADER, 1.5, false));
    }
    let mut drawn: Vec<(FollowerId, RGBColor)> = lines()
        .filter_map(|l| match l.whose {
            Whose::Follower(id) => Some((id, l.color)),
            _ => None,
        })
        .collect();
    drawn.sort_by_key(|d| d.0);
    drawn.dedup_by_key(|d| d.0);
    let attacked = |id: &FollowerId| rec.singled_out(*id);
    if compact && drawn.len() > 1 {
        let ids: Vec<FollowerId> = drawn.iter().map(|d| d.0).collect();
        out.push(Entry { label: followers_label(&ids), swatch: Swatch::Strip(drawn.iter().map(|d| d.1).collect()) });
    } else if drawn.len() <= NAMED_UP_TO {
        for (id, color) in &drawn {
            let width = if attacked(id) { 1.6 } else { 1.0 };
            out.push(line(format!("follower {id}"), *color, width, false));
        }
    } else {
        let plain: Vec<&(FollowerId, RGBColor)> = drawn.iter().filter(|d| !attacked(&d.0)).collect();
        if !plain.is_empty() {
            let ids: Vec<FollowerId> = plain.iter().map(|d| d.0).collect();
            out.push(Entry {
                label: followers_label(&ids),
                swatch: Swatch::Strip(plain.iter().map(|d| d.1).collect()),
            });
        }
        for (id, color) in drawn.iter().filter(|d| attacked(&d.0)) {
            out.push(line(format!("follower {id} (attacked)"), *color, 1.6, false));
        }
    }
    for l in lines() {
        if let Whose::Named(name) = &l.whose {
            out.push(line(name.clone(), l.color, l.width, l.dashed));
        }
    }
    if lines().any(|l| matches!(l.whose, Whose::Truth(_))) {
        out.push(line("true Δχᵢ (dashed)".into(), RGBColor(90, 90, 90), 0.8, true));
    }
    if let Some((label, _)) = panels.iter().find_map(|p| p.envelope.as_ref()) {
        out.push(Entry { label: label.clone(), swatch: Swatch::Fill(envelope_fill()) });
    }
    if let Some((_, label)) = panels.iter().find_map(|p| p.band.as_ref()) {
        out.push(line(label.clone(), LEADER, 1.0, true));
    }
    if !rec.dos.is_empty() {
        out.push(Entry { label: "no data (DoS, loss, delay)".into(), swatch: Swatch::Fill(dos_shade()) });
    }
    if !rec.linked.is_empty() {
        out.push(Entry { label: "attack on links".into(), swatch: Swatch::Fill(link_shade()) });
    }
    if panels.iter().any(|p| !p.alarms.is_empty()) {
        out.push(Entry { label: "alarm (χ²/CUSUM)".into(), swatch: Swatch::Marker(ALARM) });
    }
    out
}

/// Labels at x positions (units) placed in rows so none overlaps another:
/// each in the first row where it fits between the plot's edges, else
/// merged into the label before it with a count. Returns (x, row, text).
fn rows_of_labels(
    page: &Page,
    labels: &[(f64, String)],
    (left, right): (i32, i32),
    rows: usize,
) -> Vec<(i32, usize, String)> {
    // (x, first text, how many more)
    let mut groups: Vec<(f64, String, usize)> = labels.iter().map(|(x, t)| (*x, t.clone(), 0)).collect();
    let text = |g: &(f64, String, usize)| if g.2 == 0 { g.1.clone() } else { format!("{} (+{})", g.1, g.2) };
    let sep = page.pt(3.0);
    'again: loop {
        let mut ends: Vec<i32> = vec![i32::MIN; rows];
        let mut placed = Vec::with_capacity(groups.len());
        for (i, g) in groups.iter().enumerate() {
            let t = text(g);
            let w = page.text_size(&t, SMALL).0;
            // Just right of its marker, or ending at the plot's right edge.
            let x = (g.0.round() as i32).saturating_add(page.pt(1.5)).min(right - w).max(left);
            match (0..rows).find(|&r| ends[r] + sep <= x) {
                Some(r) => {
                    ends[r] = x + w;
                    placed.push((x, r, t));
                }
                None if i > 0 => {
                    let (_, _, more) = groups.remove(i);
                    groups[i - 1].2 += 1 + more;
                    continue 'again;
                }
                None => placed.push((x, 0, t)),
            }
        }
        return placed;
    }
}

/// A run figure laid out on its page, in units.
struct Layout {
    m: i32,
    y_axis_w: i32,
    right: i32,
    x_axis_h: i32,
    /// The panels' titles with their size (none when they do not fit).
    titles: Option<Vec<(String, f64)>>,
    title_h: i32,
    /// The event labels above the first panel: (x, row, text).
    labels: Vec<(i32, usize, String)>,
    strip_h: i32,
    plot_h: i32,
    gap: i32,
    below: Option<legend::Shape>,
    x: (f64, f64),
    x_ticks: usize,
}

impl Layout {
    /// Panel `i`'s plotting area.
    fn plot(&self, page: &Page, i: usize) -> Rect {
        let first = self.m + self.title_h + self.strip_h + self.gap / 2;
        let top = first + i as i32 * (self.plot_h + self.gap + self.title_h);
        Rect { x0: self.m + self.y_axis_w, y0: top, x1: page.size.0 as i32 - self.right, y1: top + self.plot_h }
    }

    /// Panel `i`'s mapping of data to units.
    fn map(&self, page: &Page, i: usize, p: &Panel) -> Map {
        Map { plot: self.plot(page, i), x: self.x, y: y_range(p) }
    }
}

/// The x range shown.
fn x_range(rec: &Record<'_>) -> (f64, f64) {
    match (rec.ks.first(), rec.ks.last()) {
        (Some(&a), Some(&b)) if b > a => (a as f64, b as f64),
        (Some(&a), _) => (a as f64, a as f64 + 1.0),
        _ => (0.0, 1.0),
    }
}

/// The frame around a plot: a closed line (a rectangle's outline would
/// not take the stroke's width in SVG).
pub(crate) fn frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    plot: &Rect,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let Rect { x0, y0, x1, y1 } = *plot;
    let outline = vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)];
    root.draw(&PathElement::new(outline, FRAME.stroke_width(page.stroke(0.8))))
}

/// How many y ticks to ask plotters for on a plot `h` units high: the most
/// whose labels have room (a line and a half of text apart), else the
/// fewest that make two ticks (their labels thinned by [`y_ticks`]).
pub(crate) fn y_tick_count(page: &Page, h: i32, range: (f64, f64)) -> usize {
    let room = ((f64::from(h) / (1.5 * f64::from(page.line_height(1.0)))) as usize).clamp(2, 8);
    if !tickable(range) {
        return room;
    }
    let axis: RangedCoordf64 = (range.0..range.1).into();
    let count = |n: usize| axis.key_points(n).len();
    (2..=8).rev().find(|&n| count(n) <= room && count(n) >= 2).or_else(|| (2..=8).find(|&n| count(n) >= 2)).unwrap_or(2)
}

/// The y ticks' labels of a plot over `range` with `n` asked for: at
/// plotters' key points (where its grid lines are), every label that has
/// room.
pub(crate) fn y_ticks<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    map: &Map,
    n: usize,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    if !tickable(map.y) {
        return Ok(());
    }
    let axis: RangedCoordf64 = (map.y.0..map.y.1).into();
    let step = tick_step(map.y, n);
    let mut at: Vec<(f64, String)> =
        axis.key_points(n).into_iter().map(|y| (map.at((map.x.0, y)).1, tick(y, step))).collect();
    // From the bottom up, as the axis reads.
    at.sort_by(|a, b| b.0.total_cmp(&a.0));
    crate::chart::ticks(root, page, &map.plot, crate::chart::Side::Left, &at)
}

/// Whether plotters can place ticks on `range`: finite, and not empty.
fn tickable(range: (f64, f64)) -> bool {
    range.0.is_finite() && range.1.is_finite() && range.1 > range.0
}

/// The y tick labels an axis of `range` may have (at most eight, so the
/// widest any number of them has).
pub(crate) fn y_tick_labels(range: (f64, f64)) -> Vec<String> {
    if !tickable(range) {
        return Vec::new();
    }
    let step = tick_step(range, 8);
    let axis: RangedCoordf64 = (range.0..range.1).into();
    axis.key_points(8).into_iter().map(|y| tick(y, step)).collect()
}

/// The distance between the ticks plotters places on `range` when asked
/// for `n` (the span when it places fewer than two).
pub(crate) fn tick_step(range: (f64, f64), n: usize) -> f64 {
    if !tickable(range) {
        return 1.0;
    }
    let axis: RangedCoordf64 = (range.0..range.1).into();
    match axis.key_points(n).as_slice() {
        [a, b, ..] => b - a,
        _ => range.1 - range.0,
    }
}

/// Lays the figure out with the legend below (or none), or says how many
/// units it is short.
fn layout(
    page: &Page,
    rec: &Record<'_>,
    panels: &[Panel],
    legend_below: Option<&[Entry]>,
) -> Result<Layout, (i32, i32)> {
    let (w, h) = (page.size.0 as i32, page.size.1 as i32);
    let n = panels.len() as i32;
    let m = page.pt(4.0);
    let lh = page.line_height(1.0);
    let label_dist = 2 * page.pt(2.5);
    let widest_y =
        panels.iter().flat_map(|p| y_tick_labels(y_range(p))).map(|t| page.text_size(&t, 1.0).0).max().unwrap_or(0);
    let y_axis_w = lh + page.pt(3.0) + widest_y + label_dist;
    let x = x_range(rec);
    let x_label_w = [x.0, x.1].iter().map(|v| page.text_size(&format!("{v:.0}"), 1.0).0).max().unwrap_or(0);
    let right = page.pt(6.0).max(x_label_w / 2 + page.pt(1.0));
    let x_axis_h = label_dist + lh + page.pt(2.0) + lh;
    let plot_w = w - m - y_axis_w - right;
    let min_w = page.pt(MIN_PLOT_W * page.style.font_size);
    // Whole steps: at most one tick per step on a short window.
    let x_ticks = ((plot_w / (x_label_w + 2 * lh).max(1)) as usize).clamp(2, 10).min((x.1 - x.0) as usize + 1);
    let plot_x = (m + y_axis_w, w - right);
    let labelled: Vec<(u64, String)> = rec.marks.iter().filter(|m| !m.1.is_empty()).cloned().collect();
    let marks: Vec<(f64, String)> = grouped(&labelled, x.0, x.1)
        .into_iter()
        .map(|(k, t)| (f64::from(plot_x.0) + (k - x.0) / (x.1 - x.0) * f64::from(plot_w), t))
        .collect();
    let labels = rows_of_labels(page, &marks, plot_x, LABEL_ROWS);
    let strip_h = labels.iter().map(|l| l.1 + 1).max().unwrap_or(0) as i32 * page.line_height(SMALL);
    let below = legend_below.and_then(|e| legend::below(page, e, w - 2 * m));
    let legend_h = below.as_ref().map_or(0, |s| s.h + page.pt(4.0));
    // Room for half a tick label above each plot and below it (the
    // x axis' own room is below the last).
    let pad = lh / 2;
    let title_h = page.line_height(TITLE) + page.pt(2.0);
    let fixed = 2 * m + strip_h + pad + (n - 1) * 2 * pad + x_axis_h + legend_h;
    let min_h = page.pt(MIN_PLOT_H * page.style.font_size);
    let with_titles = (h - fixed - n * title_h) / n;
    let (titles, title_h, plot_h) = if with_titles >= min_h {
        (
            Some(panels.iter().map(|p| crate::text::fit(page, &p.title, TITLE, 0.8, w - 2 * m)).collect()),
            title_h,
            with_titles,
        )
    } else {
        (None, 0, (h - fixed) / n)
    };
    let gap = 2 * pad;
    if plot_h < min_h || plot_w < min_w {
        return Err(((min_w - plot_w).max(0), ((min_h - plot_h) * n).max(0)));
    }
    Ok(Layout { m, y_axis_w, right, x_axis_h, titles, title_h, labels, strip_h, plot_h, gap, below, x, x_ticks })
}

/// What a legend inside panel `p` must not cover: its lines, envelope,
/// band and alarms.
fn obstacles(page: &Page, p: &Panel, map: &Map) -> Obstacles {
    let (y0, y1) = map.y;
    let span = y1 - y0;
    let near = |y: f64| y.clamp(y0 - span, y1 + span);
    let mut o = Obstacles::default();
    for l in &p.lines {
        o.line(map, l.points.iter().filter(|p| p.1.is_finite()).map(|&(x, y)| (x, near(y))));
    }
    if let Some((_, env)) = &p.envelope {
        o.line(map, env.iter().map(|&(k, lo, _)| (k, near(lo))));
        o.line(map, env.iter().map(|&(k, _, hi)| (k, near(hi))));
        // Its inside too: a box within the band is over data.
        for &(k, lo, hi) in env {
            o.line(map, [(k, near(lo)), (k, near(hi))]);
        }
    }
    if let Some((b, _)) = &p.band {
        for y in [*b, -*b] {
            o.line(map, [(map.x.0, near(y)), (map.x.1, near(y))]);
        }
    }
    o.rects.extend(alarm_marks_placed(page, p, map).into_iter().map(|a| a.0));
    o
}

/// An alarm's mark in units: a triangle at its step on the plot's bottom
/// edge, or the count of a group of them above the triangles.
enum AlarmMark {
    Triangle((i32, i32)),
    Count((i32, i32), String),
}

/// The alarms' marks of panel `p` with what each covers.
fn alarm_marks_placed(page: &Page, p: &Panel, map: &Map) -> Vec<(Rect, AlarmMark)> {
    let size = page.pt(2.5);
    let y = map.plot.y1 - page.pt(4.0);
    let each: Vec<(u64, String)> =
        p.alarms.iter().flat_map(|&(k, n)| std::iter::repeat_n((k, String::new()), n)).collect();
    let counted: Vec<(f64, String)> = grouped(&each, map.x.0, map.x.1)
        .into_iter()
        .filter(|(_, more)| !more.is_empty())
        .map(|(k, more)| (map.at((k, 0.0)).0, more.trim_start().to_owned()))
        .collect();
    let label_y = y - size - page.line_height(SMALL);
    let mut out: Vec<(Rect, AlarmMark)> = p
        .alarms
        .iter()
        .map(|&(k, _)| {
            let x = map.at((k as f64, 0.0)).0.round() as i32;
            (Rect::at(x - size, y - size, 2 * size, 2 * size), AlarmMark::Triangle((x, y)))
        })
        .collect();
    for (x, _, t) in rows_of_labels(page, &counted, (map.plot.x0, map.plot.x1), 1) {
        let (tw, th) = page.text_size(&t, SMALL);
        out.push((Rect::at(x, label_y, tw, th), AlarmMark::Count((x, label_y), t)));
    }
    out
}

/// Where the legend goes: inside a panel where it covers nothing (the
/// first panel that has such a place), inside where it covers least
/// (`--legend inside`), or below the axes.
enum Placement {
    None,
    Inside(legend::Shape, Rect),
    Below(legend::Shape),
}

/// A run figure: panels one above the other, sharing the step axis.
pub(crate) struct RunFigure<'r, 'a> {
    pub(crate) rec: &'r Record<'a>,
    pub(crate) panels: &'r [Panel],
}

impl Record<'_> {
    /// Whether follower `id`'s line stands out as attacked: it is, and not
    /// every follower shown is (the paper attacks all four).
    fn singled_out(&self, id: FollowerId) -> bool {
        self.attacked.contains(&id) && self.attacked.len() < self.by_id.len()
    }

    /// A record of no rows over steps `ks` (for lines that are no run's own).
    pub(crate) fn steps(ks: Vec<u64>) -> Self {
        Self { ks, ..Self::default() }
    }
}

impl RunFigure<'_, '_> {
    /// The layout and where the legend goes on `page`.
    fn arrange(&self, page: &Page, entries: &[Entry]) -> Result<(Layout, Placement), DrawError> {
        let too_small = |missing| DrawError::too_small(page, missing);
        let style = page.style.legend;
        if entries.is_empty() || style == LegendAt::Off {
            return Ok((layout(page, self.rec, self.panels, None).map_err(too_small)?, Placement::None));
        }
        if matches!(style, LegendAt::Auto | LegendAt::Inside) {
            let lay = layout(page, self.rec, self.panels, None).map_err(too_small)?;
            let shape = legend::column(page, entries);
            let maps: Vec<(Map, Obstacles)> = (0..self.panels.len())
                .map(|i| {
                    let map = lay.map(page, i, &self.panels[i]);
                    let o = obstacles(page, &self.panels[i], &map);
                    (map, o)
                })
                .collect();
            for (map, o) in &maps {
                if let Some(at) = legend::inside(page, &shape, &map.plot, o, false) {
                    return Ok((lay, Placement::Inside(shape, at)));
                }
            }
            if style == LegendAt::Inside {
                let best = maps
                    .iter()
                    .enumerate()
                    .filter_map(|(i, (map, o))| {
                        legend::inside(page, &shape, &map.plot, o, true).map(|at| (o.hits(&at), i, at))
                    })
                    .min_by_key(|b| (b.0, b.1));
                if let Some((_, _, at)) = best {
                    return Ok((lay, Placement::Inside(shape, at)));
                }
            }
        }
        let lay = layout(page, self.rec, self.panels, Some(entries)).map_err(too_small)?;
        let placement = lay.below.clone().map_or(Placement::None, Placement::Below);
        Ok((lay, placement))
    }

    /// The legend's entries and where they go: by name, or (when that does
    /// not fit, or takes more than a third of the page below the axes) with
    /// the followers as one entry of their colours.
    fn legend(&self, page: &Page) -> Result<(Vec<Entry>, Layout, Placement), DrawError> {
        let named = entries(self.rec, self.panels, false);
        let compact = entries(self.rec, self.panels, true);
        let first = self.arrange(page, &named);
        let roomy = |(lay, placed): &(Layout, Placement)| match placed {
            Placement::Below(_) => lay.below.as_ref().is_none_or(|s| s.h * 3 <= page.size.1 as i32),
            _ => true,
        };
        match first {
            Ok(done) if roomy(&done) || compact.len() == named.len() => Ok((named, done.0, done.1)),
            first => match (self.arrange(page, &compact), first) {
                (Ok(done), _) => Ok((compact, done.0, done.1)),
                (Err(_), Ok(done)) => Ok((named, done.0, done.1)),
                (Err(e), Err(_)) => Err(e),
            },
        }
    }
}

impl Paint for RunFigure<'_, '_> {
    fn paint<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>, page: &Page) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static,
    {
        let (entries, lay, placement) = self.legend(page)?;
        root.fill(&WHITE)?;
        let last = self.panels.len() - 1;
        for (i, p) in self.panels.iter().enumerate() {
            let plot = lay.plot(page, i);
            if let Some(titles) = &lay.titles {
                let (t, rel) = &titles[i];
                let above = lay.title_h + if i == 0 { lay.strip_h + lay.gap / 2 } else { 0 };
                let at = (page.size.0 as i32 / 2, plot.y0 - above);
                crate::text::draw(&root, page, t, at, *rel, &BLACK, Pos::new(HPos::Center, VPos::Top), false)?;
            }
            draw_panel(&root, page, self.rec, p, &lay, i, i == last)?;
        }
        // The event labels, above the first panel, each by its marker.
        let first = lay.plot(page, 0);
        let font = page.font(SMALL).color(&MARK).pos(Pos::new(HPos::Left, VPos::Top));
        for (x, row, t) in &lay.labels {
            let y = first.y0 - lay.gap / 2 - lay.strip_h + *row as i32 * page.line_height(SMALL);
            root.draw(&Text::new(t.clone(), (*x, y), font.clone()))?;
        }
        match placement {
            Placement::None => {}
            Placement::Inside(shape, at) => legend::draw(&root, page, &entries, &shape, &at)?,
            Placement::Below(shape) => {
                let plot = lay.plot(page, last);
                let y = plot.y1 + lay.x_axis_h + page.pt(4.0);
                let at = Rect::at(lay.m, y, shape.w, shape.h);
                legend::draw(&root, page, &entries, &shape, &at)?;
            }
        }
        Ok(root.present()?)
    }
}

// Long on purpose: one panel's chart, axes, shading, markers, series, band
// and alarms, in the order they are drawn (back to front); split, the
// pieces would only pass the same chart along.
fn draw_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    rec: &Record<'_>,
    p: &Panel,
    lay: &Layout,
    i: usize,
    last: bool,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let map = lay.map(page, i, p);
    let plot = map.plot;
    let ((x0, x1), (y0, y1)) = (map.x, map.y);
    // Values far beyond the axis (which stops at ±1e300) are drawn one span
    // past it: off the chart all the same, at pixels that fit plotters' i32.
    let span = y1 - y0;
    let near = |y: f64| y.clamp(y0 - span, y1 + span);
    let x_area = if last { lay.x_axis_h } else { 0 };
    let area = root.clone().shrink((lay.m, plot.y0), ((plot.x1 - lay.m) as u32, (plot.h() + x_area) as u32));
    let mut chart = ChartBuilder::on(&area)
        .y_label_area_size(lay.y_axis_w)
        .x_label_area_size(x_area)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let y_ticks_n = y_tick_count(page, plot.h(), (y0, y1));
    let grid = page.stroke(0.5);
    let (x_fmt, y_fmt) = (|x: &f64| format!("{x:.0}"), |_: &f64| String::new());
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(lay.x_ticks)
        .y_labels(y_ticks_n)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style(page.font(1.0))
        .set_all_tick_mark_size(page.pt(2.5))
        .max_light_lines(0)
        .bold_line_style(RGBColor(228, 228, 228).stroke_width(grid))
        .axis_style(FRAME.stroke_width(page.stroke(0.8)));
    mesh.draw()?;
    y_ticks(root, page, &map, y_ticks_n)?;
    let (centre, ink) = ((plot.y0 + plot.y1) / 2, &BLACK);
    let (label, rel) = crate::text::fit(page, &p.y_label, 1.0, 0.8, plot.h());
    crate::text::draw(root, page, &label, (lay.m, centre), rel, ink, Pos::new(HPos::Center, VPos::Top), true)?;
    if last {
        let at = ((plot.x0 + plot.x1) / 2, plot.y1 + lay.x_axis_h);
        crate::text::draw(root, page, "step k", at, 1.0, ink, Pos::new(HPos::Center, VPos::Bottom), false)?;
    }
    for (spans, color) in [(&rec.dos, dos_shade()), (&rec.linked, link_shade())] {
        chart.draw_series(
            spans
                .iter()
                .map(|&(on, off)| Rectangle::new([(on as f64, y0), ((off as f64).min(x1), y1)], color.filled())),
        )?;
    }
    // Markers behind the data, thinner than it.
    for (k, _) in &rec.marks {
        let x = *k as f64;
        let style = MARK.mix(0.6).stroke_width(page.stroke(0.5));
        chart.draw_series(DashedLineSeries::new(vec![(x, y0), (x, y1)], page.len(2.0), page.len(2.0), style))?;
    }
    if let Some((_, env)) = &p.envelope {
        let mut outline: Vec<(f64, f64)> = env.iter().map(|&(k, lo, _)| (k, near(lo))).collect();
        outline.extend(env.iter().rev().map(|&(k, _, hi)| (k, near(hi))));
        chart.draw_series(std::iter::once(Polygon::new(outline, envelope_fill().filled())))?;
    }
    if let Some((b, _)) = &p.band {
        for y in [*b, -*b] {
            let style = LEADER.stroke_width(page.stroke(1.0));
            chart.draw_series(DashedLineSeries::new(
                vec![(x0, near(y)), (x1, near(y))],
                page.len(4.0),
                page.len(2.5),
                style,
            ))?;
        }
    }
    for l in &p.lines {
        let style = l.color.stroke_width(page.stroke(l.width));
        // A value that is no number is not drawn (nor counted by the legend's place).
        let points: Vec<(f64, f64)> = l.points.iter().filter(|p| p.1.is_finite()).map(|&(x, y)| (x, near(y))).collect();
        if points.len() == 1 {
            // One step: a line of one point draws nothing.
            chart.draw_series(points.iter().map(|&p| Circle::new(p, page.len(1.5), style.filled())))?;
        } else if page.raster && !l.dashed && style.stroke_width > 1 {
            // On pixels a wide line's joins are mitred without a limit on
            // their inner side: a sharp turn spikes far off. Segments have no joins.
            chart.draw_series(points.windows(2).map(|w| PathElement::new(vec![w[0], w[1]], style)))?;
        } else if l.dashed {
            chart.draw_series(DashedLineSeries::new(points, page.len(3.0), page.len(2.0), style))?;
        } else {
            chart.draw_series(LineSeries::new(points, style))?;
        }
    }
    frame(root, page, &plot)?;
    let font = page.font(SMALL).color(&ALARM).pos(Pos::new(HPos::Left, VPos::Top));
    for (_, mark) in alarm_marks_placed(page, p, &map) {
        match mark {
            AlarmMark::Triangle(centre) => root.draw(&TriangleMarker::new(centre, page.pt(2.5), ALARM.filled()))?,
            AlarmMark::Count(at, t) => root.draw(&Text::new(t, at, font.clone()))?,
        }
    }
    Ok(())
}

/// The events marked on a run's figures, in full.
pub const EVENTS_CSV: &str = "fig-events.csv";

/// The figure files of a run folder, by stem.
pub const FIGURES: [&str; 5] = ["fig-tl", "fig-tl-error", "fig-cpl", "fig-cpl-error", "fig-estimates"];

/// `p` with its quantity named `key` in the figure's data.
fn keyed(key: &'static str, p: Panel) -> Panel {
    Panel { key, ..p }
}

/// The data behind a figure, pgfplots-friendly: a row per step shown, a
/// column per line drawn (`y0`, `{key}_{id}`, the true increments
/// `dchi_{id}`, a compared run's label), an envelope's `{key}_min` and
/// `{key}_max`, a band's `{key}_bound`, then `dos` and `attack_on_links`
/// (1 where shaded) and `alarms` (how many were raised at the step);
/// `nan` where a line has no value.
pub(crate) fn data_csv(rec: &Record<'_>, panels: &[Panel]) -> String {
    let mut names: Vec<String> = vec!["k".into()];
    let mut columns: Vec<BTreeMap<u64, f64>> = Vec::new();
    let mut add = |name: String, points: BTreeMap<u64, f64>, names: &mut Vec<String>| {
        if !names.contains(&name) {
            names.push(name);
            columns.push(points);
        }
    };
    let points = |ps: &[(f64, f64)]| ps.iter().map(|&(k, v)| (k as u64, v)).collect::<BTreeMap<u64, f64>>();
    for p in panels {
        for l in &p.lines {
            let name = match &l.whose {
                Whose::Leader => "y0".to_owned(),
                Whose::Follower(id) => format!("{}_{id}", p.key),
                Whose::Truth(id) => format!("dchi_{id}"),
                Whose::Named(label) => {
                    let flat: String = label.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect();
                    // Never one of the other columns, nor a compared run's twice.
                    let base = format!("run_{flat}");
                    let mut name = base.clone();
                    let mut n = 1;
                    while names.contains(&name) {
                        n += 1;
                        name = format!("{base}_{n}");
                    }
                    name
                }
            };
            add(name, points(&l.points), &mut names);
        }
        if let Some((_, env)) = &p.envelope {
            add(format!("{}_min", p.key), env.iter().map(|&(k, lo, _)| (k as u64, lo)).collect(), &mut names);
            add(format!("{}_max", p.key), env.iter().map(|&(k, _, hi)| (k as u64, hi)).collect(), &mut names);
        }
        if let Some((b, _)) = &p.band {
            add(format!("{}_bound", p.key), rec.ks.iter().map(|&k| (k, *b)).collect(), &mut names);
        }
    }
    let within = |spans: &[(u64, u64)], k: u64| u8::from(spans.iter().any(|&(on, off)| k >= on && k < off));
    let alarms: BTreeMap<u64, usize> = panels.iter().flat_map(|p| p.alarms.iter().copied()).collect();
    names.extend(["dos", "attack_on_links", "alarms"].map(String::from));
    let mut out = names.join(",");
    out.push('\n');
    for &k in &rec.ks {
        let mut row = vec![k.to_string()];
        row.extend(columns.iter().map(|c| c.get(&k).map_or("nan".to_owned(), |v| format!("{v}"))));
        row.push(within(&rec.dos, k).to_string());
        row.push(within(&rec.linked, k).to_string());
        row.push(alarms.get(&k).copied().unwrap_or(0).to_string());
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// The events marked on the figures, each in full (those a label merged
/// too): `k,event`.
fn events_csv(rec: &Record<'_>) -> String {
    let mut out = String::from("k,event\n");
    for (k, what) in &rec.events_table {
        let _ = writeln!(out, "{k},{}", crate::sweep::field(what));
    }
    out
}

/// A figure's stem, default size and panels.
type Planned<'r> = (&'static str, (f64, f64), Vec<Panel>);

/// The figures of `rec` (drawn from `rows`; the band after `transient`).
fn plan<'r>(rec: &Record<'r>, rows: &'r [Row], transient: u64) -> Vec<Planned<'r>> {
    // The band: the bound measured after the transient, over the whole record.
    let m = metrics::compute(rows, transient);
    let band = |b: Option<f64>| b.map(|b| (b, format!("measured bound ±{b:.3} (k ≥ {transient})")));
    let tl_band = band(m.tl.as_ref().and_then(|l| l.max_abs_after));
    let cpl_band = band(m.cpl.max_abs_after);
    let mut figures: Vec<Planned<'r>> = Vec::new();
    if rec.twin_layer {
        let yt: &dyn Fn(&Row) -> Option<f64> = &|r| r.twin.map(|t| t.yt);
        let et: &dyn Fn(&Row) -> Option<f64> = &|r| r.et();
        let mut tl = keyed("yt", panel(rec, "Twin layer: leader and twins ỹᵢ", "output", yt, true, None));
        tl.alarms = alarm_marks(&rec.alarms, Layer::Tl);
        figures.push(("fig-tl", SIZE_IN, vec![tl]));
        figures.push((
            "fig-tl-error",
            SIZE_IN,
            vec![keyed("et", panel(rec, "Twin layer: tracking errors ẽᵢ = y₀ − ỹᵢ", "error", et, false, tl_band))],
        ));
    }
    let y: &dyn Fn(&Row) -> Option<f64> = &|r| Some(r.y);
    let e: &dyn Fn(&Row) -> Option<f64> = &|r| Some(r.e());
    let mut cpl = keyed("y", panel(rec, "Cyber-physical layer: leader and followers yᵢ", "output", y, true, None));
    cpl.alarms = alarm_marks(&rec.alarms, Layer::Cpl);
    figures.push(("fig-cpl", SIZE_IN, vec![cpl]));
    figures.push((
        "fig-cpl-error",
        SIZE_IN,
        vec![keyed("e", panel(rec, "Cyber-physical layer: tracking errors eᵢ = y₀ − yᵢ", "error", e, false, cpl_band))],
    ));
    let mut est = Vec::new();
    if rec.twin_layer {
        let phit: &dyn Fn(&Row) -> Option<f64> = &|r| r.twin.map(|t| t.phit);
        est.push(keyed("phit", panel(rec, "Twins' PPD estimates Φ̂ᵢ", "Φ̂ᵢ", phit, false, None)));
    }
    let phi: &dyn Fn(&Row) -> Option<f64> = &|r| Some(r.phi);
    est.push(keyed("phi", panel(rec, "Plants' PPD estimates φ̂ᵢ", "φ̂ᵢ", phi, false, None)));
    est.push(attack_panel(rec, rows));
    figures.push(("fig-estimates", ESTIMATES_IN, est));
    figures
}

/// Lays every figure out in every format: the first that does not fit
/// (`stem.ext`, why), the size it says being one every figure fits.
fn lay_out(
    rec: &Record<'_>,
    figures: &[Planned<'_>],
    formats: &[&str],
    style: &Style,
) -> Result<(), (String, DrawError)> {
    let first_misfit = |style: &Style| {
        figures.iter().find_map(|(stem, size, panels)| {
            // A PDF is its SVG: one lay-out for both.
            formats.iter().filter(|ext| **ext != "pdf" || !formats.contains(&"svg")).find_map(|ext| {
                let page = Page::new(style.inches(*size), ext, style);
                let fits =
                    DrawError::too_large(&page).map_or_else(|| (RunFigure { rec, panels }).legend(&page).err(), Some);
                fits.map(|e| (format!("{stem}.{ext}"), e))
            })
        })
    };
    let Some((name, mut why)) = first_misfit(style) else { return Ok(()) };
    // Grown until every figure fits (each growth only adds room).
    for _ in 0..8 {
        let DrawError::TooSmall { needs, .. } = why else { break };
        let grown = Style { size: Some(needs), ..style.clone() };
        match first_misfit(&grown) {
            None => break,
            Some((_, e)) => {
                let DrawError::TooSmall { needs: more, .. } = e else { break };
                let needs = (needs.0.max(more.0), needs.1.max(more.1));
                if let DrawError::TooSmall { needs: n, .. } = &mut why {
                    *n = needs;
                }
            }
        }
    }
    Err((name, why))
}

/// Whether a run's figures fit `style`: laid out with stand-in data (every
/// follower of `ids` over `steps` steps, values whose tick labels are as
/// wide as a run's usually are, DoS shaded, a measured bound) before a run,
/// so a size too small for its text is refused before anything runs. The
/// record's own figures are laid out again when drawn (their labels may be
/// wider still).
pub fn preview(style: &Style, steps: u64, ids: &[FollowerId], twin_layer: bool) -> Result<(), ReportError> {
    let mut rows = Vec::new();
    // Ticks 0.05 apart on the trajectories ("-0.15"), 0.005 on the increments ("-0.015").
    for (k, v) in [(0, -0.17), (steps.max(1), 0.13)] {
        for &id in ids {
            let twin = twin_layer.then_some(twinlayer_core::record::TwinColumns { yt: v, ut: v, phit: 1.0 + v });
            let (y, u, phi, dchi_hat) = (v, v, 1.0 - v, v / 10.0);
            rows.push(Row { k, id, y0: -v, dos: k == 0, twin, y, u, ubar: u, phi, dchi_hat, chi: 0.0 });
        }
    }
    let rec = arrange(&rows, &[], &Options::default());
    let figures = plan(&rec, &rows, 0);
    lay_out(&rec, &figures, &FORMATS, style).map_err(|(path, source)| ReportError::Figure { path: path.into(), source })
}

/// Draws every figure of the record into `dir` (SVG, PNG and PDF each, or
/// the formats asked for), each file whole or not at all; returns the files
/// written. Every figure is laid out first: one too small for its text
/// leaves none drawn (the error names the size that fits). The first that
/// cannot be drawn or written ends it.
pub fn draw(
    dir: &Folder,
    rows: &[Row],
    events: &[Event],
    transient: u64,
    opts: &Options,
) -> Result<Vec<PathBuf>, ReportError> {
    let rec = arrange(rows, events, opts);
    if rec.ks.is_empty() {
        return Ok(Vec::new());
    }
    let figures = plan(&rec, rows, transient);
    let all = opts.formats.is_empty();
    let data = all || opts.formats.contains(&"csv");
    let images: Vec<&str> =
        if all { FORMATS.to_vec() } else { opts.formats.iter().copied().filter(|f| *f != "csv").collect() };
    let formats = images.as_slice();
    lay_out(&rec, &figures, formats, &opts.style)
        .map_err(|(name, source)| ReportError::Figure { path: dir.path().join(name), source })?;
    let mut written = Vec::new();
    for (stem, size, panels) in &figures {
        let figure = RunFigure { rec: &rec, panels };
        written.extend(save_all(dir, stem, opts.style.inches(*size), formats, &opts.style, &figure)?);
        if data {
            let name = format!("{stem}.csv");
            dir.write(&name, data_csv(&rec, panels).as_bytes())?;
            written.push(dir.path().join(name));
        }
    }
    if data && !rec.events_table.is_empty() {
        dir.write(EVENTS_CSV, events_csv(&rec).as_bytes())?;
        written.push(dir.path().join(EVENTS_CSV));
    }
    Ok(written)
}

/// Δχ̂ᵢ (solid) against the true Δχᵢ(k) = χᵢ(k) − χᵢ(k−1) (dashed, same colour).
fn attack_panel(rec: &Record<'_>, all: &[Row]) -> Panel {
    let dchi = |r: &Row| Some(r.dchi_hat);
    let mut p =
        keyed("dchi_hat", panel(rec, "Attack increments Δχ̂ᵢ (solid) and Δχᵢ (dashed)", "Δχ̂ᵢ", &dchi, false, None));
    // The true increment needs the row of k − 1, even before the window shown.
    let mut prev: BTreeMap<(FollowerId, u64), f64> = BTreeMap::new();
    for r in all {
        prev.insert((r.id, r.k), r.chi);
    }
    let mut truth = Vec::new();
    for line in &p.lines {
        let Whose::Follower(id) = line.whose else {
            continue;
        };
        let points = rec.by_id[&id]
            .iter()
            .filter_map(|r| Some((r.k as f64, r.chi - *prev.get(&(id, r.k.checked_sub(1)?))?)))
            .collect();
        truth.push(Line { whose: Whose::Truth(id), color: line.color, width: 0.8, dashed: true, points });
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
        assert_eq!(files.len(), 21, "five figures, as SVG, PNG and PDF, their data and the events'");
        for f in files.iter().filter(|f| f.extension().is_some_and(|e| e != "csv")) {
            assert!(std::fs::metadata(f).unwrap().len() > 2000, "{} is nearly empty", f.display());
        }
        let events = std::fs::read_to_string(dir.path().join(EVENTS_CSV)).unwrap();
        assert_eq!(events, "k,event\n500,kill agent-2\n");
        let svg = |stem: &str| std::fs::read_to_string(dir.path().join(format!("{stem}.svg"))).unwrap();
        let tl = svg("fig-tl");
        for text in [
            "Twin layer: leader and twins",
            "leader y₀",
            "follower 1",
            "follower 4",
            "no data (DoS, loss, delay)",
            "step k",
            "kill agent-2",
        ] {
            assert!(tl.contains(text), "fig-tl.svg lacks {text:?}");
        }
        assert!(svg("fig-tl-error").contains("measured bound ±0.493 (k ≥ 200)"));
        assert!(svg("fig-cpl-error").contains("measured bound ±0.586 (k ≥ 200)"));
        let est = svg("fig-estimates");
        for text in ["Φ̂ᵢ", "φ̂ᵢ", "Δχ̂ᵢ", "true Δχᵢ (dashed)"] {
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
        let style = Style { size: Some((3.5, 2.4)), font_size: 9.0, ..Style::default() };
        let opts = Options { style, formats: vec!["svg"], ..Options::default() };
        draw(&Folder::open(dir.path()).unwrap(), &out.rows, &events, 20, &opts).unwrap();
        let est = std::fs::read_to_string(dir.path().join("fig-estimates.svg")).unwrap();
        assert!(est.contains("follower 5"), "the attacked follower is not drawn");
        let cpl = std::fs::read_to_string(dir.path().join("fig-cpl.svg")).unwrap();
        assert!(cpl.contains("kill agent-30 (+2)") && !cpl.contains("kill agent-31"), "markers not grouped");
        assert!(cpl.contains("width=\"3.5in\" height=\"2.4in\""), "the size in inches");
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
