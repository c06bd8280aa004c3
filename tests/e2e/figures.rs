//! Figures at a paper's size, checked from the files themselves: every
//! figure type the commands draw, at one column (3.5 × 2.4 in, 9 pt text):
//! its page, its panels, its text and its legend.

use std::path::Path;

use crate::common::*;

/// One column of a paper, as the figures are asked for.
const COLUMN: [&str; 8] = ["--size", "3.5,2.4", "--font-size", "9", "--dpi", "300", "--legend", "auto"];

/// The plot frames', the legend box's and the data's colours (as the
/// report crate draws them: `figures::FRAME`, `legend::EDGE`, the palette
/// and the leader's near black).
const FRAME: (u8, u8, u8) = (64, 64, 64);
const MARKER: (u8, u8, u8) = (120, 0, 160);
const LEGEND_EDGE: (u8, u8, u8) = (170, 170, 170);
const DATA: [(u8, u8, u8); 11] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
    (20, 20, 20),
];

/// An axis-aligned box in the SVG's user units.
#[derive(Debug, Clone, Copy)]
struct Box2 {
    x0: f32,
    y0: f32,
    x1: f32,
    y1: f32,
}

impl Box2 {
    fn of(r: usvg::Rect) -> Self {
        Self { x0: r.left(), y0: r.top(), x1: r.right(), y1: r.bottom() }
    }

    fn overlaps(&self, o: &Box2, slack: f32) -> bool {
        self.x0 + slack < o.x1 && o.x0 + slack < self.x1 && self.y0 + slack < o.y1 && o.y0 + slack < self.y1
    }

    fn holds(&self, (x, y): (f32, f32)) -> bool {
        x > self.x0 && x < self.x1 && y > self.y0 && y < self.y1
    }

    fn grow(&self, d: f32) -> Self {
        Self { x0: self.x0 - d, y0: self.y0 - d, x1: self.x1 + d, y1: self.y1 + d }
    }

    fn within(&self, o: &Box2) -> bool {
        self.x0 >= o.x0 && self.x1 <= o.x1 && self.y0 >= o.y0 && self.y1 <= o.y1
    }
}

/// What a figure's SVG holds, laid out as its PDF is (usvg, the embedded font).
#[derive(Default, Debug)]
struct Drawn {
    size: (f32, f32),
    texts: Vec<(String, Box2)>,
    frames: Vec<Box2>,
    legends: Vec<Box2>,
    /// Each data path's bounding box and points.
    data: Vec<(Box2, Vec<(f32, f32)>)>,
    /// Where each data path and each event marker is in the drawing order.
    data_at: Vec<(usize, Box2)>,
    markers_at: Vec<(usize, Box2)>,
    /// The SVG's view box: its units.
    view_box: (f32, f32),
    paths: usize,
}

fn stroke_of(p: &usvg::Path) -> Option<(u8, u8, u8)> {
    match p.stroke()?.paint() {
        usvg::Paint::Color(c) => Some((c.red, c.green, c.blue)),
        _ => None,
    }
}

fn points_of(p: &usvg::Path) -> Vec<(f32, f32)> {
    let t = p.abs_transform();
    p.data()
        .points()
        .iter()
        .map(|q| {
            let mut q = *q;
            t.map_point(&mut q);
            (q.x, q.y)
        })
        .collect()
}

fn walk(g: &usvg::Group, out: &mut Drawn) {
    for node in g.children() {
        match node {
            usvg::Node::Group(g) => walk(g, out),
            usvg::Node::Text(t) => {
                let text: String = t.chunks().iter().map(|c| c.text()).collect();
                if !text.trim().is_empty() {
                    out.texts.push((text, Box2::of(t.abs_bounding_box())));
                }
            }
            usvg::Node::Path(p) => {
                let b = Box2::of(p.abs_bounding_box());
                out.paths += 1;
                match stroke_of(p) {
                    Some(FRAME) if points_of(p).len() == 5 => out.frames.push(b),
                    Some(LEGEND_EDGE) => out.legends.push(b),
                    Some(MARKER) => out.markers_at.push((out.paths, b)),
                    Some(c) if DATA.contains(&c) => {
                        out.data.push((b, points_of(p)));
                        out.data_at.push((out.paths, b));
                    }
                    _ => {}
                }
            }
            usvg::Node::Image(_) => {}
        }
    }
}

