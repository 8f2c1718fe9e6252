//! Random grocery stores: parallel aisles between shelves, a front area with the robot's home,
//! two-sided aisle signs naming the categories of each aisle, product tags on the shelf faces,
//! clutter (posters, packaging text, repeated strings) and shoppers walking through the aisles.
//!
//! Everything is drawn from one seeded [`SlamRng`], so a seed and the parameters fix the
//! world. Also here: [`FreeSpace`], a rasterised occupancy of a world with obstacles inflated
//! by a radius, with a breadth-first search, which the generators and the tests use to check
//! that what the robot must see can be reached.
//!
//! Layout (x across the aisles, y along them; the front area at small y):
//!
//! ```text
//!  y ▲   back wall
//!    │  ┌─────────────────────────────┐
//!    │  │        back cross-aisle      │
//!    │  │▓ │ aisle 0 │▓▓│ aisle 1 │▓▓│ … ▓│   ▓ shelves (ids S0 … Sn, left to right)
//!    │  │▓ │   [sign]│▓▓│  [sign] │▓▓│   ▓│
//!    │  │         front area  (home)        │
//!    │  └─────────────────────────────┘
//!    └──────────────────────────────────────► x
//! ```

use core::f32::consts::{FRAC_PI_2, PI};
use std::collections::VecDeque;

use contextslam_core::rng::SlamRng;

use crate::world::{
    Motion, Person, Poster, ProductTag, Shelf, ShelfFace, Sign, TEXT_MAX_BYTES, Wall, World,
    WorldError, point_segment_distance,
};

/// A product category and a few products in it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Category {
    /// The word on the aisle sign.
    pub name: &'static str,
    /// Products (the strings on their tags).
    pub products: &'static [&'static str],
}

