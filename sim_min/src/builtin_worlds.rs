//! The built-in worlds: the paper's four §5.1 environments and its two §5.2 stores, as data
//! files in `sim_min/worlds/` embedded in the binary.
//!
//! The files are written by [`file_text`] (run `cargo run -p contextslam-sim --example
//! write_worlds`); a test checks that the embedded files are what the generator makes, so the
//! two cannot drift apart. `WORLD_FORMAT.md` ("Built-in worlds") describes each one.

use core::f32::consts::PI;

use contextslam_core::rng::SlamRng;

use crate::store_generator::{FreeSpace, StoreParams, generate_store, mm};
use crate::world::{
    FORMAT_VERSION, Motion, Person, Pillar, Poster, Wall, World, WorldError, point_segment_distance,
};

/// The names [`load`] knows.
pub const NAMES: &[&str] = &[
    "mixed",
    "dead-ends",
    "loops",
    "circles",
    "store-like",
    "store-like-people",
    "real-store",
    "real-store-people",
];

/// Width and length of the §5.1 worlds (m).
pub const PAPER_WORLD_SIZE: [f32; 2] = [19.6, 29.5];

/// Number of text landmarks in each §5.1 world.
pub const PAPER_LANDMARKS: usize = 30;

/// Number of people on circular paths in each §5.1 world.
pub const PAPER_PEOPLE: usize = 45;

/// The embedded file of world `name`.
#[must_use]
pub fn source(name: &str) -> Option<&'static str> {
    Some(match name {
        "mixed" => include_str!("../worlds/mixed.toml"),
        "dead-ends" => include_str!("../worlds/dead-ends.toml"),
        "loops" => include_str!("../worlds/loops.toml"),
        "circles" => include_str!("../worlds/circles.toml"),
        "store-like" => include_str!("../worlds/store-like.toml"),
        "store-like-people" => include_str!("../worlds/store-like-people.toml"),
        "real-store" => include_str!("../worlds/real-store.toml"),
        "real-store-people" => include_str!("../worlds/real-store-people.toml"),
        _ => return None,
    })
}

/// Parses and validates the built-in world `name` (origin `builtin:<name>` in errors).
///
/// # Errors
/// [`WorldError::UnknownBuiltin`] for a name not in [`NAMES`]; otherwise only if an embedded
/// file is broken (a test prevents that).
pub fn load(name: &str) -> Result<World, WorldError> {
    let text = source(name).ok_or_else(|| unknown(name))?;
    World::from_toml_str(text, &format!("builtin:{name}"))
}

fn unknown(name: &str) -> WorldError {
    WorldError::UnknownBuiltin {
        name: name.to_owned(),
        known: NAMES.join(", "),
    }
}

/// The seed world `name` was generated with (also written in its file).
#[must_use]
pub fn seed(name: &str) -> Option<u64> {
    Some(match name {
        "mixed" => 5101,
        "dead-ends" => 5102,
        "loops" => 5103,
        "circles" => 5104,
        "store-like" => 5211,
        "store-like-people" => 5212,
        "real-store" => 5221,
        "real-store-people" => 5222,
        _ => return None,
    })
}

fn description(name: &str) -> &'static str {
    match name {
        "mixed" => "paper §5.1, Figure 5a: aisles, dead-ends and closed paths",
        "dead-ends" => "paper §5.1, Figure 5b: aisles having dead-ends",
        "loops" => "paper §5.1, Figure 5c: many closed paths",
        "circles" => "paper §5.1, Figure 5d: circular spaces with closed paths and dead-ends",
        "store-like" => "paper §5.2.1: store-like environment, no people",
        "store-like-people" => "paper §5.2.1: store-like environment, three shoppers",
        "real-store" => "paper §5.2.2: grocery store section, no people",
        "real-store-people" => "paper §5.2.2: grocery store section, two shoppers",
        _ => "",
    }
}

/// Builds world `name` from code: its layout and its seed.
///
/// # Errors
/// [`WorldError::UnknownBuiltin`] for a name not in [`NAMES`]; [`WorldError::Generate`] if
/// the landmarks or people could not be placed.
pub fn generate(name: &str) -> Result<World, WorldError> {
    let seed = seed(name).ok_or_else(|| unknown(name))?;
    match name {
        "store-like" => generate_store(&StoreParams::store_like(0), seed),
        "store-like-people" => generate_store(&StoreParams::store_like(3), seed),
        "real-store" => generate_store(&StoreParams::real_store(0), seed),
        "real-store-people" => generate_store(&StoreParams::real_store(2), seed),
        _ => {
            let layout = match name {
                "mixed" => layout_mixed(),
                "dead-ends" => layout_dead_ends(),
                "loops" => layout_loops(),
                "circles" => layout_circles(),
                _ => return Err(unknown(name)),
            };
            decorate(name, layout, seed)
        }
    }
}

