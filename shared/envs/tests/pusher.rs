//! Behaviour of the pusher-with-two-walls benchmark: the hand, the puck, the walls, the oracle,
//! resets and renders.

use huge_envs::geometry::distance;
use huge_envs::pusher::{Pusher, PusherParams};
use huge_envs::{Action, ActionSpace, Env, Rgb64};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

// Action indices under the grid convention (x = [-1,0,1][k % 3], y = [-1,0,1][k / 3]).
const DOWN_LEFT: usize = 0;
const DOWN: usize = 1;
const DOWN_RIGHT: usize = 2;
const LEFT: usize = 3;
const NOOP: usize = 4;
const RIGHT: usize = 5;
const UP_LEFT: usize = 6;
const UP: usize = 7;
const UP_RIGHT: usize = 8;

const HAND_R: f32 = 0.015;
const PUCK_R: f32 = 0.02;
/// The two walls as (min, max) corners.
const WALL_BOXES: [([f32; 2], [f32; 2]); 2] = [
    ([-0.125, 0.35], [-0.075, 0.65]),
    ([0.075, 0.55], [0.125, 0.85]),
];
/// Rapier keeps contacts within its slop (0.5 mm here); allow a little more.
const CONTACT_TOL: f32 = 1.5e-3;

fn env_at(hand: [f32; 2], puck: [f32; 2]) -> Pusher {
    let mut env = Pusher::default();
    env.set_positions(hand, puck);
    env
}

/// Steps `times` times; returns the last observation.
fn step(env: &mut Pusher, action: usize, times: usize) -> [f32; 4] {
    let mut obs = [0.0; 4];
    for _ in 0..times {
        env.step(Action::Discrete(action), &mut obs);
    }
    obs
}

fn hand(obs: &[f32; 4]) -> [f32; 2] {
    [obs[0], obs[1]]
}

fn puck(obs: &[f32; 4]) -> [f32; 2] {
    [obs[2], obs[3]]
}

/// Distance from a point to the nearest wall box.
fn wall_gap(p: [f32; 2]) -> f32 {
    WALL_BOXES
        .iter()
        .map(|(lo, hi)| {
            let dx = (lo[0] - p[0]).max(p[0] - hi[0]).max(0.0);
            let dy = (lo[1] - p[1]).max(p[1] - hi[1]).max(0.0);
            (dx * dx + dy * dy).sqrt()
        })
        .fold(f32::INFINITY, f32::min)
}

fn close(a: [f32; 2], b: [f32; 2], tol: f32) -> bool {
    distance(a, b) < tol
}

#[test]
fn the_spec_has_nine_actions_and_hand_and_puck_as_goal() {
    let env = Pusher::default();
    let spec = env.spec();
    assert_eq!(spec.name, "pusher");
    assert_eq!(spec.obs_dim, 4);
    assert_eq!(spec.goal_range, 0..4);
    assert_eq!(spec.action_space, ActionSpace::Discrete { n: 9 });
    assert_eq!(spec.num_subtasks, 1);
    assert_eq!(env.final_goal(), &[0.2, 0.52, 0.2, 0.55]);
}

#[test]
fn each_action_moves_the_hand_0_02_per_axis_and_leaves_the_puck_alone() {
    let start = [0.2, 0.65];
    let p0 = [-0.15, 0.55];
    let expected = [
        (DOWN_LEFT, [-0.02, -0.02]),
        (DOWN, [0.0, -0.02]),
        (DOWN_RIGHT, [0.02, -0.02]),
        (LEFT, [-0.02, 0.0]),
        (NOOP, [0.0, 0.0]),
        (RIGHT, [0.02, 0.0]),
        (UP_LEFT, [-0.02, 0.02]),
        (UP, [0.0, 0.02]),
        (UP_RIGHT, [0.02, 0.02]),
    ];
    for (action, d) in expected {
        let mut env = env_at(start, p0);
        let obs = step(&mut env, action, 3);
        let want = [start[0] + 3.0 * d[0], start[1] + 3.0 * d[1]];
        assert!(close(hand(&obs), want, 1e-4), "action {action}: {obs:?}");
        assert_eq!(puck(&obs), p0, "action {action}: the puck was not touched");
    }
}

