//! Sequential kitchen: an end effector opens the slide cabinet, then the microwave, then the
//! hinge cabinet (HUGE, Appendix C; the original is the d4rl Franka kitchen in MuJoCo).
//!
//! # The world
//! The original's coordinates (metres, z up, +y away from the robot, +x to its right), with its
//! handle key positions. A rigid-body world (rapier3d) without gravity:
//! - the end effector is a ball of [`KitchenParams::ee_radius`], a heavy dynamic body driven at
//!   the constant velocity that carries it to its target within the step (a stiff weld, as the
//!   pusher's hand): fixed cabinet bodies stop it, doors at their joint limits stop it, and it
//!   pushes free doors along;
//! - the **slide cabinet** (upper right) has a door on a prismatic joint along +x (0 closed,
//!   limits `[0, 0.44]`), with a vertical handle bar standing off its front; the end effector
//!   pushes the bar's left face to the right. Its working point is the original's key
//!   `(-0.12, 0.65, 2.6)`;
//! - the **microwave** (on the counter, left) has a door on a revolute joint about +z at its
//!   left edge (0 closed, limits `[-2.094, 0]`, opening negative as in the original); the
//!   door's free end is a lip reaching past the microwave's right side, and the end effector
//!   opens it by pushing the lip's back face towards the robot (-y), from beside the microwave.
//!   Its working point is the key `(-0.63, 0.48, 1.8)`;
//! - the **hinge cabinet** (upper left) has a door on a revolute joint about +z at its right
//!   edge (0 closed, limits `[0, 1.57]`, opening positive), with a lip past the cabinet's left
//!   side worked the same way; key `(-0.53, 0.65, 2.6)`.
//!
//! A pure push cannot pull a real handle, so the handles here are lips worked from behind;
//! the end effector's rotation and gripper of the original are not modelled. A closed door
//! rests against its cabinet's front (they collide, without friction), so leaning on a closed
//! door meets a fixed face rather than only the joint limit (rapier's joint limits give a few
//! millimetres under the heavy end effector); after every step the
//! doors' velocities are zeroed and each door is put exactly on its joint at its (clamped) joint
//! value, so a door moves only while pushed and the observation holds the whole state. (Leaning
//! on a door at a limit still moves it by up to a few millimetres or milliradians: rapier
//! resolves the squeeze between the driven ball, the door and the cabinet only approximately.)
//!
//! # Observation, actions, goal
//! The original's 13D layout: `[slide, hinge, microwave, done_slide, done_hinge, done_microwave,
//! qw, qx, qy, qz, ee_x, ee_y, ee_z]`: the three joint values, three task-done flags (in the
//! same order as the joints; each 1 when its task lies in the solved prefix of the sequence at
//! this state, computed from the joints, not latched), the end effector's orientation (MuJoCo's
//! `w, x, y, z`; constant identity here) and its position. The goal space is the whole
//! observation.
//!
//! Actions: the paper's 27 (end-effector translation discretised with granularity 3 per axis):
//! index `k` moves by [`KitchenParams::step_size`] times `([-1,0,1][k % 3], [-1,0,1][(k / 3) %
//! 3], [-1,0,1][k / 9])` ([`grid_action_3d`]), so 13 is the no-op; targets are clipped to the
//! end-effector box. (The authors' code used 15: 6 translations, 6 rotations, 2 gripper, no-op;
//! rotation and gripper have no counterpart here.) A continuous 3D action in `[-1, 1]^3` is also
//! accepted (clipped; NaN moves nowhere).
//!
//! # Oracle and success
//! Tasks in order slide (target 0.37, done within 0.1), microwave (-0.75, within 0.4), hinge
//! (1.45, within 1.0); targets come from the goal's joint values, thresholds and keys from the
//! task. For the first task `i` (of `n = 3`) not done, or `i = n - 1` when all are:
//! `|ee - key_i| + |joint_i - target_i| + bonus * (n - i - 1)` with `bonus = 5` (the paper's (5),
//! docs/PAPER.md, "Kitchen"). Success: the number of tasks done in order, up to the first that
//! is not, divided by 3.
//!
//! Stepping allocates inside rapier3d 0.36 only (its solver's per-physics-step scratch, new
//! contacts, the modified-body list after the doors are put back on their joints), and `reset`
//! rebuilds the physics world so that a reset is deterministic (no warm-start impulses or
//! contact caches survive an episode); `tests/step_cost.rs` measures and bounds it (about 15
//! allocations a step, resets every 100 steps included, and about 0.3 ms a step in release on
//! a shared 2-core machine). The oracle and success allocate nothing.

use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, Group, InteractionGroups, InteractionTestMode,
    PhysicsWorld, Pose, PrismaticJointBuilder, RevoluteJointBuilder, RigidBodyBuilder,
    RigidBodyHandle, Rotation, SpringCoefficients, Vector,
};
use serde::{Deserialize, Serialize};