/// The file of world `name` as [`generate`] makes it: a comment header (what it is, the
/// seed, how to regenerate) and the TOML.
///
/// # Errors
/// As [`generate`], or [`WorldError::Serialize`].
pub fn file_text(name: &str) -> Result<String, WorldError> {
    let world = generate(name)?;
    let seed = seed(name).ok_or_else(|| unknown(name))?;
    Ok(format!(
        "# contextslam world `{name}`: {}.\n\
         # Generated with seed {seed} by contextslam_sim::builtin_worlds::file_text;\n\
         # regenerate with `cargo run -p contextslam-sim --example write_worlds`.\n\
         # The format is described in sim_min/WORLD_FORMAT.md (format_version {FORMAT_VERSION}).\n\n{}",
        description(name),
        world.to_toml_string()?
    ))
}

// ---------------------------------------------------------------------------------------
// §5.1 layouts: walls (and a few pillars), the home pose.

struct Layout {
    walls: Vec<Wall>,
    pillars: Vec<Pillar>,
    home: [f32; 3],
}

impl Layout {
    fn new(home: [f32; 3]) -> Self {
        let mut l = Layout {
            walls: Vec::new(),
            pillars: Vec::new(),
            home,
        };
        let [w, h] = PAPER_WORLD_SIZE;
        l.rect(0.0, 0.0, w, h);
        l
    }

    fn seg(&mut self, x0: f32, y0: f32, x1: f32, y1: f32) {
        self.walls.push(Wall {
            a: [mm(x0), mm(y0)],
            b: [mm(x1), mm(y1)],
            height: 2.5,
        });
    }

    /// A closed rectangle of walls.
    fn rect(&mut self, x0: f32, y0: f32, x1: f32, y1: f32) {
        self.seg(x0, y0, x1, y0);
        self.seg(x1, y0, x1, y1);
        self.seg(x1, y1, x0, y1);
        self.seg(x0, y1, x0, y0);
    }

    /// An arc of `n` wall segments from `a0` to `a1` degrees around `(cx, cy)`, leaving out
    /// every segment that touches a gap `(direction in degrees, width in m)`.
    #[allow(clippy::too_many_arguments)]
    fn arc(&mut self, cx: f32, cy: f32, r: f32, a0: f32, a1: f32, n: usize, gaps: &[(f32, f32)]) {
        let step = (a1 - a0) / n as f32;
        for k in 0..n {
            let t0 = a0 + step * k as f32;
            let t1 = t0 + step;
            let mid = 0.5 * (t0 + t1);
            let in_gap = gaps.iter().any(|&(g, width)| {
                let half_gap = (0.5 * width / r).to_degrees();
                let d = (mid - g).rem_euclid(360.0);
                let d = d.min(360.0 - d);
                d < 0.5 * step.abs() + half_gap
            });
            if in_gap {
                continue;
            }
            let (s0, c0) = t0.to_radians().sin_cos();
            let (s1, c1) = t1.to_radians().sin_cos();
            self.seg(cx + r * c0, cy + r * s0, cx + r * c1, cy + r * s1);
        }
    }

    fn pillar(&mut self, x: f32, y: f32, r: f32) {
        self.pillars.push(Pillar {
            center: [mm(x), mm(y)],
            radius: mm(r),
            height: 2.5,
        });
    }
}

/// (1) mixed: a block of loop aisles, a comb of dead-ends, a loop around a large block, a
/// long dead-end corridor and an L-shaped pocket.
fn layout_mixed() -> Layout {
    let mut l = Layout::new([1.2, 1.5, 0.0]);
    for x in [2.5, 5.0, 7.5] {
        l.rect(x, 4.0, x + 1.0, 13.0);
    }
    l.seg(16.0, 3.0, 16.0, 14.0);
    for y in [3.0, 5.6, 8.4, 11.2, 14.0] {
        l.seg(10.5, y, 16.0, y);
    }
    l.rect(4.0, 17.5, 13.0, 21.0);
    l.seg(2.0, 23.5, 12.0, 23.5);
    l.seg(2.0, 26.0, 12.0, 26.0);
    l.seg(12.0, 23.5, 12.0, 26.0);
    l.seg(15.0, 17.0, 15.0, 27.0);
    l.seg(15.0, 27.0, 17.5, 27.0);
    l
}

