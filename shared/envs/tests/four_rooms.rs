//! Behaviour of the four-rooms benchmark: walls, doors, sliding, the oracle, resets and renders.

use huge_envs::four_rooms::{room_of, FourRooms, FourRoomsParams};
use huge_envs::geometry::distance;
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

const BR: usize = 0;
const BL: usize = 1;
const TL: usize = 2;
const TR: usize = 3;

/// Wall radius + agent radius: the closest the agent's centre may come to a wall's centre line.
const CLEARANCE: f32 = 0.04;
const TOL: f32 = 1e-4;

fn env_at(pos: [f32; 2]) -> FourRooms {
    let mut env = FourRooms::default();
    env.set_position(pos);
    assert_eq!(env.position(), pos, "test start {pos:?} must be free");
    env
}

fn step(env: &mut FourRooms, action: usize, times: usize) -> [f32; 2] {
    let mut obs = [0.0; 2];
    for _ in 0..times {
        env.step(Action::Discrete(action), &mut obs);
    }
    env.position()
}

fn min_wall_distance(env: &FourRooms, p: [f32; 2]) -> f32 {
    env.walls()
        .iter()
        .map(|w| w.distance_to_segment(p))
        .fold(f32::INFINITY, f32::min)
}

fn close(a: [f32; 2], b: [f32; 2]) -> bool {
    distance(a, b) < TOL
}

#[test]
fn the_spec_has_nine_actions_and_the_whole_observation_as_goal() {
    let env = FourRooms::default();
    let spec = env.spec();
    assert_eq!(spec.name, "four_rooms");
    assert_eq!(spec.obs_dim, 2);
    assert_eq!(spec.goal_range, 0..2);
    assert_eq!(spec.action_space, ActionSpace::Discrete { n: 9 });
    assert_eq!(spec.num_subtasks, 1);
    assert_eq!(env.final_goal(), &[0.25, 0.25]);
}

#[test]
fn each_action_moves_0_05_per_axis_and_diagonals_are_not_normalised() {
    let start = [0.3, -0.3];
    let expected = [
        (DOWN_LEFT, [-0.05, -0.05]),
        (DOWN, [0.0, -0.05]),
        (DOWN_RIGHT, [0.05, -0.05]),
        (LEFT, [-0.05, 0.0]),
        (NOOP, [0.0, 0.0]),
        (RIGHT, [0.05, 0.0]),
        (UP_LEFT, [-0.05, 0.05]),
        (UP, [0.0, 0.05]),
        (UP_RIGHT, [0.05, 0.05]),
    ];
    for (action, d) in expected {
        let mut env = env_at(start);
        let p = step(&mut env, action, 1);
        assert!(
            close(p, [start[0] + d[0], start[1] + d[1]]),
            "action {action}: {p:?}"
        );
    }
}

#[test]
fn a_continuous_action_is_clipped_to_the_unit_box() {
    let mut env = env_at([0.3, -0.3]);
    let mut obs = [0.0; 2];
    env.step(Action::Continuous(&[5.0, f32::NAN]), &mut obs);
    assert!(close([obs[0], obs[1]], [0.35, -0.3]), "{obs:?}");
    env.step(Action::Continuous(&[-0.5, 0.2]), &mut obs);
    assert!(close([obs[0], obs[1]], [0.325, -0.29]), "{obs:?}");
}

#[test]
fn a_wall_blocks_the_agent() {
    // Below the solid wall (0,0)-(0.6,0), walking up.
    let mut env = env_at([0.3, -0.2]);
    let p = step(&mut env, UP, 10);
    assert!(close(p, [0.3, -CLEARANCE]), "{p:?}");
    // Right of the wall (0,-0.25)-(0,0.25), walking left.
    let mut env = env_at([0.2, -0.15]);
    let p = step(&mut env, LEFT, 10);
    assert!(close(p, [CLEARANCE, -0.15]), "{p:?}");
    // The arena border: its wall capsules have radius 0.03 too.
    let mut env = env_at([0.4, -0.4]);
    let p = step(&mut env, DOWN_RIGHT, 10);
    assert!(close(p, [0.56, -0.56]), "{p:?}");
}

