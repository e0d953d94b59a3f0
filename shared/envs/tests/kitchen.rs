//! Behaviour of the sequential kitchen: the end effector's moves, the doors opening only when
//! their handles are worked, the cabinets blocking the end effector, the oracle at
//! hand-computed states, success, seeded resets, renders, and a scripted solver.

use huge_envs::kitchen::{
    action_of, grid_action_3d, Kitchen, KitchenParams, DONE, EE, HINGE, HINGE_DOOR_LENGTH,
    HINGE_HINGE, KITCHEN_HORIZON, MICROWAVE, MICROWAVE_DOOR_LENGTH, MICROWAVE_HINGE, NOOP,
    NUM_ACTIONS, OBS_DIM, QUAT, SLIDE,
};
use huge_envs::{Action, ActionSpace, Env, Rgb64};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const STEP: f32 = 0.04;
const R: f32 = 0.03;
/// Rapier keeps contacts within its slop (0.5 mm here); allow a little more.
const CONTACT_TOL: f32 = 2e-3;

type Obs = [f32; OBS_DIM];

fn ee(obs: &Obs) -> [f32; 3] {
    [obs[EE], obs[EE + 1], obs[EE + 2]]
}

/// Drives a kitchen with discrete actions and records them (the scripted solver's helpers).
struct Driver {
    env: Kitchen,
    obs: Obs,
    actions: Vec<usize>,
}

impl Driver {
    fn new(env: Kitchen, seed: u64) -> Self {
        let mut d = Driver {
            env,
            obs: [0.0; OBS_DIM],
            actions: Vec::new(),
        };
        d.env
            .reset(&mut ChaCha8Rng::seed_from_u64(seed), &mut d.obs);
        d
    }

    fn act(&mut self, a: usize) {
        self.env.step(Action::Discrete(a), &mut self.obs);
        self.actions.push(a);
    }

    fn repeat(&mut self, signs: [i32; 3], times: usize) {
        for _ in 0..times {
            self.act(action_of(signs));
        }
    }

    /// The per-axis signs that move the end effector towards `target` (dead band `band`).
    fn signs_towards(&self, target: [f32; 3], band: f32) -> [i32; 3] {
        let e = ee(&self.obs);
        let mut s = [0; 3];
        for d in 0..3 {
            let diff = target[d] - e[d];
            if diff.abs() > band {
                s[d] = if diff > 0.0 { 1 } else { -1 };
            }
        }
        s
    }

    /// Moves towards `target` until within half a step on every axis; panics if stuck.
    fn go_to(&mut self, target: [f32; 3]) {
        for _ in 0..60 {
            let s = self.signs_towards(target, 0.5 * STEP);
            if s == [0; 3] {
                return;
            }
            let before = ee(&self.obs);
            self.act(action_of(s));
            let moved = (0..3)
                .map(|d| (ee(&self.obs)[d] - before[d]).abs())
                .fold(0.0, f32::max);
            assert!(
                moved > 1e-3,
                "stuck at {before:?} going to {target:?}: {:?}",
                self.obs
            );
        }
        panic!("did not reach {target:?}: {:?}", self.obs);
    }

    /// Where the ball touches the back of revolute door `j` at angle `q`, near its free end.
    fn behind_door(j: usize, q: f32, z: f32) -> [f32; 3] {
        let (h, dir, len) = if j == HINGE {
            (HINGE_HINGE, -1.0, HINGE_DOOR_LENGTH)
        } else {
            (MICROWAVE_HINGE, 1.0, MICROWAVE_DOOR_LENGTH)
        };
        let (s, c) = q.sin_cos();
        // Along the door to 3 cm from its end, then out of its back face by thickness + radius.
        let (a, b) = (dir * (len - 0.03), 0.01 + R);
        [h[0] + c * a - s * b, h[1] + s * a + c * b, z]
    }

