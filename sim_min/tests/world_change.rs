//! World changes between visits (issue 8): the `[[changes]]` section of a world file,
//! `World::changed`, and the seeded `random_changes` with the invariants the robot side relies
//! on (every tag reachable, every sign truthful, the world really changed).

use contextslam_sim::builtin_worlds;
use contextslam_sim::store_generator::{FreeSpace, StoreParams, category, generate_store};
use contextslam_sim::world::{Motion, ProductTag, ShelfFace, World};
use contextslam_sim::world_change::{
    WorldChange, random_changes, sign_aisles, unreachable_tags, untruthful_signs,
    with_random_changes,
};
use proptest::prelude::*;

/// A 10 × 8 m room with a partition wall at x = 6 (y 0–3), shelves A and B running along x,
/// a small shelf C, two signs, three tags, posters on shelf A's front, on a wall and on C.
const BASE: &str = r#"
format_version = 1
name = "change-test"
bounds = [0.0, 0.0, 10.0, 8.0]
home = [1.0, 1.0, 0.0]

[[walls]]
a = [0.0, 0.0]
b = [10.0, 0.0]

[[walls]]
a = [10.0, 0.0]
b = [10.0, 8.0]

[[walls]]
a = [10.0, 8.0]
b = [0.0, 8.0]

[[walls]]
a = [0.0, 8.0]
b = [0.0, 0.0]

[[walls]]
a = [6.0, 0.0]
b = [6.0, 3.0]

[[shelves]]
id = "A"
center = [3.0, 4.0]
size = [4.0, 0.6]
height = 1.8

[[shelves]]
id = "B"
center = [3.0, 6.0]
size = [4.0, 0.6]
height = 1.8

[[shelves]]
id = "C"
center = [8.0, 4.0]
size = [1.0, 1.0]
height = 1.2

[[signs]]
position = [3.0, 5.0]
height = 2.2
facing = 0.0
letter_height = 0.07
front = ["tea"]
back = ["tea"]

[[signs]]
position = [3.0, 2.5]
height = 2.2
facing = 0.0
letter_height = 0.07
front = ["coffee"]

[[tags]]
id = 1
product = "green tea"
shelf = "A"
face = "front"
offset = -1.0
height = 1.0

[[tags]]
id = 2
product = "ground coffee"
shelf = "A"
face = "back"
offset = 0.5
height = 1.0

[[tags]]
id = 3
product = "penne"
shelf = "C"
face = "left"
height = 0.5

[[posters]]
position = [3.0, 4.31]
height = 1.0
facing = 1.5707964
letter_height = 0.03
text = ["SALE"]

[[posters]]
position = [0.02, 1.0]
height = 1.5
facing = 0.0
letter_height = 0.08
text = ["WELCOME"]

[[posters]]
position = [7.49, 4.0]
height = 0.6
facing = 3.1415927
letter_height = 0.03
text = ["NEW"]
"#;

/// One change of each kind, in an order in which every step is a valid world.
const EVERY_KIND: &str = r#"
[[changes]]
kind = "swap_signs"
a = 0
b = 1

[[changes]]
kind = "move_product"
tag = 1
shelf = "B"
face = "back"
offset = 1.5

[[changes]]
kind = "move_shelf"
shelf = "A"
by = [0.5, -0.2]

[[changes]]
kind = "remove_shelf"
shelf = "C"

[[changes]]
kind = "repaint_sign"
sign = 1
front = ["pasta", "rice"]
"#;

fn with_changes(changes: &str) -> String {
    format!("{BASE}{changes}")
}

fn tag(w: &World, id: u32) -> &ProductTag {
    w.tags.iter().find(|t| t.id == id).unwrap()
}