#[test]
fn the_agent_slides_along_a_wall_instead_of_stopping() {
    // Walking up-left into the horizontal wall above the bottom-right room: y stops at the
    // clearance, x keeps its full 0.05 a step.
    let mut env = env_at([0.4, -0.06]);
    let p = step(&mut env, UP_LEFT, 1);
    assert!(close(p, [0.35, -CLEARANCE]), "{p:?}");
    for i in 1..=4 {
        let p = step(&mut env, UP_LEFT, 1);
        assert!(
            close(p, [0.35 - 0.05 * i as f32, -CLEARANCE]),
            "step {i}: {p:?}"
        );
    }
    // Same along the border.
    let mut env = env_at([0.5, -0.3]);
    let p = step(&mut env, DOWN_RIGHT, 3);
    assert!(close(p, [0.56, -0.45]), "{p:?}");
}

#[test]
fn a_corner_cannot_be_cut() {
    // Each room's corner at the central junction, approached diagonally.
    let cases = [
        ([0.2, -0.2], UP_LEFT, [CLEARANCE, -CLEARANCE], BR),
        ([-0.2, -0.2], UP_RIGHT, [-CLEARANCE, -CLEARANCE], BL),
        ([-0.2, 0.2], DOWN_RIGHT, [-CLEARANCE, CLEARANCE], TL),
        ([0.2, 0.2], DOWN_LEFT, [CLEARANCE, CLEARANCE], TR),
    ];
    for (start, action, corner, room) in cases {
        let mut env = env_at(start);
        for _ in 0..20 {
            let p = step(&mut env, action, 1);
            assert_eq!(room_of(p), room, "left its room from {start:?}: {p:?}");
            assert!(min_wall_distance(&env, p) >= CLEARANCE - TOL, "{p:?}");
        }
        assert!(
            close(env.position(), corner),
            "{start:?} -> {:?}",
            env.position()
        );
    }
    // A border corner where a wall meets it: the top-left corner of the bottom-right room.
    let mut env = env_at([0.3, -0.3]);
    let p = step(&mut env, UP_RIGHT, 20);
    assert!(close(p, [0.56, -CLEARANCE]), "{p:?}");
}

#[test]
fn the_agent_passes_through_each_door() {
    // (start, action, room before, room after) through the centre of each door, both ways.
    let cases = [
        ([0.2, -0.3], LEFT, BR, BL),
        ([-0.2, -0.3], RIGHT, BL, BR),
        ([-0.3, -0.2], UP, BL, TL),
        ([-0.3, 0.2], DOWN, TL, BL),
        ([-0.2, 0.3], RIGHT, TL, TR),
        ([0.2, 0.3], LEFT, TR, TL),
    ];
    for (start, action, before, after) in cases {
        assert_eq!(room_of(start), before);
        let mut env = env_at(start);
        let p = step(&mut env, action, 8);
        assert_eq!(room_of(p), after, "{start:?} -> {p:?}");
        // 8 unobstructed steps of 0.05.
        assert!((distance(start, p) - 0.4).abs() < TOL, "{start:?} -> {p:?}");
    }
}

#[test]
fn the_round_wall_ends_funnel_an_off_centre_agent_into_a_door() {
    // Approaching door d0 = (0, -0.3) from the right, up to 0.035 off its centre line (the
    // centre's free band in the door is only +-0.01).
    for offset in [-0.035, -0.025, -0.015, -0.005, 0.005, 0.015, 0.025, 0.035] {
        let mut env = env_at([0.2, -0.3 + offset]);
        let mut through = false;
        for _ in 0..12 {
            let p = step(&mut env, LEFT, 1);
            assert!(min_wall_distance(&env, p) >= CLEARANCE - TOL, "{p:?}");
            through |= room_of(p) == BL;
        }
        assert!(through, "offset {offset}: stuck at {:?}", env.position());
    }
    // Diagonal approach to door d1 = (-0.3, 0) from the bottom-left room.
    let mut env = env_at([-0.45, -0.2]);
    let p = step(&mut env, UP_RIGHT, 4);
    assert!(room_of(p) == BL, "{p:?}");
    let p = step(&mut env, UP, 8);
    assert_eq!(room_of(p), TL, "{p:?}");
}

