//! Labels with a little mathematics: subscripts (`γ_{t}`: the part in
//! braces after `_` smaller and lower) and marks over letters (Φ̂, d̄: a
//! combining circumflex U+0302 or macron U+0304 after the letter).
//!
//! Each run of a label is drawn as its own text, its baseline placed the
//! way the backend places text (an SVG viewer by the font's em, plotters'
//! pixel font by the text's ink). An SVG keeps marks as they are (a
//! viewer, and usvg for the PDF, shapes them over their letter); plotters'
//! pixel font does not shape text, so on pixels a marked letter is drawn
//! bare and its mark as a small path above it.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontTransform;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::page::Page;

/// The combining circumflex (a hat: an estimate).
pub const HAT: char = '\u{302}';
/// The combining macron (a bar: a bound).
pub const BAR: char = '\u{304}';

/// A subscript's size and drop, relative to its label's size (em).
const SUB_SIZE: f64 = 0.7;
const SUB_DROP: f64 = 0.25;

/// A label's runs: text, and whether it is a subscript.
fn runs(text: &str) -> Vec<(String, bool)> {
    let mut out: Vec<(String, bool)> = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find("_{") {
        let Some(end) = rest[at..].find('}') else { break };
        if at > 0 {
            out.push((rest[..at].to_owned(), false));
        }
        out.push((rest[at + 2..at + end].to_owned(), true));
        rest = &rest[at + end + 1..];
    }
    if !rest.is_empty() {
        out.push((rest.to_owned(), false));
    }
    out
}

/// The label as plain text (subscripts inline): for files and messages.
pub fn plain(text: &str) -> String {
    runs(text).into_iter().map(|(t, _)| t).collect()
}

fn is_mark(c: char) -> bool {
    c == HAT || c == BAR
}

/// A run's width in units at `rel` times the font size.
fn run_w(page: &Page, text: &str, rel: f64) -> i32 {
    if text.is_empty() {
        return 0;
    }
    let bare: String = text.chars().filter(|c| !is_mark(*c)).collect();
    page.font(rel).box_size(&bare).map_or(0, |(w, _)| w as i32)
}

/// The width in units of label `text` at `rel` times the font size.
pub fn width(page: &Page, text: &str, rel: f64) -> i32 {
    runs(text).iter().map(|(t, sub)| run_w(page, t, if *sub { rel * SUB_SIZE } else { rel })).sum()
}

/// `text` fitted into `width` units at `rel` times the font size: at that
/// size if it fits, else smaller down to `least`, else cut with "…".
pub fn fit(page: &Page, text: &str, rel: f64, least: f64, room: i32) -> (String, f64) {
    let w = width(page, text, rel).max(1);
    if w <= room {
        return (text.to_owned(), rel);
    }
    let smaller = rel * f64::from(room) / f64::from(w);
    if smaller >= least {
        return (text.to_owned(), smaller);
    }
    let flat = plain(text);
    let mut cut: Vec<char> = flat.chars().collect();
    while !cut.is_empty() {
        cut.pop();
        let t: String = cut.iter().collect::<String>().trim_end().to_owned() + "…";
        if width(page, &t, least) <= room {
            return (t, least);
        }
    }
    (String::new(), least)
}