const fn cat(name: &'static str, products: &'static [&'static str]) -> Category {
    Category { name, products }
}

/// The built-in dictionary: 32 categories with 3 products each.
pub const CATEGORIES: &[Category] = &[
    cat("tea", &["green tea", "black tea", "chamomile tea"]),
    cat(
        "coffee",
        &["ground coffee", "espresso beans", "instant coffee"],
    ),
    cat("cereal", &["corn flakes", "bran flakes", "rice puffs"]),
    cat("pasta", &["spaghetti", "penne", "fusilli"]),
    cat("household", &["dish soap", "paper towels", "trash bags"]),
    cat("crackers", &["saltines", "rice crackers", "rye crisps"]),
    cat("granola", &["oat granola", "nut granola", "granola bars"]),
    cat("honey", &["clover honey", "wildflower honey", "honeycomb"]),
    cat("rice", &["basmati rice", "jasmine rice", "brown rice"]),
    cat("sauce", &["tomato sauce", "pesto", "alfredo sauce"]),
    cat("soup", &["chicken soup", "lentil soup", "miso soup"]),
    cat("juice", &["orange juice", "apple juice", "grape juice"]),
    cat(
        "water",
        &["spring water", "sparkling water", "mineral water"],
    ),
    cat("snacks", &["potato chips", "pretzels", "popcorn"]),
    cat("candy", &["chocolate bar", "gummy bears", "licorice"]),
    cat(
        "cookies",
        &["oatmeal cookies", "shortbread", "ginger snaps"],
    ),
    cat("baking", &["flour", "baking soda", "cane sugar"]),
    cat("spices", &["black pepper", "cinnamon", "paprika"]),
    cat("oil", &["olive oil", "canola oil", "sesame oil"]),
    cat("canned", &["canned beans", "canned corn", "canned tuna"]),
    cat(
        "jam",
        &["strawberry jam", "apricot jam", "orange marmalade"],
    ),
    cat("nuts", &["almonds", "cashews", "walnuts"]),
    cat(
        "oatmeal",
        &["rolled oats", "steel cut oats", "instant oats"],
    ),
    cat("cleaning", &["glass cleaner", "bleach", "floor cleaner"]),
    cat(
        "laundry",
        &["laundry detergent", "fabric softener", "stain remover"],
    ),
    cat("paper", &["toilet paper", "tissues", "napkins"]),
    cat("pet food", &["dog food", "cat food", "bird seed"]),
    cat("baby", &["baby food", "diapers", "baby wipes"]),
    cat("condiments", &["ketchup", "mustard", "mayonnaise"]),
    cat("soda", &["cola", "lemon soda", "ginger ale"]),
    cat("frozen", &["frozen peas", "ice cream", "frozen pizza"]),
    cat("dairy", &["whole milk", "cheddar", "yogurt"]),
];

/// Strings of clutter: packaging and poster text. Several are meant to repeat.
const CLUTTER: &[&str] = &[
    "SALE",
    "organic",
    "NEW",
    "2 FOR 1",
    "fresh",
    "family size",
    "gluten free",
    "low fat",
    "natural",
    "best before",
    "Crunchy Oats",
    "Golden Valley",
    "Happy Farm",
    "Sunrise",
    "Maple Ridge",
    "extra value",
    "net wt 500 g",
    "limited edition",
    "club price",
    "made locally",
];

/// Posters in the front area and on the end caps.
const WALL_POSTERS: &[&str] = &["SALE", "organic", "WELCOME", "fresh", "club price", "NEW"];

/// What store [`generate_store`] builds. Lengths in metres, speeds in m/s, times in s.
#[derive(Clone, Debug, PartialEq)]
pub struct StoreParams {
    /// The world's name.
    pub name: String,
    /// Number of aisles, 1–10.
    pub aisles: usize,
    /// Width of an aisle: the free corridor between two shelf faces, 1.2–5.
    pub aisle_width: f32,
    /// Length of the shelves along the aisle, 2–50.
    pub shelf_length: f32,
    /// Depth of the shelves between two aisles (tags on both faces), 0.3–2.
    pub shelf_depth: f32,
    /// Depth of the shelves against the side walls, 0.2–1.
    pub wall_shelf_depth: f32,
    /// Shelf height, 0.5–3.
    pub shelf_height: f32,
    /// Depth of the open front area (with the home pose), 1.5–20.
    pub front_depth: f32,
    /// Width of the cross-aisle behind the shelves: 0 (aisles end at the back wall) or 1.2–10.
    pub back_aisle: f32,
    /// Categories on each aisle sign, 1–8; `aisles × categories_per_sign` must not exceed
    /// the dictionary when `fixed_categories` is empty.
    pub categories_per_sign: usize,
    /// Tags per category, 1–3.
    pub products_per_category: usize,
    /// If not empty: the categories of each aisle (one list per aisle, names from
    /// [`CATEGORIES`]), instead of a random draw.
    pub fixed_categories: Vec<Vec<String>>,
    /// Height of the signs' bottom edge, above `shelf_height`.
    pub sign_height: f32,
    /// Sign board `[width, height]`.
    pub sign_size: [f32; 2],
    /// Letter height on the signs.
    pub sign_letter_height: f32,
    /// Number of clutter items (packaging text on shelf faces, posters on walls and end caps),
    /// 0–2000.
    pub clutter: usize,
    /// Number of shoppers, 0–100.
    pub shoppers: usize,
    /// Mean walking speed of the shoppers, in (0, 2].
    pub shopper_speed: f32,
    /// Stop at each waypoint, ≥ 0.
    pub dwell: f32,
}

impl Default for StoreParams {
    /// A small three-aisle store with a little clutter and no shoppers.
    fn default() -> Self {
        StoreParams {
            name: "generated-store".to_owned(),
            aisles: 3,
            aisle_width: 1.8,
            shelf_length: 6.6,
            shelf_depth: 0.5,
            wall_shelf_depth: 0.3,
            shelf_height: 1.8,
            front_depth: 2.0,
            back_aisle: 1.4,
            categories_per_sign: 6,
            products_per_category: 3,
            fixed_categories: Vec::new(),
            sign_height: 2.7,
            sign_size: [0.9, 0.6],
            sign_letter_height: 0.07,
            clutter: 0,
            shoppers: 0,
            shopper_speed: 0.8,
            dwell: 4.0,
        }
    }
}

fn owned(list: &[&[&str]]) -> Vec<Vec<String>> {
    list.iter()
        .map(|aisle| aisle.iter().map(|s| (*s).to_owned()).collect())
        .collect()
}

impl StoreParams {
    /// §5.2.1's store-like environment: 7 × 10 m, a 2 m deep front area, three 1.8 m
    /// aisles, six categories per two-sided sign 2.7 m up (tea, cereal, pasta, household in
    /// different aisles), `shoppers` people.
    #[must_use]
    pub fn store_like(shoppers: usize) -> Self {
        StoreParams {
            name: if shoppers == 0 {
                "store-like".to_owned()
            } else {
                "store-like-people".to_owned()
            },
            fixed_categories: owned(&[
                &["tea", "coffee", "juice", "water", "snacks", "candy"],
                &["cereal", "oatmeal", "baking", "spices", "canned", "soup"],
                &["pasta", "rice", "sauce", "household", "cleaning", "paper"],
            ]),
            shoppers,
            ..StoreParams::default()
        }
    }

    /// §5.2.2's grocery store section: 8 × 14 m, a 4 m deep front area, three 2.1 m aisles
    /// with 8.6 m shelves, 3–5 categories per sign (crackers, cereal, granola, honey among
    /// them), much clutter, `shoppers` people.
    #[must_use]
    pub fn real_store(shoppers: usize) -> Self {
        StoreParams {
            name: if shoppers == 0 {
                "real-store".to_owned()
            } else {
                "real-store-people".to_owned()
            },
            aisles: 3,
            aisle_width: 2.1,
            shelf_length: 8.6,
            shelf_depth: 0.5,
            wall_shelf_depth: 0.35,
            shelf_height: 1.9,
            front_depth: 4.0,
            back_aisle: 1.4,
            categories_per_sign: 5,
            products_per_category: 3,
            fixed_categories: owned(&[
                &["crackers", "cookies", "snacks", "nuts"],
                &["cereal", "granola", "oatmeal", "coffee", "tea"],
                &["honey", "jam", "condiments"],
            ]),
            sign_height: 2.4,
            sign_size: [1.2, 0.5],
            sign_letter_height: 0.08,
            clutter: 120,
            shoppers,
            shopper_speed: 0.7,
            dwell: 6.0,
        }
    }

    /// A store drawn from `seed` for randomized trials: 2–6 aisles 1.5–2.6 m wide, shelves
    /// 4–12 m long and 0.4–1 m deep, a 2–5 m front area, a 1.4–2.5 m back cross-aisle (aisles
    /// open at both ends, §3), 3–5 categories per sign from the whole dictionary, 0–60 clutter strings, and
    /// `shoppers` people. Every draw stays inside [`generate_store`]'s ranges (the dictionary
    /// holds 32 categories ≥ 6 aisles × 5).
    #[must_use]
    pub fn random(seed: u64, shoppers: usize) -> Self {
        let mut rng = SlamRng::from_seed(seed ^ 0x5701_e6e5_0000_0000);
        let aisles = 2 + (rng.below_u64(5) as usize);
        let categories_per_sign = 3 + (rng.below_u64(3) as usize);
        let mut between = |lo: f32, hi: f32| lo + (hi - lo) * rng.uniform();
        let aisle_width = between(1.5, 2.6);
        let shelf_length = between(4.0, 12.0);
        let shelf_depth = between(0.4, 1.0);
        let front_depth = between(2.0, 5.0);
        // Aisles open at both ends (§3): always a back cross-aisle.
        let back_aisle = between(1.4, 2.5);
        let clutter = between(0.0, 60.0) as usize;
        StoreParams {
            name: format!("generated-{seed}"),
            aisles,
            aisle_width,
            shelf_length,
            shelf_depth,
            front_depth,
            back_aisle,
            categories_per_sign,
            clutter,
            shoppers,
            ..StoreParams::default()
        }
    }

    /// Width of the store (m).
    #[must_use]
    pub fn width(&self) -> f32 {
        let n = self.aisles as f32;
        2.0 * self.wall_shelf_depth + n * self.aisle_width + (n - 1.0) * self.shelf_depth
    }

    /// Length of the store (m).
    #[must_use]
    pub fn length(&self) -> f32 {
        self.front_depth + self.shelf_length + self.back_aisle
    }

    fn check(&self) -> Result<(), WorldError> {
        fn range(field: &'static str, v: f32, lo: f32, hi: f32) -> Result<(), WorldError> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(WorldError::Params {
                    field,
                    message: format!("{v} is not in [{lo}, {hi}]"),
                })
            }
        }
        fn count(field: &'static str, v: usize, lo: usize, hi: usize) -> Result<(), WorldError> {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(WorldError::Params {
                    field,
                    message: format!("{v} is not in [{lo}, {hi}]"),
                })
            }
        }
        if self.name.trim().is_empty() {
            return Err(WorldError::Params {
                field: "name",
                message: "empty name".to_owned(),
            });
        }
        count("aisles", self.aisles, 1, 10)?;
        range("aisle_width", self.aisle_width, 1.2, 5.0)?;
        range("shelf_length", self.shelf_length, 2.0, 50.0)?;
        range("shelf_depth", self.shelf_depth, 0.3, 2.0)?;
        range("wall_shelf_depth", self.wall_shelf_depth, 0.2, 1.0)?;
        range("shelf_height", self.shelf_height, 0.5, 3.0)?;
        range("front_depth", self.front_depth, 1.5, 20.0)?;
        if self.back_aisle != 0.0 {
            range("back_aisle", self.back_aisle, 1.2, 10.0)?;
        }
        count("categories_per_sign", self.categories_per_sign, 1, 8)?;
        count("products_per_category", self.products_per_category, 1, 3)?;
        range("sign_height", self.sign_height, self.shelf_height, 10.0)?;
        range("sign_size[0]", self.sign_size[0], 0.1, 5.0)?;
        range("sign_size[1]", self.sign_size[1], 0.1, 5.0)?;
        range(
            "sign_letter_height",
            self.sign_letter_height,
            0.005,
            self.sign_size[1],
        )?;
        count("clutter", self.clutter, 0, 2000)?;
        count("shoppers", self.shoppers, 0, 100)?;
        if !(self.shopper_speed.is_finite()
            && self.shopper_speed > 0.0
            && self.shopper_speed <= 2.0)
        {
            return Err(WorldError::Params {
                field: "shopper_speed",
                message: format!("{} m/s is not in (0, 2] m/s", self.shopper_speed),
            });
        }
        range("dwell", self.dwell, 0.0, 3600.0)?;
        if self.fixed_categories.is_empty() {
            let need = self.aisles * self.categories_per_sign;
            if need > CATEGORIES.len() {
                return Err(WorldError::Params {
                    field: "categories_per_sign",
                    message: format!(
                        "{} aisles × {} categories need {need} categories; the dictionary has {}",
                        self.aisles,
                        self.categories_per_sign,
                        CATEGORIES.len()
                    ),
                });
            }
        } else {
            if self.fixed_categories.len() != self.aisles {
                return Err(WorldError::Params {
                    field: "fixed_categories",
                    message: format!(
                        "{} lists for {} aisles",
                        self.fixed_categories.len(),
                        self.aisles
                    ),
                });
            }
            for list in &self.fixed_categories {
                count("fixed_categories", list.len(), 1, 8)?;
                for name in list {
                    if category(name).is_none() {
                        return Err(WorldError::Params {
                            field: "fixed_categories",
                            message: format!("`{name}` is not in the category dictionary"),
                        });
                    }
                }
            }
        }
        Ok(())
    }
}

