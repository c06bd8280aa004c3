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

/// Checks a path as `--set` and `--vary` take it, before anything is built
/// from it: at most [`MAX_PATH_STEPS`] steps, each well formed.
pub fn check_path(path: &str) -> Result<(), String> {
    steps(path).map(|_| ())
}

fn steps(path: &str) -> Result<Vec<Step>, String> {
    let n = count_steps(path);
    if n > MAX_PATH_STEPS {
        return Err(format!(
            "`{}` has {n} steps: a field path has at most {MAX_PATH_STEPS} (keys, indexes and selectors; the scenario's deepest field has 6)",
            super::validate::abbreviated(path)
        ));
    }
    let bad = |why: &str| {
        format!(
            "`{}` is not a field path ({why}); e.g. `twin_control.gamma`, `follower[2].y0`, `follower[id=3].plant`",
            super::validate::abbreviated(path)
        )
    };
    let mut out = Vec::new();
    let mut rest = path;
    while !rest.is_empty() {
        let end = rest.find(['.', '[']).unwrap_or(rest.len());
        let (name, tail) = rest.split_at(end);
        if name.is_empty() {
            return Err(bad("a name is missing"));
        }
        out.push(Step::Key(name.to_owned()));
        rest = tail;
        while let Some(inner) = rest.strip_prefix('[') {
            let close = inner.find(']').ok_or_else(|| bad("a `[` is not closed"))?;
            let selector = inner[..close].trim();
            out.push(match selector.split_once('=') {
                Some((field, v)) if !field.trim().is_empty() => Step::Where(field.trim().to_owned(), value(v.trim())),
                Some(_) => return Err(bad("a selector needs a field, as in `[id=3]`")),
                None => Step::Index(selector.parse().map_err(|_| bad("an index is a whole number from 0"))?),
            });
            rest = &inner[close + 1..];
        }
        match rest.strip_prefix('.') {
            Some("") => return Err(bad("it ends with a dot")),
            Some(next) => rest = next,
            None if rest.is_empty() => {}
            None => return Err(bad("a `]` must be followed by `.`, `[` or the end")),
        }
    }
    if out.is_empty() {
        return Err("--set needs a key, as in `twin_layer=false`".to_owned());
    }
    Ok(out)
}

fn describe(path: &[OwnedSeg]) -> String {
    super::spans::render_owned(path)
}

/// Puts `value` at `path` in `table`; returns the path as the scenario's
/// messages name it (selectors resolved to indexes: `follower[2].plant`).
/// Tables on the way are made when missing; list elements must exist.
pub(super) fn set(table: &mut toml::Table, path: &str, value: toml::Value) -> Result<Vec<OwnedSeg>, String> {
    let steps = steps(path)?;
    let mut root = toml::Value::Table(std::mem::take(table));
    let result = put(&mut root, &steps, value, path);
    if let toml::Value::Table(t) = root {
        *table = t;
    }
    result
}

fn put(root: &mut toml::Value, steps: &[Step], value: toml::Value, path: &str) -> Result<Vec<OwnedSeg>, String> {
    let mut node = root;
    let mut at: Vec<OwnedSeg> = Vec::new();
    let mut value = Some(value);
    for (i, step) in steps.iter().enumerate() {
        let last = i + 1 == steps.len();
        let index = match step {
            Step::Key(k) => {
                let here = describe(&at);
                let toml::Value::Table(t) = node else {
                    return Err(format!("`{here}` is not a table, so `{path}` cannot be set"));
                };
                at.push(OwnedSeg::Key(k.clone()));
                if last {
                    t.insert(k.clone(), value.take().expect("set once"));
                    return Ok(at);
                }
                node = match steps[i + 1] {
                    Step::Key(_) => t.entry(k.clone()).or_insert_with(|| toml::Value::Table(toml::Table::new())),
                    _ => t
                        .get_mut(k)
                        .ok_or_else(|| format!("the scenario has no `{}` list to select from", describe(&at)))?,
                };
                continue;
            }
            Step::Index(n) => {
                let here = describe(&at);
                let toml::Value::Array(a) = &*node else {
                    return Err(format!("`{here}` is not a list, so `{path}` cannot be set"));
                };
                if *n >= a.len() {
                    return Err(match a.len() {
                        0 => format!("`{here}` is empty, so `{here}[{n}]` does not exist"),
                        len => {
                            format!("`{here}` has {len} entries, [0] to [{}]: `{here}[{n}]` does not exist", len - 1)
                        }
                    });
                }
                *n
            }
            Step::Where(field, wanted) => {
                let here = describe(&at);
                let toml::Value::Array(a) = &*node else {
                    return Err(format!("`{here}` is not a list, so `{path}` cannot be set"));
                };
                match a.iter().position(|e| e.get(field) == Some(wanted)) {
                    Some(n) => n,
                    None => {
                        let have: Vec<String> =
                            a.iter().filter_map(|e| e.get(field)).map(ToString::to_string).collect();
                        return Err(format!(
                            "no entry of `{here}` has {field} = {wanted}{}",
                            if have.is_empty() { String::new() } else { format!(" (they have {})", have.join(", ")) }
                        ));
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
        let why = |t: &mut toml::Table, p: &str| set(t, p, value("1")).unwrap_err();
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
        let why = set(&mut t, &long, value("1")).unwrap_err();
        assert!(why.contains("12001 steps") && why.contains(&format!("at most {MAX_PATH_STEPS}")), "{why}");
        assert!(why.len() < 400, "the message repeats the whole path: {} bytes", why.len());
        assert!(check_path(&format!("follower{}", "[0]".repeat(12_000))).unwrap_err().contains("12001 steps"));
        assert!(!t.contains_key("x"), "a refused path changed the tree");
        let deepest = format!("x{}", ".a".repeat(MAX_PATH_STEPS - 1));
        set(&mut t, &deepest, value("1")).unwrap();
        assert!(check_path(&format!("{deepest}.a")).is_err());
        assert_eq!(count_steps("attack.actuation[follower=2.5].signal"), 4);
    }
}
