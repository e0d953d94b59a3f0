//! Pusher with two walls: a hand pushes a puck on a table around two walls to a goal (HUGE,
//! Appendix C; the authors' `sawyer_push_hard.py` with `assets/push_hard.xml`, configuration
//! `fixed_start_fixed_goal`).
//!
//! The original drives a Sawyer arm's end effector through a MuJoCo mocap weld: each action adds
//! `0.02 * action` to the mocap target, clipped to the hand box, and 20 x 0.002 s of simulation
//! follow. Seen from above only the hand's and the puck's `(x, y)` matter, so this is a 2D
//! rigid-body world (rapier2d), allocated once:
//! - the hand is a disc of the original's `ee_radius` 0.015, a dynamic body driven at the
//!   constant velocity that would carry it to its target within the step (a stiff weld); it is
//!   much heavier than the puck, so it pushes the puck along, while the fixed walls stop it;
//! - the puck is a disc of radius 0.02 (the xml's cylinder) that cannot turn (its inertia there
//!   is 1e7); the original's is heavy (100 kg) on a table with friction 1, so it stops within
//!   about a step when the hand leaves it: here it is damped during the step and its velocity
//!   is zeroed after every step, so it moves only while pushed;
//! - the two walls are boxes of half-size 0.025 x 0.15 at (-0.1, 0.5) and (0.1, 0.7) that block
//!   both; the original's thin border rails at x = +-0.24, y = 0.6 +- 0.14 (collision boxes
//!   lying on the table, below the hand) hold the puck in [`PusherParams::puck_arena`] and let
//!   the hand pass over.
//!
//! One deliberate difference: the original's mocap target accumulates the actions even while the
//! hand is stuck on a wall (and it is not observed), whereas here each step's target is the
//! hand's actual position plus the action, so the observation is the whole state.
//!
//! Stepping allocates only inside rapier 2d 0.36: about one small allocation per physics step
//! (its solver's per-step scratch), one more per physics step after the hand's velocity had to
//! be set again (pushing), and one when a contact begins; about 12 a step in all (measured in
//! `tests/step_cost.rs`). The pusher's own code, the oracle and success allocate nothing.

use rapier2d::prelude::{
    CoefficientCombineRule, ColliderBuilder, Group, InteractionGroups, InteractionTestMode,
    PhysicsWorld, RigidBodyBuilder, RigidBodyHandle, SpringCoefficients, Vector,
};
use serde::{Deserialize, Serialize};

use crate::geometry::{distance, Vec2};
use crate::render::{canvas_to_rgb64, fill_circle, fill_rect, white_canvas, WorldView};
use crate::validate::{finite, non_negative, positive};
use crate::{planar_direction, Action, ActionSpace, Env, EnvSpec, Rgb64};

/// Colours of the render: dark grey walls on a light grey table, a red puck, a blue hand, a green
/// goal (where the puck should go).
pub const WALL_RGB: [u8; 3] = [64, 64, 64];
pub const TABLE_RGB: [u8; 3] = [232, 232, 232];
pub const PUCK_RGB: [u8; 3] = [220, 40, 40];
pub const HAND_RGB: [u8; 3] = [30, 90, 230];
pub const GOAL_RGB: [u8; 3] = [20, 170, 60];

/// Drawn radii in world units (80 pixels a unit): a little larger than the true ones so that
/// each marker is a few pixels wide, the goal largest so it still shows around a puck on it.
pub const PUCK_DRAW_RADIUS: f32 = 0.025;
pub const HAND_DRAW_RADIUS: f32 = 0.02;
pub const GOAL_DRAW_RADIUS: f32 = 0.032;

/// The rendered region: the hand box with its start, `[-0.4, 0.4] x [0.4, 0.8]`.
pub const VIEW_MIN: [f32; 2] = [-0.4, 0.4];
pub const VIEW_MAX: [f32; 2] = [0.4, 0.8];