fn fonts() -> std::sync::Arc<usvg::fontdb::Database> {
    let mut db = usvg::fontdb::Database::new();
    let font = Path::new(env!("CARGO_MANIFEST_DIR")).join("../report/assets/DejaVuSans.ttf");
    db.load_font_data(std::fs::read(&font).expect("the embedded font"));
    db.set_sans_serif_family("DejaVu Sans");
    std::sync::Arc::new(db)
}

fn drawn(svg: &Path) -> Drawn {
    let text = read(svg);
    let options = usvg::Options { fontdb: fonts(), dpi: 72.0, ..Default::default() };
    let tree = usvg::Tree::from_str(&text, &options).unwrap_or_else(|e| panic!("{}: {e}", svg.display()));
    let view_box = text
        .split("viewBox=\"0 0 ")
        .nth(1)
        .and_then(|v| v.split('"').next())
        .and_then(|v| v.split_once(' '))
        .map(|(w, h)| (w.parse().unwrap(), h.parse().unwrap()))
        .unwrap_or_else(|| panic!("{}: no view box", svg.display()));
    let mut out = Drawn { size: (tree.size().width(), tree.size().height()), view_box, ..Drawn::default() };
    walk(tree.root(), &mut out);
    out
}

/// The page of a one-page PDF, in points.
fn media_box(pdf: &Path) -> [f64; 4] {
    let bytes = std::fs::read(pdf).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    let at = text.find("/MediaBox [").unwrap_or_else(|| panic!("{}: no /MediaBox", pdf.display()));
    let inner = &text[at + "/MediaBox [".len()..];
    let inner = &inner[..inner.find(']').unwrap()];
    let v: Vec<f64> = inner.split_whitespace().map(|x| x.parse().unwrap()).collect();
    [v[0], v[1], v[2], v[3]]
}

/// A PNG's width and height (its IHDR).
fn png_size(png: &Path) -> (u32, u32) {
    let b = std::fs::read(png).unwrap();
    assert_eq!(&b[1..4], b"PNG", "{}", png.display());
    (u32::from_be_bytes(b[16..20].try_into().unwrap()), u32::from_be_bytes(b[20..24].try_into().unwrap()))
}

