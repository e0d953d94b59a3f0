//! Behaviour of the large maze benchmark: the layout, the point-mass dynamics, the walls, the
//! corridor oracle, resets and renders.

use huge_envs::geometry::distance;
use huge_envs::maze::{Maze, MazeActions, MazeOracle, MazeParams, FOUR_ACTIONS, PAPER_MAP};
use huge_envs::{Action, ActionSpace, Env, Rgb64};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

// The original's four actions.
const PLUS_X: usize = 0;
const PLUS_Y: usize = 1;
const MINUS_X: usize = 2;
const MINUS_Y: usize = 3;

const RADIUS: f32 = 0.1;
const TOL: f32 = 1e-4;
/// The default goal's cell and the start's.
const GOAL_CELL: (usize, usize) = (9, 12);
const START_CELL: (usize, usize) = (11, 4);

fn env_at(pos: [f32; 2], vel: [f32; 2]) -> Maze {
    let mut env = Maze::default();
    env.set_state(pos, vel);
    assert_eq!(env.position(), pos, "test start {pos:?} must be free");
    env
}

fn step(env: &mut Maze, action: usize, times: usize) -> [f32; 4] {
    let mut obs = [0.0; 4];
    for _ in 0..times {
        env.step(Action::Discrete(action), &mut obs);
    }
    obs
}

#[test]
fn the_spec_has_four_actions_and_the_position_as_goal() {
    let env = Maze::default();
    let spec = env.spec();
    assert_eq!(spec.name, "maze");
    assert_eq!(spec.obs_dim, 4);
    assert_eq!(spec.goal_range, 0..2);
    assert_eq!(spec.action_space, ActionSpace::Discrete { n: 4 });
    assert_eq!(spec.num_subtasks, 1);
    assert_eq!(env.final_goal(), &[8.5, 12.0]);
    let nine = Maze::new(MazeParams {
        actions: MazeActions::Nine,
        ..MazeParams::default()
    })
    .expect("valid");
    assert_eq!(nine.spec().action_space, ActionSpace::Discrete { n: 9 });
}

#[test]
fn the_default_map_is_the_originals_hard_maze_3() {
    // complex_maze_env.py's HARD_MAZE3, row by row.
    let original = [
        "##############",
        "#OO#OOOO#OO#O#",
        "##O#O##OOO##O#",
        "##0#0##0###00#",
        "#00000#0#0000#",
        "#0XXX0X0X0XXXX",
        "#0000XX000000X",
        "#0XX0XXXXXXX0X",
        "X00X0X0XXXXX0X",
        "X00X0X000000GX",
        "X00X0X0X0XX0XX",
        "XXX0SX0X0XX00X",
        "XXXXXXXXXXXXXX",
    ];
    for (ours, theirs) in PAPER_MAP.iter().zip(original) {
        let converted: String = theirs
            .chars()
            .map(|c| match c {
                'X' | '#' => '#',
                'O' | '0' => '.',
                other => other,
            })
            .collect();
        assert_eq!(*ours, converted);
    }
    let env = Maze::default();
    assert_eq!(env.grid_size(), (13, 14));
    assert_eq!(env.cell_of([11.0, 4.0]), Some(START_CELL));
    assert_eq!(env.cell_of([8.5, 12.0]), Some(GOAL_CELL));
    // The shortest corridor from start to goal: 32 cells, as the original's table says.
    assert_eq!(env.cell_distance(START_CELL, GOAL_CELL), Some(32));
    assert_eq!(env.cell_distance((0, 0), GOAL_CELL), None, "a wall");
    // Cell (i, j) covers [i - 0.7, i + 0.3) x [j - 0.7, j + 0.3).
    assert_eq!(env.cell_centre((11, 4)), [10.8, 3.8]);
    assert_eq!(env.cell_of([10.3, 3.3]), Some((11, 4)));
    assert_eq!(env.cell_of([10.29, 3.3]), Some((10, 4)));
    assert!(env.is_wall(12, 4) && env.is_wall(-1, 4) && !env.is_wall(10, 4));
}

