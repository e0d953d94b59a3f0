//! The `huge` binary as a user meets it: bad input fails before anything starts.

use std::process::Command;

/// Runs the binary in `cwd`: exit code and stderr.
fn huge(args: &[&str], cwd: &std::path::Path) -> (i32, String) {
    let (code, _stdout, stderr) = huge_with_stdout(args, cwd);
    (code, stderr)
}

/// Runs the binary in `cwd`: exit code, stdout and stderr.
fn huge_with_stdout(args: &[&str], cwd: &std::path::Path) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_huge"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn paper_config() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/four_rooms.toml")
}

/// A run directory `dir/name` that holds only the run's config, as a run does before its
/// learner first saves anything.
fn run_with_only_a_config(dir: &std::path::Path, name: &str) -> std::path::PathBuf {
    let run = dir.join(name);
    std::fs::create_dir_all(&run).unwrap();
    std::fs::copy(paper_config(), run.join("config.toml")).unwrap();
    run
}

#[test]
fn a_bad_config_value_exits_with_an_error_naming_the_key_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let config = paper_config();
    let (code, stderr) = huge(
        &[
            "run",
            config.to_str().unwrap(),
            "--lockstep",
            "--set",
            "learner.batch_size=0",
        ],
        dir.path(),
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("learner.batch_size") && stderr.contains("four_rooms.toml"),
        "{stderr}"
    );
    assert!(
        !dir.path().join("runs").exists(),
        "a refused config must not create a run directory"
    );
}

#[test]
fn a_ppo_run_without_lockstep_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let config = paper_config();
    let (code, stderr) = huge(
        &[
            "run",
            config.to_str().unwrap(),
            "--set",
            "run.algorithm=ppo_dense",
        ],
        dir.path(),
    );
    assert_ne!(code, 0, "{stderr}");
    assert!(
        stderr.contains("ppo_dense") && stderr.contains("--lockstep"),
        "{stderr}"
    );
    assert!(!dir.path().join("runs").exists(), "nothing may be written");
}

#[test]
fn a_supervised_web_labeller_on_a_public_address_without_a_token_is_refused_before_anything_is_written(
) {
    let dir = tempfile::tempdir().unwrap();
    let config = paper_config();
    let (code, stderr) = huge(
        &[
            "run",
            config.to_str().unwrap(),
            "--set",
            "pipeline.labels=\"web\"",
            "--set",
            "pipeline.web.bind=\"0.0.0.0:8080\"",
        ],
        dir.path(),
    );
    assert_ne!(code, 0, "{stderr}");
    assert!(
        stderr.contains("pipeline.web.bind") && stderr.contains("token"),
        "{stderr}"
    );
    assert!(!dir.path().join("runs").exists(), "nothing may be written");
}

#[test]
fn an_unknown_key_in_a_config_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(paper_config())
        .unwrap()
        .replace("[eval]", "[eval]\nepisodez = 3");
    let file = dir.path().join("typo.toml");
    std::fs::write(&file, text).unwrap();
    let (code, stderr) = huge(&["check", file.to_str().unwrap()], dir.path());
    assert_eq!(code, 2);
    assert!(
        stderr.contains("typo.toml") && stderr.contains("episodez"),
        "{stderr}"
    );
}

#[test]
fn a_query_strategy_that_does_not_exist_is_refused_naming_the_key_and_the_strategies() {
    let dir = tempfile::tempdir().unwrap();
    let config = paper_config();
    let (code, stderr) = huge(
        &[
            "check",
            config.to_str().unwrap(),
            "--set",
            "labels.strategy=\"most_informative\"",
        ],
        dir.path(),
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("strategy")
            && stderr.contains("most_informative")
            && stderr.contains("random")
            && stderr.contains("uncertain")
            && stderr.contains("frontier")
            && stderr.matches("labels.strategy").count() == 1,
        "{stderr}"
    );
}

#[test]
fn a_missing_config_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stderr) = huge(&["check", "configs/missing.toml"], dir.path());
    assert_eq!(code, 2);
    assert!(stderr.contains("configs/missing.toml"), "{stderr}");
}