/// Checks one figure of `inches` at `dpi`, drawn as SVG, PNG and PDF from
/// `stem` in `dir`.
fn check_figure(dir: &Path, stem: &str, inches: (f64, f64), dpi: f64, font: f64) {
    let name = |ext: &str| dir.join(format!("{stem}.{ext}"));
    // The page: 3.5 × 2.4 in is 252 × 172.8 pt; at 300 dpi 1050 × 720 pixels.
    let (w, h) = (inches.0 * 72.0, inches.1 * 72.0);
    let page = media_box(&name("pdf"));
    assert!((page[2] - page[0] - w).abs() < 0.01 && (page[3] - page[1] - h).abs() < 0.01, "{stem}.pdf: page {page:?}");
    let pixels = ((inches.0 * dpi).round() as u32, (inches.1 * dpi).round() as u32);
    assert_eq!(png_size(&name("png")), pixels, "{stem}.png");
    let d = drawn(&name("svg"));
    assert!(
        (f64::from(d.size.0) - w).abs() < 0.01 && (f64::from(d.size.1) - h).abs() < 0.01,
        "{stem}.svg: {:?}",
        d.size
    );
    // Coordinates to a tenth of a point (finding: whole units made staircases).
    assert_eq!(d.view_box, ((w * 10.0).round() as f32, (h * 10.0).round() as f32), "{stem}.svg: its units");
    // The text at the size asked for (finding: 9 pt came out at 6.5 pt):
    // ticks and axes at the font size (in tenths of a point), nothing
    // smaller than a subscript's 70 % of it.
    let sizes: Vec<f64> = read(&name("svg"))
        .split("font-size=\"")
        .skip(1)
        .map(|s| s.split('"').next().unwrap().parse().unwrap())
        .collect();
    assert!(sizes.iter().any(|s| (s - font * 10.0).abs() < 0.5), "{stem}.svg: no text at {font} pt: {sizes:?}");
    let least = sizes.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(least >= 0.69 * font * 10.0, "{stem}.svg: text of {} pt", least / 10.0);
    // Event markers behind the data of their plot (finding: a spike hid under them).
    for (m, mb) in &d.markers_at {
        let before = d.data_at.iter().filter(|(_, db)| db.overlaps(mb, 0.0)).all(|(i, _)| i > m);
        assert!(before, "{stem}: an event marker drawn over the data");
    }
    // Every panel has room: at least twice the text's height.
    assert!(!d.frames.is_empty(), "{stem}: no plot frame found");
    for f in &d.frames {
        assert!(
            f.y1 - f.y0 >= 18.0 && f.x1 - f.x0 >= 72.0,
            "{stem}: a panel of {:.1} × {:.1} pt",
            f.x1 - f.x0,
            f.y1 - f.y0
        );
    }
    // No two texts overlap (a tenth of a point of slack for glyphs that touch).
    for (i, (a, ba)) in d.texts.iter().enumerate() {
        for (b, bb) in &d.texts[i + 1..] {
            assert!(!ba.overlaps(bb, 0.1), "{stem}: {a:?} {ba:?} overlaps {b:?} {bb:?}");
        }
        assert!(
            ba.x0 >= -0.1 && ba.y0 >= -0.1 && ba.x1 <= d.size.0 + 0.1 && ba.y1 <= d.size.1 + 0.1,
            "{stem}: {a:?} {ba:?} leaves the page"
        );
    }
    // A legend where there is one to draw (a heat map has a colour bar), data
    // wherever there is a plot: the checks below look at something.
    let wants_legend = !stem.starts_with("sweep-heat") && stem != "sweep-box";
    assert_eq!(d.legends.len(), usize::from(wants_legend), "{stem}: legends");
    assert!(stem.starts_with("sweep-heat") || !d.data.is_empty(), "{stem}: no data found");
    // No data point under a legend (its own swatches aside).
    for l in &d.legends {
        for (b, points) in &d.data {
            if b.within(l) {
                continue;
            }
            if let Some(p) = points.iter().find(|p| l.holds(**p)) {
                panic!("{stem}: the legend {l:?} covers the data point {p:?}");
            }
        }
    }
}

fn figures_in(dir: &Path) -> Vec<String> {
    let mut stems: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.ok()?.path();
            (p.extension()? == "svg").then(|| p.file_stem().unwrap().to_string_lossy().into_owned())
        })
        .collect();
    stems.sort();
    stems
}

fn ok(w: &Work, args: &[&str]) {
    let o = w.run(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    assert!(!stderr(&o).contains("WARN"), "{args:?} warned: {}", stderr(&o));
}

fn with_column<'a>(args: &[&'a str]) -> Vec<&'a str> {
    args.iter().copied().chain(COLUMN).collect()
}

