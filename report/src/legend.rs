//! Legends every figure draws the same way: entries measured in the
//! embedded font, a box placed inside the axes only where it covers no data
//! (nor text), else below the axes in as many columns as fit.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::page::{LegendAt, Obstacles, Page, Rect};

/// The legend box's edge: a colour no other element uses, so a test can
/// find the box in the SVG.
pub const EDGE: RGBColor = RGBColor(170, 170, 170);
/// The legend's text, relative to the font size.
pub const TEXT: f64 = 0.9;

/// What an entry shows beside its label.
#[derive(Debug, Clone)]
pub enum Swatch {
    /// A line `width` times the line width, dashed or not.
    Line {
        /// Its colour.
        color: RGBColor,
        /// Times the line width.
        width: f64,
        /// Dashed.
        dashed: bool,
    },
    /// A filled box (shading, an envelope).
    Fill(RGBAColor),
    /// A strip of colours: a group of lines, one colour each.
    Strip(Vec<RGBColor>),
    /// A small triangle.
    Marker(RGBColor),
    /// A hollow circle.
    Ring(RGBColor),
}

/// One entry.
#[derive(Debug, Clone)]
pub struct Entry {
    /// What it says.
    pub label: String,
    /// What it shows.
    pub swatch: Swatch,
}

/// A legend's shape: where each entry sits in the box, and the box's size.
#[derive(Debug, Clone)]
pub struct Shape {
    /// Each entry's offset from the box's upper left, in units.
    at: Vec<(i32, i32)>,
    row_h: i32,
    /// Its width in units.
    pub w: i32,
    /// Its height in units.
    pub h: i32,
}

fn swatch_w(page: &Page) -> i32 {
    page.pt(page.style.font_size * 1.3)
}

fn pad(page: &Page) -> i32 {
    page.pt(3.0)
}

/// An entry's width: its swatch, a gap, its text.
fn entry_w(page: &Page, e: &Entry) -> i32 {
    swatch_w(page) + page.pt(4.0) + page.text_size(&e.label, TEXT).0
}

/// `entries` one under another.
pub fn column(page: &Page, entries: &[Entry]) -> Shape {
    let (pad, row_h) = (pad(page), page.line_height(TEXT));
    let w = entries.iter().map(|e| entry_w(page, e)).max().unwrap_or(0);
    let at = (0..entries.len() as i32).map(|i| (pad, pad + i * row_h)).collect();
    Shape { at, row_h, w: w + 2 * pad, h: 2 * pad + entries.len() as i32 * row_h }
}

/// `entries` in rows as a text flows, each row at most `width` units (an
/// entry wider than that has a row of its own).
pub fn flow(page: &Page, entries: &[Entry], width: i32) -> Shape {
    let (pad, row_h, sep) = (pad(page), page.line_height(TEXT), page.pt(9.0));
    let (mut x, mut row, mut widest) = (0, 0, 0);
    let mut at = Vec::with_capacity(entries.len());
    for e in entries {
        let w = entry_w(page, e);
        if x > 0 && x + sep + w > width - 2 * pad {
            row += 1;
            x = 0;
        }
        let left = if x == 0 { 0 } else { x + sep };
        at.push((pad + left, pad + row * row_h));
        x = left + w;
        widest = widest.max(x);
    }
    let rows = if entries.is_empty() { 0 } else { row + 1 };
    Shape { at, row_h, w: widest + 2 * pad, h: 2 * pad + rows * row_h }
}

