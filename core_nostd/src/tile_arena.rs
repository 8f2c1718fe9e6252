//! Copy-on-write map tiles shared between particles (the memory side of the RBPF of §3.4).
//!
//! Every particle of a Rao-Blackwellized filter carries its own occupancy grid, but after
//! resampling most of two siblings' maps are identical. As GMapping shares map patches between
//! particles, our grids are tables of handles into one caller-provided arena of reference-counted
//! tiles: resampling copies handles, and a tile is copied only when a particle writes to a tile it
//! shares. The arena never allocates: its storage is three slices the caller provides.

/// log₂ of the tile side in cells.
pub const TILE_SHIFT: u32 = 5;
/// Tile side in cells (32).
pub const TILE_SIDE: usize = 1 << TILE_SHIFT;
/// Cells per tile (1024).
pub const TILE_CELLS: usize = TILE_SIDE * TILE_SIDE;
/// Mask of the in-tile part of a cell coordinate.
pub const TILE_MASK: u32 = (1 << TILE_SHIFT) - 1;

/// One square patch of an occupancy grid: `TILE_SIDE × TILE_SIDE` log-odds cells, row-major.
/// Cell value 0 is "unknown" (probability ½). A plain array, so a zero-filled buffer of tiles
/// can come from lazily mapped zero pages.
pub type Tile = [i8; TILE_CELLS];

/// A tile whose every cell is unknown.
pub const UNKNOWN_TILE: Tile = [0; TILE_CELLS];

/// Handle to a tile of a [`TileArena`]. [`TileRef::NONE`] stands for an all-unknown tile that
/// has no storage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Hash)]
pub struct TileRef(u32);

impl TileRef {
    /// The all-unknown tile, stored nowhere.
    pub const NONE: TileRef = TileRef(0);

    /// True for [`TileRef::NONE`].
    #[must_use]
    pub fn is_none(self) -> bool {
        self.0 == 0
    }

    fn index(self) -> Option<usize> {
        self.0.checked_sub(1).map(|i| i as usize)
    }

    fn from_index(i: usize) -> Option<TileRef> {
        u32::try_from(i)
            .ok()
            .and_then(|i| i.checked_add(1))
            .map(TileRef)
    }
}

/// Errors of the tile arena.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArenaError {
    /// Every tile is in use: the map needs more than `capacity` tiles.
    Full {
        /// Tiles the arena holds.
        capacity: usize,
    },
    /// The three storage slices differ in length, or exceed `u32::MAX − 1` entries.
    BadStorage,
    /// A handle that does not name a live tile.
    DanglingRef,
    /// A reference count would exceed `u32::MAX`.
    RefcountOverflow,
}

/// A fixed pool of reference-counted tiles in caller-provided storage.
///
/// Invariant: the tiles `[0, bump)` have been handed out; each of them is either live
/// (reference count ≥ 1) or on the free list (count 0), never both; `live + free_len = bump`;
/// tiles at `bump` and beyond have never been touched. Checked by [`TileArena::is_valid`].
#[derive(Debug)]
pub struct TileArena<'a> {
    tiles: &'a mut [Tile],
    refs: &'a mut [u32],
    free: &'a mut [u32],
    free_len: usize,
    bump: usize,
    live: usize,
    peak_live: usize,
}

impl<'a> TileArena<'a> {
    /// An empty arena over the given storage. The contents of the slices are ignored: a tile is
    /// initialised when it is handed out, so zero-filled lazily-mapped memory stays untouched
    /// until it is needed.
    pub fn new(
        tiles: &'a mut [Tile],
        refs: &'a mut [u32],
        free: &'a mut [u32],
    ) -> Result<Self, ArenaError> {
        if tiles.len() != refs.len()
            || tiles.len() != free.len()
            || tiles.len() >= u32::MAX as usize
        {
            return Err(ArenaError::BadStorage);
        }
        Ok(TileArena {
            tiles,
            refs,
            free,
            free_len: 0,
            bump: 0,
            live: 0,
            peak_live: 0,
        })
    }

    /// Number of tiles the arena can hold.
    #[must_use]
    pub fn capacity(&self) -> usize {
        self.tiles.len()
    }

    /// Tiles currently referenced.
    #[must_use]
    pub fn live(&self) -> usize {
        self.live
    }

    /// Largest number of tiles referenced at once.
    #[must_use]
    pub fn peak_live(&self) -> usize {
        self.peak_live
    }

