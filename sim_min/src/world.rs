//! The world file: what a simulated store or test world holds.
//!
//! Format version [`FORMAT_VERSION`]; the full description, with an example a user can copy,
//! is `sim_min/WORLD_FORMAT.md`. Units are SI (m, rad); the world frame is x right, y up,
//! angles counter-clockwise from +x. Heights are above the floor.

use serde::{Deserialize, Serialize};

/// The version this code reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// A whole world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    /// Must equal [`FORMAT_VERSION`].
    pub format_version: u32,
    /// A short name (`mixed`, `store-like`, …).
    pub name: String,
    /// Axis-aligned bounds of everything in the world: `[x_min, y_min, x_max, y_max]` (m).
    #[serde(deserialize_with = "exact::array")]
    pub bounds: [f32; 4],
    /// The robot's home pose `[x, y, θ]`.
    #[serde(deserialize_with = "exact::array")]
    pub home: [f32; 3],
    /// Thin walls, floor to `height`.
    #[serde(default)]
    pub walls: Vec<Wall>,
    /// Shelves: solid boxes on the floor.
    #[serde(default)]
    pub shelves: Vec<Shelf>,
    /// Round pillars.
    #[serde(default)]
    pub pillars: Vec<Pillar>,
    /// Signs: boards with strings on one or both sides.
    #[serde(default)]
    pub signs: Vec<Sign>,
    /// Product tags on shelf faces.
    #[serde(default)]
    pub tags: Vec<ProductTag>,
    /// Posters and packaging text: strings on a surface, readable from its front.
    #[serde(default)]
    pub posters: Vec<Poster>,
    /// People.
    #[serde(default)]
    pub people: Vec<Person>,
    /// What changes before a second visit (`world_change`: `World::changed` applies them);
    /// optional, so files without it stay valid.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub changes: Vec<crate::world_change::WorldChange>,
}

/// A wall segment from `a` to `b`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// `[x, y]` (m).
    #[serde(deserialize_with = "exact::array")]
    pub a: [f32; 2],
    /// `[x, y]` (m).
    #[serde(deserialize_with = "exact::array")]
    pub b: [f32; 2],
    /// Height (m).
    #[serde(default = "default_wall_height")]
    pub height: f32,
}

/// A shelf: a rectangle of `size` (length along its local x, depth along local y) centred at
/// `center`, rotated by `yaw`, `height` tall.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shelf {
    /// Optional name, for tags to refer to (`shelf = "A1"`).
    #[serde(default)]
    pub id: Option<String>,
    /// `[x, y]` (m).
    #[serde(deserialize_with = "exact::array")]
    pub center: [f32; 2],
    /// `[length, depth]` (m).
    #[serde(deserialize_with = "exact::array")]
    pub size: [f32; 2],
    /// Rotation (rad).
    #[serde(default)]
    pub yaw: f32,
    /// Height (m).
    pub height: f32,
}

/// A round pillar.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pillar {
    /// `[x, y]` (m).
    #[serde(deserialize_with = "exact::array")]
    pub center: [f32; 2],
    /// Radius (m).
    pub radius: f32,
    /// Height (m).
    #[serde(default = "default_wall_height")]
    pub height: f32,
}

/// A sign board: centred at `position`, its bottom edge `height` above the floor, its front
/// facing the direction `facing` (rad). `front` is readable from the front half-plane,
/// `back` (if any) from behind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sign {
    /// `[x, y]` (m).
    #[serde(deserialize_with = "exact::array")]
    pub position: [f32; 2],
    /// Height of the board's bottom edge above the floor (m).
    pub height: f32,
    /// Direction the front faces (rad).
    pub facing: f32,
    /// Board `[width, height]` (m).
    #[serde(default = "default_sign_size", deserialize_with = "exact::array")]
    pub size: [f32; 2],
    /// Letter height (m): with the camera's resolution, decides how far the text is legible.
    pub letter_height: f32,
    /// Strings on the front.
    pub front: Vec<String>,
    /// Strings on the back (empty: one-sided).
    #[serde(default)]
    pub back: Vec<String>,
}

