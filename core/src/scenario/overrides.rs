//! `--set PATH=VALUE`: a TOML value put at a path of the scenario's tree
//! before the tree is read. A path is keys joined by dots (`a.b`), list
//! elements by index from 0 (`follower[2].y0`) or by the value of one of
//! their fields (`follower[id=3].plant`, `attack.actuation[follower=2].signal`).

use super::spans::OwnedSeg;

/// One step of an override's path.
#[derive(Debug, Clone, PartialEq)]
enum Step {
    Key(String),
    Index(usize),
    /// The element whose field equals the value.
    Where(String, toml::Value),
}

/// Splits `PATH=VALUE` at the first `=` outside brackets (a selector's
/// `=` belongs to the path: `follower[id=3].y0=0.5`).
pub fn split_assignment(s: &str) -> Option<(&str, &str)> {
    let mut depth = 0usize;
    for (i, c) in s.char_indices() {
        match c {
            '[' => depth += 1,
            ']' => depth = depth.saturating_sub(1),
            '=' if depth == 0 => return Some((&s[..i], &s[i + 1..])),
            _ => {}
        }
    }
    None
}

/// A value as `--set` reads it: TOML (`3`, `true`, `"x"`, `[1, 2]`,
/// `{ a = 1 }`), else a bare word as a string (`--set name=demo`).
pub(super) fn value(text: &str) -> toml::Value {
    match toml::from_str::<toml::Table>(&format!("v = {text}")) {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(text.to_owned())),
        Err(_) => toml::Value::String(text.to_owned()),
    }
}

/// Most steps (keys, indexes and selectors) a path may have. The scenario's
/// deepest field has 6 (`attack.dos.targeted[0].intervals[1]`); each step
/// beyond is a table to make and write back (12 000 once took 3.5 GB, then
/// overflowed the stack).
pub const MAX_PATH_STEPS: usize = 16;

/// The steps of `path`, counted in one pass without parsing it: a key
/// between dots, and each `[…]`.
fn count_steps(path: &str) -> usize {
    let (mut n, mut depth) = (1usize, 0usize);
    for c in path.chars() {
        match c {
            '[' => {
                n += usize::from(depth == 0);
                depth += 1;
            }
            ']' => depth = depth.saturating_sub(1),
            '.' if depth == 0 => n += 1,
            _ => {}
        }
    }
    n
}

/// Why a text is not a field path.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PathError {
    /// More steps than [`MAX_PATH_STEPS`].
    #[error(
        "`{path}` has {steps} steps: a field path has at most {MAX_PATH_STEPS} (keys, indexes and selectors; the scenario's deepest field has 6)"
    )]
    TooDeep {
        /// The path, abbreviated when long.
        path: String,
        /// How many steps it has.
        steps: usize,
    },
    /// A step that is not well formed.
    #[error(
        "`{path}` is not a field path ({fault}); e.g. `twin_control.gamma`, `follower[2].y0`, `follower[id=3].plant`"
    )]
    Malformed {
        /// The path, abbreviated when long.
        path: String,
        /// What is wrong with it.
        fault: PathFault,
    },
    /// No step at all.
    #[error("--set needs a key, as in `twin_layer=false`")]
    Empty,
}

/// What is wrong with a step of a field path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PathFault {
    /// A key is empty (`a..b`, `.a`, `[0]`).
    #[error("a name is missing")]
    MissingName,
    /// A `[` without its `]`.
    #[error("a `[` is not closed")]
    Unclosed,
    /// A selector `[=3]` without the field it compares.
    #[error("a selector needs a field, as in `[id=3]`")]
    SelectorWithoutField,
    /// An index that is not a whole number from 0.
    #[error("an index is a whole number from 0")]
    BadIndex,
    /// A path ending with `.`.
    #[error("it ends with a dot")]
    TrailingDot,
    /// Something other than `.`, `[` or the end after a `]`.
    #[error("a `]` must be followed by `.`, `[` or the end")]
    AfterBracket,
}

/// Checks a path as `--set` and `--vary` take it, before anything is built
/// from it: at most [`MAX_PATH_STEPS`] steps, each well formed.
pub fn check_path(path: &str) -> Result<(), PathError> {
    steps(path).map(|_| ())
}