#[test]
fn one_push_from_rest_integrates_the_originals_point_mass() {
    // Mass 4.18879, force 100, damping 1, 4 x 0.01 s, damping implicit (computed by hand).
    let mut env = env_at([3.8, 1.8], [0.0, 0.0]);
    let obs = step(&mut env, PLUS_X, 1);
    assert!((obs[0] - (3.8 + 0.023_759_73)).abs() < 1e-5, "{obs:?}");
    assert!((obs[2] - 0.949_257_4).abs() < 1e-5, "{obs:?}");
    assert_eq!((obs[1], obs[3]), (1.8, 0.0));
    // The velocity is clipped to +-5 per axis before the action: from (9, -9) pushing -x.
    let mut env = env_at([3.8, 1.8], [9.0, -9.0]);
    let obs = step(&mut env, MINUS_X, 1);
    assert!((obs[2] - 4.003_279_7).abs() < 1e-4, "{obs:?}");
    assert!((obs[3] + 4.952_537).abs() < 1e-4, "{obs:?}");
    assert!((obs[0] - (3.8 + 0.175_052_3)).abs() < 1e-4, "{obs:?}");
    assert!((obs[1] - (1.8 - 0.198_812)).abs() < 1e-4, "{obs:?}");
    // Each action pushes along its axis only.
    for (action, dir) in FOUR_ACTIONS.iter().enumerate() {
        let mut env = env_at([3.8, 2.8], [0.0, 0.0]);
        let obs = step(&mut env, action, 1);
        let moved = [obs[0] - 3.8, obs[1] - 2.8];
        assert!(
            (moved[0] - dir[0] * 0.023_759_73).abs() < 1e-5
                && (moved[1] - dir[1] * 0.023_759_73).abs() < 1e-5,
            "action {action}: {obs:?}"
        );
    }
    // A continuous action is a force per axis clipped to [-1, 1]; NaN pushes nowhere.
    let mut env = env_at([3.8, 1.8], [0.0, 0.0]);
    let mut obs = [0.0; 4];
    env.step(Action::Continuous(&[7.0, f32::NAN]), &mut obs);
    assert!(
        (obs[2] - 0.949_257_4).abs() < 1e-5 && obs[3] == 0.0,
        "{obs:?}"
    );
}

#[test]
fn walls_block_the_agent_and_take_its_velocity_into_them() {
    // The start cell (11, 4): the bottom wall row starts at x = 11.3.
    let mut env = env_at([11.0, 4.0], [0.0, 0.0]);
    let obs = step(&mut env, PLUS_X, 20);
    assert!((obs[0] - (11.3 - RADIUS)).abs() < TOL, "{obs:?}");
    assert_eq!(obs[2], 0.0, "no velocity into the wall");
    assert!((obs[1] - 4.0).abs() < TOL, "{obs:?}");
    // At full speed along a corridor into its end wall: stopped at the wall, not through it.
    // Corridor (6, 7..12) runs along +y to the wall at y = 12.3.
    let mut env = env_at([5.8, 7.8], [0.0, 5.0]);
    let obs = step(&mut env, PLUS_Y, 30);
    assert!((obs[1] - (12.3 - RADIUS)).abs() < TOL, "{obs:?}");
    assert_eq!(obs[3], 0.0);
    // The walls on either side of a corridor hold it too.
    let mut env = env_at([5.8, 9.8], [0.0, 0.0]);
    let obs = step(&mut env, MINUS_X, 15);
    assert!((obs[0] - (5.3 + RADIUS)).abs() < TOL, "{obs:?}");
}

#[test]
fn the_agent_slides_along_a_wall_instead_of_stopping() {
    // In the corridor (6, 7..12), push +x into its wall (x = 6.3) and +y along it at once.
    let mut env = env_at([5.9, 7.8], [0.0, 0.0]);
    let mut obs = [0.0; 4];
    for _ in 0..10 {
        env.step(Action::Continuous(&[1.0, 1.0]), &mut obs);
    }
    assert!(
        (obs[0] - (6.3 - RADIUS)).abs() < TOL,
        "held at the wall: {obs:?}"
    );
    assert_eq!(obs[2], 0.0);
    // As ten steps of free acceleration along y (computed by hand, Python): no friction.
    assert!((obs[1] - 9.391_902).abs() < 1e-3, "slid along: {obs:?}");
    assert!(
        (obs[3] - 5.901_794_6).abs() < 1e-4,
        "full speed along the wall: {obs:?}"
    );
}

