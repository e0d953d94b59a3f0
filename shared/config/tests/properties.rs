//! Property-based tests of the loader: whatever `--set` or a config file holds, it never
//! panics; a numeric key is accepted exactly when its value lies within the bounds the crate
//! documents (the `MAX_*` and `MIN_*` constants), and refused otherwise naming the key.

use huge_config::*;
use proptest::prelude::*;
use std::path::Path;

const FILE: &str = "configs/four_rooms.toml";

fn paper() -> String {
    let path = format!(
        "{}/../../configs/four_rooms.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(path).unwrap()
}

fn parse(text: &str, overrides: &[String]) -> Result<RunConfig, ConfigError> {
    RunConfig::parse(text, Path::new(FILE), overrides)
}

/// The values a key accepts on the paper's Four Rooms config (where another key bounds it,
/// with that key's value there: `explore_length` 20, `horizon` 70, `heartbeat_s` 0.5,
/// `hung_after_s` 10, `max_restarts` 5, `backoff_s` 0.2).
#[derive(Clone, Copy, Debug)]
enum Bounds {
    Int {
        min: i64,
        max: i64,
    },
    /// `single`: the key is an f32 (the value is rounded to one before the check).
    Real {
        min: f64,
        min_open: bool,
        max: f64,
        max_open: bool,
        single: bool,
    },
}

const ANY: i64 = i64::MAX;

const fn int(min: i64, max: i64) -> Bounds {
    Bounds::Int { min, max }
}

const fn closed(min: f64, max: f64) -> Bounds {
    Bounds::Real {
        min,
        min_open: false,
        max,
        max_open: false,
        single: false,
    }
}

const fn above(min: f64, max: f64) -> Bounds {
    Bounds::Real {
        min,
        min_open: true,
        max,
        max_open: false,
        single: false,
    }
}

const fn single(b: Bounds) -> Bounds {
    match b {
        Bounds::Real {
            min,
            min_open,
            max,
            max_open,
            ..
        } => Bounds::Real {
            min,
            min_open,
            max,
            max_open,
            single: true,
        },
        other => other,
    }
}

const WEEK: f64 = MAX_SECONDS;
const F32: f64 = f32::MAX as f64;

fn keys() -> Vec<(&'static str, Bounds)> {
    let kept = MAX_TRAJECTORIES_KEPT as i64;
    let steps = MAX_STEPS_PER_ROUND as i64;
    let batch = MAX_BATCH_SIZE as i64;
    let horizon = MAX_HORIZON as i64;
    // 0.2 s x 2^(n - 1) <= one week: n <= 22.
    let restarts = (1 + (MAX_SECONDS / 0.2).log2().floor() as i64).min(MAX_RESTARTS as i64);
    vec![
        ("seed", int(0, ANY)),
        ("run.timesteps", int(1, MAX_TIMESTEPS as i64)),
        ("run.success_threshold", single(closed(0.0, 1.0))),
        ("rollout.horizon", int(20, horizon)),
        ("rollout.frontier_start", int(1, horizon)),
        ("rollout.frontier_growth", int(0, horizon)),
        ("rollout.frontier_every", int(1, ANY)),
        ("rollout.explore_length", int(0, 70)),
        ("rollout.repeat_action_prob", closed(0.0, 1.0)),
        ("rollout.stop_window", int(1, ANY)),
        ("rollout.stop_radius", single(closed(0.0, F32))),
        ("rollout.random_episodes", int(0, ANY)),
        ("rollout.goal_every", int(1, ANY)),
        (
            "rollout.goal_candidates",
            int(1, MAX_GOAL_CANDIDATES as i64),
        ),
        ("rollout.candidate_last_steps", int(1, ANY)),
        ("rollout.candidate_last_trajectories", int(1, kept)),
        ("rollout.greedy_prob", closed(0.0, 1.0)),
        ("rollout.final_goal_prob", closed(0.0, 1.0)),
        ("rollout.temperature", single(above(0.0, F32))),
        ("learner.learning_rate", above(0.0, MAX_LEARNING_RATE)),
        ("learner.batch_size", int(1, batch)),
        ("learner.updates_per_episode", int(0, steps)),
        ("learner.max_grad_norm", above(0.0, f64::MAX)),
        ("learner.replay_trajectories", int(1, kept)),
        ("learner.action_mixture", int(1, MAX_ACTION_MIXTURE as i64)),
        ("selector.learning_rate", above(0.0, MAX_LEARNING_RATE)),
        ("selector.batch_size", int(1, batch)),
        ("selector.steps_per_round", int(0, steps)),
        ("selector.max_grad_norm", above(0.0, f64::MAX)),
        ("selector.comparisons", int(1, MAX_COMPARISONS as i64)),
        (
            "selector.validation_fraction",
            Bounds::Real {
                min: 0.0,
                min_open: false,
                max: 1.0,
                max_open: true,
                single: false,
            },
        ),
        ("labels.every_episodes", int(1, ANY)),
        // 0 is refused for the shipped configs' HUGE, which learns from labels (gcsl may ask none).
        ("labels.per_round", int(1, MAX_QUERIES_PER_ROUND as i64)),
        ("labels.limit", int(1, ANY)),
        ("labels.from_last_trajectories", int(1, kept)),
        ("labels.from_last_steps", int(1, ANY)),
        ("labels.noise_std", single(closed(0.0, F32))),
        ("labels.min_difference", single(closed(0.0, F32))),
        ("labels.every_seconds", closed(0.0, WEEK)),
        ("eval.every_episodes", int(1, ANY)),
        ("eval.episodes", int(1, MAX_EVAL_EPISODES as i64)),
        ("runtime.torch_threads", int(1, MAX_TORCH_THREADS as i64)),
        ("runtime.checkpoint_every_episodes", int(1, ANY)),
        (
            "pipeline.rollout_workers",
            int(1, MAX_ROLLOUT_WORKERS as i64),
        ),
        (
            "pipeline.snapshot_every_updates",
            int(1, MAX_SNAPSHOT_EVERY_UPDATES as i64),
        ),
        (
            "pipeline.policy_lag_episodes",
            int(0, MAX_POLICY_LAG_EPISODES as i64),
        ),
        ("pipeline.query_timeout_s", above(0.0, WEEK)),
        (
            "pipeline.heartbeat_s",
            Bounds::Real {
                min: MIN_HEARTBEAT_S,
                min_open: false,
                max: 10.0,
                max_open: true,
                single: false,
            },
        ),
        ("pipeline.hung_after_s", above(0.5, WEEK)),
        ("pipeline.stalled_after_s", above(0.5, WEEK)),
        ("pipeline.grace_s", closed(0.0, WEEK)),
        ("pipeline.checkpoint_every_s", above(0.0, WEEK)),
        ("pipeline.learner_restart.max_restarts", int(0, restarts)),
        ("pipeline.learner_restart.window_s", above(0.0, WEEK)),
        // 0.2 s doubled 4 times (max_restarts 5) must stay within a week.
        (
            "pipeline.learner_restart.backoff_s",
            closed(0.0, WEEK / 16.0),
        ),
        ("pipeline.labeller_restart.window_s", above(0.0, WEEK)),
    ]
}

/// A float as TOML writes it (Rust's shortest round-trip form; TOML spells NaN `nan`).
fn toml_float(f: f64) -> String {
    if f.is_nan() {
        "nan".into()
    } else {
        format!("{f:?}")
    }
}

/// A value for a key, and the number it stands for.
#[derive(Clone, Debug)]
struct Value {
    text: String,
    number: f64,
    integer: Option<i64>,
}

fn int_value(i: i64) -> Value {
    Value {
        text: i.to_string(),
        number: i as f64,
        integer: Some(i),
    }
}

fn real_value(f: f64) -> Value {
    Value {
        text: toml_float(f),
        number: f,
        integer: None,
    }
}

/// Values around the bounds, anywhere in the type, and odd ones (NaN, infinities, -0).
fn values(bounds: Bounds) -> BoxedStrategy<Value> {
    match bounds {
        Bounds::Int { min, max } => prop_oneof![
            any::<i64>(),
            (-3i64..=3).prop_map(move |d| min.saturating_add(d)),
            (-3i64..=3).prop_map(move |d| max.saturating_add(d)),
            -10i64..2_000,
            Just(i64::MIN),
            Just(i64::MAX),
        ]
        .prop_map(int_value)
        .boxed(),
        Bounds::Real { min, max, .. } => prop_oneof![
            any::<f64>().prop_map(real_value),
            prop_oneof![
                Just(f64::NAN),
                Just(f64::INFINITY),
                Just(f64::NEG_INFINITY),
                Just(-0.0),
                Just(0.0),
                Just(min),
                Just(max),
                Just(f64::MIN_POSITIVE),
                Just(1e39),
                Just(1e300),
            ]
            .prop_map(real_value),
            (-1e6f64..1e6).prop_map(real_value),
            (-2f64..2.0).prop_map(real_value),
            (0.9f64..1.1).prop_map(move |k| real_value(min * k)),
            (0.9f64..1.1).prop_map(move |k| real_value(max * k)),
            // A TOML integer where a float is expected is read as that float.
            (-5i64..1_000_000).prop_map(|i| Value {
                integer: None,
                ..int_value(i)
            }),
        ]
        .boxed(),
    }
}

fn within(bounds: Bounds, v: &Value) -> bool {
    match bounds {
        Bounds::Int { min, max } => v.integer.is_some_and(|i| (min..=max).contains(&i)),
        Bounds::Real {
            min,
            min_open,
            max,
            max_open,
            single,
        } => {
            let x = if single {
                v.number as f32 as f64
            } else {
                v.number
            };
            x.is_finite()
                && if min_open { x > min } else { x >= min }
                && if max_open { x < max } else { x <= max }
        }
    }
}

/// One key of the table and a value for it.
fn key_and_value() -> impl Strategy<Value = (&'static str, Bounds, Value)> {
    let keys = keys();
    (0..keys.len()).prop_flat_map(move |i| {
        let (key, bounds) = keys[i];
        values(bounds).prop_map(move |v| (key, bounds, v))
    })
}

/// A key and a value its type cannot hold (a fraction only for an integer key).
fn wrong_type() -> impl Strategy<Value = (&'static str, String)> {
    let keys = keys();
    (0..keys.len()).prop_flat_map(move |i| {
        let (key, bounds) = keys[i];
        let mut wrong = vec![
            Just("\"text\"".to_owned()).boxed(),
            Just("true".to_owned()).boxed(),
            Just("[1, 2]".to_owned()).boxed(),
            Just("{ a = 1 }".to_owned()).boxed(),
            Just("1979-05-27".to_owned()).boxed(),
        ];
        if matches!(bounds, Bounds::Int { .. }) {
            wrong.push((-1000i64..1000).prop_map(|i| format!("{i}.5")).boxed());
        }
        (Just(key), proptest::strategy::Union::new(wrong))
    })
}

/// The number at `key` in the resolved config (`a.b.c`), as it would be written to a run.
fn resolved(config: &RunConfig, key: &str) -> toml::Value {
    let table: toml::Table = toml::from_str(&config.to_toml()).unwrap();
    let mut node = toml::Value::Table(table);
    for part in key.split('.') {
        node = node.get(part).unwrap_or_else(|| panic!("{key}")).clone();
    }
    node
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    #[test]
    fn a_numeric_override_is_accepted_exactly_within_its_documented_bounds(
        (key, bounds, value) in key_and_value()
    ) {
        let text = paper();
        let set = format!("{key}={}", value.text);
        match parse(&text, std::slice::from_ref(&set)) {
            Ok(config) => {
                prop_assert!(within(bounds, &value), "{set} accepted, outside {bounds:?}");
                let stored = resolved(&config, key);
                match value.integer {
                    Some(i) => prop_assert_eq!(stored.as_integer(), Some(i), "{}", set),
                    None => {
                        // An f32 key is written as the f32 it holds.
                        let f = stored.as_float().unwrap();
                        prop_assert!(f == value.number || f as f32 == value.number as f32,
                            "{set} came back as {f}");
                    }
                }
                // What a run writes to its directory loads again, unchanged.
                prop_assert_eq!(parse(&config.to_toml(), &[]).unwrap(), config);
            }
            Err(e) => {
                let e = e.to_string();
                prop_assert!(!within(bounds, &value), "{set} refused within {bounds:?}: {e}");
                prop_assert!(e.contains(key), "{set}: the error does not name the key: {e}");
            }
        }
    }

    #[test]
    fn several_numeric_overrides_at_once_never_panic_and_a_refusal_names_one_of_them(
        sets in proptest::collection::vec(key_and_value(), 1..6)
    ) {
        let overrides: Vec<String> =
            sets.iter().map(|(k, _, v)| format!("{k}={}", v.text)).collect();
        if let Err(e) = parse(&paper(), &overrides) {
            let e = e.to_string();
            prop_assert!(sets.iter().any(|(k, _, _)| e.contains(k)), "{overrides:?}: {e}");
        }
    }

    #[test]
    fn a_value_of_the_wrong_type_is_refused_naming_the_key((key, value) in wrong_type()) {
        let set = format!("{key}={value}");
        let e = parse(&paper(), std::slice::from_ref(&set)).expect_err(&set).to_string();
        prop_assert!(e.contains(key), "{set}: {e}");
    }

    #[test]
    fn an_environment_parameter_of_any_value_never_panics_the_loader(
        key in prop::sample::select(vec![
            "env.arena_half_size", "env.wall_radius", "env.border_wall_radius",
            "env.agent_radius", "env.start_noise", "env.step_size", "env.success_threshold",
        ]),
        value in prop_oneof![any::<f64>(), -2f64..2.0, Just(0.0)],
    ) {
        let set = format!("{key}={}", toml_float(value));
        if let Err(ConfigError::Key { key: refused, .. }) = parse(&paper(), &[set]) {
            prop_assert!(refused.starts_with("env"), "{refused}");
        }
    }

    #[test]
    fn arbitrary_text_never_panics_the_parser(text in any::<String>()) {
        let _ = parse(&text, &[]);
    }

    #[test]
    fn toml_like_text_never_panics_the_parser(
        text in "(\\[[a-z_.]{0,12}\\]\n|[a-z_.\"]{1,14} ?= ?([-+0-9eE._]{1,10}|nan|inf|-inf|true|\"[a-z_]{0,6}\"|\\[[-0-9., a-z]{0,16}\\]|\\{[ a-z_=0-9.,]{0,24}\\})\n){0,24}"
    ) {
        let _ = parse(&text, &[]);
    }

    #[test]
    fn the_shipped_config_with_lines_dropped_repeated_or_changed_never_panics_the_parser(
        edits in proptest::collection::vec(
            (any::<prop::sample::Index>(), 0..3u8, "[-+0-9a-z_.\\[\\]{}=\" ]{0,12}"),
            1..8,
        )
    ) {
        let mut lines: Vec<String> = paper().lines().map(str::to_owned).collect();
        for (at, op, token) in edits {
            let i = at.index(lines.len());
            match op {
                0 => { lines.remove(i); }
                1 => { let line = lines[i].clone(); lines.insert(i, line); }
                _ => {
                    let line = &mut lines[i];
                    let cut = line.find('=').map_or(line.len(), |e| e + 1);
                    line.truncate(cut);
                    line.push_str(&token);
                }
            }
            if lines.is_empty() { break; }
        }
        let _ = parse(&lines.join("\n"), &[]);
    }

    #[test]
    fn an_arbitrary_override_never_panics_the_loader(
        overrides in proptest::collection::vec(
            prop_oneof![any::<String>(), "[a-z_.]{0,20}=[-+0-9a-z_.\\[\\]{}=\" ]{0,16}"],
            0..4,
        )
    ) {
        let _ = parse(&paper(), &overrides);
    }
}
