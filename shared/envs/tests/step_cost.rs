//! Stepping allocates nothing and is cheap. A counting global allocator (this test binary only)
//! counts allocations made on the test's own thread.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Instant;

use huge_envs::four_rooms::FourRooms;
use huge_envs::kitchen::Kitchen;
use huge_envs::maze::Maze;
use huge_envs::pick_place::{BanduParams, PickPlace, StackingParams};
use huge_envs::pusher::Pusher;
use huge_envs::{Action, ActionSpace, Env};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(|n| n.get())
}

/// Random actions that hit walls, corners and doors often (persistent directions).
fn actions(n: usize) -> Vec<usize> {
    actions_of(n, 9)
}

/// `n` persistent random actions among `k`.
fn actions_of(n: usize, k: usize) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut a = 0;
    (0..n)
        .map(|_| {
            if rng.gen_bool(0.2) {
                a = rng.gen_range(0..k);
            }
            a
        })
        .collect()
}

fn discrete_actions(env: &dyn Env) -> usize {
    match env.spec().action_space {
        ActionSpace::Discrete { n } => n,
        ActionSpace::Continuous { .. } => panic!("a discrete env"),
    }
}

/// Allocations made by `steps` steps (resetting every `horizon`), after a warm-up episode.
fn step_allocations(env: &mut dyn Env, steps: usize, horizon: usize) -> usize {
    let plan = actions_of(steps, discrete_actions(env));
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    let goal = env.final_goal().to_vec();
    // Warm-up: buffers that grow on first use (rapier's contact and solver vectors) may
    // allocate once.
    env.reset(&mut rng, &mut obs);
    for &a in plan.iter().take(horizon) {
        env.step(Action::Discrete(a), &mut obs);
    }
    let before = allocations();
    let mut total = 0.0;
    for (i, &a) in plan.iter().enumerate() {
        if i % horizon == 0 {
            env.reset(&mut rng, &mut obs);
        }
        env.step(Action::Discrete(a), &mut obs);
        total += env.oracle_distance(&obs, &goal) + env.success(&obs, &goal);
    }
    assert!(total.is_finite());
    allocations() - before
}

#[test]
fn the_maze_steps_resets_and_scores_without_allocating() {
    assert_eq!(step_allocations(&mut Maze::default(), 20_000, 250), 0);
}

/// Rapier 0.36 allocates inside `PhysicsPipeline::step`, so the pusher's step is not
/// allocation-free: once per physics step its solver collects a fresh `Vec` of per-worker cursors
/// (`StageSync::new`), once per physics step after a body was changed through `&mut` the
/// modified-body list is `mem::take`n (losing its capacity), and new contact manifolds allocate
/// when contacts begin. With 10 physics steps a step that is about 10-13 small allocations;
/// this bounds them. The pusher's own code (oracle, success) allocates nothing.
#[test]
fn the_pusher_allocates_only_inside_rapier_and_boundedly() {
    let mut env = Pusher::default();
    let steps = 3_000;
    let n = step_allocations(&mut env, steps, 150);
    let substeps = env.params().substeps;
    println!("pusher: {:.2} allocations a step", n as f64 / steps as f64);
    assert!(
        n <= steps * (substeps + substeps / 2),
        "{n} allocations in {steps} steps"
    );

    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut obs = [0.0f32; 4];
    env.reset(&mut rng, &mut obs);
    let states: Vec<[f32; 4]> = actions_of(500, 9)
        .into_iter()
        .map(|a| {
            env.step(Action::Discrete(a), &mut obs);
            obs
        })
        .collect();
    let goal = env.final_goal().to_vec();
    let before = allocations();
    let total: f32 = states
        .iter()
        .map(|s| env.oracle_distance(s, &goal) + env.success(s, &goal))
        .sum();
    assert_eq!(allocations() - before, 0, "allocations while scoring");
    assert!(total.is_finite());
}

/// Steps a second of `env` (resetting every `horizon`) and returns nanoseconds a step.
fn time_steps(env: &mut dyn Env, steps: usize, horizon: usize) -> f64 {
    let plan = actions_of(steps, discrete_actions(env));
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    env.reset(&mut rng, &mut obs);
    let t = Instant::now();
    for (i, &a) in plan.iter().enumerate() {
        if i % horizon == 0 {
            env.reset(&mut rng, &mut obs);
        }
        env.step(Action::Discrete(a), &mut obs);
    }
    t.elapsed().as_nanos() as f64 / plan.len() as f64
}

