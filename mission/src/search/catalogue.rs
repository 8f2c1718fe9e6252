//! The store's product catalogue (`config/products.toml`) and the shopping list resolved
//! against it, for the product function of Eq. (1) (`contextslam_core::product_match`).
//!
//! File format (`format_version = 1`): `[[categories]]` with `name` and `aliases` (the words an
//! aisle sign may show for it), and `[[products]]` with `name` (what its tag says), `category`
//! (one of the categories) and `aliases`. A list item resolves to one product (by name or
//! alias) or to a whole category; a category item is satisfied by any of its products' tags.
//!
//! The catalogue is loaded once per process and then lives for the whole process (it is
//! leaked on purpose), so the core's borrowed types can point into it from any thread.

use contextslam_core::product_match::{self as pm, QueryItem};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The committed catalogue.
#[must_use]
pub fn default_catalogue_path() -> PathBuf {
    crate::settings::default_config_path()
        .parent()
        .map_or_else(|| PathBuf::from("config"), Path::to_path_buf)
        .join("products.toml")
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CatalogueFile {
    format_version: u32,
    #[serde(default)]
    categories: Vec<CategoryRow>,
    #[serde(default)]
    products: Vec<ProductRow>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CategoryRow {
    name: String,
    #[serde(default)]
    aliases: Vec<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProductRow {
    name: String,
    category: String,
    #[serde(default)]
    aliases: Vec<String>,
}

/// A catalogue that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CatalogueError {
    /// The file cannot be read.
    #[error("cannot read the catalogue `{}`: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not valid TOML for a catalogue (the message names line, column and field).
    #[error("catalogue `{}`: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// toml's message.
        message: String,
    },
    /// A value is wrong.
    #[error("catalogue `{}`: {field}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Which entry and field.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// The catalogue, loaded.
#[derive(Debug)]
pub struct Catalogue {
    core: pm::Catalogue<'static>,
    /// Where it came from.
    pub path: PathBuf,
}

fn leak_strs(v: Vec<String>) -> &'static [&'static str] {
    let strs: Vec<&'static str> = v
        .into_iter()
        .map(|s| &*Box::leak(s.into_boxed_str()))
        .collect();
    Box::leak(strs.into_boxed_slice())
}

fn leak_str(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}

impl Catalogue {
    /// Reads and checks a catalogue file.
    ///
    /// # Errors
    /// [`CatalogueError`] naming the file, and the line or entry and field at fault.
    pub fn load(path: &Path) -> Result<&'static Catalogue, CatalogueError> {
        let text = std::fs::read_to_string(path).map_err(|source| CatalogueError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Catalogue::parse(&text, path)
    }

    /// Parses and checks catalogue text (`path` is for messages).
    ///
    /// # Errors
    /// As [`Catalogue::load`].
    pub fn parse(text: &str, path: &Path) -> Result<&'static Catalogue, CatalogueError> {
        let file: CatalogueFile = toml::from_str(text).map_err(|e| CatalogueError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let invalid = |field: String, message: &str| CatalogueError::Invalid {
            path: path.to_path_buf(),
            field,
            message: message.to_owned(),
        };
        if file.format_version != 1 {
            return Err(invalid(
                "format_version".into(),
                "must be 1 (the only version this program reads)",
            ));
        }
        let ok_name = |s: &str| {
            let n = pm::NormalizedText::new(s);
            !n.is_empty() && !n.is_truncated() && n.char_count() <= pm::MAX_MATCH_CHARS
        };
        for (i, c) in file.categories.iter().enumerate() {
            if !ok_name(&c.name) {
                return Err(invalid(
                    format!("categories[{i}].name"),
                    "must hold a letter or digit and at most 48 characters",
                ));
            }
            for (j, a) in c.aliases.iter().enumerate() {
                if !ok_name(a) {
                    return Err(invalid(
                        format!("categories[{i}] `{}`: aliases[{j}]", c.name),
                        "must hold a letter or digit and at most 48 characters",
                    ));
                }
            }
            if file.categories[..i].iter().any(|o| o.name == c.name) {
                return Err(invalid(
                    format!("categories[{i}].name `{}`", c.name),
                    "listed twice",
                ));
            }
        }
        for (i, p) in file.products.iter().enumerate() {
            if !ok_name(&p.name) {
                return Err(invalid(
                    format!("products[{i}].name"),
                    "must hold a letter or digit and at most 48 characters",
                ));
            }
            if !file.categories.iter().any(|c| c.name == p.category) {
                return Err(invalid(
                    format!("products[{i}] `{}`: category `{}`", p.name, p.category),
                    "is not one of the [[categories]]",
                ));
            }
            for (j, a) in p.aliases.iter().enumerate() {
                if !ok_name(a) {
                    return Err(invalid(
                        format!("products[{i}] `{}`: aliases[{j}]", p.name),
                        "must hold a letter or digit and at most 48 characters",
                    ));
                }
            }
            if file.products[..i].iter().any(|o| o.name == p.name) {
                return Err(invalid(
                    format!("products[{i}].name `{}`", p.name),
                    "listed twice",
                ));
            }
        }
        let categories: Vec<(&'static str, &'static [&'static str])> = file
            .categories
            .into_iter()
            .map(|c| (leak_str(c.name), leak_strs(c.aliases)))
            .collect();
        let products: Vec<pm::Product<'static>> = file
            .products
            .into_iter()
            .map(|p| pm::Product {
                name: leak_str(p.name),
                category: leak_str(p.category),
                aliases: leak_strs(p.aliases),
            })
            .collect();
        let core = pm::Catalogue {
            products: Box::leak(products.into_boxed_slice()),
            category_aliases: Box::leak(categories.into_boxed_slice()),
        };
        Ok(Box::leak(Box::new(Catalogue {
            core,
            path: path.to_path_buf(),
        })))
    }

    /// The core's view.
    #[must_use]
    pub fn core(&self) -> &pm::Catalogue<'static> {
        &self.core
    }

    /// The product dictionary `P_gr` as words OCR output is filtered by (Context
    /// Identification, §3.2): every name a list may use and every product's category, each once.
    #[must_use]
    pub fn dictionary(&self) -> Vec<&'static str> {
        let mut out: Vec<&'static str> = Vec::new();
        for t in self
            .names()
            .chain(self.core.products.iter().map(|p| p.category))
        {
            if !out.contains(&t) {
                out.push(t);
            }
        }
        out
    }

    /// Every name a list may use: products, their aliases, categories and their aliases.
    fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        let products = self
            .core
            .products
            .iter()
            .flat_map(|p| std::iter::once(p.name).chain(p.aliases.iter().copied()));
        let categories = self
            .core
            .category_aliases
            .iter()
            .flat_map(|(c, a)| std::iter::once(*c).chain(a.iter().copied()));
        products.chain(categories)
    }
}

