//! Block stacking and Bandu: a top-down suction gripper picks and places objects on a table
//! (HUGE, Appendix C; the authors' `ravens_env_pick_or_place.py` over the Ravens
//! `StackBlocks` task, 3 blocks for stacking, 4 Bandu shapes for the castle).
//!
//! Both are one environment with two parameter presets ([`StackingParams`], [`BanduParams`]).
//!
//! # The primitive
//! The action is a continuous `(x, y)` in `[0.30, 0.70] x [-0.45, 0.45]` (clipped to it; a NaN
//! coordinate becomes the box's centre). The end effector moves to `(x, y)`, then:
//! - nothing held: it **picks** the topmost object under the suction cup, i.e. the object whose
//!   surface a vertical ray through `(x, y)`, or through one of four points
//!   [`StackingParams::suction_radius`] away from it, hits highest. A pick over bare table
//!   picks nothing (and the end effector still moves). The picked object is lifted straight up
//!   out of the scene: it keeps its `(x, y)` in the observation while held;
//! - something held: it **places** the held object with its centre at `(x, y)`: the object is
//!   set upright (its start orientation), dropped from [`StackingParams::drop_gap`] above the
//!   highest surface under its footprint (a vertical shape cast against the table and the other
//!   objects) and simulated.
//!
//! Every step then simulates (rapier3d, [`StackingParams::physics_hz`]) until every body has
//! been still for a few physics steps, at most [`StackingParams::max_settle_steps`] of them: a
//! block placed on a stack stays, one placed with its centre beyond the edge of the block under
//! it tips and falls, objects resting on a picked one fall. Rapier keeps objects from
//! interpenetrating (to within its 0.5 mm slop here).
//!
//! # Observation and goal
//! `[ee_x, ee_y, held, x_0, y_0, .., x_{n-1}, y_{n-1}, z_0, .., z_{n-1}]`, objects in stacking
//! order (object 0 is placed first, at the bottom). The goal space is the first `3 + 2n`
//! values, as in the original (its goal space is its whole observation: end effector, held
//! bit, objects' `(x, y)`). The heights `z_i` (object frame centres; a held object reports
//! [`CARRY_HEIGHT`]) are extra: a top-down `(x, y)` cannot tell the stack's order, and the
//! oracle, success and render read the state from the observation alone.
//!
//! Object `i` is **at its goal** when its `(x, y)` is within [`StackingParams::goal_threshold`]
//! of goal `i` *and* its height is within [`StackingParams::height_tolerance`] of the task's
//! [`PickPlaceObject::goal_height`] (the height it rests at in the finished structure: one block
//! on the table, the next on it, ...). Goal heights belong to the task, not to the goal vector
//! (which has no heights), so a relabelled goal is judged with the task's heights.
//!
//! Oracle (docs/PAPER.md, "Block stacking and Bandu"; the paper's (6) and (7)): for the first
//! object `i` in stacking order not at its goal,
//! `|ee - obj_i| + |obj_i - goal_i| + bonus * (n - i - 1)`; with all placed, the same for
//! `i = n - 1`. Success: the number of objects at their goals counted in stacking order up to
//! the first that is not, divided by `n`.
//!
//! # Simplifications
//! - Orientation is not observed (as in the original) and a place always sets the object
//!   upright in its start orientation; Ravens' suction keeps the object's orientation and the
//!   offset between cup and object centre from the pick, here the object's centre goes to `xy`.
//! - The arm is only a point; it never collides.
//! - Bandu's shapes are convex approximations of Ravens' kitting meshes (see [`ObjectShape`]).
//!
//! Stepping allocates inside rapier3d 0.36 (its solver's per-step scratch and new contacts) and
//! `reset` rebuilds the physics world (so that a reset is deterministic: no warm-start impulses
//! or contact caches survive an episode); `tests/step_cost.rs` measures and bounds it (with
//! busy pick-and-place actions: stacking about 30 allocations a step and 30 a reset, Bandu
//! about 170 a step and 400 a reset, its compound star and convex hulls costing most). The
//! oracle and success allocate nothing.

use std::f32::consts::{FRAC_PI_2, PI};

use rapier3d::parry;
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, PhysicsWorld, Pose, RigidBodyBuilder, RigidBodyHandle,
    Rotation, SharedShape, Vector,
};
use serde::{Deserialize, Serialize};

use crate::geometry::distance;
use crate::render::{
    canvas_to_rgb64, fill_circle, fill_polygon, fill_rect, stroke_polygon, white_canvas, WorldView,
};
use crate::validate::{finite, non_negative, positive};
use crate::{Action, ActionSpace, Env, EnvSpec, Rgb64};

/// The paper's episode length for block stacking (for configs).
pub const STACKING_HORIZON: usize = 10;
/// The paper's episode length for Bandu (for configs).
pub const BANDU_HORIZON: usize = 12;

/// The height (frame centre) the observation reports for a held object: lifted out of the scene.
pub const CARRY_HEIGHT: f32 = 0.3;
/// At most this many objects.
pub const MAX_OBJECTS: usize = 8;
/// A star's inner vertices lie at this fraction of its outer radius.
pub const STAR_INNER_RATIO: f32 = 0.5;

/// Colours of the render.
pub const TABLE_RGB: [u8; 3] = [225, 225, 225];
pub const EE_RGB: [u8; 3] = [40, 40, 40];
/// The paper's colours: red, green, blue (stacking); red, blue, green, yellow (Bandu).
pub const RED: [u8; 3] = [220, 20, 60];
pub const GREEN: [u8; 3] = [46, 139, 87];
pub const BLUE: [u8; 3] = [0, 110, 255];
pub const YELLOW: [u8; 3] = [235, 200, 0];

