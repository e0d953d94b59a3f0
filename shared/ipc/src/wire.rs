//! How the messages lie in shared memory: `#[repr(C)]` types that iceoryx2 may hand between
//! processes as they are (`ZeroCopySend`), with no serialization.
//!
//! | topic | user header | payload |
//! |---|---|---|
//! | trajectories | [`TrajectoryHeader`] | `[f32]`: goal, then `len + 1` states, then `len` actions, row-major |
//! | weights/policy, weights/selector | [`WeightSnapshotHeader`] | `[f32]`: all parameters |
//! | queries | none | [`QueryMessage`] (fixed size) |
//! | labels | none | [`LabelMessage`] (fixed size: the query and the answer) |
//! | evals | none | [`EvalMessage`] (fixed size) |
//!
//! Every type has a stable `type_name`: iceoryx2 refuses to connect two processes whose types
//! differ in name, size or alignment. Fields are ordered largest first with explicit reserved
//! bytes, so no layout has hidden padding. Every message also carries `protocol_version`, checked
//! on receipt.

use huge_protocol::{Answer, EpisodeKind, EvalRecord, Label, Model, Query, Trajectory};
use iceoryx2::prelude::ZeroCopySend;

/// The most floats a [`QueryMessage`] holds per goal and per state.
pub const MAX_QUERY_DIM: usize = 64;

/// The fixed part of a trajectory; the floats follow in the sample's slice payload.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("huge.TrajectoryHeader")]
pub struct TrajectoryHeader {
    pub episode: u64,
    pub policy_version: u64,
    pub selector_version: u64,
    /// Numbers the publisher's messages from 1; a repeat (sent again because some consumer
    /// missed it) is dropped by the consumers that already have it.
    pub sequence: u64,
    pub protocol_version: u32,
    pub worker: u32,
    pub obs_dim: u32,
    pub action_dim: u32,
    pub goal_dim: u32,
    /// Number of actions; the payload holds `len + 1` states.
    pub len: u32,
    /// An [`EpisodeKind`] as `u8`.
    pub kind: u8,
    pub reserved: [u8; 7],
}

/// Where each part of a trajectory's payload lies, in floats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrajectoryLayout {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub goal_dim: usize,
    pub len: usize,
}

impl TrajectoryLayout {
    pub fn states_start(&self) -> usize {
        self.goal_dim
    }

    pub fn actions_start(&self) -> usize {
        self.goal_dim + (self.len + 1) * self.obs_dim
    }

    /// Total floats of the payload, or `None` if that overflows `usize`.
    pub fn payload_len(&self) -> Option<usize> {
        let states = self.len.checked_add(1)?.checked_mul(self.obs_dim)?;
        let actions = self.len.checked_mul(self.action_dim)?;
        self.goal_dim.checked_add(states)?.checked_add(actions)
    }
}

impl TrajectoryHeader {
    /// The header for `t`, or why `t` is inconsistent (its vectors disagree with its dims).
    pub fn describe(t: &Trajectory, protocol_version: u32) -> Result<Self, String> {
        let len = t.len();
        if t.states.len() != (len + 1) * t.obs_dim || t.actions.len() != len * t.action_dim {
            return Err(format!(
                "inconsistent trajectory: {} state floats and {} action floats for obs_dim {}, action_dim {}",
                t.states.len(),
                t.actions.len(),
                t.obs_dim,
                t.action_dim
            ));
        }
        let to_u32 = |what: &str, v: usize| {
            u32::try_from(v).map_err(|_| format!("{what} {v} does not fit in 32 bits"))
        };
        Ok(TrajectoryHeader {
            episode: t.episode,
            policy_version: t.policy_version,
            selector_version: t.selector_version,
            sequence: 0,
            protocol_version,
            worker: t.worker,
            obs_dim: to_u32("obs_dim", t.obs_dim)?,
            action_dim: to_u32("action_dim", t.action_dim)?,
            goal_dim: to_u32("goal_dim", t.commanded_goal.len())?,
            len: to_u32("len", len)?,
            kind: t.kind as u8,
            reserved: [0; 7],
        })
    }

    pub fn layout(&self) -> TrajectoryLayout {
        TrajectoryLayout {
            obs_dim: self.obs_dim as usize,
            action_dim: self.action_dim as usize,
            goal_dim: self.goal_dim as usize,
            len: self.len as usize,
        }
    }

    /// Checks that the header is meaningful and agrees with a payload of `payload_len` floats.
    pub fn validate(&self, payload_len: usize) -> Result<EpisodeKind, String> {
        let kind = EpisodeKind::try_from(self.kind)?;
        let expected = self.layout().payload_len();
        if expected != Some(payload_len) {
            return Err(format!(
                "header says obs_dim {}, action_dim {}, goal_dim {}, len {} ({:?} floats) but the payload has {} floats",
                self.obs_dim, self.action_dim, self.goal_dim, self.len, expected, payload_len
            ));
        }
        Ok(kind)
    }
}