/// The dictionary entry named `name`.
#[must_use]
pub fn category(name: &str) -> Option<&'static Category> {
    CATEGORIES.iter().find(|c| c.name == name)
}

/// Rounds to millimetres, so written files read cleanly and round-trip exactly.
pub(crate) fn mm(v: f32) -> f32 {
    (v * 1000.0).round() / 1000.0
}

fn pick<'a, T>(rng: &mut SlamRng, items: &'a [T]) -> Option<&'a T> {
    let n = u64::try_from(items.len()).ok()?;
    let i = usize::try_from(rng.below_u64(n)).ok()?;
    items.get(i)
}

fn shuffle<T>(rng: &mut SlamRng, items: &mut [T]) {
    for i in (1..items.len()).rev() {
        let j = usize::try_from(rng.below_u64(i as u64 + 1)).unwrap_or(0);
        items.swap(i, j);
    }
}

fn uniform(rng: &mut SlamRng, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.uniform()
}

/// The face of shelf `k` (0 = left wall shelf) that faces aisle `a`, and the shelf's index.
/// Shelves are rotated by π/2: local +x is world +y, so the local front (+y) faces world −x.
fn aisle_faces(a: usize) -> [(usize, ShelfFace); 2] {
    // Left side of aisle a: shelf a's +x side (local back); right side: shelf a+1's −x side.
    [(a, ShelfFace::Back), (a + 1, ShelfFace::Front)]
}

