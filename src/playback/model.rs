//! The robot as a rapier3d multibody: one revolute joint per DH row, link bodies whose frames
//! are the DH frames, mass properties, the motor law and gravity compensation (§9).
//!
//! Frames: link body `i` (1-based) carries DH frame i, T_i = A_1⋯A_i with
//! A_i = Rot_z(θ_i + offset_i)·Trans_z(d_i)·Trans_x(a_i)·Rot_x(α_i); the fixed base body is
//! frame 0 at the origin, z up. rapier works in `f32`; everything this module hands out is
//! `f64` (metres, radians, seconds, N·m).

use rapier3d::prelude::{
    GenericJointBuilder, JointAxesMask, MassProperties, Multibody, MultibodyJointHandle,
    MultibodyLink, PhysicsWorld, Pose, Real, RigidBodyBuilder, RigidBodyHandle, Rotation, Vector,
};

use rapier3d::glamx::DVec3;

use crate::robot::{Joint, Robot};

/// Standard gravity, m/s², acting along −z (the robot frames are z-up).
pub const GRAVITY: f64 = 9.81;

/// Index of the revolute joint's free coordinate in rapier's spatial layout (`AngX`): a
/// multibody revolute joint rotates about the x axis of its joint frames.
const REVOLUTE_COORD: usize = 3;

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
}

/// Rotation taking rapier's revolute axis (x) onto the DH joint axis (z).
fn x_to_z() -> Rotation {
    Rotation::from_rotation_y(-std::f32::consts::FRAC_PI_2)
}

/// B_i = Trans_z(d)·Trans_x(a)·Rot_x(α): DH frame i seen from frame i−1 after the joint
/// rotation Rot_z(θ + offset).
fn dh_fixed_part(j: &Joint) -> Pose {
    Pose::from_parts(
        Vector::new(j.a as Real, 0.0, j.d as Real),
        Rotation::from_rotation_x(j.alpha as Real),
    )
}

/// Joint frame on the parent (frame i−1): origin on the axis, rapier's x along DH z, and the
/// constant offset folded in, so that coordinate q gives Rot_z(q + offset).
fn parent_joint_frame(j: &Joint) -> Pose {
    Pose::from_rotation(Rotation::from_rotation_z(j.offset as Real) * x_to_z())
}

/// Joint frame on the child (frame i): chosen so that
/// parent · F1 · Rot_x(q) · F2⁻¹ = parent · Rot_z(q + offset) · B_i.
fn child_joint_frame(j: &Joint) -> Pose {
    dh_fixed_part(j).inverse() * Pose::from_rotation(x_to_z())
}

/// Mass properties of a link in its DH frame: the robot's mass and centre of mass, and the
/// inertia of a solid cylinder of radius `radius` and length max(L, 2·radius) about that centre,
/// its axis along the chord from the previous joint's frame origin to this frame's origin
/// (L = |chord|). The robot description carries no inertia tensors, so this is the documented
/// stand-in: right order of magnitude for a UR5 tube, never singular.
fn link_mass_properties(j: &Joint, radius: f64) -> MassProperties {
    let chord = -dh_origin_of_previous(j);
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
        Vector::new(j.com[0] as Real, j.com[1] as Real, j.com[2] as Real),
        m as Real,
        Vector::new(axial as Real, transverse as Real, transverse as Real),
        Rotation::from_rotation_arc(Vector::X, dir),
    )
}

/// Origin of frame i−1 expressed in frame i: B_i⁻¹ · 0 = Rot_x(−α)·(−a, 0, −d).
pub(crate) fn dh_origin_of_previous(j: &Joint) -> DVec3 {
    rot_x_inv(j.alpha, DVec3::new(-j.a, 0.0, -j.d))
}

/// The point o_{i−1} + d·z_{i−1} (where the d offset ends and the a offset starts) in frame i:
/// Rot_x(−α)·(−a, 0, 0).
pub(crate) fn dh_corner(j: &Joint) -> DVec3 {
    rot_x_inv(j.alpha, DVec3::new(-j.a, 0.0, 0.0))
}

