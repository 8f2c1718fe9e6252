//! Harnesses for `contextslam_core::tile_arena::TileArena`: any sequence of operations on a
//! tiny arena keeps its invariant, agrees with a model of reference counts and tile contents,
//! reports `Full` exactly when every tile is live, frees a tile with its last reference, and
//! never touches storage it has not handed out.

use crate::cover;
use crate::shim::{any_in, assume};
use contextslam_core::tile_arena::{ArenaError, TILE_CELLS, Tile, TileArena, TileRef};

/// Largest arena of the harnesses.
pub const MAX_CAPACITY: usize = 3;
/// Most handles the harness holds at once (a handle may be held several times: retains).
const MAX_HELD: usize = 8;
/// What the storage holds before the arena is built: the arena must never read it as state
/// ("The contents of the slices are ignored") nor write where it has not handed out a tile.
const TILE_SENTINEL: i8 = 0x55;
const REF_SENTINEL: u32 = 0xDEAD_BEEF;
const FREE_SENTINEL: u32 = 0xFEED_F00D;

/// The model of one tile: its handle (handles are opaque values; equal handles name the same
/// tile), its reference count, and the value of its cells 0 and `TILE_CELLS − 1` (the harness
/// writes both, through `make_unique` + `cells_mut`).
#[derive(Clone, Copy, Debug)]
struct Slot {
    handle: TileRef,
    refs: u32,
    first: i8,
    last: i8,
    /// Returned to the free list at least once.
    freed: bool,
}

/// The model: an entry per handle ever handed out (at most the capacity: a freed tile comes
/// back with its old handle value).
struct Model {
    slots: [Slot; MAX_CAPACITY],
    len: usize,
}

impl Model {
    fn get(&mut self, h: TileRef) -> Option<&mut Slot> {
        self.slots.iter_mut().take(self.len).find(|s| s.handle == h)
    }

    fn live(&self) -> usize {
        self.slots
            .iter()
            .take(self.len)
            .filter(|s| s.refs > 0)
            .count()
    }

    /// A handle handed out with count 1 and the given contents; returns whether it was a tile
    /// freed before (reuse).
    fn handed_out(&mut self, h: TileRef, first: i8, last: i8) -> bool {
        let fresh = Slot {
            handle: h,
            refs: 1,
            first,
            last,
            freed: false,
        };
        if let Some(s) = self.get(h) {
            assert_eq!(s.refs, 0, "handed out a live tile");
            let reused = s.freed;
            *s = Slot {
                freed: reused,
                ..fresh
            };
            return reused;
        }
        assert!(self.len < MAX_CAPACITY, "more distinct handles than tiles");
        self.slots[self.len] = fresh;
        self.len += 1;
        false
    }
}

/// The operations of the harnesses; each picks a held handle by index when it needs one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// `alloc_copy_of(NONE)`.
    AllocUnknown,
    /// `alloc_copy_of(held[k])`.
    AllocCopy,
    /// `retain(held[k])`, the copy held as well.
    Retain,
    /// `release(held[k])`, dropped from the held handles.
    Release,
    /// `make_unique(&mut held[k])`, then write the cells through `cells_mut`.
    MakeUnique,
    /// `retain`, `release` and `alloc_copy_of` of a handle released to the free list, and of
    /// `NONE`.
    Stale,
}

/// Every operation.
pub const OPS: [Op; 6] = [
    Op::AllocUnknown,
    Op::AllocCopy,
    Op::Retain,
    Op::Release,
    Op::MakeUnique,
    Op::Stale,
];

/// What a checked run saw, for cover points.
#[derive(Clone, Copy, Debug, Default)]
pub struct ArenaTrace {
    /// `Full` was returned.
    pub full: bool,
    /// A tile returned to the free list.
    pub freed: bool,
    /// A freed tile was handed out again.
    pub reused: bool,
    /// `make_unique` copied a shared tile.
    pub copied_on_write: bool,
    /// A stale handle was refused.
    pub dangling_refused: bool,
    /// Peak live tiles.
    pub peak: usize,
}