/// The rendered region of the table: the original's end-effector box `[0.25, 0.75] x [-0.5,
/// 0.5]`, seen from above and a little from the front (see [`PickPlace`]'s `render`).
pub const VIEW_X: [f32; 2] = [0.25, 0.75];
pub const VIEW_Y: [f32; 2] = [-0.5, 0.5];
/// Objects are drawn this many times their true size (a 5 cm block would be 3 pixels).
pub const DRAW_SCALE: f32 = 1.5;
/// Oblique projection: a point at height `z` is drawn `OBLIQUE * z` further up the picture
/// (towards +x), so that a stack shows its levels.
pub const OBLIQUE: f32 = 1.2;
/// Drawn height of the end effector (a dark disc with its shadow on the table).
pub const EE_DRAW_HEIGHT: f32 = 0.22;

/// Rapier's length unit: objects of centimetres, so tolerances of 0.5 mm (slop) and 2 mm
/// (contact prediction).
const LENGTH_UNIT: f32 = 0.1;
/// Rays and shape casts start this high above the table.
const CAST_TOP: f32 = 1.0;
/// A body counts as still below these speeds (m/s, rad/s).
const STILL_LINEAR: f32 = 0.01;
const STILL_ANGULAR: f32 = 0.1;
/// Settling ends after this many consecutive physics steps with every body still.
const STILL_STEPS: usize = 8;
/// Angular damping of every object (1/s). Rapier has no rolling resistance, so a cylinder
/// that topples onto its side rolled across the table for ever (regression: Bandu's cylinder
/// went 0.25 m further each step, until 3 m from the table's centre, and greedy policies that
/// stack in the wrong order threw the evaluation's distance from 3 to 8.7); this stands in.
const ROLLING_DAMPING: f32 = 5.0;
/// Half-size and half-thickness of the table slab (its top is at z = 0).
const TABLE_HALF: f32 = 1.5;
const TABLE_THICKNESS: f32 = 0.05;
/// Points of a drawn footprint at most (a cylinder's 16-gon).
const FOOTPRINT_POINTS: usize = 16;

/// Shapes of the objects. `half_extents` of [`PickPlaceObject`] give the bounding box
/// `[hx, hy, hz]` around the object's frame (its position).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectShape {
    /// A box (the stacking cubes, Bandu's block).
    Block,
    /// An upright cylinder of radius `hx` (= `hy`).
    Cylinder,
    /// An upright triangular prism; its footprint has corners `(-hx, -hy)`, `(hx, -hy)`,
    /// `(0, hy)`.
    TrianglePrism,
    /// An upright five-pointed star prism of outer radius `hx` (= `hy`), one tip along +x,
    /// inner corners at [`STAR_INNER_RATIO`] of it: a compound of five convex kites (centre,
    /// inner corner, tip, inner corner), so its points are really there.
    Star,
}

/// One object of the task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickPlaceObject {
    pub shape: ObjectShape,
    /// Half-size of its bounding box `[hx, hy, hz]` (upright, start orientation).
    pub half_extents: [f32; 3],
    /// Where it starts, resting on the table.
    pub start: [f32; 2],
    /// Its goal `(x, y)`.
    pub goal: [f32; 2],
    /// The height of its frame centre when it rests in the finished structure.
    pub goal_height: f32,
    /// Its colour in the render.
    pub rgb: [u8; 3],
}

