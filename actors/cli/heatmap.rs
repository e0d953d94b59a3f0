//! `huge heatmap RUN_DIR --out DIR`: the goal selector's scores f(s, g) over Four Rooms, next
//! to the oracle's distance to the goal, as two 64x64 pictures (Appendix E.20): where the run's
//! saved selector (`checkpoints/selector.safetensors`) would send exploration, and where it
//! should. The walls are drawn over both. A lockstep run that kept its selector's history
//! (`runtime.selector_history_every_episodes`) also gets one map per kept point, to watch the
//! selector learn over the run.

use anyhow::{bail, Context, Result};
use huge_config::EnvConfig;
use huge_envs::{Rgb64, RENDER_SIZE};
use huge_learn::net::NetConfig;
use huge_learn::selector::GoalSelector;
use huge_runtime::RunDir;
use std::path::{Path, PathBuf};

/// The two pictures written, and the range of each map.
#[derive(Clone, Debug)]
pub struct Heatmaps {
    pub selector_png: PathBuf,
    pub oracle_png: PathBuf,
    /// The selector's lowest and highest score over the arena.
    pub score_range: (f32, f32),
    /// How often the selector orders two free pixels as the oracle does (higher score, smaller
    /// distance): one pair per free pixel, paired by a fixed stride through them.
    pub agreement: f64,
    /// The selector's history, by episode: `selector-e<episodes>.png` and its agreement.
    pub series: Vec<(u64, PathBuf, f64)>,
}

pub fn write_heatmaps(run_dir: &Path, out: &Path, scale: u32) -> Result<Heatmaps> {
    let run = RunDir::at(run_dir);
    let config = run.read_config(&[])?;
    let EnvConfig::FourRooms(params) = &config.env else {
        bail!(
            "{}: heatmaps are drawn for four_rooms, whose states are points of its picture; this \
             run is {}",
            run_dir.display(),
            config.env.name()
        );
    };
    let checkpoint = run.checkpoint("selector");
    if !checkpoint.exists() {
        bail!(
            "{}: no selector saved (a HUGE run saves one)",
            checkpoint.display()
        );
    }
    let env = config.env.build();
    let spec = env.spec().clone();
    let guard = huge_learn::init_torch(0, config.runtime.torch_threads);
    let mut selector = GoalSelector::new(
        spec.obs_dim,
        spec.goal_dim(),
        &NetConfig {
            hidden: config.selector.hidden.clone(),
            fourier: config.selector.fourier,
        },
    );
    drop(guard);
    // The pixel centres as states, row by row from the top (+y) as the render draws them.
    let half = params.arena_half_size;
    let n = RENDER_SIZE;
    let mut states = Vec::with_capacity(2 * n * n);
    for row in 0..n {
        for col in 0..n {
            let x = -half + (col as f32 + 0.5) / n as f32 * 2.0 * half;
            let y = half - (row as f32 + 0.5) / n as f32 * 2.0 * half;
            states.extend_from_slice(&[x, y]);
        }
    }
    let goal = env.final_goal().to_vec();
    let mut scores_of = |checkpoint: &Path| -> Result<Vec<f32>> {
        huge_learn::weights::load_checkpoint(&mut selector.vs, checkpoint)?;
        let mut scores = Vec::new();
        selector.score_into(&states, &goal, &mut scores);
        Ok(scores)
    };
    let scores = scores_of(&checkpoint)?;
    let distances: Vec<f32> = states
        .chunks(2)
        .map(|s| env.oracle_distance(s, &goal))
        .collect();
    // Walls, from the env's own picture of its start.
    let mut walls = Rgb64::new();
    env.render(&params.start, None, &mut walls);
    let is_wall = |p: usize| walls.0[3 * p..3 * p + 3] == huge_envs::four_rooms::WALL_RGB;
    let range = |v: &[f32]| {
        v.iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &x| {
                (lo.min(x), hi.max(x))
            })
    };
    let paint = |values: &[f32], higher_is_closer: bool| {
        let (lo, hi) = range(values);
        let mut image = Rgb64::new();
        for (p, &v) in values.iter().enumerate() {
            let mut t = if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
            if !higher_is_closer {
                t = 1.0 - t;
            }
            // Dark blue (far) to yellow (close).
            let rgb = if is_wall(p) {
                huge_envs::four_rooms::WALL_RGB
            } else {
                [
                    (30.0 + 225.0 * t) as u8,
                    (30.0 + 200.0 * t) as u8,
                    (120.0 * (1.0 - t) + 20.0) as u8,
                ]
            };
            image.0[3 * p..3 * p + 3].copy_from_slice(&rgb);
        }
        image
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let selector_png = out.join("selector.png");
    let oracle_png = out.join("oracle.png");
    paint(&scores, true)
        .write_png(&selector_png, scale)
        .with_context(|| format!("writing {}", selector_png.display()))?;
    paint(&distances, false)
        .write_png(&oracle_png, scale)
        .with_context(|| format!("writing {}", oracle_png.display()))?;
    let free: Vec<usize> = (0..n * n).filter(|&p| !is_wall(p)).collect();
    let agreement = |scores: &[f32]| {
        let (mut agree, mut pairs) = (0usize, 0usize);
        let m = free.len();
        for i in 0..m {
            let (a, b) = (free[i], free[(i * 7919 + 1) % m]);
            if distances[a] == distances[b] {
                continue;
            }
            pairs += 1;
            agree += ((scores[a] > scores[b]) == (distances[a] < distances[b])) as usize;
        }
        agree as f64 / pairs.max(1) as f64
    };
    let mut series = Vec::new();
    for (episodes, kept) in run.selector_history_kept() {
        let kept_scores = scores_of(&kept)?;
        let png = out.join(format!("selector-e{episodes:07}.png"));
        paint(&kept_scores, true)
            .write_png(&png, scale)
            .with_context(|| format!("writing {}", png.display()))?;
        series.push((episodes, png, agreement(&kept_scores)));
    }
    Ok(Heatmaps {
        selector_png,
        oracle_png,
        score_range: range(&scores),
        agreement: agreement(&scores),
        series,
    })
}