    /// Reference count of a handle (0 for `NONE` or a free tile).
    #[must_use]
    pub fn refcount(&self, r: TileRef) -> u32 {
        r.index()
            .and_then(|i| self.refs.get(i))
            .copied()
            .unwrap_or(0)
    }

    /// Read access to a live tile; `None` for [`TileRef::NONE`] or a dangling handle.
    #[must_use]
    pub fn tile(&self, r: TileRef) -> Option<&Tile> {
        let i = r.index()?;
        if self.refs.get(i).copied().unwrap_or(0) == 0 {
            return None;
        }
        self.tiles.get(i)
    }

    /// Read access to the storage of a handle without checking its reference count: for the
    /// handles of a grid's table, which the filter keeps live (the hot path of map reads).
    /// `None` for [`TileRef::NONE`] or an index past the end.
    #[inline]
    #[must_use]
    pub fn tile_data(&self, r: TileRef) -> Option<&Tile> {
        self.tiles.get(r.index()?)
    }

    fn take_slot(&mut self) -> Result<usize, ArenaError> {
        let slot = if let Some(top) = self.free_len.checked_sub(1) {
            let s = self.free.get(top).copied().ok_or(ArenaError::BadStorage)? as usize;
            self.free_len = top;
            s
        } else if self.bump < self.tiles.len() {
            let s = self.bump;
            self.bump = self.bump.saturating_add(1);
            s
        } else {
            return Err(ArenaError::Full {
                capacity: self.tiles.len(),
            });
        };
        let rc = self.refs.get_mut(slot).ok_or(ArenaError::BadStorage)?;
        *rc = 1;
        self.live = self.live.saturating_add(1);
        if self.live > self.peak_live {
            self.peak_live = self.live;
        }
        Ok(slot)
    }

    /// Hands out a tile initialised as a copy of `src` (or all-unknown when `src` is `NONE`),
    /// with reference count 1.
    pub fn alloc_copy_of(&mut self, src: TileRef) -> Result<TileRef, ArenaError> {
        let content = match src.index() {
            None => UNKNOWN_TILE,
            Some(i) => {
                if self.refs.get(i).copied().unwrap_or(0) == 0 {
                    return Err(ArenaError::DanglingRef);
                }
                *self.tiles.get(i).ok_or(ArenaError::DanglingRef)?
            }
        };
        let slot = self.take_slot()?;
        let dst = self.tiles.get_mut(slot).ok_or(ArenaError::BadStorage)?;
        *dst = content;
        TileRef::from_index(slot).ok_or(ArenaError::BadStorage)
    }

    /// Adds one reference to a live tile (no-op for `NONE`).
    pub fn retain(&mut self, r: TileRef) -> Result<(), ArenaError> {
        let Some(i) = r.index() else { return Ok(()) };
        let rc = self.refs.get_mut(i).ok_or(ArenaError::DanglingRef)?;
        if *rc == 0 {
            return Err(ArenaError::DanglingRef);
        }
        *rc = rc.checked_add(1).ok_or(ArenaError::RefcountOverflow)?;
        Ok(())
    }

    /// Drops one reference; the tile returns to the free list when none remain (no-op for
    /// `NONE`).
    pub fn release(&mut self, r: TileRef) -> Result<(), ArenaError> {
        let Some(i) = r.index() else { return Ok(()) };
        let rc = self.refs.get_mut(i).ok_or(ArenaError::DanglingRef)?;
        if *rc == 0 {
            return Err(ArenaError::DanglingRef);
        }
        *rc = rc.saturating_sub(1);
        if *rc == 0 {
            let slot = u32::try_from(i).map_err(|_| ArenaError::BadStorage)?;
            let top = self
                .free
                .get_mut(self.free_len)
                .ok_or(ArenaError::BadStorage)?;
            *top = slot;
            self.free_len = self.free_len.saturating_add(1);
            self.live = self.live.saturating_sub(1);
        }
        Ok(())
    }

    /// Makes `*slot` a tile that only its holder references, copying a shared tile or
    /// materialising an unknown one, and returns its storage index for writing.
    pub fn make_unique(&mut self, slot: &mut TileRef) -> Result<usize, ArenaError> {
        let current = *slot;
        if let Some(i) = current.index() {
            match self.refs.get(i).copied() {
                Some(1) => return Ok(i),
                Some(0) | None => return Err(ArenaError::DanglingRef),
                Some(_) => {}
            }
        }
        let fresh = self.alloc_copy_of(current)?;
        self.release(current)?;
        *slot = fresh;
        fresh.index().ok_or(ArenaError::BadStorage)
    }