/// Declares the parameter struct twice, with the same fields and different defaults (serde
/// fills missing fields from each type's own `Default`).
macro_rules! pick_place_params {
    ($( $(#[$doc:meta])* $field:ident : $ty:ty, )*) => {
        /// Everything that defines a pick-or-place task; missing fields take the paper's block
        /// stacking values ([`StackingParams::stacking`]).
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct StackingParams {
            $( $(#[$doc])* pub $field: $ty, )*
        }

        /// The same fields as [`StackingParams`]; missing fields take the paper's Bandu values
        /// ([`StackingParams::bandu`]).
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct BanduParams {
            $( $(#[$doc])* pub $field: $ty, )*
        }

        impl From<BanduParams> for StackingParams {
            fn from(p: BanduParams) -> Self {
                StackingParams { $( $field: p.$field, )* }
            }
        }

        impl From<StackingParams> for BanduParams {
            fn from(p: StackingParams) -> Self {
                BanduParams { $( $field: p.$field, )* }
            }
        }
    };
}

pick_place_params! {
    /// The objects, in stacking order (object 0 goes first, at the bottom).
    objects: Vec<PickPlaceObject>,
    /// The end effector's start (the original's `ee_init_pos`).
    ee_start: [f32; 2],
    /// The end-effector part of the final goal. Stacking: the stack's goal (the original's
    /// first-stacked object's goal). Bandu: the hand's start, a bare spot, so that the finished
    /// castle with the hand there is a state the hand can reach (a pick over bare table after
    /// the last place) and stay in; over the castle it could only end by placing.
    goal_ee: [f32; 2],
    /// The action box: actions are clipped to `[action_low, action_high]`.
    action_low: [f32; 2],
    action_high: [f32; 2],
    /// An object is at its goal within this `(x, y)` distance (docs/PAPER.md, "Block stacking and
    /// Bandu": 0.02).
    goal_threshold: f32,
    /// ... and within this of its goal height.
    height_tolerance: f32,
    /// The oracle's bonus per object still to place: the number of objects, as in the
    /// original (its distances, and the paper's Table D.10, are on that scale).
    bonus: f32,
    /// The suction cup's reach around the action point.
    suction_radius: f32,
    /// A placed object is dropped from this far above the surface under it.
    drop_gap: f32,
    /// Half-width of uniform boxes of start offsets for the objects' `(x, y)` (0: the
    /// original's fixed starts).
    start_noise: f32,
    /// Friction of objects and table (Ravens/pybullet's default: 0.5).
    friction: f32,
    /// Physics steps per simulated second (Ravens: 240).
    physics_hz: f32,
    /// Every step simulates at least this many and at most `max_settle_steps` physics steps.
    min_settle_steps: usize,
    max_settle_steps: usize,
    /// Rapier's solver iterations per physics step.
    solver_iterations: usize,
}

/// The stacking cubes' half-size (5 cm cubes).
const CUBE_HALF: f32 = 0.025;

impl StackingParams {
    /// Block stacking as in the paper: 3 cubes of 5 cm, red, green and blue in stacking order,
    /// all goals at (0.653125, 0.18125), on the table, on red, on green. Their starts are the
    /// original's, whose observation lists objects in the reverse of stacking order
    /// ((0.6125, -0.2), (0.4125, 0.0844), (0.5, 0.2), the last stacked first).
    pub fn stacking() -> Self {
        let goal = [0.653125, 0.18125];
        let cube = |start: [f32; 2], level: f32, rgb| PickPlaceObject {
            shape: ObjectShape::Block,
            half_extents: [CUBE_HALF; 3],
            start,
            goal,
            goal_height: CUBE_HALF * (1.0 + 2.0 * level),
            rgb,
        };
        StackingParams {
            objects: vec![
                cube([0.5, 0.2], 0.0, RED),
                cube([0.41249626, 0.08437618], 1.0, GREEN),
                cube([0.61249626, -0.2], 2.0, BLUE),
            ],
            ee_start: [0.4831041, 0.029937638],
            goal_ee: goal,
            action_low: [0.3, -0.45],
            action_high: [0.7, 0.45],
            goal_threshold: 0.02,
            height_tolerance: 0.01,
            bonus: 3.0,
            suction_radius: 0.005,
            drop_gap: 0.002,
            start_noise: 0.0,
            friction: 0.5,
            physics_hz: 240.0,
            min_settle_steps: 4,
            max_settle_steps: 480,
            solver_iterations: 8,
        }
    }

    /// Bandu's castle: a red cylinder and a blue triangular prism as pillars at (0.57, 0.2) and
    /// (0.57, 0.08), a green block bridging them at (0.57, 0.14), a yellow star on top, in that
    /// order (the paper's (7)). The original's observation lists them in reverse (star, block,
    /// triangle, cylinder) with goals (0.57, 0.14), (0.57, 0.14), (0.57, 0.08), (0.57, 0.2)
    /// and starts (0.6125, -0.2), (0.4125, 0.0844), (0.5, 0.2), (0.4125, -0.2). Sizes are not
    /// in the original (it scales Ravens' kitting meshes: x3 along the block, x1.5 up the
    /// pillars): here pillars 5 cm wide and 7.5 cm tall, a 5 x 15 x 5 cm block along y, a star
    /// 5 cm across and 5 cm tall.
    pub fn bandu() -> Self {
        let stacking = StackingParams::stacking();
        let pillar_half = [0.025, 0.025, 0.0375];
        let block_top = 2.0 * pillar_half[2] + 0.05;
        StackingParams {
            objects: vec![
                PickPlaceObject {
                    shape: ObjectShape::Cylinder,
                    half_extents: pillar_half,
                    start: [0.41249626, -0.2],
                    goal: [0.57, 0.2],
                    goal_height: pillar_half[2],
                    rgb: RED,
                },
                PickPlaceObject {
                    shape: ObjectShape::TrianglePrism,
                    half_extents: pillar_half,
                    start: [0.5, 0.2],
                    goal: [0.57, 0.08],
                    goal_height: pillar_half[2],
                    rgb: BLUE,
                },
                PickPlaceObject {
                    shape: ObjectShape::Block,
                    half_extents: [0.025, 0.075, 0.025],
                    start: [0.41249626, 0.08437618],
                    goal: [0.57, 0.14],
                    goal_height: block_top - 0.025,
                    rgb: GREEN,
                },
                PickPlaceObject {
                    shape: ObjectShape::Star,
                    half_extents: [0.025, 0.025, 0.025],
                    start: [0.61249626, -0.2],
                    goal: [0.57, 0.14],
                    goal_height: block_top + 0.025,
                    rgb: YELLOW,
                },
            ],
            goal_ee: stacking.ee_start,
            bonus: 4.0,
            ..stacking
        }
    }
}

impl Default for StackingParams {
    fn default() -> Self {
        StackingParams::stacking()
    }
}

impl Default for BanduParams {
    fn default() -> Self {
        StackingParams::bandu().into()
    }
}

impl BanduParams {
    /// Checks the parameters; the error names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        StackingParams::from(self.clone()).validate()
    }
}

impl StackingParams {
    /// Checks the parameters; the error names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        let n = self.objects.len();
        if n == 0 || n > MAX_OBJECTS {
            return Err(format!("objects: need 1 to {MAX_OBJECTS} objects, got {n}"));
        }
        finite("action_low", &self.action_low)?;
        finite("action_high", &self.action_high)?;
        if self.action_low[0] >= self.action_high[0] || self.action_low[1] >= self.action_high[1] {
            return Err(format!(
                "action_high: {:?} is not above action_low {:?} on both axes",
                self.action_high, self.action_low
            ));
        }
        finite("ee_start", &self.ee_start)?;
        finite("goal_ee", &self.goal_ee)?;
        positive("goal_threshold", self.goal_threshold)?;
        positive("height_tolerance", self.height_tolerance)?;
        non_negative("bonus", self.bonus)?;
        non_negative("suction_radius", self.suction_radius)?;
        non_negative("drop_gap", self.drop_gap)?;
        if self.drop_gap > 0.05 {
            return Err(format!(
                "drop_gap: {} m is a throw, not a place (at most 0.05)",
                self.drop_gap
            ));
        }
        non_negative("start_noise", self.start_noise)?;
        non_negative("friction", self.friction)?;
        positive("physics_hz", self.physics_hz)?;
        if self.physics_hz < 60.0 {
            return Err(format!(
                "physics_hz: {} is too coarse for resting contacts (at least 60)",
                self.physics_hz
            ));
        }
        if self.min_settle_steps == 0 {
            return Err("min_settle_steps: must be >= 1, got 0".into());
        }
        if self.max_settle_steps < self.min_settle_steps {
            return Err(format!(
                "max_settle_steps: {} is below min_settle_steps {}",
                self.max_settle_steps, self.min_settle_steps
            ));
        }
        if self.solver_iterations == 0 {
            return Err("solver_iterations: must be >= 1, got 0".into());
        }
        for (i, o) in self.objects.iter().enumerate() {
            let name = |field: &str| format!("objects[{i}].{field}");
            finite(&name("half_extents"), &o.half_extents)?;
            let [hx, hy, hz] = o.half_extents;
            if hx.min(hy).min(hz) <= 0.0 || hx.max(hy).max(hz) > 0.2 {
                return Err(format!(
                    "{}: {:?} must be in (0, 0.2]",
                    name("half_extents"),
                    o.half_extents
                ));
            }
            if matches!(o.shape, ObjectShape::Cylinder | ObjectShape::Star) && hx != hy {
                return Err(format!(
                    "{}: a {:?} needs hx = hy, got {:?}",
                    name("half_extents"),
                    o.shape,
                    o.half_extents
                ));
            }
            finite(&name("start"), &o.start)?;
            finite(&name("goal"), &o.goal)?;
            finite(&name("goal_height"), &[o.goal_height])?;
            if o.goal_height < hz - self.height_tolerance
                || o.goal_height + hz > CARRY_HEIGHT - self.height_tolerance
            {
                return Err(format!(
                    "{}: {} puts the object into the table or above the carry height",
                    name("goal_height"),
                    o.goal_height
                ));
            }
            // Starts: on the table, clear of the other objects' starts (bounding boxes with
            // their noise).
            let half = [hx + self.start_noise, hy + self.start_noise];
            if o.start[0].abs() + half[0] > TABLE_HALF || o.start[1].abs() + half[1] > TABLE_HALF {
                return Err(format!("{}: {:?} is off the table", name("start"), o.start));
            }
            for (j, other) in self.objects.iter().enumerate().take(i) {
                let oh = [
                    other.half_extents[0] + self.start_noise,
                    other.half_extents[1] + self.start_noise,
                ];
                if (o.start[0] - other.start[0]).abs() < half[0] + oh[0]
                    && (o.start[1] - other.start[1]).abs() < half[1] + oh[1]
                {
                    return Err(format!(
                        "{}: {:?} (with start_noise {}) can overlap objects[{j}]'s start",
                        name("start"),
                        o.start,
                        self.start_noise
                    ));
                }
            }
        }
        Ok(())
    }
}

/// An object's footprint outline in its own frame (drawn, and used by nothing physical).
#[derive(Clone, Copy, Debug)]
struct Footprint {
    points: [[f32; 2]; FOOTPRINT_POINTS],
    len: usize,
}

impl Footprint {
    fn of(shape: ObjectShape, half: [f32; 3]) -> Self {
        let mut points = [[0.0; 2]; FOOTPRINT_POINTS];
        let [hx, hy, _] = half;
        let len = match shape {
            ObjectShape::Block => {
                points[..4].copy_from_slice(&[[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]);
                4
            }
            ObjectShape::Cylinder => {
                for (k, p) in points.iter_mut().enumerate() {
                    let a = 2.0 * PI * k as f32 / FOOTPRINT_POINTS as f32;
                    *p = [hx * a.cos(), hy * a.sin()];
                }
                FOOTPRINT_POINTS
            }
            ObjectShape::TrianglePrism => {
                points[..3].copy_from_slice(&triangle_corners(hx, hy));
                3
            }
            ObjectShape::Star => {
                for (k, p) in points.iter_mut().take(10).enumerate() {
                    let r = if k.is_multiple_of(2) {
                        hx
                    } else {
                        hx * STAR_INNER_RATIO
                    };
                    let a = PI * k as f32 / 5.0;
                    *p = [r * a.cos(), r * a.sin()];
                }
                10
            }
        };
        Footprint { points, len }
    }

    /// The outline at `centre`, scaled by `scale` about it and shifted up the picture by
    /// `lift` (world units along +x), in the view's `(-y, x)` coordinates.
    fn placed(
        &self,
        centre: [f32; 2],
        scale: f32,
        lift: f32,
    ) -> ([[f32; 2]; FOOTPRINT_POINTS], usize) {
        let mut out = [[0.0; 2]; FOOTPRINT_POINTS];
        for (o, p) in out.iter_mut().zip(&self.points[..self.len]) {
            *o = view_coords([centre[0] + scale * p[0] + lift, centre[1] + scale * p[1]]);
        }
        (out, self.len)
    }
}

fn triangle_corners(hx: f32, hy: f32) -> [[f32; 2]; 3] {
    [[-hx, -hy], [hx, -hy], [0.0, hy]]
}

/// The picture's coordinates of a table point: right is -y, up is +x (the view from above
/// with the robot's base at the bottom edge).
#[inline]
fn view_coords(p: [f32; 2]) -> [f32; 2] {
    [-p[1], p[0]]
}

/// The collider of an object, in its body's frame.
fn object_collider(o: &PickPlaceObject, friction: f32) -> ColliderBuilder {
    let [hx, hy, hz] = o.half_extents;
    let builder = match o.shape {
        ObjectShape::Block => ColliderBuilder::cuboid(hx, hy, hz),
        // Parry's cylinders stand along y: turned a quarter about x they stand along z.
        ObjectShape::Cylinder => {
            ColliderBuilder::cylinder(hz, hx).rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
        }
        ObjectShape::TrianglePrism => {
            let c = triangle_corners(hx, hy);
            let points: Vec<Vector> = [-hz, hz]
                .iter()
                .flat_map(|&z| c.iter().map(move |p| Vector::new(p[0], p[1], z)))
                .collect();
            ColliderBuilder::convex_hull(&points).expect("a triangular prism is a convex hull")
        }
        ObjectShape::Star => {
            let outer = |k: usize| {
                let a = PI * k as f32 / 5.0;
                let r = if k.is_multiple_of(2) {
                    hx
                } else {
                    hx * STAR_INNER_RATIO
                };
                [r * a.cos(), r * a.sin()]
            };
            let kites = (0..5)
                .map(|tip| {
                    let corners = [
                        [0.0, 0.0],
                        outer((2 * tip + 9) % 10),
                        outer(2 * tip),
                        outer(2 * tip + 1),
                    ];
                    let points: Vec<Vector> = [-hz, hz]
                        .iter()
                        .flat_map(|&z| corners.iter().map(move |p| Vector::new(p[0], p[1], z)))
                        .collect();
                    let kite = SharedShape::convex_hull(&points).expect("a star's kite is convex");
                    (Pose::identity(), kite)
                })
                .collect();
            ColliderBuilder::compound(kites)
        }
    };
    builder.friction(friction).restitution(0.0)
}

/// The physics world with the table and the objects at their starts (plus offsets).
struct Scene {
    world: PhysicsWorld,
    table: ColliderHandle,
    bodies: Vec<RigidBodyHandle>,
    colliders: Vec<ColliderHandle>,
}

fn build_scene(p: &StackingParams, starts: &[[f32; 2]]) -> Scene {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    let ip = &mut world.integration_parameters;
    ip.dt = 1.0 / p.physics_hz;
    ip.length_unit = LENGTH_UNIT;
    ip.num_solver_iterations = p.solver_iterations;
    let table = world.insert_collider(
        ColliderBuilder::cuboid(TABLE_HALF, TABLE_HALF, TABLE_THICKNESS)
            .translation(Vector::new(0.0, 0.0, -TABLE_THICKNESS))
            .friction(p.friction)
            .restitution(0.0),
        None,
    );
    let mut bodies = Vec::with_capacity(p.objects.len());
    let mut colliders = Vec::with_capacity(p.objects.len());
    for (o, s) in p.objects.iter().zip(starts) {
        let (body, collider) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(s[0], s[1], o.half_extents[2]))
                .angular_damping(ROLLING_DAMPING),
            object_collider(o, p.friction),
        );
        bodies.push(body);
        colliders.push(collider);
    }
    Scene {
        world,
        table,
        bodies,
        colliders,
    }
}

/// The block stacking and Bandu environment (see the module docs).
pub struct PickPlace {
    params: StackingParams,
    spec: EnvSpec,
    scene: Scene,
    /// Start positions of the current episode.
    starts: Vec<[f32; 2]>,
    ee: [f32; 2],
    held: Option<usize>,
    goal: Vec<f32>,
    footprints: Vec<Footprint>,
    view: WorldView,
    background: tiny_skia::Pixmap,
}

impl std::fmt::Debug for PickPlace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PickPlace")
            .field("name", &self.spec.name)
            .field("ee", &self.ee)
            .field("held", &self.held)
            .finish_non_exhaustive()
    }
}

impl PickPlace {
    /// Block stacking for `params`, after [`StackingParams::validate`].
    pub fn stacking(params: StackingParams) -> Result<Self, String> {
        Self::new(
            params,
            "stacking",
            "A suction gripper stacks the blocks; which picture is closer to the finished \
             stack (red at the bottom, then green, then blue), counting the blocks still to \
             place?",
        )
    }

    /// Bandu for `params`, after [`BanduParams::validate`].
    pub fn bandu(params: BanduParams) -> Result<Self, String> {
        Self::new(
            params.into(),
            "bandu",
            "A suction gripper builds a castle: red cylinder and blue triangle as pillars, the \
             green block across them, the yellow star on top; which picture is closer to it, \
             counting the pieces still to place?",
        )
    }

    fn new(
        params: StackingParams,
        name: &'static str,
        description: &'static str,
    ) -> Result<Self, String> {
        params.validate()?;
        let p = &params;
        let n = p.objects.len();
        let starts: Vec<[f32; 2]> = p.objects.iter().map(|o| o.start).collect();
        let scene = build_scene(p, &starts);
        let mut goal = Vec::with_capacity(3 + 2 * n);
        goal.extend_from_slice(&[p.goal_ee[0], p.goal_ee[1], 0.0]);
        for o in &p.objects {
            goal.extend_from_slice(&o.goal);
        }
        let footprints = p
            .objects
            .iter()
            .map(|o| Footprint::of(o.shape, o.half_extents))
            .collect();
        let lift = OBLIQUE * (EE_DRAW_HEIGHT + 0.05);
        let view = WorldView::new(
            view_coords([VIEW_X[0], VIEW_Y[1]]),
            [-VIEW_Y[0], VIEW_X[1] + lift],
        );
        let mut background = white_canvas();
        fill_rect(
            &mut background,
            &view,
            view_coords([VIEW_X[0], VIEW_Y[1]]),
            view_coords([VIEW_X[1], VIEW_Y[0]]),
            TABLE_RGB,
        );
        Ok(PickPlace {
            spec: EnvSpec {
                name,
                description,
                obs_dim: 3 + 3 * n,
                goal_range: 0..3 + 2 * n,
                action_space: ActionSpace::Continuous {
                    low: p.action_low.to_vec(),
                    high: p.action_high.to_vec(),
                },
                num_subtasks: n,
            },
            scene,
            starts,
            ee: p.ee_start,
            held: None,
            goal,
            footprints,
            view,
            background,
            params,
        })
    }

    pub fn params(&self) -> &StackingParams {
        &self.params
    }

    pub fn num_objects(&self) -> usize {
        self.params.objects.len()
    }

    /// The end effector's `(x, y)`.
    pub fn ee(&self) -> [f32; 2] {
        self.ee
    }

    /// The held object, if any.
    pub fn held(&self) -> Option<usize> {
        self.held
    }

    /// Object `i`'s frame position `(x, y, z)` in the physics world (a held object keeps the
    /// pose it was picked at).
    pub fn object_position(&self, i: usize) -> [f32; 3] {
        let t = self.scene.world.bodies[self.scene.bodies[i]].translation();
        [t.x, t.y, t.z]
    }

    /// Object `i`'s orientation as a quaternion `[x, y, z, w]`.
    pub fn object_rotation(&self, i: usize) -> [f32; 4] {
        let r = self.scene.world.bodies[self.scene.bodies[i]].rotation();
        [r.x, r.y, r.z, r.w]
    }

    /// Puts object `i` at rest at `(x, y, z)`, upright in its start orientation (teleported, not
    /// checked against the others), e.g. to set up a state; a held object is let go first.
    pub fn set_object_position(&mut self, i: usize, position: [f32; 3]) {
        if self.held == Some(i) {
            self.held = None;
        }
        let pose = Pose::from_parts(
            Vector::new(position[0], position[1], position[2]),
            Rotation::IDENTITY,
        );
        let world = &mut self.scene.world;
        let rb = &mut world.bodies[self.scene.bodies[i]];
        rb.set_enabled(true);
        rb.set_position(pose, true);
        rb.set_linvel(Vector::ZERO, true);
        rb.set_angvel(Vector::ZERO, true);
        // Rapier moves a body's colliders only in its next physics step; picks and places cast
        // against the colliders, so a pick right after this must already see the new pose.
        let collider = &mut world.colliders[self.scene.colliders[i]];
        let local = collider
            .position_wrt_parent()
            .copied()
            .unwrap_or(Pose::IDENTITY);
        collider.set_position(pose * local);
    }

    /// The deepest interpenetration between two objects or an object and the table, in metres
    /// (0 when nothing overlaps). Held objects are out of the scene and do not count.
    pub fn max_penetration(&self) -> f32 {
        let world = &self.scene.world;
        let mut handles = [self.scene.table; MAX_OBJECTS + 1];
        let mut len = 1;
        for (i, &c) in self.scene.colliders.iter().enumerate() {
            if self.held != Some(i) {
                handles[len] = c;
                len += 1;
            }
        }
        let mut deepest = 0.0f32;
        for a in 0..len {
            for b in a + 1..len {
                let (ca, cb) = (&world.colliders[handles[a]], &world.colliders[handles[b]]);
                if let Ok(Some(c)) =
                    parry::query::contact(ca.position(), ca.shape(), cb.position(), cb.shape(), 0.0)
                {
                    deepest = deepest.max(-c.dist);
                }
            }
        }
        deepest
    }

    fn write_obs(&self, obs: &mut [f32]) {
        let n = self.num_objects();
        obs[0] = self.ee[0];
        obs[1] = self.ee[1];
        obs[2] = if self.held.is_some() { 1.0 } else { 0.0 };
        for i in 0..n {
            let p = self.object_position(i);
            obs[3 + 2 * i] = p[0];
            obs[4 + 2 * i] = p[1];
            obs[3 + 2 * n + i] = if self.held == Some(i) {
                CARRY_HEIGHT
            } else {
                p[2]
            };
        }
    }

    /// The object a pick at `xy` takes: the highest surface hit by the suction's rays.
    fn pick_target(&self, xy: [f32; 2]) -> Option<usize> {
        let r = self.params.suction_radius;
        let offsets = [[0.0, 0.0], [r, 0.0], [-r, 0.0], [0.0, r], [0.0, -r]];
        let world = &self.scene.world;
        let mut best: Option<(usize, f32)> = None;
        for (i, &c) in self.scene.colliders.iter().enumerate() {
            if self.held == Some(i) {
                continue;
            }
            let collider = &world.colliders[c];
            for o in offsets {
                let ray = parry::query::Ray::new(
                    Vector::new(xy[0] + o[0], xy[1] + o[1], CAST_TOP),
                    Vector::new(0.0, 0.0, -1.0),
                );
                if let Some(toi) =
                    collider
                        .shape()
                        .cast_ray(collider.position(), &ray, 2.0 * CAST_TOP, true)
                {
                    if best.is_none_or(|(_, t)| toi < t) {
                        best = Some((i, toi));
                    }
                }
            }
        }
        best.map(|(i, _)| i)
    }

    /// Drops held object `i` upright at `xy` onto whatever is under it.
    fn place(&mut self, i: usize, xy: [f32; 2]) {
        let world = &self.scene.world;
        let collider = &world.colliders[self.scene.colliders[i]];
        let local = collider
            .position_wrt_parent()
            .copied()
            .unwrap_or(Pose::IDENTITY);
        let top = Pose::from_translation(Vector::new(xy[0], xy[1], CAST_TOP));
        let shape_pose = top * local;
        let down = Vector::new(0.0, 0.0, -1.0);
        let options = parry::query::ShapeCastOptions::with_max_time_of_impact(2.0 * CAST_TOP);
        let mut fall = 2.0 * CAST_TOP;
        for (j, &c) in self.scene.colliders.iter().enumerate() {
            if j == i {
                continue;
            }
            let other = &world.colliders[c];
            if let Ok(Some(hit)) = parry::query::cast_shapes(
                &shape_pose,
                down,
                collider.shape(),
                other.position(),
                Vector::ZERO,
                other.shape(),
                options,
            ) {
                fall = fall.min(hit.time_of_impact);
            }
        }
        let table = &world.colliders[self.scene.table];
        if let Ok(Some(hit)) = parry::query::cast_shapes(
            &shape_pose,
            down,
            collider.shape(),
            table.position(),
            Vector::ZERO,
            table.shape(),
            options,
        ) {
            fall = fall.min(hit.time_of_impact);
        }
        let z = CAST_TOP - fall + self.params.drop_gap;
        self.set_object_position(i, [xy[0], xy[1], z]);
    }

    /// Simulates until every body has been still for a few physics steps (bounded).
    fn settle(&mut self) {
        let p = &self.params;
        let mut still = 0;
        for k in 0..p.max_settle_steps {
            self.scene.world.step();
            let world = &self.scene.world;
            let all_still = self.scene.bodies.iter().all(|&b| {
                let rb = &world.bodies[b];
                !rb.is_enabled()
                    || rb.is_sleeping()
                    || (rb.linvel().length() < STILL_LINEAR && rb.angvel().length() < STILL_ANGULAR)
            });
            still = if all_still { still + 1 } else { 0 };
            if k + 1 >= p.min_settle_steps && still >= STILL_STEPS {
                break;
            }
        }
    }

    /// The number of objects at their goals in stacking order, up to the first that is not.
    fn placed_prefix(&self, obs: &[f32], goal: &[f32]) -> usize {
        let n = self.num_objects();
        (0..n).take_while(|&i| self.at_goal(obs, goal, i)).count()
    }

    /// Whether object `i` of state `obs` is at its goal (see the module docs).
    pub fn at_goal(&self, obs: &[f32], goal: &[f32], i: usize) -> bool {
        let n = self.num_objects();
        let o = [obs[3 + 2 * i], obs[4 + 2 * i]];
        let g = [goal[3 + 2 * i], goal[4 + 2 * i]];
        let z = obs[3 + 2 * n + i];
        distance(o, g) < self.params.goal_threshold
            && (z - self.params.objects[i].goal_height).abs() < self.params.height_tolerance
    }

    /// Draws object `i`'s prism at `xy` from height `z - hz` to `z + hz`: darker sides, then
    /// its top face.
    fn draw_object(&self, canvas: &mut tiny_skia::Pixmap, i: usize, xy: [f32; 2], z: f32) {
        let o = &self.params.objects[i];
        let hz = o.half_extents[2];
        let side = o.rgb.map(|c| (c as f32 * 0.6) as u8);
        let (bottom, top) = ((z - hz).max(0.0), z + hz);
        // The sides as the swept outline, a pixel apart.
        let px = 1.0 / self.view.scale();
        let layers = (((top - bottom) * OBLIQUE / px).ceil() as usize).max(1);
        for k in 0..layers {
            let h = bottom + (top - bottom) * k as f32 / layers as f32;
            let (pts, len) = self.footprints[i].placed(xy, DRAW_SCALE, OBLIQUE * h);
            fill_polygon(canvas, &self.view, &pts[..len], side);
        }
        let (pts, len) = self.footprints[i].placed(xy, DRAW_SCALE, OBLIQUE * top);
        fill_polygon(canvas, &self.view, &pts[..len], o.rgb);
    }
}

impl Env for PickPlace {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore, obs: &mut [f32]) {
        use rand::Rng;
        let noise = self.params.start_noise;
        for (s, o) in self.starts.iter_mut().zip(&self.params.objects) {
            *s = o.start;
            if noise > 0.0 {
                s[0] += rng.gen_range(-noise..=noise);
                s[1] += rng.gen_range(-noise..=noise);
            }
        }
        self.scene = build_scene(&self.params, &self.starts);
        self.ee = self.params.ee_start;
        self.held = None;
        self.write_obs(obs);
    }

    /// # Panics
    /// On a discrete action, or a continuous one that is not 2D.
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) {
        let a = match action {
            Action::Continuous(a) => a,
            Action::Discrete(k) => panic!(
                "{} takes a continuous (x, y), got index {k}",
                self.spec.name
            ),
        };
        assert_eq!(a.len(), 2, "{} takes a 2D action", self.spec.name);
        let (lo, hi) = (self.params.action_low, self.params.action_high);
        let clip = |v: f32, d: usize| {
            if v.is_nan() {
                0.5 * (lo[d] + hi[d])
            } else {
                v.clamp(lo[d], hi[d])
            }
        };
        let xy = [clip(a[0], 0), clip(a[1], 1)];
        self.ee = xy;
        match self.held {
            None => {
                if let Some(i) = self.pick_target(xy) {
                    self.scene.world.bodies[self.scene.bodies[i]].set_enabled(false);
                    self.held = Some(i);
                }
            }
            Some(i) => self.place(i, xy),
        }
        self.settle();
        self.write_obs(obs);
    }

    fn final_goal(&self) -> &[f32] {
        &self.goal
    }

    /// The original compares the shaped oracle distance (the goal space holds no heights).
    fn close_to_goal(&self, obs: &[f32], goal: &[f32]) -> bool {
        self.oracle_distance(obs, goal) < crate::CLOSE_TO_GOAL
    }

    /// The structure built in stacking order: the first object not at its goal is picked
    /// where it lies and placed at its goal's `(x, y)`; what is held is the object lifted
    /// (its height the carry height) and goes to its own goal.
    fn demonstrate(&self, obs: &[f32], goal: &[f32], action: &mut [f32]) -> bool {
        let n = self.num_objects();
        let xy = |v: &[f32], i: usize| [v[3 + 2 * i], v[4 + 2 * i]];
        let target = if obs[2] > 0.5 {
            let held = (0..n)
                .find(|&i| obs[3 + 2 * n + i] >= CARRY_HEIGHT - 1e-3)
                .unwrap_or(0);
            xy(goal, held)
        } else {
            let next = self.placed_prefix(obs, goal).min(n - 1);
            xy(obs, next)
        };
        action[..2].copy_from_slice(&target);
        true
    }

    fn oracle_distance(&self, obs: &[f32], goal: &[f32]) -> f32 {
        let n = self.num_objects();
        let i = self.placed_prefix(obs, goal).min(n - 1);
        let ee = [obs[0], obs[1]];
        let o = [obs[3 + 2 * i], obs[4 + 2 * i]];
        let g = [goal[3 + 2 * i], goal[4 + 2 * i]];
        distance(ee, o) + distance(o, g) + self.params.bonus * (n - i - 1) as f32
    }

    fn success(&self, obs: &[f32], goal: &[f32]) -> f32 {
        self.placed_prefix(obs, goal) as f32 / self.num_objects() as f32
    }

    /// The goal space holds no heights, and a frontier goal's objects need not be at their
    /// goal heights, so `success` cannot say it: here the hand and every object are within
    /// `goal_threshold` of the goal's (x, y), holding as the goal holds.
    fn reached(&self, obs: &[f32], goal: &[f32]) -> bool {
        let xy = |v: &[f32], k: usize| [v[k], v[k + 1]];
        (obs[2] > 0.5) == (goal[2] > 0.5)
            && std::iter::once(0)
                .chain((0..self.num_objects()).map(|i| 3 + 2 * i))
                .all(|k| distance(xy(obs, k), xy(goal, k)) < self.params.goal_threshold)
    }

    /// The table from above, seen a little from the front (right is -y, up is +x, and a point
    /// at height `z` is drawn `OBLIQUE * z` further up): each object a prism in its colour
    /// ([`DRAW_SCALE`] times its size, upright), drawn lowest first so that a stack shows its
    /// levels; the goal's objects as outlines at their goal heights; the end effector a dark
    /// disc above its shadow, holding its object under it.
    fn render(&self, obs: &[f32], goal: Option<&[f32]>, out: &mut Rgb64) {
        let n = self.num_objects();
        let mut canvas = self.background.clone();
        let ee = [obs[0], obs[1]];
        let held = obs[2] > 0.5;
        // The end effector's shadow.
        fill_circle(
            &mut canvas,
            &self.view,
            view_coords(ee),
            0.012,
            [150, 150, 150],
        );
        if let Some(g) = goal {
            for i in 0..n {
                let o = &self.params.objects[i];
                let top = o.goal_height + o.half_extents[2];
                let (pts, len) = self.footprints[i].placed(
                    [g[3 + 2 * i], g[4 + 2 * i]],
                    DRAW_SCALE,
                    OBLIQUE * top,
                );
                stroke_polygon(&mut canvas, &self.view, &pts[..len], 1.0, o.rgb);
            }
        }
        // Objects on the table, lowest first (a held one is drawn under the end effector).
        let mut order = [0usize; MAX_OBJECTS];
        let mut len = 0;
        let mut held_index = None;
        for i in 0..n {
            let z = obs[3 + 2 * n + i];
            if held && z >= CARRY_HEIGHT - 1e-4 && held_index.is_none() {
                held_index = Some(i);
            } else {
                order[len] = i;
                len += 1;
            }
        }
        let order = &mut order[..len];
        order.sort_unstable_by(|&a, &b| obs[3 + 2 * n + a].total_cmp(&obs[3 + 2 * n + b]));
        for &i in order.iter() {
            self.draw_object(
                &mut canvas,
                i,
                [obs[3 + 2 * i], obs[4 + 2 * i]],
                obs[3 + 2 * n + i],
            );
        }
        let ee_lift = OBLIQUE * EE_DRAW_HEIGHT;
        if let Some(i) = held_index {
            let hz = self.params.objects[i].half_extents[2];
            self.draw_object(
                &mut canvas,
                i,
                [obs[3 + 2 * i], obs[4 + 2 * i]],
                EE_DRAW_HEIGHT - hz,
            );
        }
        fill_circle(
            &mut canvas,
            &self.view,
            view_coords([ee[0] + ee_lift, ee[1]]),
            0.02,
            EE_RGB,
        );
        canvas_to_rgb64(&canvas, out);
    }
}