/// Builds a store from `params`, every random choice from `seed`.
///
/// # Errors
/// [`WorldError::Params`] for parameters out of range; [`WorldError::Invalid`] if the result
/// fails [`World::validate`] (a bug, reported rather than hidden).
pub fn generate_store(params: &StoreParams, seed: u64) -> Result<World, WorldError> {
    params.check()?;
    let mut rng = SlamRng::from_seed(seed);
    let width = mm(params.width());
    let length = mm(params.length());
    let y0 = params.front_depth;
    let y1 = params.front_depth + params.shelf_length;
    let mut world = World::empty(
        &params.name,
        [0.0, 0.0, width, length],
        [mm(0.5 * width), mm(0.4 * params.front_depth), FRAC_PI_2],
    );
    let corners = [[0.0, 0.0], [width, 0.0], [width, length], [0.0, length]];
    for i in 0..4 {
        world.walls.push(Wall {
            a: corners[i],
            b: corners[(i + 1) % 4],
            height: mm(2.5_f32.max(params.sign_height + params.sign_size[1] + 0.2)),
        });
    }

    // Shelves S0 … S{n}: S0 and S{n} against the side walls, the others between aisles.
    // Aisle a's corridor is [left_x(a), left_x(a) + aisle_width].
    let n = params.aisles;
    let aisle_left =
        |a: usize| params.wall_shelf_depth + a as f32 * (params.aisle_width + params.shelf_depth);
    let shelf_y = 0.5 * (y0 + y1);
    for k in 0..=n {
        let (x_min, depth) = if k == 0 {
            (0.0, params.wall_shelf_depth)
        } else if k == n {
            (width - params.wall_shelf_depth, params.wall_shelf_depth)
        } else {
            (aisle_left(k) - params.shelf_depth, params.shelf_depth)
        };
        world.shelves.push(Shelf {
            id: Some(format!("S{k}")),
            center: [mm(x_min + 0.5 * depth), mm(shelf_y)],
            size: [mm(params.shelf_length), mm(depth)],
            yaw: FRAC_PI_2,
            height: mm(params.shelf_height),
        });
    }

    // Categories per aisle.
    let lists: Vec<Vec<&'static Category>> = if params.fixed_categories.is_empty() {
        let mut all: Vec<&'static Category> = CATEGORIES.iter().collect();
        shuffle(&mut rng, &mut all);
        all.chunks(params.categories_per_sign)
            .take(n)
            .map(<[&Category]>::to_vec)
            .collect()
    } else {
        params
            .fixed_categories
            .iter()
            .map(|list| list.iter().filter_map(|name| category(name)).collect())
            .collect()
    };

    // Signs over the middle of each aisle, facing the front, the same on both sides.
    for (a, cats) in lists.iter().enumerate() {
        let names: Vec<String> = cats.iter().map(|c| c.name.to_owned()).collect();
        world.signs.push(Sign {
            position: [mm(aisle_left(a) + 0.5 * params.aisle_width), mm(shelf_y)],
            height: mm(params.sign_height),
            facing: -FRAC_PI_2,
            size: [mm(params.sign_size[0]), mm(params.sign_size[1])],
            letter_height: mm(params.sign_letter_height),
            front: names.clone(),
            back: names,
        });
    }

    // Tags: category j of an aisle on side j % 2, in slot j / 2 along the shelf.
    let mut tag_id = 1_u32;
    for (a, cats) in lists.iter().enumerate() {
        let faces = aisle_faces(a);
        let slots = cats.len().div_ceil(2).max(1);
        let slot_len = params.shelf_length / slots as f32;
        for (j, c) in cats.iter().enumerate() {
            let (shelf_k, face) = faces[j % 2];
            let slot = j / 2;
            let slot_start = -0.5 * params.shelf_length + slot as f32 * slot_len;
            let count = params.products_per_category.min(c.products.len());
            let mut products: Vec<&str> = c.products.to_vec();
            shuffle(&mut rng, &mut products);
            for (p, product) in products.iter().take(count).enumerate() {
                let cell = slot_len / count as f32;
                let jitter = uniform(&mut rng, -0.25, 0.25) * cell;
                let offset = slot_start + (p as f32 + 0.5) * cell + jitter;
                world.tags.push(ProductTag {
                    id: tag_id,
                    product: (*product).to_owned(),
                    shelf: format!("S{shelf_k}"),
                    face,
                    offset: mm(offset),
                    height: mm(uniform(&mut rng, 0.3, 1.6).min(params.shelf_height - 0.05)),
                });
                tag_id = tag_id.saturating_add(1);
            }
        }
    }

    // Clutter: 70 % packaging text on aisle faces, 30 % posters on the front wall, side
    // walls of the front area and the shelves' end caps.
    for _ in 0..params.clutter {
        let strings = 1 + rng.below_u64(3) as usize;
        if rng.uniform() < 0.7 {
            let a = rng.below_u64(n as u64) as usize;
            let (shelf_k, face) = aisle_faces(a)[rng.below_u64(2) as usize];
            let Some(shelf) = world.shelves.get(shelf_k) else {
                continue;
            };
            let half = 0.5 * params.shelf_length - 0.1;
            let (p, facing) = shelf.face_point(face, uniform(&mut rng, -half, half));
            let (s, c) = facing.sin_cos();
            let text: Vec<String> = (0..strings)
                .filter_map(|_| pick(&mut rng, CLUTTER).map(|s| (*s).to_owned()))
                .collect();
            world.posters.push(Poster {
                position: [mm(p[0] + 0.01 * c), mm(p[1] + 0.01 * s)],
                height: mm(uniform(&mut rng, 0.2, params.shelf_height - 0.1)),
                facing,
                letter_height: mm(uniform(&mut rng, 0.015, 0.05)),
                text,
            });
        } else {
            let text: Vec<String> = (0..strings)
                .filter_map(|_| pick(&mut rng, WALL_POSTERS).map(|s| (*s).to_owned()))
                .collect();
            let (position, facing, height) = match rng.below_u64(3) {
                // The front wall, facing into the store.
                0 => (
                    [uniform(&mut rng, 0.3, width - 0.3), 0.02],
                    FRAC_PI_2,
                    uniform(&mut rng, 1.2, 2.0),
                ),
                // A side wall of the front area.
                1 => {
                    let left = rng.uniform() < 0.5;
                    let y = uniform(&mut rng, 0.3, (y0 - 0.3).max(0.31));
                    if left {
                        ([0.02, y], 0.0, uniform(&mut rng, 1.2, 2.0))
                    } else {
                        ([width - 0.02, y], PI, uniform(&mut rng, 1.2, 2.0))
                    }
                }
                // An end cap, facing the front area.
                _ => {
                    let k = rng.below_u64(n as u64 + 1) as usize;
                    let Some(shelf) = world.shelves.get(k) else {
                        continue;
                    };
                    let half = 0.5 * shelf.size[1] - 0.05;
                    let (p, facing) =
                        shelf.face_point(ShelfFace::Left, uniform(&mut rng, -half, half));
                    (
                        [p[0], p[1] - 0.01],
                        facing,
                        uniform(&mut rng, 0.4, params.shelf_height - 0.1),
                    )
                }
            };
            world.posters.push(Poster {
                position: [mm(position[0]), mm(position[1])],
                height: mm(height),
                facing,
                letter_height: mm(uniform(&mut rng, 0.05, 0.12)),
                text,
            });
        }
    }

    // Shoppers: into an aisle, look, back out, along the front into another aisle, and back.
    let entrance_y = (y0 - 0.6).max(0.5 * y0);
    for _ in 0..params.shoppers {
        let a = rng.below_u64(n as u64) as usize;
        let b = rng.below_u64(n as u64) as usize;
        let centre = |k: usize| aisle_left(k) + 0.5 * params.aisle_width;
        let lane = 0.25 * (params.aisle_width - 1.0);
        let xa = mm(centre(a) + uniform(&mut rng, -lane, lane));
        let xb = mm(centre(b) + uniform(&mut rng, -lane, lane));
        let ya = mm(uniform(&mut rng, y0 + 0.5, y1 - 0.5));
        let yb = mm(uniform(&mut rng, y0 + 0.5, y1 - 0.5));
        let ey = mm(entrance_y);
        let mut points = vec![[xa, ya], [xa, ey]];
        if xb != xa {
            points.push([xb, ey]);
        }
        points.push([xb, yb]);
        points.push([xb, mm(ey + 0.05)]);
        if xb != xa {
            points.push([xa, mm(ey + 0.05)]);
        }
        let speed = mm(rng
            .normal(params.shopper_speed, 0.1 * params.shopper_speed)
            .clamp(
                0.5 * params.shopper_speed,
                (1.5 * params.shopper_speed).min(2.0),
            ));
        world.people.push(Person {
            motion: Motion::Waypoints {
                points,
                speed,
                dwell: mm(params.dwell * uniform(&mut rng, 0.5, 1.5)),
            },
            leg_radius: 0.06,
            leg_spacing: 0.25,
            height: mm(uniform(&mut rng, 1.5, 1.9)),
        });
    }

    debug_assert!(world.tags.iter().all(|t| t.product.len() <= TEXT_MAX_BYTES));
    world.validate(&format!("generated:{}:seed={seed}", params.name))?;
    Ok(world)
}