#[test]
fn every_kind_of_change_parses_and_applies() {
    let w = World::from_toml_str(&with_changes(EVERY_KIND), "every-kind.toml").unwrap();
    assert_eq!(w.changes.len(), 5);
    assert_eq!(
        w.changes[1],
        WorldChange::MoveProduct {
            tag: 1,
            shelf: "B".into(),
            face: ShelfFace::Back,
            offset: 1.5
        }
    );
    let c = w.changed().unwrap();
    assert!(
        c.changes.is_empty(),
        "the second visit's world lists no changes"
    );
    c.validate("changed").unwrap();

    // swap_signs, then repaint_sign of sign 1 (whose back, not given, becomes empty).
    assert_eq!(c.signs[0].front, ["coffee"]);
    assert!(c.signs[0].back.is_empty());
    assert_eq!(c.signs[1].front, ["pasta", "rice"]);
    assert!(c.signs[1].back.is_empty());
    // Everything else about the signs stays.
    assert_eq!(c.signs[0].position, w.signs[0].position);

    // move_product: tag 1 hangs on B's back face at 1.5 m, at its old height.
    let t1 = tag(&c, 1);
    assert_eq!(
        (t1.shelf.as_str(), t1.face, t1.offset, t1.height),
        ("B", ShelfFace::Back, 1.5, 1.0)
    );
    let pose = c.tag_pose(t1).unwrap();
    assert!((pose.position[0] - 4.5).abs() < 1e-5 && (pose.position[1] - 5.7).abs() < 1e-5);

    // move_shelf: A's centre moves by exactly `by`; tag 2 (on A) rides along; so does the
    // poster on A's front, but not the one on the wall.
    let a = c.shelf_by_id("A").unwrap();
    assert_eq!(a.center, [3.0_f32 + 0.5, 4.0_f32 - 0.2]);
    let before = w.tag_pose(tag(&w, 2)).unwrap().position;
    let after = c.tag_pose(tag(&c, 2)).unwrap().position;
    assert!((after[0] - before[0] - 0.5).abs() < 1e-5);
    assert!((after[1] - before[1] + 0.2).abs() < 1e-5);
    assert_eq!(c.posters[0].position, [3.0_f32 + 0.5, 4.31_f32 - 0.2]);
    assert_eq!(c.posters[1].position, [0.02, 1.0]);

    // remove_shelf: C, its tag 3 and its poster are gone; A and B stay.
    assert_eq!(c.posters.len(), 2);
    assert_eq!(c.posters[1].text, ["WELCOME"]);
    assert_eq!(c.shelves.len(), 2);
    assert!(c.shelf_by_id("C").is_none());
    assert!(c.tags.iter().all(|t| t.id != 3));
    assert_eq!(c.tags.len(), 2);

    // The first visit's world is untouched.
    assert_eq!(w.shelf_by_id("A").unwrap().center, [3.0, 4.0]);
    assert_eq!(w.signs[0].front, ["tea"]);
}

/// The `toml` block of `world_change`'s module doc.
fn doc_example() -> String {
    let source = include_str!("../src/world_change.rs");
    let mut lines = source
        .lines()
        .filter_map(|l| l.strip_prefix("//!"))
        .map(|l| l.strip_prefix(' ').unwrap_or(l))
        .skip_while(|l| *l != "```toml")
        .skip(1);
    let block: Vec<&str> = lines.by_ref().take_while(|l| *l != "```").collect();
    assert!(!block.is_empty(), "the module doc has a toml example");
    block.join("\n")
}

#[test]
fn the_documented_example_applies_to_the_store_like_world() {
    let text = format!(
        "{}\n{}",
        builtin_worlds::source("store-like").unwrap(),
        doc_example()
    );
    let w = World::from_toml_str(&text, "doc-example").unwrap();
    assert_eq!(
        w.changes.iter().map(WorldChange::kind).collect::<Vec<_>>(),
        [
            "swap_signs",
            "move_product",
            "move_shelf",
            "repaint_sign",
            "remove_shelf"
        ]
    );
    let c = w.changed().unwrap();
    assert_eq!(c.signs[0].front, w.signs[1].front);
    assert_eq!(c.signs[1].front, ["tea", "coffee"]);
    assert_eq!(
        c.shelf_by_id("S1").unwrap().center[0],
        w.shelf_by_id("S1").unwrap().center[0] + 0.15
    );
    // S2 went, and tag 7 (moved onto it) with it.
    assert!(c.shelf_by_id("S2").is_none());
    assert!(c.tags.iter().all(|t| t.id != 7 && t.shelf != "S2"));
}

