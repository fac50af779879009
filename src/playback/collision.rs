//! Self-collision detection between non-adjacent links: capsules along each link's geometry,
//! tested for real penetration with parry's narrow phase (report only; the capsules are not
//! colliders and never push links apart).
//!
//! Link i (1-based) is the part of the arm joint i moves. It runs from joint i's origin along
//! its axis by the first leg (DH: d_i along z_{i−1}) to a corner, then to where joint i + 1
//! sits (DH: a_i along x_i; a URDF link is this one segment); both legs are rigid in the link
//! (`Kinematics::link_points`), so the link is up to two capsules (legs shorter than 1 µm are
//! dropped) fixed in the link body.

use rapier3d::parry::query;
use rapier3d::parry::shape::Capsule;
use rapier3d::prelude::{Pose, Real, Vector};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::robot::Robot;

/// One pair of links that penetrated during playback.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
        let to_vec = |v: [f64; 3]| Vector::new(v[0] as Real, v[1] as Real, v[2] as Real);
        let kin = robot.kinematics();
        let mut capsules = Vec::with_capacity(robot.dof());
        for (i, j) in robot.joints.iter().enumerate() {
            let [start, corner, end] = kin.link_points(i);
            let mut caps = Vec::new();
            for (a, b) in [(start, corner), (corner, end)] {
                let len = (0..3).map(|c| (b[c] - a[c]).powi(2)).sum::<f64>().sqrt();
                if len > 1e-6 {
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
