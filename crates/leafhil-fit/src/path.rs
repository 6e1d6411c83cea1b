//! Key paths into a model config: `friction.coulomb_n`, `spring.front.leaves[2].thickness_mm`,
//! and wildcards over table keys (`*`) and array elements (`[*]`):
//! `spring.*.leaves[*].thickness_mm`.
//!
//! Owns the path grammar and finding the numbers a path names in a format-preserving TOML
//! document (`toml_edit`), so a fitted value is written where the start value stood, with
//! its comment. It knows nothing of what a key means: the model's own validation says whether
//! a value is allowed.

use std::fmt;

use toml_edit::{DocumentMut, Item, Table, Value};

/// One step of a path.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Seg {
    /// A table key.
    Key(String),
    /// Every key of a table.
    AnyKey,
    /// One array element.
    Index(usize),
    /// Every element of an array.
    AnyIndex,
}

/// A parsed key path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyPath {
    text: String,
    segs: Vec<Seg>,
}

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

fn bare_key(k: &str) -> bool {
    !k.is_empty()
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

impl KeyPath {
    /// Parses `a.b[2].c`, `a.*.b[*].c`; the reason names what is wrong.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut segs = Vec::new();
        for part in text.split('.') {
            let (head, mut rest) = match part.find('[') {
                Some(i) => part.split_at(i),
                None => (part, ""),
            };
            match head {
                "*" => segs.push(Seg::AnyKey),
                k if bare_key(k) => segs.push(Seg::Key(k.to_string())),
                k => {
                    return Err(format!(
                        "`{k}` is not a key (letters, digits, `_`, `-`, or `*` for every key)"
                    ));
                }
            }
            while !rest.is_empty() {
                let close = rest
                    .find(']')
                    .filter(|_| rest.starts_with('['))
                    .ok_or_else(|| format!("`{part}`: an index is written `[N]` or `[*]`"))?;
                let idx = &rest[1..close];
                segs.push(if idx == "*" {
                    Seg::AnyIndex
                } else {
                    Seg::Index(idx.parse::<usize>().map_err(|_| {
                        format!("`[{idx}]` is not an index (a whole number from 0, or `*`)")
                    })?)
                });
                rest = &rest[close + 1..];
            }
        }
        Ok(Self {
            text: text.to_string(),
            segs,
        })
    }

    /// Whether the path has a wildcard (it may name several numbers).
    pub fn is_wild(&self) -> bool {
        self.segs
            .iter()
            .any(|s| matches!(s, Seg::AnyKey | Seg::AnyIndex))
    }

    /// Every number the path names in `doc`, as (concrete path, value), in document order.
    /// A path that names a non-number, or names nothing, is an error that says which.
    pub fn find(&self, doc: &mut DocumentMut) -> Result<Vec<(String, f64)>, String> {
        let mut found = Vec::new();
        let mut bad = None;
        self.visit(doc, &mut |path, v| match number(v) {
            Some(x) => found.push((path.to_string(), x)),
            None => {
                bad.get_or_insert_with(|| format!("`{path}` is {}, not a number", v.type_name()));
            }
        });
        if let Some(b) = bad {
            return Err(b);
        }
        if found.is_empty() {
            return Err(format!(
                "`{self}` names no key of the start config (a key left at its default must be \
                 written there with its start value to be fitted)"
            ));
        }
        Ok(found)
    }

    /// Calls `f` with each value the path names in `doc`.
    pub(crate) fn visit(&self, doc: &mut DocumentMut, f: &mut dyn FnMut(&str, &mut Value)) {
        walk(
            Node::Table(doc.as_table_mut()),
            &self.segs,
            String::new(),
            f,
        );
    }
}

/// A number as TOML writes it: a float or an integer (taken exactly while it fits 2^53).
fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Float(f) => Some(*f.value()),
        Value::Integer(i) => {
            let i = *i.value();
            (i.unsigned_abs() <= 1 << 53).then(|| {
                // Exact: |i| ≤ 2^53.
                #[allow(clippy::cast_precision_loss)]
                let x = i as f64;
                x
            })
        }
        _ => None,
    }
}

/// Writes `x` over the number `v`, keeping its decoration (the comment after it).
pub(crate) fn set_number(v: &mut Value, x: f64) {
    let decor = v.decor().clone();
    *v = Value::from(x);
    *v.decor_mut() = decor;
}

