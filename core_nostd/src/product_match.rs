//! The product function `P(·)` of Eq. (1) and aisle interest (§3.6.2): "An aisle is of
//! interest if a product of interest has a Levenshtein distance less than 2 with any context
//! found within the aisle."
//!
//! # The matching rule
//!
//! Both strings are first **normalised** ([`NormalizedText`]): ASCII letters are lower-cased;
//! every character that is not alphanumeric (`char::is_alphanumeric`: ASCII punctuation,
//! spaces, also non-ASCII punctuation and spaces such as `—` or a no-break space) becomes a
//! space; runs of spaces collapse to one; leading and trailing spaces go. Non-ASCII
//! alphanumeric characters are kept as they are (no Unicode case folding: `É` and `é` differ).
//!
//! A term `t` (a product name, an alias, a category name) **matches** a landmark string `s`
//! when, after normalisation, `lev(t, s) < 2`, or `lev(t, w) < 2` for some window `w` of
//! consecutive words of `s` with as many words as `t` has (a one-word term is compared with
//! every word, a two-word term "green tea" with every pair of adjacent words), **and** the
//! match's similarity `φ = 1 − d / max(chars(t), chars(w))` is at least `φ_min`. With the
//! default `φ_min` = 0.7 a 3-letter term like "tea" needs an exact word ("TEE" and "SEA" have
//! `φ = 0.67`), while "CEREA1" matches "cereal" (`φ = 0.83`). `φ` plays the role of the
//! probability `Pr(p_gr | S)` of Eq. (1); the paper's `φ_min = 1` is an exact match. A `φ_min`
//! above 1 or NaN matches nothing; at or below 0 only `d < 2` counts. An empty term (or one of
//! only punctuation) matches nothing.
//!
//! Distances are over chars and bounded: [`levenshtein`] refuses strings longer than
//! [`MAX_MATCH_CHARS`] (the filter's [`TEXT_MAX_BYTES`], so every landmark string fits), and a
//! whole string or window longer than that simply does not match.
//!
//! # Products and the shopping list
//!
//! A [`Catalogue`] (borrowed, no allocation) lists each [`Product`] with its category (the word
//! an aisle sign shows) and aliases; categories may have aliases too ("household" ↔ "home
//! care"). A shopping-list item resolves ([`Catalogue::resolve`]) to one product or to a whole
//! category ([`QueryItem`]). Its [`QueryItem::terms`] are what an aisle's text is matched
//! against: for a product its name, aliases, category and the category's aliases (aisle signs
//! name categories); for a category its name and aliases. The query is a slice of at most
//! [`MAX_QUERY_ITEMS`] items, its result a `u32` bit mask (bit `i` = `query[i]`; items past
//! the 32nd are ignored).

use crate::context_map::TEXT_MAX_BYTES;

/// Longest string (in chars) that [`levenshtein`] compares: the filter's [`TEXT_MAX_BYTES`].
pub const MAX_MATCH_CHARS: usize = TEXT_MAX_BYTES;
/// Capacity of a [`NormalizedText`] in bytes: any [`MAX_MATCH_CHARS`] chars fit.
pub const NORMALIZED_MAX_BYTES: usize = 4 * MAX_MATCH_CHARS;
/// Query items a bit mask holds.
pub const MAX_QUERY_ITEMS: usize = 32;
/// The default similarity threshold `φ_min`.
pub const DEFAULT_PHI_MIN: f32 = 0.7;

// ---------------------------------------------------------------------------------------------
// Normalisation
// ---------------------------------------------------------------------------------------------

/// A string in normal form (see the module doc), in a fixed buffer.
///
/// Overlong input is truncated at a char boundary — the last alphanumeric char that fits in
/// [`NORMALIZED_MAX_BYTES`] bytes, together with the space before it — and flagged
/// ([`NormalizedText::is_truncated`]).
///
/// Invariant: `len ≤ NORMALIZED_MAX_BYTES`; `bytes[..len]` is valid UTF-8 made of
/// alphanumeric chars (no ASCII upper case) and single ASCII spaces between them, with no space
/// at either end. Checked by [`NormalizedText::is_valid`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NormalizedText {
    bytes: [u8; NORMALIZED_MAX_BYTES],
    len: u8,
    truncated: bool,
}

impl Default for NormalizedText {
    fn default() -> Self {
        NormalizedText {
            bytes: [0; NORMALIZED_MAX_BYTES],
            len: 0,
            truncated: false,
        }
    }
}