#[test]
fn a_file_without_changes_reads_and_writes_as_before() {
    let w = World::from_toml_str(BASE, "base.toml").unwrap();
    assert!(w.changes.is_empty());
    assert_eq!(w.changed().unwrap(), w);
    let text = w.to_toml_string().unwrap();
    assert!(!text.contains("changes"), "an empty section is not written");
}

#[test]
fn a_world_with_changes_round_trips() {
    let w = World::from_toml_str(&with_changes(EVERY_KIND), "every-kind.toml").unwrap();
    let text = w.to_toml_string().unwrap();
    assert!(text.contains("[[changes]]") && text.contains("kind = \"move_shelf\""));
    let back = World::from_toml_str(&text, "round-trip").unwrap();
    assert_eq!(back, w);

    let store = generate_store(&StoreParams::random(7, 2), 7).unwrap();
    let store = with_random_changes(store, 11).unwrap();
    assert!(!store.changes.is_empty());
    let back = World::from_toml_str(&store.to_toml_string().unwrap(), "round-trip").unwrap();
    assert_eq!(back, store);
    assert_eq!(back.changed().unwrap(), store.changed().unwrap());
}

/// The error of `changes` appended to [`BASE`], and the line of `key_line` in the file.
fn error_of(changes: &str, key_line: &str) -> (String, usize) {
    let text = with_changes(changes);
    let line = text
        .lines()
        .position(|l| l.trim() == key_line)
        .unwrap_or_else(|| panic!("`{key_line}` not in the file"))
        + 1;
    let err = World::from_toml_str(&text, "bad.toml")
        .unwrap_err()
        .to_string();
    (err, line)
}

