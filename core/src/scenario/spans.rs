//! Finding where a field stands in the scenario text, so that every message
//! can say `file:line:col`.

use serde::{Deserialize, Serialize};
use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// A line and column in the scenario text, both from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Location {
    /// Line.
    pub line: usize,
    /// Column (characters).
    pub col: usize,
}

/// One step of a field path: a table key or an array index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seg<'a> {
    /// A key.
    Key(&'a str),
    /// An index.
    Index(usize),
}

impl<'a> From<&'a str> for Seg<'a> {
    fn from(k: &'a str) -> Self {
        Seg::Key(k)
    }
}

impl From<usize> for Seg<'_> {
    fn from(i: usize) -> Self {
        Seg::Index(i)
    }
}

/// A path step that owns its key (a path found in a text, or resolved from
/// an override).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OwnedSeg {
    /// A key.
    Key(String),
    /// An index.
    Index(usize),
}

/// Borrows an owned path as one [`Spans::locate`] takes.
pub fn borrowed(path: &[OwnedSeg]) -> Vec<Seg<'_>> {
    path.iter()
        .map(|s| match s {
            OwnedSeg::Key(k) => Seg::Key(k),
            OwnedSeg::Index(i) => Seg::Index(*i),
        })
        .collect()
}

/// Renders an owned path as `a.b[2].c`.
pub fn render_owned(path: &[OwnedSeg]) -> String {
    render(&borrowed(path))
}

/// Renders a path as `a.b[2].c`.
pub fn render(path: &[Seg<'_>]) -> String {
    let mut out = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Seg::Index(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}

/// The text with its parsed, spanned tree.
pub struct Spans<'t> {
    text: &'t str,
    root: Option<Spanned<DeValue<'t>>>,
}

impl<'t> Spans<'t> {
    /// Parses `text` for spans; on a TOML syntax error there are none.
    pub fn new(text: &'t str) -> Self {
        let root = DeTable::parse(text).ok().map(|t| {
            let span = t.span();
            Spanned::new(span, DeValue::Table(t.into_inner()))
        });
        Self { text, root }
    }

    /// The location of `path`, or of its longest prefix that exists (a missing
    /// field is reported where its table is).
    pub fn locate(&self, path: &[Seg<'_>]) -> Option<Location> {
        let mut node = self.root.as_ref()?;
        let mut best = None;
        for seg in path {
            let next = match seg {
                Seg::Key(k) => node.get_ref().get(*k),
                Seg::Index(i) => node.get_ref().get(*i),
            };
            match next {
                Some(n) => {
                    node = n;
                    best = Some(n.span().start);
                }
                None => break,
            }
        }
        best.map(|offset| self.offset_to_location(offset))
    }

    /// The location of the key that ends `path` (an unknown field is
    /// reported there), else of `path` as [`Spans::locate`] finds it.
    pub fn locate_key(&self, path: &[Seg<'_>]) -> Option<Location> {
        let key_at = (|| {
            let (Seg::Key(last), parents) = path.split_last()? else { return None };
            let mut node = self.root.as_ref()?;
            for seg in parents {
                node = match seg {
                    Seg::Key(k) => node.get_ref().get(*k)?,
                    Seg::Index(i) => node.get_ref().get(*i)?,
                };
            }
            match node.get_ref() {
                DeValue::Table(t) => t.iter().find(|(k, _)| k.get_ref() == last).map(|(k, _)| k.span().start),
                _ => None,
            }
        })();
        key_at.map(|offset| self.offset_to_location(offset)).or_else(|| self.locate(path))
    }

    /// The path of the innermost field whose key or value holds byte
    /// `offset` (where a parse error points), if any. A `[table]` header's
    /// span is the header alone, so every branch is searched.
    pub fn path_at(&self, offset: usize) -> Option<Vec<OwnedSeg>> {
        /// A child: its step, its key's span (for a table's), its value.
        type Child<'n, 't> = (OwnedSeg, Option<std::ops::Range<usize>>, &'n Spanned<DeValue<'t>>);
        fn find(node: &DeValue<'_>, offset: usize, path: &mut Vec<OwnedSeg>) -> bool {
            let children: Vec<Child<'_, '_>> = match node {
                DeValue::Table(t) => {
                    t.iter().map(|(k, v)| (OwnedSeg::Key(k.get_ref().to_string()), Some(k.span()), v)).collect()
                }
                DeValue::Array(a) => a.iter().enumerate().map(|(i, v)| (OwnedSeg::Index(i), None, v)).collect(),
                _ => return false,
            };
            for (seg, key_span, v) in children {
                path.push(seg);
                if key_span.is_some_and(|s| s.contains(&offset)) || find(v.get_ref(), offset, path) {
                    return true;
                }
                if v.span().contains(&offset) {
                    return true;
                }
                path.pop();
            }
            false
        }
        let mut path = Vec::new();
        find(self.root.as_ref()?.get_ref(), offset, &mut path).then_some(path)
    }

    /// Line and column of a byte offset.
    pub fn offset_to_location(&self, offset: usize) -> Location {
        let offset = offset.min(self.text.len());
        let before = &self.text[..offset];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |p| p + 1);
        let col = self.text[line_start..offset].chars().count() + 1;
        Location { line, col }
    }
}