    /// Pushes revolute door `j` open (its opening sign `open`) until `done(angle)`, following
    /// the door's back with the end effector.
    fn push_door(&mut self, j: usize, open: f32, z: f32, done: impl Fn(f32) -> bool) {
        for _ in 0..40 {
            let q = self.obs[j];
            if done(q) {
                return;
            }
            let target = Self::behind_door(j, q + open * 0.3, z);
            let s = self.signs_towards(target, 0.01);
            self.act(action_of(s));
        }
        panic!("door {j} did not open: {:?}", self.obs);
    }

    /// The slide cabinet: in front of it left of the handle, then push it right.
    fn open_slide(&mut self) {
        self.go_to([-0.16, 0.66, 2.6]);
        for _ in 0..20 {
            if self.obs[SLIDE] >= 0.37 {
                return;
            }
            self.act(action_of([1, 0, 0]));
        }
        panic!("the slide did not open: {:?}", self.obs);
    }

    /// The microwave: from beside its right side, push the lip of its door towards the robot.
    /// (From the slide's handle the way down and left passes under the hinge cabinet.)
    fn open_microwave(&mut self) {
        self.go_to([-0.55, 0.56, 1.8]);
        self.push_door(MICROWAVE, -1.0, 1.8, |q| q < -0.8);
    }

    /// The hinge cabinet: up, left of it, behind its lip, push it towards the robot. (From the
    /// open microwave the way up passes along the microwave's right side and left of the lip.)
    fn open_hinge(&mut self) {
        self.go_to([-0.63, 0.74, 2.6]);
        self.push_door(HINGE, 1.0, 2.6, |q| q > 0.8);
    }
}

#[test]
fn the_spec_has_27_actions_and_the_whole_13d_observation_as_goal() {
    let env = Kitchen::default();
    let spec = env.spec();
    assert_eq!(spec.name, "kitchen");
    assert_eq!(spec.obs_dim, 13);
    assert_eq!(spec.goal_range, 0..13);
    assert_eq!(spec.action_space, ActionSpace::Discrete { n: 27 });
    assert_eq!(spec.num_subtasks, 3);
    let g = env.final_goal();
    // Joints (slide, hinge, microwave), flags, identity quaternion, ee at the hinge key.
    assert_eq!(
        g,
        &[0.37, 1.45, -0.75, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, -0.53, 0.65, 2.6]
    );
}

#[test]
fn action_indices_follow_the_grid_convention_in_3d() {
    assert_eq!(NUM_ACTIONS, 27);
    assert_eq!(grid_action_3d(NOOP), Some([0.0, 0.0, 0.0]));
    assert_eq!(grid_action_3d(0), Some([-1.0, -1.0, -1.0]));
    assert_eq!(grid_action_3d(26), Some([1.0, 1.0, 1.0]));
    assert_eq!(grid_action_3d(5), Some([1.0, 0.0, -1.0]));
    assert_eq!(grid_action_3d(27), None);
    for k in 0..27 {
        let d = grid_action_3d(k).unwrap();
        assert_eq!(action_of(d.map(|v| v as i32)), k);
    }
}

#[test]
fn a_reset_closes_the_doors_and_puts_the_end_effector_at_its_start() {
    let mut d = Driver::new(Kitchen::default(), 0);
    assert_eq!(
        d.obs,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -0.4, 0.3, 2.2]
    );
    d.open_slide();
    let mut obs = [0.0; OBS_DIM];
    d.env.reset(&mut ChaCha8Rng::seed_from_u64(1), &mut obs);
    assert_eq!(&obs[..3], &[0.0, 0.0, 0.0]);
    assert_eq!(&obs[EE..], &[-0.4, 0.3, 2.2]);
}

