//! World changes between visits (issue 8): a store robot comes back the next day to a store
//! that was re-arranged overnight. A world lists, in an optional `[[changes]]` section, what
//! changes before a *second visit*; [`World::changed`] applies them, in order, to a copy.
//! [`random_changes`] draws a seeded set of changes for a generated or built-in store that
//! keeps every product reachable and every aisle sign truthful.
//!
//! # The `[[changes]]` section (world format version 1, optional)
//!
//! Each `[[changes]]` table has a `kind` key and the keys of that kind only (a key of another
//! kind, or an unknown key, is an error). Sign indices count `[[signs]]` from 0 in file order;
//! tags are named by their `id`, shelves by their `id`.
//!
//! | `kind` | keys | what changes |
//! | --- | --- | --- |
//! | `swap_signs` | `a`, `b` (sign indices, different) | signs `a` and `b` trade their strings, both sides; nothing else moves (move products with `move_product`) |
//! | `move_product` | `tag` (tag id), `shelf` (shelf id), `face` (`front`, `back`, `left`, `right`), `offset` (m, default 0) | the tag is re-hung on that shelf face at that offset (its height stays) |
//! | `move_shelf` | `shelf` (shelf id), `by = [dx, dy]` (m) | the shelf is translated by `by`; its tags (they name the shelf) and the posters on it ride along |
//! | `remove_shelf` | `shelf` (shelf id) | the shelf goes, with every tag and poster on it |
//! | `repaint_sign` | `sign` (sign index), `front` (strings, at least one), `back` (strings, default `[]`) | the sign's strings are replaced |
//!
//! A poster is *on* a shelf when it lies within [`POSTER_ON_SHELF_M`] of the shelf's
//! footprint and faces away from it (the generator's packaging text and end-cap posters).
//!
//! Rules (checked when a world is read or validated, and by [`World::changed`]): at most
//! [`MAX_CHANGES`] changes; every index, tag id and shelf id named must exist when its change
//! is applied (shelf ids must be unique); a `move_product` offset stays on the new face and
//! the tag's height is not above the new shelf; a moved shelf does not overlap another shelf
//! or a pillar nor cross a wall (by more than [`BOUNDS_TOLERANCE`]); and the world after
//! *each* change passes every rule of `WORLD_FORMAT.md` (so order the changes such that each
//! step is a valid world). A broken rule is a [`WorldError::Invalid`] whose item is
//! `changes[i]` (the change's index), whose field is the bad key and whose message starts with
//! the change's kind, e.g.
//! `store.toml:58: changes[1].by: move_shelf: moving shelf `S1` by [0.9, 0] puts it across walls[1]`.
//!
//! An example (append it to a world file that has shelves `S1` and `S2`, a tag 7 and two
//! signs, such as the built-in `store-like`; a test applies it there, so it stays valid):
//!
//! ```toml
//! [[changes]]
//! kind = "swap_signs"
//! a = 0
//! b = 1
//!
//! [[changes]]
//! kind = "move_product"
//! tag = 7
//! shelf = "S2"
//! face = "front"
//! offset = -1.25
//!
//! [[changes]]
//! kind = "move_shelf"
//! shelf = "S1"
//! by = [0.15, 0.0]
//!
//! [[changes]]
//! kind = "repaint_sign"
//! sign = 1
//! front = ["tea", "coffee"]
//! back = ["tea", "coffee"]
//!
//! [[changes]]
//! kind = "remove_shelf"
//! shelf = "S2"
//! ```
//!
//! # Invariants of [`random_changes`]
//!
//! Checked after every group of changes it draws (a group that breaks one is dropped):
//! - every product tag reachable from home in the first visit stays reachable
//!   ([`unreachable_tags`]: the generator tests' check, a 0.25 m-inflated free space and a
//!   reached cell within 1 m in front of the tag);
//! - no sign names a category that it did not name truthfully before ([`untruthful_signs`]:
//!   a sign tells the truth when every category it names has a product tag in the aisle under
//!   it, the generator's rule for building signs);
//! - a moved shelf keeps clear of people's paths.

use contextslam_core::rng::SlamRng;
use serde::{Deserialize, Serialize};

use crate::search_judge::{AisleRegion, free_depth};
use crate::store_generator::{CATEGORIES, Category, FreeSpace, category, mm};
use crate::world::{
    BOUNDS_TOLERANCE, Motion, Poster, ProductTag, Shelf, ShelfFace, Sign, TEXT_MAX_BYTES, World,
    WorldError, wrap_angle,
};

/// Most changes a world may list: each change re-validates the world, so this bounds the work
/// of reading a file.
pub const MAX_CHANGES: usize = 256;

/// A poster within this distance (m) of a shelf's footprint, facing away from it, is on that
/// shelf: it moves and goes with the shelf. The generator puts packaging text 0.01 m off the
/// face.
pub const POSTER_ON_SHELF_M: f32 = 0.05;

/// One change a second visit applies to a world. In TOML a `[[changes]]` table with a `kind`
/// key (module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ChangeRepr", into = "ChangeRepr")]
pub enum WorldChange {
    /// Swap the strings of two signs (both sides): two aisles trade categories.
    /// (Moving the products along with them is done by separate `MoveProduct` changes.)
    SwapSigns {
        /// Index into `world.signs`.
        a: usize,
        /// Index into `world.signs`, not `a`.
        b: usize,
    },
    /// Re-hang the tag with id `tag` on `face` of shelf `shelf` at `offset`.
    MoveProduct {
        /// Tag id.
        tag: u32,
        /// The new shelf's id.
        shelf: String,
        /// The new face.
        face: ShelfFace,
        /// Along the new face from its centre (m), as a tag's `offset`.
        offset: f32,
    },
    /// Translate a shelf; its tags ride along (they reference the shelf by id), and so do the
    /// posters on it.
    MoveShelf {
        /// The shelf's id.
        shelf: String,
        /// `[dx, dy]` (m).
        by: [f32; 2],
    },
    /// Remove a shelf and every tag and poster on it.
    RemoveShelf {
        /// The shelf's id.
        shelf: String,
    },
    /// Replace the strings of a sign.
    RepaintSign {
        /// Index into `world.signs`.
        sign: usize,
        /// The new front strings (at least one).
        front: Vec<String>,
        /// The new back strings (empty: one-sided).
        back: Vec<String>,
    },
}

