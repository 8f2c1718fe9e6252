//! The referee of a product search (issue: "found, attempts and collisions are judged by
//! `sim_min` from ground truth, not by the robot's own belief").
//!
//! - **Aisle of a product**: for every tag, the corridor in front of its shelf face — as long
//!   as the face, as deep as the free space in front of it (marched along the face's normal to
//!   the next wall, shelf or pillar, at most [`MAX_AISLE_DEPTH_M`]).
//! - **Attempt**: an entry of the robot's centre into the aisle of a product that satisfies a
//!   list item, counted while the item is not yet found. A found item counts at least one
//!   attempt (a product seen from an aisle's end, without entering, was still searched for
//!   once).
//! - **Found**: the robot reported a tag whose product satisfies the item, and the simulator
//!   delivered that tag's sighting to the robot (the tag camera only reports visible tags).
//! - **Collision**: a contact begun with a wall, shelf or pillar, or with a person while the
//!   robot moved faster than [`COLLISION_SPEED_MPS`] toward them. A contact a person begins
//!   with a robot that stands still or moves away is a `person_contact`, counted apart.
//! - **Clearance to people**: the least distance between the robot's footprint (a disc) and a
//!   person's legs, over every physics step.

use crate::sim::Sim;
use crate::world::{World, wrap_angle};
use serde::Serialize;

/// Deepest aisle considered in front of a shelf face (m).
pub const MAX_AISLE_DEPTH_M: f32 = 6.0;
/// A person contact counts as a collision when the robot moves toward them faster than this
/// (m/s).
pub const COLLISION_SPEED_MPS: f32 = 0.05;
/// The robot must leave an aisle by this much before a new entry counts (m): no double
/// counting of a robot that wobbles on the aisle's edge.
pub const EXIT_HYSTERESIS_M: f32 = 0.3;

/// A corridor in front of a shelf face.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AisleRegion {
    /// Centre `[x, y]` (m).
    pub center: [f32; 2],
    /// Direction of the corridor's length (rad).
    pub yaw: f32,
    /// Half length along `yaw`, half depth across (m).
    pub half: [f32; 2],
}

impl AisleRegion {
    fn local(&self, p: [f32; 2]) -> [f32; 2] {
        let (s, c) = self.yaw.sin_cos();
        let d = [p[0] - self.center[0], p[1] - self.center[1]];
        [c * d[0] + s * d[1], -s * d[0] + c * d[1]]
    }

    /// True when `p` lies inside, grown by `margin` on every side.
    #[must_use]
    pub fn contains(&self, p: [f32; 2], margin: f32) -> bool {
        let l = self.local(p);
        l[0].abs() <= self.half[0] + margin && l[1].abs() <= self.half[1] + margin
    }
}

/// One list item as the referee sees it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ItemVerdict {
    /// The item as listed.
    pub name: String,
    /// Products that satisfy it.
    pub products: Vec<String>,
    /// Tags of those products in the world.
    pub tags: Vec<u32>,
    /// Found (per the rules in the module doc).
    pub found: bool,
    /// Attempts (entries into its aisles until found; at least 1 when found).
    pub attempts: u32,
    /// Simulated time of finding, from the start (s).
    pub time_s: Option<f64>,
}

/// What the referee saw.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Verdict {
    /// Per list item.
    pub items: Vec<ItemVerdict>,
    /// Collisions (see the module doc).
    pub collisions: u64,
    /// Contacts with wall, shelf or pillar, of the collisions.
    pub static_collisions: u64,
    /// Contacts people made with a robot at rest or moving away.
    pub person_contacts: u64,
    /// Least clearance between the robot's footprint and a person (m); infinite without people.
    pub min_person_clearance_m: f32,
    /// Distance the robot drove (m).
    pub distance_m: f64,
    /// Reports of a tag that does not satisfy the item it was reported for, or that was
    /// never delivered: the robot's belief contradicting the truth.
    pub false_reports: u64,
}

/// Why a judge cannot be set up.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum JudgeError {
    /// A tag names a shelf the world lacks.
    #[error("tag {tag}: shelf `{shelf}` is not in the world")]
    UnknownShelf {
        /// The tag.
        tag: u32,
        /// The shelf it names.
        shelf: String,
    },
}