#[test]
fn the_hand_starts_outside_its_box_and_the_first_step_clips_it_back() {
    let mut env = Pusher::default();
    let mut obs = [0.0; 4];
    env.reset(&mut ChaCha8Rng::seed_from_u64(0), &mut obs);
    assert_eq!(obs, [-0.35, 0.45, -0.15, 0.55]);
    // Whatever the action, the target is clipped to x >= -0.3 and y >= 0.45.
    let obs = step(&mut env, DOWN_LEFT, 1);
    assert!(close(hand(&obs), [-0.3, 0.45], 1e-4), "{obs:?}");
    let obs = step(&mut env, UP_LEFT, 1);
    assert!(close(hand(&obs), [-0.3, 0.47], 1e-4), "{obs:?}");
    // The box's other corners hold too.
    let mut env = env_at([0.29, 0.74], [-0.15, 0.55]);
    let obs = step(&mut env, UP_RIGHT, 5);
    assert!(close(hand(&obs), [0.3, 0.75], 1e-4), "{obs:?}");
    // A continuous action is clipped to [-1, 1] and NaN moves nowhere.
    let mut env = env_at([0.2, 0.6], [-0.15, 0.55]);
    let mut obs = [0.0; 4];
    env.step(Action::Continuous(&[5.0, f32::NAN]), &mut obs);
    assert!(close(hand(&obs), [0.22, 0.6], 1e-4), "{obs:?}");
    env.step(Action::Continuous(&[-0.5, 0.25]), &mut obs);
    assert!(close(hand(&obs), [0.21, 0.605], 1e-4), "{obs:?}");
}

#[test]
fn walls_block_the_hand_and_it_slides_along_them() {
    // Left of the first wall (left face x = -0.125), walking right.
    let mut env = env_at([-0.25, 0.5], [-0.15, 0.7]);
    let obs = step(&mut env, RIGHT, 10);
    assert!(
        (obs[0] - (-0.125 - HAND_R)).abs() < CONTACT_TOL && (obs[1] - 0.5).abs() < 1e-4,
        "{obs:?}"
    );
    // Diagonally into it: x stays at the wall, y keeps its full 0.02 a step.
    let obs = step(&mut env, UP_RIGHT, 4);
    assert!(
        (obs[0] - (-0.125 - HAND_R)).abs() < CONTACT_TOL && (obs[1] - 0.58).abs() < 2e-3,
        "{obs:?}"
    );
    // Under the second wall (bottom face y = 0.55), walking up.
    let mut env = env_at([0.1, 0.47], [-0.15, 0.55]);
    let obs = step(&mut env, UP, 10);
    assert!(
        (obs[1] - (0.55 - HAND_R)).abs() < CONTACT_TOL && (obs[0] - 0.1).abs() < 1e-4,
        "{obs:?}"
    );
    // A wall's end: walking right just above the first wall's top (0.65) passes over it.
    let mut env = env_at([-0.2, 0.67], [0.2, 0.5]);
    let obs = step(&mut env, RIGHT, 10);
    assert!(close(hand(&obs), [0.0, 0.67], 1e-3), "{obs:?}");
}