/// The kinds of [`WorldChange`], as written in the `kind` key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum ChangeKind {
    SwapSigns,
    MoveProduct,
    MoveShelf,
    RemoveShelf,
    RepaintSign,
}

impl ChangeKind {
    fn name(self) -> &'static str {
        match self {
            ChangeKind::SwapSigns => "swap_signs",
            ChangeKind::MoveProduct => "move_product",
            ChangeKind::MoveShelf => "move_shelf",
            ChangeKind::RemoveShelf => "remove_shelf",
            ChangeKind::RepaintSign => "repaint_sign",
        }
    }

    fn keys(self) -> &'static [&'static str] {
        match self {
            ChangeKind::SwapSigns => &["a", "b"],
            ChangeKind::MoveProduct => &["tag", "shelf", "face", "offset"],
            ChangeKind::MoveShelf => &["shelf", "by"],
            ChangeKind::RemoveShelf => &["shelf"],
            ChangeKind::RepaintSign => &["sign", "front", "back"],
        }
    }
}

impl WorldChange {
    fn change_kind(&self) -> ChangeKind {
        match self {
            WorldChange::SwapSigns { .. } => ChangeKind::SwapSigns,
            WorldChange::MoveProduct { .. } => ChangeKind::MoveProduct,
            WorldChange::MoveShelf { .. } => ChangeKind::MoveShelf,
            WorldChange::RemoveShelf { .. } => ChangeKind::RemoveShelf,
            WorldChange::RepaintSign { .. } => ChangeKind::RepaintSign,
        }
    }

    /// The `kind` key of this change (`swap_signs`, …).
    #[must_use]
    pub fn kind(&self) -> &'static str {
        self.change_kind().name()
    }

    /// The key blamed when the world after this change breaks a rule of the format: the key
    /// that moved or rewrote what broke.
    fn main_field(&self) -> &'static str {
        match self {
            WorldChange::SwapSigns { .. } => "a",
            WorldChange::MoveProduct { .. } | WorldChange::RemoveShelf { .. } => "shelf",
            WorldChange::MoveShelf { .. } => "by",
            WorldChange::RepaintSign { .. } => "front",
        }
    }
}

/// The on-disk form of [`WorldChange`]: one flat table with a `kind` key. As for `Motion`,
/// reading through a flat struct rather than serde's internally tagged enum keeps the TOML
/// spans, so an error names the line and the key.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ChangeRepr {
    kind: ChangeKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    a: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    b: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    tag: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    sign: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    shelf: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    face: Option<ShelfFace>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    offset: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    by: Option<Vec<f32>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    front: Option<Vec<String>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    back: Option<Vec<String>>,
}

impl TryFrom<ChangeRepr> for WorldChange {
    type Error = String;

    fn try_from(r: ChangeRepr) -> Result<Self, String> {
        let kind = r.kind;
        let name = kind.name();
        let allowed = kind.keys();
        let present = [
            ("a", r.a.is_some()),
            ("b", r.b.is_some()),
            ("tag", r.tag.is_some()),
            ("sign", r.sign.is_some()),
            ("shelf", r.shelf.is_some()),
            ("face", r.face.is_some()),
            ("offset", r.offset.is_some()),
            ("by", r.by.is_some()),
            ("front", r.front.is_some()),
            ("back", r.back.is_some()),
        ];
        for (key, is_there) in present {
            if is_there && !allowed.contains(&key) {
                return Err(format!(
                    "key `{key}` does not belong to change kind `{name}` (allowed: {})",
                    allowed.join(", ")
                ));
            }
        }
        let need = |key: &str| format!("change kind `{name}` needs key `{key}`");
        Ok(match kind {
            ChangeKind::SwapSigns => WorldChange::SwapSigns {
                a: r.a.ok_or_else(|| need("a"))?,
                b: r.b.ok_or_else(|| need("b"))?,
            },
            ChangeKind::MoveProduct => WorldChange::MoveProduct {
                tag: r.tag.ok_or_else(|| need("tag"))?,
                shelf: r.shelf.ok_or_else(|| need("shelf"))?,
                face: r.face.ok_or_else(|| need("face"))?,
                // As a tag's own `offset`: the face's centre unless given.
                offset: r.offset.unwrap_or(0.0),
            },
            ChangeKind::MoveShelf => {
                let by = r.by.ok_or_else(|| need("by"))?;
                let by = <[f32; 2]>::try_from(by.as_slice()).map_err(|_| {
                    format!(
                        "key `by` of change kind `{name}` must be an array of 2 numbers, not {}",
                        by.len()
                    )
                })?;
                WorldChange::MoveShelf {
                    shelf: r.shelf.ok_or_else(|| need("shelf"))?,
                    by,
                }
            }
            ChangeKind::RemoveShelf => WorldChange::RemoveShelf {
                shelf: r.shelf.ok_or_else(|| need("shelf"))?,
            },
            ChangeKind::RepaintSign => WorldChange::RepaintSign {
                sign: r.sign.ok_or_else(|| need("sign"))?,
                front: r.front.ok_or_else(|| need("front"))?,
                back: r.back.unwrap_or_default(),
            },
        })
    }
}

