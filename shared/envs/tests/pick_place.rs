//! Behaviour of block stacking and Bandu: picks, places, stacks that stay and blocks that fall,
//! the oracle at hand-computed states, success, seeded resets, renders and action clipping.

use huge_envs::pick_place::{BanduParams, PickPlace, StackingParams, CARRY_HEIGHT};
use huge_envs::{Action, ActionSpace, Env, Rgb64, RENDER_SIZE};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The stacking goal of every block (docs/PAPER.md, "Block stacking and Bandu").
const GOAL: [f32; 2] = [0.653125, 0.18125];
/// Stacking starts: red, green, blue (stacking order).
const RED_START: [f32; 2] = [0.5, 0.2];
const GREEN_START: [f32; 2] = [0.41249626, 0.08437618];
const BLUE_START: [f32; 2] = [0.61249626, -0.2];
/// Half-size of a stacking cube.
const HALF: f32 = 0.025;

fn stacking() -> PickPlace {
    PickPlace::stacking(StackingParams::stacking()).expect("the paper's stacking is valid")
}

fn bandu() -> PickPlace {
    PickPlace::bandu(BanduParams::default()).expect("the paper's bandu is valid")
}

fn reset(env: &mut PickPlace, seed: u64) -> Vec<f32> {
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.reset(&mut ChaCha8Rng::seed_from_u64(seed), &mut obs);
    obs
}

fn act(env: &mut PickPlace, xy: [f32; 2]) -> Vec<f32> {
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.step(Action::Continuous(&xy), &mut obs);
    obs
}

/// Picks at `from`, then places at `to`; returns the observation after the place.
fn move_object(env: &mut PickPlace, from: [f32; 2], to: [f32; 2]) -> Vec<f32> {
    let obs = act(env, from);
    assert_eq!(obs[2], 1.0, "a pick at {from:?} took something: {obs:?}");
    let obs = act(env, to);
    assert_eq!(obs[2], 0.0, "the place at {to:?} let go: {obs:?}");
    obs
}

fn xy(obs: &[f32], i: usize) -> [f32; 2] {
    [obs[3 + 2 * i], obs[4 + 2 * i]]
}

