//! The robot as a rapier3d multibody built from the kinematic model (`robot::kinematics`):
//! one revolute or prismatic joint per robot joint, link bodies whose frames are the links'
//! own frames, mass properties, the motor law and gravity compensation (§9, §12).
//!
//! Frames: link body `i` (1-based) carries the link frame T_i · L_i of the z form (the DH frame
//! A_1⋯A_i of a DH robot, the URDF link frame of a URDF one); the fixed base body is the base
//! frame at the origin, z up. rapier's revolute joints turn about, and its prismatic joints
//! slide along, the x axis of their joint frames; the joint frames put that x on the model's z.
//! A prismatic joint's coordinate is in m, its PD law in N/m and N·s/m, its effort in N.
//! rapier works in `f32`; everything this module hands out is `f64`.

use rapier3d::prelude::{
    GenericJointBuilder, JointAxesMask, MassProperties, Multibody, MultibodyJointHandle,
    MultibodyLink, PhysicsWorld, Pose, Real, RigidBodyBuilder, RigidBodyHandle, Rotation, Vector,
};

use rapier3d::glamx::DVec3;

use crate::robot::kinematics::{self, Kinematics};
use crate::robot::Transform;
use crate::robot::{compose, Joint, Robot};

/// Standard gravity, m/s², acting along −z (the robot frames are z-up).
pub const GRAVITY: f64 = 9.81;

/// Index of a revolute joint's free coordinate in rapier's spatial layout (`AngX`): a
/// multibody revolute joint rotates about the x axis of its joint frames.
const REVOLUTE_COORD: usize = 3;
/// Index of a prismatic joint's free coordinate (`LinX`): it slides along that x axis.
const PRISMATIC_COORD: usize = 0;

/// Gains and limit of the joint motor law τ = clamp(kp·(q* − q) + kd·(q̇* − q̇) + τ_g, ±τmax).
#[derive(Debug, Clone)]
pub(crate) struct MotorGains {
    /// Position gain, N·m/rad.
    pub kp: f64,
    /// Velocity gain, N·m·s/rad.
    pub kd: f64,
    /// Torque limit, N·m.
    /// Per joint: the robot's effort limit, N·m.
    pub tau_max: Vec<f64>,
    /// Whether τ_g (the model's gravity-holding torque) is part of the law.
    pub gravity_comp: bool,
}

/// The motor law evaluated at one state: the torque a joint motor outputs, and whether the
/// limit cut it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MotorOutput {
    /// Clamped torque, N·m.
    pub tau: f64,
    /// `true` when |unclamped law| > τmax.
    pub saturated: bool,
}

/// What a joint motor delivered during one physics step (the law solved implicitly, see
/// [`ArmModel::advance`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Delivered {
    /// Torque, N·m: the end-of-step law, or ±τmax when clamped.
    pub tau: f64,
    /// `true` when the limit cut the implicit law.
    pub clamped: bool,
}

/// A clamped joint goes back to the free set only when its law falls this fraction below
/// τmax, so that a law sitting on the limit does not flip between the sets.
const RELEASE_MARGIN: f64 = 1e-3;

/// Most trial steps per physics step of the active set in [`ArmModel::advance`]: every joint
/// may enter and leave the clamped set once, and one more trial confirms.
fn max_trials(dof: usize) -> usize {
    2 * dof + 1
}

/// The multibody state a physics step starts from (see [`ArmModel::restore`]).
struct Snapshot {
    links: Vec<MultibodyLink>,
    velocities: Vec<Real>,
}

/// A rapier world holding the arm.
pub(crate) struct ArmModel {
    world: PhysicsWorld,
    /// Physics step, s.
    dt: f64,
    /// Link bodies 1..=M (index i−1 is link i).
    links: Vec<RigidBodyHandle>,
    /// Multibody joint i (index i−1), between link i−1 (or the base) and link i.
    joints: Vec<MultibodyJointHandle>,
    /// Per joint: rapier's coordinate index (revolute or prismatic).
    coords: Vec<usize>,
    /// Per joint: its axis in the parent body's frame (the base frame for joint 1), and its
    /// origin there (where a prismatic joint's force pair acts).
    axes: Vec<(Vector, Vector)>,
    /// Per link: p_i (where the next joint or the tool sits) in the link's frame.
    ends: Vec<Vector>,
    /// The robot's kinematic model (gravity torques every step).
    kin: Kinematics,
}

