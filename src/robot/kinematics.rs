//! The one kinematic model every consumer derives from (§6, §12): the f64 fitness, the exact
//! gradient, the §10 capsules, the `cpu` SIMD kernel, the generated WGSL and the playback.
//!
//! A chain of M joints in *z form*: T_0 = I and
//!
//!     J_i = T_{i−1} · C_i          (joint i's frame: its origin o_i, its axis z_i = the z axis)
//!     T_i = J_i · Motion_z(q_i)    (a rotation about z by q_i, or for a prismatic joint a
//!                                   translation along z by q_i)
//!
//! with the tool frame T_M · C_{M+1}. The §6 joint positions are p_m = translation of
//! T_m · C_{m+1} (where joint m + 1 sits, moved by joints 1..m; the tool for m = M), and
//! p_0 = translation of C_1 (where joint 1 sits), so o_i = p_{i−1}.
//!
//! Both robot descriptions convert exactly:
//! - standard DH (§6), A_i = Rz(θ_i + offset_i) · Tz(d_i) · Tx(a_i) · Rx(α_i) = Rz(q_i) · K_i
//!   with K_i = Rz(offset_i) Tz(d_i) Tx(a_i) Rx(α_i): C_1 = I, C_{i+1} = K_i. Then T_m · C_{m+1}
//!   is the DH frame A_1 ⋯ A_m, so p_m is the DH joint position;
//! - URDF (§12), T_i = T_{i−1} · O_i · Motion(a_i, q_i) with O_i = F_i · Origin_i and a unit
//!   axis a_i: with a rotation Q_i taking z to a_i, Motion(a_i, q) = Q_i Motion_z(q) Q_iᵀ, so
//!   C_i = Q_{i−1}ᵀ O_i Q_i (Q_0 = I) and C_{M+1} = Q_Mᵀ · (the tip link's fixed transform).
//!
//! Capsules (§10): link i runs from o_i along z_i by `leg_i` (DH: d_i) to the corner c_i, then
//! from c_i to p_i. A URDF joint has leg 0, so its link is the one segment p_{i−1} → p_i.

use super::transform::{Transform, IDENTITY};
use super::{compose, Joint};
use crate::vec3::{cross, normalize};

/// One joint of the z form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// C_i: joint i's frame in the previous joint's moved frame (the base for joint 1).
    pub origin: Transform,
    /// A prismatic joint translates along z by q (m); otherwise it turns about z by q (rad).
    pub prismatic: bool,
    /// The capsule's first leg along the joint axis, m (DH d_i; 0 for URDF joints).
    pub leg: f64,
    /// L_i: link i's own frame (in which `Joint::com` and `Joint::inertia` are given) in T_i:
    /// the DH frame A_1 ⋯ A_i (L_i = C_{i+1}), or the URDF link frame (L_i = Q_iᵀ).
    pub frame: Transform,
}

/// The kinematic model: the joints in z form and the tool frame C_{M+1}.
#[derive(Debug, Clone, PartialEq)]
pub struct Kinematics {
    pub links: Vec<Link>,
    pub tip: Transform,
}

/// One configuration's geometry in the base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// p_0 … p_M: p_0 where joint 1 sits, p_m (m ≥ 1) the §6 joint positions.
    pub points: Vec<[f64; 3]>,
    /// z_1 … z_M: the joints' axes (unit vectors).
    pub axes: Vec<[f64; 3]>,
}

impl Pose {
    /// The corner c_i of link i's capsule: o_i + leg_i z_i (i = 1..M).
    pub fn corner(&self, kin: &Kinematics, i: usize) -> [f64; 3] {
        let (o, z, l) = (self.points[i - 1], self.axes[i - 1], kin.links[i - 1].leg);
        [o[0] + l * z[0], o[1] + l * z[1], o[2] + l * z[2]]
    }
}

impl Kinematics {
    /// The exact z form of standard DH rows (see the module header).
    pub fn from_dh(joints: &[Joint]) -> Kinematics {
        let k = |j: &Joint| -> Transform {
            let (so, co) = j.offset.sin_cos();
            let (sa, ca) = j.alpha.sin_cos();
            // Rz(offset) · Tz(d) · Tx(a) · Rx(α).
            [
                [co, -so * ca, so * sa, j.a * co],
                [so, co * ca, -co * sa, j.a * so],
                [0.0, sa, ca, j.d],
            ]
        };
        let mut links = Vec::with_capacity(joints.len());
        let mut origin = IDENTITY;
        for j in joints {
            let next = k(j);
            links.push(Link {
                origin,
                prismatic: false,
                leg: j.d,
                frame: next,
            });
            origin = next;
        }
        Kinematics { links, tip: origin }
    }

