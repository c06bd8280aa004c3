//! One chart in a region of the page, laid out in points: its title on
//! top, y ticks and description on the left, x ticks and description below,
//! and room kept below (a legend) or to the right (a colour bar). Ticks at
//! given places are drawn here too, thinned so no two labels overlap.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::page::{Page, Rect};
use crate::render::DrawError;

/// Titles' size, relative to the font size.
pub const TITLE: f64 = 1.1;
/// The least height and width of a plot, in font sizes.
const MIN_H: f64 = 2.0;
const MIN_W: f64 = 8.0;

/// What a chart needs room for.
#[derive(Debug, Default)]
pub struct Frame<'a> {
    /// Its title, if any.
    pub title: Option<&'a str>,
    /// Its y tick labels: the widest sets the y axis' width.
    pub y_labels: Vec<String>,
    /// Units kept free below the x axis' description.
    pub below: i32,
    /// Units kept free right of the plot.
    pub right: i32,
    /// No x description (a panel above another that has it).
    pub no_x_desc: bool,
}

/// A chart laid out: the plot, and the axes' room beside it.
#[derive(Debug, Clone, Copy)]
pub struct Laid {
    /// The plotting area.
    pub plot: Rect,
    /// The region the chart was laid out in.
    pub area: Rect,
    /// Width left of the plot for y ticks and description.
    pub y_axis_w: i32,
    /// Height below the plot for x ticks and description.
    pub x_axis_h: i32,
    /// The title's top, if there is a title.
    pub title_y: Option<i32>,
}

/// Tick marks' length in points; labels stand at twice that (plotters' rule).
pub const TICK_PT: f64 = 2.5;

/// Lays `f` out in `area`, or says how much larger the page must be.
pub fn lay(page: &Page, area: Rect, f: &Frame<'_>) -> Result<Laid, DrawError> {
    let m = page.pt(4.0);
    let lh = page.line_height(1.0);
    let label_dist = 2 * page.pt(TICK_PT);
    let widest = f.y_labels.iter().map(|t| page.text_size(t, 1.0).0).max().unwrap_or(0);
    let y_axis_w = lh + page.pt(3.0) + widest + label_dist;
    let x_axis_h = label_dist + lh + if f.no_x_desc { 0 } else { page.pt(2.0) + lh };
    let title_h = if f.title.is_some() { page.line_height(TITLE) + page.pt(2.0) } else { 0 };
    let plot = Rect {
        x0: area.x0 + m + y_axis_w,
        y0: area.y0 + m + title_h,
        x1: area.x1 - page.pt(8.0) - f.right,
        y1: area.y1 - m - x_axis_h - f.below,
    };
    let (min_w, min_h) = (page.pt(MIN_W * page.style.font_size), page.pt(MIN_H * page.style.font_size));
    if plot.w() < min_w || plot.h() < min_h {
        return Err(DrawError::too_small(page, ((min_w - plot.w()).max(0), (min_h - plot.h()).max(0))));
    }
    Ok(Laid { plot, area, y_axis_w, x_axis_h, title_y: f.title.map(|_| area.y0 + m) })
}

impl Laid {
    /// The drawing area a `ChartBuilder` with `y_label_area_size(y_axis_w)`
    /// and `x_label_area_size(x_axis_h)` makes this plot on.
    pub fn area<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawingArea<DB, Shift> {
        let left = self.plot.x0 - self.y_axis_w;
        root.clone()
            .shrink((left, self.plot.y0), ((self.plot.x1 - left) as u32, (self.plot.h() + self.x_axis_h) as u32))
    }

    /// Draws the title, centred over the region.
    pub fn title<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        page: &Page,
        title: &str,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let Some(y) = self.title_y else { return Ok(()) };
        let (title, rel) = crate::text::fit(page, title, TITLE, 0.8, self.area.w() - 2 * page.pt(4.0));
        let at = ((self.area.x0 + self.area.x1) / 2, y);
        crate::text::draw(root, page, &title, at, rel, &BLACK, Pos::new(HPos::Center, VPos::Top), false)
    }

    /// Draws the axes' descriptions: x centred below the ticks, y read
    /// bottom to top left of them.
    pub fn descriptions<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        page: &Page,
        x: &str,
        y: &str,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let p = &self.plot;
        let (x, rel) = crate::text::fit(page, x, 1.0, 0.8, p.w());
        let at = ((p.x0 + p.x1) / 2, p.y1 + self.x_axis_h);
        crate::text::draw(root, page, &x, at, rel, &BLACK, Pos::new(HPos::Center, VPos::Bottom), false)?;
        let (y, rel) = crate::text::fit(page, y, 1.0, 0.8, p.h());
        let at = (p.x0 - self.y_axis_w, (p.y0 + p.y1) / 2);
        crate::text::draw(root, page, &y, at, rel, &BLACK, Pos::new(HPos::Center, VPos::Top), true)
    }
}

/// Which axis ticks are drawn on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Below the plot.
    Bottom,
    /// Left of the plot.
    Left,
}

/// Ticks at `at` (units along the axis) with their labels; when labels
/// would overlap, every second (third, …) is labelled, the first and last
/// kept where they can be.
pub fn ticks<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    page: &Page,
    plot: &Rect,
    side: Side,
    at: &[(f64, String)],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let tick = page.pt(TICK_PT);
    let ink = RGBColor(64, 64, 64).stroke_width(page.stroke(0.8));
    let size = |t: &str| page.text_size(t, 1.0);
    let room = |a: &(f64, String), b: &(f64, String)| {
        let gap = page.pt(3.0);
        match side {
            Side::Bottom => (b.0 - a.0).abs() >= f64::from((size(&a.1).0 + size(&b.1).0) / 2 + gap),
            Side::Left => (b.0 - a.0).abs() >= f64::from(size(&a.1).1 + gap),
        }
    };
    let every = (1..=at.len().max(1))
        .find(|&n| at.iter().step_by(n).collect::<Vec<_>>().windows(2).all(|w| room(w[0], w[1])))
        .unwrap_or(at.len().max(1));
    for (i, (pos, label)) in at.iter().enumerate() {
        let p = pos.round() as i32;
        let line = match side {
            Side::Bottom => [(p, plot.y1), (p, plot.y1 + tick)],
            Side::Left => [(plot.x0 - tick, p), (plot.x0, p)],
        };
        root.draw(&PathElement::new(line.to_vec(), ink))?;
        if i % every != 0 {
            continue;
        }
        let (at, pos) = match side {
            Side::Bottom => ((p, plot.y1 + 2 * tick), Pos::new(HPos::Center, VPos::Top)),
            Side::Left => ((plot.x0 - 2 * tick, p), Pos::new(HPos::Right, VPos::Center)),
        };
        root.draw(&Text::new(label.clone(), at, page.font(1.0).color(&BLACK).pos(pos)))?;
    }
    Ok(())
}
