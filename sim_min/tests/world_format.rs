//! The world format: parsing, errors with file/line/key, validation rules, round trips, the
//! documented example, the built-in worlds and the store generator.

use contextslam_sim::builtin_worlds;
use contextslam_sim::store_generator::{CATEGORIES, FreeSpace, StoreParams, generate_store};
use contextslam_sim::world::{Motion, ProductTag, ShelfFace, World, WorldError};
use proptest::prelude::*;

const DOC: &str = include_str!("../WORLD_FORMAT.md");

/// The ```toml block after the `<!-- world-example -->` marker of WORLD_FORMAT.md.
fn doc_example() -> &'static str {
    let start = DOC.find("<!-- world-example -->").unwrap();
    let rest = &DOC[start..];
    let open = rest.find("```toml\n").unwrap() + "```toml\n".len();
    let len = rest[open..].find("```").unwrap();
    &rest[open..open + len]
}

fn example() -> World {
    World::from_toml_str(doc_example(), "WORLD_FORMAT.md").unwrap()
}

/// `(item, field)` of an `Invalid` error, or a panic with the error.
fn invalid(r: Result<(), WorldError>) -> (String, String, String) {
    match r {
        Err(WorldError::Invalid {
            item,
            field,
            message,
            ..
        }) => (item, field, message),
        other => panic!("expected Invalid, got {other:?}"),
    }
}

fn check(w: &World) -> (String, String, String) {
    invalid(w.validate("test.toml"))
}

#[test]
fn documented_example_parses_and_round_trips() {
    let w = example();
    assert_eq!(w.name, "tiny-shop");
    assert_eq!(w.walls.len(), 4);
    assert_eq!(w.walls[0].height, 2.5, "default wall height");
    assert_eq!(w.signs[0].back, vec!["tea", "coffee"]);
    assert!(matches!(w.people[0].motion, Motion::Circle { phase, .. } if phase == 0.0));
    assert!(matches!(w.people[1].motion, Motion::Waypoints { dwell, .. } if dwell == 3.0));
    assert_eq!(w.people[1].height, 1.8);
    let pose = w.tag_pose(&w.tags[0]).unwrap();
    assert!((pose.position[0] - 2.7).abs() < 1e-5 && (pose.position[1] - 3.25).abs() < 1e-5);
    assert!((pose.facing - core::f32::consts::FRAC_PI_2).abs() < 1e-6);
    let again = World::from_toml_str(&w.to_toml_string().unwrap(), "again").unwrap();
    assert_eq!(again, w);
}