/// Rapier's length unit: its tolerances (0.005 slop, 0.02 contact prediction) are tuned for
/// objects of about a metre; these are centimetres, so tolerances of 0.5 mm and 2 mm.
const LENGTH_UNIT: f32 = 0.1;
/// Natural frequency of the contacts, far above a physics step's (250 Hz): effectively rigid.
const CONTACT_HZ: f32 = 1000.0;
/// Half-thickness of the fixed boxes that hold the puck in its arena.
const RAIL_HALF: f32 = 0.05;

const WALLS: Group = Group::GROUP_1;
const RAILS: Group = Group::GROUP_2;
const HAND: Group = Group::GROUP_3;
const PUCK: Group = Group::GROUP_4;

/// Everything that defines the pusher task. Missing fields take the paper's values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PusherParams {
    /// Each step's hand target is clipped to `[hand_low, hand_high]`.
    pub hand_low: [f32; 2],
    pub hand_high: [f32; 2],
    /// Hand displacement per axis of a full action in one step.
    pub step_size: f32,
    /// The hand's start; the original's lies outside the hand box (x = -0.35), so the first
    /// step's target is clipped back into it whatever the action.
    pub hand_start: [f32; 2],
    pub puck_start: [f32; 2],
    /// Half-width of uniform boxes of start offsets for the hand and the puck (0: deterministic,
    /// as the original's `fixed_start`).
    pub start_noise: f32,
    /// The goal state: hand and puck positions. Only the puck's part counts for success and the
    /// oracle; the original's goal hand lies 0.03 from the goal puck, inside it.
    pub goal_hand: [f32; 2],
    pub goal_puck: [f32; 2],
    /// Wall boxes `[centre_x, centre_y, half_width, half_height]`; they stop hand and puck.
    pub walls: Vec<[f32; 4]>,
    /// `[min_x, min_y, max_x, max_y]`: the region the puck's disc is held in (the inner faces of
    /// the original's rails); the hand is not held by it.
    pub puck_arena: [f32; 4],
    pub hand_radius: f32,
    pub puck_radius: f32,
    /// Masses; the hand must be much heavier to push the puck like the original's stiff weld.
    pub hand_mass: f32,
    pub puck_mass: f32,
    /// Friction between hand and puck (the original's geoms: 1). It makes a push stable: the
    /// puck goes along with the hand's disc instead of sliding off it.
    pub hand_friction: f32,
    /// Friction of the walls and rails (with hand or puck: the smaller of this and
    /// `hand_friction`). 0, as in four rooms, lets the hand and the puck slide along a wall
    /// instead of sticking to it when pushed into it at an angle (the original's geoms have 1).
    pub wall_friction: f32,
    /// Linear damping of the puck within a step, per second (its velocity is zeroed after
    /// every step anyway).
    pub puck_damping: f32,
    /// Simulated seconds per step (the original: 20 x 0.002).
    pub step_duration: f32,
    /// Physics steps per step.
    pub substeps: usize,
    /// Rapier's solver iterations per physics step.
    pub solver_iterations: usize,
    /// The oracle's way points `s0` (over the first wall) and `s1` (under the second).
    pub subgoals: [[f32; 2]; 2],
    /// The oracle adds `max(|puck - hand|, touch_floor)`.
    pub touch_floor: f32,
    /// Success when the puck is closer than this to the goal puck.
    pub success_threshold: f32,
}

impl Default for PusherParams {
    fn default() -> Self {
        PusherParams {
            hand_low: [-0.3, 0.45],
            hand_high: [0.3, 0.75],
            step_size: 0.02,
            hand_start: [-0.35, 0.45],
            puck_start: [-0.15, 0.55],
            start_noise: 0.0,
            goal_hand: [0.2, 0.52],
            goal_puck: [0.2, 0.55],
            walls: vec![[-0.1, 0.5, 0.025, 0.15], [0.1, 0.7, 0.025, 0.15]],
            puck_arena: [-0.23, 0.47, 0.23, 0.73],
            hand_radius: 0.015,
            puck_radius: 0.02,
            hand_mass: 3.0,
            puck_mass: 1.0,
            hand_friction: 1.0,
            wall_friction: 0.0,
            puck_damping: 20.0,
            step_duration: 0.04,
            substeps: 10,
            solver_iterations: 8,
            subgoals: [[-0.1, 0.7], [0.1, 0.5]],
            touch_floor: 0.05,
            success_threshold: 0.03,
        }
    }
}

