//! The environments HUGE trains in, behind one [`Env`] trait.
//!
//! Every benchmark keeps its full state in the observation vector, so that any stored state can be
//! scored by the oracle or rendered for a person long after the episode ended (the labeller shows
//! states from the replay buffer, not live ones). The goal space is a contiguous slice of the
//! observation ([`EnvSpec::goal_range`]).
//!
//! Stepping allocates nothing: observations are written into caller-owned buffers. (The physics
//! engine of the pusher, block stacking, Bandu and the kitchen, rapier, allocates a little inside
//! each of its steps, and the 3D benchmarks rebuild their physics world at reset; see [`pusher`],
//! [`pick_place`] and [`kitchen`].)

pub mod four_rooms;
pub mod geometry;
pub mod kitchen;
pub mod maze;
pub mod pick_place;
pub mod pusher;
pub mod render;
mod validate;

pub use render::{Rgb64, RENDER_SIZE};

use std::ops::Range;

/// What an agent may do in an environment.
#[derive(Clone, Debug, PartialEq)]
pub enum ActionSpace {
    /// `n` actions, indices `0..n`. For the grid-discretised 2D benchmarks index `k` moves by
    /// `([-1,0,1][k % 3], [-1,0,1][k / 3])` (so 4 is the no-op), as in the original code.
    Discrete { n: usize },
    /// A box `[low, high]` per dimension.
    Continuous { low: Vec<f32>, high: Vec<f32> },
}

/// The 2D move of grid-discretised action `index` (granularity 3, as in the original's
/// `DiscretizedActionEnv`): `([-1,0,1][index % 3], [-1,0,1][index / 3])`, so 4 is the no-op.
/// `None` outside `0..9`.
pub fn grid_action_2d(index: usize) -> Option<[f32; 2]> {
    const LEVELS: [f32; 3] = [-1.0, 0.0, 1.0];
    (index < 9).then(|| [LEVELS[index % 3], LEVELS[index / 3]])
}

/// The 2D move an action asks of a planar agent (four rooms, the pusher's hand): a grid index
/// through [`grid_action_2d`], or a continuous `(x, y)` clipped to `[-1, 1]` (NaN moves
/// nowhere).
///
/// # Panics
/// On a discrete index outside `0..9`, or a continuous action that is not 2D; `env` names the
/// environment in the message.
pub(crate) fn planar_direction(action: Action<'_>, env: &str) -> [f32; 2] {
    match action {
        Action::Discrete(k) => match grid_action_2d(k) {
            Some(d) => d,
            None => panic!("{env} has 9 actions, got index {k}"),
        },
        Action::Continuous(a) => {
            assert_eq!(a.len(), 2, "{env} takes a 2D action");
            [unit_clip(a[0]), unit_clip(a[1])]
        }
    }
}

/// One coordinate of a continuous move, clipped to `[-1, 1]`; NaN moves nowhere.
pub(crate) fn unit_clip(v: f32) -> f32 {
    if v.is_nan() {
        0.0
    } else {
        v.clamp(-1.0, 1.0)
    }
}

impl ActionSpace {
    /// Floats needed to store one action (an index is stored as one exact f32).
    pub fn stored_dim(&self) -> usize {
        match self {
            ActionSpace::Discrete { .. } => 1,
            ActionSpace::Continuous { low, .. } => low.len(),
        }
    }
}

/// One action, borrowed so that stepping allocates nothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action<'a> {
    Discrete(usize),
    Continuous(&'a [f32]),
}

/// Static facts about an environment.
#[derive(Clone, Debug)]
pub struct EnvSpec {
    /// Short name used in configs and run directories, e.g. "four_rooms".
    pub name: &'static str,
    /// One sentence a labeller reads above the images.
    pub description: &'static str,
    pub obs_dim: usize,
    /// The goal space is `obs[goal_range]`.
    pub goal_range: Range<usize>,
    pub action_space: ActionSpace,
    /// Number of sub-tasks (objects, cabinets) the success measure counts; 1 for navigation.
    pub num_subtasks: usize,
}

impl EnvSpec {
    pub fn goal_dim(&self) -> usize {
        self.goal_range.len()
    }
    /// The goal-space part of a state.
    pub fn goal_of<'a>(&self, obs: &'a [f32]) -> &'a [f32] {
        &obs[self.goal_range.clone()]
    }
}

/// How close a state must come to the goal for an evaluation episode to end there (the
/// original's `stopped_thresh`).
pub const CLOSE_TO_GOAL: f32 = 0.05;

/// A goal-conditioned environment.
pub trait Env: Send {
    fn spec(&self) -> &EnvSpec;

    /// Starts an episode and writes the first observation into `obs` (length `spec().obs_dim`).
    /// Any randomness of the start comes from `rng`, so a seeded rng gives a seeded reset.
    fn reset(&mut self, rng: &mut dyn rand::RngCore, obs: &mut [f32]);

    /// Applies one action and writes the next observation into `obs`.
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]);

    /// The task's goal, in goal space (`g_final` in the paper).
    fn final_goal(&self) -> &[f32];

    /// The oracle ("synthetic human") distance from a state to a goal, as in the paper's
    /// reward formulas (Appendix C). Lower is closer.
    fn oracle_distance(&self, obs: &[f32], goal: &[f32]) -> f32;

    /// The success measure of a final state in `[0, 1]`: solved sub-tasks / `num_subtasks`.
    fn success(&self, obs: &[f32], goal: &[f32]) -> f32;

    /// Whether a state is at a goal in goal space (any goal, not only the task's): the go phase
    /// of an exploration episode may end there (`rollout.explore_at_goal`). The default is full
    /// success toward that goal.
    fn reached(&self, obs: &[f32], goal: &[f32]) -> bool {
        self.success(obs, goal) >= 1.0
    }

    /// Whether an evaluation episode ends at this state (`eval.stop_at_goal`): the original's
    /// `states_close`, the goal-space distance to the goal below [`CLOSE_TO_GOAL`]. Envs
    /// whose original compares other parts override it.
    fn close_to_goal(&self, obs: &[f32], goal: &[f32]) -> bool {
        let g = self.spec().goal_of(obs);
        let d2: f32 = g.iter().zip(goal).map(|(a, b)| (a - b) * (a - b)).sum();
        d2.sqrt() < CLOSE_TO_GOAL
    }

    /// A 64x64 RGB top-down picture of a state, with the goal marked when given.
    fn render(&self, obs: &[f32], goal: Option<&[f32]>, out: &mut Rgb64);

    /// The scripted demonstrator's action from `obs` toward `goal` (goal space), written in
    /// its stored form; false where the benchmark has no demonstrator (the BC baselines then
    /// need demonstrations of the user's own, `huge demos` cannot make them).
    fn demonstrate(&self, _obs: &[f32], _goal: &[f32], _action: &mut [f32]) -> bool {
        false
    }
}
