//! A figure drawn in memory as SVG, PNG or PDF at its size on the page
//! ([`crate::page`]), then written whole or not at all.
//!
//! Text is drawn with a font embedded in the binary (DejaVu Sans, see
//! `assets/DejaVuSans-LICENSE`), so a fresh machine needs no system fonts.

use std::path::PathBuf;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::ReportError;
use crate::folder::Folder;
use crate::page::{Page, Style};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Every format: SVG and PNG drawn, PDF converted from the SVG (its text
/// drawn as outlines).
pub const FORMATS: [&str; 3] = ["svg", "png", "pdf"];

/// Why a figure could not be drawn in memory (so no file of it was written).
#[derive(Debug, thiserror::Error)]
pub enum DrawError {
    /// The figure's content does not fit the size asked for.
    #[error(
        "{width}×{height} in is too small for {font} pt text: the figures need at least {}×{} in \
         (--size {},{}) or a smaller --font-size",
        needs.0, needs.1, needs.0, needs.1
    )]
    TooSmall {
        /// The width asked for, in inches.
        width: f64,
        /// The height asked for, in inches.
        height: f64,
        /// The text's size in points.
        font: f64,
        /// The smallest size that fits, in inches.
        needs: (f64, f64),
    },
    /// A PNG of more pixels than [`MOST_PIXELS`].
    #[error(
        "a PNG of {width}×{height} in at {dpi} dpi is {:.0} million pixels, more than the {} million \
         a figure may have: lower --dpi or --size",
        *pixels as f64 / 1e6, MOST_PIXELS / 1_000_000
    )]
    TooLarge {
        /// The width asked for, in inches.
        width: f64,
        /// The height asked for, in inches.
        height: f64,
        /// The resolution asked for.
        dpi: f64,
        /// Its pixels.
        pixels: u64,
    },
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

/// The most pixels a PNG may have (100 million: 300 MB drawn in memory).
pub const MOST_PIXELS: u64 = 100_000_000;

impl DrawError {
    /// Whether `page` (a PNG's) has more pixels than a figure may.
    pub fn too_large(page: &Page) -> Option<Self> {
        let pixels = u64::from(page.size.0) * u64::from(page.size.1);
        (page.raster && pixels > MOST_PIXELS).then(|| Self::TooLarge {
            width: page.inches.0,
            height: page.inches.1,
            dpi: page.style.dpi,
            pixels,
        })
    }

    /// The figure needs more room than `page` has: `missing` units more in
    /// each direction.
    pub fn too_small(page: &Page, missing: (i32, i32)) -> Self {
        Self::TooSmall {
            width: page.inches.0,
            height: page.inches.1,
            font: page.style.font_size,
            needs: page.grown(missing),
        }
    }
}

impl<E: std::error::Error + Send + Sync + 'static> From<DrawingAreaErrorKind<E>> for DrawError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Self::Plot(Box::new(e))
    }
}

/// A figure that can be drawn on any plotters backend.
pub(crate) trait Paint {
    /// Draws the whole figure on `root`, a canvas of `page`.
    fn paint<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>, page: &Page) -> Result<(), DrawError>
    where
        DB::ErrorType: 'static;
}

/// Writes `figure` as `stem.ext` for each of `formats` (`svg`, `png`,
/// `pdf`) in `dir` at `inches` in `style`, each file whole or not at all:
/// drawn in memory, then written by [`Folder::write`]. The SVG is drawn
/// once for both the SVG and the PDF made from it.
pub(crate) fn save_all(
    dir: &Folder,
    stem: &str,
    inches: (f64, f64),
    formats: &[&str],
    style: &Style,
    figure: &impl Paint,
) -> Result<Vec<PathBuf>, ReportError> {
    let mut svg: Option<String> = None;
    let mut written = Vec::with_capacity(formats.len());
    for ext in formats {
        let name = format!("{stem}.{ext}");
        let path = dir.path().join(&name);
        let failed = |source| ReportError::Figure { path: path.clone(), source };
        let drawn = match *ext {
            "svg" | "pdf" => {
                if svg.is_none() {
                    svg = Some(render_svg(inches, style, figure).map_err(failed)?);
                }
                let text = svg.as_deref().unwrap_or_default();
                if *ext == "svg" { text.as_bytes().to_vec() } else { pdf(text).map_err(failed)? }
            }
            _ => render_png(inches, style, figure).map_err(failed)?,
        };
        dir.write(&name, &drawn)?;
        written.push(path);
    }
    Ok(written)
}

/// `figure` as SVG text, its size in inches over a view box of units.
fn render_svg(inches: (f64, f64), style: &Style, figure: &impl Paint) -> Result<String, DrawError> {
    let page = Page::new(inches, "svg", style);
    let size = page.size;
    let mut svg = String::new();
    figure.paint(SVGBackend::with_string(&mut svg, size).into_drawing_area(), &page)?;
    // The size on the page, over the view box of units plotters wrote.
    let drawn = format!("width=\"{}\" height=\"{}\"", size.0, size.1);
    let physical = format!("width=\"{}in\" height=\"{}in\"", inches.0, inches.1);
    Ok(svg.replacen(&drawn, &physical, 1))
}

/// `figure` as a PNG of `inches` × dpi pixels, its resolution recorded.
fn render_png(inches: (f64, f64), style: &Style, figure: &impl Paint) -> Result<Vec<u8>, DrawError> {
    let page = Page::new(inches, "png", style);
    if let Some(e) = DrawError::too_large(&page) {
        return Err(e);
    }
    let size = page.size;
    let mut rgb = vec![0; size.0 as usize * size.1 as usize * 3];
    figure.paint(BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area(), &page)?;
    let mut png = Vec::new();
    let mut encoder = png::Encoder::new(&mut png, size.0, size.1);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Fast);
    encoder.set_filter(png::FilterType::Sub);
    encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    // The resolution, so a document places the image at its size.
    let per_metre = (style.dpi / 0.0254).round() as u32;
    encoder.set_pixel_dims(Some(png::PixelDimensions { xppu: per_metre, yppu: per_metre, unit: png::Unit::Meter }));
    let mut writer = encoder.write_header().map_err(DrawError::Png)?;
    writer.write_image_data(&rgb).map_err(DrawError::Png)?;
    writer.finish().map_err(DrawError::Png)?;
    Ok(png)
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

/// usvg's pixels per inch, which it turns an SVG's inches into.
const USVG_DPI: f32 = 96.0;

/// `svg` as a one-page PDF of its size in inches, its text as outlines:
/// laid out with the embedded font and written back as paths, so the PDF
/// looks the same in every viewer and needs no font of its own.
fn pdf(svg: &str) -> Result<Vec<u8>, DrawError> {
    let options = usvg::Options { fontdb: fonts(), dpi: USVG_DPI, ..Default::default() };
    let tree = usvg::Tree::from_str(svg, &options).map_err(DrawError::Svg)?;
    let outlined = tree.to_string(&usvg::WriteOptions::default());
    let tree = usvg::Tree::from_str(&outlined, &usvg::Options::default()).map_err(DrawError::Svg)?;
    // usvg's pixels back to points: the page is the SVG's inches × 72.
    let page = svg2pdf::PageOptions { dpi: USVG_DPI };
    svg2pdf::to_pdf(&tree, svg2pdf::ConversionOptions::default(), page).map_err(DrawError::Pdf)
}

pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .unwrap_or_else(|_| panic!("the embedded font is a valid TrueType font"));
    });
}