/// Runs `ops` (each with its handle index choice, made inside) on an arena of `capacity` tiles
/// and asserts the invariant of `TileArena`:
///
/// "the tiles `[0, bump)` have been handed out; each of them is either live (reference count
/// ≥ 1) or on the free list (count 0), never both; `live + free_len = bump`; tiles at `bump`
/// and beyond have never been touched. Checked by `TileArena::is_valid`."
///
/// after every operation, with the contracts of the operations: `alloc_copy_of` "Hands out a
/// tile initialised as a copy of `src` (or all-unknown when `src` is `NONE`), with reference
/// count 1", failing with `Full` when every tile is live ("Every tile is in use") and with
/// `DanglingRef` for "A handle that does not name a live tile"; `retain` "Adds one reference to
/// a live tile (no-op for `NONE`)"; `release` "Drops one reference; the tile returns to the
/// free list when none remain (no-op for `NONE`)"; `make_unique` "Makes `*slot` a tile that only
/// its holder references, copying a shared tile or materialising an unknown one". The model
/// tracks every slot's count and contents; `live()`, `peak_live()`, `refcount` and `tile` must
/// agree with it. At the end, the storage past the peak (`bump` = `peak_live`: the free list
/// is used before new tiles) holds its sentinels, untouched.
pub fn run_ops(capacity: usize, steps: usize) -> ArenaTrace {
    assert!((1..=MAX_CAPACITY).contains(&capacity));
    let mut tiles = [[TILE_SENTINEL; TILE_CELLS]; MAX_CAPACITY];
    let mut refs = [REF_SENTINEL; MAX_CAPACITY];
    let mut free = [FREE_SENTINEL; MAX_CAPACITY];
    let empty = Slot {
        handle: TileRef::NONE,
        refs: 0,
        first: 0,
        last: 0,
        freed: false,
    };
    let mut model = Model {
        slots: [empty; MAX_CAPACITY],
        len: 0,
    };
    let mut held = [TileRef::NONE; MAX_HELD];
    let mut n_held = 0usize;
    let mut stale: Option<TileRef> = None;
    let mut trace = ArenaTrace::default();
    let mut marker: i8 = 0;
    {
        let storage = TileArena::new(
            &mut tiles[..capacity],
            &mut refs[..capacity],
            &mut free[..capacity],
        );
        let mut a = match storage {
            Ok(a) => a,
            Err(e) => panic!("equal-length storage refused: {e:?}"),
        };
        assert_eq!(a.capacity(), capacity);
        assert_eq!(a.live(), 0);
        assert!(a.is_valid());
        for step in 0..steps {
            let op = OPS[any_in(0..OPS.len())];
            let model_live = model.live();
            assert_eq!(a.live(), model_live);
            match op {
                Op::AllocUnknown | Op::AllocCopy => {
                    let src = if op == Op::AllocUnknown {
                        TileRef::NONE
                    } else {
                        assume(n_held > 0);
                        held[any_in(0..n_held)]
                    };
                    assume(n_held < MAX_HELD);
                    let src_content = content(&a, src);
                    match a.alloc_copy_of(src) {
                        Ok(h) => {
                            assert!(model_live < capacity, "allocated with every tile live");
                            assert!(!h.is_none());
                            assert_eq!(a.refcount(h), 1);
                            assert!(
                                a.tile(h).is_some_and(|t| *t == src_content),
                                "not a copy of its source"
                            );
                            if model.handed_out(h, src_content[0], src_content[TILE_CELLS - 1]) {
                                trace.reused = true;
                            }
                            held[n_held] = h;
                            n_held += 1;
                        }
                        Err(e) => {
                            assert_eq!(e, ArenaError::Full { capacity });
                            assert_eq!(model_live, capacity, "Full with a free tile");
                            trace.full = true;
                        }
                    }
                }
                Op::Retain => {
                    assume(n_held > 0 && n_held < MAX_HELD);
                    let h = held[any_in(0..n_held)];
                    assert_eq!(a.retain(h), Ok(()));
                    if let Some(s) = model.get(h) {
                        s.refs += 1;
                    }
                    held[n_held] = h;
                    n_held += 1;
                }
                Op::Release => {
                    assume(n_held > 0);
                    let k = any_in(0..n_held);
                    let h = held[k];
                    assert_eq!(a.release(h), Ok(()));
                    held[k] = held[n_held - 1];
                    n_held -= 1;
                    let s = model.get(h);
                    assert!(s.is_some());
                    if let Some(s) = s {
                        s.refs -= 1;
                        if s.refs == 0 {
                            // "the tile returns to the free list when none remain"
                            s.freed = true;
                            assert_eq!(a.refcount(h), 0);
                            assert!(a.tile(h).is_none());
                            trace.freed = true;
                            stale = Some(h);
                        }
                    }
                }
                Op::MakeUnique => {
                    assume(n_held > 0);
                    let k = any_in(0..n_held);
                    let mut h = held[k];
                    let before = h;
                    let old = model.get(h).map(|s| *s);
                    assert!(old.is_some());
                    let old = old.unwrap_or(empty);
                    let shared = old.refs > 1;
                    match a.make_unique(&mut h) {
                        Ok(idx) => {
                            assert_eq!(a.refcount(h), 1, "make_unique left a shared tile");
                            if shared {
                                assert_ne!(h, before, "a shared tile was not copied");
                                trace.copied_on_write = true;
                                if let Some(s) = model.get(before) {
                                    s.refs -= 1;
                                }
                                if model.handed_out(h, old.first, old.last) {
                                    trace.reused = true;
                                }
                            } else {
                                assert_eq!(h, before, "a unique tile was moved");
                            }
                            // The copy has the old contents; then write through the index.
                            assert!(a.tile(h).is_some_and(
                                |t| t[0] == old.first && t[TILE_CELLS - 1] == old.last
                            ));
                            marker = marker.wrapping_add(1);
                            let cells = a.cells_mut(idx);
                            assert!(cells.is_some(), "make_unique's index has no cells");
                            if let Some(c) = cells {
                                c[0] = marker;
                                c[TILE_CELLS - 1] = marker.wrapping_neg();
                            }
                            if let Some(s) = model.get(h) {
                                s.first = marker;
                                s.last = marker.wrapping_neg();
                            }
                            held[k] = h;
                        }
                        Err(e) => {
                            // Only a shared tile needs a new one, and only a full arena lacks it.
                            assert!(shared, "make_unique of a unique tile failed: {e:?}");
                            assert_eq!(e, ArenaError::Full { capacity });
                            assert_eq!(model_live, capacity);
                            assert_eq!(h, before, "the handle changed on failure");
                            trace.full = true;
                        }
                    }
                }
                Op::Stale => {
                    assert_eq!(a.retain(TileRef::NONE), Ok(()));
                    assert_eq!(a.release(TileRef::NONE), Ok(()));
                    assert_eq!(a.refcount(TileRef::NONE), 0);
                    assert!(a.tile(TileRef::NONE).is_none());
                    // A released handle is stale unless its tile was handed out again.
                    assume(stale.is_some_and(|s| a.refcount(s) == 0));
                    let s = stale.unwrap_or(TileRef::NONE);
                    assert_eq!(a.retain(s), Err(ArenaError::DanglingRef));
                    assert_eq!(a.release(s), Err(ArenaError::DanglingRef));
                    assert_eq!(a.alloc_copy_of(s), Err(ArenaError::DanglingRef));
                    let mut t = s;
                    assert_eq!(a.make_unique(&mut t), Err(ArenaError::DanglingRef));
                    assert_eq!(t, s);
                    trace.dangling_refused = true;
                }
            }
            // The invariant and the model after every operation.
            assert!(a.is_valid(), "arena invalid after step {step} ({op:?})");
            assert_eq!(a.live(), model.live(), "live count after {op:?}");
            assert!(a.peak_live() >= a.live() && a.peak_live() <= capacity);
            // bump = peak_live: a new tile is taken only when none is free, i.e. all are live.
            assert_eq!(a.peak_live(), model.len, "distinct tiles handed out");
            for &h in held.iter().take(n_held) {
                let m = model.get(h).map(|s| *s);
                assert!(m.is_some());
                let m = m.unwrap_or(empty);
                assert_eq!(a.refcount(h), m.refs, "refcount of {h:?}");
                assert!(
                    a.tile(h)
                        .is_some_and(|t| t[0] == m.first && t[TILE_CELLS - 1] == m.last),
                    "contents of {h:?}"
                );
            }
            trace.peak = a.peak_live();
        }
    }
    // Storage beyond what was handed out is untouched ("tiles at `bump` and beyond have never
    // been touched").
    for i in trace.peak..capacity {
        assert!(
            tiles[i].iter().all(|c| *c == TILE_SENTINEL),
            "tile {i} touched"
        );
        assert_eq!(refs[i], REF_SENTINEL, "refcount {i} touched");
        assert_eq!(free[i], FREE_SENTINEL, "free-list entry {i} touched");
    }
    trace
}