// ---------------------------------------------------------------------------------------

/// Most cells a [`FreeSpace`] holds (larger worlds get coarser cells).
pub const MAX_CELLS: usize = 16_000_000;

/// A rasterised occupancy of a world: a cell is blocked when its centre is within
/// `inflation` of a wall, a shelf or a pillar, or of `bounds`' edge. People are not
/// obstacles here.
#[derive(Clone, Debug)]
pub struct FreeSpace {
    origin: [f32; 2],
    cell: f32,
    nx: usize,
    ny: usize,
    blocked: Vec<bool>,
}

impl FreeSpace {
    /// Rasterises `world` with square cells of `cell` metres (must be > 0; a non-positive
    /// or non-finite value is replaced by 0.05).
    #[must_use]
    pub fn new(world: &World, cell: f32, inflation: f32) -> Self {
        Self::build(world, cell, inflation, true)
    }

    /// As [`FreeSpace::new`], but `bounds`' edge is not an obstacle: only walls, shelves and
    /// pillars close the world (to check that they do, with [`Reachable::touches_border`]).
    #[must_use]
    pub fn with_open_bounds(world: &World, cell: f32, inflation: f32) -> Self {
        Self::build(world, cell, inflation, false)
    }

    fn build(world: &World, cell: f32, inflation: f32, block_bounds: bool) -> Self {
        let cell = if cell.is_finite() && cell > 0.0 {
            cell
        } else {
            0.05
        };
        let inflation = if inflation.is_finite() {
            inflation.max(0.0)
        } else {
            0.0
        };
        let b = world.bounds;
        // At most `MAX_CELLS` cells: a huge world gets coarser cells rather than gigabytes.
        let area = ((b[2] - b[0]) * (b[3] - b[1])).abs();
        let cell = if area.is_finite() {
            cell.max((area / MAX_CELLS as f32).sqrt())
        } else {
            cell
        };
        let nx = (((b[2] - b[0]) / cell).ceil().max(1.0) as usize).min(8_000);
        let ny = (((b[3] - b[1]) / cell).ceil().max(1.0) as usize).min(8_000);
        let mut fs = FreeSpace {
            origin: [b[0], b[1]],
            cell,
            nx,
            ny,
            blocked: vec![false; nx * ny],
        };
        for j in 0..ny {
            for i in 0..nx {
                let p = fs.centre(i, j);
                let edge = (p[0] - b[0])
                    .min(b[2] - p[0])
                    .min(p[1] - b[1])
                    .min(b[3] - p[1]);
                if block_bounds && edge <= inflation {
                    fs.blocked[j * nx + i] = true;
                }
            }
        }
        for w in &world.walls {
            let lo = [w.a[0].min(w.b[0]), w.a[1].min(w.b[1])];
            let hi = [w.a[0].max(w.b[0]), w.a[1].max(w.b[1])];
            fs.stamp(lo, hi, inflation, |p| point_segment_distance(p, w.a, w.b));
        }
        for s in &world.shelves {
            let c = s.corners();
            let lo = c
                .iter()
                .fold([f32::INFINITY; 2], |m, p| [m[0].min(p[0]), m[1].min(p[1])]);
            let hi = c.iter().fold([f32::NEG_INFINITY; 2], |m, p| {
                [m[0].max(p[0]), m[1].max(p[1])]
            });
            fs.stamp(lo, hi, inflation, |p| s.distance_to(p));
        }
        for pl in &world.pillars {
            let lo = [pl.center[0] - pl.radius, pl.center[1] - pl.radius];
            let hi = [pl.center[0] + pl.radius, pl.center[1] + pl.radius];
            fs.stamp(lo, hi, inflation, |p| {
                ((p[0] - pl.center[0]).hypot(p[1] - pl.center[1]) - pl.radius).max(0.0)
            });
        }
        fs
    }

