//! `--dry-run`, `--print-commands` and `--collect` after a distributed run.

mod common;

use std::process::{Command, Stdio};

use common::{run, Repo};
use huge_experiment::{Mode, CELL_DONE, RESULTS_CSV};

/// Two benchmarks (one with the config's own budget), two methods, two seeds: eight cells.
const GRID: &str = r#"
name = "listed"
seeds = [5, 6]
set = ["learner.hidden=[64, 64]"]

[[benchmark]]
config = "configs/four_rooms.toml"
budget = 3000

[[benchmark]]
config = "configs/maze.toml"

[[method]]
name = "huge"
set = ["run.algorithm=huge"]

[[method]]
name = "gcsl"
set = ["run.algorithm=gcsl"]
lockstep = false
"#;

/// The expected cells, in order: benchmark, method, seed.
const ORDER: [(&str, &str, u64); 8] = [
    ("four_rooms", "huge", 5),
    ("four_rooms", "huge", 6),
    ("four_rooms", "gcsl", 5),
    ("four_rooms", "gcsl", 6),
    ("maze", "huge", 5),
    ("maze", "huge", 6),
    ("maze", "gcsl", 5),
    ("maze", "gcsl", 6),
];

/// The dry run's cell lines and their command lines.
fn dry_cells(listing: &str) -> (Vec<String>, Vec<String>) {
    let cells = listing
        .lines()
        .filter(|l| l.starts_with('['))
        .map(str::to_owned)
        .collect();
    let commands = listing
        .lines()
        .filter_map(|l| l.strip_prefix("    "))
        .map(str::to_owned)
        .collect();
    (cells, commands)
}

#[test]
fn dry_run_and_print_commands_list_the_same_cells_in_the_same_order() {
    let repo = Repo::new();
    let file = repo.experiment("listed", GRID);
    let (result, listing) = run(&repo.options(&file, Mode::DryRun, 1));
    result.unwrap();
    let (result, printed) = run(&repo.options(&file, Mode::PrintCommands, 1));
    result.unwrap();

    let (cells, commands) = dry_cells(&listing);
    let printed: Vec<&str> = printed.lines().collect();
    assert_eq!(cells.len(), 8, "{listing}");
    assert_eq!(commands.len(), 8, "{listing}");
    assert_eq!(printed.len(), 8, "{printed:?}");
    for (i, ((bench, method, seed), (cell, (command, line)))) in ORDER
        .iter()
        .zip(cells.iter().zip(commands.iter().zip(&printed)))
        .enumerate()
    {
        assert!(
            cell.starts_with(&format!(
                "[{}/8] {bench} {method} seed {seed}: budget ",
                i + 1
            )),
            "{cell}"
        );
        let dir = repo
            .out("listed")
            .join(bench)
            .join(method)
            .join(format!("s{seed}"));
        assert!(
            command.contains(&format!("--seed {seed} --run-dir {}", dir.display())),
            "{command}"
        );
        assert!(
            command.starts_with(&format!("{} run ", repo.huge.display())),
            "{command}"
        );
        assert!(
            line.contains(command.as_str()),
            "cell {}: {line} does not run {command}",
            i + 1
        );
        assert!(
            line.ends_with(&format!("touch {}; }}", dir.join(CELL_DONE).display())),
            "{line}"
        );
        // An override with a space is quoted for the shell.
        assert!(
            command.contains("--set 'learner.hidden=[64, 64]'"),
            "{command}"
        );
        assert_eq!(
            command.contains("--lockstep"),
            *method == "huge",
            "{command}"
        );
    }
    // Budgets: the benchmark's, or the config's own run.timesteps.
    assert!(cells[0].contains("budget 3000 env steps"), "{}", cells[0]);
    assert!(
        commands[0].contains("--set run.timesteps=3000 --set run.algorithm=huge"),
        "{}",
        commands[0]
    );
    assert!(
        cells[4].contains("budget 20000000 env steps"),
        "{}",
        cells[4]
    );
    assert!(!commands[4].contains("run.timesteps"), "{}", commands[4]);
    assert!(
        listing.contains("to run: 8 cells, 80012000 env steps in all"),
        "{listing}"
    );
    // Nothing ran, nothing was written.
    assert!(repo.invocations().is_empty());
    assert!(!repo.out("listed").exists());
}