use crate::render::{
    canvas_to_rgb64, fill_circle, fill_polygon, fill_rect, stroke_polygon, white_canvas, WorldView,
};
use crate::validate::{finite, positive};
use crate::{unit_clip, Action, ActionSpace, Env, EnvSpec, Rgb64};

/// The paper's episode length for the kitchen (Table F.4; their code's is 200: docs/PAPER.md,
/// "Kitchen").
pub const KITCHEN_HORIZON: usize = 100;
/// Number of actions (3 x 3 x 3 translations).
pub const NUM_ACTIONS: usize = 27;
/// The no-op's index.
pub const NOOP: usize = 13;

/// Observation indices.
pub const SLIDE: usize = 0;
pub const HINGE: usize = 1;
pub const MICROWAVE: usize = 2;
pub const DONE: usize = 3;
pub const QUAT: usize = 6;
pub const EE: usize = 10;
pub const OBS_DIM: usize = 13;
/// The obs index of each task's joint, in task order (slide, microwave, hinge).
pub const TASK_JOINTS: [usize; 3] = [SLIDE, MICROWAVE, HINGE];

/// Joint limits.
pub const SLIDE_LIMITS: [f32; 2] = [0.0, 0.44];
pub const MICROWAVE_LIMITS: [f32; 2] = [-2.094, 0.0];
pub const HINGE_LIMITS: [f32; 2] = [0.0, 1.57];

/// Fixed bodies `(min, max)` corners: the slide cabinet, the hinge cabinet, the microwave.
pub const SLIDE_BODY: ([f32; 3], [f32; 3]) = ([-0.10, 0.72, 2.45], [0.40, 1.0, 2.80]);
pub const HINGE_BODY: ([f32; 3], [f32; 3]) = ([-0.50, 0.62, 2.45], [-0.20, 1.0, 2.80]);
pub const MICROWAVE_BODY: ([f32; 3], [f32; 3]) = ([-1.00, 0.45, 1.62], [-0.66, 0.80, 1.98]);
/// The counter the microwave stands on (drawn only; the end-effector box keeps above it).
pub const COUNTER: ([f32; 2], [f32; 2]) = ([-1.1, 0.40], [0.5, 1.0]);

/// The slide door closed: `(min, max)`; it moves along +x by the joint value.
pub const SLIDE_DOOR: ([f32; 3], [f32; 3]) = ([-0.10, 0.70, 2.46], [0.15, 0.72, 2.79]);
/// The slide door's handle bar closed: `(min, max)`.
pub const SLIDE_HANDLE: ([f32; 3], [f32; 3]) = ([-0.09, 0.62, 2.52], [-0.07, 0.70, 2.68]);
/// Hinges `(x, y)` of the revolute doors, the doors' lengths from the hinge, and the doors'
/// vertical extents.
pub const MICROWAVE_HINGE: [f32; 2] = [-1.0, 0.44];
pub const MICROWAVE_DOOR_LENGTH: f32 = 0.40;
pub const MICROWAVE_DOOR_Z: [f32; 2] = [1.63, 1.97];
pub const HINGE_HINGE: [f32; 2] = [-0.20, 0.61];
pub const HINGE_DOOR_LENGTH: f32 = 0.38;
pub const HINGE_DOOR_Z: [f32; 2] = [2.46, 2.79];
/// Half-thickness of every door panel.
pub const DOOR_HALF_THICKNESS: f32 = 0.01;

/// Colours of the render.
pub const FLOOR_RGB: [u8; 3] = [235, 235, 235];
pub const COUNTER_RGB: [u8; 3] = [205, 185, 150];
pub const CABINET_RGB: [u8; 3] = [120, 120, 120];
pub const MICROWAVE_RGB: [u8; 3] = [70, 70, 70];
pub const SLIDE_DOOR_RGB: [u8; 3] = [240, 140, 20];
pub const MICROWAVE_DOOR_RGB: [u8; 3] = [20, 170, 60];
pub const HINGE_DOOR_RGB: [u8; 3] = [30, 90, 230];
pub const EE_RGB: [u8; 3] = [220, 30, 30];
pub const GOAL_RGB: [u8; 3] = [160, 0, 160];

/// The rendered region (top-down, +y up the picture): the end-effector box with the cabinets.
pub const VIEW_MIN: [f32; 2] = [-1.1, 0.1];
pub const VIEW_MAX: [f32; 2] = [0.6, 1.0];
/// Doors are drawn this thick (a real 2 cm is under a pixel).
const DOOR_DRAW_HALF: f32 = 0.035;

