//! Learning throughput: `./huge bench --bench learn`.
//! The paper's networks: MLP(400, 600, 600, 300) with a Fourier-feature first layer.
//!
//! The GCSL update is measured twice in the same run: the product's (`huge_learn::adam`, the
//! fused Adam) and, as the baseline, the update as it was before it (libtorch's Adam and tch's
//! gradient clipping, kept here only), with the ratio printed at the end.
//!
//! Each computation runs with 1 and with 2 libtorch intra-op threads (the actors use 1; the
//! machine has 2 cores). Under `cargo bench` the same computations then run in Python PyTorch
//! 2.13 on the same libtorch (benches/python/learn_baseline.py, with the same thread counts),
//! and the ratios Python / Rust are printed. Without a working `import torch` the bench says
//! so and prints no ratio.

mod common;

use criterion::{criterion_group, Criterion};
use huge_learn::gcsl::{GcslLearner, GcslSettings, RelabelledBatch, ReplayBuffer};
use huge_learn::net::NetConfig;
use huge_learn::policy::{DiscretePolicy, Policy};
use huge_learn::selector::{
    bradley_terry_loss, Comparison, GoalSelector, SelectorSettings, SelectorTrainer,
};
use huge_learn::tch::nn::{self, OptimizerConfig};
use huge_learn::tch::{Kind, Tensor};
use huge_protocol::Trajectory;
use rand::{Rng, SeedableRng};
use std::process::Command;

const THREADS: [i32; 2] = [1, 2];

fn paper_net() -> NetConfig {
    NetConfig {
        hidden: vec![400, 600, 600, 300],
        fourier: true,
    }
}

fn replay() -> ReplayBuffer {
    let mut buffer = ReplayBuffer::new(100);
    for k in 0..50 {
        let mut t = Trajectory::with_capacity(2, 1, 2, 70);
        for i in 0..=70 {
            t.states
                .extend_from_slice(&[0.01 * i as f32, 0.01 * k as f32]);
        }
        for i in 0..70 {
            t.actions.push((i % 9) as f32);
        }
        buffer.push(t);
    }
    buffer
}

fn group_name(threads: i32) -> String {
    let plural = if threads == 1 { "" } else { "s" };
    format!("learn_paper_net_{threads}_thread{plural}")
}

/// The GCSL update before the fused Adam: libtorch's Adam (ten kernels per parameter tensor)
/// after tch's clipping, and fresh input tensors each step. The baseline of
/// `gcsl_update_batch_100`, same batch and network.
struct LibtorchAdamUpdate {
    policy: DiscretePolicy,
    optimizer: nn::Optimizer,
    settings: GcslSettings,
    batch: RelabelledBatch,
}

impl LibtorchAdamUpdate {
    fn new(policy: DiscretePolicy, settings: GcslSettings) -> Self {
        let optimizer = nn::Adam::default()
            .build(&policy.vs, settings.learning_rate)
            .unwrap();
        LibtorchAdamUpdate {
            policy,
            optimizer,
            settings,
            batch: RelabelledBatch::default(),
        }
    }

    fn update(&mut self, buffer: &ReplayBuffer, rng: &mut impl Rng) -> f32 {
        buffer.sample_relabelled(self.settings.batch_size, 0..2, rng, &mut self.batch);
        let rows = self.batch.len() as i64;
        let states = Tensor::from_slice(&self.batch.states).view([rows, 2]);
        let goals = Tensor::from_slice(&self.batch.goals).view([rows, 2]);
        let input = Tensor::cat(&[states, goals], 1);
        let targets: Vec<i64> = self.batch.actions.iter().map(|a| *a as i64).collect();
        let loss = self
            .policy
            .forward(&input)
            .log_softmax(-1, Kind::Float)
            .nll_loss(&Tensor::from_slice(&targets));
        self.optimizer
            .backward_step_clip_norm(&loss, self.settings.max_grad_norm);
        loss.double_value(&[]) as f32
    }
}

