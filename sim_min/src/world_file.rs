//! Reading and writing world files: TOML in, a validated [`World`] out, and back.
//!
//! Every error names where it came from (the file, or `builtin:<name>`), and for the TOML
//! the line, the column and the key path (`shelves[3].size`), found from the parser's byte
//! spans. The span helpers are shared with the simulator's configuration file
//! (`sim_config_file`).

use std::path::Path;

use toml::Spanned;
use toml::de::{DeTable, DeValue};

use crate::world::World;

/// Why a world could not be read, checked or written.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The file could not be read.
    #[error("{origin}: cannot read the world file: {source}")]
    Io {
        /// The file.
        origin: String,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The text is not TOML, or its TOML does not have the world's shape.
    #[error("{origin}{}: {}{message}", location(*.line, *.column), key_prefix(.key))]
    Parse {
        /// The file.
        origin: String,
        /// 1-based line, if the parser gave a position.
        line: Option<usize>,
        /// 1-based column (in characters), if the parser gave a position.
        column: Option<usize>,
        /// The key path at the error (`shelves[3].size`), if one could be found.
        key: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// The world parses but breaks a rule of `WORLD_FORMAT.md`.
    #[error("{origin}{}: {}: {message}", location(*.line, None), item_path(.item, .field))]
    Invalid {
        /// The file.
        origin: String,
        /// The item: `world` for top-level keys, else `shelves[3]`, `people[2].motion`, ….
        item: String,
        /// The field of the item (`size`, `front[1]`).
        field: String,
        /// 1-based line of the field (or of its item) in the file, when known.
        line: Option<usize>,
        /// What rule is broken.
        message: String,
    },
    /// Serialising a world to TOML failed.
    #[error("{origin}: cannot write the world as TOML: {message}")]
    Serialize {
        /// The world's name.
        origin: String,
        /// The serialiser's message.
        message: String,
    },
    /// `builtin_worlds::load` was given a name it does not know.
    #[error("no built-in world named `{name}`; the built-in worlds are: {known}")]
    UnknownBuiltin {
        /// The name asked for.
        name: String,
        /// The names there are, comma-separated.
        known: String,
    },
    /// `store_generator::generate_store` was given parameters it cannot build.
    #[error("store parameters: {field}: {message}")]
    Params {
        /// The parameter.
        field: &'static str,
        /// Why.
        message: String,
    },
    /// A generator could not place everything it was asked to (a layout too small or too
    /// crowded for the requested items).
    #[error("{origin}: generator: {message}")]
    Generate {
        /// The world's name.
        origin: String,
        /// What could not be placed.
        message: String,
    },
}

pub(crate) fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

pub(crate) fn key_prefix(key: &Option<String>) -> String {
    match key {
        Some(k) if !k.is_empty() => format!("{k}: "),
        _ => String::new(),
    }
}

fn item_path(item: &str, field: &str) -> String {
    if item == "world" || item.is_empty() {
        field.to_owned()
    } else {
        format!("{item}.{field}")
    }
}

/// 1-based line and column (in characters) of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let before = &text[..end];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// One step of a key path.
#[derive(Clone, Debug, PartialEq)]
enum Step {
    Key(String),
    Index(usize),
}

fn render_path(path: &[Step]) -> String {
    let mut s = String::new();
    for step in path {
        match step {
            Step::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Step::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// The key path of the smallest key or value whose span holds the whole error span `err`
/// (on a tie, the deeper one).
fn path_at(root: &DeTable<'_>, err: core::ops::Range<usize>) -> Option<String> {
    type Best = Option<(usize, Vec<Step>)>;
    fn consider(
        span: &core::ops::Range<usize>,
        err: &core::ops::Range<usize>,
        path: &[Step],
        best: &mut Best,
    ) {
        let holds =
            span.start <= err.start && err.end.max(err.start + 1) <= span.end.max(span.start + 1);
        if holds && best.as_ref().is_none_or(|(len, _)| span.len() <= *len) {
            *best = Some((span.len(), path.to_vec()));
        }
    }
    fn walk_value(
        v: &Spanned<DeValue<'_>>,
        path: &mut Vec<Step>,
        err: &core::ops::Range<usize>,
        best: &mut Best,
    ) {
        consider(&v.span(), err, path, best);
        match v.get_ref() {
            DeValue::Table(t) => walk_table(t, path, err, best),
            DeValue::Array(a) => {
                for (i, item) in a.iter().enumerate() {
                    path.push(Step::Index(i));
                    walk_value(item, path, err, best);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    fn walk_table(
        t: &DeTable<'_>,
        path: &mut Vec<Step>,
        err: &core::ops::Range<usize>,
        best: &mut Best,
    ) {
        for (k, v) in t.iter() {
            path.push(Step::Key(k.get_ref().to_string()));
            consider(&k.span(), err, path, best);
            walk_value(v, path, err, best);
            path.pop();
        }
    }
    let mut best = None;
    walk_table(root, &mut Vec::new(), &err, &mut best);
    best.map(|(_, p)| render_path(&p)).filter(|p| !p.is_empty())
}

/// Byte offset of the key at `path` (or of the deepest existing part of it).
fn offset_of(root: &DeTable<'_>, path: &[Step]) -> Option<usize> {
    let mut table = root;
    let mut array: Option<&[Spanned<DeValue<'_>>]> = None;
    let mut found = None;
    for step in path {
        let value = match (step, array) {
            (Step::Key(k), None) => {
                let (key, value) = table.iter().find(|(key, _)| key.get_ref() == k)?;
                found = Some(key.span().start);
                value
            }
            (Step::Index(i), Some(items)) => {
                let value = items.get(*i)?;
                found = Some(value.span().start);
                value
            }
            _ => return found,
        };
        array = None;
        match value.get_ref() {
            DeValue::Table(t) => table = t,
            DeValue::Array(a) => array = Some(a.as_ref()),
            _ => {}
        }
    }
    found
}

/// Splits `shelves[3].size` / `front[1]` into steps.
fn parse_path(text: &str) -> Vec<Step> {
    let mut steps = Vec::new();
    for part in text.split('.') {
        let mut rest = part;
        if let Some(open) = rest.find('[') {
            let (key, idx) = rest.split_at(open);
            if !key.is_empty() {
                steps.push(Step::Key(key.to_owned()));
            }
            rest = idx;
            while let Some(stripped) = rest.strip_prefix('[') {
                let Some(close) = stripped.find(']') else {
                    break;
                };
                if let Ok(i) = stripped[..close].parse() {
                    steps.push(Step::Index(i));
                }
                rest = &stripped[close + 1..];
            }
        } else if !rest.is_empty() {
            steps.push(Step::Key(rest.to_owned()));
        }
    }
    steps
}

/// Where a TOML error points in `text`: the 1-based line and column of its span, and the key
/// path there when the parsed `root` is known.
pub(crate) fn error_position(
    text: &str,
    root: Option<&DeTable<'_>>,
    e: &toml::de::Error,
) -> (Option<usize>, Option<usize>, Option<String>) {
    let span = e.span();
    let (line, column) = match &span {
        Some(s) => {
            let (l, c) = line_column(text, s.start);
            (Some(l), Some(c))
        }
        None => (None, None),
    };
    let key = match (root, &span) {
        (Some(r), Some(s)) => path_at(r, s.clone()),
        _ => None,
    };
    (line, column, key)
}

/// The 1-based line of the key at `path` (`shelves[3].size`; or of the deepest part of it
/// that exists) in `text`, parsed as `root`.
pub(crate) fn line_of_key(text: &str, root: &DeTable<'_>, path: &str) -> Option<usize> {
    offset_of(root, &parse_path(path)).map(|o| line_column(text, o).0)
}

fn parse_error(
    origin: &str,
    text: &str,
    root: Option<&DeTable<'_>>,
    e: &toml::de::Error,
) -> WorldError {
    let (line, column, key) = error_position(text, root, e);
    WorldError::Parse {
        origin: origin.to_owned(),
        line,
        column,
        key,
        message: e.message().trim().to_owned(),
    }
}

impl World {
    /// Parses a world from TOML and validates it. `origin` names the text in errors (a file
    /// name, `builtin:mixed`, …).
    ///
    /// # Errors
    /// [`WorldError::Parse`] for TOML or shape errors (with line, column and key);
    /// [`WorldError::Invalid`] for a broken rule (with the item, the field and its line).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<World, WorldError> {
        let root = DeTable::parse(text).map_err(|e| parse_error(origin, text, None, &e))?;
        let world =
            <World as serde::Deserialize>::deserialize(toml::de::Deserializer::from(root.clone()))
                .map_err(|e| parse_error(origin, text, Some(root.get_ref()), &e))?;
        match world.validate(origin) {
            Ok(()) => Ok(world),
            Err(WorldError::Invalid {
                origin,
                item,
                field,
                message,
                ..
            }) => {
                let path = if item == "world" {
                    field.clone()
                } else {
                    format!("{item}.{field}")
                };
                let line = line_of_key(text, root.get_ref(), &path);
                Err(WorldError::Invalid {
                    origin,
                    item,
                    field,
                    line,
                    message,
                })
            }
            Err(other) => Err(other),
        }
    }

    /// Reads, parses and validates the world file at `path`.
    ///
    /// # Errors
    /// [`WorldError::Io`] if the file cannot be read, else as [`World::from_toml_str`].
    pub fn load(path: impl AsRef<Path>) -> Result<World, WorldError> {
        let path = path.as_ref();
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            origin: origin.clone(),
            source,
        })?;
        World::from_toml_str(&text, &origin)
    }

    /// The world as TOML in the format [`World::from_toml_str`] reads (without comments).
    ///
    /// # Errors
    /// [`WorldError::Serialize`] if the serialiser refuses a value.
    pub fn to_toml_string(&self) -> Result<String, WorldError> {
        toml::to_string(self).map_err(|e| WorldError::Serialize {
            origin: self.name.clone(),
            message: e.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_column_counts_characters() {
        let t = "ab\ncé = 1\nx";
        assert_eq!(line_column(t, 0), (1, 1));
        assert_eq!(line_column(t, 3), (2, 1));
        assert_eq!(line_column(t, 6), (2, 3));
        assert_eq!(line_column(t, 11), (3, 1));
        assert_eq!(line_column(t, 1000), (3, 2));
    }

    #[test]
    fn paths_split_and_render() {
        let p = parse_path("people[2].motion.points[1]");
        assert_eq!(
            p,
            vec![
                Step::Key("people".into()),
                Step::Index(2),
                Step::Key("motion".into()),
                Step::Key("points".into()),
                Step::Index(1)
            ]
        );
        assert_eq!(render_path(&p), "people[2].motion.points[1]");
    }
}