#[test]
fn random_walks_at_speed_never_enter_a_wall() {
    let mut env = Maze::default();
    let mut cells_seen = std::collections::HashSet::new();
    let mut steps = 0usize;
    for seed in 0..30u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut obs = [0.0; 4];
        env.reset(&mut rng, &mut obs);
        // Repeat the previous action with p = 0.9, as the original's exploration does.
        let mut action = rng.gen_range(0..4);
        for _ in 0..250 {
            if !rng.gen_bool(0.9) {
                action = rng.gen_range(0..4);
            }
            env.step(Action::Discrete(action), &mut obs);
            steps += 1;
            let p = [obs[0], obs[1]];
            let gap = env.wall_clearance(p);
            assert!(
                gap >= RADIUS - TOL,
                "seed {seed}: {p:?} is {gap} from a wall"
            );
            let cell = env.cell_of(p).expect("inside the map");
            assert!(!env.is_wall(cell.0 as i64, cell.1 as i64));
            cells_seen.insert(cell);
        }
    }
    assert_eq!(steps, 7500);
    assert!(
        cells_seen.len() >= 12,
        "random walks get around: {cells_seen:?}"
    );
}

#[test]
fn the_oracle_matches_hand_computed_values() {
    let env = Maze::default();
    let g = [8.5, 12.0];
    let d = |a: [f32; 2]| env.oracle_distance(&[a[0], a[1], 0.0, 0.0], &g);
    // The start: 31 + |(11, 4) - (10.3, 3.8)| (the side to (10, 4)) + |(8.3, 11.8) - g| (the side
    // from (8, 12)), computed by hand (Python).
    assert!(
        (d([11.0, 4.0]) - 32.010_853).abs() < 1e-4,
        "{}",
        d([11.0, 4.0])
    );
    // In the goal's cell: the straight distance.
    assert!((d([8.8, 11.6]) - distance([8.8, 11.6], g)).abs() < 1e-6);
    assert_eq!(d(g), 0.0);
    // The next cell (8, 12): through the middle of the shared side (8.3, 11.8).
    assert!((d([7.9, 11.8]) - (0.4 + 0.282_842_7)).abs() < 1e-5);
    // Cell centres to cell centres count cells exactly, as the original's table does there.
    let centre_goal = env.cell_centre(GOAL_CELL);
    for (cell, cells) in [(START_CELL, 32), ((1, 4), 16), ((6, 12), 3), ((10, 6), 7)] {
        let c = env.cell_centre(cell);
        let v = env.oracle_distance(&[c[0], c[1], 0.0, 0.0], &centre_goal);
        assert!((v - cells as f32).abs() < 1e-4, "{cell:?}: {v} vs {cells}");
    }
    // A turn: from (6, 11) the corridor leaves by +y to (6, 12), then runs +x to the goal.
    assert!((d([5.8, 10.8]) - (0.5 + 3.0 + 0.282_842_7)).abs() < 1e-5);
    // A wall point, or a point outside the map: 74 free cells + the straight distance.
    let inside_wall = [5.8, 5.8];
    assert!((d(inside_wall) - (74.0 + distance(inside_wall, g))).abs() < 1e-4);
    assert!((d([-3.0, 4.0]) - (74.0 + distance([-3.0, 4.0], g))).abs() < 1e-4);
    // Any goal works, not only the final one.
    let v = env.oracle_distance(&[10.8, 3.8, 0.0, 0.0], &[9.8, 3.8]);
    assert!((v - 1.0).abs() < 1e-5, "{v}");
}

#[test]
fn the_oracle_is_symmetric_continuous_on_straights_and_never_shorter_than_a_straight_line() {
    let env = Maze::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let free_point = |rng: &mut ChaCha8Rng| loop {
        let p = [rng.gen_range(-0.7..12.3), rng.gen_range(-0.7..13.3)];
        if env.wall_clearance(p) > RADIUS {
            break p;
        }
    };
    for _ in 0..2000 {
        let (a, b) = (free_point(&mut rng), free_point(&mut rng));
        let ab = env.oracle_distance(&[a[0], a[1], 0.0, 0.0], &b);
        let ba = env.oracle_distance(&[b[0], b[1], 0.0, 0.0], &a);
        assert!((ab - ba).abs() < 1e-3, "{a:?} {b:?}: {ab} vs {ba}");
        assert!(ab + 1e-4 >= distance(a, b), "{a:?} {b:?}: {ab}");
        assert!(
            ab < 74.0,
            "every free cell is connected here: {a:?} {b:?}: {ab}"
        );
    }
    // Along the straight corridor (6, 7..11) towards the goal the distance falls smoothly
    // (then drops by 0.29 at the turn into (6, 12)).
    let g = env.final_goal().to_vec();
    let mut last = f32::INFINITY;
    let mut y = 6.8;
    while y < 11.25 {
        let v = env.oracle_distance(&[5.8, y, 0.0, 0.0], &g);
        if last.is_finite() {
            assert!(v < last && last - v < 0.05 + 1e-3, "y = {y}: {last} -> {v}");
        }
        last = v;
        y += 0.05;
    }
}