#[test]
fn the_shipped_config_checks_ok() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stderr) = huge(&["check", paper_config().to_str().unwrap()], dir.path());
    assert_eq!(code, 0, "{stderr}");
}

#[test]
fn huge_check_says_how_many_labels_a_run_asks_for() {
    let dir = tempfile::tempdir().unwrap();
    let config = paper_config();
    let config = config.to_str().unwrap();
    let (code, stdout, stderr) = huge_with_stdout(&["check", config], dir.path());
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("labels: 20 every 5 episodes)"), "{stdout}");
    let (code, stdout, stderr) =
        huge_with_stdout(&["check", config, "--set", "labels.limit=100"], dir.path());
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("labels: 20 every 5 episodes, at most 100 in all)"),
        "{stdout}"
    );
    let (code, stdout, stderr) = huge_with_stdout(
        &["check", config, "--set", "run.algorithm=gcsl"],
        dir.path(),
    );
    assert_eq!(code, 0, "{stderr}");
    assert!(!stdout.contains("labels:"), "GCSL asks for none: {stdout}");
}

#[test]
fn a_run_without_a_summary_is_reported_from_its_metrics_and_config() {
    // What a run stopped hard leaves behind: the resolved config and the metrics rows.
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("stopped-run");
    std::fs::create_dir(&run).unwrap();
    let config = std::fs::read_to_string(paper_config()).unwrap();
    std::fs::write(
        run.join("config.toml"),
        config.replace("seed = 0", "seed = 7"),
    )
    .unwrap();
    std::fs::write(
        run.join("metrics.csv"),
        "timesteps,episodes,labels,eval_success,eval_distance,robust_success,robust_distance,wall_s\n\
         0,0,0,0,1.5,0,1.5,0.1\n\
         900,20,60,1,0.02,0.9,0.04,9.4\n\
         1800,40,120,0.8,0.05,0.95,0.03,19.0\n",
    )
    .unwrap();
    let (code, stdout, stderr) = huge_with_stdout(&["report", run.to_str().unwrap()], dir.path());
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("no summary.json"), "{stderr}");
    // Seed 7, solved at the third row (robust 0.9, then 0.95: 1800 steps, 40 episodes, 120
    // labels), ended there.
    assert!(
        stdout
            .contains("| stopped-run | huge | 7 | 1800 | 40 | 120 | 19 s | 0.80 | 0.050 | 1800 |"),
        "{stdout}"
    );
}

#[test]
fn a_report_of_a_folder_that_is_no_run_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stderr) = huge(&["report", "no-such-run"], dir.path());
    assert_ne!(code, 0);
    assert!(stderr.contains("no-such-run"), "{stderr}");
    assert!(stderr.contains("is it a run directory?"), "{stderr}");
}

#[test]
fn inspecting_a_run_without_a_replay_buffer_names_the_file_and_why() {
    let dir = tempfile::tempdir().unwrap();
    let run = run_with_only_a_config(dir.path(), "new-run");
    let (code, stderr) = huge(&["inspect", run.to_str().unwrap()], dir.path());
    assert_ne!(code, 0);
    assert!(
        stderr.contains("checkpoints/replay.safetensors: no replay buffer yet"),
        "{stderr}"
    );
    assert!(
        stderr.contains("runtime.checkpoint_every_episodes"),
        "{stderr}"
    );
    let (code, stderr) = huge(&["inspect", "no-such-run"], dir.path());
    assert_ne!(code, 0);
    assert!(
        stderr.contains("no-such-run: not a run directory (no config.toml)"),
        "{stderr}"
    );
}