#[test]
fn a_scripted_path_reaches_the_goal_through_three_doors() {
    let mut env = FourRooms::default();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = [0.0; 2];
    env.reset(&mut rng, &mut obs);
    assert_eq!(obs, [0.4, -0.4]);
    let script = [
        (UP_LEFT, 2), // (0.3, -0.3), in line with d0
        (LEFT, 12),   // through d0 (0, -0.3) to (-0.3, -0.3)
        (UP, 12),     // through d1 (-0.3, 0) to (-0.3, 0.3)
        (RIGHT, 10),  // through d2 (0, 0.3) to (0.2, 0.3)
        (DOWN_RIGHT, 1),
    ];
    let mut rooms = vec![room_of([obs[0], obs[1]])];
    for (action, times) in script {
        for _ in 0..times {
            env.step(Action::Discrete(action), &mut obs);
            let room = room_of([obs[0], obs[1]]);
            if rooms.last() != Some(&room) {
                rooms.push(room);
            }
        }
    }
    assert_eq!(rooms, vec![BR, BL, TL, TR], "visited rooms in order");
    let d = env.oracle_distance(&obs, env.final_goal());
    assert!(d < 0.05, "oracle distance {d} at {obs:?}");
    assert_eq!(env.success(&obs, env.final_goal()), 1.0);
}

#[test]
fn the_oracle_matches_hand_computed_values() {
    let env = FourRooms::default();
    let g = [0.25, 0.25];
    // The formulas of docs/PAPER.md, "Four Rooms", for a goal in the top-right room, computed by
    // hand (Python).
    let cases = [
        ([0.4, -0.4], 1.515_789_7),  // bottom-right: |a-d0| + 2 dd + |g-d2|
        ([-0.4, -0.2], 0.902_821_8), // bottom-left: |a-d1| + dd + |g-d2|
        ([-0.2, 0.4], 0.478_557_8),  // top-left: |a-d2| + |g-d2|
        ([0.5, 0.5], 0.353_553_4),   // top-right: |a-g|
        ([0.25, 0.25], 0.0),
    ];
    for (a, expected) in cases {
        let d = env.oracle_distance(&a, &g);
        assert!((d - expected).abs() < 1e-5, "{a:?}: {d} vs {expected}");
    }
    // Generalised to other goal rooms: top-right agent, bottom-left goal: |a-d2| + dd + |d1-g|.
    let d = env.oracle_distance(&[0.3, 0.45], &[-0.3, -0.45]);
    assert!((d - 1.209_674_3).abs() < 1e-5, "{d}");
    // Adjacent rooms, one door: |a-d0| + |d0-g|.
    let d = env.oracle_distance(&[0.3, -0.3], &[-0.3, -0.3]);
    assert!((d - 0.6).abs() < 1e-5, "{d}");
}

#[test]
fn the_oracle_is_symmetric_and_continuous_through_the_doors() {
    let env = FourRooms::default();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..1000 {
        let a = [rng.gen_range(-0.56..0.56), rng.gen_range(-0.56..0.56)];
        let b = [rng.gen_range(-0.56..0.56), rng.gen_range(-0.56..0.56)];
        let (ab, ba) = (env.oracle_distance(&a, &b), env.oracle_distance(&b, &a));
        assert!((ab - ba).abs() < 1e-5, "{a:?} {b:?}: {ab} vs {ba}");
        assert!(
            ab + 1e-5 >= distance(a, b),
            "never shorter than a straight line"
        );
    }
    // Either side of a door centre, the distance to the goal differs by about the gap.
    let g = env.final_goal().to_vec();
    for door in env.params().doors {
        let eps = 1e-3;
        let sides = [
            [door[0] + eps, door[1] + eps],
            [door[0] - eps, door[1] - eps],
        ];
        let (d1, d2) = (
            env.oracle_distance(&sides[0], &g),
            env.oracle_distance(&sides[1], &g),
        );
        assert!((d1 - d2).abs() < 4.0 * eps, "door {door:?}: {d1} vs {d2}");
    }
}

#[test]
fn success_is_an_oracle_distance_below_the_threshold() {
    let env = FourRooms::default();
    let g = [0.25, 0.25];
    assert_eq!(env.success(&[0.25, 0.29], &g), 1.0);
    assert_eq!(env.success(&[0.25, 0.31], &g), 0.0);
    // Across a door the threshold is measured through the door.
    assert_eq!(env.success(&[-0.02, 0.3], &[0.02, 0.3]), 1.0);
    assert_eq!(env.success(&[-0.03, 0.28], &[0.03, 0.28]), 0.0);
}