/// Rotation taking rapier's joint axis (x) onto the model's joint axis (z): Ry(−π/2).
const X_TO_Z: Transform = [
    [0.0, 0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [1.0, 0.0, 0.0, 0.0],
];

fn to_vec(v: [f64; 3]) -> Vector {
    Vector::new(v[0] as Real, v[1] as Real, v[2] as Real)
}

/// A rigid transform as a rapier pose.
fn to_pose(t: &Transform) -> Pose {
    let m = rapier3d::glamx::Mat3::from_cols(
        Vector::new(t[0][0] as Real, t[1][0] as Real, t[2][0] as Real),
        Vector::new(t[0][1] as Real, t[1][1] as Real, t[2][1] as Real),
        Vector::new(t[0][2] as Real, t[1][2] as Real, t[2][2] as Real),
    );
    // The quaternion with w ≥ 0 (the same rotation either way).
    let r = Rotation::from_mat3(&m).normalize();
    let r = if r.w < 0.0 { -r } else { r };
    Pose::from_parts(
        Vector::new(t[0][3] as Real, t[1][3] as Real, t[2][3] as Real),
        r,
    )
}

/// Joint i's frames on its parent and child bodies (0-based i), so that
/// parent · F1 · Motion_x(q) · F2⁻¹ = parent · L_{i−1}⁻¹ · C_i · Motion_z(q) · L_i, the z form
/// between the two link frames (L_0 = I for the base): F1 = L_{i−1}⁻¹ C_i X, F2 = L_i⁻¹ X with
/// X taking x onto z (X Motion_x X⁻¹ = Motion_z).
fn joint_frames(kin: &Kinematics, i: usize) -> (Transform, Transform) {
    let parent_inv = if i == 0 {
        crate::robot::transform::IDENTITY
    } else {
        kinematics::inverse(&kin.links[i - 1].frame)
    };
    let link = &kin.links[i];
    let f1 = compose(&compose(&parent_inv, &link.origin), &X_TO_Z);
    let f2 = compose(&kinematics::inverse(&link.frame), &X_TO_Z);
    (f1, f2)
}

/// Mass properties of link i (0-based) in its own frame: the robot's mass and centre of mass
/// and, when the description has one (URDF `<inertial>`), its inertia tensor; otherwise the
/// inertia of a solid cylinder of the capsule radius and length max(L, 2·radius) about that
/// centre, its axis along the chord from joint i's origin to where the next joint sits
/// (L = |chord|) — the documented stand-in of DH robots, which carry no tensors: right order of
/// magnitude for a UR5 tube, never singular.
fn link_mass_properties(j: &Joint, kin: &Kinematics, i: usize) -> MassProperties {
    let com = to_vec(j.com);
    if let Some([ixx, ixy, ixz, iyy, iyz, izz]) = j.inertia {
        let m = rapier3d::glamx::Mat3::from_cols(
            Vector::new(ixx as Real, ixy as Real, ixz as Real),
            Vector::new(ixy as Real, iyy as Real, iyz as Real),
            Vector::new(ixz as Real, iyz as Real, izz as Real),
        );
        return MassProperties::with_inertia_matrix(com, j.mass as Real, m);
    }
    let radius = j.radius;
    let [start, _, end] = kin.link_points(i);
    let chord = DVec3::new(end[0] - start[0], end[1] - start[1], end[2] - start[2]);
    let len = chord.length().max(2.0 * radius);
    let m = j.mass;
    let axial = 0.5 * m * radius * radius;
    let transverse = m * (3.0 * radius * radius + len * len) / 12.0;
    let dir = if chord.length() > 1e-9 {
        Vector::new(chord.x as Real, chord.y as Real, chord.z as Real).normalize()
    } else {
        Vector::Z
    };
    MassProperties::with_principal_inertia_frame(
        com,
        m as Real,
        Vector::new(axial as Real, transverse as Real, transverse as Real),
        Rotation::from_rotation_arc(Vector::X, dir),
    )
}

/// Joint torques that hold configuration `q` (rad) still against gravity, N·m:
/// τ_i = −Σ_{k ≥ i} (z_{i−1} × (c_k − o_{i−1})) · (m_k g), g = (0, 0, −9.81) m/s², with c_k the
/// world centre of mass of link k and z_{i−1}, o_{i−1} the axis and origin of frame i−1.
/// This is −J_comᵀ·(m g) summed over links, from the robot description alone.
pub fn gravity_torques(robot: &Robot, q: &[f64]) -> Vec<f64> {
    gravity_with(robot, &robot.kinematics(), q)
}

/// [`gravity_torques`] with the robot's kinematic model already built (the playback's steps).
fn gravity_with(robot: &Robot, kin: &Kinematics, q: &[f64]) -> Vec<f64> {
    let (pose, frames) = kin.pose_and_frames(q);
    let n = frames.len();
    let g = [0.0, 0.0, -GRAVITY];
    // World centre of mass and weight of every link.
    let coms: Vec<[f64; 3]> = frames
        .iter()
        .zip(&robot.joints)
        .map(|(f, j)| {
            let mut c = [0.0; 3];
            for (r, cr) in c.iter_mut().enumerate() {
                *cr = f[r][3] + f[r][0] * j.com[0] + f[r][1] * j.com[1] + f[r][2] * j.com[2];
            }
            c
        })
        .collect();
    (0..n)
        .map(|i| {
            let (z, o) = (pose.axes[i], pose.points[i]);
            let mut tau = 0.0;
            for (c, j) in coms.iter().zip(&robot.joints).skip(i) {
                // ∂c/∂q_i: z × (c − o), or z for a prismatic joint.
                let dc = if kin.links[i].prismatic {
                    z
                } else {
                    let r = [c[0] - o[0], c[1] - o[1], c[2] - o[2]];
                    [
                        z[1] * r[2] - z[2] * r[1],
                        z[2] * r[0] - z[0] * r[2],
                        z[0] * r[1] - z[1] * r[0],
                    ]
                };
                tau -= j.mass * (dc[0] * g[0] + dc[1] * g[1] + dc[2] * g[2]);
            }
            tau
        })
        .collect()
}

/// The motor law at one state, without applying it.
pub(crate) fn motor_law(
    robot: &Robot,
    kin: &Kinematics,
    gains: &MotorGains,
    q: &[f64],
    qd: &[f64],
    q_target: &[f64],
    qd_target: &[f64],
) -> Vec<MotorOutput> {
    let gravity = if gains.gravity_comp {
        gravity_with(robot, kin, q)
    } else {
        vec![0.0; q.len()]
    };
    (0..q.len())
        .map(|i| {
            let u =
                gains.kp * (q_target[i] - q[i]) + gains.kd * (qd_target[i] - qd[i]) + gravity[i];
            MotorOutput {
                tau: u.clamp(-gains.tau_max[i], gains.tau_max[i]),
                saturated: u.abs() > gains.tau_max[i],
            }
        })
        .collect()
}

impl ArmModel {
    /// Builds the multibody for `robot` with physics step `dt` (s). Each joint's capsule
    /// radius sizes its link's inertia stand-in where the robot has no tensor (see
    /// [`link_mass_properties`]).
    pub fn new(robot: &Robot, dt: f64) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -GRAVITY as Real);
        world.integration_parameters.dt = dt as Real;
        // With no contacts and no joint constraints the solver iterations only split `dt`
        // into internal substeps; one iteration makes `dt` the real integration step.
        world.integration_parameters.num_solver_iterations = 1;

        let kin = robot.kinematics();
        let base = world.bodies.insert(RigidBodyBuilder::fixed());
        let mut parent = base;
        let mut links = Vec::with_capacity(robot.dof());
        let mut joints = Vec::with_capacity(robot.dof());
        let mut coords = Vec::with_capacity(robot.dof());
        let mut axes = Vec::with_capacity(robot.dof());
        let mut ends = Vec::with_capacity(robot.dof());
        for (i, j) in robot.joints.iter().enumerate() {
            let body = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .can_sleep(false)
                    .additional_mass_properties(link_mass_properties(j, &kin, i)),
            );
            let prismatic = kin.links[i].prismatic;
            let (mask, coord) = if prismatic {
                (JointAxesMask::LOCKED_PRISMATIC_AXES, PRISMATIC_COORD)
            } else {
                (JointAxesMask::LOCKED_REVOLUTE_AXES, REVOLUTE_COORD)
            };
            let (f1, f2) = joint_frames(&kin, i);
            // The joint's axis and origin in the parent body: F1's x axis (the model's z) and
            // origin, in f64 before rounding.
            axes.push((
                to_vec([f1[0][0], f1[1][0], f1[2][0]]),
                to_vec([f1[0][3], f1[1][3], f1[2][3]]),
            ));
            let (f1, f2) = (to_pose(&f1), to_pose(&f2));
            ends.push(to_vec(kin.link_points(i)[2]));
            coords.push(coord);
            let data = GenericJointBuilder::new(mask)
                .local_frame1(f1)
                .local_frame2(f2)
                .contacts_enabled(false)
                .build();
            let handle = world
                .multibody_joints
                .insert(parent, body, data, true)
                .expect("a new body appended to a serial chain never closes a loop");
            links.push(body);
            joints.push(handle);
            parent = body;
        }
        // A zero-length step only applies pending user changes (mass properties from the
        // builders); nothing moves.
        world.integration_parameters.dt = 0.0;
        world.step();
        world.integration_parameters.dt = dt as Real;

        let mut model = ArmModel {
            world,
            dt,
            links,
            joints,
            coords,
            axes,
            ends,
            kin,
        };
        model.set_state(&vec![0.0; robot.dof()]);
        model
    }

    /// Sets the joint angles (rad) directly, zeroes the joint velocities and moves the link
    /// bodies there. Missing angles count as zero, extra ones are ignored.
    pub fn set_state(&mut self, q: &[f64]) {
        let ids: Vec<usize> = self
            .joints
            .iter()
            .map(|h| self.world.multibody_joints.get(*h).expect("joint exists").1)
            .collect();
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(self.joints[0])
            .expect("joint exists");
        let mut disp: Vec<Real> = vec![0.0; mb.ndofs()];
        for (i, &id) in ids.iter().enumerate() {
            let link = mb.link(id).expect("link exists");
            let target = q.get(i).copied().unwrap_or(0.0) as Real;
            disp[link.assembly_id()] = target - link.joint().coords()[self.coords[i]];
        }
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(&self.world.bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
    }

    /// Joint angles (rad) and joint velocities (rad/s) of the multibody.
    pub fn state(&self) -> (Vec<f64>, Vec<f64>) {
        let mut q = Vec::with_capacity(self.joints.len());
        let mut qd = Vec::with_capacity(self.joints.len());
        for (h, &coord) in self.joints.iter().zip(&self.coords) {
            let (mb, id) = self.world.multibody_joints.get(*h).expect("joint exists");
            let link = mb.link(id).expect("link exists");
            q.push(link.joint().coords()[coord] as f64);
            qd.push(mb.generalized_velocity()[link.assembly_id()] as f64);
        }
        (q, qd)
    }

    /// The robot's kinematic model.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    /// World poses of the link bodies (the link frames 1..=M).
    pub fn link_poses(&self) -> Vec<Pose> {
        self.links
            .iter()
            .map(|h| *self.world.bodies[*h].position())
            .collect()
    }

    /// World joint positions p_1..p_M (§6, §12) from the link bodies' poses.
    pub fn joint_positions(&self) -> Vec<[f64; 3]> {
        self.links
            .iter()
            .zip(&self.ends)
            .map(|(h, e)| {
                let p = *self.world.bodies[*h].position() * *e;
                [p.x as f64, p.y as f64, p.z as f64]
            })
            .collect()
    }

    /// Advances the world by one physics step with every joint driven by the torque-limited
    /// motor law, solved implicitly, and returns what each motor delivered during the step.
    ///
    /// The law is evaluated at the end of the step (backward Euler):
    /// τ_i = clamp(kp·(q*_i − q⁺_i) + kd·(q̇*_i − q̇⁺_i) + τ_g,i(q), ±τmax), q⁺ = q + dt·q̇⁺,
    /// which is a box-constrained problem in the new velocities q̇⁺ (the joints are coupled
    /// through the mass matrix). It is solved by an active set over trial steps from the
    /// same saved state:
    ///
    /// * a joint in the free set gets rapier's implicit joint spring (stiffness kp, rest q*)
    ///   and implicit joint damping (kd), plus the explicit torque kd·q̇* + τ_g — together
    ///   exactly the unclamped law at the end of the step, solved with the multibody's full
    ///   mass matrix, so it is stable with the thesis' gains on a 1.5e-4 kg·m² wrist;
    /// * a joint whose end-of-step law exceeds τmax is moved to the clamped set and gets the
    ///   explicit constant ±τmax (sign of the law) and no spring or damping, and the step is
    ///   re-run. Since the unclamped implicit solution is the one that lands on the PD law,
    ///   delivering less than it, in the same direction, never overshoots the target;
    /// * a clamped joint whose law, at the re-run's end, no longer reaches ±τmax (through
    ///   the coupling, once other joints were clamped) goes back to the free set.
    ///
    /// This ends when no joint changes set (normally after the first trial: without
    /// saturation this is a single step), or after [`max_trials`] trials, when the last one
    /// is kept. Explicit torques are applied as equal and opposite torques about the joint
    /// axis z_{i−1} on the child and parent links, which is exactly the generalised force on
    /// joint i and nothing on the others.
    pub fn advance(
        &mut self,
        robot: &Robot,
        gains: &MotorGains,
        q_target: &[f64],
        qd_target: &[f64],
    ) -> Vec<Delivered> {
        let (q, _) = self.state();
        let gravity = if gains.gravity_comp {
            gravity_with(robot, &self.kin, &q)
        } else {
            vec![0.0; q.len()]
        };
        let saved = self.snapshot();
        let dt = self.dt;
        let mut clamp: Vec<Option<f64>> = vec![None; q.len()];
        let mut delivered = Vec::with_capacity(q.len());
        let trials = max_trials(q.len());
        for trial in 0..trials {
            if trial > 0 {
                self.restore(&saved);
            }
            self.drive(gains, &clamp, &gravity, q_target, qd_target);
            self.world.step();
            let (_, v) = self.state();
            delivered.clear();
            let mut changed = false;
            for i in 0..q.len() {
                let law = gains.kp * (q_target[i] - q[i] - dt * v[i])
                    + gains.kd * (qd_target[i] - v[i])
                    + gravity[i];
                delivered.push(match clamp[i] {
                    None => Delivered {
                        tau: law,
                        clamped: false,
                    },
                    Some(c) => Delivered {
                        tau: c,
                        clamped: true,
                    },
                });
                match clamp[i] {
                    None if law.abs() > gains.tau_max[i] => {
                        clamp[i] = Some(gains.tau_max[i].copysign(law));
                        changed = true;
                    }
                    Some(c) if law * c.signum() < gains.tau_max[i] * (1.0 - RELEASE_MARGIN) => {
                        clamp[i] = None;
                        changed = true;
                    }
                    _ => {}
                }
            }
            if !changed {
                break;
            }
        }
        delivered
    }

    /// The multibody's state: its links (joint coordinates, poses) and joint velocities.
    fn snapshot(&self) -> Snapshot {
        let mb = self.multibody();
        Snapshot {
            links: mb.links().copied().collect(),
            velocities: mb.generalized_velocity().iter().copied().collect(),
        }
    }

    /// Puts the multibody back to `saved` and the link bodies back to its poses, so that a
    /// step from here repeats the step from the snapshot bit for bit: rapier derives
    /// everything else (link-body velocities and mass properties, mass matrix, Jacobians) from
    /// these at the start of a step, and [`Self::drive`] reads the joint axes from the link
    /// bodies' poses.
    fn restore(&mut self, saved: &Snapshot) {
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(self.joints[0])
            .expect("joint exists");
        for (k, link) in saved.links.iter().enumerate() {
            *mb.link_mut(k).expect("link exists") = *link;
        }
        mb.generalized_velocity_mut()
            .iter_mut()
            .zip(&saved.velocities)
            .for_each(|(v, s)| *v = *s);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
    }

    /// The arm's multibody.
    fn multibody(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get(self.joints[0])
            .expect("joint exists")
            .0
    }

    /// The arm's multibody, mutably.
    fn multibody_mut(&mut self) -> &mut Multibody {
        self.world
            .multibody_joints
            .get_mut(self.joints[0])
            .expect("joint exists")
            .0
    }

    /// Sets up one trial step: joints with `clamp[i] = Some(τ)` get the explicit torque τ and
    /// no spring or damping; the others the implicit spring-damper and kd·q̇* + τ_g (see
    /// [`Self::advance`]).
    fn drive(
        &mut self,
        gains: &MotorGains,
        clamp: &[Option<f64>],
        gravity: &[f64],
        q_target: &[f64],
        qd_target: &[f64],
    ) {
        let ids: Vec<usize> = self
            .joints
            .iter()
            .map(|h| self.world.multibody_joints.get(*h).expect("joint exists").1)
            .collect();
        let mut explicit = vec![0.0f64; clamp.len()];
        let coords = self.coords.clone();
        {
            let mb = self.multibody_mut();
            for (i, &id) in ids.iter().enumerate() {
                let assembly = mb.link(id).expect("link exists").assembly_id();
                let (k, rest, d) = match clamp[i] {
                    Some(tau) => {
                        explicit[i] = tau;
                        (0.0, 0.0, 0.0)
                    }
                    None => {
                        explicit[i] = gains.kd * qd_target[i] + gravity[i];
                        (gains.kp, q_target[i], gains.kd)
                    }
                };
                mb.damping_mut()[assembly] = d as Real;
                mb.link_mut(id).expect("link exists").joint.set_spring(
                    coords[i],
                    k as Real,
                    rest as Real,
                );
            }
        }
        for h in &self.links {
            self.world.bodies[*h].reset_torques(true);
            self.world.bodies[*h].reset_forces(true);
        }
        for (i, tau) in explicit.iter().enumerate() {
            let child = self.links[i];
            let parent = if i == 0 {
                Pose::IDENTITY
            } else {
                *self.world.bodies[self.links[i - 1]].position()
            };
            let (local_axis, local_origin) = self.axes[i];
            let axis = parent.rotation * local_axis;
            if self.coords[i] == PRISMATIC_COORD {
                // A force pair along the axis at one point: the generalised force of this
                // joint and nothing on the others.
                let force = axis * (*tau as Real);
                let at = parent * local_origin;
                self.world.bodies[child].add_force_at_point(force, at, true);
                if i > 0 {
                    self.world.bodies[self.links[i - 1]].add_force_at_point(-force, at, true);
                }
            } else {
                let torque = axis * (*tau as Real);
                self.world.bodies[child].add_torque(torque, true);
                if i > 0 {
                    self.world.bodies[self.links[i - 1]].add_torque(-torque, true);
                }
            }
        }
    }
}