#[test]
fn the_hand_pushes_the_puck_and_walls_and_rails_block_the_puck() {
    // Push the puck right into the first wall: it stops at the wall, the hand behind it.
    let mut env = env_at([-0.22, 0.55], [-0.18, 0.55]);
    let obs = step(&mut env, RIGHT, 12);
    let p = puck(&obs);
    assert!(
        (p[0] - (-0.125 - PUCK_R)).abs() < CONTACT_TOL,
        "puck at the wall: {obs:?}"
    );
    assert!((p[1] - 0.55).abs() < 2e-3, "pushed straight: {obs:?}");
    assert!(
        distance(hand(&obs), p) > HAND_R + PUCK_R - CONTACT_TOL,
        "the hand does not enter the puck: {obs:?}"
    );
    // Keep pushing: nothing gives.
    let obs = step(&mut env, RIGHT, 20);
    assert!(wall_gap(puck(&obs)) > PUCK_R - CONTACT_TOL, "{obs:?}");
    assert!(
        distance(hand(&obs), puck(&obs)) > HAND_R + PUCK_R - CONTACT_TOL,
        "{obs:?}"
    );
    // The rails hold the puck in the arena (x <= 0.21) while the hand may go on to 0.3.
    let mut env = env_at([0.14, 0.6], [0.18, 0.6]);
    let obs = step(&mut env, RIGHT, 10);
    assert!((obs[2] - 0.21).abs() < CONTACT_TOL, "{obs:?}");
    assert!(obs[0] < 0.21 - 0.035 + CONTACT_TOL, "{obs:?}");
    let mut env = env_at([0.25, 0.45], [0.0, 0.6]);
    let obs = step(&mut env, RIGHT, 5);
    assert!(
        close(hand(&obs), [0.3, 0.45], 1e-4),
        "the hand passes the rails: {obs:?}"
    );
    // Down into the bottom rail (y >= 0.49).
    let mut env = env_at([0.0, 0.56], [0.0, 0.52]);
    let obs = step(&mut env, DOWN, 6);
    assert!((obs[3] - 0.49).abs() < CONTACT_TOL, "{obs:?}");
}

#[test]
fn the_puck_moves_only_when_pushed_and_does_not_slide_on() {
    // Above the first wall's top (0.65), clear of both walls.
    let mut env = env_at([-0.25, 0.69], [-0.18, 0.69]);
    // Hand moving around without touching: the puck stays exactly put.
    let obs = step(&mut env, DOWN, 3);
    assert_eq!(puck(&obs), [-0.18, 0.69]);
    let obs = step(&mut env, UP, 3);
    assert_eq!(puck(&obs), [-0.18, 0.69]);
    // Push right for 4 steps (contact after about 1.75 steps): the puck moves with the hand.
    let obs = step(&mut env, RIGHT, 4);
    let pushed = puck(&obs);
    assert!(pushed[0] > -0.18 + 0.02, "pushed: {obs:?}");
    assert!(
        (pushed[0] - obs[0] - (HAND_R + PUCK_R)).abs() < CONTACT_TOL,
        "{obs:?}"
    );
    // Back off, or just stop: the puck does not slide on.
    let obs = step(&mut env, NOOP, 3);
    assert!(close(puck(&obs), pushed, 1e-5), "{pushed:?} -> {obs:?}");
    let obs = step(&mut env, LEFT, 3);
    assert!(close(puck(&obs), pushed, 1e-5), "{pushed:?} -> {obs:?}");
    let obs = step(&mut env, DOWN, 5);
    assert!(close(puck(&obs), pushed, 1e-5), "{pushed:?} -> {obs:?}");
}