/// A value a design study writes over a config's key: a number, an integer, a switch, a word
/// (`spring.stack = "summed"`).
#[derive(Debug, Clone, PartialEq)]
pub enum Setting {
    /// A float, written as TOML writes one (the shortest text that reads back the same bits).
    Number(f64),
    /// An integer.
    Integer(i64),
    /// A switch.
    Bool(bool),
    /// A string.
    Text(String),
}

impl Setting {
    fn value(&self) -> Value {
        match self {
            Setting::Number(x) => Value::from(*x),
            Setting::Integer(i) => Value::from(*i),
            Setting::Bool(b) => Value::from(*b),
            Setting::Text(t) => Value::from(t.as_str()),
        }
    }
}

/// `text` with each `(path, setting)` written over the values its path names (wildcards
/// allowed, every match set), in order, keeping the rest of the file as it was. A plain path
/// that names no key is added to the table it ends in, when that table is there (a key left at
/// its default); a path into no table is an error that names it. Whether the model takes the
/// value is the model's own check, when the text is built.
pub fn apply(text: &str, settings: &[(String, Setting)]) -> Result<String, String> {
    let mut doc: DocumentMut = text
        .parse()
        .map_err(|e| format!("the config is not TOML: {e}"))?;
    for (path, setting) in settings {
        let p = KeyPath::parse(path).map_err(|e| format!("`{path}`: {e}"))?;
        let mut hits = 0usize;
        p.visit(&mut doc, &mut |_, v| {
            let decor = v.decor().clone();
            *v = setting.value();
            *v.decor_mut() = decor;
            hits += 1;
        });
        if hits == 0 {
            p.insert(&mut doc, setting.value())?;
        }
    }
    Ok(doc.to_string())
}

impl KeyPath {
    /// Adds the key a plain path ends in to the table its other steps name.
    fn insert(&self, doc: &mut DocumentMut, value: Value) -> Result<(), String> {
        let absent = || {
            format!(
                "`{self}` names no key of the config, and no table it could be added to \
                 (a wildcard or an array element must be there already)"
            )
        };
        let Some((Seg::Key(last), parents)) = self.segs.split_last() else {
            return Err(absent());
        };
        let mut table: &mut dyn toml_edit::TableLike = doc.as_table_mut();
        for seg in parents {
            table = match seg {
                Seg::Key(k) => table.get_mut(k).and_then(Item::as_table_like_mut),
                _ => None,
            }
            .ok_or_else(absent)?;
        }
        table.insert(last, Item::Value(value));
        Ok(())
    }
}

