//! Four rooms: a point agent walks from the bottom-right room through three narrow doors to a
//! goal in the top-right room (HUGE, Appendix C; the authors' `room_world` `FourRoom`).
//!
//! The original is a MuJoCo point mass: one motor per axis (control in `[-1, 1]`, damping 1, mass
//! 0.01, so a time constant of 0.01 s) stepped 5 x 0.01 s per action. Its velocity settles within
//! a step and is not observed, so a kinematic model is faithful: each action moves the agent by
//! `step_size` per axis. A diagonal therefore moves `step_size * sqrt(2)`, as in the original,
//! where each axis has its own motor; it is not normalised. Contacts are frictionless
//! (`condim=1`), so the agent slides along walls ([`crate::geometry::slide_move`]).

use serde::{Deserialize, Serialize};

use crate::geometry::{distance, slide_move, Aabb, Capsule, Vec2};
use crate::render::{canvas_to_rgb64, draw_capsules, fill_circle, white_canvas, WorldView};
use crate::{planar_direction, Action, ActionSpace, Env, EnvSpec, Rgb64};

/// Colours of the render: dark grey walls, a blue agent, a green goal.
pub const WALL_RGB: [u8; 3] = [64, 64, 64];
pub const AGENT_RGB: [u8; 3] = [30, 90, 230];
pub const GOAL_RGB: [u8; 3] = [20, 170, 60];

/// Drawn radii in world units. The agent's true radius (0.01) would be half a pixel; these make
/// both markers a few pixels wide, the goal a little larger so that it still shows as a ring
/// around an agent standing on it.
pub const AGENT_DRAW_RADIUS: f32 = 0.035;
pub const GOAL_DRAW_RADIUS: f32 = 0.05;

/// The action index of no move ([`crate::grid_action_2d`]: x and y levels 0).
const STAND_STILL: usize = 4;

/// Rooms in chain order (index into the door chain).
const BOTTOM_RIGHT: usize = 0;
const BOTTOM_LEFT: usize = 1;
const TOP_LEFT: usize = 2;
const TOP_RIGHT: usize = 3;

/// Everything that defines the four-rooms task. Missing fields take the paper's values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FourRoomsParams {
    /// Wall centre lines `[x0, y0, x1, y1]`; each wall is a capsule of `wall_radius`.
    pub walls: Vec<[f32; 4]>,
    pub wall_radius: f32,
    /// The arena is `[-arena_half_size, arena_half_size]^2`.
    pub arena_half_size: f32,
    /// The arena's border walls are capsules of this radius centred on the arena's edges (the
    /// original's `make_borders`), so the agent's centre stays within
    /// `arena_half_size - border_wall_radius - agent_radius` of the origin.
    pub border_wall_radius: f32,
    pub agent_radius: f32,
    pub start: [f32; 2],
    /// Half-width of a uniform box of start offsets (0: deterministic start). The original had
    /// 0.05 here, commented out.
    pub start_noise: f32,
    pub goal: [f32; 2],
    /// Displacement per axis of a full action in one step.
    pub step_size: f32,
    /// Success when the oracle distance to the goal is below this.
    pub success_threshold: f32,
    /// Doors the oracle routes through, in chain order: bottom-right|bottom-left,
    /// bottom-left|top-left, top-left|top-right.
    pub doors: [[f32; 2]; 3],
}

impl Default for FourRoomsParams {
    fn default() -> Self {
        FourRoomsParams {
            walls: vec![
                [-0.6, 0.0, -0.35, 0.0],
                [-0.25, 0.0, 0.25, 0.0],
                [0.0, 0.0, 0.6, 0.0],
                [0.0, -0.6, 0.0, -0.35],
                [0.0, -0.25, 0.0, 0.25],
                [0.0, 0.35, 0.0, 0.6],
            ],
            wall_radius: 0.03,
            arena_half_size: 0.6,
            border_wall_radius: 0.03,
            agent_radius: 0.01,
            start: [0.4, -0.4],
            start_noise: 0.0,
            goal: [0.25, 0.25],
            step_size: 0.05,
            success_threshold: 0.05,
            doors: [[0.0, -0.3], [-0.3, 0.0], [0.0, 0.3]],
        }
    }
}

