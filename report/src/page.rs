//! The page a figure is drawn on: its size in inches, type and lines in
//! points, and the drawing units each format is drawn in.
//!
//! A figure is drawn once per format on a canvas of whole drawing units:
//! [`SVG_UNITS_PER_PT`] units a point for SVG (and the PDF made from it), so
//! coordinates keep a tenth of a point; `dpi / 72` for PNG, whose units are
//! its pixels. The SVG says its size in inches (`width="3.5in"`) over a
//! view box in units, the PDF's page is that size in points, and the PNG is
//! `inches × dpi` pixels with its resolution in a `pHYs` chunk. Every length
//! a figure uses is given in points and turned into units here.

use plotters::prelude::*;
use plotters::style::FontDesc;

/// SVG drawing units per point: coordinates to a tenth of a point.
pub const SVG_UNITS_PER_PT: f64 = 10.0;

/// plotters' font size over the font's em: its SVG backend writes
/// `font-size = size / 1.24`, so an em of P points is asked for as 1.24 P.
const PLOTTERS_EM: f64 = 1.24;

/// Where the legend goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LegendAt {
    /// Inside the axes where it covers no data, else outside (below).
    #[default]
    Auto,
    /// Inside the axes, where it covers the least data.
    Inside,
    /// Outside the axes, below them.
    Outside,
    /// No legend.
    Off,
}

impl std::str::FromStr for LegendAt {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(Self::Auto),
            "inside" => Ok(Self::Inside),
            "outside" => Ok(Self::Outside),
            "off" => Ok(Self::Off),
            _ => Err(format!("`{s}` is not a legend place: auto, inside, outside or off")),
        }
    }
}

/// How every figure looks on the page: the options `--size`, `--dpi`,
/// `--font-size`, `--line-width` and `--legend` of `sim`, `run`, `plot`,
/// `sweep`, `compare` and `replay`.
#[derive(Debug, Clone, PartialEq)]
pub struct Style {
    /// Width and height in inches (default: each figure's own, see
    /// [`Style::inches`]).
    pub size: Option<(f64, f64)>,
    /// PNG pixels per inch.
    pub dpi: f64,
    /// The text's size in points: axis labels, ticks and legend; titles
    /// are 10 % larger, event labels 15 % smaller.
    pub font_size: f64,
    /// A follower's line in points; the leader's is 1.5 times it, markers
    /// and grid half of it.
    pub line_width: f64,
    /// Where the legend goes.
    pub legend: LegendAt,
}

/// The default PNG resolution.
pub const DEFAULT_DPI: f64 = 150.0;
/// The default text size in points.
pub const DEFAULT_FONT_PT: f64 = 10.0;
/// The default line width in points.
pub const DEFAULT_LINE_PT: f64 = 1.0;

impl Default for Style {
    fn default() -> Self {
        Self {
            size: None,
            dpi: DEFAULT_DPI,
            font_size: DEFAULT_FONT_PT,
            line_width: DEFAULT_LINE_PT,
            legend: LegendAt::Auto,
        }
    }
}

impl Style {
    /// The size of a figure whose own default is `default`, in inches.
    pub fn inches(&self, default: (f64, f64)) -> (f64, f64) {
        self.size.unwrap_or(default)
    }
}

/// One format's canvas for one figure: its size in units and what a point is.
#[derive(Debug, Clone)]
pub struct Page {
    /// Drawing units per point.
    pub u: f64,
    /// The canvas in units.
    pub size: (u32, u32),
    /// The figure's size in inches.
    pub inches: (f64, f64),
    /// The look asked for.
    pub style: Style,
    /// Drawn on pixels (PNG), not as SVG.
    pub raster: bool,
}

impl Page {
    /// The canvas of a figure of `inches` in format `ext`.
    pub fn new(inches: (f64, f64), ext: &str, style: &Style) -> Self {
        // Text is measured in the embedded font: it must be known first.
        crate::render::register_font();
        let u = if ext == "png" { style.dpi / 72.0 } else { SVG_UNITS_PER_PT };
        let size = ((inches.0 * 72.0 * u).round() as u32, (inches.1 * 72.0 * u).round() as u32);
        Self { u, size, inches, style: style.clone(), raster: ext == "png" }
    }

