//! `huge`: the command line. Thin by design: parsing and output here, the work in the crates.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use huge_config::RunConfig;
use huge_report::MetricsRow;
use huge_runtime::run_dir::default_run_name;
use huge_runtime::RunDir;
use huge_supervisor::record::Progress;
use huge_supervisor::run_lockstep;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Interrupts this close together are one (see the Ctrl-C handler of `huge run`).
const SAME_INTERRUPT: std::time::Duration = std::time::Duration::from_millis(500);

#[derive(Parser)]
#[command(
    name = "huge",
    version = concat!(env!("CARGO_PKG_VERSION"), ", code ", env!("HUGE_CODE_VERSION")),
    about = "HUGE: goal-reaching robots trained from cheap human comparisons"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train: HUGE (or a baseline) on the benchmark a config names.
    Run {
        /// A config file, e.g. configs/four_rooms.toml.
        config: PathBuf,
        /// Run all roles in one process, in the paper's order (deterministic for a seed).
        #[arg(long)]
        lockstep: bool,
        /// Seed of the run (default: the config's `seed`).
        #[arg(long)]
        seed: Option<u64>,
        /// Override a config key, e.g. --set run.algorithm=gcsl --set learner.hidden=[256,256].
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Where to write the run (default: runs/<env>-<algorithm>-s<seed>-<time>).
        #[arg(long)]
        run_dir: Option<PathBuf>,
    },
    /// Go on with a multi-process run that was stopped (Ctrl-C) or crashed, from where it was:
    /// its actors resume from their status files and checkpoints, metrics.csv is appended to.
    Resume {
        run_dir: PathBuf,
        /// Only `run.timesteps` (a larger budget) and `run.stop_on_success` may change.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
    /// Run a grid of runs (benchmarks x methods x seeds) from an experiment file, resumably.
    Experiment {
        /// An experiment file, e.g. configs/experiments/d10.toml.
        file: PathBuf,
        /// Where the cells and the results go (default: runs/experiments/<name>/ under the
        /// repository root).
        #[arg(long)]
        out: Option<PathBuf>,
        /// How many cells run at once (a multi-process cell, `lockstep = false`, runs alone).
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// List the cells, their commands and their estimated cost; run nothing.
        #[arg(long, conflicts_with_all = ["print_commands", "collect"])]
        dry_run: bool,
        /// Print one shell command per cell (for GNU parallel or a job array); run nothing.
        #[arg(long, conflicts_with = "collect")]
        print_commands: bool,
        /// Only read the cells' run directories and write the results.
        #[arg(long)]
        collect: bool,
    },
    /// Live actors of a multi-process run: rates, policy lag, queues, drops, restarts.
    Status {
        run_dir: PathBuf,
        /// Seconds between the two readings the rates come from.
        #[arg(long, default_value_t = 1.0)]
        interval: f64,
    },
    /// Attach a labeller to a running job; it answers until stopped (Ctrl-C) and can attach again.
    Label {
        /// The run directory of the job.
        #[arg(long = "run")]
        run_dir: PathBuf,
        /// A name for this labeller (several may attach at once).
        #[arg(long, default_value = "attached")]
        name: String,
        /// Stop after this many labels (default: until Ctrl-C or the run ends).
        #[arg(long)]
        max_labels: Option<u64>,
        /// Serve the labelling page to people instead of answering by the oracle.
        #[arg(long)]
        web: bool,
        /// With --web: the address to listen on (any address but loopback needs --token).
        #[arg(long, default_value = "127.0.0.1:8080", requires = "web")]
        bind: std::net::SocketAddr,
        /// With --web: the access token every request must carry (`?token=` in the URL).
        #[arg(long, requires = "web", env = "HUGE_LABEL_TOKEN")]
        token: Option<String>,
        /// With --web: annotators per question (more than 1 measures agreement).
        #[arg(long, default_value_t = 1, requires = "web")]
        overlap: usize,
        /// With --web: seconds an annotator has for each question (the page's countdown).
        #[arg(long, default_value_t = 30.0, requires = "web")]
        answer_s: f64,
        /// With --web: a host name browsers may use besides the labeller's own addresses
        /// (a public name behind a proxy: NAME, or NAME:PORT); repeatable.
        #[arg(long = "allow-host", value_name = "NAME", requires = "web")]
        allow_hosts: Vec<String>,
    },
    /// A scripted annotator: answers a web labeller's questions by the oracle through its HTTP
    /// interface, as a browser would (to test the web path and count labels without people).
    Annotate {
        /// The run directory of the job (its config gives the oracle).
        #[arg(long = "run")]
        run_dir: PathBuf,
        /// The web labeller's address, as `huge label --web` printed it.
        #[arg(long)]
        url: String,
        /// The annotator's name.
        #[arg(long, default_value = "scripted")]
        name: String,
        /// The access token, if the labeller has one.
        #[arg(long, env = "HUGE_LABEL_TOKEN")]
        token: Option<String>,
        /// Stop after this many answers (default: until the run or the labeller stops).
        #[arg(long)]
        max_labels: Option<u64>,
    },
    /// One actor of a multi-process run (started by the supervisor, not by hand).
    #[command(hide = true)]
    Actor {
        role: String,
        #[arg(long)]
        run_dir: PathBuf,
        #[arg(long, default_value_t = 0)]
        index: usize,
        /// The supervisor's pid: the actor exits when it dies.
        #[arg(long)]
        parent: u32,
    },
    /// Print a markdown table of finished runs (their summary.json files; a run stopped hard,
    /// without one, is summarised from its metrics.csv and config.toml).
    Report {
        /// Run directories.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
    },
    /// Render the benchmark a config names (start state and goal) to a PNG, to see a layout.
    Render {
        config: PathBuf,
        /// Output PNG file.
        #[arg(long, default_value = "render.png")]
        out: PathBuf,
        /// Pixels per render pixel (the render is 64x64).
        #[arg(long, default_value_t = 6)]
        scale: u32,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
    /// What exploration reached: the learner's saved replay buffer of a run (running or
    /// finished) read with the run's oracle: sub-tasks solved, commanded goals, goals reached.
    Inspect { run_dir: PathBuf },
    /// Evaluate a run's saved policy toward the task's goal: greedy, as the run's evaluations
    /// (default), or sampling some steps; as many episodes as asked.
    Eval {
        run_dir: PathBuf,
        /// Evaluate the policy of the latest evaluation whose robust success reached
        /// run.success_threshold (checkpoints/policy-solved.safetensors) instead of the
        /// learner's latest.
        #[arg(long)]
        solved: bool,
        /// With --solved: repeat exactly the evaluation that saved those weights (its seed,
        /// its episodes, both its parts) and print what it recorded beside what it gives now.
        #[arg(long, requires = "solved", conflicts_with_all = ["episodes", "greedy_prob", "seed", "drawn_starts", "frames", "overrides"])]
        replay: bool,
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Probability that a step acts greedily, else it samples the policy (the go phase's
        /// `rollout.greedy_prob`).
        #[arg(long, default_value_t = 1.0)]
        greedy_prob: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Start each episode where the run's robust evaluation does: drawn within
        /// eval.robust_start_noise of the task's start.
        #[arg(long)]
        drawn_starts: bool,
        /// Write the first episode's states as PNGs into this folder (step-000.png, ...), and its
        /// states, actions and distances as trajectory.csv.
        #[arg(long)]
        frames: Option<PathBuf>,
        /// With --frames: screen pixels per render pixel (the render is 64x64).
        #[arg(long, default_value_t = 4)]
        scale: u32,
        /// Override a key of the run's config for this evaluation, e.g. another goal:
        /// --set 'env.goal=[0.25, -0.2]' (what the networks' sizes depend on cannot change).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
    /// Write demonstrations by the benchmark's scripted demonstrator (for run.demos: BC,
    /// BC + HUGE), from the task's start unless --drawn-starts.
    Demos {
        config: PathBuf,
        /// Output file (the replay buffer's safetensors format); never overwritten.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 5)]
        episodes: usize,
        /// Start each from a start drawn within eval.robust_start_noise.
        #[arg(long)]
        drawn_starts: bool,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
    /// Four Rooms: the saved goal selector's scores over the arena beside the oracle's
    /// distance, as selector.png and oracle.png in --out (yellow: closer to the goal).
    Heatmap {
        run_dir: PathBuf,
        #[arg(long, default_value = "heatmap")]
        out: PathBuf,
        /// Screen pixels per map pixel (the maps are 64x64).
        #[arg(long, default_value_t = 4)]
        scale: u32,
    },
    /// Appendix E.19: the goal selector's accuracy at ordering two states less than d apart,
    /// against how many comparisons (uniform Four Rooms states, oracle answers) it learnt from.
    SelectorAccuracy {
        /// A Four Rooms config (its selector network and optimiser are used).
        config: PathBuf,
        #[arg(long, value_delimiter = ',', default_value = "10,30,100,300,1000")]
        queries: Vec<usize>,
        #[arg(long, value_delimiter = ',', default_value = "100,101,102,103")]
        seeds: Vec<u64>,
        /// Adam steps of training, whatever the number of comparisons.
        #[arg(long, default_value_t = 1000)]
        steps: usize,
        #[arg(long, value_delimiter = ',', default_value = "0.05,0.1,0.25,0.5,1,4")]
        distances: Vec<f32>,
        /// Test pairs per distance.
        #[arg(long, default_value_t = 2000)]
        test_pairs: usize,
        #[arg(long, default_value = "selector-accuracy")]
        out: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
    /// Check a config without running anything.
    Check {
        config: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
}

fn main() {
    huge_report::set_code_version(env!("HUGE_CODE_VERSION"));
    if let Err(e) = real_main() {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}

fn real_main() -> Result<()> {
    match Cli::parse().command {
        Command::Status { run_dir, interval } => {
            print!(
                "{}",
                huge::status_view::render_status(
                    &run_dir,
                    std::time::Duration::from_secs_f64(interval.max(0.1))
                )?
            );
            Ok(())
        }
        Command::Label {
            run_dir,
            name,
            max_labels,
            web,
            bind,
            token,
            overlap,
            answer_s,
            allow_hosts,
        } => {
            if web {
                if !answer_s.is_finite() || answer_s < 1.0 {
                    anyhow::bail!("--answer-s {answer_s}: expected at least 1 second");
                }
                let options = huge_web::ServeOptions {
                    bind,
                    token,
                    overlap,
                    answer_time: std::time::Duration::from_secs_f64(answer_s),
                    allowed_hosts: allow_hosts,
                };
                huge_web::serve(&run_dir, options)
            } else {
                huge_labeller::process::attach(&RunDir::at(&run_dir), &name, max_labels)
            }
        }
        Command::Annotate {
            run_dir,
            url,
            name,
            token,
            max_labels,
        } => {
            let counts = huge_web::scripted::annotate(
                &run_dir,
                &huge_web::scripted::ScriptedOptions {
                    url,
                    token,
                    annotator: name,
                    max_labels,
                },
            )?;
            eprintln!(
                "scripted annotator: {} answers ({} left, {} right, {} don't know), {} refused, {} unsent",
                counts.answers(),
                counts.left,
                counts.right,
                counts.dont_know,
                counts.refused,
                counts.unsent
            );
            Ok(())
        }
        Command::Actor {
            role,
            run_dir,
            index,
            parent,
        } => huge::actor::run_actor(&role, &run_dir, index, parent),
        Command::Experiment {
            file,
            out,
            jobs,
            dry_run,
            print_commands,
            collect,
        } => {
            let options = huge_experiment::ExperimentOptions {
                file,
                out,
                jobs,
                mode: huge_experiment::Mode::from_flags(dry_run, print_commands, collect)?,
                huge: std::env::current_exe().context("finding the huge binary")?,
            };
            huge_experiment::run_experiment(&options, &mut std::io::stdout().lock())?;
            Ok(())
        }
        Command::Report { runs } => {
            let summaries = runs
                .iter()
                .map(|r| read_or_rebuild_summary(r))
                .collect::<Result<Vec<_>>>()?;
            print!("{}", huge_report::results_table(&summaries));
            Ok(())
        }
        Command::Render {
            config,
            out,
            scale,
            overrides,
        } => {
            let config = RunConfig::load(&config, &overrides)?;
            let mut env = config.env.build();
            let mut obs = vec![0.0; env.spec().obs_dim];
            env.reset(&mut rand::rngs::OsRng, &mut obs);
            let mut image = huge_envs::Rgb64::default();
            env.render(&obs, Some(env.final_goal()), &mut image);
            image
                .write_png(&out, scale)
                .with_context(|| format!("writing {}", out.display()))?;
            println!("{}", out.display());
            Ok(())
        }
        Command::Eval {
            run_dir,
            solved: _,
            replay: true,
            ..
        } => {
            print!("{}", huge::evaluate::replay_solved(&run_dir)?);
            Ok(())
        }
        Command::Eval {
            run_dir,
            solved,
            replay: false,
            episodes,
            greedy_prob,
            seed,
            drawn_starts,
            frames,
            scale,
            overrides,
        } => {
            let options = huge::evaluate::EvalOptions {
                solved,
                overrides: &overrides,
                episodes,
                greedy_prob,
                seed,
                drawn_starts,
                frames: frames.as_deref().map(|dir| (dir, scale)),
            };
            let e = huge::evaluate::evaluate_run(&run_dir, &options)?;
            print!("{e}");
            Ok(())
        }
        Command::Inspect { run_dir } => {
            print!("{}", huge::inspect::inspect_run(&run_dir)?);
            Ok(())
        }
        Command::Demos {
            config,
            out,
            episodes,
            drawn_starts,
            seed,
            overrides,
        } => {
            let c = RunConfig::load(&config, &overrides)?;
            let r = huge::demos::write_demos(&c, episodes, seed, drawn_starts, &out)?;
            println!(
                "{}: {} demonstrations on {}, {} steps, {} reached the goal",
                out.display(),
                r.episodes,
                r.env,
                r.steps,
                r.successes
            );
            Ok(())
        }
        Command::SelectorAccuracy {
            config,
            queries,
            seeds,
            steps,
            distances,
            test_pairs,
            out,
            overrides,
        } => {
            use huge::selector_accuracy as e19;
            let c = RunConfig::load(&config, &overrides)?;
            let options = e19::Options {
                queries,
                seeds,
                steps,
                distances,
                test_pairs,
            };
            let points = e19::measure(&c, &options)?;
            let w = e19::write(&config, &points, &options, &out)?;
            print!("{}", std::fs::read_to_string(&w.markdown)?);
            println!("\n{}, {}", w.csv.display(), w.png.display());
            Ok(())
        }
        Command::Heatmap {
            run_dir,
            out,
            scale,
        } => {
            let h = huge::heatmap::write_heatmaps(&run_dir, &out, scale)?;
            println!(
                "{} and {}: the selector orders {:.1} % of pixel pairs as the oracle does \
                 (scores {:.2} to {:.2})",
                h.selector_png.display(),
                h.oracle_png.display(),
                100.0 * h.agreement,
                h.score_range.0,
                h.score_range.1
            );
            for (episodes, png, agreement) in &h.series {
                println!(
                    "{}: after {episodes} episodes, {:.1} %",
                    png.display(),
                    100.0 * agreement
                );
            }
            Ok(())
        }
        Command::Check { config, overrides } => {
            let c = RunConfig::load(&config, &overrides)?;
            let labels = if c.run.algorithm.learns_from_labels() {
                format!(
                    "; labels: {} every {} episodes{}",
                    c.labels.per_round,
                    c.labels.every_episodes,
                    c.labels
                        .limit
                        .map_or(String::new(), |l| format!(", at most {l} in all"))
                )
            } else {
                String::new()
            };
            println!(
                "{}: ok ({} on {}, {} timesteps; uses {}{labels})",
                config.display(),
                c.run.algorithm.name(),
                c.env.name(),
                c.run.timesteps,
                c.run.algorithm.uses()
            );
            Ok(())
        }
        Command::Resume { run_dir, overrides } => {
            const MAY_CHANGE: [&str; 2] = ["run.timesteps", "run.stop_on_success"];
            for o in &overrides {
                let key = o.split_once('=').map_or(o.as_str(), |(k, _)| k.trim());
                if !MAY_CHANGE.contains(&key) {
                    bail!(
                        "--set {o}: a resumed run keeps its config; only {} may change",
                        MAY_CHANGE.join(" and ")
                    );
                }
            }
            let dir = RunDir::at(&run_dir);
            if !dir.config_path().is_file() {
                bail!(
                    "{} has no config.toml: is it a run directory?",
                    run_dir.display()
                );
            }
            let config = dir.read_config(&overrides)?;
            huge_supervisor::pipeline::check_resumable(&config, &dir)?;
            init_logging(&dir, "supervisor")?;
            let stop = interrupt_flag()?;
            eprintln!("resuming {}", dir.path.display());
            report_pipeline(huge_supervisor::pipeline::run_pipeline(
                &config, &dir, &stop,
            )?);
            Ok(())
        }
        Command::Run {
            config,
            lockstep,
            seed,
            overrides,
            run_dir,
        } => {
            let config_path = config;
            let config = RunConfig::load(&config_path, &overrides)?;
            if config.run.algorithm.is_ppo() && !lockstep {
                bail!(
                    "run.algorithm = \"{}\": PPO has a loop of its own, in one process; add --lockstep",
                    config.run.algorithm.name()
                );
            }
            if config.run.algorithm == huge_config::Algorithm::LabelledGoal && !lockstep {
                bail!(
                    "run.algorithm = \"labelled_goal\" runs in one process for now; add --lockstep"
                );
            }
            if config.labels.freeze_below_distance.is_some() && !lockstep {
                bail!(
                    "labels.freeze_below_distance: the frozen-selector ablation runs in one \
                     process; add --lockstep"
                );
            }
            if config.run.algorithm == huge_config::Algorithm::Bc && !lockstep {
                bail!(
                    "run.algorithm = \"bc\" runs no episodes, so there is no pipeline to run; add \
                     --lockstep"
                );
            }
            if config.pipeline.labels == huge_config::LabelSource::Web && !lockstep {
                let token = std::env::var("HUGE_LABEL_TOKEN").ok();
                huge_web::check_bind(config.pipeline.web.bind, token.as_deref())
                    .context("pipeline.web.bind")?;
            }
            if let Some(demos) = &config.run.demos {
                if !demos.is_file() {
                    bail!(
                        "run.demos {}: no such file (write one with `huge demos CONFIG --out FILE`)",
                        demos.display()
                    );
                }
            }
            let seed = seed.unwrap_or(config.seed);
            let algorithm = config.run.algorithm.name();
            let path = run_dir.unwrap_or_else(|| {
                PathBuf::from("runs").join(default_run_name(config.env.name(), &algorithm, seed))
            });
            let run_dir = RunDir::create(&path)?;
            init_logging(&run_dir, if lockstep { "lockstep" } else { "supervisor" })?;
            let stop = interrupt_flag()?;
            eprintln!("run directory: {}", run_dir.path.display());
            if !lockstep {
                let mut config = config;
                config.seed = seed;
                report_pipeline(huge_supervisor::pipeline::run_pipeline(
                    &config, &run_dir, &stop,
                )?);
                return Ok(());
            }
            let mut progress = Bar::new(config.run.timesteps);
            let outcome = if config.run.algorithm.is_ppo() {
                huge_supervisor::ppo::run_ppo(&config, seed, &run_dir, &stop, &mut progress)?
            } else {
                run_lockstep(&config, seed, &run_dir, &stop, &mut progress)?
            };
            progress.bar.finish_and_clear();
            println!("{}", outcome.summary.render_text());
            println!("curve: {}", run_dir.curve_path().display());
            if outcome.interrupted {
                println!(
                    "(interrupted before the budget; everything up to the last episode is saved)"
                );
            }
            Ok(())
        }
    }
}

/// Logs go to the run directory; the terminal gets the progress bar.
/// The flag Ctrl-C sets: the run finishes its episode, writes checkpoints and the summary. A
/// second Ctrl-C a moment later aborts.
fn interrupt_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let mut first_interrupt: Option<std::time::Instant> = None;
    ctrlc::set_handler(move || match first_interrupt {
        // timeout(1) signals its command and then the command's process group: one
        // interrupt can arrive twice within microseconds. Only a second one a moment
        // later is a person asking to abort.
        Some(at) if at.elapsed() < SAME_INTERRUPT => {}
        Some(_) => std::process::exit(130), // a second Ctrl-C: stop now
        None => {
            first_interrupt = Some(std::time::Instant::now());
            flag.store(true, Ordering::Relaxed);
            eprintln!("\nstopping: finishing the episode, writing checkpoints and the summary (Ctrl-C again to abort)");
        }
    })
    .context("installing the Ctrl-C handler")?;
    Ok(stop)
}

fn report_pipeline(outcome: huge_supervisor::pipeline::PipelineOutcome) {
    println!("{}", outcome.summary.render_text());
    println!("restarts: {:?}", outcome.restarts);
    if outcome.interrupted {
        println!(
            "(interrupted before the budget; everything up to now is saved: `huge resume` goes on)"
        );
    }
}

fn init_logging(run_dir: &RunDir, process: &str) -> Result<()> {
    // Appended: a resumed run keeps the log of its earlier part.
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(run_dir.log_path(process))
        .context("opening the log file")?;
    let filter =
        tracing_subscriber::EnvFilter::try_from_env("HUGE_LOG").unwrap_or_else(|_| "info".into());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(false)
        .with_writer(std::sync::Mutex::new(file))
        .init();
    Ok(())
}

/// Progress: a bar on a terminal, one line per evaluation otherwise (CI logs, pipes).
struct Bar {
    bar: ProgressBar,
    terminal: bool,
}

impl Bar {
    fn new(budget: u64) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = if terminal {
            ProgressBar::new(budget)
        } else {
            ProgressBar::hidden()
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {human_pos}/{human_len} steps {msg}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        Bar { bar, terminal }
    }
}

impl Progress for Bar {
    fn on_eval(&mut self, row: &MetricsRow, budget: u64) {
        let msg = format!(
            "| episode {} | labels {} | eval success {:.2} | distance {:.3}",
            row.episodes, row.labels, row.eval_success, row.eval_distance
        );
        if self.terminal {
            self.bar.set_message(msg);
        } else {
            eprintln!(
                "{:>8.1}s {}/{} steps {msg}",
                row.wall_s, row.timesteps, budget
            );
        }
    }
    fn on_episode(&mut self, timesteps: u64, _episodes: u64) {
        self.bar.set_position(timesteps);
    }
}

/// A run's summary.json, or, for a run stopped before it could write one (killed, or aborted
/// with a second Ctrl-C), the same summary rebuilt from its metrics.csv and config.toml, with
/// the totals of its last evaluation.
fn read_or_rebuild_summary(run: &std::path::Path) -> Result<huge_report::Summary> {
    let path = run.join(huge_report::SUMMARY_FILE);
    if path.exists() {
        return huge_report::Summary::read(&path);
    }
    let config = RunDir::at(run).read_config(&[]).with_context(|| {
        format!(
            "{} has no {} and no readable config.toml: is it a run directory?",
            run.display(),
            huge_report::SUMMARY_FILE
        )
    })?;
    let rows = huge_report::read_metrics(&run.join(huge_report::METRICS_FILE))?;
    eprintln!(
        "{}: no {}: summarised from its {} (totals as of its last evaluation)",
        run.display(),
        huge_report::SUMMARY_FILE,
        huge_report::METRICS_FILE
    );
    let name = run.file_name().map_or_else(
        || run.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    Ok(huge_report::Summary::from_rows(
        &name,
        config.env.name(),
        config.run.algorithm.name(),
        config.seed,
        &rows,
        config.run.success_threshold,
    ))
}