/// The selector's training step before the fused Adam: libtorch's Adam after tch's
/// clipping, fresh tensors each step, one forward per side. The baseline of
/// `selector_train_step_batch_64`.
struct LibtorchAdamSelectorStep {
    selector: GoalSelector,
    optimizer: nn::Optimizer,
    comparisons: Vec<Comparison>,
}

impl LibtorchAdamSelectorStep {
    fn step(&mut self, rng: &mut impl Rng) -> f32 {
        let picks: Vec<usize> = (0..SELECTOR_BATCH)
            .map(|_| rng.gen_range(0..self.comparisons.len()))
            .collect();
        let (mut left, mut right, mut goals, mut target) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for c in picks.iter().map(|&i| &self.comparisons[i]) {
            left.extend_from_slice(&c.left);
            right.extend_from_slice(&c.right);
            goals.extend_from_slice(&c.goal);
            target.push(c.left_closer as i64);
        }
        let rows = SELECTOR_BATCH as i64;
        let input = |states: &[f32]| {
            let s = Tensor::from_slice(states).view([rows, 2]);
            Tensor::cat(&[s, Tensor::from_slice(&goals).view([rows, 2])], 1)
        };
        let f_left = self.selector.forward(&input(&left));
        let f_right = self.selector.forward(&input(&right));
        let loss = bradley_terry_loss(&f_left, &f_right, &Tensor::from_slice(&target));
        self.optimizer.backward_step_clip_norm(&loss, 5.0);
        loss.double_value(&[]) as f32
    }
}

const SELECTOR_BATCH: usize = 64;