/// Where inside `plot` a legend of `shape` goes: the free place nearest a
/// corner (scanning a grid of places), or with `least` the place that
/// covers the fewest obstacles when none is free.
pub fn inside(page: &Page, shape: &Shape, plot: &Rect, obstacles: &Obstacles, least: bool) -> Option<Rect> {
    let inset = page.pt(4.0);
    let room = (plot.w() - 2 * inset - shape.w, plot.h() - 2 * inset - shape.h);
    if room.0 < 0 || room.1 < 0 {
        return None;
    }
    const STEPS: i32 = 12;
    let mut places: Vec<(i64, Rect)> = Vec::new();
    for i in 0..=STEPS {
        for j in 0..=STEPS {
            let (dx, dy) = (room.0 * i / STEPS, room.1 * j / STEPS);
            let r = Rect::at(plot.x0 + inset + dx, plot.y0 + inset + dy, shape.w, shape.h);
            // Nearest a corner first; the upper right first among equals.
            let to_corner = [(room.0 - dx, dy), (dx, dy), (room.0 - dx, room.1 - dy), (dx, room.1 - dy)]
                .iter()
                .enumerate()
                .map(|(c, &(a, b))| (i64::from(a) + i64::from(b)) * 4 + c as i64)
                .min()
                .unwrap_or(0);
            places.push((to_corner, r));
        }
    }
    places.sort_by_key(|p| p.0);
    // A margin around the box, past the widest line's half width: no ink touches it.
    let clear = page.pt(1.5 + page.style.line_width * 1.6 / 2.0);
    if let Some((_, r)) = places.iter().find(|(_, r)| obstacles.free(&r.grow(clear))) {
        return Some(*r);
    }
    least.then(|| places.iter().min_by_key(|(c, r)| (obstacles.hits(&r.grow(clear)), *c)).map(|p| p.1)).flatten()
}

/// The legend of `entries` below the axes, `width` units wide at most:
/// none for `--legend off` or no entries.
pub fn below(page: &Page, entries: &[Entry], width: i32) -> Option<Shape> {
    (!entries.is_empty() && page.style.legend != LegendAt::Off).then(|| flow(page, entries, width))
}

/// Draws `entries` in `shape` at `at` on `root`.
pub fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    entries: &[Entry],
    shape: &Shape,
    at: &Rect,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.draw(&Rectangle::new(at.corners(), WHITE.mix(0.92).filled()))?;
    root.draw(&Rectangle::new(at.corners(), EDGE.stroke_width(page.len(0.5))))?;
    let sw = swatch_w(page);
    for (e, &(dx, dy)) in entries.iter().zip(&shape.at) {
        let x = at.x0 + dx;
        let y = at.y0 + dy + shape.row_h / 2;
        let half = shape.row_h / 4;
        match &e.swatch {
            Swatch::Line { color, width, dashed } => {
                let style = color.stroke_width(page.stroke(*width));
                if *dashed {
                    let dash = sw / 5;
                    for k in (0..5).step_by(2) {
                        root.draw(&PathElement::new(vec![(x + k * dash, y), (x + (k + 1) * dash, y)], style))?;
                    }
                } else {
                    root.draw(&PathElement::new(vec![(x, y), (x + sw, y)], style))?;
                }
            }
            Swatch::Fill(c) => root.draw(&Rectangle::new([(x, y - half), (x + sw, y + half)], c.filled()))?,
            Swatch::Strip(colors) => {
                let n = colors.len().max(1) as i32;
                for (k, c) in colors.iter().enumerate() {
                    let k = k as i32;
                    let (a, b) = (x + sw * k / n, x + sw * (k + 1) / n);
                    root.draw(&Rectangle::new([(a, y - half), (b, y + half)], c.filled()))?;
                }
            }
            Swatch::Marker(c) => {
                root.draw(&TriangleMarker::new((x + sw / 2, y), page.pt(2.5), c.filled()))?;
            }
            Swatch::Ring(c) => {
                root.draw(&Circle::new((x + sw / 2, y), page.pt(2.5), c.stroke_width(page.stroke(1.0))))?;
            }
        }
        let at = (x + sw + page.pt(4.0), y);
        crate::text::draw(root, page, &e.label, at, TEXT, &BLACK, Pos::new(HPos::Left, VPos::Center), false)?;
    }
    Ok(())
}