    fn stamp(&mut self, lo: [f32; 2], hi: [f32; 2], r: f32, dist: impl Fn([f32; 2]) -> f32) {
        let (i0, j0) = self.index_clamped([lo[0] - r - self.cell, lo[1] - r - self.cell]);
        let (i1, j1) = self.index_clamped([hi[0] + r + self.cell, hi[1] + r + self.cell]);
        for j in j0..=j1 {
            for i in i0..=i1 {
                if dist(self.centre(i, j)) <= r
                    && let Some(c) = self.blocked.get_mut(j * self.nx + i)
                {
                    *c = true;
                }
            }
        }
    }

    fn index_clamped(&self, p: [f32; 2]) -> (usize, usize) {
        let fx = ((p[0] - self.origin[0]) / self.cell).floor();
        let fy = ((p[1] - self.origin[1]) / self.cell).floor();
        let clamp = |f: f32, n: usize| {
            if f.is_nan() || f < 0.0 {
                0
            } else {
                (f as usize).min(n - 1)
            }
        };
        (clamp(fx, self.nx), clamp(fy, self.ny))
    }

    /// The cell holding `p`, if `p` is inside the grid.
    #[must_use]
    pub fn cell_of(&self, p: [f32; 2]) -> Option<(usize, usize)> {
        let fx = ((p[0] - self.origin[0]) / self.cell).floor();
        let fy = ((p[1] - self.origin[1]) / self.cell).floor();
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (i, j) = (fx as usize, fy as usize);
        (i < self.nx && j < self.ny).then_some((i, j))
    }