/// A shopping list that cannot be resolved.
#[derive(Debug, thiserror::Error)]
pub enum QueryError {
    /// Nothing to look for.
    #[error("the shopping list is empty")]
    Empty,
    /// More items than the deliberation tracks.
    #[error("the shopping list has {0} items; at most 32")]
    TooLong(usize),
    /// An item is not in the catalogue.
    #[error("`{item}` (list item {index}) is not a product or category of the catalogue `{}`{suggestion}", catalogue.display())]
    Unknown {
        /// The item.
        item: String,
        /// Its position, from 1.
        index: usize,
        /// The catalogue.
        catalogue: PathBuf,
        /// ", did you mean `…`?" or nothing.
        suggestion: String,
    },
    /// The same item twice.
    #[error("`{0}` is on the list twice")]
    Duplicate(String),
}

/// The shopping list, resolved.
#[derive(Clone, Debug)]
pub struct Query {
    names: Vec<String>,
    items: Vec<QueryItem<'static>>,
    catalogue: &'static Catalogue,
    /// The store's tag database: tag id → the product on it.
    tags: Vec<(u32, String)>,
}

impl Query {
    /// Resolves `list` against `catalogue`; `tags` is the store's tag database.
    ///
    /// # Errors
    /// [`QueryError`] naming the item at fault (and the nearest catalogue name).
    pub fn resolve(
        catalogue: &'static Catalogue,
        list: &[String],
        tags: &[(u32, String)],
    ) -> Result<Query, QueryError> {
        let list: Vec<&str> = list
            .iter()
            .map(|s| s.trim())
            .filter(|s| !s.is_empty())
            .collect();
        if list.is_empty() {
            return Err(QueryError::Empty);
        }
        if list.len() > pm::MAX_QUERY_ITEMS {
            return Err(QueryError::TooLong(list.len()));
        }
        let mut items = Vec::with_capacity(list.len());
        for (i, name) in list.iter().enumerate() {
            let Some(item) = catalogue.core.resolve(name) else {
                let lower = name.to_lowercase();
                let suggestion = catalogue
                    .names()
                    .map(|n| (strsim::jaro_winkler(&lower, &n.to_lowercase()), n))
                    .filter(|(s, _)| *s > 0.8)
                    .max_by(|a, b| a.0.total_cmp(&b.0))
                    .map_or(String::new(), |(_, n)| format!("; did you mean `{n}`?"));
                return Err(QueryError::Unknown {
                    item: (*name).to_owned(),
                    index: i + 1,
                    catalogue: catalogue.path.clone(),
                    suggestion,
                });
            };
            if items.contains(&item) {
                return Err(QueryError::Duplicate((*name).to_owned()));
            }
            items.push(item);
        }
        Ok(Query {
            names: list.iter().map(|s| (*s).to_owned()).collect(),
            items,
            catalogue,
            tags: tags.to_vec(),
        })
    }