/// Guards the figures a paper takes as they are (finding: `--size 3.5,2.4
/// --font-size 9` collapsed the estimates' panels and overlapped their
/// text, `--size` was not inches, legends covered data): every figure type
/// — the run's five (with many followers and with attacks on links marked
/// too), a sweep's line, heat maps and box plots, a comparison's — drawn at
/// 3.5 × 2.4 in with 9 pt text has a page of 252 × 172.8 pt, a PNG of
/// 1050 × 720 pixels at 300 dpi, panels of room, no two texts overlapping,
/// and no legend over a data point, all read from the files.
#[test]
fn every_figure_at_a_papers_column_size() {
    let w = Work::new();
    let run = ["fig-cpl", "fig-cpl-error", "fig-estimates", "fig-tl", "fig-tl-error"];
    let attack = "attack.actuation=[{ follower = 5, signal = \"0.01*k\" }]";
    let ring = [
        "sim",
        "ring64",
        "--out",
        "ring",
        "--set",
        "topology.n=10",
        "--set",
        "topology.pinned=[1]",
        "--set",
        "follower=[]",
        "--set",
        attack,
        "--steps",
        "120",
    ];
    let line = ["sweep", "paper", "--vary", "twin_control.gamma=0.2:1.0:0.2", "--steps", "300", "--out", "line"];
    let grid = [
        "sweep",
        "paper-random-dos",
        "--vary",
        "twin_control.gamma=0.3,0.6",
        "--vary",
        "twin_control.lambda=0.5,1,2",
        "--seeds",
        "1..3",
        "--steps",
        "300",
        "--out",
        "grid",
    ];
    let cases: [(&str, &[&str], &[&str]); 6] = [
        ("paper", &["sim", "paper", "--out", "paper"], &run),
        // Attacks on links: event labels above the axes, another shading.
        ("fdi", &["sim", "paper-fdi", "--out", "fdi"], &run),
        // Ten followers, one attacked: their colours as one entry.
        ("ring", &ring, &run),
        ("line", &line, &["sweep-bounds"]),
        ("grid", &grid, &["sweep-box", "sweep-heat-cpl", "sweep-heat-tl"]),
        ("cmp", &["compare", "--ablation", "paper", "--out", "cmp"], &["compare-cpl", "compare-tl"]),
    ];
    for (dir, args, stems) in cases {
        ok(&w, &with_column(args));
        assert_eq!(figures_in(&w.path(dir)), *stems, "{dir}: the figures drawn");
        for stem in stems {
            check_figure(&w.path(dir), stem, (3.5, 2.4), 300.0, 9.0);
        }
    }
    // A tick at every value varied, two values too (finding: two values, one tick).
    let heat: String = drawn(&w.path("grid/sweep-heat-tl.svg")).texts.into_iter().map(|(t, _)| t + "|").collect();
    for v in ["|0.3|", "|0.6|", "|0.5|", "|1|", "|2|"] {
        assert!(heat.contains(v), "no tick {v}: {heat}");
    }
    // Lines of the width asked for, in points (tenths of a point in the SVG).
    ok(&w, &["plot", "paper", "--out", "wide", "--line-width", "2", "--format", "svg"]);
    let svg = read(&w.path("wide/fig-cpl.svg"));
    assert!(svg.contains("stroke=\"#1F77B4\" stroke-width=\"20\""), "a follower's 2 pt line");
}

/// The `--size W,H` a refusal names.
fn size_named(why: &str) -> String {
    let at = why.find("(--size ").unwrap_or_else(|| panic!("no size named: {why}"));
    why[at + "(--size ".len()..].split(')').next().unwrap().to_owned()
}

/// Guards the refusal of a size too small for its text (finding: the
/// estimates' panels collapsed to height 0 and the command still exited
/// 0): `sim` refuses before it runs (exit 2, no folder), naming a size;
/// that size draws every figure; `plot` refuses the same way, writes no
/// figure, and the size it names (from the record itself) draws them.
#[test]
fn a_size_too_small_for_its_text_is_refused_with_one_that_fits() {
    let w = Work::new();
    let small = ["--size", "2,1.5", "--font-size", "14"];
    let o = w.run(&[&["sim", "paper", "--out", "s"][..], &small].concat());
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is too small for 14 pt text"), "{}", stderr(&o));
    assert!(!w.path("s").exists(), "a refused run made its folder");
    let fits = size_named(&stderr(&o));
    let o = w.run(&["sim", "paper", "--out", "s", "--size", &fits, "--font-size", "14"]);
    assert!(o.status.success() && !stderr(&o).contains("WARN"), "--size {fits}: {}", stderr(&o));
    assert_eq!(figures_in(&w.path("s")).len(), 5, "every figure at the size named");
    let o = w.run(&[&["plot", "s", "--out", "p"][..], &small].concat());
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!w.path("p").exists() || figures_in(&w.path("p")).is_empty(), "a refused plot drew");
    let fits = size_named(&stderr(&o));
    let o = w.run(&["plot", "s", "--out", "p", "--size", &fits, "--font-size", "14"]);
    assert!(o.status.success() && !stderr(&o).contains("WARN"), "plot --size {fits}: {}", stderr(&o));
}