    /// The centre of cell `(i, j)`.
    #[must_use]
    pub fn centre(&self, i: usize, j: usize) -> [f32; 2] {
        [
            self.origin[0] + (i as f32 + 0.5) * self.cell,
            self.origin[1] + (j as f32 + 0.5) * self.cell,
        ]
    }

    /// Grid size in cells `(nx, ny)`.
    #[must_use]
    pub fn dims(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    /// Whether the cell holding `p` is free (false outside the grid).
    #[must_use]
    pub fn is_free(&self, p: [f32; 2]) -> bool {
        self.cell_of(p)
            .and_then(|(i, j)| self.blocked.get(j * self.nx + i))
            .is_some_and(|b| !b)
    }

    /// The free cells 4-connected to the cell of `start` (none if that cell is blocked).
    #[must_use]
    pub fn reachable_from(&self, start: [f32; 2]) -> Reachable {
        let mut seen = vec![false; self.nx * self.ny];
        let mut queue = VecDeque::new();
        if let Some((i, j)) = self.cell_of(start)
            && self.blocked.get(j * self.nx + i) == Some(&false)
        {
            seen[j * self.nx + i] = true;
            queue.push_back((i, j));
        }
        let mut count = 0_usize;
        while let Some((i, j)) = queue.pop_front() {
            count += 1;
            let mut visit = |ni: usize, nj: usize| {
                let k = nj * self.nx + ni;
                if self.blocked.get(k) == Some(&false) && seen.get(k) == Some(&false) {
                    seen[k] = true;
                    queue.push_back((ni, nj));
                }
            };
            if i > 0 {
                visit(i - 1, j);
            }
            if i + 1 < self.nx {
                visit(i + 1, j);
            }
            if j > 0 {
                visit(i, j - 1);
            }
            if j + 1 < self.ny {
                visit(i, j + 1);
            }
        }
        Reachable {
            grid: self.clone(),
            seen,
            count,
        }
    }
}

/// The result of [`FreeSpace::reachable_from`].
#[derive(Clone, Debug)]
pub struct Reachable {
    grid: FreeSpace,
    seen: Vec<bool>,
    count: usize,
}

impl Reachable {
    /// Whether the cell of `p` was reached.
    #[must_use]
    pub fn contains(&self, p: [f32; 2]) -> bool {
        self.grid
            .cell_of(p)
            .and_then(|(i, j)| self.seen.get(j * self.grid.nx + i))
            .copied()
            .unwrap_or(false)
    }

