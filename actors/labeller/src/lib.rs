//! The labeller role: answers "which state is closer to the goal?".
//!
//! [`SyntheticLabeller`] is the paper's synthetic human: it compares oracle distances,
//! optionally with Gaussian noise (paper Fig E.14) or only when they differ enough (Fig E.15).
//! People answer the same [`Query`] through the web labeller.
//!
//! [`process`] is its process in a pipeline run, and a labeller a person attaches by hand.

pub mod process;

use huge_envs::Env;
use huge_labels::LabelRecord;
use huge_protocol::{Answer, Label, Query};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticSettings {
    /// Standard deviation of Gaussian noise added to each oracle distance.
    pub noise_std: f32,
    /// Below this difference of (noisy) distances the answer is "don't know".
    pub min_difference: f32,
}

impl SyntheticSettings {
    /// The run's `[labels]` noise and minimum difference.
    pub fn of(config: &huge_config::RunConfig) -> Self {
        SyntheticSettings {
            noise_std: config.labels.noise_std,
            min_difference: config.labels.min_difference,
        }
    }
}

pub struct SyntheticLabeller {
    env: Box<dyn Env>,
    settings: SyntheticSettings,
    rng: ChaCha8Rng,
    pub answered: u64,
}

impl SyntheticLabeller {
    /// The synthetic human of a run: its env's oracle and its `[labels]` settings.
    pub fn for_run(config: &huge_config::RunConfig, seed: u64) -> Self {
        Self::new(config.env.build(), SyntheticSettings::of(config), seed)
    }

    /// `env` is only used for its oracle distance.
    pub fn new(env: Box<dyn Env>, settings: SyntheticSettings, seed: u64) -> Self {
        SyntheticLabeller {
            env,
            settings,
            rng: ChaCha8Rng::seed_from_u64(seed),
            answered: 0,
        }
    }

    /// The oracle's distances of the query's left and right states to its goal, without
    /// noise: what the label database keeps beside the answer.
    pub fn oracle_distances(&self, query: &Query) -> (f32, f32) {
        let d = |state: &[f32]| self.env.oracle_distance(state, &query.goal);
        (d(&query.left), d(&query.right))
    }

    /// The label database's row for its `label` of `query`, with the oracle's distances
    /// beside the answer: both drivers store every comparison they answer.
    pub fn record(
        &self,
        query: &Query,
        label: &Label,
        annotator: &str,
        run_id: &str,
    ) -> LabelRecord {
        LabelRecord {
            query_id: query.id,
            answer: label.answer,
            annotator: Some(annotator.to_owned()),
            response_s: None,
            goal: query.goal.clone(),
            left: query.left.clone(),
            right: query.right.clone(),
            policy_version: query.policy_version,
            selector_version: query.selector_version,
            oracle: Some(self.oracle_distances(query)),
            published: true,
            run_id: run_id.to_owned(),
        }
    }

    /// The candidate the labeller finds closest to `goal` by a knockout: each of the
    /// `candidates.len() - 1` comparisons keeps the one it answers closer ("don't know" keeps
    /// the one standing). Returns its index; every comparison is an answer (`answered`).
    pub fn pick_closest(&mut self, candidates: &[Vec<f32>], goal: &[f32]) -> usize {
        let mut champion = 0;
        for (i, challenger) in candidates.iter().enumerate().skip(1) {
            let query = Query {
                id: self.answered,
                goal: goal.to_vec(),
                left: candidates[champion].clone(),
                right: challenger.clone(),
                policy_version: 0,
                selector_version: 0,
            };
            if self.answer(&query).answer == huge_protocol::Answer::Right {
                champion = i;
            }
        }
        champion
    }

    pub fn answer(&mut self, query: &Query) -> Label {
        let mut noisy = |state: &[f32]| {
            let d = self.env.oracle_distance(state, &query.goal);
            if self.settings.noise_std > 0.0 {
                d + Normal::new(0.0, self.settings.noise_std)
                    .expect("validated std")
                    .sample(&mut self.rng)
            } else {
                d
            }
        };
        let (left, right) = (noisy(&query.left), noisy(&query.right));
        let answer = if (left - right).abs() < self.settings.min_difference {
            Answer::DontKnow
        } else if left < right {
            Answer::Left
        } else {
            Answer::Right
        };
        self.answered += 1;
        Label::new(query.clone(), answer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use huge_envs::four_rooms::{FourRooms, FourRoomsParams};

    fn query(left: [f32; 2], right: [f32; 2]) -> Query {
        Query {
            id: 7,
            goal: vec![0.25, 0.25],
            left: left.to_vec(),
            right: right.to_vec(),
            policy_version: 0,
            selector_version: 0,
        }
    }

    fn labeller(noise_std: f32, min_difference: f32) -> SyntheticLabeller {
        let env = Box::new(FourRooms::new(FourRoomsParams::default()).unwrap());
        SyntheticLabeller::new(
            env,
            SyntheticSettings {
                noise_std,
                min_difference,
            },
            0,
        )
    }

    #[test]
    fn the_noiseless_labeller_prefers_the_state_with_the_smaller_oracle_distance() {
        let mut l = labeller(0.0, 0.0);
        // Top-right room (the goal's) beats the start room, whatever the straight-line distance.
        assert_eq!(
            l.answer(&query([0.3, 0.4], [0.3, -0.05])).answer,
            Answer::Left
        );
        assert_eq!(
            l.answer(&query([0.3, -0.05], [0.3, 0.4])).answer,
            Answer::Right
        );
        assert_eq!(l.answer(&query([0.3, 0.4], [0.3, 0.4])).query.id, 7);
    }

    #[test]
    fn close_calls_below_the_minimum_difference_are_dont_know() {
        let mut l = labeller(0.0, 0.5);
        assert_eq!(
            l.answer(&query([0.3, 0.3], [0.32, 0.3])).answer,
            Answer::DontKnow
        );
        assert_eq!(
            l.answer(&query([0.3, 0.4], [0.3, -0.05])).answer,
            Answer::Left
        );
    }

    #[test]
    fn noise_makes_some_answers_wrong_but_not_most() {
        let mut l = labeller(0.3, 0.0);
        let wrong = (0..1000)
            .filter(|_| l.answer(&query([0.3, 0.3], [0.3, 0.5])).answer == Answer::Right)
            .count();
        // Distances 0.05 and 0.25: P(wrong) = P(N(0, 0.3^2 * 2) > 0.2) ~ 0.32.
        assert!((200..450).contains(&wrong), "{wrong} wrong answers of 1000");
    }
}