    /// Items on the list.
    #[must_use]
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when the list is empty (never, once resolved).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The resolved items, for Eq. (1).
    #[must_use]
    pub fn items(&self) -> &[QueryItem<'static>] {
        &self.items
    }

    /// Item `i` as listed.
    #[must_use]
    pub fn name(&self, i: usize) -> &str {
        self.names.get(i).map_or("", String::as_str)
    }

    /// The catalogue products that satisfy item `i`.
    #[must_use]
    pub fn satisfying_products(&self, i: usize) -> Vec<String> {
        let Some(item) = self.items.get(i) else {
            return Vec::new();
        };
        self.catalogue
            .core
            .products
            .iter()
            .filter(|p| item.is_satisfied_by(p.name))
            .map(|p| p.name.to_owned())
            .collect()
    }

    /// The product on tag `id`, per the store's tag database.
    #[must_use]
    pub fn tag_product(&self, id: u32) -> Option<String> {
        self.tags
            .iter()
            .find(|(t, _)| *t == id)
            .map(|(_, p)| p.clone())
    }

    /// The items that a sighting of tag `id` satisfies.
    #[must_use]
    pub fn items_satisfied_by_tag(&self, id: u32) -> Vec<usize> {
        let Some(product) = self.tag_product(id) else {
            return Vec::new();
        };
        (0..self.items.len())
            .filter(|&i| {
                self.items
                    .get(i)
                    .is_some_and(|q| q.is_satisfied_by(&product))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = r#"
format_version = 1
[[categories]]
name = "tea"
aliases = []
[[categories]]
name = "household"
aliases = ["home care"]
[[products]]
name = "green tea"
category = "tea"
aliases = ["matcha"]
[[products]]
name = "dish soap"
category = "household"
aliases = []
"#;

    #[test]
    fn lists_resolve_to_products_and_categories() {
        let c = Catalogue::parse(TEXT, Path::new("t.toml")).unwrap();
        let tags = vec![(7, "green tea".to_owned()), (8, "dish soap".to_owned())];
        let q = Query::resolve(
            c,
            &["Tea".into(), "matcha".into(), "home care".into()],
            &tags,
        )
        .unwrap();
        assert_eq!(q.len(), 3);
        assert_eq!(q.items_satisfied_by_tag(7), vec![0, 1]);
        assert_eq!(q.items_satisfied_by_tag(8), vec![2]);
        assert_eq!(q.satisfying_products(2), vec!["dish soap".to_owned()]);
        assert!(q.items_satisfied_by_tag(99).is_empty());
    }

    #[test]
    fn bad_lists_and_files_are_named() {
        let c = Catalogue::parse(TEXT, Path::new("t.toml")).unwrap();
        let e = Query::resolve(c, &["green te".into(), "spaghetti".into()], &[]).unwrap_err();
        // "green te" is within the rule of green tea; spaghetti is not in this catalogue.
        assert!(
            e.to_string().contains("spaghetti") && e.to_string().contains("item 2"),
            "{e}"
        );
        let e = Query::resolve(c, &["tea".into(), "TEA".into()], &[]).unwrap_err();
        assert!(matches!(e, QueryError::Duplicate(_)), "{e}");
        assert!(matches!(
            Query::resolve(c, &[], &[]),
            Err(QueryError::Empty)
        ));
        let bad = TEXT.replace("category = \"household\"", "category = \"toys\"");
        let e = Catalogue::parse(&bad, Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("t.toml") && e.contains("toys") && e.contains("products[1]"),
            "{e}"
        );
        let e = Catalogue::parse(
            "format_version = 1\n[[products]]\nnam = 1\n",
            Path::new("u.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("u.toml") && e.contains("line"), "{e}");
    }

    #[test]
    fn the_committed_catalogue_loads() {
        let c = Catalogue::load(&default_catalogue_path()).unwrap();
        assert!(c.core().products.len() >= 96);
    }
}