/// Distance between two axis-aligned boxes given by centre and half-size (0 when they overlap).
fn box_gap(c1: Vec2, h1: Vec2, c2: Vec2, h2: Vec2) -> f32 {
    let gx = ((c1[0] - c2[0]).abs() - h1[0] - h2[0]).max(0.0);
    let gy = ((c1[1] - c2[1]).abs() - h1[1] - h2[1]).max(0.0);
    (gx * gx + gy * gy).sqrt()
}

impl PusherParams {
    /// Checks the parameters; the error names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        finite("hand_low", &self.hand_low)?;
        finite("hand_high", &self.hand_high)?;
        if self.hand_low[0] >= self.hand_high[0] || self.hand_low[1] >= self.hand_high[1] {
            return Err(format!(
                "hand_high: {:?} is not above hand_low {:?} on both axes",
                self.hand_high, self.hand_low
            ));
        }
        positive("step_size", self.step_size)?;
        non_negative("start_noise", self.start_noise)?;
        positive("hand_radius", self.hand_radius)?;
        positive("puck_radius", self.puck_radius)?;
        positive("hand_mass", self.hand_mass)?;
        positive("puck_mass", self.puck_mass)?;
        non_negative("hand_friction", self.hand_friction)?;
        non_negative("wall_friction", self.wall_friction)?;
        non_negative("puck_damping", self.puck_damping)?;
        positive("step_duration", self.step_duration)?;
        if self.substeps == 0 {
            return Err("substeps: must be >= 1, got 0".into());
        }
        // Rapier predicts contacts 2 mm ahead; a quarter of the hand's radius a physics step
        // stays well within the reach of its contacts.
        let per_substep = self.step_size / self.substeps as f32;
        let limit = 0.25 * self.hand_radius;
        if per_substep > limit {
            return Err(format!(
                "substeps: {} moves the hand {per_substep} a physics step, more than {limit}",
                self.substeps
            ));
        }
        if self.solver_iterations == 0 {
            return Err("solver_iterations: must be >= 1, got 0".into());
        }
        for (i, s) in self.subgoals.iter().enumerate() {
            finite(&format!("subgoals[{i}]"), s)?;
        }
        non_negative("touch_floor", self.touch_floor)?;
        positive("success_threshold", self.success_threshold)?;
        for (i, w) in self.walls.iter().enumerate() {
            finite(&format!("walls[{i}]"), w)?;
            if w[2] <= 0.0 || w[3] <= 0.0 {
                return Err(format!("walls[{i}]: half-sizes must be > 0, got {w:?}"));
            }
        }
        let a = self.puck_arena;
        finite("puck_arena", &a)?;
        if a[2] - a[0] <= 2.0 * self.puck_radius || a[3] - a[1] <= 2.0 * self.puck_radius {
            return Err(format!(
                "puck_arena: {a:?} is too small for a puck of radius {}",
                self.puck_radius
            ));
        }