    /// The exact z form of a chain in URDF's local form: per joint O_i (= F_i · Origin_i), its
    /// unit axis a_i and whether it is prismatic; `tip` the fixed transform from the last
    /// joint's moved frame to the tip link.
    pub fn from_local(joints: &[(Transform, [f64; 3], bool)], tip: &Transform) -> Kinematics {
        let mut links = Vec::with_capacity(joints.len());
        let mut prev_t = IDENTITY; // Q_{i−1}ᵀ as a transform
        for &(o, axis, prismatic) in joints {
            let q = z_to(axis);
            let c = compose(&compose(&prev_t, &o), &q);
            prev_t = transpose(&q);
            links.push(Link {
                origin: c,
                prismatic,
                leg: 0.0,
                frame: prev_t,
            });
        }
        Kinematics {
            links,
            tip: compose(&prev_t, tip),
        }
    }

    /// Joints M.
    pub fn dof(&self) -> usize {
        self.links.len()
    }

    /// The geometry at joint coordinates `q` (rad, or m for prismatic joints).
    pub fn pose(&self, q: &[f64]) -> Pose {
        self.walk(q, None)
    }

    /// The geometry and T_m · L_m, m = 1..M: the links' own frames (DH frames A_1 ⋯ A_m;
    /// URDF link frames).
    pub fn pose_and_frames(&self, q: &[f64]) -> (Pose, Vec<Transform>) {
        let mut frames = Vec::with_capacity(self.dof());
        let pose = self.walk(q, Some(&mut frames));
        (pose, frames)
    }

    /// The forward kinematics, with the link frames into `frames` when asked.
    fn walk(&self, q: &[f64], mut frames: Option<&mut Vec<Transform>>) -> Pose {
        let m_count = self.dof();
        let mut points = Vec::with_capacity(m_count + 1);
        let mut axes = Vec::with_capacity(m_count);
        let first = &self.links.first().map_or(self.tip, |l| l.origin);
        points.push([first[0][3], first[1][3], first[2][3]]);
        let mut t = IDENTITY;
        for (i, (link, &qi)) in self.links.iter().zip(q).enumerate() {
            let j = compose(&t, &link.origin);
            axes.push([j[0][2], j[1][2], j[2][2]]);
            t = compose(&j, &motion_z(link.prismatic, qi));
            let next = self.links.get(i + 1).map_or(&self.tip, |l| &l.origin);
            let f = compose(&t, next);
            points.push([f[0][3], f[1][3], f[2][3]]);
            if let Some(frames) = frames.as_deref_mut() {
                frames.push(compose(&t, &link.frame));
            }
        }
        Pose { points, axes }
    }

    /// The §6 joint positions p_1 … p_M into `out`.
    pub fn joint_positions(&self, q: &[f64], out: &mut [[f64; 3]]) {
        let pose = self.pose(q);
        for (o, p) in out.iter_mut().zip(&pose.points[1..]) {
            *o = *p;
        }
    }
}

/// The inverse of a rigid transform: [Rᵀ | −Rᵀ t].
pub fn inverse(t: &Transform) -> Transform {
    let mut o = transpose(t);
    for row in o.iter_mut() {
        row[3] = -(row[0] * t[0][3] + row[1] * t[1][3] + row[2] * t[2][3]);
    }
    o
}

impl Kinematics {
    /// Link i's capsule points (0-based i) in its own frame L_i: joint i's origin, the corner
    /// after the first leg along the joint axis, and where joint i + 1 (or the tool) sits.
    pub fn link_points(&self, i: usize) -> [[f64; 3]; 3] {
        let link = &self.links[i];
        let inv = inverse(&link.frame);
        let at = |p: [f64; 3]| -> [f64; 3] {
            std::array::from_fn(|r| {
                inv[r][0] * p[0] + inv[r][1] * p[1] + inv[r][2] * p[2] + inv[r][3]
            })
        };
        let next = self.links.get(i + 1).map_or(&self.tip, |l| &l.origin);
        [
            at([0.0; 3]),
            at([0.0, 0.0, link.leg]),
            at([next[0][3], next[1][3], next[2][3]]),
        ]
    }
}

/// Motion_z(q): Rz(q), or Tz(q) for a prismatic joint.
pub fn motion_z(prismatic: bool, q: f64) -> Transform {
    if prismatic {
        return [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, q],
        ];
    }
    let (s, c) = q.sin_cos();
    [[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]
}

