//! The second visit (issue 8): a saved context map says where strings and products were; this
//! visit's sightings confirm or contradict it, and the updated map is written at the end.
//!
//! **Landmarks that should be read and are not** are weakened, then removed. The test needs no
//! camera model: a landmark's *place* is known to have been looked at when other strings are
//! read there (within [`RevisitParams::place_radius_m`] of its mean), from the side it was
//! read from before (within [`RevisitParams::facing_tolerance_rad`] of its `seen_from`). A sign
//! whose strings were repainted or swapped with another aisle's shows its new strings at the
//! old place, from the old side, and never the old ones. After
//! [`RevisitParams::weaken_after`] camera frames of such evidence without a sighting of the
//! landmark's own string, its covariance is multiplied by [`RevisitParams::weaken_factor`];
//! after [`RevisitParams::remove_after`] frames it is removed from every particle. One
//! sighting of its string at its place clears it for the rest of the visit. New strings
//! become landmarks by the filter's own Eq. (11).
//!
//! A landmark still weakened when the visit ends is left out of the updated map. The two
//! thresholds serve different ends: `remove_after` guards the filter, which localizes on the
//! landmark for the rest of this visit; the saved map only decides what the next visit
//! expects and which aisles it goes to. For that, `weaken_after` frames of its place read
//! without it is evidence enough, and the costs are unequal: a string wrongly dropped is read
//! again and re-added on the next pass (Eq. 11), while a stale one kept sends the next visit
//! to the wrong aisle and is never revisited by a robot that trusts it.
//!
//! **Products whose remembered place turns out wrong** are forgotten: the robot was near the
//! tag's remembered position, on the side it was seen from, for
//! [`RevisitParams::product_check_s`] without the tag camera seeing it there; or a sign over
//! its aisle that named it was weakened or removed (the mission loop decides which aisle and which products
//! a removed string named, [`VisitMemory::forget_products`]). The item is then searched for as
//! on a first visit.
//!
//! What this cannot see: a sign removed with nothing read at its place (no evidence either
//! way, so its strings stay), and clutter whose strings are read from much farther than the
//! landmark's (the landmark's place is then "looked at" from beyond its own legibility; the
//! thresholds in frames, not sightings, keep a passing glance from removing it).

use crate::context_map_file::{SavedAisle, SavedLandmark, SavedMap, SavedProduct};
use crate::filter_worker::{LandmarkRevision, SavedGrid};
use crate::search::mission_loop::AisleReport;
use contextslam_core::Pose2;

/// The thresholds of the second visit. One set serves every store.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RevisitParams {
    /// A sighting this close to a landmark's mean is at its place (m).
    pub place_radius_m: f32,
    /// A sighting counts for a landmark's place when read from within this angle of the side
    /// the landmark was read from (rad).
    pub facing_tolerance_rad: f32,
    /// Camera frames that looked at a landmark's place without reading it, before it is
    /// weakened.
    pub weaken_after: u32,
    /// … and before it is removed.
    pub remove_after: u32,
    /// Covariance factor of a weakened landmark.
    pub weaken_factor: f32,
    /// A remembered product is checked while the robot is this close to it (m).
    pub product_check_radius_m: f32,
    /// … for this long without seeing its tag, then forgotten (s).
    pub product_check_s: f64,
}

impl Default for RevisitParams {
    fn default() -> Self {
        RevisitParams {
            place_radius_m: 1.0,
            facing_tolerance_rad: 1.2,
            weaken_after: 4,
            remove_after: 10,
            weaken_factor: 4.0,
            // The tag cameras' range (config/sim.toml: 1.5 m): a tag nearer than that, on
            // the side it was seen from, is in view.
            product_check_radius_m: 1.5,
            // The tag cameras run at 5 Hz: a tag in view is seen within a frame or two.
            product_check_s: 1.5,
        }
    }
}

/// What became of a saved landmark.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LandmarkVerdict {
    /// No evidence against it (read again, or its place not looked at).
    Kept,
    /// Read again at its place this visit.
    Confirmed,
    /// Its place was looked at without reading it: less trusted.
    Weakened,
    /// Its place was looked at long enough without reading it: gone.
    Removed,
}