#[test]
fn bad_changes_name_the_change_and_the_field() {
    // (changes, the line its error points to, what the message must hold)
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "[[changes]]\nkind = \"swap_signs\"\na = 7\nb = 0\n",
            "a = 7",
            &["changes[0].a: swap_signs: no sign has index 7; the world has 2 signs"],
        ),
        (
            "[[changes]]\nkind = \"swap_signs\"\na = 1\nb = 1\n",
            "b = 1",
            &["changes[0].b: swap_signs: a and b are the same sign"],
        ),
        (
            "[[changes]]\nkind = \"move_product\"\ntag = 99\nshelf = \"A\"\nface = \"front\"\n",
            "tag = 99",
            &["changes[0].tag: move_product: no tag has id 99"],
        ),
        (
            "[[changes]]\nkind = \"move_product\"\ntag = 1\nshelf = \"Q\"\nface = \"front\"\n",
            "shelf = \"Q\"",
            &["changes[0].shelf: move_product: no shelf has id `Q`"],
        ),
        (
            "[[changes]]\nkind = \"move_product\"\ntag = 1\nshelf = \"C\"\nface = \"left\"\noffset = 2.0\n",
            "offset = 2.0",
            &[
                "changes[0].offset: move_product: offset 2 m is off the face (half its length is 0.5 m)",
            ],
        ),
        (
            "[[changes]]\nkind = \"move_shelf\"\nshelf = \"Z\"\nby = [1.0, 0.0]\n",
            "shelf = \"Z\"",
            &["changes[0].shelf: move_shelf: no shelf has id `Z`"],
        ),
        (
            // C (x 7.5–8.5, y 3.5–4.5) moved onto the partition wall x = 6, y 0–3.
            "[[changes]]\nkind = \"move_shelf\"\nshelf = \"C\"\nby = [-2.0, -2.0]\n",
            "by = [-2.0, -2.0]",
            &["changes[0].by: move_shelf: moving shelf `C` by [-2, -2] puts it across walls[4]"],
        ),
        (
            "[[changes]]\nkind = \"move_shelf\"\nshelf = \"A\"\nby = [0.0, 1.8]\n",
            "by = [0.0, 1.8]",
            &[
                "changes[0].by: move_shelf: moving shelf `A` by [0, 1.8] puts it over shelves[1] (`B`)",
            ],
        ),
        (
            // B (y 5.7–6.3) pushed through the top wall (y = 8).
            "[[changes]]\nkind = \"move_shelf\"\nshelf = \"B\"\nby = [0.0, 2.0]\n",
            "by = [0.0, 2.0]",
            &["changes[0].by: move_shelf: moving shelf `B` by [0, 2] puts it across walls[2]"],
        ),
        (
            // C put down on the robot's home: free floor, but the world breaks a rule.
            "[[changes]]\nkind = \"move_shelf\"\nshelf = \"C\"\nby = [-7.0, -3.0]\n",
            "by = [-7.0, -3.0]",
            &[
                "changes[0].by: move_shelf: the world after this change breaks a rule: home: home is inside shelves[2]",
            ],
        ),
        (
            "[[changes]]\nkind = \"remove_shelf\"\nshelf = \"D\"\n",
            "shelf = \"D\"",
            &["changes[0].shelf: remove_shelf: no shelf has id `D`"],
        ),
        (
            "[[changes]]\nkind = \"repaint_sign\"\nsign = 5\nfront = [\"x\"]\n",
            "sign = 5",
            &["changes[0].sign: repaint_sign: no sign has index 5"],
        ),
        (
            "[[changes]]\nkind = \"repaint_sign\"\nsign = 0\nfront = []\n",
            "front = []",
            &["changes[0].front: repaint_sign: a sign needs at least one string"],
        ),
        (
            "[[changes]]\nkind = \"repaint_sign\"\nsign = 0\nfront = [\"tea\", \"\"]\n",
            "front = [\"tea\", \"\"]",
            &["changes[0].front[1]: repaint_sign: empty string"],
        ),
        (
            // Changes apply in order: tag 3 went with shelf C in change 0.
            "[[changes]]\nkind = \"remove_shelf\"\nshelf = \"C\"\n\n\
             [[changes]]\nkind = \"move_product\"\ntag = 3\nshelf = \"A\"\nface = \"back\"\n",
            "tag = 3",
            &["changes[1].tag: move_product: no tag has id 3"],
        ),
    ];
    for (changes, key_line, wanted) in cases {
        let (err, line) = error_of(changes, key_line);
        assert!(
            err.starts_with(&format!("bad.toml:{line}: ")),
            "`{err}` should point to line {line} (`{key_line}`)"
        );
        for w in *wanted {
            assert!(err.contains(w), "`{err}` should contain `{w}`");
        }
    }
}

#[test]
fn a_tag_cannot_hang_above_its_new_shelf() {
    // Tag 1 hangs 1.0 m up; with shelf C lowered to 0.8 m it cannot move there.
    let text = with_changes(
        "[[changes]]\nkind = \"move_product\"\ntag = 1\nshelf = \"C\"\nface = \"right\"\n",
    )
    .replace("height = 1.2", "height = 0.8");
    let err = World::from_toml_str(&text, "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(
            "changes[0].shelf: move_product: tag 1 hangs 1 m up, above the top of shelf `C` (0.8 m tall)"
        ),
        "{err}"
    );
}