/// (2) dead-ends: a spine along the left wall and nine aisles off it, all closed at the right
/// wall, three with a side stub.
fn layout_dead_ends() -> Layout {
    let mut l = Layout::new([1.3, 1.5, 0.0]);
    for (x, y) in [
        (2.6, 3.0),
        (2.6, 5.6),
        (4.5, 8.8),
        (2.6, 11.4),
        (3.5, 14.8),
        (2.6, 17.4),
        (4.0, 20.6),
        (2.6, 23.4),
        (2.6, 26.4),
    ] {
        l.seg(x, y, PAPER_WORLD_SIZE[0], y);
    }
    l.seg(12.0, 5.6, 12.0, 7.2);
    l.seg(10.0, 11.4, 10.0, 13.0);
    l.seg(14.0, 23.4, 14.0, 22.0);
    l
}

/// (3) loops: a grid of blocks with 1.8–2 m corridors, two merged pairs, one block left out
/// (a plaza with a pillar).
fn layout_loops() -> Layout {
    let mut l = Layout::new([1.0, 1.5, 0.0]);
    let cols = [(2.0, 4.6), (6.4, 9.0), (10.8, 13.4), (15.2, 17.6)];
    let rows = [
        (3.5, 7.5),
        (9.3, 13.0),
        (14.8, 18.8),
        (20.6, 24.2),
        (26.0, 27.6),
    ];
    for (r, &(y0, y1)) in rows.iter().enumerate() {
        let mut c = 0;
        while c < cols.len() {
            let (x0, mut x1) = cols[c];
            let merged = (r == 1 && c == 1) || (r == 3 && c == 0);
            if merged {
                x1 = cols[c + 1].1;
                c += 1;
            }
            if !(r == 2 && c == 2) {
                l.rect(x0, y0, x1, y1);
            }
            c += 1;
        }
    }
    l.pillar(12.1, 16.8, 0.4);
    l
}

/// (4) circles: two round rooms (one with a round island, one with a round dead-end room in
/// it), three half-round alcoves on the outer walls, round pillars.
fn layout_circles() -> Layout {
    let mut l = Layout::new([1.5, 1.3, 0.0]);
    l.arc(
        9.8,
        8.4,
        5.8,
        0.0,
        360.0,
        40,
        &[(270.0, 2.0), (90.0, 2.0), (180.0, 1.8)],
    );
    l.arc(9.8, 8.4, 2.4, 0.0, 360.0, 32, &[]);
    l.arc(9.8, 21.7, 6.2, 0.0, 360.0, 48, &[(270.0, 2.0), (0.0, 1.8)]);
    l.arc(9.8, 21.7, 2.8, 0.0, 360.0, 28, &[(90.0, 1.8)]);
    l.arc(19.6, 12.0, 1.8, 90.0, 270.0, 16, &[(180.0, 1.6)]);
    l.arc(0.0, 19.5, 1.8, -90.0, 90.0, 16, &[(0.0, 1.6)]);
    l.arc(4.0, 29.5, 2.0, 180.0, 360.0, 16, &[(270.0, 1.6)]);
    for y in [18.0, 22.0, 26.0] {
        l.pillar(17.8, y, 0.3);
    }
    l
}

// ---------------------------------------------------------------------------------------
// §5.1 decoration: 30 text landmarks on walls, 45 people on circles.

/// Grid and inflation used to decide what is free for landmarks and people (m).
const CELL: f32 = 0.05;
const ROBOT_RADIUS: f32 = 0.25;

/// Most tries for placing landmarks and people before giving up.
const MAX_TRIES: usize = 200_000;

fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = if ca == *cb {
                prev
            } else {
                1 + prev.min(row[j]).min(cur)
            };
            prev = cur;
        }
    }
    row[b.len()]
}

fn random_text(rng: &mut SlamRng) -> String {
    const ALPHABET: &[u8] = b"ABCDEFGHJKLMNPQRSTUVWXYZ23456789";
    let len = 6 + rng.below_u64(3) as usize;
    (0..len)
        .map(|_| char::from(ALPHABET[rng.below_u64(ALPHABET.len() as u64) as usize]))
        .collect()
}