/// What became of a remembered product.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ProductVerdict {
    /// Not checked this visit.
    Remembered,
    /// Its tag was seen again (perhaps elsewhere: the position follows).
    Confirmed,
    /// The robot looked where it was and it was not there.
    Forgotten,
}

#[derive(Clone, Debug)]
struct LandmarkCheck {
    saved: SavedLandmark,
    /// Frames that looked at its place without reading it.
    missed_frames: u32,
    last_frame: Option<i64>,
    verdict: LandmarkVerdict,
}

#[derive(Clone, Debug)]
struct ProductCheck {
    saved: SavedProduct,
    near_s: f64,
    verdict: ProductVerdict,
}

/// One string read this visit.
#[derive(Clone, Debug)]
struct Sighting {
    text: String,
    at: [f32; 2],
    from: [f32; 2],
}

/// A product tag found this visit: where and from where.
#[derive(Clone, Debug)]
struct Find {
    tag: u32,
    product: String,
    at: [f32; 2],
    from: [f32; 2],
}

/// The visit's memory: the saved map's landmarks and products under test, and what this visit
/// read and found.
#[derive(Clone, Debug, Default)]
pub struct VisitMemory {
    params: RevisitParams,
    landmarks: Vec<LandmarkCheck>,
    products: Vec<ProductCheck>,
    sightings: Vec<Sighting>,
    finds: Vec<Find>,
    visits_before: u32,
}