impl From<WorldChange> for ChangeRepr {
    fn from(c: WorldChange) -> Self {
        let mut r = ChangeRepr {
            kind: c.change_kind(),
            a: None,
            b: None,
            tag: None,
            sign: None,
            shelf: None,
            face: None,
            offset: None,
            by: None,
            front: None,
            back: None,
        };
        match c {
            WorldChange::SwapSigns { a, b } => {
                r.a = Some(a);
                r.b = Some(b);
            }
            WorldChange::MoveProduct {
                tag,
                shelf,
                face,
                offset,
            } => {
                r.tag = Some(tag);
                r.shelf = Some(shelf);
                r.face = Some(face);
                r.offset = Some(offset);
            }
            WorldChange::MoveShelf { shelf, by } => {
                r.shelf = Some(shelf);
                r.by = Some(by.to_vec());
            }
            WorldChange::RemoveShelf { shelf } => r.shelf = Some(shelf),
            WorldChange::RepaintSign { sign, front, back } => {
                r.sign = Some(sign);
                r.front = Some(front);
                r.back = Some(back);
            }
        }
        r
    }
}

// ---------------------------------------------------------------------------------------
// Applying changes.

/// The error of change `index`: item `changes[index]`, the bad `field`, the message starting
/// with the change's kind (the line is filled in by `World::from_toml_str`).
fn fail(
    origin: &str,
    index: usize,
    change: &WorldChange,
    field: &str,
    message: impl Into<String>,
) -> WorldError {
    WorldError::Invalid {
        origin: origin.to_owned(),
        item: format!("changes[{index}]"),
        field: field.to_owned(),
        line: None,
        message: format!("{}: {}", change.kind(), message.into()),
    }
}

/// The index of the one shelf with id `id`, or why there is none.
fn unique_shelf(world: &World, id: &str) -> Result<usize, String> {
    let mut found = world
        .shelves
        .iter()
        .enumerate()
        .filter(|(_, s)| s.id.as_deref() == Some(id))
        .map(|(i, _)| i);
    let first = found
        .next()
        .ok_or_else(|| format!("no shelf has id `{id}`"))?;
    let more = found.count();
    if more > 0 {
        return Err(format!("ambiguous: {} shelves have id `{id}`", more + 1));
    }
    Ok(first)
}

/// Whether `poster` is on `shelf` (see [`POSTER_ON_SHELF_M`]): close to its footprint and
/// facing away from it, so a poster on a neighbouring shelf's face or on a wall is not.
fn poster_on_shelf(shelf: &Shelf, poster: &Poster) -> bool {
    let d = shelf.distance_to(poster.position);
    if d.is_nan() || d > POSTER_ON_SHELF_M {
        return false;
    }
    let (s, c) = poster.facing.sin_cos();
    let ahead = [poster.position[0] + 0.1 * c, poster.position[1] + 0.1 * s];
    shelf.distance_to(ahead) > d
}

/// Whether the footprints of `a` and `b` overlap by more than `tol` (separating axes: the
/// edge directions of both rectangles).
fn shelves_overlap(a: &Shelf, b: &Shelf, tol: f32) -> bool {
    let ca = a.corners();
    let cb = b.corners();
    let axes = [
        [ca[1][0] - ca[0][0], ca[1][1] - ca[0][1]],
        [ca[2][0] - ca[1][0], ca[2][1] - ca[1][1]],
        [cb[1][0] - cb[0][0], cb[1][1] - cb[0][1]],
        [cb[2][0] - cb[1][0], cb[2][1] - cb[1][1]],
    ];
    for axis in axes {
        let len = axis[0].hypot(axis[1]);
        if len.is_nan() || len <= 0.0 {
            continue;
        }
        let u = [axis[0] / len, axis[1] / len];
        let project = |c: &[[f32; 2]; 4]| {
            c.iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
                    let v = p[0] * u[0] + p[1] * u[1];
                    (lo.min(v), hi.max(v))
                })
        };
        let (alo, ahi) = project(&ca);
        let (blo, bhi) = project(&cb);
        if ahi.min(bhi) - alo.max(blo) <= tol {
            return false;
        }
    }
    true
}

/// Whether the segment `p`–`q` passes through the footprint of `shelf` shrunk by `tol` on
/// every side (Liang–Barsky clipping in the shelf's frame), so a wall the shelf only touches
/// (a shelf against a side wall) does not count.
fn segment_crosses_shelf(shelf: &Shelf, p: [f32; 2], q: [f32; 2], tol: f32) -> bool {
    let a = shelf.to_local(p);
    let b = shelf.to_local(q);
    let hx = (0.5 * shelf.size[0] - tol).max(0.5 * tol);
    let hy = (0.5 * shelf.size[1] - tol).max(0.5 * tol);
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0_f32, 1.0_f32);
    for (pk, qk) in [
        (-d[0], a[0] + hx),
        (d[0], hx - a[0]),
        (-d[1], a[1] + hy),
        (d[1], hy - a[1]),
    ] {
        if pk == 0.0 {
            if qk < 0.0 {
                return false;
            }
        } else {
            let r = qk / pk;
            if pk < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
            if t0 > t1 {
                return false;
            }
        }
    }
    t0 < t1
}

fn check_strings(
    origin: &str,
    index: usize,
    change: &WorldChange,
    key: &str,
    strings: &[String],
) -> Result<(), WorldError> {
    for (k, s) in strings.iter().enumerate() {
        if s.is_empty() {
            return Err(fail(
                origin,
                index,
                change,
                &format!("{key}[{k}]"),
                "empty string",
            ));
        }
        if s.len() > TEXT_MAX_BYTES {
            return Err(fail(
                origin,
                index,
                change,
                &format!("{key}[{k}]"),
                format!(
                    "string is {} bytes long; at most {TEXT_MAX_BYTES} bytes fit the context map",
                    s.len()
                ),
            ));
        }
    }
    Ok(())
}