        let n = self.start_noise;
        // A start region (the start with its noise box) that a disc of `radius` must clear the
        // walls in.
        let clear_of_walls = |name: &str, p: Vec2, half: f32, radius: f32| -> Result<(), String> {
            for (i, w) in self.walls.iter().enumerate() {
                let gap = box_gap(p, [half, half], [w[0], w[1]], [w[2], w[3]]);
                if gap < radius {
                    return Err(format!(
                        "{name}: ({}, {}) (with start_noise {half}) is {gap} from walls[{i}], \
                         closer than the radius {radius}",
                        p[0], p[1]
                    ));
                }
            }
            Ok(())
        };
        let in_arena = |name: &str, p: Vec2, half: f32| -> Result<(), String> {
            let r = self.puck_radius + half;
            if p[0] - r < a[0] || p[0] + r > a[2] || p[1] - r < a[1] || p[1] + r > a[3] {
                return Err(format!(
                    "{name}: ({}, {}) (with start_noise {half}) puts the puck outside \
                     puck_arena {a:?}",
                    p[0], p[1]
                ));
            }
            Ok(())
        };
        finite("hand_start", &self.hand_start)?;
        clear_of_walls("hand_start", self.hand_start, n, self.hand_radius)?;
        finite("puck_start", &self.puck_start)?;
        in_arena("puck_start", self.puck_start, n)?;
        clear_of_walls("puck_start", self.puck_start, n, self.puck_radius)?;
        let gap = box_gap(self.hand_start, [n, n], self.puck_start, [n, n]);
        if gap < self.hand_radius + self.puck_radius {
            return Err(format!(
                "puck_start: ({}, {}) can be {gap} from the hand's start, closer than \
                 hand_radius + puck_radius",
                self.puck_start[0], self.puck_start[1]
            ));
        }
        finite("goal_hand", &self.goal_hand)?;
        finite("goal_puck", &self.goal_puck)?;
        in_arena("goal_puck", self.goal_puck, 0.0)?;
        clear_of_walls("goal_puck", self.goal_puck, 0.0, self.puck_radius)?;
        Ok(())
    }
}

/// The pusher environment. Observation and goal: `(hand_x, hand_y, puck_x, puck_y)`.
pub struct Pusher {
    params: PusherParams,
    spec: EnvSpec,
    world: PhysicsWorld,
    hand: RigidBodyHandle,
    puck: RigidBodyHandle,
    goal: [f32; 4],
    view: WorldView,
    /// Table and walls, drawn once.
    background: tiny_skia::Pixmap,
}

impl std::fmt::Debug for Pusher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pusher")
            .field("params", &self.params)
            .field("hand", &self.hand_position())
            .field("puck", &self.puck_position())
            .finish_non_exhaustive()
    }
}

impl Default for Pusher {
    fn default() -> Self {
        Pusher::new(PusherParams::default()).expect("the default parameters are valid")
    }
}

#[inline]
fn vec2(v: Vector) -> Vec2 {
    [v.x, v.y]
}