fn distance(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The direction from `of` toward `toward` (rad).
fn direction(of: [f32; 2], toward: [f32; 2]) -> f32 {
    (toward[1] - of[1]).atan2(toward[0] - of[0])
}

fn angle_between(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(std::f32::consts::TAU);
    d.min(std::f32::consts::TAU - d)
}

/// The circular mean of the directions from `of` toward each point; `None` for none.
fn mean_direction(of: [f32; 2], points: impl Iterator<Item = [f32; 2]>) -> Option<f32> {
    let (mut s, mut c, mut n) = (0.0f32, 0.0f32, 0usize);
    for p in points {
        let a = direction(of, p);
        s += a.sin();
        c += a.cos();
        n += 1;
    }
    (n > 0 && (s != 0.0 || c != 0.0)).then(|| s.atan2(c))
}

impl VisitMemory {
    /// The memory of a visit that starts from `prior` (or blind).
    #[must_use]
    pub fn new(prior: Option<&SavedMap>, params: RevisitParams) -> VisitMemory {
        let Some(prior) = prior else {
            return VisitMemory {
                params,
                ..VisitMemory::default()
            };
        };
        VisitMemory {
            params,
            landmarks: prior
                .landmarks
                .iter()
                .map(|l| LandmarkCheck {
                    saved: l.clone(),
                    missed_frames: 0,
                    last_frame: None,
                    verdict: LandmarkVerdict::Kept,
                })
                .collect(),
            products: prior
                .products
                .iter()
                .map(|p| ProductCheck {
                    saved: p.clone(),
                    near_s: 0.0,
                    verdict: ProductVerdict::Remembered,
                })
                .collect(),
            sightings: Vec::new(),
            finds: Vec::new(),
            visits_before: prior.visits,
        }
    }

    /// A string read at `at` (map frame) from the robot at `from`, in the camera frame of time
    /// `stamp_us`. Returns the revisions the filter must apply now (weaken or remove).
    pub fn record_text(
        &mut self,
        text: &str,
        at: [f32; 2],
        from: [f32; 2],
        stamp_us: i64,
    ) -> Vec<LandmarkRevision> {
        let p = self.params;
        let mut out = Vec::new();
        if self.sightings.len() < MAX_SIGHTINGS {
            self.sightings.push(Sighting {
                text: text.to_owned(),
                at,
                from,
            });
        }
        for c in &mut self.landmarks {
            if matches!(
                c.verdict,
                LandmarkVerdict::Removed | LandmarkVerdict::Confirmed
            ) || distance(at, c.saved.mean) > p.place_radius_m
            {
                continue;
            }
            if c.saved.text == text {
                c.verdict = LandmarkVerdict::Confirmed;
                continue;
            }
            let side_ok = c.saved.seen_from.is_none_or(|s| {
                angle_between(direction(c.saved.mean, from), s) <= p.facing_tolerance_rad
            });
            // One count per camera frame, however many strings that frame read there.
            if !side_ok || c.last_frame == Some(stamp_us) {
                continue;
            }
            c.last_frame = Some(stamp_us);
            c.missed_frames += 1;
            let revision = |inflate| LandmarkRevision {
                text: c.saved.text.clone(),
                near: c.saved.mean,
                radius_m: p.place_radius_m,
                inflate,
            };
            if c.missed_frames >= p.remove_after {
                c.verdict = LandmarkVerdict::Removed;
                out.push(revision(None));
            } else if c.missed_frames >= p.weaken_after && c.verdict == LandmarkVerdict::Kept {
                c.verdict = LandmarkVerdict::Weakened;
                out.push(revision(Some(p.weaken_factor)));
            }
        }
        out
    }

    /// The robot at `pose` for `dt_s`; `tags` are the tags seen this tick with where they are
    /// (map frame) and their products. Returns the remembered products forgotten this tick
    /// (tag, remembered position).
    pub fn record_tick(
        &mut self,
        pose: Pose2,
        dt_s: f64,
        tags: &[(u32, [f32; 2], String)],
    ) -> Vec<(u32, [f32; 2])> {
        let here = [pose.x, pose.y];
        let mut forgotten = Vec::new();
        for (tag, at, product) in tags {
            for c in self.products.iter_mut().filter(|c| c.saved.tag == *tag) {
                c.verdict = ProductVerdict::Confirmed;
            }
            if !self.finds.iter().any(|f| f.tag == *tag) {
                self.finds.push(Find {
                    tag: *tag,
                    product: product.clone(),
                    at: *at,
                    from: here,
                });
            }
        }
        let p = self.params;
        for c in &mut self.products {
            if c.verdict != ProductVerdict::Remembered {
                continue;
            }
            let near = distance(here, c.saved.position) <= p.product_check_radius_m
                && c.saved.seen_from.is_none_or(|s| {
                    angle_between(direction(c.saved.position, here), s) <= p.facing_tolerance_rad
                });
            if near {
                c.near_s += dt_s;
                if c.near_s >= p.product_check_s {
                    c.verdict = ProductVerdict::Forgotten;
                    forgotten.push((c.saved.tag, c.saved.position));
                }
            }
        }
        forgotten
    }

    /// Forgets every remembered product for which `suspect(tag, position)` holds (a sign over
    /// its aisle no longer names it); returns how many.
    pub fn forget_products(&mut self, mut suspect: impl FnMut(u32, [f32; 2]) -> bool) -> usize {
        let mut n = 0;
        for c in &mut self.products {
            if c.verdict == ProductVerdict::Remembered && suspect(c.saved.tag, c.saved.position) {
                c.verdict = ProductVerdict::Forgotten;
                n += 1;
            }
        }
        n
    }

    /// The products the map still places (remembered or confirmed), with where.
    pub fn known_products(&self) -> impl Iterator<Item = (u32, [f32; 2])> + '_ {
        self.products
            .iter()
            .filter(|c| c.verdict == ProductVerdict::Remembered)
            .map(|c| (c.saved.tag, c.saved.position))
    }

    /// True when the saved landmark of `text` near `at` has been weakened or removed this
    /// visit: its place was looked at, frame after frame, and other strings were read there.
    /// The filter keeps a weakened landmark (it may be read yet), but it is no reason to search
    /// an aisle.
    #[must_use]
    pub fn doubted(&self, text: &str, at: [f32; 2]) -> bool {
        self.landmarks.iter().any(|c| {
            matches!(
                c.verdict,
                LandmarkVerdict::Weakened | LandmarkVerdict::Removed
            ) && c.saved.text == text
                && distance(c.saved.mean, at) <= self.params.place_radius_m
        })
    }

    /// True when a saved landmark for which `inside(mean)` holds has had no evidence either
    /// way this visit: neither read again nor its place looked at. An aisle with such
    /// landmarks has a sign this visit has not checked; after a change it may name what no
    /// checked sign does.
    #[must_use]
    pub fn unchecked_in(&self, inside: impl Fn([f32; 2]) -> bool) -> bool {
        self.landmarks.iter().any(|c| {
            c.verdict == LandmarkVerdict::Kept && c.missed_frames == 0 && inside(c.saved.mean)
        })
    }

    /// True when this visit looked at the place of a saved landmark of `text` near `at`
    /// (other strings read there from its side) — the visit that should remove it if it is
    /// gone.
    #[must_use]
    pub fn looked_at(&self, text: &str, at: [f32; 2]) -> bool {
        self.landmarks.iter().any(|c| {
            c.saved.text == text
                && distance(c.saved.mean, at) <= self.params.place_radius_m
                && c.missed_frames > 0
        })
    }

    /// How many saved landmarks ended in each verdict: kept, confirmed, weakened, removed.
    #[must_use]
    pub fn landmark_verdicts(&self) -> [usize; 4] {
        let mut v = [0usize; 4];
        for c in &self.landmarks {
            v[c.verdict as usize] += 1;
        }
        v
    }

    /// How many remembered products ended in each verdict: remembered, confirmed, forgotten.
    #[must_use]
    pub fn product_verdicts(&self) -> [usize; 3] {
        let mut v = [0usize; 3];
        for c in &self.products {
            v[c.verdict as usize] += 1;
        }
        v
    }

    /// The updated map: the filter's final grid and landmarks (each with the side it was read
    /// from this visit, else the saved side), the aisles as they were found, and the products:
    /// those found this visit where they were found, the remembered ones not checked, none of
    /// the forgotten.
    #[must_use]
    pub fn updated_map(
        &self,
        grid: SavedGrid,
        aisles: &[AisleReport],
        home: Pose2,
        config_hash: &str,
        resolution_m: f32,
    ) -> SavedMap {
        let r = self.params.place_radius_m;
        let visit = self.visits_before + 1;
        let landmarks = grid
            .landmarks
            .into_iter()
            .filter(|l| {
                !self.landmarks.iter().any(|c| {
                    c.verdict == LandmarkVerdict::Weakened
                        && c.saved.text == l.text
                        && distance(c.saved.mean, l.mean) <= r
                })
            })
            .map(|mut l| {
                let fresh = mean_direction(
                    l.mean,
                    self.sightings
                        .iter()
                        .filter(|s| s.text == l.text && distance(s.at, l.mean) <= r)
                        .map(|s| s.from),
                );
                l.seen_from = fresh.or_else(|| {
                    self.landmarks
                        .iter()
                        .find(|c| c.saved.text == l.text && distance(c.saved.mean, l.mean) <= r)
                        .and_then(|c| c.saved.seen_from)
                });
                l
            })
            .collect();
        let mut products: Vec<SavedProduct> = self
            .finds
            .iter()
            .map(|f| SavedProduct {
                tag: f.tag,
                product: f.product.clone(),
                position: f.at,
                seen_on_visit: visit,
                seen_from: Some(direction(f.at, f.from)),
            })
            .collect();
        for c in &self.products {
            if c.verdict == ProductVerdict::Remembered
                && !products.iter().any(|p| p.tag == c.saved.tag)
            {
                products.push(c.saved.clone());
            }
        }
        products.sort_by_key(|p| p.tag);
        SavedMap {
            config_hash: config_hash.to_owned(),
            resolution_m,
            center: grid.center,
            home: [home.x, home.y, home.theta],
            visits: visit,
            tiles: grid.tiles,
            landmarks,
            aisles: aisles
                .iter()
                .map(|a| SavedAisle {
                    number: a.number,
                    axis: a.axis,
                    width_m: a.width_m,
                    entrances: a.entrances,
                    context: a.context.clone(),
                })
                .collect(),
            products,
        }
    }
}