#[test]
fn a_seeded_reset_is_deterministic() {
    let mut env = FourRooms::default();
    let mut obs = [9.0; 2];
    env.reset(&mut ChaCha8Rng::seed_from_u64(1), &mut obs);
    assert_eq!(obs, [0.4, -0.4], "no noise by default");

    let params = FourRoomsParams {
        start_noise: 0.05,
        ..FourRoomsParams::default()
    };
    let mut env = FourRooms::new(params).expect("valid");
    let mut run = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut trace = Vec::new();
        for _ in 0..5 {
            let mut obs = [0.0; 2];
            env.reset(&mut rng, &mut obs);
            trace.push(obs);
        }
        trace
    };
    let (a, b, c) = (run(3), run(3), run(4));
    assert_eq!(a, b);
    assert_ne!(a, c);
    for p in a.iter().chain(&c) {
        assert!(
            (p[0] - 0.4).abs() <= 0.05 + 1e-6 && (p[1] + 0.4).abs() <= 0.05 + 1e-6,
            "{p:?}"
        );
    }
}

#[test]
fn the_render_is_64x64_and_changes_with_the_state() {
    let env = FourRooms::default();
    let g = env.final_goal().to_vec();
    let render = |p: [f32; 2], goal: Option<&[f32]>| {
        let mut img = Rgb64::new();
        env.render(&p, goal, &mut img);
        img
    };
    let base = render([0.4, -0.4], Some(&g));
    assert_eq!(base.as_bytes().len(), 64 * 64 * 3);
    for shifted in [[0.45, -0.4], [0.35, -0.4], [0.4, -0.35], [0.4, -0.45]] {
        assert_ne!(
            base,
            render(shifted, Some(&g)),
            "{shifted:?} looks like the start"
        );
    }
    assert_ne!(base, render([0.4, -0.4], None), "the goal is drawn");
    assert_eq!(
        base,
        render([0.4, -0.4], Some(&g)),
        "rendering is deterministic"
    );

    // Pixel (col, row) of world point p: 64 px span 1.2 world units, +y up.
    let px = |p: [f32; 2]| {
        (
            ((p[0] + 0.6) / 1.2 * 64.0) as usize,
            ((0.6 - p[1]) / 1.2 * 64.0) as usize,
        )
    };
    let (ax, ay) = px([0.4, -0.4]);
    let agent = base.pixel(ax, ay);
    assert!(agent[2] > 200 && agent[0] < 80, "blue agent: {agent:?}");
    let (gx, gy) = px([0.25, 0.25]);
    let goal = base.pixel(gx, gy);
    assert!(
        goal[1] > 140 && goal[0] < 60 && goal[2] < 100,
        "green goal: {goal:?}"
    );
    let (wx, wy) = px([0.3, 0.0]);
    let wall = base.pixel(wx, wy);
    assert!(wall.iter().all(|&c| c < 100), "dark wall: {wall:?}");
    let (fx, fy) = px([-0.3, -0.3]);
    assert_eq!(base.pixel(fx, fy), [255, 255, 255], "white floor");
    assert!(base.pixel(0, 32).iter().all(|&c| c < 100), "dark border");
}

#[test]
fn random_walks_never_leave_the_arena_or_enter_a_wall() {
    let mut env = FourRooms::default();
    let limit = 0.6 - 0.03 - 0.01;
    let mut rooms_seen = [false; 4];
    let mut steps = 0usize;
    for seed in 0..60u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut obs = [0.0; 2];
        env.reset(&mut rng, &mut obs);
        // Persistent random actions (as the original's repeat-previous exploration, stronger)
        // push into walls and corners far more often than independent ones.
        let repeat = [0.0, 0.25, 0.9][seed as usize % 3];
        let mut action = rng.gen_range(0..9);
        for _ in 0..1000 {
            if !rng.gen_bool(repeat) {
                action = rng.gen_range(0..9);
            }
            env.step(Action::Discrete(action), &mut obs);
            steps += 1;
            let p = [obs[0], obs[1]];
            assert!(
                p[0].abs() <= limit + 1e-6 && p[1].abs() <= limit + 1e-6,
                "seed {seed}: left at {p:?}"
            );
            let d = min_wall_distance(&env, p);
            assert!(
                d >= CLEARANCE - TOL,
                "seed {seed}: {p:?} is {d} from a wall"
            );
            rooms_seen[room_of(p)] = true;
        }
    }
    assert_eq!(steps, 60_000);
    assert!(
        rooms_seen.iter().filter(|&&s| s).count() >= 3,
        "random walks cross doors: {rooms_seen:?}"
    );
}