    /// Write access to the tile at a storage index returned by [`TileArena::make_unique`].
    pub fn cells_mut(&mut self, index: usize) -> Option<&mut [i8; TILE_CELLS]> {
        self.tiles.get_mut(index)
    }

    /// True when the type's invariant holds (O(bump)).
    #[must_use]
    pub fn is_valid(&self) -> bool {
        if self.bump > self.tiles.len() || self.free_len > self.bump {
            return false;
        }
        let mut live = 0usize;
        let mut zero = 0usize;
        for rc in self.refs.iter().take(self.bump) {
            if *rc == 0 {
                zero = zero.saturating_add(1);
            } else {
                live = live.saturating_add(1);
            }
        }
        let free_ok = self
            .free
            .iter()
            .take(self.free_len)
            .all(|&s| (s as usize) < self.bump && self.refs.get(s as usize) == Some(&0));
        free_ok && live == self.live && zero == self.free_len && live <= self.peak_live
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn full_and_empty() {
        let mut t = vec![UNKNOWN_TILE; 2];
        let mut r = vec![0u32; 2];
        let mut f = vec![0u32; 2];
        let mut a = TileArena::new(&mut t, &mut r, &mut f).unwrap();
        let x = a.alloc_copy_of(TileRef::NONE).unwrap();
        let y = a.alloc_copy_of(x).unwrap();
        assert_eq!(
            a.alloc_copy_of(TileRef::NONE),
            Err(ArenaError::Full { capacity: 2 })
        );
        a.release(x).unwrap();
        assert_eq!(a.release(x), Err(ArenaError::DanglingRef));
        let z = a.alloc_copy_of(y).unwrap();
        assert_eq!(z, x, "a freed tile is reused");
        assert!(a.is_valid());
        assert_eq!(a.live(), 2);
    }

    #[test]
    fn copy_on_write() {
        let mut t = vec![UNKNOWN_TILE; 4];
        let mut r = vec![0u32; 4];
        let mut f = vec![0u32; 4];
        let mut a = TileArena::new(&mut t, &mut r, &mut f).unwrap();
        let mut h1 = TileRef::NONE;
        let i = a.make_unique(&mut h1).unwrap();
        a.cells_mut(i).unwrap()[5] = 7;
        let mut h2 = h1;
        a.retain(h2).unwrap();
        let j = a.make_unique(&mut h2).unwrap();
        assert_ne!(h1, h2);
        a.cells_mut(j).unwrap()[5] = 9;
        assert_eq!(a.tile(h1).unwrap()[5], 7);
        assert_eq!(a.tile(h2).unwrap()[5], 9);
        assert!(a.is_valid());
    }

    proptest! {
        /// Any sequence of operations keeps the arena's invariant, never panics, and
        /// reports `Full` only when every tile is live.
        #[test]
        fn arena_invariant_under_any_ops(ops in proptest::collection::vec((0u8..4, 0usize..16), 0..200)) {
            let cap = 8;
            let mut t = vec![UNKNOWN_TILE; cap];
            let mut r = vec![0u32; cap];
            let mut f = vec![0u32; cap];
            let mut a = TileArena::new(&mut t, &mut r, &mut f).unwrap();
            let mut held: Vec<TileRef> = Vec::new();
            for (op, k) in ops {
                match op {
                    0 => match a.alloc_copy_of(TileRef::NONE) {
                        Ok(h) => held.push(h),
                        Err(e) => { prop_assert_eq!(e, ArenaError::Full { capacity: cap }); prop_assert_eq!(a.live(), cap); }
                    },
                    1 if !held.is_empty() => { let h = held[k % held.len()]; a.retain(h).unwrap(); held.push(h); }
                    2 if !held.is_empty() => { let h = held.swap_remove(k % held.len()); a.release(h).unwrap(); }
                    3 if !held.is_empty() => {
                        let idx = k % held.len();
                        let mut h = held[idx];
                        if a.make_unique(&mut h).is_ok() { held[idx] = h; prop_assert_eq!(a.refcount(h), 1); }
                    }
                    _ => {}
                }
                prop_assert!(a.is_valid());
                let distinct: std::collections::BTreeSet<_> = held.iter().map(|h| h.0).collect();
                prop_assert_eq!(distinct.len(), a.live());
            }
        }
    }
}
