//! Stepping allocates nothing and is cheap. A counting global allocator (this test binary only)
//! counts allocations made on the test's own thread.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Instant;

use huge_envs::four_rooms::FourRooms;
use huge_envs::{Action, Env};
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
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut a = 0;
    (0..n)
        .map(|_| {
            if rng.gen_bool(0.2) {
                a = rng.gen_range(0..9);
            }
            a
        })
        .collect()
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
