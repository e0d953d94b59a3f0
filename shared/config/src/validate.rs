//! The range checks the types cannot express: every key of [`RunConfig`] is bounded here, by
//! the constants of the crate root (`MAX_*`, `MIN_*`), each documented with what it protects.
//!
//! A refusal is `(key, message)`; the message says what is allowed and what was given.

use super::*;
use std::fmt::Display;

type Checked = Result<(), (String, String)>;

/// The env of the run whose directory holds `file` (runs/NAME/labels.sqlite), from that
/// run's config.toml; None where there is none (a database copied elsewhere).
fn env_of_run_beside(file: &Path) -> Option<String> {
    let text = std::fs::read_to_string(file.parent()?.join("config.toml")).ok()?;
    let table: toml::Table = toml::from_str(&text).ok()?;
    Some(table.get("env")?.get("name")?.as_str()?.to_owned())
}

fn refuse(key: &str, message: String) -> Checked {
    Err((key.to_owned(), message))
}

/// An integer `>= min`, and `<= max` where there is one (`why` says what it protects).
fn count<T: PartialOrd + Display + Copy>(
    key: &str,
    value: T,
    min: T,
    max: Option<(T, &str)>,
) -> Checked {
    let fits = value >= min && max.is_none_or(|(max, _)| value <= max);
    match max {
        _ if fits => Ok(()),
        Some((max, why)) => refuse(
            key,
            format!("expected a value >= {min} and <= {max} ({why}), got {value}"),
        ),
        None => refuse(key, format!("expected a value >= {min}, got {value}")),
    }
}

/// Where a real number's range starts.
#[derive(Clone, Copy)]
enum Low {
    AtLeast(f64),
    Above(f64),
}

/// A finite number from `low`, and `<= max` where there is one.
fn real(key: &str, value: f64, low: Low, max: Option<(f64, &str)>) -> Checked {
    let above_low = match low {
        Low::AtLeast(min) => value >= min,
        Low::Above(min) => value > min,
    };
    if value.is_finite() && above_low && max.is_none_or(|(max, _)| value <= max) {
        return Ok(());
    }
    let low = match low {
        Low::AtLeast(min) => format!(">= {min}"),
        Low::Above(min) => format!("> {min}"),
    };
    let range = match max {
        Some((max, why)) => format!("a finite value {low} and <= {max} ({why})"),
        None => format!("a finite value {low}"),
    };
    refuse(key, format!("expected {range}, got {value}"))
}

/// As [`real`] for an `f32` key: a TOML number beyond `f32::MAX` arrives as infinity.
fn real32(key: &str, value: f32, low: Low, max: Option<(f64, &str)>) -> Checked {
    if !value.is_finite() {
        return refuse(
            key,
            format!(
                "expected a finite 32-bit number (at most {:e} in size), got {value}",
                f32::MAX
            ),
        );
    }
    real(key, value as f64, low, max)
}

fn probability(key: &str, value: f64) -> Checked {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        refuse(
            key,
            format!("expected a probability in [0, 1], got {value}"),
        )
    }
}

/// A time in seconds: finite, from `low`, at most [`MAX_SECONDS`].
fn seconds(key: &str, value: f64, low: Low) -> Checked {
    real(key, value, low, Some((MAX_SECONDS, "one week")))
}

fn widths(key: &str, hidden: &[i64]) -> Checked {
    if hidden.len() > MAX_HIDDEN_LAYERS {
        return refuse(
            key,
            format!(
                "expected at most {MAX_HIDDEN_LAYERS} hidden layers, got {}",
                hidden.len()
            ),
        );
    }
    if hidden.iter().all(|w| (1..=MAX_HIDDEN_WIDTH).contains(w)) {
        Ok(())
    } else {
        refuse(
            key,
            format!("expected layer widths >= 1 and <= {MAX_HIDDEN_WIDTH}, got {hidden:?}"),
        )
    }
}

fn learning_rate(key: &str, value: f64) -> Checked {
    real(
        key,
        value,
        Low::Above(0.0),
        Some((MAX_LEARNING_RATE, "the largest learning rate")),
    )
}

