//! Learning throughput on one libtorch thread: `./huge bench --bench learn`.
//! The paper's networks: MLP(400, 600, 600, 300) with a Fourier-feature first layer.

use criterion::{criterion_group, criterion_main, Criterion};
use huge_learn::gcsl::{GcslLearner, GcslSettings, ReplayBuffer};
use huge_learn::net::NetConfig;
use huge_learn::policy::{DiscretePolicy, Policy};
use huge_learn::selector::GoalSelector;
use huge_protocol::Trajectory;
use rand::SeedableRng;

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

fn learn(c: &mut Criterion) {
    let _torch = huge_learn::init_torch(0, 1);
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
    let mut group = c.benchmark_group("learn_paper_net_1_thread");
    group.sample_size(30);
    group.bench_function("gcsl_update_batch_100", |b| {
        b.iter(|| learner.update(&buffer, &mut rng))
    });
    let policy = DiscretePolicy::new(2, 2, 9, &paper_net());
    group.bench_function("policy_act_batch_1", |b| {
        b.iter(|| policy.act(&[0.4, -0.4], &[0.25, 0.25], true, &mut rng))
    });
    let mut selector = GoalSelector::new(2, 2, &paper_net());
    let candidates: Vec<f32> = (0..2000).map(|i| (i as f32 * 0.37).sin() * 0.5).collect();
    let mut scores = Vec::new();
    group.bench_function("selector_score_1000_candidates", |b| {
        b.iter(|| selector.score_into(&candidates, &[0.25, 0.25], &mut scores))
    });
    group.finish();
}

criterion_group!(benches, learn);
criterion_main!(benches);
