//! End-to-end throughput and memory of the multi-process pipeline: `./huge bench --e2e`.
//!
//! Launches short real runs of the `huge` binary (one process per actor, iceoryx2 between
//! them), lets them warm up, then reads the actors' status files (`runs/NAME/status/*.json`,
//! what `huge status` reads) twice, `HUGE_E2E_SECONDS` apart (default 20), and reports:
//! env steps/s (all rollout workers), policy updates/s (learner), labels/s (selector), the
//! policy lag (the learner's updates since the version of the policy that produced each
//! trajectory it received, mean over the window and largest last value seen), each process's peak resident memory (VmHWM, which each
//! actor writes into its status file at every heartbeat) and the size of the run's
//! shared-memory files in /dev/shm (largest seen).
//!
//! `./huge bench --e2e -- --solve [--benchmark NAME ...] [--set KEY=VALUE ...]` measures instead
//! the wall-clock time to success (the shipped config's `run.stop_on_success`: solved by the
//! robust evaluation), seed 0, on Four Rooms or on each `--benchmark` (`all`: the six),
//! multi-process against lockstep, one after the other (each with the machine to itself, as
//! far as this bench is concerned). The `--set`s go to every run; `--only multi-process` (or
//! `--only lockstep`) runs one of the two. A run unsolved after `HUGE_E2E_SOLVE_TIMEOUT_S`
//! (default 1800) is stopped as Ctrl-C would and reported as it stood.
//!
//! `./huge bench --e2e -- --grid` measures a grid's throughput, cells per hour: the same four
//! Four Rooms cells (seeds 0-3, the shipped config, a fixed budget of `HUGE_E2E_GRID_STEPS` env
//! steps, default 3,000, no stop at success, so both arms do the same work) run as
//! `huge experiment` runs them, lockstep two at a time (one core each) against multi-process
//! one at a time (both cores), the two arms alternated for `HUGE_E2E_GRID_ROUNDS` rounds
//! (default 2); it prints each round's wall time, the medians and their ratio.
//!
//! `./huge bench --e2e -- --storm` measures what a storm of faults costs the time to target:
//! per seed (`HUGE_E2E_STORM_SEEDS`, default `0,1,2,3`), Four Rooms with MLP(256, 256) for
//! 40,000 env steps undisturbed, then again under 20 faults one every 0.75 s (16 `kill -9` and
//! 4 SIGSTOP of random actors, from the 20th episode, with restart policies loose enough for
//! it); it prints the env steps and labels to the target of both (the paper's evaluation's
//! first success >= 0.9; these small networks often miss the robust one), their ratios and the
//! median ratio.
//!
//! Under `cargo test --all-targets` (the test run, CI) it runs one quick row (four rooms, small
//! networks, 1 s of warm-up and 1 s of measurement) and checks that it measured env steps;
//! under a plain `./huge bench` (no `HUGE_E2E=1`) it only says how to run it.

mod common;
#[path = "../tests/common/storm.rs"]
mod storm;

use huge_runtime::status::{process_memory, read_actor_statuses};
use huge_runtime::{ActorStatus, RunDir};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const HUGE: &str = env!("CARGO_BIN_EXE_huge");

/// The shipped benchmarks, `configs/<name>.toml`.
const ALL_BENCHMARKS: [&str; 6] = [
    "four_rooms",
    "maze",
    "pusher",
    "block_stacking",
    "bandu",
    "kitchen",
];

fn config(name: &str) -> String {
    format!("{}/configs/{name}.toml", env!("CARGO_MANIFEST_DIR"))
}

/// The small settings of tests/pipeline.rs (networks MLP(64, 64), shorter selector rounds),
/// without its easy goal: the rates are those of the real task.
const SMALL: &[&str] = &[
    "learner.hidden=[64, 64]",
    "selector.hidden=[64, 64]",
    "selector.steps_per_round=50",
];

/// Every rate run: no stop at success, a budget it never reaches, a quick heartbeat.
const RATE_RUN: &[&str] = &[
    "run.stop_on_success=false",
    "run.timesteps=1000000000",
    "pipeline.heartbeat_s=0.5",
];

struct Setting {
    name: &'static str,
    config: &'static str,
    overrides: &'static [&'static str],
    workers: usize,
}

