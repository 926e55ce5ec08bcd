//! Which key a TOML deserialization error is about.
//!
//! `toml`'s errors carry a byte span and show the offending source line, which names the key only
//! when key and value share that line: an element on the third line of a multi-line array
//! (`[0],`) is shown without `speed_limit_kmh`. [`locate`] walks the document's spanned tree to
//! the deepest key or array element whose text contains the span, so the line and pipeline
//! parsers can name the key like every other rejection (`section up-1: speed_limit_kmh[2]: ...`).

use std::fmt;

use toml::de::{DeTable, DeValue};
use toml::Spanned;

/// One step of a path into a TOML document.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Segment {
    Key(String),
    Index(usize),
}

/// A path such as `grid.sweep."sac.actor_lr"[1]` (keys other than bare words quoted).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct KeyPath(pub Vec<Segment>);

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, s) in self.0.iter().enumerate() {
            match s {
                Segment::Key(k) => {
                    if i > 0 {
                        f.write_str(".")?;
                    }
                    let bare = !k.is_empty()
                        && k.chars()
                            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
                    if bare {
                        f.write_str(k)?;
                    } else {
                        write!(f, "{k:?}")?;
                    }
                }
                Segment::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// A located error: the key path, `toml`'s message without its source excerpt, and where.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Located {
    pub path: KeyPath,
    /// e.g. "invalid type: string \"x\", expected f64 (line 12, column 14)".
    pub problem: String,
}

/// Locates `error` (from deserializing `text`) in the document. `None` when the text is not
/// TOML at all (a syntax error has no key), the error has no span, or no key contains it.
pub fn locate(text: &str, error: &toml::de::Error) -> Option<Located> {
    let span = error.span()?;
    if is_the_whole_document(error) {
        return None;
    }
    let doc = DeTable::parse(text).ok()?;
    let mut path = Vec::new();
    in_table(doc.get_ref(), &span, &mut path);
    if path.is_empty() {
        return None;
    }
    let (line, column) = line_column(text, span.start);
    Some(Located {
        path: KeyPath(path),
        problem: format!(
            "{} (line {line}, column {column})",
            error.message().trim_end()
        ),
    })
}

/// `toml`'s message for an error [`locate`] finds no key for: its source excerpt where that shows
/// the fault (a syntax error), the bare message where the fault is the whole document's (a
/// missing top-level key, whose excerpt would point at the first line).
pub fn unlocated_message(error: &toml::de::Error) -> String {
    if is_the_whole_document(error) {
        format!("{} (top level)", error.message().trim_end())
    } else {
        error.to_string().trim_end().to_string()
    }
}

/// `toml` gives the document root an empty span at 0 (e.g. for a missing top-level table); the
/// span search would otherwise place it in the first key.
fn is_the_whole_document(error: &toml::de::Error) -> bool {
    error.span().is_some_and(|span| span.is_empty())
}

/// The string value at `path` (e.g. a `[[section]]`'s `id`), if there is one.
pub(crate) fn string_at(text: &str, path: &[Segment]) -> Option<String> {
    let doc = DeTable::parse(text).ok()?;
    let (Segment::Key(first), rest) = path.split_first()? else {
        return None;
    };
    let mut v = table_get(doc.get_ref(), first)?;
    for s in rest {
        v = match (s, v) {
            (Segment::Key(key), DeValue::Table(t)) => table_get(t, key)?,
            (Segment::Index(i), DeValue::Array(a)) => a.get(*i)?.get_ref(),
            _ => return None,
        };
    }
    match v {
        DeValue::String(s) => Some(s.to_string()),
        _ => None,
    }
}

fn table_get<'a, 'i>(t: &'a DeTable<'i>, key: &str) -> Option<&'a DeValue<'i>> {
    t.iter()
        .find_map(|(k, v)| (k.get_ref().as_ref() == key).then(|| v.get_ref()))
}

fn contains(outer: &std::ops::Range<usize>, inner: &std::ops::Range<usize>) -> bool {
    outer.start <= inner.start && inner.end <= outer.end && outer.start < outer.end
}

fn in_table(t: &DeTable, span: &std::ops::Range<usize>, path: &mut Vec<Segment>) -> bool {
    for (k, v) in t.iter() {
        if contains(&k.span(), span) {
            path.push(Segment::Key(k.get_ref().to_string()));
            return true;
        }
        if contains(&v.span(), span) {
            path.push(Segment::Key(k.get_ref().to_string()));
            in_value(v, span, path);
            return true;
        }
    }
    // Tables written as `[a]` / `[[a]]` headers span only their header: look inside them too.
    for (k, v) in t.iter() {
        let depth = path.len();
        path.push(Segment::Key(k.get_ref().to_string()));
        if in_children(v.get_ref(), span, path) {
            return true;
        }
        path.truncate(depth);
    }
    false
}

fn in_value(v: &Spanned<DeValue>, span: &std::ops::Range<usize>, path: &mut Vec<Segment>) {
    in_children(v.get_ref(), span, path);
}

fn in_children(v: &DeValue, span: &std::ops::Range<usize>, path: &mut Vec<Segment>) -> bool {
    match v {
        DeValue::Table(t) => in_table(t, span, path),
        DeValue::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                if contains(&e.span(), span) {
                    path.push(Segment::Index(i));
                    in_value(e, span, path);
                    return true;
                }
            }
            for (i, e) in a.iter().enumerate() {
                let depth = path.len();
                path.push(Segment::Index(i));
                if in_children(e.get_ref(), span, path) {
                    return true;
                }
                path.truncate(depth);
            }
            false
        }
        _ => false,
    }
}

