//! Every particle's trajectory `x_{1:t}^{(i)}` (Eq. 2 is a distribution over whole paths): a
//! bounded, shared ancestry tree. Each filter update appends one node per particle; siblings
//! after resampling share their common past; a lineage that dies is freed. The final best
//! particle's whole path can then be written, as GMapping does.

use crate::geometry::Pose2;

/// Handle to a node of the ancestry tree.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Hash)]
pub struct NodeId(u32);

const NO_PARENT: u32 = u32::MAX;

/// One pose of one lineage.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct AncestryNode {
    /// The particle's pose after the update.
    pub pose: Pose2,
    /// The filter update that produced it (0 = initialisation).
    pub update: u32,
    parent: u32,
    refs: u32,
}

/// Errors of the ancestry store.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AncestryError {
    /// Every node is in use: the store needs more than `capacity` nodes.
    Full {
        /// Nodes the store holds.
        capacity: usize,
    },
    /// Storage slices differ in length or exceed `u32::MAX − 1` entries.
    BadStorage,
    /// A handle that names no live node.
    Dangling,
}

/// Reference-counted tree of poses in caller-provided storage.
///
/// Invariant: nodes `[0, bump)` are live (references ≥ 1: one per particle holding it as its
/// leaf plus one per child) or free (0 references, on the free list), `live + free_len = bump`;
/// a live node's parent is live or absent. Checked by [`Ancestry::is_valid`].
#[derive(Debug)]
pub struct Ancestry<'a> {
    nodes: &'a mut [AncestryNode],
    free: &'a mut [u32],
    free_len: usize,
    bump: usize,
    live: usize,
    peak_live: usize,
}

impl<'a> Ancestry<'a> {
    /// An empty store over caller-provided storage.
    pub fn new(nodes: &'a mut [AncestryNode], free: &'a mut [u32]) -> Result<Self, AncestryError> {
        if nodes.len() != free.len() || nodes.len() >= NO_PARENT as usize {
            return Err(AncestryError::BadStorage);
        }
        Ok(Ancestry {
            nodes,
            free,
            free_len: 0,
            bump: 0,
            live: 0,
            peak_live: 0,
        })
    }

    /// Nodes the store can hold.
    #[must_use]
    pub fn capacity(&self) -> usize {
        self.nodes.len()
    }

    /// Nodes in use.
    #[must_use]
    pub fn live(&self) -> usize {
        self.live
    }

    /// Largest number of nodes in use at once.
    #[must_use]
    pub fn peak_live(&self) -> usize {
        self.peak_live
    }

    fn node(&self, id: NodeId) -> Option<&AncestryNode> {
        self.nodes.get(id.0 as usize).filter(|n| n.refs > 0)
    }

    /// Appends a node holding `pose` as the child of `parent` and returns it with one
    /// reference (its holder's). The holder's reference to `parent` passes to the child's link,
    /// so `parent`'s count does not change.
    pub fn push(
        &mut self,
        parent: Option<NodeId>,
        pose: Pose2,
        update: u32,
    ) -> Result<NodeId, AncestryError> {
        if let Some(p) = parent
            && self.node(p).is_none()
        {
            return Err(AncestryError::Dangling);
        }
        let slot = if let Some(top) = self.free_len.checked_sub(1) {
            let s = *self.free.get(top).ok_or(AncestryError::BadStorage)?;
            self.free_len = top;
            s as usize
        } else if self.bump < self.nodes.len() {
            let s = self.bump;
            self.bump = self.bump.saturating_add(1);
            s
        } else {
            return Err(AncestryError::Full {
                capacity: self.nodes.len(),
            });
        };
        let node = self.nodes.get_mut(slot).ok_or(AncestryError::BadStorage)?;
        *node = AncestryNode {
            pose,
            update,
            parent: parent.map_or(NO_PARENT, |p| p.0),
            refs: 1,
        };
        self.live = self.live.saturating_add(1);
        self.peak_live = self.peak_live.max(self.live);
        u32::try_from(slot)
            .map(NodeId)
            .map_err(|_| AncestryError::BadStorage)
    }

    /// Adds a reference (a second particle now holds this leaf).
    pub fn retain(&mut self, id: NodeId) -> Result<(), AncestryError> {
        let n = self
            .nodes
            .get_mut(id.0 as usize)
            .filter(|n| n.refs > 0)
            .ok_or(AncestryError::Dangling)?;
        n.refs = n.refs.checked_add(1).ok_or(AncestryError::BadStorage)?;
        Ok(())
    }