impl Pusher {
    /// The environment for `params`, after [`PusherParams::validate`].
    pub fn new(params: PusherParams) -> Result<Self, String> {
        params.validate()?;
        let p = &params;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        let ip = &mut world.integration_parameters;
        ip.dt = p.step_duration / p.substeps as f32;
        ip.length_unit = LENGTH_UNIT;
        ip.num_solver_iterations = p.solver_iterations;
        // Rigid contacts: rapier's soft defaults (30 Hz, 60 Hz against fixed bodies) let the
        // hand, held to its motion every physics step, sink millimetres into a puck stuck on a
        // wall.
        ip.contact_softness = SpringCoefficients::new(CONTACT_HZ, 1.0);
        ip.static_contact_softness = SpringCoefficients::new(CONTACT_HZ, 1.0);

        let groups = |member: Group, filter: Group| {
            InteractionGroups::new(member, filter, InteractionTestMode::And)
        };
        for w in &p.walls {
            world.insert_collider(
                ColliderBuilder::cuboid(w[2], w[3])
                    .translation(Vector::new(w[0], w[1]))
                    .friction(p.wall_friction)
                    .friction_combine_rule(CoefficientCombineRule::Min)
                    .collision_groups(groups(WALLS, HAND | PUCK)),
                None,
            );
        }
        let a = p.puck_arena;
        let (cx, cy) = (0.5 * (a[0] + a[2]), 0.5 * (a[1] + a[3]));
        let (hx, hy) = (0.5 * (a[2] - a[0]) + 2.0 * RAIL_HALF, 0.5 * (a[3] - a[1]));
        let rails = [
            ([a[0] - RAIL_HALF, cy], [RAIL_HALF, hy + 2.0 * RAIL_HALF]),
            ([a[2] + RAIL_HALF, cy], [RAIL_HALF, hy + 2.0 * RAIL_HALF]),
            ([cx, a[1] - RAIL_HALF], [hx, RAIL_HALF]),
            ([cx, a[3] + RAIL_HALF], [hx, RAIL_HALF]),
        ];
        for (c, h) in rails {
            world.insert_collider(
                ColliderBuilder::cuboid(h[0], h[1])
                    .translation(Vector::new(c[0], c[1]))
                    .friction(p.wall_friction)
                    .friction_combine_rule(CoefficientCombineRule::Min)
                    .collision_groups(groups(RAILS, PUCK)),
                None,
            );
        }
        let (hand, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(p.hand_start[0], p.hand_start[1]))
                .lock_rotations()
                .can_sleep(false),
            ColliderBuilder::ball(p.hand_radius)
                .mass(p.hand_mass)
                .friction(p.hand_friction)
                .restitution(0.0)
                .collision_groups(groups(HAND, WALLS | PUCK)),
        );
        let (puck, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(p.puck_start[0], p.puck_start[1]))
                .lock_rotations()
                .linear_damping(p.puck_damping)
                .can_sleep(false),
            ColliderBuilder::ball(p.puck_radius)
                .mass(p.puck_mass)
                .friction(p.hand_friction)
                .restitution(0.0)
                .collision_groups(groups(PUCK, WALLS | RAILS | HAND)),
        );

        let view = WorldView::new(VIEW_MIN, VIEW_MAX);
        let mut background = white_canvas();
        fill_rect(
            &mut background,
            &view,
            [a[0], a[1]],
            [a[2], a[3]],
            TABLE_RGB,
        );
        for w in &p.walls {
            fill_rect(
                &mut background,
                &view,
                [w[0] - w[2], w[1] - w[3]],
                [w[0] + w[2], w[1] + w[3]],
                WALL_RGB,
            );
        }
        let goal = [
            p.goal_hand[0],
            p.goal_hand[1],
            p.goal_puck[0],
            p.goal_puck[1],
        ];
        Ok(Pusher {
            spec: EnvSpec {
                name: "pusher",
                description: "The blue hand pushes the red puck around the two walls; which \
                              picture has the puck closer to the green goal, counting the way \
                              around the walls?",
                obs_dim: 4,
                goal_range: 0..4,
                action_space: ActionSpace::Discrete { n: 9 },
                num_subtasks: 1,
            },
            world,
            hand,
            puck,
            goal,
            view,
            background,
            params,
        })
    }

    pub fn params(&self) -> &PusherParams {
        &self.params
    }

    pub fn hand_position(&self) -> [f32; 2] {
        vec2(self.world.bodies[self.hand].translation())
    }

    pub fn puck_position(&self) -> [f32; 2] {
        vec2(self.world.bodies[self.puck].translation())
    }

    /// Puts the hand and the puck at rest at the given positions (teleported, not checked
    /// against the walls), e.g. to replay a state.
    pub fn set_positions(&mut self, hand: [f32; 2], puck: [f32; 2]) {
        for (body, p) in [(self.hand, hand), (self.puck, puck)] {
            let rb = &mut self.world.bodies[body];
            rb.set_translation(Vector::new(p[0], p[1]), true);
            rb.set_linvel(Vector::ZERO, true);
        }
    }

    /// The oracle's puck path length from `puck` to `goal_puck` around the walls (docs/PAPER.md,
    /// "Pusher"): straight once past `s1`'s x, through `s1` between the walls,
    /// through `s0` and `s1` before the first wall.
    pub fn puck_path_length(&self, puck: [f32; 2], goal_puck: [f32; 2]) -> f32 {
        let [s0, s1] = self.params.subgoals;
        if puck[0] > s1[0] {
            distance(puck, goal_puck)
        } else if puck[0] > s0[0] {
            distance(puck, s1) + distance(s1, goal_puck)
        } else {
            distance(puck, s0) + distance(s0, s1) + distance(s1, goal_puck)
        }
    }

    fn write_obs(&self, obs: &mut [f32]) {
        let (h, p) = (self.hand_position(), self.puck_position());
        obs[..4].copy_from_slice(&[h[0], h[1], p[0], p[1]]);
    }

    /// One step: the hand heads for its current position plus `direction * step_size`
    /// (clipped to the hand box) at constant velocity over the step's physics steps.
    fn apply(&mut self, direction: [f32; 2]) {
        let p = &self.params;
        let hand = self.hand_position();
        let target = [
            (hand[0] + direction[0] * p.step_size).clamp(p.hand_low[0], p.hand_high[0]),
            (hand[1] + direction[1] * p.step_size).clamp(p.hand_low[1], p.hand_high[1]),
        ];
        let velocity = Vector::new(
            (target[0] - hand[0]) / p.step_duration,
            (target[1] - hand[1]) / p.step_duration,
        );
        for _ in 0..p.substeps {
            // Set again every physics step: the weld holds the hand to its motion against the
            // puck; only the walls stop it. (Only when changed: a mutable access queues the body
            // in rapier's modified list, which allocates at the next physics step.)
            if self.world.bodies[self.hand].linvel() != velocity {
                self.world.bodies[self.hand].set_linvel(velocity, true);
            }
            self.world.step();
        }
        for body in [self.hand, self.puck] {
            if self.world.bodies[body].linvel() != Vector::ZERO {
                self.world.bodies[body].set_linvel(Vector::ZERO, true);
            }
        }
    }
}