/// Refuses `nan`, `inf` and `-inf` anywhere in the table (arrays too), naming where.
pub(crate) fn finite_floats(table: &toml::Table) -> Checked {
    fn walk(value: &toml::Value, key: &str) -> Checked {
        match value {
            toml::Value::Float(f) if !f.is_finite() => {
                refuse(key, format!("expected a finite number, got {f}"))
            }
            toml::Value::Table(t) => t
                .iter()
                .try_for_each(|(k, v)| walk(v, &format!("{key}.{k}"))),
            toml::Value::Array(a) => a
                .iter()
                .enumerate()
                .try_for_each(|(i, v)| walk(v, &format!("{key}[{i}]"))),
            _ => Ok(()),
        }
    }
    table.iter().try_for_each(|(k, v)| walk(v, k))
}

impl RunConfig {
    /// Range checks the types cannot express. Returns the offending key and what was expected.
    pub fn validate(&self) -> Result<(), (String, String)> {
        self.env
            .validate_params()
            .map_err(|e| match e.split_once(": ") {
                Some((field, message)) => (format!("env.{field}"), message.to_owned()),
                None => ("env".to_owned(), e),
            })?;
        self.validate_run()?;
        self.validate_rollout()?;
        self.validate_learner()?;
        self.validate_selector()?;
        self.validate_labels()?;
        self.validate_eval_and_runtime()?;
        self.validate_ppo()?;
        self.validate_ddl()?;
        self.validate_bc()?;
        self.validate_pipeline()
    }

    fn validate_bc(&self) -> Checked {
        count(
            "bc.updates",
            self.bc.updates,
            0,
            Some((10_000_000, "updates before the first episode")),
        )?;
        count(
            "bc.selector_pairs",
            self.bc.selector_pairs,
            0,
            Some((1_000_000, "comparisons held in memory")),
        )?;
        if self.run.algorithm == Algorithm::Bc && self.run.demos.is_none() {
            return refuse(
                "run.demos",
                "run.algorithm = \"bc\" learns from demonstrations only: set run.demos to a file \
                 `huge demos` wrote"
                    .to_string(),
            );
        }
        Ok(())
    }

    fn validate_ddl(&self) -> Checked {
        let d = &self.ddl;
        widths("ddl.hidden", &d.hidden)?;
        learning_rate("ddl.learning_rate", d.learning_rate)?;
        count(
            "ddl.batch_size",
            d.batch_size,
            1,
            Some((MAX_BATCH_SIZE, "rows of one regression step")),
        )?;
        count(
            "ddl.steps_per_episode",
            d.steps_per_episode,
            0,
            Some((100_000, "regression steps after each episode")),
        )?;
        count(
            "ddl.trajectories",
            d.trajectories,
            1,
            Some((MAX_TRAJECTORIES_KEPT, "trajectories kept in memory")),
        )?;
        real("ddl.max_grad_norm", d.max_grad_norm, Low::Above(0.0), None)
    }

    fn validate_ppo(&self) -> Checked {
        let p = &self.ppo;
        widths("ppo.hidden", &p.hidden)?;
        learning_rate("ppo.learning_rate", p.learning_rate)?;
        count(
            "ppo.steps_per_update",
            p.steps_per_update,
            1,
            Some((
                MAX_BATCH_SIZE * 16,
                "the rollout buffer is allocated up front",
            )),
        )?;
        count(
            "ppo.epochs",
            p.epochs,
            1,
            Some((1_000, "passes over one rollout")),
        )?;
        if p.minibatches == 0 || p.minibatches > p.steps_per_update {
            return refuse(
                "ppo.minibatches",
                format!(
                    "expected a value >= 1 and <= ppo.steps_per_update ({}), got {}",
                    p.steps_per_update, p.minibatches
                ),
            );
        }
        probability("ppo.gamma", p.gamma)?;
        probability("ppo.gae_lambda", p.gae_lambda)?;
        real(
            "ppo.clip",
            p.clip,
            Low::Above(0.0),
            Some((1.0, "a ratio range")),
        )?;
        real("ppo.entropy_coef", p.entropy_coef, Low::AtLeast(0.0), None)?;
        real("ppo.value_coef", p.value_coef, Low::AtLeast(0.0), None)?;
        real("ppo.max_grad_norm", p.max_grad_norm, Low::Above(0.0), None)
    }

