//! `huge selector-accuracy`: how well the goal selector orders two states by their distance to
//! the goal, against how many comparisons it was trained on and how close the two states are
//! (Appendix E.19). Four Rooms: comparisons of states drawn uniformly over the free space,
//! answered by the oracle; each test pair is two such states less than `d` apart.

use anyhow::{bail, Context, Result};
use huge_config::{EnvConfig, RunConfig};
use huge_envs::four_rooms::FourRooms;
use huge_learn::net::NetConfig;
use huge_learn::selector::{Comparison, GoalSelector, SelectorSettings, SelectorTrainer};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub struct Options {
    /// Comparisons the selector is trained on, one selector per count.
    pub queries: Vec<usize>,
    pub seeds: Vec<u64>,
    /// Adam steps of training (minibatches of `selector.batch_size`).
    pub steps: usize,
    /// Largest distance between the two states of a test pair.
    pub distances: Vec<f32>,
    /// Test pairs per distance.
    pub test_pairs: usize,
}

/// One selector's accuracy at one distance.
pub struct Point {
    pub seed: u64,
    pub queries: usize,
    pub distance: f32,
    pub accuracy: f64,
}

pub struct Written {
    pub csv: PathBuf,
    pub markdown: PathBuf,
    pub png: PathBuf,
}

/// A state drawn uniformly over the free space (the arena less walls and their margins).
fn free_state(env: &mut FourRooms, rng: &mut impl Rng) -> [f32; 2] {
    let half = env.params().arena_half_size;
    loop {
        let p = [rng.gen_range(-half..half), rng.gen_range(-half..half)];
        env.set_position(p);
        // set_position pushes a point out of walls: only points it leaves alone are free.
        if env.position() == p {
            return p;
        }
    }
}

/// A free state less than `d` from `a` (uniform over the disc, free points only).
fn free_state_near(env: &mut FourRooms, a: [f32; 2], d: f32, rng: &mut impl Rng) -> [f32; 2] {
    loop {
        let (r, angle) = (
            d * rng.gen::<f32>().sqrt(),
            rng.gen_range(0.0..std::f32::consts::TAU),
        );
        let p = [a[0] + r * angle.cos(), a[1] + r * angle.sin()];
        env.set_position(p);
        if env.position() == p && r > 0.0 {
            return p;
        }
    }
}

pub fn measure(config: &RunConfig, options: &Options) -> Result<Vec<Point>> {
    let EnvConfig::FourRooms(params) = &config.env else {
        bail!(
            "selector accuracy is measured on four_rooms (its free space is drawn from); this \
             config is {}",
            config.env.name()
        );
    };
    if options.queries.is_empty() || options.seeds.is_empty() || options.distances.is_empty() {
        bail!("--queries, --seeds and --distances each need at least one value");
    }
    if let Some(d) = options
        .distances
        .iter()
        .find(|d| !(d.is_finite() && **d > 0.0))
    {
        bail!("--distances: {d} is not a positive distance");
    }
    let mut env = FourRooms::new(params.clone()).map_err(anyhow::Error::msg)?;
    let goal = params.goal;
    let s = &config.selector;
    let mut points = Vec::new();
    for &seed in &options.seeds {
        for &queries in &options.queries {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ ((queries as u64) << 32));
            let guard = huge_learn::init_torch(seed, config.runtime.torch_threads);
            let selector = GoalSelector::new(
                2,
                2,
                &NetConfig {
                    hidden: s.hidden.clone(),
                    fourier: s.fourier,
                },
            );
            drop(guard);
            let settings = SelectorSettings {
                learning_rate: s.learning_rate,
                batch_size: s.batch_size,
                steps_per_round: options.steps,
                max_grad_norm: s.max_grad_norm,
                capacity: queries,
                validation_fraction: 0.0,
            };
            let mut trainer = SelectorTrainer::new(selector, settings)?;
            for _ in 0..queries {
                let (left, right) = (
                    free_state(&mut env, &mut rng),
                    free_state(&mut env, &mut rng),
                );
                let left_closer = env.chain_distance(left, goal) < env.chain_distance(right, goal);
                let comparison = Comparison {
                    left: left.to_vec(),
                    right: right.to_vec(),
                    goal: goal.to_vec(),
                    left_closer,
                };
                trainer.add(comparison, &mut rng);
            }
            trainer.train_round(&mut rng);
            let selector = &mut trainer.selector;
            let (mut states, mut scores) = (Vec::new(), Vec::new());
            for &d in &options.distances {
                states.clear();
                let mut closer_first = Vec::with_capacity(options.test_pairs);
                while closer_first.len() < options.test_pairs {
                    let a = free_state(&mut env, &mut rng);
                    let b = free_state_near(&mut env, a, d, &mut rng);
                    let (da, db) = (env.chain_distance(a, goal), env.chain_distance(b, goal));
                    if da == db {
                        continue;
                    }
                    states.extend_from_slice(&a);
                    states.extend_from_slice(&b);
                    closer_first.push(da < db);
                }
                selector.score_into(&states, &goal, &mut scores);
                let right = scores
                    .chunks(2)
                    .zip(&closer_first)
                    .filter(|(s, &a_closer)| (s[0] > s[1]) == a_closer)
                    .count();
                points.push(Point {
                    seed,
                    queries,
                    distance: d,
                    accuracy: right as f64 / options.test_pairs as f64,
                });
            }
            eprintln!("seed {seed}, {queries} queries: done");
        }
    }
    Ok(points)
}