fn z(obs: &[f32], n: usize, i: usize) -> f32 {
    obs[3 + 2 * n + i]
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// A stacking state: end effector, held bit, the three blocks' `(x, y)` and heights.
fn stack_state(ee: [f32; 2], blocks: [[f32; 3]; 3]) -> Vec<f32> {
    let mut s = vec![ee[0], ee[1], 0.0];
    for b in &blocks {
        s.extend_from_slice(&b[..2]);
    }
    for b in &blocks {
        s.push(b[2]);
    }
    s
}

#[test]
fn the_stacking_spec_is_a_2d_box_with_ee_held_and_block_positions_as_goal() {
    let env = stacking();
    let spec = env.spec();
    assert_eq!(spec.name, "stacking");
    assert_eq!(spec.obs_dim, 12);
    assert_eq!(spec.goal_range, 0..9);
    assert_eq!(spec.num_subtasks, 3);
    assert_eq!(
        spec.action_space,
        ActionSpace::Continuous {
            low: vec![0.3, -0.45],
            high: vec![0.7, 0.45]
        }
    );
    let g = env.final_goal();
    assert_eq!(
        g,
        &[GOAL[0], GOAL[1], 0.0, GOAL[0], GOAL[1], GOAL[0], GOAL[1], GOAL[0], GOAL[1]]
    );
}

#[test]
fn a_reset_puts_the_blocks_at_rest_on_the_table_at_their_starts() {
    let mut env = stacking();
    let obs = reset(&mut env, 0);
    assert_eq!(obs[2], 0.0);
    for (i, s) in [RED_START, GREEN_START, BLUE_START].into_iter().enumerate() {
        assert!(dist(xy(&obs, i), s) < 1e-6, "block {i}: {obs:?}");
        assert!((z(&obs, 3, i) - HALF).abs() < 1e-6, "block {i}: {obs:?}");
    }
    // Stepping over bare table picks nothing and disturbs nothing.
    let after = act(&mut env, [0.35, -0.4]);
    assert_eq!(after[2], 0.0);
    assert_eq!(&after[..2], &[0.35, -0.4]);
    for i in 0..3 {
        assert!(dist(xy(&after, i), xy(&obs, i)) < 1e-3, "{after:?}");
        assert!((z(&after, 3, i) - HALF).abs() < 1e-3, "{after:?}");
    }
}

#[test]
fn a_pick_lifts_the_block_out_of_the_scene_keeping_its_xy() {
    let mut env = stacking();
    reset(&mut env, 0);
    // A little off the block's centre still picks it (the cup is anywhere over its top).
    let obs = act(&mut env, [RED_START[0] + 0.015, RED_START[1] - 0.015]);
    assert_eq!(obs[2], 1.0);
    assert_eq!(env.held(), Some(0));
    assert!(dist(xy(&obs, 0), RED_START) < 1e-6, "{obs:?}");
    assert_eq!(z(&obs, 3, 0), CARRY_HEIGHT);
    // The others stay on the table.
    assert!((z(&obs, 3, 1) - HALF).abs() < 1e-3 && (z(&obs, 3, 2) - HALF).abs() < 1e-3);
}

#[test]
fn a_block_placed_on_the_stack_stays() {
    let mut env = stacking();
    reset(&mut env, 0);
    let obs = move_object(&mut env, RED_START, GOAL);
    assert!(dist(xy(&obs, 0), GOAL) < 1e-3, "{obs:?}");
    assert!(
        (z(&obs, 3, 0) - HALF).abs() < 2e-3,
        "red on the table: {obs:?}"
    );
    let obs = move_object(&mut env, GREEN_START, GOAL);
    assert!(dist(xy(&obs, 1), GOAL) < 2e-3, "{obs:?}");
    assert!(
        (z(&obs, 3, 1) - 3.0 * HALF).abs() < 2e-3,
        "green rests on red, two blocks up: {obs:?}"
    );
    let obs = move_object(&mut env, BLUE_START, GOAL);
    assert!(dist(xy(&obs, 2), GOAL) < 3e-3, "{obs:?}");
    assert!(
        (z(&obs, 3, 2) - 5.0 * HALF).abs() < 3e-3,
        "blue rests on green: {obs:?}"
    );
    // Still there after a few idle steps elsewhere (picks over bare table).
    let mut last = obs;
    for _ in 0..3 {
        last = act(&mut env, [0.35, -0.4]);
    }
    for i in 0..3 {
        assert!(dist(xy(&last, i), GOAL) < 3e-3, "{last:?}");
    }
    assert_eq!(env.success(&last, env.final_goal()), 1.0);
    assert!(env.max_penetration() < 2e-3, "{}", env.max_penetration());
}

#[test]
fn a_block_placed_off_the_edge_falls_to_the_table() {
    let mut env = stacking();
    reset(&mut env, 0);
    move_object(&mut env, RED_START, GOAL);
    // Green's centre 4 cm beyond red's centre: 1.5 cm beyond red's edge, it tips off.
    let off = [GOAL[0] + 0.04, GOAL[1]];
    let obs = move_object(&mut env, GREEN_START, off);
    assert!(
        z(&obs, 3, 1) < 2.0 * HALF,
        "green fell to the table instead of resting on red at {}: {obs:?}",
        3.0 * HALF
    );
    assert!((z(&obs, 3, 0) - HALF).abs() < 3e-3, "red stays: {obs:?}");
    assert!(dist(xy(&obs, 0), GOAL) < 0.01, "red stays: {obs:?}");
    assert!(env.max_penetration() < 2e-3, "{}", env.max_penetration());
    assert!(env.success(&obs, env.final_goal()) < 0.5, "{obs:?}");
    // A place just inside the edge (centre over red's top) stays.
    let mut env = stacking();
    reset(&mut env, 0);
    move_object(&mut env, RED_START, GOAL);
    let obs = move_object(&mut env, GREEN_START, [GOAL[0] + 0.01, GOAL[1]]);
    assert!((z(&obs, 3, 1) - 3.0 * HALF).abs() < 2e-3, "{obs:?}");
}

#[test]
fn a_pick_over_a_stack_takes_the_top_block() {
    let mut env = stacking();
    reset(&mut env, 0);
    move_object(&mut env, RED_START, GOAL);
    move_object(&mut env, GREEN_START, GOAL);
    let obs = act(&mut env, GOAL);
    assert_eq!(env.held(), Some(1), "green, not red under it: {obs:?}");
    assert!((z(&obs, 3, 0) - HALF).abs() < 2e-3, "red stays: {obs:?}");
}

#[test]
fn picking_a_block_from_under_another_lets_that_one_fall() {
    let mut env = stacking();
    reset(&mut env, 0);
    move_object(&mut env, RED_START, GOAL);
    // Green 2 cm off red's centre (still resting on it), so red's top shows at the far side.
    let obs = move_object(&mut env, GREEN_START, [GOAL[0] + 0.02, GOAL[1]]);
    assert!((z(&obs, 3, 1) - 3.0 * HALF).abs() < 2e-3, "{obs:?}");
    let obs = act(&mut env, [GOAL[0] - 0.02, GOAL[1]]);
    assert_eq!(env.held(), Some(0), "{obs:?}");
    assert!(
        (z(&obs, 3, 1) - HALF).abs() < 0.01,
        "green fell to the table: {obs:?}"
    );
}

/// Regression: `set_object_position` moved the body but its collider only at the next physics
/// step, so a pick right after a teleport cast its rays against the old pose.
#[test]
fn a_pick_right_after_set_object_position_sees_the_new_pose() {
    let mut env = stacking();
    reset(&mut env, 0);
    env.set_object_position(1, [0.4, -0.3, HALF]);
    let obs = act(&mut env, [0.4, -0.3]);
    assert_eq!(env.held(), Some(1), "{obs:?}");
    // And nothing is left at green's old spot.
    let mut env = stacking();
    reset(&mut env, 0);
    env.set_object_position(1, [0.4, -0.3, HALF]);
    let obs = act(&mut env, GREEN_START);
    assert_eq!(env.held(), None, "{obs:?}");
    // A place right after a teleport lands on the teleported block, not where it was.
    env.set_object_position(0, [GOAL[0], GOAL[1], HALF]);
    let obs = move_object(&mut env, BLUE_START, GOAL);
    assert!((z(&obs, 3, 2) - 3.0 * HALF).abs() < 2e-3, "{obs:?}");
}

#[test]
fn the_oracle_matches_the_papers_formula_at_hand_computed_states() {
    let env = stacking();
    let g = env.final_goal().to_vec();
    // The bonus per object still to place is the number of objects (the original's).
    const BONUS: f32 = 3.0;
    let table = HALF;
    // Nothing placed: ee (0.4, 0.0), red at its start (0.5, 0.2).
    // |ee - red| = sqrt(0.1^2 + 0.2^2) = 0.2236068;
    // |red - goal| = sqrt(0.153125^2 + 0.01875^2) = 0.1542687; + 2 bonuses.
    let s = stack_state(
        [0.4, 0.0],
        [
            [0.5, 0.2, table],
            [GREEN_START[0], GREEN_START[1], table],
            [BLUE_START[0], BLUE_START[1], table],
        ],
    );
    let want = (0.1f32 * 0.1 + 0.2 * 0.2).sqrt()
        + (0.153125f32 * 0.153125 + 0.01875 * 0.01875).sqrt()
        + 2.0 * BONUS;
    assert!((env.oracle_distance(&s, &g) - want).abs() < 1e-5);
    assert!((want - 6.3778755).abs() < 1e-5);

    // Red at its goal on the table: the next term is green's. ee (0.6, 0.0), green at
    // (0.45, 0.1): |ee - green| = sqrt(0.15^2 + 0.1^2) = 0.1802776, |green - goal| =
    // sqrt(0.203125^2 + 0.08125^2) = 0.2187726, + 1 bonus.
    let s = stack_state(
        [0.6, 0.0],
        [
            [GOAL[0], GOAL[1], table],
            [0.45, 0.1, table],
            [BLUE_START[0], BLUE_START[1], table],
        ],
    );
    let want = (0.15f32 * 0.15 + 0.1 * 0.1).sqrt()
        + (0.203125f32 * 0.203125 + 0.08125 * 0.08125).sqrt()
        + BONUS;
    assert!((env.oracle_distance(&s, &g) - want).abs() < 1e-5);
    assert!((want - 3.3990502).abs() < 1e-5);

    // Red and green stacked: blue's term, no bonus. ee at the goal, blue at (0.653125, 0.0):
    // |ee - blue| = 0.18125, |blue - goal| = 0.18125.
    let s = stack_state(
        GOAL,
        [
            [GOAL[0], GOAL[1], table],
            [GOAL[0], GOAL[1], 3.0 * table],
            [GOAL[0], 0.0, table],
        ],
    );
    assert!((env.oracle_distance(&s, &g) - 0.3625).abs() < 1e-5);

    // All three stacked, ee 0.1 away along x: only |ee - blue| = 0.1 remains.
    let s = stack_state(
        [GOAL[0] - 0.1, GOAL[1]],
        [
            [GOAL[0], GOAL[1], table],
            [GOAL[0], GOAL[1], 3.0 * table],
            [GOAL[0], GOAL[1], 5.0 * table],
        ],
    );
    assert!((env.oracle_distance(&s, &g) - 0.1).abs() < 1e-5);

    // Green on the goal spot but red not there: order matters, red's term with 2 bonuses.
    // ee at red (0.5, 0.2): |ee - red| = 0, |red - goal| = 0.1542687.
    let s = stack_state(
        [0.5, 0.2],
        [
            [0.5, 0.2, table],
            [GOAL[0], GOAL[1], table],
            [BLUE_START[0], BLUE_START[1], table],
        ],
    );
    let want = (0.153125f32 * 0.153125 + 0.01875 * 0.01875).sqrt() + 2.0 * BONUS;
    assert!((env.oracle_distance(&s, &g) - want).abs() < 1e-5);

    // Red over its goal but two blocks up (on something else): not at its goal.
    let s = stack_state(
        GOAL,
        [
            [GOAL[0], GOAL[1], 3.0 * table],
            [GOAL[0], GOAL[1], table],
            [BLUE_START[0], BLUE_START[1], table],
        ],
    );
    assert!((env.oracle_distance(&s, &g) - 2.0 * BONUS).abs() < 1e-5);
}

#[test]
fn success_counts_the_blocks_placed_in_order() {
    let env = stacking();
    let g = env.final_goal().to_vec();
    let on_table = |p: [f32; 2]| [p[0], p[1], HALF];
    let cases = [
        (
            [
                on_table(RED_START),
                on_table(GREEN_START),
                on_table(BLUE_START),
            ],
            0.0,
        ),
        (
            [on_table(GOAL), on_table(GREEN_START), on_table(BLUE_START)],
            1.0 / 3.0,
        ),
        (
            [
                on_table(GOAL),
                [GOAL[0], GOAL[1], 3.0 * HALF],
                on_table(BLUE_START),
            ],
            2.0 / 3.0,
        ),
        (
            [
                on_table(GOAL),
                [GOAL[0], GOAL[1], 3.0 * HALF],
                [GOAL[0], GOAL[1], 5.0 * HALF],
            ],
            1.0,
        ),
        // Within the 0.02 threshold (0.015 off) counts; 0.025 off does not.
        (
            [
                [GOAL[0] + 0.015, GOAL[1], HALF],
                [GOAL[0], GOAL[1] + 0.025, 3.0 * HALF],
                on_table(BLUE_START),
            ],
            1.0 / 3.0,
        ),
        // Green and blue stacked but red missing: nothing counts.
        (
            [
                on_table(RED_START),
                [GOAL[0], GOAL[1], 3.0 * HALF],
                [GOAL[0], GOAL[1], 5.0 * HALF],
            ],
            0.0,
        ),
    ];
    for (blocks, want) in cases {
        let s = stack_state([0.5, 0.0], blocks);
        assert_eq!(env.success(&s, &g), want, "{s:?}");
    }
}

#[test]
fn the_scripted_stack_succeeds_step_by_step() {
    let mut env = stacking();
    reset(&mut env, 0);
    let g = env.final_goal().to_vec();
    let mut progress = Vec::new();
    for from in [RED_START, GREEN_START, BLUE_START] {
        let obs = move_object(&mut env, from, GOAL);
        progress.push(env.success(&obs, &g));
    }
    assert_eq!(progress, [1.0 / 3.0, 2.0 / 3.0, 1.0]);
}

/// A fixed pseudo-random sequence of actions inside (and a little outside) the box.
fn random_actions(seed: u64, n: usize) -> Vec<[f32; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.gen_range(0.28..0.72), rng.gen_range(-0.47..0.47)])
        .collect()
}