/// Rapier's length unit: tolerances of 0.5 mm (slop) and 2 mm (contact prediction).
const LENGTH_UNIT: f32 = 0.1;
/// Contacts stiffer than a physics step's frequency: effectively rigid.
const CONTACT_HZ: f32 = 1000.0;

/// The doors' friction is a velocity motor towards rest with this gain, capped at
/// [`KitchenParams::door_friction`].
const FRICTION_DAMPING: f32 = 1000.0;

const FIXED: Group = Group::GROUP_1;
const DOORS: Group = Group::GROUP_2;
const EFFECTOR: Group = Group::GROUP_3;

/// The 3D move of grid-discretised action `index` (granularity 3 per axis, the 2D convention
/// extended): `([-1,0,1][k % 3], [-1,0,1][(k / 3) % 3], [-1,0,1][k / 9])`, so 13 is the no-op.
/// `None` outside `0..27`.
pub fn grid_action_3d(index: usize) -> Option<[f32; 3]> {
    const LEVELS: [f32; 3] = [-1.0, 0.0, 1.0];
    (index < NUM_ACTIONS).then(|| {
        [
            LEVELS[index % 3],
            LEVELS[(index / 3) % 3],
            LEVELS[index / 9],
        ]
    })
}

/// The action index of a move with per-axis signs in `{-1, 0, 1}` (the inverse of
/// [`grid_action_3d`]).
pub fn action_of(signs: [i32; 3]) -> usize {
    let level = |s: i32| (s.signum() + 1) as usize;
    level(signs[0]) + 3 * level(signs[1]) + 9 * level(signs[2])
}

/// Everything that defines the kitchen task. Missing fields take the paper's values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KitchenParams {
    /// End-effector displacement per axis of a full action in one step.
    pub step_size: f32,
    /// End-effector targets are clipped to `[ee_low, ee_high]`.
    pub ee_low: [f32; 3],
    pub ee_high: [f32; 3],
    pub ee_start: [f32; 3],
    /// Half-width of a uniform box of offsets of the end effector's start (0: deterministic).
    pub start_noise: f32,
    pub ee_radius: f32,
    /// Much heavier than a door, like the original's stiff mocap weld.
    pub ee_mass: f32,
    pub door_mass: f32,
    /// Joint friction of the doors: the most force (N, slide) or torque (N m, hinges) a door
    /// resists motion with. It keeps a door from creeping when the end effector leans on it
    /// against its limit; a push on its handle overcomes it at once.
    pub door_friction: f32,
    /// Task targets in task order (slide, microwave, hinge), as in the final goal.
    pub targets: [f32; 3],
    /// A task is done when its joint is within this of its target (task order).
    pub thresholds: [f32; 3],
    /// The oracle's handle key positions (task order).
    pub keys: [[f32; 3]; 3],
    /// The oracle's bonus per task still to do (their code: 5).
    pub bonus: f32,
    /// Simulated seconds per step and physics steps per step.
    pub step_duration: f32,
    pub substeps: usize,
    pub solver_iterations: usize,
}

impl Default for KitchenParams {
    fn default() -> Self {
        KitchenParams {
            step_size: 0.04,
            ee_low: [-1.1, 0.1, 1.65],
            ee_high: [0.5, 0.95, 2.85],
            ee_start: [-0.4, 0.3, 2.2],
            start_noise: 0.0,
            ee_radius: 0.03,
            ee_mass: 20.0,
            door_mass: 1.0,
            door_friction: 2.0,
            targets: [0.37, -0.75, 1.45],
            thresholds: [0.1, 0.4, 1.0],
            keys: [[-0.12, 0.65, 2.6], [-0.63, 0.48, 1.8], [-0.53, 0.65, 2.6]],
            bonus: 5.0,
            step_duration: 0.08,
            substeps: 8,
            solver_iterations: 8,
        }
    }
}