    /// `pt` points in units, rounded.
    pub fn pt(&self, pt: f64) -> i32 {
        (pt * self.u).round() as i32
    }

    /// `pt` points in units as a size, at least one.
    pub fn len(&self, pt: f64) -> u32 {
        ((pt * self.u).round() as u32).max(1)
    }

    /// A line `rel` times the line width, in units (at least one).
    pub fn stroke(&self, rel: f64) -> u32 {
        self.len(self.style.line_width * rel)
    }

    /// The text's size in points, `rel` times the font size.
    pub fn text_pt(&self, rel: f64) -> f64 {
        self.style.font_size * rel
    }

    /// The font for text `rel` times the font size.
    pub fn font(&self, rel: f64) -> FontDesc<'static> {
        ("sans-serif", self.text_pt(rel) * PLOTTERS_EM * self.u).into_font()
    }

    /// The width and height in units of `text` at `rel` times the font size
    /// (its ink, as the embedded font lays it out); a line's height for no text.
    pub fn text_size(&self, text: &str, rel: f64) -> (i32, i32) {
        let line = self.line_height(rel);
        if text.is_empty() {
            return (0, line);
        }
        let (w, _) = self.font(rel).box_size(text).unwrap_or((0, 0));
        (w as i32, line)
    }

    /// A line of text's height in units at `rel` times the font size.
    pub fn line_height(&self, rel: f64) -> i32 {
        self.pt(self.text_pt(rel) * 1.2)
    }

    /// The size in inches a figure needs when it is `missing` units short in
    /// each direction (none where it fits).
    pub fn grown(&self, missing: (i32, i32)) -> (f64, f64) {
        let more = |units: i32| f64::from(units.max(0)) / self.u / 72.0;
        // Rounded up to a hundredth of an inch, so the size said fits.
        let up = |x: f64| (x * 100.0).ceil() / 100.0;
        (up(self.inches.0 + more(missing.0)), up(self.inches.1 + more(missing.1)))
    }
}

/// A rectangle of the canvas in units: [x0, x1) × [y0, y1), y down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    /// Left.
    pub x0: i32,
    /// Top.
    pub y0: i32,
    /// Right.
    pub x1: i32,
    /// Bottom.
    pub y1: i32,
}

impl Rect {
    /// The rectangle at `(x, y)` of `w` × `h`.
    pub fn at(x: i32, y: i32, w: i32, h: i32) -> Self {
        Self { x0: x, y0: y, x1: x + w, y1: y + h }
    }

    /// Width.
    pub fn w(&self) -> i32 {
        self.x1 - self.x0
    }

    /// Height.
    pub fn h(&self) -> i32 {
        self.y1 - self.y0
    }