impl Sign {
    /// The centre of the board `[x, y, z]` (m).
    #[must_use]
    pub fn board_centre(&self) -> [f32; 3] {
        [
            self.position[0],
            self.position[1],
            self.height + 0.5 * self.size[1],
        ]
    }
}

/// Which side of a shelf a tag is on, in the shelf's local frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShelfFace {
    /// The face at local +y.
    Front,
    /// The face at local −y.
    Back,
    /// The face at local −x.
    Left,
    /// The face at local +x.
    Right,
}

/// The edge of every product tag's black square (m), the size AprilTag's pose estimate uses: a
/// tag36h11 print of 10 × 10 cells whose black square is 8 cells, so the print with its white
/// quiet zone is 0.125 m, a shelf-edge label. Not a world-file field: a store prints its tags
/// at one size, and the detector is configured with it.
pub const PRODUCT_TAG_SIZE_M: f32 = 0.1;

/// A product tag (the paper's AprilTag) on a shelf face.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProductTag {
    /// Tag id.
    pub id: u32,
    /// The product it labels.
    pub product: String,
    /// The shelf's `id`.
    pub shelf: String,
    /// The face.
    pub face: ShelfFace,
    /// Position along the face from its centre, in the face's direction of increasing local
    /// coordinate (m).
    #[serde(default)]
    pub offset: f32,
    /// Height above the floor (m).
    pub height: f32,
}

/// Text on a surface (a poster, packaging): readable from the half-plane it faces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Poster {
    /// `[x, y]` (m).
    #[serde(deserialize_with = "exact::array")]
    pub position: [f32; 2],
    /// Height of its centre above the floor (m).
    pub height: f32,
    /// Direction it faces (rad).
    pub facing: f32,
    /// Letter height (m).
    pub letter_height: f32,
    /// Its strings.
    pub text: Vec<String>,
}

/// How a person moves. In TOML a table with a `kind` key (`still`, `circle`, `waypoints`)
/// and that kind's keys only; read through a flat table so errors keep their line and key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MotionRepr", into = "MotionRepr")]
pub enum Motion {
    /// Standing at `at`.
    Still {
        /// `[x, y]` (m).
        at: [f32; 2],
    },
    /// On a circle (§5.1's obstacles): centre, radius, speed (m/s, signed: negative is
    /// clockwise), starting phase (rad).
    Circle {
        /// `[x, y]` (m).
        center: [f32; 2],
        /// Radius (m).
        radius: f32,
        /// Speed along the circle (m/s).
        speed: f32,
        /// Starting angle on the circle (rad).
        #[serde(default)]
        phase: f32,
    },
    /// A shopper: walks between the waypoints in order (looping), at `speed`, stopping `dwell`
    /// seconds at each.
    Waypoints {
        /// `[[x, y], …]` (m).
        points: Vec<[f32; 2]>,
        /// Walking speed (m/s).
        speed: f32,
        /// Stop at each waypoint (s).
        #[serde(default)]
        dwell: f32,
    },
}

/// A person: two legs to the lidar.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Person {
    /// How they move.
    pub motion: Motion,
    /// Leg radius (m).
    #[serde(default = "default_leg_radius")]
    pub leg_radius: f32,
    /// Distance between the leg centres (m).
    #[serde(default = "default_leg_spacing")]
    pub leg_spacing: f32,
    /// Height (m): occludes text below it.
    #[serde(default = "default_person_height")]
    pub height: f32,
}

fn default_wall_height() -> f32 {
    2.5
}
fn default_sign_size() -> [f32; 2] {
    [0.9, 0.6]
}
fn default_leg_radius() -> f32 {
    0.06
}
fn default_leg_spacing() -> f32 {
    0.25
}
fn default_person_height() -> f32 {
    1.7
}

/// The limit on one string of a sign, poster or tag: what the core's context map can hold.
pub const TEXT_MAX_BYTES: usize = contextslam_core::context_map::TEXT_MAX_BYTES;

/// Fastest a person may walk (m/s).
pub const PERSON_MAX_SPEED: f32 = 2.0;

/// Largest radius of a circular path (m).
pub const CIRCLE_MAX_RADIUS: f32 = 5.0;

/// Closest the home pose may be to a wall (m).
pub const HOME_WALL_CLEARANCE: f32 = 0.3;