#[test]
fn the_cells_oracle_is_the_originals_whole_cell_count() {
    let env = Maze::new(MazeParams {
        oracle: MazeOracle::Cells,
        ..MazeParams::default()
    })
    .expect("valid");
    let g = env.final_goal().to_vec();
    assert_eq!(env.oracle_distance(&[11.0, 4.0, 0.0, 0.0], &g), 32.0);
    assert_eq!(env.oracle_distance(&[10.4, 3.4, 0.0, 0.0], &g), 32.0);
    assert_eq!(env.oracle_distance(&[7.4, 11.8, 0.0, 0.0], &g), 1.0);
    assert!((env.oracle_distance(&[8.8, 11.6, 0.0, 0.0], &g) - 0.5).abs() < 1e-5);
    // Its success region: the goal's cell and its free neighbours (8, 12) and (9, 11).
    assert_eq!(env.success(&[7.4, 11.8, 0.0, 0.0], &g), 1.0);
    assert_eq!(env.success(&[8.8, 10.4, 0.0, 0.0], &g), 1.0);
    assert_eq!(env.success(&[6.8, 11.8, 0.0, 0.0], &g), 0.0);
}

#[test]
fn success_is_an_oracle_distance_of_at_most_one_cell() {
    let env = Maze::default();
    let g = env.final_goal().to_vec();
    let at = |p: [f32; 2]| env.success(&[p[0], p[1], 3.0, -2.0], &g);
    assert_eq!(at([8.5, 12.0]), 1.0);
    assert_eq!(at([9.2, 11.4]), 1.0, "anywhere in the goal's cell");
    assert_eq!(at([7.9, 11.8]), 1.0, "0.68 through the side");
    assert_eq!(at([7.4, 11.8]), 0.0, "1.18 through the side");
    assert_eq!(
        at([8.7, 11.25]),
        1.0,
        "(9, 11): 0.11 + 0.76 through its side"
    );
    assert_eq!(at([8.8, 10.6]), 0.0, "(9, 11): 0.7 + 0.76 through its side");
    assert_eq!(at([11.0, 4.0]), 0.0);
}

#[test]
fn a_seeded_reset_is_deterministic() {
    let mut env = Maze::default();
    let mut obs = [9.0; 4];
    env.reset(&mut ChaCha8Rng::seed_from_u64(1), &mut obs);
    assert_eq!(obs, [11.0, 4.0, 0.0, 0.0], "no noise by default");
    // A reset forgets the velocity.
    step(&mut env, MINUS_X, 5);
    env.reset(&mut ChaCha8Rng::seed_from_u64(1), &mut obs);
    assert_eq!(obs, [11.0, 4.0, 0.0, 0.0]);

    let mut env = Maze::new(MazeParams {
        start_noise: 0.3,
        ..MazeParams::default()
    })
    .expect("valid");
    let mut run = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut trace = Vec::new();
        for _ in 0..5 {
            let mut obs = [0.0; 4];
            env.reset(&mut rng, &mut obs);
            trace.push(obs);
        }
        trace
    };
    let (a, b, c) = (run(3), run(3), run(4));
    assert_eq!(a, b);
    assert_ne!(a, c);
    for o in a.iter().chain(&c) {
        assert!(
            (o[0] - 11.0).abs() <= 0.3 + 1e-5 && (o[1] - 4.0).abs() <= 0.3 + 1e-5,
            "{o:?}"
        );
        // The start is 0.3 from the bottom wall: noise there is pushed back out.
        assert!(o[0] <= 11.2 + 1e-5, "{o:?}");
        assert_eq!((o[2], o[3]), (0.0, 0.0));
    }
}