#[test]
fn the_shape_of_a_change_is_checked() {
    for (changes, wanted) in [
        (
            "[[changes]]\nkind = \"swap_signs\"\na = 0\nb = 1\nshelf = \"A\"\n",
            "key `shelf` does not belong to change kind `swap_signs` (allowed: a, b)",
        ),
        (
            "[[changes]]\nkind = \"move_shelf\"\nshelf = \"A\"\n",
            "change kind `move_shelf` needs key `by`",
        ),
        (
            "[[changes]]\nkind = \"move_shelf\"\nshelf = \"A\"\nby = [1.0, 2.0, 3.0]\n",
            "must be an array of 2 numbers, not 3",
        ),
        (
            "[[changes]]\nkind = \"rotate_shelf\"\nshelf = \"A\"\n",
            "changes[0].kind: unknown variant `rotate_shelf`",
        ),
        (
            "[[changes]]\nkind = \"swap_signs\"\na = -1\nb = 1\n",
            "changes[0].a: invalid value: integer `-1`",
        ),
    ] {
        let err = World::from_toml_str(&with_changes(changes), "shape.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains(wanted), "`{err}` should contain `{wanted}`");
    }
}

#[test]
fn changed_checks_a_world_built_in_code_too() {
    let mut w = World::from_toml_str(BASE, "base.toml").unwrap();
    w.changes
        .push(WorldChange::RemoveShelf { shelf: "C".into() });
    w.changes.push(WorldChange::MoveShelf {
        shelf: "C".into(),
        by: [0.1, 0.0],
    });
    let err = w.changed().unwrap_err().to_string();
    assert!(
        err.contains("changes[1].shelf: move_shelf: no shelf has id `C`"),
        "{err}"
    );
    // `validate` runs the same check, so such a world is not valid either.
    assert!(w.validate("code").is_err());
    w.changes.pop();
    assert!(w.validate("code").is_ok());
}

// ---------------------------------------------------------------------------------------
// Random changes.

/// The tags of the aisle under sign `i` of a generated store, found from the layout alone
/// (not from `world_change`): the aisle lies between the nearest shelf on the sign's left,
/// whose local back (−y, world +x for the generator's yaw π/2) faces it, and the nearest
/// shelf on its right, whose local front faces it.
fn generated_aisle_tags(w: &World, i: usize) -> Vec<&ProductTag> {
    let x = w.signs[i].position[0];
    let left = w
        .shelves
        .iter()
        .filter(|s| s.center[0] < x)
        .max_by(|a, b| a.center[0].total_cmp(&b.center[0]))
        .and_then(|s| s.id.clone());
    let right = w
        .shelves
        .iter()
        .filter(|s| s.center[0] > x)
        .min_by(|a, b| a.center[0].total_cmp(&b.center[0]))
        .and_then(|s| s.id.clone());
    w.tags
        .iter()
        .filter(|t| {
            (Some(&t.shelf) == left.as_ref() && t.face == ShelfFace::Back)
                || (Some(&t.shelf) == right.as_ref() && t.face == ShelfFace::Front)
        })
        .collect()
}

/// Every string of every sign of a generated store is a dictionary category with at least
/// one of its products hanging in the aisle under the sign.
fn signs_are_truthful(w: &World) -> Result<(), String> {
    for (i, sign) in w.signs.iter().enumerate() {
        let tags = generated_aisle_tags(w, i);
        for name in sign.front.iter().chain(&sign.back) {
            let c = category(name).ok_or(format!("signs[{i}]: `{name}` is not a category"))?;
            if !tags
                .iter()
                .any(|t| c.products.contains(&t.product.as_str()))
            {
                return Err(format!(
                    "signs[{i}] names `{name}`; none of it in its aisle"
                ));
            }
        }
    }
    Ok(())
}

/// The generator tests' reachability check, written out here.
fn tags_reachable(w: &World) -> Result<(), String> {
    let reach = FreeSpace::new(w, 0.05, 0.25).reachable_from([w.home[0], w.home[1]]);
    for t in &w.tags {
        let pose = w.tag_pose(t).ok_or(format!("tag {}: no shelf", t.id))?;
        if !reach.reaches_front_of(pose.position, pose.facing, 1.0) {
            return Err(format!("tag {} ({}) cannot be reached", t.id, t.product));
        }
    }
    Ok(())
}

/// Whether a sign string or a tag's position differs between the two worlds.
fn differs(a: &World, b: &World) -> bool {
    let signs = a
        .signs
        .iter()
        .zip(&b.signs)
        .any(|(x, y)| x.front != y.front || x.back != y.back);
    let tags = a.tags.iter().any(|t| {
        let u = tag(b, t.id);
        let (p, q) = (a.tag_pose(t).unwrap(), b.tag_pose(u).unwrap());
        (p.position[0] - q.position[0]).abs() > 1e-4 || (p.position[1] - q.position[1]).abs() > 1e-4
    });
    signs || tags
}

fn kinds(changes: &[WorldChange]) -> Vec<&'static str> {
    let mut k: Vec<&'static str> = changes.iter().map(WorldChange::kind).collect();
    k.sort_unstable();
    k.dedup();
    k
}