/// Sightings kept for the updated map's `seen_from` (about 40 minutes of a busy camera).
const MAX_SIGHTINGS: usize = 100_000;

#[cfg(test)]
mod tests {
    use super::*;

    fn landmark(text: &str, mean: [f32; 2], seen_from: Option<f32>) -> SavedLandmark {
        SavedLandmark {
            text: text.into(),
            mean,
            cov: [0.01, 0.0, 0.01],
            observations: 5,
            seen_from,
        }
    }

    fn prior(landmarks: Vec<SavedLandmark>, products: Vec<SavedProduct>) -> SavedMap {
        SavedMap {
            config_hash: "h".into(),
            resolution_m: 0.05,
            center: [0.0; 2],
            home: [0.0; 3],
            visits: 1,
            tiles: vec![],
            landmarks,
            aisles: vec![],
            products,
        }
    }

    /// A repainted sign: its new strings read at the old place, from the old side, frame after
    /// frame — the old string is weakened, then removed, exactly once each.
    #[test]
    fn a_string_contradicted_at_its_place_is_weakened_then_removed() {
        let p = RevisitParams::default();
        let mut m = VisitMemory::new(
            Some(&prior(vec![landmark("tea", [5.0, 5.0], Some(0.0))], vec![])),
            p,
        );
        let mut revisions = Vec::new();
        for frame in 0..20i64 {
            // Two strings per frame: counted once per frame.
            for s in ["rice", "beans"] {
                revisions.extend(m.record_text(s, [5.1, 5.0], [8.0, 5.0], frame * 200_000));
            }
        }
        assert_eq!(revisions.len(), 2);
        assert_eq!(revisions[0].inflate, Some(p.weaken_factor));
        assert_eq!(revisions[1].inflate, None);
        assert_eq!(m.landmark_verdicts(), [0, 0, 0, 1]);
    }