fn run(env: &mut PickPlace, seed: u64, actions: &[[f32; 2]]) -> Vec<Vec<f32>> {
    let mut out = vec![reset(env, seed)];
    for a in actions {
        out.push(act(env, *a));
    }
    out
}

fn bits(states: &[Vec<f32>]) -> Vec<Vec<u32>> {
    states
        .iter()
        .map(|s| s.iter().map(|v| v.to_bits()).collect())
        .collect()
}

/// Actions that pick and place the objects over and over: random places, picks at objects.
fn busy_actions(env: &mut PickPlace, seed: u64, n: usize) -> Vec<[f32; 2]> {
    // Picks aimed at the objects' start spots and random places in between.
    let mut out = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let starts: Vec<[f32; 2]> = env.params().objects.iter().map(|o| o.start).collect();
    let goals: Vec<[f32; 2]> = env.params().objects.iter().map(|o| o.goal).collect();
    for k in 0..n {
        out.push(if k % 2 == 0 {
            starts[rng.gen_range(0..starts.len())]
        } else {
            let g = goals[rng.gen_range(0..goals.len())];
            [
                g[0] + rng.gen_range(-0.03..0.03),
                g[1] + rng.gen_range(-0.03..0.03),
            ]
        });
    }
    out.extend(random_actions(seed, n));
    out
}