/// The fixed part of a weight snapshot; the parameters follow in the slice payload.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("huge.WeightSnapshotHeader")]
pub struct WeightSnapshotHeader {
    pub version: u64,
    /// Number of floats in the payload.
    pub len: u64,
    pub protocol_version: u32,
    /// A [`Model`] as `u8`.
    pub model: u8,
    pub reserved: [u8; 3],
}

impl WeightSnapshotHeader {
    pub fn validate(&self, payload_len: usize, expected_model: Model) -> Result<(), String> {
        let model = model_from_u8(self.model)?;
        if model != expected_model {
            return Err(format!(
                "snapshot of {model:?} weights on the {expected_model:?} topic"
            ));
        }
        if self.len != payload_len as u64 {
            return Err(format!(
                "header says {} floats but the payload has {payload_len}",
                self.len
            ));
        }
        Ok(())
    }
}

pub fn model_from_u8(v: u8) -> Result<Model, String> {
    match v {
        0 => Ok(Model::Policy),
        1 => Ok(Model::Selector),
        other => Err(format!("unknown model {other}")),
    }
}

/// A comparison query, fixed size: goal and states up to [`MAX_QUERY_DIM`] floats each.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("huge.QueryMessage")]
pub struct QueryMessage {
    pub id: u64,
    pub policy_version: u64,
    pub selector_version: u64,
    pub protocol_version: u32,
    pub goal_dim: u32,
    pub state_dim: u32,
    pub reserved: u32,
    pub goal: [f32; MAX_QUERY_DIM],
    pub left: [f32; MAX_QUERY_DIM],
    pub right: [f32; MAX_QUERY_DIM],
}

impl QueryMessage {
    pub fn encode(q: &Query, protocol_version: u32) -> Result<Self, String> {
        if q.goal.len() > MAX_QUERY_DIM || q.left.len() > MAX_QUERY_DIM {
            return Err(format!(
                "goal of {} floats or states of {} floats exceed the fixed {MAX_QUERY_DIM}",
                q.goal.len(),
                q.left.len()
            ));
        }
        if q.left.len() != q.right.len() {
            return Err(format!(
                "left state has {} floats, right state {}",
                q.left.len(),
                q.right.len()
            ));
        }
        let mut m = QueryMessage {
            id: q.id,
            policy_version: q.policy_version,
            selector_version: q.selector_version,
            protocol_version,
            goal_dim: q.goal.len() as u32,
            state_dim: q.left.len() as u32,
            reserved: 0,
            goal: [0.0; MAX_QUERY_DIM],
            left: [0.0; MAX_QUERY_DIM],
            right: [0.0; MAX_QUERY_DIM],
        };
        m.goal[..q.goal.len()].copy_from_slice(&q.goal);
        m.left[..q.left.len()].copy_from_slice(&q.left);
        m.right[..q.right.len()].copy_from_slice(&q.right);
        Ok(m)
    }

    /// The query, or why the message is malformed (protocol version is checked by the port).
    pub fn decode(&self) -> Result<Query, String> {
        let (g, s) = (self.goal_dim as usize, self.state_dim as usize);
        if g > MAX_QUERY_DIM || s > MAX_QUERY_DIM {
            return Err(format!(
                "goal_dim {g} or state_dim {s} exceed the fixed {MAX_QUERY_DIM}"
            ));
        }
        Ok(Query {
            id: self.id,
            goal: self.goal[..g].to_vec(),
            left: self.left[..s].to_vec(),
            right: self.right[..s].to_vec(),
            policy_version: self.policy_version,
            selector_version: self.selector_version,
        })
    }
}

/// A labeller's answer to one query, with the query (see [`huge_protocol::Label`]).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("huge.LabelMessage")]
pub struct LabelMessage {
    pub query: QueryMessage,
    /// As in [`TrajectoryHeader::sequence`].
    pub sequence: u64,
    pub stored_row: u64,
    /// An [`Answer`] as `u8`.
    pub answer: u8,
    pub reserved: [u8; 7],
}

impl LabelMessage {
    pub fn encode(l: &Label, protocol_version: u32, sequence: u64) -> Result<Self, String> {
        Ok(LabelMessage {
            query: QueryMessage::encode(&l.query, protocol_version)?,
            sequence,
            stored_row: l.stored_row,
            answer: l.answer as u8,
            reserved: [0; 7],
        })
    }

    pub fn protocol_version(&self) -> u32 {
        self.query.protocol_version
    }