fn rot_x_inv(alpha: f64, v: DVec3) -> DVec3 {
    let (s, c) = alpha.sin_cos();
    DVec3::new(v.x, c * v.y + s * v.z, -s * v.y + c * v.z)
}

/// Joint torques that hold configuration `q` (rad) still against gravity, N·m:
/// τ_i = −Σ_{k ≥ i} (z_{i−1} × (c_k − o_{i−1})) · (m_k g), g = (0, 0, −9.81) m/s², with c_k the
/// world centre of mass of link k and z_{i−1}, o_{i−1} the axis and origin of frame i−1.
/// This is −J_comᵀ·(m g) summed over links, from the robot description alone.
pub fn gravity_torques(robot: &Robot, q: &[f64]) -> Vec<f64> {
    let frames = robot.frames(q);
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
            let (z, o) = if i == 0 {
                ([0.0, 0.0, 1.0], [0.0; 3])
            } else {
                let f = &frames[i - 1];
                ([f[0][2], f[1][2], f[2][2]], [f[0][3], f[1][3], f[2][3]])
            };
            let mut tau = 0.0;
            for (c, j) in coms.iter().zip(&robot.joints).skip(i) {
                let r = [c[0] - o[0], c[1] - o[1], c[2] - o[2]];
                let zxr = [
                    z[1] * r[2] - z[2] * r[1],
                    z[2] * r[0] - z[0] * r[2],
                    z[0] * r[1] - z[1] * r[0],
                ];
                tau -= j.mass * (zxr[0] * g[0] + zxr[1] * g[1] + zxr[2] * g[2]);
            }
            tau
        })
        .collect()
}

/// The motor law at one state, without applying it.
pub(crate) fn motor_law(
    robot: &Robot,
    gains: &MotorGains,
    q: &[f64],
    qd: &[f64],
    q_target: &[f64],
    qd_target: &[f64],
) -> Vec<MotorOutput> {
    let gravity = if gains.gravity_comp {
        gravity_torques(robot, q)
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
    /// radius sizes its link's inertia stand-in (see [`link_mass_properties`]).
    pub fn new(robot: &Robot, dt: f64) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -GRAVITY as Real);
        world.integration_parameters.dt = dt as Real;
        // With no contacts and no joint constraints the solver iterations only split `dt`
        // into internal substeps; one iteration makes `dt` the real integration step.
        world.integration_parameters.num_solver_iterations = 1;

        let base = world.bodies.insert(RigidBodyBuilder::fixed());
        let mut parent = base;
        let mut links = Vec::with_capacity(robot.dof());
        let mut joints = Vec::with_capacity(robot.dof());
        for j in &robot.joints {
            let body = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .can_sleep(false)
                    .additional_mass_properties(link_mass_properties(j, j.radius)),
            );
            let data = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(parent_joint_frame(j))
                .local_frame2(child_joint_frame(j))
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
            disp[link.assembly_id()] = target - link.joint().coords()[REVOLUTE_COORD];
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
        for h in &self.joints {
            let (mb, id) = self.world.multibody_joints.get(*h).expect("joint exists");
            let link = mb.link(id).expect("link exists");
            q.push(link.joint().coords()[REVOLUTE_COORD] as f64);
            qd.push(mb.generalized_velocity()[link.assembly_id()] as f64);
        }
        (q, qd)
    }

    /// World poses of the link bodies (DH frames 1..=M).
    pub fn link_poses(&self) -> Vec<Pose> {
        self.links
            .iter()
            .map(|h| *self.world.bodies[*h].position())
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
            gravity_torques(robot, &q)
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
                    REVOLUTE_COORD,
                    k as Real,
                    rest as Real,
                );
            }
        }
        for h in &self.links {
            self.world.bodies[*h].reset_torques(true);
        }
        for (i, tau) in explicit.iter().enumerate() {
            let child = self.links[i];
            let axis = if i == 0 {
                Vector::Z
            } else {
                *self.world.bodies[self.links[i - 1]].rotation() * Vector::Z
            };
            let torque = axis * (*tau as Real);
            self.world.bodies[child].add_torque(torque, true);
            if i > 0 {
                self.world.bodies[self.links[i - 1]].add_torque(-torque, true);
            }
        }
    }
}