/// A rotation Q with Q e_z = `a` (a unit vector), as a transform: columns (u, v, a) with
/// v = a × e, u = v × a, e the first of e_x, e_y not nearly parallel to a. Exact (entries 0
/// and ±1) for axes along the base axes, so the DH-like chains of real URDFs stay sparse.
fn z_to(a: [f64; 3]) -> Transform {
    let e = if a[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let v = normalize(cross(a, e));
    let u = cross(v, a);
    [
        [u[0], v[0], a[0], 0.0],
        [u[1], v[1], a[1], 0.0],
        [u[2], v[2], a[2], 0.0],
    ]
}

/// The inverse of a pure rotation.
fn transpose(r: &Transform) -> Transform {
    let mut t = IDENTITY;
    for (i, row) in t.iter_mut().enumerate() {
        for (k, v) in row.iter_mut().take(3).enumerate() {
            *v = r[k][i];
        }
    }
    t
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // matrices read better by index
mod tests {
    use super::*;
    use crate::robot::Robot;

    /// The old DH forward kinematics, A_1 ⋯ A_m.
    fn dh_frames(robot: &Robot, q: &[f64]) -> Vec<Transform> {
        let mut t = IDENTITY;
        robot
            .joints
            .iter()
            .zip(q)
            .map(|(j, &qi)| {
                let (st, ct) = (qi + j.offset).sin_cos();
                let (sa, ca) = j.alpha.sin_cos();
                let a = [
                    [ct, -st * ca, st * sa, j.a * ct],
                    [st, ct * ca, -ct * sa, j.a * st],
                    [0.0, sa, ca, j.d],
                ];
                t = compose(&t, &a);
                t
            })
            .collect()
    }

    #[test]
    fn dh_converts_exactly() {
        for name in ["ur5", "ur5-thesis"] {
            let mut robot = Robot::preset(name).unwrap();
            robot.joints[2].offset = 0.3;
            let kin = Kinematics::from_dh(&robot.joints);
            for k in 0..50 {
                let q: Vec<f64> = (0..6)
                    .map(|i| ((k * 7 + i * 3) as f64 * 0.731).sin() * 3.0)
                    .collect();
                let (pose, frames) = kin.pose_and_frames(&q);
                let want = dh_frames(&robot, &q);
                assert_eq!(pose.points[0], [0.0; 3]);
                for m in 0..6 {
                    for r in 0..3 {
                        for c in 0..4 {
                            assert!((frames[m][r][c] - want[m][r][c]).abs() < 1e-12);
                        }
                    }
                    // Joint m+1's axis is the DH frame m's z (the base z for m = 0).
                    let z = if m == 0 {
                        [0.0, 0.0, 1.0]
                    } else {
                        [want[m - 1][0][2], want[m - 1][1][2], want[m - 1][2][2]]
                    };
                    for c in 0..3 {
                        assert!((pose.axes[m][c] - z[c]).abs() < 1e-12);
                    }
                }
            }
        }
    }

    #[test]
    fn z_form_matches_the_local_form() {
        use crate::robot::urdf::{motion, origin, JointType};
        // Axes along y, −x, a skew one and z; a prismatic joint; a tool offset.
        let joints = [
            (
                origin([0.1, 0.0, 0.3], [0.2, -0.1, 0.5]),
                [0.0, 1.0, 0.0],
                false,
            ),
            (
                origin([0.0, 0.2, 0.0], [1.0, 0.0, 0.0]),
                [-1.0, 0.0, 0.0],
                false,
            ),
            (
                origin([0.0, 0.0, 0.1], [0.0, 0.3, 0.0]),
                [0.6, 0.0, 0.8],
                true,
            ),
            (
                origin([0.05, 0.0, 0.0], [0.0, 0.0, 0.0]),
                [0.0, 0.0, 1.0],
                false,
            ),
        ];
        let tip = origin([0.0, 0.0, 0.12], [0.0, 0.0, 1.0]);
        let kin = Kinematics::from_local(&joints, &tip);
        for k in 0..20 {
            let q: Vec<f64> = (0..4)
                .map(|i| ((k * 5 + i) as f64 * 1.37).sin() * 2.0)
                .collect();
            let mut t = IDENTITY;
            let mut want = Vec::new();
            for (i, &(o, axis, prismatic)) in joints.iter().enumerate() {
                t = compose(&t, &o);
                let kind = if prismatic {
                    JointType::Prismatic
                } else {
                    JointType::Revolute
                };
                t = compose(&t, &motion(kind, axis, q[i]));
                let next = joints.get(i + 1).map_or(tip, |j| j.0);
                let f = compose(&t, &next);
                want.push([f[0][3], f[1][3], f[2][3]]);
            }
            let pose = kin.pose(&q);
            for m in 0..4 {
                for c in 0..3 {
                    assert!(
                        (pose.points[m + 1][c] - want[m][c]).abs() < 1e-12,
                        "{m} {c}"
                    );
                }
            }
            assert_eq!(pose.points[0], [0.1, 0.0, 0.3]);
        }
    }
}