#[test]
fn each_action_moves_the_end_effector_a_step_per_axis_in_free_space() {
    for k in 0..27 {
        let mut d = Driver::new(Kitchen::default(), 0);
        let start = ee(&d.obs);
        d.repeat(grid_action_3d(k).unwrap().map(|v| v as i32), 2);
        let want = grid_action_3d(k).unwrap();
        for a in 0..3 {
            let moved = ee(&d.obs)[a] - start[a];
            assert!(
                (moved - 2.0 * STEP * want[a]).abs() < 1e-4,
                "action {k}: {:?}",
                d.obs
            );
        }
        assert_eq!(&d.obs[..3], &[0.0, 0.0, 0.0], "action {k} touched no door");
    }
    // The box clips: x >= -1.1.
    let mut env = Kitchen::default();
    env.set_state([-1.08, 0.2, 2.2], [0.0; 3]);
    let mut obs = [0.0; OBS_DIM];
    env.step(Action::Discrete(action_of([-1, 0, 0])), &mut obs);
    assert!((obs[EE] + 1.1).abs() < 1e-4, "{obs:?}");
}

#[test]
fn a_continuous_action_is_clipped_and_nan_moves_nowhere() {
    let mut env = Kitchen::default();
    let mut obs = [0.0; OBS_DIM];
    env.reset(&mut ChaCha8Rng::seed_from_u64(0), &mut obs);
    env.step(Action::Continuous(&[5.0, f32::NAN, -0.5]), &mut obs);
    let e = ee(&obs);
    assert!((e[0] - (-0.36)).abs() < 1e-4, "{obs:?}");
    assert!((e[1] - 0.3).abs() < 1e-5, "{obs:?}");
    assert!((e[2] - 2.18).abs() < 1e-4, "{obs:?}");
}

#[test]
fn the_slide_door_opens_when_its_handle_is_pushed() {
    let mut d = Driver::new(Kitchen::default(), 0);
    d.open_slide();
    assert!(d.obs[SLIDE] >= 0.37 && d.obs[SLIDE] <= 0.44, "{:?}", d.obs);
    // The other doors stayed shut.
    assert_eq!(d.obs[HINGE], 0.0);
    assert_eq!(d.obs[MICROWAVE], 0.0);
    assert_eq!(d.obs[DONE + SLIDE], 1.0);
    assert!(d.env.task_done(&d.obs, d.env.final_goal(), 0));
    // It stays where it was left (within a millimetre) when the end effector goes away.
    let q = d.obs[SLIDE];
    d.repeat([0, -1, 0], 5);
    assert!((d.obs[SLIDE] - q).abs() < 1e-3, "{:?}", d.obs);
    d.repeat([0, 1, 0], 5);
    // Pushing on stops at its limit, 0.44, and the end effector stays out of the handle.
    d.repeat([1, 0, 0], 10);
    assert!((d.obs[SLIDE] - 0.44).abs() < 2e-3, "{:?}", d.obs);
    let handle_left = -0.09 + d.obs[SLIDE];
    assert!(d.obs[EE] < handle_left - R + CONTACT_TOL, "{:?}", d.obs);
}

#[test]
fn the_microwave_opens_when_its_lip_is_pushed() {
    let mut d = Driver::new(Kitchen::default(), 0);
    d.open_microwave();
    let q = d.obs[MICROWAVE];
    assert!((-2.094..-0.8).contains(&q), "{:?}", d.obs);
    assert_eq!(d.obs[SLIDE], 0.0);
    assert_eq!(d.obs[HINGE], 0.0);
    // Opened before the slide: the microwave's joint is at its target but the task is not done
    // in sequence, so its flag stays 0.
    assert!((q + 0.75).abs() < 0.4);
    assert_eq!(d.obs[DONE + MICROWAVE], 0.0);
    assert_eq!(d.env.success(&d.obs, d.env.final_goal()), 0.0);
}

#[test]
fn the_hinge_cabinet_opens_when_its_lip_is_pushed() {
    let mut d = Driver::new(Kitchen::default(), 0);
    d.open_hinge();
    let q = d.obs[HINGE];
    assert!(q > 0.8 && q <= 1.57, "{:?}", d.obs);
    assert!((q - 1.45).abs() < 1.0, "past the success threshold");
    assert_eq!(d.obs[SLIDE], 0.0);
    assert_eq!(d.obs[MICROWAVE], 0.0);
}