fn steps(path: &str) -> Result<Vec<Step>, PathError> {
    let n = count_steps(path);
    if n > MAX_PATH_STEPS {
        return Err(PathError::TooDeep { path: super::validate::abbreviated(path), steps: n });
    }
    let bad = |fault| PathError::Malformed { path: super::validate::abbreviated(path), fault };
    let mut out = Vec::new();
    let mut rest = path;
    while !rest.is_empty() {
        let end = rest.find(['.', '[']).unwrap_or(rest.len());
        let (name, tail) = rest.split_at(end);
        if name.is_empty() {
            return Err(bad(PathFault::MissingName));
        }
        out.push(Step::Key(name.to_owned()));
        rest = tail;
        while let Some(inner) = rest.strip_prefix('[') {
            let close = inner.find(']').ok_or_else(|| bad(PathFault::Unclosed))?;
            let selector = inner[..close].trim();
            out.push(match selector.split_once('=') {
                Some((field, v)) if !field.trim().is_empty() => Step::Where(field.trim().to_owned(), value(v.trim())),
                Some(_) => return Err(bad(PathFault::SelectorWithoutField)),
                None => Step::Index(selector.parse().map_err(|_| bad(PathFault::BadIndex))?),
            });
            rest = &inner[close + 1..];
        }
        match rest.strip_prefix('.') {
            Some("") => return Err(bad(PathFault::TrailingDot)),
            Some(next) => rest = next,
            None if rest.is_empty() => {}
            None => return Err(bad(PathFault::AfterBracket)),
        }
    }
    if out.is_empty() {
        return Err(PathError::Empty);
    }
    Ok(out)
}

fn describe(path: &[OwnedSeg]) -> String {
    super::spans::render_owned(path)
}

/// Why a `--set` value cannot be put at its path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(super) enum SetError {
    /// The path itself is not a field path.
    #[error(transparent)]
    Path(#[from] PathError),
    /// A key of the path is under a value that is not a table.
    #[error("`{here}` is not a table, so `{path}` cannot be set")]
    NotATable {
        /// Where the path reached a value that is not a table.
        here: String,
        /// The whole path, as given.
        path: String,
    },
    /// An index or a selector follows a key the scenario does not have.
    #[error("the scenario has no `{list}` list to select from")]
    NoList {
        /// The missing list's path.
        list: String,
    },
    /// An index or a selector is under a value that is not a list.
    #[error("`{here}` is not a list, so `{path}` cannot be set")]
    NotAList {
        /// Where the path reached a value that is not a list.
        here: String,
        /// The whole path, as given.
        path: String,
    },
    /// An index past the list's end (lists are not extended).
    #[error("{}", out_of_range(here, *len, *index))]
    OutOfRange {
        /// The list's path.
        here: String,
        /// How many entries it has.
        len: usize,
        /// The index asked for.
        index: usize,
    },
    /// No entry of the list has the selector's value.
    #[error("no entry of `{here}` has {field} = {wanted}{}", they_have(have))]
    NoMatch {
        /// The list's path.
        here: String,
        /// The field the selector compares.
        field: String,
        /// The value it looks for.
        wanted: toml::Value,
        /// The values of that field the entries have.
        have: Vec<String>,
    },
}

fn out_of_range(here: &str, len: usize, index: usize) -> String {
    match len {
        0 => format!("`{here}` is empty, so `{here}[{index}]` does not exist"),
        len => format!("`{here}` has {len} entries, [0] to [{}]: `{here}[{index}]` does not exist", len - 1),
    }
}

fn they_have(have: &[String]) -> String {
    if have.is_empty() { String::new() } else { format!(" (they have {})", have.join(", ")) }
}

/// Puts `value` at `path` in `table`; returns the path as the scenario's
/// messages name it (selectors resolved to indexes: `follower[2].plant`).
/// Tables on the way are made when missing; list elements must exist.
pub(super) fn set(table: &mut toml::Table, path: &str, value: toml::Value) -> Result<Vec<OwnedSeg>, SetError> {
    let steps = steps(path)?;
    let mut root = toml::Value::Table(std::mem::take(table));
    let result = put(&mut root, &steps, value, path);
    if let toml::Value::Table(t) = root {
        *table = t;
    }
    result
}

