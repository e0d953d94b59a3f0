//! Environment throughput on one core: `./huge bench --bench envs`.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use huge_envs::four_rooms::FourRooms;
use huge_envs::{Action, Env};
use rand::{Rng, SeedableRng};

fn four_rooms(c: &mut Criterion) {
    let mut env = FourRooms::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut obs = [0f32; 2];
    env.reset(&mut rng, &mut obs);
    // Pre-drawn actions so the bench measures the env, not the rng.
    let actions: Vec<usize> = (0..4096).map(|_| rng.gen_range(0..9)).collect();
    let mut group = c.benchmark_group("four_rooms");
    group.throughput(Throughput::Elements(actions.len() as u64));
    group.bench_function("step_x4096_random_walk", |b| {
        b.iter(|| {
            for &a in &actions {
                env.step(Action::Discrete(a), &mut obs);
            }
            black_box(obs)
        })
    });
    group.throughput(Throughput::Elements(1));
    group.bench_function("reset", |b| {
        b.iter(|| env.reset(&mut rng, black_box(&mut obs)))
    });
    group.bench_function("oracle_distance", |b| {
        b.iter(|| env.oracle_distance(black_box(&[0.4, -0.4]), black_box(&[0.25, 0.25])))
    });
    group.finish();
}

criterion_group!(benches, four_rooms);
criterion_main!(benches);