const SETTINGS: &[Setting] = &[
    Setting {
        name: "four_rooms, MLP(64,64)",
        config: "four_rooms",
        overrides: SMALL,
        workers: 1,
    },
    Setting {
        name: "four_rooms, MLP(64,64)",
        config: "four_rooms",
        overrides: SMALL,
        workers: 2,
    },
    Setting {
        name: "four_rooms, paper nets",
        config: "four_rooms",
        overrides: &[],
        workers: 1,
    },
    Setting {
        name: "four_rooms, paper nets",
        config: "four_rooms",
        overrides: &[],
        workers: 2,
    },
    // The physics benchmarks: pusher (rapier2d, 150-step episodes), kitchen and Bandu (rapier3d).
    Setting {
        name: "pusher, paper nets",
        config: "pusher",
        overrides: &[],
        workers: 1,
    },
    Setting {
        name: "kitchen, paper nets",
        config: "kitchen",
        overrides: &[],
        workers: 1,
    },
    Setting {
        name: "bandu, paper nets",
        config: "bandu",
        overrides: &[],
        workers: 1,
    },
];

fn start(config: &str, dir: &Path, overrides: &[String], lockstep: bool) -> Child {
    let mut cmd = Command::new(HUGE);
    cmd.arg("run")
        .arg(config)
        .args(["--seed", "0", "--run-dir"]);
    cmd.arg(dir);
    if lockstep {
        cmd.arg("--lockstep");
    }
    for o in overrides {
        cmd.args(["--set", o]);
    }
    cmd.stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting the huge binary")
}

/// Asks the supervisor to stop (SIGINT, as Ctrl-C) and waits; kills it after `grace`.
fn stop(mut child: Child, grace: Duration) {
    // SAFETY: kill(2) on the child this bench started.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline {
        if child.try_wait().ok().flatten().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    eprintln!("e2e: the run did not stop within {grace:?}; killing it");
    let _ = child.kill();
    let _ = child.wait();
}

/// Bytes of the run's files in /dev/shm: (apparent size, allocated blocks).
fn shm_bytes(dir: &Path) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    let Ok(id) = std::fs::read_to_string(dir.join("control/run_id")) else {
        return (0, 0);
    };
    let Ok(run) = huge_ipc::RunId::new(id.trim()) else {
        return (0, 0);
    };
    huge_ipc::leftover_files(&run)
        .iter()
        .filter(|p| p.starts_with("/dev/shm"))
        .filter_map(|p| std::fs::metadata(p).ok())
        .fold((0, 0), |(len, blocks), m| {
            (len + m.len(), blocks + m.blocks() * 512)
        })
}

/// A number of a status by its name in the file (0 when absent or null).
fn counter(s: &ActorStatus, key: &str) -> u64 {
    serde_json::to_value(s).unwrap()[key].as_u64().unwrap_or(0)
}

fn mib(bytes: f64) -> String {
    format!("{:.0}", bytes / (1024.0 * 1024.0))
}

