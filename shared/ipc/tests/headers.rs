//! Property tests of the checks a consumer makes on every message before it reads one: any
//! bytes a peer (or an outside process) can put in a header are either accepted, and then
//! describe exactly the payload that came with them, or refused; never a panic, never a
//! view that reads past its sample.

use huge_ipc::wire::{
    LabelMessage, QueryMessage, TrajectoryHeader, WeightSnapshotHeader, MAX_QUERY_DIM,
};
use huge_protocol::{EpisodeKind, Model, Trajectory};
use proptest::prelude::*;

fn any_trajectory_header() -> impl Strategy<Value = TrajectoryHeader> {
    // Small dims as often as any: the interesting cases are near a real payload's length.
    let dim = || prop_oneof![0u32..8, any::<u32>()];
    (any::<u64>(), dim(), dim(), dim(), dim(), any::<u8>()).prop_map(
        |(episode, obs_dim, action_dim, goal_dim, len, kind)| TrajectoryHeader {
            episode,
            obs_dim,
            action_dim,
            goal_dim,
            len,
            kind,
            ..TrajectoryHeader::default()
        },
    )
}

fn query_message(goal_dim: u32, state_dim: u32) -> QueryMessage {
    QueryMessage {
        id: 1,
        policy_version: 0,
        selector_version: 0,
        protocol_version: 0,
        goal_dim,
        state_dim,
        reserved: 0,
        goal: [0.5; MAX_QUERY_DIM],
        left: [0.25; MAX_QUERY_DIM],
        right: [0.75; MAX_QUERY_DIM],
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2048, ..ProptestConfig::default() })]

    #[test]
    fn a_trajectory_header_is_accepted_exactly_when_it_describes_its_payload(
        header in any_trajectory_header(),
        exact in any::<bool>(),
        other_len in 0usize..4096,
    ) {
        let described = header.layout().payload_len();
        let payload_len = match described {
            Some(n) if exact => n,
            _ => other_len,
        };
        let kind_ok = EpisodeKind::try_from(header.kind).is_ok();
        match header.validate(payload_len) {
            Ok(_) => {
                prop_assert!(kind_ok);
                prop_assert_eq!(described, Some(payload_len));
                // Every part a view hands out lies within the sample.
                let layout = header.layout();
                prop_assert!(layout.states_start() <= layout.actions_start());
                prop_assert!(layout.actions_start() <= payload_len);
            }
            Err(why) => {
                prop_assert!(!why.is_empty());
                prop_assert!(!kind_ok || described != Some(payload_len));
            }
        }
    }

    #[test]
    fn any_consistent_trajectory_is_described_by_a_header_its_consumer_accepts(
        obs_dim in 1usize..6, action_dim in 1usize..4, goal_dim in 1usize..6,
        len in 0usize..40, kind in 0u8..3,
    ) {
        let mut t = Trajectory::with_capacity(obs_dim, action_dim, goal_dim, len);
        t.kind = EpisodeKind::try_from(kind).unwrap();
        t.commanded_goal = vec![0.0; goal_dim];
        t.states = vec![1.0; (len + 1) * obs_dim];
        t.actions = vec![2.0; len * action_dim];
        let header = TrajectoryHeader::describe(&t, 1).unwrap();
        let floats = header.layout().payload_len().unwrap();
        prop_assert_eq!(floats, goal_dim + (len + 1) * obs_dim + len * action_dim);
        prop_assert_eq!(header.validate(floats), Ok(t.kind));
    }

    #[test]
    fn a_weight_header_is_accepted_exactly_when_its_model_and_length_agree(
        model in any::<u8>(), len in prop_oneof![0u64..64, any::<u64>()],
        payload_len in 0usize..64, on_policy_topic in any::<bool>(),
    ) {
        let header = WeightSnapshotHeader { version: 1, len, protocol_version: 1, model, reserved: [0; 3] };
        let topic = if on_policy_topic { Model::Policy } else { Model::Selector };
        let right_model = (model == 0 && on_policy_topic) || (model == 1 && !on_policy_topic);
        let accepted = header.validate(payload_len, topic).is_ok();
        prop_assert_eq!(accepted, right_model && len == payload_len as u64);
    }

    #[test]
    fn a_query_or_label_decodes_only_with_dimensions_and_an_answer_it_can_hold(
        goal_dim in prop_oneof![0u32..80, any::<u32>()],
        state_dim in prop_oneof![0u32..80, any::<u32>()],
        answer in any::<u8>(),
    ) {
        let fits = goal_dim as usize <= MAX_QUERY_DIM && state_dim as usize <= MAX_QUERY_DIM;
        let query = query_message(goal_dim, state_dim);
        match query.decode() {
            Ok(q) => {
                prop_assert!(fits);
                prop_assert_eq!((q.goal.len(), q.left.len(), q.right.len()),
                    (goal_dim as usize, state_dim as usize, state_dim as usize));
            }
            Err(_) => prop_assert!(!fits),
        }
        let label = LabelMessage { query, sequence: 1, stored_row: 0, answer, reserved: [0; 7] };
        prop_assert_eq!(label.decode().is_ok(), fits && answer < 4);
    }
}