/// The content a tile allocated from `src` must have: all-unknown for `NONE`.
fn content(a: &TileArena<'_>, src: TileRef) -> Tile {
    match a.tile(src) {
        Some(t) => *t,
        None => [0; TILE_CELLS],
    }
}

/// Operations per sequence of the exhaustive harness.
pub const EXHAUSTIVE_STEPS: usize = 7;

/// **Exhaustive** proof for its domain; Kani: the same domain (unwind 1025: the checks
/// compare whole tiles of `TILE_CELLS` = 1024 cells).
///
/// Invariant, from `TileArena`: "the tiles `[0, bump)` have been handed out; each of them is
/// either live (reference count ≥ 1) or on the free list (count 0), never both; `live +
/// free_len = bump`; tiles at `bump` and beyond have never been touched." — after every
/// operation, with the operations' contracts (all of [`run_ops`]).
///
/// Domain: arenas of 1, 2 and 3 tiles; every sequence of 7 operations from [`OPS`] on every
/// held handle (an operation that needs a handle when none is held, or a stale handle when
/// there is none, is rejected by `assume` rather than run).
#[cfg_attr(kani, kani::proof)]
#[cfg_attr(kani, kani::unwind(1025))]
pub fn verify_tile_arena_operations() {
    let capacity: usize = any_in(1..=MAX_CAPACITY);
    let t = run_ops(capacity, EXHAUSTIVE_STEPS);
    cover!(t.full, "alloc on a full arena");
    cover!(t.freed && t.reused, "a freed tile handed out again");
    cover!(t.copied_on_write, "copy on write of a shared tile");
    cover!(t.dangling_refused, "a stale handle refused");
    cover!(t.full && capacity == MAX_CAPACITY, "the largest arena full");
}

