//! Which of a model's classes are targets: `class=K`, or `classes=` with
//! indices or names (`classes=car,truck`), names read from the model's
//! `names` metadata as ultralytics writes it (`{0: 'person', 1: 'bicycle',
//! 2: 'car', …}`).
//!
//! The metadata is the model's, so it is read as untrusted text: at most
//! [`MAX_CLASSES`] entries of at most [`MAX_NAME`] bytes each; anything
//! else is "no names", and a `classes=` naming classes then says to give
//! indices instead.

/// The most classes read from a model's names.
pub const MAX_CLASSES: usize = 10_000;
/// The longest class name read, bytes.
pub const MAX_NAME: usize = 256;

/// A class as the user named it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ClassRef {
    Index(u32),
    Name(String),
}

impl ClassRef {
    /// A number is an index, anything else a name.
    pub fn parse(v: &str) -> ClassRef {
        match v.parse() {
            Ok(i) => ClassRef::Index(i),
            Err(_) => ClassRef::Name(v.to_owned()),
        }
    }
}

/// `{0: 'person', 1: "bicycle", …}` → index and name, in index order; none
/// if the text is not such a map within the caps.
pub fn parse_names(text: &str) -> Option<Vec<(u32, String)>> {
    let inner = text.trim().strip_prefix('{')?.strip_suffix('}')?;
    let mut out: Vec<(u32, String)> = Vec::new();
    let mut rest = inner.trim_start();
    while !rest.is_empty() {
        if out.len() == MAX_CLASSES {
            return None;
        }
        let (key, after) = rest.split_once(':')?;
        let index: u32 = key.trim().parse().ok()?;
        let after = after.trim_start();
        let quote = after.chars().next().filter(|c| *c == '\'' || *c == '"')?;
        let body = &after[1..];
        let end = body.find(quote)?;
        let name = &body[..end];
        if name.len() > MAX_NAME {
            return None;
        }
        out.push((index, name.to_owned()));
        rest = body[end + 1..].trim_start();
        rest = rest.strip_prefix(',').unwrap_or(rest).trim_start();
    }
    out.sort_by_key(|(i, _)| *i);
    Some(out)
}

/// The class indices `wanted` names, given the model's `names` metadata
/// (if any); none named means class 0.
pub fn resolve(wanted: &[ClassRef], names: Option<&str>) -> Result<Vec<u32>, String> {
    if wanted.is_empty() {
        return Ok(vec![0]);
    }
    let table = names.and_then(parse_names);
    let mut out = Vec::with_capacity(wanted.len());
    for w in wanted {
        let index = match w {
            ClassRef::Index(i) => *i,
            ClassRef::Name(n) => {
                let Some(table) = &table else {
                    return Err(format!(
                        "classes= names `{n}`, and the model carries no class names \
                         (`names` metadata); give class indices instead, e.g. classes=2,7"
                    ));
                };
                match table.iter().find(|(_, name)| name == n) {
                    Some((i, _)) => *i,
                    None => {
                        let known: Vec<&str> =
                            table.iter().take(20).map(|(_, n)| n.as_str()).collect();
                        let more = if table.len() > 20 { ", …" } else { "" };
                        return Err(format!(
                            "the model has no class `{n}`; its classes: {}{more}",
                            known.join(", ")
                        ));
                    }
                }
            }
        };
        if !out.contains(&index) {
            out.push(index);
        }
    }
    out.sort_unstable();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const COCO_HEAD: &str = "{0: 'person', 1: 'bicycle', 2: 'car', 3: 'motorcycle', 7: \"truck\"}";

    #[test]
    fn ultralytics_names_are_read() {
        let t = parse_names(COCO_HEAD).unwrap();
        assert_eq!(t.len(), 5);
        assert_eq!(t[2], (2, "car".to_string()));
        assert_eq!(t[4], (7, "truck".to_string()));
        assert_eq!(parse_names("{}"), Some(vec![]));
        assert_eq!(parse_names("{0: 'a', 1: 'b',}").unwrap().len(), 2);
        for bad in ["", "[0, 1]", "{0: car}", "{x: 'car'}", "{0: 'car"] {
            assert_eq!(parse_names(bad), None, "{bad}");
        }
        let long = format!("{{0: '{}'}}", "x".repeat(MAX_NAME + 1));
        assert_eq!(parse_names(&long), None);
    }

    #[test]
    fn classes_resolve_by_name_or_index() {
        let want = [ClassRef::parse("car"), ClassRef::parse("truck")];
        assert_eq!(resolve(&want, Some(COCO_HEAD)), Ok(vec![2, 7]));
        assert_eq!(
            resolve(&[ClassRef::parse("7"), ClassRef::parse("2")], None),
            Ok(vec![2, 7])
        );
        assert_eq!(resolve(&[], None), Ok(vec![0]));
        let e = resolve(&[ClassRef::parse("bus")], Some(COCO_HEAD)).unwrap_err();
        assert!(
            e.contains("no class `bus`") && e.contains("person, bicycle, car"),
            "{e}"
        );
        let e = resolve(&want, None).unwrap_err();
        assert!(
            e.contains("carries no class names") && e.contains("classes=2,7"),
            "{e}"
        );
    }
}