/// Applies change `index` to `w` (which has no `changes` of its own), checking what names it
/// uses and, for a shelf move, that the shelf lands on free floor. The caller validates the
/// result.
fn apply_one(
    w: &mut World,
    change: &WorldChange,
    index: usize,
    origin: &str,
) -> Result<(), WorldError> {
    let err = |field: &str, message: String| fail(origin, index, change, field, message);
    match change {
        WorldChange::SwapSigns { a, b } => {
            let n = w.signs.len();
            for (field, i) in [("a", *a), ("b", *b)] {
                if i >= n {
                    return Err(err(
                        field,
                        format!("no sign has index {i}; the world has {n} signs (counted from 0)"),
                    ));
                }
            }
            if a == b {
                return Err(err(
                    "b",
                    format!("a and b are the same sign ({a}); a swap needs two signs"),
                ));
            }
            let (lo, hi) = ((*a).min(*b), (*a).max(*b));
            let (left, right) = w.signs.split_at_mut(hi);
            if let (Some(x), Some(y)) = (left.get_mut(lo), right.first_mut()) {
                core::mem::swap(&mut x.front, &mut y.front);
                core::mem::swap(&mut x.back, &mut y.back);
            }
        }
        WorldChange::MoveProduct {
            tag,
            shelf,
            face,
            offset,
        } => {
            let Some(ti) = w.tags.iter().position(|t| t.id == *tag) else {
                return Err(err("tag", format!("no tag has id {tag}")));
            };
            let si = unique_shelf(w, shelf).map_err(|m| err("shelf", m))?;
            let target = &w.shelves[si];
            if !offset.is_finite() {
                return Err(err(
                    "offset",
                    format!("must be a finite number, not {offset}"),
                ));
            }
            let half = target.face_half_length(*face);
            if offset.abs() > half + BOUNDS_TOLERANCE {
                return Err(err(
                    "offset",
                    format!("offset {offset} m is off the face (half its length is {half} m)"),
                ));
            }
            let height = w.tags[ti].height;
            if height > target.height {
                return Err(err(
                    "shelf",
                    format!(
                        "tag {tag} hangs {height} m up, above the top of shelf `{shelf}` ({} m tall)",
                        target.height
                    ),
                ));
            }
            let t = &mut w.tags[ti];
            t.shelf.clone_from(shelf);
            t.face = *face;
            t.offset = *offset;
        }
        WorldChange::MoveShelf { shelf, by } => {
            if let Some(v) = by.iter().find(|v| !v.is_finite()) {
                return Err(err("by", format!("must be finite numbers, not {v}")));
            }
            let si = unique_shelf(w, shelf).map_err(|m| err("shelf", m))?;
            let old = w.shelves[si].clone();
            for p in w.posters.iter_mut().filter(|p| poster_on_shelf(&old, p)) {
                p.position = [p.position[0] + by[0], p.position[1] + by[1]];
            }
            let moved = &mut w.shelves[si];
            moved.center = [moved.center[0] + by[0], moved.center[1] + by[1]];
            let moved = &w.shelves[si];
            let how = format!("moving shelf `{shelf}` by [{}, {}]", by[0], by[1]);
            if let Some((j, other)) = w
                .shelves
                .iter()
                .enumerate()
                .find(|(j, o)| *j != si && shelves_overlap(moved, o, BOUNDS_TOLERANCE))
            {
                let name = other
                    .id
                    .as_ref()
                    .map_or_else(String::new, |id| format!(" (`{id}`)"));
                return Err(err("by", format!("{how} puts it over shelves[{j}]{name}")));
            }
            if let Some(j) = w
                .walls
                .iter()
                .position(|wall| segment_crosses_shelf(moved, wall.a, wall.b, BOUNDS_TOLERANCE))
            {
                return Err(err("by", format!("{how} puts it across walls[{j}]")));
            }
            if let Some(j) = w
                .pillars
                .iter()
                .position(|p| moved.distance_to(p.center) < p.radius - BOUNDS_TOLERANCE)
            {
                return Err(err("by", format!("{how} puts it over pillars[{j}]")));
            }
        }
        WorldChange::RemoveShelf { shelf } => {
            let si = unique_shelf(w, shelf).map_err(|m| err("shelf", m))?;
            let old = w.shelves.remove(si);
            w.tags.retain(|t| t.shelf != *shelf);
            w.posters.retain(|p| !poster_on_shelf(&old, p));
        }
        WorldChange::RepaintSign { sign, front, back } => {
            let n = w.signs.len();
            let Some(s) = w.signs.get_mut(*sign) else {
                return Err(err(
                    "sign",
                    format!("no sign has index {sign}; the world has {n} signs (counted from 0)"),
                ));
            };
            if front.is_empty() {
                return Err(err("front", "a sign needs at least one string".to_owned()));
            }
            check_strings(origin, index, change, "front", front)?;
            check_strings(origin, index, change, "back", back)?;
            s.front.clone_from(front);
            s.back.clone_from(back);
        }
    }
    Ok(())
}

/// Applies `change` (number `index`) to `w` and validates the result; a broken rule of the
/// format is reported against the change.
fn apply_checked(
    w: &mut World,
    change: &WorldChange,
    index: usize,
    origin: &str,
) -> Result<(), WorldError> {
    apply_one(w, change, index, origin)?;
    w.validate(origin).map_err(|e| match e {
        WorldError::Invalid {
            item,
            field,
            message,
            ..
        } => {
            let path = if item == "world" {
                field
            } else {
                format!("{item}.{field}")
            };
            fail(
                origin,
                index,
                change,
                change.main_field(),
                format!("the world after this change breaks a rule: {path}: {message}"),
            )
        }
        other => other,
    })
}

