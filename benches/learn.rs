//! Learning throughput: `./huge bench --bench learn`.
//! The paper's networks: MLP(400, 600, 600, 300) with a Fourier-feature first layer.
//!
//! Each computation runs with 1 and with 2 libtorch intra-op threads (the actors use 1; the
//! machine has 2 cores). Under `cargo bench` the same computations then run in Python PyTorch
//! 2.13 on the same libtorch (benches/python/learn_baseline.py, with the same thread counts),
//! and the ratios Python / Rust are printed. Without a working `import torch` the bench says
//! so and prints no ratio.

mod common;

use criterion::{criterion_group, Criterion};
use huge_learn::gcsl::{GcslLearner, GcslSettings, ReplayBuffer};
use huge_learn::net::NetConfig;
use huge_learn::policy::{DiscretePolicy, Policy};
use huge_learn::selector::GoalSelector;
use huge_protocol::Trajectory;
use rand::SeedableRng;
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

const FUNCTIONS: [&str; 3] = [
    "gcsl_update_batch_100",
    "policy_act_batch_1",
    "selector_score_1000_candidates",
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
        settings,
    )
    .unwrap();
    let policy = DiscretePolicy::new(2, 2, 9, &paper_net());
    let mut selector = GoalSelector::new(2, 2, &paper_net());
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
        group.bench_function(FUNCTIONS[1], |b| {
            b.iter(|| policy.act(&[0.4, -0.4], &[0.25, 0.25], true, &mut rng))
        });
        group.bench_function(FUNCTIONS[2], |b| {
            b.iter(|| selector.score_into(&candidates, &[0.25, 0.25], &mut scores))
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

criterion_group!(benches, learn);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    if common::measuring() {
        python_ratios();
    }
}
