//! Self-collision detection between non-adjacent links: capsules along each link's DH
//! geometry, tested for real penetration with parry's narrow phase (report only; the capsules
//! are not colliders and never push links apart).
//!
//! Link i (1-based) is the part of the arm joint i moves. In DH terms it runs from o_{i−1}
//! along z_{i−1} by d_i, then along x_i by a_i to o_i; both legs are rigid in frame i, so the
//! link is up to two capsules (legs shorter than 1 µm are dropped) fixed in the link body.

use rapier3d::parry::query;
use rapier3d::parry::shape::Capsule;
use rapier3d::prelude::{Pose, Real, Vector};
use serde::Serialize;

use super::model::{dh_corner, dh_origin_of_previous};
use crate::error::{Error, Result};
use crate::robot::Robot;

/// One pair of links that penetrated during playback.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CollisionPair {
    /// The two links, 1-based, lower first.
    pub links: [usize; 2],
    /// Frames in which they penetrate.
    pub frames: usize,
    /// First such frame, 0-based.
    pub first_frame: usize,
    /// Deepest penetration seen, m.
    pub max_depth_m: f64,
}

/// Self-collision summary of a playback.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SelfCollision {
    /// Capsule radius of each link, m (the robot's `radius` per joint).
    pub link_radius_m: Vec<f64>,
    /// Link pairs checked (1-based), see [`LinkCapsules::new`] for which.
    pub checked_pairs: Vec<[usize; 2]>,
    /// Frames in which at least one checked pair penetrates.
    pub frames: usize,
    /// Pairs that penetrated, in link order.
    pub pairs: Vec<CollisionPair>,
}

/// The capsules of every link in its own DH frame, and the pairs to test.
pub(crate) struct LinkCapsules {
    radius: Vec<f64>,
    capsules: Vec<Vec<Capsule>>,
    pairs: Vec<(usize, usize)>,
}

impl LinkCapsules {
    /// Capsules of each joint's radius (m) for `robot`. A pair of links (j, k), j < k, is
    /// checked when k ≥ j + 2 and the links between them are together longer than r_j + r_k
    /// (§10): links joined directly, or only through links too short to separate two capsules,
    /// touch at their shared joints by construction, which is not a collision.
    pub fn new(robot: &Robot) -> Self {
        let radius: Vec<f64> = robot.joints.iter().map(|j| j.radius).collect();
        let to_vec = |v: rapier3d::glamx::DVec3| Vector::new(v.x as Real, v.y as Real, v.z as Real);
        let mut capsules = Vec::with_capacity(robot.dof());
        for j in &robot.joints {
            let start = dh_origin_of_previous(j);
            let corner = dh_corner(j);
            let end = rapier3d::glamx::DVec3::ZERO;
            let mut caps = Vec::new();
            for (a, b) in [(start, corner), (corner, end)] {
                if (b - a).length() > 1e-6 {
                    caps.push(Capsule::new(to_vec(a), to_vec(b), j.radius as Real));
                }
            }
            capsules.push(caps);
        }
        // The same pairs as the §10 violation G checks.
        let pairs = crate::feasibility::Capsules::new(robot).pairs;
        LinkCapsules {
            radius,
            capsules,
            pairs,
        }
    }

    /// The radius of each link's capsules, m.
    pub fn radius(&self) -> Vec<f64> {
        self.radius.clone()
    }

    /// Checked pairs, 1-based.
    pub fn checked_pairs(&self) -> Vec<[usize; 2]> {
        self.pairs.iter().map(|&(j, k)| [j + 1, k + 1]).collect()
    }

    /// Penetrating pairs at link poses `poses` (DH frames 1..=M): (pair index into the checked
    /// pairs, depth in m).
    pub fn penetrations(&self, poses: &[Pose]) -> Result<Vec<(usize, f64)>> {
        let mut out = Vec::new();
        for (p, &(j, k)) in self.pairs.iter().enumerate() {
            let mut depth = 0.0f64;
            for cj in &self.capsules[j] {
                for ck in &self.capsules[k] {
                    let contact =
                        query::contact(&poses[j], cj, &poses[k], ck, 0.0).map_err(|e| {
                            Error::Data {
                                context: format!("self-collision links {} and {}", j + 1, k + 1),
                                what: format!("{e:?}"),
                            }
                        })?;
                    if let Some(c) = contact {
                        if c.dist < 0.0 {
                            depth = depth.max(-c.dist as f64);
                        }
                    }
                }
            }
            if depth > 0.0 {
                out.push((p, depth));
            }
        }
        Ok(out)
    }
}

/// Accumulates per-frame penetrations into a [`SelfCollision`] summary.
pub(crate) struct CollisionLog {
    frames: usize,
    per_pair: Vec<Option<CollisionPair>>,
}

impl CollisionLog {
    pub fn new(capsules: &LinkCapsules) -> Self {
        CollisionLog {
            frames: 0,
            per_pair: vec![None; capsules.pairs.len()],
        }
    }

    /// Records frame `t`'s penetrations (from [`LinkCapsules::penetrations`]).
    pub fn record(&mut self, capsules: &LinkCapsules, t: usize, hits: &[(usize, f64)]) {
        if !hits.is_empty() {
            self.frames += 1;
        }
        for &(p, depth) in hits {
            let (j, k) = capsules.pairs[p];
            let entry = self.per_pair[p].get_or_insert(CollisionPair {
                links: [j + 1, k + 1],
                frames: 0,
                first_frame: t,
                max_depth_m: 0.0,
            });
            entry.frames += 1;
            entry.max_depth_m = entry.max_depth_m.max(depth);
        }
    }

    pub fn finish(self, capsules: &LinkCapsules) -> SelfCollision {
        SelfCollision {
            link_radius_m: capsules.radius(),
            checked_pairs: capsules.checked_pairs(),
            frames: self.frames,
            pairs: self.per_pair.into_iter().flatten().collect(),
        }
    }
}