#[test]
fn the_same_seed_and_actions_give_bit_identical_observations() {
    for make in [stacking as fn() -> PickPlace, bandu] {
        let mut a = make();
        let actions = busy_actions(&mut a, 3, 12);
        let first = run(&mut a, 7, &actions);
        // The same env again (a reset rebuilds the world) and a fresh env.
        let again = run(&mut a, 7, &actions);
        let mut b = make();
        let fresh = run(&mut b, 7, &actions);
        assert_eq!(bits(&first), bits(&again), "{}", a.spec().name);
        assert_eq!(bits(&first), bits(&fresh), "{}", a.spec().name);
        // Something actually happened.
        assert!(
            first.iter().any(|s| s[2] == 1.0),
            "{}: no pick",
            a.spec().name
        );
    }
}

#[test]
fn start_noise_draws_from_the_seed() {
    let params = StackingParams {
        start_noise: 0.02,
        ..StackingParams::stacking()
    };
    let mut a = PickPlace::stacking(params.clone()).unwrap();
    let mut b = PickPlace::stacking(params).unwrap();
    let (s1, s2, s3) = (reset(&mut a, 5), reset(&mut b, 5), reset(&mut b, 6));
    assert_eq!(bits(std::slice::from_ref(&s1)), bits(&[s2]));
    assert_ne!(s1, s3);
    for (i, s) in [RED_START, GREEN_START, BLUE_START].into_iter().enumerate() {
        let d = [xy(&s3, i)[0] - s[0], xy(&s3, i)[1] - s[1]];
        assert!(
            d[0].abs() <= 0.02 + 1e-6 && d[1].abs() <= 0.02 + 1e-6,
            "{s3:?}"
        );
    }
    // The default has no noise: any seed gives the original's starts.
    let mut c = stacking();
    assert_eq!(reset(&mut c, 1), reset(&mut c, 2));
}