/// 1000 comparisons (the trainer's capacity) around a fixed goal, labelled by distance.
fn comparisons(rng: &mut impl Rng) -> Vec<Comparison> {
    let goal = vec![0.25f32, 0.25];
    let distance = |p: &[f32]| (p[0] - goal[0]).hypot(p[1] - goal[1]);
    (0..1000)
        .map(|_| {
            let left = vec![rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
            let right = vec![rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
            let left_closer = distance(&left) < distance(&right);
            Comparison {
                left,
                right,
                goal: goal.clone(),
                left_closer,
            }
        })
        .collect()
}

const BASELINE_UPDATE: &str = "gcsl_update_batch_100_libtorch_adam";
const BASELINE_SELECTOR_STEP: &str = "selector_train_step_batch_64_libtorch_adam";

const FUNCTIONS: [&str; 4] = [
    "gcsl_update_batch_100",
    "policy_act_batch_1",
    "selector_score_1000_candidates",
    "selector_train_step_batch_64",
];

fn learn(c: &mut Criterion) {
    let guard = huge_learn::init_torch(0, 1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let buffer = replay();
    let settings = GcslSettings {
        learning_rate: 5e-4,
        batch_size: 100,
        max_grad_norm: 5.0,
    };
    let mut learner = GcslLearner::new(
        Policy::Discrete(DiscretePolicy::new(2, 2, 9, &paper_net())),
        0..2,
        settings.clone(),
    )
    .unwrap();
    let mut baseline =
        LibtorchAdamUpdate::new(DiscretePolicy::new(2, 2, 9, &paper_net()), settings);
    let policy = DiscretePolicy::new(2, 2, 9, &paper_net());
    let mut selector = GoalSelector::new(2, 2, &paper_net());
    let mut trainer = SelectorTrainer::new(
        GoalSelector::new(2, 2, &paper_net()),
        SelectorSettings {
            learning_rate: 1e-4,
            batch_size: SELECTOR_BATCH,
            steps_per_round: 1,
            max_grad_norm: 5.0,
            capacity: 1000,
            validation_fraction: 0.0,
        },
    )
    .unwrap();
    let training_set = comparisons(&mut rng);
    for c in &training_set {
        trainer.add(c.clone(), &mut rng);
    }
    let old_selector = GoalSelector::new(2, 2, &paper_net());
    let mut selector_baseline = LibtorchAdamSelectorStep {
        optimizer: nn::Adam::default().build(&old_selector.vs, 1e-4).unwrap(),
        selector: old_selector,
        comparisons: training_set,
    };
    drop(guard);
    let candidates: Vec<f32> = (0..2000).map(|i| (i as f32 * 0.37).sin() * 0.5).collect();
    let mut scores = Vec::new();
    for threads in THREADS {
        huge_learn::tch::set_num_threads(threads);
        let mut group = c.benchmark_group(group_name(threads));
        group.sample_size(30);
        group.bench_function(FUNCTIONS[0], |b| {
            b.iter(|| learner.update(&buffer, &mut rng))
        });
        group.bench_function(BASELINE_UPDATE, |b| {
            b.iter(|| baseline.update(&buffer, &mut rng))
        });
        group.bench_function(FUNCTIONS[1], |b| {
            b.iter(|| policy.act(&[0.4, -0.4], &[0.25, 0.25], true, &mut rng))
        });
        group.bench_function(FUNCTIONS[2], |b| {
            b.iter(|| selector.score_into(&candidates, &[0.25, 0.25], &mut scores))
        });
        group.bench_function(FUNCTIONS[3], |b| b.iter(|| trainer.train_round(&mut rng)));
        group.bench_function(BASELINE_SELECTOR_STEP, |b| {
            b.iter(|| selector_baseline.step(&mut rng))
        });
        group.finish();
    }
}

/// Runs the Python baseline and prints Python / Rust per computation and thread count.
fn python_ratios() {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benches/python/learn_baseline.py"
    );
    let threads: Vec<String> = THREADS.iter().map(|t| t.to_string()).collect();
    // The same budget per measurement as criterion's defaults here (see BENCHMARKS.md).
    let seconds = std::env::var("HUGE_BENCH_PY_SECONDS").unwrap_or_else(|_| "3".into());
    println!("running the Python PyTorch baseline ({script}) ...");
    let out = Command::new("python3")
        .arg(script)
        .args(["--threads", &threads.join(","), "--seconds", &seconds])
        .output();
    let unavailable = |why: String| {
        println!("Python PyTorch baseline UNAVAILABLE, no ratios: {why}");
        println!("(benches/python/setup.sh installs what `import torch` needs)");
    };
    let out = match out {
        Ok(out) => out,
        Err(e) => return unavailable(format!("cannot run python3: {e}")),
    };
    let json: serde_json::Value = match serde_json::from_slice(&out.stdout) {
        Ok(v) => v,
        Err(_) => {
            let stderr = String::from_utf8_lossy(&out.stderr);
            let tail: String = stderr.lines().rev().take(3).collect::<Vec<_>>().join(" | ");
            return unavailable(format!("{} ({tail})", out.status));
        }
    };
    if let Some(error) = json["error"].as_str() {
        return unavailable(error.to_owned());
    }
    println!("Python torch {}", json["torch"]);
    for threads in THREADS {
        for f in FUNCTIONS {
            let py = &json["results"][threads.to_string()][f];
            let ours = common::estimate(&group_name(threads), f);
            if let (Some(median), Some(mad), Some(ours)) =
                (py["median_ns"].as_f64(), py["mad_ns"].as_f64(), ours)
            {
                let base = common::Estimate {
                    median_ns: median,
                    mad_ns: mad,
                };
                common::print_ratio(
                    &format!("{}/{f}", group_name(threads)),
                    ours,
                    "Python PyTorch",
                    base,
                );
            }
        }
    }
}

/// Prints each fused step against its libtorch-Adam baseline of the same run.
fn adam_ratios() {
    for threads in THREADS {
        let group = group_name(threads);
        for (ours, baseline) in [
            (FUNCTIONS[0], BASELINE_UPDATE),
            (FUNCTIONS[3], BASELINE_SELECTOR_STEP),
        ] {
            if let (Some(ours_estimate), Some(base)) = (
                common::estimate(&group, ours),
                common::estimate(&group, baseline),
            ) {
                common::print_ratio(
                    &format!("{group}/{ours}"),
                    ours_estimate,
                    "libtorch's Adam",
                    base,
                );
            }
        }
    }
}

criterion_group!(benches, learn);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    if common::measuring() {
        adam_ratios();
        python_ratios();
    }
}