/// Oracle and render cost at the states of a short random run.
fn time_scoring(env: &mut dyn Env) -> (f64, f64) {
    let plan = actions_of(2000, discrete_actions(env));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    env.reset(&mut rng, &mut obs);
    let mut states = Vec::new();
    for &a in &plan {
        env.step(Action::Discrete(a), &mut obs);
        states.push(obs.clone());
    }
    let goal = env.final_goal().to_vec();
    let t = Instant::now();
    let mut sum = 0.0;
    for _ in 0..50 {
        for s in &states {
            sum += env.oracle_distance(s, &goal);
        }
    }
    let oracle_ns = t.elapsed().as_nanos() as f64 / (50.0 * states.len() as f64);
    assert!(sum.is_finite());
    let mut img = huge_envs::Rgb64::new();
    let t = Instant::now();
    for s in &states {
        env.render(s, Some(&goal), &mut img);
    }
    let render_us = t.elapsed().as_secs_f64() * 1e6 / states.len() as f64;
    (oracle_ns, render_us)
}

/// Steps per second on one core for the maze and the pusher:
/// `cargo test -p huge-envs --release --test step_cost -- --ignored --nocapture`.
#[test]
#[ignore = "timing; run with --release"]
fn the_maze_and_the_pusher_step_fast_enough() {
    let mut maze = Maze::default();
    let maze_ns = time_steps(&mut maze, 1 << 19, 250);
    let (maze_oracle, maze_render) = time_scoring(&mut maze);
    let mut pusher = Pusher::default();
    let pusher_ns = time_steps(&mut pusher, 1 << 15, 150);
    let (pusher_oracle, pusher_render) = time_scoring(&mut pusher);
    println!(
        "maze: step {maze_ns:.0} ns ({:.0} steps/s), oracle {maze_oracle:.0} ns, render \
         {maze_render:.1} us",
        1e9 / maze_ns
    );
    println!(
        "pusher: step {pusher_ns:.0} ns ({:.0} steps/s), oracle {pusher_oracle:.0} ns, render \
         {pusher_render:.1} us",
        1e9 / pusher_ns
    );
    assert!(maze_ns < 2_000.0, "maze step took {maze_ns} ns");
    assert!(pusher_ns < 200_000.0, "pusher step took {pusher_ns} ns");
}

#[test]
fn stepping_resetting_and_scoring_allocate_nothing() {
    let mut env = FourRooms::default();
    let plan = actions(20_000);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = [0.0f32; 2];
    let goal = env.final_goal().to_vec();
    let before = allocations();
    let mut total = 0.0;
    for (i, &a) in plan.iter().enumerate() {
        if i % 70 == 0 {
            env.reset(&mut rng, &mut obs);
        }
        env.step(Action::Discrete(a), &mut obs);
        total += env.oracle_distance(&obs, &goal) + env.success(&obs, &goal);
    }
    assert_eq!(allocations() - before, 0, "allocations while stepping");
    assert!(total.is_finite());
}

/// Timing is only meaningful optimised:
/// `cargo test -p huge-envs --release --test step_cost -- --ignored --nocapture`.
#[test]
#[ignore = "timing; run with --release"]
fn a_step_takes_well_under_a_microsecond() {
    let mut env = FourRooms::default();
    let plan = actions(1 << 20);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = [0.0f32; 2];
    env.reset(&mut rng, &mut obs);
    let t = Instant::now();
    for (i, &a) in plan.iter().enumerate() {
        if i % 70 == 0 {
            env.reset(&mut rng, &mut obs);
        }
        env.step(Action::Discrete(a), &mut obs);
    }
    let step_ns = t.elapsed().as_nanos() as f64 / plan.len() as f64;
    let goal = env.final_goal().to_vec();
    let t = Instant::now();
    let mut sum = 0.0;
    for i in 0..plan.len() {
        let p = [
            ((i % 97) as f32 / 97.0 - 0.5),
            ((i % 89) as f32 / 89.0 - 0.5),
        ];
        sum += env.oracle_distance(&p, &goal);
    }
    let oracle_ns = t.elapsed().as_nanos() as f64 / plan.len() as f64;
    let mut img = huge_envs::Rgb64::new();
    let t = Instant::now();
    for i in 0..2000 {
        env.render(&[0.4 - (i % 10) as f32 * 0.01, -0.4], Some(&goal), &mut img);
    }
    let render_us = t.elapsed().as_secs_f64() * 1e6 / 2000.0;
    println!("step {step_ns:.0} ns, oracle {oracle_ns:.0} ns, render {render_us:.1} us ({sum:.1})");
    assert!(step_ns < 1000.0, "step took {step_ns} ns");
}