#[test]
fn load_reads_files_and_names_missing_ones() {
    let dir = std::env::temp_dir().join(format!("contextslam-world-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tiny.toml");
    std::fs::write(&path, doc_example()).unwrap();
    assert_eq!(World::load(&path).unwrap(), example());
    let missing = dir.join("nope.toml");
    let e = World::load(&missing).unwrap_err();
    assert!(matches!(e, WorldError::Io { .. }));
    assert!(e.to_string().contains("nope.toml"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The example with `from` replaced by `to` (which must occur once).
fn edited(from: &str, to: &str) -> String {
    let text = doc_example();
    assert_eq!(text.matches(from).count(), 1, "`{from}` must occur once");
    text.replace(from, to)
}

fn parse_err(text: &str) -> (Option<usize>, Option<usize>, Option<String>, String, String) {
    match World::from_toml_str(text, "shop.toml") {
        Err(e @ WorldError::Parse { .. }) => {
            let shown = e.to_string();
            let WorldError::Parse {
                line,
                column,
                key,
                message,
                origin,
            } = e
            else {
                unreachable!()
            };
            assert_eq!(origin, "shop.toml");
            (line, column, key, message, shown)
        }
        other => panic!("expected Parse, got {other:?}"),
    }
}

fn line_of(text: &str, needle: &str) -> usize {
    let at = text.find(needle).unwrap();
    text[..at].matches('\n').count() + 1
}

#[test]
fn parse_errors_name_file_line_column_and_key() {
    // A wrong type.
    let t = edited("size = [3.0, 0.5]", "size = [3.0, \"deep\"]");
    let (line, column, key, message, shown) = parse_err(&t);
    assert_eq!(line, Some(line_of(&t, "size = [3.0, \"deep\"]")));
    assert!(column.unwrap() > 1);
    assert_eq!(key.as_deref(), Some("shelves[0].size[1]"));
    assert!(message.contains("expected f32"), "{message}");
    assert!(
        shown.starts_with(&format!("shop.toml:{}:", line.unwrap())),
        "{shown}"
    );
    assert!(shown.contains("shelves[0].size"), "{shown}");

    // An array of the wrong length is refused, not truncated.
    let t = edited("size = [3.0, 0.5]", "size = [3.0, 0.5, 1.0]");
    let (line, _, key, message, _) = parse_err(&t);
    assert_eq!(line, Some(line_of(&t, "size = [3.0, 0.5, 1.0]")));
    assert_eq!(key.as_deref(), Some("shelves[0].size"));
    assert!(message.contains("invalid length 3"), "{message}");

    // An unknown key.
    let t = edited("letter_height = 0.08", "letter_hight = 0.08");
    let (line, _, key, message, _) = parse_err(&t);
    assert_eq!(line, Some(line_of(&t, "letter_hight")));
    assert_eq!(key.as_deref(), Some("signs[0].letter_hight"));
    assert!(
        message.contains("unknown field `letter_hight`"),
        "{message}"
    );

    // A missing key: the message names it, the line is the item's.
    let t = edited("product = \"green tea\"\n", "");
    let (line, _, key, message, _) = parse_err(&t);
    assert_eq!(line, Some(line_of(&t, "[[tags]]")));
    assert_eq!(key.as_deref(), Some("tags[0]"));
    assert!(message.contains("missing field `product`"), "{message}");

    // Inside a motion table: the key of the bad value.
    let t = edited("speed = 0.8", "speed = \"fast\"");
    let (line, _, key, _, _) = parse_err(&t);
    assert_eq!(line, Some(line_of(&t, "speed = \"fast\"")));
    assert_eq!(key.as_deref(), Some("people[1].motion.speed"));

    // A key of another motion kind, and an unknown kind.
    let t = edited("dwell = 3.0", "radius = 3.0");
    let (_, _, _, message, _) = parse_err(&t);
    assert!(
        message.contains("`radius` does not belong to motion kind `waypoints`"),
        "{message}"
    );
    let t = edited("kind = \"waypoints\"", "kind = \"teleport\"");
    let (line, _, key, message, _) = parse_err(&t);
    assert_eq!(line, Some(line_of(&t, "teleport")));
    assert_eq!(key.as_deref(), Some("people[1].motion.kind"));
    assert!(message.contains("unknown variant `teleport`"), "{message}");
    let t = edited("speed = 0.5 }", "phase = 0.5 }");
    let (_, _, _, message, _) = parse_err(&t);
    assert!(message.contains("needs key `speed`"), "{message}");

    // Not TOML at all.
    let t = edited("height = 1.2\n", "height = = 1.2\n");
    let (line, column, _, _, _) = parse_err(&t);
    assert_eq!(line, Some(line_of(&t, "height = = 1.2")));
    assert_eq!(column, Some(10));

    // A negative tag id does not fit u32.
    let t = edited("id = 1\n", "id = -1\n");
    let (_, _, key, _, _) = parse_err(&t);
    assert_eq!(key.as_deref(), Some("tags[0].id"));
}

#[test]
fn invalid_errors_name_file_line_item_and_field() {
    let t = edited("size = [3.0, 0.5]", "size = [3.0, -0.5]");
    let e = World::from_toml_str(&t, "shop.toml").unwrap_err();
    let shown = e.to_string();
    let WorldError::Invalid {
        origin,
        item,
        field,
        line,
        ..
    } = e
    else {
        panic!("{e:?}")
    };
    assert_eq!(
        (origin.as_str(), item.as_str(), field.as_str()),
        ("shop.toml", "shelves[0]", "size")
    );
    assert_eq!(line, Some(line_of(&t, "size = [3.0, -0.5]")));
    assert!(
        shown.starts_with(&format!("shop.toml:{}: shelves[0].size:", line.unwrap())),
        "{shown}"
    );

    let t = edited("format_version = 1", "format_version = 2");
    let e = World::from_toml_str(&t, "shop.toml").unwrap_err();
    let shown = e.to_string();
    assert!(shown.contains("format_version"), "{shown}");
    assert!(
        shown.contains("version 2 is not supported") && shown.contains("reads version 1"),
        "{shown}"
    );
    assert!(shown.starts_with("shop.toml:1:"), "{shown}");
}

#[test]
fn validation_rules() {
    let base = example();
    let mut w;

    w = base.clone();
    w.bounds = [0.0, 0.0, -1.0, 5.0];
    assert_eq!(check(&w).1, "bounds");

    w = base.clone();
    w.shelves[0].center[0] = f32::NAN;
    let (item, field, msg) = check(&w);
    assert_eq!((item.as_str(), field.as_str()), ("shelves[0]", "center"));
    assert!(msg.contains("finite"));

    w = base.clone();
    w.walls[1].b = [6.0, f32::INFINITY];
    assert_eq!(check(&w).0, "walls[1]");

    w = base.clone();
    w.walls[2].height = 0.0;
    assert_eq!(check(&w), ("walls[2]".into(), "height".into(), check(&w).2));

    w = base.clone();
    w.walls[0].b = w.walls[0].a;
    assert_eq!(check(&w).0, "walls[0]");

    w = base.clone();
    w.pillars[0].radius = -0.1;
    assert_eq!(check(&w).1, "radius");

    w = base.clone();
    w.shelves[0].height = 0.0;
    assert_eq!(check(&w).1, "height");

    w = base.clone();
    w.signs[0].letter_height = 0.0;
    assert_eq!(check(&w).1, "letter_height");

    w = base.clone();
    w.signs[0].letter_height = 0.7;
    assert_eq!(check(&w).1, "letter_height");

    w = base.clone();
    w.signs[0].front[1] = String::new();
    assert_eq!(
        check(&w),
        ("signs[0]".into(), "front[1]".into(), "empty string".into())
    );

    w = base.clone();
    w.signs[0].back.push("x".repeat(49));
    let (item, field, msg) = check(&w);
    assert_eq!((item.as_str(), field.as_str()), ("signs[0]", "back[2]"));
    assert!(msg.contains("49 bytes") && msg.contains("48"), "{msg}");
    w.signs[0].back[2] = "é".repeat(24); // 48 bytes: fits
    w.validate("t").unwrap();

    w = base.clone();
    w.signs[0].front.clear();
    assert_eq!(check(&w).1, "front");

    w = base.clone();
    w.posters[0].text = vec![String::new()];
    assert_eq!(check(&w).0, "posters[0]");

    w = base.clone();
    w.posters[0].position = [7.0, 2.5];
    let (item, field, msg) = check(&w);
    assert_eq!((item.as_str(), field.as_str()), ("posters[0]", "position"));
    assert!(msg.contains("outside bounds"));

    w = base.clone();
    w.shelves[0].center = [5.5, 3.0]; // the far end pokes out of the room
    assert_eq!(check(&w).0, "shelves[0]");

    w = base.clone();
    w.tags[0].shelf = "B".into();
    let (item, field, msg) = check(&w);
    assert_eq!((item.as_str(), field.as_str()), ("tags[0]", "shelf"));
    assert!(msg.contains("no shelf has id `B`"));

    w = base.clone();
    let mut second = w.shelves[0].clone();
    second.center = [3.5, 1.8];
    w.shelves.push(second);
    let (_, field, msg) = check(&w);
    assert_eq!(field, "shelf");
    assert!(msg.contains("ambiguous"));

    w = base.clone();
    w.tags.push(ProductTag {
        id: 1,
        product: "black tea".into(),
        shelf: "A".into(),
        face: ShelfFace::Back,
        offset: 0.0,
        height: 1.0,
    });
    let (item, field, msg) = check(&w);
    assert_eq!((item.as_str(), field.as_str()), ("tags[1]", "id"));
    assert!(msg.contains("tags[0]"));

    w = base.clone();
    w.tags[0].offset = 1.6;
    assert_eq!(check(&w).1, "offset");
    w.tags[0].offset = 0.2;
    w.tags[0].face = ShelfFace::Left; // half the depth is 0.25: 0.2 fits
    w.validate("t").unwrap();

    w = base.clone();
    w.tags[0].height = 2.0;
    assert_eq!(check(&w).1, "height");

    w = base.clone();
    w.tags[0].product = String::new();
    assert_eq!(check(&w).1, "product");

    for (speed, ok) in [
        (0.0, false),
        (-0.5, true),
        (2.0, true),
        (2.01, false),
        (-2.5, false),
    ] {
        w = base.clone();
        if let Motion::Circle { speed: s, .. } = &mut w.people[0].motion {
            *s = speed;
        }
        assert_eq!(w.validate("t").is_ok(), ok, "circle speed {speed}");
    }
    for (speed, ok) in [(0.0, false), (-0.5, false), (1.9, true), (2.5, false)] {
        w = base.clone();
        if let Motion::Waypoints { speed: s, .. } = &mut w.people[1].motion {
            *s = speed;
        }
        assert_eq!(w.validate("t").is_ok(), ok, "waypoint speed {speed}");
    }
    for (radius, ok) in [(0.0, false), (-1.0, false), (0.01, true), (5.0, false)] {
        // 5.0 is allowed by the radius rule but leaves the 6 × 5 m bounds.
        w = base.clone();
        if let Motion::Circle {
            radius: r, center, ..
        } = &mut w.people[0].motion
        {
            *r = radius;
            *center = [3.0, 2.5];
        }
        assert_eq!(w.validate("t").is_ok(), ok, "radius {radius}");
    }
    w = base.clone();
    if let Motion::Circle { radius, .. } = &mut w.people[0].motion {
        *radius = 5.5;
    }
    let (item, field, msg) = check(&w);
    assert_eq!(
        (item.as_str(), field.as_str()),
        ("people[0].motion", "radius")
    );
    assert!(msg.contains("(0, 5]"));

    w = base.clone();
    if let Motion::Waypoints { points, .. } = &mut w.people[1].motion {
        points.truncate(1);
    }
    let (item, field, msg) = check(&w);
    assert_eq!(
        (item.as_str(), field.as_str()),
        ("people[1].motion", "points")
    );
    assert!(msg.contains("at least 2"));

    w = base.clone();
    if let Motion::Waypoints { points, .. } = &mut w.people[1].motion {
        points.push(points[1]);
    }
    assert_eq!(check(&w).1, "points[1]");

    w = base.clone();
    if let Motion::Waypoints { dwell, .. } = &mut w.people[1].motion {
        *dwell = -1.0;
    }
    assert_eq!(check(&w).1, "dwell");

    w = base.clone();
    w.people[0].leg_radius = 0.0;
    assert_eq!(
        check(&w),
        ("people[0]".into(), "leg_radius".into(), check(&w).2)
    );

    // Home: outside, inside a shelf, inside a pillar, too close to a wall, just far enough.
    w = base.clone();
    w.home = [-1.0, 1.0, 0.0];
    assert_eq!(check(&w).1, "home");
    w.home = [3.5, 3.0, 0.0];
    assert!(check(&w).2.contains("shelves[0]"));
    w.home = [5.0, 1.05, 0.0];
    assert!(check(&w).2.contains("pillars[0]"));
    w.home = [0.29, 1.0, 0.0];
    assert!(check(&w).2.contains("walls[3]"));
    w.home = [0.31, 1.0, 0.0];
    w.validate("t").unwrap();
    w.home[2] = f32::NAN;
    assert_eq!(check(&w).1, "home");
}

#[test]
fn builtin_worlds_load_and_unknown_names_are_refused() {
    for name in builtin_worlds::NAMES {
        let w = builtin_worlds::load(name).unwrap();
        assert_eq!(w.name, *name);
        let back = World::from_toml_str(&w.to_toml_string().unwrap(), name).unwrap();
        assert_eq!(back, w, "{name} round trip");
        let text = builtin_worlds::source(name).unwrap();
        let seed = builtin_worlds::seed(name).unwrap();
        assert!(
            text.contains(&format!("seed {seed}")),
            "{name}: seed in the header"
        );
    }
    let e = builtin_worlds::load("supermarket").unwrap_err();
    assert!(matches!(e, WorldError::UnknownBuiltin { .. }));
    assert!(e.to_string().contains("circles"));
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 2e-3
}

/// Equal up to 2 mm / 2 mrad: the generator uses the platform's `sin`/`cos`, whose last bit
/// may differ elsewhere.
fn nearly_equal(a: &World, b: &World) -> bool {
    let va = toml::Value::try_from(a).unwrap();
    let vb = toml::Value::try_from(b).unwrap();
    fn eq(a: &toml::Value, b: &toml::Value) -> bool {
        use toml::Value::*;
        match (a, b) {
            (Float(x), Float(y)) => close(*x as f32, *y as f32),
            (Array(x), Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| eq(p, q)),
            (Table(x), Table(y)) => {
                x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| eq(v, w)))
            }
            _ => a == b,
        }
    }
    eq(&va, &vb)
}

#[test]
fn embedded_files_match_the_generator() {
    for name in builtin_worlds::NAMES {
        let generated = builtin_worlds::generate(name).unwrap();
        let embedded = builtin_worlds::load(name).unwrap();
        assert!(
            nearly_equal(&generated, &embedded),
            "{name}: sim_min/worlds/{name}.toml differs from its generator; run \
             `cargo run -p contextslam-sim --example write_worlds`"
        );
    }
}

#[test]
fn paper_worlds_follow_section_5_1() {
    for name in ["mixed", "dead-ends", "loops", "circles"] {
        let w = builtin_worlds::load(name).unwrap();
        assert_eq!(w.bounds, [0.0, 0.0, 19.6, 29.5], "{name}");
        let home = [w.home[0], w.home[1]];

        // Closed: with walls only (no bounds), the free space around home never reaches the
        // edge of the grid.
        let closed = FreeSpace::with_open_bounds(&w, 0.05, 0.03).reachable_from(home);
        assert!(closed.count() > 1000, "{name}");
        assert!(!closed.touches_border(), "{name}: the outer boundary leaks");

        // 30 unique text landmarks near walls, facing reachable space, 1–2 m high.
        let robot = FreeSpace::new(&w, 0.05, 0.25).reachable_from(home);
        assert_eq!(w.posters.len(), 30, "{name}");
        assert!(w.signs.is_empty() && w.tags.is_empty());
        let mut texts: Vec<&str> = w
            .posters
            .iter()
            .flat_map(|p| p.text.iter().map(String::as_str))
            .collect();
        assert_eq!(texts.len(), 30);
        texts.sort_unstable();
        texts.dedup();
        assert_eq!(texts.len(), 30, "{name}: landmark strings must be unique");
        for (i, p) in w.posters.iter().enumerate() {
            let d = builtin_worlds::nearest_wall_distance(&w, p.position);
            assert!(d <= 0.2, "{name} posters[{i}] is {d} m from a wall");
            assert!((1.0..=2.0).contains(&p.height), "{name} posters[{i}]");
            let (s, c) = p.facing.sin_cos();
            let front = [p.position[0] + 0.5 * c, p.position[1] + 0.5 * s];
            assert!(
                w.obstacle_distance(front) > 0.3,
                "{name} posters[{i}] faces a wall"
            );
            assert!(
                robot.reaches_front_of(p.position, p.facing, 1.0),
                "{name} posters[{i}]"
            );
        }

        // Corridors ≥ 1.2 m: every landmark can still be approached with 0.5 m inflation
        // (a 1.0 m corridor plus a cell).
        let wide = FreeSpace::new(&w, 0.05, 0.5).reachable_from(home);
        for (i, p) in w.posters.iter().enumerate() {
            assert!(
                wide.reaches_front_of(p.position, p.facing, 1.2),
                "{name} posters[{i}] narrow"
            );
        }

        // 45 people on circles, radius and speed in (0, 1], clear of walls.
        assert_eq!(w.people.len(), 45, "{name}");
        for (i, person) in w.people.iter().enumerate() {
            let Motion::Circle {
                center,
                radius,
                speed,
                ..
            } = person.motion
            else {
                panic!("{name} people[{i}] is not on a circle");
            };
            assert!(
                radius > 0.0 && radius <= 1.0,
                "{name} people[{i}] radius {radius}"
            );
            assert!(
                speed != 0.0 && speed.abs() <= 1.0,
                "{name} people[{i}] speed {speed}"
            );
            for k in 0..64 {
                let a = k as f32 * core::f32::consts::TAU / 64.0;
                let q = [center[0] + radius * a.cos(), center[1] + radius * a.sin()];
                assert!(
                    w.obstacle_distance(q) > 0.2,
                    "{name} people[{i}] touches a wall"
                );
                assert!(
                    robot.contains(q),
                    "{name} people[{i}] outside reachable space"
                );
            }
        }
    }
    // The circles world is made of circles.
    let w = builtin_worlds::load("circles").unwrap();
    assert!(w.walls.len() > 24 * 4 && !w.pillars.is_empty());
}

#[test]
fn store_like_follows_section_5_2_1() {
    for name in ["store-like", "store-like-people"] {
        let w = builtin_worlds::load(name).unwrap();
        assert_eq!(w.bounds, [0.0, 0.0, 7.0, 10.0]);
        assert_eq!(w.signs.len(), 3);
        let mut all = Vec::new();
        for s in &w.signs {
            assert_eq!(s.front.len(), 6);
            assert_eq!(s.front, s.back, "two-sided");
            assert_eq!(s.size, [0.9, 0.6]);
            assert_eq!(s.height, 2.7);
            all.extend(s.front.iter().cloned());
        }
        for c in ["tea", "cereal", "pasta", "household"] {
            assert!(all.iter().any(|s| s == c), "{c}");
        }
        assert!(w.home[1] < 2.0, "home in the front area");
        assert_eq!(w.tags.len(), 3 * 6 * 3);
        for t in &w.tags {
            assert!((0.3..=1.6).contains(&t.height));
        }
        // Aisles 1.8 m wide: distance between the facing shelf faces.
        for pair in w.shelves.windows(2) {
            let gap = (pair[1].center[0] - 0.5 * pair[1].size[1])
                - (pair[0].center[0] + 0.5 * pair[0].size[1]);
            assert!(close(gap, 1.8), "aisle width {gap}");
        }
    }
    assert!(
        builtin_worlds::load("store-like")
            .unwrap()
            .people
            .is_empty()
    );
    assert_eq!(
        builtin_worlds::load("store-like-people")
            .unwrap()
            .people
            .len(),
        3
    );
}

#[test]
fn real_store_follows_section_5_2_2() {
    let w = builtin_worlds::load("real-store").unwrap();
    assert_eq!(w.bounds, [0.0, 0.0, 8.0, 14.0]);
    assert_eq!(w.signs.len(), 3);
    let mut all = Vec::new();
    for s in &w.signs {
        assert!((3..=5).contains(&s.front.len()));
        assert_eq!(s.front, s.back);
        all.extend(s.front.iter().cloned());
    }
    for c in ["crackers", "cereal", "granola", "honey"] {
        assert!(all.iter().any(|s| s == c), "{c}");
    }
    for repeated in ["SALE", "organic"] {
        let n = w
            .posters
            .iter()
            .filter(|p| p.text.iter().any(|t| t == repeated))
            .count();
        assert!(n >= 3, "`{repeated}` on {n} posters");
    }
    assert!(w.posters.len() >= 100);
    assert_eq!(
        builtin_worlds::load("real-store-people")
            .unwrap()
            .people
            .len(),
        2
    );
}

fn params_for(seed: u64) -> StoreParams {
    let pick = |k: u64, n: u64| (seed / k) % n;
    StoreParams {
        name: format!("random-{seed}"),
        aisles: 1 + pick(1, 6) as usize,
        aisle_width: 1.2 + 0.3 * pick(7, 5) as f32,
        shelf_length: 3.0 + 2.0 * pick(11, 5) as f32,
        shelf_depth: 0.4 + 0.2 * pick(13, 3) as f32,
        back_aisle: if pick(17, 3) == 0 {
            0.0
        } else {
            1.2 + 0.4 * pick(19, 3) as f32
        },
        categories_per_sign: 1 + pick(23, 5) as usize,
        products_per_category: 1 + pick(29, 3) as usize,
        clutter: (pick(31, 4) * 20) as usize,
        shoppers: pick(37, 4) as usize,
        ..StoreParams::default()
    }
}

#[test]
fn every_product_tag_is_reachable() {
    for seed in 0..50_u64 {
        let params = params_for(seed * 7919 + 3);
        let w = generate_store(&params, seed).unwrap();
        let reach = FreeSpace::new(&w, 0.05, 0.25).reachable_from([w.home[0], w.home[1]]);
        assert!(!w.tags.is_empty());
        for (i, t) in w.tags.iter().enumerate() {
            let pose = w.tag_pose(t).unwrap();
            assert!(
                reach.reaches_front_of(pose.position, pose.facing, 1.0),
                "seed {seed}: tags[{i}] ({}) cannot be reached; {params:?}",
                t.product
            );
        }
    }
}

#[test]
fn generator_is_deterministic_and_uses_its_parameters() {
    let p = StoreParams {
        aisles: 4,
        categories_per_sign: 4,
        clutter: 30,
        shoppers: 5,
        ..StoreParams::default()
    };
    let a = generate_store(&p, 42).unwrap();
    assert_eq!(a, generate_store(&p, 42).unwrap());
    assert_ne!(a, generate_store(&p, 43).unwrap());
    assert_eq!(a.signs.len(), 4);
    assert_eq!(a.shelves.len(), 5);
    assert_eq!(a.posters.len(), 30);
    assert_eq!(a.people.len(), 5);
    assert!(a.signs.iter().all(|s| s.front.len() == 4));
    assert_eq!(a.tags.len(), 4 * 4 * 3);
    assert!((a.bounds[2] - p.width()).abs() < 1e-3 && (a.bounds[3] - p.length()).abs() < 1e-3);
    // Categories differ between aisles, products come from the dictionary.
    let mut cats: Vec<&String> = a.signs.iter().flat_map(|s| s.front.iter()).collect();
    cats.sort();
    cats.dedup();
    assert_eq!(cats.len(), 16);
    for t in &a.tags {
        assert!(
            CATEGORIES
                .iter()
                .any(|c| c.products.contains(&t.product.as_str()))
        );
    }
    for person in &a.people {
        assert!(matches!(&person.motion, Motion::Waypoints { points, .. } if points.len() >= 4));
    }
    assert!(CATEGORIES.len() >= 20 && CATEGORIES.iter().all(|c| c.products.len() >= 3));
}

#[test]
fn generator_refuses_bad_parameters() {
    let bad = [
        StoreParams {
            aisles: 0,
            ..StoreParams::default()
        },
        StoreParams {
            aisle_width: 1.0,
            ..StoreParams::default()
        },
        StoreParams {
            aisle_width: f32::NAN,
            ..StoreParams::default()
        },
        StoreParams {
            back_aisle: 0.5,
            ..StoreParams::default()
        },
        StoreParams {
            aisles: 10,
            categories_per_sign: 8,
            ..StoreParams::default()
        },
        StoreParams {
            shopper_speed: 0.0,
            ..StoreParams::default()
        },
        StoreParams {
            fixed_categories: vec![vec!["tea".into()]],
            ..StoreParams::default()
        },
        StoreParams {
            aisles: 1,
            fixed_categories: vec![vec!["unobtainium".into()]],
            ..StoreParams::default()
        },
    ];
    for p in &bad {
        let e = generate_store(p, 1).unwrap_err();
        assert!(matches!(e, WorldError::Params { .. }), "{p:?}: {e:?}");
    }
    // Dead-end aisles (no back cross-aisle) are fine.
    generate_store(
        &StoreParams {
            back_aisle: 0.0,
            ..StoreParams::default()
        },
        1,
    )
    .unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn generated_stores_round_trip(seed in any::<u64>(), shape in any::<u64>()) {
        let w = generate_store(&params_for(shape), seed).unwrap();
        let text = w.to_toml_string().unwrap();
        let back = World::from_toml_str(&text, "round-trip").unwrap();
        prop_assert_eq!(back, w);
    }

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,200}") {
        let _ = World::from_toml_str(&text, "fuzz");
    }

    #[test]
    fn mangled_example_never_panics(cut in 0_usize..2000, insert in "[\\[\\]=\"a-z0-9., \n]{0,8}") {
        let base = doc_example();
        let mut at = cut.min(base.len());
        while !base.is_char_boundary(at) {
            at -= 1;
        }
        let text = format!("{}{insert}{}", &base[..at], &base[at..]);
        let _ = World::from_toml_str(&text, "fuzz");
    }
}