fn put(root: &mut toml::Value, steps: &[Step], value: toml::Value, path: &str) -> Result<Vec<OwnedSeg>, SetError> {
    let mut node = root;
    let mut at: Vec<OwnedSeg> = Vec::new();
    let mut value = Some(value);
    for (i, step) in steps.iter().enumerate() {
        let last = i + 1 == steps.len();
        let index = match step {
            Step::Key(k) => {
                let here = describe(&at);
                let toml::Value::Table(t) = node else {
                    return Err(SetError::NotATable { here, path: path.to_owned() });
                };
                at.push(OwnedSeg::Key(k.clone()));
                if last {
                    t.insert(k.clone(), value.take().expect("set once"));
                    return Ok(at);
                }
                node = match steps[i + 1] {
                    Step::Key(_) => t.entry(k.clone()).or_insert_with(|| toml::Value::Table(toml::Table::new())),
                    _ => t.get_mut(k).ok_or_else(|| SetError::NoList { list: describe(&at) })?,
                };
                continue;
            }
            Step::Index(n) => {
                let here = describe(&at);
                let toml::Value::Array(a) = &*node else {
                    return Err(SetError::NotAList { here, path: path.to_owned() });
                };
                if *n >= a.len() {
                    return Err(SetError::OutOfRange { here, len: a.len(), index: *n });
                }
                *n
            }
            Step::Where(field, wanted) => {
                let here = describe(&at);
                let toml::Value::Array(a) = &*node else {
                    return Err(SetError::NotAList { here, path: path.to_owned() });
                };
                match a.iter().position(|e| e.get(field) == Some(wanted)) {
                    Some(n) => n,
                    None => {
                        let have = a.iter().filter_map(|e| e.get(field)).map(ToString::to_string).collect();
                        return Err(SetError::NoMatch { here, field: field.clone(), wanted: wanted.clone(), have });
                    }
                }
            }
        };
        let toml::Value::Array(a) = node else { unreachable!("checked above") };
        at.push(OwnedSeg::Index(index));
        if last {
            a[index] = value.take().expect("set once");
            return Ok(at);
        }
        node = &mut a[index];
    }
    unreachable!("a path has at least one step, and the last returns")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tree() -> toml::Table {
        toml::from_str(
            "steps = 5\n[twin_control]\ngamma = 0.6\n[[follower]]\nid = 1\ny0 = 0.0\n[[follower]]\nid = 3\ny0 = 0.0\n\
             [[attack.actuation]]\nfollower = 3\nsignal = \"k\"\n",
        )
        .unwrap()
    }

    /// Guards the override paths: keys, indexes, selectors by a field's
    /// value, and the name each resolves to.
    #[test]
    fn paths_reach_every_field() {
        let mut t = tree();
        let at = set(&mut t, "follower[1].y0", value("0.5")).unwrap();
        assert_eq!(describe(&at), "follower[1].y0");
        assert_eq!(t["follower"][1]["y0"].as_float(), Some(0.5));
        let at = set(&mut t, "follower[id=3].plant", value("\"u\"")).unwrap();
        assert_eq!(describe(&at), "follower[1].plant");
        let at = set(&mut t, "attack.actuation[follower=3].signal", value("0.1*k")).unwrap();
        assert_eq!(describe(&at), "attack.actuation[0].signal");
        assert_eq!(t["attack"]["actuation"][0]["signal"].as_str(), Some("0.1*k"));
        set(&mut t, "metrics.transient", value("100")).unwrap();
        assert_eq!(split_assignment("follower[id=3].y0=0.5"), Some(("follower[id=3].y0", "0.5")));
        assert_eq!(split_assignment("a.b=c=d"), Some(("a.b", "c=d")));
        assert_eq!(split_assignment("follower[id=3]"), None);
        assert_eq!(t["metrics"]["transient"].as_integer(), Some(100));
    }

    /// Guards the refusals: each names the path and what is there.
    #[test]
    fn bad_paths_say_why() {
        let mut t = tree();
        let why = |t: &mut toml::Table, p: &str| set(t, p, value("1")).unwrap_err().to_string();
        assert!(why(&mut t, "follower[7].y0").contains("`follower` has 2 entries, [0] to [1]"));
        assert!(why(&mut t, "follower[id=9].y0").contains("no entry of `follower` has id = 9 (they have 1, 3)"));
        assert!(why(&mut t, "steps.x").contains("`steps` is not a table"));
        assert!(why(&mut t, "steps[0]").contains("`steps` is not a list"));
        assert!(why(&mut t, "leader[0].x").contains("no `leader` list"));
        assert!(why(&mut t, "follower[x].y0").contains("an index is a whole number"));
        assert!(why(&mut t, "follower[0.y0").contains("not closed"));
        assert!(why(&mut t, "a..b").contains("a name is missing"));
    }

    /// Guards finding 7 of issue 20: a path of 12 000 steps (`x.a.a…`) is
    /// refused by its count, before a table is built (it once took 3.5 GB,
    /// then overflowed the stack), whether in brackets or dots; the limit
    /// itself is taken, and a selector's dots do not count.
    #[test]
    fn a_path_of_too_many_steps_is_refused_before_it_is_built() {
        let mut t = tree();
        let long = format!("x{}", ".a".repeat(12_000));
        let why = set(&mut t, &long, value("1")).unwrap_err().to_string();
        assert!(why.contains("12001 steps") && why.contains(&format!("at most {MAX_PATH_STEPS}")), "{why}");
        assert!(why.len() < 400, "the message repeats the whole path: {} bytes", why.len());
        assert!(
            check_path(&format!("follower{}", "[0]".repeat(12_000))).unwrap_err().to_string().contains("12001 steps")
        );
        assert!(!t.contains_key("x"), "a refused path changed the tree");
        let deepest = format!("x{}", ".a".repeat(MAX_PATH_STEPS - 1));
        set(&mut t, &deepest, value("1")).unwrap();
        assert!(check_path(&format!("{deepest}.a")).is_err());
        assert_eq!(count_steps("attack.actuation[follower=2.5].signal"), 4);
    }
}