impl NormalizedText {
    /// The normal form of `s`. Bounded by `s.len()`.
    #[must_use]
    pub fn new(s: &str) -> Self {
        let mut out = NormalizedText::default();
        let mut len = 0usize;
        let mut pending_space = false;
        for c in s.chars() {
            if !c.is_alphanumeric() {
                pending_space = len > 0;
                continue;
            }
            let c = c.to_ascii_lowercase();
            let mut buf = [0u8; 4];
            let enc = c.encode_utf8(&mut buf).as_bytes();
            let need = enc.len().saturating_add(usize::from(pending_space));
            if len.saturating_add(need) > NORMALIZED_MAX_BYTES {
                out.truncated = true;
                break;
            }
            if pending_space {
                if let Some(b) = out.bytes.get_mut(len) {
                    *b = b' ';
                }
                len = len.saturating_add(1);
                pending_space = false;
            }
            for &e in enc {
                if let Some(b) = out.bytes.get_mut(len) {
                    *b = e;
                }
                len = len.saturating_add(1);
            }
        }
        // len ≤ NORMALIZED_MAX_BYTES = 192 fits a u8.
        out.len = len.min(NORMALIZED_MAX_BYTES) as u8;
        out
    }

    /// The normalised string.
    #[must_use]
    pub fn as_str(&self) -> &str {
        self.bytes
            .get(..usize::from(self.len))
            .and_then(|b| core::str::from_utf8(b).ok())
            .unwrap_or("")
    }

    /// True when nothing alphanumeric was left.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True when the input did not fit and was cut.
    #[must_use]
    pub fn is_truncated(&self) -> bool {
        self.truncated
    }

    /// Chars in the normalised string.
    #[must_use]
    pub fn char_count(&self) -> usize {
        self.as_str().chars().count()
    }

    /// Words (0 for the empty string).
    #[must_use]
    pub fn word_count(&self) -> usize {
        if self.is_empty() {
            return 0;
        }
        self.as_str()
            .bytes()
            .filter(|&b| b == b' ')
            .count()
            .saturating_add(1)
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let Some(b) = self.bytes.get(..usize::from(self.len)) else {
            return false;
        };
        let Ok(s) = core::str::from_utf8(b) else {
            return false;
        };
        !s.starts_with(' ')
            && !s.ends_with(' ')
            && !s.contains("  ")
            && s.chars()
                .all(|c| c == ' ' || (c.is_alphanumeric() && !c.is_ascii_uppercase()))
    }
}

// ---------------------------------------------------------------------------------------------
// Levenshtein
// ---------------------------------------------------------------------------------------------

const ROW: usize = MAX_MATCH_CHARS + 1;

/// Levenshtein distance over chars (insertions, deletions and substitutions cost 1); `None`
/// when either string has more than [`MAX_MATCH_CHARS`] chars. Two-row dynamic programme in
/// fixed arrays: at most `MAX_MATCH_CHARS²` steps.
#[must_use]
pub fn levenshtein(a: &str, b: &str) -> Option<u32> {
    let (na, nb) = (a.chars().count(), b.chars().count());
    if na > MAX_MATCH_CHARS || nb > MAX_MATCH_CHARS {
        return None;
    }
    let mut prev = [0u32; ROW];
    let mut cur = [0u32; ROW];
    for (j, p) in prev.iter_mut().enumerate().take(nb.saturating_add(1)) {
        // j ≤ 48.
        *p = j as u32;
    }
    for (i, ca) in a.chars().enumerate() {
        dp_row(&prev, &mut cur, i, ca, b);
        core::mem::swap(&mut prev, &mut cur);
    }
    prev.get(nb).copied()
}

/// One row of the programme: `cur[j + 1]` from `prev` for row `i` (char `ca` of `a`); returns
/// the row's minimum.
fn dp_row(prev: &[u32; ROW], cur: &mut [u32; ROW], i: usize, ca: char, b: &str) -> u32 {
    // i < 48.
    let first = (i as u32).saturating_add(1);
    if let Some(c0) = cur.get_mut(0) {
        *c0 = first;
    }
    let mut row_min = first;
    for (j, cb) in b.chars().enumerate().take(MAX_MATCH_CHARS) {
        let j1 = j.saturating_add(1);
        let diag = prev.get(j).copied().unwrap_or(u32::MAX);
        let up = prev.get(j1).copied().unwrap_or(u32::MAX);
        let left = cur.get(j).copied().unwrap_or(u32::MAX);
        let v = diag
            .saturating_add(u32::from(ca != cb))
            .min(up.saturating_add(1))
            .min(left.saturating_add(1));
        if let Some(c) = cur.get_mut(j1) {
            *c = v;
        }
        row_min = row_min.min(v);
    }
    row_min
}

