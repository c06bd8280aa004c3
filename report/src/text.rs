//! Text with marks over letters (Φ̂, Δχ̂: a combining circumflex, U+0302).
//!
//! An SVG keeps such text as it is: a viewer (and usvg, for the PDF)
//! shapes it, placing the mark over its letter. plotters' pixel font does
//! not shape text, so on pixels the letters are drawn without the mark and
//! a circumflex is drawn over each marked letter as a small path.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontTransform;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::page::Page;

/// The combining circumflex.
pub const HAT: char = '\u{302}';

/// `text` at `rel` times the font size fitted into `width` units: at that
/// size if it fits, else smaller down to `least`, else cut with "…".
pub fn fit(page: &Page, text: &str, rel: f64, least: f64, width: i32) -> (String, f64) {
    let w = page.text_size(text, rel).0.max(1);
    if w <= width {
        return (text.to_owned(), rel);
    }
    let smaller = rel * f64::from(width) / f64::from(w);
    if smaller >= least {
        return (text.to_owned(), smaller);
    }
    let mut cut: Vec<char> = text.chars().collect();
    while !cut.is_empty() {
        cut.pop();
        let t: String = cut.iter().collect::<String>().trim_end().to_owned() + "…";
        if page.text_size(&t, least).0 <= width {
            return (t, least);
        }
    }
    (String::new(), least)
}

/// Draws `text` at `at` anchored by `pos`, `rel` times the font size, in
/// `color`; `rotated` reads it bottom to top (a y axis' description).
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
    let font = page.font(rel).color(color);
    let font = if rotated { font.transform(FontTransform::Rotate270) } else { font };
    if !page.raster || !text.contains(HAT) {
        return root.draw(&Text::new(text.to_owned(), at, font.pos(pos)));
    }
    let plain: String = text.chars().filter(|&c| c != HAT).collect();
    // The letters (by index in `plain`) that carry a mark.
    let mut marked = Vec::new();
    let mut n = 0usize;
    for c in text.chars() {
        if c == HAT {
            marked.push(n.saturating_sub(1));
        } else {
            n += 1;
        }
    }
    let em = page.text_pt(rel) * page.u;
    let width = |s: &str| page.font(rel).box_size(s).map_or(0, |(w, _)| w as i32);
    let (w, h) = page.font(rel).box_size(&plain).map_or((0, 0), |(w, h)| (w as i32, h as i32));
    // In the text's own frame (x along it, y down): the letters drawn a
    // little lower, so the marks above them stay within the line.
    let lower = (0.3 * em).round() as i32;
    let place = |tx: i32, ty: i32| if rotated { (at.0 + ty, at.1 - tx) } else { (at.0 + tx, at.1 + ty) };
    let shift = match pos.v_pos {
        VPos::Top => lower,
        VPos::Center => lower / 2,
        VPos::Bottom => 0,
    };
    root.draw(&Text::new(plain.clone(), place(0, shift), font.pos(pos)))?;
    let left = match pos.h_pos {
        HPos::Left => 0,
        HPos::Center => -w / 2,
        HPos::Right => -w,
    };
    let top = shift
        + match pos.v_pos {
            VPos::Top => 0,
            VPos::Center => -h / 2,
            VPos::Bottom => -h,
        };
    let stroke = ((0.07 * em).round() as u32).max(1);
    for i in marked {
        let before: String = plain.chars().take(i).collect();
        let with: String = plain.chars().take(i + 1).collect();
        let (a, b) = (width(&before), width(&with));
        let cx = left + (a + b) / 2;
        let (apex, feet, half) = (top - (0.24 * em) as i32, top - (0.06 * em) as i32, (0.16 * em) as i32);
        let hat = vec![place(cx - half, feet), place(cx, apex), place(cx + half, feet)];
        root.draw(&PathElement::new(hat, color.stroke_width(stroke)))?;
    }
    Ok(())
}