    fn validate_run(&self) -> Checked {
        count(
            "run.timesteps",
            self.run.timesteps,
            1,
            Some((MAX_TIMESTEPS, "a trillion env steps")),
        )?;
        probability("run.success_threshold", self.run.success_threshold as f64)
    }

    fn validate_rollout(&self) -> Checked {
        let r = &self.rollout;
        let horizon = Some((MAX_HORIZON, "the longest episode"));
        count("rollout.horizon", r.horizon, 1, horizon)?;
        count("rollout.frontier_start", r.frontier_start, 1, horizon)?;
        count("rollout.frontier_growth", r.frontier_growth, 0, horizon)?;
        count("rollout.frontier_every", r.frontier_every, 1, None)?;
        if r.explore_length > r.horizon {
            return refuse(
                "rollout.explore_length",
                format!(
                    "expected at most rollout.horizon ({}), got {}",
                    r.horizon, r.explore_length
                ),
            );
        }
        probability("rollout.repeat_action_prob", r.repeat_action_prob)?;
        count("rollout.stop_window", r.stop_window, 1, None)?;
        real32(
            "rollout.stop_radius",
            r.stop_radius,
            Low::AtLeast(0.0),
            None,
        )?;
        count("rollout.goal_every", r.goal_every, 1, None)?;
        count(
            "rollout.goal_candidates",
            r.goal_candidates,
            1,
            Some((MAX_GOAL_CANDIDATES, "candidates scored per choice")),
        )?;
        count(
            "rollout.candidate_last_steps",
            r.candidate_last_steps,
            1,
            None,
        )?;
        count(
            "rollout.candidate_last_trajectories",
            r.candidate_last_trajectories,
            1,
            Some((MAX_TRAJECTORIES_KEPT, "trajectories kept in memory")),
        )?;
        probability("rollout.greedy_prob", r.greedy_prob)?;
        probability("rollout.final_goal_prob", r.final_goal_prob)?;
        real32("rollout.temperature", r.temperature, Low::Above(0.0), None)?;
        real32("rollout.visit_cell", r.visit_cell, Low::Above(0.0), None)
    }

    fn validate_learner(&self) -> Checked {
        let l = &self.learner;
        widths("learner.hidden", &l.hidden)?;
        learning_rate("learner.learning_rate", l.learning_rate)?;
        count(
            "learner.batch_size",
            l.batch_size,
            1,
            Some((MAX_BATCH_SIZE, "the largest minibatch")),
        )?;
        count(
            "learner.updates_per_episode",
            l.updates_per_episode,
            0,
            Some((MAX_STEPS_PER_ROUND, "optimiser steps in one go")),
        )?;
        real(
            "learner.max_grad_norm",
            l.max_grad_norm,
            Low::Above(0.0),
            None,
        )?;
        count(
            "learner.replay_trajectories",
            l.replay_trajectories,
            1,
            Some((MAX_TRAJECTORIES_KEPT, "the buffer is allocated up front")),
        )?;
        if l.replay_trajectories * self.rollout.horizon > MAX_REPLAY_STEPS {
            return refuse(
                "learner.replay_trajectories",
                format!(
                    "expected learner.replay_trajectories x rollout.horizon <= {MAX_REPLAY_STEPS} \
                     steps in the replay buffer, got {} x {} = {}",
                    l.replay_trajectories,
                    self.rollout.horizon,
                    l.replay_trajectories * self.rollout.horizon
                ),
            );
        }
        if !(1..=MAX_ACTION_MIXTURE).contains(&l.action_mixture) {
            return refuse(
                "learner.action_mixture",
                format!(
                    "expected at least 1 and at most {MAX_ACTION_MIXTURE} components, got {}",
                    l.action_mixture
                ),
            );
        }
        Ok(())
    }