/// The referee. Call [`SearchJudge::observe`] after every physics step.
#[derive(Clone, Debug)]
pub struct SearchJudge {
    regions: Vec<AisleRegion>,
    inside: Vec<bool>,
    /// Per item: indices into `regions`.
    item_regions: Vec<Vec<usize>>,
    items: Vec<ItemVerdict>,
    robot_radius: f32,
    static_contact: bool,
    person_contact: Vec<bool>,
    delivered: Vec<u32>,
    last_position: Option<[f32; 2]>,
    verdict: Verdict,
}

impl SearchJudge {
    /// A referee for the list `items` (name, and the product names that satisfy it).
    ///
    /// # Errors
    /// [`JudgeError`] for a tag on a missing shelf.
    pub fn new(
        world: &World,
        items: &[(String, Vec<String>)],
        robot_radius: f32,
    ) -> Result<SearchJudge, JudgeError> {
        let mut regions: Vec<AisleRegion> = Vec::new();
        let mut region_of_face: Vec<(String, crate::world::ShelfFace, usize)> = Vec::new();
        let mut tag_region: Vec<(u32, &str, usize)> = Vec::new();
        for tag in &world.tags {
            let Some(shelf) = world.shelf_by_id(&tag.shelf) else {
                return Err(JudgeError::UnknownShelf {
                    tag: tag.id,
                    shelf: tag.shelf.clone(),
                });
            };
            let known = region_of_face
                .iter()
                .find(|(s, f, _)| *s == tag.shelf && *f == tag.face)
                .map(|(_, _, r)| *r);
            let r = match known {
                Some(r) => r,
                None => {
                    let (c, normal) = shelf.face_point(tag.face, 0.0);
                    let depth = free_depth(world, c, normal);
                    let (s, co) = normal.sin_cos();
                    regions.push(AisleRegion {
                        center: [c[0] + co * depth * 0.5, c[1] + s * depth * 0.5],
                        yaw: wrap_angle(normal + core::f32::consts::FRAC_PI_2),
                        half: [shelf.face_half_length(tag.face), depth * 0.5],
                    });
                    region_of_face.push((tag.shelf.clone(), tag.face, regions.len() - 1));
                    regions.len() - 1
                }
            };
            tag_region.push((tag.id, tag.product.as_str(), r));
        }
        let mut item_regions = Vec::with_capacity(items.len());
        let mut verdicts = Vec::with_capacity(items.len());
        for (name, products) in items {
            let mut rs = Vec::new();
            let mut tags = Vec::new();
            for (id, product, r) in &tag_region {
                if products.iter().any(|p| p == product) {
                    tags.push(*id);
                    if !rs.contains(r) {
                        rs.push(*r);
                    }
                }
            }
            item_regions.push(rs);
            verdicts.push(ItemVerdict {
                name: name.clone(),
                products: products.clone(),
                tags,
                found: false,
                attempts: 0,
                time_s: None,
            });
        }
        Ok(SearchJudge {
            inside: vec![false; regions.len()],
            regions,
            item_regions,
            items: verdicts.clone(),
            robot_radius,
            static_contact: false,
            person_contact: Vec::new(),
            delivered: Vec::new(),
            last_position: None,
            verdict: Verdict {
                items: verdicts,
                collisions: 0,
                static_collisions: 0,
                person_contacts: 0,
                min_person_clearance_m: f32::INFINITY,
                distance_m: 0.0,
                false_reports: 0,
            },
        })
    }

    /// The aisles of the products on the list.
    #[must_use]
    pub fn regions(&self) -> &[AisleRegion] {
        &self.regions
    }