/// `base` (a valid world; its own `changes` are ignored) with `changes` applied in order.
fn apply_changes(base: &World, changes: &[WorldChange], origin: &str) -> Result<World, WorldError> {
    if changes.len() > MAX_CHANGES {
        return Err(WorldError::Invalid {
            origin: origin.to_owned(),
            item: "world".to_owned(),
            field: "changes".to_owned(),
            line: None,
            message: format!(
                "{} changes; at most {MAX_CHANGES} are allowed",
                changes.len()
            ),
        });
    }
    let mut w = base.clone();
    // Validating the intermediate worlds must not apply the changes again.
    w.changes.clear();
    for (i, c) in changes.iter().enumerate() {
        apply_checked(&mut w, c, i, origin)?;
    }
    Ok(w)
}

/// The check `World::validate` runs last: the world's `changes` apply to it. Called only on
/// a world whose other rules hold.
pub(crate) fn check_changes(world: &World, origin: &str) -> Result<(), WorldError> {
    if world.changes.is_empty() {
        return Ok(());
    }
    let mut base = world.clone();
    let changes = core::mem::take(&mut base.changes);
    apply_changes(&base, &changes, origin).map(|_| ())
}

impl World {
    /// The world of a second visit: a copy with every change of `changes` applied in order,
    /// and `changes` emptied. Errors name the world by its `name`.
    ///
    /// # Errors
    /// [`WorldError::Invalid`] if the world without its changes breaks a rule, or (item
    /// `changes[i]`) if change `i` names a sign, tag or shelf that does not exist, moves a
    /// shelf onto another shelf, a wall or a pillar, or leaves a world that breaks a rule.
    pub fn changed(&self) -> Result<World, WorldError> {
        let origin = self.name.clone();
        let mut base = self.clone();
        let changes = core::mem::take(&mut base.changes);
        base.validate(&origin)?;
        apply_changes(&base, &changes, &origin)
    }
}

// ---------------------------------------------------------------------------------------
// What a change must keep: reachable tags, truthful signs.

/// The dictionary category whose products include `product`.
#[must_use]
pub fn category_of_product(product: &str) -> Option<&'static Category> {
    CATEGORIES.iter().find(|c| c.products.contains(&product))
}

/// A shelf face: the shelf's id and the face.
pub type Face = (String, ShelfFace);

const FACES: [ShelfFace; 4] = [
    ShelfFace::Front,
    ShelfFace::Back,
    ShelfFace::Left,
    ShelfFace::Right,
];

/// The corridor in front of a face, as the referee defines an aisle (`search_judge`): as long
/// as the face, as deep as the free space in front of its centre.
fn corridor(world: &World, shelf: &Shelf, face: ShelfFace) -> AisleRegion {
    let (c, normal) = shelf.face_point(face, 0.0);
    let depth = free_depth(world, c, normal);
    let (s, co) = normal.sin_cos();
    AisleRegion {
        center: [c[0] + co * depth * 0.5, c[1] + s * depth * 0.5],
        yaw: wrap_angle(normal + core::f32::consts::FRAC_PI_2),
        half: [shelf.face_half_length(face), depth * 0.5],
    }
}

/// For each sign, the aisle under it: the faces (of shelves with a unique id) whose corridor
/// holds the sign's position. In a generated store, the two faces of the sign's aisle.
#[must_use]
pub fn sign_aisles(world: &World) -> Vec<Vec<Face>> {
    let mut corridors = Vec::new();
    for shelf in &world.shelves {
        let Some(id) = shelf.id.as_deref() else {
            continue;
        };
        if world.shelf_by_id(id).is_none() {
            continue;
        }
        for face in FACES {
            corridors.push(((id.to_owned(), face), corridor(world, shelf, face)));
        }
    }
    world
        .signs
        .iter()
        .map(|sign| {
            corridors
                .iter()
                .filter(|(_, r)| r.contains(sign.position, 0.0))
                .map(|(f, _)| f.clone())
                .collect()
        })
        .collect()
}

fn on_faces(faces: &[Face], tag: &ProductTag) -> bool {
    faces.iter().any(|(s, f)| *s == tag.shelf && *f == tag.face)
}

/// The strings of a sign, front then back, each once.
fn sign_names(sign: &Sign) -> Vec<&str> {
    let mut names: Vec<&str> = Vec::new();
    for s in sign.front.iter().chain(&sign.back) {
        if !names.contains(&s.as_str()) {
            names.push(s);
        }
    }
    names
}

/// The signs that lie: `(sign index, string)` for each string that names a dictionary
/// category none of whose products has a tag in the aisle under the sign ([`sign_aisles`]).
/// Strings that are not category names (a hand-written `EXIT`) are not judged.
#[must_use]
pub fn untruthful_signs(world: &World) -> Vec<(usize, String)> {
    let aisles = sign_aisles(world);
    let mut out = Vec::new();
    for (i, (sign, faces)) in world.signs.iter().zip(&aisles).enumerate() {
        for name in sign_names(sign) {
            let Some(c) = category(name) else {
                continue;
            };
            let present = world
                .tags
                .iter()
                .any(|t| on_faces(faces, t) && c.products.contains(&t.product.as_str()));
            if !present {
                out.push((i, name.to_owned()));
            }
        }
    }
    out
}

/// Free-space cell (m) of the reachability check: the generator tests' values.
pub const REACH_CELL_M: f32 = 0.05;
/// Obstacle inflation (m) of the reachability check: about the robot's radius.
pub const REACH_INFLATION_M: f32 = 0.25;
/// A tag is reachable when a reached cell lies this close (m) in front of it.
pub const REACH_RADIUS_M: f32 = 1.0;

/// Ids of the tags the robot cannot reach from home: no cell of the free space (obstacles
/// inflated by [`REACH_INFLATION_M`]) reached from home lies within [`REACH_RADIUS_M`] in
/// front of the tag. The check the generator's tests make.
#[must_use]
pub fn unreachable_tags(world: &World) -> Vec<u32> {
    let reach = FreeSpace::new(world, REACH_CELL_M, REACH_INFLATION_M)
        .reachable_from([world.home[0], world.home[1]]);
    world
        .tags
        .iter()
        .filter(|t| {
            world
                .tag_pose(t)
                .is_none_or(|p| !reach.reaches_front_of(p.position, p.facing, REACH_RADIUS_M))
        })
        .map(|t| t.id)
        .collect()
}

