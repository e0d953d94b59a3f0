//! States drawn from the recent trajectories: the frontier candidates of a rollout worker,
//! the two states of a label query, the DDL baseline's knockout. One rule for all of them.

use huge_protocol::Trajectory;
use rand::Rng;
use std::collections::VecDeque;

/// One state of `recent`: a trajectory uniformly, then one of its last `last_steps` states
/// (its final state included) uniformly. `recent` must not be empty.
pub fn draw_recent_state<'a>(
    recent: &'a VecDeque<Trajectory>,
    last_steps: usize,
    rng: &mut impl Rng,
) -> &'a [f32] {
    let t = &recent[rng.gen_range(0..recent.len())];
    let states = t.len() + 1;
    t.state(rng.gen_range(states.saturating_sub(last_steps)..states))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_drawn_state_is_one_of_the_last_steps_of_a_recent_trajectory() {
        let mut recent = VecDeque::new();
        for start in [0.0f32, 100.0] {
            let mut t = Trajectory::with_capacity(1, 1, 1, 10);
            for i in 0..=10 {
                t.states.push(start + i as f32);
                if i < 10 {
                    t.actions.push(0.0);
                }
            }
            recent.push_back(t);
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..400 {
            let s = draw_recent_state(&recent, 3, &mut rng)[0];
            seen.insert(s as i32);
        }
        assert_eq!(
            seen.into_iter().collect::<Vec<_>>(),
            [8, 9, 10, 108, 109, 110]
        );
    }
}