#[test]
fn evaluating_a_run_refuses_a_bad_probability_a_bad_override_and_a_run_without_a_policy() {
    let dir = tempfile::tempdir().unwrap();
    let run = run_with_only_a_config(dir.path(), "no-policy-yet");
    let run = run.to_str().unwrap();
    let (code, stderr) = huge(&["eval", run, "--greedy-prob", "1.5"], dir.path());
    assert_ne!(code, 0);
    assert!(
        stderr.contains("--greedy-prob 1.5: expected a probability in [0, 1]"),
        "{stderr}"
    );
    let (code, stderr) = huge(&["eval", run, "--set", "env.goall=[0.2, 0.2]"], dir.path());
    assert_ne!(code, 0);
    assert!(stderr.contains("unknown field `goall`"), "{stderr}");
    let (code, stderr) = huge(&["eval", run, "--solved"], dir.path());
    assert_ne!(code, 0);
    assert!(
        stderr.contains("policy-solved.safetensors: no evaluation of this run has reached"),
        "{stderr}"
    );
    let (code, stderr) = huge(&["eval", run], dir.path());
    assert_ne!(code, 0);
    assert!(
        stderr.contains("checkpoints/policy.safetensors: no policy saved yet"),
        "{stderr}"
    );
    assert!(
        !dir.path().join("no-policy-yet/checkpoints").exists(),
        "eval wrote into the run"
    );
}

#[test]
fn the_smoke_experiment_runs_its_grid_once_and_writes_its_tables() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("smoke");
    let file =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/experiments/smoke.toml");
    let args = [
        "experiment",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
    ];
    let (code, stderr) = huge(&args, dir.path());
    assert_eq!(code, 0, "{stderr}");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 4,
        "a header and four cells:\n{csv}"
    );
    let table = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(table.contains("huge") && table.contains("gcsl"), "{table}");
    assert!(out.join("curve-four_rooms.png").is_file());
    // Every cell records the commit its binary was built from.
    let head = std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned());
    for row in csv.lines().skip(1) {
        let version = row.rsplit(',').next().unwrap();
        match &head {
            Some(commit) => assert!(
                version == commit || version == format!("{commit}+modified"),
                "built at {commit}, the cell says {version:?}: {row}"
            ),
            None => assert!(version.starts_with("unknown"), "{row}"),
        }
    }
    // Started again, a finished grid runs nothing and writes the same table.
    let summaries = || -> Vec<std::time::SystemTime> {
        ["huge/s0", "huge/s1", "gcsl/s0", "gcsl/s1"]
            .iter()
            .map(|cell| {
                let path = out.join("four_rooms").join(cell).join("summary.json");
                std::fs::metadata(&path)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
                    .modified()
                    .unwrap()
            })
            .collect()
    };
    let before = summaries();
    let (code, stderr) = huge(&args, dir.path());
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(summaries(), before, "a finished cell ran again: {stderr}");
    assert_eq!(
        std::fs::read_to_string(out.join("results.md")).unwrap(),
        table
    );
}

#[test]
fn the_selectors_accuracy_grows_with_the_comparisons_it_learnt_from() {
    let dir = tempfile::tempdir().unwrap();
    let config = paper_config();
    let (code, stdout, stderr) = huge_with_stdout(
        &[
            "selector-accuracy",
            config.to_str().unwrap(),
            "--set",
            "selector.hidden=[64, 64]",
            "--queries",
            "3,300",
            "--seeds",
            "0",
            "--steps",
            "300",
            "--distances",
            "0.25,4",
            "--test-pairs",
            "500",
            "--out",
            "e19",
        ],
        dir.path(),
    );
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("| 300 |"), "{stdout}");
    let csv = std::fs::read_to_string(dir.path().join("e19/selector-accuracy.csv")).unwrap();
    let accuracy = |queries: &str, d: &str| -> f64 {
        csv.lines()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .find(|f| f[1] == queries && f[2] == d)
            .unwrap_or_else(|| panic!("no row {queries},{d} in\n{csv}"))[3]
            .parse()
            .unwrap()
    };
    // Three comparisons barely inform; three hundred order most pairs of the arena.
    assert!(accuracy("300", "4") > 0.85, "{csv}");
    assert!(accuracy("300", "4") > accuracy("3", "4") + 0.1, "{csv}");
    assert!(accuracy("300", "0.25") > 0.7, "{csv}");
    assert!(dir.path().join("e19/selector-accuracy.png").is_file());
}

#[test]
fn selector_accuracy_on_another_benchmark_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let maze = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maze.toml");
    let (code, stderr) = huge(&["selector-accuracy", maze.to_str().unwrap()], dir.path());
    assert_ne!(code, 0);
    assert!(
        stderr.contains("four_rooms") && stderr.contains("maze"),
        "{stderr}"
    );
    assert!(!dir.path().join("selector-accuracy").exists());
}