/// Pick-and-place steps that keep picking and placing: picks at the objects' starts and goals,
/// places at random spots near the goals (stacks, falls) and over bare table.
fn pick_place_actions(env: &PickPlace, n: usize) -> Vec<[f32; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let spots: Vec<[f32; 2]> = env
        .params()
        .objects
        .iter()
        .flat_map(|o| [o.start, o.goal])
        .collect();
    (0..n)
        .map(|_| {
            let s = spots[rng.gen_range(0..spots.len())];
            [
                s[0] + rng.gen_range(-0.03..0.03),
                s[1] + rng.gen_range(-0.03..0.03),
            ]
        })
        .collect()
}

/// Allocations and wall time of `steps` pick-or-place steps (resetting every `horizon`, and a
/// reset rebuilds the physics world), and whether scoring allocates.
fn pick_place_cost(env: &mut PickPlace, steps: usize, horizon: usize) -> (f64, f64, f64) {
    let plan = pick_place_actions(env, steps);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    let goal = env.final_goal().to_vec();
    env.reset(&mut rng, &mut obs);
    for a in plan.iter().take(horizon) {
        env.step(Action::Continuous(a), &mut obs);
    }
    let (mut step_allocs, mut reset_allocs) = (0, 0);
    let mut states = Vec::with_capacity(steps);
    let t = Instant::now();
    for (i, a) in plan.iter().enumerate() {
        if i % horizon == 0 {
            let before = allocations();
            env.reset(&mut rng, &mut obs);
            reset_allocs += allocations() - before;
        }
        let before = allocations();
        env.step(Action::Continuous(a), &mut obs);
        step_allocs += allocations() - before;
        states.push(obs.clone());
    }
    let step_us = t.elapsed().as_secs_f64() * 1e6 / steps as f64;
    let before = allocations();
    let total: f32 = states
        .iter()
        .map(|s| env.oracle_distance(s, &goal) + env.success(s, &goal))
        .sum();
    assert_eq!(allocations() - before, 0, "allocations while scoring");
    assert!(total.is_finite());
    let resets = steps.div_ceil(horizon);
    (
        step_allocs as f64 / steps as f64,
        reset_allocs as f64 / resets as f64,
        step_us,
    )
}

/// Block stacking and Bandu step through rapier3d 0.36, which allocates inside each physics
/// step (its solver's per-step scratch, new contact manifolds), and a step simulates until the
/// scene is still (at most `max_settle_steps` physics steps); a reset rebuilds the world. This
/// bounds those allocations (a few per physics step) and checks that the oracle and success
/// allocate nothing. Prints allocations and microseconds a step (time only meaningful with
/// `--release`).
#[test]
fn pick_and_place_allocate_only_inside_rapier_and_boundedly() {
    for mut env in [
        PickPlace::stacking(StackingParams::stacking()).unwrap(),
        PickPlace::bandu(BanduParams::default()).unwrap(),
    ] {
        let (per_step, per_reset, step_us) = pick_place_cost(&mut env, 200, 10);
        println!(
            "{}: {per_step:.1} allocations a step, {per_reset:.0} a reset, {step_us:.0} us a step",
            env.spec().name
        );
        let max = env.params().max_settle_steps as f64;
        assert!(per_step <= 4.0 * max, "{per_step} allocations a step");
    }
}

/// The kitchen steps through rapier3d 0.36 (8 physics steps a step), which allocates inside each
/// physics step; the doors are put back on their joints after each step (a mutable access that
/// queues them in rapier's modified list). This bounds the allocations a step, checks that the
/// oracle and success allocate nothing, and prints microseconds a step (meaningful with
/// `--release`).
#[test]
fn the_kitchen_allocates_only_inside_rapier_and_boundedly() {
    let mut env = Kitchen::default();
    let steps = 2_000;
    let t = Instant::now();
    let n = step_allocations(&mut env, steps, 100);
    let us = t.elapsed().as_secs_f64() * 1e6 / (steps + 100) as f64;
    let substeps = env.params().substeps;
    println!(
        "kitchen: {:.2} allocations a step (resets included), {us:.0} us a step",
        n as f64 / steps as f64
    );
    // A reset rebuilds the world (a few hundred allocations, every 100 steps).
    assert!(
        n <= steps * (4 * substeps + 10),
        "{n} allocations in {steps} steps"
    );
}