    fn validate_selector(&self) -> Checked {
        let s = &self.selector;
        widths("selector.hidden", &s.hidden)?;
        learning_rate("selector.learning_rate", s.learning_rate)?;
        count(
            "selector.batch_size",
            s.batch_size,
            1,
            Some((MAX_BATCH_SIZE, "the largest minibatch")),
        )?;
        count(
            "selector.steps_per_round",
            s.steps_per_round,
            0,
            Some((MAX_STEPS_PER_ROUND, "optimiser steps in one go")),
        )?;
        real(
            "selector.max_grad_norm",
            s.max_grad_norm,
            Low::Above(0.0),
            None,
        )?;
        count(
            "selector.comparisons",
            s.comparisons,
            1,
            Some((MAX_COMPARISONS, "comparisons kept in memory")),
        )?;
        // All held out (1) would leave the selector nothing to train on, for the whole run.
        if !(0.0..1.0).contains(&s.validation_fraction) {
            return refuse(
                "selector.validation_fraction",
                format!(
                    "expected a fraction in [0, 1) (1 holds every comparison out of training), \
                     got {}",
                    s.validation_fraction
                ),
            );
        }
        Ok(())
    }

    fn validate_labels(&self) -> Checked {
        let b = &self.labels;
        count("labels.every_episodes", b.every_episodes, 1, None)?;
        count(
            "labels.per_round",
            b.per_round,
            0,
            Some((
                MAX_QUERIES_PER_ROUND,
                "the query topic holds 128 unanswered queries; more are refused",
            )),
        )?;
        count(
            "labels.from_last_trajectories",
            b.from_last_trajectories,
            1,
            Some((MAX_TRAJECTORIES_KEPT, "trajectories kept in memory")),
        )?;
        count("labels.from_last_steps", b.from_last_steps, 1, None)?;
        if b.per_round == 0 && self.run.algorithm.learns_from_labels() {
            return refuse(
                "labels.per_round",
                format!(
                    "0 labels per round leaves run.algorithm = \"{}\" with no labels at all; it \
                     learns from {} (run.algorithm = \"gcsl\" asks for none)",
                    self.run.algorithm.name(),
                    self.run.algorithm.uses()
                ),
            );
        }
        real32("labels.noise_std", b.noise_std, Low::AtLeast(0.0), None)?;
        real32(
            "labels.min_difference",
            b.min_difference,
            Low::AtLeast(0.0),
            None,
        )?;
        seconds("labels.every_seconds", b.every_seconds, Low::AtLeast(0.0))?;
        if let Some(d) = b.freeze_below_distance {
            real32("labels.freeze_below_distance", d, Low::Above(0.0), None)?;
        }
        if let Some(limit) = b.limit {
            count("labels.limit", limit, 1, None)?;
        }
        count(
            "labels.candidate_pairs",
            b.candidate_pairs,
            1,
            Some((10_000, "pairs scored per query")),
        )?;
        if let Some(path) = &b.replay_from {
            if !path.is_file() {
                return refuse(
                    "labels.replay_from",
                    format!(
                        "expected a label database (runs/NAME/labels.sqlite), but {} is not a file",
                        path.display()
                    ),
                );
            }
            // A label compares two states of its own env: another env's would crash the
            // selector trainer on every restart (or, of the same shape, train it on nonsense).
            if let Some(theirs) = env_of_run_beside(path) {
                if theirs != self.env.name() {
                    return refuse(
                        "labels.replay_from",
                        format!(
                            "{} holds labels of a {theirs} run (its config.toml says so), but this run is {}: replay labels of the same env",
                            path.display(),
                            self.env.name()
                        ),
                    );
                }
            }
        }
        Ok(())
    }

    fn validate_eval_and_runtime(&self) -> Checked {
        count("eval.every_episodes", self.eval.every_episodes, 1, None)?;
        count(
            "eval.episodes",
            self.eval.episodes,
            1,
            Some((MAX_EVAL_EPISODES, "episodes per evaluation")),
        )?;
        probability("eval.greedy_prob", self.eval.greedy_prob)?;
        count(
            "eval.robust_episodes",
            self.eval.robust_episodes,
            1,
            Some((MAX_EVAL_EPISODES, "episodes per evaluation")),
        )?;
        real32(
            "eval.robust_start_noise",
            self.eval.robust_start_noise,
            Low::AtLeast(0.0),
            None,
        )?;
        // The drawn starts must be valid starts of the env (clear of walls and of each other).
        let robust = self.env.with_start_noise(self.eval.robust_start_noise);
        if let Err(e) = robust.validate_params() {
            return refuse(
                "eval.robust_start_noise",
                format!(
                    "the env refuses starts this spread ({}): {e}",
                    self.eval.robust_start_noise
                ),
            );
        }
        count(
            "runtime.torch_threads",
            self.runtime.torch_threads,
            1,
            Some((MAX_TORCH_THREADS, "threads per process")),
        )?;
        count(
            "runtime.checkpoint_every_episodes",
            self.runtime.checkpoint_every_episodes,
            1,
            None,
        )
    }