    /// Whether the two share any area.
    pub fn overlaps(&self, o: &Rect) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }

    /// This grown by `d` on every side.
    pub fn grow(&self, d: i32) -> Self {
        Self { x0: self.x0 - d, y0: self.y0 - d, x1: self.x1 + d, y1: self.y1 + d }
    }

    /// Whether the segment from `a` to `b` passes through this (Liang–Barsky).
    pub fn meets(&self, a: (f64, f64), b: (f64, f64)) -> bool {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        let sides = [
            (-dx, a.0 - f64::from(self.x0)),
            (dx, f64::from(self.x1) - a.0),
            (-dy, a.1 - f64::from(self.y0)),
            (dy, f64::from(self.y1) - a.1),
        ];
        for (p, q) in sides {
            if p == 0.0 {
                if q < 0.0 {
                    return false;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }

    /// The corners as plotters' coordinates.
    pub fn corners(&self) -> [(i32, i32); 2] {
        [(self.x0, self.y0), (self.x1, self.y1)]
    }
}

/// A chart's mapping of data to units: the axes' ranges onto the plot.
#[derive(Debug, Clone, Copy)]
pub struct Map {
    /// The plotting area.
    pub plot: Rect,
    /// The x axis' range.
    pub x: (f64, f64),
    /// The y axis' range.
    pub y: (f64, f64),
}

impl Map {
    /// Where `(x, y)` is drawn, in units (not rounded).
    pub fn at(&self, (x, y): (f64, f64)) -> (f64, f64) {
        let fx = (x - self.x.0) / (self.x.1 - self.x.0);
        let fy = (y - self.y.0) / (self.y.1 - self.y.0);
        (
            f64::from(self.plot.x0) + fx * f64::from(self.plot.w()),
            f64::from(self.plot.y1) - fy * f64::from(self.plot.h()),
        )
    }
}

/// What a legend must not cover: data as segments in units, and text.
#[derive(Debug, Default)]
pub struct Obstacles {
    /// Segments of data, in units.
    pub segments: Vec<((f64, f64), (f64, f64))>,
    /// Text and markers, in units.
    pub rects: Vec<Rect>,
}

impl Obstacles {
    /// A polyline of data mapped by `map` (one point is a segment of no length).
    pub fn line(&mut self, map: &Map, points: impl IntoIterator<Item = (f64, f64)>) {
        let mut last: Option<(f64, f64)> = None;
        for p in points {
            if !(p.0.is_finite() && p.1.is_finite()) {
                last = None;
                continue;
            }
            let at = map.at(p);
            if !(at.0.is_finite() && at.1.is_finite()) {
                last = None;
                continue;
            }
            self.segments.push((last.unwrap_or(at), at));
            last = Some(at);
        }
    }

    /// How many obstacles `r` touches.
    pub fn hits(&self, r: &Rect) -> usize {
        self.segments.iter().filter(|(a, b)| r.meets(*a, *b)).count()
            + self.rects.iter().filter(|o| o.overlaps(r)).count()
    }

    /// Whether `r` touches none.
    pub fn free(&self, r: &Rect) -> bool {
        !self.rects.iter().any(|o| o.overlaps(r)) && !self.segments.iter().any(|(a, b)| r.meets(*a, *b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Guards the sizes: 3.5 × 2.4 in is 2520 × 1728 SVG units (a tenth of a
    /// point) and, at 300 dpi, 1050 × 720 PNG pixels; a point at 300 dpi is
    /// 4.17 pixels.
    #[test]
    fn a_page_is_its_inches_in_units() {
        let style = Style { dpi: 300.0, ..Style::default() };
        let svg = Page::new((3.5, 2.4), "svg", &style);
        assert_eq!(svg.size, (2520, 1728));
        assert_eq!(svg.pt(1.5), 15);
        let png = Page::new((3.5, 2.4), "png", &style);
        assert_eq!(png.size, (1050, 720));
        assert_eq!(png.pt(1.0), 4);
        assert_eq!(svg.grown((72 * 10, 0)), (4.5, 2.4), "72 pt more is an inch more");
    }

    /// Guards the segment test the legend's placement rests on: through,
    /// inside, beside, and a point.
    #[test]
    fn a_segment_meets_a_rectangle_it_crosses() {
        let r = Rect::at(10, 10, 10, 10);
        assert!(r.meets((0.0, 15.0), (30.0, 15.0)), "across");
        assert!(r.meets((12.0, 12.0), (13.0, 13.0)), "inside");
        assert!(!r.meets((0.0, 0.0), (30.0, 5.0)), "above");
        assert!(!r.meets((0.0, 0.0), (9.0, 30.0)), "to the left, steep");
        assert!(r.meets((15.0, 15.0), (15.0, 15.0)), "a point inside");
        assert!(!r.meets((25.0, 15.0), (25.0, 15.0)), "a point outside");
        assert!(r.meets((0.0, 0.0), (30.0, 30.0)), "the diagonal");
    }
}