#[test]
fn the_oracle_matches_hand_computed_values() {
    let env = Pusher::default();
    let g = env.final_goal().to_vec();
    // The formula of docs/PAPER.md, "Pusher", computed by hand (Python): s0 = (-0.1, 0.7),
    // s1 = (0.1, 0.5).
    let cases = [
        // Start: puck left of the first wall: |p-s0| + |s0-s1| + |s1-g| + |p-h|.
        ([-0.35, 0.45, -0.15, 0.55], 0.776_366_8),
        // Puck between the walls: |p-s1| + |s1-g| + |p-h| (0.05 floor: the hand is on it).
        ([0.0, 0.57, 0.0, 0.6], 0.303_224_8),
        // Puck past the second wall: |p-g| + max(|p-h|, 0.05).
        ([0.14, 0.5, 0.15, 0.5], 0.120_710_7),
        ([0.2, 0.52, 0.2, 0.55], 0.05),
    ];
    for (obs, expected) in cases {
        let d = env.oracle_distance(&obs, &g);
        assert!((d - expected).abs() < 1e-5, "{obs:?}: {d} vs {expected}");
    }
    // The branches switch at the subgoals' x, strictly.
    let at = |x: f32| env.oracle_distance(&[x, 0.6, x, 0.6], &g);
    let s1_g = distance([0.1, 0.5], [0.2, 0.55]);
    assert!((at(0.1) - (distance([0.1, 0.6], [0.1, 0.5]) + s1_g + 0.05)).abs() < 1e-5);
    assert!((at(0.1001) - (distance([0.1001, 0.6], [0.2, 0.55]) + 0.05)).abs() < 1e-5);
    let s0_s1 = distance([-0.1, 0.7], [0.1, 0.5]);
    assert!((at(-0.1) - (0.1 + s0_s1 + s1_g + 0.05)).abs() < 1e-5);
    // Only the goal's puck part counts.
    let other = [9.0, 9.0, 0.2, 0.55];
    assert_eq!(
        env.oracle_distance(&cases[0].0, &other),
        env.oracle_distance(&cases[0].0, &g)
    );
}

#[test]
fn success_is_the_puck_within_0_03_of_the_goal_puck() {
    let env = Pusher::default();
    let g = env.final_goal().to_vec();
    assert_eq!(env.success(&[0.2, 0.52, 0.2, 0.55], &g), 1.0);
    assert_eq!(
        env.success(&[-0.3, 0.7, 0.2, 0.579], &g),
        1.0,
        "the hand does not count"
    );
    assert_eq!(env.success(&[0.2, 0.52, 0.2, 0.581], &g), 0.0);
    assert_eq!(env.success(&[0.2, 0.52, 0.22, 0.57], &g), 1.0);
    assert_eq!(env.success(&[0.2, 0.52, 0.222, 0.572], &g), 0.0);
    let mut env = Pusher::default();
    let mut obs = [0.0; 4];
    env.reset(&mut ChaCha8Rng::seed_from_u64(0), &mut obs);
    assert_eq!(env.success(&obs, &g), 0.0);
}

#[test]
fn a_seeded_reset_is_deterministic() {
    let mut env = Pusher::default();
    let mut obs = [9.0; 4];
    env.reset(&mut ChaCha8Rng::seed_from_u64(1), &mut obs);
    assert_eq!(obs, [-0.35, 0.45, -0.15, 0.55], "no noise by default");

    // The default puck start is 0.005 from the first wall; move it off for room to vary.
    let params = PusherParams {
        start_noise: 0.02,
        puck_start: [-0.18, 0.6],
        ..PusherParams::default()
    };
    // The same seed gives the same starts and, stepping the same actions, the same states,
    // in a fresh env or one that already ran.
    let run = |env: &mut Pusher, seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut trace = Vec::new();
        for _ in 0..3 {
            let mut obs = [0.0; 4];
            env.reset(&mut rng, &mut obs);
            trace.push(obs);
            for _ in 0..40 {
                let a = rng.gen_range(0..9);
                env.step(Action::Discrete(a), &mut obs);
                trace.push(obs);
            }
        }
        trace
    };
    let mut env = Pusher::new(params.clone()).expect("valid");
    let a = run(&mut env, 3);
    let b = run(&mut env, 3);
    let c = run(&mut Pusher::new(params).expect("valid"), 3);
    let d = run(&mut env, 4);
    assert_eq!(a, b);
    assert_eq!(a, c);
    assert_ne!(a, d);
    for t in [&a, &d] {
        let start = t[0];
        assert!((start[0] + 0.35).abs() <= 0.02 + 1e-6, "{start:?}");
        assert!((start[3] - 0.6).abs() <= 0.02 + 1e-6, "{start:?}");
    }
}