/// True when `lev(a, b) ≤ k`; stops as soon as a whole row of the programme exceeds `k` (or
/// the lengths differ by more than `k`). False when either string has more than
/// [`MAX_MATCH_CHARS`] chars.
#[must_use]
pub fn levenshtein_within(a: &str, b: &str, k: u32) -> bool {
    let (na, nb) = (a.chars().count(), b.chars().count());
    if na > MAX_MATCH_CHARS || nb > MAX_MATCH_CHARS {
        return false;
    }
    if na.abs_diff(nb) > k as usize {
        return false;
    }
    let mut prev = [0u32; ROW];
    let mut cur = [0u32; ROW];
    for (j, p) in prev.iter_mut().enumerate().take(nb.saturating_add(1)) {
        *p = j as u32;
    }
    for (i, ca) in a.chars().enumerate() {
        if dp_row(&prev, &mut cur, i, ca, b) > k {
            return false;
        }
        core::mem::swap(&mut prev, &mut cur);
    }
    prev.get(nb).is_some_and(|&d| d <= k)
}

// ---------------------------------------------------------------------------------------------
// Matching
// ---------------------------------------------------------------------------------------------

/// `φ` of a candidate, if `d < 2`.
fn candidate_similarity(term: &str, term_chars: usize, w: &str) -> Option<f32> {
    if !levenshtein_within(term, w, 1) {
        return None;
    }
    let d = levenshtein(term, w)?;
    let longest = term_chars.max(w.chars().count()).max(1);
    Some(1.0 - d as f32 / longest as f32)
}

/// The best similarity `φ` over the candidates of the rule (the whole string and every window
/// of as many words as the term) that are within distance 1; `None` when there are none or the
/// term is empty. Bounded by `words(text) · NORMALIZED_MAX_BYTES` plus one bounded distance per
/// candidate.
#[must_use]
pub fn similarity(term: &NormalizedText, text: &NormalizedText) -> Option<f32> {
    if term.is_empty() || text.is_empty() {
        return None;
    }
    let (t, s) = (term.as_str(), text.as_str());
    let t_chars = term.char_count();
    let k = term.word_count();
    let mut best = candidate_similarity(t, t_chars, s);
    let bytes = s.as_bytes();
    // Word starts: 0 and every byte after a space.
    let starts = core::iter::once(0usize).chain(
        bytes
            .iter()
            .enumerate()
            .filter(|&(_, &b)| b == b' ')
            .map(|(i, _)| i.saturating_add(1)),
    );
    for start in starts {
        // The end of the k-th word from `start`: the k-th space after it, or the end.
        let mut words = 0usize;
        let mut end = None;
        for (i, &b) in bytes.iter().enumerate().skip(start) {
            if b == b' ' {
                words = words.saturating_add(1);
                if words == k {
                    end = Some(i);
                    break;
                }
            }
        }
        let end = match end {
            Some(e) => e,
            // Fewer than k spaces left: the window is complete only with exactly k − 1.
            None if words.saturating_add(1) == k => bytes.len(),
            None => break,
        };
        let Some(w) = s.get(start..end) else {
            continue;
        };
        if let Some(phi) = candidate_similarity(t, t_chars, w) {
            best = Some(best.map_or(phi, |b: f32| b.max(phi)));
        }
    }
    best
}

/// The rule of the module doc on normalised strings.
#[must_use]
pub fn matches_normalized(term: &NormalizedText, text: &NormalizedText, phi_min: f32) -> bool {
    similarity(term, text).is_some_and(|phi| phi >= phi_min)
}

/// The rule of the module doc: does `term` match the landmark string `text`?
#[must_use]
pub fn term_matches(term: &str, text: &str, phi_min: f32) -> bool {
    matches_normalized(
        &NormalizedText::new(term),
        &NormalizedText::new(text),
        phi_min,
    )
}

// ---------------------------------------------------------------------------------------------
// Catalogue and query
// ---------------------------------------------------------------------------------------------

/// One product of the store.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Product<'a> {
    /// Its name (also what its tag says).
    pub name: &'a str,
    /// Its category: the word an aisle sign shows.
    pub category: &'a str,
    /// Other names for it.
    pub aliases: &'a [&'a str],
}

/// The product dictionary `P_gr`, borrowed.
///
/// Invariant: every product's name and category normalise to a non-empty string of at most
/// [`MAX_MATCH_CHARS`] chars, as does every category alias. Checked by
/// [`Catalogue::is_valid`] (an invalid entry never panics; it just matches nothing).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Catalogue<'a> {
    /// The products.
    pub products: &'a [Product<'a>],
    /// Category aliases: `(category, its aliases)`.
    pub category_aliases: &'a [(&'a str, &'a [&'a str])],
}