    /// Number of reached cells.
    #[must_use]
    pub fn count(&self) -> usize {
        self.count
    }

    /// Whether some reached cell lies within `radius` of `p` on the side its direction
    /// `facing` points to (`dot(cell − p, facing) > 0`).
    #[must_use]
    pub fn reaches_front_of(&self, p: [f32; 2], facing: f32, radius: f32) -> bool {
        let (s, c) = facing.sin_cos();
        let g = &self.grid;
        let (i0, j0) = g.index_clamped([p[0] - radius, p[1] - radius]);
        let (i1, j1) = g.index_clamped([p[0] + radius, p[1] + radius]);
        for j in j0..=j1 {
            for i in i0..=i1 {
                if self.seen.get(j * g.nx + i) != Some(&true) {
                    continue;
                }
                let q = g.centre(i, j);
                let d = [q[0] - p[0], q[1] - p[1]];
                if d[0] * c + d[1] * s > 0.0 && d[0].hypot(d[1]) <= radius {
                    return true;
                }
            }
        }
        false
    }

    /// Whether any reached cell touches the grid's border (the world is not closed).
    #[must_use]
    pub fn touches_border(&self) -> bool {
        let g = &self.grid;
        (0..g.nx).any(|i| self.seen[i] || self.seen[(g.ny - 1) * g.nx + i])
            || (0..g.ny).any(|j| self.seen[j * g.nx] || self.seen[j * g.nx + g.nx - 1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_stores_are_valid() {
        for seed in 0..40 {
            let params = StoreParams::random(seed, 2);
            let world = generate_store(&params, seed).unwrap();
            assert_eq!(world.people.len(), 2, "seed {seed}");
            assert!(world.tags.len() >= params.aisles, "seed {seed}");
        }
    }
}