#[test]
fn the_render_is_64x64_and_changes_with_the_state() {
    let env = Pusher::default();
    let g = env.final_goal().to_vec();
    let render = |obs: [f32; 4], goal: Option<&[f32]>| {
        let mut img = Rgb64::new();
        env.render(&obs, goal, &mut img);
        img
    };
    let start = [-0.35, 0.45, -0.15, 0.55];
    let base = render(start, Some(&g));
    assert_eq!(base.as_bytes().len(), 64 * 64 * 3);
    for moved in [
        [-0.3, 0.45, -0.15, 0.55],
        [-0.35, 0.5, -0.15, 0.55],
        [-0.35, 0.45, -0.1, 0.55],
        [-0.35, 0.45, -0.15, 0.6],
    ] {
        assert_ne!(
            base,
            render(moved, Some(&g)),
            "{moved:?} looks like the start"
        );
    }
    assert_ne!(base, render(start, None), "the goal is drawn");
    assert_eq!(base, render(start, Some(&g)), "rendering is deterministic");

    // 80 pixels a unit over [-0.4, 0.4] x [0.4, 0.8], centred vertically (rows 16..48).
    let px = |p: [f32; 2]| {
        (
            ((p[0] + 0.4) * 80.0) as usize,
            (16.0 + (0.8 - p[1]) * 80.0) as usize,
        )
    };
    let (x, y) = px([-0.15, 0.55]);
    let c = base.pixel(x, y);
    assert!(c[0] > 180 && c[1] < 90 && c[2] < 90, "red puck: {c:?}");
    let (x, y) = px([-0.35, 0.45]);
    let c = base.pixel(x, y);
    assert!(c[2] > 180 && c[0] < 90, "blue hand: {c:?}");
    let (x, y) = px([0.2, 0.55]);
    let c = base.pixel(x, y);
    assert!(c[1] > 140 && c[0] < 60 && c[2] < 100, "green goal: {c:?}");
    for wall in [[-0.1, 0.5], [0.1, 0.7]] {
        let (x, y) = px(wall);
        let c = base.pixel(x, y);
        assert!(c.iter().all(|&v| v < 100), "dark wall at {wall:?}: {c:?}");
    }
    let (x, y) = px([0.0, 0.6]);
    let c = base.pixel(x, y);
    assert!(c.iter().all(|&v| v > 200), "light table: {c:?}");
}

/// A script phase: step an action until the observation passes a test.
type Phase<'a> = (usize, &'a dyn Fn(&[f32; 4]) -> bool);