/// Draws label `text` at `at` anchored by `pos`, `rel` times the font
/// size, in `color`; `rotated` reads it bottom to top (a y axis' description).
#[allow(clippy::too_many_arguments)]
pub fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    text: &str,
    at: (i32, i32),
    rel: f64,
    color: &RGBColor,
    pos: Pos,
    rotated: bool,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let pieces = runs(text);
    let plain_one = pieces.len() == 1 && !pieces[0].1 && !(page.raster && text.chars().any(is_mark));
    if plain_one || pieces.is_empty() {
        let font = page.font(rel).color(color);
        let font = if rotated { font.transform(FontTransform::Rotate270) } else { font };
        return root.draw(&Text::new(text.to_owned(), at, font.pos(pos)));
    }
    let em = page.text_pt(rel) * page.u;
    let total = width(page, text, rel);
    // In the label's own frame: x along it from its left, y down from its
    // top, the baseline at 0.76 em (a little lower when marks stand above).
    // The label's box: its marks above (on pixels), its subscripts below.
    let above = if page.raster && text.chars().any(is_mark) { 0.3 * em } else { 0.0 };
    let below = if pieces.iter().any(|p| p.1) { SUB_DROP * em } else { 0.0 };
    let height = above + em + below;
    let top = match pos.v_pos {
        VPos::Top => 0.0,
        VPos::Center => -0.5 * height,
        VPos::Bottom => -height,
    };
    let baseline = top + above + 0.76 * em;
    let left = match pos.h_pos {
        HPos::Left => 0,
        HPos::Center => -total / 2,
        HPos::Right => -total,
    };
    let place = |tx: f64, ty: f64| {
        let (tx, ty) = (tx.round() as i32, ty.round() as i32);
        if rotated { (at.0 + ty, at.1 - tx) } else { (at.0 + tx, at.1 + ty) }
    };
    let mut x = f64::from(left);
    for (run, sub) in pieces {
        let r = if sub { rel * SUB_SIZE } else { rel };
        let line = baseline + if sub { SUB_DROP * em } else { 0.0 };
        let bare: String = if page.raster { run.chars().filter(|c| !is_mark(*c)).collect() } else { run.clone() };
        let font = page.font(r).color(color);
        let font = if rotated { font.transform(FontTransform::Rotate270) } else { font };
        // Where the backend puts the baseline of text anchored at its top.
        let drop = if page.raster {
            -f64::from(page.font(r).layout_box(&bare).map_or(0, |((_, min_y), _)| min_y))
        } else {
            0.76 * page.text_pt(r) * page.u
        };
        root.draw(&Text::new(bare.clone(), place(x, line - drop), font.pos(Pos::new(HPos::Left, VPos::Top))))?;
        if page.raster {
            marks(root, page, &run, r, color, x, line, &place)?;
        }
        x += f64::from(run_w(page, &run, r));
    }
    Ok(())
}

/// The marks of `run` (drawn bare from `x`, its baseline at `line`) as
/// small paths over their letters.
#[allow(clippy::too_many_arguments)]
fn marks<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    run: &str,
    rel: f64,
    color: &RGBColor,
    x: f64,
    line: f64,
    place: &impl Fn(f64, f64) -> (i32, i32),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let em = page.text_pt(rel) * page.u;
    let stroke = ((0.07 * em).round() as u32).max(1);
    let mut before = String::new();
    for c in run.chars() {
        if !is_mark(c) {
            before.push(c);
            continue;
        }
        let Some(letter) = before.chars().last() else { continue };
        let a = f64::from(run_w(page, &before[..before.len() - letter.len_utf8()], rel));
        let b = f64::from(run_w(page, &before, rel));
        let cx = x + (a + b) / 2.0;
        let half = 0.16 * em;
        let path = if c == HAT {
            let (apex, feet) = (line - 1.0 * em, line - 0.82 * em);
            vec![place(cx - half, feet), place(cx, apex), place(cx + half, feet)]
        } else {
            let y = line - 0.9 * em;
            vec![place(cx - half, y), place(cx + half, y)]
        };
        root.draw(&PathElement::new(path, color.stroke_width(stroke)))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Guards how a label splits: subscripts in braces after `_`, the rest
    /// as it is (a path's own underscores are not subscripts).
    #[test]
    fn labels_split_into_runs() {
        assert_eq!(runs("γ_{t}"), [("γ".to_owned(), false), ("t".to_owned(), true)]);
        assert_eq!(runs("y_{3}(0)"), [("y".into(), false), ("3".into(), true), ("(0)".into(), false)]);
        assert_eq!(runs("twin_control.gamma"), [("twin_control.gamma".to_owned(), false)]);
        assert_eq!(plain("λ_{c}"), "λc");
    }
}