impl FourRoomsParams {
    /// Checks the parameters; the error names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        fn finite(name: &str, values: &[f32]) -> Result<(), String> {
            match values.iter().find(|v| !v.is_finite()) {
                Some(v) => Err(format!("{name}: {v} is not a finite number")),
                None => Ok(()),
            }
        }
        fn positive(name: &str, v: f32) -> Result<(), String> {
            finite(name, &[v])?;
            if v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name}: must be > 0, got {v}"))
            }
        }
        fn non_negative(name: &str, v: f32) -> Result<(), String> {
            finite(name, &[v])?;
            if v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{name}: must be >= 0, got {v}"))
            }
        }

        positive("arena_half_size", self.arena_half_size)?;
        positive("wall_radius", self.wall_radius)?;
        non_negative("border_wall_radius", self.border_wall_radius)?;
        positive("agent_radius", self.agent_radius)?;
        non_negative("start_noise", self.start_noise)?;
        positive("step_size", self.step_size)?;
        positive("success_threshold", self.success_threshold)?;
        if self.step_size > self.arena_half_size {
            return Err(format!(
                "step_size: {} is larger than arena_half_size {}",
                self.step_size, self.arena_half_size
            ));
        }
        let free = self.free_bounds();
        if free.min[0] > free.max[0] {
            return Err(format!(
                "arena_half_size: {} leaves no room for border_wall_radius {} + agent_radius {}",
                self.arena_half_size, self.border_wall_radius, self.agent_radius
            ));
        }
        for (i, wall) in self.walls.iter().enumerate() {
            finite(&format!("walls[{i}]"), wall)?;
        }
        let walls = self.capsules();
        let clearance = self.wall_radius + self.agent_radius;
        let check_free = |name: &str, p: [f32; 2]| -> Result<(), String> {
            finite(name, &p)?;
            if !free.contains(p) {
                return Err(format!(
                    "{name}: ({}, {}) is outside the free arena [{}, {}]^2",
                    p[0], p[1], free.min[0], free.max[0]
                ));
            }
            if let Some(i) = walls
                .iter()
                .position(|w| w.distance_to_segment(p) < clearance)
            {
                return Err(format!(
                    "{name}: ({}, {}) is within {clearance} of walls[{i}], inside the wall",
                    p[0], p[1]
                ));
            }
            Ok(())
        };
        check_free("start", self.start)?;
        check_free("goal", self.goal)?;
        for (i, door) in self.doors.iter().enumerate() {
            check_free(&format!("doors[{i}]"), *door)?;
        }
        Ok(())
    }

    /// The region the agent's disc must stay in: the arena minus its border walls.
    fn free_bounds(&self) -> Aabb {
        Aabb::centered_square(self.arena_half_size - self.border_wall_radius)
            .shrunk(self.agent_radius)
    }

    fn capsules(&self) -> Vec<Capsule> {
        self.walls
            .iter()
            .map(|w| Capsule::from_segment(*w, self.wall_radius))
            .collect()
    }
}

/// The room of a point by the signs of its coordinates: right is `x > 0`, top is `y > 0` (the
/// original's tests). A point on an axis counts as left or bottom; only door centres can be
/// there, and the oracle is continuous through them.
pub fn room_of(p: [f32; 2]) -> usize {
    match (p[0] > 0.0, p[1] > 0.0) {
        (true, false) => BOTTOM_RIGHT,
        (false, false) => BOTTOM_LEFT,
        (false, true) => TOP_LEFT,
        (true, true) => TOP_RIGHT,
    }
}

/// The four-rooms environment. Observation and goal: the agent's `(x, y)`.
#[derive(Clone, Debug)]
pub struct FourRooms {
    params: FourRoomsParams,
    spec: EnvSpec,
    walls: Vec<Capsule>,
    /// Where the agent's disc may be (arena minus border walls).
    bounds: Aabb,
    /// `door_gaps[i]` = distance from door i to door i + 1.
    door_gaps: [f32; 2],
    pos: Vec2,
    goal: [f32; 2],
    view: WorldView,
    /// Walls and border, drawn once.
    background: tiny_skia::Pixmap,
}

impl Default for FourRooms {
    fn default() -> Self {
        FourRooms::new(FourRoomsParams::default()).expect("the default parameters are valid")
    }
}

impl FourRooms {
    /// The environment for `params`, after [`FourRoomsParams::validate`].
    pub fn new(params: FourRoomsParams) -> Result<Self, String> {
        params.validate()?;
        let walls = params.capsules();
        let half = params.arena_half_size;
        let view = WorldView::new([-half, -half], [half, half]);
        let mut background = white_canvas();
        let mut segments: Vec<_> = walls.iter().map(|w| (w.a(), w.b())).collect();
        let corners = [[-half, -half], [half, -half], [half, half], [-half, half]];
        let border: Vec<_> = (0..4).map(|i| (corners[i], corners[(i + 1) % 4])).collect();
        // At least a pixel wide, so a border of radius 0 still shows.
        let border_radius = params.border_wall_radius.max(0.5 / view.scale());
        if border_radius == params.wall_radius {
            segments.extend(border);
        } else {
            draw_capsules(&mut background, &view, &border, border_radius, WALL_RGB);
        }
        draw_capsules(
            &mut background,
            &view,
            &segments,
            params.wall_radius,
            WALL_RGB,
        );
        let d = params.doors;
        Ok(FourRooms {
            spec: EnvSpec {
                name: "four_rooms",
                description: "The blue dot walks through the doors between four rooms; \
                              which dot is closer to the green goal, counting the way through the doors?",
                obs_dim: 2,
                goal_range: 0..2,
                action_space: ActionSpace::Discrete { n: 9 },
                num_subtasks: 1,
            },
            bounds: Aabb::centered_square(half - params.border_wall_radius),
            door_gaps: [distance(d[0], d[1]), distance(d[1], d[2])],
            pos: params.start,
            goal: params.goal,
            walls,
            view,
            background,
            params,
        })
    }