/// The checks every random change set must pass on a generated store.
fn check_random_changes(store_seed: u64, change_seed: u64, shoppers: usize) -> Result<(), String> {
    let params = StoreParams::random(store_seed, shoppers);
    let w = generate_store(&params, store_seed).map_err(|e| e.to_string())?;
    let changes = random_changes(&w, change_seed).map_err(|e| e.to_string())?;
    if changes != random_changes(&w, change_seed).map_err(|e| e.to_string())? {
        return Err("the same seed gave different changes".into());
    }
    // Every kind random_changes draws is possible in a generated store (≥ 2 aisles, 3
    // products per category, aisles ≥ 1.5 m wide).
    let k = kinds(&changes);
    if k != ["move_product", "move_shelf", "repaint_sign", "swap_signs"] {
        return Err(format!("kinds {k:?}"));
    }
    let with = with_random_changes(w.clone(), change_seed).map_err(|e| e.to_string())?;
    if with.changes != changes {
        return Err("with_random_changes filled other changes".into());
    }
    let c = with.changed().map_err(|e| e.to_string())?;
    c.validate("changed").map_err(|e| e.to_string())?;
    tags_reachable(&c)?;
    signs_are_truthful(&c)?;
    if !differs(&w, &c) {
        return Err("the changed world is the same".into());
    }
    // No product leaves the store, none is added.
    let mut ids: Vec<(u32, &str)> = c.tags.iter().map(|t| (t.id, t.product.as_str())).collect();
    let mut was: Vec<(u32, &str)> = w.tags.iter().map(|t| (t.id, t.product.as_str())).collect();
    ids.sort_unstable();
    was.sort_unstable();
    if ids != was {
        return Err("the set of tags changed".into());
    }
    // The library's own checks agree with the ones written out here.
    if !unreachable_tags(&c).is_empty() || !untruthful_signs(&c).is_empty() {
        return Err("world_change's checks disagree with the test's".into());
    }
    // People keep their paths clear of every shelf.
    for (i, person) in c.people.iter().enumerate() {
        let Motion::Waypoints { points, .. } = &person.motion else {
            continue;
        };
        for p in points {
            if let Some(s) = c.shelves.iter().find(|s| s.distance_to(*p) < 0.3) {
                return Err(format!(
                    "people[{i}] walks within 0.3 m of shelf {:?}",
                    s.id
                ));
            }
        }
    }
    Ok(())
}

fn proptest_cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(32)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: proptest_cases(), ..ProptestConfig::default() })]

    #[test]
    fn random_changes_keep_the_store_searchable(store_seed in any::<u64>(), change_seed in any::<u64>(), shoppers in 0_usize..6) {
        if let Err(e) = check_random_changes(store_seed, change_seed, shoppers) {
            return Err(TestCaseError::fail(format!("generated:{store_seed} --change {change_seed}: {e}")));
        }
    }
}

#[test]
fn random_changes_with_shoppers_keep_their_paths_clear() {
    for seed in 0..6 {
        check_random_changes(seed, seed * 31 + 5, 4).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
    }
}