/// A category alias entry: `(category, its aliases)`.
pub type CategoryEntry<'a> = (&'a str, &'a [&'a str]);

/// One resolved shopping-list item.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QueryItem<'a> {
    /// One product.
    Product {
        /// The product.
        product: &'a Product<'a>,
        /// Its category's alias entry, if the catalogue has one.
        category: Option<&'a CategoryEntry<'a>>,
    },
    /// A whole category.
    Category {
        /// The category's name.
        name: &'a str,
        /// Its aliases.
        aliases: &'a [&'a str],
        /// The catalogue's products (to tell which belong to it).
        products: &'a [Product<'a>],
    },
}

fn same_normalized(a: &str, b: &NormalizedText) -> bool {
    let n = NormalizedText::new(a);
    !n.is_empty() && n.as_str() == b.as_str()
}

/// `φ` of the whole-string part of the rule, if it holds at `phi_min`.
fn whole_similarity(a: &str, b: &NormalizedText, phi_min: f32) -> Option<f32> {
    let n = NormalizedText::new(a);
    if n.is_empty() || b.is_empty() {
        return None;
    }
    candidate_similarity(n.as_str(), n.char_count(), b.as_str()).filter(|&phi| phi >= phi_min)
}

impl<'a> Catalogue<'a> {
    /// The alias entry of `category` (matched after normalisation against the entry's name or
    /// any of its aliases).
    #[must_use]
    pub fn category_entry(&self, category: &str) -> Option<&'a CategoryEntry<'a>> {
        let n = NormalizedText::new(category);
        let table: &'a [CategoryEntry<'a>] = self.category_aliases;
        table.iter().find(|(name, aliases)| {
            same_normalized(name, &n) || aliases.iter().any(|a| same_normalized(a, &n))
        })
    }

    fn product_item(&self, product: &'a Product<'a>) -> QueryItem<'a> {
        QueryItem::Product {
            product,
            category: self.category_entry(product.category),
        }
    }

    fn category_item(&self, name: &'a str) -> QueryItem<'a> {
        match self.category_entry(name) {
            Some(&(key, aliases)) => QueryItem::Category {
                name: key,
                aliases,
                products: self.products,
            },
            None => QueryItem::Category {
                name,
                aliases: &[],
                products: self.products,
            },
        }
    }

    /// Resolves a shopping-list item: after normalisation, exactly equal to a product's name or
    /// alias (a product), else to a category's name or alias (a category); else the closest by
    /// the whole-string part of the rule at [`DEFAULT_PHI_MIN`] (products before categories on
    /// a tie, then catalogue order). `None` when nothing matches. Bounded by the catalogue's
    /// size.
    #[must_use]
    pub fn resolve(&self, item: &str) -> Option<QueryItem<'a>> {
        let n = NormalizedText::new(item);
        if n.is_empty() {
            return None;
        }
        let products: &'a [Product<'a>] = self.products;
        let table: &'a [CategoryEntry<'a>] = self.category_aliases;
        for p in products {
            if same_normalized(p.name, &n) || p.aliases.iter().any(|a| same_normalized(a, &n)) {
                return Some(self.product_item(p));
            }
        }
        for &(key, aliases) in table {
            if same_normalized(key, &n) || aliases.iter().any(|a| same_normalized(a, &n)) {
                return Some(QueryItem::Category {
                    name: key,
                    aliases,
                    products,
                });
            }
        }
        for p in products {
            if same_normalized(p.category, &n) {
                return Some(self.category_item(p.category));
            }
        }
        // Fuzzy: the best φ wins; strictly better replaces, so earlier entries win ties.
        let mut best: Option<(f32, QueryItem<'a>)> = None;
        let mut offer = |phi: Option<f32>, item: QueryItem<'a>| {
            if let Some(phi) = phi
                && best.is_none_or(|(b, _)| phi > b)
            {
                best = Some((phi, item));
            }
        };
        for p in products {
            let phi = core::iter::once(p.name)
                .chain(p.aliases.iter().copied())
                .filter_map(|s| whole_similarity(s, &n, DEFAULT_PHI_MIN))
                .reduce(f32::max);
            offer(phi, self.product_item(p));
        }
        for &(key, aliases) in table {
            let phi = core::iter::once(key)
                .chain(aliases.iter().copied())
                .filter_map(|s| whole_similarity(s, &n, DEFAULT_PHI_MIN))
                .reduce(f32::max);
            offer(
                phi,
                QueryItem::Category {
                    name: key,
                    aliases,
                    products,
                },
            );
        }
        for p in products {
            offer(
                whole_similarity(p.category, &n, DEFAULT_PHI_MIN),
                self.category_item(p.category),
            );
        }
        best.map(|(_, item)| item)
    }

    /// True when the type's invariant holds.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let ok = |s: &str| {
            let n = NormalizedText::new(s);
            !n.is_empty() && !n.is_truncated() && n.char_count() <= MAX_MATCH_CHARS
        };
        self.products.iter().all(|p| ok(p.name) && ok(p.category))
            && self
                .category_aliases
                .iter()
                .all(|(k, aliases)| ok(k) && aliases.iter().all(|a| ok(a)))
    }
}