/// The run figures' sizes when none is asked for.
fn default_inches(stem: &str) -> (f64, f64) {
    if stem == "fig-estimates" { (7.0, 5.6) } else { (7.0, 3.8) }
}

/// Guards the figures of a run with many events, at the default size and
/// at a column's (findings: marker labels overlapped, "DoS start (+2)" over
/// "χ2 set (+6)"; legends covered the leader's dip after the DoS and the
/// −0.586 bound; six followers made a legend of 13 entries cut at the
/// axes): kills and respawns close together and far apart, six followers
/// with one attacked, redrawn by `plot` — no two texts overlap, no legend
/// covers data, markers stay behind the data, and six followers make a
/// legend of at most six entries.
#[test]
fn crowded_runs_keep_labels_apart_and_legends_off_the_data() {
    let w = Work::new();
    let six = [
        "sim",
        "ring64",
        "--out",
        "six",
        "--set",
        "topology.n=6",
        "--set",
        "topology.pinned=[1]",
        "--set",
        "follower=[]",
        "--set",
        "attack.actuation=[{ follower = 3, signal = \"0.01*k\" }]",
        "--steps",
        "600",
    ];
    ok(&w, &six);
    ok(&w, &["sim", "paper", "--out", "paper"]);
    for dir in ["six", "paper"] {
        let events = w.path(&format!("{dir}/events.jsonl"));
        let mut text = read(&events);
        for (k, member) in [(300, "agent-2"), (301, "twin-2"), (303, "agent-3"), (320, "agent-4"), (335, "twin-1")]
            .into_iter()
            .chain((0..12).map(|i| (400 + 9 * i, "agent-1")))
        {
            text.push_str(&format!("{{\"step\":{k},\"event\":\"killed\",\"member\":\"{member}\",\"by\":\"ctl\"}}\n"));
            let respawned = format!(
                "{{\"step\":{k},\"event\":\"respawned\",\"member\":\"{member}\",\"incarnation\":1,\"cause\":\"killed\"}}\n"
            );
            text.push_str(&respawned);
        }
        std::fs::write(&events, text).unwrap();
        ok(&w, &["plot", dir, "--out", &format!("{dir}-default")]);
        ok(&w, &with_column(&["plot", dir, "--out", &format!("{dir}-column")]));
        for stem in ["fig-cpl", "fig-cpl-error", "fig-estimates", "fig-tl", "fig-tl-error"] {
            check_figure(&w.path(&format!("{dir}-default")), stem, default_inches(stem), 150.0, 10.0);
            check_figure(&w.path(&format!("{dir}-column")), stem, (3.5, 2.4), 300.0, 9.0);
        }
    }
    for size in ["default", "column"] {
        let d = drawn(&w.path(&format!("six-{size}/fig-estimates.svg")));
        let legend = d.legends[0];
        let entries = d.texts.iter().filter(|(_, b)| b.within(&legend.grow(0.5))).count();
        assert!(entries <= 6, "six followers' estimates at the {size} size: a legend of {entries} entries");
    }
}