/// A scripted pusher: phases of "step `action` until `done(obs)`", at most `limit` steps each.
fn run_script(env: &mut Pusher, obs: &mut [f32; 4], script: &[Phase<'_>]) {
    for (i, (action, done)) in script.iter().enumerate() {
        let mut steps = 0;
        while !done(obs) {
            env.step(Action::Discrete(*action), obs);
            steps += 1;
            assert!(steps <= 40, "phase {i} (action {action}) stuck at {obs:?}");
            assert!(
                wall_gap(puck(obs)) > PUCK_R - CONTACT_TOL,
                "puck in a wall: {obs:?}"
            );
            assert!(
                wall_gap(hand(obs)) > HAND_R - CONTACT_TOL,
                "hand in a wall: {obs:?}"
            );
        }
    }
}

#[test]
fn a_scripted_push_takes_the_puck_around_both_walls_to_the_goal() {
    let mut env = Pusher::default();
    let g = env.final_goal().to_vec();
    let mut obs = [0.0; 4];
    env.reset(&mut ChaCha8Rng::seed_from_u64(0), &mut obs);
    let start_distance = env.oracle_distance(&obs, &g);
    let script: [Phase<'_>; 14] = [
        // Under the puck, then push it up above the first wall's top (0.65).
        (RIGHT, &|o| o[0] >= -0.16 - 1e-4),
        (UP, &|o| o[3] >= 0.695),
        // Round to its left and push it right over the wall, between the walls.
        (LEFT, &|o| o[0] <= -0.22 + 1e-4),
        (UP, &|o| o[1] >= o[3] - 1e-4),
        (RIGHT, &|o| o[2] >= 0.0),
        // Over it and push it down below the second wall's bottom (0.55).
        (UP, &|o| o[1] >= 0.75 - 1e-4),
        (RIGHT, &|o| o[0] >= o[2] - 1e-4),
        (DOWN, &|o| o[3] <= 0.5),
        // Round to its left and push it right under the second wall, to x = 0.2.
        (LEFT, &|o| o[0] <= o[2] - 0.05),
        (DOWN, &|o| o[1] <= o[3] + 1e-4),
        (RIGHT, &|o| o[2] >= 0.19),
        // Under it and push it up to the goal.
        (DOWN, &|o| o[1] <= 0.45 + 1e-4),
        (RIGHT, &|o| o[0] >= o[2] - 1e-4),
        (UP, &|o| o[3] >= 0.545),
    ];
    let mut visited_between = false;
    let mut phases = Vec::new();
    for (i, phase) in script.iter().enumerate() {
        run_script(&mut env, &mut obs, std::slice::from_ref(phase));
        visited_between |= obs[2] > -0.075 && obs[2] < 0.075;
        phases.push((i, obs));
    }
    assert!(
        visited_between,
        "the puck went between the walls: {phases:?}"
    );
    let d = env.oracle_distance(&obs, &g);
    assert_eq!(
        env.success(&obs, &g),
        1.0,
        "puck at {obs:?}, oracle {d}: {phases:?}"
    );
    assert!(
        d < 0.1 && d < start_distance,
        "oracle {d} from {start_distance}"
    );
}

#[test]
fn the_default_params_are_the_papers_and_validate() {
    let p = PusherParams::default();
    assert_eq!(p.validate(), Ok(()));
    assert_eq!((p.hand_low, p.hand_high), ([-0.3, 0.45], [0.3, 0.75]));
    assert_eq!(p.step_size, 0.02);
    assert_eq!((p.hand_start, p.puck_start), ([-0.35, 0.45], [-0.15, 0.55]));
    assert_eq!((p.goal_hand, p.goal_puck), ([0.2, 0.52], [0.2, 0.55]));
    assert_eq!(
        p.walls,
        vec![[-0.1, 0.5, 0.025, 0.15], [0.1, 0.7, 0.025, 0.15]]
    );
    assert_eq!(p.puck_radius, 0.02);
    assert_eq!(p.subgoals, [[-0.1, 0.7], [0.1, 0.5]]);
    assert_eq!((p.touch_floor, p.success_threshold), (0.05, 0.03));
}

#[test]
fn invalid_params_are_rejected_naming_the_field() {
    let bad = |f: fn(&mut PusherParams)| {
        let mut p = PusherParams::default();
        f(&mut p);
        let err = p.validate().expect_err("should be invalid");
        assert!(Pusher::new(p).is_err());
        err
    };
    assert!(bad(|p| p.step_size = 0.0).starts_with("step_size"));
    assert!(bad(|p| p.hand_high = [-0.4, 0.75]).starts_with("hand_high"));
    assert!(bad(|p| p.puck_radius = f32::NAN).starts_with("puck_radius"));
    assert!(bad(|p| p.hand_mass = -1.0).starts_with("hand_mass"));
    assert!(bad(|p| p.substeps = 0).starts_with("substeps"));
    assert!(
        bad(|p| p.substeps = 2).starts_with("substeps"),
        "too coarse"
    );
    assert!(bad(|p| p.walls[1][2] = 0.0).starts_with("walls[1]"));
    assert!(bad(|p| p.walls[0][1] = f32::INFINITY).starts_with("walls[0]"));
    assert!(
        bad(|p| p.puck_start = [-0.1, 0.55]).starts_with("puck_start"),
        "in a wall"
    );
    assert!(
        bad(|p| p.puck_start = [-0.22, 0.55]).starts_with("puck_start"),
        "off the table"
    );
    assert!(
        bad(|p| p.puck_start = [-0.34, 0.46]).starts_with("puck_start"),
        "on the hand"
    );
    assert!(
        bad(|p| p.hand_start = [-0.1, 0.4]).starts_with("hand_start"),
        "in a wall"
    );
    assert!(bad(|p| p.goal_puck = [0.1, 0.7]).starts_with("goal_puck"));
    assert!(
        bad(|p| p.start_noise = 0.1).starts_with("puck_start"),
        "noise into the wall"
    );
    assert!(bad(|p| p.start_noise = -0.1).starts_with("start_noise"));
    assert!(bad(|p| p.subgoals[1] = [f32::NAN, 0.5]).starts_with("subgoals[1]"));
    assert!(bad(|p| p.success_threshold = 0.0).starts_with("success_threshold"));
    assert!(bad(|p| p.puck_arena = [0.0, 0.5, 0.03, 0.7]).starts_with("puck_arena"));
}

#[test]
fn params_parse_from_toml_with_defaults_and_reject_unknown_fields() {
    let p: PusherParams = toml::from_str("step_size = 0.01\nstart_noise = 0.01").expect("parses");
    assert_eq!(p.step_size, 0.01);
    assert_eq!(p.walls, PusherParams::default().walls);
    assert!(toml::from_str::<PusherParams>("friction = 1.0").is_err());
    let round: PusherParams =
        toml::from_str(&toml::to_string(&p).expect("serialises")).expect("parses back");
    assert_eq!(round, p);
}

#[test]
fn random_pushing_never_puts_the_hand_or_the_puck_into_a_wall() {
    let mut env = Pusher::default();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut obs = [0.0; 4];
    let mut puck_moved = 0;
    for episode in 0..6 {
        env.reset(&mut rng, &mut obs);
        let mut action = rng.gen_range(0..9);
        for _ in 0..150 {
            if rng.gen_bool(0.3) {
                action = rng.gen_range(0..9);
            }
            let before = puck(&obs);
            env.step(Action::Discrete(action), &mut obs);
            if puck(&obs) != before {
                puck_moved += 1;
            }
            assert!(
                wall_gap(hand(&obs)) > HAND_R - CONTACT_TOL,
                "{episode}: {obs:?}"
            );
            assert!(
                wall_gap(puck(&obs)) > PUCK_R - CONTACT_TOL,
                "{episode}: {obs:?}"
            );
            let p = puck(&obs);
            assert!(p[0].abs() <= 0.21 + CONTACT_TOL, "{obs:?}");
            assert!(
                p[1] >= 0.49 - CONTACT_TOL && p[1] <= 0.71 + CONTACT_TOL,
                "{obs:?}"
            );
            assert!(
                distance(hand(&obs), p) > HAND_R + PUCK_R - CONTACT_TOL,
                "{episode}: the hand is inside the puck: {obs:?}"
            );
        }
    }
    assert!(puck_moved > 0, "random pushes reach the puck sometimes");
}

#[test]
fn the_demonstrator_pushes_the_puck_round_both_walls_to_the_goal_within_the_horizon() {
    let mut env = Pusher::new(PusherParams::default()).unwrap();
    let goal = env.final_goal().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut obs = [0.0f32; 4];
    env.reset(&mut rng, &mut obs);
    let mut action = [0.0f32];
    let mut path = Vec::new();
    let steps = (0..150).position(|_| {
        assert!(env.demonstrate(&obs.clone(), &goal, &mut action));
        let mut next = [0.0f32; 4];
        env.step(Action::Discrete(action[0] as usize), &mut next);
        obs = next;
        path.push(obs);
        env.success(&obs, &goal) >= 1.0
    });
    assert!(steps.is_some(), "ended at {obs:?}: {path:?}");
}