enum Node<'a> {
    Item(&'a mut Item),
    Value(&'a mut Value),
    Table(&'a mut Table),
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// The children of `node` that `seg` selects, with their concrete paths.
fn children<'a>(node: Node<'a>, seg: &Seg, prefix: &str) -> Vec<(String, Node<'a>)> {
    let keyed = |k: &str| matches!(seg, Seg::AnyKey) || matches!(seg, Seg::Key(s) if s == k);
    let indexed =
        |i: usize| matches!(seg, Seg::AnyIndex) || matches!(seg, Seg::Index(j) if *j == i);
    match node {
        Node::Table(t) => t
            .iter_mut()
            .filter(|(k, _)| keyed(k.get()))
            .map(|(k, it)| (join(prefix, k.get()), Node::Item(it)))
            .collect(),
        Node::Item(Item::Table(t)) => children(Node::Table(t), seg, prefix),
        Node::Item(Item::Value(v)) => children(Node::Value(v), seg, prefix),
        Node::Item(Item::ArrayOfTables(a)) => a
            .iter_mut()
            .enumerate()
            .filter(|(i, _)| indexed(*i))
            .map(|(i, t)| (format!("{prefix}[{i}]"), Node::Table(t)))
            .collect(),
        Node::Value(Value::InlineTable(t)) => t
            .iter_mut()
            .filter(|(k, _)| keyed(k.get()))
            .map(|(k, v)| (join(prefix, k.get()), Node::Value(v)))
            .collect(),
        Node::Value(Value::Array(a)) => a
            .iter_mut()
            .enumerate()
            .filter(|(i, _)| indexed(*i))
            .map(|(i, v)| (format!("{prefix}[{i}]"), Node::Value(v)))
            .collect(),
        _ => Vec::new(),
    }
}

fn walk(node: Node<'_>, segs: &[Seg], prefix: String, f: &mut dyn FnMut(&str, &mut Value)) {
    let Some((seg, rest)) = segs.split_first() else {
        match node {
            Node::Item(Item::Value(v)) | Node::Value(v) => f(&prefix, v),
            _ => {}
        }
        return;
    };
    for (path, child) in children(node, seg, &prefix) {
        walk(child, rest, path, f);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = r#"
kind = "spring"
[spring]
clamp_length_mm = 180   # U-bolt seat
[spring.front]
leaves = [ { thickness_mm = 15, length_mm = 760 }, { thickness_mm = 14.5, length_mm = 740 } ]
[spring.rear]
leaves = [ { thickness_mm = 16, length_mm = 800 } ]
[[part]]
prefix = "a"
"#;

    fn doc() -> DocumentMut {
        DOC.parse().unwrap()
    }

    #[test]
    fn finds_plain_indexed_and_wild_keys_in_document_order() {
        let mut d = doc();
        let p = KeyPath::parse("spring.clamp_length_mm").unwrap();
        assert_eq!(
            p.find(&mut d).unwrap(),
            vec![("spring.clamp_length_mm".into(), 180.0)]
        );
        let p = KeyPath::parse("spring.front.leaves[1].thickness_mm").unwrap();
        assert_eq!(p.find(&mut d).unwrap()[0].1, 14.5);
        let p = KeyPath::parse("spring.*.leaves[*].thickness_mm").unwrap();
        assert!(p.is_wild());
        let got: Vec<_> = p.find(&mut d).unwrap();
        assert_eq!(
            got,
            vec![
                ("spring.front.leaves[0].thickness_mm".into(), 15.0),
                ("spring.front.leaves[1].thickness_mm".into(), 14.5),
                ("spring.rear.leaves[0].thickness_mm".into(), 16.0),
            ]
        );
    }

    #[test]
    fn refuses_what_is_not_a_number_or_not_there() {
        let mut d = doc();
        let e = KeyPath::parse("kind").unwrap().find(&mut d).unwrap_err();
        assert!(e.contains("string, not a number"), "{e}");
        let e = KeyPath::parse("spring.front.leaves[5].thickness_mm")
            .unwrap()
            .find(&mut d)
            .unwrap_err();
        assert!(e.contains("names no key"), "{e}");
        for bad in ["spring..x", "a[x]", "a[1", "a b", "a]"] {
            assert!(KeyPath::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn settings_overwrite_every_match_add_an_absent_key_and_refuse_a_missing_table() {
        let out = apply(
            DOC,
            &[
                (
                    "spring.*.leaves[*].thickness_mm".into(),
                    Setting::Number(12.5),
                ),
                ("spring.clamp_length_mm".into(), Setting::Integer(150)),
                ("spring.stack".into(), Setting::Text("summed".into())),
            ],
        )
        .unwrap();
        let mut d: DocumentMut = out.parse().unwrap();
        let p = KeyPath::parse("spring.*.leaves[*].thickness_mm").unwrap();
        assert!(p.find(&mut d).unwrap().iter().all(|(_, v)| *v == 12.5));
        assert!(
            out.contains("clamp_length_mm = 150   # U-bolt seat"),
            "{out}"
        );
        assert_eq!(d["spring"]["stack"].as_str(), Some("summed"));
        for bad in ["nothing.here", "spring.front.leaves[7].thickness_mm"] {
            let e = apply(DOC, &[(bad.into(), Setting::Number(1.0))]).unwrap_err();
            assert!(e.contains(bad) && e.contains("no table"), "{e}");
        }
        let e = apply(DOC, &[("a b".into(), Setting::Bool(true))]).unwrap_err();
        assert!(e.contains("`a b`"), "{e}");
        assert!(apply("x = [", &[]).unwrap_err().contains("not TOML"));
    }

    #[test]
    fn a_set_number_keeps_its_comment_and_round_trips() {
        let mut d = doc();
        let p = KeyPath::parse("spring.clamp_length_mm").unwrap();
        let x = 181.123_456_789_012_3_f64;
        p.visit(&mut d, &mut |_, v| set_number(v, x));
        let text = d.to_string();
        assert!(
            text.contains("clamp_length_mm = 181.1234567890123   # U-bolt seat"),
            "{text}"
        );
        let mut back: DocumentMut = text.parse().unwrap();
        assert_eq!(p.find(&mut back).unwrap()[0].1.to_bits(), x.to_bits());
    }
}
