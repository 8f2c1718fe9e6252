//! Keeps `docs/TRACEABILITY.md` true.
//!
//! Every requirement — the paper's Eqs. 1–20, the lines of Algorithm 1, and every safety
//! requirement `SR-n` of `docs/HAZARDS.md` — has a row; every row names the code that
//! implements it and the tests, harnesses or fuzz replays that check it (only the paper's
//! derivations, Eqs. 2–6, may be marked informative); every named file exists and holds the
//! named item; every named check is a test function of that file. When
//! `CONTEXTSLAM_TEST_LIST` names a file with the output of `cargo test --workspace -- --list`,
//! every named check must also appear there (CI runs it so).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// One row of the table.
#[derive(Debug)]
struct Row {
    line: usize,
    id: String,
    implemented_by: Vec<String>,
    checked_by: Vec<String>,
    informative: bool,
}

/// The backticked items of a table cell.
fn backticked(cell: &str) -> Vec<String> {
    cell.split('`')
        .enumerate()
        .filter(|(i, _)| i % 2 == 1)
        .map(|(_, s)| s.trim().to_owned())
        .filter(|s| !s.is_empty())
        .collect()
}

/// The rows of every requirement table: lines `| id | requirement | implemented by | checked by |`
/// whose id starts with `Eq.`, `Alg.` or `SR-`.
fn parse_rows(text: &str) -> Result<Vec<Row>, String> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if !t.starts_with('|') {
            continue;
        }
        let cells: Vec<&str> = t.trim_matches('|').split('|').map(str::trim).collect();
        let Some(id) = cells.first() else { continue };
        if !(id.starts_with("Eq.") || id.starts_with("Alg.") || id.starts_with("SR-")) {
            continue;
        }
        if cells.len() != 4 {
            return Err(format!(
                "TRACEABILITY.md line {}: a requirement row has 4 cells (id, requirement, implemented by, checked by), found {}",
                i + 1,
                cells.len()
            ));
        }
        rows.push(Row {
            line: i + 1,
            id: (*id).to_owned(),
            implemented_by: backticked(cells[2]),
            checked_by: backticked(cells[3]),
            informative: cells[3].contains("informative"),
        });
    }
    Ok(rows)
}

/// Splits `path/file.rs::a::b::name` into the file and the last segment.
fn split_ref(r: &str) -> Option<(&str, &str)> {
    let at = r.find(".rs::")?;
    let file = &r[..at + 3];
    let name = r.rsplit("::").next()?;
    Some((file, name))
}

/// Lines declaring an item called `name` (fn, struct, enum, trait, const, type, static, mod).
fn declares(source: &str, name: &str) -> bool {
    source.lines().any(|l| {
        let l = l.trim_start();
        let l = l.strip_prefix("pub(crate) ").unwrap_or(l);
        let l = l.strip_prefix("pub ").unwrap_or(l);
        let l = l.strip_prefix("const fn ").map_or(l, |r| r);
        [
            "fn ", "struct ", "enum ", "trait ", "const ", "type ", "static ", "mod ",
        ]
        .iter()
        .any(|kw| {
            l.strip_prefix(kw).is_some_and(|rest| {
                rest.strip_prefix(name)
                    .is_some_and(|after| after.starts_with(['(', '<', ' ', ':', ';', '{']))
            })
        })
    })
}

/// Names of the test functions of a source file: a `fn` under `#[test]` (attributes and doc
/// comments may sit between), or any `fn` inside a `proptest! { … }` block.
fn test_functions(source: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut pending_test = false;
    let mut proptest_depth: Option<i64> = None;
    let mut depth: i64 = 0;
    for line in source.lines() {
        let t = line.trim();
        if t.starts_with("proptest!") && proptest_depth.is_none() {
            proptest_depth = Some(depth);
        }
        if t.starts_with("#[test]") || t.starts_with("#[cfg_attr(") && t.contains("test") {
            pending_test = t.starts_with("#[test]") || pending_test;
        }
        let fn_name = t
            .trim_start_matches("pub ")
            .strip_prefix("fn ")
            .and_then(|r| r.split(['(', '<']).next())
            .map(str::to_owned);
        if let Some(name) = fn_name {
            if pending_test || proptest_depth.is_some() {
                out.insert(name);
            }
            pending_test = false;
        } else if !(t.starts_with("#[")
            || t.starts_with("///")
            || t.starts_with("//")
            || t.is_empty())
        {
            pending_test = false;
        }
        for c in line.chars() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if proptest_depth.is_some_and(|d| depth <= d) {
                        proptest_depth = None;
                    }
                }
                _ => {}
            }
        }
    }
    out
}