fn decorate(name: &str, layout: Layout, seed: u64) -> Result<World, WorldError> {
    let [w, h] = PAPER_WORLD_SIZE;
    let mut world = World {
        walls: layout.walls,
        pillars: layout.pillars,
        ..World::empty(name, [0.0, 0.0, w, h], layout.home)
    };
    let mut rng = SlamRng::from_seed(seed);
    let free =
        FreeSpace::new(&world, CELL, ROBOT_RADIUS).reachable_from([world.home[0], world.home[1]]);
    let fail = |what: &str| WorldError::Generate {
        origin: name.to_owned(),
        message: format!("could not place {what} in {MAX_TRIES} tries"),
    };

    // Landmarks: a point on a wall (away from its ends), a side, 3–15 cm off the wall,
    // facing away from it into reachable space, 2 m from each other, texts at least 3 edits
    // apart.
    let lengths: Vec<f32> = world
        .walls
        .iter()
        .map(|w| (w.b[0] - w.a[0]).hypot(w.b[1] - w.a[1]))
        .collect();
    let total: f32 = lengths.iter().sum();
    let mut tries = 0;
    while world.posters.len() < PAPER_LANDMARKS {
        tries += 1;
        if tries > MAX_TRIES {
            return Err(fail("30 landmarks"));
        }
        let mut u = rng.uniform() * total;
        let mut k = 0;
        while k + 1 < lengths.len() && u >= lengths[k] {
            u -= lengths[k];
            k += 1;
        }
        let (wall, len) = (&world.walls[k], lengths[k]);
        if len < 0.5 {
            continue;
        }
        let s = 0.2 + rng.uniform() * (len - 0.4);
        let dir = [(wall.b[0] - wall.a[0]) / len, (wall.b[1] - wall.a[1]) / len];
        let side = if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
        let n = [-dir[1] * side, dir[0] * side];
        let off = 0.03 + 0.12 * rng.uniform();
        let q = [wall.a[0] + s * dir[0], wall.a[1] + s * dir[1]];
        let p = [mm(q[0] + off * n[0]), mm(q[1] + off * n[1])];
        let front = [p[0] + 0.6 * n[0], p[1] + 0.6 * n[1]];
        let facing = n[1].atan2(n[0]);
        let height = mm(1.0 + rng.uniform());
        let text = random_text(&mut rng);
        let open_ahead = [0.3_f32, 0.5, 0.8]
            .iter()
            .all(|t| world.obstacle_distance([p[0] + t * n[0], p[1] + t * n[1]]) >= 0.35);
        if !free.contains(front)
            || !open_ahead
            || world.obstacle_distance(p) < off - 0.002
            || world
                .posters
                .iter()
                .any(|o| (o.position[0] - p[0]).hypot(o.position[1] - p[1]) < 2.0)
            || world
                .posters
                .iter()
                .any(|o| o.text.iter().any(|t| levenshtein(t, &text) < 3))
        {
            continue;
        }
        world.posters.push(Poster {
            position: p,
            height,
            facing,
            letter_height: 0.1,
            text: vec![text],
        });
    }

    // People: radius U(0, 1] m, speed U(0, 1] m/s either way round, the whole circle in
    // reachable space (so 0.25 m from every wall), 1 m clear of the home pose.
    let mut tries = 0;
    while world.people.len() < PAPER_PEOPLE {
        tries += 1;
        if tries > MAX_TRIES {
            return Err(fail("45 people"));
        }
        let radius = ((rng.uniform_open0() * 1000.0).ceil() / 1000.0).min(1.0);
        let speed = ((rng.uniform_open0() * 1000.0).ceil() / 1000.0).min(1.0);
        let speed = if rng.uniform() < 0.5 { speed } else { -speed };
        let phase = mm(2.0 * PI * rng.uniform());
        let c = [
            mm(radius + rng.uniform() * (w - 2.0 * radius)),
            mm(radius + rng.uniform() * (h - 2.0 * radius)),
        ];
        if (c[0] - world.home[0]).hypot(c[1] - world.home[1]) < radius + 1.0 {
            continue;
        }
        let samples = ((2.0 * PI * radius / CELL).ceil() as usize).max(8);
        let clear = (0..samples).all(|i| {
            let a = 2.0 * PI * i as f32 / samples as f32;
            free.contains([c[0] + radius * a.cos(), c[1] + radius * a.sin()])
        });
        if !clear {
            continue;
        }
        world.people.push(Person {
            motion: Motion::Circle {
                center: c,
                radius,
                speed,
                phase,
            },
            leg_radius: 0.06,
            leg_spacing: 0.25,
            height: 1.7,
        });
    }
    world.validate(&format!("generated:{name}:seed={seed}"))?;
    Ok(world)
}

/// Distance from `p` to the nearest wall of `world` (for tests and tools).
#[must_use]
pub fn nearest_wall_distance(world: &World, p: [f32; 2]) -> f32 {
    world
        .walls
        .iter()
        .map(|w| point_segment_distance(p, w.a, w.b))
        .fold(f32::INFINITY, f32::min)
}