/// How far (m) a point may lie outside `bounds` and still count as inside (rounding of
/// written coordinates, rotated shelf corners).
pub const BOUNDS_TOLERANCE: f32 = 1e-3;

/// Fixed-length arrays that refuse a TOML array of another length (serde's array impl
/// alone accepts and drops extra elements).
mod exact {
    use serde::de::{Deserialize, Deserializer, Error};

    struct Len(usize);

    impl serde::de::Expected for Len {
        fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
            write!(f, "an array of {} numbers", self.0)
        }
    }

    pub(super) fn array<'de, D, const N: usize>(d: D) -> Result<[f32; N], D::Error>
    where
        D: Deserializer<'de>,
    {
        let v = Vec::<f32>::deserialize(d)?;
        <[f32; N]>::try_from(v.as_slice()).map_err(|_| D::Error::invalid_length(v.len(), &Len(N)))
    }

    pub(super) fn points<'de, D>(d: D) -> Result<Option<Vec<[f32; 2]>>, D::Error>
    where
        D: Deserializer<'de>,
    {
        let v = Vec::<Vec<f32>>::deserialize(d)?;
        let mut out = Vec::with_capacity(v.len());
        for p in &v {
            let xy = <[f32; 2]>::try_from(p.as_slice())
                .map_err(|_| D::Error::invalid_length(p.len(), &Len(2)))?;
            out.push(xy);
        }
        Ok(Some(out))
    }

    pub(super) fn opt_array<'de, D, const N: usize>(d: D) -> Result<Option<[f32; N]>, D::Error>
    where
        D: Deserializer<'de>,
    {
        array(d).map(Some)
    }
}

/// The kinds of [`Motion`], as written in the `kind` key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum MotionKind {
    Still,
    Circle,
    Waypoints,
}

/// The on-disk form of [`Motion`]: one flat table with a `kind` key. Reading it through a
/// flat struct (rather than serde's internally tagged enum) keeps the TOML spans, so an error
/// names the line and the key.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MotionRepr {
    kind: MotionKind,
    #[serde(
        default,
        deserialize_with = "exact::opt_array",
        skip_serializing_if = "Option::is_none"
    )]
    at: Option<[f32; 2]>,
    #[serde(
        default,
        deserialize_with = "exact::opt_array",
        skip_serializing_if = "Option::is_none"
    )]
    center: Option<[f32; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    radius: Option<f32>,
    #[serde(
        default,
        deserialize_with = "exact::points",
        skip_serializing_if = "Option::is_none"
    )]
    points: Option<Vec<[f32; 2]>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    speed: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    phase: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    dwell: Option<f32>,
}

impl TryFrom<MotionRepr> for Motion {
    type Error = String;

    fn try_from(r: MotionRepr) -> Result<Self, String> {
        let kind = r.kind;
        let name = match kind {
            MotionKind::Still => "still",
            MotionKind::Circle => "circle",
            MotionKind::Waypoints => "waypoints",
        };
        let allowed: &[&str] = match kind {
            MotionKind::Still => &["at"],
            MotionKind::Circle => &["center", "radius", "speed", "phase"],
            MotionKind::Waypoints => &["points", "speed", "dwell"],
        };
        let present = [
            ("at", r.at.is_some()),
            ("center", r.center.is_some()),
            ("radius", r.radius.is_some()),
            ("points", r.points.is_some()),
            ("speed", r.speed.is_some()),
            ("phase", r.phase.is_some()),
            ("dwell", r.dwell.is_some()),
        ];
        for (key, is_there) in present {
            if is_there && !allowed.contains(&key) {
                return Err(format!(
                    "key `{key}` does not belong to motion kind `{name}` (allowed: {})",
                    allowed.join(", ")
                ));
            }
        }
        let need = |key: &str| format!("motion kind `{name}` needs key `{key}`");
        Ok(match kind {
            MotionKind::Still => Motion::Still {
                at: r.at.ok_or_else(|| need("at"))?,
            },
            MotionKind::Circle => Motion::Circle {
                center: r.center.ok_or_else(|| need("center"))?,
                radius: r.radius.ok_or_else(|| need("radius"))?,
                speed: r.speed.ok_or_else(|| need("speed"))?,
                phase: r.phase.unwrap_or(0.0),
            },
            MotionKind::Waypoints => Motion::Waypoints {
                points: r.points.ok_or_else(|| need("points"))?,
                speed: r.speed.ok_or_else(|| need("speed"))?,
                dwell: r.dwell.unwrap_or(0.0),
            },
        })
    }
}