/// Mean and sample std of the seeds' accuracies at (queries, distance).
fn summary(points: &[Point], queries: usize, distance: f32) -> (f64, f64) {
    let values: Vec<f64> = points
        .iter()
        .filter(|p| p.queries == queries && p.distance == distance)
        .map(|p| p.accuracy)
        .collect();
    huge_report::mean_std(&values)
}

pub fn write(
    config_path: &Path,
    points: &[Point],
    options: &Options,
    out: &Path,
) -> Result<Written> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut csv = String::from("seed,queries,distance,accuracy\n");
    for p in points {
        writeln!(
            csv,
            "{},{},{},{:.4}",
            p.seed, p.queries, p.distance, p.accuracy
        )?;
    }
    let csv_path = out.join("selector-accuracy.csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;

    let mut md = format!(
        "# Goal-selector accuracy (Appendix E.19)\n\nFrom `{}`: the goal selector trained by {} \
         Adam steps on N comparisons of states drawn uniformly over Four Rooms' free space, \
         answered by the oracle; accuracy on {} pairs of free states less than d apart (mean \
         +- std over seeds {:?}).\n\n| comparisons |",
        config_path.display(),
        options.steps,
        options.test_pairs,
        options.seeds
    );
    for d in &options.distances {
        write!(md, " d < {d} |")?;
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(options.distances.len()));
    md.push('\n');
    for &q in &options.queries {
        write!(md, "| {q} |")?;
        for &d in &options.distances {
            let (mean, std) = summary(points, q, d);
            write!(md, " {mean:.3} +- {std:.3} |")?;
        }
        md.push('\n');
    }
    let md_path = out.join("selector-accuracy.md");
    std::fs::write(&md_path, md).with_context(|| format!("writing {}", md_path.display()))?;

    let png = out.join("selector-accuracy.png");
    plot(points, options, &png)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("drawing {}", png.display()))?;
    Ok(Written {
        csv: csv_path,
        markdown: md_path,
        png,
    })
}

/// Accuracy against comparisons (log axis), one line per distance, +- one std as a band.
fn plot(
    points: &[Point],
    options: &Options,
    path: &Path,
) -> std::result::Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let text = huge_report::fonts_available();
    let (lo, hi) = (
        *options.queries.iter().min().expect("checked") as f64,
        *options.queries.iter().max().expect("checked") as f64,
    );
    let mut builder = ChartBuilder::on(&root);
    builder.margin(15);
    if text {
        builder
            .caption(
                "Goal-selector accuracy, Four Rooms",
                (huge_report::FONT, 20),
            )
            .x_label_area_size(40)
            .y_label_area_size(50);
    }
    let mut chart = builder.build_cartesian_2d((lo * 0.8..hi * 1.25).log_scale(), 0.4f64..1.0)?;
    if text {
        chart
            .configure_mesh()
            .x_desc("comparisons trained on")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_desc("accuracy")
            .label_style((huge_report::FONT, 14))
            .draw()?;
    }
    let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    for (i, &d) in options.distances.iter().enumerate() {
        let colour = colours[i % colours.len()];
        let line: Vec<(f64, f64, f64)> = options
            .queries
            .iter()
            .map(|&q| {
                let (mean, std) = summary(points, q, d);
                (q as f64, mean, std)
            })
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(
            line.iter()
                .map(|&(q, m, s)| (q, (m + s).min(1.0)))
                .chain(line.iter().rev().map(|&(q, m, s)| (q, (m - s).max(0.4))))
                .collect::<Vec<_>>(),
            colour.mix(0.15),
        )))?;
        let series = chart.draw_series(LineSeries::new(
            line.iter().map(|&(q, m, _)| (q, m)),
            colour.stroke_width(2),
        ))?;
        if text {
            series
                .label(format!("d < {d}"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
        }
    }
    if text {
        chart
            .configure_series_labels()
            .label_font((huge_report::FONT, 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()?;
    }
    root.present()?;
    Ok(())
}