    pub fn decode(&self) -> Result<Label, String> {
        let answer = match self.answer {
            0 => Answer::Left,
            1 => Answer::Right,
            2 => Answer::DontKnow,
            3 => Answer::TimedOut,
            other => return Err(format!("unknown answer {other}")),
        };
        Ok(Label {
            query: self.query.decode()?,
            answer,
            stored_row: self.stored_row,
        })
    }
}

/// One evaluation (rollout worker 0 -> supervisor).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("huge.EvalMessage")]
pub struct EvalMessage {
    pub evaluation: u64,
    pub episodes: u64,
    pub success: f64,
    pub distance: f64,
    pub robust_success: f64,
    pub robust_distance: f64,
    /// As in [`TrajectoryHeader::sequence`].
    pub sequence: u64,
    pub protocol_version: u32,
    pub reserved: u32,
}

impl EvalMessage {
    pub fn encode(e: &EvalRecord, protocol_version: u32, sequence: u64) -> Self {
        EvalMessage {
            evaluation: e.evaluation,
            episodes: e.episodes,
            success: e.success,
            distance: e.distance,
            robust_success: e.robust_success,
            robust_distance: e.robust_distance,
            sequence,
            protocol_version,
            reserved: 0,
        }
    }

    pub fn decode(&self) -> EvalRecord {
        EvalRecord {
            evaluation: self.evaluation,
            episodes: self.episodes,
            success: self.success,
            distance: self.distance,
            robust_success: self.robust_success,
            robust_distance: self.robust_distance,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, size_of};

    #[test]
    fn wire_types_have_no_hidden_padding() {
        assert_eq!(size_of::<TrajectoryHeader>(), 4 * 8 + 6 * 4 + 8);
        assert_eq!(size_of::<WeightSnapshotHeader>(), 2 * 8 + 4 + 4);
        assert_eq!(
            size_of::<QueryMessage>(),
            3 * 8 + 4 * 4 + 3 * 4 * MAX_QUERY_DIM
        );
        assert_eq!(size_of::<LabelMessage>(), size_of::<QueryMessage>() + 3 * 8);
        assert_eq!(size_of::<EvalMessage>(), 7 * 8 + 4 + 4);
        assert_eq!(align_of::<TrajectoryHeader>(), 8);
    }

    #[test]
    fn a_header_agrees_only_with_the_payload_length_it_describes() {
        let mut t = Trajectory::with_capacity(3, 2, 2, 4);
        t.states.extend_from_slice(&[0.0; 9]);
        t.actions.extend_from_slice(&[0.0; 4]);
        t.kind = EpisodeKind::Explore;
        let h = TrajectoryHeader::describe(&t, 1).unwrap();
        assert_eq!(h.len, 2);
        assert_eq!(h.layout().payload_len(), Some(2 + 9 + 4));
        assert_eq!(h.validate(15), Ok(EpisodeKind::Explore));
        assert!(h.validate(14).is_err());
        let bad_kind = TrajectoryHeader { kind: 9, ..h };
        assert!(bad_kind.validate(15).unwrap_err().contains("episode kind"));
    }

    #[test]
    fn an_inconsistent_trajectory_is_described_as_such() {
        let mut t = Trajectory::with_capacity(3, 1, 2, 4);
        t.states.extend_from_slice(&[0.0; 5]);
        t.actions.push(1.0);
        assert!(TrajectoryHeader::describe(&t, 1)
            .unwrap_err()
            .contains("inconsistent"));
    }

    #[test]
    fn queries_and_labels_survive_encoding() {
        let q = Query {
            id: 7,
            goal: vec![1.0, 2.0],
            left: vec![3.0, 4.0, 5.0],
            right: vec![6.0, 7.0, 8.0],
            policy_version: 2,
            selector_version: 3,
        };
        assert_eq!(QueryMessage::encode(&q, 1).unwrap().decode().unwrap(), q);
        let too_big = Query {
            left: vec![0.0; MAX_QUERY_DIM + 1],
            right: vec![0.0; MAX_QUERY_DIM + 1],
            ..q.clone()
        };
        assert!(QueryMessage::encode(&too_big, 1).is_err());
        for answer in [
            Answer::Left,
            Answer::Right,
            Answer::DontKnow,
            Answer::TimedOut,
        ] {
            let l = Label {
                query: q.clone(),
                answer,
                stored_row: 4,
            };
            assert_eq!(LabelMessage::encode(&l, 1, 1).unwrap().decode().unwrap(), l);
        }
        let unknown = LabelMessage {
            answer: 4,
            ..LabelMessage::encode(&Label::new(q.clone(), Answer::Left), 1, 1).unwrap()
        };
        assert!(unknown.decode().is_err());
        let e = EvalRecord {
            evaluation: 3,
            episodes: 100,
            success: 0.5,
            distance: 0.25,
            robust_success: 0.25,
            robust_distance: 0.5,
        };
        assert_eq!(EvalMessage::encode(&e, 1, 1).decode(), e);
    }
}