    fn validate_pipeline(&self) -> Checked {
        let p = &self.pipeline;
        count(
            "pipeline.rollout_workers",
            p.rollout_workers,
            1,
            Some((
                MAX_ROLLOUT_WORKERS,
                "the trajectory topic holds 16 publishers and each weight topic 16 subscribers",
            )),
        )?;
        count(
            "pipeline.snapshot_every_updates",
            p.snapshot_every_updates,
            1,
            Some((
                MAX_SNAPSHOT_EVERY_UPDATES,
                "the learner beats only between snapshots",
            )),
        )?;
        count(
            "pipeline.policy_lag_episodes",
            p.policy_lag_episodes,
            0,
            Some((
                MAX_POLICY_LAG_EPISODES,
                "episodes of updates the learner may owe",
            )),
        )?;
        seconds(
            "pipeline.query_timeout_s",
            p.query_timeout_s,
            Low::Above(0.0),
        )?;
        seconds(
            "pipeline.heartbeat_s",
            p.heartbeat_s,
            Low::AtLeast(MIN_HEARTBEAT_S),
        )?;
        // A silence or a lack of progress shorter than one heartbeat would be every actor's.
        for (key, value, what) in [
            ("pipeline.hung_after_s", p.hung_after_s, "hung"),
            ("pipeline.stalled_after_s", p.stalled_after_s, "stalled"),
        ] {
            // (A NaN passes here and is refused just below.)
            if value <= p.heartbeat_s {
                return refuse(
                    key,
                    format!(
                        "expected more than pipeline.heartbeat_s ({}), got {value}: every actor would count as {what}",
                        p.heartbeat_s
                    ),
                );
            }
            seconds(key, value, Low::Above(0.0))?;
        }
        seconds("pipeline.grace_s", p.grace_s, Low::AtLeast(0.0))?;
        seconds(
            "pipeline.checkpoint_every_s",
            p.checkpoint_every_s,
            Low::Above(0.0),
        )?;
        count(
            "pipeline.web.overlap",
            p.web.overlap,
            1,
            Some((MAX_WEB_OVERLAP, "annotators per question")),
        )?;
        seconds("pipeline.web.answer_s", p.web.answer_s, Low::AtLeast(1.0))?;
        for (key, r) in [
            ("pipeline.rollout_restart", &p.rollout_restart),
            ("pipeline.learner_restart", &p.learner_restart),
            ("pipeline.selector_restart", &p.selector_restart),
            ("pipeline.labeller_restart", &p.labeller_restart),
        ] {
            restart_policy(key, r)?;
        }
        Ok(())
    }
}

/// The back-off doubles with each restart in the window: its longest, before the last of
/// `max_restarts`, must still be a time the supervisor can wait.
fn restart_policy(key: &str, r: &RestartPolicy) -> Checked {
    count(
        &format!("{key}.max_restarts"),
        r.max_restarts,
        0,
        Some((MAX_RESTARTS, "restarts per window")),
    )?;
    seconds(&format!("{key}.window_s"), r.window_s, Low::Above(0.0))?;
    seconds(&format!("{key}.backoff_s"), r.backoff_s, Low::AtLeast(0.0))?;
    let longest = match r.max_restarts {
        0 => 0.0,
        n => r.backoff_s * 2f64.powi(n as i32 - 1),
    };
    if longest > MAX_SECONDS {
        return refuse(
            &format!("{key}.backoff_s"),
            format!(
                "expected the longest back-off, {key}.backoff_s x 2^({key}.max_restarts - 1) = \
                 {} x 2^{} = {longest} s, to be <= {MAX_SECONDS} s (one week)",
                r.backoff_s,
                r.max_restarts - 1
            ),
        );
    }
    Ok(())
}