#[test]
fn the_scripted_solver_opens_all_three_in_order_within_the_horizon() {
    let mut d = Driver::new(Kitchen::default(), 0);
    let goal = d.env.final_goal().to_vec();
    let mut progress = Vec::new();
    d.open_slide();
    progress.push(d.env.success(&d.obs, &goal));
    d.open_microwave();
    progress.push(d.env.success(&d.obs, &goal));
    d.open_hinge();
    progress.push(d.env.success(&d.obs, &goal));
    assert_eq!(progress, [1.0 / 3.0, 2.0 / 3.0, 1.0], "{:?}", d.obs);
    assert_eq!(&d.obs[DONE..DONE + 3], &[1.0, 1.0, 1.0]);
    assert!(
        d.actions.len() <= KITCHEN_HORIZON,
        "{} steps",
        d.actions.len()
    );
    // The oracle at the end: only the hinge's terms, no bonus.
    assert!(d.env.oracle_distance(&d.obs, &goal) < 1.2, "{:?}", d.obs);
    println!("scripted solver: {} steps", d.actions.len());
}

#[test]
fn a_door_does_not_open_when_the_end_effector_is_elsewhere() {
    let mut d = Driver::new(Kitchen::default(), 0);
    // Into the front of each closed door: inward, against its limit (slide: its face).
    d.go_to([0.05, 0.3, 2.6]);
    d.repeat([0, 1, 0], 12);
    assert!(d.obs[EE + 1] < 0.70 - R + CONTACT_TOL, "{:?}", d.obs);
    d.go_to([-0.35, 0.3, 2.6]);
    d.repeat([0, 1, 0], 12);
    assert!(d.obs[EE + 1] < 0.60 - R + CONTACT_TOL, "{:?}", d.obs);
    d.go_to([-0.8, 0.3, 1.8]);
    d.repeat([0, 1, 0], 12);
    assert!(d.obs[EE + 1] < 0.43 - R + CONTACT_TOL, "{:?}", d.obs);
    // Squeezed between the ball and its cabinet a door gives at most a few mm (or mrad).
    let shut = |obs: &Obs| obs[..3].iter().all(|q| q.abs() < 5e-3);
    assert!(shut(&d.obs), "{:?}", d.obs);
    // A random walk in the front half of the room (y <= 0.4) touches nothing.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    d.go_to([-0.4, 0.3, 2.2]);
    for _ in 0..200 {
        let mut s = [
            rng.gen_range(-1..=1),
            rng.gen_range(-1..=1),
            rng.gen_range(-1..=1),
        ];
        if d.obs[EE + 1] > 0.36 {
            s[1] = -1;
        }
        d.act(action_of(s));
    }
    assert!(shut(&d.obs), "{:?}", d.obs);
    assert_eq!(d.env.success(&d.obs, d.env.final_goal()), 0.0);
}

#[test]
fn the_end_effector_cannot_pass_through_the_cabinet_bodies() {
    let mut env = Kitchen::default();
    let mut obs = [0.0; OBS_DIM];
    let mut push = |env: &mut Kitchen, from: [f32; 3], signs: [i32; 3], times: usize| {
        env.set_state(from, [0.0; 3]);
        for _ in 0..times {
            env.step(Action::Discrete(action_of(signs)), &mut obs);
        }
        obs
    };
    // Into the hinge cabinet's left side (x = -0.5) from the left, behind its door.
    let o = push(&mut env, [-0.7, 0.8, 2.6], [1, 0, 0], 10);
    assert!(o[EE] < -0.5 - R + CONTACT_TOL, "{o:?}");
    assert!(o[EE] > -0.5 - R - 0.01, "it got there: {o:?}");
    // Down onto the microwave's top (z = 1.98).
    let o = push(&mut env, [-0.83, 0.62, 2.2], [0, 0, -1], 10);
    assert!(o[EE + 2] > 1.98 + R - CONTACT_TOL, "{o:?}");
    // Up into the slide cabinet's bottom (z = 2.45).
    let o = push(&mut env, [0.25, 0.85, 2.2], [0, 0, 1], 10);
    assert!(o[EE + 2] < 2.45 - R + CONTACT_TOL, "{o:?}");
    // Into the microwave's right side (x = -0.66) behind its door, and diagonally along it.
    let o = push(&mut env, [-0.5, 0.65, 1.8], [-1, 0, 0], 8);
    assert!(o[EE] > -0.66 + R - CONTACT_TOL, "{o:?}");
    let o = push(&mut env, [-0.5, 0.6, 1.8], [-1, 1, 0], 4);
    assert!(o[EE] > -0.66 + R - CONTACT_TOL, "{o:?}");
    assert!(o[EE + 1] > 0.7, "it slides along the side: {o:?}");
    assert_eq!(&o[..3], &[0.0, 0.0, 0.0], "{o:?}");
}

