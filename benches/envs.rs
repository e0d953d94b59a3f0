//! Environment throughput on one core: `./huge bench --bench envs`.
//!
//! For every benchmark: steps per second under a persistent random policy (the episode is
//! reset, untimed, every `horizon` steps so the states stay those of real episodes), and the
//! cost of a reset on its own. Single-threaded: this is the cost per core.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use huge_envs::four_rooms::FourRooms;
use huge_envs::kitchen::{Kitchen, KitchenParams};
use huge_envs::maze::Maze;
use huge_envs::pick_place::{BanduParams, PickPlace, StackingParams};
use huge_envs::pusher::Pusher;
use huge_envs::{Action, ActionSpace, Env};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

/// Pre-drawn actions, so the bench measures the env and not the rng. Discrete ones persist
/// (a new direction with probability 0.2) so that walls, corners and doors get hit, as in a
/// policy's episodes; continuous ones are uniform pick/place points in the action box.
enum Plan {
    Discrete(Vec<usize>),
    Continuous(Vec<[f32; 2]>),
}

impl Plan {
    fn for_env(env: &dyn Env, n: usize) -> Plan {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        match &env.spec().action_space {
            ActionSpace::Discrete { n: k } => {
                let mut a = 0;
                Plan::Discrete(
                    (0..n)
                        .map(|_| {
                            if rng.gen_bool(0.2) {
                                a = rng.gen_range(0..*k);
                            }
                            a
                        })
                        .collect(),
                )
            }
            ActionSpace::Continuous { low, high } => Plan::Continuous(
                (0..n)
                    .map(|_| {
                        [
                            rng.gen_range(low[0]..=high[0]),
                            rng.gen_range(low[1]..=high[1]),
                        ]
                    })
                    .collect(),
            ),
        }
    }

    fn action(&self, i: usize) -> Action<'_> {
        match self {
            Plan::Discrete(a) => Action::Discrete(a[i % a.len()]),
            Plan::Continuous(a) => Action::Continuous(&a[i % a.len()]),
        }
    }
}

/// One bench group per environment: `step` (throughput in steps/s) and `reset`.
fn bench_env(c: &mut Criterion, name: &str, mut env: Box<dyn Env>, horizon: usize, slow: bool) {
    let plan = Plan::for_env(env.as_ref(), 4096);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = vec![0f32; env.spec().obs_dim];
    env.reset(&mut rng, &mut obs);
    let mut group = c.benchmark_group(format!("env_{name}"));
    if slow {
        // The rapier 3D scenes step in tens of microseconds to milliseconds: fewer samples.
        group.sample_size(20);
    }
    group.throughput(Throughput::Elements(1));
    let mut t = 0usize;
    let mut i = 0usize;
    group.bench_function("step", |b| {
        b.iter_custom(|iters| {
            // Time whole chunks of an episode (a clock read per step would cost as much as a
            // Four Rooms step); the reset between episodes is not timed.
            let mut total = Duration::ZERO;
            let mut left = iters as usize;
            while left > 0 {
                if t == horizon {
                    env.reset(&mut rng, &mut obs);
                    t = 0;
                }
                let chunk = left.min(horizon - t);
                let start = Instant::now();
                for _ in 0..chunk {
                    env.step(plan.action(i), &mut obs);
                    i += 1;
                }
                total += start.elapsed();
                black_box(&obs);
                t += chunk;
                left -= chunk;
            }
            total
        })
    });
    group.bench_function("reset", |b| {
        b.iter(|| env.reset(&mut rng, black_box(&mut obs)))
    });
    group.finish();
}

fn envs(c: &mut Criterion) {
    // Horizons of the configs (configs/*.toml), and of the paper's code for the others
    // (docs/PAPER.md, "Kitchen" and "Block stacking and Bandu": kitchen 200, stacking 10,
    // Bandu 12).
    bench_env(c, "four_rooms", Box::new(FourRooms::default()), 70, false);
    bench_env(c, "maze", Box::new(Maze::default()), 250, false);
    bench_env(c, "pusher", Box::new(Pusher::default()), 150, false);
    let stacking = PickPlace::stacking(StackingParams::default()).expect("default stacking");
    bench_env(c, "stacking", Box::new(stacking), 10, true);
    let bandu = PickPlace::bandu(BanduParams::default()).expect("default bandu");
    bench_env(c, "bandu", Box::new(bandu), 12, true);
    let kitchen = Kitchen::new(KitchenParams::default()).expect("default kitchen");
    bench_env(c, "kitchen", Box::new(kitchen), 200, true);
}

criterion_group!(benches, envs);
criterion_main!(benches);