fn differing_pixels(a: &Rgb64, b: &Rgb64) -> usize {
    a.as_bytes()
        .chunks_exact(3)
        .zip(b.as_bytes().chunks_exact(3))
        .filter(|(p, q)| p != q)
        .count()
}

#[test]
fn the_render_is_64x64_and_changes_when_the_state_changes() {
    for make in [stacking as fn() -> PickPlace, bandu] {
        let mut env = make();
        let name = env.spec().name;
        let s0 = reset(&mut env, 0);
        let goal = env.final_goal().to_vec();
        let mut img0 = Rgb64::new();
        env.render(&s0, Some(&goal), &mut img0);
        assert_eq!(RENDER_SIZE, 64);
        assert_eq!(img0.as_bytes().len(), 64 * 64 * 3);
        // Rendering is a function of the state.
        let mut again = Rgb64::new();
        env.render(&s0, Some(&goal), &mut again);
        assert_eq!(img0, again);
        // Each object shows in its colour somewhere.
        for o in &env.params().objects {
            let shown = (0..64).any(|y| (0..64).any(|x| img0.pixel(x, y) == o.rgb));
            assert!(shown, "{name}: colour {:?} missing", o.rgb);
        }
        // Picking the first object changes the picture; so does moving the end effector.
        let start = env.params().objects[0].start;
        let s1 = act(&mut env, start);
        let mut img1 = Rgb64::new();
        env.render(&s1, Some(&goal), &mut img1);
        assert!(
            differing_pixels(&img0, &img1) > 10,
            "{name}: pick not visible"
        );
        let mut moved = s0.clone();
        moved[0] = 0.65;
        moved[1] = -0.4;
        let mut img2 = Rgb64::new();
        env.render(&moved, Some(&goal), &mut img2);
        assert!(
            differing_pixels(&img0, &img2) > 10,
            "{name}: ee move not visible"
        );
        // The goal's outlines show only when a goal is given.
        let mut no_goal = Rgb64::new();
        env.render(&s0, None, &mut no_goal);
        assert!(
            differing_pixels(&img0, &no_goal) > 5,
            "{name}: goal not drawn"
        );
    }
}

#[test]
fn a_stack_renders_differently_from_blocks_side_by_side() {
    let env = stacking();
    let stacked = stack_state(
        [0.4, 0.0],
        [
            [GOAL[0], GOAL[1], HALF],
            [GOAL[0], GOAL[1], 3.0 * HALF],
            [GOAL[0], GOAL[1], 5.0 * HALF],
        ],
    );
    // Blue alone on top of the same spot would hide the order; the oblique view shows the
    // levels: the red and green sides are visible under blue.
    let mut img = Rgb64::new();
    env.render(&stacked, None, &mut img);
    let count = |rgb: [u8; 3]| {
        (0..64)
            .flat_map(|y| (0..64).map(move |x| (x, y)))
            .filter(|&(x, y)| img.pixel(x, y) == rgb)
            .count()
    };
    let blue = env.params().objects[2].rgb;
    assert!(count(blue) > 0);
    let swapped = stack_state(
        [0.4, 0.0],
        [
            [GOAL[0], GOAL[1], 5.0 * HALF],
            [GOAL[0], GOAL[1], 3.0 * HALF],
            [GOAL[0], GOAL[1], HALF],
        ],
    );
    let mut img2 = Rgb64::new();
    env.render(&swapped, None, &mut img2);
    assert!(differing_pixels(&img, &img2) > 5, "the order shows");
}