/// 1-based line and column (in characters) of byte `at`.
fn line_column(text: &str, at: usize) -> (usize, usize) {
    let before = &text[..at.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn located<T: serde::de::DeserializeOwned + fmt::Debug>(text: &str) -> Located {
        let e = toml::from_str::<T>(text).unwrap_err();
        locate(text, &e).unwrap_or_else(|| panic!("not located: {e}"))
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Doc {
        a: Inner,
        item: Vec<Item>,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        points: Vec<[f64; 2]>,
        x: Option<f64>,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Item {
        id: String,
        length_m: f64,
    }

    const GOOD_ITEMS: &str =
        "[[item]]\nid = \"p\"\nlength_m = 1.0\n[[item]]\nid = \"q\"\nlength_m = 2.0\n";

    #[test]
    fn an_element_of_a_multi_line_array_is_named_by_its_key() {
        let text = format!("[a]\npoints = [\n  [0, 1],\n  [0],\n]\n{GOOD_ITEMS}");
        let l = located::<Doc>(&text);
        assert_eq!(l.path.to_string(), "a.points[1]");
        assert!(l.problem.contains("invalid length 1"), "{}", l.problem);
        assert!(l.problem.ends_with("(line 4, column 3)"), "{}", l.problem);
    }

    #[test]
    fn wrong_types_unknown_and_missing_keys_in_tables_of_an_array() {
        let text =
            format!("[a]\npoints = []\n{GOOD_ITEMS}[[item]]\nid = \"r\"\nlength_m = \"long\"\n");
        let l = located::<Doc>(&text);
        assert_eq!(l.path.to_string(), "item[2].length_m");
        assert_eq!(
            string_at(
                &text,
                &l.path.0[..2]
                    .iter()
                    .cloned()
                    .chain([Segment::Key("id".into())])
                    .collect::<Vec<_>>()
            ),
            Some("r".into())
        );
        let text = format!("[a]\npoints = []\ncolour = 1\n{GOOD_ITEMS}");
        assert_eq!(located::<Doc>(&text).path.to_string(), "a.colour");
        let text = format!("[a]\npoints = []\n{GOOD_ITEMS}[[item]]\nid = \"r\"\n");
        let l = located::<Doc>(&text);
        assert_eq!(l.path.to_string(), "item[2]");
        assert!(
            l.problem.contains("missing field `length_m`"),
            "{}",
            l.problem
        );
    }

    #[test]
    fn a_missing_top_level_key_is_not_pinned_on_the_first_key() {
        // The document lacks `a`: no key of it is at fault, the message names the missing one.
        let e = toml::from_str::<Doc>(GOOD_ITEMS).unwrap_err();
        assert!(e.message().contains("missing field `a`"), "{e}");
        assert_eq!(locate(GOOD_ITEMS, &e), None, "span {:?}", e.span());
        assert_eq!(unlocated_message(&e), "missing field `a` (top level)");
        // A key missing inside a table is still named by that table.
        let text = format!("[a]\nx = 1.0\n{GOOD_ITEMS}");
        let l = located::<Doc>(&text);
        assert_eq!(l.path.to_string(), "a");
        assert!(
            l.problem.contains("missing field `points`"),
            "{}",
            l.problem
        );
    }

    #[test]
    fn dotted_keys_are_quoted() {
        let p = KeyPath(vec![
            Segment::Key("grid".into()),
            Segment::Key("sweep".into()),
            Segment::Key("sac.actor_lr".into()),
            Segment::Index(1),
        ]);
        assert_eq!(p.to_string(), "grid.sweep.\"sac.actor_lr\"[1]");
    }
}