impl KitchenParams {
    /// Checks the parameters; the error names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        positive("step_size", self.step_size)?;
        finite("ee_low", &self.ee_low)?;
        finite("ee_high", &self.ee_high)?;
        if (0..3).any(|d| self.ee_low[d] >= self.ee_high[d]) {
            return Err(format!(
                "ee_high: {:?} is not above ee_low {:?} on every axis",
                self.ee_high, self.ee_low
            ));
        }
        finite("ee_start", &self.ee_start)?;
        let n = self.start_noise;
        finite("start_noise", &[n])?;
        if n < 0.0 {
            return Err(format!("start_noise: must be >= 0, got {n}"));
        }
        if (0..3).any(|d| {
            self.ee_start[d] - n < self.ee_low[d] || self.ee_start[d] + n > self.ee_high[d]
        }) {
            return Err(format!(
                "ee_start: {:?} (with start_noise {n}) leaves the end-effector box",
                self.ee_start
            ));
        }
        positive("ee_radius", self.ee_radius)?;
        positive("ee_mass", self.ee_mass)?;
        positive("door_mass", self.door_mass)?;
        finite("door_friction", &[self.door_friction])?;
        if self.door_friction < 0.0 {
            return Err(format!(
                "door_friction: must be >= 0, got {}",
                self.door_friction
            ));
        }
        finite("targets", &self.targets)?;
        finite("thresholds", &self.thresholds)?;
        if self.thresholds.iter().any(|&t| t <= 0.0) {
            return Err(format!(
                "thresholds: must be > 0, got {:?}",
                self.thresholds
            ));
        }
        for (i, k) in self.keys.iter().enumerate() {
            finite(&format!("keys[{i}]"), k)?;
        }
        finite("bonus", &[self.bonus])?;
        if self.bonus < 0.0 {
            return Err(format!("bonus: must be >= 0, got {}", self.bonus));
        }
        positive("step_duration", self.step_duration)?;
        if self.substeps == 0 {
            return Err("substeps: must be >= 1, got 0".into());
        }
        // Within the reach of rapier's contacts: a quarter of the ball's radius a physics step.
        let per_substep = self.step_size / self.substeps as f32;
        if per_substep > 0.25 * self.ee_radius {
            return Err(format!(
                "substeps: {} moves the end effector {per_substep} a physics step, more than \
                 a quarter of ee_radius",
                self.substeps
            ));
        }
        if self.solver_iterations == 0 {
            return Err("solver_iterations: must be >= 1, got 0".into());
        }
        Ok(())
    }
}

/// The physics world and its handles.
struct Scene {
    world: PhysicsWorld,
    ee: RigidBodyHandle,
    /// Door bodies, in obs order (slide, hinge, microwave).
    doors: [RigidBodyHandle; 3],
}

fn cuboid(min: [f32; 3], max: [f32; 3]) -> ([f32; 3], ColliderBuilder) {
    let c = [
        0.5 * (min[0] + max[0]),
        0.5 * (min[1] + max[1]),
        0.5 * (min[2] + max[2]),
    ];
    let h = [
        0.5 * (max[0] - min[0]),
        0.5 * (max[1] - min[1]),
        0.5 * (max[2] - min[2]),
    ];
    (c, ColliderBuilder::cuboid(h[0], h[1], h[2]))
}

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

/// A revolute door's panel in its hinge frame: from the hinge along `dir` (+1: +x, -1: -x).
fn door_panel(dir: f32, length: f32, z: [f32; 2], mass: f32) -> ColliderBuilder {
    let half_z = 0.5 * (z[1] - z[0]);
    ColliderBuilder::cuboid(0.5 * length, DOOR_HALF_THICKNESS, half_z)
        .translation(Vector::new(0.5 * dir * length, 0.0, 0.0))
        .mass(mass)
}

/// The pose of door `j` (obs order) at joint value `q`.
fn door_pose(j: usize, q: f32) -> Pose {
    match j {
        SLIDE => {
            let (c, _) = cuboid(SLIDE_DOOR.0, SLIDE_DOOR.1);
            Pose::from_translation(Vector::new(c[0] + q, c[1], c[2]))
        }
        HINGE => Pose::from_parts(
            Vector::new(
                HINGE_HINGE[0],
                HINGE_HINGE[1],
                0.5 * (HINGE_DOOR_Z[0] + HINGE_DOOR_Z[1]),
            ),
            Rotation::from_rotation_z(q),
        ),
        _ => Pose::from_parts(
            Vector::new(
                MICROWAVE_HINGE[0],
                MICROWAVE_HINGE[1],
                0.5 * (MICROWAVE_DOOR_Z[0] + MICROWAVE_DOOR_Z[1]),
            ),
            Rotation::from_rotation_z(q),
        ),
    }
}

fn limits(j: usize) -> [f32; 2] {
    match j {
        SLIDE => SLIDE_LIMITS,
        HINGE => HINGE_LIMITS,
        _ => MICROWAVE_LIMITS,
    }
}