    pub fn params(&self) -> &FourRoomsParams {
        &self.params
    }

    pub fn walls(&self) -> &[Capsule] {
        &self.walls
    }

    /// The agent's current position.
    pub fn position(&self) -> [f32; 2] {
        self.pos
    }

    /// Puts the agent at `pos` (pushed out of any wall and into the arena), e.g. to replay a state.
    pub fn set_position(&mut self, pos: [f32; 2]) {
        self.pos = slide_move(
            pos,
            [0.0, 0.0],
            &self.walls,
            self.params.agent_radius,
            self.bounds,
        );
    }

    /// Moves the agent by `direction * step_size` (each component clipped to `[-1, 1]`).
    fn apply(&mut self, direction: [f32; 2]) {
        let s = self.params.step_size;
        let delta = [direction[0] * s, direction[1] * s];
        self.pos = slide_move(
            self.pos,
            delta,
            &self.walls,
            self.params.agent_radius,
            self.bounds,
        );
    }

    /// The oracle distance between two points: straight within a room, otherwise through the
    /// doors of the room chain bottom-right -> bottom-left -> top-left -> top-right.
    pub fn chain_distance(&self, a: [f32; 2], g: [f32; 2]) -> f32 {
        let (ra, rg) = (room_of(a), room_of(g));
        if ra == rg {
            return distance(a, g);
        }
        // Door i joins rooms i and i + 1.
        let (lo, hi) = (ra.min(rg), ra.max(rg));
        let (first, last) = if ra < rg { (lo, hi - 1) } else { (hi - 1, lo) };
        let between: f32 = self.door_gaps[lo..hi - 1].iter().sum();
        let doors = &self.params.doors;
        distance(a, doors[first]) + between + distance(doors[last], g)
    }
}

impl Env for FourRooms {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut dyn rand::RngCore, obs: &mut [f32]) {
        use rand::Rng;
        let start = self.params.start;
        let noise = self.params.start_noise;
        self.pos = start;
        if noise > 0.0 {
            let offset = [rng.gen_range(-noise..=noise), rng.gen_range(-noise..=noise)];
            // Moving there from the (valid) start keeps the agent out of the walls.
            self.pos = slide_move(
                start,
                offset,
                &self.walls,
                self.params.agent_radius,
                self.bounds,
            );
        }
        obs[0] = self.pos[0];
        obs[1] = self.pos[1];
    }

    /// # Panics
    /// On a discrete index outside `0..9`, or a continuous action that is not 2D.
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) {
        self.apply(planar_direction(action, "four_rooms"));
        obs[0] = self.pos[0];
        obs[1] = self.pos[1];
    }

    fn final_goal(&self) -> &[f32] {
        &self.goal
    }

    fn oracle_distance(&self, obs: &[f32], goal: &[f32]) -> f32 {
        self.chain_distance([obs[0], obs[1]], [goal[0], goal[1]])
    }

    /// Greedy on the oracle: the move (walls included) after which the distance through the
    /// doors is smallest, standing still once no move brings the agent closer.
    fn demonstrate(&self, obs: &[f32], goal: &[f32], action: &mut [f32]) -> bool {
        let (pos, goal) = ([obs[0], obs[1]], [goal[0], goal[1]]);
        let s = self.params.step_size;
        let mut best = (self.chain_distance(pos, goal), STAND_STILL);
        for k in 0..9 {
            let d = crate::grid_action_2d(k).expect("9 actions");
            let next = slide_move(
                pos,
                [d[0] * s, d[1] * s],
                &self.walls,
                self.params.agent_radius,
                self.bounds,
            );
            let distance = self.chain_distance(next, goal);
            if distance < best.0 - 1e-6 {
                best = (distance, k);
            }
        }
        action[0] = best.1 as f32;
        true
    }

    fn success(&self, obs: &[f32], goal: &[f32]) -> f32 {
        if self.oracle_distance(obs, goal) < self.params.success_threshold {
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
                [g[0], g[1]],
                GOAL_DRAW_RADIUS,
                GOAL_RGB,
            );
        }
        fill_circle(
            &mut canvas,
            &self.view,
            [obs[0], obs[1]],
            AGENT_DRAW_RADIUS,
            AGENT_RGB,
        );
        canvas_to_rgb64(&canvas, out);
    }
}