/// Least clearance (m) between a shelf and the legs of the people on their paths (infinite
/// without people). Paths are sampled every 5 cm.
fn people_clearance(world: &World, shelf: &Shelf) -> f32 {
    let mut least = f32::INFINITY;
    for person in &world.people {
        let margin = 0.5 * person.leg_spacing + person.leg_radius;
        let mut see = |p: [f32; 2]| least = least.min(shelf.distance_to(p) - margin);
        match &person.motion {
            Motion::Still { at } => see(*at),
            Motion::Circle { center, radius, .. } => {
                for k in 0..72 {
                    let a = k as f32 * core::f32::consts::TAU / 72.0;
                    see([center[0] + radius * a.cos(), center[1] + radius * a.sin()]);
                }
            }
            Motion::Waypoints { points, .. } => {
                for (k, p) in points.iter().enumerate() {
                    let q = points.get(k + 1).or(points.first()).unwrap_or(p);
                    let len = (q[0] - p[0]).hypot(q[1] - p[1]);
                    // Bounded: a path lies inside the world's bounds.
                    let steps = ((len / 0.05).ceil() as usize).clamp(1, 100_000);
                    for s in 0..=steps {
                        let t = s as f32 / steps as f32;
                        see([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
                    }
                }
            }
        }
    }
    least
}

// ---------------------------------------------------------------------------------------
// Random changes.

/// How many draws each kind of random change gets before it is skipped.
const ATTEMPTS: usize = 12;
/// Smallest and largest sideways shelf move (m): small enough for every aisle of a generated
/// store (at least 1.2 m wide) to stay passable.
const SHELF_MOVE_M: [f32; 2] = [0.05, 0.2];
/// Least clearance (m) a moved shelf keeps from people's legs on their paths.
const PERSON_SHELF_CLEARANCE_M: f32 = 0.1;
/// Keeps the change stream apart from the store generator's stream of the same seed.
const CHANGE_STREAM: u64 = 0xc4a6_9e00_0000_0000;

fn below(rng: &mut SlamRng, n: usize) -> usize {
    usize::try_from(rng.below_u64(n as u64)).unwrap_or(0)
}

fn between(rng: &mut SlamRng, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.uniform()
}

/// Draws groups of changes against the world as changed so far, keeping a group only when
/// the invariants of the module doc hold after it.
struct Planner {
    origin: String,
    /// The first visit's unreachable tags and lying signs: no group may add to them.
    unreachable_before: Vec<u32>,
    lies_before: Vec<(usize, String)>,
    world: World,
    changes: Vec<WorldChange>,
}

impl Planner {
    /// Applies `group` to the current world; keeps it when every change applies, the world
    /// validates and the invariants hold (and, for `moved_shelf`, the shelf stays clear of
    /// people's paths).
    fn accept(&mut self, group: Vec<WorldChange>, moved_shelf: Option<&str>) -> bool {
        let mut w = self.world.clone();
        for (k, c) in group.iter().enumerate() {
            if apply_checked(&mut w, c, self.changes.len() + k, &self.origin).is_err() {
                return false;
            }
        }
        if let Some(id) = moved_shelf {
            let (Some(before), Some(after)) = (self.world.shelf_by_id(id), w.shelf_by_id(id))
            else {
                return false;
            };
            let was = people_clearance(&self.world, before);
            let now = people_clearance(&w, after);
            if now < PERSON_SHELF_CLEARANCE_M && now < was {
                return false;
            }
        }
        if !untruthful_signs(&w)
            .iter()
            .all(|l| self.lies_before.contains(l))
        {
            return false;
        }
        if !unreachable_tags(&w)
            .iter()
            .all(|t| self.unreachable_before.contains(t))
        {
            return false;
        }
        self.world = w;
        self.changes.extend(group);
        true
    }

    /// A random face of `faces` and a random offset on its middle 80 %.
    fn spot(&self, rng: &mut SlamRng, faces: &[Face]) -> Option<(String, ShelfFace, f32)> {
        let (id, face) = faces.get(below(rng, faces.len()))?;
        let half = self.world.shelf_by_id(id)?.face_half_length(*face);
        let offset = mm(between(rng, -0.8 * half, 0.8 * half));
        Some((id.clone(), *face, offset))
    }

    /// The face of `to` that corresponds to `tag`'s face (the same outward direction), and
    /// the tag's offset scaled to that face's length.
    fn counterpart(&self, tag: &ProductTag, to: &[Face]) -> Option<(String, ShelfFace, f32)> {
        let from = self.world.shelf_by_id(&tag.shelf)?;
        let (_, normal) = from.face_point(tag.face, 0.0);
        let half_from = from.face_half_length(tag.face);
        let mut best: Option<(f32, &Face, f32)> = None;
        for f in to {
            let Some(shelf) = self.world.shelf_by_id(&f.0) else {
                continue;
            };
            let (_, n) = shelf.face_point(f.1, 0.0);
            let turn = wrap_angle(n - normal).abs();
            if best.is_none_or(|(t, _, _)| turn < t) {
                best = Some((turn, f, shelf.face_half_length(f.1)));
            }
        }
        let (turn, (id, face), half) = best?;
        if turn >= core::f32::consts::FRAC_PI_4 || half_from.is_nan() || half_from <= 0.0 {
            return None;
        }
        let offset = mm(tag.offset * half / half_from).clamp(-half, half);
        Some((id.clone(), *face, offset))
    }

    /// Signs `a` and `b` trade strings, and the tags of each sign's categories in its aisle
    /// move to the corresponding faces of the other aisle, so both signs stay truthful.
    fn swap_signs(&mut self, rng: &mut SlamRng) {
        let n = self.world.signs.len();
        if n < 2 {
            return;
        }
        for _ in 0..ATTEMPTS {
            let a = below(rng, n);
            let mut b = below(rng, n - 1);
            if b >= a {
                b += 1;
            }
            if let Some(group) = self.swap_group(a, b)
                && self.accept(group, None)
            {
                return;
            }
        }
    }

    fn swap_group(&self, a: usize, b: usize) -> Option<Vec<WorldChange>> {
        let w = &self.world;
        let aisles = sign_aisles(w);
        let (fa, fb) = (aisles.get(a)?, aisles.get(b)?);
        // Two signs over one aisle (or no aisle) cannot trade their products.
        if fa.is_empty() || fb.is_empty() || fa.iter().any(|f| fb.contains(f)) {
            return None;
        }
        let mut group = vec![WorldChange::SwapSigns { a, b }];
        for (sign, from, to) in [(a, fa, fb), (b, fb, fa)] {
            let names = sign_names(w.signs.get(sign)?);
            for tag in &w.tags {
                let ours = on_faces(from, tag)
                    && category_of_product(&tag.product).is_some_and(|c| names.contains(&c.name));
                if !ours {
                    continue;
                }
                let (shelf, face, offset) = self.counterpart(tag, to)?;
                group.push(WorldChange::MoveProduct {
                    tag: tag.id,
                    shelf,
                    face,
                    offset,
                });
            }
        }
        Some(group)
    }

    /// One product goes to another aisle's face; its own aisle keeps another product of the
    /// category, so its sign stays truthful.
    fn move_product(&mut self, rng: &mut SlamRng) {
        let aisles = sign_aisles(&self.world);
        let mut candidates: Vec<(u32, usize)> = Vec::new();
        for (s, (sign, faces)) in self.world.signs.iter().zip(&aisles).enumerate() {
            let names = sign_names(sign);
            for tag in self.world.tags.iter().filter(|t| on_faces(faces, t)) {
                let Some(c) = category_of_product(&tag.product) else {
                    continue;
                };
                let others = self.world.tags.iter().filter(|t| {
                    t.id != tag.id && on_faces(faces, t) && c.products.contains(&t.product.as_str())
                });
                if names.contains(&c.name) && others.count() > 0 {
                    candidates.push((tag.id, s));
                }
            }
        }
        if candidates.is_empty() || aisles.len() < 2 {
            return;
        }
        for _ in 0..ATTEMPTS {
            let Some(&(tag, s)) = candidates.get(below(rng, candidates.len())) else {
                return;
            };
            let mut d = below(rng, aisles.len() - 1);
            if d >= s {
                d += 1;
            }
            let (Some(from), Some(to)) = (aisles.get(s), aisles.get(d)) else {
                continue;
            };
            if to.iter().any(|f| from.contains(f)) {
                continue;
            }
            let Some((shelf, face, offset)) = self.spot(rng, to) else {
                continue;
            };
            let group = vec![WorldChange::MoveProduct {
                tag,
                shelf,
                face,
                offset,
            }];
            if self.accept(group, None) {
                return;
            }
        }
    }

    /// A sign gains a category from the dictionary that it did not name, and a product of
    /// that category moves into its aisle. If that empties the category from the aisle the
    /// product came from, that aisle's sign drops the category.
    fn repaint_sign(&mut self, rng: &mut SlamRng) {
        let n = self.world.signs.len();
        if n == 0 {
            return;
        }
        for _ in 0..ATTEMPTS {
            let s = below(rng, n);
            let aisles = sign_aisles(&self.world);
            let (Some(sign), Some(faces)) = (self.world.signs.get(s), aisles.get(s)) else {
                continue;
            };
            if faces.is_empty() {
                continue;
            }
            let names = sign_names(sign);
            // Categories of the dictionary not on this sign, with a product outside its aisle.
            let tags_of = |c: &Category| -> Vec<&ProductTag> {
                self.world
                    .tags
                    .iter()
                    .filter(|t| !on_faces(faces, t) && c.products.contains(&t.product.as_str()))
                    .collect()
            };
            let fresh: Vec<&'static Category> = CATEGORIES
                .iter()
                .filter(|c| !names.contains(&c.name) && !tags_of(c).is_empty())
                .collect();
            let Some(&c) = fresh.get(below(rng, fresh.len())) else {
                continue;
            };
            let tags = tags_of(c);
            let Some(&tag) = tags.get(below(rng, tags.len())) else {
                continue;
            };
            let Some((shelf, face, offset)) = self.spot(rng, faces) else {
                continue;
            };
            let add = |list: &[String]| {
                let mut v = list.to_vec();
                v.push(c.name.to_owned());
                v
            };
            let mut group = vec![
                WorldChange::RepaintSign {
                    sign: s,
                    front: add(&sign.front),
                    // A one-sided sign stays one-sided.
                    back: if sign.back.is_empty() {
                        Vec::new()
                    } else {
                        add(&sign.back)
                    },
                },
                WorldChange::MoveProduct {
                    tag: tag.id,
                    shelf,
                    face,
                    offset,
                },
            ];
            let mut possible = true;
            for (k, (other, other_faces)) in self.world.signs.iter().zip(&aisles).enumerate() {
                let left = self.world.tags.iter().any(|t| {
                    t.id != tag.id
                        && on_faces(other_faces, t)
                        && c.products.contains(&t.product.as_str())
                });
                if k == s || !on_faces(other_faces, tag) || left {
                    continue;
                }
                let drop = |list: &[String]| -> Vec<String> {
                    list.iter().filter(|x| *x != c.name).cloned().collect()
                };
                let front = drop(&other.front);
                if front.is_empty() {
                    possible = false;
                    break;
                }
                if front.len() != other.front.len() || other.back.iter().any(|x| x == c.name) {
                    group.push(WorldChange::RepaintSign {
                        sign: k,
                        front,
                        back: drop(&other.back),
                    });
                }
            }
            if possible && self.accept(group, None) {
                return;
            }
        }
    }

    /// One shelf moves sideways (across its length) by a few centimetres.
    fn move_shelf(&mut self, rng: &mut SlamRng) {
        let ids: Vec<String> = self
            .world
            .shelves
            .iter()
            .filter_map(|s| s.id.clone())
            .filter(|id| self.world.shelf_by_id(id).is_some())
            .collect();
        if ids.is_empty() {
            return;
        }
        for _ in 0..ATTEMPTS {
            let Some(id) = ids.get(below(rng, ids.len())) else {
                return;
            };
            let Some(shelf) = self.world.shelf_by_id(id) else {
                return;
            };
            let amount = between(rng, SHELF_MOVE_M[0], SHELF_MOVE_M[1]);
            let amount = if rng.uniform() < 0.5 { -amount } else { amount };
            // Sideways: along the shelf's local y (its depth).
            let (s, c) = shelf.yaw.sin_cos();
            // `+ 0.0` turns the −0 of a rounded tiny component into 0 for a clean file.
            let by = [mm(-s * amount) + 0.0, mm(c * amount) + 0.0];
            let group = vec![WorldChange::MoveShelf {
                shelf: id.clone(),
                by,
            }];
            if self.accept(group, Some(id)) {
                return;
            }
        }
    }
}

/// A seeded set of changes for a second visit to `world` (a generated or built-in store),
/// planned against `world` as it is (its own `changes` are not consulted): two signs swap
/// with their products (when there are ≥ 2 signs), one product moves to another aisle, one
/// sign is repainted with one more category whose product moves into its aisle, and one
/// shelf moves sideways by 5–20 cm. Each is drawn up to a bounded number of times and
/// skipped if no draw keeps the invariants of the module doc. The same world and seed give
/// the same changes.
///
/// # Errors
/// [`WorldError::Invalid`] if `world` breaks a rule; [`WorldError::Generate`] if no change
/// at all could be made (a world without signs, tags or named shelves).
pub fn random_changes(world: &World, seed: u64) -> Result<Vec<WorldChange>, WorldError> {
    let origin = world.name.clone();
    let mut base = world.clone();
    base.changes.clear();
    base.validate(&origin)?;
    let mut rng = SlamRng::from_seed(seed ^ CHANGE_STREAM);
    let mut planner = Planner {
        unreachable_before: unreachable_tags(&base),
        lies_before: untruthful_signs(&base),
        origin,
        world: base,
        changes: Vec::new(),
    };
    planner.swap_signs(&mut rng);
    planner.move_product(&mut rng);
    planner.repaint_sign(&mut rng);
    planner.move_shelf(&mut rng);
    if planner.changes.is_empty() {
        return Err(WorldError::Generate {
            origin: planner.origin,
            message: format!(
                "no change can be made to this world (change seed {seed}): it needs signs over \
                 aisles with product tags, or shelves with ids"
            ),
        });
    }
    Ok(planner.changes)
}

/// `world` with `changes` filled by [`random_changes`] from `change_seed`: what a second visit
/// (the mission's `--change SEED`) sees after [`World::changed`].
///
/// # Errors
/// [`WorldError::Generate`] if `world` already lists changes (they would be lost), else as
/// [`random_changes`].
pub fn with_random_changes(world: World, change_seed: u64) -> Result<World, WorldError> {
    if !world.changes.is_empty() {
        return Err(WorldError::Generate {
            origin: world.name.clone(),
            message: format!(
                "the world already lists {} changes; random changes would replace them",
                world.changes.len()
            ),
        });
    }
    let changes = random_changes(&world, change_seed)?;
    Ok(World { changes, ..world })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shelf(center: [f32; 2], size: [f32; 2], yaw: f32) -> Shelf {
        Shelf {
            id: None,
            center,
            size,
            yaw,
            height: 1.0,
        }
    }

    #[test]
    fn overlap_needs_more_than_touching() {
        let a = shelf([0.0, 0.0], [2.0, 1.0], 0.0);
        // Edge to edge: touching, not overlapping.
        assert!(!shelves_overlap(
            &a,
            &shelf([2.0, 0.0], [2.0, 1.0], 0.0),
            1e-3
        ));
        assert!(shelves_overlap(
            &a,
            &shelf([1.9, 0.0], [2.0, 1.0], 0.0),
            1e-3
        ));
        // A rotated shelf whose corner pokes in, and one whose bounding boxes overlap but
        // footprints do not (only the rotated shelf's own axes separate them).
        assert!(shelves_overlap(
            &a,
            &shelf([1.6, 0.0], [1.0, 1.0], core::f32::consts::FRAC_PI_4),
            1e-3
        ));
        assert!(!shelves_overlap(
            &a,
            &shelf([1.212, 0.712], [1.0, 0.2], -core::f32::consts::FRAC_PI_4),
            1e-3
        ));
    }

    #[test]
    fn a_wall_along_a_shelf_side_does_not_cross_it() {
        let s = shelf([0.15, 5.0], [6.0, 0.3], core::f32::consts::FRAC_PI_2);
        // The side wall at x = 0 that the shelf stands against.
        assert!(!segment_crosses_shelf(&s, [0.0, 0.0], [0.0, 10.0], 1e-3));
        // A wall through its middle, and one ending inside it.
        assert!(segment_crosses_shelf(&s, [-1.0, 5.0], [1.0, 5.0], 1e-3));
        assert!(segment_crosses_shelf(&s, [0.15, 0.0], [0.15, 3.0], 1e-3));
        // A wall ending just short of it.
        assert!(!segment_crosses_shelf(&s, [0.15, 0.0], [0.15, 1.9], 1e-3));
    }
}