/// A state with joints (slide, hinge, microwave) and the end effector at `e`.
fn state(joints: [f32; 3], e: [f32; 3]) -> Obs {
    let mut s = [0.0; OBS_DIM];
    s[..3].copy_from_slice(&joints);
    s[QUAT] = 1.0;
    s[EE..].copy_from_slice(&e);
    s
}

#[test]
fn the_oracle_matches_the_papers_formula_at_hand_computed_states() {
    let env = Kitchen::default();
    let g = env.final_goal().to_vec();
    let close = |s: &Obs, want: f32| {
        let got = env.oracle_distance(s, &g);
        assert!((got - want).abs() < 1e-5, "{got} != {want} at {s:?}");
    };
    // All closed, ee at the start (-0.4, 0.3, 2.2): |ee - slide key (-0.12, 0.65, 2.6)| =
    // sqrt(0.28^2 + 0.35^2 + 0.4^2) = sqrt(0.3609) = 0.6007495; + |0 - 0.37| + 2 * 5.
    let want = (0.28f32 * 0.28 + 0.35 * 0.35 + 0.4 * 0.4).sqrt() + 0.37 + 10.0;
    assert!((want - 10.97075).abs() < 1e-5);
    close(&state([0.0, 0.0, 0.0], [-0.4, 0.3, 2.2]), want);
    // Slide at 0.35 (within 0.1 of 0.37: done), microwave at -0.2, ee on the microwave key:
    // 0 + |-0.2 + 0.75| + 5 = 5.55.
    close(&state([0.35, 0.0, -0.2], [-0.63, 0.48, 1.8]), 5.55);
    // Slide 0.3 and microwave -0.5 done (0.07 < 0.1, 0.25 < 0.4), hinge 0.2 not (1.25): ee at
    // (-0.53, 0.65, 2.3), 0.3 below the hinge key: 0.3 + 1.25 + 0 = 1.55.
    close(&state([0.3, 0.2, -0.5], [-0.53, 0.65, 2.3]), 1.55);
    // All done (hinge 1.0: 0.45 < 1): still the hinge's terms: ee 0.1 off its key along x:
    // 0.1 + 0.45 = 0.55.
    close(&state([0.37, 1.0, -0.75], [-0.43, 0.65, 2.6]), 0.55);
    // Microwave and hinge at their targets but the slide not (0.2: 0.17 off): the slide's
    // terms: ee on the slide key, 0 + 0.17 + 10.
    close(&state([0.2, 1.45, -0.75], [-0.12, 0.65, 2.6]), 10.17);
    // The microwave's joint counts from either side: -1.1 is 0.35 off (done), -1.2 is not.
    let s = state([0.37, 0.0, -1.1], [-0.53, 0.65, 2.6]);
    close(&s, 1.45);
    let s = state([0.37, 0.0, -1.2], [-0.63, 0.48, 1.8]);
    close(&s, 0.45 + 5.0);
}