impl From<Motion> for MotionRepr {
    fn from(m: Motion) -> Self {
        let mut r = MotionRepr {
            kind: MotionKind::Still,
            at: None,
            center: None,
            radius: None,
            points: None,
            speed: None,
            phase: None,
            dwell: None,
        };
        match m {
            Motion::Still { at } => r.at = Some(at),
            Motion::Circle {
                center,
                radius,
                speed,
                phase,
            } => {
                r.kind = MotionKind::Circle;
                r.center = Some(center);
                r.radius = Some(radius);
                r.speed = Some(speed);
                r.phase = Some(phase);
            }
            Motion::Waypoints {
                points,
                speed,
                dwell,
            } => {
                r.kind = MotionKind::Waypoints;
                r.points = Some(points);
                r.speed = Some(speed);
                r.dwell = Some(dwell);
            }
        }
        r
    }
}

// ---------------------------------------------------------------------------------------
// Geometry helpers (plain f32; the simulator's physics lives elsewhere).

/// Where a tag is and which way it faces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagPose {
    /// `[x, y]` on the shelf face (m).
    pub position: [f32; 2],
    /// Height above the floor (m).
    pub height: f32,
    /// Direction the tag faces, the face's outward normal (rad).
    pub facing: f32,
}

fn rotate(v: [f32; 2], yaw: f32) -> [f32; 2] {
    let (s, c) = yaw.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

/// Distance from `p` to the segment `a`–`b` (m).
#[must_use]
pub fn point_segment_distance(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a[0] + t * d[0], a[1] + t * d[1]];
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
}

impl Shelf {
    /// The footprint's corners, counter-clockwise, in world coordinates.
    #[must_use]
    pub fn corners(&self) -> [[f32; 2]; 4] {
        let hx = 0.5 * self.size[0];
        let hy = 0.5 * self.size[1];
        [[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]].map(|v| {
            let r = rotate(v, self.yaw);
            [self.center[0] + r[0], self.center[1] + r[1]]
        })
    }

    /// `p` in the shelf's local frame.
    #[must_use]
    pub fn to_local(&self, p: [f32; 2]) -> [f32; 2] {
        rotate([p[0] - self.center[0], p[1] - self.center[1]], -self.yaw)
    }

    /// Distance from `p` to the footprint (0 inside).
    #[must_use]
    pub fn distance_to(&self, p: [f32; 2]) -> f32 {
        let l = self.to_local(p);
        let dx = (l[0].abs() - 0.5 * self.size[0]).max(0.0);
        let dy = (l[1].abs() - 0.5 * self.size[1]).max(0.0);
        (dx * dx + dy * dy).sqrt()
    }

    /// Whether `p` lies inside the footprint (or on its edge).
    #[must_use]
    pub fn contains(&self, p: [f32; 2]) -> bool {
        let l = self.to_local(p);
        l[0].abs() <= 0.5 * self.size[0] && l[1].abs() <= 0.5 * self.size[1]
    }

    /// Half the length of `face` (m): how far a tag's `offset` may go either way.
    #[must_use]
    pub fn face_half_length(&self, face: ShelfFace) -> f32 {
        match face {
            ShelfFace::Front | ShelfFace::Back => 0.5 * self.size[0],
            ShelfFace::Left | ShelfFace::Right => 0.5 * self.size[1],
        }
    }

    /// The point of `face` at `offset` from its centre, and the face's outward normal
    /// direction (rad).
    #[must_use]
    pub fn face_point(&self, face: ShelfFace, offset: f32) -> ([f32; 2], f32) {
        let hx = 0.5 * self.size[0];
        let hy = 0.5 * self.size[1];
        let (local, normal) = match face {
            ShelfFace::Front => ([offset, hy], core::f32::consts::FRAC_PI_2),
            ShelfFace::Back => ([offset, -hy], -core::f32::consts::FRAC_PI_2),
            ShelfFace::Left => ([-hx, offset], core::f32::consts::PI),
            ShelfFace::Right => ([hx, offset], 0.0),
        };
        let r = rotate(local, self.yaw);
        (
            [self.center[0] + r[0], self.center[1] + r[1]],
            wrap_angle(normal + self.yaw),
        )
    }
}

