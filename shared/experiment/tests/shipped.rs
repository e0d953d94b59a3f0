//! The experiment files shipped in configs/experiments/ are valid and name what they say.

use std::path::Path;

use huge_config::RunConfig;
use huge_experiment::Grid;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

#[test]
fn d10_is_six_benchmarks_ten_methods_and_four_seeds_at_the_configs_own_budgets() {
    let grid = Grid::load(&repo().join("configs/experiments/d10.toml"), None).unwrap();
    let names: Vec<&str> = grid.benchmarks.iter().map(|b| b.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "four_rooms",
            "maze",
            "pusher",
            "kitchen",
            "block_stacking",
            "bandu"
        ]
    );
    assert_eq!(
        grid.methods,
        [
            "huge",
            "gcsl",
            "oracle",
            "ppo_sparse",
            "ppo_dense",
            "human_preferences",
            "ddl",
            "go_explore",
            "bc",
            "bc_huge"
        ]
    );
    assert_eq!(grid.seeds, [100, 101, 102, 103]);
    assert_eq!(grid.cells.len(), 6 * 10 * 4);
    for cell in &grid.cells {
        let own = RunConfig::load(&cell.config, &[]).unwrap();
        assert_eq!(cell.budget(), own.run.timesteps, "{}", cell.id());
        // The table is the distance at the end of the budget.
        let config = RunConfig::load(&cell.config, &cell.overrides).unwrap();
        assert!(!config.run.stop_on_success, "{}", cell.id());
        // BC + HUGE is HUGE from the benchmark's own demonstrations.
        let algorithm = cell
            .method
            .strip_suffix("_huge")
            .map_or(cell.method.as_str(), |_| "huge");
        assert_eq!(config.run.algorithm.name(), algorithm, "{}", cell.id());
        let demos = format!("configs/demos/{}.safetensors", cell.benchmark);
        let with_demos = cell.method.starts_with("bc");
        assert_eq!(
            config.run.demos.as_deref() == Some(Path::new(&demos)),
            with_demos,
            "{}",
            cell.id()
        );
        assert!(cell.lockstep);
    }
}

#[test]
fn smoke_is_four_small_four_rooms_cells() {
    let grid = Grid::load(&repo().join("configs/experiments/smoke.toml"), None).unwrap();
    let ids: Vec<String> = grid.cells.iter().map(|c| c.id()).collect();
    assert_eq!(
        ids,
        [
            "four_rooms/huge/s0",
            "four_rooms/huge/s1",
            "four_rooms/gcsl/s0",
            "four_rooms/gcsl/s1"
        ]
    );
    for cell in &grid.cells {
        let config = RunConfig::load(&cell.config, &cell.overrides).unwrap();
        assert_eq!(config.run.timesteps, 3000);
        assert_eq!(config.learner.hidden, [64, 64]);
        assert_eq!(config.selector.hidden, [64, 64]);
        assert_eq!(config.run.algorithm.name(), cell.method);
        assert!(cell.lockstep);
    }
}

#[test]
fn every_shipped_experiment_file_loads_and_every_cell_config_validates() {
    let dir = repo().join("configs/experiments");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 10, "{files:?}");
    for file in files {
        let grid = Grid::load(&file, None).unwrap_or_else(|e| panic!("{}: {e:#}", file.display()));
        for cell in &grid.cells {
            let config = RunConfig::load(&cell.config, &cell.overrides)
                .unwrap_or_else(|e| panic!("{} {}: {e:#}", file.display(), cell.id()));
            assert_eq!(config.run.timesteps, cell.budget(), "{}", cell.id());
            if let Some(demos) = &config.run.demos {
                assert!(
                    repo().join(demos).is_file(),
                    "{}: {}",
                    cell.id(),
                    demos.display()
                );
            }
        }
    }
}