#[test]
fn a_nan_action_goes_to_the_box_centre_and_an_out_of_box_one_is_clipped() {
    let mut env = stacking();
    reset(&mut env, 0);
    // NaN in both coordinates: the centre (0.5, 0.0), over bare table: nothing picked.
    let obs = act(&mut env, [f32::NAN, f32::NAN]);
    assert_eq!(&obs[..3], &[0.5, 0.0, 0.0]);
    // One NaN coordinate: only that one goes to the centre.
    let obs = act(&mut env, [0.35, f32::NAN]);
    assert_eq!(&obs[..2], &[0.35, 0.0]);
    // Out of the box (and infinite) values are clipped to its faces.
    let obs = act(&mut env, [5.0, -5.0]);
    assert_eq!(&obs[..2], &[0.7, -0.45]);
    let obs = act(&mut env, [f32::NEG_INFINITY, f32::INFINITY]);
    assert_eq!(&obs[..2], &[0.3, 0.45]);
    // A clipped pick still picks: blue's start is (0.6125, -0.2); an action beyond the box on
    // no axis is unchanged, so pick it and place it beyond the box's x: it lands at x = 0.7.
    let obs = act(&mut env, BLUE_START);
    assert_eq!(obs[2], 1.0);
    let obs = act(&mut env, [2.0, -0.2]);
    assert_eq!(obs[2], 0.0);
    assert!((xy(&obs, 2)[0] - 0.7).abs() < 2e-3, "{obs:?}");
    for v in &obs {
        assert!(v.is_finite(), "{obs:?}");
    }
}

#[test]
#[should_panic(expected = "2D action")]
fn a_3d_action_panics() {
    let mut env = stacking();
    reset(&mut env, 0);
    let mut obs = vec![0.0; 12];
    env.step(Action::Continuous(&[0.5, 0.0, 0.0]), &mut obs);
}

// ---- Bandu ----

/// Bandu goals in stacking order: cylinder, triangle, block, star.
const BANDU_GOALS: [[f32; 2]; 4] = [[0.57, 0.2], [0.57, 0.08], [0.57, 0.14], [0.57, 0.14]];

/// A Bandu state: ee, and each object's `(x, y, z)`.
fn bandu_state(ee: [f32; 2], objects: [[f32; 3]; 4]) -> Vec<f32> {
    let mut s = vec![ee[0], ee[1], 0.0];
    for o in &objects {
        s.extend_from_slice(&o[..2]);
    }
    for o in &objects {
        s.push(o[2]);
    }
    s
}

#[test]
fn the_bandu_spec_has_four_objects_and_the_castle_as_goal() {
    let env = bandu();
    let spec = env.spec();
    assert_eq!(spec.name, "bandu");
    assert_eq!(spec.obs_dim, 15);
    assert_eq!(spec.goal_range, 0..11);
    assert_eq!(spec.num_subtasks, 4);
    let g = env.final_goal();
    // The hand's part is its start, a bare spot
    // (the_bandu_task_goal_can_be_reached_after_the_castle_and_held).
    assert_eq!(&g[..3], &[0.4831041, 0.029937638, 0.0]);
    for (i, goal) in BANDU_GOALS.iter().enumerate() {
        assert_eq!(&g[3 + 2 * i..5 + 2 * i], goal);
    }
}

/// Heights of the finished castle: pillars 7.5 cm tall, a 5 cm block on them, a 5 cm star.
const PILLAR_Z: f32 = 0.0375;
const BLOCK_Z: f32 = 0.1;
const STAR_Z: f32 = 0.15;

#[test]
fn the_bandu_oracle_matches_the_papers_formula_at_hand_computed_states() {
    let env = bandu();
    let g = env.final_goal().to_vec();
    // The bonus per object still to place is the number of objects (the original's).
    const BONUS: f32 = 4.0;
    let starts = [
        [0.41249626, -0.2],
        [0.5, 0.2],
        [0.41249626, 0.08437618],
        [0.61249626, -0.2],
    ];
    let at = |p: [f32; 2], z: f32| [p[0], p[1], z];
    // Nothing placed: ee (0.5, 0.0), cylinder at (0.4, -0.2):
    // |ee - cyl| = sqrt(0.1^2 + 0.2^2) = 0.2236068; |cyl - goal (0.57, 0.2)| =
    // sqrt(0.17^2 + 0.4^2) = 0.4346263; + 3 bonuses.
    let s = bandu_state(
        [0.5, 0.0],
        [
            at([0.4, -0.2], PILLAR_Z),
            at(starts[1], PILLAR_Z),
            at(starts[2], 0.025),
            at(starts[3], 0.025),
        ],
    );
    let want =
        (0.1f32 * 0.1 + 0.2 * 0.2).sqrt() + (0.17f32 * 0.17 + 0.4 * 0.4).sqrt() + 3.0 * BONUS;
    assert!(
        (env.oracle_distance(&s, &g) - want).abs() < 1e-5,
        "{}",
        env.oracle_distance(&s, &g)
    );
    assert!((want - 12.6582331).abs() < 1e-5);
    // Both pillars up: the block's term with 1 bonus. ee (0.57, 0.14), block at (0.47, 0.14):
    // 0.1 + 0.1 + 4.
    let s = bandu_state(
        [0.57, 0.14],
        [
            at(BANDU_GOALS[0], PILLAR_Z),
            at(BANDU_GOALS[1], PILLAR_Z),
            at([0.47, 0.14], 0.025),
            at(starts[3], 0.025),
        ],
    );
    assert!((env.oracle_distance(&s, &g) - (0.2 + BONUS)).abs() < 1e-5);
    // All but the star: the star's term, no bonus. ee (0.6, 0.14), star at (0.6, -0.2):
    // 0.34 + sqrt(0.03^2 + 0.34^2) = 0.34 + 0.3413210.
    let s = bandu_state(
        [0.6, 0.14],
        [
            at(BANDU_GOALS[0], PILLAR_Z),
            at(BANDU_GOALS[1], PILLAR_Z),
            at(BANDU_GOALS[2], BLOCK_Z),
            at([0.6, -0.2], 0.025),
        ],
    );
    let want = 0.34 + (0.03f32 * 0.03 + 0.34 * 0.34).sqrt();
    assert!((env.oracle_distance(&s, &g) - want).abs() < 1e-5);
    // The cylinder alone: the triangle's term with 2 bonuses; ee on the triangle at (0.5,
    // 0.2): 0 + sqrt(0.07^2 + 0.12^2) = 0.1389244 + 2 bonuses.
    let s = bandu_state(
        [0.5, 0.2],
        [
            at(BANDU_GOALS[0], PILLAR_Z),
            at([0.5, 0.2], PILLAR_Z),
            at(starts[2], 0.025),
            at(starts[3], 0.025),
        ],
    );
    let want = (0.07f32 * 0.07 + 0.12 * 0.12).sqrt() + 2.0 * BONUS;
    assert!((env.oracle_distance(&s, &g) - want).abs() < 1e-5);
}