    /// Drops a reference; a node left with none is freed, and its reference to its parent
    /// dropped in turn (at most `capacity` steps).
    pub fn release(&mut self, id: NodeId) -> Result<(), AncestryError> {
        let mut cur = id.0;
        for _ in 0..self.nodes.len() {
            let n = self
                .nodes
                .get_mut(cur as usize)
                .filter(|n| n.refs > 0)
                .ok_or(AncestryError::Dangling)?;
            n.refs = n.refs.saturating_sub(1);
            if n.refs > 0 {
                return Ok(());
            }
            let parent = n.parent;
            let top = self
                .free
                .get_mut(self.free_len)
                .ok_or(AncestryError::BadStorage)?;
            *top = cur;
            self.free_len = self.free_len.saturating_add(1);
            self.live = self.live.saturating_sub(1);
            if parent == NO_PARENT {
                return Ok(());
            }
            cur = parent;
        }
        Ok(())
    }

    /// Calls `visit(update, pose)` for every node from `leaf` back to the root (newest first).
    /// Returns the number of nodes visited.
    pub fn walk(&self, leaf: NodeId, mut visit: impl FnMut(u32, Pose2)) -> usize {
        let mut cur = leaf.0;
        let mut count = 0usize;
        for _ in 0..self.nodes.len() {
            let Some(n) = self.node(NodeId(cur)) else {
                break;
            };
            visit(n.update, n.pose);
            count = count.saturating_add(1);
            if n.parent == NO_PARENT {
                break;
            }
            cur = n.parent;
        }
        count
    }

    /// True when the type's invariant holds (O(bump)).
    #[must_use]
    pub fn is_valid(&self) -> bool {
        if self.bump > self.nodes.len() || self.free_len > self.bump {
            return false;
        }
        let live_nodes = self.nodes.get(..self.bump).unwrap_or(&[]);
        let live = live_nodes.iter().filter(|n| n.refs > 0).count();
        let parents_live = live_nodes.iter().filter(|n| n.refs > 0).all(|n| {
            n.parent == NO_PARENT
                || self
                    .nodes
                    .get(n.parent as usize)
                    .is_some_and(|p| p.refs > 0)
        });
        let free_ok = self
            .free
            .iter()
            .take(self.free_len)
            .all(|&s| self.nodes.get(s as usize).is_some_and(|n| n.refs == 0));
        live == self.live
            && live.saturating_add(self.free_len) == self.bump
            && parents_live
            && free_ok
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn shared_past_and_freed_lineages() {
        let mut nodes = vec![AncestryNode::default(); 16];
        let mut free = vec![0u32; 16];
        let mut a = Ancestry::new(&mut nodes, &mut free).unwrap();
        let root = a.push(None, Pose2::IDENTITY, 0).unwrap();
        a.retain(root).unwrap(); // two particles hold the root
        let x = a.push(Some(root), Pose2::new(1.0, 0.0, 0.0), 1).unwrap();
        let y = a.push(Some(root), Pose2::new(0.0, 1.0, 0.0), 1).unwrap();
        assert_eq!(a.live(), 3);
        let mut path = Vec::new();
        a.walk(x, |u, p| path.push((u, p.x)));
        assert_eq!(path, vec![(1, 1.0), (0, 0.0)]);
        // Lineage y dies: only its own node is freed.
        a.release(y).unwrap();
        assert_eq!(a.live(), 2);
        a.release(x).unwrap();
        assert_eq!(a.live(), 0);
        assert!(a.is_valid());
        assert_eq!(a.release(x), Err(AncestryError::Dangling));
    }

    #[test]
    fn full_store_is_an_error() {
        let mut nodes = vec![AncestryNode::default(); 2];
        let mut free = vec![0u32; 2];
        let mut a = Ancestry::new(&mut nodes, &mut free).unwrap();
        let r = a.push(None, Pose2::IDENTITY, 0).unwrap();
        let c = a.push(Some(r), Pose2::IDENTITY, 1).unwrap();
        assert_eq!(
            a.push(Some(c), Pose2::IDENTITY, 2),
            Err(AncestryError::Full { capacity: 2 })
        );
        assert!(a.is_valid());
    }
}