/// The ids that must have rows: Eqs. 1–20, the contiguous lines `Alg. 1.k` the table uses
/// (from 1), and every `SR-n` defined in HAZARDS.md.
fn required_ids(hazards: &str, rows: &[Row]) -> BTreeSet<String> {
    let mut ids: BTreeSet<String> = (1..=20).map(|k| format!("Eq. {k}")).collect();
    let alg = rows
        .iter()
        .filter_map(|r| r.id.strip_prefix("Alg. 1."))
        .filter_map(|k| k.parse::<u32>().ok())
        .max()
        .unwrap_or(0);
    ids.extend((1..=alg.max(1)).map(|k| format!("Alg. 1.{k}")));
    for part in hazards.split("**SR-").skip(1) {
        if let Some(n) = part.split("**").next()
            && n.chars().all(|c| c.is_ascii_digit())
            && !n.is_empty()
        {
            ids.insert(format!("SR-{n}"));
        }
    }
    ids
}

/// Every problem of the table, as messages naming the line.
fn check(
    table: &str,
    hazards: &str,
    read: &dyn Fn(&str) -> Option<String>,
    test_list: Option<&BTreeSet<String>>,
) -> Vec<String> {
    let rows = match parse_rows(table) {
        Ok(r) => r,
        Err(e) => return vec![e],
    };
    let mut problems = Vec::new();
    let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
    for r in &rows {
        if let Some(first) = seen.insert(&r.id, r.line) {
            problems.push(format!(
                "line {}: {} already has a row at line {first}",
                r.line, r.id
            ));
        }
        let derivation =
            r.id.strip_prefix("Eq. ")
                .and_then(|k| k.parse::<u32>().ok())
                .is_some_and(|k| (2..=6).contains(&k));
        if r.informative {
            if !derivation {
                problems.push(format!(
                    "line {}: {} is marked informative; only the derivations Eqs. 2–6 may be",
                    r.line, r.id
                ));
            }
            continue;
        }
        if r.implemented_by.is_empty() {
            problems.push(format!("line {}: {} names no implementation", r.line, r.id));
        }
        if r.checked_by.is_empty() {
            problems.push(format!("line {}: {} has no test", r.line, r.id));
        }
        for item in &r.implemented_by {
            let Some((file, name)) = split_ref(item) else {
                // A whole file (a manifest, a script) may implement a requirement: it must exist.
                if !item.contains("::") && item.contains('/') {
                    if read(item).is_none() {
                        problems.push(format!("line {}: {item} does not exist", r.line));
                    }
                    continue;
                }
                problems.push(format!(
                    "line {}: `{item}` is not `path/file.rs::item` nor a file path",
                    r.line
                ));
                continue;
            };
            match read(file) {
                None => problems.push(format!("line {}: {file} does not exist", r.line)),
                Some(src) if !declares(&src, name) => {
                    problems.push(format!("line {}: {file} declares no `{name}`", r.line));
                }
                Some(_) => {}
            }
        }
        for item in &r.checked_by {
            let Some((file, name)) = split_ref(item) else {
                problems.push(format!(
                    "line {}: `{item}` is not `path/file.rs::test`",
                    r.line
                ));
                continue;
            };
            match read(file) {
                None => problems.push(format!("line {}: {file} does not exist", r.line)),
                Some(src) if !test_functions(&src).contains(name) => {
                    problems.push(format!(
                        "line {}: {file} has no test function `{name}`",
                        r.line
                    ));
                }
                Some(_) => {}
            }
            if let Some(list) = test_list
                && !list.contains(name)
            {
                problems.push(format!(
                    "line {}: `{name}` is not in `cargo test --workspace -- --list`",
                    r.line
                ));
            }
        }
    }
    for id in required_ids(hazards, &rows) {
        if !seen.contains_key(id.as_str()) {
            problems.push(format!("{id} has no row"));
        }
    }
    problems
}