#[test]
fn bandu_success_counts_the_castle_pieces_in_order() {
    let env = bandu();
    let g = env.final_goal().to_vec();
    let placed = [
        [0.57, 0.2, PILLAR_Z],
        [0.57, 0.08, PILLAR_Z],
        [0.57, 0.14, BLOCK_Z],
        [0.57, 0.14, STAR_Z],
    ];
    let away = [
        [0.4, -0.2, PILLAR_Z],
        [0.5, 0.2, PILLAR_Z],
        [0.4, 0.08, 0.025],
        [0.61, -0.2, 0.025],
    ];
    for k in 0..=4 {
        let mut objects = away;
        objects[..k].copy_from_slice(&placed[..k]);
        let s = bandu_state([0.5, 0.0], objects);
        assert_eq!(env.success(&s, &g), k as f32 / 4.0, "{k} placed: {s:?}");
    }
    // The star on the block's spot but on the table does not count.
    let mut objects = placed;
    objects[3][2] = 0.025;
    let s = bandu_state([0.5, 0.0], objects);
    assert_eq!(env.success(&s, &g), 0.75);
}

#[test]
fn the_bandu_castle_can_be_built_and_stands() {
    let mut env = bandu();
    let s0 = reset(&mut env, 0);
    let g = env.final_goal().to_vec();
    let mut progress = Vec::new();
    let mut obs = s0.clone();
    for (i, goal) in BANDU_GOALS.into_iter().enumerate() {
        obs = move_object(&mut env, xy(&s0, i), goal);
        progress.push(env.success(&obs, &g));
    }
    assert_eq!(progress, [0.25, 0.5, 0.75, 1.0], "{obs:?}");
    for (i, want) in [PILLAR_Z, PILLAR_Z, BLOCK_Z, STAR_Z]
        .into_iter()
        .enumerate()
    {
        assert!((z(&obs, 4, i) - want).abs() < 3e-3, "object {i}: {obs:?}");
    }
    assert!(env.max_penetration() < 2e-3, "{}", env.max_penetration());
}

/// Regression: the task's goal had the hand over the castle (at the cylinder's goal), where it
/// can only end up by placing something, so a policy conditioned on it kept picking and
/// placing after the castle stood (docs/RESULTS.md, Bandu). The goal must be a state the hand
/// can reach and stay in.
#[test]
fn the_bandu_task_goal_can_be_reached_after_the_castle_and_held() {
    let mut env = bandu();
    let s0 = reset(&mut env, 0);
    let g = env.final_goal().to_vec();
    for (i, goal) in BANDU_GOALS.into_iter().enumerate() {
        move_object(&mut env, xy(&s0, i), goal);
    }
    let hand = [g[0], g[1]];
    for step in 0..3 {
        let obs = act(&mut env, hand);
        assert_eq!(
            obs[2], 0.0,
            "step {step}: the pick at the goal's hand took something"
        );
        assert!(env.reached(&obs, &g), "step {step}: {obs:?}");
        assert_eq!(env.success(&obs, &g), 1.0, "step {step}: {obs:?}");
    }
    // Over the castle a pick takes a piece of it: no state with the hand there holds still.
    let obs = act(&mut env, BANDU_GOALS[0]);
    assert_eq!(obs[2], 1.0, "{obs:?}");
    assert!(env.success(&obs, &g) < 1.0, "{obs:?}");
}