impl Env for Pusher {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore, obs: &mut [f32]) {
        use rand::Rng;
        let (mut hand, mut puck) = (self.params.hand_start, self.params.puck_start);
        let n = self.params.start_noise;
        if n > 0.0 {
            for v in hand.iter_mut().chain(puck.iter_mut()) {
                *v += rng.gen_range(-n..=n);
            }
        }
        self.set_positions(hand, puck);
        self.write_obs(obs);
    }

    /// # Panics
    /// On a discrete index outside `0..9`, or a continuous action that is not 2D.
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) {
        self.apply(planar_direction(action, "pusher"));
        self.write_obs(obs);
    }

    fn final_goal(&self) -> &[f32] {
        &self.goal
    }

    /// Pushes the puck along the oracle's route (over the first wall, under the second, to
    /// the goal), the hand kept just behind the puck on the line to the next waypoint; when
    /// it is on the wrong side it goes round the puck first, never through it.
    fn demonstrate(&self, obs: &[f32], goal: &[f32], action: &mut [f32]) -> bool {
        let p = &self.params;
        let (hand, puck) = ([obs[0], obs[1]], [obs[2], obs[3]]);
        let [s0, s1] = p.subgoals;
        // The oracle's route with corners cut wider: over the first wall (s0, a little
        // higher), right past its edge, down the channel between the walls, under the second
        // (s1), to the goal; which leg is read off where the puck is.
        let waypoint =
            if puck[0] < s0[0] - 0.005 || (puck[0] < s0[0] + 0.06 && puck[1] < s0[1] - 0.01) {
                [s0[0], s0[1] + 0.01]
            } else if puck[0] < s0[0] + 0.06 {
                [s0[0] + 0.07, s0[1]]
            } else if puck[0] < s1[0] - 0.04 && puck[1] > s1[1] + 0.035 {
                [s1[0] - 0.08, s1[1] + 0.02]
            } else if puck[0] < s1[0] - 0.03 {
                s1
            } else {
                [goal[2], goal[3]]
            };
        let sub = |a: [f32; 2], b: [f32; 2]| [a[0] - b[0], a[1] - b[1]];
        let along = sub(waypoint, puck);
        let norm = (along[0] * along[0] + along[1] * along[1]).sqrt().max(1e-6);
        let u = [along[0] / norm, along[1] / norm];
        let contact = p.hand_radius + p.puck_radius;
        let behind = [
            puck[0] - u[0] * (contact + 0.004),
            puck[1] - u[1] * (contact + 0.004),
        ];
        // Does the straight way from the hand to `to` keep clear of the puck?
        let clear = |to: [f32; 2]| {
            let way = sub(to, hand);
            let len2 = (way[0] * way[0] + way[1] * way[1]).max(1e-12);
            let rel = sub(puck, hand);
            let t = ((rel[0] * way[0] + rel[1] * way[1]) / len2).clamp(0.0, 1.0);
            // A hand already touching the puck may slide round it, not into it.
            let floor = (contact + 0.002).min(distance(hand, puck) - 1e-4);
            distance([hand[0] + t * way[0], hand[1] + t * way[1]], puck) > floor
        };
        let aim = if distance(hand, behind) < 0.015 {
            // In place: push, aiming a step further along the line.
            [
                behind[0] + u[0] * p.step_size,
                behind[1] + u[1] * p.step_size,
            ]
        } else {
            // Else round the puck on the hand's side: beside it and behind, or level with it.
            let rel = sub(hand, puck);
            let perp = if rel[0] * u[1] - rel[1] * u[0] > 0.0 {
                [u[1], -u[0]]
            } else {
                [-u[1], u[0]]
            };
            let out = contact + 0.015;
            let behind_side = [behind[0] + perp[0] * out, behind[1] + perp[1] * out];
            let side = [puck[0] + perp[0] * out, puck[1] + perp[1] * out];
            let wide = [puck[0] + perp[0] * 2.0 * out, puck[1] + perp[1] * 2.0 * out];
            [behind, behind_side, side]
                .into_iter()
                .find(|&to| clear(to))
                .unwrap_or(wide)
        };
        let mut best = (f32::INFINITY, 4);
        for k in 0..9 {
            let d = crate::grid_action_2d(k).expect("9 actions");
            let next = [
                (hand[0] + d[0] * p.step_size).clamp(p.hand_low[0], p.hand_high[0]),
                (hand[1] + d[1] * p.step_size).clamp(p.hand_low[1], p.hand_high[1]),
            ];
            let gap = distance(next, aim);
            if gap < best.0 - 1e-6 {
                best = (gap, k);
            }
        }
        action[0] = best.1 as f32;
        true
    }

    fn oracle_distance(&self, obs: &[f32], goal: &[f32]) -> f32 {
        let hand = [obs[0], obs[1]];
        let puck = [obs[2], obs[3]];
        let path = self.puck_path_length(puck, [goal[2], goal[3]]);
        path + distance(puck, hand).max(self.params.touch_floor)
    }

    fn success(&self, obs: &[f32], goal: &[f32]) -> f32 {
        if distance([obs[2], obs[3]], [goal[2], goal[3]]) < self.params.success_threshold {
            1.0
        } else {
            0.0
        }
    }

    fn render(&self, obs: &[f32], goal: Option<&[f32]>, out: &mut Rgb64) {
        let mut canvas = self.background.clone();
        if let Some(g) = goal {
            fill_circle(
                &mut canvas,
                &self.view,
                [g[2], g[3]],
                GOAL_DRAW_RADIUS,
                GOAL_RGB,
            );
        }
        fill_circle(
            &mut canvas,
            &self.view,
            [obs[2], obs[3]],
            PUCK_DRAW_RADIUS,
            PUCK_RGB,
        );
        fill_circle(
            &mut canvas,
            &self.view,
            [obs[0], obs[1]],
            HAND_DRAW_RADIUS,
            HAND_RGB,
        );
        canvas_to_rgb64(&canvas, out);
    }
}