/// The last path segment of each test in `cargo test -- --list` output (`a::b::name: test`).
fn listed_tests(list: &str) -> BTreeSet<String> {
    list.lines()
        .filter_map(|l| l.strip_suffix(": test"))
        .filter_map(|name| name.rsplit("::").next())
        .map(str::to_owned)
        .collect()
}

fn read_under_root(rel: &str) -> Option<String> {
    std::fs::read_to_string(root().join(rel)).ok()
}

#[test]
fn every_requirement_is_implemented_and_tested() {
    let table = std::fs::read_to_string(root().join("docs/TRACEABILITY.md"))
        .expect("docs/TRACEABILITY.md exists");
    let hazards =
        std::fs::read_to_string(root().join("docs/HAZARDS.md")).expect("docs/HAZARDS.md exists");
    let list = std::env::var_os("CONTEXTSLAM_TEST_LIST").map(|p| {
        let p = Path::new(&p).to_owned();
        let text = std::fs::read_to_string(&p)
            .unwrap_or_else(|e| panic!("CONTEXTSLAM_TEST_LIST={}: {e}", p.display()));
        listed_tests(&text)
    });
    let problems = check(&table, &hazards, &read_under_root, list.as_ref());
    assert!(
        problems.is_empty(),
        "docs/TRACEABILITY.md is not true:\n  {}",
        problems.join("\n  ")
    );
}

/// The checker itself finds what it is there to find.
#[test]
fn the_checker_rejects_missing_tests_and_unknown_names() {
    let files = |rel: &str| -> Option<String> {
        match rel {
            "a.rs" => Some(
                "pub fn normalize() {}\n#[test]\n/// doc\nfn sums_to_one() {}\nfn helper() {}\nproptest! {\n    #[test]\n    fn prop_case(x in 0..1) {}\n}\nfn after() {}\n"
                    .to_owned(),
            ),
            _ => None,
        }
    };
    let hazards = "- **SR-1** something.\n";
    let mut table = String::new();
    for k in 1..=20 {
        let checked = if (2..=6).contains(&k) {
            "informative".to_owned()
        } else {
            "`a.rs::sums_to_one`, `a.rs::prop_case`".to_owned()
        };
        table.push_str(&format!(
            "| Eq. {k} | r | `a.rs::normalize` | {checked} |\n"
        ));
    }
    table.push_str("| Alg. 1.1 | r | `a.rs::normalize` | `a.rs::sums_to_one` |\n");
    table.push_str("| SR-1 | r | `a.rs::normalize` | `a.rs::sums_to_one` |\n");
    assert_eq!(check(&table, hazards, &files, None), Vec::<String>::new());

    // A helper is not a test; a missing file, a missing item, a missing row, an informative
    // normative equation, a test not in the list: each is named.
    let bad = table
        .replace(
            "| SR-1 | r | `a.rs::normalize` | `a.rs::sums_to_one` |",
            "| SR-1 | r | `b.rs::normalize` | `a.rs::helper` |",
        )
        .replace(
            "| Eq. 20 | r | `a.rs::normalize` |",
            "| Eq. 20 | r | `a.rs::normalise` |",
        )
        .replace(
            "| Eq. 8 | r | `a.rs::normalize` | `a.rs::sums_to_one`, `a.rs::prop_case` |",
            "| Eq. 8 | r | `a.rs::normalize` | informative |",
        )
        .replace("| Alg. 1.1 |", "| Alg. 1.2 |");
    let problems = check(&bad, "- **SR-1** x\n- **SR-2** y\n", &files, None);
    let joined = problems.join("\n");
    for expected in [
        "b.rs does not exist",
        "no test function `helper`",
        "declares no `normalise`",
        "Eq. 8 is marked informative",
        "Alg. 1.1 has no row",
        "SR-2 has no row",
    ] {
        assert!(joined.contains(expected), "{expected:?} not in:\n{joined}");
    }
    let list = listed_tests("x::sums_to_one: test\n");
    let problems = check(&table, hazards, &files, Some(&list));
    assert!(
        problems
            .iter()
            .any(|p| p.contains("`prop_case` is not in `cargo test")),
        "{problems:?}"
    );
    assert!(test_functions(&files("a.rs").unwrap()).contains("prop_case"));
    assert!(!test_functions(&files("a.rs").unwrap()).contains("after"));
}