fn build_scene(p: &KitchenParams, ee: [f32; 3], joints: [f32; 3]) -> Scene {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::ZERO;
    let ip = &mut world.integration_parameters;
    ip.dt = p.step_duration / p.substeps as f32;
    ip.length_unit = LENGTH_UNIT;
    ip.num_solver_iterations = p.solver_iterations;
    ip.contact_softness = SpringCoefficients::new(CONTACT_HZ, 1.0);
    ip.static_contact_softness = SpringCoefficients::new(CONTACT_HZ, 1.0);

    let ground = world.insert_body(RigidBodyBuilder::fixed());
    for (min, max) in [SLIDE_BODY, HINGE_BODY, MICROWAVE_BODY] {
        let (c, b) = cuboid(min, max);
        world.insert_collider(
            b.translation(Vector::new(c[0], c[1], c[2]))
                .friction(0.0)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .collision_groups(groups(FIXED, EFFECTOR | DOORS)),
            Some(ground),
        );
    }

    let door_body = |pose: Pose| {
        RigidBodyBuilder::dynamic()
            .pose(pose)
            .linear_damping(5.0)
            .angular_damping(5.0)
            .can_sleep(false)
    };
    let door_collider = |b: ColliderBuilder| {
        b.friction(0.0)
            .friction_combine_rule(CoefficientCombineRule::Min)
            .restitution(0.0)
            .collision_groups(groups(DOORS, EFFECTOR | FIXED))
    };

    // Slide door: panel and handle bar on one body framed at the closed panel's centre.
    let slide = world.insert_body(door_body(door_pose(SLIDE, joints[SLIDE])));
    let (sc, panel) = cuboid(SLIDE_DOOR.0, SLIDE_DOOR.1);
    world.insert_collider(door_collider(panel.mass(0.8 * p.door_mass)), Some(slide));
    let (hc, bar) = cuboid(SLIDE_HANDLE.0, SLIDE_HANDLE.1);
    world.insert_collider(
        door_collider(
            bar.translation(Vector::new(hc[0] - sc[0], hc[1] - sc[1], hc[2] - sc[2]))
                .mass(0.2 * p.door_mass),
        ),
        Some(slide),
    );
    world.insert_impulse_joint(
        ground,
        slide,
        PrismaticJointBuilder::new(Vector::X)
            .local_anchor1(Vector::new(sc[0], sc[1], sc[2]))
            .local_anchor2(Vector::ZERO)
            .limits(SLIDE_LIMITS)
            .motor_velocity(0.0, FRICTION_DAMPING)
            .motor_max_force(p.door_friction),
    );

    // Revolute doors, framed at their hinges.
    let mut revolute = |j: usize, dir: f32, length: f32, z: [f32; 2]| {
        let body = world.insert_body(door_body(door_pose(j, joints[j])));
        world.insert_collider(
            door_collider(door_panel(dir, length, z, p.door_mass)),
            Some(body),
        );
        let anchor = door_pose(j, 0.0).translation;
        world.insert_impulse_joint(
            ground,
            body,
            RevoluteJointBuilder::new(Vector::Z)
                .local_anchor1(anchor)
                .local_anchor2(Vector::ZERO)
                .limits(limits(j))
                .motor_velocity(0.0, FRICTION_DAMPING)
                .motor_max_force(p.door_friction),
        );
        body
    };
    let hinge = revolute(HINGE, -1.0, HINGE_DOOR_LENGTH, HINGE_DOOR_Z);
    let microwave = revolute(MICROWAVE, 1.0, MICROWAVE_DOOR_LENGTH, MICROWAVE_DOOR_Z);

    let (ee_body, _) = world.insert(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(ee[0], ee[1], ee[2]))
            .lock_rotations()
            .can_sleep(false),
        ColliderBuilder::ball(p.ee_radius)
            .mass(p.ee_mass)
            .friction(0.0)
            .friction_combine_rule(CoefficientCombineRule::Min)
            .restitution(0.0)
            .collision_groups(groups(EFFECTOR, FIXED | DOORS)),
    );
    Scene {
        world,
        ee: ee_body,
        doors: [slide, hinge, microwave],
    }
}

/// The sequential kitchen environment (see the module docs).
pub struct Kitchen {
    params: KitchenParams,
    spec: EnvSpec,
    scene: Scene,
    goal: [f32; OBS_DIM],
    view: WorldView,
    /// Floor, counter, cabinet bodies and microwave, drawn once.
    background: tiny_skia::Pixmap,
}

impl std::fmt::Debug for Kitchen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Kitchen")
            .field("params", &self.params)
            .field("ee", &self.ee_position())
            .field("joints", &self.joints())
            .finish_non_exhaustive()
    }
}

impl Default for Kitchen {
    fn default() -> Self {
        Kitchen::new(KitchenParams::default()).expect("the default parameters are valid")
    }
}