#[test]
fn printed_commands_run_by_a_shell_leave_cells_that_collect_counts_as_finished() {
    let repo = Repo::new();
    let file = repo.experiment("listed", GRID);
    let (result, printed) = run(&repo.options(&file, Mode::PrintCommands, 1));
    result.unwrap();
    let printed: Vec<&str> = printed.lines().collect();
    let sh = |line: &str| {
        Command::new("sh")
            .args(["-c", line])
            .stdout(Stdio::null())
            .status()
            .unwrap()
    };

    // Cell 4 was killed halfway somewhere: its command clears it and runs it again.
    let partial = repo.out("listed").join("four_rooms/gcsl/s6");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::write(partial.join("metrics.csv"), "half").unwrap();
    for i in [0, 2, 3] {
        assert!(sh(printed[i]).success(), "{}", printed[i]);
    }
    // A finished cell's command does nothing.
    assert!(sh(printed[0]).success());
    assert_eq!(repo.invoked_ids(), ["huge-5", "gcsl-5", "gcsl-6"]);

    let (result, _) = run(&repo.options(&file, Mode::Collect, 1));
    let outcome = result.unwrap();
    assert_eq!(
        (outcome.results, outcome.missing.len()),
        (3, 5),
        "{:?}",
        outcome.missing
    );
    assert!(
        outcome.missing[0].starts_with("four_rooms/huge/s6: not run"),
        "{:?}",
        outcome.missing
    );
    let csv = std::fs::read_to_string(repo.out("listed").join(RESULTS_CSV)).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 3, "{csv}");
    assert!(
        rows[0].starts_with("four_rooms,huge,5,true,2000,80,10,0.05,0.05,1,"),
        "{csv}"
    );
    assert!(
        rows[2].starts_with("four_rooms,gcsl,6,false,,,,1.6,0.8,0,"),
        "{csv}"
    );
    assert!(repo.out("listed").join("curve-four_rooms.png").is_file());
    assert!(!repo.out("listed").join("curve-maze.png").exists());
    assert_eq!(repo.invocations().len(), 3, "collect runs nothing");

    // The dry run now knows what a four_rooms/huge cell costs and that three are done.
    let (result, listing) = run(&repo.options(&file, Mode::DryRun, 1));
    result.unwrap();
    let (cells, _) = dry_cells(&listing);
    assert!(cells[0].ends_with("finished, took 10.5 s"), "{}", cells[0]);
    assert!(
        cells[1].ends_with("to run, ~10.5 s (mean of 1 finished four_rooms/huge)"),
        "{}",
        cells[1]
    );
    assert!(
        cells[4].ends_with("to run, wall time unknown"),
        "{}",
        cells[4]
    );
    assert!(
        listing
            .contains("to run: 5 cells, 80003000 env steps in all; wall time known for 1 of them"),
        "{listing}"
    );
}

#[test]
fn a_dry_run_of_a_finished_grid_says_nothing_is_left_to_run() {
    let repo = Repo::new();
    let file = repo.experiment(
        "done",
        r#"
name = "done"
seeds = [5]

[[benchmark]]
config = "configs/four_rooms.toml"
budget = 3000

[[method]]
name = "huge"
set = []
"#,
    );
    let (result, _) = run(&repo.options(&file, Mode::Run, 1));
    result.unwrap();
    let (result, listing) = run(&repo.options(&file, Mode::DryRun, 1));
    result.unwrap();
    assert!(
        listing.ends_with("nothing to run: every cell is finished\n"),
        "{listing}"
    );
    assert!(!listing.contains("wall time unknown"), "{listing}");
}