#[test]
fn the_render_is_64x64_and_changes_with_the_state() {
    let env = Maze::default();
    let g = env.final_goal().to_vec();
    let render = |p: [f32; 2], goal: Option<&[f32]>| {
        let mut img = Rgb64::new();
        env.render(&[p[0], p[1], 1.0, -1.0], goal, &mut img);
        img
    };
    let base = render([11.0, 4.0], Some(&g));
    assert_eq!(base.as_bytes().len(), 64 * 64 * 3);
    for moved in [[10.6, 4.0], [11.0, 3.6], [10.0, 4.0], [11.0, 3.0]] {
        assert_ne!(
            base,
            render(moved, Some(&g)),
            "{moved:?} looks like the start"
        );
    }
    assert_ne!(base, render([11.0, 4.0], None), "the goal is drawn");
    assert_eq!(base, render([11.0, 4.0], Some(&g)));
    // 64 px span the map's 14 cells along y (up); the 13 cells along x are centred.
    let scale = 64.0 / 14.0;
    let px = |p: [f32; 2]| {
        (
            (32.0 + (p[0] - 5.8) * scale) as usize,
            (32.0 - (p[1] - 6.3) * scale) as usize,
        )
    };
    let (x, y) = px([11.0, 4.0]);
    let c = base.pixel(x, y);
    assert!(c[2] > 180 && c[0] < 90, "blue agent: {c:?}");
    let (x, y) = px([8.5, 12.0]);
    let c = base.pixel(x, y);
    assert!(c[1] > 140 && c[0] < 60 && c[2] < 100, "green goal: {c:?}");
    let (x, y) = px([5.8, 5.8]);
    assert!(
        base.pixel(x, y).iter().all(|&v| v < 100),
        "dark wall cell (6, 6)"
    );
    let (x, y) = px([5.8, 9.8]);
    assert_eq!(base.pixel(x, y), [255, 255, 255], "free cell (6, 10)");
}

/// The next cell on a shortest corridor from `cell` to the goal's cell.
fn next_cell(env: &Maze, cell: (usize, usize)) -> (usize, usize) {
    let d = env.cell_distance(cell, GOAL_CELL).expect("connected");
    env.free_neighbours(cell)
        .into_iter()
        .flatten()
        .find(|&n| env.cell_distance(n, GOAL_CELL) == Some(d - 1))
        .expect("a neighbour one cell closer")
}

#[test]
fn following_the_breadth_first_path_reaches_the_goal_within_the_papers_horizon() {
    let mut env = Maze::default();
    let g = env.final_goal().to_vec();
    let mut obs = [0.0; 4];
    env.reset(&mut ChaCha8Rng::seed_from_u64(0), &mut obs);
    let mut oracle = vec![env.oracle_distance(&obs, &g)];
    let mut steps = 0;
    while env.success(&obs, &g) == 0.0 {
        assert!(steps < 250, "not there after 250 steps: {obs:?}");
        // Aim at the centre of the cell two ahead on the path (the goal itself once close),
        // braking by 0.2 s of velocity, one axis at a time.
        let cell = env.cell_of([obs[0], obs[1]]).expect("in the map");
        let target = match env.cell_distance(cell, GOAL_CELL) {
            Some(d) if d > 1 => {
                let ahead = next_cell(&env, cell);
                env.cell_centre(if d > 2 { next_cell(&env, ahead) } else { ahead })
            }
            _ => [g[0], g[1]],
        };
        let e = [
            target[0] - obs[0] - 0.2 * obs[2],
            target[1] - obs[1] - 0.2 * obs[3],
        ];
        let action = match (e[0].abs() >= e[1].abs(), e[0] > 0.0, e[1] > 0.0) {
            (true, true, _) => PLUS_X,
            (true, false, _) => MINUS_X,
            (false, _, true) => PLUS_Y,
            (false, _, false) => MINUS_Y,
        };
        env.step(Action::Discrete(action), &mut obs);
        steps += 1;
        oracle.push(env.oracle_distance(&obs, &g));
    }
    let start = oracle[0];
    let end = *oracle.last().expect("stepped");
    assert!(
        start > 32.0 && end <= 1.0,
        "{start} -> {end} in {steps} steps"
    );
    // It went the long way round: the oracle fell through every whole number on the way.
    for k in 1..32 {
        assert!(
            oracle
                .iter()
                .any(|&v| v > k as f32 - 0.5 && v < k as f32 + 0.5),
            "never near {k}"
        );
    }
}

#[test]
fn the_default_params_are_the_papers_and_validate() {
    let p = MazeParams::default();
    assert_eq!(p.validate(), Ok(()));
    assert_eq!(p.map.len(), 13);
    assert_eq!((p.start, p.goal), ([11.0, 4.0], [8.5, 12.0]));
    assert_eq!(
        (p.cell_size, p.origin, p.agent_radius),
        (1.0, [-0.7, -0.7], 0.1)
    );
    assert!((p.agent_mass - 4.188_79).abs() < 1e-4);
    assert_eq!((p.motor_gear, p.damping, p.max_speed), (100.0, 1.0, 5.0));
    assert_eq!((p.dt, p.frame_skip), (0.01, 4));
    assert_eq!((p.actions, p.oracle), (MazeActions::Four, MazeOracle::Path));
    assert_eq!((p.success_threshold, p.start_noise), (1.0, 0.0));
}