impl Kitchen {
    /// The environment for `params`, after [`KitchenParams::validate`].
    pub fn new(params: KitchenParams) -> Result<Self, String> {
        params.validate()?;
        let scene = build_scene(&params, params.ee_start, [0.0; 3]);
        let mut goal = [0.0; OBS_DIM];
        for (i, &j) in TASK_JOINTS.iter().enumerate() {
            goal[j] = params.targets[i];
            goal[DONE + j] = 1.0;
        }
        goal[QUAT] = 1.0;
        goal[EE..].copy_from_slice(&params.keys[2]);
        let view = WorldView::new(VIEW_MIN, VIEW_MAX);
        let mut background = white_canvas();
        fill_rect(&mut background, &view, VIEW_MIN, VIEW_MAX, FLOOR_RGB);
        fill_rect(&mut background, &view, COUNTER.0, COUNTER.1, COUNTER_RGB);
        for (b, rgb) in [
            (SLIDE_BODY, CABINET_RGB),
            (HINGE_BODY, CABINET_RGB),
            (MICROWAVE_BODY, MICROWAVE_RGB),
        ] {
            fill_rect(
                &mut background,
                &view,
                [b.0[0], b.0[1]],
                [b.1[0], b.1[1]],
                rgb,
            );
        }
        Ok(Kitchen {
            spec: EnvSpec {
                name: "kitchen",
                description: "Seen from above, the red end effector opens the orange slide \
                              door (right), then the green microwave door (left), then the \
                              blue hinge door (middle); which picture is further along, \
                              counting the doors still to open?",
                obs_dim: OBS_DIM,
                goal_range: 0..OBS_DIM,
                action_space: ActionSpace::Discrete { n: NUM_ACTIONS },
                num_subtasks: 3,
            },
            scene,
            goal,
            view,
            background,
            params,
        })
    }

    pub fn params(&self) -> &KitchenParams {
        &self.params
    }

    pub fn ee_position(&self) -> [f32; 3] {
        let t = self.scene.world.bodies[self.scene.ee].translation();
        [t.x, t.y, t.z]
    }

    /// The joint values in obs order (slide, hinge, microwave), read from the door bodies.
    pub fn joints(&self) -> [f32; 3] {
        let bodies = &self.scene.world.bodies;
        let mut q = [0.0; 3];
        for (j, &h) in self.scene.doors.iter().enumerate() {
            let rb = &bodies[h];
            q[j] = if j == SLIDE {
                rb.translation().x - door_pose(SLIDE, 0.0).translation.x
            } else {
                let r = rb.rotation();
                2.0 * r.z.atan2(r.w)
            };
            // Wrap into (-pi, pi].
            if q[j] > std::f32::consts::PI {
                q[j] -= 2.0 * std::f32::consts::PI;
            }
        }
        q
    }

    /// Puts the end effector at `ee` and the doors at `joints` (obs order; clamped to their
    /// limits), all at rest (teleported, not checked against the cabinets), e.g. to set up or
    /// replay a state. It rebuilds the physics world, as `reset` does, so that no contact or
    /// joint impulses of the previous state carry over.
    pub fn set_state(&mut self, ee: [f32; 3], joints: [f32; 3]) {
        let mut q = [0.0; 3];
        for (j, v) in q.iter_mut().enumerate() {
            let [lo, hi] = limits(j);
            *v = joints[j].clamp(lo, hi);
        }
        self.scene = build_scene(&self.params, ee, q);
    }

    /// Whether task `i` (task order) is done in `obs` for the joint targets of `goal`.
    pub fn task_done(&self, obs: &[f32], goal: &[f32], i: usize) -> bool {
        let j = TASK_JOINTS[i];
        (obs[j] - goal[j]).abs() < self.params.thresholds[i]
    }

    /// The number of tasks done in order, up to the first that is not.
    pub fn done_prefix(&self, obs: &[f32], goal: &[f32]) -> usize {
        (0..3).take_while(|&i| self.task_done(obs, goal, i)).count()
    }

    fn write_obs(&self, obs: &mut [f32]) {
        let q = self.joints();
        obs[..3].copy_from_slice(&q);
        obs[QUAT..EE].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        obs[EE..OBS_DIM].copy_from_slice(&self.ee_position());
        let done = self.done_prefix(obs, &self.goal);
        for (i, &j) in TASK_JOINTS.iter().enumerate() {
            obs[DONE + j] = if i < done { 1.0 } else { 0.0 };
        }
    }

    /// One step: the end effector heads for its position plus `direction * step_size`
    /// (clipped to its box) at constant velocity; then doors are put back on their joints.
    fn apply(&mut self, direction: [f32; 3]) {
        let p = &self.params;
        let ee = self.ee_position();
        let mut v = [0.0; 3];
        for d in 0..3 {
            let target = (ee[d] + direction[d] * p.step_size).clamp(p.ee_low[d], p.ee_high[d]);
            v[d] = (target - ee[d]) / p.step_duration;
        }
        let velocity = Vector::new(v[0], v[1], v[2]);
        for _ in 0..p.substeps {
            // Set again every physics step (only when changed: a mutable access queues the body
            // in rapier's modified list, which allocates at the next physics step).
            if self.scene.world.bodies[self.scene.ee].linvel() != velocity {
                self.scene.world.bodies[self.scene.ee].set_linvel(velocity, true);
            }
            self.scene.world.step();
        }
        let world = &mut self.scene.world;
        if world.bodies[self.scene.ee].linvel() != Vector::ZERO {
            world.bodies[self.scene.ee].set_linvel(Vector::ZERO, true);
        }
        let q = self.joints();
        let world = &mut self.scene.world;
        for (j, &h) in self.scene.doors.iter().enumerate() {
            let [lo, hi] = limits(j);
            let pose = door_pose(j, q[j].clamp(lo, hi));
            let rb = &world.bodies[h];
            if *rb.position() != pose || rb.linvel() != Vector::ZERO || rb.angvel() != Vector::ZERO
            {
                let rb = &mut world.bodies[h];
                rb.set_position(pose, true);
                rb.set_linvel(Vector::ZERO, true);
                rb.set_angvel(Vector::ZERO, true);
            }
        }
    }

