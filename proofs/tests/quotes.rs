//! Traceability: every passage the harnesses' doc comments quote (between `"` marks, 12
//! characters or more; `…` separates quoted fragments) must appear in the doc comments of the
//! core, up to line wrapping and intra-doc link brackets. A core doc comment that changes
//! under a harness makes this test fail, so the harness is looked at again.

use std::fs;
use std::path::{Path, PathBuf};

/// Doc-comment text of every `.rs` file under `dir`, one string per file; non-doc lines break
/// the text so that no quote spans two comments.
fn doc_text(dir: &Path) -> Vec<(PathBuf, Vec<String>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let mut entries: Vec<PathBuf> = fs::read_dir(&d)
            .unwrap_or_else(|e| panic!("{}: {e}", d.display()))
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let src = fs::read_to_string(&p).unwrap();
                let mut blocks = Vec::new();
                let mut cur = String::new();
                for line in src.lines() {
                    let t = line.trim_start();
                    let doc = t.strip_prefix("///").or_else(|| t.strip_prefix("//!"));
                    match doc {
                        Some(rest) => {
                            cur.push(' ');
                            cur.push_str(rest);
                        }
                        None if !cur.is_empty() => blocks.push(std::mem::take(&mut cur)),
                        None => {}
                    }
                }
                if !cur.is_empty() {
                    blocks.push(cur);
                }
                out.push((p, blocks));
            }
        }
    }
    out
}

/// Removes intra-doc link brackets (`` [`x`] `` and `` [`x`](path) `` become `` `x` ``) and
/// collapses whitespace.
fn normalise(s: &str) -> String {
    let mut t = String::with_capacity(s.len());
    let b: Vec<char> = s.chars().collect();
    let mut i = 0;
    while i < b.len() {
        if b[i] == '[' && b.get(i + 1) == Some(&'`') {
            // Copy the code span, drop the brackets and an optional (target).
            if let Some(close) =
                (i + 2..b.len()).find(|&j| b[j] == '`' && b.get(j + 1) == Some(&']'))
            {
                t.extend(&b[i + 1..=close]);
                i = close + 2;
                if b.get(i) == Some(&'(')
                    && let Some(end) = (i..b.len()).find(|&j| b[j] == ')')
                {
                    i = end + 1;
                }
                continue;
            }
        }
        t.push(b[i]);
        i += 1;
    }
    t.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[test]
fn harness_quotes_appear_in_the_core_docs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let core: String = doc_text(&root.join("../core_nostd/src"))
        .into_iter()
        .flat_map(|(_, blocks)| blocks)
        .map(|b| normalise(&b))
        .collect::<Vec<_>>()
        .join("\n");
    let mut checked = 0;
    let mut missing = Vec::new();
    for (path, blocks) in doc_text(&root.join("src")) {
        for block in blocks {
            let parts: Vec<&str> = block.split('"').collect();
            // Odd-indexed parts are inside quote marks.
            for q in parts.iter().skip(1).step_by(2) {
                let q = normalise(q);
                if q.chars().count() < 12 {
                    continue;
                }
                for frag in q.split('…') {
                    let frag = frag.trim_matches(|c: char| c == ' ' || c == '.');
                    if frag.chars().count() < 8 {
                        continue;
                    }
                    checked += 1;
                    if !core.contains(frag) {
                        missing.push(format!(
                            "{}: {frag}",
                            path.file_name().unwrap().to_string_lossy()
                        ));
                    }
                }
            }
        }
    }
    assert!(
        missing.is_empty(),
        "quoted but not in the core's docs:\n{}",
        missing.join("\n")
    );
    // The harnesses do quote: a broken extraction finding nothing would pass vacuously.
    assert!(checked >= 80, "only {checked} quoted fragments found");
}

#[test]
fn normalise_strips_link_brackets() {
    assert_eq!(
        normalise("a [`X::y`] and [`Z`](crate::z)\n  b"),
        "a `X::y` and `Z` b"
    );
}