#[test]
fn the_default_params_are_the_papers_and_validate() {
    let p = FourRoomsParams::default();
    assert_eq!(p.validate(), Ok(()));
    assert_eq!(p.walls.len(), 6);
    assert_eq!(
        (p.wall_radius, p.arena_half_size, p.agent_radius),
        (0.03, 0.6, 0.01)
    );
    assert_eq!((p.start, p.goal), ([0.4, -0.4], [0.25, 0.25]));
    assert_eq!(
        (p.step_size, p.success_threshold, p.start_noise),
        (0.05, 0.05, 0.0)
    );
}

#[test]
fn invalid_params_are_rejected_naming_the_field() {
    let bad = |f: fn(&mut FourRoomsParams)| {
        let mut p = FourRoomsParams::default();
        f(&mut p);
        let err = p.validate().expect_err("should be invalid");
        assert!(FourRooms::new(p).is_err());
        err
    };
    assert!(bad(|p| p.step_size = 0.0).starts_with("step_size"));
    assert!(bad(|p| p.wall_radius = f32::NAN).starts_with("wall_radius"));
    assert!(bad(|p| p.start_noise = -1.0).starts_with("start_noise"));
    assert!(bad(|p| p.success_threshold = -0.1).starts_with("success_threshold"));
    assert!(bad(|p| p.agent_radius = 0.0).starts_with("agent_radius"));
    assert!(bad(|p| p.walls[2][1] = f32::INFINITY).starts_with("walls[2]"));
    assert!(bad(|p| p.start = [0.7, 0.0]).starts_with("start"));
    assert!(
        bad(|p| p.goal = [0.1, 0.01]).starts_with("goal"),
        "inside a wall"
    );
    assert!(bad(|p| p.doors[1] = [-0.36, 0.0]).starts_with("doors[1]"));
    assert!(
        bad(|p| p.step_size = 0.7).starts_with("step_size"),
        "longer than the arena"
    );
    let tiny = |p: &mut FourRoomsParams| {
        p.arena_half_size = 0.035;
        p.step_size = 0.01;
    };
    assert!(
        bad(tiny).starts_with("arena_half_size"),
        "no free space left"
    );
}

#[test]
fn params_parse_from_toml_with_defaults_and_reject_unknown_fields() {
    let p: FourRoomsParams =
        toml::from_str("step_size = 0.04\nstart_noise = 0.01").expect("parses");
    assert_eq!(p.step_size, 0.04);
    assert_eq!(p.start_noise, 0.01);
    assert_eq!(p.walls, FourRoomsParams::default().walls);
    let err = toml::from_str::<FourRoomsParams>("step = 0.04").expect_err("unknown field");
    assert!(err.to_string().contains("step"), "{err}");
    let round: FourRoomsParams =
        toml::from_str(&toml::to_string(&p).expect("serialises")).expect("parses back");
    assert_eq!(round, p);
}

#[test]
fn the_demonstrator_walks_through_the_three_doors_to_the_goal_within_the_papers_horizon() {
    let mut env = FourRooms::new(FourRoomsParams {
        start_noise: 0.1,
        ..FourRoomsParams::default()
    })
    .unwrap();
    let goal = env.final_goal().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for start in 0..10 {
        let mut obs = [0.0f32; 2];
        env.reset(&mut rng, &mut obs);
        let mut action = [0.0f32];
        let steps = (0..70).position(|_| {
            assert!(env.demonstrate(&obs.clone(), &goal, &mut action));
            let mut next = [0.0f32; 2];
            env.step(Action::Discrete(action[0] as usize), &mut next);
            obs = next;
            env.success(&obs, &goal) >= 1.0
        });
        assert!(steps.is_some(), "start {start}: stuck at {obs:?}");
    }
}