    /// The corners `(x, y)` of door `j` at joint value `q`, seen from above (drawn
    /// [`DOOR_DRAW_HALF`] thick).
    fn door_outline(j: usize, q: f32) -> [[f32; 2]; 4] {
        let t = DOOR_DRAW_HALF;
        match j {
            SLIDE => {
                let (lo, hi) = SLIDE_DOOR;
                let y = 0.5 * (lo[1] + hi[1]);
                [
                    [lo[0] + q, y - t],
                    [hi[0] + q, y - t],
                    [hi[0] + q, y + t],
                    [lo[0] + q, y + t],
                ]
            }
            _ => {
                let (h, dir, len) = if j == HINGE {
                    (HINGE_HINGE, -1.0, HINGE_DOOR_LENGTH)
                } else {
                    (MICROWAVE_HINGE, 1.0, MICROWAVE_DOOR_LENGTH)
                };
                let (s, c) = q.sin_cos();
                let at = |a: f32, b: f32| [h[0] + c * a - s * b, h[1] + s * a + c * b];
                [at(0.0, -t), at(dir * len, -t), at(dir * len, t), at(0.0, t)]
            }
        }
    }
}

impl Env for Kitchen {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore, obs: &mut [f32]) {
        use rand::Rng;
        let mut ee = self.params.ee_start;
        let n = self.params.start_noise;
        if n > 0.0 {
            for v in ee.iter_mut() {
                *v += rng.gen_range(-n..=n);
            }
        }
        self.scene = build_scene(&self.params, ee, [0.0; 3]);
        self.write_obs(obs);
    }

    /// # Panics
    /// On a discrete index outside `0..27`, or a continuous action that is not 3D.
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) {
        let direction = match action {
            Action::Discrete(k) => match grid_action_3d(k) {
                Some(d) => d,
                None => panic!("kitchen has {NUM_ACTIONS} actions, got index {k}"),
            },
            Action::Continuous(a) => {
                assert_eq!(a.len(), 3, "kitchen takes a 3D action");
                [unit_clip(a[0]), unit_clip(a[1]), unit_clip(a[2])]
            }
        };
        self.apply(direction);
        self.write_obs(obs);
    }

    fn final_goal(&self) -> &[f32] {
        &self.goal
    }

    /// The tasks in order, each as a person would: the slide cabinet from left of its handle,
    /// pushed right; the microwave and then the hinge cabinet from behind their lips, the
    /// end effector following the door's back as it opens. Which task and which leg is read
    /// off the joints and the end effector's place.
    fn demonstrate(&self, obs: &[f32], _goal: &[f32], action: &mut [f32]) -> bool {
        let p = &self.params;
        let e = [obs[EE], obs[EE + 1], obs[EE + 2]];
        let done = |task: usize| {
            (obs[TASK_JOINTS[task]] - p.targets[task]).abs() < p.thresholds[task] * 0.5
        };
        let step = p.step_size;
        let towards = |target: [f32; 3], band: f32| {
            let mut s = [0; 3];
            for d in 0..3 {
                let diff = target[d] - e[d];
                if diff.abs() > band {
                    s[d] = if diff > 0.0 { 1 } else { -1 };
                }
            }
            s
        };
        let near = |target: [f32; 3]| (0..3).all(|d| (target[d] - e[d]).abs() <= 0.5 * step);
        // Where the ball touches the back of a revolute door at angle `q`, near its free end.
        let behind_door = |j: usize, q: f32, z: f32| {
            let (h, dir, len) = if j == HINGE {
                (HINGE_HINGE, -1.0, HINGE_DOOR_LENGTH)
            } else {
                (MICROWAVE_HINGE, 1.0, MICROWAVE_DOOR_LENGTH)
            };
            let (s, c) = q.sin_cos();
            let (a, b) = (dir * (len - 0.03), DOOR_HALF_THICKNESS + p.ee_radius);
            [h[0] + c * a - s * b, h[1] + s * a + c * b, z]
        };
        let signs = if !done(0) {
            let approach = [-0.16, 0.66, 2.6];
            // The handle bar spans x -0.09 to -0.07 (SLIDE_HANDLE): the ball touches its left
            // face from x -0.12.
            if obs[SLIDE] < 0.01 && !near(approach) && e[0] < -0.125 {
                towards(approach, 0.5 * step)
            } else if obs[SLIDE] < 0.01 && e[0] > -0.05 {
                // Right of the handle with the door still closed: back round to its left.
                towards([-0.16, 0.60, 2.6], 0.5 * step)
            } else {
                let mut s = towards([e[0], 0.66, 2.6], 0.5 * step);
                s[0] = 1;
                s
            }
        } else if !done(1) {
            // Beside the microwave's right side, behind its door's lip, at the lip's height.
            let approach = [-0.55, 0.56, 1.8];
            let placed = (e[2] - 1.8).abs() < 0.03
                && (-0.66..-0.5).contains(&e[0])
                && (0.45..0.6).contains(&e[1]);
            if obs[MICROWAVE] > -0.02 && !near(approach) && !placed {
                towards(approach, 0.5 * step)
            } else {
                towards(behind_door(MICROWAVE, obs[MICROWAVE] - 0.3, 1.8), 0.01)
            }
        } else {
            // Left of the hinge cabinet, behind its door's lip.
            let approach = [-0.63, 0.74, 2.6];
            let placed = (e[2] - 2.6).abs() < 0.03
                && (-0.7..-0.5).contains(&e[0])
                && (0.62..0.8).contains(&e[1]);
            if obs[HINGE] < 0.02 && !near(approach) && !placed {
                towards(approach, 0.5 * step)
            } else {
                towards(behind_door(HINGE, obs[HINGE] + 0.3, 2.6), 0.01)
            }
        };
        action[0] = action_of(signs) as f32;
        true
    }

    fn oracle_distance(&self, obs: &[f32], goal: &[f32]) -> f32 {
        let i = self.done_prefix(obs, goal).min(2);
        let j = TASK_JOINTS[i];
        let k = self.params.keys[i];
        let e = &obs[EE..OBS_DIM];
        let to_key = ((e[0] - k[0]).powi(2) + (e[1] - k[1]).powi(2) + (e[2] - k[2]).powi(2)).sqrt();
        to_key + (obs[j] - goal[j]).abs() + self.params.bonus * (2 - i) as f32
    }

    fn success(&self, obs: &[f32], goal: &[f32]) -> f32 {
        self.done_prefix(obs, goal) as f32 / 3.0
    }

    /// The original compares the three joints and the end effector's position (not the done
    /// flags or the quaternion).
    fn close_to_goal(&self, obs: &[f32], goal: &[f32]) -> bool {
        let d2: f32 = [SLIDE, HINGE, MICROWAVE, EE, EE + 1, EE + 2]
            .iter()
            .map(|&k| (obs[k] - goal[k]).powi(2))
            .sum();
        d2.sqrt() < crate::CLOSE_TO_GOAL
    }

    /// Top-down: floor, counter, the grey cabinet bodies and the dark microwave; each door a
    /// coloured bar at its joint value; the goal's doors as purple outlines; the end effector a
    /// red disc that is larger the higher it is (from 2.5 cm drawn radius at the bottom of its
    /// box to 6 cm at the top), over a gauge of its height along the picture's left edge.
    fn render(&self, obs: &[f32], goal: Option<&[f32]>, out: &mut Rgb64) {
        let mut canvas = self.background.clone();
        let doors = [
            (SLIDE, SLIDE_DOOR_RGB),
            (HINGE, HINGE_DOOR_RGB),
            (MICROWAVE, MICROWAVE_DOOR_RGB),
        ];
        for (j, rgb) in doors {
            fill_polygon(&mut canvas, &self.view, &Self::door_outline(j, obs[j]), rgb);
        }
        if let Some(g) = goal {
            for (j, _) in doors {
                stroke_polygon(
                    &mut canvas,
                    &self.view,
                    &Self::door_outline(j, g[j]),
                    1.0,
                    GOAL_RGB,
                );
            }
        }
        let p = &self.params;
        let e = [obs[EE], obs[EE + 1], obs[EE + 2]];
        let h = ((e[2] - p.ee_low[2]) / (p.ee_high[2] - p.ee_low[2])).clamp(0.0, 1.0);
        // Height gauge: a dark bar up the left edge to the end effector's height.
        let gx = VIEW_MIN[0];
        let top = VIEW_MIN[1] + h * (VIEW_MAX[1] - VIEW_MIN[1]);
        fill_rect(
            &mut canvas,
            &self.view,
            [gx, VIEW_MIN[1]],
            [gx + 0.03, top],
            EE_RGB,
        );
        fill_circle(
            &mut canvas,
            &self.view,
            [e[0], e[1]],
            0.025 + 0.035 * h,
            EE_RGB,
        );
        canvas_to_rgb64(&canvas, out);
    }
}