/// `a` wrapped to (−π, π].
#[must_use]
pub fn wrap_angle(a: f32) -> f32 {
    use core::f32::consts::PI;
    let mut w = a % (2.0 * PI);
    if w > PI {
        w -= 2.0 * PI;
    } else if w <= -PI {
        w += 2.0 * PI;
    }
    w
}

impl Motion {
    /// The axis-aligned box `[x_min, y_min, x_max, y_max]` the person's path stays in.
    #[must_use]
    pub fn extent(&self) -> [f32; 4] {
        match self {
            Motion::Still { at } => [at[0], at[1], at[0], at[1]],
            Motion::Circle { center, radius, .. } => [
                center[0] - radius,
                center[1] - radius,
                center[0] + radius,
                center[1] + radius,
            ],
            Motion::Waypoints { points, .. } => {
                let mut e = [
                    f32::INFINITY,
                    f32::INFINITY,
                    f32::NEG_INFINITY,
                    f32::NEG_INFINITY,
                ];
                for p in points {
                    e = [
                        e[0].min(p[0]),
                        e[1].min(p[1]),
                        e[2].max(p[0]),
                        e[3].max(p[1]),
                    ];
                }
                e
            }
        }
    }
}

impl World {
    /// A world of the current format with nothing in it: `name`, `bounds`, `home`.
    #[must_use]
    pub fn empty(name: &str, bounds: [f32; 4], home: [f32; 3]) -> World {
        World {
            format_version: FORMAT_VERSION,
            name: name.to_owned(),
            bounds,
            home,
            walls: Vec::new(),
            shelves: Vec::new(),
            pillars: Vec::new(),
            signs: Vec::new(),
            tags: Vec::new(),
            posters: Vec::new(),
            people: Vec::new(),
            changes: Vec::new(),
        }
    }

    /// The shelf a tag names, if exactly one shelf has that id.
    #[must_use]
    pub fn shelf_by_id(&self, id: &str) -> Option<&Shelf> {
        let mut found = self.shelves.iter().filter(|s| s.id.as_deref() == Some(id));
        let first = found.next()?;
        if found.next().is_some() {
            None
        } else {
            Some(first)
        }
    }

    /// Where `tag` is: on its shelf's face, facing out. `None` if its shelf does not exist
    /// (a validated world always has it).
    #[must_use]
    pub fn tag_pose(&self, tag: &ProductTag) -> Option<TagPose> {
        let shelf = self.shelf_by_id(&tag.shelf)?;
        let (position, facing) = shelf.face_point(tag.face, tag.offset);
        Some(TagPose {
            position,
            height: tag.height,
            facing,
        })
    }

    /// Whether `p` is inside `bounds` (with [`BOUNDS_TOLERANCE`]).
    #[must_use]
    pub fn in_bounds(&self, p: [f32; 2]) -> bool {
        let b = self.bounds;
        p[0] >= b[0] - BOUNDS_TOLERANCE
            && p[0] <= b[2] + BOUNDS_TOLERANCE
            && p[1] >= b[1] - BOUNDS_TOLERANCE
            && p[1] <= b[3] + BOUNDS_TOLERANCE
    }

    /// Distance from `p` to the nearest wall, shelf or pillar surface (0 inside a shelf or
    /// pillar; infinite in an empty world).
    #[must_use]
    pub fn obstacle_distance(&self, p: [f32; 2]) -> f32 {
        let walls = self
            .walls
            .iter()
            .map(|w| point_segment_distance(p, w.a, w.b));
        let shelves = self.shelves.iter().map(|s| s.distance_to(p));
        let pillars = self
            .pillars
            .iter()
            .map(|c| ((p[0] - c.center[0]).hypot(p[1] - c.center[1]) - c.radius).max(0.0));
        walls
            .chain(shelves)
            .chain(pillars)
            .fold(f32::INFINITY, f32::min)
    }
}