/// The fill of the smallest filled shape under the centre of the text
/// `label` in `svg` (a heat map's cell under its number).
fn fill_under(svg: &Path, label: &str) -> (u8, u8, u8) {
    fn fills(g: &usvg::Group, out: &mut Vec<(Box2, (u8, u8, u8))>) {
        for node in g.children() {
            match node {
                usvg::Node::Group(g) => fills(g, out),
                usvg::Node::Path(p) => {
                    if let Some(usvg::Paint::Color(c)) = p.fill().map(|f| f.paint()) {
                        out.push((Box2::of(p.abs_bounding_box()), (c.red, c.green, c.blue)));
                    }
                }
                _ => {}
            }
        }
    }
    let d = drawn(svg);
    let (_, b) = d.texts.iter().find(|(t, _)| t == label).unwrap_or_else(|| panic!("{}: no {label:?}", svg.display()));
    let centre = ((b.x0 + b.x1) / 2.0, (b.y0 + b.y1) / 2.0);
    let options = usvg::Options { fontdb: fonts(), dpi: 72.0, ..Default::default() };
    let tree = usvg::Tree::from_str(&read(svg), &options).unwrap();
    let mut all = Vec::new();
    fills(tree.root(), &mut all);
    all.into_iter()
        .filter(|(r, _)| r.holds(centre))
        .min_by(|a, b| ((a.0.x1 - a.0.x0) * (a.0.y1 - a.0.y0)).total_cmp(&((b.0.x1 - b.0.x0) * (b.0.y1 - b.0.y0))))
        .map(|(_, c)| c)
        .unwrap_or_else(|| panic!("{}: nothing under {label:?}", svg.display()))
}