#[test]
fn success_counts_the_tasks_done_in_order() {
    let env = Kitchen::default();
    let g = env.final_goal().to_vec();
    let e = [-0.4, 0.3, 2.2];
    let cases = [
        ([0.0, 0.0, 0.0], 0.0),
        ([0.3, 0.0, 0.0], 1.0 / 3.0),
        ([0.3, 0.0, -0.5], 2.0 / 3.0),
        ([0.3, 0.5, -0.5], 1.0),
        ([0.44, 1.57, -1.1], 1.0),
        // Thresholds are strict: slide 0.27 is exactly 0.1 off (f32: just above) - not done.
        ([0.26, 1.45, -0.75], 0.0),
        // Out of order: microwave and hinge without the slide count nothing; the hinge without
        // the microwave counts only the slide.
        ([0.0, 1.45, -0.75], 0.0),
        ([0.37, 1.45, 0.0], 1.0 / 3.0),
    ];
    for (joints, want) in cases {
        let s = state(joints, e);
        assert_eq!(env.success(&s, &g), want, "{joints:?}");
    }
}

fn bits(states: &[Obs]) -> Vec<Vec<u32>> {
    states
        .iter()
        .map(|s| s.iter().map(|v| v.to_bits()).collect())
        .collect()
}

fn replay(env: &mut Kitchen, seed: u64, actions: &[usize]) -> Vec<Obs> {
    let mut obs = [0.0; OBS_DIM];
    env.reset(&mut ChaCha8Rng::seed_from_u64(seed), &mut obs);
    let mut out = vec![obs];
    for &a in actions {
        env.step(Action::Discrete(a), &mut obs);
        out.push(obs);
    }
    out
}

#[test]
fn the_same_seed_and_actions_give_bit_identical_observations() {
    // The solver's actions (doors pushed) and then random ones.
    let mut d = Driver::new(Kitchen::default(), 0);
    d.open_slide();
    d.open_microwave();
    d.open_hinge();
    let mut actions = d.actions.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    actions.extend((0..60).map(|_| rng.gen_range(0..27)));
    let mut env = d.env;
    let first = replay(&mut env, 3, &actions);
    let again = replay(&mut env, 3, &actions);
    let fresh = replay(&mut Kitchen::default(), 3, &actions);
    assert_eq!(bits(&first), bits(&again));
    assert_eq!(bits(&first), bits(&fresh));
    // With start noise, the seed decides the start.
    let params = KitchenParams {
        start_noise: 0.05,
        ..KitchenParams::default()
    };
    let a = replay(
        &mut Kitchen::new(params.clone()).unwrap(),
        5,
        &actions[..20],
    );
    let b = replay(
        &mut Kitchen::new(params.clone()).unwrap(),
        5,
        &actions[..20],
    );
    let c = replay(&mut Kitchen::new(params).unwrap(), 6, &actions[..20]);
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(a[0], c[0]);
    for (v, s) in a[0][EE..].iter().zip([-0.4f32, 0.3, 2.2]) {
        assert!((v - s).abs() <= 0.05 + 1e-6, "{:?}", a[0]);
    }
}

fn differing_pixels(a: &Rgb64, b: &Rgb64) -> usize {
    a.as_bytes()
        .chunks_exact(3)
        .zip(b.as_bytes().chunks_exact(3))
        .filter(|(p, q)| p != q)
        .count()
}

fn render(env: &Kitchen, s: &Obs, goal: Option<&[f32]>) -> Rgb64 {
    let mut img = Rgb64::new();
    env.render(s, goal, &mut img);
    img
}