#[test]
fn a_bandu_block_on_one_pillar_only_falls() {
    let mut env = bandu();
    let s0 = reset(&mut env, 0);
    // Only the cylinder up; the 15 cm block centred on it overhangs 5 cm past it on one side
    // and 7.5 cm, its half, ... centre over the pillar: it balances. Centre 4 cm beyond the
    // pillar's far edge: it tips.
    move_object(&mut env, xy(&s0, 0), BANDU_GOALS[0]);
    let obs = move_object(&mut env, xy(&s0, 2), [0.57, 0.2 + 0.065]);
    assert!(z(&obs, 4, 2) < BLOCK_Z - 0.02, "{obs:?}");
}

/// Picks at a random object's current spot and places near the stack's goal, as a policy
/// that has learnt to stack (in any order) would: objects land on each other all the time.
fn stacking_attempts(env: &mut PickPlace, seed: u64, episodes: usize, steps: usize) -> f32 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = env.params().objects.len();
    let goals: Vec<[f32; 2]> = env.params().objects.iter().map(|o| o.goal).collect();
    let mut worst: f32 = 0.0;
    for e in 0..episodes {
        let mut obs = reset(env, seed + e as u64);
        for _ in 0..steps {
            let target = if obs[2] < 0.5 {
                xy(&obs, rng.gen_range(0..n))
            } else {
                let g = goals[rng.gen_range(0..n)];
                [
                    g[0] + rng.gen_range(-0.02..0.02),
                    g[1] + rng.gen_range(-0.02..0.02),
                ]
            };
            obs = act(env, target);
            for i in 0..n {
                let [x, y] = xy(&obs, i);
                worst = worst.max((x - 0.5).abs()).max(y.abs());
            }
        }
    }
    worst
}

#[test]
fn objects_dropped_on_each_other_stay_near_the_table() {
    // The table's reach: objects start within 0.2 of x = 0.5 and 0.45 of y = 0; one that falls
    // off an edge lands beside it. Far beyond means the physics threw it.
    for (name, mut env) in [("stacking", stacking()), ("bandu", bandu())] {
        let worst = stacking_attempts(&mut env, 3, 60, 12);
        assert!(
            worst < 0.8,
            "{name}: an object went {worst} from the table's centre"
        );
    }
}

#[test]
fn a_pick_place_goal_is_reached_when_hand_and_objects_match_it_in_xy_and_holding() {
    let env = bandu();
    let spec = env.spec().clone();
    // A frontier goal: the cylinder placed, the rest where they start, the hand at the cylinder.
    let start = [[0.5, 0.2], [0.41249626, 0.08437618], [0.61249626, -0.2]];
    let state = bandu_state(
        BANDU_GOALS[0],
        [
            [BANDU_GOALS[0][0], BANDU_GOALS[0][1], PILLAR_Z],
            [start[0][0], start[0][1], PILLAR_Z],
            [start[1][0], start[1][1], 0.025],
            [start[2][0], start[2][1], 0.025],
        ],
    );
    let goal = spec.goal_of(&state).to_vec();
    assert!(env.reached(&state, &goal));
    // Heights are not in the goal space: a different one still reaches it ...
    let mut tilted = state.clone();
    tilted[3 + 2 * 4] = 0.02;
    assert!(env.reached(&tilted, &goal));
    // ... and 1.9 cm off in x is within the 2 cm threshold, 2.1 cm is not, for the hand and
    // for each object.
    for k in [0, 3, 5, 7, 9] {
        let mut near = state.clone();
        near[k] += 0.019;
        assert!(env.reached(&near, &goal), "coordinate {k} 1.9 cm off");
        near[k] += 0.002;
        assert!(!env.reached(&near, &goal), "coordinate {k} 2.1 cm off");
    }
    // Holding is part of the goal.
    let mut holding = state.clone();
    holding[2] = 1.0;
    assert!(!env.reached(&holding, &goal));
    // It is not the task's success: that state places one object of four.
    assert_eq!(env.success(&state, env.final_goal()), 0.25);
    assert!(!env.reached(&state, env.final_goal()));
}

#[test]
fn the_demonstrator_builds_the_stack_and_the_castle_in_two_steps_per_object() {
    for (name, mut env, horizon) in [("stacking", stacking(), 10), ("bandu", bandu(), 12)] {
        let goal = env.final_goal().to_vec();
        let mut obs = reset(&mut env, 0);
        let mut action = [0.0f32; 2];
        let n = (goal.len() - 3) / 2;
        for _ in 0..2 * n {
            assert!(env.demonstrate(&obs.clone(), &goal, &mut action));
            obs = act(&mut env, action);
        }
        assert!(2 * n <= horizon);
        assert_eq!(env.success(&obs, &goal), 1.0, "{name}: {obs:?}");
    }
}