#[cfg(all(test, not(kani)))]
mod tests {
    use super::*;
    use crate::shim::driver;

    #[test]
    fn verify_tile_arena_operations() {
        driver::exhaustive(
            "verify_tile_arena_operations",
            5,
            super::verify_tile_arena_operations,
        );
    }

    /// "A reference count would exceed `u32::MAX`": `RefcountOverflow`, with the count left at
    /// `u32::MAX` (never wrapping to 0, which would free a tile still referenced). Reached by
    /// 2³² − 2 retains — too many for Kani, so a plain test.
    #[test]
    fn refcount_saturates_with_an_error_instead_of_wrapping() {
        let mut tiles = [[0i8; TILE_CELLS]; 1];
        let mut refs = [0u32; 1];
        let mut free = [0u32; 1];
        let mut a = TileArena::new(&mut tiles, &mut refs, &mut free).unwrap();
        let h = a.alloc_copy_of(TileRef::NONE).unwrap();
        for _ in 1..u32::MAX {
            a.retain(h).unwrap();
        }
        assert_eq!(a.refcount(h), u32::MAX);
        assert_eq!(a.retain(h), Err(ArenaError::RefcountOverflow));
        assert_eq!(a.refcount(h), u32::MAX);
        assert!(a.is_valid());
        a.release(h).unwrap();
        assert_eq!(a.refcount(h), u32::MAX - 1);
        assert_eq!(a.live(), 1);
    }
}
