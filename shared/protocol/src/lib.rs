//! The messages HUGE's roles exchange. No torch, no I/O: plain data that the lockstep driver
//! passes by value and that the shared-memory transport lays out in place.
//!
//! ```text
//! rollout --Trajectory--> learner, selector trainer
//! learner --WeightSnapshot(Policy)--> rollout
//! selector trainer --WeightSnapshot(Selector)--> rollout
//! selector trainer --Query--> labeller --Label--> selector trainer
//! rollout worker 0 --EvalRecord--> supervisor
//! ```

/// Bumped whenever the layout or meaning of a message changes; peers refuse a mismatch.
pub const PROTOCOL_VERSION: u32 = 3;

/// Why an episode was run; the learner trains on all kinds, evaluation never feeds the selector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum EpisodeKind {
    /// Uniformly random actions (the first episodes of a run).
    Random = 0,
    /// Go to a commanded goal, then explore at random.
    Explore = 1,
    /// Greedy policy toward the task's goal, no exploration.
    Eval = 2,
}

impl TryFrom<u8> for EpisodeKind {
    type Error = String;

    /// The kind's byte as the shared-memory header and the replay file store it.
    fn try_from(v: u8) -> Result<Self, String> {
        match v {
            0 => Ok(EpisodeKind::Random),
            1 => Ok(EpisodeKind::Explore),
            2 => Ok(EpisodeKind::Eval),
            other => Err(format!("unknown episode kind {other}")),
        }
    }
}

/// One episode: `len + 1` states and `len` actions, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    pub worker: u32,
    pub episode: u64,
    pub kind: EpisodeKind,
    /// Versions of the weights that acted, so consumers can measure policy lag.
    pub policy_version: u64,
    pub selector_version: u64,
    pub obs_dim: usize,
    /// Floats per stored action (1 for a discrete index).
    pub action_dim: usize,
    /// The goal the policy was commanded toward (goal space).
    pub commanded_goal: Vec<f32>,
    pub states: Vec<f32>,
    pub actions: Vec<f32>,
}

impl Trajectory {
    /// An empty trajectory with room for `capacity` steps, so that rollouts do not reallocate.
    pub fn with_capacity(
        obs_dim: usize,
        action_dim: usize,
        goal_dim: usize,
        capacity: usize,
    ) -> Self {
        Trajectory {
            worker: 0,
            episode: 0,
            kind: EpisodeKind::Random,
            policy_version: 0,
            selector_version: 0,
            obs_dim,
            action_dim,
            commanded_goal: vec![0.0; goal_dim],
            states: Vec::with_capacity((capacity + 1) * obs_dim),
            actions: Vec::with_capacity(capacity * action_dim),
        }
    }

    /// Number of actions taken.
    pub fn len(&self) -> usize {
        self.actions.len() / self.action_dim.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn state(&self, t: usize) -> &[f32] {
        &self.states[t * self.obs_dim..(t + 1) * self.obs_dim]
    }

    pub fn action(&self, t: usize) -> &[f32] {
        &self.actions[t * self.action_dim..(t + 1) * self.action_dim]
    }

    pub fn final_state(&self) -> &[f32] {
        self.state(self.len())
    }

    /// Drops the last `k` steps (their actions and the states they led to).
    pub fn truncate_steps(&mut self, k: usize) {
        let keep = self.len().saturating_sub(k);
        self.actions.truncate(keep * self.action_dim);
        self.states.truncate((keep + 1) * self.obs_dim);
    }
}

/// Whose weights a snapshot carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Model {
    Policy = 0,
    Selector = 1,
}

/// All parameters of a network, flattened in the network's fixed parameter order.
#[derive(Clone, Debug, PartialEq)]
pub struct WeightSnapshot {
    pub model: Model,
    /// Starts at 1 with the first trained weights; 0 means "initial weights".
    pub version: u64,
    pub weights: Vec<f32>,
}

/// "Which of these two states is closer to the goal?"
#[derive(Clone, Debug, PartialEq)]
pub struct Query {
    pub id: u64,
    pub goal: Vec<f32>,
    /// Full states (renderable), shown left and right.
    pub left: Vec<f32>,
    pub right: Vec<f32>,
    pub policy_version: u64,
    pub selector_version: u64,
}

/// A labeller's answer. "Don't know" and "timed out" are different facts and are both kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Answer {
    Left = 0,
    Right = 1,
    DontKnow = 2,
    TimedOut = 3,
}

impl Answer {
    /// The Bradley-Terry target "left is closer" (1) or "right is closer" (0); none for the rest.
    pub fn left_is_closer(self) -> Option<bool> {
        match self {
            Answer::Left => Some(true),
            Answer::Right => Some(false),
            Answer::DontKnow | Answer::TimedOut => None,
        }
    }
}

/// A labeller's answer to a query, with the query itself: whatever incarnation of the
/// selector trainer receives it, the label is a whole training example.
#[derive(Clone, Debug, PartialEq)]
pub struct Label {
    pub query: Query,
    pub answer: Answer,
    /// The label database's row of this answer (people's answers are stored before they are
    /// sent); 0 when it is not stored. A trainer that read the database up to row R at its
    /// start already has every answer of a row <= R.
    pub stored_row: u64,
}

impl Label {
    pub fn new(query: Query, answer: Answer) -> Label {
        Label {
            query,
            answer,
            stored_row: 0,
        }
    }
}

/// One evaluation of the policy toward the task's goal, as the evaluator ran it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalRecord {
    /// 1 for the run's first evaluation, +1 each.
    pub evaluation: u64,
    /// The run's episodes when it was run (all rollout workers).
    pub episodes: u64,
    /// Mean success and mean final oracle distance over the paper's evaluation episodes
    /// (the task's start).
    pub success: f64,
    pub distance: f64,
    /// The same over the robust evaluation's episodes (drawn starts).
    pub robust_success: f64,
    pub robust_distance: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn three_step_trajectory() -> Trajectory {
        let mut t = Trajectory::with_capacity(2, 1, 2, 3);
        t.states
            .extend_from_slice(&[0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 3.0, 0.0]);
        t.actions.extend_from_slice(&[5.0, 5.0, 5.0]);
        t
    }

    #[test]
    fn a_trajectory_has_one_more_state_than_actions() {
        let t = three_step_trajectory();
        assert_eq!(t.len(), 3);
        assert_eq!(t.final_state(), &[3.0, 0.0]);
    }

    #[test]
    fn truncating_drops_the_last_actions_and_the_states_they_led_to() {
        let mut t = three_step_trajectory();
        t.truncate_steps(2);
        assert_eq!(t.len(), 1);
        assert_eq!(t.final_state(), &[1.0, 0.0]);
        t.truncate_steps(5);
        assert_eq!(t.len(), 0);
        assert_eq!(t.final_state(), &[0.0, 0.0]);
    }

    #[test]
    fn only_left_and_right_answers_carry_a_preference() {
        assert_eq!(Answer::Left.left_is_closer(), Some(true));
        assert_eq!(Answer::Right.left_is_closer(), Some(false));
        assert_eq!(Answer::DontKnow.left_is_closer(), None);
        assert_eq!(Answer::TimedOut.left_is_closer(), None);
    }
}