/// One rate run: prints its row of the table and returns the env steps/s it measured (None:
/// the run never got going).
fn rate_run(
    index: usize,
    setting: &Setting,
    root: &Path,
    warmup: Duration,
    measure: Duration,
) -> Option<f64> {
    // One directory per run: a reused one would hold the last run's status files.
    let dir = root.join(format!("{index}-{}-{}w", setting.config, setting.workers));
    let mut overrides: Vec<String> = setting
        .overrides
        .iter()
        .chain(RATE_RUN)
        .map(|s| s.to_string())
        .collect();
    overrides.push(format!("pipeline.rollout_workers={}", setting.workers));
    let child = start(&config(setting.config), &dir, &overrides, false);
    let supervisor_pid = child.id();
    // Every actor up and the first episodes in: 4 actors + the workers (synthetic labeller).
    let actors = 3 + setting.workers;
    let up = Instant::now();
    loop {
        let s = read_actor_statuses(&RunDir::at(&dir));
        let stepping = s
            .iter()
            .filter(|(n, st)| n.starts_with("rollout") && counter(st, "env_steps") > 0)
            .count();
        if s.len() >= actors && stepping == setting.workers {
            break;
        }
        if up.elapsed() > Duration::from_secs(120) {
            eprintln!(
                "e2e: {} never got going; see {}/logs",
                setting.name,
                dir.display()
            );
            stop(child, Duration::from_secs(30));
            return None;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(warmup);
    let before = read_actor_statuses(&RunDir::at(&dir));
    let t0 = Instant::now();
    let mut max_lag = 0.0f64;
    let mut shm = (0, 0);
    let mut supervisor_hwm = 0;
    while t0.elapsed() < measure {
        std::thread::sleep(Duration::from_millis(500));
        let now = read_actor_statuses(&RunDir::at(&dir));
        if let Some(lag) = now
            .get("learner")
            .and_then(|s| s.learner().map(|l| l.policy_lag))
        {
            max_lag = max_lag.max(lag as f64);
        }
        let (len, blocks) = shm_bytes(&dir);
        shm = (shm.0.max(len), shm.1.max(blocks));
        if let Some(memory) = process_memory(supervisor_pid) {
            supervisor_hwm = supervisor_hwm.max(memory.peak_bytes);
        }
    }
    let after = read_actor_statuses(&RunDir::at(&dir));
    let dt = |name: &str| {
        let (a, b) = (before.get(name)?, after.get(name)?);
        Some((a, b, b.header.heartbeat_unix - a.header.heartbeat_unix))
    };
    let rate_of = |name: &str, key: &str| {
        dt(name).map_or(0.0, |(a, b, dt)| {
            (counter(b, key) - counter(a, key)) as f64 / dt.max(1e-9)
        })
    };
    let steps: f64 = (0..setting.workers)
        .map(|i| rate_of(&format!("rollout-{i}"), "env_steps"))
        .sum();
    let updates = rate_of("learner", "updates");
    let labels = rate_of("selector", "labels");
    let mean_lag = dt("learner").map_or(f64::NAN, |(a, b, _)| {
        let n = counter(b, "policy_lag_trajectories") - counter(a, "policy_lag_trajectories");
        (counter(b, "policy_lag_sum") - counter(a, "policy_lag_sum")) as f64 / n.max(1) as f64
    });
    let mut memory: BTreeMap<String, f64> = after
        .iter()
        .filter_map(|(n, s)| Some((n.clone(), s.header.memory?.peak_bytes as f64)))
        .collect();
    memory.insert("supervisor".into(), supervisor_hwm as f64);
    let total: f64 = memory.values().sum();
    stop(child, Duration::from_secs(60));
    println!(
        "| {} | {} | {:.0} | {:.1} | {:.2} | {:.0} (max {:.0}) | {} | {} | {} / {} |",
        setting.name,
        setting.workers,
        steps,
        updates,
        labels,
        mean_lag,
        max_lag,
        memory
            .iter()
            .map(|(n, b)| format!("{n} {}", mib(*b)))
            .collect::<Vec<_>>()
            .join(", "),
        mib(total),
        mib(shm.0 as f64),
        mib(shm.1 as f64),
    );
    Some(steps)
}

/// Wall time to success of one run of `configs/<benchmark>.toml`, from its summary.json; a run
/// still unsolved at `timeout` is stopped as Ctrl-C would and reported as it stood.
fn solve_run(
    root: &Path,
    benchmark: &str,
    lockstep: bool,
    sets: &[String],
    timeout: Duration,
) -> String {
    let driver = if lockstep { "lockstep" } else { "mp" };
    let dir = root.join(format!("solve-{benchmark}-{driver}"));
    let started = Instant::now();
    let mut child = start(&config(benchmark), &dir, sets, lockstep);
    let stopped_by_bench = loop {
        if let Some(status) = child.try_wait().ok().flatten() {
            break format!("{status}");
        }
        if started.elapsed() > timeout {
            stop(child, Duration::from_secs(60));
            break format!(
                "stopped by the bench at its {} s timeout",
                timeout.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    let wall = started.elapsed().as_secs_f64();
    let summary: serde_json::Value = std::fs::read(dir.join("summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_default();
    let to = &summary["solved"];
    if to.is_object() {
        format!(
            "solved: {:.0} s to success by the run's clock ({} env steps, {} episodes, \
             {} labels); process wall {wall:.0} s ({stopped_by_bench})",
            to["wall_s"].as_f64().unwrap_or(f64::NAN),
            to["timesteps"],
            to["episodes"],
            to["labels"]
        )
    } else if summary.is_object() {
        format!(
            "not solved; at the end {} env steps, {} episodes, {} labels, robust success {}, \
             paper evaluation's success {} at distance {}; process wall {wall:.0} s \
             ({stopped_by_bench})",
            summary["timesteps"],
            summary["episodes"],
            summary["labels"],
            summary["final_robust_success"],
            summary["final_eval_success"],
            summary["final_eval_distance"]
        )
    } else {
        format!("not solved and no summary.json; process wall {wall:.0} s ({stopped_by_bench})")
    }
}

/// One arm of the grid bench: runs `seeds.len()` cells, at most `jobs` at once, each `huge run`
/// as the experiment runner starts it; returns the wall seconds of the whole grid and each
/// cell's env steps as its summary.json reports them (None: no summary).
fn grid_round(
    root: &Path,
    lockstep: bool,
    jobs: usize,
    seeds: &[u64],
    sets: &[String],
) -> (f64, Vec<Option<u64>>) {
    let arm = if lockstep {
        "lockstep"
    } else {
        "multi-process"
    };
    let dir = |seed: u64| root.join(format!("{arm}-s{seed}"));
    let started = Instant::now();
    let mut queue = seeds.iter().copied();
    let mut running: Vec<Child> = Vec::new();
    loop {
        running.retain_mut(|c| c.try_wait().ok().flatten().is_none());
        while running.len() < jobs {
            let Some(seed) = queue.next() else { break };
            let mut cmd = Command::new(HUGE);
            cmd.arg("run")
                .arg(config("four_rooms"))
                .args(["--seed", &seed.to_string(), "--run-dir"])
                .arg(dir(seed));
            if lockstep {
                cmd.arg("--lockstep");
            }
            for o in sets {
                cmd.args(["--set", o]);
            }
            running.push(
                cmd.stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .expect("starting the huge binary"),
            );
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let wall = started.elapsed().as_secs_f64();
    let steps = seeds
        .iter()
        .map(|&seed| {
            let summary: serde_json::Value =
                serde_json::from_slice(&std::fs::read(dir(seed).join("summary.json")).ok()?)
                    .ok()?;
            summary["timesteps"].as_u64()
        })
        .collect();
    (wall, steps)
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

/// `--grid`: cells per hour of a fixed Four Rooms grid, lockstep two at a time against
/// multi-process one at a time, alternated.
fn grid_bench(root: &Path) {
    let var = |name: &str, default: u64| {
        std::env::var(name)
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
    };
    let steps = var("HUGE_E2E_GRID_STEPS", 3_000);
    let rounds = var("HUGE_E2E_GRID_ROUNDS", 2).max(1);
    let seeds = [0, 1, 2, 3];
    let sets = vec![
        format!("run.timesteps={steps}"),
        "run.stop_on_success=false".to_owned(),
    ];
    println!(
        "grid throughput: Four Rooms as shipped, seeds {seeds:?}, {steps} env steps a cell, \
         no stop at success; {rounds} rounds, the arms alternated"
    );
    println!("| round | arm | cells at once | wall s | cells per hour | env steps per cell |");
    println!("|---|---|---|---|---|---|");
    let mut walls: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for round in 0..rounds {
        // Alternate which arm goes first, so that a drift of the machine's load hits both.
        let order = if round % 2 == 0 {
            [true, false]
        } else {
            [false, true]
        };
        for lockstep in order {
            let jobs = if lockstep { 2 } else { 1 };
            let dir = root.join(format!("grid-{round}"));
            let (wall, cell_steps) = grid_round(&dir, lockstep, jobs, &seeds, &sets);
            let arm = if lockstep {
                "lockstep"
            } else {
                "multi-process"
            };
            println!(
                "| {round} | {arm} | {jobs} | {wall:.0} | {:.1} | {} |",
                seeds.len() as f64 * 3600.0 / wall,
                cell_steps
                    .iter()
                    .map(|s| s.map_or("no summary".to_owned(), |s| s.to_string()))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            walls[usize::from(!lockstep)].push(wall);
        }
    }
    let lockstep = median(&mut walls[0]);
    let pipeline = median(&mut walls[1]);
    println!(
        "median wall: lockstep {lockstep:.0} s ({:.1} cells/h), multi-process {pipeline:.0} s \
         ({:.1} cells/h); ratio {:.2}x cells per hour",
        seeds.len() as f64 * 3600.0 / lockstep,
        seeds.len() as f64 * 3600.0 / pipeline,
        lockstep / pipeline
    );
}

/// Runs one seed to the target or its budget, under `faults` faults when `faults > 0`; returns
/// `(env steps, labels)` to the paper's evaluation's first success (None: not reached) and the
/// restarts counted.
fn storm_run(dir: &Path, seed: u64, sets: &[String], faults: usize) -> (Option<(u64, u64)>, u64) {
    let mut cmd = Command::new(HUGE);
    cmd.arg("run")
        .arg(config("four_rooms"))
        .args(["--seed", &seed.to_string(), "--run-dir"])
        .arg(dir);
    for o in sets {
        cmd.args(["--set", o]);
    }
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting the huge binary");
    let run = RunDir::at(dir);
    if faults > 0 {
        let started = Instant::now();
        while started.elapsed() < Duration::from_secs(120) {
            let s = read_actor_statuses(&run);
            let ready = storm::VICTIMS.iter().all(|v| s.contains_key(*v))
                && s.get("rollout-0")
                    .is_some_and(|r| counter(r, "episodes") >= 20);
            if ready || child.try_wait().ok().flatten().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        storm::strike(
            faults,
            |victim| read_actor_statuses(&run).get(victim).map(|s| s.header.pid),
            || child.try_wait().ok().flatten().is_none(),
        );
    }
    let _ = child.wait();
    let summary: serde_json::Value = std::fs::read(dir.join("summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_default();
    let target = &summary["paper_success"];
    let to = target["timesteps"].as_u64().zip(target["labels"].as_u64());
    let restarts = read_actor_statuses(&run)
        .values()
        .map(|s| s.header.incarnation)
        .sum();
    (to, restarts)
}

/// `--storm`: env steps and labels to the target under 20 faults against the same seed
/// undisturbed.
fn storm_bench(root: &Path) {
    let seeds: Vec<u64> = std::env::var("HUGE_E2E_STORM_SEEDS")
        .unwrap_or_else(|_| "0,1,2,3".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let sets: Vec<String> = [
        "learner.hidden=[256, 256]",
        "selector.hidden=[256, 256]",
        // It stops at the robust success; the target read is the paper's evaluation's.
        "run.stop_on_success=true",
        "run.timesteps=40000",
    ]
    .iter()
    .chain(storm::POLICIES)
    .map(|s| s.to_string())
    .collect();
    println!(
        "storm: Four Rooms, MLP(256, 256), 40,000 env steps (or to robust success); target: \
         the paper's evaluation's first success >= 0.9; 20 faults one every 0.75 s from \
         episode 20; seeds {seeds:?}"
    );
    println!("| seed | undisturbed: env steps, labels to target | storm: env steps, labels to target | restarts | ratio env steps | ratio labels |");
    println!("|---|---|---|---|---|---|");
    let show = |t: Option<(u64, u64)>| t.map_or("not reached".into(), |(s, l)| format!("{s}, {l}"));
    let (mut steps_ratios, mut label_ratios) = (Vec::new(), Vec::new());
    for &seed in &seeds {
        let (quiet, _) = storm_run(&root.join(format!("quiet-s{seed}")), seed, &sets, 0);
        let (storm, restarts) = storm_run(&root.join(format!("storm-s{seed}")), seed, &sets, 20);
        let ratio = |f: fn((u64, u64)) -> u64| match (quiet, storm) {
            (Some(q), Some(s)) => Some(f(s) as f64 / f(q).max(1) as f64),
            _ => None,
        };
        let (rs, rl) = (ratio(|t| t.0), ratio(|t| t.1));
        steps_ratios.extend(rs);
        label_ratios.extend(rl);
        let fmt = |r: Option<f64>| r.map_or("-".into(), |r| format!("{r:.2}x"));
        println!(
            "| {seed} | {} | {} | {restarts} | {} | {} |",
            show(quiet),
            show(storm),
            fmt(rs),
            fmt(rl)
        );
    }
    println!(
        "median ratio over the {} seeds that reached it both ways: env steps {:.2}x, labels {:.2}x",
        steps_ratios.len(),
        median(&mut steps_ratios),
        median(&mut label_ratios)
    );
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find_map(|l| l.strip_prefix("model name"))
                .map(|l| l.trim_start_matches([' ', '\t', ':']).to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    format!("{cores} cores, {cpu}; load average {}", load.trim())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if !common::measuring() {
        // Test mode (`cargo test --all-targets`, CI): one short row, so that the bench cannot
        // rot: the smallest setting, 1 s of warm-up, 1 s of measurement, and one grid cell per arm.
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("target/e2e")
            .join(format!("quick-{}", std::process::id()));
        let steps = rate_run(
            0,
            &SETTINGS[0],
            &root,
            Duration::from_secs(1),
            Duration::from_secs(1),
        );
        assert!(
            steps.is_some_and(|s| s > 0.0),
            "e2e quick mode: no env steps measured ({steps:?}); see {}",
            root.display()
        );
        // And the grid bench's arms, one small cell each.
        let sets: Vec<String> = SMALL
            .iter()
            .map(|s| s.to_string())
            .chain([
                "run.timesteps=300".into(),
                "run.stop_on_success=false".into(),
            ])
            .collect();
        for (lockstep, jobs) in [(true, 2), (false, 1)] {
            let (wall, steps) = grid_round(&root, lockstep, jobs, &[0], &sets);
            assert!(
                steps[0].is_some_and(|s| s >= 300),
                "e2e quick mode: the grid cell (lockstep {lockstep}) did not run its budget \
                 ({steps:?} env steps in {wall:.0} s); see {}",
                root.display()
            );
        }
        let _ = std::fs::remove_dir_all(&root);
        println!("e2e quick mode ok; the full bench: ./huge bench --e2e");
        return;
    }
    if std::env::var("HUGE_E2E").as_deref() != Ok("1") {
        println!("e2e: skipped (it runs the whole pipeline for minutes): ./huge bench --e2e");
        return;
    }
    let seconds: f64 = std::env::var("HUGE_E2E_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20.0);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("target/e2e")
        .join(format!("{}", std::process::id()));
    println!("e2e on {}", machine());
    if args.iter().any(|a| a == "--storm") {
        storm_bench(&root);
        println!("e2e done on {}", machine());
        return;
    }
    if args.iter().any(|a| a == "--grid") {
        grid_bench(&root);
        println!("e2e done on {}", machine());
        return;
    }
    if args.iter().any(|a| a == "--solve") {
        let sets: Vec<String> = args
            .windows(2)
            .filter(|w| w[0] == "--set")
            .map(|w| w[1].clone())
            .collect();
        let timeout = Duration::from_secs(
            std::env::var("HUGE_E2E_SOLVE_TIMEOUT_S")
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(1800),
        );
        // `--benchmark NAME` (repeatable; `all`: the six): which configs/NAME.toml to solve.
        let mut benchmarks: Vec<String> = args
            .windows(2)
            .filter(|w| w[0] == "--benchmark")
            .map(|w| w[1].clone())
            .collect();
        if benchmarks.is_empty() {
            benchmarks.push("four_rooms".into());
        }
        if benchmarks.iter().any(|b| b == "all") {
            benchmarks = ALL_BENCHMARKS.iter().map(|b| b.to_string()).collect();
        }
        if let Some(unknown) = benchmarks.iter().find(|b| !Path::new(&config(b)).is_file()) {
            eprintln!(
                "e2e --solve: no benchmark `{unknown}` (no {}); the shipped ones: {}, or all",
                config(unknown),
                ALL_BENCHMARKS.join(", ")
            );
            std::process::exit(2);
        }
        // `--only multi-process` or `--only lockstep`: one of the two (the paper networks take
        // long in lockstep).
        let only = args
            .windows(2)
            .find(|w| w[0] == "--only")
            .map(|w| w[1].clone());
        for benchmark in &benchmarks {
            println!(
                "{benchmark} to success, --set {sets:?}, at most {} s a run:",
                timeout.as_secs()
            );
            for lockstep in [false, true] {
                let what = if lockstep {
                    "lockstep"
                } else {
                    "multi-process"
                };
                if only.as_deref().is_some_and(|o| o != what) {
                    continue;
                }
                let result = solve_run(&root, benchmark, lockstep, &sets, timeout);
                println!("  {what}: {result}");
            }
        }
        println!("e2e done on {}", machine());
        return;
    }
    println!(
        "rates over {seconds} s after 5 s of warm-up; memory = peak resident (VmHWM) per \
         process, MiB"
    );
    println!(
        "| setting | rollout workers | env steps/s | policy updates/s | labels/s | policy lag in \
         updates, mean (max) | peak RSS per process (MiB) | sum of peaks (MiB) | /dev/shm MiB (apparent / \
         allocated) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    // HUGE_E2E_FILTER=kitchen runs only the settings whose name contains it.
    let filter = std::env::var("HUGE_E2E_FILTER").unwrap_or_default();
    for (index, setting) in SETTINGS.iter().enumerate() {
        if !setting.name.contains(filter.as_str()) {
            continue;
        }
        rate_run(
            index,
            setting,
            &root,
            Duration::from_secs(5),
            Duration::from_secs_f64(seconds),
        );
    }
    println!("e2e done on {}", machine());
}