#[test]
fn a_swap_carries_the_products_with_the_signs() {
    let w = generate_store(&StoreParams::random(3, 0), 3).unwrap();
    let changes = random_changes(&w, 1).unwrap();
    let WorldChange::SwapSigns { a, b } = changes[0] else {
        panic!("the first change is the swap: {changes:?}");
    };
    // The swap's group: the swap, then one move per product of the two aisles (in a
    // generated store every tag of an aisle is of a category on its sign).
    let group = 1 + generated_aisle_tags(&w, a).len() + generated_aisle_tags(&w, b).len();
    assert!(
        changes[1..group]
            .iter()
            .all(|c| matches!(c, WorldChange::MoveProduct { .. }))
    );
    let c = World {
        changes: changes[..group].to_vec(),
        ..w.clone()
    }
    .changed()
    .unwrap();
    // The products of sign a's aisle now hang in sign b's aisle, and the other way round.
    let products = |w: &World, i: usize| {
        let mut p: Vec<String> = generated_aisle_tags(w, i)
            .iter()
            .map(|t| t.product.clone())
            .collect();
        p.sort();
        p
    };
    assert_eq!(c.signs[b].front, w.signs[a].front);
    assert_eq!(c.signs[a].front, w.signs[b].front);
    assert_eq!(products(&c, b), products(&w, a));
    assert_eq!(products(&c, a), products(&w, b));
}

#[test]
fn different_change_seeds_give_different_changes() {
    let w = generate_store(&StoreParams::random(5, 0), 5).unwrap();
    let sets: Vec<Vec<WorldChange>> = (0..8).map(|s| random_changes(&w, s).unwrap()).collect();
    assert!(
        sets.iter()
            .enumerate()
            .all(|(i, s)| sets.iter().skip(i + 1).all(|t| t != s)),
        "eight seeds should give eight different change sets"
    );
}

#[test]
fn the_built_in_stores_change_and_the_paper_worlds_refuse() {
    for name in [
        "store-like",
        "store-like-people",
        "real-store",
        "real-store-people",
    ] {
        let w = builtin_worlds::load(name).unwrap();
        let c = with_random_changes(w.clone(), 2024)
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .changed()
            .unwrap();
        tags_reachable(&c).unwrap_or_else(|e| panic!("{name}: {e}"));
        signs_are_truthful(&c).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(differs(&w, &c), "{name}");
    }
    // The §5.1 worlds have no signs, tags or named shelves: nothing to re-arrange.
    let err = random_changes(&builtin_worlds::load("mixed").unwrap(), 1)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no change can be made to this world"), "{err}");
}

#[test]
fn random_changes_do_not_replace_listed_changes() {
    let w = World::from_toml_str(&with_changes(EVERY_KIND), "every-kind.toml").unwrap();
    let err = with_random_changes(w, 1).unwrap_err().to_string();
    assert!(err.contains("already lists 5 changes"), "{err}");
}

#[test]
fn the_aisle_under_a_sign_is_the_pair_of_faces_beside_it() {
    let w = builtin_worlds::load("store-like").unwrap();
    let aisles = sign_aisles(&w);
    assert_eq!(aisles.len(), 3);
    for (i, faces) in aisles.iter().enumerate() {
        // Sign i hangs over aisle i, between shelf S{i}'s back and S{i+1}'s front.
        assert_eq!(
            faces,
            &vec![
                (format!("S{i}"), ShelfFace::Back),
                (format!("S{}", i + 1), ShelfFace::Front)
            ],
            "sign {i}"
        );
    }
    assert!(untruthful_signs(&w).is_empty());
    // A sign naming a category none of whose products hangs in its aisle lies.
    let mut lying = w.clone();
    lying.signs[0].front.push("frozen".into());
    assert_eq!(untruthful_signs(&lying), vec![(0, "frozen".to_owned())]);
}
