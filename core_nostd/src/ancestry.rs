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
    use proptest::prelude::*;
    use std::collections::BTreeSet;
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

    /// One step of a filter's use of the store. Indices pick a holder (a particle) modulo the
    /// number of holders; `Stale` names a slot that the model says holds no live node.
    #[derive(Clone, Copy, Debug)]
    enum Op {
        /// A new lineage (initialisation, or a particle whose past is not kept).
        Root(Pose2),
        /// The holder's particle moves on: its leaf becomes the parent of a new node.
        Extend(usize, Pose2),
        /// Resampling copies the holder's particle.
        Retain(usize),
        /// Resampling drops the holder's particle.
        Release(usize),
        /// A handle to a slot that holds no live node, used for each entry point.
        Stale(u32),
    }

    /// Any bits at all: the store keeps poses, it does not interpret them.
    fn raw_pose() -> impl Strategy<Value = Pose2> {
        let f = prop_oneof![
            3 => -100.0f32..100.0,
            1 => proptest::num::f32::ANY,
        ];
        (f.clone(), f.clone(), f).prop_map(|(x, y, theta)| Pose2 { x, y, theta })
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            1 => raw_pose().prop_map(Op::Root),
            4 => (any::<usize>(), raw_pose()).prop_map(|(i, p)| Op::Extend(i, p)),
            2 => any::<usize>().prop_map(Op::Retain),
            2 => any::<usize>().prop_map(Op::Release),
            1 => (0u32..40).prop_map(Op::Stale),
        ]
    }

    /// What a particle holds in the model: its leaf and the whole lineage, newest first, as
    /// (node, update, pose bits).
    #[derive(Clone, Debug)]
    struct Holder {
        leaf: NodeId,
        path: Vec<(NodeId, u32, [u32; 3])>,
    }

    fn bits(p: Pose2) -> [u32; 3] {
        [p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()]
    }

    /// The nodes reachable from the holders: exactly the ones that must be live.
    fn reachable(holders: &[Holder]) -> BTreeSet<u32> {
        holders
            .iter()
            .flat_map(|h| h.path.iter().map(|&(n, _, _)| n.0))
            .collect()
    }

    /// A lineage as a walk reports it: (update, pose bits), newest first.
    type Walk = Vec<(u32, [u32; 3])>;

    /// Everything observable about the store, to show an operation changed nothing.
    fn snapshot(a: &Ancestry<'_>, holders: &[Holder]) -> (usize, usize, Vec<Walk>) {
        let walks = holders
            .iter()
            .map(|h| {
                let mut w = Vec::new();
                a.walk(h.leaf, |u, p| w.push((u, bits(p))));
                w
            })
            .collect();
        (a.live(), a.peak_live(), walks)
    }

    proptest! {
        /// Model-based: any sequence of pushes, retains and releases (including pushes into a
        /// full store and calls with stale handles) keeps the Invariant (`is_valid`), keeps
        /// exactly the nodes some particle can reach live (`live ≤ capacity`, `peak_live`
        /// tracking the maximum), walks every lineage through exactly its pushed poses newest
        /// first, and releasing every holder frees every node.
        #[test]
        fn any_use_keeps_the_tree_exact(
            capacity in 1usize..24,
            ops in proptest::collection::vec(op(), 1..120),
        ) {
            let mut nodes = vec![AncestryNode::default(); capacity];
            let mut free = vec![0u32; capacity];
            let mut a = Ancestry::new(&mut nodes, &mut free).unwrap();
            let mut holders: Vec<Holder> = Vec::new();
            let mut peak = 0usize;
            for (step, &op) in ops.iter().enumerate() {
                let update = u32::try_from(step).unwrap();
                match op {
                    Op::Root(pose) => {
                        let before = snapshot(&a, &holders);
                        match a.push(None, pose, update) {
                            Ok(id) => holders.push(Holder {
                                leaf: id,
                                path: vec![(id, update, bits(pose))],
                            }),
                            Err(e) => {
                                prop_assert_eq!(e, AncestryError::Full { capacity });
                                prop_assert_eq!(a.live(), capacity);
                                prop_assert_eq!(snapshot(&a, &holders), before);
                            }
                        }
                    }
                    Op::Extend(i, pose) => {
                        if holders.is_empty() {
                            continue;
                        }
                        let i = i % holders.len();
                        let before = snapshot(&a, &holders);
                        match a.push(Some(holders[i].leaf), pose, update) {
                            Ok(id) => {
                                let h = &mut holders[i];
                                h.path.insert(0, (id, update, bits(pose)));
                                h.leaf = id;
                            }
                            Err(e) => {
                                prop_assert_eq!(e, AncestryError::Full { capacity });
                                prop_assert_eq!(a.live(), capacity);
                                prop_assert_eq!(snapshot(&a, &holders), before);
                            }
                        }
                    }
                    Op::Retain(i) => {
                        if holders.is_empty() {
                            continue;
                        }
                        let h = holders[i % holders.len()].clone();
                        a.retain(h.leaf).unwrap();
                        holders.push(h);
                    }
                    Op::Release(i) => {
                        if holders.is_empty() {
                            continue;
                        }
                        let h = holders.swap_remove(i % holders.len());
                        a.release(h.leaf).unwrap();
                    }
                    Op::Stale(slot) => {
                        if reachable(&holders).contains(&slot) {
                            continue;
                        }
                        let before = snapshot(&a, &holders);
                        let id = NodeId(slot);
                        prop_assert_eq!(a.retain(id), Err(AncestryError::Dangling));
                        prop_assert_eq!(a.release(id), Err(AncestryError::Dangling));
                        prop_assert_eq!(
                            a.push(Some(id), Pose2::IDENTITY, update),
                            Err(AncestryError::Dangling)
                        );
                        prop_assert_eq!(a.walk(id, |_, _| {}), 0);
                        prop_assert_eq!(snapshot(&a, &holders), before);
                    }
                }
                prop_assert!(a.is_valid(), "after {:?}", op);
                let live = reachable(&holders).len();
                prop_assert_eq!(a.live(), live, "after {:?}", op);
                prop_assert!(a.live() <= a.capacity());
                peak = peak.max(live);
                prop_assert_eq!(a.peak_live(), peak);
                for h in &holders {
                    let mut seen = Vec::new();
                    let n = a.walk(h.leaf, |u, p| seen.push((u, bits(p))));
                    let want: Walk = h.path.iter().map(|&(_, u, p)| (u, p)).collect();
                    prop_assert_eq!(n, want.len());
                    prop_assert_eq!(seen, want);
                }
            }
            for h in holders.drain(..) {
                a.release(h.leaf).unwrap();
            }
            prop_assert_eq!(a.live(), 0);
            prop_assert!(a.is_valid());
        }

        /// Storage is accepted exactly when the two slices have one length (the `u32::MAX`
        /// bound is beyond what a test can allocate), and a new store is empty and valid.
        #[test]
        fn storage_is_accepted_iff_lengths_match(n in 0usize..40, m in 0usize..40) {
            let mut nodes = vec![AncestryNode::default(); n];
            let mut free = vec![0u32; m];
            match Ancestry::new(&mut nodes, &mut free) {
                Ok(a) => {
                    prop_assert_eq!(n, m);
                    prop_assert!(a.is_valid());
                    prop_assert_eq!((a.live(), a.capacity()), (0, n));
                }
                Err(e) => {
                    prop_assert_ne!(n, m);
                    prop_assert_eq!(e, AncestryError::BadStorage);
                }
            }
        }
    }
}