    /// A landmark weakened but not yet removed when the visit ends is not saved; one that was
    /// read again, and one whose place was never looked at, are.
    #[test]
    fn a_landmark_still_weakened_at_the_end_is_left_out_of_the_updated_map() {
        let p = RevisitParams::default();
        let saved = vec![
            landmark("tea", [5.0, 5.0], Some(0.0)),
            landmark("rice", [5.0, 9.0], Some(0.0)),
            landmark("soap", [1.0, 1.0], Some(0.0)),
        ];
        let mut m = VisitMemory::new(Some(&prior(saved.clone(), vec![])), p);
        // "tea"'s place read without it, for more than weaken_after frames and fewer than
        // remove_after; "rice" read again; "soap" never looked at.
        for frame in 0..i64::from(p.weaken_after + 1) {
            m.record_text("pasta", [5.1, 5.0], [8.0, 5.0], frame * 200_000);
        }
        m.record_text("rice", [5.0, 9.1], [8.0, 9.0], 10_000_000);
        assert_eq!(m.landmark_verdicts(), [1, 1, 1, 0]);
        // The filter still holds all three (a weakened landmark is kept for localization).
        let grid = SavedGrid {
            landmarks: saved,
            ..SavedGrid::default()
        };
        let map = m.updated_map(grid, &[], Pose2::IDENTITY, "h", 0.05);
        let texts: Vec<&str> = map.landmarks.iter().map(|l| l.text.as_str()).collect();
        assert_eq!(texts, ["rice", "soap"]);
    }

    /// A sign is unchecked until one of its strings is read again or its place is looked at;
    /// a blind visit has nothing unchecked.
    #[test]
    fn a_sign_is_unchecked_until_read_or_looked_at() {
        let mut m = VisitMemory::new(
            Some(&prior(
                vec![
                    landmark("tea", [5.0, 5.0], Some(0.0)),
                    landmark("rice", [5.0, 9.0], Some(0.0)),
                ],
                vec![],
            )),
            RevisitParams::default(),
        );
        let near = |c: [f32; 2]| move |p: [f32; 2]| distance(p, c) < 0.5;
        assert!(m.unchecked_in(near([5.0, 5.0])) && m.unchecked_in(near([5.0, 9.0])));
        assert!(!m.unchecked_in(near([1.0, 1.0])), "no landmark there");
        // Read again: checked.
        m.record_text("tea", [5.1, 5.0], [8.0, 5.0], 0);
        assert!(!m.unchecked_in(near([5.0, 5.0])));
        // Another string at the other's place, from its side: looked at, so checked.
        m.record_text("pasta", [5.0, 9.1], [8.0, 9.0], 200_000);
        assert!(!m.unchecked_in(near([5.0, 9.0])));
        assert!(!VisitMemory::new(None, RevisitParams::default()).unchecked_in(|_| true));
    }