    /// Looks at the simulator after a physics step.
    pub fn observe(&mut self, sim: &Sim, world: &World) {
        let state = sim.robot_state();
        let p = [state.pose.x, state.pose.y];
        if let Some(q) = self.last_position {
            self.verdict.distance_m += f64::from((p[0] - q[0]).hypot(p[1] - q[1]));
        }
        self.last_position = Some(p);
        for (k, region) in self.regions.iter().enumerate() {
            let Some(inside) = self.inside.get_mut(k) else {
                continue;
            };
            if !*inside && region.contains(p, 0.0) {
                *inside = true;
                for (item, rs) in self.items.iter_mut().zip(&self.item_regions) {
                    if !item.found && rs.contains(&k) {
                        item.attempts += 1;
                    }
                }
            } else if *inside && !region.contains(p, EXIT_HYSTERESIS_M) {
                *inside = false;
            }
        }
        let touching = world.obstacle_distance(p) <= self.robot_radius;
        if touching && !self.static_contact {
            self.verdict.collisions += 1;
            self.verdict.static_collisions += 1;
        }
        self.static_contact = touching;
        let people = sim.people();
        self.person_contact.resize(people.len(), false);
        let (hs, hc) = state.pose.theta.sin_cos();
        for (i, person) in people.states().enumerate() {
            let mut clearance = f32::INFINITY;
            let mut toward = false;
            for leg in person.body.legs {
                let d = (leg[0] - p[0]).hypot(leg[1] - p[1]);
                let c = d - person.body.leg_radius - self.robot_radius;
                clearance = clearance.min(c);
                let along = hc * (leg[0] - p[0]) + hs * (leg[1] - p[1]);
                toward |= state.v * along > 0.0 && state.v.abs() > COLLISION_SPEED_MPS;
            }
            self.verdict.min_person_clearance_m =
                self.verdict.min_person_clearance_m.min(clearance);
            let Some(was) = self.person_contact.get_mut(i) else {
                continue;
            };
            let now = clearance <= 0.0;
            if now && !*was {
                if toward {
                    self.verdict.collisions += 1;
                } else {
                    self.verdict.person_contacts += 1;
                }
            }
            *was = now;
        }
    }

    /// Records that the simulator delivered a sighting of `tag` to the robot.
    pub fn tag_delivered(&mut self, tag: u32) {
        if !self.delivered.contains(&tag) {
            self.delivered.push(tag);
        }
    }

    /// The robot reports item `item` found by `tag` at `time_s`. Returns whether the truth
    /// agrees (the tag satisfies the item and was delivered); a disagreement is counted.
    pub fn report_found(&mut self, item: usize, tag: u32, time_s: f64) -> bool {
        let delivered = self.delivered.contains(&tag);
        let Some(v) = self.items.get_mut(item) else {
            self.verdict.false_reports += 1;
            return false;
        };
        if !(delivered && v.tags.contains(&tag)) {
            self.verdict.false_reports += 1;
            return false;
        }
        if !v.found {
            v.found = true;
            v.attempts = v.attempts.max(1);
            v.time_s = Some(time_s);
        }
        true
    }

    /// The verdict so far.
    #[must_use]
    pub fn verdict(&self) -> Verdict {
        Verdict {
            items: self.items.clone(),
            ..self.verdict.clone()
        }
    }
}

/// Free distance in front of a face point along `normal`, to the next obstacle (m): the depth
/// of the aisle in front of a shelf face, marched in 5 cm steps (also what a world change
/// keeps truthful, `world_change`).
pub(crate) fn free_depth(world: &World, c: [f32; 2], normal: f32) -> f32 {
    let (s, co) = normal.sin_cos();
    let step = 0.05;
    let mut d = 0.1f32;
    // Bounded: at most MAX_AISLE_DEPTH_M / step iterations.
    while d < MAX_AISLE_DEPTH_M {
        let q = [c[0] + co * d, c[1] + s * d];
        if world.obstacle_distance(q) < 0.02 || !world.in_bounds(q) {
            return (d - step).max(0.1);
        }
        d += step;
    }
    MAX_AISLE_DEPTH_M
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::builtin_worlds;

    #[test]
    fn store_like_aisles_are_the_corridors_in_front_of_tagged_faces() {
        let world = builtin_worlds::load("store-like").unwrap();
        let tea: Vec<String> = world
            .tags
            .iter()
            .filter(|t| t.product.contains("tea"))
            .map(|t| t.product.clone())
            .collect();
        let judge = SearchJudge::new(&world, &[("tea".into(), tea)], 0.22).unwrap();
        let v = judge.verdict();
        assert!(!v.items[0].tags.is_empty());
        // Every tea region is 1.8 m deep (an aisle of the store-like world) and 6.6 m long.
        for &r in &judge.item_regions[0] {
            let region = judge.regions[r];
            assert!((region.half[1] * 2.0 - 1.8).abs() < 0.1, "{region:?}");
            assert!((region.half[0] * 2.0 - 6.6).abs() < 0.01, "{region:?}");
        }
    }
}