impl<'a> QueryItem<'a> {
    /// The strings an aisle's text is matched against: for a product its name, its aliases, its
    /// category and the category's aliases; for a category its name and aliases.
    pub fn terms(&self) -> impl Iterator<Item = &'a str> + use<'a> {
        let empty: &'a [&'a str] = &[];
        let (first, own, category, entry_name, entry_aliases) = match *self {
            QueryItem::Product { product, category } => (
                product.name,
                product.aliases,
                Some(product.category),
                category.map(|e| e.0),
                category.map_or(empty, |e| e.1),
            ),
            QueryItem::Category { name, aliases, .. } => (name, aliases, None, None, empty),
        };
        core::iter::once(first)
            .chain(own.iter().copied())
            .chain(category)
            .chain(entry_name)
            .chain(entry_aliases.iter().copied())
    }

    /// Whether a product tag the robot saw (a product name, matched exactly after
    /// normalisation, by name or alias) satisfies this item: a product item only by that
    /// product, a category item by any product of the category (its category equal to the
    /// category's name or an alias).
    #[must_use]
    pub fn is_satisfied_by(&self, product_name: &str) -> bool {
        let n = NormalizedText::new(product_name);
        if n.is_empty() {
            return false;
        }
        let named = |p: &Product<'_>| {
            same_normalized(p.name, &n) || p.aliases.iter().any(|a| same_normalized(a, &n))
        };
        match *self {
            QueryItem::Product { product, .. } => named(product),
            QueryItem::Category {
                name,
                aliases,
                products,
            } => {
                let cat = NormalizedText::new(name);
                products.iter().filter(|p| named(p)).any(|p| {
                    let pc = NormalizedText::new(p.category);
                    (!pc.is_empty() && pc.as_str() == cat.as_str())
                        || aliases.iter().any(|a| same_normalized(a, &pc))
                })
            }
        }
    }
}

/// The bits of the first `len` query items (all 32 from 32 on).
#[must_use]
pub fn query_mask(len: usize) -> u32 {
    u32::try_from(len)
        .ok()
        .and_then(|l| 1u32.checked_shl(l))
        .map_or(u32::MAX, |v| v.wrapping_sub(1))
}