    #[test]
    fn a_string_read_again_is_never_removed() {
        let mut m = VisitMemory::new(
            Some(&prior(vec![landmark("tea", [5.0, 5.0], Some(0.0))], vec![])),
            RevisitParams::default(),
        );
        assert!(m.record_text("tea", [5.2, 4.9], [8.0, 5.0], 0).is_empty());
        for frame in 1..50i64 {
            assert!(
                m.record_text("rice", [5.0, 5.0], [8.0, 5.0], frame * 200_000)
                    .is_empty()
            );
        }
        assert_eq!(m.landmark_verdicts(), [0, 1, 0, 0]);
    }

    /// The back of a two-sided sign with other strings: reading the front (from the other
    /// side) is no evidence against the back.
    #[test]
    fn strings_read_from_the_other_side_are_no_evidence() {
        let mut m = VisitMemory::new(
            Some(&prior(
                vec![landmark("tea", [5.0, 5.0], Some(std::f32::consts::PI))],
                vec![],
            )),
            RevisitParams::default(),
        );
        for frame in 0..50i64 {
            assert!(
                m.record_text("rice", [5.0, 5.0], [8.0, 5.0], frame * 200_000)
                    .is_empty()
            );
        }
        // Far from its place: no evidence either.
        for frame in 50..100i64 {
            assert!(
                m.record_text("rice", [9.0, 5.0], [2.0, 5.0], frame * 200_000)
                    .is_empty()
            );
        }
        assert_eq!(m.landmark_verdicts(), [1, 0, 0, 0]);
    }

    #[test]
    fn a_product_not_where_remembered_is_forgotten_and_a_moved_one_follows() {
        let products = vec![
            SavedProduct {
                tag: 1,
                product: "earl grey".into(),
                position: [2.0, 0.0],
                seen_on_visit: 1,
                seen_from: Some(std::f32::consts::FRAC_PI_2),
            },
            SavedProduct {
                tag: 2,
                product: "penne".into(),
                position: [20.0, 0.0],
                seen_on_visit: 1,
                seen_from: None,
            },
        ];
        let mut m = VisitMemory::new(Some(&prior(vec![], products)), RevisitParams::default());
        // Beside tag 1's place, on its side, 2 s, nothing seen: forgotten.
        for _ in 0..20 {
            m.record_tick(Pose2::new(2.0, 1.0, 0.0), 0.1, &[]);
        }
        // Tag 2 seen elsewhere: confirmed, and the map moves it.
        m.record_tick(
            Pose2::new(0.0, 5.0, 0.0),
            0.1,
            &[(2, [0.5, 5.5], "penne".into())],
        );
        assert_eq!(m.product_verdicts(), [0, 1, 1]);
        assert_eq!(m.known_products().count(), 0);
        let map = m.updated_map(SavedGrid::default(), &[], Pose2::IDENTITY, "h", 0.05);
        assert_eq!(map.products.len(), 1);
        assert_eq!(map.products[0].tag, 2);
        assert_eq!(map.products[0].position, [0.5, 5.5]);
        assert_eq!(map.visits, 2);
    }

    /// Behind the shelf (the other side) the robot is near, but the tag is not in view: kept.
    #[test]
    fn a_product_is_not_checked_from_behind_its_shelf() {
        let products = vec![SavedProduct {
            tag: 1,
            product: "earl grey".into(),
            position: [2.0, 0.0],
            seen_on_visit: 1,
            seen_from: Some(std::f32::consts::FRAC_PI_2),
        }];
        let mut m = VisitMemory::new(Some(&prior(vec![], products)), RevisitParams::default());
        for _ in 0..100 {
            m.record_tick(Pose2::new(2.0, -1.0, 0.0), 0.1, &[]);
        }
        assert_eq!(m.product_verdicts(), [1, 0, 0]);
        assert_eq!(m.known_products().count(), 1);
    }
}