// ---------------------------------------------------------------------------------------
// Validation.

pub use crate::world_file::WorldError;

/// Collects the context of one check so each rule is one line.
struct Checker<'a> {
    origin: &'a str,
}

impl Checker<'_> {
    fn fail(&self, item: &str, field: &str, message: impl Into<String>) -> WorldError {
        WorldError::Invalid {
            origin: self.origin.to_owned(),
            item: item.to_owned(),
            field: field.to_owned(),
            line: None,
            message: message.into(),
        }
    }

    fn finite(&self, item: &str, field: &str, values: &[f32]) -> Result<(), WorldError> {
        match values.iter().find(|v| !v.is_finite()) {
            Some(v) => Err(self.fail(item, field, format!("must be a finite number, not {v}"))),
            None => Ok(()),
        }
    }

    fn positive(&self, item: &str, field: &str, values: &[f32]) -> Result<(), WorldError> {
        self.finite(item, field, values)?;
        match values.iter().find(|v| **v <= 0.0) {
            Some(v) => Err(self.fail(item, field, format!("must be greater than 0, not {v}"))),
            None => Ok(()),
        }
    }

    fn inside(&self, w: &World, item: &str, field: &str, p: [f32; 2]) -> Result<(), WorldError> {
        self.finite(item, field, &p)?;
        if w.in_bounds(p) {
            Ok(())
        } else {
            let b = w.bounds;
            Err(self.fail(
                item,
                field,
                format!(
                    "point ({}, {}) is outside bounds [{}, {}, {}, {}]",
                    p[0], p[1], b[0], b[1], b[2], b[3]
                ),
            ))
        }
    }

    fn text(&self, item: &str, field: &str, strings: &[String]) -> Result<(), WorldError> {
        for (i, s) in strings.iter().enumerate() {
            if s.is_empty() {
                return Err(self.fail(item, &format!("{field}[{i}]"), "empty string"));
            }
            if s.len() > TEXT_MAX_BYTES {
                return Err(self.fail(
                    item,
                    &format!("{field}[{i}]"),
                    format!(
                        "string is {} bytes long; at most {TEXT_MAX_BYTES} bytes fit the context map",
                        s.len()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// One string (not a list): the field is named without an index.
    fn one_text(&self, item: &str, field: &str, s: &str) -> Result<(), WorldError> {
        self.text(item, field, &[s.to_owned()])
            .map_err(|e| match e {
                WorldError::Invalid {
                    origin,
                    item,
                    line,
                    message,
                    ..
                } => WorldError::Invalid {
                    origin,
                    item,
                    field: field.to_owned(),
                    line,
                    message,
                },
                other => other,
            })
    }

    /// A speed in (0, max]; `signed`: its absolute value (a circle's direction).
    fn speed(&self, item: &str, speed: f32, signed: bool) -> Result<(), WorldError> {
        self.finite(item, "speed", &[speed])?;
        let s = if signed { speed.abs() } else { speed };
        if s <= 0.0 || s > PERSON_MAX_SPEED {
            return Err(self.fail(
                item,
                "speed",
                format!("speed {speed} m/s is not in (0, {PERSON_MAX_SPEED}] m/s"),
            ));
        }
        Ok(())
    }
}

impl World {
    /// Checks every rule of `WORLD_FORMAT.md` ("Validation"), and last that the world's
    /// `changes` apply to it (`world_change`); the first broken rule is reported with `origin`
    /// (the file), the item (`shelves[3]`, `changes[1]`) and the field.
    ///
    /// # Errors
    /// [`WorldError::Invalid`] naming the rule that is broken.
    pub fn validate(&self, origin: &str) -> Result<(), WorldError> {
        let c = Checker { origin };
        if self.format_version != FORMAT_VERSION {
            return Err(c.fail(
                "world",
                "format_version",
                format!(
                    "format version {} is not supported; this build reads version {FORMAT_VERSION}",
                    self.format_version
                ),
            ));
        }
        if self.name.trim().is_empty() {
            return Err(c.fail("world", "name", "empty name"));
        }
        c.finite("world", "bounds", &self.bounds)?;
        let b = self.bounds;
        if b[2] <= b[0] || b[3] <= b[1] {
            return Err(c.fail(
                "world",
                "bounds",
                "must be [x_min, y_min, x_max, y_max] with x_min < x_max and y_min < y_max",
            ));
        }
        for (i, w) in self.walls.iter().enumerate() {
            let item = format!("walls[{i}]");
            c.inside(self, &item, "a", w.a)?;
            c.inside(self, &item, "b", w.b)?;
            if w.a == w.b {
                return Err(c.fail(&item, "b", "wall has zero length (a == b)"));
            }
            c.positive(&item, "height", &[w.height])?;
        }
        for (i, s) in self.shelves.iter().enumerate() {
            let item = format!("shelves[{i}]");
            if let Some(id) = &s.id {
                c.one_text(&item, "id", id)?;
            }
            c.finite(&item, "center", &s.center)?;
            c.positive(&item, "size", &s.size)?;
            c.finite(&item, "yaw", &[s.yaw])?;
            c.positive(&item, "height", &[s.height])?;
            for corner in s.corners() {
                if !self.in_bounds(corner) {
                    return Err(c.fail(
                        &item,
                        "center",
                        format!(
                            "corner ({}, {}) of the shelf is outside bounds",
                            corner[0], corner[1]
                        ),
                    ));
                }
            }
        }
        for (i, p) in self.pillars.iter().enumerate() {
            let item = format!("pillars[{i}]");
            c.inside(self, &item, "center", p.center)?;
            c.positive(&item, "radius", &[p.radius])?;
            c.positive(&item, "height", &[p.height])?;
            let e = [
                [p.center[0] - p.radius, p.center[1] - p.radius],
                [p.center[0] + p.radius, p.center[1] + p.radius],
            ];
            if !self.in_bounds(e[0]) || !self.in_bounds(e[1]) {
                return Err(c.fail(&item, "radius", "the pillar reaches outside bounds"));
            }
        }
        for (i, s) in self.signs.iter().enumerate() {
            let item = format!("signs[{i}]");
            c.inside(self, &item, "position", s.position)?;
            c.positive(&item, "height", &[s.height])?;
            c.finite(&item, "facing", &[s.facing])?;
            c.positive(&item, "size", &s.size)?;
            c.positive(&item, "letter_height", &[s.letter_height])?;
            if s.letter_height > s.size[1] {
                return Err(c.fail(
                    &item,
                    "letter_height",
                    format!(
                        "letters {} m tall do not fit a board {} m tall",
                        s.letter_height, s.size[1]
                    ),
                ));
            }
            if s.front.is_empty() {
                return Err(c.fail(&item, "front", "a sign needs at least one string"));
            }
            c.text(&item, "front", &s.front)?;
            c.text(&item, "back", &s.back)?;
        }
        let mut ids: Vec<(u32, usize)> = Vec::with_capacity(self.tags.len());
        for (i, t) in self.tags.iter().enumerate() {
            let item = format!("tags[{i}]");
            if let Some((_, first)) = ids.iter().find(|(id, _)| *id == t.id) {
                return Err(c.fail(
                    &item,
                    "id",
                    format!("tag id {} is already used by tags[{first}]", t.id),
                ));
            }
            ids.push((t.id, i));
            c.one_text(&item, "product", &t.product)?;
            let n = self
                .shelves
                .iter()
                .filter(|s| s.id.as_deref() == Some(t.shelf.as_str()))
                .count();
            let shelf = match (n, self.shelf_by_id(&t.shelf)) {
                (1, Some(shelf)) => shelf,
                (0, _) => {
                    return Err(c.fail(&item, "shelf", format!("no shelf has id `{}`", t.shelf)));
                }
                _ => {
                    return Err(c.fail(
                        &item,
                        "shelf",
                        format!("ambiguous: {n} shelves have id `{}`", t.shelf),
                    ));
                }
            };
            c.finite(&item, "offset", &[t.offset])?;
            let half = shelf.face_half_length(t.face);
            if t.offset.abs() > half + BOUNDS_TOLERANCE {
                return Err(c.fail(
                    &item,
                    "offset",
                    format!(
                        "offset {} m is off the face (half its length is {half} m)",
                        t.offset
                    ),
                ));
            }
            c.positive(&item, "height", &[t.height])?;
            if t.height > shelf.height {
                return Err(c.fail(
                    &item,
                    "height",
                    format!(
                        "tag at {} m is above its shelf ({} m tall)",
                        t.height, shelf.height
                    ),
                ));
            }
        }
        for (i, p) in self.posters.iter().enumerate() {
            let item = format!("posters[{i}]");
            c.inside(self, &item, "position", p.position)?;
            c.positive(&item, "height", &[p.height])?;
            c.finite(&item, "facing", &[p.facing])?;
            c.positive(&item, "letter_height", &[p.letter_height])?;
            if p.text.is_empty() {
                return Err(c.fail(&item, "text", "a poster needs at least one string"));
            }
            c.text(&item, "text", &p.text)?;
        }
        for (i, p) in self.people.iter().enumerate() {
            let item = format!("people[{i}]");
            let mitem = format!("people[{i}].motion");
            match &p.motion {
                Motion::Still { at } => c.inside(self, &mitem, "at", *at)?,
                Motion::Circle {
                    center,
                    radius,
                    speed,
                    phase,
                } => {
                    c.inside(self, &mitem, "center", *center)?;
                    c.finite(&mitem, "radius", &[*radius])?;
                    if *radius <= 0.0 || *radius > CIRCLE_MAX_RADIUS {
                        return Err(c.fail(
                            &mitem,
                            "radius",
                            format!("radius {radius} m is not in (0, {CIRCLE_MAX_RADIUS}] m"),
                        ));
                    }
                    c.speed(&mitem, *speed, true)?;
                    c.finite(&mitem, "phase", &[*phase])?;
                    let e = p.motion.extent();
                    if !self.in_bounds([e[0], e[1]]) || !self.in_bounds([e[2], e[3]]) {
                        return Err(c.fail(&mitem, "radius", "the circle reaches outside bounds"));
                    }
                }
                Motion::Waypoints {
                    points,
                    speed,
                    dwell,
                } => {
                    if points.len() < 2 {
                        return Err(c.fail(
                            &mitem,
                            "points",
                            format!("{} waypoint(s); at least 2 are needed", points.len()),
                        ));
                    }
                    for (k, q) in points.iter().enumerate() {
                        c.inside(self, &mitem, &format!("points[{k}]"), *q)?;
                        let next = points.get(k + 1).or(points.first());
                        if next == Some(q) {
                            return Err(c.fail(
                                &mitem,
                                &format!("points[{k}]"),
                                "the same as the next waypoint (the path loops back to the first)",
                            ));
                        }
                    }
                    c.speed(&mitem, *speed, false)?;
                    c.finite(&mitem, "dwell", &[*dwell])?;
                    if *dwell < 0.0 {
                        return Err(c.fail(&mitem, "dwell", "dwell must not be negative"));
                    }
                }
            }
            c.positive(&item, "leg_radius", &[p.leg_radius])?;
            c.positive(&item, "leg_spacing", &[p.leg_spacing])?;
            c.positive(&item, "height", &[p.height])?;
        }
        // The home pose last: it needs valid obstacles.
        c.finite("world", "home", &self.home)?;
        let h = [self.home[0], self.home[1]];
        c.inside(self, "world", "home", h)?;
        if let Some(i) = self.shelves.iter().position(|s| s.contains(h)) {
            return Err(c.fail("world", "home", format!("home is inside shelves[{i}]")));
        }
        if let Some(i) = self
            .pillars
            .iter()
            .position(|p| (h[0] - p.center[0]).hypot(h[1] - p.center[1]) <= p.radius)
        {
            return Err(c.fail("world", "home", format!("home is inside pillars[{i}]")));
        }
        if let Some((i, d)) = self
            .walls
            .iter()
            .map(|w| point_segment_distance(h, w.a, w.b))
            .enumerate()
            .find(|(_, d)| *d < HOME_WALL_CLEARANCE)
        {
            return Err(c.fail(
                "world",
                "home",
                format!(
                    "home is {d:.3} m from walls[{i}]; at least {HOME_WALL_CLEARANCE} m needed"
                ),
            ));
        }
        // The changes of a second visit last: they apply to the world checked above.
        crate::world_change::check_changes(self, origin)?;
        Ok(())
    }
}