/// Eq. (1), `P({text})`: the bit mask of the query items (bit `i` = `query[i]`; items past the
/// [`MAX_QUERY_ITEMS`]th are ignored) of which some term matches `text` by the rule of the
/// module doc at `phi_min`. Bounded by the query's terms times one [`similarity`].
#[must_use]
pub fn product_function(query: &[QueryItem<'_>], text: &str, phi_min: f32) -> u32 {
    // Eq. (1): P({s}) = {p | Pr(p | s) > φ_min}, with φ of the module doc for Pr.
    let text = NormalizedText::new(text);
    product_function_normalized(query, &text, phi_min)
}

fn product_function_normalized(
    query: &[QueryItem<'_>],
    text: &NormalizedText,
    phi_min: f32,
) -> u32 {
    if text.is_empty() {
        return 0;
    }
    let mut bits = 0u32;
    for (i, item) in query.iter().take(MAX_QUERY_ITEMS).enumerate() {
        let hit = item
            .terms()
            .any(|t| matches_normalized(&NormalizedText::new(t), text, phi_min));
        if hit {
            // i < 32.
            bits |= 1u32.checked_shl(i as u32).unwrap_or(0);
        }
    }
    bits
}

/// Aisle interest (§3.6.2): of the items still wanted (`remaining`, a bit mask over `query`),
/// those that some string of the aisle's context matches (Eq. 1 on each). The caller bounds
/// the iterator: it passes the landmarks associated with the aisle (Eq. 20), at most the
/// filter's landmark capacity; the loop stops early once every wanted item is matched.
pub fn aisle_interest<'t>(
    query: &[QueryItem<'_>],
    texts: impl Iterator<Item = &'t str>,
    remaining: u32,
    phi_min: f32,
) -> u32 {
    let wanted = remaining & query_mask(query.len());
    let mut found = 0u32;
    if wanted == 0 {
        return 0;
    }
    for text in texts {
        let t = NormalizedText::new(text);
        found |= product_function_normalized(query, &t, phi_min) & wanted;
        if found == wanted {
            break;
        }
    }
    found
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;
    use std::string::String;
    use std::vec::Vec;

    const PRODUCTS: &[Product<'static>] = &[
        Product {
            name: "green tea",
            category: "tea",
            aliases: &["matcha"],
        },
        Product {
            name: "black tea",
            category: "tea",
            aliases: &[],
        },
        Product {
            name: "corn flakes",
            category: "cereal",
            aliases: &["cornflakes"],
        },
        Product {
            name: "spaghetti",
            category: "pasta",
            aliases: &[],
        },
        Product {
            name: "dish soap",
            category: "home care",
            aliases: &[],
        },
    ];
    const CATEGORY_ALIASES: &[(&str, &[&str])] = &[("household", &["home care", "home"])];
    const CATALOGUE: Catalogue<'static> = Catalogue {
        products: PRODUCTS,
        category_aliases: CATEGORY_ALIASES,
    };

    fn item(name: &str) -> QueryItem<'static> {
        CATALOGUE.resolve(name).unwrap()
    }

    #[test]
    fn normalisation_folds_case_and_punctuation() {
        for (raw, norm) in [
            ("  Cereal  & Oats", "cereal oats"),
            ("CEREAL!", "cereal"),
            ("Green-Tea", "green tea"),
            ("Crème brûlée", "crème brûlée"),
            ("tab\tand\u{a0}nbsp — dash", "tab and nbsp dash"),
            ("", ""),
            ("!!! ... ???", ""),
        ] {
            let n = NormalizedText::new(raw);
            assert_eq!(n.as_str(), norm, "{raw:?}");
            assert!(n.is_valid() && !n.is_truncated());
        }
        assert_eq!(NormalizedText::new("a b  c").word_count(), 3);
        assert_eq!(NormalizedText::new("").word_count(), 0);
        // Overlong input is cut at a char boundary and flagged.
        let long: String = "é".repeat(150);
        let n = NormalizedText::new(&long);
        assert!(n.is_truncated() && n.is_valid());
        assert_eq!(n.char_count(), NORMALIZED_MAX_BYTES / 2);
    }

    #[test]
    fn levenshtein_examples_and_bounds() {
        assert_eq!(levenshtein("kitten", "sitting"), Some(3));
        assert_eq!(levenshtein("", "abc"), Some(3));
        assert_eq!(levenshtein("tea", "tea"), Some(0));
        assert_eq!(levenshtein("cerea1", "cereal"), Some(1));
        assert_eq!(levenshtein("é", "e"), Some(1));
        let long: String = "x".repeat(MAX_MATCH_CHARS + 1);
        assert_eq!(levenshtein(&long, "x"), None);
        assert_eq!(levenshtein("x", &long), None);
        assert!(!levenshtein_within(&long, &long, 100));
        assert!(levenshtein_within("cereal", "cerea1", 1));
        assert!(!levenshtein_within("cereal", "cornflakes", 3));
        let max: String = "y".repeat(MAX_MATCH_CHARS);
        assert_eq!(levenshtein(&max, ""), Some(MAX_MATCH_CHARS as u32));
    }

    #[test]
    fn the_rule_on_the_paper_examples() {
        let phi = DEFAULT_PHI_MIN;
        for text in ["CEREAL", "Cereal", "CEREA1", "cereal!", "  Cereal  & Oats"] {
            assert!(term_matches("cereal", text, phi), "{text}");
        }
        assert!(term_matches("tea", "TEA", phi));
        for text in ["TEE", "SEA"] {
            assert!(!term_matches("tea", text, phi), "{text} at 0.7");
            assert!(term_matches("tea", text, 0.6), "{text} at 0.6");
        }
        // A two-word term against every pair of adjacent words.
        assert!(term_matches("green tea", "ORGANIC GREEN TEA 20 BAGS", phi));
        assert!(!term_matches("green tea", "GREEN APPLE TEA", phi));
        // The whole string, whatever its words.
        assert!(term_matches("green tea", "greentea", phi));
        // φ_min = 1 is an exact match; NaN or above 1 matches nothing.
        assert!(term_matches("tea", "tea", 1.0));
        assert!(!term_matches("cereal", "cerea1", 1.0));
        assert!(!term_matches("tea", "tea", f32::NAN));
        assert!(!term_matches("tea", "tea", 1.5));
    }

    #[test]
    fn empty_and_long_strings_never_match_or_panic() {
        let long: String = "cereal ".repeat(40);
        let punct: String = "!?".repeat(100);
        for (t, s) in [
            ("", "cereal"),
            ("cereal", ""),
            ("...", "cereal"),
            ("cereal", "!!!"),
            ("", ""),
        ] {
            assert!(!term_matches(t, s, 0.0), "{t:?} {s:?}");
        }
        // 200+ characters: the windows still match, the whole string is just too long.
        assert!(term_matches("cereal", &long, DEFAULT_PHI_MIN));
        assert!(!term_matches(&long, "cereal", DEFAULT_PHI_MIN));
        assert!(!term_matches("cereal", &punct, DEFAULT_PHI_MIN));
        let query = [item("tea"), item("pasta")];
        assert_eq!(product_function(&query, &long, DEFAULT_PHI_MIN), 0);
        assert_eq!(product_function(&query, &punct, DEFAULT_PHI_MIN), 0);
        assert_eq!(product_function(&query, "", DEFAULT_PHI_MIN), 0);
    }

    #[test]
    fn catalogue_resolves_products_and_categories() {
        assert!(CATALOGUE.is_valid());
        // A product, by name or alias, with its category's terms.
        let green = item("Green Tea");
        assert!(matches!(green, QueryItem::Product { product, .. } if product.name == "green tea"));
        assert_eq!(
            green.terms().collect::<Vec<_>>(),
            ["green tea", "matcha", "tea"]
        );
        assert!(
            matches!(item("CORNFLAKES"), QueryItem::Product { product, .. } if product.name == "corn flakes")
        );
        // A category, also through its aliases.
        let tea = item("tea");
        assert!(matches!(tea, QueryItem::Category { name: "tea", .. }));
        let household = item("Household");
        assert!(matches!(
            household,
            QueryItem::Category {
                name: "household",
                ..
            }
        ));
        assert_eq!(item("home care"), household);
        assert_eq!(
            household.terms().collect::<Vec<_>>(),
            ["household", "home care", "home"]
        );
        // A product's category through the alias table.
        let soap = item("dish soap");
        assert_eq!(
            soap.terms().collect::<Vec<_>>(),
            ["dish soap", "home care", "household", "home care", "home"]
        );
        // Fuzzy: within the rule, else nothing.
        assert!(
            matches!(item("spagetti"), QueryItem::Product { product, .. } if product.name == "spaghetti")
        );
        assert!(matches!(
            item("cereals"),
            QueryItem::Category { name: "cereal", .. }
        ));
        assert_eq!(CATALOGUE.resolve("caviar"), None);
        assert_eq!(CATALOGUE.resolve("  !! "), None);
        // Satisfaction by a product tag.
        assert!(green.is_satisfied_by("GREEN TEA"));
        assert!(green.is_satisfied_by("matcha"));
        assert!(!green.is_satisfied_by("black tea"));
        assert!(tea.is_satisfied_by("black tea") && tea.is_satisfied_by("green tea"));
        assert!(!tea.is_satisfied_by("spaghetti"));
        assert!(household.is_satisfied_by("dish soap"));
        assert!(!household.is_satisfied_by(""));
        assert!(
            !Catalogue {
                products: &[Product {
                    name: "!!",
                    category: "x",
                    aliases: &[]
                }],
                category_aliases: &[],
            }
            .is_valid()
        );
    }

    #[test]
    fn product_function_and_aisle_interest() {
        let query = [
            item("green tea"),
            item("cereal"),
            item("pasta"),
            item("household"),
        ];
        let phi = DEFAULT_PHI_MIN;
        // "green tea" matches the product item via its name and via its category "tea".
        assert_eq!(product_function(&query, "GREEN TEA", phi), 0b0001);
        assert_eq!(product_function(&query, "TEA", phi), 0b0001);
        assert_eq!(product_function(&query, "Tea & Coffee", phi), 0b0001);
        assert_eq!(product_function(&query, "CEREA1", phi), 0b0010);
        assert_eq!(product_function(&query, "Home Care", phi), 0b1000);
        assert_eq!(product_function(&query, "posters", phi), 0);
        // An aisle sign naming several categories.
        let sign = ["PASTA", "SAUCE", "CEREAL"];
        assert_eq!(
            aisle_interest(&query, sign.iter().copied(), u32::MAX, phi),
            0b0110
        );
        // Only what is still wanted.
        assert_eq!(
            aisle_interest(&query, sign.iter().copied(), 0b0100, phi),
            0b0100
        );
        assert_eq!(aisle_interest(&query, sign.iter().copied(), 0, phi), 0);
        assert_eq!(
            aisle_interest(&query, core::iter::empty(), u32::MAX, phi),
            0
        );
        // Bits beyond the query never appear.
        assert_eq!(
            aisle_interest(&query[..1], sign.iter().copied(), u32::MAX, phi),
            0
        );
        assert_eq!(query_mask(0), 0);
        assert_eq!(query_mask(3), 0b111);
        assert_eq!(query_mask(32), u32::MAX);
        assert_eq!(query_mask(100), u32::MAX);
        // Items past the 32nd are ignored.
        let many = [item("tea"); 40];
        assert_eq!(product_function(&many, "tea", phi), u32::MAX);
    }

    fn word() -> impl Strategy<Value = String> {
        "[a-zA-Z0-9é]{1,8}"
    }

    fn separator() -> impl Strategy<Value = String> {
        "[ !?.,;:&/\\-_]{1,3}".prop_filter("not empty", |s| !s.is_empty())
    }

    proptest! {
        #[test]
        fn levenshtein_is_a_metric(a in "[a-cé]{0,12}", b in "[a-cé]{0,12}", c in "[a-cé]{0,12}") {
            let ab = levenshtein(&a, &b).unwrap();
            let ba = levenshtein(&b, &a).unwrap();
            prop_assert_eq!(ab, ba);
            prop_assert_eq!(levenshtein(&a, &a), Some(0));
            let bc = levenshtein(&b, &c).unwrap();
            let ac = levenshtein(&a, &c).unwrap();
            prop_assert!(ac <= ab + bc);
            let (la, lb) = (a.chars().count() as u32, b.chars().count() as u32);
            prop_assert!(la.abs_diff(lb) <= ab && ab <= la.max(lb));
            for k in 0..4 {
                prop_assert_eq!(levenshtein_within(&a, &b, k), ab <= k);
            }
        }

        #[test]
        fn normalise_is_idempotent_and_valid(s in "\\PC{0,80}") {
            let n = NormalizedText::new(&s);
            prop_assert!(n.is_valid());
            let again = NormalizedText::new(n.as_str());
            prop_assert_eq!(again.as_str(), n.as_str());
            prop_assert!(!again.is_truncated());
        }

        #[test]
        fn normalise_never_panics_on_any_string(s in "\\PC{0,300}") {
            let n = NormalizedText::new(&s);
            prop_assert!(n.is_valid());
            let _ = term_matches(&s, &s, DEFAULT_PHI_MIN);
            let _ = product_function(&[item("tea")], &s, DEFAULT_PHI_MIN);
        }

        #[test]
        fn matching_ignores_ascii_case_and_punctuation_between_words(
            term in proptest::collection::vec(word(), 1..3),
            text in proptest::collection::vec(word(), 1..5),
            seps in proptest::collection::vec(separator(), 6),
            upper in proptest::collection::vec(proptest::bool::ANY, 8),
            phi in 0.0f32..1.0,
        ) {
            let plain_term = term.join(" ");
            let plain_text = text.join(" ");
            let base = term_matches(&plain_term, &plain_text, phi);
            // Any separators between the words, punctuation at the ends, any ASCII case.
            let decorate = |words: &[String], off: usize| {
                let mut s = String::from(seps[off % seps.len()].as_str());
                for (i, w) in words.iter().enumerate() {
                    if i > 0 {
                        s.push_str(&seps[(i + off) % seps.len()]);
                    }
                    let w = if upper[(i + off) % upper.len()] {
                        w.to_ascii_uppercase()
                    } else {
                        w.to_ascii_lowercase()
                    };
                    s.push_str(&w);
                }
                s.push_str(&seps[(off + 1) % seps.len()]);
                s
            };
            prop_assert_eq!(term_matches(&decorate(&term, 0), &decorate(&text, 3), phi), base);
            // A term always matches itself and a text made of it.
            prop_assert!(term_matches(&plain_term, &decorate(&term, 1), phi));
        }

        #[test]
        fn product_function_bits_stay_within_the_query(
            n in 0usize..40,
            text in "\\PC{0,40}",
            phi in -0.5f32..1.5,
        ) {
            let names = ["tea", "cereal", "pasta", "household", "green tea", "spaghetti"];
            let query: Vec<QueryItem<'static>> = (0..n).map(|i| item(names[i % names.len()])).collect();
            let bits = product_function(&query, &text, phi);
            prop_assert_eq!(bits & !query_mask(query.len()), 0);
            let interest = aisle_interest(&query, [text.as_str()].into_iter(), u32::MAX, phi);
            prop_assert_eq!(interest, bits);
        }
    }
}