/// Guards the heat maps (findings: one near-divergent cell at 22 808 set a
/// log colour scale under which every cell in 0.46–1.5 had one colour; the
/// CPL map said "0 of 6 cells fail" while two CPL conditions failed; the
/// axes said `twin_control.gamma`): the README's sweep colours 0.462 and
/// 1.490 apart and marks the cells beyond its scale; a sweep where two CPL
/// conditions fail at some points names both, counts the cells, names the
/// condition failing everywhere, and labels its axes γ_c, λ_c.
#[test]
fn heat_maps_tell_their_cells_and_conditions_apart() {
    let w = Work::new();
    let readme =
        ["sweep", "paper", "--vary", "twin_control.gamma=0.2:1.0:0.1", "--vary", "twin_control.lambda=0.25,0.5,1,2,4"];
    ok(&w, &[&readme[..], &["--out", "readme"]].concat());
    let heat = w.path("readme/sweep-heat-tl.svg");
    let (a, b) = (fill_under(&heat, "0.462"), fill_under(&heat, "1.490"));
    let distance = |a: (u8, u8, u8), b: (u8, u8, u8)| {
        [(a.0, b.0), (a.1, b.1), (a.2, b.2)]
            .iter()
            .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    assert!(distance(a, b) > 150.0, "0.462 in {a:?} and 1.490 in {b:?}: too alike");
    let texts: String = drawn(&heat).texts.into_iter().map(|(t, _)| t + " ").collect();
    assert!(texts.contains("▲2.3e4") && texts.contains("beyond the colour scale"), "{texts}");

    let cpl = [
        "sweep",
        "paper",
        "--vary",
        "agent_control.gamma=0.4,0.8,3",
        "--vary",
        "agent_control.lambda=1,2",
        "--steps",
        "300",
    ];
    ok(&w, &[&cpl[..], &["--out", "cpl"]].concat());
    let texts: String = drawn(&w.path("cpl/sweep-heat-cpl.svg")).texts.into_iter().map(|(t, _)| t + " ").collect();
    for says in [
        "Theorem 2 (c)",
        "the compensator's gain bound",
        "(4 of 6 cells)",
        "failing everywhere, left out: Theorem 2, proof (R6)",
        "γ",
        "λ",
    ] {
        assert!(texts.contains(says), "the CPL heat map lacks {says:?}: {texts}");
    }
    assert!(!texts.contains("agent_control.gamma"), "the axis by its path: {texts}");
    // The failing side hatched (finding: nothing marked which side fails).
    let hatches = read(&w.path("cpl/sweep-heat-cpl.svg")).matches("stroke=\"#000000\" stroke-width=\"6\"").count();
    assert!(hatches >= 4 * 7, "{hatches} hatch lines for four failing cells");
}

/// Guards the data behind the figures (finding: no way to redraw a figure
/// in one's own tool): beside each figure a CSV, a row per step and a
/// column per line, with the values of `trajectory.csv` bit for bit; the
/// band, the shading and the events marked (an attack's stop too, which
/// has no label on the figure) in their own columns and file.
#[test]
fn the_data_behind_each_figure() {
    let w = Work::new();
    ok(&w, &["sim", "paper-fdi", "--out", "s"]);
    let csv = |name: &str| read(&w.path(&format!("s/{name}")));
    let cpl = csv("fig-cpl.csv");
    let mut lines = cpl.lines();
    assert_eq!(lines.next(), Some("k,y0,y_1,y_2,y_3,y_4,dos,attack_on_links,alarms"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 1001, "a row per step 0..=1000");
    let trajectory = csv("trajectory.csv");
    let head: Vec<&str> = trajectory.lines().next().unwrap().split(',').collect();
    let (k, id, y) = (head.iter().position(|h| *h == "k").unwrap(), 1, head.iter().position(|h| *h == "y").unwrap());
    for line in trajectory.lines().skip(1).filter(|l| l.split(',').nth(k) == Some("500")) {
        let f: Vec<&str> = line.split(',').collect();
        let follower: usize = f[id].parse().unwrap();
        let mine: f64 = rows[500][1 + follower].parse().unwrap();
        let theirs: f64 = f[y].parse().unwrap();
        assert_eq!(mine.to_bits(), theirs.to_bits(), "y_{follower} at k = 500");
    }
    // The attack on links (300..500) is shaded in its column.
    assert_eq!((rows[299][7], rows[300][7], rows[499][7], rows[500][7]), ("0", "1", "1", "0"));
    let error = csv("fig-cpl-error.csv");
    assert!(error.lines().next().unwrap().contains("e_bound"), "the band's column");
    let estimates = csv("fig-estimates.csv");
    assert!(estimates.lines().next().unwrap().contains("dchi_hat_1") && estimates.contains("dchi_4"));
    let events = csv("fig-events.csv");
    assert!(events.contains("300,fdi 0->1\n") && events.contains("500,fdi 0->1 stops\n"), "{events}");
}

/// Guards figures at the edges of their inputs (a review's findings): a
/// claimed bound near f64::MAX once made a sweep's axis infinite and its
/// ticks loop forever; `--size 40,40 --dpi 1200` would allocate 6.9 GB for
/// one PNG; compared runs whose labels differ only in symbols shared one
/// column of the figure's data. Each now ends, refuses or keeps apart.
#[test]
fn figures_at_the_edges_of_their_inputs() {
    let w = Work::new();
    let huge = ["--set", "metrics.claimed={ tl = 0.32, cpl = 1.7e308 }", "--steps", "60", "--out", "sw"];
    ok(&w, &[&["sweep", "paper", "--vary", "twin_control.gamma=0.5,0.6"][..], &huge].concat());
    assert!(w.path("sw/sweep-bounds.svg").exists(), "the sweep's figure");
    ok(&w, &["sim", "paper", "--steps", "60", "--out", "s", "--no-figures"]);
    let o = w.run(&["plot", "s", "--size", "40,40", "--dpi", "1200", "--out", "big"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("million pixels"), "{}", stderr(&o));
    ok(&w, &["sim", "paper", "--steps", "60", "--out", "a", "--no-figures"]);
    ok(&w, &["compare", "s", "a", "--labels", "γ=0.5,λ=0.5", "--out", "c"]);
    let head = read(&w.path("c/compare-cpl.csv")).lines().next().unwrap().to_owned();
    assert_eq!(head.matches("run_").count(), 2, "two runs, two columns: {head}");
}