#[test]
fn invalid_params_are_rejected_naming_the_field() {
    let bad = |f: fn(&mut MazeParams)| {
        let mut p = MazeParams::default();
        f(&mut p);
        let err = p.validate().expect_err("should be invalid");
        assert!(Maze::new(p).is_err());
        err
    };
    assert!(bad(|p| p.map.clear()).starts_with("map"));
    assert!(bad(|p| p.map[3].push('#')).starts_with("map"), "ragged");
    assert!(
        bad(|p| p.map[1] = "#..#....#..#x#".into()).starts_with("map"),
        "bad tile"
    );
    assert!(
        bad(|p| p.map[1] = "#S.#....#..#.#".into()).starts_with("map"),
        "two S"
    );
    assert!(bad(|p| p.cell_size = 0.0).starts_with("cell_size"));
    assert!(
        bad(|p| p.agent_radius = 0.5).starts_with("agent_radius"),
        "no corridor fits"
    );
    assert!(bad(|p| p.agent_mass = f32::NAN).starts_with("agent_mass"));
    assert!(bad(|p| p.frame_skip = 0).starts_with("frame_skip"));
    assert!(bad(|p| p.dt = -0.01).starts_with("dt"));
    assert!(bad(|p| p.max_speed = 0.0).starts_with("max_speed"));
    assert!(bad(|p| p.start_noise = -1.0).starts_with("start_noise"));
    assert!(bad(|p| p.success_threshold = 0.0).starts_with("success_threshold"));
    assert!(
        bad(|p| p.start = [11.0, 5.0]).starts_with("start"),
        "in a wall"
    );
    assert!(
        bad(|p| p.start = [10.0, 4.0]).starts_with("start"),
        "not the S cell"
    );
    assert!(
        bad(|p| p.start = [11.25, 4.0]).starts_with("start"),
        "overlaps a wall"
    );
    assert!(
        bad(|p| p.goal = [40.0, 4.0]).starts_with("goal"),
        "outside the map"
    );
    assert!(
        bad(|p| p.goal = [8.8, 10.8]).starts_with("goal"),
        "not the G cell"
    );
    // Without markers, a goal in a corridor cut off from the start is caught.
    let walled = |p: &mut MazeParams| {
        p.map[9] = "#..#.#.....#G#".into();
        p.map[8] = "#..#.#.#####.#".into();
        p.map[7] = "#.##.#########".into();
    };
    assert!(bad(walled).starts_with("goal"), "unreachable");
}

#[test]
fn params_parse_from_toml_with_defaults_and_reject_unknown_fields() {
    let text = concat!(
        "map = [\"#####\", \"#S.G#\", \"#####\"]\n",
        "start = [1.0, 1.0]\n",
        "goal = [1.0, 3.0]\n",
        "oracle = \"cells\"\n",
        "actions = \"nine\"\n",
    );
    let p: MazeParams = toml::from_str(text).expect("parses");
    assert_eq!(p.map.len(), 3);
    assert_eq!(
        (p.oracle, p.actions),
        (MazeOracle::Cells, MazeActions::Nine)
    );
    assert_eq!(p.cell_size, 1.0);
    let env = Maze::new(p.clone()).expect("a small valid maze");
    assert_eq!(env.cell_distance((1, 1), (1, 3)), Some(2));
    assert!(toml::from_str::<MazeParams>("walls = []").is_err());
    let round: MazeParams =
        toml::from_str(&toml::to_string(&p).expect("serialises")).expect("parses back");
    assert_eq!(round, p);
}

#[test]
fn the_demonstrator_follows_the_corridors_to_the_goal_within_the_papers_horizon() {
    let mut env = Maze::new(MazeParams::default()).unwrap();
    let goal = env.final_goal().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut obs = [0.0f32; 4];
    env.reset(&mut rng, &mut obs);
    let start = env.oracle_distance(&obs, &goal);
    let mut action = [0.0f32];
    let steps = (0..250).position(|_| {
        assert!(env.demonstrate(&obs.clone(), &goal, &mut action));
        let mut next = [0.0f32; 4];
        env.step(Action::Discrete(action[0] as usize), &mut next);
        obs = next;
        env.success(&obs, &goal) >= 1.0
    });
    assert!(
        steps.is_some(),
        "from {start} to {} of the goal",
        env.oracle_distance(&obs, &goal)
    );
}