#[test]
fn the_render_is_64x64_and_shows_doors_end_effector_and_goal() {
    let env = Kitchen::default();
    let g = env.final_goal().to_vec();
    let closed = state([0.0; 3], [-0.4, 0.3, 2.2]);
    let img = render(&env, &closed, Some(&g));
    assert_eq!(img.as_bytes().len(), 64 * 64 * 3);
    assert_eq!(
        img,
        render(&env, &closed, Some(&g)),
        "a function of the state"
    );
    let has = |img: &Rgb64, rgb: [u8; 3]| (0..64).any(|y| (0..64).any(|x| img.pixel(x, y) == rgb));
    use huge_envs::kitchen::{EE_RGB, HINGE_DOOR_RGB, MICROWAVE_DOOR_RGB, SLIDE_DOOR_RGB};
    for rgb in [EE_RGB, HINGE_DOOR_RGB, MICROWAVE_DOOR_RGB, SLIDE_DOOR_RGB] {
        assert!(has(&img, rgb), "{rgb:?} missing");
    }
    // Each door's opening shows, and so does the end effector's move and height.
    for (j, q) in [(SLIDE, 0.37), (HINGE, 1.0), (MICROWAVE, -0.75)] {
        let mut s = closed;
        s[j] = q;
        let changed = differing_pixels(&img, &render(&env, &s, Some(&g)));
        assert!(changed > 8, "door {j}: {changed} pixels");
    }
    let mut s = closed;
    s[EE] = 0.2;
    assert!(differing_pixels(&img, &render(&env, &s, Some(&g))) > 8);
    let mut s = closed;
    s[EE + 2] = 2.8;
    assert!(differing_pixels(&img, &render(&env, &s, Some(&g))) > 8);
    // The goal's outlines.
    assert!(differing_pixels(&img, &render(&env, &closed, None)) > 8);
}

#[test]
fn invalid_params_are_rejected_naming_the_field() {
    assert!(KitchenParams::default().validate().is_ok());
    let cases: [(&str, KitchenParams); 5] = [
        (
            "substeps",
            KitchenParams {
                substeps: 0,
                ..Default::default()
            },
        ),
        (
            "substeps",
            KitchenParams {
                substeps: 1,
                ..Default::default()
            },
        ),
        (
            "ee_start",
            KitchenParams {
                ee_start: [3.0, 0.3, 2.2],
                ..Default::default()
            },
        ),
        (
            "thresholds",
            KitchenParams {
                thresholds: [0.1, 0.0, 1.0],
                ..Default::default()
            },
        ),
        (
            "step_size",
            KitchenParams {
                step_size: f32::NAN,
                ..Default::default()
            },
        ),
    ];
    for (field, p) in cases {
        let err = Kitchen::new(p).unwrap_err();
        assert!(err.starts_with(field), "{field}: {err}");
    }
}

#[test]
fn params_parse_from_toml_with_defaults_and_reject_unknown_fields() {
    let p: KitchenParams = toml::from_str("step_size = 0.03\nbonus = 1.0").unwrap();
    assert_eq!(p.step_size, 0.03);
    assert_eq!(p.bonus, 1.0);
    assert_eq!(p.targets, KitchenParams::default().targets);
    assert!(toml::from_str::<KitchenParams>("stepsize = 0.03").is_err());
}

#[test]
fn an_evaluation_ends_near_the_kitchen_goal_by_joints_and_hand_whatever_the_flags() {
    let env = Kitchen::default();
    let g = env.final_goal().to_vec();
    let mut near = g.clone();
    // The done flags and the quaternion are not compared; the joints and the hand are.
    near[3..10].copy_from_slice(&[0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5]);
    near[SLIDE] += 0.02;
    near[EE] += 0.02;
    assert!(env.close_to_goal(&near, &g));
    near[MICROWAVE] += 0.05;
    assert!(!env.close_to_goal(&near, &g), "0.06 from the goal");
}

#[test]
fn the_demonstrator_opens_all_three_in_order_within_the_horizon() {
    let mut env = Kitchen::default();
    let goal = env.final_goal().to_vec();
    let mut obs: Obs = [0.0; OBS_DIM];
    env.reset(&mut ChaCha8Rng::seed_from_u64(0), &mut obs);
    let mut action = [0.0f32];
    let mut trace = Vec::new();
    let steps = (0..KITCHEN_HORIZON).position(|_| {
        assert!(env.demonstrate(&obs.clone(), &goal, &mut action));
        env.step(Action::Discrete(action[0] as usize), &mut obs);
        trace.push((action[0], obs[SLIDE], obs[MICROWAVE], obs[HINGE], ee(&obs)));
        env.success(&obs, &goal) >= 1.0
    });
    assert!(
        steps.is_some(),
        "{:?}",
        &trace[trace.len().saturating_sub(40)..]
    );
}
